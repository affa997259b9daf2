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

from l1_pneumatic_cosim.controller.gain_estimator import GainEstimator, GainEstimatorParams
from l1_pneumatic_cosim.loop import Scenario
from l1_pneumatic_cosim.loop.sensing import SENSINGS
from l1_pneumatic_cosim.study.bench_sensing import (TRAJECTORIES, _cell, badness, error_ratio, hits, on_target,
                                                    stribeck_damping)
from l1_pneumatic_cosim.study.friction_damping import (FRICTION_PARAMS, ForceModel, SoftStart, lqg_loop, plant_u_max,
                                                      position_noise)
from l1_pneumatic_cosim.study.friction_oracle import friction_metrics
from l1_pneumatic_cosim.study.loops import run_loop
from l1_pneumatic_cosim.study.robustness import FRICTION_CASE, cases, friction_free_names, plant_cases

#: the weight on y - y_c (µm^2 against du^2 in V^2) and the process noise per step (µm, mm/s, N) of
#: the law tuned without friction (a hand choice: du_rms near the default's on the nominal plant)
TUNING = {"position_weight": 1e-6, "process_noise": (1e-3, 0.1, 0.3)}
#: the same law tuned for dry friction: the best of SEARCH_GRID (search(); its badness 2.1 at 0.2π)
FRICTION_TUNING = {"position_weight": 1e-8, "process_noise": (1e-3, 0.1, 1.0)}
#: search()'s grid: position_weight x the process noise of v (mm/s) x that of F (N)
SEARCH_GRID = ((1e-8, 1e-7, 1e-6), (0.1, 0.3, 1.0), (0.1, 0.3, 1.0))
#: the scheduled law's designs, at slopes evenly spread from 0 to the branch's steepest
SLOPE_POINTS = 25
#: EstimatedModelTracker's options (hand-tuned on the grid's corners: a soft start and a rising weight
#: keep the first seconds, while the estimates settle, smooth), the bounds on its model's G and M over the
#: nominal's, and how often its design is redone (samples) and how fast its model follows (s)
ESTIMATED = {"start_weight": 1e-9, "hold": 1.5, "ramp": 2.0, "redesign": 20, "model_tau": 0.5,
             "G_bounds": (0.4, 2.5), "M_bounds": (0.25, 4.0)}
#: the plant's C_max that ForceModel.fitted's G belongs to (the nominal plant's)
NOMINAL_C_MAX = 1e-8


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
        self.start = SoftStart(h)
        self.x = np.zeros(4)
        self.u = 0.0
        self.u_r = None                                 # the feed-forward of the sample before
        self.extra_held = 0.0       # what the command holds over the coming step beyond the law's (a dither)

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
        c, c3 = self.start.reference(inputs)
        A, gain, L = self._design(c[1])
        z = np.array([1e6 * (inputs["y"] - c[0]), self.x[3]])
        self.x = self.x + L @ (z - self.C @ self.x)
        u_r = (m.M * c3 + m.b_v * c[2] + m.K * c[1]) / m.G
        # the plant gets this command over the next step, [t + h, t + 2 h]: the feed-forward at its middle
        ahead = u_r + 1.5 * (u_r - (u_r if self.u_r is None else self.u_r))
        self.u_r = u_r
        self.u = float(np.clip(ahead + self.x[3] - gain @ self.x, -self.u_max, self.u_max))
        self.x = A @ self.x
        self.x[:3] += A[:3, 3] * self.extra_held       # the filter knows the whole command
        self.x[3] = self.u - ahead                      # the deviation the plant gets over the next step
        self.start.advance()


