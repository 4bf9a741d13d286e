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
    (edit("p = [3, 4, 3, 7]", "p = [3, 4, 5, 7]"), r"\[smc\]\.p\[2\]: alpha = p/q must be in \(0, 1\)"),
    (edit("m = [7, 7, 5, 3]", "m = [7, 7, 5, 2]"), r"\[smc\]\.m\[3\]: beta = m/n must be > 1"),
    (edit('method = "lmi"', 'method = "given"'), r"\[observer\]\.L: missing key"),
    (edit('name = "paper_case1"', 'name = "paper case 1"'), r"name: must be a C identifier"),
    (edit("[timing]\n", "[timing\n"), r"TOML syntax error: .*line \d+"),
    (edit("[fuzzy]\nxmax = 10.0", "[fuzzy]\nxmax = 0.0"), r"\[fuzzy\]\.xmax: must be > 0"),
    (edit("h = 1e-5", "h = nan"), r"\[timing\]\.h: must be finite"),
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
