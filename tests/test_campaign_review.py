"""Campaign findings of the hostile review after issue 20's first round: the report's worst files, ranges outside
a key's domain, the code's identity on resume, ``--only`` folders, the scheduler connect, the driver's script."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("pyarrow")
from tsgyro_rt import campaign  # noqa: E402
from tsgyro_rt._files import file_record  # noqa: E402
from tsgyro_rt.cli import main  # noqa: E402
from tsgyro_rt.errors import TsgError  # noqa: E402

#: 4 runs of 100 steps, chunks of 2.
TINY = """\
name = "tiny"
scenario = "paper_case1"
runs = 4
seed = 3
duration = 0.001
chunk = 2

[vary]
"x0" = { uniform = [-0.01, 0.01] }

[spec]
true_position_max = 0.005
"""


def _write(tmp_path: Path, text: str = TINY) -> Path:
    p = tmp_path / "c.toml"
    p.write_text(text, encoding="utf-8")
    return p


# C3 ------------------------------------------------------------------------------------

def test_the_report_deletes_only_the_worst_files_an_earlier_report_wrote(tmp_path):
    f = _write(tmp_path)
    out = tmp_path / "out"
    campaign.run_campaign(f, out, workers=1, plots=False)
    written = sorted(p.name for p in (out / "worst").glob("*.toml"))
    assert written and sorted(json.loads((out / "summary.json").read_text())["worst_files"]) == \
        sorted(f"run{r}.toml" for r in campaign.worst_runs(campaign.read_rows(out, campaign.load_campaign(f))))
    mine = {"run0_tweaked.toml": "a", "runaway.toml": "b", "run999.toml": "c"}  # run999: no report wrote it
    for name, text in mine.items():
        (out / "worst" / name).write_text(text)
    stale = out / "worst" / "run3.toml"  # as if an earlier report had written it: recorded in summary.json
    summary = json.loads((out / "summary.json").read_text())
    if "run3.toml" not in summary["worst_files"]:
        stale.write_text("old")
        summary["worst_files"]["run3.toml"] = file_record(stale)
        (out / "summary.json").write_text(json.dumps(summary))
    campaign.chunk_path(out, 1).unlink()
    campaign.run_campaign(f, out, workers=1, plots=False, resume=True)
    for name, text in mine.items():
        assert (out / "worst" / name).read_text() == text, name  # the user's files stay
    now = json.loads((out / "summary.json").read_text())["worst_files"]
    assert sorted(p.name for p in (out / "worst").glob("run[0-9]*.toml") if p.name not in mine) == sorted(now)


# M3 ------------------------------------------------------------------------------------

@pytest.mark.parametrize("line, key", [
    ('"actuator.u_max" = { uniform = [-5.0, -1.0] }', "actuator.u_max"),
    ('"metrics.s_band" = { uniform = [-1.0, 0.0] }', "metrics.s_band"),
    ('"plant_uncertainty.a1" = { uniform = [-2.0, -1.5] }', "plant_uncertainty.a1"),
    ('"plant_uncertainty.a1" = { normal = [-3.0, 0.1] }', "plant_uncertainty.a1"),
])
def test_a_range_wholly_outside_the_keys_domain_is_exit_2_naming_it(tmp_path, capsys, line, key):
    f = _write(tmp_path, TINY.replace('"x0" = { uniform = [-0.01, 0.01] }', line))
    assert main(["campaign", str(f), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert key in err and "wholly outside" in err
    assert not (tmp_path / "out").exists()


def test_a_step_time_range_below_zero_is_exit_2(tmp_path, capsys):
    sc = tmp_path / "s.toml"
    design = (Path(__file__).resolve().parents[1] / "gains" / "paper_case1.toml").as_posix()
    sc.write_text(f'name = "s"\ndesign = "{design}"\n[[disturbance]]\nkind = "step"\namplitude = [0.1, 0.1]\n'
                  'time = 0.0005\n')
    f = _write(tmp_path, TINY.replace('scenario = "paper_case1"', 'scenario = "s.toml"')
               .replace('"x0" = { uniform = [-0.01, 0.01] }', '"disturbance.0.time" = { uniform = [-2.0, -1.0] }'))
    assert main(["campaign", str(f), "--out", str(tmp_path / "out")]) == 2
    assert "disturbance.0.time" in capsys.readouterr().err


def test_a_range_partly_inside_the_domain_is_accepted(tmp_path):
    f = _write(tmp_path, TINY.replace('"x0" = { uniform = [-0.01, 0.01] }',
                                      '"plant_uncertainty.a1" = { uniform = [-2.0, 0.0] }'))
    assert campaign.load_campaign(f).vary[0].key == "plant_uncertainty.a1"


def test_a_campaign_whose_every_run_is_invalid_raises_and_the_cli_exits_non_zero(tmp_path, capsys, monkeypatch):
    # ranges that each pass the load check but whose every combination is invalid: a1 in [-1.2, -1.0]
    # gives invalid runs except near its upper end; force it by patching the draws to the lower end
    f = _write(tmp_path, TINY.replace('"x0" = { uniform = [-0.01, 0.01] }',
                                      '"plant_uncertainty.a1" = { uniform = [-1.5, 0.5] }'))
    real = campaign.run_values

    def low(camp, run):  # type: ignore[no-untyped-def]
        seed, values = real(camp, run)
        return seed, {**values, "plant_uncertainty.a1": -1.4}

    monkeypatch.setattr(campaign, "run_values", low)
    camp = campaign.load_campaign(f)
    with pytest.raises(TsgError, match="every run of the campaign is an invalid sample"):
        campaign.run_campaign(camp, tmp_path / "o1", executor=_Inline(), plots=False)
    assert not (tmp_path / "o1" / "summary.json").exists()


class _Inline:
    """An executor that runs a task at once in this process (so that a monkeypatch applies)."""

    def submit(self, fn, *args, **kwargs):  # type: ignore[no-untyped-def]
        from concurrent.futures import Future

        fut: Future = Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except Exception as exc:  # noqa: BLE001
            fut.set_exception(exc)
        return fut


# M5 ------------------------------------------------------------------------------------

def test_the_manifest_and_chunks_record_the_code_and_resume_refuses_another(tmp_path, capsys):
    import pyarrow.parquet as pq

    f = _write(tmp_path)
    out = tmp_path / "out"
    assert main(["campaign", str(f), "--out", str(out), "--workers", "1", "--no-plots"]) == 0
    ident = campaign.build_identity()
    import tsgyro_rt

    assert ident["version"] == tsgyro_rt.__version__ and len(ident["build"]) == 20
    man = json.loads((out / "manifest.json").read_text())
    assert man["tsgyro_rt"] == ident
    meta = json.loads(pq.read_schema(campaign.chunk_path(out, 0)).metadata[b"tsgyro_rt.campaign"])
    assert meta["tsgyro_rt"] == ident
    man["tsgyro_rt"] = {"version": "0.0.9", "build": "0123456789abcdef0123"}
    (out / "manifest.json").write_text(json.dumps(man))
    campaign.chunk_path(out, 1).unlink()
    capsys.readouterr()
    assert main(["campaign", str(f), "--out", str(out), "--workers", "1", "--resume", "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "0.0.9" in err and "0123456789abcdef0123" in err and ident["build"] in err
    assert not campaign.chunk_path(out, 1).exists()


def test_the_build_identity_follows_the_core_sources(tmp_path, monkeypatch):
    import shutil

    from tsgyro_rt import resources

    a = campaign.build_identity()
    copy = tmp_path / "csrc"
    shutil.copytree(resources.csrc_dir(), copy)
    monkeypatch.setattr(resources, "csrc_dir", lambda: copy)
    assert campaign.build_identity() == a
    with open(copy / "tsg_ctrl.c", "a") as fh:
        fh.write("\n/* changed */\n")
    assert campaign.build_identity()["build"] != a["build"]


# L5 ------------------------------------------------------------------------------------

def test_a_folder_of_only_runs_accepts_a_campaign_start_and_keeps_them(tmp_path, capsys):
    f = _write(tmp_path)
    out = tmp_path / "out"
    assert main(["campaign", str(f), "--out", str(out), "--only", "1", "--no-plots"]) == 0
    scen = (out / "run1" / "scenario.toml").read_text()
    assert main(["campaign", str(f), "--out", str(out), "--workers", "1", "--no-plots"]) == 0
    assert (out / "manifest.json").is_file() and (out / "run1" / "scenario.toml").read_text() == scen
    other = tmp_path / "other"
    assert main(["campaign", str(f), "--out", str(other), "--only", "1", "--no-plots"]) == 0
    (other / "notes.txt").write_text("mine")  # anything else still makes the folder not a campaign's to start
    capsys.readouterr()
    assert main(["campaign", str(f), "--out", str(other), "--workers", "1", "--no-plots"]) == 2
    assert "--resume" in capsys.readouterr().err


# M2, L8 ---------------------------------------------------------------------------------

@pytest.fixture
def no_client(monkeypatch):  # type: ignore[no-untyped-def]
    """distributed.Client replaced by one that records its calls and refuses (the probe must come first)."""
    distributed = pytest.importorskip("distributed")
    calls: list[str] = []

    def client(address, **kw):  # type: ignore[no-untyped-def]
        calls.append(address)
        raise OSError("the test's client: not connecting")

    monkeypatch.setattr(distributed, "Client", client)
    return calls


def test_a_refused_scheduler_port_fails_at_once_without_the_client(tmp_path, capsys, no_client):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens: refused
    f = _write(tmp_path)
    assert main(["campaign", str(f), "--out", str(tmp_path / "out"), "--scheduler", f"tcp://127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err
    assert f"127.0.0.1:{port}" in err and "cannot connect" in err and err.count("\n") == 1
    assert no_client == [] and not (tmp_path / "out").exists()


def test_a_port_that_accepts_but_never_speaks_dask_is_an_error(tmp_path, capsys, no_client, monkeypatch):
    from tsgyro_rt import campaign_exec

    monkeypatch.setattr(campaign_exec, "HANDSHAKE_TIMEOUT_S", 0.5)
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    port = srv.getsockname()[1]
    held: list[socket.socket] = []
    stop = threading.Event()

    def accept() -> None:  # accept and say nothing
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                held.append(srv.accept()[0])
            except OSError:
                continue

    t = threading.Thread(target=accept, daemon=True)
    t.start()
    try:
        f = _write(tmp_path)
        rc = main(["campaign", str(f), "--out", str(tmp_path / "out"), "--scheduler", f"127.0.0.1:{port}"])
    finally:
        stop.set()
        t.join()
        for c in held:
            c.close()
        srv.close()
    assert rc == 2
    err = capsys.readouterr().err
    assert "does not answer as a Dask scheduler" in err and no_client == [] and not (tmp_path / "out").exists()


def test_a_real_scheduler_passes_the_probe():
    distributed = pytest.importorskip("distributed")
    from tsgyro_rt import campaign_exec

    with distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=None) as cluster:
        campaign_exec.probe_scheduler(cluster.scheduler_address)


# M4 ------------------------------------------------------------------------------------

def _driver(tmp_path: Path, *args: str, stdin: str | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, *args], input=stdin, cwd=tmp_path, capture_output=True, text=True,
                          timeout=300)


def test_a_driver_read_from_stdin_is_refused_before_anything_is_written(tmp_path):
    _write(tmp_path)
    script = ("from tsgyro_rt.campaign import run_campaign\nif __name__ == '__main__':\n"
              "    run_campaign('c.toml', 'o', workers=1, plots=False)\n")
    p = _driver(tmp_path, "-", stdin=script)
    assert p.returncode != 0
    assert "read from stdin" in p.stderr and "save the script as a file" in p.stderr
    assert "__name__" not in p.stderr.splitlines()[-1]  # not the advice on the guard
    assert not (tmp_path / "o").exists()


def test_a_driver_given_with_python_c_runs_its_campaign(tmp_path):
    _write(tmp_path)
    p = _driver(tmp_path, "-c", "from tsgyro_rt.campaign import run_campaign\n"
                                "print(run_campaign('c.toml', 'o', workers=1, plots=False).summary['runs'])")
    assert p.returncode == 0, p.stderr
    assert p.stdout.split()[-1] == "4" and (tmp_path / "o" / "summary.json").is_file()


# second review, findings 1 and 6 ----------------------------------------------------------

@pytest.mark.parametrize("name", ["worst", "report.txt", "summary.json"])
def test_the_report_never_writes_through_a_link_in_its_folder(tmp_path, name):
    f = _write(tmp_path)
    out = tmp_path / "out"
    campaign.run_campaign(f, out, workers=1, plots=False)
    outside = tmp_path / "outside.txt"
    outside.write_text("mine\n")
    if name == "worst":  # a worst run's file made a link onto the campaign's own input file
        target = out / "worst" / sorted(json.loads((out / "summary.json").read_text())["worst_files"])[0]
        target.unlink()
        target.symlink_to(Path("..") / ".." / f.name)
        guarded = f
    else:
        target = out / name
        target.unlink()
        target.symlink_to(outside)
        guarded = outside
    before = guarded.read_bytes()
    with pytest.raises(TsgError, match="symbolic link"):
        campaign.run_campaign(f, out, workers=1, plots=False, resume=True)
    assert guarded.read_bytes() == before and target.is_symlink()


@pytest.mark.parametrize("link", ["folder", "file"])
def test_the_input_copies_are_never_written_through_a_link(tmp_path, link):
    f = _write(tmp_path)
    out = tmp_path / "out"
    campaign.run_campaign(f, out, workers=1, plots=False)
    mine = tmp_path / "mine"
    mine.mkdir()
    copies = sorted((out / "inputs").iterdir())
    for c in copies:
        (mine / c.name).write_text("the user's own\n")
    if link == "folder":
        shutil.rmtree(out / "inputs")
        (out / "inputs").symlink_to(mine)
    else:
        copies[0].unlink()
        copies[0].symlink_to(mine / copies[0].name)
    with pytest.raises(TsgError, match="symbolic link"):
        campaign.run_campaign(f, out, workers=1, plots=False, resume=True)
    assert all(p.read_text() == "the user's own\n" for p in mine.iterdir())


def test_a_worst_file_edited_in_place_is_not_overwritten_on_resume(tmp_path):
    f = _write(tmp_path)
    out = tmp_path / "out"
    campaign.run_campaign(f, out, workers=1, plots=False)
    edited = out / "worst" / sorted(json.loads((out / "summary.json").read_text())["worst_files"])[0]
    edited.write_text(edited.read_text() + "# my notes\n")
    with pytest.raises(TsgError, match="edited since"):
        campaign.run_campaign(f, out, workers=1, plots=False, resume=True)
    assert edited.read_text().endswith("# my notes\n")
