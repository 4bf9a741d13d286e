"""Many closed loops of one controller in one C call: the batched SIL loop behind ``sil`` and campaigns.

:func:`run_batch` runs K scenarios that share a controller (design, header, DOB,
precision, fast powers) and their run length in the C loop ``tsg_sil_batch_run``
(csrc/host/tsg_sil.c): the K loops advance together, per instance in a struct of
arrays (plant coefficients and state, sensor and noise streams, x0 and xhat0), the
time signals (reference, sine and step disturbances) evaluated once per step for
all of them, the metrics accumulated online; no Python runs inside a call. A run
of the batch equals ``sil.run`` of its scenario bit for bit (``sil`` is the same loop
with K = 1); only the step times, measurements of the host, differ.

The scenarios are grouped by what one call shares (:func:`tsgyro_rt.sil.signals_key`:
reference, sine and step terms, fault steps, quantization, delay, limits, fault path,
plant input, number of noise terms); a campaign that varies only the plant, the
initial states, the noise levels and the seeds is one group, K = the chunk's runs.

Step timing is sampled: the clock is read around the controller step of every
:data:`TIMING_EVERY`-th step only (k % N == 0), so ``step_ns`` and ``deadline_misses``
are over those steps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .design import Design, load_design_cached
from .errors import TsgError
from .model import Coefficients, coefficients
from .scenario import Scenario
from .sil import CHUNK, BatchLoop, build_controller, check_scenario, loop_period, signals_key, steps_of

#: The clock is read around every TIMING_EVERY-th controller step of a batch (docs/performance.md: the cost).
TIMING_EVERY = 64

#: Scenario fields that must be equal across a batch: they make the controller.
LANES = 8
"""Instances the C loop integrates side by side (``TSG_SIL_LANES``): a batch of a multiple of it pads nothing."""
CONTROLLER_KEYS = ("design", "header", "step", "dob", "precision", "fast_pow")


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, Path) and isinstance(b, Path):
        return a == b or a.resolve() == b.resolve()
    return bool(a == b)


def check_shared(scenarios: Sequence[Scenario], duration: float | None = None) -> None:
    """Refuse a batch whose scenarios do not share the controller, the run length or the substeps.

    Raises
    ------
    TsgError
        Naming the scenario and the key that differs from the first scenario's.
    """
    if not scenarios:
        raise TsgError("run_batch: no scenarios")
    first = scenarios[0]
    for sc in scenarios[1:]:
        for key in CONTROLLER_KEYS + (("duration",) if duration is None else ()) + ("substeps",):
            a, b = getattr(first, key), getattr(sc, key)
            if not _same(a, b):
                raise TsgError(f"{sc.source}: {key} = {b!r} differs from the first scenario's ({a!r}); the runs of a "
                               "batch share one controller and one run length")


def run_batch(scenarios: Sequence[Scenario], duration: float | None = None, after: float = 0.0,
              timing_every: int = TIMING_EVERY, designs: dict[Path, Design] | None = None,
              lean: bool = False, lanes: bool = True) -> list[dict[str, Any]]:
    """Run K scenarios of one controller in the batched C loop.

    Parameters
    ----------
    scenarios : sequence of Scenario
        Same ``design``, ``header``, ``dob``, ``precision``, ``fast_pow``, duration and substeps.
    duration : float, optional
        Overrides the scenarios' duration (model time).
    after : float
        Start of the window of ``true_error_after_max`` (model time).
    timing_every : int
        The clock is read around every N-th step (default :data:`TIMING_EVERY`).
    designs : dict, optional
        The caller's cache of loaded designs by path (:func:`~tsgyro_rt.design.load_design_cached`):
        a campaign's chunk reads its design once for its scenarios and this call.
    lean : bool
        Accumulate only the metrics of a campaign's columns: each dict then holds the keys
        of :meth:`~tsgyro_rt.metrics.OnlineMetrics.campaign_result` (``s`` or ``sigma`` with
        ``settling_time`` only, ``dob_error_rms``, ``control`` with ``rms`` only, ``step_ns``
        with ``median`` and ``max``, ``budget_ns``, ``deadline_misses``, ``status_counts``),
        with the same values as the full metrics, plus ``true_error_after_max`` and ``error``.
    lanes : bool
        Step blocks of 8 instances at once with the specialized step's ``tsg_step_lanes()``
        (scenarios with a ``step``; the steps that are not timed): the same bits as one
        instance at a time, which False forces.

    Returns
    -------
    list of dict
        One per scenario, in order: the keys of ``SilRun.online`` of ``sil.run`` of that
        scenario (``duration, steps, s, true_error, estimation_error, dob_error_rms,
        dob_error_max, control, step_ns, budget_ns, deadline_misses, status_counts``,
        ``sigma`` for a force design), ``true_error_after_max`` (4 floats: max over the
        steps k with k h >= after of |X_r - X|, NaN with a NaN there or no step there)
        and ``error`` (None).

    Raises
    ------
    TsgError
        Scenarios that do not share the controller (the key named), a controller that
        cannot be built, a bad duration, ``timing_every < 1``, or a scenario the loop
        cannot run (see :func:`tsgyro_rt.sil.check_scenario`).
    """
    check_shared(scenarios, duration)
    if not (isinstance(timing_every, int) and timing_every >= 1):
        raise TsgError(f"timing_every must be a whole number >= 1, got {timing_every!r}")
    if not (isinstance(after, (int, float)) and math.isfinite(after)):
        raise TsgError(f"after must be a finite number, got {after!r}")
    first = scenarios[0]
    ctl, _, time_scale = build_controller(first, designs)
    h = loop_period(first)
    steps = steps_of(first.duration if duration is None else duration, h)
    coefs: dict[Path, Coefficients] = {}
    members: list[tuple[Scenario, Coefficients]] = []
    for sc in scenarios:
        check_scenario(sc, ctl.nu)
        if sc.design not in coefs:
            coefs[sc.design] = coefficients(load_design_cached(sc.design, designs).plant)
        members.append((sc, coefs[sc.design].scaled(sc.plant_uncertainty)))
    core = ctl.binding
    lam = np.asarray(ctl.params.lam, dtype=float) if ctl.nu == 2 else None
    groups: dict[tuple[Any, ...], list[int]] = {}
    for i, (sc, _) in enumerate(members):
        groups.setdefault(signals_key(sc, steps), []).append(i)
    out: list[dict[str, Any] | None] = [None] * len(members)
    for idx in groups.values():
        insts = core.ffi.new("tsg_instance_t[]", len(idx))
        ptrs = []
        for j, i in enumerate(idx):
            p = insts + j
            st = core.lib.tsg_init(p, core.params)
            x0 = core.ffi.new("tsg_real_t[4]", [float(v) for v in np.asarray(members[i][0].xhat0, dtype=core.dtype)])
            st |= core.lib.tsg_reset(p, x0)
            if st != 0:
                raise TsgError(f"{members[i][0].source}: the controller refuses xhat0 (status 0x{st:04x})")
            ptrs.append(p)
        loop = BatchLoop(core, [members[i] for i in idx], ptrs, h, time_scale, steps, ctl.nu, lam,
                     timing_every=timing_every, after=after, lean=lean, lanes=lanes)
        for k0 in range(0, steps, CHUNK):
            loop.run(min(CHUNK, steps - k0))
        for j, i in enumerate(idx):
            out[i] = {**loop.online(j), "true_error_after_max": loop.after_max_of(j), "error": None}
    return [o for o in out if o is not None]


__all__ = ["TIMING_EVERY", "LANES", "CONTROLLER_KEYS", "check_shared", "run_batch"]
