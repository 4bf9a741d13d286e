"""Capturing what C code prints: file descriptors 1 and 2 redirected for a while.

Solvers (Clarabel, SCS) and compilers (cffi runs gcc) write straight to the process's
descriptors, past ``sys.stdout``. :func:`captured_output` points fds 1 and 2 (and
``sys.stdout``/``sys.stderr``) at a temporary file for the duration of a ``with`` block
and hands back what was written, so that a command's output stays one clean report
and a failure one error line that can quote the detail.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import sys
import tempfile
from typing import Iterator

__all__ = ["Captured", "captured_output"]


class Captured:
    """What was written to fds 1 and 2 inside :func:`captured_output` (``text`` after the block)."""

    def __init__(self) -> None:
        self.text = ""


@contextlib.contextmanager
def captured_output() -> Iterator[Captured]:
    """Redirect fds 1 and 2 and ``sys.stdout``/``sys.stderr`` into a buffer for the block.

    C stdio buffers are flushed into the buffer before the descriptors are restored, so
    nothing of the block appears later either.

    Yields
    ------
    Captured
        Its ``text`` holds the output (decoded with replacement) once the block is left.
    """
    got = Captured()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    try:
        libc = ctypes.CDLL(None)
    except OSError:  # pragma: no cover - no C library handle on this platform
        libc = None
    with tempfile.TemporaryFile() as sink:
        try:
            saved = [os.dup(1), os.dup(2)]
        except OSError:  # pragma: no cover - no descriptor 1 or 2 to protect
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
                yield got
            got.text = buf.getvalue()
            return
        buf = io.StringIO()
        try:
            os.dup2(sink.fileno(), 1)
            os.dup2(sink.fileno(), 2)
            with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
                yield got
        finally:
            if libc is not None:
                libc.fflush(None)
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
            sink.seek(0)
            got.text = buf.getvalue() + sink.read().decode("utf-8", "replace")
