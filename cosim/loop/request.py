"""One resolved run request: everything that decides what a closed-loop run computes, built
once (from the command line or the API) and handed down, so that nothing is read twice and
every output can say how it was made.

`resolve_request` checks the request (preset, interface, size), finds the FMUs and reads their
model descriptions once; `RunRequest.to_dict` is what metrics.json records under "request",
and `request_from_dict` turns it back into a request that repeats the run bit for bit
(`cosim run --replay metrics.json`).
"""
from __future__ import annotations

import dataclasses
import math
import os
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.fmu import store as fmu_store
from l1_pneumatic_cosim.loop.controllers import L1_MODEL, ControllerSpec, check_used, controller_spec, refuses_sensing
from l1_pneumatic_cosim.loop.scenario import EXTERNAL_SIGNALS, Scenario
from l1_pneumatic_cosim.loop.sensing import sensing as sensing_of
from l1_pneumatic_cosim.loop.wiring import CONTROLLER, PLANT, PLANT_OUTPUTS
from l1_pneumatic_cosim.recording import project_version

PLANT_INTERFACES = ("cs", "me")
FMI_VERSIONS = (2, 3)
#: bytes per recorded value and step: the master's row, its copy in the tidy result, the metrics' slices
BYTES_PER_VALUE = 8 * 3


@dataclass(frozen=True)
class FMURecord:
    """One FMU of a run: its role, model name, file and GUID (FMI 3.0: instantiation token)."""
    role: str
    model: str
    path: str
    guid: str


@dataclass(frozen=True)
class RunRequest:
    """What one closed-loop run is: the controller preset (key) and every parameter override
    ("role.name" -> value, as given: text from the command line is converted by the FMU), the
    scenario (trajectory, perturbation, time grid, events, ...), the FMI version, the plant's
    interface ("cs", or "me": Model Exchange integrated by the master at me_tolerance), the FMUs and
    the version of this package. Build it with resolve_request."""
    controller: str
    scenario: Scenario
    overrides: tuple[tuple[str, object], ...] = ()
    fmi_version: int = 2
    plant_interface: str = "cs"
    me_tolerance: float = 1e-10
    fmus: tuple[FMURecord, ...] = ()
    version: str = ""
    #: role -> l1_pneumatic_cosim.master.FMUDescription, read once by resolve_request (not recorded)
    descriptions: Mapping[str, object] = field(default_factory=dict, compare=False, repr=False)

    @property
    def spec(self) -> ControllerSpec:
        return controller_spec(self.controller)

    @property
    def overrides_dict(self) -> dict[str, object]:
        return dict(self.overrides)

    def fmu(self, role: str) -> FMURecord:
        return next(f for f in self.fmus if f.role == role)

    def controller_parameter(self, name: str):
        """A controller parameter's value in this run: the override, else the preset's, else the FMU's default."""
        desc = self.descriptions[CONTROLLER]
        value = self.overrides_dict.get(f"{CONTROLLER}.{name}", self.spec.parameters.get(name))
        if value is None:
            return desc.defaults().get(name)
        return desc.convert(name, value) if isinstance(value, str) else value

    def to_dict(self) -> dict:
        """The request as JSON data (metrics.json "request"); request_from_dict reads it back."""
        return {"controller": self.controller, "scenario": dataclasses.asdict(self.scenario),
                "overrides": dict(self.overrides), "fmi_version": self.fmi_version,
                "plant_interface": self.plant_interface, "me_tolerance": self.me_tolerance,
                "fmus": {f.role: {"model": f.model, "path": f.path, "guid": f.guid} for f in self.fmus},
                "version": self.version}

    def settings(self, time_grid: bool = True, changes: bool = True) -> list[str]:
        """What differs from a default run besides controller and trajectory, one item each:
        the scenario's fields (any of them; time_grid=False: not start, stop, step), --set and
        --at (changes=False: not these, which the run's label names), the FMI version, the
        plant's interface."""
        default = Scenario(trajectory=self.scenario.trajectory)
        skip = {"events"} | (set() if time_grid else {"start", "stop", "step"})
        items = []
        for f in dataclasses.fields(Scenario):
            value = getattr(self.scenario, f.name)
            if f.name not in skip and value != getattr(default, f.name):
                items.append(f"{f.name}={_text(value)}")
        if changes:
            items += [f"{ref}={_text(v)}" for ref, v in self.overrides]
            items += [f"at {_text(t)} s {ref}={_text(v)}" for t, ref, v in self.scenario.events]
        if self.fmi_version != 2:
            items.append(f"FMI {self.fmi_version}.0")
        if self.plant_interface == "me":
            items.append(f"plant ME (rtol {self.me_tolerance:g})")
        return items

    def subtitle(self) -> str:
        """One line for a figure: the version, the run's time grid and settings() (or "defaults")."""
        sc = self.scenario
        return (f"cosim {self.version}, FMI {self.fmi_version}.0, step {sc.step:g} s, t {sc.start:g}-{sc.stop:g} s; "
                + (", ".join(self.settings(time_grid=False)) or "no other setting changed"))

    def header(self, fmus=None) -> list[str]:
        """Markdown lines for a report: how its runs were made, with the FMUs and their GUIDs
        (fmus: FMURecords of all the report's runs; default: this run's)."""
        sc = self.scenario
        fmus = ", ".join(f"`{f.model}` {f.guid}" for f in dict.fromkeys(fmus or self.fmus))
        return [f"Made by cosim {self.version}: FMI {self.fmi_version}.0, plant as "
                f"{'Model Exchange (integrated by the master, rtol ' + format(self.me_tolerance, 'g') + ')' if self.plant_interface == 'me' else 'Co-Simulation'}, "
                f"communication step {sc.step:g} s, t from {sc.start:g} to {sc.stop:g} s, F_ext "
                f"{'with its time derivative' if sc.input_derivatives else 'held over each step'}; settings: "
                f"{', '.join(self.settings()) or 'the defaults'}. FMUs: {fmus}."]


