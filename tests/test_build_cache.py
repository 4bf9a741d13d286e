"""The run-time build cache: concurrent processes, damaged entries, header file names, the Cortex-M4F builds."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import GAINS

from tsgyro_rt._cache import MANIFEST, cached_entry, verify_entry

HEADER = GAINS / "paper_case1.h"

# A process that imports everything first, says it is ready, waits for the go file, then runs
# the command line: the processes of a trial reach the cache within a millisecond of each other.
_SYNC_MAIN = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    import tsgyro_rt.cli, tsgyro_rt.controller, tsgyro_rt.replay, tsgyro_rt._build  # noqa: F401
    ready, go = Path(sys.argv[1]), Path(sys.argv[2])
    ready.touch()
    t0 = time.monotonic()
    while not go.exists():
        if time.monotonic() - t0 > 120:
            sys.exit("no go signal")
        time.sleep(0.001)
    sys.exit(tsgyro_rt.cli.main(sys.argv[3:]))
""")


def _env(cache: Path) -> dict[str, str]:
    return dict(os.environ, TSGYRO_RT_CACHE=str(cache))


def _inputs(path: Path, n: int = 200) -> Path:
    from tsgyro_rt.replay import write_inputs

    rng = np.random.default_rng(3)
    write_inputs(path, rng.normal(scale=0.1, size=(n, 2)), rng.normal(scale=0.1, size=(n, 4)),
                 rng.normal(scale=0.1, size=(n, 4)))
    return path


