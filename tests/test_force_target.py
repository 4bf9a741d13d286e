"""Cost of the specialized float force step: the emulated Cortex-M4F and host instruction counts."""

from __future__ import annotations

import subprocess

import pytest

from conftest import CSRC, GAINS
from test_target import _need_cross

HEADER = GAINS / "force_case1.h"
STEP = GAINS / "force_case1_step.c"
STEPS = 1000


@pytest.fixture(scope="module")
def spec(tmp_path_factory):
    from tsgyro_rt.target import cross_build, emulate, header_trace

    _need_cross()
    trace = header_trace(STEPS, HEADER)
    build = cross_build(HEADER, tmp_path_factory.mktemp("m4f-force"), step=STEP)
    return build, emulate(build.elf, *trace), trace


def test_force_specialized_step_on_the_m4f(spec):
    from tsgyro_rt.target import compare_host, summarize

    build, emu, (Y, R, V, x0) = spec
    cmp = compare_host(emu, HEADER, Y, R, V, x0, tolerance_ulp=0)
    assert cmp.identical_steps == STEPS and cmp.ok(), cmp.text()
    rep = summarize(build, emu, None, 168.0, 1e5, 1e-5, 1.0)
    assert rep["cycles_max_p3"] <= 840, rep["cycles_max_p3"]  # measured 525 (paper step: 831)
    assert build.data_bytes == 0 and build.bss_bytes == 0


def test_force_specialized_step_costs_no_more_host_instructions_than_the_paper_step():
    from tsgyro_rt.bench import case1_trace, instructions_per_step
    from tsgyro_rt.controller import Controller
    from tsgyro_rt.design import load_design

    counts = {}
    for stem in ("force_case1", "paper_case1"):
        params = Controller.from_header(GAINS / f"{stem}.h").params
        trace = case1_trace(params, load_design(GAINS / f"{stem}.toml"), 300)
        counts[stem] = instructions_per_step(GAINS / f"{stem}.h", trace, "float", step=GAINS / f"{stem}_step.c")
    assert counts["force_case1"] <= counts["paper_case1"], counts


def test_make_cortex_m4f_builds_the_force_step(tmp_path):
    _need_cross()
    p = subprocess.run(["make", "-C", str(CSRC), "PLATFORM=cortex-m4f", f"BUILD={tmp_path}", f"STEP={STEP}"],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "force_case1_step.c" in p.stdout and "warning" not in (p.stdout + p.stderr).lower()


def test_bench_target_cli_of_the_force_step(tmp_path, capsys):
    import json

    from tsgyro_rt.cli import main

    _need_cross()
    out = tmp_path / "t.json"
    assert main(["bench", "--target", "cortex-m4f", "--header", str(HEADER), "--specialized", "--json",
                 str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep["step"] == "force_case1_step.c" and rep["host_comparison"]["ok"] and rep["fits_2x_headroom"]
    assert "bit-identical" in capsys.readouterr().out
