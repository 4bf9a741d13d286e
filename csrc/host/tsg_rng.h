/**
 * @file tsg_rng.h
 * @brief Host-only random streams of the SIL loop: xoshiro256** seeded by SplitMix64, polar normals.
 *
 * The rule (DESIGN.md section 7.2, docs/verification.md):
 * - seeding: the four state words are the first four outputs of SplitMix64 started
 *   at seed XOR domain (TSG_RNG_SENSOR for a run's sensor noise, TSG_RNG_DISTURBANCE
 *   for a noise disturbance term), seed taken modulo 2^64;
 * - normals: the ziggurat method of Marsaglia and Tsang in Doornik's form (ZIGNOR,
 *   128 layers, R = 3.442619855899, V = 9.91256303526217e-3): one output x gives the
 *   layer i = x & 127 and u = 2 (x >> 11) 2^-53 - 1; u x_i is returned when
 *   |u| < x_{i+1} / x_i, else the tail (i = 0: Marsaglia's exponential method with
 *   uniforms ((x >> 11) + 1/2) 2^-53) or the wedge test (one more uniform), else the
 *   next output; a pair is two normals in turn (x, then y).
 * Not part of the firmware sources.
 */
#ifndef TSG_RNG_H
#define TSG_RNG_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/** Seeding domain of the sensor-noise stream of a run. */
#define TSG_RNG_SENSOR UINT64_C(0)
/** Seeding domain of a noise disturbance term. */
#define TSG_RNG_DISTURBANCE UINT64_C(0xD1B54A32D192ED03)

/** State of a xoshiro256** generator. */
typedef struct {
    uint64_t s[4]; /**< the four state words (never all zero) */
} tsg_rng_t;

/**
 * @brief Seeds a generator: the first four outputs of SplitMix64 started at seed ^ domain.
 * @param[out] g      generator
 * @param[in]  seed   seed (a scenario's seed modulo 2^64)
 * @param[in]  domain TSG_RNG_SENSOR or TSG_RNG_DISTURBANCE
 */
void tsg_rng_seed(tsg_rng_t *g, uint64_t seed, uint64_t domain);

/**
 * @brief Next 64-bit output of xoshiro256**.
 * @param[in,out] g generator
 * @return the output
 */
uint64_t tsg_rng_next(tsg_rng_t *g);

/**
 * @brief Next standard normal value (ziggurat).
 * @param[in,out] g generator
 * @return the value
 */
double tsg_rng_normal(tsg_rng_t *g);

/**
 * @brief Next pair of independent standard normal values (two tsg_rng_normal() in turn).
 * @param[in,out] g generator
 * @param[out]    z the pair
 */
void tsg_rng_normal2(tsg_rng_t *g, double z[2]);

/**
 * @brief n pairs of standard normals, as n calls of tsg_rng_normal2() (for tests and tools).
 * @param[in,out] g   generator
 * @param[in]     n   number of pairs
 * @param[out]    out 2 n values
 */
void tsg_rng_normals(tsg_rng_t *g, size_t n, double *out);

#ifdef __cplusplus
}
#endif

#endif /* TSG_RNG_H */
