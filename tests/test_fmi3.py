"""The FMI 3.0 FMUs (DIR/fmi3/<name>.fmu): the same model code as the FMI 2.0 ones behind the
fmi3 layer, so the same results step for step; what FMI 3.0 does differently (Float64 / Int32,
the independent variable, getters in Instantiated, fmi3DoStep's output arguments, no Event Mode
in co-simulation, instantiation tokens, '#' in messages); FMU states; fmpy's validation and every
check of `cosim validate`."""
from __future__ import annotations

import math
import random
import zipfile
from ctypes import c_int64, byref, c_bool, c_char_p, c_double, c_int32, c_size_t

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from l1_pneumatic_cosim.fmu import build, validate
from l1_pneumatic_cosim.fmu.checks.report import PASS, SKIP
from l1_pneumatic_cosim.fmu.build import FMU_SRC
from l1_pneumatic_cosim.fmu.interface import load_interface
from fmu_util import SANITIZED, RawFMU, RawFMU3, vr_array

OK, DISCARD, ERROR = 0, 2, 3
MODELS = ["PneumaticActuator", "L1FuzzyController", "PIDController"]


@pytest.fixture(params=MODELS)
def model(request):
    return request.param


def fmu3(fmu_dir, model):
    return fmu_dir / "fmi3" / f"{model}.fmu"


# --- description, archive, validation ----------------------------------------------------------

def test_validate_fmu_reports_nothing(fmu_dir, model):
    assert validate_fmu(str(fmu3(fmu_dir, model))) == []


@pytest.mark.slow       # the full validation, compiling the sources
def test_every_check_of_cosim_validate_passes(fmu_dir, model):
    report = validate.validate(fmu3(fmu_dir, model), compile_sources=not SANITIZED)
    failed = [f"{c.name}: {c.detail}" for c in report.failed]
    assert not failed, "\n".join(failed)
    if not SANITIZED:
        assert not [c for c in report.checks if c.status == SKIP], report.text()
        assert any("compiles with fmpy" in c.name and c.status == PASS for c in report.checks)


def test_description_mirrors_the_fmi2_one(fmu_dir, model):
    """Same variables with the same value references, types and attributes; time added; the
    same outputs; Model Exchange exactly for the plant; tokens differ from the GUIDs."""
    md2 = read_model_description(str(fmu_dir / f"{model}.fmu"))
    md3 = read_model_description(str(fmu3(fmu_dir, model)))
    assert md3.fmiVersion == "3.0" and md3.instantiationToken != md2.guid
    v2 = {v.name: v for v in md2.modelVariables}
    v3 = {v.name: v for v in md3.modelVariables}
    assert set(v3) == set(v2) | {"time"}
    assert v3["time"].causality == "independent" and v3["time"].valueReference == len(v2)
    types = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "Enumeration": "Enumeration"}
    for name, a in v2.items():
        b = v3[name]
        assert (b.valueReference, b.causality, b.variability, types[a.type]) == \
               (a.valueReference, a.causality, a.variability, b.type), name
        assert (b.start, b.min, b.max) == (a.start, a.min, a.max), name
        unit = lambda v: v.declaredType.unit if v.declaredType else v.unit  # noqa: E731
        assert unit(a) == unit(b), name
        items = lambda v: [(i.name, int(i.value), i.description) for i in v.declaredType.items]  # noqa: E731
        if a.type == "Enumeration":                 # the same items, by name, value and meaning
            assert items(a) == items(b) and a.declaredType.name == b.declaredType.name, name
    assert [u.variable.name for u in md3.outputs] == [u.variable.name for u in md2.outputs]
    assert (md3.modelExchange is not None) == (model == "PneumaticActuator") == (md2.modelExchange is not None)
    assert [u.variable.name for u in md3.derivatives] == [u.variable.name for u in md2.derivatives]
    assert {u.variable.name for u in md3.initialUnknowns} == {u.variable.name for u in md2.initialUnknowns}
    if model == "PneumaticActuator":
        deps = {u.variable.name: sorted(d.name for d in u.dependencies if d.causality != "parameter") for u in md3.outputs}
        assert deps == {"y": ["y_true"], "v": ["v"], "a": ["F_ext", "p_N_true", "p_P_true", "v", "y_true"], "p_P": ["p_P_true"], "p_N": ["p_N_true"]}
        assert deps == {u.variable.name: sorted(d.name for d in u.dependencies) for u in md2.outputs}
        assert {d.name for u in md3.outputs for d in u.dependencies if d.causality == "parameter"} == \
            {"M", "b_v", "k_stop", "d_stop", "F_c", "F_s", "v_s", "v_t"}                # FMI 3.0's knowns: of a only
        from xml.etree import ElementTree
        root = ElementTree.fromstring(zipfile.ZipFile(fmu3(fmu_dir, model)).read("modelDescription.xml"))
        for interface in ("ModelExchange", "CoSimulation"):  # (fmpy reads these flags of FMI 3.0 under other names)
            element = root.find(interface)
            assert element.get("providesDirectionalDerivatives") == element.get("providesAdjointDerivatives") == "true"


