"""C core versus numpy reference: input sets and comparison figures.

Used by the test suite and by ``tsgyro-rt compare``. Three kinds of input:

- ``random``: single steps from random states (reset before each pair of steps),
  with y inside and outside the sector, s = r - xhat exactly 0, and |s| spread
  log-uniformly from 1e-300 to 1e6;
- ``walk``: one long run without reset over random inputs;
- ``trace``: a recorded closed-loop trajectory (y, r, v).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .controller import Controller
from .params import StepParams
from .reference import ReferenceController


@dataclass(frozen=True)
class Comparison:
    """Outcome of running the C core and the reference on the same inputs.

    Attributes
    ----------
    steps : int
    max_rel_diff : float
        Largest |c - ref| / max(|ref|, tiny) over u, xhat and lhat entries.
    identical : int
        Steps whose outputs and state agree to the bit.
    status_mismatches : int
    """

    steps: int
    max_rel_diff: float
    identical: int
    status_mismatches: int


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    d = np.abs(a - b)
    scale = np.maximum(np.abs(b), np.finfo(float).tiny)
    return float(np.max(d / scale)) if d.size else 0.0


def random_cases(n: int, seed: int = 0) -> list[tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray, np.ndarray]]]]:
    """Random start states, each followed by two steps' inputs.

    Parameters
    ----------
    n : int
        Number of start states (2 steps each).
    seed : int

    Returns
    -------
    list of (xhat0, [(y, r, v), (y, r, v)])
    """
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        kind = i % 4
        if kind == 0:  # generic, y partly outside the sector
            x0 = rng.normal(scale=2.0, size=4)
            steps = [(rng.uniform(-25, 25, 2), rng.normal(scale=3, size=4), rng.normal(scale=50, size=4))
                     for _ in range(2)]
        elif kind == 1:  # |s| log-uniform in [1e-300, 1e6] with xhat = 0, so s = r exactly
            x0 = np.zeros(4)
            mag = 10.0 ** rng.uniform(-300, 6, size=(2, 4))
            sgn = rng.choice([-1.0, 1.0], size=(2, 4))
            steps = [(rng.normal(scale=1e-3, size=2), sgn[k] * mag[k], rng.normal(size=4)) for k in range(2)]
        elif kind == 2:  # s exactly 0 in some components (r = xhat)
            x0 = rng.normal(size=4)
            r = x0.copy()
            r[rng.integers(0, 4)] += rng.normal()
            steps = [(x0[:2] + rng.normal(scale=1e-4, size=2), r, np.zeros(4)),
                     (rng.normal(size=2), rng.normal(size=4), rng.normal(size=4))]
        else:  # large magnitudes and exact sector bound
            x0 = rng.normal(scale=1e3, size=4)
            y = np.array([10.0, -10.0]) if rng.random() < 0.5 else rng.normal(scale=1e4, size=2)
            steps = [(y, rng.normal(scale=1e5, size=4), rng.normal(scale=1e5, size=4)) for _ in range(2)]
        out.append((x0, steps))
    return out


def compare_random(params: StepParams, n: int = 5000, seed: int = 0, precision: str = "double",
                   fast_pow: bool = False) -> Comparison:
    """Compare C and reference step by step on :func:`random_cases` (2 n steps).

    ``fast_pow`` compares the ``-DTSG_FAST_POW`` build with the reference's emulation of it.
    """
    c = Controller(params, precision=precision, fast_pow=fast_pow)
    ref = ReferenceController(params, fast_pow=fast_pow)
    worst, same, bad_status, steps = 0.0, 0, 0, 0
    for x0, seq in random_cases(n, seed):
        c.reset(x0)
        ref.reset(x0)
        for y, r, v in seq:
            uc, sc = c.step(y, r, v)
            ur, sr = ref.step(y, r, v)
            a = np.concatenate([uc, c.xhat, c.lhat])
            b = np.concatenate([ur, ref.xhat, ref.lhat])  # type: ignore[arg-type]
            worst = max(worst, _rel(a, b))
            same += int(np.array_equal(a, b) and sc == sr)
            bad_status += int(sc != sr)
            steps += 1
    return Comparison(steps, worst, same, bad_status)


def compare_run(params: StepParams, Y: np.ndarray, R: np.ndarray, V: np.ndarray,
                xhat0: np.ndarray | None = None, precision: str = "double", fast_pow: bool = False) -> Comparison:
    """Compare a whole run (C loop via :meth:`Controller.run`) with the reference."""
    c = Controller(params, precision=precision, fast_pow=fast_pow)
    c.reset(xhat0)
    ref = ReferenceController(params, fast_pow=fast_pow)
    ref.reset(xhat0)
    rc = c.run(Y, R, V)
    rr = ref.run(Y, R, V)
    a = np.hstack([rc.u, rc.xhat, rc.lhat])
    b = np.hstack([rr["u"], rr["xhat"], rr["lhat"]])
    same = int(np.sum(np.all(a == b, axis=1) & (rc.status == rr["status"])))
    return Comparison(len(Y), _rel(a, b), same, int(np.sum(rc.status != rr["status"])))


def random_walk(n: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inputs of a long run: y, r a random walk (sometimes outside the sector), v random."""
    rng = np.random.default_rng(seed)
    Y = np.cumsum(rng.normal(scale=0.3, size=(n, 2)), axis=0)
    R = np.cumsum(rng.normal(scale=0.05, size=(n, 4)), axis=0)
    V = rng.normal(scale=5.0, size=(n, 4))
    return Y, R, V


@dataclass(frozen=True)
class FloatError:
    """Error of the float build against the double reference over a run.

    ``u_rel`` and ``xhat_rel`` are max_k |float - double|_inf divided by
    max_k |double|_inf of the same signal over the run (normwise, so that
    zero crossings do not blow it up).
    """

    steps: int
    u_rel: float
    xhat_rel: float
    lhat_rel: float


def float_error(params: StepParams, Y: np.ndarray, R: np.ndarray, V: np.ndarray,
                xhat0: np.ndarray | None = None) -> FloatError:
    """Run the float build on the same inputs as the double reference and measure the gap."""
    f = Controller(params, precision="float")
    f.reset(xhat0)
    ref = ReferenceController(params)
    ref.reset(xhat0)
    rf = f.run(Y, R, V)
    rr = ref.run(Y, R, V)

    def nrel(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), np.finfo(float).tiny))

    return FloatError(len(Y), nrel(rf.u, rr["u"]), nrel(rf.xhat, rr["xhat"]), nrel(rf.lhat, rr["lhat"]))


__all__ = ["Comparison", "random_cases", "compare_random", "compare_run", "random_walk", "FloatError",
           "float_error"]
