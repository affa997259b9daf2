"""The closed loop in two other co-simulation masters: libcosim (libcosimpy, the Open Simulation
Platform's master) and ecos (ecospy). Each gets the project's FMUs, the loop's connections
(l1_pneumatic_cosim.loop.default_connections) and the scenario's external signals, and returns the loop
sampled at the communication points, to be held against l1_pneumatic_cosim.master's result.

External signals. Neither importer evaluates Python functions or has a signal-source FMU, so
they are fed the way their APIs allow, step by step: libcosim through an override manipulator
(`slave_real_values` before each `step()`, plus `real_initial_value` for the values of t_0),
ecos through `set_real` on the inputs before each `step()`. Both take every input as held over
the step (neither sets input derivatives): the master's twin is Scenario(input_derivatives=False).

Step semantics (what separates them from l1_pneumatic_cosim.master, measured in tests/test_interop_importers.py
and in docs/toolchains.md, "Step semantics"): l1_pneumatic_cosim.master is ordered (Gauss-Seidel) in
the order the ModelStructure dependencies imply: at t_k it sets F_ext(t_k), reads the plant
outputs, sets the controller inputs, reads u(t_k), sets the plant's u, then steps both. libcosim
and ecos are Jacobi: both FMUs step, then the connections carry the outputs read after the
step. An output with direct feedthrough is then computed from the inputs of the previous point:
the PID's u(t_k) reaches the plant as f(y(t_(k-1)), ...), a delay of one step on u, and the
plant's a (feedthrough from F_ext) reaches the L1 controller with F_ext(t_(k-1)). Outputs without
feedthrough (y, v, p_P, p_N, the L1 u, which is its filter state) are the same in both orders.
So the loop's difference from the master is first order in the step, and zero for the L1
loop without the perturbation (F_ext = 0: nothing with feedthrough changes).

Sensing. The loop is the scenario's sensing, as on the master (l1_pneumatic_cosim.loop.closed_loop): the
sensing's plant sensors and controller `sensing` under the preset's and the run's parameters,
and a controller in bench sensing (the default) gets no v and a (default_connections). Then the
L1 loop has no output with feedthrough on its path (a, the plant's only one, is not connected)
and is the master's up to rounding also with the perturbation; the PID's u still feeds through
from y.

FMI 3.0: ecos imports the FMI 3.0 pair; libcosimpy 0.0.6 does not (its FMI Library reads FMI
1.0 and 2.0; `add_local_slave` of an FMI 3.0 FMU ends the process with a segmentation fault),
so FMI3_SUPPORT says which importer takes which version. Neither sets an Enumeration variable
(libcosim's FMI Library ignores them, ecos has no property for them): the L1 FMU runs its default
variant there, and a preset that sets `variant` is an ImporterError.
"""
from __future__ import annotations

import importlib.util
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.loop import CONTROLLER, PLANT, PLANT_OUTPUTS, Scenario, controller_spec, default_connections
from l1_pneumatic_cosim.loop.closed_loop import sensing_parameters
from l1_pneumatic_cosim.loop.request import check_set_parameters
from l1_pneumatic_cosim.master import FMUDescription
from l1_pneumatic_cosim.recording import float_table

IMPORTERS = ("libcosim", "ecos")
#: the Python package that brings each importer
PACKAGES = {"libcosim": "libcosimpy", "ecos": "ecospy"}
#: FMI versions each importer loads (libcosimpy 0.0.6 crashes on FMI 3.0, see above)
FMI_VERSIONS = {"libcosim": (2,), "ecos": (2, 3)}
#: recorded at every communication point (the master's column names)
RECORD = (*(f"{PLANT}.{n}" for n in PLANT_OUTPUTS), f"{CONTROLLER}.u")


class ImporterUnavailable(CosimError):
    """The importer's package is missing or does not load here; the message says why."""


class ImporterError(CosimError):
    """A call of the importer failed; one line."""


def availability(importer: str) -> str | None:
    """None if the importer can run here, else why not (the import error's message)."""
    package = PACKAGES[importer]
    if importlib.util.find_spec(package) is None:
        return f"{package} is not installed (pip install {package})"
    try:
        if importer == "libcosim":
            from libcosimpy import CosimExecution  # noqa: F401  (loads libcosimc.so)
        else:
            import ecospy  # noqa: F401  (loads libecosc.so, which needs libtbb.so.12)
    except (ImportError, OSError) as e:
        return f"{package} does not load: {e}"
    return None


def require(importer: str) -> None:
    if importer not in PACKAGES:
        raise CosimError(f"unknown importer {importer!r}; choose from {', '.join(IMPORTERS)}")
    reason = availability(importer)
    if reason:
        raise ImporterUnavailable(reason)


