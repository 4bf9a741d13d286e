"""The augmented disturbance observer (DESIGN.md section 4.1): design keys, synthesis, step, SIL goals.

d is estimated as a state (d' = 0) of one 6x6 observer per rule, La_i = [L_i; M_i], synthesized
with one common P by the strip LMIs; the step advances dhat+ = dhat + h sum_i w_i M_i ey. SIL
figures are the true position error max over t > 0.7 of a 1.0 run per axis; the assertions have
margins against the measured figures (docs/performance.md), not wall-clock limits.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from conftest import GAINS
from test_codegen import _outputs, _same_bits
from tsgyro_rt.cli import main
from tsgyro_rt.codegen import step_source
from tsgyro_rt.controller import Controller
from tsgyro_rt.design import load_design, parse_design
from tsgyro_rt.equivalence import random_cases, random_walk
from tsgyro_rt.errors import DesignError, TsgError, VerificationError
from tsgyro_rt.export import header_for_params, read_header, report_dict
from tsgyro_rt.model import C, E, weights_from_fractions
from tsgyro_rt.params import DOB_AUGMENTED, DOB_PAPER, check_params, from_synthesis
from tsgyro_rt.reference import ReferenceController
from tsgyro_rt.synth import synthesize

AUG = GAINS / "paper_case1_aug.toml"
TEXT = AUG.read_text()


def _design(text: str):
    return parse_design(text, "aug.toml")


@pytest.fixture(scope="module")
def aug():
    return synthesize(load_design(AUG))


@pytest.fixture(scope="module")
def inputs():
    return random_cases(800, seed=41), random_walk(3000, seed=42)


# ---------------------------------------------------------------- design file


@pytest.mark.parametrize("key,value", [("T", "1e-5"), ("zeta", "1.0"), ("delta", "100.0"), ("eps", "1000.0")])
def test_paper_filter_keys_are_refused_in_augmented_mode(key, value):
    text = TEXT.replace('method = "augmented"', f'method = "augmented"\n{key} = {value}')
    with pytest.raises(DesignError, match=rf"aug.toml: \[dob\]\.{key}: belongs to the paper's DOB filter"):
        _design(text)


def test_m_without_augmented_mode_is_refused():
    text = (GAINS / "paper_case1.toml").read_text().replace(
        'method = "lmi"', 'method = "given"\nL = ' + json.dumps(np.zeros((4, 4, 2)).tolist())
        + '\nM = ' + json.dumps(np.zeros((4, 2, 2)).tolist()))
    with pytest.raises(DesignError, match=r"\[observer\]\.M: disturbance gains M belong to \[dob\] method"):
        _design(text)


def test_m_with_synthesized_gains_and_given_l_without_m_are_refused():
    with pytest.raises(DesignError, match=r"\[observer\]\.M: given gains are only read with method = \"given\""):
        _design(TEXT.replace('objective = "min_gain"', 'objective = "min_gain"\nM = '
                             + json.dumps(np.zeros((4, 2, 2)).tolist())))
    with pytest.raises(DesignError, match=r"\[observer\]\.M: .* needs M"):
        _design(TEXT.replace('method = "lmi"', 'method = "given"\nL = ' + json.dumps(np.zeros((4, 4, 2)).tolist())))
    with pytest.raises(DesignError, match=r"\[dob\]\.method: unknown value 'integral'"):
        _design(TEXT.replace('method = "augmented"', 'method = "integral"'))


def test_m_has_the_shape_of_4_rules_x_2_x_2():
    text = TEXT.replace('method = "lmi"', 'method = "given"\nL = ' + json.dumps(np.zeros((4, 4, 2)).tolist())
                        + '\nM = ' + json.dumps(np.zeros((4, 2, 3)).tolist()))
    with pytest.raises(DesignError, match=r"\[observer\]\.M\[0\]\[0\]: wrong shape"):
        _design(text)


def test_cli_synth_of_a_bad_augmented_design_is_one_line_and_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(TEXT.replace('method = "augmented"', 'method = "augmented"\neps = 1000.0'))
    assert main(["synth", str(bad), "--header", str(tmp_path / "x.h"), "--json", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("tsgyro-rt: error: ") and "[dob].eps" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


# ---------------------------------------------------------------- synthesis


def _closed_loops(rep: dict) -> np.ndarray:
    """Aa_i - La_i Ca built here from the report's A, L, M (not with the package's helpers)."""
    out = []
    for A, L, M in zip(np.array(rep["A"]), np.array(rep["L"]), np.array(rep["M"])):
        Aa = np.zeros((6, 6))
        Aa[:4, :4] = A
        Aa[2, 4] = Aa[3, 5] = 1.0
        La = np.vstack([L, M])
        Ca = np.zeros((2, 6))
        Ca[0, 0] = Ca[1, 1] = 1.0
        out.append(Aa - La @ Ca)
    return np.array(out)


def test_synthesis_verified_by_an_independent_eigenvalue_computation(aug):
    rep = report_dict(aug)
    assert rep["dob_method"] == "augmented" and np.array(rep["M"]).shape == (4, 2, 2)
    assert np.array(rep["P"]).shape == (6, 6) and np.all(np.linalg.eigvalsh(np.array(rep["P"])) > 0)
    F = _closed_loops(rep)
    for i, (a, b) in enumerate(rep["regions"]):
        lam = np.linalg.eigvals(F[i])
        assert np.all(lam.real < -a) and np.all(lam.real > -b), (i, lam)
        got = np.array([complex(re, im) for re, im in rep["eigenvalues"][i]])
        np.testing.assert_allclose(np.sort_complex(lam), np.sort_complex(got), rtol=1e-9)
    a, b = min(r[0] for r in rep["regions"]), max(r[1] for r in rep["regions"])
    for sx in np.linspace(0, 1, 7):
        for sy in np.linspace(0, 1, 7):
            lam = np.linalg.eigvals(np.tensordot(weights_from_fractions(sx, sy), F, axes=1))
            assert np.all(lam.real < -a) and np.all(lam.real > -b)
    # the common P certifies every rule's strip: He(P F_i) + 2 a P < 0 < He(P F_i) + 2 b P
    P = np.array(rep["P"])
    for f, (a, b) in zip(F, rep["regions"]):
        he = P @ f + f.T @ P
        assert np.linalg.eigvalsh(he + 2 * a * P).max() < 0 < np.linalg.eigvalsh(he + 2 * b * P).min()


def test_the_discrete_check_covers_the_augmented_error(aug):
    dc = aug.discrete
    assert dc.states == 6 and dc.common_lyapunov and dc.blend_samples == 441
    F = _closed_loops(report_dict(aug))
    rho = max(np.abs(np.linalg.eigvals(np.eye(6) + aug.design.h * f)).max() for f in F)
    assert rho == pytest.approx(dc.rules.max(), rel=1e-12)
    # too long a sample period for the -800 < Re < -400 poles: the forward-Euler error grows
    with pytest.raises(VerificationError, match=r"\[timing\]\.h = 0\.001: the sampled estimation error .* grows"):
        synthesize(_design(TEXT.replace("h = 1e-5 ", "h = 1e-3 ")))


def test_the_dc_residual_is_zero(aug):
    assert np.all(aug.dob_dc_residual <= 1e-12), aug.dob_dc_residual
    paper = synthesize(load_design(GAINS / "paper_case1.toml"))
    assert np.all(paper.dob_dc_residual > 0.1)  # the paper's DOB: proportional action leaves ~13 %
    # and in the loop: a constant d on the linear rule-4 plant, the step's dhat converges to it
    sp = Controller.from_header(GAINS / "paper_case1_aug.h").params
    A4 = np.array(sp.A[3])
    d = np.array([0.7, -1.3])
    for params, tol in ((sp, 1e-9), (Controller.from_header(GAINS / "paper_case1.h").params, None)):
        ref = ReferenceController(params)
        x = np.zeros(4)
        ref.reset(x)
        for _ in range(20000):  # 0.2 model time, > 50 time constants of the -400 poles
            u, _ = ref.step(C @ x, np.zeros(4), np.zeros(4))
            x = x + params.h * (A4 @ x + u + E @ d)
        res = np.abs(d - ref.lhat).max() / np.abs(d).max()
        if tol is not None:
            assert res < tol, res
        else:
            assert res > 0.05, res


def test_the_text_report_gives_the_mode_the_augmented_eigenvalues_and_the_residual(tmp_path, capsys):
    assert main(["synth", str(AUG), "--header", str(tmp_path / "a.h")]) == 0
    out = capsys.readouterr().out
    assert "dob: augmented" in out and "eigenvalues of Aa_i - La_i Ca" in out
    assert "augmented error (6x6) eigenvalues per rule" in out
    assert "|d - dhat| / |d| per rule: 0, 0, 0, 0 (0 to rounding" in out
    assert "#define TSG_PAPER_CASE1_AUG_DOB TSG_DOB_AUGMENTED" in (tmp_path / "a.h").read_text()


def test_every_header_names_its_dob_and_reads_back():
    for h in sorted(GAINS.glob("*.h")):
        text = h.read_text()
        info = read_header(h)
        want = "AUGMENTED" if h.stem.endswith("_aug") else "PAPER"
        assert f"#define TSG_{info.name}_DOB TSG_DOB_{want}" in text
        assert info.params.dob_method == (DOB_AUGMENTED if want == "AUGMENTED" else DOB_PAPER)
    info = read_header(GAINS / "paper_case1_aug.h")
    rep = json.loads((GAINS / "paper_case1_aug.json").read_text())
    assert np.array_equal(info.params.M, np.array(rep["M"])) and info.params.ad == 1.0 and info.params.bd == 0.0


def test_step_constants_refuse_m_with_the_paper_dob_and_unknown_methods():
    sp = Controller.from_header(GAINS / "paper_case1.h").params
    with pytest.raises(TsgError, match="StepParams.M: must be 0 with the paper's DOB"):
        check_params(sp.with_(M=np.ones((4, 2, 2))))
    with pytest.raises(TsgError, match="StepParams.dob_method: expected 0"):
        check_params(sp.with_(dob_method=2))


def test_tsg_init_refuses_an_unknown_dob_method():
    ctl = Controller.from_header(GAINS / "paper_case1_aug.h")
    b = ctl.binding
    p = b.ffi.new("tsg_params_t *", b.params[0])
    inst = b.ffi.new("tsg_instance_t *")
    assert b.lib.tsg_init(inst, p) == 0
    p.dob_method = 2
    assert b.lib.tsg_init(inst, p) == b.lib.TSG_STATUS_ERR_ARG


# ---------------------------------------------------------------- the step


def test_one_step_advances_dhat_by_h_times_the_blended_m():
    """dhat+ = dhat + h sum_i w_i M_i ey, computed here with numpy (to rounding), in the C step."""
    sp = Controller.from_header(GAINS / "paper_case1_aug.h").params
    ctl = Controller(sp)
    rng = np.random.default_rng(3)
    for _ in range(20):
        x0 = rng.normal(size=4)
        ctl.reset(x0)
        y = rng.normal(scale=4.0, size=2)
        ctl.step(y, rng.normal(size=4), rng.normal(size=4))
        w = weights_from_fractions(min(y[0] ** 2 / 100, 1.0), min(y[1] ** 2 / 100, 1.0))
        want = sp.h * (np.tensordot(w, sp.M, axes=1) @ (y - x0[:2]))
        np.testing.assert_allclose(ctl.lhat, want, rtol=1e-9)


def _odd(params):
    """Augmented constants with M entries that are 0 in every rule, equal in every rule, or 1."""
    M = np.array(params.M, dtype=float)
    M[:, 0, 1] = 0.0
    M[:, 1, 0] = M[3, 1, 0]
    M[:, 1, 1] = 1.0
    return params.with_(M=M)


@pytest.mark.parametrize("stem", ["paper_case1_aug", "force_case1_aug"])
@pytest.mark.parametrize("odd", [False, True])
def test_generic_specialized_and_reference_steps_are_bit_identical(tmp_path, inputs, stem, odd):
    p = Controller.from_header(GAINS / f"{stem}.h").params
    p = _odd(p) if odd else p
    (tmp_path / "x.h").write_text(header_for_params(p, "x", comment="test constants"))
    (tmp_path / "x_step.c").write_text(step_source(p, "x", "x.h"))
    cases, walk = inputs
    for precision, fast_pow in (("double", False), ("double", True), ("float", False), ("float", True)):
        gen = Controller.from_header(tmp_path / "x.h", precision=precision, fast_pow=fast_pow)
        spec = Controller.from_header(tmp_path / "x.h", precision=precision, fast_pow=fast_pow,
                                      step=tmp_path / "x_step.c")
        a, b = _outputs(gen, cases, walk), _outputs(spec, cases, walk)
        assert _same_bits(a, b), f"{precision} fast_pow={fast_pow}: {np.sum(a != b)} differ"
        if precision == "double":
            ref = ReferenceController(p, fast_pow=fast_pow)
            c = _reference_outputs(ref, cases, walk)
            assert _same_bits(a, c), f"reference fast_pow={fast_pow}: {np.sum(a != c)} differ"


def _reference_outputs(ref: ReferenceController, cases, walk) -> np.ndarray:
    rows = []
    for x0, steps in cases:
        ref.reset(x0)
        for y, r, v in steps:
            u, st = ref.step(y, r, v)
            rows.append(np.r_[u, ref.xhat, ref.lhat, float(st)])
    Y, R, V = walk
    ref.reset(None)
    res = ref.run(Y, R, V)
    rows.append(np.c_[res["u"], res["xhat"], res["lhat"], res["status"].astype(float)].ravel())
    return np.concatenate([np.ravel(r) for r in rows])


def test_the_paper_dob_ignores_m_only_when_the_method_says_so(tmp_path):
    """The dob_method switch is read: the same constants with dob_method 0 run the paper's filter."""
    p = Controller.from_header(GAINS / "paper_case1_aug.h").params
    aug, paper = Controller(p), Controller(p.with_(dob_method=DOB_PAPER, M=np.zeros((4, 2, 2)), bd=2.0))
    for c in (aug, paper):
        c.reset(np.zeros(4))
        c.step([0.01, -0.02], np.zeros(4), np.zeros(4))
    assert not np.allclose(aug.lhat, paper.lhat)
    np.testing.assert_array_equal(paper.lhat, [0.02, -0.04])


