"""A campaign's files: its pinned inputs, and its output folder (lock, manifest, chunk ledger, chunk files).

Inputs. Every input of a campaign (the campaign file, the scenario, the design, header
and step files) is read once, by the driver, and kept as bytes with its sha256
(:class:`Pinned`). The bytes travel with the campaign to the workers (own pool and
Dask alike), which write them into a private, content-addressed copy in the build
cache (:func:`private_copies`) and read only that: a file edited or missing on disk
during the run changes nothing. Before the report the driver reads the files again
(:func:`changed_inputs`): one that changed is an error naming it.

Output folder ``DIR``:

- ``DIR/.tsgyro-campaign.lock`` is held (``fcntl.flock``) by the process that writes
  into ``DIR``: a second one is refused (:func:`out_lock`);
- ``DIR/inputs/`` holds a copy of the inputs (what ``worst/*.toml`` name, relative);
- ``DIR/manifest.json`` records the campaign's hash, its runs, chunk size, the
  sha256 of every input and the code that computes the rows (``tsgyro_rt``: the
  package version and a hash of the core's C sources and the package's modules);
- ``DIR/chunks.jsonl`` is the chunk ledger: one line per chunk file, appended after
  the file is renamed into place (size, sha256, run range);
- ``DIR/runs/chunk-NNNNNN.parquet`` carry the campaign's hash and their run range in
  their Parquet metadata (:data:`META_KEY`).

:func:`scan_chunks` sorts the files of ``runs/`` into verified chunks, damaged ones
(moved aside and run again) and foreign or extra files (an error naming the file).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

from ._cache import _sha256 as _file_sha
from ._cache import cache_dir, cached_entry
from .errors import TsgError

#: The lock file of an output folder.
LOCK = ".tsgyro-campaign.lock"
#: The chunk ledger of an output folder.
LEDGER = "chunks.jsonl"
#: The folder of the input copies of an output folder.
INPUTS = "inputs"
#: The Parquet schema metadata key of a chunk file.
META_KEY = b"tsgyro_rt.campaign"
#: Largest input file read (the design, header and step files; TOML files have their own limit).
MAX_INPUT_BYTES = 16 * 1024 * 1024
#: The file name of a chunk (its index: 6 ASCII digits or more).
CHUNK_RE = re.compile(r"chunk-([0-9]{6,})\.parquet")
#: Roles of the inputs, in the order of the campaign's hash.
ROLES = ("campaign", "scenario", "design", "header", "step")


@dataclass(frozen=True)
class Pinned:
    """One input as read at the start of a campaign.

    Attributes
    ----------
    role : str
        One of :data:`ROLES`.
    path : str
        The file read (absolute), or ``<built-in NAME>`` for a built-in scenario.
    sha256 : str
    data : bytes
    """

    role: str
    path: str
    sha256: str
    data: bytes

    @property
    def name(self) -> str:
        """The file name of its copies."""
        return Path(self.path).name if not self.path.startswith("<") else f"{self.role}.toml"


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def pin_bytes(role: str, path: str, data: bytes) -> Pinned:
    """An input already read (the campaign or scenario file, as its reader read it)."""
    return Pinned(role, path, _sha(data), data)


def pin_file(role: str, path: Path) -> Pinned:
    """Read an input once (TsgError naming it when it cannot be read or is too large)."""
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_INPUT_BYTES + 1)
    except OSError as exc:
        raise TsgError(f"{path}: cannot read the {role} file: {exc.strerror}") from None
    if len(data) > MAX_INPUT_BYTES:
        raise TsgError(f"{path}: {role} file larger than {MAX_INPUT_BYTES >> 20} MiB; is it the right file?")
    return pin_bytes(role, str(Path(path).resolve()), data)


def combined_sha256(pins: tuple[Pinned, ...]) -> str:
    """The campaign's hash: sha256 of the inputs' sha256 digests, in :data:`ROLES` order."""
    ordered = sorted(pins, key=lambda p: ROLES.index(p.role))
    return hashlib.sha256(b"".join(bytes.fromhex(p.sha256) for p in ordered)).hexdigest()


def private_copies(pins: tuple[Pinned, ...]) -> dict[str, Path]:
    """The design, header and step inputs as files of this machine that nothing else writes: one
    entry of the build cache per file content (built once under its lock, verified on every use).

    Returns
    -------
    dict
        Role -> the path of its copy (roles ``design``, ``header``, ``step`` that the campaign has).
    """
    out: dict[str, Path] = {}
    for p in pins:
        if p.role not in ("design", "header", "step"):
            continue

        def build(folder: Path, pin: Pinned = p) -> None:
            (folder / pin.name).write_bytes(pin.data)

        key = f"{p.sha256[:40]}-{_sha(p.name.encode())[:8]}"  # the content and the file's name
        try:
            entry = cached_entry(cache_dir() / "campaign-inputs" / key, build)
        except OSError as exc:
            raise TsgError(f"{cache_dir()}: cannot write the private copy of {p.path} there ({exc.strerror}); set "
                           "TSGYRO_RT_CACHE to a writable folder") from None
        out[p.role] = entry / p.name
    return out


def changed_inputs(pins: tuple[Pinned, ...]) -> list[str]:
    """The inputs whose file differs now from the bytes pinned (a message per file; [] when none)."""
    changed = []
    for p in pins:
        if p.path.startswith("<"):
            continue
        try:
            now = _sha(Path(p.path).read_bytes())
        except OSError as exc:
            changed.append(f"{p.path} ({p.role} file): cannot be read now ({exc.strerror})")
            continue
        if now != p.sha256:
            changed.append(f"{p.path} ({p.role} file): sha256 {now[:12]}... now, {p.sha256[:12]}... at the start")
    return changed


def copy_inputs(out: Path, pins: tuple[Pinned, ...]) -> dict[str, str]:
    """Write the design, header and step inputs into ``out/inputs/`` (where missing or different).

    Returns
    -------
    dict
        Role -> the copy's path relative to ``out``.
    """
    folder = out / INPUTS
    if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
        raise TsgError(f"{folder}: is a symbolic link or not a folder; the campaign writes its input copies there "
                       "(move it away)")
    rel: dict[str, str] = {}
    used: set[str] = set()
    for p in pins:
        if p.role not in ("design", "header", "step"):
            continue
        name = p.name if p.name not in used else f"{p.role}-{p.name}"
        used.add(name)
        target = folder / name
        if target.is_symlink():
            raise TsgError(f"{target}: is a symbolic link; the campaign writes its input copy there (move it away)")
        if not (target.is_file() and _sha(target.read_bytes()) == p.sha256):
            folder.mkdir(exist_ok=True)
            tmp = target.with_name(f".{name}.part")
            tmp.write_bytes(p.data)
            os.replace(tmp, target)
        rel[p.role] = f"{INPUTS}/{name}"
    return rel


# --------------------------------------------------------------------------------------
# The output folder
# --------------------------------------------------------------------------------------

def check_out_path(out: Path) -> None:
    """Refuse an output folder that cannot be one: an empty name, a dangling symbolic link, a file,
    or a ``runs`` that is not a folder (TsgError naming it)."""
    if str(out) == "" or str(out).strip() == "":
        raise TsgError("--out: empty folder name; give the campaign's output folder")
    if out.is_symlink() and not out.exists():
        raise TsgError(f"{out}: a symbolic link to {os.readlink(out)}, which does not exist; give an existing "
                       "folder or a new name")
    if out.exists() and not out.is_dir():
        raise TsgError(f"{out}: exists and is not a folder; give a folder for the campaign's outputs")
    runs = out / "runs"
    if (runs.exists() or runs.is_symlink()) and not runs.is_dir():
        raise TsgError(f"{runs}: exists and is not a folder (a campaign writes its chunk files there); move it away")


@contextmanager
def out_lock(out: Path) -> Iterator[None]:
    """Hold the lock of an output folder (created if missing) for the block.

    Raises
    ------
    TsgError
        Another process holds it: it is writing a campaign into ``out``.
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no lock
        out.mkdir(parents=True, exist_ok=True)
        yield
        return
    try:
        out.mkdir(parents=True, exist_ok=True)
        fh = open(out / LOCK, "a+b")
    except OSError as exc:
        raise TsgError(f"{out}: cannot create the output folder or its lock: {exc.strerror}") from None
    with fh:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise TsgError(f"{out}: another campaign is writing into this folder (it holds {out / LOCK}); wait "
                           "for it to finish, or give another --out") from None
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def is_empty(out: Path) -> bool:
    """Whether an output folder holds nothing but its lock and the run folders ``campaign --only`` writes
    (``runN/`` holding its ``metrics.json``), so that a campaign may start there."""
    return not out.exists() or all(p.name == LOCK or _only_run(p) for p in out.iterdir())


