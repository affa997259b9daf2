"""The one closed loop of the tracking study that the master does not run.

`run_loop` is the plant FMU in the loop with either

* a controller FMU (path + parameters), or
* a Python controller object with the interface of LoopController: `u`, its output at the
  current communication point (a state: no direct feedthrough), and `do_step(h, inputs)`, one
  communication step of length h with the inputs (a dict over LOOP_INPUTS) at its start.
  The adapters SPILoop (controller.SPIController, the fast-adaptation-limit yardstick) and
  StepLoop (a controller with `do_step(h, y_ref, ..., p_N)`: controller.L1FuzzyController with
  its study options) give the controllers of the study that shape,

with three options beyond docs/model.md section 4:

* f_substeps > 1: the plant steps h/f_substeps at a time with F_ext(t) refreshed before each
  sub-step while the controller still runs at h (a finer hold of the force, to locate the error
  floor: not docs/model.md section 4);
* noise (MeasurementNoise): seeded white noise added by the loop to the y, v and a the
  controller gets (the plant FMU's own noise, plant parameters noise_std / noise_seed, is on the
  measured y only);
* feedthrough (a Python controller only): its step runs before its u is read, so the plant gets
  the u of its own sample (the PID FMU's timing), not of the sample before.

Used by l1_pneumatic_cosim.study.runs for the yardstick "spi" and f_substeps > 1 (through `simulate_special`),
by l1_pneumatic_cosim.study.remedies for the remedies (the reference with options) and the v/a-noise runs, and
by l1_pneumatic_cosim.study.gain_ablation for variant 5's ablation. Every other closed
loop (the sweeps, `cosim run`, `cosim paper`) goes through l1_pneumatic_cosim.master. The protocol is docs/model.md
section 4's: at t_k set F_ext(t_k), read the plant, set the controller's inputs, read u_k, set
the plant's u, step both. The FMUs are loaded with l1_pneumatic_cosim.master.FMUInstance; the error is taken
on the true position (plant.y_true), as in l1_pneumatic_cosim.sweep.runs, so noise perturbs the controller only;
l1_pneumatic_cosim.loop.metrics.loop_metrics gives the metrics of a result.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Mapping, Protocol

import numpy as np

from l1_pneumatic_cosim.controller import SPIController
from l1_pneumatic_cosim.loop import PLANT_OUTPUTS, REFERENCE_SIGNALS, Scenario
from l1_pneumatic_cosim.master import FMUInstance

#: the inputs a Python controller gets at each communication point (controller.L1_INPUTS' order)
LOOP_INPUTS = (*REFERENCE_SIGNALS, *PLANT_OUTPUTS)


class LoopController(Protocol):
    u: float

    def do_step(self, h: float, inputs: Mapping[str, float]) -> None: ...


class SPILoop:
    """controller.SPIController in the loop: one `update` (one sample of its Ts) per step."""

    def __init__(self, spi):
        self.spi = spi

    @property
    def u(self) -> float:
        return self.spi.u

    def do_step(self, h, inputs) -> None:
        self.spi.update(inputs["y_ref"], inputs["y_ref_d"], inputs["y_ref_dd"], inputs["y"], inputs["v"],
                        inputs["a"])


class StepLoop:
    """A controller with `do_step(h, *inputs in LOOP_INPUTS order)` and `u` (L1FuzzyController)
    in the loop; `ctrl` is the wrapped object (for its diagnostics)."""

    def __init__(self, ctrl):
        self.ctrl = ctrl

    @property
    def u(self) -> float:
        return self.ctrl.u

    def do_step(self, h, inputs) -> None:
        self.ctrl.do_step(h, *(inputs[name] for name in LOOP_INPUTS))


@dataclass(frozen=True)
class MeasurementNoise:
    """White Gaussian noise on the measured y (m), v (m/s), a (m/s^2) the controller gets: one
    numpy default_rng(seed), standard_normal(n) drawn for y, then v, then a, for those with a
    standard deviation > 0 only."""
    y: float = 0.0
    v: float = 0.0
    a: float = 0.0
    seed: int = 0

    def draws(self, n: int) -> dict[str, np.ndarray]:
        rng = np.random.default_rng(self.seed)
        return {name: sd * rng.standard_normal(n) for name, sd in (("y", self.y), ("v", self.v), ("a", self.a))
                if sd > 0.0}


class _PythonSide:
    """A LoopController as the loop's controller: its u is its state; do_step after the plant's."""

    def __init__(self, controller: LoopController):
        self.controller = controller

    def output(self, values: Mapping[str, float]) -> float:
        return self.controller.u

    def step(self, t: float, h: float, values: Mapping[str, float]) -> None:
        self.controller.do_step(h, values)

    def close(self) -> None:
        pass


class _FeedthroughSide(_PythonSide):
    """A LoopController with direct feedthrough: its step runs on the inputs of t_k before its u is
    read, so the u applied over [t_k, t_k+1] comes from the sample at t_k (the PID FMU's timing; the L1
    FMU's u is its filter state, computed one step before)."""

    def __init__(self, controller: LoopController, h: float):
        super().__init__(controller)
        self.h = h

    def output(self, values: Mapping[str, float]) -> float:
        self.controller.do_step(self.h, values)
        return self.controller.u

    def step(self, t: float, h: float, values: Mapping[str, float]) -> None:
        pass


def _set_up(role: str, fmu, scenario: Scenario, params: Mapping | None) -> FMUInstance:
    """The FMU loaded and set up for the scenario's run with these parameters (closed if that fails)."""
    instance = FMUInstance(role, fmu)
    try:
        instance.setup(scenario.start, scenario.stop, params or {})
    except BaseException:
        instance.close()
        raise
    return instance


class _FMUSide:
    """A controller FMU as the loop's controller: its inputs set and u read at t_k, then stepped."""

    def __init__(self, fmu, scenario: Scenario, params: Mapping | None):
        self.instance = _set_up("controller", fmu, scenario, params)
        self.inputs = list(self.instance.inputs)
        self.in_vr = [self.instance.variables[name].vr for name in self.inputs]
        self.u_vr = [self.instance.variables["u"].vr]

    def output(self, values: Mapping[str, float]) -> float:
        self.instance.slave.setReal(self.in_vr, [values[name] for name in self.inputs])
        (u,) = self.instance.slave.getReal(self.u_vr)
        return u

    def step(self, t: float, h: float, values: Mapping[str, float]) -> None:
        self.instance.slave.doStep(t, h)

    def close(self) -> None:
        self.instance.close()


def _plant_events(scenario: Scenario) -> dict[int, list[tuple[str, object]]]:
    """The scenario's events by communication point, as plant parameter names (run_loop has no
    other FMU to change)."""
    events: dict[int, list] = {}
    for k, changes in scenario.event_points().items():      # before the step from t_k
        for ref, value in changes:
            role, _, name = ref.partition(".")
            if role != "plant":
                raise ValueError(f"run_loop changes plant parameters only, not {ref}")
            events.setdefault(k, []).append((name, value))
    return events


def _signal_arrays(scenario: Scenario, t: np.ndarray, f_substeps: int):
    """The reference and force on the grid, and dF_ext/dt on it (as the master passes it), unless
    the force is refreshed in sub-steps (then None)."""
    signals = scenario.signals()
    sig = {name: np.broadcast_to(np.asarray(f(t), dtype=float), t.shape) for name, f in signals.items()}
    dforce = scenario.input_derivative_signals().get("F_ext") if f_substeps <= 1 else None
    dF = np.broadcast_to(np.asarray(dforce(t), dtype=float), t.shape) if dforce is not None else None
    return sig, signals["F_ext"], dF


class _PlantSide:
    """The plant FMU in the loop: F_ext set and its outputs read at t_k, then u set, the events
    applied and the step taken in `sub` sub-steps with F_ext refreshed before each."""

    def __init__(self, fmu, scenario: Scenario, params: Mapping | None, sub: int, force):
        self.instance = _set_up("plant", fmu, scenario, params)
        self.vr = {name: self.instance.variables[name].vr for name in (*PLANT_OUTPUTS, "y_true", "F_ext", "u")}
        self.meas = [self.vr[m] for m in PLANT_OUTPUTS] + [self.vr["y_true"]]
        self.sub, self.force = sub, force

    def read(self, F_ext: float, dF_ext: float | None) -> list[float]:
        """(y, v, a, p_P, p_N, y_true) at t_k with F_ext(t_k) (and its rate, if given) set."""
        slave = self.instance.slave
        slave.setReal([self.vr["F_ext"]], [F_ext])
        if dF_ext is not None and self.instance.can_interpolate_inputs:
            slave.setRealInputDerivatives([self.vr["F_ext"]], [1], [dF_ext])
        return slave.getReal(self.meas)

    def step(self, t: float, h: float, u: float, changes) -> None:
        slave = self.instance.slave
        slave.setReal([self.vr["u"]], [u])
        for name, value in changes:
            self.instance.set_parameter(name, value, t=t)
        dt = h / self.sub
        for j in range(self.sub):
            tj = t + j * dt
            if j:
                slave.setReal([self.vr["F_ext"]], [float(self.force(np.array([tj]))[0])])
            slave.doStep(tj, dt)

    def close(self) -> None:
        self.instance.close()


def run_loop(scenario: Scenario, plant_fmu, plant_params: Mapping | None = None, *,
             controller: LoopController | None = None, controller_fmu=None,
             controller_params: Mapping | None = None, f_substeps: int = 1,
             noise: MeasurementNoise | None = None, feedthrough: bool = False) -> dict:
    """One run on the scenario's grid; returns the arrays t, y_ref, y (true), u, F_ext, p_P, p_N
    and wall_s (the loop). Exactly one of `controller` (a LoopController) and `controller_fmu`
    (with `controller_params`) is given; feedthrough: the Python controller's u comes from the
    inputs of the step it is applied over (_FeedthroughSide)."""
    if (controller is None) == (controller_fmu is None):
        raise ValueError("give exactly one of controller (a Python object) and controller_fmu")
    if feedthrough and controller is None:
        raise ValueError("feedthrough is for a Python controller: a controller FMU has its own timing")
    t, h = scenario.times(), scenario.step
    n = t.size - 1
    sig, force, dF = _signal_arrays(scenario, t, f_substeps)
    events = _plant_events(scenario)
    extra = noise.draws(n + 1) if noise is not None else {}
    y, u, pP, pN = (np.empty(n + 1) for _ in range(4))
    plant = _PlantSide(plant_fmu, scenario, plant_params, max(1, int(f_substeps)), force)
    ctrl = None
    try:
        if controller is None:
            ctrl = _FMUSide(controller_fmu, scenario, controller_params)
        else:
            ctrl = _FeedthroughSide(controller, h) if feedthrough else _PythonSide(controller)
        wall = time.perf_counter()
        for k in range(n + 1):
            yk, vk, ak, pPk, pNk, ytk = plant.read(float(sig["F_ext"][k]), None if dF is None else float(dF[k]))
            y[k], pP[k], pN[k] = ytk, pPk, pNk
            values = {"y": yk, "v": vk, "a": ak, "p_P": pPk, "p_N": pNk,
                      **{r: float(sig[r][k]) for r in REFERENCE_SIGNALS}}
            for name, draw in extra.items():
                values[name] = values[name] + draw[k]
            u[k] = ctrl.output(values)
            if k == n:
                break
            plant.step(float(t[k]), h, u[k], events.get(k, ()))
            ctrl.step(t[k], h, values)
        wall = time.perf_counter() - wall
    finally:
        plant.close()
        if ctrl is not None:
            ctrl.close()
    return {"t": t, "y_ref": np.asarray(sig["y_ref"]), "y": y, "u": u, "F_ext": np.asarray(sig["F_ext"]),
            "p_P": pP, "p_N": pN, "wall_s": wall}


def simulate_special(scenario: Scenario, plant_fmu, plant_params: dict, *, spi_params: dict | None = None,
                     controller_fmu=None, controller_params: dict | None = None, f_substeps: int = 1) -> dict:
    """run_loop for l1_pneumatic_cosim.study.runs: exactly one of spi_params (SPIController gains K, alpha, lambda)
    and controller_fmu is given."""
    controller = None
    if spi_params is not None:
        controller = SPILoop(SPIController(K=spi_params.get("K", 30.0), alpha=spi_params.get("alpha", 10.0),
                                           lam=spi_params.get("lambda", 2.5)))
    return run_loop(scenario, plant_fmu, plant_params, controller=controller,
                    controller_fmu=None if controller is not None else controller_fmu,
                    controller_params=controller_params, f_substeps=f_substeps)
