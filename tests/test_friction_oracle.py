"""The friction oracle of the study (study.friction_oracle): the friction curve's slope against the
plant's own curve, the feed-forward it adds, the breakaway count on signals whose answer is
known, its uncompensated runs against the FMU's, and the compensation it feeds integrated against
the plant's friction force over a reversal."""
import numpy as np
import pytest

from l1_pneumatic_cosim.plant.model import friction_force
from l1_pneumatic_cosim.study.bench_sensing import measure
from l1_pneumatic_cosim.controller import L1FuzzyController, L1Params
from l1_pneumatic_cosim.loop.controllers import EXACT_REFERENCE
from l1_pneumatic_cosim.study.friction_oracle import (CompensatedL1, CompensatedLoop, breakaway_share, friction_params,
                                                      friction_slope, oracle_run)
from l1_pneumatic_cosim.study.loops import LOOP_INPUTS
from l1_pneumatic_cosim.study.robustness import FRICTION


@pytest.mark.parametrize("v", [-0.03, -0.007, -1.5e-3, -2e-4, 0.0, 3e-4, 1e-3, 0.005, 0.0071, 0.02, 0.1])
def test_friction_slope_is_the_derivative_of_the_plants_friction_curve(v):
    par = friction_params()
    dv = 1e-9            # central differences of plant.model.friction_force: error ~ dv^2 f'''
    numeric = (friction_force(v + dv, par) - friction_force(v - dv, par)) / (2 * dv)
    assert friction_slope(v, par) == pytest.approx(numeric, rel=1e-5, abs=1e-3)


def test_friction_slope_is_negative_on_the_stribeck_branch_and_steepest_at_rest():
    par = friction_params()
    # the tanh's slope at rest: (F_s) / v_t; on the Stribeck branch the level falls with |v|
    assert friction_slope(0.0, par) == pytest.approx(par.F_s / par.v_t)
    assert friction_slope(par.v_s / np.sqrt(2), par) < 0.0
    assert friction_slope(0.1, par) == pytest.approx(0.0, abs=1e-6)      # Coulomb level reached


def _inputs(**kw):
    base = dict(y_ref=0.01, y_ref_d=0.005, y_ref_dd=0.08, y_ref_ddd=0.0, y=0.0098, v=0.004, a=0.05,
                p_P=4e5, p_N=3e5)
    return {**base, **kw}


@pytest.mark.parametrize("source, velocity", [("plant", (0.003, 0.07)), ("reference", (0.005, 0.08))])
def test_the_compensation_adds_the_force_rate_over_the_gain_to_the_laws_command(source, velocity):
    # one step of the exact-state linear law, from the same state: the command differs by exactly
    # F_fric'(v) a / (M Omega), with v and a from the plant's states or from the reference
    par, params = friction_params(), L1Params(**{**EXACT_REFERENCE, "variant": 4})
    base = L1FuzzyController(params)
    comp = CompensatedL1(params, par, 800.0, source)
    comp.plant_state = (0.003, 0.07)
    inputs = _inputs()
    u_base = base.do_step(1e-3, *(inputs[n] for n in LOOP_INPUTS))
    u_comp = comp.do_step(1e-3, *(inputs[n] for n in LOOP_INPUTS))
    v, a = velocity
    assert u_comp == pytest.approx(u_base + friction_slope(v, par) * a / 800.0, rel=1e-12)


def test_the_compensation_is_clamped_and_its_loop_hands_it_the_plants_states():
    par, params = friction_params(), L1Params(**{**EXACT_REFERENCE, "variant": 4})
    loop = CompensatedLoop(CompensatedL1(params, par, 800.0, "plant"))
    loop.do_step(1e-3, _inputs(v=0.0, a=5.0))          # at rest, F_s / v_t = 1.5e5 N s/m times 5 m/s^2 / 800
    assert loop.ctrl.plant_state == (0.0, 5.0) and loop.u == params.u_max
    with pytest.raises(ValueError, match="unknown source"):
        CompensatedL1(params, par, 800.0, "observer")


def test_breakaway_share_counts_each_start_and_the_du_near_it():
    t = np.arange(3001) * 1e-3
    # at rest, then 10 mm/s from 1.0 s, rest from 2.0 s: one breakaway (|v| rising through 2 mm/s at 1.0 s)
    v = np.where((t > 1.0) & (t <= 2.0), 0.01, 0.0)
    y = np.concatenate([[0.0], np.cumsum(v[1:] * 1e-3)])
    u = np.zeros_like(t)
    u[1000:1006] = [0.0, 1.0, 0.0, 1.0, 0.0, 1.0]     # du of 1 V near the breakaway ...
    u[2500] = 0.5                                       # ... and 0.5 V far from it
    n, share = breakaway_share(t, y, u)
    assert n == 1
    assert share == pytest.approx(6 / (6 + 2 * 0.25))


@pytest.mark.slow
def test_the_uncompensated_oracle_run_is_the_fmus_run():
    # the Python reference in study.loops' loop against the FMU in the master: bit for bit
    mine = oracle_run("l1-v5", "0.4pi")
    fmu = measure("l1-v5", "0.4pi", "exact", plant=FRICTION)
    assert mine["mean_abs_e"] == fmu["mean_abs_e"] and mine["du_rms_all"] == fmu["du_rms_all"]
    assert mine["sat_after_1s"] == fmu["sat_after_1s"]


