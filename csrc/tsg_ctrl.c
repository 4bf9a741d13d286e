/**
 * @file tsg_ctrl.c
 * @brief Fixed-step control law of tsgyro-rt (see tsg_ctrl.h and DESIGN.md section 6).
 *
 * The arithmetic order here is the contract with the numpy reference
 * (python/tsgyro_rt/reference.py, whose docstring spells it out): change one,
 * change the other. tsg_init() derives the evaluation plan (tsg_plan_t); the
 * step computes the switching terms first (the libm calls, while few values are
 * live), then the bilinear blend of the rule matrices, u, xhat and lhat.
 */
#include "tsg_ctrl.h"

#include <stddef.h>

#include "tsg_checks.h"
#include "tsg_math.h"

#if defined(TSG_FAST_POW) && !defined(TSG_SPECIALIZED_STEP)
#include "tsg_fastmath.h"
#endif

/** @brief Finiteness probe of n values (branch-free: x - x is 0 for finite x, NaN otherwise).
 *  @param[in] x values
 *  @param[in] n count
 *  @return 0 if every x[i] is finite, else NaN (test with z == z) */
static tsg_real_t tsg_nan_probe(const tsg_real_t *x, int n)
{
    int i;
    tsg_real_t z = TSG_ZERO;
    for (i = 0; i < n; ++i) {
        z = z + (x[i] - x[i]);
    }
    return z;
}

/** @brief Plans |s|^e: the factors of a product of |s| and its square roots, if e allows.
 *
 *  e = q + b2/2 + b1/4 + b0/8 (a multiple of 1/8 below 4) with at most 4 factors
 *  (q times |s|, then sqrt|s| if b2, |s|^(1/4) if b1, |s|^(1/8) if b0) is evaluated as that
 *  product; any other e as exp2(e log2|s|).
 *  @param[in]  e   exponent
 *  @param[out] idx 4 factor indices into {1, |s|, |s|^(1/2), |s|^(1/4), |s|^(1/8)}, padded with 0
 *  @return square roots the product needs (0..3), or -1 for the exp2/log2 evaluation */
static int tsg_plan_power(tsg_real_t e, uint8_t idx[4])
{
    tsg_real_t n8;
    unsigned n;
    unsigned q;
    int k = 0;
    int roots = 0;
    idx[0] = 0u;
    idx[1] = 0u;
    idx[2] = 0u;
    idx[3] = 0u;
    if (!(e > TSG_ZERO) || !(e < TSG_R(4))) {
        return -1;
    }
    n8 = e * TSG_R(8);
    n = (unsigned)n8;
    if ((tsg_real_t)n != n8) {
        return -1;
    }
    q = n >> 3; /* 0..3 copies of |s| (written out: a loop here becomes a memset call) */
    if (q >= 1u) {
        idx[k] = 1u;
        ++k;
    }
    if (q >= 2u) {
        idx[k] = 1u;
        ++k;
    }
    if (q >= 3u) {
        idx[k] = 1u;
        ++k;
    }
    if ((n & 4u) != 0u) { /* k <= 3 here: q <= 3 */
        idx[k] = 2u;
        ++k;
        roots = 1;
    }
    if ((n & 2u) != 0u) {
        if (k == 4) {
            return -1;
        }
        idx[k] = 3u;
        ++k;
        roots = 2;
    }
    if ((n & 1u) != 0u) {
        if (k == 4) {
            return -1;
        }
        idx[k] = 4u; /* the last factor: k is not needed further */
        roots = 3;
    }
    return roots;
}

#ifndef TSG_SPECIALIZED_STEP
/** @brief Switching term eta*sig^alpha(s) + chi*sig^beta(s) of state j, with sig(0) = 0.
 *
 *  Exponents planned as products (tsg_plan_power) multiply |s| and its square roots,
 *  ((F[i0] * F[i1]) * F[i2]) * F[i3]; the others are exp2(e log2|s|), one log2 per state, or,
 *  with TSG_FAST_POW, tsg_fast_pow2f() of the float-rounded |s|, alpha and beta.
 *  @param[in] s  sliding variable
 *  @param[in] p  parameters
 *  @param[in] pl plan
 *  @param[in] j  state index
 *  @return the switching term */
