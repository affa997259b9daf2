"""The remedies tried on variants 0-3 and the ablation of variant 3 (the former default), for `python -m l1_pneumatic_cosim study`.

Runs, in the loop with the plant FMU (docs/model.md section 4 order, 1 ms, metrics over [5, 15] s):
  - the Python reference controller/l1_fuzzy.py with its study options (controller.L1Options:
    smooth projection, low-pass filter on the adaptation signal, sub-sampled adaptation with u
    held, and the ablation switches), and
  - the L1 FMU itself (sub-sampling with u also sub-sampled = the FMU at Ts = h/n; Gamma = 0;
    noise on the measured v and a, which l1_pneumatic_cosim.sweep does not model),
and writes the sections "Remedies tried", "What variant 3's performance comes from" and
"The beta correction" of docs/tracking-study.md. The loop is l1_pneumatic_cosim.study.loops.run_loop (the
reference as a Python controller, noise on the measured y, v, a from the loop), with the metrics
of l1_pneumatic_cosim.sweep.runs; a check row shows that the reference with default options reproduces the
FMU's runs.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from l1_pneumatic_cosim.controller import L1FuzzyController, L1Options, L1Params
from l1_pneumatic_cosim.loop.controllers import EXACT_FMU_PARAMETERS, EXACT_REFERENCE
from l1_pneumatic_cosim.loop import Scenario, trajectory_of
from l1_pneumatic_cosim.study.grid import GAIN, W_FAST, W_SLOW, best_of, run_tracking_grid
from l1_pneumatic_cosim.loop.metrics import loop_metrics
from l1_pneumatic_cosim.study.loops import MeasurementNoise, StepLoop, run_loop
from l1_pneumatic_cosim.sweep.parallel import local_fmu, map_runs

#: the Gammas over which a remedy on variant 0 gets its best (criterion of l1_pneumatic_cosim.study.grid.best_gamma)
GAMMAS_V0 = (1e3, 3162.2776601683795, 1e4, 1e5, 1e6)


@dataclass(frozen=True)
class LoopSpec:
    """One closed loop. ctrl "reference": L1FuzzyController(L1Params(variant=base, **params),
    L1Options(**opts)); "fmu": the L1 FMU with the parameters `params` (variant, Gamma, Ts, ...)."""
    ctrl: str = "reference"
    base: int = 3
    params: tuple = ()
    opts: tuple = ()
    w: float = W_SLOW
    F_amp: float = 200.0
    noise_y: float = 0.0
    noise_v: float = 0.0
    noise_a: float = 0.0
    seed: int = 0
    stop: float = 15.0
    h: float = 1e-3
    window: tuple = (5.0, 15.0)
    fmu_dir: str = ""
    tag: str = ""


def _scenario(spec: LoopSpec) -> Scenario:
    return Scenario(trajectory=trajectory_of(spec.w), perturbation=spec.F_amp != 0.0,
                    F_amp=spec.F_amp or Scenario.F_amp, stop=spec.stop, step=spec.h, window=tuple(spec.window))


def simulate_loop(spec: LoopSpec) -> dict:
    """Runs one closed loop (l1_pneumatic_cosim.study.loops.run_loop); returns the metrics of docs/model.md section 4
    (l1_pneumatic_cosim.loop.metrics.loop_metrics, as l1_pneumatic_cosim.sweep.runs.simulate) plus, for the reference, the
    fraction of law evaluations at which the clamp or the projection acted."""
    fmu_dir = Path(spec.fmu_dir)
    scenario = _scenario(spec)
    noise = MeasurementNoise(spec.noise_y, spec.noise_v, spec.noise_a, spec.seed)
    ref = None
    # the remedies study variants 0-3 at Gamma 100 (variant 3's default), whatever the FMU's default is
    params = {**STUDIED, "variant": spec.base, **dict(spec.params)}
    if spec.ctrl == "reference":
        ref = L1FuzzyController(L1Params(**{**EXACT_REFERENCE, **params}), L1Options(**dict(spec.opts)))
        kw = {"controller": StepLoop(ref)}
    else:
        kw = {"controller_fmu": local_fmu(fmu_dir / "L1FuzzyController.fmu"),
              "controller_params": {**EXACT_FMU_PARAMETERS, **params}}
    sig = run_loop(scenario, local_fmu(fmu_dir / "PneumaticActuator.fmu"), {}, noise=noise, **kw)
    out = loop_metrics(sig, scenario.metric_window())
    if ref is not None:
        out["proj_active"] = ref.proj_active / max(1, ref.n_laws)
        out["theta_norm"] = float(np.sqrt(ref.theta_hat @ ref.theta_hat))
        out["Omega_hat"] = float(ref.Omega_hat)
    return out


def _row(spec: LoopSpec) -> dict:
    row = {"tag": spec.tag, "ctrl": spec.ctrl, "base": spec.base, "w_over_pi": round(spec.w / math.pi, 6),
           "F_amp": spec.F_amp, **{f"p_{k}": v for k, v in spec.params}, **{f"o_{k}": v for k, v in spec.opts}}
    try:
        row.update(simulate_loop(spec))
    except Exception as exc:   # a diverging loop is a result
        row.update({"mean_abs_e": math.nan, "max_abs_u": math.nan, "du_rms": math.nan, "finite": False,
                    "error": f"{type(exc).__name__}: {exc}"})
    return row


def run_loops(specs, workers: int = 2) -> list[dict]:
    """One row per spec, in order, on l1_pneumatic_cosim.sweep.parallel's process pool (at most 2 workers)."""
    specs = [s if os.path.isabs(s.fmu_dir) else replace(s, fmu_dir=os.path.abspath(s.fmu_dir)) for s in specs]
    return map_runs(_row, specs, workers=min(max(1, workers), 2), desc="remedies")


