/**
 * @file tsg_fastmath_host.c
 * @brief Host-only batch driver of tsg_fast_pow2f() (see tsg_fastmath_host.h).
 */
#include "tsg_fastmath_host.h"

#include "../tsg_fastmath.h"

void tsg_fast_pow2f_n(size_t n, const float *a, const float *alpha, const float *beta, float *pa, float *pb)
{
    size_t i;
    for (i = 0; i < n; ++i) {
        tsg_fast_pow2f(a[i], alpha[i], beta[i], &pa[i], &pb[i]);
    }
}