class EstimatedModelTracker(LQGTracker):
    """LQGTracker whose model follows variant 6's gain estimator (controller.gain_estimator, its
    50 mV, 15.6 Hz dither added to the command and known to the filter). On the model the velocity
    gain the estimator reads is G / K, and the high-frequency gain at the dither's w about
    G / (M - K / w^2) (the air spring takes K / w^2 off the mass there; b_v / w is small), so

        G = G_n r_vel,   M = m_s + (M_n - m_s) r_vel / r_hf,   m_s = K / w^2,

    with r each reading over the nominal plant's (`nominal`). G / G_n and M / M_n are clamped to
    ESTIMATED's bounds and low-passed over its model_tau, the design redone every `redesign`
    samples. Until `hold` s, while the estimates settle, it runs the soft design of start_weight;
    the weight then rises geometrically to `tuning`'s over `ramp` s. With record it keeps its
    readings (gain_vel, gain_hf) after each sample in `readings` (its calibration reads them)."""

    def __init__(self, model: ForceModel, h: float, y_noise: float, nominal: tuple[float, float],
                 tuning: dict = TUNING, options: dict | None = None, record: bool = False):
        o = {**ESTIMATED, **(options or {})}
        super().__init__(model, h, y_noise, {**tuning, "position_weight": o["start_weight"]})
        self.base, self.h, self.y_noise, self.tuning, self.o = model, h, y_noise, tuning, o
        self.nominal = nominal
        self.estimator = GainEstimator(GainEstimatorParams(Ts=h))
        self.ratios = None                              # (G / G_n, M / M_n) of the model, once adapted
        self.samples = 0
        self.readings = [] if record else None

    @classmethod
    def calibration(cls, model: ForceModel, h: float, y_noise: float, tuning: dict = TUNING) -> "EstimatedModelTracker":
        """The tracker for its own calibration: its model held at `model` (each reading over itself),
        the tuned weight from the start, its readings recorded (nominal_readings averages them)."""
        return cls(model, h, y_noise, (1.0, 1.0), tuning,
                   {"hold": float("inf"), "start_weight": tuning["position_weight"]}, record=True)

    def spring_mass(self) -> float:
        """K / w^2 at the dither's w: what the air spring takes off the mass in the high-frequency gain."""
        w = 2.0 * np.pi / (self.estimator.p.dither_N * self.h)
        return self.base.K / (w * w)

    def _redesign(self) -> None:
        o, est = self.o, self.estimator
        vel, hf = est.gain_vel / self.nominal[0], est.gain_hf / self.nominal[1]
        if vel <= 0.0 or hf <= 0.0:
            return
        spring = self.spring_mass()
        mass = spring + (self.base.M - spring) * vel / hf
        raw = np.array([np.clip(vel, *o["G_bounds"]), np.clip(mass / self.base.M, *o["M_bounds"])])
        step = 1.0 - np.exp(-o["redesign"] * self.h / o["model_tau"])
        self.ratios = raw if self.ratios is None else self.ratios + step * (raw - self.ratios)
        self.model = dataclasses.replace(self.base, G=self.base.G * self.ratios[0], M=self.base.M * self.ratios[1])
        rise = min(1.0, (self.samples * self.h - o["hold"]) / o["ramp"])
        weight = o["start_weight"] * (self.tuning["position_weight"] / o["start_weight"]) ** rise
        q = lqg_loop(self.model, 0.0, self.h, y_noise=self.y_noise, force_sensor=False,
                     **{**self.tuning, "position_weight": weight})
        self.A[0], self.gain[0], self.L[0] = q.A, q.gain[0], q.L

    def do_step(self, h: float, inputs) -> None:
        est = self.estimator
        # the estimator's sample: y and the command held over this step, with the phase of its dither
        est.update(float(inputs["y"]), float(inputs["y_ref"]), self.u, est.phasor(),
                   float(inputs["p_P"]) - float(inputs["p_N"]))
        self.samples += 1
        if self.readings is not None:
            self.readings.append((est.gain_vel, est.gain_hf))
        if self.samples * h > self.o["hold"] and self.samples % self.o["redesign"] == 0:
            self._redesign()
        super().do_step(h, inputs)
        self.extra_held = est.dither()                  # held with the law's command over the step after
        self.u = float(np.clip(self.u + self.extra_held, -self.u_max, self.u_max))


def run(case_name: str, trajectory: str, sensing: str = "bench", model: str = "fixed", tuning: dict = TUNING,
        scheduled: bool = False) -> dict:
    """The tracker on a robustness case (study.robustness.cases, by name) and trajectory: the study's
    metrics (friction_metrics). model "fixed" (ForceModel.fitted), "plant" (plant_model of the
    case's plant: the oracle) or "estimated" (EstimatedModelTracker); tuning: lqg_loop's
    position_weight and process_noise (TUNING, FRICTION_TUNING)."""
    return dict(_run(case_name, trajectory, sensing, model, _tuning_key(tuning), scheduled)[0])


