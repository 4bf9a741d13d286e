"""Hostile input: bad parameter arrays, bad step inputs, bad output targets, bad files and names.

Every case is a one-line error (``TsgError`` in the API; ``tsgyro-rt: error: ...`` and exit 2 on the
command line) with nothing written, or a documented behaviour of the C core.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tsgyro_rt.controller import Controller
from tsgyro_rt.design import parse_design
from tsgyro_rt.errors import DesignError, InputError, TsgError
from tsgyro_rt.export import HEADER_MACROS, header_guard, header_text
from tsgyro_rt.params import from_synthesis
from tsgyro_rt.reference import ReferenceController
from tsgyro_rt.replay import parse_real, read_inputs
from tsgyro_rt.scenario import BUILTIN, parse_scenario

from conftest import CSRC, GAINS

DESIGN = GAINS / "paper_case1.toml"
ROW = "0.005,0.015,0,0,0,0,1,1,1,1\n"


def cli(*argv: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Run the command line in a fresh process (what a user sees)."""
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "python"))
    return subprocess.run([sys.executable, "-m", "tsgyro_rt.cli", *argv], capture_output=True, text=True, cwd=cwd,
                          env=env, stdin=subprocess.DEVNULL, timeout=300)


def one_line_error(p: subprocess.CompletedProcess[str], pattern: str) -> None:
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, p.stderr
    assert len(lines) == 1 and lines[0].startswith("tsgyro-rt: error: "), p.stderr
    assert re.search(pattern, lines[0]), lines[0]
    assert "Traceback" not in p.stderr


# ---------------------------------------------------------------------------------------------
# parameter arrays and step inputs of the binding
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("field,value,pattern", [
    ("A", np.zeros((8, 4, 4)), r"StepParams\.A: expected shape \(4, 4, 4\), got shape \(8, 4, 4\)"),
    ("eta", np.ones(400), r"StepParams\.eta: expected shape \(4,\), got shape \(400,\)"),
    ("L", np.zeros((4, 4, 1)), r"StepParams\.L: expected shape \(4, 4, 2\)"),
    ("eta", np.ones(2), r"StepParams\.eta: expected shape \(4,\), got shape \(2,\)"),
    ("u_max", np.zeros((4, 1)), r"StepParams\.u_max: expected shape \(4,\)"),
    ("h", np.array([1e-5, 1e-5]), r"StepParams\.h: expected a scalar"),
    ("h", "1e-5", r"StepParams\.h: expected real numbers, got str"),
    ("A", np.zeros((4, 4, 4), dtype=complex), r"StepParams\.A: expected real numbers, got an array of dtype complex"),
    ("chi", np.array(["1", "2", "3", "4"]), r"StepParams\.chi: expected real numbers"),
    ("L", np.full((4, 4, 2), np.inf), r"StepParams\.L: every entry must be finite"),
    ("ad", np.nan, r"StepParams\.ad: must be finite"),
])
def test_parameter_arrays_are_checked_against_the_struct(case1_params, field, value, pattern):
    """Oversized arrays used to crash in ffi.memmove; undersized ones gave a wrong u."""
    bad = replace(case1_params, **{field: value})
    for build in (lambda: Controller(bad), lambda: Controller(bad, precision="float"),
                  lambda: ReferenceController(bad)):
        with pytest.raises(TsgError, match=pattern):
            build()


