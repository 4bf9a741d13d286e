"""The one TOML reader (tsgyro_rt._toml) of design, scenario and campaign files, through the CLI:
a byte-order mark, text that is not UTF-8, a device or FIFO, a value nested ~500 levels deep."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tsgyro_rt.cli import main

from conftest import GAINS

COMMANDS = ("synth", "sil", "campaign")
WHAT = {"synth": "design file", "sil": "scenario file", "campaign": "campaign file"}


def one_line_error(capsys) -> str:
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tsgyro-rt: error: ") and "Traceback" not in cap.err, cap.err
    return lines[0]


def run_cli(*argv: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "python"))
    return subprocess.run([sys.executable, "-m", "tsgyro_rt.cli", *argv], capture_output=True, text=True, env=env,
                          stdin=subprocess.DEVNULL, timeout=120)


def argv(cmd: str, f: Path, tmp_path: Path) -> list[str]:
    return [cmd, str(f)] + (["--out", str(tmp_path / "o")] if cmd != "synth" else [])


@pytest.mark.parametrize("cmd", COMMANDS)
def test_a_byte_order_mark_is_named(tmp_path, capsys, cmd):
    f = tmp_path / "f.toml"
    f.write_bytes(b"\xef\xbb\xbfname = \"x\"\n")
    assert main(argv(cmd, f, tmp_path)) == 2
    err = one_line_error(capsys)
    assert f"{f}: {WHAT[cmd]} starts with a UTF-8 byte-order mark (BOM)" in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("cmd", COMMANDS)
def test_text_that_is_not_utf8_is_named(tmp_path, capsys, cmd):
    f = tmp_path / "f.toml"
    f.write_bytes(b"name = \"caf\xe9\"\n")
    assert main(argv(cmd, f, tmp_path)) == 2
    assert f"{f}: {WHAT[cmd]} is not UTF-8 text (invalid continuation byte at byte 11)" in one_line_error(capsys)


@pytest.mark.parametrize("depth", [500, 150])
@pytest.mark.parametrize("cmd", COMMANDS)
def test_a_value_nested_deep_is_one_line(tmp_path, capsys, cmd, depth):
    """500 levels: tomllib's RecursionError (a traceback before); 150: parsed, then refused before any check."""
    f = tmp_path / "f.toml"
    f.write_text('name = "x"\nx = ' + "[" * depth + "]" * depth + "\n")
    assert main(argv(cmd, f, tmp_path)) == 2
    err = one_line_error(capsys)
    assert f"{f}: " in err and "nested too deep" in err and "at most 100 levels" in err, err


def test_a_nested_value_at_the_limit_reaches_the_key_checks(tmp_path, capsys):
    f = tmp_path / "f.toml"
    f.write_text('x = ' + "[" * 99 + "]" * 99 + "\n")
    assert main(["synth", str(f)]) == 2
    assert "nested too deep" not in one_line_error(capsys)


@pytest.mark.parametrize("cmd", COMMANDS)
def test_a_device_or_fifo_is_refused_without_reading(tmp_path, cmd):
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    for path in ("/dev/zero", str(fifo)):
        p = run_cli(*argv(cmd, Path(path), tmp_path))
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
        assert f"{path}: cannot read {WHAT[cmd]}: not a regular file (a FIFO, socket or device)" in lines[0]


@pytest.mark.parametrize("key", ["design", "header", "step"])
def test_a_scenario_naming_a_device_says_so(tmp_path, capsys, key):
    files = {"design": GAINS / "paper_case1.toml", "header": GAINS / "paper_case1.h",
             "step": GAINS / "paper_case1_step.c", key: Path("/dev/zero")}
    f = tmp_path / "s.toml"
    f.write_text("".join(f'{k} = "{v}"\n' for k, v in files.items()))
    assert main(["sil", str(f), "--out", str(tmp_path / "o"), "--no-plots"]) == 2
    assert f"{key}: {key} file /dev/zero is not a regular file" in one_line_error(capsys)


def test_a_header_on_a_device_is_refused_without_reading(tmp_path):
    from tsgyro_rt.errors import InputError
    from tsgyro_rt.export import read_header

    with pytest.raises(InputError, match=r"/dev/zero: cannot read header: not a regular file"):
        read_header("/dev/zero")


def test_every_toml_format_goes_through_the_one_reader():
    """No module parses TOML but tsgyro_rt._toml (design, scenario and campaign files)."""
    pkg = Path(__file__).resolve().parents[1] / "python" / "tsgyro_rt"
    import re

    users = sorted(p.name for p in pkg.glob("*.py")
                   if re.search(r"import tomllib|tomllib\.load", p.read_text(encoding="utf-8")))
    assert users == ["_toml.py"], users


def test_the_too_deep_message_names_a_short_key_path(tmp_path):
    from tsgyro_rt._toml import loads_toml
    from tsgyro_rt.errors import DesignError

    with pytest.raises(DesignError) as exc:
        loads_toml(".".join(["a"] * 150) + " = 1\n", "f.toml")
    msg = str(exc.value)
    assert msg.startswith("f.toml: a.a.a... is nested too deep; ") and len(msg) < 120, msg
