"""Fast float ``|a|^alpha``, ``|a|^beta`` for the switching terms (``csrc/tsg_fastmath.c``).

The float step evaluates ``eta sig^alpha(s) + chi sig^beta(s)`` per state. With
libm that is two ``powf`` calls (~250 instructions each on a Cortex-M4F). The fast
path shares one log2 of ``|s|`` between both powers and does two exp2:

1. **log2.** ``|a| = 2^k m`` with ``m`` in ``[sqrt(1/2), sqrt(2))`` by integer
   operations on the bits (subnormal ``a`` is first scaled by ``2^23``, exactly);
   ``t = m - 1`` (exact, Sterbenz) and ``l = t P(t)``, ``P`` of degree 7 (8
   coefficients), minimax for the absolute error of ``log2(1 + t)``.
2. **p log2|a| without cancellation** (``p`` = alpha or beta). ``p = ph + pl`` with
   ``ph`` the 15 leading significant bits of ``p``; ``ph k`` and ``pl k`` are exact
   (``|k| <= 149`` has 8 bits), ``ph k`` is split into its nearest integer ``nh`` and
   the exact rest, and ``r = (ph k - nh) + (pl k + p l)`` is a float of magnitude
   <= 1.6 whose rounding error is a few ``2^-25``: the accuracy does not degrade with
   ``|log2 a|`` (a naive ``p * (k + l)`` would lose ``|p log2 a| 2^-24``, ~2e-5 near
   the bottom of the float range).
3. **exp2.** ``r = nr + f``, ``f`` in ``[-1/2, 1/2]`` by the round-to-nearest trick
   ``(r + 1.5 2^23) - 1.5 2^23`` (whose bits also give ``nr``), ``2^f = 1 + f Q(f)``
   with ``Q`` of degree 4 (5 coefficients), minimax for the relative error; the
   result is ``2^f 2^(nh + nr)``, built in the exponent bits, with one extra scaling
   for a subnormal result (rounded once) or an overflow (+inf).
4. **Large exponents.** The rounding trick (and the integer arithmetic on the bits) needs
   ``|ph k| < 2^22`` and ``|r| < 2^22``, which ``|p| < 2^14`` guarantees (one integer
   compare on the bits of ``p``). For a larger or non-finite ``p``: with ``k != 0``,
   ``|p (k + l)| >= 2^13`` and the result is +inf or 0 by the sign of ``p (k + l)`` (what
   the clamps of step 3 give wherever the trick is valid); with ``k = 0`` the exponent is
   ``r = p l``, computed as in step 3 while ``|r| < 2^22``, else +inf or 0; a NaN
   ``p (k + l)`` gives 1. Defined behaviour for every float ``p``.

All arithmetic is IEEE single precision in a fixed operation order, no FMA:
:func:`fast_pow2f` below replays it with numpy float32 and is bit-identical to the C
code (the test suite checks this on >= 1e6 arguments).

The coefficients come from :func:`derive_coefficients` (a Remez exchange in
float64, rounded to float32); :data:`LOG2_COEFS` and :data:`EXP2_COEFS` are the
committed values that ``csrc/tsg_fastmath.c`` spells with 9 significant digits,
and a test checks that all three agree. :func:`measure_error` measures the relative
error against the exact power and in ulps of the correctly rounded one;
:data:`REL_ERROR_BOUND` is the documented bound, and ``python -m
tsgyro_rt.fastmath`` prints the coefficients and the error sweep. The closed-loop
comparison (libm powers against the fast path in the SIL) is
:func:`tsgyro_rt.fastpow_loop.closed_loop_compare`, in the verification layer.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from .errors import TsgError


class FastMathError(TsgError):
    """The coefficient derivation failed, or an argument is outside the fast path's domain."""


#: Degree of the log2 polynomial ``t P(t)`` (``P`` has this many coefficients).
LOG2_TERMS = 8
#: Number of coefficients of ``Q`` in ``2^f = 1 + f Q(f)``.
EXP2_TERMS = 5

