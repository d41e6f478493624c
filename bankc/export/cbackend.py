"""Export stage 5: ``MMPC(bank, backend="c")``, the Python API on the exported C step.

The runtime does not import this module: the full distribution registers :class:`CMMPC` as
the backend ``"c"`` under the entry-point group ``bankc.backends`` (``pyproject.toml``), which
``MMPC(..., backend="c")`` looks up.

:class:`CMMPC` exports the bank (prefix ``bkc``) into bankc's cache, compiles it with cffi
into an extension module (once per bank, precision and build; later constructions load the
cached module), and steps through one fused C call: the inputs go into a buffer the
extension reads, the outcome comes back as 12 numbers in another, and :meth:`CMMPC.step`
returns the same :class:`bankc.runtime.StepResult` as the Python runtime. The Python
runtime stays the reference; ``tests/test_export_equality.py`` compares the two.

cffi is imported here only (``pip install cffi``; it is not needed by the pure-Python
runtime).
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from bankc.errors import BankcTypeError, Status
from bankc.format import NU, NX
from bankc.runtime.activeset import ACTIVESET_STATUS
from bankc.runtime.bank import SWITCHING_MODES, Bank
from bankc.runtime.controller import MMPC, StepResult
from bankc.runtime.read import as_bank
from bankc.runtime.workspace import Settings, check_options

__all__ = ["CMMPC", "SETTINGS", "InitError", "compiled_module"]

#: Solver settings the C library takes (bkc_settings), as the runtime's bankc solver.
SETTINGS = ("primal_tol", "zero_tol", "iter_limit")

_CDEF = """
typedef {real} bkc_real;
typedef struct {{
    bkc_real lam; int mode; bkc_real hysteresis;
    bkc_real primal_tol, zero_tol;
    int iter_limit;
}} bkc_settings;
typedef struct {{ int current; ...; }} bkc_switch;
typedef struct {{ long k; int grid_point; bkc_switch sw; ...; }} bkc_workspace;
void bkc_default_settings(bkc_settings *settings);
int bkc_init(bkc_workspace *ws, const bkc_settings *settings);
void bkc_reset(bkc_workspace *ws);
const char *bkc_init_name(int code);
void bkc_py_step(bkc_workspace *ws, double *in, long long *out, double *u, int row);
int bkc_py_inject(bkc_workspace *ws, int flag);
"""

# the fused step: 14 inputs (x, x_ref (3 or 6), thrust, kind: 1 thrust given + 2 six refs)
# -> u into row `row` of a block of rows, 9 outputs (see CMMPC.step)
_GLUE = r"""
#include "bkc.h"
#include <float.h>
#include <math.h>
/* double -> bkc_real; beyond float's range +-inf (a plain cast would be undefined) */
static bkc_real bkc_py_real(double v)
{
#if BKC_SINGLE
    return v > FLT_MAX ? (float)INFINITY : (v < -FLT_MAX ? -(float)INFINITY : (float)v);
#else
    return v;
#endif
}
static void bkc_py_step(bkc_workspace *ws, double *in, long long *out, double *u, int row)
{
    bkc_real x[6], r[6];
    bkc_result res;
    int i, kind = (int)in[13];
    if (!(kind & 2)) in[9] = in[10] = in[11] = 0.0;  /* x_ref without rates */
    for (i = 0; i < 6; i++) { x[i] = bkc_py_real(in[i]); r[i] = bkc_py_real(in[6 + i]); }
    if (kind & 1) bkc_step_thrust(ws, x, r, bkc_py_real(in[12]), &res);
    else bkc_step(ws, x, r, &res);
    u += 3 * row;
    u[0] = res.u[0]; u[1] = res.u[1]; u[2] = res.u[2];
    out[0] = res.controller; out[1] = res.switching; out[2] = res.status;
    out[3] = res.iterations; out[4] = res.grid_point; out[5] = res.in_envelope;
    out[6] = res.solver_flag; out[7] = 0; out[8] = 0;
}
static int bkc_py_inject(bkc_workspace *ws, int flag)
{
#ifdef BKC_FAULT_INJECTION
    return bkc_inject_fault(ws, flag);
#else
    (void)ws; (void)flag; return -2;
#endif
}
"""

_MODULES: dict = {}
_STATUSES = {s.value: s for s in Status}
_NAMES = {code: name for code, (name, _) in ACTIVESET_STATUS.items()}
_NAMES[0] = "not solved"
_new_result = tuple.__new__
_ND, _F8 = np.ndarray, np.dtype(np.float64)
_S6, _S3 = (NX,), (NU,)
_BLOCK_ROWS = 4096


def _source_hash() -> str:
    """Hash of bankc's own source files (the export's text depends on the runtime's too)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in sorted(root.rglob("*")):
        if path.suffix in (".py", ".c", ".h") and "__pycache__" not in path.parts:
            h.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    return h.hexdigest()


