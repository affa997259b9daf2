"""The study probe of an LQG tracker (l1_pneumatic_cosim.study.lqg_tracker): its noise levels and
per-plant model against closed forms, the law on the model it is designed on against the soft
start's closed-form solution (with a constant load it was not told of), its scheduled designs
stable on their branch, the search on a known landscape, with the plant FMU the nominal run; the
estimated model: its mapping from the readings, its rising weight, and its convergence on a linear
plant of known gains."""
from __future__ import annotations

import numpy as np
import pytest

from l1_pneumatic_cosim.loop.paper_values import TARGET_DU_RMS, TARGET_MEAN_ABS_E
from l1_pneumatic_cosim.study import friction_damping as fd
from l1_pneumatic_cosim.study import lqg_tracker as lt
from l1_pneumatic_cosim.study.bench_sensing import stribeck_damping
from l1_pneumatic_cosim.study.robustness import FRICTION_CASE, cases
from model_loops import LINEAR_MODEL, law_on_its_model, soft_start_closed_form


def test_the_position_noise_of_each_sensing():
    q = 1e-6 / np.sqrt(12.0)                          # a uniform quantisation error of 1 µm steps
    assert lt.position_noise("bench") == pytest.approx(q, rel=1e-12)
    assert lt.position_noise("noisy-bench") == pytest.approx(np.sqrt(q ** 2 + 4e-12), rel=1e-12)
    assert lt.position_noise("exact") == 0.0


def test_each_plant_s_model_takes_its_mass_and_scales_the_valve_gain_with_c_max():
    base = fd.ForceModel.fitted()
    m = lt.plant_model({"M": 34.0, "C_max": 6e-9})
    assert (m.M, m.G, m.K, m.b_v) == pytest.approx((34.0, 0.6 * base.G, base.K, base.b_v))
    assert lt.plant_model(None) == base
    corner = next(c for c in cases() if c.grid == (8.5, 1.4e-8))
    assert lt.gain_ratio(corner) == pytest.approx(2.8)
    assert lt.gain_ratio(next(c for c in cases() if c.name == FRICTION_CASE)) is None


def _tracker_on_its_model(model: fd.ForceModel, load: float, stop: float = 4.0, h: float = 1e-3):
    """The tracker (no sensor noise but the filter's own assumption) in the loop with the model it is
    designed on plus a constant load (model_loops); returns t, y and y_c, the soft-started reference
    in closed form."""
    amplitude, w = 0.05, 0.4 * np.pi
    t, y, y_ref = law_on_its_model(lt.LQGTracker(model, h, y_noise=fd.Y_NOISE), h, stop, model, amplitude, w,
                                   load=load)
    eps0 = (0.0, amplitude * w, 0.0)                  # y_ref(0) - y(0), y_ref'(0), y_ref''(0)
    return t, y, y_ref - soft_start_closed_form(eps0, t, fd.SOFT_START)


@pytest.mark.parametrize("load", [0.0, 80.0])
def test_on_its_model_the_tracker_follows_the_soft_started_reference(load):
    """On the model it is designed on the tracker's error to y_c stays below 1 µm after 2 s, with a
    constant load it was not told of too (the net-force state takes it: no offset). A law that
    inverted the model with a wrong sign of its feed-forward, or without the load's state, misses
    this by far."""
    model = LINEAR_MODEL
    t, y, y_c = _tracker_on_its_model(model, load)
    late = t >= 2.0
    assert np.max(np.abs(y - y_c)[late]) < 1e-6, np.max(np.abs(y - y_c)[late])
    assert abs(np.mean((y - y_c)[late])) < 2e-7


