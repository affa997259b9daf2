"""Conformance and portability checks of built FMUs: ``python -m l1_pneumatic_cosim validate [FMU...]``.

Runs fmpy's validation (including the model-structure checks that simulate_fmu skips) and the
checks that tools importing these FMUs rely on: the modelDescription.xml contents, the archive
layout, the binaries' dependencies and exported symbols, a few runtime rules of FMI 2.0 and 3.0,
and that the shipped sources compile to a binary giving the same results. Without FMU arguments
it checks all six FMUs of the FMU folder: <folder>/<name>.fmu (FMI 2.0) and
<folder>/fmi3/<name>.fmu (FMI 3.0). Prints one line per check and exits with 1 if any check
failed.
"""
from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple
from xml.etree import ElementTree

from l1_pneumatic_cosim import compiler
from l1_pneumatic_cosim.fmu import build as fmu_build
from l1_pneumatic_cosim.fmu import store as fmu_store

PASS, FAIL, SKIP = "PASS", "FAIL", "SKIP"

#: the only shared libraries the linux64 binary may need
LINUX_ALLOWED_NEEDED = {"libc.so.6", "libm.so.6"}
#: the newest glibc symbol version a Linux binary may need (manylinux2014: RHEL 7, Debian 8 on)
GLIBC_BASELINE = (2, 17)
#: the most an FMU may unpack to (the declared sizes of its members, summed): a bound for
#: damaged or hostile archives; this project's FMUs unpack to about 1 MB
MAX_EXTRACTED_BYTES = 256 * 2**20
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
_SI_BASE = {"kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor", "offset"}


@dataclass
class Check:
    name: str
    status: str
    detail: str = ""


@dataclass
class Report:
    fmu: Path
    checks: list[Check] = field(default_factory=list)

    def add(self, name: str, ok: bool | None, detail: str = "") -> None:
        self.checks.append(Check(name, SKIP if ok is None else PASS if ok else FAIL, detail))

    @property
    def failed(self) -> list[Check]:
        return [c for c in self.checks if c.status == FAIL]

    def text(self) -> str:
        lines = [f"{self.fmu}:"]
        for c in self.checks:
            lines.append(f"  {c.status}  {c.name}" + (f": {c.detail}" if c.detail else ""))
        n = {s: sum(c.status == s for c in self.checks) for s in (PASS, FAIL, SKIP)}
        lines.append(f"  -> {n[PASS]} passed, {n[FAIL]} failed, {n[SKIP]} skipped")
        return "\n".join(lines)


def _run(cmd: list[str]) -> str:
    return subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=120).stdout


# --- modelDescription.xml ---------------------------------------------------------------------

