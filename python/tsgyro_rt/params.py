"""The constants of the discrete step (DESIGN.md section 6), as the C core sees them.

:class:`StepParams` mirrors ``tsg_params_t`` of ``csrc/tsg_ctrl.h`` field by
field. It is what the header export writes, what the cffi binding fills in, and
what the numpy reference step reads, so that all three use the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .design import Design, dob_coefficients  # dob_coefficients: re-exported here, where it always was

if TYPE_CHECKING:  # a type only: params (layer 1) does not import synth (layer 2)
    from .synth import SynthesisResult

#: Field order of the real fields of tsg_params_t that both actuation modes use (then MODE_FIELDS).
FIELDS = ("A", "L", "inv_xmax2", "inv_ymax2", "eta", "chi", "alpha", "beta", "ad", "bd", "h", "u_max")
#: ``tsg_params_t.actuation`` of the paper's four-input law (B = I4; the zero of the field).
ACTUATION_PAPER = 0
#: ``tsg_params_t.actuation`` of the two-force law (B = [0; I2], DESIGN.md section 6.2).
ACTUATION_FORCE = 1
#: Design-file spelling of each actuation mode.
ACTUATION_NAMES = {ACTUATION_PAPER: "paper", ACTUATION_FORCE: "force"}
#: Number of control inputs of each actuation mode.
ACTUATION_NU = {ACTUATION_PAPER: 4, ACTUATION_FORCE: 2}
#: Entries of eta, chi, alpha, beta and u_max unused in force mode (they must be 0).
FORCE_UNUSED = ("eta", "chi", "alpha", "beta", "u_max")

#: Fields of tsg_params_t after FIELDS that select the actuation mode (zero: the paper mode);
#: ``actuation`` is an integer (``uint32_t``), ``lam`` reals.
MODE_FIELDS = ("actuation", "lam")
#: ``tsg_params_t.dob_method`` of the paper's DOB filter lhat = delta eps / (T s + zeta) ey (the zero of the field).
DOB_PAPER = 0
#: ``tsg_params_t.dob_method`` of the augmented observer: d estimated as a state, dhat+ = dhat + h M(w) ey.
DOB_AUGMENTED = 1
#: Design-file spelling of each DOB method (``[dob] method``).
DOB_NAMES = {DOB_PAPER: "paper", DOB_AUGMENTED: "augmented"}
#: Fields of tsg_params_t after MODE_FIELDS that select the DOB method (zero: the paper's DOB);
#: ``dob_method`` is an integer (``uint32_t``), ``M`` reals (4 rules x 2 x 2).
DOB_FIELDS = ("dob_method", "M")
#: Shape of each field of tsg_params_t (``()`` for a scalar).
SHAPES: dict[str, tuple[int, ...]] = {
    "A": (4, 4, 4), "L": (4, 4, 2), "inv_xmax2": (), "inv_ymax2": (), "eta": (4,), "chi": (4,), "alpha": (4,),
    "beta": (4,), "ad": (), "bd": (), "h": (), "u_max": (4,), "actuation": (), "lam": (2,), "dob_method": (),
    "M": (4, 2, 2)}


def real_array(value: object, what: str, shape: tuple[int, ...] | None = None, finite: bool = False) -> np.ndarray:
    """``value`` as a float64 array after checking its type, shape and (optionally) finiteness.

    Parameters
    ----------
    value : object
        A number, a sequence of numbers or an array of real numbers (booleans, strings,
        complex and object arrays are refused, so that ``"12"`` is not read as [1, 2]).
    what : str
        Name of the field or argument, for the message.
    shape : tuple of int, optional
        Required shape; a scalar field has shape ``()``.
    finite : bool
        Refuse NaN and Inf entries.

    Returns
    -------
    ndarray
        A float64 copy.

    Raises
    ------
    TsgError
        Naming ``what`` and what is wrong with it.
    """
    from .errors import TsgError

    if isinstance(value, (str, bytes, bytearray, memoryview)):
        raise TsgError(f"{what}: expected real numbers, got {type(value).__name__} {value!r:.40}")
    try:
        a = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nested lists
        raise TsgError(f"{what}: expected an array of real numbers ({exc})") from None
    if a.dtype.kind not in "fiu":
        raise TsgError(f"{what}: expected real numbers, got an array of dtype {a.dtype}")
    if shape is not None and a.shape != shape:
        want = "a scalar" if shape == () else f"shape {shape}"
        raise TsgError(f"{what}: expected {want}, got shape {a.shape}")
    out = a.astype(np.float64)
    if finite and not np.all(np.isfinite(out)):
        raise TsgError(f"{what}: must be finite" if out.ndim == 0 else f"{what}: every entry must be finite")
    return out


def real_vector(x: object, what: str, n: int) -> np.ndarray:
    """A step input as a vector of n real numbers (:func:`real_array` with shape ``(n,)``).

    Float arrays of that shape pass as they are (the hot path of a step called from Python).

    Raises
    ------
    TsgError
        If ``x`` is not n real numbers (``"12"``, a list of 3, complex values ...).
    """
    from .errors import TsgError

    if isinstance(x, np.ndarray) and x.shape == (n,) and x.dtype.kind == "f":
        return x
    a = real_array(x, what)
    if a.shape != (n,):
        raise TsgError(f"{what}: expected {n} numbers (shape ({n},)), got shape {a.shape}")
    return a


def check_params(params: "StepParams") -> None:
    """Check that every field of step constants has the shape of ``tsg_params_t`` and is finite and real.

    Parameters
    ----------
    params : StepParams

    Raises
    ------
    TsgError
        Naming the first field that does not fit (``StepParams.A: expected shape (4, 4, 4), got (8, 4, 4)``).
    """
    from .errors import TsgError

    if not isinstance(params, StepParams):
        raise TsgError(f"expected StepParams, got {type(params).__name__}")
    for name in FIELDS:
        real_array(getattr(params, name), f"StepParams.{name}", SHAPES[name], finite=True)
    act = params.actuation
    if isinstance(act, bool) or not isinstance(act, (int, np.integer)) or int(act) not in ACTUATION_NU:
        raise TsgError(f"StepParams.actuation: expected {ACTUATION_PAPER} (paper) or {ACTUATION_FORCE} (force), "
                       f"got {act!r}")
    lam = real_array(params.lam, "StepParams.lam", (2,), finite=True)
    if int(act) == ACTUATION_PAPER:
        if np.any(lam != 0.0):
            raise TsgError("StepParams.lam: must be [0, 0] in paper mode (lambda belongs to force mode)")
    else:
        if not np.all(lam > 0.0):
            raise TsgError(f"StepParams.lam: every entry must be > 0 in force mode, got {lam.tolist()}")
        for name in FORCE_UNUSED:
            tail = np.asarray(getattr(params, name), dtype=float)[2:]
            if np.any(tail != 0.0):
                raise TsgError(f"StepParams.{name}: entries 3 and 4 must be 0 in force mode (only x and y are "
                               f"used), got {tail.tolist()}")
    dm = params.dob_method
    if isinstance(dm, bool) or not isinstance(dm, (int, np.integer)) or int(dm) not in DOB_NAMES:
        raise TsgError(f"StepParams.dob_method: expected {DOB_PAPER} (paper) or {DOB_AUGMENTED} (augmented), "
                       f"got {dm!r}")
    M = real_array(params.M, "StepParams.M", (4, 2, 2), finite=True)
    if int(dm) == DOB_PAPER and np.any(M != 0.0):
        raise TsgError("StepParams.M: must be 0 with the paper's DOB (dob_method 0); M belongs to the augmented "
                       "observer (dob_method 1)")


def input_count(params: "StepParams") -> int:
    """Number of control inputs of the step: 4 in paper mode, 2 (the forces) in force mode.

    Parameters
    ----------
    params : StepParams

    Returns
    -------
    int
    """
    return 2 if int(params.actuation) == ACTUATION_FORCE else 4


def plant_input(params: "StepParams", u: np.ndarray) -> np.ndarray:
    """The 4-vector the plant model adds to its rows for a step output ``u``.

    Paper mode: ``u`` itself (B = I4). Force mode: ``[0, 0, u1, u2]`` (B = [0; I2]).

    Parameters
    ----------
    params : StepParams
    u : ndarray, shape (nu,)

    Returns
    -------
    ndarray, shape (4,)
    """
    if int(params.actuation) == ACTUATION_FORCE:
        return np.array([0.0, 0.0, float(u[0]), float(u[1])])
    return np.asarray(u, dtype=float)


@dataclass(frozen=True)
class StepParams:
    """Constants of one controller design, in the layout of ``tsg_params_t``.

    Attributes
    ----------
    A : ndarray, shape (4, 4, 4)
    L : ndarray, shape (4, 4, 2)
        Observer gains, standard sign.
    inv_xmax2, inv_ymax2 : float
        ``1/xmax^2``, ``1/ymax^2``.
    eta, chi, alpha, beta : ndarray, shape (4,)
    ad, bd : float
        Exact ZOH coefficients of the DOB filter.
    h : float
        Sample period, model time.
    u_max : ndarray, shape (4,)
        Per-input limit, 0 = none.
    actuation : int
        ``ACTUATION_PAPER`` (0, the default: four inputs, B = I4) or ``ACTUATION_FORCE``
        (1: two forces, B = [0; I2], DESIGN.md section 6.2). In force mode entries 0, 1 of
        eta, chi, alpha, beta and u_max are the x and y axes and entries 2, 3 are 0.
    lam : ndarray, shape (2,)
        Lambda = diag(lam) of the force-mode sliding variable; [0, 0] in paper mode
        (``lambda`` is a Python keyword).
    dob_method : int
        ``DOB_PAPER`` (0, the default: the filter of ad, bd) or ``DOB_AUGMENTED`` (1: the
        disturbance is a state of the observer, ``dhat+ = dhat + h sum_i w_i M_i ey``; ad and
        bd are not used and exported as 1 and 0; DESIGN.md section 4.1).
    M : ndarray, shape (4, 2, 2)
        Disturbance gains M_i of the augmented observer per rule; 0 with the paper's DOB.
    """

    A: np.ndarray
    L: np.ndarray
    inv_xmax2: float
    inv_ymax2: float
    eta: np.ndarray
    chi: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    ad: float
    bd: float
    h: float
    u_max: np.ndarray
    actuation: int = ACTUATION_PAPER
    lam: np.ndarray = field(default_factory=lambda: np.zeros(2))
    dob_method: int = DOB_PAPER
    M: np.ndarray = field(default_factory=lambda: np.zeros((4, 2, 2)))

    def with_(self, **changes: object) -> "StepParams":
        """Copy with some fields replaced (e.g. ``bd=0.0`` to switch the DOB off)."""
        from dataclasses import replace

        return replace(self, **changes)  # type: ignore[arg-type]

    def without_dob(self) -> "StepParams":
        """Copy with the disturbance observer switched off: the paper DOB's gain ``bd`` and
        the augmented DOB's ``M`` zero, so that the estimate stays at its initial 0."""
        return self.with_(bd=0.0, M=np.zeros((4, 2, 2)))


