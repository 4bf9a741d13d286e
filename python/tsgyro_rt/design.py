"""Design files: loading and validating ``gains/NAME.toml``.

A design file fixes everything the controller needs: the physical plant
parameters, the T-S sector bounds, the observer regions (or given gains), the
disturbance-observer filter, the fixed-time SMC gains and the sample period.
The format is DESIGN.md section 10; :func:`load_design` checks every key and
raises :class:`~tsgyro_rt.errors.DesignError` naming the file and the key.
"""

from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ._toml import MAX_TOML_BYTES, loads_toml, read_toml_text
from .errors import DesignError

PLANT_KEYS = ("m", "w0", "q0", "omega_z", "dxx", "dyy", "dxy", "kxx", "kyy", "kxy", "kx3", "ky3")
METHODS = ("lmi", "given")
#: ``[dob] method``: the paper's filter (default) or the augmented observer (d as a state).
DOB_METHODS = ("paper", "augmented")
#: Keys of the paper's DOB filter (refused in augmented mode).
DOB_FILTER_KEYS = ("T", "zeta", "delta", "eps")
OBJECTIVES = ("min_gain", "feasibility")
#: A design name: an ASCII C identifier part (checked with fullmatch: no trailing newline slips through).
NAME_RE = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,63}")


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters of the gyroscope, SI units (DESIGN.md section 1)."""

    m: float
    w0: float
    q0: float
    omega_z: float
    dxx: float
    dyy: float
    dxy: float
    kxx: float
    kyy: float
    kxy: float
    kx3: float
    ky3: float


@dataclass(frozen=True)
class ObserverSpec:
    """Observer section: how the gains L_i are obtained and where they must place eigenvalues."""

    method: str
    regions: np.ndarray  # (4, 2): a_i, b_i with -b_i < Re < -a_i
    objective: str = "min_gain"
    L: np.ndarray | None = None  # (4, 4, 2), standard sign, only for method "given"
    M: np.ndarray | None = None  # (4, 2, 2), only for method "given" with [dob] method = "augmented"
    max_radius: float | None = None
    min_damping: float | None = None
    margin: float = 0.01  # required distance of eigenvalues from region boundaries, 1/time


@dataclass(frozen=True)
class DobSpec:
    """Disturbance observer.

    ``method = "paper"``: the filter lhat = delta*eps/(T s + zeta) (y - C xhat).
    ``method = "augmented"``: d is a state of the observer (d' = 0) with the gains M_i of
    ``[observer]``; T, zeta, delta, eps are not used and are 0 (DESIGN.md section 4.1).
    """

    T: float
    zeta: float
    delta: float
    eps: float
    method: str = "paper"


@dataclass(frozen=True)
class SmcSpec:
    """Fixed-time SMC gains: alpha_i = p_i/q_i in (0,1), beta_i = m_i/n_i > 1.

    ``actuation`` is ``"paper"`` (four entries per array, one per state) or ``"force"``
    (two entries, the x and y axes, and ``lam`` = lambda; DESIGN.md section 6.2).
    """

    eta: np.ndarray
    chi: np.ndarray
    p: np.ndarray
    q: np.ndarray
    m: np.ndarray
    n: np.ndarray
    u_max: np.ndarray | None = None
    actuation: str = "paper"
    lam: np.ndarray | None = None

    @property
    def alpha(self) -> np.ndarray:
        """Exponents of the sig^alpha terms, p/q."""
        return self.p / self.q

    @property
    def beta(self) -> np.ndarray:
        """Exponents of the sig^beta terms, m/n."""
        return self.m / self.n


@dataclass(frozen=True)
class Design:
    """A validated design file.

    Attributes
    ----------
    name : str
        C identifier part (``TSG_<NAME>_...``).
    plant : PlantParams
    xmax, ymax : float
        Sector bounds of the premise variables, model units.
    observer : ObserverSpec
    dob : DobSpec
    smc : SmcSpec
    h : float
        Sample period, model time.
    time_scale : float
        Seconds of wall time per model time unit.
    discrete_margin : float
        Required contraction of the sampled estimation error per unit of model time:
        its spectral radius per step must be below ``(1 - discrete_margin)^h``
        (DESIGN.md section 6.1).
    source : str
        File name the design was read from (for banners and messages).
    sha256 : str
        SHA-256 of the file's bytes.
    """

    name: str
    plant: PlantParams
    xmax: float
    ymax: float
    observer: ObserverSpec
    dob: DobSpec
    smc: SmcSpec
    h: float
    time_scale: float = 1.0
    source: str = "<memory>"
    sha256: str = field(default="", repr=False)
    discrete_margin: float = 1e-3


class TableReader:
    """Typed access to a parsed TOML document with messages that name file and key.

    Used for design files and scenario files alike.
    """

    def __init__(self, path: str, data: dict[str, Any]) -> None:
        self.path = path
        self.data = data

    def fail(self, key: str, msg: str) -> DesignError:
        return DesignError(f"{self.path}: {key}: {msg}")

    def table(self, name: str) -> dict[str, Any]:
        if name not in self.data:
            raise self.fail(f"[{name}]", "missing section")
        t = self.data[name]
        if not isinstance(t, dict):
            raise self.fail(f"[{name}]", "must be a table")
        return t

    def check_keys(self, where: str, t: dict[str, Any], allowed: tuple[str, ...]) -> None:
        for k in t:
            if k not in allowed:
                raise self.fail(f"{where}{k}", f"unknown key (allowed: {', '.join(allowed)})")

    def integer(self, t: dict[str, Any], sect: str, key: str, default: int, minimum: int = 0) -> int:
        where = f"[{sect}].{key}" if sect else key
        v = t.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(where, f"must be an integer, got {_toml(v)}")
        if v < minimum:
            raise self.fail(where, f"must be >= {minimum}, got {v}")
        return v

    def boolean(self, t: dict[str, Any], sect: str, key: str, default: bool) -> bool:
        where = f"[{sect}].{key}" if sect else key
        v = t.get(key, default)
        if not isinstance(v, bool):
            raise self.fail(where, f"must be true or false, got {_toml(v)}")
        return v

    def string(self, t: dict[str, Any], sect: str, key: str, default: str | None, choices: tuple[str, ...] = ()) -> str:
        where = f"[{sect}].{key}" if sect else key
        v = t.get(key, default)
        if v is None:
            raise self.fail(where, "missing key")
        if not isinstance(v, str):
            raise self.fail(where, f"must be a string, got {v!r}")
        if choices and v not in choices:
            raise self.fail(where, f"unknown value {v!r} (use one of: {', '.join(choices)})")
        return v

    def number(self, t: dict[str, Any], sect: str, key: str, *, default: float | None = None,
               positive: bool = False, nonneg: bool = False) -> float:
        where = f"[{sect}].{key}" if sect else key
        if key not in t:
            if default is not None:
                return default
            raise self.fail(where, "missing key")
        v = t[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(where, f"must be a number, got {_toml(v)}")
        v = float(v)
        if not math.isfinite(v):
            raise self.fail(where, f"must be finite, got {v!r}")
        if positive and not v > 0:
            raise self.fail(where, f"must be > 0, got {v!r}")
        if nonneg and v < 0:
            raise self.fail(where, f"must be >= 0, got {v!r}")
        return v

    def array(self, t: dict[str, Any], sect: str, key: str, shape: tuple[int, ...]) -> np.ndarray:
        where = f"[{sect}].{key}" if sect else key
        if key not in t:
            raise self.fail(where, "missing key")
        v = t[key]

        def walk(x: Any, depth: int, idx: str) -> None:
            if depth == len(shape):
                if isinstance(x, bool) or not isinstance(x, (int, float)):
                    raise self.fail(f"{where}{idx}", f"must be a number, got {_toml(x)}")
                if not math.isfinite(float(x)):
                    raise self.fail(f"{where}{idx}", f"must be finite, got {x!r}")
                return
            if not isinstance(x, list) or len(x) != shape[depth]:
                got = f"a list of {len(x)}" if isinstance(x, list) else _toml(x)
                want = f"a list of {shape[0]}" if len(shape) == 1 else f"a {'x'.join(map(str, shape))} array"
                raise self.fail(f"{where}{idx}",
                                f"wrong shape: expected {want} ({shape[depth]} entries at this level), got {got}")
            for i, xi in enumerate(x):
                walk(xi, depth + 1, f"{idx}[{i}]")

        walk(v, 0, "")
        return np.array(v, dtype=float)


def _toml(v: Any) -> str:
    """A value as the TOML file spells it (true, not True), for messages."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v + '"'
    return repr(v)


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def dob_coefficients(h: float, T: float, zeta: float, delta: float, eps: float) -> tuple[float, float]:
    """Exact (ZOH) discretization of lhat = delta*eps/(T s + zeta) e.

    Parameters
    ----------
    h : float
        Sample period.
    T, zeta, delta, eps : float
        Filter parameters.

    Returns
    -------
    ad, bd : float
        ``lhat_{k+1} = ad lhat_k + bd e_k``; ``ad = exp(-zeta h/T)``,
        ``bd = (1 - ad) delta eps / zeta`` (``h delta eps / T`` for zeta = 0).
    """
    if zeta == 0.0:
        return 1.0, h * delta * eps / T
    x = zeta * h / T
    return math.exp(-x), -math.expm1(-x) * delta * eps / zeta


def parse_design(text: str, source: str = "<memory>") -> Design:
    """Parse and validate a design from TOML text.

    Parameters
    ----------
    text : str
        The TOML document.
    source : str
        Name used in error messages and banners.

    Returns
    -------
    Design

    Raises
    ------
    DesignError
        On a TOML syntax error (with line and column), a missing or unknown
        key, a wrong array shape, a non-numeric or out-of-range value.
    """
    data = loads_toml(text, source)
    r = TableReader(source, data)
    r.check_keys("", data, ("name", "plant", "fuzzy", "observer", "dob", "smc", "timing"))

    if "name" not in data:
        raise r.fail("name", "missing key")
    name = data["name"]
    if not isinstance(name, str) or not NAME_RE.fullmatch(name):
        raise r.fail("name", "must be a C identifier part of at most 64 characters (ASCII letter first, then letters, "
                             f"digits, _), got {name!r:.80}")
    if name.lower().startswith("tsg_"):
        raise r.fail("name", f"the prefix tsg_ is the core's (its files are tsg_*.h): {name!r} would make a header "
                             "that shadows one of them; choose another name")

    t = r.table("plant")
    r.check_keys("[plant].", t, PLANT_KEYS)
    pos = {"m", "w0", "q0", "kxx", "kyy"}
    plant = PlantParams(**{k: r.number(t, "plant", k, positive=k in pos,
                                       nonneg=k in {"dxx", "dyy", "kx3", "ky3"})
                           for k in PLANT_KEYS})

    t = r.table("fuzzy")
    r.check_keys("[fuzzy].", t, ("xmax", "ymax"))
    xmax = r.number(t, "fuzzy", "xmax", positive=True)
    ymax = r.number(t, "fuzzy", "ymax", positive=True)
    from .model import model_problem  # model imports this module

    bad = model_problem(plant, xmax, ymax)
    if bad is not None:
        raise r.fail(*bad)

    t = r.table("observer")
    r.check_keys("[observer].", t, ("method", "regions", "objective", "L", "M", "max_radius",
                                    "min_damping", "margin"))
    method = t.get("method")
    if method is None:
        raise r.fail("[observer].method", "missing key")
    if method not in METHODS:
        raise r.fail("[observer].method", f"unknown method {method!r} (use one of: {', '.join(METHODS)})")
    regions = r.array(t, "observer", "regions", (4, 2))
    for i, (a, b) in enumerate(regions):
        if not a > 0:
            raise r.fail(f"[observer].regions[{i}]", f"a must be > 0 (strip -b < Re < -a), got a = {a:g}")
        if not a < b:
            raise r.fail(f"[observer].regions[{i}]", f"a must be < b, got a = {a:g}, b = {b:g}")
    objective = t.get("objective", "min_gain")
    if objective not in OBJECTIVES:
        raise r.fail("[observer].objective",
                     f"unknown objective {objective!r} (use one of: {', '.join(OBJECTIVES)})")
    gains = None
    if method == "given":
        gains = r.array(t, "observer", "L", (4, 4, 2))
    elif "L" in t:
        raise r.fail("[observer].L", 'given gains are only read with method = "given"')
    t_dob = r.table("dob")
    dob_method = r.string(t_dob, "dob", "method", "paper", DOB_METHODS)
    dgains = None
    if "M" in t:
        if dob_method != "augmented":
            raise r.fail("[observer].M", 'disturbance gains M belong to [dob] method = "augmented"')
        if method != "given":
            raise r.fail("[observer].M", 'given gains are only read with method = "given"')
        dgains = r.array(t, "observer", "M", (4, 2, 2))
    elif method == "given" and dob_method == "augmented":
        raise r.fail("[observer].M", 'method = "given" with [dob] method = "augmented" needs M (4 rules x 2 x 2) '
                                     "beside L")
    max_radius = r.number(t, "observer", "max_radius", positive=True) if "max_radius" in t else None
    if max_radius is not None and max_radius <= float(np.min(regions[:, 0])):
        raise r.fail("[observer].max_radius",
                     f"{max_radius:g} leaves no room: every strip needs |lambda| > a_i >= {np.min(regions[:, 0]):g}")
    min_damping = r.number(t, "observer", "min_damping") if "min_damping" in t else None
    if min_damping is not None and not 0 < min_damping < 1:
        raise r.fail("[observer].min_damping", f"must be in (0, 1), got {min_damping:g}")
    margin = r.number(t, "observer", "margin", default=0.01, positive=True)
    if margin >= 0.5 * float(np.min(regions[:, 1] - regions[:, 0])):
        raise r.fail("[observer].margin", f"{margin:g} must be < half the narrowest strip width "
                                          f"({0.5 * float(np.min(regions[:, 1] - regions[:, 0])):g})")
    observer = ObserverSpec(method=method, regions=regions, objective=objective, L=gains, M=dgains,
                            max_radius=max_radius, min_damping=min_damping, margin=margin)

    t = t_dob
    r.check_keys("[dob].", t, ("method", *DOB_FILTER_KEYS))
    if dob_method == "augmented":
        for k in DOB_FILTER_KEYS:
            if k in t:
                raise r.fail(f"[dob].{k}", 'belongs to the paper\'s DOB filter; [dob] method = "augmented" estimates '
                                          "d as a state with the gains of [observer] (leave T, zeta, delta, eps out)")
        dob = DobSpec(T=0.0, zeta=0.0, delta=0.0, eps=0.0, method="augmented")
    else:
        dob = DobSpec(T=r.number(t, "dob", "T", positive=True),
                      zeta=r.number(t, "dob", "zeta", nonneg=True),
                      delta=r.number(t, "dob", "delta", nonneg=True),
                      eps=r.number(t, "dob", "eps", nonneg=True))

    t = r.table("smc")
    r.check_keys("[smc].", t, ("eta", "chi", "p", "q", "m", "n", "u_max", "actuation", "lambda"))
    actuation = r.string(t, "smc", "actuation", "paper", ("paper", "force"))
    nu = 2 if actuation == "force" else 4
    lam = None
    if actuation == "force":
        if "lambda" not in t:
            raise r.fail("[smc].lambda", 'actuation = "force" needs lambda = [lx, ly] (> 0, model units)')
        lam = r.array(t, "smc", "lambda", (2,))
        for j, v in enumerate(lam):
            if not (np.isfinite(v) and v > 0):
                raise r.fail(f"[smc].lambda[{j}]", f"must be finite and > 0, got {v:g}")
    elif "lambda" in t:
        raise r.fail("[smc].lambda", 'lambda belongs to actuation = "force" (the paper mode has no lambda)')
    arr = {k: r.array(t, "smc", k, (nu,)) for k in ("eta", "chi", "p", "q", "m", "n")}
    for k in arr:
        for j, v in enumerate(arr[k]):
            if not v > 0:
                raise r.fail(f"[smc].{k}[{j}]", f"must be > 0, got {v:g}")
    for j in range(nu):
        if not arr["p"][j] < arr["q"][j]:
            raise r.fail(f"[smc].p[{j}], [smc].q[{j}]", f"alpha = p/q must be in (0, 1), got {arr['p'][j]:g}/{arr['q'][j]:g}")
        if not arr["m"][j] > arr["n"][j]:
            raise r.fail(f"[smc].m[{j}], [smc].n[{j}]", f"beta = m/n must be > 1, got {arr['m'][j]:g}/{arr['n'][j]:g}")
    u_max = None
    if "u_max" in t:
        u_max = r.array(t, "smc", "u_max", (nu,))
        for j, v in enumerate(u_max):
            if v < 0:
                raise r.fail(f"[smc].u_max[{j}]", f"must be >= 0 (0 = no limit), got {v:g}")
    smc = SmcSpec(u_max=u_max, actuation=actuation, lam=lam, **arr)

    t = r.table("timing")
    r.check_keys("[timing].", t, ("h", "time_scale", "discrete_margin"))
    h = r.number(t, "timing", "h", positive=True)
    time_scale = r.number(t, "timing", "time_scale", default=1.0, positive=True)
    discrete_margin = r.number(t, "timing", "discrete_margin", default=1e-3)
    if not 0.0 < discrete_margin < 1.0:
        raise r.fail("[timing].discrete_margin", f"must be in (0, 1), got {discrete_margin!r}")
    if dob.method == "paper":
        _check_dob_constants(r, dob, h)

    return Design(name=name, plant=plant, xmax=xmax, ymax=ymax, observer=observer, dob=dob,
                  smc=smc, h=h, time_scale=time_scale, source=source,
                  sha256=_sha256(text.encode("utf-8")), discrete_margin=discrete_margin)


def _check_dob_constants(r: TableReader, dob: DobSpec, h: float) -> None:
    """The DOB numbers derived from [dob] and h must be finite (the step and the synthesis use them).

    ``delta eps / T`` and ``zeta / T`` enter the continuous 6x6 error matrix, ``ad`` and ``bd``
    the step; each key can be finite while a product overflows.
    """

    for what, val, keys in (("delta eps", dob.delta * dob.eps, "[dob].delta, [dob].eps"),
                            ("delta eps / T", dob.delta * dob.eps / dob.T, "[dob].delta, [dob].eps, [dob].T"),
                            ("zeta / T", dob.zeta / dob.T, "[dob].zeta, [dob].T")):
        if not math.isfinite(val):
            raise r.fail(keys, f"{what} overflows ({val!r}): the DOB filter gain and pole must be finite numbers")
    ad, bd = dob_coefficients(h, dob.T, dob.zeta, dob.delta, dob.eps)
    if not (math.isfinite(ad) and math.isfinite(bd)):
        raise r.fail("[dob].T, [dob].delta, [dob].eps, [dob].zeta, [timing].h",
                     f"the discrete DOB coefficients ad = {ad!r}, bd = {bd!r} (DESIGN.md section 6) are not "
                     "finite numbers")


def load_design(path: str | Path) -> Design:
    """Read and validate a design file.

    Parameters
    ----------
    path : str or Path
        A TOML design file (DESIGN.md section 10).

    Returns
    -------
    Design

    Raises
    ------
    DesignError
        If the file cannot be read or does not validate; the message names
        the file and the key.
    """
    p = Path(path)
    raw, text = read_toml_text(p, "design file")
    d = parse_design(text, source=str(p))
    # hash of the exact bytes, so banners match `sha256sum FILE`
    return replace(d, sha256=_sha256(raw))


def load_design_cached(path: str | Path, cache: dict[Path, Design] | None) -> Design:
    """:func:`load_design` through the caller's cache (by path; None: no cache): the runs of a
    campaign's chunk share a design, which is then read and validated once.

    Parameters
    ----------
    path : str or Path
    cache : dict or None
        Filled here.

    Returns
    -------
    Design
    """
    if cache is None:
        return load_design(path)
    p = Path(path)
    if p not in cache:
        cache[p] = load_design(p)
    return cache[p]


__all__ = ["PLANT_KEYS", "METHODS", "DOB_METHODS", "DOB_FILTER_KEYS", "OBJECTIVES", "NAME_RE", "PlantParams", "ObserverSpec", "DobSpec", "SmcSpec",
           "Design", "TableReader", "dob_coefficients", "parse_design", "MAX_TOML_BYTES", "read_toml_text",
           "load_design", "load_design_cached"]
