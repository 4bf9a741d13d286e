"""T-S model: coefficients, the paper's eigenvalue table, weights and the sector identity."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from tsgyro_rt.design import load_design
from tsgyro_rt.model import C, coefficients, linear_matrix, nonlinear_rhs, rule_matrices, ts_weights, weights_from_fractions

from conftest import GAINS

# Section IV of the paper: eig(A_i - L_i C) with the printed gains (upper half-plane members).
PAPER_EIGS = [
    [-15.0350 + 84.1035j, -15.0064 + 76.6228j],
    [-10.0350 + 84.8258j, -10.0064 + 77.4305j],
    [-6.2850 + 85.1953j, -6.2564 + 77.8090j],
    [-8.0350 + 85.0340j, -8.0064 + 77.6456j],
]


def test_coefficients_of_the_paper_parameters():
    k = coefficients(load_design(GAINS / "paper_case1.toml").plant)
    assert k.a1 == pytest.approx(0.429e-6 / 0.57e-5, rel=1e-15)
    assert k.a2 == pytest.approx(0.0429e-6 / 0.57e-5, rel=1e-15)
    assert k.b1 == pytest.approx((0.0429e-6 - 2 * 0.57e-8 * 5) / 0.57e-5, rel=1e-14)
    assert k.c1 == pytest.approx((80.98 - 0.57e-8 * 25) / 0.57e-2, rel=1e-15)
    assert k.d1 == k.d2 == pytest.approx(5 / 0.57e-2, rel=1e-15)
    assert k.e1 * 100 == pytest.approx(6.2456, abs=1e-4)  # e1 xmax^2 of DESIGN.md section 1


def test_printed_gains_reproduce_the_paper_eigenvalue_table():
    d = load_design(GAINS / "paper_printed.toml")
    A = rule_matrices(coefficients(d.plant), d.xmax, d.ymax)
    for i in range(4):
        lam = np.linalg.eigvals(A[i] - d.observer.L[i] @ C)
        upper = sorted((z for z in lam if z.imag > 0), key=lambda z: -z.imag)
        assert len(upper) == 2
        for got, want in zip(upper, PAPER_EIGS[i]):
            assert abs(got.real - want.real) < 5e-4 and abs(got.imag - want.imag) < 5e-4, (i, got, want)
        # the printed sign is the opposite of ours: A + L C is unstable
        assert np.max(np.linalg.eigvals(A[i] + d.observer.L[i] @ C).real) > 0


def test_rule_matrices_follow_the_table():
    d = load_design(GAINS / "paper_case1.toml")
    k = coefficients(d.plant)
    A = rule_matrices(k, d.xmax, d.ymax)
    assert A.shape == (4, 4, 4)
    g = k.e1 * d.xmax ** 2
    assert [A[i][2, 0] for i in range(4)] == [-k.c1 - g, -k.c1, -k.c1 - g, -k.c1]
    gy = k.e2 * d.ymax ** 2
    assert [A[i][3, 1] for i in range(4)] == [-k.c2 - gy, -k.c2 - gy, -k.c2, -k.c2]
    # all other entries are the linear ones
    mask = np.ones((4, 4), bool)
    mask[2, 0] = mask[3, 1] = False
    for i in range(4):
        assert np.array_equal(A[i][mask], linear_matrix(k)[mask])


@pytest.mark.parametrize("y", [(0.0, 0.0), (3.0, -7.5), (10.0, 10.0), (-9.99, 0.01)])
def test_weights_sum_to_one_inside_the_sector(y):
    w, clamped = ts_weights(np.array(y), 10.0, 10.0)
    assert not clamped
    assert np.all(w >= 0)
    assert w.sum() == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize("y", [(10.5, 0.0), (0.0, -11.0), (1e3, 1e3)])
def test_weights_clamp_and_flag_outside_the_sector(y):
    w, clamped = ts_weights(np.array(y), 10.0, 10.0)
    assert clamped
    assert w.sum() == pytest.approx(1.0, abs=1e-15)
    assert np.all(w >= 0)


def test_blend_equals_the_cubic_model_exactly_inside_the_sector():
    """sum_i w_i A_i X is the nonlinear right-hand side, in exact rational arithmetic."""
    d = load_design(GAINS / "paper_case1.toml")
    k = coefficients(d.plant)
    rng = np.random.default_rng(7)
    A = rule_matrices(k, d.xmax, d.ymax)
    Af = [[[Fraction(v) for v in row] for row in Ai] for Ai in A]
    xm2 = Fraction(d.xmax) ** 2
    ym2 = Fraction(d.ymax) ** 2
    for _ in range(20):
        X = [Fraction(v) for v in rng.uniform(-9.5, 9.5, size=4)]
        sx, sy = X[0] ** 2 / xm2, X[1] ** 2 / ym2
        w = weights_from_fractions(sx, sy)
        assert sum(w) == 1
        blend = [sum(w[i] * sum(Af[i][r][c] * X[c] for c in range(4)) for i in range(4)) for r in range(4)]
        # the cubic model written with the same (exactly representable) coefficients
        c1 = -Af[3][2][0]
        c2 = -Af[3][3][1]
        e1x = (-Af[0][2][0] - c1) / xm2  # e1 as the table encodes it
        e2y = (-Af[0][3][1] - c2) / ym2
        cubic3 = (-c1 * X[0] - e1x * X[0] ** 3 + Af[3][2][1] * X[1] + Af[3][2][2] * X[2] + Af[3][2][3] * X[3])
        cubic4 = (-c2 * X[1] - e2y * X[1] ** 3 + Af[3][3][0] * X[0] + Af[3][3][2] * X[2] + Af[3][3][3] * X[3])
        assert blend[0] == X[2] and blend[1] == X[3]
        assert blend[2] == cubic3
        assert blend[3] == cubic4
        # and in floating point it matches nonlinear_rhs to rounding
        Xf = np.array([float(t) for t in X])
        rhs = nonlinear_rhs(k, Xf, np.zeros(4), np.zeros(2))
        np.testing.assert_allclose([float(b) for b in blend], rhs, rtol=1e-12, atol=1e-9)
