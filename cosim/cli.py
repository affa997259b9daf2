"""The command line: python -m cosim <command> (also installed as `cosim`)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import build as fmu_build


class CliError(Exception):
    """An error to report to the user as one line."""


def cmd_build(args) -> int:
    for fmu in fmu_build.build_all(Path(args.out), sanitize=args.sanitize):
        print(f"built {fmu.path}  (GUID {fmu.guid})")
        if fmu.compiler_output.strip():
            print(fmu.compiler_output, file=sys.stderr)
    return 0


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cosim", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("build", help="compile the FMUs from fmu_src/")
    p.add_argument("--out", default=str(fmu_build.DEFAULT_OUT), help="output folder (default: %(default)s)")
    p.add_argument("--sanitize", action="store_true", help="build with AddressSanitizer + UBSan (for testing)")
    p.set_defaults(func=cmd_build)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (CliError, fmu_build.BuildError, OSError, ValueError) as e:
        print(f"cosim {args.command}: error: {e}", file=sys.stderr)
        return 1
