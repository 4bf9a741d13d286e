"""The cache of run-time builds: one folder per build key, built once, verified on every use.

Both caches of the package use :func:`cached_entry`: the cffi modules of
:func:`tsgyro_rt._build.compile_with_header` and the Cortex-M4F builds of
:func:`tsgyro_rt.target.cross_build`. An entry ``CACHE/NAME/`` is

- built under a per-key lock (``CACHE/NAME.lock``, ``fcntl.flock``) so that
  concurrent processes build it once: the others wait, then find it finished;
- built in a private temporary folder ``CACHE/.NAME.tmp-*`` and renamed into place
  in one ``os.replace``, so no process ever sees a half-written entry;
- sealed by a manifest (:data:`MANIFEST`: size and sha256 of every file), written
  last, and checked before each use: an entry that fails the check (a truncated or
  corrupted file, a missing manifest, an entry of an older version) is rebuilt.

Where ``fcntl`` is missing (Windows) there is no lock: concurrent processes may each
build, and the first rename wins; the others discard their copy and use it.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

__all__ = ["MANIFEST", "cache_dir", "cached_entry", "verify_entry"]

#: Name of the manifest file of an entry.
MANIFEST = "tsgyro-rt-entry.json"
_FORMAT = 1


def cache_dir() -> Path:
    """Where run-time builds are cached: ``$TSGYRO_RT_CACHE`` or ``~/.cache/tsgyro-rt``."""
    env = os.environ.get("TSGYRO_RT_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "tsgyro-rt"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _files(folder: Path) -> list[Path]:
    """Regular files below a folder, the manifest excluded, sorted."""
    return sorted(p for p in folder.rglob("*") if p.is_file() and p.name != MANIFEST)


def _write_manifest(folder: Path) -> None:
    files = {p.relative_to(folder).as_posix(): {"size": p.stat().st_size, "sha256": _sha256(p)}
             for p in _files(folder)}
    tmp = folder / (MANIFEST + ".part")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump({"format": _FORMAT, "files": files}, f, indent=1, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, folder / MANIFEST)


def verify_entry(entry: Path) -> bool:
    """Whether a cache entry is complete: its manifest reads and every file it lists has its size and sha256.

    Parameters
    ----------
    entry : Path
        The entry's folder.

    Returns
    -------
    bool
        False for a missing entry, a missing or unreadable manifest, or any file
        missing, of another size or with another hash.
    """
    try:
        with open(entry / MANIFEST, encoding="utf-8") as f:
            manifest = json.load(f)
        files = manifest["files"]
        if manifest.get("format") != _FORMAT or not isinstance(files, dict) or not files:
            return False
        for rel, want in files.items():
            path = entry / rel
            if path.stat().st_size != want["size"] or _sha256(path) != want["sha256"]:
                return False
    except (OSError, ValueError, KeyError, TypeError):
        return False
    return True


@contextmanager
def _locked(lock_path: Path) -> Iterator[bool]:
    """Hold an exclusive lock on ``lock_path`` (created if missing); yields whether a lock is held."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: rely on the atomic rename alone
        yield False
        return
    with open(lock_path, "a+b") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield True
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def _discard(path: Path) -> None:
    """Remove a folder (or file) that no other process uses: first renamed aside, then deleted."""
    if not (path.exists() or path.is_symlink()):
        return
    aside = Path(tempfile.mkdtemp(prefix=f".{path.name}.old-", dir=path.parent))
    os.replace(path, aside / path.name)
    shutil.rmtree(aside, ignore_errors=True)


def cached_entry(entry: Path, build: Callable[[Path], None]) -> Path:
    """A verified cache entry, built first if it is missing or fails :func:`verify_entry`.

    Parameters
    ----------
    entry : Path
        The entry's folder, ``CACHE/NAME`` (its name carries the build key).
    build : callable
        ``build(folder)`` writes the entry's files into ``folder``, an empty private
        folder beside ``entry`` (same file system); it raises to abort, and nothing
        is then left behind.

    Returns
    -------
    Path
        ``entry``, complete and verified.
    """
    if verify_entry(entry):
        return entry
    entry.parent.mkdir(parents=True, exist_ok=True)
    with _locked(entry.parent / f"{entry.name}.lock") as locked:
        if verify_entry(entry):  # built by the process that held the lock before us
            return entry
        if locked:  # builds happen under the lock only: these are leftovers of interrupted ones
            for old in entry.parent.glob(f".{entry.name}.tmp-*"):
                shutil.rmtree(old, ignore_errors=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{entry.name}.tmp-", dir=entry.parent))
        try:
            build(tmp)
            _write_manifest(tmp)
            os.chmod(tmp, 0o755)  # mkdtemp's 0o700 would hide the entry from a cache shared by several users
            _discard(entry)  # a damaged entry (or one of another format)
            try:
                os.replace(tmp, entry)
            except OSError:
                if not verify_entry(entry):  # without a lock, another process may have won the rename
                    raise
                shutil.rmtree(tmp, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    return entry
