"""Processor-in-the-loop: the SIL loop's controller hook, the emulated Cortex-M4F in the loop, its cycle
accounting against the bench's, failures that name the step, and `tsgyro-rt sil --target`."""

from __future__ import annotations

import json
import re
import sys

import numpy as np
import pytest

from tsgyro_rt import sil
from tsgyro_rt.cm4 import TargetError
from tsgyro_rt.scenario import load_scenario

from conftest import GAINS
from test_target import _need_cross

DURATION = 0.02  # 2,000 steps of paper_case1 (h = 1e-5): a complete run, short


def scenario_file(tmp_path, extra: str = "", design: str = "paper_case1"):
    f = tmp_path / f"{design}_pil.toml"
    f.write_text(f'name = "{design}_pil"\ndesign = "{GAINS / (design + ".toml")}"\n'
                 f'header = "{GAINS / (design + ".h")}"\nprecision = "float"\nfast_pow = true\n' + extra)
    return f


def float_setup(sc_or_name, duration: float = DURATION):
    from tsgyro_rt import pil

    sc, _ = pil.pil_scenario(load_scenario(str(sc_or_name)))
    return sil.prepare(sc, duration=duration)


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


# --------------------------------------------------------------------------------------
# the native block hook against the Python one, on a synthetic block sequence (no emulator)
# --------------------------------------------------------------------------------------

LR, SP = 1001, 1002  # register ids of the fake engine


def _synthetic():
    from tsgyro_rt.cm4 import Disassembly, Insn

    code = [(0x1000, "ldr", "r0, [r1]"), (0x1002, "ldr", "r2, [r1, #4]"), (0x1004, "str", "r0, [r1]"),
            (0x1006, "adds", "r0, #1"), (0x1008, "ldr", "r3, [r1, #8]"), (0x100a, "bx", "lr")]
    insns = {a: Insn(a, 2, m, o, "tsg_step", m) for a, m, o in code}
    dis = Disassembly(insns, {"tsg_step": (0x1000, 0x100c)})
    # two calls: fall-through pipelining (ldr -> ldr, str -> ldr), a loop back (taken), a block
    # entered by a taken branch, a fall-through without pipelining, the harness between them
    steps = [(0x2000_1F00, [(0x1000, 2), (0x1002, 4), (0x1006, 2), (0x1000, 4), (0x1004, 2), (0x1008, 4),
                            (0x2000, 2)]),
             (0x2000_1E80, [(0x3000, 8), (0x1000, 6), (0x1006, 6), (0x2000, 2)])]
    return dis, steps


def _native(dis, steps, cycle_cap=1_000_000):
    from tsgyro_rt import pil
    from tsgyro_rt.cm4 import CycleModel

    nat = pil.NativeCounter(CycleModel(), dis, 0x1000, len(steps), cycle_cap=cycle_cap)
    ffi, ctx = nat.ffi, nat.ctx
    regs = {LR: 0x2001, SP: 0}
    stops = []

    def reg_read(uc, regid, value):
        ffi.cast("uint32_t *", value)[0] = regs[regid]
        return 0

    keep = [ffi.callback("tsg_uc_reg_read_fn", reg_read),
            ffi.callback("tsg_uc_emu_stop_fn", lambda uc: stops.append(1) or 0)]
    ctx.api.reg_read, ctx.api.emu_stop = keep
    ctx.api.reg_lr, ctx.api.reg_sp = LR, SP
    ctx.prev_end = 0xFFFF_FFFF
    for sp, blocks in steps:
        regs[SP] = sp
        for start, size in blocks:
            nat.mod.lib.tsg_pil_block_hook(ffi.NULL, start, size, ctx)
        if ctx.fail:
            break
        ctx.k += 1
    return nat, stops, keep


