"""The tracking study (`python -m l1_pneumatic_cosim study`): runs the closed loops and writes tracking-study.md
(`--docs`: the tracked docs/tracking-study.md).

Everything in the report is computed here from runs of the built FMUs (l1_pneumatic_cosim.study.runs.simulate):
the Gamma sweep of each controller variant, the paper's Tables 1-2 with this simulation's rows,
the per-variant numbers, the experiment that locates the remaining error floor (the force input
held over the 1 ms communication step) and the robustness table. With --grid-dir the full Gamma x K
grid of `python -m l1_pneumatic_cosim sweep` (its CSV and plots) is summarised too.
"""
from __future__ import annotations

import sys

import csv
import shutil
import time
from dataclasses import dataclass
from typing import Callable
from pathlib import Path

import numpy as np

from l1_pneumatic_cosim.argtypes import positive_int
from l1_pneumatic_cosim.fmu import store as fmu_store
from l1_pneumatic_cosim.recording import StagedFolder, check_block, replace_block
from l1_pneumatic_cosim.loop import CONTROLLERS, Scenario, trajectory_of
from l1_pneumatic_cosim.loop.closed_loop import describe
from l1_pneumatic_cosim.loop.controllers import l1_variants
from l1_pneumatic_cosim.loop.paper_values import PAPER_LABELS, PAPER_TABLES, TARGET_MEAN_ABS_E
from l1_pneumatic_cosim.loop.sensing import SENSINGS
from l1_pneumatic_cosim.study import bench_adaptive, bench_sensing, gain_ablation, lqg_tracker
from l1_pneumatic_cosim.study import remedies as study_remedies
from l1_pneumatic_cosim.study import robustness
from l1_pneumatic_cosim.study.grid import GAIN, GAMMAS, KS, W_FAST, W_SLOW, best_gamma, finish_gamma_figure, run_tracking_grid
from l1_pneumatic_cosim.study.runs import SPI_K, StudySpec, SweepError, run_specs, simulate

#: the paper's Tables 1-2 by w/pi: controller name -> mean |e|, (min e, max e), std e, all in m
PAPER = {float(t[:3]): {PAPER_LABELS[k]: (m["mean_abs_e"], (m["min_e"], m["max_e"]), m["std_e"])
                        for k, m in table.items()} for t, table in PAPER_TABLES.items()}
TARGET = {float(t[:3]): v for t, v in TARGET_MEAN_ABS_E.items()}
#: what each L1 variant computes (its item's description in model.toml)
VARIANT_NAMES = {i.value: i.description for i in l1_variants().items}
ROBUSTNESS = [
    ("nominal", {}, {}, 0.0),
    ("mass -50 %", {"M": 8.5}, {}, 0.0),
    ("mass +50 %", {"M": 25.5}, {}, 0.0),
    ("C_max -30 %", {"C_max": 0.7e-8}, {}, 0.0),
    ("C_max +30 %", {"C_max": 1.3e-8}, {}, 0.0),
    ("perturbation x2", {}, {"F_amp": 400.0}, 0.0),
    ("sensor noise 10 um", {}, {}, 10e-6),
]


def _spec(ctrl, w, F=200.0, params=(), plant=(), noise=0.0, fmu_dir=None, tag="", input_derivatives=True, **kw):
    # the tracking study of variants 0-5 is on exact states (the section on bench sensing is its own)
    scenario = Scenario(trajectory=trajectory_of(w), perturbation=F != 0.0, F_amp=F or Scenario.F_amp,
                        input_derivatives=input_derivatives, sensing="exact")
    return StudySpec(ctrl, scenario, params=tuple(sorted(dict(params).items())),
                     plant=tuple(sorted(dict(plant).items())), noise=noise, fmu_dir=str(fmu_dir), tag=tag, **kw)


def _l1(variant, gamma, **extra):
    name, k = GAIN[variant]
    return {"variant": variant, "Gamma": gamma, name: k, **extra}


def _e(x):
    return f"{x:.3e}" if np.isfinite(x) else "nan"


def _gamma_plot(rows, refs, path: Path):
    from l1_pneumatic_cosim import figure
    fig, axes = figure.subplots(2, 2, figsize=(12, 7.5), sharex=True)
    for col, wp in enumerate((0.2, 0.4)):
        for v in sorted(GAIN):
            sel = sorted((r for r in rows if r["variant"] == v and r["w_over_pi"] == wp and r["F_amp"] == 200.0),
                         key=lambda r: r["Gamma"])
            name, k = GAIN[v]
            lab = f"variant {v} ({name} = {k:g})"
            axes[0, col].loglog([r["Gamma"] for r in sel], [r["mean_abs_e"] for r in sel], "o-", ms=3, label=lab)
            axes[1, col].loglog([r["Gamma"] for r in sel], [max(r["du_rms"], 1e-4) for r in sel], "o-", ms=3,
                                label=lab)
        for r in refs:
            if r["w_over_pi"] == wp and r["F_amp"] == 200.0 and r["tag"] in ("PID", "limit"):
                axes[0, col].axhline(r["mean_abs_e"], ls="--" if r["tag"] == "PID" else ":",
                                     color="k" if r["tag"] == "PID" else "r",
                                     label="PID" if r["tag"] == "PID" else f"fast-adaptation limit (PI on s, K={SPI_K:g})")
        axes[0, col].axhline(TARGET[wp], color="g", ls="-.", label="paper's L1 (target)")
        axes[0, col].set_title(f"w = {wp:g} pi rad/s, perturbation on")
    finish_gamma_figure(fig, axes, path, legends=(axes[0, 0], axes[1, 1]))


