"""The force-mode law of the numpy reference against the closed-form facts of DESIGN.md 6.2.

A closed loop of paper case 1's plant (RK4) with the two-force law: the exact sigma recursion
with the discrete rate (and its failure with the analytic rate), the position-error identity and
the floor bound derived from it.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import GAINS
from tsgyro_rt.errors import TsgError
from tsgyro_rt.params import ACTUATION_FORCE, check_params, input_count, plant_input
from tsgyro_rt.reference import ReferenceController, switching

LAM = 50.0
T_END = 0.3


def force_params(p):
    """Paper case 1's constants with the force law: lambda 50, the paper's entries 3 and 4 as x and y."""
    return p.with_(actuation=ACTUATION_FORCE, lam=np.array([LAM, LAM]), eta=np.array([20.0, 30.0, 0.0, 0.0]),
                   chi=np.array([15.0, 20.0, 0.0, 0.0]), alpha=np.array([0.75, 0.875, 0.0, 0.0]),
                   beta=np.array([1.25, 1.5, 0.0, 0.0]))


def closed_loop(fp, rate: str = "discrete", t_end: float = T_END):
    """Reference step around the RK4 plant of case 1; returns the time series of the loop."""
    from tsgyro_rt.design import load_design
    from tsgyro_rt.model import coefficients
    from tsgyro_rt.plant import Plant
    from tsgyro_rt.scenario import CASE1_DISTURBANCE, CASE1_X0, discrete_rate, paper_reference



    h = fp.h
    n = int(round(t_end / h))
    plant = Plant(coefficients(load_design(GAINS / "paper_case1.toml").plant), 2)
    ref = ReferenceController(fp)
    ref.reset(CASE1_X0)
    t = np.arange(n + 1) * h
    R = paper_reference(t)
    if rate == "discrete":
        V = discrete_rate(R, h)
    else:  # the analytic derivative of the reference of DESIGN.md section 7
        V = np.stack([np.cos(4.17 * t) * 4.17, 1.2 * 5.11 * np.cos(5.11 * t), -4.17 ** 2 * np.sin(4.17 * t),
                      -1.2 * 5.11 ** 2 * np.sin(5.11 * t)], axis=1)[:-1]
    X = CASE1_X0.copy()
    XH = np.zeros((n + 1, 4))
    XT = np.zeros((n + 1, 4))
    Y = np.zeros((n, 2))
    U = np.zeros((n, 2))
    XH[0] = CASE1_X0
    XT[0] = X
    for k in range(n):
        Y[k] = X[:2]
        u, st = ref.step(Y[k], R[k], V[k])
        assert st & 0xFF00 == 0
        U[k] = u
        X = plant.advance(X, plant_input(fp, u), k * h, h, CASE1_DISTURBANCE)
        XH[k + 1] = ref.xhat
        XT[k + 1] = X
    sigma = (R[:, 2:] - XH[:, 2:]) + LAM * (R[:, :2] - XH[:, :2])
    return {"h": h, "n": n, "R": R, "V": V, "Y": Y, "U": U, "XH": XH, "XT": XT, "sigma": sigma}


@pytest.fixture(scope="module")
def fparams(case1_params):
    return force_params(case1_params)


@pytest.fixture(scope="module")
def loop(fparams):
    return closed_loop(fparams)


def _g(fp, s, j):
    return switching(float(s), float(fp.eta[j]), float(fp.chi[j]), float(fp.alpha[j]), float(fp.beta[j]))


def test_force_step_has_two_inputs(fparams, loop):
    assert input_count(fparams) == 2
    ref = ReferenceController(fparams)
    assert ref.run(loop["Y"][:5], loop["R"][:5], loop["V"][:5])["u"].shape == (5, 2)
    u, st = ref.step([np.nan, 0.0], loop["R"][0], loop["V"][0])
    assert st == 0x0100 and u.shape == (2,) and not u.any()


def test_sigma_recursion_exact_with_discrete_rate(fparams, loop):
    """sigma_{k+1} = sigma_k - h (eta sig^alpha + chi sig^beta)(sigma_k) to ~1e-14 (double)."""
    h, sig = loop["h"], loop["sigma"]
    worst = 0.0
    for j in range(2):
        pred = np.array([s - h * _g(fparams, s, j) for s in sig[:-1, j]])
        worst = max(worst, float(np.max(np.abs(sig[1:, j] - pred))))
    assert worst < 1e-13
    assert worst > 0.0  # rounding is there: the test compares two computations, not one
    # the fixed-time law drove sigma to the rounding level
    k = int(0.27 / h)
    assert np.max(np.abs(sig[k:])) < 1e-10


def test_sigma_recursion_only_approximate_with_analytic_rate(fparams):
    lp = closed_loop(fparams, rate="analytic", t_end=0.02)
    h, sig = lp["h"], lp["sigma"]
    pred = np.array([s - h * _g(fparams, s, 0) for s in sig[:-1, 0]])
    dev = float(np.max(np.abs(sig[1:, 0] - pred)))
    # (h^2/2)(|r_v''| + lambda |r_p''|) per step: of order 1e-8 at h = 1e-5
    assert 1e-10 < dev < 1e-6


def _blended_lp(fp, y):
    """Rows 1, 2 of sum_i w_i L_i at the measured positions y."""
    sx = min(y[0] * y[0] * fp.inv_xmax2, 1.0)
    sy = min(y[1] * y[1] * fp.inv_ymax2, 1.0)
    w = (sx * sy, (1 - sx) * sy, sx * (1 - sy), (1 - sx) * (1 - sy))
    return sum(wi * fp.L[i][:2] for i, wi in enumerate(w))


def _forcing(fparams, loop):
    """b_k = (v_p - r_v) - L_p(w) ey + sigma of the identity of DESIGN.md 6.2."""
    R, V, Y, XH, sig = loop["R"], loop["V"], loop["Y"], loop["XH"], loop["sigma"]
    b = np.zeros((loop["n"], 2))
    for k in range(loop["n"]):
        ey = Y[k] - XH[k, :2]
        b[k] = (V[k, :2] - R[k, 2:]) - _blended_lp(fparams, Y[k]) @ ey + sig[k]
    return b


def test_position_error_identity(fparams, loop):
    h, R, XH = loop["h"], loop["R"], loop["XH"]
    ep = R[:, :2] - XH[:, :2]
    b = _forcing(fparams, loop)
    pred = (1.0 - h * LAM) * ep[:-1] + h * b
    assert np.max(np.abs(ep[1:] - pred)) < 1e-14


def test_position_error_floor_within_derived_bound(fparams, loop):
    h, R, XH, XT = loop["h"], loop["R"], loop["XH"], loop["XT"]
    ep = R[:, :2] - XH[:, :2]
    b = _forcing(fparams, loop)
    k0 = int(0.2 / h)
    steps = np.arange(loop["n"] + 1 - k0)
    decay = (1.0 - h * LAM) ** steps
    for j in range(2):
        B = np.max(np.abs(b[k0:, j]))
        bound = decay * abs(ep[k0, j]) + (1.0 - decay) * B / LAM
        assert np.all(np.abs(ep[k0:, j]) <= bound * (1 + 1e-9) + 1e-15), j
        # the floor's parts: the reference's Euler truncation (h/2) max|r_p''| / lambda, and the rest
        trunc = 0.5 * h * (4.17 ** 2, 1.2 * 5.11 ** 2)[j] / LAM
        assert trunc < B / LAM < 10 * trunc
    # the floor is reached: over the last 0.05 the estimate's and the true position error are a few 1e-6
    k1 = int(0.25 / h)
    assert np.max(np.abs(ep[k1:])) < 1e-5
    assert np.max(np.abs(R[k1:, :2] - XT[k1:, :2])) < 5e-5


@pytest.mark.parametrize("change, key", [
    ({"lam": np.array([1.0, 1.0])}, "StepParams.lam"),
    ({"actuation": 2}, "StepParams.actuation"),
    ({"actuation": True}, "StepParams.actuation"),
])
def test_paper_params_refuse_force_fields(case1_params, change, key):
    with pytest.raises(TsgError, match=key):
        check_params(case1_params.with_(**change))


@pytest.mark.parametrize("change, key", [
    ({"lam": np.array([50.0, 0.0])}, "StepParams.lam"),
    ({"lam": np.array([50.0, np.inf])}, "StepParams.lam"),
    ({"lam": np.array([50.0])}, "StepParams.lam"),
    ({"eta": np.array([20.0, 30.0, 1.0, 0.0])}, "StepParams.eta"),
    ({"alpha": np.array([0.75, 0.875, 0.75, 0.875])}, "StepParams.alpha"),
    ({"u_max": np.array([1.0, 1.0, 0.0, 2.0])}, "StepParams.u_max"),
])
def test_force_params_checked(fparams, change, key):
    check_params(fparams)
    with pytest.raises(TsgError, match=key):
        check_params(fparams.with_(**change))
