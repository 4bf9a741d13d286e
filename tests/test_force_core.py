"""The C core's force mode (DESIGN.md section 6.2) against the numpy reference, and its contract.

Bit identity in double (generic step; random states, a random walk, the closed loop), the
-DTSG_FAST_POW build against its emulation (with an exponent that is not a product of roots),
the float build's gap, the fault path on the two inputs, and tsg_init's checks of the mode fields.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import GAINS
from tsgyro_rt import equivalence as eq
from tsgyro_rt.controller import Controller, core_module
from tsgyro_rt.params import ACTUATION_FORCE
from tsgyro_rt.reference import ReferenceController

X0 = np.array([0.005, 0.015, 0.0, 0.0])


def force_params(p, alpha=(0.75, 0.875), beta=(1.25, 1.5)):
    """Case 1's observer with the force law: lambda 50, the paper's entries 3 and 4 of the SMC gains."""
    return p.with_(actuation=ACTUATION_FORCE, lam=np.array([50.0, 50.0]), eta=np.array([20.0, 30.0, 0.0, 0.0]),
                   chi=np.array([15.0, 20.0, 0.0, 0.0]), alpha=np.array([*alpha, 0.0, 0.0]),
                   beta=np.array([*beta, 0.0, 0.0]))


@pytest.fixture(scope="module")
def fparams(case1_params):
    return force_params(case1_params)


@pytest.fixture(scope="module")
def ftrace(fparams):
    """2,000 closed-loop steps of the force law on the physical plant of case 1."""
    from tsgyro_rt.design import load_design
    from tsgyro_rt.model import coefficients
    from tsgyro_rt.scenario import reference_closed_loop

    return reference_closed_loop(fparams, coefficients(load_design(GAINS / "paper_case1.toml").plant), 2000)


def test_force_double_is_bit_identical_on_random_steps(fparams):
    c = eq.compare_random(fparams, n=3000, seed=21)
    assert c.steps == 6000 and c.status_mismatches == 0
    assert c.identical == c.steps, f"max rel diff {c.max_rel_diff:.3g}"


def test_force_double_is_bit_identical_over_a_random_walk_and_the_closed_loop(fparams, ftrace):
    c = eq.compare_run(fparams, *eq.random_walk(10000, seed=6))
    assert c.identical == c.steps == 10000, f"max rel diff {c.max_rel_diff:.3g}"
    c = eq.compare_run(fparams, *ftrace, xhat0=X0)
    assert c.identical == c.steps == 2000, f"max rel diff {c.max_rel_diff:.3g}"


@pytest.mark.parametrize("alpha,beta", [((0.8, 0.6), (1.4, 2.2)), ((0.125, 0.625), (3.0, 3.875))])
def test_force_double_is_bit_identical_for_any_exponents(fparams, alpha, beta):
    p = fparams.with_(alpha=np.array([*alpha, 0.0, 0.0]), beta=np.array([*beta, 0.0, 0.0]))
    c = eq.compare_random(p, n=500, seed=8)
    assert c.identical == c.steps == 1000, f"max rel diff {c.max_rel_diff:.3g}"


def test_force_fast_pow_is_bit_identical_to_its_emulation(case1_params, ftrace):
    """The built-in force exponents are products of roots: 4/5 takes the fast pair."""
    p = force_params(case1_params, alpha=(0.8, 0.875), beta=(1.25, 1.4))
    c = eq.compare_random(p, n=1000, seed=13, fast_pow=True)
    assert c.identical == c.steps == 2000, f"max rel diff {c.max_rel_diff:.3g}"
    r = eq.compare_run(p, *ftrace, xhat0=X0, fast_pow=True)
    assert r.identical == r.steps
    a, b = Controller(p, fast_pow=True), Controller(p)
    a.reset(X0)
    b.reset(X0)
    ua, ub = a.run(*ftrace).u, b.run(*ftrace).u
    assert ua.shape == (2000, 2) and not np.array_equal(ua, ub)
    assert np.max(np.abs(ua - ub)) < 1e-3 * np.max(np.abs(ub))


def test_force_float_build_stays_close(fparams, ftrace):
    e = eq.float_error(fparams, *ftrace, xhat0=X0)
    assert e.u_rel < 1e-4 and e.xhat_rel < 1e-5 and e.u_rel > 0


def _raw_step(ctl, y, r, v, fill=7.0):
    """tsg_step into a TSG_NU_MAX buffer prefilled with ``fill``; returns (buffer, status)."""
    b = ctl.binding
    u = b.ffi.new("tsg_real_t[4]", [fill] * 4)
    yy = b.ffi.new("tsg_real_t[2]", [float(t) for t in y])
    rr = b.ffi.new("tsg_real_t[4]", [float(t) for t in r])
    vv = b.ffi.new("tsg_real_t[4]", [float(t) for t in v])
    st = int(b.lib.tsg_step(b.instance, yy, rr, vv, u))
    return [u[j] for j in range(4)], st


@pytest.mark.parametrize("precision", ["double", "float"])
def test_force_step_writes_exactly_two_inputs(fparams, ftrace, precision):
    Y, R, V = ftrace
    c = Controller(fparams, precision=precision)
    c.reset(X0)
    u, st = _raw_step(c, Y[0], R[0], V[0])
    assert st & 0xFF00 == 0 and u[2:] == [7.0, 7.0] and u[0] != 7.0
    xh, lh = c.xhat, c.lhat
    for where in ("y", "r", "v"):  # a non-finite input: u = 0 on the two inputs, state held
        args = [list(Y[1]), list(R[1]), list(V[1])]
        args[("y", "r", "v").index(where)][1] = math.nan
        u, st = _raw_step(c, *args)
        assert st == 0x0100 and u == [0.0, 0.0, 7.0, 7.0]
        assert np.array_equal(c.xhat, xh) and np.array_equal(c.lhat, lh)
    b = c.binding
    u4 = b.ffi.new("tsg_real_t[4]", [7.0] * 4)
    st = int(b.lib.tsg_step(b.instance, b.ffi.NULL, b.ffi.new("tsg_real_t[4]"), b.ffi.new("tsg_real_t[4]"), u4))
    assert st == 0x0400 and [u4[j] for j in range(4)] == [0.0, 0.0, 7.0, 7.0]


def test_force_numeric_fault_and_saturation(fparams, ftrace):
    Y, R, V = ftrace
    c = Controller(fparams)
    c.reset(X0)
    u, st = _raw_step(c, Y[0], [1e300, 0.0, 1e300, 0.0], V[0])  # sigma = 5e301: the power overflows
    assert st == 0x0200 and u == [0.0, 0.0, 7.0, 7.0] and np.array_equal(c.xhat, X0)
    lim = fparams.with_(u_max=np.array([0.5, 0.0, 0.0, 0.0]))
    a, ref = Controller(lim), ReferenceController(lim)
    a.reset(X0)
    ref.reset(X0)
    ua, sa = a.step(Y[0], R[0], V[0])
    ur, sr = ref.step(Y[0], R[0], V[0])
    assert sa == sr and sa & 0x0004 and abs(ua[0]) == 0.5 and np.array_equal(ua, ur)
    assert np.array_equal(a.xhat, ref.xhat)


def _init_status(params, **fields):
    """tsg_init on a tsg_params_t of ``params`` with some fields set directly (past check_params)."""
    mod = core_module("double")
    ffi, lib = mod.ffi, mod.lib
    c = Controller(params)
    s = ffi.new("tsg_params_t *", c.binding.params[0])
    for name, value in fields.items():
        if isinstance(value, list):
            for j, t in enumerate(value):
                getattr(s, name)[j] = t
        else:
            setattr(s, name, value)
    inst = ffi.new("tsg_instance_t *")
    return int(lib.tsg_init(inst, s))


def test_init_checks_the_mode_fields(case1_params, fparams):
    assert _init_status(fparams) == 0
    assert _init_status(case1_params) == 0
    assert _init_status(case1_params, lam=[3.0, -1.0]) == 0  # paper mode: lam not used
    assert _init_status(case1_params, actuation=2) == 0x0400
    assert _init_status(fparams, lam=[50.0, 0.0]) == 0x0400
    assert _init_status(fparams, lam=[-1.0, 50.0]) == 0x0400
    assert _init_status(fparams, lam=[math.nan, 50.0]) == 0x0400
    assert _init_status(case1_params, lam=[math.inf, 0.0]) == 0x0400  # every entry finite
    # force mode checks only the two axes' exponents and limits
    assert _init_status(fparams, alpha=[0.75, 0.875, 0.0, 5.0], u_max=[0.0, 0.0, -1.0, 0.0]) == 0
    assert _init_status(fparams, alpha=[0.75, 1.0, 0.0, 0.0]) == 0x0400
    assert _init_status(fparams, beta=[1.0, 1.5, 0.0, 0.0]) == 0x0400
    assert _init_status(fparams, u_max=[0.0, -1.0, 0.0, 0.0]) == 0x0400


def test_params_round_trip_through_the_struct(fparams):
    from tsgyro_rt.controller import params_from_struct

    c = Controller(fparams)
    back = params_from_struct(c.binding.ffi, c.binding.params)
    assert back.actuation == ACTUATION_FORCE and np.array_equal(back.lam, fparams.lam)
    assert Controller(back).nu == 2
