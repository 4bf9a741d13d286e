"""Reference signals, disturbances and the SIL scenarios (DESIGN.md section 7).

- the paper's reference and disturbances, and a closed loop of the numpy
  reference step around the RK4 plant that records realistic step inputs
  (:func:`reference_closed_loop`, used by golden vectors and benchmarks);
- the scenario file format of ``tsgyro-rt sil`` (:func:`parse_scenario`) and the
  built-in scenarios ``paper_case1`` and ``paper_case2`` (:data:`BUILTIN`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._toml import loads_toml, read_toml_text
from .design import TableReader
from .errors import DesignError, TsgError
from .model import Coefficients
from .params import StepParams, plant_input
from .plant import Plant
from .reference import ReferenceController
from .resources import gains_dir


def paper_reference(t: np.ndarray) -> np.ndarray:
    """X_r(t) = [sin(4.17 t), 1.2 sin(5.11 t), and their derivatives].

    Parameters
    ----------
    t : array_like
        Times, model units.

    Returns
    -------
    ndarray, shape t.shape + (4,)
    """
    t = np.asarray(t, dtype=float)
    return np.stack([np.sin(4.17 * t), 1.2 * np.sin(5.11 * t),
                     4.17 * np.cos(4.17 * t), 1.2 * 5.11 * np.cos(5.11 * t)], axis=-1)


@dataclass(frozen=True)
class SineDisturbance:
    """d(t) = [ax sin(wx t), ay sin(wy t)]."""

    ax: float
    wx: float
    ay: float
    wy: float

    def __call__(self, t: float) -> np.ndarray:
        """Disturbance forces at time t."""
        return np.array([self.ax * np.sin(self.wx * t), self.ay * np.sin(self.wy * t)])


#: Paper case 1: dx = sin(2 pi t), dy = 1.5 sin(2.75 pi t).
CASE1_DISTURBANCE = SineDisturbance(1.0, 2 * np.pi, 1.5, 2.75 * np.pi)
#: Paper case 1 initial state (plant and estimate).
CASE1_X0 = np.array([0.005, 0.015, 0.0, 0.0])


def discrete_rate(R: np.ndarray, h: float) -> np.ndarray:
    """v_k = (r_{k+1} - r_k)/h for k = 0..n-1 from n+1 reference samples."""
    return (R[1:] - R[:-1]) / h


def reference_closed_loop(params: StepParams, coef: Coefficients, n: int, x0: np.ndarray = CASE1_X0,
                          dist: SineDisturbance = CASE1_DISTURBANCE, substeps: int = 4
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step inputs of n periods of the closed loop: numpy reference step around the RK4 plant.

    Parameters
    ----------
    params : StepParams
    coef : Coefficients
        Plant coefficients.
    n : int
        Number of control periods.
    x0 : ndarray, shape (4,)
        Initial plant state and estimate.
    dist : SineDisturbance
    substeps : int
        RK4 steps per period.

    Returns
    -------
    Y : ndarray, shape (n, 2)
    R, V : ndarray, shape (n, 4)
        Measurements, references and discrete reference rates fed to the step.
    """
    h = params.h
    plant = Plant(coef, substeps)
    ref = ReferenceController(params)
    ref.reset(np.array(x0, dtype=float))
    R_all = paper_reference(np.arange(n + 1) * h)
    V = discrete_rate(R_all, h)
    R = R_all[:-1]
    X = np.array(x0, dtype=float)
    Y = np.zeros((n, 2))
    for k in range(n):
        Y[k] = X[:2]
        u, _ = ref.step(Y[k], R[k], V[k])
        X = plant.advance(X, plant_input(params, u), k * h, h, dist)
    return Y, R, V


# --------------------------------------------------------------------------------------
# SIL scenarios: file format, built-ins
# --------------------------------------------------------------------------------------

#: A scenario name: it becomes a folder name (out/sil/NAME), so no separators and no leading dot.
SCENARIO_NAME_RE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,99}", re.ASCII)
RATES = ("discrete", "analytic")
DIST_KINDS = ("sine", "step", "noise")
UNCERTAIN = ("a1", "a2", "b1", "b2", "c1", "c2", "d1", "d2", "e1", "e2")


