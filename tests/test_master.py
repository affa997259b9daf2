"""The co-simulation master (l1_pneumatic_cosim.master, l1_pneumatic_cosim.loop) against independent loops.

* an independent loop written here with plain fmpy FMU2Slave calls (no cosim code): the
  master's trajectories must be identical, bit for bit
  (exact sensing: the plant's exact y, v, a, the PID, the L1 variants 0 and 5 on their
  exact-state gains; bench sensing: the default controller, variant 6, the plant's 1 um position
  and noisy pressures, v and a never connected);
* the Python references (plant.PlantReference + controller/) stepped with the same 1 ms
  protocol: mean |e| within 1 % (PID) and 5 % (L1), on the full 15 s runs over [5, 15] s
  (the scipy plant takes about 5 s for 15 000 steps; it has no sensors, so exact sensing); the L1
  controller both with docs/model.md's law (variant 0) and with the former default, variant 5;
* the evaluation order: causality of the PID (u_k from the measurements at t_k) and of the L1
  controller (u_k is its state), the order derived from the ModelStructure, and an algebraic
  loop that is reported with its variables;
* FMU errors: one line naming the FMU, the call, the time and the FMU's own message.

Uses the session fixtures of tests/conftest.py (the FMUs built once into a temporary folder).
"""
from __future__ import annotations

import dataclasses

import glob
import os
import tempfile
from dataclasses import replace

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from l1_pneumatic_cosim.master import AlgebraicLoopError, CoSimulation, CosimError, evaluation_order
from l1_pneumatic_cosim.recording import read_csv
from l1_pneumatic_cosim.loop import (CONTROLLERS, Scenario, closed_loop, default_connections, run_closed_loop,
                             tidy)
from fmu_util import EXACT_L1_PARAMS, EXACT_V5

A, H = 0.05, 1e-3
L1_MEAS = ["y", "v", "a", "p_P", "p_N"]
#: the plant's sensors in bench sensing (l1_pneumatic_cosim.loop.sensing.BENCH_SENSORS, written out)
BENCH_SENSORS = {"y_resolution": 1e-6, "p_noise_std": 200.0}
#: the exact-state scenario (the plant's exact y, v, a reach the controller)
EXACT = Scenario(sensing="exact")


# --------------------------------------------------------------------------- independent loops

def _load(path, name):
    md = read_model_description(str(path))
    d = extract(str(path))
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=name)
    s.instantiate()
    return s, {v.name: v.valueReference for v in md.modelVariables}


def force(t):
    """F_ext and its time derivative, written out (docs/model.md section 4)."""
    wF = 2 * np.pi * 0.15
    z = np.tanh(5 * np.sin(wF * t))
    return 200 * z, 200 * (1 - z * z) * 5 * wF * np.cos(wF * t)


