"""replay, vectors, compare and bench of a force design (two inputs)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np

from conftest import CSRC, GAINS
from tsgyro_rt.cli import main


def test_replay_writes_the_two_forces(tmp_path):
    from tsgyro_rt.controller import Controller
    from tsgyro_rt.design import load_design
    from tsgyro_rt.model import coefficients
    from tsgyro_rt.reference import ReferenceController
    from tsgyro_rt.replay import write_inputs
    from tsgyro_rt.scenario import CASE1_X0, reference_closed_loop

    p = Controller.from_header(GAINS / "force_case1.h").params
    Y, R, V = reference_closed_loop(p, coefficients(load_design(GAINS / "force_case1.toml").plant), 40)
    write_inputs(tmp_path / "in.csv", Y, R, V)
    out = tmp_path / "out.csv"
    assert main(["replay", "--header", str(GAINS / "force_case1.h"), "--inputs", str(tmp_path / "in.csv"),
                 "--out", str(out), "--xhat0", "0.005,0.015,0,0"]) == 0
    lines = out.read_text().splitlines()
    assert lines[0] == "u1,u2,xhat1,xhat2,xhat3,xhat4,lhat1,lhat2,status"
    got = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
    ref = ReferenceController(p)
    ref.reset(CASE1_X0)
    want = ref.run(Y, R, V)
    assert np.array_equal(got[:, :2], want["u"]) and np.array_equal(got[:, 2:6], want["xhat"])
    paper = tmp_path / "paper.csv"
    assert main(["replay", "--header", str(GAINS / "paper_case1.h"), "--inputs", str(tmp_path / "in.csv"),
                 "--out", str(paper)]) == 0
    assert paper.read_text().splitlines()[0].startswith("u1,u2,u3,u4,xhat1")


def test_vectors_of_a_force_design_pass_on_the_host(tmp_path):
    from tsgyro_rt.vectors import build_command

    out = tmp_path / "vec"
    assert main(["vectors", "--design", str(GAINS / "force_case1.toml"), "--out", str(out), "--steps", "300"]) == 0
    for extra in ((), ("-DTSG_USE_FLOAT",)):
        exe = tmp_path / "rep"
        subprocess.run(build_command(out, CSRC, exe, extra=extra), check=True)
        p = subprocess.run([str(exe)], capture_output=True, text=True)
        assert p.returncode == 0 and "300 passed, 0 failed" in p.stdout, p.stdout


def test_compare_and_bench_of_a_force_design(tmp_path, capsys):
    assert main(["compare", "--design", str(GAINS / "force_case1.toml"), "--random-steps", "2000",
                 "--trace-steps", "300"]) == 0
    out = capsys.readouterr().out
    assert "force_case1" in out and "2000 steps  bit-identical    2000" in out
    j = tmp_path / "b.json"
    assert main(["bench", "--header", str(GAINS / "force_case1.h"), "--specialized", "--steps", "2000",
                 "--trace-steps", "300", "--json", str(j)]) == 0
    assert json.loads(j.read_text())["step"] == "force_case1_step.c"
    assert Path(j).stat().st_size > 0
