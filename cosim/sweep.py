"""Many closed loops: parameter sweeps and Monte Carlo runs (`python -m cosim sweep`).

A run is a RunSpec (controller, trajectory, perturbation, controller and plant parameters, time
grid). `simulate(spec)` runs it and returns the metrics of MODEL.md section 4; `run_grid(specs)`
runs many, on a local process pool or a Dask cluster (cosim.parallel), one metrics row each.

Every FMU-to-FMU run goes through cosim.master (scenarios.closed_loop, the wiring of
`cosim run`): each worker process keeps the loaded FMU instances and resets them with
fmi2Reset between runs (bit-identical to fresh instances). Only the two special experiments
of the tracking study use the small loop of cosim.study_loops: the Python fast-adaptation-limit
yardstick (controller "spi") and F_ext refreshed inside the plant step (f_substeps > 1).
Measurement noise (`noise`) is the plant FMU's (noise_std, noise_seed = seed); the error e is
always taken on the true position (plant.y_true), so noise perturbs the controller only.

    metrics = simulate(RunSpec(controller="l1", w=0.2 * np.pi, params=(("variant", 0),)))
    rows = run_grid(specs, workers=2)                     # or dask="tcp://scheduler:8786"

The command has two modes: the Gamma x K grid of the tracking study (the default, --variants,
--gammas, --ks) and general sweeps (--controller, --grid, --random, --set); see its --help.

The runs themselves are cosim.sweep_runs's, the grids and their parsing cosim.sweep_grid's, the
tables and plots cosim.sweep_report's, the scaling measurement cosim.sweep_scaling's; this
module is the command, and every public name of those modules can be imported from it as well.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from . import fmus as fmu_files
from .sweep_grid import (PERTURBATION_CHOICES, ROLES, TRAJECTORY_CHOICES, GridAxis, RandomAxis, _value,
                         best_gamma, best_of, check_parameters, expand, grid_specs, parse_grid, parse_random,
                         reference_specs, sweep_specs)
from .sweep_report import (CSV_FIELDS, RESULT_FIELDS, plot_grid, plot_summary, read_csv_table, table_fields,
                           write_csv, write_table)
from .sweep_runs import (DEFAULT_FMU_DIR, FMU_CONTROLLERS, GAMMAS, KS, PI_GAINS, SPI_K, W_FAST, W_SLOW,
                         RunSpec, SweepError, _fmt, check_spec, run_grid, simulate)
from .sweep_scaling import measure_scaling, print_scaling, scaling_specs

#: the public names, those of cosim.sweep_runs, sweep_grid, sweep_report and sweep_scaling included
__all__ = ["DEFAULT_FMU_DIR", "FMU_CONTROLLERS", "GAMMAS", "KS", "PI_GAINS", "SPI_K", "W_FAST", "W_SLOW",
           "RunSpec", "SweepError", "check_spec", "run_grid", "simulate", "PERTURBATION_CHOICES", "ROLES",
           "TRAJECTORY_CHOICES", "GridAxis", "RandomAxis", "best_gamma", "best_of", "check_parameters",
           "expand", "grid_specs", "parse_grid", "parse_random", "reference_specs", "sweep_specs",
           "CSV_FIELDS", "RESULT_FIELDS", "plot_grid", "plot_summary", "read_csv_table", "table_fields",
           "write_csv", "write_table", "measure_scaling", "print_scaling", "scaling_specs", "HELP",
           "add_parser", "cmd_sweep"]


# --- the command -----------------------------------------------------------------------------------

def _floats(text: str):
    return tuple(float(x) for x in text.split(",") if x.strip())


def _fmu_dir(args, names) -> Path:
    paths = fmu_files.ensure_fmus(names, args.fmu_dir, build=not args.no_build,
                                  log=lambda m: print(m, file=sys.stderr))
    return next(iter(paths.values())).parent


def _tracking(args, out: Path) -> int:
    """The Gamma x K grid of the tracking study (the default mode)."""
    fmu_dir = _fmu_dir(args, [fmu_files.PLANT, fmu_files.L1, fmu_files.PID])
    gammas = _floats(args.gammas) if args.gammas else GAMMAS
    ks = _floats(args.ks) if args.ks else KS
    variants = [int(v) for v in args.variants.split(",")]
    specs = reference_specs(fmu_dir)
    for v in variants:
        specs += grid_specs(v, gammas, ks, fmu_dir)
    t0 = time.perf_counter()
    rows = run_grid(specs, workers=args.workers, dask=args.dask, progress=not args.no_progress)
    refs = [r for r in rows if r["controller"] != "l1"]
    for r in rows:
        r["trajectory"] = f"{r['w_over_pi']:g}pi"
    files = write_table(rows, CSV_FIELDS, out)
    print(f"{len(rows)} runs in {time.perf_counter() - t0:.1f} s -> {', '.join(map(str, files))}")
    for v in variants:
        plot_grid(rows, refs, v, out / f"sweep_variant{v}.png")
        gain = "K" if v == 0 else "K_pc"
        for k in ks:
            g, smooth = best_gamma(rows, v, k)
            if g is None:
                continue
            sel = [r for r in rows if r.get("variant") == v and r[gain] == k and r["Gamma"] == g and r["F_amp"] > 0]
            txt = "  ".join(f"{r['w_over_pi']:g}pi: {r['mean_abs_e']:.3e} m du_rms {r['du_rms']:.3f} V"
                            for r in sorted(sel, key=lambda r: r["w_over_pi"]))
            print(f"variant {v} {gain}={k:g}: best Gamma {g:.3g}{'' if smooth else ' (none smooth)'}  {txt}")
    for r in refs:
        if r["F_amp"] > 0:
            print(f"{r['controller']:>4} {r['w_over_pi']:g}pi: mean|e| {r['mean_abs_e']:.3e} m")
    l1 = [{**r, "filter gain (K or K_pc)": r["K" if r["variant"] == 0 else "K_pc"]} for r in rows
          if r["controller"] == "l1"]
    plot_summary(l1, ["Gamma", "filter gain (K or K_pc)"] + (["variant"] if len(variants) > 1 else []),
                 out / "summary.png", title="L1 Gamma x K grid", log_axes=["Gamma"])
    return 0


def _general(args, out: Path) -> int:
    """--grid / --random over FMU parameters of one controller."""
    from .cli import parse_assignments
    from .scenarios import controller_spec
    controller = args.controller or "l1"
    cspec = controller_spec(controller)
    grid = [parse_grid(g) for g in args.grid or []]
    random = [parse_random(r) for r in args.random or []]
    fixed = {k: _value(v) for k, v in parse_assignments(args.set).items()}
    paths = fmu_files.ensure_fmus([fmu_files.PLANT, cspec.model], args.fmu_dir, build=not args.no_build,
                                  log=lambda m: print(m, file=sys.stderr))
    to_check = {a.name: a.values for a in grid}
    to_check.update({a.name: (a.lo, a.hi) for a in random})
    for k, v in fixed.items():
        to_check.setdefault(k, ())
        to_check[k] = (*to_check[k], v)
    types = check_parameters(controller, to_check, paths)
    integer = [n for n, t in types.items() if t in ("Integer", "Enumeration")]
    points = expand(grid, random, args.samples or 0, args.seed, integer)
    trajectories = ("0.2pi", "0.4pi") if args.trajectory in (None, "both") else (args.trajectory,)
    pert = "off" if args.no_perturbation else (args.perturbation or "on")
    perturbations = {"on": (True,), "off": (False,), "both": (True, False)}[pert]
    specs, meta = sweep_specs(controller, points, trajectories=trajectories, perturbations=perturbations,
                              fixed=fixed, stop=args.stop, step=args.step, fmu_dir=paths[fmu_files.PLANT].parent)
    print(f"sweep: {len(specs)} runs ({len(points)} parameter points x {len(trajectories)} trajectories x "
          f"{len(perturbations)} perturbation cases) of {controller}, {args.stop:g} s each", file=sys.stderr)
    t0 = time.perf_counter()
    rows = run_grid(specs, workers=args.workers, dask=args.dask, progress=not args.no_progress)
    wall = time.perf_counter() - t0
    for r, m in zip(rows, meta):
        r.update(m)
    names = [a.name for a in grid] + [a.name for a in random]
    fields = table_fields(rows, names + [k for k in fixed if k not in names])
    files = write_table(rows, fields, out)
    title = f"{cspec.label}: " + (", ".join(names) if names else "fixed parameters")
    plot_summary(rows, names, out / "summary.png", title=title,
                 log_axes=[a.name for a in grid if a.log] + [a.name for a in random if a.log])
    failed = sum(1 for r in rows if r.get("error"))
    finite = [r for r in rows if r.get("finite")]
    print(f"{len(rows)} runs in {wall:.1f} s ({len(rows) / wall:.1f} runs/s)" + (f", {failed} failed" if failed else "")
          + f" -> {', '.join(map(str, files))}, {out / 'summary.png'}")
    if finite:
        best = min(finite, key=lambda r: r["mean_abs_e"])
        desc = ", ".join(f"{n} = {_fmt(best[n])}" for n in names)
        print(f"smallest mean |e|: {best['mean_abs_e']:.3e} m (run {best['run']}, {best['trajectory']}, "
              f"F {'on' if best['perturbation'] else 'off'}{', ' + desc if desc else ''})")
    return 0


def cmd_sweep(args) -> int:
    out = Path(args.out)
    general = bool(args.grid or args.random or args.set or args.controller or args.samples)
    tracking = bool(args.variants or args.gammas or args.ks)
    if args.scaling:
        counts = [int(x) for x in args.scaling.split(",")]
        if any(c < 1 for c in counts):
            raise SweepError(f"bad --scaling {args.scaling!r}: run counts must be >= 1")
        fmu_dir = _fmu_dir(args, [fmu_files.PLANT, fmu_files.L1])
        workers = sorted({1, 2, *( [args.workers] if args.workers else [])})
        reports = []
        for n in counts:
            report = measure_scaling(fmu_dir, n, workers=workers, stop=args.stop, dask=args.dask, repeats=args.repeats)
            print_scaling(report)
            reports.append(report)
        out.mkdir(parents=True, exist_ok=True)
        (out / "scaling.json").write_text(json.dumps(reports if len(reports) > 1 else reports[0], indent=2) + "\n")
        print(f"wrote {out / 'scaling.json'}")
        return 0
    if general and tracking:
        raise SweepError("--variants/--gammas/--ks (the tracking-study grid) cannot be combined with "
                         "--controller/--grid/--random/--set")
    if not general:
        for opt, value in (("--trajectory", args.trajectory), ("--perturbation", args.perturbation),
                           ("--no-perturbation", args.no_perturbation or None)):
            if value is not None:
                raise SweepError(f"{opt} applies to --grid/--random sweeps; the tracking-study grid runs both "
                                 "trajectories with and without the perturbation")
        if args.stop != 15.0 or args.step != 1e-3:
            raise SweepError("--stop/--step apply to --grid/--random sweeps; the tracking-study grid runs 15 s at 1 ms")
        args.variants = args.variants or "0"
        return _tracking(args, out)
    return _general(args, out)


HELP = """\
Two modes.

