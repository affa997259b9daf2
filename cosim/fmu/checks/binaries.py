"""The binaries: present, needing only the C runtime (glibc 2.17 on Linux), exporting exactly
the FMI functions, with no global mutable data."""
from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from pathlib import Path

from l1_pneumatic_cosim.fmu import build as fmu_build
from l1_pneumatic_cosim.fmu.checks.report import Report

#: the only shared libraries the linux64 binary may need
LINUX_ALLOWED_NEEDED = {"libc.so.6", "libm.so.6"}
#: the newest glibc symbol version a Linux binary may need (manylinux2014: RHEL 7, Debian 8 on)
GLIBC_BASELINE = (2, 17)
#: the only DLLs the win64 binary may import (the C runtime and the kernel, shipped with Windows)
WIN64_ALLOWED_IMPORTS = {"kernel32.dll", "msvcrt.dll"}
#: every function of the FMI 2.0 co-simulation API
FMI2_CS_FUNCTIONS = {
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate", "fmi2FreeInstance",
    "fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate",
    "fmi2Reset", "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal",
    "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate",
    "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives",
    "fmi2DoStep", "fmi2CancelStep", "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus", "fmi2GetStringStatus",
}
#: the functions FMI 2.0 adds for Model Exchange (exported by FMUs that have continuous states)
FMI2_ME_FUNCTIONS = {
    "fmi2EnterEventMode", "fmi2NewDiscreteStates", "fmi2EnterContinuousTimeMode", "fmi2CompletedIntegratorStep",
    "fmi2SetTime", "fmi2SetContinuousStates", "fmi2GetDerivatives", "fmi2GetEventIndicators",
    "fmi2GetContinuousStates", "fmi2GetNominalsOfContinuousStates",
}


def _fmi3_functions() -> frozenset[str]:
    """Every function fmi3Functions.h declares: an FMI 3.0 FMU must export all of them (section 2.5)."""
    header = (fmu_build.FMI_HEADERS_DIR / "fmi3Functions.h").read_text()
    return frozenset(re.findall(r"FMI3_Export\s+fmi3\w+TYPE\s+(fmi3\w+);", header))


FMI3_FUNCTIONS = _fmi3_functions()


def expected_exports(fmi_version: str, model_exchange: bool) -> set[str]:
    """The functions a binary of this project exports: FMI 2.0 co-simulation (and Model
    Exchange where the FMU has it); FMI 3.0 all of fmi3Functions.h."""
    if fmi_version.startswith("3"):
        return set(FMI3_FUNCTIONS)
    return FMI2_CS_FUNCTIONS | (FMI2_ME_FUNCTIONS if model_exchange else set())


def _run(cmd: list[str]) -> str:
    return subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=120).stdout


def binary_paths(folder: Path, identifier: str, fmi_version: str) -> tuple[Path, Path]:
    """The Linux and Windows binaries of an extracted FMU of this FMI version."""
    linux, windows = fmu_build.PLATFORMS[3 if fmi_version.startswith("3") else 2]
    return (folder / "binaries" / linux / f"{identifier}.so", folder / "binaries" / windows / f"{identifier}.dll")


def glibc_version(name: str) -> tuple[int, ...] | None:
    """(2, 29) for "GLIBC_2.29", None for a version of another library."""
    m = re.fullmatch(r"GLIBC_(\d+(?:\.\d+)*)", name)
    return tuple(map(int, m.group(1).split("."))) if m else None


def glibc_too_new(dyn_syms: str) -> list[str]:
    """The symbols of `readelf --dyn-syms -W` output bound to a glibc version newer than
    GLIBC_BASELINE, as "exp@GLIBC_2.29"."""
    found = re.findall(r"\s(\w+)@+(GLIBC_[\d.]+)", dyn_syms)
    return sorted({f"{sym}@{ver}" for sym, ver in found if (glibc_version(ver) or ()) > GLIBC_BASELINE})


def check_binaries(report: Report, folder: Path, identifier: str, fmi_version: str = "2.0",
                   model_exchange: bool = False) -> None:
    so, dll = binary_paths(folder, identifier, fmi_version)
    functions = expected_exports(fmi_version, model_exchange)
    prefix = "fmi3" if fmi_version.startswith("3") else "fmi2"
    report.add(f"binaries/{so.parent.name}/<id>.so present", so.is_file())
    sanitized = so.is_file() and b"__asan_init" in so.read_bytes()  # a `cosim build --sanitize` FMU
    report.add(f"binaries/{dll.parent.name}/<id>.dll present", None if sanitized and not dll.is_file() else dll.is_file(),
               "sanitizer build: Linux only" if sanitized and not dll.is_file() else "")
    report.add("sources/all.c (single-file amalgamation) present", (folder / "sources" / "all.c").is_file())
    _check_linux_binary(report, so, functions, prefix, sanitized)
    _check_windows_binary(report, dll, functions, prefix)
    _check_no_mutable_data(report, folder)


