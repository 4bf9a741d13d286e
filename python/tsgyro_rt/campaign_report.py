"""A campaign's report: the summary (yield, Wilson interval, quantiles), report.txt, the figures, the worst runs.

Pure functions of the rows (column -> numpy array, as :func:`tsgyro_rt.campaign.read_rows`
gives them) and the campaign; :mod:`tsgyro_rt.campaign` writes their results.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .campaign import Campaign

#: Number of worst runs written as scenario files.
WORST = 5
#: Quantiles of summary.json (percent).
QUANTILES = (0, 50, 95, 99, 100)
#: Two-sided 95 % normal quantile of the Wilson interval.
Z95 = 1.959963984540054


def wilson(passed: int, n: int, z: float = Z95) -> list[float] | None:
    """Wilson score interval of a proportion ``passed / n`` (None for n = 0).

    ``(p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)``.
    """
    if n <= 0:
        return None
    if passed == 0 or passed == n:  # the bound at 0 or 1 is exact (the formula leaves a rounding error)
        bound = (z * z / n) / (1.0 + z * z / n)
        return [0.0, bound] if passed == 0 else [1.0 - bound, 1.0]
    p = passed / n
    den = 1.0 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return [max(0.0, mid - half), min(1.0, mid + half)]


def _quantiles(cols: dict[str, np.ndarray], camp: Campaign) -> dict[str, dict[str, float] | None]:
    """Quantiles of each metric over the runs without error that have a (finite or infinite) value."""
    ok = np.array([e is None for e in cols["error"]], dtype=bool)
    out: dict[str, dict[str, float] | None] = {}
    for c in camp.metric_columns:
        v = np.asarray(cols[c][ok], dtype=float)
        v = v[~np.isnan(v)]
        out[c] = {str(q): float(x) for q, x in zip(QUANTILES, np.percentile(v, QUANTILES))} if v.size else None
    return out


def _quantile_runs(cols: dict[str, np.ndarray], camp: Campaign) -> dict[str, int]:
    """Runs behind each metric's quantiles: the runs without error whose value is not null or NaN
    (a settling time is null where the run never settles, so fewer runs than completed)."""
    ok = np.array([e is None for e in cols["error"]], dtype=bool)
    return {c: int(np.sum(~np.isnan(np.asarray(cols[c][ok], dtype=float)))) for c in camp.metric_columns}


def summarize(cols: dict[str, np.ndarray], camp: Campaign, failed: list[dict[str, Any]], wall_s: float,
              workers: int, instance_steps: int) -> dict[str, Any]:
    """summary.json: runs, passed, failed_chunks, yield, yield_ci95, instance_steps_per_s, wall_s, workers,
    quantiles (and the campaign's name, total runs, errors)."""
    n = int(len(cols["run"]))
    passed = int(np.sum(cols["pass"])) if n else 0
    return {
        "name": camp.name,
        "runs": n,
        "runs_total": camp.runs,
        "passed": passed,
        "errors": int(sum(e is not None for e in cols["error"])),
        "failed_chunks": failed,
        "yield": passed / n if n else None,
        "yield_ci95": wilson(passed, n),
        "instance_steps_per_s": instance_steps / wall_s if wall_s > 0 else None,
        "wall_s": wall_s,
        "workers": workers,
        "spec": {"after": camp.after, **camp.spec},
        "quantiles": _quantiles(cols, camp),
        "quantile_runs": _quantile_runs(cols, camp),
    }


def _g(x: Any) -> str:
    return "-" if x is None else f"{x:.4g}"


def report_text(summary: dict[str, Any]) -> str:
    """report.txt: the summary as a table."""
    ci = summary["yield_ci95"]
    lines = [f"campaign {summary['name']}",
             f"  runs completed   {summary['runs']} of {summary['runs_total']}"
             + (f" ({summary['errors']} invalid samples)" if summary["errors"] else ""),
             f"  passed           {summary['passed']}",
             f"  yield            {_g(summary['yield'])}   95 % CI (Wilson) "
             + ("-" if ci is None else f"[{ci[0]:.4g}, {ci[1]:.4g}]"),
             f"  failed chunks    {len(summary['failed_chunks'])}"
             + "".join(f"\n    chunk {f['chunk']} (runs {f['runs'][0]}..{f['runs'][1]}): {f['error']}"
                       for f in summary["failed_chunks"]),
             f"  wall time        {summary['wall_s']:.3g} s on {summary['workers']} worker{'' if summary['workers'] == 1 else 's'}, "
             f"{_g(summary['instance_steps_per_s'])} instance-steps/s",
             "  spec             " + ", ".join(f"{k} <= {v:g}" if k != "after" else f"after {v:g}"
                                               for k, v in summary["spec"].items()),
             "", f"  {'metric':22s}" + "".join(f"{'p' + str(q):>12s}" for q in QUANTILES) + f"{'runs':>8s}"]
    counts = summary.get("quantile_runs", {})
    for k, q in summary["quantiles"].items():
        n = f"{counts[k]:>8d}" if k in counts else ""
        lines.append(f"  {k:22s}" + ("".join(f"{_g(q[str(p)]):>12s}" for p in QUANTILES) + n if q
                                      else f"{'(no value)':>12s}"))
    return "\n".join(lines) + "\n"


def _file_name(col: str) -> str:
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in col).strip("_")


#: Figures clip magnitudes to this range (finite differences, positive on a log axis): they are qualitative.
PLOT_MAX = 1e150
PLOT_MIN = 1e-150


