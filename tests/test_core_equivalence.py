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
    """Documented float figures (docs/verification.md): u within 1e-4, xhat within 1e-5 of the signal range."""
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
    for f in ("A", "eta", "chi", "alpha", "beta", "u_max"):
        assert np.array_equal(getattr(hdr.params, f), getattr(case1_params, f)), f
    # L is the solver's: another machine's last digits differ (test_export.SOLVER_RTOL)
    np.testing.assert_allclose(hdr.params.L, case1_params.L, rtol=1e-7, atol=1e-12)
    assert (hdr.params.ad, hdr.params.bd, hdr.params.h) == (case1_params.ad, case1_params.bd, case1_params.h)
    Y, R, V = (a[:500] for a in case1_trace)
    hdr.reset(X0)
    ref = ReferenceController(hdr.params)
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


# --- the step's evaluation plan: bilinear blend of the rule matrices, |s|^e by roots or exp2/log2 ---

from tsgyro_rt.reference import blend_plan, power_plan, switching  # noqa: E402


@pytest.mark.parametrize("e,want", [
    (0.75, (2, 3, 0, 0)), (1.75, (1, 2, 3, 0)), (1.25, (1, 3, 0, 0)), (0.875, (2, 3, 4, 0)), (1.5, (1, 2, 0, 0)),
    (3.0, (1, 1, 1, 0)), (2.625, (1, 1, 2, 4)), (0.8, None), (1.4, None), (3.875, None), (4.0, None), (1 / 3, None),
])
def test_power_plan(e, want):
    assert power_plan(e) == want


@pytest.mark.parametrize("alpha,beta", [(0.75, 1.75), (0.875, 1.5), (0.8, 1.4), (0.125, 3.0), (0.625, 2.625),
                                        (0.3, 3.875), (0.5, 1.125)])
def test_switching_term_is_accurate(alpha, beta):
    """Both evaluations (roots and products, exp2/log2) agree with pow to a few ulps times |e log2|s||."""
    for s in (1e-300, -3.7e-200, 1e-15, -2.5e-8, 0.01, -0.7, 1.0, 3.3, -1e6):
        want = 2.5 * abs(s) ** alpha + 1.5 * abs(s) ** beta
        got = switching(s, 2.5, 1.5, alpha, beta)
        assert got == pytest.approx(want if s > 0 else -want, rel=1e-13, abs=0.0), (s, alpha, beta)
    assert switching(0.0, 2.5, 1.5, alpha, beta) == 0.0


def _generic(params, seed, exps=None):
    """params with dense random A_i, L_i (every entry differs between rules) and the given exponents."""
    rng = np.random.default_rng(seed)
    A = rng.normal(scale=50.0, size=(4, 4, 4))
    A[:, 0, 3] = 1.25  # an entry common to all rules
    A[1:, 2, 2] = A[0, 2, 2]
    L = rng.normal(scale=30.0, size=(4, 4, 2))
    kw = {"A": A, "L": L}
    if exps is not None:
        kw["alpha"], kw["beta"] = (np.array(x, dtype=float) for x in exps)
    return params.with_(**kw)


@pytest.mark.parametrize("exps", [
    None,  # the paper's: three states by roots, one by exp2/log2
    ([0.8, 0.7, 0.6, 0.55], [1.4, 1.3, 2.2, 1.1]),  # all exp2/log2
    ([0.125, 0.5, 0.875, 0.625], [3.0, 2.625, 1.125, 3.875]),  # roots, products, one fallback
])
def test_double_is_bit_identical_for_dense_rules_and_any_exponents(case1_params, exps):
    p = _generic(case1_params, 3, exps)
    plan = blend_plan(p)
    assert len(plan.a_entries) == 14  # 16 entries, 2 the same in every rule
    c = eq.compare_random(p, n=600, seed=4)
    assert c.identical == c.steps == 1200, f"max rel diff {c.max_rel_diff:.3g}"
    Y, R, V = eq.random_walk(3000, seed=9)
    c = eq.compare_run(p, Y, R, V)
    assert c.identical == c.steps, f"max rel diff {c.max_rel_diff:.3g}"


def test_blend_plan_of_the_paper_model(case1_params):
    """model.rule_matrices: A differs between rules only in (3,1) and (4,2); the blend equals sum_i w_i M_i."""
    plan = blend_plan(case1_params)
    assert [(j, k) for j, k, *_ in plan.a_entries] == [(2, 0), (3, 1)]
    rng = np.random.default_rng(0)
    for sx, sy in rng.uniform(0, 1, size=(20, 2)):
        w = np.array([sx * sy, (1 - sx) * sy, sx * (1 - sy), (1 - sx) * (1 - sy)])
        for M, mx in ((case1_params.L, plan.l_c),):
            blend = M[3] + sx * np.array(mx[0]) + sy * np.array(mx[1]) + sx * sy * np.array(mx[2])
            np.testing.assert_allclose(blend, np.einsum("i,ijk->jk", w, M), rtol=1e-12, atol=1e-12)
        A = case1_params.A[3].copy()
        for j, k, cx, cy, cxy in plan.a_entries:
            A[j, k] += sx * cx + sy * cy + sx * sy * cxy
        np.testing.assert_allclose(A, np.einsum("i,ijk->jk", w, case1_params.A), rtol=1e-13, atol=1e-9)


def test_fast_pow_build_is_bit_identical_to_its_emulation(case1_params, case1_trace):
    """-DTSG_FAST_POW (double build, float powers) against ReferenceController(fast_pow=True)."""
    c = eq.compare_random(case1_params, n=2000, seed=12, fast_pow=True)
    assert c.identical == c.steps == 4000, f"max rel diff {c.max_rel_diff:.3g}"
    r = eq.compare_run(case1_params, *case1_trace, xhat0=X0, fast_pow=True)
    assert r.identical == r.steps
    # and it is a different build: state 2's exponents (4/5, 7/5) take the fast pair
    exact = eq.compare_run(case1_params, *case1_trace, xhat0=X0)
    a = Controller(case1_params, fast_pow=True)
    b = Controller(case1_params)
    a.reset(X0)
    b.reset(X0)
    ua, ub = a.run(*case1_trace).u, b.run(*case1_trace).u
    assert exact.identical == exact.steps and not np.array_equal(ua, ub)
    assert np.max(np.abs(ua - ub)) < 1e-3 * np.max(np.abs(ub))
