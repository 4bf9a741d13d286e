"""Gyroscope model: nondimensional coefficients and the 4-rule T-S fuzzy model.

DESIGN.md sections 1 and 2. State ``X = [x, y, xd, yd]`` in model units; the
T-S premises are the measured outputs ``y = C X = [x, y]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # a type only: design imports this module to check the derived coefficients
    from .design import PlantParams

NX = 4  #: states
NY = 2  #: measured outputs
NU = 4  #: inputs (B = I4)
NR = 4  #: T-S rules

#: Output matrix: positions are measured.
C = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
#: Disturbance input matrix: forces enter the velocity rows.
E = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])

#: For each rule, whether its x and y sector is at the bound (1) or at zero (0).
#: Rule order of DESIGN.md section 2: w = sx*sy, (1-sx)*sy, sx*(1-sy), (1-sx)*(1-sy).
RULE_CORNERS = ((1, 1), (0, 1), (1, 0), (0, 0))


@dataclass(frozen=True)
class Coefficients:
    """Nondimensional coefficients of eq. (3): x'' + a1 x' + b1 y' + c1 x + d1 y + e1 x^3 = u3 + dx."""

    a1: float
    a2: float
    b1: float
    b2: float
    c1: float
    c2: float
    d1: float
    d2: float
    e1: float
    e2: float

    def scaled(self, rel: dict[str, float]) -> "Coefficients":
        """Return the coefficients multiplied by ``1 + rel[name]`` for each named one.

        Parameters
        ----------
        rel : dict
            Relative deviation per coefficient name, e.g. ``{"c1": 0.1}``.

        Returns
        -------
        Coefficients
        """
        names = {f.name for f in fields(self)}
        bad = sorted(set(rel) - names)
        if bad:
            raise KeyError(f"unknown coefficient(s) {', '.join(bad)} (known: {', '.join(sorted(names))})")
        return Coefficients(**{n: getattr(self, n) * (1.0 + rel.get(n, 0.0)) for n in sorted(names)})


#: Each coefficient's formula and the ``[plant]`` keys it is computed from (for messages).
COEFFICIENT_FORMULAS: dict[str, tuple[str, tuple[str, ...]]] = {
    "a1": ("dxx/(m w0)", ("dxx", "m", "w0")),
    "a2": ("dyy/(m w0)", ("dyy", "m", "w0")),
    "b1": ("(dxy - 2 m omega_z)/(m w0)", ("dxy", "m", "omega_z", "w0")),
    "b2": ("(dxy + 2 m omega_z)/(m w0)", ("dxy", "m", "omega_z", "w0")),
    "c1": ("(kxx - m omega_z^2)/(m w0^2)", ("kxx", "m", "omega_z", "w0")),
    "c2": ("(kyy - m omega_z^2)/(m w0^2)", ("kyy", "m", "omega_z", "w0")),
    "d1": ("kxy/(m w0^2)", ("kxy", "m", "w0")),
    "d2": ("kxy/(m w0^2)", ("kxy", "m", "w0")),
    "e1": ("kx3 q0^2/(m w0^2)", ("kx3", "q0", "m", "w0")),
    "e2": ("ky3 q0^2/(m w0^2)", ("ky3", "q0", "m", "w0")),
}


def _sq(x: float) -> float:
    """``x ** 2`` (the same double), inf where Python's float power raises OverflowError."""
    try:
        return x ** 2
    except OverflowError:
        return math.inf


def _div(a: float, b: float) -> float:
    """``a / b``, NaN where Python raises ZeroDivisionError (a non-finite result is caught by the caller)."""
    try:
        return a / b
    except ZeroDivisionError:
        return math.nan


def coefficients(p: PlantParams) -> Coefficients:
    """Nondimensional coefficients from the physical parameters (DESIGN.md section 1).

    Never raises on extreme inputs: an overflow gives inf, a division by an underflowed
    zero NaN; :func:`model_problem` names the key (``load_design`` rejects such a design).

    Parameters
    ----------
    p : PlantParams
        SI parameters.

    Returns
    -------
    Coefficients
    """
    mw = p.m * p.w0
    mw2 = p.m * _sq(p.w0)
    return Coefficients(
        a1=_div(p.dxx, mw),
        a2=_div(p.dyy, mw),
        b1=_div(p.dxy - 2.0 * p.m * p.omega_z, mw),
        b2=_div(p.dxy + 2.0 * p.m * p.omega_z, mw),
        c1=_div(p.kxx - p.m * _sq(p.omega_z), mw2),
        c2=_div(p.kyy - p.m * _sq(p.omega_z), mw2),
        d1=_div(p.kxy, mw2),
        d2=_div(p.kxy, mw2),
        e1=_div(p.kx3 * _sq(p.q0), mw2),
        e2=_div(p.ky3 * _sq(p.q0), mw2),
    )


