"""Campaigns: Monte Carlo and grid runs of one scenario, on any executor, with Parquet results and a yield report.

A campaign file (docs/campaigns.md) names a scenario (a built-in or a scenario file),
the parameters that vary from run to run (``[vary]``: normal, uniform or choice;
``[grid]``: full factorial, each point crossed with ``runs`` samples) and a pass
criterion (``[spec]``). The campaign is a pure function of its file:

- run ``r`` of a campaign of seed ``S`` has the seed ``run_seed(S, r)``, the
  ``r + 1``-th output of a SplitMix64 stream started at ``S``, shifted right by one
  bit (63 bits, so that it is a TOML integer). That seed is the run's
  ``[sensor] seed``; the ``i``-th ``noise`` disturbance term gets the ``i + 2``-th
  output of a SplitMix64 stream started at the run's seed (shifted likewise); the
  first output of that stream seeds the run's own SplitMix64 draws of its ``[vary]``
  values (:func:`run_values`), key by key in file order;
- the controller is shared by every run (keys that would change it are refused).

Runs are split into chunks (one chunk is one task of the executor: the package's own
process pool, any ``concurrent.futures``-style executor, or a ``dask.distributed.Client``);
the driver, not the workers, writes every file: one Parquet file per finished chunk under
``DIR/runs/`` (temporary name, then renamed; the campaign's hash and the run range in its
metadata, its size and sha256 in the ledger ``chunks.jsonl``), ``manifest.json`` (the
inputs' hashes that ``resume`` checks), ``inputs/`` (copies of the design, header and
step files), and at the end ``summary.json``, ``report.txt``, the figures and
``worst/*.toml`` (scenario files that reproduce the runs with the largest
``true_position_max`` under ``tsgyro-rt sil``). Every input is read once and travels as
bytes to the workers (:mod:`tsgyro_rt.campaign_store`); the driver's signals, worker count
and checks are in :mod:`tsgyro_rt.campaign_exec`, the report in :mod:`tsgyro_rt.campaign_report`.

The per-run evaluation is behind one function, :func:`_evaluate`; the row columns are
mapped from its result by :func:`_row`.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import os
import queue
import re
import sys
import time
import unicodedata
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from ._toml import loads_toml, read_toml_text
from .design import TableReader, load_design_cached
from .errors import DesignError, TsgError
from .batch import CONTROLLER_KEYS, LANES, run_batch
from .resources import gains_dir
from .scenario import BUILTIN, UNCERTAIN, Scenario, scenario_from_data
from .campaign_exec import (GUARD_ADVICE, check_driver_memory, check_main_guard, check_main_importable, cpu_count,
                            sigint_blocked, stop_pool, stop_signals, worker_count, worker_signals)
from .campaign_store import (INPUTS, Pinned, changed_inputs, check_build, check_inputs, check_out_path, chunk_meta,
                             combined_sha256, copy_inputs, is_empty, manifest, out_lock, pin_bytes, pin_file,
                             private_copies, scan_chunks, write_chunk_file)
from .campaign_report import QUANTILES, WORST, Z95, report_text, summarize, wilson, worst_runs, write_figures

#: The pip command that installs what campaigns need beyond the package.
EXTRA_INSTALL = "pip install 'tsgyro-rt[campaign]'"
#: SplitMix64 increment (the golden ratio in 64 bits).
GAMMA = 0x9E3779B97F4A7C15
MASK64 = (1 << 64) - 1
#: Largest number of runs of a campaign (grid points times samples).
MAX_RUNS = 2 ** 31
#: Default chunk: about this many chunks per worker, at most :data:`MAX_CHUNK` runs each.
CHUNKS_PER_WORKER = 4
MAX_CHUNK = 256
#: Memory a worker holds per run of its chunk (measured: docs/campaigns.md), and the largest chunk, about
#: 1 GiB of a worker's memory.
RUN_BYTES = 160 * 1024
MAX_CHUNK_RUNS = 6144
#: The own pool's start-up waits this long at most for an answer of each process (each has run _warm),
#: with start-up tasks of this length; then the campaign starts, and a slow process's chunks wait for it.
WARM_TIMEOUT_S = 120.0
WARM_TASK_S = 0.02
#: Keys that would change the controller, shared by every run.
#: Keys every run shares by construction (the campaign sets duration itself).
SHARED_KEYS = ("name", "duration", "substeps", "trace_every")
#: Variable keys of the scenario format: number of elements (0: a number), or the value type.
_SHAPES: dict[str, int | str] = {
    "x0": 4, "xhat0": 4, "rate": "str",
    "reference.amplitude": 2, "reference.frequency": 2,
    **{f"plant_uncertainty.{k}": 0 for k in UNCERTAIN},
    "sensor.noise_rms": 2, "sensor.quantization": 0, "sensor.delay": "bool", "sensor.on_error": "str",
    "actuator.u_max": "nu", "plant.actuation": "str", "metrics.s_band": 0, "metrics.true_band": 0,
}
#: The distributions of [vary].
_DISTRIBUTIONS = ("normal", "uniform", "choice")
#: Variable keys of a ``[[disturbance]]`` term (``disturbance.I.KEY``).
_DIST_SHAPES: dict[str, int] = {"amplitude": 2, "frequency": 2, "phase": 2, "time": 0, "rms": 2, "bandwidth": 0}
#: Timing columns: measurements of the host, not part of a campaign's determinism.
TIMING_COLUMNS = ("step_ns_median", "step_ns_max", "deadline_misses")
#: Error bits of a step status (the fault path's), counted by ``status_errors``.
ERROR_STATUS = ("ERR_INPUT", "ERR_NUMERIC", "ERR_ARG")


# --------------------------------------------------------------------------------------
# Seeds and draws
# --------------------------------------------------------------------------------------

def splitmix64(state: int) -> int:
    """The SplitMix64 output for the state ``state`` (the state is advanced by GAMMA first).

    ``splitmix64(s + i * GAMMA)`` is the ``i + 1``-th output of the stream started at ``s``.
    """
    z = (state + GAMMA) & MASK64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
    return z ^ (z >> 31)


def _nth(seed: int, n: int) -> int:
    """The n-th output (1-based) of the SplitMix64 stream started at ``seed``, shifted to 63 bits."""
    return splitmix64((seed + (n - 1) * GAMMA) & MASK64) >> 1


def run_seed(campaign_seed: int, run: int) -> int:
    """Seed of run ``run``: the ``run + 1``-th SplitMix64 output from the campaign seed, >> 1."""
    return _nth(campaign_seed, run + 1)


def draw_seed(seed: int) -> int:
    """Seed of a run's own draws of its [vary] values: the first output from the run's seed, >> 1."""
    return _nth(seed, 1)


def noise_seed(seed: int, term: int) -> int:
    """Seed of the ``term``-th ``noise`` disturbance term of a run: output ``term + 2`` from its seed, >> 1."""
    return _nth(seed, term + 2)


class _Draws:
    """Uniform and normal draws from a SplitMix64 stream (documented, independent of numpy's generators)."""

    def __init__(self, seed: int) -> None:
        self._state = seed & MASK64

    def uniform(self) -> float:
        """The next draw in [0, 1): the top 53 bits of the next output times 2^-53."""
        out = splitmix64(self._state)
        self._state = (self._state + GAMMA) & MASK64
        return (out >> 11) * 2.0 ** -53

    def normal(self) -> float:
        """A standard normal draw (Box-Muller of two uniforms, the cosine branch)."""
        u1 = 1.0 - self.uniform()  # in (0, 1]
        u2 = self.uniform()
        return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


# --------------------------------------------------------------------------------------
# The campaign file
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Param:
    """A varied key: ``normal``/``uniform``/``choice`` (``[vary]``) or ``grid`` ([grid]).

    Attributes
    ----------
    key : str
        Dotted path into the scenario format.
    kind : str
    args : tuple
        [mean, sd], [low, high], or the values (choice and grid).
    size : int
        Elements of a vector key; 0 for a number, -1 for a string or boolean key.
    """

    key: str
    kind: str
    args: tuple[Any, ...]
    size: int

    @property
    def columns(self) -> list[str]:
        """Its row columns: the key, or ``key[i]`` per element of a vector key."""
        return [f"{self.key}[{i}]" for i in range(self.size)] if self.size > 0 else [self.key]

    def column_values(self, value: Any) -> list[Any]:
        """A value of the key as its column values."""
        return [float(x) for x in value] if self.size > 0 else [value]


@dataclass(frozen=True)
class Campaign:
    """A validated campaign file (:func:`parse_campaign`).

    Attributes
    ----------
    name : str
    source : str
        The campaign file, for messages.
    scenario : str
        The scenario as the file names it.
    base : Path
        Folder that the scenario's relative paths are resolved against.
    document : dict
        The scenario's TOML document.
    samples : int
        ``runs``: samples (per grid point with [grid]).
    seed : int
    duration : float
    chunk : int or None
        Runs per task (None: chosen from the runs and the workers).
    vary, grid : tuple of Param
    after : float
    spec : dict
        Column -> upper limit.
    force : bool
        Whether the design is a force design (two inputs, sigma instead of s).
    sha256 : str
        Of the campaign file, the scenario and its design, header and step files (what
        ``resume`` checks and every chunk file carries).
    inputs : tuple of Pinned
        Those files as read once (:mod:`tsgyro_rt.campaign_store`): what the runs use.
    build : dict
        The code that computes the rows (:func:`build_identity`), set by :func:`run_campaign`
        ({} before): recorded in the manifest and every chunk file.
    """

    name: str
    source: str
    scenario: str
    base: Path
    document: dict[str, Any]
    samples: int
    seed: int
    duration: float
    chunk: int | None
    vary: tuple[Param, ...]
    grid: tuple[Param, ...]
    after: float
    spec: dict[str, float]
    force: bool
    sha256: str = ""
    inputs: tuple[Pinned, ...] = field(default=(), repr=False)
    build: dict[str, str] = field(default_factory=dict, repr=False, compare=False)

    @property
    def points(self) -> int:
        """Grid points (1 without [grid])."""
        return math.prod(len(p.args) for p in self.grid)

    @property
    def runs(self) -> int:
        """All runs: grid points times samples."""
        return self.points * self.samples

    @property
    def nu(self) -> int:
        """Inputs of the controller."""
        return 2 if self.force else 4

    @property
    def param_columns(self) -> list[str]:
        """Columns of the varied keys, [grid] first."""
        return [c for p in (*self.grid, *self.vary) for c in p.columns]

    @property
    def metric_columns(self) -> list[str]:
        """Columns of the run's metrics (the timing ones included), in row order."""
        return metric_columns(self.force)


def metric_columns(force: bool) -> list[str]:
    """The metric columns of a row for a paper (``force`` false) or force design, in row order."""
    s, nu = ("sigma", 2) if force else ("s", 4)
    return ([f"{s}_settling[{i}]" for i in range(2 if force else 4)]
            + [f"true_error_max[{i}]" for i in range(4)] + ["true_position_max"]
            + [f"dob_error_rms[{i}]" for i in range(2)] + [f"control_rms[{i}]" for i in range(nu)]
            + ["status_errors", *TIMING_COLUMNS])


def _check_number(r: TableReader, where: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise r.fail(where, f"must be a finite number, got {v!r:.60}")
    return float(v)


def _shape(r: TableReader, where: str, key: str, doc: dict[str, Any], nu: int) -> int:
    """Elements of a variable key (0 a number, -1 a string or boolean), or DesignError naming it."""
    parts = key.split(".")
    if parts[0] in CONTROLLER_KEYS:
        raise r.fail(where, f"{parts[0]!r} would change the controller, which every run of a campaign shares; "
                            "run one campaign per controller")
    if parts[0] in SHARED_KEYS:
        raise r.fail(where, f"{parts[0]!r} is shared by every run (set the campaign's duration at its top level)")
    if key == "sensor.seed" or (parts[0] == "disturbance" and parts[-1] == "seed"):
        raise r.fail(where, "seeds are set by the campaign from each run's seed (see the campaign's seed)")
    if parts[0] == "disturbance":
        terms = doc.get("disturbance")
        if len(parts) != 3 or re.fullmatch("[0-9]+", parts[1]) is None or parts[2] not in _DIST_SHAPES:
            raise r.fail(where, f"a disturbance key is disturbance.I.KEY with KEY one of {', '.join(_DIST_SHAPES)}")
        i = int(parts[1])
        if not isinstance(terms, list) or i >= len(terms):
            raise r.fail(where, f"the scenario has no [[disturbance]] term {i} (terms are numbered from 0)")
        kind = terms[i].get("kind") if isinstance(terms[i], dict) else None
        allowed = {"sine": ("amplitude", "frequency", "phase"), "step": ("amplitude", "time"),
                   "noise": ("rms", "bandwidth")}.get(str(kind), ())
        if parts[2] not in allowed:
            raise r.fail(where, f"a {kind} term has no {parts[2]!r} (it has: {', '.join(allowed)})")
        return _DIST_SHAPES[parts[2]]
    if key not in _SHAPES:
        raise r.fail(where, f"not a variable scenario key (use one of: {', '.join(_SHAPES)}, disturbance.I.KEY)")
    s = _SHAPES[key]
    return nu if s == "nu" else (-1 if isinstance(s, str) else int(s))


def _check_value(r: TableReader, where: str, v: Any, size: int, key: str) -> Any:
    """A value of a key (choice or grid entry) of the right type and shape."""
    if size > 0:
        if not isinstance(v, list) or len(v) != size:
            raise r.fail(where, f"{key} takes a list of {size} numbers, got {v!r:.60}")
        return [_check_number(r, where, x) for x in v]
    if size == 0:
        return _check_number(r, where, v)
    want = bool if _SHAPES.get(key) == "bool" else str
    if not isinstance(v, want):
        raise r.fail(where, f"{key} takes {'true or false' if want is bool else 'a string'}, got {v!r:.60}")
    return v


def _param(r: TableReader, key: str, spec: Any, doc: dict[str, Any], nu: int) -> Param:
    """One [vary] entry."""
    where = f"[vary].{key!r}" if "." in key else f"[vary].{key}"
    size = _shape(r, where, key, doc, nu)
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in _DISTRIBUTIONS:
        raise r.fail(where, "must be one of { normal = [mean, sd] }, { uniform = [low, high] }, "
                            "{ choice = [value, ...] }")
    kind, args = next(iter(spec.items()))
    w = f"{where}.{kind}"
    if kind == "choice":
        if not isinstance(args, list) or not args:
            raise r.fail(w, "must be a non-empty list of values")
        return Param(key, kind, tuple(_check_value(r, f"{w}[{i}]", v, size, key) for i, v in enumerate(args)), size)
    if size < 0:
        raise r.fail(w, f"{key} is not a number; use choice")
    if not isinstance(args, list) or len(args) != 2:
        raise r.fail(w, f"must be a list of 2 numbers ({'[mean, sd]' if kind == 'normal' else '[low, high]'})")
    a, b = (_check_number(r, w, x) for x in args)
    if kind == "normal" and b < 0:
        raise r.fail(w, f"the standard deviation must be >= 0, got {b!r}")
    if kind == "uniform" and b < a:
        raise r.fail(w, f"low must be <= high, got [{a!r}, {b!r}]")
    return Param(key, kind, (a, b), size)


def _grid_param(r: TableReader, key: str, values: Any, doc: dict[str, Any], nu: int) -> Param:
    """One [grid] entry: a list of values."""
    where = f"[grid].{key!r}" if "." in key else f"[grid].{key}"
    size = _shape(r, where, key, doc, nu)
    if not isinstance(values, list) or not values:
        raise r.fail(where, "must be a non-empty list of values")
    return Param(key, "grid", tuple(_check_value(r, f"{where}[{i}]", v, size, key) for i, v in enumerate(values)),
                 size)


def _scenario_document(r: TableReader, name: str, base: Path) -> tuple[dict[str, Any], Path, str, bytes]:
    """The scenario's TOML document, its base folder, its source name and bytes."""
    if name in BUILTIN:
        return loads_toml(BUILTIN[name], f"<built-in {name}>"), gains_dir(), f"<built-in {name}>", BUILTIN[name].encode()
    p = Path(name)
    p = p if p.is_absolute() else base / p
    if not p.is_file():
        raise r.fail("scenario", f"neither a built-in scenario ({', '.join(BUILTIN)}) nor a file: {p}")
    raw, text = read_toml_text(p, "scenario file")
    return loads_toml(text, str(p)), p.resolve().parent, str(p), raw


def parse_campaign(text: str, source: str = "<memory>", base: Path | None = None,
                   runs: int | None = None, progress: Callable[[int, int], None] | None = None) -> Campaign:
    """Parse and validate a campaign file (docs/campaigns.md).

    Parameters
    ----------
    text : str
    source : str
        Name for messages.
    base : Path, optional
        Folder that a scenario file is resolved against (default: the current folder).
    runs : int, optional
        Overrides the file's ``runs``.
    progress : callable, optional
        ``progress(values_checked, values)`` while the listed values are checked (a long
        [grid] list: about 0.2 ms per distinct value).

    Returns
    -------
    Campaign

    Raises
    ------
    DesignError
        Naming the file and the key: a syntax error, an unknown or missing key, a design
        key in [vary] or [grid], a bad distribution, a [spec] on an unknown column, or a
        scenario that is not valid itself.
    """
    data = loads_toml(text, source)
    r = TableReader(source, data)
    r.check_keys("", data, ("name", "scenario", "runs", "seed", "duration", "chunk", "vary", "grid", "spec"))
    from .scenario import folder_name

    name = folder_name(r, data, None)
    doc, sbase, ssource, sraw = _scenario_document(r, r.string(data, "", "scenario", None),
                                                   Path.cwd() if base is None else base)
    pins = (pin_bytes("scenario", ssource if ssource.startswith("<") else str(Path(ssource).resolve()), sraw),
            *_pin_files(doc, sbase))
    local = _local_document(doc, pins)
    designs: dict[Path, Any] = {}
    base_sc = scenario_from_data(local, ssource, sbase, designs)  # the scenario itself must be valid
    force = load_design_cached(base_sc.design, designs).smc.actuation == "force"
    samples = r.integer(data, "", "runs", 1, minimum=1) if runs is None else runs
    if samples < 1:
        raise TsgError(f"--runs must be >= 1, got {samples}")
    seed = r.integer(data, "", "seed", 0)
    if seed >= 1 << 64:
        raise r.fail("seed", "must be below 2^64")
    duration = r.number(data, "", "duration", default=base_sc.duration, positive=True)
    chunk = r.integer(data, "", "chunk", 1, minimum=1) if "chunk" in data else None
    if chunk is not None and chunk > MAX_CHUNK_RUNS:
        raise r.fail("chunk", f"at most {MAX_CHUNK_RUNS} runs per chunk (a worker holds about "
                              f"{RUN_BYTES >> 10} KiB per run of its chunk: {MAX_CHUNK_RUNS} runs take about "
                              f"{(MAX_CHUNK_RUNS * RUN_BYTES) >> 20} MiB), got {chunk}")
    nu = 2 if force else 4
    vary_t = data.get("vary", {})
    grid_t = data.get("grid", {})
    for sect, t in (("vary", vary_t), ("grid", grid_t)):
        if not isinstance(t, dict):
            raise r.fail(f"[{sect}]", "must be a table")
    vary_t, grid_t = _flat(r, vary_t, "vary"), _flat(r, grid_t, "grid")
    vary = tuple(_param(r, k, v, doc, nu) for k, (_, v) in vary_t.items())
    grid = tuple(_grid_param(r, k, v, doc, nu) for k, (_, v) in grid_t.items())
    for p in grid:
        if p.key in vary_t:
            raise r.fail(f"[grid].{grid_t[p.key][0]}", f"is in [vary] too (as {vary_t[p.key][0]}); a key is either "
                                                       "drawn or on the grid")
    after, spec = _spec(r, data, duration, force)
    camp = Campaign(name=name, source=source, scenario=str(data["scenario"]), base=sbase, document=doc,
                    samples=samples, seed=seed, duration=duration, chunk=chunk, vary=vary, grid=grid, after=after,
                    spec=spec, force=force, inputs=pins)
    if camp.runs > MAX_RUNS:
        raise r.fail("runs", f"{camp.points} grid points x {samples} samples = {camp.runs} runs, more than "
                             f"{MAX_RUNS}")
    _check_listed_values(r, camp, local, designs, progress)
    _check_ranges(r, camp, local, designs)
    return camp


def _pin_files(doc: dict[str, Any], base: Path) -> list[Pinned]:
    """The scenario's design, header and step files, each read once (a missing one is left to the
    scenario's checks, which name it)."""
    pins = []
    for key in ("design", "header", "step"):
        if isinstance(doc.get(key), str):
            f = Path(doc[key])
            f = f if f.is_absolute() else base / f
            if f.is_file():
                pins.append(pin_file(key, f))
    return pins


def _local_document(doc: dict[str, Any], pins: Sequence[Pinned]) -> dict[str, Any]:
    """A scenario document with its design, header and step files replaced by this machine's private
    copies of the pinned bytes (:func:`tsgyro_rt.campaign_store.private_copies`)."""
    return {**doc, **{k: str(v) for k, v in private_copies(tuple(pins)).items()}}


def localized(camp: Campaign) -> Campaign:
    """The campaign with its document on this machine's private copies of its inputs: what a worker (and
    the driver) runs, so that no run reads the user's files, which may change or vanish meanwhile."""
    return dataclasses.replace(camp, document=_local_document(camp.document, camp.inputs))


def _flat(r: TableReader, t: dict[str, Any], sect: str) -> dict[str, tuple[str, Any]]:
    """[vary] or [grid] as canonical key -> (its spelling, its value).

    TOML's nested tables of unquoted dotted keys (``sensor.noise_rms = ...``) are joined back
    into dotted keys (``"sensor.noise_rms"``; a [vary] entry is a table of one
    distribution), and a disturbance term's index is written without leading zeros.
    Two spellings of one key (quoted and dotted, ``disturbance.01`` and ``disturbance.1``)
    are an error naming both; so is an index in other digits than ASCII 0-9.
    """
    out: dict[str, tuple[str, Any]] = {}

    def walk(table: dict[str, Any], prefix: list[str]) -> None:
        for k, v in table.items():
            parts = [*prefix, k]
            key = ".".join(parts)
            leaf = key in _SHAPES or re.fullmatch(r"disturbance\.[^.]+\.[^.]+", key) is not None
            if isinstance(v, dict) and not leaf and not (sect == "vary" and len(v) == 1
                                                         and next(iter(v)) in _DISTRIBUTIONS):
                walk(v, parts)
                continue
            spelling = ".".join(repr(x) if "." in x or not x.isidentifier() else x for x in parts)
            canon = _canonical(r, f"[{sect}].{spelling}", key)
            if canon in out:
                raise r.fail(f"[{sect}]", f"{out[canon][0]} and {spelling} name one key ({canon}); keep one")
            out[canon] = (spelling, v)

    walk(t, [])
    return out


def _canonical(r: TableReader, where: str, key: str) -> str:
    """A varied key in its one spelling: a disturbance term's index in ASCII digits, without leading zeros."""
    parts = key.split(".")
    if parts[0] == "disturbance" and len(parts) == 3:
        i = parts[1]
        if re.fullmatch("[0-9]+", i):
            parts[1] = str(int(i))
        elif any(unicodedata.category(c).startswith("N") for c in i):
            raise r.fail(where, f"the term index {i!r} has digits other than ASCII 0-9; write it as 0, 1, 2, ...")
    return ".".join(parts)


def _spec(r: TableReader, data: dict[str, Any], duration: float, force: bool) -> tuple[float, dict[str, float]]:
    """``[spec]``: ``after`` and an upper limit per listed metric column."""
    t = data.get("spec", {})
    if not isinstance(t, dict):
        raise r.fail("[spec]", "must be a table")
    allowed = metric_columns(force)
    after = r.number(t, "spec", "after", default=0.0, nonneg=True) if "after" in t else 0.0
    if after >= duration:
        raise r.fail("[spec].after", f"must be below the duration ({duration:g}), got {after:g}")
    spec: dict[str, float] = {}
    for k, v in t.items():
        if k == "after":
            continue
        if k not in allowed:
            raise r.fail(f"[spec].{k!r}", f"not a metric column (use one of: after, {', '.join(allowed)})")
        spec[k] = _check_number(r, f"[spec].{k!r}", v)
    return after, spec


def load_campaign(path: str | Path, runs: int | None = None,
                  progress: Callable[[int, int], None] | None = None) -> Campaign:
    """Read and validate a campaign file; the scenario file is resolved relative to it.

    Parameters
    ----------
    path : str or Path
    runs : int, optional
        Overrides the file's ``runs``.
    progress : callable, optional
        See :func:`parse_campaign`.

    Returns
    -------
    Campaign
        With ``sha256`` of the campaign file, the scenario (file or built-in text) and the
        scenario's design, header and step files, and those files' bytes (``inputs``),
        each file read once.

    Raises
    ------
    DesignError
        See :func:`parse_campaign`.
    """
    p = Path(path)
    raw, text = read_toml_text(p, "campaign file")
    camp = parse_campaign(text, str(p), p.resolve().parent, runs, progress)
    pins = (pin_bytes("campaign", str(p.resolve()), raw), *camp.inputs)  # each file read once, here
    return dataclasses.replace(camp, inputs=pins, sha256=combined_sha256(pins))


# --------------------------------------------------------------------------------------
# One run: its values, its scenario
# --------------------------------------------------------------------------------------

def run_values(camp: Campaign, run: int) -> tuple[int, dict[str, Any]]:
    """The seed of a run and the value of each varied key (grid point, then draws).

    Run ``r`` is sample ``r % runs`` of grid point ``r // runs`` (points in the order of
    ``itertools.product`` over the [grid] lists, the first key slowest). The draws come
    from a SplitMix64 stream seeded with :func:`draw_seed` of the run's seed, key by key
    in the order of [vary]: ``normal`` takes two uniforms per element (Box-Muller),
    ``uniform`` one (``low + (high - low) u``), ``choice`` one (index ``floor(u n)``).

    Returns
    -------
    seed : int
    values : dict
        Key -> value (a float, a list of floats, or the chosen value).
    """
    if not 0 <= run < camp.runs:
        raise TsgError(f"run {run} is not a run of campaign {camp.name} (0 to {camp.runs - 1})")
    seed = run_seed(camp.seed, run)
    values: dict[str, Any] = {}
    point = run // camp.samples
    lens = [len(p.args) for p in camp.grid]
    idx = []
    for n in reversed(lens):
        idx.append(point % n)
        point //= n
    for p, i in zip(camp.grid, reversed(idx)):
        values[p.key] = p.args[i]
    d = _Draws(draw_seed(seed))
    for p in camp.vary:
        k = max(p.size, 1)
        if p.kind == "choice":
            values[p.key] = p.args[min(int(d.uniform() * len(p.args)), len(p.args) - 1)]
            continue
        a, b = p.args
        xs = [a + b * d.normal() if p.kind == "normal" else a + (b - a) * d.uniform() for _ in range(k)]
        values[p.key] = xs if p.size > 0 else xs[0]
    return seed, values


def run_document(camp: Campaign, run: int) -> tuple[int, dict[str, Any], dict[str, Any]]:
    """The scenario document of a run: the base one with the run's values, seeds and duration.

    ``x0`` varied sets ``xhat0`` too, unless ``xhat0`` is varied itself. Relative paths
    of the document stay relative (to ``camp.base``).

    Returns
    -------
    seed : int
    values : dict
        See :func:`run_values`.
    document : dict
    """
    seed, values = run_values(camp, run)
    doc = _with_values(camp.document, values)
    doc.setdefault("sensor", {})["seed"] = seed
    for i, term in enumerate(t for t in doc.get("disturbance", []) if t.get("kind") == "noise"):
        term["seed"] = noise_seed(seed, i)
    doc["duration"] = camp.duration
    doc["name"] = f"{camp.name}_run{run}"
    return seed, values, doc


def _with_values(document: dict[str, Any], values: dict[str, Any]) -> dict[str, Any]:
    """A copy of a scenario document with the varied keys set (``x0`` sets ``xhat0`` too,
    unless ``xhat0`` is among the values).

    The copy is of the tables and of the disturbance terms, the only objects a run's keys
    and seeds are set in; the values inside them are shared with ``document`` (the
    scenario reader does not modify its document): a deep copy per run took more time than
    validating the run's scenario.
    """
    doc = {k: (dict(v) if isinstance(v, dict)
               else [dict(t) if isinstance(t, dict) else t for t in v] if k == "disturbance" and isinstance(v, list)
               else v) for k, v in document.items()}
    for key, v in values.items():
        parts = key.split(".")
        if parts[0] == "disturbance":
            doc["disturbance"][int(parts[1])][parts[2]] = copy.deepcopy(v)
        elif len(parts) == 2:
            sect = doc.setdefault(parts[0], {})
            sect[parts[1]] = copy.deepcopy(v)
        else:
            doc[key] = copy.deepcopy(v)
    if "x0" in values and "xhat0" not in values:
        doc["xhat0"] = list(values["x0"])
    return doc


def _check_listed_values(r: TableReader, camp: Campaign, local: dict[str, Any], designs: dict[Path, Any],
                         progress: Callable[[int, int], None] | None = None) -> None:
    """Each listed value ([grid] lists, ``choice``) must make a valid scenario on its own that the loop
    accepts (:func:`tsgyro_rt.sil.check_scenario`): one that never can is an error of the file (exit 2
    naming it), not a column of error rows. ``local``: the document on the private copies; ``designs``:
    the loaded designs (read once). Equal values are checked once; ``progress(done, total)`` every
    256 values."""
    from .sil import check_scenario

    listed = [(sect, p) for sect, params in (("grid", camp.grid), ("vary", camp.vary)) for p in params
              if p.kind in ("grid", "choice")]
    total, done = sum(len(p.args) for _, p in listed), 0
    local = _checkable(local, camp.nu)
    for sect, p in listed:
        where = f"[{sect}].{p.key!r}" if "." in p.key else f"[{sect}].{p.key}"
        seen: set[str] = set()
        for i, v in enumerate(p.args):
            done += 1
            if progress is not None and (done % 256 == 0 or done == total):
                progress(done, total)
            if repr(v) in seen:
                continue
            seen.add(repr(v))
            try:
                check_scenario(scenario_from_data(_with_values(local, {p.key: v}), camp.source, camp.base,
                                                  designs), camp.nu)
            except TsgError as exc:
                at = f"{where}{'.choice' if p.kind == 'choice' else ''}[{i}]"
                raise r.fail(at, f"{v!r:.60} makes no valid scenario: {exc}") from None


def _checkable(local: dict[str, Any], nu: int) -> dict[str, Any]:
    """The document of the value checks: ``actuator.u_max`` set to its default without reading the design."""
    if not isinstance(local.get("actuator", {}).get("u_max", None), list):
        local = {**local, "actuator": {**local.get("actuator", {}), "u_max": [0.0] * nu}}
    return local


def _check_ranges(r: TableReader, camp: Campaign, local: dict[str, Any], designs: dict[Path, Any]) -> None:
    """A ``uniform`` or ``normal`` range wholly outside its key's domain is an error of the file (exit 2
    naming the key): every sample would be an invalid run. The points checked are the range's ends
    (``[low, high]``; ``mean -/+ 6 sd`` and the mean for ``normal``), each element of a vector key set to
    it; the key's other values are left to the runs (an invalid one is an error row)."""
    from .sil import check_scenario

    local = _checkable(local, camp.nu)
    for p in camp.vary:
        if p.kind not in ("uniform", "normal"):
            continue
        a, b = p.args
        points = (a, b) if p.kind == "uniform" else (a - 6 * b, a, a + 6 * b)
        causes = []
        for x in dict.fromkeys(points):
            v = [x] * p.size if p.size > 0 else x
            try:
                check_scenario(scenario_from_data(_with_values(local, {p.key: v}), camp.source, camp.base,
                                                  designs), camp.nu)
                break
            except TsgError as exc:
                causes.append(f"{x!r}: {exc}")
        else:
            where = f"[vary].{p.key!r}" if "." in p.key else f"[vary].{p.key}"
            raise r.fail(f"{where}.{p.kind}", f"{list(p.args)!r} lies wholly outside the values {p.key} takes: "
                                              f"every run would be an invalid sample (at {causes[0]})")


def run_scenario(camp: Campaign, run: int) -> Scenario:
    """The scenario of one run (DesignError for an invalid sample, naming the key), on the private
    copies of the campaign's inputs (:func:`localized`)."""
    _, _, doc = run_document(localized(camp), run)
    return scenario_from_data(doc, f"{camp.source}: run {run}", camp.base)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def toml_text(doc: dict[str, Any]) -> str:
    """A scenario document as TOML text (top-level keys, then tables, then arrays of tables)."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in doc.items() if not isinstance(v, (dict, list))
             or (isinstance(v, list) and not (v and all(isinstance(x, dict) for x in v)))]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {_toml_value(x)}" for kk, x in v.items()]
    for k, v in doc.items():
        if isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for t in v:
                lines += ["", f"[[{k}]]"] + [f"{kk} = {_toml_value(x)}" for kk, x in t.items()]
    return "\n".join(lines) + "\n"


def run_scenario_text(camp: Campaign, run: int, paths: dict[str, str] | None = None) -> str:
    """A scenario file that reproduces run ``run`` with ``tsgyro-rt sil``.

    ``paths``: the design, header and step paths to write (e.g. relative to the file:
    ``../inputs/NAME``, the copies in a campaign's folder); default: the absolute paths of
    the files the campaign read.
    """
    seed, values, doc = run_document(camp, run)
    read = {p.role: p.path for p in camp.inputs}
    for key in ("design", "header", "step"):
        if key in doc:
            p = Path(doc[key])
            doc[key] = (paths or {}).get(key) or Path(read.get(key) or (p if p.is_absolute() else camp.base / p)
                                                      ).resolve().as_posix()
    head = (f"# campaign {camp.name} ({camp.source}), run {run} of {camp.runs}, seed {seed}\n"
            f"# reproduce: tsgyro-rt sil THIS_FILE.toml\n"
            + "".join(f"# {k} = {_toml_value(v)}\n" for k, v in values.items()))
    return head + toml_text(doc)


# --------------------------------------------------------------------------------------
# Evaluation and rows
# --------------------------------------------------------------------------------------

def _evaluate(scenarios: Sequence[Scenario], duration: float, after: float,
              designs: dict[Path, Any] | None = None) -> list[dict[str, Any]]:
    """The metrics of each scenario: :func:`tsgyro_rt.batch.run_batch`, the batched C loop (one
    call advances the chunk's closed loops; step times sampled every ``TIMING_EVERY``-th step).

    One dict per scenario, in order: ``SilRun.online`` of the run, plus
    ``true_error_after_max`` (max over steps k with k h >= after of |X_r - X| per
    component, NaN if any NaN there) and ``error`` (None); only the metrics of the columns
    (``lean``). ``designs``: the chunk's cache of loaded designs.
    """
    return run_batch(scenarios, duration, after, designs=designs, lean=True)


def _nan_max(xs: Sequence[float]) -> float:
    return math.nan if any(math.isnan(x) for x in xs) else max(xs)


def _passes(camp: Campaign, row: dict[str, Any]) -> bool:
    """Whether every criterion of [spec] holds (a missing or NaN value fails)."""
    if row["error"] is not None:
        return False
    for col, limit in camp.spec.items():
        v = row[col]
        if v is None or (isinstance(v, float) and math.isnan(v)) or not v <= limit:
            return False
    return True


def _row(camp: Campaign, run: int, seed: int, values: dict[str, Any], res: dict[str, Any] | None,
         error: str | None) -> dict[str, Any]:
    """The row of a run from its values and the result of :func:`_evaluate` (None with an error)."""
    row: dict[str, Any] = {"run": run, "seed": seed}
    for p in (*camp.grid, *camp.vary):
        row.update(zip(p.columns, p.column_values(values[p.key])))
    for c in camp.metric_columns:
        row[c] = None
    err = error if error is not None else (res or {}).get("error")
    if res is not None and err is None:
        s_key = "sigma" if camp.force else "s"
        for i, v in enumerate(res[s_key]["settling_time"]):
            row[f"{s_key}_settling[{i}]"] = None if v is None else float(v)
        tmax = [float(x) for x in res["true_error_after_max"]]
        for i in range(4):
            row[f"true_error_max[{i}]"] = tmax[i]
        row["true_position_max"] = _nan_max(tmax[:2])
        for i in range(2):
            row[f"dob_error_rms[{i}]"] = float(res["dob_error_rms"][i])
        for i in range(camp.nu):
            row[f"control_rms[{i}]"] = float(res["control"]["rms"][i])
        row["status_errors"] = int(sum(res["status_counts"].get(k, 0) for k in ERROR_STATUS))
        row["step_ns_median"] = float(res["step_ns"]["median"])
        row["step_ns_max"] = float(res["step_ns"]["max"])
        row["deadline_misses"] = int(res["deadline_misses"])
    row["error"] = err
    row["pass"] = _passes(camp, row)
    return row


def chunk_runs(camp: Campaign, chunk: int, index: int) -> range:
    """The runs of chunk ``index`` for ``chunk`` runs per chunk."""
    return range(index * chunk, min(camp.runs, (index + 1) * chunk))


def run_chunk(camp: Campaign, chunk: int, index: int) -> list[dict[str, Any]]:
    """The rows of one chunk (the task a worker runs; it writes nothing but the private copies of the
    campaign's inputs, which it runs on).

    An invalid sample (the run's scenario does not validate, or the loop refuses it) is a
    row with ``error`` set and ``pass`` false.
    """
    camp = localized(camp)  # the pinned bytes, never the user's files
    runs = chunk_runs(camp, chunk, index)
    prepared: list[tuple[int, int, dict[str, Any], Scenario | None, str | None]] = []
    designs: dict[Path, Any] = {}  # the runs share a design: loaded once
    for r in runs:
        seed, values, doc = run_document(camp, r)
        try:
            prepared.append((r, seed, values, scenario_from_data(doc, f"run {r}", camp.base, designs), None))
        except TsgError as exc:
            prepared.append((r, seed, values, None, str(exc)))
    ok = [p for p in prepared if p[3] is not None]
    scs = [p[3] for p in ok if p[3] is not None]
    try:
        results: list[dict[str, Any] | None] = list(_evaluate(scs, camp.duration, camp.after, designs))
        errors: list[str | None] = [None] * len(ok)
    except TsgError:  # one run the loop refuses: evaluate them one by one to find it
        results, errors = [], []
        for sc in scs:
            try:
                results.append(_evaluate([sc], camp.duration, camp.after, designs)[0])
                errors.append(None)
            except TsgError as exc:
                results.append(None)
                errors.append(str(exc))
    by_run = {p[0]: (res, e) for p, res, e in zip(ok, results, errors)}
    rows = []
    for r, seed, values, _, err in prepared:
        res, e = by_run.get(r, (None, err))
        rows.append(_row(camp, r, seed, values, res, e if e is not None else err))
    return rows


# --------------------------------------------------------------------------------------
# Parquet
# --------------------------------------------------------------------------------------

def _require_pyarrow() -> Any:
    try:
        import pyarrow  # noqa: F401
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        raise TsgError(f"campaigns need the 'campaign' extra (pyarrow, dask[distributed]): {EXTRA_INSTALL}") from None
    import pyarrow as pa

    pa.array([0.0])  # the first conversion of Python values imports pandas where it is installed (0.25 s): now
    return pa


def schema(camp: Campaign) -> Any:
    """The explicit Arrow schema of the rows (so that a chunk whose column is all null still merges)."""
    pa = _require_pyarrow()
    fields = [pa.field("run", pa.int64(), nullable=False), pa.field("seed", pa.int64(), nullable=False)]
    for p in (*camp.grid, *camp.vary):
        if p.size >= 0:
            t = pa.float64()
        else:
            t = pa.bool_() if _SHAPES.get(p.key) == "bool" else pa.string()
        fields += [pa.field(c, t) for c in p.columns]
    for c in camp.metric_columns:
        fields.append(pa.field(c, pa.int64() if c in ("status_errors", "deadline_misses") else pa.float64()))
    fields += [pa.field("pass", pa.bool_(), nullable=False), pa.field("error", pa.string())]
    return pa.schema(fields)


def build_identity() -> dict[str, str]:
    """The code that computes a campaign's rows: the package version and a hash (20 hex digits) of the
    core's C sources (those the run-time build compiles) and of the package's modules.

    Returns
    -------
    dict
        ``{"version": ..., "build": ...}``: what the manifest and the chunk files record, and what
        ``--resume`` requires to be the same.
    """
    from . import __version__
    from ._build import CORE_HEADERS, CORE_SOURCES
    from .resources import csrc_dir

    h = hashlib.sha256()
    csrc = csrc_dir()
    files = [(f"csrc/{n}", csrc / n) for n in CORE_SOURCES + CORE_HEADERS]
    files += [(f"tsgyro_rt/{p.name}", p) for p in sorted(Path(__file__).resolve().parent.glob("*.py"))]
    for name, path in files:
        h.update(name.encode() + b"\0")
        h.update(hashlib.sha256(path.read_bytes()).digest())
    return {"version": __version__, "build": h.hexdigest()[:20]}


def _build_of(camp: Campaign) -> dict[str, str]:
    return camp.build or build_identity()


def chunk_path(out: Path, index: int) -> Path:
    """The Parquet file of chunk ``index``."""
    return out / "runs" / f"chunk-{index:06d}.parquet"


def _write_chunk(out: Path, camp: Campaign, chunk: int, index: int, rows: list[dict[str, Any]], sch: Any) -> None:
    """Write a chunk's rows with the campaign's hash and the chunk's run range in its metadata, to a
    temporary file renamed into place, then its line of the ledger (:mod:`tsgyro_rt.campaign_store`)."""
    import pyarrow as pa

    rr = chunk_runs(camp, chunk, index)
    write_chunk_file(out, index, pa.Table.from_pylist(rows, schema=sch),
                     chunk_meta(camp.sha256, camp.runs, chunk, index, rr.start, rr.stop - 1, _build_of(camp)))


def read_rows(out: Path, camp: Campaign, chunk: int | None = None) -> dict[str, np.ndarray]:
    """The rows of every verified chunk under ``out/runs``, sorted by run, column -> numpy array.

    Null floats read as NaN; null strings as None. ``chunk``: the chunk size (default: the
    manifest's). A file of ``runs/`` that is not a chunk of this campaign is an error naming
    it (:func:`tsgyro_rt.campaign_store.scan_chunks`), and so are rows that are not exactly
    their chunk's runs: a run is never counted twice.
    """
    import pyarrow.compute as pc
    import pyarrow.dataset as ds

    sch = schema(camp)
    size = chunk if chunk is not None else int(check_manifest(out, camp)["chunk"])
    good, _ = scan_chunks(out, camp.sha256, camp.runs, size, move_damaged=False, build=_build_of(camp))
    files = [str(good[i]) for i in sorted(good)]
    table = ds.dataset(files, format="parquet", schema=sch).to_table() if files else sch.empty_table()
    table = table.sort_by("run")
    runs = table.column("run").to_numpy()
    want = np.concatenate([np.arange(i * size, min(camp.runs, (i + 1) * size)) for i in sorted(good)]) \
        if good else np.zeros(0, dtype=np.int64)
    if runs.shape != want.shape or not np.array_equal(runs, want):
        raise TsgError(f"{out / 'runs'}: the chunk files hold {len(runs)} rows, not the runs of their chunks "
                       f"({len(want)}); a chunk file was replaced: remove it and run --resume")
    cols: dict[str, np.ndarray] = {}
    for f in sch:
        col = table.column(f.name)
        if f.type.equals(_require_pyarrow().float64()):
            col = pc.fill_null(col, math.nan)
        cols[f.name] = col.to_numpy(zero_copy_only=False)
    return cols


# --------------------------------------------------------------------------------------
# The driver
# --------------------------------------------------------------------------------------

@dataclass
class CampaignResult:
    """What :func:`run_campaign` leaves.

    Attributes
    ----------
    summary : dict
        The content of summary.json.
    dataset : Path
        ``out/runs``: the Parquet files (one dataset for pyarrow.dataset and pandas).
    out : Path
    files : list of Path
        Report files written (summary, report, figures, worst scenarios).
    """

    summary: dict[str, Any]
    dataset: Path
    out: Path
    files: list[Path] = field(default_factory=list)


ProgressFn = Callable[[int, int, float], None]


def progress_printer(stream: Any = None, min_seconds: float = 1.0) -> ProgressFn:
    """A progress line ``runs done/total, runs/s, eta`` on stderr (in place on a terminal, every 10 s in a log)."""
    out = stream if stream is not None else sys.stderr
    tty = bool(getattr(out, "isatty", lambda: False)())
    last = [-math.inf]

    def cb(done: int, total: int, elapsed: float) -> None:
        now = time.perf_counter()
        if elapsed < min_seconds or (not tty and done < total and now - last[0] < 10.0):
            return
        last[0] = now
        rate = done / elapsed if elapsed > 0 else 0.0
        eta = (total - done) / rate if rate > 0 else math.inf
        end = "\n" if done >= total or not tty else "\r"
        out.write(f"  campaign: {done}/{total} runs ({100.0 * done / max(total, 1):5.1f} %), {rate:,.1f} runs/s, "
                  f"eta {eta:,.0f} s{end}")
        out.flush()

    return cb


def check_printer(stream: Any = None, min_seconds: float = 1.0) -> Callable[[int, int], None]:
    """A progress line ``checking the listed values: done/total`` on stderr for :func:`load_campaign`, once the
    check has taken ``min_seconds`` (then at most once a second, and at the end)."""
    out = stream if stream is not None else sys.stderr
    start, last = time.perf_counter(), [-math.inf]

    def cb(done: int, total: int) -> None:
        now = time.perf_counter()
        if now - start < min_seconds or (done < total and now - last[0] < 1.0):
            return
        last[0] = now
        out.write(f"  campaign: checking the listed values: {done}/{total}\n")
        out.flush()

    return cb


def _is_dask(executor: Any) -> bool:
    return type(executor).__module__.split(".")[0] == "distributed"


def _workers_of(executor: Any) -> int:
    if _is_dask(executor):
        return max(1, sum(executor.nthreads().values()))
    return int(getattr(executor, "_max_workers", 1) or 1)


def _warm(camp: Campaign | None = None) -> None:
    """Start-up of a worker process (the own pool's initializer; ``Client.run`` on Dask): the imports a
    chunk needs and, with ``camp``, its controller, compiled or taken from the build cache and loaded
    (from the private copies of the campaign's inputs).

    A worker's first chunk then costs what the others cost: loading the campaign's core is
    start-up, as the process's own is, not the campaign's wall time. A failure here is left
    to the chunks, which report it.
    """
    from . import batch

    if camp is not None:
        try:
            local = localized(camp)
            batch.build_controller(scenario_from_data(local.document, camp.scenario, camp.base))
        except Exception:  # noqa: BLE001 - an initializer that raises breaks the pool: the chunk reports it
            pass


def _init_worker(camp: Campaign | None = None) -> None:
    """The own pool's initializer: the worker's signals (:func:`tsgyro_rt.campaign_exec.worker_signals`), then
    :func:`_warm`."""
    worker_signals()
    _warm(camp)


def _own_pool(workers: int, camp: Campaign | None = None) -> Any:
    """The package's own process pool, its processes started and warm (:func:`_warm`, with the
    campaign's controller loaded) when it returns: their start-up is not the campaign's wall
    time, as a Dask cluster's is not (a pool spawns a process per submit while none is idle).
    The processes start with SIGINT blocked and then ignore it (a Ctrl-C is the driver's).

    A pool that breaks while starting after some of its processes answered is returned as it
    is (the campaign's fault handling rebuilds it); one whose processes all die before any
    answers cannot run a chunk: TsgError (with the advice on the ``__main__`` guard, the
    usual cause when a script starts the campaign).
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("forkserver" if "forkserver" in methods else None)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker, initargs=(camp,))
    seen: set[int] = set()
    try:  # until every process has answered (has run its initializer): the first one up takes every task
        deadline = time.monotonic() + WARM_TIMEOUT_S
        while len(seen) < workers and time.monotonic() < deadline:
            with sigint_blocked():
                futs = [pool.submit(_pid_after, WARM_TASK_S) for _ in range(workers)]
            seen.update(f.result(timeout=max(0.0, deadline - time.monotonic())) for f in futs)
    except TimeoutError:  # slow: the chunks wait
        pass
    except BrokenProcessPool as exc:  # broken: rebuilt by the fault handling, unless no process ever answered
        if not seen:
            stop_pool(pool, wait=False)
            main = getattr(sys.modules.get("__main__"), "__file__", None)
            hint = f"; if {main} starts the campaign, {GUARD_ADVICE}" if main else ""
            raise TsgError(f"the campaign's worker processes died as they started ({exc}){hint}") from None
    except BaseException:  # Ctrl-C or SIGTERM while the pool starts: no process is left behind
        stop_pool(pool, wait=False)
        raise
    return pool


def _pid_after(seconds: float) -> int:
    """The process id, after a pause (a task of the own pool's start-up: the processes that are up take
    turns, so that each one answers once it is warm)."""
    time.sleep(seconds)
    return os.getpid()


def _warm_dask(client: Any, camp: Campaign) -> None:
    """:func:`_warm` on every worker of a Dask client (``Client.run``), before the clock starts, as the
    own pool's processes are warm when they start. A failure is left to the chunks."""
    try:
        client.run(_warm, camp)
    except Exception:  # a worker that cannot run it: its chunks report what fails
        pass


def default_chunk(runs: int, workers: int) -> int:
    """Runs per chunk: about CHUNKS_PER_WORKER chunks per worker, 1 to MAX_CHUNK runs, and above
    :data:`~tsgyro_rt.batch.LANES` a multiple of it (the C loop integrates the plant in blocks of
    LANES instances: 12 runs would integrate 16)."""
    c = max(1, min(MAX_CHUNK, -(-runs // (CHUNKS_PER_WORKER * max(1, workers)))))
    return min(MAX_CHUNK, -(-c // LANES) * LANES) if c > LANES else c


def _check_out(out: Path, camp: Campaign, resume: bool) -> int | None:
    """Check the output folder (its lock held); on resume the chunk size of the manifest (None otherwise)."""
    from ._files import check_output_dir

    check_output_dir(out)
    if not resume:
        if not is_empty(out):
            raise TsgError(f"{out}: exists; give another --out, or --resume to finish the campaign written there")
        return None
    return int(check_manifest(out, camp)["chunk"])


def check_manifest(out: Path, camp: Campaign) -> dict[str, Any]:
    """Check that ``out`` holds this campaign (same inputs and runs), for ``--resume`` and ``--only``.

    Parameters
    ----------
    out : Path
        A campaign's output folder.
    camp : Campaign

    Returns
    -------
    dict
        The manifest.

    Raises
    ------
    TsgError
        No readable manifest, or one of another campaign: an input whose sha256 differs
        from the manifest's (the campaign file, its scenario, design, header or step: the
        file is named), another ``--runs`` (which maps run indices to other grid points), or
        another tsgyro-rt version or core build (:func:`build_identity`; both are named).
    """
    mpath = out / "manifest.json"
    try:
        man = json.loads(mpath.read_text(encoding="utf-8"))
        if not isinstance(man, dict) or not isinstance(man.get("chunk"), int) or man["chunk"] < 1:
            raise ValueError(mpath)
    except (OSError, ValueError):
        raise TsgError(f"{mpath}: no readable manifest; --resume continues a campaign started in {out}") from None
    if isinstance(man.get("inputs"), list):
        check_inputs(mpath, man, camp.inputs, out)
    if man.get("sha256") != camp.sha256:
        raise TsgError(f"{mpath}: the campaign file, its scenario, design or header changed since the campaign "
                       f"in {out} started (sha256 differs); start it anew in another --out")
    if man.get("runs") != camp.runs:
        raise TsgError(f"{mpath}: the campaign in {out} has {man.get('runs')} runs, this one {camp.runs} "
                       "(--runs differs); give the same --runs")
    check_build(mpath, man, _build_of(camp), out)
    return man


def run_campaign(path: str | Path | Campaign, out: str | Path, executor: Any = None, resume: bool = False, *,
                 runs: int | None = None, workers: int | None = None, plots: bool = True,
                 progress: ProgressFn | None = None) -> CampaignResult:
    """Run a campaign file: chunks on the executor, Parquet files, summary, report, figures, worst runs.

    Parameters
    ----------
    path : str, Path or Campaign
        The campaign file, or a campaign :func:`load_campaign` gave (its inputs already read).
    out : str or Path
        Output folder (must not exist or be empty, unless ``resume``); locked while the
        campaign writes into it.
    executor : optional
        Any object with ``concurrent.futures``-style ``submit`` whose futures have
        ``result()``, ``done()`` and ``add_done_callback()``: a ProcessPoolExecutor, a
        ``dask.distributed.Client`` as it is, ... Default: the package's own process
        pool of ``workers`` processes (rebuilt when it breaks).
    resume : bool
        Skip the chunks already written and verified under ``out`` (the inputs' hashes must match).
    runs : int, optional
        Overrides the file's ``runs`` (with a path).
    workers : int, optional
        Processes of the own pool (default: the CPU count; at most one per chunk and
        :data:`~tsgyro_rt.campaign_exec.WORKERS_PER_CPU` per CPU).
    plots : bool
        Draw the figures.
    progress : callable, optional
        ``progress(runs_done, runs_total, seconds)`` after each chunk.

    Returns
    -------
    CampaignResult

    Raises
    ------
    TsgError
        A bad campaign file (nothing written), an output folder that exists (without
        ``resume``) or that another campaign writes into, a resume after an input changed
        (naming it), an input that changed during the run (naming it; the report is not
        written), every chunk of the invocation failed (naming the first cause), every run is
        an invalid sample (naming the first cause; no report), a call from a script's top
        level without the ``__main__`` guard, or (own pool) a driver whose ``__main__`` the
        workers cannot run again (read from stdin: nothing is written).
    KeyboardInterrupt
        Ctrl-C, SIGTERM or SIGHUP (:class:`~tsgyro_rt.campaign_exec.Stopped`): the pool is
        stopped, only complete chunk files are left.
    """
    from .sil import prepare

    if not _is_dask(executor):  # a Dask worker never imports the driver's script; a process pool's does
        check_main_guard()
    if executor is None:  # the own pool's workers run the driver's __main__ file again
        check_main_importable()
    _require_pyarrow()
    if str(out).strip() == "":
        raise TsgError("--out: empty folder name; give the campaign's output folder")
    if isinstance(path, Campaign) and runs is not None:
        raise TsgError("run_campaign: runs applies to a campaign file; give load_campaign(path, runs) instead")
    camp = path if isinstance(path, Campaign) else load_campaign(path, runs)
    camp = dataclasses.replace(camp, build=build_identity())
    check_driver_memory(camp.source, camp.runs, len(camp.param_columns) + len(camp.metric_columns) + 4)
    out = Path(out)
    local = localized(camp)
    setup = prepare(scenario_from_data(local.document, camp.scenario, camp.base), camp.duration)  # fails early
    if workers is not None and workers < 1:
        raise TsgError(f"--workers must be >= 1, got {workers}")
    requested = (workers or cpu_count()) if executor is None else _workers_of(executor)
    check_out_path(out)
    if not resume and not is_empty(out):  # before the lock, which would leave its file in the user's folder
        _check_out(out, camp, resume)
    with stop_signals(), out_lock(out):
        man_chunk = _check_out(out, camp, resume)
        chunk = man_chunk or camp.chunk or default_chunk(camp.runs, requested)
        nchunks = -(-camp.runs // chunk)
        nworkers = worker_count(requested, nchunks) if executor is None else requested
        (out / "runs").mkdir(parents=True, exist_ok=True)
        paths = copy_inputs(out, camp.inputs)
        if man_chunk is None:
            from ._files import write_files

            write_files({out / "manifest.json": json.dumps(manifest(camp.name, camp.source, camp.sha256, camp.runs,
                                                                    chunk, camp.inputs, camp.build), indent=1)
                         + "\n"})
        good, damaged = scan_chunks(out, camp.sha256, camp.runs, chunk, move_damaged=True, build=camp.build)
        todo = [i for i in range(nchunks) if i not in good]
        failed, evaluated, wall = _run_chunks(camp, chunk, todo, out, executor, nworkers, progress)
        _check_chunks_and_inputs(camp, out, todo, failed)
        cols = read_rows(out, camp, chunk)
        _check_some_valid(cols)
        summary = summarize(cols, camp, failed, wall, nworkers, evaluated * setup.steps)
        summary["damaged_chunks"] = damaged
        files = _write_report(out, camp, cols, summary, plots, paths)
    return CampaignResult(summary=summary, dataset=out / "runs", out=out, files=files)


def _check_chunks_and_inputs(camp: Campaign, out: Path, todo: list[int], failed: list[dict[str, Any]]) -> None:
    """After the chunks: TsgError if every chunk failed (the first cause named) or an input changed meanwhile."""
    if todo and len(failed) == len(todo):
        f = failed[0]
        raise TsgError(f"every chunk of the campaign failed ({len(failed)} of {len(todo)}); the first: chunk "
                       f"{f['chunk']} (runs {f['runs'][0]}..{f['runs'][1]}): {f['error']}")
    changed = changed_inputs(camp.inputs)
    if changed:
        raise TsgError(f"{changed[0]}: an input changed during the campaign; its runs used the files as read at "
                       f"the start (copies in {out / INPUTS}); restore the file and run --resume to write the "
                       "report, or start anew in another --out" + "".join(f"; also {c}" for c in changed[1:]))


def _check_some_valid(cols: dict[str, np.ndarray]) -> None:
    """Every run an invalid sample: TsgError with the first one's cause (the campaign measured nothing)."""
    errors = cols["error"]
    if len(errors) and all(e is not None for e in errors):
        raise TsgError(f"every run of the campaign is an invalid sample ({len(errors)} of {len(errors)}), nothing "
                       f"was measured; the first: run {int(cols['run'][0])}: {errors[0]}; change the [vary] or "
                       "[grid] ranges (the chunk files are kept; no report is written)")


def _run_chunks(camp: Campaign, chunk: int, todo: list[int], out: Path, executor: Any, workers: int,
                progress: ProgressFn | None) -> tuple[list[dict[str, Any]], int, float]:
    """Run the chunks ``todo`` on the executor (default: the own pool, stopped at the end; its processes
    terminated when the run is interrupted). Returns the failed chunks, the runs evaluated, the wall time."""
    own = executor is None
    total_runs = sum(len(chunk_runs(camp, chunk, i)) for i in todo)
    if _is_dask(executor):
        if not sum(executor.nthreads().values()):
            raise TsgError("the Dask cluster has no workers; start some (dask worker SCHEDULER) and try again")
        _warm_dask(executor, camp)
    pools = [_own_pool(workers, camp) if own and todo else executor]  # the own pool, and any rebuilt one
    t0 = time.perf_counter()
    ok = False
    try:
        failed, evaluated = _drive(camp, chunk, todo, out, schema(camp), pools, own, workers, progress, t0,
                                   total_runs)
        ok = True
    finally:
        if own:
            for p in pools:
                if p is not None:
                    stop_pool(p, wait=ok)
    return failed, evaluated, time.perf_counter() - t0


def _submit(pool: Any, camp: Campaign, chunk: int, index: int, attempt: int) -> Any:
    if _is_dask(pool):  # a new key per attempt: a retry is not served from Dask's cache
        return pool.submit(run_chunk, camp, chunk, index, pure=False,
                           key=f"tsgyro-campaign-{camp.name}-{index}-{attempt}-{uuid.uuid4().hex[:12]}")
    return pool.submit(run_chunk, camp, chunk, index)


def _drive(camp: Campaign, chunk: int, todo: list[int], out: Path, sch: Any, pools: list[Any], own: bool,
           workers: int, progress: ProgressFn | None, t0: float,
           total_runs: int) -> tuple[list[dict[str, Any]], int]:
    """Submit the chunks (a window of them in flight), write each as it finishes, retry a failed one once.

    Completions arrive through ``add_done_callback`` into a queue (no
    ``concurrent.futures.wait``, which Dask futures do not support). A broken own
    process pool is replaced by a new one (appended to ``pools``); the chunks that were
    in flight when it broke are then run one at a time ("suspects"), so that a chunk
    that kills its worker is the only one charged for it.

    Returns
    -------
    failed : list of dict
        ``{chunk, runs: [first, last], error}`` of the chunks that failed twice.
    evaluated : int
        Runs evaluated (not invalid samples).
    """
    from concurrent.futures import Future
    from concurrent.futures.process import BrokenProcessPool

    done_q: queue.Queue[tuple[Any, int, int, int, bool]] = queue.Queue()
    pending = list(reversed(todo))
    inflight: dict[int, Any] = {}
    failed: list[dict[str, Any]] = []
    retry: list[tuple[int, int]] = []
    suspects: list[tuple[int, int]] = []  # (chunk, attempt) to run alone after a pool broke
    generation = 0
    done_runs = evaluated = 0
    window = 2 * workers + 2

    def submit(index: int, attempt: int, alone: bool) -> None:
        try:
            fut = _submit(pools[-1], camp, chunk, index, attempt)
        except Exception as exc:  # e.g. a broken executor that is not ours: a failed attempt of this chunk
            fut = Future()
            fut.set_exception(exc)
        inflight[index] = fut
        fut.add_done_callback(lambda f, i=index, a=attempt, g=generation, s=alone: done_q.put((f, i, a, g, s)))

    try:
        while pending or inflight or retry or suspects:
            if suspects:
                if not inflight:
                    submit(*suspects.pop(0), True)
            else:
                while retry:
                    submit(*retry.pop(), False)
                while pending and len(inflight) < window:
                    submit(pending.pop(), 0, False)
            while True:
                try:
                    fut, index, attempt, gen, alone = done_q.get(timeout=0.2)
                    break
                except queue.Empty:
                    continue
            inflight.pop(index, None)
            try:
                rows = fut.result()
            except BaseException as exc:  # the task raised, or its worker was lost
                if isinstance(exc, KeyboardInterrupt):
                    raise
                broken = own and isinstance(exc, BrokenProcessPool)
                if broken and gen == generation:
                    pools[-1].shutdown(wait=False, cancel_futures=True)
                    pools.append(_own_pool(workers, camp))
                    generation += 1
                if broken and not alone:  # which chunk broke the pool is not known: run each alone
                    suspects.append((index, attempt))
                elif attempt == 0:
                    (suspects if broken else retry).append((index, 1))
                else:
                    rr = chunk_runs(camp, chunk, index)
                    failed.append({"chunk": index, "runs": [rr.start, rr.stop - 1],
                                   "error": f"{type(exc).__name__}: {exc}"[:500]})
                continue
            _write_chunk(out, camp, chunk, index, rows, sch)
            done_runs += len(rows)
            evaluated += sum(r["error"] is None for r in rows)
            if progress is not None:
                progress(done_runs, total_runs, time.perf_counter() - t0)
    except BaseException:
        for fut in inflight.values():
            fut.cancel()
        raise
    return sorted(failed, key=lambda f: f["chunk"]), evaluated


def _json_safe(x: Any) -> Any:
    """A summary with every non-finite float as None (JSON has no NaN or infinity)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    return x


def _write_report(out: Path, camp: Campaign, cols: dict[str, np.ndarray], summary: dict[str, Any],
                  plots: bool, paths: dict[str, str]) -> list[Path]:
    """summary.json, report.txt, the figures and worst/*.toml, all or nothing. ``paths``: the copies of the
    inputs relative to ``out`` (worst/*.toml name them relative to themselves: the folder can move).

    summary.json records under ``worst_files`` the size and sha256 of each worst/*.toml; a later report
    deletes or overwrites only those still unchanged, and refuses another file with the name of one it writes
    (unless it holds that text already)."""
    from ._files import StagedFiles, check_not_link

    for name in ("summary.json", "report.txt", "worst"):  # refused first: before a link is read through
        check_not_link(out / name / "x")
    rel = {k: f"../{v}" for k, v in paths.items()}
    earlier = _earlier_worst(out)
    worst = {f"run{r}.toml": run_scenario_text(camp, r, rel) for r in worst_runs(cols)}
    for name, text in worst.items():
        at = out / "worst" / name
        if os.path.lexists(at) and name not in earlier and not _holds(at, text):
            link = " (a symbolic link)" if at.is_symlink() else ""
            raise TsgError(f"{at}{link}: is not the file an earlier report wrote (its summary.json does not record "
                           "it, or it was edited since), and the report writes that name; move or rename it, and "
                           "run --resume again")
    inputs = [camp.source, *(p.path for p in camp.inputs)]  # a link in out/ onto one of them: refused
    with StagedFiles(inputs=[Path(p) for p in inputs if not p.startswith("<")], no_links=True) as stage:
        for name, text in worst.items():
            stage.write_text(out / "worst" / name, text)
        summary["worst_files"] = stage.records(out / "worst")
        stage.write_text(out / "summary.json", json.dumps(_json_safe(summary), indent=1, allow_nan=False) + "\n")
        stage.write_text(out / "report.txt", report_text(summary))
        if plots and len(cols["run"]):
            write_figures(cols, camp, out / "figures", stage)
        files = stage.commit()
    for name in set(earlier) - set(worst):  # an earlier report's worst runs (before a resume), if unchanged
        (out / "worst" / name).unlink(missing_ok=True)
    return files


def _holds(path: Path, text: str) -> bool:
    """Whether ``path`` is a regular file (not a link) that holds ``text`` already (overwriting it loses nothing)."""
    data = text.encode("utf-8")
    try:
        return path.lstat().st_size == len(data) and not path.is_symlink() and path.read_bytes() == data
    except OSError:
        return False


def _earlier_worst(out: Path) -> set[str]:
    """The worst/*.toml an earlier report of the campaign in ``out`` wrote: the names of the form ``runN.toml``
    its summary.json records (``worst_files``: name -> size and sha256) whose file is still the one recorded;
    any other file of worst/ is the user's and stays."""
    from ._files import is_recorded

    try:
        names = json.loads((out / "summary.json").read_text(encoding="utf-8")).get("worst_files", {})
    except (OSError, ValueError, AttributeError):
        return set()
    if not isinstance(names, dict):
        return set()
    return {n for n, rec in names.items() if isinstance(n, str) and re.fullmatch(r"run[0-9]+\.toml", n)
            and is_recorded(out / "worst" / n, rec)}


__all__ = ["EXTRA_INSTALL", "GAMMA", "MAX_RUNS", "CHUNKS_PER_WORKER", "MAX_CHUNK", "WORST", "QUANTILES", "Z95",
           "CONTROLLER_KEYS", "SHARED_KEYS", "TIMING_COLUMNS", "ERROR_STATUS", "splitmix64", "run_seed", "draw_seed",
           "noise_seed", "Param", "Campaign", "metric_columns", "parse_campaign", "load_campaign", "run_values", "run_document",
           "run_scenario", "toml_text", "run_scenario_text", "chunk_runs", "run_chunk", "schema", "chunk_path",
           "read_rows", "wilson", "summarize", "report_text", "write_figures", "worst_runs", "CampaignResult",
           "progress_printer", "check_printer", "build_identity", "default_chunk", "check_manifest", "run_campaign",
           "localized", "RUN_BYTES", "MAX_CHUNK_RUNS"]
