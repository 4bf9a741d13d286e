"""tsgyro_rt.interop_control: the C step and the RK4 plant as python-control systems, closed with interconnect,
reproduce the SIL; the error models match the synthesis report."""

from __future__ import annotations

import sys

import control  # the test extra (make test installs it)
import numpy as np
import pytest

from conftest import GAINS
from test_lifetimes import scribble
from tsgyro_rt import scenario, sil
from tsgyro_rt.controller import Controller
from tsgyro_rt.errors import TsgError
from tsgyro_rt.export import read_header
from tsgyro_rt.interop_control import CONTROLLER_INPUTS, controller_system, error_systems, plant_system
from tsgyro_rt.model import C, coefficients
from tsgyro_rt.plant import Plant

HEADER = GAINS / "paper_case1.h"
#: Model time of the closed-loop comparison (1000 steps of h = 1e-5).
DURATION = 0.01


def closed_loop(ctl_sys, plant_sys, nu: int):
    """The two systems interconnected: y = x1, x2; u of the controller into the plant; r, v from outside."""
    conns = [["controller.y1", "plant.x1"], ["controller.y2", "plant.x2"]]
    conns += [[f"plant.u{j}", f"controller.u{j}"] for j in range(1, nu + 1)]
    inputs = [f"controller.r{j}" for j in range(1, 5)] + [f"controller.v{j}" for j in range(1, 5)]
    outputs = ([f"plant.x{j}" for j in range(1, 5)] + [f"controller.u{j}" for j in range(1, nu + 1)]
               + [f"controller.xhat{j}" for j in range(1, 5)] + ["controller.lhat1", "controller.lhat2",
                                                                 "controller.status"])
    return control.interconnect([ctl_sys, plant_sys], connections=conns, inplist=inputs, outlist=outputs,
                                dt=ctl_sys.dt, name="loop")


@pytest.fixture(scope="module")
def case1_sil():
    sc = scenario.load_scenario("paper_case1")
    setup = sil.prepare(sc, duration=DURATION)
    return sc, setup, sil.execute(setup)


@pytest.fixture(scope="module")
def case1_loop(case1_sil):
    """input_output_response of the interconnected loop with the case-1 reference and disturbance."""
    sc, setup, _ = case1_sil
    h, n = setup.h, setup.steps
    ctl_sys = controller_system(sc.header)
    plant_sys = plant_system(setup.coef, lambda t: sc.disturbance(np.array([t]))[0], setup.substeps, h=h)
    nu = sum(1 for name in ctl_sys.output_labels if name.startswith("u"))
    loop = closed_loop(ctl_sys, plant_sys, nu)
    R = sc.reference(np.arange(n + 1) * h)
    U = np.hstack([R[:-1], scenario.discrete_rate(R, h)]).T
    X0 = np.concatenate([sc.xhat0, np.zeros(2), sc.x0])  # controller states first (the order of the list)
    resp = control.input_output_response(loop, np.arange(n) * h, U, X0)
    return resp, nu


def test_the_interconnected_loop_reproduces_the_sil(case1_sil, case1_loop):
    """Sample k of the response is the SIL's step k: y_k = X_k, u_k from the step, held over [t_k, t_k+1)."""
    _, setup, run = case1_sil
    resp, nu = case1_loop
    out = resp.outputs
    X, U, XH, LH = out[:4].T, out[4:4 + nu].T, out[4 + nu:8 + nu].T, out[8 + nu:10 + nu].T
    assert X.shape == run.X.shape == (setup.steps, 4)
    scale = np.abs(run.X).max()
    err = np.abs(X - run.X).max() / scale
    assert err <= 1e-9, err
    assert np.abs(U - run.u[:, :nu]).max() <= 1e-9 * np.abs(run.u).max()
    assert np.abs(XH - run.Xhat).max() <= 1e-9 * scale
    assert np.abs(LH - run.lhat).max() <= 1e-9 * max(np.abs(run.lhat).max(), 1.0)
    assert np.all(out[10 + nu] == run.status)
    # the alignment is what makes it match: one sample off is far outside the bound
    assert np.abs(X[1:] - run.X[:-1]).max() / scale > 1e-6