def _law(case, sc: Scenario, sensing: str, model: str, tuning: dict, scheduled: bool) -> LQGTracker:
    noise = position_noise(sensing)
    if model == "estimated":
        return EstimatedModelTracker(ForceModel.fitted(), sc.step, noise, nominal_readings(), tuning)
    if model == "estimated-held":         # its calibration: the estimator runs, the model stays the nominal
        return EstimatedModelTracker.calibration(ForceModel.fitted(), sc.step, noise, tuning)
    return LQGTracker(plant_model(dict(case.plant)) if model == "plant" else ForceModel.fitted(), sc.step, noise,
                      tuning, scheduled)


@functools.lru_cache(maxsize=None)
def _run(case_name, trajectory, sensing, model, tuning: tuple, scheduled) -> tuple[dict, LQGTracker]:
    """(metrics, the law after the run)."""
    from l1_pneumatic_cosim.fmu import store
    case = {c.name: c for c in cases()}[case_name]
    sc = Scenario(trajectory=trajectory, sensing=sensing, events=case.events)
    law = _law(case, sc, sensing, model, {k: v if len(v) > 1 else v[0] for k, v in tuning}, scheduled)
    sig = run_loop(sc, store.ensure_fmus([store.PLANT])[store.PLANT], {**SENSINGS[sensing].plant, **dict(case.plant)},
                   controller=law)
    return friction_metrics(sig, sc.metric_window(), law.u_max), law


def _tuning_key(tuning: dict) -> tuple:
    return tuple(sorted((k, tuple(np.atleast_1d(v).tolist())) for k, v in tuning.items()))


@functools.lru_cache(maxsize=None)
def nominal_readings(window=(5.0, 15.0)) -> tuple[float, float]:
    """EstimatedModelTracker's calibration: the estimator's gain_vel and gain_hf on the nominal plant
    (bench, 0.2π), averaged over the window, the tracker's model held at the nominal one."""
    _, law = _run("nominal", "0.2pi", "bench", "estimated-held", _tuning_key(TUNING), False)
    t = np.arange(1, len(law.readings) + 1) * law.h
    keep = (t >= window[0]) & (t <= window[1])
    vel, hf = np.asarray(law.readings)[keep].mean(axis=0)
    return float(vel), float(hf)


def search() -> list[tuple[float, dict]]:
    """Each point of SEARCH_GRID with dry friction (bench, both trajectories): (the worse badness,
    its tuning), best first."""
    out = []
    for weight, v_noise, force_noise in itertools.product(*SEARCH_GRID):
        tuning = {"position_weight": weight, "process_noise": (1e-3, v_noise, force_noise)}
        out.append((max(badness(run(FRICTION_CASE, t, tuning=tuning), t) for t in TRAJECTORIES), tuning))
    return sorted(out, key=lambda r: r[0])


def tracker_runs(sensings=("bench", "noisy-bench")) -> dict:
    """The runs of the section: one model and the estimated model on the 24 robustness runs of each
    sensing, each plant's model on the nominal plant and the grid (bench), and the friction
    variants (bench)."""
    fixed = {s: {(c.name, t): run(c.name, t, s) for c in cases() for t in TRAJECTORIES} for s in sensings}
    estimated = {s: {(c.name, t): run(c.name, t, s, model="estimated") for c in cases() for t in TRAJECTORIES}
                 for s in sensings}
    per_plant = {(c.name, t): run(c.name, t, model="plant") for c in plant_cases() for t in TRAJECTORIES}
    friction = {"tuned": {t: run(FRICTION_CASE, t, tuning=FRICTION_TUNING) for t in TRAJECTORIES},
                "scheduled": {t: run(FRICTION_CASE, t, scheduled=True) for t in TRAJECTORIES}}
    return {"fixed": fixed, "estimated": estimated, "plant": per_plant, "friction": friction}


def _badness_text(m: dict, trajectory: str) -> str:
    b = badness(m, trajectory)
    return f"x{b:.2f}" if np.isfinite(b) else ("saturating" if m["finite"] else "diverging")


