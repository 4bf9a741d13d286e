"""cffi build definitions of the C core (used by setup.py and at run time).

At install time ``setup.py`` builds two extension modules from ``csrc/``:
``tsgyro_rt._tsg_double`` and ``tsgyro_rt._tsg_float`` (``-DTSG_USE_FLOAT``).
At run time :func:`compile_with_header` builds the same sources together with an
exported gains header, cached by content hash (:mod:`tsgyro_rt._cache`), so that SIL
runs and benchmarks execute exactly what firmware compiles.

setup.py executes this file outside the package (cffi's ``cffi_modules``): the module
level imports nothing of the package; run-time functions import it when called.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import os
import re
import shutil
import sys
from pathlib import Path
from types import ModuleType
from typing import Any, Callable

from cffi import FFI

#: The C sources of the core and of the host helpers (relative to :func:`tsgyro_rt.resources.csrc_dir`).
CORE_SOURCES = ("tsg_ctrl.c", "tsg_fastmath.c", "host/tsg_host.c", "host/tsg_sil.c", "host/tsg_bench.c",
                "host/tsg_fastmath_host.c", "host/tsg_rng.c")
CORE_HEADERS = ("tsg_ctrl.h", "tsg_checks.h", "tsg_math.h", "tsg_fastmath.h", "host/tsg_host.h", "host/tsg_sil.h",
                "host/tsg_bench.h", "host/tsg_clock.h", "host/tsg_fastmath_host.h", "host/tsg_rng.h")
#: Compile flags: ISO C99 and no FMA contraction (bit-exact against the reference); sqrt without errno
#: (its arguments are never negative; the loops of ``tsg_step_lanes`` vectorize only then).
CFLAGS = ["-std=c99", "-O2", "-ffp-contract=off", "-fno-math-errno"]
PRECISIONS = ("double", "float")

_CDEF = """
typedef {real} tsg_real_t;
typedef uint32_t tsg_status_t;
#define TSG_NX 4
#define TSG_NY 2
#define TSG_NU 4
#define TSG_NU_MAX 4
#define TSG_NR 4
#define TSG_ACTUATION_PAPER ...
#define TSG_ACTUATION_FORCE ...
#define TSG_DOB_PAPER ...
#define TSG_DOB_AUGMENTED ...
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
    uint32_t actuation;
    tsg_real_t lam[2];
    uint32_t dob_method;
    tsg_real_t M[4][2][2];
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
typedef uint32_t (*tsg_sil_step_fn)(void *ctx, tsg_instance_t *inst, const tsg_real_t y[2],
                                    const tsg_real_t r[4], const tsg_real_t v[4], tsg_real_t u[4]);
typedef void (*tsg_sil_lanes_fn)(tsg_instance_t *const inst[], const tsg_real_t y[][2], const tsg_real_t r[4],
                                 const tsg_real_t v[4], tsg_real_t u[][4], uint32_t st[]);
typedef struct {{
    tsg_plant_coef_t coef;
    double h;
    int substeps;
    int delay;
    double quant;
    double act_max[4];
    int hold_on_error;
    int plant_input;
    tsg_sil_step_fn step;
    void *step_ctx;
    tsg_sil_lanes_fn step_lanes;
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
    uint64_t timed;
}} tsg_metrics_t;
int tsg_metrics_init(tsg_metrics_t *m, uint64_t final_start, const double band[8], double budget_ns);
int tsg_metrics_update(tsg_metrics_t *m, size_t n, const double *r, const double *x, const double *xhat,
                       const double *d, size_t d_stride, const double *lhat, const double *u,
                       const uint32_t *status, const int64_t *step_ns, uint64_t *hist, size_t hist_bins);