def _trace_plot(specs_rows, path: Path):
    from l1_pneumatic_cosim import figure
    fig, axes = figure.subplots(2, 1, figsize=(11, 6.5), sharex=True)
    for label, spec in specs_rows:
        sig = simulate(spec, record=True)["signals"]
        axes[0].plot(sig["t"], sig["e"] * 1e3, lw=0.9, label=label)
        axes[1].plot(sig["t"], sig["u"], lw=0.9, label=label)
    axes[0].set_ylabel("e (mm)")
    axes[0].set_ylim(-4, 4)
    axes[1].set_ylabel("u (V)")
    axes[1].set_xlabel("t (s)")
    axes[0].legend(fontsize=7)
    axes[0].set_title("w = 0.2 pi rad/s, perturbation on")
    fig.tight_layout()
    figure.save(fig, path, reproducible=True)   # committed to docs: the same bytes whatever the matplotlib version


#: the error-floor experiment's ways of passing F_ext over the 1 ms step: (name, plant substeps, with derivative)
FLOOR_MODES = (("held", 1, False), ("derivative", 1, True), ("refreshed", 10, False))
#: the controllers of the paper's Tables 1-2 beside the paper's rows, in the tables' order
TABLE_CONTROLLERS = ("l1-v5", "l1-gamma0", "l1-v3", "l1-linear", "l1-paper", "l1-paper-fmu-gamma", "spi", "pid", "pi")


@dataclass(frozen=True)
class SweepRuns:
    """Part 1: the Gamma sweep of each variant and the reference controllers' runs beside it."""
    variants: list[dict]          # tagged v<variant>
    references: list[dict]        # tagged PID, PI, limit
    best: dict[int, tuple]        # variant -> (best Gamma, smooth at it), grid.best_gamma's criterion

    @property
    def n_runs(self) -> int:
        return len(self.variants) + len(self.references)

    @property
    def paper_gamma(self) -> float:
        """The paper-literal law's (variant 0's) best Gamma."""
        return self.best[0][0]

    def at(self, variant: int, gamma: float, wp: float, F: float) -> dict:
        return next(r for r in self.variants if r["variant"] == variant and r["Gamma"] == gamma
                    and r["w_over_pi"] == wp and r["F_amp"] == F)

    def reference(self, tag: str, wp: float, F: float = 200.0) -> dict:
        return next(r for r in self.references if r["tag"] == tag and r["w_over_pi"] == wp and r["F_amp"] == F)


@dataclass(frozen=True)
class TableRuns:
    """Part 2: the tables' controllers, the error floor, the robustness table and the scenarios."""
    labels: dict[str, str]        # TABLE_CONTROLLERS key -> its label (the tag of its rows)
    tables: list[dict]
    floor_labels: tuple[str, ...]
    floor: list[dict]             # tagged "<floor label>|<FLOOR_MODES name>"
    off_nominal: list[dict]       # the ROBUSTNESS table's, tagged "<case>|<controller>"
    scenarios: list[dict]         # l1_pneumatic_cosim.study.robustness's rows

    @property
    def n_runs(self) -> int:
        return len(self.tables) + len(self.floor) + len(self.off_nominal) + len(self.scenarios)

    def row(self, key: str, wp: float, F: float = 200.0) -> dict:
        label = self.labels[key]
        return next(r for r in self.tables if r["tag"] == label and r["w_over_pi"] == wp and r["F_amp"] == F)

    def pair(self, key: str, metric: str = "mean_abs_e", fmt: Callable[[float], str] = _e) -> str:
        """A metric at 0.2 pi / 0.4 pi, perturbation on."""
        return " / ".join(fmt(self.row(key, wp)[metric]) for wp in (0.2, 0.4))

    def floor_row(self, label: str, mode: str, wp: float) -> dict:
        return next(r for r in self.floor if r["tag"] == f"{label}|{mode}" and r["w_over_pi"] == wp)

    def off_nominal_row(self, case: str, ctrl: str, wp: float) -> dict:
        return next(r for r in self.off_nominal if r["tag"] == f"{case}|{ctrl}" and r["w_over_pi"] == wp)


def _split(rows: list, *sizes: int) -> list[list]:
    """rows cut into consecutive pieces of these sizes, then the rest."""
    pieces, start = [], 0
    for n in sizes:
        pieces.append(rows[start:start + n])
        start += n
    return [*pieces, rows[start:]]


def _controller_label(key: str, fmu_dir) -> str:
    fmu = fmu_store.L1 if CONTROLLERS[key].model == fmu_store.L1 else fmu_store.PID
    return describe(CONTROLLERS[key], fmu_store.fmu_path(fmu, fmu_dir))


