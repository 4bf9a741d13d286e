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

from ._cache import _sha256
from .errors import InputError

#: The identity of a folder entry: (device, inode, mode, size, mtime in ns), of the entry itself (a link not followed).
Ident = tuple[int, int, int, int, int]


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


def check_not_link(path: Path) -> None:
    """Refuse ``path`` if it, or the folder it is in, is a symbolic link (a file the tool names in an output
    folder is never written through a link: it could lead onto an input or a file outside the folder).

    Raises
    ------
    InputError
        Naming the link.
    """
    for p in (path, path.parent):
        if p.is_symlink():
            raise InputError(f"{p}: is a symbolic link (to {os.readlink(p)}), and an output of this folder is not "
                             "written through a link; remove the link, or give another folder")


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
    no file of an earlier run is left beside the new ones (see :func:`plan_run_folder`).
    Only the entries of ``owned`` (:func:`earlier_run`; default: the folder's entries
    now) go with it: an entry that appears or changes meanwhile is kept (:func:`_swap_folder`).
    With ``into=FOLDER`` (``--force``) the files are written in place, never through a link
    nor over a file not in ``owned`` (refused, naming it, when staged and at the commit).
    With ``no_links=True`` a target that is a symbolic link, or whose folder is one, is
    refused (for files whose names the tool picks inside an output folder: a link there is
    never written through; a file the user names, e.g. ``--header x.h``, may be a link).

    Examples
    --------
    >>> with StagedFiles() as st:                                        # doctest: +SKIP
    ...     st.write_text(out / "a.txt", "...")
    ...     st.commit()
    """

    def __init__(self, inputs: Iterable[str | Path | None] = (), replace: Path | None = None,
                 into: Path | None = None, owned: dict[str, Ident] | None = None, no_links: bool = False) -> None:
        self._no_links = no_links
        self._tmps: list[tuple[Path, Path]] = []
        self._made: list[Path] = []
        self._inputs = [Path(p) for p in inputs if p is not None]
        self._folder = None if replace is None else Path(os.path.realpath(replace))  # a link's target is swapped
        self._into = None if into is None else Path(os.path.abspath(into))
        if owned is None:  # the folder's entries now: only these may be deleted or overwritten at the commit
            owned = entries(self._folder) if self._folder is not None else {}
        self._owned = dict(owned)
        self._stage: Path | None = None
        #: What the commit did beside the asked for (a file kept that appeared in the replaced folder), for the user.
        self.notes: list[str] = []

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
        if self._no_links:
            check_not_link(target)
        check_output_path(target)
        for _, other in self._tmps:
            if _same_file(other, target):
                raise InputError(f"{other} and {target} are the same file; give each output its own file")
        for inp in self._inputs:
            if _same_file(inp, target):
                raise InputError(f"{target} is the input {inp}; writing it would overwrite the input")

    def _in_place(self, target: Path) -> bool:
        return self._into is not None and Path(os.path.abspath(target.parent)) == self._into

    def _check_owned(self, target: Path) -> None:
        """Refuse ``target`` in the folder written in place if it exists and is not a file of the earlier run."""
        try:
            now: Ident | None = _ident(target.lstat())
        except FileNotFoundError:
            now = None
        if now is not None and self._owned.get(target.name) != now:
            kind = " (a symbolic link)" if stat.S_ISLNK(now[2]) else ""
            raise InputError(f"{target}{kind}: is not a file of an earlier run (it is not listed in that run's "
                             "files, or changed since), and is not overwritten; move or rename it, or give "
                             "another folder")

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
        if self._in_place(target):  # never written through a link, never over a file of no earlier run
            self._check(target)  # first: an input (also through a link) is named as such
            self._check_owned(target)
        else:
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

    def records(self, folder: Path) -> dict[str, dict[str, Any]]:
        """Name -> :func:`file_record` of each file staged so far for ``folder`` (written and closed)."""
        real = os.path.realpath(folder)
        return {t.name: file_record(tmp) for tmp, t in sorted(self._tmps, key=lambda x: x[1].name)
                if os.path.realpath(t.parent) == real}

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
        for tmp, target in self._tmps:  # a file that appeared meanwhile: refused before anything is renamed
            if self._in_place(target):
                self._check_owned(target)
            if self._no_links:
                check_not_link(target)
        target = None
        try:
            for tmp, target in self._tmps:
                os.chmod(tmp, 0o666 & ~umask)
            if self._stage is not None and self._folder is not None:
                for folder in (self._stage, *(p for p in self._stage.rglob("*") if p.is_dir())):
                    os.chmod(folder, 0o777 & ~umask)
                target = self._folder
                self.notes += _swap_folder(self._stage, self._folder, self._owned)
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


def _ident(st: os.stat_result) -> Ident:
    return (st.st_dev, st.st_ino, st.st_mode, st.st_size, st.st_mtime_ns)


def entries(folder: Path | None) -> dict[str, Ident]:
    """Name -> identity (device, inode, mode, size, mtime) of each entry of ``folder`` (links not followed)."""
    out: dict[str, Ident] = {}
    if folder is None or not folder.is_dir():
        return out
    for p in folder.iterdir():
        try:
            out[p.name] = _ident(p.lstat())
        except FileNotFoundError:
            pass
    return out


def _keep_mode(folder: Path, new: Path) -> None:
    """Give ``new`` the permissions (setgid too) and, where allowed, the owner and group of ``folder``."""
    try:
        st = os.stat(folder)
    except FileNotFoundError:
        return
    os.chmod(new, stat.S_IMODE(st.st_mode))
    if hasattr(os, "chown"):
        try:
            os.chown(new, st.st_uid, st.st_gid)
        except OSError:  # not the owner's to give: the user's own, as a new folder
            pass


def _swap_folder(new: Path, folder: Path, owned: dict[str, Ident]) -> list[str]:
    """Put the folder ``new`` in the place of ``folder`` (which may not exist), deleting the earlier one.

    The earlier folder is renamed aside first (back if the second rename fails): a reader
    sees one folder or the other, never a mix. Only the unchanged entries of ``owned`` are
    deleted with it; another is moved into the new folder (a note returned for each), or
    refused before the swap where the new folder has its name. It keeps ``folder``'s mode.
    """
    if not folder.exists():
        os.rename(new, folder)
        return []
    _keep_mode(folder, new)
    foreign = [n for n, i in entries(folder).items() if owned.get(n) != i]
    clash = [n for n in foreign if os.path.lexists(new / n)]
    if clash:
        raise InputError(f"{folder / clash[0]}: appeared or changed while the run went and is not a file of the "
                         f"earlier run, and the run writes that name; nothing replaced (move it and run again)")
    old = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".old", dir=folder.parent))
    os.rename(folder, old / folder.name)
    try:
        os.rename(new, folder)
    except OSError:
        os.rename(old / folder.name, folder)
        raise
    notes, kept = [], False
    for n, i in entries(old / folder.name).items():  # again, set aside: nobody writes there now
        if owned.get(n) == i:
            continue
        if os.path.lexists(folder / n):
            kept = True
            notes.append(f"{old / folder.name / n}: appeared while the run went, and the new {folder} has that "
                         "name: the earlier folder is kept there")
        else:
            os.rename(old / folder.name / n, folder / n)
            notes.append(f"{folder / n}: appeared while the run went; kept (it is not a file of the earlier run)")
    if not kept:
        shutil.rmtree(old, ignore_errors=True)
    return notes


def file_record(path: Path) -> dict[str, Any]:
    """``{"size": bytes, "sha256": hex}`` of a file (read in pieces: any size), as a run's marker records it."""
    return {"size": path.stat().st_size, "sha256": _sha256(path)}


