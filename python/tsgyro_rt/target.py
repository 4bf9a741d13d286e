"""Cortex-M4F readiness: cross build, emulated execution and timing of the float step.

- :func:`cross_build` runs ``make -C csrc PLATFORM=cortex-m4f`` (arm-none-eabi-gcc,
  ``-mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard -O2``, the strict
  warning set, ``-ffp-contract=off``) and reads back the sizes and the worst-case
  stack (:class:`BuildInfo`);
- :func:`emulate` executes the benchmark image (``csrc/host/tsg_target_bench.c``
  linked with the core and newlib's libm) on unicorn's Cortex-M4 model with the
  FPU on, over an input trace in RAM, and counts per ``tsg_step`` call the
  instructions executed and their cycles under :class:`~tsgyro_rt.cm4.CycleModel`
  (:class:`EmulationResult`);
- :func:`compare_host` checks the emulated outputs against the host float build
  on the same (float32) inputs;
- :func:`report` does all of it for a gains header and a case-1 closed-loop trace
  and returns the JSON-ready figures (keys ``instructions_median``, ``cycles_max``,
  ``budget_cycles``, ``text_bytes``, ``stack_bytes``, ...).

Standalone: ``python -m tsgyro_rt.target [--mhz 168] [--steps 1000] [--json out.json]``.
Needs ``arm-none-eabi-gcc`` with newlib (``apt-get install gcc-arm-none-eabi
libnewlib-arm-none-eabi``) and the ``target`` extra (``pip install -e '.[target]'``:
unicorn, pyelftools).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import struct
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._cache import cache_dir, cached_entry
from .cm4 import (CycleModel, Disassembly, Insn, StackReport, TargetError, disassemble, find_tool, read_su,
                  reachable, require_target_extra, stack_usage)
from .errors import TsgError
from .resources import csrc_dir, gains_dir

__all__ = ["BuildInfo", "EmulationResult", "HostComparison", "TargetError", "cross_build", "emulate",
           "compare_host", "report", "header_trace", "default_header", "default_design", "main", "MAX_EMULATED_STEPS"]

CROSS = "arm-none-eabi-"
#: What ``make`` printed, kept in a cached build folder (:attr:`BuildInfo.make_output`).
MAKE_LOG = "make-output.txt"

#: Memory map of the emulated part (STM32F4-like; see csrc/host/tsg_target.ld).
FLASH_BASE, FLASH_SIZE = 0x0800_0000, 1 << 20
RAM_BASE, RAM_SIZE = 0x2000_0000, 128 << 10
#: Trace buffers live in a separate region (external RAM on a real part) so that the
#: image's own RAM holds only its data, bss and stack.
TRACE_BASE = 0x6000_0000
#: Return address of the call into the image: the emulation stops there.
RETURN_ADDR = FLASH_BASE + FLASH_SIZE - 0x10
STACK_PAINT = 0xA5
JOB_FORMAT = "<8I4f"  # tsg_target_job_t on the 32-bit target, float build


#: Most steps of one :func:`report` (``bench --target --steps``): it keeps every step of the trace and its counts.
MAX_EMULATED_STEPS = 1_000_000


def default_header() -> Path:
    """The built-in gains header of the paper's case 1 (``gains/paper_case1.h``)."""
    return gains_dir() / "paper_case1.h"


def default_design() -> Path:
    """The built-in design of the paper's case 1 (``gains/paper_case1.toml``)."""
    return gains_dir() / "paper_case1.toml"


# --------------------------------------------------------------------------------------
# cross build
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class BuildInfo:
    """A cross build of the float core and its benchmark image.

    Attributes
    ----------
    elf : Path
        The benchmark image (core + harness + newlib libm).
    build_dir : Path
    text_bytes, data_bytes, bss_bytes : int
        Of the core objects (``tsg_ctrl.o`` and any other ``csrc/*.c``; ``arm-none-eabi-size``):
        what firmware links.
    step_text_bytes : int
        Code of ``tsg_step`` alone.
    libm_text_bytes : int
        Code of the library functions ``tsg_step`` can reach (powf and its helpers),
        i.e. of reachable functions not defined in our objects.
    stack : StackReport
        Worst-case stack of ``tsg_step`` (its frame plus the deepest callee chain).
    step_frame_bytes : int
        Frame of ``tsg_step`` from gcc's ``-fstack-usage``.
    make_output : str
        What ``make`` printed (commands and the size/stack report).
    """

    elf: Path
    build_dir: Path
    text_bytes: int
    data_bytes: int
    bss_bytes: int
    step_text_bytes: int
    libm_text_bytes: int
    stack: StackReport
    step_frame_bytes: int
    make_output: str

    @property
    def stack_bytes(self) -> int:
        """Worst-case stack of one step, bytes."""
        return self.stack.total


def core_objects(build: Path, step: Path | None = None) -> list[Path]:
    """Objects of the firmware core in a build folder: one per ``csrc/*.c``, and the specialized step's."""
    objs = [build / (src.stem + ".o") for src in sorted(csrc_dir().glob("*.c"))]
    return objs + ([build / (step.stem + ".o")] if step is not None else [])


def _size_berkeley(size_exe: str, objs: list[Path]) -> tuple[int, int, int]:
    """text, data, bss summed over objects (``size -t``)."""
    p = subprocess.run([size_exe, "-t", *map(str, objs)], capture_output=True, text=True)
    if p.returncode != 0:
        raise TargetError(f"{size_exe} failed: {p.stderr.strip()}")
    fields = p.stdout.strip().splitlines()[-1].split()
    return int(fields[0]), int(fields[1]), int(fields[2])


def _defined_functions(nm_exe: str, objs: list[Path]) -> set[str]:
    p = subprocess.run([nm_exe, *map(str, objs)], capture_output=True, text=True)
    if p.returncode != 0:
        raise TargetError(f"{nm_exe} failed: {p.stderr.strip()}")
    return {f[-1] for f in (ln.split() for ln in p.stdout.splitlines()) if len(f) == 3 and f[1] in "Tt"}


