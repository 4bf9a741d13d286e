"""Numeric extremes of design files through `tsgyro-rt synth`: one error line, exit 2, nothing printed or written.

Each key of these designs is a valid number on its own; a derived number (a coefficient, a
square, a product, the balanced LMI data) is not finite or beyond what the solvers resolve.
Before the checks they ended in OverflowError, ZeroDivisionError, LinAlgError or SCS's
"ScsWork allocation error!" tracebacks, with solver chatter on stdout.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from tsgyro_rt.cli import main

from conftest import GAINS

BASE = (GAINS / "paper_case1.toml").read_text()
REGIONS = "regions = [[10, 50], [10, 30], [5, 20], [2, 30]]"

#: (id, edits, what the one error line must contain)
EXTREMES = [
    ("tiny mass", [("m = 0.57e-8", "m = 1e-300")], "[plant], [fuzzy]: after state balancing the rule matrices"),
    ("huge mass and w0", [("m = 0.57e-8", "m = 1e300"), ("w0 = 1.0e3", "w0 = 1e5")], "[plant].m, [plant].w0"),
    ("huge stiffness", [("kxx = 80.98", "kxx = 1e300")], "after state balancing the rule matrices"),
    ("huge cubic stiffness", [("kx3 = 3.56e6", "kx3 = 1e300")], "after state balancing"),
    ("huge damping", [("dxx = 0.429e-6", "dxx = 1e300")], "after state balancing"),
    ("huge w0", [("w0 = 1.0e3", "w0 = 1e200")], "[plant].m, [plant].w0: m w0^2 overflows"),
    ("tiny w0", [("w0 = 1.0e3", "w0 = 1e-200")], "[plant].m, [plant].w0: m w0^2 underflows to 0"),
    ("huge q0", [("q0 = 1.0e-5", "q0 = 1e200")], "derived coefficient e1"),
    ("huge omega_z", [("omega_z = 5.0", "omega_z = 1e300")], "derived coefficient c1"),
    ("tiny xmax", [("xmax = 10.0", "xmax = 1e-200")], "[fuzzy].xmax: 1e-200 squared underflows to 0"),
    ("huge xmax", [("xmax = 10.0", "xmax = 1e200")], "[fuzzy].xmax: 1e+200 squared overflows"),
    ("large xmax", [("xmax = 10.0", "xmax = 1e100")], "after state balancing"),
    ("region near 1e300", [(REGIONS, "regions = [[1e299, 1e300], [10, 30], [5, 20], [2, 30]]")],
     "[observer].regions[0]: b = 1e+300 is beyond"),
    ("unbounded strips", [(REGIONS, "regions = [[10, 1e300], [10, 1e300], [5, 1e300], [2, 1e300]]")],
     "[observer].regions[0]"),
    ("huge disk", [(REGIONS, REGIONS + "\nmax_radius = 1e300")], "[observer].max_radius"),
    ("huge DOB gain", [("delta = 100.0", "delta = 1e200"), ("eps = 1000.0", "eps = 1e200")],
     "[dob].delta, [dob].eps: delta eps overflows"),
    ("tiny T", [("T = 1e-5", "T = 1e-305")], "[dob].delta, [dob].eps, [dob].T: delta eps / T overflows"),
    ("huge eps", [("eps = 1000.0", "eps = 1e300")], "[timing].h = 1e-05: the sampled estimation error"),
    ("huge h", [("h = 1e-5", "h = 1e300")], "[timing].h = 1e+300: the sampled estimation error"),
    ("h = 2e-3", [("h = 1e-5", "h = 2e-3")], "[timing].h = 0.002: the sampled estimation error"),
]


def _design(tmp_path, edits):
    text = BASE
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    return bad


@pytest.mark.parametrize("edits,key", [e[1:] for e in EXTREMES], ids=[e[0] for e in EXTREMES])
def test_numeric_extreme_is_one_error_line(tmp_path, capfd, edits, key):
    bad = _design(tmp_path, edits)
    h, j, st = tmp_path / "x.h", tmp_path / "x.json", tmp_path / "x_step.c"
    rc = main(["synth", str(bad), "--header", str(h), "--json", str(j), "--step", str(st)])
    out, err = capfd.readouterr()  # file descriptors: C-level solver output would show here
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tsgyro-rt: error: "), err
    assert str(bad) in lines[0] and key in lines[0], lines[0]
    assert out == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


@pytest.mark.parametrize("edits,key", [EXTREMES[0][1:], EXTREMES[-1][1:]], ids=[EXTREMES[0][0], EXTREMES[-1][0]])
def test_numeric_extreme_through_the_console_script(tmp_path, edits, key):
    bad = _design(tmp_path, edits)
    p = subprocess.run([sys.executable, "-m", "tsgyro_rt.cli", "synth", str(bad), "--json", str(tmp_path / "x.json")],
                       capture_output=True, text=True)
    assert p.returncode == 2 and p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tsgyro-rt: error: ") and key in lines[0], p.stderr
    assert sorted(x.name for x in tmp_path.iterdir()) == ["bad.toml"]


@pytest.mark.parametrize("exc", [ValueError("ScsWork allocation error!"), ArithmeticError("overflow"),
                                 MemoryError(), "SolverError"])
def test_solver_exceptions_and_chatter_are_one_synthesis_error(tmp_path, capfd, monkeypatch, exc):
    """A solver that prints on fd 1 and 2 (as SCS's C code does) and raises: one SynthesisError line, quiet."""
    import os

    import cvxpy as cp

    def broken(self, *args, **kwargs):
        os.write(1, b"KKT matrix has < n positive eigenvalues. P not PSD.\n")
        os.write(2, b"ERROR: init_lin_sys_work failure\n")
        print("python-level chatter")
        raise cp.error.SolverError("solver failed") if exc == "SolverError" else exc

    monkeypatch.setattr(cp.Problem, "solve", broken)
    rc = main(["synth", str(GAINS / "paper_case1.toml"), "--json", str(tmp_path / "x.json")])
    out, err = capfd.readouterr()
    assert rc == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "no solver reached an optimal status (tried CLARABEL, SCS; last status: solver error" \
        in lines[0], err
    assert not (tmp_path / "x.json").exists()
