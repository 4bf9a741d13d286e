/**
 * @file tsg_host.c
 * @brief Host-only batch replay of the control law (see tsg_host.h).
 */
#include "tsg_host.h"

tsg_status_t tsg_host_run(tsg_instance_t *inst, size_t n, const tsg_real_t *y, const tsg_real_t *r,
                          const tsg_real_t *v, tsg_real_t *u, tsg_real_t *xhat, tsg_real_t *lhat,
                          tsg_status_t *status)
{
    size_t k;
    int j;
    tsg_status_t all = TSG_STATUS_OK;
    for (k = 0; k < n; ++k) {
        tsg_status_t st = tsg_step(inst, &y[k * TSG_NY], &r[k * TSG_NX], &v[k * TSG_NX], &u[k * TSG_NU]);
        status[k] = st;
        all |= st;
        if (xhat != NULL) {
            for (j = 0; j < TSG_NX; ++j) {
                xhat[k * TSG_NX + (size_t)j] = inst->xhat[j];
            }
        }
        if (lhat != NULL) {
            for (j = 0; j < TSG_NY; ++j) {
                lhat[k * TSG_NY + (size_t)j] = inst->lhat[j];
            }
        }
    }
    return all;
}