def fmpy_loop(plant_fmu, ctrl_fmu, ctrl, w, n, params=None, derivatives=True, bench=False):
    """The closed loop with fmpy's plain wrappers, in the order of docs/model.md section 4, with
    dF_ext/dt passed to the plant after F_ext (fmi2SetRealInputDerivatives). bench: the plant
    with the bench's sensors, the controller's sensing = 1 (both controller FMUs' default), v
    and a not set (their start values); else sensing = 0 with the plant's v and a connected."""
    p, pv = _load(plant_fmu, "plant")
    c, cv = _load(ctrl_fmu, "ctrl")
    for name, value in (params or {}).items():
        (c.setInteger if isinstance(value, int) else c.setReal)([cv[name]], [value])
    if bench:
        p.setReal([pv[name] for name in BENCH_SENSORS], list(BENCH_SENSORS.values()))
    c.setInteger([cv["sensing"]], [1 if bench else 0])
    meas = [m for m in L1_MEAS if not (bench and m in ("v", "a"))]
    for s in (p, c):
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
    out = {k: np.empty(n + 1) for k in ("y", "u", "p_P", "a")}
    for k in range(n + 1):
        t = k * H
        F, dF = force(t)
        p.setReal([pv["F_ext"]], [F])
        if derivatives:
            p.setRealInputDerivatives([pv["F_ext"]], [1], [dF])
        y, v, a, pP, pN = p.getReal([pv[m] for m in L1_MEAS])
        got = dict(zip(L1_MEAS, (y, v, a, pP, pN)))
        yr = [A * np.sin(w * t), A * w * np.cos(w * t), -A * w * w * np.sin(w * t), -A * w ** 3 * np.cos(w * t)]
        if ctrl == "l1":
            c.setReal([cv[m] for m in ["y_ref", "y_ref_d", "y_ref_dd", "y_ref_ddd"] + meas],
                      yr + [got[m] for m in meas])
        else:
            pid_meas = [m for m in ("y", "v") if m in meas]
            c.setReal([cv[m] for m in ["y_ref", "y_ref_d"] + pid_meas], yr[:2] + [got[m] for m in pid_meas])
        u = c.getReal([cv["u"]])[0]
        out["y"][k], out["u"][k], out["p_P"][k], out["a"][k] = y, u, pP, a
        if k == n:
            break
        p.setReal([pv["u"]], [u])
        p.doStep(t, H)
        c.doStep(t, H)
    for s in (p, c):
        s.terminate()
        s.freeInstance()
    return out


def reference_loop(ctrl, w, n, variant=0, Gamma=None, derivatives=True):
    """The same protocol with the Python references of plant/ and controller/ (F_ext linear
    over each step, as the FMU integrates it with its input derivative), in exact sensing (the
    reference plant has no sensors): the L1 law on its exact-state gains (EXACT_L1_PARAMS)."""
    from l1_pneumatic_cosim.controller import PI_PARAMS, L1FuzzyController, L1Params, PIDController, PIDParams
    from l1_pneumatic_cosim.plant import PlantReference

    p = PlantReference()
    l1_params = L1Params(variant=variant, **EXACT_L1_PARAMS, **({} if Gamma is None else {"Gamma": Gamma}))
    c = (L1FuzzyController(l1_params) if ctrl == "l1"
         else PIDController(dataclasses.replace(PIDParams() if ctrl == "pid" else PI_PARAMS, sensing=0)))
    t_all = np.arange(n + 1) * H
    e, u_all = np.empty(n + 1), np.empty(n + 1)
    for k in range(n + 1):
        t = k * H
        F, dF = force(t)
        o = p.outputs(F)
        yr = [A * np.sin(w * t), A * w * np.cos(w * t), -A * w * w * np.sin(w * t), -A * w ** 3 * np.cos(w * t)]
        if ctrl == "l1":
            u = c.u                      # the output at t_k is the state u_k
            c.update(*yr, o["y"], o["v"], o["a"], o["p_P"], o["p_N"])
        else:
            u = c.update(yr[0], yr[1], o["y"], o["v"])
        e[k], u_all[k] = yr[0] - o["y"], u
        if k == n:
            break
        p.do_step(u, F, H, dF if derivatives else 0.0)
    return t_all, e, u_all


def _paths(fmu_dir, ctrl):
    return {"PneumaticActuator": fmu_dir / "PneumaticActuator.fmu",
            CONTROLLERS[ctrl].model: fmu_dir / f"{CONTROLLERS[ctrl].model}.fmu"}


V0_GAMMA = 1e4  # Gamma of the variant-0 runs


def default_variant(l1_fmu) -> int:
    md = read_model_description(str(l1_fmu))
    return int(next(v.start for v in md.modelVariables if v.name == "variant"))


