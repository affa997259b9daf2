"""study.friction_switch: the default's Python reference switched to the friction retune at t_switch,
against the controller FMU (never switched: the default; switched at 0: the retune), and the
switch itself (the run is the shipped law's up to it, and changes after it)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from l1_pneumatic_cosim.study import friction_switch as fs
from l1_pneumatic_cosim.study.bench_friction import FRICTION_RETUNE, RETUNE_OVERRIDES
from l1_pneumatic_cosim.study.bench_sensing import measure
from l1_pneumatic_cosim.study.default_runs import DEFAULT
from l1_pneumatic_cosim.study.robustness import FRICTION

pytestmark = pytest.mark.slow      # closed loops of the Python reference, 15 s each


@pytest.mark.parametrize("t_switch, overrides", [(math.inf, {}), (0.0, RETUNE_OVERRIDES)])
def test_never_or_at_once_it_is_the_fmus_run(t_switch, overrides):
    """Two implementations of the law (the C FMU, the Python reference) on a stick-slip run that
    follows the last digits: they agree to 1e-9, as they do where no switch is involved."""
    got = fs.switched_run(FRICTION_RETUNE, fs.TRAJECTORY, "bench", t_switch)
    fmu = measure(DEFAULT, fs.TRAJECTORY, "bench", overrides, plant=FRICTION)
    assert got["mean_abs_e"] == pytest.approx(fmu["mean_abs_e"], rel=1e-9)
    assert got["du_rms_all"] == pytest.approx(fmu["du_rms_all"], rel=1e-9)


def test_the_switch_changes_nothing_before_it_and_the_law_after_it():
    t_switch = 0.5
    shipped = fs.switched_run(FRICTION_RETUNE, fs.TRAJECTORY, "bench", math.inf)
    switched = fs.switched_run(FRICTION_RETUNE, fs.TRAJECTORY, "bench", t_switch)
    before = shipped["t"] <= t_switch + 1e-9          # u at t_k is set by the steps before t_k
    assert np.array_equal(switched["u"][before], shipped["u"][before])
    assert not np.array_equal(switched["u"][~before][:50], shipped["u"][~before][:50])
    # what the note prices: du^2 up to a time, by hand on the first samples
    u = shipped["u"]
    assert fs.du_squared(shipped, 0.003) == pytest.approx(float(np.sum(np.diff(u[:4]) ** 2)), rel=1e-15)
