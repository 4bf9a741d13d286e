"""`tsgyro-rt synth` as a user runs it: report, files, one-line errors, nothing half-written."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tsgyro_rt.cli import main

from conftest import GAINS

BASE = (GAINS / "paper_case1.toml").read_text()


def test_synth_writes_header_and_json_and_prints_the_report(tmp_path, capsys):
    h, j = tmp_path / "o" / "x.h", tmp_path / "o" / "x.json"
    assert main(["synth", str(GAINS / "paper_case1.toml"), "--header", str(h), "--json", str(j)]) == 0
    out = capsys.readouterr().out
    for word in ("CLARABEL", "certificate", "margin", "eigenvalues", "T_max", "|L| entries"):
        assert word in out
    assert "#define TSG_PAPER_CASE1_PARAMS_INIT" in h.read_text()
    assert json.loads(j.read_text())["name"] == "paper_case1"


@pytest.mark.parametrize("old,new,key", [
    ('method = "lmi"', 'method = "magic"', "[observer].method"),
    ("[dob]\nT = 1e-5", "[dob]\nT = -1.0", "[dob].T"),
    ("regions = [[10, 50], [10, 30], [5, 20], [2, 30]]", "regions = [[10, 11], [40, 41], [5, 20], [2, 30]]",
     "LMI infeasible"),
])
def test_bad_design_exits_2_with_one_line_and_writes_nothing(tmp_path, old, new, key):
    bad = tmp_path / "bad.toml"
    bad.write_text(BASE.replace(old, new))
    h, j = tmp_path / "x.h", tmp_path / "x.json"
    p = subprocess.run([sys.executable, "-m", "tsgyro_rt.cli", "synth", str(bad), "--header", str(h), "--json", str(j)],
                       capture_output=True, text=True)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tsgyro-rt: error: ")
    assert str(bad) in lines[0] and key in lines[0]
    assert not h.exists() and not j.exists()
    assert list(tmp_path.iterdir()) == [bad]


def test_help_explains_the_commands():
    p = subprocess.run([sys.executable, "-m", "tsgyro_rt.cli", "--help"], capture_output=True, text=True)
    assert p.returncode == 0 and "synth" in p.stdout and "data flow" in p.stdout


@pytest.mark.parametrize("argv", [
    ["synth", str(GAINS / "paper_case1.toml"), "--header", "{tmp}/new/ok.h", "--json", "{tmp}"],
    ["replay", "--design", str(GAINS / "paper_case1.toml"), "--inputs", "{tmp}/in.csv", "--out", "{tmp}"],
    ["sil", "paper_case1", "--duration", "0.01", "--out", "{tmp}/afile"],
    ["vectors", "--design", str(GAINS / "paper_case1.toml"), "--out", "{tmp}/afile"],
    ["bench", "--steps", "10", "--json", "{tmp}"],
    ["compare", "--trace-steps", "0"],
    ["compare", "--random-steps", "-2"],
    ["sil", "paper_case1", "--duration", "inf"],
])
def test_unwritable_outputs_and_bad_numbers_are_one_line_errors(tmp_path, argv):
    (tmp_path / "afile").write_text("x")
    (tmp_path / "in.csv").write_text("1,2,3,4,5,6,7,8,9,10\n")
    before = sorted(p.name for p in tmp_path.rglob("*"))
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    p = subprocess.run([sys.executable, "-m", "tsgyro_rt.cli", *argv], capture_output=True, text=True)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tsgyro-rt: error: "), p.stderr
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # nothing written, not even ok.h
