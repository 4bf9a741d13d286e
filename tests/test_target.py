"""Cortex-M4F readiness: cross build, static stack, cycle model, emulated step vs host float build."""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import numpy as np
import pytest

from conftest import CSRC, GAINS

from tsgyro_rt import cm4
from tsgyro_rt.cm4 import CycleModel, Disassembly, Insn, TargetError, normalize, parse_objdump, stack_usage

STRICT = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wconversion", "-Wdouble-promotion", "-Wshadow",
          "-Wstrict-prototypes", "-Werror"]
HEADER = GAINS / "paper_case1.h"
STEPS = 1000


def _need_cross() -> None:
    missing = [t for t in ("arm-none-eabi-gcc", "arm-none-eabi-objdump", "arm-none-eabi-size") if shutil.which(t) is None]
    try:
        import elftools  # noqa: F401
        import unicorn  # noqa: F401
    except ImportError as exc:
        missing.append(f"python package {exc.name} (pip install -e '.[target]')")
    if missing:
        msg = f"{', '.join(missing)} missing: {cm4.APT_HINT}; `make test` installs them"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    from tsgyro_rt.target import cross_build

    _need_cross()
    return cross_build(HEADER, tmp_path_factory.mktemp("m4f"))


@pytest.fixture(scope="module")
def trace():
    from tsgyro_rt.target import header_trace

    return header_trace(STEPS, HEADER)


@pytest.fixture(scope="module")
def emu(build, trace):
    from tsgyro_rt.target import emulate

    Y, R, V, x0 = trace
    return emulate(build.elf, Y, R, V, x0)


# --------------------------------------------------------------------------------------
# cross build and static analysis
# --------------------------------------------------------------------------------------

def test_cross_build_is_warning_free_and_reports_sizes(build):
    out = build.make_output
    assert "arm-none-eabi-gcc" in out and "-mfloat-abi=hard" in out and "-ffp-contract=off" in out
    assert "-Werror" in out and "-Wdouble-promotion" in out
    assert "warning" not in out.lower(), out
    assert "worst-case stack of tsg_step" in out  # the Makefile's own report ran
    assert 500 < build.text_bytes < 8000
    assert build.data_bytes == 0 and build.bss_bytes == 0  # no state in the core
    assert 0 < build.step_text_bytes < build.text_bytes
    assert build.libm_text_bytes > 0  # libm callees (sqrtf) are counted separately


def test_core_object_needs_only_libm(build):
    out = subprocess.run(["arm-none-eabi-nm", str(build.build_dir / "tsg_ctrl.o")], capture_output=True, text=True,
                         check=True).stdout
    undefined = {ln.split()[-1] for ln in out.splitlines() if ln.split()[-2:-1] == ["U"]}
    # -DTSG_FAST_POW (the default of the M4F build): libm's sqrtf and our own tsg_fast_pow2f only
    assert undefined <= {"sqrtf", "tsg_fast_pow2f"}, undefined


def test_worst_case_stack_counts_libm_callees(build):
    st = build.stack
    dis = cm4.disassemble(build.elf)
    names = [p[0] for p in st.path]
    assert names[0] == "tsg_step"
    assert st.path[0] == ("tsg_step", build.step_frame_bytes, "su")
    # callees: our own (frames from gcc's .su files) or libm's (frames from the disassembly)
    assert all(src in ("disasm", "su") for _, _, src in st.path[1:])
    assert st.total == sum(b for _, b, _ in st.path)
    callees = cm4.call_graph(dis)["tsg_step"]
    if callees:  # e.g. powf: the chain goes through a library frame
        assert names[1] in callees and st.total > build.step_frame_bytes
    # the disassembly frame analysis agrees with gcc's -fstack-usage on our own functions
    by_func: dict[str, list[Insn]] = {}
    for ins in dis.insns.values():
        by_func.setdefault(ins.func, []).append(ins)
    su = cm4.read_su(build.build_dir)
    for name in ("tsg_step", "tsg_init", "tsg_host_run", "tsg_target_run"):
        assert cm4.frame_from_disasm(by_func[name]) == su[name][0], name