def test_the_controller_system_is_the_c_step_and_pure(case1_trace):
    """Repeated and interleaved calls give the same results; a run of updates equals Controller.step's run."""
    sysc = controller_system(HEADER)
    ref = Controller.from_header(HEADER)
    Y, R, V = case1_trace
    x = np.zeros(6)
    other = np.array([1e-3, -2e-3, 0.5, -0.5, 3.0, -4.0])
    for k in range(50):
        w = np.concatenate([Y[k], R[k], V[k]])
        y1 = sysc.outfcn(k * sysc.dt, x, w, {})
        sysc.updfcn(k * sysc.dt, other, w, {})  # an unrelated evaluation in between
        y2 = sysc.outfcn(k * sysc.dt, x, w, {})
        nxt = sysc.updfcn(k * sysc.dt, x, w, {})
        assert np.array_equal(nxt, sysc.updfcn(k * sysc.dt, x, w, {}))
        assert np.array_equal(y1, y2)
        xh_before, lh_before = ref.xhat, ref.lhat
        u, st = ref.step(Y[k], R[k], V[k])
        nu = len(u)
        assert np.array_equal(y1[:nu], u) and y1[-1] == st
        assert np.array_equal(y1[nu:nu + 4], xh_before) and np.array_equal(y1[nu + 4:nu + 6], lh_before)
        assert np.array_equal(nxt, np.concatenate([ref.xhat, ref.lhat]))
        x = nxt


def test_the_controller_system_interface(case1, case1_params):
    sysc = controller_system(read_header(HEADER).params)
    assert sysc.isdtime(strict=True) and sysc.dt == case1_params.h
    assert tuple(sysc.input_labels) == CONTROLLER_INPUTS
    nu = int(np.size(case1_params.u_max))
    assert list(sysc.output_labels) == ([f"u{j}" for j in range(1, nu + 1)] + ["xhat1", "xhat2", "xhat3", "xhat4",
                                                                               "lhat1", "lhat2", "status"])
    assert list(sysc.state_labels) == ["xhat1", "xhat2", "xhat3", "xhat4", "lhat1", "lhat2"]
    # a loaded design and a design file give the same step as the header's constants
    w = np.array([0.005, 0.015, 0.0, 0.0, 4.17, 6.132, 4.17, 6.132, 0.0, 0.0])
    x = np.array([0.004, 0.016, 0.1, -0.1, 0.0, 0.0])
    want = sysc.outfcn(0.0, x, w, {})
    for design in (case1.design, GAINS / "paper_case1.toml"):
        got = controller_system(design).outfcn(0.0, x, w, {})
        assert np.allclose(got, want, rtol=1e-9, atol=1e-12)
    with pytest.raises(TsgError, match="design must be"):
        controller_system(42)  # type: ignore[arg-type]


def test_the_float_controller_system_is_the_float_build(case1_trace):
    sysc = controller_system(HEADER, precision="float")
    ref = Controller.from_header(HEADER, precision="float")
    Y, R, V = case1_trace
    x = np.zeros(6)
    for k in range(20):
        w = np.concatenate([Y[k], R[k], V[k]])
        u, st = ref.step(Y[k], R[k], V[k])
        assert np.array_equal(sysc.outfcn(0.0, x, w, {})[:len(u)], u)
        x = sysc.updfcn(0.0, x, w, {})
        assert np.array_equal(x, np.concatenate([ref.xhat, ref.lhat]))


def test_the_plant_system_is_plant_advance(case1):
    coef = coefficients(case1.design.plant)
    dist = scenario.CASE1_DISTURBANCE
    h = case1.design.h
    sysp = plant_system(coef, dist, substeps=3, h=h)
    assert sysp.isdtime(strict=True) and sysp.dt == h and list(sysp.output_labels) == ["x1", "x2", "x3", "x4"]
    X = np.array([0.005, 0.015, 0.1, -0.2])
    u = np.array([1.0, -2.0, 30.0, -40.0])
    t = 123 * h
    assert np.array_equal(sysp.updfcn(t, X, u, {}), Plant(coef, 3).advance(X, u, t, h, dist))
    assert np.array_equal(sysp.outfcn(t, X, u, {}), X)
    # from a design file: its plant and its h; no disturbance by default
    sysd = plant_system(GAINS / "paper_case1.toml")
    assert sysd.dt == h
    assert np.array_equal(sysd.updfcn(t, X, u, {}), Plant(coef, 4).advance(X, u, t, h, lambda _t: np.zeros(2)))


@pytest.mark.parametrize("kw,match", [({}, "h must be"), ({"h": -1.0}, "h must be"),
                                      ({"h": 1e-5, "substeps": 0}, "substeps")])
def test_plant_system_refuses_bad_arguments(case1, kw, match):
    with pytest.raises(TsgError, match=match):
        plant_system(coefficients(case1.design.plant), **kw)


