"""The closed loop, defined once: the scenario (reference, perturbation, time grid), the
wiring, the controller presets, the paper's numbers, the metrics and one run on the master."""
from l1_pneumatic_cosim.fmu.store import MODELS
from l1_pneumatic_cosim.fmu.store import PLANT as PLANT_MODEL
from l1_pneumatic_cosim.loop.closed_loop import RESULT_COLUMNS, RunResult, closed_loop, run_closed_loop, tidy
from l1_pneumatic_cosim.loop.controllers import (CONTROLLERS, L1_DIAGNOSTICS, L1_MODEL, PI_GAINS, PID_MODEL, ControllerSpec,
                                                 controller_spec)
from l1_pneumatic_cosim.loop.metrics import KEYS as METRIC_KEYS
from l1_pneumatic_cosim.loop.metrics import WINDOW, compute_metrics, health
from l1_pneumatic_cosim.loop.request import RunRequest, resolve_request
from l1_pneumatic_cosim.loop.scenario import EXTERNAL_SIGNALS, REFERENCE_SIGNALS, TRAJECTORIES, Scenario, trajectory_of
from l1_pneumatic_cosim.loop.wiring import CONTROLLER, PLANT, PLANT_OUTPUTS, ROLES, default_connections

__all__ = ["RESULT_COLUMNS", "RunResult", "closed_loop", "run_closed_loop", "tidy", "CONTROLLERS", "L1_DIAGNOSTICS",
           "L1_MODEL", "MODELS", "PI_GAINS", "PID_MODEL", "PLANT_MODEL", "ControllerSpec", "controller_spec",
           "METRIC_KEYS", "WINDOW", "compute_metrics", "health", "RunRequest", "resolve_request", "EXTERNAL_SIGNALS", "REFERENCE_SIGNALS", "TRAJECTORIES",
           "Scenario", "trajectory_of", "CONTROLLER", "PLANT", "PLANT_OUTPUTS", "ROLES", "default_connections"]