def test_step_and_run_check_their_inputs(case1_params):
    c = Controller(case1_params)
    z2, z4 = np.zeros(2), np.zeros(4)
    for args, pattern in [(("12", z4, z4), "y: expected real numbers, got str"),
                          (([0, 0, 0], z4, z4), r"y: expected 2 numbers"),
                          ((z2, np.zeros(5), z4), r"r: expected 4 numbers"),
                          ((z2, z4, np.zeros((1, 4))), r"v: expected 4 numbers"),
                          ((None, z4, z4), "y: expected real numbers"),
                          ((z2, [0, 0, "a", 0], z4), "r: expected real numbers"),
                          ((z2, z4, [True] * 4), "v: expected real numbers, got an array of dtype bool"),
                          ((z2, z4, 3.0), r"v: expected 4 numbers")]:
        with pytest.raises(TsgError, match=pattern):
            c.step(*args)
    u, st = c.step([0.005, 0.015], [0, 0, 0, 0], [1, 1, 1, 1])  # lists and ints still work
    assert st == 0 and u.shape == (4,)
    u2, _ = Controller(case1_params).step(np.array([0.005, 0.015]), np.zeros(4), np.ones(4))
    assert np.array_equal(u, u2)
    for Y, R, V in [("abc", np.zeros((1, 4)), np.zeros((1, 4))), (np.zeros((3, 2)), np.zeros((3, 5)), np.zeros((3, 4))),
                    (np.zeros((3, 2)), np.zeros((2, 4)), np.zeros((3, 4))),
                    (np.zeros((3, 2), dtype=complex), np.zeros((3, 4)), np.zeros((3, 4)))]:
        with pytest.raises(TsgError):
            c.run(Y, R, V)
    with pytest.raises(TsgError, match="xhat0: expected real numbers"):
        c.reset("0000")


# ---------------------------------------------------------------------------------------------
# the C contract on errors: u = 0 on a bound instance, nothing written on an unbound one
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("step", [None, GAINS / "paper_case1_step.c"], ids=["generic", "specialized"])
@pytest.mark.parametrize("precision", ["double", "float"])
def test_error_statuses_write_u_as_documented(step, precision):
    ctl = Controller.from_header(GAINS / "paper_case1.h", precision=precision, step=step)
    ffi, lib = ctl.binding.ffi, ctl.binding.lib
    y, r, v = ffi.new("tsg_real_t[2]", [0.005, 0.015]), ffi.new("tsg_real_t[4]"), ffi.new("tsg_real_t[4]")
    u = ffi.new("tsg_real_t[4]", [7.0] * 4)
    # bound instance, a NULL input: ERR_ARG, u = 0, state unchanged
    before = (list(ctl.binding.instance.xhat), list(ctl.binding.instance.lhat))
    for args in ((ffi.NULL, r, v), (y, ffi.NULL, v), (y, r, ffi.NULL)):
        u[0:4] = [7.0] * 4
        assert lib.tsg_step(ctl.binding.instance, *args, u) == lib.TSG_STATUS_ERR_ARG
        assert list(u) == [0.0] * 4
        assert (list(ctl.binding.instance.xhat), list(ctl.binding.instance.lhat)) == before
    assert lib.tsg_step(ctl.binding.instance, y, r, v, ffi.NULL) == lib.TSG_STATUS_ERR_ARG
    # never bound (zeroed), or after a failed tsg_init: ERR_ARG and u is not written
    zeroed = ffi.new("tsg_instance_t *")
    u[0:4] = [7.0] * 4
    assert lib.tsg_step(zeroed, y, r, v, u) == lib.TSG_STATUS_ERR_ARG and list(u) == [7.0] * 4
    bad = ffi.new("tsg_params_t *")  # all zero: h = 0 is invalid
    failed = ffi.new("tsg_instance_t *")
    assert lib.tsg_init(failed, bad) == lib.TSG_STATUS_ERR_ARG
    assert lib.tsg_step(failed, y, r, v, u) == lib.TSG_STATUS_ERR_ARG and list(u) == [7.0] * 4
    assert lib.tsg_step(ffi.NULL, y, r, v, u) == lib.TSG_STATUS_ERR_ARG and list(u) == [7.0] * 4


# ---------------------------------------------------------------------------------------------
# output targets
# ---------------------------------------------------------------------------------------------

