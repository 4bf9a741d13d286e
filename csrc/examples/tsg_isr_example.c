/**
 * @file tsg_isr_example.c
 * @brief Minimal firmware-style integration of the control law (a template, not a product).
 *
 * A timer interrupt fires at the fixed loop rate 1/(h * time_scale) and calls the
 * step with the latest position measurement; the parameters are the generated
 * header's const initializer (flash), the controller state is RAM owned by the
 * application. On an error status the fault path holds the last valid command and
 * reports the fault; the core itself has already left its state untouched.
 *
 * The board_* functions are the firmware's own (ADC/DAC drivers, reference
 * generator, fault handler); they are only declared here. Compiles with the host
 * compiler and with arm-none-eabi-gcc, in double and in float (-DTSG_USE_FLOAT):
 *   cc -std=c99 -pedantic -Wall -Wextra -Werror -Icsrc -Igains -c csrc/examples/tsg_isr_example.c
 */
#include <stdint.h>

#include "paper_case1.h" /* generated: tsgyro-rt synth gains/paper_case1.toml --header paper_case1.h */
#include "tsg_ctrl.h"

/** @brief Reads the two position pick-offs (model units).
 *  @param[out] y measured x, y */
void board_read_position(tsg_real_t y[TSG_NY]);
/** @brief Reference state and its discrete rate for sample k.
 *  @param[in]  k sample index
 *  @param[out] r reference X_r(t_k)
 *  @param[out] v (r_{k+1} - r_k) / h */
void board_reference(uint32_t k, tsg_real_t r[TSG_NX], tsg_real_t v[TSG_NX]);
/** @brief Drives the actuators (velocity and force inputs).
 *  @param[in] u the four inputs */
void board_write_actuators(const tsg_real_t u[TSG_NU]);
/** @brief Reports a controller fault to the application (log, counter, safe state).
 *  @param[in] status the step's status bits */
void board_report_fault(tsg_status_t status);

/* The application's interface (normally in its own header). */
int controller_init(const tsg_real_t xhat0[TSG_NX]);
void TIM2_IRQHandler(void);

/** Application-owned controller RAM: instance, last valid command, sample counter. */
static tsg_instance_t ctl;
static tsg_real_t u_last[TSG_NU];
static uint32_t sample;

/**
 * @brief Initializes the controller before the timer is started.
 * @param[in] xhat0 initial estimate, or NULL for zero
 * @return 0 on success, -1 if the parameters or xhat0 are invalid (do not start the loop)
 */
int controller_init(const tsg_real_t xhat0[TSG_NX])
{
    static const tsg_params_t ctl_params = TSG_PAPER_CASE1_PARAMS_INIT; /* parameters in flash */
    int j;
    if (tsg_init(&ctl, &ctl_params) != TSG_STATUS_OK) {
        return -1;
    }
    if (tsg_reset(&ctl, xhat0) != TSG_STATUS_OK) {
        return -1;
    }
    for (j = 0; j < TSG_NU; ++j) {
        u_last[j] = TSG_R(0);
    }
    sample = 0u;
    return 0;
}

/** @brief Timer interrupt at the loop rate: one control period. */
void TIM2_IRQHandler(void)
{
    tsg_real_t y[TSG_NY];
    tsg_real_t r[TSG_NX];
    tsg_real_t v[TSG_NX];
    tsg_real_t u[TSG_NU];
    tsg_status_t st;

    board_read_position(y);
    board_reference(sample, r, v);
    st = tsg_step(&ctl, y, r, v, u);
    if ((st & TSG_STATUS_ERR_MASK) != 0u) {
        /* fault path: the step was not taken (u = 0, state held); keep the last valid command */
        board_write_actuators(u_last);
        board_report_fault(st);
    } else {
        int j;
        for (j = 0; j < TSG_NU; ++j) {
            u_last[j] = u[j];
        }
        board_write_actuators(u);
        if ((st & (TSG_STATUS_CLAMP_X | TSG_STATUS_CLAMP_Y | TSG_STATUS_SATURATED)) != 0u) {
            board_report_fault(st); /* informational: outside the T-S sector or saturated */
        }
    }
    ++sample;
}
