"""The runs of a sweep: RunSpec (one closed loop: controller, trajectory, perturbation, controller
and plant parameters, time grid), `simulate(spec)`, which checks it against the FMUs and runs it
(through cosim.master, or the small loop of cosim.study_loops for the two special experiments)
into the metrics of MODEL.md section 4, and `run_grid(specs)`, which runs many on a local
process pool or a Dask cluster (cosim.parallel), one metrics row each; with the constants the
sweeps share (trajectories, the paper's gains, the default Gammas and Ks) and SweepError.
"""
from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from . import fmus as fmu_files
from . import parallel
from .fmu_instance import CosimError, FMUDescription
from .metrics import KEYS as METRIC_KEYS
from .metrics import compute_metrics

DEFAULT_FMU_DIR = Path("build") / "fmus"
W_SLOW, W_FAST = 0.2 * math.pi, 0.4 * math.pi
#: the paper's PI tuning (MODEL.md section 3)
PI_GAINS = {"Kp": 250.0, "Ki": 50.0, "Kd": 0.0}
#: the fast-adaptation-limit yardstick of MODEL.md section 2 (smooth up to K ~ 35 at 1 ms)
SPI_K = 30.0
GAMMAS = tuple(float(g) for g in np.logspace(2, 7, 11))        # 1e2 ... 1e7, half decades
KS = (5.0, 10.0, 20.0, 30.0, 40.0, 50.0, 65.0)
FMU_CONTROLLERS = ("l1", "pid", "pi")      # through cosim.master (cosim.scenarios.CONTROLLERS)


class SweepError(ValueError):
    """A sweep that cannot run as asked (a bad parameter name, value or range); one line."""


@dataclass(frozen=True)
class RunSpec:
    """One closed-loop run. controller: "l1", "pid", "pi" (FMUs) or "spi" (the yardstick)."""
    controller: str = "l1"
    w: float = W_SLOW                 # rad/s: 0.2 pi or 0.4 pi (the scenarios' trajectories)
    F_amp: float = 200.0              # N; 0 = unperturbed
    A: float = 0.05                   # m
    f_F: float = 0.15                 # Hz
    stop: float = 15.0                # s
    h: float = 1e-3                   # communication step, s
    window: tuple = (5.0, 15.0)       # metrics window, s (inclusive)
    params: tuple = ()                # controller parameters, ((name, value), ...)
    plant: tuple = ()                 # plant parameters, ((name, value), ...)
    noise: float = 0.0                # std of the plant's measurement noise on y (plant.noise_std), m
    seed: int = 0                     # its seed (plant.noise_seed)
    f_substeps: int = 1               # >1: the plant steps h/f_substeps at a time with F_ext(t) refreshed
                                      # at each (a finer hold of the force only; not MODEL.md section 4)
    fmu_dir: str = str(DEFAULT_FMU_DIR)
    tag: str = ""                     # free label carried into the result row

    def with_params(self, **values) -> "RunSpec":
        merged = dict(self.params)
        merged.update(values)
        return RunSpec(**{**asdict(self), "params": tuple(sorted(merged.items()))})

    @property
    def trajectory(self) -> str:
        from .scenarios import TRAJECTORIES
        for name, w_over_pi in TRAJECTORIES.items():
            if math.isclose(self.w, w_over_pi * math.pi, rel_tol=1e-12):
                return name
        raise SweepError(f"w = {self.w:g} rad/s is not a trajectory of cosim.scenarios "
                         f"({', '.join(TRAJECTORIES)} rad/s)")

    def scenario(self):
        from .scenarios import Scenario
        return Scenario(trajectory=self.trajectory, perturbation=self.F_amp != 0.0, amplitude=self.A,
                        F_amp=self.F_amp, f_F=self.f_F, stop=self.stop, step=self.h, window=tuple(self.window))

    def plant_parameters(self) -> dict:
        """The plant's parameters of this run (name -> value), the noise included."""
        out = dict(self.plant)
        if self.noise > 0.0:
            out.update(noise_std=self.noise, noise_seed=int(self.seed))
        return out

    def fmu_path(self, model: str) -> Path:
        """This process's copy of an FMU of fmu_dir (see cosim.parallel.local_fmu)."""
        return parallel.local_fmu(Path(self.fmu_dir) / f"{model}.fmu")


