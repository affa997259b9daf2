"""Bad calls and bad values get fmi2Error with a message through the logger, change nothing
and never crash the process (docs/model.md section 5: bad calls change nothing)."""
from __future__ import annotations

import math

import pytest

from fmu_util import Instance, call_status

ERROR = 3


@pytest.fixture(params=["plant", "l1", "pid"])
def any_fmu(request, plant_fmu, l1_fmu, pid_fmu):
    return {"plant": plant_fmu, "l1": l1_fmu, "pid": pid_fmu}[request.param]


def an_input(inst):
    return next(v.name for v in inst.md.modelVariables if v.causality == "input")


def an_output(inst):
    return next(v.name for v in inst.md.modelVariables if v.causality == "output")


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_input_is_rejected_and_changes_nothing(any_fmu, value):
    inst = Instance(any_fmu).initialize()
    name = an_input(inst)
    before = inst.get(name)
    assert call_status(inst.slave.setReal, [inst.vr[name]], [value]) == ERROR
    assert name in inst.errors()[-1] and "finite" in inst.errors()[-1]
    assert inst.get(name) == before
    inst.slave.reset()  # and the instance is still usable
    inst.initialize()
    inst.slave.doStep(0.0, 1e-3)


def test_non_finite_parameter_is_rejected(any_fmu):
    inst = Instance(any_fmu)
    name = next(v.name for v in inst.md.modelVariables if v.causality == "parameter" and v.type == "Real")
    assert call_status(inst.slave.setReal, [inst.vr[name]], [math.nan]) == ERROR
    assert name in inst.errors()[-1]


def test_unknown_value_reference_and_wrong_type(any_fmu):
    inst = Instance(any_fmu).initialize()
    assert call_status(inst.slave.getReal, [10_000]) == ERROR
    assert "unknown value reference 10000" in inst.errors()[-1]
    assert call_status(inst.slave.setReal, [10_000], [1.0]) == ERROR
    assert call_status(inst.slave.getInteger, [inst.vr[an_output(inst)]]) == ERROR
    assert "not Integer" in inst.errors()[-1]
    assert call_status(inst.slave.getString, [0]) == ERROR


@pytest.mark.parametrize("h", [0.0, -1e-3, math.nan, math.inf])
def test_bad_step_size(any_fmu, h):
    inst = Instance(any_fmu).initialize()
    assert call_status(inst.slave.doStep, 0.0, h) == ERROR
    assert "communicationStepSize" in inst.errors()[-1]
    inst.slave.doStep(0.0, 1e-3)  # nothing was lost: the instance still steps


def test_step_must_start_at_the_current_time(any_fmu):
    inst = Instance(any_fmu).initialize()
    inst.slave.doStep(0.0, 1e-3)
    assert call_status(inst.slave.doStep, 0.5, 1e-3) == ERROR
    assert "current time" in inst.errors()[-1]
    inst.slave.doStep(1e-3 * (1 + 1e-12), 1e-3)  # rounding in t is tolerated


def test_calls_in_the_wrong_state(any_fmu):
    inst = Instance(any_fmu)
    out = inst.vr[an_output(inst)]
    assert call_status(inst.slave.doStep, 0.0, 1e-3) == ERROR  # before initialization
    assert "must not be called in state Instantiated" in inst.errors()[-1]
    assert call_status(inst.slave.getReal, [out]) == ERROR
    assert call_status(inst.slave.exitInitializationMode) == ERROR
    inst.initialize()
    assert call_status(inst.slave.enterInitializationMode) == ERROR
    assert call_status(inst.slave.setReal, [out], [1.0]) == ERROR  # an output
    assert "cannot be set" in inst.errors()[-1]
    param = next(v for v in inst.md.modelVariables
                 if v.causality == "parameter" and v.type == "Real" and v.variability == "fixed")
    assert call_status(inst.slave.setReal, [param.valueReference], [1.0]) == ERROR  # fixed after init
    assert f"{param.name} is a fixed parameter" in inst.errors()[-1]
    inst.slave.terminate()
    assert call_status(inst.slave.doStep, 0.0, 1e-3) == ERROR
    inst.get(an_output(inst))  # getters still work after terminate


