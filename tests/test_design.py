"""Design files: every kind of bad input gives one clear message naming file and key."""

from __future__ import annotations

import re

import pytest

from tsgyro_rt.design import load_design, parse_design
from tsgyro_rt.errors import DesignError

from conftest import GAINS

BASE = (GAINS / "paper_case1.toml").read_text()


def edit(old: str, new: str) -> str:
    assert old in BASE, old
    return BASE.replace(old, new, 1)


def test_paper_design_loads():
    d = load_design(GAINS / "paper_case1.toml")
    assert d.name == "paper_case1"
    assert d.observer.method == "lmi" and d.observer.objective == "min_gain"
    assert d.observer.regions.tolist() == [[10, 50], [10, 30], [5, 20], [2, 30]]
    assert d.smc.alpha.tolist() == [0.75, 0.8, 0.75, 0.875]
    assert d.smc.beta.tolist() == [1.75, 1.4, 1.25, 1.5]
    assert len(d.sha256) == 64


BAD = [
    (edit("kxx = 80.98\n", ""), r"\[plant\]\.kxx: missing key"),
    (edit("[dob]\nT = 1e-5", "[dob]\nT = -1e-5"), r"\[dob\]\.T: must be > 0"),
    (edit("[[10, 50], [10, 30]", "[[50, 10], [10, 30]"), r"\[observer\]\.regions\[0\]: a must be < b"),
    (edit("[[10, 50], [10, 30], [5, 20], [2, 30]]", "[[10, 50], [10, 30], [5, 20]]"),
     r"\[observer\]\.regions: wrong shape: expected a 4x2 array"),
    (edit("[[10, 50], [10, 30]", "[[10, 50, 3], [10, 30]"), r"\[observer\]\.regions\[0\]: wrong shape"),
    (edit("eta = [10, 3, 20, 30]", 'eta = [10, "3", 20, 30]'), r"\[smc\]\.eta\[1\]: must be a number"),
    (edit("m = 0.57e-8", 'm = "heavy"'), r"\[plant\]\.m: must be a number"),
    (edit('method = "lmi"', 'method = "pole_placement"'), r"\[observer\]\.method: unknown method 'pole_placement'"),
    (edit('objective = "min_gain"', 'objective = "fastest"'), r"\[observer\]\.objective: unknown objective"),
    (edit("kxy = 5.0", "kxy = 5.0\nkyx = 5.0"), r"\[plant\]\.kyx: unknown key"),
    (edit("p = [3, 4, 3, 7]", "p = [3, 4, 5, 7]"), r"\[smc\]\.p\[2\], \[smc\]\.q\[2\]: alpha = p/q must be in \(0, 1\)"),
    (edit("m = [7, 7, 5, 3]", "m = [7, 7, 5, 2]"), r"\[smc\]\.m\[3\], \[smc\]\.n\[3\]: beta = m/n must be > 1"),
    (edit('method = "lmi"', 'method = "given"'), r"\[observer\]\.L: missing key"),
    (edit('name = "paper_case1"', 'name = "paper case 1"'), r"name: must be a C identifier"),
    (edit("[timing]\n", "[timing\n"), r"TOML syntax error: .*line \d+"),
    (edit("[fuzzy]\nxmax = 10.0", "[fuzzy]\nxmax = 0.0"), r"\[fuzzy\]\.xmax: must be > 0"),
    (edit("h = 1e-5", "h = nan"), r"\[timing\]\.h: must be finite"),
    (edit("h = 1e-5", "h = 1e-5\ndiscrete_margin = 0.0"), r"\[timing\]\.discrete_margin: must be in \(0, 1\), got 0\.0"),
    (edit("h = 1e-5", "h = 1e-5\ndiscrete_margin = 1"), r"\[timing\]\.discrete_margin: must be in \(0, 1\), got 1\.0"),
    (edit("h = 1e-5", 'h = 1e-5\ndiscrete_margin = "big"'), r"\[timing\]\.discrete_margin: must be a number"),
    # derived numbers: each key in range, a product or square of them is not
    (edit("w0 = 1.0e3", "w0 = 1e-200"), r"\[plant\]\.m, \[plant\]\.w0: m w0\^2 underflows to 0"),
    (edit("w0 = 1.0e3", "w0 = 1e200"), r"\[plant\]\.m, \[plant\]\.w0: m w0\^2 overflows"),
    (edit("omega_z = 5.0", "omega_z = 1e300"),
     r"\[plant\]\.kxx, \[plant\]\.m, \[plant\]\.omega_z, \[plant\]\.w0: derived coefficient c1 = "
     r"\(kxx - m omega_z\^2\)/\(m w0\^2\) is not a finite number \(-inf\)"),
    (edit("q0 = 1.0e-5", "q0 = 1e200"), r"\[plant\]\.kx3, \[plant\]\.q0, .*derived coefficient e1"),
    (edit("xmax = 10.0", "xmax = 1e-200"), r"\[fuzzy\]\.xmax: 1e-200 squared underflows to 0"),
    (edit("ymax = 10.0", "ymax = 1e200"), r"\[fuzzy\]\.ymax: 1e\+200 squared overflows"),
    (edit("ymax = 10.0", "ymax = 1e153").replace("ky3 = 3.56e6", "ky3 = 3.56e10"),
     r"\[fuzzy\]\.ymax, \[plant\]\.ky3: e2 ymax\^2 = .* overflows"),
    (edit("eps = 1000.0", "eps = 1e200").replace("delta = 100.0", "delta = 1e200"),
     r"\[dob\]\.delta, \[dob\]\.eps: delta eps overflows"),
    (edit("T = 1e-5", "T = 1e-305"), r"\[dob\]\.delta, \[dob\]\.eps, \[dob\]\.T: delta eps / T overflows"),
    (edit("zeta = 1.0", "zeta = 1e300").replace("T = 1e-5", "T = 1e-10"), r"\[dob\]\.zeta, \[dob\]\.T: zeta / T"),
    (edit("zeta = 1.0", "zeta = 0.0").replace("T = 1e-5", "T = 1.0").replace("delta = 100.0", "delta = 1e150")
     .replace("eps = 1000.0", "eps = 1e150").replace("h = 1e-5", "h = 1e10"),
     r"\[dob\]\.T, \[dob\]\.delta, \[dob\]\.eps, \[dob\]\.zeta, \[timing\]\.h: the discrete DOB coefficients ad = 1\.0, "
     r"bd = inf"),
]


