"""The batched C loop: K runs in one call equal K separate runs and sil; its random streams; the step hook."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tsgyro_rt import batch, sil
from tsgyro_rt.controller import core_module
from tsgyro_rt.errors import TsgError
from tsgyro_rt.scenario import DisturbanceTerm, load_scenario

MASK = (1 << 64) - 1


def without_timing(m: dict) -> dict:
    """A run's metrics but the host's timing (step_ns, deadline_misses)."""
    return {k: v for k, v in m.items() if k not in ("step_ns", "deadline_misses", "error")}


@pytest.fixture(scope="module")
def case1_sc():
    return load_scenario("paper_case1")


def varied(base, n: int) -> list:
    """n scenarios of one controller: plant coefficients, x0/xhat0, sensor noise, an OU term, a sine."""
    rng = np.random.default_rng(3)
    out = []
    for i in range(n):
        x0 = base.x0 + rng.uniform(-0.01, 0.01, 4) * np.array([1, 1, 0, 0])
        terms = base.disturbances + (DisturbanceTerm("noise", rms=np.array([0.3, 0.1]) * (i % 3), bandwidth=500.0,
                                                     seed=100 + i),)
        out.append(dataclasses.replace(base, plant_uncertainty={"c1": float(rng.normal(0, 0.05)),
                                                                "d2": float(rng.normal(0, 0.05))},
                                       x0=x0, xhat0=x0 if i % 2 else base.x0, sensor_seed=i,
                                       noise_rms=np.array([1e-6, 2e-6]) * (i % 2), disturbances=terms))
    return out


@pytest.mark.parametrize("noise_terms", [True, False], ids=["with-noise-terms", "shared-disturbance-only"])
def test_k_runs_in_one_call_equal_separate_runs_and_sil(case1_sc, noise_terms):
    scs = varied(case1_sc, 10)  # 10 instances: one full block of lanes and a padded one (K = 1: lane by lane)
    if not noise_terms:
        scs = [dataclasses.replace(sc, disturbances=case1_sc.disturbances) for sc in scs]
    dur, after = 0.02, 0.012
    res = batch.run_batch(scs, duration=dur, after=after)
    assert len(res) == 10
    for i in (0, 3, 8, 9):
        alone = batch.run_batch([scs[i]], duration=dur, after=after)[0]
        assert without_timing(alone) == without_timing(res[i])
        run = sil.run(scs[i], duration=dur, trace_every=1)
        assert without_timing(run.online) == {k: v for k, v in without_timing(res[i]).items()
                                              if k != "true_error_after_max"}
        k0 = int(np.flatnonzero(np.arange(run.steps) * run.h >= after)[0])
        assert res[i]["true_error_after_max"] == np.max(np.abs(run.Xr - run.X)[k0:], axis=0).tolist()
        assert res[i]["error"] is None and set(res[i]["step_ns"]) == set(run.online["step_ns"])
    # the runs differ from each other (the per-instance inputs are used)
    assert len({r["true_error"]["max_abs"][0] for r in res}) == 10


def test_a_batch_with_different_shared_signals_is_split_and_still_equal(case1_sc):
    a = case1_sc
    b = dataclasses.replace(case1_sc, ref_amplitude=np.array([0.5, 1.0]), nan_steps=(50,))
    res = batch.run_batch([a, b, a], duration=0.005)
    for sc, r in zip((a, b, a), res):
        assert without_timing(r) == {**without_timing(sil.run(sc, duration=0.005).online),
                                     "true_error_after_max": r["true_error_after_max"]}
    assert res[1]["status_counts"] == {"ERR_INPUT": 1} and res[0]["status_counts"] == {}


@pytest.mark.parametrize("key,value", [("dob", False), ("precision", "float"), ("fast_pow", True),
                                       ("duration", 0.5), ("substeps", 2), ("step", None)])
def test_run_batch_rejects_scenarios_that_do_not_share_the_controller(case1_sc, key, value):
    other = dataclasses.replace(case1_sc, **{key: value}, source="other.toml")
    with pytest.raises(TsgError, match=rf"other\.toml: {key} = .* differs from the first scenario's"):
        batch.run_batch([case1_sc, other])
    if key == "duration":  # an explicit duration overrides both
        assert len(batch.run_batch([case1_sc, other], duration=0.002)) == 2


def test_run_batch_rejects_a_header_of_another_design(case1_sc):
    from conftest import GAINS

    other = dataclasses.replace(case1_sc, header=GAINS / "paper_case2.h", source="other.toml")
    with pytest.raises(TsgError, match=r"other\.toml: header = "):
        batch.run_batch([case1_sc, other], duration=0.002)


def test_seeded_batch_runs_are_reproducible_and_seeds_matter(case1_sc):
    scs = varied(case1_sc, 3)
    a = batch.run_batch(scs, duration=0.01)
    b = batch.run_batch(scs, duration=0.01)
    assert [without_timing(x) for x in a] == [without_timing(x) for x in b]
    c = batch.run_batch([dataclasses.replace(scs[1], sensor_seed=77)], duration=0.01)[0]
    assert c["estimation_error"] != a[1]["estimation_error"]
    d = batch.run_batch([dataclasses.replace(scs[1], disturbances=scs[1].disturbances[:1] + (
        dataclasses.replace(scs[1].disturbances[1], seed=5),))], duration=0.01)[0]
    assert d["dob_error_rms"] != a[1]["dob_error_rms"]


# --------------------------------------------------------------------------------------
# the random streams: xoshiro256** seeded by SplitMix64, ziggurat normals
# --------------------------------------------------------------------------------------

def _splitmix(x: int) -> tuple[int, int]:
    x = (x + 0x9E3779B97F4A7C15) & MASK
    z = x
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    return x, z ^ (z >> 31)


class _Xoshiro:
    """xoshiro256** as Blackman and Vigna publish it, seeded and turned into normals as csrc/host/tsg_rng.h says."""

    def __init__(self, seed: int, domain: int) -> None:
        x = (seed ^ domain) & MASK
        self.s = []
        for _ in range(4):
            x, z = _splitmix(x)
            self.s.append(z)

    def next(self) -> int:
        s = self.s
        rotl = lambda v, k: ((v << k) | (v >> (64 - k))) & MASK  # noqa: E731
        result = (rotl((s[1] * 5) & MASK, 7) * 9) & MASK
        t = (s[1] << 17) & MASK
        s[2] ^= s[0]
        s[3] ^= s[1]
        s[1] ^= s[2]
        s[0] ^= s[3]
        s[2] ^= t
        s[3] = rotl(s[3], 45)
        return result

    def _open(self) -> float:
        return ((self.next() >> 11) + 0.5) * 2.0 ** -53

    def normal(self) -> float:
        x, r = ZIG
        while True:
            w = self.next()
            i = w & 0x7F
            u = 2.0 * ((w >> 11) * 2.0 ** -53) - 1.0
            if abs(u) < r[i]:
                return u * x[i]
            if i == 0:
                while True:
                    a = math.log(self._open()) / ZIG_R
                    b = math.log(self._open())
                    if not -2.0 * b < a * a:
                        return a - ZIG_R if u < 0 else ZIG_R - a
            v = u * x[i]
            f0 = math.exp(-0.5 * (x[i] * x[i] - v * v))
            f1 = math.exp(-0.5 * (x[i + 1] * x[i + 1] - v * v))
            if f1 + self._open() * (f0 - f1) < 1.0:
                return v

    def normal2(self) -> tuple[float, float]:
        return self.normal(), self.normal()


def _ziggurat(c: int = 128, r: float = 3.442619855899, v: float = 9.91256303526217e-3):
    """Doornik's ZIGNOR tables: layer edges x[0..c] and the ratios x[i+1] / x[i]."""
    x = [0.0] * (c + 1)
    f = math.exp(-0.5 * r * r)
    x[0], x[1] = v / f, r
    for i in range(2, c):
        x[i] = math.sqrt(-2 * math.log(v / x[i - 1] + f))
        f = math.exp(-0.5 * x[i] * x[i])
    return x, [x[i + 1] / x[i] for i in range(c)]


