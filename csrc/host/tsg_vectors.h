/**
 * @file tsg_vectors.h
 * @brief Golden test vectors of the control law (host and target test code, not firmware).
 *
 * `tsgyro-rt vectors --design D.toml --out DIR` writes DIR/tsg_vectors.c with the
 * parameters of the design and the vectors computed by the numpy reference;
 * tsg_vector_replay.c runs them through the core. Each vector is independent:
 * it sets the state, runs one step and compares output, new state and status.
 */
#ifndef TSG_VECTORS_H
#define TSG_VECTORS_H

#include "../tsg_ctrl.h"

#ifdef __cplusplus
extern "C" {
#endif

/** One golden step: state before, inputs, and the expected results. */
typedef struct {
    tsg_real_t xhat_in[TSG_NX]; /**< state estimate before the step */
    tsg_real_t lhat_in[TSG_NY]; /**< disturbance estimate before the step */
    tsg_real_t y[TSG_NY];       /**< measurement */
    tsg_real_t r[TSG_NX];       /**< reference */
    tsg_real_t v[TSG_NX];       /**< reference rate */
    tsg_real_t u[TSG_NU];       /**< expected control input */
    tsg_real_t xhat[TSG_NX];    /**< expected state estimate after the step */
    tsg_real_t lhat[TSG_NY];    /**< expected disturbance estimate after the step */
    tsg_status_t status;        /**< expected status */
    tsg_real_t scale[3];        /**< magnitude of the terms that make u, xhat, lhat (error scale) */
} tsg_vector_t;

extern const tsg_params_t tsg_vector_params; /**< parameters the vectors were made with */
extern const tsg_vector_t tsg_vectors[];     /**< the vectors */
extern const unsigned long tsg_vector_count; /**< number of vectors */
extern const char tsg_vector_design[];       /**< design name and hash, for the report */

#ifdef __cplusplus
}
#endif

#endif /* TSG_VECTORS_H */
