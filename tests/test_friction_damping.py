"""The study probe of a law that damps the Stribeck pole (l1_pneumatic_cosim.study.friction_damping):
its gains and soft start against closed forms, the law on the model it inverts against the soft
start's closed-form solution, the du^2 split on a hand-made command, and with the plant FMU the
Stribeck band held on exact states."""
from __future__ import annotations

import numpy as np
import pytest

from l1_pneumatic_cosim.loop.paper_values import TARGET_MEAN_ABS_E
from l1_pneumatic_cosim.study import friction_damping as fd
from model_loops import LINEAR_MODEL, law_on_its_model, soft_start_closed_form


def test_gains_expand_the_poles():
    k2, k1, k0 = fd.gains((600.0, 30.0, 30.0))
    # (s + 600)(s + 30)^2 = s^3 + 660 s^2 + (36000 + 900) s + 540000
    assert (k2, k1, k0) == pytest.approx((660.0, 36900.0, 540000.0))


def test_soft_start_step_follows_the_closed_form():
    p, h, eps0 = 3.0, 1e-3, np.array([0.002, 0.0314, -0.05])
    E, eps = fd.soft_start_step(h, p), eps0.copy()
    for _ in range(2000):
        eps = E @ eps
    assert eps[0] == pytest.approx(soft_start_closed_form(eps0, 2.0, p), rel=1e-9, abs=1e-15)


def _law_on_its_model(h: float, stop: float, model: fd.ForceModel, w=0.4 * np.pi, law=None, feedthrough=False):
    """The law (default: on exact v and a) in the loop with the model it inverts (model_loops)."""
    return law_on_its_model(fd.DampingLaw(model, h=h) if law is None else law, h, stop, model, w=w,
                            feedthrough=feedthrough)


def test_on_its_model_the_piston_follows_the_soft_started_reference():
    """Without friction and load the error to y_c is zero from rest on: y = y_ref - eps(t), the soft
    start's closed form (up to the sampling, which vanishes with the step)."""
    model = LINEAR_MODEL
    w = 0.4 * np.pi
    eps0 = (0.0, 0.05 * w, 0.0)
    gaps = []
    for h in (1e-3, 2.5e-4):
        t, y, y_ref = _law_on_its_model(h, 2.0, model, w=w)
        expected = y_ref - soft_start_closed_form(eps0, t, fd.SOFT_START)
        gaps.append(float(np.max(np.abs(y - expected))))
    assert gaps[0] < 2e-5 and gaps[1] < gaps[0] / 3, gaps        # first order in the step


class _Seeing(fd.DampingLaw):
    """The damping law that keeps the v and a it used and the plant's at each sample."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.seen = []

    def states(self, inputs):
        v, a = super().states(inputs)
        self.seen.append((v - inputs["v"], a - inputs["a"]))
        return v, a


@pytest.mark.parametrize("feedthrough", [False, True])
def test_on_its_model_the_observer_follows_the_plant_with_the_command_it_gets(feedthrough):
    """With y exact and no friction the bench observer's model is the plant's but for holding its input
    q over a sample: after 1 s its v and a are the plant's to 1e-6 m/s and 1e-4 m/s^2, whether u is
    the law's state (the plant gets it one step after it is computed) or fed through. Predicting with
    the other timing's command misses the a bound (1.6e-4 without feedthrough)."""
    model = LINEAR_MODEL
    law = _Seeing(model, obs_w0=100.0, h=1e-3, feedthrough=feedthrough)
    t, _, _ = _law_on_its_model(1e-3, 3.0, model, law=law, feedthrough=feedthrough)
    dv, da = np.abs(np.array(law.seen)[t >= 1.0]).max(axis=0)
    assert dv < 1e-6 and da < 1e-4, (dv, da)


def test_du2_phases_splits_a_command_by_where_it_falls():
    h = 1e-3
    t = np.arange(0, 6 + h / 2, h)
    w = 0.4 * np.pi
    y_ref_d = 0.05 * w * np.cos(w * t)              # turns at 1.25, 3.75 s; below 22.4 mm/s near them
    u = np.zeros_like(t)
    jumps = {0.5: 1.0, 1.3: 2.0, 2.5: 3.0, 3.5: 4.0}  # start, reversal, sliding (62 mm/s), band (19 mm/s)
    for at, size in jumps.items():
        u[t >= at] += size
    speed_at = {at: abs(0.05 * w * np.cos(w * at)) for at in jumps}
    assert speed_at[3.5] < 0.0224 < speed_at[2.5] and 3.5 < 3.75 - fd.REVERSAL_WINDOW[0]
    ph = fd.du2_phases(t, u, y_ref_d, v_stable=0.0224)
    assert ph == pytest.approx({"start": 1.0, "reversals": 4.0, "sliding": 9.0, "band": 16.0,
                                "budget": 0.05 ** 2 * (t.size - 1)})


