"""Builds the FMUs from fmu_src/: generates the interface files, compiles, zips.

Each model folder (one with a model.toml) becomes two FMUs from the same model code:

- FMI 2.0: ``DIR/<name>.fmu`` with ``modelDescription.xml``, ``model.png``, ``documentation/``
  (l1_pneumatic_cosim.fmu.documentation), ``binaries/linux64/<name>.so``,
  ``binaries/win64/<name>.dll`` and ``sources/`` (the C files of the model, of the FMI 2.0 layer
  ``fmu_src/fmi2/`` and of the version-independent core ``fmu_src/common/``, the headers they
  need including fmi2*.h, and the amalgamation ``all.c`` that modelDescription.xml lists);
- FMI 3.0: ``DIR/fmi3/<name>.fmu`` with the FMI 3.0 ``modelDescription.xml``
  (l1_pneumatic_cosim.fmu.description3), ``binaries/x86_64-linux/<name>.so``,
  ``binaries/x86_64-windows/<name>.dll`` and ``sources/`` with the FMI 3.0 layer
  ``fmu_src/fmi3/`` instead of the 2.0 one and ``buildDescription.xml``, and the same
  ``documentation/`` (no icon: FMI 3.0's is optional); the fmi3*.h headers are
  not shipped (FMI 3.0 section 2.5.1: the importer supplies them).

A model with continuous states gets the Model Exchange interface besides co-simulation, in the
same binary. The Windows binaries are cross-compiled with mingw-w64 when
``x86_64-w64-mingw32-gcc`` is installed; without it the FMUs are built for Linux only, with a
one-line note on stderr. Every binary is linked statically against libgcc and exports only the
functions of its FMI version (``-fvisibility=hidden`` on Linux; on Windows only the functions
the fmi*Functions.h header marks ``__declspec(dllexport)``, with automatic exports switched off).
Against glibc, the Linux binaries bind libm's functions to their baseline symbol versions
(glibc_baseline.h, force-included), so they need no glibc newer than 2.17.
Compilation goes through l1_pneumatic_cosim.compiler, which defines the flags.
"""
from __future__ import annotations

import functools
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
import zipfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import fmpy

from l1_pneumatic_cosim import compiler
from l1_pneumatic_cosim import fmu_src as _fmu_src_package   # the C sources' folder, in a checkout or a wheel
from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.fmu import description3, documentation
from l1_pneumatic_cosim.recording import atomic_path
from l1_pneumatic_cosim.fmu import c_tables, description2, xml_parts
from l1_pneumatic_cosim.fmu.c_tables import render_header, render_table
from l1_pneumatic_cosim.fmu.description2 import interface_guid, render_model_description
from l1_pneumatic_cosim.fmu.interface import load_interface

FMU_SRC = Path(_fmu_src_package.__file__).resolve().parent
FMI_VERSIONS = (2, 3)
#: the API layer of each FMI version (one C file each; the rest of the FMU is shared)
LAYER_DIRS = {2: FMU_SRC / "fmi2", 3: FMU_SRC / "fmi3"}
COMMON_DIR = FMU_SRC / "common"  # shared by every FMI version's layer (the core, the integrator)
FMI_HEADERS_DIR = Path(fmpy.__file__).parent / "c-code"
#: the FMI headers shipped in sources/ (FMI 3.0 forbids shipping its own: the importer supplies them)
SHIPPED_HEADERS = {2: ["fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"], 3: []}
#: binaries/<platform>/ of each version: (Linux, Windows)
PLATFORMS = {2: ("linux64", "win64"), 3: ("x86_64-linux", "x86_64-windows")}

# what an FMU binary needs beyond l1_pneumatic_cosim.compiler's shared-library variant: only the fmi2*
# functions exported, libgcc inside, every symbol resolved at link time
LINUX64_EXTRA = ["-fvisibility=hidden"]
#: pins libm's functions to their baseline symbol versions (a glibc build only; see the header)
GLIBC_BASELINE_HEADER = Path(__file__).with_name("glibc_baseline.h")
LINUX64_LIBS = ["-static-libgcc", "-Wl,--no-undefined", "-lm"]
WIN64_LIBS = ["-s", "-static-libgcc", "-Wl,--no-undefined", "-Wl,--exclude-all-symbols", "-lm"]
mingw_compiler = compiler.find_mingw


