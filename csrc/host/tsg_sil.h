/**
 * @file tsg_sil.h
 * @brief Host-only software-in-the-loop loop: the C step closed around a nonlinear plant.
 *
 * Stands in for the DSP/FPGA target: at each sample k the measurement of the
 * plant state is fed to tsg_step() (timed with a monotonic clock around the call
 * alone), and u_k is held over the period (ZOH) while the nonlinear gyroscope
 * (DESIGN.md section 1, cubic springs) is integrated with RK4 substeps. Not part of
 * the firmware sources. The plant always runs in double.
 */
#ifndef TSG_SIL_H
#define TSG_SIL_H

#include <stddef.h>
#include <stdint.h>

#include "../tsg_ctrl.h"
#include "tsg_rng.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Nondimensional plant coefficients (x'' + a1 x' + b1 y' + c1 x + d1 y + e1 x^3 = u3 + dx, ...). */
typedef struct {
    double a1, a2, b1, b2, c1, c2, d1, d2, e1, e2;
} tsg_plant_coef_t;

/**
 * @brief Controller step of the SIL loop (the default is tsg_step(); a hook may run the step elsewhere).
 * @param[in]     ctx  the config's step_ctx
 * @param[in,out] inst controller instance
 * @param[in]     y    measurement
 * @param[in]     r    reference
 * @param[in]     v    reference rate
 * @param[out]    u    command (4 entries; a force design writes u[0], u[1])
 * @return the step status
 */
typedef uint32_t (*tsg_sil_step_fn)(void *ctx, tsg_instance_t *inst, const tsg_real_t y[2],
                                    const tsg_real_t r[4], const tsg_real_t v[4], tsg_real_t u[4]);

/**
 * @brief A controller step over TSG_SIL_LANES instances of one design at once, the same bits as
 *        TSG_SIL_LANES calls of tsg_step() (the batched loop's fast path: tsg_step_lanes()).
 * @param[in,out] inst TSG_SIL_LANES distinct instances (one twice is not two steps of it)
 * @param[in]     y    measured positions of each
 * @param[in]     r    reference state (shared)
 * @param[in]     v    reference rate (shared)
 * @param[out]    u    command of each (4 entries; a force design writes u[0], u[1])
 * @param[out]    st   step status of each
 */
typedef void (*tsg_sil_lanes_fn)(tsg_instance_t *const inst[], const tsg_real_t y[][2], const tsg_real_t r[4],
                                 const tsg_real_t v[4], tsg_real_t u[][4], uint32_t st[]);

/**
 * @brief The design-specialized step over TSG_SIL_LANES instances (a tsg_sil_lanes_fn), written by the
 *        package's code generator beside a specialized step (python/tsgyro_rt/codegen.py, lanes_source())
 *        for the batched loop of a host build: not part of the core, and absent from builds without it.
 * @param[in,out] inst TSG_SIL_LANES distinct instances, bound to the specialized step's parameters
 * @param[in]     y    measured positions of each
 * @param[in]     r    reference state (shared)
 * @param[in]     v    reference rate (shared)
 * @param[out]    u    command of each
 * @param[out]    st   step status of each, as tsg_step() returns it
 */
void tsg_step_lanes(tsg_instance_t *const inst[], const tsg_real_t y[][2], const tsg_real_t r[4],
                    const tsg_real_t v[4], tsg_real_t u[][4], uint32_t st[]);

/** Constant configuration of a SIL run. */
typedef struct {
    tsg_plant_coef_t coef; /**< the plant's own coefficients */
    double h;              /**< control period, model time */
    int substeps;          /**< RK4 steps per period (>= 1) */
    int delay;             /**< 1: u_k is applied over [t_{k+1}, t_{k+2}) (one-sample computation delay) */
    double quant;          /**< quantization step of the measurement, 0 = off */
    double act_max[4];     /**< actuator limits |u_j| <= act_max[j] on the plant side, 0 = off */
    int hold_on_error;     /**< fault path: 1 holds the last valid command when a step fails, 0 applies u = 0 */
    int plant_input;       /**< which command entries drive the plant (the commands u, u_applied are always
                                recorded as the step wrote them, 4 columns): TSG_SIL_PLANT_PAPER (0): all four rows,
                                B = I4; TSG_SIL_PLANT_FORCE (1): a force design, u1, u2 on rows 3, 4;
                                TSG_SIL_PLANT_DROP_U12 (2): a paper design on the physical plant, u3, u4 on rows
                                3, 4 and u1, u2 dropped */
    tsg_sil_step_fn step; /**< controller step; NULL = tsg_step(inst, y, r, v, u) */
    void *step_ctx;       /**< passed to step as ctx */
    tsg_sil_lanes_fn step_lanes; /**< the step over TSG_SIL_LANES instances (tsg_step_lanes()), used by
                                      tsg_sil_batch_run() for the full blocks of lanes in the steps it does not
                                      time when step is NULL; NULL = instance by instance */
} tsg_sil_config_t;