def check_model_description(report: Report, folder: Path) -> None:
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    problems = validate_fmu(str(report.fmu))
    report.add("fmpy validate_fmu (schema, names, start values, combinations, units, model structure)",
               not problems, "; ".join(problems))
    if problems:
        return
    md = read_model_description(str(folder))
    root = ElementTree.parse(folder / "modelDescription.xml").getroot()
    fmi3 = md.fmiVersion.startswith("3")

    report.add(f"fmiVersion {md.fmiVersion} (2.0 or 3.0)", md.fmiVersion in ("2.0", "3.0"), md.fmiVersion)
    report.add("generationTool set", bool(md.generationTool), md.generationTool or "missing")
    date = md.generationDateAndTime or ""
    report.add("generationDateAndTime in ISO 8601 UTC", bool(re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", date)),
               date or "missing")
    structured = any(c in v.name for v in md.modelVariables for c in ".[")
    expected = "structured" if structured else "flat"
    report.add("variableNamingConvention fits the names", md.variableNamingConvention == expected,
               f"{md.variableNamingConvention} (names {'use' if structured else 'use no'} dots or brackets)")

    cs, me = md.coSimulation, md.modelExchange
    n_states = len(md.derivatives)
    report.add("CoSimulation interface, and ModelExchange exactly for models with continuous states",
               cs is not None and (me is not None) == (n_states > 0)
               and (me is None or me.modelIdentifier == cs.modelIdentifier),
               f"ModelExchange: {'yes' if me else 'no'}, {n_states} continuous states")
    get_set = [(i.canGetAndSetFMUstate, i.canSerializeFMUstate) for i in (cs, me) if i is not None]
    report.add("capabilities: FMU state get/set and serialize", all(a and b for a, b in get_set))
    report.add("canHandleVariableCommunicationStepSize declared", True,
               str(cs.canHandleVariableCommunicationStepSize).lower())
    sources = [f for bc in md.buildConfigurations for sfs in bc.sourceFileSets for f in sfs.sourceFiles]
    missing = [f for f in sources if not (folder / "sources" / f).is_file()]
    listing = "sources/buildDescription.xml" if fmi3 else "<SourceFiles>"
    report.add(f"{listing} lists sources/all.c and every listed file exists",
               "all.c" in sources and not missing, ", ".join(sources) + (f"; missing {missing}" if missing else ""))
    if fmi3:
        shipped = sorted(p.name for p in (folder / "sources").glob("fmi3*.h"))
        report.add("sources/ ships no fmi3*.h (the importer supplies them)", not shipped, ", ".join(shipped))
        independent = [v.name for v in md.modelVariables if v.causality == "independent"]
        report.add("one independent variable (time)", independent == ["time"], ", ".join(independent))

    # variables: start values exactly where FMI 2.0 / 3.0 require them
    wrong = []
    for v in md.modelVariables:
        if v.causality == "independent":
            continue
        needs = v.causality in ("parameter", "input") or v.initial in ("exact", "approx")
        if needs != (v.start is not None):
            wrong.append(v.name)
    report.add("start values exactly on inputs, parameters and initial=exact/approx", not wrong, ", ".join(wrong))

    # units: SI base-unit exponents, display units, declared types
    units = {u.name: u for u in md.unitDefinitions}
    bad_units = [u.name for u in md.unitDefinitions if u.baseUnit is None]
    report.add("<UnitDefinitions> with a <BaseUnit> for every unit", bool(units) and not bad_units, ", ".join(bad_units))
    base_attrs = {k for e in root.iter("BaseUnit") for k in e.attrib}
    report.add("base units use SI exponents only", base_attrs <= _SI_BASE, ", ".join(sorted(base_attrs - _SI_BASE)))
    display = {d.name for u in md.unitDefinitions for d in u.displayUnits}
    wanted = {"bar": "Pa", "mm": "m"}
    used = {v.declaredType.unit if v.declaredType else v.unit for v in md.modelVariables}
    absent = [d for d, base in wanted.items() if base in used and d not in display]
    report.add("display units bar (for Pa) and mm (for m)", not absent, f"missing {absent}" if absent else
               ", ".join(sorted(display)))
    report.add("<TypeDefinitions> present and used", bool(md.typeDefinitions) and
               any(v.declaredType is not None for v in md.modelVariables),
               f"{len(md.typeDefinitions)} types")

    # model structure: fmpy checked the sets; here the dependencies must name knowns: inputs,
    # continuous states and (FMI 3.0) tunable parameters
    states = {u.variable.derivative.name for u in md.derivatives if u.variable.derivative is not None}
    outputs = [v for v in md.modelVariables if v.causality == "output"]

    def known(d) -> bool:
        return d.causality == "input" or d.name in states or \
            (fmi3 and d.causality == "parameter" and d.variability == "tunable")
    bad = [u.variable.name for u in md.outputs if u.dependencies is None or not all(map(known, u.dependencies))]
    report.add("outputs: one entry each, dependencies given and all on inputs, states" +
               (" or tunable parameters" if fmi3 else ""), len(md.outputs) == len(outputs) and not bad, ", ".join(bad))
    if n_states:
        bad = [u.variable.name for u in md.derivatives if u.dependencies is None or not all(map(known, u.dependencies))]
        report.add("state derivatives: dependencies given and all on inputs, states" +
                   (" or tunable parameters" if fmi3 else ""), not bad, ", ".join(bad))
        nominals = [u.variable.derivative.nominal for u in md.derivatives]
        report.add("every continuous state has a positive nominal value",
                   all(n is not None and float(n) > 0 for n in nominals), ", ".join(map(str, nominals)))

    # log categories: every category the C code logs under is declared
    declared = {c.get("name") for c in root.iter("Category")}
    code = (folder / "sources" / "all.c").read_text(errors="replace") if (folder / "sources" / "all.c").is_file() else ""
    logged = set(re.findall(r'"(log[A-Z]\w*)"', code))
    report.add("<LogCategories> lists every category the code logs", bool(logged) and logged <= declared,
               f"logged {sorted(logged)}; undeclared {sorted(logged - declared)}" if logged - declared
               else ", ".join(sorted(declared)))


# --- archive and binaries -------------------------------------------------------------------------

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

    if so.is_file() and shutil.which("readelf"):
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
    else:
        report.add("linux64 dependencies and exports", None, "readelf not installed" if so.is_file() else "no binary")

    objdump = shutil.which("x86_64-w64-mingw32-objdump") or shutil.which("objdump")
    if dll.is_file() and objdump:
        text = subprocess.run([objdump, "-p", str(dll)], capture_output=True, text=True, timeout=60).stdout
        if "Export" not in text and "DLL Name" not in text:
            report.add("win64 imports and exports", None, f"{objdump} cannot read PE files")
        else:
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
    elif dll.is_file():
        report.add("win64 imports and exports", None, "no objdump installed")

    # no global or static mutable data in the FMU's own code
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc and (folder / "sources" / "all.c").is_file() and shutil.which("objdump"):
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
    else:
        report.add("no global or static mutable data", None, "no C compiler or objdump")


# --- documentation ------------------------------------------------------------------------------

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_size(path: Path) -> tuple[int, int] | None:
    """(width, height) of a PNG file, None if it is none (checked: signature and IHDR chunk)."""
    data = path.read_bytes()[:24] if path.is_file() else b""
    if len(data) < 24 or not data.startswith(_PNG_SIGNATURE) or data[12:16] != b"IHDR":
        return None
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


_XHTML, _MATHML = "http://www.w3.org/1999/xhtml", "http://www.w3.org/1998/Math/MathML"


def _prose(element) -> str:
    """The text of an XHTML element outside code, pre and MathML (where TeX would be left over)."""
    if element.tag in (f"{{{_XHTML}}}pre", f"{{{_XHTML}}}code", f"{{{_MATHML}}}math"):
        return element.tail or ""
    return (element.text or "") + "".join(_prose(child) for child in element) + (element.tail or "")


def _parameter_table_mismatches(root, md) -> list[str]:
    """Parameters of the modelDescription missing from the page's parameter table (the table
    whose header starts with name and has a default column) or listed with another default."""
    tables = []
    for table in root.iter(f"{{{_XHTML}}}table"):
        rows = [["".join(c.itertext()).strip() for c in tr] for tr in table.iter(f"{{{_XHTML}}}tr")]
        if rows and rows[0][:1] == ["name"] and "default" in rows[0]:
            tables.append(rows)
    if not tables:
        return ["no parameter table"]
    rows = {r[0]: r for t in tables for r in t[1:] if r}
    column = tables[0][0].index("default")
    wrong = []
    for v in md.modelVariables:
        if v.causality != "parameter":
            continue
        row = rows.get(v.name)
        if row is None or len(row) <= column:
            wrong.append(f"{v.name} missing")
        elif v.start is not None and not _same_value(row[column], v.start, _item_names(v)):
            wrong.append(f"{v.name}: {row[column]!r} vs start {v.start!r}")
    return wrong


def _item_names(variable) -> dict[str, str]:
    """An Enumeration's item values (as text) -> names; {} for other types."""
    items = getattr(getattr(variable, "declaredType", None), "items", None) or []
    return {str(item.value): item.name for item in items}


def _same_value(cell: str, start, items: dict[str, str] | None = None) -> bool:
    """A table cell (its first token, e.g. "20" or "0 (paper)") shows the start value; an
    Enumeration's may show its item's name instead."""
    token = (cell.replace("\u2212", "-").split() or [""])[0]
    try:
        return float(token) == float(start)
    except (TypeError, ValueError):
        name = (items or {}).get(str(start))
        return str(start) in cell or (name is not None and name in cell)


def check_documentation(report: Report, folder: Path, md) -> None:
    """documentation/index.html (well-formed, naming the model and every variable, with a usage
    example and images that exist), the licence and, for FMI 2.0, the model.png icon."""
    docs = folder / "documentation"
    index = docs / "index.html"
    report.add("documentation/index.html present", index.is_file())
    if index.is_file():
        try:
            root = ElementTree.parse(index).getroot()
        except ElementTree.ParseError as e:
            report.add("documentation/index.html is well-formed (X)HTML", False, str(e))
            root = None
        if root is not None:
            ns = {"h": "http://www.w3.org/1999/xhtml"}
            title = root.findtext(".//h:title", default="", namespaces=ns)
            text = "".join(root.itertext())
            report.add("documentation/index.html is well-formed XHTML with a title naming the model",
                       md.modelName in title or md.coSimulation.modelIdentifier in title, title)
            missing = [v.name for v in md.modelVariables if v.causality != "independent"
                       and v.name not in text and re.sub(r"_\d+$", "", v.name) not in text]
            report.add("documentation/index.html documents every variable", not missing, ", ".join(missing[:8]))
            report.add("documentation/index.html has a usage example (fmpy simulate_fmu)", "simulate_fmu(" in text)
            images = [img.get("src", "") for img in root.iter("{http://www.w3.org/1999/xhtml}img")]
            bad = [src for src in images if png_size(docs / src) is None]
            report.add("documentation/index.html shows a reference plot; every image it shows is a PNG in the FMU",
                       bool(images) and not bad, ", ".join(bad) if bad else ", ".join(images))
            equations = sum(1 for _ in root.iter(f"{{{_MATHML}}}math"))
            tex = sorted(set(re.findall(r"\$|\\[A-Za-z]+", _prose(root))))
            report.add("documentation/index.html renders its equations as MathML (no TeX left in the text)",
                       equations > 0 and not tex, f"{equations} equations" + (f"; TeX: {' '.join(tex[:6])}" if tex else ""))
            wrong = _parameter_table_mismatches(root, md)
            report.add("documentation/index.html lists every parameter at its modelDescription.xml start value",
                       not wrong, ", ".join(wrong[:6]))
    licences = [docs / "LICENSE.txt", docs / "licenses" / "license.txt"]
    texts = [f.read_text(errors="replace") if f.is_file() else "" for f in licences]
    report.add("documentation/LICENSE.txt and licenses/license.txt (FMI 3.0 section 2.5): the same licence",
               all("Copyright" in t for t in texts) and texts[0] == texts[1],
               ", ".join(f.relative_to(folder).as_posix() for f, t in zip(licences, texts) if not t) or "")
    if not md.fmiVersion.startswith("3"):
        size = png_size(folder / "model.png")
        report.add("model.png (the FMI 2.0 icon) is a PNG of 16-1024 px", size is not None and
                   all(16 <= n <= 1024 for n in size), "missing or no PNG" if size is None else f"{size[0]}x{size[1]}")


# --- runtime rules --------------------------------------------------------------------------------

def _load_binary(report: Report, so: Path, platform: str) -> ctypes.CDLL | None:
    """The FMU's binary so, loaded; None (the runtime rules reported as not checked) where there is
    none or it is a sanitizer build that needs libasan preloaded."""
    import os

    if not so.is_file():
        report.add("runtime rules", None, f"no {platform} binary")
        return None
    if b"__asan_init" in so.read_bytes() and "libasan" not in os.environ.get("LD_PRELOAD", ""):
        report.add("runtime rules", None, "sanitizer build: loadable only with libasan preloaded")
        return None
    return ctypes.CDLL(str(so))


class _Logged(NamedTuple):
    env: int
    status: int
    instance: bytes  # the instance name the FMU passed (FMI 2.0; b"" in FMI 3.0, whose logger has none)


class _Fmi2Runtime:
    """The FMI 2.0 calls of check_runtime (Co-Simulation), through ctypes."""
    prefix, platform, token_name, env_name = "fmi2", "linux64", "GUID", "componentEnvironment"
    instantiate_name = "fmi2Instantiate"
    checks_wrong_token = False
    logs_instance_name = True
    run_check = "a run, terminate, reset (time back to 0) and a second run"

    def __init__(self, dll: ctypes.CDLL, folder: Path):
        from fmpy import calloc, free
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                               fmi2CallbackLoggerTYPE)
        self.dll, self.seen = dll, []
        self._logger = fmi2CallbackLoggerTYPE(lambda env, name, status, cat, msg: self.seen.append(
            _Logged(env or 0, status, name)))
        self._cb = fmi2CallbackFunctions()
        self._cb.logger = self._logger
        self._cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._cb.componentEnvironment = 0x5A5A
        dll.fmi2GetTypesPlatform.restype = dll.fmi2GetVersion.restype = ctypes.c_char_p
        dll.fmi2Instantiate.restype = ctypes.c_void_p
        dll.fmi2Instantiate.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p,
                                        ctypes.POINTER(fmi2CallbackFunctions), ctypes.c_int, ctypes.c_int]
        for f in ("fmi2FreeInstance", "fmi2Reset", "fmi2Terminate", "fmi2EnterInitializationMode",
                  "fmi2ExitInitializationMode"):
            getattr(dll, f).argtypes = [ctypes.c_void_p]
        dll.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        dll.fmi2SetupExperiment.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_double,
                                            ctypes.c_int, ctypes.c_double]

    def strings(self) -> list[tuple[str, bytes, str]]:
        return [("fmi2GetTypesPlatform", self.dll.fmi2GetTypesPlatform(), "default"),
                ("fmi2GetVersion", self.dll.fmi2GetVersion(), "2.0")]

    def instantiate(self, name, token: str):
        return self.dll.fmi2Instantiate(name, 1, token.encode(), b"file:///nonexistent", ctypes.byref(self._cb), 0, 1)

    def step(self, c, t: float) -> bool | int:
        return self.dll.fmi2DoStep(c, t, 1e-3, 1)

    def step_went_to_the_end(self) -> bool:
        return True  # FMI 2.0's fmi2DoStep reports nothing more than its status

    def initialize(self, c) -> bool:
        d = self.dll
        return d.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == 0 and d.fmi2EnterInitializationMode(c) == 0 \
            and d.fmi2ExitInitializationMode(c) == 0

    def terminate_and_reset(self, c) -> bool:
        return self.dll.fmi2Terminate(c) == 0 and self.dll.fmi2Reset(c) == 0

    def free(self, c) -> None:
        self.dll.fmi2FreeInstance(c)


