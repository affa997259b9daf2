"""An upper bound on what friction compensation of the feed-forward kind can do: the plant's own
friction curve, fed forward into the laws' command.

A learned compensation (a fuzzy approximator on the velocity, an adaptive Coulomb/Stribeck model)
can at best learn the plant's curve F_fric(v). Given the curve, the force that friction takes
changes at the rate F_fric'(v) a, and a valve whose command sets the force rate (about M Omega N/s
per V near the operating point) needs

    u_ff = F_fric'(v) a / (M Omega)

on top of the law's command (clamped to +-u_max with it). The compensation is part of the law's
command, so the law and its observer know it (as the FMU would hold it). v and a come from one of
two sources: the plant's exact states (an oracle: no bench has them) or the reference's y_r' and
y_r'' (what a bench has without estimating). If the laws miss the dry-friction target even with
the plant's own curve, no compensation of this kind learned from bench signals reaches it.

The runs are the Python reference of each law (controller.L1FuzzyController, the FMU's law:
tests/test_variants.py, tests/test_bench_sensing.py) in the loop with the plant FMU
(study.loops.run_loop) on the robustness study's dry-friction plant. `python -m
l1_pneumatic_cosim.study.bench_adaptive` puts the table in its section, with the figure of the
compensation against the plant's friction force over one reversal; here: oracle_table(),
reversal_figure().
"""
from __future__ import annotations

import functools
import math

import numpy as np

from l1_pneumatic_cosim.controller import L1FuzzyController, L1Params
from l1_pneumatic_cosim.loop import Scenario
from l1_pneumatic_cosim.loop.controllers import BENCH_GAINS, EXACT_REFERENCE, reference_parameters
from l1_pneumatic_cosim.loop.sensing import SENSINGS
from l1_pneumatic_cosim.plant.params import PlantParams
from l1_pneumatic_cosim.study.bench_sensing import _cell, on_target, signal_metrics
from l1_pneumatic_cosim.loop.metrics import loop_metrics
from l1_pneumatic_cosim.study.loops import StepLoop, run_loop
from l1_pneumatic_cosim.study.robustness import FRICTION, TRAJECTORIES

#: the force-rate gains M Omega (N/s per V) the compensation is tried at: from about the plant's own,
#: the valve's force rate per volt that study.friction_stops fits on l1-bench's runs (476-481), upward
FORCE_RATE_GAINS = (475.0, 550.0, 800.0, 1100.0)
#: the laws compensated: key -> (what, the reference's parameters, sensing, force-rate gains M Omega
#: in N/s per V tried, velocity sources tried). "plant": the plant's exact v and a (an oracle);
#: "plant-told": the same, and the bench observer's known input is the command without the
#: compensation (the friction takes what the compensation adds, so the observer's model, which has
#: no friction, sees no effect of it); "reference": y_r' and y_r''
LAWS = {
    "l1-v5": ("`l1-v5` (variant 5), exact v and a", {**EXACT_REFERENCE, "variant": 5}, "exact",
              FORCE_RATE_GAINS, ("plant",)),
    "l1-linear": ("`l1-linear` (variant 4), exact v and a", {**EXACT_REFERENCE, "variant": 4}, "exact",
                  FORCE_RATE_GAINS, ("plant",)),
    "l1": ("the default (variant 6), bench sensing", {}, "bench", FORCE_RATE_GAINS,
           ("plant", "plant-told", "reference")),
    "l1-bench": ("`l1-bench` (variant 4), bench sensing",
                 reference_parameters(BENCH_GAINS), "bench",
                 FORCE_RATE_GAINS, ("plant", "plant-told", "reference")),
}
SOURCE_LABELS = {"plant": "the plant's exact v, a",
                 "plant-told": "the plant's exact v, a, the observer taking the command without it",
                 "reference": "the reference's y_r', y_r''"}
#: the relative changes of the plant's b_v that show how a stick-slip run follows the last digits
PERTURBATIONS = (1e-12, 2e-12, 3e-12, 4e-12)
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


