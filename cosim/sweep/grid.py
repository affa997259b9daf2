"""The parameter points and run lists of sweeps over FMU parameters: --grid and --random parsed
(`parse_grid`, `parse_random`), expanded into points (`expand`), turned into RunSpecs
(`sweep_specs`) and checked against the FMUs (`check_parameters`).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.fmu import store as fmu_store
from l1_pneumatic_cosim.loop import Scenario, controller_spec
from l1_pneumatic_cosim.loop.overrides import AssignmentError, parse_assignment
from l1_pneumatic_cosim.sweep.runs import RunSpec, SweepError, description

@dataclass(frozen=True)
class GridAxis:
    """--grid NAME=SPEC: the values of one parameter ("role.name") in a Cartesian grid."""
    name: str
    values: tuple
    log: bool = False             # geometric spacing (plots use a log axis)


@dataclass(frozen=True)
class RandomAxis:
    """--random NAME=LO:HI[:log]: independent uniform (or log-uniform) draws in [LO, HI]."""
    name: str
    lo: float
    hi: float
    log: bool = False


def _split_assignment(text: str, option: str) -> tuple[str, str]:
    try:
        return parse_assignment(text, option, "fmu.variable=..., e.g. plant.M=8.5:25.5:5")
    except AssignmentError as e:
        raise SweepError(str(e)) from None


def _number(text: str, what: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise SweepError(f"{what}: not a number: {text!r}") from None
    if not math.isfinite(x):
        raise SweepError(f"{what}: not finite: {text!r}")
    return x


def parse_value(text: str):
    """A grid value: an int for integer literals, a float for other numbers, else the text
    (e.g. true / false for Boolean parameters); the FMU's type decides in the end."""
    t = text.strip()
    try:
        return int(t)
    except ValueError:
        pass
    try:
        return float(t)
    except ValueError:
        return t


def parse_grid(text: str) -> GridAxis:
    """NAME=V1,V2,...  (a list; one value fixes the parameter)
       NAME=LO:HI:N     (N values evenly spaced from LO to HI)
       NAME=LO:HI:N:log (N values geometrically spaced, LO and HI > 0)"""
    name, spec = _split_assignment(text, "--grid")
    if ":" not in spec:
        values = tuple(parse_value(v) for v in spec.split(",") if v.strip())
        if not values:
            raise SweepError(f"bad --grid {text!r}: no values")
        return GridAxis(name, values)
    parts = spec.split(":")
    if len(parts) not in (3, 4) or (len(parts) == 4 and parts[3].strip().lower() not in ("log", "lin")):
        raise SweepError(f"bad --grid {text!r}: expected LO:HI:N or LO:HI:N:log")
    lo, hi = _number(parts[0], f"--grid {name}"), _number(parts[1], f"--grid {name}")
    try:
        n = int(parts[2])
    except ValueError:
        n = 0
    if n < 1:
        raise SweepError(f"bad --grid {text!r}: N = {parts[2]!r} must be a whole number >= 1")
    log = len(parts) == 4 and parts[3].strip().lower() == "log"
    if log:
        if lo <= 0 or hi <= 0:
            raise SweepError(f"bad --grid {text!r}: a log grid needs LO, HI > 0")
        values = np.geomspace(lo, hi, n) if n > 1 else np.array([lo])
    else:
        values = np.linspace(lo, hi, n) if n > 1 else np.array([lo])
    return GridAxis(name, tuple(float(v) for v in values), log)


def parse_random(text: str) -> RandomAxis:
    """NAME=LO:HI (uniform) or NAME=LO:HI:log (log-uniform, LO > 0)."""
    name, spec = _split_assignment(text, "--random")
    parts = spec.split(":")
    if len(parts) not in (2, 3) or (len(parts) == 3 and parts[2].strip().lower() not in ("log", "lin")):
        raise SweepError(f"bad --random {text!r}: expected LO:HI or LO:HI:log")
    lo, hi = _number(parts[0], f"--random {name}"), _number(parts[1], f"--random {name}")
    log = len(parts) == 3 and parts[2].strip().lower() == "log"
    if not lo < hi:
        raise SweepError(f"bad --random {text!r}: need LO < HI")
    if log and lo <= 0:
        raise SweepError(f"bad --random {text!r}: a log-uniform range needs LO > 0")
    return RandomAxis(name, lo, hi, log)