def _text(value) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (tuple, list)):
        return "(" + ", ".join(_text(v) for v in value) + ")"
    return str(value)


def _normal_overrides(overrides) -> tuple[tuple[str, object], ...]:
    if not overrides:
        return ()
    items = list(overrides.items()) if isinstance(overrides, Mapping) else [tuple(p) for p in overrides]
    seen = set()
    for ref, _ in items:
        if ref in seen:
            raise CosimError(f"{ref} is set twice")
        seen.add(ref)
    return tuple((str(ref), value) for ref, value in items)


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux: MemAvailable), None if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _size(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000
    return f"{n:.3g} PB"


def check_size(scenario: Scenario, n_columns: int, available: int | None = None) -> int:
    """The bytes a run of `scenario` recording n_columns values per step needs; CosimError when
    that is more than the memory available (refused before anything runs)."""
    steps = (scenario.stop - scenario.start) / scenario.step
    need = (steps + 1) * n_columns * BYTES_PER_VALUE
    available = available_memory() if available is None else available
    if available is not None and not (need <= available):
        raise CosimError(f"the run is too large: {steps:.4g} steps ({scenario.stop:g} s at {scenario.step:g} s) x "
                         f"{n_columns} recorded values need about {_size(need)}, {_size(available)} of memory "
                         f"is available; shorten the stop time or lengthen the step")
    return int(need) if math.isfinite(need) else need


def check_run_size(spec: ControllerSpec, scenario: Scenario, record=(), available: int | None = None) -> int:
    """check_size for a run of the preset `spec`: every recorded value is bounded by the
    external signals, the plant outputs, u, the preset's diagnostics and `record` (+ time)."""
    return check_size(scenario, len(EXTERNAL_SIGNALS) + len(recorded_columns(spec, spec.diagnostics, record)) + 1,
                      available)


def recorded_columns(spec: ControllerSpec, controller_variables, record=()) -> list[str]:
    """What the master records for a preset: the plant outputs, u, the diagnostics the FMU has, `record`."""
    rec = [f"{PLANT}.{n}" for n in PLANT_OUTPUTS] + [f"{CONTROLLER}.u"]
    rec += [f"{CONTROLLER}.{n}" for n in spec.diagnostics if n in controller_variables]
    return rec + [r for r in record if r not in rec]


def resolve_request(controller: str = "l1", scenario: Scenario | None = None, *,
                    overrides: Mapping[str, object] | None = None, fmu_dir=None, build: bool = True,
                    fmu_paths: Mapping[str, object] | None = None, log=None, fmi_version: int = 2,
                    plant_interface: str = "cs", me_tolerance: float = 1e-10, record=()) -> RunRequest:
    """The checked request of one run (arguments as run_closed_loop's). The FMUs come from
    fmu_paths ({model name: path}) if given, else from the FMU folder (built there on first use
    unless build=False); their model descriptions are read here, once. Refuses an unknown
    preset or interface, a duplicate override and a run too large for the memory, before any
    FMU is built or run."""
    from l1_pneumatic_cosim.master import FMUDescription   # loads fmpy: only when a run is being set up
    spec = controller_spec(controller)
    scenario = scenario or Scenario()
    if plant_interface not in PLANT_INTERFACES:
        raise CosimError(f"unknown plant interface {plant_interface!r}; choose from {', '.join(PLANT_INTERFACES)}")
    if fmi_version not in FMI_VERSIONS:
        raise CosimError(f"unknown FMI version {fmi_version!r}; choose from {', '.join(map(str, FMI_VERSIONS))}")
    if plant_interface == "me" and sensing_of(scenario.sensing).plant:
        raise CosimError(f"--sensing {scenario.sensing} puts a bench's sensors (resolution, noise) on the plant's outputs, "
                         "which its Model Exchange interface does not model: use the co-simulation plant, or "
                         "--sensing exact with an exact-state preset (e.g. --controller l1-v5)")
    pairs = _normal_overrides(overrides)
    check_run_size(spec, scenario, record)       # before the build
    paths = dict(fmu_paths) if fmu_paths else fmu_store.ensure_fmus([fmu_store.PLANT, spec.model], fmu_dir, build=build,
                                                                    log=log, fmi_version=fmi_version)
    for model in (fmu_store.PLANT, spec.model):
        if model not in paths:
            raise CosimError(f"fmu_paths has no {model}")
    descriptions = {PLANT: FMUDescription(PLANT, paths[fmu_store.PLANT]),
                    CONTROLLER: FMUDescription(CONTROLLER, paths[spec.model])}
    check_set_parameters(spec, descriptions[CONTROLLER], scenario, pairs)
    fmus = tuple(FMURecord(role, d.model_name, str(Path(d.path).resolve()), str(d.md.guid))
                 for role, d in descriptions.items())
    return RunRequest(controller, scenario, pairs, fmi_version, plant_interface, float(me_tolerance), fmus,
                      project_version(), descriptions)


def check_set_parameters(spec: ControllerSpec, controller, scenario: Scenario, overrides) -> None:
    """CosimError if an override sets a controller parameter that the run's controller ignores
    (an L1 variant's, as its model.toml declares): the FMU's defaults, the sensing's mode, the
    preset's and the overrides' values decide the variant."""
    mine = {ref: v for ref, v in overrides if ref.startswith(f"{CONTROLLER}.")}
    values = {**controller.defaults(), "sensing": sensing_of(scenario.sensing).controller_mode, **spec.parameters,
              **{ref.split(".", 1)[1]: controller.convert(ref.split(".", 1)[1], v) for ref, v in mine.items()}}
    check_used(spec, mine, values)
    variant = int(float(values.get("variant", -1)))
    if spec.model == L1_MODEL and refuses_sensing(variant, values["sensing"]):
        given = ("--set controller.sensing" if f"{CONTROLLER}.sensing" in mine
                 else f"--sensing {scenario.sensing}")
        raise CosimError(f"{spec.key}: variant {variant} (bench_adaptive) measures what a bench measures and needs bench "
                         f"sensing, which {given} takes away; for exact v and a take an exact-state preset, e.g. "
                         "--sensing exact --controller l1-v5")


def _restore(kind, value):
    """JSON data back to the type of a dataclass field: lists become tuples, dicts the dataclass."""
    origin = typing.get_origin(kind)
    if dataclasses.is_dataclass(kind) and isinstance(value, dict):
        hints = typing.get_type_hints(kind)
        return kind(**{k: _restore(hints.get(k), v) for k, v in value.items()})
    if isinstance(value, list):
        args = typing.get_args(kind) if origin is tuple else ()
        inner = args[0] if len(args) == 2 and args[1] is Ellipsis else None
        return tuple(_restore(inner if inner is not None else (args[i] if i < len(args) else None), v)
                     for i, v in enumerate(value))
    return value


def scenario_from_dict(data: Mapping) -> Scenario:
    """The Scenario that dataclasses.asdict gave `data` (every field, whatever they are)."""
    names = {f.name for f in dataclasses.fields(Scenario)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise CosimError(f"the recorded scenario has fields this version does not know: {', '.join(unknown)}")
    hints = typing.get_type_hints(Scenario)
    return Scenario(**{k: _restore(hints.get(k), v) for k, v in data.items()})


def request_from_dict(data: Mapping, *, fmu_dir=None, build: bool = True, log=None) -> RunRequest:
    """The request that to_dict recorded, resolved again. Its FMUs are the recorded files if
    they are still there, else those of the FMU folder; either way their GUIDs must be the
    recorded ones (CosimError otherwise)."""
    try:
        controller, fmus = data["controller"], data["fmus"]
        scenario = scenario_from_dict(data["scenario"])
        recorded = {rec["model"]: (rec["path"], rec["guid"]) for rec in fmus.values()}
        options = dict(overrides=data.get("overrides") or {}, fmi_version=int(data.get("fmi_version", 2)),
                       plant_interface=data.get("plant_interface", "cs"),
                       me_tolerance=float(data.get("me_tolerance", 1e-10)))
    except (KeyError, TypeError, AttributeError) as e:
        raise CosimError(f"not a recorded run request (missing or malformed {e})") from None
    if all(Path(path).is_file() for path, _ in recorded.values()):
        request = resolve_request(controller, scenario, fmu_paths={m: p for m, (p, _) in recorded.items()}, **options)
    else:
        request = resolve_request(controller, scenario, fmu_dir=fmu_dir, build=build, log=log, **options)
    for f in request.fmus:
        want = recorded.get(f.model, (None, None))[1]
        if want != f.guid:
            raise CosimError(f"{f.path} has GUID {f.guid}, the recorded run used {want}: "
                             f"its interface changed, the run cannot be repeated")
    return request
