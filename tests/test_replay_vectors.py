"""`tsgyro-rt replay` and `tsgyro-rt vectors` + the C replay program."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from tsgyro_rt.cli import main
from tsgyro_rt.export import read_header
from tsgyro_rt.reference import STATUS_ERR_INPUT, ReferenceController
from tsgyro_rt.replay import OUTPUT_COLUMNS, write_inputs
from tsgyro_rt.vectors import build_command

from conftest import CSRC, GAINS

X0 = np.array([0.005, 0.015, 0.0, 0.0])


def read_out(path):
    lines = path.read_text().splitlines()
    assert lines[0] == ",".join(OUTPUT_COLUMNS)
    rows = [ln.split(",") for ln in lines[1:]]
    return np.array([[float(c) for c in r[:-1]] for r in rows]), np.array([int(r[-1]) for r in rows])


@pytest.mark.parametrize("source", ["design", "header"])
def test_replay_matches_the_reference_to_the_bit(tmp_path, case1_params, case1_trace, source):
    Y, R, V = (a[:400].copy() for a in case1_trace)
    Y[200, 0] = np.nan  # a fault row: error status, u = 0, state held
    inp = tmp_path / "in.csv"
    write_inputs(inp, Y, R, V)
    out = tmp_path / "out.csv"
    arg = ["--design", str(GAINS / "paper_case1.toml")] if source == "design" else ["--header", str(GAINS / "paper_case1.h")]
    assert main(["replay", *arg, "--inputs", str(inp), "--out", str(out), "--xhat0", "0.005,0.015,0,0"]) == 0
    vals, status = read_out(out)
    # the header's own constants (another machine's solver may give the synthesis other last digits)
    params = case1_params if source == "design" else read_header(GAINS / "paper_case1.h").params
    ref = ReferenceController(params)
    ref.reset(X0)
    want = ref.run(Y, R, V)
    assert np.array_equal(vals[:, 0:4], want["u"])
    assert np.array_equal(vals[:, 4:8], want["xhat"])
    assert np.array_equal(vals[:, 8:10], want["lhat"])
    assert np.array_equal(status, want["status"])
    assert status[200] == STATUS_ERR_INPUT and np.all(vals[200, :4] == 0)
    assert np.array_equal(vals[200, 4:], vals[199, 4:])


@pytest.mark.parametrize("content,pattern", [
    ("y1,y2,r1,r2,r3,r4,v1,v2,v3,v4\n1,2,3,4,5,6,7,8,9,10\n1,2,3\n", r"line 3: expected 10 columns"),
    ("1,2,3,4,5,6,7,8,9,10\n1,2,3,4,abc,6,7,8,9,10\n", r"line 2, column 5 \(r3\): not a number: 'abc'"),
    ("y1,y2,r1,r2,r3,r4,v1,v2,v3,v4\n", r"no data rows"),
])
def test_malformed_csv_names_line_and_column_and_writes_nothing(tmp_path, content, pattern):
    inp = tmp_path / "in.csv"
    inp.write_text(content)
    out = tmp_path / "out.csv"
    p = subprocess.run([sys.executable, "-m", "tsgyro_rt.cli", "replay", "--header", str(GAINS / "paper_case1.h"),
                        "--inputs", str(inp), "--out", str(out)], capture_output=True, text=True)
    assert p.returncode == 2
    assert re.search(pattern, p.stderr) and str(inp) in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_bad_xhat0_is_a_clear_error(tmp_path, capsys):
    inp = tmp_path / "in.csv"
    inp.write_text("1,2,3,4,5,6,7,8,9,10\n")
    assert main(["replay", "--header", str(GAINS / "paper_case1.h"), "--inputs", str(inp),
                 "--out", str(tmp_path / "o.csv"), "--xhat0", "1,2,3"]) == 2
    assert "--xhat0" in capsys.readouterr().err


@pytest.fixture(scope="module")
def vector_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("vectors")
    assert main(["vectors", "--design", str(GAINS / "paper_case1.toml"), "--out", str(out), "--steps", "600"]) == 0
    return out


def _build_and_run(vector_dir, exe, cc="gcc", extra=()):
    subprocess.run(build_command(vector_dir, CSRC, exe, cc=cc, extra=tuple(extra)), check=True,
                   capture_output=True, text=True)
    return subprocess.run([str(exe)], capture_output=True, text=True)


@pytest.mark.parametrize("cc", ["gcc", "clang"])
@pytest.mark.parametrize("precision", ["double", "float"])
def test_golden_vectors_pass_in_c(vector_dir, tmp_path, cc, precision):
    if shutil.which(cc) is None:
        pytest.fail(f"{cc} missing; `make test` installs it")
    extra = ["-DTSG_USE_FLOAT"] if precision == "float" else []
    p = _build_and_run(vector_dir, tmp_path / "replay", cc, extra)
    assert p.returncode == 0, p.stdout
    assert p.stdout.strip().splitlines()[-1] == "600 passed, 0 failed"


def test_golden_vectors_pass_under_sanitizers(vector_dir, tmp_path):
    flags = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-g"]
    p = _build_and_run(vector_dir, tmp_path / "replay_san", "gcc", flags)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "600 passed, 0 failed" in p.stdout and "runtime error" not in p.stderr


def test_replay_program_detects_a_wrong_expected_value(vector_dir, tmp_path):
    """Tamper with one expected u: the program must report exactly one failure."""
    bad = tmp_path / "bad"
    bad.mkdir()
    for f in vector_dir.iterdir():
        shutil.copy(f, bad / f.name)
    src = (bad / "tsg_vectors.c").read_text().splitlines()
    idx = next(i for i, ln in enumerate(src) if ln.startswith("  {"))
    fields = src[idx].split("}, {")
    fields[5] = "TSG_R(12345.0), " + fields[5].split(", ", 1)[1]  # first entry of expected u
    src[idx] = "}, {".join(fields)
    (bad / "tsg_vectors.c").write_text("\n".join(src) + "\n")
    p = _build_and_run(bad, tmp_path / "replay_bad")
    assert p.returncode == 1
    assert p.stdout.strip().splitlines()[-1] == "599 passed, 1 failed"


def test_compare_command_prints_the_figures(capsys):
    assert main(["compare", "--design", str(GAINS / "paper_case1.toml"), "--random-steps", "400",
                 "--trace-steps", "200"]) == 0
    out = capsys.readouterr().out
    assert "max rel diff 0 " in out and "bit-identical     400" in out
    m = re.search(r"u ([0-9.e+-]+)\s+xhat ([0-9.e+-]+)", out)
    assert m and 0 < float(m.group(1)) < 1e-4