#: Committed float32 coefficients of ``P`` (lowest order first), as in csrc/tsg_fastmath.c.
LOG2_COEFS: tuple[float, ...] = (
    1.44269478, -0.721357167, 0.480939448, -0.360087216,
    0.286707461, -0.250069022, 0.236890391, -0.145744503,
)
#: Committed float32 coefficients of ``Q`` (lowest order first), as in csrc/tsg_fastmath.c.
EXP2_COEFS: tuple[float, ...] = (
    0.693147063, 0.240222156, 0.0555057004, 0.0096728811, 0.00133137999,
)

_LC = tuple(np.float32(c) for c in LOG2_COEFS)
_EC = tuple(np.float32(c) for c in EXP2_COEFS)

#: Documented bound of the relative error |fast - a^p| / a^p against the exact power, for
#: finite a != 0, 0 < p <= 2 and a normal exact result (>= FLT_MIN); see docs/verification.md.
REL_ERROR_BOUND = 4.0e-7
#: Documented bound in ulps of the correctly rounded float result, same domain.
ULP_BOUND = 8

_LN2 = math.log(2.0)
_SQRT2 = math.sqrt(2.0)
_MAGIC = np.float32(12582912.0)  # 1.5 * 2^23: (x + MAGIC) - MAGIC rounds x to an integer, |x| < 2^22
_MAGIC_BITS = 0x4B400000
_SPLIT_LIMIT = np.float32(2.0 ** 22)  # the magic rounding is valid (bits in range) for |x| below
_P_SMALL_BITS = 0x46800000  # bits of 2^14: a smaller |p| keeps tsg_fm_exp2() in range
_INF32 = np.float32(np.inf)
_F32 = np.float32


@dataclass(frozen=True)
class FastPowCoefficients:
    """Coefficients of the fast path and the minimax errors of their float64 originals.

    Attributes
    ----------
    log2 : tuple of float
        ``P`` in ``log2(1 + t) ~ t P(t)``, t in [sqrt(1/2) - 1, sqrt(2) - 1], float32 values.
    exp2 : tuple of float
        ``Q`` in ``2^f ~ 1 + f Q(f)``, f in [-1/2, 1/2], float32 values.
    log2_abs_error : float
        Minimax absolute error of ``t P(t)`` (float64 coefficients, exact arithmetic).
    exp2_rel_error : float
        Minimax relative error of ``1 + f Q(f)`` (float64 coefficients, exact arithmetic).
    """

    log2: tuple[float, ...]
    exp2: tuple[float, ...]
    log2_abs_error: float
    exp2_rel_error: float


def _remez(g: Callable[[np.ndarray], np.ndarray], w: Callable[[np.ndarray], np.ndarray], n: int,
           a: float, b: float, grid: int = 20001, iters: int = 60) -> tuple[np.ndarray, float]:
    """Minimax ``min_c max_x |w(x) (g(x) - sum_i c_i x^i)|`` over [a, b], n coefficients.

    Remez exchange on a dense grid; the weight may vanish at isolated points (it is
    ``|x|`` here, which turns the fit of ``g = F/x`` into the absolute or relative fit of
    ``F = x g``). Returns the coefficients and the grid maximum of the weighted error.
    """
    x = np.linspace(a, b, grid)
    k = np.arange(n + 1)
    ref = 0.5 * (a + b) - 0.5 * (b - a) * np.cos(np.pi * k / n)
    px = np.vander(x, n, increasing=True)
    wx, gx = w(x), g(x)
    best: tuple[np.ndarray, float] | None = None
    for _ in range(iters):
        m = np.zeros((n + 1, n + 1))
        m[:, :n] = np.vander(ref, n, increasing=True)
        m[:, n] = (-1.0) ** k / w(ref)
        sol = np.linalg.solve(m, g(ref))
        c, lev = sol[:n], abs(sol[n])
        err = wx * (gx - px @ c)
        mx = float(np.max(np.abs(err)))
        if best is None or mx < best[1]:
            best = (c, mx)
        sgn = np.sign(err)
        runs = np.split(np.arange(grid), np.flatnonzero(sgn[1:] != sgn[:-1]) + 1)
        pts = [int(r[np.argmax(np.abs(err[r]))]) for r in runs if sgn[r[0]] != 0]
        while len(pts) > n + 1:
            pts.pop(0 if abs(err[pts[0]]) < abs(err[pts[-1]]) else -1)
        if len(pts) < n + 1:
            raise FastMathError(f"Remez exchange lost the alternation ({len(pts)} < {n + 1} extrema)")
        ref = x[np.array(pts)]
        if mx - lev <= 1e-9 * mx:
            break
    assert best is not None
    return best


