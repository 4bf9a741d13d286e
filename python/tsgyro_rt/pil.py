"""Processor-in-the-loop: the SIL loop with its controller executed on the emulated Cortex-M4F.

The plant stays on the host, in double, in the C SIL loop (``csrc/host/tsg_sil.c``);
every control period the loop's controller hook (``tsg_sil_config_t.step``) runs one
call of the PIL image's entry ``tsg_target_pil_step`` (``csrc/host/tsg_target_pil.c``:
read y, r, v from a mailbox, step, write u, xhat, lhat, status) on unicorn's Cortex-M4
with the FPU on. The image is built from the same core objects and flags as
``bench --target`` (:func:`tsgyro_rt.target.cross_build`: float, ``-DTSG_FAST_POW``,
optionally the design-specialized step), so its u equals, bit for bit, the host float
SIL with ``fast_pow = true``.

Per step the instructions and cycles of the ``tsg_step`` call come from the cycle model
of :mod:`tsgyro_rt.target` (:class:`~tsgyro_rt.cm4.CycleModel`), counted by a native
unicorn block hook (``csrc/host/tsg_pil_host.c``, compiled with cffi and registered
through unicorn's C API): no Python runs per period, except once for each new translated
block, whose charge is computed by the same Python code as the bench's
(``target._StepCounter.block``). The figures are therefore those of :func:`target.emulate`
on the same steps (tests/test_pil.py checks it).

A step that faults in the emulator, runs past the cycle cap, or does not return stops
the run with a :class:`~tsgyro_rt.cm4.TargetError` naming the step.
"""

from __future__ import annotations

import ctypes
import dataclasses
import hashlib
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import IO, Any

import numpy as np

from ._cache import cache_dir, cached_entry
from .cm4 import CycleModel, Disassembly, StepFigures, StepHistogram, TargetError, disassemble, require_target_extra
from .controller import held_by
from .errors import TsgError
from .resources import csrc_dir
from .sil import CHUNK, ProgressFn, SilRun, SilSetup, default_trace_every, execute
from .target import (CROSS, FLASH_BASE, FLASH_SIZE, RAM_BASE, RAM_SIZE, RETURN_ADDR, STACK_PAINT, TRACE_BASE,
                     BuildInfo, _enable_fpu, _load_image, _StepCounter, cross_build)

__all__ = ["TARGETS", "DEFAULT_MHZ", "DEFAULT_CYCLE_CAP", "DEFAULT_BLOCK_CAP", "PilImage", "NativeCounter",
           "PilSession", "PilResult", "pil_scenario", "build_image", "host_module", "run", "TCG_BUFFER_BYTES"]

#: Targets of ``tsgyro-rt sil --target``.
TARGETS = ("cortex-m4f",)
DEFAULT_MHZ = 168.0
#: A step past this many cycles stops the run (a runaway step; the budget is checked separately).
DEFAULT_CYCLE_CAP = 1_000_000
#: A call of the PIL entry past this many translated blocks stops the run (runaway code outside tsg_step).
DEFAULT_BLOCK_CAP = 1_000_000
#: Where the mailbox (tsg_target_pil_t) lives in the emulated memory, and its mapped size.
MAILBOX = TRACE_BASE
MAILBOX_MAP = 0x1_0000
#: Offsets in the mailbox (csrc/host/tsg_target_pil.h; checked there at compile time).
OFF_XHAT = 56
#: unicorn's translated-code buffer of a session (its default is 1 GiB). Every ``uc_emu_start`` translates the
#: block at the return address again (unicorn invalidates it on exit), about 300 bytes of new host code: with
#: the default buffer the resident memory grew by that much per step until 1 GiB was touched.
TCG_BUFFER_BYTES = 16 << 20
#: Slots of the native block table (a power of two) and blocks it holds at most.
TABLE_SLOTS = 1 << 14
MAX_BLOCKS = 1 << 12

_FAIL_TEXT = {
    1: "faulted in the emulator",
    2: "ran past the cycle cap",
    3: "ran past the block cap (runaway code)",
    4: "stopped without returning",
    5: "returned without a complete tsg_step call",
    6: "executed code the cycle model cannot charge",
    7: "is past the per-step rows not yet read (more steps in a chunk than the session holds)",
}