def _symbol_sizes(elf: Path) -> dict[str, tuple[int, int]]:
    """name -> (address without the Thumb bit, size) of the function symbols."""
    from elftools.elf.elffile import ELFFile
    from elftools.elf.sections import SymbolTableSection

    out: dict[str, tuple[int, int]] = {}
    with open(elf, "rb") as f:
        tab = ELFFile(f).get_section_by_name(".symtab")
        if not isinstance(tab, SymbolTableSection):
            raise TargetError(f"{elf}: no symbol table")
        for s in tab.iter_symbols():
            if s["st_info"]["type"] in ("STT_FUNC", "STT_OBJECT", "STT_NOTYPE") and s.name:
                out[s.name] = (int(s["st_value"]) & ~1, int(s["st_size"]))
    return out


def default_build_dir(header: Path, opt: str, fast_pow: bool = True, step: Path | None = None) -> Path:
    """Cache folder of a cross build, keyed by the sources, the header and the options."""
    h = hashlib.sha256()
    csrc = csrc_dir()
    files = sorted(csrc.glob("*.[ch]")) + [csrc / n for n in (
        "Makefile", "host/tsg_host.c", "host/tsg_host.h", "host/tsg_target_bench.c", "host/tsg_target_bench.h",
        "host/tsg_target.ld", "host/tsg_target_pil.c", "host/tsg_target_pil.h")]
    for path in files:
        h.update(path.name.encode())
        h.update(path.read_bytes())
    h.update(header.read_bytes())
    h.update(opt.encode())
    h.update(b"fast_pow" if fast_pow else b"libm")
    if step is not None:
        h.update(b"step")
        h.update(step.read_bytes())
    return cache_dir() / f"target-cortex-m4f-{h.hexdigest()[:16]}"


def cross_build(header: str | Path | None = None, out_dir: str | Path | None = None,
                opt: str = "-O2", fast_pow: bool = True, step: str | Path | None = None) -> BuildInfo:
    """Cross-compile the float core and the benchmark image for the Cortex-M4F.

    Runs ``make -C csrc PLATFORM=cortex-m4f BUILD=out_dir HEADER=header``: every object
    with the strict warning set and ``-Werror``, so a warning fails the build.

    Without ``out_dir`` the build is an entry of the run-time cache
    (:func:`tsgyro_rt._cache.cached_entry`, folder :func:`default_build_dir`): built once
    under a lock by concurrent processes, in a private folder renamed into place when
    complete, verified before use and rebuilt when damaged.

    Parameters
    ----------
    header : str or Path, optional
        Gains header written by ``tsgyro-rt synth --header`` (default :func:`default_header`).
    out_dir : str or Path, optional
        Build folder, built incrementally by make (default: a cache entry keyed by the
        sources, the header and the options).
    opt : str
        Optimization flag.
    fast_pow : bool
        Build with ``-DTSG_FAST_POW`` (default: the float firmware configuration).
    step : str or Path, optional
        Design-specialized step file of the header's design (``tsgyro-rt synth --step``),
        built in place of the generic ``tsg_step`` (``make ... STEP=``).

    Returns
    -------
    BuildInfo

    Raises
    ------
    TargetError
        If the toolchain is missing or the build fails.
    """
    require_target_extra("the cross build")
    header = Path(header).resolve() if header is not None else default_header()
    if not header.is_file():
        raise TargetError(f"{header}: header file not found")
    step = Path(step).resolve() if step is not None else None
    if step is not None and not step.is_file():
        raise TargetError(f"{step}: step file not found")
    find_tool(CROSS + "gcc")
    size_exe = find_tool(CROSS + "size")
    make = find_tool("make")
    csrc = csrc_dir()

    def run_make(folder: Path) -> str:
        cmd = [make, "-C", str(csrc), "PLATFORM=cortex-m4f", f"BUILD={folder}", f"HEADER={header}", f"OPT={opt}",
               f"FAST_POW={1 if fast_pow else 0}", f"STEP={step if step is not None else ''}",
               f"PYTHON={sys.executable}"]
        p = subprocess.run(cmd, capture_output=True, text=True)
        output = p.stdout + p.stderr
        if p.returncode != 0:
            raise TargetError(f"cross build failed ({' '.join(cmd)}):\n{output.strip()}")
        return output

    if out_dir is not None:
        build = Path(out_dir).resolve()
        output = run_make(build)
    else:
        def make_into(folder: Path) -> None:
            (folder / MAKE_LOG).write_text(run_make(folder), encoding="utf-8")

        build = cached_entry(default_build_dir(header, opt, fast_pow, step), make_into)
        output = (build / MAKE_LOG).read_text(encoding="utf-8")
    elf = build / "tsg_bench.elf"
    objs = core_objects(build, step)
    text, data, bss = _size_berkeley(size_exe, objs)
    dis = disassemble(elf, CROSS + "objdump")
    su = read_su(build)
    stack = stack_usage(dis, "tsg_step", su)
    syms = _symbol_sizes(elf)
    ours = _defined_functions(find_tool(CROSS + "nm"), objs + [build / "tsg_host.o", build / "tsg_target_bench.o"])
    libm = sum(syms.get(n, (0, 0))[1] for n in reachable(dis, "tsg_step") if n not in ours)
    return BuildInfo(elf=elf, build_dir=build, text_bytes=text, data_bytes=data, bss_bytes=bss,
                     step_text_bytes=syms["tsg_step"][1], libm_text_bytes=libm, stack=stack,
                     step_frame_bytes=su["tsg_step"][0], make_output=output)