# --- one run ---------------------------------------------------------------------------------

def _metrics(t, y_ref, y, u, p_P, p_N, window) -> dict:
    e = y_ref - y
    out = compute_metrics(t, e, u, p_P, p_N, window)
    out["finite"] = bool(np.all(np.isfinite([out["mean_abs_e"], out["max_e"], out["min_e"]])))
    return out


def _simulate_master(spec: RunSpec, record: bool) -> dict:
    """The run through cosim.master, on this process's kept instance set for these FMUs."""
    from .scenarios import PLANT, closed_loop, controller_spec
    cspec = controller_spec(spec.controller)
    scenario = spec.scenario()
    plant_fmu, ctrl_fmu = spec.fmu_path(fmu_files.PLANT), spec.fmu_path(cspec.model)
    plant_params = spec.plant_parameters()
    extra = ("plant.y_true",) if plant_params.get("noise_std") else ()
    key = ("closed_loop", cspec.model, cspec.diagnostics, extra,
           parallel.file_key(plant_fmu), parallel.file_key(ctrl_fmu))
    sim = parallel.instance_set(key, lambda: closed_loop(cspec, scenario, plant_fmu, ctrl_fmu, record=extra))
    parameters = {f"controller.{k}": v for k, v in cspec.parameters.items()}
    parameters.update({f"controller.{k}": v for k, v in spec.params})
    parameters.update({f"{PLANT}.{k}": v for k, v in plant_params.items()})
    try:
        raw = sim.rerun(parameters, scenario.signals(), start=scenario.start, stop=scenario.stop,
                        step=scenario.step)
    except BaseException:
        parallel.discard(key)        # an FMU that failed is reloaded for the next run
        raise
    y = raw["plant.y_true"] if extra else raw["plant.y"]
    sig = {"t": raw["time"], "y_ref": raw["y_ref"], "y": y, "u": raw["controller.u"], "F_ext": raw["F_ext"],
           "p_P": raw["plant.p_P"], "p_N": raw["plant.p_N"]}
    out = _metrics(sig["t"], sig["y_ref"], y, sig["u"], sig["p_P"], sig["p_N"], scenario.metric_window())
    out["wall_s"] = sim.info.wall_time_s
    if record:
        out["signals"] = {**sig, "e": sig["y_ref"] - y}
    return out


def _simulate_special(spec: RunSpec, record: bool) -> dict:
    from .scenarios import controller_spec
    from .study_loops import simulate_special
    scenario = spec.scenario()
    params = dict(spec.params)
    kw = {}
    if spec.controller == "spi":
        kw["spi_params"] = {"K": SPI_K, **params}
    else:
        cspec = controller_spec(spec.controller)
        kw.update(controller_fmu=spec.fmu_path(cspec.model), controller_params={**cspec.parameters, **params})
    sig = simulate_special(scenario, spec.fmu_path(fmu_files.PLANT), spec.plant_parameters(),
                           f_substeps=spec.f_substeps, **kw)
    out = _metrics(sig["t"], sig["y_ref"], sig["y"], sig["u"], sig["p_P"], sig["p_N"], scenario.metric_window())
    out["wall_s"] = sig.pop("wall_s")
    if record:
        out["signals"] = {**sig, "e": sig["y_ref"] - sig["y"]}
    return out


def check_spec(spec: RunSpec) -> None:
    """SweepError for a run that cannot be made: unknown controller, trajectory or parameter
    (checked against the FMUs' model descriptions), a value of the wrong type."""
    from .scenarios import controller_spec
    if spec.controller not in (*FMU_CONTROLLERS, "spi"):
        raise SweepError(f"unknown controller {spec.controller!r}; choose from {', '.join((*FMU_CONTROLLERS, 'spi'))}")
    spec.trajectory  # noqa: B018 - raises for an unknown one
    checks = [("plant", fmu_files.PLANT, spec.plant_parameters())]
    if spec.controller != "spi":
        checks.append(("controller", controller_spec(spec.controller).model, dict(spec.params)))
    for role, model, values in checks:
        desc = _description(role, str(spec.fmu_path(model)))
        for name, value in values.items():
            try:
                desc.convert(name, value)
            except CosimError as e:
                raise SweepError(str(e).replace(f"{role} has no parameter", f"{role} ({model}) has no variable")) from None