def is_recorded(path: Path, record: Any) -> bool:
    """Whether ``path`` is a regular file (not a link) with the size and sha256 of ``record`` (:func:`file_record`)."""
    try:
        st = path.lstat()
        if not stat.S_ISREG(st.st_mode) or not isinstance(record, dict) or record.get("size") != st.st_size:
            return False
        return file_record(path)["sha256"] == record.get("sha256")
    except OSError:
        return False


def _listed(folder: Path, marker: str) -> dict[str, Any]:
    """The ``"files"`` mapping (name -> :func:`file_record`) of the marker in ``folder`` (empty: none readable)."""
    mark = folder / marker
    try:
        if mark.is_symlink() or not mark.is_file() or mark.stat().st_size > MAX_INPUT_BYTES:
            return {}
        listed = json.loads(mark.read_text(encoding="utf-8")).get("files")
    except (OSError, ValueError, AttributeError):
        return {}
    return {n: r for n, r in listed.items() if isinstance(n, str)} if isinstance(listed, dict) else {}


def earlier_run(folder: Path, known: Iterable[str], marker: str) -> dict[str, Ident]:
    """The files of an earlier run in ``folder``: name -> identity (empty: no earlier run).

    An earlier run is a ``marker`` (a regular file, e.g. ``metrics.json``) whose JSON
    object maps under ``"files"`` the name of each file that run wrote to its size and
    sha256 (:func:`file_record`); its files are those listed that are named in ``known``
    and are still the file recorded (a regular file, not a link, same size and sha256:
    a file edited or replaced since is not the run's), and the marker.
    """
    listed = _listed(folder, marker)
    if not listed:
        return {}
    known = set(known)
    ents = entries(folder)
    names = {n for n, r in listed.items() if n in known and n in ents and is_recorded(folder / n, r)}
    return {n: ents[n] for n in names | {marker} if n in ents and stat.S_ISREG(ents[n][2])}


