"""File transactions: outputs checked before a command computes anything, written under
temporary names and renamed into place together (all or nothing), a folder of outputs
replaced as a whole, and strict JSON text.

Every failure to write (a full disk, a folder that is not writable...) is an
:class:`~tsgyro_rt.errors.InputError` that names the file it was writing, and leaves no
half-written file behind. :mod:`tsgyro_rt.export` re-exports these names.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import stat
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any, Iterable, Iterator

from .errors import InputError


def json_text(obj: Any, indent: int | None = 1, sort_keys: bool = False) -> str:
    """``obj`` as strict JSON text (RFC 8259), with a trailing newline.

    ``json.dumps`` writes ``Infinity`` and ``NaN``, which strict parsers reject. Every
    non-finite number is written as ``null`` instead, and the top-level key
    ``"nonfinite"`` (added only when there is one) lists where they were, as key paths
    such as ``"s.max_abs_after[2]"`` (see docs/cli.md).

    Parameters
    ----------
    obj : dict or other JSON-ready data
        numpy scalars are not accepted (convert them first).
    indent : int or None
    sort_keys : bool

    Returns
    -------
    str
    """
    where: list[str] = []

    def clean(v: Any, path: str) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            where.append(path or "(value)")
            return None
        if isinstance(v, dict):
            return {k: clean(x, f"{path}.{k}" if path else str(k)) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x, f"{path}[{i}]") for i, x in enumerate(v)]
        return v

    out = clean(obj, "")
    if where and isinstance(out, dict):
        out["nonfinite"] = where
    return json.dumps(out, indent=indent, sort_keys=sort_keys, allow_nan=False) + "\n"


def read_regular_file(path: Path, what: str, limit: int, error: type[Exception] = InputError) -> bytes:
    """The bytes of an input file, read once: a regular file of at most ``limit`` bytes.

    The file's type is checked on the open file (opened without blocking): a folder, a
    FIFO or a device such as ``/dev/zero`` is refused before anything is read from it.

    Parameters
    ----------
    path : Path
    what : str
        ``"design file"``, ``"header"``..., for the messages.
    limit : int
        Largest size accepted.
    error : exception class
        Raised with a message naming the file (a :class:`~tsgyro_rt.errors.TsgError`).

    Returns
    -------
    bytes
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise error(f"{path}: cannot read {what}: {exc.strerror}") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            kind = "a folder" if stat.S_ISDIR(mode) else "a FIFO, socket or device"
            raise error(f"{path}: cannot read {what}: not a regular file ({kind})")
        with os.fdopen(fd, "rb", closefd=False) as fh:
            raw = fh.read(limit + 1)
    except OSError as exc:
        raise error(f"{path}: cannot read {what}: {exc.strerror}") from None
    finally:
        os.close(fd)
    if len(raw) > limit:
        raise error(f"{path}: {what} larger than {limit / (1 << 20):g} MiB; is it the right file?")
    return raw


#: Largest input file hashed by :func:`file_hashes` (designs, headers and generated steps are far smaller).
MAX_INPUT_BYTES = 64 << 20


def file_hashes(paths: Iterable[str | Path | None]) -> dict[Path, str]:
    """sha256 of each input file (None entries skipped), to check with :func:`check_unchanged` once they are used."""
    import hashlib

    return {Path(p): hashlib.sha256(read_regular_file(Path(p), "input file", MAX_INPUT_BYTES)).hexdigest()
            for p in paths if p is not None}


def check_unchanged(hashes: dict[Path, str]) -> None:
    """Refuse inputs that changed since :func:`file_hashes` read them (a run would mix two versions).

    Raises
    ------
    InputError
        Naming the first file whose bytes differ now.
    """
    for p, h in file_hashes(hashes).items():
        if h != hashes[p]:
            raise InputError(f"{p}: changed while the run was being set up (its sha256 differs from the one read "
                             "first); the run would mix two versions of it: run again once it stays the same")


