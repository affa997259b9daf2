"""The subsection "Dry friction" of the study's bench-adaptive section (study.bench_adaptive): what
friction does to the default and its model gain, what each lever available does (a table of runs,
bench sensing; a dither among them, study.friction_dither; the default without its hunting floor), how
much friction the laws take around that plant (study.friction_map), the default retuned for friction alone (study.friction_search) and switched to that retune
by an ideal friction detector (study.friction_switch), and the upper bound
for friction compensation (study.friction_oracle) with its figure of one reversal, and the Coulomb level
learned from bench signals with what compensating it does (study.friction_learned); beside the observer's
speed, a law that damps the Stribeck pole on exact states and on the bench observer (study.friction_damping),
and what limits the bench laws: the same laws on a far finer encoder, and the damping law on exact states
one or two samples old (encoder_table, latency_note); whether the damping law could be a default, its
runs without friction (off_friction_note).
"""
from __future__ import annotations

import functools

import numpy as np

from l1_pneumatic_cosim.loop import Scenario, run_closed_loop
from l1_pneumatic_cosim.loop.controllers import controller_spec
from l1_pneumatic_cosim.loop.paper_values import TARGET_DU_RMS, TARGET_MEAN_ABS_E
from l1_pneumatic_cosim.loop.scenario import trajectory_text
from l1_pneumatic_cosim.loop.sensing import SENSINGS
from l1_pneumatic_cosim.study.bench_sensing import (BENCH_SENSINGS, TRAJECTORIES, _cell, badness, measure, off_target,
                                                    on_target, run_metrics, scenario_runs, stribeck_pole)
from l1_pneumatic_cosim.study.default_runs import DEFAULT, FIXED, NO_HUNTING_FLOOR, fmu_defaults, trace
from l1_pneumatic_cosim.study.friction_damping import (DELAYED_POLES, DELAYED_TRAJECTORY, DELAYS, ENCODER_FINE,
                                                       FEEDTHROUGH_POLES, FEEDTHROUGH_W0, LATENCY_W0, POLES,
                                                       SEARCHED_ROW, bench_resolution, damping_intro, damping_note,
                                                       damping_t4_clause, damping_table, latency_runs,
                                                       off_friction_runs)
from l1_pneumatic_cosim.study import friction_map
from l1_pneumatic_cosim.study.friction_dither import DITHER_LEVERS, dither_note
from l1_pneumatic_cosim.study.friction_learned import (BENCH_LAWS, learned_figure, learned_note, learned_reversal_figure,
                                                       learned_table, reversal_note)
from l1_pneumatic_cosim.study.friction_oracle import (PERTURBATIONS, figure_note, oracle_note, oracle_table,
                                                      reversal_figure, reversals)
from l1_pneumatic_cosim.study.friction_stops import force_rate_run, run_grid, stop_cost_note, stop_prices
from l1_pneumatic_cosim.study.friction_switch import TRAJECTORY as SWITCH_TRAJECTORY
from l1_pneumatic_cosim.study.friction_switch import switch_note
from l1_pneumatic_cosim.study.robustness import FRICTION, FRICTION_CASE, cases

FIGURE_FRICTION = "tracking-study-friction-reversal.png"
FIGURE_LEARNED = "tracking-study-friction-learned.png"
FIGURE_LEARNED_REVERSAL = "tracking-study-friction-learned-reversal.png"
#: the default's gains retuned for dry friction alone: the result of `python -m
#: l1_pneumatic_cosim.study.friction_search` (its best, to four digits), measured again here
FRICTION_RETUNE = {"k_hf": 0.3766, "Omega_lo": 2.957, "z_D": 15.89, "K_pc": 3.609, "lambda": 12.43, "obs_w0": 83.57,
                   "k_vel": 1764.0}
RETUNE_OVERRIDES = {f"controller.{k}": v for k, v in FRICTION_RETUNE.items()}
RETUNE_WHAT = ("the default retuned for dry friction (its seven gains searched jointly: "
               + ", ".join(f"{k} {v:g}" for k, v in FRICTION_RETUNE.items()) + ")")
#: `l1-bench`'s eight gains searched for the two dry-friction runs alone: the result of `python -m
#: l1_pneumatic_cosim.study.friction_search --law fixed` (its best, to four digits), measured again here,
#: and what its draw found (FIXED_DRAW: how many laws, how many on target at 0.2 pi, the best badness there)
FRICTION_FIXED = {"lambda": 11.37, "alpha": 15.89, "K_pc": 1.967, "z_D": 5.396, "Omega_n": 25.1, "obs_w0": 113.9,
                  "obs_k": 2133.0, "obs_c": 6.844}
FIXED_DRAW = {"samples": 3000, "on_target_slow": 0, "best_slow": 1.473}
FIXED_SEARCH_OVERRIDES = {f"controller.{k}": v for k, v in FRICTION_FIXED.items()}
FIXED_SEARCH_WHAT = ("`l1-bench`'s law searched for dry friction alone (its eight gains: "
                     + ", ".join(f"{k} {v:g}" for k, v in FRICTION_FIXED.items()) + ")")
