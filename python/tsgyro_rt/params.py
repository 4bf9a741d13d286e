"""The constants of the discrete step (DESIGN.md section 6), as the C core sees them.

:class:`StepParams` mirrors ``tsg_params_t`` of ``csrc/tsg_ctrl.h`` field by
field. It is what the header export writes, what the cffi binding fills in, and
what the numpy reference step reads, so that all three use the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .design import Design, dob_coefficients  # dob_coefficients: re-exported here, where it always was

if TYPE_CHECKING:  # a type only: params (layer 1) does not import synth (layer 2)
    from .synth import SynthesisResult

#: Field order of tsg_params_t.
FIELDS = ("A", "L", "inv_xmax2", "inv_ymax2", "eta", "chi", "alpha", "beta", "ad", "bd", "h", "u_max")
#: Shape of each field of tsg_params_t (``()`` for a scalar).
SHAPES: dict[str, tuple[int, ...]] = {
    "A": (4, 4, 4), "L": (4, 4, 2), "inv_xmax2": (), "inv_ymax2": (), "eta": (4,), "chi": (4,), "alpha": (4,),
    "beta": (4,), "ad": (), "bd": (), "h": (), "u_max": (4,)}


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

    def with_(self, **changes: object) -> "StepParams":
        """Copy with some fields replaced (e.g. ``bd=0.0`` to switch the DOB off)."""
        from dataclasses import replace

        return replace(self, **changes)  # type: ignore[arg-type]


def step_params(design: Design, L: np.ndarray, A: np.ndarray) -> StepParams:
    """Assemble the step constants of a design with its observer gains.

    Parameters
    ----------
    design : Design
    L : ndarray, shape (4, 4, 2)
    A : ndarray, shape (4, 4, 4)

    Returns
    -------
    StepParams
    """
    d = design.dob
    ad, bd = dob_coefficients(design.h, d.T, d.zeta, d.delta, d.eps)
    sm = design.smc
    u_max = np.zeros(4) if sm.u_max is None else np.array(sm.u_max, dtype=float)
    return StepParams(
        A=np.array(A, dtype=float), L=np.array(L, dtype=float),
        inv_xmax2=1.0 / design.xmax ** 2, inv_ymax2=1.0 / design.ymax ** 2,
        eta=np.array(sm.eta, dtype=float), chi=np.array(sm.chi, dtype=float),
        alpha=np.array(sm.alpha, dtype=float), beta=np.array(sm.beta, dtype=float),
        ad=ad, bd=bd, h=design.h, u_max=u_max)


def from_synthesis(result: "SynthesisResult") -> StepParams:
    """Step constants of a verified synthesis result."""
    return step_params(result.design, result.L, result.A)


__all__ = ["FIELDS", "SHAPES", "real_array", "real_vector", "check_params", "StepParams", "dob_coefficients", "step_params",
           "from_synthesis"]