class FeedForwardL1(L1FuzzyController):
    """The reference law with a feed-forward u_ff (feed_forward(), of the law's v and a or the
    reference's derivatives) added to its command at every sample, clamped to +-u_max with it: the
    law's next sample sees the command with it, and so does its bench observer unless told (it then
    predicts with the command held less its compensation, which the friction takes)."""

    def __init__(self, params: L1Params, told: bool):
        super().__init__(params)
        self.told = told
        self.u_ff = self.u_ff_held = 0.0    # the compensation in u, and in the u held over this sample

    def feed_forward(self, v: float, a: float, y_ref_d: float, y_ref_dd: float) -> float:
        raise NotImplementedError

    def _law_sample(self, y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a, p_P, p_N) -> None:
        super()._law_sample(y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a, p_P, p_N)
        law = self.u
        ff = self.feed_forward(v, a, float(y_ref_d), float(y_ref_dd))
        self.u = min(max(law + ff, -self.params.u_max), self.params.u_max)
        self.u_ff_held, self.u_ff = self.u_ff, self.u - law

    def _observer_input(self, u, p_P, p_N) -> float:
        # bench sensing predicts over a sample with the u held over it, whose compensation is u_ff_held
        return super()._observer_input(u - self.u_ff_held if self.told else u, p_P, p_N)


class CompensatedL1(FeedForwardL1):
    """FeedForwardL1 with u_ff = F_fric'(v) a / force_rate_gain, the plant's own curve. v and a are
    the plant's exact states (sources "plant" and "plant-told", set by CompensatedLoop before each
    step) or the reference's y_r' and y_r'' ("reference"); the observer is told with "plant-told"."""

    def __init__(self, params: L1Params, par: PlantParams, force_rate_gain: float, source: str):
        if source not in SOURCE_LABELS:
            raise ValueError(f"unknown source {source!r}: one of {', '.join(SOURCE_LABELS)}")
        super().__init__(params, told=source == "plant-told")
        self.par, self.gain, self.source = par, force_rate_gain, source
        self.plant_state = (0.0, 0.0)       # the plant's v and a at the start of the step

    def feed_forward(self, v, a, y_ref_d, y_ref_dd) -> float:
        vv, aa = self.plant_state if self.source != "reference" else (y_ref_d, y_ref_dd)
        return friction_slope(vv, self.par) * aa / self.gain


class RecordingLoop(StepLoop):
    """StepLoop around a FeedForwardL1 that keeps the plant's velocity at the start of each step and
    the compensation of the command it then holds (for the reversal figures)."""

    def __init__(self, ctrl):
        super().__init__(ctrl)
        self.v, self.u_ff = [], []

    def do_step(self, h, inputs) -> None:
        super().do_step(h, inputs)
        self.v.append(float(inputs["v"]))
        self.u_ff.append(self.ctrl.u_ff)


class CompensatedLoop(RecordingLoop):
    """RecordingLoop that hands the plant's exact v and a to a CompensatedL1 before each step."""

    def do_step(self, h, inputs) -> None:
        self.ctrl.plant_state = (float(inputs["v"]), float(inputs["a"]))
        super().do_step(h, inputs)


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


def friction_loop(scenario: Scenario, loop, friction: bool = True, plant: dict | None = None,
                  feedthrough: bool = False) -> dict:
    """study.loops.run_loop of a Python controller (a LoopController) on the robustness study's
    dry-friction plant (friction False: the nominal plant), with the plant settings of the
    scenario's sensing and then `plant`'s (e.g. another y_resolution); feedthrough: run_loop's."""
    from l1_pneumatic_cosim.fmu import store
    return run_loop(scenario, store.ensure_fmus([store.PLANT])[store.PLANT],
                    {**(dict(FRICTION) if friction else {}), **SENSINGS[scenario.sensing].plant, **(plant or {})},
                    controller=loop, feedthrough=feedthrough)


def friction_metrics(sig: dict, window, u_max: float) -> dict:
    """study.bench_sensing.measure()'s metrics of a friction_loop run: mean |e| over the window on the
    true position, du_rms and the saturation (signal_metrics)."""
    return signal_metrics(sig["t"], sig["y_ref"] - sig["y"], sig["u"], u_max, loop_metrics(sig, window)["mean_abs_e"])


