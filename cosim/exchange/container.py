"""The closed loop as one FMU: plant and controller inside an FMI 2.0 co-simulation container.

    python -m l1_pneumatic_cosim container --out DIR [--controller l1|pid]   ->  DIR/L1PneumaticLoop.fmu
                                                                      (PIDPneumaticLoop.fmu)

Built with fmpy's container (fmpy.container_fmu, FMPy >= 0.3.26: a prebuilt FMI 2.0 / 3.0
binary that loads the nested FMUs from resources/ and runs them by resources/container.json),
not with code of this project. The container's interface:

    inputs   y_ref, y_ref_d, y_ref_dd, y_ref_ddd (-> controller; the PID takes y_ref, y_ref_d),
             F_ext (-> plant)
    outputs  y (plant.y), u (controller.u), and v, a, p_P, p_N (the plant's other outputs)

and inside it the connections of l1_pneumatic_cosim.loop.default_connections in the loop's sensing, as on
the master: by default bench sensing (the plant's sensors and the controller's `sensing` = 1
bound, v and a not connected: the controller estimates them; exact: v and a connected). Its
fixed internal step is the loop's 1 ms: a host steps it at 1 ms (or a multiple).

Step semantics (measured in tests/test_interop_container.py, explained in docs/toolchains.md,
"Step semantics"): inside fmi2DoStep the container steps every component, then
copies the connections, so it is a Jacobi master: an output with direct feedthrough reaches its
consumer with the inputs of the previous point (the PID's u: one step of delay; the plant's a
from F_ext). Against l1_pneumatic_cosim.master (ordered) the L1 loop without the perturbation is equal up to
rounding, and in bench sensing with it too (a is not connected); the others differ by a
first-order amount in the step, like libcosim and ecos (cosim/exchange/importers.py).
"""
from __future__ import annotations

import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.fmu import store as fmu_store
from l1_pneumatic_cosim.loop import (CONTROLLER, EXTERNAL_SIGNALS, PLANT, PLANT_OUTPUTS, Scenario, controller_spec,
                        default_connections)
from l1_pneumatic_cosim.loop.closed_loop import sensing_parameters
from l1_pneumatic_cosim.loop.controllers import refuses_sensing
from l1_pneumatic_cosim.loop.sensing import SENSINGS
from l1_pneumatic_cosim.recording import float_table

NAMES = {"l1": "L1PneumaticLoop", "pid": "PIDPneumaticLoop"}
#: container output -> the component variable it shows
OUTPUTS = {"y": f"{PLANT}.y", "u": f"{CONTROLLER}.u",
           **{n: f"{PLANT}.{n}" for n in PLANT_OUTPUTS if n != "y"}}
STEP = Scenario().step


class ContainerError(CosimError, ValueError):
    """The container cannot be built; one line."""


def _require_fmpy_container():
    try:
        from fmpy.container_fmu import Configuration  # noqa: F401
        from fmpy.container_fmu.cli import create_container_fmu  # noqa: F401
    except ImportError as e:
        import fmpy
        raise ContainerError(f"fmpy {fmpy.__version__} has no fmpy.container_fmu (FMPy >= 0.3.26 has): {e}") from e


@dataclass(frozen=True)
class _Parts:
    """The two FMUs going into the container: role -> path, model description, variables by
    name, fmpy container component."""
    paths: dict
    descriptions: dict
    variables: dict
    components: dict

    def variable(self, ref: str):
        """The component variable "role.name"."""
        role, name = ref.split(".")
        return self.components[role], self.variables[role][name]


