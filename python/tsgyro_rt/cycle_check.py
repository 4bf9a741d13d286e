"""An independent check of the Cortex-M4F cycle model, on the instructions that actually run.

The emulated cycle counts of :mod:`tsgyro_rt.target` come from the project's own model
(:class:`tsgyro_rt.cm4.CycleModel`, after the Cortex-M4 TRM). The
``cortex-cycle-budget`` package (pip) holds an independent table of the same TRM: a
``(min, max)`` cycle range per mnemonic, meant for a static walk of a call graph in
which every instruction counts once. :func:`cross_check` charges that table to the
*dynamic* instruction counts of an emulated run (how often each instruction ran inside
``tsg_step``), per function and per instruction class, and sets the two models side by
side.

Where they differ, and why (each difference is a term of :func:`cross_check`'s result):

- **single loads and stores** (``ldr``, ``str``): both charge 2, but the TRM pipelines a
  single LDR/STR that follows another one to 1 cycle; the project's model does, the
  table does not (``pipelined``: the cycles the table charges more);
- **load/store multiple** (``push``, ``pop``, ``ldm``, ``stm``, ``vpush``, ``vpop``,
  ``vldm``, ``vstm``): the TRM charges 1 + N (N registers, words for the FP ones); the
  table charges 1 .. 2 whatever N (``multiple``: the cycles the table charges less);
- **branches**: the TRM charges 1, plus the refill P = 1 .. 3 when taken; the table
  charges every branch 1 .. 4, taken or not, so its minimum counts no refill and its
  maximum a refill of 3 even on branches that fall through (``branches``);
- **LDRD/STRD**: the TRM charges 1 + N = 3, the table 2 (``doubles``);
- **VMOV with two core registers**: the TRM charges 2, the table 1 (``vmov2``);
- the table's lookup does not strip a condition code inside an FP mnemonic
  (``vmovgt.f32``, ``vnegle.f32``) and then charges it as an unknown FP instruction,
  1 .. 2: :func:`table_range` looks such mnemonics up without their condition, as the
  table means them;
- everything else (integer data processing, IT, FP arithmetic, VLDR/VSTR, VSQRT/VDIV)
  is charged the same by both, which the result checks (``same_elsewhere``).

So the table's range is no bound of the real cost: it undercounts the multiple
transfers and overcounts pipelined loads and untaken branches. On the case-1 trace the
project's model at P = 1 .. 3 and the table's range are reported together by
``tsgyro-rt bench --target cortex-m4f``.
"""

from __future__ import annotations

from typing import Any

from .cm4 import CycleModel, Disassembly, Insn

__all__ = ["MULTIPLE", "table_range", "cross_check", "table_version"]

#: Classes of the project's model that the TRM charges 1 + N and the table 1 .. 2.
MULTIPLE = ("ldm", "stm", "fp_lsm")


def _table() -> Any:
    """The package's M4 timing table (TargetError-free import: the caller checks availability)."""
    from cortex_cycle_budget import timing_model

    return timing_model


def table_version() -> str:
    """Version of the installed cortex-cycle-budget package."""
    from importlib.metadata import version

    return version("cortex-cycle-budget")


def table_range(ins: Insn) -> tuple[int, int]:
    """The table's (min, max) cycles of one instruction.

    Parameters
    ----------
    ins : Insn
        Its mnemonic as objdump prints it; a condition code inside an FP mnemonic
        (``vmovgt.f32``) is dropped first (``vmov.f32``), which the table's own lookup
        does not do.

    Returns
    -------
    tuple of int
    """
    tm = _table()
    table = tm.resolve_timing_table("m4")
    m = ins.mnemonic.lower()
    head, dot, rest = m.partition(".")
    if head.startswith("v") and m not in table:
        for cond in tm.COND_SUFFIXES:
            if head.endswith(cond) and head[:-len(cond)] + dot + rest in table:
                m = head[:-len(cond)] + dot + rest
                break
    return tm.get_timing(m, table)


def cross_check(executed: dict[int, int], dis: Disassembly, steps: int, base: float, taken: float,
                model: CycleModel | None = None) -> dict[str, Any]:
    """Charge the independent table to the executed instructions and compare with the project's model.

    Parameters
    ----------
    executed : dict
        Address -> executions over the run (:attr:`tsgyro_rt.target.EmulationResult.executed`).
    dis : Disassembly
        Disassembly of the same ELF.
    steps : int
        Steps of the run (the figures are per step).
    base : float
        The project's model's cycles per step without refills (pipelining included).
    taken : float
        Taken branches per step in the run (the model's refills).
    model : CycleModel, optional

    Returns
    -------
    dict
        ``table_min``, ``table_max`` (cycles per step under the table); ``model_p1``,
        ``model_p3`` (the project's model at P = 1 and 3); ``model_unpipelined`` (its
        cycles without refills and without the load pipelining); ``pipelined`` (the
        cycles its pipelining saves); ``by_function`` ({name: {"instructions",
        "table_min", "table_max", "model_unpipelined"}}); the difference terms
        ``multiple``, ``doubles``, ``branches``, ``vmov2`` and ``other``, each
        {"table_min", "table_max", "model"} (the model without refills or pipelining);
        and ``same_elsewhere``: both charge every other instruction the same.
    """
    model = model or CycleModel()
    per_fn: dict[str, dict[str, float]] = {}
    keys = ("multiple", "doubles", "branches", "vmov2", "other")
    terms = {k: {"table_min": 0.0, "table_max": 0.0, "model": 0.0} for k in keys}
    unpipelined = 0.0
    lo_total = hi_total = 0.0
    for addr, k in executed.items():
        ins = dis.insns[addr]
        n = k / steps
        lo, hi = table_range(ins)
        mine = model.cost(ins, False)
        cls = model.classify(ins)
        f = per_fn.setdefault(ins.func, {"instructions": 0.0, "table_min": 0.0, "table_max": 0.0,
                                         "model_unpipelined": 0.0})
        f["instructions"] += n
        f["table_min"] += n * lo
        f["table_max"] += n * hi
        f["model_unpipelined"] += n * mine
        lo_total += n * lo
        hi_total += n * hi
        unpipelined += n * mine
        if cls in MULTIPLE:
            key = "multiple"
        elif cls in ("load2", "store2"):
            key = "doubles"
        elif cls in ("branch", "table_branch"):
            key = "branches"
        elif cls == "fp_mov" and mine == 2:
            key = "vmov2"
        else:
            key = "other"
        terms[key]["table_min"] += n * lo
        terms[key]["table_max"] += n * hi
        terms[key]["model"] += n * mine
    other = terms["other"]
    return {
        "table": f"cortex-cycle-budget {table_version()} (Cortex-M4 table)",
        "table_min": lo_total, "table_max": hi_total,
        "model_p1": base + taken, "model_p3": base + 3 * taken,
        "model_unpipelined": unpipelined, "pipelined": unpipelined - base,
        "by_function": dict(sorted(per_fn.items(), key=lambda t: -t[1]["instructions"])),
        **terms,
        "same_elsewhere": other["table_min"] == other["table_max"] == other["model"],
    }
