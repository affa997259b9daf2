"""What each stop of the piston costs in du^2 under dry friction (docs/tracking-study.md, "Dry friction").

When a stuck piston breaks away, the friction falls by F_s - F_c and the piston, pushed by that
excess, runs unless the valve takes the force back. The valve sets the force's rate, not the force:
on a run the pressure force F = S (p_P - p_N) follows F' = G u - K v + c (G the valve's force rate
per volt, K the air spring; force_rate_fit), so taking the excess back needs a command area
Q = (F_s - F_c) / G. Among the commands of area Q over a time T that start and end at zero, the
least sum(du^2) is the parabola's, 12 Q^2 Ts / T^3 (smoothest_pulse_cost): a budget of du^2 per
stop is a least duration for the answer to each breakaway (shortest_affordable_pulse). Sliding
is stable only above the speed where the Stribeck branch's negative damping falls below b_v
(stable_sliding_speed): below it a loop that cannot follow the Stribeck pole stops the piston again.
With the valve closed (u = 0) only the air spring answers: it stops the piston after about
2 (F_s - F_c) / K.
"""
from __future__ import annotations

import functools

import numpy as np
from scipy.optimize import brentq

from l1_pneumatic_cosim.loop import Scenario, run_closed_loop
from l1_pneumatic_cosim.loop.paper_values import TARGET_DU_RMS
from l1_pneumatic_cosim.study.bench_sensing import stribeck_damping
from l1_pneumatic_cosim.study.default_runs import FIXED, fmu_defaults
from l1_pneumatic_cosim.study.robustness import FRICTION

#: the answers to a breakaway that the note prices (s)
PULSE_DURATIONS = (0.020, 0.040, 0.060)


def force_rate_fit(u, v, force, h: float) -> dict:
    """Least squares of the pressure force's rate over each step, (force[k+1] - force[k]) / h, on
    the command held over it, u[k], the mean velocity over it and a constant: F' = G u - K v + c.
    Returns G (N/s per V), K (N/m), c (N/s) and r2, the share of the rate's variance it explains."""
    u, v, force = (np.asarray(x, dtype=float) for x in (u, v, force))
    rate = np.diff(force) / h
    regressors = np.column_stack([u[:-1], -(v[:-1] + v[1:]) / 2.0, np.ones(rate.size)])
    (G, K, c), *_ = np.linalg.lstsq(regressors, rate, rcond=None)
    residual = rate - regressors @ (G, K, c)
    return {"G": float(G), "K": float(K), "c": float(c), "r2": float(1.0 - residual.var() / rate.var())}


@functools.lru_cache(maxsize=None)
def force_rate_run(trajectory: str, settle: float = 1.0) -> dict:
    """force_rate_fit on `l1-bench`'s dry-friction run (bench sensing), from the plant's true chamber
    pressures and velocity (what the valve and the air spring do, not what the sensors say), after
    `settle` seconds."""
    plant = fmu_defaults("plant")
    r = run_closed_loop(FIXED, Scenario(trajectory=trajectory, sensing="bench"),
                        overrides={f"plant.{k}": v for k, v in FRICTION},
                        record=("plant.v", "plant.p_P_true", "plant.p_N_true"))
    d, keep = r.data, r.data["time"] >= settle
    force = float(plant["S"]) * (d["plant.p_P_true"] - d["plant.p_N_true"])
    return force_rate_fit(d["u"][keep], d["plant.v"][keep], force[keep], r.scenario.step)


def smoothest_pulse_cost(area: float, duration: float, h: float) -> float:
    """The least sum(du^2) (V^2) of a command sampled at h that starts and ends at zero and holds
    `area` (V s) over `duration` (s), in the limit of fine sampling: the parabola 6 area t (T - t) / T^3,
    whose slope's square integrates to 12 area^2 / T^3, times h (du = u' h, summed over T / h
    samples). The sampled optimum costs more, by a share of order (h / T)^2: a lower bound."""
    return 12.0 * area ** 2 * h / duration ** 3


def shortest_affordable_pulse(area: float, budget: float, h: float) -> float:
    """The shortest duration (s) over which a command of `area` (V s) costs no more than `budget`
    (V^2) of sum(du^2): smoothest_pulse_cost, which falls as 1 / T^3, solved for the duration."""
    return (smoothest_pulse_cost(area, 1.0, h) / budget) ** (1.0 / 3.0)


def stable_sliding_speed(friction: dict, b_v: float) -> float:
    """The speed (m/s) above which sliding is stable: where the Stribeck branch's negative damping
    (study.bench_sensing.stribeck_damping), falling past its steepest at v_s / sqrt(2), equals the
    viscous b_v; v_s / sqrt(2) if the branch never beats b_v."""
    steepest = friction["v_s"] / np.sqrt(2.0)
    if stribeck_damping(friction) <= b_v:
        return float(steepest)
    return float(brentq(lambda v: stribeck_damping(friction, v) - b_v, steepest, 20.0 * friction["v_s"], xtol=1e-9))


