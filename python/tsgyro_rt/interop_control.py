"""The controller, the plant and the error dynamics as python-control systems.

python-control (``pip install 'tsgyro-rt[control]'``) is imported when a function
here is called, not when this module is imported.

- :func:`controller_system`: the compiled C step as a discrete ``NonlinearIOSystem``
  (dt = h) whose state is the controller's (xhat, lhat);
- :func:`plant_system`: the nonlinear gyroscope integrated with RK4 over a period
  (:class:`tsgyro_rt.plant.Plant`, u held), as a discrete ``NonlinearIOSystem``;
- :func:`sil_disturbance`: a scenario's disturbance as the SIL applies it (its noise
  terms drawn on the SIL's half-substep grid from the SIL's own random streams);
- :func:`error_systems`: the per-rule continuous ``StateSpace`` models of the
  observer error and of the combined observer-DOB error.

Closing the loop with ``control.interconnect`` and simulating it with
``control.input_output_response`` reproduces ``tsgyro-rt sil`` (docs/interop.md):
at t_k the plant's output is X_k, the controller's u_k is computed from y_k = X_k[:2],
r_k, v_k and held over [t_k, t_k+1), exactly the SIL's order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .controller import Controller
from .design import Design, load_design
from .errors import TsgError
from .model import C, E, Coefficients, error_dob_matrix
from .model import coefficients as coefficients_of
from .params import StepParams, from_synthesis
from .plant import Plant
from .scenario import Scenario
from .synth import SynthesisResult, synthesize

#: Input names of the controller system, in order.
CONTROLLER_INPUTS = ("y1", "y2", "r1", "r2", "r3", "r4", "v1", "v2", "v3", "v4")
#: State names of the controller system: the estimate and the disturbance estimate.
CONTROLLER_STATES = ("xhat1", "xhat2", "xhat3", "xhat4", "lhat1", "lhat2")
#: State (and output) names of the plant system.
PLANT_STATES = ("x1", "x2", "x3", "x4")


def _control() -> Any:
    """The python-control package, or a TsgError saying how to install it."""
    try:
        import control
    except ImportError:
        raise TsgError("python-control is not installed: pip install 'tsgyro-rt[control]' "
                       "(or pip install control)") from None
    return control


def _check_build_args(where: str, precision: Any, fast_pow: Any, name: Any) -> None:
    """TsgError naming the argument for a precision, fast_pow or name of the wrong type or value."""
    if not (isinstance(precision, str) and precision in ("double", "float")):
        raise TsgError(f"{where}: precision must be \"double\" or \"float\", got {precision!r}")
    if not isinstance(fast_pow, (bool, np.bool_)):
        raise TsgError(f"{where}: fast_pow must be True or False, got {type(fast_pow).__name__} {fast_pow!r}")
    _check_name(where, name)


def _check_name(where: str, name: Any) -> None:
    if not (isinstance(name, str) and name.strip()):
        raise TsgError(f"{where}: name must be a non-empty string, got {type(name).__name__} {name!r}")


def _vector(where: str, what: str, a: Any, n: int) -> np.ndarray:
    """``a`` as n float64 values, or a TsgError naming ``what`` (a state or input vector of a system)."""
    try:
        v = np.asarray(a, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise TsgError(f"{where}: {what} must be {n} real numbers, got {type(a).__name__}") from None
    if v.shape != (n,):
        raise TsgError(f"{where}: {what} must be {n} real numbers, got {v.size}")
    return v


def _controller(design: str | Path | Design | StepParams, precision: str, fast_pow: bool) -> Controller:
    """A scratch controller of a design file, a gains header, a loaded design or step constants."""
    fp = bool(fast_pow)
    if isinstance(design, StepParams):
        return Controller(design, precision=precision, fast_pow=fp)
    if isinstance(design, Design):
        return Controller(from_synthesis(synthesize(design)), precision=precision, fast_pow=fp)
    if isinstance(design, (str, Path)) and str(design).strip():
        path = Path(design)
        if path.suffix == ".h":
            return Controller.from_header(path, precision=precision, fast_pow=fp)
        return Controller(from_synthesis(synthesize(load_design(path))), precision=precision, fast_pow=fp)
    raise TsgError(f"controller_system: design must be a design file, a gains header (.h), a Design or "
                   f"StepParams, got {type(design).__name__} {design!r:.60}")


def controller_system(design: str | Path | Design | StepParams, precision: str = "double", fast_pow: bool = False,
                      name: str = "controller") -> Any:
    """The compiled C control step as a discrete python-control system.

    The system runs the C step itself (the install-time build of the core, or the
    core compiled with the header when ``design`` is a ``.h`` file), not the numpy
    reference: the step's whole state is ``xhat`` and ``lhat`` in ``tsg_instance_t``
    (the rest of the instance is derived from the constants by ``tsg_init`` and never
    changes), so a scratch instance whose xhat and lhat are written from the state
    vector before every call makes each call a pure function of (state, input). The
    update and output functions may therefore be called any number of times within a
    sample (``interconnect`` iterates the output functions to resolve the direct
    feedthrough from y to u).

    Parameters
    ----------
    design : str, Path, Design or StepParams
        A design file (synthesized now), a gains header (``tsgyro-rt synth --header``,
        compiled with the core: what firmware runs), a loaded :class:`Design`, or step
        constants.
    precision : {"double", "float"}
        The build of the core. In float, state and outputs are float values held in
        float64 (exactly).
    fast_pow : bool
        The build with ``-DTSG_FAST_POW``.
    name : str
        The system's name (for ``interconnect``).

    Returns
    -------
    control.NonlinearIOSystem
        Discrete, ``dt = h``. Inputs ``y1 y2 r1..r4 v1..v4`` (the measured positions,
        the reference X_r(t_k) and its rate, as for ``tsg_step``); states
        ``xhat1..4 lhat1 lhat2``; outputs ``u1..u<nu>`` (the step's command u_k: nu = 4
        in paper mode, 2 for a force design, whose u1, u2 are the forces on the plant's
        velocity rows, :func:`plant_system`'s u3, u4), ``xhat1..4``, ``lhat1 lhat2`` (the
        state at t_k, before the step, as in the SIL traces) and ``status`` (the step's
        status bits). On an error status u is zero and the state does not change, as in
        C. The system holds the controller, its parameters and module (the C instance
        points to them) for as long as it lives.

    Raises
    ------
    TsgError
        python-control missing, a design that cannot be loaded or synthesized, or an
        argument of the wrong type or value (named); a state or input vector of the
        wrong length when the system is evaluated.
    """
    _check_build_args("controller_system", precision, fast_pow, name)
    ct = _control()
    ctl = _controller(design, precision, fast_pow)
    core = ctl.binding
    ffi, lib = core.ffi, core.lib
    nx, ny = len(CONTROLLER_STATES) - 2, 2
    nu = ctl.nu  # the inputs the step writes: 4 (paper mode), 2 (the forces of a force design)
    y_c = ffi.new("tsg_real_t[]", ny)
    r_c = ffi.new("tsg_real_t[]", nx)
    v_c = ffi.new("tsg_real_t[]", nx)
    u_c = ffi.new("tsg_real_t[]", max(nu, int(lib.TSG_NU)))
    # everything the C side points to: the instance's parameters (inst->params), owned by the controller,
    # and the module; the closures below hold them through this tuple, not through the instance alone
    keep = (ctl, core, y_c, r_c, v_c, u_c)

    def step(x: Any, w: Any) -> tuple[np.ndarray, np.ndarray, int]:
        """One C step from state x and input w: (u, state after the step, status)."""
        xs = _vector(name, "the state (xhat1..4, lhat1, lhat2)", x, nx + ny)
        ws = _vector(name, "the input (y1 y2 r1..r4 v1..v4)", w, len(CONTROLLER_INPUTS))
        c_inst, c_y, c_r, c_v, c_u = keep[1].instance, keep[2], keep[3], keep[4], keep[5]
        for j in range(nx):
            c_inst.xhat[j] = float(xs[j])
        for j in range(ny):
            c_inst.lhat[j] = float(xs[nx + j])
            c_y[j] = float(ws[j])
        for j in range(nx):
            c_r[j] = float(ws[ny + j])
            c_v[j] = float(ws[ny + nx + j])
        st = int(lib.tsg_step(c_inst, c_y, c_r, c_v, c_u))
        u = np.array([c_u[j] for j in range(nu)], dtype=float)
        after = np.array([c_inst.xhat[j] for j in range(nx)] + [c_inst.lhat[j] for j in range(ny)], dtype=float)
        return u, after, st

    def update(t: float, x: np.ndarray, w: np.ndarray, params: Any) -> np.ndarray:
        return step(x, w)[1]

    def output(t: float, x: np.ndarray, w: np.ndarray, params: Any) -> np.ndarray:
        u, _, st = step(x, w)
        return np.concatenate([u, np.asarray(x, dtype=float).reshape(-1), [float(st)]])

    outputs = [f"u{j + 1}" for j in range(nu)] + list(CONTROLLER_STATES) + ["status"]
    return ct.NonlinearIOSystem(update, output, inputs=list(CONTROLLER_INPUTS), outputs=outputs,
                                states=list(CONTROLLER_STATES), dt=float(ctl.params.h), name=name)


class _SilDisturbance:
    """A scenario's disturbance on the SIL's grid (:func:`sil_disturbance`): a pure function of t."""

    def __init__(self, sc: Scenario, h: float, substeps: int) -> None:
        from .controller import core_module
        from .sil import SEED_MASK

        core = core_module("double")
        self._ffi, self._lib = core.ffi, core.lib
        self._dt = float(h) / (2 * int(substeps))  # the grid of the RK4 stage times
        self._det = tuple(t for t in sc.disturbances if t.kind != "noise")
        self._noise = []  # per noise term: [rms, a, b, generator, values so far (2, m)]
        for term in (t for t in sc.disturbances if t.kind == "noise"):
            g = self._ffi.new("tsg_rng_t *")
            self._lib.tsg_rng_seed(g, term.seed & SEED_MASK, self._lib.TSG_RNG_DISTURBANCE)
            a = math.exp(-term.bandwidth * self._dt)
            self._noise.append([np.asarray(term.rms, dtype=float), a, math.sqrt(1.0 - a * a), g, np.zeros((2, 0))])

    def _values(self, term: list[Any], j: int) -> np.ndarray:
        """z at grid point j of a noise term (its process drawn up to there, as the C loop draws it)."""
        from scipy.signal import lfilter

        rms, a, b, g, z = term
        if j >= z.shape[1]:
            count = max(j + 1 - z.shape[1], 4096)
            buf = self._ffi.new("double[]", 2 * count)
            self._lib.tsg_rng_normals(g, count, buf)  # count pairs (x, y): two normals per grid point
            w = np.frombuffer(self._ffi.buffer(buf), dtype=np.float64).reshape(count, 2).T.copy()
            if z.shape[1] == 0:  # z_0 standard normal (stationary start), then z_m = a z_(m-1) + b w_m
                first, w, zi = w[:, :1], w[:, 1:], a * w[:, :1]
            else:
                first, zi = w[:, :0], a * z[:, -1:]
            rest = lfilter([b], [1.0, -a], w, axis=1, zi=zi)[0] if w.shape[1] else w
            term[4] = z = np.hstack([z, first, rest])
        return z[:, j]

    def __call__(self, t: float) -> np.ndarray:
        if isinstance(t, bool) or not isinstance(t, (int, float, np.integer, np.floating)) or not np.isfinite(t):
            raise TsgError(f"sil_disturbance: t must be a finite real time (model time), got {t!r}")
        tt = np.array([float(t)])
        out = np.zeros((1, 2))
        for term in self._det:
            out += term.sample(tt)
        d = out[0]
        if self._noise:
            x = float(t) / self._dt
            j = int(round(x))
            if not (j >= 0 and abs(x - j) <= 1e-6 * max(1.0, x)):
                raise TsgError(f"sil_disturbance: t = {t!r} is not a point of the SIL's grid (multiples of "
                               f"h / (2 substeps) = {self._dt!r}), where its noise terms are defined")
            for term in self._noise:
                d = d + term[0] * self._values(term, j)
        return d


def sil_disturbance(sc: Scenario, h: float, substeps: int) -> Callable[[float], np.ndarray]:
    """A scenario's disturbance ``d(t) -> [dx, dy]`` as the SIL applies it, for :func:`plant_system`.

    Its sine and step terms are evaluated at t. Its noise terms are the SIL's own
    processes: drawn on the SIL's grid of the RK4 stage times, t_j = j h / (2 substeps),
    from the SIL's random streams (the C generator, seeded from each term's seed as
    ``tsgyro-rt sil`` seeds it), so that a python-control loop with this plant matches
    the SIL with noise as it does without. The function is pure (a value is drawn once
    and kept): it may be called any number of times, at any grid point, in any order.

    Parameters
    ----------
    sc : Scenario
    h : float
        The sample period of the run (``sil.prepare(sc).h``).
    substeps : int
        RK4 steps per period (``sil.prepare(sc).substeps``).

    Returns
    -------
    callable
        ``d(t)``, shape (2,). With a noise term, a t that is not a grid point is a TsgError.

    Raises
    ------
    TsgError
        h not a number > 0 or substeps not an integer >= 1.
    """
    if not isinstance(sc, Scenario):
        raise TsgError(f"sil_disturbance: sc must be a Scenario, got {type(sc).__name__}")
    if isinstance(h, (bool, np.bool_)) or not isinstance(h, (int, float, np.integer, np.floating)) \
            or not (np.isfinite(h) and h > 0):
        raise TsgError(f"sil_disturbance: h must be a sample period > 0, got {h!r}")
    if isinstance(substeps, (bool, np.bool_)) or not (isinstance(substeps, (int, np.integer)) and substeps >= 1):
        raise TsgError(f"sil_disturbance: substeps must be an integer >= 1, got {substeps!r}")
    return _SilDisturbance(sc, float(h), int(substeps))


def plant_system(coefficients: Coefficients | Design | str | Path,
                 disturbance: Callable[[float], Any] | Scenario | None = None,
                 substeps: int = 4, *, h: float | None = None, name: str = "plant") -> Any:
    """The RK4-discretized nonlinear plant as a discrete python-control system.

    One update is :meth:`tsgyro_rt.plant.Plant.advance` over [t_k, t_k + h]: ``substeps``
    RK4 steps with u held (ZOH), the disturbance evaluated at the RK4 stage times
    t_k + i dt, t_k + (i + 1/2) dt, t_k + (i + 1) dt, dt = h / substeps, as in the SIL.

    Parameters
    ----------
    coefficients : Coefficients, Design, str or Path
        The plant's coefficients, or a design (file) whose plant and h are taken.
    disturbance : callable or Scenario, optional
        ``disturbance(t) -> [dx, dy]`` on the force rows (default none), or a scenario
        ``sc``, whose disturbance is then :func:`sil_disturbance` ``(sc, h, substeps)``:
        the SIL's, its noise terms included. (``sc.disturbance(np.array([t]))`` is not
        it: :meth:`~tsgyro_rt.scenario.Scenario.disturbance` takes a whole grid, and
        refuses a single time when the scenario has a noise term.)
    substeps : int
        RK4 steps per period (>= 1).
    h : float, optional
        Sample period; required with Coefficients, by default the design's h otherwise.
    name : str
        The system's name (for ``interconnect``).

    Returns
    -------
    control.NonlinearIOSystem
        Discrete, ``dt = h``. Inputs ``u1..u4`` (B = I4: u1, u2 on the position rows,
        u3, u4 the forces); states and outputs ``x1..x4`` = X_k (no feedthrough).

    Raises
    ------
    TsgError
        python-control missing, no h, h not a number > 0, substeps not an integer >= 1,
        a disturbance that is not callable, a name that is not a string (each named); a
        state, input or disturbance value of the wrong length when the system is evaluated.
    """
    _check_name("plant_system", name)
    if disturbance is not None and not callable(disturbance) and not isinstance(disturbance, Scenario):
        raise TsgError(f"plant_system: disturbance must be a function of t returning [dx, dy], a Scenario (or "
                       f"None), got {type(disturbance).__name__}")
    if isinstance(h, (bool, np.bool_)) or not (h is None or isinstance(h, (int, float, np.integer, np.floating))):
        raise TsgError(f"plant_system: h must be a sample period > 0 (a number), got {type(h).__name__} {h!r}")
    if isinstance(substeps, (bool, np.bool_)) or not (isinstance(substeps, (int, np.integer)) and substeps >= 1):
        raise TsgError(f"plant_system: substeps must be an integer >= 1, got {type(substeps).__name__} {substeps!r}")
    ct = _control()
    if isinstance(coefficients, (str, Path)) and str(coefficients).strip():
        source: Any = load_design(coefficients)
    else:
        source = coefficients
    if isinstance(source, Design):
        h = source.h if h is None else h
        coef = coefficients_of(source.plant)
    elif isinstance(source, Coefficients):
        coef = source
    else:
        raise TsgError(f"plant_system: coefficients must be Coefficients, a Design or a design file, got "
                       f"{type(source).__name__}")
    if h is None or not (np.isfinite(h) and h > 0):
        raise TsgError(f"plant_system: h must be a sample period > 0 (give h=... with Coefficients), got {h}")
    plant = Plant(coef, int(substeps))
    period = float(h)
    if isinstance(disturbance, Scenario):
        disturbance = sil_disturbance(disturbance, period, int(substeps))
    zero = np.zeros(2)

    def dist(t: float) -> np.ndarray:
        if disturbance is None:
            return zero
        return _vector(name, f"disturbance({t!r}) (dx, dy)", disturbance(t), 2)

    def update(t: float, x: np.ndarray, u: np.ndarray, params: Any) -> np.ndarray:
        return plant.advance(_vector(name, "the state (x1..x4)", x, 4), _vector(name, "the input (u1..u4)", u, 4),
                             float(t), period, dist)

    def output(t: float, x: np.ndarray, u: np.ndarray, params: Any) -> np.ndarray:
        return _vector(name, "the state (x1..x4)", x, 4).copy()

    return ct.NonlinearIOSystem(update, output, inputs=[f"u{j + 1}" for j in range(4)], outputs=list(PLANT_STATES),
                                states=list(PLANT_STATES), dt=period, name=name)


@dataclass(frozen=True)
class ErrorSystems:
    """The continuous error dynamics of a synthesis result, one model per T-S rule.

    Attributes
    ----------
    observer : tuple of control.StateSpace
        Per rule i, ``e' = (A_i - L_i C) e + E d`` with e = x - xhat: A = A_i - L_i C,
        B = E = [0; I2] (the disturbance [dx, dy] on the force rows), C = I4 (outputs
        the error e1..e4), D = 0. States e1..e4, inputs dx dy.
    dob : tuple of control.StateSpace
        Per rule i, the observer with the disturbance observer (DESIGN.md section 4),
        states [e; lhat]: A = [[A_i - L_i C, -E], [(delta eps / T) C, -(zeta / T) I2]]
        (:func:`tsgyro_rt.model.error_dob_matrix`), B = [E; 0], outputs e1..e4 and the
        disturbance estimation error d - lhat: C = [[I4, 0], [0, -I2]],
        D = [[0], [I2]]. Its DC gain from d to d - lhat is the fraction of a constant
        disturbance left unestimated (the report's DOB DC residual is its 2-norm). With the
        augmented DOB (DESIGN.md section 4.1) lhat is dhat and A = [[A_i - L_i C, -E], [M_i C, 0]]
        (the same system in the coordinates [e; dhat]); its DC gain to d - dhat is 0.
    """

    observer: tuple[Any, ...]
    dob: tuple[Any, ...]


def error_systems(result: SynthesisResult) -> ErrorSystems:
    """The per-rule observer and observer-DOB error models of a synthesis (see :class:`ErrorSystems`).

    Parameters
    ----------
    result : SynthesisResult
        From :func:`tsgyro_rt.synth.synthesize`.

    Returns
    -------
    ErrorSystems

    Raises
    ------
    TsgError
        python-control missing, or ``result`` not a SynthesisResult.
    """
    if not isinstance(result, SynthesisResult):
        hint = " (synthesize it first: tsgyro_rt.synth.synthesize(design))" if isinstance(result, Design) else ""
        raise TsgError(f"error_systems: result must be a SynthesisResult, got {type(result).__name__}{hint}")
    ct = _control()
    d = result.design.dob
    e_names = ["e1", "e2", "e3", "e4"]
    observer, dob = [], []
    for i in range(result.A.shape[0]):
        A, L = result.A[i], result.L[i]
        observer.append(ct.ss(A - L @ C, E, np.eye(4), np.zeros((4, 2)), inputs=["dx", "dy"], outputs=e_names,
                              states=e_names, name=f"observer_error_rule{i + 1}"))
        if result.M is not None:  # augmented DOB (DESIGN.md section 4.1): dhat' = M_i C e
            Ad = np.block([[A - L @ C, -E], [result.M[i] @ C, np.zeros((2, 2))]])
        else:
            Ad = error_dob_matrix(A, L, d.T, d.zeta, d.delta, d.eps)
        Bd = np.vstack([E, np.zeros((2, 2))])
        Cd = np.block([[np.eye(4), np.zeros((4, 2))], [np.zeros((2, 4)), -np.eye(2)]])
        Dd = np.vstack([np.zeros((4, 2)), np.eye(2)])
        dob.append(ct.ss(Ad, Bd, Cd, Dd, inputs=["dx", "dy"], outputs=e_names + ["ed1", "ed2"],
                         states=e_names + ["lhat1", "lhat2"], name=f"dob_error_rule{i + 1}"))
    return ErrorSystems(observer=tuple(observer), dob=tuple(dob))


__all__ = ["CONTROLLER_INPUTS", "CONTROLLER_STATES", "PLANT_STATES", "controller_system", "plant_system",
           "sil_disturbance",
           "ErrorSystems", "error_systems"]