def run_gamma_sweep(fmu_dir: Path, workers: int, part: Callable[[int, str], None]) -> SweepRuns:
    """Part 1: every variant at its filter gain over GAMMAS, both trajectories, with and without F."""
    sweep = [_spec("l1-v5", w, F, _l1(v, g), fmu_dir=fmu_dir, tag=f"v{v}")
             for v in sorted(GAIN) for g in GAMMAS for w in (W_SLOW, W_FAST) for F in (200.0, 0.0)]
    refs = [_spec(c, w, F, p, fmu_dir=fmu_dir, tag=t)
            for c, p, t in (("pid", {}, "PID"), ("pi", {}, "PI"), ("spi", {"K": SPI_K}, "limit"))
            for w in (W_SLOW, W_FAST) for F in (200.0, 0.0)]
    part(1, f"the Gamma sweep of every variant, {len(sweep) + len(refs)} runs")
    variants, references = _split(run_specs(sweep + refs, workers=workers), len(sweep))
    return SweepRuns(variants, references, {v: best_gamma(variants, v, GAIN[v][1]) for v in GAIN})


def run_tables(fmu_dir: Path, best: dict, workers: int, sensing: str, part: Callable[[int, str], None]) -> TableRuns:
    """Part 2, one pool for all: the tables' controllers (the paper-literal law at variant 0's best
    Gamma too), the error floor, L1 variant 5 versus PID off nominal, and the robustness scenarios."""
    g0 = best[0][0]
    params = {key: {} for key in TABLE_CONTROLLERS}
    params.update({"l1-paper": {"Gamma": g0}, "spi": {"K": SPI_K}})
    named = {"l1-paper": f"paper-literal L1 law (variant 0, K 65), Gamma {g0:g} (best of the sweep)",
             "spi": "fast-adaptation limit (PI on s, K %g)" % SPI_K}
    labels = {key: named[key] if key in named else _controller_label(key, fmu_dir) for key in TABLE_CONTROLLERS}
    tspecs = [_spec(key, w, F, params[key], fmu_dir=fmu_dir, tag=labels[key]) for key in TABLE_CONTROLLERS
              for w in (W_SLOW, W_FAST) for F in (200.0, 0.0)]
    # the error floor: the force held over 1 ms, integrated with its derivative (the default), or refreshed
    # every 0.1 ms
    floor_cases = [("L1 variant 2 (no beta)", "l1-v5", _l1(2, best[2][0])),
                   ("L1 variant 3 (with beta)", "l1-v5", _l1(3, best[3][0])),
                   ("l1-linear (with beta)", "l1-linear", {}), ("fast-adaptation limit", "spi", {"K": SPI_K}),
                   ("PID", "pid", {})]
    fspecs = [_spec(c, w, 200.0, p, fmu_dir=fmu_dir, tag=f"{lab}|{mode}", f_substeps=n, input_derivatives=ider)
              for lab, c, p in floor_cases for w in (W_SLOW, W_FAST) for mode, n, ider in FLOOR_MODES]
    rspecs = [_spec(c, w, kw.get("F_amp", 200.0), {}, plant, noise, fmu_dir=fmu_dir, tag=f"{lab}|{c}")
              for lab, plant, kw, noise in ROBUSTNESS for c in ("l1-v5", "pid") for w in (W_SLOW, W_FAST)]
    sspecs = robustness.specs(robustness.CONTROLLERS, fmu_dir, sensing=sensing)
    part(2, f"the tables, the error floor and the robustness scenarios, {len(tspecs + fspecs + rspecs + sspecs)} runs")
    rows = run_specs(tspecs + fspecs + rspecs + sspecs, workers=workers)
    tables, floor, off_nominal, scenarios = _split(rows, len(tspecs), len(fspecs), len(rspecs))
    return TableRuns(labels, tables, tuple(lab for lab, _, _ in floor_cases), floor, off_nominal, scenarios)


def _trace_figure(fmu_dir: Path, paper_gamma: float, path: Path) -> int:
    """The traces of four controllers at 0.2 pi; returns how many runs it made."""
    specs = [("L1 variant 5 (the former default)", _spec("l1-v5", W_SLOW, fmu_dir=fmu_dir)),
                 ("L1 variant 3", _spec("l1-v5", W_SLOW, params={"variant": 3, "Gamma": 100.0}, fmu_dir=fmu_dir)),
                 ("L1 paper-literal (variant 0)", _spec("l1-v5", W_SLOW, params={"variant": 0, "Gamma": paper_gamma},
                                                        fmu_dir=fmu_dir)),
                 ("PID", _spec("pid", W_SLOW, fmu_dir=fmu_dir))]
    _trace_plot(specs, path)
    return len(specs)


def _header_lines(n_runs: int, seconds: float, workers: int) -> list[str]:
    """The title and what the runs of parts 1-4 were (parts 5 and 6, the two bench sections at the
    end, run and describe their own)."""
    return [
        "# Tracking study: the L1 fuzzy controller against the paper's Tables 1-2",
        "",
        "*Generated by `python -m l1_pneumatic_cosim study`; do not edit by hand.* The sections up to \"What a bench "
        "measures\" come from %d closed-loop runs of the built FMUs (%.0f s on %d workers); the two sections from "
        "there on make their own. Metrics of docs/model.md section 4 over t in [5, 15] s; perturbation "
        "F_ext = 200 N tanh(5 sin(2 pi 0.15 t)) unless said otherwise; communication step 1 ms."
        % (n_runs, seconds, workers),
        "",
    ]


