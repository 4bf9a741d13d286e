"""The online metrics' two paths (csrc/host/tsg_sil.c metrics_row): a step without NaN takes branch-free
selects, any other step the general path; both must give numpy's offline metrics, whatever the values."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from tsgyro_rt import metrics, sil
from tsgyro_rt.scenario import load_scenario

SPECIAL = (np.nan, np.inf, -np.inf, 1e308)


def special_run(field: str, col: int, seed: int) -> sil.SilRun:
    """A settled run with special values (NaN, +-inf, huge) in one column of one trace, at a few steps."""
    sc = load_scenario("paper_case1")
    rng = np.random.default_rng(seed)
    n = 400
    Xr = rng.normal(size=(n, 4))
    arrays = {"Xr": Xr, "Xhat": Xr + 1e-8 * rng.normal(size=(n, 4)), "X": Xr + 1e-3 * rng.normal(size=(n, 4)),
              "d": rng.normal(size=(n, 2)), "lhat": rng.normal(size=(n, 2)), "u": 100 * rng.normal(size=(n, 4))}
    rows = rng.choice(np.arange(1, n), size=8, replace=False)
    for j, k in enumerate(rows):
        arrays[field][k, col] = SPECIAL[j % len(SPECIAL)]
    if field == "u":  # +inf and -inf in one step: their sum is NaN without a NaN value
        arrays["u"][rows[0], (col + 1) % 4] = -np.inf
        arrays["u"][rows[0], col] = np.inf
    status = np.zeros(n, dtype=np.uint32)
    step_ns = np.full(n, 100, dtype=np.int64)
    return sil.SilRun(scenario=sc, t=np.arange(n) * 1e-5, y=np.zeros((n, 2)), v=np.zeros((n, 4)),
                      u_applied=arrays["u"], status=status, step_ns=step_ns, h=1e-5, time_scale=1.0,
                      precision="double", **arrays)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy squares the huge values to inf
@pytest.mark.parametrize("field,col", [("Xr", 0), ("Xr", 3), ("X", 1), ("X", 2), ("Xhat", 0), ("Xhat", 3),
                                       ("d", 0), ("lhat", 1), ("u", 0), ("u", 3)])
def test_special_values_in_any_trace_give_the_offline_metrics(field, col):
    run = special_run(field, col, seed=col + 7 * len(field))
    sc = run.scenario
    n = len(run.t)
    acc = metrics.OnlineMetrics(n, run.h, np.full(4, sc.s_band), sc.true_band_rel * sc.reference_amplitudes(),
                                run.budget_ns)
    acc.update(run.Xr, run.X, run.Xhat, run.d, run.lhat, run.u, run.status, run.step_ns)
    on = metrics.compute(dataclasses.replace(run, online=acc.result()))
    off = metrics.compute_offline(run)
    assert json.dumps(on, sort_keys=True) == json.dumps(off, sort_keys=True)  # NaN-aware, to the bit