ZIG_R = 3.442619855899
ZIG = _ziggurat()


def test_splitmix_seeding_has_the_published_first_output():
    mod = core_module()
    g = mod.ffi.new("tsg_rng_t *")
    mod.lib.tsg_rng_seed(g, 0, mod.lib.TSG_RNG_SENSOR)
    assert g.s[0] == 0xE220A8397B1DCDAF  # SplitMix64 from state 0 (Vigna's reference output)


@pytest.mark.parametrize("seed,domain", [(0, "TSG_RNG_SENSOR"), (12345, "TSG_RNG_DISTURBANCE"),
                                         (-1 & MASK, "TSG_RNG_SENSOR")])
def test_c_streams_equal_the_published_algorithms(seed, domain):
    mod = core_module()
    ffi, lib = mod.ffi, mod.lib
    g = ffi.new("tsg_rng_t *")
    lib.tsg_rng_seed(g, seed, getattr(lib, domain))
    ref = _Xoshiro(seed, getattr(lib, domain))
    assert [lib.tsg_rng_next(g) for _ in range(50)] == [ref.next() for _ in range(50)]
    out = np.empty(200_000)  # enough draws to pass through the tail (1 in ~1000) and the wedges
    lib.tsg_rng_normals(g, 100_000, ffi.cast("double *", out.ctypes.data))
    assert out.tolist() == [z for _ in range(100_000) for z in ref.normal2()]
    assert np.abs(out).max() > ZIG_R