@dataclass
class LoopSetup:
    """The loop as an importer needs it: the FMUs, their variables, the internal connections
    (source role, name, target role, name), the external inputs (signal, role, name) and the
    parameters to set before initialisation (role -> {name: value})."""
    fmus: dict[str, Path]
    descriptions: dict[str, FMUDescription]
    internal: list[tuple[str, str, str, str]] = field(default_factory=list)
    external: list[tuple[str, str, str]] = field(default_factory=list)
    parameters: dict[str, dict[str, object]] = field(default_factory=dict)

    def variable(self, role: str, name: str):
        try:
            return self.descriptions[role].variables[name]
        except KeyError:
            raise CosimError(f"{role} has no variable {name!r}") from None


def loop_setup(controller: str, plant_fmu, controller_fmu, overrides: Mapping[str, object] | None = None,
               sensing: str | None = None) -> LoopSetup:
    """The loop plant + `controller` preset in `sensing` (default: the Scenario's), as on the
    master: the sensing's parameters, the preset's, then overrides ("role.name" -> value); a
    controller whose `sensing` ends up 1 (bench) gets no v and a. What the master refuses before
    a run (a parameter the L1 variant ignores, variant 6 off bench sensing) is a CosimError here
    too: the importers would not say it (ecos runs on past the FMU's error, libcosim aborts the
    process)."""
    spec = controller_spec(controller)
    sensing = Scenario().sensing if sensing is None else sensing
    fmus = {PLANT: Path(plant_fmu), CONTROLLER: Path(controller_fmu)}
    desc = {role: FMUDescription(role, path) for role, path in fmus.items()}
    setup = LoopSetup(fmus, desc, parameters={PLANT: {}, CONTROLLER: {}})
    chosen = sensing_parameters(sensing)
    given = {**chosen, **{f"{CONTROLLER}.{k}": v for k, v in spec.parameters.items()}}
    for ref, value in (overrides or {}).items():
        role, _, name = ref.partition(".")
        if role not in setup.parameters or not name:
            raise CosimError(f"override {ref!r} is not role.name with role plant or controller")
        given[ref] = value
    for ref, value in given.items():
        role, _, name = ref.partition(".")
        setup.parameters[role][name] = value
    mode = setup.parameters[CONTROLLER].get("sensing", desc[CONTROLLER].defaults().get("sensing", 0))
    for src, dst in default_connections(desc[CONTROLLER].inputs, bench_sensing=int(mode) == 1):
        d_role, _, d_name = dst.partition(".")
        if "." in src:
            s_role, _, s_name = src.partition(".")
            setup.internal.append((s_role, s_name, d_role, d_name))
        else:
            setup.external.append((src, d_role, d_name))
    for role, params in setup.parameters.items():
        for name in params:
            setup.variable(role, name)        # an unknown name is an error here, not in the importer
    check_set_parameters(spec, desc[CONTROLLER], Scenario(sensing=sensing), list((overrides or {}).items()))
    return setup


def _result(scenario: Scenario, columns: Mapping[str, np.ndarray]) -> np.ndarray:
    times = scenario.times()
    signals = scenario.sampled(times)
    return float_table({"time": times, **signals, **columns})


# --- libcosim -------------------------------------------------------------------------------------

def _libcosim_step_ns(setup: LoopSetup, scenario: Scenario) -> int:
    """The step in nanoseconds, once what libcosim cannot take is refused (before its package is
    asked for: installing it would not help)."""
    for role, desc in setup.descriptions.items():
        if desc.fmi_version != 2:
            raise ImporterError(f"libcosim loads FMI 1.0/2.0 only; {setup.fmus[role].name} is FMI {desc.fmi_version}")
    step_ns = int(round(scenario.step * 1e9))
    if abs(step_ns * 1e-9 - scenario.step) > 1e-15:
        raise ImporterError(f"libcosim steps in whole nanoseconds; {scenario.step} s is not one")
    return step_ns


def _libcosim_ok(status, what: str) -> None:
    if status not in (0, True):
        raise ImporterError(f"libcosim: {what} failed")


def _libcosim_wire(ex, index: dict, setup: LoopSetup) -> None:
    """The internal connections and the parameters' initial values."""
    for s_role, s_name, d_role, d_name in setup.internal:
        _libcosim_ok(ex.connect_real_variables(index[s_role], setup.variable(s_role, s_name).vr,
                                               index[d_role], setup.variable(d_role, d_name).vr),
                     f"connect {s_name} -> {d_name}")
    setters = {"Real": (ex.real_initial_value, float), "Integer": (ex.integer_initial_value, int),
               "Boolean": (ex.boolean_initial_value, bool)}
    for role, params in setup.parameters.items():
        for name, value in params.items():
            var = setup.variable(role, name)
            if var.type not in setters:   # libcosim's FMI Library ignores Enumeration variables
                raise ImporterError(f"libcosim cannot set {role}.{name}: it ignores {var.type} variables "
                                    "(only the FMU's default can run)")
            setter, cast = setters[var.type]
            _libcosim_ok(setter(index[role], var.vr, cast(value)), f"initial value {role}.{name}")


