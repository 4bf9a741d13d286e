"""cffi build definitions of the C core (used by setup.py and at run time).

At install time ``setup.py`` builds two extension modules from ``csrc/``:
``tsgyro_rt._tsg_double`` and ``tsgyro_rt._tsg_float`` (``-DTSG_USE_FLOAT``).
At run time :func:`compile_with_header` builds the same sources together with an
exported gains header, cached by content hash, so that SIL runs and benchmarks
execute exactly what firmware compiles.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import re
import sys
from pathlib import Path
from types import ModuleType

from cffi import FFI

#: The C sources of the core and of the host helpers.
CSRC = Path(__file__).resolve().parents[2] / "csrc"
CORE_SOURCES = ("tsg_ctrl.c", "tsg_fastmath.c", "host/tsg_host.c", "host/tsg_sil.c", "host/tsg_bench.c",
                "host/tsg_fastmath_host.c")
CORE_HEADERS = ("tsg_ctrl.h", "tsg_math.h", "tsg_fastmath.h", "host/tsg_host.h", "host/tsg_sil.h", "host/tsg_bench.h",
                "host/tsg_clock.h", "host/tsg_fastmath_host.h")
#: Compile flags: ISO C99 and no FMA contraction (bit-exact against the reference).
CFLAGS = ["-std=c99", "-O2", "-ffp-contract=off"]
PRECISIONS = ("double", "float")

_CDEF = """
typedef {real} tsg_real_t;
typedef uint32_t tsg_status_t;
#define TSG_NX 4
#define TSG_NY 2
#define TSG_NU 4
#define TSG_NR 4
#define TSG_STATUS_OK ...
#define TSG_STATUS_CLAMP_X ...
#define TSG_STATUS_CLAMP_Y ...
#define TSG_STATUS_SATURATED ...
#define TSG_STATUS_ERR_INPUT ...
#define TSG_STATUS_ERR_NUMERIC ...
#define TSG_STATUS_ERR_ARG ...
#define TSG_STATUS_ERR_MASK ...
typedef struct {{
    tsg_real_t A[4][4][4];
    tsg_real_t L[4][4][2];
    tsg_real_t inv_xmax2;
    tsg_real_t inv_ymax2;
    tsg_real_t eta[4];
    tsg_real_t chi[4];
    tsg_real_t alpha[4];
    tsg_real_t beta[4];
    tsg_real_t ad;
    tsg_real_t bd;
    tsg_real_t h;
    tsg_real_t u_max[4];
}} tsg_params_t;
typedef struct {{
    const tsg_params_t *params;
    tsg_real_t xhat[4];
    tsg_real_t lhat[2];
    ...;  /* the blend plan (tsg_plan_t): laid out by the C compiler, not used from Python */
}} tsg_instance_t;
tsg_status_t tsg_init(tsg_instance_t *inst, const tsg_params_t *params);
tsg_status_t tsg_reset(tsg_instance_t *inst, const tsg_real_t xhat0[4]);
tsg_status_t tsg_step(tsg_instance_t *inst, const tsg_real_t y[2], const tsg_real_t r[4],
                      const tsg_real_t v[4], tsg_real_t u[4]);
tsg_status_t tsg_host_run(tsg_instance_t *inst, size_t n, const tsg_real_t *y, const tsg_real_t *r,
                          const tsg_real_t *v, tsg_real_t *u, tsg_real_t *xhat, tsg_real_t *lhat,
                          tsg_status_t *status);
typedef struct {{
    double a1, a2, b1, b2, c1, c2, d1, d2, e1, e2;
}} tsg_plant_coef_t;
typedef struct {{
    tsg_plant_coef_t coef;
    double h;
    int substeps;
    int delay;
    double quant;
    double act_max[4];
    int hold_on_error;
}} tsg_sil_config_t;
typedef struct {{
    double X[4];
    double u_prev[4];
    double u_valid[4];
    int64_t step_ns_sum;
    int64_t plant_ns_sum;
    int64_t loop_ns_sum;
}} tsg_sil_state_t;
int tsg_sil_run(tsg_instance_t *inst, const tsg_sil_config_t *cfg, tsg_sil_state_t *st, size_t n,
                const tsg_real_t *r, const tsg_real_t *v, const double *noise, const double *dist,
                double *y_out, double *x_out, double *xhat_out, double *lhat_out, double *u_out, double *ua_out,
                uint32_t *status, int64_t *step_ns);