def check_free_space(folder: Path, need: int, what: str) -> None:
    """Refuse to write about ``need`` bytes of ``what`` under ``folder`` when its file system has less free.

    Raises
    ------
    InputError
        Naming the folder, the bytes needed and free.
    """
    base = Path(os.path.abspath(folder))
    while not base.exists() and base != base.parent:
        base = base.parent
    try:
        free = shutil.disk_usage(base).free
    except OSError:
        return
    if need > free:
        mb = 1 << 20
        raise InputError(f"{folder}: {what} need about {need / mb:,.0f} MB, more than the {free / mb:,.0f} MB free "
                         f"on its file system")


def _write_error(target: Path, exc: OSError) -> InputError:
    """The error of a failed write of ``target`` (the file the user asked for, not its temporary name)."""
    return InputError(f"cannot write {target}: {exc.strerror or exc}; nothing written")


def check_output_path(path: Path, what: str = "output file") -> None:
    """Raise InputError if ``path`` cannot be written as a regular file.

    Refused: a folder, a FIFO, socket or device, a dangling symbolic link, a parent that
    is a file or not writable. A symbolic link to a regular file is accepted (written
    through).

    Parameters
    ----------
    path : Path
    what : str
        Word for the message.
    """

    if path.is_dir():
        raise InputError(f"{path}: is a folder; give a file name for the {what}")
    if path.is_symlink() and not path.exists():
        raise InputError(f"{path}: is a dangling symbolic link; give a regular file for the {what}")
    if path.exists() and not path.is_file():
        raise InputError(f"{path}: is not a regular file (a FIFO, socket or device); give a regular file for the "
                         f"{what}")
    path = _write_target(path)
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise InputError(f"{path}: {parent} is a file, not a folder")
            if not os.access(parent, os.W_OK):
                raise InputError(f"{path}: folder {parent} is not writable")
            break


def _write_target(path: Path) -> Path:
    """The file a write to ``path`` replaces: the target of a symbolic link (which stays a link), else ``path``."""
    return Path(os.path.realpath(path)) if path.is_symlink() else path


def _same_file(a: Path, b: Path) -> bool:
    """Whether two paths name the same file (existing or not): same resolved path, or same inode."""
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_outputs(outputs: dict[str, str | Path | None], inputs: dict[str, str | Path | None] | None = None) -> None:
    """Check the output files of a command before anything is computed or written.

    Every output must be writable as a regular file (:func:`check_output_path`), no two
    outputs may name the same file (``o/x.h`` and ``o/../o/x.h``), and no output may be
    one of the command's inputs.

    Parameters
    ----------
    outputs : dict
        Option name (e.g. ``"--header"``) -> path; None entries are skipped.
    inputs : dict, optional
        Option name -> input path; None entries are skipped.

    Raises
    ------
    InputError
        Naming the option(s) and the path.
    """

    outs = [(k, Path(v)) for k, v in outputs.items() if v is not None]
    ins = [(k, Path(v)) for k, v in (inputs or {}).items() if v is not None]
    for name, path in outs:
        check_output_path(path, f"{name} output")
    for i, (na, pa) in enumerate(outs):
        for nb, pb in outs[i + 1:]:
            if _same_file(pa, pb):
                raise InputError(f"{na} {pa} and {nb} {pb} are the same file; give each output its own file")
        for nb, pb in ins:
            if _same_file(pa, pb):
                raise InputError(f"{na} {pa} is the input {nb} {pb}; writing it would overwrite the input")


def child_path(folder: Path, name: str) -> Path:
    """``folder / name`` for a name that comes from a file (a scenario or design name), checked to stay inside.

    Parameters
    ----------
    folder : Path
    name : str

    Returns
    -------
    Path

    Raises
    ------
    InputError
        If ``name`` is empty, absolute, has a separator or a leading dot, or the path leaves ``folder``.
    """

    inside = Path(os.path.abspath(folder))
    p = Path(os.path.abspath(folder / name))
    if (not name or name.startswith(".") or "/" in name or "\\" in name or "\0" in name
            or p.parent != inside):
        raise InputError(f"name {name!r} would make a path outside {folder}; use letters, digits, '_', '-', '.'")
    return folder / name


