"""The friction oracle of the study (study.friction_oracle): the friction curve's slope against the
plant's own curve, the feed-forward it adds, the breakaway count on signals whose answer is
known, and its uncompensated runs against the FMU's."""
import numpy as np
import pytest

from l1_pneumatic_cosim.plant.model import friction_force
from l1_pneumatic_cosim.study.bench_sensing import measure
from l1_pneumatic_cosim.study.friction_oracle import (FrictionFeedForward, breakaway_share, friction_params,
                                                      friction_slope, oracle_run)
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


class _Fixed:
    """A LoopController whose command is fixed: it counts its steps."""
    def __init__(self, u):
        self.u, self.steps = u, 0

    def do_step(self, h, inputs):
        self.steps += 1


def test_the_feed_forward_is_the_force_rate_over_the_gain_and_is_clamped():
    par = friction_params()
    inner = _Fixed(1.0)
    ff = FrictionFeedForward(inner, par, 800.0, u_max=10.0)
    assert ff.u == 1.0                                  # nothing before the first step
    ff.do_step(1e-3, {"v": 0.005, "a": 0.08})
    assert inner.steps == 1
    assert ff.u == pytest.approx(1.0 + friction_slope(0.005, par) * 0.08 / 800.0)
    ff.do_step(1e-3, {"v": 0.0, "a": 0.08})            # at rest: 150 N per mm/s times 0.08 m/s^2 / 800
    assert ff.u == 10.0
    off = FrictionFeedForward(_Fixed(-3.0), par, None)
    off.do_step(1e-3, {"v": 0.0, "a": 1.0})
    assert off.u == -3.0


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


def test_the_uncompensated_oracle_run_is_the_fmus_run():
    # the Python reference in study.loops' loop against the FMU in the master: bit for bit
    mine = oracle_run(5, "0.4pi", None)
    fmu = measure("l1-v5", "0.4pi", "exact", plant=FRICTION)
    assert mine["mean_abs_e"] == fmu["mean_abs_e"] and mine["du_rms_all"] == fmu["du_rms_all"]
    assert mine["sat_after_1s"] == fmu["sat_after_1s"]
