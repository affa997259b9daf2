"""Bench sensing (docs/model.md sections 1.6, 2.8): the plant's sensors, the controllers'
observer (against closed forms and its Python reference), the FMUs in bench mode against the
references, and the wiring that gives a bench-sensing controller no v and a."""
import math

import numpy as np
import pytest

from l1_pneumatic_cosim.controller import L1FuzzyController, L1Params, PIDController, PIDParams
from l1_pneumatic_cosim.controller.l1_fuzzy import L1_INPUTS
from l1_pneumatic_cosim.controller.observer import Observer
from l1_pneumatic_cosim.loop import CONTROLLERS, Scenario, closed_loop
from l1_pneumatic_cosim.loop.controllers import BENCH_GAINS, EXACT_GAINS
from l1_pneumatic_cosim.loop.sensing import SENSINGS
from fmu_util import Instance
from recordings import H, record_closed_loop, replay

TS = 1e-3


# ------------------------------------------------------------------ the observer, in Python

@pytest.mark.parametrize("w0", [30.0, 100.0, 400.0])
@pytest.mark.parametrize("level", [2, 3])
def test_error_dynamics_have_every_pole_at_exp_minus_w0_ts(w0, level):
    obs = Observer(w0, TS, level)
    C = np.eye(4)[0]
    closed = (np.eye(4) - np.outer(obs.L, C)) @ obs.Ad
    np.testing.assert_allclose(np.poly(closed), np.poly(np.full(4, math.exp(-w0 * TS))), rtol=0, atol=1e-12)


def test_a_cubic_position_is_estimated_exactly():
    """y = c0 + c1 t + c2 t^2 + c3 t^3 is in the chain's model (z4 = y''' constant): after the
    transient the estimates are the exact derivatives (closed form), with q = 0."""
    c = (0.01, 0.02, -0.3, 0.5)
    obs = Observer(100.0, TS, 3)
    for k in range(3001):
        t = k * TS
        obs.correct(c[0] + c[1] * t + c[2] * t * t + c[3] * t ** 3)
        est = obs.x.copy()
        obs.predict(0.0)
    t = 3.0
    assert est[1] == pytest.approx(c[1] + 2 * c[2] * t + 3 * c[3] * t * t, rel=1e-9)
    assert est[2] == pytest.approx(2 * c[2] + 6 * c[3] * t, rel=1e-9)
    assert est[3] == pytest.approx(6 * c[3], rel=1e-7)


def sine_errors(w0, resolution=0.0, noise=0.0, seconds=4.0):
    """rms errors of the v and a estimates on y = 0.05 sin(0.4 pi t) (known derivatives) and the
    lag of the v estimate (s, from the phase of its fit), with the bench's sensor."""
    rng = np.random.default_rng(3)
    w, A = 0.4 * math.pi, 0.05
    obs = Observer(w0, TS, 3)
    t = np.arange(int(seconds / TS)) * TS
    y = A * np.sin(w * t) + noise * rng.standard_normal(t.size)
    if resolution:
        y = resolution * np.round(y / resolution)
    est = np.empty((t.size, 4))
    for k, yk in enumerate(y):
        obs.correct(yk)
        est[k] = obs.x
        obs.predict(0.0)
    keep = t >= 1.0
    ev = est[keep, 1] - A * w * np.cos(w * t[keep])
    ea = est[keep, 2] + A * w * w * np.sin(w * t[keep])
    return math.sqrt(np.mean(ev ** 2)), math.sqrt(np.mean(ea ** 2))


def test_estimation_error_grows_with_resolution_and_noise_as_the_gains_say():
    """The error on a signal with known derivatives: noise-free it is the tracking error of the
    chain (tiny at 0.4 pi rad/s); quantisation and noise add what the gains pass, more for a
    faster observer, and the acceleration error of 2 um rms noise stays within the bound
    sigma * ||h_a||_2 of the white-noise gain of the a estimate."""
    exact = sine_errors(100.0)
    # noise-free: the chain's steady-state error for the fourth derivative A w^4 sin(w t), which
    # the model takes as zero: (v, a) errors 4 y/w0^3 and 6 y/w0^2 (rms: amplitude/sqrt 2)
    y4 = 0.05 * (0.4 * math.pi) ** 4
    assert exact[0] == pytest.approx(4 * y4 / 100.0 ** 3 / math.sqrt(2), rel=0.05)
    assert exact[1] == pytest.approx(6 * y4 / 100.0 ** 2 / math.sqrt(2), rel=0.05)
    bench = sine_errors(100.0, resolution=1e-6)
    noisy = sine_errors(100.0, resolution=1e-6, noise=2e-6)
    assert exact[1] < bench[1] < noisy[1]
    assert sine_errors(300.0, resolution=1e-6, noise=2e-6)[1] > 3 * noisy[1]
    # white-noise gain of the a estimate: the impulse response of y -> z3 of the observer
    obs = Observer(100.0, TS, 3)
    h = []
    for k in range(3001):                   # started at 0 by the first sample, then a unit impulse
        obs.correct(1.0 if k == 1 else 0.0)
        if k:
            h.append(obs.x[2])
        obs.predict(0.0)
    bound = 2e-6 * math.sqrt(np.sum(np.square(h)))
    assert 0.5 * bound < noisy[1] < 1.2 * bound


