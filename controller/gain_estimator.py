"""Python reference of variant 6's gain estimator (docs/model.md section 2.9): the plant's
high-frequency gain from a sine dither with lock-in detection, its low-frequency velocity gain
from a regression, and the model gain of the bench observer that follows from them.

Per fresh sample k, with y the measured position, y_r the reference and u_k the command applied
over the sample (dither included), and every filter a first-order section with c = e^(-w Ts):

    high-pass   HP(x)_k = c (HP(x)_k-1 + x_k - x_k-1),        low-pass  LP(x)_k = c LP(x)_k-1 + (1 - c) x_k

    lock-in     X = LP_tau(LP_tau(A(HP(HP(HP(x))) e^(-j theta_k)))) for x = y - y_r and x = u, with
                theta_k = 2 pi phase_k / dither_N and A(z)_k = (z_k + ... + z_k-N+1) / N the average over
                one dither period (N = dither_N; the terms before the first sample are 0);
                lockin_comb = 0: X = LP_tau(LP_tau(HP(HP(x)) e^(-j theta_k)));
                gain_hf = (2 pi / (dither_N Ts))^3 |Y| / |U|
    velocity    w = HP(LP(LP(x))) for x = (y_k - y_k-1)/Ts, x = u and x = (dp_k - dp_k-1)/Ts, dp = p_P - p_N
                in bar; with <a b> = LP_vel_tau(w_a w_b), the least-squares slope on u of w_v on (w_u, w_p):
                gain_vel = (<v u><p p> - <v p><u p>) / (<u u><p p> - <u p>^2)   (vel_pressure = 1), or
                gain_vel = <v u> / <u u>   (vel_pressure = 0, or while <u u><p p> - <u p>^2 <= DET_MIN <u u><p p>:
                on u alone)
    hunting     c = LP_hunt_lp(LP_hunt_lp(r_k - r_k-1)), chatter = sqrt(LP_hunt_tau(c^2)), r the law's command
                before the dither (0 change at the first sample); after gain_warmup, with hunt_floor > Omega_lo:
                floor_k = hunt_floor - (hunt_floor - floor_k-1) e^(-Ts/hunt_rise) while chatter > hunt_level,
                else floor_k = Omega_lo + (floor_k-1 - Omega_lo) e^(-Ts/hunt_fall); floor starts at Omega_lo
    model gain  after gain_warmup: Omega_k+1 = LP_model_tau(clamp(max(k_vel gain_vel, k_hf gain_hf, floor),
                Omega_lo, Omega_hi)), from Omega_n

The first sample sets the filters' previous inputs to its own values (no start-up step). This
module is written from those equations with Python complex numbers and plain floats; the FMU's C
code (fmu_src/L1FuzzyController/model.c) is tested against it, and the equations against a
known plant (tests/test_l1_variant6.py).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

#: pressures in bar, as the fuzzy basis of the L1 laws (controller.l1_fuzzy) takes them too
PA_PER_BAR = 1e5
#: the longest dither period (samples) that the FMU's one-period average holds: dither_N's max in model.toml
#: (the FMU's ring is sized by it there; tests/test_l1_variant6.py holds this copy to it)
DITHER_N_MAX = 256
#: the two-regressor least squares' singularity guard: its determinant relative to <u u><p p>
DET_MIN = 1e-9


class _HighPass:
    def __init__(self, c: float):
        self.c, self.x_prev, self.y, self.started = c, 0.0, 0.0, False

    def __call__(self, x: float) -> float:
        if not self.started:
            self.x_prev, self.started = x, True
        self.y = self.c * (self.y + (x - self.x_prev))
        self.x_prev = x
        return self.y


class _LowPass:
    def __init__(self, c: float, start=0.0):
        self.c, self.y = c, start

    def __call__(self, x):
        self.y = self.c * self.y + (1.0 - self.c) * x
        return self.y


@dataclass
class GainEstimatorParams:
    Ts: float = 1e-3
    dither_A: float = 0.05      # V
    dither_N: int = 64          # samples per period
    lockin_tau: float = 0.25    # s, each of the two low-passes of the lock-in
    lockin_hp: float = 30.0     # rad/s, the high-passes before it
    lockin_comb: int = 1        # 1: three high-passes and the one-period average; 0: two, no average
    vel_lp: float = 10.0        # rad/s, the two low-passes of the velocity regression
    vel_hp: float = 0.5         # rad/s, its high-pass
    vel_tau: float = 4.0        # s, its forgetting
    k_vel: float = 720.0        # 1/s^2, model gain per velocity gain
    vel_pressure: int = 1       # 1: the pressure rate is a second regressor of the velocity gain
    k_hf: float = 0.38          # model gain floor per high-frequency gain
    gain_warmup: float = 1.0    # s
    model_tau: float = 0.3      # s
    Omega_n: float = 40.0       # start of the model gain
    Omega_lo: float = 2.8
    Omega_hi: float = 280.0
    hunt_floor: float = 40.0    # the model gain the floor rises to while the command hunts (<= Omega_lo: none)
    hunt_level: float = 0.04    # V, the chatter above which the command hunts
    hunt_lp: float = 250.0      # rad/s, the two low-passes on the change of the law's command
    hunt_tau: float = 0.3       # s, the chatter's mean square
    hunt_rise: float = 0.05     # s
    hunt_fall: float = 5.0      # s


@dataclass
class GainEstimator:
    p: GainEstimatorParams = field(default_factory=GainEstimatorParams)

    def __post_init__(self):
        self.reset()

    def reset(self) -> None:
        p = self.p
        c = lambda w: math.exp(-w * p.Ts)  # noqa: E731
        self._hp = [[_HighPass(c(p.lockin_hp)) for _ in range(3 if p.lockin_comb == 1 else 2)] for _ in range(2)]
        self._period = [deque([0j] * p.dither_N, maxlen=p.dither_N) for _ in range(2)]
        self._period_sum = [0j, 0j]
        self._lock = [[_LowPass(math.exp(-p.Ts / p.lockin_tau), 0j) for _ in range(2)] for _ in range(2)]
        self._vlp = [[_LowPass(c(p.vel_lp)) for _ in range(2)] for _ in range(2)]
        self._vhp = [_HighPass(c(p.vel_hp)) for _ in range(2)]
        self._vlp.append([_LowPass(c(p.vel_lp)) for _ in range(2)])          # the pressure rate's
        self._vhp.append(_HighPass(c(p.vel_hp)))
        self._sums = {k: _LowPass(math.exp(-p.Ts / p.vel_tau)) for k in ("vu", "uu", "vp", "up", "pp")}
        self._model = _LowPass(math.exp(-p.Ts / p.model_tau), p.Omega_n)
        self.gain_hf = self.gain_vel = 0.0
        self._hunt_lp = [_LowPass(c(p.hunt_lp)) for _ in range(2)]
        self._hunt_power = _LowPass(math.exp(-p.Ts / p.hunt_tau))
        self._c_rise, self._c_fall = math.exp(-p.Ts / p.hunt_rise), math.exp(-p.Ts / p.hunt_fall)
        self._raw_prev = None
        self.chatter, self.floor = 0.0, p.Omega_lo
        self.Omega = p.Omega_n
        self.n_fresh = 0
        self.phase = 0
        self._y_prev = self._dp_prev = None

    def phasor(self) -> complex:
        """e^(-j theta) of the current phase, theta = 2 pi phase / dither_N."""
        theta = 2.0 * math.pi * self.phase / self.p.dither_N
        return complex(math.cos(theta), -math.sin(theta))

    def dither(self) -> float:
        """Advances the phase and returns the dither for the next command."""
        self.phase = (self.phase + 1) % self.p.dither_N
        return self.p.dither_A * math.sin(2.0 * math.pi * self.phase / self.p.dither_N)

    def _hunting(self, raw: float, warm: bool) -> None:
        """The chatter of the law's command raw and, once warm, the floor it moves."""
        p = self.p
        du = 0.0 if self._raw_prev is None else raw - self._raw_prev
        z = self._hunt_lp[1](self._hunt_lp[0](du))
        self.chatter = math.sqrt(self._hunt_power(z * z))
        self._raw_prev = raw
        if not warm or not p.hunt_floor > p.Omega_lo:
            return
        if self.chatter > p.hunt_level:
            self.floor = p.hunt_floor - (p.hunt_floor - self.floor) * self._c_rise
        else:
            self.floor = p.Omega_lo + (self.floor - p.Omega_lo) * self._c_fall

    def update(self, y: float, y_ref: float, u: float, phasor: complex, dp: float = 0.0,
               raw: float | None = None) -> float:
        """Takes one fresh sample (dp: p_P - p_N in Pa; raw: the law's next command before the dither,
        None: no hunting floor); returns the model gain."""
        p = self.p
        mags = []
        for i, x in enumerate((y - y_ref, u)):
            for hp in self._hp[i]:
                x = hp(x)
            z = x * phasor
            if p.lockin_comb == 1:        # the running sum of the last dither period's products
                self._period_sum[i] = self._period_sum[i] + (z - self._period[i][0])
                self._period[i].append(z)
                z = self._period_sum[i] / p.dither_N
            z = self._lock[i][1](self._lock[i][0](z))
            mags.append(math.sqrt(z.real * z.real + z.imag * z.imag))   # as C does (abs() is hypot)
        if p.dither_A > 0.0 and mags[1] > 0.0:
            w = 2.0 * math.pi / (p.dither_N * p.Ts)
            self.gain_hf = ((w * w) * w) * (mags[0] / mags[1])
        dp = dp / PA_PER_BAR
        v = 0.0 if self._y_prev is None else (y - self._y_prev) / p.Ts
        dp_rate = 0.0 if self._dp_prev is None else (dp - self._dp_prev) / p.Ts
        signals = (v, u, dp_rate) if p.vel_pressure == 1 else (v, u)
        w = dict(zip("vup", (self._vhp[i](self._vlp[i][1](self._vlp[i][0](x))) for i, x in enumerate(signals))))
        S = {k: self._sums[k](w[k[0]] * w[k[1]]) for k in self._sums if set(k) <= set(w)}
        det = S["uu"] * S["pp"] - S["up"] * S["up"] if p.vel_pressure == 1 else 0.0
        if p.vel_pressure == 1 and det > DET_MIN * S["uu"] * S["pp"]:
            self.gain_vel = (S["vu"] * S["pp"] - S["vp"] * S["up"]) / det
        elif S["uu"] > 0.0:          # on u alone: vel_pressure 0, or pressures that do not move
            self.gain_vel = S["vu"] / S["uu"]
        warm = (self.n_fresh + 1) * p.Ts > p.gain_warmup
        if raw is not None:
            self._hunting(raw, warm)
        self._y_prev, self._dp_prev = y, dp
        self.n_fresh += 1
        if warm:
            need = max(max(p.k_vel * self.gain_vel, p.k_hf * self.gain_hf), self.floor)
            self.Omega = self._model(min(max(need, p.Omega_lo), p.Omega_hi))
        return self.Omega