#: the floors of the default's model gain that the dry-friction table holds (Omega_lo); 40 is l1-bench's gain
FLOORS_HELD = (20.0, 30.0, 40.0)
FLOOR_WHAT = "the default without its hunting floor, its model gain held at {:g} or above (Omega_lo {:g})"
#: the observer speeds of observer_speed_table (obs_w0, rad/s; 100 is l1-bench's)
OBSERVER_SPEEDS = (100.0, 150.0, 200.0, 300.0, 400.0)
#: the sliding speeds at which observer_speed_note gives the Stribeck branch's unstable pole (m/s)
SLIDING_SPEEDS = (0.002, 0.015, 0.02)
FIXED_WHAT = "`l1-bench` (its model gain fixed at 40)"
NO_HUNT_WHAT = "the default without its hunting floor (hunt_floor 0)"
#: dry friction, what each lever does (bench sensing): (what, controller, overrides)
FRICTION_LEVERS = (
    ("the default (variant 6)", DEFAULT, {}),
    (NO_HUNT_WHAT, DEFAULT, NO_HUNTING_FLOOR),
    *((FLOOR_WHAT.format(lo, lo), DEFAULT, {**NO_HUNTING_FLOOR, "controller.Omega_lo": lo}) for lo in FLOORS_HELD),
    (FIXED_WHAT, FIXED, {}),
    ("`l1-bench` with the fuzzy approximator on: variant 3, Gamma 100", FIXED,
     {"controller.variant": 3, "controller.Gamma": 100.0}),
    ("`l1-bench` with the fuzzy approximator on: variant 3, Gamma 1e4", FIXED,
     {"controller.variant": 3, "controller.Gamma": 1e4}),
    ("`l1-bench`, slower observer (obs_w0 80)", FIXED, {"controller.obs_w0": 80.0}),
    ("`l1-bench`, slower observer (obs_w0 60)", FIXED, {"controller.obs_w0": 60.0}),
    ("`l1-bench`, softer law (K_pc 2, lambda 8)", FIXED, {"controller.K_pc": 2.0, "controller.lambda": 8.0}),
    ("`l1-bench`, faster observer (obs_w0 200)", FIXED, {"controller.obs_w0": 200.0}),
    ("`l1-bench`, pressure-force observer (obs_input 1: the acceleration from p_P - p_N)", FIXED,
     {"controller.obs_input": 1}),
    (RETUNE_WHAT, DEFAULT, RETUNE_OVERRIDES),
    (FIXED_SEARCH_WHAT, FIXED, FIXED_SEARCH_OVERRIDES),
    *DITHER_LEVERS,
)


def stick_events(v, v_stick: float, moving: float = 5.0) -> int:
    """How many times the piston comes to rest: |v| falls below v_stick after it was above
    moving x v_stick (the hysteresis keeps a velocity that hovers at v_stick from counting twice)."""
    count, was_moving = 0, False
    for x in np.abs(np.asarray(v, dtype=float)):
        if x > moving * v_stick:
            was_moving = True
        elif x < v_stick and was_moving:
            count, was_moving = count + 1, False
    return count


@functools.lru_cache(maxsize=None)
def friction_run(controller: str, trajectory: str, overrides: tuple = ()) -> dict:
    """One dry-friction run (bench sensing): measure()'s metrics, the share of the time the piston is at
    rest (|v| below the plant's tanh scale v_t) and how often it comes to rest (stick_events)."""
    params = {f"plant.{k}": v for k, v in FRICTION}
    params.update(overrides)
    r = run_closed_loop(controller, Scenario(trajectory=trajectory, sensing="bench"), overrides=params,
                        record=("plant.v",))
    v_stick = float(dict(FRICTION).get("v_t", fmu_defaults("plant")["v_t"]))
    v = r.data["plant.v"]
    return {**run_metrics(r), "rest_share": float(np.mean(np.abs(v) < v_stick)), "stick_events": stick_events(v, v_stick),
            **fast_share(r.data["time"], r.data["y_ref_d"], r.data["u"], 2.0 * dict(FRICTION)["v_s"])}


def fast_share(t, v_ref, u, fast: float) -> dict:
    """Where the command's chatter is: the share of sum(du^2) and of the time with the reference
    faster than `fast` (|y_r'| > fast, far from its reversals), and the du_rms of the calmest and
    the busiest whole second spent there."""
    du, v_ref = np.diff(u), np.abs(v_ref[1:])
    fast_mask = v_ref > fast
    second = np.floor(t[1:] + 1e-9).astype(int)
    seconds = (second == k for k in np.unique(second))
    rms = [float(np.sqrt(np.mean(du[sel] ** 2))) for sel in seconds if np.all(fast_mask[sel])]
    return {"fast_du2_share": float(np.sum(du[fast_mask] ** 2) / np.sum(du ** 2)) if np.any(du) else 0.0,
            "fast_time_share": float(np.mean(fast_mask)),
            "fast_second_du_rms": (min(rms), max(rms)) if rms else (float("nan"), float("nan"))}


def friction_table() -> tuple[list[str], dict]:
    """The table of FRICTION_LEVERS and, per row and trajectory, its run (friction_run)."""
    lines = ["| dry friction, bench sensing | 0.2π: mean abs(e) / du_rms | at rest / comes to rest | "
             "0.4π: mean abs(e) / du_rms | at rest / comes to rest |", "|---|---|---|---|---|"]
    runs = {}
    for what, controller, ov in FRICTION_LEVERS:
        cells = []
        for t in TRAJECTORIES:
            m = runs[(what, t)] = friction_run(controller, t, tuple(sorted(ov.items())))
            cells += [_cell(m, t), f"{100 * m['rest_share']:.0f} % / {m['stick_events']} times"]
        lines.append(f"| {what} | " + " | ".join(cells) + " |")
    return lines, runs