def _log2_over_t(t: np.ndarray) -> np.ndarray:
    safe = np.where(t == 0.0, 1.0, t)
    return np.where(t == 0.0, 1.0, np.log1p(t) / safe) / _LN2


def _expm1_over_f(f: np.ndarray) -> np.ndarray:
    safe = np.where(f == 0.0, 1.0, f)
    return np.where(f == 0.0, _LN2, np.expm1(f * _LN2) / safe)


def derive_coefficients(log2_terms: int = LOG2_TERMS, exp2_terms: int = EXP2_TERMS) -> FastPowCoefficients:
    """Derive the polynomial coefficients of the fast path (Remez, float64, rounded to float32).

    Parameters
    ----------
    log2_terms : int
        Coefficients of ``P`` (``t P(t)`` has degree ``log2_terms``).
    exp2_terms : int
        Coefficients of ``Q`` (``1 + f Q(f)`` has degree ``exp2_terms``).

    Returns
    -------
    FastPowCoefficients
    """
    lc, lerr = _remez(_log2_over_t, np.abs, log2_terms, 1.0 / _SQRT2 - 1.0, _SQRT2 - 1.0)
    ec, eerr = _remez(_expm1_over_f, lambda f: np.abs(f) * 2.0 ** -f, exp2_terms, -0.5, 0.5)
    return FastPowCoefficients(tuple(float(np.float32(c)) for c in lc), tuple(float(np.float32(c)) for c in ec),
                               lerr, eerr)


def c_literal(x: float) -> str:
    """A float32 value as a C float literal with 9 significant digits (round-trips exactly)."""
    s = f"{np.float32(x):.9g}"
    if "e" not in s and "." not in s:
        s += ".0"
    return s + "f"


# --------------------------------------------------------------------------------------
# bit-exact emulation of csrc/tsg_fastmath.c
# --------------------------------------------------------------------------------------

def _f(u: np.ndarray) -> np.ndarray:
    return np.asarray(u, dtype=np.uint32).view(np.float32)


def _u(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=np.float32).view(np.uint32)


def _scale(f: np.ndarray, n: np.ndarray, ec: Sequence[np.float32]) -> np.ndarray:
    """``2^f 2^n`` as tsg_fm_scale() computes it (arrays; n as int64)."""
    q = ec[-1]
    for c in ec[-2::-1]:
        q = c + f * q
    q = _F32(1.0) + f * q
    normal = (n > -127) & (n < 128)
    hi = np.minimum(n, 254)
    lo = np.maximum(n, -252)
    e_norm = np.where(normal, n + 127, 127)
    e_hi = np.where(n >= 128, hi, 127)          # 2^(n-127), then * 2^127
    e_lo = np.where(n <= -127, lo + 253, 127)   # 2^(n+126), then * 2^-126
    out_norm = q * _f((e_norm.astype(np.uint32)) << np.uint32(23))
    out_hi = (q * _f(e_hi.astype(np.uint32) << np.uint32(23))) * _F32(2.0 ** 127)
    out_lo = (q * _f(e_lo.astype(np.uint32) << np.uint32(23))) * _F32(2.0 ** -126)
    return np.where(normal, out_norm, np.where(n >= 128, out_hi, out_lo))