# --------------------------------------------------------------------------------------
# emulation
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class EmulationResult:
    """One emulated run of ``tsg_target_run`` over a trace.

    Attributes
    ----------
    instructions : ndarray, (n,) int64
        Instructions executed per ``tsg_step`` call: from its first instruction to its
        return inclusive, with everything it calls (powf ...); the caller's BL and
        argument set-up are not counted.
    base_cycles : ndarray, (n,) int64
        Cycles of those instructions under the model, without branch refills.
    taken : ndarray, (n,) int64
        Taken branches (writes of the PC that leave the fall-through path), the
        return included.
    cycles : ndarray, (n,) int64
        ``base_cycles + P * taken`` with the model's P.
    u, xhat, lhat : ndarray
        Outputs of each step as float32 (n x 4, n x 4, n x 2).
    status : ndarray, (n,) uint32
    run_status : int
        Return value of ``tsg_target_run`` (OR of the statuses).
    stack_measured : int
        Deepest stack use below ``tsg_step``'s entry SP over the run (painted stack).
    by_function : dict
        Instructions per step attributed to each function, averaged over the run.
    by_class : dict
        Instructions per step by cycle-model class (``"alu"``, ``"load"``, ``"fp_alu"``, ...).
    unknown : dict
        Executed mnemonics that the cycle model does not know, with their count.
    model : CycleModel
    mode : str
        ``"block"`` (a hook per translated block) or ``"code"`` (a hook per instruction).
    executed : dict
        Address -> how often the instruction there ran inside ``tsg_step`` over the run
        (the dynamic counts that :mod:`tsgyro_rt.cycle_check` charges).
    """

    instructions: np.ndarray
    base_cycles: np.ndarray
    taken: np.ndarray
    cycles: np.ndarray
    u: np.ndarray
    xhat: np.ndarray
    lhat: np.ndarray
    status: np.ndarray
    run_status: int
    stack_measured: int
    by_function: dict[str, float]
    by_class: dict[str, float]
    unknown: dict[str, int]
    model: CycleModel
    mode: str
    executed: dict[int, int] = field(default_factory=dict)

    def cycles_at(self, refill: int) -> np.ndarray:
        """Cycles per step with another refill penalty P."""
        return self.base_cycles + refill * self.taken


@dataclass(frozen=True)
class _Charge:
    """What a stretch of code costs: a basic block, or one instruction."""

    n: int                                 #: instructions
    base: int                              #: cycles before pipelining and refills
    first_ls: bool                         #: the first instruction is a single load/store
    last_ls: bool                          #: the last instruction is a single load/store
    funcs: tuple[tuple[str, int], ...]     #: instructions per function
    classes: tuple[tuple[str, int], ...]   #: instructions per cycle-model class
    unknown: tuple[str, ...]               #: mnemonics the cycle model does not know
    addrs: tuple[int, ...]                 #: addresses of its instructions


class _StepCounter:
    """Counts instructions and cycles of every tsg_step call (one per emulation run, not shared).

    Both hook modes go through :meth:`charge`: the block hook with a cached summary of a
    basic block, the code hook with the summary of one instruction.

    Parameters
    ----------
    model : CycleModel
    dis : Disassembly
    entry : int
        Address of tsg_step.
    lr_sp : tuple of int
        unicorn's register ids of LR and SP (read when tsg_step is entered).
    """

    def __init__(self, model: CycleModel, dis: Disassembly, entry: int, lr_sp: tuple[int, int] = (0, 0)) -> None:
        self.model, self.dis, self.entry, self.lr_sp = model, dis, entry, lr_sp
        self.it_covered = _it_covered(dis)
        self.in_step = False
        self.ret = 0
        self.n = self.base = self.taken = 0
        self.prev_end = -1
        self.prev_ls = False
        self.min_sp_entry = 1 << 32
        self.counts: list[tuple[int, int, int]] = []
        self.funcs: dict[str, int] = {}
        self.unknown: dict[str, int] = {}
        self.classes: dict[str, int] = {}
        self.runs: dict[int, int] = {}  #: executions of each charged stretch, by id() of its cached _Charge
        self._blocks: dict[tuple[int, int], _Charge] = {}
        self._insns: dict[tuple[int, bool], _Charge] = {}

    def block(self, start: int, size: int) -> _Charge:
        """The cost of the basic block at ``start`` (cached)."""
        info = self._blocks.get((start, size))
        if info is None:
            blk = self.dis.block(start, size)
            base, prev = 0, False
            per: dict[str, int] = {}
            cls: dict[str, int] = {}
            for ins in blk:
                base += self.model.cost(ins, prev)
                prev = self.model.is_ls_single(ins)
                per[ins.func] = per.get(ins.func, 0) + 1
                k = self.model.classify(ins)
                cls[k] = cls.get(k, 0) + 1
            unk = tuple(i.mnemonic for i in blk if self.model.classify(i) == "unknown")
            info = _Charge(len(blk), base, self.model.is_ls_single(blk[0]), prev, tuple(per.items()),
                           tuple(cls.items()), unk, tuple(i.addr for i in blk))
            self._blocks[(start, size)] = info
        return info

    def instruction(self, ins: Insn, after_ls: bool) -> _Charge:
        """The cost of one instruction, issued after a single load/store or not (cached)."""
        key = (ins.addr, after_ls)
        info = self._insns.get(key)
        if info is None:
            k = self.model.classify(ins)
            ls = self.model.is_ls_single(ins)
            info = _Charge(1, self.model.cost(ins, after_ls), ls, ls, ((ins.func, 1),), ((k, 1),),
                           (ins.mnemonic,) if k == "unknown" else (), (ins.addr,))
            self._insns[key] = info
        return info

    def charge(self, info: _Charge, cycles: int) -> None:
        """Add a stretch of code to the current step, at ``cycles`` base cycles (the one charge path)."""
        self.n += info.n
        self.base += cycles
        self.prev_ls = info.last_ls
        key = id(info)  # cached in _blocks/_insns, so the id stays valid; cheaper to hash than the addresses
        self.runs[key] = self.runs.get(key, 0) + 1
        for f, k in info.funcs:
            self.funcs[f] = self.funcs.get(f, 0) + k
        for mn in info.unknown:
            self.unknown[mn] = self.unknown.get(mn, 0) + 1
        for cl, cnt in info.classes:
            self.classes[cl] = self.classes.get(cl, 0) + cnt

    def begin(self, lr: int, sp: int) -> None:
        """tsg_step was entered (return address lr, stack pointer sp)."""
        self.in_step, self.ret = True, lr & ~1
        self.min_sp_entry = min(self.min_sp_entry, sp)
        self.n = self.base = self.taken = 0

    def end(self) -> None:
        """tsg_step returned: record its counts."""
        self.in_step = False
        self.counts.append((self.n, self.base, self.taken))

    def executed(self) -> dict[int, int]:
        """Executions per instruction address, from the executions of each charged stretch."""
        out: dict[int, int] = {}
        for info in (*self._blocks.values(), *self._insns.values()):
            k = self.runs.get(id(info), 0)
            for a in info.addrs:
                out[a] = out.get(a, 0) + k
        return {a: k for a, k in out.items() if k}

    def _enter(self, uc: Any) -> None:
        self.begin(uc.reg_read(self.lr_sp[0]), uc.reg_read(self.lr_sp[1]))

    def on_block(self, uc: Any, start: int, size: int, _: Any) -> None:
        """unicorn's block hook: charge a basic block of tsg_step (or of what it calls)."""
        if self.in_step:
            if start != self.prev_end:
                self.taken += 1
            if start == self.ret:
                self.end()
            else:
                info = self.block(start, size)
                # a block entered by fall-through may pipeline its first load/store with the last one
                self.charge(info, info.base - int(start == self.prev_end and self.prev_ls and info.first_ls))
        elif start == self.entry:
            info = self.block(start, size)
            self._enter(uc)
            self.charge(info, info.base)
        self.prev_end = start + size

    def on_code(self, uc: Any, pc: int, size: int, _: Any) -> None:
        """unicorn's instruction hook (the slow cross-check of :meth:`on_block`)."""
        if self.in_step:
            if pc != self.prev_end:
                # unicorn reports no hook for an IT-block instruction that fails its condition;
                # the core still issues it: charge it as executed, as block mode does
                a = self.prev_end
                while a < pc and a in self.it_covered:
                    skipped = self.dis.insns[a]
                    info = self.instruction(skipped, self.prev_ls)
                    self.charge(info, info.base)
                    a += skipped.size
                if a != pc:
                    self.taken += 1
            if pc == self.ret:
                self.end()
                self.prev_end = pc + size
                return
        elif pc == self.entry:
            self._enter(uc)
            self.prev_end, self.prev_ls = -1, False
        else:
            self.prev_end = pc + size
            return
        ins = self.dis.insns.get(pc)
        if ins is None:
            raise TargetError(f"executed 0x{pc:08x}, which is not in the disassembly")
        info = self.instruction(ins, self.prev_ls and pc == self.prev_end)
        self.charge(info, info.base)
        self.prev_end = pc + size