The tracking-study grid (default; no --grid/--random/--set/--controller):
  Gamma x K of the L1 controller for each --variants, both trajectories, with and without the
  perturbation, plus PID, PI and the fast-adaptation limit (reference lines):
  DIR/sweep.csv (+ sweep.parquet), DIR/sweep_variantV.png, DIR/summary.png, the best Gamma per K.
    python -m cosim sweep --variants 0,3 --gammas 1e2,1e3,1e4 --ks 15,30

General sweeps over any parameter that `cosim run --set` accepts (role.name, role = plant or
controller), for one --controller:
  --grid NAME=V1,V2,...       these values (one value fixes the parameter)
  --grid NAME=LO:HI:N         N values evenly spaced from LO to HI
  --grid NAME=LO:HI:N:log     N values geometrically spaced (LO, HI > 0)
  --random NAME=LO:HI[:log]   uniform (log-uniform) draws, --samples N of them, --seed S;
                              Integer parameters draw whole numbers in [LO, HI]
  --set NAME=VALUE            a fixed parameter (as for `cosim run`)
  The runs: the product of the grids (the last one varies fastest) x the N samples (the same
  draws at every grid point) x --trajectory x --perturbation. One row per run in DIR/sweep.csv
  (and DIR/sweep.parquet when pyarrow is installed): run, sample, controller, trajectory,
  perturbation, F_amp, every parameter (as role.name), the metrics of MODEL.md section 4 over
  [5, 15] s (clipped to the run as in `cosim run`) with e = y_ref - plant.y_true,
  wall_s (the stepping loop), error (a run an FMU stopped has NaN metrics and its message).
  DIR/summary.png: mean |e| and du_rms against each swept parameter. An unknown parameter or
  a value of the wrong type is an error before anything runs.
    python -m cosim sweep --controller l1 --grid controller.Gamma=1e2:1e7:11:log \\
        --grid plant.M=8.5,17,25.5 --out build/sweep-gamma-mass
    python -m cosim sweep --controller pid --random plant.C_max=7e-9:1.3e-8 \\
        --random plant.M=8.5:25.5 --samples 100 --seed 1 --perturbation both