def test_non_regular_outputs_are_refused(tmp_path):
    os.mkfifo(tmp_path / "fifo")
    (tmp_path / "dangling.h").symlink_to(tmp_path / "nowhere")
    for target, pattern in [(tmp_path / "fifo", "not a regular file"), (Path("/dev/null"), "not a regular file"),
                            (tmp_path / "dangling.h", "dangling symbolic link")]:
        one_line_error(cli("synth", str(DESIGN), "--header", str(target)), pattern)
        one_line_error(cli("synth", str(DESIGN), "--json", str(target)), pattern)
        one_line_error(cli("synth", str(DESIGN), "--step", str(target)), pattern)
    assert (tmp_path / "fifo").is_fifo() and (tmp_path / "dangling.h").is_symlink()
    assert not (tmp_path / "nowhere").exists()
    inputs = tmp_path / "in.csv"
    inputs.write_text(ROW)
    one_line_error(cli("replay", "--header", str(GAINS / "paper_case1.h"), "--inputs", str(inputs), "--out",
                       str(tmp_path / "fifo")), "not a regular file")
    one_line_error(cli("bench", "--json", str(tmp_path / "fifo"), "--steps", "10"), "not a regular file")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dangling.h", "fifo", "in.csv"]


def test_a_symlink_to_a_regular_file_is_written_through_and_stays_a_link(tmp_path):
    real = tmp_path / "real" / "paper_case1.h"
    real.parent.mkdir()
    real.write_text("old")
    link = tmp_path / "link.h"
    link.symlink_to(real)
    p = cli("synth", str(DESIGN), "--header", str(link))
    assert p.returncode == 0, p.stderr
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert real.read_text().startswith("/*\n * Autogenerated by tsgyro-rt")
    assert sorted(x.name for x in real.parent.iterdir()) == ["paper_case1.h"]  # no temporary left


def test_the_same_output_twice_and_an_output_that_is_an_input_are_refused(tmp_path):
    o = tmp_path / "o"
    one_line_error(cli("synth", str(DESIGN), "--header", f"{o}/x.h", "--json", f"{o}/../o/x.h"),
                   r"--header .* and --json .* are the same file")
    (tmp_path / "real.h").write_text("x")
    (tmp_path / "link.h").symlink_to(tmp_path / "real.h")
    one_line_error(cli("synth", str(DESIGN), "--json", str(tmp_path / "real.h"), "--step", str(tmp_path / "link.h")),
                   "are the same file")
    design = tmp_path / "d.toml"
    shutil.copy(DESIGN, design)
    one_line_error(cli("synth", str(design), "--header", str(design)), r"is the input design .* overwrite the input")
    one_line_error(cli("synth", "d.toml", "--json", "./d.toml", cwd=tmp_path), "overwrite the input")
    assert design.read_bytes() == DESIGN.read_bytes()
    inputs = tmp_path / "in.csv"
    inputs.write_text(ROW)
    one_line_error(cli("replay", "--design", str(design), "--inputs", str(inputs), "--out", str(inputs)),
                   "is the input --inputs")
    assert inputs.read_text() == ROW
    one_line_error(cli("bench", "--design", str(design), "--json", str(design)), "is the input --design")
    assert not o.exists() and (tmp_path / "real.h").read_text() == "x"


