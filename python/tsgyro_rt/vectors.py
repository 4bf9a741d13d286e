"""Golden vectors: inputs and expected outputs of the step from the numpy reference, as C.

``tsgyro-rt vectors`` writes, into one folder, the design's gains header and
``tsg_vectors.c`` (see ``csrc/host/tsg_vectors.h``); ``csrc/host/tsg_vector_replay.c``
runs them through the core on the host or on a target and prints
``N passed, N failed``.

Each vector carries the state before the step, so vectors are independent
(no error accumulates on a float target). The set mixes a closed-loop
trajectory of the paper case-1 scenario, the random and edge cases of
:func:`tsgyro_rt.equivalence.random_cases`, and non-finite inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .equivalence import random_cases
from .model import Coefficients
from .params import ACTUATION_FORCE, DOB_AUGMENTED, StepParams
from .reference import ReferenceController
from .scenario import CASE1_X0, reference_closed_loop

VECTOR_SOURCES = ("tsg_ctrl.c", "host/tsg_vector_replay.c")


@dataclass(frozen=True)
class Vector:
    """One golden step."""

    xhat_in: np.ndarray
    lhat_in: np.ndarray
    y: np.ndarray
    r: np.ndarray
    v: np.ndarray
    u: np.ndarray
    xhat: np.ndarray
    lhat: np.ndarray
    status: int
    scale: np.ndarray  #: magnitude of the terms that make u, xhat, lhat (see :func:`term_scales`)


def term_scales(p: StepParams, x_in: np.ndarray, l_in: np.ndarray, y: np.ndarray, r: np.ndarray,
                v: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Magnitudes of the terms summed into u, xhat and lhat in one step.

    A rounding error bound of a sum scales with the sum of the magnitudes of its
    terms, not with the result (``y - xhat`` cancels: the DOB multiplies it by
    ``bd ~ 6e4``, the augmented DOB by ``h M ~ 1e3``). The replay program accepts ``|got - want| <= RTOL * scale``.

    Returns
    -------
    ndarray, shape (3,)
        Scales of u, xhat and lhat (max over the group's entries).
    """
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(r)) and np.all(np.isfinite(v))):
        return np.zeros(3)
    sx = min(y[0] * y[0] * p.inv_xmax2, 1.0)
    sy = min(y[1] * y[1] * p.inv_ymax2, 1.0)
    w = np.array([sx * sy, (1 - sx) * sy, sx * (1 - sy), (1 - sx) * (1 - sy)])
    ey_mag = np.abs(y) + np.abs(x_in[:2])
    fmag = np.tensordot(w, np.abs(p.A) @ np.abs(x_in) + np.abs(p.L) @ ey_mag, axes=1)
    fmag[2:] += np.abs(l_in)
    if int(p.actuation) == ACTUATION_FORCE:  # sigma = (r_v - xhat_v) + lam (r_p - xhat_p), B = [0; I2]
        lam = np.asarray(p.lam, dtype=float)
        s = (np.abs(r[2:]) + np.abs(x_in[2:])) + lam * (np.abs(r[:2]) + np.abs(x_in[:2]))
        sw = p.eta[:2] * s ** p.alpha[:2] + p.chi[:2] * s ** p.beta[:2]
        u_scale = float(np.max(np.abs(v[2:]) + fmag[2:] + lam * (np.abs(v[:2]) + fmag[:2]) + sw))
        x_scale = float(np.max(np.abs(x_in) + p.h * (fmag + np.r_[0.0, 0.0, np.abs(u)])))
    else:
        s = np.abs(r) + np.abs(x_in)
        sw = p.eta * s ** p.alpha + p.chi * s ** p.beta
        u_scale = float(np.max(np.abs(v) + fmag + sw))
        x_scale = float(np.max(np.abs(x_in) + p.h * (fmag + np.abs(u))))
    if int(p.dob_method) == DOB_AUGMENTED:  # dhat+ = dhat + h sum_i w_i M_i ey
        l_scale = float(np.max(np.abs(l_in) + p.h * (np.tensordot(w, np.abs(p.M), axes=1) @ ey_mag)))
    else:
        l_scale = float(np.max(p.ad * np.abs(l_in) + p.bd * ey_mag))
    return np.array([u_scale, x_scale, l_scale])


def _record(ref: ReferenceController, y: np.ndarray, r: np.ndarray, v: np.ndarray) -> Vector:
    x_in, l_in = ref.xhat.copy(), ref.lhat.copy()  # type: ignore[union-attr]
    y, r, v = (np.array(a, dtype=float) for a in (y, r, v))
    u, st = ref.step(y, r, v)
    return Vector(x_in, l_in, y, r, v, u, ref.xhat.copy(), ref.lhat.copy(), st,  # type: ignore[union-attr]
                  term_scales(ref.params, x_in, l_in, y, r, v, u))