def test_native_block_hook_counts_as_the_python_block_hook():
    from tsgyro_rt.cm4 import CycleModel
    from tsgyro_rt.target import _StepCounter

    dis, steps = _synthetic()
    py = _StepCounter(CycleModel(), dis, entry=0x1000, lr_sp=(LR, SP))

    class FakeUc:
        sp = 0

        def reg_read(self, regid):
            return 0x2001 if regid == LR else self.sp

    uc = FakeUc()
    for sp, blocks in steps:
        uc.sp = sp
        for start, size in blocks:
            py.on_block(uc, start, size, None)
    nat, stops, _ = _native(dis, steps)
    ins, base, taken = nat.counts(len(steps))
    assert [tuple(c) for c in py.counts] == list(zip(ins.tolist(), base.tolist(), taken.tolist()))
    assert py.counts[0][1] < sum(CycleModel().cost(dis.insns[a]) for a in (0x1000, 0x1002, 0x1004, 0x1006, 0x1000,
                                                                          0x1002, 0x1004, 0x1008, 0x100a))  # pipelined
    funcs, classes, executed = nat.breakdown()
    assert funcs == py.funcs and classes == py.classes and executed == py.executed()
    assert nat.ctx.min_sp == py.min_sp_entry == 0x2000_1E80
    assert not stops and nat.ctx.fail == 0


def test_native_block_hook_stops_the_emulation_past_the_cycle_cap():
    dis, steps = _synthetic()
    full, _, _ = _native(dis, steps)
    first = int(full.counts(1)[1][0] + 2 * full.counts(1)[2][0])
    nat, stops, _ = _native(dis, steps, cycle_cap=first - 1)
    assert nat.ctx.fail == 2 and nat.ctx.fail_step == 0 and stops == [1]
    nat, stops, _ = _native(dis, steps, cycle_cap=first)  # the cap is inclusive
    assert nat.ctx.fail == 0 and not stops


# --------------------------------------------------------------------------------------
# the emulated target in the loop
# --------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def case1_pil():
    _need_cross()
    from tsgyro_rt import pil

    setup = float_setup("paper_case1")
    run, res = pil.run(setup)
    return setup, run, res


@pytest.mark.parametrize("design", ["paper_case1", "force_case1"])
def test_pil_u_is_bit_identical_to_the_host_float_sil_over_a_full_run(tmp_path, design, case1_pil):
    from tsgyro_rt import pil

    if design == "paper_case1":
        setup, run, res = case1_pil
    else:
        setup = float_setup(scenario_file(tmp_path, design=design))
        run, res = pil.run(setup)
    host = sil.execute(float_setup(setup.scenario.source if design != "paper_case1" else "paper_case1"))
    assert run.steps == host.steps == setup.steps and len(res.cycles) == setup.steps
    for key in ("u", "Xhat", "lhat", "X", "status", "u_applied", "y"):
        assert np.array_equal(getattr(run, key), getattr(host, key)), key
    assert run.online is not None and host.online is not None
    assert run.online["s"] == host.online["s"]


def test_pil_specialized_step_is_bit_identical_and_cheaper(case1_pil):
    from tsgyro_rt import pil

    setup, run, res = case1_pil
    s_setup = float_setup("paper_case1")
    s_run, s_res = pil.run(s_setup, specialized=True)
    assert s_res.specialized and not res.specialized
    assert np.array_equal(s_run.u, run.u) and np.array_equal(s_run.Xhat, run.Xhat)
    assert s_res.cycles.max() < res.cycles.max()


