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

from l1_pneumatic_cosim.loop.paper_values import TARGET_DU_RMS, TARGET_MEAN_ABS_E
from l1_pneumatic_cosim.loop.sensing import SENSINGS
from l1_pneumatic_cosim.study.bench_sensing import BENCH_SENSINGS, TRAJECTORIES, badness, measure
from l1_pneumatic_cosim.study.default_runs import DEFAULT, FIXED
from l1_pneumatic_cosim.study.robustness import FRICTION

#: the Coulomb levels (N) and Stribeck excesses F_s - F_c (N) of the grid; the robustness case is
#: F_c 100 N with an excess of 50 N
COULOMB = (50.0, 100.0, 200.0)
EXCESS = (0.0, 5.0, 10.0, 20.0, 30.0, 50.0)
#: the default without its hunting floor (docs/model.md section 2.9): the ablation of the part that acts on friction
NO_FLOOR = "l1, no hunting floor"
#: the laws mapped: (key, controller, overrides, its name in the text)
LAWS = ((DEFAULT, DEFAULT, {}, "the default"),
        (NO_FLOOR, DEFAULT, {"controller.hunt_floor": 0.0}, "the default without its hunting floor (hunt_floor 0)"),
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
    names = NAMES
    reach = lambda x: -1.0 if x is None else x  # noqa: E731  (off target without an excess: below 0 N)
    rows = [(reach(largest_excess(runs, DEFAULT, c)), reach(largest_excess(runs, FIXED, c)))
            for runs in runs_by_sensing.values() for c in COULOMB]
    fixed_more, default_more = sum(f > d for d, f in rows), sum(d > f for d, f in rows)
    text = (f"{names[FIXED]} reaches the larger excess in {fixed_more} of the {len(rows)} rows, {names[DEFAULT]} in "
            f"{default_more}, the two the same one in {len(rows) - fixed_more - default_more}")
    if fixed_more and not default_more:
        text += f": on a cylinder with marked stiction {names[FIXED]} is the better choice of the two"
    elif default_more and not fixed_more:
        text += f": {names[DEFAULT]} takes at least {names[FIXED]}'s excess everywhere"
    return text


def map_note(runs_by_sensing: dict) -> str:
    """What the table shows, in numbers: how far each law's on-target region reaches along each axis."""
    names = NAMES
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
            "target, e or du saying which), " + " / ".join(names[k] for k, *_ in LAWS) + "; ✗ off target, sat: saturating "
            "after 1 s "
            "(`python -m l1_pneumatic_cosim.study.friction_map`; F_s - F_c = 50 N at F_c 100 N is the robustness "
            "case). The largest Stribeck excess on target in both references, every smaller one included: "
            + ". ".join(parts) + ". With Coulomb friction alone (F_s = F_c) the default is on target "
            + " and ".join((f"at F_c {', '.join(f'{c:g}' for c in cs)} N" if cs else "at none of the levels")
                           + f" ({s})" for s, cs in coulomb_only.items())
            + f". What takes the default off target is {level}; " + _comparison(runs_by_sensing) + ".")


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
    for line in [*map_table({s: map_runs(s) for s in BENCH_SENSINGS}), "",
                 map_note({s: map_runs(s) for s in BENCH_SENSINGS})]:
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