def _start_together(commands: list[list[str]], work: Path, env: dict[str, str]) -> list[subprocess.CompletedProcess]:
    """Run ``[python, script, args...]`` commands at once and collect them.

    Each script gets a ready file and a go file as its first two arguments; the go file
    is created when every script has imported what it needs and is ready.
    """
    go = work / "go"
    procs = []
    for i, cmd in enumerate(commands):
        procs.append(subprocess.Popen(cmd[:2] + [str(work / f"ready{i}"), str(go)] + cmd[2:], env=env,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    deadline = time.monotonic() + 120
    while not all((work / f"ready{i}").exists() for i in range(len(commands))):
        if time.monotonic() > deadline or any(p.poll() is not None for p in procs):
            break
        time.sleep(0.005)
    go.touch()
    out = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=300)
        out.append(subprocess.CompletedProcess(p.args, p.returncode, stdout, stderr))
    return out


def test_concurrent_processes_on_an_empty_cache_all_succeed_alike(tmp_path):
    """6 replay processes x 3 trials, each trial on an empty cache: all succeed, with identical outputs."""
    inputs = _inputs(tmp_path / "in.csv")
    script = tmp_path / "sync_main.py"
    script.write_text(_SYNC_MAIN, encoding="utf-8")
    n, trials = 6, 3
    outputs = set()
    for t in range(trials):
        work = tmp_path / f"trial{t}"
        work.mkdir()
        cache = work / "cache"
        cmds = [[sys.executable, str(script), "replay", "--header", str(HEADER), "--inputs", str(inputs),
                 "--out", str(work / f"out{i}.csv")] for i in range(n)]
        runs = _start_together(cmds, work, _env(cache))
        for i, r in enumerate(runs):
            assert r.returncode == 0, f"trial {t} process {i}: rc {r.returncode}\n{r.stderr}"
            outputs.add((work / f"out{i}.csv").read_bytes())
        entries = [p for p in cache.iterdir() if p.is_dir()]
        assert len(entries) == 1 and verify_entry(entries[0]), entries  # one entry, no leftover temporaries
    assert len(outputs) == 1


# --------------------------------------------------------------------------------------
# damaged entries
# --------------------------------------------------------------------------------------

_LOAD = textwrap.dedent("""
    import sys
    from tsgyro_rt._build import compile_with_header
    m = compile_with_header(sys.argv[1])
    p = m.lib.tsg_header_params()
    print(m.__file__, p.h, p.L[1][2][0])
""")


def _load(header: Path, cache: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", _LOAD, str(header)], env=_env(cache), capture_output=True,
                          text=True, timeout=300)


def _truncate(so: Path) -> None:
    so.write_bytes(so.read_bytes()[: so.stat().st_size // 2])


def _zero(so: Path) -> None:
    so.write_bytes(b"")


def _corrupt(so: Path) -> None:
    data = bytearray(so.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 64] = bytes(b ^ 0xFF for b in data[mid:mid + 64])
    so.write_bytes(bytes(data))


def _no_manifest(so: Path) -> None:
    (so.parent / MANIFEST).unlink()


@pytest.mark.parametrize("damage", [_truncate, _zero, _corrupt, _no_manifest], ids=lambda f: f.__name__[1:])
def test_a_damaged_entry_is_rebuilt_by_the_next_process(tmp_path, damage):
    cache = tmp_path / "cache"
    first = _load(HEADER, cache)
    assert first.returncode == 0, first.stderr
    so = Path(first.stdout.split()[0])
    size = so.stat().st_size
    damage(so)
    damaged = so.read_bytes()
    again = _load(HEADER, cache)
    assert again.returncode == 0, f"rc {again.returncode}\n{again.stderr}"
    assert again.stdout == first.stdout  # same module, same constants
    assert so.stat().st_size == size and (so.read_bytes() != damaged or damage is _no_manifest)
    assert verify_entry(so.parent)  # rebuilt and sealed again


def test_verify_entry_checks_every_file(tmp_path):
    def build(folder: Path) -> None:
        (folder / "a.bin").write_bytes(b"abc" * 100)
        (folder / "sub").mkdir()
        (folder / "sub" / "b.txt").write_text("b", encoding="utf-8")

    entry = cached_entry(tmp_path / "e", build)
    assert verify_entry(entry)
    (entry / "sub" / "b.txt").write_text("c", encoding="utf-8")  # same size, other content
    assert not verify_entry(entry)
    (entry / "sub" / "b.txt").write_text("b", encoding="utf-8")
    assert verify_entry(entry)
    (entry / "sub" / "b.txt").unlink()
    assert not verify_entry(entry)
    (entry / MANIFEST).write_text("{not json", encoding="utf-8")
    assert not verify_entry(entry)
    assert not verify_entry(tmp_path / "missing")


# --------------------------------------------------------------------------------------
# the shared helper
# --------------------------------------------------------------------------------------

_HELPER = textwrap.dedent("""
    import os, sys, time
    from pathlib import Path
    from tsgyro_rt._cache import cached_entry
    ready, go, entry, log = map(Path, sys.argv[1:5])
    def build(folder):
        with open(log, "a") as f:
            f.write(f"{os.getpid()}\\n")
        for i in range(20):  # a slow build, written piece by piece
            with open(folder / "data.bin", "ab") as f:
                f.write(bytes([i]) * 10000)
            time.sleep(0.02)
    ready.touch()
    while not go.exists():
        time.sleep(0.001)
    e = cached_entry(entry, build)
    print(len((e / "data.bin").read_bytes()))
""")


def test_cached_entry_builds_once_for_concurrent_processes(tmp_path):
    script = tmp_path / "helper.py"
    script.write_text(_HELPER, encoding="utf-8")
    entry, log = tmp_path / "cache" / "entry", tmp_path / "log.txt"
    runs = _start_together([[sys.executable, str(script), str(entry), str(log)] for _ in range(5)], tmp_path,
                           dict(os.environ))
    for r in runs:
        assert r.returncode == 0, r.stderr
        assert r.stdout.strip() == "200000"  # every process saw the finished entry
    assert len(log.read_text().split()) == 1  # built once; the others waited for the lock
    assert sorted(p.name for p in entry.parent.iterdir()) == ["entry", "entry.lock"]


def test_a_failed_build_leaves_nothing_behind(tmp_path):
    def failing(folder: Path) -> None:
        (folder / "half").write_bytes(b"x")
        raise RuntimeError("compiler crashed")

    with pytest.raises(RuntimeError, match="compiler crashed"):
        cached_entry(tmp_path / "e", failing)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e.lock"]
    entry = cached_entry(tmp_path / "e", lambda folder: (folder / "ok").write_bytes(b"1"))
    assert (entry / "ok").read_bytes() == b"1" and verify_entry(entry)


def test_leftovers_of_an_interrupted_build_are_removed(tmp_path):
    (tmp_path / ".e.tmp-killed").mkdir()
    (tmp_path / ".e.tmp-killed" / "half.so").write_bytes(b"x")
    cached_entry(tmp_path / "e", lambda folder: (folder / "ok").write_bytes(b"1"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e", "e.lock"]


# --------------------------------------------------------------------------------------
# header file names
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ['quote"d.h', "back\\slash.h", "with space.h", "ünïcødé.h",
                                  "it's a \"gains\" \\ header ü.h"])
def test_any_header_file_name_builds(tmp_path, monkeypatch, name):
    from tsgyro_rt._build import compile_with_header
    from tsgyro_rt.controller import Controller

    monkeypatch.setenv("TSGYRO_RT_CACHE", str(tmp_path / "cache"))
    header = tmp_path / name
    # other bytes than the committed header (a comment), so that this is a build of its own
    header.write_bytes(HEADER.read_bytes() + f"/* copy {name!r} */\n".encode())
    mod = compile_with_header(header)
    ref = compile_with_header(HEADER)
    assert mod.__name__ != ref.__name__
    for field in ("h", "ad", "bd", "inv_xmax2"):
        assert getattr(mod.lib.tsg_header_params(), field) == getattr(ref.lib.tsg_header_params(), field)
    a, b = Controller.from_header(header), Controller.from_header(HEADER)
    y, r, v = np.array([0.1, -0.2]), np.array([0.01, 0.02, 0.0, 0.1]), np.zeros(4)
    assert np.array_equal(a.step(y, r, v)[0], b.step(y, r, v)[0])


def test_module_names_carry_the_content_hash(tmp_path, monkeypatch):
    from tsgyro_rt._build import compile_with_header

    monkeypatch.setenv("TSGYRO_RT_CACHE", str(tmp_path / "cache"))
    one, two = tmp_path / "one.h", tmp_path / "two.h"
    one.write_bytes(HEADER.read_bytes() + b"/* one */\n")
    two.write_bytes(HEADER.read_bytes() + b"/* one */\n")
    assert compile_with_header(one).__name__ == compile_with_header(two).__name__  # content, not file name
    two.write_bytes(HEADER.read_bytes() + b"/* two */\n")
    m1, m2 = compile_with_header(one), compile_with_header(two)
    assert m1.__name__ != m2.__name__
    assert m2.__name__.startswith("_tsg_hdr_double_") and len(m2.__name__.rsplit("_", 1)[1]) == 20


def test_make_ffi_refuses_a_name_that_include_cannot_spell(tmp_path):
    from tsgyro_rt._build import make_ffi

    header = tmp_path / 'a"b.h'
    header.write_bytes(HEADER.read_bytes())
    with pytest.raises(ValueError, match="#include cannot spell"):
        make_ffi("double", "_x", header=header)
    copy = tmp_path / "plain.h"
    copy.write_bytes(HEADER.read_bytes())
    make_ffi("double", "_x", header=header, header_copy=copy)  # the copy is what gets included


# --------------------------------------------------------------------------------------
# the Cortex-M4F build cache
# --------------------------------------------------------------------------------------

_CROSS = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from tsgyro_rt.target import cross_build
    ready, go = Path(sys.argv[1]), Path(sys.argv[2])
    ready.touch()
    while not go.exists():
        time.sleep(0.001)
    b = cross_build()
    print(b.elf, b.text_bytes, b.step_text_bytes, b.stack_bytes, b.libm_text_bytes)
""")


def test_concurrent_target_builds_and_a_damaged_image(tmp_path):
    """4 cross builds x 2 trials at once on an empty cache, then ``python -m tsgyro_rt.target`` on a damaged image."""
    from test_target import _need_cross

    _need_cross()
    script = tmp_path / "cross.py"
    script.write_text(_CROSS, encoding="utf-8")
    for t in range(2):
        work = tmp_path / f"trial{t}"
        work.mkdir()
        cache = work / "cache"
        runs = _start_together([[sys.executable, str(script)] for _ in range(4)], work, _env(cache))
        for i, r in enumerate(runs):
            assert r.returncode == 0, f"trial {t} process {i}: rc {r.returncode}\n{r.stderr}"
        assert len({r.stdout for r in runs}) == 1
        entry = Path(runs[0].stdout.split()[0]).parent
        assert entry.parent == cache and entry.name.startswith("target-cortex-m4f-") and verify_entry(entry)
        assert sorted(p.name for p in cache.iterdir()) == [entry.name, entry.name + ".lock"]

    fresh = subprocess.run([sys.executable, "-m", "tsgyro_rt.target", "--steps", "20", "--json",
                            str(tmp_path / "fresh.json")], env=_env(cache), capture_output=True, text=True)
    assert fresh.returncode == 0, fresh.stderr
    elf = entry / "tsg_bench.elf"
    elf.write_bytes(elf.read_bytes()[:1000])  # an interrupted link
    again = subprocess.run([sys.executable, "-m", "tsgyro_rt.target", "--steps", "20", "--json",
                            str(tmp_path / "again.json")], env=_env(cache), capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    rep = json.loads((tmp_path / "again.json").read_text())
    assert rep == json.loads((tmp_path / "fresh.json").read_text()) and rep["host_comparison"]["ok"]
    assert verify_entry(entry) and "worst-case stack of tsg_step" in (entry / "make-output.txt").read_text()
