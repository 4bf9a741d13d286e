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
        tsg_real_t u[4];
        double ua[4];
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
        status[k] = tsg_step(inst, y, &r[k * 4u], &v[k * 4u], u);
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
        t0 = tsg_clock_ns();
        for (i = 0; i < cfg->substeps; ++i) {
            rk4(&cfg->coef, st->X, ua, &dist[(k * stride + 2u * (size_t)i) * 2u], dt);
        }
        t1 = tsg_clock_ns();
        st->plant_ns_sum += t1 - t0;
    }
    st->loop_ns_sum += tsg_clock_ns() - loop0;
    return 0;
}
