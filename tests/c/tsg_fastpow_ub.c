/**
 * @file tsg_fastpow_ub.c
 * @brief Large exponents in the fast powers, for a sanitizer build.
 *
 * (1) tsg_fast_pow2f() over a sweep of float bit patterns (every 4099th of the 2^32) with
 * exponents from 2^14 to FLT_MAX, inf and NaN: the result is +inf, 0, 1 (for |a| = 1),
 * finite >= 0, or NaN for a NaN argument or exponent; (2) the step built with
 * -DTSG_FAST_POW and beta = 1e5, 1e30 (the design check accepts any beta > 1): tsg_init
 * accepts the parameters and every step is clean or flagged.
 *
 * Built by tests/test_fastmath.py with -fsanitize=undefined -fno-sanitize-recover=all and
 * the core with -DTSG_FAST_POW (float and double); a sanitizer report aborts the program.
 * Prints one line per failed check and "N passed, N failed"; exit code 0 when all pass.
 */
#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "paper_case1.h"
#include "tsg_ctrl.h"
#include "tsg_fastmath.h"

static unsigned passed;
static unsigned failed;

static void check(int ok, const char *what, double x, double p)
{
    if (ok) {
        ++passed;
    } else {
        ++failed;
        if (failed <= 20u) {
            printf("FAILED: %s (a = %.9g, p = %.9g)\n", what, x, p);
        }
    }
}

static float from_bits(uint32_t u)
{
    float x;
    memcpy(&x, &u, sizeof x);
    return x;
}

/* A result of |a|^p for a huge p: NaN only for NaN input, otherwise >= 0 (0, 1, finite or inf). */
static int plausible(float a, float p, float r)
{
    if (isnan(a) || isnan(p)) {
        return 1; /* any defined value */
    }
    return !isnan(r) && r >= 0.0f;
}

static void sweep(void)
{
    static const float ps[] = {16384.0f, 28000.0f, 28150.0f, 1e5f, 3e6f, 1e7f, 1e30f, FLT_MAX, -1e5f, -1e30f};
    unsigned bad = 0u;
    uint64_t u;
    size_t j;
    for (u = 0u; u <= 0xFFFFFFFFu; u += 4099u) {
        float a = from_bits((uint32_t)u);
        for (j = 0; j < sizeof ps / sizeof ps[0]; ++j) {
            float pa;
            float pb;
            tsg_fast_pow2f(a, 0.75f, ps[j], &pa, &pb);
            if (!plausible(a, ps[j], pb) || !plausible(a, 0.75f, pa)) {
                ++bad;
                check(0, "fast pow result", (double)a, (double)ps[j]);
            }
            if (ps[j] >= 1e30f && !isnan(a)) { /* |log2 a| >= 1.7e-7 unless |a| = 1: 0, 1 or inf */
                int ok = (pb == 0.0f) || (pb == 1.0f && fabsf(a) == 1.0f) || (isinf(pb) != 0);
                if (!ok) {
                    ++bad;
                    check(0, "huge exponent saturates", (double)a, (double)ps[j]);
                }
            }
        }
    }
    check(bad == 0u, "sweep", 0.0, 0.0);
    {
        float pa;
        float pb;
        tsg_fast_pow2f(2.0f, (float)INFINITY, (float)NAN, &pa, &pb);
        check(isinf(pa) != 0 && pb == 1.0f, "inf exponent gives inf, NaN exponent 1", 2.0, 0.0);
        tsg_fast_pow2f(1.0f, (float)INFINITY, 1e30f, &pa, &pb);
        check(pa == 1.0f && pb == 1.0f, "1^inf = 1^1e30 = 1", 1.0, 0.0);
        tsg_fast_pow2f(0.5f, (float)INFINITY, 1e30f, &pa, &pb);
        check(pa == 0.0f && pb == 0.0f, "0.5^inf = 0.5^1e30 = 0", 0.5, 0.0);
    }
}

static void step_with_beta(tsg_real_t beta)
{
    static const tsg_params_t base = TSG_PAPER_CASE1_PARAMS_INIT;
    tsg_params_t p = base;
    tsg_instance_t inst;
    tsg_real_t y[TSG_NY] = {TSG_R(0.01), TSG_R(-0.02)};
    tsg_real_t r[TSG_NX] = {TSG_R(0.5), TSG_R(-1.0), TSG_R(1.0001), TSG_R(-0.9999)};
    tsg_real_t v[TSG_NX] = {TSG_R(0.0), TSG_R(0.0), TSG_R(0.0), TSG_R(0.0)};
    tsg_real_t u[TSG_NU];
    int j;
    int k;
    int clean = 0;
    int flagged = 0;
    for (j = 0; j < TSG_NX; ++j) {
        p.beta[j] = beta;
    }
    p.alpha[1] = TSG_R(0.3); /* not a product of roots either */
    check(tsg_init(&inst, &p) == TSG_STATUS_OK, "tsg_init accepts a large beta", 0.0, (double)beta);
    for (k = 0; k < 200; ++k) {
        tsg_status_t st;
        r[0] = r[0] * TSG_R(1.05);
        r[1] = r[1] * TSG_R(0.93);
        st = tsg_step(&inst, y, r, v, u);
        if ((st & TSG_STATUS_ERR_MASK) == 0u) {
            ++clean;
        } else if ((st & TSG_STATUS_ERR_MASK) == TSG_STATUS_ERR_NUMERIC) {
            ++flagged;
        } else {
            check(0, "unexpected status", (double)k, (double)beta);
        }
    }
    check(clean + flagged == 200, "every step is clean or flagged as numeric", 0.0, (double)beta);
}

int main(void)
{
    sweep();
    step_with_beta(TSG_R(1e5));
    step_with_beta(TSG_R(1e30));
#ifndef TSG_USE_FLOAT
    step_with_beta(TSG_R(1e300)); /* rounds to inf in the fast pair's float arguments */
#endif
    printf("%u passed, %u failed\n", passed, failed);
    return failed == 0u ? 0 : 1;
}
