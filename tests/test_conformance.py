"""FMI 2.0 conformance and portability of the three FMUs: what OMSimulator, Simulink's FMU
Import, libcosim and compliance checkers rely on (cosim/fmu/checks/ holds the checks; the
tests here hold the FMUs to each of them, plus the rules that need a real run). The binaries
and sources of the FMI 3.0 FMUs are held to the same portability rules here; their runtime
rules are in tests/test_fmi3.py."""
from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
import sys
import zipfile
from ctypes import byref, c_double, c_int
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from l1_pneumatic_cosim.fmu import validate
from l1_pneumatic_cosim.fmu.checks import binaries, report as check_report, sources
from l1_pneumatic_cosim.fmu import build as fmu_build
from fmu_util import SANITIZED, Instance, RawFMU, call_status, vr_array

MODELS = ["PneumaticActuator", "L1FuzzyController", "PIDController"]
ERROR = 3
release_only = pytest.mark.skipif(SANITIZED, reason="checks the release binaries, not the sanitizer build")


@pytest.fixture(params=MODELS)
def fmu(request, fmu_dir):
    return fmu_dir / f"{request.param}.fmu"


@pytest.fixture(params=[(m, v) for v in (2, 3) for m in MODELS], ids=lambda p: f"{p[0]}-fmi{p[1]}")
def any_fmu(request, fmu_dir):
    """Every FMU of both FMI versions."""
    model, version = request.param
    return fmu_build.version_dir(fmu_dir, version) / f"{model}.fmu"


def binary_names(md) -> tuple[str, str]:
    """The archive paths of the Linux and Windows binaries of this FMU's FMI version."""
    linux, windows = fmu_build.PLATFORMS[3 if md.fmiVersion.startswith("3") else 2]
    ident = md.coSimulation.modelIdentifier
    return f"binaries/{linux}/{ident}.so", f"binaries/{windows}/{ident}.dll"


def test_validate_fmu_reports_nothing(fmu):
    """fmpy's full validation, with the model-structure checks that simulate_fmu skips."""
    assert validate_fmu(str(fmu)) == []


@pytest.mark.slow       # the full validation, compiling the sources
def test_every_check_of_cosim_validate_passes(fmu):
    report = validate.validate(fmu, compile_sources=False)  # compiling: test_source_fmu_... below
    failed = [f"{c.name}: {c.detail}" for c in report.failed]
    assert not failed, "\n".join(failed)
    if not SANITIZED:
        assert not [c for c in report.checks if c.status == check_report.SKIP], report.text()


