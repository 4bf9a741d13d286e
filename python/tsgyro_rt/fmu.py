"""FMI 2.0 co-simulation FMU of the controller (``tsgyro-rt fmu``, docs/fmu.md).

An FMU is a zip archive of:

- ``modelDescription.xml``: modelIdentifier = the design name; the inputs
  ``y1 y2 r1..r4 v1..v4`` (discrete), the outputs ``u1..u<nu>``, ``xhat1..4``,
  ``lhat1``, ``lhat2`` and ``status`` (Integer), the fixed parameters
  ``xhat0_1..xhat0_4`` (default 0), DefaultExperiment stepSize = h, and a guid
  derived from the gains header, the step file and the build options (same design and
  options, same guid);
- ``sources/``: the core (``tsg_ctrl.c`` and its headers from :func:`resources.csrc_dir`),
  the gains header, the specialized step with ``--specialized``, the generated wrapper
  ``<name>_fmu.c`` (one translation unit that includes the core, so an importer compiles
  that one file) and the FMI 2.0 headers (``tsgyro_rt/fmi2/``, 2-clause BSD), with
  ``buildDescription.xml``;
- ``binaries/linux64/<name>.so`` on a Linux x86-64 host, compiled with
  ``-std=c99 -ffp-contract=off -O2 -fPIC -shared`` (plus ``-fvisibility=hidden``: only
  the fmi2 functions are exported).

Semantics: the inputs are the step inputs at t_k; ``fmi2DoStep(t_k, h)`` runs one
``tsg_step()``; after it the outputs are that step's u and the state after the step
(the rows of ``tsgyro-rt replay``). The number of outputs u is the header's
``TSG_<NAME>_NU`` (:attr:`tsgyro_rt.export.HeaderInfo.nu`). The instance counts its
steps (its time is t0 + k h) and refuses a doStep whose point or size does not fit it
(docs/fmu.md).
"""

from __future__ import annotations

import hashlib
import io
import os
import platform
import shlex
import shutil
import string
import subprocess
import sys
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING
from xml.sax.saxutils import quoteattr

from . import __version__
from .errors import BuildError, InputError
from .export import HeaderInfo, _banner_path, check_outputs, header_text, read_header, write_files

if TYPE_CHECKING:
    from .synth import SynthesisResult

__all__ = ["FMU_FORMAT", "INPUTS", "VR_U", "VR_XHAT", "VR_LHAT", "VR_XHAT0", "VR_STATUS", "FMU_CFLAGS",
           "CORE_FILES", "FmuVariable", "variables", "fmu_guid", "source_files", "model_description",
           "build_description", "wrapper_source", "FmuBuild", "fmu_members", "fmu_archive", "binary_platform", "FmuInfo", "write_fmu"]

#: Version of the FMU layout and semantics written here (in the wrapper's banner and the guid); 2: the
#: instance counts its steps and checks the communication points against t0 + k h.
FMU_FORMAT = 2
#: The input variables, value references 0..9 in this order.
INPUTS = ("y1", "y2", "r1", "r2", "r3", "r4", "v1", "v2", "v3", "v4")
#: Value references: u1.. (up to 4), xhat1..4, lhat1..2, xhat0_1..4 (Real); status (Integer).
VR_U, VR_XHAT, VR_LHAT, VR_XHAT0, VR_STATUS = 10, 14, 18, 20, 24
#: Flags of the linux64 binary (the core's must-have ones: ISO C99, no FMA contraction).
FMU_CFLAGS = ("-std=c99", "-ffp-contract=off", "-O2", "-fPIC", "-shared", "-fvisibility=hidden")
#: Files of csrc/ the wrapper's translation unit needs.
CORE_FILES = ("tsg_ctrl.c", "tsg_ctrl.h", "tsg_checks.h", "tsg_math.h")
#: The FMI 2.0 headers vendored in tsgyro_rt/fmi2/ (with their licence text).
FMI2_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
#: The greatest number of control inputs u the value references leave room for.
NU_MAX = VR_XHAT - VR_U

