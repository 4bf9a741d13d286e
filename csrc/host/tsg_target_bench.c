/**
 * @file tsg_target_bench.c
 * @brief Target-side benchmark harness (see tsg_target_bench.h); host/test code, not firmware.
 */
#include "tsg_target_bench.h"

#include <stddef.h>

#include "tsg_host.h"

#if !defined(TSG_TARGET_HEADER) || !defined(TSG_TARGET_PARAMS)
#error "define TSG_TARGET_HEADER (a quoted gains header name) and TSG_TARGET_PARAMS (its TSG_<NAME>_PARAMS_INIT)"
#endif

#include TSG_TARGET_HEADER

#if defined(__arm__) && defined(TSG_USE_FLOAT)
/** The emulator (python/tsgyro_rt/target.py) writes the job with this layout: 48 bytes, xhat0 at 32. */
typedef char tsg_target_job_layout_check[(sizeof(tsg_target_job_t) == 48u &&
                                          offsetof(tsg_target_job_t, xhat0) == 32u) ? 1 : -1];
#endif

/** The design's constants; const, so the linker places them in flash. */
static const tsg_params_t tsg_target_params = TSG_TARGET_PARAMS;

tsg_status_t tsg_target_run(const tsg_target_job_t *job)
{
    tsg_instance_t inst;
    if (job == NULL) {
        return TSG_STATUS_ERR_ARG;
    }
    if (tsg_init(&inst, &tsg_target_params) != TSG_STATUS_OK ||
        tsg_reset(&inst, job->xhat0) != TSG_STATUS_OK) {
        return TSG_STATUS_ERR_ARG;
    }
    return tsg_host_run(&inst, (size_t)job->n, job->y, job->r, job->v, job->u, job->xhat, job->lhat,
                        job->status);
}
