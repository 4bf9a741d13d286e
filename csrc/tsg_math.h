/**
 * @file tsg_math.h
 * @brief Precision-selected libm calls and constants shared by tsg_ctrl.c and the
 *        design-specialized step files that `tsgyro-rt synth --step` writes (internal).
 */
#ifndef TSG_MATH_H
#define TSG_MATH_H

#include <math.h>

#include "tsg_ctrl.h"

#ifdef TSG_USE_FLOAT
#define TSG_EXP2(a) exp2f(a) /**< 2^a in the build's precision */
#define TSG_LOG2(a) log2f(a) /**< log2 a in the build's precision */
#define TSG_SQRT(a) sqrtf(a) /**< square root in the build's precision */
#define TSG_FABS(a) fabsf(a) /**< absolute value in the build's precision */
#else
#define TSG_EXP2(a) exp2(a) /**< 2^a in the build's precision */
#define TSG_LOG2(a) log2(a) /**< log2 a in the build's precision */
#define TSG_SQRT(a) sqrt(a) /**< square root in the build's precision */
#define TSG_FABS(a) fabs(a) /**< absolute value in the build's precision */
#endif

#define TSG_ZERO TSG_R(0) /**< 0 in the build's precision */
#define TSG_ONE TSG_R(1)  /**< 1 in the build's precision */

#endif /* TSG_MATH_H */