def _exp2_split(p: np.ndarray, kf: np.ndarray, lg: np.ndarray, ec: Sequence[np.float32]) -> np.ndarray:
    """``2^(p (k + l))`` as tsg_fm_exp2() (and tsg_fm_exp2_large()) compute it (arrays of float32)."""
    pbits = _u(p)
    ph = _f(pbits & np.uint32(0xFFFFFE00))
    pl = p - ph
    yh = ph * kf
    kh = yh + _MAGIC
    nh = kh - _MAGIC
    r = (yh - nh) + (pl * kf + p * lg)
    kr = r + _MAGIC
    f = r - (kr - _MAGIC)
    n = (_u(kh).astype(np.int64) - _MAGIC_BITS) + (_u(kr).astype(np.int64) - _MAGIC_BITS)
    small = (pbits & np.uint32(0x7FFFFFFF)) < np.uint32(_P_SMALL_BITS)
    out = _scale(f, n, ec)
    # tsg_fm_exp2_large(): |p| >= 2^14 or not finite
    y = p * (kf + lg)
    r0 = p * lg
    k0 = (kf == _F32(0.0)) & (r0 < _SPLIT_LIMIT) & (r0 > -_SPLIT_LIMIT)
    kr0 = r0 + _MAGIC
    f0 = r0 - (kr0 - _MAGIC)
    n0 = _u(kr0).astype(np.int64) - _MAGIC_BITS
    sat = np.where(y > _F32(0.0), _INF32, np.where(y < _F32(0.0), _F32(0.0), _F32(1.0)))
    large = np.where(k0, _scale(f0, n0, ec), sat)
    return np.where(small, out, large)


def fast_pow2f(a: np.ndarray | float, alpha: np.ndarray | float, beta: np.ndarray | float,
               log2_coefs: Sequence[float] = LOG2_COEFS,
               exp2_coefs: Sequence[float] = EXP2_COEFS) -> tuple[np.ndarray, np.ndarray]:
    """``|a|^alpha`` and ``|a|^beta`` exactly as ``tsg_fast_pow2f()`` computes them in float.

    Parameters
    ----------
    a, alpha, beta : float or array_like
        Rounded to float32 first, then broadcast against each other. The sign of ``a``
        is ignored; ``a = 0`` gives 0, ``|a| = inf`` gives inf, NaN gives NaN. The
        error bound holds for ``0 < p <= 2``.
    log2_coefs, exp2_coefs : sequence of float, optional
        Polynomial coefficients (default: the committed ones); for experiments only.

    Returns
    -------
    pa, pb : ndarray of float32
        Same shape as the broadcast arguments (0-d for scalars).
    """
    a32, al32, be32 = np.broadcast_arrays(np.asarray(a, dtype=np.float32), np.asarray(alpha, dtype=np.float32),
                                          np.asarray(beta, dtype=np.float32))
    lc = [_F32(c) for c in log2_coefs]
    ec = [_F32(c) for c in exp2_coefs]
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        ix = _u(a32) & np.uint32(0x7FFFFFFF)
        special = ix >= np.uint32(0x7F800000)
        zero = ix == 0
        sub = (ix < np.uint32(0x00800000)) & ~zero
        ix = np.where(sub, _u(_f(ix) * _F32(2.0 ** 23)), ix)
        w = ix + np.uint32(0x00CAFB0D)
        k = (w >> np.uint32(23)).astype(np.int64) - 128 - np.where(sub, 23, 0)
        m = _f((w & np.uint32(0x007FFFFF)) + np.uint32(0x3F3504F3))
        t = m - _F32(1.0)
        q = lc[-1]
        for c in lc[-2::-1]:
            q = c + t * q
        lg = t * q
        kf = k.astype(np.float32)
        pa = _exp2_split(al32, kf, lg, ec)
        pb = _exp2_split(be32, kf, lg, ec)
        passthru = _f(ix)
        pa = np.where(special, passthru, np.where(zero, _F32(0.0), pa)).astype(np.float32)
        pb = np.where(special, passthru, np.where(zero, _F32(0.0), pb)).astype(np.float32)
    return pa, pb


_PACK_F = struct.Struct("<f")
_PACK_I = struct.Struct("<I")


def _bits(x: np.float32) -> int:
    return int(_PACK_I.unpack(_PACK_F.pack(x))[0])


def _flt(u: int) -> np.float32:
    return np.float32(_PACK_F.unpack(_PACK_I.pack(u & 0xFFFFFFFF))[0])


def _scale_scalar(f: np.float32, n: int) -> np.float32:
    e1, e2, e3, e4, e5 = _EC
    q = e4 + f * e5
    q = e3 + f * q
    q = e2 + f * q
    q = e1 + f * q
    q = _F32(1.0) + f * q
    if -127 < n < 128:
        return q * _flt((n + 127) << 23)
    with np.errstate(over="ignore", under="ignore"):
        if n >= 128:
            return (q * _flt(min(n, 254) << 23)) * _F32(2.0 ** 127)
        return (q * _flt((max(n, -252) + 253) << 23)) * _F32(2.0 ** -126)


