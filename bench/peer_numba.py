"""The peer of the batched C loop that a Python user would write: numba, prange over instances.

Not a test and not part of the package: numba is not a dependency of tsgyro-rt. Run it
from a scratch environment that has numba and the project::

    python3 -m venv /tmp/nb
    /tmp/nb/bin/pip install numba numpy
    /tmp/nb/bin/pip install -e .            # this repository: the design constants, run_batch
    TSGYRO_RT_CACHE=/tmp/cache-nb /tmp/nb/bin/python bench/peer_numba.py

The peer is the closed loop of ``tsgyro_rt.batch.run_batch`` for paper case 1, written
from DESIGN.md in plain numba, ``@njit(parallel=True, fastmath=False)`` with ``prange``
over the K instances; each instance runs its whole run in the loop body and evaluates
its own reference and disturbance:

- the step law (DESIGN.md section 6): T-S weights of the measured positions, the
  blended observer ``f = sum_i w_i (A_i xhat + L_i ey)`` in its bilinear form
  (``M_4 + sx (M_3 - M_4) + sy (M_2 - M_4) + sx sy (M_1 - M_2 - M_3 + M_4)``, DESIGN.md
  section 6), the paper DOB ``lhat <- ad lhat + bd ey`` added to the rate rows, the
  switching terms ``eta sig^alpha(s) + chi sig^beta(s)`` with ``**`` (libm ``pow``),
  ``u = (v - f) + g`` and ``xhat <- xhat + h (f + u)``; constants read from the
  scenario's gains header (``tsgyro_rt.export.read_header``);
- the plant ``tsg_plant_rhs`` of csrc/host/tsg_sil.c with RK4, ``substeps`` substeps
  per control period, the input held, the disturbance at t, t + dt/2 and t + dt;
- the reference ``X_r = [Ax sin(wx t), Ay sin(wy t), Ax wx cos(wx t), Ay wy cos(wy t)]``
  and its rate as the scenario says (``discrete``: ``(X_r(t+h) - X_r(t)) / h``);
- the scenario's sine disturbance terms, sensor noise ``y = x + rms z`` (numpy's normal
  generator inside numba, seeded per instance with its ``sensor_seed``: a different
  stream from the C loop's, so noisy runs agree only statistically), per-instance
  plant coefficients (``plant_uncertainty``);
- online metrics: max |X_r - X| (all steps and from ``after`` on), rms and max |u|,
  rms of the estimation error X - Xhat and of the DOB error d - lhat; fewer than the C
  loop keeps (settling, bands, total variation, timing), which favours the peer.

The script first checks that it is the same loop (per-run max true error after
``--after`` and control rms against ``run_batch`` of the same scenarios, noise-free and
with sensor noise), then measures both on the workload of the throughput goal: K runs
(48) of 0.3 model time at 4 substeps, interleaved rounds (median of ``--rounds`` after a
warm-up; the JIT compile is excluded), the peer on 1 and 2 threads (``numba.set_num_threads``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import statistics
import sys
import time
from typing import Any

import numpy as np

try:
    import numba
    from numba import njit, prange
except ImportError:  # the loop stays importable as plain Python (tests/test_peer_numba.py runs it so)
    numba = None

    def njit(*args: Any, **kwargs: Any) -> Any:
        """Plain Python in place of numba's decorator: the same loop, interpreted."""
        if len(args) == 1 and callable(args[0]) and not kwargs:
            return args[0]
        return lambda fn: fn

    prange = range

#: What main() says, and exits 2 with, when numba is missing.
NO_NUMBA = ("peer_numba.py: numba is not installed (it is not a tsgyro-rt dependency). Install it into a scratch "
            "venv:\n  python3 -m venv /tmp/nb && /tmp/nb/bin/pip install numba numpy && /tmp/nb/bin/pip install -e .\n"
            "then run: /tmp/nb/bin/python bench/peer_numba.py")

from tsgyro_rt import batch, sil
from tsgyro_rt.design import load_design
from tsgyro_rt.export import read_header
from tsgyro_rt.model import coefficients
from tsgyro_rt.reference import power_plan
from tsgyro_rt.scenario import Scenario, load_scenario

COEF_NAMES = ("a1", "a2", "b1", "b2", "c1", "c2", "d1", "d2", "e1", "e2")


