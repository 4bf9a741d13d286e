"""Builds the cffi extension modules of the C core (see python/tsgyro_rt/_build.py) and ships
the C sources and the built-in designs as package data.

The top-level ``csrc/`` and ``gains/`` are the single source of truth in the repository.
At wheel build time ``build_py`` copies them into the package, as ``tsgyro_rt/_data/csrc``
and ``tsgyro_rt/_data/gains`` (every file, by glob), which is where
``tsgyro_rt.resources`` finds them in an installed wheel. An editable install uses the
source tree itself and copies nothing.
"""
from __future__ import annotations

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
#: Top-level folders shipped as package data, and the folder they go to in the package.
DATA = ("csrc", "gains")
DATA_DIR = Path("tsgyro_rt") / "_data"
#: Build outputs that may lie in a working tree's csrc/ (``make -C csrc``) and are not shipped.
SKIP_DIRS = {"build", "__pycache__"}
SKIP_SUFFIXES = {".o", ".a", ".so", ".su", ".ci", ".elf", ".map", ".lst", ".gcda", ".gcno", ".pyc"}


def data_files(root: Path = ROOT) -> list[Path]:
    """The files of csrc/ and gains/ that the wheel carries, relative to ``root``."""
    out = []
    for top in DATA:
        for p in sorted((root / top).rglob("*")):
            rel = p.relative_to(root)
            if (p.is_file() and not SKIP_DIRS.intersection(rel.parts) and p.suffix not in SKIP_SUFFIXES
                    and not p.name.startswith(".")):
                out.append(rel)
    return out


class BuildPyWithData(build_py):
    """``build_py`` that also copies csrc/ and gains/ into ``tsgyro_rt/_data/``."""

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):
            return  # an editable install reads the source tree
        for rel in data_files():
            dest = Path(self.build_lib) / DATA_DIR / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(ROOT / rel, dest)

    def get_outputs(self, include_bytecode: bool = True) -> list[str]:
        outputs = list(super().get_outputs(include_bytecode))
        if not getattr(self, "editable_mode", False):
            outputs += [str(Path(self.build_lib) / DATA_DIR / rel) for rel in data_files()]
        return outputs


setup(cmdclass={"build_py": BuildPyWithData},
      cffi_modules=[f"python/tsgyro_rt/_build.py:{f}"
                    for f in ("ffi_double", "ffi_float", "ffi_double_fastpow", "ffi_float_fastpow")])
