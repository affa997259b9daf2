"""Friction learned online from bench signals, and what compensating it does: a study probe of the
dry-friction subsection (study.bench_friction), not a part of the controller FMU.

The carriage's force balance (docs/model.md section 1.3) is S (p_P - p_N) = M a + b_v v + F_fric(v)
+ F_ext. With the controller's nominal S_n, M_n and viscous damping per unit mass obs_c, and the bench
observer's estimates v_hat, a_hat, the residual

    r_k = S_n (p_P - p_N) - M_n (a_hat + obs_c v_hat) - F_load,k

is the friction force plus what the nominal model and the estimates miss. F_load is the perturbation
F_ext when a load cell measures it (the controller FMU has no such input) and 0 when not. The
Coulomb level is learned by recursive least squares on

    r_k = F_c tanh(v_hat / v_w) + c + noise,

with exponential forgetting (memory Ts / (1 - forgetting)) and F_c projected onto [0, F_max] after
each update. c, a slowly varying remainder, is estimated only when the load is not measured: with
a load cell nothing slow is left for it, and between reversals (where tanh(v_hat / v_w) is
constant) it would take F_c's share. The Stribeck excess F_s - F_c is not in the model: a
batch fit (stribeck_fit) shows the observer's velocity cannot carry it. The learned curve is
compensated as the force rate it needs, u_ff = F_c_hat tanh'(v / v_w) v' / v_w / (M_n Omega), on the
observer's v_hat, a_hat or on the reference's y_r', y_r''; the observer takes the command without
u_ff (it is "told", as the oracle's best rows: study.friction_oracle).

The runs are the Python reference of each law (controller.L1FuzzyController) in the loop with the
plant FMU on the robustness study's dry-friction plant; learned_table(), learned_figure() (the estimate
over time) and learned_reversal_figure() (the learned compensation against the plant's friction force
over a reversal) put them in the study.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from l1_pneumatic_cosim.controller import L1Params
from l1_pneumatic_cosim.loop import Scenario
from l1_pneumatic_cosim.study.bench_sensing import _cell, on_target
from l1_pneumatic_cosim.study.friction_oracle import (BREAKAWAY_WINDOW, LAWS, FeedForwardL1, RecordingLoop,
                                                      finish_reversal_figure, first_reversal_after, friction_loop,
                                                      friction_metrics, friction_params, law_name,
                                                      plant_friction_force, reversal_column)
from l1_pneumatic_cosim.study.robustness import TRAJECTORIES

#: the bench laws the probe runs (keys of study.friction_oracle.LAWS)
BENCH_LAWS = ("l1", "l1-bench")
#: compensation sources: key -> (what, the smoothing velocity v_w of its tanh in m/s)
SOURCES = {"observer": ("on the observer's v_hat, a_hat", 2e-3),
           "reference": ("on the reference's y_r', y_r''", 1e-2)}
#: the statistics of F_c_hat are taken over this window (s): after the first reversals
STATS_WINDOW = (5.0, 15.0)
#: the Stribeck fit's window (s): after the start-up
FIT_START = 1.0
#: the reversal figure's half width (s) around the reference's reversal
LEARNED_REVERSAL_HALF_WIDTH = 0.25


@dataclass(frozen=True)
class LearnerParams:
    v_w: float = 2e-3          # m/s: the tanh smoothing of sign(v_hat) in the regressor
    forgetting: float = 0.9999  # per sample: a memory of Ts / (1 - forgetting) = 10 s at 1 ms
    P0: float = 1e4            # the start covariance of the parameters (N^2)
    F_max: float = 1000.0      # N: the projection bound of F_c
    offset: bool = False       # estimate the remainder c (the load unknown)


class CoulombLearner:
    """Recursive least squares with forgetting on r = F_c tanh(v / v_w) (+ c with params.offset);
    F_c projected onto [0, F_max] after each update. theta = (F_c, c) with the offset, else (F_c,);
    all start at 0."""

    def __init__(self, params: LearnerParams | None = None):
        self.params = params if params is not None else LearnerParams()
        n = 2 if self.params.offset else 1
        self.theta = np.zeros(n)
        self.P = np.eye(n) * self.params.P0

    @property
    def F_c(self) -> float:
        return float(self.theta[0])

    def update(self, r: float, v: float) -> float:
        """Takes one residual r at the velocity v; returns F_c after it."""
        p = self.params
        phi = np.array([math.tanh(v / p.v_w), 1.0][:self.theta.size])
        Pphi = self.P @ phi
        gain = Pphi / (p.forgetting + phi @ Pphi)
        self.theta = self.theta + gain * (r - phi @ self.theta)
        self.P = (self.P - np.outer(gain, Pphi)) / p.forgetting
        self.theta[0] = min(max(self.theta[0], 0.0), p.F_max)
        return self.F_c


def coulomb_slope(F_c: float, v: float, v_w: float) -> float:
    """d/dv of F_c tanh(v / v_w)."""
    th = math.tanh(v / v_w)
    return F_c * (1.0 - th * th) / v_w


class LearnedCoulombL1(FeedForwardL1):
    """A bench-sensing reference law that learns F_c at every sample (CoulombLearner on the residual
    of the force balance, module docstring) and, with a source, adds the learned curve's force rate
    to its command (FeedForwardL1, the observer told). F_load is set by LearnedLoop before each step
    (0: the load is not measured)."""

    def __init__(self, params: L1Params, source: str | None = None, learner: LearnerParams | None = None):
        if source is not None and source not in SOURCES:
            raise ValueError(f"unknown source {source!r}: one of {', '.join(SOURCES)}")
        if params.sensing != 1:
            raise ValueError("the learner takes the bench observer's estimates: sensing must be 1")
        super().__init__(params, told=True)
        self.source, self.learner = source, CoulombLearner(learner)
        self.F_load = 0.0
        self.samples = []      # per sample: F_c after it, v_hat, a_hat, the residual

    def _law_sample(self, y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a, p_P, p_N) -> None:
        p = self.params
        r = p.S_n * (float(p_P) - float(p_N)) - p.M_n * (a + p.obs_c * v) - self.F_load
        self.samples.append((self.learner.update(r, v), v, a, r))
        super()._law_sample(y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a, p_P, p_N)

    def feed_forward(self, v, a, y_ref_d, y_ref_dd) -> float:
        if self.source is None:
            return 0.0
        vv, aa = (v, a) if self.source == "observer" else (y_ref_d, y_ref_dd)
        p = self.params
        force_rate = p.M_n * (self.Omega_hat if p.variant == 6 else p.Omega_n)
        return coulomb_slope(self.learner.F_c, vv, SOURCES[self.source][1]) * aa / force_rate


class LearnedLoop(RecordingLoop):
    """RecordingLoop that hands a LearnedCoulombL1 the load force of each step (None: not measured)."""

    def __init__(self, ctrl: LearnedCoulombL1, load):
        super().__init__(ctrl)
        self.load, self.k = load, 0

    def do_step(self, h, inputs) -> None:
        self.ctrl.F_load = 0.0 if self.load is None else float(self.load[self.k])
        self.k += 1
        super().do_step(h, inputs)


@functools.lru_cache(maxsize=None)
def learned_run(law: str, trajectory: str, load_measured: bool, source: str | None = None) -> dict:
    """One run of a bench law of study.friction_oracle.LAWS with the learner: the metrics (as
    study.bench_sensing.measure); per step from t (the start of each step): F_c_hat, the observer's
    estimates with the residual (for stribeck_fit), the plant's velocity v, the command u held over
    the step, its compensation u_ff, and the true position y."""
    _, values, sensing, _, _ = LAWS[law]
    params = L1Params(**{**values, "sensing": 1})
    sc = Scenario(trajectory=trajectory, sensing=sensing)
    ctrl = LearnedCoulombL1(params, source, LearnerParams(offset=not load_measured))
    loop = LearnedLoop(ctrl, sc.sampled()["F_ext"] if load_measured else None)
    sig = friction_loop(sc, loop)
    F_c, v, a, r = (np.array(x) for x in zip(*ctrl.samples))
    return {**friction_metrics(sig, sc.metric_window(), params.u_max), "t": sig["t"][:-1], "F_c": F_c, "v_hat": v,
            "a_hat": a, "residual": r, "v": np.array(loop.v), "u": sig["u"][1:], "u_ff": np.array(loop.u_ff),
            "y": sig["y"][:-1]}


def estimate_stats(run: dict, window=STATS_WINDOW) -> dict:
    """F_c_hat's mean, min and max over the window, and its largest distance from the plant's F_c."""
    w = (run["t"] >= window[0]) & (run["t"] <= window[1])
    F = run["F_c"][w]
    true = friction_params().F_c
    return {"mean": float(F.mean()), "min": float(F.min()), "max": float(F.max()),
            "worst_rel": float(np.max(np.abs(F - true)) / true)}


def stribeck_fit(run: dict, v_w: float = 2e-3) -> dict:
    """A batch least-squares fit of the residual after FIT_START to F_c tanh(v/v_w) + dF g(v)
    tanh(v/v_w) + c, g = exp(-(v / v_s)^2) with the plant's v_s: how well the observer's velocity
    carries the Stribeck excess dF = F_s - F_c (the learner leaves it out)."""
    par = friction_params()
    w = run["t"] >= FIT_START
    v = run["v_hat"][w]
    s = np.tanh(v / v_w)
    A = np.stack([s, s * np.exp(-(v / par.v_s) ** 2), np.ones_like(v)], axis=1)
    (F_c, dF, _), *_ = np.linalg.lstsq(A, run["residual"][w], rcond=None)
    return {"F_c": float(F_c), "dF": float(dF), "dF_true": par.F_s - par.F_c}


def _what(law: str, load_measured: bool, source: str | None) -> tuple[str, str]:
    learn = "the load measured (F_ext)" if load_measured else "the load unknown"
    return (f"{law_name(law)} (variant {L1Params(**LAWS[law][1]).variant}), {learn}",
            "none (learning only)" if source is None else f"learned curve {SOURCES[source][0]}, "
                                                           f"v_w {1e3 * SOURCES[source][1]:g} mm/s")


def cases():
    """(law, load measured, source) of each row: learning alone with the load unknown and measured,
    then each compensation with the load measured (the case in which the learning works)."""
    return [(law, known, None) for law in BENCH_LAWS for known in (False, True)] + \
           [(law, True, src) for law in BENCH_LAWS for src in SOURCES]


def learned_table() -> tuple[list[str], dict]:
    """The table over cases(), and the runs keyed (law, load measured, source, trajectory)."""
    lines = ["| law, learning from | compensation | 0.2π: mean abs(e) / du_rms | 0.2π: F_c_hat over [5, 15] s | "
             "0.4π: mean abs(e) / du_rms | 0.4π: F_c_hat over [5, 15] s |", "|---|---|---|---|---|---|"]
    runs = {}
    for law, known, source in cases():
        cells = []
        for t in TRAJECTORIES:
            m = runs[(law, known, source, t)] = learned_run(law, t, known, source)
            s = estimate_stats(m)
            cells += [_cell(m, t), f"{s['mean']:.0f} N ({s['min']:.0f}-{s['max']:.0f})"]
        lines.append("| " + " | ".join(_what(law, known, source)) + " | " + " | ".join(cells) + " |")
    return lines, runs


def learned_note(runs: dict, uncompensated: dict) -> str:
    """What learned_table shows, in numbers; uncompensated: (law, trajectory) -> the reference's
    uncompensated run (study.friction_oracle.oracle_run), which the learning-only rows equal."""
    par = friction_params()

    def worst(known):
        return max(estimate_stats(m)["worst_rel"] for k, m in runs.items() if k[1] == known)

    same = all(runs[(law, known, None, t)][k] == uncompensated[(law, t)][k] for law in BENCH_LAWS
               for known in (False, True) for t in TRAJECTORIES for k in ("mean_abs_e", "du_rms_all"))
    fits = {t: stribeck_fit(runs[("l1-bench", True, None, t)]) for t in TRAJECTORIES}
    comp = []
    for law in BENCH_LAWS:
        for t in TRAJECTORIES:
            base = runs[(law, True, None, t)]["du_rms_all"]
            comp.append(f"{law_name(law)} at {t} " + ", ".join(
                f"{base:.3f} -> {runs[(law, True, src, t)]['du_rms_all']:.3f} V ({src})" for src in SOURCES))
    on_any = [k for k, m in runs.items() if k[2] is not None and on_target(m, k[3])]
    return (f"With the load measured, F_c_hat (figure) stays within {100 * worst(True):.0f} % of the plant's F_c = "
            f"{par.F_c:g} N over [5, 15] s in every run above; with the load unknown it is off by up to "
            f"{100 * worst(False):.0f} %: the perturbation F_ext = 200 tanh(5 sin(2 pi 0.15 t)) N is a square wave "
            "as large as the friction, and between its switches and the reversals both are constant, so the "
            "remainder c and F_c take each other's share. The learning alone does not change the command "
            + ("(its rows equal the uncompensated runs of the upper bound's table)" if same else
               "(but its rows differ from the uncompensated runs of the upper bound's table)")
            + ". The Stribeck excess is left out because the observer's velocity does not carry it: fitted in one "
            "batch over [1, 15] s with the load measured (`l1-bench`), the residual gives F_c "
            + ", ".join(f"{fits[t]['F_c']:.0f} N and F_s - F_c {fits[t]['dF']:.0f} N at {t}" for t in TRAJECTORIES)
            + f" against {par.F_c:g} N and {fits[TRAJECTORIES[0]]['dF_true']:g} N: near rest, where the Stribeck "
            "term lives, v_hat is the observer's estimate of a piston that sticks and breaks away. The compensation "
            "of the learned curve takes du_rms " + "; ".join(comp) + ": "
            + ("some row is on target." if on_any else
               "no row is on target, as the upper bound above says, and on the observer's estimates the "
               "compensation's pulse at each sign change of v_hat multiplies the chatter. Neither the learner nor "
               "its compensation is part of the controller FMU: it does no work that an ablation could credit."))


def learned_figure(path, runs: dict, law: str = "l1-bench") -> None:
    """F_c_hat over time against the plant's F_c, the load measured and unknown, both trajectories."""
    from l1_pneumatic_cosim import figure
    fig, axes = figure.subplots(1, len(TRAJECTORIES), figsize=(11, 3.4), sharey=True)
    for ax, t in zip(axes, TRAJECTORIES):
        for known, style in ((True, "C0"), (False, "C3")):
            run = runs[(law, known, None, t)]
            ax.plot(run["t"], run["F_c"], style, lw=0.9,
                    label="the load measured" if known else "the load unknown (F_ext not measured)")
        ax.axhline(friction_params().F_c, color="k", lw=0.8, ls="--", label="the plant's F_c")
        ax.set_title(f"{law_name(law).strip('`')}, bench sensing, {t}: F_c learned by RLS", fontsize=8)
        ax.set_xlabel("t (s)")
    axes[0].set_ylabel("F_c_hat (N)")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    figure.save(fig, path, reproducible=True)   # committed to docs: the same bytes whatever the matplotlib version


