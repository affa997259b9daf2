"""OMSimulator (OpenModelica's FMI/SSP master) as an independent second master for the loop.

OMSimulator is a test and benchmark tool here, not a dependency. `load_capi()` takes the pip
package (`pip install omsimulator`) when it is importable; its build downloads prebuilt binaries
from build.openmodelica.org, so where that host is unreachable it fails ("Failed to resolve
'build.openmodelica.org'") and the source is the vendored tarball instead
(shared/vendor/OMSimulator-*-src.tar.xz, OpenModelica/OMSimulator at commit acb56d9d, see the
README there); `build_omsimulator()` / `python -m l1_pneumatic_cosim omsimulator-build` extracts it and
builds it with cmake into a cache folder outside the repository:

    $COSIM_OMSIMULATOR_DIR  (default ~/.cache/l1-pneumatic-cosim/omsimulator)
        src/OMSimulator/    the extracted source
        build/              the cmake build tree
        install/            the cmake install prefix (lib/x86_64-linux-gnu/libOMSimulator.so,
                            lib/x86_64-linux-gnu/OMSimulator/ = the Python package, ...)
        python/OMSimulator/ the package as the README (and OMSimulator's pip package) lays it
                            out: the .py files, schema/, and libOMSimulator.so beside them, so
                            capi.py loads the .so from its own folder and OMSimulator's SSD
                            validator (Xerces) finds the SSP schemas in schema/ssp/
        python/BUILD-INFO.json   written last: the tarball, its sha256, the build time

The tarball is looked up in $COSIM_VENDOR_DIR, else ../shared/vendor/ next to the repository.
`load_capi()` puts <cache>/python on sys.path and imports OMSimulator.Capi (ctypes).

External signals: OMSimulator cannot evaluate Python functions, and there is no signal-source
FMU. simulate_closed_loop() therefore drives OMSimulator step by step through its C API, as a
user embedding it would: the .ssp (cosim/exchange/ssp.py) is imported with oms_importFile, and at every
communication point t_k the five external inputs are set on the system's input connectors
(oms_setReal) before one step of the master (oms_stepUntil to half-way to t_k + h, so that the
rounding of OMSimulator's accumulated time can never make it two steps). OMSimulator's fixed-step master ("oms-ma",
SystemWC) starts every stepUntil by propagating all connections in the topological order of
its dependency graph (FMU ModelStructure included: plant.F_ext is set before plant.a is read),
then calls fmi2DoStep on both FMUs; this is the order of docs/model.md section 4. (The alternative,
a CSV table component feeding the inputs, would make OMSimulator interpolate the table in time
and is not part of an SSP 1.0 system; the step-by-step API keeps the .ssp standard and the
signals exact.)
"""
from __future__ import annotations

import ctypes
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from l1_pneumatic_cosim.cache import cache_dir as cosim_cache_dir
from l1_pneumatic_cosim.exchange import ssp as ssp_mod
from l1_pneumatic_cosim.fmu import store as fmu_files
from l1_pneumatic_cosim.loop import Scenario

REPO = Path(__file__).resolve().parents[2]
CACHE_ENV_VAR = "COSIM_OMSIMULATOR_DIR"
TARBALL_GLOB = "OMSimulator-*-src.tar.xz"
INFO_FILE = "BUILD-INFO.json"
APT_PACKAGES = ("cmake", "g++", "make")   # what a bare Debian needs to build it (libicu-dev optional)

# recorded by simulate_closed_loop (variables relative to the system; also the column names)
DEFAULT_RECORD = ("plant.y", "plant.v", "plant.a", "plant.p_P", "plant.p_N", "controller.u")

oms_solver_wc_ma = 6   # oms_solver_enu_t (include/OMSimulator/Types.h): the fixed-step master


class OMSimulatorError(RuntimeError):
    """OMSimulator is missing, failed to build, or a call failed; the message is one paragraph."""


# --- locating and building ------------------------------------------------------------------------