def test_stack_measured_in_emulation_within_static_bound(build, emu):
    assert build.step_frame_bytes < emu.stack_measured <= build.stack_bytes


def _dis(funcs: dict[str, list[tuple[str, str]]]) -> Disassembly:
    insns, bounds, addr = {}, {}, 0x1000
    for name, body in funcs.items():
        start = addr
        for mn, ops in body:
            insns[addr] = Insn(addr, 2, mn, ops, name, normalize(mn))
            addr += 2
        bounds[name] = (start, addr)
    return Disassembly(insns, bounds)


def test_stack_analysis_on_synthetic_graphs():
    ok = _dis({"a": [("push", "{r4, lr}"), ("sub", "sp, #16"), ("bl", "2000 <b>"), ("bl", "3000 <c>"),
                     ("pop", "{r4, pc}")],
               "b": [("vpush", "{d8-d9}"), ("b.w", "3000 <c>")],
               "c": [("stmdb", "sp!, {r4, r5, r6, lr}"), ("bx", "lr")]})
    rep = stack_usage(ok, "a")
    assert rep.total == 24 + 16 + 16 and [p[0] for p in rep.path] == ["a", "b", "c"]
    assert stack_usage(ok, "a", {"a": (100, "static")}).total == 100 + 32
    with pytest.raises(TargetError, match="recursion"):
        stack_usage(_dis({"a": [("bl", "2000 <b>")], "b": [("bl", "1000 <a>")]}), "a")
    with pytest.raises(TargetError, match="dynamic"):
        stack_usage(_dis({"a": [("sub", "sp, sp, r3")]}), "a")
    with pytest.raises(TargetError, match="indirect"):
        stack_usage(_dis({"a": [("blx", "r3")]}), "a")
    with pytest.raises(TargetError, match="VLA"):
        stack_usage(_dis({"a": [("bx", "lr")]}), "a", {"a": (8, "dynamic")})


# --------------------------------------------------------------------------------------
# cycle model
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("mn,base", [
    ("bls.n", "b"), ("bl", "bl"), ("ble.w", "b"), ("bhi", "b"), ("ldrhi", "ldr"), ("ldrh", "ldrh"),
    ("ldrsb.w", "ldrsb"), ("vmovgt.f32", "vmov"), ("vcvt.s32.f32", "vcvt"), ("bics.w", "bic"), ("sbcs", "sbc"),
    ("addseq", "add"), ("itte", "it"), ("it", "it"), ("muls", "mul"), ("vcmpe.f32", "vcmpe"), ("stmdb", "stmdb"),
    ("movw", "movw"), ("bx", "bx"), ("cbnz", "cbnz"), ("frobnicate", "frobnicate"),
])
def test_mnemonic_normalization(mn, base):
    assert normalize(mn) == base


@pytest.mark.parametrize("mn,ops,prev_ls,cycles", [
    ("adds", "r0, #1", False, 1), ("mla", "r0, r1, r2, r3", False, 1), ("sdiv", "r0, r1, r2", False, 12),
    ("ldr", "r0, [r1, #4]", False, 2), ("ldr", "r0, [r1, #4]", True, 1), ("str.w", "r0, [r1]", True, 1),
    ("ldr.w", "pc, [sp], #4", True, 2), ("ldrd", "r0, r1, [r2]", True, 3), ("pop", "{r4, r5, pc}", False, 4),
    ("stmdb", "sp!, {r4, r5, r6, r7, r8, r9, sl, fp, lr}", False, 10), ("vpush", "{d8-d9}", False, 5),
    ("vpop", "{s16-s18}", False, 4), ("vadd.f32", "s0, s1, s2", False, 1), ("vfma.f32", "s0, s1, s2", False, 3),
    ("vmla.f32", "s0, s1, s2", False, 3), ("vdiv.f32", "s0, s1, s2", False, 14), ("vsqrt.f32", "s0, s1", False, 14),
    ("vldr", "s0, [r0, #4]", True, 2), ("vmov", "r0, s0", False, 1), ("vmov", "r0, r1, d0", False, 2),
    ("vmov.f32", "s0, #112", False, 1), ("bl", "8000 <powf>", False, 1), ("ittt", "eq", False, 1),
    ("tbb", "[pc, r0]", False, 2),
])
def test_cycle_costs_follow_the_trm_table(mn, ops, prev_ls, cycles):
    ins = Insn(0, 4, mn, ops, "f", normalize(mn))
    assert CycleModel().cost(ins, prev_ls) == cycles
    assert CycleModel().classify(ins) != "unknown"


