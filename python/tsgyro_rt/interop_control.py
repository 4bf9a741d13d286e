"""The controller, the plant and the error dynamics as python-control systems.

python-control (``pip install 'tsgyro-rt[control]'``) is imported when a function
here is called, not when this module is imported.

- :func:`controller_system`: the compiled C step as a discrete ``NonlinearIOSystem``
  (dt = h) whose state is the controller's (xhat, lhat);
- :func:`plant_system`: the nonlinear gyroscope integrated with RK4 over a period
  (:class:`tsgyro_rt.plant.Plant`, u held), as a discrete ``NonlinearIOSystem``;
- :func:`error_systems`: the per-rule continuous ``StateSpace`` models of the
  observer error and of the combined observer-DOB error.

Closing the loop with ``control.interconnect`` and simulating it with
``control.input_output_response`` reproduces ``tsgyro-rt sil`` (docs/interop.md):
at t_k the plant's output is X_k, the controller's u_k is computed from y_k = X_k[:2],
r_k, v_k and held over [t_k, t_k+1), exactly the SIL's order.
"""

from __future__ import annotations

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


def _controller(design: str | Path | Design | StepParams, precision: str, fast_pow: bool) -> Controller:
    """A scratch controller of a design file, a gains header, a loaded design or step constants."""
    if isinstance(design, StepParams):
        return Controller(design, precision=precision, fast_pow=fast_pow)
    if isinstance(design, Design):
        return Controller(from_synthesis(synthesize(design)), precision=precision, fast_pow=fast_pow)
    if isinstance(design, (str, Path)):
        path = Path(design)
        if path.suffix == ".h":
            return Controller.from_header(path, precision=precision, fast_pow=fast_pow)
        return Controller(from_synthesis(synthesize(load_design(path))), precision=precision, fast_pow=fast_pow)
    raise TsgError(f"controller_system: design must be a design file, a gains header (.h), a Design or "
                   f"StepParams, got {type(design).__name__}")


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
        ``xhat1..4 lhat1 lhat2``; outputs ``u1..u<nu>`` (the step's command u_k),
        ``xhat1..4``, ``lhat1 lhat2`` (the state at t_k, before the step, as in the SIL
        traces) and ``status`` (the step's status bits). On an error status u is zero
        and the state does not change, as in C.

    Raises
    ------
    TsgError
        python-control missing, or a design that cannot be loaded or synthesized.
    """
    ct = _control()
    ctl = _controller(design, precision, fast_pow)
    core = ctl.binding
    ffi, lib, inst = core.ffi, core.lib, core.instance
    nx, ny = len(CONTROLLER_STATES) - 2, 2
    nu = int(np.size(ctl.params.u_max))  # the design's number of inputs
    y_c = ffi.new("tsg_real_t[]", ny)
    r_c = ffi.new("tsg_real_t[]", nx)
    v_c = ffi.new("tsg_real_t[]", nx)
    u_c = ffi.new("tsg_real_t[]", max(nu, int(lib.TSG_NU)))

    def step(x: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
        """One C step from state x and input w: (u, state after the step, status)."""
        for j in range(nx):
            inst.xhat[j] = float(x[j])
        for j in range(ny):
            inst.lhat[j] = float(x[nx + j])
            y_c[j] = float(w[j])
        for j in range(nx):
            r_c[j] = float(w[ny + j])
            v_c[j] = float(w[ny + nx + j])
        st = int(lib.tsg_step(inst, y_c, r_c, v_c, u_c))
        u = np.array([u_c[j] for j in range(nu)], dtype=float)
        after = np.array([inst.xhat[j] for j in range(nx)] + [inst.lhat[j] for j in range(ny)], dtype=float)
        return u, after, st

    def update(t: float, x: np.ndarray, w: np.ndarray, params: Any) -> np.ndarray:
        return step(x, w)[1]

    def output(t: float, x: np.ndarray, w: np.ndarray, params: Any) -> np.ndarray:
        u, _, st = step(x, w)
        return np.concatenate([u, np.asarray(x, dtype=float), [float(st)]])

    outputs = [f"u{j + 1}" for j in range(nu)] + list(CONTROLLER_STATES) + ["status"]
    return ct.NonlinearIOSystem(update, output, inputs=list(CONTROLLER_INPUTS), outputs=outputs,
                                states=list(CONTROLLER_STATES), dt=float(ctl.params.h), name=name)


def plant_system(coefficients: Coefficients | Design | str | Path, disturbance: Callable[[float], Any] | None = None,
                 substeps: int = 4, *, h: float | None = None, name: str = "plant") -> Any:
    """The RK4-discretized nonlinear plant as a discrete python-control system.

    One update is :meth:`tsgyro_rt.plant.Plant.advance` over [t_k, t_k + h]: ``substeps``
    RK4 steps with u held (ZOH), the disturbance evaluated at the RK4 stage times
    t_k + i dt, t_k + (i + 1/2) dt, t_k + (i + 1) dt, dt = h / substeps, as in the SIL.

    Parameters
    ----------
    coefficients : Coefficients, Design, str or Path
        The plant's coefficients, or a design (file) whose plant and h are taken.
    disturbance : callable, optional
        ``disturbance(t) -> [dx, dy]`` on the force rows (default none). For a scenario
        ``sc``: ``lambda t: sc.disturbance(np.array([t]))[0]``.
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
        python-control missing, no h, h not > 0, or substeps < 1.
    """
    ct = _control()
    source = load_design(coefficients) if isinstance(coefficients, (str, Path)) else coefficients
    if isinstance(source, Design):
        h = source.h if h is None else h
        coef = coefficients_of(source.plant)
    elif isinstance(source, Coefficients):
        coef = source
    else:
        raise TsgError(f"plant_system: expected Coefficients or a design, got {type(source).__name__}")
    if h is None or not (isinstance(h, (int, float)) and np.isfinite(h) and h > 0):
        raise TsgError(f"plant_system: h must be a sample period > 0 (give h=... with Coefficients), got {h}")
    if not (isinstance(substeps, int) and substeps >= 1):
        raise TsgError(f"plant_system: substeps must be an integer >= 1, got {substeps}")
    plant = Plant(coef, substeps)
    period = float(h)
    zero = np.zeros(2)

    def dist(t: float) -> np.ndarray:
        return zero if disturbance is None else np.asarray(disturbance(t), dtype=float)

    def update(t: float, x: np.ndarray, u: np.ndarray, params: Any) -> np.ndarray:
        return plant.advance(np.asarray(x, dtype=float), np.asarray(u, dtype=float), float(t), period, dist)

    def output(t: float, x: np.ndarray, u: np.ndarray, params: Any) -> np.ndarray:
        return np.array(x, dtype=float)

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
        python-control missing.
    """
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
           "ErrorSystems", "error_systems"]
