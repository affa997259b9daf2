"""The closed loop of docs/model.md section 4 (plant + L1 fuzzy controller) as an SSP 1.0 package.

    python -m l1_pneumatic_cosim ssp --out DIR        ->  DIR/L1PneumaticLoop.ssp

The .ssp is a zip with

    SystemStructure.ssd               SSP 1.0 (namespace .../SSP1/SystemStructureDescription,
                                      version="1.0"), valid against the SSP 1.0 schemas
    resources/PneumaticActuator.fmu   component "plant"
    resources/L1FuzzyController.fmu   component "controller"

The system "loop" has one input connector per external signal (y_ref, y_ref_d, y_ref_dd,
y_ref_ddd, F_ext: a tool feeds them, e.g. OMSimulator with oms_setReal between steps, see
cosim/tools/omsimulator.py), the connections of the loop in the scenario's sensing (external ->
inputs, plant outputs -> controller inputs, controller.u -> plant.u: 9 in bench sensing, the
default, where the controller estimates v and a and gets y, p_P, p_N only; 11 in exact sensing)
and, on each component, one ParameterBinding with an inline ssv:ParameterSet holding every
parameter of the FMU: the FMU's default (its start value in modelDescription.xml) unless the
sensing sets it (the plant's sensors, the controller's `sensing`; l1_pneumatic_cosim.loop.sensing) or the
paper gives the value (PAPER_PARAMETERS; docs/model.md section 2 table). In bench sensing the
gains tuned for it (l1_pneumatic_cosim.loop.controllers.BENCH_GAINS: lambda 12, not the paper's 2.5, which
belongs to the exact-state law) stay the FMU's. So the default package is the master's default
loop, Scenario() with the controller preset "l1". Values are written with repr() so that they
read back bit-exactly. No units are written
(the connectors carry ssc:Real only): the FMUs define the units, and the connections join
variables of identical units, so no tool has a conversion to make.

The SSD carries DefaultExperiment 0..15 s and, as the SSP 1.0 way for vendor data,
org.openmodelica annotations: on the system OMSimulator's fixed-step master at 1 ms (OMSimulator
reads its master and step size from there), on DefaultExperiment its result-file settings
(without them OMSimulator warns about "deprecated content"); other tools ignore both.

The signals and the wiring are l1_pneumatic_cosim.loop's (Scenario.signals, default_connections).
"""
from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Callable, Mapping

import numpy as np
from fmpy import read_model_description

from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.fmu import store as fmu_store
from l1_pneumatic_cosim.loop import EXTERNAL_SIGNALS, PLANT_OUTPUTS, REFERENCE_SIGNALS, Scenario, default_connections
from l1_pneumatic_cosim.loop.closed_loop import parameters_by_role, sensing_parameters as _sensing_parameters
from l1_pneumatic_cosim.loop.controllers import (BENCH_GAINS, controller_spec, l1_unused_parameters,
                                                 refuses_sensing)
from l1_pneumatic_cosim.loop.paper_values import PAPER_L1_PARAMETERS
from l1_pneumatic_cosim.loop.sensing import SENSINGS
from l1_pneumatic_cosim.loop.sensing import sensing as sensing_of

SSD_VERSION = "1.0"
NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}
OMS_NS = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"

SSP_NAME = "L1PneumaticLoop"          # the SSD's name and the .ssp file name
SYSTEM_NAME = "loop"                  # the top-level system
COMPONENTS = {"plant": fmu_store.PLANT, "controller": fmu_store.L1}   # name -> model

#: the scenario the package's DefaultExperiment, step and sensing describe (the paper's, 0.2 pi;
#: the default sensing, bench)
SCENARIO = Scenario()
STEP = SCENARIO.step
START, STOP = SCENARIO.start, SCENARIO.stop
SENSING = SCENARIO.sensing

EXTERNAL_INPUTS = EXTERNAL_SIGNALS
MEASUREMENTS = PLANT_OUTPUTS


def connections(bench: bool) -> tuple[tuple[str, str], ...]:
    """(source, target) of the loop: "element.connector" or a system connector name (an
    external input); bench: the controller in bench sensing (no v and a)."""
    return tuple(default_connections((*REFERENCE_SIGNALS, *PLANT_OUTPUTS), bench_sensing=bench))


