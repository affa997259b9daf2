"""The FMI 3.0 descriptions of a model: ``modelDescription.xml`` and ``sources/buildDescription.xml``.

They are rendered from the same ``model.toml`` (l1_pneumatic_cosim.fmu.interface.ModelInterface) as the
FMI 2.0 description, so the two versions of an FMU cannot drift apart. What differs from 2.0:

- value references instead of 1-based indices in <ModelStructure> and in ``derivative``;
- one variable with causality="independent" (``time``), which FMI 3.0 requires; its value
  reference is the one after the model's table (``FMU_INDEPENDENT_VR`` = N_VARIABLES in C), so
  every other variable keeps the reference it has in FMI 2.0;
- Real becomes <Float64>, Integer <Int32>; <SimpleType><Real> becomes <Float64Type>,
  <SimpleType><Enumeration> <EnumerationType> (its variables are set with fmi3SetInt64);
- <ModelStructure> lists <Output>, <ContinuousStateDerivative> (Model Exchange models) and
  <InitialUnknown> and <EventIndicator> elements; the dependencies of an output or a state
  derivative name the inputs, continuous states and tunable parameters it depends on (FMI 3.0's
  knowns; fixed parameters are not listed: they are frozen after initialization);
  <InitialUnknown> elements carry no dependencies (= on all knowns);
- the source files are listed in buildDescription.xml, not in <SourceFiles>, and the fmi3*.h
  headers are not shipped (the importer supplies them, FMI 3.0 section 2.5.1).
"""
from __future__ import annotations

from lxml import etree

from l1_pneumatic_cosim.fmu.interface import (GENERATION_TOOL, LOG_CATEGORIES, ModelInterface, Variable, dependencies,
                                              initial_unknowns, used_enumerations)
from l1_pneumatic_cosim.fmu.xml_parts import (XML_DECLARATION, bound, compiled_sources, description_guid, element,
                                              enumeration_items, log_categories, start_value, unit_definitions,
                                              used_types, xml_number)

FMI_VERSION = "3.0"
INDEPENDENT = "time"
_TYPE_ELEMENT = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "Enumeration": "Enumeration"}
#: the same categories as in FMI 2.0, described with the FMI 3.0 status names
CATEGORIES = {name: text.replace("fmi2", "fmi3") for name, text in LOG_CATEGORIES.items()}


def independent_vr(iface: ModelInterface) -> int:
    """The value reference of the independent variable: one past the model's table."""
    return len(iface.variables)


def _derivatives(iface: ModelInterface) -> list[Variable]:
    return [iface.variable(n) for n in iface.derivatives]


def _vrs(iface: ModelInterface, names) -> str:
    return " ".join(str(iface.variable(n).vr) for n in names)


def render_model_description(iface: ModelInterface, token: str, date: str) -> str:
    """modelDescription.xml (FMI 3.0) as text; instantiation_token hashes it rendered without
    token and date. Its elements in the schema's order."""
    units, types = used_types(iface)
    de = iface.default_experiment
    root = element(None, "fmiModelDescription", fmiVersion=FMI_VERSION, modelName=iface.name,
                    instantiationToken=token, description=iface.description, generationTool=GENERATION_TOOL,
                    generationDateAndTime=date, variableNamingConvention="flat")
    _interfaces(root, iface)
    unit_definitions(root, units)
    _type_definitions(root, types, used_enumerations(iface))
    log_categories(root, CATEGORIES)
    element(root, "DefaultExperiment", startTime=de["start"], stopTime=de["stop"], tolerance=de.get("tolerance"),
             stepSize=de["step"])
    _model_variables(root, iface)
    _model_structure(root, iface)
    return XML_DECLARATION + "\n" + etree.tostring(root, encoding="unicode", pretty_print=True)