def cache_dir() -> Path:
    """$COSIM_OMSIMULATOR_DIR, else ~/.cache/l1-pneumatic-cosim/omsimulator (not created)."""
    return cosim_cache_dir("omsimulator", CACHE_ENV_VAR)


def vendor_dir() -> Path:
    return Path(os.environ.get("COSIM_VENDOR_DIR") or REPO.parent / "shared" / "vendor").expanduser()


def find_tarball(vendor: str | Path | None = None) -> Path:
    folder = Path(vendor) if vendor else vendor_dir()
    found = sorted(folder.glob(TARBALL_GLOB))
    if not found:
        raise OMSimulatorError(f"no {TARBALL_GLOB} in {folder} (set COSIM_VENDOR_DIR to the folder holding it)")
    return found[-1]


def _installed_package(prefix: Path) -> Path | None:
    """The OMSimulator package folder (holding capi.py) under a cmake install prefix."""
    for capi in sorted(prefix.glob("lib*/**/OMSimulator/capi.py")):
        return capi.parent
    return None


def _installed_library(package: Path) -> Path | None:
    for folder in (package, package.parent):
        lib = folder / "libOMSimulator.so"
        if lib.is_file():
            return lib
    return None


def assemble_package(prefix: Path, dest: Path) -> Path:
    """dest/OMSimulator: the installed package with libOMSimulator.so copied beside it (the
    layout of the README and of OMSimulator's pip package). Returns the package folder."""
    package = _installed_package(prefix)
    library = _installed_library(package) if package else None
    if package is None or library is None:
        raise OMSimulatorError(f"the install in {prefix} has no OMSimulator Python package with libOMSimulator.so")
    target = dest / "OMSimulator"
    shutil.rmtree(target, ignore_errors=True)
    shutil.copytree(package, target, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy2(library, target / library.name)
    if not (target / "schema" / "ssp" / "SystemStructureDescription.xsd").is_file():
        schema = prefix / "share" / "OMSimulator" / "schema"
        if schema.is_dir():
            shutil.copytree(schema, target / "schema", dirs_exist_ok=True)
    return target


def find_installation(cache: str | Path | None = None) -> Path | None:
    """The folder to put on sys.path (holding OMSimulator/) of a complete cached build, or None."""
    folder = (Path(cache).expanduser() if cache else cache_dir()) / "python"
    package = folder / "OMSimulator"
    if (folder / INFO_FILE).is_file() and (package / "capi.py").is_file() and (package / "libOMSimulator.so").is_file():
        return folder
    return None


def build_info(cache: str | Path | None = None) -> dict | None:
    prefix = find_installation(cache)
    return json.loads((prefix / INFO_FILE).read_text()) if prefix else None


def _cmake() -> list[str]:
    cmake = os.environ.get("CMAKE") or shutil.which("cmake")
    if not cmake:
        raise OMSimulatorError(f"cmake not found (apt-get install {' '.join(APT_PACKAGES)})")
    return [cmake]


def _cmake_major(cmake: list[str]) -> int:
    out = subprocess.run([*cmake, "--version"], capture_output=True, text=True).stdout
    m = re.search(r"version (\d+)", out)
    return int(m.group(1)) if m else 0


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def build_omsimulator(cache: str | Path | None = None, vendor: str | Path | None = None, jobs: int | None = None,
                      force: bool = False, log=print) -> Path:
    """Extracts the vendored OMSimulator source and builds + installs it into the cache (the
    README's cmake commands: Release, no GUI), then lays out the Python package with the .so
    beside it. Returns the folder to put on sys.path. An existing complete
    build of the same tarball is reused unless force. The build log goes to <cache>/build.log."""
    root = Path(cache).expanduser() if cache else cache_dir()
    tarball = find_tarball(vendor)
    digest = _sha256(tarball)
    info = build_info(root)
    if info and info.get("sha256") == digest and not force:
        log(f"OMSimulator already built in {root / 'python'} ({info['tarball']})")
        return root / "python"

    src_parent, build, prefix = root / "src", root / "build", root / "install"
    for d in (src_parent, build, prefix, root / "python"):
        shutil.rmtree(d, ignore_errors=True)
    src_parent.mkdir(parents=True)
    t0 = time.monotonic()
    log(f"extracting {tarball.name} into {src_parent}")
    with tarfile.open(tarball) as tf:
        tf.extractall(src_parent, filter="data")
    tops = [p for p in src_parent.iterdir() if p.is_dir()]
    if len(tops) != 1 or not (tops[0] / "CMakeLists.txt").is_file():
        raise OMSimulatorError(f"{tarball.name}: expected one source folder with a CMakeLists.txt, got {tops}")
    src = tops[0]

    cmake = _cmake()
    configure = [*cmake, "-S", str(src), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release",
                 "-DOMS_ENABLE_OMSimulatorGui=OFF", f"-DCMAKE_INSTALL_PREFIX={prefix}"]
    if _cmake_major(cmake) >= 4:
        # bundled 3rdParty projects (zlib) declare cmake_minimum_required < 3.5, which cmake 4 rejects
        configure.append("-DCMAKE_POLICY_VERSION_MINIMUM=3.5")
    jobs = jobs or os.cpu_count() or 2
    steps = [configure, [*cmake, "--build", str(build), "--target", "install", f"-j{jobs}"]]
    log_path = root / "build.log"
    with open(log_path, "w") as out:
        for cmd in steps:
            log("$ " + " ".join(cmd))
            out.write("$ " + " ".join(cmd) + "\n")
            out.flush()
            proc = subprocess.run(cmd, stdout=out, stderr=subprocess.STDOUT)
            if proc.returncode != 0:
                tail = log_path.read_text(errors="replace").splitlines()[-25:]
                raise OMSimulatorError(f"OMSimulator build failed ({' '.join(cmd[:2])} ... exit {proc.returncode});"
                                       f" see {log_path}:\n" + "\n".join(tail))
    python = root / "python"
    shutil.rmtree(python, ignore_errors=True)
    package = assemble_package(prefix, python)
    seconds = time.monotonic() - t0
    (python / INFO_FILE).write_text(json.dumps({
        "tarball": tarball.name, "sha256": digest, "build_seconds": round(seconds, 1), "jobs": jobs,
        "cmake": subprocess.run([*cmake, "--version"], capture_output=True, text=True).stdout.split("\n")[0],
        "package": str(package),
    }, indent=2) + "\n")
    log(f"OMSimulator built in {seconds:.0f} s; Python package in {package}")
    return python


# --- the Python API -------------------------------------------------------------------------------

_capi = None
#: (source kind, folder) of the OMSimulator load_capi loaded: ("pypi" | "vendored", path)
loaded_from: tuple[str, Path] | None = None


def pypi_package() -> Path | None:
    """The folder (site-packages) holding the pip-installed OMSimulator package, or None.

    `pip install omsimulator` installs the distribution "OMSimulator" (its dist-info on
    sys.path) with the package OMSimulator/ (capi.py, the ctypes API of v3, and
    libOMSimulator.so beside it). Its build fetches prebuilt binaries, so where that host is
    unreachable the install fails ("Failed to resolve 'build.openmodelica.org'"). The vendored
    build has no dist-info, so it never counts as the pip package, even on sys.path."""
    from importlib import metadata
    try:
        dist = metadata.distribution("OMSimulator")
    except metadata.PackageNotFoundError:
        return None
    capi = Path(dist.locate_file("OMSimulator/capi.py"))
    return capi.parent.parent if capi.is_file() else None


def source(cache: str | Path | None = None) -> tuple[str, Path] | None:
    """Where OMSimulator comes from: ("pypi", folder) when the pip package is importable, else
    ("vendored", folder) for a build of the vendored sources in the cache, else None."""
    folder = pypi_package()
    if folder is not None:
        return "pypi", folder
    folder = find_installation(cache)
    return ("vendored", folder) if folder is not None else None


def load_capi(cache: str | Path | None = None):
    """OMSimulator.Capi (the ctypes wrapper of libOMSimulator.so), from the pip package when it
    is installed, else from the cached build of the vendored sources, with the C functions it
    does not wrap (oms_importFile, ...) declared on Capi.obj. Raises OMSimulatorError if there
    is neither (pip install omsimulator, or python -m l1_pneumatic_cosim omsimulator-build)."""
    global _capi
    if _capi is not None:
        return _capi
    found = source(cache)
    if found is None:
        raise OMSimulatorError(f"no OMSimulator: the pip package is not installed and there is no build in "
                               f"{(Path(cache) if cache else cache_dir())} (run `python -m l1_pneumatic_cosim omsimulator-build`)")
    global loaded_from
    kind, folder = found
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))
    try:
        from OMSimulator.capi import Capi
    except Exception as e:  # noqa: BLE001 - an import error or the .so failing to load
        raise OMSimulatorError(f"cannot import OMSimulator from {folder}: {e}") from e
    loaded = Path(Capi.obj._name).resolve()
    if not loaded.is_relative_to(folder.resolve()):
        raise OMSimulatorError(f"OMSimulator was already imported from {loaded.parent}, not from {folder}")
    obj = Capi.obj
    obj.oms_importFile.argtypes = [ctypes.c_char_p, ctypes.POINTER(ctypes.c_char_p)]
    obj.oms_importFile.restype = ctypes.c_int
    obj.oms_setSolver.argtypes = [ctypes.c_char_p, ctypes.c_int]
    obj.oms_setSolver.restype = ctypes.c_int
    _capi, loaded_from = Capi, (kind, folder)
    return Capi