def test_the_banner_quotes_the_command_line_without_machine_paths(tmp_path, case1):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        d.mkdir()
        shutil.copy(DESIGN, d / "paper_case1.toml")
        p = cli("synth", str(d / "paper_case1.toml"), "--header", str(d / "out" / "g.h"), cwd=tmp_path)
        assert p.returncode == 0, p.stderr
    assert (a / "out" / "g.h").read_bytes() == (b / "out" / "g.h").read_bytes()
    assert str(tmp_path) not in (a / "out" / "g.h").read_text()
    assert " * regenerate:  tsgyro-rt synth paper_case1.toml --header g.h\n" in (a / "out" / "g.h").read_text()
    p = cli("synth", "a/paper_case1.toml", "--header", "a/out/rel.h", "--step", "a/out/rel_step.c", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    line = "tsgyro-rt synth a/paper_case1.toml --header a/out/rel.h --step a/out/rel_step.c"
    assert f" * regenerate:  {line}\n" in (a / "out" / "rel.h").read_text()
    assert f" * regenerate:  {line}\n" in (a / "out" / "rel_step.c").read_text()
    # the API's default names the design file and <name>.h
    assert " * regenerate:  tsgyro-rt synth paper_case1.toml --header paper_case1.h\n" in header_text(case1)


# ---------------------------------------------------------------------------------------------
# scenario and CSV files, numbers on the command line
# ---------------------------------------------------------------------------------------------

def test_files_that_are_not_utf8_are_one_line_errors(tmp_path):
    sc = tmp_path / "s.toml"
    sc.write_bytes(b'name = "caf\xe9"\ndesign = "x.toml"\n')
    one_line_error(cli("sil", str(sc)), r"s\.toml: scenario file is not UTF-8 text")
    csv = tmp_path / "in.csv"
    csv.write_bytes(ROW.encode() * 3 + b"0.1,\xff\xfe,0,0,0,0,0,0,0,0\n")
    one_line_error(cli("replay", "--header", str(GAINS / "paper_case1.h"), "--inputs", str(csv), "--out",
                       str(tmp_path / "o.csv")), r"in\.csv: line \d+: not UTF-8 text")
    assert not (tmp_path / "o.csv").exists()


def test_csv_cells_huge_or_not_plain_decimal_are_refused(tmp_path):
    csv = tmp_path / "in.csv"
    csv.write_text(ROW + "1" * (128 * 1024 + 10) + ",0,0,0,0,0,0,0,0,0\n")
    with pytest.raises(InputError, match=r"line 2: field larger than field limit"):
        read_inputs(csv)
    for cell in ("1_0", "\u0661\u0662", "0x10", "1e", "--1", "1,5".replace(",", ";"), "\uff11"):
        csv.write_text(ROW + f"{cell},0,0,0,0,0,0,0,0,0\n")
        with pytest.raises(InputError, match=r"line 2, column 1 \(y1\): not a number"):
            read_inputs(csv)
    csv.write_text(ROW + " -1.5e-3 ,+2,.5,5.,nan,-inf,Infinity,1E+2,0,0\n")
    Y, R, V = read_inputs(csv)
    assert Y[1].tolist() == [-1.5e-3, 2.0] and R[1, :2].tolist() == [0.5, 5.0] and np.isnan(R[1, 2])
    assert V[1].tolist() == [np.inf, 100.0, 0.0, 0.0] and R[1, 3] == -np.inf
    assert parse_real("1_000") is None and float("1_000") == 1000.0  # what Python alone would accept


def test_numbers_on_the_command_line_are_plain_decimals(tmp_path):
    one_line_error(cli("sil", "paper_case1", "--duration", "1_0"), r"--duration: not a decimal number: '1_0'")
    one_line_error(cli("sil", "paper_case1", "--duration", "\u0661"), r"--duration: not a decimal number")
    one_line_error(cli("bench", "--steps", "1_000"), r"--steps: expected a whole number")
    one_line_error(cli("bench", "--xhat0", "1_0,0,0,0", "--trace", "x.csv"), r"--xhat0: expected 4 comma-separated")
    one_line_error(cli("vectors", "--design", str(DESIGN), "--out", str(tmp_path / "v"), "--seed", "-1"),
                   r"--seed: must be >= 0, got -1")
    one_line_error(cli("compare", "--seed", "-3"), r"--seed: must be >= 0, got -3")
    one_line_error(cli("compare", "--random-steps", "99999999999"), r"--random-steps: need at least 2 \(and at most")
    one_line_error(cli("vectors", "--design", str(DESIGN), "--out", str(tmp_path / "v"), "--steps", "10000000000"),
                   r"--steps: need at least 10 vectors")
    one_line_error(cli("sil"), r"required: scenario \(see `tsgyro-rt sil --help`\)")
    assert not (tmp_path / "v").exists()


# ---------------------------------------------------------------------------------------------
# names become paths and C identifiers
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["../../../x", "/abs", "a/b", ".hidden", "-x", "a\\b", "", "x" * 101, "caf\u00e9",
                                  "a\n"])
