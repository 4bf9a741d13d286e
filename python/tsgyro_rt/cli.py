"""Command-line interface ``tsgyro-rt``: a thin layer over the Python API.

Every user error (:class:`~tsgyro_rt.errors.TsgError`) is printed as one line
``tsgyro-rt: error: ...`` on stderr with exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, NoReturn, Sequence

from . import __version__
from .errors import TsgError


def _design_or_default(design: str | None) -> str:
    """A --design argument, or the built-in gains/paper_case1.toml (a default that works from any folder)."""
    from .resources import gains_dir

    return design if design is not None else str(gains_dir() / "paper_case1.toml")

if TYPE_CHECKING:
    from .export import StagedFiles
    from .sil import SilSetup


EPILOG = """\
data flow: DESIGN.toml -> synth (LMI gains, verified) -> header .h -> C step
  -> replay / vectors (golden data) -> sil (closed loop) -> bench (timing)

examples:
  tsgyro-rt synth gains/paper_case1.toml --header out/paper_case1.h --json out/paper_case1.json
  tsgyro-rt replay --design gains/paper_case1.toml --inputs in.csv --out out.csv
  tsgyro-rt vectors --design gains/paper_case1.toml --out out/vectors
  tsgyro-rt compare
  tsgyro-rt sil paper_case1 --out out/sil/paper_case1
  tsgyro-rt bench --header gains/paper_case1.h --precision float --instructions --json out/bench_float.json
  tsgyro-rt fmu gains/paper_case1.toml --out out/paper_case1.fmu
  tsgyro-rt campaign stiffness_spread.toml --out out/campaign/stiffness_spread
"""


def _real(text: str) -> float:
    """argparse type of a real option: a decimal number (no digit separators, ASCII digits only)."""
    from .replay import parse_real

    x = parse_real(text)
    if x is None:
        raise argparse.ArgumentTypeError(f"not a decimal number: {text[:40]!r}")
    return x


def _count(text: str) -> int:
    """argparse type of a count or seed option: a decimal integer (ASCII digits, optional sign).

    The commands check the range, with a message that says it.
    """
    t = text.strip()
    digits = t[1:] if t[:1] in "+-" else t
    if not (digits.isascii() and digits.isdigit()) or len(t) > 30:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text[:40]!r}")
    return int(t)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line on stderr and exit 2, like every other error."""

    def error(self, message: str) -> NoReturn:
        """Print ``tsgyro-rt: error: ...`` with a pointer to ``--help`` and exit 2."""
        sys.stderr.write(f"tsgyro-rt: error: {message} (see `{self.prog} --help`)\n")
        sys.exit(2)


def _cmd_synth(args: argparse.Namespace) -> int:
    from .artifacts import write_artifacts
    from .design import load_design
    from .export import check_outputs, report_text
    from .synth import synthesize

    check_outputs({"--header": args.header, "--json": args.json, "--step": args.step}, {"design": args.design})
    result = synthesize(load_design(args.design))
    print(report_text(result))
    for p in write_artifacts(result, args.header, args.json, args.step, design_path=args.design):
        print(f"wrote {p}")
    return 0