def test_model_description_structure(fmu):
    md = read_model_description(str(fmu))
    by_index = {i: v for i, v in enumerate(md.modelVariables, 1)}
    # one <Outputs> entry per output, dependencies on knowns only: inputs and continuous states
    assert sorted(u.variable.name for u in md.outputs) == sorted(v.name for v in md.modelVariables
                                                                  if v.causality == "output")
    knowns = {v.name for v in md.modelVariables if v.causality == "input"} | \
        {u.variable.derivative.name for u in md.derivatives}
    for u in md.outputs:
        assert u.dependencies is not None and {d.name for d in u.dependencies} <= knowns
    # exact InitialUnknowns: outputs (initial calculated), calculated parameters and, with Model
    # Exchange, the continuous states and their derivatives; nothing else
    states = [u.variable.derivative for u in md.derivatives]
    expected = {v.name for v in md.modelVariables
                if (v.causality == "output" and v.initial in ("approx", "calculated"))
                or v.causality == "calculatedParameter"}
    expected |= {v.name for v in states + [u.variable for u in md.derivatives] if v.initial == "calculated"}
    assert {u.variable.name for u in md.initialUnknowns} == expected
    # Model Exchange: derivatives of distinct continuous states with nominal values, one interface per binary
    assert (md.modelExchange is not None) == bool(md.derivatives)
    if md.derivatives:
        assert len({s.name for s in states}) == len(states) and all(float(s.nominal) > 0 for s in states)
        assert md.modelExchange.modelIdentifier == md.coSimulation.modelIdentifier
        assert not md.modelExchange.needsCompletedIntegratorStep and md.numberOfEventIndicators == 2   # the end stops
        for u in md.derivatives:
            assert u.dependencies is not None
            assert all(d.causality == "input" or d in states for d in u.dependencies), u.variable.name
    assert by_index  # indices are 1-based over ModelVariables (fmpy resolved them)
    # legal combinations and start values exactly where required
    for v in md.modelVariables:
        assert (v.causality, v.variability, v.initial) in {
            ("parameter", "fixed", "exact"), ("parameter", "tunable", "exact"),
            ("calculatedParameter", "fixed", "calculated"), ("input", "continuous", "exact"),
            ("input", "discrete", "exact"), ("output", "continuous", "calculated"), ("output", "discrete", "calculated"),
            ("local", "continuous", "calculated"), ("local", "discrete", "calculated")}, v.name
        needs_start = v.causality in ("parameter", "input") or v.initial in ("exact", "approx")
        assert (v.start is not None) == needs_start, v.name
    # inputs carry no initial attribute in the XML (FMI 2.0 forbids it; fmpy fills in "exact")
    from xml.etree import ElementTree
    root = ElementTree.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    assert not [e.get("name") for e in root.iter("ScalarVariable") if e.get("causality") == "input" and e.get("initial")]
    # units, display units, types
    units = {u.name: u for u in md.unitDefinitions}
    assert units and all(u.baseUnit is not None for u in units.values())
    used = {(v.declaredType.unit if v.declaredType else v.unit) for v in md.modelVariables} - {None}
    assert used <= set(units)
    assert {d.name for d in units["m"].displayUnits} == {"mm"}
    assert units["m"].displayUnits[0].factor == 1000.0
    if "Pa" in used:
        assert [(d.name, d.factor) for d in units["Pa"].displayUnits] == [("bar", 1e-5)]
        assert units["Pa"].baseUnit.kg == 1 and units["Pa"].baseUnit.m == -1 and units["Pa"].baseUnit.s == -2
    assert md.typeDefinitions
    # header attributes
    assert md.generationTool and re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", md.generationDateAndTime)
    naming = "structured" if any(c in v.name for v in md.modelVariables for c in ".[") else "flat"
    assert md.variableNamingConvention == naming
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate


def test_plant_handles_variable_step_sizes(plant_fmu):
    md = read_model_description(str(plant_fmu))
    assert md.coSimulation.canHandleVariableCommunicationStepSize
    inst = Instance(plant_fmu).initialize()
    inst.set(u=2.0)
    t = 0.0
    for h in [1e-3, 2.5e-4, 3.7e-3, 1e-5, 0.05]:  # any positive size, not only multiples of one
        inst.slave.doStep(t, h)
        t += h
    assert inst.slave.getRealStatus(2) == pytest.approx(t)  # fmi2LastSuccessfulTime


def test_log_categories_cover_every_message(fmu):
    """Every category a message arrives under (with all logging on) is in <LogCategories>."""
    md = read_model_description(str(fmu))
    declared = {c.name if hasattr(c, "name") else c for c in md.logCategories}
    inst = Instance(fmu, logging_on=True).initialize()
    inst.slave.doStep(0.0, 1e-3)
    assert call_status(inst.slave.doStep, 5.0, 1e-3) == ERROR  # an error message too
    inst.slave.reset()
    assert inst.log and {cat for _, cat, _ in inst.log} <= declared


@pytest.mark.slow       # compiles the FMUs
def test_generation_date_is_reproducible(tmp_path, fmu_dir):
    """generationDateAndTime comes from the sources, not the clock: two builds are byte-identical
    in their modelDescription.xml."""
    from l1_pneumatic_cosim.fmu import build
    a = build.build_fmu("PIDController", tmp_path / "a", win64=False)
    b = build.build_fmu("PIDController", tmp_path / "b", win64=False)
    read = lambda p: zipfile.ZipFile(p).read("modelDescription.xml")  # noqa: E731
    assert read(a.path) == read(b.path)