static inline tsg_real_t tsg_switching(tsg_real_t s, const tsg_params_t *p, const tsg_plan_t *pl, int j)
{
    tsg_real_t fac[5];
    tsg_real_t lg = TSG_ZERO; /* log2|s|; with TSG_FAST_POW: |s|^alpha of the fast pair */
#ifdef TSG_FAST_POW
    tsg_real_t lb = TSG_ZERO; /* |s|^beta of the fast pair */
#endif
    tsg_real_t pa;
    tsg_real_t pb;
    tsg_real_t g;
    const uint8_t *ia = pl->pw_idx[j][0];
    const uint8_t *ib = pl->pw_idx[j][1];
    unsigned kind = pl->pw_kind[j];
    if (s == TSG_ZERO) {
        return TSG_ZERO;
    }
    fac[0] = TSG_ONE;
    fac[1] = TSG_FABS(s);
    fac[2] = ((kind & 0x04u) != 0u) ? TSG_SQRT(fac[1]) : TSG_ONE;
    fac[3] = ((kind & 0x08u) != 0u) ? TSG_SQRT(fac[2]) : TSG_ONE;
    fac[4] = ((kind & 0x10u) != 0u) ? TSG_SQRT(fac[3]) : TSG_ONE;
#ifdef TSG_FAST_POW
    /* exponents that are not products of roots: the fast float pair (one log2, two exp2,
     * max relative error 4e-7, docs/verification.md "Fast sig^alpha (float)"); in a double build
     * (tests only) the arguments are rounded to float and the float results used as they are */
    if ((kind & 0x03u) != 0u) {
        float fa;
        float fb;
        tsg_fast_pow2f((float)fac[1], (float)p->alpha[j], (float)p->beta[j], &fa, &fb);
        lg = (tsg_real_t)fa;
        lb = (tsg_real_t)fb;
    }
    pa = ((kind & 0x01u) != 0u) ? lg : ((fac[ia[0]] * fac[ia[1]]) * fac[ia[2]]) * fac[ia[3]];
    pb = ((kind & 0x02u) != 0u) ? lb : ((fac[ib[0]] * fac[ib[1]]) * fac[ib[2]]) * fac[ib[3]];
#else
    if ((kind & 0x03u) != 0u) {
        lg = TSG_LOG2(fac[1]);
    }
    pa = ((kind & 0x01u) != 0u) ? TSG_EXP2(p->alpha[j] * lg) : ((fac[ia[0]] * fac[ia[1]]) * fac[ia[2]]) * fac[ia[3]];
    pb = ((kind & 0x02u) != 0u) ? TSG_EXP2(p->beta[j] * lg) : ((fac[ib[0]] * fac[ib[1]]) * fac[ib[2]]) * fac[ib[3]];
#endif
    g = (p->eta[j] * pa) + (p->chi[j] * pb);
    return (s > TSG_ZERO) ? g : -g;
}

#endif /* !TSG_SPECIALIZED_STEP */

/** @brief Derives the blend plan of the rule matrices (see tsg_plan_t).
 *  @param[out] plan the plan
 *  @param[in]  p    parameters */