def test_every_reachable_instruction_is_classified(build):
    dis = cm4.disassemble(build.elf)
    model = CycleModel()
    funcs = set(cm4.reachable(dis, "tsg_step"))
    unknown = {i.mnemonic for i in dis.insns.values() if i.func in funcs and model.classify(i) == "unknown"
               and not i.mnemonic.startswith(".")}
    assert not unknown, unknown


def test_parse_objdump_sizes_and_functions():
    text = ("08000000 <f>:\n 8000000:\tb508      \tpush\t{r3, lr}\n"
            " 8000002:\tf000 f801 \tbl\t8000008 <g>\n 8000006:\tbd08      \tpop\t{r3, pc}\n"
            "08000008 <g>:\n 8000008:\t4770      \tbx\tlr\n")
    dis = parse_objdump(text)
    assert [dis.insns[a].size for a in sorted(dis.insns)] == [2, 4, 2, 2]
    assert dis.functions == {"f": (0x8000000, 0x8000008), "g": (0x8000008, 0x800000A)}
    assert [i.base for i in dis.block(0x8000000, 8)] == ["push", "bl", "pop"]
    with pytest.raises(TargetError):
        dis.block(0x8000000, 4)  # ends inside the BL


# --------------------------------------------------------------------------------------
# emulation
# --------------------------------------------------------------------------------------

def test_emulation_runs_every_step_and_counts_plausibly(emu):
    assert len(emu.instructions) == STEPS and emu.run_status == int(np.bitwise_or.reduce(emu.status))
    assert np.all((emu.status & 0xFF00) == 0)
    assert 500 < emu.instructions.min() <= emu.instructions.max() < 10000
    assert np.all(emu.base_cycles > emu.instructions)  # every instruction costs >= 1 cycle
    assert np.all(emu.cycles == emu.base_cycles + emu.model.refill * emu.taken)
    assert emu.unknown == {}
    assert emu.by_class.get("fp_alu", 0) > 50 and emu.by_class.get("fp_ls", 0) > 0  # the FPU really ran
    assert sum(emu.by_function.values()) == pytest.approx(emu.instructions.mean())
    assert sum(emu.by_class.values()) == pytest.approx(emu.instructions.mean())
    assert emu.by_function["tsg_step"] > 100


def test_counts_are_deterministic_and_modes_agree(build, trace, emu):
    from tsgyro_rt.target import emulate

    Y, R, V, x0 = trace
    k = 60
    again = emulate(build.elf, Y[:k], R[:k], V[:k], x0)
    per_insn = emulate(build.elf, Y[:k], R[:k], V[:k], x0, mode="code")
    for r in (again, per_insn):
        assert np.array_equal(r.instructions, emu.instructions[:k])
        assert np.array_equal(r.base_cycles, emu.base_cycles[:k])
        assert np.array_equal(r.taken, emu.taken[:k])
        assert np.array_equal(r.u, emu.u[:k])


def test_emulated_outputs_match_host_float_build(emu, trace):
    from tsgyro_rt.target import DEFAULT_TOLERANCE_ULP, compare_host

    Y, R, V, x0 = trace
    cmp = compare_host(emu, HEADER, Y, R, V, x0)
    assert cmp.steps == STEPS and cmp.status_mismatches == 0
    assert cmp.ok(), cmp.text()
    assert max(cmp.max_ulp.values()) <= DEFAULT_TOLERANCE_ULP
    assert cmp.identical_steps >= STEPS // 2  # most steps are bit-identical despite two different powf
    strict = compare_host(emu, HEADER, Y, R, V, x0, tolerance_ulp=0)
    assert strict.ok() == (strict.identical_steps == STEPS)


