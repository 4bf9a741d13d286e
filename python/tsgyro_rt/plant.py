"""Nonlinear gyroscope plant (DESIGN.md section 1) integrated with RK4 (numpy reference).

u is held over the control period (ZOH); the disturbance is a function of time
evaluated at the RK4 stage times; the period is split into ``substeps`` RK4 steps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .model import Coefficients, nonlinear_rhs as rhs

Disturbance = Callable[[float], np.ndarray]


@dataclass(frozen=True)
class Plant:
    """The nonlinear gyroscope with its own (possibly perturbed) coefficients.

    Parameters
    ----------
    coef : Coefficients
    substeps : int
        RK4 steps per control period.
    """

    coef: Coefficients
    substeps: int = 4

    def advance(self, X: np.ndarray, u: np.ndarray, t: float, h: float, dist: Disturbance) -> np.ndarray:
        """State after one control period [t, t+h] with u held constant.

        Parameters
        ----------
        X : ndarray, shape (4,)
        u : ndarray, shape (4,)
        t : float
            Start of the period.
        h : float
            Control period.
        dist : callable
            ``dist(t) -> [dx, dy]``.

        Returns
        -------
        ndarray, shape (4,)
        """
        dt = h / self.substeps
        k = self.coef
        x = np.array(X, dtype=float)
        for i in range(self.substeps):
            t0 = t + i * dt
            d0, dm, d1 = dist(t0), dist(t0 + 0.5 * dt), dist(t0 + dt)
            k1 = rhs(k, x, u, d0)
            k2 = rhs(k, x + 0.5 * dt * k1, u, dm)
            k3 = rhs(k, x + 0.5 * dt * k2, u, dm)
            k4 = rhs(k, x + dt * k3, u, d1)
            x = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return x


__all__ = ["Plant"]
