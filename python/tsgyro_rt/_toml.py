"""The one TOML reader of every file format (design, scenario, campaign files).

:func:`read_toml_text` reads a file's bytes once (a regular file only, at most
:data:`MAX_TOML_BYTES`; a FIFO or a device such as ``/dev/zero`` is refused before
anything is read), refuses a UTF-8 byte-order mark and text that is not UTF-8;
:func:`loads_toml` parses the text and turns every failure of the parser (a syntax
error, a value nested too deep for it) into a :class:`~tsgyro_rt.errors.DesignError`
naming the file. :func:`load_toml` is both.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from ._files import read_regular_file
from .errors import DesignError

#: Largest TOML file read (design and scenario files are a few kB).
MAX_TOML_BYTES = 16 * 1024 * 1024
#: Deepest nesting of arrays and inline tables accepted (tomllib recurses once per level).
MAX_TOML_DEPTH = 100
_BOM = b"\xef\xbb\xbf"


def read_toml_text(path: Path, what: str) -> tuple[bytes, str]:
    """The bytes and the UTF-8 text of a design, scenario or campaign file, read once.

    Parameters
    ----------
    path : Path
    what : str
        ``"design file"``, ``"scenario file"``..., for the messages.

    Returns
    -------
    raw : bytes
    text : str

    Raises
    ------
    DesignError
        Naming the file: it cannot be read, is not a regular file (a folder, FIFO or
        device; checked on the open file, so nothing is read from it), is larger than
        16 MiB, starts with a byte-order mark, or is not UTF-8.
    """
    raw = read_regular_file(Path(path), what, MAX_TOML_BYTES, DesignError)
    if raw.startswith(_BOM):
        raise DesignError(f"{path}: {what} starts with a UTF-8 byte-order mark (BOM), which TOML does not allow; "
                          "save it as UTF-8 without BOM")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DesignError(f"{path}: {what} is not UTF-8 text ({exc.reason} at byte {exc.start}); save it as "
                          "UTF-8") from None
    return raw, text


def _too_deep(data: Any) -> str | None:
    """The key path of the first value nested deeper than :data:`MAX_TOML_DEPTH` levels (None: none is)."""
    stack: list[tuple[Any, str, int]] = [(data, "", 0)]
    while stack:
        v, where, depth = stack.pop()
        if depth > MAX_TOML_DEPTH:
            return where
        if isinstance(v, dict):
            stack += [(x, f"{where}.{k}" if where else str(k), depth + 1) for k, x in v.items()]
        elif isinstance(v, list):
            stack += [(x, f"{where}[{i}]", depth + 1) for i, x in enumerate(v)]
    return None


def _short_path(where: str, parts: int = 3) -> str:
    """A key path for a message: its first ``parts`` keys (``a.b.c...``), without array indices."""
    keys = where.split("[")[0].split(".") if where.split("[")[0] else []
    if not keys:
        return "a value"
    return ".".join(keys[:parts]) + ("..." if len(keys) > parts else "")


def loads_toml(text: str, source: str) -> dict[str, Any]:
    """Parse a TOML document.

    Parameters
    ----------
    text : str
    source : str
        The file's name for the messages.

    Returns
    -------
    dict

    Raises
    ------
    DesignError
        Naming the file: a syntax error (with line and column), a byte-order mark, or
        arrays and inline tables nested deeper than :data:`MAX_TOML_DEPTH` levels.
    """
    if text.startswith("\ufeff"):
        raise DesignError(f"{source}: starts with a byte-order mark (BOM), which TOML does not allow; save it as "
                          "UTF-8 without BOM")
    limit = f"the files take at most {MAX_TOML_DEPTH} levels of arrays and tables"
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DesignError(f"{source}: TOML syntax error: {exc}") from None
    except RecursionError:  # tomllib recurses once per level: a few hundred levels pass Python's limit
        raise DesignError(f"{source}: values nested too deep for the TOML parser; {limit}") from None
    where = _too_deep(data)
    if where is not None:  # what the parser took, the checks and writers after it need not recurse through
        raise DesignError(f"{source}: {_short_path(where)} is nested too deep; {limit}")
    return data


def load_toml(path: Path, what: str) -> tuple[dict[str, Any], bytes]:
    """:func:`read_toml_text` and :func:`loads_toml`: the parsed document and the bytes it came from."""
    raw, text = read_toml_text(path, what)
    return loads_toml(text, str(path)), raw


__all__ = ["MAX_TOML_BYTES", "MAX_TOML_DEPTH", "read_toml_text", "loads_toml", "load_toml"]
