"""SIL harness: plant, the paper's closed loops, DOB, robustness, faults, reproducibility, options."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from tsgyro_rt import metrics, sil
from tsgyro_rt.cli import main
from tsgyro_rt.controller import core_module
from tsgyro_rt.design import load_design
from tsgyro_rt.errors import DesignError
from tsgyro_rt.model import coefficients, nonlinear_rhs
from tsgyro_rt.plant import Plant
from tsgyro_rt.reference import STATUS_ERR_INPUT
from tsgyro_rt.scenario import load_scenario, parse_scenario

from conftest import GAINS

STIFF = ("c1", "c2", "d1", "d2", "e1", "e2")


@pytest.fixture(scope="module")
def case1_sc():
    return load_scenario("paper_case1")


@pytest.fixture(scope="module")
def case1_run(case1_sc):
    return sil.run(case1_sc)  # 1.0 model time = 100,000 steps


def first_settled(t, e, band):
    out = np.flatnonzero(np.abs(e) > band)
    return 0.0 if out.size == 0 else t[out[-1] + 1]


def test_c_plant_rhs_equals_the_model():
    mod = core_module()
    ffi = mod.ffi
    k = coefficients(load_design(GAINS / "paper_case1.toml").plant)
    c = ffi.new("tsg_plant_coef_t *")
    for n in ("a1", "a2", "b1", "b2", "c1", "c2", "d1", "d2", "e1", "e2"):
        setattr(c, n, getattr(k, n))
    rng = np.random.default_rng(0)
    for _ in range(50):
        X, u, d = rng.normal(size=4) * 5, rng.normal(size=4) * 100, rng.normal(size=2)
        out = ffi.new("double[4]")
        mod.lib.tsg_plant_rhs(c, ffi.new("double[4]", list(X)), ffi.new("double[4]", list(u)),
                              ffi.new("double[2]", list(d)), out)
        np.testing.assert_allclose(list(out), nonlinear_rhs(k, X, u, d), rtol=1e-13, atol=1e-9)


def test_c_loop_integrates_like_the_numpy_plant(case1_sc):
    """The plant trajectory of the C loop equals RK4 in numpy driven by the same applied inputs."""
    run = sil.run(case1_sc, duration=0.02)
    k = coefficients(load_design(case1_sc.design).plant)
    plant = Plant(k, case1_sc.substeps)
    X = case1_sc.x0.copy()
    for i in range(len(run.t)):
        np.testing.assert_allclose(run.X[i], X, rtol=1e-12, atol=1e-14)
        X = plant.advance(X, run.u_applied[i], run.t[i], run.h, lambda t: case1_sc.disturbance(np.array([t]))[0])


def test_case1_sliding_variables_converge(case1_run):
    s = case1_run.Xr - case1_run.Xhat
    t = case1_run.t
    assert first_settled(t, s[:, 0], 1e-6) <= 0.12  # DESIGN.md 7: 0.094-0.104 expected
    assert np.all(np.abs(s[-1]) <= 1e-9)
    assert np.all(case1_run.status == 0)


def test_case1_true_position_error_is_small_but_not_the_papers(case1_run):
    """True error X_r - X: ~1e-5 (disturbance residual of the DOB), not the paper's 1e-12 (docs/verification.md)."""
    e = np.abs(case1_run.Xr - case1_run.X)[50000:, :2]
    assert e.max() < 1e-4
    assert e.max() > 1e-8  # it is not the s metric


def test_case2_settling_follows_the_discrete_sliding_law():
    """Case 2: T_e1 equals the settling time of s_{k+1} = s_k - h(eta sig^a + chi sig^b) from s_0."""
    sc = load_scenario("paper_case2")
    run = sil.run(sc, duration=0.3)
    s = run.Xr - run.Xhat
    p = run.h
    eta, chi, a, b = 10.0, 5.0, 0.75, 1.75
    z, k = -0.05, 0
    while abs(z) > 1e-6:
        z = z - p * (eta * np.sign(z) * abs(z) ** a + chi * np.sign(z) * abs(z) ** b)
        k += 1
    assert first_settled(run.t, s[:, 0], 1e-6) == pytest.approx(k * p, abs=2 * p)
    assert k * p < 0.18  # the paper reports T_e1 < 0.17 for case 2
    assert np.all(np.abs(s[-1, [0, 2, 3]]) <= 1e-9)


def test_dob_reduces_the_true_tracking_error(case1_sc, case1_run):
    off = sil.run(dataclasses.replace(case1_sc, dob=False))
    w = slice(70000, 100000)
    on_err = np.abs(case1_run.Xr - case1_run.X)[w, :2].max()
    off_err = np.abs(off.Xr - off.X)[w, :2].max()
    assert off_err > 3 * on_err, (on_err, off_err)