def test_scenario_names_that_are_not_folder_names_are_refused(name):
    text = re.sub(r'^name = "[^"]*"', lambda _: f"name = {json_str(name)}", BUILTIN["paper_case1"], flags=re.M)
    with pytest.raises(DesignError, match=r"name: must be 1 to 100 letters"):
        parse_scenario(text, "s.toml", base=GAINS)


def json_str(s: str) -> str:
    """A TOML basic string (the JSON escapes are valid TOML)."""
    import json

    return json.dumps(s)


def test_scenario_names_with_hyphens_and_dots_are_fine():
    text = BUILTIN["paper_case1"].replace('name = "paper_case1"', 'name = "run-1.b_2"')
    assert parse_scenario(text, "s.toml", base=GAINS).name == "run-1.b_2"


def test_a_scenario_file_cannot_write_outside_out_sil(tmp_path):
    sc = tmp_path / "evil.toml"
    sc.write_text(BUILTIN["paper_case1"].replace('name = "paper_case1"', 'name = "../../../x"')
                  .replace('design = "paper_case1.toml"', f'design = "{DESIGN}"')
                  .replace('header = "paper_case1.h"', f'header = "{GAINS / "paper_case1.h"}"'))
    one_line_error(cli("sil", str(sc), "--duration", "0.001", "--no-plots", cwd=tmp_path), "name: must be")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["evil.toml"]


@pytest.mark.parametrize("name,pattern", [("a\n", "must be a C identifier part"),
                                          ("a b", "must be a C identifier part"),
                                          ("caf\u00e9", "must be a C identifier part"),
                                          ("_x", "must be a C identifier part"),
                                          ("tsg_ctrl", "the prefix tsg_ is the core's"),
                                          ("TSG_math", "the prefix tsg_ is the core's")])
def test_design_names_must_be_c_identifiers(name, pattern):
    text = re.sub(r'^name = "[^"]*"', lambda _: f"name = {json_str(name)}", DESIGN.read_text(), flags=re.M)
    with pytest.raises(DesignError, match=pattern):
        parse_design(text, "d.toml")


@pytest.mark.parametrize("name", ["ctrl", "math", "host", "sil", "status", "NX", "int"])
def test_design_names_like_the_cores_headers_still_build(tmp_path, name, case1):
    """The guard of a gains header carries a fixed prefix: a design called ctrl no longer hides tsg_ctrl.h."""
    text = re.sub(r'^name = "[^"]*"', f'name = "{name}"', DESIGN.read_text(), flags=re.M)
    (tmp_path / "d.toml").write_text(text)
    p = cli("synth", str(tmp_path / "d.toml"), "--header", str(tmp_path / "g.h"))
    assert p.returncode == 0, p.stderr
    assert f"#ifndef TSG_GAINS_{name.upper()}_H" in (tmp_path / "g.h").read_text()
    case1_params = from_synthesis(case1)
    ctl = Controller.from_header(tmp_path / "g.h")
    ref = Controller(case1_params)  # the same synthesis (the committed header may hold another machine's digits)
    args = ([0.005, 0.015], [0.0, 0.0, 4.17, 6.132], [4.17, 6.132, 0.0, 0.0])
    assert np.array_equal(ctl.step(*args)[0], ref.step(*args)[0])


