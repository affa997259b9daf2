"""Variant 6 of the L1 FMU, the bench-adaptive law (docs/model.md section 2.9): variant 4's linear
law on the bench observer, whose model gain follows the plant's gains read from bench signals.

  * the FMU against its Python reference (controller/l1_fuzzy.py, controller/gain_estimator.py)
    on recorded bench-sensing inputs, to 1e-9 V, also with multi-sample steps;
  * the estimator's equations against a known plant: a linear plant b / (p (p^2 + c p + k))
    discretised by scipy with a zero-order hold, driven by a slow command plus the dither, its
    position quantised to 1 um (and with 2 um rms noise): the high-frequency gain converges to
    within 10 % of the plant's |P(e^jwTs)| w^3 (scipy's frequency response), the velocity gain to
    within 10 % of b / k, in 3 s; the model gain stays in its bounds; the lock-in's one-period
    average keeps the swings of a load force out of gain_hf;
  * the FMU state (get, set, serialize) round trip with the estimator's state, bit-exact; a failed
    step puts back all it changed, the lock-in ring (which the rollback saves only as far as
    dither_N reaches) included;
  * with the dither off, or the estimate frozen (k_vel = k_hf = 0 and Omega_lo = Omega_hi =
    Omega_n), the law is variant 4's (l1-bench), so the ablation measures the parts it removes.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from scipy import signal

from l1_pneumatic_cosim.controller import L1FuzzyController, L1Params
from l1_pneumatic_cosim.controller.gain_estimator import DITHER_N_MAX, GainEstimator, GainEstimatorParams
from l1_pneumatic_cosim.controller.l1_fuzzy import L1_INPUTS
from fmu_util import Instance, serialized_data
from l1_pneumatic_cosim.loop.controllers import l1_interface
from l1_pneumatic_cosim.loop.sensing import BENCH_SENSORS
from recordings import record_closed_loop

H = 1e-3
N_SAMPLES = 3000
DIAGNOSTICS = ("s", "d", "Omega_hat", "a_used", "v_est", "a_est", "gain_hf", "gain_vel", "chatter", "Omega_floor")
#: the bench-tuned gains (l1-bench), explicit so that the test does not depend on the FMU defaults
BENCH = {"variant": 6, "sensing": 1, "lambda": 12.0, "K_pc": 4.0, "obs_k": 1262.0, "obs_c": 8.8, "Omega_n": 40.0}


@pytest.fixture(scope="module")
def recorded(plant_fmu, l1_fmu):
    return record_closed_loop(plant_fmu, l1_fmu, N_SAMPLES, BENCH, plant_params=BENCH_SENSORS, bench=True)


def reference_params(fmu: dict) -> L1Params:
    names = {"lambda": "lam"}
    return L1Params(**{names.get(k, k): v for k, v in fmu.items()})


def replay(path, inputs, parameters, steps=None):
    """u before each step and the diagnostics after it; steps: samples per communication step."""
    inst = Instance(path).initialize(**parameters)
    n = len(inputs["y"])
    steps = steps or [1] * n
    u, diag, k = [], [], 0
    for m in steps:
        if k + m > n:
            break
        inst.set(**{name: inputs[name][k] for name in L1_INPUTS})
        u.append(inst.get("u")[0])
        inst.slave.doStep(k * H, m * H)
        diag.append(inst.get(*DIAGNOSTICS))
        k += m
    inst.free()
    return np.array(u), np.array(diag)


CASES = [
    {},
    {"dither_A": 0.02, "dither_N": 40, "lockin_tau": 0.1, "lockin_hp": 20.0, "vel_lp": 20.0, "vel_hp": 1.0,
     "vel_tau": 1.0, "k_vel": 500.0, "k_hf": 0.5, "gain_warmup": 0.5, "model_tau": 0.1, "Omega_n": 30.0},
    {"u_max": 2.5},                                   # the anti-windup path (u clamped in ~250 samples)
    {"dither_A": 0.0},
    {"lockin_comb": 0},                               # the lock-in as first released
    {"hunt_level": 0.004, "gain_warmup": 0.3},         # a hunting floor that rises on this loop's own chatter
    {"hunt_level": 0.004, "gain_warmup": 0.3, "hunt_floor": 0.0},   # and none
]


@pytest.mark.parametrize("fmu_params", CASES)
def test_variant6_matches_reference(l1_fmu, recorded, fmu_params):
    fmu = {**BENCH, **fmu_params}
    ref = L1FuzzyController(reference_params(fmu)).run(recorded)
    u_fmu, diag = replay(l1_fmu, recorded, fmu)
    assert np.ptp(ref["u"]) > 0.5
    assert np.max(np.abs(u_fmu - ref["u"])) <= 1e-9
    for i, name in enumerate(DIAGNOSTICS[:4] + DIAGNOSTICS[6:]):
        j = DIAGNOSTICS.index(name)
        assert np.allclose(diag[:, j], ref[name], rtol=1e-9, atol=1e-9), name
    if "u_max" in fmu:
        assert np.sum(np.abs(ref["u"]) == fmu["u_max"]) > 100
    if fmu.get("hunt_level", 1.0) < 0.01:             # the floor rises where it is on, never where it is off
        assert (np.max(ref["Omega_floor"]) > fmu.get("Omega_lo", 2.8) + 1.0) == (fmu.get("hunt_floor", 40.0) > 0.0)
    if fmu.get("dither_A", 0.05) > 0.0:
        assert np.ptp(ref["Omega_hat"][N_SAMPLES // 2:]) > 0.01   # the model gain moved after the warm-up
    else:
        assert np.all(ref["gain_hf"] == 0.0)          # no dither: no high-frequency reading


def test_variant6_multi_sample_steps_match_reference(l1_fmu, recorded):
    """Steps of 1, 2 and 3 samples mixed: the estimates take only one-sample steps (fresh inputs)."""
    pattern = [1] * 20 + [2, 3]
    steps = (pattern * (N_SAMPLES // sum(pattern) + 1))
    fmu = {**BENCH, "gain_warmup": 0.2}
    u_fmu, diag = replay(l1_fmu, recorded, fmu, steps)
    ref = L1FuzzyController(reference_params(fmu))
    ref.reset()
    k, u_ref, om_ref = 0, [], []
    for m in steps[:len(u_fmu)]:
        row = [recorded[name][k] for name in L1_INPUTS]
        u_ref.append(ref.u)
        ref.do_step(m * H, *row)
        om_ref.append(ref.Omega_hat)
        k += m
    assert np.max(np.abs(u_fmu - np.array(u_ref))) <= 1e-9
    assert np.allclose(diag[:, DIAGNOSTICS.index("Omega_hat")], om_ref, rtol=1e-9, atol=1e-9)


def test_variant6_state_round_trip_is_bit_exact(l1_fmu, recorded):
    inst = Instance(l1_fmu).initialize(**BENCH, gain_warmup=0.3)

    def drive(k0, n):
        out = []
        for k in range(k0, k0 + n):
            inst.set(**{name: recorded[name][k] for name in L1_INPUTS})
            inst.slave.doStep(k * H, H)
            out.append(inst.get("u", "Omega_hat", "gain_hf", "gain_vel", "v_est"))
        return out

    drive(0, 1000)
    state = inst.slave.getFMUstate()
    blob = inst.slave.serializeFMUstate(state)
    first = drive(1000, 800)
    assert np.ptp([row[1] for row in first]) > 0.0     # the model gain moves in the compared stretch
    inst.slave.setFMUstate(state)
    assert drive(1000, 800) == first
    inst.slave.setFMUstate(inst.slave.deSerializeFMUstate(blob))
    assert drive(1000, 800) == first


#: (params, entries of the lock-in ring a step writes): the ring is the tail of the instance data
RING_USE = [({**BENCH, "dither_N": 64}, 64), ({**BENCH, "dither_N": DITHER_N_MAX}, DITHER_N_MAX),
            ({**BENCH, "lockin_comb": 0}, 0), ({**BENCH, "variant": 4}, 0)]


@pytest.mark.parametrize("params, used", RING_USE)
def test_a_failed_step_puts_back_all_it_changed(l1_fmu, recorded, params, used):
    """A step that fails (inputs that overflow the position error) leaves the instance as before
    it, apart from the error phase, the lock-in ring's last entry included, which the step wrote;
    and no step writes the ring's room past dither_N (the rollback does not save it)."""
    inst = Instance(l1_fmu).initialize(**params, gain_warmup=0.3)
    steps = 2 * used - 1 if used else 500  # the next fresh sample goes into the ring's last entry
    for k in range(steps):
        inst.set(**{name: recorded[name][k] for name in L1_INPUTS})
        inst.slave.doStep(k * H, H)
    inst.set(y_ref=1e308, y=-1e308)
    before = serialized_data(inst.slave.serializeFMUstate(inst.slave.getFMUstate()))
    with pytest.raises(FMICallException):
        inst.slave.doStep(steps * H, H)
    assert "not a finite number" in inst.errors()[-1]
    after = serialized_data(inst.slave.serializeFMUstate(inst.slave.getFMUstate()))
    assert np.flatnonzero(before != after).tolist() == [0]    # the phase (the first field) only
    ring = before[before.size - DITHER_N_MAX * 32:].reshape(DITHER_N_MAX, 32)  # [i][signal][re, im]
    assert np.all(ring[used:] == 0)
    if used:
        assert np.all(ring[:used].any(axis=1))                 # every entry the step may write is filled
    inst.free()


