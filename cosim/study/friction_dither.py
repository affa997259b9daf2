"""A dither against dry friction (docs/tracking-study.md, "Dry friction"): the textbook remedy for
stick-slip, a periodic command that keeps the piston moving so that the slow motion sees the
friction averaged over the dither's cycle, without the Stribeck branch's negative slope. That takes
a dither whose velocity spans the Stribeck range (|v| up to about v_s).

The rows are `l1-bench`'s law with a sine dither on its command: variant 6 with its model gain
frozen at Omega_n 40 (which, without the dither, is l1-bench: tests/test_l1_variant6.py), its
dither_A and dither_N set. This module measures what of a dither reaches the command and the
piston (a Hann-windowed lock-in of the applied u and of the plant's v at the dither's frequency):
probes of 1 V give the piston's velocity per volt at each frequency, so the amplitude that moves it
at v_s, and the lever table runs those amplitudes with friction.
"""
from __future__ import annotations

import functools

import numpy as np

from l1_pneumatic_cosim.loop import Scenario, run_closed_loop
from l1_pneumatic_cosim.study.bench_sensing import badness
from l1_pneumatic_cosim.study.default_runs import DEFAULT, fmu_defaults
from l1_pneumatic_cosim.study.robustness import FRICTION

#: the probes that measure the piston's velocity per volt of dither (amplitude V, period in samples):
#: 1 V at 4, 15.6 and 31 Hz (Ts = 1 ms)
PROBES = ((1.0, 250), (1.0, 64), (1.0, 32))
#: the lever table's dithers: at 4 and 15.6 Hz the amplitude that moves the piston at v_s without
#: friction, from the probes (dither_note prints the velocity each reaches); at 31 Hz it is above u_max
DITHERS = ((2.1, 250), (5.7, 64))
#: the trajectory of the lock-in runs, and the start of their window (s): after the start-up
TRAJECTORY, WINDOW_START = "0.2pi", 1.0
#: the model gain l1-bench holds (its Omega_n)
FROZEN_GAIN = 40.0


def dither_overrides(amplitude: float, period: int) -> dict:
    """The run's overrides of the default: its model gain frozen at l1-bench's, this dither."""
    return {"controller.Omega_lo": FROZEN_GAIN, "controller.Omega_hi": FROZEN_GAIN,
            "controller.dither_A": float(amplitude), "controller.dither_N": int(period)}


def frequency(period: int) -> float:
    """The dither's frequency (Hz) at the controller's sample time."""
    return 1.0 / (period * float(fmu_defaults("controller")["Ts"]))


def dither_what(amplitude: float, period: int) -> str:
    """A row's name in the lever table."""
    return (f"`l1-bench` with a dither of {amplitude:g} V at {frequency(period):.3g} Hz (variant 6, its model gain "
            f"frozen at {FROZEN_GAIN:g}: dither_A {amplitude:g}, dither_N {period})")


#: the lever table's dither rows: (what, controller, overrides), as bench_friction.FRICTION_LEVERS
DITHER_LEVERS = tuple((dither_what(a, n), DEFAULT, dither_overrides(a, n)) for a, n in DITHERS)


def lockin_amplitude(t, x, f: float) -> float:
    """The amplitude of the component of x at f Hz: 2 |sum(w x e^(-j 2 pi f t))| / sum(w), w a Hann
    window (it keeps the slow motion's leakage out)."""
    t, x = np.asarray(t, dtype=float), np.asarray(x, dtype=float)
    w = np.hanning(t.size)
    return float(2.0 * abs(np.sum(w * x * np.exp(-2j * np.pi * f * t))) / np.sum(w))


@functools.lru_cache(maxsize=None)
def motion_at_dither(amplitude: float, period: int, friction: bool) -> dict:
    """The lock-in amplitudes at the dither's frequency over [WINDOW_START, stop] of the applied
    command u (V) and the plant's velocity v (m/s), bench sensing, TRAJECTORY."""
    params = dither_overrides(amplitude, period)
    if friction:
        params.update({f"plant.{k}": v for k, v in FRICTION})
    r = run_closed_loop(DEFAULT, Scenario(trajectory=TRAJECTORY, sensing="bench"), overrides=params,
                        record=("plant.v",))
    t = r.data["time"]
    sel = t >= WINDOW_START
    f = frequency(period)
    return {"u": lockin_amplitude(t[sel], r.data["u"][sel], f), "v": lockin_amplitude(t[sel], r.data["plant.v"][sel], f)}


def needed_amplitude(v_target: float, probe: tuple[float, int]) -> float:
    """The dither amplitude that moves the piston at v_target at the probe's frequency, at the
    probe's velocity per volt without friction (the loop is linear in it there)."""
    amplitude, period = probe
    return amplitude * v_target / motion_at_dither(amplitude, period, False)["v"]


def dither_note(runs: dict, plain: dict) -> str:
    """The paragraph under the lever table. runs: {(what, trajectory): its friction run
    (bench_friction.friction_run)} with the DITHER_LEVERS rows; plain: trajectory -> `l1-bench`'s
    friction run without a dither."""
    v_s = dict(FRICTION)["v_s"]
    u_max = float(fmu_defaults("controller")["u_max"])
    probes = []
    for a, n in PROBES:
        needed = needed_amplitude(v_s, (a, n))
        probes.append(f"{1e3 * motion_at_dither(a, n, False)['v'] / a:.2f} mm/s per volt at {frequency(n):.3g} Hz, "
                      f"so {needed:.1f} V for v_s" + (f", above u_max = {u_max:g} V" if needed > u_max else ""))
    rows = []
    for a, n in DITHERS:
        free, stuck = motion_at_dither(a, n, False), motion_at_dither(a, n, True)
        rows.append(f"{a:g} V at {frequency(n):.3g} Hz moves the piston at {1e3 * free['v']:.1f} mm/s "
                    f"({1e3 * stuck['v']:.1f} mm/s with friction), with {free['u']:.2f} V of it in the command "
                    f"({100 * free['u'] / a:.0f} %: the law takes the rest out)")
    stops = {t: (plain[t]["stick_events"], [runs[(w, t)]["stick_events"] for w, _, _ in DITHER_LEVERS]) for t in plain}
    best = {t: min(badness(runs[(w, t)], t) for w, _, _ in DITHER_LEVERS) for t in plain}
    fewer = any(n < n0 for n0, ns in stops.values() for n in ns)
    return ("**A dither against friction.** A periodic command that keeps the piston moving averages the "
            "friction over its cycle, and with it the Stribeck branch's negative slope, if its velocity spans "
            f"that branch (|v| up to about v_s = {1e3 * v_s:g} mm/s). Probes of 1 V on `l1-bench`'s law "
            "(l1_pneumatic_cosim.study.friction_dither; lock-ins of the plant's v and the applied u at the "
            f"dither's frequency over [{WINDOW_START:g}, 15] s, {TRAJECTORY}, bench sensing, no friction) give "
            + "; ".join(probes) + ". The table's dither rows are those amplitudes: " + "; ".join(rows)
            + ". With friction they stop the piston "
            + "; ".join(f"{'/'.join(map(str, ns))} times at {t}, against {n0} without a dither" for t, (n0, ns)
                        in stops.items())
            + (", no fewer" if not fewer else "")
            + ", and the best of them is " + ", ".join(f"{best[t]:.2f}x its targets at {t}" for t in plain)
            + " (`l1-bench` without a dither: " + ", ".join(f"{badness(plain[t], t):.2f}x" for t in plain)
            + "). A dither is not credited with friction, and the default's stays the lock-in's small probe.")
