"""Campaigns: the file format, seeds, executors (own pool, any executor, Dask), Parquet rows, faults, report."""

from __future__ import annotations

import io
import json
import math
import os
import sys
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

pa = pytest.importorskip("pyarrow")
from tsgyro_rt import campaign  # noqa: E402
from tsgyro_rt.cli import main  # noqa: E402

#: A small campaign: 2 grid points x 4 samples, 300 steps each, chunks of 3 runs (3 chunks, the last of 2).
SMALL = """\
name = "small"
scenario = "paper_case1"
runs = 4
seed = 7
duration = 0.003
chunk = 3

[vary]
"plant_uncertainty.c1" = { normal = [0.0, 0.05] }
"sensor.noise_rms" = { choice = [[0.0, 0.0], [1e-6, 1e-6]] }
"x0" = { uniform = [-0.01, 0.01] }

[grid]
"plant_uncertainty.c2" = [-0.1, 0.1]

[spec]
after = 0.001
true_position_max = 0.005
status_errors = 0
"""


def _write(tmp_path: Path, text: str = SMALL, name: str = "c.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def _table(out: Path):  # type: ignore[no-untyped-def]
    import pyarrow.dataset as ds

    return ds.dataset(out / "runs", format="parquet").to_table().sort_by("run")


def _deterministic(table) -> dict:  # type: ignore[no-untyped-def]
    """Every column but the timing ones (host measurements)."""
    return {k: v for k, v in table.to_pydict().items() if k not in campaign.TIMING_COLUMNS}


def _same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert len(a[k]) == len(b[k]), k
        for x, y in zip(a[k], b[k]):
            assert (x == y) or (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y)), k