@pytest.fixture(scope="module")
def runs(fmu_dir):
    """The master's full 15 s runs at 0.2 pi, perturbation on (l1: the default controller, the
    FMU's defaults on the default bench sensing; pid, l1_v5 (the former default, variant 5) and
    l1_v0 in exact sensing on the exact-state gains; l1_v0: the paper-literal law, variant 0, at
    Gamma 1e4 where it chatters least: at the default Gamma it limit-cycles at +-10 V, which
    amplifies any difference between two plant implementations. Its runs hold F_ext over each
    step: with the input derivative its chattering turns the two plants' 1e-10 differences into
    9 % of mean |e|; pid, l1_v5 and l1 cover the derivative path)."""
    out = {"l1": run_closed_loop("l1", Scenario(), fmu_paths=_paths(fmu_dir, "l1")),
           "pid": run_closed_loop("pid", EXACT, fmu_paths=_paths(fmu_dir, "pid")),
           "l1_v5": run_closed_loop("l1-v5", EXACT, fmu_paths=_paths(fmu_dir, "l1"))}
    out["l1_v0"] = run_closed_loop("l1-v5", replace(EXACT, input_derivatives=False), fmu_paths=_paths(fmu_dir, "l1"),
                                   overrides={"controller.variant": 0, "controller.Gamma": V0_GAMMA})
    return out


#: the controller parameters of each run as the plain fmpy loop sets them (None: the FMU's defaults)
FMPY_PARAMETERS = {"pid": None, "l1": None, "l1_v5": EXACT_V5, "l1_v0": {**EXACT_V5, "variant": 0, "Gamma": V0_GAMMA}}


def test_the_runs_are_the_default_and_the_exact_state_laws(runs, l1_fmu):
    """What the runs compare: the default controller is variant 6 on bench sensing, the others exact."""
    assert default_variant(l1_fmu) == 6
    assert runs["l1"].scenario.sensing == "bench" and Scenario().sensing == "bench"
    assert {runs[k].scenario.sensing for k in ("pid", "l1_v5", "l1_v0")} == {"exact"}


# --------------------------------------------------------------------------- identical trajectories

@pytest.mark.parametrize("run", ["pid", "l1", "l1_v5", "l1_v0"])
def test_identical_to_plain_fmpy_loop(runs, plant_fmu, fmu_dir, run):
    ctrl = run[:2] if run.startswith("l1") else run
    ctrl_fmu = fmu_dir / f"{CONTROLLERS[ctrl].model}.fmu"
    v0 = run == "l1_v0"
    ref = fmpy_loop(plant_fmu, ctrl_fmu, ctrl, 0.2 * np.pi, 15000, FMPY_PARAMETERS[run], derivatives=not v0,
                    bench=run == "l1")
    d = runs[run].data
    assert d.shape == (15001,)
    for k in ("y", "u", "p_P", "a"):
        np.testing.assert_array_equal(d[k], ref[k], err_msg=k)


@pytest.mark.parametrize("sensing", ["exact", "bench"])
def test_identical_pi_at_04pi_short(fmu_dir, plant_fmu, pid_fmu, sensing):
    res = run_closed_loop("pi", Scenario(trajectory="0.4pi", stop=2.0, sensing=sensing),
                          fmu_paths=_paths(fmu_dir, "pi"))
    ref = fmpy_loop(plant_fmu, pid_fmu, "pi", 0.4 * np.pi, 2000, {"Kp": 250.0, "Ki": 50.0, "Kd": 0.0},
                    bench=sensing == "bench")
    np.testing.assert_array_equal(res.data["y"], ref["y"])
    np.testing.assert_array_equal(res.data["u"], ref["u"])


def test_time_grid_and_columns(runs):
    d = runs["l1"].data
    assert np.array_equal(d["time"], np.arange(15001) * H)
    # bench sensing: e on the plant's position, y the measured one (quantised to 1 um)
    np.testing.assert_array_equal(d["e"], d["y_ref"] - d["y_true"])
    np.testing.assert_array_equal(d["y"], 1e-6 * np.rint(d["y_true"] / 1e-6))
    assert np.any(d["y"] != d["y_true"])
    for name in ("time", "y_ref", "y", "y_true", "e", "u", "F_ext", "p_P", "p_N", "s", "s_hat", "Omega_hat",
                 "theta_norm", "v_est", "a_est", "gain_hf", "gain_vel"):
        assert name in d.dtype.names
    exact = runs["l1_v5"].data          # exact sensing: the measured position is the plant's
    np.testing.assert_array_equal(exact["e"], exact["y_ref"] - exact["y"])
    np.testing.assert_array_equal(exact["y_true"], exact["y"])
    assert "I" in runs["pid"].data.dtype.names
    assert runs["l1"].info.steps == 15000 and runs["l1"].info.wall_time_s > 0


