/**
 * @file tsg_sil.c
 * @brief Host-only SIL loop (see tsg_sil.h).
 */
#define _POSIX_C_SOURCE 199309L

#include "tsg_sil.h"

#include <math.h>

#include "tsg_clock.h"

/* The batched plant and the online metrics are compiled for AVX2 as well where the compiler
 * can dispatch on the CPU at load time (GNU ifunc), and the blocks of the plant for AVX-512
 * too (a block of TSG_SIL_LANES = 8 plants is one register per row): the same IEEE
 * operations in wider registers (no FMA contraction: -ffp-contract=off holds for every
 * clone), so the results do not depend on the clone that runs. The metrics' AVX-512 clone
 * was slower: it reads its 8 errors, stored as two 4-wide halves, as one 8-wide vector, which
 * stalls on the store forwarding. */
#if defined(__x86_64__) && defined(__linux__) && defined(__has_attribute)
#if __has_attribute(target_clones)
#define TSG_SIL_CLONES __attribute__((target_clones("avx2", "default")))
#define TSG_SIL_PLANT_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#define TSG_SIL_INLINE __attribute__((always_inline)) inline
#endif
#endif
/* Short loops over state rows, commands and coefficients that GCC's -O2 keeps: unrolled (no counters, no
 * address arithmetic; the same operations in the same order). */
#if defined(__GNUC__) && !defined(__clang__)
#define TSG_SIL_UNROLL _Pragma("GCC unroll 8")
#else
#define TSG_SIL_UNROLL
#endif
#ifndef TSG_SIL_CLONES
#define TSG_SIL_CLONES
#define TSG_SIL_PLANT_CLONES
#define TSG_SIL_INLINE inline
#endif

void tsg_plant_rhs(const tsg_plant_coef_t *c, const double X[4], const double u[4], const double d[2],
                   double dX[4])
{
    const double x = X[0];
    const double y = X[1];
    const double xd = X[2];
    const double yd = X[3];
    dX[0] = xd + u[0];
    dX[1] = yd + u[1];
    dX[2] = -c->a1 * xd - c->b1 * yd - c->c1 * x - c->d1 * y - c->e1 * (x * x * x) + u[2] + d[0];
    dX[3] = -c->a2 * yd - c->b2 * xd - c->c2 * y - c->d2 * x - c->e2 * (y * y * y) + u[3] + d[1];
}

/** @brief One RK4 step of the plant.
 *  @param[in]     c  coefficients
 *  @param[in,out] X  state
 *  @param[in]     u  input (held)
 *  @param[in]     d  disturbance at t, t + dt/2, t + dt (3 x 2)
 *  @param[in]     dt step */