class BuildError(CosimError):
    """An FMU that cannot be built; for a compiler failure the first line names the first
    error and the lines after it are the compiler's whole output."""


@functools.cache
def _note_once(message: str) -> None:
    print(message, file=sys.stderr)


@dataclass
class BuiltFMU:
    name: str
    path: Path
    guid: str  # the FMI 2.0 GUID or the FMI 3.0 instantiationToken
    compiler_output: str
    platforms: tuple[str, ...] = ("linux64",)
    fmi_version: int = 2


def model_names() -> list[str]:
    return sorted(p.parent.name for p in FMU_SRC.glob("*/model.toml"))


def version_dir(out_dir: Path, fmi_version: int = 2) -> Path:
    """Where the FMUs of an FMI version go: DIR for 2.0, DIR/fmi3 for 3.0."""
    return Path(out_dir) if fmi_version == 2 else Path(out_dir) / f"fmi{fmi_version}"


def _check_version(fmi_version: int) -> None:
    if fmi_version not in FMI_VERSIONS:
        raise BuildError(f"FMI version {fmi_version!r} is not one of {', '.join(map(str, FMI_VERSIONS))}")


GENERATED = ("variables.h", "variables.c")  # rendered from model.toml, never taken from a folder


def hand_written_c(folder: Path) -> list[Path]:
    return sorted(f for f in folder.glob("*.[ch]") if f.name not in GENERATED)


def state_layout(model_dir: Path, fmi_version: int = 2) -> str:
    """The fingerprint of the hand-written C headers of an FMU (its layer's, the common ones, the
    model's): they lay out FmuData, so a serialized FMU state carries it and a build whose
    headers differ refuses the state instead of misreading its bytes (the GUID follows the
    interface only)."""
    headers = [f for folder in (LAYER_DIRS[fmi_version], COMMON_DIR, model_dir) for f in hand_written_c(folder)
               if f.suffix == ".h"]
    digest = hashlib.sha256()
    for f in headers:
        digest.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def source_files(model_dir: Path, fmi_version: int = 2) -> list[Path]:
    """Everything an FMU is made from (for staleness checks and for sources/)."""
    files = [FMU_SRC / "units.toml", *hand_written_c(LAYER_DIRS[fmi_version]), *hand_written_c(COMMON_DIR),
             *hand_written_c(model_dir), model_dir / "model.toml", Path(__file__),
             Path(__file__).with_name("interface.py"), Path(c_tables.__file__), Path(xml_parts.__file__),
             Path(description2.__file__), GLIBC_BASELINE_HEADER, Path(compiler.__file__)]
    if fmi_version == 3:
        files.append(Path(description3.__file__))
    return files + documentation.source_files()


def generation_date(model_dir: Path, fmi_version: int = 2) -> str:
    """A reproducible generationDateAndTime, taken from the source, never from the build's clock:
    SOURCE_DATE_EPOCH if set, else the last commit touching the model's sources, else their
    newest modification time."""
    files = [f for f in source_files(model_dir, fmi_version) if f.is_relative_to(FMU_SRC)]
    stamp = os.environ.get("SOURCE_DATE_EPOCH")
    if not stamp:
        # no timeout: a busy machine must not change the answer (git missing or no repository:
        # the fallback below)
        try:
            stamp = subprocess.run(["git", "log", "-1", "--format=%ct", "--", *map(str, files)], cwd=FMU_SRC,
                                   capture_output=True, text=True).stdout.strip()
        except OSError:
            stamp = ""
    if not stamp:
        stamp = max(f.stat().st_mtime for f in files)
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(int(float(stamp))))