# --- the experiments ---------------------------------------------------------------------------

#: (key, label, controller, reference options (controller.L1Options) or FMU parameters)
REMEDIES = [
    ("clamp", "clamping (paper-literal; the baseline)", "reference", ()),
    ("smooth", "smooth projection per element, eps 0.1", "reference", (("projection", "smooth"), ("eps", 0.1))),
    ("smooth-e0.5", "smooth projection per element, eps 0.5", "reference",
     (("projection", "smooth"), ("eps", 0.5))),
    ("smooth-norm", "smooth projection, paper's ball norm(theta) <= theta_max, eps 0.1", "reference",
     (("projection", "smooth-norm"), ("eps", 0.1))),
    ("lpf20", "low-pass 20 rad/s on the adaptation signal", "reference", (("lpf", 20.0),)),
    ("lpf100", "low-pass 100 rad/s on the adaptation signal", "reference", (("lpf", 100.0),)),
    ("lpf500", "low-pass 500 rad/s on the adaptation signal", "reference", (("lpf", 500.0),)),
    ("nsub10", "sub-sampled x10: predictor, laws, filter integrators (u held)", "reference", (("n_sub", 10),)),
    ("fmu-ts4", "sub-sampled x4, u too (FMU, Ts = 0.25 ms)", "fmu", (("Ts", 2.5e-4),)),
    ("fmu-ts10", "sub-sampled x10, u too (FMU, Ts = 0.1 ms)", "fmu", (("Ts", 1e-4),)),
]
#: (base variant, filter gain, Gammas): the paper law at the paper's K, at the grid's best K, the default
BASES = [(0, 65.0, GAMMAS_V0), (0, 20.0, GAMMAS_V0), (3, 15.0, (100.0, 1e5))]

#: ablation of the default (variant 3, Gamma 100): (label, controller, base, params, options)
ABLATION = [
    ("variant 3, all elements (Gamma 100)", "fmu", 3, (), ()),
    ("fuzzy gradient laws off (Gamma = 0: theta_hat = 0, Omega_hat = 0.01 frozen)", "fmu", 3, (("Gamma", 0.0),), ()),
    ("the fixed linear twin (variant 4, l1-linear: no predictor, no adaptation)", "fmu", 4, (), ()),
    ("beta off (= variant 2, Gamma 100)", "fmu", 2, (), ()),
    ("beta unfiltered (w_beta = 0)", "fmu", 3, (("w_beta", 0.0),), ()),
    ("second-order filter off, D = 1/s (variant 1 + beta)", "reference", 3, (), (("filter2", False),)),
    ("piecewise-constant law off (gradient laws only, Gamma 100)", "reference", 3, (), (("pc", False),)),
    ("piecewise-constant law off, Gamma 1e6 (best of 1e2 ... 1e6)", "reference", 3, (("Gamma", 1e6),),
     (("pc", False),)),
    ("only the piecewise-constant law + D = 1/s (variant 1, Gamma 0)", "fmu", 1, (("Gamma", 0.0),), ()),
    ("piecewise-constant law + 2nd-order filter (variant 2, Gamma 0)", "fmu", 2, (("Gamma", 0.0),), ()),
    ("Gamma = 0 with Omega_hat frozen at 0.5 instead of 0.01", "fmu", 3, (("Gamma", 0.0), ("Omega_0", 0.5)), ()),
]
PC_OFF_GAMMAS = (1e3, 1e4, 1e5)   # besides 1e2 and 1e6 above, to back "best of"