def _summary_lines(adaptive: dict, sweep: SweepRuns, tables: TableRuns, rem, labels: dict[str, str]) -> list[str]:
    L = []
    w = L.append
    w("## Summary")
    w("")
    ad = adaptive["res"]["bench"]
    w(f"- **The default** (`l1`, variant 6 on bench sensing: y, p_P, p_N and the reference, no v or a) reads the "
      "plant's gains from bench signals and sets the observer's model gain from them (section \"The bench-adaptive "
      f"default (variant 6)\"): nominal {ad['mine'][('nominal', '0.2pi')]['mean_abs_e']:.2e} / "
      f"{ad['mine'][('nominal', '0.4pi')]['mean_abs_e']:.2e} m against the best fixed law `l1-bench`'s "
      f"{ad['fixed'][('nominal', '0.2pi')]['mean_abs_e']:.2e} / {ad['fixed'][('nominal', '0.4pi')]['mean_abs_e']:.2e} m; "
      f"on target in {adaptive['T1']['bench'][0]} / {adaptive['T1']['noisy-bench'][0]} of 24 robustness runs (bench / "
      "noisy bench; dry friction missed). " + lqg_tracker.summary_clause(adaptive["res"])
      + " The sections up to \"What a bench measures\" study variants 0-5 on exact states (v and a from the plant), "
      "as in the previous releases.")
    lab, pair = tables.labels, tables.pair
    d2 = {wp: tables.row("l1-v5", wp) for wp in (0.2, 0.4)}
    met = all(d2[wp]["mean_abs_e"] <= TARGET[wp] and d2[wp]["du_rms"] <= 0.05 for wp in d2)
    w("Numbers are mean |e| at 0.2 pi / 0.4 pi rad/s, perturbation on (paper: 4.19e-4 / 7.22e-4 m).")
    w("")
    w(f"- **Variant 5, the exact-state default of the previous release** ({lab['l1-v5']}): the paper's L1 structure (predictor, piecewise-constant sigma_hat, "
      "low-pass filter) with Omega_hat made a real estimate of the plant's input gain, the loop gain normalised by "
      f"it (docs/model.md section 2.7): {pair('l1-v5')} m, du_rms "
      f"{pair('l1-v5', 'du_rms', lambda x: f'{x:.4f}')} V (tracking target **{'met' if met else 'not met'}** on "
      f"the nominal plant). Its fixed twin (Omega_rate = 0, every estimate at its start value, Omega_hat at the nominal "
      f"gain): {pair('l1-gamma0')} m. Where adaptation matters is off nominal: section \"Scenarios where "
      "adaptation should matter\" and \"The targets of the gain-adaptive controller\".")
    w(f"- **The former default, variant 3** ({lab['l1-v3']}): {pair('l1-v3')} m. Its predictor is reset to "
      "the measurement every sample, so it acts as the fixed linear law K_pc (p + alpha)(p + z_D)/p^2 on s plus "
      f"beta (docs/model.md section 2.6): the fixed linear twin `l1-linear` (variant 4) gives "
      f"{pair('l1-linear')} m. Its tracking is owed to that linear law, not to the fuzzy approximator or "
      "the adaptive laws.")
    w(f"- **The paper-literal law** (variant 0, K = 65) chatters on this plant: at variant 3's Gamma "
      f"100 {pair('l1-paper-fmu-gamma')} m with du_rms "
      f"{pair('l1-paper-fmu-gamma', 'du_rms', lambda x: f'{x:.2f}')} V; at its best Gamma {sweep.paper_gamma:g} "
      f"{pair('l1-paper')} m, du_rms {pair('l1-paper', 'du_rms', lambda x: f'{x:.2f}')} V "
      f"({'smooth' if sweep.best[0][1] else 'no Gamma of the sweep gives du_rms <= 0.05 V'}).")
    w(f"- **PID** (the paper's baseline): {pair('pid')} m; variant 5 is "
      f"{tables.row('pid', 0.2)['mean_abs_e'] / d2[0.2]['mean_abs_e']:.0f}x / "
      f"{tables.row('pid', 0.4)['mean_abs_e'] / d2[0.4]['mean_abs_e']:.0f}x better on the nominal plant (the paper "
      "measured about 8x on its bench).")
    ok = robustness.counts(tables.scenarios, robustness.CONTROLLERS)
    w("- **Robustness** (section \"Scenarios where adaptation should matter\": the M x C_max grid, dry friction, "
      "payload and supply changes, both trajectories; on target = smooth and within the paper's numbers): "
      + "; ".join(f"{labels[k]} {n}/{m}" for k, (n, m) in ok.items()) + ".")
    if sweep.best[3][0] != 100.0:
        w(f"- Note: the sweep's best Gamma for variant 3 is {sweep.best[3][0]:g}, not the 100 of the `l1-v3` preset "
          "(the sweep is flat there: the adaptive parts are idle).")
    L.extend(study_remedies.summary_lines(rem))
    w("")
    return L