class _Fmi3Runtime:
    """The FMI 3.0 calls of check_runtime (Co-Simulation), through ctypes."""
    prefix, platform, token_name, env_name = "fmi3", "x86_64-linux", "instantiationToken", "instanceEnvironment"
    instantiate_name = "fmi3InstantiateCoSimulation"
    checks_wrong_token = True
    logs_instance_name = False
    run_check = ("a run (lastSuccessfulTime = t + h, no event / termination / early return), terminate, reset and a "
                 "second run")

    def __init__(self, dll: ctypes.CDLL, folder: Path):
        from fmpy.fmi3 import fmi3LogMessageCallback
        self.dll, self.seen, self.folder = dll, [], folder
        self._logger = fmi3LogMessageCallback(lambda env, status, cat, msg: self.seen.append(
            _Logged(env or 0, status, b"")))
        P, B, D = ctypes.c_void_p, ctypes.c_bool, ctypes.c_double
        dll.fmi3GetVersion.restype = ctypes.c_char_p
        dll.fmi3InstantiateCoSimulation.restype = P
        dll.fmi3InstantiateCoSimulation.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, B, B, B, B, P,
                                                    ctypes.c_size_t, P, fmi3LogMessageCallback, P]
        for f in ("fmi3FreeInstance", "fmi3Reset", "fmi3Terminate", "fmi3ExitInitializationMode"):
            getattr(dll, f).argtypes = [P]
        dll.fmi3EnterInitializationMode.argtypes = [P, B, D, D, B, D]
        dll.fmi3DoStep.argtypes = [P, D, D, B, ctypes.POINTER(B), ctypes.POINTER(B), ctypes.POINTER(B),
                                   ctypes.POINTER(D)]
        self._flags = [B(), B(), B(), D()]  # eventHandlingNeeded, terminateSimulation, earlyReturn, lastSuccessfulTime
        self._t = 0.0

    def strings(self) -> list[tuple[str, bytes, str]]:
        return [("fmi3GetVersion", self.dll.fmi3GetVersion(), "3.0")]

    def instantiate(self, name, token: str):
        return self.dll.fmi3InstantiateCoSimulation(name, token.encode(), f"{self.folder}/resources/".encode(), False,
                                                    False, False, False, None, 0, 0x5A5A, self._logger, None)

    def step(self, c, t: float) -> int:
        self._t = t
        return self.dll.fmi3DoStep(c, t, 1e-3, True, *map(ctypes.byref, self._flags))

    def step_went_to_the_end(self) -> bool:
        event, terminate, early, last = (f.value for f in self._flags)
        return abs(last - (self._t + 1e-3)) < 1e-15 and not (event or terminate or early)

    def initialize(self, c) -> bool:
        return self.dll.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0) == 0 \
            and self.dll.fmi3ExitInitializationMode(c) == 0

    def terminate_and_reset(self, c) -> bool:
        return self.dll.fmi3Terminate(c) == 0 and self.dll.fmi3Reset(c) == 0

    def free(self, c) -> None:
        self.dll.fmi3FreeInstance(c)