@dataclass(frozen=True)
class DisturbanceTerm:
    """One additive disturbance term on the force rows [dx, dy].

    ``sine``: amplitude * sin(frequency t + phase); ``step``: amplitude for t >= time;
    ``noise``: band-limited Gaussian noise (first-order low-pass of white noise,
    stationary, seeded) with the given rms and bandwidth (rad per model time).
    """

    kind: str
    amplitude: np.ndarray = field(default_factory=lambda: np.zeros(2))
    frequency: np.ndarray = field(default_factory=lambda: np.zeros(2))
    phase: np.ndarray = field(default_factory=lambda: np.zeros(2))
    time: float = 0.0
    rms: np.ndarray = field(default_factory=lambda: np.zeros(2))
    bandwidth: float = 100.0
    seed: int = 0

    def sample(self, t: np.ndarray) -> np.ndarray:
        """Values at the (uniform) times ``t``, shape (len(t), 2)."""
        return self.sample_columns(t).T

    def sample_columns(self, t: np.ndarray) -> np.ndarray:
        """:meth:`sample` transposed, shape (2, len(t)): one row an axis (numpy runs faster along rows).

        A ``noise`` term needs the whole grid: a single time is a TsgError (see
        :func:`tsgyro_rt.interop_control.sil_disturbance` for a function of t)."""
        t = np.asarray(t, dtype=float)
        if self.kind == "sine":  # amplitude * sin(t * frequency + phase), as numpy would broadcast it
            ph = np.multiply.outer(self.frequency, t)
            ph += self.phase[:, None]
            np.sin(ph, out=ph)
            ph *= self.amplitude[:, None]
            return ph
        if self.kind == "step":
            return np.where((t >= self.time)[None, :], self.amplitude[:, None], 0.0)
        if len(t) == 1:  # a process on a uniform grid: one time has no grid (it would freeze the noise)
            raise TsgError("a noise disturbance term is a process on a uniform grid: give the whole grid (two or "
                           "more times), or for a function of t as the SIL applies it (e.g. a python-control "
                           "plant) use tsgyro_rt.interop_control.sil_disturbance(sc, h, substeps)")
        dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
        return NoiseStream(self, dt).take_columns(len(t))


class NoiseStream:
    """The ``noise`` term of a disturbance on a uniform grid, drawn in consecutive pieces (numpy's generator).

    This is the numpy model of the term (:meth:`Scenario.disturbance`); the SIL loop
    draws its own stream in C (the same process, the generator of DESIGN.md section 7.1),
    so the two agree in distribution, not value for value. The SIL's stream itself, as a
    function of t: :func:`tsgyro_rt.interop_control.sil_disturbance`.

    Exact discretization of a stationary Ornstein-Uhlenbeck process: ``out[0] = w[0]``,
    ``out[m] = a out[m-1] + sqrt(1 - a^2) w[m]`` with ``a = exp(-bandwidth dt)`` and w
    standard normal from the term's seed, times ``rms``. The generator's draws are a
    stream and the filter state is carried from piece to piece, so that pieces of any
    sizes, concatenated, equal one piece of the total length bit for bit.

    Parameters
    ----------
    term : DisturbanceTerm
        A term of kind ``noise``.
    dt : float
        Grid spacing.
    """

    def __init__(self, term: DisturbanceTerm, dt: float) -> None:
        self._a = math.exp(-term.bandwidth * dt)
        self._b = math.sqrt(1.0 - self._a * self._a)
        self._rng = np.random.default_rng(term.seed)
        self._rms = term.rms
        self._zi: np.ndarray | None = None  # filter state after the last sample, a * out[-1]

    def take(self, count: int) -> np.ndarray:
        """The next ``count`` grid values, shape (count, 2)."""
        return self.take_columns(count).T

    def take_columns(self, count: int) -> np.ndarray:
        """:meth:`take` transposed, shape (2, count)."""
        from scipy.signal import lfilter

        w = self._rng.standard_normal((count, 2)).T  # the draws fill rows (time-major), as for one draw
        a, b = self._a, self._b
        if count == 0:
            return w.copy()
        if self._zi is None:  # first sample of the process: out[0] = w[0]
            first, w = w[:, :1], w[:, 1:]
            self._zi = a * first
        else:
            first = w[:, :0]
        if w.shape[1] == 0:
            return first * self._rms[:, None]
        rest, self._zi = lfilter([b], [1.0, -a], w, axis=1, zi=self._zi)
        return np.hstack([first, rest]) * self._rms[:, None]


