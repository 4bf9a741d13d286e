"""How a campaign's driver runs: its signals, its worker count, its scheduler address, the script that calls it.

- **Signals.** SIGTERM and SIGHUP stop the driver as SIGINT (Ctrl-C) does
  (:func:`stop_signals`: they raise :class:`Stopped`, a KeyboardInterrupt): the pool is
  stopped, its processes terminated, only complete chunk files are left. The own
  pool's processes ignore SIGINT (:func:`worker_signals`) and are started with SIGINT
  blocked (:func:`sigint_blocked`), so a Ctrl-C while they start is the driver's alone:
  no child prints a KeyboardInterrupt traceback.
- **Workers.** The own pool has ``min(workers, chunks, WORKERS_PER_CPU x CPUs)``
  processes (:func:`worker_count`).
- **Scheduler.** ``--scheduler`` is checked before any connection (:func:`check_scheduler`),
  then its port is probed (:func:`probe_scheduler`): a refused port, or one that accepts
  but does not speak Dask's protocol, is an error within seconds, not a hang.
- **The ``__main__`` guard.** A script that calls ``run_campaign`` at its top level
  without ``if __name__ == "__main__":`` is refused at once (:func:`check_main_guard`):
  each worker of a process pool imports the script again, and would run the campaign
  again instead of its chunks.
- **A driver the workers cannot re-import.** A process pool's workers run the driver's
  ``__main__`` file again as they start; a ``__main__`` read from stdin (``python -``) or
  from a file that is gone cannot be, and every worker would die: refused before anything
  is written (:func:`check_main_importable`). ``python -c``, ``python -m``, the interactive
  interpreter, IPython and Jupyter have no ``__main__`` file to run and work.
"""

from __future__ import annotations

import ast
import os
import re
import signal
import socket
import sys
import threading
from contextlib import contextmanager
from typing import Any, Iterator

from .errors import TsgError

#: The own pool has at most this many processes per CPU of the driver's machine.
WORKERS_PER_CPU = 2
#: Schemes of a Dask scheduler address.
SCHEMES = ("tcp", "tls", "inproc", "ucx", "ws", "wss")
#: Seconds to reach a scheduler's port (:func:`probe_scheduler`).
CONNECT_TIMEOUT_S = 5.0
#: Seconds for a scheduler's first bytes once connected (a Dask server sends its handshake first).
HANDSHAKE_TIMEOUT_S = 10.0
#: The port of a tcp:// or tls:// address without one (Dask's default).
DEFAULT_PORT = 8786
#: The message's advice for a script without the guard.
GUARD_ADVICE = ('put the call under `if __name__ == "__main__":` (every worker process of the pool imports the '
                "script again, and would start the campaign again instead of running its chunks)")


class Stopped(KeyboardInterrupt):
    """The driver was stopped by a signal (SIGTERM, SIGHUP): handled as Ctrl-C; ``signum`` says which."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"stopped by {signal.Signals(signum).name}")
        self.signum = signum


def _raise_stopped(signum: int, frame: Any) -> None:
    raise Stopped(signum)


@contextmanager
def stop_signals() -> Iterator[None]:
    """SIGTERM and SIGHUP raise :class:`Stopped` in the main thread for the block (elsewhere: no change)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    sigs = [s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s is not None]
    old = {s: signal.signal(s, _raise_stopped) for s in sigs}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@contextmanager
def sigint_blocked() -> Iterator[None]:
    """SIGINT blocked in this thread for the block (the processes started meanwhile inherit the mask);
    a SIGINT that arrives meanwhile is delivered when the block ends."""
    if not hasattr(signal, "pthread_sigmask") or threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def worker_signals() -> None:
    """In a worker of the own pool: ignore SIGINT (the driver stops the pool), default SIGTERM and SIGHUP
    (the driver terminates it), then unblock SIGINT (a pending one is dropped)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for name in ("SIGTERM", "SIGHUP"):
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), signal.SIG_DFL)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def stop_pool(pool: Any, wait: bool) -> None:
    """Shut a process pool down; without ``wait``, its processes are terminated (a chunk being run is
    dropped) and joined, so that none is left running after the driver."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=wait, cancel_futures=True)
    if wait:
        return
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5.0)
        if p.is_alive():
            p.kill()
            p.join(timeout=5.0)