def build_container(plant_fmu, controller_fmu, out: str | Path, controller: str = "l1",
                    parameters: Mapping[str, object] | None = None, step: float = STEP,
                    sensing: str | None = None) -> Path:
    """Writes out/<name>.fmu, the loop plant + controller as one FMI 2.0 co-simulation FMU, and
    returns its path. parameters: "plant.x" / "controller.x" -> value, bound in the container as
    the nested FMUs' start values (on top of the sensing's and the controller preset's).
    sensing: l1_pneumatic_cosim.loop.sensing's name (default: the Scenario's, bench); a controller whose
    `sensing` ends up 1 gets no v and a, as on the master."""
    _require_fmpy_container()
    from fmpy.container_fmu.config import Configuration

    if controller not in NAMES:
        raise ContainerError(f"unknown controller {controller!r}; choose from {', '.join(NAMES)}")
    spec = controller_spec(controller)
    parts = _read_parts({PLANT: Path(plant_fmu), CONTROLLER: Path(controller_fmu)}, controller, spec.model)
    sensing_name = Scenario().sensing if sensing is None else sensing
    bound = {**sensing_parameters(sensing_name),
             **{f"{CONTROLLER}.{k}": v for k, v in spec.parameters.items()}, **(parameters or {})}
    wiring = default_connections(parts.variables[CONTROLLER],
                                 bench_sensing=_bench_sensing(parts, bound, controller, sensing_name))
    md = _description(NAMES[controller], spec.model, parts.descriptions, step)
    mappings = {**_external_inputs(md, wiring, parts), **_outputs(md, parts), **_parameters(md, bound, parts)}
    # what the master refuses before a run (a parameter the L1 variant ignores, variant 6 off bench sensing)
    from l1_pneumatic_cosim.loop.request import check_set_parameters
    from l1_pneumatic_cosim.master import FMUDescription
    check_set_parameters(spec, FMUDescription(CONTROLLER, parts.paths[CONTROLLER]), Scenario(sensing=sensing_name),
                         [(ref, v) for ref, v in (parameters or {}).items()])
    config = Configuration(parallelDoStep=False, modelDescription=md, components=list(parts.components.values()),
                           connections=_connections(wiring, parts), variableMappings=mappings)
    return _write(config, Path(out), md.modelName)


def _read_parts(paths: dict[str, Path], controller: str, controller_model: str) -> _Parts:
    """The two FMUs, checked to be FMI 2.0 co-simulation FMUs and the controller the preset's model."""
    from fmpy import read_model_description
    from fmpy.container_fmu.config import Component

    for role, path in paths.items():
        if not path.is_file():
            raise ContainerError(f"{role}: FMU not found: {path}")
    mds = {role: read_model_description(str(p)) for role, p in paths.items()}
    for role, md in mds.items():
        if md.fmiMajorVersion != 2 or md.coSimulation is None:
            raise ContainerError(f"{role}: {paths[role].name} is not an FMI 2.0 co-simulation FMU")
    if mds[CONTROLLER].modelName != controller_model:
        raise ContainerError(f"controller preset {controller!r} runs {controller_model}, not {mds[CONTROLLER].modelName}")
    return _Parts(paths=paths, descriptions=mds,
                  variables={role: {v.name: v for v in md.modelVariables} for role, md in mds.items()},
                  components={role: Component(name=role, filename=paths[role], modelDescription=mds[role])
                              for role in paths})


def _bench_sensing(parts: _Parts, bound: Mapping[str, object], controller: str, sensing_name: str) -> bool:
    """Whether the controller's `sensing` ends up 1 (bench: no v and a to connect); an L1 variant
    that needs bench sensing refused in exact sensing, since the container cannot bind it."""
    ctrl = parts.variables[CONTROLLER]
    mode = bound.get(f"{CONTROLLER}.sensing", ctrl["sensing"].start if "sensing" in ctrl else 0)
    variant = ctrl.get("variant")
    if variant is not None and refuses_sensing(variant.start, mode):
        raise ContainerError(f"{controller} in {sensing_name} sensing: the container cannot bind the L1 variant (an "
                             f"Enumeration) and the FMU's default, variant {variant.start}, needs bench sensing; "
                             "for the L1 law on exact states use `cosim ssp --sensing exact` or the master "
                             "(`cosim run --sensing exact --controller l1-v5`)")
    return int(float(mode)) == 1