def _amalgamate(files: list[Path]) -> str:
    """One translation unit with every C file, #line keeping compiler messages on the originals."""
    parts = ["/* Amalgamation of this FMU's C sources: compile this file alone. */"]
    for f in files:
        parts.append(f'#line 1 "{f.name}"')
        parts.append(f.read_text())
    return "\n".join(parts)


def write_sources(model_dir: Path, dest: Path, fmi_version: int = 2) -> tuple[str, str]:
    """Fills dest/ (the FMU's sources/) and returns (GUID or instantiationToken,
    modelDescription.xml text) of the FMI `fmi_version` FMU."""
    _check_version(fmi_version)
    iface = load_interface(model_dir)
    token = interface_guid(iface) if fmi_version == 2 else description3.instantiation_token(iface)
    dest.mkdir(parents=True, exist_ok=True)
    (dest / "variables.h").write_text(render_header(iface, token, fmi_version, state_layout(model_dir, fmi_version)))
    (dest / "variables.c").write_text(render_table(iface))
    layer = LAYER_DIRS[fmi_version]
    shipped = [*hand_written_c(layer), *hand_written_c(COMMON_DIR), *hand_written_c(model_dir)]
    names = [f.name for f in shipped]
    if len(set(names)) != len(names):  # sources/ is flat
        raise BuildError(f"{model_dir.name}: a file name occurs twice in {layer.name}/, common/ and the model: {names}")
    for f in shipped:
        shutil.copy2(f, dest / f.name)
    for h in SHIPPED_HEADERS[fmi_version]:
        shutil.copy2(FMI_HEADERS_DIR / h, dest / h)
    layer_c = [dest / f.name for f in hand_written_c(layer) if f.suffix == ".c"]
    common_c = [dest / f.name for f in hand_written_c(COMMON_DIR) if f.suffix == ".c"]
    c_files = [*layer_c, dest / "variables.c", *common_c, *[dest / s for s in iface.sources]]
    (dest / "all.c").write_text(_amalgamate(c_files))
    date = generation_date(model_dir, fmi_version)
    if fmi_version == 2:
        return token, render_model_description(iface, token, date)
    (dest / "buildDescription.xml").write_text(description3.render_build_description(iface))
    return token, description3.render_model_description(iface, token, date)


def _compile(sources: Path, output: Path, *, extra: Sequence[str] = (), **variant) -> str:
    """Compiles sources/all.c; returns the compiler's messages (warnings), raises BuildError.
    The FMI headers come from sources/ (FMI 2.0) or, as an importer supplies them, from fmpy's
    copy of the standard's headers (FMI 3.0)."""
    try:
        return compiler.compile_c([sources / "all.c"], output, extra=[f"-I{sources}", f"-I{FMI_HEADERS_DIR}", *extra],
                                  **variant)
    except compiler.CompileError as e:
        raise BuildError("\n".join(filter(None, [str(e), e.output]))) from e


def linux_flags() -> list[str]:
    """LINUX64_EXTRA, plus the glibc symbol-version pins where the build links against glibc."""
    if platform.libc_ver()[0] == "glibc":
        return [*LINUX64_EXTRA, "-include", str(GLIBC_BASELINE_HEADER)]
    return list(LINUX64_EXTRA)


def compile_shared_library(sources: Path, output: Path, cc: str | None = None, sanitize: bool = False) -> str:
    """Compiles sources/all.c into the linux64 shared library; returns the compiler's messages."""
    return _compile(sources, output, cc=cc, shared=True, sanitize=sanitize, extra=linux_flags(), libs=LINUX64_LIBS)


def compile_win64_library(sources: Path, output: Path, cc: str | None = None) -> str:
    """Cross-compiles sources/all.c into a win64 DLL; returns the compiler's messages."""
    return _compile(sources, output, cc=cc, shared=True, win64=True, libs=WIN64_LIBS)