class DisturbanceStream:
    """The disturbance of a scenario on the grid ``t_i = i dt`` (i = 0, 1, ...), in consecutive pieces.

    ``take(n1)``, ``take(n2)``, ... concatenated equal
    ``Scenario.disturbance(np.arange(n1 + n2 + ...) * dt)`` bit for bit, without ever
    holding the whole grid (long SIL runs generate it chunk by chunk).

    Parameters
    ----------
    terms : tuple of DisturbanceTerm
    dt : float
        Grid spacing (> 0).
    """

    def __init__(self, terms: tuple[DisturbanceTerm, ...], dt: float) -> None:
        self._terms = terms
        self._dt = dt
        self._next = 0
        self._noise = {i: NoiseStream(tm, dt) for i, tm in enumerate(terms) if tm.kind == "noise"}

    def take(self, count: int) -> np.ndarray:
        """Values at the next ``count`` grid points, shape (count, 2)."""
        t = np.arange(self._next, self._next + count, dtype=float) * self._dt  # i dt, as np.arange(n) * dt
        out = np.zeros((2, count))
        for i, term in enumerate(self._terms):
            out += self._noise[i].take_columns(count) if i in self._noise else term.sample_columns(t)
        self._next += count
        return _rows(out)


def _rows(cols: np.ndarray) -> np.ndarray:
    """The C-contiguous transpose of a (k, n) array, one column at a time (faster than a transposed copy)."""
    out = np.empty((cols.shape[1], cols.shape[0]))
    for j in range(cols.shape[0]):
        out[:, j] = cols[j]
    return out


@dataclass(frozen=True)
class Scenario:
    """A SIL run: which controller, which plant, which signals, which sensor and actuator.

    Attributes are those of the scenario file (see :func:`parse_scenario`).
    """

    name: str
    design: Path
    header: Path | None
    precision: str
    fast_pow: bool
    duration: float
    substeps: int
    rate: str
    x0: np.ndarray
    xhat0: np.ndarray
    ref_amplitude: np.ndarray
    ref_frequency: np.ndarray
    disturbances: tuple[DisturbanceTerm, ...]
    plant_uncertainty: dict[str, float]
    noise_rms: np.ndarray
    quantization: float
    delay: bool
    sensor_seed: int
    act_max: np.ndarray
    nan_steps: tuple[int, ...]
    hold_on_error: bool
    dob: bool
    s_band: float
    true_band_rel: float
    paper: dict[str, Any] | None
    source: str = "<memory>"
    trace_every: int | None = None
    plant_actuation: str | None = None
    step: Path | None = None

    def reference(self, t: np.ndarray) -> np.ndarray:
        """X_r(t) = [Ax sin(wx t), Ay sin(wy t), derivatives], shape (len(t), 4)."""
        A, w = self.ref_amplitude, self.ref_frequency
        ph = np.multiply.outer(w, np.asarray(t, dtype=float))  # (2, n): numpy runs faster along rows
        out = np.empty((4, ph.shape[1]))
        np.sin(ph, out=out[:2])
        out[:2] *= A[:, None]
        np.cos(ph, out=out[2:])
        out[2:] *= (A * w)[:, None]
        return _rows(out)  # [A sin(w t), A w cos(w t)]

    def reference_rate_analytic(self, t: np.ndarray) -> np.ndarray:
        """dX_r/dt, shape (len(t), 4)."""
        A, w = self.ref_amplitude, self.ref_frequency
        ph = np.outer(t, w)
        return np.hstack([A * w * np.cos(ph), -A * w * w * np.sin(ph)])

    def reference_rate(self, R: np.ndarray, h: float) -> np.ndarray:
        """The reference rates v_k the SIL feeds the step, for the samples R = reference(k h), k = 0..n.

        Parameters
        ----------
        R : ndarray, shape (n + 1, 4)
            The reference at the sample instants t_k = k h, one past the last step.
        h : float
            Sample period (model time).

        Returns
        -------
        ndarray, shape (n, 4)
            ``(r_{k+1} - r_k) / h``, or dX_r/dt at t_k for ``rate = "analytic"``.
        """
        if self.rate == "analytic":
            return self.reference_rate_analytic(np.arange(len(R) - 1) * h)
        return discrete_rate(R, h)

    def reference_amplitudes(self) -> np.ndarray:
        """Amplitude of each reference component [Ax, Ay, Ax wx, Ay wy]."""
        return np.concatenate([np.abs(self.ref_amplitude), np.abs(self.ref_amplitude * self.ref_frequency)])

    def disturbance_stream(self, dt: float) -> DisturbanceStream:
        """The disturbance on the grid ``i dt``, generated piece by piece (see :class:`DisturbanceStream`)."""
        return DisturbanceStream(self.disturbances, dt)

    def disturbance(self, t: np.ndarray) -> np.ndarray:
        """Sum of the disturbance terms at the uniform times t, shape (len(t), 2).

        A noise term is drawn on the grid t (numpy's generator: the SIL's values agree in
        distribution); a single time with a noise term is a TsgError. For ``d(t)`` as the SIL
        applies it: :func:`tsgyro_rt.interop_control.sil_disturbance`."""
        try:
            t = np.asarray(t, dtype=float)
        except (TypeError, ValueError):
            raise TsgError(f"disturbance(t): t must be an array of times (model time), got {type(t).__name__}") \
                from None
        if t.ndim != 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise TsgError("disturbance(t): t must be a 1-D array of finite, increasing times (model time), got "
                           f"shape {t.shape}")
        out = np.zeros((len(t), 2))
        for term in self.disturbances:
            out += term.sample(t)
        return out


