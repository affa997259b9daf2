"""A closed-loop experiment's external side (docs/model.md section 4): the reference trajectory
with its exact derivatives, the perturbation force, the time grid and the metric window.

Every closed loop of the project takes its signals from `Scenario.signals()`: `cosim run`,
`paper`, `sweep`, `study`, the SSP package, the cross-check files, the benchmark (its C loop
reads them from a file this module's functions fill) and the tests.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.loop.metrics import WINDOW
from l1_pneumatic_cosim.loop.sensing import sensing as sensing_of

#: trajectory name -> omega / pi (y_ref = A sin(omega t))
TRAJECTORIES = {"0.2pi": 0.2, "0.4pi": 0.4}
REFERENCE_SIGNALS = ("y_ref", "y_ref_d", "y_ref_dd", "y_ref_ddd")
EXTERNAL_SIGNALS = (*REFERENCE_SIGNALS, "F_ext")


def trajectory_text(trajectory: str) -> str:
    """A trajectory's name as tables, titles and the study's text write it: "0.2pi" -> "0.2π"."""
    return trajectory.replace("pi", "π")


def trajectory_of(omega: float) -> str:
    """The trajectory name of a reference frequency omega (rad/s)."""
    for name, w_over_pi in TRAJECTORIES.items():
        if abs(omega - w_over_pi * np.pi) <= 1e-12 * omega:
            return name
    raise CosimError(f"omega = {omega:g} rad/s is not a trajectory ({', '.join(TRAJECTORIES)} rad/s)")


#: how far (relative) an event's time may be from its communication point, as the master's grid
EVENT_TIME_RTOL = 1e-9


def normal_events(events, start: float, stop: float, step: float) -> tuple[tuple[float, str, object], ...]:
    """A run's parameter changes in their one form, checked before any work (CosimError):
    ((t, "role.name", value), ...) in the order given, t a float on a communication point of
    [start, stop] at `step` with a step after it, the same parameter at most once per time. The
    value stays as given (the FMU converts text); the master checks the name against the FMU."""
    out, seen = [], {}
    for event in events:
        try:
            t, ref, value = event
            t = float(t)
        except (TypeError, ValueError):
            raise CosimError(f"an event is (t, \"role.name\", value), not {event!r}") from None
        role, dot, name = str(ref).partition(".")
        if not (role and dot and name):
            raise CosimError(f"event at t = {t:g} s: {ref!r} is not \"role.name\" (e.g. plant.M)")
        k = round((t - start) / step) if math.isfinite(t) else -1
        if not (0 <= k * step <= stop - start + EVENT_TIME_RTOL * step) \
                or abs(start + k * step - t) > EVENT_TIME_RTOL * max(1.0, abs(t)):
            raise CosimError(f"event {ref} at t = {t:g} s: not a communication point of [{start:g}, {stop:g}] "
                             f"at steps of {step:g} s")
        if abs(start + k * step - stop) <= EVENT_TIME_RTOL * max(1.0, abs(stop)):
            raise CosimError(f"event {ref} at t = {t:g} s: the last communication point has no step after it")
        if (k, ref) in seen:
            raise CosimError(f"{ref} is set twice at t = {t:g} s ({seen[k, ref]} and {value})")
        seen[k, ref] = value
        out.append((t, str(ref), value))
    return tuple(out)


@dataclass(frozen=True)
class Scenario:
    """The external side of one closed-loop run (docs/model.md section 4), in SI units:
    the reference y_ref = amplitude sin(omega t) (m; trajectory "0.2pi" or "0.4pi": omega in
    rad/s), the perturbation F_ext = F_amp tanh(5 sin(2 pi f_F t)) (N, Hz; off: 0), the time
    grid start, stop, step (s; the communication points), the metric window (s), whether the
    master passes dF_ext/dt to the plant (input_derivatives), events: (t in s,
    "role.parameter", value) changes of tunable parameters at the point t, before its step
    (normal_events), and sensing: what the controller measures (l1_pneumatic_cosim.loop.sensing).
    Every field is recorded in a run's request (l1_pneumatic_cosim.loop.request) and replayed from it."""
    trajectory: str = "0.2pi"
    perturbation: bool = True
    amplitude: float = 0.05        # m
    F_amp: float = 200.0           # N
    f_F: float = 0.15              # Hz
    start: float = 0.0
    stop: float = 15.0
    step: float = 1e-3
    window: tuple[float, float] = WINDOW
    #: pass dF_ext/dt to FMUs that interpolate inputs (the plant), so that F_ext is not held
    input_derivatives: bool = True
    #: parameter changes during the run: (t, "role.parameter", value), at the point t before its step
    events: tuple = ()
    #: what the controller measures: a key of l1_pneumatic_cosim.loop.sensing.SENSINGS (exact, bench, noisy-bench)
    sensing: str = "bench"

    def __post_init__(self):
        if self.trajectory not in TRAJECTORIES:
            raise CosimError(f"unknown trajectory {self.trajectory!r}; choose from {', '.join(TRAJECTORIES)}")
        sensing_of(self.sensing)  # an unknown name is an error here, before any work
        object.__setattr__(self, "events", normal_events(self.events, self.start, self.stop, self.step))

    def event_points(self) -> dict[int, list[tuple[str, object]]]:
        """The events by the index k of their communication point t_k (in the order given)."""
        out: dict[int, list[tuple[str, object]]] = {}
        for t, ref, value in self.events:
            out.setdefault(round((t - self.start) / self.step), []).append((ref, value))
        return out

    @property
    def omega(self) -> float:
        return TRAJECTORIES[self.trajectory] * np.pi

    @property
    def force_amplitude(self) -> float:
        """The perturbation's amplitude in this run (0 without the perturbation)."""
        return self.F_amp if self.perturbation else 0.0

    def metric_window(self) -> tuple[float, float]:
        """The metric window clipped to the run; a run that ends before it or at its start (whose
        clipped window would be one sample) uses the whole run."""
        lo, hi = max(self.window[0], self.start), min(self.window[1], self.stop)
        return (lo, hi) if lo < hi else (self.start, self.stop)

    def signals(self) -> dict[str, Callable[[np.ndarray], np.ndarray]]:
        """Vectorised functions of t: the reference, its exact derivatives, and F_ext."""
        A, w = self.amplitude, self.omega
        F_amp, f_F = self.force_amplitude, self.f_F
        return {
            "y_ref": lambda t: A * np.sin(w * t),
            "y_ref_d": lambda t: A * w * np.cos(w * t),
            "y_ref_dd": lambda t: -A * w * w * np.sin(w * t),
            "y_ref_ddd": lambda t: -A * w ** 3 * np.cos(w * t),
            "F_ext": (lambda t: F_amp * np.tanh(5 * np.sin(2 * np.pi * f_F * t))) if F_amp
                     else (lambda t: np.zeros_like(t)),
        }

    def derivatives(self) -> dict[str, Callable[[np.ndarray], np.ndarray]]:
        """The exact time derivatives of the signals (for FMU inputs that interpolate)."""
        A, w = self.amplitude, self.omega
        F_amp, wF = self.force_amplitude, 2 * np.pi * self.f_F

        def dF(t):
            z = np.tanh(5 * np.sin(wF * t))
            return F_amp * (1.0 - z * z) * 5 * wF * np.cos(wF * t)
        return {
            "y_ref": lambda t: A * w * np.cos(w * t),
            "y_ref_d": lambda t: -A * w * w * np.sin(w * t),
            "y_ref_dd": lambda t: -A * w ** 3 * np.cos(w * t),
            "y_ref_ddd": lambda t: A * w ** 4 * np.sin(w * t),
            "F_ext": dF if F_amp else (lambda t: np.zeros_like(t)),
        }

    def input_derivative_signals(self) -> dict[str, Callable[[np.ndarray], np.ndarray]]:
        """What the master passes as input derivatives: derivatives() if input_derivatives, else none."""
        return self.derivatives() if self.input_derivatives else {}

    def times(self) -> np.ndarray:
        """The communication points t_k = start + k h, k = 0 .. n (the master's time grid)."""
        n = int(round((self.stop - self.start) / self.step))
        return self.start + np.arange(n + 1) * self.step

    def sampled(self, t: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The external signals at the times t (default: the communication points)."""
        t = self.times() if t is None else np.asarray(t, dtype=float)
        return {name: np.asarray(f(t), dtype=float) * np.ones_like(t) for name, f in self.signals().items()}
