"""Static analysis of a Cortex-M4F image: disassembly, cycle model, worst-case stack.

Standard library only (the ``csrc/Makefile`` runs it with a plain ``python3``)::

    python3 -m tsgyro_rt.cm4 stack build/cortex-m4f/tsg_bench.elf --root tsg_step --su-dir build/cortex-m4f

Three parts:

- :func:`disassemble` reads ``arm-none-eabi-objdump -d`` into an address ->
  :class:`Insn` map with function boundaries;
- :class:`CycleModel` prices one instruction after the Cortex-M4 Technical
  Reference Manual (Arm 100166_0001, r0p1): Table 3-1 (processor instruction
  set) and section 7.2.3, Table 7-1 (FPU instruction set). See
  :meth:`CycleModel.cost` for the table and what is approximated;
- :func:`stack_usage` computes the worst-case stack of a function over its call
  graph: frames of our own functions from gcc's ``-fstack-usage`` files, frames
  of library functions (newlib's libm) from their instructions that lower SP.
"""

from __future__ import annotations

import argparse
import math
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import TsgError

#: Apt packages of the cross toolchain (and the hint of every "not found" error).
APT_HINT = "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi"


class TargetError(TsgError):
    """The cross toolchain is missing, a cross build failed, or the target analysis found a problem."""


#: The modules of the ``target`` extra (``pip install 'tsgyro-rt[target]'``) and their distributions.
TARGET_MODULES = (("elftools", "pyelftools"), ("unicorn", "unicorn"))


def require_target_extra(what: str = "the Cortex-M4F target") -> None:
    """Refuse, naming the extra to install, when a module of the ``target`` extra is missing.

    Parameters
    ----------
    what : str
        What needs them (the start of the message), e.g. ``"sil --target"``.

    Raises
    ------
    TargetError
        Naming the missing distributions and ``pip install 'tsgyro-rt[target]'``.
    """
    import importlib

    missing = []
    for module, dist in TARGET_MODULES:
        try:
            importlib.import_module(module)
        except (ImportError, OSError):  # OSError: a binding whose shared library cannot be loaded
            missing.append(f"{dist} (module {module})")
    if missing:
        raise TargetError(f"{what} needs {' and '.join(missing)} of the target extra, not installed: "
                          "pip install 'tsgyro-rt[target]'")


