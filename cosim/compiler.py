"""The project's one C compiler runner: finding the compiler, the flags, running it.

Every C build goes through here: the FMUs (linux64, win64, sanitizer builds), the master's
stepping kernel, the benchmark's C loop and the tests' C drivers. The flags are defined once:

- base: ``-std=c99 -O2 -ffp-contract=off -Wall -Wextra``; ``-ffp-contract=off`` forbids fused
  multiply-adds, so every build (gcc, clang, mingw, fmpy's CMake build) rounds alike;
- variants: a shared library (``-fPIC -shared``; a DLL for win64), the sanitizer build
  (AddressSanitizer + UBSan, undefined behaviour fatal), win64 through the mingw-w64 cross
  compiler (``$MINGW_CC``, else ``x86_64-w64-mingw32-gcc``).

`compile_c()` runs one command and returns the compiler's messages (its warnings; "" when
clean); on failure it raises CompileError, whose message names the first error line and which
carries the whole output. `cached_build()` keeps one build per source, compiler and flags in
a cache folder. It imports nothing from cosim but the error type, so every layer can use it.
"""
from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Iterable, Sequence

from l1_pneumatic_cosim.errors import CosimError

BASE_FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra")
SHARED_FLAGS = ("-fPIC", "-shared")
WIN64_SHARED_FLAGS = ("-shared",)  # PE code is position-independent anyway
SANITIZE_FLAGS = ("-O1", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined",
                  "-fno-sanitize-recover=undefined")
MINGW_CC = "x86_64-w64-mingw32-gcc"
CANDIDATES = ("cc", "gcc", "clang")
TIMEOUT_S = 300


class CompileError(CosimError):
    """A C compiler that is missing or failed. The message is one line (the first error);
    `output` holds everything the compiler printed, `command` what was run."""

    def __init__(self, message: str, command: Sequence[str] = (), output: str = ""):
        super().__init__(message)
        self.command = list(command)
        self.output = output


def find_compiler() -> str | None:
    """The path of $CC if set (None if it is not found), else of the first of cc, gcc, clang."""
    if os.environ.get("CC"):
        return shutil.which(os.environ["CC"])
    return next(filter(None, map(shutil.which, CANDIDATES)), None)


def no_compiler_message() -> str:
    """Why find_compiler() found none: the same words with CC set and unset (tests match them)."""
    if os.environ.get("CC"):
        return f"no C compiler found ($CC={os.environ['CC']} is not an executable on PATH)"
    return "no C compiler found (set CC, or install gcc)"


def mingw_name() -> str:
    return os.environ.get("MINGW_CC") or MINGW_CC


def find_mingw() -> str | None:
    """The path of the mingw-w64 cross compiler ($MINGW_CC, else x86_64-w64-mingw32-gcc), or None."""
    return shutil.which(mingw_name())


def flags(*, shared: bool = False, sanitize: bool = False, win64: bool = False) -> list[str]:
    """The compiler flags of a variant: base flags, then the shared-library and sanitizer ones."""
    if sanitize and win64:
        raise ValueError("the sanitizer runtimes exist for Linux only, not for win64")
    out = list(BASE_FLAGS)
    if shared:
        out += WIN64_SHARED_FLAGS if win64 else SHARED_FLAGS
    if sanitize:
        out += SANITIZE_FLAGS  # its -O1 after the base -O2 wins: clearer reports
    return out


def first_error(output: str) -> str:
    """The line of the compiler's output that says what went wrong first."""
    lines = [ln.strip() for ln in output.splitlines() if ln.strip()]
    pattern = re.compile(r"\berror\b|undefined reference", re.IGNORECASE)
    return next((ln for ln in lines if pattern.search(ln)), lines[0] if lines else "no output")


