"""The FMU folder: where every command finds the built FMUs, and building them on first use.

The folder is, in this order:

1. the `fmu_dir` argument (the command line's --fmu-dir), else the environment variable
   COSIM_FMU_DIR: a folder asked for explicitly always wins, and FMUs are built there on first use;
2. else the FMUs packaged with this installation, if it has them: a wheel of the project carries
   the six FMUs built at wheel-build time (l1-pneumatic-cosim's package folder fmus/, with a
   manifest.json; `packaged_fmu_dir()`), and they are used as they are, with or without a C
   compiler, never rebuilt and never written (a release's FMUs, the ones its `cosim validate`
   passed; the package folder may be read-only). They are skipped when incomplete or built for
   another platform than this one;
3. else the user cache folder (~/.cache/l1-pneumatic-cosim/fmus on Linux): a source checkout or an
   editable install has no packaged FMUs and builds them there on first use.

`cosim build` (and l1_pneumatic_cosim.build_fmus) builds into `build_dir()`: 1., else the cache, never into
the package; to run your own build in an installation with packaged FMUs, name its folder with
--fmu-dir or COSIM_FMU_DIR. `cosim build`, `run`, `paper`, `sweep`, `study`, `validate`, `ssp`,
`crosscheck`, `bench` and `fmus` all use it. `ensure_fmus` builds an FMU in the folder (1. or 3.)
with l1_pneumatic_cosim.fmu.build when it is missing or built from other sources than fmu_src/'s (the
digest the build left beside it; build.is_stale), under a file lock
so that concurrent runs do not build the same FMU at once. The FMI 2.0 FMUs are
<folder>/<name>.fmu, the FMI 3.0 ones <folder>/fmi3/<name>.fmu (``fmi_version=3``), in the
package as in any other folder.
"""
from __future__ import annotations

import hashlib
import json
import os
import platform
import sys
import warnings
from pathlib import Path
from typing import Callable, Iterable

from filelock import FileLock

from l1_pneumatic_cosim.cache import cache_dir
from l1_pneumatic_cosim.errors import CosimError

ENV_VAR = "COSIM_FMU_DIR"
#: where a wheel carries its FMUs (this package's fmus/; absent in a source checkout) and their list
PACKAGED_DIR = Path(__file__).resolve().parents[1] / "fmus"
MANIFEST = "manifest.json"
MANIFEST_FORMAT = 1
#: where the FMUs of a folder come from (`locate`): --fmu-dir, $COSIM_FMU_DIR, the package, the cache
ORIGINS = ("--fmu-dir", "$" + ENV_VAR, "package", "cache")


def _fmu_build():
    """l1_pneumatic_cosim.fmu.build, imported when first needed: it loads fmpy, naming the FMUs does not."""
    from l1_pneumatic_cosim.fmu import build
    return build


def _compiler():
    from l1_pneumatic_cosim import compiler
    return compiler


def _warn(message: str) -> None:
    warnings.warn(message, stacklevel=3)


#: the FMU model names (= fmu_src/<name>/ and <name>.fmu)
PLANT = "PneumaticActuator"
L1 = "L1FuzzyController"
PID = "PIDController"
MODELS = (PLANT, L1, PID)


class FMUNotFoundError(CosimError, FileNotFoundError):
    """An FMU is missing and cannot (or may not) be built."""