def test_variant6_frozen_is_variant4(l1_fmu, recorded):
    """With the dither off and the model gain pinned at Omega_n, variant 6 computes variant 4."""
    gains = {"sensing": 1, "lambda": 12.0, "K_pc": 4.0, "obs_k": 1262.0, "obs_c": 8.8, "Omega_n": 40.0}
    u6, _ = replay(l1_fmu, recorded, {**gains, "variant": 6, "dither_A": 0.0, "Omega_lo": 40.0, "Omega_hi": 40.0})
    u4, _ = replay(l1_fmu, recorded, {**gains, "variant": 4})
    assert np.array_equal(u6, u4)


# --- the estimator against a known plant ---------------------------------------------------------

def plant_response(b, c, k, u, Ts):
    """y of the plant b / (p (p^2 + c p + k)) to the samples u held over Ts (exact zero-order
    hold by scipy), and its discrete frequency response function."""
    sys_c = signal.TransferFunction([b], [1.0, c, k, 0.0])
    num, den, _ = signal.cont2discrete((sys_c.num, sys_c.den), Ts, method="zoh")
    num = np.ravel(num)
    y = signal.lfilter(num, den, u)
    return y, (lambda w: signal.freqz(num, den, worN=[w * Ts])[1][0])


def dither_and_phasors(est: GainEstimator, n: int) -> tuple[np.ndarray, list]:
    """n samples of the dither as the controller adds it (written here from its definition, a sine
    of dither_A over dither_N samples) and the estimator's phasor at each; the estimator's phase
    advances by n."""
    p = est.p
    dither, phasors = np.empty(n), []
    for i in range(n):
        phasors.append(est.phasor())
        dither[i] = p.dither_A * math.sin(2 * math.pi * est.phase / p.dither_N)
        est.dither()
    return dither, phasors