def friction_summary(runs: dict) -> str:
    """What the lever table shows, in numbers: stops per reversal, the fuzzy rows, the smooth rows."""
    per_rev = {t: [m["stick_events"] / reversals(t) for (_, tt), m in runs.items() if tt == t] for t in TRAJECTORIES}
    smooth = [(w, t, m) for (w, t), m in runs.items() if m["du_rms_all"] <= TARGET_DU_RMS]
    both = [w for w, *_ in FRICTION_LEVERS if all(on_target(runs[(w, t)], t) for t in TRAJECTORIES)]
    worst_smooth = max((m["mean_abs_e"] / TARGET_MEAN_ABS_E[t] for _, t, m in smooth), default=float("nan"))
    best_smooth = min((m["mean_abs_e"] / TARGET_MEAN_ABS_E[t] for _, t, m in smooth), default=float("nan"))
    # each row's error and chatter, both relative to their targets: a row on target has both <= 1
    trade = {t: min((m["mean_abs_e"] / TARGET_MEAN_ABS_E[t]) * (m["du_rms_all"] / TARGET_DU_RMS)
                    for (_, tt), m in runs.items() if tt == t) for t in TRAJECTORIES}
    return ("Every law stops the piston "
            + ", ".join(f"{min(v):.1f}-{max(v):.1f} times per reversal at {t} ({reversals(t)} reversals)"
                        for t, v in per_rev.items())
            + f": the more slowly the reference passes through the Stribeck range (v_s = {1e3 * dict(FRICTION)['v_s']:g} "
            "mm/s), the longer the stick-slip cycle around each reversal. "
            + fast_summary(runs) + " "
            "The fuzzy approximator (variant 3's 27 rules on u, the mean pressure and d, adapted at Gamma up to 1e4) "
            "leaves the numbers as they are: it is not credited with friction and stays off. The runs smooth enough "
            f"(du_rms <= {TARGET_DU_RMS} V) have mean abs(e) {best_smooth:.2f}-{worst_smooth:.2f}x the target, and a "
            "higher model gain in the default only moves it towards `l1-bench`. Each lever trades one for the other: "
            "the product of mean abs(e) and du_rms, each over its target, is at least "
            + " and ".join(f"{trade[t]:.2f} at {t}" for t in TRAJECTORIES)
            + " over the rows (a row on target has it at 1 or below). On target in both trajectories: "
            + (", ".join(both) if both else "none of these") + ".")


def target_counts(runs_by_sensing: dict) -> str:
    """"23 of 24 (bench; misses: ...); 22 of 24 (noisy-bench; ...)": on-target counts of scenario_runs()
    per sensing, with the misses."""
    counts = []
    for s, runs in runs_by_sensing.items():
        misses = off_target(runs)
        counts.append(f"{len(runs) - len(misses)} of {len(runs)} ({s}"
                      + (f"; misses: {'; '.join(misses)})" if misses else ")"))
    return "; ".join(counts)


def _nominal(runs: dict) -> list[float]:
    return [runs["bench"][("nominal", t)]["mean_abs_e"] for t in TRAJECTORIES]


def _pair(x) -> str:
    return " / ".join(f"{v:.2e}" for v in x)


def _ratios(mine, other) -> str:
    """"x2.51 / x2.00": mine over other at each trajectory."""
    return " / ".join(f"x{a / b:.2f}" for a, b in zip(mine, other))


def retune_note(retune: dict, default: dict, fixed: dict) -> str:
    """What FRICTION_RETUNE buys and costs: its on-target counts on the 24 runs per bench sensing
    and its nominal error against the default's and `l1-bench`'s. Each argument: sensing -> the
    runs of scenario_runs()."""
    mine, shipped, fix = _nominal(retune), _nominal(default), _nominal(fixed)
    worse = all(a > b for a, b in zip(mine, shipped))
    off = [t for t in TRAJECTORIES if not on_target(retune["bench"][(FRICTION_CASE, t)], t)]
    k_vel = FRICTION_RETUNE["k_vel"] / float(fmu_defaults()["k_vel"])
    return ("Searched jointly (`python -m l1_pneumatic_cosim.study.friction_search`: Nelder-Mead from the shipped "
            "gains on the 0.4π friction run, with the other 22 bench runs held on target), the default's seven gains "
            "give the row \"" + RETUNE_WHAT.split(" (")[0] + "\". On the 24 runs it is on target in "
            + target_counts(retune) + ". Its nominal mean abs(e) "
            f"is {_pair(mine)} m (0.2π / 0.4π) against the default's {_pair(shipped)} m ("
            + _ratios(mine, shipped)
            + f") and `l1-bench`'s {_pair(fix)} m: the search makes the loop softer (k_vel {k_vel:.1f}x the shipped "
            "value, so the model gain it asks for is that much higher), "
            + ("and that costs accuracy on every plant without friction. The default keeps its shipped gains: a "
               "retune trades the accuracy of every plant without friction for the friction run"
               + (f", and at {' and '.join(off)} that one stays off target." if off else ".")
               if worse else "and it keeps the nominal accuracy."))


def fixed_search_note(searched: dict, fixed: dict) -> str:
    """What FRICTION_FIXED reaches on the friction runs and costs elsewhere: its two friction runs
    against the targets, the draw that found it (FIXED_DRAW), its on-target counts on the 24 runs per
    bench sensing and its nominal error against `l1-bench`'s. Each argument: sensing -> scenario_runs()."""
    runs = searched["bench"]
    over = {t: (runs[(FRICTION_CASE, t)]["mean_abs_e"] / TARGET_MEAN_ABS_E[t],
                runs[(FRICTION_CASE, t)]["du_rms_all"] / TARGET_DU_RMS) for t in TRAJECTORIES}
    mine, fix = _nominal(searched), _nominal(fixed)
    slow_off = not on_target(runs[(FRICTION_CASE, "0.2pi")], "0.2pi")
    return ("Searched for the two friction runs alone (`python -m l1_pneumatic_cosim.study.friction_search --law "
            f"fixed`: {FIXED_DRAW['samples']} laws of `l1-bench`'s structure drawn log-uniform over wide ranges of its "
            f"eight gains, {FIXED_DRAW['on_target_slow']} of them on target at 0.2π and the best "
            f"{FIXED_DRAW['best_slow']:.2f}x off, then Nelder-Mead on the worse of the two friction runs from the best "
            "of them), the fixed law gives the last row: mean abs(e) and du_rms at "
            + "; ".join(f"{t} x{e:.2f} / x{d:.2f} of their targets" for t, (e, d) in over.items())
            + ". On the 24 runs it is on target in " + target_counts(searched) + f". Its nominal mean abs(e) is "
            f"{_pair(mine)} m (0.2π / 0.4π), " + _ratios(mine, fix) + " `l1-bench`'s. "
            + ("So no fixed law of this structure that these searches found is on target at 0.2π with friction, "
               "whatever it gives up elsewhere; the error and the chatter stay above their targets together."
               if slow_off else "So a fixed law of this structure is on target with friction at both speeds."))


