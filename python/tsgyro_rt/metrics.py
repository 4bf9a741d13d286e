"""Metrics of a SIL run: settling, steady-state bands, overshoot, estimation, control, timing.

Two tracking errors are reported and never mixed up:

- ``s = X_r - Xhat``: the paper's metric (its "errors" e1..e4 are these sliding
  variables: reference versus estimate);
- ``true_error = X_r - X``: reference versus the plant's true state.

Definitions (per state j):

- settling time: the time after which |error| stays within the band for the
  rest of the run (0 when it never leaves it; ``None`` when it ends outside);
- band: [min, max] of the signed error after settling (``None`` if never settled);
- final band: [min, max] over the last 10 % of the run (the steady state proper);
- overshoot: the largest excursion past zero to the side opposite to the initial
  error (``max |error|`` when the initial error is 0).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .controller import STATUS_NAMES
from .sil import SilRun


def settling(t: np.ndarray, e: np.ndarray, band: float) -> tuple[float | None, list[float] | None]:
    """Settling time of one error signal and its band after settling.

    Parameters
    ----------
    t : ndarray, (n,)
    e : ndarray, (n,)
    band : float

    Returns
    -------
    settling_time : float or None
    band : [min, max] or None
    """
    out = np.flatnonzero(~(np.abs(e) <= band))  # NaN counts as outside
    if out.size == 0:
        return 0.0, [float(np.min(e)), float(np.max(e))]
    last = int(out[-1])
    if last == len(e) - 1:
        return None, None
    tail = e[last + 1:]
    return float(t[last + 1]), [float(np.min(tail)), float(np.max(tail))]


def overshoot(e: np.ndarray) -> float:
    """Largest excursion past zero opposite to the initial error's sign."""
    e0 = e[0]
    if e0 > 0:
        return float(max(0.0, -np.min(e)))
    if e0 < 0:
        return float(max(0.0, np.max(e)))
    return float(np.max(np.abs(e)))


#: Fraction of the run at its end over which ``final_band`` is taken.
FINAL_FRACTION = 0.1


def _tracking(t: np.ndarray, E: np.ndarray, bands: np.ndarray) -> dict[str, Any]:
    st, bd, ov = [], [], []
    tail = E[int(len(E) * (1 - FINAL_FRACTION)):]
    for j in range(E.shape[1]):
        a, b = settling(t, E[:, j], float(bands[j]))
        st.append(a)
        bd.append(b)
        ov.append(overshoot(E[:, j]))
    return {"band_used": [float(b) for b in bands], "settling_time": st, "band": bd, "overshoot": ov,
            "final_band": [[float(a), float(b)] for a, b in zip(tail.min(axis=0), tail.max(axis=0))],
            "final_abs": [float(abs(x)) for x in E[-1]], "max_abs": [float(x) for x in np.max(np.abs(E), axis=0)]}


def compute(run: SilRun) -> dict[str, Any]:
    """All metrics of a run, JSON-ready.

    Parameters
    ----------
    run : SilRun

    Returns
    -------
    dict
        Keys ``s`` and ``true_error`` (per state: ``band_used``, ``settling_time``,
        ``band``, ``overshoot``, ``final_abs``, ``max_abs``), ``estimation_error``,
        ``dob_error_rms``, ``dob_error_max``, ``control``, ``step_ns``, ``budget_ns``,
        ``deadline_misses``, ``status_counts``, ``time_split`` and run facts.
    """
    sc = run.scenario
    s = run.Xr - run.Xhat
    te = run.Xr - run.X
    s_bands = np.full(4, sc.s_band)
    t_bands = sc.true_band_rel * sc.reference_amplitudes()
    est = run.X - run.Xhat
    de = run.d - run.lhat
    ok = ~np.isnan(est).any(axis=1)
    counts: dict[str, int] = {}
    for bit, name in STATUS_NAMES.items():
        c = int(np.count_nonzero(run.status & bit))
        if c:
            counts[name] = c
    ns = run.step_ns.astype(float)
    budget = run.budget_ns
    return {
        "scenario": sc.name,
        "precision": run.precision,
        "duration": float(len(run.t) * run.h),
        "steps": int(len(run.t)),
        "h": run.h,
        "time_scale": run.time_scale,
        "s": _tracking(run.t, s, s_bands),
        "true_error": _tracking(run.t, te, t_bands),
        "estimation_error": {"rms": np.sqrt(np.mean(est[ok] ** 2, axis=0)).tolist(),
                             "max": np.max(np.abs(est[ok]), axis=0).tolist()},
        "dob_error_rms": np.sqrt(np.mean(de ** 2, axis=0)).tolist(),
        "dob_error_max": np.max(np.abs(de), axis=0).tolist(),
        "control": {"rms": np.sqrt(np.mean(run.u ** 2, axis=0)).tolist(),
                    "total_variation": np.sum(np.abs(np.diff(run.u, axis=0)), axis=0).tolist(),
                    "max_abs": np.max(np.abs(run.u), axis=0).tolist()},
        "step_ns": {"median": float(np.median(ns)), "p99": float(np.percentile(ns, 99)), "max": float(ns.max())},
        "budget_ns": budget,
        "deadline_misses": int(np.count_nonzero(ns > budget)),
        "status_counts": counts,
        "time_split": dict(run.time_split),
    }