static void rk4(const tsg_plant_coef_t *c, double X[4], const double u[4], const double *d, double dt)
{
    double k1[4];
    double k2[4];
    double k3[4];
    double k4[4];
    double t[4];
    int j;
    tsg_plant_rhs(c, X, u, &d[0], k1);
    for (j = 0; j < 4; ++j) {
        t[j] = X[j] + 0.5 * dt * k1[j];
    }
    tsg_plant_rhs(c, t, u, &d[2], k2);
    for (j = 0; j < 4; ++j) {
        t[j] = X[j] + 0.5 * dt * k2[j];
    }
    tsg_plant_rhs(c, t, u, &d[2], k3);
    for (j = 0; j < 4; ++j) {
        t[j] = X[j] + dt * k3[j];
    }
    tsg_plant_rhs(c, t, u, &d[4], k4);
    for (j = 0; j < 4; ++j) {
        X[j] = X[j] + (dt / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
    }
}

int tsg_sil_run(tsg_instance_t *inst, const tsg_sil_config_t *cfg, tsg_sil_state_t *st, size_t n,
                const tsg_real_t *r, const tsg_real_t *v, const double *noise, const double *dist,
                double *y_out, double *x_out, double *xhat_out, double *lhat_out, double *u_out, double *ua_out,
                uint32_t *status, int64_t *step_ns)
{
    size_t k;
    size_t stride;
    double dt;
    int64_t loop0;
    int j;
    int i;
    if (inst == NULL || cfg == NULL || st == NULL || cfg->substeps < 1 || !(cfg->h > 0.0)) {
        return -1;
    }
    loop0 = tsg_clock_ns();
    stride = 2u * (size_t)cfg->substeps; /* disturbance grid points per period */
    dt = cfg->h / (double)cfg->substeps;
    for (k = 0; k < n; ++k) {
        tsg_real_t y[2];
        tsg_real_t u[4] = {(tsg_real_t)0, (tsg_real_t)0, (tsg_real_t)0, (tsg_real_t)0}; /* a force step writes u[0], u[1] */
        double ua[4];
        double pin[4];
        int64_t t0;
        int64_t t1;
        for (j = 0; j < 2; ++j) {
            double m = st->X[j] + noise[k * 2u + (size_t)j];
            if (cfg->quant > 0.0) {
                m = cfg->quant * round(m / cfg->quant);
            }
            y[j] = (tsg_real_t)m;
            y_out[k * 2u + (size_t)j] = (double)y[j];
        }
        for (j = 0; j < 4; ++j) {
            x_out[k * 4u + (size_t)j] = st->X[j];
            xhat_out[k * 4u + (size_t)j] = (double)inst->xhat[j];
        }
        lhat_out[k * 2u] = (double)inst->lhat[0];
        lhat_out[k * 2u + 1u] = (double)inst->lhat[1];

        t0 = tsg_clock_ns();
        if (cfg->step != NULL) {
            status[k] = cfg->step(cfg->step_ctx, inst, y, &r[k * 4u], &v[k * 4u], u);
        } else {
            status[k] = tsg_step(inst, y, &r[k * 4u], &v[k * 4u], u);
        }
        t1 = tsg_clock_ns();
        step_ns[k] = t1 - t0;
        st->step_ns_sum += t1 - t0;

        if ((status[k] & TSG_STATUS_ERR_MASK) != 0u && cfg->hold_on_error) {
            for (j = 0; j < 4; ++j) {
                u[j] = (tsg_real_t)st->u_valid[j];
            }
        } else if ((status[k] & TSG_STATUS_ERR_MASK) == 0u) {
            for (j = 0; j < 4; ++j) {
                st->u_valid[j] = (double)u[j];
            }
        } else {
            /* u = 0 as the core wrote it */
        }
        for (j = 0; j < 4; ++j) {
            const double uc = (double)u[j];
            double a = cfg->delay ? st->u_prev[j] : uc;
            if (cfg->act_max[j] > 0.0) {
                if (a > cfg->act_max[j]) {
                    a = cfg->act_max[j];
                } else if (a < -cfg->act_max[j]) {
                    a = -cfg->act_max[j];
                } else {
                    /* inside the limits */
                }
            }
            ua[j] = a;
            st->u_prev[j] = uc;
            u_out[k * 4u + (size_t)j] = uc;
            ua_out[k * 4u + (size_t)j] = a;
        }
        if (cfg->plant_input == TSG_SIL_PLANT_FORCE) {
            pin[0] = 0.0;
            pin[1] = 0.0;
            pin[2] = ua[0];
            pin[3] = ua[1];
        } else if (cfg->plant_input == TSG_SIL_PLANT_DROP_U12) {
            pin[0] = 0.0;
            pin[1] = 0.0;
            pin[2] = ua[2];
            pin[3] = ua[3];
        } else {
            for (j = 0; j < 4; ++j) {
                pin[j] = ua[j];
            }
        }
        t0 = tsg_clock_ns();
        for (i = 0; i < cfg->substeps; ++i) {
            rk4(&cfg->coef, st->X, pin, &dist[(k * stride + 2u * (size_t)i) * 2u], dt);
        }
        t1 = tsg_clock_ns();
        st->plant_ns_sum += t1 - t0;
    }
    st->loop_ns_sum += tsg_clock_ns() - loop0;
    return 0;
}

int tsg_metrics_init(tsg_metrics_t *m, uint64_t final_start, const double band[TSG_METRICS_NE], double budget_ns)
{
    size_t c;
    size_t j;
    if (m == NULL || band == NULL) {
        return -1;
    }
    m->steps = 0u;
    m->final_start = final_start;
    m->budget_ns = budget_ns;
    for (c = 0u; c < TSG_METRICS_NE; ++c) {
        m->band[c] = band[c];
        m->e_first[c] = 0.0;
        m->e_last[c] = 0.0;
        m->e_min[c] = HUGE_VAL;
        m->e_max[c] = -HUGE_VAL;
        m->e_absmax[c] = -HUGE_VAL;
        m->e_nan[c] = 0u;
        m->last_out[c] = -1;
        m->tail_min[c] = HUGE_VAL;
        m->tail_max[c] = -HUGE_VAL;
        m->fin_min[c] = HUGE_VAL;
        m->fin_max[c] = -HUGE_VAL;
        m->fin_nan[c] = 0u;
    }
    m->est_rows = 0u;
    for (j = 0u; j < 4u; ++j) {
        m->est_sq[j] = 0.0;
        m->est_max[j] = -HUGE_VAL;
        m->u_sq[j] = 0.0;
        m->u_tv[j] = 0.0;
        m->u_max[j] = -HUGE_VAL;
        m->u_prev[j] = 0.0;
        m->u_nan[j] = 0u;
    }
    for (j = 0u; j < 2u; ++j) {
        m->de_sq[j] = 0.0;
        m->de_max[j] = -HUGE_VAL;
        m->de_nan[j] = 0u;
    }
    m->deadline_misses = 0u;
    for (j = 0u; j < 32u; ++j) {
        m->status_bits[j] = 0u;
    }
    m->ns_max = INT64_MIN;
    m->ns_over = 0u;
    m->timed = 0u;
    return 0;
}

/** @brief Counts the set bits of a step's status (tsg_metrics_t.status_bits).
 *  @param[in,out] m      accumulator
 *  @param[in]     status step status */
static TSG_SIL_INLINE void count_status(tsg_metrics_t *m, uint32_t status)
{
    uint32_t s = status;
    size_t j;
    for (j = 0u; s != 0u; ++j) {
        if ((s & 1u) != 0u) {
            m->status_bits[j] += 1u;
        }
        s >>= 1u;
    }
}

/** @brief Adds one value of tracking error c at step k (settling, extremes, final band).
 *  @param[in,out] m accumulator
 *  @param[in]     c error index
 *  @param[in]     e value
 *  @param[in]     k step index */
static void track(tsg_metrics_t *m, size_t c, double e, uint64_t k)
{
    /* minima and maxima as selects (e < mn ? e : mn keeps mn for a NaN e, as the
     * comparisons of the branches did): no conditional stores, min/max instructions */
    const double a = fabs(e);
    const uint32_t nan = isnan(e) ? 1u : 0u;
    if (k == 0u) {
        m->e_first[c] = e;
    }
    m->e_last[c] = e;
    m->e_nan[c] |= nan;
    m->e_min[c] = e < m->e_min[c] ? e : m->e_min[c];
    m->e_max[c] = e > m->e_max[c] ? e : m->e_max[c];
    m->e_absmax[c] = a > m->e_absmax[c] ? a : m->e_absmax[c];
    if (!(a <= m->band[c])) { /* NaN counts as outside */
        m->last_out[c] = (int64_t)k;
        m->tail_min[c] = HUGE_VAL;
        m->tail_max[c] = -HUGE_VAL;
    } else {
        m->tail_min[c] = e < m->tail_min[c] ? e : m->tail_min[c];
        m->tail_max[c] = e > m->tail_max[c] ? e : m->tail_max[c];
    }
    if (k >= m->final_start) {
        m->fin_nan[c] |= nan;
        m->fin_min[c] = e < m->fin_min[c] ? e : m->fin_min[c];
        m->fin_max[c] = e > m->fin_max[c] ? e : m->fin_max[c];
    }
}

/** @brief max |v| into *mx, or the NaN flag.
 *  @param[in]     v   value
 *  @param[in,out] mx  running maximum of |v|
 *  @param[in,out] nan set to 1 by a NaN */
static void absmax(double v, double *mx, uint32_t *nan)
{
    const double a = fabs(v);
    if (isnan(a)) {
        *nan = 1u;
    } else if (a > *mx) {
        *mx = a;
    } else {
        /* not larger */
    }
}

/** @brief Adds one step (all but its time) to the accumulator, whatever its values (NaN tested everywhere).
 *  @param[in,out] m    accumulator
 *  @param[in]     r    reference, 4
 *  @param[in]     x    plant state, 4
 *  @param[in]     xhat estimate before the step, 4
 *  @param[in]     d    disturbance, 2
 *  @param[in]     lhat disturbance estimate before the step, 2
 *  @param[in]     u    command, 4
 *  @param[in]     status step status */
static void metrics_row_any(tsg_metrics_t *m, const double *r, const double *x, const double *xhat,
                            const double *d, const double *lhat, const double *u, uint32_t status)
{
    const uint64_t k = m->steps;
    double est[4];
    int ok = 1;
    size_t j;
    for (j = 0u; j < 4u; ++j) {
        const double rj = r[j];
        track(m, j, rj - xhat[j], k);
        track(m, 4u + j, rj - x[j], k);
        est[j] = x[j] - xhat[j];
        if (isnan(est[j])) {
            ok = 0;
        }
    }
    if (ok) {
        m->est_rows += 1u;
        for (j = 0u; j < 4u; ++j) {
            const double a = fabs(est[j]);
            m->est_sq[j] += est[j] * est[j];
            if (a > m->est_max[j]) {
                m->est_max[j] = a;
            }
        }
    }
    for (j = 0u; j < 2u; ++j) {
        const double de = d[j] - lhat[j];
        m->de_sq[j] += de * de;
        absmax(de, &m->de_max[j], &m->de_nan[j]);
    }
    for (j = 0u; j < 4u; ++j) {
        const double uj = u[j];
        m->u_sq[j] += uj * uj;
        if (k > 0u) {
            m->u_tv[j] += fabs(uj - m->u_prev[j]);
        }
        m->u_prev[j] = uj;
        absmax(uj, &m->u_max[j], &m->u_nan[j]);
    }
    count_status(m, status);
    m->steps = k + 1u;
}

/** @brief metrics_row() for a step without NaN in its errors, estimation error, d - lhat and u: the same
 *         results as metrics_row_any() (whose NaN tests all fail then), as branch-free selects over arrays.
 *  @param[in,out] m  accumulator
 *  @param[in]     e  tracking errors, TSG_METRICS_NE
 *  @param[in]     es estimation error x - xhat, 4
 *  @param[in]     de d - lhat, 2
 *  @param[in]     u  command, 4
 *  @param[in]     status step status */
static TSG_SIL_INLINE void metrics_row_finite(tsg_metrics_t *restrict m, const double e[restrict TSG_METRICS_NE],
                               const double es[restrict 4], const double de[restrict 2], const double u[restrict 4],
                               uint32_t status)
{
    const uint64_t k = m->steps;
    size_t c;
    size_t j;
    if (k == 0u) {
        for (c = 0u; c < TSG_METRICS_NE; ++c) {
            m->e_first[c] = e[c];
        }
    }
    for (c = 0u; c < TSG_METRICS_NE; ++c) {
        const double v = e[c];
        const double a = fabs(v);
        const int out = !(a <= m->band[c]);
        const double tmn = v < m->tail_min[c] ? v : m->tail_min[c];
        const double tmx = v > m->tail_max[c] ? v : m->tail_max[c];
        m->e_last[c] = v;
        m->e_min[c] = v < m->e_min[c] ? v : m->e_min[c];
        m->e_max[c] = v > m->e_max[c] ? v : m->e_max[c];
        m->e_absmax[c] = a > m->e_absmax[c] ? a : m->e_absmax[c];
        m->last_out[c] = out ? (int64_t)k : m->last_out[c];
        m->tail_min[c] = out ? HUGE_VAL : tmn;
        m->tail_max[c] = out ? -HUGE_VAL : tmx;
    }
    if (k >= m->final_start) {
        for (c = 0u; c < TSG_METRICS_NE; ++c) {
            const double v = e[c];
            m->fin_min[c] = v < m->fin_min[c] ? v : m->fin_min[c];
            m->fin_max[c] = v > m->fin_max[c] ? v : m->fin_max[c];
        }
    }
    m->est_rows += 1u;
    for (j = 0u; j < 4u; ++j) {
        const double a = fabs(es[j]);
        m->est_sq[j] += es[j] * es[j];
        m->est_max[j] = a > m->est_max[j] ? a : m->est_max[j];
    }
    for (j = 0u; j < 2u; ++j) {
        const double a = fabs(de[j]);
        m->de_sq[j] += de[j] * de[j];
        m->de_max[j] = a > m->de_max[j] ? a : m->de_max[j];
    }
    for (j = 0u; j < 4u; ++j) {
        const double uj = u[j];
        const double a = fabs(uj);
        m->u_sq[j] += uj * uj;
        m->u_max[j] = a > m->u_max[j] ? a : m->u_max[j];
    }
    for (j = 0u; j < 4u; ++j) { /* one loop: a loop of copies alone would become a call of memcpy */
        const double uj = u[j];
        if (k > 0u) {
            m->u_tv[j] += fabs(uj - m->u_prev[j]);
        }
        m->u_prev[j] = uj;
    }
    count_status(m, status);
    m->steps = k + 1u;
}

/** @brief Adds one step (all but its time) to the accumulator: metrics_row_finite() for a step without NaN,
 *         else metrics_row_any().
 *  @param[in,out] m    accumulator
 *  @param[in]     r    reference, 4
 *  @param[in]     x    plant state, 4
 *  @param[in]     xhat estimate before the step, 4
 *  @param[in]     d    disturbance, 2
 *  @param[in]     lhat disturbance estimate before the step, 2
 *  @param[in]     u    command, 4
 *  @param[in]     status step status */
TSG_SIL_CLONES static void metrics_row(tsg_metrics_t *m, const double *r, const double *x, const double *xhat,
                                       const double *d, const double *lhat, const double *u, uint32_t status)
{
    double e[TSG_METRICS_NE];
    double es[4];
    double de[2];
    double sum;
    size_t j;
    for (j = 0u; j < 4u; ++j) {
        e[j] = r[j] - xhat[j];
        e[4u + j] = r[j] - x[j];
        es[j] = x[j] - xhat[j];
    }
    de[0] = d[0] - lhat[0];
    de[1] = d[1] - lhat[1];
    /* NaN in any of them makes the sum NaN (so may infinities; then the general path runs, as exact) */
    sum = ((e[0] + e[1]) + (e[2] + e[3])) + ((e[4] + e[5]) + (e[6] + e[7]));
    sum += ((es[0] + es[1]) + (es[2] + es[3])) + ((de[0] + de[1]) + ((u[0] + u[1]) + (u[2] + u[3])));
    if (isnan(sum)) {
        metrics_row_any(m, r, x, xhat, d, lhat, u, status);
    } else {
        metrics_row_finite(m, e, es, de, u, status);
    }
}

/** @brief Adds one step to the accumulators of a campaign's columns only (tsg_sil_batch_t.lean): the last step
 *         outside the band of s (settling), the sums of (d - lhat)^2 and u^2, the status bits and the step
 *         count, by the same operations as metrics_row() on them (NaN needs no other path there: it counts
 *         as outside the band, and the sums propagate it); the other fields are left as they are.
 *  @param[in,out] m    accumulator
 *  @param[in]     r    reference, 4
 *  @param[in]     xhat estimate before the step, 4
 *  @param[in]     d    disturbance, 2
 *  @param[in]     lhat disturbance estimate before the step, 2
 *  @param[in]     u    command, 4
 *  @param[in]     status step status */
static void metrics_lean(tsg_metrics_t *restrict m, const double *r, const double *xhat, const double *d,
                         const double *lhat, const double *u, uint32_t status)
{
    const uint64_t k = m->steps;
    size_t j;
    TSG_SIL_UNROLL
    for (j = 0u; j < 4u; ++j) {
        const double a = fabs(r[j] - xhat[j]);
        m->last_out[j] = !(a <= m->band[j]) ? (int64_t)k : m->last_out[j];
    }
    TSG_SIL_UNROLL
    for (j = 0u; j < 2u; ++j) {
        const double de = d[j] - lhat[j];
        m->de_sq[j] += de * de;
    }
    TSG_SIL_UNROLL
    for (j = 0u; j < 4u; ++j) {
        m->u_sq[j] += u[j] * u[j];
    }
    count_status(m, status);
    m->steps = k + 1u;
}

/** @brief Adds the time of one step to the accumulator.
 *  @param[in,out] m    accumulator
 *  @param[in]     ns   step time, ns
 *  @param[in,out] hist histogram, hist_bins counters
 *  @param[in]     hist_bins bins */
static void metrics_time(tsg_metrics_t *m, int64_t ns, uint64_t *hist, size_t hist_bins)
{
    if (ns > m->ns_max) {
        m->ns_max = ns;
    }
    if ((double)ns > m->budget_ns) {
        m->deadline_misses += 1u;
    }
    if (ns < 0) {
        if (hist_bins > 0u) {
            hist[0] += 1u;
        } else {
            m->ns_over += 1u;
        }
    } else if ((uint64_t)ns >= (uint64_t)hist_bins) {
        m->ns_over += 1u;
    } else {
        hist[(size_t)ns] += 1u;
    }
    m->timed += 1u;
}

int tsg_metrics_update(tsg_metrics_t *m, size_t n, const double *r, const double *x, const double *xhat,
                       const double *d, size_t d_stride, const double *lhat, const double *u,
                       const uint32_t *status, const int64_t *step_ns, uint64_t *hist, size_t hist_bins)
{
    size_t i;
    if (m == NULL || r == NULL || x == NULL || xhat == NULL || d == NULL || lhat == NULL || u == NULL
        || status == NULL || step_ns == NULL || (hist == NULL && hist_bins > 0u) || d_stride < 2u) {
        return -1;
    }
    for (i = 0u; i < n; ++i) {
        metrics_row(m, &r[i * 4u], &x[i * 4u], &xhat[i * 4u], &d[i * d_stride], &lhat[i * 2u], &u[i * 4u],
                    status[i]);
        metrics_time(m, step_ns[i], hist, hist_bins);
    }
    return 0;
}

/* ------------------------------------------------------------------------------------
 * Batched loop: K closed loops of one design in one call (tsg_sil_batch_run)
 * ---------------------------------------------------------------------------------- */

/** @brief Reference X_r(t) = [Ax sin(wx t), Ay sin(wy t), Ax wx cos(wx t), Ay wy cos(wy t)].
 *  @param[in]  sig shared signals
 *  @param[in]  t   time
 *  @param[out] r   reference */
static void reference_at(const tsg_sil_signals_t *sig, double t, double r[4])
{
    int j;
    for (j = 0; j < 2; ++j) {
        const double ph = sig->ref_freq[j] * t;
        r[j] = sin(ph) * sig->ref_amp[j];
        r[2 + j] = cos(ph) * (sig->ref_amp[j] * sig->ref_freq[j]);
    }
}

/** @brief Analytic rate dX_r/dt = [Ax wx cos(wx t), .., -Ax wx wx sin(wx t), ..].
 *  @param[in]  sig shared signals
 *  @param[in]  t   time
 *  @param[out] v   rate */
static void reference_rate_at(const tsg_sil_signals_t *sig, double t, double v[4])
{
    int j;
    for (j = 0; j < 2; ++j) {
        const double a = sig->ref_amp[j];
        const double w = sig->ref_freq[j];
        const double ph = t * w;
        v[j] = (a * w) * cos(ph);
        v[2 + j] = ((-a * w) * w) * sin(ph);
    }
}

/** @brief Sum of the deterministic disturbance terms at time t (in their order, from 0).
 *  @param[in]  sig shared signals
 *  @param[in]  t   time
 *  @param[out] d   [dx, dy] */
static void shared_dist(const tsg_sil_signals_t *sig, double t, double d[2])
{
    int i;
    int j;
    d[0] = 0.0;
    d[1] = 0.0;
    for (i = 0; i < sig->n_terms; ++i) {
        for (j = 0; j < 2; ++j) {
            if (sig->kind[i] == TSG_SIL_DIST_SINE) {
                d[j] += sin(sig->freq[i][j] * t + sig->phase[i][j]) * sig->amp[i][j];
            } else {
                d[j] += (t >= sig->time[i]) ? sig->amp[i][j] : 0.0;
            }
        }
    }
}

/** Sines of the deterministic disturbance terms across one period (angle-addition recurrence). */
typedef struct {
    double s[TSG_SIL_MAX_TERMS][2];  /**< sin(freq t + phase) at the current grid point */
    double c[TSG_SIL_MAX_TERMS][2];  /**< cos(freq t + phase) at the current grid point */
    double cd[TSG_SIL_MAX_TERMS][2]; /**< cos(freq dt_grid): the rotation by one grid point */
    double sd[TSG_SIL_MAX_TERMS][2]; /**< sin(freq dt_grid) */
} sines_t;

/** @brief Rotation of every sine term by one grid point (libm).
 *  @param[in]  sig shared signals
 *  @param[in]  gdt grid spacing
 *  @param[out] z   sines (cd, sd set) */
static void sines_init(const tsg_sil_signals_t *sig, double gdt, sines_t *z)
{
    int i;
    int j;
    for (i = 0; i < sig->n_terms; ++i) {
        for (j = 0; j < 2; ++j) {
            z->cd[i][j] = cos(sig->freq[i][j] * gdt);
            z->sd[i][j] = sin(sig->freq[i][j] * gdt);
        }
    }
}

/** @brief Sines at the first grid point of a period (libm).
 *  @param[in]     sig shared signals
 *  @param[in]     t   time of the point
 *  @param[in,out] z   sines (s, c set) */
static void sines_start(const tsg_sil_signals_t *sig, double t, sines_t *z)
{
    int i;
    int j;
    for (i = 0; i < sig->n_terms; ++i) {
        for (j = 0; j < 2; ++j) {
            const double ph = sig->freq[i][j] * t + sig->phase[i][j];
            z->s[i][j] = sin(ph);
            z->c[i][j] = cos(ph);
        }
    }
}

/** @brief Sines one grid point later: s' = s cd + c sd, c' = c cd - s sd.
 *  @param[in]     sig shared signals
 *  @param[in,out] z   sines */
static void sines_advance(const tsg_sil_signals_t *sig, sines_t *z)
{
    int i;
    int j;
    for (i = 0; i < sig->n_terms; ++i) {
        for (j = 0; j < 2; ++j) {
            const double s0 = z->s[i][j];
            const double c0 = z->c[i][j];
            z->s[i][j] = s0 * z->cd[i][j] + c0 * z->sd[i][j];
            z->c[i][j] = c0 * z->cd[i][j] - s0 * z->sd[i][j];
        }
    }
}

/** @brief The deterministic disturbance at a grid point inside a period: the sines of z, the steps at t.
 *  @param[in]  sig shared signals
 *  @param[in]  z   sines at the point
 *  @param[in]  t   time of the point
 *  @param[out] d   [dx, dy] (terms in order, from 0, as shared_dist()) */
static void sines_dist(const tsg_sil_signals_t *sig, const sines_t *z, double t, double d[2])
{
    int i;
    int j;
    d[0] = 0.0;
    d[1] = 0.0;
    for (i = 0; i < sig->n_terms; ++i) {
        for (j = 0; j < 2; ++j) {
            if (sig->kind[i] == TSG_SIL_DIST_SINE) {
                d[j] += z->s[i][j] * sig->amp[i][j];
            } else {
                d[j] += (t >= sig->time[i]) ? sig->amp[i][j] : 0.0;
            }
        }
    }
}

/** Substeps whose shared disturbance is evaluated ahead, before the plant runs them block by block. */
#define TSG_SIL_SUB_CHUNK 16

/** @brief Right-hand side of the plants of the lanes of a block (the operations of tsg_plant_rhs(), lane by lane).
 *  @param[in]  c  coefficients, 10 rows (a1 a2 b1 b2 c1 c2 d1 d2 e1 e2)
 *  @param[in]  X  states, 4 rows
 *  @param[in]  u  inputs, 4 rows
 *  @param[in]  d  disturbance, 2 rows (dx, dy)
 *  @param[out] dX derivatives, 4 rows
 *  @param[in]  nl lanes, at most TSG_SIL_LANES */
static TSG_SIL_INLINE void rhs_lanes(const double c[restrict 10][TSG_SIL_LANES],
                                     const double X[restrict 4][TSG_SIL_LANES],
                                     const double u[restrict 4][TSG_SIL_LANES],
                                     const double d[restrict 2][TSG_SIL_LANES], double dX[restrict 4][TSG_SIL_LANES],
                                     size_t nl)
{
    size_t l;
    for (l = 0u; l < nl; ++l) {
        const double x = X[0][l];
        const double y = X[1][l];
        const double xd = X[2][l];
        const double yd = X[3][l];
        dX[0][l] = xd + u[0][l];
        dX[1][l] = yd + u[1][l];
        dX[2][l] = -c[0][l] * xd - c[2][l] * yd - c[4][l] * x - c[6][l] * y - c[8][l] * (x * x * x) + u[2][l] + d[0][l];
        dX[3][l] = -c[1][l] * yd - c[3][l] * xd - c[5][l] * y - c[7][l] * x - c[9][l] * (y * y * y) + u[3][l] + d[1][l];
    }
}

/** @brief One RK4 step of the plants of the lanes of a block (the operations of rk4(), lane by lane).
 *  @param[in]     c  coefficients, 10 rows
 *  @param[in,out] X  states, 4 rows
 *  @param[in]     u  inputs (held), 4 rows
 *  @param[in]     dg disturbance at t, t + dt/2, t + dt: 6 rows, point-major, then dx, dy
 *  @param[in]     dt step
 *  @param[in]     nl lanes, at most TSG_SIL_LANES */
static TSG_SIL_INLINE void rk4_lanes(const double c[restrict 10][TSG_SIL_LANES], double X[restrict 4][TSG_SIL_LANES],
                                     const double u[restrict 4][TSG_SIL_LANES],
                                     const double dg[restrict 6][TSG_SIL_LANES], double dt, size_t nl)
{
    double t[4][TSG_SIL_LANES];
    double k1[4][TSG_SIL_LANES];
    double k2[4][TSG_SIL_LANES];
    double k3[4][TSG_SIL_LANES];
    double k4[4][TSG_SIL_LANES];
    const double hdt = 0.5 * dt;
    const double sdt = dt / 6.0;
    size_t j;
    size_t l;
    rhs_lanes(c, (const double(*)[TSG_SIL_LANES])X, u, &dg[0], k1, nl);
    TSG_SIL_UNROLL
    for (j = 0u; j < 4u; ++j) {
        for (l = 0u; l < nl; ++l) {
            t[j][l] = X[j][l] + hdt * k1[j][l];
        }
    }
    rhs_lanes(c, (const double(*)[TSG_SIL_LANES])t, u, &dg[2], k2, nl);
    TSG_SIL_UNROLL
    for (j = 0u; j < 4u; ++j) {
        for (l = 0u; l < nl; ++l) {
            t[j][l] = X[j][l] + hdt * k2[j][l];
        }
    }
    rhs_lanes(c, (const double(*)[TSG_SIL_LANES])t, u, &dg[2], k3, nl);
    TSG_SIL_UNROLL
    for (j = 0u; j < 4u; ++j) {
        for (l = 0u; l < nl; ++l) {
            t[j][l] = X[j][l] + dt * k3[j][l];
        }
    }
    rhs_lanes(c, (const double(*)[TSG_SIL_LANES])t, u, &dg[4], k4, nl);
    TSG_SIL_UNROLL
    for (j = 0u; j < 4u; ++j) {
        for (l = 0u; l < nl; ++l) {
            X[j][l] = X[j][l] + sdt * (k1[j][l] + 2.0 * k2[j][l] + 2.0 * k3[j][l] + k4[j][l]);
        }
    }
}

/** @brief Adds the noise terms of the instances of a block to its disturbance at the three points of a
 *         substep, advancing their processes by two grid points (instances past n_inst: none).
 *  @param[in,out] b    batch (ou_z, ou_rng advanced)
 *  @param[in]     base first instance of the block
 *  @param[in]     nl   lanes of the block
 *  @param[in,out] dg   disturbance of the block, 6 rows (point-major, then dx, dy) */
static void block_noise(tsg_sil_batch_t *b, size_t base, size_t nl, double dg[6][TSG_SIL_LANES])
{
    const size_t p = b->stride;
    const size_t end = base >= b->n_inst ? 0u : (b->n_inst - base < nl ? b->n_inst - base : nl);
    size_t t;
    size_t l;
    size_t q;
    for (t = 0u; t < b->n_noise; ++t) {
        for (l = 0u; l < end; ++l) {
            const size_t i = base + l;
            double *zx = &b->ou_z[(2u * t) * p + i];
            double *zy = &b->ou_z[(2u * t + 1u) * p + i];
            const double a = b->ou_a[t * p + i];
            const double c = b->ou_b[t * p + i];
            const double rx = b->ou_rms[(2u * t) * p + i];
            const double ry = b->ou_rms[(2u * t + 1u) * p + i];
            dg[0][l] += rx * *zx;
            dg[1][l] += ry * *zy;
            for (q = 1u; q < 3u; ++q) {
                const double w0 = tsg_rng_normal(&b->ou_rng[t * b->n_inst + i]);
                const double w1 = tsg_rng_normal(&b->ou_rng[t * b->n_inst + i]);
                *zx = a * *zx + c * w0;
                *zy = a * *zy + c * w1;
                dg[2u * q][l] += rx * *zx;
                dg[2u * q + 1u][l] += ry * *zy;
            }
        }
    }
}

/** @brief nsub RK4 substeps of the plants of one block, the state, coefficients and input held locally.
 *  @param[in,out] b    batch (X advanced; noise processes advanced)
 *  @param[in]     base first instance of the block
 *  @param[in]     dsg  shared disturbance at the 2 nsub + 1 grid points of the substeps
 *  @param[in]     nsub substeps
 *  @param[in]     dt   step
 *  @param[in]     nl   lanes of the block, at most TSG_SIL_LANES */
static TSG_SIL_INLINE void plant_lanes(tsg_sil_batch_t *b, size_t base, const double (*dsg)[2], int nsub, double dt,
                                       size_t nl)
{
    const size_t p = b->stride;
    double c[10][TSG_SIL_LANES];
    double X[4][TSG_SIL_LANES];
    double u[4][TSG_SIL_LANES];
    double dg[6][TSG_SIL_LANES];
    int sub;
    size_t j;
    size_t l;
    TSG_SIL_UNROLL
    for (j = 0u; j < 10u; ++j) {
        for (l = 0u; l < nl; ++l) {
            c[j][l] = b->coef[j * p + base + l];
        }
    }
    TSG_SIL_UNROLL
    for (j = 0u; j < 4u; ++j) {
        for (l = 0u; l < nl; ++l) {
            X[j][l] = b->X[j * p + base + l];
            u[j][l] = b->pin[j * p + base + l];
        }
    }
    for (sub = 0; sub < nsub; ++sub) {
        const double(*ds)[2] = &dsg[2 * sub];
        TSG_SIL_UNROLL
        for (j = 0u; j < 6u; ++j) {
            const double v = ds[j / 2u][j % 2u];
            for (l = 0u; l < nl; ++l) {
                dg[j][l] = v;
            }
        }
        if (b->n_noise > 0u) {
            block_noise(b, base, nl, dg);
        }
        rk4_lanes((const double(*)[TSG_SIL_LANES])c, X, (const double(*)[TSG_SIL_LANES])u,
                  (const double(*)[TSG_SIL_LANES])dg, dt, nl);
    }
    TSG_SIL_UNROLL
    for (j = 0u; j < 4u; ++j) {
        for (l = 0u; l < nl; ++l) {
            b->X[j * p + base + l] = X[j][l];
        }
    }
}

/** @brief plant_lanes() for a block of TSG_SIL_LANES instances (the bulk of a batch).
 *  @param[in,out] b    batch
 *  @param[in]     base first instance of the block
 *  @param[in]     dsg  shared disturbance at the 2 nsub + 1 grid points
 *  @param[in]     nsub substeps
 *  @param[in]     dt   step */
TSG_SIL_PLANT_CLONES static void plant_block(tsg_sil_batch_t *b, size_t base, const double (*dsg)[2], int nsub, double dt)
{
    plant_lanes(b, base, dsg, nsub, dt, TSG_SIL_LANES);
}

/** @brief plant_lanes() for 2 instances: a batch of one or two (sil) does not integrate a whole padded block.
 *  @param[in,out] b    batch
 *  @param[in]     dsg  shared disturbance at the 2 nsub + 1 grid points
 *  @param[in]     nsub substeps
 *  @param[in]     dt   step */
TSG_SIL_CLONES static void plant_pair(tsg_sil_batch_t *b, const double (*dsg)[2], int nsub, double dt)
{
    plant_lanes(b, 0u, dsg, nsub, dt, 2u);
}

/** @brief Checks the arguments of tsg_sil_batch_run().
 *  @param[in] cfg configuration
 *  @param[in] sig signals
 *  @param[in] b   batch
 *  @return 1 when they are usable */
static int batch_ok(const tsg_sil_config_t *cfg, const tsg_sil_signals_t *sig, const tsg_sil_batch_t *b)
{
    if (cfg == NULL || sig == NULL || b == NULL || cfg->substeps < 1 || !(cfg->h > 0.0)) {
        return 0;
    }
    if (b->n_inst == 0u || b->stride < b->n_inst || b->stride % TSG_SIL_LANES != 0u || b->timing_every == 0u
        || sig->n_terms < 0 || sig->n_terms > TSG_SIL_MAX_TERMS || (sig->n_nan > 0u && sig->nan_steps == NULL)) {
        return 0;
    }
    if (b->inst == NULL || b->coef == NULL || b->X == NULL || b->u_prev == NULL || b->u_valid == NULL
        || b->pin == NULL || b->sens_rms == NULL || b->sens_rng == NULL || b->metrics == NULL
        || (b->hist == NULL && b->hist_bins > 0u) || b->after_max == NULL || b->after_nan == NULL) {
        return 0;
    }
    if (b->n_noise > 0u
        && (b->ou_rms == NULL || b->ou_a == NULL || b->ou_b == NULL || b->ou_z == NULL || b->ou_rng == NULL)) {
        return 0;
    }
    return 1;
}

/** @brief Disturbance of instance i at the current grid point: shared part plus its noise terms in order.
 *  @param[in]  b  batch
 *  @param[in]  ds shared part
 *  @param[in]  i  instance
 *  @param[out] d  [dx, dy] */
static void instance_dist(const tsg_sil_batch_t *b, const double ds[2], size_t i, double d[2])
{
    const size_t p = b->stride;
    size_t t;
    size_t j;
    for (j = 0u; j < 2u; ++j) {
        d[j] = ds[j];
        for (t = 0u; t < b->n_noise; ++t) {
            d[j] += b->ou_rms[(2u * t + j) * p + i] * b->ou_z[(2u * t + j) * p + i];
        }
    }
}

/** What instance_post() needs of the step's measurement (instance_measure()). */
typedef struct {
    tsg_real_t y[2]; /**< measurement fed to the step */
    double xs[4];    /**< plant state at t_k */
    double xh[4];    /**< estimate before the step */
    double lh[2];    /**< disturbance estimate before the step */
} tsg_sil_meas_t;

/** @brief Measurement of instance i at step k (sensor noise drawn, fault, quantization), and the states
 *         before the step.
 *  @param[in]     cfg   configuration
 *  @param[in,out] b     batch (the instance's sensor stream advanced)
 *  @param[in]     i     instance
 *  @param[in]     fault 1: the measurement is NaN
 *  @param[out]    me    measurement and states */
static void instance_measure(const tsg_sil_config_t *cfg, tsg_sil_batch_t *b, size_t i, int fault,
                             tsg_sil_meas_t *me)
{
    const size_t p = b->stride;
    const tsg_instance_t *inst = b->inst[i];
    double noise[2] = {0.0, 0.0};
    size_t j;
    if (b->sens_rms[i] != 0.0 || b->sens_rms[p + i] != 0.0) {
        /* two calls, not tsg_rng_normal2(): its pair, stored as two doubles and read back as one vector,
         * would stall on the store forwarding */
        const double z0 = tsg_rng_normal(&b->sens_rng[i]);
        const double z1 = tsg_rng_normal(&b->sens_rng[i]);
        noise[0] = z0 * b->sens_rms[i];
        noise[1] = z1 * b->sens_rms[p + i];
    }
    if (fault) {
        noise[0] = (double)NAN;
        noise[1] = (double)NAN;
    }
    TSG_SIL_UNROLL
    for (j = 0u; j < 4u; ++j) {
        me->xs[j] = b->X[j * p + i];
        me->xh[j] = (double)inst->xhat[j];
    }
    me->lh[0] = (double)inst->lhat[0];
    me->lh[1] = (double)inst->lhat[1];
    TSG_SIL_UNROLL
    for (j = 0u; j < 2u; ++j) {
        double m = me->xs[j] + noise[j];
        if (cfg->quant > 0.0) {
            m = cfg->quant * round(m / cfg->quant);
        }
        me->y[j] = (tsg_real_t)m;
    }
}

/** @brief Fault path, plant input, metrics and outputs of instance i at step k, after its controller step.
 *  @param[in]     cfg    configuration
 *  @param[in,out] b      batch
 *  @param[in]     i      instance
 *  @param[in]     me     its measurement and states before the step (instance_measure())
 *  @param[in]     u      command the step wrote
 *  @param[in]     status step status
 *  @param[in]     ns     step time (timed steps), else -1
 *  @param[in]     rd     reference (double)
 *  @param[in]     vd     reference rate (double)
 *  @param[in]     ds     shared disturbance at t_k
 *  @param[in]     row    output row (NULL outputs: none)
 *  @param[out]    tr     outputs (NULL: none) */
static void instance_post(const tsg_sil_config_t *cfg, tsg_sil_batch_t *b, size_t i, const tsg_sil_meas_t *me,
                          const tsg_real_t u[4], uint32_t status, int64_t ns, const double rd[4],
                          const double vd[4], const double ds[2], size_t row, const tsg_sil_trace_t *tr)
{
    const size_t p = b->stride;
    const int timed = ns >= 0;
    const tsg_real_t *y = me->y;
    const double *xs = me->xs;
    const double *xh = me->xh;
    const double *lh = me->lh;
    double dd[2];
    double ud[4];
    double ua[4];
    tsg_real_t uv[4];
    size_t j;
    for (j = 0u; j < 4u; ++j) {
        uv[j] = u[j];
    }
    if ((status & TSG_STATUS_ERR_MASK) != 0u && cfg->hold_on_error) {
        TSG_SIL_UNROLL
        for (j = 0u; j < 4u; ++j) {
            uv[j] = (tsg_real_t)b->u_valid[j * p + i];
        }
    } else if ((status & TSG_STATUS_ERR_MASK) == 0u) {
        TSG_SIL_UNROLL
        for (j = 0u; j < 4u; ++j) {
            b->u_valid[j * p + i] = (double)uv[j];
        }
    } else {
        /* u = 0 as the core wrote it */
    }
    TSG_SIL_UNROLL
    for (j = 0u; j < 4u; ++j) {
        const double uc = (double)uv[j];
        double a = cfg->delay ? b->u_prev[j * p + i] : uc;
        if (cfg->act_max[j] > 0.0) {
            if (a > cfg->act_max[j]) {
                a = cfg->act_max[j];
            } else if (a < -cfg->act_max[j]) {
                a = -cfg->act_max[j];
            } else {
                /* inside the limits */
            }
        }
        ua[j] = a;
        ud[j] = uc;
        b->u_prev[j * p + i] = uc;
    }
    if (cfg->plant_input == TSG_SIL_PLANT_FORCE || cfg->plant_input == TSG_SIL_PLANT_DROP_U12) {
        const size_t off = cfg->plant_input == TSG_SIL_PLANT_FORCE ? 0u : 2u;
        b->pin[i] = 0.0;
        b->pin[p + i] = 0.0;
        b->pin[2u * p + i] = ua[off];
        b->pin[3u * p + i] = ua[off + 1u];
    } else {
        TSG_SIL_UNROLL
        for (j = 0u; j < 4u; ++j) {
            b->pin[j * p + i] = ua[j];
        }
    }
    instance_dist(b, ds, i, dd);
    if (b->lean) {
        metrics_lean(b->metrics[i], rd, xh, dd, lh, ud, status);
    } else {
        metrics_row(b->metrics[i], rd, xs, xh, dd, lh, ud, status);
    }
    if (timed) {
        metrics_time(b->metrics[i], ns, b->hist == NULL ? NULL : b->hist[i], b->hist_bins);
    }
    if (b->sigma != NULL) {
        const double zero[4] = {0.0, 0.0, 0.0, 0.0};
        double sg[4];
        sg[0] = (rd[2] - xh[2]) + b->lam[0] * (rd[0] - xh[0]);
        sg[1] = (rd[3] - xh[3]) + b->lam[1] * (rd[1] - xh[1]);
        sg[2] = 0.0;
        sg[3] = 0.0;
        if (b->lean) {
            metrics_lean(b->sigma[i], sg, zero, dd, lh, ud, status);
        } else {
            metrics_row(b->sigma[i], sg, zero, zero, dd, lh, ud, status);
        }
        if (timed) {
            metrics_time(b->sigma[i], ns, NULL, 0u);
        }
    }
    if (b->k >= b->after_start) {
        TSG_SIL_UNROLL
        for (j = 0u; j < 4u; ++j) {
            absmax(rd[j] - xs[j], &b->after_max[j * b->n_inst + i], &b->after_nan[j * b->n_inst + i]);
        }
    }
    if (tr != NULL) {
        TSG_SIL_UNROLL
        for (j = 0u; j < 4u; ++j) {
            if (tr->x != NULL) {
                tr->x[row * 4u + j] = xs[j];
            }
            if (tr->xhat != NULL) {
                tr->xhat[row * 4u + j] = xh[j];
            }
            if (tr->u != NULL) {
                tr->u[row * 4u + j] = ud[j];
            }
            if (tr->ua != NULL) {
                tr->ua[row * 4u + j] = ua[j];
            }
            if (tr->r != NULL) {
                tr->r[row * 4u + j] = rd[j];
            }
            if (tr->v != NULL) {
                tr->v[row * 4u + j] = vd[j];
            }
        }
        TSG_SIL_UNROLL
        for (j = 0u; j < 2u; ++j) {
            if (tr->y != NULL) {
                tr->y[row * 2u + j] = (double)y[j];
            }
            if (tr->lhat != NULL) {
                tr->lhat[row * 2u + j] = lh[j];
            }
            if (tr->d != NULL) {
                tr->d[row * 2u + j] = dd[j];
            }
        }
        if (tr->status != NULL) {
            tr->status[row] = status;
        }
        if (tr->step_ns != NULL) {
            tr->step_ns[row] = ns;
        }
    }
}

/** @brief Measurement, controller step, fault path, metrics and outputs of instance i at step k.
 *  @param[in]     cfg   configuration
 *  @param[in,out] b     batch
 *  @param[in]     i     instance
 *  @param[in]     rd    reference (double)
 *  @param[in]     vd    reference rate (double)
 *  @param[in]     rc    reference in the core's precision
 *  @param[in]     vc    rate in the core's precision
 *  @param[in]     ds    shared disturbance at t_k
 *  @param[in]     fault 1: the measurement is NaN
 *  @param[in]     timed 1: the step is timed
 *  @param[in]     row   output row (NULL outputs: none)
 *  @param[out]    tr    outputs (NULL: none) */
static void instance_step(const tsg_sil_config_t *cfg, tsg_sil_batch_t *b, size_t i, const double rd[4],
                          const double vd[4], const tsg_real_t rc[4], const tsg_real_t vc[4], const double ds[2],
                          int fault, int timed, size_t row, const tsg_sil_trace_t *tr)
{
    tsg_instance_t *inst = b->inst[i];
    tsg_sil_meas_t me;
    tsg_real_t u[4] = {(tsg_real_t)0, (tsg_real_t)0, (tsg_real_t)0, (tsg_real_t)0};
    uint32_t status;
    int64_t ns = -1;
    instance_measure(cfg, b, i, fault, &me);
    if (timed) {
        const int64_t t0 = tsg_clock_ns();
        status = cfg->step != NULL ? cfg->step(cfg->step_ctx, inst, me.y, rc, vc, u) : tsg_step(inst, me.y, rc, vc, u);
        ns = tsg_clock_ns() - t0;
        b->step_ns_sum += ns;
    } else {
        status = cfg->step != NULL ? cfg->step(cfg->step_ctx, inst, me.y, rc, vc, u) : tsg_step(inst, me.y, rc, vc, u);
    }
    instance_post(cfg, b, i, &me, u, status, ns, rd, vd, ds, row, tr);
}

/** @brief The controller steps of the TSG_SIL_LANES instances base.. at step k, by cfg->step_lanes at once
 *         (the same bits as instance_step() of each, one by one: the instances share nothing but the
 *         reference, and each one's measurement, step and rest keep their order).
 *  @param[in]     cfg   configuration (step_lanes set)
 *  @param[in,out] b     batch
 *  @param[in]     base  first instance of the block
 *  @param[in]     rd    reference (double)
 *  @param[in]     vd    reference rate (double)
 *  @param[in]     rc    reference in the core's precision
 *  @param[in]     vc    rate in the core's precision
 *  @param[in]     ds    shared disturbance at t_k
 *  @param[in]     fault 1: the measurement is NaN
 *  @param[in]     row0  output row of instance base (NULL outputs: none)
 *  @param[out]    tr    outputs (NULL: none) */
static void block_step(const tsg_sil_config_t *cfg, tsg_sil_batch_t *b, size_t base, const double rd[4],
                       const double vd[4], const tsg_real_t rc[4], const tsg_real_t vc[4], const double ds[2],
                       int fault, size_t row0, const tsg_sil_trace_t *tr)
{
    tsg_sil_meas_t me[TSG_SIL_LANES];
    tsg_real_t y[TSG_SIL_LANES][2];
    tsg_real_t u[TSG_SIL_LANES][4];
    uint32_t st[TSG_SIL_LANES];
    size_t l;
    for (l = 0u; l < TSG_SIL_LANES; ++l) {
        instance_measure(cfg, b, base + l, fault, &me[l]);
        y[l][0] = me[l].y[0];
        y[l][1] = me[l].y[1];
        u[l][0] = (tsg_real_t)0;
        u[l][1] = (tsg_real_t)0;
        u[l][2] = (tsg_real_t)0;
        u[l][3] = (tsg_real_t)0;
    }
    cfg->step_lanes(&b->inst[base], (const tsg_real_t(*)[2])y, rc, vc, u, st);
    for (l = 0u; l < TSG_SIL_LANES; ++l) {
        instance_post(cfg, b, base + l, &me[l], u[l], st[l], -1, rd, vd, ds, row0 + l, tr);
    }
}

/** @brief Draws the first value of every noise process (stationary start: z_0 standard normal).
 *  @param[in,out] b batch */
static void noise_start(tsg_sil_batch_t *b)
{
    const size_t p = b->stride;
    size_t t;
    size_t i;
    for (t = 0u; t < b->n_noise; ++t) {
        for (i = 0u; i < b->n_inst; ++i) {
            double z[2];
            tsg_rng_normal2(&b->ou_rng[t * b->n_inst + i], z);
            b->ou_z[(2u * t) * p + i] = z[0];
            b->ou_z[(2u * t + 1u) * p + i] = z[1];
        }
    }
}

int tsg_sil_batch_run(const tsg_sil_config_t *cfg, const tsg_sil_signals_t *sig, tsg_sil_batch_t *b, size_t n,
                      const tsg_sil_trace_t *tr)
{
    const int64_t loop0 = tsg_clock_ns();
    size_t s;
    size_t i;
    size_t base;
    double dt;
    double gdt;
    uint64_t grid;
    double dsg[2 * TSG_SIL_SUB_CHUNK + 1][2];
    sines_t z;
    if (!batch_ok(cfg, sig, b)) {
        return -1;
    }
    dt = cfg->h / (double)cfg->substeps;
    gdt = cfg->h / (double)(2 * (uint64_t)cfg->substeps);
    sines_init(sig, gdt, &z);
    grid = 2u * (uint64_t)cfg->substeps; /* half-substep grid points per period */
    if (!b->started) {
        noise_start(b);
        reference_at(sig, 0.0, b->r_next);
        shared_dist(sig, 0.0, b->d_next);
        b->started = 1;
    }
    for (s = 0u; s < n; ++s) {
        const uint64_t k = b->k;
        const int timed = (k % b->timing_every) == 0u;
        double rd[4];
        double vd[4];
        double rn[4];
        double ds[2];
        tsg_real_t rc[4];
        tsg_real_t vc[4];
        int fault = 0;
        size_t j;
        for (j = 0u; j < 4u; ++j) {
            rd[j] = b->r_next[j];
        }
        reference_at(sig, (double)(k + 1u) * cfg->h, rn);
        if (sig->rate_analytic) {
            reference_rate_at(sig, (double)k * cfg->h, vd);
        } else {
            for (j = 0u; j < 4u; ++j) {
                vd[j] = (rn[j] - rd[j]) / cfg->h;
            }
        }
        for (j = 0u; j < 4u; ++j) {
            rc[j] = (tsg_real_t)rd[j];
            vc[j] = (tsg_real_t)vd[j];
            b->r_next[j] = rn[j];
        }
        while (b->nan_pos < sig->n_nan && sig->nan_steps[b->nan_pos] <= k) {
            fault = fault || sig->nan_steps[b->nan_pos] == k;
            b->nan_pos += 1u;
        }
        ds[0] = b->d_next[0];
        ds[1] = b->d_next[1];
        i = 0u;
        if (cfg->step_lanes != NULL && cfg->step == NULL && !timed) {
            for (; i + TSG_SIL_LANES <= b->n_inst; i += TSG_SIL_LANES) {
                block_step(cfg, b, i, rd, vd, rc, vc, ds, fault, (size_t)s * b->n_inst + i, tr);
            }
        }
        for (; i < b->n_inst; ++i) {
            instance_step(cfg, b, i, rd, vd, rc, vc, ds, fault, timed, (size_t)s * b->n_inst + i, tr);
        }
        {
            const int64_t p0 = timed ? tsg_clock_ns() : 0;
            int sub0;
            sines_start(sig, (double)(k * grid) * gdt, &z);
            dsg[0][0] = b->d_next[0];
            dsg[0][1] = b->d_next[1];
            for (sub0 = 0; sub0 < cfg->substeps; sub0 += TSG_SIL_SUB_CHUNK) {
                const int nsub = cfg->substeps - sub0 < TSG_SIL_SUB_CHUNK ? cfg->substeps - sub0 : TSG_SIL_SUB_CHUNK;
                int q;
                for (q = 0; q < nsub; ++q) {
                    const int sub = sub0 + q;
                    const uint64_t g = k * grid + 2u * (uint64_t)sub;
                    sines_advance(sig, &z);
                    sines_dist(sig, &z, (double)(g + 1u) * gdt, dsg[2 * q + 1]);
                    if (sub + 1 < cfg->substeps) {
                        sines_advance(sig, &z);
                        sines_dist(sig, &z, (double)(g + 2u) * gdt, dsg[2 * q + 2]);
                    } else { /* the first point of the next period: libm, as there */
                        shared_dist(sig, (double)(g + 2u) * gdt, dsg[2 * q + 2]);
                    }
                }
                if (b->n_inst <= 2u) {
                    plant_pair(b, (const double(*)[2])dsg, nsub, dt);
                } else {
                    for (base = 0u; base < b->stride; base += TSG_SIL_LANES) {
                        plant_block(b, base, (const double(*)[2])dsg, nsub, dt);
                    }
                }
                dsg[0][0] = dsg[2 * nsub][0];
                dsg[0][1] = dsg[2 * nsub][1];
            }
            if (timed) {
                b->plant_ns_sum += tsg_clock_ns() - p0;
                b->timed_steps += 1u;
            }
        }
        b->d_next[0] = dsg[0][0];
        b->d_next[1] = dsg[0][1];
        b->k = k + 1u;
    }
    b->loop_ns_sum += tsg_clock_ns() - loop0;
    return 0;
}