@njit(inline="always")
def _sig_pow(s: float, eta: float, chi: float, alpha: float, beta: float, plan: np.ndarray) -> float:
    """``eta sig^alpha(s) + chi sig^beta(s)``, sig(0) = 0.

    ``plan`` (2, 4): for alpha and beta the factor indices into ``[1, |s|, |s|^(1/2),
    |s|^(1/4), |s|^(1/8)]`` (:func:`tsgyro_rt.reference.power_plan`), or -1 in column 0:
    ``**`` (libm pow), which is what the peer uses by default.
    """
    if s == 0.0:
        return 0.0
    a = abs(s)
    if plan[0, 0] < 0 and plan[1, 0] < 0:
        g = eta * a ** alpha + chi * a ** beta
    else:
        f2 = math.sqrt(a)
        f3 = math.sqrt(f2)
        f4 = math.sqrt(f3)
        fac = (1.0, a, f2, f3, f4)
        pa = a ** alpha if plan[0, 0] < 0 else ((fac[plan[0, 0]] * fac[plan[0, 1]]) * fac[plan[0, 2]]) * fac[plan[0, 3]]
        pb = a ** beta if plan[1, 0] < 0 else ((fac[plan[1, 0]] * fac[plan[1, 1]]) * fac[plan[1, 2]]) * fac[plan[1, 3]]
        g = eta * pa + chi * pb
    return g if s > 0.0 else -g


@njit(inline="always")
def _rhs(c: np.ndarray, x: float, y: float, xd: float, yd: float, u0: float, u1: float, u2: float, u3: float,
         dx: float, dy: float) -> tuple[float, float, float, float]:
    """tsg_plant_rhs of csrc/host/tsg_sil.c."""
    return (xd + u0, yd + u1,
            -c[0] * xd - c[2] * yd - c[4] * x - c[6] * y - c[8] * (x * x * x) + u2 + dx,
            -c[1] * yd - c[3] * xd - c[5] * y - c[7] * x - c[9] * (y * y * y) + u3 + dy)


@njit(inline="always")
def _dist(t: float, damp: np.ndarray, dfreq: np.ndarray, dphase: np.ndarray) -> tuple[float, float]:
    """Sum of the sine disturbance terms at t."""
    dx = 0.0
    dy = 0.0
    for q in range(damp.shape[0]):
        dx += math.sin(dfreq[q, 0] * t + dphase[q, 0]) * damp[q, 0]
        dy += math.sin(dfreq[q, 1] * t + dphase[q, 1]) * damp[q, 1]
    return dx, dy


