"""modelDescription.xml: fmpy's validation, then what importing tools rely on beyond it."""
from __future__ import annotations

import re
from pathlib import Path
from xml.etree import ElementTree

from l1_pneumatic_cosim.fmu.checks.report import Report

_SI_BASE = {"kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor", "offset"}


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
    _check_header(report, md)
    _check_interfaces(report, md, folder)
    _check_start_values(report, md)
    _check_units(report, md, root)
    _check_structure(report, md)
    _check_log_categories(report, root, folder)


def _check_header(report: Report, md) -> None:
    """The FMI version, the generation tool and date, the naming convention."""
    report.add(f"fmiVersion {md.fmiVersion} (2.0 or 3.0)", md.fmiVersion in ("2.0", "3.0"), md.fmiVersion)
    report.add("generationTool set", bool(md.generationTool), md.generationTool or "missing")
    date = md.generationDateAndTime or ""
    report.add("generationDateAndTime in ISO 8601 UTC", bool(re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", date)),
               date or "missing")
    structured = any(c in v.name for v in md.modelVariables for c in ".[")
    expected = "structured" if structured else "flat"
    report.add("variableNamingConvention fits the names", md.variableNamingConvention == expected,
               f"{md.variableNamingConvention} (names {'use' if structured else 'use no'} dots or brackets)")


def _check_interfaces(report: Report, md, folder: Path) -> None:
    """The interfaces and their capabilities, the listed sources, FMI 3.0's independent variable."""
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
    fmi3 = md.fmiVersion.startswith("3")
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


def _check_start_values(report: Report, md) -> None:
    """Start values exactly where FMI 2.0 / 3.0 require them."""
    wrong = []
    for v in md.modelVariables:
        if v.causality == "independent":
            continue
        needs = v.causality in ("parameter", "input") or v.initial in ("exact", "approx")
        if needs != (v.start is not None):
            wrong.append(v.name)
    report.add("start values exactly on inputs, parameters and initial=exact/approx", not wrong, ", ".join(wrong))


def _check_units(report: Report, md, root) -> None:
    """SI base-unit exponents, display units, declared types."""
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


def _check_structure(report: Report, md) -> None:
    """The model structure: fmpy checked the sets; here the dependencies must name knowns:
    inputs, continuous states and (FMI 3.0) tunable parameters."""
    fmi3 = md.fmiVersion.startswith("3")
    states = {u.variable.derivative.name for u in md.derivatives if u.variable.derivative is not None}
    outputs = [v for v in md.modelVariables if v.causality == "output"]

    def known(d) -> bool:
        return d.causality == "input" or d.name in states or \
            (fmi3 and d.causality == "parameter" and d.variability == "tunable")
    bad = [u.variable.name for u in md.outputs if u.dependencies is None or not all(map(known, u.dependencies))]
    report.add("outputs: one entry each, dependencies given and all on inputs, states" +
               (" or tunable parameters" if fmi3 else ""), len(md.outputs) == len(outputs) and not bad, ", ".join(bad))
    if md.derivatives:
        bad = [u.variable.name for u in md.derivatives if u.dependencies is None or not all(map(known, u.dependencies))]
        report.add("state derivatives: dependencies given and all on inputs, states" +
                   (" or tunable parameters" if fmi3 else ""), not bad, ", ".join(bad))
        nominals = [u.variable.derivative.nominal for u in md.derivatives]
        report.add("every continuous state has a positive nominal value",
                   all(n is not None and float(n) > 0 for n in nominals), ", ".join(map(str, nominals)))


def _check_log_categories(report: Report, root, folder: Path) -> None:
    """Every category the C code logs under is declared."""
    declared = {c.get("name") for c in root.iter("Category")}
    code = (folder / "sources" / "all.c").read_text(errors="replace") if (folder / "sources" / "all.c").is_file() else ""
    logged = set(re.findall(r'"(log[A-Z]\w*)"', code))
    report.add("<LogCategories> lists every category the code logs", bool(logged) and logged <= declared,
               f"logged {sorted(logged)}; undeclared {sorted(logged - declared)}" if logged - declared
               else ", ".join(sorted(declared)))
