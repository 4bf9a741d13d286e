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
 *
 * With -DTSG_EXAMPLE_FORCE it is the force-mode variant (gains/force_case1.h, DESIGN.md
 * section 6.2): the step writes the two forces of the physical gyroscope (EXAMPLE_NU = 2),
 * and board_reference() must give a v consistent with r: v = (r_{k+1} - r_k)/h in all four
 * rows, with the velocity rows of r the derivative of its position rows. The force law's
 * sliding variable sigma = (r_v - xhat_v) + lambda (r_p - xhat_p) mixes the rows, so a v
 * that disagrees with r (e.g. the analytic rate of a different trajectory) leaves a
 * position error of |v_p - r_v| / lambda.
 */
#include <stdint.h>

#ifdef TSG_EXAMPLE_FORCE
#include "force_case1.h" /* generated: tsgyro-rt synth gains/force_case1.toml --header force_case1.h */
#define EXAMPLE_PARAMS_INIT TSG_FORCE_CASE1_PARAMS_INIT
#define EXAMPLE_NU TSG_FORCE_CASE1_NU /* 2: the forces on x and y */
#else
#include "paper_case1.h" /* generated: tsgyro-rt synth gains/paper_case1.toml --header paper_case1.h */
#define EXAMPLE_PARAMS_INIT TSG_PAPER_CASE1_PARAMS_INIT
#define EXAMPLE_NU TSG_PAPER_CASE1_NU /* 4: the paper's inputs u1..u4 */
#endif
#include "tsg_ctrl.h"

/** @brief Reads the two position pick-offs (model units).
 *  @param[out] y measured x, y */
void board_read_position(tsg_real_t y[TSG_NY]);
/** @brief Reference state and its discrete rate for sample k.
 *  @param[in]  k sample index
 *  @param[out] r reference X_r(t_k)
 *  @param[out] v (r_{k+1} - r_k) / h */
void board_reference(uint32_t k, tsg_real_t r[TSG_NX], tsg_real_t v[TSG_NX]);
/** @brief Drives the actuators (paper mode: velocity and force inputs; force mode: the two forces).
 *  @param[in] u the EXAMPLE_NU inputs */
void board_write_actuators(const tsg_real_t u[EXAMPLE_NU]);
/** @brief Reports a controller fault to the application (log, counter, safe state).
 *  @param[in] status the step's status bits */
void board_report_fault(tsg_status_t status);

/* The application's interface (normally in its own header). */
int controller_init(const tsg_real_t xhat0[TSG_NX]);
void TIM2_IRQHandler(void);

/** Application-owned controller RAM: instance, last valid command, sample counter. */
static tsg_instance_t ctl;
static tsg_real_t u_last[EXAMPLE_NU];
static uint32_t sample;

/**
 * @brief Initializes the controller before the timer is started.
 * @param[in] xhat0 initial estimate, or NULL for zero
 * @return 0 on success, -1 if the parameters or xhat0 are invalid (do not start the loop)
 */
int controller_init(const tsg_real_t xhat0[TSG_NX])
{
    static const tsg_params_t ctl_params = EXAMPLE_PARAMS_INIT; /* parameters in flash */
    int j;
    if (tsg_init(&ctl, &ctl_params) != TSG_STATUS_OK) {
        return -1;
    }
    if (tsg_reset(&ctl, xhat0) != TSG_STATUS_OK) {
        return -1;
    }
    for (j = 0; j < EXAMPLE_NU; ++j) {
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
    tsg_real_t u[TSG_NU_MAX]; /* always large enough; the step writes EXAMPLE_NU entries */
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
        for (j = 0; j < EXAMPLE_NU; ++j) {
            u_last[j] = u[j];
        }
        board_write_actuators(u);
        if ((st & (TSG_STATUS_CLAMP_X | TSG_STATUS_CLAMP_Y | TSG_STATUS_SATURATED)) != 0u) {
            board_report_fault(st); /* informational: outside the T-S sector or saturated */
        }
    }
    ++sample;
}
