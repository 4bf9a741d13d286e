/**
 * @file tsg_rng.c
 * @brief Host-only random streams (see tsg_rng.h).
 */
#include "tsg_rng.h"

#include <math.h>

/** @brief One SplitMix64 output.
 *  @param[in,out] x generator state
 *  @return the output */
static uint64_t splitmix64(uint64_t *x)
{
    uint64_t z;
    *x += UINT64_C(0x9E3779B97F4A7C15);
    z = *x;
    z = (z ^ (z >> 30)) * UINT64_C(0xBF58476D1CE4E5B9);
    z = (z ^ (z >> 27)) * UINT64_C(0x94D049BB133111EB);
    return z ^ (z >> 31);
}

void tsg_rng_seed(tsg_rng_t *g, uint64_t seed, uint64_t domain)
{
    uint64_t x = seed ^ domain;
    int i;
    for (i = 0; i < 4; ++i) {
        g->s[i] = splitmix64(&x);
    }
}

/** @brief Left rotation.
 *  @param[in] x value
 *  @param[in] k bits (1..63)
 *  @return x rotated left by k */
static uint64_t rotl(uint64_t x, unsigned k)
{
    return (x << k) | (x >> (64u - k));
}

uint64_t tsg_rng_next(tsg_rng_t *g)
{
    uint64_t *s = g->s;
    const uint64_t result = rotl(s[1] * 5u, 7u) * 9u;
    const uint64_t t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = rotl(s[3], 45u);
    return result;
}

void tsg_rng_normal2(tsg_rng_t *g, double z[2])
{
    const double scale = 1.0 / 9007199254740992.0; /* 2^-53 */
    double u;
    double v;
    double s;
    double f;
    do {
        u = 2.0 * ((double)(tsg_rng_next(g) >> 11) * scale) - 1.0;
        v = 2.0 * ((double)(tsg_rng_next(g) >> 11) * scale) - 1.0;
        s = u * u + v * v;
    } while (s >= 1.0 || s == 0.0);
    f = sqrt(-2.0 * log(s) / s);
    z[0] = u * f;
    z[1] = v * f;
}

void tsg_rng_normals(tsg_rng_t *g, size_t n, double *out)
{
    size_t i;
    for (i = 0u; i < n; ++i) {
        tsg_rng_normal2(g, &out[2u * i]);
    }
}
