"""Reference signals, disturbances and the paper's scenarios (DESIGN.md section 7).

Only what the step replay and the golden vectors need lives here so far: the
paper's sinusoidal reference and disturbances, and a closed loop of the numpy
reference step around the RK4 plant that records realistic step inputs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import Coefficients
from .params import StepParams
from .plant import Plant
from .reference import ReferenceController


def paper_reference(t: np.ndarray) -> np.ndarray:
    """X_r(t) = [sin(4.17 t), 1.2 sin(5.11 t), and their derivatives].

    Parameters
    ----------
    t : array_like
        Times, model units.

    Returns
    -------
    ndarray, shape t.shape + (4,)
    """
    t = np.asarray(t, dtype=float)
    return np.stack([np.sin(4.17 * t), 1.2 * np.sin(5.11 * t),
                     4.17 * np.cos(4.17 * t), 1.2 * 5.11 * np.cos(5.11 * t)], axis=-1)


@dataclass(frozen=True)
class SineDisturbance:
    """d(t) = [ax sin(wx t), ay sin(wy t)]."""

    ax: float
    wx: float
    ay: float
    wy: float

    def __call__(self, t: float) -> np.ndarray:
        """Disturbance forces at time t."""
        return np.array([self.ax * np.sin(self.wx * t), self.ay * np.sin(self.wy * t)])


#: Paper case 1: dx = sin(2 pi t), dy = 1.5 sin(2.75 pi t).
CASE1_DISTURBANCE = SineDisturbance(1.0, 2 * np.pi, 1.5, 2.75 * np.pi)
#: Paper case 1 initial state (plant and estimate).
CASE1_X0 = np.array([0.005, 0.015, 0.0, 0.0])


def discrete_rate(R: np.ndarray, h: float) -> np.ndarray:
    """v_k = (r_{k+1} - r_k)/h for k = 0..n-1 from n+1 reference samples."""
    return (R[1:] - R[:-1]) / h


def reference_closed_loop(params: StepParams, coef: Coefficients, n: int, x0: np.ndarray = CASE1_X0,
                          dist: SineDisturbance = CASE1_DISTURBANCE, substeps: int = 4
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step inputs of n periods of the closed loop: numpy reference step around the RK4 plant.

    Parameters
    ----------
    params : StepParams
    coef : Coefficients
        Plant coefficients.
    n : int
        Number of control periods.
    x0 : ndarray, shape (4,)
        Initial plant state and estimate.
    dist : SineDisturbance
    substeps : int
        RK4 steps per period.

    Returns
    -------
    Y : ndarray, shape (n, 2)
    R, V : ndarray, shape (n, 4)
        Measurements, references and discrete reference rates fed to the step.
    """
    h = params.h
    plant = Plant(coef, substeps)
    ref = ReferenceController(params)
    ref.reset(np.array(x0, dtype=float))
    R_all = paper_reference(np.arange(n + 1) * h)
    V = discrete_rate(R_all, h)
    R = R_all[:-1]
    X = np.array(x0, dtype=float)
    Y = np.zeros((n, 2))
    for k in range(n):
        Y[k] = X[:2]
        u, _ = ref.step(Y[k], R[k], V[k])
        X = plant.advance(X, u, k * h, h, dist)
    return Y, R, V
