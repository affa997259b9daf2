"""One closed-loop experiment (docs/model.md section 4) on the master: `closed_loop` wires the
plant and a controller preset for a Scenario into a CoSimulation, `run_closed_loop` resolves
the run's request (l1_pneumatic_cosim.loop.request), runs it and returns a tidy result (the columns of
result.csv) with the metrics and the run's health.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from l1_pneumatic_cosim.loop.controllers import ControllerSpec
from l1_pneumatic_cosim.recording import float_table
from l1_pneumatic_cosim.loop.metrics import compute_metrics, health
from l1_pneumatic_cosim.loop.request import RunRequest, recorded_columns, resolve_request
from l1_pneumatic_cosim.loop.scenario import REFERENCE_SIGNALS, Scenario
from l1_pneumatic_cosim.loop.sensing import sensing as sensing_of
from l1_pneumatic_cosim.loop.wiring import CONTROLLER, PLANT, default_connections


def closed_loop(spec: ControllerSpec, scenario: Scenario, plant_fmu, controller_fmu,
                overrides: Mapping[str, object] | None = None, record=(),
                plant_me_tolerance: float | None = None, descriptions: Mapping[str, object] | None = None):
    """The co-simulation (l1_pneumatic_cosim.master.CoSimulation) of one experiment. overrides: "plant.x" /
    "controller.x" -> value, applied over the sensing's and the controller preset's parameters.
    record: further "role.name" variables to record. plant_me_tolerance: run the plant as Model
    Exchange at this relative tolerance. descriptions: role -> the l1_pneumatic_cosim.master.FMUDescription of
    that FMU if already read (its modelDescription.xml is then not read again). A controller in
    bench sensing gets no v and a."""
    from l1_pneumatic_cosim.master import CoSimulation, FMUDescription   # loads fmpy: only when a loop is built
    descriptions = dict(descriptions or {})
    ctrl = descriptions.get(CONTROLLER) or FMUDescription(CONTROLLER, controller_fmu)
    parameters = {**sensing_parameters(scenario.sensing),
                  **{f"{CONTROLLER}.{k}": v for k, v in spec.parameters.items()}}
    parameters.update(overrides or {})
    bench = int(parameters.get(f"{CONTROLLER}.sensing", ctrl.defaults().get("sensing", 0))) == 1
    # the true position is recorded where the measured one differs from it (e is taken on it)
    true_y = [f"{PLANT}.y_true"] if any(parameters.get(f"{PLANT}.{n}") for n in POSITION_SENSOR) else []
    return CoSimulation({PLANT: plant_fmu, CONTROLLER: controller_fmu}, default_connections(ctrl.inputs, bench),
                        scenario.signals(), parameters, recorded_columns(spec, ctrl.variables, (*true_y, *record)),
                        step=scenario.step, stop=scenario.stop, start=scenario.start,
                        input_derivatives=scenario.input_derivative_signals(), events=scenario.events,
                        model_exchange={PLANT: plant_me_tolerance} if plant_me_tolerance else None,
                        descriptions={**descriptions, CONTROLLER: ctrl})


#: the plant parameters that make the measured y differ from y_true
POSITION_SENSOR = ("noise_std", "y_resolution")


def sensing_parameters(name: str) -> dict[str, object]:
    """The parameters a sensing sets: the plant's sensors and the controller's sensing mode."""
    chosen = sensing_of(name)
    return {**{f"{PLANT}.{k}": v for k, v in chosen.plant.items()}, f"{CONTROLLER}.sensing": chosen.controller_mode}


def parameters_by_role(refs: Mapping[str, object]) -> dict[str, dict[str, object]]:
    """{"role.name": value} as role -> {name: value}, for the plant and the controller (each
    present, empty if nothing is set on it): what a loop that sets each FMU itself needs."""
    out: dict[str, dict[str, object]] = {PLANT: {}, CONTROLLER: {}}
    for ref, value in refs.items():
        role, _, name = ref.partition(".")
        out[role][name] = value
    return out


#: columns of result.csv, before the controller diagnostics (y: the measured position the
#: controller got; y_true: the plant's position, on which e is taken)
RESULT_COLUMNS = ("time", "y_ref", "y", "y_true", "e", "u", "F_ext", "p_P", "p_N", "v", "a",
                  "y_ref_d", "y_ref_dd", "y_ref_ddd")


def tidy(raw: np.ndarray, spec: ControllerSpec, extra=()) -> np.ndarray:
    """The master's result with short names: RESULT_COLUMNS, the diagnostics, then `extra`
    ("role.name" recorded on request, under their full names); e = y_ref - y_true."""
    y_true = raw[f"{PLANT}.y_true"] if f"{PLANT}.y_true" in raw.dtype.names else raw[f"{PLANT}.y"]
    cols = {"time": raw["time"], "y_ref": raw["y_ref"], "y": raw[f"{PLANT}.y"], "y_true": y_true,
            "e": raw["y_ref"] - y_true, "u": raw[f"{CONTROLLER}.u"], "F_ext": raw["F_ext"]}
    for n in ("p_P", "p_N", "v", "a"):
        cols[n] = raw[f"{PLANT}.{n}"]
    for n in REFERENCE_SIGNALS[1:]:
        cols[n] = raw[n]
    for n in spec.diagnostics:
        if f"{CONTROLLER}.{n}" in raw.dtype.names:
            cols[n] = raw[f"{CONTROLLER}.{n}"]
    for ref in extra:
        if ref not in cols:
            cols[ref] = raw[ref]
    return float_table(cols)


@dataclass
class RunResult:
    """One run's outcome.

    data: a structured array, one row per communication point t_k = start + k step, with the
    float64 columns (RESULT_COLUMNS) time (s), y_ref (m), y (m: the measured position the
    controller got), y_true (m: the plant's position; = y with exact sensing), e = y_ref - y_true
    (m), u (V), F_ext (N), p_P, p_N (Pa), v (m/s), a (m/s^2), y_ref_d (m/s), y_ref_dd (m/s^2),
    y_ref_ddd (m/s^3), then the controller's diagnostics (L1: s, s_hat, s_tilde (m/s^2), d, eta
    (m/s^3), Omega_hat (m/s^3/V), theta_norm, sigma_hat (m/s^3), a_used (m/s^2), K_eff (the
    normalised filter gain), v_est (m/s), a_est (m/s^2), gain_hf (m/s^3/V), gain_vel (m/s/V), chatter
    (V: variant 6's hunting detector), Omega_floor (m/s^3/V: its floor of Omega_hat); PID: I
    (m s), v_est (m/s); docs/model.md
    sections 2-3), then the variables asked for with record= under their "role.name".
    metrics: over the samples of `window` (s): mean_abs_e, min_e, max_e, std_e (m), max_abs_u,
    du_rms (V), p_min, p_max (Pa) (l1_pneumatic_cosim.loop.metrics.compute_metrics).
    health: saturation_fraction, du_rms (V), du_alternation, diverged, healthy
    (l1_pneumatic_cosim.loop.metrics.health). info: the master's RunInfo (wall_time_s, steps, steps_per_s).
    label: what the run is (the controller, then every override and event). request: how the
    run was made (l1_pneumatic_cosim.loop.request).
    """
    spec: ControllerSpec
    scenario: Scenario
    data: np.ndarray                 # tidy(), one row per communication point
    metrics: dict[str, float]
    info: object                     # l1_pneumatic_cosim.master.RunInfo
    window: tuple[float, float]
    label: str = ""                  # what this run is: its controller and changes (ControllerSpec.describe)
    request: RunRequest | None = None
    health: dict | None = None

    def summary(self) -> dict:
        """metrics.json: the metrics, wall_time_s and steps, setup_time_s (loading, instantiating and
        initialising the FMUs), the stepping loop that ran (kernel: "c" or
        "python", kernel_reason: why Python; me_integrators with a Model Exchange plant), the health, what was run (controller,
        label, trajectory, perturbation) and the whole request (replayable)."""
        out = {**self.metrics, "wall_time_s": self.info.wall_time_s, "setup_time_s": self.info.setup_time_s,
               "steps": self.info.steps,
               "steps_per_s": self.info.steps_per_s, "kernel": getattr(self.info, "kernel", ""),
               "kernel_reason": getattr(self.info, "kernel_reason", ""), "window_s": list(self.window),
               "controller": self.spec.key, "label": self.label, "trajectory": self.scenario.trajectory,
               "perturbation": self.scenario.perturbation, "sensing": self.scenario.sensing}
        if getattr(self.info, "me_integrators", None):
            out["me_integrators"] = dict(self.info.me_integrators)
        if self.health is not None:
            out["health"] = dict(self.health)
        if self.request is not None:
            out["request"] = self.request.to_dict()
        return out


def run_closed_loop(controller: str = "l1", scenario: Scenario | None = None, *,
                    overrides: Mapping[str, object] | None = None, record=(), fmu_dir=None,
                    build: bool = True, fmu_paths: Mapping[str, object] | None = None,
                    progress=None, log=None, fmi_version: int = 2, plant_interface: str = "cs",
                    me_tolerance: float = 1e-10) -> RunResult:
    """One closed-loop experiment of the preset `controller` (a key of l1_pneumatic_cosim.loop.CONTROLLERS)
    in `scenario` (default Scenario(): 0.2pi, perturbation on, 15 s at 1 ms).

    overrides: {"plant.M": 25.0, "controller.K_pc": 12, ...} for the whole run (values or
    their text); record: further "role.name" variables to record. The FMUs come from
    fmu_paths ({model name: path}) if given, else from the FMU folder (fmu_dir, else
    $COSIM_FMU_DIR, else ~/.cache/l1-pneumatic-cosim/fmus; FMI `fmi_version`), built there on
    first use unless build=False; log receives the build messages. progress(k, n) is called
    as the steps advance. plant_interface "me": the plant runs as Model Exchange, integrated
    by the master at the relative tolerance me_tolerance (Dormand-Prince 5(4) in C, fmpy's
    CVode without a C compiler: l1_pneumatic_cosim.master.model_exchange; docs/model.md section 4).
    Returns a RunResult (its docstring names the data columns, metrics and health keys).
    Raises CosimError for a request that cannot run, or an FMU that fails."""
    request = resolve_request(controller, scenario, overrides=overrides, fmu_dir=fmu_dir, build=build,
                              fmu_paths=fmu_paths, log=log, fmi_version=fmi_version,
                              plant_interface=plant_interface, me_tolerance=me_tolerance, record=record)
    return run_request(request, record=record, progress=progress)


def run_request(request: RunRequest, *, record=(), progress=None) -> RunResult:
    """Runs a resolved request (l1_pneumatic_cosim.loop.request.resolve_request); see run_closed_loop."""
    spec, scenario = request.spec, request.scenario
    plant, ctrl = request.fmu(PLANT), request.fmu(CONTROLLER)
    sim = closed_loop(spec, scenario, plant.path, ctrl.path, request.overrides_dict, record,
                      plant_me_tolerance=request.me_tolerance if request.plant_interface == "me" else None,
                      descriptions=request.descriptions)
    raw = sim.run(progress=progress)
    data = tidy(raw, spec, record)
    window = scenario.metric_window()
    metrics = compute_metrics(data["time"], data["e"], data["u"], data["p_P"], data["p_N"], window)
    state = health(data["time"], data["e"], data["u"], float(request.controller_parameter("u_max")), window,
                   e_limit=scenario.amplitude)
    label = describe(spec, request.descriptions[CONTROLLER], request.overrides_dict, scenario.events)
    return RunResult(spec, scenario, data, metrics, sim.info, window, label, request, state)


def describe(spec: ControllerSpec, controller_fmu, overrides: Mapping[str, object] | None = None,
             events=()) -> str:
    """What a run is: the preset's label with its FMU's parameter values (the FMU defaults,
    then the preset's parameters), then the run's overrides and events (ControllerSpec.describe).
    controller_fmu: the FMU's path or its l1_pneumatic_cosim.master.FMUDescription."""
    from l1_pneumatic_cosim.master import FMUDescription
    desc = controller_fmu if isinstance(controller_fmu, FMUDescription) else FMUDescription(CONTROLLER, controller_fmu)
    return spec.describe(desc.defaults(), overrides, events)
