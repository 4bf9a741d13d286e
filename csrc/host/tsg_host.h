/**
 * @file tsg_host.h
 * @brief Host-only helpers around the control law (batch replay); not for firmware.
 *
 * These functions let Python drive many steps without a Python call per step.
 * They are C99 and use no dynamic memory, but they are not part of the
 * firmware sources: copy only tsg_ctrl.h, tsg_ctrl.c and a generated header.
 */
#ifndef TSG_HOST_H
#define TSG_HOST_H

#include <stddef.h>

#include "../tsg_ctrl.h"

#ifdef __cplusplus
extern "C" {
#endif

/**
 * @brief Runs tsg_step() over n consecutive steps.
 * @param[in,out] inst   initialized instance (state advanced by the run)
 * @param[in]     n      number of steps
 * @param[in]     y      measurements, n x TSG_NY, row-major
 * @param[in]     r      references, n x TSG_NX
 * @param[in]     v      reference rates, n x TSG_NX
 * @param[out]    u      control inputs, n x TSG_NU
 * @param[out]    xhat   state estimate after each step, n x TSG_NX (NULL: not stored)
 * @param[out]    lhat   disturbance estimate after each step, n x TSG_NY (NULL: not stored)
 * @param[out]    status status of each step, n values
 * @return bitwise OR of all step statuses
 */
tsg_status_t tsg_host_run(tsg_instance_t *inst, size_t n, const tsg_real_t *y, const tsg_real_t *r,
                          const tsg_real_t *v, tsg_real_t *u, tsg_real_t *xhat, tsg_real_t *lhat,
                          tsg_status_t *status);

#ifdef __cplusplus
}
#endif

#endif /* TSG_HOST_H */