_CDEF = """
typedef float tsg_real_t;
typedef ... tsg_instance_t;
typedef int (*tsg_uc_emu_start_fn)(void *uc, uint64_t begin, uint64_t until, uint64_t timeout, size_t count);
typedef int (*tsg_uc_emu_stop_fn)(void *uc);
typedef int (*tsg_uc_mem_write_fn)(void *uc, uint64_t address, const void *bytes, uint64_t size);
typedef int (*tsg_uc_mem_read_fn)(void *uc, uint64_t address, void *bytes, uint64_t size);
typedef int (*tsg_uc_reg_write_fn)(void *uc, int regid, const void *value);
typedef int (*tsg_uc_reg_read_fn)(void *uc, int regid, void *value);
typedef struct {
    tsg_uc_emu_start_fn emu_start;
    tsg_uc_emu_stop_fn emu_stop;
    tsg_uc_mem_write_fn mem_write;
    tsg_uc_mem_read_fn mem_read;
    tsg_uc_reg_write_fn reg_write;
    tsg_uc_reg_read_fn reg_read;
    int reg_r0;
    int reg_sp;
    int reg_lr;
    int reg_pc;
} tsg_pil_uc_api_t;
typedef int32_t (*tsg_pil_miss_fn)(void *user, uint32_t start, uint32_t size);
typedef struct {
    void *uc;
    tsg_pil_uc_api_t api;
    uint32_t entry;
    uint32_t step_addr;
    uint32_t return_addr;
    uint32_t stack_top;
    uint32_t mailbox;
    uint32_t refill;
    uint64_t cycle_cap;
    uint64_t block_cap;
    tsg_pil_miss_fn miss;
    void *miss_user;
    uint64_t *keys;
    int32_t *slot_id;
    uint32_t table_size;
    uint32_t max_blocks;
    uint32_t n_blocks;
    uint32_t *blk_n;
    uint32_t *blk_base;
    uint8_t *blk_first_ls;
    uint8_t *blk_last_ls;
    uint64_t *blk_runs;
    uint32_t *instructions;
    uint32_t *base_cycles;
    uint32_t *taken;
    uint64_t capacity;
    uint64_t k;
    uint64_t k0;
    uint32_t min_sp;
    uint32_t in_step;
    uint32_t ret;
    uint32_t prev_end;
    uint32_t prev_ls;
    uint32_t step_done;
    uint64_t n;
    uint64_t base;
    uint64_t n_taken;
    uint64_t blocks;
    int fail;
    uint64_t fail_step;
    int fail_err;
    uint32_t fail_pc;
} tsg_pil_ctx_t;
void tsg_pil_block_hook(void *uc, uint64_t address, uint32_t size, void *user_data);
uint32_t tsg_pil_step(void *ctx, tsg_instance_t *inst, const tsg_real_t y[2], const tsg_real_t r[4],
                      const tsg_real_t v[4], tsg_real_t u[4]);
"""

_HOST_SOURCES = ("host/tsg_pil_host.c", "host/tsg_pil_host.h", "tsg_ctrl.h")


def host_module() -> ModuleType:
    """The cffi module of ``csrc/host/tsg_pil_host.c`` (built once into the run-time cache, keyed by content).

    Returns
    -------
    module
        With ``ffi`` and ``lib`` (``tsg_pil_step``, ``tsg_pil_block_hook``).

    Raises
    ------
    TargetError
        If the compilation fails.
    """
    from cffi import FFI

    from ._build import compile_ffi, load_cached_module

    csrc = csrc_dir()
    h = hashlib.sha256(_CDEF.encode())
    for name in _HOST_SOURCES:
        h.update((csrc / name).read_bytes())
    h.update(sys.version.encode())
    name = f"_tsg_pil_host_{h.hexdigest()[:16]}"

    def build(folder: Path) -> None:
        ffi = FFI()
        ffi.cdef(_CDEF)
        ffi.set_source(name, '#include "host/tsg_pil_host.h"\n', sources=[str(csrc / "host/tsg_pil_host.c")],
                       include_dirs=[str(csrc)], define_macros=[("TSG_USE_FLOAT", "1")],
                       extra_compile_args=["-std=c99", "-O2", "-ffp-contract=off"])
        compile_ffi(ffi, folder, "compiling csrc/host/tsg_pil_host.c failed", TargetError)

    return load_cached_module(name, build, TargetError)


