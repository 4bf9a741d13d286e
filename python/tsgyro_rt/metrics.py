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
  error (``max |error|`` when the initial error is 0);
- step time: median, p99 (numpy's linear percentile) and max of the C-timed
  step calls. The median and p99 come from a histogram of 1 ns bins up to
  :data:`STEP_NS_CAP` (100 us): they equal numpy's median and percentile of all
  step times exactly whenever the order statistics they need are below the cap;
  one that falls past the cap is reported as the cap (a lower bound), and
  ``over_cap`` counts the steps past it. The max is exact.

A run is evaluated online, chunk by chunk, as it goes (:class:`OnlineMetrics`,
accumulated in C: ``tsg_metrics_update`` in csrc/host/tsg_sil.c), so that long
runs need no full-length array; :func:`compute_offline` evaluates the same
metrics from full-resolution traces, and both give the same numbers (sums are
taken in the order of the run, as numpy sums along axis 0).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from .controller import STATUS_NAMES

if TYPE_CHECKING:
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


#: Upper end of the step-time histogram, ns (1 ns bins); slower steps are counted in ``over_cap``.
STEP_NS_CAP = 100_000

#: Percentile of the step time reported as ``p99``.
P99 = 99


def quantile_from_order(order_stat: Any, n: int, q: float) -> float:
    """numpy's default (linear) quantile from the order statistics of n values.

    Parameters
    ----------
    order_stat : callable
        ``order_stat(i)``: the i-th smallest value (0-based).
    n : int
        Number of values (>= 1).
    q : float
        Quantile in [0, 1] (``np.percentile(a, 99)`` is ``q = 99 / 100``).

    Returns
    -------
    float
        What ``np.quantile(a, q)`` returns, to the bit: the virtual index (n - 1) q, and
        numpy's interpolation between its neighbours.
    """
    vi = (n - 1) * q
    if vi >= n - 1:
        return float(order_stat(n - 1))
    lo = math.floor(vi)
    gamma = vi - lo
    a, b = float(order_stat(lo)), float(order_stat(lo + 1))
    diff = b - a
    return b - diff * (1 - gamma) if gamma >= 0.5 else a + diff * gamma


class OnlineMetrics:
    """The metrics of :func:`compute`, accumulated chunk by chunk while a run goes.

    Feed the steps of a run in order with :meth:`update` (any chunk sizes), then read
    :meth:`result`. Memory does not grow with the run: the accumulator is a fixed C
    struct (``tsg_metrics_t``) and a histogram of the step times (:data:`STEP_NS_CAP`
    bins of 1 ns). The numbers equal those of :func:`compute_offline` on the full
    traces of the same run (the sums are taken in the same order; median and p99 as the
    module docstring says).

    Parameters
    ----------
    steps : int
        Total number of steps of the run (the final band is its last 10 %).
    h : float
        Sample period (settling times are step indices times h).
    s_bands, true_bands : array_like, (4,)
        Settling bands of s = X_r - Xhat and of the true error X_r - X.
    budget_ns : float
        Real-time budget of one step (deadline misses are steps slower than it).
    cap_ns : int
        Bins of the step-time histogram.
    module : module or Binding, optional
        Anything with the ``ffi`` and ``lib`` of a compiled core: a core module (any
        precision) or a :attr:`Controller.binding <tsgyro_rt.controller.Controller.binding>`;
        default the install-time double module.
    """

    def __init__(self, steps: int, h: float, s_bands: Any, true_bands: Any, budget_ns: float,
                 cap_ns: int = STEP_NS_CAP, module: Any = None) -> None:
        if steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        if module is None:
            from .controller import core_module

            module = core_module()
        self._lib, self._ffi = module.lib, module.ffi
        self.steps = int(steps)
        self.h = float(h)
        self.s_bands = np.asarray(s_bands, dtype=float).reshape(4)
        self.true_bands = np.asarray(true_bands, dtype=float).reshape(4)
        self.budget_ns = float(budget_ns)
        self.cap_ns = int(cap_ns)
        self.hist = np.zeros(self.cap_ns, dtype=np.uint64)
        self._acc = self._ffi.new("tsg_metrics_t *")
        bands = self._ffi.new("double[8]", [*self.s_bands.tolist(), *self.true_bands.tolist()])
        self._lib.tsg_metrics_init(self._acc, int(self.steps * (1 - FINAL_FRACTION)), bands, self.budget_ns)

    @property
    def done(self) -> int:
        """Steps accumulated so far."""
        return int(self._acc.steps)

    @property
    def timed(self) -> int:
        """Steps whose time was accumulated (all of :meth:`update`'s; the sampled ones of the batched loop)."""
        return int(self._acc.timed)

    @property
    def accumulator(self) -> Any:
        """The C accumulator (cdata ``tsg_metrics_t *``), for the C loop that feeds it directly."""
        return self._acc

    @property
    def histogram(self) -> np.ndarray:
        """The step-time histogram (``cap_ns`` bins of 1 ns) that the C loop adds to."""
        return self.hist

    def _ptr(self, a: np.ndarray, kind: str, shape: tuple[int, ...], dtype: Any) -> tuple[Any, np.ndarray]:
        arr = np.ascontiguousarray(a, dtype=dtype)
        if arr.shape != shape:
            raise ValueError(f"expected an array of shape {shape}, got {arr.shape}")
        return self._ffi.cast(kind, arr.ctypes.data), arr

    def update(self, Xr: np.ndarray, X: np.ndarray, Xhat: np.ndarray, d: np.ndarray, lhat: np.ndarray,
               u: np.ndarray, status: np.ndarray, step_ns: np.ndarray) -> None:
        """Add the next m steps of the run.

        Parameters
        ----------
        Xr, X, Xhat : ndarray, (m, 4)
            Reference, plant state and estimate (before the step) at t_k.
        d : ndarray, (m, 2)
            Disturbance at t_k (rows may be strided, e.g. every 2 S-th row of the
            half-substep grid: no copy then).
        lhat : ndarray, (m, 2)
        u : ndarray, (m, 4)
            Command u_k.
        status : ndarray, (m,) uint32
        step_ns : ndarray, (m,) int64
        """
        m = len(status)
        if self.done + m > self.steps:
            raise ValueError(f"{self.done + m} steps added to a run of {self.steps}")
        ffi = self._ffi
        keep = []
        ptrs = []
        for a, shape in ((Xr, (m, 4)), (X, (m, 4)), (Xhat, (m, 4))):
            p, arr = self._ptr(a, "double *", shape, np.float64)
            ptrs.append(p)
            keep.append(arr)
        d = np.asarray(d)
        if not (d.dtype == np.float64 and d.shape == (m, 2) and d.strides[1] == 8 and d.strides[0] % 8 == 0
                and d.strides[0] >= 16):
            d = np.ascontiguousarray(d, dtype=np.float64)
            if d.shape != (m, 2):
                raise ValueError(f"expected an array of shape {(m, 2)}, got {d.shape}")
        p_d = ffi.cast("double *", d.ctypes.data)
        p_l, a_l = self._ptr(lhat, "double *", (m, 2), np.float64)
        p_u, a_u = self._ptr(u, "double *", (m, 4), np.float64)
        p_s, a_s = self._ptr(status, "uint32_t *", (m,), np.uint32)
        p_n, a_n = self._ptr(step_ns, "int64_t *", (m,), np.int64)
        rc = self._lib.tsg_metrics_update(self._acc, m, ptrs[0], ptrs[1], ptrs[2], p_d, d.strides[0] // 8, p_l,
                                          p_u, p_s, p_n, ffi.cast("uint64_t *", self.hist.ctypes.data),
                                          self.cap_ns)
        del keep, a_l, a_u, a_s, a_n
        if rc != 0:  # pragma: no cover - arguments are checked above
            raise ValueError("tsg_metrics_update rejected its arguments")

    def _vec(self, name: str, lo: int, hi: int) -> np.ndarray:
        return np.array(list(getattr(self._acc, name))[lo:hi], dtype=float)

    def _settling(self, c: int) -> float | None:
        """Settling time of error c: 0 if it never left its band, None if it is outside at the last step,
        else the time of the step after the last one outside."""
        last, n = int(self._acc.last_out[c]), self.steps
        if last < 0:
            return 0.0
        if last == n - 1:
            return None
        return float(np.float64(last + 1) * self.h)

    def _tracking(self, off: int, bands: np.ndarray) -> dict[str, Any]:
        acc, n = self._acc, self.steps
        st: list[float | None] = []
        bd: list[list[float] | None] = []
        ov: list[float] = []
        fin, fabs_, mx = [], [], []
        for j in range(4):
            c = off + j
            nan = bool(acc.e_nan[c])
            emin = math.nan if nan else float(acc.e_min[c])
            emax = math.nan if nan else float(acc.e_max[c])
            amax = math.nan if nan else float(acc.e_absmax[c])
            st.append(self._settling(c))
            bd.append(None if int(acc.last_out[c]) == n - 1 else [float(acc.tail_min[c]), float(acc.tail_max[c])])
            e0 = float(acc.e_first[c])
            if e0 > 0:
                ov.append(float(max(0.0, -emin)))
            elif e0 < 0:
                ov.append(float(max(0.0, emax)))
            else:
                ov.append(amax)
            fnan = bool(acc.fin_nan[c])
            fin.append([math.nan if fnan else float(acc.fin_min[c]), math.nan if fnan else float(acc.fin_max[c])])
            fabs_.append(float(abs(acc.e_last[c])))
            mx.append(amax)
        return {"band_used": [float(b) for b in bands], "settling_time": st, "band": bd, "overshoot": ov,
                "final_band": fin, "final_abs": fabs_, "max_abs": mx}

    def _order_stat(self, cum: np.ndarray) -> Any:
        n_t = self.timed

        def at(i: int) -> float:
            if i >= n_t - 1:
                return float(self._acc.ns_max)
            if i >= int(cum[-1]):  # past the histogram: a lower bound
                return float(self.cap_ns)
            return float(np.searchsorted(cum, i, side="right"))
        return at

    def result(self) -> dict[str, Any]:
        """The metrics of the run (every step added), JSON-ready.

        Returns
        -------
        dict
            The keys of :func:`compute` but for the run facts (``scenario``, ``precision``,
            ``h``, ``time_scale``) and ``time_split``: ``duration``, ``steps``, ``s``,
            ``true_error``, ``estimation_error``, ``dob_error_rms``, ``dob_error_max``,
            ``control``, ``step_ns``, ``budget_ns``, ``deadline_misses``, ``status_counts``.
        """
        acc, n = self._acc, self.steps
        self._check_done()

        def nanmax(name: str, flag: str, k: int) -> list[float]:
            return [math.nan if getattr(acc, flag)[j] else float(getattr(acc, name)[j]) for j in range(k)]

        rows = int(acc.est_rows)
        est_rms = np.sqrt(self._vec("est_sq", 0, 4) / rows) if rows else np.full(4, np.nan)
        est_max = self._vec("est_max", 0, 4) if rows else np.full(4, np.nan)
        at, nt, median = self._step_times()
        return {
            "duration": float(n * self.h),
            "steps": n,
            "s": self._tracking(0, self.s_bands),
            "true_error": self._tracking(4, self.true_bands),
            "estimation_error": {"rms": est_rms.tolist(), "max": est_max.tolist(), "rows": rows},
            "dob_error_rms": np.sqrt(self._vec("de_sq", 0, 2) / n).tolist(),
            "dob_error_max": nanmax("de_max", "de_nan", 2),
            "control": {"rms": np.sqrt(self._vec("u_sq", 0, 4) / n).tolist(),
                        "total_variation": self._vec("u_tv", 0, 4).tolist(),
                        "max_abs": nanmax("u_max", "u_nan", 4)},
            "step_ns": {"median": float(median), "p99": quantile_from_order(at, nt, P99 / 100),
                        "max": float(acc.ns_max), "cap": float(self.cap_ns), "over_cap": int(acc.ns_over)},
            "budget_ns": self.budget_ns,
            "deadline_misses": int(acc.deadline_misses),
            "status_counts": self._status_counts(),
        }

    def _check_done(self) -> None:
        if self.done != self.steps:
            raise ValueError(f"{self.done} of the {self.steps} steps of the run were added")

    def _status_counts(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for bit, name in STATUS_NAMES.items():
            c = int(self._acc.status_bits[bit.bit_length() - 1])
            if c:
                counts[name] = c
        return counts

    def _step_times(self) -> tuple[Callable[[int], float], int, float]:
        """The order statistic of the timed steps' times, their count and their median."""
        top = int(self._acc.ns_max) + 1 if self._acc.ns_max >= 0 else 1  # no counts above the largest time
        cum = np.cumsum(self.hist[:max(1, min(self.cap_ns, top))])
        at = self._order_stat(cum)
        nt = max(1, self.timed)  # the step times are those of the timed steps (all, or every N-th)
        return at, nt, (at((nt - 1) // 2) + at(nt // 2)) / 2  # np.median: the mean of the middle one or two

    def campaign_result(self) -> dict[str, Any]:
        """The metrics of a campaign's columns, from an accumulator the batched loop fed with
        ``tsg_sil_batch_t.lean`` set (only those accumulated; :meth:`result` of such an
        accumulator would report the others as never fed).

        Returns
        -------
        dict
            ``duration``, ``steps``, ``s`` (``settling_time`` of the four errors s),
            ``dob_error_rms``, ``control`` (``rms``), ``step_ns`` (``median``, ``max``),
            ``budget_ns``, ``deadline_misses``, ``status_counts``: the same values as
            :meth:`result` gives for them.
        """
        acc, n = self._acc, self.steps
        self._check_done()
        _, _, median = self._step_times()
        return {
            "duration": float(n * self.h),
            "steps": n,
            "s": {"settling_time": [self._settling(c) for c in range(4)]},
            "dob_error_rms": np.sqrt(self._vec("de_sq", 0, 2) / n).tolist(),
            "control": {"rms": np.sqrt(self._vec("u_sq", 0, 4) / n).tolist()},
            "step_ns": {"median": float(median), "max": float(acc.ns_max)},
            "budget_ns": self.budget_ns,
            "deadline_misses": int(acc.deadline_misses),
            "status_counts": self._status_counts(),
        }


def _run_facts(run: SilRun) -> dict[str, Any]:
    return {"scenario": run.scenario.name, "precision": run.precision}


def compute(run: SilRun) -> dict[str, Any]:
    """All metrics of a run, JSON-ready.

    The metrics a run accumulated online while it went (:class:`OnlineMetrics`; all
    steps, whatever ``trace_every``), or, for a run without them, those of
    :func:`compute_offline` on its traces.

    Parameters
    ----------
    run : SilRun

    Returns
    -------
    dict
        Keys ``s`` and ``true_error`` (per state: ``band_used``, ``settling_time``,
        ``band``, ``overshoot``, ``final_abs``, ``max_abs``), ``estimation_error``,
        ``dob_error_rms``, ``dob_error_max``, ``control``, ``step_ns`` (``median``,
        ``p99``, ``max``, the histogram's ``cap`` and the ``over_cap`` count), ``budget_ns``,
        ``deadline_misses``, ``status_counts``, ``time_split`` and run facts.
    """
    if run.online is None:
        return compute_offline(run)
    on = dict(run.online)
    head = {**_run_facts(run), "duration": on.pop("duration"), "steps": on.pop("steps"), "h": run.h,
            "time_scale": run.time_scale}
    return {**head, **on, "time_split": dict(run.time_split)}


def compute_offline(run: SilRun, cap_ns: int = STEP_NS_CAP) -> dict[str, Any]:
    """The metrics of :func:`compute` from a run's full-resolution traces.

    Parameters
    ----------
    run : SilRun
        With ``trace_every == 1`` (every step in the traces).
    cap_ns : int
        Only for ``step_ns.over_cap`` (steps of ``cap_ns`` ns or more) and ``step_ns.cap``.

    Returns
    -------
    dict

    Raises
    ------
    ValueError
        For decimated traces.
    """
    if run.trace_every != 1:
        raise ValueError(f"offline metrics need every step; these traces keep every {run.trace_every}-th")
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
    sigma: dict[str, Any] = {}
    if run.lam is not None:  # force design: sigma = (r_v - xhat_v) + lam (r_p - xhat_p), the x and y entries
        sg = (run.Xr[:, 2:] - run.Xhat[:, 2:]) + np.asarray(run.lam, dtype=float) * (run.Xr[:, :2] - run.Xhat[:, :2])
        sigma = {"sigma": _tracking(run.t, sg, s_bands[:2])}
    return {
        **_run_facts(run),
        "duration": float(len(run.t) * run.h),
        "steps": int(len(run.t)),
        "h": run.h,
        "time_scale": run.time_scale,
        "s": _tracking(run.t, s, s_bands),
        **sigma,
        "true_error": _tracking(run.t, te, t_bands),
        "estimation_error": {"rms": np.sqrt(np.mean(est[ok] ** 2, axis=0)).tolist(),
                             "max": np.max(np.abs(est[ok]), axis=0).tolist(), "rows": int(ok.sum())},
        "dob_error_rms": np.sqrt(np.mean(de ** 2, axis=0)).tolist(),
        "dob_error_max": np.max(np.abs(de), axis=0).tolist(),
        "control": {"rms": np.sqrt(np.mean(run.u ** 2, axis=0)).tolist(),
                    "total_variation": np.sum(np.abs(np.diff(run.u, axis=0)), axis=0).tolist(),
                    "max_abs": np.max(np.abs(run.u), axis=0).tolist()},
        "step_ns": {"median": float(np.median(ns)), "p99": float(np.percentile(ns, P99)), "max": float(ns.max()),
                    "cap": float(cap_ns), "over_cap": int(np.count_nonzero(run.step_ns >= cap_ns))},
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
    for j, ax in enumerate(("x", "y") if "sigma" in m else ()):  # force mode's sliding variable
        sg = m["sigma"]
        rows.append((f"sigma_{ax} settling (|sigma| <= {sg['band_used'][j]:g})", "sigma (force law)",
                     _fmt_t(sg["settling_time"][j]), "not reported"))
        rows.append((f"sigma_{ax} band, last 10 % of run", "sigma (force law)", _fmt_band(sg["final_band"][j]),
                     "not reported"))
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
    est = m["estimation_error"]
    rows = est.get("rows", m["steps"])
    lines = [
        "estimation error X - Xhat rms: " + ", ".join(f"{v:.3g}" for v in est["rms"])
        + (f" (over the {rows:,} of {m['steps']:,} steps where X - Xhat is a number; the NaN rows are left out)"
           if rows != m["steps"] else ""),
        "DOB error d - lhat rms: " + ", ".join(f"{v:.3g}" for v in m["dob_error_rms"])
        + "; max: " + ", ".join(f"{v:.3g}" for v in m["dob_error_max"]),
        "control rms: " + ", ".join(f"{v:.4g}" for v in m["control"]["rms"])
        + "; total variation: " + ", ".join(f"{v:.4g}" for v in m["control"]["total_variation"]),
        f"step time (C, monotonic clock): median {m['step_ns']['median']:.0f} ns, p99 {m['step_ns']['p99']:.0f} ns, "
        f"max {m['step_ns']['max']:.0f} ns; budget {m['budget_ns']:.0f} ns (h * time_scale); "
        f"deadline misses {m['deadline_misses']}"
        + (f"; {m['step_ns']['over_cap']} steps over the histogram's {m['step_ns']['cap']:.0f} ns"
           if m["step_ns"].get("over_cap") else ""),
        "status: " + (", ".join(f"{k} x{v}" for k, v in m["status_counts"].items()) or "all steps clean"),
        f"time: {m['steps']} steps in {ts['loop_wall_s']:.3f} s of loop = {ts['steps_per_s']:,.0f} steps/s "
        f"(step {ts['step_s']:.3f} s, plant {ts['plant_s']:.3f} s, C signals + metrics + bookkeeping + clock "
        f"{ts['c_bookkeeping_s']:.3f} s, traces {ts.get('traces_s', 0.0):.3f} s, binding {ts['binding_s']:.4f} s; "
        f"setup {ts['python_setup_s']:.2f} s)",
    ]
    return lines


__all__ = ["settling", "overshoot", "FINAL_FRACTION", "STEP_NS_CAP", "P99", "quantile_from_order", "OnlineMetrics",
           "compute", "compute_offline", "comparison_table", "summary_lines"]