#define TSG_SIL_PLANT_PAPER 0    /**< tsg_sil_config_t.plant_input: B = I4 */
#define TSG_SIL_PLANT_FORCE 1    /**< tsg_sil_config_t.plant_input: forces u1, u2 on rows 3, 4 */
#define TSG_SIL_PLANT_DROP_U12 2 /**< tsg_sil_config_t.plant_input: u3, u4 on rows 3, 4, u1, u2 dropped */

/** State of a SIL run carried between calls (runs may be split into chunks). */
typedef struct {
    double X[4];          /**< plant state at t_k */
    double u_prev[4];     /**< last command, applied next period when delay = 1 */
    double u_valid[4];    /**< last command of a step without error status */
    int64_t step_ns_sum;  /**< time spent in tsg_step */
    int64_t plant_ns_sum; /**< time spent integrating the plant */
    int64_t loop_ns_sum;  /**< time spent in tsg_sil_run altogether */
} tsg_sil_state_t;

/**
 * @brief Runs n control periods of the closed loop.
 * @param[in,out] inst   controller instance (initialized, reset)
 * @param[in]     cfg    run configuration
 * @param[in,out] st     loop state (plant state, delayed input, time sums)
 * @param[in]     n      number of periods
 * @param[in]     r      references r_k, n x 4
 * @param[in]     v      reference rates v_k, n x 4
 * @param[in]     noise  additive measurement noise, n x 2 (a NaN injects a fault)
 * @param[in]     dist   disturbance [dx, dy] on the half-substep grid of the n periods,
 *                       (2 * substeps * n + 1) x 2 (first row at t_k of the first period)
 * @param[out]    y_out  measurement fed to the step at each t_k (noise, faults, quantization), n x 2
 * @param[out]    x_out  plant state at each t_k, n x 4
 * @param[out]    xhat_out estimate at each t_k (before the step), n x 4
 * @param[out]    lhat_out disturbance estimate at each t_k (before the step), n x 2
 * @param[out]    u_out  command u_k of each step after the fault path, n x 4
 * @param[out]    ua_out input applied to the plant over each period, n x 4
 * @param[out]    status step status, n values
 * @param[out]    step_ns time of each tsg_step call in ns, n values
 * @return 0, or -1 for an invalid argument (nothing done)
 */
int tsg_sil_run(tsg_instance_t *inst, const tsg_sil_config_t *cfg, tsg_sil_state_t *st, size_t n,
                const tsg_real_t *r, const tsg_real_t *v, const double *noise, const double *dist,
                double *y_out, double *x_out, double *xhat_out, double *lhat_out, double *u_out, double *ua_out,
                uint32_t *status, int64_t *step_ns);

/** Number of tracking-error signals of tsg_metrics_t: s = r - xhat (0..3), then the true error r - x (4..7). */
#define TSG_METRICS_NE 8

/**
 * Online metrics of a SIL run, accumulated step by step (tsg_metrics_update()) in the
 * order of the run, so that every sum equals numpy's sequential sum along axis 0 of the
 * full traces (python/tsgyro_rt/metrics.py: OnlineMetrics turns it into the metric dict).
 * Minima and maxima ignore NaN and record it in the *_nan flags (numpy's min/max propagate NaN).
 */