_DESCRIPTIONS = {
    "y": ("measured position x", "measured position y"),
    "r": ("reference x_r", "reference y_r", "reference xdot_r", "reference ydot_r"),
    "v": ("reference rate of x_r, (r_{k+1} - r_k)/h", "reference rate of y_r", "reference rate of xdot_r",
          "reference rate of ydot_r"),
    "xhat": ("estimate of x after the step", "estimate of y after the step", "estimate of xdot after the step",
             "estimate of ydot after the step"),
}


@dataclass(frozen=True)
class FmuVariable:
    """One scalar variable of the model description.

    Attributes
    ----------
    name : str
    vr : int
        Value reference (unique over all variables).
    kind : {"Real", "Integer"}
    causality : {"input", "output", "parameter"}
    variability : {"discrete", "fixed"}
    description : str
    depends : tuple of str
        For an output: the variables its initial value depends on (InitialUnknowns).
    """

    name: str
    vr: int
    kind: str
    causality: str
    variability: str
    description: str
    depends: tuple[str, ...] = ()


def variables(nu: int) -> list[FmuVariable]:
    """The scalar variables of the FMU in modelDescription.xml order.

    Parameters
    ----------
    nu : int
        Number of control inputs u (1..4): the outputs are ``u1..u<nu>``.

    Returns
    -------
    list of FmuVariable
    """
    if not 1 <= nu <= NU_MAX:
        raise InputError(f"the header's NU must be 1..{NU_MAX}, got {nu}")
    desc = [*_DESCRIPTIONS["y"], *_DESCRIPTIONS["r"], *_DESCRIPTIONS["v"]]
    out = [FmuVariable(n, i, "Real", "input", "discrete", f"{d} at t_k (model units)")
           for i, (n, d) in enumerate(zip(INPUTS, desc))]
    out += [FmuVariable(f"u{j + 1}", VR_U + j, "Real", "output", "discrete", f"control input u{j + 1} of the step")
            for j in range(nu)]
    out += [FmuVariable(f"xhat{j + 1}", VR_XHAT + j, "Real", "output", "discrete", _DESCRIPTIONS["xhat"][j],
                        (f"xhat0_{j + 1}",)) for j in range(4)]
    out += [FmuVariable(f"lhat{m + 1}", VR_LHAT + m, "Real", "output", "discrete",
                        f"disturbance estimate {m + 1} after the step") for m in range(2)]
    out.append(FmuVariable("status", VR_STATUS, "Integer", "output", "discrete",
                           "status bit set of the step (TSG_STATUS_*, csrc/tsg_ctrl.h); & 0xFF00: step not taken"))
    out += [FmuVariable(f"xhat0_{j + 1}", VR_XHAT0 + j, "Real", "parameter", "fixed",
                        f"initial estimate xhat{j + 1} (set before fmi2ExitInitializationMode)") for j in range(4)]
    return out


def fmu_guid(header: str, step: str | None, precision: str, specialized: bool) -> str:
    """A deterministic guid: the hash of the gains header, the step file, the options and the tool version.

    Parameters
    ----------
    header : str
        Text of the gains header (it carries the design file's sha256).
    step : str or None
        Text of the specialized step, if any.
    precision : {"double", "float"}
    specialized : bool

    Returns
    -------
    str
        ``{xxxxxxxx-xxxx-xxxx-xxxx-xxxxxxxxxxxx}``.
    """
    h = hashlib.sha256()
    for part in (f"tsgyro-rt {__version__} fmu format {FMU_FORMAT}", precision, str(specialized), header, step or ""):
        h.update(part.encode("utf-8") + b"\0")
    return "{" + str(uuid.UUID(bytes=h.digest()[:16])) + "}"


