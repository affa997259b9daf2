"""The command line: python -m cosim <command> (also installed as `cosim`).

  build   compile the FMUs from fmu_src/
  run     one closed-loop experiment: result.csv, metrics.json, run.png
  paper   the paper's experiments: tables.md (Tables 1-2), Figs. 3-10, metrics.json

run and paper build the FMUs on first use (when missing or older than their sources) into the
FMU folder: --fmu-dir, else $COSIM_FMU_DIR, else $XDG_CACHE_HOME/l1-pneumatic-cosim/fmus.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from . import build as fmu_build
from . import crosscheck, omsimulator, ssp  # SSP / OMSimulator / cross-check commands
from . import validate as fmu_validate  # conformance / portability checks of built FMUs
from . import study, sweep  # tracking study: Gamma x K sweep, docs/tracking-study.md
from . import bench  # benchmark: master vs C loop, fmpy, OMSimulator


class CliError(Exception):
    """An error to report to the user as one line."""


def cmd_build(args) -> int:
    for fmu in fmu_build.build_all(Path(args.out), sanitize=args.sanitize):
        print(f"built {fmu.path}  (GUID {fmu.guid})")
        if fmu.compiler_output.strip():
            print(fmu.compiler_output, file=sys.stderr)
    return 0


ROLES = ("plant", "controller")


def parse_assignments(items: list[str] | None) -> dict[str, str]:
    """["controller.Gamma=1e4", ...] -> {"controller.Gamma": "1e4"}; the FMU converts the text."""
    out: dict[str, str] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        role, dot, name = key.strip().partition(".")
        if not sep or not dot or not role or not name or not value.strip():
            raise CliError(f"bad --set {item!r}: expected fmu.variable=value, e.g. controller.Gamma=1e4")
        if role not in ROLES:
            raise CliError(f"bad --set {item!r}: unknown FMU {role!r}; choose from {', '.join(ROLES)}")
        out[f"{role}.{name.strip()}"] = value.strip()
    return out


def _print_metrics(result) -> None:
    m, info, sc = result.metrics, result.info, result.scenario
    rows = [("mean |e|", f"{m['mean_abs_e']:.4e}", "m"), ("min e", f"{m['min_e']:.4e}", "m"),
            ("max e", f"{m['max_e']:.4e}", "m"), ("std e", f"{m['std_e']:.4e}", "m"),
            ("max |u|", f"{m['max_abs_u']:.4f}", "V"), ("du_rms", f"{m['du_rms']:.4f}", "V"),
            ("p_min", f"{m['p_min'] * 1e-5:.4f}", "bar"), ("p_max", f"{m['p_max'] * 1e-5:.4f}", "bar"),
            ("wall time", f"{info.wall_time_s:.3f}", "s"), ("steps", f"{info.steps}", ""),
            ("steps/s", f"{info.steps_per_s:.0f}", "")]
    print(f"{result.spec.label}, y_r = 50 sin({sc.trajectory} t) mm, perturbation "
          f"{'on' if sc.perturbation else 'off'}, metrics over t in [{result.window[0]:g}, {result.window[1]:g}] s")
    width = max(len(r[0]) for r in rows)
    for name, value, unit in rows:
        print(f"  {name:<{width}}  {value:>12} {unit}")


def cmd_run(args) -> int:
    from .plots import plot_run
    from .recording import write_csv, write_json
    from .scenarios import Scenario, run_closed_loop

    overrides = parse_assignments(args.set)
    scenario = Scenario(trajectory=args.trajectory, perturbation=not args.no_perturbation,
                        stop=args.stop, step=args.step)
    result = run_closed_loop(args.controller, scenario, overrides=overrides, fmu_dir=args.fmu_dir,
                             build=not args.no_build, log=lambda m: print(m, file=sys.stderr))
    out = Path(args.out or f"out/{args.controller}-{args.trajectory}")
    write_csv(result.data, out / "result.csv")
    write_json(result.summary(), out / "metrics.json")
    plot_run(result.data, out / "run.png",
             title=f"{result.spec.label}, y_r = 50 sin({args.trajectory} t) mm, "
                   f"perturbation {'off' if args.no_perturbation else 'on'}")
    _print_metrics(result)
    print(f"wrote {out / 'result.csv'}, {out / 'metrics.json'}, {out / 'run.png'}")
    return 0


def cmd_paper(args) -> int:
    from .paper import run_paper

    out = Path(args.out)
    res = run_paper(out, stop=args.stop, fmu_dir=args.fmu_dir, build=not args.no_build,
                    progress=not args.no_progress, log=lambda m: print(m, file=sys.stderr), readme=args.readme)
    print((out / "tables.md").read_text())
    print(f"wrote {len(res['files'])} files to {out}")
    return 0


def _positive(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not x > 0 or x == float("inf"):
        raise argparse.ArgumentTypeError(f"must be positive and finite: {text!r}")
    return x


def _add_fmu_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fmu-dir", default=None,
                   help="FMU folder (default: $COSIM_FMU_DIR, else ~/.cache/l1-pneumatic-cosim/fmus)")
    p.add_argument("--no-build", action="store_true", help="use the FMUs in the folder as they are, never build")


def make_parser() -> argparse.ArgumentParser:
    from .scenarios import CONTROLLERS, TRAJECTORIES

    parser = argparse.ArgumentParser(prog="cosim", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("build", help="compile the FMUs from fmu_src/")
    p.add_argument("--out", default=str(fmu_build.DEFAULT_OUT), help="output folder (default: %(default)s)")
    p.add_argument("--sanitize", action="store_true", help="build with AddressSanitizer + UBSan (for testing)")
    p.set_defaults(func=cmd_build)

    p = sub.add_parser("run", help="run one closed loop (plant + controller FMUs)")
    p.add_argument("--controller", choices=list(CONTROLLERS), default="l1")
    p.add_argument("--trajectory", choices=list(TRAJECTORIES), default="0.2pi")
    p.add_argument("--no-perturbation", action="store_true", help="F_ext = 0")
    p.add_argument("--stop", type=_positive, default=15.0, help="stop time in s (default: %(default)s)")
    p.add_argument("--step", type=_positive, default=1e-3, help="communication step in s (default: %(default)s)")
    p.add_argument("--set", action="append", metavar="FMU.VAR=VALUE",
                   help="set a parameter, e.g. controller.Gamma=1e4 or plant.C_max=1.2e-8 (repeatable)")
    p.add_argument("--out", default=None, help="output folder (default: out/CONTROLLER-TRAJECTORY)")
    _add_fmu_options(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("paper", help="the paper's experiments: Tables 1-2 and Figs. 3-10")
    p.add_argument("--out", default="out/paper", help="output folder (default: %(default)s)")
    p.add_argument("--stop", type=_positive, default=None, help="shorter horizon in s, for tests (default: 15)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--readme", default=None, help="also write the results table into this README's results block")
    _add_fmu_options(p)
    p.set_defaults(func=cmd_paper)
    for module in (ssp, crosscheck, omsimulator):
        module.add_parser(sub)
    fmu_validate.add_parser(sub)
    sweep.add_parser(sub)
    study.add_parser(sub)
    bench.add_parser(sub)
    return parser


def _one_line(e: BaseException) -> str:
    text = str(e).strip() or type(e).__name__
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if isinstance(e, fmu_build.BuildError) and len(lines) > 1:   # the compiler's first error
        first = next((ln for ln in lines[1:] if "error" in ln.lower()), lines[1])
        return f"building an FMU failed: {first}"
    return " ".join(lines)


def main(argv: list[str] | None = None) -> int:
    from .fmu_instance import CosimError

    parser = make_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except BrokenPipeError:   # e.g. `cosim run | head`: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except (CliError, CosimError, fmu_build.BuildError, OSError, ValueError) as e:
        if args.command == "build":
            print(f"cosim {args.command}: error: {e}", file=sys.stderr)
        else:
            print(f"cosim {args.command}: error: {_one_line(e)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"cosim {args.command}: interrupted", file=sys.stderr)
        return 130