def check_output_dir(path: Path) -> None:
    """Raise InputError if ``path`` cannot be used as an output folder."""

    if path.exists() and not path.is_dir():
        raise InputError(f"{path}: exists and is not a folder; give a folder for the outputs")
    check_output_path(path / "x", "output folder")


class StagedFiles:
    """Output files written under temporary names and renamed into place together: all or nothing.

    :meth:`open`, :meth:`write_text` and :meth:`write_bytes` write a temporary file beside
    each target (``.NAME.XXXX.part`` in the target's folder, so that the final rename stays
    on one file system); a failed write raises an InputError that names the target.
    :meth:`path` hands out the temporary file itself, to be written by any means.
    :meth:`commit` renames them all into place; leaving the ``with`` block without a
    commit (an exception, a full disk, Ctrl-C) deletes every temporary file and the
    folders it created, so nothing new is left behind. Files get the usual permissions
    (0666 less the umask).

    With ``replace=FOLDER`` the files of that folder are staged in a new sibling folder
    (``.FOLDER.XXXX.part``) that replaces FOLDER as a whole at the commit (the earlier
    folder is renamed aside, the new one into its place, then the earlier one deleted):
    no file of an earlier run is left beside the new ones (see :func:`check_run_folder`).

    Examples
    --------
    >>> with StagedFiles() as st:                                        # doctest: +SKIP
    ...     st.write_text(out / "a.txt", "...")
    ...     st.commit()
    """

    def __init__(self, inputs: Iterable[str | Path | None] = (), replace: Path | None = None) -> None:
        self._tmps: list[tuple[Path, Path]] = []
        self._made: list[Path] = []
        self._inputs = [Path(p) for p in inputs if p is not None]
        self._folder = None if replace is None else Path(os.path.realpath(replace))  # a link's target is swapped
        self._stage: Path | None = None

    def __enter__(self) -> StagedFiles:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        tmps = dict(self._tmps)
        self.discard()
        if isinstance(exc, OSError) and not isinstance(exc, InputError):
            name = exc.filename
            target = tmps.get(Path(name)) if isinstance(name, (str, os.PathLike)) else None
            if target is not None:  # a write through path(): name the file asked for, not its temporary name
                raise _write_error(target, exc) from None

    def _check(self, target: Path) -> None:
        check_output_path(target)
        for _, other in self._tmps:
            if _same_file(other, target):
                raise InputError(f"{other} and {target} are the same file; give each output its own file")
        for inp in self._inputs:
            if _same_file(inp, target):
                raise InputError(f"{target} is the input {inp}; writing it would overwrite the input")

    def _staged_dir(self, target: Path) -> Path | None:
        """The folder of the staging copy of the replaced folder that ``target`` goes to (None: not inside it)."""
        if self._folder is None:
            return None
        parent = Path(os.path.realpath(target.parent))
        if parent != self._folder and self._folder not in parent.parents:
            return None
        if self._stage is None:
            missing = [p for p in (self._folder.parent, *self._folder.parent.parents) if not p.exists()]
            for folder in reversed(missing):
                folder.mkdir()
                self._made.append(folder)
            self._stage = Path(tempfile.mkdtemp(prefix=f".{self._folder.name}.", suffix=".part",
                                                dir=self._folder.parent))
        staged = self._stage / parent.relative_to(self._folder)
        staged.mkdir(parents=True, exist_ok=True)
        return staged

    def path(self, target: Path) -> Path:
        """A new temporary file for ``target`` (checked, its folder created).

        Raises
        ------
        InputError
            If the target cannot be written.
        """
        self._check(target)
        target = _write_target(target)  # a symbolic link is written through and stays a link
        try:
            folder = self._staged_dir(target)
            if folder is None:
                folder = target.parent
                missing = [p for p in (folder, *folder.parents) if not p.exists()]
                for made in reversed(missing):
                    made.mkdir()
                    self._made.append(made)
                fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part", dir=folder)
            else:  # the staged folder is this run's alone: its files have their final names
                tmp = str(folder / target.name)
                fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except OSError as exc:
            at = f" ({exc.filename})" if exc.filename and Path(exc.filename) != target else ""
            raise InputError(f"cannot write {target}: {exc.strerror}{at}") from None
        os.close(fd)
        self._tmps.append((Path(tmp), target))
        return Path(tmp)

    @contextmanager
    def open(self, target: Path, mode: str = "w") -> Iterator[IO[Any]]:
        """A staged file of ``target`` open for writing (``"w"``: UTF-8 text with ``\\n`` line ends; ``"wb"``).

        Raises
        ------
        InputError
            Naming ``target`` when a write, a flush or the close fails (a full disk, an I/O
            error); the temporary file is deleted with the others when the block is left.
        """
        tmp = self.path(target)
        try:
            with (tmp.open("wb") if "b" in mode else tmp.open("w", encoding="utf-8", newline="\n")) as fh:
                yield fh
        except InputError:
            raise
        except OSError as exc:
            raise _write_error(target, exc) from None

    def write_text(self, target: Path, text: str) -> None:
        """Stage ``target`` with ``text`` (UTF-8); see :meth:`open`."""
        with self.open(target) as fh:
            fh.write(text)

    def write_bytes(self, target: Path, data: bytes) -> None:
        """Stage ``target`` with ``data``; see :meth:`open`."""
        with self.open(target, "wb") as fh:
            fh.write(data)

    def commit(self) -> list[Path]:
        """Rename every temporary file into place (and the staged folder over the replaced one); returns the targets.

        Raises
        ------
        InputError
            Naming the target, if a rename fails (the files not yet renamed are deleted then).
        """
        umask = os.umask(0)
        os.umask(umask)
        done: list[Path] = []
        staged = [(tmp, t) for tmp, t in self._tmps if self._stage is not None and self._stage in tmp.parents]
        target: Path | None = None
        try:
            for tmp, target in self._tmps:
                os.chmod(tmp, 0o666 & ~umask)
            if self._stage is not None and self._folder is not None:
                for folder in (self._stage, *(p for p in self._stage.rglob("*") if p.is_dir())):
                    os.chmod(folder, 0o777 & ~umask)
                target = self._folder
                _swap_folder(self._stage, self._folder)
                self._stage = None
                done += [t for _, t in staged]
            for tmp, target in self._tmps:
                if (tmp, target) not in staged:
                    os.replace(tmp, target)
                    done.append(target)
        except OSError as exc:
            raise InputError(f"cannot write {target or 'output'}: {exc.strerror}") from None
        finally:
            self._tmps = [x for x in self._tmps if x[1] not in done]
        self._made = []
        return done

    def discard(self) -> None:
        """Delete the temporary files not committed and the folders created for them (if empty)."""
        for tmp, _ in self._tmps:
            try:
                os.unlink(tmp)
            except OSError:
                pass
        self._tmps = []
        if self._stage is not None:
            shutil.rmtree(self._stage, ignore_errors=True)
            self._stage = None
        for folder in reversed(self._made):
            try:
                folder.rmdir()
            except OSError:
                pass
        self._made = []


