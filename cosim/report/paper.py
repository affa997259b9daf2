"""The paper's experiments: both trajectories x {L1 fuzzy, PID, PI}, Tables 1-2, Figs. 3-10.

The paper's measured values (Boubakir et al. 2016, Tables 1 and 2, real bench) are below; the
text extraction lost the minus signs, so the lower end of each "Range of e" is read as
negative (e.g. "(1.9, 2.2) x 10^-3" -> (-1.9e-3, 2.2e-3)).
"""
from __future__ import annotations

from dataclasses import replace
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Mapping

from l1_pneumatic_cosim.argtypes import positive_float
from l1_pneumatic_cosim.fmu import store as fmu_files
from l1_pneumatic_cosim.fmu.interface import source_interface
from l1_pneumatic_cosim.loop.controllers import CONTROLLERS, L1_MODEL
from l1_pneumatic_cosim.loop.paper_values import PAPER_TABLES
from l1_pneumatic_cosim.loop.scenario import Scenario, trajectory_text
from l1_pneumatic_cosim.loop.sensing import ESTIMATED, SENSINGS
from l1_pneumatic_cosim.recording import StagedFolder, check_block, replace_block, write_json
from l1_pneumatic_cosim.report.run import note_interfaces

if TYPE_CHECKING:                      # the annotations only
    from l1_pneumatic_cosim.loop import RunResult

TABLE_NUMBER = {"0.2pi": 1, "0.4pi": 2}
#: the rows: the L1 FMU's default (variant 6), the best fixed law from the same signals, the
#: paper's baselines, all under the run's sensing (bench by default); then the exact-state laws on
#: exact v and a (EXACT_STATE): the former default (variant 5), its fixed twin, variant 3, the fixed
#: linear law it reduces to, the paper-literal law at its best Gamma and at variant 3's
ORDER = ("l1", "l1-bench", "pid", "pi", "l1-v5", "l1-gamma0", "l1-v3", "l1-linear", "l1-paper", "l1-paper-fmu-gamma")
#: the README's headline rows (every row is in out/paper/tables.md): the default, the best fixed law
#: from the same signals, the former exact-state default and the paper's PID baseline
README_ROWS = ("l1", "l1-bench", "l1-v5", "pid")
#: the presets designed for exact v and a: their rows always run on exact sensing, and say so
EXACT_STATE = ("l1-v5", "l1-gamma0", "l1-v3", "l1-linear", "l1-paper", "l1-paper-fmu-gamma")
#: the paper's row each of ours is compared with
PAPER_ROW = {key: "l1" if CONTROLLERS[key].model == L1_MODEL else key for key in ORDER}
#: the runs drawn in compare_<trajectory>.png
COMPARED = ("l1", "l1-bench", "l1-paper", "pid")
FIGURES_TRAJECTORY = "0.4pi"   # the paper's Figs. 3-10 show the L1 controller on 50 sin(0.4πt) mm


def _e(x: float) -> str:
    return f"{x:.3e}"


def _range(m: Mapping[str, float]) -> str:
    return f"({m['min_e']:.2e}, {m['max_e']:.2e})"


def _width(m: Mapping[str, float]) -> float:
    return m["max_e"] - m["min_e"]


UNHEALTHY_MARK = " (unhealthy)"


