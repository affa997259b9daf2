"""The paper's experiments: both trajectories x {L1 fuzzy, PID, PI}, Tables 1-2, Figs. 3-10.

The paper's measured values (Boubakir et al. 2016, Tables 1 and 2, real bench) are below; the
text extraction lost the minus signs, so the lower end of each "Range of e" is read as
negative (e.g. "(1.9, 2.2) x 10^-3" -> (-1.9e-3, 2.2e-3)).
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Mapping

from . import fmus as fmu_files
from .plots import paper_figures, plot_comparison
from .recording import write_json
from .scenarios import CONTROLLERS, Scenario, RunResult, run_closed_loop

#: the paper's Tables 1-2 in SI units (m): mean |e|, min e, max e, std e
PAPER_TABLES = {
    "0.2pi": {
        "l1": {"mean_abs_e": 4.1867e-4, "min_e": -1.9e-3, "max_e": 2.2e-3, "std_e": 5.3772e-4},
        "pid": {"mean_abs_e": 34e-4, "min_e": -8.5e-3, "max_e": 8.0e-3, "std_e": 40e-4},
        "pi": {"mean_abs_e": 34e-4, "min_e": -8.4e-3, "max_e": 7.4e-3, "std_e": 39e-4},
    },
    "0.4pi": {
        "l1": {"mean_abs_e": 7.2239e-4, "min_e": -2.4e-3, "max_e": 3.0e-3, "std_e": 0.90480e-3},
        "pid": {"mean_abs_e": 57e-4, "min_e": -11.5e-3, "max_e": 12.2e-3, "std_e": 6.5e-3},
        "pi": {"mean_abs_e": 59e-4, "min_e": -11.8e-3, "max_e": 13.9e-3, "std_e": 6.8e-3},
    },
}
TABLE_NUMBER = {"0.2pi": 1, "0.4pi": 2}
OMEGA_TEXT = {"0.2pi": "0.2π", "0.4pi": "0.4π"}
ORDER = ("l1", "pid", "pi")
FIGURES_TRAJECTORY = "0.4pi"   # the paper's Figs. 3-10 show the L1 controller on 50 sin(0.4πt) mm


def _e(x: float) -> str:
    return f"{x:.3e}"


def _range(m: Mapping[str, float]) -> str:
    return f"({m['min_e']:.2e}, {m['max_e']:.2e})"


def _width(m: Mapping[str, float]) -> float:
    return m["max_e"] - m["min_e"]


def render_table(trajectory: str, sim: Mapping[str, Mapping[str, float]], window) -> str:
    """One of the paper's tables: rows the controllers, columns the error statistics, this
    simulation's values beside the paper's; then the L1/PID and L1/PI ratios (of the range: of
    its width), and a table of control effort and pressures."""
    paper = PAPER_TABLES[trajectory]
    n = TABLE_NUMBER[trajectory]
    lines = [f"## Table {n}. Comparisons of position error e when y_r(t) = 50 sin({OMEGA_TEXT[trajectory]} t) mm",
             "",
             f"Errors in m over t in [{window[0]:g} s, {window[1]:g} s]; *sim* = this co-simulation, "
             "*paper* = the paper's measurements on the bench.",
             "",
             "| Control strategy | Avg(abs(e)) sim | Avg(abs(e)) paper | Range of e sim | Range of e paper "
             "| Standard deviation of e sim | Standard deviation of e paper |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for key in ORDER:
        if key not in sim:
            continue
        s, p = sim[key], paper[key]
        lines.append(f"| {CONTROLLERS[key].label} | {_e(s['mean_abs_e'])} | {_e(p['mean_abs_e'])} | "
                     f"{_range(s)} | {_range(p)} | {_e(s['std_e'])} | {_e(p['std_e'])} |")
    for base in ("pid", "pi"):   # the range as its width max e - min e
        if "l1" in sim and base in sim:
            s, b, p, pb = sim["l1"], sim[base], paper["l1"], paper[base]
            lines.append(f"| ratio L1 / {base.upper()} | {s['mean_abs_e'] / b['mean_abs_e']:.3f} | "
                         f"{p['mean_abs_e'] / pb['mean_abs_e']:.3f} | {_width(s) / _width(b):.3f} | "
                         f"{_width(p) / _width(pb):.3f} | {s['std_e'] / b['std_e']:.3f} | "
                         f"{p['std_e'] / pb['std_e']:.3f} |")
    lines += ["", "Control effort and pressures (simulation only):", "",
              "| Control strategy | max abs(u) (V) | du_rms (V) | p_min (bar) | p_max (bar) |",
              "|---|---:|---:|---:|---:|"]
    for key in ORDER:
        if key in sim:
            s = sim[key]
            lines.append(f"| {CONTROLLERS[key].label} | {s['max_abs_u']:.3f} | {s['du_rms']:.4f} | "
                         f"{s['p_min'] * 1e-5:.3f} | {s['p_max'] * 1e-5:.3f} |")
    return "\n".join(lines) + "\n"


def render_tables(results: Mapping[str, Mapping[str, RunResult]]) -> str:
    """tables.md: results[trajectory][controller]."""
    parts = ["# Tables 1 and 2 of Boubakir et al. (2016): simulation beside the paper's measurements", "",
             "Perturbation F_ext = 200 tanh(5 sin(2π 0.15 t)) N (the paper's force data are not published: "
             "a stand-in, MODEL.md section 4); communication step 1 ms. The paper's ranges lost their minus "
             "signs in the text extraction: the lower ends are read as negative.", ""]
    for traj in TABLE_NUMBER:
        if traj not in results:
            continue
        runs = results[traj]
        window = next(iter(runs.values())).window
        parts.append(render_table(traj, {k: r.metrics for k, r in runs.items()}, window))
    return "\n".join(parts)


def run_paper(out_dir: str | Path, stop: float | None = None, fmu_dir=None, build: bool = True,
              progress: bool = True, log=None) -> dict:
    """Runs the six experiments, writes tables.md, metrics.json and the figures to out_dir.
    Returns {"results": results[trajectory][controller], "files": [...]}."""
    out_dir = Path(out_dir)
    base = Scenario() if stop is None else replace(Scenario(), stop=float(stop))
    jobs = [(traj, key) for traj in TABLE_NUMBER for key in ORDER]
    paths = fmu_files.ensure_fmus([fmu_files.PLANT] + [CONTROLLERS[k].model for k in ORDER], fmu_dir,
                                  build=build, log=log)   # before the progress bar starts
    n_steps = round((base.stop - base.start) / base.step)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n_steps * len(jobs), unit="step", unit_scale=True, desc="paper", leave=True)
    results: dict[str, dict[str, RunResult]] = {}
    try:
        for traj, key in jobs:
            done = [0]

            def tick(k, n, done=done):
                if bar is not None:
                    bar.update(k - done[0])
                    done[0] = k
            if bar is not None:
                bar.set_description(f"{key} {traj}")
            results.setdefault(traj, {})[key] = run_closed_loop(
                key, replace(base, trajectory=traj), fmu_paths=paths, progress=tick)
    finally:
        if bar is not None:
            bar.close()

    out_dir.mkdir(parents=True, exist_ok=True)
    files = [out_dir / "tables.md"]
    files[0].write_text(render_tables(results))
    files.append(write_json({traj: {key: r.summary() for key, r in runs.items()}
                             for traj, runs in results.items()}, out_dir / "metrics.json"))
    l1 = results[FIGURES_TRAJECTORY]["l1"].data
    files += paper_figures(l1, out_dir, title=f"L1 fuzzy, y_r = 50 sin({OMEGA_TEXT[FIGURES_TRAJECTORY]} t) mm")
    for traj, runs in results.items():
        files.append(plot_comparison({CONTROLLERS[k].label: r.data for k, r in runs.items()},
                                     out_dir / f"compare_{traj}.png",
                                     title=f"y_r = 50 sin({OMEGA_TEXT[traj]} t) mm: error and control"))
    return {"results": results, "files": files}

