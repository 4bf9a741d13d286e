"""Python API of the compiled C step: :class:`Controller`.

A controller is built from step constants (:class:`~tsgyro_rt.params.StepParams`,
e.g. from a design) and runs in the install-time extension modules, or from a
generated gains header, in which case the core is compiled together with that
header (cached), exactly as firmware would compile it.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from .errors import BuildError, TsgError
from .params import FIELDS, SHAPES, StepParams, check_params, input_count, real_array, real_vector

STATUS_NAMES = {
    0x0001: "CLAMP_X", 0x0002: "CLAMP_Y", 0x0004: "SATURATED",
    0x0100: "ERR_INPUT", 0x0200: "ERR_NUMERIC", 0x0400: "ERR_ARG",
}


def status_text(status: int) -> str:
    """Names of the bits set in a step status, e.g. ``"CLAMP_X|SATURATED"`` (``"OK"`` for 0)."""
    names = [n for b, n in STATUS_NAMES.items() if status & b]
    unknown = status & ~sum(STATUS_NAMES)
    if unknown:
        names.append(f"0x{unknown:x}")
    return "|".join(names) if names else "OK"


class StepError(TsgError):
    """A step returned an error status (only raised with ``raise_on_error=True``)."""

    def __init__(self, status: int, index: int | None = None) -> None:
        where = f" at step {index}" if index is not None else ""
        super().__init__(f"control step failed{where}: status 0x{status:04x} ({status_text(status)})")
        self.status = status
        self.index = index


def _np_dtype(precision: str) -> type:
    return np.float64 if precision == "double" else np.float32


def core_module(precision: str = "double", fast_pow: bool = False) -> ModuleType:
    """The install-time extension module of the core for a precision (and ``-DTSG_FAST_POW``)."""
    from ._build import module_name

    if precision not in ("double", "float"):
        raise ValueError(f"precision must be 'double' or 'float', got {precision!r}")
    try:
        return importlib.import_module(module_name(precision, fast_pow))
    except ImportError as exc:  # pragma: no cover - only without an install
        raise BuildError(f"the compiled core is missing ({exc}); install the package with "
                         "'pip install -e .' (make test does this)") from None


def params_from_struct(ffi: Any, p: Any) -> StepParams:
    """Read a ``tsg_params_t`` (e.g. from a compiled header) back into StepParams."""
    vals: dict[str, Any] = {}
    for name in FIELDS:
        v = getattr(p, name)
        if isinstance(v, (int, float)):
            vals[name] = float(v)
        else:
            t = ffi.typeof(v)
            n = ffi.sizeof(t) // ffi.sizeof("tsg_real_t")
            flat = np.frombuffer(ffi.buffer(v), dtype=np.float64 if ffi.sizeof("tsg_real_t") == 8 else np.float32,
                                 count=n).astype(float)
            shape = {"A": (4, 4, 4), "L": (4, 4, 2)}.get(name, (n,))
            vals[name] = flat.reshape(shape).copy()
    vals["actuation"] = int(p.actuation)
    vals["lam"] = np.array([float(p.lam[0]), float(p.lam[1])])
    vals["dob_method"] = int(p.dob_method)
    vals["M"] = np.array([[[float(p.M[i][j][k]) for k in range(2)] for j in range(2)] for i in range(4)])
    return StepParams(**vals)


class _Holder:
    """A no-op destructor for ``ffi.gc`` that holds ``owners``: the cdata ``ffi.gc`` returns keeps them alive.

    Parameters
    ----------
    *owners
        The objects the C side points to (a ``tsg_params_t``, its compiled module).
    """

    def __init__(self, *owners: Any) -> None:
        self.owners = owners

    def __call__(self, cdata: Any) -> None:
        """Nothing to free: the cdata was allocated by ``ffi.new``."""


def held_by(ffi: Any, cdata: Any, *owners: Any) -> Any:
    """``cdata`` (a pointer) as a cdata that keeps ``owners`` alive for as long as it lives (``ffi.gc``).

    For a pointer handed to C that points into objects Python owns (a struct field, a
    hook's context): whoever keeps the returned cdata keeps what it points to.

    Parameters
    ----------
    ffi : cffi.FFI
    cdata : cdata pointer
    *owners
        The objects the pointer points into.

    Returns
    -------
    cdata
        The same pointer.
    """
    return ffi.gc(cdata, _Holder(*owners))


@dataclass(frozen=True)
class Binding:
    """The compiled C library behind a :class:`Controller`, for harnesses that call it directly.

    The SIL loop, the benchmarks and the tests call C functions of the same module
    (``tsg_sil_run``, ``tsg_bench_steps``, ...) on the controller's own instance.

    Attributes
    ----------
    ffi : cffi.FFI
        The module's FFI (``ffi.new``, ``ffi.cast``, ``ffi.from_buffer``).
    lib : object
        The module's C functions and macros (``lib.tsg_step``, ``lib.TSG_STATUS_ERR_ARG``, ...).
    instance : cdata ``tsg_instance_t *``
        The controller's instance (its state is the controller's). It points to ``params``
        (``inst->params``) and keeps them alive, with the compiled module: a caller may keep
        the instance alone. A pointer derived from it (``instance + 0``, ``ffi.cast``) does
        not: keep the instance itself.
    params : cdata ``tsg_params_t *``
        The parameters bound to the instance (kept alive by the controller and by ``instance``).
    dtype : type
        ``numpy.float64`` or ``numpy.float32``: the numpy type of ``tsg_real_t``.
    """

    ffi: Any
    lib: Any
    instance: Any
    params: Any
    dtype: type


@dataclass(frozen=True)
class RunResult:
    """Outputs of :meth:`Controller.run`: one row per step."""

    u: np.ndarray       #: (n, nu) control inputs (nu = 4 in paper mode, 2 in force mode)
    xhat: np.ndarray    #: (n, 4) state estimate after each step
    lhat: np.ndarray    #: (n, 2) disturbance estimate after each step
    status: np.ndarray  #: (n,) uint32 status of each step


class Controller:
    """One instance of the compiled C control law.

    Parameters
    ----------
    params : StepParams
        Step constants (see :func:`tsgyro_rt.params.from_synthesis`).
    precision : {"double", "float"}
        Which build of the core runs the step.
    raise_on_error : bool
        If True, :meth:`step` raises :class:`StepError` on an error status;
        by default the status is returned and u is zero (state unchanged).
    fast_pow : bool
        Use the build with ``-DTSG_FAST_POW`` (fast float powers; in double only for tests).

    Examples
    --------
    >>> ctl = Controller.from_design_file("gains/paper_case1.toml")   # doctest: +SKIP
    >>> u, status = ctl.step([0.005, 0.015], r, v)                    # doctest: +SKIP
    """

    def __init__(self, params: StepParams, precision: str = "double", raise_on_error: bool = False,
                 fast_pow: bool = False,
                 _module: ModuleType | None = None, _struct: Any = None) -> None:
        self._mod = _module if _module is not None else core_module(precision, fast_pow)
        self.precision = precision
        self.fast_pow = fast_pow
        self.raise_on_error = raise_on_error
        self._dtype = _np_dtype(precision)
        ffi = self._mod.ffi
        self._ffi = ffi
        if _struct is None:
            check_params(params)
            _struct = ffi.new("tsg_params_t *")
            for name in FIELDS:
                v = real_array(getattr(params, name), f"StepParams.{name}", SHAPES[name])
                if SHAPES[name]:
                    buf: np.ndarray = np.ascontiguousarray(v, dtype=self._dtype)
                    ffi.memmove(getattr(_struct, name), buf.tobytes(), buf.nbytes)
                else:
                    setattr(_struct, name, float(v))
            _struct.actuation = int(params.actuation)
            for j in range(2):
                _struct.lam[j] = float(params.lam[j])
            _struct.dob_method = int(params.dob_method)
            mg = np.ascontiguousarray(real_array(params.M, "StepParams.M", SHAPES["M"]), dtype=self._dtype)
            ffi.memmove(_struct.M, mg.tobytes(), mg.nbytes)
        self._params_struct = _struct  # keeps the C parameters alive
        self.step_file: Path | None = None  #: the specialized step compiled in (from_header), or None
        self.params = params
        self.nu = input_count(params)  #: inputs the step writes: 4 (paper mode) or 2 (force mode)
        # tsg_init stores the address of the parameters in the instance (inst->params): whoever holds the
        # instance cdata (Binding.instance, a closure) must hold the parameters and the module too
        self._inst = held_by(ffi, ffi.new("tsg_instance_t *"), _struct, self._mod)
        st = self._mod.lib.tsg_init(self._inst, _struct)
        if st != 0:
            raise TsgError(f"invalid controller parameters (tsg_init status 0x{st:04x}): "
                           "check alpha in (0,1), beta > 1, 0 <= ad <= 1, h > 0, u_max >= 0, all finite, "
                           "actuation 0 or 1, lam > 0 in force mode, dob_method 0 or 1")
        self._y = ffi.new("tsg_real_t[2]")
        self._r = ffi.new("tsg_real_t[4]")
        self._v = ffi.new("tsg_real_t[4]")
        self._u = ffi.new("tsg_real_t[4]")

    @classmethod
    def from_design_file(cls, path: str | Path, precision: str = "double", **kw: Any) -> "Controller":
        """Synthesize (and verify) a design file, then build a controller of it."""
        from .design import load_design
        from .params import from_synthesis
        from .synth import synthesize

        return cls(from_synthesis(synthesize(load_design(path))), precision=precision, **kw)

    @classmethod
    def from_header(cls, header: str | Path, precision: str = "double", step: str | Path | None = None,
                    **kw: Any) -> "Controller":
        """Compile the core with a generated gains header (cached) and build a controller of it.

        The parameters are the header's own ``const`` initializer, compiled by the C
        compiler, so the controller runs exactly what firmware would.

        Parameters
        ----------
        header : str or Path
            Gains header (``tsgyro-rt synth --header``).
        precision : {"double", "float"}
        step : str or Path, optional
            The design-specialized step of the same design (``tsgyro-rt synth --step``),
            compiled in place of the generic ``tsg_step``.
        **kw
            ``fast_pow``, ``raise_on_error`` as for :class:`Controller`.
        """
        from ._build import compile_with_header

        fast_pow = bool(kw.pop("fast_pow", False))
        mod = compile_with_header(header, precision, fast_pow, step=step)
        struct = mod.lib.tsg_header_params()
        try:
            ctl = cls(params_from_struct(mod.ffi, struct), precision=precision, fast_pow=fast_pow, _module=mod,
                      _struct=struct, **kw)
        except TsgError:
            if step is None:
                raise
            raise TsgError(f"{step}: tsg_init refuses the constants of {header}: the step was generated for "
                           "other constants; regenerate it with `tsgyro-rt synth DESIGN.toml --header "
                           f"{Path(header).name} --step {Path(step).name}`") from None
        ctl.step_file = Path(step) if step is not None else None
        return ctl

    def reset(self, xhat0: np.ndarray | None = None) -> None:
        """Set the state estimate (default zero) and clear the disturbance estimate.

        Raises
        ------
        TsgError
            If xhat0 is not 4 finite numbers.
        """
        if xhat0 is None:
            st = self._mod.lib.tsg_reset(self._inst, self._ffi.NULL)
        else:
            x = real_array(xhat0, "xhat0").reshape(-1)
            if x.shape != (4,):
                raise TsgError(f"xhat0 must have 4 entries, got {x.shape[0]}")
            buf = self._ffi.new("tsg_real_t[4]", [float(t) for t in x])
            st = self._mod.lib.tsg_reset(self._inst, buf)
        if st != 0:
            raise TsgError(f"reset failed: status 0x{st:04x} ({status_text(st)})")

    @property
    def binding(self) -> Binding:
        """The compiled module, instance and parameters of this controller (see :class:`Binding`)."""
        return Binding(ffi=self._ffi, lib=self._mod.lib, instance=self._inst, params=self._params_struct,
                       dtype=self._dtype)

    @property
    def xhat(self) -> np.ndarray:
        """Current state estimate (a copy)."""
        return np.array([self._inst.xhat[j] for j in range(4)], dtype=float)

    @property
    def lhat(self) -> np.ndarray:
        """Current disturbance estimate (a copy)."""
        return np.array([self._inst.lhat[j] for j in range(2)], dtype=float)

    def step(self, y: Any, r: Any, v: Any) -> tuple[np.ndarray, int]:
        """Run one control period in C.

        Parameters
        ----------
        y : array_like, shape (2,)
            Measured positions.
        r : array_like, shape (4,)
            Reference state.
        v : array_like, shape (4,)
            Reference rate ((r_{k+1} - r_k)/h for the exact discrete law).

        Returns
        -------
        u : ndarray, shape (nu,)
            4 inputs in paper mode, the 2 forces in force mode.
        status : int
            ``TSG_STATUS_*`` bit set; on an error bit u is zero and the state unchanged.

        Raises
        ------
        TsgError
            If y, r or v is not a vector of 2, 4, 4 real numbers (NaN and Inf are inputs the
            step reports in its status).
        StepError
            On an error status, if the controller was built with ``raise_on_error``.
        """
        for dst, src, n, what in ((self._y, y, 2, "y"), (self._r, r, 4, "r"), (self._v, v, 4, "v")):
            a = real_vector(src, what, n)
            for j in range(n):
                dst[j] = float(a[j])
        st = int(self._mod.lib.tsg_step(self._inst, self._y, self._r, self._v, self._u))
        if self.raise_on_error and st & 0xFF00:
            raise StepError(st)
        return np.array([self._u[j] for j in range(self.nu)], dtype=float), st

    def run(self, Y: Any, R: Any, V: Any) -> RunResult:
        """Run many steps in one C loop (no Python per step).

        Parameters
        ----------
        Y : array_like, shape (n, 2)
        R, V : array_like, shape (n, 4)

        Returns
        -------
        RunResult
            Arrays in float64 whatever the build precision.

        Raises
        ------
        TsgError
            On inconsistent shapes; :class:`StepError` (first failing step) with
            ``raise_on_error``.
        """
        with np.errstate(over="ignore"):  # in float, |x| > 3.4e38 becomes inf as in step(): the core flags it
            Yc: np.ndarray = np.ascontiguousarray(real_array(Y, "run(): Y"), dtype=self._dtype)
            Rc: np.ndarray = np.ascontiguousarray(real_array(R, "run(): R"), dtype=self._dtype)
            Vc: np.ndarray = np.ascontiguousarray(real_array(V, "run(): V"), dtype=self._dtype)
        n = Yc.shape[0] if Yc.ndim == 2 else -1
        if Yc.shape != (n, 2) or Rc.shape != (n, 4) or Vc.shape != (n, 4):
            raise TsgError(f"run() wants Y (n, 2), R (n, 4), V (n, 4); got {Yc.shape}, {Rc.shape}, {Vc.shape}")
        U: np.ndarray = np.empty((n, 4), dtype=self._dtype)
        XH: np.ndarray = np.empty((n, 4), dtype=self._dtype)
        LH: np.ndarray = np.empty((n, 2), dtype=self._dtype)
        ST = np.empty(n, dtype=np.uint32)
        ffi = self._ffi
        cast = ffi.cast
        real_p = "tsg_real_t *"
        self._mod.lib.tsg_host_run(
            self._inst, n, cast(real_p, ffi.from_buffer(Yc)), cast(real_p, ffi.from_buffer(Rc)),
            cast(real_p, ffi.from_buffer(Vc)), cast(real_p, ffi.from_buffer(U)),
            cast(real_p, ffi.from_buffer(XH)), cast(real_p, ffi.from_buffer(LH)),
            cast("tsg_status_t *", ffi.from_buffer(ST)))
        if self.raise_on_error:
            bad = np.flatnonzero(ST & 0xFF00)
            if bad.size:
                raise StepError(int(ST[bad[0]]), int(bad[0]))
        return RunResult(u=U[:, :self.nu].astype(float), xhat=XH.astype(float), lhat=LH.astype(float), status=ST)


__all__ = ["STATUS_NAMES", "status_text", "StepError", "core_module", "params_from_struct", "held_by", "Binding",
           "RunResult",
           "Controller"]
