"""Long SIL runs: signals in chunks, online metrics, decimated traces, bounded memory, the memory guard."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import subprocess
import tracemalloc

import numpy as np
import pytest
from scipy.signal import lfilter

from tsgyro_rt import metrics, sil
from tsgyro_rt.errors import TsgError
from tsgyro_rt.scenario import DisturbanceTerm, load_scenario, parse_scenario

from conftest import CSRC, GAINS

NOISY = (f'design = "{GAINS / "paper_case1.toml"}"\nheader = "{GAINS / "paper_case1.h"}"\nduration = 0.05\n'
         "[[disturbance]]\nkind = \"sine\"\namplitude = [1.0, -1.5]\nfrequency = [6.28, 8.6]\nphase = [0.3, -1.0]\n"
         "[[disturbance]]\nkind = \"noise\"\nrms = [0.5, 0.5]\nbandwidth = 50.0\nseed = 4\n"
         "[[disturbance]]\nkind = \"step\"\namplitude = [0.2, 0.1]\ntime = 0.013\n"
         "[sensor]\nnoise_rms = [1e-6, 2e-6]\nquantization = 1e-7\nseed = 9\nnan_steps = [10, 2999, 3000, 4321]\n")


@pytest.fixture(scope="module")
def case1_sc():
    return load_scenario("paper_case1")


@pytest.fixture(scope="module")
def case1_run(case1_sc):
    return sil.run(case1_sc)  # 1e5 steps: full-resolution traces


def small_chunks(monkeypatch, chunk: int) -> None:
    monkeypatch.setattr(sil, "CHUNK", chunk)
    monkeypatch.setattr(sil, "DIST_ROWS", 8 * chunk + 1)


def without_timing(m: dict) -> dict:
    """Metrics that do not depend on the machine's timing (two runs time their steps differently)."""
    return {k: v for k, v in m.items() if k not in ("time_split", "step_ns", "deadline_misses")}


# --------------------------------------------------------------------------------------
# signals in chunks: the same values as the whole run at once
# --------------------------------------------------------------------------------------

def whole_run_signals(sc, n: int, h: float):
    """The signals as the harness generated them for the whole run at once (the formulas before chunking)."""
    S = sc.substeps
    t = np.arange(n) * h
    A, w = sc.ref_amplitude, sc.ref_frequency
    tt = np.arange(n + 1) * h
    ph = np.outer(tt, w)
    R_all = np.hstack([A * np.sin(ph), A * w * np.cos(ph)])
    ph = np.outer(t, w)
    V_an = np.hstack([A * w * np.cos(ph), -A * w * w * np.sin(ph)])
    grid = np.arange(2 * S * n + 1) * (h / (2 * S))
    dist = np.zeros((len(grid), 2))
    for term in sc.disturbances:
        if term.kind == "sine":
            dist += term.amplitude * np.sin(np.outer(grid, term.frequency) + term.phase)
        elif term.kind == "step":
            dist += np.where((grid >= term.time)[:, None], term.amplitude, 0.0)
        else:
            dt = float(grid[1] - grid[0])
            a = math.exp(-term.bandwidth * dt)
            wn = np.random.default_rng(term.seed).standard_normal((len(grid), 2))
            out = lfilter([math.sqrt(1.0 - a * a)], [1.0, -a], wn[1:], axis=0, zi=a * wn[:1])[0]
            dist += np.vstack([wn[:1], out]) * term.rms
    noise = np.random.default_rng(sc.sensor_seed).standard_normal((n, 2)) * sc.noise_rms
    for k in sc.nan_steps:
        if k < n:
            noise[k] = np.nan
    return R_all[:-1], (R_all[1:] - R_all[:-1]) / h, V_an, dist, noise


