"""Shared fixtures: paths, the paper designs (synthesized once per session)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
GAINS = ROOT / "gains"
CSRC = ROOT / "csrc"


@pytest.fixture(scope="session", autouse=True)
def _build_cache(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Run-time C builds go to a fresh cache for the session (hermetic tests)."""
    os.environ["TSGYRO_RT_CACHE"] = str(tmp_path_factory.mktemp("tsg-cache"))


@pytest.fixture(scope="session")
def case1():
    """Synthesis result of gains/paper_case1.toml."""
    from tsgyro_rt.design import load_design
    from tsgyro_rt.synth import synthesize

    return synthesize(load_design(GAINS / "paper_case1.toml"))


@pytest.fixture(scope="session")
def printed():
    """Verification result of the paper's printed gains (gains/paper_printed.toml)."""
    from tsgyro_rt.design import load_design
    from tsgyro_rt.synth import synthesize

    return synthesize(load_design(GAINS / "paper_printed.toml"))


@pytest.fixture(scope="session")
def case1_params(case1):
    """Step constants of paper case 1."""
    from tsgyro_rt.params import from_synthesis

    return from_synthesis(case1)


def paper_reference(t):
    """x_r = sin(4.17 t), y_r = 1.2 sin(5.11 t) and their derivatives (DESIGN.md section 7)."""
    import numpy as np

    t = np.asarray(t, dtype=float)
    return np.stack([np.sin(4.17 * t), 1.2 * np.sin(5.11 * t),
                     4.17 * np.cos(4.17 * t), 1.2 * 5.11 * np.cos(5.11 * t)], axis=-1)


def closed_loop_trace(params, n, x0=(0.005, 0.015, 0.0, 0.0)):
    """Inputs (y, r, v) of n steps of the paper case-1 closed loop, run with the numpy reference.

    Returns
    -------
    Y (n, 2), R (n, 4), V (n, 4) : ndarray
    """
    import numpy as np

    from tsgyro_rt.model import coefficients
    from tsgyro_rt.design import load_design
    from tsgyro_rt.plant import Plant
    from tsgyro_rt.reference import ReferenceController

    h = params.h
    k = coefficients(load_design(GAINS / "paper_case1.toml").plant)
    plant = Plant(k)
    ref = ReferenceController(params)
    ref.reset(np.array(x0))
    R_all = paper_reference(np.arange(n + 1) * h)
    V = (R_all[1:] - R_all[:-1]) / h
    R = R_all[:-1]

    def dist(t):
        return np.array([np.sin(2 * np.pi * t), 1.5 * np.sin(2.75 * np.pi * t)])

    X = np.array(x0, dtype=float)
    Y = np.zeros((n, 2))
    for kk in range(n):
        Y[kk] = X[:2]
        u, _ = ref.step(Y[kk], R[kk], V[kk])
        X = plant.advance(X, u, kk * h, h, dist)
    return Y, R, V


@pytest.fixture(scope="session")
def case1_trace(case1_params):
    """2,000 steps of closed-loop inputs of paper case 1 (numpy reference + RK4 plant)."""
    return closed_loop_trace(case1_params, 2000)
