"""Force-mode design files (DESIGN.md section 6.2): parsing, errors, step constants, header and report."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from conftest import GAINS
from tsgyro_rt.design import parse_design
from tsgyro_rt.errors import DesignError
from tsgyro_rt.params import ACTUATION_FORCE, ACTUATION_PAPER, step_params

PAPER = (GAINS / "paper_case1.toml").read_text()
SMC_PAPER = """[smc]
eta = [10, 3, 20, 30]
chi = [5, 2, 15, 20]
p = [3, 4, 3, 7]
q = [4, 5, 4, 8]
m = [7, 7, 5, 3]
n = [4, 5, 4, 2]
"""
SMC_FORCE = """[smc]
actuation = "force"
lambda = [50, 50]
eta = [20, 30]
chi = [15, 20]
p = [3, 7]
q = [4, 8]
m = [5, 3]
n = [4, 2]
"""
assert SMC_PAPER in PAPER
FORCE = PAPER.replace(SMC_PAPER, SMC_FORCE).replace('name = "paper_case1"', 'name = "force_test"')


def fedit(old: str, new: str) -> str:
    assert old in FORCE, old
    return FORCE.replace(old, new, 1)


def test_force_design_loads_and_gives_two_axis_constants():
    d = parse_design(FORCE, "force_test.toml")
    assert d.smc.actuation == "force" and d.smc.lam.tolist() == [50.0, 50.0]
    assert d.smc.alpha.tolist() == [0.75, 0.875] and d.smc.beta.tolist() == [1.25, 1.5]
    sp = step_params(d, np.zeros((4, 4, 2)), np.zeros((4, 4, 4)))
    assert sp.actuation == ACTUATION_FORCE and sp.lam.tolist() == [50.0, 50.0]
    assert sp.eta.tolist() == [20.0, 30.0, 0.0, 0.0] and sp.alpha.tolist() == [0.75, 0.875, 0.0, 0.0]
    assert sp.u_max.tolist() == [0.0] * 4
    paper = parse_design(PAPER, "paper_case1.toml")
    assert paper.smc.actuation == "paper" and paper.smc.lam is None
    assert step_params(paper, np.zeros((4, 4, 2)), np.zeros((4, 4, 4))).actuation == ACTUATION_PAPER


BAD = [
    (fedit("eta = [20, 30]", "eta = [20, 30, 1]"), r"\[smc\]\.eta: wrong shape: expected a list of 2"),
    (fedit("n = [4, 2]", "n = [4, 2]\nu_max = [1, 2, 3, 4]"), r"\[smc\]\.u_max: wrong shape: expected a list of 2"),
    (fedit("lambda = [50, 50]\n", ""), r"\[smc\]\.lambda: actuation = \"force\" needs lambda"),
    (fedit("lambda = [50, 50]", "lambda = [50, 0]"), r"\[smc\]\.lambda\[1\]: must be finite and > 0"),
    (fedit("lambda = [50, 50]", "lambda = [50]"), r"\[smc\]\.lambda: wrong shape"),
    (fedit("lambda = [50, 50]", "lambda = [50, inf]"), r"\[smc\]\.lambda\[1\]: must be finite"),
    (fedit('actuation = "force"', 'actuation = "electrostatic"'), r"\[smc\]\.actuation: unknown value"),
    (fedit("p = [3, 7]", "p = [5, 7]"), r"\[smc\]\.p\[0\], \[smc\]\.q\[0\]: alpha = p/q must be in \(0, 1\)"),
    (PAPER.replace("n = [4, 5, 4, 2]", "n = [4, 5, 4, 2]\nlambda = [50, 50]"),
     r"\[smc\]\.lambda: lambda belongs to actuation = \"force\""),
    (PAPER.replace("eta = [10, 3, 20, 30]", "eta = [20, 30]"), r"\[smc\]\.eta: wrong shape: expected a list of 4"),
]


@pytest.mark.parametrize("text,msg", BAD)
def test_force_design_errors_name_the_key(text, msg):
    with pytest.raises(DesignError, match=msg):
        parse_design(text, "force_test.toml")


@pytest.fixture(scope="module")
def force_synth():
    from tsgyro_rt.synth import synthesize

    return synthesize(parse_design(FORCE, "force_test.toml"))


def test_force_synthesis_report_header_and_reader(force_synth, tmp_path):
    from tsgyro_rt.controller import Controller
    from tsgyro_rt.export import header_text, read_header, report_dict
    from tsgyro_rt.params import from_synthesis

    rep = report_dict(force_synth)
    assert rep["actuation"] == "force" and rep["lambda"] == [50.0, 50.0]
    assert len(rep["t_max"]) == 2 and rep["float_build_ok"]
    json.dumps(rep)
    hdr = tmp_path / "force_test.h"
    hdr.write_text(header_text(force_synth))
    text = hdr.read_text()
    assert "#define TSG_FORCE_TEST_NU 2" in text and "#define TSG_FORCE_TEST_ACTUATION TSG_ACTUATION_FORCE" in text
    assert ".actuation = TSG_ACTUATION_FORCE," in text and re.search(r"\.lam = \{TSG_R\(50\.0\), TSG_R\(50\.0\)\}", text)
    sp = from_synthesis(force_synth)
    info = read_header(hdr)
    assert info.params.actuation == ACTUATION_FORCE and np.array_equal(info.params.lam, sp.lam)
    compiled = Controller.from_header(hdr)
    assert compiled.nu == 2 and compiled.params.actuation == ACTUATION_FORCE
    assert np.array_equal(compiled.params.lam, sp.lam) and np.array_equal(compiled.params.eta, sp.eta)
    bad = tmp_path / "bad.h"
    bad.write_text(text.replace(".actuation = TSG_ACTUATION_FORCE", ".actuation = 7u"))
    from tsgyro_rt.errors import InputError

    with pytest.raises(InputError, match=r"\.actuation: expected one of"):
        read_header(bad)


def test_paper_header_names_its_mode(case1):
    from tsgyro_rt.export import header_text

    text = header_text(case1)
    assert "#define TSG_PAPER_CASE1_NU 4" in text
    assert "#define TSG_PAPER_CASE1_ACTUATION TSG_ACTUATION_PAPER" in text
    assert ".actuation" not in text and ".lam" not in text  # the zero of the fields: paper mode


def test_synth_of_a_bad_force_design_is_exit_2_and_writes_nothing(tmp_path, capsys):
    from tsgyro_rt.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text(fedit("lambda = [50, 50]\n", ""))
    h = tmp_path / "bad.h"
    assert main(["synth", str(bad), "--header", str(h), "--json", str(tmp_path / "bad.json")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tsgyro-rt: error: ") and "[smc].lambda" in err and err.count("\n") == 1
    assert not h.exists() and not (tmp_path / "bad.json").exists()
