"""tsgyro-rt: robust observer-based fixed-time SMC for a T-S fuzzy MEMS gyroscope.

Data flow: TOML design (:mod:`.design`) -> T-S model (:mod:`.model`) -> LMI
synthesis and verification (:mod:`.synth`) -> C header, JSON report and specialized
step (:mod:`.export`, :mod:`.codegen`, :mod:`.artifacts`) -> compiled C step
(:mod:`.controller`) -> SIL, verification (:mod:`.sil`, :mod:`.metrics`) -> timing
and target (:mod:`.bench`, :mod:`.target`), FMI 2.0 FMU (:mod:`.fmu`), campaigns
(:mod:`.campaign`) -> command line
(:mod:`.cli`).

The main entry points are importable from the package itself (loaded on first use,
so ``import tsgyro_rt`` stays cheap)::

    import tsgyro_rt as tsg

    result = tsg.synthesize(tsg.load_design("gains/paper_case1.toml"))
    tsg.write_artifacts(result, header="out/paper_case1.h", json="out/paper_case1.json")
    ctl = tsg.Controller(tsg.from_synthesis(result))
    run = tsg.run_sil(tsg.load_scenario("paper_case1"))

Layers. A module imports only from its own layer or the ones below it, and the
imports have no cycle (``tests/test_layers.py`` parses every import, including those
inside functions; imports under ``if TYPE_CHECKING:`` do not count):

- L0 foundations: errors, resources, _cache, _capture, _toml, _files
- L1 model and numerics: design, model, params, plant, fastmath, reference
- L2 synthesis and code generation: synth, export, codegen, artifacts
- L3 compiled core: _build, controller, replay
- L4 closed loop and verification: scenario, sil, metrics, plots, equivalence, vectors, fastpow_loop, interop_control, batch
- L5 timing, target, FMU export, PIL and campaigns: bench, target, cm4, cycle_check, fmu, pil, campaign_store, campaign_exec, campaign_report, campaign
- L6 front ends: cli, and this package's lazy re-exports
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

#: The layer of every module (see the module docstring); tests/test_layers.py enforces it.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("errors", "resources", "_cache", "_capture", "_toml", "_files"),
    ("design", "model", "params", "plant", "fastmath", "reference"),
    ("synth", "export", "codegen", "artifacts"),
    ("_build", "controller", "replay"),
    ("scenario", "sil", "metrics", "plots", "equivalence", "vectors", "fastpow_loop", "interop_control", "batch"),
    ("bench", "target", "cm4", "cycle_check", "fmu", "pil", "campaign_store", "campaign_exec", "campaign_report",
     "campaign"),
    ("cli", "__init__"),
)

#: Public name -> the module that defines it (imported on first access).
_EXPORTS = {
    "TsgError": "errors",
    "load_design": "design",
    "StepParams": "params",
    "from_synthesis": "params",
    "ReferenceController": "reference",
    "synthesize": "synth",
    "write_artifacts": "artifacts",
    "Controller": "controller",
    "load_scenario": "scenario",
    "run_sil": "sil",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    """Import a public entry point on first use (PEP 562)."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'tsgyro_rt' has no attribute {name!r}")
    import importlib

    mod = importlib.import_module(f".{module}", __name__)
    return getattr(mod, "run" if name == "run_sil" else name)


def __dir__() -> list[str]:
    """The public names, for tab completion."""
    return sorted(set(globals()) | set(_EXPORTS))