def test_comparison_detects_a_corrupted_input(emu, trace):
    from tsgyro_rt.target import compare_host

    Y, R, V, x0 = trace
    Y2 = Y.copy()
    Y2[500, 0] += 1e-4  # the host sees another measurement at one step
    cmp = compare_host(emu, HEADER, Y2, R, V, x0)
    assert not cmp.ok()
    assert cmp.identical_steps < STEPS and cmp.max_ulp["u"] > 1000


def test_emulation_rejects_bad_shapes(build):
    from tsgyro_rt.target import emulate

    with pytest.raises(TargetError, match="wants Y"):
        emulate(build.elf, np.zeros((3, 2)), np.zeros((3, 4)), np.zeros((2, 4)))


# --------------------------------------------------------------------------------------
# the design-specialized step (tsgyro-rt synth --step) on the target
# --------------------------------------------------------------------------------------

STEP = GAINS / "paper_case1_step.c"


@pytest.fixture(scope="module")
def spec_build(tmp_path_factory):
    from tsgyro_rt.target import cross_build

    _need_cross()
    return cross_build(HEADER, tmp_path_factory.mktemp("m4f-step"), step=STEP)


@pytest.fixture(scope="module")
def spec_emu(spec_build, trace):
    from tsgyro_rt.target import emulate

    Y, R, V, x0 = trace
    return emulate(spec_build.elf, Y, R, V, x0)


def test_specialized_step_on_the_target_equals_the_generic_host_step(spec_emu, trace):
    """Cross-compiled specialized step vs the host's generic float step: the same bits on every step."""
    from tsgyro_rt.target import compare_host

    Y, R, V, x0 = trace
    cmp = compare_host(spec_emu, HEADER, Y, R, V, x0, tolerance_ulp=0)
    assert cmp.identical_steps == STEPS and cmp.ok(), cmp.text()


def test_specialized_step_fits_the_budget_with_2x_headroom(spec_build, spec_emu, emu):
    """The 2x headroom goal: worst case <= 840 of 1680 cycles (168 MHz, 100 kHz) for any refill P = 1..3."""
    from tsgyro_rt.target import summarize

    rep = summarize(spec_build, spec_emu, None, 168.0, 1e5, 1e-5, 1.0)
    assert rep["fits_2x_headroom"] and rep["cycles_max_p3"] <= 840, rep["cycles_max_p3"]
    assert rep["instructions_max"] < 0.7 * emu.instructions.min()  # generic: ~920, specialized: ~520
    assert spec_build.data_bytes == 0 and spec_build.bss_bytes == 0
    assert spec_build.stack_bytes <= 256 and spec_build.stack.path[0][0] == "tsg_step"