def sign_change_indices(x) -> np.ndarray:
    """The samples at which a sampled signal has changed sign, zeros skipped (a signal that rests at
    0 between two parts of one sign does not change sign): each the first sample of the new sign."""
    s = np.sign(np.asarray(x, dtype=float))
    nonzero = np.flatnonzero(s)
    return nonzero[1:][s[nonzero][1:] != s[nonzero][:-1]]


def sign_changes(x) -> int:
    """How often a sampled signal changes sign (sign_change_indices)."""
    return int(sign_change_indices(x).size)


def largest_swing(x, n: int) -> float:
    """The largest range (max - min) of a sampled signal within any n + 1 consecutive samples."""
    x = np.asarray(x, dtype=float)
    win = np.lib.stride_tricks.sliding_window_view(x, min(n + 1, x.size))
    return float(np.max(win.max(axis=1) - win.min(axis=1)))


def learned_reversal(run: dict, trajectory: str, source: str, t_rev: float,
                     half_width: float = LEARNED_REVERSAL_HALF_WIDTH) -> dict:
    """A compensated run of learned_run within half_width of t_rev: t, the plant's friction force
    F_fric(v) (plant.model), the learned curve's force F_c_hat tanh(v_src / v_w) on the source's
    velocity (the force whose rate u_ff commands), u and u_ff; the rms of the two forces'
    difference, how often the source's velocity and the plant's change sign there, the learned
    force's largest swing within BREAKAWAY_WINDOW, and the largest |u_ff| and |u|."""
    t = run["t"]
    w = np.abs(t - t_rev) <= half_width
    v_src = run["v_hat"] if source == "observer" else Scenario(trajectory=trajectory).sampled()["y_ref_d"][:t.size]
    f_plant = plant_friction_force(run["v"][w])
    f_learned = run["F_c"][w] * np.tanh(v_src[w] / SOURCES[source][1])
    plant_flips = sign_change_indices(run["v"][w])
    return {"t": t[w], "f_plant": f_plant, "f_learned": f_learned, "u": run["u"][w], "u_ff": run["u_ff"][w],
            "rms_N": float(np.sqrt(np.mean((f_learned - f_plant) ** 2))), "flips_source": sign_changes(v_src[w]),
            "flips_plant": int(plant_flips.size), "u_ff_peak": float(np.max(np.abs(run["u_ff"][w]))),
            "u_peak": float(np.max(np.abs(run["u"][w]))), "t_flip_plant": [float(x) for x in t[w][plant_flips]],
            "swing_N": largest_swing(f_learned, int(round(BREAKAWAY_WINDOW / float(t[1] - t[0]))))}


