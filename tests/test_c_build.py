"""csrc/ builds alone, warning-free, with gcc and clang, float and double; no globals, no libc but libm."""

from __future__ import annotations

import shutil
import subprocess

import pytest

from conftest import CSRC

STRICT = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wconversion", "-Wdouble-promotion", "-Wshadow",
          "-Wstrict-prototypes", "-Werror"]
SOURCES = ["tsg_ctrl.c", "tsg_fastmath.c", "host/tsg_host.c", "host/tsg_fastmath_host.c", "host/tsg_bench.c",
           "host/tsg_sil.c", "host/tsg_rng.c"]


def _need(cc: str) -> None:
    if shutil.which(cc) is None:
        pytest.fail(f"{cc} is not installed; `make test` installs it (apt-get install {cc})")


@pytest.mark.parametrize("cc", ["gcc", "clang"])
@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("opt", ["-O0", "-O2"])
@pytest.mark.parametrize("fast", [False, True], ids=["libm", "fastpow"])
@pytest.mark.parametrize("src", SOURCES)
def test_strict_build(tmp_path, cc, precision, opt, fast, src):
    _need(cc)
    flags = STRICT + [opt] + (["-DTSG_USE_FLOAT"] if precision == "float" else []) + (["-DTSG_FAST_POW"] if fast else [])
    obj = tmp_path / "x.o"
    p = subprocess.run([cc, *flags, "-c", str(CSRC / src), "-o", str(obj)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert p.stderr == ""


@pytest.mark.parametrize("cc", ["gcc", "clang"])
@pytest.mark.parametrize("precision", ["double", "float"])
def test_strict_build_of_the_callgrind_runner(tmp_path, cc, precision):
    """csrc/host/tsg_bench_main.c (host program, stdio) with a generated header, strict flags."""
    from conftest import GAINS

    _need(cc)
    flags = STRICT + ["-O2", f"-I{CSRC}", f"-I{GAINS}", '-DTSG_BENCH_HEADER="paper_case1.h"',
                      "-DTSG_BENCH_PARAMS=TSG_PAPER_CASE1_PARAMS_INIT"]
    flags += ["-DTSG_USE_FLOAT"] if precision == "float" else []
    p = subprocess.run([cc, *flags, "-c", str(CSRC / "host" / "tsg_bench_main.c"), "-o", str(tmp_path / "m.o")],
                       capture_output=True, text=True)
    assert p.returncode == 0 and p.stderr == "", p.stderr


@pytest.mark.parametrize("precision,fast,libm", [
    ("double", False, {"exp2", "log2", "sqrt"}), ("float", False, {"exp2f", "log2f", "sqrtf"}),
    ("float", True, {"sqrtf", "tsg_fast_pow2f"}), ("double", True, {"sqrt", "tsg_fast_pow2f"})])
def test_core_object_has_no_state_and_needs_only_libm(tmp_path, precision, fast, libm):
    """No data/bss symbols (no globals with state); undefined symbols are libm's only (no malloc, no stdio).

    With -DTSG_FAST_POW the exp2/log2 calls are replaced by tsg_fast_pow2f (csrc/tsg_fastmath.c).
    """
    obj = tmp_path / "core.o"
    flags = ["-std=c99", "-O2"] + (["-DTSG_USE_FLOAT"] if precision == "float" else []) + (
        ["-DTSG_FAST_POW"] if fast else [])
    subprocess.run(["gcc", *flags, "-c", str(CSRC / "tsg_ctrl.c"), "-o", str(obj)], check=True)
    out = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True).stdout
    syms = [(f[-2], f[-1]) for f in (ln.split() for ln in out.splitlines()) if len(f) >= 2]
    assert syms, out
    assert not [n for k, n in syms if k in "BbDdCGgSsVv"], out
    undefined = {n for k, n in syms if k == "U"}
    assert undefined <= libm | {"fabs", "fabsf"}, undefined
    assert {n for k, n in syms if k == "T"} == {"tsg_init", "tsg_reset", "tsg_step"}


def test_fastmath_object_has_no_state_and_needs_nothing(tmp_path):
    """tsg_fastmath.o: no data/bss symbols, no undefined symbols at all (no libm), one exported function."""
    obj = tmp_path / "fm.o"
    subprocess.run(["gcc", "-std=c99", "-O2", "-ffp-contract=off", "-c", str(CSRC / "tsg_fastmath.c"), "-o",
                    str(obj)], check=True)
    out = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True).stdout
    syms = [(f[-2], f[-1]) for f in (ln.split() for ln in out.splitlines()) if len(f) >= 2]
    assert not [n for k, n in syms if k in "BbDdCGgSsVv"], out
    assert not [n for k, n in syms if k == "U"], out
    assert {n for k, n in syms if k == "T"} == {"tsg_fast_pow2f"}


M4_FLAGS = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-O2", "-ffp-contract=off"]


def test_fastmath_cortex_m4f_build(tmp_path):
    """Strict cross build for the Cortex-M4F; single-precision FPU code only (no double helpers)."""
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc is not installed")
    obj = tmp_path / "fm_m4.o"
    p = subprocess.run(["arm-none-eabi-gcc", *STRICT, *M4_FLAGS, "-c", str(CSRC / "tsg_fastmath.c"), "-o", str(obj)],
                       capture_output=True, text=True)
    assert p.returncode == 0 and p.stderr == "", p.stderr
    nm = "arm-none-eabi-nm" if shutil.which("arm-none-eabi-nm") else "nm"
    out = subprocess.run([nm, str(obj)], capture_output=True, text=True, check=True).stdout
    assert not [ln for ln in out.splitlines() if ln.split()[-2:-1] == ["U"]], out  # no __aeabi_d* or libm calls
