/**
 * @file tsg_checks.h
 * @brief The argument and input checks of tsg_step(), shared by the generic step of
 *        tsg_ctrl.c and the design-specialized step files that `tsgyro-rt synth --step`
 *        writes, so that both keep one contract (internal).
 */
#ifndef TSG_CHECKS_H
#define TSG_CHECKS_H

#include <stddef.h>

#include "tsg_ctrl.h"
#include "tsg_math.h"

/**
 * @brief Number of inputs of a parameter set: 2 in force mode, TSG_NU (4) otherwise.
 * @param[in] p parameters
 * @return nu
 */
static inline int tsg_input_count(const tsg_params_t *p)
{
    return (p->actuation == TSG_ACTUATION_FORCE) ? 2 : TSG_NU;
}

/**
 * @brief Writes u = 0 on the first nu inputs.
 * @param[out] u  control input
 * @param[in]  nu number of inputs (2 or 4)
 */
static inline void tsg_zero_u_n(tsg_real_t u[TSG_NU_MAX], int nu)
{
    /* written out: a loop here becomes a memset call */
    u[0] = TSG_ZERO;
    u[1] = TSG_ZERO;
    if (nu > 2) {
        u[2] = TSG_ZERO;
        u[3] = TSG_ZERO;
    }
}

/**
 * @brief Writes u = 0 (all TSG_NU inputs).
 * @param[out] u control input
 */
static inline void tsg_zero_u(tsg_real_t u[TSG_NU])
{
    u[0] = TSG_ZERO;
    u[1] = TSG_ZERO;
    u[2] = TSG_ZERO;
    u[3] = TSG_ZERO;
}

/**
 * @brief The pointer checks of tsg_step().
 *
 * On an instance with parameters bound, a NULL y, r or v writes u = 0 on its nu inputs
 * (when u is not NULL); on an instance with none bound (NULL, zero-initialized, or after a failed
 * tsg_init()) nothing is written, not even u.
 *
 * @param[in]  inst instance
 * @param[in]  y    measured positions
 * @param[in]  r    reference state
 * @param[in]  v    reference rate
 * @param[out] u    control input, set to 0 on an error of a bound instance
 * @return TSG_STATUS_OK, or TSG_STATUS_ERR_ARG
 */
static inline tsg_status_t tsg_check_step_args(const tsg_instance_t *inst, const tsg_real_t *y, const tsg_real_t *r,
                                               const tsg_real_t *v, tsg_real_t *u)
{
    tsg_status_t st = TSG_STATUS_OK;
    if ((inst == NULL) || (inst->params == NULL)) {
        st = TSG_STATUS_ERR_ARG; /* no parameters bound: u is not written */
    } else if ((y == NULL) || (r == NULL) || (v == NULL) || (u == NULL)) {
        if (u != NULL) {
            tsg_zero_u_n(u, tsg_input_count(inst->params));
        }
        st = TSG_STATUS_ERR_ARG;
    } else {
        /* all pointers valid */
    }
    return st;
}

/**
 * @brief The finiteness check of the step inputs: x - x is 0 for a finite x and NaN
 *        for Inf/NaN, so one sum tests all ten.
 * @param[in]  y  measured positions (TSG_NY values)
 * @param[in]  r  reference state (TSG_NX values)
 * @param[in]  v  reference rate (TSG_NX values)
 * @param[out] u  control input, its first nu entries set to 0 if an input is not finite
 * @param[in]  nu number of inputs (2 or 4)
 * @return TSG_STATUS_OK, or TSG_STATUS_ERR_INPUT
 */
static inline tsg_status_t tsg_check_step_inputs_n(const tsg_real_t y[TSG_NY], const tsg_real_t r[TSG_NX],
                                                   const tsg_real_t v[TSG_NX], tsg_real_t u[TSG_NU_MAX], int nu)
{
    tsg_status_t st = TSG_STATUS_OK;
    const tsg_real_t z = (((((((((y[0] - y[0]) + (y[1] - y[1])) + (r[0] - r[0])) + (r[1] - r[1])) + (r[2] - r[2])) +
                             (r[3] - r[3])) + (v[0] - v[0])) + (v[1] - v[1])) + (v[2] - v[2])) + (v[3] - v[3]);
    if (!(z == z)) {
        tsg_zero_u_n(u, nu);
        st = TSG_STATUS_ERR_INPUT;
    }
    return st;
}

/**
 * @brief tsg_check_step_inputs_n() for the TSG_NU inputs of the paper mode.
 * @param[in]  y measured positions (TSG_NY values)
 * @param[in]  r reference state (TSG_NX values)
 * @param[in]  v reference rate (TSG_NX values)
 * @param[out] u control input, set to 0 if an input is not finite
 * @return TSG_STATUS_OK, or TSG_STATUS_ERR_INPUT
 */
static inline tsg_status_t tsg_check_step_inputs(const tsg_real_t y[TSG_NY], const tsg_real_t r[TSG_NX],
                                                 const tsg_real_t v[TSG_NX], tsg_real_t u[TSG_NU])
{
    return tsg_check_step_inputs_n(y, r, v, u, TSG_NU);
}

#endif /* TSG_CHECKS_H */