@njit(parallel=True, fastmath=False, error_model="numpy")
def peer_run(coef: np.ndarray, x0: np.ndarray, xhat0: np.ndarray, sens_rms: np.ndarray, seeds: np.ndarray,
             A4: np.ndarray, Ax: np.ndarray, Ay: np.ndarray, Axy: np.ndarray,
             L4: np.ndarray, Lx: np.ndarray, Ly: np.ndarray, Lxy: np.ndarray,
             inv_xmax2: float, inv_ymax2: float, eta: np.ndarray, chi: np.ndarray, alpha: np.ndarray,
             beta: np.ndarray, plans: np.ndarray, ad: float, bd: float, h: float, substeps: int, steps: int, rate_analytic: bool,
             ref_amp: np.ndarray, ref_freq: np.ndarray, damp: np.ndarray, dfreq: np.ndarray, dphase: np.ndarray,
             after_start: int, out: np.ndarray) -> None:
    """K closed loops, one per prange iteration; metrics into out (K, 24).

    out[i] = [max|Xr-X| (4), max|Xr-X| from after_start (4), rms u (4), max|u| (4),
    rms (X-Xhat) (4), rms (d-lhat) (2), steps, 0].
    """
    K = coef.shape[0]
    dt = h / substeps
    hdt = 0.5 * dt
    gdt = h / (2 * substeps)  # the half-substep grid of the C loop: its disturbance times
    grid = 2 * substeps
    sdt = dt / 6.0
    for i in prange(K):
        c = coef[i]
        X = x0[i].copy()
        xh = xhat0[i].copy()
        lh = np.zeros(2)
        f = np.zeros(4)
        u = np.zeros(4)
        r = np.empty(4)
        v = np.empty(4)
        rn = np.empty(4)
        m_true = np.zeros(4)
        m_after = np.zeros(4)
        u_sq = np.zeros(4)
        u_max = np.zeros(4)
        e_sq = np.zeros(4)
        de_sq = np.zeros(2)
        rx = sens_rms[i, 0]
        ry = sens_rms[i, 1]
        noisy = rx != 0.0 or ry != 0.0
        if noisy:  # numba: the stream of the thread, seeded per instance (the same on any thread count)
            np.random.seed(seeds[i])
        for j in range(2):
            r[j] = math.sin(ref_freq[j] * 0.0) * ref_amp[j]
            r[2 + j] = math.cos(ref_freq[j] * 0.0) * (ref_amp[j] * ref_freq[j])
        d0x, d0y = _dist(0.0, damp, dfreq, dphase)
        for k in range(steps):
            t = k * h
            t1 = (k + 1) * h
            for j in range(2):
                ph = ref_freq[j] * t1
                rn[j] = math.sin(ph) * ref_amp[j]
                rn[2 + j] = math.cos(ph) * (ref_amp[j] * ref_freq[j])
            if rate_analytic:
                for j in range(2):
                    ph = t * ref_freq[j]
                    v[j] = (ref_amp[j] * ref_freq[j]) * math.cos(ph)
                    v[2 + j] = ((-ref_amp[j] * ref_freq[j]) * ref_freq[j]) * math.sin(ph)
            else:
                for j in range(4):
                    v[j] = (rn[j] - r[j]) / h
            # measurement
            y0 = X[0]
            y1 = X[1]
            if noisy:
                y0 += np.random.standard_normal() * rx
                y1 += np.random.standard_normal() * ry
            # controller step
            sx = y0 * y0 * inv_xmax2
            sy = y1 * y1 * inv_ymax2
            if sx > 1.0:
                sx = 1.0
            if sy > 1.0:
                sy = 1.0
            sxy = sx * sy
            ey0 = y0 - xh[0]
            ey1 = y1 - xh[1]
            for j in range(4):
                acc = 0.0
                for q in range(4):
                    acc += (((A4[j, q] + sx * Ax[j, q]) + sy * Ay[j, q]) + sxy * Axy[j, q]) * xh[q]
                lb0 = ((L4[j, 0] + sx * Lx[j, 0]) + sy * Ly[j, 0]) + sxy * Lxy[j, 0]
                lb1 = ((L4[j, 1] + sx * Lx[j, 1]) + sy * Ly[j, 1]) + sxy * Lxy[j, 1]
                f[j] = (acc + lb0 * ey0) + lb1 * ey1
            f[2] += lh[0]
            f[3] += lh[1]
            for j in range(4):
                u[j] = (v[j] - f[j]) + _sig_pow(r[j] - xh[j], eta[j], chi[j], alpha[j], beta[j], plans[j])
            # online metrics of step k (state, estimate and DOB estimate before the step)
            for j in range(4):
                e = abs(r[j] - X[j])
                if e > m_true[j]:
                    m_true[j] = e
                if k >= after_start and e > m_after[j]:
                    m_after[j] = e
                u_sq[j] += u[j] * u[j]
                if abs(u[j]) > u_max[j]:
                    u_max[j] = abs(u[j])
                ee = X[j] - xh[j]
                e_sq[j] += ee * ee
            de_sq[0] += (d0x - lh[0]) * (d0x - lh[0])
            de_sq[1] += (d0y - lh[1]) * (d0y - lh[1])
            for j in range(4):
                xh[j] = xh[j] + h * (f[j] + u[j])
            lh[0] = ad * lh[0] + bd * ey0
            lh[1] = ad * lh[1] + bd * ey1
            # plant: RK4, substeps per period, u held
            x, yy, xd, yd = X[0], X[1], X[2], X[3]
            dax, day = d0x, d0y
            for sub in range(substeps):
                g = k * grid + 2 * sub
                dmx, dmy = _dist((g + 1) * gdt, damp, dfreq, dphase)
                dex, dey = _dist((g + 2) * gdt, damp, dfreq, dphase)
                k10, k11, k12, k13 = _rhs(c, x, yy, xd, yd, u[0], u[1], u[2], u[3], dax, day)
                k20, k21, k22, k23 = _rhs(c, x + hdt * k10, yy + hdt * k11, xd + hdt * k12, yd + hdt * k13,
                                          u[0], u[1], u[2], u[3], dmx, dmy)
                k30, k31, k32, k33 = _rhs(c, x + hdt * k20, yy + hdt * k21, xd + hdt * k22, yd + hdt * k23,
                                          u[0], u[1], u[2], u[3], dmx, dmy)
                k40, k41, k42, k43 = _rhs(c, x + dt * k30, yy + dt * k31, xd + dt * k32, yd + dt * k33,
                                          u[0], u[1], u[2], u[3], dex, dey)
                x = x + sdt * (k10 + 2.0 * k20 + 2.0 * k30 + k40)
                yy = yy + sdt * (k11 + 2.0 * k21 + 2.0 * k31 + k41)
                xd = xd + sdt * (k12 + 2.0 * k22 + 2.0 * k32 + k42)
                yd = yd + sdt * (k13 + 2.0 * k23 + 2.0 * k33 + k43)
                dax, day = dex, dey
            X[0], X[1], X[2], X[3] = x, yy, xd, yd
            d0x, d0y = dax, day  # the disturbance at t_(k+1), carried to the next step
            for j in range(4):
                r[j] = rn[j]
        for j in range(4):
            out[i, j] = m_true[j]
            out[i, 4 + j] = m_after[j]
            out[i, 8 + j] = math.sqrt(u_sq[j] / steps)
            out[i, 12 + j] = u_max[j]
            out[i, 16 + j] = math.sqrt(e_sq[j] / steps)
        out[i, 20] = math.sqrt(de_sq[0] / steps)
        out[i, 21] = math.sqrt(de_sq[1] / steps)
        out[i, 22] = steps


