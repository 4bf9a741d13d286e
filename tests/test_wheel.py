"""A wheel install works on its own: built from a copy of the tree, installed into a fresh venv, run elsewhere.

The fresh venv has no pip and no packages of its own: the wheel is installed into it by
this environment's pip (``pip --python``, no index, no dependencies) and a ``.pth`` file
then points it at this environment's site-packages for numpy, cvxpy, unicorn ... Only
``.pth`` files of a venv's own site-packages are executed, so the editable install of
this environment (an import hook set up by a ``.pth`` there) stays inactive, and the
tests check that ``tsgyro_rt`` is imported from the wheel.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT

#: Not part of a build of the package: the test's copy of the tree leaves them out.
_IGNORE = shutil.ignore_patterns(".git", ".venv", "build", "out", "dist", "*.egg-info", "__pycache__",
                                 ".pytest_cache", ".benchmarks", "*.so", "*.o", "tests", "bench")


def _shipped(top: str) -> dict[str, bytes]:
    """Every file of the repository's csrc/ or gains/ (what the wheel must carry), by relative path."""
    out = {}
    for p in sorted((ROOT / top).rglob("*")):
        rel = p.relative_to(ROOT)
        if p.is_file() and "build" not in rel.parts and "__pycache__" not in rel.parts and p.suffix != ".o":
            out[rel.as_posix()] = p.read_bytes()
    return out


def _run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, **kw)


@pytest.fixture(scope="module")
def source_copy(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("wheel") / "src"
    shutil.copytree(ROOT, src, ignore=_IGNORE)
    return src


@pytest.fixture(scope="module")
def wheel(source_copy) -> Path:
    dist = source_copy.parent / "dist"
    r = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
              "-w", str(dist), str(source_copy)])
    assert r.returncode == 0, r.stdout + r.stderr
    (whl,) = dist.glob("tsgyro_rt-*.whl")
    return whl


@pytest.fixture(scope="module")
def venv(wheel) -> Path:
    """A fresh venv with the wheel installed (and this environment's packages for the dependencies)."""
    v = wheel.parent.parent / "venv"
    r = _run([sys.executable, "-m", "venv", "--without-pip", str(v)])
    assert r.returncode == 0, r.stderr
    py = v / "bin" / "python"
    r = _run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "--no-index", "-q",
              str(wheel)])
    assert r.returncode == 0, r.stdout + r.stderr
    purelib = _run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip()
    here = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (Path(purelib) / "zz_test_environment.pth").write_text("\n".join(sorted(here)) + "\n", encoding="utf-8")
    return v


@dataclass(frozen=True)
class Install:
    """The venv with the wheel, used from an unrelated folder with a cache of its own."""

    venv: Path
    cwd: Path
    env: dict[str, str]

    def run(self, exe: str, *args: str) -> subprocess.CompletedProcess:
        """Run a program of the venv's bin/ in :attr:`cwd`."""
        return _run([str(self.venv / "bin" / exe), *args], cwd=self.cwd, env=self.env)

    def package(self) -> Path:
        """The folder ``tsgyro_rt`` is imported from."""
        r = self.run("python", "-c", "import tsgyro_rt; print(tsgyro_rt.__file__)")
        assert r.returncode == 0, r.stderr
        return Path(r.stdout.strip()).parent


@pytest.fixture()
def inst(venv, tmp_path) -> Install:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env.update(TSGYRO_RT_CACHE=str(tmp_path / "cache"), PYTHONNOUSERSITE="1",
               PATH=f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}")
    (tmp_path / "elsewhere").mkdir()
    return Install(venv, tmp_path / "elsewhere", env)