def _check_linux_binary(report: Report, so: Path, functions: set, prefix: str, sanitized: bool) -> None:
    """What the .so needs (libraries, glibc symbol versions) and what it exports (readelf)."""
    if not (so.is_file() and shutil.which("readelf")):
        report.add("linux64 dependencies and exports", None, "readelf not installed" if so.is_file() else "no binary")
        return
    dyn = _run(["readelf", "-d", str(so)])
    needed = set(re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", dyn))
    if sanitized:
        report.add("linux64 needs only libc and libm", None, "sanitizer build: " + ", ".join(sorted(needed)))
    else:
        report.add("linux64 needs only libc and libm", needed <= LINUX_ALLOWED_NEEDED, ", ".join(sorted(needed)))
    syms = _run(["readelf", "--dyn-syms", "-W", str(so)])
    too_new = glibc_too_new(syms)
    report.add(f"linux needs no glibc symbol version above GLIBC_{'.'.join(map(str, GLIBC_BASELINE))}",
               not too_new, ", ".join(too_new) if too_new else "loads on glibc >= 2.17")
    exported = {parts[7] for parts in (line.split() for line in syms.splitlines())
                if len(parts) >= 8 and parts[6] != "UND" and parts[4] in ("GLOBAL", "WEAK")
                and parts[5] == "DEFAULT" and parts[3] in ("FUNC", "OBJECT")}
    exported = {s.split("@")[0] for s in exported}
    extra, missing = exported - functions, functions - exported
    report.add(f"linux exports exactly the {prefix}* functions", sanitized or (not extra and not missing),
               f"extra {sorted(extra)[:8]} missing {sorted(missing)}" if (extra or missing) and not sanitized else
               f"{len(exported & functions)} functions")


def _check_windows_binary(report: Report, dll: Path, functions: set, prefix: str) -> None:
    """What the .dll imports and exports (objdump -p)."""
    objdump = shutil.which("x86_64-w64-mingw32-objdump") or shutil.which("objdump")
    if not dll.is_file():
        return
    if not objdump:
        report.add("win64 imports and exports", None, "no objdump installed")
        return
    text = subprocess.run([objdump, "-p", str(dll)], capture_output=True, text=True, timeout=60).stdout
    if "Export" not in text and "DLL Name" not in text:
        report.add("win64 imports and exports", None, f"{objdump} cannot read PE files")
        return
    imports = {m.lower() for m in re.findall(r"DLL Name: (\S+)", text)}
    report.add("win64 imports only KERNEL32 and msvcrt (libgcc linked statically)",
               imports <= WIN64_ALLOWED_IMPORTS, ", ".join(sorted(imports)))
    table = text.split("[Ordinal/Name Pointer] Table")[-1].split("\n\n")[0] \
        if "[Ordinal/Name Pointer] Table" in text else ""
    exported = set(re.findall(r"\[\s*\d+\]\s+(\w+)", table))
    extra, missing = exported - functions, functions - exported
    report.add(f"windows exports exactly the {prefix}* functions", not extra and not missing,
               f"extra {sorted(extra)[:8]} missing {sorted(missing)}" if extra or missing else
               f"{len(exported)} functions")


def _check_no_mutable_data(report: Report, folder: Path) -> None:
    """No global or static mutable data in the FMU's own code: sources/all.c compiled here, its
    objects only in .rodata/.data.rel.ro (objdump -t)."""
    cc = shutil.which("gcc") or shutil.which("cc")
    if not (cc and (folder / "sources" / "all.c").is_file() and shutil.which("objdump")):
        report.add("no global or static mutable data", None, "no C compiler or objdump")
        return
    with tempfile.TemporaryDirectory() as tmp:
        obj = Path(tmp) / "all.o"
        subprocess.run([cc, "-std=c99", "-O2", "-fPIC", f"-I{folder / 'sources'}", f"-I{fmu_build.FMI_HEADERS_DIR}", "-c",
                        str(folder / "sources" / "all.c"), "-o", str(obj)], check=True, capture_output=True,
                       timeout=120)
        table = _run(["objdump", "-t", str(obj)])
    mutable = [line.split()[-1] for line in table.splitlines()
               if re.search(r"\s(\.data|\.bss|\*COM\*)(\.\S*)?\s", line) and ".data.rel.ro" not in line
               and " O " in line]
    report.add("no global or static mutable data (objects only in .rodata/.data.rel.ro)", not mutable,
               ", ".join(mutable))