def observer_speed_table() -> tuple[list[str], dict]:
    """`l1-bench` with its observer at each of OBSERVER_SPEEDS, without and with dry friction (bench
    sensing): the table's lines and the runs by (obs_w0, friction, trajectory)."""
    cases = (("no friction", ()), ("dry friction", FRICTION))
    lines = ["| `l1-bench`, obs_w0 (rad/s) | " + " | ".join(f"{name} {trajectory_text(t)}: mean abs(e) / du_rms"
                                                          for name, _ in cases for t in TRAJECTORIES) + " |",
             "|---|" + "---|" * (len(cases) * len(TRAJECTORIES))]
    runs = {}
    for w in OBSERVER_SPEEDS:
        cells = []
        for name, plant in cases:
            for t in TRAJECTORIES:
                m = runs[(w, name, t)] = measure(FIXED, t, "bench", {"controller.obs_w0": w}, plant=plant)
                cells.append(_cell(m, t))
        lines.append(f"| {w:g} | " + " | ".join(cells) + " |")
    return lines, runs


def observer_speed_note(runs: dict) -> str:
    """What the observer-speed table shows: where the quantiser's noise alone (no friction) takes
    du_rms over its target, against the Stribeck branch's unstable pole, and what speed does with
    friction."""
    fr = dict(FRICTION)
    noisy = [w for w in OBSERVER_SPEEDS if max(runs[(w, "no friction", t)]["du_rms_all"] for t in TRAJECTORIES)
             > TARGET_DU_RMS]
    quiet = [w for w in OBSERVER_SPEEDS if w not in noisy]
    if not noisy:
        where = f"keeps du_rms within {TARGET_DU_RMS:g} V at every speed here"
    elif not quiet:
        where = f"takes du_rms above {TARGET_DU_RMS:g} V at every speed here"
    else:
        where = f"takes du_rms above {TARGET_DU_RMS:g} V " + (
            f"between {max(quiet):g} and {min(noisy):g} rad/s" if max(quiet) < min(noisy) else f"from {min(noisy):g} rad/s on")
    noise = "the quantiser's noise alone (no friction) " + where
    rising = {t: all(runs[(a, "dry friction", t)]["du_rms_all"] < runs[(b, "dry friction", t)]["du_rms_all"]
                     for a, b in zip(OBSERVER_SPEEDS, OBSERVER_SPEEDS[1:])) for t in TRAJECTORIES}
    on = [f"{w:g} ({t})" for w in OBSERVER_SPEEDS for t in TRAJECTORIES if on_target(runs[(w, "dry friction", t)], t)]
    steepest, pole = fr["v_s"] / np.sqrt(2.0), stribeck_pole(fr)
    return ("How fast the observer would have to be. Sliding on the Stribeck branch leaves its speed at the rate "
            "(negative damping - b_v) / M, on the nominal plant with the valve held: "
            + ", ".join(f"{stribeck_pole(fr, v):.0f} 1/s at {1e3 * v:g} mm/s" for v in SLIDING_SPEEDS)
            + f", {pole:.0f} 1/s at its steepest ({1e3 * steepest:.1f} mm/s); a loop that holds the "
            "sliding must see the velocity and acceleration change faster than that. With the observer of `l1-bench` "
            "made faster (obs_w0, the table), " + noise + "; with dry friction, du_rms "
            + ("rises at every faster observer in both trajectories" if all(rising.values())
               else "does not fall below its target" if not on else "falls within its target in some runs")
            + " (on target with friction: " + (", ".join(on) if on else "none") + "). "
            + ("So this observer cannot be made as fast as the Stribeck pole from the 1 µm position at 1 ms before "
               "its own noise costs more chatter than the target allows."
               if not [w for w in quiet if w >= pole] else
               "An observer as fast as the Stribeck pole stays within the chatter target without friction here."))


#: the laws of encoder_table, run with the bench's encoder and a finer one: (what, controller, overrides)
ENCODER_LAWS = (
    ("`l1-bench` (obs_w0 100)", FIXED, {}),
    ("`l1-bench`, faster observer (obs_w0 200)", FIXED, {"controller.obs_w0": 200.0}),
    ("the default (variant 6)", DEFAULT, {}),
)
DAMPING_WHAT = f"the damping law (poles {'/'.join(f'{p:g}' for p in POLES)}) on the bench observer, obs_w0 {LATENCY_W0:g}"
#: encoder_table's rows, in order: ENCODER_LAWS, then the damping law
ENCODER_ROWS = (*(what for what, *_ in ENCODER_LAWS), DAMPING_WHAT)
FRICTION_CASES = (("no friction", False), ("dry friction", True))


def _encoder_text(r: float) -> str:
    return f"{r * 1e6:g} µm" if r >= 1e-7 else f"{r * 1e9:g} nm"


def encoder_table() -> tuple[list[str], dict]:
    """ENCODER_LAWS and the damping law (friction_damping.latency_runs) with the bench's encoder and
    one of ENCODER_FINE, the pressures as the bench's, without and with dry friction: the table's lines
    and the runs by (what, resolution, friction, trajectory)."""
    lines = ["| law | encoder | " + " | ".join(f"{name} {trajectory_text(t)}: mean abs(e) / du_rms"
                                            for name, _ in FRICTION_CASES for t in TRAJECTORIES) + " |",
             "|---|---|" + "---|" * (len(FRICTION_CASES) * len(TRAJECTORIES))]
    runs, damping = {}, latency_runs()
    for what, controller, overrides in (*ENCODER_LAWS, (DAMPING_WHAT, None, None)):
        for r in (bench_resolution(), ENCODER_FINE):
            cells = []
            for name, friction in FRICTION_CASES:
                for t in TRAJECTORIES:
                    if controller is None:
                        m = damping[("encoder", r, friction, t)]
                    else:
                        plant = (*(FRICTION if friction else ()), ("y_resolution", r))
                        m = measure(controller, t, "bench", overrides, plant=plant)
                    runs[(what, r, friction, t)] = m
                    cells.append(_cell(m, t))
            lines.append(f"| {what} | {_encoder_text(r)} | " + " | ".join(cells) + " |")
    return lines, runs


