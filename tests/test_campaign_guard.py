"""Campaigns: one spelling per key, loud failures, bounded resources, signals, checked options (issue 20)."""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import pytest

pytest.importorskip("pyarrow")
from tsgyro_rt import campaign  # noqa: E402
from tsgyro_rt.cli import main  # noqa: E402
from tsgyro_rt.errors import TsgError  # noqa: E402

GAINS = Path(__file__).resolve().parents[1] / "gains"
BASE = 'name = "k"\nscenario = "paper_case1"\nruns = 2\nduration = 0.002\n'


def _write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def _noisy(tmp_path: Path) -> Path:
    """A campaign header on a scenario with one noise disturbance term (term 0)."""
    (tmp_path / "s.toml").write_text(f'name = "s"\ndesign = "{(GAINS / "paper_case1.toml").as_posix()}"\n'
                                     '[[disturbance]]\nkind = "noise"\nrms = [0.0, 0.0]\nbandwidth = 100.0\n',
                                     encoding="utf-8")
    return tmp_path


def _exit2(tmp_path: Path, capsys, text: str, *opts: str) -> str:  # type: ignore[no-untyped-def]
    f = _write(tmp_path, text)
    rc = main(["campaign", str(f), "--out", str(tmp_path / "out"), *opts])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("tsgyro-rt: error: ") and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()
    return err


# --------------------------------------------------------------------------------------
# one spelling per key
# --------------------------------------------------------------------------------------

ALIASES = [
    ('"disturbance.00.rms" = { uniform = [0.0, 1e-3] }\n"disturbance.0.rms" = { uniform = [0.0, 2e-3] }\n',
     ["'disturbance.00.rms'", "'disturbance.0.rms'", "name one key"]),
    ('"sensor.noise_rms" = { choice = [[0.0, 0.0]] }\nsensor.noise_rms = { choice = [[1e-6, 1e-6]] }\n',
     ["[vary]: 'sensor.noise_rms' and sensor.noise_rms name one key"]),
    ('"disturbance.\u00b9.rms" = { uniform = [0.0, 1e-3] }\n', ["ASCII"]),  # superscript one: was a ValueError
    ('"disturbance.\u0660.rms" = { uniform = [0.0, 1e-3] }\n', ["ASCII"]),  # Arabic-Indic zero: was term 0
]


@pytest.mark.parametrize("vary,words", ALIASES, ids=["leading-zero", "quoted-and-dotted", "superscript",
                                                     "arabic-indic"])
def test_two_spellings_of_a_key_or_non_ascii_digits_are_exit_2_naming_them(tmp_path, capsys, vary, words):
    """Before: the later key won (the first one's column recorded values that never ran), or a traceback."""
    err = _exit2(_noisy(tmp_path), capsys, 'name = "k"\nscenario = "s.toml"\nruns = 2\nduration = 0.002\n[vary]\n'
                 + vary)
    assert all(w in err for w in words), err


def test_a_key_in_vary_and_on_the_grid_under_two_spellings_is_refused(tmp_path, capsys):
    err = _exit2(_noisy(tmp_path), capsys, 'name = "k"\nscenario = "s.toml"\nruns = 2\nduration = 0.002\n'
                 '[vary]\n"disturbance.0.rms" = { uniform = [0.0, 1e-3] }\n[grid]\n"disturbance.00.rms" = '
                 '[[0.0, 0.0]]\n')
    assert "in [vary] too" in err and "disturbance.00.rms" in err


def test_a_leading_zero_index_is_the_canonical_key(tmp_path):
    camp = campaign.parse_campaign('name = "k"\nscenario = "s.toml"\nruns = 2\n[vary]\n'
                                   '"disturbance.00.rms" = { uniform = [0.0, 1e-3] }\n', "c.toml", _noisy(tmp_path))
    assert [p.key for p in camp.vary] == ["disturbance.0.rms"]
    assert campaign.run_document(camp, 0)[2]["disturbance"][0]["rms"] == campaign.run_values(camp, 0)[1][
        "disturbance.0.rms"]


# --------------------------------------------------------------------------------------
# listed values, chunk, workers, output folder, scheduler
# --------------------------------------------------------------------------------------

def test_a_choice_the_loop_refuses_is_exit_2_at_load_time(tmp_path, capsys):
    """Before: a force design's plant.actuation = "paper" became error rows, exit 0."""
    err = _exit2(tmp_path, capsys, 'name = "f"\nscenario = "force_case1"\nruns = 2\nduration = 0.002\n'
                 '[vary]\n"plant.actuation" = { choice = ["force", "paper"] }\n')
    assert "[vary].'plant.actuation'.choice[1]" in err and "force design" in err