def test_generated_names_cannot_meet_the_cores_macros():
    """No core macro ends like a gains-header macro, and no core guard carries the gains guard's prefix."""
    core = set()
    files = [*CSRC.rglob("*.[ch]"), CSRC / "Makefile", CSRC / "CMakeLists.txt",
             *(Path(__file__).resolve().parents[1] / "python" / "tsgyro_rt").glob("*.py"),
             *(Path(__file__).resolve().parents[1] / "python" / "tsgyro_rt" / "templates").glob("*")]
    for f in files:  # macros defined in C, and those the build lines pass with -D
        text = f.read_text(encoding="utf-8")
        core |= set(re.findall(r"#define\s+(TSG_\w+)", text)) | set(re.findall(r"-D(TSG_[A-Z0-9_]+)", text))
    core = {m for m in core if not m.startswith("TSG_NAME_")}  # placeholders in comments
    assert "TSG_CTRL_H" in core and len(core) > 20
    for m in core:
        assert not m.startswith("TSG_GAINS_"), m
        assert not re.fullmatch(rf"TSG_[A-Z0-9]\w*_({'|'.join(HEADER_MACROS)})", m), m  # TSG_<NAME>_<SUFFIX>
    assert header_guard("ctrl") == "TSG_GAINS_CTRL_H"


@pytest.mark.parametrize("section", ["reference", "plant_uncertainty", "sensor", "actuator", "metrics", "paper"])
def test_a_scenario_section_that_is_not_a_table_is_named(section):
    text = f'name = "x"\ndesign = "paper_case1.toml"\n{section} = 3\n'
    with pytest.raises(DesignError, match=rf"s\.toml: \[{section}\]: must be a table"):
        parse_scenario(text, "s.toml", base=GAINS)


def test_progress_lines_in_a_log_have_no_carriage_returns():
    import io

    from tsgyro_rt.sil import progress_printer

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    log, tty = io.StringIO(), Tty()
    for stream in (log, tty):
        cb = progress_printer(stream, min_seconds=0.0)
        for done in (10, 20, 30):
            cb(done, 30)
    assert "\r" not in log.getvalue() and log.getvalue().count("\n") == 2  # first and last, not every chunk
    assert tty.getvalue().count("\r") == 2 and tty.getvalue().endswith("\n")


def test_multi_line_errors_are_one_line_unless_verbose(tmp_path, monkeypatch):
    bad = tmp_path / "bad.h"
    bad.write_text("#define TSG_BAD_PARAMS_INIT { .A = 1 }\n")
    p = cli("replay", "--header", str(bad), "--inputs", str(tmp_path / "nope.csv"), "--out", str(tmp_path / "o.csv"))
    one_line_error(p, "nope.csv")
    (tmp_path / "in.csv").write_text(ROW)
    header = tmp_path / "g.h"
    text = (GAINS / "paper_case1.h").read_text().replace("#endif /* TSG_GAINS", "static int broken = ;\n#endif /* TSG_GAINS")
    header.write_text(text)  # a header the compiler rejects: its error has many lines
    p = cli("replay", "--header", str(header), "--inputs", str(tmp_path / "in.csv"), "--out", str(tmp_path / "o.csv"))
    one_line_error(p, r"more lines of detail: run with TSGYRO_RT_VERBOSE=1")
    monkeypatch.setenv("TSGYRO_RT_VERBOSE", "1")
    p = cli("replay", "--header", str(header), "--inputs", str(tmp_path / "in.csv"), "--out", str(tmp_path / "o.csv"))
    assert p.returncode == 2 and len(p.stderr.splitlines()) > 3 and "error" in p.stderr
    assert not (tmp_path / "o.csv").exists()


def test_bench_options_of_the_target_are_checked(tmp_path):
    one_line_error(cli("bench", "--mhz", "100"), r"--mhz is an option of --target")
    one_line_error(cli("bench", "--loop-hz", "1000"), r"--loop-hz is an option of --target")
    one_line_error(cli("bench", "--target", "cortex-m4f", "--mhz", "inf"), r"--mhz must be a finite number > 0")
    one_line_error(cli("bench", "--target", "cortex-m4f", "--loop-hz", "nan"), r"--loop-hz must be a finite number")
    one_line_error(cli("sil", "paper_case1", "--trace-every", "1_0"), r"--trace-every: expected a whole number")