def _exp2_large_scalar(p: np.float32, kf: np.float32, lg: np.float32) -> np.float32:
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        y = p * (kf + lg)
        if kf == _F32(0.0):
            r = p * lg
            if -_SPLIT_LIMIT < r < _SPLIT_LIMIT:
                kr = r + _MAGIC
                return _scale_scalar(r - (kr - _MAGIC), _bits(kr) - _MAGIC_BITS)
    if y > _F32(0.0):
        return _INF32
    return _F32(0.0) if y < _F32(0.0) else _F32(1.0)


def _exp2_split_scalar(p: np.float32, kf: np.float32, lg: np.float32) -> np.float32:
    pbits = _bits(p)
    if (pbits & 0x7FFFFFFF) >= _P_SMALL_BITS:
        return _exp2_large_scalar(p, kf, lg)
    ph = _flt(pbits & 0xFFFFFE00)
    pl = p - ph
    yh = ph * kf
    kh = yh + _MAGIC
    nh = kh - _MAGIC
    r = (yh - nh) + (pl * kf + p * lg)
    kr = r + _MAGIC
    f = r - (kr - _MAGIC)
    return _scale_scalar(f, (_bits(kh) - _MAGIC_BITS) + (_bits(kr) - _MAGIC_BITS))


def fast_pow2f_scalar(a: float, alpha: float, beta: float) -> tuple[np.float32, np.float32]:
    """:func:`fast_pow2f` for one argument triple (same bits, ~10x faster than 0-d arrays).

    Uses the committed coefficients. Parameters and results as in :func:`fast_pow2f`.
    """
    ix = int(np.float32(a).view(np.uint32)) & 0x7FFFFFFF
    if ix >= 0x7F800000:  # inf, NaN: the exact bits (a round trip through a double would quiet a NaN)
        out = np.uint32(ix).view(np.float32)
        return out, out
    kadj = 0
    if ix < 0x00800000:
        if ix == 0:
            return _F32(0.0), _F32(0.0)
        ix = _bits(_flt(ix) * _F32(2.0 ** 23))
        kadj = 23
    w = ix + 0x00CAFB0D
    k = (w >> 23) - 128 - kadj
    t = _flt((w & 0x007FFFFF) + 0x3F3504F3) - _F32(1.0)
    l0, l1, l2, l3, l4, l5, l6, l7 = _LC
    q = l6 + t * l7
    q = l5 + t * q
    q = l4 + t * q
    q = l3 + t * q
    q = l2 + t * q
    q = l1 + t * q
    q = l0 + t * q
    lg = t * q
    kf = np.float32(k)
    return _exp2_split_scalar(np.float32(alpha), kf, lg), _exp2_split_scalar(np.float32(beta), kf, lg)


# --------------------------------------------------------------------------------------
# error measurement
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ErrorStats:
    """Error of the fast path on a set of arguments (normal exact results only).

    Attributes
    ----------
    count : int
        Arguments with a normal exact result that were measured.
    max_rel : float
        Largest |fast - exact| / exact, exact = a^p in float64.
    max_ulp : int
        Largest distance in ulps to the correctly rounded float (float64 power rounded).
    worst_a, worst_p : float
        Arguments of ``max_rel``.
    """

    count: int
    max_rel: float
    max_ulp: int
    worst_a: float
    worst_p: float