def test_replay_of_an_augmented_header_writes_dhat(tmp_path):
    import csv

    ctl = Controller.from_header(GAINS / "paper_case1_aug.h")
    rows = [[0.01, -0.02, 0, 0, 0, 0, 0, 0, 0, 0], [0.011, -0.018, 0, 0, 0, 0, 0, 0, 0, 0]]
    (tmp_path / "in.csv").write_text("y1,y2,r1,r2,r3,r4,v1,v2,v3,v4\n" + "\n".join(",".join(map(str, r)) for r in rows))
    assert main(["replay", "--header", str(GAINS / "paper_case1_aug.h"), "--inputs", str(tmp_path / "in.csv"),
                 "--out", str(tmp_path / "out.csv")]) == 0
    out = list(csv.DictReader((tmp_path / "out.csv").open()))
    ctl.reset(None)
    for row, r in zip(out, rows):
        ctl.step(r[:2], r[2:6], r[6:])
        assert [float(row["lhat1"]), float(row["lhat2"])] == ctl.lhat.tolist()


def test_golden_vectors_of_an_augmented_design_replay_on_the_compiled_core(tmp_path, capsys):
    out = tmp_path / "vec"
    assert main(["vectors", "--design", str(AUG), "--out", str(out), "--steps", "300"]) == 0
    assert main(["compare", "--design", str(AUG), "--random-steps", "2000"]) == 0