def _map_job(uc: Any, Yf: np.ndarray, Rf: np.ndarray, Vf: np.ndarray, x0: np.ndarray) -> dict[str, int]:
    """Map the trace and output buffers after TRACE_BASE, write the inputs and the job; their addresses."""
    n = Yf.shape[0]
    layout = [("y", Yf.nbytes), ("r", Rf.nbytes), ("v", Vf.nbytes), ("u", 16 * n), ("xhat", 16 * n),
              ("lhat", 8 * n), ("status", 4 * n), ("job", struct.calcsize(JOB_FORMAT))]
    addr: dict[str, int] = {}
    a = TRACE_BASE
    for name, size in layout:
        addr[name] = a
        a += (size + 15) & ~15
    uc.mem_map(TRACE_BASE, (a - TRACE_BASE + 0xFFF) & ~0xFFF)
    uc.mem_write(addr["y"], Yf.tobytes())
    uc.mem_write(addr["r"], Rf.tobytes())
    uc.mem_write(addr["v"], Vf.tobytes())
    uc.mem_write(addr["job"], struct.pack(JOB_FORMAT, n, addr["y"], addr["r"], addr["v"], addr["u"],
                                          addr["xhat"], addr["lhat"], addr["status"], *x0.tolist()))
    return addr


def _read_outputs(uc: Any, addr: dict[str, int], n: int) -> dict[str, np.ndarray]:
    """u (n, 4), xhat (n, 4), lhat (n, 2) and status (n,) as the image wrote them."""
    out = {k: np.frombuffer(bytes(uc.mem_read(addr[k], 4 * m * n)), dtype="<f4").copy().reshape(n, m)
           for k, m in (("u", 4), ("xhat", 4), ("lhat", 2))}
    out["status"] = np.frombuffer(bytes(uc.mem_read(addr["status"], 4 * n)), dtype="<u4").copy()
    return out


def _load_image(uc: Any, elf: Path, need: tuple[str, ...] = ("tsg_target_run", "tsg_step", "__stack_top", "__bss_end"),
                what: str = "the tsgyro-rt benchmark image") -> dict[str, int]:
    """Load an image's segments into the emulator's flash and RAM; its symbols (``need`` must be there)."""
    from elftools.elf.elffile import ELFFile
    from elftools.elf.sections import SymbolTableSection

    with open(elf, "rb") as f:
        ef = ELFFile(f)
        if ef["e_machine"] != "EM_ARM":
            raise TargetError(f"{elf}: not an ARM image ({ef['e_machine']})")
        for seg in ef.iter_segments():
            if seg["p_type"] != "PT_LOAD" or seg["p_memsz"] == 0:
                continue
            vaddr = int(seg["p_vaddr"])
            in_flash = FLASH_BASE <= vaddr < FLASH_BASE + FLASH_SIZE
            in_ram = RAM_BASE <= vaddr < RAM_BASE + RAM_SIZE
            if not (in_flash or in_ram):
                raise TargetError(f"{elf}: segment at 0x{vaddr:08x} outside flash and RAM of the emulated part")
            uc.mem_write(vaddr, seg.data())  # .data at its run address (no startup copy)
        tab = ef.get_section_by_name(".symtab")
        if not isinstance(tab, SymbolTableSection):
            raise TargetError(f"{elf}: no symbol table")
        syms = {s.name: int(s["st_value"]) for s in tab.iter_symbols() if s.name}
    for name in need:
        if name not in syms:
            raise TargetError(f"{elf}: symbol {name} missing; is it {what}?")
    return syms


