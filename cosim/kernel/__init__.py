"""The optional C stepping kernel of cosim.master (stepper.c), compiled on first use.

`load()` compiles stepper.c with the system C compiler ($CC, else cc / gcc / clang) into the
kernel folder and loads it with ctypes; the library's name carries a hash of the source, the
compiler and the flags, so a changed source or compiler gets a fresh build and concurrent
processes never see a half-written file (each compiles to a temporary name, then renames).
The folder is $COSIM_KERNEL_DIR, else $XDG_CACHE_HOME/l1-pneumatic-cosim/kernel
(~/.cache/... without XDG_CACHE_HOME); if it cannot be written, a temporary folder is used.

`load()` raises KernelUnavailable (with the reason: no compiler, a compiler error) when the
kernel cannot be built; the master then falls back to its pure-Python loop with a warning.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from ctypes import POINTER, Structure, c_double, c_int, c_longlong, c_size_t, c_uint, c_void_p
from pathlib import Path

HERE = Path(__file__).resolve().parent
STEPPER_SOURCE = HERE / "stepper.c"
BENCH_LOOP_SOURCE = HERE / "bench_loop.c"
ENV_VAR = "COSIM_KERNEL_DIR"
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fPIC", "-Wall", "-Wextra")

CALL_GET_REAL, CALL_SET_REAL = 0, 1


class KernelUnavailable(RuntimeError):
    """The C kernel cannot be built or loaded here (the message says why)."""


class Call(Structure):
    """cosim_call of stepper.c: one fmi2GetReal / fmi2SetReal of a communication point."""
    _fields_ = [("function", c_void_p), ("component", c_void_p), ("vrs", POINTER(c_uint)),
                ("nvr", c_size_t), ("column", c_size_t), ("kind", c_int)]


class Step(Structure):
    """cosim_step of stepper.c: one FMU's fmi2DoStep."""
    _fields_ = [("function", c_void_p), ("component", c_void_p)]


class Failure(Structure):
    """cosim_failure of stepper.c: where a run stopped."""
    _fields_ = [("point", c_longlong), ("call", c_longlong), ("status", c_int)]


def kernel_dir() -> Path:
    if os.environ.get(ENV_VAR):
        return Path(os.environ[ENV_VAR]).expanduser()
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache).expanduser() / "l1-pneumatic-cosim" / "kernel"


def find_compiler() -> str | None:
    """$CC if set (and found), else the first of cc, gcc, clang on PATH."""
    if os.environ.get("CC"):
        return shutil.which(os.environ["CC"])
    for cc in ("cc", "gcc", "clang"):
        path = shutil.which(cc)
        if path:
            return path
    return None


def _compiler_id(cc: str) -> str:
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        out = ""
    return out.splitlines()[0] if out else cc


def compile_c(source: Path, output: Path, cc: str, extra: tuple[str, ...] = (), *, shared: bool = True,
              libs: tuple[str, ...] = ()) -> str:
    """Compiles one C file (to a temporary name, then renamed onto `output`) and returns the
    compiler's output (empty: no warnings). Raises KernelUnavailable on failure."""
    output.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=output.name + ".", suffix=".tmp", dir=output.parent)
    os.close(fd)
    cmd = [cc, *CFLAGS, *extra, *(("-shared",) if shared else ()), str(source), "-o", tmp, *libs]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.SubprocessError) as e:
        os.unlink(tmp)
        raise KernelUnavailable(f"cannot run the C compiler {cc}: {e}") from e
    text = (proc.stdout + proc.stderr).strip()
    if proc.returncode != 0:
        os.unlink(tmp)
        first = next((ln for ln in text.splitlines() if "error" in ln.lower()), text.splitlines()[0] if text else "")
        raise KernelUnavailable(f"compiling {source.name} failed: {first}")
    os.chmod(tmp, 0o755)
    os.replace(tmp, output)
    return text


def built_path(source: Path, cc: str, folder: Path | None = None, suffix: str = ".so",
               extra: tuple[str, ...] = ()) -> Path:
    """Where the build of `source` by `cc` lives: named by a hash of source, compiler, flags."""
    h = hashlib.sha256(source.read_bytes())
    h.update("\0".join((_compiler_id(cc), *CFLAGS, *extra, sys.platform)).encode())
    return (folder or kernel_dir()) / f"{source.stem}-{h.hexdigest()[:16]}{suffix}"


def build(source: Path, *, suffix: str = ".so", shared: bool = True, extra: tuple[str, ...] = (),
          libs: tuple[str, ...] = (), folder: Path | None = None) -> tuple[Path, str]:
    """The cached build of `source` (compiled if missing): (path, compiler output of a fresh
    build, "" when cached). Falls back to a temporary folder if the kernel folder is not writable."""
    cc = find_compiler()
    if cc is None:
        raise KernelUnavailable("no C compiler found (set CC, or install gcc)")
    path = built_path(source, cc, folder, suffix, extra + libs)
    if path.is_file():
        return path, ""
    try:
        return path, compile_c(source, path, cc, extra, shared=shared, libs=libs)
    except OSError:       # the folder cannot be written: a private temporary one
        path = Path(tempfile.mkdtemp(prefix="cosim-kernel-")) / path.name
        return path, compile_c(source, path, cc, extra, shared=shared, libs=libs)


_library = None
_error: KernelUnavailable | None = None


def build_bench_loop(folder: Path | None = None) -> tuple[Path, str]:
    """The benchmark's C loop (bench_loop.c, an executable using fmpy's FMI 2.0 headers)."""
    import fmpy
    headers = Path(fmpy.__file__).parent / "c-code"
    return build(BENCH_LOOP_SOURCE, suffix="", shared=False, extra=(f"-I{headers}",), libs=("-ldl", "-lm"),
                 folder=folder)


def load():
    """The kernel's run function (ctypes, argtypes set), built on first use; cached per process.
    Raises KernelUnavailable (the same reason again on later calls)."""
    global _library, _error
    if _library is not None:
        return _library.cosim_run_plan
    if _error is not None:
        raise _error
    try:
        path, _ = build(STEPPER_SOURCE)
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
    _library = lib
    return fn


def function_address(cfunc) -> int:
    """The address of a C function of a loaded library (a ctypes function object)."""
    return ctypes.cast(cfunc, c_void_p).value
