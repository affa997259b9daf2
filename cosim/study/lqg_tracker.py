"""A law of another structure: an LQG tracker on the bench's position alone (docs/tracking-study.md,
"Another structure: an LQG tracker").

The study's bench laws estimate v and a with the bench observer (controller.observer), whose
bandwidth obs_w0 is set by hand. An LQG law instead takes the Kalman filter of the sensor's own
noise (the 1 µm quantiser, and the 2 µm rms of the noisy bench) and the LQR of a weight on the
error against du^2. Both come from study.friction_damping.lqg_loop, the Riccati design behind the
stabilization bound, on the force-rate model M a = F - b_v v, F' = G u - K v (ForceModel.fitted:
M and b_v the nominal plant's, G and K fitted on `l1-bench`'s dry-friction run), here about the
reference:

    x = (y - y_c, v - y_c', F - F_r, u - u_r),   F_r = M y_c'' + b_v y_c',   u_r = (F_r' + K y_c') / G,

F the net force on the piston. The Kalman filter's process noise on F carries what the model lacks
(the load, friction, its own errors), and the valve integrates the command into the force, so a
constant load leaves no offset. y_c is the reference through the damping law's soft start. Each
sample the filter corrects x with y, the law steps the command by du = -gain x, and the filter
predicts with the command held over the next step (the L1 FMU's timing: u is computed one sample
before the plant gets it; u_r is taken at the middle of that step).

`model` fixed is a law like `l1-bench`: one plant model for every plant. The per-plant model (M and
C_max of each plant, G taken as proportional to C_max) is an oracle: what an estimate of those two
numbers could give. `scheduled` designs the law and the filter at the Stribeck branch's slope
(study.bench_sensing.stribeck_damping) at the reference's speed, interpolated between SLOPE_POINTS
designs: a model that knows where the plant's friction is steepest.

A study probe in Python with the plant FMU (study.loops.run_loop), not part of the controller FMU.
`python -m l1_pneumatic_cosim.study.lqg_tracker --search` runs the grid that FRICTION_TUNING comes from.
"""
from __future__ import annotations

import dataclasses
import functools
import itertools

import numpy as np

from l1_pneumatic_cosim.loop import Scenario
from l1_pneumatic_cosim.loop.sensing import SENSINGS
from l1_pneumatic_cosim.study.bench_sensing import (TRAJECTORIES, _cell, badness, error_ratio, on_target,
                                                    stribeck_damping)
from l1_pneumatic_cosim.study.friction_damping import (FRICTION_PARAMS, SOFT_START, ForceModel, lqg_loop,
                                                       plant_u_max, soft_start_step)
from l1_pneumatic_cosim.study.friction_oracle import friction_metrics
from l1_pneumatic_cosim.study.loops import run_loop
from l1_pneumatic_cosim.study.robustness import FRICTION_CASE, cases, plant_cases

#: the weight on y - y_c (µm^2 against du^2 in V^2) and the process noise per step (µm, mm/s, N) of
#: the law tuned without friction (a hand choice: du_rms near the default's on the nominal plant)
TUNING = {"position_weight": 1e-6, "process_noise": (1e-3, 0.1, 0.3)}
#: the same law tuned for dry friction: the best of SEARCH_GRID (search(); its badness 2.1 at 0.2π)
FRICTION_TUNING = {"position_weight": 1e-8, "process_noise": (1e-3, 0.1, 1.0)}
#: search()'s grid: position_weight x the process noise of v (mm/s) x that of F (N)
SEARCH_GRID = ((1e-8, 1e-7, 1e-6), (0.1, 0.3, 1.0), (0.1, 0.3, 1.0))
#: the scheduled law's designs, at slopes evenly spread from 0 to the branch's steepest
SLOPE_POINTS = 25
#: the plant's C_max that ForceModel.fitted's G belongs to (the nominal plant's)
NOMINAL_C_MAX = 1e-8


def position_noise(sensing: str) -> float:
    """The rms noise (m) of the position a sensing gives: the quantiser's step / sqrt(12) and the
    noise added before it."""
    plant = SENSINGS[sensing].plant
    return float(np.hypot(plant.get("y_resolution", 0.0) / np.sqrt(12.0), plant.get("noise_std", 0.0)))


