"""`sil`'s output folder never loses a file sil did not write: --force without an earlier run, files that
appear while the run goes, links in the folder, its mode, SIGTERM/SIGHUP, an empty --out."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import time

import pytest

from tsgyro_rt import sil
from tsgyro_rt._files import StagedFiles, file_record
from tsgyro_rt.cli import main

SHORT = ["--duration", "0.001"]


def one_line_error(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tsgyro-rt: error: "), lines
    return lines[0]


def test_force_without_an_earlier_run_deletes_and_overwrites_nothing(tmp_path, capsys):
    out = tmp_path / "p"
    out.mkdir()
    for name, text in (("inputs.csv", "data"), ("control.png", "mine"), ("README", "keep")):
        (out / name).write_text(text)
    assert main(["sil", "paper_case1", *SHORT, "--no-plots", "--out", str(out), "--force"]) == 0
    assert {n: (out / n).read_text() for n in ("inputs.csv", "control.png", "README")} == \
        {"inputs.csv": "data", "control.png": "mine", "README": "keep"}
    files = json.loads((out / "metrics.json").read_text())["files"]
    assert sorted(files) == ["report.txt", "traces.npz"]
    assert all(files[n] == file_record(out / n) for n in files)
    capsys.readouterr()
    # with figures, control.png would be overwritten: refused, naming it, before anything is written
    before = sorted(p.name for p in out.iterdir())
    (out / "metrics.json").unlink()
    assert main(["sil", "paper_case1", *SHORT, "--save-inputs", "--out", str(out), "--force"]) == 2
    err = one_line_error(capsys)
    assert f"{out / 'control.png'}: has the name of an output but is not a file of an earlier run" in err
    assert (out / "control.png").read_text() == "mine" and (out / "inputs.csv").read_text() == "data"
    assert sorted(p.name for p in out.iterdir()) == sorted(set(before) - {"metrics.json"})


def test_force_removes_only_the_files_the_earlier_run_listed(tmp_path, capsys):
    out = tmp_path / "p"
    assert main(["sil", "paper_case1", *SHORT, "--out", str(out)]) == 0  # figures
    (out / "notes.txt").write_text("mine")
    assert main(["sil", "paper_case1", *SHORT, "--no-plots", "--out", str(out), "--force"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "notes.txt", "report.txt", "traces.npz"]
    # an earlier run of a version that listed no files: its metrics.json is not a run's marker
    m = json.loads((out / "metrics.json").read_text())
    del m["files"]
    (out / "metrics.json").write_text(json.dumps(m))
    (out / "notes.txt").unlink()
    capsys.readouterr()
    assert main(["sil", "paper_case1", *SHORT, "--no-plots", "--out", str(out)]) == 2
    assert "a metrics.json that lists no files of a run" in one_line_error(capsys)


def test_force_never_writes_through_a_link_in_the_folder(tmp_path, capsys):
    thesis = tmp_path / "thesis.txt"
    thesis.write_text("thesis")
    out = tmp_path / "f"
    out.mkdir()
    (out / "report.txt").symlink_to("../thesis.txt")
    (out / "notes.txt").write_text("x")
    assert main(["sil", "paper_case1", *SHORT, "--no-plots", "--out", str(out), "--force"]) == 2
    assert f"{out / 'report.txt'} (a symbolic link): has the name of an output" in one_line_error(capsys)
    assert thesis.read_text() == "thesis" and (out / "report.txt").is_symlink()


def test_a_link_that_appears_in_the_folder_written_in_place_is_refused_at_the_commit(tmp_path):
    out = tmp_path / "f"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("victim")
    with pytest.raises(Exception, match="a symbolic link.*is not a file of an earlier run"):
        with StagedFiles(into=out, owned={}) as st:
            st.write_text(out / "report.txt", "report")
            (out / "report.txt").symlink_to(victim)
            st.commit()
    assert victim.read_text() == "victim" and [p.name for p in out.iterdir()] == ["report.txt"]


def _rerun_adding(tmp_path, capsys, monkeypatch, name: str, text: str) -> int:
    """A second run into an earlier run's folder, during which the user writes ``name`` into it."""
    out = tmp_path / "run"
    assert main(["sil", "paper_case1", *SHORT, "--no-plots", "--out", str(out)]) == 0
    real = sil.execute

    def execute(*a, **k):
        res = real(*a, **k)
        (out / name).write_text(text)  # the user writes into the folder while the run goes
        return res

    monkeypatch.setattr(sil, "execute", execute)
    capsys.readouterr()
    return main(["sil", "paper_case1", *SHORT, "--no-plots", "--out", str(out)])


