"""The paper's closed-loop experiments (MODEL.md section 4) on top of the master.

A Scenario is the reference trajectory, the perturbation force and the time grid; a controller
key ("l1", "pid", "pi") picks the controller FMU and its parameters. `run_closed_loop` builds
the FMUs if needed, wires plant and controller, runs, and returns a tidy result (structured
array with the columns of result.csv) with the metrics.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

from . import fmus as fmu_files
from .fmu_instance import CosimError, FMUDescription
from .master import CoSimulation, RunInfo
from .metrics import WINDOW, compute_metrics

#: trajectory name -> omega / pi (yr = A sin(omega t))
TRAJECTORIES = {"0.2pi": 0.2, "0.4pi": 0.4}
REFERENCE_SIGNALS = ("y_ref", "y_ref_d", "y_ref_dd", "y_ref_ddd")
PLANT_OUTPUTS = ("y", "v", "a", "p_P", "p_N")
PLANT, CONTROLLER = "plant", "controller"   # the roles


@dataclass(frozen=True)
class Scenario:
    trajectory: str = "0.2pi"
    perturbation: bool = True
    amplitude: float = 0.05        # m
    F_amp: float = 200.0           # N
    f_F: float = 0.15              # Hz
    start: float = 0.0
    stop: float = 15.0
    step: float = 1e-3
    window: tuple[float, float] = WINDOW

    def __post_init__(self):
        if self.trajectory not in TRAJECTORIES:
            raise CosimError(f"unknown trajectory {self.trajectory!r}; choose from {', '.join(TRAJECTORIES)}")

    @property
    def omega(self) -> float:
        return TRAJECTORIES[self.trajectory] * np.pi

    def metric_window(self) -> tuple[float, float]:
        """The metric window clipped to the run; a run ending before it uses the whole run."""
        lo, hi = max(self.window[0], self.start), min(self.window[1], self.stop)
        return (lo, hi) if lo <= hi else (self.start, self.stop)

    def signals(self) -> dict[str, Callable[[np.ndarray], np.ndarray]]:
        """Vectorised functions of t: the reference, its exact derivatives, and F_ext."""
        A, w = self.amplitude, self.omega
        F_amp, f_F = (self.F_amp, self.f_F) if self.perturbation else (0.0, self.f_F)
        return {
            "y_ref": lambda t: A * np.sin(w * t),
            "y_ref_d": lambda t: A * w * np.cos(w * t),
            "y_ref_dd": lambda t: -A * w * w * np.sin(w * t),
            "y_ref_ddd": lambda t: -A * w ** 3 * np.cos(w * t),
            "F_ext": (lambda t: F_amp * np.tanh(5 * np.sin(2 * np.pi * f_F * t))) if F_amp
                     else (lambda t: np.zeros_like(t)),
        }


@dataclass(frozen=True)
class ControllerSpec:
    key: str
    label: str                       # as in the paper's tables
    model: str                       # FMU name
    parameters: Mapping[str, float] = field(default_factory=dict)
    diagnostics: tuple[str, ...] = ()


#: recorded when the FMU has them (sigma_hat, a_used: the variants 1-3 of the L1 FMU)
L1_DIAGNOSTICS = ("s", "s_hat", "s_tilde", "d", "eta", "Omega_hat", "theta_norm", "sigma_hat", "a_used")
CONTROLLERS = {
    "l1": ControllerSpec("l1", "L1 fuzzy adaptive controller", fmu_files.L1, {}, L1_DIAGNOSTICS),
    "pid": ControllerSpec("pid", "PID Controller", fmu_files.PID, {"Kp": 250.0, "Ki": 40.0, "Kd": 15.0}, ("I",)),
    "pi": ControllerSpec("pi", "PI Controller", fmu_files.PID, {"Kp": 250.0, "Ki": 50.0, "Kd": 0.0}, ("I",)),
}


def controller_spec(key: str) -> ControllerSpec:
    try:
        return CONTROLLERS[key]
    except KeyError:
        raise CosimError(f"unknown controller {key!r}; choose from {', '.join(CONTROLLERS)}") from None


def default_connections(controller_inputs) -> list[tuple[str, str]]:
    """plant y, v, a, p_P, p_N -> controller; controller u -> plant u; F_ext -> plant;
    the reference signals -> controller. Only inputs the controller has are wired."""
    inputs = set(controller_inputs)
    conns = [(f"{PLANT}.{n}", f"{CONTROLLER}.{n}") for n in PLANT_OUTPUTS if n in inputs]
    conns.append((f"{CONTROLLER}.u", f"{PLANT}.u"))
    conns.append(("F_ext", f"{PLANT}.F_ext"))
    conns += [(n, f"{CONTROLLER}.{n}") for n in REFERENCE_SIGNALS if n in inputs]
    return conns


def closed_loop(spec: ControllerSpec, scenario: Scenario, plant_fmu, controller_fmu,
                overrides: Mapping[str, object] | None = None, record=()) -> CoSimulation:
    """The co-simulation of one experiment. overrides: "plant.x" / "controller.x" -> value,
    applied over the controller's own parameters."""
    ctrl = FMUDescription(CONTROLLER, controller_fmu)
    parameters = {f"{CONTROLLER}.{k}": v for k, v in spec.parameters.items()}
    parameters.update(overrides or {})
    rec = [f"{PLANT}.{n}" for n in PLANT_OUTPUTS] + [f"{CONTROLLER}.u"]
    rec += [f"{CONTROLLER}.{n}" for n in spec.diagnostics if n in ctrl.variables]
    rec += [r for r in record if r not in rec]
    return CoSimulation({PLANT: plant_fmu, CONTROLLER: controller_fmu}, default_connections(ctrl.inputs),
                        scenario.signals(), parameters, rec, step=scenario.step, stop=scenario.stop,
                        start=scenario.start)