# ---------------------------------------------------------------- SIL goals


def _position_error(r) -> np.ndarray:
    m = r.t > 0.7
    return np.abs(r.Xr[m, :2] - r.X[m, :2]).max(axis=0)


def _noisy(name: str):
    import dataclasses

    from tsgyro_rt.scenario import load_scenario

    sc = load_scenario(name)
    return dataclasses.replace(sc, noise_rms=np.array([1e-5, 1e-5]), sensor_seed=7)


@pytest.fixture(scope="module")
def sil_errors():
    from tsgyro_rt.scenario import load_scenario
    from tsgyro_rt.sil import run

    out = {}
    for name in ("paper_case1", "paper_case1_aug", "force_case1", "force_case1_aug"):
        out[name] = _position_error(run(load_scenario(name)))
        out[name + "+noise"] = _position_error(run(_noisy(name)))
    return out


def test_sil_without_noise_100x_less_true_position_error(sil_errors):
    ratio = sil_errors["paper_case1"] / sil_errors["paper_case1_aug"]
    assert np.all(ratio >= 200.0), ratio  # goal 100x; measured 451x / 432x


def test_sil_with_noise_no_larger_true_position_error(sil_errors):
    ratio = sil_errors["paper_case1_aug+noise"] / sil_errors["paper_case1+noise"]
    assert np.all(ratio <= 0.75), ratio  # goal <= 1; measured 0.50 / 0.23