def _resolve(base: Path, name: str) -> Path:
    p = Path(name)
    return p if p.is_absolute() else (base / p)


def parse_scenario(text: str, source: str = "<memory>", base: Path | None = None) -> Scenario:
    """Parse and validate a scenario file.

    Format (every key optional unless marked; defaults are the paper's case 1)::

        name = "my_run"
        design = "gains/paper_case1.toml"   # required: controller design and plant parameters
        header = "gains/paper_case1.h"      # optional: run the core compiled with this header
        step = "gains/paper_case1_step.c"   # optional, with header: its design-specialized step
                                            # (tsgyro-rt synth --step): the same bits, faster
        precision = "double"                # or "float"
        fast_pow = false                    # true: core built with -DTSG_FAST_POW (fast float powers)
        duration = 1.0                      # model time
        substeps = 4                        # RK4 steps per control period
        rate = "discrete"                   # reference rate: (r_{k+1}-r_k)/h, or "analytic"
        x0 = [0.005, 0.015, 0.0, 0.0]       # initial plant state
        xhat0 = [0.005, 0.015, 0.0, 0.0]    # initial estimate (default: x0)
        dob = true                          # false: DOB off (bd = 0; augmented: M = 0)
        trace_every = 1                     # keep every N-th step in traces.npz (default: from the
                                            # run length, full resolution up to 200,000 steps)

        [reference]
        amplitude = [1.0, 1.2]
        frequency = [4.17, 5.11]            # rad per model time

        [[disturbance]]                     # any number of terms, summed
        kind = "sine"                       # "sine", "step" or "noise"
        amplitude = [1.0, 1.5]
        frequency = [6.283185307179586, 8.63937979737193]
        # phase = [0, 0]   (sine) | time = 0.5 (step) | rms = [..], bandwidth = 100, seed = 0 (noise)

        [plant_uncertainty]                 # relative deviation of the plant's coefficients
        c1 = 0.1                            # a1 a2 b1 b2 c1 c2 d1 d2 e1 e2

        [sensor]
        noise_rms = [0.0, 0.0]
        quantization = 0.0
        delay = false                       # u_k applied over [t_{k+1}, t_{k+2})
        seed = 0
        nan_steps = []                      # measurement NaN at these step indices
        on_error = "hold"                   # fault path on an error status: hold the last valid
                                            # command ("hold") or apply the core's u = 0 ("zero")

        [actuator]
        u_max = [0, 0, 0, 0]                # plant-side limits, 0 = none; nu entries (2 for a force design)

        [plant]
        actuation = "force"                 # optional: a paper-mode design on the physical plant
                                            # (u1, u2 dropped); default: the design's own plant

        [metrics]
        s_band = 1e-6                       # band of the paper's metric s = X_r - Xhat
        true_band = 0.02                    # band of X_r - X, fraction of the reference amplitude

    Parameters
    ----------
    text : str
    source : str
        Name for messages.
    base : Path, optional
        Folder that relative paths are resolved against (default: the current folder).

    Returns
    -------
    Scenario

    Raises
    ------
    DesignError
        Naming the file and the key.
    """
    data = loads_toml(text, source)
    return scenario_from_data(data, source, base)


