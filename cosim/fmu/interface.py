"""The one source of truth of an FMU's interface.

Each model folder under ``fmu_src/`` holds a ``model.toml`` with its variable table. This module
reads it into a ModelInterface and checks it; from that come the FMI 2.0 ``modelDescription.xml``
(l1_pneumatic_cosim.fmu.description2), the FMI 3.0 one (.description3), both built from the
parts in .xml_parts, and the C files the version-independent core compiles against
(.c_tables: ``variables.h`` with the value references, the sizes of the ``count = N`` entries and
the model's capabilities, ``variables.c`` with the table the core checks calls against and, for
Model Exchange, the state tables), so the interface is never written twice.

Model Exchange: a model has continuous states when some variables of its table carry
``derivative = "<state>"``: each such variable is the time derivative of the named state
variable (the state vector is in the order of these derivative variables), the states carry
``nominal = ...``. The description then holds a <ModelExchange> element besides <CoSimulation>
(one binary for both). ``depends`` of an output or a state derivative names the inputs it depends
on directly (its feedthrough), ``depends_on_states`` the continuous states; the dependencies in
<ModelStructure> (FMI 2.0 <Outputs> and <Derivatives>, FMI 3.0 <Output> and
<ContinuousStateDerivative>) list both, as the standards' knowns are the inputs and the
continuous states (a co-simulation master reads the inputs among them as the feedthrough).
``event_indicator = true`` on a continuous Real local of such a model makes it an event
indicator (FMI 2.0 numberOfEventIndicators, FMI 3.0 <EventIndicator>; FMU_EVENT_INDICATOR_VRS).
``directional_derivatives = true`` at the top of model.toml declares that the model computes
exact partial derivatives (model_directional_derivative). ``sample_period = "<parameter>"``
names a sampled model's period: the core refuses a communication step that is not a whole
number of periods before the model sees it, so such a step changes nothing.

Enumerations: ``[enumerations.<Type>]`` declares an FMI Enumeration type once: its items (name,
value, one-line description) and, per item, ``uses``, the parameters that only some items use
(``groups`` names sets of them). A parameter with ``type = "<Type>"`` is an Enumeration
variable (FMI 2.0: set with fmi2SetInteger; FMI 3.0: fmi3SetInt64). From the declaration come
the <Item>s of both descriptions, the C enum and dispatch table (variables.h), the item check
of the C core (variables.c) and `ModelInterface.ignored_parameters`, the parameters the chosen
items ignore. ``also_used_when = { name = value, ... }`` on a parameter: it is used, whatever
the items say, when all those parameters have those values.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib


GENERATION_TOOL = "l1-pneumatic-cosim codegen 1.0"
LOG_CATEGORIES = {
    "logEvents": "initialization, steps and state changes",
    "logStatusWarning": "calls that returned fmi2Warning",
    "logStatusError": "calls that returned fmi2Error or fmi2Discard",
    "logAll": "everything",
}

# FMI 2.0 defaults of variability and initial for each causality (tables in section 2.2.7).
_DEFAULT_VARIABILITY = {"parameter": "fixed", "calculatedParameter": "fixed", "input": "continuous",
                        "output": "continuous", "local": "continuous"}
_DEFAULT_INITIAL = {"parameter": "exact", "calculatedParameter": "calculated", "input": None,
                    "output": "calculated", "local": "calculated"}
_VARIABILITIES = ("constant", "fixed", "tunable", "discrete", "continuous")
#: the highest input-derivative order the FMI layer stores (fmi2SetRealInputDerivatives)
MAX_INPUT_DERIVATIVE_ORDER = 2


class InterfaceError(ValueError):
    """A model.toml that does not describe a legal FMI 2.0 interface."""


@dataclass
class Variable:
    name: str
    vr: int
    causality: str
    variability: str
    initial: str | None
    vtype: str = "Real"
    start: float | int | None = None
    declared_type: str | None = None
    unit: str | None = None
    min: float | None = None
    max: float | None = None
    description: str = ""
    depends: list[str] | None = None
    #: Model Exchange: the continuous states an output or a state derivative depends on
    depends_on_states: list[str] | None = None
    #: the tunable parameters it depends on (FMI 3.0 lists them among the knowns; FMI 2.0 does not)
    depends_on_parameters: list[str] | None = None
    #: Model Exchange: the name of the state this variable is the time derivative of
    derivative: str | None = None
    #: Model Exchange: the nominal value of a continuous state
    nominal: float | None = None
    #: inputs only: the highest order of time derivative fmi2SetRealInputDerivatives accepts
    #: (`max_derivative_order = N` in model.toml; 0: the input is held over each step)
    max_derivative_order: int = 0
    #: parameters: {parameter: value} under which this one is used whatever the enumerations say
    also_used_when: dict | None = None
    #: Model Exchange: a local whose sign change is a state event (`event_indicator = true`)
    event_indicator: bool = False


@dataclass(frozen=True)
class Item:
    """One item of an enumeration type: its name (a C identifier), value, meaning, a short
    label, the parameters it uses among those that only some items use and, for parameters it
    ignores, the one that has their role in it (`instead`)."""
    name: str
    value: int
    description: str
    uses: frozenset[str]
    label: str = ""
    instead: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class Enumeration:
    """An FMI Enumeration type declared in model.toml ([enumerations.<name>])."""
    name: str
    description: str
    items: tuple[Item, ...]

    @property
    def selected(self) -> frozenset[str]:
        """The parameters that only some items use (named by some item's `uses`)."""
        return frozenset().union(*(i.uses for i in self.items))

    def item(self, value) -> Item:
        for i in self.items:
            if i.value == value or i.name == value:
                return i
        raise KeyError(value)

    def values(self) -> list[int]:
        return [i.value for i in self.items]


@dataclass
class ModelInterface:
    name: str
    description: str
    variables: list[Variable]
    sources: list[str]
    can_handle_variable_step: bool
    default_experiment: dict
    units: list[dict] = field(default_factory=list)
    types: list[dict] = field(default_factory=list)
    folder: Path | None = None
    counts: dict[str, int] = field(default_factory=dict)  # name -> N of each `count = N` entry
    directional_derivatives: bool = False  # the model provides exact partial derivatives
    sample_period: str | None = None  # the parameter that is a sampled model's period
    enumerations: dict[str, Enumeration] = field(default_factory=dict)  # name -> its declaration

    @property
    def derivatives(self) -> list[str]:
        """The state-derivative variables, in state order (empty: co-simulation only)."""
        return [v.name for v in self.variables if v.derivative]

    @property
    def states(self) -> list[str]:
        """The continuous states, in the order of their derivatives."""
        return [v.derivative for v in self.variables if v.derivative]

    @property
    def model_exchange(self) -> bool:
        return bool(self.derivatives)

    @property
    def event_indicators(self) -> list[str]:
        """The event indicators of Model Exchange, in table order."""
        return [v.name for v in self.variables if v.event_indicator]

    def variable(self, name: str) -> Variable:
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(name)

    def index(self, name: str) -> int:
        """1-based index in ModelVariables, as ModelStructure refers to it."""
        return [v.name for v in self.variables].index(name) + 1

    @property
    def can_interpolate_inputs(self) -> bool:
        """canInterpolateInputs: some input takes derivatives (fmi2SetRealInputDerivatives)."""
        return any(v.max_derivative_order > 0 for v in self.variables)

    @property
    def max_input_derivative_order(self) -> int:
        return max((v.max_derivative_order for v in self.variables), default=0)

    def enumeration_of(self, name: str) -> Enumeration:
        """The enumeration type of the Enumeration variable `name`."""
        return self.enumerations[self.variable(name).declared_type]

    def selectors(self) -> list[Variable]:
        """The Enumeration parameters whose items say which parameters they use."""
        return [v for v in self.variables if v.vtype == "Enumeration" and v.causality == "parameter"
                and self.enumerations[v.declared_type].selected]

    def ignored_parameters(self, values=None) -> dict[str, tuple[str, Item]]:
        """The parameters that the run ignores, each with the selector and its chosen item that
        ignore it: values maps parameter names to values (the others at their start values;
        an Enumeration by value or item name)."""
        values = dict(values or {})
        value = lambda v: values.get(v.name, v.start)
        out: dict[str, tuple[str, Item]] = {}
        for sel in self.selectors():
            enum = self.enumerations[sel.declared_type]
            chosen = enum.item(value(sel))
            for name in sorted(enum.selected - chosen.uses):
                cond = self.variable(name).also_used_when or {}
                if not (cond and all(value(self.variable(k)) == x for k, x in cond.items())):
                    out.setdefault(name, (sel.name, chosen))
        return out


def _expand(entry: dict) -> list[dict]:
    """An entry with `count = N` stands for the scalars name_1 .. name_N (consecutive references)."""
    count = entry.pop("count", None)
    if count is None:
        return [entry]
    if not isinstance(count, int) or isinstance(count, bool) or count < 1:
        raise InterfaceError(f"{entry['name']}: count = {count!r} must be a positive integer")
    return [dict(entry, name=f"{entry['name']}_{i}", description=f"{entry.get('description', '')} (element {i})")
            for i in range(1, count + 1)]


def load_interface(model_dir: Path) -> ModelInterface:
    model_dir = Path(model_dir)
    shared = tomllib.loads((model_dir.parent / "units.toml").read_text())
    raw = tomllib.loads((model_dir / "model.toml").read_text())
    types = {t["name"]: t for t in shared["types"]}
    enumerations = _enumerations(model_dir.name, raw.get("enumerations", {}), raw["variables"])
    variables: list[Variable] = []
    counts = {item["name"]: item["count"] for item in raw["variables"] if "count" in item}
    for entry in (e for item in raw["variables"] for e in _expand(dict(item))):
        var = _variable(entry, len(variables), types, enumerations)
        _check_variable(var)
        variables.append(var)
    names = [v.name for v in variables]
    if len(set(names)) != len(names):
        raise InterfaceError(f"{model_dir.name}: duplicate variable names")
    _check_states(model_dir.name, variables)
    _check_dependencies(variables)
    _check_enumerated(variables, enumerations)
    directional, period = _model_options(model_dir.name, raw, variables)
    return ModelInterface(name=raw["name"], description=raw["description"], variables=variables,
                          sources=raw["sources"], can_handle_variable_step=raw["can_handle_variable_step"],
                          default_experiment=raw["default_experiment"], units=shared["units"],
                          types=shared["types"], folder=model_dir, counts=counts,
                          directional_derivatives=directional, enumerations=enumerations,
                          sample_period=period)


def _variable(entry: dict, vr: int, types: dict, enumerations: dict) -> Variable:
    """One row of the variable table (an array element already expanded) as a Variable with
    value reference vr: the causality's default variability and initial, the declared type's unit."""
    causality = entry["causality"]
    if causality not in _DEFAULT_VARIABILITY:
        raise InterfaceError(f"{entry['name']}: unknown causality {causality!r}")
    vtype = entry.get("vtype", "Real")
    if entry.get("type") in enumerations:
        vtype = "Enumeration"
    variability = entry.get("variability", _DEFAULT_VARIABILITY[causality])
    if vtype != "Real" and variability == "continuous":
        variability = "discrete"  # only Reals can be continuous
    declared = entry.get("type")
    if declared and declared not in types and declared not in enumerations:
        raise InterfaceError(f"{entry['name']}: unknown type {declared!r}")
    unit = types[declared]["unit"] if declared in types else entry.get("unit")
    return Variable(name=entry["name"], vr=vr, causality=causality, variability=variability,
                    initial=entry.get("initial", _DEFAULT_INITIAL[causality]), vtype=vtype,
                    start=entry.get("start"), declared_type=declared, unit=unit,
                    min=entry.get("min"), max=entry.get("max"),
                    description=entry.get("description", ""), depends=entry.get("depends"),
                    max_derivative_order=entry.get("max_derivative_order", 0),
                    derivative=entry.get("derivative"), nominal=entry.get("nominal"),
                    depends_on_states=entry.get("depends_on_states"),
                    depends_on_parameters=entry.get("depends_on_parameters"),
                    also_used_when=entry.get("also_used_when"), event_indicator=entry.get("event_indicator", False))


def _check_dependencies(variables: list[Variable]) -> None:
    """depends names inputs, depends_on_states continuous states, depends_on_parameters tunable
    parameters (and only beside one of the other two)."""
    names = [v.name for v in variables]
    states = {v.derivative for v in variables if v.derivative}
    for v in variables:
        for d in v.depends or []:
            if d not in names or next(x for x in variables if x.name == d).causality != "input":
                raise InterfaceError(f"{v.name}: depends on {d!r}, which is not an input")
        for d in v.depends_on_states or []:
            if d not in states:
                raise InterfaceError(f"{v.name}: depends_on_states names {d!r}, which is not a continuous state")
        for d in v.depends_on_parameters or []:
            if not any(x.name == d and x.causality == "parameter" and x.variability == "tunable" for x in variables):
                raise InterfaceError(f"{v.name}: depends_on_parameters names {d!r}, which is not a tunable parameter")
        if v.depends_on_parameters is not None and v.depends is None and v.depends_on_states is None:
            raise InterfaceError(f"{v.name}: depends_on_parameters needs depends or depends_on_states")


def _model_options(model: str, raw: dict, variables: list[Variable]) -> tuple[bool, str | None]:
    """The table's model-wide options: directional_derivatives (a bool) and sample_period (the
    name of a Real parameter, or None)."""
    directional = raw.get("directional_derivatives", False)
    if not isinstance(directional, bool):
        raise InterfaceError(f"{model}: directional_derivatives = {directional!r} must be true or false")
    period = raw.get("sample_period")
    if period is not None and not any(v.name == period and v.causality == "parameter" and v.vtype == "Real"
                                      for v in variables):
        raise InterfaceError(f"{model}: sample_period = {period!r} is not a Real parameter")
    return directional, period


@functools.lru_cache(maxsize=None)
def source_interface(model: str) -> ModelInterface:
    """The interface of one model of the package's C sources (fmu_src/<model>/model.toml), read once:
    what the built FMU's modelDescription.xml is generated from, with no FMU built."""
    from l1_pneumatic_cosim import fmu_src
    return load_interface(Path(fmu_src.__file__).parent / model)


def _enumerations(model: str, raw: dict, entries: list[dict]) -> dict[str, Enumeration]:
    """The [enumerations.<name>] tables: items with C-identifier names and the values 0, 1, ...
    in order (the C dispatch tables index by value), `uses` naming parameters or groups."""
    parameters = {e["name"] for e in entries if e.get("causality") == "parameter"}
    out = {}
    for name, spec in raw.items():
        if not name.isidentifier() or not spec.get("items"):
            raise InterfaceError(f"{model}: enumeration {name!r} needs an identifier name and items")
        groups = {g: list(members) for g, members in spec.get("groups", {}).items()}
        for g, members in groups.items():
            if g in parameters or set(members) - parameters:
                raise InterfaceError(f"{model}: {name} group {g!r} must be a new name of parameters "
                                     f"(unknown: {sorted(set(members) - parameters)})")
        items = []
        for i, item in enumerate(spec["items"]):
            iname, value = item.get("name", ""), item.get("value")
            if not iname.isidentifier() or value != i or isinstance(value, bool) or not item.get("description"):
                raise InterfaceError(f"{model}: {name} item {i} ({iname!r}) needs an identifier name, value {i} "
                                     "and a description")
            uses = set()
            for u in item.get("uses", []):
                if u not in groups and u not in parameters:
                    raise InterfaceError(f"{model}: {name}.{iname} uses {u!r}, which is no parameter or group")
                uses |= set(groups.get(u, [u]))
            instead = tuple(sorted(item.get("instead", {}).items()))
            for ignored, used in instead:
                if ignored in uses or used not in uses:
                    raise InterfaceError(f"{model}: {name}.{iname} instead: {ignored} -> {used} must map an ignored "
                                         "parameter to a used one")
            items.append(Item(iname, value, item["description"], frozenset(uses), item.get("label", ""), instead))
        if len({i.name for i in items}) != len(items):
            raise InterfaceError(f"{model}: {name} has two items of the same name")
        out[name] = Enumeration(name, spec.get("description", ""), tuple(items))
    return out


def _check_enumerated(variables: list[Variable], enumerations: dict[str, Enumeration]) -> None:
    """Enumeration variables start at an item and have no bounds (the items are the range);
    also_used_when names parameters."""
    by_name = {v.name: v for v in variables}
    for v in variables:
        if v.vtype == "Enumeration":
            values = enumerations[v.declared_type].values()
            if v.start is not None and v.start not in values:
                raise InterfaceError(f"{v.name}: start = {v.start!r} is not an item of {v.declared_type} {values}")
            if v.min is not None or v.max is not None:
                raise InterfaceError(f"{v.name}: an Enumeration has its items as range, no min or max")
        for k in v.also_used_when or {}:
            if k not in by_name or by_name[k].causality != "parameter":
                raise InterfaceError(f"{v.name}: also_used_when names {k!r}, which is not a parameter")


def _check_states(model: str, variables: list[Variable]) -> None:
    """The derivative attributes name distinct continuous Real states that are not inputs or
    parameters; states have positive nominal values, other variables none."""
    by_name = {v.name: v for v in variables}
    states = [v.derivative for v in variables if v.derivative]
    if len(set(states)) != len(states):
        raise InterfaceError(f"{model}: a state has two derivatives ({states})")
    for v in variables:
        if v.derivative:
            state = by_name.get(v.derivative)
            if state is None:
                raise InterfaceError(f"{v.name}: derivative of {v.derivative!r}, which is not a variable")
            for x in (v, state):
                if x.vtype != "Real" or x.variability != "continuous" or x.causality not in ("output", "local"):
                    raise InterfaceError(f"{x.name}: states and state derivatives are continuous Real outputs or locals")
    for v in variables:
        if v.event_indicator is not False and (v.event_indicator is not True or not states or v.causality != "local"
                                                or v.vtype != "Real" or v.variability != "continuous"):
            raise InterfaceError(f"{v.name}: event_indicator = true marks a continuous Real local of a Model "
                                 "Exchange model")
    for v in variables:
        if (v.nominal is not None) != (v.name in states):
            raise InterfaceError(f"{v.name}: nominal is given for the continuous states, and only for them")
        if v.nominal is not None and not (isinstance(v.nominal, (int, float)) and v.nominal > 0):
            raise InterfaceError(f"{v.name}: nominal = {v.nominal!r} must be positive")


def _check_variable(v: Variable) -> None:
    if v.variability not in _VARIABILITIES:
        raise InterfaceError(f"{v.name}: unknown variability {v.variability!r}")
    if v.variability == "tunable" and v.causality not in ("parameter", "calculatedParameter", "local"):
        raise InterfaceError(f"{v.name}: a {v.causality} cannot be tunable (only parameters)")
    order = v.max_derivative_order
    if not isinstance(order, int) or isinstance(order, bool) or not 0 <= order <= MAX_INPUT_DERIVATIVE_ORDER:
        raise InterfaceError(f"{v.name}: max_derivative_order = {order!r} must be an integer "
                             f"from 0 to {MAX_INPUT_DERIVATIVE_ORDER}")
    if order and (v.causality != "input" or v.vtype != "Real"):
        raise InterfaceError(f"{v.name}: only Real inputs take derivatives (max_derivative_order)")
    needs_start = v.causality in ("parameter", "input") or v.initial in ("exact", "approx")
    if needs_start and v.start is None:
        raise InterfaceError(f"{v.name}: a {v.causality} with initial={v.initial} needs a start value")
    if v.initial == "calculated" and v.start is not None:
        raise InterfaceError(f"{v.name}: initial=calculated must not have a start value")
    if v.causality == "output" and v.depends is None:
        raise InterfaceError(f"{v.name}: an output must state its direct feedthrough (depends = [...])")
    if v.causality != "output" and not v.derivative and not v.event_indicator and \
            (v.depends is not None or v.depends_on_states is not None):
        raise InterfaceError(f"{v.name}: only outputs, state derivatives and event indicators have depends")


# --- queries both descriptions make ----------------------------------------------------------

def used_enumerations(iface: ModelInterface) -> list[Enumeration]:
    """The enumeration types some variable is declared with (the descriptions list only those)."""
    used = {v.declared_type for v in iface.variables if v.vtype == "Enumeration"}
    return [e for name, e in iface.enumerations.items() if name in used]


def dependencies(iface: ModelInterface, v: Variable, parameters: bool = False) -> list[str] | None:
    """The inputs and continuous states v depends on, and with `parameters` (FMI 3.0's knowns)
    its tunable parameters, in table order (None: not declared)."""
    if v.depends is None and v.depends_on_states is None:
        return None
    names = set(v.depends or []) | set(v.depends_on_states or []) | set((v.depends_on_parameters or []) if parameters else [])
    return [x.name for x in iface.variables if x.name in names]


def initial_unknowns(iface: ModelInterface) -> list[Variable]:
    """Exactly the set FMI 2.0 (section 2.2.8) and 3.0 (2.4.8) require: outputs with initial
    approx/calculated, calculated parameters and, for Model Exchange, the continuous states and
    state derivatives with initial approx/calculated; each once, in table order."""
    me = set(iface.states) | set(iface.derivatives)
    return [v for v in iface.variables
            if (v.causality == "output" and v.initial in ("approx", "calculated")) or v.causality == "calculatedParameter"
            or (v.name in me and v.initial in ("approx", "calculated"))]