Execution: a local process pool of --workers processes (default: the cores; 1 = in this
process), or a Dask cluster with --dask tcp://SCHEDULER:8786 (workers need this package
installed, not the FMU files: those are uploaded to every worker; --dask local[:N] starts a
LocalCluster here). Each worker loads the FMUs once and resets them with fmi2Reset between
runs. --scaling [N,...] measures runs/s for N runs of --stop s (default 16 of 15 s) at 1 and
2 workers (and on --dask) and writes DIR/scaling.json.
"""


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("sweep", help="parameter sweeps / Monte Carlo runs (CSV, Parquet, plots), "
                                            "local pool or Dask", description=HELP,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_argument_group("tracking-study grid")
    g.add_argument("--variants", default=None, help="comma-separated L1 controller variants (default: 0)")
    g.add_argument("--gammas", default="", help="comma-separated Gammas (default: 11 from 1e2 to 1e7)")
    g.add_argument("--ks", default="", help="comma-separated filter gains (default: 5,10,20,30,40,50,65)")
    g = p.add_argument_group("general sweeps")
    g.add_argument("--controller", choices=FMU_CONTROLLERS, default=None, help="the controller FMU (default: l1)")
    g.add_argument("--grid", action="append", metavar="FMU.VAR=SPEC", help="a grid axis (repeatable), see above")
    g.add_argument("--random", action="append", metavar="FMU.VAR=LO:HI[:log]", help="a random axis (repeatable)")
    g.add_argument("--samples", type=int, default=None, help="number of random points")
    g.add_argument("--seed", type=int, default=0, help="seed of the random points (default: %(default)s)")
    g.add_argument("--set", action="append", metavar="FMU.VAR=VALUE", help="a fixed parameter (repeatable)")
    g.add_argument("--trajectory", choices=TRAJECTORY_CHOICES, default=None, help="default: both")
    g.add_argument("--perturbation", choices=PERTURBATION_CHOICES, default=None, help="F_ext (default: on)")
    g.add_argument("--no-perturbation", action="store_true", help="same as --perturbation off")
    g.add_argument("--stop", type=float, default=15.0, help="stop time of every run in s (default: %(default)s)")
    g.add_argument("--step", type=float, default=1e-3, help="communication step in s (default: %(default)s)")
    g = p.add_argument_group("execution and output")
    g.add_argument("--workers", type=int, default=None, help="local worker processes (default: the cores)")
    g.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run on a dask.distributed scheduler (tcp://host:8786), or local[:N]")
    g.add_argument("--scaling", nargs="?", const="16", default=None, metavar="N[,N...]",
                   help="measure runs/s at 1 and 2 workers for N runs (default 16) instead of sweeping")
    g.add_argument("--repeats", type=int, default=1, help="--scaling: best of this many (default: %(default)s)")
    g.add_argument("--fmu-dir", default=None,
                   help="FMU folder (default: $COSIM_FMU_DIR, else ~/.cache/l1-pneumatic-cosim/fmus)")
    g.add_argument("--no-build", action="store_true", help="use the FMUs in the folder as they are, never build")
    g.add_argument("--out", default="build/sweep", help="output folder (default: %(default)s)")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)