@pytest.mark.parametrize("rate", ["discrete", "analytic"])
def test_signals_of_the_c_loop_follow_the_formulas(rate, monkeypatch):
    """The C loop's reference, rate, deterministic disturbance and NaN faults, over chunk boundaries."""
    sc = dataclasses.replace(parse_scenario(NOISY, "noisy.toml"), rate=rate, noise_rms=np.zeros(2),
                             disturbances=tuple(t for t in parse_scenario(NOISY, "n").disturbances
                                                if t.kind != "noise"))
    small_chunks(monkeypatch, 777)
    run = sil.run(sc, trace_every=1)
    n, h = run.steps, run.h
    Xr, V_di, V_an, dist, _ = whole_run_signals(sc, n, h)
    np.testing.assert_allclose(run.Xr, Xr, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(run.v, V_di if rate == "discrete" else V_an, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(run.d, dist[:-1:2 * sc.substeps], rtol=1e-13, atol=1e-15)
    nan_rows = np.flatnonzero(np.isnan(run.y).any(axis=1))
    assert nan_rows.tolist() == [k for k in sorted(sc.nan_steps) if k < n]
    assert not np.isnan(run.y[np.setdiff1d(np.arange(n), nan_rows)]).any()


def test_generator_draws_in_pieces_are_one_stream():
    whole = np.random.default_rng(7).standard_normal((1001, 2))
    rng = np.random.default_rng(7)
    pieces = np.vstack([rng.standard_normal((m, 2)) for m in (1, 500, 3, 497)])
    assert np.array_equal(whole, pieces)


def test_noise_term_in_pieces_carries_the_filter_state():
    term = DisturbanceTerm("noise", rms=np.array([0.5, 0.2]), bandwidth=80.0, seed=3)
    t = np.arange(20001) * 1e-6
    whole = term.sample(t)
    st = sil.Scenario.disturbance_stream(dataclasses.replace(load_scenario("paper_case1"), disturbances=(term,)),
                                         1e-6)
    pieces = np.vstack([st.take(m) for m in (1, 1, 9999, 0, 10000)])
    assert np.array_equal(pieces, whole)


def test_runs_in_small_chunks_equal_runs_in_large_ones(monkeypatch):
    sc = parse_scenario(NOISY, "noisy.toml")
    a = sil.run(sc)
    small_chunks(monkeypatch, 777)
    b = sil.run(sc)
    for f in ("X", "Xhat", "u", "u_applied", "lhat", "d", "y", "v", "Xr", "status"):
        ga, gb = getattr(a, f), getattr(b, f)
        assert np.array_equal(ga, gb, equal_nan=ga.dtype.kind == "f"), f
    assert without_timing(metrics.compute(a)) == without_timing(metrics.compute(b))


# --------------------------------------------------------------------------------------
# online metrics = offline metrics
# --------------------------------------------------------------------------------------

def test_online_metrics_equal_the_offline_ones_on_a_normal_run(case1_run):
    assert case1_run.trace_every == 1 and case1_run.steps == 100_000
    on, off = metrics.compute(case1_run), metrics.compute_offline(case1_run)
    assert on == off  # every number, to the bit: settling, bands, rms, total variation, step-time percentiles
    assert on["s"]["settling_time"][0] is not None and on["step_ns"]["over_cap"] == off["step_ns"]["over_cap"]


def test_online_metrics_equal_the_offline_ones_with_noise_faults_and_steps(monkeypatch):
    small_chunks(monkeypatch, 1234)
    run = sil.run(parse_scenario(NOISY, "noisy.toml"))
    on, off = metrics.compute(run), metrics.compute_offline(run)
    assert on == off and on["status_counts"]["ERR_INPUT"] == 4


@pytest.mark.parametrize("change,duration", [({}, 1e-5), ({"precision": "float", "delay": True}, 0.03)])
def test_online_metrics_equal_the_offline_ones_for_one_step_and_float(case1_sc, change, duration):
    run = sil.run(dataclasses.replace(case1_sc, **change), duration=duration)
    assert metrics.compute(run) == metrics.compute_offline(run)


def synthetic_run(case1_sc, n: int, seed: int) -> sil.SilRun:
    """Traces that exercise every branch: NaN, never settled, settled from the start, zero first error."""
    rng = np.random.default_rng(seed)
    Xr = rng.normal(size=(n, 4))
    Xhat = Xr + 1e-7 * rng.normal(size=(n, 4))  # s within 1e-6 most of the time
    Xhat[: n // 3, 0] += 1.0  # s_0 settles at n // 3
    Xhat[:, 1] = Xr[:, 1] + 1.0  # s_1 never settles
    Xhat[0, 2] = Xr[0, 2]  # zero first error
    Xhat[rng.integers(0, n, 3), 3] = np.nan  # NaN: outside the band, rows without estimation error
    X = Xr + 0.01 * rng.normal(size=(n, 4))
    X[-1, 2] = np.nan  # NaN at the very end (final band and max are NaN)
    d = rng.normal(size=(n, 2))
    lhat = d + 0.1 * rng.normal(size=(n, 2))
    lhat[n // 2, 1] = np.nan
    u = rng.normal(size=(n, 4)) * 100
    status = rng.choice(np.array([0, 0, 0, 1, 4, 0x100, 0x105], dtype=np.uint32), size=n)
    step_ns = rng.integers(30, 300, size=n).astype(np.int64)
    step_ns[rng.integers(0, n, n // 1000)] = 10 ** 6  # past the histogram (fewer than 1 %: p99 stays exact)
    return sil.SilRun(scenario=case1_sc, t=np.arange(n) * 1e-5, y=np.zeros((n, 2)), X=X, Xhat=Xhat, Xr=Xr,
                      v=np.zeros((n, 4)), u=u, u_applied=u, d=d, lhat=lhat, status=status, step_ns=step_ns,
                      h=1e-5, time_scale=1.0, precision="double")


@pytest.mark.parametrize("n,seed", [(1, 0), (2, 1), (37, 2), (5000, 3)])
def test_online_accumulator_in_any_chunks_equals_offline(case1_sc, n, seed):
    run = synthetic_run(case1_sc, n, seed)
    off = metrics.compute_offline(run) if n > 3 else None
    rng = np.random.default_rng(seed)
    for _ in range(3):
        acc = metrics.OnlineMetrics(n, run.h, np.full(4, case1_sc.s_band),
                                    case1_sc.true_band_rel * case1_sc.reference_amplitudes(), run.budget_ns)
        k = 0
        while k < n:
            m = int(min(n - k, rng.integers(1, 400)))
            sl = slice(k, k + m)
            acc.update(run.Xr[sl], run.X[sl], run.Xhat[sl], run.d[sl], run.lhat[sl], run.u[sl], run.status[sl],
                       run.step_ns[sl])
            k += m
        on = metrics.compute(dataclasses.replace(run, online=acc.result()))
        if off is not None:
            assert json.dumps(on, sort_keys=True) == json.dumps(off, sort_keys=True)  # NaN-aware
            assert on["s"]["settling_time"][1] is None and on["s"]["band"][1] is None
            assert math.isnan(on["true_error"]["final_band"][2][0])
            assert on["step_ns"]["over_cap"] == n // 1000 and on["step_ns"]["max"] == float(run.step_ns.max())
    with pytest.raises(ValueError, match="steps"):
        acc.update(run.Xr[:1], run.X[:1], run.Xhat[:1], run.d[:1], run.lhat[:1], run.u[:1], run.status[:1],
                   run.step_ns[:1])


def test_online_result_before_the_end_is_refused(case1_sc):
    acc = metrics.OnlineMetrics(10, 1e-5, np.ones(4), np.ones(4), 1e4)
    with pytest.raises(ValueError, match="0 of the 10 steps"):
        acc.result()


def test_strided_disturbance_rows_need_no_copy(case1_sc):
    run = synthetic_run(case1_sc, 300, 5)
    grid = np.zeros((300 * 8 + 1, 2))
    grid[::8][:300] = run.d
    a = metrics.OnlineMetrics(300, run.h, np.ones(4), np.ones(4), 1e4)
    b = metrics.OnlineMetrics(300, run.h, np.ones(4), np.ones(4), 1e4)
    args = (run.lhat, run.u, run.status, run.step_ns)
    a.update(run.Xr, run.X, run.Xhat, grid[:-1:8], *args)
    b.update(run.Xr, run.X, run.Xhat, run.d.copy(), *args)
    assert json.dumps(a.result()) == json.dumps(b.result())


@pytest.mark.parametrize("n", [1, 2, 3, 4, 99, 100, 101, 1000, 12345])
def test_histogram_percentiles_equal_numpys(n):
    rng = np.random.default_rng(n)
    ns = rng.integers(20, 5000, size=n).astype(np.int64)
    s = np.sort(ns).astype(float)
    assert metrics.quantile_from_order(lambda i: s[i], n, 0.99) == float(np.percentile(ns.astype(float), 99))
    acc = metrics.OnlineMetrics(n, 1e-5, np.ones(4), np.ones(4), 1e4, cap_ns=4000)
    z4, z2 = np.zeros((n, 4)), np.zeros((n, 2))
    acc.update(z4, z4, z4, z2, z2, z4, np.zeros(n, dtype=np.uint32), ns)
    r = acc.result()["step_ns"]
    assert r["max"] == float(ns.max()) and r["over_cap"] == int(np.count_nonzero(ns >= 4000))
    if s[n // 2] < 4000 and s[min(n - 1, int((n - 1) * 0.99) + 1)] < 4000 or n == 1:
        assert r["median"] == float(np.median(ns)) and r["p99"] == float(np.percentile(ns, 99))
    else:  # an order statistic past the cap: the cap, a lower bound
        assert r["p99"] >= 4000 or r["p99"] == float(np.percentile(ns, 99))


# --------------------------------------------------------------------------------------
# decimated traces, bounded memory
# --------------------------------------------------------------------------------------

def test_default_trace_every_keeps_default_runs_full_and_long_ones_small():
    assert sil.default_trace_every(100_000) == 1 and sil.default_trace_every(sil.TRACE_ROWS) == 1
    assert sil.default_trace_every(sil.TRACE_ROWS + 1) == 2
    for n in (10 ** 7, 10 ** 8, 10 ** 9, 3 * 10 ** 7 + 1):
        rows = -(-n // sil.default_trace_every(n))
        assert rows <= sil.TRACE_ROWS and rows * sil.TRACE_ROW_BYTES < 100e6


def test_decimated_traces_are_every_nth_step_and_metrics_cover_all(case1_sc, case1_run, monkeypatch):
    small_chunks(monkeypatch, 3001)  # chunk starts that are not multiples of N
    run = sil.run(case1_sc, trace_every=7)
    assert run.trace_every == 7 and run.steps == 100_000 and len(run.t) == -(-100_000 // 7)
    for f in ("t", "X", "Xhat", "Xr", "u", "u_applied", "d", "lhat", "y", "v", "status"):
        assert np.array_equal(getattr(run, f), getattr(case1_run, f)[::7]), f
    assert without_timing(metrics.compute(run)) == without_timing(metrics.compute(case1_run))
    with pytest.raises(ValueError, match="every 7-th"):
        metrics.compute_offline(run)


def test_scenario_key_trace_every(tmp_path):
    sc = parse_scenario(NOISY + "", "n.toml")
    assert sc.trace_every is None
    sc = parse_scenario(NOISY.replace("duration = 0.05\n", "duration = 0.05\ntrace_every = 10\n"), "n.toml")
    assert sc.trace_every == 10 and len(sil.run(sc).t) == 500
    assert len(sil.run(sc, trace_every=1).t) == 5000  # the argument (--trace-every) wins
    from tsgyro_rt.errors import DesignError

    with pytest.raises(DesignError, match="trace_every: must be >= 1"):
        parse_scenario(NOISY.replace("duration = 0.05\n", "trace_every = 0\n"), "n.toml")


def peak_traced(sc, duration: float, every: int) -> int:
    tracemalloc.start()
    try:
        sil.run(sc, duration=duration, trace_every=every)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_peak_memory_does_not_grow_with_the_run(case1_sc):
    """numpy reports its allocations to tracemalloc: same trace rows, 8x the steps, about the same peak."""
    sil.run(case1_sc, duration=0.01)  # build and import outside the measurement
    short = peak_traced(case1_sc, 0.6, 60)  # 60,000 steps (3 chunks), 1,000 rows
    long = peak_traced(case1_sc, 4.8, 480)  # 480,000 steps (24 chunks), 1,000 rows
    full = 480_000 * 8 * 4  # one full-length (n, 4) array of the long run: 15 MB
    assert long - short < full / 20, (short, long)  # the old harness held ~30 such arrays


# --------------------------------------------------------------------------------------
# memory guard and duration checks
# --------------------------------------------------------------------------------------

def write(path, text):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_available_memory_reads_meminfo_and_cgroups(tmp_path):
    mi = write(tmp_path / "meminfo", "MemTotal: 100 kB\nMemAvailable:    2048 kB\n")
    fs = tmp_path / "cg"
    none = tmp_path / "none"
    assert sil.available_memory(mi, fs, none) == (2048 * 1024, "MemAvailable")
    # cgroup v2: "max" is no limit; a limit below MemAvailable less the usage wins, the tightest ancestor too
    pc = write(tmp_path / "cgroup2", "0::/a/b\n")
    write(fs / "a" / "b" / "memory.max", "max\n")
    assert sil.available_memory(mi, fs, pc) == (2048 * 1024, "MemAvailable")
    write(fs / "a" / "memory.max", "1000000\n")
    write(fs / "a" / "memory.current", "400000\n")
    assert sil.available_memory(mi, fs, pc) == (600000, str(fs / "a" / "memory.max"))
    write(fs / "a" / "b" / "memory.max", "500000\n")
    assert sil.available_memory(mi, fs, pc)[0] == 500000
    # cgroup v1: the huge "no limit" value is none; a real limit counts
    pc1 = write(tmp_path / "cgroup1", "9:cpu:/\n4:memory:/job\n")
    write(fs / "memory" / "job" / "memory.limit_in_bytes", "9223372036854771712\n")
    assert sil.available_memory(mi, fs, pc1)[0] == 2048 * 1024
    write(fs / "memory" / "memory.limit_in_bytes", "300000\n")
    write(fs / "memory" / "memory.usage_in_bytes", "100000\n")
    assert sil.available_memory(mi, fs, pc1) == (200000, str(fs / "memory" / "memory.limit_in_bytes"))
    assert sil.available_memory(none, fs, none) == (None, "")


def test_memory_guard_refuses_with_the_fix(case1_sc):
    need = sil.memory_needed(10 ** 8, 4, 1, plots=False)
    assert need > 10 ** 8 * sil.TRACE_ROW_BYTES
    with pytest.raises(TsgError, match=r"use --trace-every (\d+)") as ei:
        sil.check_memory(10 ** 8, 4, 1, plots=False, available=(2 << 30, "MemAvailable"))
    every = int(ei.value.args[0].rsplit("--trace-every ", 1)[1].split()[0])
    assert sil.memory_needed(10 ** 8, 4, every, plots=False) <= 2 << 30  # the advice works
    assert "\n" not in str(ei.value) and "MemAvailable" in str(ei.value)
    sil.check_memory(10 ** 8, 4, every, plots=False, available=(2 << 30, "MemAvailable"))
    sil.check_memory(10 ** 8, 4, 1, plots=False, available=(None, ""))  # nothing known: no refusal
    with pytest.raises(TsgError, match="fewer substeps"):
        sil.check_memory(10, 10 ** 9, 1, available=(2 << 30, "MemAvailable"))
    with pytest.raises(TsgError, match="use --trace-every"):
        sil.prepare(case1_sc, duration=100.0, trace_every=1, available=(100 << 20, "test"))


def test_steps_of_checks_the_duration():
    assert sil.steps_of(1.0, 1e-5) == 100_000 and sil.steps_of(1e-5, 1e-5) == 1
    with pytest.raises(TsgError, match=r"duration 5e-06 is shorter than one sample period h = 1e-05"):
        sil.steps_of(5e-6, 1e-5)
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(TsgError, match="finite number > 0"):
            sil.steps_of(bad, 1e-5)
    with pytest.raises(TsgError, match="more than the"):
        sil.steps_of(1e300, 1e-5)


# --------------------------------------------------------------------------------------
# the C accumulator builds warning-free like the rest of the C
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("cc", ["gcc", "clang"])
@pytest.mark.parametrize("real", ["", "-DTSG_USE_FLOAT"])
def test_sil_loop_and_metrics_compile_warning_free(cc, real, tmp_path):
    if shutil.which(cc) is None:
        pytest.fail(f"{cc} is not installed")
    flags = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wconversion", "-Wdouble-promotion", "-Wshadow",
             "-Wstrict-prototypes", "-Werror"]
    p = subprocess.run([cc, *flags, *([real] if real else []), f"-I{CSRC}", "-c", str(CSRC / "host" / "tsg_sil.c"),
                        "-o", str(tmp_path / "s.o")], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr


def test_a_float_run_keeps_the_period_and_budget_in_double():
    """The float core keeps h in float32 (9.9999997e-6 for 1e-5); the loop, the plant and the
    budget run at the timer's period: the header's h in double (budget 10,000 ns, not 9,999.9997)."""
    sc = dataclasses.replace(load_scenario("paper_case1"), precision="float")
    setup = sil.prepare(sc, duration=1e-3)
    assert float(setup.ctl.params.h) != 1e-5  # the float core's constant
    assert setup.h == 1e-5 == sil.loop_period(sc)
    run = sil.execute(setup)
    assert run.budget_ns == run.online["budget_ns"] == pytest.approx(1e4, rel=1e-15)
    assert run.t[1] == 1e-5 and run.steps == 100


def test_a_scenario_step_runs_the_specialized_step_with_the_same_bits():
    """``step`` compiles the header's design-specialized step in place of the generic one: same run, bit for bit."""
    from tsgyro_rt.scenario import BUILTIN

    spec = load_scenario("paper_case1")
    assert spec.step is not None and spec.step.name == "paper_case1_step.c"
    generic = dataclasses.replace(spec, step=None)
    a, b = sil.prepare(spec, duration=0.02, trace_every=1), sil.prepare(generic, duration=0.02, trace_every=1)
    assert a.ctl.step_file is not None and b.ctl.step_file is None  # which step each one compiled
    ra, rb = sil.execute(a), sil.execute(b)
    for f in ("u", "X", "Xhat", "lhat", "status", "y"):
        assert np.array_equal(getattr(ra, f), getattr(rb, f)), f
    # dob = false changes the constants: the generic step runs them (a specialized one would refuse them)
    off = sil.prepare(dataclasses.replace(spec, dob=False), duration=0.002)
    assert off.ctl.step_file is None and float(off.ctl.params.bd) == 0.0
    with pytest.raises(TsgError, match=r"step: a specialized step is compiled with its header"):
        parse_scenario(BUILTIN["paper_case1"].replace('header = "paper_case1.h"\n', ""), "s.toml", base=GAINS)
    with pytest.raises(TsgError, match=r"step: step file not found: .*nope_step\.c"):
        parse_scenario(BUILTIN["paper_case1"].replace("paper_case1_step.c", "nope_step.c"), "s.toml", base=GAINS)