def test_archive_layout(fmu_dir, model):
    names = set(zipfile.ZipFile(fmu3(fmu_dir, model)).namelist())
    assert {"modelDescription.xml", f"binaries/x86_64-linux/{model}.so", "sources/buildDescription.xml",
            "sources/all.c", "sources/fmi3_layer.c", "sources/fmu_core.c", "sources/fmu_core.h", "sources/fmu_layer.h",
            "sources/model.c", "sources/variables.h"} <= names
    if not SANITIZED:
        assert f"binaries/x86_64-windows/{model}.dll" in names
    assert not [n for n in names if n.startswith("sources/fmi3") and n.endswith(".h")]  # the importer's
    assert not [n for n in names if "fmi2" in n]                                        # nothing of FMI 2.0


@pytest.mark.slow       # compiles the FMUs
def test_build_puts_both_versions_where_the_cli_says(tmp_path):
    built = build.build_all(tmp_path, win64=False, fmi_versions=(3,))
    assert sorted(b.path.relative_to(tmp_path).as_posix() for b in built) == \
           [f"fmi3/{m}.fmu" for m in sorted(MODELS)]
    assert all(b.fmi_version == 3 and b.platforms == ("x86_64-linux",) for b in built)


# --- the same results as FMI 2.0, step for step ----------------------------------------------

def excitation(names, k, rng_seed=0):
    """Deterministic inputs for step k with sizes that fit each input."""
    scale = {"u": 3.0, "F_ext": 80.0, "p_P": 4e5, "p_N": 3e5, "y": 0.02, "y_ref": 0.02}
    out = {}
    for j, n in enumerate(names):
        base = scale.get(n, 0.05)
        offset = base if n in ("p_P", "p_N") else 0.0
        out[n] = offset + 0.5 * base * math.sin(0.013 * (k + 1) * (1.0 + 0.3 * j) + rng_seed)
    return out


PARAMETER_SETS = {"defaults": {}, "noise": {"noise_std": 2e-4, "noise_seed": 9}, "variant1": {"variant": 1},
                  "variant4": {"variant": 4}}


def _cases():
    """(model, parameters) for each parameter set and each model that has all its variables
    (its model.toml, the source of the FMU's interface)."""
    names = {m: {v.name for v in load_interface(FMU_SRC / m).variables} for m in MODELS}
    return [pytest.param(m, parameters, id=f"{m}-{key}") for key, parameters in PARAMETER_SETS.items()
            for m in MODELS if set(parameters) <= names[m]]


