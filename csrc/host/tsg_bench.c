/**
 * @file tsg_bench.c
 * @brief Host-only step timing harness (see tsg_bench.h).
 */
#define _POSIX_C_SOURCE 199309L

#include "tsg_bench.h"

#include "tsg_clock.h"

/** @brief One step of trace row k (the output is discarded).
 *  @param[in,out] inst instance
 *  @param[in]     k    trace row
 *  @param[in]     y    measurements
 *  @param[in]     r    references
 *  @param[in]     v    reference rates
 *  @return the step's status */
static tsg_status_t bench_step(tsg_instance_t *inst, size_t k, const tsg_real_t *y, const tsg_real_t *r,
                               const tsg_real_t *v)
{
    tsg_real_t u[TSG_NU];
    return tsg_step(inst, &y[k * TSG_NY], &r[k * TSG_NX], &v[k * TSG_NX], u);
}

tsg_status_t tsg_bench_steps(tsg_instance_t *inst, const tsg_real_t xhat0[TSG_NX], size_t n_trace,
                             const tsg_real_t *y, const tsg_real_t *r, const tsg_real_t *v, size_t warmup,
                             size_t n, int64_t *ns)
{
    size_t k;
    size_t row = 0;
    int64_t t_prev;
    tsg_status_t all = TSG_STATUS_OK;
    if (inst == NULL || y == NULL || r == NULL || v == NULL || ns == NULL || n_trace == 0u) {
        return TSG_STATUS_ERR_ARG;
    }
    (void)tsg_reset(inst, xhat0);
    for (k = 0; k < warmup; ++k) {
        if (row == n_trace) {
            (void)tsg_reset(inst, xhat0);
            row = 0;
        }
        (void)bench_step(inst, row, y, r, v);
        ++row;
    }
    (void)tsg_reset(inst, xhat0);
    row = 0;
    t_prev = tsg_clock_ns();
    for (k = 0; k < n; ++k) {
        int64_t t;
        if (row == n_trace) {
            (void)tsg_reset(inst, xhat0);
            row = 0;
            t_prev = tsg_clock_ns();
        }
        all |= bench_step(inst, row, y, r, v);
        t = tsg_clock_ns();
        ns[k] = t - t_prev;
        t_prev = t;
        ++row;
    }
    return all;
}

void tsg_bench_clock(size_t n, int64_t *ns)
{
    size_t k;
    int64_t t_prev;
    if (ns == NULL) {
        return;
    }
    t_prev = tsg_clock_ns();
    for (k = 0; k < n; ++k) {
        int64_t t = tsg_clock_ns();
        ns[k] = t - t_prev;
        t_prev = t;
    }
}

int64_t tsg_bench_loop(tsg_instance_t *inst, const tsg_real_t xhat0[TSG_NX], size_t n_trace, const tsg_real_t *y,
                       const tsg_real_t *r, const tsg_real_t *v, size_t n)
{
    size_t k;
    size_t row = 0;
    int64_t t0;
    if (inst == NULL || y == NULL || r == NULL || v == NULL || n_trace == 0u) {
        return -1;
    }
    (void)tsg_reset(inst, xhat0);
    t0 = tsg_clock_ns();
    for (k = 0; k < n; ++k) {
        if (row == n_trace) {
            (void)tsg_reset(inst, xhat0);
            row = 0;
        }
        (void)bench_step(inst, row, y, r, v);
        ++row;
    }
    return tsg_clock_ns() - t0;
}