#: noise on the measured v (m/s) and a (m/s^2): (label, sigma_v, sigma_a)
NOISE_VA = [("none", 0.0, 0.0), ("v: 1e-4 m/s", 1e-4, 0.0), ("a: 1e-2 m/s^2", 0.0, 1e-2),
            ("v: 1e-3 m/s, a: 0.1 m/s^2", 1e-3, 1e-1)]


#: controllers of the noise table: the default, beta unfiltered, no beta
#: the parameters every run here starts from: variant 3 at its Gamma (the FMU default before variant 5)
STUDIED = {"variant": 3, "Gamma": 100.0}   # with the exact-state gains (EXACT_FMU_PARAMETERS)
NOISE_CTRLS = [("v3", (("variant", 3),)), ("v3raw", (("variant", 3), ("w_beta", 0.0))), ("v2", (("variant", 2),))]


def _fmu_params(base, gain, gamma, extra=()):
    return tuple(sorted({"variant": base, "Gamma": gamma, GAIN[base][0]: gain, **dict(extra)}.items()))


def build_specs(fmu_dir) -> list[LoopSpec]:
    fd = str(fmu_dir)
    specs = []
    for base, gain, gammas in BASES:
        gname = GAIN[base][0]
        for key, _, ctrl, extra in REMEDIES:
            for g in gammas:
                for w in (W_SLOW, W_FAST):
                    tag = f"rem|{base}|{gain:g}|{key}|{g:g}"
                    if ctrl == "fmu":
                        specs.append(LoopSpec(ctrl="fmu", params=_fmu_params(base, gain, g, extra), w=w,
                                              fmu_dir=fd, tag=tag))
                    else:
                        specs.append(LoopSpec(base=base, params=((gname, gain), ("Gamma", g)), opts=extra, w=w,
                                              fmu_dir=fd, tag=tag))
    ab = list(ABLATION) + [(f"pc off, Gamma {g:g}", "reference", 3, (("Gamma", g),), (("pc", False),))
                           for g in PC_OFF_GAMMAS]
    for i, (lab, ctrl, base, params, opts) in enumerate(ab):
        for w in (W_SLOW, W_FAST):
            for F in (200.0, 0.0):
                if ctrl == "fmu":
                    p = tuple(sorted({"variant": base, **dict(params)}.items()))
                    specs.append(LoopSpec(ctrl="fmu", params=p, w=w, F_amp=F, fmu_dir=fd, tag=f"abl|{i}"))
                else:
                    specs.append(LoopSpec(base=base, params=params, opts=opts, w=w, F_amp=F, fmu_dir=fd,
                                          tag=f"abl|{i}"))
    for i, (lab, sv, sa) in enumerate(NOISE_VA):
        for key, p in NOISE_CTRLS:
            for w in (W_SLOW, W_FAST):
                specs.append(LoopSpec(ctrl="fmu", params=p, w=w, noise_v=sv, noise_a=sa,
                                      seed=7, fmu_dir=fd, tag=f"noise|{i}|{key}"))
    # the check: the reference with default options against the FMU (variant 3, as STUDIED)
    for w in (W_SLOW, W_FAST):
        specs.append(LoopSpec(base=3, w=w, fmu_dir=fd, tag="check|reference|3"))
        specs.append(LoopSpec(ctrl="fmu", w=w, fmu_dir=fd, tag="check|fmu|3"))
    return specs


def _best(rows_by_g: dict, du_limit: float = 0.05):
    """l1_pneumatic_cosim.study.grid.best_gamma's criterion on {Gamma: (row 0.2 pi, row 0.4 pi)}."""
    return best_of({g: rs for g, rs in rows_by_g.items() if all(r.get("finite") for r in rs)}, du_limit)


@dataclass
class Results:
    rows: list = field(default_factory=list)
    n_runs: int = 0
    seconds: float = 0.0


def run(fmu_dir: Path, grid_dir: Path | None = None, workers: int = 2) -> Results:
    t0 = time.perf_counter()
    n = len(run_tracking_grid(grid_dir, fmu_dir, workers=workers)) if grid_dir is not None else 0
    specs = build_specs(fmu_dir)
    rows = run_loops(specs, workers)
    return Results(rows, n + len(rows), time.perf_counter() - t0)


