"""The shipped sources: compiled the way a tool does (fmpy's CMake build), they simulate
bit-identically to the shipped binary."""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from l1_pneumatic_cosim import compiler
from l1_pneumatic_cosim.fmu import build as fmu_build
from l1_pneumatic_cosim.fmu.checks.report import Report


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
