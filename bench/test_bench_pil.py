"""Benchmark: processor-in-the-loop throughput on the emulated Cortex-M4F (not a test; `make bench`).

Closed-loop steps per second with full cycle accounting (the native block hook of
csrc/host/tsg_pil_host.c), against the open-loop emulation of `bench --target` with Python
block hooks (target.emulate) over the same number of steps. Each round times
PilSession.execute alone (emulator, plant, metrics, traces); the session (image load and
reset) is made outside the timing. extra_info["steps_per_s"] is steps / median round.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tsgyro_rt import pil, sil, target
from tsgyro_rt.scenario import load_scenario

STEPS_DURATION = 0.2  # 20,000 closed-loop steps of paper case 1 per round


def _setup(duration: float = STEPS_DURATION) -> sil.SilSetup:
    sc, _ = pil.pil_scenario(load_scenario("paper_case1"))
    return sil.prepare(sc, duration=duration)


def _per_s(benchmark: Any, steps: int) -> float | None:
    """Steps per second of the median round (None under --benchmark-disable: no statistics)."""
    stats = getattr(benchmark, "stats", None)
    return steps / stats.stats.median if stats is not None else None


def _bench_pil(benchmark: Any, specialized: bool) -> None:
    setup = _setup()
    image = pil.build_image(setup, specialized)  # the cross build, once
    loop_hz = 1.0 / (setup.h * setup.time_scale)
    sessions: list[pil.PilSession] = []

    def fresh() -> tuple[tuple[Any, ...], dict[str, Any]]:
        s = pil.PilSession(image, setup.steps, np.asarray(setup.scenario.xhat0), pil.DEFAULT_MHZ, loop_hz)
        sessions.append(s)
        return (s, _setup()), {}

    run = benchmark.pedantic(lambda s, st: s.execute(st), setup=fresh, rounds=5, iterations=1)
    res = sessions[-1].result()
    benchmark.extra_info.update({
        "steps": run.steps,
        "steps_per_s": _per_s(benchmark, run.steps),
        "c_loop_steps_per_s_last": run.time_split["c_loop_steps_per_s"],
        "target_us_per_step_last": run.time_split["step_s"] / run.steps * 1e6,
        "cycles_median": res.metrics_block()["cycles_median"],  # of every step (res.cycles: the kept rows)
        "cycles_max": res.metrics_block()["cycles_max"],
        "stack_bytes_measured": res.stack_bytes_measured,
    })


def test_pil_closed_loop_throughput(benchmark):
    """The generic step on the target."""
    _bench_pil(benchmark, False)


def test_pil_closed_loop_throughput_specialized(benchmark):
    """The design-specialized step on the target."""
    _bench_pil(benchmark, True)


def test_open_loop_emulation_with_python_hooks(benchmark):
    """The reference point: target.emulate over a recorded trace (Python block hooks), same step count."""
    build = target.cross_build()
    dis = target.disassemble(build.elf, target.CROSS + "objdump")
    Y, R, V, x0 = target.header_trace(20_000)
    emu = benchmark.pedantic(target.emulate, args=(build.elf, Y, R, V, x0), kwargs={"dis": dis}, rounds=3,
                             iterations=1)
    benchmark.extra_info.update({"steps": len(emu.cycles),
                                 "steps_per_s": _per_s(benchmark, len(emu.cycles))})