@pytest.mark.parametrize("b, c, k", [(28.0, 8.8, 1262.0), (80.0, 17.6, 2524.0), (9.0, 4.4, 631.0)])
@pytest.mark.parametrize("noise", [0.0, 2e-6])
def test_estimator_converges_on_a_known_plant(b, c, k, noise):
    p = GainEstimatorParams()
    est = GainEstimator(p)
    Ts, n = p.Ts, 3000
    t = np.arange(n) * Ts
    slow = 1.0 * np.sin(2 * np.pi * 0.2 * t)
    dither, phasors = dither_and_phasors(est, n)
    u = slow + dither
    y, response = plant_response(b, c, k, u, Ts)
    y_slow, _ = plant_response(b, c, k, slow, Ts)       # the reference a tracking loop would follow
    rng = np.random.default_rng(1)
    y_meas = np.round((y + noise * rng.standard_normal(n)) / 1e-6) * 1e-6
    est.reset()
    for i in range(n):
        est.update(y_meas[i], y_slow[i], u[i], phasors[i])
    w = 2 * np.pi / (p.dither_N * Ts)
    # y_k responds to u_k-1 ... (u_k is applied over the next sample): the response at y_k is z^-1 ahead
    expected_hf = abs(response(w)) * w ** 3
    if noise and b < 28.0:
        # 2 um of noise against the ~0.5 um dither response of the low-gain plant: the lock-in's
        # magnitude is biased upwards (|signal + noise|), the safe side for the chatter floor
        assert 0.95 * expected_hf <= est.gain_hf <= 1.2 * expected_hf
    else:
        assert est.gain_hf == pytest.approx(expected_hf, rel=0.10)
    assert est.gain_vel == pytest.approx(b / k, rel=0.10)
    assert p.Omega_lo <= est.Omega <= p.Omega_hi
    target = max(p.k_vel * est.gain_vel, p.k_hf * est.gain_hf)
    assert est.Omega == pytest.approx(target, rel=0.10)


