"""LMI synthesis and verification (DESIGN.md section 3), checked independently of synth.py."""

from __future__ import annotations

import re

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


# --------------------------------------------------------------------------------------
# discrete stability of the sampled error (DESIGN.md section 6.1)
# --------------------------------------------------------------------------------------

def _with(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def _sampled_error_matrix(A, L, ad, bd, h):
    """M of DESIGN.md section 6.1, written out independently: z = (x - xhat, d - lhat)."""
    from tsgyro_rt.model import E

    return np.block([[np.eye(4) + h * (A - L @ C), h * E], [-bd * C, ad * np.eye(2)]])


def test_h_2e3_is_refused_naming_h_the_rule_and_the_radius():
    """At h = 2e-3 forward Euler of the observer is unstable (the SIL's error RMS reached 3e3 .. 3e6)."""
    with pytest.raises(VerificationError) as ei:
        synthesize(parse_design(_with(CASE1, "h = 1e-5", "h = 2e-3"), "big_h.toml"))
    msg = str(ei.value)
    assert msg.startswith("big_h.toml: [timing].h = 0.002: ")
    assert re.search(r"grows for rule 1: spectral radius 1\.2569\d* per step", msg), msg
    assert "\n" not in msg


def test_discrete_radii_are_those_of_the_sampled_error_matrix(case1, printed):
    from tsgyro_rt.params import from_synthesis

    for res in (case1, printed):
        sp = from_synthesis(res)
        dc = res.discrete
        assert dc.states == 6 and dc.blend_samples == 441
        for i in range(4):
            rho = np.abs(np.linalg.eigvals(_sampled_error_matrix(res.A[i], res.L[i], sp.ad, sp.bd, sp.h))).max()
            assert 1 - dc.rules[i] == pytest.approx(1 - rho, rel=1e-6)
            assert dc.rule_rates[i] == pytest.approx(-np.log(rho) / sp.h, rel=1e-6)
        assert dc.blends_max >= dc.rules.max() - 1e-15 and dc.blends_max < dc.threshold < 1
        assert dc.common_lyapunov and dc.contraction < 1 and dc.contraction >= dc.blends_max


@pytest.mark.parametrize("h", [1e-5, 2e-3])
@pytest.mark.parametrize("rule,y0", [(3, (0.0, 0.0)), (0, (10.0, -10.0))])
def test_the_reference_step_maps_the_error_by_the_sampled_error_matrix(case1, h, rule, y0):
    """The derivation against the code: one step of the numpy reference (the C core's twin) around the
    forward-Euler plant maps z = (x - xhat, d - lhat) to M z + (0, (1 - ad) d), column by column. Rule 4
    near y = 0, rule 1 with both premises at the sector bound (clamped: the weights are exactly rule 1's)."""
    import dataclasses

    from tsgyro_rt.model import E
    from tsgyro_rt.params import step_params
    from tsgyro_rt.reference import ReferenceController

    sp = step_params(dataclasses.replace(case1.design, h=h), case1.L, case1.A)
    M = _sampled_error_matrix(case1.A[rule], case1.L[rule], sp.ad, sp.bd, sp.h)
    ctl = ReferenceController(sp)
    xh0 = np.array([y0[0], y0[1], 0.3, -0.2])
    r, v = np.array([0.1, 0.2, 0.0, 0.0]), np.array([0.5, -0.5, 1.0, 2.0])
    d = np.array([0.7, -1.1])
    base = None
    cols = []
    for j in range(-1, 6):
        z = np.zeros(6)
        if j >= 0:
            z[j] = 1e-7
        ctl.reset(xh0)
        ctl.lhat = d - z[4:]
        x = xh0 + z[:4]
        u, st = ctl.step(x[:2], r, v)
        assert st & 0xFF00 == 0
        x = x + h * (case1.A[rule] @ x + u + E @ d)  # the plant advanced by forward Euler, d constant
        zn = np.concatenate([x - ctl.xhat, d - ctl.lhat])
        if j < 0:  # z = 0: the affine term of a constant d, (0, (1 - ad) d), of the DOB filter's DC gain
            base = zn
            np.testing.assert_allclose(base, np.concatenate([np.zeros(4), (1 - sp.ad) * d]), rtol=0, atol=1e-12)
        else:
            cols.append((zn - base) / 1e-7)
    Mhat = np.array(cols).T
    np.testing.assert_allclose(Mhat, M, rtol=1e-5, atol=1e-5 * np.abs(M).max())


def test_blend_instability_is_refused_naming_the_blend():
    """Each rule's sampled error stable, blends of rules 3 and 4 not: an error naming the blend."""
    from tsgyro_rt.synth import discrete_check

    d = parse_design(_with(CASE1, "delta = 100.0", "delta = 0.0"), "blend.toml")  # bd = 0: 4 error states
    a1 = np.array([[-1.0, 10.0], [0.0, -1.0]])
    a2 = np.array([[-1.0, 0.0], [10.0, -1.0]])  # (a1 + a2)/2 has the eigenvalue +4
    A = np.zeros((4, 4, 4))
    for i, a in enumerate((a1, a2, a1, a2)):
        A[i, :2, :2] = a
        A[i, 2:, 2:] = -np.eye(2)
    L = np.zeros((4, 4, 2))
    # the first unstable blend of the grid: sy = 0, w = (0, 0, 0.05, 0.95), eigenvalue -1 + 10 sqrt(0.0475) = 1.18
    with pytest.raises(VerificationError, match=r"blend\.toml: \[timing\]\.h = 1e-05: .* grows for the blend at "
                                                r"sx = 0\.05, sy = 0: spectral radius 1 \+ 1\.179e-05"):
        discrete_check(d, A, L)


def test_common_stein_p_absent_although_every_blend_is_stable():
    """Two Hurwitz matrices whose convex hull is Hurwitz (Re = -1) but which share no quadratic Lyapunov
    function (A1 A2 has negative real eigenvalues, Shorten and Narendra 2003): no common Stein P either."""
    from tsgyro_rt.synth import _common_stein

    def pair(a):
        return np.array([[-1.0, a], [-1.0 / a, -1.0]]), np.array([[-1.0, 1.0 / a], [-a, -1.0]])

    a1, a2 = pair(4.0)
    assert np.all(np.linalg.eigvals(a1 @ a2).real < 0) and np.all(np.abs(np.linalg.eigvals(a1 @ a2).imag) == 0)
    for w in np.linspace(0, 1, 51):
        assert np.linalg.eigvals(w * a1 + (1 - w) * a2).real.max() < -0.99
    kappa, note = _common_stein(np.stack([a1, a2, a1, a2]), 1e-3, ("CLARABEL", "SCS"))
    assert kappa is None and "no common P" in note
    a1, a2 = pair(2.0)  # here one exists
    kappa, note = _common_stein(np.stack([a1, a2, a1, a2]), 1e-3, ("CLARABEL", "SCS"))
    assert kappa is not None and kappa < 1
    for a in (a1, a2):  # the contraction of the common P-norm bounds each rule's spectral radius
        assert np.abs(np.linalg.eigvals(np.eye(2) + 1e-3 * a)).max() <= kappa


def test_no_common_stein_p_is_reported_not_an_error(monkeypatch):
    import tsgyro_rt.synth as synth
    from tsgyro_rt.export import report_dict, report_text

    monkeypatch.setattr(synth, "_common_stein", lambda F, h, solvers: (None, "no common P found (test)"))
    r = synthesize(parse_design(CASE1, "c.toml"))
    assert not r.discrete.common_lyapunov and r.discrete.contraction is None
    assert any("no common Stein P" in n for n in r.notes)
    txt = report_text(r)
    assert "discrete common Lyapunov P (Stein): none (no common P found (test))" in txt
    js = report_dict(r)["discrete_spectral_radius"]
    assert js["common_lyapunov"] is False and js["contraction"] is None


def test_discrete_margin_is_a_decay_per_unit_of_model_time():
    """rho < (1 - m)^h: case 1's slowest sampled decay is 4.645 per model time, -ln(1 - 0.99) = 4.61 passes,
    -ln(1 - 0.995) = 5.30 does not."""
    r = synthesize(parse_design(_with(CASE1, "h = 1e-5", "h = 1e-5\ndiscrete_margin = 0.99"), "m.toml"))
    assert r.discrete.margin == 0.99 and r.discrete.threshold == pytest.approx(0.01 ** 1e-5, rel=1e-15)
    with pytest.raises(VerificationError, match=r"decays too slowly for rule 4: spectral radius 1 - 4\.645e-05 .*"
                                                r"\(1 - discrete_margin\)\^h = 1 - 5\.298e-05"):
        synthesize(parse_design(_with(CASE1, "h = 1e-5", "h = 1e-5\ndiscrete_margin = 0.995"), "m.toml"))


def test_discrete_report_keys(case1):
    from tsgyro_rt.export import report_dict, report_text

    js = report_dict(case1)["discrete_spectral_radius"]
    assert len(js["rules"]) == 4 and js["blends_max"] == max(js["rules"]) and js["margin"] == 1e-3
    assert js["common_lyapunov"] is True and 0 < js["contraction"] < 1 and js["states"] == 6
    txt = report_text(case1)
    assert re.search(r"discrete stability \(forward Euler, 6 error states\): spectral radius per rule "
                     r"1 - 8\.645e-05, 1 - 8\.645e-05, 1 - 6\.146e-05, 1 - 4\.645e-05; blends max 1 - 4\.645e-05", txt)
    assert "discrete common Lyapunov P (Stein): yes" in txt


# --------------------------------------------------------------------------------------
# float fit of the exported constants
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("edits,pattern", [
    ([("eta = [10, 3, 20, 30]", "eta = [1e39, 3, 20, 30]")], r"eta\[0\] = 1e\+39 overflows to inf in float"),
    ([("p = [3, 4, 3, 7]", "p = [999999999, 4, 3, 7]"), ("q = [4, 5, 4, 8]", "q = [1000000000, 5, 4, 8]")],
     r"alpha\[0\] = 0\.999999999 rounds to 1\.0 in float, not in \(0, 1\)"),
    ([("m = [7, 7, 5, 3]", "m = [7, 7, 5, 1000000001]"), ("n = [4, 5, 4, 2]", "n = [4, 5, 4, 1000000000]")],
     r"beta\[3\] = 1\.000000001 rounds to 1\.0 in float, not > 1"),
    ([("delta = 100.0", "delta = 0.0"), ("h = 1e-5", "h = 1e-50")],
     r"h = 1e-50 rounds to 0 in float \(tsg_init needs h > 0\)"),
])
def test_float_misfit_is_a_warning_matching_the_float_tsg_init(edits, pattern):
    """The double build works (synth succeeds); the float build's tsg_init rejects exactly these constants."""
    from tsgyro_rt.controller import Controller
    from tsgyro_rt.errors import TsgError
    from tsgyro_rt.export import report_dict, report_text
    from tsgyro_rt.params import from_synthesis

    text = CASE1
    for old, new in edits:
        text = _with(text, old, new)
    r = synthesize(parse_design(text, "f.toml"))
    assert len(r.float_problems) == 1 and re.search(pattern, r.float_problems[0]), r.float_problems
    assert "WARNING: a float build's tsg_init would reject these constants" in report_text(r)
    js = report_dict(r)
    assert js["float_build_ok"] is False and js["float_build_problems"] == list(r.float_problems)
    sp = from_synthesis(r)
    Controller(sp, "double")  # accepted
    with pytest.raises(TsgError, match="invalid controller parameters"), np.errstate(over="ignore"):
        Controller(sp, "float")


def test_float_check_mirrors_tsg_init_field_by_field(case1_params):
    """Each condition of tsg_init (csrc/tsg_ctrl.c) in float, against the compiled float core."""
    from tsgyro_rt.controller import Controller
    from tsgyro_rt.errors import TsgError
    from tsgyro_rt.synth import float_build_problems

    sp = case1_params
    assert float_build_problems(sp) == ()
    Controller(sp, "float")
    bad = {"inv_xmax2": sp.with_(inv_xmax2=1e-50), "inv_ymax2": sp.with_(inv_ymax2=1e-46),
           "ad": sp.with_(ad=1.5), "bd": sp.with_(bd=1e39), "h": sp.with_(h=1e-46),
           "A[0][2][0]": sp.with_(A=np.where(np.arange(64).reshape(4, 4, 4) == 8, 1e40, sp.A)),
           "L[3][1][1]": sp.with_(L=np.where(np.arange(32).reshape(4, 4, 2) == 27, -1e40, sp.L)),
           "chi[2]": sp.with_(chi=np.array([5.0, 2.0, 4e38, 20.0])),
           "u_max[1]": sp.with_(u_max=np.array([0.0, 1e300, 0.0, 0.0]))}
    for what, p in bad.items():
        probs = float_build_problems(p)
        assert len(probs) == 1 and probs[0].startswith(what), (what, probs)
        with pytest.raises(TsgError, match="invalid controller parameters"), np.errstate(over="ignore"):
            Controller(p, "float")
    ok = sp.with_(inv_xmax2=1e-40, ad=1.0, h=2e-45)  # subnormal in float, still > 0
    assert float_build_problems(ok) == ()
    Controller(ok, "float")


@pytest.mark.parametrize("lam,pattern", [
    ("[1e308, 50]", r"^lambda\[0\] = 1e\+308 overflows to inf in float$"),
    ("[1e-300, 1e-300]", r"^lambda\[0\] = 1e-300 rounds to 0 in float \(tsg_init needs lambda > 0\)$"),
])
def test_float_check_covers_a_force_designs_lambda(lam, pattern):
    """synth's float check and the float tsg_init agree on lambda (it said float_build_ok before)."""
    from tsgyro_rt.controller import Controller
    from tsgyro_rt.errors import TsgError
    from tsgyro_rt.export import report_dict
    from tsgyro_rt.params import from_synthesis

    text = re.sub(r"^lambda = .*$", f"lambda = {lam}", (GAINS / "force_case1.toml").read_text(), flags=re.M)
    r = synthesize(parse_design(text, "f.toml"))
    assert r.float_problems and re.search(pattern, r.float_problems[0]), r.float_problems
    assert report_dict(r)["float_build_ok"] is False
    sp = from_synthesis(r)
    Controller(sp, "double")
    with pytest.raises(TsgError, match="invalid controller parameters"), np.errstate(over="ignore"):
        Controller(sp, "float")


@pytest.mark.parametrize("mode", ["paper", "force"])
def test_float_check_agrees_with_the_float_tsg_init_on_every_field(case1_params, mode):
    """Every entry of every field of tsg_params_t set past float's range or below its smallest number:
    float_build_problems() reports a problem exactly when the compiled float tsg_init rejects constants that
    the double build takes (lambda was missed: its overflow and its rounding to 0 in force mode)."""
    from tsgyro_rt.controller import Controller
    from tsgyro_rt.errors import TsgError
    from tsgyro_rt.export import read_header
    from tsgyro_rt.params import SHAPES
    from tsgyro_rt.synth import float_build_problems

    sp = case1_params if mode == "paper" else read_header(GAINS / "force_case1.h").params
    assert float_build_problems(sp) == ()
    disagree = []
    for name, shape in SHAPES.items():
        if name in ("actuation", "dob_method"):
            continue
        base = np.asarray(getattr(sp, name), dtype=float)
        for flat in range(max(1, base.size)):
            for value in (1e39, -1e39, 1e-300):
                v = base.copy().reshape(-1) if shape else base.copy()
                if shape:
                    v[flat] = value
                    v = v.reshape(shape)
                else:
                    v = np.float64(value)
                p = sp.with_(**{name: v if shape else float(v)})
                try:  # only constants the double build takes (the float check is about float alone)
                    with np.errstate(over="ignore"):
                        Controller(p, "double")
                except TsgError:
                    continue
                try:
                    with np.errstate(over="ignore"):
                        Controller(p, "float")
                    rejected = False
                except TsgError:
                    rejected = True
                if bool(float_build_problems(p)) != rejected:
                    disagree.append((name, flat, value, rejected))
    assert not disagree, disagree


@pytest.mark.parametrize("which", ["L", "M"])
def test_a_huge_given_gain_names_its_own_key(which):
    """A given augmented design with one huge entry in M names [observer].M (it named [observer].L before)."""
    import json

    from tsgyro_rt.errors import SynthesisError

    rep = json.loads((GAINS / "paper_case1_aug.json").read_text())
    gains = {"L": np.array(rep["L"]), "M": np.array(rep["M"])}
    gains[which][2, 1, 0] = 1e30
    text = (GAINS / "paper_case1_aug.toml").read_text().replace(
        'method = "lmi"', f'method = "given"\nL = {gains["L"].tolist()}\nM = {gains["M"].tolist()}', 1)
    with pytest.raises(SynthesisError, match=rf"a.toml: \[observer\]\.{which} \(rule 3\): after state balancing"):
        synthesize(parse_design(text, "a.toml"))