def version(cache: str | Path | None = None) -> str:
    return load_capi(cache).getVersion()


class _Session:
    """One OMSimulator model: its own log file and temp folder, status checking of the calls
    with the log's last lines quoted on errors, the model deleted and the log closed at exit."""

    def __init__(self, capi, folder: Path):
        self.capi, self.folder = capi, folder
        self.log_file = folder / "omsimulator.log"
        self.model: str | None = None

    def __enter__(self):
        self.check(self.capi.setLogFile(str(self.log_file)), "oms_setLogFile")
        (self.folder / "temp").mkdir(exist_ok=True)
        self.check(self.capi.setTempDirectory(str(self.folder / "temp")), "oms_setTempDirectory")
        return self

    def __exit__(self, *exc):
        if self.model is not None:
            self.capi.delete(self.model)
            self.model = None
        self.messages = self.log_messages()
        self.capi.setLogFile("")          # back to stdout: the file is about to be deleted
        return False

    def log_messages(self) -> list[str]:
        """The warning and error lines of the log (time stamps removed)."""
        if not self.log_file.is_file():
            return []
        out = []
        for line in self.log_file.read_text(errors="replace").splitlines():
            text = line.split(" | ", 1)[-1].strip()
            if text.startswith(("warning:", "error:")):
                out.append(" ".join(text.split()))
        return out

    def check(self, status, what: str) -> None:
        code = getattr(status, "value", status)
        if code not in (0, 1):      # oms_status_ok, oms_status_warning
            tail = " | ".join(self.log_messages()[-4:])
            raise OMSimulatorError(f"OMSimulator: {what} failed (status {code})" + (f": {tail}" if tail else ""))

    def import_ssp(self, ssp_file: str | Path) -> str:
        cref = ctypes.c_char_p()
        self.check(self.capi.obj.oms_importFile(str(Path(ssp_file).resolve()).encode(), ctypes.byref(cref)),
                   f"oms_importFile({ssp_file})")
        self.model = cref.value.decode()
        return self.model


