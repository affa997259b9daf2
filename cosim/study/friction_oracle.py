"""An upper bound on what friction compensation of the feed-forward kind can do: the plant's own
friction curve, fed the plant's exact v and a, added to the exact-state laws' command.

A learned compensation (a fuzzy approximator on the velocity, an adaptive Coulomb/Stribeck model)
can at best learn the plant's curve F_fric(v), and the controller can at best know v and a
exactly. With both, the force that friction takes changes at the rate F_fric'(v) a, and a valve
whose command sets the force rate (about M Omega N/s per V near the operating point) needs

    u_ff = F_fric'(v) a / (M Omega)

on top of the law's command (clamped to +-u_max with it). That is an oracle: no bench has it. If
the laws miss the dry-friction target even with it, no compensation of this kind learned from
bench signals reaches it. The runs are the Python reference of the law (controller.L1FuzzyController,
the FMU's law: tests/test_variants.py) in the loop with the plant FMU (study.loops.run_loop),
exact sensing, the robustness study's dry-friction plant. `python -m l1_pneumatic_cosim.study.bench_adaptive`
puts the table in its section; here: oracle_table().
"""
from __future__ import annotations

import functools
import math

import numpy as np

from l1_pneumatic_cosim.controller import L1FuzzyController, L1Params
from l1_pneumatic_cosim.loop import Scenario
from l1_pneumatic_cosim.loop.controllers import EXACT_REFERENCE
from l1_pneumatic_cosim.loop.metrics import health
from l1_pneumatic_cosim.plant.model import friction_force
from l1_pneumatic_cosim.plant.params import PlantParams
from l1_pneumatic_cosim.study.bench_sensing import _cell, on_target
from l1_pneumatic_cosim.study.loops import StepLoop, loop_metrics, run_loop
from l1_pneumatic_cosim.study.robustness import FRICTION, TRAJECTORIES

#: the exact-state laws compensated: (what, variant over the exact-state reference parameters)
LAWS = (("`l1-v5` (variant 5)", 5), ("`l1-linear` (variant 4)", 4))
#: the force-rate gains M Omega (N/s per V) tried; None: no compensation
FORCE_RATE_GAINS = (None, 550.0, 800.0, 1100.0, 1600.0)
#: a breakaway: |v| rising through this (m/s); du^2 is counted within BREAKAWAY_WINDOW (s) of one
BREAKAWAY_SPEED, BREAKAWAY_WINDOW = 2e-3, 0.010


def reversals(trajectory: str) -> int:
    """How many times the reference y_r = A sin(w t) reverses within the run: the zeros of cos(w t)."""
    sc = Scenario(trajectory=trajectory)
    return int(np.floor(sc.omega * sc.stop / np.pi + 0.5))


def friction_params() -> PlantParams:
    return PlantParams(**dict(FRICTION))


def friction_slope(v: float, par: PlantParams) -> float:
    """dF_fric/dv of plant.model.friction_force, (F_c + (F_s - F_c) g) tanh(v / v_t) with
    g = exp(-(v / v_s)^2): the tanh's slope times the level, plus the Stribeck level's slope
    times the tanh."""
    g = math.exp(-(v / par.v_s) ** 2)
    th = math.tanh(v / par.v_t)
    level = par.F_c + (par.F_s - par.F_c) * g
    return level * (1.0 - th * th) / par.v_t - 2.0 * v / par.v_s ** 2 * (par.F_s - par.F_c) * g * th


class FrictionFeedForward:
    """A LoopController (study.loops): `inner`'s command plus F_fric'(v) a / force_rate_gain from
    the inputs of the last step (the plant's exact v and a), clamped to +-u_max; force_rate_gain
    None adds nothing."""

    def __init__(self, inner, par: PlantParams, force_rate_gain: float | None, u_max: float = 10.0):
        self.inner, self.par, self.gain, self.u_max = inner, par, force_rate_gain, u_max
        self.ff = 0.0

    @property
    def u(self) -> float:
        return min(max(self.inner.u + self.ff, -self.u_max), self.u_max)

    def do_step(self, h, inputs) -> None:
        self.inner.do_step(h, inputs)
        self.ff = 0.0 if self.gain is None else friction_slope(inputs["v"], self.par) * inputs["a"] / self.gain


def breakaway_share(t, y, u, speed: float = BREAKAWAY_SPEED, window: float = BREAKAWAY_WINDOW) -> tuple[int, float]:
    """How often |v| (from the true position's differences) rises through `speed`, and the share of
    sum(du^2) within `window` of those moments."""
    v = np.abs(np.diff(y) / np.diff(t))
    du2 = np.diff(u) ** 2
    rises = np.flatnonzero((v[1:] >= speed) & (v[:-1] < speed)) + 1
    near = np.zeros(du2.size, dtype=bool)
    for k in rises:
        near |= np.abs(t[1:] - t[1:][k]) <= window
    return int(rises.size), float(du2[near].sum() / du2.sum()) if du2.sum() > 0 else 0.0