# --------------------------------------------------------------------------------------
# the image
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PilImage:
    """A cross build with its PIL image.

    Attributes
    ----------
    build : BuildInfo
        The cross build (the benchmark image's sizes and static stack are those of the same objects).
    elf : Path
        ``tsg_pil.elf``.
    dis : Disassembly
        Of ``elf``.
    header, step : Path, Path or None
        The gains header and specialized step the image was built with.
    """

    build: BuildInfo
    elf: Path
    dis: Disassembly
    header: Path
    step: Path | None


def _c_name(name: str) -> str:
    out = re.sub(r"\W", "_", name.strip()) or "design"
    return out if not out[0].isdigit() else "d_" + out


def build_image(setup: SilSetup, specialized: bool = False) -> PilImage:
    """Cross-build the PIL image of a prepared run's controller (the constants the host loop uses).

    The gains header (and with ``specialized`` the design-specialized step) is written from
    ``setup.ctl.params`` into a cache entry keyed by its text, then
    :func:`tsgyro_rt.target.cross_build` builds the core and the images (cached too).

    Parameters
    ----------
    setup : SilSetup
    specialized : bool
        Run the design-specialized ``tsg_step`` (:func:`tsgyro_rt.codegen.step_source`).

    Returns
    -------
    PilImage

    Raises
    ------
    TargetError
        Missing toolchain or a failed build.
    """
    from .codegen import step_source
    from .design import load_design
    from .export import header_for_params, read_header

    sc = setup.scenario
    name = _c_name(read_header(sc.header).name if sc.header is not None else load_design(sc.design).name)
    params = setup.ctl.params
    htext = header_for_params(params, name, setup.time_scale, f"processor-in-the-loop run of {sc.name}")
    stext = step_source(params, name, header=f"{name}.h") if specialized else None
    key = hashlib.sha256(htext.encode() + b"\0" + (stext or "").encode()).hexdigest()[:16]

    def write(folder: Path) -> None:
        (folder / f"{name}.h").write_text(htext, encoding="utf-8")
        if stext is not None:
            (folder / f"{name}_step.c").write_text(stext, encoding="utf-8")

    folder = cached_entry(cache_dir() / f"pil-sources-{key}", write)
    header = folder / f"{name}.h"
    step = folder / f"{name}_step.c" if stext is not None else None
    build = cross_build(header, step=step)
    elf = build.build_dir / "tsg_pil.elf"
    if not elf.is_file():
        raise TargetError(f"{elf}: the cross build has no PIL image")
    return PilImage(build=build, elf=elf, dis=disassemble(elf, CROSS + "objdump"), header=header, step=step)


# --------------------------------------------------------------------------------------
# the session: emulator, native hooks, results
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PilResult:
    """Per-step target figures of a PIL run.

    Attributes
    ----------
    instructions, base_cycles, taken, cycles : ndarray, (rows,) int64
        As in :class:`tsgyro_rt.target.EmulationResult`, per ``tsg_step`` call, of the steps
        the SIL traces keep (every ``trace_every``-th, all of a run of up to
        :data:`tsgyro_rt.sil.TRACE_ROWS` steps).
    budget_cycles : float
        Core cycles of one period at ``mhz`` and the loop rate.
    mhz, loop_hz : float
    stack_bytes_measured : int
        Deepest stack use below ``tsg_step``'s entry SP over the run (painted stack).
    stack_bytes_static : int
        The static worst case of the same build (``bench --target``'s ``stack_bytes``).
    by_function, by_class : dict
        Instructions per step by function and by cycle-model class, averaged over the run.
    executed : dict
        Address -> executions inside ``tsg_step`` over the run.
    model : CycleModel
    specialized : bool
    steps : int
        Steps of the run (every one counted in the histograms).
    trace_every : int
        The decimation of the per-step arrays.
    instructions_hist, cycles_hist : StepHistogram
        The counts of every step's instructions and cycles (the medians, maxima and deadline
        misses are theirs: exact over the whole run).
    """

    instructions: np.ndarray
    base_cycles: np.ndarray
    taken: np.ndarray
    cycles: np.ndarray
    budget_cycles: float
    mhz: float
    loop_hz: float
    stack_bytes_measured: int
    stack_bytes_static: int
    by_function: dict[str, float]
    by_class: dict[str, float]
    executed: dict[int, int]
    model: CycleModel
    specialized: bool
    steps: int
    trace_every: int
    instructions_hist: StepHistogram
    cycles_hist: StepHistogram

    @property
    def deadline_misses(self) -> int:
        """Steps whose cycles exceed the budget."""
        return self.cycles_hist.count_above(self.budget_cycles)

    def metrics_block(self) -> dict[str, Any]:
        """The ``target`` block of metrics.json."""
        return {
            "target": "cortex-m4f",
            "mhz": self.mhz,
            "loop_hz": self.loop_hz,
            "step": "specialized" if self.specialized else "generic",
            "steps": self.steps,
            "instructions_median": self.instructions_hist.median(),
            "instructions_max": self.instructions_hist.max(),
            "cycles_median": self.cycles_hist.median(),
            "cycles_max": self.cycles_hist.max(),
            "budget_cycles": self.budget_cycles,
            "deadline_misses": self.deadline_misses,
            "stack_bytes_measured": self.stack_bytes_measured,
            "stack_bytes_static": self.stack_bytes_static,
            "cycle_model": self.model.describe(),
        }


