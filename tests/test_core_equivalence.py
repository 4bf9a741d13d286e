"""The compiled C step against the numpy reference (DESIGN.md section 6)."""

from __future__ import annotations

import numpy as np
import pytest

from tsgyro_rt import equivalence as eq
from tsgyro_rt.controller import Controller
from tsgyro_rt.reference import ReferenceController

X0 = np.array([0.005, 0.015, 0.0, 0.0])


def test_double_is_bit_identical_on_10000_random_steps(case1_params):
    c = eq.compare_random(case1_params, n=5000, seed=11)
    assert c.steps == 10000
    assert c.status_mismatches == 0
    assert c.max_rel_diff <= 1e-12
    assert c.identical == c.steps, f"max rel diff {c.max_rel_diff:.3g}"


def test_random_cases_cover_the_edge_cases():
    cases = eq.random_cases(400, seed=11)
    ys = np.array([y for _, seq in cases for y, _, _ in seq])
    s = np.array([r - x0 for x0, seq in cases for _, r, _ in seq[:1]])
    assert np.any(np.abs(ys) > 10) and np.any(np.all(np.abs(ys) < 10, axis=1))
    assert np.any(s == 0)
    mags = np.abs(s[s != 0])
    assert mags.min() < 1e-290 and mags.max() > 1e5


def test_double_is_bit_identical_over_a_long_random_walk(case1_params):
    c = eq.compare_run(case1_params, *eq.random_walk(20000, seed=5))
    assert c.identical == c.steps == 20000, f"max rel diff {c.max_rel_diff:.3g}"


def test_double_is_bit_identical_on_the_case1_closed_loop(case1_params, case1_trace):
    c = eq.compare_run(case1_params, *case1_trace, xhat0=X0)
    assert c.identical == c.steps, f"max rel diff {c.max_rel_diff:.3g}"


def test_float_build_stays_close_to_the_double_reference(case1_params, case1_trace):
    """Documented float figures (README): u within 1e-4, xhat within 1e-5 of the signal range."""
    Y, R, V = (a[:1000] for a in case1_trace)
    e = eq.float_error(case1_params, Y, R, V, xhat0=X0)
    assert e.steps == 1000
    assert e.u_rel < 1e-4
    assert e.xhat_rel < 1e-5
    assert e.lhat_rel < 0.1  # the DOB gain bd ~ 6e4 amplifies the float rounding of y - xhat
    assert e.u_rel > 0  # it is a float build: not identical


def test_run_equals_step_by_step(case1_params, case1_trace):
    Y, R, V = (a[:300] for a in case1_trace)
    a = Controller(case1_params)
    a.reset(X0)
    res = a.run(Y, R, V)
    b = Controller(case1_params)
    b.reset(X0)
    for k in range(300):
        u, st = b.step(Y[k], R[k], V[k])
        assert np.array_equal(u, res.u[k]) and st == res.status[k]
    assert np.array_equal(b.xhat, a.xhat) and np.array_equal(b.lhat, a.lhat)


def test_instances_are_independent(case1_params, case1_trace):
    """Reentrancy: two interleaved instances give what each gives alone."""
    Y, R, V = (a[:200] for a in case1_trace)
    alone = Controller(case1_params)
    alone.reset(X0)
    want = alone.run(Y, R, V).u
    p, q = Controller(case1_params), Controller(case1_params)
    p.reset(X0)
    q.reset(np.zeros(4))
    for k in range(200):
        up, _ = p.step(Y[k], R[k], V[k])
        q.step(Y[-k - 1], R[-k - 1], V[-k - 1])
        assert np.array_equal(up, want[k])


def test_header_build_runs_the_same_numbers(case1_params, case1_trace):
    from conftest import GAINS

    hdr = Controller.from_header(GAINS / "paper_case1.h")
    for f in ("A", "L", "eta", "chi", "alpha", "beta", "u_max"):
        assert np.array_equal(getattr(hdr.params, f), getattr(case1_params, f)), f
    assert (hdr.params.ad, hdr.params.bd, hdr.params.h) == (case1_params.ad, case1_params.bd, case1_params.h)
    Y, R, V = (a[:500] for a in case1_trace)
    hdr.reset(X0)
    ref = ReferenceController(case1_params)
    ref.reset(X0)
    assert np.array_equal(hdr.run(Y, R, V).u, ref.run(Y, R, V)["u"])


def test_discrete_sliding_law_holds_exactly(case1_params):
    """With v = (r_{k+1} - r_k)/h: s_{k+1} = s_k - h (eta sig^a(s_k) + chi sig^b(s_k)) (DESIGN.md 6)."""
    p = case1_params
    ref = ReferenceController(p)
    ref.reset(np.zeros(4))
    h = p.h
    t = np.arange(51) * h
    R = np.stack([np.sin(4.17 * t), 1.2 * np.sin(5.11 * t), 4.17 * np.cos(4.17 * t),
                  6.132 * np.cos(5.11 * t)], axis=1)
    y = np.array([0.003, -0.002])
    for k in range(50):
        s = R[k] - ref.xhat
        v = (R[k + 1] - R[k]) / h
        ref.step(y, R[k], v)
        s_next = R[k + 1] - ref.xhat
        law = s - h * (p.eta * np.sign(s) * np.abs(s) ** p.alpha + p.chi * np.sign(s) * np.abs(s) ** p.beta)
        np.testing.assert_allclose(s_next, law, rtol=1e-9, atol=1e-15)