def cpu_count() -> int:
    """CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def worker_count(requested: int, chunks: int) -> int:
    """Processes of the own pool: ``min(requested, chunks, WORKERS_PER_CPU x CPUs)``, at least 1."""
    return max(1, min(requested, chunks, WORKERS_PER_CPU * cpu_count()))


#: Bytes the driver holds per run and column when it reads the rows for the report (a value and its share of
#: the Arrow and numpy copies), and per run for its error string and bookkeeping.
ROW_CELL_BYTES = 16
ROW_BYTES = 128


def physical_memory() -> int | None:
    """This machine's physical memory in bytes (None where unknown)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, OSError, ValueError):  # pragma: no cover - not POSIX
        return None


def check_driver_memory(source: str, runs: int, columns: int, memory: int | None = None) -> None:
    """Refuse a campaign whose rows would not fit in half of this machine's memory (the driver reads every
    row for the report): TsgError naming ``runs``. ``memory``: the machine's (default :func:`physical_memory`)."""
    total = physical_memory() if memory is None else memory
    need = runs * (columns * ROW_CELL_BYTES + ROW_BYTES)
    if total is not None and need > total // 2:
        raise TsgError(f"{source}: runs: {runs:,} runs of {columns} columns need about {need >> 20:,} MiB in the "
                       f"driver for the report (it reads every row), more than half of this machine's "
                       f"{total >> 20:,} MiB; split the campaign (fewer runs or grid points)")


def check_scheduler(address: str) -> str:
    """A Dask scheduler address, ``[SCHEME://]HOST[:PORT]`` (TsgError naming what is wrong).

    SCHEME is one of :data:`SCHEMES` (default tcp), PORT 1 to 65535; ``inproc://`` takes any
    address. Checked before connecting: a malformed address fails at once.
    """
    s = address.strip()
    if not s:
        raise TsgError("--scheduler: empty address; give the scheduler's address, e.g. tcp://host:8786")
    m = re.fullmatch(r"(?:([A-Za-z][A-Za-z0-9+.-]*)://)?(.*)", s)
    scheme, rest = (m.group(1) or "tcp").lower(), m.group(2) if m else s
    if scheme not in SCHEMES:
        raise TsgError(f"--scheduler {address!r}: unknown scheme {scheme!r} (use one of: {', '.join(SCHEMES)}), "
                       "e.g. tcp://host:8786")
    if scheme == "inproc":
        if not rest:
            raise TsgError(f"--scheduler {address!r}: an inproc address needs its id")
        return s
    hp = re.fullmatch(r"(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+)(?::([0-9]+))?/?", rest)
    if hp is None:
        raise TsgError(f"--scheduler {address!r}: not an address of the form [SCHEME://]HOST[:PORT], "
                       "e.g. tcp://host:8786")
    if hp.group(2) is not None and not 1 <= int(hp.group(2)) <= 65535:
        raise TsgError(f"--scheduler {address!r}: port {int(hp.group(2))} is not in 1 to 65535")
    return s


def probe_scheduler(address: str) -> None:
    """Probe a ``tcp://`` or ``tls://`` scheduler address (checked by :func:`check_scheduler`) before the
    Dask client connects: its port must accept within :data:`CONNECT_TIMEOUT_S` and (tcp) send its handshake
    within :data:`HANDSHAKE_TIMEOUT_S` (a Dask server speaks first). Other schemes are left to the client.

    Raises
    ------
    TsgError
        The port refuses or cannot be reached, or accepts and stays silent (not a Dask scheduler).
    """
    m = re.fullmatch(r"(?:([A-Za-z][A-Za-z0-9+.-]*)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+)(?::([0-9]+))?/?",
                     address.strip())
    scheme = (m.group(1) or "tcp").lower() if m else ""
    if m is None or scheme not in ("tcp", "tls"):
        return
    host, port = m.group(2).strip("[]"), int(m.group(3) or DEFAULT_PORT)
    try:
        sock = socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S)
    except OSError as exc:
        why = f"no answer within {CONNECT_TIMEOUT_S:g} s" if isinstance(exc, TimeoutError) else (exc.strerror or exc)
        raise TsgError(f"--scheduler {address}: cannot connect to {host}:{port} ({why}); is a Dask scheduler "
                       "running there (`dask scheduler`)? check the address and port") from None
    with sock:
        if scheme == "tls":  # the client speaks first in TLS
            return
        sock.settimeout(HANDSHAKE_TIMEOUT_S)
        try:
            first = sock.recv(1)
        except OSError:  # a timeout or a reset
            first = b""
    if not first:
        raise TsgError(f"--scheduler {address}: {host}:{port} accepts connections but does not answer as a Dask "
                       f"scheduler (no handshake within {HANDSHAKE_TIMEOUT_S:g} s); check the address and port")


