/**
 * @file tsg_bench.h
 * @brief Host-only step timing harness (`tsgyro-rt bench`); not for firmware.
 *
 * Runs tsg_step() over a recorded input trace and times every step with the
 * monotonic clock of tsg_clock.h. Timestamps are chained: one clock read after
 * each step, and the time of step k is the difference of two consecutive reads,
 * so each reported time holds one step plus exactly one clock read and the loop
 * bookkeeping. tsg_bench_clock() runs the same loop without the step: its times
 * are the clock's own overhead, reported beside (never silently subtracted).
 *
 * C99, no dynamic memory, no stdio; the caller owns every buffer.
 */
#ifndef TSG_BENCH_H
#define TSG_BENCH_H

#include <stddef.h>
#include <stdint.h>

#include "../tsg_ctrl.h"

#ifdef __cplusplus
extern "C" {
#endif

/**
 * @brief Times n steps over a trace, one time per step, after a warm-up.
 *
 * Step k uses trace row k mod n_trace. The instance is reset to xhat0 (lhat = 0)
 * before the warm-up, before the timed run and at every wrap of the trace, so
 * the run replays the recorded trajectory; resets are outside the timed intervals.
 *
 * @param[in,out] inst    initialized instance
 * @param[in]     xhat0   state estimate at the start of the trace (TSG_NX values), or NULL for 0
 * @param[in]     n_trace rows of the trace (> 0)
 * @param[in]     y       measurements, n_trace x TSG_NY, row-major
 * @param[in]     r       references, n_trace x TSG_NX
 * @param[in]     v       reference rates, n_trace x TSG_NX
 * @param[in]     warmup  untimed steps run first (caches, branch predictors, clock)
 * @param[in]     n       timed steps
 * @param[out]    ns      n per-step times in nanoseconds (each includes one clock read)
 * @return bitwise OR of the statuses of the timed steps, or TSG_STATUS_ERR_ARG
 *         for a NULL pointer or n_trace == 0 (nothing written)
 */
tsg_status_t tsg_bench_steps(tsg_instance_t *inst, const tsg_real_t xhat0[TSG_NX], size_t n_trace,
                             const tsg_real_t *y, const tsg_real_t *r, const tsg_real_t *v, size_t warmup,
                             size_t n, int64_t *ns);

/**
 * @brief The clock's own overhead: the loop of tsg_bench_steps() without the step.
 * @param[in]  n  number of intervals
 * @param[out] ns n back-to-back clock-read intervals in nanoseconds
 */
void tsg_bench_clock(size_t n, int64_t *ns);

/**
 * @brief Times n steps in one tight loop (two clock reads in all), no per-step timing.
 *
 * Same trace handling as tsg_bench_steps() (resets at the wraps are inside the
 * timed loop, so keep n_trace large against a reset).
 *
 * @param[in,out] inst    initialized instance
 * @param[in]     xhat0   state estimate at the start of the trace, or NULL for 0
 * @param[in]     n_trace rows of the trace (> 0)
 * @param[in]     y       measurements, n_trace x TSG_NY
 * @param[in]     r       references, n_trace x TSG_NX
 * @param[in]     v       reference rates, n_trace x TSG_NX
 * @param[in]     n       steps
 * @return elapsed nanoseconds for the n steps, or -1 for a NULL pointer or n_trace == 0
 */
int64_t tsg_bench_loop(tsg_instance_t *inst, const tsg_real_t xhat0[TSG_NX], size_t n_trace, const tsg_real_t *y,
                       const tsg_real_t *r, const tsg_real_t *v, size_t n);

#ifdef __cplusplus
}
#endif

#endif /* TSG_BENCH_H */