# ------------------------------------------------------------------ the plant's sensors

def test_position_is_quantised_after_the_noise_and_pressures_carry_their_own_noise(plant_fmu):
    res, p_std = 1e-6, 200.0
    inst = Instance(plant_fmu).initialize(y_resolution=res, p_noise_std=p_std, noise_std=2e-6, noise_seed=7)
    clean = Instance(plant_fmu).initialize(noise_std=2e-6, noise_seed=7)
    dy, dp = [], []
    for k in range(2000):
        for i in (inst, clean):
            i.set(u=0.5 * math.sin(3.0 * k * H))
        y, y_true, p_P, p_N, pPt, pNt = inst.get("y", "y_true", "p_P", "p_N", "p_P_true", "p_N_true")
        (y_clean,) = clean.get("y")
        assert y / res == pytest.approx(round(y / res), abs=1e-6)       # a multiple of the resolution
        assert abs(y - y_clean) <= res / 2 * (1 + 1e-9)                 # the same noise, then rounded
        dy.append(y - y_true)
        dp += [p_P - pPt, p_N - pNt]
        for i in (inst, clean):
            i.slave.doStep(k * H, H)
    dp = np.array(dp)
    assert abs(np.std(dp) - p_std) < 0.05 * p_std and abs(np.mean(dp)) < 0.1 * p_std
    assert abs(np.std(dy) - math.sqrt(2e-6 ** 2 + res ** 2 / 12)) < 0.1 * 2e-6
    inst.free()
    clean.free()


def test_sensors_are_seeded_and_off_by_default(plant_fmu):
    def pressures(**params):
        inst = Instance(plant_fmu).initialize(**params)
        out = []
        for k in range(50):
            out.append(inst.get("y", "p_P", "p_N", "y_true", "p_P_true", "p_N_true"))
            inst.slave.doStep(k * H, H)
        inst.free()
        return np.array(out)
    a, b = pressures(p_noise_std=200.0, noise_seed=3), pressures(p_noise_std=200.0, noise_seed=3)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, pressures(p_noise_std=200.0, noise_seed=4))
    exact = pressures()
    assert np.array_equal(exact[:, :3], exact[:, 3:])                   # y, p_P, p_N are the states


# ------------------------------------------------------------------ the FMUs against the references

BENCH_L1 = {"sensing": 1, **BENCH_GAINS}   # the l1-bench preset