def model_problem(p: PlantParams, xmax: float, ymax: float) -> tuple[str, str] | None:
    """The first derived quantity of the model that is not a usable finite number.

    Checks ``m w0`` and ``m w0^2`` (finite, not underflowed to 0), every coefficient of
    :func:`coefficients`, ``xmax^2`` and ``1/xmax^2`` (finite, > 0; the same for y), and the
    entries of :func:`rule_matrices`. The design file's keys enter these through products
    and squares, so each key can be in range while a derived number overflows.

    Parameters
    ----------
    p : PlantParams
    xmax, ymax : float
        Sector bounds.

    Returns
    -------
    (key, message) or None
        ``key`` names the design keys (``[plant].m, [plant].w0``), ``message`` says which
        quantity and what to change; None when everything is finite.
    """
    def keys(*names: str, sect: str = "plant") -> str:
        return ", ".join(f"[{sect}].{n}" for n in names)

    for name, val in (("m w0", p.m * p.w0), ("m w0^2", p.m * _sq(p.w0))):
        if not math.isfinite(val) or val == 0.0:
            how = "underflows to 0" if val == 0.0 else f"overflows ({val!r})"
            return keys("m", "w0"), (f"{name} {how} (m = {p.m!r}, w0 = {p.w0!r}): every coefficient is divided "
                                     "by it; give m and w0 in SI units of a sensible size")
    k = coefficients(p)
    for name, (formula, names) in COEFFICIENT_FORMULAS.items():
        v = getattr(k, name)
        if not math.isfinite(v):
            return keys(*names), (f"derived coefficient {name} = {formula} is not a finite number ({v!r}); "
                                  "bring these parameters to a common scale")
    for ax, bound, e in (("x", xmax, k.e1), ("y", ymax, k.e2)):
        key = keys(f"{ax}max", sect="fuzzy")
        sq = _sq(bound)
        inv = _div(1.0, sq)
        if not (math.isfinite(sq) and sq > 0.0 and math.isfinite(inv) and inv > 0.0):
            how = "underflows to 0" if sq == 0.0 else ("overflows" if not math.isfinite(sq) else f"is {sq!r}")
            return key, (f"{bound!r} squared {how} (1/{ax}max^2 = {inv!r}): the step uses 1/{ax}max^2, which must "
                         "be a finite number > 0")
        if not math.isfinite(e * sq):
            return key + ", " + keys(f"k{ax}3"), (f"e{1 if ax == 'x' else 2} {ax}max^2 = {e!r} * {sq!r} overflows: "
                                                   "the cubic stiffness at the sector bound is not a finite number")
    A = rule_matrices(k, xmax, ymax)
    if not np.all(np.isfinite(A)):
        i, r, c = (int(v[0]) for v in np.nonzero(~np.isfinite(A)))
        return keys("kxx", "kyy", "kx3", "ky3") + ", " + keys("xmax", "ymax", sect="fuzzy"), (
            f"rule matrix A_{i + 1}[{r + 1},{c + 1}] = {A[i, r, c]!r} is not finite (-c - e xmax^2 overflows)")
    return None


def linear_matrix(k: Coefficients, gx: float = 0.0, gy: float = 0.0) -> np.ndarray:
    """State matrix of eq. (4) with the cubic stiffness frozen at ``e1*gx`` and ``e2*gy``.

    Parameters
    ----------
    k : Coefficients
    gx, gy : float
        Values of x^2 and y^2 in the stiffness terms ``-(c1 + e1 x^2)``.

    Returns
    -------
    ndarray, shape (4, 4)
    """
    return np.array([
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [-k.c1 - k.e1 * gx, -k.d1, -k.a1, -k.b1],
        [-k.d2, -k.c2 - k.e2 * gy, -k.b2, -k.a2],
    ])


def rule_matrices(k: Coefficients, xmax: float, ymax: float) -> np.ndarray:
    """The four T-S rule matrices A_i (DESIGN.md section 2 table).

    Parameters
    ----------
    k : Coefficients
    xmax, ymax : float
        Sector bounds, model units.

    Returns
    -------
    ndarray, shape (4, 4, 4)
    """
    return np.stack([linear_matrix(k, cx * _sq(xmax), cy * _sq(ymax)) for cx, cy in RULE_CORNERS])


def sector_fractions(y: np.ndarray, inv_xmax2: float, inv_ymax2: float) -> tuple[float, float, bool, bool]:
    """Premise fractions ``sx = min(x^2/xmax^2, 1)``, ``sy = min(y^2/ymax^2, 1)`` and clamp flags.

    Parameters
    ----------
    y : array_like, shape (2,)
        Measured positions.
    inv_xmax2, inv_ymax2 : float
        ``1/xmax^2`` and ``1/ymax^2``.

    Returns
    -------
    sx, sy : float
    clamped_x, clamped_y : bool
    """
    sx = float(y[0]) * float(y[0]) * inv_xmax2
    sy = float(y[1]) * float(y[1]) * inv_ymax2
    cx = sx > 1.0
    cy = sy > 1.0
    return (1.0 if cx else sx), (1.0 if cy else sy), cx, cy


