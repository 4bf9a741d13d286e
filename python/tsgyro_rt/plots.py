"""Figures of a SIL run, after the paper's Figs. 4-11 (matplotlib, Agg backend, PNG)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .sil import SilRun

if TYPE_CHECKING:
    from .export import StagedFiles

STATE_NAMES = ("x", "y", "x dot", "y dot")
#: Points per line above which a trace is reduced (block max of |e| for log plots, stride otherwise).
MAX_POINTS = 20000
#: Largest magnitude drawn on a linear axis and on a log axis (a diverging run is drawn at these bounds;
#: beyond them matplotlib's limits, ticks and transforms overflow: warnings, or an OverflowError).
LINEAR_MAX = 1e300
LOG_MAX = 1e200
LOG_MIN = 1e-18


def _stride(n: int) -> int:
    return max(1, int(np.ceil(n / MAX_POINTS)))


def plottable(a: np.ndarray, limit: float = LINEAR_MAX) -> np.ndarray:
    """``a`` as matplotlib can draw it without a warning: NaN for a non-finite entry, clipped to +-limit."""
    a = np.asarray(a, dtype=float)
    with np.errstate(invalid="ignore"):
        return np.where(np.isfinite(a), np.clip(a, -limit, limit), np.nan)


def _envelope(t: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Block maxima of |a| so that a reduced log plot hides no peak, inside [LOG_MIN, LOG_MAX] (NaN: not finite)."""
    k = _stride(len(t))
    m = (len(t) // k) * k
    e = np.abs(plottable(a, LOG_MAX))
    if k > 1 and m > 0:
        t, e = t[:m:k], e[:m].reshape(-1, k)
        bad = np.isnan(e).all(axis=1)
        e = np.where(bad, np.nan, np.nanmax(np.where(np.isnan(e), -1.0, e), axis=1))
    return t, np.where(np.isnan(e), np.nan, np.maximum(e, LOG_MIN))


def write_figures(run: SilRun, out: Path, stage: StagedFiles | None = None) -> list[Path]:
    """Write the PNG figures of a run into ``out``.

    The figures are drawn from the run's traces, decimated ones included (every
    ``run.trace_every``-th step).

    Parameters
    ----------
    run : SilRun
    out : Path
        Folder (must exist unless ``stage`` is given).
    stage : StagedFiles, optional
        Write each figure to a temporary file of ``stage`` (renamed into ``out`` at its
        commit) instead of into ``out`` directly.

    Returns
    -------
    list of Path
        The files (their final names): states, errors (linear and log), disturbance, control.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = run.t
    k = _stride(len(t))
    name = run.scenario.name
    files: list[Path] = []

    def save(fig, fname: str) -> None:  # type: ignore[no-untyped-def]
        p = out / fname
        fig.tight_layout()
        if stage is None:
            fig.savefig(p, dpi=110, format="png")
        else:
            with stage.open(p, "wb") as fh:  # a failed write names the figure
                fig.savefig(fh, dpi=110, format="png")
        plt.close(fig)
        files.append(p)

    def per_state(draw, title: str, sub: str, fname: str) -> None:  # type: ignore[no-untyped-def]
        """A 2x2 figure, one panel per state; draw(ax, j) plots state j."""
        fig, axs = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
        for j, ax in enumerate(axs.flat):
            draw(ax, j)
            ax.set_title(f"{sub}{STATE_NAMES[j]}")
            ax.grid(alpha=0.3, which="both")
        axs[0, 0].legend(fontsize=8)
        for ax in axs[1]:
            ax.set_xlabel("time (model units)")
        fig.suptitle(f"{name}: {title}")
        save(fig, fname)

    def states(ax, j: int) -> None:  # type: ignore[no-untyped-def]
        ax.plot(t[::k], plottable(run.Xr[::k, j]), "k-", lw=2.2, label="reference $X_r$")
        ax.plot(t[::k], plottable(run.Xhat[::k, j]), "C1--", lw=1.4, label="estimate $\\hat X$")
        ax.plot(t[::k], plottable(run.X[::k, j]), "C0:", lw=1.4, label="true state $X$")

    per_state(states, "reference, estimate and true state (paper Figs. 4-5)", "", "states.png")

    with np.errstate(over="ignore", invalid="ignore"):  # a diverging run: inf - inf is drawn as a gap
        s = run.Xr - run.Xhat
        te = run.Xr - run.X

    def errors(ax, j: int) -> None:  # type: ignore[no-untyped-def]
        ax.plot(t[::k], plottable(s[::k, j]), "C3-", lw=1.2, label="s = $X_r - \\hat X$ (paper's metric)")
        ax.plot(t[::k], plottable(te[::k, j]), "C0--", lw=1.0, label="true error $X_r - X$ (dashed; on top of s early on)")

    per_state(errors, "tracking errors (paper Figs. 6, 11)", "tracking error, ", "errors.png")
    sb = run.scenario.s_band

    def errors_log(ax, j: int) -> None:  # type: ignore[no-untyped-def]
        ts, es = _envelope(t, s[:, j])
        tt, et = _envelope(t, te[:, j])
        ax.semilogy(ts, es, "C3-", lw=1.0, label="|s| (block max)")
        ax.semilogy(tt, et, "C0-", lw=1.0, label="|true error| (block max)")
        ax.axhline(sb, color="k", ls="--", lw=0.8, label=f"s band {sb:g}")
        ax.set_ylim(1e-17, None)

    per_state(errors_log, "tracking errors, log scale", "|tracking error|, ", "errors_log.png")

    fig, axs = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for j, ax in enumerate(axs):
        ax.plot(t[::k], plottable(run.d[::k, j]), "k-", lw=2.0, label="disturbance d")
        ax.plot(t[::k], plottable(run.lhat[::k, j]), "C2--", lw=1.4, label="DOB estimate $\\hat l$")
        ax.set_title(f"disturbance on the {'xy'[j]} axis")
        ax.set_ylabel("force (model units)")
        ax.grid(alpha=0.3)
    axs[0].legend(fontsize=8)
    axs[1].set_xlabel("time (model units)")
    fig.suptitle(f"{name}: tested and estimated disturbances (paper Figs. 7, 10)")
    save(fig, "disturbance.png")

    if run.lam is not None:  # force design: u = the two forces, in columns 0, 1
        fig, ax = plt.subplots(1, 1, figsize=(10, 3.6))
        axs = [ax]
        ax.plot(t, plottable(run.u[:, 0]), "C0-", lw=0.8, label="$u_1$ (x force)")
        ax.plot(t, plottable(run.u[:, 1]), "C1-", lw=0.8, label="$u_2$ (y force)")
        ax.set_title("the two forces (on the velocity rows; force mode, DESIGN.md section 6.2)")
        ax.set_ylabel("force input (model units)")
    else:
        fig, axs = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
        axs[0].plot(t, plottable(run.u[:, 2]), "C0-", lw=0.8, label="$u_3$ (x force; the paper's $u_1$)")
        axs[0].plot(t, plottable(run.u[:, 3]), "C1-", lw=0.8, label="$u_4$ (y force; the paper's $u_2$)")
        axs[0].set_title("force inputs u3, u4 (on the velocity rows: the paper's position controls)")
        axs[0].set_ylabel("force input (model units)")
        axs[1].plot(t, plottable(run.u[:, 0]), "C0-", lw=0.8, label="$u_1$ (the paper's $u_{\\dot x}$)")
        axs[1].plot(t, plottable(run.u[:, 1]), "C1-", lw=0.8, label="$u_2$ (the paper's $u_{\\dot y}$)")
        axs[1].set_title("inputs u1, u2 on the position rows (the paper's velocity controls)")
        axs[1].set_ylabel("rate input (model units)")
    for ax in axs:
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    axs[-1].set_xlabel("time (model units)")
    fig.suptitle(f"{name}: control inputs" + ("" if run.lam is not None else " (paper Figs. 8-9)"))
    save(fig, "control.png")
    return files


__all__ = ["STATE_NAMES", "MAX_POINTS", "LINEAR_MAX", "LOG_MAX", "LOG_MIN", "plottable", "write_figures"]