def test_sil_force_mode_with_the_augmented_dob(sil_errors):
    """Force mode: the floor (h/2) max|r_p''| / lambda of DESIGN.md 6.2 (1.7e-6 / 3.1e-6) bounds the gain."""
    ratio = sil_errors["force_case1_aug"] / sil_errors["force_case1"]
    assert np.all(ratio <= 0.5), ratio  # measured 0.14 / 0.25
    ratio = sil_errors["force_case1_aug+noise"] / sil_errors["force_case1+noise"]
    assert np.all(ratio <= 1.0), (ratio, sil_errors)


# ---------------------------------------------------------------- FMU and the Cortex-M4F


@pytest.mark.parametrize("specialized", [False, True])
def test_fmu_lhat_outputs_are_dhat(tmp_path, specialized):
    from test_fmu import Slave

    path = tmp_path / "aug.fmu"
    assert main(["fmu", str(AUG), "--out", str(path)] + (["--specialized"] if specialized else [])) == 0
    rng = np.random.default_rng(9)
    rows = np.hstack([rng.normal(scale=0.02, size=(50, 2)), rng.normal(size=(50, 8))])
    slave = Slave(path)
    slave.start()
    out, _ = slave.run(rows)
    slave.close()
    # the FMU synthesizes the TOML: compare with the same synthesis (another machine's solver may
    # give the committed header other last digits; test_export checks those to 1e-9)
    ctl = Controller(from_synthesis(synthesize(load_design(AUG))))
    res = ctl.run(rows[:, :2], rows[:, 2:6], rows[:, 6:])
    assert _same_bits(np.ascontiguousarray(out[:, 8:10]), np.ascontiguousarray(res.lhat))
    assert np.all(res.lhat != 0.0)


