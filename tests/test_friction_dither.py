"""study.friction_dither: the lock-in that reads a dither's share of the command and of the piston's
velocity, against closed forms, and the two facts its note stands on: without friction the loop is
linear in the dither (so a probe's velocity per volt scales), and the table's dithers move the
piston at the Stribeck velocity v_s that they are meant to span."""
from __future__ import annotations

import numpy as np
import pytest

from l1_pneumatic_cosim.study import friction_dither as fd
from l1_pneumatic_cosim.study.robustness import FRICTION


def test_the_lockin_reads_a_small_sine_under_a_large_slow_motion():
    """A 1.6 um, 15.6 Hz sine under the reference's 50 mm, 0.1 Hz motion and 1 um rms of noise: the
    Hann window keeps the slow motion's leakage out (a plain mean would not)."""
    t = np.arange(1000, 15001) * 1e-3
    rng = np.random.default_rng(3)
    small, f = 1.6e-6, 1.0 / 0.064
    x = 0.05 * np.sin(0.2 * np.pi * t) + small * np.sin(2 * np.pi * f * t + 0.7) + 1e-6 * rng.standard_normal(t.size)
    assert fd.lockin_amplitude(t, x, f) == pytest.approx(small, rel=0.05)
    plain = float(2 * abs(np.mean(x * np.exp(-2j * np.pi * f * t))))     # no window
    assert abs(plain - small) > 0.05 * small
    assert fd.lockin_amplitude(t, np.cos(2 * np.pi * 4.0 * t), 4.0) == pytest.approx(1.0, rel=1e-3)
    assert fd.lockin_amplitude(t, np.cos(2 * np.pi * 4.0 * t), 8.0) < 1e-3


def test_the_frequencies_and_the_rows():
    assert fd.frequency(250) == pytest.approx(4.0) and fd.frequency(64) == pytest.approx(15.625)
    assert [o["controller.dither_A"] for _, _, o in fd.DITHER_LEVERS] == [a for a, _ in fd.DITHERS]
    assert all(o["controller.Omega_lo"] == o["controller.Omega_hi"] == 40.0 for _, _, o in fd.DITHER_LEVERS)


def test_without_friction_the_dither_s_motion_scales_with_its_amplitude():
    """What needed_amplitude assumes: twice the dither, twice the piston's motion at its frequency."""
    for period in (250, 64):
        one, two = fd.motion_at_dither(0.5, period, False), fd.motion_at_dither(1.0, period, False)
        assert two["v"] == pytest.approx(2 * one["v"], rel=0.03)
        assert two["u"] == pytest.approx(2 * one["u"], rel=0.03)


def test_the_table_s_dithers_move_the_piston_at_v_s():
    v_s = dict(FRICTION)["v_s"]
    for amplitude, period in fd.DITHERS:
        assert fd.motion_at_dither(amplitude, period, False)["v"] == pytest.approx(v_s, rel=0.05)
        assert fd.needed_amplitude(v_s, (1.0, period)) == pytest.approx(amplitude, abs=0.05)
