"""`python -m l1_pneumatic_cosim sweep`: many closed loops over grids and random samples of FMU parameters,
one row of metrics per run (sweep.csv, sweep.parquet with pyarrow, summary.png).

The runs are l1_pneumatic_cosim.sweep.runs's (RunSpec, simulate, run_grid), the axes and their parsing
l1_pneumatic_cosim.sweep.grid's, the table and plot l1_pneumatic_cosim.sweep.report's; this module is the command.
"""
from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from l1_pneumatic_cosim.argtypes import positive_float, positive_int, seed
from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.fmu import store as fmu_store
from l1_pneumatic_cosim.loop import CONTROLLERS, Scenario, controller_spec
from l1_pneumatic_cosim.loop.metrics import HEALTH_COLUMNS
from l1_pneumatic_cosim.loop.request import check_set_parameters
from l1_pneumatic_cosim.loop.metrics import KEYS as METRIC_KEYS
from l1_pneumatic_cosim.loop.overrides import parse_assignments, parse_events
from l1_pneumatic_cosim.loop.request import check_run_size
from l1_pneumatic_cosim.master.cosimulation import announce_kernel
from l1_pneumatic_cosim.recording import project_version
from l1_pneumatic_cosim.sweep.grid import (PERTURBATION_CHOICES, TRAJECTORY_CHOICES, check_parameters, expand, parse_grid,
                              parse_random, parse_value, sweep_specs)
from l1_pneumatic_cosim.sweep.parallel import DASK_TIMEOUT, local_cluster_size
from l1_pneumatic_cosim.sweep.report import plot_summary, table_fields, write_table
from l1_pneumatic_cosim.sweep.runs import SweepError, check_spec, description, format_value, run_grid
from l1_pneumatic_cosim.sweep.store import Journal, match_finished, prepare_out, read_finished, remove_if_empty


def _check_axes(grid, random, fixed) -> None:
    """Refuses, before anything runs, a parameter swept twice (two --grid / --random of one
    name), swept and also --set, or a --grid listing one value twice."""
    names = [a.name for a in grid] + [a.name for a in random]
    for n in names:
        if names.count(n) > 1:
            raise SweepError(f"parameter {n} is swept twice (give one --grid or --random per parameter)")
        if n in fixed:
            raise SweepError(f"parameter {n} is both --set and swept")
    for a in grid:
        seen = set()
        for v in a.values:
            key = float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v
            if key in seen:
                raise SweepError(f"--grid {a.name} lists {format_value(v)} twice")
            seen.add(key)


def _units(controller: str, names, paths) -> dict[str, str]:
    """parameter ("role.name") -> its unit in the FMU's model description (declared type)."""
    models = {"plant": fmu_store.PLANT, "controller": controller_spec(controller).model}
    out = {}
    for ref in names:
        role, name = ref.split(".", 1)
        md = description(role, str(paths[models[role]])).md
        var = next((v for v in md.modelVariables if v.name == name), None)
        unit = var is not None and (var.unit or (var.declaredType is not None and var.declaredType.unit))
        if unit:
            out[ref] = unit
    return out


def sweep_label(cspec, defaults: dict, fixed: dict, swept, events=()) -> str:
    """What the sweep's runs are: the controller preset's label (the FMU defaults, then the
    preset's parameters; a swept parameter reads "swept"), then the --set values and the --at
    events (ControllerSpec.describe)."""
    return cspec.describe(defaults, fixed, events, swept=swept)


def _fmus_of(paths: dict) -> dict:
    role = {fmu_store.PLANT: "plant"}          # the descriptions cache is by role and file: read once
    return {model: {"path": str(p), "guid": description(role.get(model, "controller"), str(p)).md.guid}
            for model, p in paths.items()}


def run_sweep(args, out: Path) -> int:
    """--grid / --random over FMU parameters of one controller."""
    controller = args.controller or "l1"
    cspec = controller_spec(controller)
    grid = [parse_grid(g) for g in args.grid or []]
    random = [parse_random(r) for r in args.random or []]
    fixed = {k: parse_value(v) for k, v in parse_assignments(args.set).items()}
    events = parse_events(args.at)
    _check_axes(grid, random, fixed)
    if args.dask is not None:
        local_cluster_size(str(args.dask))          # a bad local:N is refused here
    created = prepare_out(out)          # before any work: a bad --out loses nothing
    try:
        return _sweep_into(args, out, controller, cspec, grid, random, fixed, events)
    finally:
        if created:
            remove_if_empty(out)       # a sweep refused before its first run leaves no folder


