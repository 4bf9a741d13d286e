"""Software-in-the-loop harness: the compiled C step closed around the nonlinear plant.

The loop itself runs in C (``csrc/host/tsg_sil.c``): per period it samples the
plant, calls ``tsg_step`` (timed around the call alone with a monotonic clock)
and integrates the cubic-spring gyroscope with RK4 substeps, u held (ZOH).
Python prepares the signals (reference, its rate, the disturbance on the
half-substep grid, sensor noise and injected faults) and evaluates the run.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .controller import Controller
from .design import load_design
from .errors import TsgError
from .model import Coefficients, coefficients
from .params import StepParams, from_synthesis
from .scenario import Scenario, discrete_rate
from .synth import synthesize

#: Steps per call of the C loop (the progress line is updated between calls).
CHUNK = 20000

ProgressFn = Callable[[int, int], None]


@dataclass
class SilRun:
    """Traces and timing of one SIL run.

    Attributes
    ----------
    scenario : Scenario
    t : ndarray, (n,)
        Sample times t_k.
    y : ndarray, (n, 2)
        Measurement fed to the step (with noise, faults and quantization).
    X, Xhat, Xr : ndarray, (n, 4)
        Plant state, estimate (before the step) and reference at t_k.
    v : ndarray, (n, 4)
        Reference rate passed to the step.
    u, u_applied : ndarray, (n, 4)
        Command u_k and the input the plant saw over [t_k, t_k + h).
    d : ndarray, (n, 2)
        Disturbance at t_k.
    lhat : ndarray, (n, 2)
        DOB estimate at t_k (before the step).
    status : ndarray, (n,) uint32
    step_ns : ndarray, (n,) int64
        Time of each tsg_step call.
    h, time_scale : float
    precision : str
    time_split : dict
        Seconds spent in the step, the plant, the C loop's bookkeeping, and in
        Python (signal preparation, calls), and the closed-loop throughput.
    notes : list of str
        Things a user should know (header of another design, faults past the end).
    """

    scenario: Scenario
    t: np.ndarray
    y: np.ndarray
    X: np.ndarray
    Xhat: np.ndarray
    Xr: np.ndarray
    v: np.ndarray
    u: np.ndarray
    u_applied: np.ndarray
    d: np.ndarray
    lhat: np.ndarray
    status: np.ndarray
    step_ns: np.ndarray
    h: float
    time_scale: float
    precision: str
    time_split: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def budget_ns(self) -> float:
        """Real-time budget of one step: h * time_scale (DESIGN.md section 8)."""
        return self.h * self.time_scale * 1e9

    def save_npz(self, path: Path) -> None:
        """Write the traces (t, X, Xhat, X_r, v, u, d, lhat, status, step_ns, u_applied, y)."""
        np.savez_compressed(path, t=self.t, y=self.y, v=self.v, X=self.X, Xhat=self.Xhat, X_r=self.Xr, u=self.u, d=self.d,
                            lhat=self.lhat, status=self.status, step_ns=self.step_ns, u_applied=self.u_applied)


def header_time_scale(header: Path) -> float | None:
    """time_scale of a generated header (its ``TSG_<NAME>_TIME_SCALE`` macro), or None."""
    from .export import header_timing

    return header_timing(header)[1]


def build_controller(sc: Scenario) -> tuple[Controller, Coefficients, float]:
    """The controller, the plant's coefficients and the time scale of a scenario.

    With a header the core is compiled with it (what firmware runs); otherwise the
    design is synthesized now. ``dob = false`` sets the DOB gain bd to zero.
    """
    design = load_design(sc.design)
    coef = coefficients(design.plant).scaled(sc.plant_uncertainty)
    if sc.header is not None:
        ctl = Controller.from_header(sc.header, precision=sc.precision, fast_pow=sc.fast_pow)
        ts = header_time_scale(sc.header) or design.time_scale
        if not sc.dob:
            ctl = Controller(ctl.params.with_(bd=0.0), precision=sc.precision, fast_pow=sc.fast_pow)
    else:
        params: StepParams = from_synthesis(synthesize(design))
        if not sc.dob:
            params = params.with_(bd=0.0)
        ctl = Controller(params, precision=sc.precision, fast_pow=sc.fast_pow)
        ts = design.time_scale
    return ctl, coef, ts


def run(sc: Scenario, duration: float | None = None, progress: ProgressFn | None = None) -> SilRun:
    """Run a scenario in the loop.

    Parameters
    ----------
    sc : Scenario
    duration : float, optional
        Overrides the scenario's duration (model time).
    progress : callable, optional
        ``progress(done, total)`` after each chunk of steps.

    Returns
    -------
    SilRun

    Raises
    ------
    TsgError
        On a controller that cannot be built or a loop argument error.
    """
    t_start = time.perf_counter()
    ctl, coef, time_scale = build_controller(sc)
    h = ctl.params.h
    T = sc.duration if duration is None else duration
    if not T > 0:
        raise TsgError(f"duration must be > 0, got {T}")
    n = max(1, int(round(T / h)))
    S = sc.substeps
    t = np.arange(n) * h
    R_all = sc.reference(np.arange(n + 1) * h)
    Xr = R_all[:-1]
    V = discrete_rate(R_all, h) if sc.rate == "discrete" else sc.reference_rate_analytic(t)
    grid = np.arange(2 * S * n + 1) * (h / (2 * S))
    dist = np.ascontiguousarray(sc.disturbance(grid))
    rng = np.random.default_rng(sc.sensor_seed)
    noise = rng.standard_normal((n, 2)) * sc.noise_rms if np.any(sc.noise_rms > 0) else np.zeros((n, 2))
    notes: list[str] = []
    for k in sc.nan_steps:
        if k < n:
            noise[k, :] = np.nan
        else:
            notes.append(f"nan_steps: step {k} is past the end of the run ({n} steps); ignored")
    if sc.header is not None:
        import re

        banner = re.search(r"sha256 ([0-9a-f]{64})", sc.header.read_text(encoding="utf-8"))
        dsha = load_design(sc.design).sha256
        if banner is None or banner.group(1) != dsha:
            notes.append(f"{sc.header.name} was not generated from {sc.design.name} (design sha256 {dsha[:12]}...): "
                         "the controller is the header's, the plant the design's")

    ctl.reset(sc.xhat0)
    mod, ffi = ctl._mod, ctl._ffi  # the same compiled module as the controller
    cfg = ffi.new("tsg_sil_config_t *")
    for name in ("a1", "a2", "b1", "b2", "c1", "c2", "d1", "d2", "e1", "e2"):
        setattr(cfg.coef, name, getattr(coef, name))
    cfg.h = h
    cfg.substeps = S
    cfg.delay = 1 if sc.delay else 0
    cfg.quant = sc.quantization
    cfg.hold_on_error = 1 if sc.hold_on_error else 0
    for j in range(4):
        cfg.act_max[j] = float(sc.act_max[j])
    st = ffi.new("tsg_sil_state_t *")
    for j in range(4):
        st.X[j] = float(sc.x0[j])

    dt = ctl._dtype
    Rc: np.ndarray = np.ascontiguousarray(Xr, dtype=dt)
    Vc: np.ndarray = np.ascontiguousarray(V, dtype=dt)
    Ym = np.empty((n, 2))
    X = np.empty((n, 4))
    XH = np.empty((n, 4))
    LH = np.empty((n, 2))
    U = np.empty((n, 4))
    UA = np.empty((n, 4))
    ST = np.empty(n, dtype=np.uint32)
    NS = np.empty(n, dtype=np.int64)
    real_p, dbl_p = "tsg_real_t *", "double *"

    def ptr(a: np.ndarray, kind: str, off: int) -> Any:
        return ffi.cast(kind, ffi.from_buffer(a)) + off

    t_loop = time.perf_counter()
    for k0 in range(0, n, CHUNK):
        m = min(CHUNK, n - k0)
        rc = mod.lib.tsg_sil_run(
            ctl._inst, cfg, st, m, ptr(Rc, real_p, 4 * k0), ptr(Vc, real_p, 4 * k0), ptr(noise, dbl_p, 2 * k0),
            ptr(dist, dbl_p, 2 * (2 * S * k0)), ptr(Ym, dbl_p, 2 * k0), ptr(X, dbl_p, 4 * k0), ptr(XH, dbl_p, 4 * k0),
            ptr(LH, dbl_p, 2 * k0), ptr(U, dbl_p, 4 * k0), ptr(UA, dbl_p, 4 * k0),
            ffi.cast("uint32_t *", ffi.from_buffer(ST)) + k0, ffi.cast("int64_t *", ffi.from_buffer(NS)) + k0)
        if rc != 0:
            raise TsgError("SIL loop rejected its arguments (substeps < 1 or h <= 0)")
        if progress is not None:
            progress(k0 + m, n)
    t_end = time.perf_counter()
    wall_loop = t_end - t_loop
    split = {
        "step_s": st.step_ns_sum * 1e-9,
        "plant_s": st.plant_ns_sum * 1e-9,
        "c_bookkeeping_s": (st.loop_ns_sum - st.step_ns_sum - st.plant_ns_sum) * 1e-9,
        "binding_s": wall_loop - st.loop_ns_sum * 1e-9,
        "python_setup_s": t_loop - t_start,
        "loop_wall_s": wall_loop,
        "steps_per_s": n / wall_loop if wall_loop > 0 else math.inf,
    }
    d = dist[:: 2 * S][:n]
    return SilRun(scenario=sc, t=t, y=Ym, X=X, Xhat=XH, Xr=Xr, v=np.asarray(V, dtype=float), u=U, u_applied=UA, d=d, lhat=LH, status=ST,
                  step_ns=NS, h=h, time_scale=time_scale, precision=sc.precision, time_split=split,
                  notes=notes)


def progress_printer(stream: Any = None, min_seconds: float = 2.0) -> ProgressFn:
    """A progress callback that prints a line to stderr once a run takes longer than ``min_seconds``."""
    out = stream if stream is not None else sys.stderr
    t0 = time.perf_counter()
    shown = [False]

    def cb(done: int, total: int) -> None:
        el = time.perf_counter() - t0
        if el < min_seconds and not shown[0]:
            return
        shown[0] = True
        rate = done / el if el > 0 else 0.0
        eta = (total - done) / rate if rate > 0 else 0.0
        end = "\n" if done >= total else "\r"
        out.write(f"  sil: {done}/{total} steps ({100.0 * done / total:5.1f} %), {rate:,.0f} steps/s, "
                  f"eta {eta:4.1f} s{end}")
        out.flush()

    return cb
