"""Realistic controller input sequences, recorded from a plant + L1 closed loop, and their replay
through a fresh controller FMU: the material of the FMU-vs-reference tests."""
from __future__ import annotations

import numpy as np

from l1_pneumatic_cosim.controller.l1_fuzzy import L1_INPUTS
from l1_pneumatic_cosim.loop import REFERENCE_SIGNALS, Scenario
from fmu_util import Instance

H = 1e-3


SIGNALS = Scenario(trajectory="0.4pi").signals()      # the reference, its derivatives, F_ext


def reference(t):
    """y_ref and its exact derivatives at t (the 0.4 pi trajectory)."""
    return {name: float(SIGNALS[name](np.asarray(t))) for name in REFERENCE_SIGNALS}


def paper_force(t):
    return float(SIGNALS["F_ext"](np.asarray(t)))


def record_closed_loop(plant_fmu, l1_fmu, n, controller_params=None, force=paper_force, plant_params=None,
                       bench=False):
    """The L1 controller's inputs at each of n samples of a plant + L1 closed loop (docs/model.md section 4 order).
    bench: the plant's v and a are not connected (recorded as 0, the inputs' start values)."""
    plant = Instance(plant_fmu, "plant").initialize(**(plant_params or {}))
    ctrl = Instance(l1_fmu, "ctrl").initialize(**(controller_params or {}))
    measured = ("y", "p_P", "p_N") if bench else ("y", "v", "a", "p_P", "p_N")
    rows = []
    for k in range(n):
        t = k * H
        plant.set(F_ext=force(t))
        inputs = {**reference(t), "v": 0.0, "a": 0.0, **dict(zip(measured, plant.get(*measured)))}
        ctrl.set(**inputs)
        (u,) = ctrl.get("u")
        plant.set(u=u)
        plant.slave.doStep(t, H)
        ctrl.slave.doStep(t, H)
        rows.append(inputs)
    plant.free()
    ctrl.free()
    return {name: np.array([r[name] for r in rows]) for name in rows[0]}


def replay(path, inputs, parameters, diagnostics=(), names=L1_INPUTS):
    """Feeds recorded inputs to a fresh FMU instance: u at each sample (read after setting the
    inputs, before the step), and the diagnostics after the step."""
    inst = Instance(path).initialize(**parameters)
    n = len(inputs[names[0]])
    u = np.empty(n)
    diag = np.empty((n, len(diagnostics)))
    refs = [inst.vr[name] for name in names]       # all Reals: one setReal per sample sets them all
    assert all(inst.types[name] == "Real" for name in names)
    rows = np.column_stack([inputs[name] for name in names]).tolist()
    for k in range(n):
        inst.slave.setReal(refs, rows[k])
        (u[k],) = inst.get("u")
        inst.slave.doStep(k * H, H)
        if diagnostics:
            diag[k] = inst.get(*diagnostics)
    inst.free()
    return u, diag