# --------------------------------------------------------------------------- Python references

# measured: PID 2e-13, L1 variant 5 9e-11 (the two plant integrators differ at their tolerance),
# L1 variant 0 6e-4 (its chattering amplifies that difference); exact sensing (the reference
# plant has no sensors; the default, variant 6 on bench sensing, against its Python reference:
# test_l1_output_is_its_state and tests/test_l1_variant6.py)
@pytest.mark.slow       # the scipy reference loop takes about 5 s per run
@pytest.mark.parametrize("run,rtol", [("pid", 1e-10), ("l1_v0", 3e-3), ("l1_v5", 1e-8)])
def test_against_python_references(runs, run, rtol):
    variant = 0 if run == "l1_v0" else 5
    t, e, _ = reference_loop(run[:2] if run.startswith("l1") else run, 0.2 * np.pi, 15000, variant,
                             V0_GAMMA if run == "l1_v0" else None, derivatives=run != "l1_v0")
    m = (t >= 5 - 1e-9) & (t <= 15 + 1e-9)
    ref = float(np.mean(np.abs(e[m])))
    got = runs[run].metrics["mean_abs_e"]
    assert got == pytest.approx(ref, rel=rtol), (got, ref)


# --------------------------------------------------------------------------- evaluation order

def _pos(batches, kind, role, name):
    return next(i for i, b in enumerate(batches) if b.kind == kind and b.role == role and name in b.names)


def test_order_from_model_structure(fmu_dir, plant_fmu, pid_fmu, l1_fmu):
    sc = Scenario(stop=0.01, sensing="exact")      # v and a connected
    pid = closed_loop(CONTROLLERS["pid"], sc, plant_fmu, pid_fmu).schedule()
    # F_ext before a (feedthrough); y, v before the PID's u (feedthrough); u then to the plant
    assert _pos(pid, "set", "plant", "F_ext") < _pos(pid, "get", "plant", "y")
    assert _pos(pid, "set", "controller", "v") < _pos(pid, "get", "controller", "u")
    assert _pos(pid, "get", "plant", "v") < _pos(pid, "set", "controller", "v")
    assert _pos(pid, "get", "controller", "u") < _pos(pid, "set", "plant", "u")
    l1 = closed_loop(CONTROLLERS["l1"], sc, plant_fmu, l1_fmu).schedule()
    assert _pos(l1, "set", "plant", "F_ext") < _pos(l1, "get", "plant", "a")
    assert _pos(l1, "get", "plant", "a") < _pos(l1, "set", "controller", "a")
    assert _pos(l1, "get", "controller", "u") < _pos(l1, "set", "plant", "u")
    # wire only the inputs that exist
    assert {d for _, d in default_connections(["y_ref", "y_ref_d", "y", "v"]) if d.startswith("controller")} == {
        "controller.y_ref", "controller.y_ref_d", "controller.y", "controller.v"}
    # the default, bench sensing: v and a never reach the controllers (they estimate them)
    for spec, fmu in ((CONTROLLERS["l1"], l1_fmu), (CONTROLLERS["pid"], pid_fmu)):
        bench = closed_loop(spec, Scenario(stop=0.01), plant_fmu, fmu).schedule()
        inputs = {n for b in bench if b.kind == "set" and b.role == "controller" for n in b.names}
        assert not inputs & {"v", "a"} and {"y", "y_ref"} <= inputs, inputs
    bench = closed_loop(CONTROLLERS["l1"], Scenario(stop=0.01), plant_fmu, l1_fmu).schedule()
    assert _pos(bench, "get", "plant", "y") < _pos(bench, "set", "controller", "y")
    assert _pos(bench, "get", "controller", "u") < _pos(bench, "set", "plant", "u")