class InitError(ValueError):
    """The C library's init refused (a CRC-32 mismatch of its data, or a setting out of range)."""

    def __init__(self, code: int, name: str):
        super().__init__(f"the C library refused to start (init returned {code}: {name})")
        self.code = code


def _key(bank: Bank, precision: str, fault_injection: bool) -> str:
    from bankc.export.library import _digest

    h = hashlib.sha256()
    for part in (_digest(bank)[0], precision, str(fault_injection), _source_hash(),
                 sys.implementation.cache_tag, sys.platform):
        h.update(part.encode() + b"\0")
    return h.hexdigest()[:20]


def compiled_module(bank: Bank, precision: str = "double", fault_injection: bool = False):
    """The cffi extension of ``bank`` (built on first use, then loaded from the cache).

    Returns
    -------
    module
        With ``ffi`` and ``lib``.

    Raises
    ------
    CompileError
        cffi or a C compiler missing; the compiler failed.
    """
    from bankc.export.build import OPT, CompileError, cache_dir, find_compiler
    from bankc.export.library import export_bank

    key = _key(bank, precision, fault_injection)
    if key in _MODULES:
        return _MODULES[key]
    name = f"_bankc_c_{key}"
    folder = cache_dir() / "cbackend" / key
    found = sorted(folder.glob(f"{name}*.so")) + sorted(folder.glob(f"{name}*.pyd"))
    if not found:
        try:
            import cffi
        except ImportError:
            raise CompileError("the C backend needs cffi: pip install cffi") from None
        if find_compiler() is None:
            raise CompileError("the C backend needs a C compiler (none found; set $CC)")
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix="build-", dir=folder) as tmp:
            t = Path(tmp)
            export_bank(bank, t / "src", precision=precision, prefix="bkc", mode="moves")
            ffi = cffi.FFI()
            ffi.cdef(_CDEF.format(real="float" if precision == "single" else "double"))
            macros = [("BKC_FAULT_INJECTION", None)] if fault_injection else []
            ffi.set_source(name, _GLUE, sources=[str(t / "src" / f) for f in ("bkc.c", "bkc_data.c")],
                           include_dirs=[str(t / "src")], define_macros=macros,
                           extra_compile_args=list(OPT), libraries=["m"])
            try:
                built = Path(ffi.compile(tmpdir=str(t / "build"), verbose=False))
            except Exception as exc:  # distutils' CompileError and friends
                raise CompileError(f"building the C backend failed: {exc}") from None
            os.replace(built, folder / built.name)
        found = [folder / built.name]
    spec = importlib.util.spec_from_file_location(name, found[0])
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    _MODULES[key] = module
    return module


