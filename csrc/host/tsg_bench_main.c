/**
 * @file tsg_bench_main.c
 * @brief Standalone step runner over a trace CSV, for instruction counts (callgrind); host only.
 *
 * Reads a trace in the replay input format (columns y1,y2,r1,r2,r3,r4,v1,v2,v3,v4,
 * header row optional), resets the controller to xhat0 and runs tsg_step() over
 * the rows, repeating the trace (with a reset) until STEPS steps are done. It
 * prints the number of steps, the OR of the statuses and a checksum of u.
 * `tsgyro-rt bench --instructions` builds it with the design's header and runs
 *   valgrind --tool=callgrind --toggle-collect=tsg_step ./tsg_bench_main TRACE.csv STEPS a,b,c,d
 * so that only tsg_step (with the libm calls it makes) is counted.
 *
 * Build (the gains header is chosen by two macros):
 *   cc -std=c99 -O2 -ffp-contract=off -Icsrc -IDIR '-DTSG_BENCH_HEADER="NAME.h"' \
 *      -DTSG_BENCH_PARAMS=TSG_NAME_PARAMS_INIT csrc/tsg_ctrl.c csrc/host/tsg_bench_main.c -lm
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "tsg_ctrl.h"

#include TSG_BENCH_HEADER

/** Parameters of the benchmarked design (flash, as firmware would place them). */
static const tsg_params_t bench_params = TSG_BENCH_PARAMS;

/** @brief Parses one CSV line of 10 numbers.
 *  @param[in]  line text
 *  @param[out] row  the 10 values
 *  @return 1 on success, 0 for a header or malformed line */
static int parse_row(const char *line, double row[10])
{
    const char *p = line;
    int c;
    for (c = 0; c < 10; ++c) {
        char *end;
        row[c] = strtod(p, &end);
        if (end == p) {
            return 0;
        }
        p = end;
        if (c < 9) {
            if (*p != ',') {
                return 0;
            }
            ++p;
        }
    }
    return 1;
}

int main(int argc, char **argv)
{
    FILE *fh;
    char line[1024];
    size_t cap = 1024;
    size_t n = 0;
    size_t steps;
    size_t k;
    size_t row = 0;
    double *buf;
    double x0d[TSG_NX] = {0.0, 0.0, 0.0, 0.0};
    tsg_real_t x0[TSG_NX];
    tsg_real_t y[TSG_NY];
    tsg_real_t r[TSG_NX];
    tsg_real_t v[TSG_NX];
    tsg_real_t u[TSG_NU];
    tsg_status_t all = TSG_STATUS_OK;
    double checksum = 0.0;
    tsg_instance_t inst;
    int j;

    if (argc < 3) {
        fprintf(stderr, "usage: %s TRACE.csv STEPS [xhat0 as a,b,c,d]\n", argv[0]);
        return 2;
    }
    steps = (size_t)strtoul(argv[2], NULL, 10);
    if (argc > 3 && sscanf(argv[3], "%lf,%lf,%lf,%lf", &x0d[0], &x0d[1], &x0d[2], &x0d[3]) != 4) {
        fprintf(stderr, "xhat0: expected a,b,c,d\n");
        return 2;
    }
    for (j = 0; j < TSG_NX; ++j) {
        x0[j] = (tsg_real_t)x0d[j];
    }
    fh = fopen(argv[1], "r");
    if (fh == NULL) {
        fprintf(stderr, "%s: cannot open\n", argv[1]);
        return 2;
    }
    buf = (double *)malloc(cap * 10 * sizeof(double));
    while (buf != NULL && fgets(line, (int)sizeof line, fh) != NULL) {
        if (!parse_row(line, &buf[n * 10])) {
            continue;
        }
        if (++n == cap) {
            double *nb = (double *)realloc(buf, 2 * cap * 10 * sizeof(double));
            if (nb == NULL) {
                free(buf);
                buf = NULL;
                break;
            }
            buf = nb;
            cap *= 2;
        }
    }
    fclose(fh);
    if (buf == NULL || n == 0) {
        fprintf(stderr, "%s: no trace rows\n", argv[1]);
        free(buf);
        return 2;
    }
    if (tsg_init(&inst, &bench_params) != TSG_STATUS_OK || tsg_reset(&inst, x0) != TSG_STATUS_OK) {
        fprintf(stderr, "tsg_init failed: invalid parameters\n");
        free(buf);
        return 2;
    }
    for (k = 0; k < steps; ++k) {
        const double *q;
        if (row == n) {
            (void)tsg_reset(&inst, x0);
            row = 0;
        }
        q = &buf[row * 10];
        for (j = 0; j < TSG_NY; ++j) {
            y[j] = (tsg_real_t)q[j];
        }
        for (j = 0; j < TSG_NX; ++j) {
            r[j] = (tsg_real_t)q[2 + j];
            v[j] = (tsg_real_t)q[6 + j];
        }
        all |= tsg_step(&inst, y, r, v, u);
        checksum += (double)u[0] + (double)u[1] + (double)u[2] + (double)u[3];
        ++row;
    }
    printf("steps %lu trace_rows %lu status 0x%04x checksum %.17g\n", (unsigned long)steps, (unsigned long)n,
           (unsigned)all, checksum);
    free(buf);
    return 0;
}