def run_libcosim(setup: LoopSetup, scenario: Scenario) -> np.ndarray:
    """The loop in libcosim's fixed-step algorithm; one row per communication point."""
    step_ns = _libcosim_step_ns(setup, scenario)
    require("libcosim")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    ex = CosimExecution.from_step_size(step_ns)
    index = {role: ex.add_local_slave(CosimLocalSlave(fmu_path=str(path), instance_name=role))
             for role, path in setup.fmus.items()}
    if min(index.values()) < 0:
        raise ImporterError(f"libcosim could not load the FMUs ({index})")
    _libcosim_wire(ex, index, setup)
    signals = scenario.sampled()
    external = [(signals[sig], index[role], setup.variable(role, name).vr) for sig, role, name in setup.external]
    for values, slave, vr in external:           # the values of t_0, used by the initialisation
        _libcosim_ok(ex.real_initial_value(slave, vr, float(values[0])), "initial value of an external input")
    manipulator = CosimManipulator.create_override()
    observer = CosimObserver.create_last_value()
    _libcosim_ok(ex.add_manipulator(manipulator), "add_manipulator")
    _libcosim_ok(ex.add_observer(observer), "add_observer")

    reads = [(ref, index[ref.split(".")[0]], setup.variable(*ref.split(".")).vr) for ref in RECORD]
    n = len(scenario.times())
    data = {ref: np.empty(n) for ref in RECORD}
    for k in range(n):
        for values, slave, vr in external:       # applied when the next step commences
            _libcosim_ok(manipulator.slave_real_values(slave, [vr], [float(values[k])]), "slave_real_values")
        for ref, slave, vr in reads:
            # the last-value observer has no sample before the first step: row 0 is NaN
            data[ref][k] = observer.last_real_values(slave, [vr])[0] if k else np.nan
        if k < n - 1:
            _libcosim_ok(ex.step(), f"step at t = {scenario.times()[k]:g}")
    return _result(scenario, data)


# --- ecos -----------------------------------------------------------------------------------------

def run_ecos(setup: LoopSetup, scenario: Scenario) -> np.ndarray:
    """The loop in ecos's fixed-step simulation; one row per communication point."""
    require("ecos")
    from ecospy import EcosLib, EcosSimulation, EcosSimulationStructure

    EcosLib.set_log_level("warn")

    def call(what, f, *args):
        try:
            return f(*args)
        except Exception as e:  # noqa: BLE001 - ecospy raises bare Exception with ecos's last error
            raise ImporterError(f"ecos: {what} failed: {e}") from e

    structure = EcosSimulationStructure()
    for role, path in setup.fmus.items():
        call(f"add_model({path.name})", structure.add_model, role, str(path))
    for s_role, s_name, d_role, d_name in setup.internal:
        call(f"connect {s_name} -> {d_name}", structure.make_real_connection,
             f"{s_role}::{s_name}", f"{d_role}::{d_name}")
    sim = call("creating the simulation", EcosSimulation, scenario.step, None, structure)
    try:
        setters = {"Real": (sim.set_real, float), "Integer": (sim.set_integer, int), "Boolean": (sim.set_bool, bool)}
        for role, params in setup.parameters.items():
            for name, value in params.items():
                vtype = setup.variable(role, name).type
                if vtype not in setters:   # ecos has no property for an Enumeration variable
                    raise ImporterError(f"ecos cannot set {role}.{name}: it has no property for {vtype} variables "
                                        "(only the FMU's default can run)")
                setter, cast = setters[vtype]
                call(f"set {role}.{name}", setter, f"{role}::{name}", cast(value))
        signals = scenario.sampled()
        external = [(signals[sig], f"{role}::{name}") for sig, role, name in setup.external]
        reads = [(ref, ref.replace(".", "::", 1)) for ref in RECORD]
        n = len(scenario.times())
        data = {ref: np.empty(n) for ref in RECORD}
        for k in range(n):
            for values, ident in external:
                call(f"set_real({ident})", sim.set_real, ident, float(values[k]))
            if k == 0 and not sim.init(scenario.start):
                raise ImporterError(f"ecos: init failed: {EcosLib.get_last_error()}")
            for ref, ident in reads:
                data[ref][k] = call(f"get_real({ident})", sim.get_real, ident)
            if k < n - 1:
                call(f"step at t = {scenario.times()[k]:g}", sim.step)
        call("terminate", sim.terminate)
    finally:
        sim.free()
    return _result(scenario, data)


RUNNERS = {"libcosim": run_libcosim, "ecos": run_ecos}


def run(importer: str, controller: str, scenario: Scenario, plant_fmu, controller_fmu,
        overrides: Mapping[str, object] | None = None) -> np.ndarray:
    """The loop plant + `controller` preset in `importer` (in the scenario's sensing), columns
    "time", the external signals, then RECORD ("plant.y", ..., "controller.u")."""
    require(importer)
    return RUNNERS[importer](loop_setup(controller, plant_fmu, controller_fmu, overrides, scenario.sensing), scenario)