def _du_ratios(runs: dict, friction: bool) -> tuple[float, float]:
    """The least and the largest du_rms of a law on the fine encoder over its run on the bench's."""
    coarse, fine = bench_resolution(), ENCODER_FINE
    ratios = [runs[(what, fine, friction, t)]["du_rms_all"] / runs[(what, coarse, friction, t)]["du_rms_all"]
              for what in ENCODER_ROWS for t in TRAJECTORIES]
    return min(ratios), max(ratios)


#: a finer encoder "leaves" a friction run's chatter if its du_rms stays above this share of the bench encoder's
CHATTER_LEFT = 0.5


def _late_text(d: int) -> str:
    return "those of its sample" if d == 0 else "one sample older" if d == 1 else f"{d} samples older"


def _late_off(latency: dict) -> list[str]:
    """The trajectories where the exact-state damping law is on target with v and a of each sample and
    off with those one sample older."""
    return [t for t in TRAJECTORIES if on_target(latency[("delay", 0, t)], t)
            and not on_target(latency[("delay", 1, t)], t)]


def latency_limited(encoder_runs: dict, latency: dict) -> bool:
    """Whether the runs say that latency, not resolution, keeps the bench laws off target with dry
    friction: the fine encoder leaves every friction run's chatter, and one sample of delay takes the
    exact-state damping law off target where it is on target without."""
    return _du_ratios(encoder_runs, True)[0] > CHATTER_LEFT and bool(_late_off(latency))


def _delayed_search_sentence(latency: dict, bench_searched: dict) -> str:
    """The law searched on exact v and a one sample late against the law searched on the bench observer."""
    t = DELAYED_TRAJECTORY
    got = latency[("delayed-searched", t)]
    b_late, b_bench = badness(got, t), badness(bench_searched[t], t)
    return (f"Searched on exact v and a one sample older (Nelder-Mead on its poles at {trajectory_text(t)}: `python -m "
            "l1_pneumatic_cosim.study.friction_damping --search-delayed`), the best law found, rounded (poles "
            f"{'/'.join(f'{p:g}' for p in DELAYED_POLES)}), gives {_cell(got, t)}: x{b_late:.2f} of its targets "
            f"there, against x{b_bench:.2f} for the law searched on the bench observer. "
            + ("One sample of latency alone, with no sensor noise, keeps this law off target. " if b_late > 1.0 else
               "With one sample of latency and no sensor noise this law can be on target. "))


def _feedthrough_badness(latency: dict) -> str:
    return " / ".join(f"x{badness(latency[('feedthrough-searched', t)], t):.2f}" for t in TRAJECTORIES)


def _feedthrough_sentence(latency: dict, bench_searched: dict) -> str:
    """The law searched on the bench observer with direct feedthrough against the one searched without."""
    got = {t: latency[("feedthrough-searched", t)] for t in TRAJECTORIES}
    on = [trajectory_text(t) for t in TRAJECTORIES if on_target(got[t], t)]
    return ("The loop itself holds one sample: the L1 FMU's u is its filter state, computed at the sample before "
            "the plant gets it, and so is this law's. With direct feedthrough instead (u from the sample it is applied "
            "at, as the PID FMU does; study.loops.run_loop's feedthrough), the law searched on the bench observer "
            "(`python -m l1_pneumatic_cosim.study.friction_damping --search --feedthrough`), rounded (poles "
            f"{'/'.join(f'{p:g}' for p in FEEDTHROUGH_POLES)}, obs_w0 {FEEDTHROUGH_W0:g}), gives "
            + ", ".join(f"{_cell(got[t], t)} ({trajectory_text(t)})" for t in TRAJECTORIES)
            + f": {_feedthrough_badness(latency)} of its targets, against "
            + " / ".join(f"x{badness(bench_searched[t], t):.2f}" for t in TRAJECTORIES)
            + " without (on target with feedthrough: " + (", ".join(on) if on else "neither") + "). ")


def off_friction_note(off: dict, fixed: dict, default: dict) -> str:
    """Whether the damping law searched with feedthrough could be a default: its runs without friction
    (friction_damping.off_friction_runs) on target or not, and on the nominal plant against `l1-bench`
    and the default (fixed, default: trajectory -> their nominal bench runs)."""
    misses = [(name, t) for (name, t), m in off.items() if not on_target(m, t)]
    grid = {case.name: case.grid for case in cases() if case.grid is not None}
    worst = max(off, key=lambda k: badness(off[k], k[1]))
    nominal = {t: off[("nominal", t)] for t in TRAJECTORIES}
    worse = [t for t in TRAJECTORIES if nominal[t]["mean_abs_e"] > fixed[t]["mean_abs_e"]]
    text = (f"Without friction the same law (feedthrough, poles {'/'.join(f'{p:g}' for p in FEEDTHROUGH_POLES)}, "
            f"obs_w0 {FEEDTHROUGH_W0:g}) is on target in {len(off) - len(misses)} of the {len(off)} runs on the "
            "nominal plant and the M x C_max grid (both references)")
    if misses:
        valves = sorted({grid[name][1] for name, _ in misses if name in grid})
        text += (f"; its worst is {worst[0]}, {trajectory_text(worst[1])}: {_cell(off[worst], worst[1])}, "
                 f"x{badness(off[worst], worst[1]):.2f}"
                 + (f", and every miss is at C_max {', '.join(f'{c:g}' for c in valves)}, whatever M: its G and K "
                    "are one plant's fit, and the valve's gain follows C_max" if len(valves) == 1
                    and all(name in grid for name, _ in misses) else ""))
    text += ("; on the nominal plant it gives " + " / ".join(f"{nominal[t]['mean_abs_e']:.2e}" for t in TRAJECTORIES)
             + " m (0.2π / 0.4π), against `l1-bench`'s " + " / ".join(f"{fixed[t]['mean_abs_e']:.2e}" for t in TRAJECTORIES)
             + " and the default's " + " / ".join(f"{default[t]['mean_abs_e']:.2e}" for t in TRAJECTORIES) + ". ")
    if misses or worse:
        text += ("So it is no default as it stands: it would need its G and K learned per plant"
                 + (", and on the nominal plant it is less accurate than `l1-bench` at "
                    + ", ".join(map(trajectory_text, worse)) if worse else "") + ".")
    return text