def peer_inputs(scenarios: list[Scenario], duration: float, after: float, roots: bool = False) -> dict[str, Any]:
    """The arguments of :func:`peer_run` for the scenarios (paper actuation, paper DOB, sine terms only).

    ``roots``: the powers whose exponent is a multiple of 1/8 are products of square roots
    as in the C core (:func:`tsgyro_rt.reference.power_plan`) instead of ``**``.

    Raises
    ------
    SystemExit
        A scenario outside what the peer implements (named).
    """
    sc0 = scenarios[0]
    p = read_header(sc0.header).params
    for sc in scenarios:
        problems = []
        if sc.header != sc0.header or sc.substeps != sc0.substeps or sc.rate != sc0.rate:
            problems.append("header, substeps and rate must be those of the first scenario")
        if int(p.actuation) != 0 or int(p.dob_method) != 0 or not sc.dob or sc.fast_pow or sc.precision != "double":
            problems.append("only the paper actuation, the paper DOB, double precision without fast_pow")
        if any(t.kind != "sine" for t in sc.disturbances) or sc.quantization or sc.delay or sc.nan_steps:
            problems.append("only sine disturbance terms, no quantization, delay or faults")
        if np.any(np.asarray(sc.act_max) > 0) or np.any(p.u_max > 0):
            problems.append("no limits")
        if problems:
            sys.exit(f"peer_numba.py: {sc.source}: the peer does not implement this scenario: {'; '.join(problems)}")
    A, L = p.A, p.L
    base = coefficients(load_design(sc0.design).plant)
    coef = np.array([[getattr(base.scaled(sc.plant_uncertainty), n) for n in COEF_NAMES] for sc in scenarios])
    terms = [t for t in sc0.disturbances]
    plans = np.full((4, 2, 4), -1, dtype=np.int64)
    for j in range(4):
        for q, e in enumerate((float(p.alpha[j]), float(p.beta[j]))):
            plan = power_plan(e) if roots else None
            if plan is not None:
                plans[j, q] = plan
    h = float(p.h)
    return dict(
        coef=coef, x0=np.array([sc.x0 for sc in scenarios], dtype=float),
        xhat0=np.array([sc.xhat0 for sc in scenarios], dtype=float),
        sens_rms=np.array([sc.noise_rms for sc in scenarios], dtype=float),
        seeds=np.array([sc.sensor_seed % (2 ** 32) for sc in scenarios], dtype=np.int64),
        A4=A[3].copy(), Ax=A[2] - A[3], Ay=A[1] - A[3], Axy=(A[0] - A[1]) - (A[2] - A[3]),
        L4=L[3].copy(), Lx=L[2] - L[3], Ly=L[1] - L[3], Lxy=(L[0] - L[1]) - (L[2] - L[3]),
        inv_xmax2=float(p.inv_xmax2), inv_ymax2=float(p.inv_ymax2), eta=p.eta.astype(float),
        chi=p.chi.astype(float), alpha=p.alpha.astype(float), beta=p.beta.astype(float), plans=plans, ad=float(p.ad),
        bd=float(p.bd), h=h, substeps=int(sc0.substeps), steps=sil.steps_of(duration, h),
        rate_analytic=sc0.rate == "analytic", ref_amp=np.asarray(sc0.ref_amplitude, dtype=float),
        ref_freq=np.asarray(sc0.ref_frequency, dtype=float),
        damp=np.array([t.amplitude for t in terms], dtype=float).reshape(-1, 2),
        dfreq=np.array([t.frequency for t in terms], dtype=float).reshape(-1, 2),
        dphase=np.array([t.phase for t in terms], dtype=float).reshape(-1, 2),
        after_start=sil.after_start(after, h), out=np.zeros((len(scenarios), 24)))


