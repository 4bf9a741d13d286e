"""Campaigns pinned to their inputs, chunk files pinned to their campaign, and a folder that can move (issue 20)."""

from __future__ import annotations

import hashlib
import json
import shutil
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pyarrow")
from tsgyro_rt import campaign  # noqa: E402
from tsgyro_rt.cli import main  # noqa: E402
from tsgyro_rt.errors import TsgError  # noqa: E402

GAINS = Path(__file__).resolve().parents[1] / "gains"
TIMING = set(campaign.TIMING_COLUMNS)


def _inputs(tmp_path: Path, runs: int = 3) -> Path:
    """A campaign on a scenario of copies of paper case 1's design, header and step (3 chunks of 2 runs)."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("paper_case1.toml", "paper_case1.h", "paper_case1_step.c"):
        shutil.copy(GAINS / name, src / name)
    (src / "s.toml").write_text('name = "s"\ndesign = "paper_case1.toml"\nheader = "paper_case1.h"\n'
                                'step = "paper_case1_step.c"\nduration = 0.002\n', encoding="utf-8")
    f = src / "c.toml"
    f.write_text(f'name = "p"\nscenario = "s.toml"\nruns = {runs}\nseed = 3\nchunk = 2\n'
                 '[vary]\n"plant_uncertainty.c1" = { normal = [0.0, 0.05] }\n"x0" = { uniform = [-0.01, 0.01] }\n'
                 '[grid]\n"plant_uncertainty.c2" = [-0.1, 0.1]\n', encoding="utf-8")
    return f


def _rows(out: Path) -> dict:
    import pyarrow.dataset as ds

    t = ds.dataset(out / "runs", format="parquet").to_table().sort_by("run").to_pydict()
    return {k: v for k, v in t.items() if k not in TIMING}


class _Meddling:
    """One thread; before chunk ``at`` runs, ``act()`` is called (an edit of an input, a file removed...)."""

    def __init__(self, at: int, act, undo=None) -> None:  # type: ignore[no-untyped-def]
        self.pool = ThreadPoolExecutor(max_workers=1)
        self.at, self.act, self.undo = at, act, undo
        self._max_workers = 1

    def submit(self, fn, camp, chunk, index):  # type: ignore[no-untyped-def]
        def task():  # type: ignore[no-untyped-def]
            if index == self.at:
                self.act()
            try:
                return fn(camp, chunk, index)
            finally:
                if index == self.at and self.undo is not None:
                    self.undo()
        return self.pool.submit(task)


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    tmp = tmp_path_factory.mktemp("pinned")
    f = _inputs(tmp)
    res = campaign.run_campaign(f, tmp / "ref", executor=ThreadPoolExecutor(1), plots=False)
    return f, res


# --------------------------------------------------------------------------------------
# inputs read once
# --------------------------------------------------------------------------------------

def test_a_design_edited_during_the_run_changes_no_row_and_is_an_error_naming_it(reference, tmp_path):
    """Before: the chunks after the edit ran the edited plant, the report said all passed, exit 0."""
    _, ref = reference
    f = _inputs(tmp_path)
    design = f.parent / "paper_case1.toml"
    text = design.read_text(encoding="utf-8")

    def edit() -> None:
        design.write_text(text.replace("kxx = 80.98", "kxx = 90.0"), encoding="utf-8")

    out = tmp_path / "out"
    with pytest.raises(TsgError, match=r"paper_case1\.toml \(design file\).*changed during the campaign"):
        campaign.run_campaign(f, out, executor=_Meddling(1, edit), plots=False)
    assert _rows(out) == _rows(ref.out)  # every row ran the design as read at the start
    assert not (out / "summary.json").exists()
    design.write_text(text, encoding="utf-8")  # restored: --resume writes the report, running nothing again
    res = campaign.run_campaign(f, out, executor=_Meddling(-1, lambda: None), resume=True, plots=False)
    assert res.summary["runs"] == 6 and res.summary["failed_chunks"] == []


def test_a_design_missing_for_a_while_poisons_no_run(reference, tmp_path):
    """Before: the chunk that ran while the file was away was all 'invalid samples', for good."""
    _, ref = reference
    f = _inputs(tmp_path)
    design = f.parent / "paper_case1.toml"
    aside = f.parent / "away.toml"
    ex = _Meddling(1, lambda: design.rename(aside), lambda: aside.rename(design))
    res = campaign.run_campaign(f, tmp_path / "out", executor=ex, plots=False)
    assert res.summary["errors"] == 0 and _rows(res.out) == _rows(ref.out)


def test_the_manifest_records_each_input_and_resume_names_the_one_that_changed(reference, tmp_path, capsys):
    f = _inputs(tmp_path)
    out = tmp_path / "out"
    assert main(["campaign", str(f), "--out", str(out), "--workers", "1", "--no-plots"]) == 0
    man = json.loads((out / "manifest.json").read_text())
    got = {i["role"]: (Path(i["path"]).name, i["sha256"]) for i in man["inputs"]}
    for role, name in (("campaign", "c.toml"), ("scenario", "s.toml"), ("design", "paper_case1.toml"),
                       ("header", "paper_case1.h"), ("step", "paper_case1_step.c")):
        assert got[role] == (name, hashlib.sha256((f.parent / name).read_bytes()).hexdigest())
    with (f.parent / "paper_case1_step.c").open("a", encoding="utf-8") as fh:
        fh.write("\n/* edited */\n")
    capsys.readouterr()
    assert main(["campaign", str(f), "--out", str(out), "--resume", "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert f"{(f.parent / 'paper_case1_step.c').resolve()}: the step file changed" in err and "manifest.json" in err


def test_a_chunk_reads_no_input_file_from_disk(reference, tmp_path, monkeypatch):
    """The worker runs on the bytes it was sent (private copies), not on the user's files."""
    f = _inputs(tmp_path)
    camp = campaign.load_campaign(f)
    for p in f.parent.iterdir():
        p.unlink()
    rows = campaign.run_chunk(camp, 2, 1)
    assert [r["error"] for r in rows] == [None, None]


