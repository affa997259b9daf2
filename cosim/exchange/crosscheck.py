"""FMI cross-check files for the three FMUs (the modelica/fmi-cross-check rules, version 4.1).

    python -m l1_pneumatic_cosim crosscheck --out DIR [--fmi 2|3]

writes, for each FMU and each FMI version (both unless --fmi says which), the exporter's
folder of the rules' section 9.1.5

    DIR/fmus/2.0/cs/linux64/l1-pneumatic-cosim/<version>/<Model>/          (FMI 2.0)
    DIR/fmus/3.0/cs/x86_64-linux/l1-pneumatic-cosim/<version>/<Model>/     (FMI 3.0)
        <Model>.fmu          the FMU
        <Model>_in.csv       its input signals (every input of modelDescription.xml)
        <Model>_ref.csv      the reference result, simulated with fmpy.simulate_fmu(input=...)
        <Model>_ref.opt      StartTime, StopTime, StepSize, RelTol
        ReadMe.md            what the signals are and how the reference was made

and, after re-simulating every model from the files just written and comparing with its
_ref.csv, the importer's record of section 9.2.4

    DIR/results/2.0/cs/linux64/FMPy/<fmpy version>/l1-pneumatic-cosim/<version>/<Model>/passed
                                                                (or failed), <Model>_out.csv, ReadMe.md
    DIR/results/3.0/cs/x86_64-linux/FMPy/...                    (the same for FMI 3.0)

The rules (4.1) name the FMI versions 1.0 and 2.0 and their platforms only. The FMI 3.0 tree
is the same layout with FMI_Version 3.0 and, as platform, the FMI 3.0 platform tuple the
FMU's binaries folder uses (x86_64-linux; FMI 3.0 section 2.5.1.4). fmpy's validators of a
vendor repository (fmpy.cross_check.validate_vendor_repo: validate_test_fmu,
validate_cross_check_result) read the FMI version from the path and check it against the
FMU's fmiVersion, so they check the 3.0 tree as they check the 2.0 one; only its
validate_repo walk skips FMI versions other than 1.0/2.0 (tests/test_crosscheck.py).

CSV conventions (the rules' appendix B): comma separated, first line the quoted variable names
("time" first, then names exactly as in modelDescription.xml), unquoted C floating point
numbers (Python repr: shortest text that reads back to the same double), times increasing, no
comments, each file below 1 MB.

The input signals are recorded from the closed loops of docs/model.md section 4 (l1_pneumatic_cosim.master), at
the 1 ms communication points, so each FMU sees in open loop what it saw in the loop:

    PneumaticActuator   u, F_ext from the plant + PID loop (a smooth command)
    L1FuzzyController   the reference and the measurements from the plant + L1 loop
    PIDController       the reference and the measurements from the plant + PID loop

(for the FMI 3.0 tree, the loops of the FMI 3.0 FMUs) with y_r = 50 sin(0.4 pi t) mm (a whole
period in 5 s) and the perturbation on. The reference is simulated with every parameter at its
default (the cross-check files set none), so each loop runs its controller in the sensing its
FMU defaults to: the L1 and the PID loops in the scenario's, bench sensing (both controller FMUs'
default: y at 1 um and noisy pressures from the plant's sensors, v and a not connected; their
_in.csv still carries the plant's v (and a), which they ignore), and the plant's inputs from a PID
loop in exact sensing (the plant FMU's defaults have no sensors, so it replays as it ran). The
horizon is 4 s, not 15: at 1 ms and full
precision the L1 controller's 9 inputs need ~190 bytes a row and the rules cap a CSV at 1 MB.
Inputs are given at every communication point; the rules' linear interpolation in between is
never needed. (fmpy's replay is not bit-identical to the loop: its
interpolation at a grid point can round the last bit, and its steps are (k+1) h - k h rather
than h. The replayed outputs without feedthrough stay within ~1e-15 relative of the loop's for
the plant and ~1e-11 V for the L1 u; tests/test_crosscheck.py checks that.)

fmpy's co-simulation loop samples the outputs right after fmi2DoStep (fmi3DoStep), before it applies the
inputs of the new communication point. Outputs with direct feedthrough (the plant's a from
F_ext, the PID's u from all its inputs) are therefore recorded with the inputs of the previous
point; outputs without feedthrough (y, v, p_P, p_N, the L1 u) do not care. ReadMe.md says so.
"""
from __future__ import annotations