def learned_reversal_figure(path, runs: dict, law: str = "l1-bench", trajectory: str = "0.4pi",
                            after: float = 7.5) -> dict:
    """The learned compensation against the plant's friction force over the reference's first reversal
    after `after`, the load measured, one column per source; returns t_rev and each source's
    learned_reversal (without its arrays)."""
    from l1_pneumatic_cosim import figure
    t_rev = first_reversal_after(trajectory, after)
    fig, axes = figure.subplots(2, len(SOURCES), figsize=(11, 5.6), sharex=True)
    out = {"t_rev": t_rev, "law": law, "trajectory": trajectory}
    for col, source in enumerate(SOURCES):
        win = learned_reversal(runs[(law, True, source, trajectory)], trajectory, source, t_rev)
        out[source] = {k: x for k, x in win.items() if not isinstance(x, np.ndarray)}
        reversal_column(axes[:, col], win, win["f_learned"], "the learned curve's force F_c_hat tanh(v_src / v_w)",
                        f"the learned curve {SOURCES[source][0]}", t_rev, trajectory)
    finish_reversal_figure(fig, axes, path, f"dry friction, {law_name(law)} on bench sensing with the Coulomb level "
                                            "learned (the load measured): its compensation against the plant's "
                                            "friction force over one reversal")
    return out


