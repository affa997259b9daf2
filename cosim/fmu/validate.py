"""Conformance and portability checks of built FMUs: ``python -m l1_pneumatic_cosim validate [FMU...]``.

Runs fmpy's validation (including the model-structure checks that simulate_fmu skips) and the
checks that tools importing these FMUs rely on: the modelDescription.xml contents, the archive
layout, the binaries' dependencies and exported symbols, a few runtime rules of FMI 2.0 and 3.0,
and that the shipped sources compile to a binary giving the same results (one module of
l1_pneumatic_cosim.fmu.checks each). Without FMU arguments it checks all six FMUs of the FMU
folder: <folder>/<name>.fmu (FMI 2.0) and <folder>/fmi3/<name>.fmu (FMI 3.0). Prints one line
per check and exits with 1 if any check failed.
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from l1_pneumatic_cosim.fmu import build as fmu_build
from l1_pneumatic_cosim.fmu import store as fmu_store
from l1_pneumatic_cosim.fmu.checks.archive import extract_archive
from l1_pneumatic_cosim.fmu.checks.binaries import check_binaries
from l1_pneumatic_cosim.fmu.checks.description import check_model_description
from l1_pneumatic_cosim.fmu.checks.documentation import check_documentation
from l1_pneumatic_cosim.fmu.checks.report import Report
from l1_pneumatic_cosim.fmu.checks.runtime import check_runtime
from l1_pneumatic_cosim.fmu.checks.sources import check_sources_compile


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