typedef struct {
    uint64_t steps;                    /**< steps accumulated so far (index of the next one) */
    uint64_t final_start;              /**< first step of the final band (last 10 % of the run) */
    double band[TSG_METRICS_NE];       /**< settling band of each error */
    double budget_ns;                  /**< real-time budget of one step, ns */
    double e_first[TSG_METRICS_NE];    /**< error at step 0 */
    double e_last[TSG_METRICS_NE];     /**< error at the last step */
    double e_min[TSG_METRICS_NE];      /**< minimum of the error (NaN ignored) */
    double e_max[TSG_METRICS_NE];      /**< maximum of the error (NaN ignored) */
    double e_absmax[TSG_METRICS_NE];   /**< maximum of |error| (NaN ignored) */
    uint32_t e_nan[TSG_METRICS_NE];    /**< 1 once the error was NaN */
    int64_t last_out[TSG_METRICS_NE];  /**< last step with !(|error| <= band), -1 for none */
    double tail_min[TSG_METRICS_NE];   /**< minimum of the error after last_out */
    double tail_max[TSG_METRICS_NE];   /**< maximum of the error after last_out */
    double fin_min[TSG_METRICS_NE];    /**< minimum over the final band (NaN ignored) */
    double fin_max[TSG_METRICS_NE];    /**< maximum over the final band (NaN ignored) */
    uint32_t fin_nan[TSG_METRICS_NE];  /**< 1 once the error was NaN in the final band */
    uint64_t est_rows;                 /**< steps whose estimation error x - xhat has no NaN */
    double est_sq[4];                  /**< sum of (x - xhat)^2 over those steps */
    double est_max[4];                 /**< maximum of |x - xhat| over those steps */
    double de_sq[2];                   /**< sum of (d - lhat)^2 */
    double de_max[2];                  /**< maximum of |d - lhat| (NaN ignored) */
    uint32_t de_nan[2];                /**< 1 once d - lhat was NaN */
    double u_sq[4];                    /**< sum of u^2 */
    double u_tv[4];                    /**< sum of |u_k - u_{k-1}| */
    double u_max[4];                   /**< maximum of |u| (NaN ignored) */
    double u_prev[4];                  /**< u of the last step */
    uint32_t u_nan[4];                 /**< 1 once u was NaN */
    uint64_t deadline_misses;          /**< steps with step_ns > budget_ns */
    uint64_t status_bits[32];          /**< steps with status bit b set */
    int64_t ns_max;                    /**< largest step time, ns */
    uint64_t ns_over;                  /**< steps whose time is past the histogram's last bin */
    uint64_t timed;                    /**< steps whose time was added (all of tsg_metrics_update's; the
                                            sampled ones of tsg_sil_batch_run) */
} tsg_metrics_t;

/**
 * @brief Starts an empty accumulation.
 * @param[out] m           accumulator
 * @param[in]  final_start first step of the final band
 * @param[in]  band        settling band of each of the TSG_METRICS_NE errors
 * @param[in]  budget_ns   real-time budget of one step, ns
 * @return 0, or -1 for a NULL argument
 */
int tsg_metrics_init(tsg_metrics_t *m, uint64_t final_start, const double band[TSG_METRICS_NE], double budget_ns);

/**
 * @brief Adds n consecutive steps of a run to the accumulator.
 *
 * Step times go to a histogram of 1 ns bins: hist[t] counts the steps of t ns
 * (negative times in bin 0), times of hist_bins ns and more count in ns_over.
 * @param[in,out] m        accumulator
 * @param[in]     n        number of steps
 * @param[in]     r        references r_k, n x 4
 * @param[in]     x        plant states, n x 4
 * @param[in]     xhat     estimates before the step, n x 4
 * @param[in]     d        disturbances, n rows of 2, row k at d[k * d_stride]
 * @param[in]     d_stride doubles between consecutive rows of d (2 when contiguous)
 * @param[in]     lhat     disturbance estimates before the step, n x 2
 * @param[in]     u        commands, n x 4
 * @param[in]     status   step status, n values
 * @param[in]     step_ns  step times in ns, n values
 * @param[in,out] hist     histogram of the step times, hist_bins counters
 * @param[in]     hist_bins number of 1 ns bins
 * @return 0, or -1 for a NULL argument or d_stride < 2 (nothing done)
 */