def _enable_fpu(uc: Any) -> None:
    """CPACR full access to CP10/CP11 and FPEXC.EN, as a reset handler would do."""
    from unicorn import arm_const as A

    uc.reg_write(A.UC_ARM_REG_C1_C0_2, uc.reg_read(A.UC_ARM_REG_C1_C0_2) | (0xF << 20))
    uc.reg_write(A.UC_ARM_REG_FPEXC, 0x4000_0000)


def emulate(elf: str | Path, Y: np.ndarray, R: np.ndarray, V: np.ndarray, xhat0: np.ndarray | None = None,
            model: CycleModel | None = None, mode: str = "block", dis: Disassembly | None = None,
            max_instructions_per_step: int = 200_000) -> EmulationResult:
    """Run the benchmark image on an emulated Cortex-M4F over a trace.

    Parameters
    ----------
    elf : str or Path
        ``tsg_bench.elf`` of :func:`cross_build`.
    Y : array_like, (n, 2)
    R, V : array_like, (n, 4)
        Step inputs; rounded to float32 (what the target reads).
    xhat0 : array_like, (4,), optional
        Initial estimate (default 0).
    model : CycleModel, optional
    mode : {"block", "code"}
        Count with a hook per translated block (fast; instruction counts from the
        disassembly) or per instruction (slow; a cross-check of the former).
    dis : Disassembly, optional
        Disassembly of ``elf`` (computed if not given).
    max_instructions_per_step : int
        The emulation is stopped (an error) past n times this many instructions.

    Returns
    -------
    EmulationResult

    Raises
    ------
    TargetError
        Missing unicorn/pyelftools, a fault in the emulated code, or a run that does
        not return.
    """
    require_target_extra("the emulator")
    from unicorn import UC_ARCH_ARM, UC_HOOK_BLOCK, UC_HOOK_CODE, UC_MODE_MCLASS, UC_MODE_THUMB, Uc, UcError
    from unicorn import arm_const as A

    if mode not in ("block", "code"):
        raise TargetError(f"mode must be 'block' or 'code', got {mode!r}")
    elf = Path(elf)
    model = model or CycleModel()
    dis = dis or disassemble(elf, CROSS + "objdump")
    Yf = np.ascontiguousarray(Y, dtype="<f4")
    Rf = np.ascontiguousarray(R, dtype="<f4")
    Vf = np.ascontiguousarray(V, dtype="<f4")
    n = Yf.shape[0] if Yf.ndim == 2 else -1
    if Yf.shape != (n, 2) or Rf.shape != (n, 4) or Vf.shape != (n, 4) or n < 1:
        raise TargetError(f"emulate() wants Y (n, 2), R (n, 4), V (n, 4), n >= 1; got {Yf.shape}, {Rf.shape}, "
                          f"{Vf.shape}")
    x0 = np.zeros(4, dtype="<f4") if xhat0 is None else np.asarray(xhat0, dtype="<f4").reshape(4)

    uc = Uc(UC_ARCH_ARM, UC_MODE_THUMB | UC_MODE_MCLASS)
    uc.ctl_set_cpu_model(A.UC_CPU_ARM_CORTEX_M4)
    uc.mem_map(FLASH_BASE, FLASH_SIZE)
    uc.mem_map(RAM_BASE, RAM_SIZE)
    addr = _map_job(uc, Yf, Rf, Vf, x0)
    syms = _load_image(uc, elf)
    stack_top, stack_low = syms["__stack_top"], syms["__bss_end"]
    uc.mem_write(stack_low, bytes([STACK_PAINT]) * (stack_top - stack_low))
    _enable_fpu(uc)

    c = _StepCounter(model, dis, entry=syms["tsg_step"] & ~1, lr_sp=(A.UC_ARM_REG_LR, A.UC_ARM_REG_SP))

    if mode == "block":
        uc.hook_add(UC_HOOK_BLOCK, c.on_block)
    else:
        uc.hook_add(UC_HOOK_CODE, c.on_code)
    uc.reg_write(A.UC_ARM_REG_SP, stack_top)
    uc.reg_write(A.UC_ARM_REG_LR, RETURN_ADDR | 1)
    uc.reg_write(A.UC_ARM_REG_R0, addr["job"])
    limit = n * max_instructions_per_step + 100_000
    try:
        uc.emu_start(syms["tsg_target_run"] | 1, RETURN_ADDR, count=limit)
    except UcError as exc:
        pc = uc.reg_read(A.UC_ARM_REG_PC)
        raise TargetError(f"emulated code faulted at pc 0x{pc:08x}: {exc}") from None
    pc = uc.reg_read(A.UC_ARM_REG_PC)
    if pc != RETURN_ADDR:
        raise TargetError(f"emulation stopped at 0x{pc:08x} without returning (limit {limit} instructions)")
    if len(c.counts) != n:
        raise TargetError(f"counted {len(c.counts)} tsg_step calls, expected {n}")
    stack = bytes(uc.mem_read(stack_low, stack_top - stack_low))
    lowest = next((i for i, b in enumerate(stack) if b != STACK_PAINT), len(stack)) + stack_low
    arr = np.array(c.counts, dtype=np.int64)
    out = _read_outputs(uc, addr, n)
    return EmulationResult(
        instructions=arr[:, 0], base_cycles=arr[:, 1], taken=arr[:, 2],
        cycles=arr[:, 1] + model.refill * arr[:, 2],
        u=out["u"], xhat=out["xhat"], lhat=out["lhat"],
        status=out["status"], run_status=int(uc.reg_read(A.UC_ARM_REG_R0)),
        stack_measured=int(c.min_sp_entry - lowest),
        by_function={f: k / n for f, k in sorted(c.funcs.items(), key=lambda t: -t[1])},
        by_class={f: k / n for f, k in sorted(c.classes.items(), key=lambda t: -t[1])},
        unknown=dict(c.unknown), model=model, mode=mode, executed=c.executed())



def _it_covered(dis: Disassembly) -> set[int]:
    """Addresses of the instructions inside IT blocks (up to 4 after each IT)."""
    out: set[int] = set()
    for ins in dis.insns.values():
        if ins.base == "it":
            a = ins.addr + ins.size
            for _ in range(len(ins.mnemonic.split(".")[0]) - 1):
                nxt = dis.insns.get(a)
                if nxt is None:
                    break
                out.add(a)
                a += nxt.size
    return out