def _variant_lines(sweep: SweepRuns) -> list[str]:
    L = []
    w = L.append
    w("## Variants (`variant` parameter of L1FuzzyController)")
    w("")
    w("Variants 0-3 have the parts of an L1 adaptive controller: a state predictor of s, the paper's fuzzy gradient "
      "laws for theta_hat and Omega_hat (Gamma) and a strictly proper low-pass filter C(s), C(0) = 1. In variants "
      "1-3 the piecewise-constant law resets the predictor to the measurement every sample, which makes them act "
      "as a fixed linear law on s (docs/model.md section 2.6); variant 4 (`l1-linear`) is that law alone, the "
      "yardstick beside every variant (Gamma does nothing in it: its sweep line is flat). `--set "
      "controller.variant=0` gives the paper-literal law exactly (tested against controller/l1_fuzzy.py).")
    w("")
    w("| variant | what | filter gain | best Gamma | smooth at best Gamma |")
    w("|---|---|---|---|---|")
    best = sweep.best
    for v in sorted(GAIN):
        w(f"| {v} | {VARIANT_NAMES[v]} | {GAIN[v][0]} = {GAIN[v][1]:g} | {best[v][0]:g} | {'yes' if best[v][1] else 'no'} |")
    w("")
    w("Best Gamma: the smallest geometric mean of mean |e| over the two perturbed trajectories among the Gammas "
      "with du_rms <= 0.05 V on both (among all Gammas if none is smooth), on the grid 1e2 ... 1e7 (half decades).")
    w("")
    w("Per variant at its best Gamma (mean |e| in m / max |u| in V / du_rms in V):")
    w("")
    w("| variant | Gamma | 0.2 pi, F on | 0.2 pi, F off | 0.4 pi, F on | 0.4 pi, F off |")
    w("|---|---|---|---|---|---|")

    def cell(r):
        return f"{_e(r['mean_abs_e'])} / {r['max_abs_u']:.2f} / {r['du_rms']:.4f}"
    for v in sorted(GAIN):
        g = best[v][0]
        w(f"| {v} | {g:g} | " + " | ".join(cell(sweep.at(v, g, wp, F)) for wp in (0.2, 0.4) for F in (200.0, 0.0)) + " |")
    for tag, lab in (("limit", f"fast-adaptation limit K={SPI_K:g}"), ("PID", "PID"), ("PI", "PI")):
        w(f"| {lab} | - | " + " | ".join(cell(sweep.reference(tag, wp, F)) for wp in (0.2, 0.4) for F in (200.0, 0.0))
          + " |")
    w("")
    w("![Gamma sweep](tracking-study-gamma.png)")
    w("")
    return L


def _paper_table_lines(tables: TableRuns) -> list[str]:
    L = []
    w = L.append
    for wp, tno in ((0.2, 1), (0.4, 2)):
        w(f"## Table {tno}: position error e for yr = 50 sin({wp:g} pi t) mm")
        w("")
        w("| control strategy | Avg(abs(e)) (m) | range of e (m) | std of e (m) | max abs(u) (V) | du_rms (V) |")
        w("|---|---|---|---|---|---|")
        for name, (m, (lo, hi), sd) in PAPER[wp].items():
            w(f"| paper, bench: {name} | {m:.4g} | ({lo:.3g}, {hi:.3g}) | {sd:.4g} | - | - |")
        for key, lab in tables.labels.items():
            r = tables.row(key, wp)
            w(f"| this simulation: {lab} | {_e(r['mean_abs_e'])} | ({r['min_e']:.3g}, {r['max_e']:.3g}) | "
              f"{_e(r['std_e'])} | {r['max_abs_u']:.2f} | {r['du_rms']:.4f} |")
        w("")
        w("Without the perturbation (this simulation): " + "; ".join(
            f"{lab.split(' (')[0]} {_e(tables.row(key, wp, 0.0)['mean_abs_e'])} m" for key, lab in tables.labels.items())
          + ".")
        w("")
    w("![traces](tracking-study-traces.png)")
    w("")
    return L