def _swap_folder(new: Path, folder: Path) -> None:
    """Put the folder ``new`` in the place of ``folder`` (which may not exist), deleting the earlier one.

    The earlier folder is renamed aside first and back if the second rename fails; a
    reader sees the earlier folder or the new one, never a mix of their files.
    """
    if not folder.exists():
        os.rename(new, folder)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".old", dir=folder.parent))
    os.rename(folder, old / folder.name)
    try:
        os.rename(new, folder)
    except OSError:
        os.rename(old / folder.name, folder)
        raise
    shutil.rmtree(old, ignore_errors=True)


def check_run_folder(folder: Path, known: Iterable[str], marker: str, force: bool = False,
                     inputs: Iterable[str | Path | None] = (), force_option: str | None = "--force") -> bool:
    """Whether an output folder is replaced as a whole (True) or written into (False, ``force``).

    A folder that does not exist, is empty, or holds an earlier run (``marker``, e.g.
    ``metrics.json``, and only files named in ``known``) is replaced as a whole
    (:class:`StagedFiles` with ``replace=folder``). A folder that holds anything else is
    refused unless ``force``. With ``force`` the run's files are written into a folder
    that is not empty, its other files kept (:func:`remove_stale` deletes the earlier
    run's files that this run does not write); this also serves where the folder's
    parent is not writable (the replacement is staged there).

    Parameters
    ----------
    folder : Path
    known : iterable of str
        The names of the files a run writes.
    marker : str
        The file whose presence marks a folder as a run's.
    force : bool
    inputs : iterable of Path
        The command's inputs: a folder that holds one (or the current folder) is not replaced.
    force_option : str or None
        The command's option that sets ``force``, for the messages (None: it has none).

    Raises
    ------
    InputError
        Naming the folder and a file that is not of an earlier run, or an input inside it.
    """
    hint = f", or {force_option} to write into it (its other files are kept)" if force_option else ""
    check_output_dir(folder)
    if not folder.exists():
        return True
    names = sorted(p.name for p in folder.iterdir())
    known = set(known)
    foreign = [n for n in names if n not in known or not (folder / n).is_file() or (folder / n).is_symlink()]
    if names and force:  # asked for: written in place (also where the folder's parent is not writable)
        return False
    if names and (foreign or marker not in names):
        what = (f"{foreign[0]!r}, which is not a file of a run" if foreign else
                f"files but no {marker}, so it is not the folder of an earlier run")
        raise InputError(f"{folder}: holds {what}; give an empty or new folder{hint}")
    real = Path(os.path.realpath(folder))
    for p in [Path(x) for x in inputs if x is not None] + [Path.cwd()]:
        rp = Path(os.path.realpath(p))
        if rp == real or real in rp.parents:
            raise InputError(f"{folder}: holds {p} (an input or the current folder), and the folder is replaced "
                             f"as a whole; give another folder{hint}")
    return True