class NativeCounter:
    """The state of the native block hook: its ``tsg_pil_ctx_t``, tables and per-step arrays.

    Blocks are priced by :meth:`tsgyro_rt.target._StepCounter.block` (the bench's code) on
    their first sight, through a cffi callback; the counts per block and per step are kept
    in numpy arrays the C hook writes. The unicorn part of the context (``uc``, ``api``,
    ``entry``, ``mailbox``, ...) is set by :class:`PilSession`.

    Parameters
    ----------
    model : CycleModel
    dis : Disassembly
    step_addr : int
        Address of ``tsg_step``.
    rows : int
        Capacity of the per-step arrays: the steps between two :meth:`drain` calls (a chunk).
    cycle_cap, block_cap : int
    """

    def __init__(self, model: CycleModel, dis: Disassembly, step_addr: int, rows: int,
                 cycle_cap: int = DEFAULT_CYCLE_CAP, block_cap: int = DEFAULT_BLOCK_CAP) -> None:
        self.counter = _StepCounter(model, dis, entry=step_addr)
        self.charges: list[Any] = []
        self.miss_error: str | None = None
        self.mod = host_module()
        ffi = self.ffi = self.mod.ffi
        self.arrays = {
            "keys": np.zeros(TABLE_SLOTS, dtype=np.uint64), "slot_id": np.zeros(TABLE_SLOTS, dtype=np.int32),
            "blk_n": np.zeros(MAX_BLOCKS, dtype=np.uint32), "blk_base": np.zeros(MAX_BLOCKS, dtype=np.uint32),
            "blk_first_ls": np.zeros(MAX_BLOCKS, dtype=np.uint8), "blk_last_ls": np.zeros(MAX_BLOCKS, dtype=np.uint8),
            "blk_runs": np.zeros(MAX_BLOCKS, dtype=np.uint64), "instructions": np.zeros(rows, dtype=np.uint32),
            "base_cycles": np.zeros(rows, dtype=np.uint32), "taken": np.zeros(rows, dtype=np.uint32)}
        ctx = self.ctx = ffi.new("tsg_pil_ctx_t *")
        for key, ctype in (("keys", "uint64_t *"), ("slot_id", "int32_t *"), ("blk_n", "uint32_t *"),
                           ("blk_base", "uint32_t *"), ("blk_first_ls", "uint8_t *"), ("blk_last_ls", "uint8_t *"),
                           ("blk_runs", "uint64_t *"), ("instructions", "uint32_t *"),
                           ("base_cycles", "uint32_t *"), ("taken", "uint32_t *")):
            setattr(ctx, key, ffi.cast(ctype, self.arrays[key].ctypes.data))
        ctx.table_size = TABLE_SLOTS
        ctx.max_blocks = MAX_BLOCKS
        ctx.capacity = rows
        ctx.min_sp = 0xFFFF_FFFF
        ctx.step_addr = step_addr
        ctx.refill = model.refill
        ctx.cycle_cap = cycle_cap
        ctx.block_cap = block_cap
        self._miss = ffi.callback("tsg_pil_miss_fn", self._on_miss, error=-1)
        ctx.miss = self._miss

    @property
    def hook_address(self) -> int:
        """Address of ``tsg_pil_block_hook`` (for ``uc_hook_add``)."""
        return int(self.ffi.cast("uintptr_t", self.ffi.addressof(self.mod.lib, "tsg_pil_block_hook")))

    @property
    def ctx_address(self) -> int:
        """Address of the ``tsg_pil_ctx_t`` (the hooks' user data)."""
        return int(self.ffi.cast("uintptr_t", self.ctx))

    def _on_miss(self, user: Any, start: int, size: int) -> int:
        """The charge of a new translated block (the bench's own :meth:`_StepCounter.block`) into the tables."""
        try:
            info = self.counter.block(start, size)
        except Exception as exc:  # reported by PilSession.check(): a block hook cannot raise into unicorn
            self.miss_error = str(exc)
            return -1
        i = len(self.charges)
        if i >= MAX_BLOCKS:
            self.miss_error = f"more than {MAX_BLOCKS} distinct translated blocks"
            return -1
        a = self.arrays
        a["blk_n"][i], a["blk_base"][i] = info.n, info.base
        a["blk_first_ls"][i], a["blk_last_ls"][i] = int(info.first_ls), int(info.last_ls)
        self.charges.append(info)
        return i

    def counts(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Instructions, base cycles and taken branches of the first ``k`` steps since the last drain (int64)."""
        a = self.arrays
        return (a["instructions"][:k].astype(np.int64), a["base_cycles"][:k].astype(np.int64),
                a["taken"][:k].astype(np.int64))

    def drain(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`counts` of the steps since the last drain; the arrays then take the next steps from row 0."""
        out = self.counts(int(self.ctx.k - self.ctx.k0))
        self.ctx.k0 = self.ctx.k
        return out

    def breakdown(self) -> tuple[dict[str, int], dict[str, int], dict[int, int]]:
        """Instructions by function and by class, and executions by address, over the steps so far."""
        funcs: dict[str, int] = {}
        classes: dict[str, int] = {}
        executed: dict[int, int] = {}
        runs = self.arrays["blk_runs"]
        for i, info in enumerate(self.charges):
            r = int(runs[i])
            if r == 0:
                continue
            for f, m in info.funcs:
                funcs[f] = funcs.get(f, 0) + m * r
            for cl, m in info.classes:
                classes[cl] = classes.get(cl, 0) + m * r
            for addr in info.addrs:
                executed[addr] = executed.get(addr, 0) + r
        return funcs, classes, executed


class PilSession:
    """One PIL run's emulator: the image loaded and reset, the native hooks armed.

    Parameters
    ----------
    image : PilImage
    steps : int
        Steps of the run. The native per-step arrays hold a chunk (:data:`tsgyro_rt.sil.CHUNK`
        steps), read after each one into :class:`StepFigures`.
    xhat0 : array_like, (4,)
        Initial estimate (float32 on the target).
    mhz, loop_hz : float
        Core clock and loop rate of the budget.
    model : CycleModel, optional
    cycle_cap, block_cap : int
        A step past ``cycle_cap`` cycles, or a call past ``block_cap`` translated blocks,
        stops the run.

    Raises
    ------
    TargetError
        Missing unicorn/pyelftools, an image without the PIL entry, or a failed reset.
    """

    def __init__(self, image: PilImage, steps: int, xhat0: np.ndarray, mhz: float, loop_hz: float,
                 model: CycleModel | None = None, cycle_cap: int = DEFAULT_CYCLE_CAP,
                 block_cap: int = DEFAULT_BLOCK_CAP) -> None:
        require_target_extra("the PIL emulator")
        try:
            from unicorn.unicorn_py3.unicorn import uclib  # the library the binding loaded (unicorn 2)
        except ImportError:  # pragma: no cover - unicorn 1
            raise TargetError("the PIL emulator needs unicorn >= 2: pip install 'tsgyro-rt[target]'") from None
        from unicorn import UC_ARCH_ARM, UC_HOOK_BLOCK, UC_MODE_MCLASS, UC_MODE_THUMB, Uc, UcError
        from unicorn import arm_const as A
        if steps < 1 or not (mhz > 0) or not (loop_hz > 0) or cycle_cap < 1 or block_cap < 1:
            raise TargetError(f"need steps >= 1, mhz > 0, loop_hz > 0 and caps >= 1; got {steps}, {mhz}, "
                              f"{loop_hz}, {cycle_cap}, {block_cap}")
        self.image, self.steps, self.mhz, self.loop_hz = image, steps, float(mhz), float(loop_hz)
        self.model = model or CycleModel()
        self.cycle_cap, self.block_cap = int(cycle_cap), int(block_cap)
        self._UcError = UcError
        uc = Uc(UC_ARCH_ARM, UC_MODE_THUMB | UC_MODE_MCLASS)
        uc.ctl_set_tcg_buffer_size(TCG_BUFFER_BYTES)  # before the first use (see TCG_BUFFER_BYTES)
        uc.ctl_set_cpu_model(A.UC_CPU_ARM_CORTEX_M4)
        uc.mem_map(FLASH_BASE, FLASH_SIZE)
        uc.mem_map(RAM_BASE, RAM_SIZE)
        uc.mem_map(MAILBOX, MAILBOX_MAP)
        syms = _load_image(uc, image.elf, ("tsg_target_pil_step", "tsg_target_pil_reset", "tsg_step", "__stack_top",
                                           "__bss_end"), "a tsgyro-rt PIL image (tsg_pil.elf)")
        _enable_fpu(uc)
        self.uc, self.syms = uc, syms
        self.stack_top, self.stack_low = syms["__stack_top"], syms["__bss_end"]
        self.step_addr = syms["tsg_step"] & ~1
        # reset: xhat0 in the mailbox's xhat, then tsg_target_pil_reset(mailbox)
        uc.mem_write(MAILBOX + OFF_XHAT, np.asarray(xhat0, dtype="<f4").reshape(4).tobytes())
        uc.reg_write(A.UC_ARM_REG_SP, self.stack_top)
        uc.reg_write(A.UC_ARM_REG_LR, RETURN_ADDR | 1)
        uc.reg_write(A.UC_ARM_REG_R0, MAILBOX)
        try:
            uc.emu_start(syms["tsg_target_pil_reset"] | 1, RETURN_ADDR, count=1_000_000)
        except UcError as exc:
            raise TargetError(f"{image.elf}: tsg_target_pil_reset faulted at pc "
                              f"0x{uc.reg_read(A.UC_ARM_REG_PC):08x}: {exc}") from None
        if uc.reg_read(A.UC_ARM_REG_PC) != RETURN_ADDR or uc.reg_read(A.UC_ARM_REG_R0) != 0:
            raise TargetError(f"{image.elf}: tsg_target_pil_reset did not return TSG_STATUS_OK (r0 = "
                              f"{uc.reg_read(A.UC_ARM_REG_R0)}, pc 0x{uc.reg_read(A.UC_ARM_REG_PC):08x})")
        # paint the stack after the reset: the high-water mark is that of the steps
        uc.mem_write(self.stack_low, bytes([STACK_PAINT]) * (self.stack_top - self.stack_low))

        native = NativeCounter(self.model, image.dis, self.step_addr, min(steps, CHUNK), self.cycle_cap,
                               self.block_cap)
        self.figures = StepFigures(steps, default_trace_every(steps), self.model.refill)  # execute() sets the run's
        self.native = native
        self.mod, self.ffi, ctx = native.mod, native.ffi, native.ctx
        self.ctx = ctx
        ffi = self.ffi
        ctx.uc = ffi.cast("void *", uc._uch.value)

        def fn(name: str, ctype: str) -> Any:
            return ffi.cast(ctype, ctypes.cast(getattr(uclib, name), ctypes.c_void_p).value)

        ctx.api.emu_start = fn("uc_emu_start", "tsg_uc_emu_start_fn")
        ctx.api.emu_stop = fn("uc_emu_stop", "tsg_uc_emu_stop_fn")
        ctx.api.mem_write = fn("uc_mem_write", "tsg_uc_mem_write_fn")
        ctx.api.mem_read = fn("uc_mem_read", "tsg_uc_mem_read_fn")
        ctx.api.reg_write = fn("uc_reg_write", "tsg_uc_reg_write_fn")
        ctx.api.reg_read = fn("uc_reg_read", "tsg_uc_reg_read_fn")
        ctx.api.reg_r0, ctx.api.reg_sp = A.UC_ARM_REG_R0, A.UC_ARM_REG_SP
        ctx.api.reg_lr, ctx.api.reg_pc = A.UC_ARM_REG_LR, A.UC_ARM_REG_PC
        ctx.entry = syms["tsg_target_pil_step"] & ~1
        ctx.return_addr = RETURN_ADDR
        ctx.stack_top = self.stack_top
        ctx.mailbox = MAILBOX
        hook = ctypes.c_size_t()
        # begin 1 > end 0: every address (unicorn's convention)
        status = uclib.uc_hook_add(uc._uch, ctypes.byref(hook), UC_HOOK_BLOCK, ctypes.c_void_p(native.hook_address),
                                   ctypes.c_void_p(native.ctx_address), ctypes.c_uint64(1), ctypes.c_uint64(0))
        if status != 0:
            raise TargetError(f"unicorn refused the native block hook: {UcError(status)}")

    def step_hook(self, ffi: Any) -> tuple[Any, Any]:
        """``(tsg_sil_config_t.step, step_ctx)`` as cdata of the SIL module's ``ffi``.

        For :func:`tsgyro_rt.sil.execute`'s ``step_hook``. The context cdata keeps this session
        (its emulator and native context, what the pointer points to) alive while it lives.
        """
        own = self.ffi
        fn = ffi.cast("tsg_sil_step_fn", int(own.cast("uintptr_t", own.addressof(self.mod.lib, "tsg_pil_step"))))
        return fn, held_by(ffi, ffi.cast("void *", self.native.ctx_address), self)

    @property
    def steps_done(self) -> int:
        """Periods executed on the target so far."""
        return int(self.ctx.k)

    def collect(self) -> None:
        """Move the per-step figures of the steps since the last call from the native arrays to :attr:`figures`."""
        self.figures.add(*self.native.drain())

    def check(self) -> None:
        """Raise the run's failure, if any.

        Raises
        ------
        TargetError
            Naming the step, what happened, and where the emulated PC was.
        """
        c = self.ctx
        if c.fail == 0:
            return
        what = _FAIL_TEXT.get(int(c.fail), f"failed (code {c.fail})")
        msg = f"PIL step {int(c.fail_step)} {what} (pc 0x{int(c.fail_pc):08x}"
        if c.fail == 1:
            msg += f": {self._UcError(int(c.fail_err))}"
        elif c.fail == 2:
            msg += f"; cap {self.cycle_cap} cycles"
        elif c.fail == 3:
            msg += f"; cap {self.block_cap} blocks per call"
        elif c.fail == 6 and self.native.miss_error:
            msg += f": {self.native.miss_error}"
        raise TargetError(msg + "); nothing written")

    def execute(self, setup: SilSetup, progress: ProgressFn | None = None,
                inputs: IO[str] | None = None) -> SilRun:
        """:func:`tsgyro_rt.sil.execute` with this target as the loop's controller.

        The failure of a step stops the run at the end of its chunk (:meth:`check`).

        Raises
        ------
        TargetError
            See :meth:`check`; also if the run is not the size the session was made for.
        """
        if setup.steps != self.steps:
            raise TargetError(f"the session was sized for {self.steps} steps, the run has {setup.steps}")
        if setup.chunk > int(self.ctx.capacity):
            raise TargetError(f"the run's chunks of {setup.chunk} steps are longer than the {int(self.ctx.capacity)} "
                              "per-step rows of the session")
        if self.figures.done == 0:  # the kept rows are the traces' rows
            self.figures = StepFigures(self.steps, setup.trace_every, self.model.refill)

        def checked(done: int, total: int) -> None:
            self.collect()
            self.check()
            if progress is not None:
                progress(done, total)

        run = execute(setup, checked, inputs, step_hook=self.step_hook(setup.ctl.binding.ffi))
        self.check()
        if self.steps_done != setup.steps:
            raise TargetError(f"the target ran {self.steps_done} of {setup.steps} steps")
        return run

    def result(self) -> PilResult:
        """The figures of the steps run so far."""
        self.collect()
        k = self.steps_done
        fig = self.figures
        rows = fig.kept()
        ins, base, taken = rows["instructions"], rows["base_cycles"], rows["taken"]
        stack = bytes(self.uc.mem_read(self.stack_low, self.stack_top - self.stack_low))
        lowest = next((i for i, b in enumerate(stack) if b != STACK_PAINT), len(stack)) + self.stack_low
        funcs, classes, executed = self.native.breakdown()
        n = max(k, 1)
        return PilResult(
            instructions=ins, base_cycles=base, taken=taken, cycles=base + self.model.refill * taken,
            budget_cycles=self.mhz * 1e6 / self.loop_hz, mhz=self.mhz, loop_hz=self.loop_hz,
            stack_bytes_measured=int(self.ctx.min_sp - lowest) if k else 0,
            stack_bytes_static=self.image.build.stack_bytes,
            by_function={f: m / n for f, m in sorted(funcs.items(), key=lambda t: -t[1])},
            by_class={f: m / n for f, m in sorted(classes.items(), key=lambda t: -t[1])},
            executed=executed, model=self.model, specialized=self.image.step is not None, steps=fig.done,
            trace_every=fig.trace_every, instructions_hist=fig.instructions, cycles_hist=fig.cycles)


def pil_scenario(sc: Any) -> tuple[Any, list[str]]:
    """The scenario as the target runs it: ``precision = "float"``, ``fast_pow = true``; notes on what changed."""
    notes = []
    if sc.precision != "float" or not sc.fast_pow:
        notes.append(f"--target cortex-m4f runs the target's float core with -DTSG_FAST_POW: the scenario's "
                     f"precision = \"{sc.precision}\", fast_pow = {str(sc.fast_pow).lower()} do not apply")
    return dataclasses.replace(sc, precision="float", fast_pow=True), notes


def _loop_hz(setup: SilSetup) -> float:
    """The loop rate of the budget, ``1 / (h time_scale)`` with the loop's period in double
    (:func:`tsgyro_rt.sil.loop_period`: the header's h, as ``bench --target`` takes it)."""
    return 1.0 / (setup.h * setup.time_scale)


def run(setup: SilSetup, mhz: float = DEFAULT_MHZ, specialized: bool = False, progress: ProgressFn | None = None,
        inputs: IO[str] | None = None, model: CycleModel | None = None, cycle_cap: int | None = None,
        session: PilSession | None = None) -> tuple[SilRun, PilResult]:
    """Run a prepared float scenario (:func:`pil_scenario`, :func:`tsgyro_rt.sil.prepare`) in the loop on the target.

    Parameters
    ----------
    setup : SilSetup
        Of a scenario with ``precision = "float"`` and ``fast_pow = true``.
    mhz : float
        Core clock of the budget (the loop rate is ``1 / (h * time_scale)``, with the design's h in
        double as ``bench --target`` has it).
    specialized : bool
        The design-specialized step on the target.
    progress, inputs
        As for :func:`tsgyro_rt.sil.execute`.
    model : CycleModel, optional
    cycle_cap : int, optional
        A step past this many cycles stops the run (default :data:`DEFAULT_CYCLE_CAP`).
    session : PilSession, optional
        A session made for this run (default: built now).

    Returns
    -------
    SilRun, PilResult

    Raises
    ------
    TsgError
        A scenario that is not the float fast-pow build, a failed build, or a step that
        fails on the target.
    """
    if setup.ctl.precision != "float" or not setup.scenario.fast_pow:
        raise TsgError(f"{setup.scenario.source}: the PIL run needs the float core with fast_pow (the target's "
                       "build); prepare the scenario of pil_scenario()")
    if not (mhz > 0 and np.isfinite(mhz)):
        raise TsgError(f"--mhz must be a finite number > 0, got {mhz}")
    require_target_extra("sil --target")
    if session is None:
        image = build_image(setup, specialized)
        session = PilSession(image, setup.steps, np.asarray(setup.scenario.xhat0, dtype=float), mhz,
                             _loop_hz(setup), model,
                             DEFAULT_CYCLE_CAP if cycle_cap is None else cycle_cap)
    sil_run = session.execute(setup, progress, inputs)
    return sil_run, session.result()