def scenario_from_data(data: dict[str, Any], source: str = "<memory>", base: Path | None = None,
                       designs: dict[Path, Any] | None = None) -> Scenario:
    """Validate an already-parsed scenario document (the dict ``tomllib`` gives) into a Scenario.

    The same checks and messages as :func:`parse_scenario`, which calls it; campaigns use it
    to build each run's scenario from the base document with the run's values set.

    Parameters
    ----------
    data : dict
        The TOML document (not modified).
    source : str
        Name for messages.
    base : Path, optional
        Folder that relative paths are resolved against (default: the current folder).
    designs : dict, optional
        The caller's cache of loaded designs by path (filled here): many scenarios of one
        design (a campaign's chunk) load it once.

    Returns
    -------
    Scenario

    Raises
    ------
    DesignError
        Naming the source and the key.
    """
    r = TableReader(source, data)
    r.check_keys("", data, _TOP_KEYS + _SECTIONS)
    return Scenario(**_top_level(r, data, Path.cwd() if base is None else base), **_reference(r, data),
                    **_disturbances(r, data), **_plant_uncertainty(r, data), **_sensor(r, data),
                    **_actuator_sized(r, data, base, designs), **_plant(r, data), **_metrics(r, data), **_paper(r, data),
                    source=source)


#: Top-level keys and sections of a scenario file.
_TOP_KEYS = ("name", "design", "header", "step", "precision", "fast_pow", "duration", "substeps", "rate", "x0", "xhat0", "dob",
             "trace_every")
_SECTIONS = ("reference", "disturbance", "plant_uncertainty", "sensor", "actuator", "metrics", "paper", "plant")


def _actuator_sized(r: TableReader, data: dict[str, Any], base: Path | None,
                    designs: dict[Path, Any] | None = None) -> dict[str, Any]:
    """``[actuator]`` with the default limits sized to the design's inputs (4, or 2 for a force design)."""
    out = _actuator(r, data)
    if out["act_max"] is None:
        from .design import load_design_cached

        path = _resolve(Path.cwd() if base is None else base, r.string(data, "", "design", None))
        out["act_max"] = np.zeros(2 if load_design_cached(path, designs).smc.actuation == "force" else 4)
    return out


#: Largest step index or count a scenario may name (2^53: every step index is exact in a double).
MAX_INDEX = 2 ** 53


def _count_key(r: TableReader, data: dict[str, Any], key: str) -> int:
    """A top-level whole number in [1, 2^53)."""
    v = r.integer(data, "", key, 1, minimum=1)
    if v >= MAX_INDEX:
        raise r.fail(key, f"must be below 2^53, got {v}")
    return v


def _section(r: TableReader, data: dict[str, Any], name: str, allowed: tuple[str, ...]) -> dict[str, Any]:
    """An optional ``[name]`` table (empty when absent), its keys checked."""
    t = data.get(name, {})
    if not isinstance(t, dict):
        raise r.fail(f"[{name}]", "must be a table")
    r.check_keys(f"[{name}].", t, allowed)
    return t


def folder_name(r: TableReader, data: dict[str, Any], default: str | None) -> str:
    """The top-level ``name`` of a scenario or campaign file, which names an output folder
    (:data:`SCENARIO_NAME_RE`), or DesignError naming the key."""
    name = r.string(data, "", "name", default)
    if not SCENARIO_NAME_RE.fullmatch(name):
        raise r.fail("name", f"must be 1 to 100 letters, digits, '_', '-' or '.', not starting with '.' or '-' "
                             f"(it names the output folder), got {name!r}")
    return name


def _input_file(r: TableReader, data: dict[str, Any], base: Path, key: str) -> Path:
    """The file that the top-level ``key`` names (resolved against ``base``): an existing regular file."""
    p = _resolve(base, r.string(data, "", key, None))
    if not p.is_file():
        if p.exists():
            raise r.fail(key, f"{key} file {p} is not a regular file (a folder, FIFO or device)")
        raise r.fail(key, f"{key} file not found: {p}")
    return p