def test_native_accounting_equals_the_bench_model_on_the_same_steps(tmp_path):
    """The native block hook gives, step by step, the instructions, cycles and taken branches that
    target.emulate (Python block hooks) counts on the same inputs; also per function, class and address."""
    _need_cross()
    from tsgyro_rt import pil, target

    # NaN faults and limits give steps of several paths (different cycle counts)
    sc = scenario_file(tmp_path, "[sensor]\nnan_steps = [0, 1, 5, 77]\nnoise_rms = [1e-4, 1e-4]\n"
                                 "[actuator]\nu_max = [0.5, 0.5, 0.5, 0.5]\n")
    setup = float_setup(sc, 0.004)
    run, res = pil.run(setup)
    assert len(set(res.cycles.tolist())) > 1
    image = pil.build_image(setup)
    emu = target.emulate(image.build.elf, run.y, run.Xr, run.v, np.asarray(setup.scenario.xhat0),
                         dis=target.disassemble(image.build.elf, target.CROSS + "objdump"))
    for key in ("instructions", "base_cycles", "taken", "cycles"):
        assert np.array_equal(getattr(res, key), getattr(emu, key)), key
    assert np.array_equal(emu.status, run.status)
    assert res.by_function == pytest.approx(emu.by_function, abs=0) and res.by_class == emu.by_class
    assert sorted(res.executed.values()) == sorted(emu.executed.values())
    assert res.stack_bytes_measured == emu.stack_measured


def test_pil_figures(case1_pil):
    setup, run, res = case1_pil
    block = res.metrics_block()
    assert block["cycles_max"] == int(res.cycles.max()) and block["cycles_median"] == float(np.median(res.cycles))
    assert block["budget_cycles"] == pytest.approx(168e6 * 1e-5 * setup.time_scale, rel=1e-12)
    assert block["deadline_misses"] == int(np.sum(res.cycles > block["budget_cycles"]))
    assert 0 < block["stack_bytes_measured"] <= block["stack_bytes_static"]


def test_budget_is_that_of_the_design_period_not_of_the_float_h(case1_pil):
    # the float core's h is 1e-5 rounded to float32 (9.9999997e-6); the budget is the timer's period,
    # 1680 cycles at 168 MHz and 100 kHz as bench --target reports it (not 1679.99996)
    from tsgyro_rt import target

    setup, run, res = case1_pil
    assert float(setup.ctl.params.h) != 1e-5 and setup.h == 1e-5
    h, ts = target.header_timing(setup.scenario.header)
    assert res.loop_hz == 1.0 / (h * ts) == pytest.approx(1e5, rel=1e-12)
    assert res.budget_cycles == pytest.approx(1680.0, rel=1e-12)


def test_deadline_misses_count_against_the_budget_at_the_clock(case1_pil):
    from tsgyro_rt import pil

    setup, run, res = case1_pil
    slow = float_setup("paper_case1")
    cyc = int(res.cycles.max())
    mhz = (cyc - 1) * 1e-6 / (setup.h * setup.time_scale)  # a budget one cycle short of every step
    _, r2 = pil.run(slow, mhz=mhz)
    assert r2.deadline_misses == setup.steps
    assert r2.metrics_block()["budget_cycles"] == pytest.approx(cyc - 1)


def _corrupting_progress(session, at: int, what: str):
    def progress(done, total):
        if done != at:
            return
        if what == "code":  # tsg_step's first instructions overwritten with UDF #255
            session.uc.mem_write(session.step_addr, b"\xff\xde" * 8)
            session.uc.ctl_remove_cache(session.step_addr, session.step_addr + 16)
        else:  # the instance's parameter pointer (mailbox offset 84) into unmapped memory
            session.uc.mem_write(pil_mailbox() + 84, (0xF000_0000).to_bytes(4, "little"))
    return progress


def pil_mailbox() -> int:
    from tsgyro_rt import pil

    return pil.MAILBOX


@pytest.mark.parametrize("what,pattern", [
    ("params", r"PIL step 3 faulted in the emulator \(pc 0x0800[0-9a-f]{4}: "
               r"Invalid memory read \(UC_ERR_READ_UNMAPPED\)\)"),
    ("code", r"PIL step 3 executed code the cycle model cannot charge \(pc 0x0800[0-9a-f]{4}: "
             r"block 0x0800[0-9a-f]{4}\+2 ends inside an instruction\)"),
])
def test_a_step_that_faults_in_the_emulator_stops_the_run_naming_the_step(what, pattern):
    _need_cross()
    from tsgyro_rt import pil

    setup = float_setup("paper_case1", 1e-4)
    setup.chunk = 3  # the corruption happens between the first and the second call of the C loop
    image = pil.build_image(setup)
    session = pil.PilSession(image, setup.steps, np.asarray(setup.scenario.xhat0), 168.0, 1e5)
    with pytest.raises(TargetError, match=pattern):
        session.execute(setup, progress=_corrupting_progress(session, 3, what))
    assert session.steps_done == 3