@pytest.mark.parametrize("model, parameters", _cases())
def test_fmi3_equals_fmi2_step_for_step(fmu_dir, model, parameters):
    """Same inputs, same (variable) step sizes: every output and local agrees to 1e-12 (it is in
    fact bit for bit: the same model code)."""
    md = read_model_description(str(fmu_dir / f"{model}.fmu"))
    f2, f3 = RawFMU(fmu_dir / f"{model}.fmu"), RawFMU3(fmu3(fmu_dir, model))
    c2, c3 = f2.instantiate(), f3.instantiate()
    assert f2.initialize(c2, **parameters) == OK and f3.initialize(c3, **parameters) == OK
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    outs = [v.name for v in md.modelVariables if v.causality in ("output", "local")]
    sampled = model != "PneumaticActuator"
    rng = random.Random(3)
    t = 0.0
    for k in range(300):
        h = 1e-3 * (rng.choice([1, 2, 5]) if sampled else rng.choice([0.5, 1.0, 2.5, 10.0]))
        values = excitation(inputs, k)
        assert f2.set(c2, **values) == OK and f3.set(c3, **values) == OK
        # direct feedthrough (a of the plant, u of the PID) is read before the step, as a master does
        before2, before3 = f2.get(c2, *outs)[1], f3.get(c3, *outs)[1]
        assert np.max(np.abs(np.subtract(before2, before3))) <= 1e-12 * (1 + np.max(np.abs(before2)))
        assert f2.fmi2DoStep(c2, t, h, 1) == OK and f3.do_step(c3, t, h) == OK
        t += h
        a, b = f2.get(c2, *outs)[1], f3.get(c3, *outs)[1]
        assert a == b, (k, [(n, x, y) for n, x, y in zip(outs, a, b) if x != y][:3])
    if model == "PneumaticActuator":
        assert abs(f3.get(c3, "y")[1][0]) > 1e-3  # it moved
    f2.free_instance(c2)
    f3.free_instance(c3)


def test_fmpy_simulates_fmi3_co_simulation_like_fmi2(fmu_dir, model):
    from l1_pneumatic_cosim.fmu.checks.sources import excitation as signal
    from fmpy import extract
    folder = extract(str(fmu_dir / f"{model}.fmu"))
    inputs = signal(__import__("pathlib").Path(folder), 0.3)
    a = simulate_fmu(str(fmu_dir / f"{model}.fmu"), stop_time=0.3, output_interval=1e-3, input=inputs)
    b = simulate_fmu(str(fmu3(fmu_dir, model)), stop_time=0.3, output_interval=1e-3, input=inputs)
    for n in a.dtype.names:
        assert np.array_equal(a[n], b[n]), n


# --- FMI 3.0 specifics ---------------------------------------------------------------------------

