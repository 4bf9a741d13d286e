"""The FMI 2.0 co-simulation FMU (``tsgyro-rt fmu``), checked with a real importer: fmpy.

fmpy validates the archive and drives the binary through its FMU2Slave and its
simulate_fmu; the outputs after doStep(t_k, h) must equal, bit for bit, row k of
``tsgyro-rt replay`` over the same inputs (the step inputs of a SIL run).
"""

from __future__ import annotations

import ctypes
import math
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

from conftest import GAINS

try:
    import fmpy  # noqa: F401
except ImportError:  # a missing importer is a failure, not a skip: `make test` installs the test extra
    pytest.fail("fmpy is not installed; `make test` installs it (pip install -e '.[test]')", pytrace=False)
from fmpy import extract, read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,  # noqa: E402
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2LastSuccessfulTime)
from fmpy.validation import validate_fmu  # noqa: E402

from tsgyro_rt.cli import main  # noqa: E402
from tsgyro_rt.errors import InputError  # noqa: E402
from tsgyro_rt.fmu import INPUTS, fmu_members, model_description, variables  # noqa: E402

DESIGN = GAINS / "paper_case1.toml"
OUTPUTS = ("u1", "u2", "u3", "u4", "xhat1", "xhat2", "xhat3", "xhat4", "lhat1", "lhat2")
VARIANTS = [("double", False), ("float", False), ("double", True), ("float", True)]


def _variant_id(v: tuple[str, bool]) -> str:
    return v[0] + ("-specialized" if v[1] else "")


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fmu")


@pytest.fixture(scope="module")
def sil_inputs(work) -> Path:
    """The replay CSV of a 1,000-step SIL run of paper case 1."""
    out = work / "sil"
    assert main(["sil", "paper_case1", "--duration", "0.01", "--save-inputs", "--no-plots", "--out", str(out)]) == 0
    return out / "inputs.csv"


@pytest.fixture(scope="module")
def fmus(work) -> dict[tuple[str, bool], Path]:
    """The FMU of paper case 1 in every variant, written by the command line."""
    out = {}
    for precision, specialized in VARIANTS:
        path = work / f"{_variant_id((precision, specialized))}" / "paper_case1.fmu"
        argv = ["fmu", str(DESIGN), "--out", str(path), "--precision", precision]
        assert main(argv + (["--specialized"] if specialized else [])) == 0
        out[(precision, specialized)] = path
    return out


