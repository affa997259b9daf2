"""The gain evidence of the study's section "The bench-adaptive default (variant 6)": the plant's
true gain fitted apart from the FMU, over the whole run and over windows, and the settling time,
checked on signals whose answer is known."""
import numpy as np

from l1_pneumatic_cosim.plant.model import rhs
from l1_pneumatic_cosim.plant.params import PlantParams
from l1_pneumatic_cosim.study.bench_adaptive import (dither_frequency, plant_velocity_gain, settling_time, true_gain,
                                                     windowed_mean, windowed_true_gain)
from l1_pneumatic_cosim.study.bench_friction import fast_share


def _signals(gain_before: float, gain_after: float, t_jump: float) -> dict:
    """u: a slow sine plus a 50 mV sine at the dither frequency; the position error: that sine
    through a plant of gain g at w (|Y| = g |U| / w^3, delayed by a quarter period), plus a slow
    swing of 1 mm that u does not explain; g steps at t_jump."""
    w = dither_frequency()
    t = np.arange(15001) * 1e-3                  # [0, 15] s at 1 ms, as a run records it
    gain = np.where(t < t_jump, gain_before, gain_after)
    u = np.sin(2 * np.pi * 0.1 * t) + 0.05 * np.sin(w * t)
    error = gain * 0.05 / w ** 3 * np.sin(w * t - np.pi / 2) + 1e-3 * np.sin(2 * np.pi * 0.3 * t)
    y_ref = 0.05 * np.sin(0.2 * np.pi * t)
    return {"t": t, "u": u, "y_ref": y_ref, "y_true": y_ref + error}


def test_true_gain_reads_the_gain_of_a_known_response():
    sig = _signals(32.0, 32.0, 15.0)
    assert abs(true_gain(sig) / 32.0 - 1.0) < 1e-3


def test_windowed_true_gain_follows_a_step_of_the_gain():
    sig = _signals(32.0, 16.0, 7.5)
    centres, gains = windowed_true_gain(sig, 5.0)
    assert np.allclose(centres, np.arange(5.25, 15.0, 0.5))
    assert np.allclose(gains[centres < 7.5], 32.0, rtol=1e-2)
    assert np.allclose(gains[centres > 7.5], 16.0, rtol=1e-2)
    assert settling_time(centres, gains, 7.5) == 0.0     # a gain that jumps settles at once


def test_settling_time_of_a_first_order_approach():
    # x approaches 1 as 1 - e^(-(t - 1)/tau): within 10 % of its final value after tau ln 10
    t = np.arange(0.0, 20.0, 1e-3)
    tau = 0.5
    x = np.where(t < 1.0, 0.0, 1.0 - np.exp(-(t - 1.0) / tau))
    assert abs(settling_time(t, x, 1.0) - tau * np.log(10.0)) < 2e-3


def test_fast_share_finds_the_chatter_away_from_the_reversals():
    """4 s at 1 ms: the reference fast (30 mm/s) for 2 s, then at rest. The command chatters by
    0.1 V a sample in the first second, is still in the second, and chatters by 0.02 V in the
    last two: the share of du^2 at speed is the first second's, and the seconds at speed span
    0 to 0.1 V of du_rms."""
    t = np.arange(4001) * 1e-3
    v_ref = np.where(t < 2.0, 0.03, 0.0)
    du = np.zeros(4000)
    first, slow = t[1:] < 1.0, t[1:] >= 2.0
    du[first] = 0.1 * (-1.0) ** np.arange(first.sum())
    du[slow] = 0.02 * (-1.0) ** np.arange(slow.sum())
    u = np.concatenate([[0.0], np.cumsum(du)])
    got = fast_share(t, v_ref, u, fast=0.02)
    loud, quiet = 0.01 * first.sum(), 0.0004 * slow.sum()
    assert abs(got["fast_du2_share"] - loud / (loud + quiet)) < 1e-12
    assert abs(got["fast_time_share"] - 0.5) < 1e-3
    calm, busy = got["fast_second_du_rms"]
    assert calm == 0.0 and abs(busy - 0.1) < 1e-12


def _states():
    """Sampled plant states (both valve directions, the piston off centre, the chambers apart)."""
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    return {"t": t, "u": np.array([0.8, -0.6, 2.5, -3.0, 0.3]), "y_true": np.array([0.0, 0.02, -0.03, 0.045, -0.01]),
            "p_P": np.array([5.2e5, 4.1e5, 6.0e5, 3.5e5, 5.0e5]), "p_N": np.array([4.9e5, 5.5e5, 3.9e5, 6.1e5, 5.0e5])}


