"""How plant and controller are connected (docs/model.md section 4): the roles, the signals
that cross, and the connections. The closed loop (l1_pneumatic_cosim.loop.closed_loop), the
SSP package and the cross-check files all wire it with `default_connections`.
"""
from __future__ import annotations

from typing import Iterable

from l1_pneumatic_cosim.loop.scenario import REFERENCE_SIGNALS
from l1_pneumatic_cosim.loop.sensing import ESTIMATED

PLANT, CONTROLLER = "plant", "controller"   # the roles
ROLES = (PLANT, CONTROLLER)
PLANT_OUTPUTS = ("y", "v", "a", "p_P", "p_N")


def default_connections(controller_inputs: Iterable[str], bench_sensing: bool = False) -> list[tuple[str, str]]:
    """plant y, v, a, p_P, p_N -> controller; controller u -> plant u; F_ext -> plant;
    the reference signals -> controller. Only inputs the controller has are wired; a controller
    in bench sensing gets no v and a (it estimates them), so the exchange is u, y, the pressures
    and the perturbation force."""
    inputs = set(controller_inputs) - (set(ESTIMATED) if bench_sensing else set())
    conns = [(f"{PLANT}.{n}", f"{CONTROLLER}.{n}") for n in PLANT_OUTPUTS if n in inputs]
    conns.append((f"{CONTROLLER}.u", f"{PLANT}.u"))
    conns.append(("F_ext", f"{PLANT}.F_ext"))
    conns += [(n, f"{CONTROLLER}.{n}") for n in REFERENCE_SIGNALS if n in inputs]
    return conns
