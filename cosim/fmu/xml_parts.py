"""What the FMI 2.0 and FMI 3.0 modelDescription.xml renderings (l1_pneumatic_cosim.fmu.description2
and .description3) share: lxml elements with attributes in order, numbers as the schemas want
them, the unit definitions and log categories, start values and bounds, enumeration items, and
the GUID of a rendered description.
"""
from __future__ import annotations

import hashlib
import uuid

from lxml import etree

from l1_pneumatic_cosim.fmu.interface import Enumeration, ModelInterface, Variable

XML_DECLARATION = '<?xml version="1.0" encoding="UTF-8"?>'  # lxml would write it with single quotes


def xml_number(x) -> str:
    return repr(float(x)) if isinstance(x, float) else str(x)


def element(parent, tag: str, **attrs) -> etree._Element:
    """A child element (a root if parent is None) with the attributes that are not None, in order."""
    el = etree.Element(tag) if parent is None else etree.SubElement(parent, tag)
    for k, v in attrs.items():
        if v is not None:
            el.set(k, v if isinstance(v, str) else xml_number(v))
    return el


def unit_definitions(root, units: list[dict]) -> None:
    """<UnitDefinitions> (the same in FMI 2.0 and 3.0), where there are units: the schema wants at
    least one child."""
    if units:
        unit_defs = element(root, "UnitDefinitions")
        for u in units:
            unit = element(unit_defs, "Unit", name=u["name"])
            element(unit, "BaseUnit", **u["base"])
            for d in u.get("display", []):
                element(unit, "DisplayUnit", name=d["name"], factor=d["factor"])


def log_categories(root, categories: dict[str, str]) -> None:
    """<LogCategories>: one <Category> per name and description."""
    parent = element(root, "LogCategories")
    for name, description in categories.items():
        element(parent, "Category", name=name, description=description)


def used_types(iface: ModelInterface) -> tuple[list[dict], list[dict]]:
    used_types = [t for t in iface.types if any(v.declared_type == t["name"] for v in iface.variables)]
    used_units = {v.unit for v in iface.variables if v.unit} | {t["unit"] for t in used_types}
    return [u for u in iface.units if u["name"] in used_units], used_types


def start_value(v: Variable) -> str | None:
    if v.start is None:
        return None
    if v.vtype == "Boolean":
        return "true" if v.start else "false"
    return xml_number(float(v.start) if v.vtype == "Real" else int(v.start))


def enumeration_items(parent, enum: Enumeration) -> None:
    """The <Item>s of an enumeration type (the same element in FMI 2.0 and 3.0)."""
    for item in enum.items:
        element(parent, "Item", name=item.name, value=str(item.value), description=item.description)


def bound(v: Variable, b):
    if b is None:
        return None
    return xml_number(float(b)) if v.vtype == "Real" else str(int(b))


def description_guid(text: str) -> str:
    """A GUID that changes exactly when `text` (a description rendered without its own GUID or
    token and date) changes."""
    return "{" + str(uuid.UUID(hashlib.sha256(text.encode()).hexdigest()[:32])) + "}"


def compiled_sources() -> list[str]:
    """The files of sources/ that a tool compiles (the amalgamation all.c includes the rest)."""
    return ["all.c"]