def _controller(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    """Controller from --design (synthesized now) or --header (compiled with the core)."""
    from .controller import Controller

    if args.header:
        return Controller.from_header(args.header, precision=args.precision)
    return Controller.from_design_file(args.design, precision=args.precision)


def _xhat0(text: str | None):  # type: ignore[no-untyped-def]
    import numpy as np

    if text is None:
        return None
    from .replay import parse_real

    parsed = [parse_real(t) for t in text.split(",")]
    vals = [v for v in parsed if v is not None]
    if len(vals) != len(parsed):
        raise TsgError(f"--xhat0: expected 4 comma-separated numbers, got {text[:80]!r}")
    if len(vals) != 4 or not all(np.isfinite(vals)):
        raise TsgError(f"--xhat0: expected 4 finite comma-separated numbers, got {text!r}")
    return np.array(vals)


def _cmd_replay(args: argparse.Namespace) -> int:
    from .export import write_files
    from .replay import outputs_text, read_inputs, replay

    from .export import check_outputs

    check_outputs({"--out": args.out}, {"--inputs": args.inputs, "--header": args.header, "--design": args.design})
    Y, R, V = read_inputs(args.inputs)
    x0 = _xhat0(args.xhat0)
    ctl = _controller(args)
    res = replay(ctl, Y, R, V, x0)
    write_files({Path(args.out): outputs_text(res)})
    errs = int((res.status & 0xFF00).astype(bool).sum())
    print(f"replayed {len(Y)} steps ({ctl.precision}); {errs} with an error status; wrote {args.out}")
    return 0


def _cmd_vectors(args: argparse.Namespace) -> int:
    from .design import load_design
    from .export import StagedFiles, check_output_dir, child_path, header_text, json_text
    from ._files import earlier_run
    from .model import coefficients
    from .params import from_synthesis
    from .resources import csrc_dir
    from .synth import synthesize
    from .vectors import build_command, golden_vectors, vectors_c_source

    if not 10 <= args.steps <= 1_000_000:
        raise TsgError(f"--steps: need at least 10 vectors (and at most 1,000,000), got {args.steps}")
    if args.seed < 0:
        raise TsgError(f"--seed: must be >= 0, got {args.seed}")
    out = Path(args.out)
    check_output_dir(out)
    csrc = csrc_dir()  # for the build command printed at the end: fail before anything is written
    design = load_design(args.design)
    hname = f"{design.name}.h"
    header = child_path(out, hname)
    # only files an earlier vectors run wrote (vectors.json records their size and sha256) are overwritten;
    # any other file by an output's name, or a link, is refused before anything is computed
    owned = earlier_run(out, (hname, "tsg_vectors.c", VECTORS_MARKER), VECTORS_MARKER)
    with StagedFiles(inputs=[Path(args.design)], into=out, owned=owned) as stage:
        for target in (header, out / "tsg_vectors.c", out / VECTORS_MARKER):
            stage.path(target)
        stage.discard()
    result = synthesize(design)
    vecs = golden_vectors(from_synthesis(result), coefficients(design.plant), args.steps, seed=args.seed)
    with StagedFiles(inputs=[Path(args.design)], into=out, owned=owned) as stage:
        stage.write_text(header, header_text(result))
        stage.write_text(out / "tsg_vectors.c", vectors_c_source(vecs, hname, design.name, design.sha256))
        stage.write_text(out / VECTORS_MARKER, json_text({"design": design.name, "steps": args.steps,
                                                          "seed": args.seed, "files": stage.records(out)}))
        stage.commit()
    print(f"wrote {len(vecs)} golden vectors of {design.name} to {out}/tsg_vectors.c (+ {hname}, {VECTORS_MARKER})")
    print("build and run on the host:")
    print("  " + " ".join(build_command(out, csrc, out / "replay")) + f" && {out / 'replay'}")
    return 0


#: The file of a vectors folder that records the files the run wrote (see :func:`tsgyro_rt._files.earlier_run`).
VECTORS_MARKER = "vectors.json"


def _cmd_compare(args: argparse.Namespace) -> int:
    from .design import load_design
    from .equivalence import compare_random, compare_run, float_error, random_walk
    from .model import coefficients
    from .params import from_synthesis
    from .scenario import CASE1_X0, reference_closed_loop
    from .synth import synthesize

    if args.seed < 0:
        raise TsgError(f"--seed: must be >= 0, got {args.seed}")
    if not 2 <= args.random_steps <= 10_000_000:
        raise TsgError(f"--random-steps: need at least 2 (and at most 10,000,000), got {args.random_steps}")
    if not 1 <= args.trace_steps <= 10_000_000:
        raise TsgError(f"--trace-steps: need at least 1 (and at most 10,000,000), got {args.trace_steps}")
    design = load_design(_design_or_default(args.design))
    sp = from_synthesis(synthesize(design))
    coef = coefficients(design.plant)
    trace = reference_closed_loop(sp, coef, args.trace_steps)
    rows = [("random + edge steps", compare_random(sp, args.random_steps // 2, seed=args.seed)),
            ("random walk", compare_run(sp, *random_walk(args.random_steps, seed=args.seed + 1))),
            ("case-1 closed loop", compare_run(sp, *trace, xhat0=CASE1_X0))]
    print(f"C double build vs numpy reference ({design.name}):")
    for name, c in rows:
        print(f"  {name:22s} {c.steps:7d} steps  bit-identical {c.identical:7d}  "
              f"max rel diff {c.max_rel_diff:.3g}  status mismatches {c.status_mismatches}")
    fe = float_error(sp, *trace, xhat0=CASE1_X0)
    print(f"C float build vs double reference, {fe.steps} steps of the case-1 closed loop "
          "(max |err| / max |signal| over the run):")
    print(f"  u {fe.u_rel:.3g}   xhat {fe.xhat_rel:.3g}   lhat {fe.lhat_rel:.3g}")
    bad = sum(c.identical != c.steps or c.status_mismatches for _, c in rows)
    return 1 if bad else 0


def _cmd_sil(args: argparse.Namespace) -> int:
    import re

    from . import metrics, sil
    from .scenario import BUILTIN, load_scenario

    if args.show:
        if args.scenario not in BUILTIN:
            raise TsgError(f"--show prints a built-in scenario ({', '.join(BUILTIN)}), not {args.scenario!r}")
        from .resources import gains_dir

        text = BUILTIN[args.scenario]
        gains = gains_dir()
        for key in ("design", "header", "step"):  # absolute paths: the template works wherever it is saved
            text = re.sub(rf'^{key} = "([^"]+)"', lambda m: f'{key} = "{(gains / m.group(1)).as_posix()}"',
                          text, flags=re.MULTILINE)
        print(text, end="")
        return 0
    import math

    from ._files import check_free_space
    from .campaign_exec import Stopped, stop_signals
    from .export import StagedFiles, check_output_dir, child_path, plan_run_folder, remove_stale

    sc = load_scenario(args.scenario)
    pil_notes: list[str] = []
    if args.target is None:
        for opt, given in (("--mhz", args.mhz is not None), ("--specialized", args.specialized)):
            if given:
                raise TsgError(f"{opt} is an option of --target cortex-m4f (processor-in-the-loop)")
    else:
        from . import pil

        if args.mhz is not None and not (args.mhz > 0 and math.isfinite(args.mhz)):
            raise TsgError(f"--mhz must be a finite number > 0, got {args.mhz}")
        sc, pil_notes = pil.pil_scenario(sc)
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        raise TsgError(f"--duration must be a finite number > 0, got {args.duration}")
    if args.trace_every is not None and not 1 <= args.trace_every < 2 ** 53:
        raise TsgError(f"--trace-every must be >= 1 and below 2^53, got {args.trace_every}")
    if args.out is not None and not args.out.strip():
        raise TsgError("--out: empty folder name; give the sil output folder (or leave --out out: out/sil/NAME)")
    out = Path(args.out) if args.out is not None else child_path(Path("out") / "sil", sc.name)
    check_output_dir(out)
    scenario_file = None if args.scenario in BUILTIN else Path(args.scenario)
    inputs = (scenario_file, sc.design, sc.header, sc.step)
    writes = {*SIL_FILES} - ({"inputs.csv"} if not args.save_inputs else set()) - (FIGURES if args.no_plots else set())
    replace, owned = plan_run_folder(out, SIL_FILES, "metrics.json", args.force, inputs, writes=writes)
    setup = sil.prepare(sc, duration=args.duration, trace_every=args.trace_every, plots=not args.no_plots)
    check_free_space(out, sil.output_bytes(setup.steps, setup.trace_every, args.save_inputs, not args.no_plots),
                     "the outputs (traces.npz" + (", inputs.csv" if args.save_inputs else "") + ")")
    step = setup.ctl.step_file
    head = (f"sil {sc.name}: design {sc.design.name}" + (f", header {sc.header.name}" if sc.header else "")
            + (f", specialized step {step.name}" if step is not None else "")
            + f", {sc.precision}, {setup.steps * setup.h:g} model time ({setup.steps:,} steps"
            + (f", traces keep every {setup.trace_every}-th" if setup.trace_every > 1 else "") + ")")
    print(head)
    for note in pil_notes + setup.notes:
        print(f"tsgyro-rt: warning: {note}", file=sys.stderr)
    # every output goes to a temporary name (a folder that replaces out/ as a whole) and into place at the end;
    # SIGTERM and SIGHUP stop the run as Ctrl-C does: the temporary files are deleted
    try:
        with stop_signals(), StagedFiles(inputs=inputs, replace=out if replace else None,
                                         into=None if replace else out, owned=owned) as stage:
            try:
                m, written = _sil_outputs(args, setup, out, stage, report=lambda m: _sil_report(m, sc.paper, [head]))
            except OSError as exc:  # a failure no write named (the staged files are deleted)
                raise TsgError(f"cannot write the outputs in {out}: {exc.strerror or exc}; nothing written") from None
            report = _sil_report(m, sc.paper, [head])
            stage.commit()
            if not replace:  # --force: the earlier run's files (as it listed them) that this one did not write
                remove_stale(out, owned, written)
    except Stopped as exc:
        print(f"tsgyro-rt: sil {exc}; nothing written", file=sys.stderr)
        return 128 + exc.signum
    for note in stage.notes:
        print(f"tsgyro-rt: warning: {note}", file=sys.stderr)
    print(report, end="")
    print(f"wrote {out}/: {', '.join(written)}")
    return 0


#: The files a sil run writes into its folder (a folder of these and metrics.json is replaced as a whole).
SIL_FILES = ("traces.npz", "metrics.json", "inputs.csv", "states.png", "errors.png", "errors_log.png",
             "disturbance.png", "control.png", "report.txt")
#: The figures among them.
FIGURES = {"states.png", "errors.png", "errors_log.png", "disturbance.png", "control.png"}


def _sil_report(m: dict[str, Any], paper: Any, head: list[str]) -> str:
    """report.txt of a sil run: ``head``, the comparison table, the summary and the target's line."""
    from . import metrics

    lines = [*head, metrics.comparison_table(m, paper), *metrics.summary_lines(m)]
    if "target" in m:
        t = m["target"]
        lines.append(f"target {t['target']} ({t['step']} step, emulated): cycles per step median "
                     f"{t['cycles_median']:.0f} max {t['cycles_max']} of {t['budget_cycles']:.0f} at {t['mhz']:g} "
                     f"MHz, deadline misses {t['deadline_misses']}, stack {t['stack_bytes_measured']} bytes "
                     "measured (the host step times above are the emulator's)")
    return "\n".join(lines) + "\n"


def _sil_outputs(args: argparse.Namespace, setup: SilSetup, out: Path, stage: StagedFiles,
                 report: Callable[[dict[str, Any]], str] | None = None) -> tuple[dict[str, Any], list[str]]:
    """Run a prepared SIL run and write its outputs to the temporary files of ``stage``.

    ``report``: the text of report.txt from the metrics (None: no report.txt). metrics.json,
    written last, maps under ``"files"`` each other file staged in ``out`` to its size and
    sha256; a later run deletes or overwrites only these, and only while unchanged (see
    :func:`tsgyro_rt._files.earlier_run`)."""
    from . import metrics, sil
    from .export import json_text

    written = ["traces.npz", "metrics.json"]
    target: dict[str, Any] | None = None

    def execute(inputs: Any = None) -> Any:
        nonlocal target
        if getattr(args, "target", None) is None:  # `campaign --only` runs on the host
            return sil.execute(setup, progress=sil.progress_printer(), inputs=inputs)
        from . import pil

        run, res = pil.run(setup, mhz=pil.DEFAULT_MHZ if args.mhz is None else args.mhz,
                           specialized=args.specialized, progress=sil.progress_printer(), inputs=inputs)
        target = res.metrics_block()
        return run

    if args.save_inputs:
        with stage.open(out / "inputs.csv") as fh:
            run = execute(fh)
        written.append("inputs.csv")
    else:
        run = execute()
    m = metrics.compute(run)
    if target is not None:
        m["target"] = target
    with stage.open(out / "traces.npz", "wb") as fh:
        run.save_npz(fh)
    if not args.no_plots:
        from .plots import write_figures

        try:
            written += [p.name for p in write_figures(run, out, stage=stage)]
        except (TsgError, OSError, MemoryError):
            raise
        except Exception as exc:  # a plotting library failure: one line, nothing written
            raise TsgError(f"cannot draw the figures ({type(exc).__name__}: {exc}); nothing written "
                           "(--no-plots skips them)") from None
    if report is not None:
        stage.write_text(out / "report.txt", report(m))
        written.append("report.txt")
    stage.write_text(out / "metrics.json", json_text({**m, "files": stage.records(out)}))
    return m, written


def _step_beside(header: Path) -> Path:
    """The specialized step file that belongs to a header (``<stem>_step.c`` in its folder)."""
    from .codegen import step_file_name

    if not header.is_file():
        raise TsgError(f"{header}: header file not found")
    step = header.parent / step_file_name(header)
    if not step.is_file():
        raise TsgError(f"{step}: no specialized step beside {header.name}; write it with "
                       f"`tsgyro-rt synth DESIGN.toml --header {header} --step {step}`")
    return step


def _cmd_bench_target(args: argparse.Namespace) -> int:
    """``bench --target cortex-m4f``: cross build, emulated step timing, budget check."""
    import json
    import math

    from . import target

    steps = 1000 if args.steps is None else args.steps
    if steps < 1000:
        print(f"note: {steps} steps; >= 1000 give a representative figure", file=sys.stderr)
    mhz = 168.0 if args.mhz is None else args.mhz
    if not (mhz > 0 and math.isfinite(mhz)):
        raise TsgError(f"--mhz must be a finite number > 0, got {mhz}")
    if args.loop_hz is not None and not (args.loop_hz > 0 and math.isfinite(args.loop_hz)):
        raise TsgError(f"--loop-hz must be a finite number > 0, got {args.loop_hz}")
    header = Path(args.header) if args.header else target.default_header()
    rep = target.report(mhz=mhz, loop_hz=args.loop_hz, steps=steps, header=header,
                        fast_pow=not args.libm_pow, step=_step_beside(header) if args.specialized else None)
    print(target.format_report(rep))
    if args.json:
        from .export import write_files

        write_files({Path(args.json): json.dumps(rep, indent=2) + "\n"})
        print(f"wrote {args.json}")
    return 0


def _cmd_fmu(args: argparse.Namespace) -> int:
    from .fmu import write_fmu

    info = write_fmu(args.design, args.out, precision=args.precision, specialized=args.specialized)
    where = f"binary {info.platform}" if info.platform else "sources only (no binary for this host)"
    print(f"wrote {info.path}: FMI 2.0 co-simulation FMU {info.model_identifier} ({args.precision}"
          + (", specialized step" if args.specialized else "") + f"), step size h = {info.h!r}, "
          f"u1..u{info.nu}, {where}, guid {info.guid}")
    return 0


def _cmd_campaign(args: argparse.Namespace) -> int:
    """``campaign``: run a campaign file (or one of its runs with --only) and print its report (exit 1 when a
    chunk failed, 128 + N when stopped by signal N)."""
    from . import campaign, campaign_exec

    if args.runs is not None and not 1 <= args.runs <= campaign.MAX_RUNS:
        raise TsgError(f"--runs must be in [1, {campaign.MAX_RUNS}], got {args.runs}")
    if args.workers is not None and not 1 <= args.workers <= 4096:
        raise TsgError(f"--workers must be in [1, 4096], got {args.workers}")
    if args.scheduler is not None and args.workers is not None:
        raise TsgError("--workers sizes the local process pool; a Dask cluster (--scheduler) has its own workers")
    if args.only is not None:  # one sil run on the host: the executor options do not apply
        for opt, given in (("--workers", args.workers is not None), ("--scheduler", args.scheduler is not None),
                           ("--resume", args.resume)):
            if given:
                raise TsgError(f"{opt} does not apply to --only (one run as a sil run on this host)")
    if args.out is not None and not args.out.strip():
        raise TsgError("--out: empty folder name; give the campaign's output folder")
    address = campaign_exec.check_scheduler(args.scheduler) if args.scheduler is not None else None
    camp = campaign.load_campaign(args.file, args.runs, campaign.check_printer())  # every input read once, here
    out = Path(args.out) if args.out is not None else Path("out") / "campaign" / camp.name
    if args.only is not None:
        return _campaign_only(args, camp, out)
    executor = None
    if address is not None:
        try:
            from distributed import Client
        except ImportError:
            raise TsgError(f"--scheduler needs dask distributed: {campaign.EXTRA_INSTALL}") from None
        campaign_exec.probe_scheduler(address)  # a refused or silent port fails within seconds
        try:
            executor = Client(address, timeout=30)
        except (OSError, TimeoutError, ValueError) as exc:
            raise TsgError(f"--scheduler {address}: cannot connect ({exc})") from None
    try:
        res = campaign.run_campaign(camp, out, executor, resume=args.resume, workers=args.workers,
                                    plots=not args.no_plots, progress=campaign.progress_printer())
    except campaign_exec.Stopped as exc:
        print(f"tsgyro-rt: campaign {exc}; the chunks written are complete (--resume finishes it)", file=sys.stderr)
        return 128 + exc.signum
    finally:
        if executor is not None:
            executor.close()
    for d in res.summary.get("damaged_chunks", []):
        print(f"tsgyro-rt: warning: {d}", file=sys.stderr)
    print(campaign.report_text(res.summary), end="")
    parents = {p.parent for p in res.files}  # worst/ and figures/ only where something was written
    print(f"wrote {out}/: runs/ (Parquet), summary.json, report.txt"
          + "".join(f", {d}/" for d in ("worst", "figures") if res.out / d in parents))
    if res.summary["failed_chunks"]:
        print(f"tsgyro-rt: error: {len(res.summary['failed_chunks'])} chunks failed twice; their runs are "
              "missing (see summary.json failed_chunks; --resume retries them)", file=sys.stderr)
        return 1
    return 0


def _campaign_only(args: argparse.Namespace, camp: Any, out: Path) -> int:
    """``campaign --only RUN``: one run as a sil run (traces, metrics, figures, and its scenario file)."""
    from . import campaign, metrics, sil
    from .export import StagedFiles, check_output_dir, check_run_folder

    if not 0 <= args.only < camp.runs:
        raise TsgError(f"--only: run {args.only} is not a run of {camp.name} (0 to {camp.runs - 1})")
    if (out / "manifest.json").exists():  # the run of the campaign in DIR, not of another one
        campaign.check_manifest(out, camp)
    target = out / f"run{args.only}"
    check_output_dir(target)  # a folder of an earlier --only run is replaced as a whole, any other one refused
    check_run_folder(target, (*SIL_FILES, "scenario.toml"), "metrics.json", inputs=(Path(args.file),),
                     force_option=None)
    sc = campaign.run_scenario(camp, args.only)
    setup = sil.prepare(sc, duration=camp.duration, plots=not args.no_plots)
    print(f"campaign {camp.name}, run {args.only}: sil {sc.name} ({setup.steps:,} steps)")
    sil_args = argparse.Namespace(save_inputs=False, no_plots=args.no_plots)
    with StagedFiles(inputs=(Path(args.file),), replace=target) as stage:
        inputs = {p.role: out / "inputs" / Path(p.path).name for p in camp.inputs}  # the copies of the campaign's
        rel = {k: f"../inputs/{v.name}" for k, v in inputs.items() if v.is_file()}   # folder, relative: it can move
        stage.write_text(target / "scenario.toml", campaign.run_scenario_text(camp, args.only, rel))
        m, written = _sil_outputs(sil_args, setup, target, stage)
        stage.commit()
    print(metrics.comparison_table(m, sc.paper))
    for line in metrics.summary_lines(m):
        print(line)
    print(f"wrote {target}/: scenario.toml, {', '.join(written)}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    import tempfile

    import numpy as np

    from .bench import Budget, Trace, case1_trace, report_text, run_bench, write_json
    from .controller import Controller
    from .design import load_design
    from .export import header_text, read_header
    from .params import from_synthesis
    from .replay import read_inputs
    from .resources import gains_dir
    from .synth import synthesize

    if args.steps is not None and not 1 <= args.steps <= 100_000_000:
        raise TsgError(f"--steps: need at least 1 timed step (and at most 100,000,000), got {args.steps}")
    if args.json:
        from .export import check_outputs

        step = None  # the specialized step the bench compiles is an input too
        if args.specialized and (args.header or args.target is not None):
            from .target import default_header

            step = _step_beside(Path(args.header) if args.header else default_header())
        check_outputs({"--json": args.json}, {"--header": args.header, "--design": args.design, "--trace": args.trace,
                                              "--specialized (its step file)": step})
    if args.target is not None:
        return _cmd_bench_target(args)
    for opt, given in (("--mhz", args.mhz is not None), ("--loop-hz", args.loop_hz is not None),
                       ("--libm-pow", args.libm_pow)):
        if given:
            raise TsgError(f"{opt} is an option of --target cortex-m4f (the host bench times the host's clock)")
    args.steps = 100_000 if args.steps is None else args.steps
    if not 1 <= args.trace_steps <= 10_000_000:
        raise TsgError(f"--trace-steps: need at least 1 step (and at most 10,000,000), got {args.trace_steps}")
    if args.xhat0 is not None and not args.trace:
        raise TsgError("--xhat0: only with --trace (the default case-1 trace starts at the case-1 state)")
    x0 = _xhat0(args.xhat0)
    if args.time_scale is not None and not (args.time_scale > 0 and args.time_scale < float("inf")):
        raise TsgError(f"--time-scale: must be a positive number of seconds per model unit, got {args.time_scale}")
    with tempfile.TemporaryDirectory(prefix="tsg-bench-") as tmp:
        if args.header:
            header = Path(args.header)
            if not header.is_file():
                raise TsgError(f"{header}: header file not found")
            ctl = Controller.from_header(header, precision=args.precision, fast_pow=args.fast_pow,
                                         step=_step_beside(header) if args.specialized else None)
            plant_design = load_design(gains_dir() / "paper_case1.toml")
            time_scale = read_header(header).time_scale
            name = header.name
        else:
            args.design = _design_or_default(args.design)
            design = load_design(args.design)
            result = synthesize(design)
            plant_design = design
            time_scale = design.time_scale
            name = Path(args.design).name
            header = Path(tmp) / f"{design.name}.h"
            header.write_text(header_text(result), encoding="utf-8")
            if args.specialized:
                from .codegen import step_file_name, step_text

                step = header.parent / step_file_name(header)
                step.write_text(step_text(result, header.name, step.name), encoding="utf-8")
                ctl = Controller.from_header(header, precision=args.precision, fast_pow=args.fast_pow, step=step)
            else:
                ctl = Controller(from_synthesis(result), precision=args.precision, fast_pow=args.fast_pow)
        if args.time_scale is not None:
            time_scale = args.time_scale
        if time_scale is None:
            raise TsgError(f"{header}: no TSG_<NAME>_TIME_SCALE macro; pass --time-scale")
        if args.trace:
            Y, R, V = read_inputs(args.trace)
            trace = Trace(Y, R, V, np.zeros(4) if x0 is None else x0, f"{args.trace} ({len(Y)} steps)")
        else:
            trace = case1_trace(ctl.params, plant_design, args.trace_steps)
        budget = Budget(h=ctl.params.h, time_scale=time_scale, w0=plant_design.plant.w0)
        res = run_bench(ctl, trace, budget, design=name, steps=args.steps, header=header,
                        instructions=args.instructions)
    print(report_text(res))
    if args.json:
        write_json(res, Path(args.json))
        print(f"wrote {args.json}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``tsgyro-rt`` (one sub-command per stage)."""
    ap = _Parser(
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
    p.add_argument("--step", metavar="OUT_step.c",
                   help="also write a design-specialized tsg_step() (constants folded in, bit-identical to "
                        "the generic step; build it with csrc/ and -DTSG_SPECIALIZED_STEP; tsg_init then "
                        "accepts only this design's constants)")
    p.set_defaults(func=_cmd_synth)

    p = sub.add_parser("replay", help="run the compiled C step over a CSV of step inputs",
                       description="Run the compiled C step over a CSV of inputs (columns "
                                   "y1,y2,r1,r2,r3,r4,v1,v2,v3,v4; header row optional; one row a step) and "
                                   "write u1..u4,xhat1..xhat4,lhat1,lhat2,status per step (u1,u2,xhat1..: the forces on x "
                                   "and y, for a force design; state after the step, 17 significant digits). lhat starts at 0, xhat at --xhat0 (default 0). "
                                   "NaN/Inf cells are allowed: the step reports them in its status.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--design", metavar="D.toml", help="design file (synthesized now)")
    src.add_argument("--header", metavar="H.h", help="generated gains header (compiled with the core, cached)")
    p.add_argument("--inputs", required=True, metavar="IN.csv", help="step inputs")
    p.add_argument("--out", required=True, metavar="OUT.csv", help="where to write the outputs")
    p.add_argument("--xhat0", metavar="a,b,c,d", help="initial state estimate (default 0,0,0,0)")
    p.add_argument("--precision", choices=("double", "float"), default="double", help="build of the core (default double)")
    p.set_defaults(func=_cmd_replay)

    p = sub.add_parser("vectors", help="write golden vectors (C source) for the C replay program",
                       description="Compute golden step vectors with the numpy reference (a case-1 closed-loop "
                                   "trajectory, random and edge cases, non-finite inputs) and write them as "
                                   "DIR/tsg_vectors.c with the design's header. csrc/host/tsg_vector_replay.c "
                                   "runs them through the core and prints 'N passed, N failed'.")
    p.add_argument("--design", required=True, metavar="D.toml", help="design file")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--steps", type=_count, default=1000, metavar="N", help="number of vectors (default 1000)")
    p.add_argument("--seed", type=_count, default=0, help="seed of the random cases, >= 0 (default 0)")
    p.set_defaults(func=_cmd_vectors)

    p = sub.add_parser("compare", help="C step vs numpy reference: bit-identity and float-build error",
                       description="Run the C core (double) and the numpy reference on random/edge steps, a "
                                   "long random walk and a case-1 closed loop, and print the largest relative "
                                   "difference; then the float build's error against the double reference. "
                                   "Exit code 1 if the double build is not bit-identical.")
    p.add_argument("--design", default=None, metavar="D.toml",
                   help="design file (default: the built-in gains/paper_case1.toml)")
    p.add_argument("--random-steps", type=_count, default=10000, metavar="N", help="random steps (default 10000)")
    p.add_argument("--trace-steps", type=_count, default=1000, metavar="N", help="closed-loop steps (default 1000)")
    p.add_argument("--seed", type=_count, default=0, help="seed of the random steps, >= 0 (default 0)")
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("sil", help="software-in-the-loop run: the C step closed around the nonlinear plant",
                       description="Close the loop around the nonlinear gyroscope (cubic springs, RK4 "
                                   "substeps, ZOH input) with the compiled C step, timed in C against the "
                                   "budget h * time_scale. Writes traces.npz, metrics.json and PNG figures, and "
                                   "prints a 'metric | this run | paper' table (the paper's errors are "
                                   "s = X_r - Xhat; the true error X_r - X is reported beside them).")
    p.add_argument("scenario", help="built-in scenario (paper_case1, paper_case2, force_case1, force_case2, "
                                    "paper_case1_aug, force_case1_aug) or a "
                                    "scenario file (TOML)")
    p.add_argument("--duration", type=_real, metavar="T", help="run length in model time (default: the scenario's)")
    p.add_argument("--out", metavar="DIR", help="output folder (default out/sil/NAME)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--force", action="store_true",
                   help="write into the --out folder, keeping its files other than an earlier sil run's (a file "
                        "with an output's name that no earlier run wrote is refused; without --force a folder of an "
                        "earlier run is replaced as a whole, any other one refused)")
    p.add_argument("--show", action="store_true", help="print the built-in scenario file (a template) and exit")
    p.add_argument("--save-inputs", action="store_true",
                   help="also write the step inputs as a replay CSV (inputs.csv: y, r, v), e.g. for "
                        "`tsgyro-rt replay` or `tsgyro-rt bench --trace`")
    p.add_argument("--trace-every", type=_count, metavar="N",
                   help="keep every N-th step in traces.npz and the figures (default: the scenario's "
                        "trace_every, else 1 up to 200,000 steps and as many as keep 200,000 rows beyond; the "
                        "metrics always cover every step)")
    p.add_argument("--target", choices=("cortex-m4f",),
                   help="processor-in-the-loop: run the controller on the emulated Cortex-M4F (float core, "
                        "-DTSG_FAST_POW, as `bench --target`) every period, the plant on the host; metrics.json "
                        "gets a target block (cycles, budget, deadline misses, stack)")
    p.add_argument("--mhz", type=_real, default=None, help="--target: core clock in MHz of the budget (default 168)")
    p.add_argument("--specialized", action="store_true",
                   help="--target: run the design-specialized step (as `tsgyro-rt synth --step` writes it) instead "
                        "of the generic tsg_step")
    p.set_defaults(func=_cmd_sil)
    p = sub.add_parser("bench", help="time one C step against the real-time budget (DESIGN.md section 8)",
                       description="Time the compiled C step over a recorded input trace (default: the case-1 "
                                   "closed loop of the numpy reference around the RK4 plant), every step with the "
                                   "monotonic clock after a warm-up, and print median, p99, p99.9 and max ns per "
                                   "step (raw, and net of the measured clock overhead), the budget h * time_scale "
                                   "and h / w0 with the utilization, the highest loop rate of this host, the cost "
                                   "of one step called from Python through cffi, and the numpy reference step "
                                   "with its ratio to C. --instructions adds instructions per step from valgrind "
                                   "callgrind (a count that does not depend on the machine's noise).")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--design", metavar="D.toml", default=None,
                     help="design file, synthesized now (default: the built-in gains/paper_case1.toml)")
    src.add_argument("--header", metavar="H.h",
                     help="generated gains header, compiled with the core (cached); the trace and w0 then come "
                          "from gains/paper_case1.toml's plant")
    p.add_argument("--precision", choices=("double", "float"), default="double",
                   help="build of the core (default double)")
    p.add_argument("--steps", type=_count, default=None, metavar="N",
                   help="timed steps (default 100000; with --target emulated steps, default 1000)")
    p.add_argument("--trace-steps", type=_count, default=10_000, metavar="N",
                   help="length of the default case-1 trace (default 10000; it repeats over --steps)")
    p.add_argument("--trace", metavar="IN.csv",
                   help="use a recorded trace instead (replay input CSV: y1,y2,r1..r4,v1..v4, e.g. the inputs.csv of "
                        "`tsgyro-rt sil ... --save-inputs`)")
    p.add_argument("--xhat0", metavar="a,b,c,d", help="initial estimate for --trace (default 0,0,0,0)")
    p.add_argument("--time-scale", type=_real, metavar="S",
                   help="seconds of wall time per model unit (default: the design's [timing].time_scale)")
    p.add_argument("--instructions", action="store_true",
                   help="also count instructions per step with valgrind --tool=callgrind (needs valgrind)")
    p.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    p.add_argument("--target", choices=("cortex-m4f",),
                   help="instead of the host: cross-compile the float core (arm-none-eabi-gcc) and count "
                        "instructions and cycles per step on an emulated Cortex-M4F (unicorn), 1000 steps "
                        "by default")
    p.add_argument("--mhz", type=_real, default=None, help="--target: core clock in MHz (default 168)")
    p.add_argument("--loop-hz", type=_real, default=None,
                   help="--target: loop rate (default 1/(h * time_scale) of the header: 100 kHz)")
    p.add_argument("--libm-pow", action="store_true",
                   help="--target: build without -DTSG_FAST_POW (libm exp2f/log2f instead of the fast powers)")
    p.add_argument("--fast-pow", action="store_true",
                   help="host: time the core built with -DTSG_FAST_POW (the fast float powers; what the "
                        "Cortex-M4F build uses)")
    p.add_argument("--specialized", action="store_true",
                   help="time the design-specialized step (tsgyro-rt synth --step) instead of the generic "
                        "tsg_step: with --header H.h the file H_step.c beside it (with --target too; default "
                        "gains/paper_case1_step.c), with --design one generated now")
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser("fmu", help="write an FMI 2.0 co-simulation FMU of the controller (Simulink, OpenModelica, ...)",
                       description="Synthesize a design and write an FMI 2.0 co-simulation FMU of its control step "
                                   "(docs/fmu.md): inputs y1 y2 r1..r4 v1..v4 set at t_k, doStep(t_k, h) runs "
                                   "one step, then the outputs are that step's u and the state after it (xhat, "
                                   "lhat, status). The archive holds the C sources and a linux64 binary; the file "
                                   "is written all or nothing.")
    p.add_argument("design", help="design file (TOML), e.g. gains/paper_case1.toml")
    p.add_argument("--out", required=True, metavar="NAME.fmu", help="the FMU file to write (must end in .fmu)")
    p.add_argument("--precision", choices=("double", "float"), default="double",
                   help="build of the core in the FMU (default double)")
    p.add_argument("--specialized", action="store_true",
                   help="use the design-specialized step (as `tsgyro-rt synth --step` writes it) instead of the "
                        "generic tsg_step")
    p.set_defaults(func=_cmd_fmu)

    p = sub.add_parser("campaign", help="Monte Carlo / grid campaign of a scenario: Parquet rows, yield report",
                       description="Run a campaign file (docs/campaigns.md): many runs of one scenario with "
                                   "parameters drawn or on a grid, in chunks on a local process pool or a Dask "
                                   "cluster. Writes DIR/runs/*.parquet (one row per run), summary.json, "
                                   "report.txt, figures/ and worst/*.toml (scenario files of the 5 runs with "
                                   "the largest true_position_max, for `tsgyro-rt sil`). Needs the 'campaign' "
                                   "extra (pip install 'tsgyro-rt[campaign]').")
    p.add_argument("file", metavar="FILE.toml", help="campaign file")
    p.add_argument("--out", metavar="DIR", help="output folder (default out/campaign/NAME; must not exist "
                                                "unless --resume)")
    p.add_argument("--runs", type=_count, metavar="N", help="samples (per grid point) instead of the file's runs")
    p.add_argument("--workers", type=_count, metavar="N", help="processes of the local pool (default: the CPU "
                                                               "count)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask distributed cluster, e.g. "
                                                          "tcp://host:8786 (workers need tsgyro-rt installed)")
    p.add_argument("--resume", action="store_true", help="finish the campaign in DIR: skip the chunks written "
                                                         "(the campaign file must be unchanged)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--only", type=_count, metavar="RUN", help="re-run run RUN alone as a sil run (traces, "
                                                              "metrics, figures) into DIR/runRUN/")
    p.set_defaults(func=_cmd_campaign)
    return ap


def _show_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                  file: Any = None, line: str | None = None) -> None:
    """A Python warning (e.g. numpy's overflow on an extreme design) as one ``tsgyro-rt: warning:`` line."""
    where = Path(filename).name
    print(f"tsgyro-rt: warning: {message} ({category.__name__} in {where}:{lineno})", file=sys.stderr)


def _one_line(message: str) -> str:
    """An error message as one line; a multi-line one (compiler output) keeps its first line.

    The rest is printed too when ``TSGYRO_RT_VERBOSE`` is set, after the line.
    """
    import os

    first, _, rest = message.strip().partition("\n")
    if not rest:
        return first
    more = rest.count("\n") + 1
    if os.environ.get("TSGYRO_RT_VERBOSE"):
        return first + "\n" + rest
    return f"{first} [{more} more lines of detail: run with TSGYRO_RT_VERBOSE=1 to see them]"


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
    import warnings

    args = build_parser().parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning  # one line each, as our own warnings, once per place
            return func(args)
    except TsgError as exc:
        print(f"tsgyro-rt: error: {_one_line(str(exc))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("tsgyro-rt: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `tsgyro-rt sil ... | head`: exit as a shell reports SIGPIPE
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except UnicodeError as exc:  # a file name or text that is not UTF-8 (e.g. a path of undecodable bytes)
        print(f"tsgyro-rt: error: a file name or text that is not valid UTF-8 ({exc.reason}); rename it",
              file=sys.stderr)
        return 2
    except OSError as exc:  # a file or folder the command could not read or write
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"tsgyro-rt: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2


__all__ = ["EPILOG", "build_parser", "main"]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