def campaign(runs: int, noise: float, seed: int = 1) -> list[Scenario]:
    """paper_case1 with a 5 % normal spread of a1..d2 and a sensor-noise seed per run (bench/test_bench_batch.py)."""
    base = load_scenario("paper_case1")
    rng = np.random.default_rng(seed)
    keys = ("a1", "a2", "b1", "b2", "c1", "c2", "d1", "d2")
    return [dataclasses.replace(base, plant_uncertainty={k: float(rng.normal(0.0, 0.05)) for k in keys},
                                noise_rms=np.array([noise, noise]), sensor_seed=i) for i in range(runs)]


def _rel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a - b) / np.maximum(np.abs(b), 1e-300)


def agreement(runs: int, duration: float, after: float, noise: float, roots: bool = False) -> dict[str, Any]:
    """Per-run max |Xr - X| after ``after`` and control rms of the peer against run_batch (relative differences)."""
    scs = campaign(runs, noise)
    args = peer_inputs(scs, duration, after, roots)
    peer_run(**args)
    ours = batch.run_batch(scs, duration=duration, after=after)
    c_after = np.array([o["true_error_after_max"] for o in ours])
    c_urms = np.array([o["control"]["rms"] for o in ours])
    c_true = np.array([o["true_error"]["max_abs"] for o in ours])
    c_est = np.array([o["estimation_error"]["rms"] for o in ours])
    out = args["out"]
    rel_after, rel_urms = _rel(out[:, 4:8], c_after), _rel(out[:, 8:12], c_urms)
    rel_est = _rel(out[:, 16:20], c_est)
    return {"noise_rms": noise, "roots": roots, "runs": runs, "duration": duration, "after": after,
            "true_error_after_max_rel_diff": {"max": rel_after.max(axis=0).tolist(),
                                              "median": np.median(rel_after, axis=0).tolist()},
            "control_rms_rel_diff": {"max": rel_urms.max(axis=0).tolist(),
                                     "median": np.median(rel_urms, axis=0).tolist()},
            "estimation_error_rms_rel_diff": {"max": rel_est.max(axis=0).tolist()},
            "true_error_max_abs_rel_diff_max": _rel(out[:, 0:4], c_true).max(axis=0).tolist(),
            "example_run0": {"peer_after_max": out[0, 4:8].tolist(), "c_after_max": c_after[0].tolist(),
                             "peer_u_rms": out[0, 8:12].tolist(), "c_u_rms": c_urms[0].tolist()}}


