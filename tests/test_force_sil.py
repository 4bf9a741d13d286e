"""SIL figures of the two-force law (DESIGN.md section 6.2): force_case1/2 on the physical plant.

All position errors are the max over t > 0.7 of a 1.0 run, per axis; the assertions have margins
against the measured figures (docs/performance.md), not wall-clock limits.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tsgyro_rt.errors import TsgError
from tsgyro_rt.scenario import load_scenario, parse_scenario
from tsgyro_rt.sil import prepare, run

from conftest import GAINS

LAM = 50.0
STIFFNESS = ("c1", "c2", "d1", "d2", "e1", "e2")


def position_error(r) -> np.ndarray:
    m = r.t > 0.7
    return np.abs(r.Xr[m, :2] - r.X[m, :2]).max(axis=0)


def sigma_band(r) -> np.ndarray:
    sig = (r.Xr[:, 2:] - r.Xhat[:, 2:]) + LAM * (r.Xr[:, :2] - r.Xhat[:, :2])
    return np.abs(sig[int(0.9 * len(r.t)):]).max(axis=0)


@pytest.fixture(scope="module")
def force1():
    return run(load_scenario("force_case1"))


@pytest.fixture(scope="module")
def paper1():
    return run(load_scenario("paper_case1"))


def test_force_case1_tracks_within_2x_of_the_paper_mode(force1, paper1):
    ef, ep = position_error(force1), position_error(paper1)
    assert np.all(ef <= 2.0 * ep), (ef, ep)
    assert np.all(ef < 3e-5)  # measured 7.6e-6, 1.41e-5
    # the plant received forces only: u3, u4 of the recorded command are 0
    assert np.all(force1.u[:, 2:] == 0.0) and np.any(force1.u[:, :2] != 0.0)


def test_force_case1_sigma_band(force1):
    assert np.all(sigma_band(force1) <= 1e-10)  # measured 3e-15, 7e-14 (double, discrete rate)


def test_force_case1_needs_its_dob(force1):
    off = run(dataclasses.replace(load_scenario("force_case1"), dob=False))
    assert np.all(position_error(off) >= 5.0 * position_error(force1))  # measured 8.3x, 10.7x


@pytest.mark.parametrize("rel", [0.1, -0.1])
def test_force_case1_bounded_under_stiffness_error(rel):
    sc = dataclasses.replace(load_scenario("force_case1"), plant_uncertainty={k: rel for k in STIFFNESS})
    e = position_error(run(sc))
    assert np.all(np.isfinite(e)) and np.all(e < 0.1)  # measured 0.014, 0.017


def test_paper_law_on_the_physical_plant_does_not_track(paper1):
    """[plant] actuation = "force": the paper design with u1, u2 dropped (what the force mode fixes)."""
    sc = dataclasses.replace(load_scenario("paper_case1"), plant_actuation="force")
    r = run(sc)
    assert any("u1 and u2 are dropped" in n for n in r.notes)
    e = position_error(r)
    ev = np.abs(r.Xr[r.t > 0.7, 2:] - r.X[r.t > 0.7, 2:]).max(axis=0)
    assert np.all(e > 100 * position_error(paper1))  # measured 0.056, 0.015 against 6e-6, 1.4e-5
    assert np.all(ev > 1.0)  # velocity errors measured 18.8, 5.0 (reference amplitudes 4.2, 6.1)


def test_force_case2_runs_on_the_physical_plant():
    r = run(load_scenario("force_case2"), duration=0.3)
    assert r.h == 1e-6 and np.all(np.isfinite(r.X))
    assert np.all(r.u[:, 2:] == 0.0)


def _scenario(extra: str) -> str:
    return f'name = "t"\ndesign = "{GAINS / "force_case1.toml"}"\nheader = "{GAINS / "force_case1.h"}"\n' + extra


def test_scenario_actuator_limits_have_nu_entries():
    sc = parse_scenario(_scenario(""))
    assert sc.act_max.tolist() == [0.0, 0.0]
    sc = parse_scenario(_scenario("[actuator]\nu_max = [1e3, 1e3]\n"))
    assert sc.act_max.tolist() == [1e3, 1e3]
    with pytest.raises(TsgError, match=r"\[actuator\]\.u_max has 4 entries; the controller has 2 inputs"):
        prepare(parse_scenario(_scenario("[actuator]\nu_max = [0, 0, 0, 0]\n")), duration=0.01)
    with pytest.raises(TsgError, match=r"\[plant\]\.actuation = \"paper\" with a force design"):
        prepare(parse_scenario(_scenario('[plant]\nactuation = "paper"\n')), duration=0.01)
    from tsgyro_rt.errors import DesignError

    with pytest.raises(DesignError, match=r"\[plant\]\.actuation: unknown value"):
        parse_scenario(_scenario('[plant]\nactuation = "hydraulic"\n'))
    with pytest.raises(DesignError, match=r"\[plant\]\.mass: unknown key"):
        parse_scenario(_scenario('[plant]\nmass = 1\n'))


def test_actuator_limit_of_a_force_design_acts_on_the_forces():
    sc = parse_scenario(_scenario("duration = 0.05\nx0 = [0.005, 0.015, 0.0, 0.0]\n[actuator]\nu_max = [5.0, 0]\n"))
    r = run(sc)
    assert np.max(np.abs(r.u_applied[:, 0])) <= 5.0 and np.max(np.abs(r.u[:, 0])) > 5.0


def test_metrics_have_a_sigma_block_for_a_force_design(force1, paper1):
    from tsgyro_rt.metrics import comparison_table, compute

    m = compute(force1)
    sg = m["sigma"]
    assert set(sg) == set(m["s"]) and all(len(v) == 2 for v in sg.values())
    want = sigma_band(force1)
    for j in range(2):
        lo, hi = sg["final_band"][j]
        assert max(abs(lo), abs(hi)) == pytest.approx(want[j], rel=1e-6, abs=1e-18)
        assert max(abs(lo), abs(hi)) <= 1e-10
    assert sg["settling_time"][0] is not None and sg["settling_time"][0] < 0.467  # T_max of the x axis
    table = comparison_table(m, None)
    assert "sigma_x band, last 10 % of run" in table and "sigma (force law)" in table
    assert "sigma" not in compute(paper1) and "sigma" not in comparison_table(compute(paper1), None)


def test_offline_metrics_have_the_same_sigma_block(force1):
    from tsgyro_rt.metrics import compute, compute_offline

    on, off = compute(force1)["sigma"], compute_offline(force1)["sigma"]
    assert set(on) == set(off)
    for j in range(2):
        assert on["final_band"][j] == off["final_band"][j]
        assert on["settling_time"][j] == pytest.approx(off["settling_time"][j])


def test_the_control_figure_of_a_force_design_shows_its_two_forces(tmp_path, monkeypatch):
    """u of a force design is the two forces in columns 0, 1: the figure must not label them as position-row inputs."""
    import matplotlib.pyplot as plt

    from tsgyro_rt import plots

    r = run(load_scenario("force_case1"), duration=0.01)
    made = []
    real = plt.subplots

    def spy(*a, **kw):
        fig, axs = real(*a, **kw)
        made.append(fig)
        return fig, axs

    monkeypatch.setattr(plt, "subplots", spy)
    plots.write_figures(r, tmp_path)
    fig = made[-1]
    assert fig._suptitle.get_text().endswith("control inputs")
    (ax,) = fig.axes
    assert [ln.get_label() for ln in ax.get_lines()] == ["$u_1$ (x force)", "$u_2$ (y force)"]
    assert np.max(np.abs(ax.get_lines()[0].get_ydata())) == pytest.approx(np.max(np.abs(r.u[:, 0])))