def latency_note(encoder_runs: dict, latency: dict, bench_searched: dict, step: float = 1e-3) -> str:
    """What encoder_table and the damping law on late exact states show: whether the chatter with dry
    friction is the encoder's noise, and what one sample of delay on v and a does. bench_searched:
    trajectory -> the run of the damping law searched on the bench observer (its table's last row)."""
    quiet, chatter = _du_ratios(encoder_runs, False), _du_ratios(encoder_runs, True)
    on_fine = [f"{what.split(' (')[0]} ({trajectory_text(t)})" for what in ENCODER_ROWS
               for t in TRAJECTORIES if on_target(encoder_runs[(what, ENCODER_FINE, True, t)], t)]
    late_off = _late_off(latency)
    late = "; ".join(f"{trajectory_text(t)}: " + ", ".join(
        f"{_late_text(d)} {_cell(latency[('delay', d, t)], t)}" for d in DELAYS) for t in TRAJECTORIES)
    title = ("What limits the bench laws: latency, not resolution." if latency_limited(encoder_runs, latency)
             else "What limits the bench laws: a finer encoder and late states.")
    text = (f"**{title}** The same laws with an encoder {bench_resolution() / ENCODER_FINE:.0f} times finer "
            f"({_encoder_text(ENCODER_FINE)} instead of {_encoder_text(bench_resolution())}; the pressures as the "
            f"bench's; the table): without friction their du_rms falls to x{quiet[0]:.2f}-x{quiet[1]:.2f} of the bench "
            f"encoder's, the quantiser's noise gone; with dry friction it stays at x{chatter[0]:.2f}-x{chatter[1]:.2f} "
            "(on target with friction on the finer encoder: " + (", ".join(on_fine) if on_fine else "none") + "). "
            + ("So their chatter with friction is not the sensor's noise. " if chatter[0] > CHATTER_LEFT else
               f"So a finer encoder takes off more than {100 * (1 - CHATTER_LEFT):.0f} % of some friction run's "
               "chatter. ")
            + f"The damping law on the plant's exact v and a (poles {'/'.join(f'{p:g}' for p in POLES)}, dry "
            f"friction), given those of each sample or older ones: {late}. ")
    if not late_off:
        return (text + "A sample of delay does not take it off target where it is on target without. "
                + _delayed_search_sentence(latency, bench_searched)
                + _feedthrough_sentence(latency, bench_searched).rstrip())
    return (text + f"One sample ({step * 1e3:g} ms) of delay takes it off target at "
            f"{', '.join(map(trajectory_text, late_off))}, where it is on target without. An estimate from y sampled "
            f"every {step * 1e3:g} ms sees a change of the acceleration only through y, by Δa Ts^2 / 2 in the first "
            "sample, so it cannot give v and a of the sample they change in"
            + ("; what the bench laws lack with dry friction is that, which no finer encoder gives. "
               if chatter[0] > CHATTER_LEFT else ". ")
            + _delayed_search_sentence(latency, bench_searched)
            + _feedthrough_sentence(latency, bench_searched).rstrip())


def model_gain_note(runs: dict) -> str:
    """What dry friction does to the model gain of the default without its hunting floor (bench):
    Omega_hat over the metric window with and without friction, how much of the time the floor
    k_hf gain_hf sets it rather than the velocity term k_vel gain_vel, what holding it higher does
    (the FLOORS_HELD rows of runs, friction_table's), and what the hunting floor does with it."""
    d = fmu_defaults()
    k_vel, k_hf = float(d["k_vel"]), float(d["k_hf"])
    parts, free_means, hunted = [], [], []
    for t in TRAJECTORIES:
        stats = []
        t0, t1 = Scenario(trajectory=t, sensing="bench").metric_window()
        sig = trace(t, "bench", plant=FRICTION)
        w = (sig["t"] >= t0) & (sig["t"] <= t1)
        hunted.append(f"{float(np.mean(sig['Omega'][w])):.1f} at {t}")
        for plant in ((), FRICTION):
            sig = trace(t, "bench", plant=plant, overrides=tuple(NO_HUNTING_FLOOR.items()))
            w = (sig["t"] >= t0) & (sig["t"] <= t1)
            floor_sets = np.mean(k_hf * sig["gain_hf"][w] > k_vel * sig["gain_vel"][w])
            stats.append((float(np.mean(sig["Omega"][w])), float(np.min(sig["Omega"][w])),
                          float(np.max(sig["Omega"][w])), float(floor_sets)))
        (free, *_), (mean, lo, hi, floor_sets) = stats
        free_means.append(free)
        parts.append(f"at {t} {mean:.1f} (range {lo:.1f}-{hi:.1f}) against {free:.1f} without friction, the floor "
                     f"k_hf gain_hf setting it {100 * floor_sets:.0f} % of the time")
    rows = [NO_HUNT_WHAT] + [FLOOR_WHAT.format(lo, lo) for lo in FLOORS_HELD]
    held = "; ".join(f"at {t} du_rms " + " / ".join(f"{runs[(w, t)]['du_rms_all']:.3f}" for w in rows)
                     + " V, mean abs(e) " + " / ".join(f"{runs[(w, t)]['mean_abs_e']:.2e}" for w in rows) + " m, "
                     "comes to rest " + " / ".join(f"{runs[(w, t)]['stick_events']}" for w in rows) + " times"
                     for t in TRAJECTORIES)
    return ("Without its hunting floor, dry friction hardly moves the default's model gain: over the metric "
            "window Omega_hat averages "
            + "; ".join(parts) + ". What makes that law hunt is the low model gain it runs at for the accuracy, "
            f"{min(free_means):.1f}-{max(free_means):.1f} on this plant without friction, where `l1-bench` holds "
            f"{float(controller_spec(FIXED).parameters['Omega_n']):g}; the default's hunting floor raises it there "
            f"while the command hunts (Omega_hat averages {' and '.join(hunted)} with it). That law and the "
            "same held at "
            + " / ".join(f"{lo:g}" for lo in FLOORS_HELD) + " or above (rows of the table below): " + held
            + ". The Stribeck branch's negative damping (section \"The bench-sensing preset on the robustness "
            "scenarios\") makes each of these loops hunt; a higher gain makes it hunt less, and "
            + ("none of them is on target." if not any(on_target(runs[(w, t)], t) for w in rows for t in TRAJECTORIES)
               else "some are on target."))


