"""`cosim run`: one closed loop, written as result.csv, metrics.json and run-<trajectory>.png,
with its metrics printed as a table; `--replay metrics.json` repeats a recorded run."""
from __future__ import annotations

import sys
from pathlib import Path

from l1_pneumatic_cosim.argtypes import positive_float
from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.loop.controllers import CONTROLLERS
from l1_pneumatic_cosim.loop.scenario import TRAJECTORIES
from l1_pneumatic_cosim.recording import StagedFolder

DEFAULT_CONTROLLER, DEFAULT_TRAJECTORY, DEFAULT_STOP, DEFAULT_STEP = "l1", "0.2pi", 15.0, 1e-3


def print_metrics(result) -> None:
    m, info, sc = result.metrics, result.info, result.scenario
    rows = [("mean |e|", f"{m['mean_abs_e']:.4e}", "m"), ("min e", f"{m['min_e']:.4e}", "m"),
            ("max e", f"{m['max_e']:.4e}", "m"), ("std e", f"{m['std_e']:.4e}", "m"),
            ("max |u|", f"{m['max_abs_u']:.4f}", "V"), ("du_rms", f"{m['du_rms']:.4f}", "V"),
            ("p_min", f"{m['p_min'] * 1e-5:.4f}", "bar"), ("p_max", f"{m['p_max'] * 1e-5:.4f}", "bar"),
            ("u saturated", f"{100 * result.health['saturation_fraction']:.2f}", "% of samples"),
            ("du reversals", f"{100 * result.health['du_alternation']:.1f}", "% of steps"),
            ("wall time", f"{info.wall_time_s:.3f}", "s"), ("set-up time", f"{info.setup_time_s:.3f}", "s"),
            ("steps", f"{info.steps}", ""),
            ("steps/s", f"{info.steps_per_s:.0f}", "")]
    settings = result.request.settings(changes=False)      # the label names --set and --at
    print(f"{result.label}, y_r = 50 sin({sc.trajectory} t) mm, perturbation "
          f"{'on' if sc.perturbation else 'off'}" + (f", {', '.join(settings)}" if settings else "") +
          f", metrics over t in [{result.window[0]:g}, {result.window[1]:g}] s")
    width = max(len(r[0]) for r in rows)
    for name, value, unit in rows:
        print(f"  {name:<{width}}  {value:>12} {unit}")


def warn_if_unhealthy(result, log=None) -> bool:
    """One line on stderr when the run went badly (l1_pneumatic_cosim.loop.metrics.health); True if it did."""
    from l1_pneumatic_cosim.loop.metrics import health_note
    note = health_note(result.health)
    if note:
        (log or (lambda m: print(m, file=sys.stderr)))(
            f"warning: unhealthy run ({result.spec.key}, {result.scenario.trajectory}): {note}")
    return bool(note)


def note_interfaces(args) -> None:
    """One line on stderr where the interface changes how F_ext reaches the plant."""
    if args.fmi == 3 and args.plant_interface == "cs" and not args.no_input_derivatives:
        print("note: FMI 3.0 co-simulation has no input derivatives: F_ext is held over each step "
              "(compare with FMI 2.0 --no-input-derivatives)", file=sys.stderr)


def figure_title(result) -> str:
    return f"{result.label}, y_r = 50 sin({result.scenario.trajectory} t) mm, " \
           f"perturbation {'on' if result.scenario.perturbation else 'off'}"