static void tsg_make_plan(tsg_plan_t *plan, const tsg_params_t *p)
{
    int j;
    int k;
    int n = 0;
    for (j = 0; j < TSG_NX; ++j) {
        for (k = 0; k < TSG_NX; ++k) {
            tsg_real_t cx = p->A[2][j][k] - p->A[3][j][k];
            tsg_real_t cy = p->A[1][j][k] - p->A[3][j][k];
            tsg_real_t cxy = (p->A[0][j][k] - p->A[1][j][k]) - cx;
            if ((cx != TSG_ZERO) || (cy != TSG_ZERO) || (cxy != TSG_ZERO)) {
                plan->a_c[n][0] = cx;
                plan->a_c[n][1] = cy;
                plan->a_c[n][2] = cxy;
                int pos = (j * TSG_NX) + k;
                plan->a_idx[n] = (uint8_t)pos;
                ++n;
            }
        }
        for (k = 0; k < TSG_NY; ++k) {
            plan->l_c[0][j][k] = p->L[2][j][k] - p->L[3][j][k];
            plan->l_c[1][j][k] = p->L[1][j][k] - p->L[3][j][k];
            plan->l_c[2][j][k] = (p->L[0][j][k] - p->L[1][j][k]) - plan->l_c[0][j][k];
        }
    }
    for (j = 0; j < TSG_NY; ++j) {
        for (k = 0; k < TSG_NY; ++k) {
            plan->m_c[0][j][k] = p->M[2][j][k] - p->M[3][j][k];
            plan->m_c[1][j][k] = p->M[1][j][k] - p->M[3][j][k];
            plan->m_c[2][j][k] = (p->M[0][j][k] - p->M[1][j][k]) - plan->m_c[0][j][k];
        }
    }
    plan->a_n = (uint8_t)n;
    for (j = 0; j < TSG_NX; ++j) {
        int ra = tsg_plan_power(p->alpha[j], plan->pw_idx[j][0]);
        int rb = tsg_plan_power(p->beta[j], plan->pw_idx[j][1]);
        int roots = (ra > rb) ? ra : rb;
        unsigned kind = 0u;
        kind |= (ra < 0) ? 0x01u : 0u;
        kind |= (rb < 0) ? 0x02u : 0u;
        kind |= (roots >= 1) ? 0x04u : 0u;
        kind |= (roots >= 2) ? 0x08u : 0u;
        kind |= (roots >= 3) ? 0x10u : 0u;
        plan->pw_kind[j] = (uint8_t)kind;
    }
    plan->limited = 0u;
    for (j = 0; j < tsg_input_count(p); ++j) {
        if (p->u_max[j] > TSG_ZERO) {
            plan->limited = 1u;
        }
    }
}

#ifdef TSG_SPECIALIZED_STEP
/** @brief Equality of n values (a specialized step runs only with the constants it was generated for).
 *  @param[in] x values
 *  @param[in] y values
 *  @param[in] n count
 *  @return 1 if x[i] == y[i] for every i, else 0 */
static int tsg_same(const tsg_real_t *x, const tsg_real_t *y, int n)
{
    int i;
    int same = 1;
    for (i = 0; i < n; ++i) {
        if (x[i] != y[i]) {
            same = 0;
        }
    }
    return same;
}

/** @brief Whether two parameter sets hold the same constants.
 *  @param[in] a parameters
 *  @param[in] b parameters
 *  @return 1 if every field is equal, else 0 */
static int tsg_params_equal(const tsg_params_t *a, const tsg_params_t *b)
{
    int same = tsg_same(&a->A[0][0][0], &b->A[0][0][0], TSG_NR * TSG_NX * TSG_NX);
    same &= tsg_same(&a->L[0][0][0], &b->L[0][0][0], TSG_NR * TSG_NX * TSG_NY);
    same &= tsg_same(&a->inv_xmax2, &b->inv_xmax2, 1);
    same &= tsg_same(&a->inv_ymax2, &b->inv_ymax2, 1);
    same &= tsg_same(a->eta, b->eta, TSG_NX);
    same &= tsg_same(a->chi, b->chi, TSG_NX);
    same &= tsg_same(a->alpha, b->alpha, TSG_NX);
    same &= tsg_same(a->beta, b->beta, TSG_NX);
    same &= tsg_same(&a->ad, &b->ad, 1);
    same &= tsg_same(&a->bd, &b->bd, 1);
    same &= tsg_same(&a->h, &b->h, 1);
    same &= tsg_same(a->u_max, b->u_max, TSG_NU);
    same &= (a->actuation == b->actuation) ? 1 : 0;
    same &= tsg_same(a->lam, b->lam, TSG_NY);
    same &= (a->dob_method == b->dob_method) ? 1 : 0;
    same &= tsg_same(&a->M[0][0][0], &b->M[0][0][0], TSG_NR * TSG_NY * TSG_NY);
    return same;
}
#endif /* TSG_SPECIALIZED_STEP */