def _zip_dir(folder: Path, target: Path, date: str) -> None:
    """The FMU archive, all at once (atomic_path: never a half-written FMU, and two builds into
    one folder each write a temporary file of their own)."""
    stamp = time.strptime(date, "%Y-%m-%dT%H:%M:%SZ")[:6]
    with atomic_path(target) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for f in sorted(p for p in folder.rglob("*") if p.is_file()):
            info = zipfile.ZipInfo(f.relative_to(folder).as_posix(), date_time=stamp)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, f.read_bytes())


def _leave_header_beside_sources(header: Path, model_dir: Path) -> None:
    """A copy of the generated variables.h in the model folder (git ignores it), so editors and
    `gcc -fsyntax-only` on fmu_src/ see the value references; the build never reads it."""
    try:
        target = model_dir / "variables.h"
        if not target.is_file() or target.read_bytes() != header.read_bytes():
            shutil.copyfile(header, target)
    except OSError:
        pass  # e.g. an installed, read-only package: nothing depends on the copy


def _no_mingw_note() -> str:
    return (f"note: {compiler.mingw_name()} not found: building the FMUs for linux64 only "
            "(install Debian's gcc-mingw-w64-x86-64 for binaries/win64)")


def _write_documentation(root: Path, model_dir: Path, token: str, platforms: list[str], date: str,
                         fmi_version: int, sanitized: bool, cc: str | None) -> None:
    """documentation/ and model.png (l1_pneumatic_cosim.fmu.documentation). Its usage example runs on the
    Linux binary; a sanitizer build's needs libasan preloaded, so the example of a sanitizer
    build runs on a plain build of the same sources beside it."""
    iface = load_interface(model_dir)
    if not sanitized:
        documentation.write_documentation(root, iface, fmi_version, token, platforms, date)
        return
    with tempfile.TemporaryDirectory() as tmp:
        plain = Path(tmp)
        shutil.copytree(root / "sources", plain / "sources")
        shutil.copy2(root / "modelDescription.xml", plain / "modelDescription.xml")
        linux = PLATFORMS[fmi_version][0]
        compile_shared_library(plain / "sources", plain / "binaries" / linux / f"{model_dir.name}.so", cc)
        documentation.write_documentation(plain, iface, fmi_version, token, platforms, date)
        for f in [documentation.ICON] * (fmi_version == 2) + ["documentation"]:
            (shutil.copytree if (plain / f).is_dir() else shutil.copy2)(plain / f, root / f)


def build_fmu(name: str, out_dir: Path, cc: str | None = None, sanitize: bool = False,
              win64: bool | None = None, log: Callable[[str], None] | None = None, fmi_version: int = 2) -> BuiltFMU:
    """Builds one FMU of FMI version `fmi_version` into version_dir(out_dir, fmi_version).
    win64: cross-compile the DLL too (None: if mingw-w64 is installed and this is not a
    sanitizer build, whose runtime exists for Linux only). log: where the note on a missing
    mingw-w64 goes (default: one line on stderr, once per process)."""
    _check_version(fmi_version)
    model_dir = FMU_SRC / name
    if not (model_dir / "model.toml").is_file():
        raise BuildError(f"no model {name!r} in {FMU_SRC} (models: {', '.join(model_names())})")
    out_dir = version_dir(out_dir, fmi_version)
    out_dir.mkdir(parents=True, exist_ok=True)
    built_from = sources_digest(name, fmi_version)
    linux, windows = PLATFORMS[fmi_version]
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        guid, xml = write_sources(model_dir, root / "sources", fmi_version)
        (root / "modelDescription.xml").write_text(xml)
        if fmi_version == 2:
            _leave_header_beside_sources(root / "sources" / "variables.h", model_dir)
        mingw = mingw_compiler()
        if win64 is None:
            win64 = mingw is not None and not sanitize
            if mingw is None and not sanitize:
                (log or _note_once)(_no_mingw_note())
        if win64 and mingw is None:
            raise BuildError(f"win64 requested but {compiler.mingw_name()} is not installed")
        # the two compilers run side by side (each is a process of its own): the build's time is
        # almost all compilation
        with ThreadPoolExecutor(max_workers=2) as pool:
            linux_build = pool.submit(compile_shared_library, root / "sources",
                                      root / "binaries" / linux / f"{name}.so", cc, sanitize)
            windows_build = (pool.submit(compile_win64_library, root / "sources",
                                         root / "binaries" / windows / f"{name}.dll", mingw) if win64 else None)
            output = linux_build.result() + (windows_build.result() if windows_build else "")
        platforms = [linux, windows] if win64 else [linux]
        date = xml.split('generationDateAndTime="')[1].split('"')[0]
        _write_documentation(root, model_dir, guid, platforms, date, fmi_version, sanitize, cc)
        target = out_dir / f"{name}.fmu"
        digest_path(target).unlink(missing_ok=True)     # an FMU half written is never taken as built
        _zip_dir(root, target, date)
        with atomic_path(digest_path(target)) as tmp:   # a concurrent build may read it meanwhile
            tmp.write_text(built_from + "\n")
    return BuiltFMU(name, target, guid, output, tuple(platforms), fmi_version)