@dataclass(frozen=True)
class SweepPlan:
    """The sweep's runs, checked against the FMUs before anything runs or is written."""
    paths: dict                   # model -> FMU path
    specs: list                   # one RunSpec a run
    meta: list[dict]              # what each run's row says about it beyond its spec
    names: list[str]              # the swept parameters, grid axes first
    log_axes: list[str]           # those spaced or drawn logarithmically
    fields: list[str]             # the table's columns
    n_points: int
    trajectories: tuple[str, ...]
    perturbations: tuple[bool, ...]
    base: Scenario

    def described(self) -> list[dict]:
        return [{**s.row(), **m} for s, m in zip(self.specs, self.meta)]


def _plan(args, controller, cspec, grid, random, fixed, events) -> SweepPlan:
    """Every run of the sweep, refused here (before any output) as `cosim run` would refuse it:
    a value the FMU does not take, a parameter the run's L1 variant ignores, a bad --at event,
    a run too large for the memory."""
    paths = fmu_store.ensure_fmus([fmu_store.PLANT, cspec.model], args.fmu_dir, build=not args.no_build,
                                  log=lambda m: print(m, file=sys.stderr), fmi_version=args.fmi)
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
    base = Scenario(stop=args.stop, step=args.step, input_derivatives=not args.no_input_derivatives, events=events,
                    sensing=args.sensing)
    interfaces = {"fmi_version": args.fmi, "plant_interface": args.plant_interface, "me_tolerance": args.me_tolerance}
    specs, meta = sweep_specs(controller, points, trajectories=trajectories, perturbations=perturbations,
                              fixed=fixed, base=base, fmu_dir=fmu_store.default_fmu_dir(args.fmu_dir),
                              interfaces=interfaces)
    ctrl = description("controller", str(paths[cspec.model]))
    for s in specs:   # refused as in `cosim run`: a parameter the run's L1 variant ignores
        check_set_parameters(cspec, ctrl, s.scenario, [(f"controller.{k}", v) for k, v in s.params])
    check_spec(specs[0])             # the --at events against the FMUs, before any output (all share them)
    check_run_size(cspec, base, ("plant.y_true",))     # a run too large for the memory, refused with its size
    names = [a.name for a in grid] + [a.name for a in random]
    log_axes = [a.name for a in grid if a.log] + [a.name for a in random if a.log]
    fields = table_fields(meta, names + [k for k in fixed if k not in names])
    return SweepPlan(paths, specs, meta, names, log_axes, fields, len(points), trajectories, perturbations, base)


def _finished(args, out: Path, plan: SweepPlan, journal: Journal) -> dict[int, dict]:
    """run index -> its row, for the runs an interrupted sweep (or a finished sweep.csv) in out
    already holds (--resume); an interrupted sweep there without --resume is an error."""
    if journal.path.exists() and not args.resume:
        raise SweepError(f"{out} holds an interrupted sweep ({journal.path.name}): add --resume to continue it, "
                         f"or choose another --out")
    if not args.resume:
        return {}
    source = journal.path if journal.path.exists() else out / "sweep.csv"
    if not source.exists():
        print(f"sweep: nothing to resume in {out}: running every run", file=sys.stderr)
        return {}
    described = plan.described()
    finished = match_finished([d["run_id"] for d in described], read_finished(source), source)
    return {i: {**described[i], **{k: r[k] for k in RESULT_KEYS if k in r}} for i, r in finished.items()}


def _count(n: int, one: str, many: str) -> str:
    return f"{n} {one if n == 1 else many}"


def _announce(plan: SweepPlan, controller: str, args, n_done: int, n_todo: int) -> None:
    print(f"sweep: {_count(len(plan.specs), 'run', 'runs')} ({_count(plan.n_points, 'parameter point', 'parameter points')} x "
          f"{_count(len(plan.trajectories), 'trajectory', 'trajectories')} x "
          f"{_count(len(plan.perturbations), 'perturbation case', 'perturbation cases')}) of {controller}, "
          f"{args.stop:g} s each"
          + (f"; {n_done} already done, {n_todo} to run" if args.resume else ""), file=sys.stderr)