def plant_model(plant: dict | None = None) -> ForceModel:
    """ForceModel.fitted with M and G those of a plant of these settings (G in proportion to C_max)."""
    base, plant = ForceModel.fitted(), dict(plant or {})
    return dataclasses.replace(base, M=float(plant.get("M", base.M)),
                               G=base.G * (float(plant.get("C_max", NOMINAL_C_MAX)) / NOMINAL_C_MAX))


class LQGTracker:
    """The law of the module docstring as a study.loops LoopController (u a state, do_step per step)."""

    def __init__(self, model: ForceModel, h: float, y_noise: float, tuning: dict = TUNING,
                 scheduled: bool = False):
        self.model, self.u_max = model, plant_u_max()
        self.slopes = np.linspace(0.0, stribeck_damping(FRICTION_PARAMS), SLOPE_POINTS) if scheduled else np.zeros(1)
        designs = [lqg_loop(model, s, h, y_noise=y_noise, force_sensor=False, **tuning) for s in self.slopes]
        # in lqg_loop's units: x in µm, mm/s, N, V; z = (y in µm, the law's own u in V)
        self.A = np.array([q.A for q in designs])
        self.gain = np.array([q.gain[0] for q in designs])
        self.L = np.array([q.L for q in designs])
        self.C = designs[0].C
        self.soft = np.array([SOFT_START ** 3, 3 * SOFT_START ** 2, 3 * SOFT_START])
        self.E = soft_start_step(h, SOFT_START)
        self.eps = None
        self.x = np.zeros(4)
        self.u = 0.0
        self.u_r = None                                 # the feed-forward of the sample before

    def _design(self, speed: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, gain, L) at the branch's slope at this speed, linear between the designs."""
        if self.slopes.size == 1:
            return self.A[0], self.gain[0], self.L[0]
        s = stribeck_damping(FRICTION_PARAMS, abs(speed))
        j = int(np.clip(np.searchsorted(self.slopes, s) - 1, 0, self.slopes.size - 2))
        w = (s - self.slopes[j]) / (self.slopes[j + 1] - self.slopes[j])
        return tuple((1.0 - w) * arr[j] + w * arr[j + 1] for arr in (self.A, self.gain, self.L))

    def do_step(self, h: float, inputs) -> None:
        m = self.model
        ref = np.array([inputs["y_ref"], inputs["y_ref_d"], inputs["y_ref_dd"]])
        if self.eps is None:                            # the piston at rest where it is
            self.eps = ref - np.array([inputs["y"], 0.0, 0.0])
        c = ref - self.eps
        c3 = inputs["y_ref_ddd"] + self.soft @ self.eps
        A, gain, L = self._design(c[1])
        z = np.array([1e6 * (inputs["y"] - c[0]), self.x[3]])
        self.x = self.x + L @ (z - self.C @ self.x)
        u_r = (m.M * c3 + m.b_v * c[2] + m.K * c[1]) / m.G
        # the plant gets this command over the next step, [t + h, t + 2 h]: the feed-forward at its middle
        ahead = u_r + 1.5 * (u_r - (u_r if self.u_r is None else self.u_r))
        self.u_r = u_r
        self.u = float(np.clip(ahead + self.x[3] - gain @ self.x, -self.u_max, self.u_max))
        self.x = A @ self.x
        self.x[3] = self.u - ahead                      # the deviation the plant gets over the next step
        self.eps = self.E @ self.eps


def run(case_name: str, trajectory: str, sensing: str = "bench", model: str = "fixed", tuning: dict = TUNING,
        scheduled: bool = False) -> dict:
    """The tracker on a robustness case (study.robustness.cases, by name) and trajectory: the study's
    metrics (friction_metrics). model "fixed" (ForceModel.fitted) or "plant" (plant_model of the
    case's plant: the oracle); tuning: lqg_loop's position_weight and process_noise (TUNING,
    FRICTION_TUNING)."""
    key = tuple(sorted((k, tuple(np.atleast_1d(v).tolist())) for k, v in tuning.items()))
    return dict(_run(case_name, trajectory, sensing, model, key, scheduled))