def test_integers_are_int32_and_types_are_checked(fmu_dir):
    f = RawFMU3(fmu3(fmu_dir, "PneumaticActuator"))
    c = f.instantiate()
    seed = vr_array([f.vr["noise_seed"]])
    out = (c_int32 * 1)()
    assert f.fmi3GetInt32(c, seed, 1, out, 1) == OK and out[0] == 1   # the start value, in Instantiated
    assert f.fmi3SetInt32(c, seed, 1, (c_int32 * 1)(42), 1) == OK
    assert f.fmi3GetInt32(c, seed, 1, out, 1) == OK and out[0] == 42
    assert f.fmi3SetInt32(c, seed, 1, (c_int32 * 1)(-1), 1) == ERROR and "minimum" in f.messages()[-1]
    assert f.fmi3GetFloat64(c, seed, 1, (c_double * 1)(), 1) == ERROR and "is of type Int32, not Float64" in f.messages()[-1]
    u = vr_array([f.vr["u"]])
    assert f.fmi3SetInt32(c, u, 1, (c_int32 * 1)(1), 1) == ERROR and "is of type Float64, not Int32" in f.messages()[-1]
    assert f.fmi3GetBoolean(c, u, 1, (c_bool * 1)(), 1) == ERROR and "not Boolean" in f.messages()[-1]
    for getter in ("fmi3GetFloat32", "fmi3GetInt8", "fmi3GetUInt64"):
        assert getattr(f, getter)(c, u, 1, (c_double * 1)(), 1) == ERROR, getter
        assert "is of type Float64, not" in f.messages()[-1]
        assert getattr(f, getter)(c, None, 0, None, 0) == OK  # nothing asked, nothing wrong
    assert f.fmi3GetString(c, vr_array([9999]), 1, (c_char_p * 1)(), 1) == ERROR
    assert "unknown value reference 9999" in f.messages()[-1]
    # nValues must match: every variable is a scalar
    assert f.fmi3GetFloat64(c, u, 1, (c_double * 2)(), 2) == ERROR and "nValues" in f.messages()[-1]
    assert f.initialize(c) == OK and f.do_step(c, 0.0, 1e-3) == OK
    assert f.fmi3SetInt32(c, seed, 1, (c_int32 * 1)(3), 1) == ERROR and "fixed parameter" in f.messages()[-1]
    f.free_instance(c)
    l1 = RawFMU3(fmu3(fmu_dir, "L1FuzzyController"))
    c = l1.instantiate()
    # the Enumeration `variant`: fmi3SetInt64 / fmi3GetInt64 (not Int32), an item's value only
    variant = vr_array([l1.vr["variant"]])
    i64 = lambda x: (c_int64 * 1)(x)  # noqa: E731
    got = (c_int64 * 1)()
    assert l1.fmi3GetInt64(c, variant, 1, got, 1) == OK and got[0] == 6   # the start value (bench_adaptive)
    assert l1.fmi3SetInt32(c, variant, 1, (c_int32 * 1)(2), 1) == ERROR
    assert "is of type Enumeration, not Int32" in l1.messages()[-1]
    for bad in (7, -1, 2**40):
        assert l1.fmi3SetInt64(c, variant, 1, i64(bad), 1) == ERROR
        assert "is not an item of L1Variant" in l1.messages()[-1] and "6 bench_adaptive" in l1.messages()[-1]
        assert l1.fmi3GetInt64(c, variant, 1, got, 1) == OK and got[0] == 6  # refused: nothing changed
    lam = vr_array([l1.vr["lambda"]])
    assert l1.fmi3SetInt64(c, lam, 1, i64(2), 1) == ERROR and "is of type Float64, not Enumeration" in l1.messages()[-1]
    assert l1.fmi3SetInt64(c, variant, 1, i64(2), 1) == OK and l1.initialize(c) == OK
    assert l1.fmi3GetInt64(c, variant, 1, got, 1) == OK and got[0] == 2
    l1.free_instance(c)


def test_time_is_the_independent_variable(fmu_dir, model):
    f = RawFMU3(fmu3(fmu_dir, model))
    c = f.instantiate()
    t = vr_array([f.vr["time"]])
    out = (c_double * 1)()
    assert f.initialize(c, start=2.5) == OK
    assert f.fmi3GetFloat64(c, t, 1, out, 1) == OK and out[0] == 2.5
    step = 1e-3 if model == "PneumaticActuator" else 2e-3
    assert f.do_step(c, 2.5, step) == OK and f.last_successful_time() == 2.5 + step
    assert f.fmi3GetFloat64(c, t, 1, out, 1) == OK and out[0] == 2.5 + step
    assert f.fmi3SetFloat64(c, t, 1, (c_double * 1)(0.0), 1) == ERROR and "independent" in f.messages()[-1]
    assert f.fmi3GetInt32(c, t, 1, (c_int32 * 1)(), 1) == ERROR
    f.free_instance(c)


def test_getters_in_instantiated_return_start_values(fmu_dir, model):
    f = RawFMU3(fmu3(fmu_dir, model))
    c = f.instantiate()
    params = [v for v in f.md.modelVariables if v.causality in ("parameter", "input") and v.type == "Float64"]
    status, values = f.get(c, *[v.name for v in params])
    assert status == OK and values == [float(v.start) for v in params]
    f.free_instance(c)


