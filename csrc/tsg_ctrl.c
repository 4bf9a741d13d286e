/**
 * @file tsg_ctrl.c
 * @brief Fixed-step control law of tsgyro-rt (see tsg_ctrl.h and DESIGN.md section 6).
 *
 * The arithmetic order here is the contract with the numpy reference
 * (python/tsgyro_rt/reference.py): change one, change the other.
 */
#include "tsg_ctrl.h"

#include <math.h>
#include <stddef.h>

#ifdef TSG_USE_FLOAT
#define TSG_POW(a, b) powf((a), (b))
#define TSG_FABS(a) fabsf(a)
#else
#define TSG_POW(a, b) pow((a), (b))
#define TSG_FABS(a) fabs(a)
#endif

#define TSG_ZERO TSG_R(0)
#define TSG_ONE TSG_R(1)

/** @brief True when all n values are finite.
 *  @param[in] x values
 *  @param[in] n count
 *  @return 1 if every x[i] is finite, else 0 */
static int tsg_all_finite(const tsg_real_t *x, int n)
{
    int i;
    int ok = 1;
    for (i = 0; i < n; ++i) {
        if (!isfinite(x[i])) {
            ok = 0;
        }
    }
    return ok;
}

/** @brief Switching term eta*sig^alpha(s) + chi*sig^beta(s), with sig(0) = 0.
 *  @param[in] s     sliding variable
 *  @param[in] eta   gain of |s|^alpha
 *  @param[in] chi   gain of |s|^beta
 *  @param[in] alpha exponent in (0, 1)
 *  @param[in] beta  exponent > 1
 *  @return the switching term */
static tsg_real_t tsg_switching(tsg_real_t s, tsg_real_t eta, tsg_real_t chi, tsg_real_t alpha,
                                tsg_real_t beta)
{
    tsg_real_t a;
    tsg_real_t g;
    if (s == TSG_ZERO) {
        return TSG_ZERO;
    }
    a = TSG_FABS(s);
    g = eta * TSG_POW(a, alpha) + chi * TSG_POW(a, beta);
    return (s > TSG_ZERO) ? g : -g;
}

tsg_status_t tsg_init(tsg_instance_t *inst, const tsg_params_t *params)
{
    int j;
    int ok;
    if (inst == NULL || params == NULL) {
        return TSG_STATUS_ERR_ARG;
    }
    inst->params = NULL;
    ok = tsg_all_finite(&params->A[0][0][0], TSG_NR * TSG_NX * TSG_NX) &&
         tsg_all_finite(&params->L[0][0][0], TSG_NR * TSG_NX * TSG_NY) &&
         tsg_all_finite(&params->inv_xmax2, 1) && tsg_all_finite(&params->inv_ymax2, 1) &&
         tsg_all_finite(params->eta, TSG_NX) && tsg_all_finite(params->chi, TSG_NX) &&
         tsg_all_finite(params->alpha, TSG_NX) && tsg_all_finite(params->beta, TSG_NX) &&
         tsg_all_finite(&params->ad, 1) && tsg_all_finite(&params->bd, 1) &&
         tsg_all_finite(&params->h, 1) && tsg_all_finite(params->u_max, TSG_NU);
    if (!ok || !(params->h > TSG_ZERO) || !(params->ad >= TSG_ZERO) || !(params->ad <= TSG_ONE) ||
        !(params->inv_xmax2 > TSG_ZERO) || !(params->inv_ymax2 > TSG_ZERO)) {
        return TSG_STATUS_ERR_ARG;
    }
    for (j = 0; j < TSG_NX; ++j) {
        if (!(params->alpha[j] > TSG_ZERO) || !(params->alpha[j] < TSG_ONE) ||
            !(params->beta[j] > TSG_ONE)) {
            return TSG_STATUS_ERR_ARG;
        }
    }
    for (j = 0; j < TSG_NU; ++j) {
        if (params->u_max[j] < TSG_ZERO) {
            return TSG_STATUS_ERR_ARG;
        }
    }
    inst->params = params;
    return tsg_reset(inst, NULL);
}

tsg_status_t tsg_reset(tsg_instance_t *inst, const tsg_real_t xhat0[TSG_NX])
{
    int j;
    if (inst == NULL || inst->params == NULL) {
        return TSG_STATUS_ERR_ARG;
    }
    if (xhat0 != NULL && !tsg_all_finite(xhat0, TSG_NX)) {
        return TSG_STATUS_ERR_INPUT;
    }
    for (j = 0; j < TSG_NX; ++j) {
        inst->xhat[j] = (xhat0 != NULL) ? xhat0[j] : TSG_ZERO;
    }
    for (j = 0; j < TSG_NY; ++j) {
        inst->lhat[j] = TSG_ZERO;
    }
    return TSG_STATUS_OK;
}