def _top_level(r: TableReader, data: dict[str, Any], base: Path) -> dict[str, Any]:
    """The top-level keys: name, controller (design, header, precision), run length, initial states."""
    name = folder_name(r, data, "scenario")
    design = _input_file(r, data, base, "design")
    header = _input_file(r, data, base, "header") if "header" in data else None
    step = None
    if "step" in data:
        if header is None:
            raise r.fail("step", "a specialized step is compiled with its header: give header too")
        step = _input_file(r, data, base, "step")
    x0 = r.array(data, "", "x0", (4,)) if "x0" in data else CASE1_X0.copy()
    return dict(name=name, design=design, header=header, step=step,
                precision=r.string(data, "", "precision", "double", ("double", "float")),
                fast_pow=r.boolean(data, "", "fast_pow", False),
                duration=r.number(data, "", "duration", default=1.0, positive=True),
                substeps=r.integer(data, "", "substeps", 4, minimum=1),
                rate=r.string(data, "", "rate", "discrete", RATES),
                x0=x0, xhat0=r.array(data, "", "xhat0", (4,)) if "xhat0" in data else x0.copy(),
                dob=r.boolean(data, "", "dob", True),
                trace_every=_count_key(r, data, "trace_every") if "trace_every" in data else None)


def _reference(r: TableReader, data: dict[str, Any]) -> dict[str, Any]:
    """``[reference]``: amplitudes and frequencies of the two sines."""
    ref = _section(r, data, "reference", ("amplitude", "frequency"))
    return dict(ref_amplitude=r.array(ref, "reference", "amplitude", (2,)) if "amplitude" in ref
                else np.array([1.0, 1.2]),
                ref_frequency=r.array(ref, "reference", "frequency", (2,)) if "frequency" in ref
                else np.array([4.17, 5.11]))


def _disturbance_term(r: TableReader, t: Any, i: int) -> DisturbanceTerm:
    """One ``[[disturbance]]`` table."""
    sect = f"disturbance[{i}]"
    if not isinstance(t, dict):
        raise r.fail(f"[{sect}]", "must be a table")
    kind = r.string(t, sect, "kind", None, DIST_KINDS)
    allowed = {"sine": ("kind", "amplitude", "frequency", "phase"), "step": ("kind", "amplitude", "time"),
               "noise": ("kind", "rms", "bandwidth", "seed")}[kind]
    r.check_keys(f"[{sect}].", t, allowed)
    if kind == "sine":
        return DisturbanceTerm(kind, amplitude=r.array(t, sect, "amplitude", (2,)),
                               frequency=r.array(t, sect, "frequency", (2,)),
                               phase=r.array(t, sect, "phase", (2,)) if "phase" in t else np.zeros(2))
    if kind == "step":
        return DisturbanceTerm(kind, amplitude=r.array(t, sect, "amplitude", (2,)),
                               time=r.number(t, sect, "time", nonneg=True))
    rms = r.array(t, sect, "rms", (2,))
    if np.any(rms < 0):
        raise r.fail(f"[{sect}].rms", "must be >= 0")
    return DisturbanceTerm(kind, rms=rms, bandwidth=r.number(t, sect, "bandwidth", default=100.0, positive=True),
                           seed=r.integer(t, sect, "seed", 0))


def _disturbances(r: TableReader, data: dict[str, Any]) -> dict[str, Any]:
    """``[[disturbance]]``: any number of terms (default: the paper's case-1 sines)."""
    dl = data.get("disturbance", None)
    if dl is None:
        return dict(disturbances=(DisturbanceTerm("sine", np.array([1.0, 1.5]),
                                                  np.array([2 * np.pi, 2.75 * np.pi])),))
    if not isinstance(dl, list):
        raise r.fail("[[disturbance]]", "must be an array of tables ([[disturbance]])")
    return dict(disturbances=tuple(_disturbance_term(r, t, i) for i, t in enumerate(dl)))


def _plant_uncertainty(r: TableReader, data: dict[str, Any]) -> dict[str, Any]:
    """``[plant_uncertainty]``: relative deviations of the plant's coefficients, each > -1."""
    pu = _section(r, data, "plant_uncertainty", UNCERTAIN)
    unc = {k: r.number(pu, "plant_uncertainty", k) for k in pu}
    for k, v in unc.items():
        if v <= -1.0:
            raise r.fail(f"[plant_uncertainty].{k}", f"relative deviation must be > -1, got {v:g}")
    return dict(plant_uncertainty=unc)