def test_do_step_reports_through_its_output_arguments(fmu_dir):
    f = RawFMU3(fmu3(fmu_dir, "PneumaticActuator"))
    c = f.instantiate()
    assert f.initialize(c) == OK
    flags = [c_bool(True), c_bool(True), c_bool(True), c_double(-1.0)]
    assert f.fmi3DoStep(c, 0.0, 1e-3, True, *map(byref, flags)) == OK
    assert [x.value for x in flags] == [False, False, False, 1e-3]
    # a refused step: lastSuccessfulTime stays the current time
    assert f.fmi3DoStep(c, 0.5, 1e-3, True, *map(byref, flags)) == ERROR and flags[3].value == 1e-3
    assert "current time" in f.messages()[-1]
    assert f.fmi3DoStep(c, 1e-3, 1e-3, True, byref(flags[0]), None, byref(flags[2]), byref(flags[3])) == ERROR
    assert "NULL" in f.messages()[-1]
    # a failed step: the error state, and lastSuccessfulTime is still where the plant is
    assert f.set(c, F_ext=1e30) == OK
    assert f.fmi3DoStep(c, 1e-3, 1e-3, True, *map(byref, flags)) == ERROR and flags[3].value == 1e-3
    assert f.do_step(c, 1e-3, 1e-3) == ERROR and "state Error" in f.messages()[-1]
    assert f.fmi3Reset(c) == OK and f.initialize(c) == OK and f.do_step(c, 0.0, 1e-3) == OK
    f.free_instance(c)


def test_instantiation_rules(fmu_dir, model):
    f = RawFMU3(fmu3(fmu_dir, model))
    token = f.md.instantiationToken.encode()
    args = (b"x", token, None, False, False)
    assert not f.fmi3InstantiateCoSimulation(*args, True, False, None, 0, 7, f._logger, None)  # eventModeUsed
    assert "hasEventMode" in f.messages()[-1]
    assert not f.fmi3InstantiateCoSimulation(*args, False, False, vr_array([0]), 1, 7, f._logger, None)
    assert "intermediateUpdate" in f.messages()[-1]
    assert not f.fmi3InstantiateScheduledExecution(*args, 7, f._logger, None, None, None)
    assert "Scheduled Execution" in f.messages()[-1]
    assert not f.instantiate(token="{00000000-0000-0000-0000-000000000000}")
    assert "instantiationToken" in f.messages()[-1]
    fmi2 = read_model_description(str(fmu_dir / f"{model}.fmu")).guid
    assert not f.instantiate(token=fmi2)  # the FMI 2.0 GUID of the same model is another token
    assert not f.instantiate(name="")
    c = f.instantiate(me=True)
    if model == "PneumaticActuator":
        assert c and f.initialize(c) == OK
        f.free_instance(c)
    else:
        assert not c and "co-simulation only" in f.messages()[-1]
    quiet = f.fmi3InstantiateCoSimulation(*args, False, True, None, 0, 7, type(f._logger)(), None)  # NULL logger
    assert quiet and f.do_step(quiet, 0.0, 1e-3) == ERROR  # no logger: nothing to tell, no crash
    f.free_instance(quiet)


def test_unsupported_functions_say_why(fmu_dir, model):
    f = RawFMU3(fmu3(fmu_dir, model))
    c = f.instantiate()
    assert f.initialize(c) == OK
    b = c_bool()
    for name, args in [("fmi3EnterEventMode", ()), ("fmi3EnterStepMode", ()), ("fmi3EnterConfigurationMode", ()),
                       ("fmi3ExitConfigurationMode", ()), ("fmi3EvaluateDiscreteStates", ()),
                       ("fmi3UpdateDiscreteStates", (byref(b),) * 5 + (byref(c_double()),)),
                       ("fmi3GetOutputDerivatives", (vr_array([0]), 1, (c_int32 * 1)(1), (c_double * 1)(), 1)),
                       ("fmi3GetNumberOfVariableDependencies", (0, byref(c_size_t()))),
                       ("fmi3ActivateModelPartition", (0, 0.0)),
                       ("fmi3GetClock", (vr_array([0]), 1, (c_bool * 1)())),
                       ("fmi3GetIntervalDecimal", (vr_array([0]), 1, (c_double * 1)(), None)),
                       ("fmi3GetContinuousStates", ((c_double * 4)(), 4)),
                       ("fmi3SetTime", (0.0,))]:
        n_log = len(f.log)
        assert getattr(f, name)(c, *args) == ERROR, name
        assert len(f.log) > n_log and f.log[-1][2] == ERROR, name
    assert f.do_step(c, 0.0, 1e-3 if model == "PneumaticActuator" else 2e-3) == OK  # none of it did harm
    f.free_instance(c)


