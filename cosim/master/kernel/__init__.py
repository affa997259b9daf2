"""The optional C stepping kernel of l1_pneumatic_cosim.master (stepper.c, and me_step.c: the integration of
a Model Exchange FMU with the integrator of fmu_src/common), compiled on first use.

`load()` compiles stepper.c with the system C compiler (l1_pneumatic_cosim.compiler: $CC, else cc / gcc /
clang) into the kernel folder and loads it with ctypes; the library's name carries a hash of the
source, the compiler and the flags, so a changed source or compiler gets a fresh build and
concurrent processes never see a half-written file (each compiles to a temporary name, then
renames). The folder is l1_pneumatic_cosim.cache.cache_dir("kernel", "COSIM_KERNEL_DIR"): $COSIM_KERNEL_DIR,
else the user cache (~/.cache/l1-pneumatic-cosim/kernel on Linux); if it cannot be written, a
temporary folder is used.

`load()` raises KernelUnavailable (with the reason: no compiler, e.g. a wheel install on a
machine without one; a compiler error; a missing source) when the kernel cannot be built; the
master then falls back to its pure-Python loop with a warning, and records which loop ran and
why (l1_pneumatic_cosim.master.RunInfo.kernel and kernel_reason; "kernel" and "kernel_reason" in a run's
metrics.json). Nothing else needs the kernel: every command runs without a C compiler.
"""
from __future__ import annotations

import ctypes
import multiprocessing
import warnings
from ctypes import POINTER, Structure, c_char, c_double, c_int, c_long, c_longlong, c_size_t, c_uint, c_void_p
from pathlib import Path

from l1_pneumatic_cosim import compiler
from l1_pneumatic_cosim import fmu_src as _fmu_src_package   # the C sources' folder, in a checkout or a wheel
from l1_pneumatic_cosim.cache import cache_dir

HERE = Path(__file__).resolve().parent
STEPPER_SOURCE = HERE / "stepper.c"
#: the integrator the co-simulation plant uses, shared with the FMUs' sources
INTEGRATOR_DIR = Path(_fmu_src_package.__file__).resolve().parent / "common"
ME_SOURCES = (HERE / "me_step.c", INTEGRATOR_DIR / "integrator.c")
ME_HEADERS = (INTEGRATOR_DIR / "integrator.h",)
ENV_VAR = "COSIM_KERNEL_DIR"
CFLAGS = (*compiler.BASE_FLAGS, "-fPIC")  # what the kernel's sources must build warning-free with
find_compiler = compiler.find_compiler

CALL_GET_REAL, CALL_SET_REAL, CALL_SET_REAL_INPUT_DERIVATIVES = 0, 1, 2
FMI3_CALL_OFFSET = 10     # CALL_GET_FLOAT64 = 10, CALL_SET_FLOAT64 = 11


class KernelUnavailable(RuntimeError):
    """The C kernel cannot be built or loaded here (the message says why)."""


class KernelWarning(RuntimeWarning):
    """kernel="auto" could not use the C kernel and runs the Python loop instead."""


#: (reason, what stands in) already said in this process
_announced: set[tuple[str, str]] = set()


def warn_unavailable(error: KernelUnavailable, stand_ins: list[str], stacklevel: int = 2) -> None:
    """Says, as one KernelWarning, that the kernel is not available (error) and what runs instead
    (stand_ins: "the Python loop", "fmpy's CVode for Model Exchange"): each stand-in once per
    reason and process, and nothing in a worker process (the command that started it said it;
    its runs record the reason)."""
    new = [s for s in stand_ins if (str(error), s) not in _announced]
    if not new or multiprocessing.parent_process() is not None:
        return
    _announced.update((str(error), s) for s in new)
    warnings.warn(f"the C stepping kernel is not available: {error}; using {' and '.join(new)}", KernelWarning,
                  stacklevel=stacklevel + 1)


class Call(Structure):
    """cosim_call of stepper.c: one fmi2GetReal / fmi2SetReal / fmi2SetRealInputDerivatives."""
    _fields_ = [("function", c_void_p), ("component", c_void_p), ("vrs", POINTER(c_uint)),
                ("nvr", c_size_t), ("orders", POINTER(c_int)), ("column", c_size_t), ("kind", c_int)]


class Step(Structure):
    """cosim_step of stepper.c: one FMU's fmi2DoStep or fmi3DoStep."""
    _fields_ = [("function", c_void_p), ("component", c_void_p), ("fmi_version", c_int)]


class Failure(Structure):
    """cosim_failure of stepper.c: where a run stopped."""
    _fields_ = [("point", c_longlong), ("call", c_longlong), ("status", c_int)]