#define TSG_RNG_SENSOR ...
#define TSG_RNG_DISTURBANCE ...
typedef struct {{
    uint64_t s[4];
}} tsg_rng_t;
void tsg_rng_seed(tsg_rng_t *g, uint64_t seed, uint64_t domain);
uint64_t tsg_rng_next(tsg_rng_t *g);
double tsg_rng_normal(tsg_rng_t *g);
void tsg_rng_normal2(tsg_rng_t *g, double z[2]);
void tsg_rng_normals(tsg_rng_t *g, size_t n, double *out);
#define TSG_SIL_LANES ...
#define TSG_SIL_MAX_TERMS ...
#define TSG_SIL_DIST_SINE ...
#define TSG_SIL_DIST_STEP ...
typedef struct {{
    double ref_amp[2];
    double ref_freq[2];
    int rate_analytic;
    int n_terms;
    int kind[16];
    double amp[16][2];
    double freq[16][2];
    double phase[16][2];
    double time[16];
    const uint64_t *nan_steps;
    size_t n_nan;
}} tsg_sil_signals_t;
typedef struct {{
    size_t n_inst;
    size_t stride;
    size_t n_noise;
    tsg_instance_t *const *inst;
    const double *coef;
    double *X;
    double *u_prev;
    double *u_valid;
    double *pin;
    const double *sens_rms;
    tsg_rng_t *sens_rng;
    const double *ou_rms;
    const double *ou_a;
    const double *ou_b;
    double *ou_z;
    tsg_rng_t *ou_rng;
    tsg_metrics_t *const *metrics;
    uint64_t *const *hist;
    size_t hist_bins;
    tsg_metrics_t *const *sigma;
    double lam[2];
    int lean;
    uint64_t after_start;
    double *after_max;
    uint32_t *after_nan;
    uint64_t timing_every;
    uint64_t k;
    size_t nan_pos;
    int started;
    double r_next[4];
    double d_next[2];
    int64_t step_ns_sum;
    int64_t plant_ns_sum;
    uint64_t timed_steps;
    int64_t loop_ns_sum;
}} tsg_sil_batch_t;
typedef struct {{
    double *y;
    double *x;
    double *xhat;
    double *lhat;
    double *u;
    double *ua;
    double *r;
    double *v;
    double *d;
    uint32_t *status;
    int64_t *step_ns;
}} tsg_sil_trace_t;
int tsg_sil_batch_run(const tsg_sil_config_t *cfg, const tsg_sil_signals_t *sig, tsg_sil_batch_t *b, size_t n,
                      const tsg_sil_trace_t *tr);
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
_LANES_CDEF = """
void tsg_step_lanes(tsg_instance_t *const inst[], const tsg_real_t y[][2], const tsg_real_t r[4],
                    const tsg_real_t v[4], tsg_real_t u[][4], uint32_t st[]);"""


#: File name of the copy of a gains header in a run-time build folder: the generated
#: source includes this name, so the user's file may have any name.
HEADER_COPY = "tsg_design_gains.h"
_INCLUDE_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.+-]*$")


