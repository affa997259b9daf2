"""The dry-friction evidence of the study's section "The bench-adaptive default (variant 6)": the
counts it is built on, checked on signals whose answer is known."""
import numpy as np

from l1_pneumatic_cosim.study.bench_friction import stick_events
from l1_pneumatic_cosim.study.friction_oracle import reversals


def test_stick_events_counts_each_stop_once():
    t = np.linspace(0.0, 10.0, 10001)
    v = 0.03 * np.cos(0.2 * np.pi * t)          # the 0.2 pi reference's velocity: at rest near 2.5 and 7.5 s
    assert stick_events(v, 1e-3) == 2
    # a velocity that hovers at the threshold (noise of 0.2 mm/s) still counts one stop per reversal
    rng = np.random.default_rng(0)
    assert stick_events(v + 2e-4 * rng.standard_normal(t.size), 1e-3) == 2


def test_stick_events_counts_a_stick_slip_cycle():
    # 20 slips of 50 mm/s from rest, each followed by a stop: 20 stops
    cycle = np.concatenate([np.zeros(30), 0.05 * np.sin(np.linspace(0.0, np.pi, 40))])
    assert stick_events(np.tile(cycle, 20), 1e-3) == 20
    assert stick_events(np.zeros(1000), 1e-3) == 0     # never moved: never came to rest


def test_reversals_of_the_two_references():
    # y_r = A sin(w t) over [0, 15] s: cos(w t) = 0 at t = (k + 1/2) pi / w
    assert reversals("0.2pi") == len([k for k in range(20) if (k + 0.5) / 0.2 < 15.0]) == 3
    assert reversals("0.4pi") == len([k for k in range(20) if (k + 0.5) / 0.4 < 15.0]) == 6
