"""`cosim fmus`: which FMUs the commands run (the FMU folder and where it comes from), and
`--copy-to DIR`, which copies the six FMU files (FMI 2.0 DIR/<name>.fmu, FMI 3.0
DIR/fmi3/<name>.fmu) to a folder for another tool (an FMI importer, an SSP tool, a toolchain).

The FMUs are those of the FMU folder (l1_pneumatic_cosim.fmu.store: --fmu-dir, $COSIM_FMU_DIR, the FMUs
packaged with a wheel install, the user cache), built there first where needed unless --no-build;
from a wheel install they are the packaged ones, so nothing is compiled.
"""
from __future__ import annotations

import sys

ORIGIN_TEXT = {"--fmu-dir": "--fmu-dir", "$COSIM_FMU_DIR": "$COSIM_FMU_DIR",
               "package": "the FMUs packaged with this installation", "cache": "the user cache"}


def cmd_fmus(args) -> int:
    from l1_pneumatic_cosim.fmu import store
    versions = (2, 3) if args.fmi == "all" else (int(args.fmi),)
    folder, origin = store.locate(args.fmu_dir)
    log = lambda m: print(m, file=sys.stderr)  # noqa: E731
    print(f"FMU folder: {folder} ({ORIGIN_TEXT[origin]})")
    if args.copy_to:
        copies = store.copy_fmus(args.copy_to, args.fmu_dir, build=not args.no_build, fmi_versions=versions, log=log)
        for path in copies:
            print(f"  {path}")
        print(f"copied {len(copies)} FMUs to {args.copy_to}")
        return 0
    # every build first (its lines on stderr), then the list in one piece
    found = {version: store.ensure_fmus(store.MODELS, args.fmu_dir, build=not args.no_build, log=log,
                                        fmi_version=version) for version in versions}
    for version, paths in found.items():
        for path in paths.values():
            print(f"  FMI {version}.0  {path}")
    return 0


def add_parser(subparsers, parents) -> None:
    p = subparsers.add_parser("fmus", parents=parents,
                              help="list the FMUs the commands use; --copy-to DIR copies them for another tool")
    p.add_argument("--copy-to", default=None, metavar="DIR",
                   help="copy the FMU files to DIR (DIR/<name>.fmu for FMI 2.0, DIR/fmi3/<name>.fmu for FMI 3.0)")
    p.add_argument("--fmi", choices=("2", "3", "all"), default="all", help="the FMI version(s) (default: all)")
    p.set_defaults(func=cmd_fmus)
