"""Timing of one control step against the real-time budget (DESIGN.md section 8).

Used by ``tsgyro-rt bench`` and by the benchmarks in ``bench/``. The figures:

- per-step times of the compiled C step over a recorded input trace, from the
  host-only harness ``csrc/host/tsg_bench.c`` (chained ``CLOCK_MONOTONIC``
  timestamps after a warm-up, one clock read per step); the clock's own
  overhead is measured by the same loop without the step and reported beside:
  the *net* figures are raw minus the median clock overhead, the raw ones are
  kept;
- the mean time per step of a tight C loop (no clock inside), a cross-check;
- the cost of one step called from Python through cffi, and of the numpy
  reference step;
- optionally, instructions per step from ``valgrind --tool=callgrind`` on the
  standalone runner ``csrc/host/tsg_bench_main.c`` (a count that does not
  depend on the machine's noise).

The trace is an argument (:class:`Trace`): by default the case-1 closed loop of
the numpy reference around the RK4 plant (:func:`case1_trace`), the same kind of
inputs a SIL run feeds the step; a SIL trace or a replay CSV plugs in the same way.
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._build import CFLAGS
from .controller import Controller
from .errors import BuildError, TsgError
from .params import StepParams
from .reference import ReferenceController
from .resources import csrc_dir

#: Default number of timed steps.
DEFAULT_STEPS = 100_000
#: Default length of the recorded trace (0.1 model time at h = 1e-5: reaching and sliding phases).
DEFAULT_TRACE_STEPS = 10_000


class ToolMissingError(TsgError):
    """A system tool that an optional figure needs (valgrind) is not installed."""


@dataclass(frozen=True)
class Trace:
    """Recorded step inputs and the state estimate they start from.

    Attributes
    ----------
    Y : ndarray, shape (n, 2)
    R, V : ndarray, shape (n, 4)
    xhat0 : ndarray, shape (4,)
    source : str
        What recorded it (printed in the report).
    """

    Y: np.ndarray
    R: np.ndarray
    V: np.ndarray
    xhat0: np.ndarray
    source: str

    def __post_init__(self) -> None:
        n = len(self.Y)
        if n == 0:
            raise TsgError("the input trace has no steps")
        if np.shape(self.Y) != (n, 2) or np.shape(self.R) != (n, 4) or np.shape(self.V) != (n, 4):
            raise TsgError(f"trace arrays must be Y (n, 2), R (n, 4), V (n, 4); got {np.shape(self.Y)}, "
                           f"{np.shape(self.R)}, {np.shape(self.V)}")
        if np.shape(self.xhat0) != (4,):
            raise TsgError(f"trace xhat0 must have 4 entries, got shape {np.shape(self.xhat0)}")

    @property
    def steps(self) -> int:
        """Number of rows."""
        return len(self.Y)


def case1_trace(params: StepParams, plant_design: Any, n: int = DEFAULT_TRACE_STEPS) -> Trace:
    """The default trace: n periods of the case-1 closed loop (numpy reference + RK4 plant).

    Parameters
    ----------
    params : StepParams
        Constants of the step that closes the loop.
    plant_design : Design
        Design whose plant is simulated.
    n : int
        Number of periods.

    Returns
    -------
    Trace
    """
    from .model import coefficients
    from .scenario import CASE1_X0, reference_closed_loop

    if n < 1:
        raise TsgError(f"trace length must be >= 1 step, got {n}")
    Y, R, V = reference_closed_loop(params, coefficients(plant_design.plant), n)
    return Trace(Y, R, V, CASE1_X0.copy(), f"case-1 closed loop, {n} steps (numpy reference + RK4 plant of "
                                           f"{plant_design.name})")


def _c_arrays(ctl: Controller, trace: Trace) -> tuple[Any, ...]:
    """Trace as C arrays of the controller's precision (kept alive by the returned tuple)."""
    dt = np.float64 if ctl.precision == "double" else np.float32
    ffi = ctl.binding.ffi
    bufs = [np.ascontiguousarray(a, dtype=dt) for a in (trace.Y, trace.R, trace.V, trace.xhat0)]
    ptrs = [ffi.cast("tsg_real_t *", ffi.from_buffer(b)) for b in bufs]
    return (*ptrs, bufs)