def _replayed(args):
    """The recorded request of --replay FILE; the options that would change it are refused."""
    from l1_pneumatic_cosim.loop.request import request_from_dict
    from l1_pneumatic_cosim.recording import read_json
    given = [name for name, value in (("--controller", args.controller), ("--trajectory", args.trajectory),
                                      ("--stop", args.stop), ("--step", args.step), ("--set", args.set),
                                      ("--at", args.at)) if value]
    given += [name for name, on in (("--no-perturbation", args.no_perturbation),
                                    ("--no-input-derivatives", args.no_input_derivatives),
                                    ("--fmi", args.fmi != 2), ("--plant-interface", args.plant_interface != "cs"),
                                    ("--me-tolerance", args.me_tolerance != 1e-10),
                                    ("--sensing", args.sensing != "bench")) if on]
    if given:
        raise CosimError(f"--replay repeats the recorded run as it was: it cannot be combined with {', '.join(given)}")
    try:
        recorded = read_json(args.replay)
    except OSError as e:
        raise CosimError(f"cannot read {args.replay}: {e.strerror or e}") from None
    except ValueError as e:
        raise CosimError(f"{args.replay} is not JSON: {e}") from None
    if not isinstance(recorded, dict) or not isinstance(recorded.get("request"), dict):
        raise CosimError(f"{args.replay} records no run request (it is not the metrics.json of `cosim run`)")
    return request_from_dict(recorded["request"], fmu_dir=args.fmu_dir, build=not args.no_build,
                             log=lambda m: print(m, file=sys.stderr))


def _request(args):
    from l1_pneumatic_cosim.loop.overrides import parse_assignments, parse_events
    from l1_pneumatic_cosim.loop.request import resolve_request
    from l1_pneumatic_cosim.loop.scenario import Scenario
    scenario = Scenario(trajectory=args.trajectory or DEFAULT_TRAJECTORY, perturbation=not args.no_perturbation,
                        stop=args.stop or DEFAULT_STOP, step=args.step or DEFAULT_STEP,
                        input_derivatives=not args.no_input_derivatives, events=parse_events(args.at),
                        sensing=args.sensing)
    return resolve_request(args.controller or DEFAULT_CONTROLLER, scenario, overrides=parse_assignments(args.set),
                           fmu_dir=args.fmu_dir, build=not args.no_build, log=lambda m: print(m, file=sys.stderr),
                           fmi_version=args.fmi, plant_interface=args.plant_interface,
                           me_tolerance=args.me_tolerance)


def cmd_run(args) -> int:
    from l1_pneumatic_cosim.loop.closed_loop import run_request
    from l1_pneumatic_cosim.recording import write_csv, write_json
    from l1_pneumatic_cosim.report.plots import plot_run
    request = _replayed(args) if args.replay else _request(args)
    out = Path(args.out or f"out/{request.controller}-{request.scenario.trajectory}")
    if not args.replay:
        note_interfaces(args)
    figure = f"run-{request.scenario.trajectory}.png"
    with StagedFolder(out) as tmp:           # checked before the run; filled only if it succeeds
        result = run_request(request)
        write_csv(result.data, tmp / "result.csv")
        write_json(result.summary(), tmp / "metrics.json")
        plot_run(result.data, tmp / figure, title=figure_title(result), subtitle=request.subtitle())
    print_metrics(result)
    warn_if_unhealthy(result)
    print(f"wrote {out / 'result.csv'}, {out / 'metrics.json'}, {out / figure}")
    return 0


def add_parser(subparsers, parents) -> None:
    p = subparsers.add_parser("run", help="run one closed loop (plant + controller FMUs)", parents=parents)
    p.add_argument("--controller", choices=list(CONTROLLERS), default=None, metavar="KEY",
                   help=f"the controller preset: {', '.join(CONTROLLERS)} (default: {DEFAULT_CONTROLLER}; "
                        "docs/usage.md, 'Controller presets and sensing')")
    p.add_argument("--trajectory", choices=list(TRAJECTORIES), default=None,
                   help=f"the reference y_r = 50 sin(w t) mm, w in rad/s (default: {DEFAULT_TRAJECTORY})")
    p.add_argument("--no-perturbation", action="store_true", help="F_ext = 0 (default: the perturbation force)")
    p.add_argument("--stop", type=positive_float, default=None, help=f"stop time in s (default: {DEFAULT_STOP:g})")
    p.add_argument("--step", type=positive_float, default=None,
                   help=f"communication step in s (default: {DEFAULT_STEP:g})")
    p.add_argument("--out", default=None, help="output folder (default: out/CONTROLLER-TRAJECTORY)")
    p.add_argument("--replay", default=None, metavar="METRICS_JSON",
                   help="repeat the run recorded in this metrics.json bit for bit (with --out, --fmu-dir, --no-build)")
    p.set_defaults(func=cmd_run)