tsg_status_t tsg_init(tsg_instance_t *inst, const tsg_params_t *params)
{
    int j;
    int nu;
    tsg_real_t z;
    if ((inst == NULL) || (params == NULL)) {
        return TSG_STATUS_ERR_ARG;
    }
    inst->params = NULL;
    z = tsg_nan_probe(&params->A[0][0][0], TSG_NR * TSG_NX * TSG_NX);
    z = z + tsg_nan_probe(&params->L[0][0][0], TSG_NR * TSG_NX * TSG_NY);
    z = z + tsg_nan_probe(&params->inv_xmax2, 1);
    z = z + tsg_nan_probe(&params->inv_ymax2, 1);
    z = z + tsg_nan_probe(params->eta, TSG_NX);
    z = z + tsg_nan_probe(params->chi, TSG_NX);
    z = z + tsg_nan_probe(params->alpha, TSG_NX);
    z = z + tsg_nan_probe(params->beta, TSG_NX);
    z = z + tsg_nan_probe(&params->ad, 1);
    z = z + tsg_nan_probe(&params->bd, 1);
    z = z + tsg_nan_probe(&params->h, 1);
    z = z + tsg_nan_probe(params->u_max, TSG_NU);
    z = z + tsg_nan_probe(params->lam, TSG_NY);
    z = z + tsg_nan_probe(&params->M[0][0][0], TSG_NR * TSG_NY * TSG_NY);
    if (!(z == z) || !(params->h > TSG_ZERO) || !(params->ad >= TSG_ZERO) || !(params->ad <= TSG_ONE) ||
        !(params->inv_xmax2 > TSG_ZERO) || !(params->inv_ymax2 > TSG_ZERO)) {
        return TSG_STATUS_ERR_ARG;
    }
    if (params->actuation == TSG_ACTUATION_FORCE) {
        if (!(params->lam[0] > TSG_ZERO) || !(params->lam[1] > TSG_ZERO)) {
            return TSG_STATUS_ERR_ARG;
        }
    } else if (params->actuation != TSG_ACTUATION_PAPER) {
        return TSG_STATUS_ERR_ARG;
    } else {
        /* paper mode: lam is not used */
    }
    if ((params->dob_method != TSG_DOB_PAPER) && (params->dob_method != TSG_DOB_AUGMENTED)) {
        return TSG_STATUS_ERR_ARG;
    }
    nu = tsg_input_count(params);
    for (j = 0; j < nu; ++j) {
        if (!(params->alpha[j] > TSG_ZERO) || !(params->alpha[j] < TSG_ONE) || !(params->beta[j] > TSG_ONE)) {
            return TSG_STATUS_ERR_ARG;
        }
    }
    for (j = 0; j < nu; ++j) {
        if (params->u_max[j] < TSG_ZERO) {
            return TSG_STATUS_ERR_ARG;
        }
    }
#ifdef TSG_SPECIALIZED_STEP
    if (tsg_params_equal(params, tsg_specialized_params()) == 0) {
        return TSG_STATUS_ERR_ARG;
    }
#endif
    tsg_make_plan(&inst->plan, params);
    inst->params = params;
    return tsg_reset(inst, NULL);
}

tsg_status_t tsg_reset(tsg_instance_t *inst, const tsg_real_t xhat0[TSG_NX])
{
    int j;
    if ((inst == NULL) || (inst->params == NULL)) {
        return TSG_STATUS_ERR_ARG;
    }
    if (xhat0 != NULL) {
        tsg_real_t z = tsg_nan_probe(xhat0, TSG_NX);
        if (!(z == z)) {
            return TSG_STATUS_ERR_INPUT;
        }
    }
    for (j = 0; j < TSG_NX; ++j) {
        inst->xhat[j] = (xhat0 != NULL) ? xhat0[j] : TSG_ZERO;
    }
    for (j = 0; j < TSG_NY; ++j) {
        inst->lhat[j] = TSG_ZERO;
    }
    return TSG_STATUS_OK;
}

