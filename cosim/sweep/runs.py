"""The runs of a sweep: RunSpec (one closed loop: a controller preset, a Scenario, controller and
plant parameters, measurement noise), `simulate(spec)`, which checks it against the FMUs and
runs it through the master into the metrics of docs/model.md section 4, and `run_grid(specs)`,
which runs many on a local process pool or a Dask cluster (l1_pneumatic_cosim.sweep.parallel), one row each.

Each worker process keeps its loaded FMU instances and resets them with fmi2Reset between runs
(bit-identical to fresh instances). Measurement noise (`noise`) is the plant FMU's (noise_std,
noise_seed = seed); the error e is then taken on the true position (plant.y_true), so noise
perturbs the controller only.

    metrics = simulate(RunSpec("l1", Scenario(trajectory="0.4pi"), params=(("Omega_rate", 2.0),)))
    rows = run_grid(specs, workers=2)                     # or dask="tcp://scheduler:8786"
"""
from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Callable, Iterable, Sequence

from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.fmu import store as fmu_store
from l1_pneumatic_cosim.loop import CONTROLLERS, PLANT, Scenario, closed_loop, controller_spec
from l1_pneumatic_cosim.loop.closed_loop import sensing_parameters
from l1_pneumatic_cosim.loop.metrics import HEALTH_COLUMNS, health, health_columns, loop_metrics
from l1_pneumatic_cosim.loop.metrics import KEYS as METRIC_KEYS
from l1_pneumatic_cosim.master import FMUDescription
from l1_pneumatic_cosim.sweep import parallel


class SweepError(CosimError, ValueError):
    """A sweep that cannot run as asked (a bad parameter name, value or range); one line."""


@dataclass(frozen=True)
class RunSpec:
    """One closed-loop run: a controller preset of l1_pneumatic_cosim.loop.CONTROLLERS on a Scenario."""
    controller: str = "l1"
    scenario: Scenario = field(default_factory=Scenario)
    params: tuple = ()                # controller parameters, ((name, value), ...)
    plant: tuple = ()                 # plant parameters, ((name, value), ...)
    noise: float = 0.0                # std of the plant's measurement noise on y (plant.noise_std), m
    seed: int = 0                     # its seed (plant.noise_seed)
    fmu_dir: str | None = None        # None: the FMU folder (l1_pneumatic_cosim.fmu.store)
    tag: str = ""                     # free label carried into the result row
    fmi_version: int = 2              # the FMUs' FMI version (3: F_ext held, no input derivatives)
    plant_interface: str = "cs"       # "me": the plant as Model Exchange, integrated by the master
    me_tolerance: float = 1e-10       # the relative tolerance of the master's ME integrator for "me"

    def with_params(self, **values) -> "RunSpec":
        merged = dict(self.params)
        merged.update(values)
        return replace(self, params=tuple(sorted(merged.items())))

    def plant_parameters(self) -> dict:
        """The plant's parameters of this run (name -> value), the noise included."""
        out = dict(self.plant)
        if self.noise > 0.0:
            out.update(noise_std=self.noise, noise_seed=int(self.seed))
        return out

    def models(self) -> tuple[str, ...]:
        """The FMUs of this run: the plant and the controller preset's."""
        return (fmu_store.PLANT, controller_spec(self.controller).model)

    def fmu_path(self, model: str) -> Path:
        """This process's copy of an FMU of fmu_dir (see l1_pneumatic_cosim.sweep.parallel.local_fmu)."""
        return parallel.local_fmu(fmu_store.fmu_path(model, self.fmu_dir, self.fmi_version))

    def resolved_parameters(self) -> dict:
        """Every parameter this run sets on the FMUs, as "role.name" -> value: the controller
        preset's, then the run's controller parameters, then the plant's (noise included)."""
        preset = CONTROLLERS.get(self.controller)     # the study's special loops have no preset
        out = {f"controller.{k}": v for k, v in (preset.parameters if preset else {}).items()}
        out.update({f"controller.{k}": v for k, v in self.params})
        out.update({f"{PLANT}.{k}": v for k, v in self.plant_parameters().items()})
        return out

    def run_id(self) -> str:
        """What identifies this run whatever its place in a sweep: a digest of its full
        parameter set (controller, scenario, every resolved parameter, noise, FMI version and
        interfaces; not the FMU folder). Numbers count by value (17 and 17.0 are one run)."""
        def norm(v):
            return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v
        ident = {"controller": self.controller, "scenario": repr(self.scenario),
                 "parameters": sorted((k, repr(norm(v))) for k, v in self.resolved_parameters().items()),
                 "fmi_version": self.fmi_version, "plant_interface": self.plant_interface,
                 "me_tolerance": self.me_tolerance if self.plant_interface == "me" else None}
        return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:16]

    def row(self) -> dict:
        """The columns that describe this run in a result table: what it ran (the resolved
        parameters, the time grid, the events of --at, the FMI version and interfaces) and
        its run_id."""
        sc = self.scenario
        row = {"run_id": self.run_id(), "controller": self.controller, "trajectory": sc.trajectory,
               "w_over_pi": round(sc.omega / math.pi, 6),
               "F_amp": sc.force_amplitude, "noise": self.noise, "tag": self.tag,
               "params": ";".join(f"{k}={format_value(v)}" for k, v in self.params),
               "plant": ";".join(f"{k}={format_value(v)}" for k, v in self.plant),
               "parameters": ";".join(f"{k}={format_value(v)}" for k, v in self.resolved_parameters().items()),
               "stop": sc.stop, "step": sc.step, "input_derivatives": sc.input_derivatives,
               "events": ";".join(f"{format_value(t)}:{ref}={format_value(v)}" for t, ref, v in sc.events),
               "fmi_version": self.fmi_version, "plant_interface": self.plant_interface, "sensing": sc.sensing}
        for k, v in self.params:
            row[k] = v
            row[f"controller.{k}"] = v
        for k, v in self.plant:
            row[f"plant.{k}"] = v
        return row