int tsg_metrics_update(tsg_metrics_t *m, size_t n, const double *r, const double *x, const double *xhat,
                       const double *d, size_t d_stride, const double *lhat, const double *u,
                       const uint32_t *status, const int64_t *step_ns, uint64_t *hist, size_t hist_bins);

/** Instances per block of the batched plant (struct-of-arrays rows are padded to a multiple of it). */
#define TSG_SIL_LANES 8
/** Most deterministic (sine, step) disturbance terms of a batch. */
#define TSG_SIL_MAX_TERMS 16
#define TSG_SIL_DIST_SINE 0 /**< tsg_sil_signals_t.kind: amp sin(freq t + phase) */
#define TSG_SIL_DIST_STEP 1 /**< tsg_sil_signals_t.kind: amp for t >= time, else 0 */

/** The time signals shared by the instances of a batch: reference, deterministic disturbance, faults. */
typedef struct {
    double ref_amp[2];                     /**< reference amplitudes Ax, Ay */
    double ref_freq[2];                    /**< reference frequencies wx, wy (rad per model time) */
    int rate_analytic;                     /**< 1: v = dX_r/dt, 0: v_k = (r_{k+1} - r_k) / h */
    int n_terms;                           /**< deterministic disturbance terms (0..TSG_SIL_MAX_TERMS) */
    int kind[TSG_SIL_MAX_TERMS];           /**< TSG_SIL_DIST_SINE or TSG_SIL_DIST_STEP */
    double amp[TSG_SIL_MAX_TERMS][2];      /**< amplitude of each term on dx, dy */
    double freq[TSG_SIL_MAX_TERMS][2];     /**< frequency of a sine term */
    double phase[TSG_SIL_MAX_TERMS][2];    /**< phase of a sine term */
    double time[TSG_SIL_MAX_TERMS];        /**< switch-on time of a step term */
    const uint64_t *nan_steps;             /**< step indices of NaN measurements, increasing (may be NULL) */
    size_t n_nan;                          /**< entries of nan_steps */
} tsg_sil_signals_t;

/**
 * The K independent closed loops of a batch and their state between calls, struct of
 * arrays: an array "R x P" holds R rows of P = stride values, row j of instance i at
 * [j * P + i]. Every array is the caller's (no allocation here); the padding columns
 * K..P-1 are integrated like the others and must hold finite numbers (zeros).
 */
typedef struct {
    size_t n_inst;                  /**< K instances */
    size_t stride;                  /**< P: K rounded up to a multiple of TSG_SIL_LANES */
    size_t n_noise;                 /**< noise (Ornstein-Uhlenbeck) disturbance terms per instance */
    tsg_instance_t *const *inst;    /**< K controller instances (initialized and reset, one design) */
    const double *coef;             /**< plant coefficients, 10 x P (a1 a2 b1 b2 c1 c2 d1 d2 e1 e2) */
    double *X;                      /**< plant state, 4 x P */
    double *u_prev;                 /**< last command (delay = 1), 4 x P */
    double *u_valid;                /**< last command of a step without error status, 4 x P */
    double *pin;                    /**< scratch: plant input of the period, 4 x P */
    const double *sens_rms;         /**< sensor noise rms, 2 x P (0, 0: no draws) */
    tsg_rng_t *sens_rng;            /**< sensor-noise stream of each instance, K */
    const double *ou_rms;           /**< rms of each noise term on dx, dy, (n_noise * 2) x P */
    const double *ou_a;             /**< exp(-bandwidth dt_grid) of each noise term, n_noise x P */
    const double *ou_b;             /**< sqrt(1 - a^2), n_noise x P */
    double *ou_z;                   /**< unit process of each term at the current grid point, (n_noise * 2) x P */
    tsg_rng_t *ou_rng;              /**< stream of each noise term, n_noise x K (term-major) */
    tsg_metrics_t *const *metrics;  /**< online metrics of each instance, K */
    uint64_t *const *hist;          /**< step-time histogram of each instance, K arrays of hist_bins */
    size_t hist_bins;               /**< bins of each histogram */
    tsg_metrics_t *const *sigma;    /**< force design: metrics fed with r = [sigma_x, sigma_y, 0, 0],
                                         x = xhat = 0 (its s is the sliding variable), K; NULL: none */
    double lam[2];                  /**< lambda of the force design's sliding variable */
    int lean;                       /**< 1: the metrics accumulate a campaign's columns only (the settling
                                         of s, the sums of (d - lhat)^2 and u^2, the status bits; the
                                         other fields stay as tsg_metrics_init() set them) */
    uint64_t after_start;           /**< first step of the after-window of after_max */
    double *after_max;              /**< max |r - x| per component over the steps >= after_start, 4 x K */
    uint32_t *after_nan;            /**< 1 once r - x was NaN there, 4 x K */
    uint64_t timing_every;          /**< the clock is read around the steps k with k % timing_every == 0 */
    uint64_t k;                     /**< next step index (0 at the start) */
    size_t nan_pos;                 /**< next entry of the signals' nan_steps */
    int started;                    /**< 0 before the first step: the noise processes are not drawn yet */
    double r_next[4];               /**< reference at t_k (carried from the previous step) */
    double d_next[2];               /**< deterministic disturbance at t_k (carried) */
    int64_t step_ns_sum;            /**< time in the timed steps (all instances) */
    int64_t plant_ns_sum;           /**< time integrating the plant in the timed steps */
    uint64_t timed_steps;           /**< steps timed (each counts once, whatever K) */
    int64_t loop_ns_sum;            /**< time spent in tsg_sil_batch_run altogether */
} tsg_sil_batch_t;