def test_the_reference_step_checks_its_inputs_as_the_c_binding_does(case1_params):
    ref = ReferenceController(case1_params)
    z2, z4 = np.zeros(2), np.zeros(4)
    for args, pattern in [(("12", z4, z4), "y: expected real numbers"), (("1234", z4, z4), "y: expected real"),
                          (([1, 2, 3], z4, z4), r"y: expected 2 numbers"), ((z2, np.zeros(5), z4), r"r: expected 4"),
                          (([1j, 2], z4, z4), "y: expected real numbers")]:
        with pytest.raises(TsgError, match=pattern):
            ref.step(*args)
    assert ref.step([0.005, 0.015], [0, 0, 0, 0], [1, 1, 1, 1])[1] == 0


def test_outputs_inside_an_output_folder_cannot_overwrite_an_input(tmp_path):
    design = tmp_path / "paper_case1.toml"
    shutil.copy(DESIGN, design)
    v = tmp_path / "v"
    v.mkdir()
    (v / "paper_case1.h").symlink_to(design)
    one_line_error(cli("vectors", "--design", str(design), "--out", str(v), "--steps", "10"),
                   r"is the input .*paper_case1\.toml; writing it would overwrite the input")
    sc = tmp_path / "sc.toml"
    sc.write_text(BUILTIN["paper_case1"].replace('design = "paper_case1.toml"', f'design = "{design}"')
                  .replace('header = "paper_case1.h"\n', "").replace('step = "paper_case1_step.c"\n', ""))
    s = tmp_path / "s"
    s.mkdir()
    (s / "metrics.json").symlink_to(sc)
    before = sc.read_text()
    one_line_error(cli("sil", str(sc), "--duration", "0.001", "--out", str(s), "--no-plots"),
                   r"holds 'metrics\.json', which is not a file of a run")  # a link is not an earlier run's file
    one_line_error(cli("sil", str(sc), "--duration", "0.001", "--out", str(s), "--no-plots", "--force"),
                   r"metrics\.json is the input .*sc\.toml")
    assert sc.read_text() == before and design.read_bytes() == DESIGN.read_bytes()
    assert sorted(p.name for p in s.iterdir()) == ["metrics.json"]


def test_odd_paths_cannot_break_the_generated_c(tmp_path):
    odd = tmp_path / "q*"
    odd.mkdir()
    p = cli("synth", str(DESIGN), "--header", "q*/p.h", "--step", "q*/p_step.c", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert " * regenerate:  tsgyro-rt synth paper_case1.toml --header q* /p.h --step q* /p_step.c\n" \
        in (odd / "p.h").read_text()
    ctl = Controller.from_header(odd / "p.h", step=odd / "p_step.c")  # both compile
    assert ctl.step([0.005, 0.015], np.zeros(4), np.zeros(4))[1] == 0
    raw = os.fsencode(tmp_path) + b"/\xff.h"
    p = subprocess.run([sys.executable, "-m", "tsgyro_rt.cli", "synth", str(DESIGN), "--header", raw],
                       capture_output=True, env=dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]
                                                                                 / "python")))
    assert p.returncode == 0, p.stderr
    assert b"\\xff.h" in open(raw, "rb").read()


def test_huge_counts_in_scenarios_are_named():
    base = BUILTIN["paper_case1"]
    for text, pattern in [(base.replace("duration = 1.0", "duration = 1.0\ntrace_every = 100000000000000000000"),
                           r"trace_every: must be below 2\^53"),
                          (base + "\n[sensor]\nnan_steps = [100000000000000000000]\n",
                           r"\[sensor\]\.nan_steps: must be a list of step indices in \[0, 2\^53\)")]:
        with pytest.raises(DesignError, match=pattern):
            parse_scenario(text, "s.toml", base=GAINS)
    one_line_error(cli("sil", "paper_case1", "--trace-every", "1000000000000000000000000000"),
                   r"--trace-every must be >= 1 and below 2\^53")