def _times(n: int) -> str:
    return {1: "once", 2: "twice"}.get(n, f"{n} times")


def reversal_note(fig: dict) -> str:
    """What learned_reversal_figure shows, in its numbers."""
    obs, ref = fig["observer"], fig["reference"]
    return (f"Over the reference's reversal at {fig['t_rev']:.2f} s ({fig['trajectory']}, {law_name(fig['law'])}, "
            f"figure) the learned curve's force differs from the plant's friction force by {obs['rms_N']:.0f} N rms on "
            f"the observer's v_hat and by {ref['rms_N']:.0f} N rms on the reference's y_r', within "
            f"{LEARNED_REVERSAL_HALF_WIDTH:g} s of the reversal. There the piston's velocity changes sign "
            f"{_times(obs['flips_plant'])} and v_hat {_times(obs['flips_source'])}: "
            f"the learned force swings by up to {obs['swing_N']:.0f} N within {1e3 * BREAKAWAY_WINDOW:g} ms, so its "
            f"rate, the compensation, pulses to {obs['u_ff_peak']:.1f} V (the command to "
            f"{obs['u_peak']:.1f} V). On the reference the curve changes sign "
            f"{_times(ref['flips_source'])}, smoothly (by up to {ref['swing_N']:.0f} N within "
            f"{1e3 * BREAKAWAY_WINDOW:g} ms, u_ff at most {ref['u_ff_peak']:.1f} V), at the reference's reversal, "
            "while the piston's velocity changes sign at "
            + (", ".join(f"{x:.3f} s" for x in ref["t_flip_plant"]) or "no time in the window")
            + " in that run: the curve follows the reference, not the piston that sticks and breaks away.")