def test_the_plants_velocity_gain_holds_the_pressure_rate_in_the_plants_equations():
    """Moving u by delta and v by the gain times delta leaves p_P' - p_N' of the plant's right-hand
    side (l1_pneumatic_cosim.plant.model.rhs) unchanged, where moving u alone changes it."""
    sig, par, delta = _states(), PlantParams(), 1e-4
    gain = plant_velocity_gain(sig)
    for k in range(len(sig["t"])):
        def dp_rate(u, v):
            x = [sig["y_true"][k], v, sig["p_P"][k], sig["p_N"][k]]
            d = rhs(0.0, x, u, 0.0, par)
            return d[2] - d[3]
        u, v = sig["u"][k], 0.01
        alone = dp_rate(u + delta, v) - dp_rate(u, v)
        held = dp_rate(u + delta, v + gain[k] * delta) - dp_rate(u, v)
        assert abs(held) < 1e-3 * abs(alone), k
    assert np.all(gain > 0)


def test_the_plants_velocity_gain_follows_the_runs_events():
    """The mass does not enter the valve's gain; the supply pressure does, from the event on."""
    sig = _states()
    base = plant_velocity_gain(sig)
    assert np.array_equal(plant_velocity_gain(sig, ((2.5, "plant.M", 34.0),)), base)
    supply = plant_velocity_gain(sig, ((2.5, "plant.p_s", 5e5),))
    assert np.array_equal(supply[:3], base[:3]) and np.all(supply[3:] != base[3:])


def test_windowed_mean_averages_each_window():
    t = np.arange(3001) * 1e-3
    centres, means = windowed_mean(t, np.where(t < 1.5, 1.0, 3.0), 0.5)
    assert np.allclose(centres, [0.75, 1.25, 1.75, 2.25, 2.75]) and np.allclose(means, [1.0, 1.0, 3.0, 3.0, 3.0])


def test_the_studys_defaults_are_those_of_the_built_fmus(l1_fmu, plant_fmu):
    """The study reads the defaults (the dither's frequency, the plant's v_t, k_vel) from model.toml,
    so that its functions need no built FMU: they are the ones the FMUs declare, types included."""
    from l1_pneumatic_cosim.master import FMUDescription
    from l1_pneumatic_cosim.study.default_runs import fmu_defaults
    for role, fmu in (("controller", l1_fmu), ("plant", plant_fmu)):
        theirs = FMUDescription(role, fmu).defaults()
        ours = fmu_defaults(role)
        assert ours == theirs
        assert {k: type(v) for k, v in ours.items()} == {k: type(v) for k, v in theirs.items()}


def test_the_memory_note_says_whether_a_shorter_memory_settles_the_slowest_sooner():
    from l1_pneumatic_cosim.study.bench_adaptive import memory_note
    default = {"0.2pi": 5.6, "0.4pi": 1.4}
    slow = memory_note({1.0: {"0.2pi": 6.5, "0.4pi": 3.6}, 2.0: {"0.2pi": 6.5, "0.4pi": 0.7}}, "0.2pi", default)
    assert slow.startswith("with vel_tau 1 / 2 s instead it settles there in 6.50 / 6.50 s, and at 0.4pi in "
                           "3.60 / 0.70 s against 1.40 s (bench)")
    assert slow.endswith("the memory is not what keeps it slow")
    # 5.1 s is within 10 % of 5.6 s (above 5.04 s): not sooner; 4.9 s is
    assert memory_note({1.0: {"0.2pi": 5.1, "0.4pi": 1.0}}, "0.2pi", default).endswith("not what keeps it slow")
    assert memory_note({1.0: {"0.2pi": 4.9, "0.4pi": 1.0}}, "0.2pi", default).endswith("a shorter memory settles it sooner")


TS = 1e-3
FILTERS = (TS, 10.0, 0.5)                  # Ts, vel_lp, vel_hp of the default
MEMORY = (TS, 4.0)                         # Ts, vel_tau of the default


def _power(u):
    from l1_pneumatic_cosim.study.bench_adaptive import command_power
    return command_power(u, *FILTERS)