@pytest.mark.parametrize("params", [
    BENCH_L1,
    {},                                                   # the FMU's defaults: variant 6 on bench sensing
    {"sensing": 1, "variant": 5, **EXACT_GAINS},          # the former default law (variant 5) on the observer
    {"sensing": 1, "variant": 3, "Gamma": 100.0, "obs_w0": 150.0},
    {"sensing": 1, "variant": 4, "obs_input": 1, "obs_w0": 200.0},
], ids=["bench-preset", "default", "variant5", "variant3", "pressure-input"])
def test_l1_fmu_in_bench_sensing_equals_the_reference(plant_fmu, l1_fmu, params):
    n = 1500
    inputs = record_closed_loop(plant_fmu, l1_fmu, n, params)
    u_fmu, diag = replay(l1_fmu, inputs, params, diagnostics=("v_est", "a_est"))
    ref_params = {("lam" if k == "lambda" else k): v for k, v in params.items()}
    ref = L1FuzzyController(L1Params(**ref_params))
    u_ref, est = np.empty(n), np.empty((n, 2))
    for k in range(n):
        u_ref[k] = ref.u
        ref.do_step(H, *(inputs[name][k] for name in L1_INPUTS))
        est[k] = ref.v_est, ref.a_est
    np.testing.assert_allclose(u_fmu, u_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(diag, est, rtol=1e-9, atol=1e-9)


def test_l1_fmu_in_bench_sensing_ignores_v_and_a(plant_fmu, l1_fmu):
    inputs = record_closed_loop(plant_fmu, l1_fmu, 400, BENCH_L1)
    u, _ = replay(l1_fmu, inputs, BENCH_L1)
    garbled = {**inputs, "v": inputs["v"] + 1.0, "a": -inputs["a"] * 3.0}
    u2, _ = replay(l1_fmu, garbled, BENCH_L1)
    assert np.array_equal(u, u2)


def test_pid_fmu_in_bench_sensing_equals_the_reference(pid_fmu):
    params = {"sensing": 1, "obs_w0": 100.0}
    fmu = Instance(pid_fmu).initialize(**params)
    ref = PIDController(PIDParams(**params))
    rng = np.random.default_rng(5)
    for k in range(1000):
        t = k * H
        inputs = {"y_ref": 0.05 * math.sin(1.2 * t), "y_ref_d": 0.06 * math.cos(1.2 * t),
                  "y": 0.05 * math.sin(1.2 * t - 0.05) + 1e-6 * rng.standard_normal(), "v": 123.0}
        fmu.set(**inputs)
        (u,) = fmu.get("u")
        assert u == pytest.approx(ref.output(**inputs), abs=1e-9)
        ref.update(**inputs)
        fmu.slave.doStep(t, H)
    fmu.free()


def test_bench_sensing_is_refused_where_the_observer_cannot_run(l1_fmu):
    with pytest.raises(Exception):
        Instance(l1_fmu).initialize(sensing=2)
    with pytest.raises(Exception):
        Instance(l1_fmu).initialize(sensing=1, obs_w0=0.0)


# ------------------------------------------------------------------ wiring and scenarios

@pytest.mark.parametrize("sensing", list(SENSINGS))
@pytest.mark.parametrize("key", ["l1", "pid"])
def test_a_bench_sensing_controller_gets_no_v_and_a(plant_fmu, l1_fmu, pid_fmu, sensing, key):
    sim = closed_loop(CONTROLLERS[key], Scenario(stop=0.01, sensing=sensing), plant_fmu,
                      l1_fmu if key == "l1" else pid_fmu)
    wired = {dst for _, dst in sim.connections if dst.startswith("controller.")}
    assert ("controller.v" in wired) == (sensing == "exact")
    assert ("controller.a" in wired) == (sensing == "exact" and key == "l1")
    assert "controller.y" in wired


def test_the_bench_preset_tracks_on_the_true_position_from_bench_sensors(fmu_dir):
    from l1_pneumatic_cosim import run_closed_loop
    r = run_closed_loop("l1-bench", Scenario(trajectory="0.4pi", stop=6.0, window=(3.0, 6.0), sensing="bench"),
                        fmu_dir=fmu_dir)
    assert not np.array_equal(r.data["y"], r.data["y_true"])
    np.testing.assert_allclose(r.data["e"], r.data["y_ref"] - r.data["y_true"], rtol=0, atol=0)
    assert np.max(np.abs(r.data["y"] - r.data["y_true"])) <= 0.5e-6 * (1 + 1e-9)
    assert r.metrics["mean_abs_e"] < 7.22e-4


# ------------------------------------------------------------------ the bench preset's design, and the study

def _corner_run(fmu_dir, overrides):
    """l1-bench from bench sensors at the grid's high-gain corner (C_max / M 2.8x nominal)."""
    from l1_pneumatic_cosim import run_closed_loop
    r = run_closed_loop("l1-bench", Scenario(trajectory="0.2pi", stop=4.0, window=(2.0, 4.0), sensing="bench"),
                        overrides={"plant.M": 8.5, "plant.C_max": 1.4e-8, **overrides}, fmu_dir=fmu_dir)
    u, t = r.data["u"], r.data["time"]
    return r.metrics["mean_abs_e"], float(np.sqrt(np.mean(np.diff(u[t >= 1.0]) ** 2)))


def test_the_bench_observer_must_not_understate_the_plant_gain(fmu_dir):
    """The reason for l1-bench's Omega_n = 40 (docs/tracking-study.md, ablation): with the
    observer's input gain at the nominal 28 the high-gain corner chatters, at 40 it is smooth
    and on the paper's 0.2 pi number."""
    e_shipped, du_shipped = _corner_run(fmu_dir, {})
    e_nominal, du_nominal = _corner_run(fmu_dir, {"controller.Omega_n": 28.0})
    assert e_shipped < 4.19e-4 and du_shipped < 0.05
    assert du_nominal > 10 * du_shipped and e_nominal > 10 * e_shipped


def test_badness_is_the_larger_ratio_to_target_and_infinite_when_saturated():
    from l1_pneumatic_cosim.study.bench_sensing import badness
    m = {"finite": True, "mean_abs_e": 2.1e-4, "du_rms_all": 0.01, "sat_after_1s": 0.0}
    assert badness(m, "0.2pi") == pytest.approx(0.5)
    assert badness({**m, "du_rms_all": 0.1}, "0.2pi") == pytest.approx(2.0)
    assert badness({**m, "sat_after_1s": 0.01}, "0.2pi") == math.inf
    assert badness({**m, "finite": False}, "0.4pi") == math.inf


def test_on_target_is_smooth_and_within_the_papers_error():
    """A run is smooth when its command is within the targets (finite, du_rms <= 0.05 V, no
    saturation after 1 s), and on target when it is smooth and its mean |e| within the paper's
    (4.19e-4 m at 0.2pi, 7.22e-4 m at 0.4pi); each condition alone can take it off."""
    from l1_pneumatic_cosim.study.bench_sensing import is_smooth, on_target
    m = {"finite": True, "mean_abs_e": 5e-4, "du_rms_all": 0.05, "sat_after_1s": 0.0}
    assert is_smooth(m) and on_target(m, "0.4pi") and not on_target(m, "0.2pi")
    for off in ({"du_rms_all": 0.051}, {"sat_after_1s": 1e-4}, {"finite": False}):
        assert not is_smooth({**m, **off}) and not on_target({**m, **off}, "0.4pi")
    assert is_smooth({**m, "mean_abs_e": 1.0}) and not on_target({**m, "mean_abs_e": 7.3e-4}, "0.4pi")


@pytest.mark.parametrize("share, shown", [(0.0, None), (0.00034, "sat 0.03 %"), (0.0049, "sat 0.5 %"),
                                          (0.063, "sat 6 %")])
def test_a_cell_says_a_brief_saturation_without_rounding_it_to_zero(share, shown):
    from l1_pneumatic_cosim.study.bench_sensing import _cell
    cell = _cell({"finite": True, "mean_abs_e": 2.1e-4, "du_rms_all": 0.01, "sat_after_1s": share}, "0.2pi")
    assert cell == "2.10e-04 m / 0.010 V" if shown is None else cell == f"2.10e-04 m / 0.010 V, {shown} ✗"

def test_best_fixed_takes_the_best_worst_case_over_the_grid_under_every_sensing(monkeypatch):
    """best_fixed ranks every combination by its worst run over the nominal plant and the grid
    under each of its sensings (a synthetic loop: the error is |K_pc - 4| + |obs_w0 - 100|/100,
    a noisy-bench penalty for obs_w0 130)."""
    from l1_pneumatic_cosim.study import bench_sensing as bs
    seen = set()

    def fake_runs(controller, sensing, overrides=None, grid_only=False):
        assert grid_only
        seen.add(sensing)
        err = 1e-4 * (1 + abs(overrides["controller.K_pc"] - 4) + abs(overrides["controller.obs_w0"] - 100) / 100)
        if sensing == "noisy-bench" and overrides["controller.obs_w0"] == 130.0:
            err *= 10
        m = {"finite": True, "mean_abs_e": err, "du_rms_all": 0.01, "sat_after_1s": 0.0}
        return {("nominal", t): m for t in bs.TRAJECTORIES}

    monkeypatch.setattr(bs, "scenario_runs", fake_runs)
    best, worst, scored = bs.best_fixed("bench")
    assert best["controller.K_pc"] == 4.0 and best["controller.obs_w0"] == 100.0
    assert worst == pytest.approx(1e-4 / 4.2e-4)
    assert len(scored) == 27 and seen == set(bs.BENCH_SENSINGS)


def test_study_sensing_reaches_the_robustness_runs():
    from l1_pneumatic_cosim.study import robustness
    specs = robustness.specs(("l1-bench",), sensing="noisy-bench")
    assert specs and {s.scenario.sensing for s in specs} == {"noisy-bench"}
    assert {s.scenario.sensing for s in robustness.specs(("l1",))} == {"exact"}


def test_a_sensings_parameters_by_role_are_its_sensors_and_its_controller_mode():
    from l1_pneumatic_cosim.loop.closed_loop import parameters_by_role, sensing_parameters
    for name, s in SENSINGS.items():
        got = parameters_by_role(sensing_parameters(name))
        assert got == {"plant": dict(s.plant), "controller": {"sensing": s.controller_mode}}
    assert parameters_by_role({}) == {"plant": {}, "controller": {}}
