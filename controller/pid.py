"""Python reference of the PID / PI baselines (docs/model.md section 3).

    e   = yr - y
    u_k = clamp(Kp*e + Ki*I + Kd*(yr' - v), -u_max, u_max)     direct feedthrough
    I  += Ts*e   unless u_k is saturated and e has the sign of u_k (conditional integration)

The derivative term uses the velocity input (yr' - v = e'), or in bench sensing the estimate of
the observer of controller/observer.py from y and u, not a numerical derivative.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from l1_pneumatic_cosim.controller.observer import Observer

PID_INPUTS = ("y_ref", "y_ref_d", "y", "v")


@dataclass
class PIDParams:
    Kp: float = 250.0
    Ki: float = 40.0
    Kd: float = 15.0
    u_max: float = 10.0   # V
    Ts: float = 1e-3      # s
    sensing: int = 1      # 1 (the FMU's default): bench, v estimated from y and u; 0: v is an input (the exact state)
    obs_w0: float = 100.0  # bench: observer bandwidth (rad/s)
    Omega_n: float = 28.0  # bench: the observer's nominal input gain (m/s^3/V)


#: the paper's PI baseline
PI_PARAMS = PIDParams(Kp=250.0, Ki=50.0, Kd=0.0)


class PIDController:
    """PID with conditional integration; the integrator I is the only state (I_0 = 0)."""

    def __init__(self, params: PIDParams | None = None):
        self.params = params if params is not None else PIDParams()
        self.reset()

    def reset(self) -> None:
        self.I = 0.0
        self.observer = Observer(self.params.obs_w0, self.params.Ts, 3)   # bench sensing

    def _velocity(self, y, v) -> float:
        """The input v, or in bench sensing the observer's estimate of the current sample."""
        return float(self.observer.estimate(y)[1]) if self.params.sensing == 1 else float(v)

    def _raw(self, y_ref, y_ref_d, y, v) -> tuple[float, float]:
        p = self.params
        e = float(y_ref) - float(y)
        return e, p.Kp * e + p.Ki * self.I + p.Kd * (float(y_ref_d) - self._velocity(y, v))

    def output(self, y_ref, y_ref_d, y, v) -> float:
        """u_k from the current inputs and the current I; does not change the state."""
        p = self.params
        _, raw = self._raw(y_ref, y_ref_d, y, v)
        return min(max(raw, -p.u_max), p.u_max)

    def update(self, y_ref, y_ref_d, y, v) -> float:
        """Advance I by one sample with the inputs at t_k; returns the u_k that was applied."""
        p = self.params
        e, raw = self._raw(y_ref, y_ref_d, y, v)
        u = min(max(raw, -p.u_max), p.u_max)
        # Freeze only while pushing further into the limit; e of the other sign integrates,
        # which is what brings u back out of saturation.
        saturated = abs(raw) >= p.u_max
        if not (saturated and e * u > 0.0):
            self.I = self.I + p.Ts * e
        if p.sensing == 1:
            self.observer.correct(y)
            self.observer.predict(p.Omega_n * u)
        return u

    def run(self, inputs: dict, reset: bool = True) -> dict:
        """Feed recorded inputs (keys PID_INPUTS, equal-length arrays).

        Returns {"u": u_k at each sample, "I": the integrator *before* update k (the value
        used in u_k)}. With reset=True (default) the controller is reset first.
        """
        if reset:
            self.reset()
        cols = [np.asarray(inputs[name], dtype=float) for name in PID_INPUTS]
        n = len(cols[0])
        if any(c.shape != (n,) for c in cols):
            raise ValueError("inputs must be 1-D arrays of equal length")
        u, I = np.empty(n), np.empty(n)
        for k, row in enumerate(zip(*(c.tolist() for c in cols))):
            I[k] = self.I
            u[k] = self.update(*row)
        return {"u": u, "I": I}
