"""The step over the lanes of the batched loop (codegen.lanes_source, tsg_step_lanes): the bits of the
specialized step, lane by lane, for every built-in design and the constants that reach every folding rule."""

from __future__ import annotations

import dataclasses
import subprocess
from pathlib import Path

import numpy as np
import pytest
from test_batch import _same_nan
from test_codegen import CSRC, DESIGNS, GAINS, STRICT, _precision_sensitive, _unusual_params

from tsgyro_rt import batch, sil
from tsgyro_rt.codegen import lanes_source, step_source
from tsgyro_rt.controller import Controller
from tsgyro_rt.equivalence import random_cases
from tsgyro_rt.export import header_for_params
from tsgyro_rt.scenario import DisturbanceTerm, load_scenario

LANES = 8


def _blocks(n: int, seed: int, big: float = 1e300) -> list[tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray, np.ndarray]]]]:
    """n blocks of 8 lanes: start states and two steps of (y per lane, shared r, shared v).

    Built from :func:`random_cases` (the sector bound, |s| from 1e-300 to 1e6, large magnitudes);
    besides, in every fifth block some lanes start at xhat = r but for one component (s = 0
    exactly), one lane measures NaN (the block falls back to the scalar step), or one lane's
    state is ``big`` (finite, its results are not).
    """
    rng = np.random.default_rng(seed)
    cases = random_cases(LANES * n, seed)
    out = []
    for b in range(n):
        cs = cases[LANES * b:LANES * (b + 1)]
        x0 = np.array([c[0] for c in cs])
        steps = [(np.array([c[1][k][0] for c in cs]), cs[0][1][k][1], cs[0][1][k][2]) for k in range(2)]
        kind = b % 5
        if kind == 1:  # s = 0 in three components of four lanes
            for lane in range(4):
                x0[lane] = steps[0][1]
                x0[lane, rng.integers(0, 4)] += rng.normal()
        elif kind == 2:
            steps[1][0][3] = [np.nan, 0.0]
        elif kind == 3:
            x0[5] = [big, -big, big, big]
        out.append((x0, steps))
    return out


def _outputs(ctl: Controller, blocks: list, lanes: bool) -> np.ndarray:
    """xhat, lhat, u and status of every lane after every step, by tsg_step_lanes or lane by lane."""
    b = ctl.binding
    ffi, lib = b.ffi, b.lib
    rows = []
    for x0, steps in blocks:
        inst = ffi.new("tsg_instance_t[]", LANES)
        ptrs = ffi.new("tsg_instance_t *[]", [inst + lane for lane in range(LANES)])
        for lane in range(LANES):
            assert lib.tsg_init(inst + lane, b.params) == 0
            lib.tsg_reset(inst + lane, ffi.new("tsg_real_t[4]", [float(v) for v in x0[lane].astype(b.dtype)]))
        for Y, r, v in steps:
            y = ffi.new("tsg_real_t[][2]", [[float(a) for a in row.astype(b.dtype)] for row in Y])
            rc = ffi.new("tsg_real_t[4]", [float(a) for a in r.astype(b.dtype)])
            vc = ffi.new("tsg_real_t[4]", [float(a) for a in v.astype(b.dtype)])
            u = ffi.new("tsg_real_t[][4]", LANES)
            st = ffi.new("uint32_t[]", LANES)
            if lanes:
                lib.tsg_step_lanes(ptrs, y, rc, vc, u, st)
            else:
                for lane in range(LANES):
                    st[lane] = lib.tsg_step(inst + lane, y[lane], rc, vc, u[lane])
            for lane in range(LANES):
                rows.append(np.r_[list(inst[lane].xhat), list(inst[lane].lhat), list(u[lane]), float(st[lane])])
    return np.concatenate(rows)


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))


def _big(ctl: Controller) -> float:
    return float(np.finfo(ctl.binding.dtype).max) / 4


def _check(ctl: Controller, n: int = 60, seed: int = 3) -> None:
    blocks = _blocks(n, seed, _big(ctl))
    a, b = _outputs(ctl, blocks, lanes=True), _outputs(ctl, blocks, lanes=False)
    assert _same_bits(a, b), f"{np.sum(a != b)} of {a.size} differ"
    status = b.reshape(-1, 11)[:, 10].astype(np.int64)  # the status of every lane and step
    lib = ctl.binding.lib
    assert (status == lib.TSG_STATUS_ERR_NUMERIC).any() and (status == lib.TSG_STATUS_ERR_INPUT).any()
    assert ((status & lib.TSG_STATUS_ERR_MASK) == 0).sum() > len(status) // 2  # most steps are taken


VARIANTS = [("double", False), ("float", True)]


@pytest.mark.parametrize("stem", DESIGNS)
@pytest.mark.parametrize("precision,fast_pow", VARIANTS)
def test_the_step_over_lanes_has_the_specialized_steps_bits(stem, precision, fast_pow):
    ctl = Controller.from_header(GAINS / f"{stem}.h", precision=precision, fast_pow=fast_pow,
                                 step=GAINS / f"{stem}_step.c")
    assert hasattr(ctl.binding.lib, "tsg_step_lanes")
    _check(ctl)