/** Per-step outputs of a batch call (any pointer NULL: not written), rows step-major: row k * K + i. */
typedef struct {
    double *y;        /**< measurement fed to the step, 2 per row */
    double *x;        /**< plant state at t_k, 4 per row */
    double *xhat;     /**< estimate before the step, 4 per row */
    double *lhat;     /**< disturbance estimate before the step, 2 per row */
    double *u;        /**< command after the fault path, 4 per row */
    double *ua;       /**< input applied to the plant over the period, 4 per row */
    double *r;        /**< reference (double), 4 per row */
    double *v;        /**< reference rate (double), 4 per row */
    double *d;        /**< disturbance at t_k, 2 per row */
    uint32_t *status; /**< step status, 1 per row */
    int64_t *step_ns; /**< step time in ns, -1 for a step not timed, 1 per row */
} tsg_sil_trace_t;

/**
 * @brief Advances the K closed loops of a batch by n control periods, in one call.
 *
 * Per period k, the shared signals are evaluated once (reference r_k and its rate,
 * the deterministic disturbance on the half-substep grid t = g h / (2 S)); per
 * instance the measurement (plant position + sensor noise from its stream, NaN at a
 * fault step, quantization), the controller step (cfg->step or tsg_step, timed when
 * k % timing_every == 0), the fault path, delay and actuator limits, and the online
 * metrics; then the plant (cfg->plant_input; coefficients per instance, cfg->coef is
 * not used) is integrated with RK4 substeps in blocks of TSG_SIL_LANES instances (one
 * block of 2 for a batch of one or two), the
 * disturbance of an instance being the shared one plus its noise terms. Every instance
 * follows the same operations whatever K: instance i of a batch equals the batch of
 * that instance alone, bit for bit.
 * @param[in]     cfg  shared configuration (h, substeps, delay, quant, act_max, hold_on_error,
 *                     plant_input, step, step_ctx)
 * @param[in]     sig  shared time signals
 * @param[in,out] b    the instances and their state
 * @param[in]     n    number of periods
 * @param[out]    tr   per-step outputs (NULL: none)
 * @return 0, or -1 for an invalid argument (nothing done)
 */
int tsg_sil_batch_run(const tsg_sil_config_t *cfg, const tsg_sil_signals_t *sig, tsg_sil_batch_t *b, size_t n,
                      const tsg_sil_trace_t *tr);

/**
 * @brief Right-hand side of the nonlinear plant.
 * @param[in]  c  coefficients
 * @param[in]  X  state [x, y, xd, yd]
 * @param[in]  u  input [u1, u2, u3, u4]
 * @param[in]  d  disturbance [dx, dy]
 * @param[out] dX derivative
 */
void tsg_plant_rhs(const tsg_plant_coef_t *c, const double X[4], const double u[4], const double d[2],
                   double dX[4]);

#ifdef __cplusplus
}
#endif

#endif /* TSG_SIL_H */