def _e(x):
    return f"{x:.3e}" if x == x else "nan"


def _cell(r):
    if not r.get("finite", False):
        return "diverged"
    return f"{_e(r['mean_abs_e'])} / {r['max_abs_u']:.2f} / {r['du_rms']:.4f}"


def _get(rows, tag, wp, F=200.0):
    return next(r for r in rows if r["tag"] == tag and r["w_over_pi"] == wp and r["F_amp"] == F)


def verdict(base_pair, pair) -> tuple[bool, str]:
    """'helps' if the remedy lowers mean |e| by >= 10 % on both perturbed trajectories with
    du_rms <= max(0.05 V, the baseline's) on both, or makes a chattering baseline smooth (du_rms
    <= 0.05 V on both) without raising mean |e| by more than 10 %."""
    if not all(r.get("finite") for r in pair):
        return False, "diverges"
    ratios = [r["mean_abs_e"] / b["mean_abs_e"] for r, b in zip(pair, base_pair)]
    smooth = all(r["du_rms"] <= 0.05 for r in pair)
    base_smooth = all(b["du_rms"] <= 0.05 for b in base_pair)
    du_ok = all(r["du_rms"] <= max(0.05, b["du_rms"]) for r, b in zip(pair, base_pair))
    txt = f"mean abs(e) x{ratios[0]:.2f} / x{ratios[1]:.2f}"
    if all(q <= 0.9 for q in ratios) and du_ok:
        return True, txt + (", smooth" if smooth else ", still chatters")
    if smooth and not base_smooth and all(q <= 1.1 for q in ratios):
        return True, txt + ", makes it smooth"
    return False, txt + (", smooth" if smooth else ", chatters")


def _check_deviation(rows) -> float:
    """The reference's largest relative deviation in mean |e| from the FMU's runs of variant 3."""
    chk = [(_get(rows, "check|reference|3", wp), _get(rows, "check|fmu|3", wp)) for wp in (0.2, 0.4)]
    return max(abs(p["mean_abs_e"] - f["mean_abs_e"]) / f["mean_abs_e"] for p, f in chk)


def _remedies_intro_lines(rows) -> list[str]:
    return [
        "## Remedies tried (deliverable 2)",
        "",
        "Each remedy was run in the loop with the plant FMU (docs/model.md section 4, perturbation on, 0.2 pi and 0.4 pi) "
        "with the Python reference controller/l1_fuzzy.py and one of its study options (controller.L1Options), which "
        "with default options is the FMU's law bit for bit (tests/test_variants.py; here the reference reproduces "
        "the FMU's runs of variant 3 to a relative "
        f"{_check_deviation(rows):.1e} in mean |e|), or with the FMU itself where the FMU can do it (sub-sampling: `doStep` of 1 ms "
        "performs 1 ms/Ts updates with the inputs held). Cells: mean |e| (m) / max |u| (V) / du_rms (V). "
        "For variant 0 every remedy gets its best Gamma over 1e3 ... 1e6 (criterion of the sweep); variant 3 is "
        "shown at the default Gamma 100 and at 1e5, where the gradient laws do move. 'proj' is the fraction of law "
        "evaluations at which the clamp or the projection operator changed the update (0.2 pi). "
        "Verdict rule: a remedy helps if it lowers mean |e| by at least 10 % on both trajectories without more "
        "du_rms (or makes a chattering law smooth without costing more than 10 %); the ratios are to the clamping "
        "baseline of the same block (at its own best Gamma).",
        "",
    ]


def _remedy_block_title(base: int, gain: float) -> str:
    what = (" (the paper's law and gain)" if base == 0 and gain == 65
            else " (the grid's best K for variant 0)" if base == 0 else " (the default)")
    return f"**On variant {base}, {GAIN[base][0]} = {gain:g}**" + what


def _remedy_pairs(rows, base: int, gain: float, gammas) -> dict:
    """key -> {Gamma: (row at 0.2 pi, row at 0.4 pi)} for every remedy of one block."""
    return {key: {g: (_get(rows, f"rem|{base}|{gain:g}|{key}|{g:g}", 0.2),
                      _get(rows, f"rem|{base}|{gain:g}|{key}|{g:g}", 0.4)) for g in gammas}
            for key, *_ in REMEDIES}


def _shown_gammas(pairs: dict, base: int, gammas) -> dict:
    """key -> the Gammas shown: variant 0 its best only (None if none qualifies), else all of them."""
    if base == 0:
        return {key: [_best(pairs[key])[0]] for key in pairs}
    return {key: list(gammas) for key in pairs}


