"""The runs of the tracking study: StudySpec, a sweep RunSpec that may also be one of the two
experiments the master does not run (l1_pneumatic_cosim.study.loops): the Python fast-adaptation-limit
yardstick (controller "spi", controller.SPIController) and F_ext refreshed inside the plant's
step (f_substeps > 1: a finer hold of the force, to locate the error floor). `simulate` and
`check` are the study's versions of l1_pneumatic_cosim.sweep.runs's; `run_specs` runs many on the sweep's pool.
"""
from __future__ import annotations

from dataclasses import dataclass

from l1_pneumatic_cosim.fmu import store as fmu_store
from l1_pneumatic_cosim.loop import controller_spec
from l1_pneumatic_cosim.loop.closed_loop import parameters_by_role, sensing_parameters
from l1_pneumatic_cosim.loop.metrics import loop_metrics
from l1_pneumatic_cosim.study.loops import simulate_special
from l1_pneumatic_cosim.sweep import runs as sweep_runs
from l1_pneumatic_cosim.sweep.runs import RunSpec, SweepError

#: the fast-adaptation-limit yardstick's gain (smooth up to K ~ 35 at 1 ms on this plant)
SPI_K = 30.0
SPECIAL_CONTROLLERS = ("spi",)


@dataclass(frozen=True)
class StudySpec(RunSpec):
    f_substeps: int = 1               # >1: the plant steps h/f_substeps at a time with F_ext(t) refreshed

    @property
    def special(self) -> bool:
        return self.controller in SPECIAL_CONTROLLERS or self.f_substeps > 1

    def models(self) -> tuple[str, ...]:
        if self.controller in SPECIAL_CONTROLLERS:
            return (fmu_store.PLANT,)
        return super().models()

    def row(self) -> dict:
        return {**super().row(), "f_substeps": self.f_substeps}


def check(spec: RunSpec) -> None:
    """l1_pneumatic_cosim.sweep.runs.check_spec, with the yardstick "spi" (plant parameters only)."""
    if spec.controller in SPECIAL_CONTROLLERS:
        sweep_runs.check_values("plant", fmu_store.PLANT, spec.fmu_path(fmu_store.PLANT), spec.plant_parameters())
        return
    sweep_runs.check_spec(spec)


def simulate(spec: RunSpec, record: bool = False) -> dict:
    """l1_pneumatic_cosim.sweep.runs.simulate, or the study's own loop for the two special experiments."""
    if not getattr(spec, "special", False):
        return sweep_runs.simulate(spec, record)
    check(spec)
    scenario = spec.scenario
    params = dict(spec.params)
    # the study's own loop sets the FMUs directly: the sensing's parameters too (the plant's
    # sensors, the controller's mode), as the master sets them
    sensing = parameters_by_role(sensing_parameters(scenario.sensing))
    kw = {}
    if spec.controller == "spi":
        kw["spi_params"] = {"K": SPI_K, **params}
    else:
        cspec = controller_spec(spec.controller)
        kw.update(controller_fmu=spec.fmu_path(cspec.model),
                  controller_params={**sensing["controller"], **cspec.parameters, **params})
    sig = simulate_special(scenario, spec.fmu_path(fmu_store.PLANT), {**sensing["plant"], **spec.plant_parameters()},
                           f_substeps=spec.f_substeps, **kw)
    out = loop_metrics(sig, scenario.metric_window())
    out["wall_s"] = sig.pop("wall_s")
    if record:
        out["signals"] = {**sig, "e": sig["y_ref"] - sig["y"]}
    return out


def run_specs(specs, workers: int | None = 2, **kw) -> list[dict]:
    """l1_pneumatic_cosim.sweep.runs.run_grid with the study's simulate and check."""
    return sweep_runs.run_grid(specs, workers, simulate=simulate, check=check, **kw)


__all__ = ["SPI_K", "StudySpec", "SweepError", "check", "simulate", "run_specs"]