def _run_into_journal(args, plan: SweepPlan, todo: list[int], done: dict, journal: Journal) -> dict[int, dict]:
    """Runs the runs of `todo`, each row appended to the (started) journal as it arrives; returns
    every row (the done ones included) by run index."""
    meta = plan.meta
    rows: dict[int, dict] = dict(done)
    hold = _test_hold()

    def arrived(k: int, row: dict) -> None:
        i = todo[k]
        rows[i] = {**row, **meta[i]}
        journal.append(rows[i])
        hold(len(rows) - len(done))

    announce_kernel(model_exchange=args.plant_interface == "me")   # here, once: the worker processes do not warn
    try:
        run_grid([plan.specs[i] for i in todo], workers=args.workers, dask=args.dask, progress=not args.no_progress,
                 on_result=arrived, dask_timeout=args.dask_timeout,
                 chunksize=1 if args.dask is None else None)
    finally:
        journal.close()
    return rows


def _write_outputs(args, out: Path, plan: SweepPlan, table: list[dict], controller, cspec, fixed, events) -> list:
    """sweep.csv (sweep.parquet, sweep.json) and summary.png; returns the table's files."""
    names = plan.names
    label = sweep_label(cspec, description("controller", str(plan.paths[cspec.model])).defaults(), fixed, names,
                        events)
    settings = {"label": label, **_settings(args, controller, fixed, plan.paths)}
    files = write_table(table, plan.fields, out, metadata=settings)
    plot_summary(table, names, out / "summary.png", title=f"{label}; swept: " + (" x ".join(names) or "nothing (fixed parameters)"),
                 log_axes=plan.log_axes, units=_units(controller, names, plan.paths), subtitle=_subtitle(args, fixed),
                 window=plan.base.metric_window())
    return files


def _report(table: list[dict], names: list[str], n_done: int, n_ran: int, wall: float, files, out: Path) -> None:
    """The sweep's outcome in two lines: how many runs, failed and unhealthy, where; the best run."""
    failed = sum(1 for r in table if r.get("error"))
    unhealthy = sum(1 for r in table if r.get("healthy") is False and not r.get("error"))
    print(f"{len(table)} runs" + (f" ({n_ran} run now)" if n_done else "") + f" in {wall:.1f} s"
          + (f" ({n_ran / wall:.1f} runs/s)" if n_ran and wall > 0 else "")
          + (f", {failed} failed" if failed else "") + (f", {unhealthy} unhealthy" if unhealthy else "")
          + f" -> {', '.join(map(str, files))}, {out / 'summary.png'}")
    finite = [r for r in table if r.get("finite")]
    if finite:
        best = min(finite, key=lambda r: r["mean_abs_e"])
        desc = ", ".join(f"{n} = {format_value(best[n])}" for n in names)
        print(f"smallest mean |e|: {best['mean_abs_e']:.3e} m (run {best['run']}, {best['trajectory']}, "
              f"F {'on' if best['perturbation'] else 'off'}{', ' + desc if desc else ''}"
              f"{'' if best.get('healthy', True) else ', unhealthy: ' + str(best.get('health_issue'))})")


def _sweep_into(args, out, controller, cspec, grid, random, fixed, events) -> int:
    """The sweep into out: plan and check, resume what is finished, run the rest through the
    journal, write the table and the plot; Ctrl-C keeps what finished (exit code 130)."""
    plan = _plan(args, controller, cspec, grid, random, fixed, events)
    journal = Journal(out, plan.fields)
    done = _finished(args, out, plan, journal)
    todo = [i for i in range(len(plan.specs)) if i not in done]
    _announce(plan, controller, args, len(done), len(todo))
    journal.start([done[i] for i in sorted(done)])
    t0 = time.perf_counter()
    try:
        rows = _run_into_journal(args, plan, todo, done, journal)
        wall = time.perf_counter() - t0
        table = [rows[i] for i in range(len(plan.specs))]
        files = _write_outputs(args, out, plan, table, controller, cspec, fixed, events)
        journal.remove()
    except KeyboardInterrupt:
        if not journal.rows:
            journal.remove()
            print("cosim sweep: interrupted before any run finished", file=sys.stderr)
        else:
            print(f"cosim sweep: interrupted: {journal.rows} of {len(plan.specs)} runs kept in {journal.path} "
                  f"(add --resume to continue)", file=sys.stderr)
        return 130
    except BaseException as e:
        if not journal.rows:
            journal.remove()           # nothing to keep: the folder is as it was
        elif isinstance(e, (CosimError, OSError)):
            e.args = (f"{e} ({journal.rows} of {len(plan.specs)} runs kept in {journal.path}; --resume continues)",)
        raise
    _report(table, plan.names, len(done), len(todo), wall, files, out)
    return 0