def _sensor(r: TableReader, data: dict[str, Any]) -> dict[str, Any]:
    """``[sensor]``: noise, quantization, delay, seed, injected NaN faults, fault path."""
    sen = _section(r, data, "sensor", ("noise_rms", "quantization", "delay", "seed", "nan_steps", "on_error"))
    noise = r.array(sen, "sensor", "noise_rms", (2,)) if "noise_rms" in sen else np.zeros(2)
    if np.any(noise < 0):
        raise r.fail("[sensor].noise_rms", "must be >= 0")
    nan_steps = sen.get("nan_steps", [])
    if not isinstance(nan_steps, list) or not all(isinstance(k, int) and not isinstance(k, bool) and
                                                  0 <= k < MAX_INDEX for k in nan_steps):
        raise r.fail("[sensor].nan_steps", f"must be a list of step indices in [0, 2^53), got {nan_steps!r:.80}")
    return dict(noise_rms=noise, quantization=r.number(sen, "sensor", "quantization", default=0.0, nonneg=True),
                delay=r.boolean(sen, "sensor", "delay", False), sensor_seed=r.integer(sen, "sensor", "seed", 0),
                nan_steps=tuple(nan_steps),
                hold_on_error=r.string(sen, "sensor", "on_error", "hold", ("hold", "zero")) == "hold")


def _actuator(r: TableReader, data: dict[str, Any]) -> dict[str, Any]:
    """``[actuator]``: plant-side input limits (0 = none)."""
    act = _section(r, data, "actuator", ("u_max",))
    if "u_max" in act:
        n = len(act["u_max"]) if isinstance(act["u_max"], list) and len(act["u_max"]) == 2 else 4
        act_max = r.array(act, "actuator", "u_max", (n,))  # nu entries: 4 (paper design) or 2 (force design)
    else:
        act_max = None
    if act_max is not None and np.any(act_max < 0):
        raise r.fail("[actuator].u_max", "must be >= 0 (0 = no limit)")
    return dict(act_max=act_max)


def _plant(r: TableReader, data: dict[str, Any]) -> dict[str, Any]:
    """``[plant]``: which plant the controller drives (``actuation``, default: the design's own)."""
    pl = _section(r, data, "plant", ("actuation",))
    return dict(plant_actuation=r.string(pl, "plant", "actuation", None, ("paper", "force"))
                if "actuation" in pl else None)


def _metrics(r: TableReader, data: dict[str, Any]) -> dict[str, Any]:
    """``[metrics]``: the settling bands of s and of the true error."""
    met = _section(r, data, "metrics", ("s_band", "true_band"))
    return dict(s_band=r.number(met, "metrics", "s_band", default=1e-6, positive=True),
                true_band_rel=r.number(met, "metrics", "true_band", default=0.02, positive=True))


def _paper(r: TableReader, data: dict[str, Any]) -> dict[str, Any]:
    """``[paper]``: what the paper reports, for the comparison table (optional)."""
    if "paper" not in data:
        return dict(paper=None)
    paper = _section(r, data, "paper", ("settling_time", "band"))
    if "settling_time" in paper and (not isinstance(paper["settling_time"], list)
                                     or len(paper["settling_time"]) != 4):
        raise r.fail("[paper].settling_time", "must be a list of 4 numbers or strings")
    if "band" in paper:
        r.array(paper, "paper", "band", (4, 2))
    return dict(paper=paper)