import json
import math
import shutil
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.fmu import store as fmu_store
from l1_pneumatic_cosim.recording import float_table, write_text
from l1_pneumatic_cosim.loop import PLANT_OUTPUTS, Scenario, closed_loop, controller_spec
from l1_pneumatic_cosim.loop.sensing import SENSINGS

FMI_TYPE = "cs"
#: FMI version (2, 3) -> (the tree's FMI_Version folder, its Platform folder)
TREES = {2: ("2.0", "linux64"), 3: ("3.0", "x86_64-linux")}
TOOL = "l1-pneumatic-cosim"
IMPORTER = "FMPy"
MAX_CSV_BYTES = 1_000_000

START, STOP, STEP = 0.0, 4.0, 1e-3
REL_TOL = 1e-8          # the plant's rel_tol default; passed to fmi2SetupExperiment
# comparison of a re-simulation with _ref.csv: the same FMU and the same inputs give the same
# doubles; the tolerance only absorbs the decimal round trip of the CSV (none with repr)
CHECK_RTOL, CHECK_ATOL_FRACTION = 1e-12, 1e-12

PLANT, L1, PID = fmu_store.PLANT, fmu_store.L1, fmu_store.PID
MEASUREMENTS = PLANT_OUTPUTS


@dataclass(frozen=True)
class Case:
    model: str
    loop: str                       # the controller of the loop the inputs come from
    inputs: tuple[str, ...]         # FMU input names, in modelDescription order
    outputs: tuple[str, ...]        # the reference variables (at most 10, the rules recommend)
    description: str


CASES = {
    PLANT: Case(PLANT, PID, ("u", "F_ext"), ("y", "v", "a", "p_P", "p_N"),
                "valve command u and perturbation force F_ext recorded from the plant + PID loop"),
    # the default variant 6's signals: its law (u, s, d), its model gain and the two gains it is
    # read from, the observer's estimates (s_hat, s_tilde, eta, theta_norm are 0 in variant 6)
    L1: Case(L1, L1, ("y_ref", "y_ref_d", "y_ref_dd", "y_ref_ddd", *MEASUREMENTS),
             ("u", "s", "d", "Omega_hat", "gain_hf", "gain_vel", "v_est", "a_est"),
             "reference (and its derivatives) and measurements recorded from the plant + L1 loop"),
    PID: Case(PID, PID, ("y_ref", "y_ref_d", "y", "v"), ("u", "I"),
              "reference, its derivative and measurements recorded from the plant + PID loop"),
}


class CrossCheckError(CosimError, ValueError):
    """A cross-check file cannot be written or does not reproduce; one line."""


def tool_version() -> str:
    try:
        from importlib.metadata import version
        return version(TOOL)
    except Exception:  # noqa: BLE001 - not installed: read pyproject.toml
        pyproject = Path(__file__).resolve().parents[2] / "pyproject.toml"
        return tomllib.loads(pyproject.read_text())["project"]["version"]


def fmpy_version() -> str:
    import fmpy
    return fmpy.__version__


def tree(fmi_version: int) -> tuple[str, str]:
    """(FMI_Version, Platform) folder names of the tree of FMI version 2 or 3."""
    if fmi_version not in TREES:
        raise CrossCheckError(f"no cross-check tree for FMI version {fmi_version!r} (2 or 3)")
    return TREES[fmi_version]


def model_folder(out: str | Path, model: str, fmi_version: int = 2) -> Path:
    version, platform = tree(fmi_version)
    return Path(out) / "fmus" / version / FMI_TYPE / platform / TOOL / tool_version() / model


def result_folder(out: str | Path, model: str, fmi_version: int = 2) -> Path:
    version, platform = tree(fmi_version)
    return (Path(out) / "results" / version / FMI_TYPE / platform / IMPORTER / fmpy_version()
            / TOOL / tool_version() / model)


# --- the closed loops the inputs come from -------------------------------------------------------

#: the loops the input signals are recorded from (l1_pneumatic_cosim.loop's scenario and wiring); F_ext is
#: held over each step, as an importer replaying _in.csv holds it
SCENARIO = Scenario(trajectory="0.4pi", start=START, stop=STOP, step=STEP, input_derivatives=False)
#: the master's preset of each controller a loop is closed with
PRESETS = {L1: "l1", PID: "pid"}