def import_messages(ssp_file: str | Path, cache: str | Path | None = None) -> list[str]:
    """Imports an .ssp into OMSimulator (which validates the SSD against the SSP schemas with
    Xerces) and returns the warnings and errors it logged: [] for a clean import."""
    capi = load_capi(cache)
    with tempfile.TemporaryDirectory(prefix="cosim-oms-") as tmp:
        session = _Session(capi, Path(tmp))
        with session:
            session.import_ssp(ssp_file)
        return session.messages


def simulate_closed_loop(ssp_file: str | Path | None = None, *, fmu_dir: str | Path | None = None,
                         scenario: Scenario = ssp_mod.SCENARIO, stop: float | None = None,
                         parameters: Mapping[str, object] | None = None,
                         record: Sequence[str] = DEFAULT_RECORD, messages: list | None = None,
                         cache: str | Path | None = None) -> np.ndarray:
    """Runs the plant + L1 loop of the .ssp in OMSimulator over [0, stop] at `step` and returns
    one row per communication point t_k = k*step: a numpy structured array with "time", the five
    external signals, then the `record` variables ("plant.y", ..., "controller.u" by default:
    the column names of l1_pneumatic_cosim.master.CoSimulation's result).

    ssp_file: an .ssp from l1_pneumatic_cosim.exchange.ssp.build_ssp; default: one built in a temporary folder from
    the FMUs in fmu_dir (default: l1_pneumatic_cosim.fmu.store' FMU folder, built if needed). parameters:
    "plant.M" / "controller.Gamma" -> value, set after the import on top of the .ssp's bindings.
    messages: if a list, gets OMSimulator's logged warnings and errors.

    Row k holds the values of t_k as OMSimulator uses them. Variables that do not depend on the
    inputs (plant.y, v, p_P, p_N, controller.u) are read once the step to t_k is done. plant.a
    depends on F_ext: it is read after F_ext(t_k) is set on the system connector and written
    straight into plant.F_ext as well (the value OMSimulator's own propagation writes there when
    the next oms_stepUntil starts), i.e. it is the value OMSimulator feeds to controller.a.
    """
    capi = load_capi(cache)
    step, stop = scenario.step, scenario.stop if stop is None else stop
    n = int(round(stop / step))
    if n <= 0 or abs(n * step - stop) > 1e-9 * max(1.0, stop):
        raise OMSimulatorError(f"stop = {stop} is not a whole number of steps of {step}")
    times = np.arange(n + 1) * step
    signals = {name: np.asarray(f(times), dtype=float)
               for name, f in scenario.signals().items()}
    record = list(record)
    columns = ["time", *signals, *record]
    data = np.empty((n + 1, len(columns)))
    data[:, 0] = times
    for j, name in enumerate(signals, start=1):
        data[:, j] = signals[name]

    with tempfile.TemporaryDirectory(prefix="cosim-oms-") as tmp:
        tmp = Path(tmp)
        if ssp_file is None:
            if fmu_dir is None:
                paths = fmu_files.ensure_fmus(list(ssp_mod.COMPONENTS.values()))
                fmu_dir = next(iter(paths.values())).parent
            ssp_file = ssp_mod.build_ssp(fmu_dir, tmp)
        session = _Session(capi, tmp)
        try:
            with session:
                model = session.import_ssp(ssp_file)
                system = f"{model}.{ssp_mod.SYSTEM_NAME}"
                _run(capi, session, model, system, times, signals, record, data, step, parameters)
        finally:
            if messages is not None:
                messages.extend(getattr(session, "messages", []))
    dtype = np.dtype([(c, np.float64) for c in columns])
    return data.view(dtype).reshape(n + 1)


