"""Runs of the bench-adaptive default that the study's sections share: the two controllers they set
side by side, a run with the default's estimates recorded (trace), and the FMUs' default parameter
values (fmu_defaults), read from the C sources so that no FMU needs to be built."""
from __future__ import annotations

import functools

from l1_pneumatic_cosim.loop import Scenario, run_closed_loop

#: the default controller and the best fixed law from the same signals, its yardstick
DEFAULT, FIXED = "l1", "l1-bench"
#: the default's hunting floor switched off: variant 6 before it (docs/model.md section 2.9), the ablation
#: of the part that acts on dry friction
NO_HUNTING_FLOOR = {"controller.hunt_floor": 0.0}
#: the default's estimates that trace records besides the loop's signals
RECORD = ("controller.gain_hf", "controller.gain_vel", "controller.Omega_hat")


@functools.lru_cache(maxsize=None)
def trace(trajectory: str, sensing: str, plant: tuple = (), events: tuple = (), controller: str = DEFAULT,
          overrides: tuple = ()):
    """One run of the default (with overrides: (name, value) pairs) with its estimates recorded: t,
    the estimates and the true signals."""
    params = {**{f"plant.{k}": v for k, v in plant}, **dict(overrides)}
    r = run_closed_loop(controller, Scenario(trajectory=trajectory, sensing=sensing, events=events),
                        overrides=params, record=RECORD)
    d = r.data
    return {"t": d["time"], "gain_hf": d["controller.gain_hf"], "gain_vel": d["controller.gain_vel"],
            "Omega": d["controller.Omega_hat"], "e": d["e"], "y_true": d["y_true"], "y_ref": d["y_ref"],
            "u": d["u"], "p_P": d["p_P"], "p_N": d["p_N"]}


@functools.lru_cache(maxsize=None)
def fmu_defaults(role: str = "controller") -> dict:
    """The FMU's default parameter values, the controller's or the plant's: the start values of its
    model.toml, from which its modelDescription.xml is generated (so no FMU needs to be built)."""
    from l1_pneumatic_cosim.fmu import store
    from l1_pneumatic_cosim.fmu.interface import source_interface
    iface = source_interface(store.L1 if role == "controller" else store.PLANT)
    return {v.name: v.start for v in iface.variables if v.causality == "parameter"}
