"""Static analysis of the firmware sources: cppcheck (MISRA C:2012 addon) and clang-tidy."""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest

from conftest import CSRC, GAINS

FIRMWARE = [CSRC / "tsg_ctrl.c", CSRC / "tsg_fastmath.c", CSRC / "examples" / "tsg_isr_example.c"]


def need(tool: str) -> None:
    if shutil.which(tool) is None:
        pytest.fail(f"{tool} is not installed; `make test` installs it with apt-get")


def deviations() -> set[str]:
    """Rule numbers of the deviations table of csrc/MISRA.md."""
    text = (CSRC / "MISRA.md").read_text(encoding="utf-8")
    table = text[text.index("## Deviations"):]
    return set(re.findall(r"^\| (\d+\.\d+) \(", table, re.MULTILINE))


def test_deviation_table_is_parsed():
    assert deviations() == {"15.5", "2.5", "21.15"}


@pytest.mark.parametrize("defines", [[], ["-DTSG_EXAMPLE_FORCE"]])  # the ISR example's force variant too
def test_cppcheck_misra_only_documented_deviations(defines, tmp_path):
    need("cppcheck")
    # --cppcheck-build-dir: the addon's files go there, not beside the sources (a parallel wheel test copies csrc/)
    p = subprocess.run(["cppcheck", "--addon=misra", f"--cppcheck-build-dir={tmp_path}", "--std=c99", "--enable=warning,style,performance,portability",
                        "--inline-suppr", "-q", f"-I{CSRC}", f"-I{GAINS}", *defines, *map(str, FIRMWARE)],
                       capture_output=True, text=True)
    findings = re.findall(r"^(\S+:\d+:\d+): \w+: .*\[([\w.-]+)\]$", p.stderr, re.MULTILINE)
    assert findings, "cppcheck reported nothing at all: is the MISRA addon running?\n" + p.stderr[-2000:]
    allowed = {f"misra-c2012-{r}" for r in deviations()}
    bad = [f"{where} {rule}" for where, rule in findings if rule not in allowed]
    assert not bad, "findings outside csrc/MISRA.md's deviations:\n" + "\n".join(bad)


def test_clang_tidy_analyzer_and_bugprone_clean():
    need("clang-tidy")
    p = subprocess.run(["clang-tidy", "--checks=-*,clang-analyzer-*,bugprone-*", "--quiet", *map(str, FIRMWARE),
                        "--", "-std=c99", f"-I{CSRC}", f"-I{GAINS}"], capture_output=True, text=True)
    warnings = [ln for ln in (p.stdout + p.stderr).splitlines() if ": warning:" in ln or ": error:" in ln]
    assert not warnings, "\n".join(warnings)


STEPS = sorted(GAINS.glob("*_step.c"))


def test_cppcheck_misra_on_the_generated_steps(tmp_path):
    """The specialized steps (with the core, the fast powers and the example, as firmware builds them)."""
    need("cppcheck")
    assert len(STEPS) >= 3
    allowed = {f"misra-c2012-{r}" for r in deviations()}
    for step in STEPS:
        build = tmp_path / step.stem
        build.mkdir()
        p = subprocess.run(["cppcheck", "--addon=misra", f"--cppcheck-build-dir={build}", "--std=c99",
                            "--enable=warning,style,performance,portability", "--inline-suppr", "-q",
                            "-DTSG_SPECIALIZED_STEP", "-DTSG_FAST_POW", f"-I{CSRC}", f"-I{GAINS}", str(step),
                            *map(str, FIRMWARE)], capture_output=True, text=True)
        findings = re.findall(r"^(\S+:\d+:\d+): \w+: .*\[([\w.-]+)\]$", p.stderr, re.MULTILINE)
        assert any(w.startswith(str(step)) for w, _ in findings), "no finding in the step: is cppcheck reading it?"
        bad = [f"{where} {rule}" for where, rule in findings if rule not in allowed]
        assert not bad, f"{step.name}: findings outside csrc/MISRA.md's deviations:\n" + "\n".join(bad)


def test_clang_tidy_on_the_generated_steps():
    need("clang-tidy")
    p = subprocess.run(["clang-tidy", "--checks=-*,clang-analyzer-*,bugprone-*", "--quiet", *map(str, STEPS),
                        "--", "-std=c99", "-DTSG_SPECIALIZED_STEP", f"-I{CSRC}", f"-I{GAINS}"],
                       capture_output=True, text=True)
    warnings = [ln for ln in (p.stdout + p.stderr).splitlines() if ": warning:" in ln or ": error:" in ln]
    assert not warnings, "\n".join(warnings)
