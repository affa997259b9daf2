"""The command line: python -m l1_pneumatic_cosim <command> (also installed as `cosim`).

Each command's parser and code live with its package; this module lists the commands and
imports only the one that runs, so that `cosim --help` loads no FMU, plotting or study code.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import threading

from l1_pneumatic_cosim.argtypes import (EXIT_ERROR, EXIT_INTERRUPTED, Parser, fmu_options, interface_options,
                                         parameter_options)
from l1_pneumatic_cosim.errors import CosimError

DESCRIPTION = """\
Co-simulation of an electropneumatic actuator and its L1 fuzzy adaptive (or PID) position
controller, all FMUs. Every command has --help.

The commands that run FMUs find them in the one FMU folder (--fmu-dir, else $COSIM_FMU_DIR,
else the FMUs packaged with a wheel install, else ~/.cache/l1-pneumatic-cosim/fmus) and build
them there on first use, unless --no-build (packaged FMUs are never rebuilt; `cosim fmus` shows
the folder, `cosim fmus --copy-to DIR` copies the FMU files for another tool).

Errors, bad arguments included, are one line on stderr ("cosim COMMAND: error: ...") and exit
code 1; an interrupted command exits with 130. Nothing half-written is left behind."""

#: command -> (the module whose add_parser defines it, the shared option groups it takes, one-line
#: help). The help is repeated here so that the top-level help imports no command
#: (tests/test_cli.py checks it against the module's own).
COMMANDS = {
    "build": (None, (), "compile the FMUs from fmu_src/ into the FMU folder"),
    "run": ("l1_pneumatic_cosim.report.run", ("fmus", "params", "interfaces"), "run one closed loop (plant + controller FMUs)"),
    "paper": ("l1_pneumatic_cosim.report.paper", ("fmus", "params", "interfaces"),
              "the paper's experiments: Tables 1-2 and Figs. 3-10"),
    "sweep": ("l1_pneumatic_cosim.sweep.command", ("fmus", "params", "interfaces"),
              "parameter sweeps / Monte Carlo runs (CSV, Parquet, plots), local pool or Dask"),
    "study": ("l1_pneumatic_cosim.study.tracking", ("fmus",), "run the tracking study: tracking-study.md and its figures (--docs: into docs/)"),
    "validate": ("l1_pneumatic_cosim.fmu.validate", ("fmus",), "check built FMUs for FMI 2.0 / 3.0 conformance and portability"),
    "ssp": ("l1_pneumatic_cosim.exchange.ssp", ("fmus",), "package the plant + L1 closed loop as an SSP 1.0 file (L1PneumaticLoop.ssp)"),
    "container": ("l1_pneumatic_cosim.exchange.container", ("fmus",),
                  "the closed loop (plant + controller) as one FMI 2.0 FMU, built with fmpy's container"),
    "crosscheck": ("l1_pneumatic_cosim.exchange.crosscheck", ("fmus",),
                   "FMI cross-check files (_in.csv, _ref.csv, _ref.opt) for the FMUs"),
    "diagram": ("l1_pneumatic_cosim.report.diagram", None, "draw the closed loop's block diagram (PNG, docs/closed-loop.png)"),
    "fmus": ("l1_pneumatic_cosim.fmu.export", ("fmus",), "list the FMUs the commands use; --copy-to DIR copies them for another tool"),
    "bench": ("l1_pneumatic_cosim.tools.bench", ("fmus",), "benchmark the master against a C loop, fmpy and OMSimulator"),
    "omsimulator-build": ("l1_pneumatic_cosim.tools.omsimulator", None,
                          "build OMSimulator from its source tarball (--vendor DIR) into the cache (a test and benchmark tool)"),
}


class _Version(argparse.Action):
    """--version, reading the package metadata only when asked."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest, nargs=0, default=default, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from l1_pneumatic_cosim.recording import project_version
        print(f"cosim {project_version()}")
        parser.exit(0)


def cmd_build(args) -> int:
    from l1_pneumatic_cosim.fmu import build as fmu_build
    from l1_pneumatic_cosim.fmu import store as fmu_store
    if args.out is not None:
        print("note: build --out is deprecated; use --fmu-dir", file=sys.stderr)
    from l1_pneumatic_cosim import compiler
    from l1_pneumatic_cosim.recording import check_writable
    if compiler.find_compiler() is None:           # before anything is written or noted
        folder, origin = fmu_store.locate(args.fmu_dir or args.out)
        raise CosimError(compiler.no_compiler_message() + (f"; the other commands run the FMUs packaged with this "
                                                           f"installation ({folder}) without one"
                                                           if origin == "package" else ""))
    out = check_writable(fmu_store.build_dir(args.fmu_dir or args.out))    # before compiling; never the package
    with fmu_store.build_lock(out):            # a build of another process into the folder waits
        built = fmu_build.build_all(out, sanitize=args.sanitize)
    for fmu in built:
        print(f"built {fmu.path}  (GUID {fmu.guid})")
        if fmu.compiler_output.strip():
            print(fmu.compiler_output, file=sys.stderr)
    folder, origin = fmu_store.locate(args.fmu_dir or args.out)
    if origin == "package":
        print(f"note: the other commands run the FMUs packaged with this installation ({folder}); "
              f"to run these, pass --fmu-dir {out} or set COSIM_FMU_DIR={out}", file=sys.stderr)
    return 0


