"""What the controller is given to measure (docs/model.md sections 1.6 and 2.8): the sensings of
the closed loop, each a set of plant sensor parameters and the controller's `sensing` mode.

- "exact": the controller takes the plant's exact y, v and a (today's comparison; no bench
  measures v and a).
- "bench": a bench's sensors, the position at 1 um resolution and the pressures with 200 Pa rms
  noise; the controller takes y, p_P, p_N and the reference and estimates v and a itself.
- "noisy-bench": the bench plus 2 um rms noise on the position (before the quantisation).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

from l1_pneumatic_cosim.errors import CosimError


@dataclass(frozen=True)
class Sensing:
    name: str
    label: str                                     # for table rows
    plant: Mapping[str, float] = field(default_factory=dict)   # sensor parameters of the plant FMU
    controller_mode: int = 0                       # the controller FMUs' `sensing` parameter


#: the plant inputs of the controllers that bench sensing estimates instead of taking
ESTIMATED = ("v", "a")

BENCH_SENSORS = {"y_resolution": 1e-6, "p_noise_std": 200.0}
SENSINGS = {
    "exact": Sensing("exact", "exact v and a (plant states; not measurable on a bench)"),
    "bench": Sensing("bench", "bench sensing (y at 1 um, pressures 200 Pa rms; v, a estimated)", BENCH_SENSORS, 1),
    "noisy-bench": Sensing("noisy-bench", "noisy bench (bench + 2 um rms on y; v, a estimated)",
                           {**BENCH_SENSORS, "noise_std": 2e-6}, 1),
}


def sensing(name: str) -> Sensing:
    try:
        return SENSINGS[name]
    except KeyError:
        raise CosimError(f"unknown sensing {name!r}; choose from {', '.join(SENSINGS)}") from None