def test_error_systems_match_the_synthesis_report(case1):
    es = error_systems(case1)
    assert len(es.observer) == len(es.dob) == case1.A.shape[0]
    for i, (obs, dob) in enumerate(zip(es.observer, es.dob)):
        assert obs.isctime(strict=True) and dob.isctime(strict=True)
        assert np.array_equal(obs.A, case1.A[i] - case1.L[i] @ C)
        assert np.allclose(np.sort_complex(np.linalg.eigvals(obs.A)), case1.eigenvalues[i], rtol=1e-9)
        assert np.allclose(np.sort_complex(np.linalg.eigvals(dob.A)), case1.dob_eigenvalues[i], rtol=1e-9)
        # a constant disturbance: the error's DC gain on d - lhat is the report's DOB DC residual
        g = control.dcgain(dob)
        assert np.isclose(np.linalg.norm(g[4:6], 2), case1.dob_dc_residual[i], rtol=1e-6)
        # the observer alone: e(inf) = (LC - A)^-1 E d
        assert np.allclose(control.dcgain(obs), np.linalg.solve(-(obs.A), obs.B), rtol=1e-9)
        assert list(dob.input_labels) == ["dx", "dy"] and list(dob.output_labels)[-2:] == ["ed1", "ed2"]


def test_without_python_control_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "control", None)  # import control raises ImportError
    with pytest.raises(TsgError, match=r"pip install 'tsgyro-rt\[control\]'"):
        controller_system(HEADER)


def test_python_control_is_the_control_extra_and_in_the_test_extra():
    import tomllib

    from conftest import ROOT

    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert any(r.startswith("control") for r in extras["control"])
    assert any(r.startswith("control") for r in extras["test"])  # make test installs it


# --------------------------------------------------------------------------------------
# lifetimes: the system holds everything the C step points to
# --------------------------------------------------------------------------------------

def _dropped_system(kind: str, precision: str, case1):
    """A controller system built here, every other reference to its controller dropped on return."""
    from tsgyro_rt.params import from_synthesis

    source = {"params": lambda: from_synthesis(case1), "design": lambda: case1.design,
              "file": lambda: GAINS / "paper_case1.toml", "header": lambda: HEADER}[kind]()
    return controller_system(source, precision=precision)


@pytest.mark.parametrize("kind,precision", [("params", "double"), ("design", "double"), ("file", "double"),
                                            ("header", "double"), ("params", "float")])
def test_a_dropped_controller_system_still_runs_its_own_c_step(kind, precision, case1, case1_params):
    """Built in a function, collected, memory reused: u, xhat, lhat still equal replay bit for bit on random
    inputs (the system used to keep only the instance, whose inst->params then pointed to freed memory)."""
    from tsgyro_rt.replay import replay

    sysc = _dropped_system(kind, precision, case1)
    junk = scribble(precision)
    rng = np.random.default_rng(3)
    n = 300
    Y, R = rng.normal(0.0, 0.02, (n, 2)), rng.normal(0.0, 0.02, (n, 4))
    R[:, 2:] *= 300.0
    V = rng.normal(0.0, 300.0, (n, 4))
    x = np.zeros(6)
    U, XH = [], []
    for k in range(n):
        w = np.concatenate([Y[k], R[k], V[k]])
        U.append(sysc.outfcn(0.0, x, w, {})[:4])
        x = sysc.updfcn(0.0, x, w, {})
        XH.append(x[:4])
    ref = replay(Controller.from_header(HEADER, precision=precision) if kind == "header"
                 else Controller(case1_params, precision=precision), Y, R, V)
    assert np.array_equal(np.array(U), ref.u), np.abs(np.array(U) - ref.u).max()
    assert np.array_equal(np.array(XH), ref.xhat)
    assert len(junk) == 3000


# --------------------------------------------------------------------------------------
# a force design: outputs u1, u2, wired to the plant's velocity rows
# --------------------------------------------------------------------------------------

def test_a_force_design_has_outputs_u1_u2_then_the_states_and_status():
    sysc = controller_system(GAINS / "force_case1.h")
    assert list(sysc.output_labels) == ["u1", "u2", "xhat1", "xhat2", "xhat3", "xhat4", "lhat1", "lhat2", "status"]
    ref = Controller.from_header(GAINS / "force_case1.h")
    w = np.array([0.005, 0.015, 0.0, 0.0, 4.17, 6.132, 4.17, 6.132, 0.0, 0.0])
    x = np.array([0.004, 0.016, 0.1, -0.1, 0.0, 0.0])
    ref.reset(x[:4])
    u, st = ref.step(w[:2], w[2:6], w[6:])
    assert np.array_equal(sysc.outfcn(0.0, x, w, {}), np.concatenate([u, x, [st]]))


