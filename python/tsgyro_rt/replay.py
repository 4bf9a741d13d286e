"""Step replay files (DESIGN.md section 10): CSV of step inputs in, CSV of outputs out.

Input columns ``y1,y2,r1,r2,r3,r4,v1,v2,v3,v4`` (a header row with these names is
optional), one row a step; UTF-8, a leading byte-order mark is skipped. Output columns ``u1..u4,xhat1..xhat4,lhat1,lhat2,status``
with xhat and lhat the state after the step, every number with 17 significant
digits (round-trips exactly in double), status the integer status bit set.
NaN and Inf are valid input cells (the step reports them in its status).
"""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import numpy as np

from .controller import Controller, RunResult
from .errors import InputError

INPUT_COLUMNS = ("y1", "y2", "r1", "r2", "r3", "r4", "v1", "v2", "v3", "v4")
OUTPUT_COLUMNS = ("u1", "u2", "u3", "u4", "xhat1", "xhat2", "xhat3", "xhat4", "lhat1", "lhat2", "status")


def read_inputs(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a replay input CSV.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    Y : ndarray, shape (n, 2)
    R, V : ndarray, shape (n, 4)

    Raises
    ------
    InputError
        Unreadable file, wrong column count or a non-numeric cell (line and
        column named), or no data rows.
    """
    p = Path(path)
    if p.exists() and not p.is_file():
        raise InputError(f"{p}: cannot read: not a regular file")
    try:
        fh = p.open(newline="", encoding="utf-8-sig")  # a BOM (as spreadsheets write) is not part of y1
    except OSError as exc:
        raise InputError(f"{p}: cannot read: {exc.strerror}") from None
    rows: list[list[float]] = []
    reader = csv.reader(fh)
    with fh:
        while True:
            try:
                row = next(reader)
            except StopIteration:
                break
            except UnicodeDecodeError as exc:
                raise InputError(f"{p}: line {reader.line_num + 1}: not UTF-8 text ({exc.reason})") from None
            except csv.Error as exc:
                raise InputError(f"{p}: line {reader.line_num}: {exc}") from None
            lineno = reader.line_num
            if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
                continue
            cells = [c.strip() for c in row]
            if not rows and tuple(c.lower() for c in cells) == INPUT_COLUMNS:
                continue
            if not rows and all(c and not _is_number(c) for c in cells):
                got = ",".join(cells)
                raise InputError(f"{p}: line {lineno}: a header row must read {','.join(INPUT_COLUMNS)}, "
                                 f"got {got[:80]}" + ("..." if len(got) > 80 else ""))
            if len(cells) != len(INPUT_COLUMNS):
                raise InputError(f"{p}: line {lineno}: expected {len(INPUT_COLUMNS)} columns "
                                 f"({','.join(INPUT_COLUMNS)}), got {len(cells)}")
            vals = []
            for col, c in enumerate(cells):
                x = parse_real(c)
                if x is None:
                    raise InputError(f"{p}: line {lineno}, column {col + 1} ({INPUT_COLUMNS[col]}): "
                                     f"not a number: {c[:40]!r}" + ("..." if len(c) > 40 else ""))
                vals.append(x)
            rows.append(vals)
    if not rows:
        raise InputError(f"{p}: no data rows (expected columns {','.join(INPUT_COLUMNS)})")
    a = np.array(rows, dtype=float)
    return a[:, 0:2], a[:, 2:6], a[:, 6:10]


#: A decimal number as C's strtod and every CSV tool read it: ASCII digits, no digit separators
#: (Python's float() also takes ``1_0`` and non-ASCII digits), or nan / inf / infinity.
_REAL_RE = re.compile(r"[+-]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|nan|inf|infinity)",
                      re.ASCII | re.IGNORECASE)


def parse_real(text: str) -> float | None:
    """A number written in decimal (surrounding blanks allowed), or None if ``text`` is not one.

    Parameters
    ----------
    text : str

    Returns
    -------
    float or None
        ``float(text)`` where ``text`` matches ``[+-]digits[.digits][e[+-]digits]``, ``nan``, ``inf``
        or ``infinity``; None for anything else, e.g. ``1_0``, ``0x10`` or non-ASCII digits.
    """
    t = text.strip()
    if len(t) > 400 or not _REAL_RE.fullmatch(t):
        return None
    return float(t)


def _is_number(c: str) -> bool:
    return parse_real(c) is not None


def _fmt(x: float) -> str:
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.17g}"


def output_columns(nu: int) -> tuple[str, ...]:
    """Columns of the replay output CSV of a controller with ``nu`` inputs: ``u1..u4`` in paper mode,
    ``u1,u2`` (the forces on x and y) in force mode, then xhat, lhat, status."""
    return OUTPUT_COLUMNS if nu == 4 else ("u1", "u2") + OUTPUT_COLUMNS[4:]


def outputs_text(res: RunResult) -> str:
    """The replay output CSV as text (``u1,u2`` only for a force design, see :func:`output_columns`)."""
    lines = [",".join(output_columns(res.u.shape[1]))]
    for k in range(len(res.status)):
        nums = [*res.u[k], *res.xhat[k], *res.lhat[k]]
        lines.append(",".join(_fmt(float(x)) for x in nums) + f",{int(res.status[k])}")
    return "\n".join(lines) + "\n"


def input_rows_text(Y: np.ndarray, R: np.ndarray, V: np.ndarray) -> str:
    """Rows of a replay input CSV (no header row), one line a step, 17 digits."""
    return "".join(",".join(_fmt(float(x)) for x in (*Y[k], *R[k], *V[k])) + "\n" for k in range(len(Y)))


def write_inputs(path: str | Path, Y: np.ndarray, R: np.ndarray, V: np.ndarray) -> None:
    """Write step inputs as a replay input CSV (with header row, 17 digits)."""
    Path(path).write_text(",".join(INPUT_COLUMNS) + "\n" + input_rows_text(Y, R, V), encoding="utf-8")


def replay(ctl: Controller, Y: np.ndarray, R: np.ndarray, V: np.ndarray,
           xhat0: np.ndarray | None = None) -> RunResult:
    """Reset the controller (lhat = 0, xhat = xhat0 or 0) and run the inputs in one C loop."""
    ctl.reset(xhat0)
    return ctl.run(Y, R, V)


__all__ = ["INPUT_COLUMNS", "OUTPUT_COLUMNS", "output_columns", "read_inputs", "parse_real", "outputs_text", "write_inputs",
           "replay"]