def check_runtime(report: Report, folder: Path, token: str, identifier: str, fmi_version: str = "2.0") -> None:
    """Loads the Linux binary and checks, on the Co-Simulation interface of FMI `fmi_version`,
    rules that compliance checkers exercise; the calls of each version are in its adapter."""
    adapter = _Fmi3Runtime if fmi_version.startswith("3") else _Fmi2Runtime
    dll = _load_binary(report, binary_paths(folder, identifier, fmi_version)[0], adapter.platform)
    if dll is None:
        return
    rt = adapter(dll, folder)
    for function, got, want in rt.strings():
        report.add(f'{function} returns "{want}"', got == want.encode(), repr(got))
    if rt.checks_wrong_token:
        rt.seen.clear()
        wrong = rt.instantiate(b"validate", "{not-the-token}")
        report.add(f"{rt.instantiate_name} refuses another {rt.token_name}, with a message",
                   not wrong and bool(rt.seen) and rt.seen[-1].status == 3)
    name = ctypes.create_string_buffer(b"validate-instance")
    c = rt.instantiate(name, token)
    report.add(f"{rt.instantiate_name} with the {rt.token_name} of modelDescription.xml", bool(c))
    if not c:
        return
    ctypes.memset(name, ord("x"), len(name) - 1)  # the host reuses its string
    rt.seen.clear()
    status = rt.step(c, 0.0)  # out of order: must log
    seen = rt.seen
    report.add(f"an out-of-order call returns {rt.prefix}Error with a log message", status == 3 and bool(seen))
    if rt.logs_instance_name:
        report.add("the instance name is copied at instantiation", bool(seen) and seen[-1].instance == b"validate-instance",
                   repr(seen[-1].instance) if seen else "no message")
    report.add(f"the host's {rt.env_name} is passed to the logger", bool(seen) and seen[-1].env == 0x5A5A)
    ok = rt.initialize(c) and rt.step(c, 0.0) == 0 and rt.step_went_to_the_end() and rt.terminate_and_reset(c) \
        and rt.initialize(c) and rt.step(c, 0.0) == 0
    report.add(rt.run_check, ok)
    rt.free(c)