# --- runtime rules ------------------------------------------------------------------------------

def _build_at_the_barrier(barrier, out, name):
    from l1_pneumatic_cosim.fmu import build
    barrier.wait()
    build.build_fmu(name, Path(out), win64=False)


@pytest.mark.slow
def test_two_builds_into_one_folder_both_succeed(tmp_path):
    """Two processes building the same FMU into one folder at the same moment (two `cosim build`,
    or a build beside a command rebuilding a stale FMU): each writes its archive to a temporary
    file of its own, so both succeed and the FMU is whole (with one shared temporary name, 4 of 8
    such pairs failed)."""
    import multiprocessing
    ctx = multiprocessing.get_context("spawn")
    for trial in range(3):
        out = tmp_path / str(trial)
        barrier = ctx.Barrier(2)
        procs = [ctx.Process(target=_build_at_the_barrier, args=(barrier, str(out), "PIDController")) for _ in range(2)]
        for p in procs:
            p.start()
        for p in procs:
            p.join()
        assert [p.exitcode for p in procs] == [0, 0]
        with zipfile.ZipFile(out / "PIDController.fmu") as z:
            assert z.testzip() is None
        assert sorted(p.name for p in out.iterdir()) == ["PIDController.fmu", "PIDController.fmu.sources.sha256"]
        assert not fmu_build.is_stale(out / "PIDController.fmu", "PIDController")    # what it was built from


def test_types_platform_and_version(fmu):
    f = RawFMU(fmu)
    assert f.fmi2GetTypesPlatform() == b"default"
    assert f.fmi2GetVersion() == b"2.0"


def test_instance_name_is_copied_and_environment_passed_back(fmu):
    f = RawFMU(fmu)
    name = ctypes.create_string_buffer(b"host-owned-name")
    cb = f.callbacks(env=0xC0FFEE)
    c = f.fmi2Instantiate(name, 1, f.md.guid.encode(), b"", byref(cb), 0, 1)
    assert c
    ctypes.memset(name, 0, len(name))  # the host frees / reuses its string
    f.log.clear()
    assert f.fmi2DoStep(c, 0.0, 1e-3, 1) == ERROR
    assert f.log[-1][:2] == (0xC0FFEE, "host-owned-name")
    f.fmi2FreeInstance(c)


def test_reset_restores_the_state_after_instantiation_including_time(fmu):
    f = RawFMU(fmu)
    fresh, used = f.instantiate("fresh"), f.instantiate("used")
    assert f.initialize(used, start=2.0) == 0
    inputs = [v.name for v in f.md.modelVariables if v.causality == "input"]
    t = 2.0
    for k in range(20):
        f.set(used, **{inputs[0]: 0.5 * np.sin(k)})
        assert f.fmi2DoStep(used, t, 1e-3, 1) == 0
        t += 1e-3
    assert f.fmi2Terminate(used) == 0
    assert f.fmi2Reset(used) == 0
    # the whole FMU state (phase, time, every variable, the model's state) is that of a fresh instance
    blobs = []
    for c in (fresh, used):
        status, state = f.get_state(c)
        status2, blob = f.serialize(c, state)
        assert status == status2 == 0
        blobs.append(blob)
        f.fmi2FreeFMUstate(c, byref(state))
    assert blobs[0] == blobs[1]
    # time is back at 0: a run without fmi2SetupExperiment starts there
    assert f.fmi2EnterInitializationMode(used) == 0 and f.fmi2ExitInitializationMode(used) == 0
    last = c_double(-1.0)
    assert f.fmi2GetRealStatus(used, 2, byref(last)) == 0 and last.value == 0.0
    assert f.fmi2DoStep(used, 0.0, 1e-3, 1) == 0
    f.free_instance(fresh)
    f.free_instance(used)


