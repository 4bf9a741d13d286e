"""Writing the artifacts of a verified design: C header, JSON report, specialized step.

One call, :func:`write_artifacts`, does what ``tsgyro-rt synth --header --json --step``
does after the synthesis: every output is checked first (regular files, no two the
same, none the design file), the banners quote the command that regenerates them, and
the files appear all together or not at all (:func:`tsgyro_rt.export.write_files`).
"""

from __future__ import annotations

from pathlib import Path

from .codegen import step_text
from .export import check_outputs, header_text, report_json, synth_command, write_files
from .synth import SynthesisResult

__all__ = ["write_artifacts"]


def write_artifacts(result: SynthesisResult, header: str | Path | None = None, json: str | Path | None = None,
                    step: str | Path | None = None, design_path: str | Path | None = None) -> list[Path]:
    """Write the header, the JSON report and/or the specialized step of a verified design.

    Parameters
    ----------
    result : SynthesisResult
        A verified design (:func:`tsgyro_rt.synth.synthesize`).
    header, json, step : str or Path, optional
        Where to write the C gains header, the JSON report and the design-specialized
        ``tsg_step()``; None leaves that file out.
    design_path : str or Path, optional
        The design file as the user named it, for the banners' ``regenerate:`` line and
        the check that no output overwrites it (default: the design's source).

    Returns
    -------
    list of Path
        The files written, in the order header, json, step.

    Raises
    ------
    InputError
        If an output cannot be written as a regular file, two outputs are the same file,
        or an output is the design file; nothing is written then.
    """
    design = Path(design_path) if design_path is not None else Path(result.design.source)
    check_outputs({"--header": header, "--json": json, "--step": step}, {"design": design})
    command = synth_command(design, header=header, json=json, step=step)
    files: dict[Path, str | bytes] = {}
    if header is not None:
        files[Path(header)] = header_text(result, command)
    if json is not None:
        files[Path(json)] = report_json(result)
    if step is not None:
        files[Path(step)] = step_text(result, Path(header).name if header is not None else "", Path(step).name,
                                      command)
    write_files(files)
    return list(files)