def loop_scenario(fmu: Path, scenario: Scenario = SCENARIO) -> Scenario:
    """The scenario of the loop a model's inputs are recorded from: its sensing the one whose
    controller mode is the FMU's default `sensing` (the reference runs the FMU at its defaults):
    the scenario's own if it has that mode, else exact (mode 0) or bench (mode 1). A model without
    the parameter (the plant, whose defaults have no sensors) gets exact sensing."""
    from fmpy import read_model_description
    start = next((v.start for v in read_model_description(str(fmu), validate=False).modelVariables
                  if v.name == "sensing" and v.causality == "parameter"), 0)
    mode = int(float(start))
    if SENSINGS[scenario.sensing].controller_mode == mode:
        return scenario
    return replace(scenario, sensing=next(name for name, s in SENSINGS.items() if s.controller_mode == mode))


def loop_scenarios(fmu_paths: Mapping[str, Path], scenario: Scenario = SCENARIO) -> dict[str, Scenario]:
    """model -> the scenario of its case's loop (loop_scenario): what record_inputs records and
    the model's ReadMe.md describes."""
    return {model: loop_scenario(fmu_paths[model], scenario) for model in CASES}


def record_inputs(fmu_paths: Mapping[str, Path], scenarios: Mapping[str, Scenario]) -> dict[str, np.ndarray]:
    """model -> structured array ("time", then the model's inputs) recorded from its case's loop
    (plant + L1 or plant + PID, l1_pneumatic_cosim.loop.closed_loop) on its scenario (loop_scenarios:
    in the sensing of the model's defaults), so that each model replays at its defaults what it saw
    in its loop."""
    out = {}
    for model, case in CASES.items():
        data = closed_loop(controller_spec(PRESETS[case.loop]), scenarios[model], fmu_paths[PLANT],
                           fmu_paths[case.loop]).run()
        names = data.dtype.names
        columns = {"time": data["time"]}
        for name in case.inputs:
            if model == PLANT:
                source = "controller.u" if name == "u" else name      # F_ext: the external signal
            elif name in MEASUREMENTS:
                source = f"plant.{name}"
            else:
                source = name                                          # the reference signals
            if source not in names:
                raise CrossCheckError(f"{source} was not recorded in the {case.loop} loop")
            columns[name] = np.asarray(data[source], dtype=float)
        out[model] = float_table(columns)
    return out


# --- CSV ------------------------------------------------------------------------------------------

def _number(x: float) -> str:
    if not math.isfinite(x):
        raise CrossCheckError(f"not a finite number: {x}")
    return repr(float(x))


def write_csv(data: np.ndarray, path: Path, names: Sequence[str] | None = None) -> int:
    """Writes the cross-check CSV (time first); returns its size in bytes."""
    names = list(names or data.dtype.names)
    if names[0] != "time":
        raise CrossCheckError(f"{path.name}: the first column must be time")
    if np.any(np.diff(data["time"]) <= 0):
        raise CrossCheckError(f"{path.name}: time must increase")
    lines = [",".join(f'"{n}"' for n in names)]
    cols = [data[n].tolist() for n in names]
    lines += [",".join(map(_number, row)) for row in zip(*cols)]
    text = "\n".join(lines) + "\n"
    size = len(text.encode())
    if size > MAX_CSV_BYTES:
        raise CrossCheckError(f"{path.name} is {size} bytes; the cross-check rules allow at most {MAX_CSV_BYTES}")
    write_text(path, text)               # all at once, and only a file the rules allow
    return size


def read_csv(path: str | Path) -> np.ndarray:
    """A cross-check CSV as a structured array (fmpy's reader: quoted header, float columns)."""
    from fmpy.util import read_csv as fmpy_read_csv
    return fmpy_read_csv(str(path))


def write_opt(path: Path, start: float = START, stop: float = STOP, step: float = STEP, rel_tol: float = REL_TOL) -> None:
    path.write_text(f"StartTime, {start!r}\nStopTime, {stop!r}\nStepSize, {step!r}\nRelTol, {rel_tol!r}\n")


def read_opt(path: str | Path) -> dict[str, float]:
    out = {}
    for line in Path(path).read_text().splitlines():
        key, sep, value = line.partition(",")
        if sep:
            out[key.strip()] = float(value.split("//")[0].strip())
    return out


# --- simulating with fmpy -------------------------------------------------------------------------

def simulate_reference(fmu: str | Path, inputs: np.ndarray, outputs: Sequence[str], opt: Mapping[str, float]) -> np.ndarray:
    """fmpy.simulate_fmu over [StartTime, StopTime] with communication step StepSize (fmpy's
    output_interval is its co-simulation step), the given input signals, recording `outputs`."""
    from fmpy import simulate_fmu

    return simulate_fmu(str(fmu), start_time=opt["StartTime"], stop_time=opt["StopTime"],
                        output_interval=opt["StepSize"], relative_tolerance=opt["RelTol"],
                        input=inputs, output=list(outputs), validate=True)