@pytest.mark.parametrize("make", [_unusual_params, _precision_sensitive])
@pytest.mark.parametrize("precision,fast_pow", [("double", False), ("float", False), ("float", True)])
def test_every_folding_rule_and_limit_keeps_the_bits_over_lanes(tmp_path, case1_params, make, precision, fast_pow):
    p = make(case1_params)
    # the files of test_codegen's tests of the same constants (the same builds)
    name, comment = ("odd", "test constants") if make is _unusual_params else ("d", None)
    (tmp_path / f"{name}.h").write_text(header_for_params(p, name, **({"comment": comment} if comment else {})))
    (tmp_path / f"{name}_step.c").write_text(step_source(p, name, f"{name}.h"))
    ctl = Controller.from_header(tmp_path / f"{name}.h", precision=precision, fast_pow=fast_pow,
                                 step=tmp_path / f"{name}_step.c")
    _check(ctl, n=120)
    if make is _unusual_params:  # the limits saturate in the lanes too
        blocks = _blocks(120, 3, _big(ctl))
        st = _outputs(ctl, blocks, lanes=True).reshape(-1, 11)[:, 10].astype(np.int64)
        assert (st & int(ctl.binding.lib.TSG_STATUS_SATURATED)).any()


@pytest.mark.parametrize("cc", ["gcc", "clang"])
def test_the_step_over_lanes_compiles_warning_free(tmp_path, case1_params, cc):
    for i, p in enumerate((case1_params, _unusual_params(case1_params), _precision_sensitive(case1_params))):
        src = tmp_path / f"lanes{i}.c"
        src.write_text(lanes_source(p))
        for extra in ([], ["-DTSG_USE_FLOAT"], ["-DTSG_FAST_POW"], ["-DTSG_USE_FLOAT", "-DTSG_FAST_POW"]):
            r = subprocess.run([cc, *STRICT, "-O2", "-DTSG_SPECIALIZED_STEP", *extra, f"-I{CSRC}", "-c", str(src),
                                "-o", str(tmp_path / "o.o")], capture_output=True, text=True)
            assert r.returncode == 0 and r.stderr == "", f"{cc} {extra} {i}: {r.stderr}"


def _used(monkeypatch: pytest.MonkeyPatch) -> list[bool]:
    """Whether each call of the batched loop had the step over lanes (recorded from its configuration)."""
    seen: list[bool] = []
    orig = sil.BatchLoop.run

    def run(self, m, trace=None):  # type: ignore[no-untyped-def]
        seen.append(self.cfg.step_lanes != self.ffi.NULL)
        return orig(self, m, trace)

    monkeypatch.setattr(sil.BatchLoop, "run", run)
    return seen


def _strip(res: dict) -> dict:
    return {k: v for k, v in res.items() if k not in ("step_ns", "deadline_misses")}


@pytest.mark.parametrize("name", ["paper_case1", "force_case1", "paper_case1_aug"])
def test_batches_are_the_same_with_and_without_the_step_over_lanes(name, monkeypatch):
    base = load_scenario(name)
    rng = np.random.default_rng(5)
    scs = []
    for i in range(11):  # one full block of lanes and three instances one by one
        terms = base.disturbances + (DisturbanceTerm("noise", rms=np.array([0.2, 0.1]) * (i % 2), bandwidth=300.0,
                                                     seed=40 + i),)
        scs.append(dataclasses.replace(base, plant_uncertainty={"c1": float(rng.normal(0, 0.05))}, sensor_seed=i,
                                       noise_rms=np.array([1e-6, 1e-6]) * (i % 3), disturbances=terms,
                                       nan_steps=(7, 300) if i == 4 else ()))
    scs[6] = dataclasses.replace(scs[6], x0=np.array([1e80, 1e80, 0.0, 0.0]))  # blows up
    seen = _used(monkeypatch)
    with_lanes = batch.run_batch(scs, duration=0.01, after=0.004, timing_every=5)
    assert seen and all(seen)
    seen.clear()
    without = batch.run_batch(scs, duration=0.01, after=0.004, timing_every=5, lanes=False)
    assert seen and not any(seen)
    assert _same_nan([_strip(a) for a in with_lanes], [_strip(b) for b in without])
    assert with_lanes[4]["status_counts"]["ERR_INPUT"] == 2


def test_no_step_over_lanes_without_a_specialized_step_or_with_a_step_hook(monkeypatch):
    base = load_scenario("paper_case1")
    seen = _used(monkeypatch)
    batch.run_batch([dataclasses.replace(base, step=None)] * 8, duration=0.001)
    assert seen and not any(seen)
    assert Path(base.step).name == "paper_case1_step.c"


def test_a_step_file_the_generator_did_not_write_gets_no_step_over_lanes(tmp_path):
    """The lanes are written from the header's constants: a step edited by hand (still accepted by
    tsg_init) would not match them, so its build has none and the loop steps one instance at a time."""
    header = tmp_path / "paper_case1.h"
    header.write_bytes((GAINS / "paper_case1.h").read_bytes())
    text = (GAINS / "paper_case1_step.c").read_text()
    assert "    u0 = (v[0] - f0) + g0;" in text
    renamed = tmp_path / "renamed_step.c"  # only the banner differs from the generator's: lanes
    renamed.write_text(text.replace("paper_case1_step.c", "renamed_step.c"))
    edited = tmp_path / "edited_step.c"
    edited.write_text(text.replace("    u0 = (v[0] - f0) + g0;", "    u0 = v[0] - (f0 - g0);"))
    assert hasattr(Controller.from_header(header, step=renamed).binding.lib, "tsg_step_lanes")
    assert not hasattr(Controller.from_header(header, step=edited).binding.lib, "tsg_step_lanes")