def _docs_loop(name: str, rows: list[int] | None = None):
    """Run the python block of docs/interop.md's loop for a built-in scenario (optionally other plant rows)."""
    import re

    from conftest import ROOT

    text = (ROOT / "docs" / "interop.md").read_text(encoding="utf-8")
    code = next(b for b in re.findall(r"```python\n(.*?)```", text, re.S) if "ct.interconnect" in b)
    code = code.replace('load_scenario("paper_case1")', f'load_scenario("{name}")')
    if rows is not None:
        code = code.replace("rows = [1, 2, 3, 4] if nu == 4 else [3, 4]", f"rows = {rows}")
    env: dict = {}
    exec(compile(code, "docs/interop.md", "exec"), env)  # noqa: S102 - the documentation's own example
    return env["resp"], env["setup"]


@pytest.mark.filterwarnings("ignore:Unused output")
@pytest.mark.parametrize("name", ["force_case1", "paper_case1"])
def test_the_docs_loop_reproduces_tsgyro_rt_sil(name):
    resp, setup = _docs_loop(name)
    run = sil.run(setup.scenario, duration=DURATION)
    X = resp.outputs[:4].T
    assert X.shape == run.X.shape
    assert np.abs(X - run.X).max() <= 1e-9 * np.abs(run.X).max()
    if name == "force_case1":  # the forces on the position rows (the old wiring of u1..u4) is far off
        wrong, _ = _docs_loop(name, rows=[1, 2])
        assert np.abs(wrong.outputs[:4].T - run.X).max() > 1e-2 * np.abs(run.X).max()


# --------------------------------------------------------------------------------------
# wrong argument types: a TsgError naming the argument
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("call,match", [
    (lambda: controller_system(HEADER, precision=3), "precision must be"),
    (lambda: controller_system(HEADER, precision="half"), "precision must be"),
    (lambda: controller_system(HEADER, fast_pow="yes"), "fast_pow must be True or False"),
    (lambda: controller_system(HEADER, name=5), "name must be a non-empty string"),
    (lambda: controller_system(b"gains/paper_case1.toml"), "design must be"),
    (lambda: controller_system(None), "design must be"),
    (lambda: controller_system(""), "design must be"),
    (lambda: plant_system(42), "coefficients must be"),
    (lambda: plant_system(GAINS / "paper_case1.toml", disturbance=5), "disturbance must be a function"),
    (lambda: plant_system(GAINS / "paper_case1.toml", h="1e-5"), "h must be a sample period"),
    (lambda: plant_system(GAINS / "paper_case1.toml", h=True), "h must be a sample period"),
    (lambda: plant_system(GAINS / "paper_case1.toml", substeps=True), "substeps must be an integer"),
    (lambda: plant_system(GAINS / "paper_case1.toml", substeps=2.0), "substeps must be an integer"),
    (lambda: plant_system(GAINS / "paper_case1.toml", name=None), "name must be a non-empty string"),
    (lambda: error_systems(42), "result must be a SynthesisResult"),
])
def test_wrong_argument_types_are_tsg_errors_naming_the_argument(call, match):
    with pytest.raises(TsgError, match=match):
        call()


def test_wrong_vectors_and_disturbances_are_tsg_errors_naming_them(case1):
    sysc = controller_system(HEADER)
    w = np.zeros(10)
    with pytest.raises(TsgError, match=r"controller: the state .* must be 6 real numbers, got 3"):
        sysc.outfcn(0.0, np.zeros(3), w, {})
    with pytest.raises(TsgError, match=r"controller: the input .* must be 10 real numbers, got 4"):
        sysc.updfcn(0.0, np.zeros(6), np.zeros(4), {})
    with pytest.raises(TsgError, match=r"the state .* must be 6 real numbers, got str"):
        sysc.outfcn(0.0, "abc", w, {})
    with pytest.raises(TsgError, match=r"error_systems: .*synthesize it first"):
        error_systems(case1.design)
    sysp = plant_system(GAINS / "paper_case1.toml", disturbance=lambda t: [1.0, 2.0, 3.0])
    with pytest.raises(TsgError, match=r"plant: disturbance\(0\.0\) \(dx, dy\) must be 2 real numbers, got 3"):
        sysp.updfcn(0.0, np.zeros(4), np.zeros(4), {})
    with pytest.raises(TsgError, match=r"plant: the input \(u1..u4\) must be 4 real numbers, got 2"):
        sysp.updfcn(0.0, np.zeros(4), np.zeros(2), {})