def build_all(out_dir: Path, cc: str | None = None, sanitize: bool = False,
              win64: bool | None = None, log: Callable[[str], None] | None = None,
              fmi_versions: Sequence[int] = FMI_VERSIONS) -> list[BuiltFMU]:
    """Every model in every FMI version: DIR/<name>.fmu (2.0) and DIR/fmi3/<name>.fmu (3.0)."""
    if win64 is None and mingw_compiler() is None and not sanitize:
        (log or _note_once)(_no_mingw_note())
        win64 = False
    return [build_fmu(n, out_dir, cc, sanitize, win64, log, v) for v in fmi_versions for n in model_names()]


def sources_digest(name: str, fmi_version: int = 2) -> str:
    """A hash of the contents of what an FMU of `name` is made from: its source_files and fmpy's
    FMI headers, which it compiles against."""
    h = hashlib.sha256()
    for f in [*source_files(FMU_SRC / name, fmi_version), *sorted(FMI_HEADERS_DIR.glob("*.h"))]:
        h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def digest_path(fmu: Path) -> Path:
    """The file beside an FMU that build_fmu writes with the sources_digest it was built from."""
    return fmu.with_name(fmu.name + ".sources.sha256")


def is_stale(fmu: Path, name: str, fmi_version: int = 2) -> bool:
    """True if the FMU is missing or was built from other sources than fmu_src/'s: by the digest
    build_fmu left beside it, so that a cache folder shared by two checkouts (or versions) never
    serves one the other's FMU, and a source touched without a change rebuilds nothing. An FMU
    without that digest (one copied in), or whose digest cannot be read, is stale when older than
    any of its sources; a digest that is not text is another build's."""
    if not fmu.is_file():
        return True
    try:
        return digest_path(fmu).read_text(encoding="ascii").strip() != sources_digest(name, fmi_version)
    except UnicodeDecodeError:
        return True
    except OSError:
        built = fmu.stat().st_mtime
        return any(f.stat().st_mtime > built for f in source_files(FMU_SRC / name, fmi_version))


def inputs_digest(cc: str | None = None) -> str:
    """A hash of everything build_all(out_dir, cc) makes its FMUs from: every model's sources_digest
    in every FMI version (its source_files and fmpy's FMI headers), their generation dates, the
    compilers (and whether mingw-w64 is there) and the platform. A folder built from equal
    digests is the same build, so it can be reused (tests/conftest.py keeps the test session's
    FMUs by it)."""
    h = hashlib.sha256()
    for v in FMI_VERSIONS:
        for n in model_names():
            h.update(sources_digest(n, v).encode())
    dates = [generation_date(FMU_SRC / n, v) for v in FMI_VERSIONS for n in model_names()]
    compilers = [compiler.compiler_id(c) if c else "none" for c in (cc or compiler.find_compiler(), mingw_compiler())]
    h.update("\0".join([*dates, *compilers, sys.platform, *platform.libc_ver()]).encode())
    return h.hexdigest()