@functools.lru_cache(maxsize=None)
def compensated_run(law: str, trajectory: str, force_rate_gain: float | None = None, source: str = "plant") -> dict:
    """The signals of one run of LAWS[law] (force_rate_gain None: uncompensated): study.loops.run_loop's,
    and for a compensated run v (the plant's, at the start of each step) and u_ff (the compensation
    in the command held over it)."""
    _, values, sensing, _, _ = LAWS[law]
    params = L1Params(**values)
    ctrl = (StepLoop(L1FuzzyController(params)) if force_rate_gain is None
            else CompensatedLoop(CompensatedL1(params, friction_params(), force_rate_gain, source)))
    sc = Scenario(trajectory=trajectory, sensing=sensing)
    sig = friction_loop(sc, ctrl)
    if isinstance(ctrl, CompensatedLoop):
        sig = {**sig, "v": np.array(ctrl.v), "u_ff": np.array(ctrl.u_ff)}
    return {**sig, "window": sc.metric_window(), "u_max": params.u_max}


@functools.lru_cache(maxsize=None)
def oracle_run(law: str, trajectory: str, force_rate_gain: float | None = None, source: str = "plant") -> dict:
    """One run of LAWS[law] (compensated_run): mean |e| over the metric window, du_rms and the
    saturation over [0, 15] s and after 1 s (as study.bench_sensing.measure), the breakaways and
    their share of du^2."""
    sig = compensated_run(law, trajectory, force_rate_gain, source)
    rises, share = breakaway_share(sig["t"], sig["y"], sig["u"])
    return {**friction_metrics(sig, sig["window"], sig["u_max"]), "breakaways": rises, "breakaway_du2_share": share}


def _compensations(law: str):
    """(gain, source) of each run of a law's rows, the uncompensated one first (None, None)."""
    _, _, _, gains, sources = LAWS[law]
    return [(None, None)] + [(g, src) for src in sources for g in gains]


def oracle_table() -> tuple[list[str], dict]:
    """The table over LAWS and their compensations, and its runs keyed (law, gain, source, trajectory)."""
    lines = ["| law | feed-forward of the plant's friction curve | 0.2π: mean abs(e) / du_rms | "
             "0.4π: mean abs(e) / du_rms |", "|---|---|---|---|"]
    runs = {}
    for law, (what, *_rest) in LAWS.items():
        for gain, source in _compensations(law):
            cells = []
            for t in TRAJECTORIES:
                m = runs[(law, gain, source, t)] = oracle_run(law, t, gain, source or "plant")
                cells.append(_cell(m, t))
            ff = "none" if gain is None else f"on {SOURCE_LABELS[source]}, M Omega {gain:g} N/s per V"
            lines.append(f"| {what} | {ff} | " + " | ".join(cells) + " |")
    return lines, runs


def law_name(law: str) -> str:
    """A law's name in the text, without its parenthesis: "`l1-v5`" for "`l1-v5` (variant 5), ..."."""
    return LAWS[law][0].split(" (")[0]


def best_run(runs: dict, law: str, trajectory: str, source: str | None = None) -> tuple:
    """The key of a law's compensated run with the lowest du_rms at a trajectory (of one source, or of any)."""
    keys = [(law, g, src, trajectory) for g, src in _compensations(law) if g is not None and source in (None, src)]
    return min(keys, key=lambda k: runs[k]["du_rms_all"])


def best_of(runs: dict, laws, trajectory: str, source: str | None = None) -> tuple:
    """best_run over several laws: the key of the compensated run with the lowest du_rms among them."""
    return min((best_run(runs, law, trajectory, source) for law in laws), key=lambda k: runs[k]["du_rms_all"])


def reversal_times(trajectory: str) -> np.ndarray:
    """The times at which the reference y_r = A sin(w t) reverses within the run (cos(w t) = 0)."""
    sc = Scenario(trajectory=trajectory)
    return (np.pi / 2 + np.pi * np.arange(reversals(trajectory))) / sc.omega


def first_reversal_after(trajectory: str, after: float) -> float:
    """The first of reversal_times after `after` (s)."""
    return float(next(x for x in reversal_times(trajectory) if x > after))


def plant_friction_force(v) -> np.ndarray:
    """The dry-friction plant's friction force F_fric(v) (plant.model) at each sampled velocity."""
    from l1_pneumatic_cosim.plant.model import friction_force
    par = friction_params()
    return np.array([friction_force(x, par) for x in v])


