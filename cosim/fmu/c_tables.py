"""The C files a model's build compiles against, generated from its interface
(l1_pneumatic_cosim.fmu.interface): variables.h (value references, the sizes of the `count = N`
entries, the model's capabilities, the enumerations) and variables.c (the variable table the
core checks calls against and, for Model Exchange, the state tables).
"""
from __future__ import annotations

from l1_pneumatic_cosim.fmu.interface import Enumeration, ModelInterface

C_TYPES = {"Real": "FMU_REAL", "Integer": "FMU_INTEGER", "Boolean": "FMU_BOOLEAN",
            "Enumeration": "FMU_ENUMERATION"}


def render_header(iface: ModelInterface, token: str, fmi_version: int = 2, state_layout: str = "") -> str:
    """variables.h for the FMI `fmi_version` build (token: its GUID / instantiationToken;
    state_layout: the fingerprint of the C headers that lay out the FMU state, which a serialized
    state carries, so that a state of another build is refused; "" for none)."""
    lines = ["/* Generated from model.toml by l1_pneumatic_cosim.fmu.c_tables: do not edit. */",
             "#ifndef VARIABLES_H", "#define VARIABLES_H", "",
             f'#define MODEL_IDENTIFIER "{iface.name}"',
             f'#define MODEL_GUID "{token}"  /* the FMI {fmi_version}.0 GUID / instantiationToken */',
             "#define MODEL_TOKEN MODEL_GUID",
             f'#define MODEL_STATE_LAYOUT "{state_layout}"  /* the fingerprint of the headers that lay out FmuData */',
             f"#define N_VARIABLES {len(iface.variables)}",
             f"#define MAX_INPUT_DERIVATIVE_ORDER {iface.max_input_derivative_order}",
             f"#define N_CONTINUOUS_STATES {len(iface.states)}",
             f"#define N_EVENT_INDICATORS {len(iface.event_indicators)}",
             f"#define MODEL_PROVIDES_DIRECTIONAL_DERIVATIVES {int(iface.directional_derivatives)}"]
    if iface.sample_period:
        lines.append(f"#define MODEL_SAMPLE_PERIOD_VR VR_{iface.sample_period}")
    if fmi_version >= 3:  # the independent variable time, one past the table
        lines.append("#define FMU_INDEPENDENT_VR N_VARIABLES")
    lines.append("")
    lines += [f"#define VR_{v.name} {v.vr}" for v in iface.variables]
    if iface.counts:  # the sizes of the `count = N` entries, so that C arrays cannot drift from the table
        lines += ["", *(f"#define COUNT_{name} {n}" for name, n in iface.counts.items())]
    bounded = [v for v in iface.variables if v.vtype == "Integer" and v.max is not None]
    if bounded:  # the upper bounds of the Integer variables, so that an array sized by one cannot drift either
        lines += ["", *(f"#define MAX_{v.name} {int(v.max)}" for v in bounded)]
    for enum in iface.enumerations.values():
        lines += _enum_header(enum)
    lines += ["", "#endif", ""]
    return "\n".join(lines)


def _enum_header(enum: Enumeration) -> list[str]:
    """The C enum of an enumeration type, its number of items and its dispatch table:
    `<Type>_TABLE(f)` is an array initialiser of the functions f_<item>, indexed by value, so
    that model code that dispatches on it fails to compile until it has a function per item."""
    n = enum.name
    items = [f"    {n}_{i.name} = {i.value},  /* {_c_comment(i.description)} */" for i in enum.items]
    table = ", ".join(f"[{n}_{i.name}] = f##_{i.name}" for i in enum.items)
    return ["", f"/* {n}: {_c_comment(enum.description)} (its items, by value) */", "typedef enum {", *items,
            f"}} {n};", f"#define {n}_COUNT {len(enum.items)}", f"#define {n}_TABLE(f) {{{table}}}"]


def _c_comment(text: str) -> str:
    return text.replace("*/", "* /")


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _c_double(x) -> str:
    return repr(float(x)) if x is not None else "0.0"


def render_table(iface: ModelInterface) -> str:
    causality = {"parameter": "FMU_PARAMETER", "calculatedParameter": "FMU_CALCULATED_PARAMETER",
                 "input": "FMU_INPUT", "output": "FMU_OUTPUT", "local": "FMU_LOCAL"}
    variability = {"constant": "FMU_CONSTANT", "fixed": "FMU_FIXED", "tunable": "FMU_TUNABLE",
                   "discrete": "FMU_DISCRETE", "continuous": "FMU_CONTINUOUS"}
    rows = []
    for v in iface.variables:
        lo = _c_double(v.min) if v.min is not None else "-DBL_MAX"
        hi = _c_double(v.max) if v.max is not None else "DBL_MAX"
        start = _c_double(v.start if v.start is not None else 0.0)
        enum = f"&FMU_ENUMERATION_{v.declared_type}" if v.vtype == "Enumeration" else "NULL"
        rows.append(f'    {{"{v.name}", {C_TYPES[v.vtype]}, {causality[v.causality]}, '
                    f'{variability[v.variability]}, {start}, {lo}, {hi}, {v.max_derivative_order}, {enum}}},')
    lines = ["/* Generated from model.toml by l1_pneumatic_cosim.fmu.c_tables: do not edit. */",
             "#include <float.h>", "#include <stddef.h>", '#include "fmu_core.h"', ""]
    for enum in iface.enumerations.values():  # the items the core accepts for its variables
        items = ", ".join(f"{{{i.value}, {_c_string(i.name)}}}" for i in enum.items)
        lines += [f"static const FmuItem ITEMS_{enum.name}[{enum.name}_COUNT] = {{{items}}};",
                  f"static const FmuEnumeration FMU_ENUMERATION_{enum.name} = "
                  f"{{{_c_string(enum.name)}, {enum.name}_COUNT, ITEMS_{enum.name}}};", ""]
    lines += ["const FmuVariable FMU_VARIABLES[N_VARIABLES] = {", *rows, "};", ""]
    if iface.model_exchange:  # the state vector: states, their derivatives, nominal values
        states = [iface.variable(n) for n in iface.states]
        lines += ["const unsigned FMU_STATE_VRS[N_CONTINUOUS_STATES] = {" + ", ".join(f"VR_{v.name}" for v in states) + "};",
                  "const unsigned FMU_DERIVATIVE_VRS[N_CONTINUOUS_STATES] = {"
                  + ", ".join(f"VR_{n}" for n in iface.derivatives) + "};",
                  "const double FMU_STATE_NOMINALS[N_CONTINUOUS_STATES] = {"
                  + ", ".join(_c_double(v.nominal) for v in states) + "};", ""]
    if iface.event_indicators:
        lines += ["const unsigned FMU_EVENT_INDICATOR_VRS[N_EVENT_INDICATORS] = {"
                  + ", ".join(f"VR_{n}" for n in iface.event_indicators) + "};", ""]
    return "\n".join(lines)