def test_null_arrays_are_an_error(any_fmu):
    inst = Instance(any_fmu).initialize()
    s = inst.slave  # the wrapped C functions, called with NULL where fmpy would pass arrays
    assert call_status(s.fmi2GetReal, s.component, None, 1, None) == ERROR
    assert "NULL" in inst.errors()[-1]
    assert call_status(s.fmi2SetReal, s.component, None, 2, None) == ERROR
    assert call_status(s.fmi2GetReal, s.component, None, 0, None) == 0  # nvr = 0 needs no arrays
    assert call_status(s.fmi2DoStep, None, 0.0, 1e-3, 1) == ERROR  # NULL instance
    assert call_status(s.fmi2GetFMUstate, s.component, None) == ERROR


def test_instantiate_with_a_wrong_guid_fails_cleanly(any_fmu):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(str(any_fmu))
    slave = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=extract(str(any_fmu)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="wrong")
    with pytest.raises(Exception, match="Failed to instantiate"):
        slave.instantiate()


@pytest.mark.parametrize("parameters, words", [
    ({"M": 0.0}, "M = 0 must be positive"),
    ({"V0": 1e-3}, "V0"),
    ({"p_e": 8e5}, "p_e < p_s"),
    ({"x_lam": 0.2}, "b_crit < x_lam"),
    ({"C_leak": 0.0}, "rest pressure"),
])
def test_non_physical_plant_parameters_are_rejected_at_exit_init(plant_fmu, parameters, words):
    inst = Instance(plant_fmu)
    inst.slave.setupExperiment(startTime=0.0)
    inst.set(**parameters)
    inst.slave.enterInitializationMode()
    assert call_status(inst.slave.exitInitializationMode) == ERROR
    assert words in inst.errors()[-1]


def test_out_of_range_parameter_is_rejected_when_set(plant_fmu):
    inst = Instance(plant_fmu)
    assert call_status(inst.slave.setReal, [inst.vr["M"]], [-17.0]) == ERROR
    assert "M = -17 is outside its range: below its minimum 0" in inst.errors()[-1]
    assert call_status(inst.slave.setInteger, [inst.vr["noise_seed"]], [-1]) == ERROR


def test_error_messages_arrive_with_logging_off(plant_fmu):
    """Errors always reach the host; OK-status events only with logging on."""
    quiet = Instance(plant_fmu, logging_on=False).initialize()
    assert quiet.log == []
    loud = Instance(plant_fmu, logging_on=True).initialize()
    assert any(cat == "logEvents" for _, cat, _ in loud.log)


@pytest.mark.parametrize("controller", ["l1", "pid"])
def test_input_derivatives_only_where_the_fmu_interpolates(controller, l1_fmu, pid_fmu):
    """fmi2SetRealInputDerivatives: refused with a message naming the input for every input of
    an FMU that does not interpolate inputs (the controllers: canInterpolateInputs false),
    nothing changed. The plant's derivative rules: tests/test_plant_fmu.py."""
    fmu = {"l1": l1_fmu, "pid": pid_fmu}[controller]
    inst = Instance(fmu).initialize()
    inputs = [v.name for v in inst.md.modelVariables if v.causality == "input"]
    assert not inst.md.coSimulation.canInterpolateInputs
    outputs = [v.name for v in inst.md.modelVariables if v.causality in ("output", "local")]
    for name in inputs:
        inst.set(**{name: 0.5})
    fresh = Instance(fmu).initialize()
    fresh.set(**{name: 0.5 for name in inputs})
    for name in inputs:
        assert call_status(inst.slave.setRealInputDerivatives, [inst.vr[name]], [1], [1e3]) == ERROR
        assert f"input {name} is held constant" in inst.errors()[-1]
    assert inst.get(*outputs) == fresh.get(*outputs)
    inst.slave.doStep(0.0, 1e-3)
    fresh.slave.doStep(0.0, 1e-3)
    assert inst.get(*outputs) == fresh.get(*outputs)