def largest_fall(x, n: int) -> float:
    """The largest fall of a sampled signal within n samples: max over k of x_k - min(x_k .. x_k+n)."""
    x = np.asarray(x, dtype=float)
    ahead = np.lib.stride_tricks.sliding_window_view(np.append(x, np.full(n, x[-1])), n + 1).min(axis=1)
    return float(np.max(x - ahead))


def reversal_window(law: str, trajectory: str, force_rate_gain: float, source: str, t_rev: float,
                    half_width: float = 0.25) -> dict:
    """A compensated run (compensated_run) within half_width of t_rev: t (the start of each step), u
    (the command held over it), u_ff, the plant's friction force F_fric(v) at t (plant.model) and
    the compensation's force, the force rate it commands integrated: F_fric(v) at the window's start
    plus M Omega Ts times the sum of u_ff since then."""
    sig = compensated_run(law, trajectory, force_rate_gain, source)
    t, u = sig["t"][:-1], sig["u"][1:]        # u[k + 1]: the command the step from t_k holds
    w = np.abs(t - t_rev) <= half_width
    f_plant = plant_friction_force(sig["v"][w])
    ts = float(t[1] - t[0])
    f_comp = f_plant[0] + force_rate_gain * ts * np.concatenate(([0.0], np.cumsum(sig["u_ff"][w])[:-1]))
    return {"t": t[w], "u": u[w], "u_ff": sig["u_ff"][w], "f_plant": f_plant, "f_comp": f_comp, "Ts": ts}


def reversal_figure(path, runs: dict, trajectory: str = "0.4pi", after: float = 7.5, half_width: float = 0.25) -> dict:
    """The compensation against the plant's friction force over the reference's first reversal after
    `after` (reversal_window), for the best exact-state run and the best bench run with the observer
    told (lowest du_rms at `trajectory`). Returns, per panel: its run's key, the reversal's time,
    the largest fall within BREAKAWAY_WINDOW of u, of u_ff and of the friction's rate (signed so
    that the friction after the reversal is positive), the friction's peak, and the share of the
    run's sum(du^2) near its breakaways."""
    from l1_pneumatic_cosim import figure
    exact = best_of(runs, [law for law, spec in LAWS.items() if spec[2] == "exact"], trajectory)
    told = best_of(runs, [law for law, spec in LAWS.items() if "plant-told" in spec[4]], trajectory, "plant-told")
    t_rev = first_reversal_after(trajectory, after)
    fig, axes = figure.subplots(2, 2, figsize=(11, 5.6), sharex=True)
    out = []
    for col, key in enumerate((exact, told)):
        law, gain, source, _ = key
        win = reversal_window(law, trajectory, gain, source, t_rev, half_width)
        n = int(round(BREAKAWAY_WINDOW / win["Ts"]))
        # the command sets the force rate: what it has to follow is the friction's rate
        rate = np.sign(win["f_plant"][-1]) * np.diff(win["f_plant"]) / win["Ts"]
        out.append({"key": key, "t_rev": t_rev, "u_fall": largest_fall(win["u"], n),
                    "u_ff_fall": largest_fall(win["u_ff"], n), "peak": float(np.max(np.abs(win["f_plant"]))),
                    "rate_fall": largest_fall(rate, n), "du2_share": runs[key]["breakaway_du2_share"]})
        told_note = ", the observer told" if source == "plant-told" else ""
        reversal_column(axes[:, col], win, win["f_comp"], "the compensation's force (M Omega u_ff, integrated)",
                        f"{law_name(law)} on the plant's v and a{told_note}, M Omega {gain:g} N/s per V",
                        t_rev, trajectory)
    finish_reversal_figure(fig, axes, path, "dry friction, the plant's own curve fed forward: its compensation "
                                            "against the plant's friction force over one reversal")
    return {"panels": out}


