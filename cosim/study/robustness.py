"""The scenarios where adaptation should matter, and the controllers compared on them.

Every scenario runs at both trajectories with the perturbation on, metrics over [5, 15] s:

    nominal                       the paper's plant
    grid M x C_max                plant.M in {8.5, 17, 34} kg x plant.C_max in {6e-9, 1e-8, 1.4e-8}
                                  (the input gain of s' scales with C_max / M: 0.35x ... 2.8x nominal)
    dry friction                  F_c 100 N, F_s 150 N, v_s 0.01 m/s (v_t 1e-3 m/s)
    payload 17 -> 34 kg at 7.5 s  plant.M changed during the run (--at 7.5:plant.M=34)
    supply 7 -> 5 bar at 7.5 s    plant.p_s changed during the run (--at 7.5:plant.p_s=5e5)

`specs()` lists the runs of `controllers` (l1_pneumatic_cosim.loop presets) on every scenario, `table()` the
Markdown of the results: one row per scenario, one column per controller.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from l1_pneumatic_cosim.loop import Scenario
from l1_pneumatic_cosim.loop.paper_values import TARGET_DU_RMS, TARGET_MEAN_ABS_E
from l1_pneumatic_cosim.study.runs import StudySpec

MASSES = (8.5, 17.0, 34.0)
C_MAXES = (6e-9, 1e-8, 1.4e-8)
FRICTION = (("F_c", 100.0), ("F_s", 150.0), ("v_s", 0.01))
CHANGE_AT = 7.5
FRICTION_CASE = "dry friction (F_c 100 N, F_s 150 N)"
#: the controllers of the robustness table (l1_pneumatic_cosim.loop.CONTROLLERS keys)
CONTROLLERS = ("l1-v5", "l1-gamma0", "l1-v3", "l1-linear", "l1-paper", "pid")
TRAJECTORIES = ("0.2pi", "0.4pi")


@dataclass(frozen=True)
class Case:
    name: str
    plant: tuple = ()                          # plant parameters for the whole run
    events: tuple = ()                         # (t, "plant.x", value) during the run
    grid: tuple | None = field(default=None)   # (M, C_max) for the grid points


def cases() -> list[Case]:
    out = [Case("nominal")]
    for m, c in itertools.product(MASSES, C_MAXES):
        if (m, c) != (17.0, 1e-8):
            out.append(Case(f"M {m:g} kg, C_max {c:g}", (("C_max", c), ("M", m)), grid=(m, c)))
    out.append(Case(FRICTION_CASE, FRICTION))
    out.append(Case("payload 17 -> 34 kg at 7.5 s", events=((CHANGE_AT, "plant.M", 34.0),)))
    out.append(Case("supply 7 -> 5 bar at 7.5 s", events=((CHANGE_AT, "plant.p_s", 5e5),)))
    return out


def friction_free_names() -> list[str]:
    """The names of the cases of cases() without dry friction, in their order."""
    return [c.name for c in cases() if c.name != FRICTION_CASE]


def plant_cases() -> list[Case]:
    """The cases of cases() without friction or a jump: the nominal plant and the M x C_max grid."""
    return [case for case in cases() if case.grid is not None or case.name == "nominal"]


def specs(controllers=CONTROLLERS, fmu_dir=None, extra: dict | None = None, sensing: str = "exact") -> list[StudySpec]:
    """One run per controller x case x trajectory; extra: controller key -> its parameters
    (for variants under study that are not presets); sensing: what the controllers measure
    (a key of l1_pneumatic_cosim.loop.sensing.SENSINGS)."""
    out = []
    for key, case, traj in itertools.product(controllers, cases(), TRAJECTORIES):
        preset, params = key, ()
        if extra and key in extra:
            preset, params = extra[key]
        sc = Scenario(trajectory=traj, events=case.events, sensing=sensing)
        out.append(StudySpec(preset, sc, params=tuple(sorted(dict(params).items())), plant=case.plant,
                             fmu_dir=None if fmu_dir is None else str(fmu_dir), tag=f"{case.name}|{key}"))
    return out


def by_case(rows) -> dict[tuple[str, str, str], dict]:
    """(case name, controller key, trajectory) -> row."""
    return {(*r["tag"].split("|"), r["trajectory"]): r for r in rows}


def on_target(r: dict) -> bool:
    """Smooth and on the paper's numbers (the tracking target)."""
    return (bool(r.get("finite")) and r["mean_abs_e"] <= TARGET_MEAN_ABS_E[r["trajectory"]]
            and r["du_rms"] <= TARGET_DU_RMS)