def test_a_constant_gain_reads_as_itself_through_the_regressions_weighting():
    from l1_pneumatic_cosim.study.bench_adaptive import regression_weighted_gain
    t = np.arange(15001) * TS
    u = np.sin(0.2 * np.pi * t) + 0.3 * np.sin(8.0 * t)
    assert np.allclose(regression_weighted_gain(_power(u), np.full(t.size, 0.02), *MEMORY)[100:], 0.02, rtol=1e-12)


def test_a_gain_step_is_forgotten_exponentially_under_a_steady_command():
    # a steady command: its filtered power is constant up to a ripple the 4 s memory averages out, so the
    # weighted gain after a step from g1 to g2 is g2 + (g1 - g2) exp(-(t - t_step) / vel_tau) once the
    # start (before the step) is forgotten as well: (g1 weighted over [0, t_step]) in closed form
    from l1_pneumatic_cosim.study.bench_adaptive import regression_weighted_gain
    t = np.arange(20001) * TS
    u = np.sin(20.0 * t)
    g1, g2, t_step, tau = 0.012, 0.022, 10.0, MEMORY[1]
    weighted = regression_weighted_gain(_power(u), np.where(t < t_step, g1, g2), *MEMORY)
    for after in (1.0, 3.0, 6.0):
        k = int(round((t_step + after) / TS))
        old = (np.exp(-after / tau) - np.exp(-(t_step + after) / tau)) / (1.0 - np.exp(-(t_step + after) / tau))
        assert abs(weighted[k] - (g2 + (g1 - g2) * old)) < 2e-2 * g2


def test_the_estimators_regression_reads_a_moving_gain_as_the_weighting_says_to_first_order():
    # the Python reference of the FMU's regression (on u alone) driven by v = g u: after a step of the gain
    # and of the command's amplitude it reads what the weighting says, within 10 % (the filters do not
    # commute with a gain that moves on their own time scale: the first-order rule, not an identity)
    from l1_pneumatic_cosim.controller.gain_estimator import GainEstimator, GainEstimatorParams
    from l1_pneumatic_cosim.study.bench_adaptive import regression_weighted_gain
    t = np.arange(15001) * TS
    u = np.where(t < 9.0, 2.0, 0.5) * np.sin(0.2 * np.pi * t) + 0.3 * np.sin(2 * np.pi * 1.3 * t)
    gain = np.where(t < 8.0, 0.012, 0.022)
    y = np.cumsum(gain * u) * TS
    est = GainEstimator(GainEstimatorParams(vel_pressure=0))
    read = []
    for k in range(t.size):
        est.update(y[k], 0.0, u[k], est.phasor(), 0.0)
        est.dither()
        read.append(est.gain_vel)
    weighted = regression_weighted_gain(_power(u), gain, *MEMORY)
    for at in (9.0, 12.0, 15.0):
        k = int(round(at / TS))
        assert abs(read[k] / weighted[k] - 1.0) < 0.10, (at, read[k], weighted[k])
    # and both read far below the gain of the moment, which a constant-gain average would not explain
    assert read[-1] < 0.8 * gain[-1] and weighted[-1] < 0.8 * gain[-1]


def test_memory_share_and_command_power_ratio_of_known_commands():
    from l1_pneumatic_cosim.study.bench_adaptive import command_power_ratio, memory_share
    t = np.arange(15001) * TS
    steady = np.sin(20.0 * t)
    tau = MEMORY[1]
    # a steady command: the last T seconds hold 1 - exp(-T / tau) of the weight (of all 15 s)
    for T in (1.0, 2.5, 5.0):
        want = (1.0 - np.exp(-T / tau)) / (1.0 - np.exp(-15.0 / tau))
        assert abs(memory_share(t, _power(steady), *MEMORY, (15.0 - T, 16.0)) - want) < 1e-2
    parts = [(0.0, 5.0), (5.0, 10.0), (10.0, 16.0)]
    assert abs(sum(memory_share(t, _power(steady), *MEMORY, w) for w in parts) - 1.0) < 1e-12
    # an amplitude A(t) that moves slowly against the filters: the power ratio is that of A^2
    amplitude = 1.0 + 0.5 * np.sin(0.3 * t)
    inside, rest = (t >= 7.5) & (t < 10.0), t >= 10.0
    want = np.mean(amplitude[inside] ** 2) / np.mean(amplitude[rest] ** 2)
    got = command_power_ratio(t, _power(amplitude * steady), (7.5, 10.0))
    assert abs(got / want - 1.0) < 1e-2, (got, want)
