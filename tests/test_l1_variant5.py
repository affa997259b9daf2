"""Variant 5 of the L1 FMU, the gain-adaptive law (docs/model.md section 2.7).

Three kinds of checks:
  * the FMU against its Python reference (controller/l1_fuzzy.py) on recorded closed-loop inputs,
    to 1e-9 V, also with multi-sample communication steps;
  * the update equations against closed forms written from the equations, not from the code:
    with Omega_rate = 0 the law is the linear filter K_pc D_d(z) applied to the sampled (p + alpha) s,
    plus the probing square wave; on a synthetic plant s_k+1 = q s_k + Phi (F_k - b u_k) with F
    affine in k (so that its second difference vanishes) the error of Omega_hat obeys the
    normalised-gradient recursion (Omega_k+1 - b) = (Omega_k - b)(1 - Ts Omega_rate psi^2/(psi_0^2 + psi^2)),
    converges to b, stops at the projection bound and pauses on multi-sample steps;
  * a short closed loop at the light corner of the robustness grid, where the fixed law chatters.

Variant 5 is a law of the exact v and a: every run here is on exact sensing with the exact-state
gains (fmu_util.EXACT_V5; the master's preset "l1-v5" with Scenario(sensing="exact")).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from l1_pneumatic_cosim.controller import L1FuzzyController, L1Params
from l1_pneumatic_cosim.controller.fuzzy import fuzzy_basis
from l1_pneumatic_cosim.controller.l1_fuzzy import L1_INPUTS
from l1_pneumatic_cosim.loop import Scenario
from l1_pneumatic_cosim.study.runs import StudySpec, simulate
from fmu_util import EXACT_L1_PARAMS, EXACT_V5, Instance, call_status
from recordings import paper_force, record_closed_loop
from recordings import replay as replay_inputs

H = 1e-3
N_SAMPLES = 1500
DIAGNOSTICS = ("s", "s_hat", "s_tilde", "d", "eta", "Omega_hat", "theta_norm", "sigma_hat", "a_used", "beta",
               "K_eff")


@pytest.fixture(scope="module")
def recorded(plant_fmu, l1_fmu):
    """Controller inputs of a plant + L1 (variant 5) closed loop, perturbation on, with a force
    step at 0.8 s."""
    return record_closed_loop(plant_fmu, l1_fmu, N_SAMPLES, {**EXACT_V5, "Omega_rate": 1.0},
                              force=lambda t: paper_force(t) + 150.0 * (t > 0.8))


def replay(path, inputs, parameters):
    return replay_inputs(path, inputs, parameters, DIAGNOSTICS)


CASES = [
    {"Omega_rate": 1.0},
    {"Omega_rate": 30.0, "theta_rate": 0.5, "K_pc": 12.0, "Omega_n": 20.0, "Omega_lo": 5.0, "Omega_hi": 60.0,
     "psi_0": 3e-3, "A_probe": 2e-2, "N_probe": 6, "z_D": 10.0, "alpha": 8.0, "lambda": 3.0, "w_beta": 5.0},
    {"Omega_rate": 1.0, "u_max": 1.0},                      # the anti-windup path
    {"Omega_rate": 0.0, "A_probe": 0.0},
]


@pytest.mark.parametrize("fmu_params", CASES)
def test_variant5_matches_reference(l1_fmu, recorded, fmu_params):
    fmu = {**EXACT_V5, **fmu_params}
    names = {"lambda": "lam"}
    ref = L1FuzzyController(L1Params(**{names.get(k, k): v for k, v in fmu.items()})).run(recorded)
    u_fmu, diag = replay(l1_fmu, recorded, fmu)
    assert np.ptp(ref["u"]) > 0.5
    assert np.max(np.abs(u_fmu - ref["u"])) <= 1e-9
    for i, name in enumerate(DIAGNOSTICS):
        assert np.allclose(diag[:, i], ref[name], rtol=1e-9, atol=1e-9), name
    if fmu.get("u_max") == 1.0:
        assert np.any(np.abs(ref["u"]) == 1.0)
    if fmu["Omega_rate"] > 0.0:
        assert np.ptp(ref["Omega_hat"]) > 0.1              # the gain law acted
    if fmu.get("theta_rate"):
        assert ref["theta_norm"][-1] > 0.0


def test_variant5_multi_sample_steps_match_reference(l1_fmu, recorded):
    """Steps of 1, 2 and 3 samples mixed: the FMU's doStep(h) against do_step(h) of the reference."""
    steps = [1, 1, 1, 1, 1, 2, 1, 1, 1, 1, 1, 3, 1, 1]
    params = {**EXACT_V5, "Omega_rate": 5.0}
    inst = Instance(l1_fmu).initialize(**params)
    ref = L1FuzzyController(L1Params(**EXACT_L1_PARAMS, variant=5, Omega_rate=5.0))
    k, t, i = 0, 0.0, 0
    while k < N_SAMPLES:
        n = steps[i % len(steps)]
        i += 1
        row = [recorded[name][k] for name in L1_INPUTS]
        inst.set(**dict(zip(L1_INPUTS, row)))
        (u,) = inst.get("u")
        assert abs(u - ref.u) <= 1e-9
        inst.slave.doStep(t, n * H)
        ref.do_step(n * H, *row)
        (omega,) = inst.get("Omega_hat")
        assert abs(omega - ref.Omega_hat) <= 1e-9
        k += n
        t += n * H
    inst.free()