def compare(result: np.ndarray, reference: np.ndarray, names: Sequence[str]) -> list[str]:
    """The variables where result and reference differ beyond the tolerance (empty: pass)."""
    problems = []
    if len(result) != len(reference) or not np.allclose(result["time"], reference["time"], rtol=0, atol=1e-9):
        return [f"time grids differ ({len(result)} vs {len(reference)} rows)"]
    for name in names:
        a, b = np.asarray(result[name], float), np.asarray(reference[name], float)
        atol = CHECK_ATOL_FRACTION * max(1.0, float(np.max(np.abs(b))))
        bad = ~np.isclose(a, b, rtol=CHECK_RTOL, atol=atol)
        if bad.any():
            k = int(np.argmax(bad))
            problems.append(f"{name}: {int(bad.sum())} samples differ, first at t = {reference['time'][k]:g} "
                            f"({a[k]!r} vs {b[k]!r})")
    return problems


# --- the files ------------------------------------------------------------------------------------

def _readme(case: Case, in_size: int, ref_size: int, scenario: Scenario, fmi_version: int = 2) -> str:
    version, platform = tree(fmi_version)
    do_step = f"fmi{fmi_version}DoStep"
    feed = {PLANT: "`a` depends directly on `F_ext`", PID: "`u` depends directly on every input",
            L1: "none of the outputs depends directly on an input"}[case.model]
    return f"""# {case.model}

Exported by {TOOL} {tool_version()} (C source compiled with gcc, FMI {version} co-simulation, {platform}).

## Inputs (`{case.model}_in.csv`)

{case.description[0].upper() + case.description[1:]}: the closed loop of docs/model.md section 4
(the FMI {version} FMUs) simulated with the project's fixed-step master (l1_pneumatic_cosim.master, on fmpy), 1 ms
communication step, reference y_r = {scenario.amplitude:g} sin({scenario.trajectory} t) m with its exact derivatives, perturbation
F_ext = {scenario.force_amplitude:g} tanh(5 sin(2 pi {scenario.f_F:g} t)) N, {SENSINGS[scenario.sensing].label}
(the sensing of this FMU's defaults). One row per communication point, so the FMU sees in
open loop the values it saw in the loop (no interpolation between the rows is needed).
Inputs: {", ".join(case.inputs)}. {in_size} bytes.

## Reference (`{case.model}_ref.csv`, `{case.model}_ref.opt`)

`fmpy.simulate_fmu(fmu, input=<{case.model}_in.csv>, output_interval=StepSize,
relative_tolerance=RelTol)` with FMPy {fmpy_version()}, all parameters at their defaults.
Variables: {", ".join(case.outputs)}. {ref_size} bytes.

FMPy samples the outputs right after each {do_step}, before it applies the inputs of the new
communication point; {feed}. An importer that reads the outputs after setting the inputs of the
new point gets the same values for outputs without direct feedthrough and shifted values for
the others.
"""


def write_case(out: str | Path, fmu: Path, inputs: np.ndarray, case: Case, scenario: Scenario = SCENARIO,
               fmi_version: int = 2) -> dict:
    """The exporter folder of one model in the tree of `fmi_version`; the reference is
    simulated from the _in.csv as read back from disk. Returns a summary."""
    out = Path(out)
    folder = model_folder(out, case.model, fmi_version)
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    shutil.copy2(fmu, folder / f"{case.model}.fmu")
    in_path, ref_path, opt_path = (folder / f"{case.model}{s}" for s in ("_in.csv", "_ref.csv", "_ref.opt"))
    in_size = write_csv(inputs, in_path, ["time", *case.inputs])
    write_opt(opt_path)
    opt = read_opt(opt_path)
    result = simulate_reference(folder / f"{case.model}.fmu", read_csv(in_path), case.outputs, opt)
    ref_size = write_csv(result, ref_path, ["time", *case.outputs])
    (folder / "ReadMe.md").write_text(_readme(case, in_size, ref_size, scenario, fmi_version))
    # the folder relative to the tree's root (the command writes the tree in a staging folder first)
    return {"model": case.model, "fmi_version": tree(fmi_version)[0], "folder": str(folder.relative_to(out)),
            "rows": len(result), "in_bytes": in_size, "ref_bytes": ref_size}