def test_chunk_is_bounded_by_memory(tmp_path, capsys):
    err = _exit2(tmp_path, capsys, BASE + f"chunk = {campaign.MAX_CHUNK_RUNS + 1}\n")
    assert ": chunk: at most" in err and "KiB per run" in err
    campaign.parse_campaign(BASE + f"chunk = {campaign.MAX_CHUNK_RUNS}\n", "c.toml", tmp_path)


def test_the_own_pool_has_at_most_one_process_per_chunk_and_a_stated_cap(tmp_path, monkeypatch):
    """Before: --workers 1000 on a 4-run campaign started 95 processes and kept growing."""
    made: list[int] = []

    class Pool(ThreadPoolExecutor):
        def __init__(self, workers: int, camp: object = None) -> None:
            made.append(workers)
            super().__init__(max_workers=workers)

    monkeypatch.setattr(campaign, "_own_pool", Pool)
    res = campaign.run_campaign(_write(tmp_path, BASE.replace("runs = 2", "runs = 4") + "chunk = 1\n"),
                                tmp_path / "out", workers=1000, plots=False)
    assert made == [4] and res.summary["workers"] == 4
    from tsgyro_rt import campaign_exec

    cap = campaign_exec.WORKERS_PER_CPU * campaign_exec.cpu_count()
    assert campaign_exec.worker_count(10 ** 6, 10 ** 6) == cap and campaign_exec.worker_count(3, 10 ** 6) == 3


def test_a_long_grid_reads_the_design_once_and_reports_progress(tmp_path, monkeypatch):
    """Before: each listed value loaded the design again (a 20,000-value grid took 22.5 s to check, now 4.0 s)."""
    from tsgyro_rt import design

    reads: list[Path] = []
    orig = design.load_design
    monkeypatch.setattr(design, "load_design", lambda p: reads.append(Path(p)) or orig(p))
    values = ", ".join(repr(-0.1 + 0.2 * i / 599) for i in range(600))
    seen: list[tuple[int, int]] = []
    camp = campaign.load_campaign(_write(tmp_path, BASE + f'[grid]\n"plant_uncertainty.c1" = [{values}, 0.1]\n'),
                                  progress=lambda done, total: seen.append((done, total)))
    assert camp.points == 601 and len(reads) == 1
    assert seen[-1] == (601, 601) and [d for d, _ in seen[:2]] == [256, 512]


def test_a_campaign_too_large_for_the_drivers_memory_is_refused(tmp_path, capsys):
    from tsgyro_rt import campaign_exec

    with pytest.raises(TsgError, match="runs: 1,000,000 runs of 40 columns need about 732 MiB"):
        campaign_exec.check_driver_memory("c.toml", 10 ** 6, 40, memory=1 << 30)
    campaign_exec.check_driver_memory("c.toml", 10 ** 6, 40, memory=2 << 30)
    err = _exit2(tmp_path, capsys, BASE, "--runs", str(2 ** 30), "--workers", "1")
    assert ": runs: " in err and "split the campaign" in err


@pytest.mark.parametrize("address,words", [("not a url", "not an address"), ("", "empty address"),
                                           ("foo://host:8786", "unknown scheme 'foo'"),
                                           ("tcp://127.0.0.1:99999", "port 99999")])
def test_a_bad_scheduler_address_is_exit_2_at_once(tmp_path, capsys, address, words):
    """Before: a ValueError traceback, or 30 s of waiting for port 99999."""
    err = _exit2(tmp_path, capsys, BASE, "--scheduler", address)
    assert words in err


def test_bad_output_folders_are_exit_2_with_a_clear_message(tmp_path, capsys, monkeypatch):
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    f = _write(tmp_path, BASE)
    assert main(["campaign", str(f), "--out", str(tmp_path / "dangling")]) == 2
    assert "symbolic link" in capsys.readouterr().err and not (tmp_path / "nowhere").exists()
    (tmp_path / "o" / "x").mkdir(parents=True)
    (tmp_path / "o" / "runs").write_text("", encoding="utf-8")
    assert main(["campaign", str(f), "--out", str(tmp_path / "o"), "--resume"]) == 2
    assert f"{tmp_path / 'o' / 'runs'}: exists and is not a folder" in capsys.readouterr().err
    monkeypatch.chdir(tmp_path)
    assert main(["campaign", str(f), "--out", ""]) == 2  # before: the default folder out/campaign/k
    assert "empty folder name" in capsys.readouterr().err and not (tmp_path / "out").exists()