def run_grid(scenario: Scenario | None = None) -> tuple[int, float]:
    """The steps of a run (of Scenario() by default) and their length (s): what the du^2 budget
    and the pulses are counted over."""
    scenario = scenario or Scenario()
    return len(scenario.times()) - 1, scenario.step          # the points t_0 .. t_n bound n steps


def du_budget(steps: int) -> float:
    """The sum(du^2) (V^2) a run of `steps` samples may spend at du_rms TARGET_DU_RMS."""
    return TARGET_DU_RMS ** 2 * steps


def stop_prices(runs: dict, steps: int) -> dict:
    """Per run of `runs` ({key: metrics with du_rms_all and stick_events}): its whole sum(du^2) over
    `steps` samples ("spent"), its stops, that sum per stop and what a run at du_rms TARGET_DU_RMS
    may spend per stop ("allowed"); a run that never stops counts as one stop."""
    budget = du_budget(steps)
    out = {}
    for key, m in runs.items():
        spent, stops = m["du_rms_all"] ** 2 * steps, m["stick_events"]
        out[key] = {"spent": spent, "stops": stops, "per_stop": spent / max(stops, 1),
                    "allowed": budget / max(stops, 1), "over_budget": spent / budget}
    return out


def stop_cost_note(fits: dict, runs: dict, steps: int, h: float) -> str:
    """The paragraph: the valve's force rate and the air spring as fitted (fits: trajectory ->
    force_rate_fit), what a pulse that takes the Stribeck excess back costs, and what the laws of
    `runs` ({(label, trajectory): study.bench_friction.friction_run's metrics}) spend per stop against
    what a run of `steps` samples may spend at du_rms TARGET_DU_RMS."""
    fr, plant = dict(FRICTION), fmu_defaults("plant")
    excess = fr["F_s"] - fr["F_c"]
    G = float(np.mean([f["G"] for f in fits.values()]))
    K = float(np.mean([f["K"] for f in fits.values()]))
    area = excess / G
    budget = du_budget(steps)
    fitted = "; ".join(f"{t}: G {f['G']:.0f} N/s per V, K {f['K'] / 1e3:.1f} kN/m, explaining {100 * f['r2']:.1f} % of "
                       "the rate's variance" for t, f in fits.items())
    costs = ", ".join(f"{smoothest_pulse_cost(area, T, h):.1f} V^2 over {1e3 * T:g} ms" for T in PULSE_DURATIONS)
    prices = stop_prices(runs, steps)
    spent = [f"{label} at {t} spends {p['spent']:.0f} V^2 and stops {p['stops']} times ({p['per_stop']:.1f} V^2 a stop, "
             f"x{p['over_budget']:.1f} the budget), where the budget allows {p['allowed']:.2f} V^2 a stop: a pulse of "
             f"at least {1e3 * shortest_affordable_pulse(area, p['allowed'], h):.0f} ms"
             for (label, t), p in prices.items()]
    slide = stable_sliding_speed(fr, float(plant["b_v"]))
    return ("What each stop costs. When the stuck piston breaks away, the friction falls by F_s - F_c = "
            f"{excess:g} N and the piston runs unless the valve takes that force back; the valve sets the force's "
            "rate, not the force. Fitted on `l1-bench`'s dry-friction runs (the plant's true pressures and velocity "
            "after 1 s; l1_pneumatic_cosim.study.friction_stops), the pressure force S (p_P - p_N) follows "
            f"F' = G u - K v + c ({fitted}), so taking the excess back needs a command area Q = {excess:g} N / G = "
            f"{area:.3f} V s on top of the held command. The smoothest such pulse over a time T (the parabola, the "
            f"least sum(du^2) of any that starts and ends at zero: 12 Q^2 Ts / T^3) costs {costs}; with the valve "
            f"closed (u = 0) only the air spring answers, and it stops the piston after about 2 (F_s - F_c) / K = "
            f"{2e3 * excess / K:.1f} mm. At "
            f"du_rms {TARGET_DU_RMS:g} V a run of {steps} steps may spend {budget:.1f} V^2 in all: "
            + "; ".join(spent) + ". "
            + ("Each law spends more than that a stop, and more than the whole budget. "
               if all(p["over_budget"] > 1.0 for p in prices.values()) else "")
            + f"Sliding is stable only above {1e3 * slide:.1f} mm/s, where the Stribeck branch's negative damping "
            "falls below b_v; below that speed every loop here stops the piston again and again (the table above). "
            "At as many stops as these loops make, an answer cheap enough for the budget lasts at least the durations "
            "above, and over it the excess pushes the piston on.")