_DESCRIPTIONS: dict = {}


def _description(role: str, path: str) -> FMUDescription:
    key = (role, path)
    if key not in _DESCRIPTIONS:
        _DESCRIPTIONS[key] = FMUDescription(role, path)
    return _DESCRIPTIONS[key]


def simulate(spec: RunSpec, record: bool = False) -> dict:
    """Runs one closed loop; returns the metrics of MODEL.md section 4 (keys of cosim.metrics,
    finite, wall_s: the stepping loop) and, if record, the signals t, e, u, y, y_ref, F_ext,
    p_P, p_N. A parameter the FMU does not have is a SweepError (a ValueError)."""
    check_spec(spec)
    if spec.controller == "spi" or spec.f_substeps > 1:
        return _simulate_special(spec, record)
    return _simulate_master(spec, record)


def _fmt(value) -> str:
    return f"{value:g}" if isinstance(value, (int, float)) and not isinstance(value, bool) else str(value)


def _row(spec: RunSpec) -> dict:
    row = {"controller": spec.controller, "w_over_pi": round(spec.w / math.pi, 6), "F_amp": spec.F_amp,
           "noise": spec.noise, "tag": spec.tag,
           "params": ";".join(f"{k}={_fmt(v)}" for k, v in spec.params),
           "plant": ";".join(f"{k}={_fmt(v)}" for k, v in spec.plant)}
    for k, v in spec.params:
        row[k] = v
    for k, v in spec.params:
        row[f"controller.{k}"] = v
    for k, v in spec.plant:
        row[f"plant.{k}"] = v
    try:
        row.update(simulate(spec))
    except SweepError:
        raise                         # a mistake in the sweep, not a result
    except Exception as exc:  # an FMU that fails (e.g. a diverging loop) is a result, not a crash
        row.update({k: math.nan for k in METRIC_KEYS})
        row.update({"finite": False, "error": " ".join(f"{type(exc).__name__}: {exc}".split())})
    return row


def _fmus_of(specs: Sequence[RunSpec]) -> list[Path]:
    from .scenarios import controller_spec
    paths = set()
    for s in specs:
        paths.add(Path(s.fmu_dir) / f"{fmu_files.PLANT}.fmu")
        if s.controller != "spi":
            paths.add(Path(s.fmu_dir) / f"{controller_spec(s.controller).model}.fmu")
    return sorted(paths)


def run_grid(specs: Iterable[RunSpec], workers: int | None = 2, *, dask=None, progress: bool = False,
             chunksize: int | None = None) -> list[dict]:
    """One row per spec (its description and metrics; a run an FMU stopped has the error and
    NaN metrics), in order. workers: local processes (None: the cores; 1: in this process);
    dask: a scheduler address or a distributed.Client (the FMU files are uploaded to the
    workers). Every spec is checked first (SweepError)."""
    specs = [s if os.path.isabs(s.fmu_dir) else replace(s, fmu_dir=os.path.abspath(s.fmu_dir)) for s in specs]
    for path in _fmus_of(specs):
        if not path.is_file():
            raise SweepError(f"FMU not found: {path} (build it with `python -m cosim build --out {path.parent}`)")
    seen = set()
    for s in specs:               # distinct parameter sets only: the model descriptions are cached
        k = (s.controller, s.w, s.params, s.plant, s.noise, s.fmu_dir)
        if k not in seen:
            seen.add(k)
            check_spec(s)
    return parallel.map_runs(_row, specs, workers=workers, dask=dask, fmu_files=_fmus_of(specs) if dask else (),
                             progress=progress, desc="sweep", chunksize=chunksize)