def test_every_scheduled_design_holds_its_branch():
    """Each design of the scheduled law, on the branch linearised at its slope (open loop unstable at
    the steep end), is a stable closed loop with its filter: stabilization_bound refuses an unstable one."""
    model = fd.ForceModel.fitted()
    slopes = np.linspace(0.0, 4289.0, 5)
    for s in slopes:
        bound = fd.stabilization_bound(model, float(s), force_sensor=False, y_noise=fd.Y_NOISE, **lt.TUNING)
        assert np.isfinite(bound["du_rms"])
    q = fd.lqg_loop(model, 4289.0, force_sensor=False, **lt.TUNING)
    assert np.max(np.abs(np.linalg.eigvals(q.A))) > 1.0


def test_the_scheduled_law_interpolates_its_designs_at_the_reference_s_speed():
    law = lt.LQGTracker(fd.ForceModel.fitted(), 1e-3, fd.Y_NOISE, scheduled=True)
    A0, g0, L0 = law._design(0.0)                     # no slope at rest: the first design
    assert np.array_equal(A0, law.A[0]) and np.array_equal(g0, law.gain[0]) and np.array_equal(L0, law.L[0])
    v = 0.01 / np.sqrt(2.0)                           # the branch's steepest: the last design
    _, g_last, _ = law._design(v)
    assert g_last == pytest.approx(law.gain[-1], rel=1e-9)
    s_mid = (law.slopes[3] + law.slopes[4]) / 2
    speed = next(x for x in np.linspace(1e-4, v, 200_001) if stribeck_damping(dict(fd.FRICTION_PARAMS), x) >= s_mid)
    _, g_mid, _ = law._design(speed)
    assert g_mid == pytest.approx((law.gain[3] + law.gain[4]) / 2, rel=1e-3)
    assert not np.allclose(law.gain[3], law.gain[4])


def test_the_search_sorts_its_grid_by_the_worse_trajectory(monkeypatch):
    """On a known landscape (badness from the tuning itself) the search puts the minimum first."""
    def fake(case_name, trajectory, sensing="bench", model="fixed", tuning=lt.TUNING, scheduled=False):
        w, (_, v, force) = tuning["position_weight"], tuning["process_noise"]
        score = abs(np.log10(w) + 7) + abs(v - 0.3) + abs(force - 1.0) + (0.5 if trajectory == "0.2pi" else 0.0)
        return {"finite": True, "sat_after_1s": 0.0, "mean_abs_e": score * TARGET_MEAN_ABS_E[trajectory],
                "du_rms_all": 0.0}
    monkeypatch.setattr(lt, "run", fake)
    found = lt.search()
    assert len(found) == 27
    assert found[0][1] == {"position_weight": 1e-7, "process_noise": (1e-3, 0.3, 1.0)}
    assert found[0][0] == pytest.approx(0.5)
    assert [b for b, _ in found] == sorted(b for b, _ in found)


def test_on_the_nominal_plant_the_tracker_is_on_target(fmu_dir, monkeypatch):
    """With the plant FMU and the bench's sensors, on the plant its model was fitted on."""
    from l1_pneumatic_cosim.fmu import store
    monkeypatch.setattr(store, "ensure_fmus", lambda names: {store.PLANT: fmu_dir / "PneumaticActuator.fmu"})
    lt._run.cache_clear()
    try:
        m = lt.run("nominal", "0.4pi")
    finally:
        lt._run.cache_clear()
    assert m["finite"] and m["sat_after_1s"] == 0.0
    assert m["mean_abs_e"] < TARGET_MEAN_ABS_E["0.4pi"] / 3 and m["du_rms_all"] < TARGET_DU_RMS / 2, m


NOMINAL_READINGS = (0.02, 30.0)


def _estimated(model=None, **options):
    model = LINEAR_MODEL if model is None else model
    return lt.EstimatedModelTracker(model, 1e-3, fd.Y_NOISE, NOMINAL_READINGS, options=options)