def step_params(design: Design, L: np.ndarray, A: np.ndarray, M: np.ndarray | None = None) -> StepParams:
    """Assemble the step constants of a design with its observer gains.

    Parameters
    ----------
    design : Design
    L : ndarray, shape (4, 4, 2)
    A : ndarray, shape (4, 4, 4)
    M : ndarray, shape (4, 2, 2), optional
        Disturbance gains of the augmented observer (``[dob] method = "augmented"``, required
        then); ignored with the paper's DOB.

    Returns
    -------
    StepParams
    """
    d = design.dob
    augmented = d.method == "augmented"
    if augmented:
        if M is None:
            from .errors import TsgError

            raise TsgError(f"{design.source}: [dob] method = \"augmented\" needs the disturbance gains M")
        ad, bd = 1.0, 0.0  # not used by the augmented step
    else:
        ad, bd = dob_coefficients(design.h, d.T, d.zeta, d.delta, d.eps)
    sm = design.smc

    def four(x: np.ndarray | None) -> np.ndarray:
        """A design array in the 4 entries of tsg_params_t (force mode: x, y, then 0, 0)."""
        v = np.zeros(4) if x is None else np.array(x, dtype=float)
        return np.concatenate([v, np.zeros(4 - v.size)])

    force = sm.actuation == "force"
    return StepParams(
        A=np.array(A, dtype=float), L=np.array(L, dtype=float),
        inv_xmax2=1.0 / design.xmax ** 2, inv_ymax2=1.0 / design.ymax ** 2,
        eta=four(sm.eta), chi=four(sm.chi), alpha=four(sm.alpha), beta=four(sm.beta),
        ad=ad, bd=bd, h=design.h, u_max=four(sm.u_max),
        actuation=ACTUATION_FORCE if force else ACTUATION_PAPER,
        lam=np.array(sm.lam, dtype=float) if force and sm.lam is not None else np.zeros(2),
        dob_method=DOB_AUGMENTED if augmented else DOB_PAPER,
        M=np.array(M, dtype=float) if augmented else np.zeros((4, 2, 2)))


def from_synthesis(result: "SynthesisResult") -> StepParams:
    """Step constants of a verified synthesis result."""
    return step_params(result.design, result.L, result.A, result.M)


__all__ = ["FIELDS", "MODE_FIELDS", "SHAPES", "ACTUATION_PAPER", "ACTUATION_FORCE", "ACTUATION_NAMES", "ACTUATION_NU",
           "FORCE_UNUSED", "DOB_PAPER", "DOB_AUGMENTED", "DOB_NAMES", "DOB_FIELDS", "input_count", "plant_input",
           "real_array", "real_vector", "check_params", "StepParams", "dob_coefficients", "step_params",
           "from_synthesis"]