def test_a_file_added_while_the_run_goes_survives_the_swap(tmp_path, capsys, monkeypatch):
    out = tmp_path / "run"
    assert _rerun_adding(tmp_path, capsys, monkeypatch, "my_notes.txt", "notes") == 0
    assert (out / "my_notes.txt").read_text() == "notes"
    assert f"{out / 'my_notes.txt'}: appeared while the run went; kept" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no staged or earlier folder left


def test_an_earlier_file_edited_while_the_run_goes_is_not_replaced(tmp_path, capsys, monkeypatch):
    out = tmp_path / "run"
    assert _rerun_adding(tmp_path, capsys, monkeypatch, "report.txt", "my edited report, longer than it was") == 2
    assert "report.txt: appeared or changed while the run went" in one_line_error(capsys)
    assert (out / "report.txt").read_text() == "my edited report, longer than it was"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_replaced_folder_keeps_files_that_appear_without_a_known_list(tmp_path):
    """`campaign --only` makes StagedFiles(replace=...) without owned: the entries when it is made are the run's."""
    out = tmp_path / "run1"
    out.mkdir()
    (out / "metrics.json").write_text("{}")
    with StagedFiles(replace=out) as st:
        st.write_text(out / "metrics.json", "{}\n")
        (out / "mine.txt").write_text("mine")
        st.commit()
    assert (out / "mine.txt").read_text() == "mine" and (out / "metrics.json").read_text() == "{}\n"
    assert any("mine.txt" in n for n in st.notes)


def test_the_swap_keeps_the_folder_mode(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["sil", "paper_case1", *SHORT, "--no-plots", "--out", str(out)]) == 0
    os.chmod(out, 0o700 | stat.S_ISGID)
    ino = out.stat().st_ino
    assert main(["sil", "paper_case1", *SHORT, "--no-plots", "--out", str(out)]) == 0
    assert out.stat().st_ino != ino and stat.S_IMODE(out.stat().st_mode) == 0o700 | stat.S_ISGID


def test_an_empty_out_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["sil", "paper_case1", *SHORT, "--no-plots", "--out", ""]) == 2
    assert "--out: empty folder name" in one_line_error(capsys)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_delete_the_staging_folder(tmp_path, signum):
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "tsgyro_rt.cli", "sil", "paper_case1", "--duration", "5",
                          "--no-plots", "--save-inputs", "--out", str(out)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        for _ in range(1200):  # the staging folder appears when inputs.csv is opened, before the loop
            if any(x.name.startswith(".run.") for x in tmp_path.iterdir()) or p.poll() is not None:
                break
            time.sleep(0.05)
        assert p.poll() is None, "the run ended before the signal"
        time.sleep(0.3)
        p.send_signal(signum)
        err = p.communicate(timeout=120)[1]
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 128 + signum, err
    assert f"stopped by {signal.Signals(signum).name}" in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("force", [False, True])
def test_a_file_changed_since_the_earlier_run_is_not_that_runs(tmp_path, capsys, force):
    """Second review, finding 3: metrics.json records each file's size and sha256; a file edited or replaced
    under an output's name is the user's: neither overwritten nor deleted."""
    out = tmp_path / "s5"
    assert main(["sil", "paper_case1", *SHORT, "--out", str(out)]) == 0  # figures
    (out / "report.txt").write_text("notes\n")
    (out / "control.png").write_bytes(b"my figure")
    capsys.readouterr()
    assert main(["sil", "paper_case1", *SHORT, "--no-plots", "--out", str(out), *(["--force"] if force else [])]) == 2
    err = one_line_error(capsys)
    assert ("report.txt" in err and "lists it, but" in err) if force else "lists it, but it changed since" in err
    assert (out / "report.txt").read_text() == "notes\n" and (out / "control.png").read_bytes() == b"my figure"
    (out / "report.txt").unlink()  # only control.png is foreign now: --force keeps it, it is not written
    assert main(["sil", "paper_case1", *SHORT, "--no-plots", "--out", str(out), "--force"]) == 0
    assert (out / "control.png").read_bytes() == b"my figure" and not (out / "states.png").exists()


def test_force_names_a_listed_output_that_is_now_a_folder(tmp_path, capsys):
    """Second review, finding 9: the message says the earlier run lists it, not that no run does."""
    out = tmp_path / "s9"
    assert main(["sil", "paper_case1", *SHORT, "--no-plots", "--out", str(out)]) == 0
    (out / "report.txt").unlink()
    (out / "report.txt").mkdir()
    capsys.readouterr()
    assert main(["sil", "paper_case1", *SHORT, "--no-plots", "--out", str(out), "--force"]) == 2
    err = one_line_error(capsys)
    assert "the earlier run's metrics.json lists it, but it is not the file that run wrote" in err
    assert "no earlier run" not in err