def sensing_parameters(name: str = SENSING) -> dict[str, dict[str, object]]:
    """component -> {parameter: value} that sensing `name` binds (the plant's sensors, the
    controller's `sensing`)."""
    return parameters_by_role(_sensing_parameters(name))


#: the preset whose parameters `ssp --sensing exact` binds: the default variant 6 runs on bench sensing only
EXACT_PRESET = "l1-v5"


def preset_parameters(name: str = SENSING) -> dict[str, dict[str, object]]:
    """What the command line binds under sensing `name`: in exact sensing the exact-state preset's
    law (EXACT_PRESET: variant 5 with its gains), since the FMU's default (variant 6) needs bench
    sensing; in bench sensing nothing (the FMU's default is the loop)."""
    if sensing_of(name).controller_mode == 1:
        return {}
    return {"controller": dict(controller_spec(EXACT_PRESET).parameters)}


def paper_parameters(name: str = SENSING) -> dict[str, dict[str, float]]:
    """The values of the paper (docs/model.md section 2) that the SSP binds whatever the FMU's
    defaults are, under sensing `name`: in bench sensing without the gains tuned for it
    (BENCH_GAINS; the paper's lambda 2.5 is the exact-state law's). Gamma is not legible in the
    paper: the FMU default is bound. The plant's parameters are the FMU's defaults."""
    bench = sensing_of(name).controller_mode == 1
    return {"controller": {k: v for k, v in PAPER_L1_PARAMETERS.items() if not (bench and k in BENCH_GAINS)},
            "plant": {}}


#: the connections of the default package (bench sensing: 9, v and a unconnected)
CONNECTIONS: tuple[tuple[str, str], ...] = connections(sensing_of(SENSING).controller_mode == 1)
#: the paper's values the default package binds
PAPER_PARAMETERS: dict[str, dict[str, float]] = paper_parameters(SENSING)


class SSPError(CosimError, ValueError):
    """The SSP cannot be built (missing FMU, unknown parameter, ...); one line."""


def external_signals(scenario: Scenario | None = None) -> dict[str, Callable[[np.ndarray], np.ndarray]]:
    """The system's external inputs as vectorised functions of time (l1_pneumatic_cosim.loop.Scenario.signals)."""
    return (scenario or SCENARIO).signals()


def fmu_paths(fmu_dir: str | Path) -> dict[str, Path]:
    """Component name -> FMU path in fmu_dir (checked to exist)."""
    paths = {name: Path(fmu_dir) / f"{model}.fmu" for name, model in COMPONENTS.items()}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing:
        raise SSPError(f"FMU not found: {', '.join(missing)} (run `python -m l1_pneumatic_cosim build --fmu-dir {fmu_dir}`)")
    return paths


def _value_text(value, vtype: str) -> str:
    if vtype == "Real":
        return repr(float(value))
    if vtype == "Integer":
        return str(int(value))
    if vtype == "Boolean":
        return "true" if value in (True, 1, "1", "true") else "false"
    return str(value)


#: FMI variable type -> the SSP 1.0 parameter type (ssv:Real, ssv:Integer; FMI 2.0's Real and Integer are these)
SSV_TYPES = {"Float64": "Real", "Float32": "Real", "Int32": "Integer", "Int64": "Integer", "Int16": "Integer",
             "Int8": "Integer", "UInt32": "Integer", "UInt16": "Integer", "UInt8": "Integer",
             "Enumeration": "Integer"}   # an enumeration is bound by its item's value


def component_parameters(md, overrides: Mapping[str, object] | None = None) -> dict[str, tuple[str, object]]:
    """name -> (type, value) of every settable parameter of the FMU whose fmpy model description is
    md: its start value, replaced by overrides[name]. An override naming no parameter of the FMU is
    an SSPError."""
    params = {v.name: (SSV_TYPES.get(v.type, v.type), v.start) for v in md.modelVariables
              if v.causality == "parameter" and v.variability != "constant" and v.start is not None}
    for name, value in (overrides or {}).items():
        if name not in params:
            raise SSPError(f"{md.modelName} has no parameter {name!r}; parameters: {', '.join(params)}")
        params[name] = (params[name][0], value)
    return params