def test_getters_work_after_terminate(fmu):
    f = RawFMU(fmu)
    c = f.instantiate()
    f.initialize(c)
    assert f.fmi2DoStep(c, 0.0, 1e-3, 1) == 0
    names = [v.name for v in f.md.modelVariables if v.type == "Real"]
    before = f.get(c, *names)
    assert f.fmi2Terminate(c) == 0
    after = f.get(c, *names)
    assert after == before and after[0] == 0
    ints = [v.valueReference for v in f.md.modelVariables if v.type == "Integer"]
    if ints:
        out = (c_int * len(ints))()
        assert f.fmi2GetInteger(c, vr_array(ints), len(ints), out) == 0
    f.free_instance(c)


def test_communication_point_tolerates_rounding(fmu):
    """Masters accumulate t += h; a relative difference of 1e-12 in t is accepted, 1e-6 is not."""
    f = RawFMU(fmu)
    c = f.instantiate()
    f.initialize(c, start=100.0)
    t = 100.0
    for _ in range(50):  # t drifts from 100 + k h by rounding
        assert f.fmi2DoStep(c, t, 1e-3, 1) == 0
        t += 1e-3
    assert f.fmi2DoStep(c, t * (1 + 1e-12), 1e-3, 1) == 0
    t = t * (1 + 1e-12) + 1e-3
    assert f.fmi2DoStep(c, t * (1 + 1e-6), 1e-3, 1) == ERROR
    assert "current time" in f.messages()[-1]
    f.free_instance(c)


# --- portability -----------------------------------------------------------------------------------

def test_archive_layout(fmu):
    md = read_model_description(str(fmu))
    ident = md.coSimulation.modelIdentifier
    names = set(zipfile.ZipFile(fmu).namelist())
    assert {"modelDescription.xml", f"binaries/linux64/{ident}.so", "sources/all.c", "sources/model.c",
            "sources/fmi2_layer.c", "sources/fmu_core.c", "sources/fmu_core.h", "sources/fmu_layer.h", "sources/variables.c",
            "sources/variables.h", "sources/fmi2Functions.h"} <= names
    assert not [n for n in names if "fmi3" in n]  # nothing of the FMI 3.0 layer
    if not SANITIZED:
        assert f"binaries/win64/{ident}.dll" in names, "win64 binary missing (is mingw-w64 installed?)"
    source_files = [f for bc in md.buildConfigurations for s in bc.sourceFileSets for f in s.sourceFiles]
    assert source_files == ["all.c"]


def expected_exports(md) -> set[str]:
    """FMI 2.0: the co-simulation functions, plus the Model Exchange ones where the FMU has that
    interface; FMI 3.0: every function of fmi3Functions.h (section 2.5)."""
    assert len(binaries.FMI3_FUNCTIONS) == 75 and "fmi3DoStep" in binaries.FMI3_FUNCTIONS
    return binaries.expected_exports(md.fmiVersion, md.modelExchange is not None)


@release_only
@pytest.mark.skipif(not shutil.which("readelf"), reason="readelf not installed")
def test_linux_binary_needs_only_libc_and_libm_and_exports_its_api_only(any_fmu, tmp_path):
    md = read_model_description(str(any_fmu))
    so = tmp_path / "b.so"
    so.write_bytes(zipfile.ZipFile(any_fmu).read(binary_names(md)[0]))
    dyn = subprocess.run(["readelf", "-d", str(so)], capture_output=True, text=True, check=True).stdout
    assert set(re.findall(r"Shared library: \[([^\]]+)\]", dyn)) <= {"libc.so.6", "libm.so.6"}
    exported = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True,
                              check=True).stdout.split()[2::3]
    assert set(exported) == expected_exports(md)