# --- sources ------------------------------------------------------------------------------------

def check_sources_compile(report: Report, folder: Path) -> None:
    """Builds the binary from sources/ the way a tool does (fmpy's CMake build) and compares a
    short simulation with the shipped binary's."""
    if not shutil.which("cmake"):
        report.add("the source FMU compiles with fmpy and matches the binary", None, "cmake not installed")
        return
    if fmu_build.compiler.find_compiler() is None:     # e.g. a wheel install: pip's cmake, no gcc
        report.add("the source FMU compiles with fmpy and matches the binary", None, "no C compiler for CMake")
        return
    import numpy as np
    from fmpy import simulate_fmu
    from fmpy.build import build_platform_binary

    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "fmu"
        shutil.copytree(folder, src)
        shutil.rmtree(src / "binaries")
        try:
            with compiler.quiet_stdout():   # CMake writes to the process's stdout
                build_platform_binary(src, _mkdir(Path(tmp) / "build"))
        except Exception as e:  # the compiler's output went to the terminal
            report.add("the source FMU compiles with fmpy (CMake)", False, str(e))
            return
        kwargs = dict(stop_time=0.2, output_interval=1e-3, validate=False, input=excitation(folder, 0.2))
        shipped = simulate_fmu(str(folder), **kwargs)
        built = simulate_fmu(str(src), **kwargs)
    names = [n for n in shipped.dtype.names if n != "time"]
    same = all(np.array_equal(shipped[n], built[n]) for n in names)
    report.add("the source FMU compiles with fmpy (CMake) and simulates bit-identically", same,
               f"{len(shipped)} points, {len(names)} outputs")


