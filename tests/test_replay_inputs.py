"""replay: an input CSV with a byte-order mark, and what --help says of a force design's columns."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tsgyro_rt.cli import main
from tsgyro_rt.replay import INPUT_COLUMNS, read_inputs

GAINS = Path(__file__).resolve().parents[1] / "gains"
ROWS = "0.001,-0.002,0,0,0,0,0,0,0,0\n0.002,0.001,1,0,0,0,0,0,0,0\n"


@pytest.mark.parametrize("header", [True, False])
def test_a_utf8_bom_is_skipped(tmp_path, header):
    plain, bom = tmp_path / "plain.csv", tmp_path / "bom.csv"
    text = (",".join(INPUT_COLUMNS) + "\n" if header else "") + ROWS
    plain.write_text(text, encoding="utf-8")
    bom.write_bytes(b"\xef\xbb\xbf" + text.encode())
    for a, b in zip(read_inputs(plain), read_inputs(bom)):
        np.testing.assert_array_equal(a, b)
    assert read_inputs(bom)[0].shape == (2, 2)


def test_replay_help_names_the_columns_a_force_design_writes(tmp_path, capsys):
    inp, out = tmp_path / "in.csv", tmp_path / "out.csv"
    inp.write_text(ROWS, encoding="utf-8")
    assert main(["replay", "--design", str(GAINS / "force_case1.toml"), "--inputs", str(inp), "--out", str(out)]) == 0
    header = out.read_text().splitlines()[0].split(",")
    u = [c for c in header if c.startswith("u")]
    assert u == ["u1", "u2"]
    capsys.readouterr()
    with pytest.raises(SystemExit):
        main(["replay", "--help"])
    helptext = " ".join(capsys.readouterr().out.split())
    assert "u1,u2,xhat1.." in helptext and "force design" in helptext