def step_times(ctl: Controller, trace: Trace, steps: int, warmup: int | None = None) -> tuple[np.ndarray, int]:
    """Time ``steps`` C steps over a trace, one time per step (``tsg_bench_steps``).

    Parameters
    ----------
    ctl : Controller
        The compiled step to time (its state is reset to ``trace.xhat0``).
    trace : Trace
    steps : int
        Timed steps (> 0); row k mod ``trace.steps`` feeds step k.
    warmup : int, optional
        Untimed steps first (default ``min(steps, 10000)``).

    Returns
    -------
    ns : ndarray of int64, shape (steps,)
        Per-step times, each including one clock read (see :func:`clock_overhead`).
    status : int
        OR of the timed steps' statuses.
    """
    if steps < 1:
        raise TsgError(f"--steps must be >= 1, got {steps}")
    warm = min(steps, 10_000) if warmup is None else warmup
    y, r, v, x0, keep = _c_arrays(ctl, trace)
    ns = np.zeros(steps, dtype=np.int64)
    ffi = ctl.binding.ffi
    st = ctl.binding.lib.tsg_bench_steps(ctl.binding.instance, x0, trace.steps, y, r, v, warm, steps,
                                      ffi.cast("int64_t *", ffi.from_buffer(ns)))
    del keep
    if st & 0x0400:
        raise TsgError("tsg_bench_steps rejected its arguments")
    return ns, int(st)


def clock_overhead(ctl: Controller, n: int = 100_000) -> np.ndarray:
    """Back-to-back intervals of the harness clock (the loop of :func:`step_times` without the step)."""
    ns = np.zeros(n, dtype=np.int64)
    ffi = ctl.binding.ffi
    ctl.binding.lib.tsg_bench_clock(n, ffi.cast("int64_t *", ffi.from_buffer(ns)))
    return ns


def loop_ns(ctl: Controller, trace: Trace, steps: int, repeats: int = 5) -> float:
    """Mean ns per step of a tight C loop over the trace (``tsg_bench_loop``), median of repeats."""
    y, r, v, x0, keep = _c_arrays(ctl, trace)
    runs = [ctl.binding.lib.tsg_bench_loop(ctl.binding.instance, x0, trace.steps, y, r, v, steps) / steps
            for _ in range(repeats)]
    del keep
    return float(np.median(runs))


def _median_call_ns(call: Any, rows: list[Any], batches: int) -> float:
    """Median over batches of the mean ns of ``call(row)`` over the rows."""
    per = []
    for _ in range(batches):
        t0 = time.perf_counter_ns()
        for row in rows:
            call(row)
        per.append((time.perf_counter_ns() - t0) / len(rows))
    return float(np.median(per))


def cffi_call_ns(ctl: Controller, trace: Trace, calls: int = 2000, batches: int = 7) -> tuple[float, float]:
    """Cost of one C step called from Python.

    Returns
    -------
    raw_ns : float
        ``lib.tsg_step(inst, y, r, v, u)`` on preallocated cffi arrays (the cffi call itself).
    wrapper_ns : float
        :meth:`Controller.step` with numpy inputs (conversions and the returned array included).
    """
    ffi, lib = ctl.binding.ffi, ctl.binding.lib
    n = min(calls, trace.steps)
    rows = [(ffi.new("tsg_real_t[2]", list(trace.Y[k])), ffi.new("tsg_real_t[4]", list(trace.R[k])),
             ffi.new("tsg_real_t[4]", list(trace.V[k]))) for k in range(n)]
    u = ffi.new("tsg_real_t[4]")
    inst = ctl.binding.instance
    step = lib.tsg_step
    ctl.reset(trace.xhat0)
    raw = _median_call_ns(lambda a: step(inst, a[0], a[1], a[2], u), rows, batches)
    np_rows = [(trace.Y[k], trace.R[k], trace.V[k]) for k in range(n)]
    ctl.reset(trace.xhat0)
    wrapped = _median_call_ns(lambda a: ctl.step(a[0], a[1], a[2]), np_rows, batches)
    return raw, wrapped


def reference_step_ns(params: StepParams, trace: Trace, calls: int = 1000, batches: int = 5) -> float:
    """Median time of one :meth:`ReferenceController.step` (numpy reference) over trace rows."""
    ref = ReferenceController(params)
    ref.reset(trace.xhat0)
    n = min(calls, trace.steps)
    rows = [(trace.Y[k], trace.R[k], trace.V[k]) for k in range(n)]
    return _median_call_ns(lambda a: ref.step(a[0], a[1], a[2]), rows, batches)