# --------------------------------------------------------------------------------------
# host comparison
# --------------------------------------------------------------------------------------

def ulp_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance in float32 units in the last place (0 for equal values, +0 and -0 equal).

    Parameters
    ----------
    a, b : array_like
        Rounded to float32 first.
    """
    ia = np.asarray(a, dtype=np.float32).view(np.int32).astype(np.int64)
    ib = np.asarray(b, dtype=np.float32).view(np.int32).astype(np.int64)
    ia = np.where(ia < 0, -(ia & 0x7FFFFFFF), ia)
    ib = np.where(ib < 0, -(ib & 0x7FFFFFFF), ib)
    return np.abs(ia - ib)


@dataclass(frozen=True)
class HostComparison:
    """Emulated target against the host float build, same float32 inputs.

    Attributes
    ----------
    steps : int
    identical_steps : int
        Steps whose u, xhat, lhat and status agree to the bit.
    max_ulp : dict
        Largest float32 ulp distance per signal (``"u"``, ``"xhat"``, ``"lhat"``).
    max_abs : dict
        Largest absolute difference per signal.
    status_mismatches : int
    tolerance_ulp : int
        What :meth:`ok` accepts (0: bit identity).
    """

    steps: int
    identical_steps: int
    max_ulp: dict[str, int]
    max_abs: dict[str, float]
    status_mismatches: int
    tolerance_ulp: int

    def ok(self) -> bool:
        """Statuses equal and every signal within the ulp tolerance."""
        return self.status_mismatches == 0 and max(self.max_ulp.values()) <= self.tolerance_ulp

    def text(self) -> str:
        """One-line summary."""
        ulp = ", ".join(f"{k} {v}" for k, v in self.max_ulp.items())
        return (f"emulated vs host float: {self.identical_steps}/{self.steps} steps bit-identical, max ulp "
                f"{ulp}, status mismatches {self.status_mismatches} (tolerance {self.tolerance_ulp} ulp)")


#: Default tolerance of the emulated-vs-host comparison, float32 ulps. newlib's powf
#: (fdlibm, on the target) and glibc's powf (host) differ by ~1 ulp on some arguments,
#: which reaches u with a factor of up to ~2 through the sum; the difference does not
#: grow along the trace (measured on paper_case1: 2 ulp in u, 1 in xhat, 0 in lhat).
#: Bit identity (tolerance 0) needs the same pow on both sides.
DEFAULT_TOLERANCE_ULP = 4


def compare_host(emu: EmulationResult, header: str | Path, Y: np.ndarray, R: np.ndarray, V: np.ndarray,
                 xhat0: np.ndarray | None = None, tolerance_ulp: int = DEFAULT_TOLERANCE_ULP,
                 fast_pow: bool = True) -> HostComparison:
    """Run the host float build (compiled with the same header) on the same float32 inputs and compare.

    Parameters
    ----------
    emu : EmulationResult
    header : str or Path
        The gains header the target image was built with.
    Y, R, V, xhat0
        The inputs given to :func:`emulate`.
    tolerance_ulp : int
        Accepted ulp distance (0 to demand bit identity).
    fast_pow : bool
        Whether the target image was built with ``-DTSG_FAST_POW`` (the host build matches it).

    Returns
    -------
    HostComparison
    """
    from .controller import Controller

    ctl = Controller.from_header(header, "float", fast_pow=fast_pow)
    x0 = np.zeros(4, dtype=np.float32) if xhat0 is None else np.asarray(xhat0, dtype=np.float32)
    ctl.reset(x0.astype(float))
    run = ctl.run(np.asarray(Y, dtype=np.float32), np.asarray(R, dtype=np.float32),
                  np.asarray(V, dtype=np.float32))
    host = {"u": run.u, "xhat": run.xhat, "lhat": run.lhat}
    target = {"u": emu.u[:, :ctl.nu], "xhat": emu.xhat, "lhat": emu.lhat}  # a force step writes 2 of the 4 u
    same = np.ones(len(run.status), dtype=bool) & (run.status == emu.status)
    max_ulp: dict[str, int] = {}
    max_abs: dict[str, float] = {}
    for k in host:
        h32 = host[k].astype(np.float32)
        d = ulp_distance(target[k], h32)
        max_ulp[k] = int(d.max())
        max_abs[k] = float(np.max(np.abs(target[k].astype(float) - h32.astype(float))))
        same &= np.all(d == 0, axis=1)
    return HostComparison(len(run.status), int(same.sum()), max_ulp, max_abs,
                          int(np.sum(run.status != emu.status)), tolerance_ulp)


# --------------------------------------------------------------------------------------
# trace and report
# --------------------------------------------------------------------------------------

def header_timing(header: str | Path) -> tuple[float, float]:
    """Sample period h and time_scale of a gains header (:func:`tsgyro_rt.export.read_header`), both required."""
    from .errors import TsgError
    from .export import read_header

    try:
        info = read_header(header)
    except TsgError as exc:
        raise TargetError(str(exc)) from None
    h, ts = info.h, info.time_scale
    if h is None or ts is None:
        raise TargetError(f"{header}: no SAMPLE_PERIOD/TIME_SCALE macros; is it a tsgyro-rt gains header?")
    return h, ts


def header_trace(steps: int, header: str | Path | None = None, design: str | Path | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The case-1 trace of :func:`tsgyro_rt.bench.case1_trace` for the constants of a gains header.

    Parameters
    ----------
    steps : int
    header : str or Path, optional
        Gains header (the controller constants; default :func:`default_header`).
    design : str or Path, optional
        Design file (the plant coefficients; default :func:`default_design`).

    Returns
    -------
    Y, R, V, xhat0 : ndarray
        (steps, 2), (steps, 4), (steps, 4), (4,), float64.
    """
    from .bench import case1_trace
    from .controller import Controller
    from .design import load_design

    params = Controller.from_header(header if header is not None else default_header(), "double").params
    t = case1_trace(params, load_design(design if design is not None else default_design()), steps)
    return t.Y, t.R, t.V, t.xhat0


