"""How much dry friction the bench laws take (docs/tracking-study.md, "Dry friction").

The robustness study's friction case is one plant, F_c 100 N and F_s 150 N (v_s 10 mm/s), where
every law tried misses. This module maps the plants around it: the Coulomb level F_c (the sliding
friction) and the Stribeck excess F_s - F_c (how far the break-away force lies above it; its fall
with speed over v_s is the negative damping that makes a loop hunt), on a grid. On each plant it
runs the default, the default without its hunting floor (the ablation of the part that acts on
friction) and `l1-bench` on both references under both bench sensings, the perturbation on, and
scores each run as the robustness runs are scored (study.bench_sensing.badness: the larger
of mean |e| and du_rms over its target; a run that saturates after start-up is infinitely bad).
"""
from __future__ import annotations

import numpy as np

from l1_pneumatic_cosim.loop.paper_values import TARGET_DU_RMS, TARGET_MEAN_ABS_E
from l1_pneumatic_cosim.loop.sensing import SENSINGS
from l1_pneumatic_cosim.study.bench_sensing import BENCH_SENSINGS, TRAJECTORIES, badness, measure
from l1_pneumatic_cosim.study.default_runs import DEFAULT, FIXED, NO_HUNTING_FLOOR
from l1_pneumatic_cosim.study.robustness import FRICTION

#: the Coulomb levels (N) and Stribeck excesses F_s - F_c (N) of the grid; the robustness case is
#: F_c 100 N with an excess of 50 N
COULOMB = (50.0, 100.0, 200.0)
EXCESS = (0.0, 5.0, 10.0, 20.0, 30.0, 50.0)
#: the key of the default without its hunting floor (default_runs.NO_HUNTING_FLOOR) in the runs
NO_FLOOR = "l1, no hunting floor"
#: the laws mapped: (key, controller, overrides, its name in the text)
LAWS = ((DEFAULT, DEFAULT, {}, "the default"),
        (NO_FLOOR, DEFAULT, NO_HUNTING_FLOOR, "the default without its hunting floor (hunt_floor 0)"),
        (FIXED, FIXED, {}, "`l1-bench`"))
NAMES = {key: name for key, _, _, name in LAWS}


def friction_plant(coulomb: float, excess: float) -> tuple:
    """The plant settings of one grid point: the robustness case's friction with F_c and F_s moved."""
    return tuple({**dict(FRICTION), "F_c": float(coulomb), "F_s": float(coulomb + excess)}.items())


def map_runs(sensing: str) -> dict:
    """{(controller, F_c, excess, trajectory): measure()'s metrics} over the grid."""
    return {(key, c, x, t): measure(controller, t, sensing, overrides, plant=friction_plant(c, x))
            for key, controller, overrides, _ in LAWS for c in COULOMB for x in EXCESS for t in TRAJECTORIES}


def worst(runs: dict, law: str, coulomb: float, excess: float) -> float:
    """The larger badness of the two references' runs of one law on one plant (1 or below: on target in both)."""
    return max(badness(runs[(law, coulomb, excess, t)], t) for t in TRAJECTORIES)


def worst_term(runs: dict, law: str, coulomb: float, excess: float) -> str:
    """Which target the worse run of worst() is furthest over: "e" (mean abs(e)) or "du" (du_rms)."""
    t = max(TRAJECTORIES, key=lambda t: badness(runs[(law, coulomb, excess, t)], t))
    m = runs[(law, coulomb, excess, t)]
    return "e" if m["mean_abs_e"] / TARGET_MEAN_ABS_E[t] >= m["du_rms_all"] / TARGET_DU_RMS else "du"


def largest_excess(runs: dict, law: str, coulomb: float) -> float | None:
    """The largest Stribeck excess of the grid up to which (every smaller one included) the law is on
    target in both references at this Coulomb level; None if it misses even without an excess."""
    held = None
    for x in EXCESS:
        if worst(runs, law, coulomb, x) > 1.0:
            break
        held = x
    return held


def _score(runs: dict, law: str, coulomb: float, excess: float) -> str:
    b = worst(runs, law, coulomb, excess)
    return "sat" if b == float("inf") else f"x{b:.2f} {worst_term(runs, law, coulomb, excess)}" + ("" if b <= 1.0 else " ✗")


def map_table(runs_by_sensing: dict) -> list[str]:
    """The table: a row per sensing and Coulomb level, a column per excess, each cell the worse
    badness over the two references of each law of LAWS."""
    lines = ["| sensing | F_c | " + " | ".join(f"F_s - F_c = {x:g} N" for x in EXCESS) + " |",
             "|---|---|" + "---|" * len(EXCESS)]
    for s, runs in runs_by_sensing.items():
        for c in COULOMB:
            cells = [" / ".join(_score(runs, key, c, x) for key, *_ in LAWS) for x in EXCESS]
            lines.append(f"| {s} | {c:g} N | " + " | ".join(cells) + " |")
    return lines