def test_c_normals_have_normal_statistics():
    mod = core_module()
    g = mod.ffi.new("tsg_rng_t *")
    mod.lib.tsg_rng_seed(g, 7, mod.lib.TSG_RNG_SENSOR)
    n = 200_000
    z = np.empty(2 * n)
    mod.lib.tsg_rng_normals(g, n, mod.ffi.cast("double *", z.ctypes.data))
    se = 1 / math.sqrt(2 * n)
    assert abs(z.mean()) < 5 * se
    assert abs(z.var() - 1) < 5 * math.sqrt(2) * se
    assert abs(np.mean(z ** 3)) < 5 * math.sqrt(15) * se and abs(np.mean(z ** 4) - 3) < 0.05
    assert abs(np.corrcoef(z[0::2], z[1::2])[0, 1]) < 5 / math.sqrt(n)  # the two values of a pair
    assert abs(np.corrcoef(z[:-1], z[1:])[0, 1]) < 5 / math.sqrt(2 * n)
    assert abs(np.mean(np.abs(z) < 1) - 0.6826894921) < 0.005


def test_sensor_noise_of_the_loop_is_white_with_the_given_rms(case1_sc):
    sc = dataclasses.replace(case1_sc, noise_rms=np.array([1e-4, 3e-4]), sensor_seed=11)
    run = sil.run(sc, duration=0.3)
    e = run.y - run.X[:, :2]
    assert np.all(np.abs(e.mean(axis=0)) < 5 * np.array([1e-4, 3e-4]) / math.sqrt(len(e)))
    np.testing.assert_allclose(np.sqrt(np.mean(e ** 2, axis=0)), [1e-4, 3e-4], rtol=0.02)
    for j in range(2):
        assert abs(np.corrcoef(e[:-1, j], e[1:, j])[0, 1]) < 5 / math.sqrt(len(e))


def test_ou_noise_of_the_loop_has_its_rms_and_autocorrelation(case1_sc):
    bw = 20000.0
    term = DisturbanceTerm("noise", rms=np.array([0.5, 0.2]), bandwidth=bw, seed=4)
    sc = dataclasses.replace(case1_sc, disturbances=(term,))
    run = sil.run(sc, duration=0.3)  # d at t_k: the process sampled every h
    d = run.d
    n_eff = len(d) * (1 - math.exp(-bw * run.h)) / (1 + math.exp(-bw * run.h))
    assert np.all(np.abs(d.mean(axis=0)) < 5 * np.array([0.5, 0.2]) / math.sqrt(n_eff))
    np.testing.assert_allclose(np.sqrt(np.mean(d ** 2, axis=0)), [0.5, 0.2], rtol=0.05)
    rho = math.exp(-bw * run.h)  # exp(-bandwidth dt) per grid point, 2 S grid points per step
    for j in range(2):
        assert abs(np.corrcoef(d[:-1, j], d[1:, j])[0, 1] - rho) < 0.02
        assert abs(np.corrcoef(d[:-5, j], d[5:, j])[0, 1] - rho ** 5) < 0.03
    assert abs(np.corrcoef(d[:, 0], d[:, 1])[0, 1]) < 0.05  # the axes are independent


# --------------------------------------------------------------------------------------
# the sampled timing (the controller hook: tests/test_pil.py)
# --------------------------------------------------------------------------------------

def test_timing_is_sampled_every_n_th_step(case1_sc):
    ctl, coef, ts = sil.build_controller(case1_sc)
    ctl.reset(case1_sc.xhat0)
    core = ctl.binding
    n, every = 200, 7
    loop = sil.BatchLoop(core, [(case1_sc, coef)], [core.instance], float(ctl.params.h), ts, n, ctl.nu, None,
                     timing_every=every)
    ns = np.zeros(n, dtype=np.int64)
    loop.run(n, {"step_ns": ns})
    timed = np.arange(n) % every == 0
    assert np.all(ns[~timed] == -1) and np.all(ns[timed] >= 0)
    assert loop.metrics[0].timed == timed.sum() and loop.metrics[0].done == n
    assert int(loop.b.timed_steps) == timed.sum()
    res = loop.online(0)
    assert res["step_ns"]["max"] == float(ns[timed].max())
    assert res["step_ns"]["median"] == float(np.median(ns[timed]))
    assert res["deadline_misses"] == int(np.count_nonzero(ns[timed] > res["budget_ns"]))


def test_timing_every_must_be_positive(case1_sc):
    with pytest.raises(TsgError, match="timing_every must be"):
        batch.run_batch([case1_sc], duration=0.001, timing_every=0)


