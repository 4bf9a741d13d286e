"""Firmware readiness on the host: ISR example builds, C unit tests (plain and sanitized), coverage, fuzzing."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys

import pytest

from conftest import CSRC, GAINS, ROOT

STRICT = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wconversion", "-Wdouble-promotion", "-Wshadow",
          "-Wstrict-prototypes", "-Wmissing-prototypes", "-Werror"]
M4F = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]
#: Fuzzing time of the suite (seconds, split between the double and the float build); more on request.
FUZZ_SECONDS = float(os.environ.get("TSG_FUZZ_SECONDS", "20"))


def need(tool: str) -> None:
    if shutil.which(tool) is None:
        pytest.fail(f"{tool} is not installed; `make test` installs it with apt-get")


@pytest.mark.parametrize("cc", ["gcc", "clang", "arm-none-eabi-gcc"])
@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("mode", [[], ["-DTSG_EXAMPLE_FORCE"]])  # paper mode; the force-mode variant
def test_isr_example_compiles(tmp_path, cc, precision, mode):
    need(cc)
    flags = STRICT + (M4F if cc.startswith("arm") else []) + (["-DTSG_USE_FLOAT"] if precision == "float" else [])
    flags += mode
    p = subprocess.run([cc, *flags, "-O2", f"-I{CSRC}", f"-I{GAINS}", "-c", str(CSRC / "examples" / "tsg_isr_example.c"),
                        "-o", str(tmp_path / "ex.o")], capture_output=True, text=True)
    assert p.returncode == 0 and p.stderr == "", p.stderr


@pytest.mark.parametrize("cc,extra", [("gcc", []), ("clang", ["-fsanitize=address,undefined", "-fno-sanitize-recover=all",
                                                             "-g"])])
@pytest.mark.parametrize("precision", ["double", "float"])
def test_c_unit_tests(tmp_path, cc, extra, precision):
    need(cc)
    exe = tmp_path / "unit"
    flags = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O1", "-ffp-contract=off", *extra,
             *(["-DTSG_USE_FLOAT"] if precision == "float" else [])]
    subprocess.run([cc, *flags, f"-I{CSRC}", f"-I{GAINS}", str(ROOT / "tests" / "c" / "tsg_unit.c"),
                    str(CSRC / "tsg_ctrl.c"), "-lm", "-o", str(exe)], check=True)
    p = subprocess.run([str(exe)], capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr
    last = p.stdout.strip().splitlines()[-1]
    assert re.fullmatch(r"\d+ passed, 0 failed", last) and int(last.split()[0]) >= 50
    assert "runtime error" not in p.stderr


def test_coverage_of_the_core(tmp_path):
    need("gcovr")
    sys.path.insert(0, str(ROOT / "tests" / "c"))
    try:
        import coverage as cov  # tests/c/coverage.py
    finally:
        sys.path.pop(0)
    m = cov.measure(tmp_path, vector_steps=600)
    assert m["line_percent"] == 100.0, m["branch_detail"]
    assert m["branch_percent"] >= 95.0, m["branch_detail"]


@pytest.mark.parametrize("precision,share", [("double", 0.6), ("float", 0.4)])
def test_fuzz_the_step(tmp_path, precision, share):
    """libFuzzer + ASan + UBSan: no crash, no sanitizer report, every output finite or flagged."""
    need("clang")
    exe = tmp_path / "fuzz"
    flags = ["-g", "-O1", "-std=c99", "-fsanitize=fuzzer,address,undefined", "-fno-sanitize-recover=all",
             *(["-DTSG_USE_FLOAT"] if precision == "float" else [])]
    p = subprocess.run(["clang", *flags, f"-I{CSRC}", str(ROOT / "tests" / "c" / "tsg_fuzz.c"),
                        str(CSRC / "tsg_ctrl.c"), "-lm", "-o", str(exe)], capture_output=True, text=True)
    if p.returncode != 0 and "libclang_rt.fuzzer" in p.stderr:
        pytest.fail("clang's fuzzer runtime is missing: apt-get install libclang-rt-14-dev (make test does)")
    assert p.returncode == 0, p.stderr
    corpus = tmp_path / "corpus"
    corpus.mkdir()
    secs = max(1, int(round(FUZZ_SECONDS * share)))
    r = subprocess.run([str(exe), f"-max_total_time={secs}", "-seed=1", "-print_final_stats=1", str(corpus)],
                       capture_output=True, text=True, timeout=secs + 120)
    assert r.returncode == 0, r.stderr[-3000:]
    m = re.search(r"Done (\d+) runs", r.stderr)
    assert m and int(m.group(1)) > 1000, r.stderr[-2000:]
    assert "ERROR: AddressSanitizer" not in r.stderr and "runtime error" not in r.stderr
    print(f"fuzz {precision}: {m.group(1)} executions in {secs} s")
