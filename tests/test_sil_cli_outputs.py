"""`tsgyro-rt sil` through the CLI: one-line errors with nothing written, all-or-nothing outputs."""

from __future__ import annotations

import errno
import json

import numpy as np
import pytest

from tsgyro_rt import sil
from tsgyro_rt.cli import main

from conftest import GAINS


def one_line_error(capsys) -> str:
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tsgyro-rt: error: "), cap.err
    return lines[0]


def scenario(tmp_path, extra: str = "", name: str = "s.toml"):
    f = tmp_path / name
    f.write_text(f'design = "{GAINS / "paper_case1.toml"}"\nheader = "{GAINS / "paper_case1.h"}"\n' + extra)
    return f


@pytest.mark.parametrize("args,pattern", [
    (["--duration", "5e-6"], r"duration 5e-06 is shorter than one sample period h = 1e-05"),
    (["--duration", "1e300"], r"duration 1e\+300 is .* sample periods .* more than the"),
    (["--duration", "inf"], r"--duration must be a finite number"),
    (["--trace-every", "0"], r"--trace-every must be >= 1 and below 2\^53, got 0"),
])
def test_bad_durations_are_one_line_and_write_nothing(tmp_path, capsys, args, pattern):
    out = tmp_path / "o"
    assert main(["sil", "paper_case1", "--out", str(out), "--no-plots", *args]) == 2
    import re

    assert re.search(pattern, one_line_error(capsys))
    assert not out.exists()


@pytest.mark.parametrize("extra,pattern", [
    ("substeps = 10000000000000\n", r"substeps must be in \[1, 2147483647\], got 10000000000000"),
    ("substeps = 1000000000\nduration = 1e-5\n", r"substeps = 1000000000 needs about .* MB of buffers.*fewer substeps"),
    ("duration = inf\n", r"s.toml: duration: must be finite, got inf"),
    ("duration = 1e-7\n", r"duration 1e-07 is shorter than one sample period h = 1e-05"),
])
def test_huge_substeps_and_bad_scenario_durations_are_one_line(tmp_path, capsys, extra, pattern):
    import re

    out = tmp_path / "o"
    assert main(["sil", str(scenario(tmp_path, extra)), "--out", str(out), "--no-plots"]) == 2
    assert re.search(pattern, one_line_error(capsys))
    assert not out.exists()


def test_a_run_that_would_not_fit_in_memory_is_refused_up_front(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(sil, "available_memory", lambda *a, **k: (200 << 20, "/sys/fs/cgroup/memory.max"))
    out = tmp_path / "o"
    assert main(["sil", "paper_case1", "--duration", "100", "--trace-every", "1", "--out", str(out),
                 "--no-plots"]) == 2
    err = one_line_error(capsys)
    assert "10,000,000 steps" in err and "/sys/fs/cgroup/memory.max" in err and "use --trace-every" in err
    assert not out.exists()


def test_full_disk_leaves_nothing_and_keeps_the_previous_outputs(tmp_path, capsys, monkeypatch):
    out = tmp_path / "o"
    out.mkdir()
    (out / "traces.npz").write_bytes(b"previous run")
    from tsgyro_rt._files import file_record

    record = {"files": {"traces.npz": file_record(out / "traces.npz")}}  # an earlier run: its files, size and sha256
    (out / "metrics.json").write_text(json.dumps(record))

    def full_disk(self, path):  # writes a part, then the disk is full
        path.write(b"PK\x03\x04partial")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(sil.SilRun, "save_npz", full_disk)
    assert main(["sil", "paper_case1", "--duration", "0.01", "--out", str(out), "--no-plots", "--save-inputs"]) == 2
    err = one_line_error(capsys)
    assert f"cannot write {out / 'traces.npz'}: No space left on device; nothing written" in err  # the file named
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "traces.npz"]
    assert (out / "traces.npz").read_bytes() == b"previous run"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]  # no staged folder left beside it


def test_a_plotting_failure_leaves_nothing(tmp_path, capsys, monkeypatch):
    import tsgyro_rt.plots as plots

    real = plots.write_figures

    def failing(run, out, **kw):
        real(run, out, **kw)  # every figure drawn, then the library fails
        raise RuntimeError("font cache is broken")

    monkeypatch.setattr(plots, "write_figures", failing)
    out = tmp_path / "new" / "o"
    assert main(["sil", "paper_case1", "--duration", "0.01", "--out", str(out), "--save-inputs"]) == 2
    assert "font cache is broken" in one_line_error(capsys)
    assert not (tmp_path / "new").exists()  # not even the folders it created


