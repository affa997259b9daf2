"""Where the built FMUs live, and building them on first use.

The folder is, in this order: the `fmu_dir` argument (the CLI's --fmu-dir), the environment
variable COSIM_FMU_DIR, else $XDG_CACHE_HOME/l1-pneumatic-cosim/fmus (~/.cache/... without
XDG_CACHE_HOME). `ensure_fmus` builds an FMU there with cosim.build when it is missing or older
than its sources in fmu_src/, under a file lock so that concurrent runs do not build the same
FMU at once.
"""
from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Callable, Iterable

from . import build as fmu_build

ENV_VAR = "COSIM_FMU_DIR"
APP_NAME = "l1-pneumatic-cosim"

PLANT = "PneumaticActuator"
L1 = "L1FuzzyController"
PID = "PIDController"


class FMUNotFoundError(FileNotFoundError):
    """An FMU is missing and cannot (or may not) be built."""


def default_fmu_dir(fmu_dir: str | os.PathLike | None = None) -> Path:
    if fmu_dir:
        return Path(fmu_dir).expanduser()
    if os.environ.get(ENV_VAR):
        return Path(os.environ[ENV_VAR]).expanduser()
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache).expanduser() / APP_NAME / "fmus"


def _sources_available(name: str) -> bool:
    return (fmu_build.FMU_SRC / name / "model.toml").is_file()


@contextlib.contextmanager
def _build_lock(folder: Path):
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        yield
        return
    with open(folder / ".build.lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def needs_build(path: Path, name: str) -> bool:
    """Missing, or older than its sources (when the sources are there to tell)."""
    if not path.is_file():
        return True
    return _sources_available(name) and fmu_build.is_stale(path, name)


def ensure_fmus(names: Iterable[str], fmu_dir: str | os.PathLike | None = None, build: bool = True,
                log: Callable[[str], None] | None = None) -> dict[str, Path]:
    """name -> path of each FMU in the FMU folder, (re)built first where needed.

    With build=False nothing is built: a missing FMU is an FMUNotFoundError (a stale one is
    used as it is). Build failures raise cosim.build.BuildError.
    """
    folder = default_fmu_dir(fmu_dir)
    names = list(dict.fromkeys(names))
    paths = {n: folder / f"{n}.fmu" for n in names}
    if not build:
        for n, p in paths.items():
            if not p.is_file():
                raise FMUNotFoundError(f"FMU not found: {p} (build it with `python -m cosim build --out {folder}`)")
        return paths
    if not any(needs_build(p, n) for n, p in paths.items()):
        return paths
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise FMUNotFoundError(f"cannot create the FMU folder {folder}: {e.strerror or e}") from e
    with _build_lock(folder):
        for n, p in paths.items():
            if not needs_build(p, n):   # another process may have built it meanwhile
                continue
            if not _sources_available(n):
                raise FMUNotFoundError(f"FMU not found: {p}, and no sources to build it from "
                                       f"({fmu_build.FMU_SRC / n} is missing)")
            if log:
                log(f"building {n}.fmu into {folder} ...")
            fmu_build.build_fmu(n, folder)
    return paths
