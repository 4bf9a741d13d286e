"""Numpy reference of the discrete step (DESIGN.md section 6).

Written from DESIGN.md, in the same arithmetic order as ``csrc/tsg_ctrl.c``, so
that the double build of the C core reproduces it bit for bit (IEEE-754 double,
no FMA contraction, the same libm ``exp2``/``log2``/``sqrt``). Scalars are Python
floats (IEEE double); :func:`math.exp2`, :func:`math.log2` and :func:`math.sqrt`
call the C library's functions (numpy's vectorized kernels may differ and are not
used here).

Constants derived once from the parameters (:func:`blend_plan`, the C core's
``tsg_plan_t`` computed by ``tsg_init``):

- the T-S blend is bilinear in the premises: ``sum_i w_i M_i = M_4 + sx Mx + sy My
  + sx sy Mxy`` with ``Mx = M_3 - M_4``, ``My = M_2 - M_4``, ``Mxy = (M_1 - M_2) -
  (M_3 - M_4)``, for M = A and M = L; the entries of A with ``(Mx, My, Mxy) != 0``
  (those that differ between rules) are listed in row-major order;
- each exponent e of ``|s|^e`` that is a multiple of 1/8 in (0, 4) whose product
  form has at most 4 factors (``q`` copies of ``|s|``, then ``|s|^(1/2)``,
  ``|s|^(1/4)``, ``|s|^(1/8)`` for the set bits of ``8e - 8q``) is evaluated as that
  product; any other e as ``exp2(e log2|s|)``.

The arithmetic order, which C and Python share:

1. ``sx = y1*y1*inv_xmax2``, ``sy = y2*y2*inv_ymax2``, each clamped to 1 (flagged);
   ``sxy = sx*sy``; ``ey_l = y_l - xhat_l``.
2. Switching term of each state j: ``s = r_j - xh_j``; 0 if ``s == 0``; else with
   ``F = [1, |s|, sqrt|s|, sqrt(sqrt|s|), sqrt(sqrt(sqrt|s|))]`` (the roots a plan
   needs) and ``lg = log2|s|`` (if an exponent needs it):
   ``p_e = ((F[i0] F[i1]) F[i2]) F[i3]`` or ``exp2(e lg)``;
   ``g = eta_j p_alpha + chi_j p_beta``, negated for s < 0.
3. For each row j: ``f_j = 0``; for each listed entry (j, k) of A:
   ``f_j = f_j + ((sx cx + sy cy) + sxy cxy) xh_k``; then
   ``lb_l = ((L_4[j,l] + sx Lx[j,l]) + sy Ly[j,l]) + sxy Lxy[j,l]`` and
   ``f_j = (((((f_j + A_4[j,0] xh0) + A_4[j,1] xh1) + A_4[j,2] xh2) + A_4[j,3] xh3)
   + lb_0 ey0) + lb_1 ey1``; then ``f_3 += lhat_1``, ``f_4 += lhat_2``.
4. ``u_j = (v_j - f_j) + g_j``; clamp to +-u_max_j if u_max_j > 0.
5. ``xh_j <- xh_j + h (f_j + u_j)``; ``lhat_l <- ad lhat_l + bd ey_l``.

Force mode (``actuation = 1``, DESIGN.md section 6.2), two inputs j = 0, 1 (x, y):

2'. ``sigma_j = (r_{j+2} - xh_{j+2}) + lam_j (r_j - xh_j)``; ``g_j`` as in 2 with
    ``s = sigma_j`` and the constants eta_j, chi_j, alpha_j, beta_j.
3'. f as in 3.
4'. ``u_j = ((v_{j+2} - f_{j+2}) + lam_j (v_j - f_j)) + g_j``; clamp as in 4.
5'. ``xh_j <- xh_j + h f_j`` and ``xh_{j+2} <- xh_{j+2} + h (f_{j+2} + u_j)``; lhat as in 5.

Augmented DOB (``dob_method = 1``, DESIGN.md section 4.1; with either actuation mode), the
disturbance estimate dhat kept in ``lhat``: steps 1 to 4 (or 1 to 4') unchanged, then

5''. xhat as in 5 (or 5'); ``mb_lc = ((M_4[l,c] + sx Mx[l,c]) + sy My[l,c]) + sxy Mxy[l,c]``
     (M blended as L) and ``lhat_l <- lhat_l + h ((mb_l0 ey0) + (mb_l1 ey1))``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .fastmath import fast_pow2f_scalar
from .params import ACTUATION_FORCE, DOB_AUGMENTED, StepParams, input_count

STATUS_OK = 0x0000
STATUS_CLAMP_X = 0x0001
STATUS_CLAMP_Y = 0x0002
STATUS_SATURATED = 0x0004
STATUS_ERR_INPUT = 0x0100
STATUS_ERR_NUMERIC = 0x0200
STATUS_ERR_ARG = 0x0400
STATUS_ERR_MASK = 0xFF00


def power_plan(e: float) -> tuple[int, int, int, int] | None:
    """Factor indices of ``|s|^e`` into ``[1, |s|, |s|^(1/2), |s|^(1/4), |s|^(1/8)]``, or None.

    None means ``exp2(e log2|s|)``; as ``tsg_plan_power`` in the C core.
    """
    if not (0.0 < e < 4.0):
        return None
    n8 = e * 8.0
    n = int(n8)
    if float(n) != n8:
        return None
    idx = [1] * (n >> 3)
    for bit, factor in ((4, 2), (2, 3), (1, 4)):
        if n & bit:
            if len(idx) == 4:
                return None
            idx.append(factor)
    idx += [0] * (4 - len(idx))
    return (idx[0], idx[1], idx[2], idx[3])


def _roots(idx: tuple[int, int, int, int] | None) -> int:
    return max(idx) - 1 if idx is not None and max(idx) >= 2 else 0


def switching(s: float, eta: float, chi: float, alpha: float, beta: float,
              plans: tuple[tuple[int, int, int, int] | None, tuple[int, int, int, int] | None] | None = None,
              fast_pow: bool = False) -> float:
    """``eta sig^alpha(s) + chi sig^beta(s)`` with ``sig(0) = 0``, as the C core computes it.

    ``plans`` are :func:`power_plan` of alpha and beta (computed here when not given).
    With ``fast_pow`` the exponents that are not products of roots take the powers of
    a core built with ``-DTSG_FAST_POW``: :func:`tsgyro_rt.fastmath.fast_pow2f_scalar`
    of the float-rounded |s|, alpha, beta, used as they are.
    """
    if s == 0.0:
        return 0.0
    ia, ib = (power_plan(alpha), power_plan(beta)) if plans is None else plans
    a = abs(s)
    fac = [1.0, a, 1.0, 1.0, 1.0]
    roots = max(_roots(ia), _roots(ib))
    for k in range(roots):
        fac[2 + k] = math.sqrt(fac[1 + k])
    if fast_pow:
        fa, fb = fast_pow2f_scalar(a, alpha, beta) if ia is None or ib is None else (1.0, 1.0)
        pa = float(fa) if ia is None else ((fac[ia[0]] * fac[ia[1]]) * fac[ia[2]]) * fac[ia[3]]
        pb = float(fb) if ib is None else ((fac[ib[0]] * fac[ib[1]]) * fac[ib[2]]) * fac[ib[3]]
    else:
        lg = math.log2(a) if ia is None or ib is None else 0.0
        pa = math.exp2(alpha * lg) if ia is None else ((fac[ia[0]] * fac[ia[1]]) * fac[ia[2]]) * fac[ia[3]]
        pb = math.exp2(beta * lg) if ib is None else ((fac[ib[0]] * fac[ib[1]]) * fac[ib[2]]) * fac[ib[3]]
    g = eta * pa + chi * pb
    return g if s > 0.0 else -g


@dataclass(frozen=True)
class BlendPlan:
    """Bilinear blend coefficients of the rule matrices (the C core's ``tsg_plan_t``).

    Attributes
    ----------
    a_entries : tuple of (row, col, cx, cy, cxy)
        Entries of A that differ between rules, row-major.
    l_c : list
        ``[Lx, Ly, Lxy]`` as nested lists, each 4 x 2.
    m_c : list
        ``[Mx, My, Mxy]`` of the augmented DOB's gains M, nested lists, each 2 x 2.
    """

    a_entries: tuple[tuple[int, int, float, float, float], ...]
    l_c: list[list[list[float]]]
    m_c: list[list[list[float]]]


def blend_plan(params: StepParams) -> BlendPlan:
    """Derive the blend plan as ``tsg_init`` does (same double operations)."""
    A = params.A.tolist()
    L = params.L.tolist()
    entries = []
    for j in range(4):
        for k in range(4):
            cx = A[2][j][k] - A[3][j][k]
            cy = A[1][j][k] - A[3][j][k]
            cxy = (A[0][j][k] - A[1][j][k]) - cx
            if cx != 0.0 or cy != 0.0 or cxy != 0.0:
                entries.append((j, k, cx, cy, cxy))
    lx = [[L[2][j][k] - L[3][j][k] for k in range(2)] for j in range(4)]
    ly = [[L[1][j][k] - L[3][j][k] for k in range(2)] for j in range(4)]
    lxy = [[(L[0][j][k] - L[1][j][k]) - lx[j][k] for k in range(2)] for j in range(4)]
    M = params.M.tolist()
    mx = [[M[2][j][k] - M[3][j][k] for k in range(2)] for j in range(2)]
    my = [[M[1][j][k] - M[3][j][k] for k in range(2)] for j in range(2)]
    mxy = [[(M[0][j][k] - M[1][j][k]) - mx[j][k] for k in range(2)] for j in range(2)]
    return BlendPlan(tuple(entries), [lx, ly, lxy], [mx, my, mxy])


@dataclass
class ReferenceController:
    """The discrete control law in Python, step for step the C core's twin.

    Parameters
    ----------
    params : StepParams
    xhat : ndarray, shape (4,), optional
        Initial estimate (default zero). ``lhat`` starts at zero.
    fast_pow : bool
        Emulate a core built with ``-DTSG_FAST_POW`` (see :func:`switching`).
    """

    params: StepParams
    xhat: np.ndarray | None = None
    lhat: np.ndarray | None = None
    fast_pow: bool = False

    def __post_init__(self) -> None:
        from .params import check_params

        check_params(self.params)
        self._plan = blend_plan(self.params)
        self._nu = input_count(self.params)
        self._force = int(self.params.actuation) == ACTUATION_FORCE
        self._augmented = int(self.params.dob_method) == DOB_AUGMENTED
        self._powers = [(power_plan(float(a)), power_plan(float(b)))
                        for a, b in zip(self.params.alpha[:self._nu], self.params.beta[:self._nu])]
        self.reset(self.xhat)

    def reset(self, xhat0: np.ndarray | None = None) -> None:
        """Set the estimate (default zero) and clear the disturbance estimate."""
        self.xhat = np.zeros(4) if xhat0 is None else np.array(xhat0, dtype=float)
        self.lhat = np.zeros(2)

    def step(self, y: Any, r: Any, v: Any) -> tuple[np.ndarray, int]:
        """One control period.

        Parameters
        ----------
        y : array_like, shape (2,)
            Measured positions.
        r : array_like, shape (4,)
            Reference state.
        v : array_like, shape (4,)
            Reference rate.

        Returns
        -------
        u : ndarray, shape (nu,)
            Control input (zeros on an error status): 4 entries in paper mode, the 2 forces
            in force mode.
        status : int
            Bit set of ``STATUS_*``.
        """
        from .params import real_vector

        p = self.params
        y = [float(t) for t in real_vector(y, "y", 2)]
        r = [float(t) for t in real_vector(r, "r", 4)]
        v = [float(t) for t in real_vector(v, "v", 4)]
        if not all(math.isfinite(t) for t in y + r + v):
            return np.zeros(self._nu), STATUS_ERR_INPUT
        st = STATUS_OK
        xh = [float(t) for t in self.xhat]  # type: ignore[union-attr]
        lh = [float(t) for t in self.lhat]  # type: ignore[union-attr]
        sx = y[0] * y[0] * p.inv_xmax2
        sy = y[1] * y[1] * p.inv_ymax2
        if sx > 1.0:
            sx = 1.0
            st |= STATUS_CLAMP_X
        if sy > 1.0:
            sy = 1.0
            st |= STATUS_CLAMP_Y
        sxy = sx * sy
        ey = (y[0] - xh[0], y[1] - xh[1])
        nu = self._nu
        if self._force:
            lam = [float(t) for t in p.lam]
            sv = [(r[j + 2] - xh[j + 2]) + lam[j] * (r[j] - xh[j]) for j in range(2)]
        else:
            lam = [0.0, 0.0]
            sv = [r[j] - xh[j] for j in range(4)]
        g = [switching(sv[j], float(p.eta[j]), float(p.chi[j]), float(p.alpha[j]), float(p.beta[j]),
                       self._powers[j], self.fast_pow) for j in range(nu)]
        plan = self._plan
        A4 = p.A[3].tolist()
        L4 = p.L[3].tolist()
        lx, ly, lxy = plan.l_c
        f = [0.0] * 4
        for j, k, cx, cy, cxy in plan.a_entries:
            f[j] = f[j] + ((sx * cx + sy * cy) + sxy * cxy) * xh[k]
        for j in range(4):
            a = A4[j]
            lb0 = ((L4[j][0] + sx * lx[j][0]) + sy * ly[j][0]) + sxy * lxy[j][0]
            lb1 = ((L4[j][1] + sx * lx[j][1]) + sy * ly[j][1]) + sxy * lxy[j][1]
            f[j] = (((((f[j] + a[0] * xh[0]) + a[1] * xh[1]) + a[2] * xh[2]) + a[3] * xh[3]) + lb0 * ey[0]) + lb1 * ey[1]
        f[2] = f[2] + lh[0]
        f[3] = f[3] + lh[1]
        u = [0.0] * nu
        umax = p.u_max.tolist()
        for j in range(nu):
            uj = ((v[j + 2] - f[j + 2]) + lam[j] * (v[j] - f[j])) + g[j] if self._force else (v[j] - f[j]) + g[j]
            if umax[j] > 0.0:
                if uj > umax[j]:
                    uj = umax[j]
                    st |= STATUS_SATURATED
                elif uj < -umax[j]:
                    uj = -umax[j]
                    st |= STATUS_SATURATED
            u[j] = uj
        if self._force:
            xn = [xh[0] + p.h * f[0], xh[1] + p.h * f[1], xh[2] + p.h * (f[2] + u[0]), xh[3] + p.h * (f[3] + u[1])]
        else:
            xn = [xh[j] + p.h * (f[j] + u[j]) for j in range(4)]
        if self._augmented:  # dhat+ = dhat + h sum_i w_i M_i ey
            M4 = p.M[3].tolist()
            mx, my, mxy = plan.m_c
            mb = [[((M4[m][c] + sx * mx[m][c]) + sy * my[m][c]) + sxy * mxy[m][c] for c in range(2)]
                  for m in range(2)]
            ln = [lh[m] + p.h * (mb[m][0] * ey[0] + mb[m][1] * ey[1]) for m in range(2)]
        else:
            ln = [p.ad * lh[0] + p.bd * ey[0], p.ad * lh[1] + p.bd * ey[1]]
        if not all(math.isfinite(t) for t in u + xn + ln):
            return np.zeros(nu), STATUS_ERR_NUMERIC
        self.xhat = np.array(xn)
        self.lhat = np.array(ln)
        return np.array(u), st

    def run(self, Y: np.ndarray, R: np.ndarray, V: np.ndarray) -> dict[str, np.ndarray]:
        """Run many steps; same outputs as :meth:`tsgyro_rt.controller.Controller.run`."""
        n = len(Y)
        out: dict[str, np.ndarray] = {"u": np.zeros((n, self._nu)), "xhat": np.zeros((n, 4)), "lhat": np.zeros((n, 2)),
                                      "status": np.zeros(n, dtype=np.uint32)}
        for k in range(n):
            u, st = self.step(Y[k], R[k], V[k])
            out["u"][k] = u
            out["xhat"][k] = self.xhat
            out["lhat"][k] = self.lhat
            out["status"][k] = st
        return out


__all__ = ["STATUS_OK", "STATUS_CLAMP_X", "STATUS_CLAMP_Y", "STATUS_SATURATED", "STATUS_ERR_INPUT",
           "STATUS_ERR_NUMERIC", "STATUS_ERR_ARG", "STATUS_ERR_MASK", "power_plan", "switching", "BlendPlan",
           "blend_plan", "ReferenceController"]