def measure_error(a: np.ndarray, p: np.ndarray, which: str = "alpha") -> ErrorStats:
    """Relative error and ulps of the fast ``|a|^p`` against float64 ``**``.

    Parameters
    ----------
    a, p : array_like
        Arguments (rounded to float32, broadcast).
    which : {"alpha", "beta"}
        Pass ``p`` as the alpha or as the beta argument (the other one gets 1.5 or 0.5).

    Returns
    -------
    ErrorStats
    """
    a32, p32 = np.broadcast_arrays(np.asarray(a, dtype=np.float32), np.asarray(p, dtype=np.float32))
    if which == "alpha":
        got = fast_pow2f(a32, p32, np.float32(1.5))[0]
    elif which == "beta":
        got = fast_pow2f(a32, np.float32(0.5), p32)[1]
    else:
        raise FastMathError(f"which must be 'alpha' or 'beta', got {which!r}")
    with np.errstate(over="ignore", under="ignore"):
        exact = np.abs(a32.astype(np.float64)) ** p32.astype(np.float64)
    keep = (exact >= float(np.finfo(np.float32).tiny)) & (exact <= float(np.finfo(np.float32).max))
    if not np.any(keep):
        return ErrorStats(0, 0.0, 0, math.nan, math.nan)
    ex, g = exact[keep], got[keep]
    rel = np.abs(g.astype(np.float64) - ex) / ex
    cr = ex.astype(np.float32)
    ulp = np.abs(_u(g).astype(np.int64) - _u(cr).astype(np.int64))
    i = int(np.argmax(rel))
    return ErrorStats(int(ex.size), float(rel[i]), int(ulp.max()), float(a32[keep][i]), float(p32[keep][i]))


def mantissa_sweep(exponents: Sequence[int], step: int = 1) -> np.ndarray:
    """All float32 values ``2^e m`` (every ``step``-th of the 2^23 mantissas) for the given e."""
    mant = np.arange(0, 1 << 23, step, dtype=np.uint32)
    return np.concatenate([_f(np.uint32((e + 127) << 23) + mant) for e in exponents])


#: Exponents of the documented sweep (``a`` in [2^e, 2^(e+1)), all mantissas).
SWEEP_EXPONENTS = (-126, -100, -64, -20, -1, 0, 19, 100, 127)
#: Exponents alpha and beta of the documented sweep (paper exponents and the ends of the ranges).
SWEEP_ALPHAS = (1e-3, 0.25, 0.5, 0.75, 0.8, 0.875, 0.9999999)
SWEEP_BETAS = (1.0000001, 1.25, 1.4, 1.5, 1.75, 1.9999999, 2.0)


def main() -> None:  # pragma: no cover - report printer
    """Print the derived coefficients (C literals) and the error sweep."""
    import sys

    co = derive_coefficients()
    print(f"log2: t P(t), {len(co.log2)} coefficients, minimax abs error {co.log2_abs_error:.3g}")
    print("  " + ", ".join(c_literal(c) for c in co.log2))
    print(f"exp2: 1 + f Q(f), {len(co.exp2)} coefficients, minimax rel error {co.exp2_rel_error:.3g}")
    print("  " + ", ".join(c_literal(c) for c in co.exp2))
    if co.log2 != tuple(float(np.float32(c)) for c in LOG2_COEFS) or co.exp2 != tuple(
            float(np.float32(c)) for c in EXP2_COEFS):
        print("WARNING: differs from the committed LOG2_COEFS/EXP2_COEFS", file=sys.stderr)
    step = int(sys.argv[1]) if len(sys.argv) > 1 else 1
    print(f"error sweep: a = every {step}. of the 2^23 mantissas of 2^e, e in {SWEEP_EXPONENTS}"
          " (normal exact results only)")
    for which, ps in (("alpha", SWEEP_ALPHAS), ("beta", SWEEP_BETAS)):
        for p in ps:
            stats = [measure_error(mantissa_sweep((e,), step), np.float32(p), which) for e in SWEEP_EXPONENTS]
            stats = [st for st in stats if st.count]
            worst = max(stats, key=lambda st: st.max_rel)
            print(f"  a^{which:5s} p = {p:<10.8g} {sum(st.count for st in stats):>9d} values  max rel "
                  f"{worst.max_rel:.3g} (a = {worst.worst_a:.9g})  max {max(st.max_ulp for st in stats)} ulp",
                  flush=True)
    print("closed loop with the fast powers: python -m tsgyro_rt.fastpow_loop")


__all__ = ["FastMathError", "LOG2_TERMS", "EXP2_TERMS", "LOG2_COEFS", "EXP2_COEFS", "REL_ERROR_BOUND", "ULP_BOUND",
           "FastPowCoefficients", "derive_coefficients", "c_literal", "fast_pow2f", "fast_pow2f_scalar",
           "ErrorStats", "measure_error", "mantissa_sweep", "SWEEP_EXPONENTS", "SWEEP_ALPHAS", "SWEEP_BETAS",
           "main"]


if __name__ == "__main__":  # pragma: no cover
    main()
