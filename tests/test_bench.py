"""Step timing harness and `tsgyro-rt bench` (DESIGN.md section 8).

Speed is never asserted as a wall-clock limit here: the tests check that the
harness times what it claims to time, that the figures are consistent, and
(when valgrind is installed) the deterministic instruction counts.
"""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest

from tsgyro_rt import bench
from tsgyro_rt.cli import main
from tsgyro_rt.controller import Controller

from conftest import GAINS

X0 = np.array([0.005, 0.015, 0.0, 0.0])


@pytest.fixture(scope="module")
def trace(case1_trace):
    Y, R, V = (a[:300] for a in case1_trace)
    return bench.Trace(Y, R, V, X0.copy(), "test trace")


@pytest.mark.parametrize("precision", ["double", "float"])
def test_harness_returns_n_positive_times_and_runs_the_trace(case1_params, trace, precision):
    """750 steps over a 300-row trace: the instance ends where 150 steps from xhat0 end (reset at each wrap)."""
    ctl = Controller(case1_params, precision=precision)
    ns, status = bench.step_times(ctl, trace, 750, warmup=100)
    assert ns.shape == (750,) and ns.dtype == np.int64
    assert np.all(ns > 0)
    assert status & 0xFF00 == 0
    want = Controller(case1_params, precision=precision)
    want.reset(X0)
    res = want.run(trace.Y[:150], trace.R[:150], trace.V[:150])
    assert np.array_equal(ctl.xhat, res.xhat[-1]) and np.array_equal(ctl.lhat, res.lhat[-1])


def test_loop_and_clock_figures(case1_params, trace):
    ctl = Controller(case1_params)
    assert bench.loop_ns(ctl, trace, 400, repeats=2) > 0
    want = Controller(case1_params)
    want.reset(X0)
    assert np.array_equal(ctl.xhat, want.run(trace.Y[:100], trace.R[:100], trace.V[:100]).xhat[-1])
    clock = bench.clock_overhead(ctl, 1000)
    assert clock.shape == (1000,) and np.all(clock >= 0) and np.median(clock) > 0


def test_harness_rejects_bad_arguments(case1_params, trace):
    ctl = Controller(case1_params)
    with pytest.raises(bench.TsgError, match="--steps"):
        bench.step_times(ctl, trace, 0)
    with pytest.raises(bench.TsgError, match="no steps"):
        bench.Trace(np.zeros((0, 2)), np.zeros((0, 4)), np.zeros((0, 4)), X0, "empty")
    with pytest.raises(bench.TsgError, match="Y \\(n, 2\\)"):
        bench.Trace(np.zeros((3, 3)), np.zeros((3, 4)), np.zeros((3, 4)), X0, "bad")


