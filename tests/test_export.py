"""Header and JSON export: strict compile, exact round trip, determinism, committed files current."""

from __future__ import annotations

import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from tsgyro_rt.design import load_design
from tsgyro_rt.export import HEADER_FORMAT, header_text, report_dict, report_json
from tsgyro_rt.params import FIELDS, from_synthesis
from tsgyro_rt.synth import synthesize

from conftest import CSRC, GAINS, make_gains_command

STRICT = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wconversion", "-Wdouble-promotion", "-Wshadow",
          "-Wstrict-prototypes", "-Werror"]
NUM_RE = re.compile(r"TSG_R\(([^)]*)\)")
#: How far a synthesis on another machine may land from the committed gains (see test_committed_gains_are_current).
SOLVER_RTOL = 1e-7
COMPILERS = [c for c in ("gcc", "clang") if shutil.which(c)]

USE_C = """\
#include "{name}.h"
static const tsg_params_t params = TSG_{up}_PARAMS_INIT;
int main(void)
{{
    tsg_instance_t inst;
    return (int)tsg_init(&inst, &params) + (TSG_{up}_NX != TSG_NX) + (TSG_{up}_NY != TSG_NY);
}}
"""


def params_in_header_order(result):
    sp = from_synthesis(result)
    return np.concatenate([np.ravel(getattr(sp, f)) for f in FIELDS])


@pytest.mark.parametrize("cc", COMPILERS)
@pytest.mark.parametrize("precision", ["double", "float"])
def test_generated_header_compiles_strictly_and_initializes(tmp_path, case1, cc, precision):
    (tmp_path / "paper_case1.h").write_text(header_text(case1))
    (tmp_path / "use.c").write_text(USE_C.format(name="paper_case1", up="PAPER_CASE1"))
    flags = STRICT + (["-DTSG_USE_FLOAT"] if precision == "float" else [])
    exe = tmp_path / "use"
    subprocess.run([cc, *flags, f"-I{CSRC}", f"-I{tmp_path}", str(tmp_path / "use.c"), str(CSRC / "tsg_ctrl.c"),
                    "-lm", "-o", str(exe)], check=True, capture_output=True, text=True)
    assert subprocess.run([str(exe)]).returncode == 0


def test_header_numbers_round_trip_exactly(case1):
    text = header_text(case1)
    body = text[text.index("#define TSG_PAPER_CASE1_PARAMS_INIT"):]
    nums = np.array([float(s) for s in NUM_RE.findall(body)])
    want = params_in_header_order(case1)
    assert nums.shape == want.shape
    assert np.array_equal(nums, want)  # bit for bit


def test_header_has_guard_dimension_macros_and_a_deterministic_banner(case1):
    text = header_text(case1)
    assert "#ifndef TSG_GAINS_PAPER_CASE1_H\n#define TSG_GAINS_PAPER_CASE1_H" in text
    for m in ("NX 4", "NY 2", "NU 4", "NR 4"):
        assert f"#define TSG_PAPER_CASE1_{m}" in text
    assert case1.design.sha256 in text
    assert "CLARABEL" in text and "do not modify" in text
    assert not re.search(r"20\d\d-\d\d-\d\d", text)  # no timestamp
    again = synthesize(load_design(GAINS / "paper_case1.toml"))
    assert header_text(again) == text
    assert report_json(again) == report_json(case1)


def test_json_report_has_the_documented_keys(case1):
    d = report_dict(case1)
    for k in ("A", "C", "L", "P", "regions", "eigenvalues", "margins", "h", "ad", "bd", "alpha", "beta", "eta", "chi"):
        assert k in d, k
    assert np.array(d["A"]).shape == (4, 4, 4) and np.array(d["L"]).shape == (4, 4, 2)
    assert np.array(d["eigenvalues"]).shape == (4, 4, 2)
    assert d["ad"] == pytest.approx(np.exp(-1.0), rel=1e-15)
    assert d["bd"] == pytest.approx((1 - np.exp(-1.0)) * 100 * 1000, rel=1e-14)
    json.dumps(d)


def _numbers_and_skeleton(text: str):
    """The header's numbers and its text with each number as N and every run of whitespace as one space.

    The column padding after a number follows its digit count, so the layout is compared
    without it: another machine's solver may give other last digits, and so other widths.
    """
    body = text[text.index("#ifndef"):]
    return np.array([float(s) for s in NUM_RE.findall(body)]), re.sub(r"\s+", " ", NUM_RE.sub("N", body))