_SCALES = {"V": 2.0, "N": 50.0, "Pa": 1e4, "m": 0.01, "m/s": 0.05}


def excitation(folder: Path, stop: float):
    """A deterministic input signal for every input: its start value plus a sine of a size that
    fits its unit, so that a comparison of two binaries exercises the model."""
    import numpy as np
    from fmpy import read_model_description

    md = read_model_description(str(folder))
    inputs = [v for v in md.modelVariables if v.causality == "input" and v.type in ("Real", "Float64")]
    t = np.linspace(0.0, stop, 201)
    signal = np.zeros(len(t), dtype=[("time", float)] + [(v.name, float) for v in inputs])
    signal["time"] = t
    for i, v in enumerate(inputs):
        unit = v.declaredType.unit if v.declaredType else v.unit
        signal[v.name] = float(v.start) + _SCALES.get(unit, 0.1) * np.sin(2 * np.pi * (3.0 + i) * t)
    return signal


def _mkdir(p: Path) -> Path:
    p.mkdir(parents=True, exist_ok=True)
    return p


# --- entry points -------------------------------------------------------------------------------

def _megabytes(n: int) -> str:
    return f"{n / 2**20:.1f} MiB"


def extract_archive(report: Report, fmu: Path, folder: Path, limit: int = MAX_EXTRACTED_BYTES) -> bool:
    """Unpacks the FMU into folder; False (with one FAIL line saying why) for a file that is
    missing or no ZIP archive, an archive that would unpack to more than `limit` bytes (checked
    on the sizes the archive declares, before anything is written: zipfile never unpacks a
    member beyond its declared size), unsafe paths, or a damaged member (bad CRC, broken
    compressed data)."""
    if not fmu.exists():
        report.add("the FMU file exists", False, "no such file")
        return False
    if not fmu.is_file() or not zipfile.is_zipfile(fmu):
        report.add("the file is a ZIP archive", False, "a folder" if fmu.is_dir() else "")
        return False
    try:
        with zipfile.ZipFile(fmu) as zf:
            infos = zf.infolist()
            bad = [i.filename for i in infos if "\\" in i.filename or i.filename.startswith("/")
                   or ".." in i.filename.split("/")]
            report.add("archive paths are relative with forward slashes", not bad, ", ".join(bad))
            if bad:
                return False
            size = sum(i.file_size for i in infos)
            report.add(f"archive unpacks to at most {_megabytes(limit)}", size <= limit, _megabytes(size))
            if size > limit:
                return False
            odd = [i.filename for i in infos if i.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED)
                   or i.flag_bits & 0x1]
            report.add("members stored or deflated, none encrypted (FMI 3.0 section 2.5)", not odd, ", ".join(odd))
            if odd:
                return False
            zf.extractall(folder)
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError) as e:
        report.add("archive members unpack intact (CRC and compressed data)", False, f"{type(e).__name__}: {e}")
        return False
    return True