def _fmt_t(x: float | None) -> str:
    return "not settled" if x is None else f"{x:.4g}"


def _fmt_band(b: list[float] | None) -> str:
    return "n/a" if b is None else f"[{b[0]:.3e}, {b[1]:.3e}]"


def comparison_table(m: dict[str, Any], paper: dict[str, Any] | None) -> str:
    """The ``metric | this run | paper`` table, each row saying which error it is about.

    ``paper`` is the scenario's ``[paper]`` table: ``settling_time`` (4 numbers or
    strings such as ``"< 0.17"``) and ``band`` (4 pairs), both about s.
    """
    rows = [("metric", "error", "this run", "paper")]
    pst = (paper or {}).get("settling_time")
    pband = (paper or {}).get("band")
    s, te = m["s"], m["true_error"]
    names = ("x", "y", "xdot", "ydot")
    for j in range(4):
        p = "-" if not pst else (pst[j] if isinstance(pst[j], str) else f"{pst[j]:g}")
        rows.append((f"T_e{j + 1} ({names[j]}) settling (|s| <= {s['band_used'][j]:g})", "s = X_r - Xhat",
                     _fmt_t(s["settling_time"][j]), p))
    for j in range(4):
        p = _fmt_band(pband[j]) if pband else "-"
        rows.append((f"e{j + 1} ({names[j]}) band, last 10 % of run", "s = X_r - Xhat",
                     _fmt_band(s["final_band"][j]), p))
    for j in range(4):
        rows.append((f"{names[j]} settling (|e| <= {te['band_used'][j]:.3g})", "true X_r - X",
                     _fmt_t(te["settling_time"][j]), "not reported"))
    for j in range(4):
        rows.append((f"{names[j]} band, last 10 % of run", "true X_r - X", _fmt_band(te["final_band"][j]),
                     "not reported"))
    w = [max(len(r[i]) for r in rows) for i in range(4)]
    out = [" | ".join(c.ljust(w[i]) for i, c in enumerate(r)) for r in rows]
    out.insert(1, "-+-".join("-" * x for x in w))
    return "\n".join(out)


def summary_lines(m: dict[str, Any]) -> list[str]:
    """Short readable summary: estimation, DOB, control, timing, status."""
    ts = m["time_split"]
    lines = [
        "estimation error X - Xhat rms: " + ", ".join(f"{v:.3g}" for v in m["estimation_error"]["rms"]),
        "DOB error d - lhat rms: " + ", ".join(f"{v:.3g}" for v in m["dob_error_rms"])
        + "; max: " + ", ".join(f"{v:.3g}" for v in m["dob_error_max"]),
        "control rms: " + ", ".join(f"{v:.4g}" for v in m["control"]["rms"])
        + "; total variation: " + ", ".join(f"{v:.4g}" for v in m["control"]["total_variation"]),
        f"step time (C, monotonic clock): median {m['step_ns']['median']:.0f} ns, p99 {m['step_ns']['p99']:.0f} ns, "
        f"max {m['step_ns']['max']:.0f} ns; budget {m['budget_ns']:.0f} ns (h * time_scale); "
        f"deadline misses {m['deadline_misses']}",
        "status: " + (", ".join(f"{k} x{v}" for k, v in m["status_counts"].items()) or "all steps clean"),
        f"time: {m['steps']} steps in {ts['loop_wall_s']:.3f} s of loop = {ts['steps_per_s']:,.0f} steps/s "
        f"(step {ts['step_s']:.3f} s, plant {ts['plant_s']:.3f} s, C bookkeeping + clock "
        f"{ts['c_bookkeeping_s']:.3f} s, binding {ts['binding_s']:.4f} s; setup {ts['python_setup_s']:.2f} s)",
    ]
    return lines