def _counts(runs_by_sensing: dict) -> str:
    return " / ".join(str(hits(r)) for r in runs_by_sensing.values())


def t2_clause() -> str:
    """Why T2's yardstick stays `l1-bench` (the section's runs, cached)."""
    fixed = tracker_runs()["fixed"]
    return ("The yardstick stays `l1-bench`: the LQG tracker with one model, more accurate on the nominal plant, "
            f"is on target in {_counts(fixed)} of 24 runs (bench / noisy bench; section \"Another structure: an "
            "LQG tracker\").")


def accuracy_gain(res: dict, runs: dict, names) -> tuple[float, float]:
    """The range over these scenarios of how much more accurate runs (bench, by (case, trajectory))
    are than the default (error_ratio)."""
    ratios = [error_ratio(res["bench"]["mine"], runs, n) for n in names]
    return min(ratios), max(ratios)


def summary_clause(res: dict) -> str:
    """The study summary's sentence on the tracker; res as for subsection."""
    r = tracker_runs()
    lo, hi = accuracy_gain(res, r["estimated"]["bench"], friction_free_names())
    return ("A law of another structure, an LQG tracker on y alone (section \"Another structure: an LQG tracker\"), "
            f"with one model is on target in {_counts(r['fixed'])} of 24; with its model set online from the "
            f"default's own gain estimator (a Python probe) in {_counts(r['estimated'])}, x{lo:.2f}-x{hi:.2f} more "
            "accurate than the default outside dry friction and far worse with it.")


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


def _table(res: dict, r: dict) -> list[str]:
    columns = (("the default", res["bench"]["mine"]), ("LQG, one model", r["fixed"]["bench"]),
               ("LQG, each plant's model (oracle)", r["plant"]), ("LQG, its model estimated", r["estimated"]["bench"]))
    lines = ["| scenario (bench) | " + " | ".join(f"{what} {t}" for what, _ in columns for t in ("0.2π", "0.4π")) + " |",
             "|---|" + "---|" * (2 * len(columns))]
    for c in cases():
        lines.append(f"| {c.name} | " + " | ".join(_cell(runs[(c.name, t)], t) if (c.name, t) in runs else ""
                                                   for _, runs in columns for t in TRAJECTORIES) + " |")
    return lines


def _friction_rows(res: dict, r: dict) -> list[tuple[str, dict]]:
    fr, fixed = r["friction"], r["fixed"]["bench"]
    return [("LQG, one model, tuned without friction (the table's)", {t: fixed[(FRICTION_CASE, t)] for t in TRAJECTORIES}),
            (f"LQG, one model, tuned for dry friction ({_tuning_text(FRICTION_TUNING)}: the best of a "
             f"{int(np.prod([len(g) for g in SEARCH_GRID]))}-point grid)", fr["tuned"]),
            ("LQG, one model, scheduled on the Stribeck branch's slope at the reference's speed", fr["scheduled"]),
            ("LQG, its model estimated", {t: r["estimated"]["bench"][(FRICTION_CASE, t)] for t in TRAJECTORIES}),
            ("`l1-bench`", {t: res["bench"]["fixed"][(FRICTION_CASE, t)] for t in TRAJECTORIES})]


def _off_text(runs: dict) -> str:
    """The scenarios other than dry friction that runs miss, each grid plant with its gain, and where they lie."""
    names = [c.name for c in cases()]
    ratios = {c.name: gain_ratio(c) for c in cases()}
    off = sorted({n for n in friction_free_names() for t in TRAJECTORIES if not on_target(runs[(n, t)], t)}, key=names.index)
    on_grid = [n for n in names if ratios[n] is not None]
    extremes = {min(on_grid, key=ratios.get), max(on_grid, key=ratios.get)}
    where = ("the grid's lowest and highest input gain (of s', with C_max / M), the farthest from its model's"
             if set(off) == extremes else "where the plant's input gain (of s', with C_max / M) differs from its model's")
    return ", ".join(n + (f" (gain x{ratios[n]:.2f})" if ratios[n] is not None else "") for n in off) + f": {where}"