@release_only
def test_win64_binary_is_self_contained_and_exports_its_api_only(any_fmu, tmp_path):
    objdump = shutil.which("x86_64-w64-mingw32-objdump")
    if not objdump:
        pytest.skip("mingw-w64 binutils not installed")
    md = read_model_description(str(any_fmu))
    dll = tmp_path / "b.dll"
    dll.write_bytes(zipfile.ZipFile(any_fmu).read(binary_names(md)[1]))
    text = subprocess.run([objdump, "-p", str(dll)], capture_output=True, text=True, check=True).stdout
    assert "x86-64" in text or "pei-x86-64" in subprocess.run([objdump, "-f", str(dll)], capture_output=True,
                                                               text=True).stdout
    assert {m.lower() for m in re.findall(r"DLL Name: (\S+)", text)} <= {"kernel32.dll", "msvcrt.dll"}
    table = text.split("[Ordinal/Name Pointer] Table")[1].split("\n\n")[0]
    assert set(re.findall(r"\[\s*\d+\]\s+(\w+)", table)) == expected_exports(md)


@release_only
@pytest.mark.slow       # compiles the FMUs
def test_sources_build_warning_free_for_gcc_and_mingw(any_fmu, tmp_path):
    """The shipped sources/all.c alone compiles without a warning under -Wall -Wextra -pedantic
    -Wshadow (an FMI 3.0 source FMU with the importer's fmi3*.h headers: here fmpy's copy).
    -Wshadow because the amalgamation puts every C file in one scope: a name one file declares
    at file scope must not be one another file uses for its own."""
    zipfile.ZipFile(any_fmu).extractall(tmp_path)
    compilers = [c for c in ("gcc", "x86_64-w64-mingw32-gcc") if shutil.which(c)]
    for cc in compilers:
        proc = subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Wshadow", "-c",
                               f"-I{tmp_path / 'sources'}", f"-I{fmu_build.FMI_HEADERS_DIR}",
                               str(tmp_path / "sources" / "all.c"), "-o", str(tmp_path / "all.o")],
                              capture_output=True, text=True)
        assert proc.returncode == 0 and proc.stderr == "", f"{cc}:\n{proc.stderr}"


@release_only
@pytest.mark.skipif(not shutil.which("cmake"), reason="cmake not installed (fmpy builds the sources with it)")
@pytest.mark.slow       # fmpy compiles the sources with cmake
def test_source_fmu_compiled_by_fmpy_gives_the_same_trajectory(fmu, tmp_path):
    """A tool without a usable binary compiles sources/ (fmpy's CMake build of <SourceFiles>):
    the result simulates bit-identically to the shipped binary."""
    from fmpy import extract, simulate_fmu
    from fmpy.build import build_platform_binary
    folder = Path(extract(str(fmu), str(tmp_path / "fmu")))
    shipped = simulate_fmu(str(fmu), stop_time=0.3, output_interval=1e-3, validate=False,
                           input=sources.excitation(folder, 0.3))
    shutil.rmtree(folder / "binaries")
    (tmp_path / "build").mkdir()
    proc = subprocess.run([sys.executable, "-c", "import sys; from fmpy.build import build_platform_binary as b; "
                           "b(sys.argv[1], sys.argv[2])", str(folder), str(tmp_path / "build")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert build_platform_binary  # the API the subprocess used
    ident = read_model_description(str(folder)).coSimulation.modelIdentifier
    assert (folder / "binaries" / "linux64" / f"{ident}.so").is_file()
    built = simulate_fmu(str(folder), stop_time=0.3, output_interval=1e-3, validate=False,
                         input=sources.excitation(folder, 0.3))
    names = [n for n in shipped.dtype.names if n != "time"]
    assert len(shipped) == len(built) == 301
    for n in names:
        assert np.ptp(shipped[n]) > 0 or n == "u", n  # the excitation moves every output
        assert np.array_equal(shipped[n], built[n]), n


@release_only
@pytest.mark.slow       # the full validation
def test_cli_validate_prints_a_report(fmu_dir):
    proc = subprocess.run([sys.executable, "-m", "l1_pneumatic_cosim", "validate", "--no-compile",
                           str(fmu_dir / "PIDController.fmu")], capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parent.parent)
    assert "PASS  fmpy validate_fmu" in proc.stdout
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "1 of 1 FMUs passed" in proc.stdout