def test_pid_is_causal(runs):
    """u_k = clamp(Kp e_k + Ki I_k + Kd (yr'_k - v_k)): the measurements of the same instant."""
    d = runs["pid"].data
    raw = 250.0 * d["e"] + 40.0 * d["I"] + 15.0 * (d["y_ref_d"] - d["v"])
    np.testing.assert_allclose(d["u"], np.clip(raw, -10, 10), rtol=1e-12, atol=1e-15)
    # a one-sample-late measurement would not match
    late = 250.0 * (d["y_ref"][1:] - d["y"][:-1]) + 40.0 * d["I"][1:] + 15.0 * (d["y_ref_d"][1:] - d["v"][:-1])
    assert np.max(np.abs(d["u"][1:] - late)) > 1e-6


@pytest.mark.parametrize("run", ["l1_v0", "l1_v5", "l1"])
def test_l1_output_is_its_state(runs, l1_fmu, run):
    """Replaying the recorded inputs through the Python L1 law: the FMU's u at t_k is the state
    u_k (from the inputs up to t_{k-1}); its locals read at t_k are those of update k-1 (l1: the
    default, variant 6 on bench sensing, which ignores the recorded exact v and a; l1_v0, l1_v5:
    the exact-state laws on their gains)."""
    from l1_pneumatic_cosim.controller import L1_INPUTS, L1FuzzyController, L1Params

    d = runs[run].data[:3001]
    if run == "l1":
        assert default_variant(l1_fmu) == 6
        params = L1Params()                 # the reference's defaults are the FMU's
    else:
        params = L1Params(variant=0 if run == "l1_v0" else 5, **EXACT_L1_PARAMS,
                          **({"Gamma": V0_GAMMA} if run == "l1_v0" else {}))
    ref = L1FuzzyController(params).run({n: d[n] for n in L1_INPUTS})
    np.testing.assert_allclose(d["u"], ref["u"], rtol=0, atol=1e-9)
    for name in ("s", "s_hat", "Omega_hat", "theta_norm"):
        np.testing.assert_allclose(d[name][1:], ref[name][:-1], rtol=1e-9, atol=1e-9, err_msg=name)


def test_algebraic_loop_is_reported(plant_fmu, pid_fmu):
    conns = [("plant.y", "controller.y"), ("plant.a", "controller.v"), ("controller.u", "plant.F_ext"),
             ("y_ref", "controller.y_ref")]
    sim = CoSimulation({"plant": plant_fmu, "controller": pid_fmu}, conns, {"y_ref": 0.0}, stop=0.01)
    with pytest.raises(AlgebraicLoopError) as info:
        sim.schedule()
    assert info.value.loop == ["controller.u", "plant.F_ext", "plant.a", "controller.v"]
    assert "controller.u -> plant.F_ext -> plant.a -> controller.v -> controller.u" in str(info.value)
    with pytest.raises(AlgebraicLoopError):
        sim.run()


def test_evaluation_order_on_a_chain():
    """A (no feedthrough) -> B (feedthrough) -> C (feedthrough) -> A."""
    ft = {"A": {"ya": []}, "B": {"yb": ["ub"]}, "C": {"yc": ["uc"]}}
    conns = [("A.ya", "B.ub"), ("B.yb", "C.uc"), ("C.yc", "A.ua"), ("s", "B.ub2")]
    order = [str(b) for b in evaluation_order(ft, conns, signals=["s"], roles=["C", "B", "A"])]
    assert order == ["get A.{ya}", "set B.{ub, ub2}", "get B.{yb}", "set C.{uc}", "get C.{yc}", "set A.{ua}"]
    ft["A"]["ya"] = ["ua"]   # now A feeds through: a loop over all three
    with pytest.raises(AlgebraicLoopError) as info:
        evaluation_order(ft, conns, signals=["s"])
    assert set(info.value.loop) == {"A.ya", "B.ub", "B.yb", "C.uc", "C.yc", "A.ua"}