@functools.lru_cache(maxsize=None)
def oracle_run(variant: int, trajectory: str, force_rate_gain: float | None) -> dict:
    """One run: mean |e| over the metric window, du_rms and the saturation over [0, 15] s and
    after 1 s (as study.bench_sensing.measure), the breakaways and their share of du^2."""
    from l1_pneumatic_cosim.fmu import store
    params = L1Params(**{**EXACT_REFERENCE, "variant": variant})
    ctrl = FrictionFeedForward(StepLoop(L1FuzzyController(params)), friction_params(), force_rate_gain, params.u_max)
    sc = Scenario(trajectory=trajectory, sensing="exact")
    sig = run_loop(sc, store.ensure_fmus([store.PLANT])[store.PLANT], dict(FRICTION), controller=ctrl)
    t, e, u = sig["t"], sig["y_ref"] - sig["y"], sig["u"]
    rises, share = breakaway_share(t, sig["y"], u)
    return {"mean_abs_e": loop_metrics(sig, sc.metric_window())["mean_abs_e"],
            "du_rms_all": health(t, e, u, params.u_max, (t[0], t[-1]))["du_rms"],
            "sat_after_1s": health(t, e, u, params.u_max, (1.0, t[-1]))["saturation_fraction"],
            "finite": bool(np.all(np.isfinite(e)) and np.all(np.isfinite(u))),
            "breakaways": rises, "breakaway_du2_share": share}


def oracle_table() -> tuple[list[str], dict]:
    """The table over LAWS x FORCE_RATE_GAINS and its runs, keyed (variant, gain, trajectory)."""
    lines = ["| law (exact v and a) | feed-forward | 0.2π: mean abs(e) / du_rms | 0.4π: mean abs(e) / du_rms |",
             "|---|---|---|---|"]
    runs = {}
    for what, variant in LAWS:
        for gain in FORCE_RATE_GAINS:
            cells = []
            for t in TRAJECTORIES:
                m = runs[(variant, gain, t)] = oracle_run(variant, t, gain)
                cells.append(_cell(m, t))
            ff = "none" if gain is None else f"the plant's curve, M Omega {gain:g} N/s per V"
            lines.append(f"| {what} | {ff} | " + " | ".join(cells) + " |")
    return lines, runs


def oracle_note(runs: dict) -> str:
    """What oracle_table shows, in numbers: per trajectory the best compensated run of each law
    against the uncompensated one, and where the du^2 of the best 0.4 pi run falls."""
    parts, reached = [], {}
    for t in TRAJECTORIES:
        per_law = []
        for what, variant in LAWS:
            gain = min((g for g in FORCE_RATE_GAINS if g is not None), key=lambda g: runs[(variant, g, t)]["du_rms_all"])
            best, none = runs[(variant, gain, t)], runs[(variant, None, t)]
            per_law.append(f"{what} {none['du_rms_all']:.3f} -> {best['du_rms_all']:.3f} V (M Omega {gain:g})")
        reached[t] = [w for w, v in LAWS for g in FORCE_RATE_GAINS if g is not None and on_target(runs[(v, g, t)], t)]
        parts.append(f"at {t} " + ", ".join(per_law))
    t_hard = next((t for t in TRAJECTORIES if not reached[t]), None)
    text = ("The best feed-forward of each law takes du_rms " + "; ".join(parts) + ". "
            + " ".join(f"At {t} {'some compensated run is on target' if reached[t] else 'no compensated run is on target'}."
                       for t in TRAJECTORIES))
    if t_hard is None:
        return text + " The oracle reaches the target on both trajectories, so a learned compensation could."
    key = min(((v, g, t_hard) for _, v in LAWS for g in FORCE_RATE_GAINS if g is not None),
              key=lambda k: runs[k]["du_rms_all"])
    best, n_rev = runs[key], reversals(t_hard)
    slip = ("once per reversal and once at the start: the stick-slip is gone, and what is left is the abrupt end of "
            "the force swing as the piston starts to move" if best["breakaways"] <= n_rev + 1
            else f"more often than the {n_rev} reversals and the start: some stick-slip is left")
    return (text + f" In the best {t_hard} run ({dict((v, w) for w, v in LAWS)[key[0]]}, M Omega {key[1]:g}) "
            f"{100 * best['breakaway_du2_share']:.0f} % of sum(du^2) falls within {1e3 * BREAKAWAY_WINDOW:g} ms of the "
            f"{best['breakaways']} moments where the piston breaks away (|v| rising through {1e3 * BREAKAWAY_SPEED:g} mm/s), "
            f"{slip}. A compensation learned from bench signals can at best learn this curve, and it has the observer's "
            "velocity instead of the exact one: a compensation of this kind that learns the plant's friction (the fuzzy "
            f"approximator on the velocity, an adaptive Coulomb/Stribeck model) would not reach T4 at {t_hard} with "
            "these laws. None is built, and the fuzzy approximator stays off.")