def _cell(r: dict) -> str:
    if not r.get("finite"):
        return "diverged"
    mark = "" if on_target(r) else " ✗"
    # an unhealthy run (l1_pneumatic_cosim.loop.metrics.health, the columns of every sweep row) says why
    unhealthy = f" (unhealthy: {r.get('health_issue')})" if r.get("healthy") is False else ""
    return f"{r['mean_abs_e']:.2e} / {r['max_abs_u']:.1f} / {r['du_rms']:.3f}{mark}{unhealthy}"


def table(rows, labels: dict[str, str], controllers=CONTROLLERS) -> list[str]:
    """Markdown lines: per trajectory, one row per case, a cell per controller:
    mean |e| (m) / max |u| (V) / du_rms (V), ✗ where the target is missed."""
    index = by_case(rows)
    out = []
    for traj in TRAJECTORIES:
        out += [f"**{traj.replace('pi', ' pi')} rad/s** (cells: mean abs(e) m / max abs(u) V / du_rms V; "
                f"✗: not on target, i.e. mean abs(e) > {TARGET_MEAN_ABS_E[traj]:g} m or du_rms > {TARGET_DU_RMS:g} V; "
                "unhealthy: what `cosim run` would warn about)",
                "", "| scenario | " + " | ".join(labels[k] for k in controllers) + " |",
                "|---|" + "---|" * len(controllers)]
        for case in cases():
            out.append(f"| {case.name} | " + " | ".join(_cell(index[(case.name, k, traj)]) for k in controllers) + " |")
        out.append("")
    return out


def counts(rows, controllers=CONTROLLERS) -> dict[str, tuple[int, int]]:
    """controller -> (runs on target, runs)."""
    index = by_case(rows)
    out = {}
    for k in controllers:
        sel = [index[(c.name, k, t)] for c in cases() for t in TRAJECTORIES]
        out[k] = (sum(on_target(r) for r in sel), len(sel))
    return out


def ratio(rows, a: str, b: str, case: str) -> float:
    """Geometric mean over the trajectories of mean |e| of a / mean |e| of b in a case."""
    index = by_case(rows)
    return float(np.sqrt(np.prod([index[(case, a, t)]["mean_abs_e"] / index[(case, b, t)]["mean_abs_e"]
                                  for t in TRAJECTORIES])))


def smooth(r: dict) -> bool:
    return bool(r.get("finite")) and r["du_rms"] <= TARGET_DU_RMS


def targets(rows, key: str = "l1-v5", twin: str = "l1-gamma0") -> list[tuple[str, bool, str]]:
    """The targets of an adaptive controller against its fixed twin on these scenarios:
    (target, met?, evidence). 1: on target everywhere; 2: the twin a fair fixed law (at most
    1.5x worse at nominal); 3: 2x better than the twin, or smooth where the twin is not, in at
    least two scenarios."""
    index = by_case(rows)
    misses = [f"{c.name} at {t}" for c in cases() for t in TRAJECTORIES if not on_target(index[(c.name, key, t)])]
    fair = ratio(rows, twin, key, "nominal")
    wins = []
    for c in cases():
        mine = [index[(c.name, key, t)] for t in TRAJECTORIES]
        theirs = [index[(c.name, twin, t)] for t in TRAJECTORIES]
        if all(smooth(r) for r in mine) and not all(smooth(r) for r in theirs):
            wins.append(f"{c.name} (the twin chatters, `{key}` does not)")
        elif ratio(rows, twin, key, c.name) >= 2.0:
            wins.append(f"{c.name} ({ratio(rows, twin, key, c.name):.2f}x)")
    return [
        ("smooth and on the paper's numbers in every scenario", not misses,
         "all runs on target" if not misses else "missed: " + ", ".join(misses)),
        ("the fixed twin is fair: at most 1.5x worse on the nominal plant", fair <= 1.5,
         f"twin / adaptive = {fair:.2f} at nominal"),
        ("at least 2x better than the twin, or smooth where it chatters, in two scenarios or more", len(wins) >= 2,
         ("in " + "; ".join(wins)) if wins else "in none"),
    ]
