/**
 * @file tsg_vector_replay.c
 * @brief Runs the golden vectors through the core and prints "N passed, N failed".
 *
 * Host or target test program (uses stdio; not part of the firmware sources).
 * Build, e.g. on the host:
 *   cc -std=c99 -Icsrc -Icsrc/host -IDIR csrc/tsg_ctrl.c csrc/host/tsg_vector_replay.c DIR/tsg_vectors.c -lm
 * Pass criterion per vector: equal status, and for each of u, xhat, lhat
 *   max|got - want| <= TSG_VEC_RTOL * scale,
 * where scale (from the generator) is the magnitude of the terms summed into that
 * quantity: a rounding-error bound scales with it, not with the (possibly
 * cancelled) result. Defaults: RTOL 0 (bit-exact) for double, 1e-5 for float
 * (-DTSG_USE_FLOAT, about 170 float ulps of the terms);
 * override with -DTSG_VEC_RTOL=... for a target whose libm pow differs.
 * Exit code 0 when every vector passes.
 */
#include <math.h>
#include <stdio.h>

#include "tsg_vectors.h"

#ifndef TSG_VEC_RTOL
#ifdef TSG_USE_FLOAT
#define TSG_VEC_RTOL 1e-5
#else
#define TSG_VEC_RTOL 0.0
#endif
#endif
/** @brief Scaled check of n values.
 *  @param[in]  got   computed values
 *  @param[in]  want  expected values
 *  @param[in]  n     count
 *  @param[in]  scale magnitude of the terms behind the values
 *  @param[out] err   max|got - want| / scale (0 when equal)
 *  @return 1 if max|got - want| <= TSG_VEC_RTOL * scale */
static int close_enough(const tsg_real_t *got, const tsg_real_t *want, int n, tsg_real_t scale, double *err)
{
    double dmax = 0.0;
    int i;
    for (i = 0; i < n; ++i) {
        double d = fabs((double)got[i] - (double)want[i]);
        if (!(d <= dmax)) {
            dmax = d; /* also catches NaN */
        }
    }
    *err = (dmax > 0.0) ? dmax / (double)scale : 0.0;
    return dmax <= TSG_VEC_RTOL * (double)scale;
}

int main(void)
{
    unsigned long k;
    unsigned long passed = 0;
    unsigned long failed = 0;
    double worst = 0.0;
    tsg_instance_t inst;
    if (tsg_init(&inst, &tsg_vector_params) != TSG_STATUS_OK) {
        printf("tsg_init failed: invalid parameters\n0 passed, %lu failed\n", tsg_vector_count);
        return 1;
    }
    for (k = 0; k < tsg_vector_count; ++k) {
        const tsg_vector_t *t = &tsg_vectors[k];
        tsg_real_t u[TSG_NU_MAX] = {(tsg_real_t)0, (tsg_real_t)0, (tsg_real_t)0, (tsg_real_t)0};
        const int nu = (tsg_vector_params.actuation == TSG_ACTUATION_FORCE) ? 2 : TSG_NU; /* entries tsg_step writes */
        tsg_status_t st;
        double e1;
        double e2;
        double e3;
        int j;
        int ok;
        for (j = 0; j < TSG_NX; ++j) {
            inst.xhat[j] = t->xhat_in[j];
        }
        for (j = 0; j < TSG_NY; ++j) {
            inst.lhat[j] = t->lhat_in[j];
        }
        st = tsg_step(&inst, t->y, t->r, t->v, u);
        ok = close_enough(u, t->u, nu, t->scale[0], &e1);
        ok = close_enough(inst.xhat, t->xhat, TSG_NX, t->scale[1], &e2) && ok;
        ok = close_enough(inst.lhat, t->lhat, TSG_NY, t->scale[2], &e3) && ok;
        ok = ok && (st == t->status);
        if (e1 > worst) worst = e1;
        if (e2 > worst) worst = e2;
        if (e3 > worst) worst = e3;
        if (ok) {
            ++passed;
        } else {
            ++failed;
            if (failed <= 10) {
                printf("vector %lu FAILED: status %u (want %u), errors u %.3g xhat %.3g lhat %.3g\n", k,
                       (unsigned)st, (unsigned)t->status, e1, e2, e3);
            }
        }
    }
    printf("design %s, %s build, tolerance %g: worst scaled error %.3g\n", tsg_vector_design,
           sizeof(tsg_real_t) == sizeof(double) ? "double" : "float", (double)TSG_VEC_RTOL, worst);
    printf("%lu passed, %lu failed\n", passed, failed);
    return failed == 0 ? 0 : 1;
}
