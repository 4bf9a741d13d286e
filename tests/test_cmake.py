"""csrc/CMakeLists.txt: the core as tsgyro::ctrl, for the host and the Cortex-M4F, used by add_subdirectory and
find_package; the ISR example linked against it with a test board runs bit-identical to the cffi build."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import CSRC, GAINS, ROOT

HEADER = GAINS / "paper_case1.h"
STEP = GAINS / "paper_case1_step.c"
TOOLCHAIN = CSRC / "cmake" / "arm-none-eabi.cmake"
STUB = ROOT / "tests" / "c" / "tsg_board_stub.c"
EXAMPLE = CSRC / "examples" / "tsg_isr_example.c"
#: Periods played through the ISR example.
PERIODS = 300

#: The application of a firmware project: the ISR example and the test board, linked with tsgyro::ctrl.
APP = """\
cmake_minimum_required(VERSION 3.16)
project(app C)
{use}
add_executable(app "{example}" "{stub}")
set_target_properties(app PROPERTIES C_STANDARD 99 C_EXTENSIONS OFF)
target_link_libraries(app PRIVATE tsgyro::ctrl)
"""


def need(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        pytest.fail(f"{tool} is not installed; `make test` installs it with apt-get (make sysdeps)")
    return path


def cmake(*args: str | Path, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    p = subprocess.run([need("cmake"), *map(str, args)], capture_output=True, text=True, cwd=cwd)
    assert p.returncode == 0, p.stdout + p.stderr
    return p


def configure_build(src: Path, build: Path, defs: dict[str, str], m4f: bool = False) -> None:
    """Configure (with compile_commands.json) and build a project."""
    if m4f:
        need("arm-none-eabi-gcc")
        defs = {"CMAKE_TOOLCHAIN_FILE": str(TOOLCHAIN), **defs}
    cmake("-S", src, "-B", build, "-DCMAKE_EXPORT_COMPILE_COMMANDS=ON", *[f"-D{k}={v}" for k, v in defs.items()])
    cmake("--build", build)


def core_defs(precision: str, step: bool, m4f: bool = False) -> dict[str, str]:
    defs = {"TSG_HEADER_DIR": str(GAINS), "TSG_WERROR": "ON"}
    if precision == "float":
        defs["TSG_USE_FLOAT"] = "ON"
        defs["TSG_FAST_POW"] = "ON" if m4f else "OFF"
    if step:
        defs["TSG_STEP"] = str(STEP)
    return defs


def compile_commands(build: Path) -> dict[str, str]:
    """Source file name -> its compile command."""
    entries = json.loads((build / "compile_commands.json").read_text())
    return {Path(e["file"]).name: e.get("command") or " ".join(e["arguments"]) for e in entries}


def check_core_commands(build: Path, precision: str, step: bool, m4f: bool = False) -> None:
    cmds = compile_commands(build)
    # the firmware core only: no csrc/host, no examples
    assert set(cmds) == {"tsg_ctrl.c", "tsg_fastmath.c"} | ({STEP.name} if step else set()), cmds
    for name, cmd in cmds.items():
        words = cmd.split()
        assert "-std=c99" in words and "-ffp-contract=off" in words, (name, cmd)
        assert not [w for w in words if w.startswith("-std=gnu")], cmd
        assert ("-DTSG_USE_FLOAT" in words) == (precision == "float"), cmd
        assert ("-DTSG_SPECIALIZED_STEP" in words) == step, cmd
        assert "-Werror" in words and "-Wconversion" in words, cmd
        if m4f:
            assert {"-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"} <= set(words), cmd
            assert ("-DTSG_FAST_POW" in words) == (precision == "float"), cmd
        assert "-O2" in words, cmd


def defined_symbols(nm: str, lib: Path) -> set[str]:
    out = subprocess.run([nm, "-g", "--defined-only", str(lib)], capture_output=True, text=True, check=True).stdout
    return {f[-1] for f in (ln.split() for ln in out.splitlines()) if len(f) == 3}


@pytest.mark.parametrize("step", [False, True], ids=["generic", "specialized"])
@pytest.mark.parametrize("precision", ["double", "float"])
def test_host_library(tmp_path, precision, step):
    configure_build(CSRC, tmp_path, core_defs(precision, step))
    check_core_commands(tmp_path, precision, step)
    syms = defined_symbols("nm", tmp_path / "libtsgyro_ctrl.a")
    assert {"tsg_init", "tsg_reset", "tsg_step"} <= syms
    assert ("tsg_specialized_params" in syms) == step


@pytest.mark.parametrize("step", [False, True], ids=["generic", "specialized"])
@pytest.mark.parametrize("precision", ["double", "float"])
def test_cortex_m4f_library(tmp_path, precision, step):
    configure_build(CSRC, tmp_path, core_defs(precision, step, m4f=True), m4f=True)
    check_core_commands(tmp_path, precision, step, m4f=True)
    lib = tmp_path / "libtsgyro_ctrl.a"
    syms = defined_symbols("arm-none-eabi-nm", lib)
    assert {"tsg_init", "tsg_reset", "tsg_step"} <= syms
    attrs = subprocess.run(["arm-none-eabi-readelf", "-A", str(lib)], capture_output=True, text=True,
                           check=True).stdout
    assert "Tag_CPU_arch: v7E-M" in attrs and "Tag_FP_arch: VFPv4-D16" in attrs, attrs
    assert "Tag_ABI_VFP_args: VFP registers" in attrs, attrs  # hard-float ABI
    # no fused multiply-add anywhere (it would change the rounding and the cycle figures)
    dis = subprocess.run(["arm-none-eabi-objdump", "-d", str(lib)], capture_output=True, text=True,
                         check=True).stdout
    assert "vmul.f32" in dis
    assert not [ln for ln in dis.splitlines() if "vfma" in ln or "vfms" in ln or "vfnm" in ln]


@pytest.mark.parametrize("step", [False, True], ids=["generic", "specialized"])
def test_cortex_m4f_code_equals_the_makefile_build(tmp_path, step):
    """The toolchain file and the options give the machine code of `make -C csrc PLATFORM=cortex-m4f`
    (whose objects the cycle and size figures are measured on), instruction for instruction."""
    configure_build(CSRC, tmp_path / "cmake", core_defs("float", step, m4f=True), m4f=True)
    mk = tmp_path / "make"
    args = ["make", "-n", "-C", str(CSRC), "PLATFORM=cortex-m4f", f"BUILD={mk}"] + ([f"STEP={STEP}"] if step else [])
    plan = subprocess.run(args, capture_output=True, text=True, check=True).stdout
    mk.mkdir()
    sources = [CSRC / "tsg_ctrl.c", CSRC / "tsg_fastmath.c"] + ([STEP] if step else [])
    for src in sources:
        line = next(ln for ln in plan.splitlines() if ln.startswith("arm-none-eabi-gcc") and f" -c {src} " in ln)
        subprocess.run(line, shell=True, check=True, cwd=CSRC)
        made = mk / (src.stem + ".o")
        ours = next((tmp_path / "cmake").rglob(src.name + ".obj"))

        def code(obj: Path) -> list[str]:
            dis = subprocess.run(["arm-none-eabi-objdump", "-d", "--no-show-raw-insn", str(obj)],
                                 capture_output=True, text=True, check=True).stdout
            return [ln for ln in dis.splitlines()[3:] if ln.strip()]

        assert code(made) == code(ours), src.name
        assert len(code(ours)) > 50


def write_app(folder: Path, use: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "CMakeLists.txt").write_text(APP.format(use=use, example=EXAMPLE.as_posix(), stub=STUB.as_posix()))
    return folder


def subdirectory_app(folder: Path) -> Path:
    return write_app(folder, f'add_subdirectory("{CSRC.as_posix()}" tsgyro)')


def isr_inputs(case1_trace, precision: str) -> np.ndarray:
    """The periods played: closed-loop inputs of case 1 (in float, rounded to float first), and one NaN fault."""
    Y, R, V = case1_trace
    rows = np.hstack([Y, R, V])[:PERIODS].copy()
    rows[PERIODS // 2, 0] = np.nan  # the example's fault path: hold the last command, report the fault
    return rows.astype(np.float32).astype(float) if precision == "float" else rows


def expected_output(rows: np.ndarray, precision: str, step: bool) -> str:
    """What the ISR example prints for these periods, from the cffi build of the same core (Controller)."""
    from tsgyro_rt.controller import Controller

    ctl = Controller.from_header(HEADER, precision=precision, step=STEP if step else None)
    nu = int(np.size(ctl.params.u_max))
    last = np.zeros(nu)
    lines = []
    for row in rows:
        u, st = ctl.step(row[:2], row[2:6], row[6:10])
        if st & 0xFF00:
            lines += ["u " + " ".join(float(x).hex() for x in last), f"fault 0x{st:x}"]
            continue
        last = u
        lines.append("u " + " ".join(float(x).hex() for x in u))
        if st & 0x7:
            lines.append(f"fault 0x{st:x}")
    return "\n".join(lines) + "\n"


def c_hex(x: float) -> str:
    """A hex float as C99 scanf("%la") reads it (NaN spelled nan)."""
    return "nan" if np.isnan(x) else float(x).hex()


def run_app(exe: Path, rows: np.ndarray) -> str:
    text = "\n".join(" ".join(c_hex(x) for x in row) for row in rows) + "\n"
    p = subprocess.run([str(exe)], input=text, capture_output=True, text=True)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr
    return p.stdout


def canonical(text: str) -> list[list[float | str]]:
    """Printed lines with the hex floats as numbers (C and Python spell the same double differently)."""
    out: list[list[float | str]] = []
    for ln in text.splitlines():
        word, *rest = ln.split()
        out.append([word, *(float.fromhex(x) if word == "u" else x for x in rest)])
    return out


@pytest.mark.parametrize("step", [False, True], ids=["generic", "specialized"])
@pytest.mark.parametrize("precision", ["double", "float"])
def test_isr_example_with_the_host_library_matches_the_cffi_build(tmp_path, case1_trace, precision, step):
    """add_subdirectory + tsgyro::ctrl: the example's commands equal Controller's, bit for bit."""
    app = subdirectory_app(tmp_path / "app")
    configure_build(app, tmp_path / "build", core_defs(precision, step))
    cmds = compile_commands(tmp_path / "build")
    # PUBLIC usage requirements reach the application: no contraction, the precision of tsg_real_t
    words = cmds[EXAMPLE.name].split()
    assert "-ffp-contract=off" in words and "-std=c99" in words
    assert ("-DTSG_USE_FLOAT" in words) == (precision == "float")
    rows = isr_inputs(case1_trace, precision)
    got = run_app(tmp_path / "build" / "app", rows)
    want = expected_output(rows, precision, step)
    assert canonical(got) == canonical(want)
    assert got.count("fault") >= 1 and len(got.splitlines()) >= PERIODS


@pytest.mark.parametrize("precision", ["double", "float"])
def test_isr_example_links_for_the_cortex_m4f(tmp_path, precision):
    app = subdirectory_app(tmp_path / "app")
    configure_build(app, tmp_path / "build", core_defs(precision, False, m4f=True), m4f=True)
    elf = tmp_path / "build" / "app"
    syms = defined_symbols("arm-none-eabi-nm", elf)
    assert {"TIM2_IRQHandler", "controller_init", "tsg_step", "main"} <= syms
    head = subprocess.run(["arm-none-eabi-readelf", "-h", str(elf)], capture_output=True, text=True, check=True)
    assert "ARM" in head.stdout and "EXEC" in head.stdout


@pytest.mark.parametrize("precision", ["double", "float"])
def test_find_package_from_an_install_prefix(tmp_path, case1_trace, precision):
    """cmake --install, then a consumer with find_package(tsgyro) builds and runs the example."""
    prefix = tmp_path / "prefix"
    configure_build(CSRC, tmp_path / "core", core_defs(precision, False))
    cmake("--install", tmp_path / "core", "--prefix", prefix)
    cfg = next(prefix.glob("lib*/cmake/tsgyro"))
    assert {"tsgyroConfig.cmake", "tsgyroConfigVersion.cmake", "tsgyroTargets.cmake"} <= {p.name for p in
                                                                                         cfg.iterdir()}
    inc = prefix / "include" / "tsgyro"
    assert {"tsg_ctrl.h", "tsg_math.h", "tsg_checks.h", "tsg_fastmath.h", HEADER.name} <= {p.name for p in
                                                                                           inc.iterdir()}
    assert not list(inc.glob("tsg_host*"))  # host code is not installed
    app = write_app(tmp_path / "app", "find_package(tsgyro 0.1 REQUIRED CONFIG)")
    configure_build(app, tmp_path / "build", {"CMAKE_PREFIX_PATH": str(prefix)})
    words = compile_commands(tmp_path / "build")[EXAMPLE.name].split()
    assert "-ffp-contract=off" in words and f"-I{inc}" in " ".join(words).replace("-isystem ", "-I")
    assert ("-DTSG_USE_FLOAT" in words) == (precision == "float")
    rows = isr_inputs(case1_trace, precision)
    assert canonical(run_app(tmp_path / "build" / "app", rows)) == canonical(expected_output(rows, precision, False))


def test_a_version_too_new_is_refused(tmp_path):
    prefix = tmp_path / "prefix"
    configure_build(CSRC, tmp_path / "core", core_defs("double", False))
    cmake("--install", tmp_path / "core", "--prefix", prefix)
    app = write_app(tmp_path / "app", "find_package(tsgyro 1.0 REQUIRED CONFIG)")
    p = subprocess.run([need("cmake"), "-S", str(app), "-B", str(tmp_path / "build"), f"-DCMAKE_PREFIX_PATH={prefix}"],
                       capture_output=True, text=True)
    assert p.returncode != 0 and "tsgyro" in p.stderr


@pytest.mark.parametrize("option,value", [("TSG_STEP", "no_such_step.c"), ("TSG_HEADER_DIR", "no_such_dir")])
def test_a_missing_step_or_header_dir_is_a_configure_error_naming_the_option(tmp_path, option, value):
    p = subprocess.run([need("cmake"), "-S", str(CSRC), "-B", str(tmp_path), f"-D{option}={tmp_path / value}"],
                       capture_output=True, text=True)
    assert p.returncode != 0 and option in p.stderr and value in p.stderr, p.stderr


def _bad_steps(tmp: Path) -> dict[str, tuple[str, str]]:
    """TSG_STEP values that once built a libtsgyro_ctrl.a without tsg_step -> (value, what the error says)."""
    (tmp / "folder").mkdir()
    (tmp / "empty_step.c").write_bytes(b"")
    (tmp / "no_step.c").write_text("#include \"tsg_ctrl.h\"\n/* only a prototype and a call */\n"
                                   "tsg_status_t tsg_step(tsg_instance_t *inst, const tsg_real_t y[TSG_NY],\n"
                                   "    const tsg_real_t r[TSG_NX], const tsg_real_t v[TSG_NX], tsg_real_t u[TSG_NU]);\n"
                                   "const tsg_params_t *tsg_specialized_params(void);\n"
                                   "int f(void) { return tsg_specialized_params() != 0; }\n")
    shutil.copyfile(CSRC / "tsg_ctrl.c", tmp / "tsg_ctrl.c")
    (tmp / "link_step.c").symlink_to(CSRC / "tsg_ctrl.c")
    (tmp / "header.c").write_text(HEADER.read_text())
    return {
        "folder": (str(tmp / "folder"), "is a folder, not a step file"),
        "tsg_ctrl.c": (str(CSRC / "tsg_ctrl.c"), "is the core's tsg_ctrl.c"),
        "a copy of tsg_ctrl.c": (str(tmp / "tsg_ctrl.c"), "is the core's tsg_ctrl.c"),
        "a link to tsg_ctrl.c": (str(tmp / "link_step.c"), "is the core's tsg_ctrl.c"),
        "tsg_fastmath.c": (str(CSRC / "tsg_fastmath.c"), "is the core's tsg_fastmath.c"),
        "empty": (str(tmp / "empty_step.c"), "is empty or not a regular file"),
        "/dev/zero": ("/dev/zero", "is empty or not a regular file"),
        "prototypes only": (str(tmp / "no_step.c"), "does not define tsg_step() and tsg_specialized_params()"),
        "the gains header": (str(tmp / "header.c"), "does not define tsg_step() and tsg_specialized_params()"),
        "OFF": ("OFF", "does not exist"),
        "a list": (f"{STEP};{STEP}", "is a list; give one step file"),
    }


@pytest.mark.parametrize("case", ["folder", "tsg_ctrl.c", "a copy of tsg_ctrl.c", "a link to tsg_ctrl.c",
                                  "tsg_fastmath.c", "empty", "/dev/zero", "prototypes only", "the gains header",
                                  "OFF", "a list"])
def test_a_step_that_is_no_step_file_is_a_configure_error(tmp_path, case):
    """Each of these configured, then built a library without tsg_step: the error came only at the firmware's
    link. Now configuring fails, naming TSG_STEP, the value and what is wrong with it."""
    value, why = _bad_steps(tmp_path)[case]
    p = subprocess.run([need("cmake"), "-S", str(CSRC), "-B", str(tmp_path / "build"), f"-DTSG_HEADER_DIR={GAINS}",
                        f"-DTSG_STEP={value}"], capture_output=True, text=True, timeout=120)
    err = " ".join(p.stderr.split())  # CMake wraps its messages
    assert p.returncode != 0 and "TSG_STEP" in err and why in err, p.stdout + p.stderr
    assert "synth DESIGN.toml --step FILE" in err
    assert not (tmp_path / "build" / "Makefile").exists()


def test_a_step_set_in_the_parent_project_is_checked_too(tmp_path):
    """set(TSG_STEP ...) before add_subdirectory, relative to the top-level source folder: the same checks."""
    app = subdirectory_app(tmp_path / "app")
    text = (app / "CMakeLists.txt").read_text()
    (app / "empty_step.c").write_bytes(b"")
    for value, ok in [("empty_step.c", False), (str(STEP), True)]:
        (app / "CMakeLists.txt").write_text(text.replace("add_subdirectory(", f'set(TSG_STEP "{value}")\n'
                                                         f'set(TSG_HEADER_DIR "{GAINS.as_posix()}")\nadd_subdirectory(',
                                                         1))
        build = tmp_path / f"build-{ok}"
        p = subprocess.run([need("cmake"), "-S", str(app), "-B", str(build)], capture_output=True, text=True)
        assert (p.returncode == 0) == ok, p.stderr
        if not ok:
            assert "TSG_STEP: empty_step.c is empty" in " ".join(p.stderr.split()), p.stderr
    cmake("--build", tmp_path / "build-True")
    assert "tsg_step" in defined_symbols("nm", tmp_path / "build-True" / "tsgyro" / "libtsgyro_ctrl.a")


def _documented_cross_build() -> str:
    """The shell block of docs/firmware.md that cross-builds the core with the toolchain file."""
    text = (ROOT / "docs" / "firmware.md").read_text()
    blocks = re.findall(r"```sh\n(.*?)```", text, flags=re.S)
    (block,) = [b for b in blocks if "CMAKE_TOOLCHAIN_FILE" in b]
    return block


def _cmakes() -> dict[str, str]:
    """The cmake on PATH and /usr/bin/cmake (the distribution's, often older), each version once."""
    found: dict[str, str] = {}
    for c in (shutil.which("cmake"), "/usr/bin/cmake"):
        if c is not None and Path(c).exists():
            v = subprocess.run([c, "--version"], capture_output=True, text=True).stdout.split("\n")[0]
            found.setdefault(v.replace("cmake version ", "cmake-"), c)
    return found


@pytest.mark.parametrize("cm", list(_cmakes().values()) or ["cmake"], ids=list(_cmakes()) or ["cmake"])
def test_the_documented_cross_build_command_works_as_written(tmp_path, cm):
    """docs/firmware.md's command, run as written from (a copy of) a checkout: it once gave a relative
    CMAKE_TOOLCHAIN_FILE, which CMake 3.25 and 4.5 do not find."""
    need("arm-none-eabi-gcc")
    cm = shutil.which(cm) or need("cmake")
    checkout = tmp_path / "checkout"
    for d in ("csrc", "gains"):
        shutil.copytree(ROOT / d, checkout / d, ignore=shutil.ignore_patterns("build", "*.o", "*.a"))
    bindir = tmp_path / "bin"
    bindir.mkdir()
    (bindir / "cmake").symlink_to(cm)
    env = {**os.environ, "PATH": f"{bindir}{os.pathsep}{os.environ['PATH']}"}
    block = _documented_cross_build()
    p = subprocess.run(["bash", "-e", "-c", block], cwd=checkout, capture_output=True, text=True, env=env,
                       timeout=600)
    assert p.returncode == 0, block + p.stdout[-3000:] + p.stderr[-3000:]
    lib = checkout / "build" / "m4f" / "libtsgyro_ctrl.a"
    assert {"tsg_init", "tsg_step"} <= defined_symbols("arm-none-eabi-nm", lib)
    attrs = subprocess.run(["arm-none-eabi-readelf", "-A", str(lib)], capture_output=True, text=True,
                           check=True).stdout
    assert "Tag_CPU_arch: v7E-M" in attrs and "Tag_ABI_VFP_args: VFP registers" in attrs


@pytest.mark.parametrize("install", [None, "ON"])
def test_as_a_subdirectory_the_core_installs_only_on_request(tmp_path, install):
    """TSG_INSTALL defaults to on only when csrc/ is the top-level project (a firmware app installs nothing of it)."""
    app = subdirectory_app(tmp_path / "app")
    configure_build(app, tmp_path / "build", {"TSG_HEADER_DIR": str(GAINS),
                                             **({"TSG_INSTALL": install} if install else {})})
    cmake("--install", tmp_path / "build", "--prefix", tmp_path / "prefix")
    assert bool(list(tmp_path.glob("prefix/lib*/cmake/tsgyro/tsgyroConfig.cmake"))) == (install == "ON")


def test_the_cmake_project_version_is_the_package_version():
    import re
    import tomllib

    import tsgyro_rt

    m = re.search(r"project\(tsgyro VERSION ([0-9.]+)", (CSRC / "CMakeLists.txt").read_text())
    assert m is not None
    assert m.group(1) == tsgyro_rt.__version__ == tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "version"]


def test_sysdeps_installs_cmake():
    text = (ROOT / "Makefile").read_text()
    sysdeps = text.split("SYSDEPS :=", 1)[1].split("\n# ", 1)[0]
    assert "cmake=cmake" in sysdeps.split()