def fast_summary(runs: dict) -> str:
    """The default's chatter away from the reversals (fast_share), in words: where a whole second
    at speed chatters (above TARGET_DU_RMS) and another is calm, both states are stable."""
    what = FRICTION_LEVERS[0][0]
    fast = 2e3 * dict(FRICTION)["v_s"]
    parts = []
    for t in TRAJECTORIES:
        m = runs[(what, t)]
        calm, busy = m["fast_second_du_rms"]
        verdict = ("the stick-slip carries on at that speed in some half-periods while others slide smoothly: "
                   "both are stable, and each reversal can start the cycle again" if calm <= TARGET_DU_RMS < busy
                   else "the chatter stays near the reversals" if busy <= TARGET_DU_RMS
                   else "the stick-slip carries on at that speed")
        parts.append(f"at {t} {100 * m['fast_du2_share']:.0f} % of its du^2 falls where |y_r'| > {fast:g} mm/s "
                     f"({100 * m['fast_time_share']:.0f} % of the run), where a whole second has du_rms "
                     f"{calm:.3f}-{busy:.3f} V: {verdict}")
    return f"Away from the reversals, for {what}: " + "; ".join(parts) + "."


def stop_runs(runs: dict) -> dict:
    """The rows of friction_table's runs that stop_cost_note prices: the default and `l1-bench` as
    shipped (the levers without overrides), keyed by (label, trajectory)."""
    shipped = [what for what, _, overrides in FRICTION_LEVERS if not overrides]
    return {(what.split(" (")[0], t): runs[(what, t)] for what in shipped for t in TRAJECTORIES}


def t4_note() -> str:
    """What the T4 line of the targets says after "missed": the row of the lever table nearest its
    targets in both trajectories (the smaller of the two trajectories' worst badness), by how much,
    and what the default and `l1-bench` spend per stop against what the budget allows (stop_prices)."""
    _, runs = friction_table()
    worst = {what: max(badness(runs[(what, t)], t) for t in TRAJECTORIES) for what, _, _ in FRICTION_LEVERS}
    nearest = min(worst, key=worst.get)
    prices = stop_prices(stop_runs(runs), run_grid()[0]).values()
    spans = {k: (min(p[k] for p in prices), max(p[k] for p in prices)) for k in ("per_stop", "allowed")}
    return (f"the nearest to target of the dry-friction table's rows in both trajectories is {nearest}: "
            + " / ".join(f"x{badness(runs[(nearest, t)], t):.2f}" for t in TRAJECTORIES)
            + f" of its targets ({' / '.join(trajectory_text(t) for t in TRAJECTORIES)}, the larger of mean abs(e) and "
            f"du_rms over its target); the default and `l1-bench` spend {spans['per_stop'][0]:.1f}-"
            f"{spans['per_stop'][1]:.1f} V^2 of du^2 a stop where the run's budget allows {spans['allowed'][0]:.2f}-"
            f"{spans['allowed'][1]:.2f} V^2 a stop (\"What each stop costs\"); " + damping_t4_clause()
            + latency_t4_clause() + friction_map.t4_clause())


def latency_t4_clause() -> str:
    """What the T4 line adds from the latency probe, if its runs say that latency limits (else nothing)."""
    latency = latency_runs()
    if not latency_limited(encoder_table()[1], latency):
        return ""
    return ("; what keeps the bench laws off target with dry friction is the delay of their v and a, not the "
            f"encoder (\"What limits the bench laws\": one {bench_resolution() / ENCODER_FINE:.0f} times finer leaves "
            "their chatter, one sample of delay takes the exact-state damping law off target; with direct "
            f"feedthrough, one sample less, the damping law searched for it is {_feedthrough_badness(latency)}"
            + "".join(f", on target at {trajectory_text(t)}" for t in TRAJECTORIES
                      if on_target(latency[("feedthrough-searched", t)], t)) + ")")


