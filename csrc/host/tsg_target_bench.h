/**
 * @file tsg_target_bench.h
 * @brief Target-side benchmark harness: runs tsg_step() over an input trace in RAM.
 *
 * Host/test code, not firmware. Cross-compiled for the Cortex-M4F together with
 * the core and a generated gains header, it is executed on an emulated core
 * (python/tsgyro_rt/target.py), which writes a job descriptor and the input
 * trace into RAM, calls tsg_target_run() and counts the instructions executed
 * inside each tsg_step() call.
 *
 * The gains header is chosen at compile time:
 *   -DTSG_TARGET_HEADER='"paper_case1.h"' -DTSG_TARGET_PARAMS=TSG_PAPER_CASE1_PARAMS_INIT
 *
 * C99, no dynamic memory, no stdio, no global state (the parameters are a
 * const object, i.e. flash).
 */
#ifndef TSG_TARGET_BENCH_H
#define TSG_TARGET_BENCH_H

#include <stdint.h>

#include "../tsg_ctrl.h"

#ifdef __cplusplus
extern "C" {
#endif

/**
 * One run over a trace. On the 32-bit target the layout is fixed (48 bytes in
 * the float build; the emulator writes it field by field):
 * offset 0 n, 4 y, 8 r, 12 v, 16 u, 20 xhat, 24 lhat, 28 status, 32 xhat0[4].
 */
typedef struct {
    uint32_t n;                    /**< number of steps */
    const tsg_real_t *y;           /**< measurements, n x TSG_NY, row-major */
    const tsg_real_t *r;           /**< references, n x TSG_NX */
    const tsg_real_t *v;           /**< reference rates, n x TSG_NX */
    tsg_real_t *u;                 /**< out: control inputs, n x TSG_NU */
    tsg_real_t *xhat;              /**< out: state estimate after each step, n x TSG_NX */
    tsg_real_t *lhat;              /**< out: disturbance estimate after each step, n x TSG_NY */
    tsg_status_t *status;          /**< out: status of each step, n values */
    tsg_real_t xhat0[TSG_NX];      /**< initial state estimate */
} tsg_target_job_t;

/**
 * @brief Initializes a controller with the compiled-in parameters, resets it to
 *        job->xhat0 and runs tsg_step() over the job's n steps.
 * @param[in] job run descriptor; its output arrays are written
 * @return bitwise OR of the step statuses, or TSG_STATUS_ERR_ARG if job is NULL
 *         or the parameters or xhat0 are rejected (no step run then)
 */
tsg_status_t tsg_target_run(const tsg_target_job_t *job);

#ifdef __cplusplus
}
#endif

#endif /* TSG_TARGET_BENCH_H */