def _connectors(md) -> list[tuple[str, str]]:
    return [(v.name, v.causality) for v in md.modelVariables if v.causality in ("input", "output")]


def _split(ref: str) -> tuple[str | None, str]:
    element, sep, connector = ref.partition(".")
    return (element, connector) if sep else (None, ref)


def render_ssd(fmus: Mapping[str, str | Path], parameters: Mapping[str, Mapping[str, object]] | None = None,
               step: float = STEP, start: float = START, stop: float = STOP, sensing: str = SENSING) -> str:
    """The SystemStructure.ssd text. fmus: component name -> FMU path (for the connectors and the
    parameter defaults); parameters: component name -> {parameter: value} on top of the
    sensing's parameters and the paper's (paper_parameters). The connections are those of the
    controller's bound `sensing` (1: no v and a), as on the master."""
    from lxml import etree

    ssd, ssc = (f"{{{NS[p]}}}" for p in ("ssd", "ssc"))
    root = etree.Element(ssd + "SystemStructureDescription", nsmap=dict(NS), version=SSD_VERSION,
                         name=SSP_NAME, generationTool="l1-pneumatic-cosim (cosim/ssp.py)",
                         description="Electropneumatic actuator under the L1 fuzzy adaptive controller "
                                     "(Boubakir et al. 2016), closed loop of docs/model.md section 4")
    system = etree.SubElement(root, ssd + "System", name=SYSTEM_NAME,
                              description="external inputs: the reference yr = A sin(w t) and its "
                                          "derivatives, the perturbation force F_ext(t)")
    conns = etree.SubElement(system, ssd + "Connectors")
    for name in EXTERNAL_INPUTS:
        c = etree.SubElement(conns, ssd + "Connector", name=name, kind="input")
        etree.SubElement(c, ssc + "Real")

    elements = etree.SubElement(system, ssd + "Elements")
    chosen, paper = sensing_parameters(sensing), paper_parameters(sensing)
    bench = sensing_of(sensing).controller_mode == 1
    for comp, path in fmus.items():
        md = read_model_description(str(path))
        given = dict((parameters or {}).get(comp, {}))
        values = _component_values(comp, md, {**chosen.get(comp, {}), **paper.get(comp, {}), **given}, given)
        if "sensing" in values and comp == "controller":
            bench = int(values["sensing"][1]) == 1
        _add_component(elements, comp, path, md, values)
    _add_connections(etree.SubElement(system, ssd + "Connections"), bench)
    _add_settings(root, system, step, start, stop)
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True).decode()


def _component_values(comp: str, md, overrides: Mapping[str, object], given: Mapping[str, object]) -> dict:
    """name -> (SSP type, value) of the component's parameter bindings; of the L1 controller only
    what its variant uses (never K for variant 3), refusing a given parameter it ignores and
    variant 6 off bench sensing, as the FMU would."""
    values = component_parameters(md, overrides)
    if md.modelName != fmu_store.L1:
        return values
    unused = l1_unused_parameters(int(values["variant"][1]), {"sensing": int(values["sensing"][1])})
    ignored = sorted(unused & set(given))
    if ignored:
        raise SSPError(f"{comp}: variant {values['variant'][1]} does not use {', '.join(ignored)}")
    values = {name: v for name, v in values.items() if name not in unused}
    if refuses_sensing(values["variant"][1], values["sensing"][1]):
        raise SSPError(f"{comp}: variant {values['variant'][1]} (bench_adaptive) needs sensing = 1 "
                       "(bench), the FMU refuses it otherwise; in exact sensing bind an exact-state variant "
                       f"0-5 (`ssp --sensing exact` binds the {EXACT_PRESET} preset's)")
    return values


