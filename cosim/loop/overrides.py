"""Parameter assignments "role.name=value" (the command line's --set, a sweep's axes).

The text of a value is converted by the FMU that owns the parameter (l1_pneumatic_cosim.master checks the
name and the type against its model description), so this module checks only the shape.
"""
from __future__ import annotations

from typing import Iterable

from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.loop.wiring import ROLES


class AssignmentError(CosimError, ValueError):
    """A malformed "role.name=value"; one line."""


EXAMPLE = "fmu.variable=value, e.g. plant.M=25"


def parse_assignment(item: str, option: str = "--set", expected: str = EXAMPLE) -> tuple[str, str]:
    """ "plant.M=25" -> ("plant.M", "25"), checking the shape and the role."""
    key, sep, value = item.partition("=")
    role, dot, name = key.strip().partition(".")
    if not sep or not dot or not role or not name.strip() or not value.strip():
        raise AssignmentError(f"bad {option} {item!r}: expected {expected}")
    if role not in ROLES:
        raise AssignmentError(f"bad {option} {item!r}: unknown FMU {role!r}; choose from {', '.join(ROLES)}")
    return f"{role}.{name.strip()}", value.strip()


def parse_assignments(items: Iterable[str] | None, option: str = "--set") -> dict[str, str]:
    """["plant.M=25", ...] -> {"plant.M": "25"}; the FMU converts the text. A name given twice is
    an error (the last would silently win)."""
    out: dict[str, str] = {}
    for item in items or []:
        ref, value = parse_assignment(item, option)
        if ref in out:
            raise AssignmentError(f"{option} {ref} is given twice ({out[ref]} and {value})")
        out[ref] = value
    return out


def parse_event(item: str, option: str = "--at") -> tuple[float, str, str]:
    """ "7.5:plant.M=34" -> (7.5, "plant.M", "34"): the parameter set at t = 7.5 s."""
    when, colon, assignment = item.partition(":")
    try:
        t = float(when)
    except ValueError:
        t = float("nan")
    if not colon or not (t == t and abs(t) != float("inf")):
        raise AssignmentError(f"bad {option} {item!r}: expected T:fmu.variable=value, e.g. 7.5:plant.M=34")
    ref, value = parse_assignment(assignment, option, "T:fmu.variable=value, e.g. 7.5:plant.M=34")
    return t, ref, value


def parse_events(items: Iterable[str] | None, option: str = "--at") -> tuple[tuple[float, str, str], ...]:
    """The events in the order given (the Scenario that takes them checks their times and
    refuses a parameter set twice at one time: l1_pneumatic_cosim.loop.scenario.normal_events)."""
    return tuple(parse_event(item, option) for item in items or [])
