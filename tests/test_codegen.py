"""Design-specialized step (tsgyro-rt synth --step): bit identity with the generic step, guard, builds."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from conftest import CSRC, GAINS, make_gains_command

from tsgyro_rt.cli import main
from tsgyro_rt.codegen import step_source
from tsgyro_rt.controller import Controller
from tsgyro_rt.equivalence import random_cases, random_walk
from tsgyro_rt.export import header_for_params
from tsgyro_rt.reference import ReferenceController

STRICT = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wconversion", "-Wdouble-promotion", "-Wshadow",
          "-Wstrict-prototypes", "-Wmissing-prototypes", "-Werror"]
DESIGNS = ("paper_case1", "paper_case2", "paper_printed", "force_case1", "force_case2", "paper_case1_aug",
           "force_case1_aug")


def _outputs(ctl, cases, walk, trace=None) -> np.ndarray:
    """u, xhat, lhat, status of every step of the random cases, a random walk and a trace, as one array."""
    rows = []
    for x0, steps in cases:
        ctl.reset(x0)
        for y, r, v in steps:
            u, st = ctl.step(y, r, v)
            rows.append(np.r_[u, ctl.xhat, ctl.lhat, float(st)])
    for Y, R, V in [walk] + ([trace] if trace is not None else []):
        ctl.reset(None)
        res = ctl.run(Y, R, V)
        rows.append(np.c_[res.u, res.xhat, res.lhat, res.status.astype(float)].ravel())
    return np.concatenate([np.ravel(r) for r in rows])


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal to the bit, signs of zero included."""
    return a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))


def _signed_zero_cases(n: int = 256, seed: int = 5):
    """States and inputs made of +0 and -0 in random patterns: a folded sum must not turn +0 into -0."""
    rng = np.random.default_rng(seed)

    def zeros(k: int) -> np.ndarray:
        return np.where(rng.random(k) < 0.5, 0.0, -0.0)

    return [(zeros(4), [(zeros(2), zeros(4), zeros(4)) for _ in range(2)]) for _ in range(n)]


@pytest.fixture(scope="module")
def inputs():
    return random_cases(2000, seed=11) + _signed_zero_cases(), random_walk(5000, seed=12)


@pytest.mark.parametrize("stem", DESIGNS)
def test_committed_steps_are_current(stem):
    """gains/*_step.c is what the generator writes for the constants of the committed header."""
    params = Controller.from_header(GAINS / f"{stem}.h").params
    fresh = step_source(params, stem, f"{stem}.h", f"{stem}.toml", f"{stem}_step.c", make_gains_command(stem))
    assert (GAINS / f"{stem}_step.c").read_text() == fresh, "run `make gains`"


@pytest.mark.parametrize("stem,variants", [
    ("paper_case1", [("double", False), ("double", True), ("float", False), ("float", True)]),
    ("paper_case2", [("double", False), ("float", True)]),
    ("paper_printed", [("double", False), ("float", True)]),
    ("force_case1", [("double", False), ("double", True), ("float", False), ("float", True)]),
    ("force_case2", [("double", False), ("float", True)]),
    ("paper_case1_aug", [("double", False), ("double", True), ("float", False), ("float", True)]),
    ("force_case1_aug", [("double", False), ("float", False), ("float", True)]),
])
def test_specialized_step_is_bit_identical_to_the_generic_step(stem, variants, inputs, case1_trace):
    header, step = GAINS / f"{stem}.h", GAINS / f"{stem}_step.c"
    cases, walk = inputs
    for precision, fast_pow in variants:
        gen = Controller.from_header(header, precision=precision, fast_pow=fast_pow)
        spec = Controller.from_header(header, precision=precision, fast_pow=fast_pow, step=step)
        a = _outputs(gen, cases, walk, case1_trace)
        b = _outputs(spec, cases, walk, case1_trace)
        assert _same_bits(a, b), f"{stem} {precision} fast_pow={fast_pow}: {np.sum(a != b)} of {a.size} differ"


def _unusual_params(case1_params):
    """Constants that reach every folding rule: +-1 and 0 entries of A, rule-independent and zero entries
    of L, a limited input, exponents with 1..4 root factors and exponents by exp2/log2 on one side only."""
    A = case1_params.A.copy()
    A[:, 2, 3] = -1.0             # -1: a subtraction
    A[:, 3, 2] = 0.0              # 0 in every rule: left out
    A[3, 2, 1] = 0.0              # rule 4 zero, others not: the blend stays
    L = case1_params.L.copy()
    L[:, 0, 1] = 0.0              # zero in every rule: no term
    L[:, 1, 0] = 0.5              # same in every rule: no blend
    L[3, 2, 0] = 0.0              # rule 4 zero only
    L[:, 3, 1] = 1.0              # exactly 1 in every rule
    return case1_params.with_(
        A=A, L=L,
        alpha=np.array([0.5, 0.3, 0.625, 0.75]), beta=np.array([1.875, 2.0, 1.3, 3.875]),
        u_max=np.array([0.0, 40.0, 5e3, 0.0]))


