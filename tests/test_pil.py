"""Processor-in-the-loop: the SIL loop's controller hook."""

from __future__ import annotations

import numpy as np
import pytest

from tsgyro_rt import sil
from tsgyro_rt.scenario import load_scenario


# --------------------------------------------------------------------------------------
# the hook of the C SIL loop (no emulator needed)
# --------------------------------------------------------------------------------------

def test_sil_step_hook_replaces_tsg_step_and_the_loop_records_its_state():
    sil_scenario = load_scenario("paper_case1")
    setup = sil.prepare(sil_scenario, duration=1e-3)
    plain = sil.execute(setup)
    core = setup.ctl.binding
    ffi, lib = core.ffi, core.lib
    calls = []

    def same(ctx, inst, y, r, v, u):
        calls.append(1)
        return lib.tsg_step(inst, y, r, v, u)

    def shifted(ctx, inst, y, r, v, u):  # a "target" whose estimate differs: the loop must record it
        st = lib.tsg_step(inst, y, r, v, u)
        inst.xhat[0] = inst.xhat[0] + 1.0
        u[0] = 7.0
        return st

    cb = ffi.callback("tsg_sil_step_fn", same)
    hooked = sil.execute(sil.prepare(sil_scenario, duration=1e-3), step_hook=(cb, ffi.NULL))
    assert len(calls) == setup.steps
    for key in ("u", "Xhat", "lhat", "X", "status"):
        assert np.array_equal(getattr(plain, key), getattr(hooked, key)), key
    cb2 = ffi.callback("tsg_sil_step_fn", shifted)
    other = sil.execute(sil.prepare(sil_scenario, duration=1e-3), step_hook=(cb2, ffi.NULL))
    assert np.all(other.u[:, 0] == 7.0)
    assert other.Xhat[1, 0] == pytest.approx(plain.Xhat[1, 0] + 1.0, abs=1e-6)
