"""The benchmark suite in bench/ (not part of the test run) still collects and runs."""

from __future__ import annotations

import subprocess
import sys

from conftest import ROOT


def test_bench_suite_runs_once_without_timing(tmp_path):
    """`pytest bench/ --benchmark-disable` runs every benchmark body once, as a plain test."""
    p = subprocess.run([sys.executable, "-m", "pytest", str(ROOT / "bench"), "-q", "-p", "no:cacheprovider",
                        "--benchmark-disable"], capture_output=True, text=True, cwd=tmp_path)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-2000:]
    import re

    m = re.search(r"(\d+) passed", p.stdout)
    assert m and int(m.group(1)) >= 9 and "failed" not in p.stdout and "skipped" not in p.stdout, p.stdout[-2000:]