def summarize(build: BuildInfo, emu: EmulationResult, cmp: HostComparison | None, mhz: float,
              loop_hz: float, h: float, time_scale: float) -> dict[str, Any]:
    """The JSON-ready figures of a build and an emulated run (see :func:`report`)."""
    ins, cyc = emu.instructions, emu.cycles
    budget = mhz * 1e6 / loop_hz
    out: dict[str, Any] = {
        "target": "cortex-m4f",
        "mhz": mhz, "loop_hz": loop_hz, "h": h, "time_scale": time_scale,
        "steps": int(len(ins)),
        "instructions_min": int(ins.min()), "instructions_median": float(np.median(ins)),
        "instructions_max": int(ins.max()),
        "cycles_min": int(cyc.min()), "cycles_median": float(np.median(cyc)), "cycles_max": int(cyc.max()),
        "cycles_max_p1": int(emu.cycles_at(1).max()), "cycles_max_p3": int(emu.cycles_at(3).max()),
        "taken_branches_median": float(np.median(emu.taken)),
        "budget_cycles": budget,
        "utilization_max": float(cyc.max() / budget),
        "fits_budget": bool(cyc.max() <= budget),
        "fits_2x_headroom": bool(cyc.max() <= budget / 2),
        "text_bytes": build.text_bytes, "data_bytes": build.data_bytes, "bss_bytes": build.bss_bytes,
        "step_text_bytes": build.step_text_bytes, "libm_text_bytes": build.libm_text_bytes,
        "stack_bytes": build.stack_bytes, "stack_frame_bytes": build.step_frame_bytes,
        "stack_path": [[f, b, s] for f, b, s in build.stack.path],
        "stack_bytes_measured": emu.stack_measured,
        "instructions_by_function": {f: round(k, 2) for f, k in emu.by_function.items()},
        "instructions_by_class": {f: round(k, 2) for f, k in emu.by_class.items()},
        "unknown_mnemonics": emu.unknown,
        "cycle_model": emu.model.describe(),
        "count_mode": emu.mode,
        "elf": str(build.elf),
    }
    if cmp is not None:
        out["host_comparison"] = {"identical_steps": cmp.identical_steps, "steps": cmp.steps,
                                  "max_ulp": cmp.max_ulp, "max_abs": cmp.max_abs,
                                  "status_mismatches": cmp.status_mismatches,
                                  "tolerance_ulp": cmp.tolerance_ulp, "ok": cmp.ok()}
    return out


def report(mhz: float = 168.0, loop_hz: float | None = None, steps: int = 1000,
           header: str | Path | None = None, design: str | Path | None = None,
           model: CycleModel | None = None, out_dir: str | Path | None = None,
           tolerance_ulp: int | None = None, fast_pow: bool = True,
           step: str | Path | None = None) -> dict[str, Any]:
    """Cross build, emulate ``steps`` steps of the case-1 closed loop and compare with the host.

    Parameters
    ----------
    mhz : float
        Core clock, MHz.
    loop_hz : float, optional
        Control loop rate; default ``1 / (h * time_scale)`` from the header (100 kHz
        for the paper's h = 1e-5 at 1 s per model unit).
    steps : int
        Trace length (>= 1000 for a representative figure, at most :data:`MAX_EMULATED_STEPS`).
    header, design : str or Path, optional
        Gains header (what the target runs) and design file (plant of the trace);
        default the built-in ones of the paper's case 1.
    model : CycleModel, optional
    out_dir : str or Path, optional
        Build folder (default: cached).
    tolerance_ulp : int, optional
        Of the host comparison (reported in ``host_comparison.ok``; not raised); default
        0 with ``fast_pow`` (the same C on both sides: bit identity), else 4 ulp.
    fast_pow : bool
        Build the target image with ``-DTSG_FAST_POW`` (default, the float firmware
        configuration), or with libm's exp2f/log2f.
    step : str or Path, optional
        Run the design-specialized step of this file (of the header's design) on the
        target; the host side of the comparison stays the generic step.

    Returns
    -------
    dict
        ``instructions_{min,median,max}``, ``cycles_{min,median,max}`` (and the max at
        P = 1 and 3), ``budget_cycles``, ``utilization_max``, ``fits_budget``,
        ``fits_2x_headroom``, ``text_bytes``/``data_bytes``/``bss_bytes`` (core object),
        ``step_text_bytes``, ``libm_text_bytes``, ``stack_bytes`` (static worst case),
        ``stack_bytes_measured``, ``host_comparison``, the cycle model, ...

    Raises
    ------
    TargetError
    """
    if mhz <= 0 or (loop_hz is not None and loop_hz <= 0) or steps < 1:
        raise TargetError(f"need mhz > 0, loop_hz > 0 and steps >= 1; got {mhz}, {loop_hz}, {steps}")
    if steps > MAX_EMULATED_STEPS:
        raise TargetError(f"--steps {steps:,}: bench --target emulates at most {MAX_EMULATED_STEPS:,} steps (it keeps "
                          "every step's trace and counts, about 200 bytes a step, and computes the trace in Python); "
                          "sil --target cortex-m4f runs long closed loops on the target in bounded memory")
    require_target_extra("bench --target")
    header = Path(header) if header is not None else default_header()
    if not header.is_file():
        raise TargetError(f"{header}: header file not found")
    h, ts = header_timing(header)
    rate = loop_hz if loop_hz is not None else 1.0 / (h * ts)
    build = cross_build(header, out_dir, fast_pow=fast_pow, step=step)
    Y, R, V, x0 = header_trace(steps, header, design)
    dis = disassemble(build.elf, CROSS + "objdump")
    emu = emulate(build.elf, Y, R, V, x0, model=model, dis=dis)
    tol = tolerance_ulp if tolerance_ulp is not None else (0 if fast_pow else DEFAULT_TOLERANCE_ULP)
    cmp = compare_host(emu, header, Y, R, V, x0, tolerance_ulp=tol, fast_pow=fast_pow)
    out = summarize(build, emu, cmp, mhz, rate, h, ts)
    out["fast_pow"] = fast_pow
    out["step"] = Path(step).name if step is not None else None
    out["independent_check"] = _independent(emu, dis, steps)
    return out


