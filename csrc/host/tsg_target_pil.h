/**
 * @file tsg_target_pil.h
 * @brief Target-side processor-in-the-loop entry: one control period per call.
 *
 * Host/test code, not firmware. Cross-compiled for the Cortex-M4F together with the
 * core and a generated gains header (the same objects and flags as the benchmark
 * image tsg_target_bench.c), it is linked into tsg_pil.elf and executed on an
 * emulated core (python/tsgyro_rt/pil.py) inside the host's closed loop: per period
 * the host writes y, r and v into the mailbox, calls tsg_target_pil_step() and reads
 * back u, the state after the step and the status.
 *
 * The controller instance lives in the mailbox (no global state); the gains header
 * is chosen at compile time as for the benchmark image:
 *   -DTSG_TARGET_HEADER='"paper_case1.h"' -DTSG_TARGET_PARAMS=TSG_PAPER_CASE1_PARAMS_INIT
 *
 * C99, no dynamic memory, no stdio, no global state.
 */
#ifndef TSG_TARGET_PIL_H
#define TSG_TARGET_PIL_H

#include "../tsg_ctrl.h"

#ifdef __cplusplus
extern "C" {
#endif

/**
 * The mailbox of the PIL loop. On the 32-bit target (float build) the layout of the
 * fields before inst is fixed (the host reads and writes them by offset):
 * 0 y[2], 8 r[4], 24 v[4], 40 u[4], 56 xhat[4], 72 lhat[2], 80 status, 84 inst.
 */
typedef struct {
    tsg_real_t y[TSG_NY];       /**< in: measurement y_k */
    tsg_real_t r[TSG_NX];       /**< in: reference r_k */
    tsg_real_t v[TSG_NX];       /**< in: reference rate v_k */
    tsg_real_t u[TSG_NU_MAX];   /**< out: command u_k (entries the step does not write are 0) */
    tsg_real_t xhat[TSG_NX];    /**< in (reset): xhat0; out (step): estimate after the step */
    tsg_real_t lhat[TSG_NY];    /**< out: disturbance estimate after the step */
    tsg_status_t status;        /**< out: status of the step */
    tsg_instance_t inst;        /**< the controller, kept between calls */
} tsg_target_pil_t;

/**
 * @brief Initializes the mailbox's controller with the compiled-in parameters and resets
 *        it to io->xhat (the initial estimate); lhat starts at 0.
 * @param[in,out] io mailbox; io->inst is initialized, io->lhat set to the reset state
 * @return TSG_STATUS_OK, or TSG_STATUS_ERR_ARG if io is NULL or the parameters or the
 *         initial estimate are rejected
 */
tsg_status_t tsg_target_pil_reset(tsg_target_pil_t *io);

/**
 * @brief One control period: reads io->y, io->r and io->v, runs tsg_step() and writes
 *        io->u, io->xhat, io->lhat and io->status.
 * @param[in,out] io mailbox of a controller reset by tsg_target_pil_reset()
 * @return the step's status (also in io->status), or TSG_STATUS_ERR_ARG if io is NULL
 */
tsg_status_t tsg_target_pil_step(tsg_target_pil_t *io);

#ifdef __cplusplus
}
#endif

#endif /* TSG_TARGET_PIL_H */