def subsection(res: dict) -> list[str]:
    """The Markdown of "Another structure: an LQG tracker"; res: bench_adaptive.comparison of each
    bench sensing (the default's and `l1-bench`'s runs by (case, trajectory), and their hits)."""
    default_runs, fixed_law_runs = res["bench"]["mine"], res["bench"]["fixed"]
    r = tracker_runs()
    fixed, plant, est = r["fixed"]["bench"], r["plant"], r["estimated"]
    fr_rows = _friction_rows(res, r)
    fr_table = ["| dry friction, bench sensing | 0.2π | 0.4π | badness 0.2π / 0.4π |", "|---|---|---|---|"]
    fr_table += [f"| {what} | " + " | ".join(_cell(m[t], t) for t in TRAJECTORIES)
                 + " | " + " / ".join(_badness_text(m[t], t) for t in TRAJECTORIES) + " |" for what, m in fr_rows]
    nominal, noisy = [fixed[("nominal", t)] for t in TRAJECTORIES], r["fixed"]["noisy-bench"]
    plant_bad = [badness(m, t) for (_, t), m in plant.items()]
    oracle_lo, oracle_hi = accuracy_gain(res, plant, [c.name for c in plant_cases()])
    est_lo, est_hi = accuracy_gain(res, est["bench"], friction_free_names())
    worst = min((default_runs[(n, t)]["mean_abs_e"] / est["bench"][(n, t)]["mean_abs_e"], n, t)
                for n in friction_free_names() for t in TRAJECTORIES)
    est_du = [est["noisy-bench"][(n, t)]["du_rms_all"] for n in friction_free_names() for t in TRAJECTORIES]
    default_du = [res["noisy-bench"]["mine"][(n, t)]["du_rms_all"] for n in friction_free_names() for t in TRAJECTORIES]
    est_missed = {n for runs in est.values() for (n, t), m in runs.items() if not on_target(m, t)}
    n_vel, n_hf = nominal_readings()
    fr_laws = [_run(FRICTION_CASE, t, "bench", "estimated", _tuning_key(TUNING), False)[1] for t in TRAJECTORIES]
    spring = fr_laws[0].spring_mass()
    fr_hf = [law.estimator.gain_hf / n_hf for law in fr_laws]
    fr_m = [law.ratios[1] for law in fr_laws]
    lines = [
        "### Another structure: an LQG tracker", "",
        "The laws above estimate v and a with the bench observer, its bandwidth obs_w0 set by hand. An LQG law "
        "takes instead the Kalman filter of the encoder's own noise (the 1 µm quantiser's 0.29 µm rms; on the noisy "
        "bench with its 2 µm added) and the LQR of a weight on the error against du^2 "
        "(l1_pneumatic_cosim.study.lqg_tracker, a study probe in Python: the Riccati design of the stabilization "
        "bound in \"Dry friction\", about the reference, on the model the damping law inverts, the filter's process "
        "noise on the net force carrying what the model lacks, so a constant load leaves no offset; y alone, the "
        f"command one sample late as the L1 FMU gives it; {_tuning_text(TUNING)}). One model (M 17 kg, "
        f"G {ForceModel.fitted().G:.0f} N/s per V) is a fixed law like `l1-bench`; each plant's model (its M, and G in "
        "proportion to its C_max) is an oracle. The estimated model is the LQG law with the default's own gain "
        "estimator (controller.gain_estimator: its 50 mV dither, known to the filter, gain_hf and gain_vel): the "
        "velocity gain goes with G / K and the high-frequency gain at the dither's w with G / (M - K / w^2), so "
        f"G = G_n r_vel and M = m_s + (M_n - m_s) r_vel / r_hf with m_s = K / w^2 = {spring:.2f} kg, each r a reading "
        f"over the nominal plant's ({n_vel:.4f} m/s per V and {n_hf:.1f}, read "
        "by the same law with its model held), bounded to G x"
        f"{ESTIMATED['G_bounds'][0]:g}-{ESTIMATED['G_bounds'][1]:g} and M x{ESTIMATED['M_bounds'][0]:g}-"
        f"{ESTIMATED['M_bounds'][1]:g} of the nominal, low-passed over {ESTIMATED['model_tau']:g} s, the design redone "
        f"every {ESTIMATED['redesign']} samples; for its first {ESTIMATED['hold']:g} s, while the estimates settle, a soft "
        f"design (weight {ESTIMATED['start_weight']:g}) runs, its weight then rising to the tuned one over "
        f"{ESTIMATED['ramp']:g} s.", "",
        *_table(res, r), "",
        *fr_table, "",
        f"On the nominal plant the LQG law with one model gives {nominal[0]['mean_abs_e']:.2e} / "
        f"{nominal[1]['mean_abs_e']:.2e} m at du_rms {nominal[0]['du_rms_all']:.3f} / {nominal[1]['du_rms_all']:.3f} V "
        f"(bench; noisy bench {noisy[('nominal', '0.2pi')]['mean_abs_e']:.2e} / {noisy[('nominal', '0.4pi')]['mean_abs_e']:.2e} m "
        f"at {noisy[('nominal', '0.2pi')]['du_rms_all']:.3f} V), x{error_ratio(default_runs, fixed, 'nominal'):.2f} "
        f"more accurate than the default and x{error_ratio(fixed_law_runs, fixed, 'nominal'):.2f} than `l1-bench` "
        "(mean abs(e), the geometric mean over the trajectories, as in the comparison's last column). "
        f"But it is on target in {_counts(r['fixed'])} of 24 runs (bench / noisy bench), against the default's "
        f"{res['bench']['hits']} / {res['noisy-bench']['hits']} and `l1-bench`'s {res['bench']['fixed_hits']} / "
        f"{res['noisy-bench']['fixed_hits']}. Besides dry friction it misses (bench) {_off_text(fixed)}. An LQG law "
        "has no guaranteed stability margins (Doyle, 1978), and this one chatters or hunts at the valve's limits "
        "there: it is not a better fixed law than `l1-bench` over the robustness scenarios, and T2's yardstick stays "
        "`l1-bench`. With each plant's model it is on target on the nominal plant and the whole grid (the worse of "
        f"mean abs(e) and du_rms over its target x{min(plant_bad):.2f}-x{max(plant_bad):.2f}), "
        f"x{oracle_lo:.2f}-x{oracle_hi:.2f} more accurate than the default.", "",
        f"With its model estimated it is on target in {_counts(est)} of 24 runs (bench / noisy bench), missing "
        + (", ".join(sorted(est_missed)) if est_missed else "nothing")
        + f", and outside dry friction x{est_lo:.2f}-x{est_hi:.2f} more accurate than the default (bench; run by run "
        f"x{worst[0]:.2f} at the least, {worst[1]}, {worst[2].replace('pi', 'π')}), at "
        f"du_rms {min(est_du):.3f}-{max(est_du):.3f} V on the noisy bench against the default's "
        f"{min(default_du):.3f}-{max(default_du):.3f} V. So the default's two readings are enough for the more "
        "accurate law: what it gives away lies in the law it puts around them (one model gain, in an observer and "
        "a fixed linear law), not in the readings. With dry friction it is far worse than the default: there gain_hf "
        f"reads x{fr_hf[0]:.2f} / x{fr_hf[1]:.2f} the nominal plant's at 15 s (0.2π / 0.4π; the plant's mass is the "
        f"nominal), so its model's mass falls to x{fr_m[0]:.2f} / x{fr_m[1]:.2f} (its bound "
        f"x{ESTIMATED['M_bounds'][0]:g}), and the design made for that mass saturates; with the nominal mass, one "
        "model, it stays off target there too ("
        + " / ".join(_badness_text(fixed[(FRICTION_CASE, t)], t) for t in TRAJECTORIES) + "). It is a probe, not in the "
        f"controller FMU: it solves two Riccati equations every {ESTIMATED['redesign']} samples, for which the "
        "FMU's C code would need a Riccati solver or a table of designs.", "",
        "Nor does an LQG law meet dry friction: the nearest one there is "
        f"x{min(max(badness(m[t], t) for t in TRAJECTORIES) for _, m in fr_rows[:4]):.2f} of its targets (`l1-bench` "
        f"x{max(badness(fixed_law_runs[(FRICTION_CASE, t)], t) for t in TRAJECTORIES):.2f}), and the law designed at "
        "the branch's slope at the reference's speed scores "
        + " / ".join(_badness_text(r["friction"]["scheduled"][t], t) for t in TRAJECTORIES) + " (0.2π / 0.4π) against "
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