def _oracle_runs(bench_du: float) -> dict:
    """Made-up runs of every row of oracle_table: the exact-state laws on target at 0.2 pi only when
    compensated (du 0.04 V), 0.11 V at 0.4 pi with 7 breakaways; the bench laws at bench_du when
    compensated."""
    from l1_pneumatic_cosim.study.friction_oracle import LAWS, _compensations

    def run(du, e=1e-4):
        return {"finite": True, "mean_abs_e": e, "du_rms_all": du, "sat_after_1s": 0.0, "breakaways": 7,
                "breakaway_du2_share": 0.9}
    runs = {}
    for law, spec in LAWS.items():
        for gain, source in _compensations(law):
            for t in ("0.2pi", "0.4pi"):
                if spec[2] == "exact":
                    du = 0.06 if gain is None else (0.04 if t == "0.2pi" else 0.11)
                else:
                    du = 0.3 if gain is None else bench_du
                runs[(law, gain, source, t)] = run(du)
    return runs


def test_oracle_note_reads_the_target_per_trajectory_and_the_verdict_from_the_runs():
    from l1_pneumatic_cosim.study.friction_oracle import oracle_note
    fmu = {t: {"finite": True, "mean_abs_e": 3e-4, "du_rms_all": 0.35, "sat_after_1s": 0.0} for t in ("0.2pi", "0.4pi")}
    spread = {t: [dict(fmu[t], du_rms_all=0.37), dict(fmu[t], mean_abs_e=3.3e-4)] for t in fmu}
    note = oracle_note(_oracle_runs(0.5), fmu, spread)
    assert "span 3.00e-04-3.30e-04 m / 0.350-0.370 V at 0.2π" in note
    assert "0.060 -> 0.040 V" in note and "(on target); at 0.4pi" in note and note.count("(off target)") == 1
    assert "In the best 0.4pi run" in note and "90 % of sum(du^2)" in note and "once per reversal" in note
    assert "no bench law is on target" in note and "one learned from bench signals is measured below" in note
    # a bench law on target with the curve on both trajectories: the verdict turns
    assert "a learned one could be" in oracle_note(_oracle_runs(0.03), fmu, spread)


def test_told_the_observer_predicts_with_the_command_held_less_its_compensation():
    from l1_pneumatic_cosim.loop.controllers import BENCH_GAINS
    par = friction_params()
    params = L1Params(**{("lam" if k == "lambda" else k): v for k, v in BENCH_GAINS.items()})
    told = CompensatedL1(params, par, 800.0, "plant-told")
    states = [(0.003, 0.07), (0.004, 0.05)]
    for v, a in states:
        told.plant_state = (v, a)
        told.do_step(1e-3, *(_inputs()[n] for n in LOOP_INPUTS))
    # the compensation in the u held over the last sample is the first step's, from the first state
    assert told.u_ff_held == pytest.approx(friction_slope(0.003, par) * 0.07 / 800.0, rel=1e-12)
    assert told.u_ff == pytest.approx(friction_slope(0.004, par) * 0.05 / 800.0, rel=1e-12)
    q = told._observer_input(1.5, 4e5, 3e5)
    assert q == L1FuzzyController._observer_input(told, 1.5 - told.u_ff_held, 4e5, 3e5)
    plain = CompensatedL1(params, par, 800.0, "plant")
    plain.u_ff_held = told.u_ff_held
    assert plain._observer_input(1.5, 4e5, 3e5) == L1FuzzyController._observer_input(plain, 1.5, 4e5, 3e5)


def test_reversal_times_are_the_zeros_of_the_references_velocity():
    from l1_pneumatic_cosim.study.friction_oracle import reversal_times
    # y_r = A sin(0.4 pi t): cos(0.4 pi t) = 0 at t = 1.25 + 2.5 k, six of them before 15 s
    assert reversal_times("0.4pi") == pytest.approx([1.25, 3.75, 6.25, 8.75, 11.25, 13.75])
    assert reversal_times("0.2pi") == pytest.approx([2.5, 7.5, 12.5])


def test_largest_fall_looks_ahead_n_samples_only():
    from l1_pneumatic_cosim.study.friction_oracle import largest_fall
    x = [0.0, 5.0, 4.0, 1.0, 3.0, -2.0]
    assert largest_fall(x, 1) == pytest.approx(5.0)     # 3 -> -2
    assert largest_fall(x, 2) == pytest.approx(5.0)     # 5 -> 1 (or 3 -> -2)
    assert largest_fall(x, 4) == pytest.approx(7.0)     # 5 -> -2
    assert largest_fall([1.0, 2.0, 3.0], 2) == 0.0       # a rising signal never falls


@pytest.mark.parametrize("law, gain, source", [("l1-bench", 550.0, "plant-told"),
                                               pytest.param("l1-v5", 1100.0, "plant", marks=pytest.mark.slow)])
def test_the_compensation_integrates_to_the_plants_friction_force_over_a_reversal(law, gain, source):
    # u_ff = F_fric'(v) a / (M Omega) from the plant's v and a at each step: the force rate it commands,
    # integrated over the steps, is the friction force of the plant's velocity (plant.model on the
    # plant FMU's v), within 2 % of the reversal's swing; and the fall of u_ff at the breakaway is
    # the fall of the friction's rate over M Omega
    from l1_pneumatic_cosim.study.friction_oracle import largest_fall, reversal_window
    w = reversal_window(law, "0.4pi", gain, source, 8.75)
    swing = np.ptp(w["f_plant"])
    assert swing > 1.8 * friction_params().F_s                   # from about -F_s to about +F_s
    assert np.max(np.abs(w["f_comp"] - w["f_plant"])) < 0.02 * swing
    rate = np.diff(w["f_plant"]) / w["Ts"]
    assert largest_fall(w["u_ff"], 10) == pytest.approx(largest_fall(rate, 10) / gain, rel=0.02)