def expand(grid: Sequence[GridAxis] = (), random: Sequence[RandomAxis] = (), samples: int = 0, seed: int = 0,
           integer: Iterable[str] = ()) -> list[dict]:
    """The parameter points of a sweep: the Cartesian product of the grid axes (the last axis
    varies fastest) times `samples` random points (the same draws at every grid point). The
    draws are made per axis, in order, from numpy's default_rng(seed); parameters named in
    `integer` get uniform integers in [ceil(LO), floor(HI)]. Each point: {name: value}, plus
    "sample" (0..samples-1) when there are random axes."""
    names = [a.name for a in grid] + [a.name for a in random]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise SweepError(f"parameter {sorted(dup)[0]} is swept twice")
    if random and samples < 1:
        raise SweepError("--random needs --samples N (N >= 1)")
    if samples and not random:
        raise SweepError("--samples needs at least one --random parameter")
    integer = set(integer)
    rng = np.random.default_rng(seed)
    draws: dict[str, np.ndarray] = {}
    for a in random:
        if a.name in integer:
            lo, hi = math.ceil(a.lo), math.floor(a.hi)
            if lo > hi:
                raise SweepError(f"--random {a.name}: no integer in [{a.lo:g}, {a.hi:g}]")
            draws[a.name] = rng.integers(lo, hi + 1, size=samples)
        elif a.log:
            draws[a.name] = np.exp(rng.uniform(math.log(a.lo), math.log(a.hi), size=samples))
        else:
            draws[a.name] = rng.uniform(a.lo, a.hi, size=samples)
    points = []
    for combo in itertools.product(*(a.values for a in grid)):
        base = dict(zip((a.name for a in grid), combo))
        if not random:
            points.append(base)
            continue
        for i in range(samples):
            p = dict(base)
            for a in random:
                x = draws[a.name][i]
                p[a.name] = int(x) if a.name in integer else float(x)
            p["sample"] = i
            points.append(p)
    return points


TRAJECTORY_CHOICES = ("0.2pi", "0.4pi", "both")
PERTURBATION_CHOICES = ("on", "off", "both")


def sweep_specs(controller: str, points: Sequence[dict], *, trajectories=("0.2pi", "0.4pi"),
                perturbations=(True,), fixed: dict | None = None, base: Scenario = Scenario(),
                fmu_dir=None, interfaces: dict | None = None) -> tuple[list[RunSpec], list[dict]]:
    """The runs of a general sweep: every point x trajectory x perturbation (innermost), with
    the `fixed` parameters ("role.name" -> value, --set) under the swept ones, on the time grid,
    events and input-derivative setting of `base`; interfaces: RunSpec's fmi_version,
    plant_interface, me_tolerance. Returns the
    specs and, per run, its description columns (run, sample, trajectory, perturbation and
    every parameter as "role.name")."""
    fixed = dict(fixed or {})
    specs, meta = [], []
    for point in points:
        values = {**fixed, **{k: v for k, v in point.items() if k != "sample"}}
        clash = set(fixed) & set(point)
        if clash:
            raise SweepError(f"parameter {sorted(clash)[0]} is both --set and swept")
        ctrl = tuple(sorted((k.split(".", 1)[1], v) for k, v in values.items() if k.startswith("controller.")))
        plant = tuple(sorted((k.split(".", 1)[1], v) for k, v in values.items() if k.startswith("plant.")))
        for traj, pert in itertools.product(trajectories, perturbations):
            scenario = replace(base, trajectory=traj, perturbation=bool(pert))
            specs.append(RunSpec(controller, scenario, params=ctrl, plant=plant,
                                 fmu_dir=None if fmu_dir is None else str(fmu_dir), **(interfaces or {})))
            meta.append({"run": len(meta), **({"sample": point["sample"]} if "sample" in point else {}),
                         "trajectory": traj, "perturbation": bool(pert), **values})
    return specs, meta


def check_parameters(controller: str, values: dict[str, Sequence], fmu_paths: dict[str, Path]) -> dict[str, str]:
    """Checks every "role.name" of a sweep against the FMUs (each value, or the bounds of a
    random range, converted to the parameter's type and held to its declared range):
    SweepError naming the valid parameters or the range. Returns name -> FMI type."""
    models = {"plant": fmu_store.PLANT, "controller": controller_spec(controller).model}
    types = {}
    for ref, vals in values.items():
        role, name = ref.split(".", 1)
        desc = description(role, str(fmu_paths[models[role]]))
        try:
            for v in vals:
                desc.check_range(name, desc.convert(name, v))
        except CosimError as e:
            raise SweepError(str(e)) from None
        types[ref] = desc.variables[name].type
    return types