def _error_floor_lines(tables: TableRuns) -> list[str]:
    L = []
    w = L.append
    w("## Why the paper-literal law stays far from the paper, and what closes the gap")
    w("")
    w("1. **The sampled s loop.** s' has an input gain b of about 28 m/s^3/V and the controller output is its "
      "state (one sample of delay). A proportional action u_{k+1} = K s_k on s_{k+1} = s_k - b Ts u_k + ... gives "
      "z^2 - z + b K Ts = 0, stable only for K < 1/(b Ts), about 36 at 1 ms (the grid: every variant chatters "
      "from K = 40 on). The paper's K = 65 is beyond it, so "
      "variant 0 chatters at every Gamma (du_rms of volts in the sweep), and its gradient laws add the lightly "
      "damped prediction-error loop (natural frequency sqrt(Gamma |phi|^2), damping alpha) on top. Variants 1-3 "
      "use K_pc = 15: K_pc = 30 is best nominally (grid) but the mass -50 % case doubles b and makes it chatter "
      "at +-10 V; 15 keeps a factor 2.4 on b and still tracks far inside the target.")
    w("2. **The piecewise-constant adaptive law** (variant 1; Hovakimyan & Cao, *L1 Adaptive Control Theory*, "
      "2010, sec. 3.3, the sampled-data law): sigma_hat_k = -Phi(Ts)^-1 e^{-alpha Ts} s_tilde_k with "
      "Phi(Ts) = (1 - e^{-alpha Ts})/alpha, on the exactly discretised predictor. It cancels the prediction error "
      "in one sample, so the predictor has no ringing loop at all and the closed loop reaches the fast-adaptation "
      "limit (the PI on s) without chattering, whatever Ts. The fuzzy gradient laws run beside it; above Gamma "
      "of about 1e3-1e4 they reintroduce chattering (see the sweep), below they are harmless.")
    w("3. **A second-order filter** (variant 2): D(s) = (s + z_D)/s^2, z_D = 20 1/s, i.e. "
      "C(s) = Omega K (s + z_D)/(s^2 + Omega K s + Omega K z_D), strictly proper, stable, C(0) = 1, as L1 theory "
      "allows. In the fast-adaptation limit the loop becomes u = K_pc (s + alpha)(s + z_D)/s^2 s_hat: one more "
      "integrator at low frequency, the same high-frequency gain (so the same sampling limit on K).")
    w("4. **The remaining error floor is the zero-order hold of the force.** With variants 1-2 the error at "
      "0.2 pi barely moves with K or z_D (grid below). The cause: F_ext is held over each 1 ms step (docs/model.md "
      "section 4), so at every communication point a = dv/dt jumps by -(F_{k+1} - F_k)/M and the sampled a_k is "
      "systematically the value right after the jump, while the plant's mean acceleration over the step is about "
      "(F_{k+1} - F_k)/(2M) higher (0.028 m/s^2 at the steepest part of the perturbation). The controller drives "
      "the *sampled* s to zero, so the true e'' carries that bias and e = s/(p + lambda)^2 integrates it into the "
      "lobes after each edge of the perturbation. Refreshing F_ext every 0.1 ms inside the step (plant only; the "
      "controller still runs at 1 ms) removes most of it:")
    w("")
    w("| controller | w | F held over the 1 ms step | F with its derivative (fmi2SetRealInputDerivatives, "
      "the default) | F refreshed every 0.1 ms |")
    w("|---|---|---|---|---|")
    for lab in tables.floor_labels:
        for wp in (0.2, 0.4):
            w(f"| {lab} | {wp:g} pi | " + " | ".join(_e(tables.floor_row(lab, mode, wp)['mean_abs_e'])
                                                    for mode, _, _ in FLOOR_MODES) + " |")
    w("")
    w("5. **The sample-mean acceleration** (variant 3, a former default): the mean of a over the last step is known "
      "exactly, (v_k - v_{k-1})/h; its excess over the trapezoid (a_{k-1} + a_k)/2 of the samples is half the jump, "
      "beta_k. The law uses a_k + beta_k in s and d. This is a measurement correction ahead of an unchanged L1 law "
      "(predictor, adaptive laws, filter): it makes the sampled s represent the plant's s over the step.")
    w("")
    return L


def _remedy_lines(rem, tables: TableRuns) -> list[str]:
    L = []
    study_remedies.write_sections(L, rem, tables.floor)
    return L + [""]