class StepHistogram:
    """The counts of the values of a per-step figure (instructions, cycles), added chunk by chunk.

    Memory is two int64 per distinct value, not per step: a long PIL run keeps its exact
    median, maximum and deadline misses without its per-step arrays.
    """

    def __init__(self) -> None:
        self.values = np.zeros(0, dtype=np.int64)  #: distinct values, ascending
        self.counts = np.zeros(0, dtype=np.int64)  #: steps of each value

    def add(self, a: np.ndarray) -> None:
        """Count the values of ``a`` (integers)."""
        if a.size == 0:
            return
        v, c = np.unique(np.asarray(a, dtype=np.int64), return_counts=True)
        values, inv = np.unique(np.concatenate([self.values, v]), return_inverse=True)
        counts = np.zeros(len(values), dtype=np.int64)
        np.add.at(counts, inv, np.concatenate([self.counts, c.astype(np.int64)]))
        self.values, self.counts = values, counts

    @property
    def total(self) -> int:
        """Values counted."""
        return int(self.counts.sum())

    def median(self) -> float:
        """``numpy.median`` of the values counted (NaN for none)."""
        n = self.total
        if n == 0:
            return math.nan
        cum = np.cumsum(self.counts)
        lo, hi = (self.values[np.searchsorted(cum, i + 1)] for i in ((n - 1) // 2, n // 2))
        return (float(lo) + float(hi)) / 2.0

    def max(self) -> int:
        """The largest value counted (0 for none)."""
        return int(self.values[-1]) if len(self.values) else 0

    def count_above(self, x: float) -> int:
        """Values counted that are > x."""
        return int(self.counts[self.values > x].sum())


class StepFigures:
    """The per-step target figures of a run, taken chunk by chunk from :meth:`tsgyro_rt.pil.NativeCounter.drain`.

    Every step goes into the :class:`StepHistogram` of its instructions and of its cycles; the rows
    of the steps k with k % trace_every == 0 (the SIL traces' rows) are kept as arrays. The memory is
    that of the traces, not of the steps.

    Parameters
    ----------
    steps, trace_every : int
    refill : int
        The cycle model's branch refill (cycles = base + refill * taken).
    """

    def __init__(self, steps: int, trace_every: int, refill: int) -> None:
        self.trace_every, self.refill, self.done = int(trace_every), int(refill), 0
        rows = -(-int(steps) // self.trace_every)
        self.rows = {key: np.zeros(rows, dtype=np.int64) for key in ("instructions", "base_cycles", "taken")}
        self.instructions, self.cycles = StepHistogram(), StepHistogram()

    def add(self, ins: np.ndarray, base: np.ndarray, taken: np.ndarray) -> None:
        """The next ``len(ins)`` steps."""
        m, k0, n = len(ins), self.done, self.trace_every
        self.instructions.add(ins)
        self.cycles.add(base + self.refill * taken)
        first = (-k0) % n
        if first < m:
            r0 = (k0 + first) // n
            count = len(range(first, m, n))
            for key, a in (("instructions", ins), ("base_cycles", base), ("taken", taken)):
                self.rows[key][r0:r0 + count] = a[first:m:n]
        self.done += m

    def kept(self) -> dict[str, np.ndarray]:
        """The rows kept so far (instructions, base_cycles, taken)."""
        n = -(-self.done // self.trace_every)
        return {key: a[:n].copy() for key, a in self.rows.items()}


def find_tool(name: str) -> str:
    """Absolute path of a toolchain program.

    Raises
    ------
    TargetError
        If it is not on PATH (the message says what to install).
    """
    path = shutil.which(name)
    if path is None:
        raise TargetError(f"{name} not found: {APT_HINT}")
    return path


# --------------------------------------------------------------------------------------
# disassembly
# --------------------------------------------------------------------------------------

_FUNC_RE = re.compile(r"^([0-9a-f]+) <(.+)>:$")
_INSN_RE = re.compile(r"^\s*([0-9a-f]+):\t([0-9a-f]{4}(?: [0-9a-f]{4})?)\s*\t(\S+)(?:\t(.*))?$")
_TARGET_RE = re.compile(r"^([0-9a-f]+) <([^+>]+)(\+0x[0-9a-f]+)?>$")

CONDS = ("eq", "ne", "cs", "hs", "cc", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt", "gt", "le", "al")


@dataclass(frozen=True)
class Insn:
    """One instruction of the disassembly.

    Attributes
    ----------
    addr : int
    size : int
        2 or 4 bytes.
    mnemonic : str
        As objdump prints it, e.g. ``"vmovgt.f32"``, ``"ldr.w"``.
    operands : str
        Operands without objdump's ``@`` comment.
    func : str
        Name of the function that contains it.
    base : str
        Mnemonic without width qualifier, data type, condition and S suffix (``"vmov"``).
    """

    addr: int
    size: int
    mnemonic: str
    operands: str
    func: str
    base: str


@dataclass
class Disassembly:
    """Instructions of an image by address, and the functions that hold them."""

    insns: dict[int, Insn]
    functions: dict[str, tuple[int, int]]  #: name -> (start, end) address

    def block(self, addr: int, size: int) -> tuple[Insn, ...]:
        """The instructions of the address range [addr, addr + size).

        Raises
        ------
        TargetError
            If the range does not start and end on instruction boundaries.
        """
        out = []
        a, end = addr, addr + size
        while a < end:
            ins = self.insns.get(a)
            if ins is None:
                raise TargetError(f"no instruction at 0x{a:08x} (block 0x{addr:08x}+{size}); "
                                  "is the disassembly of the same ELF?")
            out.append(ins)
            a += ins.size
        if a != end:
            raise TargetError(f"block 0x{addr:08x}+{size} ends inside an instruction")
        return tuple(out)


def normalize(mnemonic: str) -> str:
    """The base mnemonic: lower case, without .w/.n, FP data types, condition code and S suffix.

    Examples: ``"ldr.w" -> "ldr"``, ``"vmovgt.f32" -> "vmov"``, ``"bls.n" -> "b"``,
    ``"addseq" -> "add"``, ``"itte" -> "it"``. Unknown mnemonics come back unchanged
    (lower case, qualifiers stripped) and are classified ``"unknown"``.
    """
    m = mnemonic.lower().split(".", 1)[0]
    if re.fullmatch(r"it[te]{0,3}", m):
        return "it"
    if m in _TABLE:
        return m
    for i in range(len(m) - 1, 0, -1):
        base, rest = m[:i], m[i:]
        info = _TABLE.get(base)
        if info is None:
            continue
        allow_s = info[1]
        if rest in CONDS or (allow_s and (rest == "s" or (rest[:1] == "s" and rest[1:] in CONDS))):
            return base
    return m


def parse_objdump(text: str) -> Disassembly:
    """Parse the output of ``objdump -d`` of a Thumb image.

    Parameters
    ----------
    text : str

    Returns
    -------
    Disassembly
    """
    insns: dict[int, Insn] = {}
    starts: list[tuple[int, str]] = []
    func = "?"
    for line in text.splitlines():
        m = _FUNC_RE.match(line)
        if m:
            func = m.group(2)
            starts.append((int(m.group(1), 16), func))
            continue
        m = _INSN_RE.match(line)
        if not m:
            continue
        addr = int(m.group(1), 16)
        size = 2 * len(m.group(2).split())
        mnem = m.group(3)
        ops = (m.group(4) or "").split("@", 1)[0].strip()
        insns[addr] = Insn(addr, size, mnem, ops, func, normalize(mnem))
    functions: dict[str, tuple[int, int]] = {}
    ends = {s: max((a + i.size for a, i in insns.items() if i.func == name), default=s) for s, name in starts}
    for s, name in starts:
        functions[name] = (s, ends[s])
    return Disassembly(insns, functions)


def disassemble(elf: str | Path, objdump: str = "arm-none-eabi-objdump") -> Disassembly:
    """Disassemble an ELF with objdump.

    Raises
    ------
    TargetError
        If objdump is missing or fails.
    """
    exe = find_tool(objdump) if "/" not in objdump else objdump
    p = subprocess.run([exe, "-d", str(elf)], capture_output=True, text=True)
    if p.returncode != 0:
        raise TargetError(f"{objdump} -d {elf} failed: {p.stderr.strip()}")
    return parse_objdump(p.stdout)


# --------------------------------------------------------------------------------------
# cycle model
# --------------------------------------------------------------------------------------

#: base mnemonic -> (class, accepts an S suffix)
_TABLE: dict[str, tuple[str, bool]] = {}


def _add(cls: str, names: str, s: bool = False) -> None:
    for n in names.split():
        _TABLE[n] = (cls, s)


_add("alu", "mov mvn add adc sub sbc rsb and orr eor bic orn lsl lsr asr ror rrx neg", s=True)
_add("mul", "mul", s=True)
_add("alu", "movw movt addw subw adr cmp cmn tst teq clz rbit rev rev16 revsh sxtb sxth uxtb uxth "
     "sxtab sxtah uxtab uxtah sxtb16 uxtb16 ubfx sbfx bfi bfc usat ssat usat16 ssat16 sel "
     "qadd qsub qdadd qdsub qadd8 qadd16 qsub8 qsub16 sadd8 sadd16 ssub8 ssub16 uadd8 uadd16 usub8 usub16 "
     "uqadd8 uqadd16 uqsub8 uqsub16 shadd8 shadd16 uhadd8 uhadd16 usad8 usada8 pkhbt pkhtb "
     "nop mrs msr cpsie cpsid dmb dsb isb sev wfi wfe yield bkpt svc")
_add("mul", "mla mls smull umull smlal umlal umaal smulbb smulbt smultb smultt smulwb smulwt smlabb smlabt "
     "smlatb smlatt smlawb smlawt smmul smmulr smmla smmlar smmls smmlsr smuad smuadx smusd smusdx smlad "
     "smladx smlsd smlsdx smlald smlaldx smlsld smlsldx smlalbb smlalbt smlaltb smlaltt", s=True)
_add("div", "sdiv udiv")
_add("load", "ldr ldrb ldrh ldrsb ldrsh ldrex ldrexb ldrexh ldrt ldrbt ldrht ldrsbt ldrsht")
_add("store", "str strb strh strex strexb strexh strt strbt strht")
_add("load2", "ldrd")
_add("store2", "strd")
_add("ldm", "ldm ldmia ldmfd ldmdb ldmea pop")
_add("stm", "stm stmia stmea stmdb stmfd push")
_add("branch", "b bl bx blx cbz cbnz")
_add("table_branch", "tbb tbh")
_add("it", "it")
_add("fp_alu", "vadd vsub vmul vnmul vabs vneg vcmp vcmpe vcvt vcvtr vcvtb vcvtt vmrs vmsr")
_add("fp_mac", "vmla vmls vnmla vnmls vfma vfms vfnma vfnms")
_add("fp_div", "vdiv vsqrt")
_add("fp_ls", "vldr vstr")
_add("fp_lsm", "vldm vldmia vldmdb vstm vstmia vstmdb vpush vpop")
_add("fp_mov", "vmov")

_CORE_REG = re.compile(r"\b(r1[0-5]|r[0-9]|sb|sl|fp|ip|sp|lr|pc)\b")


def _reglist_words(ops: str) -> int:
    """Number of 32-bit words moved by a register list ``{r4, r5, lr}``, ``{d8-d9}``, ``{s16-s19}``."""
    m = re.search(r"\{([^}]*)\}", ops)
    if m is None:
        return 1
    words = 0
    for item in (t.strip() for t in m.group(1).split(",")):
        r = re.fullmatch(r"([rsd])(\d+)-[rsd](\d+)", item)
        if r:
            n = int(r.group(3)) - int(r.group(2)) + 1
            words += 2 * n if r.group(1) == "d" else n
        elif item:
            words += 2 if re.fullmatch(r"d\d+", item) else 1
    return words


@dataclass(frozen=True)
class CycleModel:
    """Cycles of one instruction on a Cortex-M4F, after the Cortex-M4 TRM (Arm 100166_0001).

    Attributes
    ----------
    refill : int
        P, the pipeline refill after a taken branch or any write of the PC (the TRM
        gives 1 to 3 "depending on the alignment and width of the target instruction,
        and whether the processor manages to speculate the address early").
        Cycle counts are kept as ``base + refill * taken``, so any P can be applied
        afterwards (:meth:`cycles`).
    div : int
        SDIV/UDIV (TRM: 2 to 12, early termination on the operands' magnitudes):
        the worst case is charged.
    fp_div : int
        VDIV.F32 and VSQRT.F32 (TRM Table 7-1: 14).
    fp_mac : int
        VMLA/VMLS/VNMLA/VNMLS and VFMA/VFMS/VFNMA/VFNMS (TRM Table 7-1: 3).
    """

    refill: int = 2
    div: int = 12
    fp_div: int = 14
    fp_mac: int = 3

    def classify(self, ins: Insn) -> str:
        """Class of an instruction (``"unknown"`` if its mnemonic is not in the table)."""
        info = _TABLE.get(ins.base)
        return info[0] if info else "unknown"

    def is_ls_single(self, ins: Insn) -> bool:
        """A single-register LDR/STR, which the M4 pipelines with a neighbouring one."""
        return self.classify(ins) in ("load", "store") and "pc" not in _dest(ins)

    def cost(self, ins: Insn, after_ls_single: bool = False) -> int:
        """Cycles of one instruction, without the refill P of a taken branch.

        Parameters
        ----------
        ins : Insn
        after_ls_single : bool
            The instruction directly follows (in execution order, without a branch)
            a single LDR/STR: a single LDR/STR then pipelines and costs 1.

        Returns
        -------
        int
            The TRM's cycles (Table 3-1, 7-1): data processing, multiply and MAC 1;
            SDIV/UDIV ``div``; LDR/STR 2 (1 when pipelined after a single LDR/STR);
            LDRD/STRD 3; LDM/STM/PUSH/POP 1+N; B/BL/BX/BLX/CBZ/CBNZ 1 (+P if taken,
            added by the caller); TBB/TBH 2 (+P); IT 1 (never folded); VADD, VSUB,
            VMUL, VNMUL, VABS, VNEG, VCMP, VCVT, VMRS, VMSR 1; VMLA-family and VFMA-family
            ``fp_mac``; VDIV, VSQRT ``fp_div``; VLDR/VSTR 2; VLDM/VSTM/VPUSH/VPOP 1+N
            (N words); VMOV between FP registers, immediate, or one core register 1,
            with two core registers 2. Unknown instructions count 1.

        Notes
        -----
        Approximated: zero flash and RAM wait states (code in zero-wait memory or the
        flash accelerator always hitting); P a constant; no stalls for an address
        that depends on the previous instruction's result, for LDR after STR with a
        register offset, or for FP results used before their latency; IT never
        folded into the preceding 16-bit instruction; an instruction that fails its
        condition code is charged as executed; VLDR/VSTR never pipelined.
        """
        cls = self.classify(ins)
        if cls in ("load", "store"):
            return 1 if after_ls_single and "pc" not in _dest(ins) else 2
        if cls in ("load2", "store2"):
            return 3
        if cls in ("ldm", "stm", "fp_lsm"):
            return 1 + _reglist_words(ins.operands)
        if cls == "div":
            return self.div
        if cls == "table_branch":
            return 2
        if cls == "fp_mac":
            return self.fp_mac
        if cls == "fp_div":
            return self.fp_div
        if cls == "fp_ls":
            return 2
        if cls == "fp_mov":
            return 2 if len(_CORE_REG.findall(ins.operands)) >= 2 else 1
        return 1

    def cycles(self, base: int, taken: int, refill: int | None = None) -> int:
        """Total cycles from the base cycles and the number of taken branches."""
        return base + (self.refill if refill is None else refill) * taken

    def describe(self) -> dict[str, object]:
        """The model as a JSON-ready dict (for reports)."""
        return {
            "source": "Cortex-M4 TRM (Arm 100166_0001) Table 3-1 and Table 7-1",
            "refill_P": self.refill, "div": self.div, "fp_div": self.fp_div, "fp_mac": self.fp_mac,
            "alu_mul_mac": 1, "ldr_str": "2, 1 when pipelined after a single LDR/STR", "ldrd_strd": 3,
            "ldm_stm_push_pop": "1+N", "branch": "1, +P if taken", "it": 1, "vldr_vstr": 2,
            "vldm_vstm_vpush_vpop": "1+N words", "vmov": "1, 2 with two core registers", "fp_other": 1,
            "wait_states": 0,
            "approximations": "zero wait states; constant P; no data-dependency stalls; IT never folded; "
                              "condition-failed instructions charged as executed; VLDR/VSTR not pipelined",
        }


def _dest(ins: Insn) -> str:
    """First operand (destination of a load)."""
    return ins.operands.split(",", 1)[0].strip()


# --------------------------------------------------------------------------------------
# stack
# --------------------------------------------------------------------------------------

@dataclass
class StackReport:
    """Worst-case stack of a function over its call graph.

    Attributes
    ----------
    root : str
    total : int
        Bytes: the root's frame plus the deepest chain of callee frames.
    path : list of (function, frame bytes, source)
        The deepest chain, root first; source is ``"su"`` (gcc -fstack-usage) or
        ``"disasm"`` (sum of the SP decrements of the function's instructions).
    frames : dict
        Frame of every reachable function.
    calls : dict
        Direct callees of every reachable function (BL and tail-call B).
    """

    root: str
    total: int
    path: list[tuple[str, int, str]]
    frames: dict[str, int] = field(default_factory=dict)
    calls: dict[str, list[str]] = field(default_factory=dict)

    def text(self) -> str:
        """Printable report."""
        lines = [f"worst-case stack of {self.root}: {self.total} bytes"]
        for name, frame, src in self.path:
            how = "gcc -fstack-usage" if src == "su" else "disassembly: push/vpush/sub sp"
            lines.append(f"  {name:<20} {frame:>5}  ({how})")
        lines.append("  counted: the frames of every function reachable from the root, newlib's libm "
                     "included; tail calls counted as nested (an upper bound); not counted: an exception "
                     "frame if the step runs in an interrupt (32 bytes, 104 with FP context)")
        return "\n".join(lines)


def read_su(folder: str | Path) -> dict[str, tuple[int, str]]:
    """Frames from gcc's ``-fstack-usage`` files (``*.su``) in a folder: name -> (bytes, qualifier)."""
    out: dict[str, tuple[int, str]] = {}
    for f in sorted(Path(folder).glob("*.su")):
        for line in f.read_text(encoding="utf-8").splitlines():
            parts = line.split("\t")
            if len(parts) >= 3:
                out[parts[0].rsplit(":", 1)[-1]] = (int(parts[1]), parts[2])
    return out


def frame_from_disasm(insns: list[Insn]) -> int:
    """Upper bound of a function's frame: the sum of all its SP decrements.

    PUSH/STMDB SP! (4 bytes a register), VPUSH/VSTMDB SP! (4 bytes a word),
    SUB SP by an immediate, STR with pre-decrement of SP.

    Raises
    ------
    TargetError
        For an SP change by a register (alloca, VLA): no static bound.
    """
    total = 0
    for ins in insns:
        ops = ins.operands.replace(" ", "")
        b = ins.base
        if b == "push" or b == "vpush" or (b in ("stmdb", "stmfd", "vstmdb") and ops.startswith("sp!")):
            total += 4 * _reglist_words(ins.operands)
        elif b in ("sub", "subw") and (ops.startswith("sp,#") or ops.startswith("sp,sp,#")):
            total += int(ops.rsplit("#", 1)[1], 0)
        elif b in ("sub", "subw", "mov") and ops.startswith("sp,"):
            raise TargetError(f"{ins.func}: SP set from a register at 0x{ins.addr:08x} ({ins.mnemonic} "
                              f"{ins.operands}): dynamic stack, no static bound")
        elif b == "str" and re.search(r"\[sp,#-(\d+)\]!", ops):
            total += int(re.search(r"\[sp,#-(\d+)\]!", ops).group(1))  # type: ignore[union-attr]
    return total


def call_graph(dis: Disassembly) -> dict[str, list[str]]:
    """Direct callees of each function: BL/BLX to a label, and B to another function (tail call).

    Raises
    ------
    TargetError
        For an indirect call (BLX register), which has no static bound.
    """
    graph: dict[str, list[str]] = {name: [] for name in dis.functions}
    for ins in dis.insns.values():
        if ins.base not in ("b", "bl", "blx", "bx"):
            continue
        m = _TARGET_RE.match(ins.operands)
        if m is None:
            if ins.base == "blx" or (ins.base == "bx" and ins.operands.strip() != "lr"):
                raise TargetError(f"{ins.func}: indirect branch at 0x{ins.addr:08x} ({ins.mnemonic} "
                                  f"{ins.operands}): call graph not static")
            continue
        target = m.group(2)
        if ins.base in ("bl", "blx") or target != ins.func:
            if target not in graph[ins.func]:
                graph[ins.func].append(target)
    return graph


def stack_usage(dis: Disassembly, root: str, su: dict[str, tuple[int, str]] | None = None) -> StackReport:
    """Worst-case stack of ``root`` and everything it can call.

    Parameters
    ----------
    dis : Disassembly
    root : str
    su : dict, optional
        Frames from :func:`read_su`; used where present (and checked: a "dynamic"
        frame is an error), the disassembly otherwise.

    Raises
    ------
    TargetError
        Unknown root, recursion, a dynamic frame or an indirect call.
    """
    su = su or {}
    if root not in dis.functions:
        raise TargetError(f"{root}: no such function in the image")
    graph = call_graph(dis)
    by_func: dict[str, list[Insn]] = {}
    for ins in dis.insns.values():
        by_func.setdefault(ins.func, []).append(ins)
    frames: dict[str, int] = {}
    source: dict[str, str] = {}
    best: dict[str, tuple[int, list[str]]] = {}

    def frame(name: str) -> int:
        if name not in frames:
            if name in su:
                size, qual = su[name]
                if qual.startswith("dynamic") and "bounded" not in qual:
                    raise TargetError(f"{name}: dynamic stack frame ({qual}): a VLA or alloca")
                frames[name], source[name] = size, "su"
            else:
                frames[name], source[name] = frame_from_disasm(by_func.get(name, [])), "disasm"
        return frames[name]

    def walk(name: str, active: tuple[str, ...]) -> tuple[int, list[str]]:
        if name in active:
            raise TargetError(f"recursion: {' -> '.join(active + (name,))}: no static stack bound")
        if name in best:
            return best[name]
        deepest: tuple[int, list[str]] = (0, [])
        for callee in graph.get(name, []):
            d = walk(callee, active + (name,))
            if d[0] > deepest[0]:
                deepest = d
        best[name] = (frame(name) + deepest[0], [name] + deepest[1])
        return best[name]

    total, chain = walk(root, ())
    calls = {n: graph.get(n, []) for n in frames}
    return StackReport(root, total, [(n, frames[n], source[n]) for n in chain], dict(frames), calls)


def reachable(dis: Disassembly, root: str) -> list[str]:
    """Functions reachable from root (root first), by :func:`call_graph`."""
    graph = call_graph(dis)
    seen: list[str] = []
    todo = [root]
    while todo:
        n = todo.pop()
        if n not in seen:
            seen.append(n)
            todo.extend(graph.get(n, []))
    return seen


def main(argv: list[str] | None = None) -> int:
    """``python -m tsgyro_rt.cm4 stack ELF [--root F] [--su-dir DIR] [--objdump X]``."""
    ap = argparse.ArgumentParser(prog="python -m tsgyro_rt.cm4", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    st = sub.add_parser("stack", help="worst-case stack of a function over its call graph")
    st.add_argument("elf")
    st.add_argument("--root", default="tsg_step")
    st.add_argument("--su-dir", default=None, help="folder with gcc -fstack-usage files (*.su)")
    st.add_argument("--objdump", default="arm-none-eabi-objdump")
    args = ap.parse_args(argv)
    try:
        dis = disassemble(args.elf, args.objdump)
        rep = stack_usage(dis, args.root, read_su(args.su_dir) if args.su_dir else None)
    except TsgError as exc:
        print(f"tsgyro_rt.cm4: error: {exc}", file=sys.stderr)
        return 2
    print(rep.text())
    return 0


__all__ = ["APT_HINT", "TargetError", "TARGET_MODULES", "require_target_extra", "StepHistogram", "StepFigures",
           "find_tool", "CONDS", "Insn", "Disassembly", "normalize", "parse_objdump",
           "disassemble", "CycleModel", "StackReport", "read_su", "frame_from_disasm", "call_graph", "stack_usage",
           "reachable", "main"]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
