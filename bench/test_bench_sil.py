"""Benchmark: SIL closed-loop throughput of paper case 1 (not a test; `make bench`)."""

from __future__ import annotations

from tsgyro_rt import sil
from tsgyro_rt.scenario import load_scenario


def test_sil_closed_loop_throughput(benchmark):
    """0.2 model time = 20,000 closed-loop steps per round; extra_info has steps/s and the time split."""
    sc = load_scenario("paper_case1")
    sil.run(sc, duration=0.01)  # compile/load the header build outside the timing
    result = benchmark.pedantic(sil.run, args=(sc,), kwargs={"duration": 0.2}, rounds=5, iterations=1)
    ts = result.time_split
    n = len(result.t)
    benchmark.extra_info.update({
        "steps": n,
        "steps_per_s_c_loop": ts["c_loop_steps_per_s"],
        "steps_per_s_loop": ts["steps_per_s"],
        "step_ns_per_step": ts["step_s"] / n * 1e9,
        "plant_ns_per_step": ts["plant_s"] / n * 1e9,
        "c_bookkeeping_ns_per_step": ts["c_bookkeeping_s"] / n * 1e9,
        "python_setup_s": ts["python_setup_s"],
    })