def test_log_messages_double_the_hash(fmu_dir):
    """'#' starts a value reference in an FMI 3.0 message: a literal one is written '##'."""
    f = RawFMU3(fmu3(fmu_dir, "PIDController"))
    c = f.instantiate()
    cats = (c_char_p * 1)(b"no#such")
    assert f.fmi3SetDebugLogging(c, True, 1, cats) == ERROR
    assert "no##such" in f.messages()[-1] and "no#such" not in f.messages()[-1].replace("##", "")
    f.free_instance(c)


def test_logging_follows_the_categories(fmu_dir):
    f = RawFMU3(fmu3(fmu_dir, "PIDController"))
    c = f.instantiate(logging_on=True)
    assert f.initialize(c) == OK
    assert any(s == OK and cat == "logEvents" for _, _, s, cat, _ in f.log)
    assert f.fmi3Reset(c) == OK and f.log[-1][2] == OK  # reset: logging as at instantiation
    n = len(f.log)
    assert f.fmi3SetDebugLogging(c, False, 0, None) == OK
    assert f.fmi3EnterInitializationMode(c, True, 1e-6, 0.0, False, 0.0) == OK and f.fmi3ExitInitializationMode(c) == OK
    assert len(f.log) == n  # OK messages off
    assert f.do_step(c, 0.5, 1e-3) == ERROR and len(f.log) == n + 1  # errors always
    declared = {cat.name for cat in f.md.logCategories}
    assert {cat for _, _, _, cat, _ in f.log} <= declared
    f.free_instance(c)


# --- FMU state -----------------------------------------------------------------------------------

def test_state_round_trips_are_bit_exact(fmu_dir, model):
    f = RawFMU3(fmu3(fmu_dir, model))
    inputs = [v.name for v in f.md.modelVariables if v.causality == "input"]
    outs = [v.name for v in f.md.modelVariables if v.causality in ("output", "local")]
    params = {"noise_std": 1e-4} if model == "PneumaticActuator" else {}

    def run(c, k0, n):
        rows = []
        for k in range(k0, k0 + n):
            assert f.set(c, **excitation(inputs, k)) == OK
            assert f.do_step(c, k * 2e-3, 2e-3) == OK
            rows.append(f.get(c, *outs)[1])
        return rows

    c = f.instantiate()
    assert f.initialize(c, **params) == OK
    run(c, 0, 30)
    status, state = f.get_state(c)
    assert status == OK
    _, blob = f.serialize(c, state)
    reference = run(c, 30, 30)
    assert f.fmi3SetFMUState(c, state) == OK and run(c, 30, 30) == reference
    other = f.instantiate("other")
    status, restored = f.deserialize(other, blob)
    assert status == OK and f.fmi3SetFMUState(other, restored) == OK and run(other, 30, 30) == reference
    _, blob2 = f.serialize(other, restored)
    assert blob2 == blob                                  # serialize(deserialize(b)) == b
    # an FMI 2.0 state of the same model is refused, and the other way round
    f2 = RawFMU(fmu_dir / f"{model}.fmu")
    c2 = f2.instantiate()
    assert f2.initialize(c2, **params) == OK
    _, s2 = f2.get_state(c2)
    _, blob_fmi2 = f2.serialize(c2, s2)
    assert len(blob_fmi2) == len(blob)                    # the same payload, another token
    assert f.deserialize(other, blob_fmi2)[0] == ERROR and "another model or build" in f.messages()[-1]
    assert f2.deserialize(c2, blob)[0] == ERROR
    assert f.fmi3SetFMUState(other, s2) == ERROR and "not a state of" in f.messages()[-1]
    assert f.fmi3FreeFMUState(c, byref(state)) == OK and not state.value
    f.get_state(other)  # never freed by the host: freed with the instance
    f2.free_instance(c2)
    f.free_instance(other)
    f.free_instance(c)