def _independent(emu: EmulationResult, dis: Disassembly, steps: int) -> dict[str, Any] | None:
    """The cortex-cycle-budget table over the executed instructions (:mod:`tsgyro_rt.cycle_check`; None
    without the package)."""
    from .cycle_check import cross_check

    try:
        return cross_check(emu.executed, dis, steps, float(np.mean(emu.base_cycles)), float(np.mean(emu.taken)),
                           emu.model)
    except ImportError:  # pragma: no cover - cortex-cycle-budget not installed
        return None


def format_report(rep: dict[str, Any]) -> str:
    """Printable form of :func:`report`'s figures."""
    c = rep["host_comparison"] if "host_comparison" in rep else None
    lines = [
        f"Cortex-M4F (emulated, unicorn), float core "
        f"({'-DTSG_FAST_POW' if rep.get('fast_pow') else 'libm exp2f/log2f'}, "
        f"{'specialized step ' + rep['step'] if rep.get('step') else 'generic step'}), {rep['steps']} steps of "
        "the case-1 closed loop",
        f"  code:   core text {rep['text_bytes']} data {rep['data_bytes']} bss {rep['bss_bytes']} bytes; "
        f"tsg_step {rep['step_text_bytes']} bytes; libm callees {rep['libm_text_bytes']} bytes",
        f"  stack:  worst case {rep['stack_bytes']} bytes (" +
        " + ".join(f"{f} {b}" for f, b, _ in rep["stack_path"]) +
        f"); measured {rep['stack_bytes_measured']}",
        f"  instructions per step: min {rep['instructions_min']} median {rep['instructions_median']:.0f} "
        f"max {rep['instructions_max']}",
        f"  cycles per step (P = {rep['cycle_model']['refill_P']}): min {rep['cycles_min']} median "
        f"{rep['cycles_median']:.0f} max {rep['cycles_max']} (max {rep['cycles_max_p1']} .. "
        f"{rep['cycles_max_p3']} for P = 1 .. 3)",
        f"  budget: {rep['budget_cycles']:.0f} cycles at {rep['mhz']:g} MHz and {rep['loop_hz']:g} Hz "
        f"(h = {rep['h']:g} model time x {rep['time_scale']:g} s per unit): worst case "
        f"{100 * rep['utilization_max']:.0f} % -> " +
        ("fits with 2x headroom" if rep["fits_2x_headroom"] else
         "fits, but without 2x headroom" if rep["fits_budget"] else "DOES NOT FIT"),
        "  top functions (instructions per step): " +
        ", ".join(f"{f} {k:.0f}" for f, k in list(rep["instructions_by_function"].items())[:4]),
    ]
    ind = rep.get("independent_check")
    if ind:
        lines.append(f"  independent check: {ind['table']} over the executed instructions: "
                     f"{ind['table_min']:.0f} .. {ind['table_max']:.0f} cycles per step; this model "
                     f"{ind['model_p1']:.0f} .. {ind['model_p3']:.0f} (P = 1 .. 3)")
        lines.append(f"    same charge but for {ind['multiple']['model'] + ind['doubles']['model'] + ind['branches']['model']:.0f}"
                     " model cycles: LDM/STM/PUSH/POP, VPUSH/VPOP (TRM 1+N, table 1..2), LDRD/STRD (TRM 3, table 2),"
                     f" branches (TRM 1, +P if taken; table 1..4 each); load pipelining saves {ind['pipelined']:.0f}"
                     + ("" if ind["same_elsewhere"] else "; OTHER DIFFERENCES: see the JSON"))
    if rep["unknown_mnemonics"]:
        lines.append(f"  mnemonics unknown to the cycle model (charged 1): {rep['unknown_mnemonics']}")
    if c is not None:
        lines.append(f"  vs host float build (generic step): {c['identical_steps']}/{c['steps']} steps bit-identical, max ulp "
                     + ", ".join(f"{k} {v}" for k, v in c["max_ulp"].items())
                     + f" (tolerance {c['tolerance_ulp']}): " + ("ok" if c["ok"] else "MISMATCH"))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m tsgyro_rt.target [--mhz F] [--loop-hz F] [--steps N] [--header H] [--json FILE]``."""
    ap = argparse.ArgumentParser(prog="python -m tsgyro_rt.target",
                                 description="Cross build, emulated Cortex-M4F timing and size of the float step.")
    ap.add_argument("--mhz", type=float, default=168.0, help="core clock, MHz (default 168)")
    ap.add_argument("--loop-hz", type=float, default=None, help="loop rate (default 1/(h*time_scale) of the header)")
    ap.add_argument("--steps", type=int, default=1000, help="steps of the case-1 trace (default 1000)")
    ap.add_argument("--header", default=None, help="gains header (default: the built-in gains/paper_case1.h)")
    ap.add_argument("--design", default=None,
                    help="design file of the trace's plant (default: the built-in gains/paper_case1.toml)")
    ap.add_argument("--refill", type=int, default=2, choices=(1, 2, 3),
                    help="pipeline refill P of a taken branch (1..3, default 2)")
    ap.add_argument("--json", default=None, help="write the figures as JSON to this file")
    ap.add_argument("--libm-pow", action="store_true", help="build without -DTSG_FAST_POW (libm exp2f/log2f)")
    ap.add_argument("--step", default=None, metavar="STEP.c",
                    help="design-specialized step of the header's design (tsgyro-rt synth --step)")
    args = ap.parse_args(argv)
    try:
        rep = report(args.mhz, args.loop_hz, args.steps, args.header, args.design, CycleModel(refill=args.refill),
                     fast_pow=not args.libm_pow, step=args.step)
    except TsgError as exc:
        print(f"tsgyro_rt.target: error: {exc}", file=sys.stderr)
        return 2
    print(format_report(rep))
    if args.json:
        Path(args.json).write_text(json.dumps(rep, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