def test_the_estimated_model_follows_the_readings_within_its_bounds():
    """G = G_n r_vel and M = m_s + (M_n - m_s) r_vel / r_hf (m_s = K / w^2 at the dither's w), the
    first reading taken whole, later ones low-passed, each ratio clamped; the design is lqg_loop's
    for that model."""
    law = _estimated()
    o = law.o
    w = 2 * np.pi / (64 * 1e-3)
    assert law.spring_mass() == pytest.approx(22000.0 / w ** 2)
    law.samples = int((o["hold"] + o["ramp"]) / 1e-3)            # the weight risen to the tuned one
    law.estimator.gain_vel, law.estimator.gain_hf = 0.6 * 0.02, 0.3 * 30.0
    law._redesign()
    m_s = law.spring_mass()
    M = m_s + (17.0 - m_s) * 0.6 / 0.3
    assert (law.model.G, law.model.M) == pytest.approx((0.6 * 480.0, M), rel=1e-12)
    q = fd.lqg_loop(law.model, 0.0, 1e-3, y_noise=fd.Y_NOISE, force_sensor=False, **lt.TUNING)
    assert np.allclose(law.gain[0], q.gain[0], rtol=1e-12) and np.allclose(law.L[0], q.L, rtol=1e-12)
    law.estimator.gain_vel = 1.0 * 0.02                           # r_vel 1: G moves a step towards G_n
    law._redesign()
    step = 1 - np.exp(-o["redesign"] * 1e-3 / o["model_tau"])
    assert law.model.G == pytest.approx(480.0 * (0.6 + step * 0.4), rel=1e-12)
    far = _estimated()
    far.samples = law.samples
    far.estimator.gain_vel, far.estimator.gain_hf = 10 * 0.02, 100 * 30.0   # out of both bounds
    far._redesign()
    assert (far.model.G / 480.0, far.model.M / 17.0) == pytest.approx((o["G_bounds"][1], o["M_bounds"][0]))


def test_the_estimated_model_s_weight_rises_from_the_soft_design():
    """At the hold's end the design is the soft one, half the ramp later the geometric mean weight,
    after the ramp the tuned one."""
    for rise, weight in ((0.0, lt.ESTIMATED["start_weight"]),
                         (0.5, np.sqrt(lt.ESTIMATED["start_weight"] * lt.TUNING["position_weight"])),
                         (1.0, lt.TUNING["position_weight"])):
        law = _estimated()
        law.samples = int(round((law.o["hold"] + rise * law.o["ramp"]) / 1e-3))
        law.estimator.gain_vel, law.estimator.gain_hf = NOMINAL_READINGS
        law._redesign()
        q = fd.lqg_loop(law.model, 0.0, 1e-3, y_noise=fd.Y_NOISE, force_sensor=False,
                        **{**lt.TUNING, "position_weight": weight})
        assert np.allclose(law.gain[0], q.gain[0], rtol=1e-9), rise


@pytest.mark.slow
def test_on_a_linear_plant_the_estimated_model_converges_to_the_plant_s():
    """Calibrated on a linear plant (its readings with the model held), the tracker on one with its
    valve gain x0.6 and its mass x2 finds both within 2 % in 5 s (the plants simulated exactly apart
    from the tracker: model_loops), and tracks it."""
    nominal = LINEAR_MODEL
    held = lt.EstimatedModelTracker.calibration(nominal, 1e-3, fd.Y_NOISE)
    law_on_its_model(held, 1e-3, 5.0, nominal)
    readings = np.mean(np.asarray(held.readings)[3000:], axis=0)
    plant = fd.ForceModel(M=34.0, b_v=150.0, G=0.6 * 480.0, K=22000.0)
    law = lt.EstimatedModelTracker(nominal, 1e-3, fd.Y_NOISE, tuple(readings))
    t, y, y_ref = law_on_its_model(law, 1e-3, 5.0, plant)
    assert law.ratios == pytest.approx((0.6, 2.0), rel=0.02), law.ratios
    assert np.mean(np.abs(y - y_ref)[t >= 4.0]) < 2e-5