def test_bench_command_prints_and_writes_the_figures(tmp_path, capsys):
    out = tmp_path / "b.json"
    assert main(["bench", "--header", str(GAINS / "paper_case1.h"), "--precision", "float", "--steps", "3000",
                 "--trace-steps", "200", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    for pat in (r"median\s+p99\s+p99\.9\s+max", r"clock overhead", r"budget h \* time_scale = 1e-05 \* 1 s = 10000 ns",
                r"budget h / w0 = 1e-05 / 1000 rad/s = 10 ns", r"highest loop rate", r"through cffi",
                r"numpy reference step: [0-9.]+ us = \d+ x the C median"):
        assert re.search(pat, text), pat
    d = json.loads(out.read_text())
    for key in ("median_ns", "p99_ns", "max_ns", "budget_ns", "utilization", "cffi_call_ns", "reference_ns",
                "precision"):
        assert key in d, key
    assert d["precision"] == "float" and d["steps"] == 3000
    assert d["budget_ns"] == pytest.approx(10000.0) and d["budget_physical_ns"] == pytest.approx(10.0)
    assert d["median_ns"] == pytest.approx(d["raw"]["median_ns"] - d["clock_overhead_ns"])
    assert d["utilization"]["median"] == pytest.approx(d["median_ns"] / 10000.0)
    assert d["utilization"]["worst"] == pytest.approx(d["max_ns"] / 10000.0)
    assert 0 < d["median_ns"] <= d["p99_ns"] <= d["max_ns"]
    assert d["reference_ratio"] == pytest.approx(d["reference_ns"] / d["median_ns"])
    assert d["cffi_call_ns"] > 0 and d["reference_ns"] > d["cffi_call_ns"]
    assert "instructions_per_step" not in d


@pytest.mark.parametrize("argv,pattern", [
    (["--steps", "0"], r"--steps: need at least 1"),
    (["--trace-steps", "0"], r"--trace-steps: need at least 1"),
    (["--time-scale", "-1"], r"--time-scale: must be a positive"),
    (["--header", "nonexistent.h"], r"nonexistent\.h: header file not found"),
    (["--xhat0", "1,2,3,4"], r"--xhat0: only with --trace"),
])
def test_bench_bad_inputs_are_one_line_errors(capsys, argv, pattern):
    assert main(["bench", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tsgyro-rt: error: ") and len(err.strip().splitlines()) == 1
    assert re.search(pattern, err), err


def test_bench_reads_a_recorded_trace(tmp_path, capsys, trace):
    from tsgyro_rt.replay import write_inputs

    csv = tmp_path / "sil_trace.csv"
    write_inputs(csv, trace.Y, trace.R, trace.V)
    out = tmp_path / "b.json"
    assert main(["bench", "--header", str(GAINS / "paper_case1.h"), "--trace", str(csv), "--xhat0",
                 "0.005,0.015,0,0", "--steps", "1000", "--time-scale", "2", "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    assert "sil_trace.csv (300 steps)" in d["trace"]
    assert d["budget_ns"] == pytest.approx(20000.0) and d["time_scale"] == 2.0


def test_instructions_say_so_when_valgrind_is_missing(monkeypatch, case1_params, trace, capsys):
    real = shutil.which
    monkeypatch.setattr(bench.shutil, "which", lambda name: None if name == "valgrind" else real(name))
    with pytest.raises(bench.ToolMissingError, match="valgrind is not installed"):
        bench.instructions_per_step(GAINS / "paper_case1.h", trace)
    res = bench.run_bench(Controller(case1_params), trace, bench.Budget(1e-5, 1.0, 1e3), design="x", steps=500,
                          header=GAINS / "paper_case1.h", instructions=True, reference_calls=20, cffi_calls=50)
    assert res.instructions_per_step is None and "valgrind is not installed" in (res.instructions_note or "")
    assert "instructions per step: not measured: valgrind is not installed" in bench.report_text(res)
    d = res.to_dict()
    assert d["instructions_per_step"] is None and "valgrind" in d["instructions_note"]


needs_valgrind = pytest.mark.skipif(shutil.which("valgrind") is None,
                                    reason="valgrind not installed (apt-get install valgrind): no instruction counts")


@needs_valgrind
def test_instruction_count_is_deterministic_and_scales_with_steps(trace):
    a = bench.instructions_per_step(GAINS / "paper_case1.h", trace, steps=300)
    b = bench.instructions_per_step(GAINS / "paper_case1.h", trace, steps=300)
    assert a == b and 100 < a < 10_000


@needs_valgrind
@pytest.mark.parametrize("precision,limit", [("double", 1000), ("float", 720)])
def test_step_instruction_budget_on_the_case1_trace(case1_trace, precision, limit):
    """The step budget: <= 1,000 (double) / 720 (float) instructions per step, libm included (was 1,913 / 1,396).

    The float limit was 700 before the generic step chose its actuation mode at run time (paper mode
    662 -> 712 float, 777 -> 803 double on this trace); the design-specialized step does not pay for it."""
    Y, R, V = case1_trace
    t = bench.Trace(Y, R, V, X0.copy(), "case-1")
    n = bench.instructions_per_step(GAINS / "paper_case1.h", t, precision)
    assert n <= limit, f"{precision}: {n:.0f} instructions per step"


@needs_valgrind
@pytest.mark.parametrize("precision", ["double", "float"])
def test_specialized_step_instruction_budget(case1_trace, precision):
    """The design-specialized step (gains/paper_case1_step.c) does the same work in <= 600 instructions
    (~540 measured; generic ~775 double / ~655 float), and fewer than the generic step in the same run."""
    Y, R, V = case1_trace
    t = bench.Trace(Y, R, V, X0.copy(), "case-1")
    spec = bench.instructions_per_step(GAINS / "paper_case1.h", t, precision, step=GAINS / "paper_case1_step.c")
    gen = bench.instructions_per_step(GAINS / "paper_case1.h", t, precision)
    assert spec <= 600 and spec < 0.9 * gen, f"{precision}: specialized {spec:.0f}, generic {gen:.0f}"


@needs_valgrind
def test_bench_command_with_instructions(tmp_path, capsys):
    out = tmp_path / "b.json"
    assert main(["bench", "--header", str(GAINS / "paper_case1.h"), "--steps", "500", "--trace-steps", "100",
                 "--instructions", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    m = re.search(r"instructions per step \(callgrind, tsg_step incl\. libm\): ([0-9.]+)", text)
    d = json.loads(out.read_text())
    assert m and d["instructions_per_step"] == pytest.approx(float(m.group(1)), abs=0.06)
    assert 100 < d["instructions_per_step"] <= 1000


@needs_valgrind
def test_fast_pow_build_is_counted_and_reported(tmp_path, case1_trace):
    """bench --fast-pow times and counts the -DTSG_FAST_POW core (different code, so a different count)."""
    Y, R, V = (a[:200] for a in case1_trace)
    trace = bench.Trace(Y, R, V, X0.copy(), "case-1")
    a = bench.instructions_per_step(GAINS / "paper_case1.h", trace, "float", fast_pow=True)
    b = bench.instructions_per_step(GAINS / "paper_case1.h", trace, "float", fast_pow=False)
    assert a != b and 100 < a < 2000
    out = tmp_path / "b.json"
    assert main(["bench", "--precision", "float", "--fast-pow", "--steps", "500", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["fast_pow"] is True