def _description(name: str, controller_model: str, descriptions: Mapping[str, object], step: float):
    """The container's model description, its first variable time (fmpy numbers the container's
    variables from 0 in modelDescription order, its binary takes value reference k as variable
    k - 1 of container.json, 0 being time in FMI 3.0: so time is mapped to nothing)."""
    from fmpy.model_description import CoSimulation, DefaultExperiment, ModelDescription, ModelVariable
    md = ModelDescription(fmiVersion="2.0", modelName=name, instantiationToken=_token(descriptions, name),
                          description=f"electropneumatic actuator under the {controller_model}: "
                                      "the closed loop of docs/model.md section 4 as one FMU (fmpy container)",
                          generationTool="l1-pneumatic-cosim (cosim/exchange/container.py) with fmpy.container_fmu",
                          coSimulation=CoSimulation(modelIdentifier="container_fmu", fixedInternalStepSize=step),
                          defaultExperiment=DefaultExperiment(startTime="0", stopTime="15", stepSize=repr(step)))
    md.modelVariables.append(ModelVariable(type="Real", variability="continuous", causality="independent",
                                           name="time", description="simulation time"))
    return md


def _external_inputs(md, wiring, parts: _Parts) -> dict:
    """An input of the container for each external signal the loop connects, mapped to its consumers."""
    from fmpy.model_description import ModelVariable
    mappings = {}
    for signal in EXTERNAL_SIGNALS:
        targets = [dst for src, dst in wiring if src == signal]
        if not targets:
            continue
        var = ModelVariable(type="Real", variability="continuous", causality="input", name=signal, start="0.0",
                            description=f"external signal -> {', '.join(targets)}")
        md.modelVariables.append(var)
        mappings[var] = [parts.variable(t) for t in targets]
    return mappings


def _outputs(md, parts: _Parts) -> dict:
    """The container's outputs (OUTPUTS), each showing one component variable."""
    from fmpy.model_description import ModelVariable, Unknown
    mappings = {}
    for out_name, ref in OUTPUTS.items():
        component, src = parts.variable(ref)
        var = ModelVariable(type="Real", variability="continuous", causality="output", name=out_name,
                            description=f"{ref}" + (f" [{src.unit}]" if src.unit else ""))
        md.modelVariables.append(var)
        md.outputs.append(Unknown(variable=var))         # no dependencies listed: on every input
        md.initialUnknowns.append(Unknown(variable=var))
        mappings[var] = [(component, src)]
    return mappings


def _parameters(md, bound: Mapping[str, object], parts: _Parts) -> dict:
    """A parameter of the container for each bound "role.name", its value the nested FMU's start value."""
    from fmpy.model_description import ModelVariable
    mappings = {}
    for ref, value in bound.items():
        role, _, inner = ref.partition(".")
        if role not in parts.variables or inner not in parts.variables[role] \
                or parts.variables[role][inner].causality != "parameter":
            raise ContainerError(f"{ref!r} names no parameter of the plant or the controller")
        component, src = parts.variable(ref)
        if src.type == "Enumeration":     # it would need its type definition in the container's description
            raise ContainerError(f"{ref!r} is an Enumeration, which the container cannot bind (fmpy's container "
                                 "writes no type definition for it): the FMU's default runs")
        var = ModelVariable(type=src.type, variability=src.variability, causality="parameter", initial="exact",
                            name=ref, start=str(value), description=src.description)
        md.modelVariables.append(var)
        mappings[var] = [(component, src)]
    return mappings


def _connections(wiring, parts: _Parts) -> list:
    """The loop's connections between the two components (external signals are the inputs').

    fmpy 0.3.32 writes a connection's type as the component variable's ("Real" for FMI 2.0),
    which its container binary rejects ("unknown variant `Real`, expected one of `Float32`,
    `Float64`, ..."): the connectors are passed as Float64 views of the variables."""
    import attrs
    from fmpy.container_fmu.config import Connection

    def float64(v):
        return attrs.evolve(v, type="Float64") if v.type == "Real" else v

    connections = []
    for src, dst in wiring:
        if src in EXTERNAL_SIGNALS:
            continue
        (start, start_var), (end, end_var) = parts.variable(src), parts.variable(dst)
        connections.append(Connection(startElement=start, startConnectors=[float64(start_var)],
                                      endElement=end, endConnectors=[float64(end_var)]))
    return connections