def _add_component(elements, comp: str, path: str | Path, md, values: Mapping[str, tuple]) -> None:
    """The component's element: its connectors and its parameter bindings."""
    from lxml import etree
    ssd, ssc, ssv = (f"{{{NS[p]}}}" for p in ("ssd", "ssc", "ssv"))
    el = etree.SubElement(elements, ssd + "Component", name=comp, type="application/x-fmu-sharedlibrary",
                          source=f"resources/{Path(path).name}", implementation="CoSimulation")
    cc = etree.SubElement(el, ssd + "Connectors")
    for name, kind in _connectors(md):
        c = etree.SubElement(cc, ssd + "Connector", name=name, kind=kind)
        etree.SubElement(c, ssc + "Real")
    bindings = etree.SubElement(el, ssd + "ParameterBindings")
    binding = etree.SubElement(bindings, ssd + "ParameterBinding")
    pv = etree.SubElement(binding, ssd + "ParameterValues")
    pset = etree.SubElement(pv, ssv + "ParameterSet", version=SSD_VERSION, name=f"{comp}_parameters")
    plist = etree.SubElement(pset, ssv + "Parameters")
    for name, (vtype, value) in values.items():
        p = etree.SubElement(plist, ssv + "Parameter", name=name)
        etree.SubElement(p, ssv + vtype, value=_value_text(value, vtype))


def _add_connections(links, bench: bool) -> None:
    """The loop's connections (bench: no v and a), attributes in the schema's order."""
    from lxml import etree
    for src, dst in connections(bench):
        (se, sc), (de, dc) = _split(src), _split(dst)
        attrs = {"startConnector": sc, "endConnector": dc}
        if se is not None:
            attrs["startElement"] = se
        if de is not None:
            attrs["endElement"] = de
        # attribute order as in the schema: startElement, startConnector, endElement, endConnector
        ordered = {k: attrs[k] for k in ("startElement", "startConnector", "endElement", "endConnector") if k in attrs}
        etree.SubElement(links, f"{{{NS['ssd']}}}Connection", **ordered)


def _add_settings(root, system, step: float, start: float, stop: float) -> None:
    """OMSimulator's simulation settings (a vendor annotation: SSP 1.0 has no element for them)
    and the default experiment with OMSimulator's result-file settings."""
    from lxml import etree
    ssd, ssc, oms = f"{{{NS['ssd']}}}", f"{{{NS['ssc']}}}", f"{{{OMS_NS}}}"
    ann = etree.SubElement(system, ssd + "Annotations")
    a = etree.SubElement(ann, ssc + "Annotation", type="org.openmodelica")
    oa = etree.SubElement(a, oms + "Annotations", nsmap={"oms": OMS_NS})
    si = etree.SubElement(oa, oms + "SimulationInformation")
    etree.SubElement(si, oms + "FixedStepMaster", description="oms-ma", stepSize=repr(float(step)),
                     relativeTolerance="1e-08")
    de = etree.SubElement(root, ssd + "DefaultExperiment", startTime=repr(float(start)), stopTime=repr(float(stop)))
    # its default file name; l1_pneumatic_cosim.tools.omsimulator switches it off
    a = etree.SubElement(etree.SubElement(de, ssd + "Annotations"), ssc + "Annotation", type="org.openmodelica")
    oa = etree.SubElement(a, oms + "Annotations", nsmap={"oms": OMS_NS})
    etree.SubElement(oa, oms + "SimulationInformation", resultFile=f"{SSP_NAME}_res.mat",
                     loggingInterval="0.0", bufferSize="10")


def validate_ssd(text: str | bytes) -> None:
    """Validates SSD text against the SSP 1.0 schema shipped with fmpy (raises SSPError)."""
    from lxml import etree
    from fmpy.ssp import ssd as fmpy_ssd

    folder = Path(fmpy_ssd.__file__).parent / "schema"
    doc = etree.fromstring(text.encode() if isinstance(text, str) else text)
    # the SSD schema (XML Schema 1.0) takes the content of ParameterValues as xs:any: the inline
    # parameter sets are checked against the SSV schema separately
    checks = [("SystemStructureDescription.xsd", doc)]
    checks += [("SystemStructureParameterValues.xsd", e)
               for e in doc.iterfind(".//ssd:ParameterValues/ssv:ParameterSet", namespaces=NS)]
    schemas: dict = {}
    for xsd, element in checks:
        schema = schemas.setdefault(xsd, etree.XMLSchema(file=str(folder / xsd)))
        if not schema.validate(etree.ElementTree(element) if element is doc else
                               etree.fromstring(etree.tostring(element))):
            errors = "; ".join(f"line {e.line}: {e.message}" for e in schema.error_log)
            raise SSPError(f"SystemStructure.ssd is not valid SSP 1.0 ({xsd}): {errors}")