def _remedy_row(lab: str, g: float, pair, vtxt: str) -> str:
    pa = pair[0].get("proj_active")
    return (f"| {lab} | {g:g} | {_cell(pair[0])} | {_cell(pair[1])} | "
            f"{'-' if pa is None else f'{100 * pa:.0f} %'} | {vtxt} |")


def _remedy_table_lines(rows, base: int, gain: float, gammas) -> tuple[list[str], list]:
    """One block's table and the remedies in it that help, as (base, gain, key, Gamma)."""
    lines = [_remedy_block_title(base, gain), "",
             "| remedy | Gamma | 0.2 pi | 0.4 pi | proj | verdict |", "|---|---|---|---|---|---|"]
    kept = []
    pairs = _remedy_pairs(rows, base, gain, gammas)
    shown = _shown_gammas(pairs, base, gammas)
    for key, lab, _, _ in REMEDIES:
        for g in shown[key]:
            if g is None:
                continue
            pair = pairs[key][g]
            if key == "clamp":
                vtxt = "baseline"
            else:
                # variant 0's baseline is the clamp at its own best Gamma, the others' at the same Gamma
                ok, vtxt = verdict(pairs["clamp"][shown["clamp"][0] if base == 0 else g], pair)
                vtxt = ("**helps**: " if ok else "no: ") + vtxt
                if ok:
                    kept.append((base, gain, key, g))
            lines.append(_remedy_row(lab, g, pair, vtxt))
    return lines + [""], kept


def _kept_bullet(kept: list) -> str:
    if kept:
        return ("- By the verdict rule these help: " + ", ".join(f"{k} on variant {b} ({GAIN[b][0]} {g:g}, "
                                                                f"Gamma {gm:g})" for b, g, k, gm in kept)
                + ". All are sub-sampling: with u too it is the FMU's Ts parameter already; the variant-0 law stays "
                  "far from the target and chatters with it, so it is not the default.")
    return ("- None of the three helps by the verdict rule, so none became an FMU variant; the kept remedies stay "
            "the piecewise-constant adaptive law, the second-order filter and the beta correction (variants 1-3).")


def _remedy_findings_lines(kept: list) -> list[str]:
    return [
        "What the numbers say:",
        "",
        "- **Smooth projection** (the operator of the paper's eqs. 23-24, Hovakimyan & Cao, tolerance eps). On variant 0 "
        "the estimates sit on their bounds most of the time (proj column), so the projection matters there; per element "
        "(the paper's box [-20, 20]^27, [0.01, 20]) it changes nothing that counts, and the paper's literal ball "
        "||theta|| <= theta_max, which is much tighter than the box (its corners are at 20 sqrt(27) = 104), lowers "
        "du_rms but the law still chatters and the 0.4 pi error does not improve: the chattering comes from the sampled "
        "s loop with K = 65 > 1/(b Ts) (next section), which no projection touches. On variant 3 theta_hat never comes "
        "near its bound (theta_norm about 0.02); the few per cent it gains come from Omega_hat only: Omega_0 = "
        "Omega_min = 0.01 lies in the boundary layer of the lower bound, where the operator damps decreases and not "
        "increases, so Omega_hat ratchets up (0.05 instead of 0.02 at the end of the 0.2 pi run), and Omega_hat sets "
        "the bandwidth of the filter loop (the ablation below: freezing it at another value moves the error more). "
        "That is a side effect on one estimate's level, not a better projection: not kept.",
        "- **Low-pass filter on the adaptation signal** (the prediction error that drives the gradient laws): on "
        "variant 0 it puts a lag into the predictor-adaptation loop and makes it worse (saturated at 10 V); on variant 3 "
        "it removes the small du_rms rise of Gamma 1e5 at best and otherwise changes nothing, because the "
        "piecewise-constant law has already cancelled the prediction error that the filter would smooth. Not kept.",
        "- **Sub-sampled adaptation** (predictor and laws at 0.1-0.25 ms between the 1 ms communication points, "
        "inputs held; with u held or u sub-sampled too): on variant 0 it lowers the error by up to some tens of per "
        "cent (at K = 20 and Gamma 1e6 by about 16 %, with lower du_rms, which the verdict rule counts as help) but "
        "never stops the chattering: the measurement still arrives every 1 ms, so the delay of the s loop, the "
        "cause, is unchanged. On variant 3 it changes nothing (the piecewise-constant law is exact for the sampled "
        "predictor at any internal rate). Sub-sampling u too needs no new variant: it is the FMU's Ts parameter "
        "(`--set controller.Ts=2.5e-4`); the default keeps Ts = 1 ms because there it gains nothing.",
        "- Tried earlier (numbers from the previous study, a Python copy of the law in the loop): the fully explicit update "
        "order (K 65, Gamma 1e3: 2.54e-3 / 3.90e-3 m, du_rms 1.3 V; Gamma 1e4: diverges to +-10 V, du_rms 15.5 V); "
        "predictor error feedback 200 1/s (K 65, Gamma 1e4: +-10 V limit cycle, du_rms 20 V; K 30: 7.0e-3 / 1.2e-2 m, "
        "du_rms 0.3 V). Not kept.",
        _kept_bullet(kept),
        "",
    ]