def test_a_run_that_blows_up_returns_its_metrics_and_leaves_the_others_alone(case1_sc):
    bad = dataclasses.replace(case1_sc, x0=np.array([1e80, 1e80, 0.0, 0.0]), xhat0=case1_sc.x0)
    good, blown, good2 = batch.run_batch([case1_sc, bad, case1_sc], duration=0.01)
    assert blown["error"] is None and blown["steps"] == good["steps"]
    assert all(math.isnan(v) for v in blown["true_error_after_max"] + blown["true_error"]["max_abs"])
    assert blown["status_counts"]["ERR_INPUT"] == blown["steps"] - 1  # the step refuses the non-finite y
    alone = batch.run_batch([case1_sc], duration=0.01)[0]
    assert without_timing(good) == without_timing(alone) == without_timing(good2)


def test_a_force_design_batch_keeps_sigma_and_equals_sil():
    f = load_scenario("force_case1")
    runs = [dataclasses.replace(f, plant_uncertainty={"c2": 0.05 * i}, sensor_seed=i,
                                noise_rms=np.array([1e-6, 1e-6])) for i in range(9)]
    res = batch.run_batch(runs, duration=0.01)
    for i in (0, 8):
        on = sil.run(runs[i], duration=0.01).online
        assert "sigma" in res[i] and res[i]["sigma"] == on["sigma"]
        assert {k: v for k, v in without_timing(res[i]).items() if k != "true_error_after_max"} == without_timing(on)


def test_lanes_is_the_c_loops_block_and_campaign_chunks_fill_it(case1_sc):
    from tsgyro_rt import campaign

    ctl, _, _ = sil.build_controller(case1_sc)
    assert batch.LANES == int(ctl.binding.lib.TSG_SIL_LANES)
    assert campaign.default_chunk(48, 1) == 16  # 12 runs a chunk would integrate 16 lanes
    assert campaign.default_chunk(20, 1) == 5 and campaign.default_chunk(10_000, 2) == campaign.MAX_CHUNK
    assert all(campaign.default_chunk(n, w) % batch.LANES == 0 or campaign.default_chunk(n, w) <= batch.LANES
               for n in range(1, 3000, 7) for w in (1, 2, 3, 8))


def _lean_view(full: dict, force: bool) -> dict:
    """The keys of a lean run's metrics, taken from the full metrics of the same run."""
    out = {"duration": full["duration"], "steps": full["steps"], "s": {"settling_time": full["s"]["settling_time"]},
           "dob_error_rms": full["dob_error_rms"], "control": {"rms": full["control"]["rms"]},
           "budget_ns": full["budget_ns"], "status_counts": full["status_counts"],
           "true_error_after_max": full["true_error_after_max"]}
    if force:
        out["sigma"] = {"settling_time": full["sigma"]["settling_time"]}
    return out


def _same_nan(a: object, b: object) -> bool:
    """Equal, NaN equal to NaN (json-like nested values)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same_nan(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same_nan(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def test_lean_metrics_equal_the_full_metrics_of_a_campaigns_columns(case1_sc):
    """A campaign's loop accumulates its columns only: the same values, NaN faults and blow-ups included."""
    scs = varied(case1_sc, 9)
    scs[2] = dataclasses.replace(scs[2], nan_steps=(5, 6, 400))
    scs[4] = dataclasses.replace(scs[4], x0=np.array([1e80, 1e80, 0.0, 0.0]))
    scs = [dataclasses.replace(sc, s_band=[1e-6, 1e-4, 1e-3][i % 3]) for i, sc in enumerate(scs)]
    groups = [scs, [dataclasses.replace(load_scenario("force_case1"), plant_uncertainty={"c2": 0.05 * i},
                                        sensor_seed=i, noise_rms=np.array([1e-6, 1e-6]), s_band=1e-4,
                                        act_max=np.array([30.0, 30.0]) if i % 2 else np.zeros(2))
                for i in range(9)]]
    for force, group in enumerate(groups):
        full = batch.run_batch(group, duration=0.25, after=0.1)
        lean = batch.run_batch(group, duration=0.25, after=0.1, lean=True)
        for f, ln in zip(full, lean):
            assert set(ln["step_ns"]) == {"median", "max"} and ln["error"] is None
            assert _same_nan({k: v for k, v in ln.items() if k not in ("step_ns", "deadline_misses", "error")},
                             _lean_view(f, bool(force)))
        settled = [t for ln in lean for t in ln["sigma" if force else "s"]["settling_time"]]
        assert any(t is not None and 0.0 < t < 0.25 for t in settled)  # settling is exercised
        assert None in [t for ln in lean for t in ln["s"]["settling_time"]]  # and a run that does not settle
        if not force:  # the NaN faults and the blow-up are counted
            assert lean[2]["status_counts"]["ERR_INPUT"] == 3 and lean[4]["status_counts"]["ERR_INPUT"] > 3