#: A test hook, not for use outside tests: $COSIM_SWEEP_TEST_HOLD = "N:PATH" makes the sweep,
#: once N runs of this invocation have arrived (and are in the journal), create the file PATH
#: and wait there for an interrupt (Ctrl-C: SIGINT raises KeyboardInterrupt in the wait). A test
#: waits for PATH, then signals: the interrupt reaches the sweep while it is under way, however
#: fast or slow the machine (tests/test_sweep_resume.py). No interrupt within TEST_HOLD_LIMIT s
#: ends the sweep with a SweepError instead of hanging.
TEST_HOLD_ENV = "COSIM_SWEEP_TEST_HOLD"
TEST_HOLD_LIMIT = 300.0


def _test_hold() -> Callable[[int], None]:
    """hold(n), called with the number of runs arrived so far (see TEST_HOLD_ENV)."""
    value = os.environ.get(TEST_HOLD_ENV)
    if not value:
        return lambda n: None
    count, _, path = value.partition(":")
    if not count.isdigit() or int(count) < 1 or not path:
        raise SweepError(f"${TEST_HOLD_ENV} = {value!r}: expected N:PATH (N >= 1)")

    def hold(n: int) -> None:
        if n != int(count):
            return
        Path(path).touch()
        deadline = time.monotonic() + TEST_HOLD_LIMIT
        while time.monotonic() < deadline:
            time.sleep(0.05)            # a signal's handler runs here
        raise SweepError(f"${TEST_HOLD_ENV}: no interrupt within {TEST_HOLD_LIMIT:g} s of run {n}")
    return hold


#: the columns a finished run's row takes from the journal (the others describe the run and
#: are rebuilt from the arguments)
RESULT_KEYS = (*METRIC_KEYS, *HEALTH_COLUMNS, "finite", "wall_s", "error")


def _settings(args, controller: str, fixed: dict, paths: dict) -> dict:
    """What every run of the sweep shares, for sweep.parquet's metadata."""
    return {"command": "cosim " + shlex.join(args.argv),
            "controller": controller, "set": dict(fixed), "at": list(args.at or []), "fmi_version": args.fmi,
            "plant_interface": args.plant_interface, "me_tolerance": args.me_tolerance, "stop": args.stop,
            "step": args.step, "input_derivatives": not args.no_input_derivatives, "seed": args.seed,
            "samples": args.samples, "sensing": args.sensing, "fmus": _fmus_of(paths), "version": project_version()}


def _subtitle(args, fixed: dict) -> str:
    parts = [f"cosim {project_version()}: {args.stop:g} s runs, step {args.step:g} s", f"FMI {args.fmi}.0",
             f"plant {'Model Exchange' if args.plant_interface == 'me' else 'co-simulation'}"]
    if fixed:
        parts.append("set " + ", ".join(f"{k} = {format_value(v)}" for k, v in fixed.items()))
    if args.at:
        parts.append("at " + ", ".join(args.at))
    if args.no_input_derivatives:
        parts.append("F_ext held")
    return "; ".join(parts)


def cmd_sweep(args) -> int:
    if not (args.grid or args.random or args.set):
        raise SweepError("nothing to sweep: give --grid, --random or --set (see `cosim sweep --help`)")
    return run_sweep(args, Path(args.out))