def _held_text(x: float | None) -> str:
    return "none (off target without one)" if x is None else f"{x:g} N"


def _comparison(runs_by_sensing: dict) -> str:
    """In how many rows (sensing, Coulomb level) each law reaches the larger excess (largest_excess)."""
    reach = lambda x: -1.0 if x is None else x  # noqa: E731  (off target without an excess: below 0 N)
    rows = [(reach(largest_excess(runs, DEFAULT, c)), reach(largest_excess(runs, FIXED, c)))
            for runs in runs_by_sensing.values() for c in COULOMB]
    fixed_more, default_more = sum(f > d for d, f in rows), sum(d > f for d, f in rows)
    text = (f"{NAMES[FIXED]} reaches the larger excess in {fixed_more} of the {len(rows)} rows, {NAMES[DEFAULT]} in "
            f"{default_more}, the two the same one in {len(rows) - fixed_more - default_more}")
    if fixed_more and not default_more:
        text += f": on a cylinder with marked stiction {NAMES[FIXED]} is the better choice of the two"
    elif default_more and not fixed_more:
        text += f": {NAMES[DEFAULT]} takes at least {NAMES[FIXED]}'s excess everywhere"
    return text


def map_note(runs_by_sensing: dict) -> str:
    """What the table shows, in numbers: how far each law's on-target region reaches along each axis."""
    parts = []
    for s, runs in runs_by_sensing.items():
        per_law = [f"{name}, " + ", ".join(f"{_held_text(largest_excess(runs, key, c))} at F_c {c:g} N"
                                          for c in COULOMB) for key, _, _, name in LAWS]
        parts.append(f"{SENSINGS[s].label}: " + "; ".join(per_law))
    coulomb_only = {s: [c for c in COULOMB if worst(runs, DEFAULT, c, 0.0) <= 1.0] for s, runs in runs_by_sensing.items()}
    case_level = dict(FRICTION)["F_c"]     # the robustness case's: is it its level or its excess that it misses by?
    level = ("the Stribeck excess, the break-away force above the sliding one, not the friction's level"
             if all(case_level in cs for cs in coulomb_only.values())
             else "the friction's level as well as its Stribeck excess")
    return ("Each cell: the worse of the two references' badness (the larger of mean abs(e) and du_rms over its "
            "target, e or du saying which), " + " / ".join(NAMES[k] for k, *_ in LAWS) + "; ✗ off target, sat: saturating "
            "after 1 s "
            "(`python -m l1_pneumatic_cosim.study.friction_map`; F_s - F_c = 50 N at F_c 100 N is the robustness "
            "case). The largest Stribeck excess on target in both references, every smaller one included: "
            + ". ".join(parts) + ". With Coulomb friction alone (F_s = F_c) the default is on target "
            + " and ".join((f"at F_c {', '.join(f'{c:g}' for c in cs)} N" if cs else "at none of the levels")
                           + f" ({s})" for s, cs in coulomb_only.items())
            + f". What takes the default off target is {level}; " + _comparison(runs_by_sensing) + ".")


#: the figure of the hunting floor at work (docs/), its plants (the Stribeck excess at the robustness
#: case's Coulomb level, N) and its reference
FIGURE = "tracking-study-friction-hunting.png"
FIGURE_EXCESS, FIGURE_TRAJECTORY = (20.0, 50.0), "0.2pi"
HUNTING_RECORD = ("controller.chatter", "controller.Omega_floor", "controller.Omega_hat")


def hunting_run(excess: float, overrides: dict, trajectory: str = FIGURE_TRAJECTORY) -> dict:
    """One bench run of the default at the robustness case's Coulomb level and this excess, with the
    hunting detector's signals: t, chatter, Omega_floor, Omega_hat, u."""
    from l1_pneumatic_cosim.loop import Scenario, run_closed_loop
    plant = {f"plant.{k}": v for k, v in friction_plant(dict(FRICTION)["F_c"], excess)}
    r = run_closed_loop(DEFAULT, Scenario(trajectory=trajectory, sensing="bench"), overrides={**plant, **overrides},
                        record=HUNTING_RECORD)
    d = r.data
    return {"t": d["time"], "chatter": d["controller.chatter"], "floor": d["controller.Omega_floor"],
            "Omega": d["controller.Omega_hat"], "u": d["u"]}