# --------------------------------------------------------------------------- recording, errors

def test_records_locals_inputs_and_progress(tmp_path, plant_fmu, pid_fmu):
    sc = Scenario(stop=0.5, sensing="exact")
    sim = closed_loop(CONTROLLERS["pid"], sc, plant_fmu, pid_fmu, record=["plant.q_P", "controller.y", "plant.y_true"])
    calls = []
    raw = sim.run(progress=lambda k, n: calls.append((k, n)), chunk=100, csv=tmp_path / "raw.csv")
    assert raw.shape == (501,)
    back = read_csv(tmp_path / "raw.csv")
    assert back.dtype.names == raw.dtype.names and np.array_equal(back["plant.q_P"], raw["plant.q_P"])
    np.testing.assert_array_equal(raw["controller.y"], raw["plant.y"])   # an input reads back its source
    np.testing.assert_array_equal(raw["plant.y_true"], raw["plant.y"])   # no noise in exact sensing
    assert np.any(raw["plant.q_P"] != 0)
    assert calls[-1] == (500, 500) and len(calls) == 6
    data = tidy(raw, CONTROLLERS["pid"], ["plant.q_P"])
    assert "plant.q_P" in data.dtype.names


def test_no_files_left_behind(plant_fmu, pid_fmu, tmp_path, monkeypatch):
    # a temp folder of its own: other processes on the machine may be unpacking FMUs meanwhile
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    made, mkdtemp = [], tempfile.mkdtemp
    monkeypatch.setattr(tempfile, "mkdtemp", lambda *a, **k: made.append(mkdtemp(*a, **k)) or made[-1])
    closed_loop(CONTROLLERS["pid"], Scenario(stop=0.01), plant_fmu, pid_fmu).run()
    assert len(made) == 2 and all(m.startswith(str(tmp_path)) for m in made)   # the two unpacked FMUs
    assert not any(os.path.exists(m) for m in made)
    assert glob.glob(os.path.join(str(tmp_path), "cosim-*")) == []


def test_fmu_error_at_a_step_is_one_line(plant_fmu, pid_fmu):
    sim = closed_loop(CONTROLLERS["pid"], Scenario(stop=1.0), plant_fmu, pid_fmu)
    sim.signals["F_ext"] = lambda t: np.where(t >= 0.5, 1e300, 0.0)   # the integrator gives up
    with pytest.raises(CosimError) as info:
        sim.run()
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith("plant (PneumaticActuator): fmi2DoStep returned fmi2Error at t = 0.5 s: ")
    assert "integrator" in msg


def test_fmu_error_messages_name_the_right_fmu(plant_fmu, l1_fmu):
    sim = closed_loop(CONTROLLERS["l1"], Scenario(stop=0.3, step=1.5e-3), plant_fmu, l1_fmu)
    with pytest.raises(CosimError, match=r"^controller \(L1FuzzyController\): fmi2DoStep returned "
                                         r"fmi2Error at t = 0 s: .*multiple of Ts"):
        sim.run()
    sim = closed_loop(CONTROLLERS["l1"], Scenario(stop=0.01), plant_fmu, l1_fmu, overrides={"plant.b_crit": 2.0})
    with pytest.raises(CosimError, match=r"^plant \(PneumaticActuator\): fmi2SetReal\(b_crit = 2.0\) "
                                         r"returned fmi2Error: .*outside its range"):
        sim.run()