def test_outputs_appear_together_and_no_temporary_is_left(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["sil", "paper_case1", "--duration", "0.01", "--out", str(out), "--save-inputs"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(["traces.npz", "metrics.json", "inputs.csv", "states.png", "errors.png",
                            "errors_log.png", "disturbance.png", "control.png", "report.txt"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]  # the staged folder became o/
    assert (out / "report.txt").read_text() in capsys.readouterr().out  # report.txt is what sil printed
    assert json.loads((out / "metrics.json").read_text())["steps"] == 1000
    assert np.load(out / "traces.npz")["X"].shape == (1000, 4)


def test_long_run_traces_are_decimated_by_default(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["sil", "paper_case1", "--duration", "2.5", "--out", str(out), "--no-plots"]) == 0
    tr = np.load(out / "traces.npz")
    m = json.loads((out / "metrics.json").read_text())
    assert m["steps"] == 250_000 and int(tr["trace_every"]) == 2 and tr["X"].shape == (125_000, 4)
    assert np.array_equal(tr["t"], np.arange(0, 250_000, 2) * 1e-5)
    assert "traces keep every 2-th" in capsys.readouterr().out
    assert main(["sil", "paper_case1", "--duration", "0.05", "--trace-every", "10", "--out", str(out),
                 "--no-plots"]) == 0
    assert np.load(out / "traces.npz")["X"].shape == (500, 4)


def test_saved_inputs_are_every_step_even_in_chunks(tmp_path, monkeypatch):
    """inputs.csv is streamed chunk by chunk and replays the run exactly, with decimated traces too."""
    from tsgyro_rt.controller import Controller
    from tsgyro_rt.replay import read_inputs

    monkeypatch.setattr(sil, "CHUNK", 333)
    monkeypatch.setattr(sil, "DIST_ROWS", 8 * 333 + 1)
    out = tmp_path / "o"
    assert main(["sil", "paper_case1", "--duration", "0.02", "--out", str(out), "--no-plots", "--save-inputs",
                 "--trace-every", "3"]) == 0
    tr = np.load(out / "traces.npz")
    Y, R, V = read_inputs(out / "inputs.csv")
    assert len(Y) == 2000
    ctl = Controller.from_header(GAINS / "paper_case1.h")
    ctl.reset(tr["Xhat"][0])
    res = ctl.run(Y, R, V)
    assert np.array_equal(res.u[::3], tr["u"]) and np.array_equal(res.xhat[2::3], tr["Xhat"][1:])


def test_an_interrupted_run_leaves_nothing(tmp_path, capsys, monkeypatch):
    def interrupting(*a, **k):
        def cb(done, total):
            raise KeyboardInterrupt

        return cb

    monkeypatch.setattr(sil, "progress_printer", interrupting)
    out = tmp_path / "o"
    assert main(["sil", "paper_case1", "--duration", "0.5", "--out", str(out), "--save-inputs"]) == 130
    assert "interrupted" in capsys.readouterr().err
    assert not out.exists()


def test_staged_files_are_all_or_nothing_text_and_bytes(tmp_path):
    from tsgyro_rt.errors import InputError
    from tsgyro_rt.export import StagedFiles, write_files

    a, b = tmp_path / "new" / "a.txt", tmp_path / "new" / "sub" / "b.bin"
    write_files({a: "x\n", b: b"\x00\x01"})
    assert a.read_text() == "x\n" and b.read_bytes() == b"\x00\x01"
    (tmp_path / "dir").mkdir()
    with pytest.raises(InputError, match="is a folder"):
        write_files({tmp_path / "n2" / "c.txt": "c", tmp_path / "dir": b"d"})
    assert not (tmp_path / "n2").exists()
    with StagedFiles() as st:
        st.path(tmp_path / "deep" / "er" / "f.png").write_bytes(b"png")
        assert (tmp_path / "deep" / "er").is_dir() and not (tmp_path / "deep" / "er" / "f.png").exists()
    assert not (tmp_path / "deep").exists()  # no commit: temporaries and created folders removed
    with StagedFiles() as st:
        st.path(tmp_path / "g.txt").write_text("g")
        assert st.commit() == [tmp_path / "g.txt"]
    assert (tmp_path / "g.txt").read_text() == "g" and sorted(p.name for p in tmp_path.iterdir()) == [
        "dir", "g.txt", "new"]
