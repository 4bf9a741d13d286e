/**
 * @file tsg_sil.c
 * @brief Host-only SIL loop (see tsg_sil.h).
 */
#define _POSIX_C_SOURCE 199309L

#include "tsg_sil.h"

#include <math.h>

#include "tsg_clock.h"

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
    return 0;
}

/** @brief Adds one value of tracking error c at step k (settling, extremes, final band).
 *  @param[in,out] m accumulator
 *  @param[in]     c error index
 *  @param[in]     e value
 *  @param[in]     k step index */
static void track(tsg_metrics_t *m, size_t c, double e, uint64_t k)
{
    const double a = fabs(e);
    if (k == 0u) {
        m->e_first[c] = e;
    }
    m->e_last[c] = e;
    if (isnan(e)) {
        m->e_nan[c] = 1u;
    } else {
        if (e < m->e_min[c]) {
            m->e_min[c] = e;
        }
        if (e > m->e_max[c]) {
            m->e_max[c] = e;
        }
        if (a > m->e_absmax[c]) {
            m->e_absmax[c] = a;
        }
    }
    if (!(a <= m->band[c])) { /* NaN counts as outside */
        m->last_out[c] = (int64_t)k;
        m->tail_min[c] = HUGE_VAL;
        m->tail_max[c] = -HUGE_VAL;
    } else {
        if (e < m->tail_min[c]) {
            m->tail_min[c] = e;
        }
        if (e > m->tail_max[c]) {
            m->tail_max[c] = e;
        }
    }
    if (k >= m->final_start) {
        if (isnan(e)) {
            m->fin_nan[c] = 1u;
        } else {
            if (e < m->fin_min[c]) {
                m->fin_min[c] = e;
            }
            if (e > m->fin_max[c]) {
                m->fin_max[c] = e;
            }
        }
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

int tsg_metrics_update(tsg_metrics_t *m, size_t n, const double *r, const double *x, const double *xhat,
                       const double *d, size_t d_stride, const double *lhat, const double *u,
                       const uint32_t *status, const int64_t *step_ns, uint64_t *hist, size_t hist_bins)
{
    size_t i;
    size_t j;
    if (m == NULL || r == NULL || x == NULL || xhat == NULL || d == NULL || lhat == NULL || u == NULL
        || status == NULL || step_ns == NULL || (hist == NULL && hist_bins > 0u) || d_stride < 2u) {
        return -1;
    }
    for (i = 0u; i < n; ++i) {
        const uint64_t k = m->steps;
        double est[4];
        int ok = 1;
        uint32_t s = status[i];
        const int64_t ns = step_ns[i];
        for (j = 0u; j < 4u; ++j) {
            const double rj = r[i * 4u + j];
            track(m, j, rj - xhat[i * 4u + j], k);
            track(m, 4u + j, rj - x[i * 4u + j], k);
            est[j] = x[i * 4u + j] - xhat[i * 4u + j];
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
            const double de = d[i * d_stride + j] - lhat[i * 2u + j];
            m->de_sq[j] += de * de;
            absmax(de, &m->de_max[j], &m->de_nan[j]);
        }
        for (j = 0u; j < 4u; ++j) {
            const double uj = u[i * 4u + j];
            m->u_sq[j] += uj * uj;
            if (k > 0u) {
                m->u_tv[j] += fabs(uj - m->u_prev[j]);
            }
            m->u_prev[j] = uj;
            absmax(uj, &m->u_max[j], &m->u_nan[j]);
        }
        for (j = 0u; s != 0u; ++j) {
            if ((s & 1u) != 0u) {
                m->status_bits[j] += 1u;
            }
            s >>= 1u;
        }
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
        m->steps = k + 1u;
    }
    return 0;
}
