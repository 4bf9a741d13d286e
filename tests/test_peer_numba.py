"""bench/peer_numba.py, the numba peer of the batched loop: the same closed loop, without needing numba.

Without numba the script's loop is plain Python (its decorators become no-ops), so a
short run of it can be compared with ``run_batch`` here; its ``main`` refuses to
measure and says how to install numba.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import sys

import numpy as np
import pytest

from tsgyro_rt import batch

from conftest import ROOT


@pytest.fixture(scope="module")
def peer():
    spec = importlib.util.spec_from_file_location("peer_numba", ROOT / "bench" / "peer_numba.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["peer_numba"] = mod
    try:
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.modules.pop("peer_numba", None)


@pytest.mark.parametrize("roots", [False, True])
def test_peer_is_the_loop_of_run_batch(peer, roots):
    """Noise-free runs with spread plants: the peer's metrics equal run_batch's to rounding."""
    scs = peer.campaign(3, 0.0)
    duration, after = 0.002, 0.001
    args = peer.peer_inputs(scs, duration, after, roots=roots)
    assert args["steps"] == 200 and args["after_start"] == 100
    peer.peer_run(**args)
    out = args["out"]
    ours = batch.run_batch(scs, duration=duration, after=after)
    for i, o in enumerate(ours):
        np.testing.assert_allclose(out[i, 4:8], o["true_error_after_max"], rtol=1e-9)
        np.testing.assert_allclose(out[i, 0:4], o["true_error"]["max_abs"], rtol=1e-9)
        np.testing.assert_allclose(out[i, 8:12], o["control"]["rms"], rtol=1e-9)
        np.testing.assert_allclose(out[i, 12:16], o["control"]["max_abs"], rtol=1e-9)
        np.testing.assert_allclose(out[i, 16:20], o["estimation_error"]["rms"], rtol=1e-6)
        np.testing.assert_allclose(out[i, 20:22], o["dob_error_rms"], rtol=1e-9)
        assert out[i, 22] == o["steps"]
    # the spread reaches the plant: runs differ
    assert not np.allclose(out[0, 8:12], out[1, 8:12], rtol=1e-6)


def test_peer_refuses_what_it_does_not_implement(peer):
    sc = dataclasses.replace(peer.campaign(1, 0.0)[0], quantization=1e-6, source="q.toml")
    with pytest.raises(SystemExit, match=r"q.toml: the peer does not implement this scenario: .*quantization"):
        peer.peer_inputs([sc], 0.001, 0.0)


def test_main_without_numba_says_how_to_install(peer, monkeypatch, capsys):
    monkeypatch.setattr(peer, "numba", None)
    assert peer.main(["--runs", "2"]) == 2
    err = capsys.readouterr().err
    assert "numba is not installed" in err and "pip install numba" in err
