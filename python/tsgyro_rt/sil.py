"""Software-in-the-loop harness: the compiled C step closed around the nonlinear plant.

The loop runs in C (``tsg_sil_batch_run`` in ``csrc/host/tsg_sil.c``, the batched
loop of :mod:`tsgyro_rt.batch` with one instance): per period it generates the
signals (reference and its rate, sine, step and band-limited noise disturbances on
the half-substep grid, seeded sensor noise, NaN faults, quantization; DESIGN.md
section 7.1), calls the controller step (``tsg_step`` or a hook; timed around the
call alone with a monotonic clock), accumulates the metrics and integrates the
cubic-spring gyroscope with RK4 substeps, u held (ZOH). Python keeps the traces.

Long runs take bounded memory: the loop is called chunk by chunk (:data:`CHUNK`
steps), the metrics are accumulated online (:class:`tsgyro_rt.metrics.OnlineMetrics`),
and the traces keep every ``trace_every``-th step only (:func:`default_trace_every`).
A run whose traces and buffers would not fit in the memory available is refused
before it starts (:func:`check_memory`).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Callable

import numpy as np

from ._files import check_unchanged, file_hashes
from .controller import Controller
from .design import Design, load_design, load_design_cached
from .errors import TsgError
from .export import read_header
from .model import Coefficients, coefficients
from .params import StepParams, from_synthesis
from .scenario import Scenario
from .synth import synthesize

#: Steps per call of the C loop (the progress line is updated between calls).
CHUNK = 20000
#: Rows of the half-substep disturbance grid per chunk at most (fewer steps per chunk for many substeps; the
#: C loop holds no grid, the bound keeps a chunk of a run with huge substeps short).
DIST_ROWS = 8 * CHUNK + 1
#: Trace rows kept by default: longer runs keep every ``ceil(steps / TRACE_ROWS)``-th step (about 52 MB).
TRACE_ROWS = 200_000
#: Bytes of one trace row: t, y, v, X, Xhat, X_r, u, u_applied, d, lhat (31 doubles), status, step_ns.
TRACE_ROW_BYTES = 31 * 8 + 4 + 8
#: Bytes per step of the chunk buffers: signals and C outputs, with numpy's temporaries.
CHUNK_STEP_BYTES = 3 * 2 * (4 + 4) * 8 + 2 * 8 + 10 * 8 * 2 + 12 + 2 * 4 * 8
#: Bytes per disturbance-grid row of a chunk: the grid, the sum and a term's temporaries.
DIST_ROW_BYTES = 4 * 2 * 8
#: Bytes per trace row that the figures add (errors, envelopes), and matplotlib itself.
FIGURE_ROW_BYTES = 6 * 4 * 8
FIGURE_BASE_BYTES = 150 << 20
#: Fixed working memory of a run besides traces and chunks (histogram, npz writer buffers).
FIXED_BYTES = 64 << 20
#: Largest number of steps of a run (step indices stay exact in double).
MAX_STEPS = 2 ** 53
#: Largest substeps (the C loop's int).
MAX_SUBSTEPS = 2 ** 31 - 1

ProgressFn = Callable[[int, int], None]


@dataclass
class SilRun:
    """Traces, metrics and timing of one SIL run.

    The trace arrays hold every ``trace_every``-th step (k = 0, N, 2N, ...; all steps
    when ``trace_every`` is 1, the default up to :data:`TRACE_ROWS` steps); ``online``
    holds the metrics of all steps, accumulated while the run went.

    Attributes
    ----------
    scenario : Scenario
    t : ndarray, (rows,)
        Sample times t_k of the kept steps.
    y : ndarray, (rows, 2)
        Measurement fed to the step (with noise, faults and quantization).
    X, Xhat, Xr : ndarray, (rows, 4)
        Plant state, estimate (before the step) and reference at t_k.
    v : ndarray, (rows, 4)
        Reference rate passed to the step.
    u, u_applied : ndarray, (rows, 4)
        Command u_k and the input the plant saw over [t_k, t_k + h).
    d : ndarray, (rows, 2)
        Disturbance at t_k.
    lhat : ndarray, (rows, 2)
        DOB estimate at t_k (before the step).
    status : ndarray, (rows,) uint32
    step_ns : ndarray, (rows,) int64
        Time of each tsg_step call.
    h, time_scale : float
    precision : str
    time_split : dict
        Seconds spent in the step, the plant, the C loop's signals, metrics and
        bookkeeping (``c_bookkeeping_s``; ``c_loop_s`` in all), the traces
        (``traces_s``) and in Python (setup, calls); ``steps_per_s`` is the throughput
        of the whole loop, ``c_loop_steps_per_s`` that of the C loop alone.
    notes : list of str
        Things a user should know (header of another design, faults past the end).
    trace_every : int
        Decimation of the traces.
    total_steps : int or None
        Steps of the run (None: as many as trace rows).
    online : dict or None
        :meth:`tsgyro_rt.metrics.OnlineMetrics.result` of the run.
    lam : ndarray, shape (2,), or None
        Lambda of a force design's sliding variable (DESIGN.md section 6.2); None in paper mode.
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
    trace_every: int = 1
    total_steps: int | None = None
    online: dict[str, Any] | None = None
    lam: np.ndarray | None = None

    @property
    def steps(self) -> int:
        """Number of steps of the run (all of them, not the trace rows)."""
        return len(self.t) if self.total_steps is None else self.total_steps

    @property
    def budget_ns(self) -> float:
        """Real-time budget of one step: h * time_scale (DESIGN.md section 8)."""
        return self.h * self.time_scale * 1e9

    def save_npz(self, path: Path | IO[bytes]) -> None:
        """Write the traces (t, X, Xhat, X_r, v, u, d, lhat, status, step_ns, u_applied, y) and trace_every.

        Uncompressed (``np.savez``): deflate gains ~16 % on these doubles and takes ~15x
        longer (1.7 s against 0.12 s for 200,000 rows).

        Parameters
        ----------
        path : Path or binary file
            A file object is written as it is (``np.savez`` would add ``.npz`` to a path
            without it).
        """
        np.savez(path, t=self.t, y=self.y, v=self.v, X=self.X, Xhat=self.Xhat, X_r=self.Xr, u=self.u, d=self.d,
                 lhat=self.lhat, status=self.status, step_ns=self.step_ns, u_applied=self.u_applied,
                 trace_every=np.int64(self.trace_every))


