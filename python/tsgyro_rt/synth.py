"""LMI synthesis and verification of the T-S observer gains (DESIGN.md section 3).

One common ``P = P^T > 0`` and ``Y_i = P L_i`` such that for every rule i

    He(P A_i - Y_i C) + 2 a_i P < 0,     He(P A_i - Y_i C) + 2 b_i P > 0,

optionally intersected with a disk ``|lambda| < r`` and a conic sector of minimum
damping (Chilali & Gahinet 1996). The solve runs in balanced coordinates
(power-of-two state scaling, exact), with Clarabel first and SCS as fallback; the
gains that will be exported are then verified in the original coordinates.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import itertools
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Iterator

import numpy as np
import scipy.linalg

from .design import Design
from .errors import DesignError, SynthesisError, VerificationError
from .model import (C, E, augmented_matrices, coefficients, error_dob_matrix, fixed_time_bound, model_problem,
                    rule_matrices, weights_from_fractions)

if TYPE_CHECKING:  # params imports this module
    from .params import StepParams

#: Absolute slack of the LMIs in balanced coordinates (with P >= I).
STRICT = 1e-6
#: Solver settings: SCS is first order; its defaults (1e-4) miss the strips.
SOLVER_OPTIONS: dict[str, dict[str, float]] = {
    "SCS": {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iters": 100000},
}
#: Tightening of the conic sector, radians of half-angle.
DAMPING_MARGIN = 1e-3
#: Grid points per premise fraction for the blend check (sx, sy in [0, 1]).
BLEND_GRID = 21
#: Largest magnitude of the balanced LMI data (rule matrices, region bounds) handed to the
#: solvers (the paper's is ~130). Beyond, the data span more than 12 orders of magnitude
#: against the slack STRICT, and the solvers' answers are not to be trusted (SCS raised
#: allocation errors, Clarabel reported infeasibility).
SOLVER_RANGE = 1e6
#: Bound on the condition number of the common Stein P sought by the discrete check.
STEIN_COND = 1e6


@dataclass(frozen=True)
class Region:
    """An eigenvalue region: strip -b < Re < -a, optionally |lambda| < r and damping >= zmin."""

    a: float
    b: float
    radius: float | None = None
    min_damping: float | None = None

    def describe(self) -> str:
        """Human-readable form, e.g. ``-50 < Re < -10, |lambda| < 200``."""
        s = f"-{self.b:g} < Re < -{self.a:g}"
        if self.radius is not None:
            s += f", |lambda| < {self.radius:g}"
        if self.min_damping is not None:
            s += f", damping >= {self.min_damping:g}"
        return s

    def violations(self, lam: np.ndarray) -> list[str]:
        """Bounds that eigenvalues ``lam`` violate (empty when all lie inside)."""
        out = []
        for z in np.atleast_1d(lam):
            if not z.real < -self.a:
                out.append(f"Re = {z.real:.6g} is not < -a = -{self.a:g}")
            if not z.real > -self.b:
                out.append(f"Re = {z.real:.6g} is not > -b = -{self.b:g}")
            if self.radius is not None and not abs(z) < self.radius:
                out.append(f"|lambda| = {abs(z):.6g} is not < r = {self.radius:g}")
            if self.min_damping is not None and not -z.real / abs(z) >= self.min_damping:
                out.append(f"damping = {-z.real / abs(z):.6g} is not >= {self.min_damping:g}")
        return out


@dataclass(frozen=True)
class DiscreteCheck:
    """Stability of the sampled estimation error of observer and DOB (DESIGN.md section 6.1).

    Model: plant and observer advanced by forward Euler at the design's h, the DOB by its
    exact (ZOH) coefficients ``ad``, ``bd``, frozen T-S weights; the error
    ``z = (x - xhat, d - lhat)`` obeys ``z+ = M z`` with ``M = I + h F``.

    Attributes
    ----------
    h, margin : float
        Sample period and ``[timing].discrete_margin``.
    threshold : float
        ``(1 - margin)^h``: the spectral radius per step must be below it.
    rules : ndarray, shape (4,)
        Spectral radius of ``M_i`` per rule.
    rule_rates : ndarray, shape (4,)
        Decay rates ``-ln(rho_i) / h`` (1/model time; negative: growth).
    blends_max : float
        Largest spectral radius over the sampled blends ``sum_i w_i M_i``.
    blends_rate : float
        Smallest decay rate over the blends.
    blend_samples : int
    states : int
        6 (error and DOB error), or 4 when ``bd = 0`` (the DOB is not driven).
    common_lyapunov : bool
        Whether one ``P > 0`` with ``M_i^T P M_i - P < 0`` for every rule was found and
        verified: then every sequence of blends contracts the P-norm of z.
    contraction : float or None
        ``max_i ||P^(1/2) M_i P^(-1/2)||_2`` of that P (< 1), None without one.
    contraction_rate : float or None
        ``-ln(contraction) / h``: the decay rate the common P guarantees under varying weights.
    lyapunov_note : str
        Solver used, or why no common P was found.
    """

    h: float
    margin: float
    threshold: float
    rules: np.ndarray
    rule_rates: np.ndarray
    blends_max: float
    blends_rate: float
    blend_samples: int
    states: int
    common_lyapunov: bool
    contraction: float | None
    contraction_rate: float | None
    lyapunov_note: str


@dataclass(frozen=True)
class SynthesisResult:
    """Verified observer gains and everything the report and the header need.

    Attributes
    ----------
    design : Design
    A : ndarray, shape (4, 4, 4)
        Rule matrices.
    L : ndarray, shape (4, 4, 2)
        Observer gains, standard sign (xhat' = ... + L (y - C xhat)).
    P : ndarray, shape (4, 4) (6, 6 with the augmented DOB)
        Common Lyapunov matrix of the certificate, original coordinates.
    regions : list of Region
        Region of each rule (as designed).
    certificate : str
        ``"per-rule"`` when P certifies every rule's own strip, ``"union"`` when it
        certifies only the union strip (min a_i, max b_i) for all rules.
    margins : ndarray, shape (4,)
        Per rule, the smallest slack of its two strip LMIs, normalized by P: the
        distance from the strip boundary (1/time) that the certificate guarantees
        for the rule's eigenvalues (see :func:`_check`).
    eigenvalues : ndarray, shape (4, 4) (4, 6 with the augmented DOB), complex
        Eigenvalues of A_i - L_i C (of Aa_i - La_i Ca with the augmented DOB), sorted.
    blend_re : tuple of float
        (min, max) real part over the sampled convex blends.
    blend_samples : int
    dob_eigenvalues : ndarray, shape (4, 6), complex
        Eigenvalues of the 6x6 observer+DOB error matrix per rule.
    dob_dc_residual : ndarray, shape (4,)
        Per rule, ||(I + (delta eps/zeta) G(0))^-1||_2 with G(0) = C (L C - A)^-1 E: the
        fraction of a constant disturbance the DOB leaves unestimated (0 for zeta = 0).
    t_max : ndarray, shape (4,)
        Fixed-time settling bounds of the SMC.
    solver, solver_version : str
    solve_time : float
        Seconds spent in the solver(s).
    method : str
    notes : list of str
    discrete : DiscreteCheck or None
        Stability of the sampled error at the design's h (None only for results built by hand).
    float_problems : tuple of str
        Why a float build's tsg_init() would reject the exported constants (empty: it accepts them).
    M : ndarray, shape (4, 2, 2), or None
        Disturbance gains of the augmented observer (``[dob] method = "augmented"``, DESIGN.md
        section 4.1), None with the paper's DOB. Then P is 6x6, ``eigenvalues`` and
        ``dob_eigenvalues`` are both those of the 6x6 ``Aa_i - La_i Ca`` (La_i = [L_i; M_i]) and
        ``dob_dc_residual`` is the computed fraction of a constant d left in d - dhat (0 to
        rounding: the integral action rejects constants).
    """

    design: Design
    A: np.ndarray
    L: np.ndarray
    P: np.ndarray
    regions: list[Region]
    certificate: str
    margins: np.ndarray
    eigenvalues: np.ndarray
    blend_re: tuple[float, float]
    blend_samples: int
    dob_eigenvalues: np.ndarray
    dob_dc_residual: np.ndarray
    t_max: np.ndarray
    solver: str
    solver_version: str
    solve_time: float
    method: str
    notes: list[str] = field(default_factory=list)
    discrete: DiscreteCheck | None = None
    float_problems: tuple[str, ...] = ()
    M: np.ndarray | None = None


def design_regions(design: Design) -> list[Region]:
    """The region of each rule from the design's ``[observer]`` section."""
    o = design.observer
    return [Region(float(a), float(b), o.max_radius, o.min_damping) for a, b in o.regions]


def _solver_version(name: str) -> str:
    pkg = {"CLARABEL": "clarabel", "SCS": "scs"}[name]
    try:
        return importlib.metadata.version(pkg)
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - installed with cvxpy
        return "unknown"


def balancing(A: np.ndarray) -> np.ndarray:
    """Power-of-two diagonal state scaling that balances the mean rule matrix.

    Parameters
    ----------
    A : ndarray, shape (4, 4, 4)

    Returns
    -------
    ndarray, shape (4,)
        ``s`` such that ``diag(s)^-1 A diag(s)`` is balanced (exact in binary).
    """
    _, (scale, _) = scipy.linalg.matrix_balance(A.mean(axis=0), permute=False, separate=True)
    return np.asarray(scale, dtype=float)


def _region_constraints(cp, P, M, reg: Region, margin: float):  # type: ignore[no-untyped-def]
    """cvxpy constraints placing the eigenvalues of the closed loop with P*Acl = M in ``reg``.

    The strip and the disk are tightened by ``margin`` (1/time units): the
    certificate then guarantees that distance from the boundary. ``STRICT`` on the
    right-hand sides turns the strict LMIs into non-strict ones the solver can meet.
    """
    n = P.shape[0]
    eye = np.eye(n)
    he = M + M.T
    cons = {
        "a": he + 2 * (reg.a + margin) * P << -STRICT * eye,
        "b": he + 2 * (reg.b - margin) * P >> STRICT * eye,
    }
    if reg.radius is not None:
        r = reg.radius - margin
        cons["radius"] = cp.bmat([[-r * P, M], [M.T, -r * P]]) << -STRICT * np.eye(2 * n)
    if reg.min_damping is not None:
        th = math.acos(reg.min_damping) - DAMPING_MARGIN
        st, ct = math.sin(th), math.cos(th)
        cons["damping"] = cp.bmat([[st * he, ct * (M - M.T)], [ct * (M.T - M), st * he]]) << -STRICT * np.eye(2 * n)
    return cons


_CONSTRAINT_NAMES = {
    "a": "Re < -a (He(P(A-LC)) + 2aP < 0)",
    "b": "Re > -b (He(P(A-LC)) + 2bP > 0)",
    "radius": "disk |lambda| < r",
    "damping": "conic sector (min damping)",
}


@contextlib.contextmanager
def quiet_solver() -> Iterator[None]:
    """Keep solver chatter off the terminal (:func:`tsgyro_rt._capture.captured_output`, discarded).

    The solvers' C libraries print through their own stdio buffers (e.g. SCS: "KKT matrix has
    < n positive eigenvalues"); a failure is reported by status or exception, as one error line.
    """
    from ._capture import captured_output

    with captured_output():
        yield


#: What a solver may raise on numbers it cannot handle (besides cvxpy's SolverError), e.g.
#: SCS's "ScsWork allocation error!" (ValueError) for a KKT matrix that is not quasi-definite.
_SOLVER_EXCEPTIONS = (ValueError, ArithmeticError, MemoryError, np.linalg.LinAlgError)


def _solve(cp, prob, solvers: tuple[str, ...]) -> tuple[str, float, str]:  # type: ignore[no-untyped-def]
    """Solve with the first solver that reaches an optimal status; return (solver, time, status).

    ``optimal_inaccurate`` counts as a candidate only when no solver reaches
    ``optimal``; the a-posteriori verification then decides whether it is exported. A solver
    that raises (cvxpy's SolverError, or ValueError, ArithmeticError, MemoryError from its
    library) counts as failed with status ``solver error: ...``; solver output is silenced.
    """
    import warnings

    def run(name: str) -> None:
        with quiet_solver(), warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "solution may be inaccurate": we verify
            prob.solve(solver=name, **SOLVER_OPTIONS.get(name, {}))

    t0 = time.perf_counter()
    status = "not run"
    best: tuple[str, str] | None = None
    for s in solvers:
        try:
            run(s)
            status = prob.status
        except (cp.error.SolverError, *_SOLVER_EXCEPTIONS) as exc:
            status = f"solver error: {type(exc).__name__}: {str(exc).strip().splitlines()[0] if str(exc).strip() else ''}"
            continue
        if status == cp.OPTIMAL:
            return s, time.perf_counter() - t0, status
        if status == cp.OPTIMAL_INACCURATE and best is None:
            best = (s, status)
            if s != solvers[-1]:
                continue
    if best is not None:
        if best[0] != solvers[-1]:  # re-solve with the inaccurate-but-usable solver to restore its values
            try:
                run(best[0])
            except (cp.error.SolverError, *_SOLVER_EXCEPTIONS) as exc:  # pragma: no cover - it worked once
                return best[0], time.perf_counter() - t0, f"solver error: {type(exc).__name__}"
        return best[0], time.perf_counter() - t0, best[1]
    return solvers[-1], time.perf_counter() - t0, status


def _lmi_problem(As: np.ndarray, Cs: np.ndarray, regions: list[Region], margin: float,
                 objective: str, rules: tuple[int, ...], gains: np.ndarray | None = None):  # type: ignore[no-untyped-def]
    """Build the LMI problem for the given rules; with ``gains`` only P is a variable."""
    import cvxpy as cp

    n = As.shape[1]
    P = cp.Variable((n, n), symmetric=True)
    Ys = {}
    cons = [P >> np.eye(n)]
    named = []
    for i in rules:
        if gains is None:
            Y = cp.Variable((n, Cs.shape[0]))
            Ys[i] = Y
            M = P @ As[i] - Y @ Cs
        else:
            M = P @ (As[i] - gains[i] @ Cs)
        for key, c in _region_constraints(cp, P, M, regions[i], margin).items():
            cons.append(c)
            named.append((i, key))
    if objective == "min_gain" and gains is None:
        obj = cp.Minimize(sum(cp.norm(Y, "fro") for Y in Ys.values()))
    else:
        obj = cp.Minimize(0)
    return cp, cp.Problem(obj, cons), P, Ys, named


def _diagnose(As: np.ndarray, Cs: np.ndarray, regions: list[Region], margin: float,
              solvers: tuple[str, ...], gains: np.ndarray | None) -> str:
    """Explain an infeasible LMI problem: which rule and which constraint."""
    alone_bad = []
    for i in range(len(regions)):
        cp, prob, *_ = _lmi_problem(As, Cs, regions, margin, "feasibility", (i,), gains)
        _, _, st = _solve(cp, prob, solvers)
        if st != cp.OPTIMAL:
            alone_bad.append(i)
    if alone_bad:
        parts = []
        for i in alone_bad:
            culprit = []
            for drop in ("a", "b", "radius", "damping"):
                reg = regions[i]
                if drop == "radius" and reg.radius is None or drop == "damping" and reg.min_damping is None:
                    continue
                relaxed = Region(reg.a if drop != "a" else 1e-9, reg.b if drop != "b" else 1e9,
                                 None if drop == "radius" else reg.radius,
                                 None if drop == "damping" else reg.min_damping)
                rr = list(regions)
                rr[i] = relaxed
                cp, prob, *_ = _lmi_problem(As, Cs, rr, margin, "feasibility", (i,), gains)
                _, _, st = _solve(cp, prob, solvers)
                if st == cp.OPTIMAL:
                    culprit.append(_CONSTRAINT_NAMES[drop])
            what = " or ".join(culprit) if culprit else "the combination of its constraints"
            parts.append(f"rule {i + 1} ({regions[i].describe()}) is infeasible on its own; "
                         f"failing constraint: {what}")
        return "; ".join(parts)
    pairs = []
    for i, j in itertools.combinations(range(len(regions)), 2):
        cp, prob, *_ = _lmi_problem(As, Cs, regions, margin, "feasibility", (i, j), gains)
        _, _, st = _solve(cp, prob, solvers)
        if st != cp.OPTIMAL:
            pairs.append(f"rules {i + 1} and {j + 1}")
    which = ", ".join(pairs) if pairs else "all four rules together"
    return (f"each rule is feasible on its own, but no common P exists for {which}: "
            "the strips are too narrow or too far apart to share one Lyapunov matrix; widen them")


def _check(A: np.ndarray, L: np.ndarray, P: np.ndarray, regions: list[Region], Cm: np.ndarray = C) -> np.ndarray:
    """Strip margins certified by P, recomputed in the original coordinates.

    For rule i the margin is the largest ``mu`` with ``He(P Acl) + 2(a+mu)P <= 0`` and
    ``He(P Acl) + 2(b-mu)P >= 0``: half the smallest eigenvalue of the two LMIs
    normalized by P. Every eigenvalue of A_i - L_i C (and, with one P, of every
    blend) then lies at least ``mu`` inside the strip. Units: 1/time.
    """
    w, V = np.linalg.eigh(P)
    if w.min() <= 0:
        raise VerificationError(f"certificate P is not positive definite (min eigenvalue {w.min():.3g})")
    Pih = V @ np.diag(w ** -0.5) @ V.T
    out = np.empty(len(regions))
    for i, reg in enumerate(regions):
        M = P @ (A[i] - L[i] @ Cm)
        he = M + M.T
        s1 = np.linalg.eigvalsh(Pih @ -(he + 2 * reg.a * P) @ Pih).min()
        s2 = np.linalg.eigvalsh(Pih @ (he + 2 * reg.b * P) @ Pih).min()
        out[i] = 0.5 * min(s1, s2)
    return out


def _blend_check(A: np.ndarray, L: np.ndarray, region: Region, Cm: np.ndarray = C) -> tuple[float, float, int]:
    """Eigenvalues of reachable convex blends sum_i w_i (A_i - L_i C) on a (sx, sy) grid."""
    acl = A - L @ Cm
    g = np.linspace(0.0, 1.0, BLEND_GRID)
    lo, hi = math.inf, -math.inf
    for sx in g:
        for sy in g:
            w = weights_from_fractions(float(sx), float(sy))
            lam = np.linalg.eigvals(np.tensordot(w, acl, axes=1))
            bad = region.violations(lam)
            if bad:
                raise VerificationError(
                    f"blend at sx = {sx:.3g}, sy = {sy:.3g} leaves the union region "
                    f"{region.describe()}: {bad[0]}")
            lo, hi = min(lo, lam.real.min()), max(hi, lam.real.max())
    return lo, hi, BLEND_GRID * BLEND_GRID


def _verify_rules(A: np.ndarray, L: np.ndarray, regions: list[Region], Cm: np.ndarray = C) -> np.ndarray:
    eig = np.empty((len(regions), A.shape[1]), dtype=complex)
    for i, reg in enumerate(regions):
        lam = np.linalg.eigvals(A[i] - L[i] @ Cm)
        bad = reg.violations(lam)
        if bad:
            raise VerificationError(f"rule {i + 1}: eigenvalue outside its region {reg.describe()}: {bad[0]}")
        eig[i] = np.sort_complex(lam)
    return eig


def dob_dc_residual(A: np.ndarray, L: np.ndarray, zeta: float, delta: float, eps: float) -> float:
    """Fraction of a constant disturbance that the DOB leaves in d - lhat (2-norm).

    At s = 0 the observer error obeys 0 = (A - L C) e + E (d - lhat) and the filter
    lhat = (delta eps / zeta) C e, so d - lhat = (I + K G0)^-1 d with K = delta eps / zeta
    and G0 = C (L C - A)^-1 E.

    Parameters
    ----------
    A : ndarray, (4, 4)
    L : ndarray, (4, 2)
    zeta, delta, eps : float

    Returns
    -------
    float
        0 for zeta = 0 (a pure integrator rejects constants exactly).
    """
    if zeta == 0.0:
        return 0.0
    G0 = C @ np.linalg.solve(L @ C - A, E)
    k = delta * eps / zeta
    if math.isfinite(k):
        return float(np.linalg.norm(np.linalg.inv(np.eye(2) + k * G0), 2))
    c = zeta / (delta * eps)  # K overflows: (I + K G0)^-1 = c (c I + G0)^-1 with c = 1/K
    return float(np.linalg.norm(c * np.linalg.inv(c * np.eye(2) + G0), 2))


def augmented_scale(regions: list[Region]) -> float:
    """Power-of-two scale of the disturbance states relative to the velocity rows they enter.

    The rule matrices' balancing says nothing about d (its rows of Aa are 0). d' = 0 is driven
    by ``M C e`` at the observer's bandwidth, ~ a (the strips' lower bound), so d is scaled by
    ``2^round(log2(2 min a_i))``: the scaled E block is then of the order of the closed-loop
    rates, and Clarabel solves the 6x6 LMIs with cond(P) ~ 1e2..1e4 for strips from -30 to
    -3000 (unscaled, it reported the min-gain problem infeasible for -600 < Re < -300).

    Parameters
    ----------
    regions : list of Region

    Returns
    -------
    float
    """
    return float(2.0 ** round(math.log2(2.0 * min(r.a for r in regions))))


def augmented_dc_residual(A: np.ndarray, L: np.ndarray, M: np.ndarray) -> float:
    """Fraction of a constant disturbance that the augmented observer leaves in d - dhat (2-norm).

    At rest with a constant d the error obeys ``0 = (A - L C) e + E (d - dhat)`` and
    ``0 = M C e`` (DESIGN.md section 4.1); the steady state ``[e; dhat]`` for d = each unit
    vector is solved from that 6x6 system and ``||I - Dhat||_2`` returned. It is 0 in exact
    arithmetic (integral action): the number shows the rounding of the solve.

    Parameters
    ----------
    A : ndarray, (4, 4)
    L : ndarray, (4, 2)
    M : ndarray, (2, 2)

    Returns
    -------
    float
    """
    K = np.block([[A - L @ C, -E], [M @ C, np.zeros((2, 2))]])
    X = np.linalg.solve(K, np.vstack([-E, np.zeros((2, 2))]))
    return float(np.linalg.norm(np.eye(2) - X[4:], 2))


def _check_scaled_problem(design: Design, s: np.ndarray, As: np.ndarray, regions: list[Region],
                          Ls: np.ndarray | None, Cm: np.ndarray = C) -> None:
    """The balanced LMI data must be finite and within :data:`SOLVER_RANGE` (else a one-line error)."""
    src = design.source
    if not (np.all(np.isfinite(s)) and np.all(s > 0) and np.all(np.isfinite(As))):
        raise SynthesisError(f"{src}: [plant], [fuzzy]: the state scaling (balancing) of the rule matrices gives "
                             "non-finite numbers; bring the plant parameters to a common scale")
    big = float(np.abs(As).max())
    if big > SOLVER_RANGE:
        lam = max(float(np.abs(np.linalg.eigvals(a)).max()) for a in As)
        raise SynthesisError(
            f"{src}: [plant], [fuzzy]: after state balancing the rule matrices have entries up to {big:.3g} "
            f"(eigenvalues up to |lambda| = {lam:.3g} per model time), beyond the {SOLVER_RANGE:g} that the LMI "
            "solvers resolve: rescale the model (the time unit is 1/w0) or the plant parameters")
    for i, reg in enumerate(regions):
        if reg.b > SOLVER_RANGE:
            raise SynthesisError(f"{src}: [observer].regions[{i}]: b = {reg.b:g} is beyond the {SOLVER_RANGE:g} "
                                 "that the LMI solvers resolve; give a finite strip such as b <= 1e5")
    if design.observer.max_radius is not None and design.observer.max_radius > SOLVER_RANGE:
        raise SynthesisError(f"{src}: [observer].max_radius: {design.observer.max_radius:g} is beyond the "
                             f"{SOLVER_RANGE:g} that the LMI solvers resolve; leave it out for no disk")
    if Ls is not None:
        acl = np.stack([a - l @ (Cm @ np.diag(s)) for a, l in zip(As, Ls)])
        mag = np.where(np.isfinite(acl), np.abs(acl), math.inf)
        big = float(mag.max())
        if big > SOLVER_RANGE:
            i, row, _ = np.unravel_index(int(np.argmax(mag)), mag.shape)  # rows 4, 5: the augmented DOB's M
            key, what = ("[observer].M", "the disturbance rows of A_i - [L_i; M_i] C") if row >= 4 else \
                ("[observer].L", "A_i - L_i C")
            raise SynthesisError(f"{src}: {key} (rule {i + 1}): after state balancing {what} has entries up to "
                                 f"{big:.3g}, beyond the {SOLVER_RANGE:g} that the LMI solvers resolve")


def _radius_and_rate(nu: np.ndarray, h: float) -> tuple[float, float]:
    """Spectral radius of ``I + h F`` and its decay rate ``-ln(rho)/h`` from the eigenvalues ``nu`` of F.

    ``|1 + h nu|^2 = 1 + q`` with ``q = 2 h Re(nu) + h^2 |nu|^2``; ``ln rho = log1p(q)/2`` keeps
    the digits that ``1 + h nu`` loses for a small h (1 - 1e-9 is resolved, not rounded to 1).
    """
    with np.errstate(over="ignore", invalid="ignore"):
        t = h * nu
        q = 2.0 * t.real + (t.real * t.real + t.imag * t.imag)
    q = np.where(np.isnan(q), math.inf, q)
    log_rho = 0.5 * float(np.log1p(np.maximum(q, -1.0)).max())
    return math.exp(log_rho), -log_rho / h


def _error_matrices(A: np.ndarray, L: np.ndarray, sp: "StepParams") -> np.ndarray:
    """``F_i = (M_i - I)/h`` of the sampled error per rule (DESIGN.md section 6.1), shape (4, n, n).

    n = 6 for (x - xhat, d - lhat); n = 4 when ``bd = 0``: then lhat is never driven (it stays
    at its initial 0) and only the estimation error has dynamics. With the augmented observer
    ``F_i = Aa_i - La_i Ca`` (6x6, section 4.1): ``e+ = e + h ((A - L C) e + E (d - dhat))``,
    ``(d - dhat)+ = (d - dhat) - h M C e`` for a constant d.
    """
    from .params import DOB_AUGMENTED

    if int(sp.dob_method) == DOB_AUGMENTED:  # F_i = Aa_i - La_i Ca in the coordinates (e, d - dhat)
        Aa, Ca = augmented_matrices(A)
        return Aa - np.concatenate([L, np.asarray(sp.M, dtype=float)], axis=1) @ Ca
    acl = A - L @ C
    if sp.bd == 0.0:
        return acl
    low = np.hstack([-(sp.bd / sp.h) * C, ((sp.ad - 1.0) / sp.h) * np.eye(2)])
    return np.stack([np.vstack([np.hstack([a, E]), low]) for a in acl])


def _blend_weights() -> tuple[np.ndarray, list[tuple[float, float]]]:
    g = np.linspace(0.0, 1.0, BLEND_GRID)
    pts = [(float(sx), float(sy)) for sx in g for sy in g]
    return np.array([weights_from_fractions(sx, sy) for sx, sy in pts]), pts


def _common_stein(F: np.ndarray, h: float, solvers: tuple[str, ...]) -> tuple[float | None, str]:
    """Seek one P > 0 with M_i^T P M_i - P < 0 (M_i = I + h F_i) for every rule; verify it.

    Solved in balanced coordinates (power-of-two similarity T, exact) and divided by h nu
    (nu = the largest balanced |F| entry): with G_i = T^-1 F_i T / nu the Stein inequality is
    ``He(P G_i) + h nu G_i^T P G_i < 0``, well scaled for every h (for h -> 0 it becomes the
    continuous Lyapunov inequality). ``I <= P <= kappa I`` (:data:`STEIN_COND`) and
    ``He(P G_i) + h nu G_i^T P G_i <= -gamma I``, maximizing gamma: a common P exists (with
    that conditioning) iff the optimum is > 0, and the verified P's contraction is reported.

    Returns
    -------
    contraction, note : float or None, str
        ``max_i ||P^(1/2) M_i P^(-1/2)||_2`` (< 1) of the verified P, or None and why not.
    """
    import cvxpy as cp

    _, (scale, _) = scipy.linalg.matrix_balance(F.mean(axis=0), permute=False, separate=True)
    T = np.asarray(scale, dtype=float)
    Fs = np.stack([(f * T[None, :]) / T[:, None] for f in F])
    nu = float(np.abs(Fs).max()) if np.all(np.isfinite(Fs)) else math.inf
    if not (math.isfinite(nu) and nu > 0.0 and h * nu <= SOLVER_RANGE):
        return None, "not sought: the scaled Stein problem is outside the solvers' range"
    G = Fs / nu
    n = F.shape[1]
    Pv = cp.Variable((n, n), symmetric=True)
    gamma = cp.Variable()
    eye = np.eye(n)
    cons = [Pv >> eye, Pv << STEIN_COND * eye]
    for g in G:
        cons.append(Pv @ g + g.T @ Pv + (h * nu) * (g.T @ Pv @ g) << -gamma * eye)
    prob = cp.Problem(cp.Maximize(gamma), cons)
    solver, _, status = _solve(cp, prob, solvers)
    if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or Pv.value is None or gamma.value is None:
        return None, f"no common P found ({solver}: {status})"
    if not float(gamma.value) > STRICT:
        return None, (f"no common P with cond(P) <= {STEIN_COND:g}: the best slack is {float(gamma.value):.3g} "
                      f"({solver})")
    P = 0.5 * (np.asarray(Pv.value) + np.asarray(Pv.value).T)
    w, V = np.linalg.eigh(P)
    if not w.min() > 0:
        return None, f"the solver's P is not positive definite ({solver})"
    Pih = V @ np.diag(w ** -0.5) @ V.T
    worst = -math.inf
    for f in Fs:  # M^T P M - P = h (He(P F) + h F^T P F), without the cancellation of M^T P M - P
        D = h * ((P @ f + f.T @ P) + h * (f.T @ P @ f))
        worst = max(worst, float(np.linalg.eigvalsh(Pih @ D @ Pih).max()))
    if not worst < 0:
        return None, f"the solver's P does not verify (max eigenvalue of P^-1/2 (M^T P M - P) P^-1/2: {worst:.3g})"
    return math.exp(0.5 * math.log1p(worst)), f"{solver}, cond(P) = {w.max() / w.min():.3g}"


def discrete_check(design: Design, A: np.ndarray, L: np.ndarray,
                   solvers: tuple[str, ...] = ("CLARABEL", "SCS"), M: np.ndarray | None = None) -> DiscreteCheck:
    """Spectral radius of the sampled error per rule and over the blends, and a common Stein P.

    Parameters
    ----------
    design : Design
    A : ndarray, shape (4, 4, 4)
    L : ndarray, shape (4, 4, 2)
    solvers : tuple of str
    M : ndarray, shape (4, 2, 2), optional
        Disturbance gains of the augmented observer (required with ``[dob] method = "augmented"``).

    Returns
    -------
    DiscreteCheck

    Raises
    ------
    VerificationError
        A rule or a sampled blend has a spectral radius not below ``(1 - margin)^h``: the
        message names h, the rule or blend, and the radius.
    """
    from .params import step_params

    sp = step_params(design, L, A, M)
    h, m = sp.h, design.discrete_margin
    need = -math.log1p(-m)  # the decay rate per model time that rho < (1 - m)^h means
    thr = math.exp(-need * h)
    F = _error_matrices(A, L, sp)
    src = design.source

    def fail(where: str, rho: float, rate: float) -> VerificationError:
        what = "grows" if rho > 1.0 else "decays too slowly"
        return VerificationError(
            f"{src}: [timing].h = {h!r}: the sampled estimation error (forward-Euler observer, DESIGN.md "
            f"section 6.1) {what} for {where}: spectral radius {format_radius(rho, rate, h)} per step "
            f"(decay rate {rate:.4g} per model time) is not below (1 - discrete_margin)^h = {format_radius(thr, need, h)} "
            f"(discrete_margin = {m:g}); reduce h")

    radii = np.empty(len(F))
    rates = np.empty(len(F))
    for i, f in enumerate(F):
        radii[i], rates[i] = _radius_and_rate(np.linalg.eigvals(f), h)
        if not rates[i] > need:
            raise fail(f"rule {i + 1}", radii[i], rates[i])
    W, pts = _blend_weights()
    nus = np.linalg.eigvals(np.tensordot(W, F, axes=1))
    bmax, brate = -math.inf, math.inf
    for (sx, sy), nu in zip(pts, nus):
        rho, rate = _radius_and_rate(nu, h)
        if not rate > need:
            raise fail(f"the blend at sx = {sx:.3g}, sy = {sy:.3g}", rho, rate)
        bmax, brate = max(bmax, rho), min(brate, rate)
    kappa, note = _common_stein(F, h, solvers)
    return DiscreteCheck(h=h, margin=m, threshold=thr, rules=radii, rule_rates=rates, blends_max=bmax,
                         blends_rate=brate, blend_samples=len(pts), states=F.shape[1],
                         common_lyapunov=kappa is not None, contraction=kappa,
                         contraction_rate=None if kappa is None else -math.log(kappa) / h, lyapunov_note=note)


def format_radius(rho: float, rate: float, h: float) -> str:
    """A spectral radius for messages: near 1 as ``1 - 8.645e-05``, from the decay rate.

    Parameters
    ----------
    rho : float
        Spectral radius per step.
    rate : float
        Its decay rate ``-ln(rho)/h`` (which keeps the digits of 1 - rho for a tiny h).
    h : float
        Sample period.

    Returns
    -------
    str
    """
    if not math.isfinite(rho) or abs(rho - 1.0) > 1e-3:
        return f"{rho:.6g}"
    d = -math.expm1(-rate * h)  # 1 - rho
    return f"1 - {d:.4g}" if d >= 0 else f"1 + {-d:.4g}"


def float_build_problems(sp: "StepParams") -> tuple[str, ...]:
    """Why a float build's tsg_init() would reject these constants (empty: it accepts them).

    Rounds every field of the exported step constants to float32 and applies tsg_init()'s
    checks (csrc/tsg_ctrl.c): every entry finite (lambda and M included), h > 0, 0 <= ad <= 1,
    1/xmax^2 > 0, 1/ymax^2 > 0, lambda > 0 in force mode, alpha in (0, 1), beta > 1, u_max >= 0.

    Parameters
    ----------
    sp : StepParams

    Returns
    -------
    tuple of str
        One reason per failed check, naming the field and the value.
    """
    from .params import ACTUATION_FORCE, FIELDS, input_count

    out: list[str] = []
    f32: dict[str, np.ndarray] = {}
    with np.errstate(over="ignore", under="ignore"):
        for name in (*FIELDS, "lam", "M"):  # lam: a force design's lambda, M: the augmented DOB's gains (0 otherwise)
            v = np.asarray(getattr(sp, name), dtype=float)
            f32[name] = v.astype(np.float32)
            bad = np.atleast_1d(~np.isfinite(f32[name]) & np.isfinite(v))
            if np.any(bad):
                idx = tuple(int(i[0]) for i in np.nonzero(bad.reshape(v.shape))) if v.ndim else ()
                where = ("lambda" if name == "lam" else name) + "".join(f"[{i}]" for i in idx)
                out.append(f"{where} = {float(v[idx]):.6g} overflows to inf in float")
    scalar = {k: float(f32[k]) for k in ("h", "ad", "inv_xmax2", "inv_ymax2")}
    if not scalar["h"] > 0:
        out.append(f"h = {sp.h!r} rounds to {scalar['h']:g} in float (tsg_init needs h > 0)")
    if not 0.0 <= scalar["ad"] <= 1.0:
        out.append(f"ad = {sp.ad!r} is {scalar['ad']!r} in float, not in [0, 1]")
    for k, x in (("inv_xmax2", sp.inv_xmax2), ("inv_ymax2", sp.inv_ymax2)):
        if not scalar[k] > 0:
            out.append(f"{k} = 1/{k[4]}max^2 = {x!r} rounds to {scalar[k]:g} in float (tsg_init needs > 0)")
    if int(sp.actuation) == ACTUATION_FORCE:
        for j, x in enumerate(f32["lam"]):
            if not float(x) > 0:
                out.append(f"lambda[{j}] = {float(sp.lam[j])!r} rounds to {float(x):g} in float (tsg_init needs "
                           "lambda > 0)")
    nu = input_count(sp)  # force mode: entries 2, 3 are 0 and not used
    for j, (a, b) in enumerate(zip(f32["alpha"][:nu], f32["beta"][:nu])):
        if not 0.0 < float(a) < 1.0:
            out.append(f"alpha[{j}] = {float(sp.alpha[j])!r} rounds to {float(a)!r} in float, not in (0, 1)")
        if not float(b) > 1.0:
            out.append(f"beta[{j}] = {float(sp.beta[j])!r} rounds to {float(b)!r} in float, not > 1")
    for j, u in enumerate(f32["u_max"]):
        if float(u) < 0:  # pragma: no cover - the design check already requires u_max >= 0
            out.append(f"u_max[{j}] = {float(u)!r} < 0")
    return tuple(out)


def synthesize(design: Design, solvers: tuple[str, ...] = ("CLARABEL", "SCS")) -> SynthesisResult:
    """Synthesize (or take as given) and verify the observer gains of a design.

    Parameters
    ----------
    design : Design
    solvers : tuple of str
        cvxpy solver names, tried in order until one reports an optimal status.

    Returns
    -------
    SynthesisResult

    Raises
    ------
    SynthesisError
        The LMI problem is infeasible (the message names the rule and the
        constraint) or no solver reached an optimal status.
    VerificationError
        The gains place an eigenvalue of a rule or of a blend outside its region,
        no common-P certificate exists for given gains, or the sampled error at the
        design's h is not stable with the margin ``[timing].discrete_margin``
        (:func:`discrete_check`).
    DesignError
        A derived number of the design is not finite (normally caught by :func:`load_design`).
    """
    bad = model_problem(design.plant, design.xmax, design.ymax)  # load_design checks it; a Design built in code
    if bad is not None:
        raise DesignError(f"{design.source}: {bad[0]}: {bad[1]}")
    k = coefficients(design.plant)
    A = rule_matrices(k, design.xmax, design.ymax)
    augmented = design.dob.method == "augmented"
    # the matrices whose error dynamics the regions bound: A_i, C (4 states), or with the augmented
    # observer Aa_i = [[A_i, E], [0, 0]], Ca = [C, 0] (6 states, DESIGN.md section 4.1)
    Am, Cm = augmented_matrices(A) if augmented else (A, C)
    regions = design_regions(design)
    union = Region(min(r.a for r in regions), max(r.b for r in regions),
                   design.observer.max_radius, design.observer.min_damping)
    s4 = balancing(A)
    s = np.concatenate([s4, s4[2:] * augmented_scale(regions)]) if augmented else s4
    S, Si = np.diag(s), np.diag(1.0 / s)
    As = np.stack([Si @ Ai @ S for Ai in Am])
    Cs = Cm @ S
    given = None
    if design.observer.method != "lmi":
        given = np.array(design.observer.L, dtype=float)
        if augmented:
            given = np.concatenate([given, np.array(design.observer.M, dtype=float)], axis=1)
    _check_scaled_problem(design, s, As, regions, None if given is None else np.stack([Si @ Li for Li in given]),
                          Cm)
    margin = design.observer.margin
    rules = tuple(range(len(regions)))
    notes: list[str] = []

    if given is None:
        cp, prob, Pv, Ys, _ = _lmi_problem(As, Cs, regions, margin, design.observer.objective, rules)
        solver, dt, status = _solve(cp, prob, solvers)
        if status == cp.OPTIMAL_INACCURATE:
            notes.append(f"{solver} reported optimal_inaccurate; the exported gains are verified below")
        elif status != cp.OPTIMAL:
            if status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
                raise SynthesisError(f"{design.source}: LMI infeasible: "
                                     + _diagnose(As, Cs, regions, margin, solvers, None))
            raise SynthesisError(f"{design.source}: no solver reached an optimal status "
                                 f"(tried {', '.join(solvers)}; last status: {status})")
        Ps = np.asarray(Pv.value)
        Ps = 0.5 * (Ps + Ps.T)
        La = np.stack([S @ np.linalg.solve(Ps, np.asarray(Ys[i].value)) for i in rules])
        P = Si @ Ps @ Si
        certificate = "per-rule"
        eig = _verify_rules(Am, La, regions, Cm)
    else:
        La = given
        eig = _verify_rules(Am, La, regions, Cm)
        Ls = np.stack([Si @ Li for Li in La])
        certificate = ""
        dt = 0.0
        solver = solvers[0]
        for name, regs in (("per-rule", regions), ("union", [union] * len(regions))):
            cp, prob, Pv, _, _ = _lmi_problem(As, Cs, regs, margin, "feasibility", rules, gains=Ls)
            solver, t1, status = _solve(cp, prob, solvers)
            dt += t1
            if status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
                certificate = name
                Ps = np.asarray(Pv.value)
                P = Si @ (0.5 * (Ps + Ps.T)) @ Si
                break
            notes.append(f"no common P for the {name} strips ({status})")
        if not certificate:
            raise VerificationError(
                f"{design.source}: the given gains have no common Lyapunov matrix P, neither for "
                f"the per-rule strips nor for the union strip {union.describe()}: blends of the "
                "rules are not certified")
        if certificate == "union":
            notes.append(f"certificate holds for the union strip {union.describe()} only: "
                         "each rule is inside its own strip, but eq. (44) with one P does not hold")
    cert_regions = regions if certificate == "per-rule" else [union] * len(regions)
    margins = _check(Am, La, P, cert_regions, Cm)
    if not np.all(margins > 0):
        i = int(np.argmin(margins))
        raise VerificationError(f"{design.source}: rule {i + 1}: LMI slack {margins[i]:.3g} <= 0 in the "
                                f"original coordinates ({cert_regions[i].describe()}); the solver result "
                                "is not accurate enough to export")
    lo, hi, nblend = _blend_check(Am, La, union, Cm)
    L = La[:, :4]
    Mg = La[:, 4:] if augmented else None
    if Mg is not None:
        dob_eig = eig
        dc = np.array([augmented_dc_residual(A[i], L[i], Mg[i]) for i in rules])
    else:
        d = design.dob
        dob_eig = np.stack([np.sort_complex(np.linalg.eigvals(error_dob_matrix(A[i], L[i], d.T, d.zeta, d.delta,
                                                                               d.eps))) for i in rules])
        dc = np.array([dob_dc_residual(A[i], L[i], d.zeta, d.delta, d.eps) for i in rules])
    discrete = discrete_check(design, A, L, solvers, Mg)
    if not discrete.common_lyapunov:
        notes.append(f"discrete: no common Stein P at h = {design.h:g} ({discrete.lyapunov_note}); each rule and "
                     "every sampled blend is stable, but time-varying weights are not certified")
    from .params import step_params

    float_problems = float_build_problems(step_params(design, L, A, Mg))
    sm = design.smc
    return SynthesisResult(
        design=design, A=A, L=L, P=P, regions=regions, certificate=certificate, margins=margins,
        eigenvalues=eig, blend_re=(lo, hi), blend_samples=nblend,
        dob_eigenvalues=dob_eig, dob_dc_residual=dc, t_max=fixed_time_bound(sm.eta, sm.chi, sm.alpha, sm.beta),
        solver=solver, solver_version=_solver_version(solver), solve_time=dt,
        method=design.observer.method, notes=notes, discrete=discrete, float_problems=float_problems, M=Mg)


__all__ = ["STRICT", "SOLVER_OPTIONS", "DAMPING_MARGIN", "BLEND_GRID", "SOLVER_RANGE", "STEIN_COND", "Region",
           "DiscreteCheck", "SynthesisResult", "design_regions", "balancing", "quiet_solver", "dob_dc_residual",
           "augmented_scale", "augmented_dc_residual",
           "discrete_check", "format_radius", "float_build_problems", "synthesize"]