def _remedies_section(rows) -> tuple[list[str], list]:
    """The section "Remedies tried" and the remedies that help, block by block as in BASES."""
    lines, kept = _remedies_intro_lines(rows), []
    for base, gain, gammas in BASES:
        block, block_kept = _remedy_table_lines(rows, base, gain, gammas)
        lines += block
        kept += block_kept
    return lines + _remedy_findings_lines(kept), kept


#: the ablation table's columns: (w / pi, F_amp)
ABLATION_COLUMNS = ((0.2, 200.0), (0.4, 200.0), (0.2, 0.0), (0.4, 0.0))


def _ablation_cells(rows) -> list[list[dict]]:
    """For each ABLATION row, its runs in the order of ABLATION_COLUMNS."""
    return [[_get(rows, f"abl|{i}", wp, F) for wp, F in ABLATION_COLUMNS] for i in range(len(ABLATION))]


def _ablation_table_lines(cells) -> list[str]:
    return [
        "## What variant 3's performance comes from (ablation; variant 3 was the default before variant 5)",
        "",
        "Variant 3 at Gamma 100 with one L1 element switched off at a time (FMU where a parameter does it, else the "
        "reference with an option). Cells: mean |e| (m) / max |u| (V) / du_rms (V).",
        "",
        "| configuration | 0.2 pi, F on | 0.4 pi, F on | 0.2 pi, F off | 0.4 pi, F off |",
        "|---|---|---|---|---|",
        *(f"| {lab} | " + " | ".join(_cell(c) for c in row) + " |" for (lab, *_), row in zip(ABLATION, cells)),
        "",
    ]


def _pc_off_lines(rows) -> list[str]:
    """The piecewise-constant law off at PC_OFF_GAMMAS (the runs after ABLATION's)."""
    pc_off = {g: [_get(rows, f"abl|{len(ABLATION) + j}", wp) for wp in (0.2, 0.4)]
              for j, g in enumerate(PC_OFF_GAMMAS)}
    return ["Piecewise-constant law off at the other Gammas (F on, 0.2 pi / 0.4 pi): " + "; ".join(
        f"Gamma {g:g}: {_cell(p[0])} and {_cell(p[1])}" for g, p in pc_off.items()) + ".", ""]


def _error_ratio(a, b, i: int) -> float:
    """mean |e| of configuration b over that of a, in ablation column i."""
    return b[i]["mean_abs_e"] / a[i]["mean_abs_e"]


def _ablation_findings_lines(cells) -> list[str]:
    d0, g0, lin, nb, _, nf, npc = cells[:7]   # the rows of ABLATION, in its order
    x = _error_ratio
    return [
        f"- **Piecewise-constant law: essential, but not as adaptation.** Without it (the gradient laws alone, with "
        f"the same filter and beta) the error is x{x(d0, npc, 0):.0f} / x{x(d0, npc, 1):.0f} larger at Gamma 100 and "
        "the law chatters; no Gamma up to 1e6 gives it back smoothly. What it does is reset the predictor to the "
        "measurement every sample, which turns the controller into the fixed linear law on s of `l1-linear` "
        "(docs/model.md section 2.6; the tables above show the two within a fraction of a per cent).",
        f"- **The fixed linear twin (variant 4, `l1-linear`): x{x(d0, lin, 0):.3f} / x{x(d0, lin, 1):.3f}** of the "
        "error of variant 3, with no predictor, no fuzzy basis and no adaptation at all.",
        f"- **Second-order filter D(s) = (s + z_D)/s^2: a factor x{x(d0, nf, 0):.0f} / x{x(d0, nf, 1):.0f}** "
        "(D = 1/s instead). The extra integrator is what removes the error left by a slowly varying disturbance.",
        f"- **beta: a factor x{x(d0, nb, 0):.1f} / x{x(d0, nb, 1):.1f} with the perturbation, "
        f"x{x(d0, nb, 2):.2f} / x{x(d0, nb, 3):.2f} without.** It only acts where the force changes; see the next "
        "section for what it compensates.",
        f"- **Fuzzy gradient laws: about nothing at variant 3's Gamma 100.** Freezing theta_hat and Omega_hat at their "
        f"initial values (Gamma = 0) changes mean |e| by x{x(d0, g0, 0):.3f} / x{x(d0, g0, 1):.3f}; theta_hat stays "
        "near 0 and Omega_hat drifts from 0.01 to about 0.02. At larger Gamma they do not help either (the Gamma sweep: "
        "the best Gamma is the smallest of the grid). The performance of variant 3 is that of a fixed linear law "
        "on s (K_pc (p + alpha)(p + z_D)/p^2, plus beta): no result here is owed to adaptation or to the fuzzy "
        "approximation of the paper. Omega_hat's level matters through the filter loop (-Omega_hat u in r): frozen "
        "at 0.5 it trades error between the trajectories (last row); that is a tuning of the filter, not "
        "adaptation.",
        "",
    ]