def host_platforms() -> dict[int, str]:
    """The binaries/ folder names of this machine per FMI version ({} where the FMUs have none)."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return {}
    if sys.platform.startswith("linux"):
        return {2: "linux64", 3: "x86_64-linux"}
    if sys.platform == "win32":
        return {2: "win64", 3: "x86_64-windows"}
    return {}


def read_manifest(folder: str | os.PathLike = PACKAGED_DIR) -> dict | None:
    """The manifest.json of a folder of packaged FMUs, None if there is none (or it is unreadable)."""
    try:
        data = json.loads((Path(folder) / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("format") == MANIFEST_FORMAT else None


def packaged_fmu_dir() -> Path | None:
    """The folder of the FMUs packaged with this installation (a wheel's), None if it has none,
    or if they are incomplete (not every model in FMI 2.0 and 3.0) or have no binary for this
    platform."""
    manifest = read_manifest(PACKAGED_DIR)
    host = host_platforms()
    if manifest is None or not host:
        return None
    listed = {(f.get("model"), f.get("fmi_version")): f for f in manifest.get("fmus", [])}
    for version in (2, 3):
        for name in MODELS:
            entry = listed.get((name, version))
            if entry is None or host[version] not in entry.get("platforms", ()) \
                    or not (PACKAGED_DIR / entry.get("path", "")).is_file():
                return None
    return PACKAGED_DIR


def _is_packaged(folder: Path) -> bool:
    """Whether `folder` is the packaged FMUs' (also when named with --fmu-dir: never rebuilt there)."""
    packaged = packaged_fmu_dir()
    return packaged is not None and folder.resolve() == packaged.resolve()


def locate(fmu_dir: str | os.PathLike | None = None) -> tuple[Path, str]:
    """(the FMU folder, where it comes from: one of ORIGINS); the order is the module docstring's."""
    if fmu_dir:
        return Path(fmu_dir).expanduser(), ORIGINS[0]
    if os.environ.get(ENV_VAR):
        return cache_dir("fmus", ENV_VAR), ORIGINS[1]
    packaged = packaged_fmu_dir()
    if packaged is not None:
        return packaged, ORIGINS[2]
    return cache_dir("fmus", ENV_VAR), ORIGINS[3]


def default_fmu_dir(fmu_dir: str | os.PathLike | None = None) -> Path:
    """The FMU folder: fmu_dir if given, else $COSIM_FMU_DIR, else the packaged FMUs' folder (if
    this installation has them), else the user cache's fmus/."""
    return locate(fmu_dir)[0]


def build_dir(fmu_dir: str | os.PathLike | None = None) -> Path:
    """Where `cosim build` builds: fmu_dir if given, else $COSIM_FMU_DIR, else the user cache's
    fmus/ (never the package's folder)."""
    if fmu_dir:
        return Path(fmu_dir).expanduser()
    return cache_dir("fmus", ENV_VAR)


def fmu_path(name: str, fmu_dir: str | os.PathLike | None = None, fmi_version: int = 2) -> Path:
    return _fmu_build().version_dir(default_fmu_dir(fmu_dir), fmi_version) / f"{name}.fmu"


def _sources_available(name: str) -> bool:
    return (_fmu_build().FMU_SRC / name / "model.toml").is_file()


def needs_build(path: Path, name: str, fmi_version: int = 2) -> bool:
    """Missing, or built from other sources (when the sources are there to tell: build.is_stale)."""
    if not path.is_file():
        return True
    return _sources_available(name) and _fmu_build().is_stale(path, name, fmi_version)


def ensure_fmus(names: Iterable[str], fmu_dir: str | os.PathLike | None = None, build: bool = True,
                log: Callable[[str], None] | None = None, fmi_version: int = 2) -> dict[str, Path]:
    """name -> path of each FMU (of FMI version `fmi_version`) in the FMU folder, (re)built
    first where needed.

    With build=False nothing is built: a missing FMU is an FMUNotFoundError (a stale one is
    used as it is). Build failures raise l1_pneumatic_cosim.fmu.build.BuildError.
    """
    folder, origin = locate(fmu_dir)
    names = list(dict.fromkeys(names))
    paths = {n: fmu_path(n, folder, fmi_version) for n in names}
    if origin == "package" or _is_packaged(folder):     # complete (packaged_fmu_dir checked it), used as they are
        return paths
    if not build:
        for n, p in paths.items():
            if not p.is_file():
                raise FMUNotFoundError(f"FMU not found: {p} (build it with `python -m l1_pneumatic_cosim build --fmu-dir {folder}`)")
        return paths
    stale = [n for n, p in paths.items() if needs_build(p, n, fmi_version)]
    if not stale:
        return paths
    if _compiler().find_compiler() is None:  # nothing can be built here: say so before writing anything
        missing = [paths[n] for n in stale if not paths[n].is_file()]
        if missing:
            raise FMUNotFoundError(f"FMU not found: {missing[0]}, and {_compiler().no_compiler_message()} to build it")
        # FMUs built from other sources than this installation's, or copied in and older than
        # them (pip stamps them with the install time): used as they are, said once
        (log or _warn)(f"note: {', '.join(f'{n}.fmu' for n in stale)} in {folder}: not built from the sources in "
                       f"{_fmu_build().FMU_SRC} (built from others, or older than them), with no C compiler to "
                       "rebuild: used as "
                       f"{'it is' if len(stale) == 1 else 'they are'} ({_compiler().no_compiler_message()}; "
                       "--no-build skips this check)")
        return paths
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise FMUNotFoundError(f"cannot create the FMU folder {folder}: {e.strerror or e}") from e
    with build_lock(folder):
        for n, p in paths.items():
            if not needs_build(p, n, fmi_version):   # another process may have built it meanwhile
                continue
            if not _sources_available(n):
                raise FMUNotFoundError(f"FMU not found: {p}, and no sources to build it from "
                                       f"({_fmu_build().FMU_SRC / n} is missing)")
            if log:
                log(f"building {p.name} into {p.parent} ...")   # FMI 3.0: the fmi3/ subfolder
            _fmu_build().build_fmu(n, folder, log=log, fmi_version=fmi_version)
    return paths


def build_lock(folder: Path) -> FileLock:
    """The lock every build into the FMU folder `folder` holds (builds of other processes wait)."""
    return FileLock(str(Path(folder) / ".build.lock"))


# --- the FMUs of a wheel ------------------------------------------------------------------------

def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def build_packaged(folder: str | os.PathLike, version: str = "", log: Callable[[str], None] | None = None) -> dict:
    """Builds every model in FMI 2.0 and 3.0 into `folder` (the FMU folder's layout) and writes
    its manifest.json (what the wheel build of setup.py calls; packaged_fmu_dir reads it back):
    each FMU's model, FMI version, path, GUID, platforms and SHA-256, the compiler and `version`.
    Raises l1_pneumatic_cosim.fmu.build.BuildError (e.g. no C compiler)."""
    from l1_pneumatic_cosim import compiler
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with build_lock(folder):
        built = _fmu_build().build_all(folder, log=log)
    for f in built:         # the manifest says what they are, and packaged FMUs are never rebuilt
        _fmu_build().digest_path(f.path).unlink(missing_ok=True)
    cc = compiler.find_compiler()
    mingw = compiler.find_mingw()
    manifest = {
        "format": MANIFEST_FORMAT, "version": version,
        "compilers": [compiler.compiler_id(c) for c in (cc, mingw) if c],
        "fmus": [{"model": f.name, "fmi_version": f.fmi_version, "path": f.path.relative_to(folder).as_posix(),
                  "guid": f.guid, "platforms": list(f.platforms), "sha256": _sha256(f.path)} for f in built],
    }
    (folder / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


def copy_fmus(target: str | os.PathLike, fmu_dir: str | os.PathLike | None = None, build: bool = True,
              fmi_versions: Iterable[int] = (2, 3), log: Callable[[str], None] | None = None) -> list[Path]:
    """Copies the FMUs of the FMU folder (built there first where needed, as ensure_fmus) to
    `target` in the same layout (target/<name>.fmu, target/fmi3/<name>.fmu), each written under a
    temporary name and renamed; returns the copies. For a toolchain user: `cosim fmus --copy-to DIR`."""
    import shutil
    import tempfile
    target = Path(target).expanduser()
    copies = []
    for version in fmi_versions:
        for name, path in ensure_fmus(MODELS, fmu_dir, build=build, log=log, fmi_version=version).items():
            dest = _fmu_build().version_dir(target, version) / f"{name}.fmu"
            if dest.resolve() == path.resolve():
                raise CosimError(f"{target} is the FMU folder itself")
            dest.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=dest.name + ".", suffix=".tmp", dir=dest.parent)
            os.close(fd)
            try:
                shutil.copyfile(path, tmp)
                os.chmod(tmp, 0o644)
                os.replace(tmp, dest)
            finally:
                if os.path.exists(tmp):
                    os.unlink(tmp)
            copies.append(dest)
    return copies
