"""What differs between FMI 2.0 and 3.0 for the master, one adapter per version (Fmi2, Fmi3),
chosen once per FMU from its modelDescription (`adapter`): the names of the C functions and
of the statuses, fmpy's classes, the typed setters, the set-up sequence, the log callback, the
discrete-state update of Model Exchange, and whether inputs take derivatives. Everything else
in the master is written once for both.
"""
from __future__ import annotations

from typing import Callable

from fmpy.fmi2 import FMU2Model, FMU2Slave
from fmpy.fmi3 import FMU3Model, FMU3Slave


class Fmi2:
    """FMI 2.0 (fmpy's FMU2Slave / FMU2Model)."""
    version = 2
    prefix = "fmi2"
    status_names = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending")
    #: the C functions the master steps with (None: the version has none)
    step_calls = {"get": "fmi2GetReal", "set": "fmi2SetReal", "der": "fmi2SetRealInputDerivatives",
                  "step": "fmi2DoStep"}
    #: fmi2GetReal / fmi2SetReal take no array length after the values
    values_take_length = False
    #: fmi2DoStep's signature (the C kernel's Step.fmi_version)
    step_signature = 2
    #: the Model Exchange functions of l1_pneumatic_cosim.master.kernel.ModelExchange, by its field names
    me_calls = {"set_time": "fmi2SetTime", "get_states": "fmi2GetContinuousStates",
                "set_states": "fmi2SetContinuousStates", "get_derivatives": "fmi2GetDerivatives",
                "get_real": "fmi2GetReal", "set_real": "fmi2SetReal",
                "completed_step": "fmi2CompletedIntegratorStep", "get_event_indicators": "fmi2GetEventIndicators",
                "enter_event_mode": "fmi2EnterEventMode", "update_discrete_states": "fmi2NewDiscreteStates",
                "enter_continuous_time_mode": "fmi2EnterContinuousTimeMode"}
    slaves = {"coSimulation": FMU2Slave, "modelExchange": FMU2Model}

    def status_name(self, status: int) -> str:
        names = self.status_names
        return names[status] if 0 <= status < len(names) else f"status {status}"

    def interpolates_inputs(self, md) -> bool:
        """Whether the co-simulation FMU takes first-order input derivatives."""
        return bool(md.coSimulation.canInterpolateInputs)

    def instantiate(self, slave, make_callbacks: Callable, log_plain: Callable) -> tuple:
        """fmi2Instantiate with callbacks of the master's log routing (make_callbacks() ->
        (callbacks, key)); returns them, to keep alive as long as the instance and to drop at
        close (FMI 3.0: log_plain(env, status, category, message) per instance, no key)."""
        callbacks, key = make_callbacks()
        slave.instantiate(callbacks=callbacks, loggingOn=False)
        return callbacks, key

    def setters(self, slave) -> dict[str, tuple[Callable, str]]:
        """master type -> (fmpy setter, C function name)."""
        return {"Real": (slave.setReal, "fmi2SetReal"), "Integer": (slave.setInteger, "fmi2SetInteger"),
                "Enumeration": (slave.setInteger, "fmi2SetInteger"), "Boolean": (slave.setBoolean, "fmi2SetBoolean")}

    def before_parameters(self, slave, start: float, stop: float | None) -> tuple[str, Callable] | None:
        """The call that comes before the parameters are set (name, call), if any."""
        return "fmi2SetupExperiment", lambda: slave.setupExperiment(startTime=start, stopTime=stop)

    def enter_initialization(self, slave, start: float, stop: float | None) -> tuple[str, Callable]:
        return "fmi2EnterInitializationMode", slave.enterInitializationMode

    def update_discrete_states(self, slave) -> tuple[bool, bool, bool]:
        """One discrete-state update of Model Exchange: (another is needed, the FMU asks to end
        the simulation, it asks for a time event)."""
        flags = slave.newDiscreteStates()
        return bool(flags[0]), bool(flags[1]), bool(flags[4])

    def get_values(self, slave) -> Callable:
        return slave.getReal

    def set_values(self, slave) -> Callable:
        return slave.setReal

    def get_derivatives(self, slave) -> Callable:
        return slave.getDerivatives


class Fmi3(Fmi2):
    """FMI 3.0 (fmpy's FMU3Slave / FMU3Model); Float64 / Int32 are the master's Real / Integer."""
    version = 3
    prefix = "fmi3"
    status_names = ("fmi3OK", "fmi3Warning", "fmi3Discard", "fmi3Error", "fmi3Fatal")
    step_calls = {"get": "fmi3GetFloat64", "set": "fmi3SetFloat64", "der": None, "step": "fmi3DoStep"}
    values_take_length = True
    step_signature = 3
    me_calls = {"set_time": "fmi3SetTime", "get_states": "fmi3GetContinuousStates",
                "set_states": "fmi3SetContinuousStates", "get_derivatives": "fmi3GetContinuousStateDerivatives",
                "get_real": "fmi3GetFloat64", "set_real": "fmi3SetFloat64",
                "completed_step": "fmi3CompletedIntegratorStep", "get_event_indicators": "fmi3GetEventIndicators",
                "enter_event_mode": "fmi3EnterEventMode", "update_discrete_states": "fmi3UpdateDiscreteStates",
                "enter_continuous_time_mode": "fmi3EnterContinuousTimeMode"}
    slaves = {"coSimulation": FMU3Slave, "modelExchange": FMU3Model}

    def interpolates_inputs(self, md) -> bool:
        return False             # FMI 3.0 co-simulation has no input derivatives

    def instantiate(self, slave, make_callbacks: Callable, log_plain: Callable) -> tuple:
        slave.instantiate(loggingOn=False, logMessage=log_plain)   # FMI 3.0 logs plain strings
        return None, None

    def setters(self, slave) -> dict[str, tuple[Callable, str]]:
        return {"Real": (slave.setFloat64, "fmi3SetFloat64"), "Integer": (slave.setInt32, "fmi3SetInt32"),
                "Enumeration": (slave.setInt64, "fmi3SetInt64"), "Boolean": (slave.setBoolean, "fmi3SetBoolean")}

    def before_parameters(self, slave, start, stop):
        return None              # the experiment comes with fmi3EnterInitializationMode

    def enter_initialization(self, slave, start, stop):
        return "fmi3EnterInitializationMode", lambda: slave.enterInitializationMode(startTime=start, stopTime=stop)

    def update_discrete_states(self, slave) -> tuple[bool, bool, bool]:
        flags = slave.updateDiscreteStates()
        return bool(flags[0]), bool(flags[1]), bool(flags[4])

    def get_values(self, slave) -> Callable:
        return slave.getFloat64

    def set_values(self, slave) -> Callable:
        return slave.setFloat64

    def get_derivatives(self, slave) -> Callable:
        return slave.getContinuousStateDerivatives


FMI2, FMI3 = Fmi2(), Fmi3()


def adapter(fmi_version: str) -> Fmi2:
    """The adapter of a modelDescription's fmiVersion attribute ("2.0", "3.0", ...)."""
    return FMI3 if str(fmi_version).startswith("3") else FMI2
