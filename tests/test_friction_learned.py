"""The Coulomb level learned from bench signals (study.friction_learned): the recursive least squares on
residuals whose answer is known (closed forms), its projection and forgetting, the compensation's
slope against the curve's finite differences, and, in the loop with the plant FMU, the level it
learns against the plant's F_c."""
import math

import numpy as np
import pytest

from l1_pneumatic_cosim.controller import L1Params
from l1_pneumatic_cosim.study.friction_learned import (CoulombLearner, LearnedCoulombL1, LearnerParams,
                                                       coulomb_slope, estimate_stats, learned_run, stribeck_fit)
from l1_pneumatic_cosim.study.friction_oracle import friction_params, oracle_run

TS = 1e-3


def _velocity(t):
    # a reference-like motion, 50 mm at 0.4 pi rad/s: it reverses every 2.5 s
    return 0.05 * 0.4 * math.pi * np.cos(0.4 * math.pi * t)


def _learn(learner, residual, seconds):
    t = np.arange(int(round(seconds / TS))) * TS
    v = _velocity(t)
    return np.array([learner.update(residual(tk, vk), vk) for tk, vk in zip(t, v)]), t


def test_learner_recovers_the_coulomb_level_from_exact_residuals():
    p = LearnerParams()
    F, _ = _learn(CoulombLearner(p), lambda t, v: 100.0 * math.tanh(v / p.v_w), 6.0)
    assert F[-1] == pytest.approx(100.0, rel=1e-6)


def test_learner_with_the_offset_separates_a_constant_load_from_the_level():
    # the offset takes a constant remainder, F_c what changes sign with v: after the first reversal both are known
    p = LearnerParams(offset=True)
    learner = CoulombLearner(p)
    _learn(learner, lambda t, v: 100.0 * math.tanh(v / p.v_w) + 37.0, 6.0)
    assert learner.theta == pytest.approx([100.0, 37.0], rel=1e-6)


def test_learner_without_the_offset_is_biased_by_an_unmodelled_constant_load_only_while_v_keeps_its_sign():
    # over whole reversal cycles a constant load averages out of the tanh regressor: the level stays near F_c
    p = LearnerParams()
    F, t = _learn(CoulombLearner(p), lambda t, v: 100.0 * math.tanh(v / p.v_w) + 37.0, 20.0)
    assert abs(F[-1] - 100.0) < 37.0 * 0.2


def test_learner_projects_the_level_onto_its_bounds():
    p = LearnerParams(F_max=250.0)
    low, _ = _learn(CoulombLearner(p), lambda t, v: -50.0 * math.tanh(v / p.v_w), 3.0)
    high, _ = _learn(CoulombLearner(p), lambda t, v: 400.0 * math.tanh(v / p.v_w), 3.0)
    assert low.min() == 0.0 and low.max() == 0.0
    assert high.max() == 250.0 and high[-1] == 250.0