def _interfaces(root, iface: ModelInterface) -> None:
    directional = iface.directional_derivatives
    flag = {True: "true", False: None}  # capabilities are written only where true (false is the default)
    common = dict(modelIdentifier=iface.name, canGetAndSetFMUState="true", canSerializeFMUState="true",
                  providesDirectionalDerivatives=flag[directional], providesAdjointDerivatives=flag[directional])
    if iface.model_exchange:
        element(root, "ModelExchange", **common)  # needsCompletedIntegratorStep: false (the default)
    element(root, "CoSimulation", **common,
             canHandleVariableCommunicationStepSize=str(iface.can_handle_variable_step).lower())


def _type_definitions(root, types: list, enums: list) -> None:
    if not (types or enums):
        return
    type_defs = element(root, "TypeDefinitions")
    for t in types:
        element(type_defs, "Float64Type", name=t["name"], quantity=t["quantity"], unit=t["unit"],
                 displayUnit=t.get("displayUnit"))
    for enum in enums:
        enumeration_items(element(type_defs, "EnumerationType", name=enum.name, description=enum.description or None), enum)


def _model_variables(root, iface: ModelInterface) -> None:
    """The independent variable (time), then the model's variables."""
    variables = element(root, "ModelVariables")
    element(variables, "Float64", name=INDEPENDENT, valueReference=str(independent_vr(iface)),
             description="simulation time", causality="independent", variability="continuous")
    for v in iface.variables:
        unit = v.unit if v.unit and not v.declared_type and v.vtype == "Real" else None
        real = v.vtype == "Real"
        derivative = v.derivative
        element(variables, _TYPE_ELEMENT[v.vtype], name=v.name, valueReference=str(v.vr),
                 description=v.description or None, causality=v.causality, variability=v.variability,
                 initial=v.initial if v.causality != "input" else None,
                 declaredType=v.declared_type if real or v.vtype == "Enumeration" else None, unit=unit, start=start_value(v),
                 min=bound(v, v.min), max=bound(v, v.max),
                 nominal=xml_number(float(v.nominal)) if v.nominal is not None else None,
                 derivative=str(iface.variable(derivative).vr) if derivative else None)


def _model_structure(root, iface: ModelInterface) -> None:
    """Outputs, state derivatives (with the tunable parameters they depend on), initial unknowns,
    event indicators."""
    structure = element(root, "ModelStructure")
    for v in iface.variables:
        if v.causality == "output":
            element(structure, "Output", valueReference=str(v.vr),
                     dependencies=_vrs(iface, dependencies(iface, v, parameters=True)))
    for v in _derivatives(iface):
        deps = dependencies(iface, v, parameters=True)
        element(structure, "ContinuousStateDerivative", valueReference=str(v.vr),
                 dependencies=_vrs(iface, deps) if deps is not None else None)
    for v in initial_unknowns(iface):
        element(structure, "InitialUnknown", valueReference=str(v.vr))
    for name in iface.event_indicators:
        v = iface.variable(name)
        deps = dependencies(iface, v)
        element(structure, "EventIndicator", valueReference=str(v.vr),
                 dependencies=_vrs(iface, deps) if deps is not None else None)


def instantiation_token(iface: ModelInterface) -> str:
    """Changes exactly when the FMI 3.0 interface changes (a hash of the description rendered
    without token and date); never equal to the FMI 2.0 GUID of the same model."""
    return description_guid(render_model_description(iface, token="", date=""))


def render_build_description(iface: ModelInterface) -> str:
    """sources/buildDescription.xml: one configuration, the amalgamation all.c in C99."""
    root = element(None, "fmiBuildDescription", fmiVersion=FMI_VERSION)
    config = element(root, "BuildConfiguration", modelIdentifier=iface.name)
    files = element(config, "SourceFileSet", language="C99")
    for f in compiled_sources():
        element(files, "SourceFile", name=f)
    return XML_DECLARATION + "\n" + etree.tostring(root, encoding="unicode", pretty_print=True)
