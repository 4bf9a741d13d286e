"""Fault handling of the C step: non-finite inputs and results, saturation, clamping, bad params."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tsgyro_rt.controller import Controller, StepError, status_text
from tsgyro_rt.errors import TsgError
from tsgyro_rt.reference import (STATUS_CLAMP_X, STATUS_CLAMP_Y, STATUS_ERR_INPUT, STATUS_ERR_NUMERIC,
                                 STATUS_SATURATED, ReferenceController)

Y = np.array([0.01, -0.02])
R = np.array([0.1, 0.2, 0.3, 0.4])
V = np.array([1.0, 2.0, 3.0, 4.0])


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("where,idx", [("y", 0), ("y", 1), ("r", 2), ("v", 3)])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_is_flagged_and_leaves_the_state(case1_params, precision, where, idx, bad):
    c = Controller(case1_params, precision=precision)
    c.reset([0.005, 0.015, 0.1, -0.1])
    c.step(Y, R, V)  # make lhat non-zero
    x0, l0 = c.xhat, c.lhat
    args = {"y": Y.copy(), "r": R.copy(), "v": V.copy()}
    args[where][idx] = bad
    u, st = c.step(args["y"], args["r"], args["v"])
    assert st == STATUS_ERR_INPUT
    assert np.array_equal(u, np.zeros(4))
    assert np.array_equal(c.xhat, x0) and np.array_equal(c.lhat, l0)
    # the next valid step proceeds as if the bad one never happened
    ref = Controller(case1_params, precision=precision)
    ref.reset([0.005, 0.015, 0.1, -0.1])
    ref.step(Y, R, V)
    assert np.array_equal(c.step(Y, R, V)[0], ref.step(Y, R, V)[0])


def test_non_finite_result_is_flagged_and_leaves_the_state(case1_params):
    c = Controller(case1_params)
    c.reset(np.zeros(4))
    y = np.array([1e307, 0.0])  # finite input; L ey and bd ey overflow
    u, st = c.step(y, R, V)
    assert st & STATUS_ERR_NUMERIC
    assert np.array_equal(u, np.zeros(4)) and np.array_equal(c.xhat, np.zeros(4))
    ref = ReferenceController(case1_params)
    ur, sr = ref.step(y, R, V)
    assert sr == st and np.array_equal(ur, u)


def test_clamp_flags(case1_params):
    c = Controller(case1_params)
    assert c.step([10.5, 0.0], R, V)[1] == STATUS_CLAMP_X
    assert c.step([0.0, -10.5], R, V)[1] == STATUS_CLAMP_Y
    assert c.step([11.0, 11.0], R, V)[1] == STATUS_CLAMP_X | STATUS_CLAMP_Y
    assert c.step([10.0, -10.0], R, V)[1] == 0  # on the bound: exact, not clamped


def test_saturation_limits_and_flags(case1_params):
    p = case1_params.with_(u_max=np.array([0.5, 0.0, 2.0, 1e9]))
    c = Controller(p)
    ref = ReferenceController(p)
    for k in range(5):
        u, st = c.step(Y, R * 10, V * 10)
        ur, sr = ref.step(Y, R * 10, V * 10)
        assert st == sr and np.array_equal(u, ur)
        assert st & STATUS_SATURATED
        assert abs(u[0]) <= 0.5 and abs(u[2]) <= 2.0
    assert status_text(STATUS_SATURATED | STATUS_CLAMP_X) == "CLAMP_X|SATURATED"


def test_raise_on_error(case1_params):
    c = Controller(case1_params, raise_on_error=True)
    with pytest.raises(StepError, match="ERR_INPUT"):
        c.step([math.nan, 0.0], R, V)
    Yb = np.zeros((5, 2))
    Yb[3, 1] = math.inf
    with pytest.raises(StepError, match="at step 3"):
        c.run(Yb, np.zeros((5, 4)), np.zeros((5, 4)))


@pytest.mark.parametrize("field,value", [("alpha", [0.5, 1.0, 0.5, 0.5]), ("beta", [1.0, 2, 2, 2]),
                                         ("ad", 1.5), ("h", 0.0), ("u_max", [0, -1, 0, 0]),
                                         ("bd", math.nan)])
def test_invalid_parameters_are_rejected_by_init(case1_params, field, value):
    p = case1_params.with_(**{field: np.array(value, dtype=float) if isinstance(value, list) else value})
    with pytest.raises(TsgError, match="invalid controller parameters|StepParams.bd: must be finite"):
        Controller(p)


def test_reset_rejects_non_finite_and_wrong_size(case1_params):
    c = Controller(case1_params)
    with pytest.raises(TsgError, match="reset failed"):
        c.reset([0, math.nan, 0, 0])
    with pytest.raises(TsgError, match="4 entries"):
        c.reset([0, 0, 0])


def test_run_in_float_takes_a_value_beyond_float_range_quietly_as_step_does(case1_params):
    """|y| > 3.4e38 is inf in float: flagged by the core, with no numpy 'overflow in cast' warning."""
    import warnings

    Yb = np.array([[1e39, -0.02]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = Controller(case1_params, precision="float").run(Yb, R[None, :], V[None, :])
    _, st = Controller(case1_params, precision="float").step(Yb[0], R, V)
    assert int(res.status[0]) == st and st & STATUS_ERR_INPUT