def test_specialized_augmented_step_on_the_m4f(tmp_path):
    from test_target import _need_cross
    from tsgyro_rt.target import compare_host, cross_build, emulate, header_trace, summarize

    _need_cross()
    header, step = GAINS / "paper_case1_aug.h", GAINS / "paper_case1_aug_step.c"
    Y, R, V, x0 = header_trace(1000, header)
    build = cross_build(header, tmp_path, step=step)
    emu = emulate(build.elf, Y, R, V, x0)
    cmp = compare_host(emu, header, Y, R, V, x0, tolerance_ulp=0)
    assert cmp.identical_steps == 1000 and cmp.ok(), cmp.text()
    rep = summarize(build, emu, None, 168.0, 1e5, 1e-5, 1.0)
    assert rep["cycles_max_p3"] <= 840, rep["cycles_max_p3"]  # measured 832 (paper_case1's step: 831)
    assert build.data_bytes == 0 and build.bss_bytes == 0


def test_python_control_error_model_of_the_augmented_dob_has_zero_dc_gain(aug):
    from tsgyro_rt.interop_control import error_systems

    sysd = error_systems(aug).dob
    for i, s in enumerate(sysd):
        g = np.asarray(s.dcgain())
        assert np.abs(g[4:]).max() < 1e-9, g[4:]
        np.testing.assert_allclose(np.sort_complex(s.poles()), np.sort_complex(aug.eigenvalues[i]), rtol=1e-8)