def _plottable(v: np.ndarray) -> np.ndarray:
    """Values for a figure: finite ones clipped to +-PLOT_MAX and nonzero magnitudes to >= PLOT_MIN (matplotlib's
    limits and transforms overflow, warn and may fail with extreme ones); NaN and infinities stay."""
    v = np.asarray(v, dtype=float).copy()
    fin = np.isfinite(v)
    v[fin] = np.clip(v[fin], -PLOT_MAX, PLOT_MAX)
    tiny = fin & (v != 0) & (np.abs(v) < PLOT_MIN)
    v[tiny] = np.copysign(PLOT_MIN, v[tiny])
    return v


def write_figures(cols: dict[str, np.ndarray], camp: Campaign, folder: Path, stage: Any) -> list[str]:
    """The figures (:func:`_write_figures`), with no warning of numpy or matplotlib reaching stderr: their
    data are clipped (:func:`_plottable`), and a RuntimeWarning or UserWarning left is not shown."""
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        warnings.simplefilter("ignore", UserWarning)
        return _write_figures(cols, camp, folder, stage)


def _write_figures(cols: dict[str, np.ndarray], camp: Campaign, folder: Path, stage: Any) -> list[str]:
    """Histograms of the key metrics, ``true_position_max`` against each varied parameter (pass/fail
    colour) and the yield against each parameter in bins, as PNG files in ``folder``.

    Returns
    -------
    list of str
        The file names.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names: list[str] = []
    ok = np.array([e is None for e in cols["error"]], dtype=bool)
    passed = np.asarray(cols["pass"], dtype=bool)

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        fig.savefig(stage.path(folder / name), format="png", dpi=90)
        plt.close(fig)
        names.append(name)

    s = "sigma" if camp.force else "s"
    key = ["true_position_max", f"{s}_settling[0]", f"{s}_settling[1]", "status_errors"]
    fig, axes = plt.subplots(1, len(key), figsize=(4 * len(key), 3.2))
    for ax, c in zip(axes, key):
        v = _plottable(np.asarray(cols[c][ok], dtype=float))
        v = v[np.isfinite(v)]
        ax.hist(v, bins=30 if v.size else 1, color="tab:blue")
        if c in camp.spec:
            ax.axvline(camp.spec[c], color="tab:red", ls="--", label="spec")
            ax.legend()
        ax.set_title(c)
        ax.set_ylabel("runs")
    save(fig, "histograms.png")
    y = _plottable(np.asarray(cols["true_position_max"], dtype=float))
    for c in camp.param_columns:
        x = cols[c]
        if x.dtype == object or x.dtype == bool:  # a string or boolean key: one bin per value
            labels = sorted({str(v) for v in x})
            xi = np.array([labels.index(str(v)) for v in x], dtype=float)
        else:
            labels, xi = [], _plottable(np.asarray(x, dtype=float))
        fig, ax = plt.subplots(figsize=(5, 3.5))
        for mask, colour, lab in ((passed, "tab:green", "pass"), (~passed, "tab:red", "fail")):
            ax.scatter(xi[mask], np.where(ok[mask], y[mask], np.nan), s=8, c=colour, label=lab)
        if "true_position_max" in camp.spec:
            ax.axhline(camp.spec["true_position_max"], color="tab:red", ls="--", lw=1, label="spec")
        if labels:
            ax.set_xticks(range(len(labels)), labels)
        if np.any(y[ok] > 0):
            ax.set_yscale("log")
        ax.set_xlabel(c)
        ax.set_ylabel("true_position_max")
        ax.legend()
        save(fig, f"true_position_max_vs_{_file_name(c)}.png")
        fig, ax = plt.subplots(figsize=(5, 3.5))
        if labels:
            centres, edges = np.arange(len(labels), dtype=float), np.arange(len(labels) + 1) - 0.5
        else:
            lo, hi = (float(np.min(xi)), float(np.max(xi))) if xi.size else (0.0, 1.0)
            edges = np.linspace(lo, hi if hi > lo else lo + 1.0, 11)
            centres = (edges[:-1] + edges[1:]) / 2
        b = np.clip(np.searchsorted(edges, xi, side="right") - 1, 0, len(centres) - 1)
        cnt = np.bincount(b, minlength=len(centres))
        yl = np.bincount(b, weights=passed.astype(float), minlength=len(centres)) / np.maximum(cnt, 1)
        ax.bar(centres, np.where(cnt > 0, yl, np.nan), width=(edges[1] - edges[0]) * 0.9, color="tab:blue")
        for xc, yc, n in zip(centres, yl, cnt):
            if n:
                ax.text(xc, yc + 0.02, str(int(n)), ha="center", fontsize=7)  # runs in the bin
        if labels:
            ax.set_xticks(range(len(labels)), labels)
        ax.set_ylim(0, 1.1)
        ax.set_title("yield per bin (runs above the bars)", fontsize=9)
        ax.set_xlabel(c)
        ax.set_ylabel("yield")
        save(fig, f"yield_vs_{_file_name(c)}.png")
    return names


def worst_runs(cols: dict[str, np.ndarray], count: int = WORST) -> list[int]:
    """The runs with the largest ``true_position_max`` (NaN first: a run that blew up), invalid samples left out."""
    ok = np.array([e is None for e in cols["error"]], dtype=bool)
    runs = np.asarray(cols["run"])[ok]
    y = np.asarray(cols["true_position_max"], dtype=float)[ok]
    key = np.where(np.isnan(y), np.inf, y)
    order = np.lexsort((runs, -key))  # largest first, ties by run
    return [int(runs[i]) for i in order[:count]]


__all__ = ["WORST", "QUANTILES", "Z95", "wilson", "summarize", "report_text", "write_figures", "worst_runs"]