tsg_status_t tsg_step(tsg_instance_t *inst, const tsg_real_t y[TSG_NY], const tsg_real_t r[TSG_NX],
                      const tsg_real_t v[TSG_NX], tsg_real_t u[TSG_NU])
{
    const tsg_params_t *p;
    tsg_status_t st = TSG_STATUS_OK;
    tsg_real_t sx;
    tsg_real_t sy;
    tsg_real_t w[TSG_NR];
    tsg_real_t ey[TSG_NY];
    tsg_real_t f[TSG_NX];
    tsg_real_t uk[TSG_NU];
    tsg_real_t xn[TSG_NX];
    tsg_real_t ln[TSG_NY];
    int i;
    int j;

    if (inst == NULL || inst->params == NULL || y == NULL || r == NULL || v == NULL || u == NULL) {
        return TSG_STATUS_ERR_ARG;
    }
    p = inst->params;
    if (!tsg_all_finite(y, TSG_NY) || !tsg_all_finite(r, TSG_NX) || !tsg_all_finite(v, TSG_NX)) {
        for (j = 0; j < TSG_NU; ++j) {
            u[j] = TSG_ZERO;
        }
        return TSG_STATUS_ERR_INPUT;
    }

    /* T-S weights of the measured positions, premises clamped to the sector */
    sx = y[0] * y[0] * p->inv_xmax2;
    sy = y[1] * y[1] * p->inv_ymax2;
    if (sx > TSG_ONE) {
        sx = TSG_ONE;
        st |= TSG_STATUS_CLAMP_X;
    }
    if (sy > TSG_ONE) {
        sy = TSG_ONE;
        st |= TSG_STATUS_CLAMP_Y;
    }
    w[0] = sx * sy;
    w[1] = (TSG_ONE - sx) * sy;
    w[2] = sx * (TSG_ONE - sy);
    w[3] = (TSG_ONE - sx) * (TSG_ONE - sy);

    ey[0] = y[0] - inst->xhat[0];
    ey[1] = y[1] - inst->xhat[1];

    /* f = sum_i w_i (A_i xhat + L_i ey) + E lhat */
    for (j = 0; j < TSG_NX; ++j) {
        tsg_real_t acc = TSG_ZERO;
        for (i = 0; i < TSG_NR; ++i) {
            const tsg_real_t *a = p->A[i][j];
            const tsg_real_t *l = p->L[i][j];
            tsg_real_t row = a[0] * inst->xhat[0] + a[1] * inst->xhat[1] + a[2] * inst->xhat[2] +
                             a[3] * inst->xhat[3] + l[0] * ey[0] + l[1] * ey[1];
            acc = acc + w[i] * row;
        }
        f[j] = acc;
    }
    f[2] = f[2] + inst->lhat[0];
    f[3] = f[3] + inst->lhat[1];

    /* u = v - f + eta sig^alpha(s) + chi sig^beta(s), s = r - xhat */
    for (j = 0; j < TSG_NU; ++j) {
        tsg_real_t s = r[j] - inst->xhat[j];
        uk[j] = (v[j] - f[j]) + tsg_switching(s, p->eta[j], p->chi[j], p->alpha[j], p->beta[j]);
        if (p->u_max[j] > TSG_ZERO) {
            if (uk[j] > p->u_max[j]) {
                uk[j] = p->u_max[j];
                st |= TSG_STATUS_SATURATED;
            } else if (uk[j] < -p->u_max[j]) {
                uk[j] = -p->u_max[j];
                st |= TSG_STATUS_SATURATED;
            } else {
                /* inside the limits */
            }
        }
    }

    /* observer (forward Euler) and DOB filter (exact ZOH) */
    for (j = 0; j < TSG_NX; ++j) {
        xn[j] = inst->xhat[j] + p->h * (f[j] + uk[j]);
    }
    ln[0] = p->ad * inst->lhat[0] + p->bd * ey[0];
    ln[1] = p->ad * inst->lhat[1] + p->bd * ey[1];

    if (!tsg_all_finite(uk, TSG_NU) || !tsg_all_finite(xn, TSG_NX) || !tsg_all_finite(ln, TSG_NY)) {
        for (j = 0; j < TSG_NU; ++j) {
            u[j] = TSG_ZERO;
        }
        return TSG_STATUS_ERR_NUMERIC;
    }
    for (j = 0; j < TSG_NX; ++j) {
        inst->xhat[j] = xn[j];
        u[j] = uk[j];
    }
    inst->lhat[0] = ln[0];
    inst->lhat[1] = ln[1];
    return st;
}
