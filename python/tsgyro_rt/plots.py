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


def _stride(n: int) -> int:
    return max(1, int(np.ceil(n / MAX_POINTS)))


def _envelope(t: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Block maxima of |a| so that a reduced log plot hides no peak."""
    k = _stride(len(t))
    m = (len(t) // k) * k
    if k == 1 or m == 0:
        return t, np.abs(a)
    return t[:m:k], np.abs(a[:m]).reshape(-1, k).max(axis=1)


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
        fig.savefig(p if stage is None else stage.path(p), dpi=110, format="png")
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
        ax.plot(t[::k], run.Xr[::k, j], "k-", lw=2.2, label="reference $X_r$")
        ax.plot(t[::k], run.Xhat[::k, j], "C1--", lw=1.4, label="estimate $\\hat X$")
        ax.plot(t[::k], run.X[::k, j], "C0:", lw=1.4, label="true state $X$")

    per_state(states, "reference, estimate and true state (paper Figs. 4-5)", "", "states.png")

    s = run.Xr - run.Xhat
    te = run.Xr - run.X

    def errors(ax, j: int) -> None:  # type: ignore[no-untyped-def]
        ax.plot(t[::k], s[::k, j], "C3-", lw=1.2, label="s = $X_r - \\hat X$ (paper's metric)")
        ax.plot(t[::k], te[::k, j], "C0--", lw=1.0, label="true error $X_r - X$ (dashed; on top of s early on)")

    per_state(errors, "tracking errors (paper Figs. 6, 11)", "tracking error, ", "errors.png")
    sb = run.scenario.s_band

    def errors_log(ax, j: int) -> None:  # type: ignore[no-untyped-def]
        ts, es = _envelope(t, s[:, j])
        tt, et = _envelope(t, te[:, j])
        ax.semilogy(ts, np.maximum(es, 1e-18), "C3-", lw=1.0, label="|s| (block max)")
        ax.semilogy(tt, np.maximum(et, 1e-18), "C0-", lw=1.0, label="|true error| (block max)")
        ax.axhline(sb, color="k", ls="--", lw=0.8, label=f"s band {sb:g}")
        ax.set_ylim(1e-17, None)

    per_state(errors_log, "tracking errors, log scale", "|tracking error|, ", "errors_log.png")

    fig, axs = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for j, ax in enumerate(axs):
        ax.plot(t[::k], run.d[::k, j], "k-", lw=2.0, label="disturbance d")
        ax.plot(t[::k], run.lhat[::k, j], "C2--", lw=1.4, label="DOB estimate $\\hat l$")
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
        ax.plot(t, run.u[:, 0], "C0-", lw=0.8, label="$u_1$ (x force)")
        ax.plot(t, run.u[:, 1], "C1-", lw=0.8, label="$u_2$ (y force)")
        ax.set_title("the two forces (on the velocity rows; force mode, DESIGN.md section 6.2)")
        ax.set_ylabel("force input (model units)")
    else:
        fig, axs = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
        axs[0].plot(t, run.u[:, 2], "C0-", lw=0.8, label="$u_3$ (x force; the paper's $u_1$)")
        axs[0].plot(t, run.u[:, 3], "C1-", lw=0.8, label="$u_4$ (y force; the paper's $u_2$)")
        axs[0].set_title("force inputs u3, u4 (on the velocity rows: the paper's position controls)")
        axs[0].set_ylabel("force input (model units)")
        axs[1].plot(t, run.u[:, 0], "C0-", lw=0.8, label="$u_1$ (the paper's $u_{\\dot x}$)")
        axs[1].plot(t, run.u[:, 1], "C1-", lw=0.8, label="$u_2$ (the paper's $u_{\\dot y}$)")
        axs[1].set_title("inputs u1, u2 on the position rows (the paper's velocity controls)")
        axs[1].set_ylabel("rate input (model units)")
    for ax in axs:
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    axs[-1].set_xlabel("time (model units)")
    fig.suptitle(f"{name}: control inputs" + ("" if run.lam is not None else " (paper Figs. 8-9)"))
    save(fig, "control.png")
    return files


__all__ = ["STATE_NAMES", "MAX_POINTS", "write_figures"]