def golden_vectors(params: StepParams, coef: Coefficients, n: int = 1000, seed: int = 0) -> list[Vector]:
    """Compute n golden vectors with the numpy reference.

    Parameters
    ----------
    params : StepParams
    coef : Coefficients
        Plant coefficients for the closed-loop part.
    n : int
        Number of vectors (>= 10).
    seed : int

    Returns
    -------
    list of Vector
    """
    if n < 10:
        raise ValueError(f"need at least 10 vectors, got {n}")
    n_fault = max(4, n // 50)
    n_rand = 2 * ((n * 2 // 5) // 2)
    n_trace = n - n_fault - n_rand
    out: list[Vector] = []
    ref = ReferenceController(params)
    Y, R, V = reference_closed_loop(params, coef, n_trace)
    ref.reset(CASE1_X0)
    for k in range(n_trace):
        out.append(_record(ref, Y[k], R[k], V[k]))
    for x0, seq in random_cases(n_rand // 2, seed):
        ref.reset(x0)
        for y, r, v in seq:
            out.append(_record(ref, y, r, v))
    rng = np.random.default_rng(seed + 1)
    bad = (math.nan, math.inf, -math.inf)
    for i in range(n_fault):
        ref.reset(rng.normal(size=4))
        ref.step(rng.normal(size=2), rng.normal(size=4), rng.normal(size=4))  # non-zero lhat
        y, r, v = rng.normal(size=2), rng.normal(size=4), rng.normal(size=4)
        target = (y, r, v)[i % 3]
        target[rng.integers(0, target.size)] = bad[i % 3]
        out.append(_record(ref, y, r, v))
    return out


def _lit(x: float) -> str:
    x = float(x)
    if math.isnan(x):
        return "TSG_R(NAN)"
    if math.isinf(x):
        return "TSG_R(INFINITY)" if x > 0 else "TSG_R(-INFINITY)"
    return f"TSG_R({x!r})"


def _arr(a: np.ndarray) -> str:
    return "{" + ", ".join(_lit(x) for x in a) + "}"


def vectors_c_source(vectors: list[Vector], header_name: str, design_name: str, design_sha256: str) -> str:
    """The C source ``tsg_vectors.c`` of a vector set.

    Parameters
    ----------
    vectors : list of Vector
    header_name : str
        File name of the gains header to include (e.g. ``paper_case1.h``).
    design_name, design_sha256 : str
        For the initializer macro and the report line.

    Returns
    -------
    str
    """
    up = design_name.upper()
    lines = [
        "/* Golden vectors autogenerated by tsgyro-rt from the numpy reference -- do not modify.",
        f" * design {design_name} (sha256 {design_sha256}), {len(vectors)} vectors. */",
        "#include <math.h>",
        "",
        f'#include "{header_name}"',
        '#include "tsg_vectors.h"',
        "",
        f"const tsg_params_t tsg_vector_params = TSG_{up}_PARAMS_INIT;",
        f'const char tsg_vector_design[] = "{design_name} ({design_sha256[:16]})";',
        f"const unsigned long tsg_vector_count = {len(vectors)}ul;",
        "const tsg_vector_t tsg_vectors[] = {",
    ]
    for t in vectors:
        fields = [_arr(t.xhat_in), _arr(t.lhat_in), _arr(t.y), _arr(t.r), _arr(t.v), _arr(t.u), _arr(t.xhat),
                  _arr(t.lhat), f"0x{t.status:04x}u", _arr(t.scale)]
        lines.append("  {" + ", ".join(fields) + "},")
    lines.append("};")
    return "\n".join(lines) + "\n"


def build_command(out_dir: Path, csrc: Path, exe: Path, cc: str = "cc", extra: tuple[str, ...] = ()) -> list[str]:
    """Compiler command that builds the replay program for a vector folder."""
    return [cc, "-std=c99", "-O2", "-ffp-contract=off", *extra, f"-I{csrc}", f"-I{csrc / 'host'}", f"-I{out_dir}",
            *(str(csrc / s) for s in VECTOR_SOURCES), str(out_dir / "tsg_vectors.c"), "-lm", "-o", str(exe)]


__all__ = ["VECTOR_SOURCES", "Vector", "term_scales", "golden_vectors", "vectors_c_source", "build_command"]