def verify_case(out: str | Path, model: str, fmi_version: int = 2) -> tuple[np.ndarray, list[str]]:
    """Re-simulates a model from its folder's files (FMU, _in.csv, _ref.opt) with fmpy and
    compares with _ref.csv. Returns the result and the problems (empty: it reproduces)."""
    folder = model_folder(out, model, fmi_version)
    reference = read_csv(folder / f"{model}_ref.csv")
    inputs = read_csv(folder / f"{model}_in.csv")
    opt = read_opt(folder / f"{model}_ref.opt")
    names = [n for n in reference.dtype.names if n != "time"]
    result = simulate_reference(folder / f"{model}.fmu", inputs, names, opt)
    return result, compare(result, reference, names)


def write_crosscheck(out: str | Path, fmu_paths: Mapping[str, Path], log=print, fmi_version: int = 2) -> list[dict]:
    """All three models of one FMI version (fmu_paths: the FMUs of that version): exporter
    folders, then the FMPy import results (passed/failed)."""
    _check_versions(fmu_paths, fmi_version)
    scenarios = loop_scenarios(fmu_paths)
    recorded = record_inputs(fmu_paths, scenarios)
    summaries = []
    for model, case in CASES.items():
        summary = write_case(out, fmu_paths[model], recorded[model], case, scenario=scenarios[model],
                             fmi_version=fmi_version)
        result, problems = verify_case(out, model, fmi_version)
        res = result_folder(out, model, fmi_version)
        if res.exists():
            shutil.rmtree(res)
        res.mkdir(parents=True)
        write_csv(result, res / f"{model}_out.csv", list(result.dtype.names))
        (res / ("failed" if problems else "passed")).write_text("")
        (res / "ReadMe.md").write_text(
            f"# {model} imported with FMPy {fmpy_version()}\n\n"
            f"`{model}_out.csv`: `fmpy.simulate_fmu` with `{model}_in.csv` as input, StartTime/StopTime/StepSize/RelTol from "
            f"`{model}_ref.opt`, compared with `{model}_ref.csv` (relative tolerance {CHECK_RTOL:g}, absolute "
            f"{CHECK_ATOL_FRACTION:g} x max(1, max |reference|)): "
            + ("passed.\n" if not problems else "failed:\n\n" + "\n".join(f"- {p}" for p in problems) + "\n"))
        summary["passed"] = not problems
        summary["problems"] = problems
        summaries.append(summary)
        log(f"FMI {summary['fmi_version']} {model}: {'passed' if not problems else 'FAILED'}  {summary['folder']}  "
            f"(in {summary['in_bytes']} B, ref {summary['ref_bytes']} B, {summary['rows']} rows)")
    return summaries


def _check_versions(fmu_paths: Mapping[str, Path], fmi_version: int) -> None:
    """Each FMU is of the tree's FMI version: an FMI 2.0 FMU in the 3.0 tree (or back) would
    be a cross-check entry that lies about what it is."""
    from fmpy import read_model_description
    version = tree(fmi_version)[0]
    for model in CASES:
        found = read_model_description(str(fmu_paths[model]), validate=False).fmiVersion
        if not found.startswith(version[0]):
            raise CrossCheckError(f"{fmu_paths[model]} is an FMI {found} FMU, not FMI {version}")


# --- command line -------------------------------------------------------------------------------

def cmd_crosscheck(args) -> int:
    from l1_pneumatic_cosim.recording import StagedFolder

    summaries = []
    with StagedFolder(args.out) as stage:    # a bad --out is found before the FMUs are built
        for fmi_version in (args.fmi,) if args.fmi else tuple(TREES):
            paths = fmu_store.ensure_fmus([PLANT, L1, PID], args.fmu_dir, build=not args.no_build,
                                          log=lambda m: print(m, file=sys.stderr), fmi_version=fmi_version)
            summaries += write_crosscheck(stage, paths, fmi_version=fmi_version)
        (stage / "crosscheck-summary.json").write_text(json.dumps(summaries, indent=2) + "\n")
    return 0 if all(s["passed"] for s in summaries) else 1


def add_parser(subparsers, parents) -> None:
    p = subparsers.add_parser("crosscheck", help="FMI cross-check files (_in.csv, _ref.csv, _ref.opt) for the FMUs",
                              parents=parents)
    p.add_argument("--out", required=True,
                   help="output folder (gets fmus/2.0/cs/linux64/..., fmus/3.0/cs/x86_64-linux/... and results/...)")
    p.add_argument("--fmi", type=int, choices=tuple(TREES), default=None,
                   help="write the tree of this FMI version only (default: both, 2.0 and 3.0)")
    p.set_defaults(func=cmd_crosscheck)