def _read_grid(grid_dir: Path) -> list[dict]:
    """The rows of the grid's sweep.csv, numbers as floats (variant as int or None)."""
    with open(grid_dir / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for key in ("variant", "Gamma", "K", "K_pc", "w_over_pi", "F_amp", "mean_abs_e", "du_rms"):
            if r.get(key) not in (None, ""):
                r[key] = float(r[key])
        r["variant"] = int(r["variant"]) if r.get("variant") not in (None, "") else None
        r["finite"] = r.get("finite") == "True"
    return rows


def _grid_lines(grid_dir: Path | None, img: Path) -> list[str]:
    """The summary of the Gamma x K grid, if it was run; copies its plots beside the report."""
    if grid_dir is None or not (grid_dir / "sweep.csv").exists():
        return []
    grows = _read_grid(grid_dir)
    variants = sorted({r["variant"] for r in grows if r["variant"] is not None})
    L = []
    w = L.append
    w("## Gamma x K grid (`python -m l1_pneumatic_cosim study --grid-only`)")
    w("")
    w("Best Gamma per filter gain (criterion above), perturbation on, mean |e| (m) and du_rms (V):")
    w("")
    w("| variant | gain | best Gamma | smooth | 0.2 pi | 0.4 pi |")
    w("|---|---|---|---|---|---|")
    for v in variants:
        gname = GAIN[v][0]
        for k in sorted({r[gname] for r in grows if r["variant"] == v}):
            g, smooth = best_gamma(grows, v, k)
            if g is None:
                continue
            cells = []
            for wp in (0.2, 0.4):
                r = next(r for r in grows if r["variant"] == v and r[gname] == k and r["Gamma"] == g
                         and r["w_over_pi"] == wp and r["F_amp"] == 200.0)
                cells.append(f"{_e(r['mean_abs_e'])} / {r['du_rms']:.3f}")
            w(f"| {v} | {gname} = {k:g} | {g:g} | {'yes' if smooth else 'no'} | {cells[0]} | {cells[1]} |")
        png = grid_dir / f"sweep_variant{v}.png"
        if png.exists():
            shutil.copy(png, img / f"tracking-study-grid-variant{v}.png")
    w("")
    for v in variants:
        if (img / f"tracking-study-grid-variant{v}.png").exists():
            w(f"![grid variant {v}](tracking-study-grid-variant{v}.png)")
            w("")
    return L


def _robustness_lines(tables: TableRuns) -> list[str]:
    L = []
    w = L.append
    w("## Robustness: L1 variant 5 versus PID (exact states, perturbation on unless said otherwise)")
    w("")
    w("| case | L1 0.2 pi | PID 0.2 pi | L1 0.4 pi | PID 0.4 pi | L1 max abs(u) / du_rms (0.4 pi) |")
    w("|---|---|---|---|---|---|")
    for case, _, _, _ in ROBUSTNESS:
        l1_slow, l1_fast = (tables.off_nominal_row(case, "l1-v5", wp) for wp in (0.2, 0.4))
        pid_slow, pid_fast = (tables.off_nominal_row(case, "pid", wp) for wp in (0.2, 0.4))
        w(f"| {case} | {_e(l1_slow['mean_abs_e'])} | {_e(pid_slow['mean_abs_e'])} | {_e(l1_fast['mean_abs_e'])} | "
          f"{_e(pid_fast['mean_abs_e'])} | {l1_fast['max_abs_u']:.2f} / {l1_fast['du_rms']:.4f} |")
    w("")
    w("Mass and C_max are plant parameters changed with the controller left at its defaults. Sensor noise: white, "
      "sigma = 10 um on the measured y only (v and a exact).")
    w("")
    return L


def _scenario_lines(tables: TableRuns, labels: dict[str, str], sensing: str) -> list[str]:
    rows = tables.scenarios
    L = []
    w = L.append
    w("## Scenarios where adaptation should matter")
    w("")
    w("The plant's input gain (of s' with respect to u) scales with C_max / M: the grid spans about 0.35x to 2.8x "
      "the nominal gain of 28 m/s^3/V. Dry friction: F_c 100 N, F_s 150 N, v_s 0.01 m/s (v_t 1e-3 m/s). The two "
      "changes are made during the run at t = 7.5 s (`--at 7.5:plant.M=34`, `--at 7.5:plant.p_s=5e5`). Every run "
      "with the perturbation on, F_ext passed with its derivative; metrics over [5, 15] s. What the controllers "
      f"measure here (`study --sensing {sensing}`): {SENSINGS[sensing].label}. The controllers:")
    w("")
    for k in robustness.CONTROLLERS:
        w(f"- `{k}`: {labels[k]}")
    w("")
    L.extend(robustness.table(rows, labels, robustness.CONTROLLERS))
    ok = robustness.counts(rows, robustness.CONTROLLERS)
    w("On target (smooth and within the paper's numbers), of " + str(next(iter(ok.values()))[1]) + " runs each: "
      + ", ".join(f"`{k}` {n}" for k, (n, _) in ok.items()) + ".")
    w("")
    for key, twin in (("l1-v5", "l1-gamma0"), ("l1-v3", "l1-linear")):
        if key in ok and twin in ok:
            ratios = {c.name: robustness.ratio(rows, twin, key, c.name) for c in robustness.cases()}
            w(f"`{key}` against its fixed twin `{twin}` (mean |e| of the twin / of `{key}`, geometric mean over the "
              "trajectories): " + "; ".join(f"{name} {r:.2f}" for name, r in ratios.items()) + ".")
            w("")
    return L


def _target_lines(tables: TableRuns, labels: dict[str, str], gain: dict) -> list[str]:
    """The gain-adaptive controller's targets met or missed, then the ablation of its parts."""
    rows = tables.scenarios
    L = []
    w = L.append
    w("## The targets of the gain-adaptive controller")
    w("")
    w(f"Variant 5 (the exact-state default of the previous release), {labels['l1-v5']}, against its fixed twin `l1-gamma0` (the same FMU with Omega_rate = 0: Omega_hat "
      "stays at the nominal gain Omega_n, so the twin is the best fixed law of that structure on the nominal "
      "plant):")
    w("")
    w("| target | met | evidence |")
    w("|---|---|---|")
    verdicts = robustness.targets(rows, "l1-v5", "l1-gamma0")
    for target, ok_, evidence in verdicts:
        w(f"| {target} | {'yes' if ok_ else '**no**'} | {evidence} |")
    w("")
    counts_all = robustness.counts(rows, robustness.CONTROLLERS)
    best_key = max(counts_all, key=lambda k: counts_all[k][0])
    if all(v for _, v, _ in verdicts):
        w("All targets are met by the exact-state gain-adaptive controller.")
    else:
        w(f"Not every target is met (above); the exact-state controller with the most runs on target is "
          f"`{best_key}` ({counts_all[best_key][0]} of {counts_all[best_key][1]}); no variant meets the missed "
          "target" + ("" if not any(counts_all[k][0] == counts_all[k][1] for k in counts_all) else
                      " (but one controller is on target everywhere: see the counts above)") + ".")
    w("")
    w("### Ablation of the gain-adaptive controller's parts")
    w("")
    L.extend(gain_ablation.report(gain))
    return L


def run_study(fmu_dir: Path, doc: Path, grid_dir: Path | None, workers: int = 2, readme: Path | None = None,
              sensing: str = "exact", log: Callable[[str], None] = lambda message: None) -> str:
    """Runs the study and writes it to doc; log(message) hears of each of its parts as it starts
    (about 17 minutes in all on 2 workers)."""
    t0 = time.perf_counter()

    def part(k: int, what: str) -> None:
        log(f"study: part {k} of 6 ({time.perf_counter() - t0:.0f} s so far): {what}")
    img = doc.parent
    img.mkdir(parents=True, exist_ok=True)

    sweep = run_gamma_sweep(fmu_dir, workers, part)                                    # part 1
    _gamma_plot(sweep.variants, sweep.references, img / "tracking-study-gamma.png")
    tables = run_tables(fmu_dir, sweep.best, workers, sensing, part)                   # part 2
    n_traces = _trace_figure(fmu_dir, sweep.paper_gamma, img / "tracking-study-traces.png")
    # part 3: the ablation of the gain-adaptive default (cosim/study/gain_ablation.py)
    part(3, "the ablation of the gain-adaptive controller")
    gain = gain_ablation.run_study(fmu_dir, workers)
    # part 4: remedies, ablation, beta (cosim/study/remedies.py); re-runs the Gamma x K grid into grid_dir
    part(4, "the remedies and the Gamma x K grid")
    rem = study_remedies.run(fmu_dir, grid_dir, workers)

    n_runs = (sweep.n_runs + tables.n_runs + n_traces + rem.n_runs + len(gain["table"])
              + sum(map(len, gain["reference"].values())))
    lines = _header_lines(n_runs, time.perf_counter() - t0, workers)       # the time of parts 1-4
    # part 5: the default since bench sensing became it (cosim/study/bench_adaptive.py), quoted first
    part(5, "the bench-adaptive default (variant 6) on the robustness runs, dry friction included")
    adaptive_section, adaptive = bench_adaptive.section(img)
    labels = rob_labels(fmu_dir)
    lines += _summary_lines(adaptive, sweep, tables, rem, labels)
    lines += _variant_lines(sweep) + _paper_table_lines(tables) + _error_floor_lines(tables)
    lines += _remedy_lines(rem, tables) + _grid_lines(grid_dir, img) + _robustness_lines(tables)
    lines += _scenario_lines(tables, labels, sensing) + _target_lines(tables, labels, gain)
    # part 6: what a bench measures: every controller under the three sensings (cosim/study/bench_sensing.py)
    part(6, "what a bench measures: every controller under the three sensings")
    bench_section, bench_rows = bench_sensing.section()
    lines += ["", bench_section, "", adaptive_section]
    text = "\n".join(lines) + "\n"
    doc.write_text(text)
    if readme is not None:
        replace_block(readme, bench_sensing.README_BEGIN, bench_sensing.README_END, bench_rows)
    return text


def rob_labels(fmu_dir) -> dict[str, str]:
    return {k: _controller_label(k, fmu_dir) for k in robustness.CONTROLLERS}


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(x) for x in text.split(",") if x.strip())