def format_value(value) -> str:
    return f"{value:g}" if isinstance(value, (int, float)) and not isinstance(value, bool) else str(value)


# --- one run ---------------------------------------------------------------------------------

def _simulate_master(spec: RunSpec, record: bool) -> dict:
    """The run through l1_pneumatic_cosim.master, on this process's kept instance set for these FMUs."""
    cspec = controller_spec(spec.controller)
    scenario = spec.scenario
    plant_fmu, ctrl_fmu = spec.fmu_path(fmu_store.PLANT), spec.fmu_path(cspec.model)
    plant_params = spec.plant_parameters()
    sensing = sensing_parameters(scenario.sensing)
    extra = ("plant.y_true",) if plant_params.get("noise_std") or scenario.sensing != "exact" else ()
    me = spec.me_tolerance if spec.plant_interface == "me" else None
    key = ("closed_loop", cspec.model, cspec.diagnostics, extra, me, scenario.sensing,
           parallel.file_key(plant_fmu), parallel.file_key(ctrl_fmu))
    known = {PLANT: description(PLANT, str(plant_fmu)), "controller": description("controller", str(ctrl_fmu))}
    sim = parallel.instance_set(key, lambda: closed_loop(cspec, scenario, plant_fmu, ctrl_fmu, record=extra,
                                                         plant_me_tolerance=me, descriptions=known))
    parameters = {**sensing, **spec.resolved_parameters()}
    try:
        raw = sim.rerun(parameters, scenario.signals(), start=scenario.start, stop=scenario.stop,
                        step=scenario.step, input_derivatives=scenario.input_derivative_signals(),
                        events=scenario.events)
    except BaseException:
        parallel.discard(key)        # an FMU that failed is reloaded for the next run
        raise
    y = raw["plant.y_true"] if extra else raw["plant.y"]
    sig = {"t": raw["time"], "y_ref": raw["y_ref"], "y": y, "u": raw["controller.u"], "F_ext": raw["F_ext"],
           "p_P": raw["plant.p_P"], "p_N": raw["plant.p_N"]}
    out = loop_metrics(sig, scenario.metric_window())
    u_max = float(parameters.get("controller.u_max", description("controller", str(ctrl_fmu)).defaults()["u_max"]))
    out.update(health_columns(health(sig["t"], sig["y_ref"] - y, sig["u"], u_max, scenario.metric_window(),
                                     e_limit=scenario.amplitude)))
    out["wall_s"] = sim.info.wall_time_s
    if record:
        out["signals"] = {**sig, "e": sig["y_ref"] - y}
    return out


def failed_health() -> dict:
    """The health columns of a run that an FMU stopped."""
    return {**{k: math.nan for k in HEALTH_COLUMNS}, "healthy": False, "health_issue": "failed", "diverged": True}


_DESCRIPTIONS: dict = {}


def description(role: str, path: str) -> FMUDescription:
    """The model description of an FMU file, read once per process."""
    key = (role, path)
    if key not in _DESCRIPTIONS:
        _DESCRIPTIONS[key] = FMUDescription(role, path)
    return _DESCRIPTIONS[key]