def _add_build_parser(sub) -> None:
    p = sub.add_parser("build", help=COMMANDS["build"][2])
    p.add_argument("--fmu-dir", default=None,
                   help="FMU folder (default: $COSIM_FMU_DIR, else the user cache, ~/.cache/l1-pneumatic-cosim/fmus "
                        "on Linux; never the FMUs packaged with a wheel install)")
    p.add_argument("--out", default=None, help=argparse.SUPPRESS)   # the former name of --fmu-dir
    p.add_argument("--sanitize", action="store_true", help="build with AddressSanitizer + UBSan (for testing)")
    p.set_defaults(func=cmd_build)


def _add_command(sub, name: str, groups: dict) -> None:
    import importlib
    module, parents, _ = COMMANDS[name]
    if name == "build":
        _add_build_parser(sub)
    elif parents is None:
        importlib.import_module(module).add_parser(sub)
    else:
        importlib.import_module(module).add_parser(sub, [groups[g] for g in parents])


def selected_command(argv: list[str]) -> str | None:
    """The command named on the command line (the first word that is not an option), if any."""
    for word in argv:
        if not word.startswith("-"):
            return word if word in COMMANDS else None
    return None


def make_parser(argv: list[str] | None = None, *, every_command: bool = False) -> argparse.ArgumentParser:
    """The parser. Only the command named in argv (every_command: all of them) gets its full
    parser, importing its module; the others are listed with their help."""
    parser = Parser(prog="cosim", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action=_Version, help="print the version and exit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=Parser)
    groups = {"fmus": fmu_options(), "params": parameter_options(), "interfaces": interface_options()}
    chosen = selected_command(sys.argv[1:] if argv is None else argv)
    for name, (_, _, text) in COMMANDS.items():
        if every_command or name == chosen:
            _add_command(sub, name, groups)
        else:
            sub.add_parser(name, help=text)
    return parser


def _warning_format(command: str, default):
    """warnings.formatwarning for a command: the project's own warnings (e.g. the master's
    KernelWarning on a machine without a C compiler) as one line "cosim COMMAND: warning: ...",
    any other warning as Python shows it."""
    def format_warning(message, category, filename, lineno, line=None):
        if category.__module__.split(".")[0] == __name__.split(".")[0]:
            return f"cosim {command}: warning: {' '.join(str(message).split())}\n"
        return default(message, category, filename, lineno, line)
    return format_warning


def main(argv: list[str] | None = None) -> int:
    import warnings
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = make_parser(argv)
    before = argv[:next((i for i, word in enumerate(argv) if not word.startswith("-")), len(argv))]
    stray = [word for word in before if word != "-h" and not (word.startswith("--") and len(word) > 2 and
             any(option.startswith(word) for option in ("--help", "--version")))]   # argparse takes prefixes
    if stray:       # argparse would first say that COMMAND is missing, hiding the option it did not know
        parser.error(f"unrecognized arguments: {' '.join(stray)}")
    args, unknown = parser.parse_known_args(argv)
    if unknown:     # named by the command they were given to, like its other usage errors
        Parser(prog=f"cosim {args.command}").error(f"unrecognized arguments: {' '.join(unknown)}")
    args.argv = argv
    default_format = warnings.formatwarning
    warnings.formatwarning = _warning_format(args.command, default_format)
    terminate = _stop_on_sigterm()
    try:
        return args.func(args)
    except BrokenPipeError:   # e.g. `cosim run | head`: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_ERROR
    except (CosimError, OSError, ValueError) as e:
        return Parser(prog=f"cosim {args.command}").report(e)
    except KeyboardInterrupt:
        print(f"cosim {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        warnings.formatwarning = default_format
        if terminate is not None:
            signal.signal(signal.SIGTERM, terminate)


def _stop_on_sigterm():
    """SIGTERM (a `timeout`, a scheduler's kill) stops a command as Ctrl-C does, so that what it
    stages is cleaned up and nothing is left half-written; returns the handler it replaced (None
    off the main thread, where signals cannot be handled)."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def interrupt(signum, frame):
        raise KeyboardInterrupt
    return signal.signal(signal.SIGTERM, interrupt)