def test_an_unwritable_cache_for_the_input_copies_is_a_clear_error(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    cache.write_text("not a folder", encoding="utf-8")
    monkeypatch.setenv("TSGYRO_RT_CACHE", str(cache))
    with pytest.raises(TsgError, match="cannot write the private copy .*TSGYRO_RT_CACHE"):
        campaign.load_campaign(_write(tmp_path, BASE))


def test_a_fresh_start_into_a_full_folder_leaves_no_lock_file_there(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("x", encoding="utf-8")
    with pytest.raises(TsgError, match="exists; give another --out"):
        campaign.run_campaign(_write(tmp_path, BASE), out, executor=ThreadPoolExecutor(1), plots=False)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_a_second_start_into_a_folder_being_written_is_refused(tmp_path):
    """Before: no lock; two fresh starts could both find the folder empty and write into it."""
    out = tmp_path / "out"
    out.mkdir()
    with open(out / ".tsgyro-campaign.lock", "a+b") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)  # what a running campaign holds
        with pytest.raises(TsgError, match="another campaign is writing into this folder"):
            campaign.run_campaign(_write(tmp_path, BASE), out, executor=ThreadPoolExecutor(1), plots=False)
    res = campaign.run_campaign(_write(tmp_path, BASE), out, executor=ThreadPoolExecutor(1), plots=False)
    assert res.summary["runs"] == 2  # the lock file alone does not make the folder "in use"


# --------------------------------------------------------------------------------------
# failures that exit 0
# --------------------------------------------------------------------------------------

def test_a_failed_chunk_makes_the_cli_exit_non_zero_after_the_report(tmp_path, capsys, monkeypatch):
    class Pool(ThreadPoolExecutor):
        def __init__(self, workers: int, camp: object = None) -> None:
            super().__init__(max_workers=1)

        def submit(self, fn, *args):  # type: ignore[no-untyped-def]
            if args[-1] == 1:
                fut: Future = Future()
                fut.set_exception(RuntimeError("chunk 1 lost"))
                return fut
            return super().submit(fn, *args)

    monkeypatch.setattr(campaign, "_own_pool", Pool)
    f = _write(tmp_path, BASE.replace("runs = 2", "runs = 4") + "chunk = 2\n")
    assert main(["campaign", str(f), "--out", str(tmp_path / "out"), "--no-plots"]) == 1
    cap = capsys.readouterr()
    assert "runs completed   2 of 4" in cap.out and "failed chunks    1" in cap.out
    assert "1 chunks failed twice" in cap.err


GUARDLESS = """\
from tsgyro_rt.campaign import run_campaign

res = run_campaign({f!r}, {out!r}, workers=2, plots=False)
print("yield", res.summary["yield"])
"""


def test_a_script_without_the_main_guard_is_told_to_add_it_at_once(tmp_path):
    """Before: every worker re-imported the script, every chunk failed with BrokenProcessPool, exit 0."""
    f = _write(tmp_path, BASE.replace("runs = 2", "runs = 4") + "chunk = 1\n")
    script = tmp_path / "unguarded.py"
    script.write_text(GUARDLESS.format(f=str(f), out=str(tmp_path / "out")), encoding="utf-8")
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    took = time.monotonic() - t0
    assert p.returncode != 0 and "yield" not in p.stdout
    assert 'if __name__ == "__main__":' in p.stderr and f"{script}, line 3" in p.stderr, p.stderr
    assert not (tmp_path / "out").exists()
    print(f"unguarded script: error after {took:.2f} s")
    guarded = tmp_path / "guarded.py"
    body = GUARDLESS.format(f=str(f), out=str(tmp_path / "out2")).splitlines()
    guarded.write_text("\n".join(body[:2] + ['if __name__ == "__main__":'] + ["    " + x for x in body[2:]]) + "\n",
                       encoding="utf-8")
    p = subprocess.run([sys.executable, str(guarded)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert p.returncode == 0 and "yield" in p.stdout, p.stderr


def test_a_script_without_the_guard_may_run_on_a_dask_cluster(tmp_path):
    """Dask workers never import the driver's script: the guard is asked for the process pool only."""
    pytest.importorskip("distributed")
    f = _write(tmp_path, BASE)
    script = tmp_path / "unguarded_dask.py"
    script.write_text("from distributed import Client\nfrom tsgyro_rt.campaign import run_campaign\n\n"
                      "client = Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None)\n"
                      f"res = run_campaign({str(f)!r}, {str(tmp_path / 'out')!r}, executor=client, plots=False)\n"
                      "print('yield', res.summary['yield'])\nclient.close()\n", encoding="utf-8")
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert p.returncode == 0 and "yield" in p.stdout, p.stderr


def test_a_worker_that_imports_the_script_again_refuses_at_once():
    """The second line of defence: run_campaign called from a module run as ``__mp_main__``."""
    code = "from tsgyro_rt.campaign import run_campaign\nrun_campaign('x.toml', 'out')\n"
    with pytest.raises(TsgError, match="worker process imports this script"):
        exec(compile(code, "script.py", "exec"), {"__name__": "__mp_main__"})


# --------------------------------------------------------------------------------------
# signals
# --------------------------------------------------------------------------------------

def _descendants(pid: int) -> set[int]:
    kids: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            kids.setdefault(ppid, []).append(int(d.name))
    out, todo = set(), [pid]
    while todo:
        for k in kids.get(todo.pop(), []):
            out.add(k)
            todo.append(k)
    return out


def _alive(pid: int) -> bool:
    try:
        st = (Path("/proc") / str(pid) / "stat").read_text()
    except OSError:
        return False
    return st.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc")
def test_sigterm_stops_the_pool_and_leaves_only_complete_chunks(tmp_path):
    """Before: SIGTERM killed the driver alone; the forkserver, the resource tracker and the workers lived on."""
    f = _write(tmp_path, BASE.replace("runs = 2", "runs = 64").replace("duration = 0.002", "duration = 0.3")
               + "chunk = 1\n")
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "tsgyro_rt.cli", "campaign", str(f), "--out", str(out),
                          "--workers", "2", "--no-plots"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not list((out / "runs").glob("chunk-*.parquet")) and time.monotonic() < deadline and p.poll() is None:
            time.sleep(0.1)
        kids = _descendants(p.pid)
        assert len(kids) >= 3, "expected the forkserver, the resource tracker and the workers"
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 128 + signal.SIGTERM and "stopped by SIGTERM" in err and "Traceback" not in err, err
    time.sleep(1.0)
    assert [k for k in kids if _alive(k)] == []
    assert not [x for x in (out / "runs").iterdir() if x.name.startswith(".")]  # no half-written chunk
    from tsgyro_rt.campaign_store import scan_chunks

    camp = campaign.load_campaign(f)
    good, damaged = scan_chunks(out, camp.sha256, camp.runs, 1, move_damaged=False)
    assert good and damaged == [] and len(good) < 64


def test_the_own_pools_workers_leave_sigint_to_the_driver():
    """Before: a Ctrl-C while the pool started reached the children too (KeyboardInterrupt tracebacks)."""
    pool = campaign._own_pool(1)
    try:
        assert pool.submit(signal.getsignal, signal.SIGINT).result() == signal.SIG_IGN
        assert signal.SIGINT not in pool.submit(signal.pthread_sigmask, signal.SIG_BLOCK, set()).result()
        pid = pool.submit(os.getpid).result()
        os.kill(pid, signal.SIGINT)
        time.sleep(0.2)
        assert pool.submit(os.getpid).result() == pid  # still there, still working
    finally:
        pool.shutdown()


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc")
def test_ctrl_c_while_the_pool_starts_prints_no_childs_traceback(tmp_path):
    f = _write(tmp_path, BASE.replace("runs = 2", "runs = 8") + "chunk = 1\n")
    p = subprocess.Popen([sys.executable, "-m", "tsgyro_rt.cli", "campaign", str(f), "--out", str(tmp_path / "out"),
                          "--workers", "2", "--no-plots"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while len(_descendants(p.pid)) < 3 and time.monotonic() < deadline and p.poll() is None:
            time.sleep(0.001)  # the forkserver, the resource tracker and a worker starting: then Ctrl-C
        os.killpg(p.pid, signal.SIGINT)  # as a terminal's Ctrl-C: to every process of the group
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err


# --------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------

def test_figures_of_extreme_values_leak_no_warning_and_do_not_fail(tmp_path):
    """Before: matplotlib's RuntimeWarnings (overflow) reached stderr, then a LinAlgError killed the report."""
    import warnings

    import numpy as np

    from tsgyro_rt.export import StagedFiles

    camp = campaign.parse_campaign(BASE + '[vary]\n"plant_uncertainty.c1" = { uniform = [-0.1, 0.1] }\n'
                                   '"sensor.delay" = { choice = [true, false] }\n[spec]\ntrue_position_max = 1e-3\n',
                                   "c.toml", tmp_path)
    n = 4
    cols = {c: np.full(n, np.nan) for c in camp.metric_columns}
    cols.update(run=np.arange(n), seed=np.arange(n), error=np.array([None] * n, dtype=object),
                **{"pass": np.zeros(n, bool), "plant_uncertainty.c1": np.array([-1.7e308, 1.7e308, 0.0, 1.0]),
                   "sensor.delay": np.array([True, False, True, False], dtype=object),
                   "true_position_max": np.array([1e-320, 1e300, 0.0, 5e-324])})
    with warnings.catch_warnings(record=True) as caught, StagedFiles() as st:
        warnings.simplefilter("always")
        names = campaign.write_figures(cols, camp, tmp_path / "figures", st)
        st.commit()
    shown = [str(w.message) for w in caught if issubclass(w.category, (RuntimeWarning, UserWarning))]
    assert shown == []  # what numpy and matplotlib would print on stderr
    assert "true_position_max_vs_plant_uncertainty_c1.png" in names and (tmp_path / "figures" / names[0]).is_file()
