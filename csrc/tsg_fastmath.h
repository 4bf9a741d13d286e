/**
 * @file tsg_fastmath.h
 * @brief Fast float |a|^alpha and |a|^beta for the switching terms of the float step.
 *
 * One log2 of |a| (exponent/mantissa split on the bits, degree-8 minimax
 * polynomial of the mantissa on [sqrt(1/2), sqrt(2))) shared by two exp2
 * (exponent bits plus a degree-5 minimax polynomial on [-1/2, 1/2]), float
 * arithmetic only, no division, no table, no libm. About 95 instructions for
 * the pair on a Cortex-M4F at -O2 (against ~500 for two newlib powf calls).
 *
 * Accuracy (docs/verification.md, "Fast sig^alpha (float)"): for finite a != 0,
 * 0 < p <= 2 and a normal exact result, |fast - |a|^p| <= 4e-7 |a|^p
 * (measured maximum 2.9e-7, 4 ulp of the correctly rounded float).
 *
 * The operation order is fixed; python/tsgyro_rt/fastmath.py (fast_pow2f)
 * replays it with numpy float32 and is bit-identical. Needs IEEE single
 * precision evaluated in float (FLT_EVAL_METHOD == 0), round to nearest, and
 * no FMA contraction (-ffp-contract=off).
 *
 * C99, no globals, no stdio, no recursion; reentrant.
 */
#ifndef TSG_FASTMATH_H
#define TSG_FASTMATH_H

#ifdef __cplusplus
extern "C" {
#endif

/**
 * @brief |a|^alpha and |a|^beta, sharing one log2 of |a|.
 *
 * Special values: the sign of a is ignored; a = +-0 gives 0 and 0; |a| = inf
 * gives inf and inf; NaN gives NaN (both propagate to the caller's non-finite
 * check). A subnormal a is scaled by 2^23 first (exact), so it is as accurate
 * as a normal one; with flush-to-zero hardware it counts as 0. A result beyond
 * FLT_MAX is +inf (e.g. a = 1e30, beta = 1.5); a result below FLT_MIN is the
 * subnormal (or 0) nearest to the approximation, rounded once.
 *
 * Exponents: the behaviour is defined for every float exponent. The error bound is
 * documented for 0 < p <= 2; beyond, the log2 error enters multiplied by p (measured:
 * relative error <= 8e-8 p up to p = 1000, <= 5e-5 beyond, where only |a| near 1 has a
 * finite non-zero result). |p| >= 2^14 takes a separate path (one integer compare on the
 * hot path): the result is +inf or 0 once |p log2|a|| >= 2^13; a non-finite p gives
 * 0, 1 or +inf (tsg_init() rejects it anyway).
 *
 * @param[in]  a     argument (any float; its sign is ignored)
 * @param[in]  alpha first exponent (any float; error bound documented for 0 < alpha <= 2)
 * @param[in]  beta  second exponent (any float; error bound documented for 0 < beta <= 2)
 * @param[out] pa    |a|^alpha
 * @param[out] pb    |a|^beta
 */
void tsg_fast_pow2f(float a, float alpha, float beta, float *pa, float *pb);

#ifdef __cplusplus
}
#endif

#endif /* TSG_FASTMATH_H */
