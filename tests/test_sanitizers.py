"""Memory and undefined-behaviour checking of the FMUs' C code:

- the FMU test suite (errors, plant, controllers, conformance, robustness, fuzz, FMI 3.0,
  Model Exchange) runs once more in a subprocess against FMUs built with ``--sanitize``
  (AddressSanitizer + UBSan, UBSan errors fatal; both FMI versions), with libasan preloaded
  into Python;
- the torture driver (tests/torture_driver.c, built once per FMI version with -DFMI_VERSION=2 or 3
  through its adapter tests/torture_fmi.h; with Model Exchange for the plant: 1,000-instance
  style runs, abuse, FMU states never freed)
  run under valgrind against the release binaries, and under ASan with leak checking against
  the sanitized ones (no Python in those processes, so leaks are exact).

The shared integrator's driver runs its tests in an ASan + UBSan build too (tests/test_integrator.py).
Every C file here is compiled by l1_pneumatic_cosim.compiler, with the flags of the FMU builds.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from l1_pneumatic_cosim import compiler
from l1_pneumatic_cosim.fmu import build
from fmu_util import ABSURD_INPUTS, SANITIZED

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
MODELS = ["PneumaticActuator", "L1FuzzyController", "PIDController"]
SUITE = ["test_fmi_errors.py", "test_plant_fmu.py", "test_input_derivatives.py", "test_controller_fmus.py", "test_conformance.py",
         "test_robustness.py", "test_fuzz.py", "test_fmi3.py", "test_model_exchange.py"]
VERSIONS = [2, 3]

pytestmark = [pytest.mark.slow, pytest.mark.skipif(SANITIZED, reason="already the sanitizer run")]


def _runtime(name: str) -> str | None:
    """The path of a sanitizer runtime of the C compiler (libasan.so, libubsan.so), or None."""
    try:
        path = subprocess.run([compiler.find_compiler() or "gcc", f"-print-file-name={name}"], capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return str(Path(path).resolve()) if os.path.isabs(path) and Path(path).exists() else None


@pytest.fixture(scope="module")
def sanitized_dir(tmp_path_factory):
    if not _runtime("libasan.so") or not _runtime("libubsan.so"):
        pytest.skip("gcc's libasan / libubsan not installed")
    out = tmp_path_factory.mktemp("sanitized")
    for fmu in build.build_all(out, sanitize=True):
        assert fmu.compiler_output.strip() == "", fmu.compiler_output
    return out


def sanitizer_env(**extra) -> dict[str, str]:
    env = dict(os.environ)
    env.update(
        # Python itself is not built with ASan: the runtime must come first in the process
        LD_PRELOAD=" ".join(filter(None, [_runtime("libasan.so"), _runtime("libubsan.so")])),
        # CPython keeps its objects to the end on purpose: no leak report for the interpreter
        # (the torture test below checks the FMUs' own memory with leak detection on)
        ASAN_OPTIONS="detect_leaks=0:abort_on_error=0:halt_on_error=1:exitcode=86:"
                     "strict_string_checks=1:detect_stack_use_after_return=1",
        UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1:exitcode=87",
        PYTHONPATH=os.pathsep.join([str(ROOT), str(HERE), env.get("PYTHONPATH", "")]),
    )
    env.update(extra)
    return env


def test_fmu_suite_under_asan_and_ubsan(sanitized_dir):
    env = sanitizer_env(COSIM_FMU_DIR=str(sanitized_dir), COSIM_SANITIZED="1")
    # two xdist workers of its own (the outer session's other worker keeps running tests beside
    # them); a sanitizer error ends its worker with exit code 86 / 87, which fails the run
    # (returncode below). -s: the sanitizer writes its report to fd 2 as the worker dies; with
    # pytest's capture on, that report went down with the worker, and the stderr checks below
    # could never see it. No wall-clock limit (measured 630 s on a loaded machine, 3 busy loops on
    # 2 cores): a hung test dumps its stacks after 600 s instead (faulthandler_timeout)
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-s", "-p", "no:cacheprovider", "-n", "2",
                           "-o", "faulthandler_timeout=600", *[str(HERE / f) for f in SUITE]],
                          cwd=ROOT, env=env, capture_output=True, text=True)
    tail = (proc.stdout[-4000:] + "\n" + proc.stderr[-6000:])
    assert "ERROR: AddressSanitizer" not in proc.stderr and "runtime error:" not in proc.stderr, tail
    assert proc.returncode == 0, tail
    summary = proc.stdout.strip().splitlines()[-1]     # "N passed, M skipped in T s": the tests' own output precedes it
    assert " passed" in summary and "failed" not in summary and "error" not in summary, tail


# --- the torture driver ------------------------------------------------------------------------

def _driver(tmp_path: Path, sanitize: bool, version: int = 2) -> Path:
    if compiler.find_compiler() is None:
        pytest.skip("no C compiler installed")
    exe = tmp_path / f"torture{'_asan' if sanitize else ''}_fmi{version}"
    messages = compiler.compile_c([HERE / "torture_driver.c"], exe, sanitize=sanitize,
                                  extra=["-Werror", "-g", f"-DFMI_VERSION={version}", f"-I{build.FMI_HEADERS_DIR}"],
                                  libs=["-ldl", "-lm"])
    assert messages == ""
    return exe


def _arguments(fmu: Path, folder: Path, instances: int, steps: int) -> list[str]:
    zipfile.ZipFile(fmu).extractall(folder)
    md = read_model_description(str(folder))
    ins = ",".join(str(v.valueReference) for v in md.modelVariables if v.causality == "input")
    outs = ",".join(str(v.valueReference) for v in md.modelVariables if v.causality in ("output", "local"))
    linux = build.PLATFORMS[3 if md.fmiVersion.startswith("3") else 2][0]
    lib = folder / "binaries" / linux / f"{md.coSimulation.modelIdentifier}.so"
    absurd = ABSURD_INPUTS[md.coSimulation.modelIdentifier]
    failing = ",".join(repr(absurd.get(v.name, 0.0)) for v in md.modelVariables if v.causality == "input")
    token = md.instantiationToken if md.fmiVersion.startswith("3") else md.guid
    return [str(lib), token, str(instances), str(steps), "1e-3", ins, outs, str(len(md.derivatives)), failing]


def _fmu(folder: Path, model: str, version: int) -> Path:
    return build.version_dir(folder, version) / f"{model}.fmu"


@pytest.mark.skipif(not shutil.which("valgrind"), reason="valgrind not installed (Debian package valgrind)")
@pytest.mark.parametrize("version", VERSIONS, ids=["fmi2", "fmi3"])
@pytest.mark.parametrize("model", MODELS)
def test_torture_under_valgrind(fmu_dir, tmp_path, model, version):
    exe = _driver(tmp_path, sanitize=False, version=version)
    args = _arguments(_fmu(fmu_dir, model, version), tmp_path / "fmu", instances=200, steps=40)
    proc = subprocess.run(["valgrind", "-q", "--error-exitcode=99", "--leak-check=full",
                           "--errors-for-leak-kinds=definite,indirect", "--track-origins=yes", str(exe), *args],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-6000:]
    assert "0 failures" in proc.stdout and proc.stderr == "", proc.stderr[-6000:]


@pytest.mark.parametrize("version", VERSIONS, ids=["fmi2", "fmi3"])
@pytest.mark.parametrize("model", MODELS)
def test_torture_under_asan_with_leak_check(sanitized_dir, tmp_path, model, version):
    exe = _driver(tmp_path, sanitize=True, version=version)
    args = _arguments(_fmu(sanitized_dir, model, version), tmp_path / "fmu", instances=1000, steps=20)
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:halt_on_error=1", UBSAN_OPTIONS="halt_on_error=1")
    proc = subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=300, env=env)
    if "LeakSanitizer has encountered a fatal error" in proc.stderr or "does not work under ptrace" in proc.stderr:
        pytest.skip("LeakSanitizer cannot run here (ptrace restricted); valgrind checks leaks")
    assert proc.returncode == 0, proc.stdout + proc.stderr[-6000:]
    assert "0 failures" in proc.stdout