def _ablation_section(rows) -> list[str]:
    cells = _ablation_cells(rows)
    return _ablation_table_lines(cells) + _pc_off_lines(rows) + _ablation_findings_lines(cells)


def _floor_error(frows, lab: str, wp: float, mode: str) -> float:
    """mean |e| of the error-floor run of controller lab at w = wp pi with the force input mode."""
    return next(r for r in frows if r["tag"] == f"{lab}|{mode}" and r["w_over_pi"] == wp)["mean_abs_e"]


def _beta_cause_lines(frows) -> list[str]:
    """What beta compensates, from the error-floor runs (none without them)."""
    if not frows:
        return []
    v2, v3 = "L1 variant 2 (no beta)", "L1 variant 3 (with beta)"

    def fr(lab, wp, mode):
        return _e(_floor_error(frows, lab, wp, mode))
    return [
        f"- **beta compensates the zero-order hold of F_ext, nothing else.** With the force held over each step, "
        f"variant 2 (no beta) has {fr(v2, 0.2, 'held')} / {fr(v2, 0.4, 'held')} m and variant 3 "
        f"{fr(v3, 0.2, 'held')} / {fr(v3, 0.4, 'held')} m. With the force integrated with its derivative "
        f"(fmi2SetRealInputDerivatives, the master's default) variant 2 has {fr(v2, 0.2, 'derivative')} / "
        f"{fr(v2, 0.4, 'derivative')} m and variant 3 {fr(v3, 0.2, 'derivative')} / "
        f"{fr(v3, 0.4, 'derivative')} m: once the plant sees the force as it is, beta no longer earns its "
        "place (it stays in variant 3 for masters that hold the inputs).",
    ]


def _beta_definition_lines() -> list[str]:
    return [
        "- **Definition** (C and Python identical; `beta` and `w_beta` are FMU variables with this description): "
        "beta is defined per communication step from the inputs at two consecutive communication points, "
        "beta_raw_k = (v_k - v_{k-1})/h_{k-1} - (a_{k-1} + a_k)/2, h_{k-1} = t_k - t_{k-1} the step that just ended, "
        "computed at every doStep whatever the inputs (no equality test), 0 at the first communication point, then "
        "low-pass filtered, beta_k = e^{-w_beta h_{k-1}} beta_{k-1} + (1 - e^{-w_beta h_{k-1}}) beta_raw_k "
        "(w_beta = 30 1/s by default, 0 = unfiltered), and held over the h/Ts samples of the step. The former rule "
        "(keep beta when v and a repeat) was a heuristic for a master that repeats inputs; under the definition a "
        "repeated v means zero mean acceleration over the step, and beta says so.",
        "- **Sensor noise.** The robustness table's noise case (and the plant set-up of docs/model.md) puts noise on the "
        "measured y only; v and a are exact there. beta differentiates v (gain 1/h = 1000 1/s), so noise on v is its "
        "weak point: unfiltered, 1e-4 m/s of white noise on v (0.1 mm/s) already drives variant 3 to +-10 V "
        "chattering. beta is a slowly varying bias (the change of the force per step over 2M, following the "
        "perturbation's edges of about 0.2 s), so it can be averaged: the low-pass at w_beta = 30 1/s is the fix "
        "(chosen from 10, 30, 100 1/s: 10 costs 50 % nominally, 100 lets the noise through). "
        "White noise on the measured v and a (the FMU in the loop, seed 7; variant 2 is the same law without beta):",
        "",
    ]


