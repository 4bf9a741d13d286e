"""Where the package finds its C sources (``csrc/``) and built-in designs (``gains/``).

Two layouts are supported:

- a source tree (``pip install -e .``, or running from a clone): the top-level
  ``csrc/`` and ``gains/`` beside ``python/tsgyro_rt/``, the single source of truth;
- an installed wheel: copies of both in the package, ``tsgyro_rt/_data/csrc`` and
  ``tsgyro_rt/_data/gains``, written by ``setup.py``'s ``build_py`` at wheel build time.

The source tree wins when the package is imported from one. Every module of the
package asks here instead of deriving paths from its own location.
"""

from __future__ import annotations

from pathlib import Path

from .errors import BuildError, DesignError

__all__ = ["DATA_DIR", "csrc_dir", "gains_dir", "search_paths", "source_root"]

#: Package data folder of a wheel install (see setup.py).
DATA_DIR = Path(__file__).resolve().parent / "_data"

#: File whose presence marks a usable folder, per resource.
_MARKERS = {"csrc": "tsg_ctrl.c", "gains": "paper_case1.toml"}


def source_root() -> Path | None:
    """Root of the source tree the package is imported from, or None (an installed wheel).

    A source tree is recognized by ``pyproject.toml`` beside ``python/tsgyro_rt/``.
    """
    pkg = Path(__file__).resolve().parent
    root = pkg.parents[1]
    if pkg.parent.name == "python" and (root / "pyproject.toml").is_file():
        return root
    return None


def search_paths(kind: str) -> list[Path]:
    """The folders searched for a resource, in order.

    Parameters
    ----------
    kind : {"csrc", "gains"}

    Returns
    -------
    list of Path
        The source tree's folder (if the package is imported from one), then the
        package data folder.
    """
    if kind not in _MARKERS:
        raise ValueError(f"kind must be one of {tuple(_MARKERS)}, got {kind!r}")
    root = source_root()
    return ([root / kind] if root is not None else []) + [DATA_DIR / kind]


def _find(kind: str) -> Path | None:
    for folder in search_paths(kind):
        if (folder / _MARKERS[kind]).is_file():
            return folder
    return None


def _missing(kind: str, what: str) -> str:
    looked = " and ".join(str(p / _MARKERS[kind]) for p in search_paths(kind))
    return (f"{what} not found: looked for {looked}. This installation of tsgyro-rt is incomplete; "
            f"reinstall it from a wheel built by its setup.py (which carries csrc/ and gains/) "
            f"or from a complete source tree")


def csrc_dir() -> Path:
    """The folder of the C sources (``tsg_ctrl.c``, ``host/``, the Makefile, the linker script).

    Returns
    -------
    Path

    Raises
    ------
    BuildError
        If neither the source tree nor the package data holds them; the message
        names the places searched.
    """
    found = _find("csrc")
    if found is None:
        raise BuildError(_missing("csrc", "the C sources of the core (csrc/)"))
    return found


def gains_dir() -> Path:
    """The folder of the built-in designs (``paper_case1.toml`` ..., with their headers).

    Returns
    -------
    Path

    Raises
    ------
    DesignError
        If neither the source tree nor the package data holds them; the message
        names the places searched.
    """
    found = _find("gains")
    if found is None:
        raise DesignError(_missing("gains", "the built-in designs (gains/)"))
    return found
