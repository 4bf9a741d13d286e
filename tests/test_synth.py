"""LMI synthesis and verification (DESIGN.md section 3), checked independently of synth.py."""

from __future__ import annotations

import numpy as np
import pytest

from tsgyro_rt.design import parse_design
from tsgyro_rt.errors import SynthesisError, VerificationError
from tsgyro_rt.model import C
from tsgyro_rt.synth import synthesize

from conftest import GAINS

CASE1 = (GAINS / "paper_case1.toml").read_text()
PRINTED = (GAINS / "paper_printed.toml").read_text()
REGIONS = "regions = [[10, 50], [10, 30], [5, 20], [2, 30]]"


def in_strip(lam, a, b):
    return np.all(lam.real < -a) and np.all(lam.real > -b)


def test_case1_places_every_rule_in_its_strip_with_margin(case1):
    assert case1.certificate == "per-rule"
    for i, (a, b) in enumerate([(10, 50), (10, 30), (5, 20), (2, 30)]):
        lam = np.linalg.eigvals(case1.A[i] - case1.L[i] @ C)
        assert in_strip(lam, a + 0.0099, b - 0.0099), (i, lam)
    assert np.all(case1.margins >= 0.0099)


def test_case1_certificate_holds_for_random_blends(case1):
    """One P certifies every convex combination: check the LMIs and eigenvalues for random weights."""
    P = case1.P
    assert np.all(np.linalg.eigvalsh(P) > 0)
    acl = case1.A - case1.L @ C
    for i, (a, b) in enumerate([(10, 50), (10, 30), (5, 20), (2, 30)]):
        He = P @ acl[i] + acl[i].T @ P
        assert np.linalg.eigvalsh(He + 2 * a * P).max() < 0
        assert np.linalg.eigvalsh(He + 2 * b * P).min() > 0
    rng = np.random.default_rng(3)
    for w in rng.dirichlet(np.ones(4), size=300):
        lam = np.linalg.eigvals(np.tensordot(w, acl, axes=1))
        assert in_strip(lam, 2, 50)


def test_min_gain_is_far_below_the_printed_gains(case1, printed):
    assert np.abs(case1.L).max() < 0.1 * np.abs(printed.L).max()


def test_printed_gains_hold_only_the_union_certificate(printed):
    assert printed.certificate == "union"
    assert any("no common P for the per-rule strips" in n for n in printed.notes)
    assert printed.eigenvalues[0].real.min() == pytest.approx(-15.0350, abs=5e-4)
    assert printed.blend_re[1] < -6.2
    # observer+DOB error matrix: the lightly damped pair near -15 +- 327j (DESIGN.md section 4)
    z = max(printed.dob_eigenvalues[0], key=lambda t: t.imag)
    assert z.real == pytest.approx(-14.53, abs=0.05) and z.imag == pytest.approx(327.2, abs=0.5)


def test_fixed_time_bounds(case1):
    want = [1 / (10 * 0.25) + 1 / (5 * 0.75), 1 / (3 * 0.2) + 1 / (2 * 0.4),
            1 / (20 * 0.25) + 1 / (15 * 0.25), 1 / (30 * 0.125) + 1 / (20 * 0.5)]
    np.testing.assert_allclose(case1.t_max, want, rtol=1e-15)


def test_feasibility_objective():
    r = synthesize(parse_design(CASE1.replace('objective = "min_gain"', 'objective = "feasibility"'), "f.toml"))
    for i, (a, b) in enumerate([(10, 50), (10, 30), (5, 20), (2, 30)]):
        assert in_strip(np.linalg.eigvals(r.A[i] - r.L[i] @ C), a, b)


def test_disk_and_damping_regions_are_met():
    text = CASE1.replace(REGIONS, REGIONS + "\nmax_radius = 60.0\nmin_damping = 0.5")
    r = synthesize(parse_design(text, "d.toml"))
    for i in range(4):
        lam = np.linalg.eigvals(r.A[i] - r.L[i] @ C)
        assert np.all(np.abs(lam) < 60)
        assert np.all(-lam.real / np.abs(lam) >= 0.5)


def test_scs_alone_also_gives_a_verified_design():
    r = synthesize(parse_design(CASE1, "c.toml"), solvers=("SCS",))
    assert r.solver == "SCS"
    for i, (a, b) in enumerate([(10, 50), (10, 30), (5, 20), (2, 30)]):
        assert in_strip(np.linalg.eigvals(r.A[i] - r.L[i] @ C), a, b)


def test_infeasible_lmi_names_the_rules():
    text = CASE1.replace(REGIONS, "regions = [[10, 11], [40, 41], [5, 20], [2, 30]]")
    with pytest.raises(SynthesisError) as ei:
        synthesize(parse_design(text, "narrow.toml"))
    msg = str(ei.value)
    assert msg.startswith("narrow.toml: LMI infeasible")
    assert "rules 1 and 2" in msg and "common P" in msg


def test_given_gains_outside_their_strip_name_the_rule():
    text = PRINTED.replace(REGIONS, "regions = [[10, 50], [10, 30], [7, 20], [2, 30]]")
    with pytest.raises(VerificationError, match=r"rule 3: eigenvalue outside its region -20 < Re < -7"):
        synthesize(parse_design(text, "p.toml"))


def test_dob_dc_residual_matches_the_steady_state_of_the_6x6_error_system(case1, printed):
    from tsgyro_rt.model import E, error_dob_matrix

    for res in (case1, printed):
        d = res.design.dob
        for i in range(4):
            M = error_dob_matrix(res.A[i], res.L[i], d.T, d.zeta, d.delta, d.eps)
            worst = 0.0
            for dist in (np.array([1.0, 0.0]), np.array([0.0, 1.0]), np.array([0.6, -0.8])):
                z = np.linalg.solve(M, -np.concatenate([E @ dist, np.zeros(2)]))  # 0 = M z + [E d; 0]
                worst = max(worst, np.linalg.norm(dist - z[4:]))
            assert worst <= res.dob_dc_residual[i] * (1 + 1e-9)
            assert worst >= 0.7 * res.dob_dc_residual[i]
    assert printed.dob_dc_residual[0] < case1.dob_dc_residual[0]  # printed gains halve the stiffness