def reversal_column(col, win: dict, f_comp, f_comp_label: str, title: str, t_rev: float, trajectory: str) -> None:
    """One column of a reversal figure (axes top and bottom): the plant's friction force against a
    compensation's force f_comp, then the command and its compensation, the reversal dotted."""
    col[0].plot(win["t"], win["f_plant"], "C0", lw=1.2, label="the plant's friction force F_fric(v)")
    col[0].plot(win["t"], f_comp, "C1--", lw=1.0, label=f_comp_label)
    col[1].plot(win["t"], win["u"], "C2", lw=1.0, label="u, the command")
    col[1].plot(win["t"], win["u_ff"], "C1", lw=1.0, label="u_ff, its compensation")
    col[0].set_title(title, fontsize=8)
    for ax in col:
        ax.axvline(t_rev, color="0.6", lw=0.6, ls=":")
    col[1].set_xlabel(f"t (s); dotted: the reference reverses ({trajectory})")


def finish_reversal_figure(fig, axes, path, title: str) -> None:
    """The dressing reversal figures share: the axis labels, the legends of the first column, the title, the file."""
    from l1_pneumatic_cosim import figure
    axes[0, 0].set_ylabel("force (N)")
    axes[1, 0].set_ylabel("command (V)")
    axes[0, 0].legend(fontsize=7)
    axes[1, 0].legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    figure.save(fig, path, reproducible=True)   # committed to docs: the same bytes whatever the matplotlib version


def figure_note(fig: dict) -> str:
    """What reversal_figure shows, in numbers."""
    panels, par = fig["panels"], friction_params()
    return (f"Over the reference's reversal at {panels[0]['t_rev']:.2f} s (figure) the compensation's force is the "
            "plant's friction force, as it must be: the curve is the plant's, fed on the plant's velocity. The "
            f"friction rises to its peak near F_s = {par.F_s:g} N, the piston breaks away, and the friction turns "
            f"down towards F_c = {par.F_c:g} N: within {1e3 * BREAKAWAY_WINDOW:g} ms its rate flips from rising to "
            "falling, and the command follows: "
            + "; ".join(f"{law_name(p['key'][0])} ({p['key'][2]}): a peak of {p['peak']:.0f} N, the "
                        f"friction's rate falling by {p['rate_fall']:.0f} N/s, u by {p['u_fall']:.1f} V (u_ff by "
                        f"{p['u_ff_fall']:.1f} V), the run's breakaways holding {100 * p['du2_share']:.0f} % of its "
                        "sum(du^2)" for p in panels)
            + ". The valve's command sets the force's rate, so a compensation that follows the plant's curve has to "
            "turn its command as abruptly as the friction's rate turns; that swing is what keeps du_rms off target.")


def _change(runs: dict, law: str, t: str, source: str | None = None) -> str:
    """A law's uncompensated du_rms -> its best compensated run's, and that run's M Omega."""
    k = best_run(runs, law, t, source)
    return f"{runs[(law, None, None, t)]['du_rms_all']:.3f} -> {runs[k]['du_rms_all']:.3f} V (M Omega {k[1]:g})"


def _exact_sentences(runs: dict, exact: list) -> list[str]:
    """The exact-state laws' best compensations and, at the trajectory none is on target, where the
    du^2 of the best run falls."""
    on = {t: [law for law in exact if any(on_target(runs[(law, g, src, t)], t)
                                          for g, src in _compensations(law) if g is not None)] for t in TRAJECTORIES}
    hard = next((t for t in TRAJECTORIES if not on[t]), None)
    parts = ["With exact v and a the best feed-forward takes du_rms, "
             + "; ".join(f"at {t} " + ", ".join(f"{law_name(law)} {_change(runs, law, t)}" for law in exact)
                         + (" (on target)" if on[t] else " (off target)") for t in TRAJECTORIES) + "."]
    if hard is not None:
        k = best_of(runs, exact, hard)
        m, n_rev = runs[k], reversals(hard)
        slip = ("once per reversal and once at the start: the stick-slip is gone, and what is left is the abrupt end "
                "of the force swing as the piston starts to move" if m["breakaways"] <= n_rev + 1
                else f"more often than the {n_rev} reversals and the start: some stick-slip is left")
        parts.append(f"In the best {hard} run ({law_name(k[0])}, M Omega {k[1]:g}) "
                     f"{100 * m['breakaway_du2_share']:.0f} % of sum(du^2) falls within {1e3 * BREAKAWAY_WINDOW:g} ms "
                     f"of the {m['breakaways']} moments where the piston breaks away (|v| rising through "
                     f"{1e3 * BREAKAWAY_SPEED:g} mm/s), {slip}.")
    return parts