def friction_subsection(res: dict, img_dir) -> list[str]:
    """The subsection's Markdown lines; res: sensing -> study.bench_adaptive.comparison(sensing), whose
    dry-friction runs it quotes; the figure goes into img_dir."""
    fr = {s: [res[s]["mine"][(FRICTION_CASE, t)] for t in TRAJECTORIES] for s in BENCH_SENSINGS}
    fr_lines, fr_runs = friction_table()
    speed_lines, speed_runs = observer_speed_table()
    damping_lines, damping_runs = damping_table()
    encoder_lines, encoder_runs = encoder_table()
    oracle_lines, oracle_runs = oracle_table()
    retune = {s: scenario_runs(DEFAULT, s, RETUNE_OVERRIDES) for s in BENCH_SENSINGS}
    return [
        "### Dry friction", "",
        f"{FRICTION_CASE}: the default gives "
        + "; ".join(f"{SENSINGS[s].label}: " + ", ".join(_cell(m, t) for m, t in zip(fr[s], TRAJECTORIES))
                    for s in BENCH_SENSINGS)
        + "; `l1-bench`: " + ", ".join(_cell(res["bench"]["fixed"][(FRICTION_CASE, t)], t) for t in TRAJECTORIES)
        + ". " + model_gain_note(fr_runs) + " No part of this controller compensates friction: the fuzzy "
        "approximator and a dither are measured in the table below, and a Coulomb level learned from bench signals "
        "at the end of this subsection; none of them does the work, and none is on in the controller FMU. What each lever "
        "available here does (\"at rest\": the share of the run with |v| below the plant's v_t = 1 mm/s; \"comes "
        "to rest\": how many times the piston stops, where a smooth run stops once per reversal of the "
        "reference):", "",
        *fr_lines, "",
        friction_summary(fr_runs), "",
        dither_note(fr_runs, {t: fr_runs[(FIXED_WHAT, t)] for t in TRAJECTORIES}), "",
        *friction_map_part(img_dir), "",
        *speed_lines, "",
        observer_speed_note(speed_runs), "",
        damping_intro(), "",
        *damping_lines, "",
        damping_note(damping_runs), "",
        *encoder_lines, "",
        latency_note(encoder_runs, latency_runs(), {t: damping_runs[(SEARCHED_ROW, t)] for t in TRAJECTORIES}), "",
        off_friction_note(off_friction_runs(), {t: measure(FIXED, t, "bench") for t in TRAJECTORIES},
                          {t: measure(DEFAULT, t, "bench") for t in TRAJECTORIES}), "",
        stop_cost_note({t: force_rate_run(t) for t in TRAJECTORIES}, stop_runs(fr_runs), *run_grid()), "",
        retune_note(retune, {s: res[s]["mine"] for s in BENCH_SENSINGS}, {s: res[s]["fixed"] for s in BENCH_SENSINGS}),
        "",
        switch_note(FRICTION_RETUNE, {s: runs[(FRICTION_CASE, SWITCH_TRAJECTORY)] for s, runs in retune.items()}), "",
        fixed_search_note({s: scenario_runs(FIXED, s, FIXED_SEARCH_OVERRIDES) for s in BENCH_SENSINGS},
                          {s: res[s]["fixed"] for s in BENCH_SENSINGS}), "",
        "**An upper bound for friction compensation.** Whatever learns the friction (the fuzzy approximator on the "
        "velocity, an adaptive Coulomb/Stribeck model) can at best learn the plant's own curve. Here that curve is "
        "given, as the force rate it needs: u_ff = F_fric'(v) a / (M Omega), M Omega the valve's force rate per "
        "volt (swept upward from about the plant's own, the G fitted above), added to the law's command, which the law and its observer see (unless a row says the observer "
        "is told). v and a are the plant's exact states (an oracle no bench has) or the reference's derivatives "
        "(l1_pneumatic_cosim.study.friction_oracle; "
        "the Python reference of each law, the FMU's law, in the loop with the plant FMU):", "",
        *oracle_lines, "",
        oracle_note(oracle_runs, {t: fr_runs[(FRICTION_LEVERS[0][0], t)] for t in TRAJECTORIES},
                    {t: [measure(DEFAULT, t, "bench", {"plant.b_v": float(fmu_defaults("plant")["b_v"]) * (1 + x)},
                                 plant=FRICTION) for x in PERTURBATIONS] for t in TRAJECTORIES}), "",
        f"![the compensation against the plant's friction force over a reversal]({FIGURE_FRICTION})", "",
        figure_note(reversal_figure(img_dir / FIGURE_FRICTION, oracle_runs)), "",
        *learned_part(oracle_runs, img_dir),
    ]


def friction_map_part(img_dir) -> list[str]:
    """The paragraph on how much friction the default, the default without its hunting floor and
    `l1-bench` take (study.friction_map): its lead, the table over the Coulomb level and the
    Stribeck excess, the note that reads it, and the figure of the hunting floor at work (into img_dir)."""
    runs = {s: friction_map.map_runs(s) for s in BENCH_SENSINGS}
    hunting = friction_map.hunting_figure(img_dir / friction_map.FIGURE)
    return ["**How much friction the laws take.** The robustness case is one plant. Around it, the Coulomb "
            "level F_c and the Stribeck excess F_s - F_c (v_s 10 mm/s as there, the perturbation on; "
            "study.friction_map):", "",
            *friction_map.map_table(runs), "",
            friction_map.map_note(runs), "",
            f"![the hunting floor under dry friction]({friction_map.FIGURE})", "",
            friction_map.hunting_note(hunting)]


def learned_part(oracle_runs: dict, img_dir) -> list[str]:
    """The paragraph on friction learned from bench signals (study.friction_learned): its table, the
    note that reads it against the upper bound's uncompensated runs, the figure of the estimate, and the
    learned compensation against the plant's friction force over a reversal with its note."""
    lines, runs = learned_table()
    learned_figure(img_dir / FIGURE_LEARNED, runs)
    reversal = learned_reversal_figure(img_dir / FIGURE_LEARNED_REVERSAL, runs)
    uncompensated = {(law, t): oracle_runs[(law, None, None, t)] for law in BENCH_LAWS for t in TRAJECTORIES}
    return [
        "**Friction learned from bench signals.** The bench laws above, each with a Coulomb level learned at every "
        "sample (l1_pneumatic_cosim.study.friction_learned, a study probe in the Python reference: recursive least "
        "squares with 10 s of forgetting and F_c projected onto [0, 1000] N, on the residual of the force balance "
        "r = S_n (p_P - p_N) - M_n (a_hat + obs_c v_hat) - F_load against F_c tanh(v_hat / 2 mm/s), plus an "
        "offset when the load is unknown). F_load is the perturbation F_ext as a load cell would measure it (the "
        "controller FMU has no such input), or 0. The compensation is the learned curve's force rate "
        "F_c_hat tanh'(v / v_w) v' / v_w / (M_n Omega), the model gain Omega of each law, added to the command "
        "with the observer told:", "",
        *lines, "",
        learned_note(runs, uncompensated), "",
        f"![the Coulomb level learned from bench signals]({FIGURE_LEARNED})", "",
        reversal_note(reversal), "",
        f"![the learned compensation against the plant's friction force over a reversal]({FIGURE_LEARNED_REVERSAL})",
        "",
    ]
