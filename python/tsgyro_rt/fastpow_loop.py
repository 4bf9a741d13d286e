"""The fast float powers in the closed loop: libm ``|s|^alpha`` against ``-DTSG_FAST_POW`` in the SIL.

:func:`closed_loop_compare` runs one scenario twice in the software-in-the-loop harness
(the compiled C step around the nonlinear plant), once with the core's libm powers and
once with the fast path of ``csrc/tsg_fastmath.c`` (:mod:`tsgyro_rt.fastmath`), and
returns what a firmware engineer asks of the change: settling time, residual bands,
and the largest differences of u and X. ``python -m tsgyro_rt.fastpow_loop`` prints it
for paper case 1, in the float and the double core.

Settling times follow :func:`tsgyro_rt.metrics.settling`: NaN counts as outside the
band, and a signal that ends outside it has settled never (None).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["LoopComparison", "closed_loop_compare", "main"]


@dataclass(frozen=True)
class LoopComparison:
    """The float core with libm powers vs with ``-DTSG_FAST_POW``, in the same SIL closed loop.

    Attributes
    ----------
    steps : int
    h : float
    t_e1_exact, t_e1_fast : float or None
        Settling time of s_1 into |s_1| <= 1e-6 (None if not settled).
    s_final_exact, s_final_fast : ndarray, shape (4,)
        max |s_j| over the last 10 % of the run.
    err_band_exact, err_band_fast : ndarray, shape (4,)
        max |X_r - X|_j over the last 10 % of the run.
    max_du : float
        Largest |u_fast - u_exact| over the run.
    max_dx : ndarray, shape (4,)
        Largest |X_fast - X_exact| per state over the run.
    s_variation : ndarray, shape (4,)
        sum_k |s_(k+1) - s_k| of the exact run, which is sum_k h |g_k| (g the switching
        term) because the discrete law gives s_(k+1) = s_k - h g_k: the impulse of the
        switching term, which a relative error e of the powers perturbs by at most e times.
    """

    steps: int
    h: float
    t_e1_exact: float | None
    t_e1_fast: float | None
    s_final_exact: np.ndarray
    s_final_fast: np.ndarray
    err_band_exact: np.ndarray
    err_band_fast: np.ndarray
    max_du: float
    max_dx: np.ndarray
    s_variation: np.ndarray


def closed_loop_compare(scenario: str = "paper_case1", duration: float = 0.3,
                        precision: str = "float") -> LoopComparison:
    """Run a SIL scenario with the core's libm powers and with ``-DTSG_FAST_POW``, and compare.

    Both runs execute the compiled C step (compiled with the scenario's header), so
    this is the closed loop a firmware build would see.

    Parameters
    ----------
    scenario : str
        Built-in scenario name or scenario file.
    duration : float
        Model time (0.3 = 30,000 steps at h = 1e-5).
    precision : {"float", "double"}

    Returns
    -------
    LoopComparison
    """
    from dataclasses import replace

    from . import sil
    from .metrics import settling
    from .scenario import load_scenario

    sc = replace(load_scenario(scenario), precision=precision)
    ra = sil.run(replace(sc, fast_pow=False), duration=duration)
    rb = sil.run(replace(sc, fast_pow=True), duration=duration)
    n = len(ra.t)
    tail = slice(n - max(1, n // 10), n)
    sa, sb = ra.Xr - ra.Xhat, rb.Xr - rb.Xhat
    ea, eb = ra.Xr - ra.X, rb.Xr - rb.X
    return LoopComparison(
        steps=n, h=ra.h,
        t_e1_exact=settling(ra.t, sa[:, 0], 1e-6)[0], t_e1_fast=settling(rb.t, sb[:, 0], 1e-6)[0],
        s_final_exact=np.max(np.abs(sa[tail]), axis=0), s_final_fast=np.max(np.abs(sb[tail]), axis=0),
        err_band_exact=np.max(np.abs(ea[tail]), axis=0), err_band_fast=np.max(np.abs(eb[tail]), axis=0),
        max_du=float(np.max(np.abs(ra.u - rb.u))),
        max_dx=np.max(np.abs(ra.X - rb.X), axis=0),
        s_variation=np.sum(np.abs(np.diff(sa, axis=0)), axis=0),
    )


def main() -> None:  # pragma: no cover - report printer
    """Print the closed-loop comparison for paper case 1, float and double core."""

    def fmt(t: float | None) -> str:
        return "not settled" if t is None else f"{t:.6g}"

    for prec in ("float", "double"):
        c = closed_loop_compare("paper_case1", 0.3, prec)
        print(f"SIL closed loop, paper case 1, {c.steps} steps, {prec} core: libm powers vs TSG_FAST_POW:")
        print(f"  T_e1 {fmt(c.t_e1_exact)} vs {fmt(c.t_e1_fast)}  (h = {c.h:g})")
        print(f"  max|s| last 10 %  {np.array2string(c.s_final_exact, precision=3)} vs "
              f"{np.array2string(c.s_final_fast, precision=3)}")
        print(f"  max|X_r - X| last 10 %  {np.array2string(c.err_band_exact, precision=4)} vs "
              f"{np.array2string(c.err_band_fast, precision=4)}")
        print(f"  max|du| {c.max_du:.3g}   max|dX| {np.array2string(c.max_dx, precision=3)}")


if __name__ == "__main__":  # pragma: no cover
    main()
