/**
 * @file tsg_fuzz.c
 * @brief libFuzzer target of the control step: arbitrary bytes -> valid parameters, state, inputs.
 *
 * The parameters are mapped into their valid ranges (so tsg_init must accept them), in
 * either actuation mode (paper: 4 inputs; force: 2, lam in (0, 100)) and either DOB
 * (paper filter; augmented: M in [-1e8, 1e8]);
 * the initial estimate and the step inputs are raw IEEE bit patterns (NaN, Inf,
 * subnormals, huge values included). Invariants checked after every call:
 *   - an error status means u == 0 on the nu inputs and the state is bit-for-bit unchanged;
 *   - otherwise u, xhat and lhat are all finite;
 *   - the entries of u past nu are never written.
 * A violation traps. Build (see tests/test_firmware.py):
 *   clang -g -O1 -fsanitize=fuzzer,address,undefined -Icsrc tests/c/tsg_fuzz.c csrc/tsg_ctrl.c -lm
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "tsg_ctrl.h"

typedef struct {
    const uint8_t *p;
    size_t n;
} src_t;

static uint32_t take_u32(src_t *s)
{
    uint32_t v = 0;
    size_t k = s->n < 4 ? s->n : 4;
    memcpy(&v, s->p, k);
    s->p += k;
    s->n -= k;
    return v;
}

static tsg_real_t take_raw(src_t *s)
{
    tsg_real_t v = 0;
    size_t k = s->n < sizeof v ? s->n : sizeof v;
    memcpy(&v, s->p, k);
    s->p += k;
    s->n -= k;
    return v;
}

/* uniform in [lo, hi] */
static tsg_real_t take_range(src_t *s, double lo, double hi)
{
    double u = (double)take_u32(s) / 4294967295.0;
    return (tsg_real_t)(lo + (hi - lo) * u);
}

/* uniform in the open interval (lo, hi) */
static tsg_real_t take_open(src_t *s, double lo, double hi)
{
    double u = ((double)take_u32(s) + 0.5) / 4294967296.0;
    tsg_real_t v = (tsg_real_t)(lo + (hi - lo) * u);
    if (!(v > (tsg_real_t)lo)) {
        v = (tsg_real_t)(lo + 0.5 * (hi - lo));
    }
    if (!(v < (tsg_real_t)hi)) {
        v = (tsg_real_t)(lo + 0.5 * (hi - lo));
    }
    return v;
}

static int all_finite(const tsg_real_t *x, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(x[i])) {
            return 0;
        }
    }
    return 1;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    src_t s = {data, size};
    tsg_params_t p;
    tsg_instance_t inst;
    tsg_real_t x0[TSG_NX];
    int i;
    int j;
    int k;
    int steps;
    int nu;

    for (i = 0; i < TSG_NR; ++i) {
        for (j = 0; j < TSG_NX; ++j) {
            for (k = 0; k < TSG_NX; ++k) {
                p.A[i][j][k] = take_range(&s, -2e4, 2e4);
            }
            for (k = 0; k < TSG_NY; ++k) {
                p.L[i][j][k] = take_range(&s, -1e4, 1e4);
            }
        }
    }
    p.inv_xmax2 = take_open(&s, 0.0, 10.0);
    p.inv_ymax2 = take_open(&s, 0.0, 10.0);
    for (j = 0; j < TSG_NX; ++j) {
        p.eta[j] = take_range(&s, 0.0, 100.0);
        p.chi[j] = take_range(&s, 0.0, 100.0);
        p.alpha[j] = take_open(&s, 0.0, 1.0);
        p.beta[j] = take_open(&s, 1.0, 3.0);
    }
    p.ad = take_range(&s, 0.0, 1.0);
    p.bd = take_range(&s, 0.0, 1e6);
    p.h = take_open(&s, 0.0, 1e-3);
    for (j = 0; j < TSG_NU; ++j) {
        p.u_max[j] = (take_u32(&s) & 1u) ? take_range(&s, 0.0, 1e5) : (tsg_real_t)0;
    }
    p.actuation = (take_u32(&s) & 1u) ? TSG_ACTUATION_FORCE : TSG_ACTUATION_PAPER;
    for (j = 0; j < TSG_NY; ++j) {
        p.lam[j] = (p.actuation == TSG_ACTUATION_FORCE) ? take_open(&s, 0.0, 100.0) : (tsg_real_t)0;
    }
    p.dob_method = (take_u32(&s) & 1u) ? TSG_DOB_AUGMENTED : TSG_DOB_PAPER;
    for (i = 0; i < TSG_NR; ++i) {
        for (j = 0; j < TSG_NY; ++j) {
            for (k = 0; k < TSG_NY; ++k) {
                p.M[i][j][k] = (p.dob_method == TSG_DOB_AUGMENTED) ? take_range(&s, -1e8, 1e8) : (tsg_real_t)0;
            }
        }
    }
    nu = (p.actuation == TSG_ACTUATION_FORCE) ? 2 : TSG_NU;
    if (tsg_init(&inst, &p) != TSG_STATUS_OK) {
        __builtin_trap(); /* every mapped parameter set is valid */
    }
    for (j = 0; j < TSG_NX; ++j) {
        x0[j] = take_raw(&s);
    }
    {
        tsg_instance_t before = inst;
        tsg_status_t st = tsg_reset(&inst, x0);
        if (st != TSG_STATUS_OK) {
            if (st != TSG_STATUS_ERR_INPUT || all_finite(x0, TSG_NX) || memcmp(&before, &inst, sizeof inst) != 0) {
                __builtin_trap();
            }
        }
    }
    steps = (int)(take_u32(&s) % 16u) + 1;
    for (k = 0; k < steps; ++k) {
        tsg_real_t y[TSG_NY];
        tsg_real_t r[TSG_NX];
        tsg_real_t v[TSG_NX];
        tsg_real_t u[TSG_NU_MAX];
        tsg_instance_t before;
        tsg_status_t st;
        for (j = 0; j < TSG_NU_MAX; ++j) {
            u[j] = (tsg_real_t)7;
        }
        for (j = 0; j < TSG_NY; ++j) {
            y[j] = take_raw(&s);
        }
        for (j = 0; j < TSG_NX; ++j) {
            r[j] = take_raw(&s);
            v[j] = take_raw(&s);
        }
        before = inst;
        st = tsg_step(&inst, y, r, v, u);
        if ((st & TSG_STATUS_ERR_MASK) != 0u) {
            if (memcmp(&before, &inst, sizeof inst) != 0) {
                __builtin_trap();
            }
            for (j = 0; j < nu; ++j) {
                if (u[j] != (tsg_real_t)0) {
                    __builtin_trap();
                }
            }
        } else if (!all_finite(u, nu) || !all_finite(inst.xhat, TSG_NX) || !all_finite(inst.lhat, TSG_NY)) {
            __builtin_trap();
        }
        for (j = nu; j < TSG_NU_MAX; ++j) {
            if (u[j] != (tsg_real_t)7) {
                __builtin_trap();
            }
        }
    }
    return 0;
}