def test_the_valve_and_reference_times():
    model = fd.ForceModel(M=17.0, b_v=150.0, G=500.0, K=22000.0)
    assert fd.valve_swing_time(model) == pytest.approx(2 * 150.0 / (500.0 * 10.0))
    assert fd.reference_stuck_time("0.2pi", 1e-3) == pytest.approx(2e-3 / (0.05 * (0.2 * np.pi) ** 2))


def test_with_exact_states_the_law_holds_the_stribeck_band(fmu_dir):
    """On the plant FMU with dry friction, exact v and a, 5 s at 0.2π: the band where sliding is
    unstable (away from the reversals) costs almost no du^2, and the piston stays within 0.05 mm of
    the soft-started reference on average (a law whose k2 is below the 252 1/s the friction takes off it hunts
    there: poles 100/30/30 spend hundreds of V^2 in that band)."""
    from l1_pneumatic_cosim.loop import Scenario
    from l1_pneumatic_cosim.study.friction_stops import stable_sliding_speed
    from l1_pneumatic_cosim.study.loops import run_loop
    from l1_pneumatic_cosim.study.robustness import FRICTION
    scenario = Scenario(trajectory="0.2pi", sensing="exact", stop=5.0)
    model = fd.ForceModel(M=17.0, b_v=150.0, G=481.0, K=22100.0)
    law = fd.DampingLaw(model, h=scenario.step)
    r = run_loop(scenario, fmu_dir / "PneumaticActuator.fmu", dict(FRICTION), controller=law)
    t = r["t"]
    ph = fd.du2_phases(t, r["u"], scenario.signals()["y_ref_d"](t), stable_sliding_speed(dict(FRICTION), 150.0))
    y_c = r["y_ref"] - soft_start_closed_form((0.0, 0.05 * 0.2 * np.pi, 0.0), t, fd.SOFT_START)
    assert ph["band"] < 0.5 and np.mean(np.abs(y_c - r["y"])[t >= 1.0]) < 5e-5, ph