@pytest.mark.parametrize("text,pattern", BAD, ids=[p for _, p in BAD])
def test_bad_input_names_file_and_key(text, pattern):
    with pytest.raises(DesignError) as ei:
        parse_design(text, "my_design.toml")
    msg = str(ei.value)
    assert msg.startswith("my_design.toml: ")
    assert re.search(pattern, msg), msg


def test_missing_file_is_a_design_error(tmp_path):
    with pytest.raises(DesignError, match="cannot read design file"):
        load_design(tmp_path / "nope.toml")


def test_hash_is_of_the_file_bytes(tmp_path):
    import hashlib

    p = tmp_path / "d.toml"
    p.write_bytes(BASE.encode())
    assert load_design(p).sha256 == hashlib.sha256(BASE.encode()).hexdigest()


@pytest.mark.parametrize("key,value", [("m", 1e-300), ("m", 1e300), ("w0", 1e200), ("w0", 1e-200), ("kxx", 1e300),
                                       ("q0", 1e300), ("omega_z", 1e300)])
def test_coefficients_never_raise_on_extremes(key, value):
    """model.coefficients gives inf or NaN (not OverflowError, ZeroDivisionError); the design check names the key."""
    import dataclasses
    import math

    from tsgyro_rt.model import coefficients, model_problem

    plant = dataclasses.replace(load_design(GAINS / "paper_case1.toml").plant, **{key: value})
    k = coefficients(plant)
    bad = model_problem(plant, 10.0, 10.0)
    finite = all(math.isfinite(getattr(k, n)) for n in ("a1", "a2", "b1", "b2", "c1", "c2", "d1", "d2", "e1", "e2"))
    if not finite:
        assert bad is not None and f"[plant].{key}" in bad[0]


def test_coefficients_are_unchanged_for_the_paper():
    """The guarded arithmetic is the same arithmetic: bit for bit the formulas of DESIGN.md section 1."""
    from tsgyro_rt.model import coefficients

    p = load_design(GAINS / "paper_case1.toml").plant
    k = coefficients(p)
    assert k.c1 == (p.kxx - p.m * p.omega_z ** 2) / (p.m * p.w0 ** 2)
    assert k.e2 == p.ky3 * p.q0 ** 2 / (p.m * p.w0 ** 2)
    assert k.b1 == (p.dxy - 2.0 * p.m * p.omega_z) / (p.m * p.w0)