def test_a_step_past_the_cycle_cap_stops_the_run_naming_the_step(tmp_path):
    _need_cross()
    from tsgyro_rt import pil

    sc = scenario_file(tmp_path, "[sensor]\nnan_steps = [0, 1, 2]\n")  # the fault path is short
    setup = float_setup(sc, 1e-4)
    _, res = pil.run(setup)
    cheap, full = int(res.cycles[:3].max()), int(res.cycles[3])
    assert cheap < full
    with pytest.raises(TargetError, match=rf"PIL step 3 ran past the cycle cap .*cap {cheap} cycles"):
        pil.run(float_setup(sc, 1e-4), cycle_cap=cheap)


def test_block_cap_and_wrong_image_are_errors(tmp_path):
    _need_cross()
    from tsgyro_rt import pil

    setup = float_setup("paper_case1", 1e-4)
    image = pil.build_image(setup)
    session = pil.PilSession(image, setup.steps, np.zeros(4), 168.0, 1e5, block_cap=5)
    with pytest.raises(TargetError, match=r"PIL step 0 ran past the block cap"):
        session.execute(setup)
    bench = pil.PilImage(build=image.build, elf=image.build.elf, dis=image.dis, header=image.header, step=None)
    with pytest.raises(TargetError, match=r"symbol tsg_target_pil_step missing; is it a tsgyro-rt PIL image"):
        pil.PilSession(bench, setup.steps, np.zeros(4), 168.0, 1e5)


def test_pil_wants_the_float_fast_pow_setup():
    from tsgyro_rt import pil
    from tsgyro_rt.errors import TsgError

    with pytest.raises(TsgError, match="the PIL run needs the float core with fast_pow"):
        pil.run(sil.prepare(load_scenario("paper_case1"), duration=1e-4))


# --------------------------------------------------------------------------------------
# the command
# --------------------------------------------------------------------------------------