class CMMPC(MMPC):
    """:class:`bankc.runtime.MMPC` on the exported C step (``MMPC(bank, backend="c")``).

    Parameters
    ----------
    bank, lam, mode, hysteresis
        As for :class:`MMPC`; mode "models" (and "weights" with per-controller weights) is
        not in the C library (:func:`bankc.export.constants.exportable_modes`).
    solver : {"bankc"}
        The C library runs bankc's solver.
    solver_settings : dict, optional
        Among :data:`SETTINGS`.
    precision : {"double", "single"}
    fault_injection : bool
        Build with ``BKC_FAULT_INJECTION`` (tests): :meth:`inject_fault` works.
    trust : optional
        As for :class:`bankc.runtime.MMPC`.

    Raises
    ------
    InitError
        The library's init refused (a setting out of its range; a corrupted build).
    """

    backend = "c"

    def __init__(self, bank, *, solver: str = "bankc", lam: float | None = None,
                 mode: str | None = None, hysteresis: float | None = None,
                 solver_settings: dict | None = None, backend: str = "c",
                 precision: str = "double", fault_injection: bool = False, trust=None):
        from bankc.export.library import export_mode

        self.bank = bank = as_bank(bank, trust)
        if solver != "bankc":
            raise ValueError(f"the C backend runs bankc's solver only, got solver {solver!r}")
        lam, mode, hysteresis = check_options(bank, lam, mode, hysteresis)
        mode = export_mode(bank, mode)
        unknown = sorted(set(solver_settings or {}) - set(SETTINGS))
        if unknown:
            raise TypeError(f"unknown bankc QP settings {unknown} for the C backend; known: {list(SETTINGS)}")
        self.settings = Settings.of(bank, solver=solver, lam=lam, mode=mode, hysteresis=hysteresis)
        self.precision = precision
        self._module = compiled_module(bank, precision, fault_injection)
        ffi, lib = self._module.ffi, self._module.lib
        settings = ffi.new("bkc_settings *")
        lib.bkc_default_settings(settings)
        settings.lam, settings.mode, settings.hysteresis = lam, SWITCHING_MODES.index(mode), hysteresis
        for key, value in (solver_settings or {}).items():
            setattr(settings, key, value)
        self._ws = ffi.new("bkc_workspace *")
        code = lib.bkc_init(self._ws, settings)
        if code != 0:
            raise InitError(code, ffi.string(lib.bkc_init_name(code)).decode())
        self._in_c = ffi.new("double[14]")
        self._out_c = ffi.new("long long[9]")
        self._in = np.frombuffer(ffi.buffer(self._in_c), dtype=np.float64)
        self._out = np.frombuffer(ffi.buffer(self._out_c), dtype=np.int64)
        # views made once: assigning into a view is cheaper than slicing the buffer per step
        self._fast = (self._in[0:6], self._in[6:9], self._in[6:12], self._in_c, self._ws,
                      self._out_c, self._out, lib.bkc_py_step)
        self._new_block()

    def _new_block(self) -> None:
        """Torques go into rows of a block (never reused): each StepResult.u is a row of its
        own, without a copy per step."""
        self._u_block = np.empty((_BLOCK_ROWS, NU))
        self._u_c = self._module.ffi.cast("double *", self._module.ffi.from_buffer(self._u_block))
        self._row = 0

    @property
    def steps(self) -> int:
        return int(self._ws.k) + 1

    @property
    def active_controller(self) -> int:
        return int(self._ws.sw.current)

    def reset(self) -> None:
        self._module.lib.bkc_reset(self._ws)

    def inject_fault(self, code: int) -> None:
        """The next solve reports exit flag ``code`` (built with ``fault_injection``)."""
        got = self._module.lib.bkc_py_inject(self._ws, int(code))
        if got != 0:
            raise RuntimeError("not built with fault_injection=True" if got == -2
                               else "too many faults queued")

    def step(self, x, x_ref, thrust=None) -> StepResult:
        """One control step; as :meth:`MMPC.step`."""
        xv, r3, r6, inc, ws, outc, out, c_step = self._fast
        kind = 0.0
        if thrust is not None:
            if type(thrust) is not float:
                try:
                    thrust = float(thrust)
                except (TypeError, ValueError):
                    raise BankcTypeError(f"thrust must be a real number or None, got "
                                         f"{type(thrust).__name__}") from None
            inc[12] = thrust
            kind = 1.0
        if (type(x) is _ND and type(x_ref) is _ND and x.dtype is _F8 and x_ref.dtype is _F8
                and x.shape == _S6):
            xv[...] = x
            if x_ref.shape == _S3:
                r3[...] = x_ref
            elif x_ref.shape == _S6:
                r6[...] = x_ref
                kind += 2.0
            else:
                self._inputs(x, x_ref)  # raises ShapeError
        else:
            xl, rl = self._inputs(x, x_ref)
            xv[...] = xl
            r6[...] = rl
            kind += 2.0
        inc[13] = kind
        row = self._row
        c_step(ws, inc, outc, self._u_c, row)
        u = self._u_block[row]
        self._row = row + 1
        if row + 1 == _BLOCK_ROWS:
            self._new_block()
        o = out.tolist()
        name = _NAMES.get(o[6]) or f"EXIT_UNKNOWN({o[6]})"
        return _new_result(StepResult, (u, o[0], o[1] != 0, _STATUSES[o[2]], o[3], o[4], o[5] != 0,
                                        name))
