"""A law that damps the Stribeck pole (docs/tracking-study.md, "Dry friction"): what it does with the
plant's exact states, and what the bench's sensors leave of it.

The valve sets the pressure force's rate: on the friction runs F' = G u - K v (G and K fitted by
study.friction_stops.force_rate_fit), and M a = F - b_v v - F_fric(v) - F_ext. The law linearises
that model by feedback, without its friction and its load:

    u = (M w + K v + b_v a) / G,   w = y_c''' + k2 (y_c'' - a) + k1 (y_c' - v) + k0 (y_c - y),

so that the error obeys e''' + k2 e'' + k1 e' + k0 e = (F_fric + F_ext)' / M, its poles the
roots of s^3 + k2 s^2 + k1 s + k0 (POLES). On the Stribeck branch the friction's negative damping
(study.bench_sensing.stribeck_damping, up to 4289 N s/m) takes that damping over M off k2 (the law
has cancelled b_v): with k2 above it the slow sliding stays stable. That takes an acceleration gain
k2 M / G in u (V per m/s^2), many times the shipped laws'.

y_c is the reference through a soft start: y_c = y_ref - eps, eps''' + 3 p eps'' + 3 p^2 eps' + p^3
eps = 0 from eps(0) = (y_ref(0) - y(0), y_ref'(0), y_ref''(0)), so the piston leaves rest at its own
position and follows y_ref once eps has decayed (p = SOFT_START: e^(-15) of it is left at 5 s).
With exact sensing v and a are the plant's states; with bench sensing they come from the bench
observer (controller.observer, m = 3, its q from the same model: (G u - K v - b_v a) / M, u the
command held over the step, as the controller FMU's observer takes it) at obs_w0.

How far any linear law could go from the bench's sensors: stabilization_bound, the least du_rms
that holds the branch linearised at a given slope (LQG in the limit of the least-energy
stabiliser, with the Kalman filter of the sensors' noise), and averaged_bound, that bound averaged
over the speeds the reference passes through.

latency_runs: the law on exact v and a one or two samples old (DampingLaw's delay), and on the bench
observer with the bench's encoder and a far finer one (what limits the bench laws: study.bench_friction).
off_friction_runs: the law searched with direct feedthrough on the plants without friction (whether it
could be a default).

search (python -m l1_pneumatic_cosim.study.friction_damping --search) looks for the poles and the
observer's obs_w0 that bring the law nearest to target with dry friction on the bench observer;
the study keeps what it prints as SEARCHED_POLES and SEARCHED_W0 and measures that law again.

A study probe in Python with the plant FMU (study.loops.run_loop), not part of the controller FMU.
"""
from __future__ import annotations

import collections
import functools
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from l1_pneumatic_cosim.controller.observer import Observer
from l1_pneumatic_cosim.loop import Scenario
from l1_pneumatic_cosim.loop.paper_values import TARGET_DU_RMS
from l1_pneumatic_cosim.loop.scenario import trajectory_text
from l1_pneumatic_cosim.loop.sensing import SENSINGS
from l1_pneumatic_cosim.study.bench_sensing import (TRAJECTORIES, _cell, badness, on_target, stribeck_damping,
                                                    stribeck_pole)
from l1_pneumatic_cosim.study.default_runs import fmu_defaults
from l1_pneumatic_cosim.study.friction_oracle import friction_loop, friction_metrics
from l1_pneumatic_cosim.study.friction_stops import force_rate_run, stable_sliding_speed
from l1_pneumatic_cosim.study.robustness import FRICTION, plant_cases

FRICTION_PARAMS = dict(FRICTION)

#: the error poles (1/s): one above the Stribeck pole, two for the tracking
POLES = (600.0, 30.0, 30.0)
#: the softest poles tried on the bench: k2 = 290, just above the 252 1/s the steepest friction takes off k2
SOFT_POLES = (260.0, 15.0, 15.0)
#: the ablation: k2 = 240, just below it
BELOW_POLES = (180.0, 30.0, 30.0)
#: the law searched for dry friction on the bench observer (search(); printed by
#: `python -m l1_pneumatic_cosim.study.friction_damping --search`): poles p1, p2 = p3, and obs_w0,
#: rounded (the friction runs are a rough landscape: the search's own point scores 1.20 at 0.2π,
#: this one 1.22 and its 1 % neighbours 1.22-1.24)
SEARCHED_POLES, SEARCHED_W0 = (307.9, 16.6, 16.6), 58.5
#: where the search starts: the softest poles tried, obs_w0 80
SEARCH_START = (SOFT_POLES[0], SOFT_POLES[1], 80.0)
#: the soft start's triple pole (1/s)
SOFT_START = 3.0
#: du2_phases counts a step as at a reversal from this long before the reference turns to this long after (s)
REVERSAL_WINDOW = (0.1, 0.25)