def _write(config, out: Path, name: str) -> Path:
    """out/<name>.fmu from fmpy's container writer, written whole or not at all."""
    from fmpy.container_fmu.cli import create_container_fmu
    out.mkdir(parents=True, exist_ok=True)
    target = out / f"{name}.fmu"
    with tempfile.TemporaryDirectory(prefix="cosim-container-") as tmp:
        partial = Path(tmp) / f"{name}.fmu"
        (Path(tmp) / "unzipped").mkdir()          # fmpy empties it first
        create_container_fmu(config, Path(tmp) / "unzipped", Path(tmp) / "fmpy.fmu")
        _repack(Path(tmp) / "fmpy.fmu", partial)
        partial.replace(target)                    # whole or not at all
    return target


def _repack(src: Path, dst: Path) -> None:
    """The FMU fmpy wrote, without the stray entries its archiving leaves in the zip (fmpy
    0.3.32 zips the folder it writes the archive into: an empty "Container.zip" and the
    folder entries)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        if zin.testzip() is not None:
            raise ContainerError(f"fmpy wrote a corrupt {src.name}")
        for info in zin.infolist():
            if info.is_dir() or info.filename == "Container.zip":
                continue
            zout.writestr(info.filename, zin.read(info))


def _token(descriptions: Mapping[str, object], name: str) -> str:
    """The container's GUID: a hash of its name and of the nested FMUs' GUIDs (changes with them);
    descriptions: role -> fmpy model description, in the components' order."""
    import hashlib
    text = name + "".join(md.guid for md in descriptions.values())
    h = hashlib.sha256(text.encode()).hexdigest()
    return "{" + f"{h[:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}" + "}"


def simulate(container: str | Path, scenario: Scenario):
    """fmpy.simulate_fmu of the container over the scenario at its step, with the scenario's
    signals at every communication point as input; returns fmpy's result (time, y, u, ...)."""
    from fmpy import read_model_description, simulate_fmu

    md = read_model_description(str(container))
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    times = scenario.times()
    sig = scenario.sampled(times)
    table = float_table({"time": times, **{n: sig[n] for n in inputs}})
    return simulate_fmu(str(container), start_time=scenario.start, stop_time=scenario.stop,
                        output_interval=scenario.step, input=table, output=list(OUTPUTS))


# --- command line ---------------------------------------------------------------------------------

def cmd_container(args) -> int:
    spec = controller_spec(args.controller)
    from l1_pneumatic_cosim.recording import StagedFolder

    with StagedFolder(args.out) as stage:    # a bad --out is found before the FMUs are built
        paths = fmu_store.ensure_fmus([fmu_store.PLANT, spec.model], args.fmu_dir, build=not args.no_build,
                                      log=lambda m: print(m, file=sys.stderr))
        built = build_container(paths[fmu_store.PLANT], paths[spec.model], stage, args.controller,
                                sensing=args.sensing)
        path = Path(args.out) / Path(built).relative_to(stage)
    print(f"wrote {path}")
    return 0


def add_parser(subparsers, parents) -> None:
    p = subparsers.add_parser("container", parents=parents,
                              help="the closed loop (plant + controller) as one FMI 2.0 FMU, built with fmpy's container")
    p.add_argument("--out", required=True, help="output folder (writes L1PneumaticLoop.fmu or PIDPneumaticLoop.fmu)")
    p.add_argument("--controller", choices=sorted(NAMES), default="l1", help="the controller inside (default: l1)")
    p.add_argument("--sensing", choices=tuple(SENSINGS), default=Scenario().sensing,
                   help=f"what the controller measures (default {Scenario().sensing}; exact: the plant's v and a, for "
                        "the pid only, since the container cannot bind the L1 variant and its default, variant 6, "
                        "needs bench sensing)")
    p.set_defaults(func=cmd_container)
