"""The two closed loops of the tracking study that the master does not run.

* controller "spi": the fast-adaptation-limit yardstick (controller.SPIController, Python), a PI
  action on s in the loop with the plant FMU;
* f_substeps > 1: the plant steps h/f_substeps at a time with F_ext(t) refreshed before each
  sub-step while the controller FMU still runs at h (a finer hold of the force, to locate the
  error floor: not MODEL.md section 4).

Every other closed loop (the sweeps, `cosim run`, `cosim paper`) goes through cosim.master.
The protocol is MODEL.md section 4's: at t_k set F_ext(t_k), read the plant, set the
controller's inputs, read u_k, set the plant's u, step both. Measurement noise is the plant's
(noise_std, noise_seed: on the measured y only), the error is taken on y_true, as in cosim.sweep.
"""
from __future__ import annotations

import time

import numpy as np

from .master import FMUInstance
from .scenarios import PLANT_OUTPUTS, REFERENCE_SIGNALS, Scenario


def simulate_special(scenario: Scenario, plant_fmu, plant_params: dict, *, spi_params: dict | None = None,
                     controller_fmu=None, controller_params: dict | None = None, f_substeps: int = 1) -> dict:
    """One run; returns the arrays t, y_ref, y (true), u, F_ext, p_P, p_N and wall_s (the loop).
    Exactly one of spi_params (SPIController gains K, alpha, lambda) and controller_fmu is given."""
    from controller import SPIController
    h, n = scenario.step, int(round((scenario.stop - scenario.start) / scenario.step))
    t = scenario.start + np.arange(n + 1) * h
    sig = {name: np.broadcast_to(np.asarray(f(t), dtype=float), t.shape)
           for name, f in scenario.signals().items()}
    force = scenario.signals()["F_ext"]
    y, u, pP, pN = (np.empty(n + 1) for _ in range(4))
    plant = FMUInstance("plant", plant_fmu)
    ctrl = spi = None
    try:
        plant.setup(scenario.start, scenario.stop, plant_params)
        vr = {name: plant.variables[name].vr for name in (*PLANT_OUTPUTS, "y_true", "F_ext", "u")}
        meas = [vr[m] for m in PLANT_OUTPUTS] + [vr["y_true"]]
        if spi_params is not None:
            spi = SPIController(K=spi_params.get("K", 30.0), alpha=spi_params.get("alpha", 10.0),
                                lam=spi_params.get("lambda", 2.5))
        else:
            ctrl = FMUInstance("controller", controller_fmu)
            ctrl.setup(scenario.start, scenario.stop, controller_params or {})
            inputs = list(ctrl.inputs)
            in_vr = [ctrl.variables[name].vr for name in inputs]
            u_vr = [ctrl.variables["u"].vr]
        wall = time.perf_counter()
        for k in range(n + 1):
            plant.slave.setReal([vr["F_ext"]], [float(sig["F_ext"][k])])
            yk, vk, ak, pPk, pNk, ytk = plant.slave.getReal(meas)
            y[k], pP[k], pN[k] = ytk, pPk, pNk
            if spi is not None:
                uk = spi.u
                spi.update(sig["y_ref"][k], sig["y_ref_d"][k], sig["y_ref_dd"][k], yk, vk, ak)
            else:
                values = {"y": yk, "v": vk, "a": ak, "p_P": pPk, "p_N": pNk,
                          **{r: float(sig[r][k]) for r in REFERENCE_SIGNALS}}
                ctrl.slave.setReal(in_vr, [values[name] for name in inputs])
                (uk,) = ctrl.slave.getReal(u_vr)
            u[k] = uk
            if k == n:
                break
            plant.slave.setReal([vr["u"]], [uk])
            dt = h / max(1, f_substeps)
            for j in range(max(1, f_substeps)):
                tj = t[k] + j * dt
                if j:
                    plant.slave.setReal([vr["F_ext"]], [float(force(np.array([tj]))[0])])
                plant.slave.doStep(tj, dt)
            if ctrl is not None:
                ctrl.slave.doStep(t[k], h)
        wall = time.perf_counter() - wall
    finally:
        plant.close()
        if ctrl is not None:
            ctrl.close()
    return {"t": t, "y_ref": np.asarray(sig["y_ref"]), "y": y, "u": u, "F_ext": np.asarray(sig["F_ext"]),
            "p_P": pP, "p_N": pN, "wall_s": wall}
