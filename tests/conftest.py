"""Shared fixtures: paths, the paper designs (synthesized once per session)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
GAINS = ROOT / "gains"
CSRC = ROOT / "csrc"


def make_gains_command(stem: str) -> str:
    """The regenerate line `make gains` writes into the banners of gains/<stem>.*."""
    from tsgyro_rt.export import synth_command

    return synth_command(f"gains/{stem}.toml", header=f"gains/{stem}.h", json=f"gains/{stem}.json",
                         step=f"gains/{stem}_step.c")


@pytest.fixture(scope="session", autouse=True)
def _build_cache(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Run-time C builds go to a fresh cache for the session (hermetic tests)."""
    os.environ["TSGYRO_RT_CACHE"] = str(tmp_path_factory.mktemp("tsg-cache"))


@pytest.fixture(scope="session")
def case1():
    """Synthesis result of gains/paper_case1.toml."""
    from tsgyro_rt.design import load_design
    from tsgyro_rt.synth import synthesize

    return synthesize(load_design(GAINS / "paper_case1.toml"))


@pytest.fixture(scope="session")
def printed():
    """Verification result of the paper's printed gains (gains/paper_printed.toml)."""
    from tsgyro_rt.design import load_design
    from tsgyro_rt.synth import synthesize

    return synthesize(load_design(GAINS / "paper_printed.toml"))


@pytest.fixture(scope="session")
def case1_params(case1):
    """Step constants of paper case 1."""
    from tsgyro_rt.params import from_synthesis

    return from_synthesis(case1)



@pytest.fixture(scope="session")
def case1_trace(case1_params):
    """2,000 steps of closed-loop inputs of paper case 1 (numpy reference + RK4 plant)."""
    from tsgyro_rt.design import load_design
    from tsgyro_rt.model import coefficients
    from tsgyro_rt.scenario import reference_closed_loop

    coef = coefficients(load_design(GAINS / "paper_case1.toml").plant)
    return reference_closed_loop(case1_params, coef, 2000)