@pytest.mark.parametrize("b, c, k", [(28.0, 8.8, 1262.0), (80.0, 17.6, 2524.0), (9.0, 4.4, 631.0)])
def test_lock_in_keeps_out_the_swings_of_a_load_force(b, c, k):
    """What a change of the load force does to the position error, a swing of 0.5 mm over ~0.3 s
    that u does not explain, leaks through the high-passes into the lock-in at the dither
    frequency. With the one-period average and the third high-pass (lockin_comb = 1, the default)
    gain_hf stays within 10 % of the plant's gain through two such swings; as first released
    (lockin_comb = 0) it leaves that band on the nominal and the low-gain plant."""
    deviation = {}
    for comb in (1, 0):
        p = GainEstimatorParams(lockin_comb=comb)
        est = GainEstimator(p)
        Ts, n = p.Ts, 6000
        t = np.arange(n) * Ts
        slow = np.sin(2 * np.pi * 0.2 * t)
        dither, phasors = dither_and_phasors(est, n)
        u = slow + dither
        y, response = plant_response(b, c, k, u, Ts)
        y_slow, _ = plant_response(b, c, k, slow, Ts)
        swings = sum(5e-4 * np.sin(2 * np.pi * (t - t0) / 0.6) * np.exp(-((t - t0) / 0.25) ** 2) for t0 in (3.0, 4.5))
        y_meas = np.round((y + swings) / 1e-6) * 1e-6
        est.reset()
        gain = np.empty(n)
        for i in range(n):
            est.update(y_meas[i], y_slow[i], u[i], phasors[i])
            gain[i] = est.gain_hf
        w = 2 * np.pi / (p.dither_N * Ts)
        deviation[comb] = np.max(np.abs(gain[t >= 2.0] / (abs(response(w)) * w ** 3) - 1.0))
    assert deviation[1] <= 0.10
    if b <= 28.0:
        assert deviation[0] > 0.10
    assert deviation[0] > 2 * deviation[1]


def test_the_references_dither_period_bound_is_the_fmus():
    """The reference refuses the dither periods the FMU refuses: the bound of the FMU's ring (its
    size, MAX_dither_N in the generated header) is dither_N's max in model.toml."""
    assert DITHER_N_MAX == l1_interface().variable("dither_N").max
    with pytest.raises(ValueError, match="dither_N"):
        L1Params(dither_N=DITHER_N_MAX + 1)
    L1Params(dither_N=DITHER_N_MAX)


def test_model_gain_stays_in_its_bounds():
    """A target above Omega_hi or below Omega_lo is clamped (the projection)."""
    for k_vel, bound in ((1e6, "hi"), (0.0, "lo")):
        p = GainEstimatorParams(k_vel=k_vel, k_hf=0.0 if bound == "lo" else 0.4, Omega_lo=5.0, Omega_hi=60.0,
                                gain_warmup=0.1, model_tau=0.01)
        est = GainEstimator(p)
        for i in range(2000):
            u = math.sin(2 * math.pi * 0.5 * i * p.Ts) + est.dither()
            est.update(0.01 * math.sin(2 * math.pi * 0.5 * i * p.Ts - 1.5), 0.0, u, est.phasor())
        assert est.Omega == pytest.approx(60.0 if bound == "hi" else 5.0, rel=1e-6)


# --- no silent wrong wiring -------------------------------------------------------------------------

def _drive(l1_fmu, recorded, connect_v_a: bool, n=800, **params):
    inst = Instance(l1_fmu, logging_on=True).initialize(**params)
    for k in range(n):
        values = {name: recorded[name][k] for name in L1_INPUTS if connect_v_a or name not in ("v", "a")}
        inst.set(**values)
        inst.slave.doStep(k * H, H)
    warnings = [m for status, _, m in inst.log if status == "Warning"]
    inst.free()
    return warnings