def run(cmd: Sequence[str], what: str = "") -> str:
    """Runs one compiler command; returns its messages (warnings, "" when clean). Raises
    CompileError (first error line) when it cannot run or fails."""
    what = what or Path(cmd[0]).name
    try:
        proc = subprocess.run(list(cmd), capture_output=True, text=True, timeout=TIMEOUT_S)
    except (OSError, subprocess.SubprocessError) as e:
        raise CompileError(f"cannot run the C compiler {cmd[0]}: {e}", cmd) from e
    output = (proc.stdout + proc.stderr).strip()
    if proc.returncode != 0:
        raise CompileError(f"{what} failed: {first_error(output)}", cmd, output)
    return output


def compile_c(sources: Iterable[str | os.PathLike], output: str | os.PathLike, *, cc: str | None = None,
              shared: bool = False, sanitize: bool = False, win64: bool = False, extra: Sequence[str] = (),
              libs: Sequence[str] = ()) -> str:
    """Compiles (and links) `sources` into `output`; returns the compiler's messages.

    cc: the compiler (default: find_mingw() for win64, else find_compiler()). extra: flags after
    the variant's (include folders, -Werror, ...); libs: after the sources (libraries, linker
    flags). The output is written under a temporary name and renamed, so no reader ever sees
    a half-written file."""
    cc = cc or (find_mingw() if win64 else find_compiler())
    if cc is None:
        raise CompileError(f"{mingw_name()} not found (install Debian's gcc-mingw-w64-x86-64)" if win64
                           else no_compiler_message())
    sources = [str(s) for s in sources]
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=output.name + ".", suffix=".tmp", dir=output.parent)
    os.close(fd)
    cmd = [cc, *flags(shared=shared, sanitize=sanitize, win64=win64), *extra, *sources, "-o", tmp, *libs]
    try:
        messages = run(cmd, "compiling " + ", ".join(Path(s).name for s in sources))
        os.chmod(tmp, 0o755)
        os.replace(tmp, output)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return messages


def compiler_id(cc: str) -> str:
    """The first line of `cc --version` (the compiler and its version), else cc itself (a compiler
    that cannot run). No timeout: a busy machine must not change the answer."""
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout
    except OSError:
        out = ""
    return out.splitlines()[0] if out else cc


def cached_build(source: Path, folder: Path, *, suffix: str = ".so", shared: bool = True,
                 extra: Sequence[str] = (), libs: Sequence[str] = (), cc: str | None = None,
                 sources: Sequence[Path] = (), headers: Sequence[Path] = ()) -> tuple[Path, str]:
    """The build of one C file (and `sources` compiled along) in a cache folder (e.g.
    l1_pneumatic_cosim.cache.cache_dir("kernel", ...)), compiled if missing: (path, the compiler's messages of
    a fresh build, "" when cached).

    The file is named by a hash of the sources, the `headers` they include, the compiler, the
    flags and the platform, so a changed source or compiler gets a fresh build and concurrent
    processes never share a half-written file. If the folder cannot be written, a private
    temporary one is used."""
    cc = cc or find_compiler()
    if cc is None:
        raise CompileError(no_compiler_message())
    h = hashlib.sha256(Path(source).read_bytes())
    for extra_file in (*sources, *headers):
        h.update(Path(extra_file).read_bytes())
    h.update("\0".join((compiler_id(cc), *flags(shared=shared), *extra, *libs, sys.platform)).encode())
    name = f"{Path(source).stem}-{h.hexdigest()[:16]}{suffix}"
    path = Path(folder) / name
    if path.is_file():
        return path, ""
    kw = dict(cc=cc, shared=shared, extra=extra, libs=libs)
    try:
        return path, compile_c([source, *sources], path, **kw)
    except OSError:  # the folder cannot be written
        path = Path(tempfile.mkdtemp(prefix="cosim-build-")) / name
        return path, compile_c([source, *sources], path, **kw)


@contextlib.contextmanager
def quiet_stdout():
    """The process's fd 1 to /dev/null for the block: C code that prints there (CMake's
    configure step, OMSimulator's log-file notices) stays quiet; Python's buffered output is
    flushed on both sides, so none of it is lost or silenced."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