def test_cli_sil_target_writes_the_target_block(tmp_path, capsys):
    _need_cross()
    from tsgyro_rt.cli import main

    out = tmp_path / "o"
    assert main(["sil", "paper_case1", "--target", "cortex-m4f", "--mhz", "168", "--duration", str(DURATION),
                 "--no-plots", "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert "runs the target's float core with -DTSG_FAST_POW" in cap.err
    assert re.search(r"target cortex-m4f .*cycles per step median \d+ max \d+ of \d+ .*deadline misses 0", cap.out)
    m = json.loads((out / "metrics.json").read_text())
    t = m["target"]
    for key in ("cycles_median", "cycles_max", "budget_cycles", "deadline_misses", "stack_bytes_measured"):
        assert key in t
    assert t["budget_cycles"] == pytest.approx(1680.0) and t["deadline_misses"] == 0
    host = sil.execute(float_setup("paper_case1"))
    assert np.array_equal(np.load(out / "traces.npz")["u"], host.u)


def test_cli_sil_target_failure_is_one_line_and_writes_nothing(tmp_path, capsys, monkeypatch):
    _need_cross()
    from tsgyro_rt import pil
    from tsgyro_rt.cli import main

    monkeypatch.setattr(pil, "DEFAULT_CYCLE_CAP", 10)
    out = tmp_path / "o"
    assert main(["sil", str(scenario_file(tmp_path)), "--target", "cortex-m4f", "--specialized", "--duration",
                 "1e-4", "--save-inputs", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.match(r"tsgyro-rt: error: PIL step 0 ran past the cycle cap .*cap 10 cycles", err[0])
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("args,pattern", [
    (["--mhz", "100"], r"--mhz is an option of --target cortex-m4f"),
    (["--specialized"], r"--specialized is an option of --target cortex-m4f"),
    (["--target", "cortex-m4f", "--mhz", "0"], r"--mhz must be a finite number > 0, got 0"),
])
def test_cli_sil_target_options(tmp_path, capsys, args, pattern):
    from tsgyro_rt.cli import main

    out = tmp_path / "o"
    assert main(["sil", "paper_case1", "--duration", "1e-4", "--no-plots", "--out", str(out), *args]) == 2
    assert re.search(pattern, capsys.readouterr().err)
    assert not out.exists()


# --------------------------------------------------------------------------------------
# the C files: strict builds, no state
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("cc", ["gcc", "clang"])
@pytest.mark.parametrize("opt", ["-O0", "-O2"])
@pytest.mark.parametrize("src,flags,allowed", [
    ("host/tsg_pil_host.c", ["-DTSG_USE_FLOAT"], {"memcpy"}),
    ("host/tsg_target_pil.c", ["-DTSG_USE_FLOAT"], {"tsg_init", "tsg_reset", "tsg_step"}),
    ("host/tsg_target_pil.c", [], {"tsg_init", "tsg_reset", "tsg_step"}),
])
def test_pil_c_files_build_strictly_without_state(tmp_path, cc, opt, src, flags, allowed):
    import shutil
    import subprocess

    from conftest import CSRC
    from test_c_build import STRICT

    if shutil.which(cc) is None:
        pytest.fail(f"{cc} is not installed; `make test` installs it (apt-get install {cc})")
    obj = tmp_path / "x.o"
    defs = [f"-I{CSRC}", f"-I{GAINS}", '-DTSG_TARGET_HEADER="paper_case1.h"',
            "-DTSG_TARGET_PARAMS=TSG_PAPER_CASE1_PARAMS_INIT"]
    p = subprocess.run([cc, *STRICT, opt, *flags, *defs, "-c", str(CSRC / src), "-o", str(obj)],
                       capture_output=True, text=True)
    assert p.returncode == 0 and p.stderr == "", p.stderr
    out = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True).stdout
    syms = [(f[-2], f[-1]) for f in (ln.split() for ln in out.splitlines()) if len(f) >= 2]
    assert not [n for k, n in syms if k in "BbDdCGgSsVv"], out  # no globals with state
    assert {n for k, n in syms if k == "U"} <= allowed, out     # no malloc, no stdio


def test_pil_host_file_refuses_the_double_build(tmp_path):
    import subprocess

    from conftest import CSRC

    p = subprocess.run(["gcc", "-std=c99", f"-I{CSRC}", "-c", str(CSRC / "host/tsg_pil_host.c"), "-o",
                        str(tmp_path / "x.o")], capture_output=True, text=True)
    assert p.returncode != 0 and "built with -DTSG_USE_FLOAT" in p.stderr


@pytest.mark.parametrize("module", ["elftools", "unicorn"])
def test_cli_sil_target_without_the_target_extra_names_the_extra(tmp_path, capsys, monkeypatch, module):
    """A wheel installed without [target]: one line naming the extra, exit 2, not a ModuleNotFoundError."""
    from tsgyro_rt.cli import main

    monkeypatch.setitem(sys.modules, module, None)  # `import elftools` raises ImportError
    out = tmp_path / "o"
    assert main(["sil", str(scenario_file(tmp_path)), "--target", "cortex-m4f", "--duration", "1e-4", "--no-plots",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert re.match(rf"tsgyro-rt: error: sil --target needs .*\(module {module}\) of the target extra, not "
                    r"installed: pip install 'tsgyro-rt\[target\]'", err[0]), err[0]
    assert not out.exists() or not any(out.iterdir())


# --------------------------------------------------------------------------------------
# bounded memory: the figures stream chunk by chunk, unicorn's code buffer is bounded
# --------------------------------------------------------------------------------------

def test_step_histogram_gives_numpy_s_median_max_and_counts():
    from tsgyro_rt.cm4 import StepHistogram

    rng = np.random.default_rng(5)
    for n in (1, 2, 7, 1000, 1001):
        a = rng.integers(1400, 1500, n)
        hist = StepHistogram()
        for part in np.array_split(a, 5):
            hist.add(part)
        assert hist.total == n and hist.max() == a.max() and hist.median() == float(np.median(a))
        assert hist.count_above(1450.5) == int(np.sum(a > 1450.5))
        assert len(hist.values) <= 100  # memory per distinct value, not per step
    assert np.isnan(StepHistogram().median())


def test_pil_figures_of_a_decimated_run_are_those_of_every_step():
    """trace_every 7: the kept rows are every 7th step's, the medians, maxima and deadline misses those of all."""
    _need_cross()
    from tsgyro_rt import pil

    sc, _ = pil.pil_scenario(load_scenario("paper_case1"))
    full_setup = sil.prepare(sc, duration=0.03)
    full_setup.chunk = 500  # several drains of the native arrays
    _, full = pil.run(full_setup)
    setup = sil.prepare(sc, duration=0.03, trace_every=7)
    setup.chunk = 333
    run, res = pil.run(setup)
    assert len(full.cycles) == full.steps == res.steps == 3000 and res.trace_every == 7
    for key in ("instructions", "base_cycles", "taken", "cycles"):
        assert np.array_equal(getattr(res, key), getattr(full, key)[::7]), key
    assert len(res.cycles) == len(run.u)
    mb, want = res.metrics_block(), full.metrics_block()
    for key in ("steps", "instructions_median", "instructions_max", "cycles_median", "cycles_max",
                "deadline_misses"):
        assert mb[key] == want[key], key
    assert want["cycles_median"] == float(np.median(full.cycles)) and want["cycles_max"] == int(full.cycles.max())
    slow = pil.run(sil.prepare(sc, duration=0.03, trace_every=7), mhz=(want["cycles_median"] - 0.5) * 0.1)[1]
    assert slow.deadline_misses == int(np.sum(full.cycles > slow.budget_cycles)) > 0


def test_a_pil_session_holds_memory_of_a_chunk_not_of_the_run():
    """The native per-step arrays hold a chunk; unicorn's translated-code buffer is bounded (1 GiB by default)."""
    _need_cross()
    from tsgyro_rt import pil

    setup = float_setup("paper_case1", 1e-4)
    image = pil.build_image(setup)
    held = []
    for steps in (10_000, 10_000_000):
        session = pil.PilSession(image, steps, np.zeros(4), 168.0, 1e5)
        assert session.uc.ctl_get_tcg_buffer_size() == pil.TCG_BUFFER_BYTES <= 32 << 20
        held.append(sum(a.nbytes for a in session.native.arrays.values()))
        del session
    assert held[1] == held[0] + 3 * 4 * (sil.CHUNK - 10_000)  # 12 bytes a row, at most CHUNK rows


_RSS_SCRIPT = """
import os, sys
from tsgyro_rt import pil, sil
from tsgyro_rt.scenario import load_scenario

def rss():
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")

sc, _ = pil.pil_scenario(load_scenario("paper_case1"))
setup = sil.prepare(sc, duration=1.6, trace_every=10_000)
seen = {}
pil.run(setup, progress=lambda done, total: seen.setdefault(done, rss()))
print(seen[80_000], seen[160_000])
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/statm")
def test_pil_resident_memory_does_not_grow_with_the_steps():
    """RSS after 80,000 and after 160,000 steps of one run in a fresh process (traces decimated to a few rows):
    the growth is far below the ~300 bytes a step of unicorn's default code buffer (24 MB here)."""
    import os
    import subprocess

    _need_cross()
    p = subprocess.run([sys.executable, "-c", _RSS_SCRIPT], capture_output=True, text=True, env=dict(os.environ),
                       timeout=600)
    assert p.returncode == 0, p.stderr
    at_80k, at_160k = (int(v) for v in p.stdout.split())
    grow = at_160k - at_80k
    assert grow < 4 << 20, f"{grow / 80_000:.0f} bytes a step"
