"""The cycle model against an independent Cortex-M4 table (cortex-cycle-budget), on the executed instructions."""

from __future__ import annotations

import json

import pytest

from conftest import GAINS

from tsgyro_rt.cm4 import CycleModel, Insn, disassemble, normalize
from tsgyro_rt.cycle_check import cross_check, table_range

from test_target import _need_cross

STEPS = 100


def insn(mnemonic: str, operands: str = "") -> Insn:
    return Insn(0x1000, 4, mnemonic, operands, "f", normalize(mnemonic))


def test_the_table_lookup_and_where_the_two_models_differ():
    from cortex_cycle_budget import timing_model as tm

    m = CycleModel()
    # a condition code inside an FP mnemonic: the package's own lookup misses it (an unknown FP op, 1..2)
    assert tm.get_timing("vmovgt.f32", tm.resolve_timing_table("m4")) == (1, 2)
    assert table_range(insn("vmovgt.f32", "s0, s1")) == (1, 1) == table_range(insn("vmov.f32", "s0, s1"))
    assert table_range(insn("vnegle.f32", "s0, s1")) == (1, 1)
    # the same charge: FP arithmetic, VSQRT, VLDR, integer ALU, IT
    for mn, ops in (("vmul.f32", "s0, s1, s2"), ("vsqrt.f32", "s0, s1"), ("vldr", "s0, [r0]"),
                    ("adds", "r0, r1"), ("itt", "gt")):
        lo, hi = table_range(insn(mn, ops))
        assert lo == hi == m.cost(insn(mn, ops)), mn
    # the differences the cross-check attributes: multiple transfers, LDRD/STRD, branches
    assert table_range(insn("vpush", "{d8-d15}")) == (1, 2) and m.cost(insn("vpush", "{d8-d15}")) == 17
    assert table_range(insn("push", "{r4, r5, r6, lr}")) == (1, 2) and m.cost(insn("push", "{r4, r5, r6, lr}")) == 5
    assert table_range(insn("ldrd", "r0, r1, [r2]")) == (2, 2) and m.cost(insn("ldrd", "r0, r1, [r2]")) == 3
    assert table_range(insn("bne.n", "0x10")) == (1, 4) and m.cost(insn("bne.n", "0x10")) == 1


@pytest.mark.parametrize("step", [None, GAINS / "paper_case1_step.c"], ids=["generic", "specialized"])
def test_the_models_agree_but_for_the_named_terms(step):
    """On the case-1 trace the two models charge every instruction alike except the explained classes."""
    _need_cross()
    from tsgyro_rt import target

    build = target.cross_build(GAINS / "paper_case1.h", step=step)
    dis = disassemble(build.elf, target.CROSS + "objdump")
    Y, R, V, x0 = target.header_trace(STEPS)
    emu = target.emulate(build.elf, Y, R, V, x0, dis=dis)
    code = target.emulate(build.elf, Y, R, V, x0, dis=dis, mode="code")
    assert emu.executed == code.executed  # the dynamic counts do not depend on the hook mode
    assert sum(emu.executed.values()) == int(emu.instructions.sum())
    base, taken = float(emu.base_cycles.mean()), float(emu.taken.mean())
    r = cross_check(emu.executed, dis, STEPS, base, taken)
    assert r["same_elsewhere"], r["other"]
    terms = ("multiple", "doubles", "branches", "vmov2", "other")
    # complete decompositions of both totals
    assert r["model_p1"] == pytest.approx(sum(r[t]["model"] for t in terms) + taken - r["pipelined"])
    assert r["table_min"] == pytest.approx(sum(r[t]["table_min"] for t in terms))
    assert r["table_max"] == pytest.approx(sum(r[t]["table_max"] for t in terms))
    assert r["model_p3"] == pytest.approx(float(emu.cycles_at(3).mean()))
    # the table undercounts the multiple transfers (1..2 whatever N) and charges 4 to every branch at most
    assert r["multiple"]["table_max"] < r["multiple"]["model"]
    assert r["branches"]["table_max"] == pytest.approx(4 * r["branches"]["model"])
    assert sum(f["instructions"] for f in r["by_function"].values()) == pytest.approx(emu.instructions.mean())


def test_bench_target_reports_the_independent_figure(tmp_path, capsys):
    _need_cross()
    from tsgyro_rt.cli import main

    out = tmp_path / "m4.json"
    assert main(["bench", "--target", "cortex-m4f", "--specialized", "--steps", "50", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "independent check: cortex-cycle-budget" in text and "this model" in text
    rep = json.loads(out.read_text())
    ind = rep["independent_check"]
    assert ind["same_elsewhere"] and ind["table_min"] < ind["model_p1"] <= ind["model_p3"]
    assert ind["model_p3"] == rep["cycles_max_p3"]
