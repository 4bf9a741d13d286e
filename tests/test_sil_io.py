"""`sil`'s output folder (replaced as a whole, --force), strict metrics.json, named write errors, quiet figures."""

from __future__ import annotations

import errno
import json

import numpy as np
import pytest

from tsgyro_rt.cli import main

from conftest import GAINS

SHORT = ["--duration", "0.01"]


def scenario(tmp_path, x0: str = "[0.005, 0.015, 0.0, 0.0]", name: str = "s.toml"):
    f = tmp_path / name
    f.write_text(f'design = "{GAINS / "paper_case1.toml"}"\nheader = "{GAINS / "paper_case1.h"}"\nx0 = {x0}\n')
    return f


def one_line_error(capsys) -> str:
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tsgyro-rt: error: ") and "Traceback" not in cap.err, cap.err
    return lines[0]


def _reject_constant(name: str):
    raise ValueError(f"not strict JSON: {name}")


# ------------------------------------------------------------------------------------------
# item 1: a folder of an earlier run is replaced as a whole; any other folder needs --force
# ------------------------------------------------------------------------------------------

def test_a_no_plots_run_after_a_plotted_run_leaves_no_stale_figures(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["sil", "paper_case1", *SHORT, "--out", str(out)]) == 0
    assert (out / "states.png").is_file() and (out / "report.txt").is_file()
    first = (out / "metrics.json").read_text()
    assert main(["sil", "paper_case1", *SHORT, "--out", str(out), "--no-plots"]) == 0
    cap = capsys.readouterr()
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "report.txt", "traces.npz"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]  # neither the staged nor the earlier folder left
    assert (out / "report.txt").read_text() in cap.out and "earlier run" not in cap.err
    assert json.loads((out / "metrics.json").read_text())["steps"] == json.loads(first)["steps"]
    ino = out.stat().st_ino
    assert main(["sil", "paper_case1", *SHORT, "--out", str(out), "--no-plots"]) == 0
    assert out.stat().st_ino != ino  # a new folder in its place
    ino = out.stat().st_ino
    assert main(["sil", "paper_case1", *SHORT, "--out", str(out), "--no-plots", "--force"]) == 0
    assert out.stat().st_ino == ino  # --force writes into the folder itself


