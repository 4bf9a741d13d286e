"""Fixtures of the benchmarks: the paper case-1 design, its step constants and a recorded trace."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
GAINS = ROOT / "gains"


@pytest.fixture(scope="session", autouse=True)
def _build_cache(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Run-time C builds (header builds) go to a fresh cache for the session."""
    os.environ.setdefault("TSGYRO_RT_CACHE", str(tmp_path_factory.mktemp("tsg-cache")))


@pytest.fixture(scope="session")
def design():
    from tsgyro_rt.design import load_design

    return load_design(GAINS / "paper_case1.toml")


@pytest.fixture(scope="session")
def params(design):
    from tsgyro_rt.params import from_synthesis
    from tsgyro_rt.synth import synthesize

    return from_synthesis(synthesize(design))


@pytest.fixture(scope="session")
def trace(params, design):
    """5,000 steps of the case-1 closed loop (numpy reference + RK4 plant): the inputs a SIL run feeds."""
    from tsgyro_rt.bench import case1_trace

    return case1_trace(params, design, 5000)