def _replay(work: Path, inputs: Path, precision: str, xhat0: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``tsgyro-rt replay`` of a CSV: (u, xhat, lhat) rows and status."""
    out = work / f"replay-{precision}-{inputs.stem}-{xhat0}.csv"
    argv = ["replay", "--design", str(DESIGN), "--inputs", str(inputs), "--out", str(out), "--precision", precision]
    assert main(argv + (["--xhat0", xhat0] if xhat0 else [])) == 0
    data = np.genfromtxt(out, delimiter=",", names=True)
    return np.column_stack([data[n] for n in OUTPUTS]), data["status"].astype(np.int64)


def _inputs(path: Path) -> np.ndarray:
    from tsgyro_rt.replay import read_inputs

    Y, R, V = read_inputs(path)
    return np.hstack([Y, R, V])


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


class Slave:
    """An FMU instance through fmpy's FMU2Slave, with the messages of its logger kept."""

    def __init__(self, fmu: Path, name: str = "ctl", unzip: Path | None = None) -> None:
        self.md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.h = float(self.md.defaultExperiment.stepSize)
        self.real_outputs = [v.valueReference for v in self.md.modelVariables
                             if v.causality == "output" and v.type == "Real"]
        self.unzip = unzip or Path(extract(str(fmu)))
        self.messages: list[tuple[int, str, str]] = []

        def log(env, instance, status, category, message):  # noqa: ANN001
            self.messages.append((status, category.decode(), message.decode()))

        self._cb = fmi2CallbackFunctions()  # kept alive with the instance
        self._cb.logger = fmi2CallbackLoggerTYPE(log)
        self._cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(lambda n, size: _libc.calloc(n, size))
        self._cb.freeMemory = fmi2CallbackFreeMemoryTYPE(lambda p: _libc.free(p))
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=str(self.unzip),
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=self._cb)

    def start(self, xhat0: list[float] | None = None, t0: float = 0.0) -> None:
        self.fmu.setupExperiment(startTime=t0)
        self.fmu.enterInitializationMode()
        if xhat0 is not None:
            self.fmu.setReal([self.vr[f"xhat0_{j + 1}"] for j in range(4)], xhat0)
        self.fmu.exitInitializationMode()

    def outputs(self) -> tuple[list[float], int]:
        return self.fmu.getReal(self.real_outputs), self.fmu.getInteger([self.vr["status"]])[0]

    def step(self, k: int, row: np.ndarray, t0: float = 0.0) -> tuple[list[float], int]:
        """doStep(t_k, h) from t0 = 0; from another t0, fmpy's t_k = t0 + k h and size t_{k+1} - t_k."""
        self.fmu.setReal([self.vr[n] for n in INPUTS], [float(x) for x in row])
        if t0 == 0.0:
            self.fmu.doStep(currentCommunicationPoint=k * self.h, communicationStepSize=self.h)
        else:
            t, t1 = t0 + k * self.h, t0 + (k + 1) * self.h
            self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=t1 - t)
        return self.outputs()

    def run(self, rows: np.ndarray, t0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        out, st = [], []
        for k, row in enumerate(rows):
            o, s = self.step(k, row, t0)
            out.append(o)
            st.append(s)
        return np.array(out), np.array(st, dtype=np.int64)

    def close(self) -> None:
        self.fmu.freeInstance()


_libc = ctypes.CDLL(None)
_libc.calloc.restype = ctypes.c_void_p
_libc.calloc.argtypes = [ctypes.c_size_t, ctypes.c_size_t]
_libc.free.argtypes = [ctypes.c_void_p]


@pytest.mark.parametrize("variant", VARIANTS, ids=_variant_id)
def test_fmpy_validates_the_fmu(fmus, variant):
    problems = validate_fmu(str(fmus[variant]))
    print(f"fmpy.validate_fmu({fmus[variant].name}, {_variant_id(variant)}): {problems}")
    assert problems == []
    md = read_model_description(str(fmus[variant]))
    assert md.coSimulation.modelIdentifier == "paper_case1" and md.fmiVersion == "2.0"
    assert float(md.defaultExperiment.stepSize) == 1e-5
    by_name = {v.name: v for v in md.modelVariables}
    assert [v.name for v in md.modelVariables if v.causality == "input"] == list(INPUTS)
    assert all(by_name[n].variability == "discrete" for n in INPUTS)
    assert [v.name for v in md.modelVariables if v.causality == "output"] == [*OUTPUTS, "status"]
    assert by_name["status"].type == "Integer"
    assert [(v.name, float(v.start)) for v in md.modelVariables if v.causality == "parameter"] == \
        [(f"xhat0_{j}", 0.0) for j in range(1, 5)]
    from fmpy.model_description import read_build_description

    (bc,) = read_build_description(str(fmus[variant]), validate=True)  # against the FMI 3.0 schema
    assert bc.modelIdentifier == "paper_case1" and bc.sourceFileSets[0].sourceFiles == ["paper_case1_fmu.c"]


@pytest.mark.parametrize("variant", VARIANTS, ids=_variant_id)
def test_fmu2slave_equals_replay_bit_for_bit(work, fmus, sil_inputs, variant):
    """After doStep(t_k, h) the outputs are row k of `tsgyro-rt replay` (u of the step, state after it)."""
    rows = _inputs(sil_inputs)
    assert len(rows) == 1000
    want, want_status = _replay(work, sil_inputs, variant[0])
    s = Slave(fmus[variant])
    s.start()
    before, st0 = s.outputs()
    assert before == [0.0] * 10 and st0 == 0  # no step yet: u = 0, xhat = xhat0 = 0, lhat = 0
    got, status = s.run(rows)
    s.close()
    assert np.array_equal(status, want_status)
    assert np.array_equal(_bits(got), _bits(want)), f"max |diff| {np.max(np.abs(got - want)):.3g}"
    assert s.messages == []


def test_simulate_fmu_with_an_input_signal_equals_replay(work, fmus, sil_inputs):
    """fmpy's simulate_fmu, step_size = output_interval = h: result row k + 1 (t_{k+1}) is replay row k."""
    rows = _inputs(sil_inputs)
    h = 1e-5
    n = len(rows)
    signal = np.zeros(n, dtype=[("time", np.float64)] + [(name, np.float64) for name in INPUTS])
    signal["time"] = np.arange(n) * h
    for j, name in enumerate(INPUTS):
        signal[name] = rows[:, j]
    res = simulate_fmu(str(fmus[("double", False)]), start_time=0.0, stop_time=n * h, step_size=h,
                       output_interval=h, input=signal, output=[*OUTPUTS, "status"])
    want, want_status = _replay(work, sil_inputs, "double")
    assert len(res) == n + 1
    got = np.column_stack([res[name] for name in OUTPUTS])
    assert np.array_equal(_bits(got[1:]), _bits(want))
    assert np.array_equal(res["status"][1:].astype(np.int64), want_status)
    assert np.all(got[0] == 0.0)


def test_error_status_steps_and_xhat0_follow_replay(work, fmus, sil_inputs):
    """Non-finite inputs (status error bits, u = 0, state kept) and the xhat0 parameters, as replay does them."""
    rows = _inputs(sil_inputs)[:60].copy()
    rows[10, 0] = math.nan
    rows[20, 7] = math.inf
    csv = work / "faulty.csv"
    from tsgyro_rt.replay import write_inputs

    write_inputs(csv, rows[:, :2], rows[:, 2:6], rows[:, 6:])
    x0 = [1e-3, -2e-3, 0.5, -0.25]
    want, want_status = _replay(work, csv, "double", ",".join(repr(x) for x in x0))
    assert want_status[10] & 0xFF00 and want_status[20] & 0xFF00
    s = Slave(fmus[("double", False)])
    s.start(x0)
    assert s.outputs()[0][4:8] == x0  # before the first step xhat is xhat0
    got, status = s.run(rows)
    assert np.array_equal(status, want_status) and np.array_equal(_bits(got), _bits(want))
    # fixed parameters: refused after the initialization
    with pytest.raises(FMICallException):
        s.fmu.setReal([s.vr["xhat0_1"]], [1.0])
    assert any("fixed parameters" in m for _, _, m in s.messages)
    # reset: back to the defaults (xhat0 = 0), the same run again
    s.fmu.reset()
    s.start()
    zero_want, _ = _replay(work, csv, "double")
    again, _ = s.run(rows)
    assert np.array_equal(_bits(again), _bits(zero_want))
    s.close()


def test_two_instances_in_one_process_are_independent(work, fmus, sil_inputs):
    """No state outside the instance: two interleaved instances of one binary each equal their replay."""
    rows = _inputs(sil_inputs)[:200]
    fmu = fmus[("double", False)]
    unzip = Path(extract(str(fmu)))
    a, b = Slave(fmu, "a", unzip), Slave(fmu, "b", unzip)
    x0 = [2e-3, 1e-3, 0.0, 0.0]
    a.start(x0)
    b.start()
    ga, gb = [], []
    for k, row in enumerate(rows):
        ga.append(a.step(k, row)[0])
        gb.append(b.step(k, row * 0.5)[0])
    half = work / "half.csv"
    first = work / "first200.csv"
    from tsgyro_rt.replay import write_inputs

    write_inputs(first, rows[:, :2], rows[:, 2:6], rows[:, 6:])
    write_inputs(half, rows[:, :2] * 0.5, rows[:, 2:6] * 0.5, rows[:, 6:] * 0.5)
    assert np.array_equal(_bits(np.array(ga)), _bits(_replay(work, first, "double", ",".join(map(repr, x0)))[0]))
    assert np.array_equal(_bits(np.array(gb)), _bits(_replay(work, half, "double")[0]))
    a.close()
    b.close()


def test_a_wrong_step_size_is_fmi2error_with_a_logged_message(fmus, sil_inputs):
    rows = _inputs(sil_inputs)[:3]
    s = Slave(fmus[("double", False)])
    s.start()
    s.fmu.setReal([s.vr[n] for n in INPUTS], [float(x) for x in rows[0]])
    s.fmu.doStep(0.0, s.h * (1 + 5e-10))  # within 1e-9 h: accepted
    with pytest.raises(FMICallException, match="fmi2DoStep failed with status 3"):
        s.fmu.doStep(s.h, s.h * (1 + 2e-9))
    (status, category, message), = s.messages
    assert status == 3 and category == "logStatusError"
    assert "communicationStepSize" in message and "h = 1.0000000000000001e-05" in message
    assert "%" not in message
    # the instance is in the error state until a reset
    with pytest.raises(FMICallException):
        s.fmu.doStep(s.h, s.h)
    s.fmu.reset()
    s.start()
    s.fmu.doStep(0.0, s.h)
    s.close()


@pytest.mark.parametrize("t0", [64.0, 1e4])
def test_simulate_fmu_from_a_late_start_time_equals_replay(work, fmus, sil_inputs, t0):
    """From t0 = 64 on, fmpy's t_{k+1} - t_k carries more rounding than 1e-9 h: the FMU still takes every step.

    The inputs are constant (start values): fmpy matches an input signal's samples to its time with
    math.isclose (rel_tol 1e-9), which at t = 1e4 is h, and its end test too (one step more or less)."""
    row = _inputs(sil_inputs)[5]
    h, n = 1e-5, 300
    res = simulate_fmu(str(fmus[("double", False)]), start_time=t0, stop_time=t0 + n * h, step_size=h,
                       output_interval=h, start_values=dict(zip(INPUTS, map(float, row))), output=list(OUTPUTS))
    csv = work / "constant.csv"
    from tsgyro_rt.replay import write_inputs

    rows = np.tile(row, (n + 1, 1))
    write_inputs(csv, rows[:, :2], rows[:, 2:6], rows[:, 6:])
    want, _ = _replay(work, csv, "double")
    got = np.column_stack([res[name] for name in OUTPUTS])
    assert len(got) - 1 in (n - 1, n, n + 1) and np.isclose(res["time"][-1], t0 + n * h, rtol=0, atol=1.5 * h)
    assert np.array_equal(_bits(got[1:]), _bits(want[:len(got) - 1]))
    assert np.all(res["time"][1:] == t0 + np.arange(1, len(got)) * h)


@pytest.mark.parametrize("t0", [64.0, 1e4, 1e6, -5.0])
def test_fmu2slave_from_a_late_start_time_equals_replay(work, fmus, sil_inputs, t0):
    """fmpy's points t_k = t0 + k h and sizes t_{k+1} - t_k over the SIL inputs: every row of replay, bit for bit."""
    rows = _inputs(sil_inputs)
    want, want_status = _replay(work, sil_inputs, "double")
    s = Slave(fmus[("double", False)])
    s.start(t0=t0)
    got, status = s.run(rows, t0)
    assert s.fmu.getRealStatus(fmi2LastSuccessfulTime) == t0 + len(rows) * s.h
    s.close()
    assert np.array_equal(_bits(got), _bits(want)) and np.array_equal(status, want_status)
    assert s.messages == []


@pytest.mark.parametrize("t,size,why", [
    (math.nan, 1e-5, "must be finite numbers"), (math.inf, 1e-5, "must be finite numbers"),
    (0.0, math.nan, "must be finite numbers"), (0.0, -math.inf, "must be finite numbers"),
    (0.0, -1e-5, "must be > 0"), (0.0, 0.0, "must be > 0"), (0.0, 1e300, "differs from the fixed step size"),
    (1e300, 1e-5, "is not within h/2 of this instance's time t0 + k h = 3.0000000000000004e-05 (t0 = 0, k = 3"),
    (-1.0, 1e-5, "is not within h/2"), (2e-5, 1e-5, "is not within h/2"), (4e-5, 1e-5, "is not within h/2"),
    (3.6e-5, 1e-5, "is not within h/2"),
])
def test_a_bad_communication_point_or_size_is_fmi2error_with_nothing_stepped(fmus, sil_inputs, t, size, why):
    """Non-finite, negative, huge or mismatched points and sizes: fmi2Error, logged, no step, the error state."""
    rows = _inputs(sil_inputs)[:4]
    s = Slave(fmus[("double", False)])
    s.start()
    for k in range(3):
        s.step(k, rows[k])  # the instance is at t_3 = 3 h
    before = s.outputs()
    s.fmu.setReal([s.vr[n] for n in INPUTS], [float(x) for x in rows[3]])
    with pytest.raises(FMICallException, match="status 3"):
        s.fmu.doStep(t, size)
    (status, category, message), = s.messages
    assert status == 3 and category == "logStatusError" and why in message and "no step taken" in message, message
    assert "%" not in message
    assert s.outputs() == before  # no step taken
    assert s.fmu.getRealStatus(fmi2LastSuccessfulTime) == 3 * s.h
    with pytest.raises(FMICallException):
        s.fmu.doStep(3 * s.h, s.h)  # the error state, until a reset
    s.fmu.reset()
    s.start()
    s.fmu.doStep(0.0, s.h)
    s.close()


def test_setup_experiment_refuses_times_it_cannot_step_and_steps_past_the_stop_time(fmus):
    s = Slave(fmus[("double", False)])
    for start, stop, why in [(math.nan, None, "startTime nan must be a finite time"),
                             (math.inf, None, "startTime inf must be a finite time"),
                             (1e300, None, "|startTime| <= 2^40 h"), (-1e8, None, "|startTime| <= 2^40 h"),
                             (1.0, 0.5, "stopTime 0.5 must be a time >= startTime 1"),
                             (0.0, math.nan, "stopTime nan must be a time")]:
        with pytest.raises(FMICallException):
            s.fmu.setupExperiment(startTime=start, stopTime=stop)
        assert why in s.messages[-1][2], s.messages[-1]
    # a refused call changes nothing (still instantiated); 1e7 is within 2^40 h (about 1.1e7)
    s.fmu.setupExperiment(startTime=1e7, stopTime=1e7 + 2e-5)
    s.fmu.enterInitializationMode()
    s.fmu.exitInitializationMode()
    s.fmu.doStep(1e7, s.h)
    s.fmu.doStep(1e7 + s.h, s.h)
    assert s.fmu.getRealStatus(fmi2LastSuccessfulTime) == 1e7 + 2 * s.h
    with pytest.raises(FMICallException):
        s.fmu.doStep(1e7 + 2 * s.h, s.h)
    assert "would end at t = 10000000.00003, past the stopTime 10000000.0000" in s.messages[-1][2]
    s.close()


@pytest.fixture(scope="module")
def driver(work, fmus) -> tuple[Path, str]:
    """tests/c/tsg_fmu_driver.c linked with the double FMU's sources/ (a master without fmpy's overhead)."""
    unzip = work / "driver"
    with zipfile.ZipFile(fmus[("double", False)]) as zf:
        zf.extractall(unzip)
    exe = unzip / "driver"
    cmd = ["gcc", "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O2", "-ffp-contract=off",
           f"-I{unzip / 'sources'}", str(Path(__file__).parent / "c" / "tsg_fmu_driver.c"),
           str(unzip / "sources" / "paper_case1_fmu.c"), "-o", str(exe), "-lm"]
    p = subprocess.run(cmd, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    return exe, read_model_description(str(fmus[("double", False)])).guid


@pytest.mark.parametrize("master", ["fmpy", "sum"])
def test_a_run_of_6_5e6_steps_from_0_is_taken_whole(driver, master):
    """6.5e6 doSteps (before, step 6,400,003 at t = 64 was refused) with fmpy's points, t_k = t0 + k h and
    t_{k+1} - t_k, and with those of a master that sums t += h (which drifts by a fraction of h)."""
    exe, guid = driver
    p = subprocess.run([str(exe), guid, "long", "6500000", "0", "1e-5", master], capture_output=True, text=True)
    assert p.returncode == 0 and p.stdout.split()[:2] == ["ok", "6500000"], p.stdout + p.stderr
    assert float(p.stdout.split()[2]) == 6500000 * 1e-5  # LastSuccessfulTime: t0 + k h, counted


def test_the_fmu_keeps_no_pointer_into_the_masters_memory(work, fmus, driver):
    """Instance name and callback struct freed by the master right after fmi2Instantiate, one of two
    instances freed, then calls that log: clean under AddressSanitizer and UBSan (params in static data)."""
    cc = shutil.which("clang")
    if cc is None:
        pytest.fail("clang is not installed; `make test` installs it with apt-get (make sysdeps)")
    src = work / "driver" / "sources"
    exe = work / "driver" / "driver-asan"
    p = subprocess.run([cc, "-std=c99", "-g", "-O1", "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
                        f"-I{src}", str(Path(__file__).parent / "c" / "tsg_fmu_driver.c"),
                        str(src / "paper_case1_fmu.c"), "-o", str(exe), "-lm"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    for args in (["lifetime"], ["long", "3000", "64", "1e-5", "fmpy"]):
        p = subprocess.run([str(exe), driver[1], *args], capture_output=True, text=True,
                           env={"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0"})
        assert p.returncode == 0 and p.stdout.startswith("ok"), p.stdout + p.stderr[-3000:]
        assert "Sanitizer" not in p.stderr, p.stderr[-3000:]


def test_calls_out_of_order_are_errors(fmus):
    s = Slave(fmus[("double", False)])
    with pytest.raises(FMICallException):
        s.fmu.doStep(0.0, s.h)  # before the initialization
    assert "not allowed in the instantiated state" in s.messages[-1][2]
    with pytest.raises(FMICallException):
        s.fmu.setReal([s.vr["u1"]], [1.0])  # an output
    with pytest.raises(FMICallException):
        s.fmu.getReal([99])
    with pytest.raises(FMICallException):
        s.fmu.setInteger([s.vr["status"]], [1])
    with pytest.raises(FMICallException):
        s.fmu.getFMUstate()
    s.close()


def test_a_wrong_guid_is_refused(fmus):
    fmu = fmus[("double", False)]
    md = read_model_description(str(fmu))
    slave = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=extract(str(fmu)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="x")
    with pytest.raises(Exception, match="Failed to instantiate"):
        slave.instantiate()


def test_contents_and_deterministic_guid(fmus, case1):
    from tsgyro_rt.resources import csrc_dir

    with zipfile.ZipFile(fmus[("float", True)]) as zf:
        names = set(zf.namelist())
        assert {"modelDescription.xml", "binaries/linux64/paper_case1.so", "sources/paper_case1_fmu.c",
                "sources/paper_case1.h", "sources/paper_case1_step.c", "sources/buildDescription.xml",
                "sources/fmi2Functions.h", "sources/fmi2FunctionTypes.h", "sources/fmi2TypesPlatform.h"} <= names
        for f in ("tsg_ctrl.c", "tsg_ctrl.h", "tsg_checks.h", "tsg_math.h"):
            assert zf.read(f"sources/{f}") == (csrc_dir() / f).read_bytes()
        for f in ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
            assert b"2-Clause BSD License" in zf.read(f"sources/{f}")
    a = fmu_members(case1, "double", False)
    b = fmu_members(case1, "double", False)
    assert a.guid == b.guid and a.members["modelDescription.xml"] == b.members["modelDescription.xml"]
    guids = {fmu_members(case1, p, s).guid for p, s in VARIANTS}
    assert len(guids) == 4  # every build option gives its own guid
    assert read_model_description(str(fmus[("double", False)])).guid == a.guid


def test_the_binary_exports_only_the_fmi2_functions(fmus, tmp_path):
    if shutil.which("nm") is None:
        pytest.skip("nm not installed")
    with zipfile.ZipFile(fmus[("double", False)]) as zf:
        so = tmp_path / "x.so"
        so.write_bytes(zf.read("binaries/linux64/paper_case1.so"))
    p = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True, check=True)
    syms = {ln.split()[-1] for ln in p.stdout.splitlines() if ln.strip()}
    assert "fmi2DoStep" in syms and "fmi2Instantiate" in syms
    assert {s for s in syms if not s.startswith("fmi2")} <= {"_init", "_fini"}


@pytest.mark.parametrize("cc", ["gcc", "clang"])
def test_an_importer_can_compile_the_sources(work, fmus, sil_inputs, cc, tmp_path):
    """sources/ alone builds warning-free (strict flags) and the rebuilt binary steps as the shipped one."""
    if shutil.which(cc) is None:
        pytest.fail(f"{cc} is not installed; `make test` installs it with apt-get")
    fmu = fmus[("float", True)]
    unzip = tmp_path / "unzip"
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(unzip)
    so = unzip / "binaries" / "linux64" / "paper_case1.so"
    so.unlink()
    cmd = [cc, "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wconversion", "-Wdouble-promotion", "-Wshadow",
           "-Wstrict-prototypes", "-Wmissing-prototypes", "-Werror", "-ffp-contract=off", "-O2", "-fPIC", "-shared",
           "-I.", "paper_case1_fmu.c", "-o", str(so), "-lm"]
    p = subprocess.run(cmd, cwd=unzip / "sources", capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    rows = _inputs(sil_inputs)[:100]
    s = Slave(fmu, unzip=unzip)
    s.start()
    got, _ = s.run(rows)
    s.close()
    assert np.array_equal(_bits(got), _bits(_replay(work, sil_inputs, "float")[0][:100]))
    # a build with the wrong precision is refused at compile time
    p = subprocess.run([cc, "-std=c99", "-fsyntax-only", "-I.", "-DTSG_FAST_POW", "paper_case1_fmu.c"],
                       cwd=unzip / "sources", capture_output=True, text=True)
    assert p.returncode != 0 and "libm powers" in p.stderr


def test_the_outputs_u_follow_the_headers_nu(tmp_path, case1):
    """u1..u<nu> from the header's TSG_<NAME>_NU (4 when the macro is missing)."""
    from tsgyro_rt.export import header_text, read_header

    text = header_text(case1)
    (tmp_path / "four.h").write_text(text, encoding="utf-8")
    assert read_header(tmp_path / "four.h").nu == 4
    (tmp_path / "none.h").write_text("\n".join(ln for ln in text.splitlines() if "_NU " not in ln) + "\n",
                                     encoding="utf-8")
    assert read_header(tmp_path / "none.h").nu == 4
    (tmp_path / "two.h").write_text(text.replace("_NU 4", "_NU 2"), encoding="utf-8")
    assert read_header(tmp_path / "two.h").nu == 2
    md = tmp_path / "nu2"
    md.mkdir()
    (md / "modelDescription.xml").write_text(model_description("paper_case1", 1e-5, 2, "{x}", "paper_case1_fmu.c",
                                                               "double", False), encoding="utf-8")
    assert validate_fmu(str(md)) == []
    desc = read_model_description(str(md))
    assert [v.name for v in desc.modelVariables if v.causality == "output"] == \
        ["u1", "u2", *OUTPUTS[4:], "status"]
    assert [v.name for v in variables(4)][10:14] == ["u1", "u2", "u3", "u4"]


def _cli_error(argv: list[str], capsys) -> str:
    try:
        code = main(argv)
    except SystemExit as exc:  # a usage error (argparse)
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("tsgyro-rt: error: ")
    return err


def test_bad_command_lines_are_one_line_errors_with_nothing_written(tmp_path, capsys):
    assert "end in .fmu" in _cli_error(["fmu", str(DESIGN), "--out", str(tmp_path / "x.zip")], capsys)
    design = tmp_path / "d.fmu"
    shutil.copyfile(DESIGN, design)
    before = design.read_bytes()
    assert "overwrite the input" in _cli_error(["fmu", str(design), "--out", str(design)], capsys)
    assert design.read_bytes() == before
    (tmp_path / "afile").write_text("x", encoding="utf-8")
    assert "is a file, not a folder" in _cli_error(["fmu", str(DESIGN), "--out", str(tmp_path / "afile" / "x.fmu")],
                                                   capsys)
    (tmp_path / "dir.fmu").mkdir()
    assert "is a folder" in _cli_error(["fmu", str(DESIGN), "--out", str(tmp_path / "dir.fmu")], capsys)
    assert "precision" in _cli_error(["fmu", str(DESIGN), "--out", str(tmp_path / "y.fmu"), "--precision", "half"],
                                     capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "d.fmu", "dir.fmu"]
    assert list((tmp_path / "dir.fmu").iterdir()) == []


def test_an_fmu_of_a_two_input_header_has_u1_u2_only(work, sil_inputs, case1, monkeypatch, tmp_path):
    """The wrapper and the model description take nu from the header: a header with NU 2 gives u1, u2."""
    import tsgyro_rt.fmu as fmu_mod
    from tsgyro_rt.export import header_text

    monkeypatch.setattr(fmu_mod, "header_text", lambda result: header_text(result).replace("_NU 4", "_NU 2"))
    b = fmu_members(case1, "double", False)
    assert b.nu == 2
    path = tmp_path / "paper_case1.fmu"
    path.write_bytes(fmu_mod.fmu_archive(b.members))
    assert validate_fmu(str(path)) == []
    s = Slave(path)
    assert [v.name for v in s.md.modelVariables if v.causality == "output"][:3] == ["u1", "u2", "xhat1"]
    s.start()
    rows = _inputs(sil_inputs)[:50]
    u = [s.step(k, row)[0][:2] for k, row in enumerate(rows)]
    with pytest.raises(FMICallException):
        s.fmu.getReal([12])  # u3 is not a variable of this FMU
    s.close()
    assert np.array_equal(_bits(np.array(u)), _bits(_replay(work, sil_inputs, "double")[0][:50, :2]))


@pytest.mark.parametrize("name", ["fmi2Functions", "FMI2FunctionTypes", "fmi2typesplatform"])
def test_a_design_named_like_a_file_of_the_fmu_is_refused(tmp_path, capsys, monkeypatch, name):
    """<name>.h would replace an FMI header in sources/ (on a case-insensitive file system too): exit 2 before
    the synthesis, naming the design, the file and what to do; nothing written."""
    import tsgyro_rt.synth
    from tsgyro_rt.fmu import source_files

    design = tmp_path / f"{name}.toml"
    design.write_text(DESIGN.read_text(encoding="utf-8").replace('name = "paper_case1"', f'name = "{name}"'),
                      encoding="utf-8")

    def no_synthesis(*args, **kwargs):  # noqa: ANN002, ANN003
        raise AssertionError("the name is checked before the synthesis")

    monkeypatch.setattr(tsgyro_rt.synth, "synthesize", no_synthesis)
    err = _cli_error(["fmu", str(design), "--out", str(tmp_path / "x.fmu")], capsys)
    assert str(design) in err and f"design name {name!r}" in err and f"sources/{name}.h would replace" in err
    assert "rename the design" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == [design.name]
    with pytest.raises(InputError, match="would replace sources/fmi2"):
        source_files(name, True)
    # every other file name of an FMU is distinct from the others, case aside
    files = source_files("paper_case1", True)
    assert len({f.lower() for f in files}) == len(files) == 11


def test_cc_may_be_a_command_with_arguments(case1, monkeypatch):
    """CC="ccache gcc" style: the FMU's binary is built with it; a CC that is not found says which."""
    from tsgyro_rt.errors import BuildError

    if shutil.which("env") is None or shutil.which("gcc") is None:
        pytest.skip("env or gcc not installed")
    monkeypatch.setenv("CC", "env gcc")
    b = fmu_members(case1, "double", False)
    assert b.platform is None or b.members[f"binaries/{b.platform}/paper_case1.so"][:4] == b"\x7fELF"
    monkeypatch.setenv("CC", "no-such-cc --flag")
    with pytest.raises(BuildError, match=r"\$CC 'no-such-cc --flag': no-such-cc is not found on PATH"):
        fmu_members(case1, "double", False)