def model_description(name: str, h: float, nu: int, guid: str, source: str, precision: str,
                      specialized: bool) -> str:
    """The text of modelDescription.xml.

    Parameters
    ----------
    name : str
        Design name: modelName and modelIdentifier.
    h : float
        Step size (DefaultExperiment stepSize).
    nu : int
        Number of outputs u.
    guid : str
    source : str
        The wrapper's file name in sources/.
    precision : {"double", "float"}
    specialized : bool

    Returns
    -------
    str
    """
    vs = variables(nu)
    index = {v.name: i + 1 for i, v in enumerate(vs)}
    build = f"{precision} build" + (", design-specialized step" if specialized else "")
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<fmiModelDescription fmiVersion="2.0" modelName={quoteattr(name)} guid={quoteattr(guid)}',
             f'  description={quoteattr(f"tsgyro-rt observer-based fixed-time SMC step of design {name} ({build})")}',
             f'  generationTool={quoteattr(f"tsgyro-rt {__version__}")} variableNamingConvention="flat"',
             '  numberOfEventIndicators="0">',
             f'  <CoSimulation modelIdentifier={quoteattr(name)} needsExecutionTool="false"',
             '    canHandleVariableCommunicationStepSize="false" canInterpolateInputs="false"',
             '    maxOutputDerivativeOrder="0" canRunAsynchronuously="false"',
             '    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="false"',
             '    canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false">',
             '    <SourceFiles>',
             f'      <File name={quoteattr(source)}/>',
             '    </SourceFiles>',
             '  </CoSimulation>',
             '  <LogCategories>',
             '    <Category name="logStatusError" description="errors (always logged)"/>',
             '    <Category name="logStatusWarning" description="warnings"/>',
             '  </LogCategories>',
             f'  <DefaultExperiment startTime="0.0" stepSize="{float(h)!r}"/>',
             '  <ModelVariables>']
    for i, v in enumerate(vs):
        lines.append(f'    <!-- index {i + 1} -->')
        attrs = (f'name={quoteattr(v.name)} valueReference="{v.vr}" description={quoteattr(v.description)} '
                 f'causality="{v.causality}" variability="{v.variability}"')
        if v.causality == "output":
            attrs += ' initial="calculated"'
        elif v.causality == "parameter":
            attrs += ' initial="exact"'
        start = "" if v.causality == "output" else (' start="0.0"' if v.kind == "Real" else ' start="0"')
        lines.append(f'    <ScalarVariable {attrs}>')
        lines.append(f'      <{v.kind}{start}/>')
        lines.append('    </ScalarVariable>')
    lines += ['  </ModelVariables>', '  <ModelStructure>', '    <Outputs>']
    outputs = [v for v in vs if v.causality == "output"]
    # the outputs after a doStep are those of the inputs before it: no direct feedthrough
    lines += [f'      <Unknown index="{index[v.name]}" dependencies=""/>' for v in outputs]
    lines += ['    </Outputs>', '    <InitialUnknowns>']
    for v in outputs:
        deps = " ".join(str(index[d]) for d in v.depends)
        kinds = f' dependenciesKind="{" ".join("dependent" for _ in v.depends)}"' if v.depends else ""
        lines.append(f'      <Unknown index="{index[v.name]}" dependencies="{deps}"{kinds}/>')
    lines += ['    </InitialUnknowns>', '  </ModelStructure>', '</fmiModelDescription>']
    return "\n".join(lines) + "\n"


def build_description(name: str, source: str) -> str:
    """The text of sources/buildDescription.xml (the FMI 3.0 format that FMI 2.0.4 importers read)."""
    return "\n".join([
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<fmiBuildDescription fmiVersion="3.0">',
        f'  <BuildConfiguration modelIdentifier={quoteattr(name)} '
        'description="compile with -std=c99 -ffp-contract=off (no FMA contraction: the step is bit-exact)">',
        '    <SourceFileSet language="C99" compilerOptions="-ffp-contract=off">',
        f'      <SourceFile name={quoteattr(source)}/>',
        '      <IncludeDirectory name="."/>',
        '    </SourceFileSet>',
        '    <Library name="m" description="libm (sqrt, exp2, log2)"/>',
        '  </BuildConfiguration>',
        '</fmiBuildDescription>',
    ]) + "\n"