@pytest.mark.parametrize("precision,fast_pow", [("double", False), ("float", True), ("float", False)])
def test_every_folding_rule_keeps_bit_identity(tmp_path, case1_params, inputs, precision, fast_pow):
    p = _unusual_params(case1_params)
    (tmp_path / "odd.h").write_text(header_for_params(p, "odd", comment="test constants"))
    (tmp_path / "odd_step.c").write_text(step_source(p, "odd", "odd.h"))
    text = (tmp_path / "odd_step.c").read_text()
    assert "- xh3)" in text and "(l31 * ey1)" in text and "l01" not in text and "a32" not in text
    assert "(((a * q2) * q4) * q8)" in text and "pb = (a * a);" in text
    cases, walk = inputs
    gen = Controller.from_header(tmp_path / "odd.h", precision=precision, fast_pow=fast_pow)
    spec = Controller.from_header(tmp_path / "odd.h", precision=precision, fast_pow=fast_pow,
                                  step=tmp_path / "odd_step.c")
    a, b = _outputs(gen, cases, walk), _outputs(spec, cases, walk)
    assert _same_bits(a, b), f"{np.sum(a != b)} of {a.size} differ"
    sat = [spec.step(y, r, v)[1] for _, steps in cases[:200] for y, r, v in steps]
    assert any(s & 0x4 for s in sat), "the limited inputs never saturated: the test misses the clamp code"
    if precision == "double" and not fast_pow:
        ref = ReferenceController(p)
        for x0, steps in cases[:300]:
            ref.reset(x0)
            spec.reset(x0)
            for y, r, v in steps:
                ur, sr = ref.step(y, r, v)
                uc, sc = spec.step(y, r, v)
                assert sr == sc and _same_bits(ur, uc) and _same_bits(ref.xhat, spec.xhat)


def test_tsg_init_rejects_other_parameters():
    """A specialized build runs only the constants it was generated for."""
    spec = Controller.from_header(GAINS / "paper_case1.h", step=GAINS / "paper_case1_step.c")
    ffi, lib = spec.binding.ffi, spec.binding.lib
    same = ffi.new("tsg_params_t *", spec.binding.params[0])
    inst = ffi.new("tsg_instance_t *")
    assert lib.tsg_init(inst, same) == 0
    for field, index in (("L", (2, 3, 1)), ("alpha", (1,)), ("h", None), ("u_max", (0,))):
        other = ffi.new("tsg_params_t *", spec.binding.params[0])
        if index is None:
            setattr(other, field, getattr(other, field) * 2.0)
        else:
            arr = getattr(other, field)
            for i in index[:-1]:
                arr = arr[i]
            arr[index[-1]] = arr[index[-1]] + 0.25
        assert lib.tsg_init(inst, other) == 0x0400, field


def test_specialized_step_argument_and_fault_paths():
    spec = Controller.from_header(GAINS / "paper_case1.h", step=GAINS / "paper_case1_step.c")
    ffi, lib = spec.binding.ffi, spec.binding.lib
    y, r, v, u = (ffi.new(f"tsg_real_t[{n}]") for n in (2, 4, 4, 4))
    assert lib.tsg_step(ffi.NULL, y, r, v, u) == 0x0400
    assert lib.tsg_step(spec.binding.instance, y, ffi.NULL, v, u) == 0x0400
    assert lib.tsg_step(ffi.new("tsg_instance_t *"), y, r, v, u) == 0x0400  # not initialized
    spec.reset([0.1, -0.2, 0.3, 0.4])
    u_, st = spec.step([np.nan, 0.0], [0.0] * 4, [0.0] * 4)
    assert st == 0x0100 and not u_.any() and np.array_equal(spec.xhat, [0.1, -0.2, 0.3, 0.4])
    u_, st = spec.step([0.0, 0.0], [1e300, 0.0, 0.0, 0.0], [0.0] * 4)  # |s|^1.75 overflows
    assert st == 0x0200 and not u_.any() and np.array_equal(spec.xhat, [0.1, -0.2, 0.3, 0.4])
    _, st = spec.step([20.0, -30.0], [0.0] * 4, [0.0] * 4)
    assert st == 0x0003


