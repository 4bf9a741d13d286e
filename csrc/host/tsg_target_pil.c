/**
 * @file tsg_target_pil.c
 * @brief Target-side processor-in-the-loop entry (see tsg_target_pil.h); host/test code, not firmware.
 */
#include "tsg_target_pil.h"

#include <stddef.h>

#if !defined(TSG_TARGET_HEADER) || !defined(TSG_TARGET_PARAMS)
#error "define TSG_TARGET_HEADER (a quoted gains header name) and TSG_TARGET_PARAMS (its TSG_<NAME>_PARAMS_INIT)"
#endif

#include TSG_TARGET_HEADER

#if defined(__arm__) && defined(TSG_USE_FLOAT)
/** The emulator (python/tsgyro_rt/pil.py) reads and writes the mailbox by these offsets. */
typedef char tsg_target_pil_layout_check[(offsetof(tsg_target_pil_t, r) == 8u &&
                                          offsetof(tsg_target_pil_t, v) == 24u &&
                                          offsetof(tsg_target_pil_t, u) == 40u &&
                                          offsetof(tsg_target_pil_t, xhat) == 56u &&
                                          offsetof(tsg_target_pil_t, lhat) == 72u &&
                                          offsetof(tsg_target_pil_t, status) == 80u &&
                                          offsetof(tsg_target_pil_t, inst) == 84u) ? 1 : -1];
#endif

/** The design's constants; const, so the linker places them in flash. */
static const tsg_params_t tsg_target_pil_params = TSG_TARGET_PARAMS;

tsg_status_t tsg_target_pil_reset(tsg_target_pil_t *io)
{
    size_t j;
    if (io == NULL) {
        return TSG_STATUS_ERR_ARG;
    }
    if (tsg_init(&io->inst, &tsg_target_pil_params) != TSG_STATUS_OK ||
        tsg_reset(&io->inst, io->xhat) != TSG_STATUS_OK) {
        return TSG_STATUS_ERR_ARG;
    }
    for (j = 0u; j < (size_t)TSG_NY; ++j) {
        io->lhat[j] = io->inst.lhat[j];
    }
    return TSG_STATUS_OK;
}

tsg_status_t tsg_target_pil_step(tsg_target_pil_t *io)
{
    size_t j;
    if (io == NULL) {
        return TSG_STATUS_ERR_ARG;
    }
    for (j = 0u; j < (size_t)TSG_NU_MAX; ++j) {
        io->u[j] = (tsg_real_t)0; /* a force step writes u[0], u[1] only */
    }
    io->status = tsg_step(&io->inst, io->y, io->r, io->v, io->u);
    for (j = 0u; j < (size_t)TSG_NX; ++j) {
        io->xhat[j] = io->inst.xhat[j];
    }
    for (j = 0u; j < (size_t)TSG_NY; ++j) {
        io->lhat[j] = io->inst.lhat[j];
    }
    return io->status;
}