HELP = """\
Sweeps over any parameter that `cosim run --set` accepts (role.name, role = plant or
controller), for one --controller:
  --grid NAME=V1,V2,...       these values (one value fixes the parameter)
  --grid NAME=LO:HI:N         N values evenly spaced from LO to HI
  --grid NAME=LO:HI:N:log     N values geometrically spaced (LO, HI > 0)
  --random NAME=LO:HI[:log]   uniform (log-uniform) draws, --samples N of them, --seed S;
                              Integer parameters draw whole numbers in [LO, HI]
  --set NAME=VALUE            a fixed parameter (as for `cosim run`)
  The runs: the product of the grids (the last one varies fastest) x the N samples (the same
  draws at every grid point) x --trajectory x --perturbation. One row per run in DIR/sweep.csv
  (and DIR/sweep.parquet when pyarrow is installed; DIR/sweep.json: what every run shares): run,
  sample, controller, trajectory,
  perturbation, F_amp, every parameter (as role.name), the metrics of docs/model.md section 4 over
  [5, 15] s (clipped to the run as in `cosim run`) with e = y_ref - plant.y_true,
  the health of the run as `cosim run` measures it (l1_pneumatic_cosim.loop.metrics.health): healthy,
  health_issue (diverged, saturated, chattering), saturation_fraction, du_alternation, diverged;
  wall_s (the stepping loop), error (a run an FMU stopped has NaN metrics and its message); what the run was: parameters (all set on the FMUs), stop, step, events (--at),
  input_derivatives, fmi_version, plant_interface, run_id.
  DIR/summary.png: mean |e| and du_rms against each swept parameter (unhealthy runs: crosses).
  An unknown parameter, a value of the wrong type or outside the FMU's range, a parameter swept
  twice or an --out that cannot be written is an error before anything runs.
  Each finished run is appended to DIR/sweep.partial.csv at once: after Ctrl-C (or a failure),
  the same command with --resume runs only the runs not finished (matched by their parameters).
    python -m l1_pneumatic_cosim sweep --controller l1 --grid controller.k_vel=600:1200:3 \\
        --grid plant.M=8.5,17,25.5 --out out/sweep-kvel-mass
    python -m l1_pneumatic_cosim sweep --controller pid --random plant.C_max=7e-9:1.3e-8 \\
        --random plant.M=8.5:25.5 --samples 100 --seed 1 --perturbation both

Execution: a local process pool of --workers processes (default: the cores; 1 = in this
process), or a Dask cluster with --dask tcp://SCHEDULER:8786 (workers need this package
installed, not the FMU files: those are uploaded to every worker; --dask local[:N] starts a
LocalCluster here). Each worker loads the FMUs once and resets them with fmi2Reset between
runs. A lost Dask worker's runs are recomputed on the others; a cluster with no worker left for
--dask-timeout seconds ends the sweep (the finished runs are kept for --resume). (`cosim bench --scaling N,...` measures the runs/s of this at 1 and 2 workers; the
tracking study's Gamma x K grid is `cosim study --grid-only`.)
"""


def add_parser(subparsers, parents) -> None:
    p = subparsers.add_parser("sweep", help="parameter sweeps / Monte Carlo runs (CSV, Parquet, plots), "
                                            "local pool or Dask", description=HELP, parents=parents,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_argument_group("the runs")
    g.add_argument("--controller", choices=list(CONTROLLERS), default="l1", help="the controller (default: l1)")
    g.add_argument("--grid", action="append", metavar="FMU.VAR=SPEC", help="a grid axis (repeatable), see above")
    g.add_argument("--random", action="append", metavar="FMU.VAR=LO:HI[:log]", help="a random axis (repeatable)")
    g.add_argument("--samples", type=int, default=None, help="number of random points")
    g.add_argument("--seed", type=seed, default=0, help="seed of the random points (default: %(default)s)")
    g.add_argument("--trajectory", choices=TRAJECTORY_CHOICES, default=None, help="default: both")
    g.add_argument("--perturbation", choices=PERTURBATION_CHOICES, default=None, help="F_ext (default: on)")
    g.add_argument("--no-perturbation", action="store_true", help="same as --perturbation off")
    g.add_argument("--stop", type=positive_float, default=15.0, help="stop time of every run in s (default: %(default)s)")
    g.add_argument("--step", type=positive_float, default=1e-3, help="communication step in s (default: %(default)s)")
    g = p.add_argument_group("execution and output")
    g.add_argument("--workers", type=positive_int, default=None, help="local worker processes (default: the cores)")
    g.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run on a dask.distributed scheduler (tcp://host:8786), or local[:N]")
    g.add_argument("--dask-timeout", type=positive_float, default=DASK_TIMEOUT, metavar="S",
                   help="give up when the Dask cluster has had no worker for S seconds (default: %(default)g)")
    g.add_argument("--resume", action="store_true",
                   help="continue an interrupted sweep in --out: the runs already finished there are kept")
    g.add_argument("--out", default="out/sweep", help="output folder (default: %(default)s)")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)