@functools.lru_cache(maxsize=None)
def _run(case_name, trajectory, sensing, model, tuning: tuple, scheduled) -> dict:
    from l1_pneumatic_cosim.fmu import store
    case = {c.name: c for c in cases()}[case_name]
    sc = Scenario(trajectory=trajectory, sensing=sensing, events=case.events)
    law = LQGTracker(plant_model(dict(case.plant)) if model == "plant" else ForceModel.fitted(), sc.step,
                     position_noise(sensing), {k: v if len(v) > 1 else v[0] for k, v in tuning}, scheduled)
    sig = run_loop(sc, store.ensure_fmus([store.PLANT])[store.PLANT], {**SENSINGS[sensing].plant, **dict(case.plant)},
                   controller=law)
    return friction_metrics(sig, sc.metric_window(), law.u_max)


def search() -> list[tuple[float, dict]]:
    """Each point of SEARCH_GRID with dry friction (bench, both trajectories): (the worse badness,
    its tuning), best first."""
    out = []
    for weight, v_noise, force_noise in itertools.product(*SEARCH_GRID):
        tuning = {"position_weight": weight, "process_noise": (1e-3, v_noise, force_noise)}
        out.append((max(badness(run(FRICTION_CASE, t, tuning=tuning), t) for t in TRAJECTORIES), tuning))
    return sorted(out, key=lambda r: r[0])


def tracker_runs(sensings=("bench", "noisy-bench")) -> dict:
    """The runs of the section: the fixed model on the 24 robustness runs of each sensing, each
    plant's model on the nominal plant and the grid (bench), and the friction variants (bench)."""
    fixed = {s: {(c.name, t): run(c.name, t, s) for c in cases() for t in TRAJECTORIES} for s in sensings}
    per_plant = {(c.name, t): run(c.name, t, model="plant") for c in plant_cases() for t in TRAJECTORIES}
    friction = {"tuned": {t: run(FRICTION_CASE, t, tuning=FRICTION_TUNING) for t in TRAJECTORIES},
                "scheduled": {t: run(FRICTION_CASE, t, scheduled=True) for t in TRAJECTORIES}}
    return {"fixed": fixed, "plant": per_plant, "friction": friction}


def _hits(runs: dict) -> int:
    return sum(on_target(m, t) for (_, t), m in runs.items())


def _badness_text(m: dict, trajectory: str) -> str:
    b = badness(m, trajectory)
    return f"x{b:.2f}" if np.isfinite(b) else ("saturating" if m["finite"] else "diverging")


def t2_clause() -> str:
    """Why T2's yardstick stays `l1-bench` (the section's runs, cached)."""
    fixed = tracker_runs()["fixed"]
    return ("The yardstick stays `l1-bench`: the LQG tracker with one model, more accurate on the nominal plant, "
            "is on target in " + " / ".join(f"{_hits(r)} of {len(r)}" for r in fixed.values())
            + " runs (bench / noisy bench; section \"Another structure: an LQG tracker\").")


def per_plant_gain(res: dict) -> tuple[float, float]:
    """The range over the nominal plant and the grid of how much more accurate the tracker with each
    plant's model is than the default (bench; error_ratio)."""
    plant = tracker_runs()["plant"]
    ratios = [error_ratio(res["bench"]["mine"], plant, c.name) for c in plant_cases()]
    return min(ratios), max(ratios)


def summary_clause(res: dict) -> str:
    """The study summary's sentence on the tracker; res as for subsection."""
    fixed = tracker_runs()["fixed"]
    lo, hi = per_plant_gain(res)
    return ("A law of another structure, an LQG tracker on y alone (section \"Another structure: an LQG tracker\"), "
            f"is x{error_ratio(res['bench']['mine'], fixed['bench'], 'nominal'):.2f} more accurate than the default on "
            "the nominal plant with one model, but on target in "
            + " / ".join(str(_hits(r)) for r in fixed.values()) + " of 24; with each plant's model (an oracle) it is "
            f"x{lo:.2f}-x{hi:.2f} more accurate than the default on the grid, which makes an LQG law whose model the "
            "default's estimates set the next step (not built).")