def build_ssp(fmu_dir: str | Path, out_dir: str | Path,
              parameters: Mapping[str, Mapping[str, object]] | None = None, sensing: str = SENSING) -> Path:
    """Writes out_dir/L1PneumaticLoop.ssp from the FMUs in fmu_dir and returns its path.
    parameters: component ("plant", "controller") -> {parameter: value} to bind instead of the
    defaults; sensing: the loop's (l1_pneumatic_cosim.loop.sensing; default bench). The SSD is validated
    against the SSP 1.0 schema before it is written."""
    paths = fmu_paths(fmu_dir)
    text = render_ssd(paths, parameters, sensing=sensing)
    validate_ssd(text)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    target = out / f"{SSP_NAME}.ssp"
    tmp = target.with_suffix(".ssp.tmp")
    # reproducible: every entry dated like the newest file inside the FMUs (their build date)
    stamp = max(max(i.date_time for i in zipfile.ZipFile(p).infolist()) for p in paths.values())
    entries = [("SystemStructure.ssd", text.encode(), zipfile.ZIP_DEFLATED)]
    # FMUs are zips already: stored, not compressed again
    entries += [(f"resources/{p.name}", p.read_bytes(), zipfile.ZIP_STORED) for p in paths.values()]
    with zipfile.ZipFile(tmp, "w") as zf:
        for name, data, method in entries:
            info = zipfile.ZipInfo(name, date_time=stamp)
            info.compress_type = method
            info.external_attr = 0o644 << 16
            zf.writestr(info, data)
    tmp.replace(target)
    return target


def bound_parameters(ssp: str | Path) -> dict[str, dict[str, str]]:
    """component -> {parameter: value text} as fmpy's SSP reader sees the .ssp's bindings."""
    from fmpy.ssp.ssd import read_ssd

    out: dict[str, dict[str, str]] = {}
    for el in read_ssd(str(ssp)).system.elements:
        for binding in el.parameterBindings:
            for pset in binding.parameterValues:
                out.setdefault(el.name, {}).update({p.name: p.value for p in pset.parameters})
    return out


def master_parameters(ssp: str | Path) -> dict[str, str]:
    """The .ssp's bindings as parameters for l1_pneumatic_cosim.master.CoSimulation ("role.name" -> text)."""
    return {f"{comp}.{name}": value for comp, values in bound_parameters(ssp).items()
            for name, value in values.items()}


# --- command line -------------------------------------------------------------------------------

def cmd_ssp(args) -> int:
    import sys

    from l1_pneumatic_cosim.recording import StagedFolder

    with StagedFolder(args.out) as stage:    # a bad --out is found before the FMUs are built
        paths = fmu_store.ensure_fmus(list(COMPONENTS.values()), args.fmu_dir, build=not args.no_build,
                                      log=lambda m: print(m, file=sys.stderr), fmi_version=args.fmi)
        # the SSD is the same for both versions (SSP's Real / Integer types, CoSimulation): only the
        # resources differ
        path = Path(args.out) / build_ssp(next(iter(paths.values())).parent, stage, preset_parameters(args.sensing),
                                          sensing=args.sensing).relative_to(stage)
    print(f"wrote {path}")
    return 0


def add_parser(subparsers, parents) -> None:
    p = subparsers.add_parser("ssp", help=f"package the plant + L1 closed loop as an SSP 1.0 file ({SSP_NAME}.ssp)",
                              parents=parents)
    p.add_argument("--out", required=True, help=f"output folder (writes {SSP_NAME}.ssp there)")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=2,
                   help="FMI version of the packaged FMUs (default 2; 3: the FMI 3.0 pair)")
    p.add_argument("--sensing", choices=tuple(SENSINGS), default=SENSING,
                   help=f"what the controller measures (default {SENSING}: the FMU's default law on y and the pressures; "
                        f"exact: the plant's v and a, with the {EXACT_PRESET} preset's law, since the default variant 6 "
                        "needs bench sensing)")
    p.set_defaults(func=cmd_ssp)