def remove_stale(folder: Path, names: Iterable[str]) -> list[str]:
    """Delete the files ``names`` in ``folder`` that exist (an earlier run's files that this run did not write)."""
    gone = []
    for n in sorted(set(names)):
        p = folder / n
        if p.is_file() and not p.is_symlink():
            try:
                p.unlink()
            except OSError as exc:
                raise InputError(f"cannot delete {p} of an earlier run: {exc.strerror}") from None
            gone.append(n)
    return gone


def write_files(files: dict[Path, str | bytes], inputs: Iterable[str | Path | None] = ()) -> None:
    """Write several files so that either all appear or none is touched (see :class:`StagedFiles`).

    Every target is checked first (a regular file or a new one, not a folder, FIFO or
    device, no two the same file, parent creatable); each file then goes to a temporary
    file in its target folder (a symbolic link to a regular file is written through and
    stays a link), and only when all are written are they renamed into place. Files get
    the usual permissions (0666 less the umask).

    Parameters
    ----------
    files : dict
        Target path -> text (written as UTF-8 with ``\\n`` line ends) or bytes.
    inputs : iterable of Path, optional
        The command's input files: a target that is one of them (also through a link
        inside an output folder) is refused.

    Raises
    ------
    InputError
        If a target cannot be written, naming it (nothing is written then).
    """
    paths = list(files)
    ins = [Path(p) for p in inputs if p is not None]
    for i, path in enumerate(paths):
        check_output_path(path)
        for other in paths[:i]:
            if _same_file(other, path):
                raise InputError(f"{other} and {path} are the same file; give each output its own file")
        for inp in ins:
            if _same_file(inp, path):
                raise InputError(f"{path} is the input {inp}; writing it would overwrite the input")
    with StagedFiles(ins) as st:
        for path, data in files.items():
            if isinstance(data, bytes):
                st.write_bytes(path, data)
            else:
                st.write_text(path, data)
        st.commit()


__all__ = ["read_regular_file", "MAX_INPUT_BYTES", "file_hashes", "check_unchanged", "check_free_space", "json_text",
           "check_output_path", "check_outputs", "child_path", "check_output_dir", "StagedFiles", "check_run_folder",
           "remove_stale", "write_files"]