def test_make_builds_the_specialized_library(tmp_path):
    p = subprocess.run(["make", "-C", str(CSRC), f"BUILD={tmp_path}", f"STEP={STEP}"], capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "-DTSG_SPECIALIZED_STEP" in p.stdout and "paper_case1_step.c" in p.stdout
    assert "warning" not in (p.stdout + p.stderr).lower()
    nm = subprocess.run(["nm", str(tmp_path / "libtsg.a")], capture_output=True, text=True).stdout
    assert nm.count(" T tsg_step") == 1 and " T tsg_specialized_params" in nm


# --------------------------------------------------------------------------------------
# report and command line
# --------------------------------------------------------------------------------------

def test_budget_from_header_and_clock(build, emu):
    from tsgyro_rt.target import header_timing, summarize

    h, ts = header_timing(HEADER)  # target.header_timing: read_header with both macros required
    assert (h, ts) == (1e-5, 1.0)
    rep = summarize(build, emu, None, 168.0, 1.0 / (h * ts), h, ts)
    assert rep["budget_cycles"] == pytest.approx(1680.0)
    assert rep["utilization_max"] == pytest.approx(rep["cycles_max"] / 1680.0)
    assert rep["fits_2x_headroom"] == (rep["cycles_max"] <= 840)
    assert rep["cycles_max_p1"] <= rep["cycles_max"] <= rep["cycles_max_p3"]
    assert summarize(build, emu, None, 336.0, 1e5, h, ts)["budget_cycles"] == pytest.approx(3360.0)


def test_command_line_writes_the_bench_json(tmp_path, build, capsys):
    from tsgyro_rt.target import main

    out = tmp_path / "m4.json"
    assert main(["--mhz", "168", "--steps", str(STEPS), "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    for key in ("instructions_median", "instructions_max", "cycles_median", "cycles_max", "budget_cycles",
                "text_bytes", "stack_bytes", "instructions_min", "cycles_min"):
        assert key in rep, key
    assert rep["steps"] == STEPS and rep["budget_cycles"] == pytest.approx(1680.0)
    assert rep["host_comparison"]["ok"]
    text = capsys.readouterr().out
    assert "instructions per step" in text and "budget: 1680 cycles at 168 MHz" in text
    assert main(["--mhz", "-1"]) == 2


def test_missing_toolchain_is_an_actionable_error(monkeypatch):
    monkeypatch.setenv("PATH", "/nonexistent")
    with pytest.raises(TargetError, match="apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi"):
        cm4.find_tool("arm-none-eabi-gcc")


# --------------------------------------------------------------------------------------
# the C harness and csrc/Makefile on the host
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("cc", ["gcc", "clang"])
@pytest.mark.parametrize("precision", ["double", "float"])
def test_target_harness_strict_host_build(tmp_path, cc, precision):
    if shutil.which(cc) is None:
        pytest.fail(f"{cc} is not installed; `make test` installs it")
    flags = STRICT + ["-O2", f"-I{CSRC}", f"-I{GAINS}", '-DTSG_TARGET_HEADER="paper_case1.h"',
                      "-DTSG_TARGET_PARAMS=TSG_PAPER_CASE1_PARAMS_INIT"]
    flags += ["-DTSG_USE_FLOAT"] if precision == "float" else []
    p = subprocess.run([cc, *flags, "-c", str(CSRC / "host" / "tsg_target_bench.c"), "-o", str(tmp_path / "b.o")],
                       capture_output=True, text=True)
    assert p.returncode == 0 and p.stderr == "", p.stderr


@pytest.mark.parametrize("precision", ["double", "float"])
def test_make_builds_the_host_library(tmp_path, precision):
    p = subprocess.run(["make", "-C", str(CSRC), f"BUILD={tmp_path}", f"PRECISION={precision}"],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr
    assert (tmp_path / "libtsg.a").is_file()
    assert ("-DTSG_USE_FLOAT" in p.stdout) == (precision == "float")
    assert "warning" not in (p.stdout + p.stderr).lower()


@pytest.mark.parametrize("module", ["elftools", "unicorn"])
def test_bench_target_without_the_target_extra_names_the_extra(capsys, monkeypatch, module):
    """A wheel installed without [target]: `bench --target` says which extra to install (exit 2)."""
    import sys

    from tsgyro_rt import target
    from tsgyro_rt.cli import main

    monkeypatch.setitem(sys.modules, module, None)  # `import elftools` raises ImportError
    assert main(["bench", "--target", "cortex-m4f", "--steps", "1000"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"(module {module}) of the target extra" in err[0], err
    assert "pip install 'tsgyro-rt[target]'" in err[0]
    for call in (lambda: target.cross_build(), lambda: target.emulate("x.elf", np.zeros((1, 2)), np.zeros((1, 4)),
                                                                      np.zeros((1, 4)))):
        with pytest.raises(TargetError, match=rf"\(module {module}\) of the target extra.*tsgyro-rt\[target\]"):
            call()


def test_bench_target_steps_are_bounded_before_any_work(capsys, monkeypatch):
    """bench --target keeps every step (trace, counts, the job in emulated RAM): a huge --steps is exit 2
    before the build or the trace, pointing to sil --target."""
    from tsgyro_rt import target
    from tsgyro_rt.cli import main

    def never(*a, **k):
        raise AssertionError("reached the build or the trace")

    monkeypatch.setattr(target, "cross_build", never)
    monkeypatch.setattr(target, "header_trace", never)
    with pytest.raises(TargetError, match=r"at most 1,000,000 steps .*sil --target"):
        target.report(steps=target.MAX_EMULATED_STEPS + 1)
    assert main(["bench", "--target", "cortex-m4f", "--steps", "50000000"]) == 2
    assert "--steps 50,000,000: bench --target emulates at most" in capsys.readouterr().err