def wrapper_source(info: HeaderInfo, name: str, header: str, guid: str, precision: str,
                   step: str | None = None, regenerate: str = "") -> str:
    """The C source of the FMI 2.0 wrapper (``templates/fmu_wrapper.c.template``).

    Parameters
    ----------
    info : HeaderInfo
        The gains header as :func:`tsgyro_rt.export.read_header` reads it (h, nu, name).
    name : str
        Design name (modelIdentifier).
    header : str
        The header's file name in sources/.
    guid : str
    precision : {"double", "float"}
    step : str, optional
        The specialized step's file name in sources/ (None: the generic step).
    regenerate : str
        The command for the banner.

    Returns
    -------
    str
    """
    if precision not in ("double", "float"):
        raise InputError(f"--precision must be double or float, got {precision!r}")
    fl = precision == "float"
    block = ["#ifndef TSG_USE_FLOAT", "#define TSG_USE_FLOAT 1", "#endif"] if fl else [
        "#ifdef TSG_USE_FLOAT", '#error "this FMU is the double build: compile it without TSG_USE_FLOAT"', "#endif"]
    block += ["#ifdef TSG_FAST_POW", '#error "this FMU uses libm powers: compile it without TSG_FAST_POW"', "#endif"]
    if step is not None:
        block += ["#ifndef TSG_SPECIALIZED_STEP", "#define TSG_SPECIALIZED_STEP 1", "#endif"]
    else:
        block += ["#ifdef TSG_SPECIALIZED_STEP", '#error "this FMU uses the generic step"', "#endif"]
    tmpl = string.Template((Path(__file__).parent / "templates" / "fmu_wrapper.c.template").read_text(encoding="utf-8"))
    return tmpl.substitute(
        version=__version__, fmu_format=FMU_FORMAT, name=name, up=info.name, header=header, guid=guid,
        design_line=f"header {header}" + (f", specialized step {step}" if step else ""),
        build_line=f"{precision}, {'design-specialized' if step else 'generic'} tsg_step(), guid {guid}",
        regenerate=regenerate or f"tsgyro-rt fmu {name}.toml --out {name}.fmu", nu=info.nu,
        step_include_note=f" and {step}" if step else "", h=repr(float(info.params.h)),
        h_literal=repr(float(info.params.h)), precision_block="\n".join(block),
        step_block=f'#include "{step}"' if step else "", vr_u=VR_U, vr_xhat=VR_XHAT, vr_lhat=VR_LHAT,
        vr_xhat0=VR_XHAT0, vr_status=VR_STATUS)


def binary_platform() -> str | None:
    """The FMI 2.0 platform folder this host builds a binary for (``linux64``), or None."""
    if sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64"):
        return "linux64"
    return None


def _compile(sources: Path, wrapper: str, out: Path) -> None:
    """Compile the wrapper's translation unit into a shared library."""
    env_cc = os.environ.get("CC", "").strip()
    try:
        words = shlex.split(env_cc)  # CC="ccache gcc" is a command with its arguments
    except ValueError as exc:
        raise BuildError(f"$CC {env_cc!r} is not a command line ({exc}); set CC to a C compiler") from None
    if words and shutil.which(words[0]) is None:
        raise BuildError(f"$CC {env_cc!r}: {words[0]} is not found on PATH; set CC to a C compiler, or unset it "
                         "(then cc or gcc)")
    if not words:
        found = shutil.which("cc") or shutil.which("gcc")
        if found is None:
            raise BuildError("no C compiler found (cc or gcc, or $CC) to build the FMU's linux64 binary; install gcc")
        words = [found]
    cmd = [*words, *FMU_CFLAGS, "-I.", wrapper, "-o", str(out), "-lm"]
    try:
        p = subprocess.run(cmd, cwd=sources, capture_output=True, text=True, timeout=300)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise BuildError(f"cannot run {' '.join(words)}: {exc}") from None
    if p.returncode != 0:
        raise BuildError(f"compiling the FMU failed ({' '.join(cmd)}):\n{(p.stderr or p.stdout)[-3000:]}")