def _run(capi, session: _Session, model: str, system: str, times: np.ndarray, signals: Mapping[str, np.ndarray],
         record: Sequence[str], data: np.ndarray, step: float, parameters: Mapping[str, object] | None) -> None:
    check = session.check
    check(capi.obj.oms_setSolver(system.encode(), oms_solver_wc_ma), "oms_setSolver(oms-ma)")
    check(capi.setFixedStepSize(system, step), "oms_setFixedStepSize")
    check(capi.setStartTime(model, float(times[0])), "oms_setStartTime")
    # half a step beyond the last point, so that the last step is never clipped to the stop time
    check(capi.setStopTime(model, float(times[-1]) + 0.5 * step), "oms_setStopTime")
    check(capi.setResultFile(model, ""), "oms_setResultFile")        # no result file
    for ref, value in (parameters or {}).items():
        kind, status = capi.getVariableType(f"{system}.{ref}")
        check(status, f"oms_getVariableType({ref})")
        setter = {0: (capi.setReal, float), 1: (capi.setInteger, int), 2: (capi.setBoolean, bool)}.get(kind)
        if setter is None:
            raise OMSimulatorError(f"{ref}: unsupported variable type {kind}")
        check(setter[0](f"{system}.{ref}", setter[1](value)), f"oms_set({ref} = {value!r})")
    check(capi.instantiate(model), "oms_instantiate")

    set_real, get_real, step_until = capi.obj.oms_setReal, capi.obj.oms_getReal, capi.obj.oms_stepUntil
    inputs = [(f"{system}.{name}".encode(), values) for name, values in signals.items()]
    f_ext, f_ext_fmu = signals["F_ext"], f"{system}.plant.F_ext".encode()
    offset = 1 + len(signals)
    crefs = [(offset + i, f"{system}.{ref}".encode()) for i, ref in enumerate(record)]
    late = [c for c in crefs if c[1].endswith(b"plant.a")]        # depends on F_ext
    early = [c for c in crefs if c not in late]
    value = ctypes.c_double()
    model_b = model.encode()

    def failed(call: str, k: int):
        check(3, f"{call} at t = {times[k]:.6g}")

    for k in range(len(times)):
        for cref, values in inputs:
            if set_real(cref, values[k]) > 1:
                failed(f"oms_setReal({cref.decode()})", k)
        if k == 0:
            check(capi.initialize(model), "oms_initialize")        # propagates the inputs of t_0
        for col, cref in early:
            if get_real(cref, ctypes.byref(value)) > 1:
                failed(f"oms_getReal({cref.decode()})", k)
            data[k, col] = value.value
        if late:
            if set_real(f_ext_fmu, f_ext[k]) > 1:
                failed("oms_setReal(plant.F_ext)", k)
            for col, cref in late:
                if get_real(cref, ctypes.byref(value)) > 1:
                    failed(f"oms_getReal({cref.decode()})", k)
                data[k, col] = value.value
        if k == len(times) - 1:
            break
        # one step of the fixed-step master: propagate (inputs of t_k first), doStep both FMUs.
        # The target is half-way to t_(k+1): however OMSimulator's accumulated time rounds,
        # it takes exactly one step.
        if step_until(model_b, ctypes.c_double(times[k] + 0.5 * step)) > 1:
            failed("oms_stepUntil", k)
    check(capi.terminate(model), "oms_terminate")


# --- command line -------------------------------------------------------------------------------

def cmd_build(args) -> int:
    try:
        prefix = build_omsimulator(cache=args.dir, vendor=args.vendor, jobs=args.jobs, force=args.force,
                                   log=lambda m: print(m, flush=True))
        print(f"{load_capi(args.dir).getVersion()} in {prefix}")
    except OMSimulatorError as e:
        print(f"cosim omsimulator-build: error: {e}", file=sys.stderr)
        return 1
    return 0


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("omsimulator-build",
                              help="build OMSimulator from its source tarball (--vendor DIR) into the cache (a test and benchmark tool)")
    p.add_argument("--dir", default=None, help="cache folder (default: $COSIM_OMSIMULATOR_DIR or ~/.cache/l1-pneumatic-cosim/omsimulator)")
    p.add_argument("--vendor", default=None, help="folder with the source tarball (default: $COSIM_VENDOR_DIR or ../shared/vendor)")
    p.add_argument("--jobs", "-j", type=int, default=None, help="parallel build jobs (default: the number of CPUs)")
    p.add_argument("--force", action="store_true", help="rebuild even if a build of the same tarball exists")
    p.set_defaults(func=cmd_build)
