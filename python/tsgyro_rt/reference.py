"""Numpy reference of the discrete step (DESIGN.md section 6).

Written from DESIGN.md, in the same arithmetic order as ``csrc/tsg_ctrl.c``, so
that the double build of the C core reproduces it bit for bit (IEEE-754 double,
no FMA contraction, the same libm ``pow``). Scalars are Python floats (IEEE
double) and powers go through :func:`math.pow`, which calls the C library's
``pow``: numpy's vectorized ``power`` may use other kernels and is not used here.

The arithmetic order, which C and Python share:

1. ``sx = y1*y1*inv_xmax2``, ``sy = y2*y2*inv_ymax2``, each clamped to 1 (flagged);
   ``w = [sx*sy, (1-sx)*sy, sx*(1-sy), (1-sx)*(1-sy)]``.
2. ``ey_l = y_l - xhat_l``.
3. For each row j: ``row_i = ((((A_i[j,0] xh0 + A_i[j,1] xh1) + A_i[j,2] xh2) + A_i[j,3] xh3)
   + L_i[j,0] ey0) + L_i[j,1] ey1``; ``f_j = (((0 + w1 row_1) + w2 row_2) + w3 row_3) + w4 row_4``;
   then ``f_3 += lhat_1``, ``f_4 += lhat_2``.
4. ``s_j = r_j - xh_j``; ``g = eta_j pow(|s|, alpha_j) + chi_j pow(|s|, beta_j)``;
   ``u_j = (v_j - f_j) + sign(s) g`` (0 for s = 0); clamp to +-u_max_j if u_max_j > 0.
5. ``xh_j <- xh_j + h (f_j + u_j)``; ``lhat_l <- ad lhat_l + bd ey_l``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import StepParams

STATUS_OK = 0x0000
STATUS_CLAMP_X = 0x0001
STATUS_CLAMP_Y = 0x0002
STATUS_SATURATED = 0x0004
STATUS_ERR_INPUT = 0x0100
STATUS_ERR_NUMERIC = 0x0200
STATUS_ERR_ARG = 0x0400
STATUS_ERR_MASK = 0xFF00


def switching(s: float, eta: float, chi: float, alpha: float, beta: float) -> float:
    """``eta sig^alpha(s) + chi sig^beta(s)`` with ``sig(0) = 0``, as the C core computes it."""
    if s == 0.0:
        return 0.0
    a = abs(s)
    g = eta * math.pow(a, alpha) + chi * math.pow(a, beta)
    return g if s > 0.0 else -g


@dataclass
class ReferenceController:
    """The discrete control law in Python, step for step the C core's twin.

    Parameters
    ----------
    params : StepParams
    xhat : ndarray, shape (4,), optional
        Initial estimate (default zero). ``lhat`` starts at zero.
    """

    params: StepParams
    xhat: np.ndarray | None = None
    lhat: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.reset(self.xhat)

    def reset(self, xhat0: np.ndarray | None = None) -> None:
        """Set the estimate (default zero) and clear the disturbance estimate."""
        self.xhat = np.zeros(4) if xhat0 is None else np.array(xhat0, dtype=float)
        self.lhat = np.zeros(2)

    def step(self, y: np.ndarray, r: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, int]:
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
        u : ndarray, shape (4,)
            Control input (zeros on an error status).
        status : int
            Bit set of ``STATUS_*``.
        """
        p = self.params
        y = [float(t) for t in y]
        r = [float(t) for t in r]
        v = [float(t) for t in v]
        if not all(math.isfinite(t) for t in y + r + v):
            return np.zeros(4), STATUS_ERR_INPUT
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
        w = (sx * sy, (1.0 - sx) * sy, sx * (1.0 - sy), (1.0 - sx) * (1.0 - sy))
        ey = (y[0] - xh[0], y[1] - xh[1])
        A = p.A.tolist()
        L = p.L.tolist()
        f = [0.0] * 4
        for j in range(4):
            acc = 0.0
            for i in range(4):
                a = A[i][j]
                lg = L[i][j]
                row = a[0] * xh[0] + a[1] * xh[1] + a[2] * xh[2] + a[3] * xh[3] + lg[0] * ey[0] + lg[1] * ey[1]
                acc = acc + w[i] * row
            f[j] = acc
        f[2] = f[2] + lh[0]
        f[3] = f[3] + lh[1]
        u = [0.0] * 4
        umax = p.u_max.tolist()
        for j in range(4):
            s = r[j] - xh[j]
            uj = (v[j] - f[j]) + switching(s, float(p.eta[j]), float(p.chi[j]),
                                           float(p.alpha[j]), float(p.beta[j]))
            if umax[j] > 0.0:
                if uj > umax[j]:
                    uj = umax[j]
                    st |= STATUS_SATURATED
                elif uj < -umax[j]:
                    uj = -umax[j]
                    st |= STATUS_SATURATED
            u[j] = uj
        xn = [xh[j] + p.h * (f[j] + u[j]) for j in range(4)]
        ln = [p.ad * lh[0] + p.bd * ey[0], p.ad * lh[1] + p.bd * ey[1]]
        if not all(math.isfinite(t) for t in u + xn + ln):
            return np.zeros(4), STATUS_ERR_NUMERIC
        self.xhat = np.array(xn)
        self.lhat = np.array(ln)
        return np.array(u), st

    def run(self, Y: np.ndarray, R: np.ndarray, V: np.ndarray) -> dict[str, np.ndarray]:
        """Run many steps; same outputs as :meth:`tsgyro_rt.controller.Controller.run`."""
        n = len(Y)
        out = {"u": np.zeros((n, 4)), "xhat": np.zeros((n, 4)), "lhat": np.zeros((n, 2)),
               "status": np.zeros(n, dtype=np.uint32)}
        for k in range(n):
            u, st = self.step(Y[k], R[k], V[k])
            out["u"][k] = u
            out["xhat"][k] = self.xhat
            out["lhat"][k] = self.lhat
            out["status"][k] = st
        return out