typedef struct {{
    uint64_t steps;
    uint64_t final_start;
    double band[8];
    double budget_ns;
    double e_first[8];
    double e_last[8];
    double e_min[8];
    double e_max[8];
    double e_absmax[8];
    uint32_t e_nan[8];
    int64_t last_out[8];
    double tail_min[8];
    double tail_max[8];
    double fin_min[8];
    double fin_max[8];
    uint32_t fin_nan[8];
    uint64_t est_rows;
    double est_sq[4];
    double est_max[4];
    double de_sq[2];
    double de_max[2];
    uint32_t de_nan[2];
    double u_sq[4];
    double u_tv[4];
    double u_max[4];
    double u_prev[4];
    uint32_t u_nan[4];
    uint64_t deadline_misses;
    uint64_t status_bits[32];
    int64_t ns_max;
    uint64_t ns_over;
}} tsg_metrics_t;
int tsg_metrics_init(tsg_metrics_t *m, uint64_t final_start, const double band[8], double budget_ns);
int tsg_metrics_update(tsg_metrics_t *m, size_t n, const double *r, const double *x, const double *xhat,
                       const double *d, size_t d_stride, const double *lhat, const double *u,
                       const uint32_t *status, const int64_t *step_ns, uint64_t *hist, size_t hist_bins);
void tsg_plant_rhs(const tsg_plant_coef_t *c, const double X[4], const double u[4], const double d[2],
                   double dX[4]);
void tsg_fast_pow2f(float a, float alpha, float beta, float *pa, float *pb);
void tsg_fast_pow2f_n(size_t n, const float *a, const float *alpha, const float *beta, float *pa, float *pb);
tsg_status_t tsg_bench_steps(tsg_instance_t *inst, const tsg_real_t xhat0[4], size_t n_trace,
                             const tsg_real_t *y, const tsg_real_t *r, const tsg_real_t *v, size_t warmup,
                             size_t n, int64_t *ns);