def test_parameters_by_type(plant_fmu, l1_fmu):
    base = closed_loop(CONTROLLERS["l1"], Scenario(stop=0.2), plant_fmu, l1_fmu).run()
    noisy = closed_loop(CONTROLLERS["l1"], Scenario(stop=0.2), plant_fmu, l1_fmu,
                        overrides={"plant.noise_std": "1e-5", "plant.noise_seed": "7",
                                   "controller.Gamma": 5e3}).run()
    assert not np.array_equal(base["plant.y"], noisy["plant.y"])
    with pytest.raises(CosimError, match="no parameter 'Gamma2'; valid: .*Gamma"):
        closed_loop(CONTROLLERS["l1"], Scenario(stop=0.2), plant_fmu, l1_fmu,
                    overrides={"controller.Gamma2": 1.0}).run()
    with pytest.raises(CosimError, match="noise_seed is Integer"):
        closed_loop(CONTROLLERS["l1"], Scenario(stop=0.2), plant_fmu, l1_fmu,
                    overrides={"plant.noise_seed": 1.5}).run()


def test_bad_wiring_is_reported(plant_fmu, pid_fmu):
    fmus = {"plant": plant_fmu, "controller": pid_fmu}
    with pytest.raises(CosimError, match="not an input"):
        CoSimulation(fmus, [("plant.y", "controller.u")], stop=0.01).schedule()
    with pytest.raises(CosimError, match="more than one source"):
        CoSimulation(fmus, [("plant.y", "controller.y"), ("plant.v", "controller.y")], stop=0.01).schedule()
    with pytest.raises(CosimError, match="neither an output .* nor a signal"):
        CoSimulation(fmus, [("ref", "controller.y")], stop=0.01).schedule()
    with pytest.raises(CosimError, match="has no variable 'yy'"):
        CoSimulation(fmus, [("plant.yy", "controller.y")], stop=0.01).schedule()
    with pytest.raises(CosimError, match="whole number of steps"):
        CoSimulation(fmus, [], stop=0.0105, step=1e-3)


# --------------------------------------------------------------------------- parameters changed during a run

def test_a_parameter_change_takes_effect_exactly_at_its_point(plant_fmu, pid_fmu):
    """--at 0.3:plant.M=34: every row up to and including t = 0.3 s is the run without the
    change, bit for bit; from the step after it the trajectory differs, with a continuous
    state (no restart)."""
    sc = Scenario(stop=0.6)
    base = closed_loop(CONTROLLERS["pid"], sc, plant_fmu, pid_fmu).run()
    changed = closed_loop(CONTROLLERS["pid"], replace(sc, events=((0.3, "plant.M", 34.0),)), plant_fmu, pid_fmu).run()
    k = 300
    assert changed[: k + 1].tobytes() == base[: k + 1].tobytes()
    assert not np.array_equal(changed["plant.y"][k + 1:], base["plant.y"][k + 1:])
    step = np.abs(np.diff(base["plant.y"])).max()
    assert np.abs(np.diff(changed["plant.y"])).max() <= 1.5 * step        # continuous: no jump at t = 0.3
    for kernel in ("python", "c"):                                         # both loops agree
        sim = closed_loop(CONTROLLERS["pid"], replace(sc, events=((0.3, "plant.M", 34.0),)), plant_fmu, pid_fmu)
        sim.kernel = kernel
        assert sim.run().tobytes() == changed.tobytes()


@pytest.mark.parametrize("events,msg", [
    (((0.3, "plant.S", 1e-3),), r"plant.S is not tunable \(fixed\)"),
    (((0.3, "plant.Mass", 1.0),), "has no variable 'Mass'"),
    (((0.3005, "plant.M", 20.0),), "not a communication point"),
    (((0.6, "plant.M", 20.0),), "last communication point"),
])
def test_bad_parameter_changes_are_refused_before_the_run(plant_fmu, pid_fmu, events, msg):
    with pytest.raises(CosimError, match=msg):      # the times by the Scenario, the names by the master
        closed_loop(CONTROLLERS["pid"], Scenario(stop=0.6, events=events), plant_fmu, pid_fmu).run()
