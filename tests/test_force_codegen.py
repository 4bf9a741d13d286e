"""The design-specialized step of a force design: bit identity with the generic step and the reference."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import GAINS
from test_codegen import _outputs  # u, xhat, lhat, status of the cases and the walk, as one array
from tsgyro_rt.codegen import step_source
from tsgyro_rt.controller import Controller
from tsgyro_rt.equivalence import random_cases, random_walk
from tsgyro_rt.export import header_for_params
from tsgyro_rt.reference import ReferenceController


@pytest.fixture(scope="module")
def inputs():
    return random_cases(1000, seed=31), random_walk(3000, seed=32)


def _odd_force(params):
    """A force design with an exponent by exp2/log2 (4/5: the fast-pow path), a lambda of 1 and a limit."""
    return params.with_(alpha=np.array([0.8, 0.875, 0.0, 0.0]), beta=np.array([1.25, 1.4, 0.0, 0.0]),
                        lam=np.array([50.0, 1.0]), u_max=np.array([0.0, 40.0, 0.0, 0.0]))


def test_force_step_file_is_two_input(tmp_path):
    text = (GAINS / "force_case1_step.c").read_text()
    assert "tsg_check_step_inputs_n(y, r, v, u, 2)" in text and "tsg_zero_u_n(u, 2)" in text
    assert "u[1] = u1;" in text and "u[2]" not in text and "u2" not in text
    assert "s = (r[2] - xh2) + (TSG_R(50.0) * (r[0] - xh0));" in text
    assert "xn0 = xh0 + (TSG_R(1e-05) * f0);" in text


@pytest.mark.parametrize("precision,fast_pow", [("double", False), ("double", True), ("float", False),
                                                ("float", True)])
def test_force_specialized_step_is_bit_identical(tmp_path, inputs, precision, fast_pow):
    p = _odd_force(Controller.from_header(GAINS / "force_case1.h").params)
    (tmp_path / "odd.h").write_text(header_for_params(p, "odd", comment="test constants"))
    (tmp_path / "odd_step.c").write_text(step_source(p, "odd", "odd.h"))
    cases, walk = inputs
    gen = Controller.from_header(tmp_path / "odd.h", precision=precision, fast_pow=fast_pow)
    spec = Controller.from_header(tmp_path / "odd.h", precision=precision, fast_pow=fast_pow,
                                  step=tmp_path / "odd_step.c")
    assert gen.nu == spec.nu == 2
    a, b = _outputs(gen, cases, walk), _outputs(spec, cases, walk)
    assert a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64)), f"{np.sum(a != b)} differ"
    sat = [spec.step(y, r, v)[1] for _, steps in cases[:300] for y, r, v in steps]
    assert any(s & 0x4 for s in sat)
    if precision == "double":
        ref = ReferenceController(p, fast_pow=fast_pow)
        c = _outputs(_RefAdapter(ref), cases, walk)
        assert np.array_equal(c.view(np.int64), b.view(np.int64))


class _RefAdapter:
    """The reference with the Controller methods _outputs uses."""

    def __init__(self, ref: ReferenceController) -> None:
        self.ref = ref

    def reset(self, x0):
        self.ref.reset(x0)

    def step(self, y, r, v):
        return self.ref.step(y, r, v)

    @property
    def xhat(self):
        return self.ref.xhat

    @property
    def lhat(self):
        return self.ref.lhat

    def run(self, Y, R, V):
        out = self.ref.run(Y, R, V)

        class R_:
            u, xhat, lhat, status = out["u"], out["xhat"], out["lhat"], out["status"]
        return R_


def test_force_specialized_fault_path():
    spec = Controller.from_header(GAINS / "force_case1.h", step=GAINS / "force_case1_step.c")
    b = spec.binding
    spec.reset(np.array([0.005, 0.015, 0.0, 0.0]))
    x = spec.xhat
    u = b.ffi.new("tsg_real_t[4]", [7.0] * 4)
    y = b.ffi.new("tsg_real_t[2]", [float("nan"), 0.0])
    r = b.ffi.new("tsg_real_t[4]")
    st = int(b.lib.tsg_step(b.instance, y, r, r, u))
    assert st == 0x0100 and [u[j] for j in range(4)] == [0.0, 0.0, 7.0, 7.0] and np.array_equal(spec.xhat, x)
    y[0] = 0.0
    r[0] = 1e300
    r[2] = 1e300
    u[0] = 7.0
    st = int(b.lib.tsg_step(b.instance, y, r, r, u))
    assert st == 0x0200 and [u[j] for j in range(4)] == [0.0, 0.0, 7.0, 7.0] and np.array_equal(spec.xhat, x)
