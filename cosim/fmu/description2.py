"""The FMI 2.0 modelDescription.xml of a model's interface (l1_pneumatic_cosim.fmu.interface), built as
an lxml tree and pretty-printed, and its GUID; l1_pneumatic_cosim.fmu.description3 renders the
FMI 3.0 one.
"""
from __future__ import annotations

from lxml import etree

from l1_pneumatic_cosim.fmu.interface import (GENERATION_TOOL, LOG_CATEGORIES, ModelInterface, dependencies,
                                              initial_unknowns, used_enumerations)
from l1_pneumatic_cosim.fmu.xml_parts import (XML_DECLARATION, bound, compiled_sources, description_guid, element, enumeration_items,
                                              log_categories, start_value, unit_definitions, used_types,
                                              xml_number)


def render_model_description(iface: ModelInterface, guid: str, date: str) -> str:
    """modelDescription.xml as text (interface_guid hashes it, rendered without GUID and date),
    its elements in the schema's order."""
    units, types = used_types(iface)
    de = iface.default_experiment
    root = element(None, "fmiModelDescription", fmiVersion="2.0", modelName=iface.name, guid=guid,
                    description=iface.description, generationTool=GENERATION_TOOL, generationDateAndTime=date,
                    variableNamingConvention="flat", numberOfEventIndicators=str(len(iface.event_indicators)))
    _interfaces(root, iface)
    unit_definitions(root, units)
    _type_definitions(root, types, used_enumerations(iface))
    log_categories(root, LOG_CATEGORIES)
    element(root, "DefaultExperiment", startTime=de["start"], stopTime=de["stop"], stepSize=de["step"],
             tolerance=de.get("tolerance"))
    _model_variables(root, iface)
    _model_structure(root, iface)
    return XML_DECLARATION + "\n" + etree.tostring(root, encoding="unicode", pretty_print=True)


def _interfaces(root, iface: ModelInterface) -> None:
    """ModelExchange (if the model has it) and CoSimulation, each with the sources they compile."""
    directional = str(iface.directional_derivatives).lower()
    if iface.model_exchange:  # one binary for both interfaces, as the schema orders them
        me = element(root, "ModelExchange", modelIdentifier=iface.name, completedIntegratorStepNotNeeded="true",
                      canGetAndSetFMUstate="true", canSerializeFMUstate="true",
                      providesDirectionalDerivative=directional)
        files = element(me, "SourceFiles")
        for f in compiled_sources():
            element(files, "File", name=f)
    cs = element(root, "CoSimulation", modelIdentifier=iface.name,
                  canHandleVariableCommunicationStepSize=str(iface.can_handle_variable_step).lower(),
                  # only where true (the default is false): the other models' descriptions stay as they were
                  canInterpolateInputs="true" if iface.can_interpolate_inputs else None,
                  canGetAndSetFMUstate="true", canSerializeFMUstate="true", providesDirectionalDerivative=directional)
    files = element(cs, "SourceFiles")
    for f in compiled_sources():
        element(files, "File", name=f)


def _type_definitions(root, types: list, enums: list) -> None:
    if not (types or enums):
        return
    type_defs = element(root, "TypeDefinitions")
    for t in types:
        simple = element(type_defs, "SimpleType", name=t["name"])
        element(simple, "Real", quantity=t["quantity"], unit=t["unit"], displayUnit=t.get("displayUnit"))
    for enum in enums:
        simple = element(type_defs, "SimpleType", name=enum.name, description=enum.description or None)
        enumeration_items(element(simple, "Enumeration"), enum)


def _model_variables(root, iface: ModelInterface) -> None:
    variables = element(root, "ModelVariables")
    for i, v in enumerate(iface.variables, 1):
        variables.append(etree.Comment(f" {i} "))  # the index ModelStructure refers to
        sv = element(variables, "ScalarVariable", name=v.name, valueReference=str(v.vr),
                      description=v.description or None, causality=v.causality, variability=v.variability,
                      initial=v.initial)
        unit = v.unit if v.unit and not v.declared_type else None
        element(sv, v.vtype, declaredType=v.declared_type, unit=unit, start=start_value(v), min=bound(v, v.min),
                 max=bound(v, v.max), nominal=xml_number(float(v.nominal)) if v.nominal is not None else None,
                 derivative=str(iface.index(v.derivative)) if v.derivative else None)


def _model_structure(root, iface: ModelInterface) -> None:
    """Outputs and (Model Exchange) Derivatives with their dependencies, then InitialUnknowns."""
    structure = element(root, "ModelStructure")
    outputs = element(structure, "Outputs")
    for v in iface.variables:
        if v.causality == "output":
            element(outputs, "Unknown", index=str(iface.index(v.name)),
                     dependencies=" ".join(str(iface.index(d)) for d in dependencies(iface, v)))
    if iface.model_exchange:
        derivatives = element(structure, "Derivatives")
        for name in iface.derivatives:
            deps = dependencies(iface, iface.variable(name))
            element(derivatives, "Unknown", index=str(iface.index(name)),
                     dependencies=" ".join(str(iface.index(d)) for d in deps) if deps is not None else None)
    initial = element(structure, "InitialUnknowns")
    for v in initial_unknowns(iface):
        element(initial, "Unknown", index=str(iface.index(v.name)))


def interface_guid(iface: ModelInterface) -> str:
    """A GUID that changes exactly when the interface changes: a hash of the description
    rendered without its GUID and date."""
    return description_guid(render_model_description(iface, guid="", date=""))