# --------------------------------------------------------------------------------------
# chunk files
# --------------------------------------------------------------------------------------

def test_every_chunk_file_carries_the_campaigns_hash_and_run_range(reference):
    import pyarrow.parquet as pq

    f, res = reference
    camp = campaign.load_campaign(f)
    for i in range(3):
        meta = json.loads(pq.read_schema(campaign.chunk_path(res.out, i)).metadata[b"tsgyro_rt.campaign"])
        assert meta == {"campaign": camp.sha256, "runs_total": 6, "chunk_size": 2, "chunk": i,
                        "runs": [2 * i, 2 * i + 1], "tsgyro_rt": campaign.build_identity()}
    ledger = [json.loads(x) for x in (res.out / "chunks.jsonl").read_text().splitlines()]
    assert sorted(e["file"] for e in ledger) == [f"chunk-00000{i}.parquet" for i in range(3)]
    for e in ledger:
        p = res.out / "runs" / e["file"]
        assert e["size"] == p.stat().st_size and e["sha256"] == hashlib.sha256(p.read_bytes()).hexdigest()


def _copy_run(ref: Path, tmp_path: Path) -> Path:
    out = tmp_path / "out"
    shutil.copytree(ref, out)
    return out


@pytest.mark.parametrize("how", ["foreign", "extra", "stray"])
def test_a_chunk_file_that_is_not_this_campaigns_is_an_error_naming_it(reference, tmp_path, capsys, how):
    """Before: read unchecked ('runs completed 8 of 6', duplicated runs in the yield)."""
    f, ref = reference
    out = _copy_run(ref.out, tmp_path)
    if how == "foreign":  # another campaign's chunk 1 (another seed) in place of ours
        g = f.parent / "other.toml"
        g.write_text(f.read_text().replace("seed = 3", "seed = 4"), encoding="utf-8")
        other = campaign.run_campaign(g, tmp_path / "other", executor=ThreadPoolExecutor(1), plots=False)
        bad = campaign.chunk_path(out, 1)
        shutil.copy(campaign.chunk_path(other.out, 1), bad)
    elif how == "extra":
        bad = campaign.chunk_path(out, 3)
        shutil.copy(campaign.chunk_path(out, 0), bad)
    else:
        bad = out / "runs" / "chunk-000001 (copy).parquet"
        shutil.copy(campaign.chunk_path(out, 1), bad)
    assert main(["campaign", str(f), "--out", str(out), "--resume", "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"tsgyro-rt: error: {bad}: ") and err.count("\n") == 1


def _damage(p: Path, how: str) -> None:
    data = p.read_bytes()
    if how == "truncated":
        p.write_bytes(data[: len(data) // 2])
    elif how == "empty":
        p.write_bytes(b"")
    elif how == "not parquet":
        p.write_text("hello\n", encoding="utf-8")
    else:  # one byte flipped in the middle (a data page)
        i = len(data) // 3
        p.write_bytes(data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1:])


@pytest.mark.parametrize("how", ["truncated", "empty", "not parquet", "flipped"])
def test_resume_names_a_damaged_chunk_and_runs_it_again(reference, tmp_path, capsys, how):
    """Before: an ArrowInvalid traceback or an error without a file name, and the chunk never ran again."""
    f, ref = reference
    out = _copy_run(ref.out, tmp_path)
    bad = campaign.chunk_path(out, 1)
    _damage(bad, how)
    (out / "summary.json").unlink()
    assert main(["campaign", str(f), "--out", str(out), "--resume", "--workers", "1", "--no-plots"]) == 0
    err = capsys.readouterr().err
    assert f"{bad}: " in err and "run again" in err
    assert _rows(out) == _rows(ref.out)
    assert json.loads((out / "summary.json").read_text())["runs"] == 6


def test_a_chunk_written_but_not_in_the_ledger_is_run_again(reference, tmp_path, capsys):
    """A campaign stopped between the rename of a chunk file and its ledger line."""
    f, ref = reference
    out = _copy_run(ref.out, tmp_path)
    lines = (out / "chunks.jsonl").read_text().splitlines()
    (out / "chunks.jsonl").write_text("\n".join(x for x in lines if "chunk-000002" not in x) + "\n{torn",
                                      encoding="utf-8")
    assert main(["campaign", str(f), "--out", str(out), "--resume", "--workers", "1", "--no-plots"]) == 0
    assert "chunk-000002.parquet: no ledger line" in capsys.readouterr().err
    assert _rows(out) == _rows(ref.out)


# --------------------------------------------------------------------------------------
# a folder that can be handed on
# --------------------------------------------------------------------------------------

def test_worst_runs_reproduce_with_sil_after_the_folder_moved(reference, tmp_path, capsys):
    """Before: worst/*.toml named the absolute paths of the inputs, gone with the checkout."""
    f = _inputs(tmp_path)
    res = campaign.run_campaign(f, tmp_path / "out", executor=ThreadPoolExecutor(1), plots=False)
    rows = _rows(res.out)
    moved = tmp_path / "elsewhere" / "handed_on"
    moved.parent.mkdir()
    shutil.move(str(res.out), moved)
    shutil.rmtree(f.parent)  # the inputs are gone from where they were
    worst = sorted(moved.glob("worst/*.toml"))
    assert worst and 'design = "../inputs/paper_case1.toml"' in worst[0].read_text()
    r = int(worst[0].stem[3:])
    assert main(["sil", str(worst[0]), "--out", str(tmp_path / "sil"), "--no-plots"]) == 0
    m = json.loads((tmp_path / "sil" / "metrics.json").read_text())
    tr = np.load(tmp_path / "sil" / "traces.npz")
    E = np.abs(tr["X_r"] - tr["X"])  # [spec] after = 0: the whole run
    assert [rows[f"true_error_max[{j}]"][r] for j in range(4)] == E.max(axis=0).tolist()
    assert [rows[f"control_rms[{j}]"][r] for j in range(4)] == m["control"]["rms"]