def validate(fmu: Path, compile_sources: bool = True) -> Report:
    """Every check on one FMU. Never raises for a bad FMU: what stops the checks (a damaged
    archive, a description the checks cannot read) is a FAIL line of the report."""
    fmu = Path(fmu)
    report = Report(fmu)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        if not extract_archive(report, fmu, folder):
            return report
        try:
            _check_extracted(report, folder, compile_sources)
        except Exception as e:  # an FMU malformed in a way no check foresaw: report it, go on with the next FMU
            report.add("the checks ran to the end", False, f"stopped by {type(e).__name__}: {e}")
    return report


def _check_extracted(report: Report, folder: Path, compile_sources: bool) -> None:
    from fmpy import read_model_description

    check_model_description(report, folder)
    try:
        md = read_model_description(str(folder))
    except Exception as e:
        report.add("modelDescription.xml readable", False, str(e))
        return
    identifier = md.coSimulation.modelIdentifier
    check_documentation(report, folder, md)
    check_binaries(report, folder, identifier, md.fmiVersion, md.modelExchange is not None)
    token = md.instantiationToken if md.fmiVersion.startswith("3") else md.guid
    check_runtime(report, folder, token, identifier, md.fmiVersion)
    if compile_sources:
        check_sources_compile(report, folder)


def cmd_validate(args) -> int:
    """The FMUs given, else the six of the FMU folder, FMI 2.0 and 3.0 (built there first
    unless --no-build)."""
    fmus = [Path(f) for f in args.fmus] or [
        path for version in fmu_build.FMI_VERSIONS
        for path in fmu_store.ensure_fmus(fmu_store.MODELS, args.fmu_dir, build=not args.no_build,
                                          log=lambda m: print(m, file=sys.stderr), fmi_version=version).values()]
    failed = 0
    for fmu in fmus:
        report = validate(fmu, compile_sources=not args.no_compile)
        print(report.text())
        failed += bool(report.failed)
    print(f"{len(fmus) - failed} of {len(fmus)} FMUs passed")
    return 1 if failed else 0


def add_parser(subparsers, parents) -> None:
    p = subparsers.add_parser("validate", help="check built FMUs for FMI 2.0 / 3.0 conformance and portability",
                              parents=parents)
    p.add_argument("fmus", nargs="*", help="FMU files (default: the FMUs of the FMU folder)")
    p.add_argument("--no-compile", action="store_true", help="skip compiling the sources with fmpy (needs cmake)")
    p.set_defaults(func=cmd_validate)