@pytest.mark.parametrize("cc", ["gcc", "clang"])
@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("fast_pow", [False, True])
def test_generated_steps_compile_warning_free(tmp_path, cc, precision, fast_pow):
    if shutil.which(cc) is None:
        pytest.fail(f"{cc} is not installed; `make test` installs it")
    flags = STRICT + ["-O2", "-DTSG_SPECIALIZED_STEP", f"-I{CSRC}"]
    flags += (["-DTSG_USE_FLOAT"] if precision == "float" else []) + (["-DTSG_FAST_POW"] if fast_pow else [])
    for src in [CSRC / "tsg_ctrl.c"] + [GAINS / f"{s}_step.c" for s in DESIGNS]:
        p = subprocess.run([cc, *flags, "-c", str(src), "-o", str(tmp_path / "o.o")], capture_output=True, text=True)
        assert p.returncode == 0 and p.stderr == "", f"{src.name}: {p.stderr}"


def test_generated_step_refuses_a_build_without_the_macro(tmp_path):
    p = subprocess.run(["cc", "-std=c99", f"-I{CSRC}", "-c", str(GAINS / "paper_case1_step.c"), "-o",
                        str(tmp_path / "o.o")], capture_output=True, text=True)
    assert p.returncode != 0 and "TSG_SPECIALIZED_STEP" in p.stderr


def test_synth_writes_the_step_with_the_header(tmp_path, capsys):
    h, s = tmp_path / "paper_case1.h", tmp_path / "paper_case1_step.c"
    assert main(["synth", str(GAINS / "paper_case1.toml"), "--header", str(h), "--step", str(s)]) == 0
    def code(text: str) -> list[str]:  # all but the banner's regenerate line, which quotes the command line
        return [line for line in text.splitlines() if " * regenerate:" not in line]

    # the step of the constants of the header it wrote (the committed step is checked against its
    # header by test_committed_steps_are_current; another machine's solver may give other last digits)
    fresh = step_source(Controller.from_header(h).params, "paper_case1", "paper_case1.h", "paper_case1.toml",
                        "paper_case1_step.c", "")
    assert code(s.read_text()) == code(fresh)
    # absolute paths on the command line: the banner names the files only (same bytes in any folder)
    assert " * regenerate:  tsgyro-rt synth paper_case1.toml --header paper_case1.h --step paper_case1_step.c\n" \
        in s.read_text()
    lone = tmp_path / "elsewhere" / "lone_step.c"  # the step holds its own constants: no header needed
    assert main(["synth", str(GAINS / "paper_case1.toml"), "--step", str(lone)]) == 0
    assert "--step lone_step.c" in lone.read_text() and "#include \"paper_case1.h\"" not in lone.read_text()
    bad = tmp_path / "afile"
    bad.write_text("x")
    assert main(["synth", str(GAINS / "paper_case1.toml"), "--header", str(tmp_path / "n.h"),
                 "--step", str(bad / "s.c")]) == 2
    assert not (tmp_path / "n.h").exists()  # all files or none


def test_a_step_of_other_constants_is_refused(tmp_path):
    """A header regenerated with other gains next to an old step: tsg_init refuses, the error says why."""
    from tsgyro_rt.errors import TsgError

    p = Controller.from_header(GAINS / "paper_case1.h").params
    (tmp_path / "paper_case1.h").write_text(header_for_params(p.with_(L=p.L * 1.01), "paper_case1"))
    with pytest.raises(TsgError, match="generated for other constants; regenerate"):
        Controller.from_header(tmp_path / "paper_case1.h", step=GAINS / "paper_case1_step.c")


def test_bench_specialized_needs_the_step_file(tmp_path, capsys):
    shutil.copy(GAINS / "paper_case1.h", tmp_path / "x.h")
    assert main(["bench", "--header", str(tmp_path / "x.h"), "--specialized", "--steps", "100"]) == 2
    err = capsys.readouterr().err
    assert "x_step.c" in err and "--step" in err
    assert main(["bench", "--target", "cortex-m4f", "--specialized", "--header", str(tmp_path / "nope.h")]) == 2
    assert "nope.h: header file not found" in capsys.readouterr().err


@pytest.mark.parametrize("precision", ["double", "float"])
def test_signs_of_zero_survive_the_folding(tmp_path, case1_params, precision):
    """Tiny gains and a subnormal negative s make g = -0; with +-0 states and inputs, u then shows
    whether a row sum is +0 or -0. Each row sum of the generated step starts at +0, as the generic
    one does (without that start the float build differs in about 2 % of these steps)."""
    p = case1_params.with_(eta=np.full(4, 1e-6), chi=np.full(4, 1e-6), alpha=np.full(4, 0.875))
    (tmp_path / "tiny.h").write_text(header_for_params(p, "tiny"))
    (tmp_path / "tiny_step.c").write_text(step_source(p, "tiny", "tiny.h"))
    gen = Controller.from_header(tmp_path / "tiny.h", precision=precision)
    spec = Controller.from_header(tmp_path / "tiny.h", precision=precision, step=tmp_path / "tiny_step.c")
    tiny = 5e-324 if precision == "double" else 1.4e-45
    rng = np.random.default_rng(0)
    for _ in range(2000):
        x0, y, r, v = (np.where(rng.random(n) < 0.5, 0.0, -0.0) for n in (4, 2, 4, 4))
        r[rng.integers(4)] = -tiny
        gen.reset(x0)
        spec.reset(x0)
        a, sa = gen.step(y, r, v)
        b, sb = spec.step(y, r, v)
        assert sa == sb and _same_bits(np.r_[a, gen.xhat, gen.lhat], np.r_[b, spec.xhat, spec.lhat])