def default_trace_every(steps: int) -> int:
    """Decimation of the traces of a run of ``steps`` steps: at most :data:`TRACE_ROWS` rows.

    Full resolution up to TRACE_ROWS steps (the default run, 1e5 steps, included), so that
    traces.npz stays at about 52 MB at most (``TRACE_ROWS * TRACE_ROW_BYTES``; 26 MB for 1e5 steps).
    """
    return max(1, -(-steps // TRACE_ROWS))


def _read_int(path: Path) -> int | None:
    try:
        text = path.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError):
        return None
    if text == "max":
        return None
    try:
        return int(text)
    except ValueError:
        return None


def available_memory(meminfo: Path = Path("/proc/meminfo"), cgroup_fs: Path = Path("/sys/fs/cgroup"),
                     proc_cgroup: Path = Path("/proc/self/cgroup")) -> tuple[int | None, str]:
    """Bytes of memory this process may still use, and where the figure comes from.

    The smaller of MemAvailable (``/proc/meminfo``) and the headroom of every memory
    cgroup the process is in, up to the root: limit less usage, from cgroup v2
    (``memory.max``, ``"max"`` = none; ``memory.current``) or v1
    (``memory/memory.limit_in_bytes``, a huge value = none; ``memory.usage_in_bytes``).

    Parameters
    ----------
    meminfo, cgroup_fs, proc_cgroup : Path
        Where to read (tests point them at fake files).

    Returns
    -------
    bytes : int or None
        None when nothing could be read.
    source : str
        ``"MemAvailable"`` or the limit file, for messages.
    """
    best: tuple[int | None, str] = (None, "")

    def offer(value: int, source: str) -> None:
        nonlocal best
        if best[0] is None or value < best[0]:
            best = (max(0, value), source)

    try:
        for line in meminfo.read_text(encoding="ascii").splitlines():
            if line.startswith("MemAvailable:"):
                offer(int(line.split()[1]) * 1024, "MemAvailable")
    except (OSError, ValueError, IndexError):
        pass
    try:
        lines = proc_cgroup.read_text(encoding="ascii").splitlines()
    except OSError:
        lines = []
    for line in lines:
        parts = line.split(":", 2)
        if len(parts) != 3:
            continue
        ident, ctrls, rel = parts
        if ident == "0" and ctrls == "":
            base, limit_f, usage_f, none_above = cgroup_fs, "memory.max", "memory.current", None
        elif "memory" in ctrls.split(","):
            base, limit_f, usage_f, none_above = cgroup_fs / "memory", "memory.limit_in_bytes", \
                "memory.usage_in_bytes", 1 << 60
        else:
            continue
        rel_parts = [p for p in rel.strip("/").split("/") if p]
        for depth in range(len(rel_parts), -1, -1):  # the process's cgroup and its ancestors
            folder = base.joinpath(*rel_parts[:depth])
            limit = _read_int(folder / limit_f)
            if limit is None or (none_above is not None and limit >= none_above):
                continue
            usage = _read_int(folder / usage_f)
            offer(limit - (usage or 0), str(folder / limit_f))
    return best


def memory_needed(steps: int, substeps: int, trace_every: int, plots: bool = True) -> int:
    """Estimated peak bytes of a run beyond what the process holds already.

    Parameters
    ----------
    steps, substeps, trace_every : int
    plots : bool
        Whether figures are drawn from the traces.

    Returns
    -------
    int
        Traces kept, chunk buffers (signals, C outputs, the disturbance grid), the
        metrics histogram and the npz writer, and the figures' arrays.
    """
    rows = -(-steps // trace_every)
    m = chunk_steps(substeps, steps)
    need = rows * TRACE_ROW_BYTES + m * CHUNK_STEP_BYTES + (2 * substeps * m + 1) * DIST_ROW_BYTES + FIXED_BYTES
    if plots:
        need += rows * FIGURE_ROW_BYTES + FIGURE_BASE_BYTES
    return need


#: Bytes on disk of one row of inputs.csv (ten numbers of 17 digits) and of the five figures at most.
INPUT_ROW_BYTES = 10 * 24
FIGURE_FILES_BYTES = 4 << 20


def output_bytes(steps: int, trace_every: int, save_inputs: bool = False, plots: bool = True) -> int:
    """Bytes on disk of a run's outputs at most: traces.npz, inputs.csv (every step) and the figures."""
    rows = -(-steps // trace_every)
    return (rows * TRACE_ROW_BYTES + (steps * INPUT_ROW_BYTES if save_inputs else 0)
            + (FIGURE_FILES_BYTES if plots else 0) + (1 << 20))


def chunk_steps(substeps: int, steps: int) -> int:
    """Steps per chunk: :data:`CHUNK`, fewer when the disturbance grid of a chunk would pass DIST_ROWS."""
    return max(1, min(CHUNK, steps, (DIST_ROWS - 1) // (2 * substeps)))


def check_memory(steps: int, substeps: int, trace_every: int, plots: bool = True,
                 available: tuple[int | None, str] | None = None) -> None:
    """Refuse a run that would not fit in memory (TsgError naming the fix).

    Parameters
    ----------
    steps, substeps, trace_every : int
    plots : bool
    available : (int or None, str), optional
        :func:`available_memory` (read now by default).

    Raises
    ------
    TsgError
        When :func:`memory_needed` is above the available memory.
    """
    avail, source = available_memory() if available is None else available
    if avail is None:
        return
    need = memory_needed(steps, substeps, trace_every, plots)
    if need <= avail:
        return
    mb = 1 << 20
    fixed = memory_needed(steps, substeps, steps, plots) - TRACE_ROW_BYTES - (FIGURE_ROW_BYTES if plots else 0)
    per_row = TRACE_ROW_BYTES + (FIGURE_ROW_BYTES if plots else 0)
    if fixed >= avail:
        raise TsgError(f"a run with substeps = {substeps} needs about {need / mb:,.0f} MB of buffers, more than the "
                       f"{avail / mb:,.0f} MB available ({source}); use fewer substeps")
    rows_fit = max(1, (avail - fixed) // per_row)
    every = max(trace_every + 1, -(-steps // rows_fit))
    raise TsgError(f"a run of {steps:,} steps keeping every {trace_every}-th in its traces needs about "
                   f"{need / mb:,.0f} MB, more than the {avail / mb:,.0f} MB available ({source}); "
                   f"use --trace-every {every} or more (or a shorter --duration)")


def steps_of(duration: float, h: float) -> int:
    """Number of steps of a run of ``duration`` model time at sample period ``h``.

    Raises
    ------
    TsgError
        A duration that is not a finite number, shorter than h, or of more than
        :data:`MAX_STEPS` steps.
    """
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise TsgError(f"duration must be a finite number > 0, got {duration}")
    if duration < h:
        raise TsgError(f"duration {duration:g} is shorter than one sample period h = {h:g}: "
                       "give a duration >= h")
    ratio = duration / h
    if not ratio < MAX_STEPS:
        raise TsgError(f"duration {duration:g} is {ratio:.3g} sample periods of h = {h:g}, more than the "
                       f"{MAX_STEPS:.3g} steps a run can have")
    return int(round(ratio))


def plant_input_mode(nu: int, plant_actuation: str | None) -> int:
    """``tsg_sil_config_t.plant_input`` for a controller of ``nu`` inputs and a scenario's ``[plant].actuation``.

    A force design (nu = 2) drives rows 3, 4 (1); a paper design drives all four rows (0),
    or with ``[plant] actuation = "force"`` the physical plant, u1, u2 dropped (2).
    """
    if nu == 2:
        return 1
    return 2 if plant_actuation == "force" else 0


def loop_period(sc: Scenario) -> float:
    """The control period h of a scenario in double: the header's literal, or the design's h.

    Not the float core's ``params.h`` (1e-5 in float32 is 9.9999997e-6): the loop, its
    plant and the real-time budget run at the period the timer gives, whatever precision
    the core keeps its constant in.
    """
    if sc.header is not None:
        hh = read_header(sc.header).h
        if hh is not None:
            return float(hh)
    return float(load_design(sc.design).h)


def build_controller(sc: Scenario, designs: dict[Path, Design] | None = None
                     ) -> tuple[Controller, Coefficients, float]:
    """The controller, the plant's coefficients and the time scale of a scenario.

    With a header the core is compiled with it (what firmware runs), and with the
    scenario's ``step`` the design-specialized step replaces the generic one (the same
    bits); otherwise the design is synthesized now. ``dob = false`` switches the DOB off
    (:meth:`StepParams.without_dob`: bd = 0, and M = 0 for the augmented DOB).
    ``designs`` is the caller's cache of loaded designs (:func:`~tsgyro_rt.design.load_design_cached`).
    """
    design = load_design_cached(sc.design, designs)
    coef = coefficients(design.plant).scaled(sc.plant_uncertainty)
    if sc.header is not None:
        ctl = Controller.from_header(sc.header, step=sc.step if sc.dob else None, precision=sc.precision,
                                     fast_pow=sc.fast_pow)
        ts = read_header(sc.header).time_scale or design.time_scale
        if not sc.dob:  # other constants than the header's: the generic step (a specialized one refuses them)
            ctl = Controller(ctl.params.without_dob(), precision=sc.precision, fast_pow=sc.fast_pow)
    else:
        params: StepParams = from_synthesis(synthesize(design))
        if not sc.dob:
            params = params.without_dob()
        ctl = Controller(params, precision=sc.precision, fast_pow=sc.fast_pow)
        ts = design.time_scale
    return ctl, coef, ts


#: Largest number of deterministic (sine, step) disturbance terms of a scenario in the C loop.
MAX_TERMS = 16
#: Mask of a seed taken modulo 2^64 (the C streams' seeds).
SEED_MASK = (1 << 64) - 1


def after_start(after: float, h: float) -> int:
    """The first step k with ``k * h >= after`` (k * h in double, as numpy computes ``np.arange(n) * h``)."""
    if not after > 0:
        return 0
    k = max(0, math.ceil(after / h))
    while k > 0 and (k - 1) * h >= after:
        k -= 1
    while k * h < after:
        k += 1
    return k


def signals_key(sc: Scenario, steps: int) -> tuple[Any, ...]:
    """What the K instances of one call of the C loop share besides the controller.

    Reference and its rate, the deterministic disturbance terms, the NaN fault steps
    (those inside the run), quantization, delay, actuator limits, the fault path, the
    plant input and the number of noise terms. Scenarios with equal keys can run in
    one call; the batch driver groups by it.
    """
    det = tuple((t.kind, tuple(t.amplitude.tolist()), tuple(t.frequency.tolist()), tuple(t.phase.tolist()),
                 float(t.time)) for t in sc.disturbances if t.kind != "noise")
    return (sc.rate, tuple(np.asarray(sc.ref_amplitude, float).tolist()),
            tuple(np.asarray(sc.ref_frequency, float).tolist()), det,
            tuple(sorted({k for k in sc.nan_steps if k < steps})), float(sc.quantization), bool(sc.delay),
            tuple(np.asarray(sc.act_max, float).tolist()), bool(sc.hold_on_error), sc.plant_actuation,
            sum(1 for t in sc.disturbances if t.kind == "noise"), int(sc.substeps))


class BatchLoop:
    """K closed loops of one controller in the C batched loop (``tsg_sil_batch_run``), chunk after chunk.

    Everything a run needs is set up here and lives in C structs and numpy arrays kept
    by this object: the shared configuration and time signals (of ``members[0]``; the
    others must have the same :func:`signals_key`), and per instance the plant
    coefficients, state, sensor and noise streams (seeded from the scenario's seeds),
    the online metrics and the after-window maxima. No Python runs inside a call.

    Parameters
    ----------
    core : Binding
        The controller's compiled module (``ffi``, ``lib``, ``params``).
    members : list of (Scenario, Coefficients)
    instances : list of cdata ``tsg_instance_t *``
        One controller instance per member, bound to ``core.params`` and reset to its xhat0.
    h, time_scale : float
    steps : int
    nu : int
        Inputs of the controller (2: a force design, sigma metrics are kept).
    lam : ndarray or None
        Lambda of a force design.
    timing_every : int
        The clock is read around the steps k with k % timing_every == 0.
    after : float
        Start of the window of ``true_error_after_max`` (model time).
    step_hook : (function pointer, void pointer) or None
        ``tsg_sil_config_t.step`` and ``step_ctx`` (default ``tsg_step``); see :func:`execute`.
    lean : bool
        Accumulate only the metrics of a campaign's columns (``tsg_sil_batch_t.lean``):
        :meth:`online` then gives :meth:`OnlineMetrics.campaign_result`.
    lanes : bool
        Step the full blocks of ``TSG_SIL_LANES`` instances with the core's
        ``tsg_step_lanes()`` where it has one (a build with a specialized step) and no
        ``step_hook`` is given, in the steps that are not timed: the same bits as one
        instance at a time (False).
    """

    def __init__(self, core: Any, members: list[tuple[Scenario, Coefficients]], instances: list[Any], h: float,
                 time_scale: float, steps: int, nu: int, lam: np.ndarray | None, timing_every: int = 1,
                 after: float = 0.0, step_hook: tuple[Any, Any] | None = None, lean: bool = False,
                 lanes: bool = True) -> None:
        from .metrics import OnlineMetrics

        ffi, lib = core.ffi, core.lib
        self.ffi, self.lib = ffi, lib
        K = len(members)
        nlanes = int(lib.TSG_SIL_LANES)
        P = -(-K // nlanes) * nlanes
        self.K, self.P, self.steps = K, P, steps
        sc0 = members[0][0]
        S = sc0.substeps
        keep: list[Any] = []
        self._keep = keep

        def arr(rows: int, cols: int, fill: float = 0.0, dtype: Any = np.float64) -> np.ndarray:
            a = np.full((rows, cols), fill, dtype=dtype)
            keep.append(a)
            return a

        def ptr(a: np.ndarray, kind: str = "double *") -> Any:
            return ffi.cast(kind, a.ctypes.data)

        cfg = ffi.new("tsg_sil_config_t *")
        for name in ("a1", "a2", "b1", "b2", "c1", "c2", "d1", "d2", "e1", "e2"):
            setattr(cfg.coef, name, getattr(members[0][1], name))
        cfg.h = h
        cfg.substeps = S
        cfg.delay = 1 if sc0.delay else 0
        cfg.quant = sc0.quantization
        cfg.hold_on_error = 1 if sc0.hold_on_error else 0
        for j in range(len(sc0.act_max)):
            cfg.act_max[j] = float(sc0.act_max[j])
        cfg.plant_input = plant_input_mode(nu, sc0.plant_actuation)
        cfg.step, cfg.step_ctx = (ffi.NULL, ffi.NULL) if step_hook is None else step_hook
        self.lanes = lanes and step_hook is None and hasattr(lib, "tsg_step_lanes")
        cfg.step_lanes = ffi.addressof(lib, "tsg_step_lanes") if self.lanes else ffi.NULL
        self.cfg = cfg

        sig = ffi.new("tsg_sil_signals_t *")
        for j in range(2):
            sig.ref_amp[j] = float(sc0.ref_amplitude[j])
            sig.ref_freq[j] = float(sc0.ref_frequency[j])
        sig.rate_analytic = 1 if sc0.rate == "analytic" else 0
        det = [t for t in sc0.disturbances if t.kind != "noise"]
        if len(det) > MAX_TERMS:
            raise ValueError(f"more than {MAX_TERMS} sine and step terms (check_scenario refuses them)")
        sig.n_terms = len(det)
        for i, t in enumerate(det):
            sig.kind[i] = lib.TSG_SIL_DIST_SINE if t.kind == "sine" else lib.TSG_SIL_DIST_STEP
            sig.time[i] = float(t.time)
            for j in range(2):
                sig.amp[i][j] = float(t.amplitude[j])
                sig.freq[i][j] = float(t.frequency[j])
                sig.phase[i][j] = float(t.phase[j])
        nan = np.array(sorted({k for k in sc0.nan_steps if k < steps}), dtype=np.uint64)
        keep.append(nan)
        sig.nan_steps = ptr(nan, "uint64_t *") if len(nan) else ffi.NULL
        sig.n_nan = len(nan)
        self.sig = sig

        b = ffi.new("tsg_sil_batch_t *")
        b.n_inst, b.stride = K, P
        self._inst = ffi.new("tsg_instance_t *[]", list(instances))
        b.inst = self._inst
        coef = arr(10, P)
        X = arr(4, P)
        sens = arr(2, P)
        noise_terms = [[t for t in sc.disturbances if t.kind == "noise"] for sc, _ in members]
        nn = len(noise_terms[0])
        ou_rms, ou_a, ou_b, ou_z = arr(2 * nn, P), arr(nn, P), arr(nn, P), arr(2 * nn, P)
        self._sens_rng = ffi.new("tsg_rng_t[]", K)
        self._ou_rng = ffi.new("tsg_rng_t[]", max(1, nn * K))
        dt_grid = h / (2 * S)
        for i, (sc, cf) in enumerate(members):
            for r, name in enumerate(("a1", "a2", "b1", "b2", "c1", "c2", "d1", "d2", "e1", "e2")):
                coef[r, i] = getattr(cf, name)
            X[:, i] = np.asarray(sc.x0, dtype=float)
            sens[:, i] = np.asarray(sc.noise_rms, dtype=float)
            lib.tsg_rng_seed(self._sens_rng + i, sc.sensor_seed & SEED_MASK, lib.TSG_RNG_SENSOR)
            if len(noise_terms[i]) != nn:
                raise ValueError("the instances of one call must have the same number of noise terms")
            for t, term in enumerate(noise_terms[i]):
                a = math.exp(-term.bandwidth * dt_grid)
                ou_a[t, i], ou_b[t, i] = a, math.sqrt(1.0 - a * a)
                ou_rms[2 * t:2 * t + 2, i] = np.asarray(term.rms, dtype=float)
                lib.tsg_rng_seed(self._ou_rng + (t * K + i), term.seed & SEED_MASK,
                                 lib.TSG_RNG_DISTURBANCE)
        b.coef, b.X, b.sens_rms, b.sens_rng = ptr(coef), ptr(X), ptr(sens), self._sens_rng
        b.u_prev, b.u_valid, b.pin = ptr(arr(4, P)), ptr(arr(4, P)), ptr(arr(4, P))
        b.n_noise = nn
        b.ou_rms, b.ou_a, b.ou_b, b.ou_z, b.ou_rng = ptr(ou_rms), ptr(ou_a), ptr(ou_b), ptr(ou_z), self._ou_rng
        self.X = X

        budget = h * time_scale * 1e9
        # one histogram per run: a single (K, bins) array is large enough for numpy to ask for huge pages,
        # whose first allocation in a process cost 0.5 s for K = 256 here
        self.metrics = [OnlineMetrics(steps, h, np.full(4, sc.s_band), sc.true_band_rel * sc.reference_amplitudes(),
                                      budget, module=core) for sc, _ in members]
        self._acc = ffi.new("tsg_metrics_t *[]", [m.accumulator for m in self.metrics])
        self._hist = ffi.new("uint64_t *[]", [ptr(m.histogram, "uint64_t *") for m in self.metrics])
        b.metrics, b.hist, b.hist_bins = self._acc, self._hist, self.metrics[0].cap_ns
        # the sigma accumulators get no step times (the loop passes no histogram for them): one bin
        self.sigma = ([OnlineMetrics(steps, h, np.full(4, sc.s_band), np.ones(4), budget, cap_ns=1, module=core)
                       for sc, _ in members] if lam is not None else None)
        if self.sigma is not None and lam is not None:
            self._sigma = ffi.new("tsg_metrics_t *[]", [m.accumulator for m in self.sigma])
            b.sigma = self._sigma
            b.lam[0], b.lam[1] = float(lam[0]), float(lam[1])
        else:
            b.sigma = ffi.NULL
        self.after_max = arr(4, K, -math.inf)
        self.after_nan = arr(4, K, 0, np.uint32)
        b.after_start = after_start(after, h)
        b.after_max, b.after_nan = ptr(self.after_max), ptr(self.after_nan, "uint32_t *")
        b.timing_every = int(timing_every)
        b.lean = 1 if lean else 0
        self.lean = lean
        self.b = b
        self._tr = ffi.new("tsg_sil_trace_t *")

    def run(self, m: int, trace: dict[str, np.ndarray] | None = None) -> None:
        """Advance every instance by m steps; ``trace`` holds arrays of m * K rows (see ``tsg_sil_trace_t``)."""
        ffi = self.ffi
        tr = ffi.NULL
        if trace is not None:
            tr = self._tr
            for name, a in trace.items():
                setattr(tr, name, ffi.cast("uint32_t *" if name == "status" else "int64_t *" if name == "step_ns"
                                           else "double *", a.ctypes.data))
        if self.lib.tsg_sil_batch_run(self.cfg, self.sig, self.b, m, tr) != 0:
            raise TsgError("SIL loop rejected its arguments (substeps < 1, h <= 0 or an inconsistent batch)")

    def online(self, i: int) -> dict[str, Any]:
        """The online metrics of instance i (:meth:`OnlineMetrics.result`, or its ``campaign_result`` for a lean
        loop, with ``sigma`` for a force design)."""
        res = self.metrics[i].campaign_result() if self.lean else self.metrics[i].result()
        if self.sigma is None:
            return res
        s = (self.sigma[i].campaign_result() if self.lean else self.sigma[i].result())["s"]
        return {**res, "sigma": {k: list(v)[:2] for k, v in s.items()}}

    def after_max_of(self, i: int) -> list[float]:
        """max |X_r - X| per component over the steps of the after-window (NaN with a NaN there or none)."""
        if int(self.b.after_start) >= self.steps:
            return [math.nan] * 4
        return [math.nan if self.after_nan[j, i] else float(self.after_max[j, i]) for j in range(4)]

    def time_split(self) -> dict[str, float]:
        """C loop times: the timed steps' step and plant time scaled to all steps, the rest bookkeeping."""
        b = self.b
        scale = float(b.k) / float(b.timed_steps) if b.timed_steps else 0.0
        step_s = b.step_ns_sum * 1e-9 * scale
        plant_s = b.plant_ns_sum * 1e-9 * scale
        loop_s = b.loop_ns_sum * 1e-9
        return {"step_s": step_s, "plant_s": plant_s, "c_bookkeeping_s": loop_s - step_s - plant_s,
                "c_loop_s": loop_s}


@dataclass
class SilSetup:
    """A checked SIL run, ready to go: its controller, plant and sizes (:func:`prepare`).

    Attributes
    ----------
    scenario : Scenario
    ctl : Controller
    coef : Coefficients
        The plant's coefficients (with the scenario's uncertainty).
    time_scale, h : float
    steps, substeps, trace_every, chunk : int
        Steps of the run, RK4 steps per period, trace decimation, steps per C call.
    notes : list of str
    setup_s : float
        Seconds spent preparing (controller build or synthesis).
    """

    scenario: Scenario
    ctl: Controller
    coef: Coefficients
    time_scale: float
    h: float
    steps: int
    substeps: int
    trace_every: int
    chunk: int
    notes: list[str]
    setup_s: float


def check_substeps(sc: Scenario) -> None:
    """Refuse substeps outside [1, :data:`MAX_SUBSTEPS`] (TsgError naming the scenario)."""
    if not 1 <= sc.substeps <= MAX_SUBSTEPS:
        raise TsgError(f"{sc.source}: substeps must be in [1, {MAX_SUBSTEPS}], got {sc.substeps}")


def check_scenario(sc: Scenario, nu: int) -> None:
    """Refuse a scenario that the loop cannot run with a controller of ``nu`` inputs (TsgError naming the key).

    The actuator limits must have nu entries, a force design cannot drive the paper plant,
    and at most :data:`MAX_TERMS` sine and step disturbance terms.
    """
    check_substeps(sc)
    if len(sc.act_max) != nu:
        raise TsgError(f"{sc.source}: [actuator].u_max has {len(sc.act_max)} entries; the controller has "
                       f"{nu} inputs ({'force' if nu == 2 else 'paper'} mode): give {nu}")
    if nu == 2 and sc.plant_actuation == "paper":
        raise TsgError(f"{sc.source}: [plant].actuation = \"paper\" with a force design: its two forces drive the "
                       "physical plant (rows 3, 4); leave [plant].actuation out or set it to \"force\"")
    det = sum(1 for t in sc.disturbances if t.kind != "noise")
    if det > MAX_TERMS:
        raise TsgError(f"{sc.source}: [[disturbance]] has {det} sine and step terms; the SIL loop takes "
                       f"{MAX_TERMS} at most")


def prepare(sc: Scenario, duration: float | None = None, trace_every: int | None = None, plots: bool = False,
            available: tuple[int | None, str] | None = None) -> SilSetup:
    """Build the controller of a scenario and check the run before anything runs or is written.

    Parameters
    ----------
    sc : Scenario
    duration : float, optional
        Overrides the scenario's duration (model time).
    trace_every : int, optional
        Keep every N-th step in the traces (default: the scenario's ``trace_every``, else
        :func:`default_trace_every`).
    plots : bool
        Whether figures will be drawn (counted in the memory estimate).
    available : (int or None, str), optional
        Memory available (default :func:`available_memory`).

    Returns
    -------
    SilSetup

    Raises
    ------
    TsgError
        A controller that cannot be built, a duration below h or of too many steps,
        too many substeps, ``trace_every < 1``, a run that would not fit in memory, or a
        design, header or step file that changed while the controller was built from it.
    """
    t_start = time.perf_counter()
    pinned = file_hashes((sc.design, sc.header, sc.step))  # checked once the controller is built from them
    ctl, coef, time_scale = build_controller(sc)
    h = loop_period(sc)
    steps = steps_of(sc.duration if duration is None else duration, h)
    S = sc.substeps
    check_substeps(sc)
    every = trace_every if trace_every is not None else sc.trace_every
    if every is None:
        every = default_trace_every(steps)
    if every < 1:
        raise TsgError(f"trace_every must be >= 1, got {every}")
    check_memory(steps, S, every, plots, available)
    check_scenario(sc, ctl.nu)
    notes: list[str] = []
    if ctl.nu == 4 and sc.plant_actuation == "force":
        notes.append("[plant] actuation = \"force\": the paper-mode design runs on the physical plant, "
                     "u1 and u2 are dropped, u3 and u4 drive the force rows")
    for k in sc.nan_steps:
        if k >= steps:
            notes.append(f"nan_steps: step {k} is past the end of the run ({steps} steps); ignored")
    if sc.header is not None:
        dsha = load_design(sc.design).sha256
        if read_header(sc.header).design_sha256 != dsha:
            notes.append(f"{sc.header.name} was not generated from {sc.design.name} (design sha256 {dsha[:12]}...): "
                         "the controller is the header's, the plant the design's")
    check_unchanged(pinned)  # the controller, h and the notes all come from the same bytes
    return SilSetup(scenario=sc, ctl=ctl, coef=coef, time_scale=time_scale, h=h, steps=steps, substeps=S,
                    trace_every=int(every), chunk=chunk_steps(S, steps), notes=notes,
                    setup_s=time.perf_counter() - t_start)


def run(sc: Scenario, duration: float | None = None, progress: ProgressFn | None = None,
        trace_every: int | None = None, inputs: IO[str] | None = None,
        step_hook: tuple[Any, Any] | None = None) -> SilRun:
    """Run a scenario in the loop.

    Parameters
    ----------
    sc : Scenario
    duration : float, optional
        Overrides the scenario's duration (model time).
    progress : callable, optional
        ``progress(done, total)`` after each chunk of steps.
    trace_every : int, optional
        Keep every N-th step in the traces (see :func:`prepare`).
    inputs : text file, optional
        Receives the step inputs of every step as a replay CSV (y, r, v), chunk by chunk.
    step_hook : (function pointer, void pointer), optional
        See :func:`execute`.

    Returns
    -------
    SilRun

    Raises
    ------
    TsgError
        See :func:`prepare`.
    """
    return execute(prepare(sc, duration, trace_every), progress, inputs, step_hook)


def execute(setup: SilSetup, progress: ProgressFn | None = None, inputs: IO[str] | None = None,
            step_hook: tuple[Any, Any] | None = None) -> SilRun:
    """Run a prepared scenario: the C loop (signals, step, plant, online metrics) and decimated traces, chunk by chunk.

    The loop is the batched one (``tsg_sil_batch_run``, :mod:`tsgyro_rt.batch`) with one
    instance, every step timed.

    Parameters
    ----------
    setup : SilSetup
        From :func:`prepare`.
    progress : callable, optional
        ``progress(done, total)`` after each chunk of steps.
    inputs : text file, optional
        Receives the step inputs of every step as a replay CSV (y, r, v).
    step_hook : (function pointer, void pointer), optional
        The controller step the loop calls in place of ``tsg_step(inst, y, r, v, u)``, and
        its context: ``tsg_sil_config_t.step`` and ``step_ctx``, both cdata of the controller
        binding's ffi (``ffi.callback`` or a C function cast to ``tsg_sil_step_fn``; the
        caller keeps what they point to alive), called with the controller's instance, e.g.
        :class:`tsgyro_rt.pil.PilSession`'s emulated target.

    Returns
    -------
    SilRun
    """
    t_start = time.perf_counter()
    sc, ctl, h, n, N = setup.scenario, setup.ctl, setup.h, setup.steps, setup.trace_every
    ctl.reset(sc.xhat0)
    core = ctl.binding  # the same compiled module as the controller
    lam = np.asarray(ctl.params.lam, dtype=float) if ctl.nu == 2 else None
    loop = BatchLoop(core, [(sc, setup.coef)], [core.instance], h, setup.time_scale, n, ctl.nu, lam,
                 timing_every=1, step_hook=step_hook)

    C = setup.chunk
    buf = {"y": np.empty((C, 2)), "x": np.empty((C, 4)), "xhat": np.empty((C, 4)), "lhat": np.empty((C, 2)),
           "u": np.empty((C, 4)), "ua": np.empty((C, 4)), "r": np.empty((C, 4)), "v": np.empty((C, 4)),
           "d": np.empty((C, 2)), "status": np.empty(C, dtype=np.uint32), "step_ns": np.empty(C, dtype=np.int64)}
    rows = -(-n // N)
    tr: dict[str, np.ndarray] = {"y": np.empty((rows, 2)), "X": np.empty((rows, 4)), "Xhat": np.empty((rows, 4)),
          "Xr": np.empty((rows, 4)), "v": np.empty((rows, 4)), "u": np.empty((rows, 4)),
          "u_applied": np.empty((rows, 4)), "d": np.empty((rows, 2)), "lhat": np.empty((rows, 2)),
          "status": np.empty(rows, dtype=np.uint32), "step_ns": np.empty(rows, dtype=np.int64)}
    names = (("y", "y"), ("X", "x"), ("Xhat", "xhat"), ("Xr", "r"), ("v", "v"), ("u", "u"), ("u_applied", "ua"),
             ("d", "d"), ("lhat", "lhat"), ("status", "status"), ("step_ns", "step_ns"))
    if inputs is not None:
        from .replay import INPUT_COLUMNS, input_rows_text

        inputs.write(",".join(INPUT_COLUMNS) + "\n")
    t_py = 0.0
    t_loop = time.perf_counter()
    for k0 in range(0, n, C):
        m = min(C, n - k0)
        loop.run(m, buf)
        t0 = time.perf_counter()
        first = (-k0) % N
        if first < m:
            r0 = (k0 + first) // N
            sel = slice(first, m, N)
            dst = slice(r0, r0 + len(range(first, m, N)))
            for key, src in names:
                tr[key][dst] = buf[src][sel]
        if inputs is not None:
            inputs.write(input_rows_text(buf["y"][:m], buf["r"][:m], buf["v"][:m]))
        t_py += time.perf_counter() - t0
        if progress is not None:
            progress(k0 + m, n)
    t_end = time.perf_counter()
    wall_loop = t_end - t_loop
    split = loop.time_split()
    c_loop_s = split["c_loop_s"]
    split.update({
        "traces_s": t_py,
        "binding_s": wall_loop - t_py - c_loop_s,
        "c_loop_steps_per_s": n / c_loop_s if c_loop_s > 0 else math.inf,
        "python_setup_s": setup.setup_s + (t_loop - t_start),
        "loop_wall_s": wall_loop,
        "steps_per_s": n / wall_loop if wall_loop > 0 else math.inf,
    })
    return SilRun(scenario=sc, t=np.arange(0, n, N) * h, y=tr["y"], X=tr["X"], Xhat=tr["Xhat"], Xr=tr["Xr"],
                  v=tr["v"], u=tr["u"], u_applied=tr["u_applied"], d=tr["d"], lhat=tr["lhat"], status=tr["status"],
                  step_ns=tr["step_ns"], h=h, time_scale=setup.time_scale, precision=sc.precision,
                  time_split=split, notes=list(setup.notes), trace_every=N, total_steps=n,
                  online=loop.online(0), lam=lam)


def progress_printer(stream: Any = None, min_seconds: float = 2.0) -> ProgressFn:
    """A progress callback that prints a line to stderr once a run takes longer than ``min_seconds``.

    On a terminal the line is updated in place; into a file or a pipe a full line is
    written every 10 s (no carriage returns in logs).
    """
    out = stream if stream is not None else sys.stderr
    tty = bool(getattr(out, "isatty", lambda: False)())
    t0 = time.perf_counter()
    last = [-math.inf]  # when a line was last printed (a terminal's line is updated in place, a log's every 10 s)

    def cb(done: int, total: int) -> None:
        now = time.perf_counter()
        el = now - t0
        if el < min_seconds or (not tty and done < total and now - last[0] < 10.0):
            return
        if not tty and done >= total and last[0] == -math.inf:
            return  # a log gets no line for a run that ended before its first one
        last[0] = now
        rate = done / el if el > 0 else 0.0
        eta = (total - done) / rate if rate > 0 else 0.0
        end = "\n" if done >= total or not tty else "\r"
        out.write(f"  sil: {done}/{total} steps ({100.0 * done / total:5.1f} %), {rate:,.0f} steps/s, "
                  f"eta {eta:4.1f} s{end}")
        out.flush()

    return cb


__all__ = ["CHUNK", "DIST_ROWS", "TRACE_ROWS", "TRACE_ROW_BYTES", "CHUNK_STEP_BYTES", "DIST_ROW_BYTES",
           "FIGURE_ROW_BYTES", "FIGURE_BASE_BYTES", "FIXED_BYTES", "INPUT_ROW_BYTES", "FIGURE_FILES_BYTES",
           "output_bytes", "MAX_STEPS", "MAX_SUBSTEPS", "SilRun",
           "default_trace_every", "available_memory", "memory_needed", "chunk_steps", "check_memory", "steps_of",
           "loop_period", "build_controller", "SilSetup", "prepare", "run", "execute", "progress_printer", "MAX_TERMS", "SEED_MASK",
           "after_start", "signals_key", "check_substeps", "check_scenario", "BatchLoop"]