def ts_weights(y: np.ndarray, xmax: float, ymax: float) -> tuple[np.ndarray, bool]:
    """T-S membership weights of the measured output.

    Parameters
    ----------
    y : array_like, shape (2,)
        Measured positions [x, y].
    xmax, ymax : float
        Sector bounds.

    Returns
    -------
    w : ndarray, shape (4,)
        Rule weights in the order of :data:`RULE_CORNERS`; they sum to 1.
    clamped : bool
        True when |x| > xmax or |y| > ymax (the model is exact only inside).
    """
    sx, sy, cx, cy = sector_fractions(np.asarray(y, dtype=float), 1.0 / xmax ** 2, 1.0 / ymax ** 2)
    return weights_from_fractions(sx, sy), (cx or cy)


def weights_from_fractions(sx: float, sy: float) -> np.ndarray:
    """Rule weights from the premise fractions, in the order of :data:`RULE_CORNERS`.

    Works on floats and on :class:`fractions.Fraction` (exact arithmetic, for tests).
    """
    return np.array([sx * sy, (1 - sx) * sy, sx * (1 - sy), (1 - sx) * (1 - sy)])


def nonlinear_rhs(k: Coefficients, X: np.ndarray, u: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Right-hand side of the nonlinear plant (eqs. 3-4), B = I4, disturbance on the force rows.

    Parameters
    ----------
    k : Coefficients
    X : ndarray, shape (4,)
        State [x, y, xd, yd].
    u : ndarray, shape (4,)
        Inputs [u1, u2, u3, u4] (u1, u2 on the position rows).
    d : ndarray, shape (2,)
        Disturbance forces [dx, dy].

    Returns
    -------
    ndarray, shape (4,)
    """
    x, y, xd, yd = X
    return np.array([
        xd + u[0],
        yd + u[1],
        -k.a1 * xd - k.b1 * yd - k.c1 * x - k.d1 * y - k.e1 * x ** 3 + u[2] + d[0],
        -k.a2 * yd - k.b2 * xd - k.c2 * y - k.d2 * x - k.e2 * y ** 3 + u[3] + d[1],
    ])


def error_dob_matrix(A: np.ndarray, L: np.ndarray, T: float, zeta: float, delta: float,
                     eps: float) -> np.ndarray:
    """The 6x6 matrix of the combined estimation error [e; lhat] (DESIGN.md section 4).

    Parameters
    ----------
    A : ndarray, shape (4, 4)
    L : ndarray, shape (4, 2)
        Observer gain, standard sign.
    T, zeta, delta, eps : float
        DOB filter parameters.

    Returns
    -------
    ndarray, shape (6, 6)
    """
    top = np.hstack([A - L @ C, -E])
    bot = np.hstack([(delta * eps / T) * C, -(zeta / T) * np.eye(2)])
    return np.vstack([top, bot])


def augmented_matrices(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rule matrices and output matrix of the observer that estimates d as a state (DESIGN.md section 4.1).

    With z = [x; d] and d' = 0: ``Aa_i = [[A_i, E], [0, 0]]`` and ``Ca = [C, 0]``.

    Parameters
    ----------
    A : ndarray, shape (4, 4, 4)
        Rule matrices A_i.

    Returns
    -------
    Aa : ndarray, shape (4, 6, 6)
    Ca : ndarray, shape (2, 6)
    """
    A = np.asarray(A, dtype=float)
    top = np.concatenate([A, np.broadcast_to(E, (A.shape[0], NX, NY))], axis=2)
    Aa = np.concatenate([top, np.zeros((A.shape[0], NY, NX + NY))], axis=1)
    return Aa, np.hstack([C, np.zeros((NY, NY))])


def fixed_time_bound(eta: np.ndarray, chi: np.ndarray, alpha: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """Fixed-time settling bounds T_max,i = 1/(eta (1-alpha)) + 1/(chi (beta-1)) (Polyakov 2012).

    Parameters
    ----------
    eta, chi, alpha, beta : ndarray, shape (4,)

    Returns
    -------
    ndarray, shape (4,)
    """
    return 1.0 / (eta * (1.0 - alpha)) + 1.0 / (chi * (beta - 1.0))


__all__ = ["NX", "NY", "NU", "NR", "C", "E", "RULE_CORNERS", "Coefficients", "COEFFICIENT_FORMULAS",
           "coefficients", "model_problem", "linear_matrix", "rule_matrices", "sector_fractions", "ts_weights",
           "weights_from_fractions", "nonlinear_rhs", "error_dob_matrix", "augmented_matrices", "fixed_time_bound"]