def source_files(name: str, specialized: bool) -> tuple[str, ...]:
    """The files of the FMU's ``sources/`` for design ``name``, checked not to collide.

    Parameters
    ----------
    name : str
        Design name: the gains header is ``<name>.h``, the wrapper ``<name>_fmu.c``, the
        specialized step ``<name>_step.c``.
    specialized : bool

    Returns
    -------
    tuple of str

    Raises
    ------
    InputError
        If a design file's name equals that of another file of sources/ (the FMI 2.0
        headers, the core, buildDescription.xml), case aside: importers unpack FMUs on
        case-insensitive file systems too (Windows, macOS), where ``FMI2Functions.h``
        replaces ``fmi2Functions.h`` as well.
    """
    fixed = (*CORE_FILES, *FMI2_HEADERS, "buildDescription.xml")
    mine = (f"{name}.h", *((f"{name}_step.c",) if specialized else ()), f"{name}_fmu.c")
    seen: dict[str, str] = {}
    for f in fixed + mine:
        clash = seen.get(f.lower())
        seen[f.lower()] = f
        if clash is not None:
            raise InputError(f"design name {name!r}: its FMU file sources/{f} would replace sources/{clash} (one of the "
                             "FMI 2.0 headers or the core's files); rename the design (the name key of the design file)")
    return fixed + mine


@dataclass(frozen=True)
class FmuBuild:
    """The files of an FMU and what they declare (:func:`fmu_members`).

    Attributes
    ----------
    members : dict
        Archive path -> bytes.
    model_identifier : str
    guid : str
    h : float
        Step size (the header's h).
    nu : int
        Number of outputs u (the header's NU).
    platform : str or None
        The binary's platform folder, None for a source-only FMU.
    """

    members: dict[str, bytes]
    model_identifier: str
    guid: str
    h: float
    nu: int
    platform: str | None


def fmu_members(result: SynthesisResult, precision: str = "double", specialized: bool = False,
                regenerate: str = "") -> FmuBuild:
    """The files of the FMU of a verified design, by archive path (the binary compiled here).

    Parameters
    ----------
    result : SynthesisResult
        A verified design (:func:`tsgyro_rt.synth.synthesize`).
    precision : {"double", "float"}
    specialized : bool
        Use the design-specialized step (:func:`tsgyro_rt.codegen.step_text`).
    regenerate : str
        The command for the wrapper's banner.

    Returns
    -------
    FmuBuild
        Its members: modelDescription.xml, sources/..., binaries/linux64/<name>.so (the
        binary only on a Linux x86-64 host).

    Raises
    ------
    InputError
        If a file of the design would replace another one in the FMU (:func:`source_files`).
    BuildError
        If the C compiler is missing or the build fails.
    """
    from .codegen import step_text
    from .resources import csrc_dir

    if precision not in ("double", "float"):
        raise InputError(f"--precision must be double or float, got {precision!r}")
    name = result.design.name
    source_files(name, specialized)  # no design file replaces another one
    hname, wname = f"{name}.h", f"{name}_fmu.c"
    htext = header_text(result)
    sname = f"{name}_step.c" if specialized else None
    stext = step_text(result, hname, sname) if sname else None
    guid = fmu_guid(htext, stext, precision, specialized)
    csrc = csrc_dir()
    fmi2 = Path(__file__).parent / "fmi2"
    with tempfile.TemporaryDirectory(prefix="tsg-fmu-") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        (src / hname).write_text(htext, encoding="utf-8")
        info = read_header(src / hname)
        sources: dict[str, bytes] = {hname: htext.encode("utf-8")}
        for f in CORE_FILES:
            sources[f] = (csrc / f).read_bytes()
        for f in FMI2_HEADERS:
            sources[f] = (fmi2 / f).read_bytes()
        if sname and stext is not None:
            sources[sname] = stext.encode("utf-8")
        sources[wname] = wrapper_source(info, name, hname, guid, precision, sname, regenerate).encode("utf-8")
        sources["buildDescription.xml"] = build_description(name, wname).encode("utf-8")
        for f, data in sources.items():
            (src / f).write_bytes(data)
        members = {"modelDescription.xml": model_description(name, info.params.h, info.nu, guid, wname, precision,
                                                             specialized).encode("utf-8")}
        members.update({f"sources/{f}": data for f, data in sorted(sources.items())})
        plat = binary_platform()
        if plat is not None:
            so = Path(tmp) / f"{name}.so"
            _compile(src, wname, so)
            members[f"binaries/{plat}/{name}.so"] = so.read_bytes()
    return FmuBuild(members=members, model_identifier=name, guid=guid, h=float(info.params.h), nu=info.nu,
                    platform=plat)