def _simulated_du_rms(q: fd.LQGLoop, steps: int, seed: int = 1) -> float:
    """lqg_loop's closed loop stepped with drawn noise, as its docstring writes it (the bound's
    Lyapunov equation not used)."""
    rng = np.random.default_rng(seed)
    n = q.A.shape[0]
    x, pred = np.zeros(n), np.zeros(n)
    w_sd, v_sd = np.sqrt(np.diag(q.W)), np.sqrt(np.diag(q.V))
    du2 = 0.0
    for k in range(steps):
        z = q.C @ x + v_sd * rng.standard_normal(v_sd.size)
        est = pred + q.L @ (z - q.C @ pred)
        du = -(q.gain @ est)
        x = q.A @ x + q.B @ du + w_sd * rng.standard_normal(n)
        pred = q.A @ est + q.B @ du
        if k >= steps // 10:
            du2 += float(du[0]) ** 2
    return float(np.sqrt(du2 / (steps - steps // 10)))


def test_the_stabilization_bound_is_its_loop_s_stationary_du_rms():
    model = fd.ForceModel(M=17.0, b_v=150.0, G=481.0, K=22100.0)
    for slope in (4000.0, 1500.0):
        bound = fd.stabilization_bound(model, slope)["du_rms"]
        assert _simulated_du_rms(fd.lqg_loop(model, slope), 30_000) == pytest.approx(bound, rel=0.05)


def test_the_stabilization_bound_grows_with_the_slope_and_the_sensors_noise():
    model = fd.ForceModel(M=17.0, b_v=150.0, G=481.0, K=22100.0)
    slopes = [0.0, 1000.0, 2000.0, 3000.0, 4289.0]
    bounds = [fd.stabilization_bound(model, s)["du_rms"] for s in slopes]
    assert all(a < b for a, b in zip(bounds, bounds[1:])), bounds
    finer = fd.stabilization_bound(model, 4289.0, y_noise=fd.Y_NOISE / 10)["du_rms"]
    assert finer < bounds[-1] / 3
    # the law needs the branch's instability to be held: with the slope it is unstable open loop
    q = fd.lqg_loop(model, 4289.0)
    assert np.max(np.abs(np.linalg.eigvals(q.A))) > 1.0 > np.max(np.abs(np.linalg.eigvals(q.A - q.B @ q.gain)))


def test_the_t4_clause_names_where_the_law_is_on_target(monkeypatch):
    on = {"finite": True, "mean_abs_e": 1e-5, "du_rms_all": 0.01, "sat_after_1s": 0.0}
    off = {**on, "du_rms_all": 0.2}
    runs = {(i, t): dict(off) for i in range(len(fd.ROWS)) for t in ("0.2pi", "0.4pi")}
    exact_friction = next(i for i, r in enumerate(fd.ROWS) if r[3] == "exact" and r[4])
    exact_plain = next(i for i, r in enumerate(fd.ROWS) if r[3] == "exact" and not r[4])
    runs[(exact_friction, "0.2pi")] = dict(on)
    runs[(exact_plain, "0.4pi")] = dict(on)            # without friction: not counted
    monkeypatch.setattr(fd, "damping_table", lambda: ([], runs))
    assert fd.damping_t4_clause().endswith("on the plant's exact states at 0.2π, and from bench signals at neither "
                                           "(searched for dry friction, x4.00 / x4.00)")
    bench = next(i for i, r in enumerate(fd.ROWS) if r[3] == "bench" and r[4])
    runs[(bench, "0.4pi")] = dict(on)
    runs[(fd.SEARCHED_ROW, "0.2pi")] = {**on, "mean_abs_e": 5.0e-4}        # 5e-4 / 4.2e-4 m
    assert fd.damping_t4_clause().endswith("exact states at 0.2π, and from bench signals at 0.4π "
                                           "(searched for dry friction, x1.19 / x4.00)")


def test_the_search_finds_the_minimum_of_a_known_landscape(monkeypatch):
    """search() on a stand-in for the runs whose badness is a bowl in log(p1, p2, obs_w0) with its
    minimum 0.8 at p1 300, p2 = p3 20, obs_w0 60 (each trajectory's half of it): it is found, and
    the law it names has p3 = p2."""
    best = np.log([300.0, 20.0, 60.0])
    seen = []

    def bowl(poles, obs_w0, sensing, friction, trajectory, feedthrough=False):
        seen.append((poles, sensing, friction and not feedthrough))
        d = np.log([poles[0], poles[1], obs_w0]) - best
        scale = {"0.2pi": 1.0, "0.4pi": 0.5}[trajectory]
        e = TARGET_MEAN_ABS_E[trajectory] * (0.8 + scale * float(d @ d))
        return {"finite": True, "mean_abs_e": e, "du_rms_all": 0.01, "sat_after_1s": 0.0}
    monkeypatch.setattr(fd, "run_law", bowl)
    found = fd.search(evaluations=400)
    assert found["badness"] == pytest.approx(0.8, abs=1e-3)
    assert found["poles"][0] == pytest.approx(300.0, rel=0.05) and found["obs_w0"] == pytest.approx(60.0, rel=0.05)
    assert found["poles"][1] == found["poles"][2] == pytest.approx(20.0, rel=0.05)
    assert all(p[1] == p[2] and s == "bench" and f for p, s, f in seen)


def _inputs(k: int, rng) -> dict:
    """Made-up inputs of sample k: a reference, and exact y, v, a drawn at random."""
    return {"y_ref": 0.01 * k, "y_ref_d": 0.02, "y_ref_dd": 0.0, "y_ref_ddd": 0.0, "y": rng.normal(0.0, 1e-3),
            "v": rng.normal(0.0, 0.02), "a": rng.normal(0.0, 0.5)}


def test_a_delay_gives_the_law_the_exact_states_of_samples_before():
    """The law `delay` samples late computes, at each sample, what the law on time computes when given
    that sample's reference and y with v and a from `delay` samples before (the first sample's until
    there are that many)."""
    model = fd.ForceModel(M=17.0, b_v=150.0, G=481.0, K=22100.0)
    rng = np.random.default_rng(4)
    samples = [_inputs(k, rng) for k in range(12)]
    for delay in (1, 2):
        late, on_time = fd.DampingLaw(model, delay=delay, u_max=1e9), fd.DampingLaw(model, u_max=1e9)
        for k, inputs in enumerate(samples):
            old = samples[max(k - delay, 0)]
            late.do_step(1e-3, inputs)
            on_time.do_step(1e-3, {**inputs, "v": old["v"], "a": old["a"]})
            assert late.u == on_time.u
    with pytest.raises(ValueError):
        fd.DampingLaw(model, obs_w0=100.0, delay=1)         # the observer's estimates are not delayed
    with pytest.raises(ValueError):
        fd.DampingLaw(model, delay=-1)


def test_the_friction_loop_takes_the_plant_settings_it_is_given(fmu_dir):
    """friction_loop's plant settings come after the sensing's: with a 0.1 mm encoder the law measures
    y on that grid; without them, on the bench's 1 µm grid, most samples off the 0.1 mm one."""
    from l1_pneumatic_cosim.loop import Scenario
    from l1_pneumatic_cosim.study.friction_oracle import friction_loop

    class Recorder:
        def __init__(self):
            self.u, self.y = 0.0, []

        def do_step(self, h, inputs):
            self.y.append(inputs["y"])
            self.u = 5.0                               # the piston moves through many steps of 0.1 mm
    scenario = Scenario(trajectory="0.2pi", sensing="bench", stop=0.3)
    measured = {}
    for resolution, plant in ((1e-4, {"y_resolution": 1e-4}), (1e-6, None)):
        law = Recorder()
        friction_loop(scenario, law, friction=False, plant=plant)
        y = measured[resolution] = np.asarray(law.y)
        assert np.allclose(y, np.round(y / resolution) * resolution, rtol=0, atol=1e-12)
    assert len(set(np.round(measured[1e-4] / 1e-4))) > 10
    off_grid = np.abs(measured[1e-6] - np.round(measured[1e-6] / 1e-4) * 1e-4) > 1e-9
    assert np.mean(off_grid) > 0.5


def test_the_delayed_search_finds_the_minimum_of_a_known_landscape(monkeypatch):
    """search_delayed() on a stand-in for the runs whose badness is a bowl in log(p1, p2) with its
    minimum 1.05 at p1 450, p2 = p3 7: found, and every run it asks for is the exact-state law one
    sample late at its trajectory, with dry friction."""
    best = np.log([450.0, 7.0])
    seen = []

    def bowl(poles, obs_w0, sensing, friction, trajectory, delay=0, plant=None):
        seen.append((poles, obs_w0, sensing, friction, trajectory, delay))
        d = np.log(poles[:2]) - best
        return {"finite": True, "mean_abs_e": TARGET_MEAN_ABS_E[trajectory] * (1.05 + float(d @ d)),
                "du_rms_all": 0.01, "sat_after_1s": 0.0}
    monkeypatch.setattr(fd, "run_law", bowl)
    found = fd.search_delayed(evaluations=300)
    assert found["badness"] == pytest.approx(1.05, abs=1e-3) and found["delay"] == 1
    assert found["poles"][0] == pytest.approx(450.0, rel=0.05)
    assert found["poles"][1] == found["poles"][2] == pytest.approx(7.0, rel=0.05)
    assert all(p[1] == p[2] and w is None and s == "exact" and f and t == fd.DELAYED_TRAJECTORY and d == 1
               for p, w, s, f, t, d in seen)


@pytest.mark.parametrize("feedthrough", [False, True])
def test_the_loop_applies_a_fed_through_command_at_its_own_sample(fmu_dir, feedthrough):
    """A Python controller whose u is the reference it was given: as a state, the plant gets y_ref of
    the sample before (u_k = y_ref(t_k-1), 0 at the start); fed through, that of its own sample."""
    from l1_pneumatic_cosim.loop import Scenario
    from l1_pneumatic_cosim.study.loops import run_loop

    class Echo:
        u = 0.0

        def do_step(self, h, inputs):
            self.u = inputs["y_ref"]
    scenario = Scenario(trajectory="0.2pi", sensing="bench", stop=0.05)
    r = run_loop(scenario, fmu_dir / "PneumaticActuator.fmu", {}, controller=Echo(), feedthrough=feedthrough)
    want = r["y_ref"] if feedthrough else np.concatenate([[0.0], r["y_ref"][:-1]])
    assert np.array_equal(r["u"], want) and np.any(r["u"] != 0.0)
    with pytest.raises(ValueError, match="feedthrough"):
        run_loop(scenario, fmu_dir / "PneumaticActuator.fmu", {}, controller_fmu=fmu_dir / "PIDController.fmu",
                 feedthrough=True)
