"""Benchmark: the batched SIL loop against the single-run loop (not a test; `make bench`).

A 48-run batch of paper case 1, 0.3 model time (30,000 steps per run) at 4 RK4
substeps, one process: the plant's stiffness, damping and coupling spread (normal,
5 % sd), each run its own sensor-noise seed (noise_rms 1e-6). extra_info has the
instance-steps per second of the whole ``run_batch`` call and of the C loop alone,
against ``sil.run`` of one of the runs (the K = 1 loop, every step timed), and the
same batch with the clock around every step (timing_every = 1) to show what the
sampled timing saves, and the same batch on the generic step (the built-in runs the
header's design-specialized step, scenario key ``step``), rounds interleaved.
``test_campaign_loop`` measures what a campaign's chunk runs: the lean metrics and the
step over lanes, each on and off (medians of 7 interleaved rounds).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from tsgyro_rt import batch, sil
from tsgyro_rt.scenario import load_scenario

RUNS = 48
DURATION = 0.3


def campaign_like(runs: int = RUNS, seed: int = 1) -> list:
    """paper_case1 with varied plant coefficients and sensor noise, one seed per run."""
    base = load_scenario("paper_case1")
    rng = np.random.default_rng(seed)
    keys = ("a1", "a2", "b1", "b2", "c1", "c2", "d1", "d2")
    return [dataclasses.replace(base, plant_uncertainty={k: float(rng.normal(0.0, 0.05)) for k in keys},
                                noise_rms=np.array([1e-6, 1e-6]), sensor_seed=i) for i in range(runs)]


def _c_loop_seconds(scs: list, timing_every: int, **kw: Any) -> tuple[float, float]:
    """Wall seconds of run_batch (with keyword arguments ``kw``) and seconds inside the C loop (summed over
    its calls)."""
    c_s = [0.0]
    orig = sil.BatchLoop.run

    def timed_run(self: Any, m: int, trace: Any = None) -> None:
        before = self.b.loop_ns_sum
        orig(self, m, trace)
        c_s[0] += (self.b.loop_ns_sum - before) * 1e-9

    sil.BatchLoop.run = timed_run  # type: ignore[method-assign]
    try:
        t0 = time.perf_counter()
        batch.run_batch(scs, duration=DURATION, timing_every=timing_every, **kw)
        wall = time.perf_counter() - t0
    finally:
        sil.BatchLoop.run = orig  # type: ignore[method-assign]
    return wall, c_s[0]


def test_batch_throughput(benchmark):
    scs = campaign_like()
    batch.run_batch(scs[:2], duration=0.001)  # compile/load the header build outside the timing
    steps = sil.steps_of(DURATION, 1e-5) * RUNS
    benchmark.pedantic(batch.run_batch, args=(scs,), kwargs={"duration": DURATION}, rounds=3, iterations=1)
    generic = [dataclasses.replace(sc, step=None) for sc in scs]
    batch.run_batch(generic[:2], duration=0.001)
    rounds = [(_c_loop_seconds(scs, batch.TIMING_EVERY), _c_loop_seconds(generic, batch.TIMING_EVERY))
              for _ in range(5)]
    wall, c_s = min(r[0] for r in rounds)
    wall_g, c_g = min(r[1] for r in rounds)
    wall1, c1 = min(_c_loop_seconds(scs, 1) for _ in range(3))
    single = min((sil.run(scs[0], duration=DURATION) for _ in range(3)),
                 key=lambda r: r.time_split["loop_wall_s"])
    benchmark.extra_info.update({
        "runs": RUNS, "instance_steps": steps,
        "batch_instance_steps_per_s": steps / wall,
        "batch_c_loop_instance_steps_per_s": steps / c_s,
        "batch_generic_step_instance_steps_per_s": steps / wall_g,
        "batch_generic_step_c_loop_instance_steps_per_s": steps / c_g,
        "batch_timing_every_1_instance_steps_per_s": steps / wall1,
        "batch_timing_every_1_c_loop_instance_steps_per_s": steps / c1,
        "sil_single_run_steps_per_s": single.time_split["steps_per_s"],
        "sil_single_run_c_loop_steps_per_s": single.time_split["c_loop_steps_per_s"],
    })


def test_campaign_loop(benchmark):
    """A campaign's chunk against the full loop: lean metrics (only a campaign's columns) and the step over
    lanes (blocks of 8 instances), the four combinations in interleaved rounds, medians in extra_info."""
    import statistics

    scs = campaign_like()
    batch.run_batch(scs[:8], duration=0.001)
    steps = sil.steps_of(DURATION, 1e-5) * RUNS
    combos = {f"lean_{lean}_lanes_{lanes}": {"lean": lean, "lanes": lanes}
              for lean in (False, True) for lanes in (False, True)}
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in combos}
    for _ in range(7):
        for key, kw in combos.items():
            times[key].append(_c_loop_seconds(scs, batch.TIMING_EVERY, **kw))
    benchmark.pedantic(batch.run_batch, args=(scs,), kwargs={"duration": DURATION, "lean": True}, rounds=3,
                       iterations=1)
    for key, ts in times.items():
        benchmark.extra_info[f"{key}_instance_steps_per_s"] = steps / statistics.median(t[0] for t in ts)
        benchmark.extra_info[f"{key}_c_loop_instance_steps_per_s"] = steps / statistics.median(t[1] for t in ts)