#: Built-in scenarios of the paper (DESIGN.md section 7), as scenario-file text.
BUILTIN = {
    "paper_case1": """\
# Paper case 1 (Section IV): dx = sin(2 pi t), dy = 1.5 sin(2.75 pi t), X(0) = Xhat(0) = [0.005, 0.015, 0, 0]
name = "paper_case1"
design = "paper_case1.toml"
header = "paper_case1.h"
step = "paper_case1_step.c"
duration = 1.0
x0 = [0.005, 0.015, 0.0, 0.0]

[reference]
amplitude = [1.0, 1.2]
frequency = [4.17, 5.11]

[[disturbance]]
kind = "sine"
amplitude = [1.0, 1.5]
frequency = [6.283185307179586, 8.63937979737193]

[paper]   # values the paper reports (its "errors" are the sliding variables s = X_r - Xhat)
settling_time = ["~ 0.1056", "~ 0.09", "~ 0.144", "~ 0"]
band = [[-5.618e-12, 5.619e-12], [-4.358e-12, 4.358e-12], [-4.657e-11, 5.656e-11], [-2.238e-12, 2.236e-12]]
""",
    "paper_case2": """\
# Paper case 2 (Section IV): dx = 20 sin(2 pi t), dy = 15 sin(2 pi t), X(0) = Xhat(0) = [0.05, 0.15, 0, 0], eps = 1e4
name = "paper_case2"
design = "paper_case2.toml"
header = "paper_case2.h"
step = "paper_case2_step.c"
duration = 1.0
x0 = [0.05, 0.15, 0.0, 0.0]

[reference]
amplitude = [1.0, 1.2]
frequency = [4.17, 5.11]

[[disturbance]]
kind = "sine"
amplitude = [20.0, 15.0]
frequency = [6.283185307179586, 6.283185307179586]

[paper]   # what the paper reports for the settling of s = X_r - Xhat
settling_time = ["< 0.17", "< 0.1", "< 0.151", "~ 0"]
""",
    "force_case1": """\
# Paper case 1 with the two-force law (DESIGN.md section 6.2) on the physical plant
name = "force_case1"
design = "force_case1.toml"
header = "force_case1.h"
step = "force_case1_step.c"
duration = 1.0
x0 = [0.005, 0.015, 0.0, 0.0]

[reference]
amplitude = [1.0, 1.2]
frequency = [4.17, 5.11]

[[disturbance]]
kind = "sine"
amplitude = [1.0, 1.5]
frequency = [6.283185307179586, 8.63937979737193]
""",
    "force_case2": """\
# Paper case 2 with the two-force law (DESIGN.md section 6.2) on the physical plant (h = 1e-6 as paper_case2)
name = "force_case2"
design = "force_case2.toml"
header = "force_case2.h"
step = "force_case2_step.c"
duration = 1.0
x0 = [0.05, 0.15, 0.0, 0.0]

[reference]
amplitude = [1.0, 1.2]
frequency = [4.17, 5.11]

[[disturbance]]
kind = "sine"
amplitude = [20.0, 15.0]
frequency = [6.283185307179586, 6.283185307179586]
""",
    "paper_case1_aug": """\
# Paper case 1 with the augmented disturbance observer (DESIGN.md section 4.1): d estimated as a state
name = "paper_case1_aug"
design = "paper_case1_aug.toml"
header = "paper_case1_aug.h"
step = "paper_case1_aug_step.c"
duration = 1.0
x0 = [0.005, 0.015, 0.0, 0.0]

[reference]
amplitude = [1.0, 1.2]
frequency = [4.17, 5.11]

[[disturbance]]
kind = "sine"
amplitude = [1.0, 1.5]
frequency = [6.283185307179586, 8.63937979737193]
""",
    "force_case1_aug": """\
# Paper case 1, two-force law (DESIGN.md section 6.2) with the augmented disturbance observer (section 4.1)
name = "force_case1_aug"
design = "force_case1_aug.toml"
header = "force_case1_aug.h"
step = "force_case1_aug_step.c"
duration = 1.0
x0 = [0.005, 0.015, 0.0, 0.0]

[reference]
amplitude = [1.0, 1.2]
frequency = [4.17, 5.11]

[[disturbance]]
kind = "sine"
amplitude = [1.0, 1.5]
frequency = [6.283185307179586, 8.63937979737193]
""",
}


def load_scenario(name_or_path: str) -> Scenario:
    """A built-in scenario by name (``paper_case1``, ``paper_case2``) or a scenario file.

    Raises
    ------
    DesignError
        Unknown name, unreadable file or invalid content.
    """
    if name_or_path in BUILTIN:
        return parse_scenario(BUILTIN[name_or_path], f"<built-in {name_or_path}>", base=gains_dir())
    p = Path(name_or_path)
    if not p.suffix == ".toml" and not p.exists():
        raise DesignError(f"{name_or_path}: neither a built-in scenario ({', '.join(BUILTIN)}) nor a file")
    _, text = read_toml_text(p, "scenario file")
    return parse_scenario(text, str(p), base=p.resolve().parent)


__all__ = ["paper_reference", "SineDisturbance", "CASE1_DISTURBANCE", "CASE1_X0", "discrete_rate",
           "reference_closed_loop", "SCENARIO_NAME_RE", "RATES", "DIST_KINDS", "UNCERTAIN", "DisturbanceTerm",
           "NoiseStream", "DisturbanceStream", "Scenario", "folder_name", "parse_scenario", "scenario_from_data", "BUILTIN",
           "load_scenario"]
