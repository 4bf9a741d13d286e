/**
 * @file tsg_clock.h
 * @brief Host-only monotonic clock for step timing (POSIX clock_gettime); not for firmware.
 *
 * A .c file that includes this must define _POSIX_C_SOURCE (>= 199309L) before
 * any system header, since the project compiles with -std=c99.
 */
#ifndef TSG_CLOCK_H
#define TSG_CLOCK_H

#include <stdint.h>
#include <time.h>

/** @brief Monotonic time.
 *  @return nanoseconds of CLOCK_MONOTONIC (arbitrary origin) */
static inline int64_t tsg_clock_ns(void)
{
    struct timespec ts;
    (void)clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * INT64_C(1000000000) + (int64_t)ts.tv_nsec;
}

#endif /* TSG_CLOCK_H */