def render_table(trajectory: str, sim: Mapping[str, Mapping[str, float]], window,
                 labels: Mapping[str, str], health: Mapping[str, Mapping] | None = None) -> str:
    """One of the paper's tables: rows the controllers, columns the error statistics, this
    simulation's values beside the paper's; then the L1/PID and L1/PI ratios (of the range: of
    its width), and a table of control effort, saturation and pressures. A run that
    health (l1_pneumatic_cosim.loop.metrics.health) calls unhealthy has UNHEALTHY_MARK after its label and
    a note under the tables."""
    from l1_pneumatic_cosim.loop.metrics import health_note
    health = health or {}
    labels = {k: v + (UNHEALTHY_MARK if k in health and not health[k]["healthy"] else "") for k, v in labels.items()}
    paper = PAPER_TABLES[trajectory]
    n = TABLE_NUMBER[trajectory]
    lines = [f"## Table {n}. Comparisons of position error e when y_r(t) = 50 sin({trajectory_text(trajectory)} t) mm",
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
        s, p = sim[key], paper[PAPER_ROW[key]]
        lines.append(f"| {labels[key]} | {_e(s['mean_abs_e'])} | {_e(p['mean_abs_e'])} | "
                     f"{_range(s)} | {_range(p)} | {_e(s['std_e'])} | {_e(p['std_e'])} |")
    for base in ("pid", "pi"):   # the range as its width max e - min e
        if "l1" in sim and base in sim:
            s, b, p, pb = sim["l1"], sim[base], paper["l1"], paper[base]
            lines.append(f"| ratio L1 default / {base.upper()} (paper: its L1 / {base.upper()}) | "
                         f"{s['mean_abs_e'] / b['mean_abs_e']:.3f} | "
                         f"{p['mean_abs_e'] / pb['mean_abs_e']:.3f} | {_width(s) / _width(b):.3f} | "
                         f"{_width(p) / _width(pb):.3f} | {s['std_e'] / b['std_e']:.3f} | "
                         f"{p['std_e'] / pb['std_e']:.3f} |")
    lines += ["", "Control effort and pressures (simulation only):", "",
              "| Control strategy | max abs(u) (V) | du_rms (V) | u at its limit (% of samples) | p_min (bar) "
              "| p_max (bar) |",
              "|---|---:|---:|---:|---:|---:|"]
    for key in ORDER:
        if key in sim:
            s = sim[key]
            limit = f"{100 * health[key]['saturation_fraction']:.2f}" if key in health else "-"
            lines.append(f"| {labels[key]} | {s['max_abs_u']:.3f} | {s['du_rms']:.4f} | {limit} | "
                         f"{s['p_min'] * 1e-5:.3f} | {s['p_max'] * 1e-5:.3f} |")
    notes = [f"- {labels[k].removesuffix(UNHEALTHY_MARK)}: {health_note(health[k])}" for k in ORDER
             if k in sim and k in health and not health[k]["healthy"]]
    if notes:
        lines += ["", "Unhealthy runs (l1_pneumatic_cosim.loop.metrics.health):", "", *notes]
    return "\n".join(lines) + "\n"


def render_tables(results: Mapping[str, Mapping[str, "RunResult"]]) -> str:
    """tables.md: results[trajectory][controller]; the header says how the runs were made."""
    first = next(iter(next(iter(results.values())).values()))
    changed = first.request.settings() if first.request else []
    what = f"simulation with {', '.join(changed)}" if changed else "simulation"
    parts = [f"# Tables 1 and 2 of Boubakir et al. (2016): {what} beside the paper's measurements", "",
             *(first.request.header([f for runs in results.values() for r in runs.values() for f in r.request.fmus])
               if first.request else []), "",
             "Perturbation F_ext = 200 tanh(5 sin(2π 0.15 t)) N (the paper's force data are not published: "
             "a stand-in, docs/model.md section 4); communication step 1 ms. The paper's ranges lost their minus "
             "signs in the text extraction: the lower ends are read as negative.", ""]
    for traj in TABLE_NUMBER:
        if traj not in results:
            continue
        runs = results[traj]
        window = next(iter(runs.values())).window
        parts.append(render_table(traj, {k: r.metrics for k, r in runs.items()}, window,
                                  {k: r.label for k, r in runs.items()},
                                  {k: r.health for k, r in runs.items() if r.health is not None}))
    return "\n".join(parts)


README_BEGIN = "<!-- results: generated by `python -m l1_pneumatic_cosim paper --readme README.md`; do not edit -->"
README_END = "<!-- end of results -->"


def measures(key: str, sensing: str) -> str:
    """What controller preset `key` measures under `sensing`, as the README's rows say it: from the
    inputs of its model (the PID's has no pressure inputs and no a) and the sensing's sensors."""
    inputs = {v.name for v in source_interface(CONTROLLERS[key].model).variables if v.causality == "input"}
    if sensing == "exact":
        states = [name for name in ESTIMATED if name in inputs]
        return f"exact {', '.join(states)} (plant state{'s' if len(states) > 1 else ''})"
    sensors = SENSINGS[sensing].plant
    noise = f" + {sensors['noise_std'] * 1e6:g} µm rms" if sensors.get("noise_std") else ""
    position = f"y ({sensors['y_resolution'] * 1e6:g} µm{noise})"
    return f"{sensing.replace('-', ' ')}: " + ", ".join([position, *(p for p in ("p_P", "p_N") if p in inputs)])


def render_summary(results: Mapping[str, Mapping[str, "RunResult"]]) -> str:
    """The README's results table: one row a controller, mean |e| of each trajectory beside the
    paper's, and the control effort; the header names the metrics' window (the README's bench rows
    give du_rms over the whole run). out/paper/tables.md has the rest (max |u|, ranges, pressures)."""
    lo, hi = next(r.window for runs in results.values() for r in runs.values())
    trajectories = [t for t in TABLE_NUMBER if t in results]
    lines = ["| controller | it measures | "
             + " | ".join(f"mean abs(e) {trajectory_text(t)}: sim / paper (m)" for t in trajectories)
             + f" | du_rms [{lo:g}, {hi:g}] s {' / '.join(trajectory_text(t) for t in trajectories)} (V) |",
             "|---|---|" + "---:|" * (len(trajectories) + 1)]
    for key in README_ROWS:
        runs = [results[t][key] for t in trajectories if key in results[t]]
        if len(runs) != len(trajectories):
            continue
        errors = [f"{_e(r.metrics['mean_abs_e'])} / {_e(PAPER_TABLES[t][PAPER_ROW[key]]['mean_abs_e'])}"
                  for t, r in zip(trajectories, runs)]
        efforts = " / ".join(f"{r.metrics['du_rms']:.4f}" for r in runs)
        lines.append(f"| {runs[0].label} | {measures(key, runs[0].request.scenario.sensing)} | "
                     + " | ".join(errors) + f" | {efforts} |")
    return "\n".join(lines) + "\n"


def update_readme(readme: str | Path, summary: str) -> Path:
    """Replaces the block between README_BEGIN and README_END with the summary."""
    return replace_block(readme, README_BEGIN, README_END, summary)


def run_paper(out_dir: str | Path, stop: float | None = None, fmu_dir=None, build: bool = True,
              progress: bool = True, log=None, readme: str | Path | None = None,
              base: Scenario = Scenario(), overrides: Mapping[str, object] | None = None,
              fmi_version: int = 2, plant_interface: str = "cs", me_tolerance: float = 1e-10) -> dict:
    """Runs every trajectory x controller preset (TABLE_NUMBER x ORDER), writes tables.md, metrics.json and
    the figures to out_dir: all at once at the end (a failed run leaves out_dir as it was).
    base: the scenario's settings besides the trajectory (input derivatives, events);
    overrides: parameters of every run ("role.name" -> value).
    Returns {"results": results[trajectory][controller], "files": [...]}."""
    from l1_pneumatic_cosim.loop.request import resolve_request
    from l1_pneumatic_cosim.report.plots import paper_figures, plot_comparison
    out_dir = Path(out_dir)
    base = base if stop is None else replace(base, stop=float(stop))
    if readme is not None:
        check_block(readme, README_BEGIN, README_END)
    jobs = [(traj, key) for traj in TABLE_NUMBER for key in ORDER]
    with StagedFolder(out_dir) as tmp:     # the folder checked before the first run
        paths = fmu_files.ensure_fmus([fmu_files.PLANT] + sorted({CONTROLLERS[k].model for k in ORDER}), fmu_dir,
                                      build=build, log=log, fmi_version=fmi_version)   # before the progress bar
        requests = {job: resolve_request(job[1], _row_scenario(base, *job), overrides=overrides,
                                         fmu_paths=paths, fmi_version=fmi_version, plant_interface=plant_interface,
                                         me_tolerance=me_tolerance) for job in jobs}
        results = _run_all(requests, progress)
        names = [tmp / "tables.md"]
        names[0].write_text(render_tables(results))
        names.append(write_json({traj: {key: r.summary() for key, r in runs.items()}
                                 for traj, runs in results.items()}, tmp / "metrics.json"))
        l1 = results[FIGURES_TRAJECTORY]["l1"]
        names += paper_figures(l1.data, tmp, suffix=f"_{FIGURES_TRAJECTORY}", subtitle=l1.request.subtitle(),
                               title=f"{l1.label}, y_r = 50 sin({trajectory_text(FIGURES_TRAJECTORY)} t) mm")
        for traj, runs in results.items():
            shown = {runs[k].label: runs[k].data for k in COMPARED if k in runs}
            names.append(plot_comparison(shown, tmp / f"compare_{traj}.png",
                                         subtitle=next(iter(runs.values())).request.subtitle(),
                                         title=f"Error and control of {len(shown)} controllers, "
                                               f"y_r = 50 sin({trajectory_text(traj)} t) mm"))
        files = [out_dir / p.relative_to(tmp) for p in names]
    if readme is not None:
        files.append(update_readme(readme, render_summary(results)))
    return {"results": results, "files": files}


def _row_scenario(base: Scenario, trajectory: str, key: str) -> Scenario:
    """A row's scenario: the base at the trajectory, on exact sensing for an exact-state preset."""
    return replace(base, trajectory=trajectory, **({"sensing": "exact"} if key in EXACT_STATE else {}))


def _run_all(requests: Mapping, progress: bool) -> dict:
    """results[trajectory][controller] of the requests {(trajectory, controller): request}."""
    from l1_pneumatic_cosim.loop.closed_loop import run_request
    bar = None
    if progress:
        from tqdm import tqdm
        n_steps = sum(round((r.scenario.stop - r.scenario.start) / r.scenario.step) for r in requests.values())
        bar = tqdm(total=n_steps, unit="step", unit_scale=True, desc="paper", leave=True,
                   disable=None)   # no bar where stderr is no terminal (a log file, CI)
    results: dict = {}
    try:
        for (traj, key), request in requests.items():
            done = [0]

            def tick(k, n, done=done):
                if bar is not None:
                    bar.update(k - done[0])
                    done[0] = k
            if bar is not None:
                bar.set_description(f"{key} {traj}")
            results.setdefault(traj, {})[key] = run_request(request, progress=tick)
    finally:
        if bar is not None:
            bar.close()
    return results


def unhealthy_runs(results: Mapping[str, Mapping[str, "RunResult"]]) -> list[str]:
    """ "key trajectory" of every run whose health is bad."""
    return [f"{key} {traj}" for traj, runs in results.items() for key, r in runs.items()
            if r.health is not None and not r.health["healthy"]]


def cmd_paper(args) -> int:
    from l1_pneumatic_cosim.loop.overrides import parse_assignments, parse_events
    out = Path(args.out)
    # the stop time with the events: they are checked against the run's own time grid
    base = Scenario(input_derivatives=not args.no_input_derivatives, events=parse_events(args.at),
                    sensing=args.sensing, **({"stop": args.stop} if args.stop else {}))
    note_interfaces(args)
    res = run_paper(out, stop=args.stop, fmu_dir=args.fmu_dir, build=not args.no_build,
                    progress=not args.no_progress, log=lambda m: print(m, file=sys.stderr), readme=args.readme,
                    base=base, overrides=parse_assignments(args.set), fmi_version=args.fmi,
                    plant_interface=args.plant_interface, me_tolerance=args.me_tolerance)
    print((out / "tables.md").read_text())
    bad = unhealthy_runs(res["results"])
    if bad:
        print(f"warning: {len(bad)} of {sum(map(len, res['results'].values()))} runs unhealthy (marked in "
              f"{out / 'tables.md'}): {', '.join(bad)}", file=sys.stderr)
    print(f"wrote {len(res['files'])} files to {out}")
    return 0


def add_parser(subparsers, parents) -> None:
    p = subparsers.add_parser("paper", help="the paper's experiments: Tables 1-2 and Figs. 3-10", parents=parents)
    p.add_argument("--out", default="out/paper", help="output folder (default: %(default)s)")
    p.add_argument("--stop", type=positive_float, default=None, help="shorter horizon in s, for tests (default: 15)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--readme", default=None, help="also write the results table into this README's results block")
    p.set_defaults(func=cmd_paper)
