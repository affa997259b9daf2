"""The gain evidence of the study's section "The bench-adaptive default (variant 6)": the plant's
true gain fitted apart from the FMU, over the whole run and over windows, and the settling time,
checked on signals whose answer is known."""
import numpy as np

from l1_pneumatic_cosim.study.bench_adaptive import dither_frequency, settling_time, true_gain, windowed_true_gain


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