def test_sil_help_and_show_name_the_augmented_scenarios(capsys):
    with pytest.raises(SystemExit):
        main(["sil", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "paper_case1_aug, force_case1_aug" in out
    assert main(["sil", "paper_case1_aug", "--show"]) == 0
    shown = capsys.readouterr().out
    assert re.search(r'^design = ".*paper_case1_aug\.toml"$', shown, re.M) and "force_case1" not in shown


def test_float_build_check_covers_m():
    from tsgyro_rt.synth import float_build_problems

    sp = Controller.from_header(GAINS / "paper_case1_aug.h").params
    assert float_build_problems(sp) == ()
    M = np.array(sp.M)
    M[2, 1, 0] = 1e39
    assert float_build_problems(sp.with_(M=M)) == ("M[2][1][0] = 1e+39 overflows to inf in float",)


def test_given_augmented_gains_verify_like_synthesized_ones(aug):
    rep = report_dict(aug)
    text = TEXT.replace('method = "lmi"', 'method = "given"\nL = ' + json.dumps(rep["L"]) + "\nM = "
                        + json.dumps(rep["M"]))
    given = synthesize(_design(text))
    assert given.certificate == "per-rule" and given.discrete.states == 6
    np.testing.assert_array_equal(given.M, aug.M)
    np.testing.assert_allclose(given.eigenvalues, aug.eigenvalues, rtol=1e-12)
    assert np.all(given.dob_dc_residual <= 1e-12)
    bad = np.array(rep["M"])
    bad[0] *= -1.0  # rule 1's disturbance gain of the wrong sign: d - dhat grows
    with pytest.raises(VerificationError, match=r"rule 1: eigenvalue outside its region"):
        synthesize(_design(TEXT.replace('method = "lmi"', 'method = "given"\nL = ' + json.dumps(rep["L"])
                                        + "\nM = " + json.dumps(bad.tolist()))))


def test_bench_of_the_augmented_step_from_the_command_line(capsys):
    assert main(["bench", "--header", str(GAINS / "paper_case1_aug.h"), "--specialized", "--steps", "2000"]) == 0
    assert "paper_case1_aug_step.c" in capsys.readouterr().out


def test_scenario_dob_false_switches_the_augmented_dob_off():
    """``dob = false`` leaves the estimate at 0 in both DOB modes (bd = 0 alone would not touch M)."""
    from tsgyro_rt import sil
    from tsgyro_rt.scenario import BUILTIN, parse_scenario
    from tsgyro_rt.resources import gains_dir

    for name in ("paper_case1_aug", "paper_case1"):
        text = BUILTIN[name] + "\ndob = false\n" if "\n[" not in BUILTIN[name] else None
        if text is None:  # put the top-level key before the first table
            head, sep, tail = BUILTIN[name].partition("\n[")
            text = head + "\ndob = false\n" + sep + tail
        sc = parse_scenario(text, f"<{name}, dob off>", base=gains_dir())
        assert sc.dob is False
        run = sil.run(sc, duration=0.01, trace_every=1)
        assert np.all(run.lhat == 0.0), name
        on = sil.run(parse_scenario(BUILTIN[name], name, base=gains_dir()), duration=0.01, trace_every=1)
        assert np.any(on.lhat != 0.0), name