def runner_command(header: Path, exe: Path, precision: str = "double", cc: str = "cc",
                   fast_pow: bool = False, step: Path | None = None) -> list[str]:
    """Compiler command of the standalone runner ``csrc/host/tsg_bench_main.c`` with a gains header.

    Same flags as the cffi modules (:data:`tsgyro_rt._build.CFLAGS`), so the counted
    code is the code that the other figures time; with ``step``, the design-specialized
    step file is compiled in (``-DTSG_SPECIALIZED_STEP``).
    """
    from .export import read_header

    name = read_header(header).name  # a tsgyro-rt gains header, or an InputError saying why not
    csrc = csrc_dir()
    return [cc, *CFLAGS, *(["-DTSG_USE_FLOAT"] if precision == "float" else []),
            *(["-DTSG_FAST_POW"] if fast_pow else []), *(["-DTSG_SPECIALIZED_STEP"] if step else []),
            f"-I{csrc}", f"-I{header.resolve().parent}", f'-DTSG_BENCH_HEADER="{header.name}"',
            f"-DTSG_BENCH_PARAMS=TSG_{name}_PARAMS_INIT",
            str(csrc / "tsg_ctrl.c"), str(csrc / "tsg_fastmath.c"), *([str(Path(step).resolve())] if step else []),
            str(csrc / "host" / "tsg_bench_main.c"), "-lm", "-o", str(exe)]


_TOTALS_RE = re.compile(r"^(?:summary|totals):\s+(\d+)", re.MULTILINE)


def instructions_per_step(header: Path, trace: Trace, precision: str = "double", steps: int | None = None,
                          cc: str = "cc", fast_pow: bool = False, step: Path | None = None) -> float:
    """Instructions per ``tsg_step`` (libm calls included) from callgrind over the trace.

    Builds the standalone runner with the header, runs it under
    ``valgrind --tool=callgrind --toggle-collect=tsg_step`` (only instructions
    executed inside tsg_step and its callees are counted) and divides the total
    by the number of steps.

    Parameters
    ----------
    header : Path
        Gains header of the design.
    trace : Trace
    precision : {"double", "float"}
    steps : int, optional
        Steps to run (default: the trace length).
    cc : str
        C compiler.
    fast_pow : bool
        Count the ``-DTSG_FAST_POW`` build.
    step : Path, optional
        Count the design-specialized step of this file instead of the generic one.

    Returns
    -------
    float

    Raises
    ------
    ToolMissingError
        valgrind (or the compiler) is not installed.
    BuildError
        The runner does not build or run.
    """
    from .replay import write_inputs

    if shutil.which("valgrind") is None:
        raise ToolMissingError("valgrind is not installed, so no instruction count "
                               "(Debian: apt-get install valgrind); the timing figures do not need it")
    if shutil.which(cc) is None:
        raise ToolMissingError(f"C compiler {cc!r} not found; --instructions builds a standalone runner")
    n = trace.steps if steps is None else steps
    with tempfile.TemporaryDirectory(prefix="tsg-bench-") as tmp:
        d = Path(tmp)
        exe = d / "tsg_bench_main"
        p = subprocess.run(runner_command(Path(header), exe, precision, cc, fast_pow, step), capture_output=True,
                           text=True)
        if p.returncode != 0:
            raise BuildError(f"building the callgrind runner failed: {p.stderr.strip()[:500]}")
        write_inputs(d / "trace.csv", trace.Y, trace.R, trace.V)
        out = d / "callgrind.out"
        x0 = ",".join(repr(float(t)) for t in trace.xhat0)
        p = subprocess.run(["valgrind", "--tool=callgrind", "--toggle-collect=tsg_step",
                            f"--callgrind-out-file={out}", str(exe), str(d / "trace.csv"), str(n), x0],
                           capture_output=True, text=True)
        if p.returncode != 0 or not out.exists():
            raise BuildError(f"callgrind run failed: {p.stderr.strip()[-500:]}")
        m = _TOTALS_RE.search(out.read_text(encoding="utf-8", errors="replace"))
        if m is None:
            raise BuildError(f"no instruction total in {out.name}")
        return int(m.group(1)) / n


@dataclass(frozen=True)
class Budget:
    """Real-time budget of one step (DESIGN.md section 8).

    Attributes
    ----------
    h : float
        Sample period, model time.
    time_scale : float
        Seconds of wall time per model time unit (default reading: the paper's seconds).
    w0 : float
        Reference frequency (rad/s) of the physical reading tau = w0 t.
    """

    h: float
    time_scale: float
    w0: float

    @property
    def budget_ns(self) -> float:
        """h * time_scale, in ns."""
        return self.h * self.time_scale * 1e9

    @property
    def physical_ns(self) -> float:
        """h / w0 (model time read as tau = w0 t), in ns."""
        return self.h / self.w0 * 1e9