@pytest.mark.parametrize("dev", [0.1, -0.1])
def test_robust_to_stiffness_deviation(case1_sc, dev):
    sc = dataclasses.replace(case1_sc, plant_uncertainty={k: dev for k in STIFF})
    run = sil.run(sc, duration=0.6)
    m = metrics.compute(run)
    assert np.all(np.isfinite(run.X)) and np.abs(run.X).max() < 10
    assert max(m["true_error"]["final_band"][0][1], -m["true_error"]["final_band"][0][0]) < 0.05
    assert m["s"]["settling_time"][0] is not None and m["s"]["settling_time"][0] <= 0.12
    assert m["estimation_error"]["max"][0] > 1e-4  # the mismatch shows in the metrics


def test_nan_measurements_are_flagged_held_and_recovered(case1_sc, case1_run):
    faults = (40000, 40001, 40002, 52000)
    run = sil.run(dataclasses.replace(case1_sc, nan_steps=faults))
    assert np.array_equal(np.flatnonzero(run.status), faults)
    assert np.all(run.status[list(faults)] == STATUS_ERR_INPUT)
    for k in faults:
        assert np.array_equal(run.Xhat[k + 1], run.Xhat[k])  # state held
        assert np.array_equal(run.u[k], run.u[k - 1]) or k - 1 in faults  # fault path holds the last command
    dev = np.abs(run.X - case1_run.X).max(axis=1)
    assert dev[:40000].max() == 0.0
    assert dev[90000:].max() < 0.2 * dev[40000:60000].max()
    assert np.all(np.abs(run.Xr[-1] - run.Xhat[-1]) <= 1e-9)
    assert metrics.compute(run)["status_counts"] == {"ERR_INPUT": 4}


def test_zero_fault_path_applies_zero(case1_sc):
    run = sil.run(dataclasses.replace(case1_sc, nan_steps=(500,), hold_on_error=False), duration=0.01)
    assert np.all(run.u[500] == 0) and np.all(run.u_applied[500] == 0)