#: columns of result.csv, before the controller diagnostics
RESULT_COLUMNS = ("time", "y_ref", "y", "e", "u", "F_ext", "p_P", "p_N", "v", "a",
                  "y_ref_d", "y_ref_dd", "y_ref_ddd")


def tidy(raw: np.ndarray, spec: ControllerSpec, extra=()) -> np.ndarray:
    """The master's result with short names: RESULT_COLUMNS, the diagnostics, then `extra`
    ("role.name" recorded on request, under their full names); e = y_ref - y."""
    cols = {"time": raw["time"], "y_ref": raw["y_ref"], "y": raw[f"{PLANT}.y"],
            "e": raw["y_ref"] - raw[f"{PLANT}.y"], "u": raw[f"{CONTROLLER}.u"], "F_ext": raw["F_ext"]}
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
    out = np.empty(raw.shape[0], dtype=[(n, np.float64) for n in cols])
    for n, v in cols.items():
        out[n] = v
    return out


@dataclass
class RunResult:
    spec: ControllerSpec
    scenario: Scenario
    data: np.ndarray                 # tidy(), one row per communication point
    metrics: dict[str, float]
    info: RunInfo
    window: tuple[float, float]

    def summary(self) -> dict:
        """metrics.json: the metrics, wall_time_s and steps (plus what was run)."""
        return {**self.metrics, "wall_time_s": self.info.wall_time_s, "steps": self.info.steps,
                "steps_per_s": self.info.steps_per_s, "window_s": list(self.window),
                "controller": self.spec.key, "trajectory": self.scenario.trajectory,
                "perturbation": self.scenario.perturbation}


def run_closed_loop(controller: str = "l1", scenario: Scenario | None = None, *,
                    overrides: Mapping[str, object] | None = None, record=(), fmu_dir=None,
                    build: bool = True, fmu_paths: Mapping[str, object] | None = None,
                    progress=None, log=None) -> RunResult:
    """One closed-loop experiment. The FMUs come from fmu_paths ({model name: path}) if given,
    else from the FMU folder (built there on first use unless build=False)."""
    spec = controller_spec(controller)
    scenario = scenario or Scenario()
    paths = dict(fmu_paths) if fmu_paths else fmu_files.ensure_fmus(
        [fmu_files.PLANT, spec.model], fmu_dir, build=build, log=log)
    sim = closed_loop(spec, scenario, paths[fmu_files.PLANT], paths[spec.model], overrides, record)
    raw = sim.run(progress=progress)
    data = tidy(raw, spec, record)
    window = scenario.metric_window()
    metrics = compute_metrics(data["time"], data["e"], data["u"], data["p_P"], data["p_N"], window)
    return RunResult(spec, scenario, data, metrics, sim.info, window)