@dataclass(frozen=True)
class BenchResult:
    """All figures of one ``tsgyro-rt bench`` run (ns unless named otherwise)."""

    precision: str
    fast_pow: bool
    design: str
    trace: str
    steps: int
    median_ns: float
    p99_ns: float
    p999_ns: float
    max_ns: float
    raw_median_ns: float
    raw_p99_ns: float
    raw_p999_ns: float
    raw_max_ns: float
    clock_overhead_ns: float
    loop_ns: float
    budget: Budget
    cffi_call_ns: float
    controller_step_ns: float
    reference_ns: float
    status: int
    instructions_per_step: float | None = None
    instructions_note: str | None = None
    step: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def utilization(self) -> dict[str, float]:
        """Median and worst-case fraction of the budget h * time_scale."""
        b = self.budget.budget_ns
        return {"median": self.median_ns / b, "worst": self.max_ns / b}

    @property
    def utilization_physical(self) -> dict[str, float]:
        """Median and worst-case fraction of the physical budget h / w0."""
        b = self.budget.physical_ns
        return {"median": self.median_ns / b, "worst": self.max_ns / b}

    @property
    def max_rate_hz(self) -> float:
        """Highest loop rate at which every timed step met its deadline: 1 / max."""
        return 1e9 / self.max_ns if self.max_ns > 0 else math.inf

    @property
    def rate_p999_hz(self) -> float:
        """Loop rate at which 1 step in 1000 would be late: 1 / p99.9."""
        return 1e9 / self.p999_ns if self.p999_ns > 0 else math.inf

    @property
    def reference_ratio(self) -> float:
        """numpy reference step time / C median step time."""
        return self.reference_ns / self.median_ns if self.median_ns > 0 else math.inf

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``tsgyro-rt bench --json``."""
        d: dict[str, Any] = {
            "precision": self.precision, "fast_pow": self.fast_pow, "step": self.step, "design": self.design,
            "trace": self.trace, "steps": self.steps,
            "median_ns": self.median_ns, "p99_ns": self.p99_ns, "p999_ns": self.p999_ns, "max_ns": self.max_ns,
            "raw": {"median_ns": self.raw_median_ns, "p99_ns": self.raw_p99_ns, "p999_ns": self.raw_p999_ns,
                    "max_ns": self.raw_max_ns},
            "clock_overhead_ns": self.clock_overhead_ns, "loop_ns": self.loop_ns,
            "h": self.budget.h, "time_scale": self.budget.time_scale, "w0": self.budget.w0,
            "budget_ns": self.budget.budget_ns, "utilization": self.utilization,
            "budget_physical_ns": self.budget.physical_ns, "utilization_physical": self.utilization_physical,
            "max_rate_hz": self.max_rate_hz, "rate_p999_hz": self.rate_p999_hz,
            "cffi_call_ns": self.cffi_call_ns, "controller_step_ns": self.controller_step_ns,
            "reference_ns": self.reference_ns, "reference_ratio": self.reference_ratio,
            "status": self.status,
        }
        if self.instructions_per_step is not None or self.instructions_note is not None:
            d["instructions_per_step"] = self.instructions_per_step
            if self.instructions_note:
                d["instructions_note"] = self.instructions_note
        d.update(self.extra)
        return d


def _fmt_rate(hz: float) -> str:
    if not math.isfinite(hz):
        return "inf"
    return f"{hz / 1e6:.3g} MHz" if hz >= 1e6 else f"{hz / 1e3:.3g} kHz"


def report_text(res: BenchResult) -> str:
    """The printed report of ``tsgyro-rt bench``."""
    b = res.budget
    u, up = res.utilization, res.utilization_physical
    lines = [
        f"tsgyro-rt bench: {res.design}, {res.precision} build"
        + (" with -DTSG_FAST_POW" if res.fast_pow else "")
        + (f", specialized step {res.step}" if res.step else ", generic step") + f", {res.steps} timed steps",
        f"trace: {res.trace}",
        "",
        "C step, per-step times (ns)   median      p99    p99.9      max",
        f"  net (raw - clock median)  {res.median_ns:8.1f} {res.p99_ns:8.1f} {res.p999_ns:8.1f} {res.max_ns:8.0f}",
        f"  raw (step + 1 clock read) {res.raw_median_ns:8.1f} {res.raw_p99_ns:8.1f} {res.raw_p999_ns:8.1f} "
        f"{res.raw_max_ns:8.0f}",
        f"  clock overhead (median of back-to-back reads, subtracted above): {res.clock_overhead_ns:.1f} ns",
        f"  tight C loop, no clock inside (mean):                            {res.loop_ns:.1f} ns/step",
        "",
        f"budget h * time_scale = {b.h:g} * {b.time_scale:g} s = {b.budget_ns:.0f} ns (model time read as seconds)",
        f"  utilization: median {100 * u['median']:.3g} %, worst case {100 * u['worst']:.3g} %",
        f"budget h / w0 = {b.h:g} / {b.w0:g} rad/s = {b.physical_ns:.3g} ns (physical reading tau = w0 t)",
        f"  utilization: median {100 * up['median']:.3g} %, worst case {100 * up['worst']:.3g} %",
        f"highest loop rate on this host: {_fmt_rate(res.max_rate_hz)} (1/max: every step on time), "
        f"{_fmt_rate(res.rate_p999_hz)} (1/p99.9)",
        "",
        f"one step from Python through cffi: {res.cffi_call_ns:.0f} ns (lib.tsg_step), "
        f"{res.controller_step_ns:.0f} ns (Controller.step with numpy arrays)",
        f"numpy reference step: {res.reference_ns / 1e3:.1f} us = {res.reference_ratio:.0f} x the C median",
    ]
    if res.instructions_per_step is not None:
        lines.append(f"instructions per step (callgrind, tsg_step incl. libm): {res.instructions_per_step:.1f}")
    elif res.instructions_note:
        lines.append(f"instructions per step: not measured: {res.instructions_note}")
    if res.status & 0xFF00:
        lines.append(f"note: some timed steps returned an error status (0x{res.status:04x})")
    return "\n".join(lines)


def run_bench(ctl: Controller, trace: Trace, budget: Budget, *, design: str, steps: int = DEFAULT_STEPS,
              header: Path | None = None, instructions: bool = False, reference_calls: int = 1000,
              cffi_calls: int = 2000) -> BenchResult:
    """All figures of ``tsgyro-rt bench`` for one compiled step.

    Parameters
    ----------
    ctl : Controller
        The compiled step (its precision is the one benchmarked).
    trace : Trace
        Inputs fed to the step.
    budget : Budget
    design : str
        Name printed in the report.
    steps : int
        Timed C steps (>= 1).
    header : Path, optional
        Gains header for the instruction count (required when ``instructions``).
    instructions : bool
        Also count instructions per step with callgrind (valgrind needed; when it is
        missing the result says so in ``instructions_note``).
    reference_calls, cffi_calls : int
        Rows used for the Python-side timings.

    Returns
    -------
    BenchResult
    """
    if steps < 1:
        raise TsgError(f"--steps must be >= 1, got {steps}")
    clock = clock_overhead(ctl, min(max(steps, 10_000), 200_000))
    ns, status = step_times(ctl, trace, steps)
    loop = loop_ns(ctl, trace, max(steps, 10_000))
    c_med = float(np.median(clock))
    raw = {q: float(np.percentile(ns, q)) for q in (50, 99, 99.9)}
    raw_max = float(ns.max())
    raw_call, wrapped = cffi_call_ns(ctl, trace, cffi_calls)
    ref = reference_step_ns(ctl.params, trace, reference_calls)
    n_ins: float | None = None
    note: str | None = None
    if instructions:
        if header is None:
            raise TsgError("instruction counts need the gains header of the design")
        try:
            n_ins = instructions_per_step(header, trace, ctl.precision, fast_pow=ctl.fast_pow, step=ctl.step_file)
        except ToolMissingError as exc:
            note = str(exc)
    return BenchResult(
        precision=ctl.precision, fast_pow=ctl.fast_pow, design=design, trace=trace.source, steps=steps,
        median_ns=raw[50] - c_med, p99_ns=raw[99] - c_med, p999_ns=raw[99.9] - c_med, max_ns=raw_max - c_med,
        raw_median_ns=raw[50], raw_p99_ns=raw[99], raw_p999_ns=raw[99.9], raw_max_ns=raw_max,
        clock_overhead_ns=c_med, loop_ns=loop, budget=budget, cffi_call_ns=raw_call,
        controller_step_ns=wrapped, reference_ns=ref, status=status,
        instructions_per_step=n_ins, instructions_note=note,
        step=ctl.step_file.name if ctl.step_file is not None else None)


def write_json(res: BenchResult, path: Path) -> None:
    """Write :meth:`BenchResult.to_dict` as JSON (atomically, via export.write_files)."""
    import json

    from .export import write_files

    write_files({Path(path): json.dumps(res.to_dict(), indent=2, sort_keys=False) + "\n"})


__all__ = ["Budget", "BenchResult", "Trace", "ToolMissingError", "case1_trace", "step_times", "clock_overhead",
           "loop_ns", "cffi_call_ns", "reference_step_ns", "instructions_per_step", "runner_command",
           "run_bench", "report_text", "write_json"]