@pytest.mark.parametrize("stem", ["paper_case1", "paper_case2", "paper_printed"])
def test_committed_gains_are_current(stem):
    """gains/*.h and *.json were generated from the current TOML by the current code.

    Same machine and solver give the same bytes; on another machine (or another BLAS or
    solver release) the interior-point solution's last digits differ: small off-diagonal
    gains were seen 2.6e-9 relative apart. Numbers are compared to 1e-7 relative there,
    far below what any change of a design or of the synthesis moves them.
    """
    design = load_design(GAINS / f"{stem}.toml")
    result = synthesize(design)
    committed = (GAINS / f"{stem}.h").read_text()
    fresh = header_text(result, make_gains_command(stem))
    assert f"sha256 {design.sha256}" in committed, "header was generated from another version of the TOML: make gains"
    if committed != fresh:
        n1, s1 = _numbers_and_skeleton(committed)
        n2, s2 = _numbers_and_skeleton(fresh)
        assert s1 == s2, "header layout changed: run `make gains`"
        np.testing.assert_allclose(n1, n2, rtol=SOLVER_RTOL, atol=1e-12, err_msg="gains changed: run `make gains`")
    cj = json.loads((GAINS / f"{stem}.json").read_text())
    fj = report_dict(result)
    assert cj["design_sha256"] == design.sha256
    assert set(cj) == set(fj), "the JSON report's keys changed: run `make gains`"
    np.testing.assert_allclose(cj["L"], fj["L"], rtol=SOLVER_RTOL, atol=1e-12)


@pytest.mark.parametrize("stem", ["paper_case1", "paper_case2", "paper_printed"])
def test_read_header_gives_back_what_the_compiler_reads(stem):
    """The one reader of a gains header: its constants equal the ones the C compiler takes from it, bit for bit."""
    from tsgyro_rt.controller import Controller
    from tsgyro_rt.export import read_header

    info = read_header(GAINS / f"{stem}.h")
    compiled = Controller.from_header(GAINS / f"{stem}.h").params
    for f in FIELDS:
        a, b = np.asarray(getattr(info.params, f)), np.asarray(getattr(compiled, f))
        assert a.shape == b.shape and np.array_equal(a, b), f
    design = load_design(GAINS / f"{stem}.toml")
    assert info.name == stem.upper() and info.h == design.h and info.time_scale == design.time_scale
    assert info.design_sha256 == design.sha256 and info.header_format == HEADER_FORMAT == 3


def test_read_header_refuses_what_is_not_a_gains_header(tmp_path, case1_params):
    from tsgyro_rt.errors import InputError
    from tsgyro_rt.export import header_for_params, read_header

    made = tmp_path / "made.h"
    made.write_text(header_for_params(case1_params.with_(h=2e-5), "made", time_scale=3.0))
    info = read_header(made)
    assert (info.name, info.h, info.time_scale, info.design_sha256) == ("MADE", 2e-5, 3.0, None)
    text = made.read_text()
    cases = {"not_gains.h": "#define X 1\n", "bin.h": b"\xff\xfe",
             "short.h": re.sub(r"\.eta = \{[^}]*\}", ".eta = {TSG_R(1.0)}", text),
             "extra.h": text.replace(".h = ", ".hh = TSG_R(1.0),\n  .h = "),
             "missing.h": re.sub(r"  \.u_max = [^\n]*\n", "", text)}
    for name, body in cases.items():
        f = tmp_path / name
        f.write_bytes(body) if isinstance(body, bytes) else f.write_text(body)
        with pytest.raises(InputError, match=re.escape(str(f))):
            read_header(f)
    with pytest.raises(InputError, match="cannot read header"):
        read_header(tmp_path / "nope.h")


def test_read_header_gives_the_number_of_inputs_nu(tmp_path, case1_params):
    """TSG_<NAME>_NU, 4 where a header has no such macro; a value outside 1..4 is refused."""
    from tsgyro_rt.errors import InputError
    from tsgyro_rt.export import header_for_params, read_header

    text = header_for_params(case1_params, "made")
    assert "#define TSG_MADE_NU 4" in text
    for name, body, nu in (("four.h", text, 4), ("two.h", text.replace("TSG_MADE_NU 4", "TSG_MADE_NU 2"), 2),
                           ("none.h", re.sub(r"#define TSG_MADE_NU [^\n]*\n", "", text), 4)):
        (tmp_path / name).write_text(body)
        assert read_header(tmp_path / name).nu == nu, name
        assert ("TSG_MADE_NU" in body) == (name != "none.h")
    (tmp_path / "bad.h").write_text(text.replace("TSG_MADE_NU 4", "TSG_MADE_NU 9"))
    with pytest.raises(InputError, match="TSG_MADE_NU"):
        read_header(tmp_path / "bad.h")
