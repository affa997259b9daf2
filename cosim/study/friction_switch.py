"""Could the default switch to its friction retune once friction shows? (docs/tracking-study.md, "Dry friction")

The default retuned for dry friction (bench_friction.FRICTION_RETUNE) is on target at 0.4π under
bench sensing when it runs so from the start, and it costs accuracy on every plant without friction.
A controller could keep the shipped gains and change to the retune when it detects friction. This
module measures the best such a detector could do: an ideal one, told the plant has friction, that
switches at a chosen time t_switch. The default's Python reference (the FMU's law) runs with its
shipped gains until t_switch and with the retune after it, its states kept (the observer's gain is
recomputed for the retune's obs_w0), on the dry-friction plant with the loop of
study.friction_oracle (the plant FMU with the sensing's sensors). A real detector needs motion to
see friction, so it switches later than t = 0 and sometimes wrongly; if even the ideal switch after
the start misses, a detector cannot turn the retune into a default.
"""
from __future__ import annotations

import dataclasses
import functools

import numpy as np

from l1_pneumatic_cosim.controller import L1FuzzyController, L1Params
from l1_pneumatic_cosim.controller.observer import current_estimator_gain
from l1_pneumatic_cosim.loop import Scenario
from l1_pneumatic_cosim.loop.scenario import trajectory_text
from l1_pneumatic_cosim.loop.controllers import reference_parameters
from l1_pneumatic_cosim.study.bench_sensing import BENCH_SENSINGS, on_target
from l1_pneumatic_cosim.study.friction_oracle import friction_loop, friction_metrics
from l1_pneumatic_cosim.study.friction_stops import du_budget, run_grid
from l1_pneumatic_cosim.study.loops import StepLoop

#: the switch times the note measures (s): from soon after the start to after the first second
SWITCH_TIMES = (0.2, 0.5, 1.0)
#: the trajectory where the retune from the start is on target (bench sensing)
TRAJECTORY = "0.4pi"


class SwitchedL1(L1FuzzyController):
    """The reference law with its parameters replaced by `new` (the Python reference's names) at the
    first communication point at or after t_switch; every state carries on."""

    def __init__(self, params: L1Params, t_switch: float, new: dict):
        super().__init__(params)
        self.t_switch, self.new = float(t_switch), dict(new)
        self.t, self.switched = 0.0, False

    def do_step(self, h, *inputs) -> float:
        if not self.switched and self.t >= self.t_switch - 1e-9:
            self.switched = True
            lo = self.estimator.p.Omega_lo
            self.params = dataclasses.replace(self.params, **self.new)
            self.estimator.p = self.params.gain_estimator_params()
            if self.estimator.floor == lo:       # a hunting floor that has not risen sits at the new Omega_lo
                self.estimator.floor = self.estimator.p.Omega_lo
            obs = self.observer
            obs.L = current_estimator_gain(obs.Ad, float(np.exp(-self.params.obs_w0 * self.params.Ts)))
        self.t += h
        return super().do_step(h, *inputs)


@functools.lru_cache(maxsize=None)
def _switched_run(gains: tuple, trajectory: str, sensing: str, t_switch: float) -> dict:
    params = L1Params(sensing=1)
    sc = Scenario(trajectory=trajectory, sensing=sensing)
    sig = friction_loop(sc, StepLoop(SwitchedL1(params, t_switch, reference_parameters(dict(gains)))))
    return {**friction_metrics(sig, sc.metric_window(), params.u_max), "t": sig["t"], "u": sig["u"]}


def switched_run(gains: dict, trajectory: str, sensing: str, t_switch: float) -> dict:
    """One run of the default switched to `gains` (FMU names) at t_switch (inf: never) on the
    dry-friction plant: study.bench_sensing.measure()'s metrics, with the run's t and u."""
    return _switched_run(tuple(sorted(gains.items())), trajectory, sensing, float(t_switch))


def du_squared(run: dict, until: float) -> float:
    """sum(du^2) of a run's command over [0, until] (V^2), the budget's measure: du_rms^2 x steps."""
    u = run["u"][run["t"] <= until + 1e-9]
    return float(np.sum(np.diff(u) ** 2))


def switch_note(gains: dict, from_start: dict) -> str:
    """The paragraph: the switched runs at TRAJECTORY under each bench sensing against the retune
    from the start (from_start: sensing -> its FMU run's metrics) and the budget it leaves."""
    steps, _ = run_grid(Scenario(trajectory=TRAJECTORY))
    budget = du_budget(steps)
    spent = {s: m["du_rms_all"] ** 2 * steps for s, m in from_start.items()}
    parts = []
    for s in BENCH_SENSINGS:
        runs = {t: switched_run(gains, TRAJECTORY, s, t) for t in SWITCH_TIMES}
        hits = [t for t, m in runs.items() if on_target(m, TRAJECTORY)]
        parts.append(f"{s}: from the start {from_start[s]['mean_abs_e']:.2e} m / {from_start[s]['du_rms_all']:.4f} V "
                     f"(du^2 {spent[s]:.1f} of the {budget:.1f} V^2 budget); switched at "
                     + ", ".join(f"{t:g} s {m['mean_abs_e']:.2e} m / {m['du_rms_all']:.4f} V" for t, m in runs.items())
                     + (f" (on target at {', '.join(f'{t:g} s' for t in hits)})" if hits else ", none on target"))
    first = SWITCH_TIMES[0]
    shipped = switched_run(gains, TRAJECTORY, "bench", float("inf"))
    retuned = switched_run(gains, TRAJECTORY, "bench", 0.0)
    left = budget - spent["bench"]
    return ("**Switching to the retune when friction shows** (l1_pneumatic_cosim.study.friction_switch). The retune "
            f"above is on target at {trajectory_text(TRAJECTORY)} only when it runs from the start. A default that "
            "kept its shipped gains and changed to the retune on detecting friction would keep their accuracy "
            "elsewhere; its best case is an ideal detector, told the plant has friction, that switches at a chosen "
            "time (the default's Python reference, its states kept through the switch; never switched, or switched "
            f"at 0, it gives the FMU's runs to 1e-9). At {trajectory_text(TRAJECTORY)}, "
            + "; ".join(parts)
            + f". Under bench sensing the retune from the start leaves {left:.1f} V^2 of the budget, and over the "
            f"first {first:g} s (the breakaway from rest) the shipped gains spend {du_squared(shipped, first):.1f} V^2 "
            f"of du^2 where the retune spends {du_squared(retuned, first):.1f} V^2: a detector, which needs motion "
            "to see friction, comes too late, and no switch makes the retune a default (on the noisy bench the "
            "retune misses even from the start).")