def test_seeded_noisy_runs_are_reproducible_to_the_bit(tmp_path):
    text = (f'design = "{GAINS / "paper_case1.toml"}"\nduration = 0.05\n'
            "[[disturbance]]\nkind = \"noise\"\nrms = [0.5, 0.5]\nbandwidth = 50.0\nseed = 4\n"
            "[sensor]\nnoise_rms = [1e-6, 1e-6]\nquantization = 1e-7\nseed = 9\n")
    sc = parse_scenario(text, "noisy.toml")
    a, b = sil.run(sc), sil.run(sc)
    for f in ("X", "Xhat", "u", "lhat", "d", "y"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
    c = sil.run(dataclasses.replace(sc, sensor_seed=10))
    assert not np.array_equal(a.X, c.X)
    q = a.y / 1e-7
    assert np.allclose(q, np.round(q), rtol=0, atol=1e-6)  # quantized measurements


def test_delay_and_actuator_limits(case1_sc):
    run = sil.run(dataclasses.replace(case1_sc, delay=True), duration=0.01)
    assert np.all(run.u_applied[0] == 0) and np.array_equal(run.u_applied[1:], run.u[:-1])
    lim = dataclasses.replace(case1_sc, act_max=np.array([0.0, 0.0, 5000.0, 0.0]))
    run = sil.run(lim, duration=0.01)
    assert np.abs(run.u_applied[:, 2]).max() <= 5000.0
    assert np.abs(run.u[:, 2]).max() > 0  # the command itself is not limited


def test_analytic_rate_leaves_the_euler_residual(case1_sc, case1_run):
    """DESIGN.md 6: the analytic derivative leaves |s| ~ 1e-7; the discrete difference ~1e-15."""
    run = sil.run(dataclasses.replace(case1_sc, rate="analytic"))
    s_an = np.abs(run.Xr - run.Xhat)[-10000:]
    s_di = np.abs(case1_run.Xr - case1_run.Xhat)[-10000:]
    assert s_an.max() > 1e-8 and s_di.max() < 1e-13


def test_timing_is_measured_in_c(case1_run):
    m = metrics.compute(case1_run)
    assert m["budget_ns"] == pytest.approx(1e4)
    assert 0 < m["step_ns"]["median"] <= m["step_ns"]["p99"] <= m["step_ns"]["max"]
    assert m["deadline_misses"] == int(np.count_nonzero(case1_run.step_ns > 1e4))
    ts = m["time_split"]
    assert ts["step_s"] > 0 and ts["plant_s"] > 0 and ts["steps_per_s"] > 0


@pytest.mark.parametrize("text,pattern", [
    ('design = "nope.toml"\n', r"design: design file not found"),
    (f'design = "{GAINS / "paper_case1.toml"}"\n[sensor]\nnoise = 1\n', r"\[sensor\]\.noise: unknown key"),
    (f'design = "{GAINS / "paper_case1.toml"}"\nrate = "fast"\n', r"rate: unknown value 'fast'"),
    (f'design = "{GAINS / "paper_case1.toml"}"\n[[disturbance]]\nkind = "square"\n',
     r"\[disturbance\[0\]\]\.kind: unknown value"),
    (f'design = "{GAINS / "paper_case1.toml"}"\n[sensor]\nnan_steps = [-1]\n', r"nan_steps: must be a list"),
])
def test_bad_scenario_files_name_the_key(text, pattern):
    with pytest.raises(DesignError, match=pattern):
        parse_scenario(text, "s.toml")


def test_sil_cli_writes_traces_metrics_and_figures(tmp_path, capsys):
    sc = tmp_path / "short.toml"
    sc.write_text(f'name = "short"\ndesign = "{GAINS / "paper_case1.toml"}"\nheader = "{GAINS / "paper_case1.h"}"\n'
                  "duration = 0.15\n")
    out = tmp_path / "o"
    assert main(["sil", str(sc), "--out", str(out)]) == 0
    txt = capsys.readouterr().out
    assert "metric" in txt and "this run" in txt and "s = X_r - Xhat" in txt and "true X_r - X" in txt
    tr = np.load(out / "traces.npz")
    for k in ("t", "X", "Xhat", "X_r", "u", "d", "lhat", "status", "step_ns"):
        assert k in tr.files, k
    assert tr["X"].shape == (15000, 4)
    m = json.loads((out / "metrics.json").read_text())
    for key in ("s", "true_error"):
        assert len(m[key]["settling_time"]) == 4 and len(m[key]["overshoot"]) == 4
        assert len(m[key]["band"]) == 4
        assert all(b is None or (len(b) == 2 and b[0] <= b[1]) for b in m[key]["band"])
        assert np.array(m[key]["final_band"], dtype=float).shape == (4, 2)
    assert m["s"]["settling_time"][1] is None and m["s"]["band"][1] is None  # y has not settled by 0.15
    for k in ("median", "p99", "max"):
        assert m["step_ns"][k] > 0
    assert "budget_ns" in m and "deadline_misses" in m and len(m["dob_error_rms"]) == 2
    for f in ("states", "errors", "errors_log", "disturbance", "control"):
        assert (out / f"{f}.png").stat().st_size > 10000


def test_sil_cli_bad_scenario_is_one_line(tmp_path, capsys):
    assert main(["sil", "no_such_case"]) == 2
    assert "neither a built-in scenario" in capsys.readouterr().err
    assert main(["sil", "paper_case1", "--show"]) == 0
    assert 'name = "paper_case1"' in capsys.readouterr().out


def test_progress_line(case1_sc):
    import io

    buf = io.StringIO()
    sil.run(case1_sc, duration=0.5, progress=sil.progress_printer(buf, min_seconds=0.0))
    out = buf.getvalue()
    assert "50000/50000 steps (100.0 %)" in out and out.endswith("\n") and "steps/s" in out


def test_saved_inputs_replay_the_sil_run_exactly(tmp_path):
    """inputs.csv of `sil --save-inputs`, replayed through the C step, reproduces the SIL's estimates."""
    from tsgyro_rt.controller import Controller
    from tsgyro_rt.replay import read_inputs

    out = tmp_path / "o"
    assert main(["sil", "paper_case1", "--duration", "0.02", "--out", str(out), "--no-plots", "--save-inputs"]) == 0
    tr = np.load(out / "traces.npz")
    Y, R, V = read_inputs(out / "inputs.csv")
    ctl = Controller.from_header(GAINS / "paper_case1.h")
    ctl.reset(tr["Xhat"][0])
    res = ctl.run(Y, R, V)
    assert np.array_equal(res.xhat[:-1], tr["Xhat"][1:]) and np.array_equal(res.u, tr["u"])


def test_show_template_runs_from_anywhere(tmp_path, capsys, monkeypatch):
    assert main(["sil", "paper_case1", "--show"]) == 0
    text = capsys.readouterr().out.replace("duration = 1.0", "duration = 0.01")
    f = tmp_path / "elsewhere" / "mine.toml"
    f.parent.mkdir()
    f.write_text(text)
    monkeypatch.chdir(tmp_path)
    assert main(["sil", str(f), "--out", str(tmp_path / "o"), "--no-plots"]) == 0


def test_header_of_another_design_and_late_faults_are_warned(tmp_path, capsys):
    sc = tmp_path / "mix.toml"
    sc.write_text(f'design = "{GAINS / "paper_case1.toml"}"\nheader = "{GAINS / "paper_case2.h"}"\nduration = 0.01\n'
                  "[sensor]\nnan_steps = [99999]\n")
    assert main(["sil", str(sc), "--out", str(tmp_path / "o"), "--no-plots"]) == 0
    err = capsys.readouterr().err
    assert "paper_case2.h was not generated from paper_case1.toml" in err and "past the end of the run" in err


def test_sil_names_the_specialized_step_it_runs(tmp_path, capsys):
    assert main(["sil", "paper_case1", "--duration", "0.001", "--no-plots", "--out", str(tmp_path / "o")]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("sil paper_case1: design paper_case1.toml, header paper_case1.h, "
                            "specialized step paper_case1_step.c, double")