def test_learner_follows_a_change_of_the_level_as_exponentially_weighted_least_squares():
    # RLS with forgetting is the least squares with weights forgetting^(N - k) (and the prior 1/P0,
    # discounted alike): after a change of the level it is their weighted mean, in closed form
    p = LearnerParams()          # 10 s of memory
    level = lambda t: 100.0 if t < 10.0 else 150.0
    F, t = _learn(CoulombLearner(p), lambda t, v: level(t) * math.tanh(v / p.v_w), 40.0)
    phi = np.tanh(_velocity(t) / p.v_w)
    r = np.where(t < 10.0, 100.0, 150.0) * phi
    for n in (len(t) // 3, len(t) // 2, len(t)):
        w = p.forgetting ** (n - 1 - np.arange(n))
        closed = np.sum(w * phi[:n] * r[:n]) / (np.sum(w * phi[:n] ** 2) + p.forgetting ** n / p.P0)
        assert F[n - 1] == pytest.approx(closed, rel=1e-9)
    assert 140.0 < F[-1] < 150.0          # 30 s after the change: the old level's share is about e^-3


@pytest.mark.parametrize("v", [-0.02, -2e-3, -3e-4, 0.0, 5e-4, 1.9e-3, 0.01])
def test_coulomb_slope_is_the_derivative_of_the_learned_curve(v):
    dv, v_w = 1e-9, 2e-3
    numeric = (100.0 * math.tanh((v + dv) / v_w) - 100.0 * math.tanh((v - dv) / v_w)) / (2 * dv)
    assert coulomb_slope(100.0, v, v_w) == pytest.approx(numeric, rel=1e-5, abs=1e-3)


def test_learned_law_refuses_unknown_sources_and_exact_sensing():
    with pytest.raises(ValueError, match="unknown source"):
        LearnedCoulombL1(L1Params(), source="plant")
    with pytest.raises(ValueError, match="sensing must be 1"):
        LearnedCoulombL1(L1Params(variant=4, sensing=0))


@pytest.mark.slow
def test_in_the_loop_the_level_learned_with_the_load_measured_is_the_plants_and_changes_nothing():
    # l1-bench on the dry-friction plant, bench sensing, 0.4 pi: the residual of the force balance carries
    # the plant's F_c; learning alone leaves the command as the uncompensated run's
    run = learned_run("l1-bench", "0.4pi", True)
    stats = estimate_stats(run)
    assert stats["worst_rel"] < 0.10, stats
    assert run["du_rms_all"] == oracle_run("l1-bench", "0.4pi")["du_rms_all"]
    assert run["mean_abs_e"] == oracle_run("l1-bench", "0.4pi")["mean_abs_e"]
    # the same residual fitted in one batch with the Stribeck term gives F_c too (the level is well carried)
    assert stribeck_fit(run)["F_c"] == pytest.approx(friction_params().F_c, rel=0.10)
    # the kept velocity is the plant's at the start of each step: integrated, it is the true position's
    # travel to well within the 1.5e-4 m that a one-sample shift gives; learning alone compensates nothing
    from scipy.integrate import cumulative_trapezoid
    travel = cumulative_trapezoid(run["v"], run["t"], initial=0.0)
    assert np.max(np.abs(travel - (run["y"] - run["y"][0]))) < 1e-5
    assert not np.any(run["u_ff"])


def _made_up_runs(F_known: float, F_unknown: float, compensated_du: float) -> tuple[dict, dict]:
    """Runs of every row of learned_table with F_c_hat constant at F_known / F_unknown, and
    residuals of the plant's own curve (F_c 100 N, F_s 150 N) on a reference-like velocity."""
    from l1_pneumatic_cosim.study.friction_learned import BENCH_LAWS, cases
    par = friction_params()
    t = np.arange(15000) * TS
    v = _velocity(t)
    s = np.tanh(v / 2e-3)
    residual = par.F_c * s + (par.F_s - par.F_c) * np.exp(-(v / par.v_s) ** 2) * s
    runs = {}
    for law, known, source in cases():
        for traj in ("0.2pi", "0.4pi"):
            du = 0.2 if source is None else compensated_du
            runs[(law, known, source, traj)] = {
                "finite": True, "mean_abs_e": 1e-4, "du_rms_all": du, "sat_after_1s": 0.0, "t": t,
                "F_c": np.full(t.size, F_known if known else F_unknown), "v_hat": v, "residual": residual}
    uncompensated = {(law, traj): {"mean_abs_e": 1e-4, "du_rms_all": 0.2} for law in BENCH_LAWS for traj in ("0.2pi", "0.4pi")}
    return runs, uncompensated


def test_stribeck_fit_recovers_both_levels_from_the_plants_own_curve():
    runs, _ = _made_up_runs(100.0, 100.0, 0.5)
    fit = stribeck_fit(next(iter(runs.values())))
    assert fit["F_c"] == pytest.approx(100.0, rel=1e-9) and fit["dF"] == pytest.approx(50.0, rel=1e-9)


def test_learned_note_reads_the_estimates_errors_and_the_verdict_from_the_runs():
    from l1_pneumatic_cosim.study.friction_learned import learned_note
    runs, unc = _made_up_runs(104.0, 250.0, 0.5)
    note = learned_note(runs, unc)
    assert "stays within 4 %" in note and "off by up to 150 %" in note
    assert "its rows equal the uncompensated runs" in note
    assert "F_c 100 N and F_s - F_c 50 N at 0.2pi" in note
    assert "0.200 -> 0.500 V (observer)" in note and "no row is on target" in note
    # a compensated row on target: the verdict turns
    runs, unc = _made_up_runs(104.0, 250.0, 0.03)
    assert "some row is on target" in learned_note(runs, unc)


def test_sign_changes_count_zero_crossings_and_skip_rests_at_zero():
    from l1_pneumatic_cosim.study.friction_learned import sign_change_indices, sign_changes
    t = np.arange(10000) * TS
    # 3 Hz over 10 s from a phase of 0.1 rad: a zero crossing every half period, 60 in all
    assert sign_changes(np.sin(2 * math.pi * 3.0 * t + 0.1)) == 60
    # resting at exactly 0 between two positive parts is no change; then one to negative
    x = np.array([1.0, 0.5, 0.0, 0.0, 0.2, 0.0, -0.3, -1.0])
    assert sign_changes(x) == 1 and sign_change_indices(x).tolist() == [6]


def test_largest_swing_is_the_range_within_the_window():
    from l1_pneumatic_cosim.study.friction_learned import largest_swing
    step = np.r_[np.zeros(50), np.full(50, 200.0)]
    assert largest_swing(step, 10) == 200.0
    ramp = 3.0 * np.arange(100)                  # 3 per sample: 30 within 10 samples
    assert largest_swing(ramp, 10) == pytest.approx(30.0)


def _reversal_runs(chatter: float):
    """A run per source, the load measured, at 0.4 pi: the plant's velocity the reference's (it
    reverses at 8.75 s), v_hat that velocity plus a 40 Hz chatter of the given amplitude."""
    t = np.arange(15000) * TS
    v = _velocity(t)
    v_hat = v + chatter * np.sin(2 * math.pi * 40.0 * t)
    base = {"t": t, "v": v, "v_hat": v_hat, "F_c": np.full(t.size, 100.0), "u": np.sin(t), "u_ff": 0.5 * np.sin(t)}
    return {("l1-bench", True, src, "0.4pi"): base for src in ("observer", "reference")}


@pytest.mark.slow
def test_learned_reversal_figure_counts_the_observers_extra_sign_changes(tmp_path):
    from matplotlib.image import imread

    from l1_pneumatic_cosim.study.friction_learned import learned_reversal_figure, reversal_note
    out = learned_reversal_figure(tmp_path / "rev.png", _reversal_runs(chatter=0.0))
    assert imread(tmp_path / "rev.png").shape[:2] == (840, 1650)
    assert out["t_rev"] == pytest.approx(8.75)
    obs, ref = out["observer"], out["reference"]
    assert obs["flips_plant"] == obs["flips_source"] == ref["flips_source"] == 1
    assert ref["t_flip_plant"][0] == pytest.approx(8.75, abs=TS)
    # the same velocity on both sources: only the smoothing velocity v_w (2 vs 10 mm/s) differs
    assert obs["swing_N"] > ref["swing_N"] > 0.0
    # v_hat chattering 40 Hz by 5 mm/s around a velocity that passes zero at 0.079 m/s^2: it crosses
    # zero twice a period while |v| < 5 mm/s, about 0.13 s around the reversal: ~10 changes
    chat = learned_reversal_figure(tmp_path / "rev2.png", _reversal_runs(chatter=5e-3))["observer"]
    assert 8 <= chat["flips_source"] <= 12 and chat["flips_plant"] == 1
    note = reversal_note({**out, "observer": chat})
    assert f"changes sign once and v_hat {chat['flips_source']} times" in note
    assert "changes sign at 8.751 s in that run" in note        # the first sample after the zero at 8.75 s
