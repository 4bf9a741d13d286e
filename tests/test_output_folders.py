"""`vectors --out DIR` overwrites only the files an earlier vectors run wrote (second hostile review, finding 2):
a file of the user's under an output's name, or a link, is refused before anything is written."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from tsgyro_rt._files import file_record
from tsgyro_rt.cli import main

from conftest import GAINS

DESIGN = str(Path(__file__).resolve().parents[1] / "gains" / "paper_case1.toml")


def _vectors(out: Path, steps: int = 20) -> int:
    return main(["vectors", "--design", DESIGN, "--out", str(out), "--steps", str(steps)])


@pytest.mark.parametrize("name", ["paper_case1.h", "tsg_vectors.c"])
def test_vectors_refuses_a_users_file_by_an_outputs_name(tmp_path, capsys, name):
    out = tmp_path / "vu"
    out.mkdir()
    (out / name).write_text("tuned\n")
    assert _vectors(out) == 2
    err = capsys.readouterr().err
    assert f"{out / name}: is not a file of an earlier run" in err
    assert (out / name).read_text() == "tuned\n" and sorted(p.name for p in out.iterdir()) == [name]


def test_vectors_never_writes_through_a_link(tmp_path, capsys):
    outside = tmp_path / "outside.h"
    outside.write_text("mine\n")
    out = tmp_path / "vs"
    out.mkdir()
    (out / "paper_case1.h").symlink_to("../outside.h")
    assert _vectors(out) == 2
    assert "(a symbolic link)" in capsys.readouterr().err
    assert outside.read_text() == "mine\n" and (out / "paper_case1.h").is_symlink()


def test_vectors_rewrites_its_own_files_and_keeps_the_others(tmp_path, capsys):
    out = tmp_path / "vn"
    assert _vectors(out) == 0
    files = json.loads((out / "vectors.json").read_text())["files"]
    assert sorted(files) == ["paper_case1.h", "tsg_vectors.c"]
    assert all(files[n] == file_record(out / n) for n in files)
    (out / "replay").write_bytes(b"built")  # the replay program the printed command builds
    assert _vectors(out, steps=30) == 0  # another run over an earlier run's unchanged files
    assert (out / "replay").read_bytes() == b"built" and "30 golden vectors" in capsys.readouterr().out
    with (out / "tsg_vectors.c").open("a") as fh:  # edited since: the user's now
        fh.write("/* my change */\n")
    assert _vectors(out) == 2
    assert "tsg_vectors.c: is not a file of an earlier run" in capsys.readouterr().err
    assert (out / "tsg_vectors.c").read_text().endswith("/* my change */\n")


@pytest.mark.parametrize("target", [False, True])
def test_bench_json_cannot_overwrite_the_step_it_compiles(tmp_path, target):
    """Third review: ``bench --specialized --json <the step file>`` replaced the C source with the JSON, exit 0."""
    for name in ("paper_case1.h", "paper_case1_step.c"):
        shutil.copy(GAINS / name, tmp_path / name)
    step = tmp_path / "paper_case1_step.c"
    before = step.read_bytes()
    extra = ["--target", "cortex-m4f", "--steps", "1000"] if target else ["--steps", "100", "--trace-steps", "100"]
    rc = main(["bench", "--header", str(tmp_path / "paper_case1.h"), "--specialized", *extra, "--json", str(step)])
    assert rc == 2 and step.read_bytes() == before