def _tuning_text(tuning: dict) -> str:
    _, v, force = tuning["process_noise"]
    return (f"weight {tuning['position_weight']:g} V^2/µm^2 on the error, process noise {v:g} mm/s and {force:g} N "
            "a step on v and F")


def gain_ratio(case) -> float | None:
    """The input gain of s' of a grid plant over the nominal's (it scales with C_max / M); None off the grid."""
    if case.grid is None:
        return None
    m, c = case.grid
    return (c / NOMINAL_C_MAX) / (m / ForceModel.fitted().M)


def subsection(res: dict) -> list[str]:
    """The Markdown of "Another structure: an LQG tracker"; res: bench_adaptive.comparison of each
    bench sensing (the default's and `l1-bench`'s runs by (case, trajectory), and their hits)."""
    default_runs, fixed_law_runs = res["bench"]["mine"], res["bench"]["fixed"]
    r = tracker_runs()
    fixed, plant = r["fixed"]["bench"], r["plant"]
    names = [c.name for c in cases()]
    grid_names = [c.name for c in plant_cases()]

    def cells(runs, name):
        return " | ".join(_cell(runs[(name, t)], t) if (name, t) in runs else "" for t in TRAJECTORIES)
    table = ["| scenario (bench) | the default 0.2π | the default 0.4π | LQG, one model 0.2π | LQG, one model 0.4π "
             "| LQG, each plant's model (oracle) 0.2π | LQG, each plant's model (oracle) 0.4π |",
             "|---|---|---|---|---|---|---|"]
    table += [f"| {n} | {cells(default_runs, n)} | {cells(fixed, n)} | {cells(plant, n)} |" for n in names]
    fr = r["friction"]
    fr_rows = [("LQG, one model, tuned without friction (the table's)", {t: fixed[(FRICTION_CASE, t)] for t in TRAJECTORIES}),
               (f"LQG, one model, tuned for dry friction ({_tuning_text(FRICTION_TUNING)}: the best of a "
                f"{int(np.prod([len(g) for g in SEARCH_GRID]))}-point grid)", fr["tuned"]),
               ("LQG, one model, scheduled on the Stribeck branch's slope at the reference's speed", fr["scheduled"]),
               ("`l1-bench`", {t: fixed_law_runs[(FRICTION_CASE, t)] for t in TRAJECTORIES})]
    fr_table = ["| dry friction, bench sensing | 0.2π | 0.4π | badness 0.2π / 0.4π |", "|---|---|---|---|"]
    fr_table += [f"| {what} | " + " | ".join(_cell(m[t], t) for t in TRAJECTORIES)
                 + " | " + " / ".join(_badness_text(m[t], t) for t in TRAJECTORIES) + " |" for what, m in fr_rows]
    off = [(n, t) for (n, t), m in fixed.items() if n != FRICTION_CASE and not on_target(m, t)]
    off_names = sorted({n for n, _ in off}, key=names.index)
    ratios = {c.name: gain_ratio(c) for c in cases()}
    off_text = ", ".join(n + (f" (gain x{ratios[n]:.2f})" if ratios[n] is not None else "") for n in off_names)
    on_grid = [n for n in grid_names if ratios[n] is not None]
    extremes = {min(on_grid, key=ratios.get), max(on_grid, key=ratios.get)}
    where = ("the grid's lowest and highest input gain (of s', with C_max / M), the farthest from its model's"
             if set(off_names) == extremes else "where the plant's input gain (of s', with C_max / M) differs from its model's")
    nominal = [fixed[("nominal", t)] for t in TRAJECTORIES]
    noisy = r["fixed"]["noisy-bench"]
    vs_default = per_plant_gain(res)
    plant_bad = [badness(m, t) for (_, t), m in plant.items()]
    best_friction = min(max(badness(m[t], t) for t in TRAJECTORIES) for _, m in fr_rows[:3])
    lines = [
        "### Another structure: an LQG tracker", "",
        "The laws above estimate v and a with the bench observer, its bandwidth obs_w0 set by hand. An LQG law "
        "takes instead the Kalman filter of the encoder's own noise (the 1 µm quantiser's 0.29 µm rms; on the noisy "
        "bench with its 2 µm added) and the LQR of a weight on the error against du^2 "
        "(l1_pneumatic_cosim.study.lqg_tracker, a study probe in Python: the Riccati design of the stabilization "
        "bound in \"Dry friction\", about the reference, on the model the damping law inverts, the filter's process "
        "noise on the net force carrying what the model lacks, so a constant load leaves no offset; y alone, the "
        "command one sample late as "
        f"the L1 FMU gives it; {_tuning_text(TUNING)}). One model (M 17 kg, G {ForceModel.fitted().G:.0f} N/s per V) "
        "is a fixed law like `l1-bench`; each plant's model (its M, and G in proportion to its C_max) is an oracle: "
        "what an estimate of those two numbers could give.", "",
        *table, "",
        *fr_table, "",
        f"On the nominal plant the LQG law with one model gives {nominal[0]['mean_abs_e']:.2e} / "
        f"{nominal[1]['mean_abs_e']:.2e} m at du_rms {nominal[0]['du_rms_all']:.3f} / {nominal[1]['du_rms_all']:.3f} V "
        f"(bench; noisy bench {noisy[('nominal', '0.2pi')]['mean_abs_e']:.2e} / {noisy[('nominal', '0.4pi')]['mean_abs_e']:.2e} m "
        f"at {noisy[('nominal', '0.2pi')]['du_rms_all']:.3f} V), x{error_ratio(default_runs, fixed, 'nominal'):.2f} "
        f"more accurate than the default and x{error_ratio(fixed_law_runs, fixed, 'nominal'):.2f} than `l1-bench` "
        "(mean abs(e), the geometric mean over the trajectories, as in the comparison's last column). "
        f"But it is on target in {_hits(fixed)} of {len(fixed)} runs (bench) and {_hits(noisy)} of {len(noisy)} "
        f"(noisy bench), against the default's {res['bench']['hits']} / {res['noisy-bench']['hits']} and "
        f"`l1-bench`'s {res['bench']['fixed_hits']} / {res['noisy-bench']['fixed_hits']}. Besides dry friction it "
        f"misses (bench) {off_text}: {where}. "
        "An LQG law has no guaranteed stability margins (Doyle, 1978), and this one chatters or hunts at the valve's "
        "limits there: it is not a better fixed law than `l1-bench` over the robustness scenarios, and T2's "
        "yardstick stays `l1-bench`. "
        f"With each plant's model it is on target on the nominal plant and the whole grid (the worse of mean abs(e) "
        f"and du_rms over its target x{min(plant_bad):.2f}-x{max(plant_bad):.2f}), "
        f"x{min(vs_default):.2f}-x{max(vs_default):.2f} more accurate than the default. The default already reads "
        "the two numbers such a model needs: gain_hf follows C_max / M, and the velocity gain follows C_max, the mass "
        "not entering it (T3 below). An LQG law whose model they set is the next step in accuracy that these runs "
        "point to. It is not built. Nor would it meet dry friction: the nearest LQG law there is "
        f"x{best_friction:.2f} of its targets (`l1-bench` x{max(badness(fixed_law_runs[(FRICTION_CASE, t)], t) for t in TRAJECTORIES):.2f}), "
        "and the law designed at the branch's slope at the reference's speed scores "
        + " / ".join(_badness_text(fr["scheduled"][t], t) for t in TRAJECTORIES) + " (0.2π / 0.4π) against "
        + " / ".join(_badness_text(fixed[(FRICTION_CASE, t)], t) for t in TRAJECTORIES)
        + " for the same tuning without it: the reference's speed says where the branch is steepest, "
        "not when the piston sticks.", "",
    ]
    return lines


def main(argv=None) -> int:
    import argparse
    p = argparse.ArgumentParser(prog="python -m l1_pneumatic_cosim.study.lqg_tracker",
                                description="search the LQG tracker's tuning for dry friction over SEARCH_GRID "
                                            "(the study keeps the best as FRICTION_TUNING)")
    p.add_argument("--search", action="store_true", help="run the search and print every point, best first")
    args = p.parse_args(argv)
    if not args.search:
        p.print_help()
        return 0
    for worst, tuning in search():
        print(f"x{worst:.3f}  {tuning}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