def test_the_wheel_carries_csrc_and_gains(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        for top in ("csrc", "gains"):
            want = _shipped(top)
            assert want, top
            for rel, data in want.items():
                assert f"tsgyro_rt/_data/{rel}" in names, rel
                assert z.read(f"tsgyro_rt/_data/{rel}") == data, rel
        assert {"csrc/Makefile", "csrc/host/tsg_target.ld", "csrc/host/tsg_sil.c",
                "gains/paper_case1.toml", "gains/paper_case1.h"} <= {n.split("_data/", 1)[-1] for n in names}
        assert not any("/build/" in n or n.endswith(".o") for n in names)


def test_the_sdist_carries_csrc_and_gains(source_copy, tmp_path):
    r = _run([sys.executable, "-c", "import sys; from setuptools import build_meta as b; "
              "print(b.build_sdist(sys.argv[1]))", str(tmp_path)], cwd=source_copy)
    assert r.returncode == 0, r.stderr
    with tarfile.open(tmp_path / r.stdout.strip().splitlines()[-1]) as t:
        names = {n.split("/", 1)[1] for n in t.getnames() if "/" in n}
    assert set(_shipped("csrc")) | set(_shipped("gains")) <= names


def test_the_package_is_imported_from_the_wheel(venv, inst):
    pkg = inst.package()
    assert pkg.is_relative_to(venv), pkg  # not the editable install of the source tree
    assert (pkg / "_data" / "csrc" / "tsg_ctrl.c").is_file()
    r = inst.run("python", "-c", "from tsgyro_rt.resources import csrc_dir, gains_dir; print(csrc_dir()); "
                 "print(gains_dir())")
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [str(pkg / "_data" / "csrc"), str(pkg / "_data" / "gains")]


def test_wheel_sil_and_replay_from_another_folder(inst):
    r = inst.run("tsgyro-rt", "sil", "paper_case1", "--duration", "0.01", "--no-plots", "--out", "sil",
                 "--save-inputs")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "status: all steps clean" in r.stdout
    out = inst.cwd / "sil"
    assert {p.name for p in out.iterdir()} == {"traces.npz", "metrics.json", "inputs.csv", "report.txt"}
    with np.load(out / "traces.npz") as tr:
        assert np.all(np.isfinite(tr["u"])) and len(tr["u"]) == 1000

    header = inst.package() / "_data" / "gains" / "paper_case1.h"
    r = inst.run("tsgyro-rt", "replay", "--header", str(header), "--inputs", "sil/inputs.csv", "--out", "r.csv",
                 "--xhat0", "0.005,0.015,0,0")  # the scenario starts with Xhat(0) = X(0)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "replayed 1000 steps (double); 0 with an error status" in r.stdout
    rows = (inst.cwd / "r.csv").read_text().splitlines()
    assert len(rows) == 1001 and rows[0].startswith("u1,u2,u3,u4")
    # the wheel's C step on the SIL inputs gives the SIL run's outputs
    u = np.loadtxt(inst.cwd / "r.csv", delimiter=",", skiprows=1)[:, :4]
    with np.load(out / "traces.npz") as tr:
        assert np.array_equal(u, tr["u"])


def test_wheel_synth_writes_the_specialized_step(inst):
    """The step generator's C template is package data too."""
    design = inst.package() / "_data" / "gains" / "paper_case1.toml"
    r = inst.run("tsgyro-rt", "synth", str(design), "--header", "g.h", "--step", "g_step.c")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "tsg_check_step_args(inst, y, r, v, u)" in (inst.cwd / "g_step.c").read_text()


def test_wheel_fmu_carries_the_fmi2_headers(inst):
    """The FMI 2.0 headers and the wrapper template are package data: `tsgyro-rt fmu` works from the wheel."""
    design = inst.package() / "_data" / "gains" / "paper_case1.toml"
    r = inst.run("tsgyro-rt", "fmu", str(design), "--out", "c.fmu")
    assert r.returncode == 0, r.stdout + r.stderr
    fmi2 = ROOT / "python" / "tsgyro_rt" / "fmi2"
    assert (inst.package() / "fmi2" / "LICENSE.txt").is_file()
    with zipfile.ZipFile(inst.cwd / "c.fmu") as z:
        for h in ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
            assert z.read(f"sources/{h}") == (fmi2 / h).read_bytes()
        assert "binaries/linux64/paper_case1.so" in z.namelist()


def test_wheel_bench_target(inst):
    from test_target import _need_cross

    _need_cross()
    r = inst.run("tsgyro-rt", "bench", "--target", "cortex-m4f", "--steps", "50")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "Cortex-M4F (emulated, unicorn)" in r.stdout
    assert "50/50 steps bit-identical" in r.stdout


def test_wheel_without_c_sources_says_what_is_missing(inst, tmp_path):
    pkg = inst.package()
    csrc = pkg / "_data" / "csrc"
    csrc.rename(tmp_path / "csrc-away")
    try:
        header = pkg / "_data" / "gains" / "paper_case1.h"
        (inst.cwd / "in.csv").write_text("0,0,0,0,0,0,0,0,0,0\n", encoding="utf-8")
        r = inst.run("tsgyro-rt", "replay", "--header", str(header), "--inputs", "in.csv", "--out", "r.csv")
    finally:
        (tmp_path / "csrc-away").rename(csrc)
    assert r.returncode == 2 and r.stdout == ""
    (line,) = r.stderr.splitlines()
    assert line.startswith("tsgyro-rt: error: the C sources of the core (csrc/) not found")
    assert str(csrc / "tsg_ctrl.c") in line  # where it looked
    assert "pip install -e" not in line
    assert not (inst.cwd / "r.csv").exists()