def plan_run_folder(folder: Path, known: Iterable[str], marker: str, force: bool = False,
                    inputs: Iterable[str | Path | None] = (),
                    force_option: str | None = "--force",
                    writes: Iterable[str] | None = None) -> tuple[bool, dict[str, Ident]]:
    """Whether an output folder is replaced as a whole (True) or written into (False, ``force``), and the files
    of the earlier run in it (:func:`earlier_run`): the only ones a run may delete or overwrite.

    A folder that does not exist, is empty, or holds an earlier run and nothing else is
    replaced as a whole (:class:`StagedFiles` ``replace=``); any other is refused unless
    ``force``: then the files are written into it (``into=``), its other files kept, but
    one with the name of a file this run ``writes`` that is not the earlier run's is
    refused; :func:`remove_stale` deletes the earlier run's files this run did not write.

    Parameters
    ----------
    folder : Path
    known : iterable of str
        The names of the files a run writes.
    marker : str
        The file that marks a folder as a run's and lists its files.
    force : bool
    inputs : iterable of Path
        The command's inputs: a folder that holds one (or the current folder) is not replaced.
    force_option : str or None
        The command's option that sets ``force``, for the messages (None: it has none).
    writes : iterable of str, optional
        The names this run writes (default: ``known``).

    Raises
    ------
    InputError
        Naming the folder and a file that is not of an earlier run, or an input inside it.
    """
    hint = f", or {force_option} to write into it (its other files are kept)" if force_option else ""
    check_output_dir(folder)
    if not folder.exists():
        return True, {}
    known = set(known)
    writes = set(known if writes is None else writes)
    ins = [Path(x) for x in inputs if x is not None]
    owned = earlier_run(folder, known, marker)
    listed = _listed(folder, marker)
    names = sorted(p.name for p in folder.iterdir())
    foreign = [n for n in names if n not in owned]
    if names and force:  # asked for: written in place (also where the folder's parent is not writable)
        for n in foreign:
            for inp in ins:
                if n in writes and _same_file(folder / n, inp):
                    raise InputError(f"{folder / n} is the input {inp}; writing it would overwrite the input")
            if n in writes:
                link = " (a symbolic link)" if (folder / n).is_symlink() else ""
                why = (f"the earlier run's {marker} lists it, but it is not the file that run wrote: now a folder, "
                       "a link or other content" if n in listed else f"no earlier run's {marker} lists it")
                raise InputError(f"{folder / n}{link}: has the name of an output but is not a file of an earlier "
                                 f"run ({why}), and is not overwritten; move or rename it, or give another folder")
        return False, owned
    if foreign:
        other = [n for n in foreign if n not in known or (folder / n).is_symlink() or not (folder / n).is_file()]
        if other:
            what = f"{other[0]!r}, which is not a file of a run"
        elif marker not in names:
            what = f"files but no {marker}, so it is not the folder of an earlier run"
        elif marker not in owned:
            what = f"a {marker} that lists no files of a run, so it is not the folder of an earlier run"
        else:
            what = f"{foreign[0]!r}, which is not a file of the earlier run (" + (
                f"its {marker} lists it, but it changed since" if foreign[0] in listed
                else f"its {marker} does not list it") + ")"
        raise InputError(f"{folder}: holds {what}; give an empty or new folder{hint}")
    real = Path(os.path.realpath(folder))
    for p in ins + [Path.cwd()]:
        rp = Path(os.path.realpath(p))
        if rp == real or real in rp.parents:
            raise InputError(f"{folder}: holds {p} (an input or the current folder), and the folder is replaced "
                             f"as a whole; give another folder{hint}")
    return True, owned


