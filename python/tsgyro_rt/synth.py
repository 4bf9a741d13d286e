"""LMI synthesis and verification of the T-S observer gains (DESIGN.md section 3).

One common ``P = P^T > 0`` and ``Y_i = P L_i`` such that for every rule i

    He(P A_i - Y_i C) + 2 a_i P < 0,     He(P A_i - Y_i C) + 2 b_i P > 0,

optionally intersected with a disk ``|lambda| < r`` and a conic sector of minimum
damping (Chilali & Gahinet 1996). The solve runs in balanced coordinates
(power-of-two state scaling, exact), with Clarabel first and SCS as fallback; the
gains that will be exported are then verified in the original coordinates.
"""

from __future__ import annotations

import importlib.metadata
import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from .design import Design
from .errors import SynthesisError, VerificationError
from .model import C, E, coefficients, error_dob_matrix, fixed_time_bound, rule_matrices, weights_from_fractions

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
class SynthesisResult:
    """Verified observer gains and everything the report and the header need.

    Attributes
    ----------
    design : Design
    A : ndarray, shape (4, 4, 4)
        Rule matrices.
    L : ndarray, shape (4, 4, 2)
        Observer gains, standard sign (xhat' = ... + L (y - C xhat)).
    P : ndarray, shape (4, 4)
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
    eigenvalues : ndarray, shape (4, 4), complex
        Eigenvalues of A_i - L_i C, sorted.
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


def _solve(cp, prob, solvers: tuple[str, ...]) -> tuple[str, float, str]:  # type: ignore[no-untyped-def]
    """Solve with the first solver that reaches an optimal status; return (solver, time, status).

    ``optimal_inaccurate`` counts as a candidate only when no solver reaches
    ``optimal``; the a-posteriori verification then decides whether it is exported.
    """
    import warnings

    t0 = time.perf_counter()
    status = "not run"
    best: tuple[str, str] | None = None
    for s in solvers:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "solution may be inaccurate": we verify
                prob.solve(solver=s, **SOLVER_OPTIONS.get(s, {}))
            status = prob.status
        except cp.error.SolverError as exc:
            status = f"solver error: {exc}"
            continue
        if status == cp.OPTIMAL:
            return s, time.perf_counter() - t0, status
        if status == cp.OPTIMAL_INACCURATE and best is None:
            best = (s, status)
            if s != solvers[-1]:
                continue
    if best is not None:
        if best[0] != solvers[-1]:  # re-solve with the inaccurate-but-usable solver to restore its values
            prob.solve(solver=best[0], **SOLVER_OPTIONS.get(best[0], {}))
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


def _check(A: np.ndarray, L: np.ndarray, P: np.ndarray, regions: list[Region]) -> np.ndarray:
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
        M = P @ (A[i] - L[i] @ C)
        he = M + M.T
        s1 = np.linalg.eigvalsh(Pih @ -(he + 2 * reg.a * P) @ Pih).min()
        s2 = np.linalg.eigvalsh(Pih @ (he + 2 * reg.b * P) @ Pih).min()
        out[i] = 0.5 * min(s1, s2)
    return out


def _blend_check(A: np.ndarray, L: np.ndarray, region: Region) -> tuple[float, float, int]:
    """Eigenvalues of reachable convex blends sum_i w_i (A_i - L_i C) on a (sx, sy) grid."""
    acl = A - L @ C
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


def _verify_rules(A: np.ndarray, L: np.ndarray, regions: list[Region]) -> np.ndarray:
    eig = np.empty((len(regions), A.shape[1]), dtype=complex)
    for i, reg in enumerate(regions):
        lam = np.linalg.eigvals(A[i] - L[i] @ C)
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
    return float(np.linalg.norm(np.linalg.inv(np.eye(2) + (delta * eps / zeta) * G0), 2))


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
        or no common-P certificate exists for given gains.
    """
    k = coefficients(design.plant)
    A = rule_matrices(k, design.xmax, design.ymax)
    regions = design_regions(design)
    union = Region(min(r.a for r in regions), max(r.b for r in regions),
                   design.observer.max_radius, design.observer.min_damping)
    s = balancing(A)
    S, Si = np.diag(s), np.diag(1.0 / s)
    As = np.stack([Si @ Ai @ S for Ai in A])
    Cs = C @ S
    margin = design.observer.margin
    rules = tuple(range(len(regions)))
    notes: list[str] = []

    if design.observer.method == "lmi":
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
        L = np.stack([S @ np.linalg.solve(Ps, np.asarray(Ys[i].value)) for i in rules])
        P = Si @ Ps @ Si
        certificate = "per-rule"
        eig = _verify_rules(A, L, regions)
    else:
        L = np.array(design.observer.L, dtype=float)
        eig = _verify_rules(A, L, regions)
        Ls = np.stack([Si @ Li for Li in L])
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
    margins = _check(A, L, P, cert_regions)
    if not np.all(margins > 0):
        i = int(np.argmin(margins))
        raise VerificationError(f"{design.source}: rule {i + 1}: LMI slack {margins[i]:.3g} <= 0 in the "
                                f"original coordinates ({cert_regions[i].describe()}); the solver result "
                                "is not accurate enough to export")
    lo, hi, nblend = _blend_check(A, L, union)
    d = design.dob
    dob_eig = np.stack([np.sort_complex(np.linalg.eigvals(error_dob_matrix(A[i], L[i], d.T, d.zeta, d.delta, d.eps)))
                        for i in rules])
    dc = np.array([dob_dc_residual(A[i], L[i], d.zeta, d.delta, d.eps) for i in rules])
    sm = design.smc
    return SynthesisResult(
        design=design, A=A, L=L, P=P, regions=regions, certificate=certificate, margins=margins,
        eigenvalues=eig, blend_re=(lo, hi), blend_samples=nblend,
        dob_eigenvalues=dob_eig, dob_dc_residual=dc, t_max=fixed_time_bound(sm.eta, sm.chi, sm.alpha, sm.beta),
        solver=solver, solver_version=_solver_version(solver), solve_time=dt,
        method=design.observer.method, notes=notes)
