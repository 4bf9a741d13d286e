"""Every C pointer held across the Python boundary keeps its owner alive: a controller's instance its
parameters (inst->params), a PIL step hook its session. Checked after a garbage collection and thousands of
allocations that reuse freed memory."""

from __future__ import annotations

import gc
import weakref

import numpy as np

from conftest import GAINS
from test_target import _need_cross
from tsgyro_rt.controller import Controller, core_module


def scribble(precision: str = "double", count: int = 3000) -> list:
    """Collect garbage, then fill many blocks of a tsg_params_t's size with garbage (reusing freed memory)."""
    gc.collect()
    ffi = core_module(precision).ffi
    size = ffi.sizeof("tsg_params_t")
    noise = np.random.default_rng(11).standard_normal(size // 8 + 1).tobytes()[:size]
    blocks = []
    for _ in range(count):
        b = ffi.new("char[]", size)
        ffi.memmove(b, noise, size)
        blocks.append(b)
    return blocks


def test_a_controllers_instance_alone_keeps_its_parameters(case1_params):
    """Binding.instance kept, the controller and its binding dropped: the C step still reads its own constants."""
    ref = Controller(case1_params)  # first: its own parameters must not take the freed block
    binding = Controller(case1_params).binding
    ffi, lib, inst = binding.ffi, binding.lib, binding.instance
    del binding
    junk = scribble()
    rng = np.random.default_rng(2)
    u = ffi.new("tsg_real_t[4]")
    for _ in range(200):
        y, r, v = rng.normal(0, 0.02, 2), rng.normal(0, 0.02, 4), rng.normal(0, 300.0, 4)
        st = lib.tsg_step(inst, ffi.new("tsg_real_t[2]", list(y)), ffi.new("tsg_real_t[4]", list(r)),
                          ffi.new("tsg_real_t[4]", list(v)), u)
        want, want_st = ref.step(y, r, v)
        assert st == want_st and np.array_equal([u[j] for j in range(4)], want)
        assert np.array_equal([inst.xhat[j] for j in range(4)], ref.xhat)
    assert len(junk) == 3000


def test_a_pil_step_hook_keeps_its_session_alive():
    """The (function, context) pair of PilSession.step_hook holds the session its context points into."""
    _need_cross()
    from tsgyro_rt import pil, sil
    from tsgyro_rt.scenario import load_scenario

    sc, _ = pil.pil_scenario(load_scenario("paper_case1"))
    setup = sil.prepare(sc, duration=1e-4)
    session = pil.PilSession(pil.build_image(setup), setup.steps, np.asarray(sc.xhat0), 168.0, 1e5)
    alive = weakref.ref(session)
    hook = session.step_hook(setup.ctl.binding.ffi)
    del session
    gc.collect()
    assert alive() is not None  # the context points into it
    scribble()
    run = sil.execute(setup, step_hook=hook)
    host = sil.execute(sil.prepare(sc, duration=1e-4))
    assert np.array_equal(run.u, host.u) and alive().steps_done == setup.steps
    del hook
    gc.collect()
    assert alive() is None  # and nothing more


def test_header_controllers_keep_their_module(tmp_path):
    """A controller compiled with a header: the instance keeps the module whose static constants it points to."""
    ref = Controller.from_header(GAINS / "paper_case1.h")
    binding = Controller.from_header(GAINS / "paper_case1.h").binding
    inst, lib, ffi = binding.instance, binding.lib, binding.ffi
    del binding
    scribble()
    u = ffi.new("tsg_real_t[4]")
    y, r, v = [0.005, 0.015], [0.0, 0.0, 4.17, 6.132], [4.17, 6.132, 0.0, 0.0]
    st = lib.tsg_step(inst, ffi.new("tsg_real_t[2]", y), ffi.new("tsg_real_t[4]", r), ffi.new("tsg_real_t[4]", v), u)
    want, want_st = ref.step(y, r, v)
    assert st == want_st and np.array_equal([u[j] for j in range(4)], want)
