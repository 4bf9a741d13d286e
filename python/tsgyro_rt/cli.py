"""Command-line interface ``tsgyro-rt``: a thin layer over the Python API.

Every user error (:class:`~tsgyro_rt.errors.TsgError`) is printed as one line
``tsgyro-rt: error: ...`` on stderr with exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Callable, Sequence

from . import __version__
from .errors import TsgError

EPILOG = """\
data flow: DESIGN.toml -> synth (LMI gains, verified) -> header .h -> C step
  -> replay / vectors (golden data) -> sil (closed loop) -> bench (timing)

examples:
  tsgyro-rt synth gains/paper_case1.toml --header out/paper_case1.h --json out/paper_case1.json
  tsgyro-rt replay --design gains/paper_case1.toml --inputs in.csv --out out.csv
"""


def _cmd_synth(args: argparse.Namespace) -> int:
    from .design import load_design
    from .export import header_text, report_json, report_text, write_files
    from .synth import synthesize

    design = load_design(args.design)
    result = synthesize(design)
    print(report_text(result))
    files: dict[Path, str] = {}
    if args.header:
        files[Path(args.header)] = header_text(result)
    if args.json:
        files[Path(args.json)] = report_json(result)
    write_files(files)
    for p in files:
        print(f"wrote {p}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``tsgyro-rt`` (one sub-command per stage)."""
    ap = argparse.ArgumentParser(
        prog="tsgyro-rt",
        description="Observer-based fixed-time SMC for a T-S fuzzy MEMS gyroscope: "
                    "LMI gain synthesis, C header export, C step replay, SIL and timing.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=f"tsgyro-rt {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser("synth", help="synthesize and verify observer gains; export C header and JSON",
                       description="Read a design file, synthesize the observer gains L_i by LMIs "
                                   "(or verify given ones), verify every eigenvalue region, print a "
                                   "report, and write the C header and/or the JSON report. Nothing is "
                                   "written if anything fails.")
    p.add_argument("design", help="design file (TOML, DESIGN.md section 10), e.g. gains/paper_case1.toml")
    p.add_argument("--header", metavar="OUT.h", help="write the C gains header here")
    p.add_argument("--json", metavar="OUT.json", help="write the JSON synthesis report here")
    p.set_defaults(func=_cmd_synth)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``tsgyro-rt`` console script.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit code: 0 on success, 2 on a user error.
    """
    args = build_parser().parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return func(args)
    except TsgError as exc:
        print(f"tsgyro-rt: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("tsgyro-rt: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
