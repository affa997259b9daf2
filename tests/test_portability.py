"""The FMU binaries load on the machines the FMI ecosystem targets: every Linux .so needs only
libc/libm at glibc symbol versions up to 2.17 (manylinux2014), every win64 DLL imports only
KERNEL32 and msvcrt. Read here with pyelftools and pefile, independently of `cosim validate`
(which uses readelf and objdump)."""
from __future__ import annotations

import io
import shutil
import zipfile
from pathlib import Path

import pytest

from l1_pneumatic_cosim import compiler
from l1_pneumatic_cosim.fmu import build as fmu_build
from fmu_util import SANITIZED

elffile = pytest.importorskip("elftools.elf.elffile")
pefile = pytest.importorskip("pefile")

MODELS = ["PneumaticActuator", "L1FuzzyController", "PIDController"]
#: the shared libraries and symbol versions a portable Linux binary may need
ALLOWED_LIBRARIES = {"libc.so.6", "libm.so.6"}
BASELINE = (2, 17)
ALLOWED_DLLS = {"kernel32.dll", "msvcrt.dll"}


@pytest.fixture(params=[(m, v) for v in (2, 3) for m in MODELS], ids=lambda p: f"{p[0]}-fmi{p[1]}")
def binaries(request, fmu_dir) -> dict[str, bytes]:
    """archive path -> bytes of every binary in one FMU."""
    model, version = request.param
    with zipfile.ZipFile(fmu_build.version_dir(fmu_dir, version) / f"{model}.fmu") as zf:
        return {n: zf.read(n) for n in zf.namelist() if n.startswith("binaries/") and not n.endswith("/")}


def elf_needs(data: bytes) -> tuple[set[str], dict[str, str]]:
    """(DT_NEEDED libraries, {undefined symbol: the version it is bound to}) of an ELF file."""
    elf = elffile.ELFFile(io.BytesIO(data))
    needed = {t.needed for t in elf.get_section_by_name(".dynamic").iter_tags() if t.entry.d_tag == "DT_NEEDED"}
    dynsym = elf.get_section_by_name(".dynsym")
    versym = elf.get_section_by_name(".gnu.version")
    verneed = elf.get_section_by_name(".gnu.version_r")
    bound = {}
    for i, sym in enumerate(dynsym.iter_symbols()):
        if sym["st_shndx"] != "SHN_UNDEF" or not sym.name:
            continue
        ndx = versym.get_symbol(i)["ndx"]
        if isinstance(ndx, int) and ndx > 1:
            _, aux = verneed.get_version(ndx)
            bound[sym.name] = aux.name
        else:
            bound[sym.name] = "(unversioned)"
    return needed, bound


def too_new(bound: dict[str, str]) -> dict[str, str]:
    def version(name: str) -> tuple[int, ...]:
        assert name.startswith("GLIBC_"), name  # libc and libm version their symbols GLIBC_x.y
        return tuple(int(p) for p in name.removeprefix("GLIBC_").split("."))
    return {s: v for s, v in bound.items() if v != "(unversioned)" and version(v) > BASELINE}


def dll_imports(data: bytes) -> set[str]:
    pe = pefile.PE(data=data, fast_load=True)
    pe.parse_data_directories(directories=[pefile.DIRECTORY_ENTRY["IMAGE_DIRECTORY_ENTRY_IMPORT"]])
    assert pe.FILE_HEADER.Machine == pefile.MACHINE_TYPE["IMAGE_FILE_MACHINE_AMD64"]
    return {entry.dll.decode().lower() for entry in getattr(pe, "DIRECTORY_ENTRY_IMPORT", [])}


@pytest.mark.skipif(SANITIZED, reason="the sanitizer build needs libasan")
def test_linux_binaries_need_only_libc_and_libm_up_to_glibc_2_17(binaries):
    shared = {n: b for n, b in binaries.items() if n.endswith(".so")}
    assert len(shared) == 1
    for name, data in shared.items():
        needed, bound = elf_needs(data)
        assert needed <= ALLOWED_LIBRARIES, name
        assert {"exp", "log", "pow"} & set(bound), "the check looks at the math functions the models call"
        assert not too_new(bound), f"{name} binds {too_new(bound)}"


def test_windows_binaries_import_only_kernel32_and_msvcrt(binaries):
    dlls = {n: b for n, b in binaries.items() if n.endswith(".dll")}
    if not dlls:
        pytest.skip("built without mingw-w64")
    for name, data in dlls.items():
        imports = dll_imports(data)
        assert "kernel32.dll" in imports and imports <= ALLOWED_DLLS, f"{name}: {sorted(imports)}"


def _library(tmp_path: Path, pinned: bool) -> bytes:
    src = tmp_path / "uses_libm.c"
    src.write_text("#include <math.h>\ndouble f(double x) { return exp(x) + log(x) + pow(x, 0.5); }\n")
    extra = ["-include", str(fmu_build.GLIBC_BASELINE_HEADER)] if pinned else []
    out = tmp_path / f"uses_libm{'-pinned' if pinned else ''}.so"
    compiler.compile_c([src], out, shared=True, extra=extra, libs=["-lm"])
    return out.read_bytes()


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_the_check_catches_an_unpinned_binary_and_the_header_pins_it(tmp_path):
    """On a glibc >= 2.29 machine a plain build binds exp/log/pow to GLIBC_2.29, which the check
    must report; the force-included header binds them to GLIBC_2.2.5."""
    import platform
    if platform.libc_ver()[0] != "glibc" or tuple(map(int, platform.libc_ver()[1].split("."))) < (2, 29):
        pytest.skip("needs glibc >= 2.29, where the new symbol versions exist")
    _, plain = elf_needs(_library(tmp_path, pinned=False))
    assert too_new(plain) == {"exp": "GLIBC_2.29", "log": "GLIBC_2.29", "pow": "GLIBC_2.29"}
    _, pinned = elf_needs(_library(tmp_path, pinned=True))
    assert {pinned[f] for f in ("exp", "log", "pow")} == {"GLIBC_2.2.5"} and not too_new(pinned)


def test_the_pinned_functions_compute_the_same_values(tmp_path):
    """The baseline versions are the same functions (glibc keeps the old ones as wrappers of
    the new code), checked on a spread of arguments bit for bit."""
    import ctypes
    import platform
    if platform.libc_ver()[0] != "glibc":
        pytest.skip("glibc only")
    libs = []
    for pinned in (False, True):
        path = tmp_path / f"lib{int(pinned)}.so"
        path.write_bytes(_library(tmp_path, pinned))
        lib = ctypes.CDLL(str(path))
        lib.f.restype, lib.f.argtypes = ctypes.c_double, [ctypes.c_double]
        libs.append(lib)
    xs = [1e-300, 1e-9, 0.1, 0.5, 1.0, 2.0, 3.14159, 17.5, 100.0, 700.0]
    assert [libs[0].f(x) for x in xs] == [libs[1].f(x) for x in xs]