NOISY = """\
name = "noisy"
design = "{g}/paper_case1.toml"
header = "{g}/paper_case1.h"
[[disturbance]]
kind = "noise"
rms = [0.5, 0.3]
bandwidth = 2000.0
seed = 11
[[disturbance]]
kind = "sine"
amplitude = [0.2, 0.1]
frequency = [500.0, 700.0]
[[disturbance]]
kind = "noise"
rms = [0.2, 0.4]
bandwidth = 500.0
seed = 5
"""


@pytest.mark.filterwarnings("ignore:Unused output")
def test_the_documented_loop_matches_the_sil_with_noise_terms(monkeypatch):
    """The docs' recipe, run on a scenario with two noise terms: the python-control loop is the SIL's run."""
    noisy = scenario.parse_scenario(NOISY.format(g=GAINS.as_posix()), "noisy.toml")
    monkeypatch.setattr(scenario, "load_scenario", lambda name: noisy)
    resp, setup = _docs_loop("noisy")
    run = sil.execute(sil.prepare(noisy, duration=setup.steps * setup.h))
    X = resp.outputs[:4].T
    scale = np.abs(run.X).max()
    assert X.shape == run.X.shape and np.abs(X - run.X).max() / scale <= 1e-9
    quiet = sil.execute(sil.prepare(scenario.parse_scenario(NOISY.format(g=GAINS.as_posix()).split("[[")[0], "q"),
                                    duration=setup.steps * setup.h))
    assert np.abs(quiet.X - run.X).max() / scale > 1e-5  # the noise matters: the match is not of a quiet loop


@pytest.mark.filterwarnings("ignore:Unused output")
def test_the_documented_loop_feeds_the_scenarios_own_rate(monkeypatch):
    """``rate = "analytic"``: the docs' recipe feeds dX_r/dt as the SIL does (it fed the discrete rate)."""
    text = NOISY.format(g=GAINS.as_posix()).replace('header = ', 'rate = "analytic"\nheader = ')
    analytic = scenario.parse_scenario(text, "analytic.toml")
    assert analytic.rate == "analytic"
    monkeypatch.setattr(scenario, "load_scenario", lambda name: analytic)
    resp, setup = _docs_loop("analytic")
    run = sil.execute(sil.prepare(analytic, duration=setup.steps * setup.h))
    X = resp.outputs[:4].T
    assert np.abs(X - run.X).max() / np.abs(run.X).max() <= 1e-9
    R = analytic.reference(np.arange(4) * setup.h)
    assert not np.array_equal(analytic.reference_rate(R, setup.h), scenario.discrete_rate(R, setup.h))


@pytest.mark.parametrize("t", [0.3, "0.3", [0.2, 0.1], [[0.0, 1e-5]], [0.0, float("nan")]])
def test_disturbance_of_wrong_times_is_a_tsg_error(t):
    sc = scenario.load_scenario("paper_case1")
    with pytest.raises(TsgError, match=r"disturbance\(t\): t must be"):
        sc.disturbance(t)


@pytest.mark.parametrize("t", [float("nan"), float("inf"), "0.1", None, np.array([0.0])])
def test_the_sil_disturbance_of_a_wrong_time_is_a_tsg_error(t):
    from tsgyro_rt.interop_control import sil_disturbance

    d = sil_disturbance(scenario.parse_scenario(NOISY.format(g=GAINS.as_posix()), "noisy.toml"), 1e-5, 4)
    with pytest.raises(TsgError, match="t must be a finite real time"):
        d(t)


def test_a_single_time_call_with_a_noise_term_is_refused_and_the_sil_disturbance_varies():
    from tsgyro_rt.interop_control import sil_disturbance

    noisy = scenario.parse_scenario(NOISY.format(g=GAINS.as_posix()), "noisy.toml")
    with pytest.raises(TsgError, match="sil_disturbance"):
        noisy.disturbance(np.array([0.0]))
    h, S = 1e-5, 4
    d = sil_disturbance(noisy, h, S)
    grid = np.arange(2000) * h / (2 * S)
    vals = np.array([d(t) for t in grid])
    assert np.array_equal(vals, np.array([d(t) for t in grid]))  # pure: the same values on a second pass
    sine = sum(t.sample(grid) for t in noisy.disturbances if t.kind == "sine")
    assert np.std(vals - sine, axis=0).min() > 0.05  # the noise is not frozen
    with pytest.raises(TsgError, match="grid"):
        d(0.3 * h / (2 * S))