#ifndef TSG_SPECIALIZED_STEP
tsg_status_t tsg_step(tsg_instance_t *inst, const tsg_real_t y[TSG_NY], const tsg_real_t r[TSG_NX],
                      const tsg_real_t v[TSG_NX], tsg_real_t u[TSG_NU])
{
    const tsg_params_t *p;
    const tsg_plan_t *pl;
    tsg_status_t st = TSG_STATUS_OK;
    tsg_real_t z;
    tsg_real_t sx;
    tsg_real_t sy;
    tsg_real_t sxy;
    tsg_real_t sv[TSG_NX]; /* sliding variables: s (paper mode), sigma in entries 0, 1 (force mode) */
    tsg_real_t g[TSG_NX]; /* switching terms */
    tsg_real_t f[TSG_NX];
    tsg_real_t ey0;
    tsg_real_t ey1;
    tsg_real_t un[TSG_NU];
    tsg_real_t xn[TSG_NX];
    tsg_real_t ln0;
    tsg_real_t ln1;
    unsigned e;
    int j;
    int nu;

    st = tsg_check_step_args(inst, y, r, v, u);
    if (st != TSG_STATUS_OK) {
        return st;
    }
    p = inst->params;
    pl = &inst->plan;
    nu = tsg_input_count(p);
    st = tsg_check_step_inputs_n(y, r, v, u, nu);
    if (st != TSG_STATUS_OK) {
        return st;
    }

    /* switching terms first, while few values are live across the libm calls; paper mode:
     * s = r - xhat (4), force mode: sigma = (r_v - xhat_v) + lam (r_p - xhat_p) (2) */
    for (j = 0; j < TSG_NX; ++j) {
        sv[j] = r[j] - inst->xhat[j];
    }
    if (p->actuation == TSG_ACTUATION_FORCE) {
        sv[0] = (r[2] - inst->xhat[2]) + (p->lam[0] * sv[0]);
        sv[1] = (r[3] - inst->xhat[3]) + (p->lam[1] * sv[1]);
    }
    for (j = 0; j < nu; ++j) { /* one call site: tsg_switching stays inlined */
        g[j] = tsg_switching(sv[j], p, pl, j);
    }

    /* premises of the measured positions, clamped to the sector */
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
    sxy = sx * sy;
    ey0 = y[0] - inst->xhat[0];
    ey1 = y[1] - inst->xhat[1];

    /* f = sum_i w_i (A_i xhat + L_i ey) + E lhat, blended as M_4 + sx Mx + sy My + sxy Mxy:
     * the entries of A that differ between rules, then rule 4's rows of A, then the blended L */
    f[0] = TSG_ZERO;
    f[1] = TSG_ZERO;
    f[2] = TSG_ZERO;
    f[3] = TSG_ZERO;
    for (e = 0; e < (unsigned)pl->a_n; ++e) {
        const tsg_real_t *c = pl->a_c[e];
        unsigned jk = pl->a_idx[e];
        unsigned row = jk / (unsigned)TSG_NX;
        unsigned col = jk % (unsigned)TSG_NX;
        f[row] = f[row] + ((((sx * c[0]) + (sy * c[1])) + (sxy * c[2])) * inst->xhat[col]);
    }
    for (j = 0; j < TSG_NX; ++j) {
        const tsg_real_t *a = p->A[TSG_NR - 1][j];
        const tsg_real_t *l = p->L[TSG_NR - 1][j];
        const tsg_real_t *xh = inst->xhat;
        tsg_real_t l0 = ((l[0] + (sx * pl->l_c[0][j][0])) + (sy * pl->l_c[1][j][0])) + (sxy * pl->l_c[2][j][0]);
        tsg_real_t l1 = ((l[1] + (sx * pl->l_c[0][j][1])) + (sy * pl->l_c[1][j][1])) + (sxy * pl->l_c[2][j][1]);
        f[j] = (((((f[j] + (a[0] * xh[0])) + (a[1] * xh[1])) + (a[2] * xh[2])) + (a[3] * xh[3])) + (l0 * ey0)) +
               (l1 * ey1);
    }
    f[2] = f[2] + inst->lhat[0];
    f[3] = f[3] + inst->lhat[1];

    /* u = v - f + sign(s) (eta |s|^alpha + chi |s|^beta), in force mode
     * u = (v_v - f_v) + lam (v_p - f_p) + the same of sigma; saturation; observer (forward Euler) */
    if (p->actuation == TSG_ACTUATION_FORCE) {
        for (j = 0; j < 2; ++j) {
            un[j] = ((v[j + 2] - f[j + 2]) + (p->lam[j] * (v[j] - f[j]))) + g[j];
        }
    } else {
        for (j = 0; j < TSG_NU; ++j) {
            un[j] = (v[j] - f[j]) + g[j];
        }
    }
    if (pl->limited != 0u) {
        for (j = 0; j < nu; ++j) {
            if (p->u_max[j] > TSG_ZERO) {
                if (un[j] > p->u_max[j]) {
                    un[j] = p->u_max[j];
                    st |= TSG_STATUS_SATURATED;
                } else if (un[j] < -p->u_max[j]) {
                    un[j] = -p->u_max[j];
                    st |= TSG_STATUS_SATURATED;
                } else {
                    /* inside the limits */
                }
            }
        }
    }
    if (p->actuation == TSG_ACTUATION_FORCE) { /* B = [0; I2]: the forces act on the velocity rows only */
        xn[0] = inst->xhat[0] + (p->h * f[0]);
        xn[1] = inst->xhat[1] + (p->h * f[1]);
        xn[2] = inst->xhat[2] + (p->h * (f[2] + un[0]));
        xn[3] = inst->xhat[3] + (p->h * (f[3] + un[1]));
        un[2] = TSG_ZERO; /* not an input: 0 keeps the finiteness probe below one expression */
        un[3] = TSG_ZERO;
    } else {
        for (j = 0; j < TSG_NX; ++j) {
            xn[j] = inst->xhat[j] + (p->h * (f[j] + un[j]));
        }
    }
    if (p->dob_method == TSG_DOB_AUGMENTED) {
        /* augmented observer: dhat+ = dhat + h sum_i w_i M_i ey, M blended as L */
        const tsg_real_t *m0 = p->M[TSG_NR - 1][0];
        const tsg_real_t *m1 = p->M[TSG_NR - 1][1];
        tsg_real_t m00 = ((m0[0] + (sx * pl->m_c[0][0][0])) + (sy * pl->m_c[1][0][0])) + (sxy * pl->m_c[2][0][0]);
        tsg_real_t m01 = ((m0[1] + (sx * pl->m_c[0][0][1])) + (sy * pl->m_c[1][0][1])) + (sxy * pl->m_c[2][0][1]);
        tsg_real_t m10 = ((m1[0] + (sx * pl->m_c[0][1][0])) + (sy * pl->m_c[1][1][0])) + (sxy * pl->m_c[2][1][0]);
        tsg_real_t m11 = ((m1[1] + (sx * pl->m_c[0][1][1])) + (sy * pl->m_c[1][1][1])) + (sxy * pl->m_c[2][1][1]);
        ln0 = inst->lhat[0] + (p->h * ((m00 * ey0) + (m01 * ey1)));
        ln1 = inst->lhat[1] + (p->h * ((m10 * ey0) + (m11 * ey1)));
    } else {
        /* DOB filter (exact ZOH) */
        ln0 = (p->ad * inst->lhat[0]) + (p->bd * ey0);
        ln1 = (p->ad * inst->lhat[1]) + (p->bd * ey1);
    }

    /* finite results (a non-finite u makes xhat non-finite too, but u is checked as well) */
    z = (((((((((un[0] - un[0]) + (un[1] - un[1])) + (un[2] - un[2])) + (un[3] - un[3])) + (xn[0] - xn[0])) +
            (xn[1] - xn[1])) + (xn[2] - xn[2])) + (xn[3] - xn[3])) + (ln0 - ln0)) + (ln1 - ln1);
    if (!(z == z)) {
        tsg_zero_u_n(u, nu);
        return TSG_STATUS_ERR_NUMERIC;
    }
    for (j = 0; j < TSG_NX; ++j) {
        inst->xhat[j] = xn[j];
    }
    u[0] = un[0]; /* written out: a loop over nu here becomes a memcpy call */
    u[1] = un[1];
    if (nu > 2) {
        u[2] = un[2];
        u[3] = un[3];
    }
    inst->lhat[0] = ln0;
    inst->lhat[1] = ln1;
    return st;
}
#endif /* !TSG_SPECIALIZED_STEP */