def test_bench_times_the_specialized_step(tmp_path, capsys):
    import json

    out = tmp_path / "b.json"
    assert main(["bench", "--header", str(GAINS / "paper_case1.h"), "--specialized", "--precision", "float",
                 "--steps", "500", "--trace-steps", "200", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["step"] == "paper_case1_step.c"
    assert "specialized step paper_case1_step.c" in capsys.readouterr().out
    assert main(["bench", "--design", str(GAINS / "paper_case2.toml"), "--specialized", "--steps", "500",
                 "--trace-steps", "200", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["step"] == "paper_case2_step.c"


def test_bench_target_specialized(tmp_path, capsys):
    import json

    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.fail("arm-none-eabi-gcc is not installed; `make test` installs it")
    out = tmp_path / "m4.json"
    assert main(["bench", "--target", "cortex-m4f", "--specialized", "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep["step"] == "paper_case1_step.c" and rep["fits_2x_headroom"] and rep["host_comparison"]["ok"]
    assert "fits with 2x headroom" in capsys.readouterr().out


def _precision_sensitive(case1_params):
    """Constants whose folding decisions differ between the double and the float build (found in review):
    a cross coefficient (M1 - M2) - (M3 - M4) that is 0 in double and -2^-23 in float, exponents that are
    multiples of 1/8 only once rounded to float, a limit that rounds to 0 in float."""
    cross = [0.7352293924812199, 1.487903584439278, 1.0419235965909173, 1.7945977885489754]
    A = case1_params.A.copy()
    A[:, 0, 1] = cross
    A[:, 2, 2] = [2.0 ** 24 + 1, 2.0 ** 24, 1.0, 0.0]
    L = case1_params.L.copy()
    L[:, 1, 1] = cross
    return case1_params.with_(A=A, L=L, alpha=np.array([0.5 + 2.0 ** -40, 0.8, 0.75, 0.875]),
                              beta=np.array([1.75, 2.0 + 2.0 ** -35, 1.25, 1.5]),
                              u_max=np.array([1e-50, 40.0, 0.0, 0.0]))


def _uniform(case1_params):
    """All rules equal: nothing to blend, so no sx*sy term (and no unused variable)."""
    return case1_params.with_(A=np.repeat(case1_params.A[3:4], 4, 0), L=np.repeat(case1_params.L[3:4], 4, 0))


@pytest.mark.parametrize("make", [_precision_sensitive, _uniform])
def test_folding_decisions_hold_in_both_precisions(tmp_path, case1_params, make):
    p = make(case1_params)
    (tmp_path / "d.h").write_text(header_for_params(p, "d"))
    (tmp_path / "d_step.c").write_text(step_source(p, "d", "d.h"))
    text = (tmp_path / "d_step.c").read_text()
    if make is _precision_sensitive:
        assert text.count("#ifdef TSG_USE_FLOAT") == 2 and "#ifndef TSG_USE_FLOAT" in text
    else:
        assert "sxy" not in text.split("tsg_step(")[1]
    for cc in ("gcc", "clang"):
        for extra in ([], ["-DTSG_USE_FLOAT"], ["-DTSG_USE_FLOAT", "-DTSG_FAST_POW"]):
            r = subprocess.run([cc, *STRICT, "-O2", "-DTSG_SPECIALIZED_STEP", *extra, f"-I{CSRC}", "-c",
                                str(tmp_path / "d_step.c"), "-o", str(tmp_path / "o.o")], capture_output=True, text=True)
            assert r.returncode == 0 and r.stderr == "", f"{cc} {extra}: {r.stderr}"
    cases, walk = random_cases(600, seed=21), random_walk(2000, seed=22)
    for precision, fast_pow in (("double", False), ("float", False), ("float", True)):
        gen = Controller.from_header(tmp_path / "d.h", precision=precision, fast_pow=fast_pow)
        spec = Controller.from_header(tmp_path / "d.h", precision=precision, fast_pow=fast_pow,
                                      step=tmp_path / "d_step.c")
        a, b = _outputs(gen, cases, walk), _outputs(spec, cases, walk)
        assert _same_bits(a, b), f"{precision} fast_pow={fast_pow}: {np.sum(a != b)} of {a.size} differ"