def cmd_study(args) -> int:
    paths = fmu_store.ensure_fmus(fmu_store.MODELS, args.fmu_dir, build=not args.no_build,
                                  log=lambda m: print(m, file=sys.stderr))
    fmu_dir = paths[fmu_store.PLANT].parent
    grid = Path(args.grid_dir) if args.grid_dir else None
    if args.grid_only:
        if grid is None:
            raise SweepError("--grid-only needs a --grid-dir folder")
        variants = tuple(int(v) for v in args.variants.split(","))
        rows = run_tracking_grid(grid, fmu_dir, variants, _floats(args.gammas) if args.gammas else GAMMAS,
                                 _floats(args.ks) if args.ks else KS, workers=args.workers,
                                 progress=not args.no_progress, log=print)
        print(f"{len(rows)} runs -> {grid / 'sweep.csv'}")
        return 0
    doc = (DOCS_DIR if args.docs else Path(args.out)) / STUDY_NAME
    if args.readme is not None:           # before the hour of runs: a bad --readme or --out loses nothing
        check_block(args.readme, bench_sensing.README_BEGIN, bench_sensing.README_END)
    with StagedFolder(doc.parent) as stage:   # the report and its figures move into place together at the end
        run_study(fmu_dir, stage / STUDY_NAME, grid, workers=args.workers, readme=args.readme, sensing=args.sensing,
                  log=lambda m: print(m, file=sys.stderr, flush=True))
    print(f"wrote {doc}" + (f" and the bench-sensing rows of {args.readme}" if args.readme else ""))
    return 0


#: the study's report, and the tracked folder `--docs` writes it to
STUDY_NAME, DOCS_DIR = "tracking-study.md", Path("docs")


def add_parser(subparsers, parents) -> None:
    p = subparsers.add_parser("study", help="run the tracking study: tracking-study.md and its figures (--docs: into docs/)",
                              parents=parents)
    where = p.add_mutually_exclusive_group()
    where.add_argument("--out", default="out/study", metavar="DIR", help="output folder for tracking-study.md and its figures "
                                                           "(default: %(default)s)")
    where.add_argument("--docs", action="store_true",
                       help="write them to docs/ instead (the tracked docs/tracking-study.md)")
    p.add_argument("--grid-dir", default="out/tracking-grid", metavar="DIR",
                   help="folder for the Gamma x K grid the study re-runs and summarises ('' = none; "
                        "default: %(default)s)")
    p.add_argument("--workers", type=positive_int, default=2, help="worker processes (default: %(default)s)")
    p.add_argument("--readme", default=None, help="also write the bench-sensing rows into this README's block")
    p.add_argument("--sensing", choices=tuple(SENSINGS), default="exact",
                   help="what the controllers of the robustness scenarios measure (default: %(default)s; the section "
                        "'What a bench measures' always covers all three)")
    g = p.add_argument_group("the Gamma x K grid alone")
    g.add_argument("--grid-only", action="store_true", help="only run the grid into --grid-dir (CSV, plots, best Gammas)")
    g.add_argument("--variants", default="0,1,2,3,4", help="comma-separated L1 variants (default: %(default)s)")
    g.add_argument("--gammas", default="", help="comma-separated Gammas (default: 11 from 1e2 to 1e7)")
    g.add_argument("--ks", default="", help="comma-separated filter gains (default: 5,10,20,30,40,50,65)")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_study)