def check_values(role: str, model: str, path: Path, values: dict) -> dict[str, str]:
    """SweepError unless the FMU has every parameter of `values` and accepts its value;
    returns name -> FMI type."""
    desc = description(role, str(path))
    for name, value in values.items():
        try:
            desc.convert(name, value)
        except CosimError as e:
            raise SweepError(str(e).replace(f"{role} has no parameter", f"{role} ({model}) has no variable")) from None
    return {name: desc.variables[name].type for name in values}


def check_spec(spec: RunSpec) -> None:
    """SweepError for a run that cannot be made: an unknown controller or parameter (checked
    against the FMUs' model descriptions), a value of the wrong type, an event (--at) on a
    parameter that is unknown or not tunable."""
    try:
        cspec = controller_spec(spec.controller)
    except CosimError as e:
        raise SweepError(str(e)) from None
    check_values("plant", fmu_store.PLANT, spec.fmu_path(fmu_store.PLANT), spec.plant_parameters())
    check_values("controller", cspec.model, spec.fmu_path(cspec.model), dict(spec.params))
    models = {PLANT: fmu_store.PLANT, "controller": cspec.model}
    for t, ref, value in spec.scenario.events:
        role, _, name = ref.partition(".")
        if role not in models:
            raise SweepError(f"--at {t:g}:{ref}: unknown FMU {role!r}; choose from {', '.join(models)}")
        check_values(role, models[role], spec.fmu_path(models[role]), {name: value})
        try:
            description(role, str(spec.fmu_path(models[role]))).check_tunable(name)
        except CosimError as e:
            raise SweepError(f"--at {t:g}:{ref}: {e}") from None


def simulate(spec: RunSpec, record: bool = False) -> dict:
    """Runs one closed loop; returns the metrics of docs/model.md section 4 (keys of
    l1_pneumatic_cosim.loop.metrics, finite, the health columns of l1_pneumatic_cosim.loop.metrics.health_columns (the
    health of `cosim run`), wall_s: the stepping loop) and, if record, the signals t, e, u,
    y, y_ref, F_ext, p_P, p_N. A parameter the FMU does not have is a SweepError."""
    check_spec(spec)
    return _simulate_master(spec, record)


def result_row(spec, simulate: Callable = simulate) -> dict:
    """The spec's description and its metrics; a run that an FMU stopped has NaN metrics and
    its error message (a result, not a crash), a SweepError is raised (a mistake, not a result)."""
    row = spec.row()
    try:
        row.update(simulate(spec))
    except SweepError:
        raise
    except Exception as exc:
        row.update({k: math.nan for k in METRIC_KEYS})
        row.update(failed_health())
        row.update({"finite": False, "error": " ".join(f"{type(exc).__name__}: {exc}".split())})
    return row


def fmu_files_of(specs: Sequence[RunSpec]) -> list[Path]:
    """The FMU files the runs need (the plant and each controller preset's FMU)."""
    paths = set()
    for s in specs:
        for model in s.models():
            paths.add(fmu_store.fmu_path(model, s.fmu_dir, s.fmi_version))
    return sorted(paths)


def run_grid(specs: Iterable[RunSpec], workers: int | None = 2, *, dask=None, progress: bool = False,
             chunksize: int | None = None, simulate: Callable = simulate, check: Callable = check_spec,
             on_result: Callable[[int, dict], None] | None = None,
             dask_timeout: float = parallel.DASK_TIMEOUT) -> list[dict]:
    """One row per spec (its description and metrics; a run an FMU stopped has the error and
    NaN metrics), in order. workers: local processes (None: the cores; 1: in this process);
    dask: a scheduler address or a distributed.Client (the FMU files are uploaded to the
    workers). Every spec is checked first (SweepError). `simulate` and `check` replace the
    master run and its check (module-level functions: they are sent to the workers);
    on_result(i, row) sees each row as it arrives; dask_timeout: see parallel.map_runs."""
    specs = [replace(s, fmu_dir=os.path.abspath(fmu_store.default_fmu_dir(s.fmu_dir))) for s in specs]
    for path in fmu_files_of(specs):
        if not path.is_file():
            raise SweepError(f"FMU not found: {path} (build it with `python -m l1_pneumatic_cosim build --fmu-dir {path.parent}`)")
    seen = set()
    for s in specs:               # distinct parameter sets only: the model descriptions are cached
        k = (s.controller, s.params, s.plant, s.noise, s.fmu_dir, s.scenario.events)
        if k not in seen:
            seen.add(k)
            check(s)
    return parallel.map_runs(partial(result_row, simulate=simulate), specs, workers=workers, dask=dask,
                             fmu_files=fmu_files_of(specs) if dask else (), progress=progress, desc="sweep",
                             chunksize=chunksize, on_result=on_result, dask_timeout=dask_timeout)