def test_exact_sensing_with_v_and_a_never_set_warns_once(l1_fmu, plant_fmu):
    """In exact sensing a controller whose v and a were never set while y moves says so, once,
    naming the `sensing` parameter; with v and a connected, or in bench sensing, it says nothing."""
    exact = {"sensing": 0, "variant": 4}
    moving = {"y_ref": np.zeros(800), "y_ref_d": np.zeros(800), "y_ref_dd": np.zeros(800),
              "y_ref_ddd": np.zeros(800), "y": np.linspace(0.0, 0.01, 800), "v": np.full(800, 0.0125),
              "a": np.full(800, 1e-3), "p_P": np.full(800, 5e5), "p_N": np.full(800, 5e5)}
    unconnected = _drive(l1_fmu, moving, False, **exact)
    assert len(unconnected) == 1 and "sensing" in unconnected[0] and "v and a" in unconnected[0]
    assert _drive(l1_fmu, moving, True, **exact) == []
    assert _drive(l1_fmu, moving, False, sensing=1) == []
    still = {**moving, "y": np.zeros(800)}                  # y does not move: nothing to warn about
    assert _drive(l1_fmu, still, False, **exact) == []


# --- the velocity gain against a known plant with its chamber pressures ---------------------------

def pressure_plant(u, F_d, Ts, S=4.5e-3, M=17.0, b_v=150.0, C=9.44e-10, K_q=9.45e-5):
    """A linear cylinder written from its balances, discretised by scipy with a zero-order hold on
    (u, F_d): C dp' = K_q u - S v (the valve's flow into the chambers against the piston's
    displacement), M v' = S dp - b_v v - F_d, y' = v. Returns y, dp and the velocity gain K_q / S
    that the regression aims at: the velocity a constant u gives once dp has settled, whatever M,
    b_v, C and F_d are."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, -b_v / M, S / M], [0.0, -S / C, 0.0]])
    B = np.array([[0.0, 0.0], [0.0, -1.0 / M], [K_q / C, 0.0]])
    Ad, Bd, *_ = signal.cont2discrete((A, B, np.eye(3), np.zeros((3, 2))), Ts, method="zoh")
    x = np.zeros(3)
    y, dp = np.empty(len(u)), np.empty(len(u))
    for i in range(len(u)):
        y[i], dp[i] = x[0], x[2]
        x = Ad @ x + Bd @ np.array([u[i], F_d[i]])
    return y, dp, K_q / S


@pytest.mark.parametrize("bench", [False, True])
def test_velocity_gain_is_the_valves_under_a_load_force(bench):
    """With a perturbation force on the piston the command also carries its rejection, which moves
    the pressures and not the piston: on u alone the regression is biased; with the pressure rate
    as a second regressor (vel_pressure = 1, the default) it finds K_q / S. Over one sample the
    balance of the chambers is exact for the sample means, mean(v) = (K_q/S) u - (C/S) mean(dp'),
    so the least squares' answer is the plant's gain up to the sensors' noise (bench: y at 1 um,
    p_P and p_N with 200 Pa rms each). Stated time: within 10 % from 4 s on."""
    p = GainEstimatorParams()
    Ts, n = p.Ts, 10000
    t = np.arange(n) * Ts
    u = 1.0 * np.sin(2 * np.pi * 0.2 * t) + 0.3 * np.sin(2 * np.pi * 0.7 * t)
    F_d = 200.0 * np.tanh(5.0 * np.sin(2 * np.pi * 0.15 * t))          # the scenarios' perturbation
    y, dp, gain = pressure_plant(u, F_d, Ts)
    rng = np.random.default_rng(3)
    if bench:
        y = np.round(y / BENCH_SENSORS["y_resolution"]) * BENCH_SENSORS["y_resolution"]
        dp = dp + BENCH_SENSORS["p_noise_std"] * np.sqrt(2.0) * rng.standard_normal(n)
    readings = {}
    for vel_pressure in (1, 0):
        est = GainEstimator(GainEstimatorParams(dither_A=0.0, vel_pressure=vel_pressure))
        trace = np.empty(n)
        for i in range(n):
            est.update(y[i], 0.0, u[i], est.phasor(), dp[i])
            trace[i] = est.gain_vel
        readings[vel_pressure] = trace
    late = t >= 4.0
    assert np.all(np.abs(readings[1][late] / gain - 1.0) <= 0.10)
    assert abs(readings[1][-1] / gain - 1.0) <= 0.03
    # the same run on u alone misses by more than the target: the force's rejection is in u
    assert np.max(np.abs(readings[0][late] / gain - 1.0)) > 0.10