@pytest.fixture(scope="module")
def small_run(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    """The small campaign on one worker of the own process pool."""
    tmp = tmp_path_factory.mktemp("camp")
    f = _write(tmp)
    res = campaign.run_campaign(f, tmp / "out1", workers=1)
    return f, res


# --------------------------------------------------------------------------------------
# seeds, draws, the run's scenario
# --------------------------------------------------------------------------------------

def test_seeds_follow_the_documented_splitmix64_rule():
    # reference outputs of SplitMix64 started at 0 (the generator's published test values)
    assert campaign.splitmix64(0) == 0xE220A8397B1DCDAF
    assert campaign.splitmix64(campaign.GAMMA) == 0x6E789E6AA1B965F4
    assert campaign.run_seed(0, 0) == 0xE220A8397B1DCDAF >> 1
    assert campaign.run_seed(0, 2) == 0x06C45D188009454F >> 1
    s = campaign.run_seed(7, 5)
    assert campaign.draw_seed(s) == campaign.splitmix64(s) >> 1
    assert campaign.noise_seed(s, 1) == campaign.splitmix64((s + 2 * campaign.GAMMA) % 2 ** 64) >> 1
    assert all(0 <= campaign.run_seed(2 ** 64 - 1, r) < 2 ** 63 for r in range(100))


def test_a_run_is_a_pure_function_of_the_file_and_its_index(tmp_path):
    camp = campaign.parse_campaign(SMALL, "c.toml", tmp_path)
    assert camp.runs == 8 and camp.points == 2
    a = [campaign.run_document(camp, r) for r in range(camp.runs)]
    b = [campaign.run_document(camp, r) for r in range(camp.runs)]
    assert a == b
    seeds = [s for s, _, _ in a]
    assert len(set(seeds)) == camp.runs and seeds == [campaign.run_seed(7, r) for r in range(8)]
    for r, (seed, values, doc) in enumerate(a):
        assert values["plant_uncertainty.c2"] == (-0.1 if r < 4 else 0.1)  # grid point r // runs
        assert doc["sensor"]["seed"] == seed
        assert doc["xhat0"] == doc["x0"] == values["x0"]  # x0 varied: xhat0 follows
        assert len(set(values["x0"])) == 4 and all(-0.01 <= x <= 0.01 for x in values["x0"])  # per element
        assert doc["duration"] == 0.003
    sc = campaign.run_scenario(camp, 3)
    assert sc.sensor_seed == seeds[3] and sc.plant_uncertainty["c1"] == a[3][1]["plant_uncertainty.c1"]


def test_noise_disturbance_terms_get_seeds_derived_from_the_run_seed(tmp_path):
    scen = _write(tmp_path, """\
name = "noisy"
design = "%s"
duration = 0.002
[[disturbance]]
kind = "noise"
rms = [0.1, 0.1]
[[disturbance]]
kind = "sine"
amplitude = [1.0, 1.5]
frequency = [6.0, 8.0]
[[disturbance]]
kind = "noise"
rms = [0.2, 0.2]
seed = 5
""" % (Path(__file__).resolve().parents[1] / "gains" / "paper_case1.toml").as_posix(), "scen.toml")
    camp = campaign.parse_campaign(f'name = "n"\nscenario = "{scen.name}"\nruns = 3\nseed = 1\n', "c.toml", tmp_path)
    for r in range(3):
        seed, _, doc = campaign.run_document(camp, r)
        terms = doc["disturbance"]
        assert terms[0]["seed"] == campaign.noise_seed(seed, 0)
        assert terms[2]["seed"] == campaign.noise_seed(seed, 1)
        assert "seed" not in terms[1]


# --------------------------------------------------------------------------------------
# executors: same rows everywhere
# --------------------------------------------------------------------------------------

def test_same_rows_with_one_and_two_workers(small_run, tmp_path):
    f, res1 = small_run
    res2 = campaign.run_campaign(f, tmp_path / "out2", workers=2)
    t1, t2 = _table(res1.out), _table(res2.out)
    assert t1.num_rows == 8 and t1.column("run").to_pylist() == list(range(8))
    _same(_deterministic(t1), _deterministic(t2))
    assert res2.summary["workers"] == 2 and res1.summary["workers"] == 1
    for k in ("runs", "passed", "yield", "yield_ci95"):
        assert res1.summary[k] == res2.summary[k]


def test_same_rows_on_a_dask_local_cluster_through_the_cli(small_run, tmp_path, capsys):
    distributed = pytest.importorskip("distributed")
    f, res1 = small_run
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as lc:
        rc = main(["campaign", str(f), "--out", str(tmp_path / "dask"), "--scheduler", lc.scheduler_address,
                   "--no-plots"])
    assert rc == 0, capsys.readouterr().err
    _same(_deterministic(_table(res1.out)), _deterministic(_table(tmp_path / "dask")))
    summary = json.loads((tmp_path / "dask" / "summary.json").read_text())
    assert summary["workers"] == 2 and summary["failed_chunks"] == []


def test_the_chunks_form_one_dataset_for_pyarrow_and_pandas_with_all_null_columns(small_run):
    import pyarrow.parquet as pq

    pd = pytest.importorskip("pandas")
    _, res = small_run
    files = sorted(res.dataset.glob("*.parquet"))
    assert [p.name for p in files] == ["chunk-000000.parquet", "chunk-000001.parquet", "chunk-000002.parquet"]
    assert not [p for p in res.dataset.iterdir() if p.name.startswith(".")]
    for p in files:  # the explicit schema: the error column is all null in every chunk, yet typed
        assert pq.read_schema(p).field("error").type == pa.string()
    df = pd.read_parquet(res.dataset).sort_values("run")
    assert len(df) == 8 and df["error"].isna().all()
    cols = set(df.columns)
    assert {"run", "seed", "plant_uncertainty.c1", "plant_uncertainty.c2", "sensor.noise_rms[0]", "x0[3]",
            "s_settling[0]", "true_error_max[3]", "true_position_max", "dob_error_rms[1]", "control_rms[3]",
            "status_errors", "step_ns_median", "step_ns_max", "deadline_misses", "pass", "error"} <= cols
    # 300 steps never settle into the 1e-6 band of s: an all-null float column that still merges
    assert df["s_settling[0]"].isna().all()


def test_invalid_samples_are_rows_with_an_error(tmp_path):
    # a drawn relative damping deviation <= -1 is an invalid sample (a listed one would be a bad file)
    f = _write(tmp_path, SMALL.replace('"x0" = { uniform = [-0.01, 0.01] }',
                                       '"plant_uncertainty.a1" = { uniform = [-2.0, 0.0] }')
               .replace("runs = 4", "runs = 4").replace("chunk = 3", "chunk = 2"))
    res = campaign.run_campaign(f, tmp_path / "out", workers=1, plots=False)
    t = _table(res.out).to_pydict()
    a1 = np.array(t["plant_uncertainty.a1"])
    bad = a1 <= -1.0
    assert 0 < bad.sum() < len(a1), "the draws should give both kinds (change the seed if not)"
    assert [e is not None for e in t["error"]] == bad.tolist()
    first = int(np.argmax(bad))
    assert "plant_uncertainty" in t["error"][first] and "> -1" in t["error"][first]
    assert not any(p for p, b in zip(t["pass"], bad) if b)
    assert all((tp is None) == b for tp, b in zip(t["true_position_max"], bad))
    assert res.summary["runs"] == 8 and res.summary["errors"] == int(bad.sum())
    worst = sorted(int(p.stem[3:]) for p in (res.out / "worst").glob("*.toml"))
    assert worst and not any(bad[w] for w in worst)  # invalid runs left out


def test_cli_names_only_the_folders_it_wrote(tmp_path, capsys):
    # --no-plots: no figures/ (a campaign whose every sample is invalid writes no report: exit 2)
    f = _write(tmp_path, SMALL.replace("runs = 4", "runs = 1"))
    assert main(["campaign", str(f), "--out", str(tmp_path / "out"), "--workers", "1", "--no-plots"]) == 0
    wrote = [x for x in capsys.readouterr().out.splitlines() if x.startswith("wrote ")]
    assert wrote == [f"wrote {tmp_path / 'out'}/: runs/ (Parquet), summary.json, report.txt, worst/"]
    assert (tmp_path / "out" / "worst").is_dir() and not (tmp_path / "out" / "figures").exists()

# --------------------------------------------------------------------------------------
# faults
# --------------------------------------------------------------------------------------

class _Flaky:
    """A concurrent.futures-style executor (threads) whose chunk ``bad`` raises on its first ``fails`` attempts."""

    def __init__(self, bad: int, fails: int) -> None:
        self.pool = ThreadPoolExecutor(max_workers=2)
        self.bad, self.fails, self.attempts = bad, fails, 0

    def submit(self, fn, camp, chunk, index):  # type: ignore[no-untyped-def]
        if index == self.bad:
            self.attempts += 1
            if self.attempts <= self.fails:
                fut: Future = Future()
                fut.set_exception(RuntimeError(f"worker lost on chunk {index}"))
                return fut
        return self.pool.submit(fn, camp, chunk, index)


def test_a_failing_chunk_is_retried_once(small_run, tmp_path):
    f, res1 = small_run
    ex = _Flaky(bad=1, fails=1)
    res = campaign.run_campaign(f, tmp_path / "out", executor=ex, plots=False)
    assert ex.attempts == 2 and res.summary["failed_chunks"] == [] and res.summary["runs"] == 8
    _same(_deterministic(_table(res1.out)), _deterministic(_table(res.out)))


def test_a_chunk_that_fails_twice_is_reported_and_resume_fills_it(small_run, tmp_path):
    f, res1 = small_run
    ex = _Flaky(bad=1, fails=2)
    res = campaign.run_campaign(f, tmp_path / "out", executor=ex, plots=False)
    assert ex.attempts == 2
    assert res.summary["failed_chunks"] == [{"chunk": 1, "runs": [3, 5],
                                             "error": "RuntimeError: worker lost on chunk 1"}]
    assert res.summary["runs"] == 5 and not campaign.chunk_path(res.out, 1).exists()
    assert "failed chunks    1" in (res.out / "report.txt").read_text()
    res = campaign.run_campaign(f, tmp_path / "out", executor=ThreadPoolExecutor(2), resume=True, plots=False)
    assert res.summary["failed_chunks"] == [] and res.summary["runs"] == 8
    _same(_deterministic(_table(res1.out)), _deterministic(_table(res.out)))
    worst = sorted(p.name for p in (res.out / "worst").iterdir())  # the first pass's worst files are replaced
    assert worst == sorted(p.name for p in (res1.out / "worst").iterdir()) and len(worst) == 5


def test_resume_skips_written_chunks_and_checks_the_file_hash(small_run, tmp_path, capsys):
    f, res1 = small_run
    out = tmp_path / "out"
    assert main(["campaign", str(f), "--out", str(out), "--workers", "1", "--no-plots"]) == 0
    kept = campaign.chunk_path(out, 0).stat()
    campaign.chunk_path(out, 2).unlink()
    rc = main(["campaign", str(f), "--out", str(out), "--no-plots"])  # no --resume: the folder exists
    assert rc == 2 and "--resume" in capsys.readouterr().err
    assert main(["campaign", str(f), "--out", str(out), "--workers", "1", "--resume", "--no-plots"]) == 0
    st = campaign.chunk_path(out, 0).stat()
    assert (st.st_ino, st.st_mtime_ns) == (kept.st_ino, kept.st_mtime_ns)  # not run again
    assert campaign.chunk_path(out, 2).exists()
    _same(_deterministic(_table(res1.out)), _deterministic(_table(out)))
    capsys.readouterr()
    f.write_text(SMALL.replace("seed = 7", "seed = 8"), encoding="utf-8")
    before = sorted(p.name for p in out.rglob("*"))
    assert main(["campaign", str(f), "--out", str(out), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "changed" in err and "manifest.json" in err
    assert sorted(p.name for p in out.rglob("*")) == before
    f.write_text(SMALL, encoding="utf-8")
    assert main(["campaign", str(f), "--out", str(out), "--resume", "--runs", "5"]) == 2
    assert "--runs" in capsys.readouterr().err


def test_ctrl_c_leaves_only_complete_chunk_files(small_run, tmp_path, monkeypatch):
    import pyarrow.parquet as pq

    f, _ = small_run
    real = pq.write_table
    calls = []

    def interrupted(table, where, *a, **k):  # type: ignore[no-untyped-def]
        calls.append(where)
        if len(calls) == 2:  # half a file written, then Ctrl-C
            Path(where).write_bytes(b"PAR1 partial")
            raise KeyboardInterrupt
        return real(table, where, *a, **k)

    monkeypatch.setattr(pq, "write_table", interrupted)
    with pytest.raises(KeyboardInterrupt):
        campaign.run_campaign(f, tmp_path / "out", executor=ThreadPoolExecutor(1), plots=False)
    left = sorted(p.name for p in (tmp_path / "out" / "runs").iterdir())
    assert len(left) == 1 and left[0].startswith("chunk-")
    pq.read_table(tmp_path / "out" / "runs" / left[0])  # complete
    assert not (tmp_path / "out" / "summary.json").exists()


BAD = [
    ('[vary]\ndesign = { choice = ["x.toml"] }', "[vary].design", "controller"),
    ('[vary]\nheader = { choice = ["x.h"] }', "[vary].header", "controller"),
    ('[vary]\nstep = { choice = ["x_step.c"] }', "[vary].step", "controller"),
    ('[vary]\ndob = { choice = [false] }', "[vary].dob", "controller"),
    ('[vary]\nprecision = { choice = ["float"] }', "[vary].precision", "controller"),
    ('[grid]\nfast_pow = [true]', "[grid].fast_pow", "controller"),
    ('[vary]\n"sensor.seed" = { uniform = [0, 9] }', "sensor.seed", "seeds are set"),
    ('[vary]\n"plant_uncertainty.zz" = { uniform = [0, 1] }', "plant_uncertainty.zz", "not a variable"),
    ('[vary]\n"x0" = { choice = [[0.0, 1.0]] }', "x0", "list of 4"),
    ('[vary]\n"plant_uncertainty.c1" = { normal = [0.0, -1.0] }', "normal", "standard deviation"),
    ('[vary]\n"plant_uncertainty.c1" = { gauss = [0.0, 1.0] }', "plant_uncertainty.c1", "normal"),
    ('[vary]\n"rate" = { uniform = [0, 1] }', "rate", "choice"),
    ('[vary]\n"disturbance.3.amplitude" = { uniform = [0, 1] }', "disturbance.3.amplitude", "no [[disturbance]]"),
    ('[vary]\n"sensor.on_error" = { choice = ["hold", "bogus"] }', "[vary].'sensor.on_error'.choice[1]",
     "makes no valid scenario"),
    ('[grid]\n"plant_uncertainty.c1" = [0.0, -2.0]', "[grid].'plant_uncertainty.c1'[1]", "makes no valid scenario"),
    ('[spec]\ntrue_pos_max = 1e-3', "[spec].'true_pos_max'", "not a metric column"),
    ('[spec]\nafter = 5.0', "[spec].after", "below the duration"),
    ('runz = 3', "runz", "unknown key"),
    ('runs = 0', "runs", ">= 1"),
    ('scenario = "no_such"', "scenario", "neither a built-in"),
    ('x = [', "TOML syntax error", ""),
]


@pytest.mark.parametrize("extra,key,words", BAD, ids=[b[1] for b in BAD])
def test_bad_campaign_files_are_exit_2_naming_the_key_and_nothing_is_written(tmp_path, capsys, extra, key, words):
    base = 'name = "bad"\nscenario = "paper_case1"\nruns = 2\nduration = 0.002\n'
    lines = base.splitlines()
    head = extra.split("\n")[0]
    if "=" in head and not head.startswith("["):  # a top-level key replaces the base's
        k = head.split("=")[0].strip()
        lines = [ln for ln in lines if ln.split("=")[0].strip() != k]
    f = _write(tmp_path, "\n".join(lines) + "\n" + extra + "\n")
    rc = main(["campaign", str(f), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("tsgyro-rt: error: ") and err.count("\n") == 1
    assert key in err and words in err
    assert not (tmp_path / "out").exists()


def test_without_the_extra_the_command_names_the_pip_command(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    rc = main(["campaign", str(_write(tmp_path)), "--out", str(tmp_path / "out")])
    assert rc == 2 and "pip install 'tsgyro-rt[campaign]'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------------------
# report
# --------------------------------------------------------------------------------------

def test_wilson_interval_against_a_hand_computation():
    # 7 of 10, z = 1.96: centre (0.7 + 0.19208) / 1.38416 = 0.64449, half 1.96 sqrt(0.021 + 0.0096040) / 1.38416
    lo, hi = campaign.wilson(7, 10, z=1.96)
    assert lo == pytest.approx(0.64449 - 0.24772, abs=2e-5) and hi == pytest.approx(0.64449 + 0.24772, abs=2e-5)
    assert campaign.wilson(0, 10)[0] == 0.0 and campaign.wilson(10, 10)[1] == 1.0
    assert campaign.wilson(0, 10)[1] == pytest.approx(3.8415 / 13.8415, rel=1e-4)
    assert campaign.wilson(0, 0) is None


def test_summary_yield_and_quantiles_against_the_rows(small_run):
    _, res = small_run
    s = json.loads((res.out / "summary.json").read_text())
    t = _table(res.out).to_pydict()
    by_hand = [e is None and tp is not None and tp <= 0.005 and se <= 0
               for e, tp, se in zip(t["error"], t["true_position_max"], t["status_errors"])]
    assert t["pass"] == by_hand
    assert 0 < sum(by_hand) < 8, "the spec should split the runs (adjust it if the dynamics changed)"
    assert s["runs"] == 8 and s["passed"] == sum(by_hand) and s["yield"] == sum(by_hand) / 8
    assert s["yield_ci95"] == pytest.approx(campaign.wilson(sum(by_hand), 8))
    tp = np.array(t["true_position_max"], dtype=float)
    q = s["quantiles"]["true_position_max"]
    assert q["0"] == tp.min() and q["100"] == tp.max() and q["50"] == pytest.approx(np.median(tp))
    assert s["quantiles"]["s_settling[0]"] is None
    for k in ("failed_chunks", "instance_steps_per_s", "wall_s", "workers"):
        assert k in s
    assert s["instance_steps_per_s"] > 0
    rep = (res.out / "report.txt").read_text()
    assert f"passed           {sum(by_hand)}" in rep and "true_position_max" in rep
    w = s["workers"]
    assert f" s on {w} worker{'' if w == 1 else 's'}, " in rep
    figs = sorted(p.name for p in (res.out / "figures").iterdir())
    assert "histograms.png" in figs and "yield_vs_plant_uncertainty_c1.png" in figs
    assert "true_position_max_vs_x0_2.png" in figs


def test_worst_runs_reproduce_with_sil(small_run, tmp_path, capsys):
    """Each worst/*.toml, run with `tsgyro-rt sil`, gives the campaign's row (non-timing columns)."""
    _, res = small_run
    t = _table(res.out).to_pydict()
    worst = sorted(res.out.glob("worst/*.toml"))
    assert len(worst) == 5
    tp = np.array(t["true_position_max"])
    assert {int(p.stem[3:]) for p in worst} == set(np.argsort(-tp)[:5].tolist())
    p = worst[0]
    r = int(p.stem[3:])
    assert main(["sil", str(p), "--out", str(tmp_path / "sil"), "--no-plots"]) == 0
    m = json.loads((tmp_path / "sil" / "metrics.json").read_text())
    tr = np.load(tmp_path / "sil" / "traces.npz")
    after = tr["t"] >= 0.001
    E = np.abs(tr["X_r"] - tr["X"])[after]
    assert [t[f"true_error_max[{j}]"][r] for j in range(4)] == E.max(axis=0).tolist()
    assert t["true_position_max"][r] == E[:, :2].max()
    assert [t[f"dob_error_rms[{j}]"][r] for j in range(2)] == m["dob_error_rms"]
    assert [t[f"control_rms[{j}]"][r] for j in range(4)] == m["control"]["rms"]
    assert [t[f"s_settling[{j}]"][r] for j in range(4)] == m["s"]["settling_time"]
    assert t["seed"][r] == campaign.run_seed(7, r)


def test_only_reruns_one_run_as_a_sil_run(small_run, capsys):
    f, res = small_run
    assert main(["campaign", str(f), "--out", str(res.out), "--only", "6", "--no-plots"]) == 0
    d = res.out / "run6"
    assert {"scenario.toml", "traces.npz", "metrics.json"} <= {p.name for p in d.iterdir()}
    m = json.loads((d / "metrics.json").read_text())
    t = _table(res.out).to_pydict()
    assert [t[f"control_rms[{j}]"][6] for j in range(4)] == m["control"]["rms"]
    assert main(["campaign", str(f), "--out", str(res.out), "--only", "8"]) == 2
    assert "not a run" in capsys.readouterr().err



def test_report_says_how_many_runs_each_quantile_covers(tmp_path):
    # a settling time is null where the run never settles: its quantiles cover fewer runs than completed
    camp = campaign.parse_campaign(SMALL, "c.toml", tmp_path)
    n = 4
    cols: dict = {c: np.full(n, 1e-3) for c in camp.metric_columns}
    cols["s_settling[1]"] = np.array([0.1, np.nan, np.nan, np.nan])
    cols["s_settling[2]"] = np.full(n, np.nan)
    cols["true_position_max"] = np.array([1e-3, 2e-3, 3e-3, np.nan])
    cols.update(run=np.arange(n), error=np.array([None, None, None, "run 3: bad"], dtype=object),
                **{"pass": np.array([True, True, False, False])})
    s = campaign.summarize(cols, camp, [], 1.0, 1, 0)
    assert s["quantile_runs"]["s_settling[1]"] == 1 and s["quantile_runs"]["s_settling[2]"] == 0
    assert s["quantile_runs"]["true_position_max"] == 3 and s["quantile_runs"]["s_settling[0]"] == 3
    assert s["quantiles"]["s_settling[1]"] == {str(q): 0.1 for q in campaign.QUANTILES}
    rep = campaign.report_text(s).splitlines()
    assert rep[[i for i, x in enumerate(rep) if "metric" in x][0]].split()[-1] == "runs"
    row = next(x for x in rep if x.strip().startswith("s_settling[1]"))
    assert row.split()[1:] == ["0.1"] * len(campaign.QUANTILES) + ["1"]
    assert next(x for x in rep if x.strip().startswith("true_position_max")).split()[-1] == "3"

@pytest.mark.parametrize("opt", [["--workers", "2"], ["--scheduler", "tcp://127.0.0.1:1"], ["--resume"]])
def test_only_refuses_the_executor_options(tmp_path, capsys, opt):
    f = _write(tmp_path)
    assert main(["campaign", str(f), "--out", str(tmp_path / "out"), "--only", "0", *opt]) == 2
    err = capsys.readouterr().err
    assert f"{opt[0]} does not apply to --only" in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()

def test_only_refuses_a_folder_of_another_campaign(small_run, tmp_path, capsys):
    f, res = small_run
    # --runs 2 maps run 3 to sample 1 of the second grid point (c2 = 0.1); in DIR it is sample 3 of the first
    assert campaign.run_values(campaign.load_campaign(f, 2), 3)[1]["plant_uncertainty.c2"] == 0.1
    assert main(["campaign", str(f), "--out", str(res.out), "--only", "3", "--runs", "2", "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "manifest.json" in err and "--runs" in err
    changed = _write(tmp_path, SMALL.replace("seed = 7", "seed = 8"))
    assert main(["campaign", str(changed), "--out", str(res.out), "--only", "3", "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "manifest.json" in err and "sha256 differs" in err
    assert not (res.out / "run3").exists()
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "manifest.json").write_text("[]", encoding="utf-8")
    assert main(["campaign", str(f), "--out", str(bad), "--only", "3", "--no-plots"]) == 2
    assert "no readable manifest" in capsys.readouterr().err

def test_progress_line_shows_runs_rate_and_eta():
    buf = io.StringIO()
    cb = campaign.progress_printer(buf, min_seconds=0.0)
    cb(3, 10, 1.5)
    cb(10, 10, 5.0)
    text = buf.getvalue()
    assert "3/10 runs" in text and "2.0 runs/s" in text and "eta 4 s" in text and "10/10 runs" in text


def test_worst_scenario_text_is_a_valid_scenario_file(tmp_path):
    from tsgyro_rt.scenario import load_scenario

    camp = campaign.load_campaign(_write(tmp_path))
    p = tmp_path / "w.toml"
    p.write_text(campaign.run_scenario_text(camp, 5), encoding="utf-8")
    sc, ref = load_scenario(str(p)), campaign.run_scenario(camp, 5)
    for k in ("x0", "xhat0", "noise_rms"):
        assert np.array_equal(getattr(sc, k), getattr(ref, k))
    assert sc.plant_uncertainty == ref.plant_uncertainty and sc.sensor_seed == ref.sensor_seed
    # the file names the files the campaign read (absolute); the run itself used private copies of their bytes
    assert sc.duration == 0.003 and sc.design == (Path(__file__).resolve().parents[1] / "gains" / "paper_case1.toml")
    assert sc.design.read_bytes() == ref.design.read_bytes() and os.path.isabs(sc.header)


def test_a_broken_own_pool_is_rebuilt_and_its_chunks_retried(small_run, tmp_path, monkeypatch):
    from concurrent.futures.process import BrokenProcessPool

    f, res1 = small_run
    made = []

    class Pool:
        """The own pool's stand-in: the first one breaks on its first task, as when a worker is killed."""

        def __init__(self, workers: int, camp: object = None) -> None:
            self.inner = ThreadPoolExecutor(max_workers=workers)
            self.broken = not made
            self.shut = False
            made.append(self)

        def submit(self, fn, *args):  # type: ignore[no-untyped-def]
            if self.broken:
                fut: Future = Future()
                fut.set_exception(BrokenProcessPool("a process in the pool was terminated abruptly"))
                return fut
            return self.inner.submit(fn, *args)

        def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None:
            self.shut = True
            self.inner.shutdown(wait=wait, cancel_futures=cancel_futures)

    monkeypatch.setattr(campaign, "_own_pool", Pool)
    res = campaign.run_campaign(f, tmp_path / "out", workers=2, plots=False)
    assert len(made) == 2 and all(p.shut for p in made)  # rebuilt once, both shut down
    assert res.summary["failed_chunks"] == [] and res.summary["runs"] == 8
    _same(_deterministic(_table(res1.out)), _deterministic(_table(res.out)))


def test_a_force_design_campaign_has_sigma_and_two_inputs(tmp_path):
    f = _write(tmp_path, 'name = "f"\nscenario = "force_case1"\nruns = 2\nduration = 0.002\n'
                         '[vary]\n"actuator.u_max" = { choice = [[0.0, 0.0], [50.0, 50.0]] }\n')
    res = campaign.run_campaign(f, tmp_path / "out", workers=1, plots=False)
    cols = _table(res.out).column_names
    assert "sigma_settling[1]" in cols and "sigma_settling[2]" not in cols and "s_settling[0]" not in cols
    assert "control_rms[1]" in cols and "control_rms[2]" not in cols and "actuator.u_max[1]" in cols
    assert res.summary["runs"] == 2 and res.summary["errors"] == 0


@pytest.mark.parametrize("opts,words", [(["--workers", "0"], "--workers"), (["--runs", "0"], "--runs"),
                                        (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "own workers")])
def test_bad_options_are_exit_2_and_nothing_is_written(tmp_path, capsys, opts, words):
    rc = main(["campaign", str(_write(tmp_path)), "--out", str(tmp_path / "out"), *opts])
    assert rc == 2 and words in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


class _Killing:
    """A real process pool whose worker dies (os._exit) instead of running chunk 1 (the first time, or always)."""

    killed: list[int] = []
    always = False

    def __init__(self, workers: int, camp: object = None) -> None:
        from concurrent.futures import ProcessPoolExecutor

        self.pool = ProcessPoolExecutor(max_workers=workers)

    def submit(self, fn, camp, chunk, index):  # type: ignore[no-untyped-def]
        if index == 1 and (self.always or not self.killed):
            self.killed.append(index)
            return self.pool.submit(os._exit, 3)
        return self.pool.submit(fn, camp, chunk, index)

    def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None:
        self.pool.shutdown(wait=wait, cancel_futures=cancel_futures)


def test_a_lost_worker_of_the_own_pool_rebuilds_it(small_run, tmp_path, monkeypatch):
    f, res1 = small_run
    monkeypatch.setattr(_Killing, "killed", [])
    monkeypatch.setattr(campaign, "_own_pool", _Killing)
    res = campaign.run_campaign(f, tmp_path / "out", workers=2, plots=False)
    assert _Killing.killed == [1]
    assert res.summary["failed_chunks"] == [] and res.summary["runs"] == 8
    _same(_deterministic(_table(res1.out)), _deterministic(_table(res.out)))


def test_a_broken_executor_that_is_not_ours_fails_every_chunk_and_the_campaign_raises(small_run, tmp_path):
    """0 of N chunks is not a result: run_campaign raises naming the first cause (it returned with yield None)."""
    from concurrent.futures import ProcessPoolExecutor

    f, _ = small_run
    pool = ProcessPoolExecutor(max_workers=1)
    pool.submit(os._exit, 3).exception()  # the pool is broken from now on: submit raises
    with pytest.raises(campaign.TsgError, match=r"every chunk of the campaign failed \(3 of 3\); the first: chunk 0 "
                                                 r"\(runs 0\.\.2\): BrokenProcessPool"):
        campaign.run_campaign(f, tmp_path / "out", executor=pool, plots=False)
    assert not (tmp_path / "out" / "summary.json").exists()
    assert json.loads((tmp_path / "out" / "manifest.json").read_text())["chunks"] == 3  # --resume can finish it
    pool.shutdown()


def test_only_the_chunk_that_kills_its_worker_is_reported(small_run, tmp_path, monkeypatch):
    """The chunks in flight when the pool broke run again one at a time: the innocent ones complete."""
    f, res1 = small_run
    monkeypatch.setattr(_Killing, "killed", [])
    monkeypatch.setattr(_Killing, "always", True)
    monkeypatch.setattr(campaign, "_own_pool", _Killing)
    res = campaign.run_campaign(f, tmp_path / "out", workers=2, plots=False)
    assert len(_Killing.killed) >= 2  # its first attempt alone, then its retry, killed their workers
    assert [c["chunk"] for c in res.summary["failed_chunks"]] == [1]
    assert res.summary["runs"] == 5
    t1 = _table(res1.out).to_pydict()
    t = _table(res.out).to_pydict()
    assert t["run"] == [0, 1, 2, 6, 7] and t["seed"] == [t1["seed"][r] for r in t["run"]]


def test_unquoted_dotted_keys_in_vary_and_grid_mean_the_same(tmp_path):
    quoted = campaign.parse_campaign(SMALL, "c.toml", tmp_path)
    plain = campaign.parse_campaign(SMALL.replace('"plant_uncertainty.c1"', "plant_uncertainty.c1")
                                    .replace('"sensor.noise_rms"', "sensor.noise_rms")
                                    .replace('"plant_uncertainty.c2"', "plant_uncertainty.c2"), "c.toml", tmp_path)
    assert plain.vary == quoted.vary and plain.grid == quoted.grid
    assert [campaign.run_values(plain, r) for r in range(8)] == [campaign.run_values(quoted, r) for r in range(8)]


def test_the_hash_covers_the_scenario_file_and_its_design(tmp_path):
    import shutil

    gains = Path(__file__).resolve().parents[1] / "gains"
    shutil.copy(gains / "paper_case1.toml", tmp_path / "d.toml")
    (tmp_path / "s.toml").write_text('name = "s"\ndesign = "d.toml"\nduration = 0.002\n', encoding="utf-8")
    f = _write(tmp_path, 'name = "h"\nscenario = "s.toml"\nruns = 2\n')
    h0 = campaign.load_campaign(f).sha256
    assert campaign.load_campaign(f).sha256 == h0
    (tmp_path / "s.toml").write_text('name = "s"\ndesign = "d.toml"\nduration = 0.003\n', encoding="utf-8")
    h1 = campaign.load_campaign(f).sha256
    with (tmp_path / "d.toml").open("a", encoding="utf-8") as fh:
        fh.write("\n# edited\n")
    h2 = campaign.load_campaign(f).sha256
    assert len({h0, h1, h2}) == 3


def test_the_documented_campaign_files_are_valid():
    root = Path(__file__).resolve().parents[1]
    camp = campaign.load_campaign(root / "docs" / "examples" / "stiffness_spread.toml")
    assert camp.runs == 200 and camp.spec == {"true_position_max": 2e-3, "status_errors": 0.0}
    text = (root / "docs" / "campaigns.md").read_text(encoding="utf-8")
    block = text.split("```toml\n", 1)[1].split("```", 1)[0]
    doc = campaign.parse_campaign(block, "docs/campaigns.md", root)
    assert doc.runs == 3000 and [p.key for p in doc.grid] == ["plant_uncertainty.e1"] and doc.after == 0.4


def test_the_own_pool_is_started_and_warm_before_the_clock():
    """Like a Dask cluster's, the own pool's start-up is not in wall_s: its processes are up when it returns."""
    pool = campaign._own_pool(2)
    try:
        assert len(pool._processes) == 2 and all(p.is_alive() for p in pool._processes.values())
        assert pool.submit(os.getpid).result() in pool._processes
    finally:
        pool.shutdown()


def _core_modules() -> list[str]:
    """The names of the compiled cores with a header loaded in this process."""
    return sorted(m for m in sys.modules if m.startswith("_tsg_hdr_"))


def _pid_and_cores() -> tuple[int, list[str]]:
    import time

    time.sleep(0.05)  # the processes take turns
    return os.getpid(), _core_modules()


def test_the_own_pool_loads_the_campaigns_controller_as_it_starts(tmp_path):
    """Loading the core is start-up (as a process's own is), not the first chunk's time: every process
    has loaded it when the pool is returned (the first process up must not answer for the others)."""
    camp = campaign.load_campaign(_write(tmp_path))
    pool = campaign._own_pool(2, camp)
    try:
        assert len(pool._processes) == 2
        answers = dict(f.result() for f in [pool.submit(_pid_and_cores) for _ in range(8)])
        assert set(answers) == set(pool._processes) and all(answers.values())
    finally:
        pool.shutdown()
    bare = campaign._own_pool(1)
    try:
        assert bare.submit(_core_modules).result() == []
    finally:
        bare.shutdown()


def test_dask_workers_are_warmed_with_client_run_and_a_failure_is_left_to_the_chunks(tmp_path):
    camp = campaign.load_campaign(_write(tmp_path))
    calls = []

    class Client:
        def run(self, fn, *args):  # type: ignore[no-untyped-def]
            calls.append((fn, args))
            raise OSError("a worker went away")

    campaign._warm_dask(Client(), camp)  # no exception: the chunks report what fails
    assert calls == [(campaign._warm, (camp,))]


def test_a_chunk_reads_its_design_once(tmp_path, monkeypatch):
    from tsgyro_rt import design

    camp = campaign.load_campaign(_write(tmp_path))
    campaign.run_chunk(camp, 3, 0)  # the controller compiled and loaded
    read = []
    orig = design.load_design
    monkeypatch.setattr(design, "load_design", lambda p: read.append(p) or orig(p))
    rows = campaign.run_chunk(camp, 3, 0)
    assert len(rows) == 3 and all(r["error"] is None for r in rows)
    assert len(read) == 1


def test_a_runs_document_leaves_the_campaigns_and_other_runs_documents_as_they_were(tmp_path):
    import copy

    text = SMALL.replace("[grid]", '"disturbance.0.rms" = { uniform = [1e-4, 1e-3] }\n\n[grid]')
    base = tmp_path / "s.toml"
    base.write_text('name = "s"\ndesign = "%s"\n[[disturbance]]\nkind = "noise"\nrms = [0.0, 0.0]\n'
                    "bandwidth = 100.0\n" % (Path(__file__).resolve().parents[1] / "gains" / "paper_case1.toml"),
                    encoding="utf-8")
    camp = campaign.load_campaign(_write(tmp_path, text.replace('scenario = "paper_case1"', 'scenario = "s.toml"')))
    before = copy.deepcopy(camp.document)
    docs = [campaign.run_document(camp, r)[2] for r in range(4)]
    assert camp.document == before
    for a, b in zip(docs, docs[1:]):
        assert a["sensor"] is not b["sensor"] and a["sensor"]["seed"] != b["sensor"]["seed"]
        assert a["disturbance"][0]["seed"] != b["disturbance"][0]["seed"]
        assert a["plant_uncertainty"]["c1"] != b["plant_uncertainty"]["c1"] and a["x0"] != b["x0"]
        assert a["xhat0"] == a["x0"] and a["disturbance"][0]["rms"] != b["disturbance"][0]["rms"]


def test_a_worker_start_up_that_fails_is_left_to_the_chunks(tmp_path, monkeypatch):
    """An initializer that raises would break the pool and hide the cause behind BrokenProcessPool."""
    from tsgyro_rt import batch

    camp = campaign.load_campaign(_write(tmp_path))

    def fail(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise OSError(24, "Too many open files")

    monkeypatch.setattr(batch, "build_controller", fail)
    campaign._warm(camp)  # no exception