def _only_run(p: Path) -> bool:
    """Whether ``p`` is a run folder of ``campaign --only`` (``runN/`` with its metrics.json)."""
    return re.fullmatch(r"run[0-9]+", p.name) is not None and p.is_dir() and not p.is_symlink() \
        and (p / "metrics.json").is_file()


def manifest(name: str, source: str, sha256: str, runs: int, chunk: int, pins: tuple[Pinned, ...],
             build: dict[str, str] | None = None) -> dict[str, Any]:
    """The content of manifest.json (format 2); ``build``: the code that computes the rows
    (``{"version", "build"}``, recorded as ``tsgyro_rt``)."""
    return {"format": 2, "name": name, "campaign": source, "sha256": sha256, "runs": runs, "chunk": chunk,
            "chunks": -(-runs // chunk), "ledger": LEDGER,
            "inputs": [{"role": p.role, "path": p.path, "sha256": p.sha256, "size": len(p.data)} for p in pins],
            **({"tsgyro_rt": build} if build is not None else {})}


def check_build(mpath: Path, man: dict[str, Any], build: dict[str, str], out: Path) -> None:
    """Refuse a manifest written by another tsgyro-rt version or core build (TsgError naming both)."""
    was = man.get("tsgyro_rt")
    if was == build:
        return
    what = (f"tsgyro-rt {was.get('version')} (core build {was.get('build')})" if isinstance(was, dict)
            else "a tsgyro-rt that recorded no version")
    raise TsgError(f"{mpath}: the campaign in {out} was written by {what}, this is tsgyro-rt {build['version']} "
                   f"(core build {build['build']}); its rows would mix two code versions: start anew in another "
                   "--out, or finish it with the version that started it")


def check_inputs(mpath: Path, man: dict[str, Any], pins: tuple[Pinned, ...], out: Path) -> None:
    """Refuse inputs whose sha256 differs from the manifest's (TsgError naming the file)."""
    recorded = {i.get("role"): i for i in man.get("inputs", []) if isinstance(i, dict)}
    for p in pins:
        was = recorded.get(p.role)
        if was is None or was.get("sha256") != p.sha256:
            what = "is not in it" if was is None else f"had sha256 {str(was.get('sha256'))[:12]}..."
            raise TsgError(f"{p.path}: the {p.role} file changed since the campaign in {out} started (sha256 "
                           f"differs from {mpath}'s: it {what}, the file has {p.sha256[:12]}...); restore it, or "
                           "start anew in another --out")


def chunk_meta(sha256: str, runs_total: int, chunk: int, index: int, first: int, last: int,
               build: dict[str, str] | None = None) -> dict[str, Any]:
    """The Parquet metadata of a chunk file: whose chunk it is, which runs it holds and (``build``) the code
    that computed them."""
    return {"campaign": sha256, "runs_total": runs_total, "chunk_size": chunk, "chunk": index, "runs": [first, last],
            **({"tsgyro_rt": build} if build is not None else {})}


def write_chunk_file(out: Path, index: int, table: Any, meta: dict[str, Any]) -> None:
    """Write a chunk's table (with its metadata) to a temporary name, rename it into place, then append
    its size and sha256 to the ledger (so a file without its ledger line is one that is not verified)."""
    import pyarrow.parquet as pq
    import uuid

    target = out / "runs" / f"chunk-{index:06d}.parquet"
    tmp = target.with_name(f".{target.name}.{uuid.uuid4().hex[:8]}.tmp")  # '.' files are not in the dataset
    try:
        pq.write_table(table.replace_schema_metadata({META_KEY: json.dumps(meta)}), tmp)
        digest = _file_sha(tmp)
        size = tmp.stat().st_size
        os.replace(tmp, target)
    finally:
        if tmp.exists():
            tmp.unlink()
    line = json.dumps({"file": target.name, "size": size, "sha256": digest, **meta}) + "\n"
    with open(out / LEDGER, "a", encoding="utf-8") as fh:
        fh.write(line)
        fh.flush()


def _ledger(out: Path, sha256: str) -> dict[str, dict[str, Any]]:
    """The ledger's last line per file of this campaign (a torn or foreign line is ignored)."""
    entries: dict[str, dict[str, Any]] = {}
    try:
        text = (out / LEDGER).read_text(encoding="utf-8", errors="replace")
    except OSError:
        return entries
    for line in text.splitlines():
        try:
            e = json.loads(line)
        except ValueError:
            continue
        if isinstance(e, dict) and e.get("sha256") and e.get("file") and e.get("campaign") == sha256:
            entries[str(e["file"])] = e
    return entries


def _file_campaign(path: Path) -> dict[str, Any] | None:
    """The campaign metadata of a Parquet file (None: not a readable Parquet file or without it)."""
    try:
        import pyarrow.parquet as pq

        md = pq.read_schema(path).metadata or {}
        meta = json.loads(md[META_KEY]) if META_KEY in md else None
    except Exception:  # noqa: BLE001 - any unreadable file is "not a chunk file we can read"
        return None
    return meta if isinstance(meta, dict) else None


def scan_chunks(out: Path, sha256: str, runs_total: int, chunk: int, move_damaged: bool,
                build: dict[str, str] | None = None) -> tuple[dict[int, Path], list[str]]:
    """Sort the files of ``out/runs`` (see the module docstring).

    Parameters
    ----------
    out : Path
    sha256 : str
        The campaign's hash.
    runs_total, chunk : int
        The campaign's runs and its chunk size (the chunk files' run ranges follow).
    move_damaged : bool
        Move a damaged chunk file aside (``.chunk-NNNNNN.parquet.damaged``), to be run again.
    build : dict, optional
        The code's identity (:func:`chunk_meta`): a chunk file of another one is not this campaign's.
        None: not compared.

    Returns
    -------
    good : dict
        Chunk index -> its verified file.
    damaged : list of str
        A message per damaged file (truncated, empty, not Parquet, its sha256 not the
        ledger's, or no ledger line: written when the campaign was stopped).

    Raises
    ------
    TsgError
        A file that is not a chunk of this campaign (another name, an index past the
        last chunk, another campaign's hash or run range): it is named.
    """
    folder = out / "runs"
    nchunks = -(-runs_total // chunk)
    ledger = _ledger(out, sha256)
    good: dict[int, Path] = {}
    damaged: list[str] = []
    for path in sorted(folder.iterdir()) if folder.is_dir() else []:
        if path.name.startswith("."):
            if re.fullmatch(r"\.chunk-[0-9]+\.parquet\.[0-9a-f]+\.tmp", path.name):
                path.unlink(missing_ok=True)  # a write that was stopped
            continue
        m = CHUNK_RE.fullmatch(path.name)
        if m is None or not path.is_file():
            raise TsgError(f"{path}: not a chunk file of this campaign (runs/ holds only its chunk-NNNNNN.parquet "
                           "files); move it away")
        index = int(m.group(1))
        if index >= nchunks:
            raise TsgError(f"{path}: an extra chunk file (the campaign has {nchunks} chunks, 0 to {nchunks - 1}); "
                           "is it of another campaign? move it away")
        first, last = index * chunk, min(runs_total, (index + 1) * chunk) - 1
        want = chunk_meta(sha256, runs_total, chunk, index, first, last, build)
        e = ledger.get(path.name)
        if e is not None and e.get("size") == path.stat().st_size and e.get("runs") == [first, last] \
                and _file_sha(path) == e["sha256"]:
            good[index] = path
            continue
        meta = _file_campaign(path)
        if meta is not None and build is None:
            meta.pop("tsgyro_rt", None)
        if meta is not None and meta != want:
            raise TsgError(f"{path}: a chunk file of another campaign or chunk (its metadata: runs "
                           f"{meta.get('runs')}, campaign sha256 {str(meta.get('campaign'))[:12]}...; this chunk has runs "
                           f"[{first}, {last}], sha256 {sha256[:12]}...); move it away")
        why = ("not a readable Parquet chunk (truncated, empty or not Parquet)" if meta is None else
               "its sha256 or size differs from the ledger's" if e is not None else
               "no ledger line (written as the campaign was stopped)")
        damaged.append(f"{path}: {why}; its runs {first}..{last} run again")
        if move_damaged:
            os.replace(path, path.with_name(f".{path.name}.damaged"))
    return good, damaged


__all__ = ["LOCK", "LEDGER", "INPUTS", "META_KEY", "MAX_INPUT_BYTES", "ROLES", "Pinned", "pin_bytes", "pin_file",
           "combined_sha256", "private_copies", "changed_inputs", "copy_inputs", "check_out_path", "out_lock",
           "is_empty", "manifest", "check_build", "check_inputs", "chunk_meta", "write_chunk_file", "scan_chunks"]