def _bench_sentence(runs: dict, bench: list) -> str:
    """The bench laws' best compensations per source of v and a, and the best with the observer told."""
    short = {"plant": "on the plant's states", "plant-told": "the same with the observer told",
             "reference": "on the reference"}
    return ("On the bench laws the same curve takes du_rms, "
            + "; ".join(f"for {law_name(law)}, " + ", ".join(
                f"at {t} " + ", ".join(f"{_change(runs, law, t, src)} {short[src]}" for src in LAWS[law][4])
                for t in TRAJECTORIES) for law in bench)
            + ". The observer's model has no friction, so to it a compensation it is given is a command whose "
            "effect never shows (the friction takes it). Told (it then takes the command without the "
            "compensation), the bench laws reach at best, still off target: "
            + "; ".join(f"{law_name(law)} at best "
                        + ", ".join(_cell(runs[best_run(runs, law, t, 'plant-told')], t) for t in TRAJECTORIES)
                        for law in bench if "plant-told" in LAWS[law][4])
            + " (0.2π, 0.4π). On the reference the compensation's swing comes when the reference reverses, not "
            "when the piston sticks and breaks away.")


def _spread_sentence(runs: dict, fmu_default: dict, fmu_perturbed: dict) -> str:
    """How far one friction run at 0.2π is from its neighbours: the FMU's runs with b_v perturbed."""
    def span(t):
        ms = [fmu_default[t], *fmu_perturbed[t]]
        e, du = [m["mean_abs_e"] for m in ms], [m["du_rms_all"] for m in ms]
        return f"{min(e):.2e}-{max(e):.2e} m / {min(du):.3f}-{max(du):.3f} V"
    ref, fmu = runs[("l1", None, None, "0.2pi")], fmu_default["0.2pi"]
    return (f"(The uncompensated bench rows are the reference's. At 0.2π the default's, {_cell(ref, '0.2pi')}, "
            f"differs from the FMU's in the table above, {_cell(fmu, '0.2pi')}: that stick-slip run follows the "
            f"last digits. The FMU's own run and {len(PERTURBATIONS)} more with the plant's b_v changed by a "
            f"relative {PERTURBATIONS[0]:g}-{PERTURBATIONS[-1]:g} span {span('0.2pi')} at 0.2π and {span('0.4pi')} "
            "at 0.4π, and the reference equals the FMU to 1e-9 V per sample (tests/test_bench_sensing.py): "
            "a friction number at 0.2π is one sample of that spread.)")


def oracle_note(runs: dict, fmu_default: dict, fmu_perturbed: dict) -> str:
    """What oracle_table shows, in numbers: per law and trajectory its best compensated run against
    its uncompensated one, where the du^2 of the exact-state laws' best run at the harder
    trajectory falls, and what that leaves for a compensation learned from bench signals.
    fmu_default: trajectory -> the default FMU's uncompensated run (measure()'s metrics), beside
    the reference's; fmu_perturbed: trajectory -> the same runs with the plant's b_v changed by each
    of PERTURBATIONS (relative)."""
    exact = [law for law, spec in LAWS.items() if spec[2] == "exact"]
    bench = [law for law, spec in LAWS.items() if spec[2] != "exact"]
    bench_on = [law for law in bench for g, src in _compensations(law)
                if g is not None and all(on_target(runs[(law, g, src, t)], t) for t in TRAJECTORIES)]
    parts = [*_exact_sentences(runs, exact), _bench_sentence(runs, bench),
             _spread_sentence(runs, fmu_default, fmu_perturbed),
             "A compensation learned from bench signals can at best learn this curve: "
             + ("some bench law is on target with it on both trajectories, so a learned one could be."
                if bench_on else
                "with the curve given, no bench law is on target, so a compensation of this kind that learns the "
                "plant's friction (the fuzzy approximator on the velocity, an adaptive Coulomb/Stribeck model) "
                "would not do the work here either (one learned from bench signals is measured below), and the "
                "fuzzy approximator stays off.")]
    return " ".join(parts)
