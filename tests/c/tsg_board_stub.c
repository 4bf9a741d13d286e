/**
 * @file tsg_board_stub.c
 * @brief Test board for csrc/examples/tsg_isr_example.c: a main() that plays the timer interrupt.
 *
 * Reads one control period per line from stdin, ten C99 hex floats (y1 y2 r1..r4 v1..v4),
 * calls TIM2_IRQHandler() once per line and prints what the example does with the step:
 * "u <hex floats>" per board_write_actuators() call and "fault 0x<status>" per
 * board_report_fault() call. tests/test_cmake.py links it with the example and the CMake
 * library and compares the printed u, bit for bit, with the cffi build of the same core.
 */
#include <stdint.h>
#include <stdio.h>

#include "tsg_ctrl.h"

void board_read_position(tsg_real_t y[TSG_NY]);
void board_reference(uint32_t k, tsg_real_t r[TSG_NX], tsg_real_t v[TSG_NX]);
void board_write_actuators(const tsg_real_t u[TSG_NU]);
void board_report_fault(tsg_status_t status);
int controller_init(const tsg_real_t xhat0[TSG_NX]);
void TIM2_IRQHandler(void);

/** The period being played: y, r, v of the current input line. */
static double row[TSG_NY + 2 * TSG_NX];

/** @brief Measured positions of the current period.
 *  @param[out] y x, y */
void board_read_position(tsg_real_t y[TSG_NY])
{
    int j;
    for (j = 0; j < TSG_NY; ++j) {
        y[j] = (tsg_real_t)row[j];
    }
}

/** @brief Reference and rate of the current period.
 *  @param[in]  k sample index (unused: the line is the period)
 *  @param[out] r reference
 *  @param[out] v rate */
void board_reference(uint32_t k, tsg_real_t r[TSG_NX], tsg_real_t v[TSG_NX])
{
    int j;
    (void)k;
    for (j = 0; j < TSG_NX; ++j) {
        r[j] = (tsg_real_t)row[TSG_NY + j];
        v[j] = (tsg_real_t)row[TSG_NY + TSG_NX + j];
    }
}

/** @brief Prints the command.
 *  @param[in] u the inputs */
void board_write_actuators(const tsg_real_t u[TSG_NU])
{
    int j;
    printf("u");
    for (j = 0; j < TSG_NU; ++j) {
        printf(" %a", (double)u[j]);
    }
    printf("\n");
}

/** @brief Prints the status of a fault or an informational event.
 *  @param[in] status the step's status bits */
void board_report_fault(tsg_status_t status)
{
    printf("fault 0x%lx\n", (unsigned long)status);
}

/** @brief Initializes the controller (xhat0 = 0), then one interrupt per input line.
 *  @return 0, or 1 if the controller refuses its parameters or an input line is malformed */
int main(void)
{
    int j;
    if (controller_init(NULL) != 0) {
        printf("init failed\n");
        return 1;
    }
    for (;;) {
        for (j = 0; j < TSG_NY + 2 * TSG_NX; ++j) {
            int got = scanf("%la", &row[j]);
            if (got == EOF && j == 0) {
                return 0;
            }
            if (got != 1) {
                printf("bad input\n");
                return 1;
            }
        }
        TIM2_IRQHandler();
    }
}