def check_run_folder(folder: Path, known: Iterable[str], marker: str, force: bool = False,
                     inputs: Iterable[str | Path | None] = (), force_option: str | None = "--force") -> bool:
    """The first part of :func:`plan_run_folder`: whether the folder is replaced as a whole."""
    return plan_run_folder(folder, known, marker, force, inputs, force_option)[0]


def remove_stale(folder: Path, owned: dict[str, Ident], written: Iterable[str]) -> list[str]:
    """Delete the earlier run's files (``owned``, see :func:`earlier_run`) that this run did not write.

    A file that changed since it was found (another file by that name now) is kept.
    """
    gone = []
    keep = set(written)
    now = entries(folder)
    for n in sorted(set(owned) - keep):
        if now.get(n) == owned[n]:
            try:
                (folder / n).unlink()
            except OSError as exc:
                raise InputError(f"cannot delete {folder / n} of an earlier run: {exc.strerror}") from None
            gone.append(n)
    return gone


def write_files(files: dict[Path, str | bytes], inputs: Iterable[str | Path | None] = (),
                no_links: bool = False) -> None:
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
    no_links : bool
        Refuse a target that is a symbolic link or in a folder that is one (:func:`check_not_link`):
        for files whose names the tool picks.

    Raises
    ------
    InputError
        If a target cannot be written, naming it (nothing is written then).
    """
    paths = list(files)
    ins = [Path(p) for p in inputs if p is not None]
    for i, path in enumerate(paths):
        if no_links:
            check_not_link(path)
        check_output_path(path)
        for other in paths[:i]:
            if _same_file(other, path):
                raise InputError(f"{other} and {path} are the same file; give each output its own file")
        for inp in ins:
            if _same_file(inp, path):
                raise InputError(f"{path} is the input {inp}; writing it would overwrite the input")
    with StagedFiles(ins, no_links=no_links) as st:
        for path, data in files.items():
            if isinstance(data, bytes):
                st.write_bytes(path, data)
            else:
                st.write_text(path, data)
        st.commit()


__all__ = ["read_regular_file", "MAX_INPUT_BYTES", "file_hashes", "check_unchanged", "check_free_space", "json_text",
           "check_output_path", "check_not_link", "check_outputs", "child_path", "check_output_dir", "StagedFiles", "check_run_folder",
           "plan_run_folder", "earlier_run", "file_record", "is_recorded", "entries", "Ident", "remove_stale", "write_files"]