#: the noise table's names of NOISE_CTRLS' keys
NOISE_CTRL_NAMES = {"v3": "variant 3 (w_beta 30)", "v3raw": "variant 3, w_beta = 0", "v2": "variant 2"}


def _noise_table_lines(rows) -> list[str]:
    columns = [(k, wp) for wp in (0.2, 0.4) for k, _ in NOISE_CTRLS]
    lines = ["| noise on v, a | " + " | ".join(f"{NOISE_CTRL_NAMES[k]} {wp:g} pi" for k, wp in columns) + " |",
             "|---|" + "---|" * (2 * len(NOISE_CTRLS))]
    for i, (lab, _, _) in enumerate(NOISE_VA):
        lines.append(f"| {lab} | " + " | ".join(_cell(_get(rows, f"noise|{i}|{k}", wp)) for k, wp in columns) + " |")
    return lines + [""]


def _noise_on_a_lines() -> list[str]:
    return [
        "Noise on a enters s directly and the piecewise-constant law passes it at about 1/Ts, in variant 2 as much "
        "as in variant 3 (du_rms of tenths of a volt at 1e-2 m/s^2): a bench with a noisy accelerometer needs a "
        "filtered a or a smaller K_pc whichever variant is used.",
        "",
    ]


def _beta_section(rows, frows) -> list[str]:
    return (["## The beta correction: what it compensates, and how it is defined", ""]
            + _beta_cause_lines(frows) + _beta_definition_lines() + _noise_table_lines(rows) + _noise_on_a_lines())


def write_sections(L: list, res: Results, frows=None) -> dict:
    """Appends the sections to the report lines L; returns {'kept': [...]} (remedies that help).
    frows: the error-floor runs (tracking.TableRuns.floor) for beta's cause; without them it is left out."""
    remedies, kept = _remedies_section(res.rows)
    L.extend(remedies)
    L.extend(_ablation_section(res.rows))
    L.extend(_beta_section(res.rows, frows))
    return {"kept": kept}


def summary_lines(res: Results) -> list[str]:
    """Bullets for the report's summary."""
    rows = res.rows
    d = [_get(rows, "abl|0", wp) for wp in (0.2, 0.4)]
    g0 = [_get(rows, "abl|1", wp) for wp in (0.2, 0.4)]
    lin = [_get(rows, "abl|2", wp) for wp in (0.2, 0.4)]
    raw = [_get(rows, "noise|1|v3raw", wp) for wp in (0.2, 0.4)]
    filt = [_get(rows, "noise|1|v3", wp) for wp in (0.2, 0.4)]
    kept = write_sections([], res)["kept"]
    return [
        "- Remedies measured here (smooth projection, low-pass filter on the adaptation signal, sub-sampled "
        "adaptation), on the paper law and on variant 3: "
        + ("none helps by the rule of the section \"Remedies tried\", so none is in the FMU." if not kept else
           f"{len(kept)} case{' helps' if len(kept) == 1 else 's help'} by the rule of the section \"Remedies tried\" ("
           + ", ".join(sorted({k for _, _, k, _ in kept})) + " on variant 0; the variant-0 law still chatters; "
           "sub-sampling with u too is the FMU's Ts parameter); nothing helps variant 3, so no new FMU variant."),
        f"- Ablation of variant 3 (the former default): its adaptive parts are idle. Gamma = 0 gives {_e(g0[0]['mean_abs_e'])} / "
        f"{_e(g0[1]['mean_abs_e'])} m and the fixed linear twin (variant 4) {_e(lin[0]['mean_abs_e'])} / "
        f"{_e(lin[1]['mean_abs_e'])} m against {_e(d[0]['mean_abs_e'])} / {_e(d[1]['mean_abs_e'])} m: its tracking "
        "is that of a fixed linear law on s, not of the fuzzy approximator or the adaptive laws.",
        "- beta compensates the zero-order hold of F_ext only (section \"The beta correction\"); with the input "
        "derivative the master passes by default it no longer earns its place. Unfiltered it turns 1e-4 m/s of "
        f"noise on v into +-10 V chattering (du_rms {raw[0]['du_rms']:.2f} V); the low-pass at w_beta = 30 1/s "
        f"keeps du_rms at {filt[0]['du_rms']:.3f} / {filt[1]['du_rms']:.3f} V there.",
    ]