def measure(runs: int, duration: float, rounds: int, threads: list[int]) -> dict[str, Any]:
    """Median instance-steps/s of the peer (per thread count) and of run_batch, interleaved rounds."""
    scs = campaign(runs, 1e-6)
    variants = {"pow": peer_inputs(scs, duration, 0.0), "roots": peer_inputs(scs, duration, 0.0, roots=True)}
    inst_steps = runs * variants["pow"]["steps"]
    numba.set_num_threads(max(threads))
    for args in variants.values():
        peer_run(**args)  # JIT compile and warm-up
    batch.run_batch(scs, duration=duration)  # C build (cached) and warm-up
    times: dict[str, list[float]] = {f"peer_{v}_{n}t": [] for v in variants for n in threads}
    times["run_batch"] = []
    times["run_batch_c_loop"] = []
    times["run_batch_lean"] = []  # a campaign's loop: the metrics of its columns only
    # CPU seconds of the process (all its threads): instance-steps per CPU-second is the
    # per-core figure even when the machine is shared and a thread waits for a core
    cpu: dict[str, list[float]] = {k: [] for k in times if k != "run_batch_c_loop"}
    orig = sil.BatchLoop.run
    c_s = [0.0]
    outs: dict[tuple[str, int], np.ndarray] = {}

    def timed_run(self: Any, m: int, trace: Any = None) -> None:
        before = self.b.loop_ns_sum
        orig(self, m, trace)
        c_s[0] += (self.b.loop_ns_sum - before) * 1e-9

    for _ in range(rounds):
        for v, args in variants.items():
            for n in threads:
                numba.set_num_threads(n)
                t0, c0 = time.perf_counter(), time.process_time()
                peer_run(**args)
                times[f"peer_{v}_{n}t"].append(time.perf_counter() - t0)
                cpu[f"peer_{v}_{n}t"].append(time.process_time() - c0)
                outs.setdefault((v, n), args["out"].copy())
        c_s[0] = 0.0
        sil.BatchLoop.run = timed_run  # type: ignore[method-assign]
        try:
            t0, c0 = time.perf_counter(), time.process_time()
            batch.run_batch(scs, duration=duration)
            times["run_batch"].append(time.perf_counter() - t0)
            cpu["run_batch"].append(time.process_time() - c0)
        finally:
            sil.BatchLoop.run = orig  # type: ignore[method-assign]
        times["run_batch_c_loop"].append(c_s[0])
        t0, c0 = time.perf_counter(), time.process_time()
        batch.run_batch(scs, duration=duration, lean=True)
        times["run_batch_lean"].append(time.perf_counter() - t0)
        cpu["run_batch_lean"].append(time.process_time() - c0)
    res: dict[str, Any] = {"runs": runs, "duration": duration, "instance_steps": inst_steps, "rounds": rounds,
                           "numba": numba.__version__, "numpy": np.__version__, "cpus": os.cpu_count(),
                           "threading_layer": numba.threading_layer(),
                           # each instance seeds its own stream: the thread count must not change a result
                           "same_results_across_threads": all(
                               np.array_equal(outs[(v, n)], outs[(v, threads[0])]) for v, n in outs)}
    for key, ts in times.items():
        res[key] = {"median_s": statistics.median(ts), "instance_steps_per_s_median": inst_steps / statistics.median(ts),
                    "instance_steps_per_s_best": inst_steps / min(ts)}
        if key in cpu:
            res[key]["instance_steps_per_cpu_s_median"] = inst_steps / statistics.median(cpu[key])
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=48)
    ap.add_argument("--duration", type=float, default=0.3, help="model time per run")
    ap.add_argument("--after", type=float, default=0.15, help="start of the max-error window of the check")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--skip-check", action="store_true")
    ap.add_argument("--json", help="write the figures to this file too")
    a = ap.parse_args(argv)
    if numba is None:
        sys.stderr.write(NO_NUMBA + "\n")
        return 2
    report: dict[str, Any] = {}
    if not a.skip_check:
        report["agreement"] = [agreement(a.runs, a.duration, a.after, n, roots) for roots in (False, True)
                               for n in (0.0, 1e-6)]
        for ag in report["agreement"]:
            print(json.dumps(ag))
    report["throughput"] = measure(a.runs, a.duration, a.rounds, a.threads)
    th = report["throughput"]
    print(f"{th['runs']} runs x {th['instance_steps'] // th['runs']} steps, median of {th['rounds']} rounds "
          f"(numba {th['numba']}, layer {th['threading_layer']}, same results on every thread count: "
          f"{th['same_results_across_threads']}):")
    for key in [k for k in th if isinstance(th[k], dict)]:
        per_cpu = th[key].get("instance_steps_per_cpu_s_median")
        print(f"  {key:20s} {th[key]['instance_steps_per_s_median'] / 1e6:6.2f} M instance-steps/s "
              f"(best {th[key]['instance_steps_per_s_best'] / 1e6:.2f} M)"
              + ("" if per_cpu is None else f", {per_cpu / 1e6:.2f} M per CPU-second"))
    if a.json:
        with open(a.json, "w", encoding="utf-8") as fh:
            json.dump(report, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