def hunting_figure(path) -> dict:
    """The hunting floor at work (bench, FIGURE_TRAJECTORY), a column per FIGURE_EXCESS: the command's
    chatter against hunt_level, and the model gain with its floor, beside the model gain without the
    floor. Returns per excess: the share of the time after gain_warmup that the command hunts, and
    the floor's mean and the model gain's mean with and without it over the metric window."""
    from l1_pneumatic_cosim import figure
    from l1_pneumatic_cosim.loop import Scenario
    from l1_pneumatic_cosim.study.default_runs import fmu_defaults
    d = fmu_defaults()
    level, warmup = float(d["hunt_level"]), float(d["gain_warmup"])
    t0, t1 = Scenario(trajectory=FIGURE_TRAJECTORY, sensing="bench").metric_window()
    fig, axes = figure.subplots(2, len(FIGURE_EXCESS), figsize=(11, 5.6), sharex=True)
    out = {}
    for col, x in enumerate(FIGURE_EXCESS):
        on, off = hunting_run(x, {}), hunting_run(x, NO_HUNTING_FLOOR)
        warm, window = on["t"] > warmup, (on["t"] >= t0) & (on["t"] <= t1)
        out[x] = {"hunting_share": float(np.mean(on["chatter"][warm] > level)),
                  "floor_mean": float(np.mean(on["floor"][window])), "Omega_mean": float(np.mean(on["Omega"][window])),
                  "Omega_mean_off": float(np.mean(off["Omega"][window]))}
        top, bottom = axes[0, col], axes[1, col]
        top.plot(off["t"], 1e3 * off["chatter"], "0.6", lw=0.7, label="without the floor")
        top.plot(on["t"], 1e3 * on["chatter"], "C3", lw=0.8, label="with it (the default)")
        top.axhline(1e3 * level, color="k", lw=0.8, ls="--", label=f"hunt_level {1e3 * level:g} mV")
        top.set_ylabel("chatter of the law's command (mV)")
        top.set_title(f"F_c {dict(FRICTION)['F_c']:g} N, F_s - F_c = {x:g} N", fontsize=8)
        bottom.plot(off["t"], off["Omega"], "0.6", lw=0.7, label="Omega_hat without the floor")
        bottom.plot(on["t"], on["Omega"], "C0", lw=0.8, label="Omega_hat with it")
        bottom.plot(on["t"], on["floor"], "C1--", lw=0.8, label="Omega_floor")
        bottom.set_ylabel("model gain (m/s^3/V)")
        bottom.set_xlabel("t (s)")
        for ax in (top, bottom):
            ax.legend(fontsize=6)
    fig.suptitle(f"bench sensing, {FIGURE_TRAJECTORY.replace('pi', ' pi')} rad/s: the hunting floor under dry friction",
                 fontsize=9)
    fig.tight_layout()
    figure.save(fig, path, reproducible=True)   # committed to docs: the same bytes whatever the matplotlib version
    return out


def hunting_note(summary: dict) -> str:
    """What the figure shows, in numbers."""
    return ("Over the run (figure; " + FIGURE_TRAJECTORY + ", bench) the command hunts "
            + "; ".join(f"{100 * s['hunting_share']:.0f} % of the time after the warm-up at an excess of {x:g} N, "
                        f"where the floor averages {s['floor_mean']:.1f} over the metric window and the model gain "
                        f"{s['Omega_mean']:.1f}, against {s['Omega_mean_off']:.1f} without the floor"
                        for x, s in summary.items())
            + ". The floor rises within a fraction of a second of each burst of stick-slip around the reversals "
            "and decays over the calm sliding between them; where the command still hunts at the floor's top, "
            "the floor is not enough to stop the stick-slip.")


def t4_clause() -> str:
    """What the T4 line adds from the map: how much Stribeck excess each law takes under bench sensing
    at the robustness case's Coulomb level, against the case's own."""
    runs, case = map_runs("bench"), dict(FRICTION)
    reach = {key: largest_excess(runs, key, case["F_c"]) for key, *_ in LAWS}
    return (f"; with less stiction the bench laws are on target (\"How much friction the laws take\": at F_c "
            f"{case['F_c']:g} N under bench sensing, " + ", ".join(
                f"{name} up to a Stribeck excess of {_held_text(reach[key])}" for key, _, _, name in LAWS)
            + f", where the case has {case['F_s'] - case['F_c']:g} N)")


def main(argv=None) -> int:
    runs = {s: map_runs(s) for s in BENCH_SENSINGS}
    for line in [*map_table(runs), "", map_note(runs)]:
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
