/**
 * @file tsg_fastmath_host.h
 * @brief Host-only batch driver of tsg_fast_pow2f() (tests, error sweeps). Not for firmware.
 */
#ifndef TSG_FASTMATH_HOST_H
#define TSG_FASTMATH_HOST_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

/**
 * @brief Runs tsg_fast_pow2f() on n argument triples.
 * @param[in]  n     count
 * @param[in]  a     arguments (n values)
 * @param[in]  alpha first exponents (n values)
 * @param[in]  beta  second exponents (n values)
 * @param[out] pa    |a[i]|^alpha[i] (n values)
 * @param[out] pb    |a[i]|^beta[i] (n values)
 */
void tsg_fast_pow2f_n(size_t n, const float *a, const float *alpha, const float *beta, float *pa, float *pb);

#ifdef __cplusplus
}
#endif

#endif /* TSG_FASTMATH_HOST_H */