def _guarded(tree: ast.Module, line: int) -> bool | None:
    """Whether the top-level statement at ``line`` is under ``if __name__ == "__main__":`` (None: not found)."""
    def is_guard(node: ast.stmt) -> bool:
        t = getattr(node, "test", None)
        return isinstance(node, ast.If) and isinstance(t, ast.Compare) and len(t.comparators) == 1 \
            and {ast.unparse(t.left).strip(), ast.unparse(t.comparators[0]).strip()} \
            <= {"__name__", "'__main__'", '"__main__"'} and isinstance(t.ops[0], ast.Eq)

    def find(body: list[ast.stmt], inside: bool) -> bool | None:
        for node in body:
            if not node.lineno <= line <= (node.end_lineno or node.lineno):
                continue
            if isinstance(node, ast.If):
                blocks = [(node.body, inside or is_guard(node)), (node.orelse, inside)]
            else:
                blocks = [(getattr(node, f, None) or [], inside) for f in ("body", "orelse", "finalbody")]
                blocks += [(h.body, inside) for h in getattr(node, "handlers", None) or []]
            for sub, ins in blocks:
                found = find([n for n in sub if isinstance(n, ast.stmt)], ins)
                if found is not None:
                    return found
            return inside
        return None

    return find(tree.body, False)


def check_main_importable() -> None:
    """Refuse a driver whose ``__main__`` the own pool's workers cannot run again as they start.

    ``multiprocessing`` (spawn and forkserver) runs ``__main__.__file__`` in each worker unless
    ``__main__`` was imported by name (``python -m``); with no ``__file__`` (``python -c``, the
    interactive interpreter, Jupyter) nothing is run.

    Raises
    ------
    TsgError
        ``__main__.__file__`` is not a file (``<stdin>`` for ``python -``, or a script removed since):
        the message says to run a script file, ``python -c``, or to give an executor.
    """
    import multiprocessing.process

    main = sys.modules.get("__main__")
    if getattr(getattr(main, "__spec__", None), "name", None) is not None:
        return
    path = getattr(main, "__file__", None)
    if path is None:
        return
    full = path if os.path.isabs(path) else os.path.join(multiprocessing.process.ORIGINAL_DIR or os.getcwd(), path)
    if not os.path.isfile(full):
        what = "read from stdin" if path == "<stdin>" else f"{full}, which is not a file now"
        raise TsgError(f"the campaign's worker processes cannot start: each one runs the driver's script again "
                       f"(__main__: {what}); save the script as a file and run that (python script.py), use "
                       "python -c, or give an executor (e.g. a dask.distributed Client)")


def check_main_guard() -> None:
    """Refuse a call of ``run_campaign`` from the top level of a script without the ``__main__`` guard.

    Raises
    ------
    TsgError
        In the driver: the script's top-level statement that leads to this call is not
        under ``if __name__ == "__main__":`` (the message names the script and line). In a
        worker that imports the script again (``__mp_main__``): at once, with the same advice.
    """
    frame = sys._getframe(1)
    outer = None
    while frame is not None:
        name = frame.f_globals.get("__name__")
        if frame.f_code.co_name == "<module>" and name == "__mp_main__":
            raise TsgError(f"{frame.f_code.co_filename}: run_campaign called while a worker process imports this "
                           f"script (line {frame.f_lineno}); {GUARD_ADVICE}")
        if frame.f_code.co_name == "<module>" and name == "__main__":
            outer = frame
        frame = frame.f_back
    path = getattr(sys.modules.get("__main__"), "__file__", None)
    if outer is None or not path or os.path.abspath(outer.f_code.co_filename) != os.path.abspath(path):
        return
    try:
        with open(path, "rb") as fh:
            tree = ast.parse(fh.read(), path)
    except (OSError, SyntaxError, ValueError):
        return
    if _guarded(tree, outer.f_lineno) is False:
        raise TsgError(f"{path}, line {outer.f_lineno}: run_campaign is called at the script's top level; "
                       f"{GUARD_ADVICE}")


__all__ = ["WORKERS_PER_CPU", "SCHEMES", "Stopped", "stop_signals", "sigint_blocked", "worker_signals", "stop_pool",
           "cpu_count", "worker_count", "ROW_CELL_BYTES", "ROW_BYTES", "physical_memory", "check_driver_memory",
           "check_scheduler", "probe_scheduler", "CONNECT_TIMEOUT_S", "HANDSHAKE_TIMEOUT_S", "DEFAULT_PORT",
           "check_main_guard", "check_main_importable"]
