"""Fast float |a|^alpha, |a|^beta (csrc/tsg_fastmath.c): coefficients, bit identity, bound, closed loop."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from conftest import CSRC
from tsgyro_rt import fastmath as fm

F32 = np.finfo(np.float32)
#: float rounding of the argument |s| -> (float)|s| adds p 2^-24 <= 2^-23 to the relative error of |s|^p,
#: and the float results are exact in double: the relative error of the powers the fast step uses.
E_EFF = fm.REL_ERROR_BOUND + 2.0 ** -23


def _c_module(precision: str = "float"):
    if precision == "float":
        from tsgyro_rt import _tsg_float as mod
    else:
        from tsgyro_rt import _tsg_double as mod
    return mod


def c_pow2f(a: np.ndarray, alpha: np.ndarray, beta: np.ndarray, precision: str = "float"):
    """The compiled tsg_fast_pow2f() over arrays (via the host batch driver)."""
    mod = _c_module(precision)
    a, alpha, beta = (np.ascontiguousarray(x, dtype=np.float32) for x in np.broadcast_arrays(a, alpha, beta))
    pa = np.empty_like(a)
    pb = np.empty_like(a)

    def ptr(x):
        return mod.ffi.cast("float *", x.ctypes.data)

    mod.lib.tsg_fast_pow2f_n(a.size, ptr(a), ptr(alpha), ptr(beta), ptr(pa), ptr(pb))
    return pa, pb


def _bits(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=np.float32).view(np.uint32)


# --------------------------------------------------------------------------------------
# coefficients
# --------------------------------------------------------------------------------------

def _c_coefficients() -> tuple[list[str], list[str]]:
    text = (CSRC / "tsg_fastmath.c").read_text(encoding="utf-8")
    lg = re.findall(r"^#define TSG_FM_L(\d) (\S+)$", text, re.MULTILINE)
    ex = re.findall(r"^#define TSG_FM_E(\d) (\S+)$", text, re.MULTILINE)
    assert [int(i) for i, _ in lg] == list(range(len(lg)))
    assert [int(i) for i, _ in ex] == list(range(1, len(ex) + 1))
    def bare(v: str) -> str:  # negative literals are parenthesized (MISRA / bugprone-macro-parentheses)
        return v[1:-1] if v.startswith("(") and v.endswith(")") else v

    return [bare(v) for _, v in lg], [bare(v) for _, v in ex]


def test_committed_coefficients_are_the_derived_ones():
    co = fm.derive_coefficients()
    assert len(co.log2) == fm.LOG2_TERMS and len(co.exp2) == fm.EXP2_TERMS
    assert co.log2 == tuple(float(np.float32(c)) for c in fm.LOG2_COEFS)
    assert co.exp2 == tuple(float(np.float32(c)) for c in fm.EXP2_COEFS)
    # the float64 minimax errors the degrees were chosen for
    assert co.log2_abs_error < 6e-8
    assert co.exp2_rel_error < 1.5e-7


def test_c_source_spells_the_committed_coefficients():
    lg, ex = _c_coefficients()
    assert lg == [fm.c_literal(c) for c in fm.LOG2_COEFS]
    assert ex == [fm.c_literal(c) for c in fm.EXP2_COEFS]
    for lit, c in zip(lg + ex, fm.LOG2_COEFS + fm.EXP2_COEFS):  # 9 digits read back the exact float
        assert np.float32(float(lit[:-1])) == np.float32(c)


# --------------------------------------------------------------------------------------
# C vs numpy emulation, bit for bit
# --------------------------------------------------------------------------------------

def _edge_arguments() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a = np.array([0.0, -0.0, F32.smallest_subnormal, 2 * F32.smallest_subnormal, 1e-40, F32.tiny * (1 - 2 ** -23),
                  F32.tiny, 2 * F32.tiny, 1e-30, 1e-15, 1e-7, 0.5, 0.70710677, 0.70710683, 1 - 2 ** -24, 1.0,
                  1 + 2 ** -23, 1.4142135, 1.4142137, 2.0, 16.0, 1e6, 1e30, 1e38, F32.max, -1e-3, -7.5,
                  np.inf, -np.inf, np.nan], dtype=np.float32)
    ps = np.array([2 ** -24, 1e-3, 0.25, 0.5, 0.75, 0.8, 0.875, 1 - 2 ** -24, 1.0, 1 + 2 ** -23, 1.25, 1.4, 1.5,
                   1.75, 2 - 2 ** -23, 2.0], dtype=np.float32)
    A, P, Q = np.meshgrid(a, ps, ps, indexing="ij")
    return A.ravel(), P.ravel(), Q.ravel()


def _random_arguments(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    q = n // 4
    # any float bits (NaN payloads, negatives, subnormals, huge) with the step's exponent ranges
    a_bits = rng.integers(0, 2 ** 32, q, dtype=np.uint64).astype(np.uint32).view(np.float32)
    # |a| log-uniform over the whole float range, subnormals included
    a_log = (2.0 ** rng.uniform(-149, 128, q)).astype(np.float32)
    # the step's range, alpha near 0 and 1, beta near 1 and 2
    a_step = (10.0 ** rng.uniform(-38, 6, 2 * q)).astype(np.float32)
    a = np.concatenate([a_bits, a_log, a_step])
    m = a.size - 2 * q
    alpha = np.concatenate([rng.uniform(0, 1, 2 * q), 1 - 10.0 ** rng.uniform(-7.3, -1, m // 2),
                            10.0 ** rng.uniform(-7, -1, m - m // 2)]).astype(np.float32)
    beta = np.concatenate([rng.uniform(1, 2, 2 * q), 1 + 10.0 ** rng.uniform(-7, -1, m // 2),
                           2 - 10.0 ** rng.uniform(-7, -1, m - m // 2)]).astype(np.float32)
    beta = np.minimum(beta, np.float32(2.0))
    return a, rng.permutation(alpha), rng.permutation(beta)


@pytest.mark.parametrize("precision", ["float", "double"])
def test_c_and_numpy_emulation_are_bit_identical(precision):
    a, al, be = _random_arguments(1_000_000, seed=6)
    ea, eb, ee = _edge_arguments()
    a, al, be = np.concatenate([a, ea]), np.concatenate([al, eb]), np.concatenate([be, ee])
    ca, cb = c_pow2f(a, al, be, precision)
    pa, pb = fm.fast_pow2f(a, al, be)
    bad = np.flatnonzero((_bits(ca) != _bits(pa)) | (_bits(cb) != _bits(pb)))
    assert bad.size == 0, [(a[i], al[i], be[i], ca[i], pa[i], cb[i], pb[i]) for i in bad[:5]]


def test_scalar_emulation_is_the_array_emulation():
    a, al, be = _random_arguments(8000, seed=7)
    ea, eb, ee = _edge_arguments()
    a, al, be = np.concatenate([a, ea[::7]]), np.concatenate([al, eb[::7]]), np.concatenate([be, ee[::7]])
    pa, pb = fm.fast_pow2f(a, al, be)
    sc = [fm.fast_pow2f_scalar(a[i], al[i], be[i]) for i in range(a.size)]
    assert np.array_equal(_bits(pa), _bits([x for x, _ in sc]))
    assert np.array_equal(_bits(pb), _bits([y for _, y in sc]))


def test_perturbed_coefficient_breaks_bit_identity():
    """The emulation really replays the C polynomial: one coefficient 1 ulp off changes results."""
    a, al, be = _random_arguments(20000, seed=8)
    ca, cb = c_pow2f(a, al, be)
    lc = list(fm.LOG2_COEFS)
    lc[3] = float(np.nextafter(np.float32(lc[3]), np.float32(0)))
    pa, pb = fm.fast_pow2f(a, al, be, log2_coefs=lc)
    assert np.count_nonzero(_bits(ca) != _bits(pa)) > 0


# --------------------------------------------------------------------------------------
# special values
# --------------------------------------------------------------------------------------

def test_special_values():
    ca, cb = c_pow2f(np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 1e30, 1e38, F32.max], np.float32),
                     np.float32(0.75), np.float32(1.5))
    assert list(ca[:2]) == [0, 0] and list(cb[:2]) == [0, 0]
    assert np.all(np.isposinf(ca[2:4])) and np.all(np.isposinf(cb[2:4]))
    assert np.isnan(ca[4]) and np.isnan(cb[4])
    assert np.isposinf(cb[5]) and np.isposinf(cb[6]) and np.isposinf(cb[7])  # overflow -> +inf, not garbage
    assert ca[5] == pytest.approx(1e30 ** 0.75, rel=fm.REL_ERROR_BOUND)
    assert np.isposinf(c_pow2f(np.float32(1e20), np.float32(0.5), np.float32(2.0))[1])
    # exact where the exact result is a power of two: 1^p, 16^0.75 = 8, (2^-20)^1.5 = 2^-30, (2^-140)^0.5
    ca, cb = c_pow2f(np.array([1.0, 16.0, 2.0 ** -20, 2.0 ** -140], np.float32), np.float32(0.75), np.float32(1.5))
    assert list(ca[:2]) == [1.0, 8.0] and list(cb[:3]) == [1.0, 64.0, 2.0 ** -30]
    assert c_pow2f(np.float32(2.0 ** -140), np.float32(0.5), np.float32(1.5))[0] == np.float32(2.0 ** -70)
    # the sign of a is ignored
    a = np.float32(0.3)
    assert np.array_equal(_bits(c_pow2f(-a, 0.8, 1.4)), _bits(c_pow2f(a, 0.8, 1.4)))
    # a subnormal argument is as accurate as a normal one
    sub = np.array([F32.smallest_subnormal, 3e-42, 1e-39], np.float32)
    got = c_pow2f(sub, np.float32(0.75), np.float32(1.5))[0].astype(np.float64)
    want = sub.astype(np.float64) ** np.float64(np.float32(0.75))
    assert np.all(np.abs(got - want) <= fm.REL_ERROR_BOUND * want)
    # underflow: subnormal or 0, within one subnormal ulp of the exact value
    a = np.array([2.0 ** -70, 1e-21, 1e-25, 1e-30, 2.0 ** -126], np.float32)
    got = c_pow2f(a, np.float32(0.5), np.float32(1.9))[1].astype(np.float64)
    want = a.astype(np.float64) ** np.float64(np.float32(1.9))
    assert np.all(np.abs(got - want) <= F32.smallest_subnormal * (1 + 1e-6) + fm.REL_ERROR_BOUND * want)
    assert got[-1] == 0.0 and got[-2] == 0.0


# --------------------------------------------------------------------------------------
# error bound
# --------------------------------------------------------------------------------------

def _bound_sample(seed: int = 9) -> np.ndarray:
    rng = np.random.default_rng(seed)
    a_log = (2.0 ** rng.uniform(-149, 128, 300_000)).astype(np.float32)
    # every 8th mantissa of the binade [1/2, 1) (the worst mantissas sit near sqrt(1/2))
    return np.concatenate([a_log, fm.mantissa_sweep((-1,), step=8)])


@pytest.mark.parametrize("which,ps", [("alpha", (1e-3, 0.75, 0.8, 0.875, 1 - 2 ** -24)),
                                      ("beta", (1 + 2 ** -23, 1.25, 1.4, 1.5, 2.0))])
def test_relative_error_bound(which, ps):
    a = _bound_sample()
    for p in ps:
        st = fm.measure_error(a, np.float32(p), which)
        assert st.count > 0.6 * a.size
        assert st.max_rel <= fm.REL_ERROR_BOUND, (p, st)
        assert st.max_ulp <= fm.ULP_BOUND, (p, st)


def test_bound_test_catches_a_wrong_polynomial():
    """A coefficient off by 1e-4 relative (or a polynomial one degree short) violates the bound."""
    a = _bound_sample()
    lc = list(fm.LOG2_COEFS)
    lc[2] *= 1 + 1e-4
    got = fm.fast_pow2f(a, np.float32(0.75), np.float32(1.5), log2_coefs=lc)[0].astype(np.float64)
    want = a.astype(np.float64) ** 0.75
    assert np.max(np.abs(got - want) / want) > fm.REL_ERROR_BOUND
    got = fm.fast_pow2f(a, np.float32(0.75), np.float32(1.5), exp2_coefs=fm.EXP2_COEFS[:-1])[0].astype(np.float64)
    assert np.max(np.abs(got - want) / want) > fm.REL_ERROR_BOUND


# --------------------------------------------------------------------------------------
# closed loop: exact vs fast switching powers
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("precision,floor", [("float", 1e-6), ("double", 1e-12)])
def test_closed_loop_unchanged_within_the_bound(precision, floor):
    """SIL, paper case 1, 0.3 model time, float core: the fast powers leave settling time and error bands unchanged.

    Tolerances from the bound E = REL_ERROR_BOUND + 2^-23 (the fast path's error plus the
    rounding of |s| to float):

    - the powers are eta |s|^alpha (1 + e1), chi |s|^beta (1 + e2) with |e| <= E: the discrete law
      s_(k+1) = s_k - h g(s_k) runs with gains scaled by (1 + e), so the time to reach the band
      changes by at most T E / (1 - E), plus one step for the band crossing on the step grid;
    - the switching term's perturbation dg_k, |dg_k| <= E |g_k|, enters the observer and the plant
      alike (B = I), so to first order it moves X_r - X as it moves s, by at most
      sum_k h |dg_k| <= E sum_k h |g_k| = E sum_k |s_(k+1) - s_k| (the exact run's s variation);
      a factor 2 covers the second-order coupling through the observer gains and the plant's
      cubic springs.
    """
    from tsgyro_rt.fastpow_loop import closed_loop_compare

    c = closed_loop_compare("paper_case1", 0.3, precision)
    h = c.h
    assert c.t_e1_exact is not None and c.t_e1_fast is not None and abs(c.t_e1_exact - 0.0936) < 5e-4
    assert abs(c.t_e1_fast - c.t_e1_exact) <= c.t_e1_exact * E_EFF / (1 - E_EFF) + h * (1 + 1e-9)
    tol = 2.0 * E_EFF * c.s_variation
    assert np.all(np.abs(c.err_band_fast - c.err_band_exact) <= tol), (c.err_band_fast - c.err_band_exact, tol)
    assert np.all(c.max_dx <= tol), (c.max_dx, tol)
    assert np.all(np.abs(c.s_final_fast - c.s_final_exact) <= tol)
    # the settled states stay at the discrete law's chattering level (float: the float resolution)
    assert c.s_final_fast[0] < floor and c.s_final_fast[2] < floor


# --------------------------------------------------------------------------------------
# large exponents: defined behaviour for every float exponent, saturation, emulation
# --------------------------------------------------------------------------------------

LARGE_P = np.array([16384.0, 28000.0, 28150.0, 3e4, 1e5, 3e6, 1e7, 1e30, F32.max, np.inf, np.nan, -1e5, -1e30],
                   dtype=np.float32)


def _large_exponent_arguments() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(11)
    a = np.concatenate([rng.integers(0, 2 ** 32, 4000, dtype=np.uint64).astype(np.uint32).view(np.float32),
                        (1 + rng.uniform(-1e-3, 1e-3, 2000)).astype(np.float32),
                        np.array([1.0, -1.0, 1 + 2 ** -23, 1 - 2 ** -24, 2.0, 0.5, 0.0, F32.smallest_subnormal],
                                 np.float32)])
    A, P = np.meshgrid(a, LARGE_P, indexing="ij")
    return A.ravel(), np.full(A.size, np.float32(0.75)), P.ravel()


@pytest.mark.parametrize("precision", ["float", "double"])
def test_large_exponents_c_and_emulation_bit_identical(precision):
    """Exponents from 2^14 to FLT_MAX, inf and NaN: the C code and both emulations agree bit for bit."""
    a, al, be = _large_exponent_arguments()
    ca, cb = c_pow2f(a, be, al, precision)  # the large exponent as alpha ...
    pa, pb = fm.fast_pow2f(a, be, al)
    assert np.array_equal(_bits(ca), _bits(pa)) and np.array_equal(_bits(cb), _bits(pb))
    ca, cb = c_pow2f(a, al, be, precision)  # ... and as beta
    pa, pb = fm.fast_pow2f(a, al, be)
    bad = np.flatnonzero(_bits(cb) != _bits(pb))
    assert bad.size == 0, [(a[i], be[i], cb[i], pb[i]) for i in bad[:5]]
    sc = [fm.fast_pow2f_scalar(a[i], al[i], be[i])[1] for i in range(0, a.size, 13)]
    assert np.array_equal(_bits(sc), _bits(pb[::13]))


def test_huge_exponents_saturate():
    """|a|^p for p >= 1e30 is 0 or +inf (1 for |a| = 1); an exponent past the split range is not garbage."""
    a, al, be = _large_exponent_arguments()
    pb = fm.fast_pow2f(a, al, be)[1]
    keep = (be >= 1e30) & np.isfinite(a) & (a != 0)
    got, aa = pb[keep], np.abs(a[keep])
    assert np.all(np.where(aa > 1, np.isposinf(got), np.where(aa < 1, got == 0, got == 1))), got
    # negative huge exponents: the reciprocal saturation
    keep = (be <= -1e30) & np.isfinite(a) & (a != 0)
    got, aa = pb[keep], np.abs(a[keep])
    assert np.all(np.where(aa > 1, got == 0, np.where(aa < 1, np.isposinf(got), got == 1)))
    # p = 1e5 (UBSan reported signed overflow here): right where the result is finite, 0 or inf beyond
    st = fm.measure_error(a[(be == 1e5) & np.isfinite(a)], np.float32(1e5), "beta")
    assert st.count > 100 and st.max_rel < 5e-5, st


@pytest.mark.parametrize("p,bound", [(4.0, 4e-7), (10.0, 1e-6), (100.0, 1e-5), (1e3, 8e-5), (1e5, 8e-5)])
def test_error_beyond_the_documented_exponent_range(p, bound):
    """For p > 2 the error grows: measured <= ~8e-8 p up to p = 1000, <= 5e-5 beyond (docs/verification.md)."""
    rng = np.random.default_rng(12)
    a = np.concatenate([(2.0 ** rng.uniform(-149, 128, 100_000)).astype(np.float32),
                        (1 + rng.uniform(-1e-3, 1e-3, 100_000)).astype(np.float32),
                        fm.mantissa_sweep((-1, 0), step=256)])
    st = fm.measure_error(a, np.float32(p), "beta")
    assert st.count > 10_000 and st.max_rel <= bound, st


@pytest.mark.parametrize("cc", ["clang", "gcc"])
@pytest.mark.parametrize("precision", ["float", "double"])
def test_large_exponents_are_defined_behaviour_under_ubsan(tmp_path, cc, precision):
    """-fsanitize=undefined: tsg_fast_pow2f with exponents up to FLT_MAX and the TSG_FAST_POW step with
    beta = 1e5, 1e30 (and 1e300 in double) run without a report (signed overflow before the fix)."""
    import shutil
    import subprocess

    from conftest import GAINS, ROOT

    if shutil.which(cc) is None:
        pytest.fail(f"{cc} is not installed; `make test` installs it")
    exe = tmp_path / "ub"
    flags = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-g", "-O1", "-ffp-contract=off", "-fsanitize=undefined",
             "-fno-sanitize-recover=all", "-DTSG_FAST_POW", *(["-DTSG_USE_FLOAT"] if precision == "float" else [])]
    subprocess.run([cc, *flags, f"-I{CSRC}", f"-I{GAINS}", str(ROOT / "tests" / "c" / "tsg_fastpow_ub.c"),
                    str(CSRC / "tsg_ctrl.c"), str(CSRC / "tsg_fastmath.c"), "-lm", "-o", str(exe)], check=True)
    p = subprocess.run([str(exe)], capture_output=True, text=True)
    assert p.returncode == 0 and "runtime error" not in p.stderr, p.stdout + p.stderr
    assert re.fullmatch(r"\d+ passed, 0 failed", p.stdout.strip().splitlines()[-1]), p.stdout