def test_variant5_parameter_checks(l1_fmu):
    for bad in ({"Omega_lo": 30.0}, {"Omega_hi": 20.0}, {"Omega_lo": 0.0}, {"psi_0": 0.0}, {"N_probe": 7}):
        inst = Instance(l1_fmu)
        inst.slave.setupExperiment(startTime=0.0)
        inst.set(**EXACT_V5, **bad)
        inst.slave.enterInitializationMode()
        assert call_status(inst.slave.exitInitializationMode) == 3, bad
        inst.free()
    for bad in ({"Omega_lo": 30.0}, {"psi_0": 0.0}, {"N_probe": 7}, {"A_probe": -1.0}, {"theta_rate": -1.0}):
        with pytest.raises(ValueError):
            L1Params(**EXACT_L1_PARAMS, variant=5, **bad)


# --- closed forms ---------------------------------------------------------------------------------

def probe(n, A, N):
    """w_k for k = 1 .. n (w_k is in u_k): +A while k mod N < N/2, else -A."""
    k = np.arange(1, n + 1)
    return np.where(k % N < N // 2, A, -A)


def sliding_variable(inp, lam=2.5):
    """s_k with a + beta (w_beta = 0): beta_k = (v_k - v_k-1)/h - (a_k-1 + a_k)/2, beta_0 = 0."""
    v, a = inp["v"], inp["a"]
    beta = np.zeros_like(a)
    beta[1:] = np.diff(v) / H - (a[:-1] + a[1:]) / 2.0
    e = inp["y_ref"] - inp["y"]
    e1 = inp["y_ref_d"] - v
    e2 = inp["y_ref_dd"] - (a + beta)
    return e2 + 2.0 * lam * e1 + lam * lam * e


@pytest.mark.parametrize("A", [0.0, 0.05])
def test_gamma_zero_is_the_linear_filter_plus_the_probe(l1_fmu, recorded, A):
    """With Omega_rate = 0 the estimates stay at their start (theta_0 = 0: eta = 0), and the filter input
    is r_k = (q/Phi)(s_k - q s_k-1) (r_0 = 0): the internal -Omega_hat u feedback is gone, whatever
    Omega_n, and u_k+1 = K_pc (Ts sum_{i<=k} r_i + z_D Ts^2 sum_{i<k} (k - i) r_i) + w_k+1."""
    alpha, K, zD, N = 10.0, 15.0, 20.0, 8
    u_fmu, diag = replay(l1_fmu, recorded, {**EXACT_V5, "Omega_rate": 0.0, "w_beta": 0.0, "A_probe": A,
                                            "Omega_n": 40.0, "K_pc": K * 28.0 / 40.0, "u_max": 1e4})
    q = math.exp(-alpha * H)
    Phi = (1.0 - q) / alpha
    s = sliding_variable(recorded)
    r = np.empty_like(s)
    r[0] = 0.0
    r[1:] = (q / Phi) * (s[1:] - q * s[:-1])
    x1 = H * np.cumsum(r)                                 # x1_k+1 = Ts sum_{i<=k} r_i
    x2 = H * np.concatenate([[0.0], np.cumsum(x1[:-1])])  # x2_k+1 = Ts sum_{i<=k} x1_i
    u_next = K * 28.0 / 40.0 * (x1 + zD * x2) + probe(len(s), A, N)
    assert np.max(np.abs(u_next)) < 1e4                   # never clamped (open loop: u drifts)
    assert np.max(np.abs(u_fmu[1:] - u_next[:-1])) <= 1e-9 * np.max(np.abs(u_next))
    assert np.all(diag[:, DIAGNOSTICS.index("Omega_hat")] == 40.0)
    assert np.all(diag[:, DIAGNOSTICS.index("K_eff")] == K * 28.0 / 40.0)
    assert np.all(diag[:, DIAGNOSTICS.index("theta_norm")] == 0.0)


class ToyPlant:
    """s_k+1 = q s_k + Phi (F_k - b u_k), F_k = F0 + F1 k, delivered to the controller as the inputs
    of lambda = 0 (s = -a, reference 0) with v the trapezoid integral of a (beta = 0 to rounding)."""

    def __init__(self, b, alpha=10.0, F0=5.0, F1=2e-3):
        self.b, self.q = b, math.exp(-alpha * H)
        self.Phi = (1.0 - self.q) / alpha
        self.F0, self.F1 = F0, F1
        self.s, self.v, self.a, self.k = 0.0, 0.0, 0.0, 0

    def inputs(self):
        return {"y_ref": 0.0, "y_ref_d": 0.0, "y_ref_dd": 0.0, "y_ref_ddd": 0.0, "y": 0.0, "v": self.v, "a": self.a,
                "p_P": 5e5, "p_N": 5e5}

    def step(self, u, n=1):
        for _ in range(n):
            self.s = self.q * self.s + self.Phi * ((self.F0 + self.F1 * self.k) - self.b * u)
            self.k += 1
        a = -self.s
        self.v += H * n * (self.a + a) / 2.0
        self.a = a


def toy_loop(l1_fmu, b, n_samples, params, steps=None):
    """Omega_hat after each step, u at each step, the step lengths (samples)."""
    inst = Instance(l1_fmu).initialize(**{**EXACT_V5, "lambda": 0.0, "w_beta": 0.0, **params})
    plant = ToyPlant(b)
    omegas, us, ns, keff = [], [], [], []
    t, k, i = 0.0, 0, 0
    while k < n_samples:
        n = steps[i] if steps is not None and i < len(steps) else 1
        inst.set(**plant.inputs())
        (u,) = inst.get("u")
        inst.slave.doStep(t, n * H)
        plant.step(u, n)
        omega, k_eff = inst.get("Omega_hat", "K_eff")
        omegas.append(omega)
        keff.append(k_eff)
        us.append(u)
        ns.append(n)
        k += n
        t += n * H
        i += 1
    inst.free()
    toy_loop.K_eff = np.array(keff)
    return np.array(omegas), np.array(us), np.array(ns)


def test_gain_law_is_the_normalised_gradient_and_converges(l1_fmu):
    """On the toy plant the second difference of z = (s_k - q s_k-1)/Phi is -b times that of u, so
    eps_k = (b - Omega_k) psi_k and the error of the estimate contracts by the closed-form factor
    1 - Ts Omega_rate psi^2/(psi_0^2 + psi^2) at every sample from the fourth on; it reaches b (here twice
    the nominal gain, a loop gain K_pc b Ts of 0.84 before adaptation) and K_eff = K_pc Omega_n / b."""
    b, G, psi0 = 56.0, 2.0, 1e-3
    omega, u, _ = toy_loop(l1_fmu, b, 3000, {"Omega_rate": G, "psi_0": psi0})
    assert np.all(omega[:3] == 28.0)                       # no history yet: the start value
    psi = (u[2:-1] - 2.0 * u[1:-2]) + u[:-3]               # psi at sample k = 3 .. : u_k-1, u_k-2, u_k-3
    factor = 1.0 - H * G * psi * psi / (psi0 * psi0 + psi * psi)
    before, after = omega[2:-1] - b, omega[3:] - b         # Omega_k - b and Omega_k+1 - b
    assert np.allclose(after, before * factor, rtol=0.0, atol=1e-9 * b)
    assert abs(omega[-1] / b - 1.0) < 1e-2                 # 28 -> 56 in 3 s: the error is e^-4.8 of its start
    assert np.allclose(toy_loop.K_eff, 15.0 * 28.0 / omega, rtol=1e-12)
    inst = Instance(l1_fmu).initialize(**EXACT_V5)
    assert inst.get("K_eff") == [0.0]                      # before the first step
    inst.free()


def test_gain_law_projection(l1_fmu):
    omega, _, _ = toy_loop(l1_fmu, 56.0, 3000, {"Omega_rate": 2.0, "Omega_hi": 40.0})
    assert omega.max() == 40.0 and omega[-1] == 40.0
    omega, _, _ = toy_loop(l1_fmu, 14.0, 3000, {"Omega_rate": 2.0, "Omega_lo": 20.0})
    assert omega.min() == 20.0 and omega[-1] == 20.0


def test_gain_law_pauses_on_multi_sample_steps(l1_fmu):
    """A step of several samples holds the inputs: the law stops for it and for the next three
    one-sample steps, whose histories still hold stale inputs; it resumes on the fourth."""
    steps = [1] * 200 + [2] + [1] * 50
    omega, _, ns = toy_loop(l1_fmu, 56.0, 260, {"Omega_rate": 2.0}, steps=steps)
    j = 200                                                # the index of the two-sample step
    assert ns[j] == 2
    assert omega[j] == omega[j - 1] and np.all(omega[j + 1:j + 4] == omega[j])
    assert omega[j + 4] != omega[j + 3]


def test_theta_law_is_the_scaled_gradient(l1_fmu, recorded):
    """theta_k+1 = clamp(theta_k - Ts Omega_rate theta_rate s_tilde_k phi_k, +-theta_max), phi from the
    basis at (u_k, mean pressure, d_k); theta_norm follows."""
    G, rate = 1.0, 40.0
    inst = Instance(l1_fmu).initialize(**EXACT_V5, Omega_rate=G, theta_rate=rate)
    theta = np.zeros(27)
    names = [f"theta_{j}" for j in range(1, 28)]
    for k in range(300):
        inst.set(**{name: recorded[name][k] for name in L1_INPUTS})
        (u,) = inst.get("u")
        inst.slave.doStep(k * H, H)
        s_tilde, d = inst.get("s_tilde", "d")
        p_bar = (recorded["p_P"][k] + recorded["p_N"][k]) / 2.0 / 1e5
        phi = fuzzy_basis(u, p_bar, d)
        theta = np.clip(theta - H * G * rate * s_tilde * phi, -20.0, 20.0)
        assert np.allclose(inst.get(*names), theta, rtol=1e-9, atol=1e-12)
    assert np.linalg.norm(theta) > 0.0
    inst.free()


# --- in the loop ----------------------------------------------------------------------------------

LIGHT = (("C_max", 1.4e-8), ("M", 8.5))       # input gain about 2.8x nominal: K_pc b Ts = 1.2 unadapted
SHORT = Scenario(trajectory="0.2pi", stop=6.0, window=(4.0, 6.0), sensing="exact")


def short(fmu_dir, plant=(), **params):
    """A run of the preset l1-v5 (variant 5 with the exact-state gains) on exact sensing."""
    return simulate(StudySpec("l1-v5", SHORT, params=tuple(sorted(params.items())), plant=plant, fmu_dir=str(fmu_dir)),
                    record=True)


def test_light_corner_adaptive_is_smooth_where_its_twin_chatters(fmu_dir):
    adaptive = short(fmu_dir, LIGHT, Omega_rate=1.0)
    twin = short(fmu_dir, LIGHT, Omega_rate=0.0)
    assert adaptive["du_rms"] < 0.05 and adaptive["max_abs_u"] < 10.0 and adaptive["mean_abs_e"] < 4.2e-4
    assert twin["du_rms"] > 1.0                              # the fixed law chatters at +-10 V


def test_light_corner_estimate_is_the_plant_gain(plant_fmu, l1_fmu):
    """After 4 s at the light corner Omega_hat is within 20 % of the plant's input gain there,
    78 m/s^3/V (docs/model.md section 1.4 scaled by C_max / M), from the nominal 28."""
    from recordings import reference
    plant = Instance(plant_fmu, "plant").initialize(**dict(LIGHT))
    ctrl = Instance(l1_fmu, "ctrl").initialize(**EXACT_V5, Omega_rate=1.0)
    for k in range(4000):
        t = k * H
        plant.set(F_ext=paper_force(t))
        ctrl.set(**reference(t), **dict(zip(("y", "v", "a", "p_P", "p_N"), plant.get("y", "v", "a", "p_P", "p_N"))))
        (u,) = ctrl.get("u")
        plant.set(u=u)
        plant.slave.doStep(t, H)
        ctrl.slave.doStep(t, H)
    (omega,) = ctrl.get("Omega_hat")
    plant.free()
    ctrl.free()
    assert 0.8 * 78.3 < omega < 1.2 * 78.3


def test_nominal_adaptive_equals_its_twin(fmu_dir):
    adaptive, twin = short(fmu_dir, Omega_rate=1.0), short(fmu_dir, Omega_rate=0.0)
    assert adaptive["du_rms"] < 0.05 and twin["du_rms"] < 0.05
    assert abs(adaptive["mean_abs_e"] / twin["mean_abs_e"] - 1.0) < 0.1