def fmu_archive(members: dict[str, bytes]) -> bytes:
    """A deterministic zip of the FMU's files (sorted, fixed time stamps, deflated).

    Parameters
    ----------
    members : dict
        Archive path -> bytes.

    Returns
    -------
    bytes
    """
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(members):
            zi = zipfile.ZipInfo(path, date_time=(1980, 1, 1, 0, 0, 0))
            zi.compress_type = zipfile.ZIP_DEFLATED
            zi.external_attr = (0o755 if path.endswith(".so") else 0o644) << 16
            zf.writestr(zi, members[path])
    return buf.getvalue()


@dataclass(frozen=True)
class FmuInfo:
    """What :func:`write_fmu` wrote.

    Attributes
    ----------
    path : Path
    model_identifier : str
    guid : str
    h : float
    nu : int
    platform : str or None
        The binary's platform folder, None for a source-only FMU.
    files : tuple of str
        The archive's members.
    """

    path: Path
    model_identifier: str
    guid: str
    h: float
    nu: int
    platform: str | None
    files: tuple[str, ...]


def write_fmu(design: str | Path, out: str | Path, precision: str = "double", specialized: bool = False) -> FmuInfo:
    """Synthesize a design and write its FMI 2.0 co-simulation FMU, all or nothing.

    Parameters
    ----------
    design : str or Path
        Design file (TOML).
    out : str or Path
        The ``.fmu`` file to write.
    precision : {"double", "float"}
    specialized : bool
        Use the design-specialized step.

    Returns
    -------
    FmuInfo

    Raises
    ------
    InputError
        If ``out`` does not end in ``.fmu``, cannot be written, or is the design file, or
        the design's name would make a file of the FMU replace another one
        (:func:`source_files`) (checked before the synthesis; nothing is written).
    BuildError
        If the C build fails (nothing is written).
    """
    from .design import load_design
    from .synth import synthesize

    out_p, design_p = Path(out), Path(design)
    if out_p.suffix.lower() != ".fmu":
        raise InputError(f"--out {out_p}: an FMU file name must end in .fmu (importers look for that)")
    check_outputs({"--out": out_p}, {"design": design_p})
    design_obj = load_design(design_p)
    try:
        source_files(design_obj.name, specialized)
    except InputError as exc:
        raise InputError(f"{design_p}: {exc}") from None
    result = synthesize(design_obj)
    opts = (["--precision", precision] if precision != "double" else []) + (["--specialized"] if specialized else [])
    regenerate = " ".join(["tsgyro-rt fmu", _banner_path(design_p), "--out", _banner_path(out_p), *opts])
    b = fmu_members(result, precision, specialized, regenerate)
    write_files({out_p: fmu_archive(b.members)})
    return FmuInfo(path=out_p, model_identifier=b.model_identifier, guid=b.guid, h=b.h, nu=b.nu,
                   platform=b.platform, files=tuple(sorted(b.members)))