def make_ffi(precision: str, module_name: str, header: Path | None = None,
             relative_to: Path | None = None, fast_pow: bool = False, step: Path | None = None,
             csrc: Path | None = None, header_copy: Path | None = None, lanes: Path | None = None) -> FFI:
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
    csrc : Path, optional
        Folder of the C sources (default :func:`tsgyro_rt.resources.csrc_dir`).
    header_copy : Path, optional
        A copy of ``header`` under a plain file name (letters, digits, ``_.+-``), e.g.
        :data:`HEADER_COPY` in the build folder: the generated source includes the copy,
        so ``header`` itself may have any name. Default: ``header``, whose name must then
        be plain.
    lanes : Path, optional
        The step over the lanes of the batched loop (:func:`tsgyro_rt.codegen.lanes_source`
        of the step's constants; with ``step``): compiled in, the module then exports
        ``tsg_step_lanes()``.

    Returns
    -------
    cffi.FFI

    Raises
    ------
    ValueError
        Unknown precision, a step without a header, a header without the
        ``TSG_<NAME>_PARAMS_INIT`` macro, or an included file name that a C
        ``#include`` cannot spell.
    """
    if step is not None and header is None:
        raise ValueError(f"{step}: a specialized step needs the gains header of its design")
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    if csrc is None:
        from .resources import csrc_dir

        csrc = csrc_dir()
    ffi = FFI()
    if lanes is not None and step is None:
        raise ValueError(f"{lanes}: the step over lanes goes with the specialized step it is made of")
    ffi.cdef(_CDEF.format(real=precision, extra=(_HEADER_CDEF if header else "") + (_LANES_CDEF if lanes else "")))
    src = ('#include "tsg_ctrl.h"\n#include "tsg_fastmath.h"\n#include "host/tsg_host.h"\n'
           '#include "host/tsg_sil.h"\n#include "host/tsg_bench.h"\n#include "host/tsg_fastmath_host.h"\n')
    base = csrc if relative_to is None else Path(os.path.relpath(csrc, relative_to))
    include_dirs = [str(base)]
    if header is not None:
        from .errors import TsgError
        from .export import read_header

        try:
            macro_name = read_header(header).name
        except TsgError as exc:
            raise ValueError(str(exc)) from None
        included = header if header_copy is None else header_copy
        if not _INCLUDE_NAME_RE.match(included.name):
            raise ValueError(f"{included}: a file name that #include cannot spell; build from a copy under a "
                             f"plain name (letters, digits, _.+-)")
        src += (f'#include "{included.name}"\n'
                f"static const tsg_params_t tsg_header_params_obj = TSG_{macro_name}_PARAMS_INIT;\n"
                "const tsg_params_t *tsg_header_params(void) { return &tsg_header_params_obj; }\n")
        include_dirs.append(str(included.resolve().parent))
    ffi.set_source(
        module_name, src,
        sources=[str(base / s) for s in CORE_SOURCES] + ([str(step.resolve())] if step is not None else [])
        + ([str(lanes.resolve())] if lanes is not None else []),
        include_dirs=include_dirs,
        define_macros=([("TSG_USE_FLOAT", "1")] if precision == "float" else [])
        + ([("TSG_FAST_POW", "1")] if fast_pow else [])
        + ([("TSG_SPECIALIZED_STEP", "1")] if step is not None else []),
        extra_compile_args=CFLAGS,
        libraries=["m"],
    )
    return ffi


# The install-time builders run from the project root (setup.py): the sources are ./csrc.

def ffi_double() -> FFI:
    """Install-time builder of ``tsgyro_rt._tsg_double`` (called by setup.py)."""
    return make_ffi("double", "tsgyro_rt._tsg_double", relative_to=Path.cwd(), csrc=Path.cwd() / "csrc")


def ffi_float() -> FFI:
    """Install-time builder of ``tsgyro_rt._tsg_float`` (called by setup.py)."""
    return make_ffi("float", "tsgyro_rt._tsg_float", relative_to=Path.cwd(), csrc=Path.cwd() / "csrc")


def ffi_double_fastpow() -> FFI:
    """Install-time builder of ``tsgyro_rt._tsg_double_fastpow`` (-DTSG_FAST_POW; for the equivalence tests)."""
    return make_ffi("double", "tsgyro_rt._tsg_double_fastpow", relative_to=Path.cwd(), fast_pow=True,
                    csrc=Path.cwd() / "csrc")


def ffi_float_fastpow() -> FFI:
    """Install-time builder of ``tsgyro_rt._tsg_float_fastpow`` (-DTSG_FAST_POW: the float firmware build)."""
    return make_ffi("float", "tsgyro_rt._tsg_float_fastpow", relative_to=Path.cwd(), fast_pow=True,
                    csrc=Path.cwd() / "csrc")


def module_name(precision: str, fast_pow: bool = False) -> str:
    """Name of the install-time module of a build variant, e.g. ``tsgyro_rt._tsg_float_fastpow``."""
    return f"tsgyro_rt._tsg_{precision}{'_fastpow' if fast_pow else ''}"


def _build_key(precision: str, header: bytes, fast_pow: bool, step: bytes | None, csrc: Path,
               lanes: bytes | None = None) -> str:
    """Content hash of a run-time build: options, interpreter, every core source, the header, the step and
    what writes the step over lanes (:func:`_lanes_generator`)."""
    h = hashlib.sha256()
    for part in (precision, "fast_pow" if fast_pow else "libm", " ".join(CFLAGS), sys.version, sys.platform):
        h.update(part.encode())
    for name in CORE_SOURCES + CORE_HEADERS:
        h.update((csrc / name).read_bytes())
    h.update(header)
    if step is not None:
        h.update(b"step")
        h.update(step)
    if lanes is not None:
        h.update(b"lanes")
        h.update(lanes)
    return h.hexdigest()[:20]


def _module_file(entry: Path, name: str) -> Path | None:
    """The extension module ``name`` in a cache entry, if there is one."""
    suffixes = tuple(importlib.machinery.EXTENSION_SUFFIXES)
    found = sorted(p for p in entry.iterdir() if p.name.startswith(name + ".") and p.name.endswith(suffixes))
    return found[0] if found else None


#: File name of the step over lanes in a run-time build folder (written there, compiled in).
LANES_FILE = "tsg_step_lanes.c"


def _lanes_generator() -> bytes:
    """What the step over lanes is made by, for the build key: the sources of the modules that write it
    (its text is a function of them and of the header, which the key holds too; writing it takes
    longer than hashing them, and a chunk of a campaign asks for its build)."""
    from . import codegen, export, params, reference

    return b"".join(Path(m.__file__).read_bytes() for m in (codegen, export, params, reference))


def _lanes_text(header: Path, step: Path) -> str | None:
    """The source of ``tsg_step_lanes()`` for a step file that is what the current generator writes for the
    header's constants (its banner aside), else None.

    The step over lanes is written from the header's constants by the same generator, so it has the
    bits of that generator's step: a step file edited by hand, or written by another version of the
    generator, gets none (the batched loop then steps one instance at a time), and so does a header
    that ``read_header`` cannot read (the C build may still accept it).
    """
    from .codegen import lanes_source, step_source
    from .errors import TsgError
    from .export import read_header

    try:
        params = read_header(header).params
        code = step.read_text(encoding="utf-8")
    except (TsgError, OSError, UnicodeDecodeError):
        return None
    if _code_of(code) != _code_of(step_source(params, "lanes_check")):
        return None
    return lanes_source(params)


def _code_of(step_text: str) -> str:
    """A generated step file without its banner (the first comment, which names files and versions)."""
    return step_text.split("*/", 1)[-1]


def compile_with_header(header: str | Path, precision: str = "double", fast_pow: bool = False,
                        step: str | Path | None = None) -> ModuleType:
    """Compile the core with a gains header (cached by content hash) and import it.

    The build is an entry of the run-time cache (:func:`tsgyro_rt._cache.cached_entry`):
    built once under a lock when several processes ask at the same time, renamed into
    place when complete, and verified (size and sha256 of its files) before it is loaded;
    a damaged entry is rebuilt. The header is compiled from a copy in the build folder,
    so its file name may contain any character.

    Parameters
    ----------
    header : str or Path
        A header written by ``tsgyro-rt synth --header``.
    precision : {"double", "float"}
    fast_pow : bool
        Build with ``-DTSG_FAST_POW``.
    step : str or Path, optional
        Design-specialized step file of the same design (``tsgyro-rt synth --step``),
        compiled in place of the generic ``tsg_step``, and with it ``tsg_step_lanes()``
        (:func:`tsgyro_rt.codegen.lanes_source` of the header's constants), the step over
        the lanes of the batched loop, when the step file is what the generator writes
        for those constants (:func:`_lanes_text`).

    Returns
    -------
    module
        The cffi extension module (attributes ``ffi`` and ``lib``); ``lib`` has
        ``tsg_header_params()`` besides the core functions (and ``tsg_step_lanes()`` with
        a generated ``step``).

    Raises
    ------
    BuildError
        A missing header or step file, a file that is not a gains header, missing C
        sources, or a failed compilation.
    """
    from .errors import BuildError
    from .resources import csrc_dir

    header = Path(header).resolve()
    if not header.is_file():
        raise BuildError(f"{header}: header file not found")
    step = Path(step).resolve() if step is not None else None
    if step is not None and not step.is_file():
        raise BuildError(f"{step}: step file not found")
    csrc = csrc_dir()
    header_bytes = header.read_bytes()
    key = _build_key(precision, header_bytes, fast_pow, step.read_bytes() if step is not None else None, csrc,
                     _lanes_generator() if step is not None else None)
    name = f"_tsg_hdr_{precision}{'_fastpow' if fast_pow else ''}{'_step' if step else ''}_{key}"
    if name in sys.modules:
        return sys.modules[name]

    def build(folder: Path) -> None:
        copy = folder / HEADER_COPY
        copy.write_bytes(header_bytes)
        lanes_file = None
        lanes = _lanes_text(header, step) if step is not None else None
        if lanes is not None:
            lanes_file = folder / LANES_FILE
            lanes_file.write_text(lanes, encoding="utf-8")
        try:
            ffi = make_ffi(precision, name, header=header, fast_pow=fast_pow, step=step, csrc=csrc,
                           header_copy=copy, lanes=lanes_file)
        except ValueError as exc:
            raise BuildError(str(exc)) from None
        what = f"{header}" + (f" and {step}" if step is not None else "")
        compile_ffi(ffi, folder, f"{what}: compiling the core with this header failed", BuildError)

    return load_cached_module(name, build, BuildError)


def compile_ffi(ffi: Any, folder: Path, failed: str, error: type[Exception]) -> None:
    """Compile a configured cffi builder into ``folder`` and keep only the module and its C source.

    Parameters
    ----------
    ffi : cffi.FFI
        With ``cdef`` and ``set_source`` done.
    folder : Path
        The (private) build folder of a cache entry.
    failed : str
        Start of the error message (the compiler's first line and its output follow).
    error : exception class
        Raised when the compilation fails (a TsgError subclass).
    """
    from ._capture import captured_output

    try:
        with captured_output() as out:  # the compiler's messages go into the error, not the terminal
            ffi.compile(tmpdir=str(folder), verbose=False)
    except Exception as exc:  # cffi raises distutils/setuptools errors of several kinds
        detail = out.text.strip()
        raise error(f"{failed}: {str(exc).splitlines()[0]}" + (f"\n{detail}" if detail else "")) from None
    for p in folder.iterdir():  # keep the module and its sources; drop the objects
        if p.is_dir():
            shutil.rmtree(p)
        elif p.suffix in (".o", ".obj"):
            p.unlink()


def load_cached_module(name: str, build: Callable[[Path], None], error: type[Exception]) -> ModuleType:
    """The extension module ``name``: built by ``build(folder)`` into its run-time cache entry
    (:func:`tsgyro_rt._cache.cached_entry`) unless it is there, then imported (once a process).

    Raises
    ------
    error
        A cache entry without the module.
    """
    from ._cache import cache_dir, cached_entry

    if name in sys.modules:
        return sys.modules[name]
    entry = cached_entry(cache_dir() / name, build)
    path = _module_file(entry, name)
    if path is None:
        raise error(f"{entry}: cache entry without the extension module {name}; delete the folder")
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:  # pragma: no cover
        raise error(f"cannot load {path}")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    sys.modules[name] = mod
    return mod