def gains(poles) -> tuple[float, float, float]:
    """(k2, k1, k0) of s^3 + k2 s^2 + k1 s + k0 = prod (s + p)."""
    _, k2, k1, k0 = np.poly([-p for p in poles])
    return float(k2), float(k1), float(k0)


def soft_start_step(h: float, p: float) -> np.ndarray:
    """The soft start's transition over one step h: eps(t + h) = E eps(t) for the state (eps, eps', eps'')."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-p ** 3, -3 * p ** 2, -3 * p]])
    return expm(A * h)


class SoftStart:
    """The soft start of the module docstring: y_c = y_ref - eps, eps from the piston at rest where
    the first sample finds it. reference(inputs) gives (y_c, y_c', y_c'') and y_c''' at a sample,
    advance() steps eps to the next."""

    def __init__(self, h: float, p: float = SOFT_START):
        self.gains = np.array([p ** 3, 3 * p ** 2, 3 * p])        # eps''' = -gains . eps
        self.E = soft_start_step(h, p)
        self.eps = None

    def reference(self, inputs) -> tuple[np.ndarray, float]:
        ref = np.array([inputs["y_ref"], inputs["y_ref_d"], inputs["y_ref_dd"]])
        if self.eps is None:                            # the piston at rest where it is
            self.eps = ref - np.array([inputs["y"], 0.0, 0.0])
        return ref - self.eps, inputs["y_ref_ddd"] + self.gains @ self.eps

    def advance(self) -> None:
        self.eps = self.E @ self.eps


@dataclass(frozen=True)
class ForceModel:
    """The plant model the law inverts: M a = F - b_v v, F' = G u - K v."""
    M: float
    b_v: float
    G: float
    K: float

    @classmethod
    @functools.lru_cache(maxsize=None)
    def fitted(cls, trajectory: str = "0.4pi") -> "ForceModel":
        """M and b_v the nominal plant's, G and K the force-rate fit on `l1-bench`'s friction run
        (computed once: the model is frozen)."""
        plant, fit = fmu_defaults("plant"), force_rate_run(trajectory)
        return cls(M=float(plant["M"]), b_v=float(plant["b_v"]), G=fit["G"], K=fit["K"])


def plant_u_max() -> float:
    """The valve command's saturation (V): the plant's u_max, where the law clamps its command."""
    return float(fmu_defaults("plant")["u_max"])


class DampingLaw:
    """The law of the module docstring as a study.loops LoopController (u a state, do_step per step);
    obs_w0 None: exact v and a from the inputs, `delay` samples late (0: those of this sample), else
    the bench observer at obs_w0 (rad/s)."""

    def __init__(self, model: ForceModel, poles=POLES, obs_w0: float | None = None, h: float = 1e-3,
                 soft_start: float = SOFT_START, u_max: float | None = None, delay: int = 0,
                 feedthrough: bool = False):
        if delay < 0 or (delay and obs_w0 is not None):
            raise ValueError("delay: a number of samples >= 0, for exact v and a only")
        self.model, self.u_max = model, plant_u_max() if u_max is None else u_max
        self.k2, self.k1, self.k0 = gains(poles)
        self.observer = Observer(obs_w0, h, 3) if obs_w0 is not None else None
        self.exact = collections.deque(maxlen=delay + 1)     # (v, a) of this sample and the `delay` before it
        self.feedthrough = feedthrough      # run with direct feedthrough: the u computed now is held over this step
        self.start = SoftStart(h, soft_start)
        self.u = 0.0

    def states(self, inputs) -> tuple[float, float]:
        """v and a: the inputs' (exact sensing) or the observer's, corrected with this sample's y."""
        if self.observer is None:
            self.exact.append((inputs["v"], inputs["a"]))
            return self.exact[0]                         # until `delay` samples have come: the first
        self.observer.correct(inputs["y"])
        return float(self.observer.x[1]), float(self.observer.x[2])

    def do_step(self, h: float, inputs) -> None:
        m = self.model
        before = self.u
        v, a = self.states(inputs)
        c, c3 = self.start.reference(inputs)
        w = c3 + self.k2 * (c[2] - a) + self.k1 * (c[1] - v) + self.k0 * (c[0] - inputs["y"])
        self.u = float(np.clip((m.M * w + m.K * v + m.b_v * a) / m.G, -self.u_max, self.u_max))
        self.start.advance()
        if self.observer is not None:
            held = self.u if self.feedthrough else before   # the command the plant gets over this step
            x = self.observer.x
            self.observer.predict((m.G * held - m.K * x[1] - m.b_v * x[2]) / m.M)


#: the table's rows: (label, poles, obs_w0 or None for exact v and a, sensing, dry friction)
ROWS = (
    ("exact v and a, no friction", POLES, None, "exact", False),
    ("exact v and a", POLES, None, "exact", True),
    ("exact v and a", BELOW_POLES, None, "exact", True),
    ("bench observer, obs_w0 150", POLES, 150.0, "bench", True),
    ("bench observer, obs_w0 150, no friction", POLES, 150.0, "bench", False),
    ("bench observer, obs_w0 80", SOFT_POLES, 80.0, "bench", True),
    ("bench observer, obs_w0 150", SOFT_POLES, 150.0, "bench", True),
    ("bench observer, obs_w0 80, no friction", SOFT_POLES, 80.0, "bench", False),
    (f"bench observer, obs_w0 {SEARCHED_W0:g}, searched for dry friction", SEARCHED_POLES, SEARCHED_W0, "bench", True),
)
#: ROWS' last: the searched law
SEARCHED_ROW = len(ROWS) - 1


def du2_phases(t, u, y_ref_d, v_stable: float, settle: float = 1.0) -> dict:
    """sum(du^2) (V^2) of a run by where the step falls: the start (t < settle), the reversals (from
    REVERSAL_WINDOW[0] before each sign change of y_ref' to REVERSAL_WINDOW[1] after it: the piston
    sticks and breaks away), the rest of the Stribeck band (|y_ref'| below v_stable, where sliding is
    unstable) and the sliding above it; "budget" is what du_rms 0.05 V allows over the run."""
    t, y_ref_d = np.asarray(t, dtype=float), np.asarray(y_ref_d, dtype=float)
    du2, ts, speed = np.diff(u) ** 2, t[1:], np.abs(y_ref_d[1:])
    turns = t[1:][np.sign(y_ref_d[1:]) != np.sign(y_ref_d[:-1])]
    before, after = REVERSAL_WINDOW
    reversing = np.zeros(ts.size, dtype=bool)
    for turn in turns:
        reversing |= (ts >= turn - before) & (ts < turn + after)
    late = ts >= settle
    rest = late & ~reversing
    return {"start": float(du2[~late].sum()), "reversals": float(du2[late & reversing].sum()),
            "band": float(du2[rest & (speed < v_stable)].sum()), "sliding": float(du2[rest & (speed >= v_stable)].sum()),
            "budget": TARGET_DU_RMS ** 2 * du2.size}


def run_law(poles, obs_w0: float | None, sensing: str, friction: bool, trajectory: str, delay: int = 0,
            plant: dict | None = None, feedthrough: bool = False) -> dict:
    """The damping law with these poles (obs_w0 None: exact v and a, `delay` samples late) on the
    trajectory (perturbation on, dry friction or the nominal plant, then `plant`'s settings; with
    direct feedthrough if asked): the study's metrics (study.bench_sensing: mean |e| over the window
    on the true position, du_rms over the run, saturation after 1 s) and du2_phases. Each run is
    made once: the plant settings it is keyed by are the sensing's with `plant`'s over them, so the
    sensing's own encoder asked for by name is the same run as without it."""
    settings = {**SENSINGS[sensing].plant, **(plant or {})}
    return dict(_run_law(tuple(poles), obs_w0, sensing, friction, trajectory, delay, tuple(sorted(settings.items())),
                         feedthrough))


@functools.lru_cache(maxsize=None)
def _run_law(poles: tuple, obs_w0, sensing, friction, trajectory, delay, settings: tuple, feedthrough) -> dict:
    scenario = Scenario(trajectory=trajectory, sensing=sensing)
    law = DampingLaw(ForceModel.fitted(), poles, obs_w0, scenario.step, delay=delay, feedthrough=feedthrough)
    sig = friction_loop(scenario, law, friction, dict(settings), feedthrough)
    t, u = sig["t"], sig["u"]
    y_ref_d = scenario.signals()["y_ref_d"](t)
    return {**friction_metrics(sig, scenario.metric_window(), law.u_max),
            "phases": du2_phases(t, u, y_ref_d, stable_sliding_speed(FRICTION_PARAMS, law.model.b_v)),
            "k_a": law.k2 * law.model.M / law.model.G}


def run(row: int, trajectory: str) -> dict:
    """run_law of ROWS[row] on the trajectory."""
    _, poles, obs_w0, sensing, friction = ROWS[row]
    return run_law(poles, obs_w0, sensing, friction, trajectory)


#: the latency probe: the damping law (POLES) on the plant's exact v and a, this many samples late
DELAYS = (0, 1, 2)
#: the law searched on exact v and a one sample late, at 0.2π (search_delayed(); printed by `python -m
#: l1_pneumatic_cosim.study.friction_damping --search-delayed`), rounded; where that search starts: the
#: law searched on the bench observer
DELAYED_POLES, DELAYED_START = (442.7, 7.05, 7.05), SEARCHED_POLES[:2]
#: the trajectory of the delayed search: at 0.4π the exact-state law saturates at the reversals on time too
DELAYED_TRAJECTORY = "0.2pi"
#: the law searched on the bench observer with direct feedthrough (search(feedthrough=True); printed by
#: `python -m l1_pneumatic_cosim.study.friction_damping --search --feedthrough`), rounded (its own point 1.15)
FEEDTHROUGH_POLES, FEEDTHROUGH_W0 = (255.9, 16.7, 16.7), 60.0
#: ... and on the bench observer at LATENCY_W0 (rad/s) with the bench's encoder and one of ENCODER_FINE (m)
LATENCY_W0, ENCODER_FINE = 150.0, 1e-9


def bench_resolution() -> float:
    """The bench's position resolution (m)."""
    return float(SENSINGS["bench"].plant["y_resolution"])


@functools.lru_cache(maxsize=None)
def latency_runs() -> dict:
    """The damping law (POLES) with dry friction on exact v and a `d` samples late, ("delay", d, t) ->
    run_law; and on the bench observer at LATENCY_W0 with the encoder's resolution r, with and
    without friction, ("encoder", r, friction, t) -> run_law; DELAYED_POLES one sample late at
    DELAYED_TRAJECTORY, ("delayed-searched", t); the law searched with direct feedthrough on the bench
    observer, ("feedthrough-searched", t)."""
    runs = {}
    for t in TRAJECTORIES:
        for d in DELAYS:
            runs[("delay", d, t)] = run_law(POLES, None, "exact", True, t, delay=d)
        if t == DELAYED_TRAJECTORY:
            runs[("delayed-searched", t)] = run_law(DELAYED_POLES, None, "exact", True, t, delay=1)
        runs[("feedthrough-searched", t)] = run_law(FEEDTHROUGH_POLES, FEEDTHROUGH_W0, "bench", True, t,
                                                    feedthrough=True)
        for r in (bench_resolution(), ENCODER_FINE):
            for friction in (False, True):
                runs[("encoder", r, friction, t)] = run_law(POLES, LATENCY_W0, "bench", friction, t,
                                                            plant={"y_resolution": r})
    return runs


def off_friction_runs() -> dict:
    """The law searched with direct feedthrough (FEEDTHROUGH_POLES, FEEDTHROUGH_W0) on the bench
    observer without friction, on the nominal plant and the M x C_max grid of the robustness
    scenarios: (case name, trajectory) -> run_law."""
    return {(case.name, t): run_law(FEEDTHROUGH_POLES, FEEDTHROUGH_W0, "bench", False, t, plant=dict(case.plant),
                                    feedthrough=True)
            for case in plant_cases() for t in TRAJECTORIES}


def search_badness(x, feedthrough: bool = False) -> float:
    """The search's objective at x = log(p1, p2, obs_w0) (p3 = p2): the worse of the two dry-friction
    runs' badness on the bench observer (study.bench_sensing.badness: 1 on the edge of the target)."""
    p1, p2, obs_w0 = np.exp(np.asarray(x, dtype=float))
    return max(badness(run_law((p1, p2, p2), obs_w0, "bench", True, t, feedthrough=feedthrough), t)
               for t in TRAJECTORIES)


def _nelder_mead_in_logs(objective, start, evaluations: int, *args) -> tuple[list[float], float, int]:
    """scipy's Nelder-Mead on objective(log x, *args) from `start`: the best x, its value and the
    evaluations it took (the searches' tolerances: 2 % in x, 0.005 in badness)."""
    from scipy.optimize import minimize
    res = minimize(objective, np.log(start), args=args, method="Nelder-Mead",
                   options={"maxfev": evaluations, "xatol": 0.02, "fatol": 0.005})
    return [float(v) for v in np.exp(res.x)], float(res.fun), int(res.nfev)


def search(start=SEARCH_START, evaluations: int = 70, feedthrough: bool = False) -> dict:
    """Nelder-Mead (scipy) on search_badness from `start` (p1, p2, obs_w0): the best law found (with
    direct feedthrough if asked). Each evaluation is two 15 s runs of the Python law (about 2 s); 70
    take about 2.5 minutes."""
    (p1, p2, obs_w0), best, n = _nelder_mead_in_logs(search_badness, start, evaluations, feedthrough)
    return {"poles": (p1, p2, p2), "obs_w0": obs_w0, "feedthrough": feedthrough, "badness": best, "evaluations": n}


def delayed_badness(x, delay: int = 1) -> float:
    """search_delayed's objective at x = log(p1, p2) (p3 = p2): the badness at DELAYED_TRAJECTORY of the
    law on exact v and a `delay` samples late (1e3 where it saturates or diverges: the simplex then
    still has an order)."""
    p1, p2 = np.exp(np.asarray(x, dtype=float))
    b = badness(run_law((p1, p2, p2), None, "exact", True, DELAYED_TRAJECTORY, delay=delay), DELAYED_TRAJECTORY)
    return b if np.isfinite(b) else 1e3


def search_delayed(start=DELAYED_START, evaluations: int = 40, delay: int = 1) -> dict:
    """Nelder-Mead (scipy) on delayed_badness from `start` (p1, p2): how near this law comes to
    target with no sensor noise and that latency alone. 40 evaluations take about a minute."""
    (p1, p2), best, n = _nelder_mead_in_logs(delayed_badness, start, evaluations, delay)
    return {"poles": (p1, p2, p2), "delay": delay, "badness": best, "evaluations": n}


def _row_label(row: int) -> str:
    label, poles, *_ = ROWS[row]
    k2 = gains(poles)[0]
    return f"poles {'/'.join(f'{p:g}' for p in poles)} (k2 {k2:g}), {label}"


def damping_table() -> tuple[list[str], dict]:
    """The table's Markdown lines and its runs, (row, trajectory) -> run()."""
    runs = {(i, t): run(i, t) for i in range(len(ROWS)) for t in TRAJECTORIES}
    lines = ["| the damping law, it measures | 0.2π: mean abs(e) / du_rms | 0.2π: du^2 start / reversals / "
             "band / sliding (V^2) | 0.4π: mean abs(e) / du_rms | 0.4π: du^2 start / reversals / band / sliding "
             "(V^2) |", "|---|---|---|---|---|"]
    for i in range(len(ROWS)):
        cells = []
        for t in TRAJECTORIES:
            r = runs[(i, t)]
            ph = r["phases"]
            cells += [_cell(r, t), " / ".join(f"{ph[k]:.1f}" for k in ("start", "reversals", "band", "sliding"))]
        lines.append(f"| {_row_label(i)} | " + " | ".join(cells) + " |")
    return lines, runs


def _row(label: str, poles) -> int:
    return next(i for i, r in enumerate(ROWS) if r[0] == label and r[1] == poles)


def valve_swing_time(model: ForceModel, u_max: float | None = None) -> float:
    """The least time (s) in which the valve turns the pressure force by 2 F_s (a reversal's turn
    of the friction, from +F_s to -F_s): 2 F_s / (G u_max), u_max the plant's by default."""
    return 2.0 * FRICTION_PARAMS["F_s"] / (model.G * (plant_u_max() if u_max is None else u_max))


def reference_stuck_time(trajectory: str, v_t: float) -> float:
    """How long (s) the reference's speed stays below the plant's v_t at a reversal: 2 v_t / (A w^2)."""
    sc = Scenario(trajectory=trajectory)
    return 2.0 * v_t / (sc.amplitude * sc.omega ** 2)


def damping_intro() -> str:
    model = ForceModel.fitted()
    return ("**A law that damps the Stribeck pole** (l1_pneumatic_cosim.study.friction_damping, a study probe in the "
            "Python reference with the plant FMU). It inverts the valve's force rate, F' = G u - K v (G "
            f"{model.G:.0f} N/s per V, K {model.K / 1000:.1f} kN/m: the fit above on `l1-bench`'s 0.4π run), and "
            "M a = F - b_v v, leaving its friction and load to the feedback: u = (M w + K v + b_v a) / G with "
            "w = y_c''' + k2 (y_c'' - a) + k1 (y_c' - v) + k0 (y_c - y), so that the error's poles are the three "
            "given. Their sum k2, the weight of the acceleration term, sits above what the branch's negative "
            "damping takes off it (below). y_c is the reference through a soft start: the piston leaves rest from "
            f"its own position, and y_c meets y_ref with a triple pole at {SOFT_START:g} 1/s. du^2 is split by "
            "where it falls: the first second, the reversals, the rest of the Stribeck band and the sliding above "
            "it (dry friction, perturbation on; the rows without friction are the nominal plant):")


def damping_note(runs: dict) -> str:
    """The paragraph under the table: what the exact states allow, what the bench's sensors cost."""
    model = ForceModel.fitted()
    pole, v_stable = stribeck_pole(FRICTION_PARAMS), stable_sliding_speed(FRICTION_PARAMS, model.b_v)
    steepest = stribeck_damping(FRICTION_PARAMS)
    v_t = float(fmu_defaults("plant")["v_t"])
    ex = {t: runs[(_row("exact v and a", POLES), t)] for t in TRAJECTORIES}
    below = {t: runs[(_row("exact v and a", BELOW_POLES), t)] for t in TRAJECTORIES}
    slow = {f: runs[(_row(f"bench observer, obs_w0 80{label}", SOFT_POLES), "0.2pi")]
            for f, label in ((True, ""), (False, ", no friction"))}
    fast = runs[(_row("bench observer, obs_w0 150, no friction", POLES), "0.2pi")]
    on = [f"{_row_label(i)}, {trajectory_text(t)}" for i in range(len(ROWS)) for t in TRAJECTORIES
          if ROWS[i][4] and on_target(runs[(i, t)], t)]
    swing = valve_swing_time(model)
    stuck = {t: reference_stuck_time(t, v_t) for t in TRAJECTORIES}
    phases = ex["0.4pi"]["phases"]
    steep, half = stabilization_bound(model, steepest), stabilization_bound(model, steepest / 2)
    steep_y = stabilization_bound(model, steepest, force_noise=1e3)      # the pressure force left out
    averaged = {t: averaged_bound(model, t) for t in TRAJECTORIES}
    share = phases["reversals"] / sum(phases[k] for k in ("start", "reversals", "band", "sliding"))
    return (
        f"Its acceleration gain k2 M / G is {ex['0.2pi']['k_a']:.1f} V per m/s^2 at k2 = {gains(POLES)[0]:g}. The "
        "friction's negative damping over M takes up to "
        f"{steepest / model.M:.0f} 1/s off k2 (the law cancels b_v; the plant's own pole, net of b_v, is {pole:.0f} "
        f"1/s), so holding the steepest part of the branch takes k2 above that, an acceleration gain of at least "
        f"{steepest / model.G:.1f}. "
        "With the plant's exact v and a, the band where sliding is unstable "
        f"(|y_ref'| below {1000 * v_stable:.1f} mm/s, away from the reversals: from {REVERSAL_WINDOW[0]:g} s before "
        f"the reference turns to {REVERSAL_WINDOW[1]:g} s after) costs "
        + " / ".join(f"{ex[t]['phases']['band']:.2f}" for t in TRAJECTORIES)
        + f" V^2 of du^2 (0.2π / 0.4π, of a {ex['0.2pi']['phases']['budget']:.1f} V^2 budget): the sliding holds, "
        "where every law of the lever table above stops the piston again and again. It is the acceleration term "
        f"that does it: with k2 = {gains(BELOW_POLES)[0]:g}, below what the friction takes off, the band costs "
        + " / ".join(f"{below[t]['phases']['band']:.1f}" for t in TRAJECTORIES)
        + " V^2. What is left is the reversals, "
        "where the friction turns from +F_s to -F_s while the piston is stuck and then breaks away: "
        + " / ".join(f"{ex[t]['phases']['reversals']:.1f}" for t in TRAJECTORIES)
        + f" V^2 after the first second. The valve needs at least {1000 * swing:.0f} ms to turn the force by 2 F_s "
        f"(at {plant_u_max():g} V), and the reference's speed stays below the plant's v_t for "
        + " / ".join(f"{1000 * stuck[t]:.0f}" for t in TRAJECTORIES)
        + " ms at a reversal: at 0.2π the law can follow the turn; at 0.4π it saturates, and the reversals hold "
        f"{100 * share:.0f} % of its du^2. From bench signals the same law takes v and a from the observer. At "
        "obs_w0 80, slower than the pole, it costs du_rms "
        f"{slow[True]['du_rms_all']:.3f} V at 0.2π with friction and {slow[False]['du_rms_all']:.3f} V without. "
        "At obs_w0 150, the observer's acceleration noise times that gain costs du_rms "
        f"{fast['du_rms_all']:.3f} V at 0.2π without any friction. "
        + _searched_sentence(runs)
        + " On target with dry friction: "
        + ("; ".join(on) if on else "none")
        + ". How far a linear law could go from these sensors: the least du_rms that holds the linearised branch "
        "(stabilization_bound: LQG in the limit of the least-energy stabiliser, its Kalman filter on y at 1 µm and "
        f"the pressure force) is {steep['du_rms']:.3f} V at the steepest slope ({steep_y['du_rms']:.3f} V from y "
        f"alone: the pressure force does not lower it) and {half['du_rms']:.4f} V at half of it; over the speeds the reference passes through, "
        "quasi-static, " + " / ".join(f"{averaged[t]:.3f}" for t in TRAJECTORIES)
        + f" V (0.2π / 0.4π), against the {TARGET_DU_RMS:g} V budget (with a process noise far below what an "
        "unknown friction and load make: the bound is optimistic). So the sensors alone do not rule out "
        "holding the Stribeck branch within the budget: this law's observer is what costs, and a law near the "
        "bound would have to know the friction's slope at each instant to schedule its filter and gains (a "
        "model of the friction, learned from bench signals, which this study has not built). This law holds "
        "the branch on the plant's exact states and not on its observer's; it is not in the controller FMU.")


def _searched_sentence(runs: dict) -> str:
    """What the search for dry friction on the bench observer found (the table's last row)."""
    got = {t: runs[(SEARCHED_ROW, t)] for t in TRAJECTORIES}
    p1, p2, w0 = SEARCH_START
    return ("Searched for dry friction (search: Nelder-Mead on the worse badness of the two friction runs, the "
            f"larger of mean abs(e) and du_rms over its target, from poles {p1:g}/{p2:g}/{p2:g} and obs_w0 {w0:g}), "
            f"the law it found, rounded (the table's last row: poles {'/'.join(f'{p:g}' for p in SEARCHED_POLES)}, k2 "
            f"{gains(SEARCHED_POLES)[0]:g}, obs_w0 {SEARCHED_W0:g}) gives "
            + ", ".join(f"{_cell(got[t], t)} ({trajectory_text(t)})" for t in TRAJECTORIES)
            + ", x" + " / x".join(f"{badness(got[t], t):.2f}" for t in TRAJECTORIES)
            + f" of its targets; at 0.2π its band still costs {got['0.2pi']['phases']['band']:.1f} V^2 of du^2: "
            "an observer slower than the branch's pole does not hold the sliding, and a faster one chatters more, "
            "which is not its noise (\"What limits the bench laws\").")


def damping_t4_clause() -> str:
    """What the targets' T4 line adds from this probe: where the damping law is on target with dry friction."""
    _, runs = damping_table()
    on = {sensing: [trajectory_text(t) for i, r in enumerate(ROWS) for t in TRAJECTORIES
                    if r[3] == sensing and r[4] and on_target(runs[(i, t)], t)] for sensing in ("exact", "bench")}
    return ("a law that damps the Stribeck pole (\"A law that damps the Stribeck pole\") is on target with dry "
            f"friction on the plant's exact states at {', '.join(on['exact']) or 'neither trajectory'}, and from "
            f"bench signals at {', '.join(on['bench']) or 'neither'} (searched for dry friction, x"
            + " / x".join(f"{badness(runs[(SEARCHED_ROW, t)], t):.2f}" for t in TRAJECTORIES) + ")")


#: the bound's process noise per step, in µm, mm/s and N (a small fraction of the sensors')
PROCESS_NOISE = 1e-3


def position_noise(sensing: str) -> float:
    """The rms noise (m) of the position a sensing gives: the quantiser's step / sqrt(12) and the
    noise added before it."""
    plant = SENSINGS[sensing].plant
    return float(np.hypot(plant.get("y_resolution", 0.0) / np.sqrt(12.0), plant.get("noise_std", 0.0)))


#: the bench's position noise (m rms: its 1 µm quantiser's); _pressure_force_noise gives its pressure force's
#: (S sqrt(2) 200 Pa, N rms)
Y_NOISE = position_noise("bench")


def _pressure_force_noise() -> float:
    plant = fmu_defaults("plant")
    return float(plant["S"]) * float(SENSINGS["bench"].plant["p_noise_std"]) * np.sqrt(2.0)


@dataclass(frozen=True)
class LQGLoop:
    """stabilization_bound's sampled loop, in µm, mm/s, N and V: x_{k+1} = A x_k + B du_k + w_k,
    z_k = C x_k + n_k (y, the pressure force, the law's own u), du_k = -gain x_k|k with the current
    estimate x_k|k = x_k|k-1 + L (z_k - C x_k|k-1), x_{k+1}|k = A x_k|k + B du_k; W and V the
    covariances of w and n."""
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    gain: np.ndarray
    L: np.ndarray
    W: np.ndarray
    V: np.ndarray


def lqg_loop(model: ForceModel, slope: float, h: float = 1e-3, y_noise: float = Y_NOISE,
             force_noise: float | None = None, process_noise=PROCESS_NOISE, position_weight: float = 1e-6,
             force_sensor: bool = True) -> LQGLoop:
    """The LQG law of stabilization_bound on the branch linearised where the friction's slope is
    -slope (N s/m): y' = v, M v' = F - (b_v - slope) v, F' = G u - K v, sampled at h with u held and
    applied one step after it is computed (the controller's u is its state), the law's input the
    step du; a weight position_weight on y (µm^2) against du^2 (V^2; the default 1e-6 is close to
    the least-energy stabiliser) and the Kalman filter of the sensors' noise (y_noise m rms,
    force_noise N rms, default the bench's; force_sensor False: y and the law's own u alone) and a
    process noise (process_noise per step in µm, mm/s and N: one number for all three, or a
    triple), by scipy's discrete Riccati solvers."""
    from scipy.linalg import solve_discrete_are
    force_noise = _pressure_force_noise() if force_noise is None else force_noise
    c = model.b_v - slope
    Ac = np.array([[0.0, 1.0, 0.0], [0.0, -c / model.M, 1.0 / model.M], [0.0, -model.K, 0.0]])
    held = np.zeros((4, 4))
    held[:3, :3], held[:3, 3] = Ac, (0.0, 0.0, model.G)
    Eh = expm(held * h)
    A = np.eye(4)                                      # (y, v, F, u applied): u_{k+1} = u_k + du_k
    A[:3, :3], A[:3, 3] = Eh[:3, :3], Eh[:3, 3]
    B = np.array([[0.0], [0.0], [0.0], [1.0]])
    rows = ((1e6, 0, 0, 0), (0, 0, 1.0, 0), (0, 0, 0, 1.0)) if force_sensor else ((1e6, 0, 0, 0), (0, 0, 0, 1.0))
    D = np.diag([1e6, 1e3, 1.0, 1.0])                  # in µm, mm/s, N, V: the Riccati solvers need it
    A, B, C = D @ A @ np.linalg.inv(D), D @ B, np.array(rows, dtype=float) @ np.linalg.inv(D)
    V = np.diag([(1e6 * y_noise) ** 2, force_noise ** 2, 1e-8] if force_sensor else [(1e6 * y_noise) ** 2, 1e-8])
    W = np.diag([*np.broadcast_to(np.asarray(process_noise, dtype=float), 3) ** 2, 1e-12])
    P = solve_discrete_are(A, B, np.diag([position_weight, 0.0, 0.0, 1e-9]), np.eye(1))
    gain = np.linalg.solve(np.eye(1) + B.T @ P @ B, B.T @ P @ A)
    Pf = solve_discrete_are(A.T, C.T, W, V)
    return LQGLoop(A=A, B=B, C=C, gain=gain, L=Pf @ C.T @ np.linalg.inv(C @ Pf @ C.T + V), W=W, V=V)


def stabilization_bound(model: ForceModel, slope: float, **options) -> dict:
    """The least du_rms (V) with which a linear law holds sliding on the Stribeck branch where the
    friction's slope is -slope (N s/m), from the bench's sensors: lqg_loop's law (options: its
    h and noise levels) in its stationary closed loop (a discrete Lyapunov equation). Returns du_rms
    and y_rms (m)."""
    from scipy.linalg import solve_discrete_lyapunov
    q = lqg_loop(model, slope, **options)
    n = q.A.shape[0]
    # the closed loop on (x, x_k|k-1); x_k|k = L C x + (I - L C) x_k|k-1 + L n, du = -gain x_k|k
    from_x, from_pred, from_noise = q.L @ q.C, np.eye(n) - q.L @ q.C, q.L
    du_x, du_pred, du_noise = -q.gain @ from_x, -q.gain @ from_pred, -q.gain @ from_noise
    Acl = np.block([[q.A + q.B @ du_x, q.B @ du_pred], [q.A @ from_x + q.B @ du_x, q.A @ from_pred + q.B @ du_pred]])
    Bn = np.vstack([q.B @ du_noise, q.A @ from_noise + q.B @ du_noise])
    Bw = np.vstack([np.eye(n), np.zeros((n, n))])
    if np.max(np.abs(np.linalg.eigvals(Acl))) >= 1.0:
        raise ValueError("the LQG loop is not stable")
    Sig = solve_discrete_lyapunov(Acl, Bn @ q.V @ Bn.T + Bw @ q.W @ Bw.T)
    du_state = np.hstack([du_x, du_pred])
    du_var = (du_state @ Sig @ du_state.T + du_noise @ q.V @ du_noise.T)[0, 0]
    return {"du_rms": float(np.sqrt(du_var)), "y_rms": float(np.sqrt(Sig[0, 0]) / 1e6)}


def averaged_bound(model: ForceModel, trajectory: str, points: int = 31, **noise) -> float:
    """stabilization_bound's du_rms averaged (in du^2) over one period of the reference, quasi-static:
    each sample at the Stribeck slope of the reference's speed there (where it is below b_v the
    branch is stable, and the bound is that of a stable plant)."""
    sc = Scenario(trajectory=trajectory)
    t = np.arange(0.0, 2.0 * np.pi / sc.omega, 1e-3)
    speeds = np.abs(sc.amplitude * sc.omega * np.cos(sc.omega * t))
    slopes = np.array([stribeck_damping(FRICTION_PARAMS, v) for v in speeds])
    grid = np.linspace(0.0, float(slopes.max()), points)
    du2 = np.array([stabilization_bound(model, g, **noise)["du_rms"] ** 2 for g in grid])
    return float(np.sqrt(np.mean(np.interp(slopes, grid, du2))))


def main(argv=None) -> int:
    import argparse
    import json
    p = argparse.ArgumentParser(prog="python -m l1_pneumatic_cosim.study.friction_damping",
                                description="search the damping law's poles and observer for dry friction on the "
                                            "bench observer (the study keeps the result as SEARCHED_POLES, "
                                            "SEARCHED_W0; with --feedthrough, FEEDTHROUGH_POLES and "
                                            "FEEDTHROUGH_W0), or its poles on exact v and a one sample late "
                                            "(DELAYED_POLES)")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--search", action="store_true", help="run the search and print the best law found")
    which.add_argument("--search-delayed", action="store_true",
                       help=f"search the poles on the plant's exact v and a one sample late, at {DELAYED_TRAJECTORY}")
    p.add_argument("--feedthrough", action="store_true",
                   help="with --search: the law with direct feedthrough (u from the sample it is applied at)")
    p.add_argument("--evaluations", type=int, default=None,
                   help="Nelder-Mead's evaluations (default 70 for --search, 40 for --search-delayed)")
    args = p.parse_args(argv)
    if args.feedthrough and not args.search:
        p.error("--feedthrough goes with --search")
    if args.search:
        print(json.dumps(search(evaluations=args.evaluations or 70, feedthrough=args.feedthrough)))
    elif args.search_delayed:
        print(json.dumps(search_delayed(evaluations=args.evaluations or 40)))
    else:
        p.print_help()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