class ModelExchange(Structure):
    """cosim_me of me_step.c: one Model Exchange FMU integrated by the master (the arrays are
    owned by the Python side, l1_pneumatic_cosim.master.model_exchange)."""
    _fields_ = [("set_time", c_void_p), ("get_states", c_void_p), ("set_states", c_void_p),
                ("get_derivatives", c_void_p), ("get_real", c_void_p), ("set_real", c_void_p),
                ("completed_step", c_void_p), ("get_event_indicators", c_void_p), ("enter_event_mode", c_void_p),
                ("update_discrete_states", c_void_p), ("enter_continuous_time_mode", c_void_p),
                ("component", c_void_p), ("fmi_version", c_int), ("nx", c_int), ("ni", c_int),
                ("x", POINTER(c_double)), ("x_start", POINTER(c_double)), ("x_cross", POINTER(c_double)),
                ("z", POINTER(c_double)), ("z_trial", POINTER(c_double)),
                ("nominal", POINTER(c_double)), ("work", POINTER(c_double)),
                ("rel_tol", c_double), ("h_init", c_double), ("max_steps", c_long), ("h_next", c_double),
                ("n_inputs", c_size_t), ("input_vrs", POINTER(c_uint)), ("derivative", POINTER(c_double)),
                ("has_derivative", POINTER(c_int)), ("n_active", c_size_t), ("active_vrs", POINTER(c_uint)),
                ("active_held", POINTER(c_double)), ("active_der", POINTER(c_double)),
                ("active_values", POINTER(c_double)), ("t0", c_double), ("s_start", c_double), ("status", c_int),
                ("accepted", c_long), ("rejected", c_long), ("evaluations", c_long), ("events", c_long),
                ("message", c_char * 256)]


#: doubles of work space me_step.c's integrator needs for n states (ODE_DOPRI5_WORK)
def me_work_size(nx: int) -> int:
    return 9 * nx


def kernel_dir() -> Path:
    return cache_dir("kernel", ENV_VAR)


def build(source: Path, *, suffix: str = ".so", shared: bool = True, extra: tuple[str, ...] = (),
          libs: tuple[str, ...] = (), folder: Path | None = None, sources: tuple[Path, ...] = (),
          headers: tuple[Path, ...] = ()) -> tuple[Path, str]:
    """The cached build of `source` (compiled if missing) in the kernel folder: (path, compiler
    output of a fresh build, "" when cached). Raises KernelUnavailable."""
    try:
        return compiler.cached_build(source, folder or kernel_dir(), suffix=suffix, shared=shared,
                                     extra=extra, libs=libs, sources=sources, headers=headers)
    except compiler.CompileError as e:
        raise KernelUnavailable(str(e)) from e
    except FileNotFoundError as e:       # an installation without the C sources
        raise KernelUnavailable(f"the kernel's source {e.filename} is missing") from e


_library = None
_error: KernelUnavailable | None = None


def load():
    """The kernel's run function (ctypes, argtypes set), built on first use; cached per process.
    Raises KernelUnavailable (the same reason again on later calls)."""
    global _library, _error
    if _library is not None:
        return _library.cosim_run_plan
    if _error is not None:
        raise _error
    try:
        path, _ = build(STEPPER_SOURCE, sources=ME_SOURCES, headers=ME_HEADERS, extra=(f"-I{INTEGRATOR_DIR}",),
                        libs=("-lm",))
        try:
            lib = ctypes.CDLL(str(path))
        except OSError as e:
            raise KernelUnavailable(f"cannot load {path}: {e}") from e
    except KernelUnavailable as e:
        _error = e
        raise
    fn = lib.cosim_run_plan
    fn.argtypes = [POINTER(Call), c_longlong, POINTER(Step), c_longlong, c_void_p, c_longlong,
                   c_void_p, c_longlong, c_double, c_longlong, c_longlong, POINTER(Failure)]
    fn.restype = c_int
    for name in ("cosim_me_do_step", "cosim_me_set_derivatives"):
        getattr(lib, name).restype = c_int     # no argtypes: called with prebuilt ctypes objects
    lib.cosim_me_size.restype = ctypes.c_size_t
    if lib.cosim_me_size() != ctypes.sizeof(ModelExchange):   # the two layouts are written twice
        _error = KernelUnavailable(f"me_step.c's cosim_me has {lib.cosim_me_size()} bytes, kernel.ModelExchange "
                                   f"{ctypes.sizeof(ModelExchange)}: their fields differ")
        raise _error
    _library = lib
    return fn


def library():
    """The loaded kernel library (cosim_run_plan, cosim_me_do_step, cosim_me_set_derivatives);
    raises KernelUnavailable."""
    load()
    return _library


def function_address(cfunc) -> int:
    """The address of a C function of a loaded library (a ctypes function object)."""
    return ctypes.cast(cfunc, c_void_p).value