def test_a_folder_with_a_foreign_file_is_refused_and_accepted_with_force(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert main(["sil", "paper_case1", *SHORT, "--out", str(out), "--no-plots"]) == 2
    err = one_line_error(capsys)
    assert f"{out}: holds 'notes.txt', which is not a file of a run" in err and "--force" in err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]  # nothing written
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]
    assert main(["sil", "paper_case1", *SHORT, "--out", str(out), "--force"]) == 0
    assert (out / "notes.txt").read_text() == "mine" and (out / "states.png").is_file()
    # --force again without figures: the earlier run's figures go, the foreign file stays
    assert main(["sil", "paper_case1", *SHORT, "--out", str(out), "--force", "--no-plots"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "notes.txt", "report.txt", "traces.npz"]


def test_a_folder_without_metrics_json_is_not_an_earlier_run(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "traces.npz").write_bytes(b"someone's data")
    assert main(["sil", "paper_case1", *SHORT, "--out", str(out), "--no-plots"]) == 2
    assert "holds files but no metrics.json" in one_line_error(capsys)
    assert (out / "traces.npz").read_bytes() == b"someone's data"


def test_a_folder_holding_the_scenario_file_is_not_replaced(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["sil", "paper_case1", *SHORT, "--out", str(out), "--no-plots"]) == 0
    f = scenario(out, name="report.txt")  # a file of the earlier run, in all appearance, that is the input now
    import json

    from tsgyro_rt._files import file_record

    m = json.loads((out / "metrics.json").read_text())
    m["files"]["report.txt"] = file_record(f)  # recorded as the earlier run's (its size and sha256)
    (out / "metrics.json").write_text(json.dumps(m))
    assert main(["sil", str(f), *SHORT, "--out", str(out), "--no-plots"]) == 2
    assert "an input or the current folder" in one_line_error(capsys)
    assert f.is_file()


def test_help_and_docs_name_force():
    import subprocess
    import sys
    from pathlib import Path

    p = subprocess.run([sys.executable, "-m", "tsgyro_rt.cli", "sil", "--help"], capture_output=True, text=True)
    assert "--force" in p.stdout
    doc = (Path(__file__).resolve().parents[1] / "docs" / "cli.md").read_text(encoding="utf-8")
    assert "--force" in doc and "replaces DIR as a whole" in doc and "nonfinite" in doc


def test_make_demo_writes_report_txt_through_sil():
    from pathlib import Path

    mk = (Path(__file__).resolve().parents[1] / "Makefile").read_text(encoding="utf-8")
    demo = mk[mk.index("\ndemo:"):].split("\n\n")[0]
    assert "sil paper_case1 --out $(OUT)/sil/paper_case1" in demo and "report.txt" not in demo.split("sil ")[-1]


# ------------------------------------------------------------------------------------------
# item 2: metrics.json is strict JSON (a non-finite number is null, listed under "nonfinite")
# ------------------------------------------------------------------------------------------

def test_a_diverging_run_writes_strict_json_naming_the_non_finite_keys(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["sil", str(scenario(tmp_path, "[1e300, 1e300, 0.0, 0.0]")), *SHORT, "--out", str(out),
                 "--no-plots"]) == 0
    m = json.loads((out / "metrics.json").read_text(), parse_constant=_reject_constant)
    assert m["nonfinite"] and "true_error.max_abs[0]" in m["nonfinite"]
    assert m["true_error"]["max_abs"][0] is None


def test_json_text_nulls_every_non_finite_number():
    from tsgyro_rt.export import json_text

    doc = {"a": [1.0, float("inf"), {"b": float("nan")}], "c": -float("inf"), "d": 2}
    back = json.loads(json_text(doc), parse_constant=_reject_constant)
    assert back == {"a": [1.0, None, {"b": None}], "c": None, "d": 2, "nonfinite": ["a[1]", "a[2].b", "c"]}
    assert "nonfinite" not in json.loads(json_text({"a": 1.0}))


# ------------------------------------------------------------------------------------------
# item 3: a failed write names the file, and nothing is left half-written
# ------------------------------------------------------------------------------------------

def test_staged_writes_name_the_target_on_a_full_disk(tmp_path, monkeypatch):
    from tsgyro_rt.errors import InputError
    from tsgyro_rt.export import StagedFiles, write_files

    class FullDisk:
        def __init__(self, real):
            self.real = real

        def write(self, data):
            raise OSError(errno.ENOSPC, "No space left on device")

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.real.close()

    real_open = type(tmp_path).open

    def full_open(self, mode="r", *a, **kw):
        fh = real_open(self, mode, *a, **kw)
        staged = self.name.endswith(".part") or self.parent.name.endswith(".part")
        return FullDisk(fh) if "w" in mode and staged else fh

    monkeypatch.setattr(type(tmp_path), "open", full_open)
    target = tmp_path / "r.json"
    with pytest.raises(InputError, match=rf"cannot write {target}: No space left on device; nothing written"):
        write_files({target: "{}\n"})
    assert sorted(tmp_path.iterdir()) == []
    with pytest.raises(InputError, match=r"cannot write .*o/metrics.json: No space left"), \
            StagedFiles(replace=tmp_path / "o") as st:
        st.write_text(tmp_path / "o" / "metrics.json", "{}")
    assert sorted(tmp_path.iterdir()) == []


def test_a_failed_rename_names_the_target(tmp_path, monkeypatch):
    import os

    from tsgyro_rt.errors import InputError
    from tsgyro_rt.export import StagedFiles

    def eacces(src, dst):
        raise PermissionError(errno.EACCES, "Permission denied", str(src), None, str(dst))

    with StagedFiles() as st:
        st.write_text(tmp_path / "a.txt", "a")
        monkeypatch.setattr(os, "replace", eacces)
        with pytest.raises(InputError, match=rf"cannot write {tmp_path / 'a.txt'}: Permission denied"):
            st.commit()
    assert sorted(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------------------
# item 7: the figures of a run of zeros, NaN or a diverging run write nothing to stderr
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("x0", ["[1e300, 1e300, 0.0, 0.0]", "[1e150, 1e150, 0.0, 0.0]"])
def test_figures_of_a_diverging_run_are_quiet(tmp_path, capsys, x0):
    out = tmp_path / "o"
    assert main(["sil", str(scenario(tmp_path, x0)), *SHORT, "--out", str(out)]) == 0
    assert capsys.readouterr().err == ""
    assert (out / "errors_log.png").stat().st_size > 0


@pytest.mark.parametrize("value", [0.0, np.nan, np.inf, 1e308])
def test_figures_of_constant_zero_nan_or_huge_traces_raise_no_warning(tmp_path, value):
    import warnings

    from tsgyro_rt import sil
    from tsgyro_rt.plots import write_figures
    from tsgyro_rt.scenario import load_scenario

    run = sil.run(load_scenario("paper_case1"), duration=0.005)
    for k in ("X", "Xhat", "Xr", "u", "d", "lhat"):
        getattr(run, k)[:] = value
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        files = write_figures(run, tmp_path)
    assert len(files) == 5 and all(f.stat().st_size > 0 for f in files)


# ------------------------------------------------------------------------------------------
# the same classes: an input read more than once, a resource sized by the user
# ------------------------------------------------------------------------------------------

def test_a_header_edited_while_the_controller_is_built_is_refused(tmp_path, monkeypatch):
    """The controller, h and the notes come from one version of each input file, or the run is refused."""
    import shutil

    from tsgyro_rt import sil
    from tsgyro_rt.errors import TsgError
    from tsgyro_rt.scenario import load_scenario

    header = tmp_path / "paper_case1.h"
    shutil.copy(GAINS / "paper_case1.h", header)
    f = tmp_path / "s.toml"
    f.write_text(f'design = "{GAINS / "paper_case1.toml"}"\nheader = "{header}"\n')
    sc = load_scenario(str(f))
    real = sil.build_controller

    def editing(sc_, designs=None):
        out = real(sc_, designs)
        header.write_text(header.read_text().replace("TSG_R(1e-05)", "TSG_R(2e-05)"))  # another h, mid-setup
        return out

    monkeypatch.setattr(sil, "build_controller", editing)
    with pytest.raises(TsgError, match=rf"{header}: changed while the run was being set up"):
        sil.prepare(sc, duration=0.001)


def test_outputs_larger_than_the_free_disk_are_refused_before_the_run(tmp_path, capsys, monkeypatch):
    import shutil
    from collections import namedtuple

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(1 << 30, (1 << 30) - (3 << 20), 3 << 20))
    out = tmp_path / "o"
    assert main(["sil", "paper_case1", "--duration", "0.2", "--out", str(out), "--save-inputs"]) == 2
    err = one_line_error(capsys)
    assert f"{out}: the outputs (traces.npz, inputs.csv) need about" in err and "MB free" in err
    assert not out.exists()


def test_campaign_only_replaces_its_run_folder_as_a_whole(tmp_path, capsys):
    pytest.importorskip("pyarrow")
    f = tmp_path / "c.toml"
    f.write_text('name = "c"\nscenario = "paper_case1"\nruns = 2\nduration = 0.003\n\n[vary]\n'
                 '"x0" = { uniform = [-0.01, 0.01] }\n')
    out = tmp_path / "out"
    assert main(["campaign", str(f), "--out", str(out), "--only", "1"]) == 0
    assert (out / "run1" / "states.png").is_file()
    assert main(["campaign", str(f), "--out", str(out), "--only", "1", "--no-plots"]) == 0
    assert sorted(p.name for p in (out / "run1").iterdir()) == ["metrics.json", "scenario.toml", "traces.npz"]
    (out / "run1" / "mine.txt").write_text("x")
    assert main(["campaign", str(f), "--out", str(out), "--only", "1", "--no-plots"]) == 2
    err = one_line_error(capsys)
    assert "holds 'mine.txt', which is not a file of a run; give an empty or new folder" in err
    assert "--force" not in err


def test_a_header_whose_sample_period_and_h_differ_is_refused(tmp_path, capsys):
    h = tmp_path / "h2.h"
    h.write_text((GAINS / "paper_case1.h").read_text().replace(
        "#define TSG_PAPER_CASE1_SAMPLE_PERIOD TSG_R(1e-05)", "#define TSG_PAPER_CASE1_SAMPLE_PERIOD TSG_R(2e-05)"))
    f = tmp_path / "s.toml"
    f.write_text(f'design = "{GAINS / "paper_case1.toml"}"\nheader = "{h}"\n')
    assert main(["sil", str(f), *SHORT, "--out", str(tmp_path / "o"), "--no-plots"]) == 2
    err = one_line_error(capsys)
    assert f"{h}: TSG_PAPER_CASE1_SAMPLE_PERIOD is 2e-05 but TSG_PAPER_CASE1_PARAMS_INIT sets .h = 1e-05" in err
    assert not (tmp_path / "o").exists()


def test_the_estimation_error_says_how_many_rows_it_covers(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["sil", str(scenario(tmp_path, "[1e300, 1e300, 0.0, 0.0]")), "--duration", "0.002", "--out",
                 str(out), "--no-plots"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["steps"] == 200 and m["estimation_error"]["rows"] == 1
    line = next(x for x in (out / "report.txt").read_text().splitlines() if x.startswith("estimation error"))
    assert line.endswith("(over the 1 of 200 steps where X - Xhat is a number; the NaN rows are left out)")
    assert main(["sil", "paper_case1", *SHORT, "--out", str(tmp_path / "p"), "--no-plots"]) == 0
    assert "NaN rows" not in (tmp_path / "p" / "report.txt").read_text()
