"""pytest-benchmark timings of one control step, the C loop, the numpy reference and the LMI synthesis.

Run with `make bench` (writes out/bench.json). Speed is reported here, never asserted.
The SIL closed-loop throughput benchmark belongs to the SIL harness.
"""

from __future__ import annotations

import pytest

from tsgyro_rt import bench
from tsgyro_rt.controller import Controller
from tsgyro_rt.reference import ReferenceController

from conftest import GAINS


def _controller(params, precision: str, kind: str) -> Controller:
    """The generic step (install-time module) or the specialized gains/paper_case1_step.c."""
    if kind == "specialized":
        return Controller.from_header(GAINS / "paper_case1.h", precision=precision, step=GAINS / "paper_case1_step.c")
    return Controller(params, precision=precision)


@pytest.mark.parametrize("kind", ["generic", "specialized"])
@pytest.mark.parametrize("precision", ["double", "float"])
def test_one_step_via_cffi(benchmark, params, trace, precision, kind):
    """One lib.tsg_step call from Python on preallocated cffi arrays (the cffi call cost included)."""
    ctl = _controller(params, precision, kind)
    ctl.reset(trace.xhat0)
    ffi, lib = ctl.binding.ffi, ctl.binding.lib
    y = ffi.new("tsg_real_t[2]", list(trace.Y[100]))
    r = ffi.new("tsg_real_t[4]", list(trace.R[100]))
    v = ffi.new("tsg_real_t[4]", list(trace.V[100]))
    u = ffi.new("tsg_real_t[4]")
    inst = ctl.binding.instance
    benchmark(lib.tsg_step, inst, y, r, v, u)


@pytest.mark.parametrize("precision", ["double", "float"])
def test_controller_step(benchmark, params, trace, precision):
    """Controller.step with numpy inputs (conversions and the returned array included)."""
    ctl = Controller(params, precision=precision)
    ctl.reset(trace.xhat0)
    benchmark(ctl.step, trace.Y[100], trace.R[100], trace.V[100])


@pytest.mark.parametrize("kind", ["generic", "specialized"])
@pytest.mark.parametrize("precision", ["double", "float"])
def test_steps_in_the_c_loop(benchmark, params, trace, precision, kind):
    """N steps over the trace in one C loop (tsg_bench_loop); ns/step in extra_info."""
    ctl = _controller(params, precision, kind)
    n = trace.steps
    y, r, v, x0, keep = bench._c_arrays(ctl, trace)
    lib = ctl.binding.lib
    elapsed = benchmark(lib.tsg_bench_loop, ctl.binding.instance, x0, n, y, r, v, n)
    del keep
    benchmark.extra_info["steps"] = n
    benchmark.extra_info["ns_per_step_last_round"] = elapsed / n
    if benchmark.stats is not None:  # None with --benchmark-disable
        benchmark.extra_info["ns_per_step_mean"] = benchmark.stats.stats.mean * 1e9 / n
        benchmark.extra_info["ns_per_step_median"] = benchmark.stats.stats.median * 1e9 / n


def test_numpy_reference_step(benchmark, params, trace):
    """One step of the numpy reference (Python floats, libm through math)."""
    ref = ReferenceController(params)
    ref.reset(trace.xhat0)
    benchmark(ref.step, trace.Y[100], trace.R[100], trace.V[100])


def test_lmi_synthesis_of_the_paper_design(benchmark, design):
    """LMI synthesis and verification of gains/paper_case1.toml (Clarabel)."""
    from tsgyro_rt.synth import synthesize

    result = benchmark.pedantic(synthesize, args=(design,), rounds=3, iterations=1, warmup_rounds=0)
    assert result.L.shape == (4, 4, 2)