void tsg_bench_clock(size_t n, int64_t *ns);
int64_t tsg_bench_loop(tsg_instance_t *inst, const tsg_real_t xhat0[4], size_t n_trace, const tsg_real_t *y,
                       const tsg_real_t *r, const tsg_real_t *v, size_t n);
{extra}
"""

_HEADER_CDEF = "const tsg_params_t *tsg_header_params(void);"
_GUARD_RE = re.compile(r"^#define\s+TSG_([A-Z0-9_]+)_PARAMS_INIT\b", re.MULTILINE)


def make_ffi(precision: str, module_name: str, header: Path | None = None,
             relative_to: Path | None = None, fast_pow: bool = False, step: Path | None = None) -> FFI:
    """An FFI builder for the core in one precision, optionally with a gains header.

    Parameters
    ----------
    precision : {"double", "float"}
    module_name : str
        Name of the extension module to build.
    header : Path, optional
        Generated gains header; the module then exports ``tsg_header_params()``.
    relative_to : Path, optional
        Write source paths relative to this folder (setuptools wants relative paths).
    fast_pow : bool
        Build with ``-DTSG_FAST_POW`` (the fast float powers of csrc/tsg_fastmath.c).
    step : Path, optional
        Design-specialized step file (``tsgyro-rt synth --step``; needs ``header``):
        compiled in with ``-DTSG_SPECIALIZED_STEP`` in place of the generic ``tsg_step``.

    Returns
    -------
    cffi.FFI
    """
    if step is not None and header is None:
        raise ValueError(f"{step}: a specialized step needs the gains header of its design")
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    ffi = FFI()
    ffi.cdef(_CDEF.format(real=precision, extra=_HEADER_CDEF if header else ""))
    src = ('#include "tsg_ctrl.h"\n#include "tsg_fastmath.h"\n#include "host/tsg_host.h"\n'
           '#include "host/tsg_sil.h"\n#include "host/tsg_bench.h"\n#include "host/tsg_fastmath_host.h"\n')
    if header is not None:
        text = header.read_text(encoding="utf-8")
        m = _GUARD_RE.search(text)
        if m is None:
            raise ValueError(f"{header}: no TSG_<NAME>_PARAMS_INIT macro; is it a tsgyro-rt gains header?")
        src += (f'#include "{header.name}"\n'
                f"static const tsg_params_t tsg_header_params_obj = TSG_{m.group(1)}_PARAMS_INIT;\n"
                "const tsg_params_t *tsg_header_params(void) { return &tsg_header_params_obj; }\n")
    base = CSRC if relative_to is None else Path(os.path.relpath(CSRC, relative_to))
    include_dirs = [str(base)] + ([str(header.resolve().parent)] if header is not None else [])
    ffi.set_source(
        module_name, src,
        sources=[str(base / s) for s in CORE_SOURCES] + ([str(step.resolve())] if step is not None else []),
        include_dirs=include_dirs,
        define_macros=([("TSG_USE_FLOAT", "1")] if precision == "float" else [])
        + ([("TSG_FAST_POW", "1")] if fast_pow else [])
        + ([("TSG_SPECIALIZED_STEP", "1")] if step is not None else []),
        extra_compile_args=CFLAGS,
        libraries=["m"],
    )
    return ffi


def ffi_double() -> FFI:
    """Install-time builder of ``tsgyro_rt._tsg_double`` (called by setup.py)."""
    return make_ffi("double", "tsgyro_rt._tsg_double", relative_to=Path.cwd())


def ffi_float() -> FFI:
    """Install-time builder of ``tsgyro_rt._tsg_float`` (called by setup.py)."""
    return make_ffi("float", "tsgyro_rt._tsg_float", relative_to=Path.cwd())


def ffi_double_fastpow() -> FFI:
    """Install-time builder of ``tsgyro_rt._tsg_double_fastpow`` (-DTSG_FAST_POW; for the equivalence tests)."""
    return make_ffi("double", "tsgyro_rt._tsg_double_fastpow", relative_to=Path.cwd(), fast_pow=True)


def ffi_float_fastpow() -> FFI:
    """Install-time builder of ``tsgyro_rt._tsg_float_fastpow`` (-DTSG_FAST_POW: the float firmware build)."""
    return make_ffi("float", "tsgyro_rt._tsg_float_fastpow", relative_to=Path.cwd(), fast_pow=True)


def module_name(precision: str, fast_pow: bool = False) -> str:
    """Name of the install-time module of a build variant, e.g. ``tsgyro_rt._tsg_float_fastpow``."""
    return f"tsgyro_rt._tsg_{precision}{'_fastpow' if fast_pow else ''}"


def cache_dir() -> Path:
    """Where run-time builds are cached: ``$TSGYRO_RT_CACHE`` or ``~/.cache/tsgyro-rt``."""
    env = os.environ.get("TSGYRO_RT_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "tsgyro-rt"


def _build_key(precision: str, header: Path, fast_pow: bool = False, step: Path | None = None) -> str:
    h = hashlib.sha256()
    for part in (precision, "fast_pow" if fast_pow else "libm", " ".join(CFLAGS), sys.version, sys.platform):
        h.update(part.encode())
    for name in CORE_SOURCES + CORE_HEADERS:
        h.update((CSRC / name).read_bytes())
    h.update(header.read_bytes())
    if step is not None:
        h.update(b"step")
        h.update(step.read_bytes())
    return h.hexdigest()[:20]


def compile_with_header(header: str | Path, precision: str = "double", fast_pow: bool = False,
                        step: str | Path | None = None) -> ModuleType:
    """Compile the core with a gains header (cached by content hash) and import it.

    Parameters
    ----------
    header : str or Path
        A header written by ``tsgyro-rt synth --header``.
    precision : {"double", "float"}
    fast_pow : bool
        Build with ``-DTSG_FAST_POW``.
    step : str or Path, optional
        Design-specialized step file of the same design (``tsgyro-rt synth --step``),
        compiled in place of the generic ``tsg_step``.

    Returns
    -------
    module
        The cffi extension module (attributes ``ffi`` and ``lib``); ``lib`` has
        ``tsg_header_params()`` besides the core functions.
    """
    from .errors import BuildError

    header = Path(header).resolve()
    if not header.is_file():
        raise BuildError(f"{header}: header file not found")
    step = Path(step).resolve() if step is not None else None
    if step is not None and not step.is_file():
        raise BuildError(f"{step}: step file not found")
    if not (CSRC / "tsg_ctrl.c").is_file():
        raise BuildError(f"C sources not found in {CSRC}; install tsgyro-rt from its source tree (pip install -e .)")
    key = _build_key(precision, header, fast_pow, step)
    name = f"_tsg_hdr_{precision}{'_fastpow' if fast_pow else ''}{'_step' if step else ''}_{key}"
    if name in sys.modules:
        return sys.modules[name]
    out = cache_dir() / name
    out.mkdir(parents=True, exist_ok=True)
    found = [p for p in out.glob(f"{name}*.so")] + [p for p in out.glob(f"{name}*.pyd")]
    if not found:
        try:
            ffi = make_ffi(precision, name, header=header, fast_pow=fast_pow, step=step)
        except ValueError as exc:
            raise BuildError(str(exc)) from None
        try:
            path = ffi.compile(tmpdir=str(out), verbose=False)
        except Exception as exc:  # cffi raises distutils/setuptools errors of several kinds
            what = f"{header}" + (f" and {step}" if step is not None else "")
            raise BuildError(f"{what}: compiling the core with this header failed: {exc}") from None
        found = [Path(path)]
    spec = importlib.util.spec_from_file_location(name, found[0])
    if spec is None or spec.loader is None:  # pragma: no cover
        raise BuildError(f"cannot load {found[0]}")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    sys.modules[name] = mod
    return mod
