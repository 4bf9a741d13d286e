/**
 * @file tsg_sil.h
 * @brief Host-only software-in-the-loop loop: the C step closed around a nonlinear plant.
 *
 * Stands in for the DSP/FPGA target: at each sample k the measurement of the
 * plant state is fed to tsg_step() (timed with a monotonic clock around the call
 * alone), and u_k is held over the period (ZOH) while the nonlinear gyroscope
 * (DESIGN.md section 1, cubic springs) is integrated with RK4 substeps. Not part of
 * the firmware sources. The plant always runs in double.
 */
#ifndef TSG_SIL_H
#define TSG_SIL_H

#include <stddef.h>
#include <stdint.h>

#include "../tsg_ctrl.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Nondimensional plant coefficients (x'' + a1 x' + b1 y' + c1 x + d1 y + e1 x^3 = u3 + dx, ...). */
typedef struct {
    double a1, a2, b1, b2, c1, c2, d1, d2, e1, e2;
} tsg_plant_coef_t;

/** Constant configuration of a SIL run. */
typedef struct {
    tsg_plant_coef_t coef; /**< the plant's own coefficients */
    double h;              /**< control period, model time */
    int substeps;          /**< RK4 steps per period (>= 1) */
    int delay;             /**< 1: u_k is applied over [t_{k+1}, t_{k+2}) (one-sample computation delay) */
    double quant;          /**< quantization step of the measurement, 0 = off */
    double act_max[4];     /**< actuator limits |u_j| <= act_max[j] on the plant side, 0 = off */
    int hold_on_error;     /**< fault path: 1 holds the last valid command when a step fails, 0 applies u = 0 */
} tsg_sil_config_t;

/** State of a SIL run carried between calls (runs may be split into chunks). */
typedef struct {
    double X[4];          /**< plant state at t_k */
    double u_prev[4];     /**< last command, applied next period when delay = 1 */
    double u_valid[4];    /**< last command of a step without error status */
    int64_t step_ns_sum;  /**< time spent in tsg_step */
    int64_t plant_ns_sum; /**< time spent integrating the plant */
    int64_t loop_ns_sum;  /**< time spent in tsg_sil_run altogether */
} tsg_sil_state_t;

/**
 * @brief Runs n control periods of the closed loop.
 * @param[in,out] inst   controller instance (initialized, reset)
 * @param[in]     cfg    run configuration
 * @param[in,out] st     loop state (plant state, delayed input, time sums)
 * @param[in]     n      number of periods
 * @param[in]     r      references r_k, n x 4
 * @param[in]     v      reference rates v_k, n x 4
 * @param[in]     noise  additive measurement noise, n x 2 (a NaN injects a fault)
 * @param[in]     dist   disturbance [dx, dy] on the half-substep grid of the n periods,
 *                       (2 * substeps * n + 1) x 2 (first row at t_k of the first period)
 * @param[out]    y_out  measurement fed to the step at each t_k (noise, faults, quantization), n x 2
 * @param[out]    x_out  plant state at each t_k, n x 4
 * @param[out]    xhat_out estimate at each t_k (before the step), n x 4
 * @param[out]    lhat_out disturbance estimate at each t_k (before the step), n x 2
 * @param[out]    u_out  command u_k of each step after the fault path, n x 4
 * @param[out]    ua_out input applied to the plant over each period, n x 4
 * @param[out]    status step status, n values
 * @param[out]    step_ns time of each tsg_step call in ns, n values
 * @return 0, or -1 for an invalid argument (nothing done)
 */
int tsg_sil_run(tsg_instance_t *inst, const tsg_sil_config_t *cfg, tsg_sil_state_t *st, size_t n,
                const tsg_real_t *r, const tsg_real_t *v, const double *noise, const double *dist,
                double *y_out, double *x_out, double *xhat_out, double *lhat_out, double *u_out, double *ua_out,
                uint32_t *status, int64_t *step_ns);

/**
 * @brief Right-hand side of the nonlinear plant.
 * @param[in]  c  coefficients
 * @param[in]  X  state [x, y, xd, yd]
 * @param[in]  u  input [u1, u2, u3, u4]
 * @param[in]  d  disturbance [dx, dy]
 * @param[out] dX derivative
 */
void tsg_plant_rhs(const tsg_plant_coef_t *c, const double X[4], const double u[4], const double d[2],
                   double dX[4]);

#ifdef __cplusplus
}
#endif

#endif /* TSG_SIL_H */
