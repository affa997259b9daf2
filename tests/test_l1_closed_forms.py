"""The L1 FMU's variants 1-4 against closed forms written here from the equations of
docs/model.md section 2 (not from controller/l1_fuzzy.py or the C code), on recorded closed-loop
inputs; and the Python references' defaults against the model.toml start values.

The closed form of variants 1-3 with Gamma = 0 (and so of variant 4), section 2.6: the
predictor is the zero-order-hold discretisation of 1/(p + alpha),
    s_hat_k+1 = q s_hat_k + Phi r_k,    H(z) = Phi z^-1 / (1 - q z^-1),
and the piecewise-constant law sigma_k = -(q/Phi)(s_hat_k - s_k) resets it: s_hat_k+1 =
q s_k + Phi m_k with m = eta - Omega_hat u, so with the estimates frozen (eta = theta_0,
Omega_hat = Omega_0)
    r = (q/Phi) (1 - q z^-1) s + (1 - q z^-1) m,    the first term = q z^-1 H(z)^-1 s,
with the initial conditions of s_hat_0 = s_0: s_-1 = s_0 / q, m_-1 = 0. The filter is
u = K_pc D(z) r, D the forward-Euler discretisation of (p + z_D)/p^2 (variants 2-4; 1/p in
variant 1), with m = theta_0 - Omega_0 u closing a loop through Omega_0.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import linalg, signal

from l1_pneumatic_cosim.controller import L1Params, PIDParams
from l1_pneumatic_cosim.fmu.interface import load_interface
from fmu_util import EXACT_L1, EXACT_V5
from recordings import record_closed_loop
from recordings import replay as replay_inputs

ROOT = Path(__file__).resolve().parents[1]
H = 1e-3
N_SAMPLES = 4000
DIAGNOSTICS = ("s", "s_hat", "s_tilde", "d", "eta", "Omega_hat", "theta_norm", "sigma_hat", "a_used", "beta")
THETA = tuple(f"theta_{j}" for j in range(1, 28))
#: the exact-state parameters (EXACT_L1, which every replay here sets: these are laws of v and a)
DEFAULTS = dict(lam=2.5, alpha=10.0, K_pc=15.0, z_D=20.0, Omega_0=0.01, theta_0=0.0, w_beta=30.0, u_max=10.0)
#: a second parameter set for the closed forms, every parameter of the linear law moved
OTHER_FMU = {"lambda": 3.0, "alpha": 8.0, "K_pc": 12.0, "z_D": 7.0, "Omega_0": 0.5, "theta_0": -0.004, "w_beta": 0.0}
OTHER = dict(DEFAULTS, lam=3.0, alpha=8.0, K_pc=12.0, z_D=7.0, Omega_0=0.5, theta_0=-0.004, w_beta=0.0)


@pytest.fixture(scope="module")
def recorded(plant_fmu, l1_fmu):
    """Controller inputs from a plant + L1 (variant 5 on exact sensing, the former default) closed
    loop on the 0.4 pi trajectory, perturbation on."""
    return record_closed_loop(plant_fmu, l1_fmu, N_SAMPLES, EXACT_V5)


@pytest.fixture(scope="module")
def recorded_by_variant(plant_fmu, l1_fmu, recorded):
    """The same with variants 1 and 2 in the loop (replayed open loop through another variant,
    the integrators of D drift away on the bias that beta removes)."""
    return {1: record_closed_loop(plant_fmu, l1_fmu, N_SAMPLES, {**EXACT_L1, "variant": 1}),
            2: record_closed_loop(plant_fmu, l1_fmu, N_SAMPLES, {**EXACT_L1, "variant": 2}), 3: recorded}


@pytest.fixture(scope="module")
def recorded_other(plant_fmu, l1_fmu):
    """The same with the parameters OTHER in the loop (variant 3, Gamma 0)."""
    return record_closed_loop(plant_fmu, l1_fmu, N_SAMPLES, {**EXACT_L1, "variant": 3, "Gamma": 0.0, **OTHER_FMU})


@pytest.fixture(scope="module")
def noisy(recorded):
    """The same inputs with white noise on v and a, which beta differentiates."""
    rng = np.random.default_rng(11)
    out = dict(recorded)
    out["v"] = recorded["v"] + 1e-3 * rng.standard_normal(N_SAMPLES)
    out["a"] = recorded["a"] + 1e-1 * rng.standard_normal(N_SAMPLES)
    return out


def replay(path, inputs, parameters):
    """u_k (before step k) and the diagnostics after step k, theta_1 ... theta_27 last; on exact
    sensing with the exact-state gains (EXACT_L1) unless `parameters` set them."""
    return replay_inputs(path, inputs, {**EXACT_L1, **parameters}, DIAGNOSTICS + THETA)


def column(diag, name):
    return diag[:, (DIAGNOSTICS + THETA).index(name)]


# ---------------------------------------------------------------- the closed forms

def beta_closed_form(v, a, h, w_beta):
    """beta of section 2.5 from its definition: the mean acceleration over [t_k-1, t_k],
    (v_k - v_k-1)/h, minus the trapezoid of the two samples, 0 at the first point, through the
    low-pass w_beta/(p + w_beta) driven by that value held over the step it belongs to (the
    zero-order-hold discretisation, advanced by the one step: raw_k is known at t_k)."""
    raw = np.concatenate([[0.0], np.diff(v) / h - (a[:-1] + a[1:]) / 2.0])
    if w_beta == 0.0:
        return raw
    num, den, _ = signal.cont2discrete(([w_beta], [1.0, w_beta]), h, method="zoh")
    return signal.lfilter(num.ravel()[1:], den, raw)


def sliding_closed_form(inputs, lam, a_used):
    """s = e'' + 2 lambda e' + lambda^2 e (section 2.1)."""
    e = inputs["y_ref"] - inputs["y"]
    e1 = inputs["y_ref_d"] - inputs["v"]
    e2 = inputs["y_ref_dd"] - a_used
    return e2 + 2.0 * lam * e1 + lam ** 2 * e


def predictor_discretisation(alpha, Ts):
    """(q, Phi) of the exact discretisation of s' = -alpha s + r with r held: the matrix
    exponential of the augmented system [s, r]."""
    m = linalg.expm(np.array([[-alpha, 1.0], [0.0, 0.0]]) * Ts)
    return m[0, 0], m[0, 1]


def filter_polynomials(K_pc, z_D, Ts, second_order=True):
    """K_pc D(z) as (b, a) in powers of z^-1: scipy's forward-Euler discretisation of
    (p + z_D)/p^2 (or 1/p)."""
    tf = ([1.0, z_D], [1.0, 0.0, 0.0]) if second_order else ([1.0], [1.0, 0.0])
    num, den, _ = signal.cont2discrete(tf, Ts, method="euler")
    return K_pc * num.ravel(), den


def linear_law(s, *, alpha, K_pc, z_D, Omega_0, theta_0, Ts=H, second_order=True, **_):
    """u_k of the closed form of the module docstring (no saturation), u_0 = 0. The loop through
    Omega_0 is closed sample by sample: D is strictly proper, so u_k needs r up to k-1 only.
    (Multiplying the loop out into one denominator would round the small Omega_0 K_pc Ts terms
    against the double pole at 1 and lose 4e-10 V over 4000 samples.)"""
    q, Phi = predictor_discretisation(alpha, Ts)
    s_prev = np.concatenate([[s[0] / q], s[:-1]])
    w = (q / Phi) * (s - q * s_prev) + signal.lfilter([1.0, -q], [1.0], np.full(len(s), theta_0))
    b, a = filter_polynomials(K_pc, z_D, Ts, second_order)
    assert b[0] == 0.0
    zi = np.zeros(len(a) - 1)
    u = np.empty(len(s))
    u_prev = 0.0
    for k in range(len(s)):
        u[k] = zi[0]                  # lfilter's y_k = b[0] r_k + zi[0]
        r = w[k] - Omega_0 * (u[k] - q * u_prev)
        _, zi = signal.lfilter(b, a, [r], zi=zi)
        u_prev = u[k]
    return u


def inputs_s(inputs, p, with_beta=True):
    beta = beta_closed_form(inputs["v"], inputs["a"], H, p["w_beta"]) if with_beta else 0.0
    return sliding_closed_form(inputs, p["lam"], inputs["a"] + beta)


# ---------------------------------------------------------------- (a) the linear twin

@pytest.mark.parametrize("variant", [3, 4])
@pytest.mark.parametrize("fmu_params,p", [({}, DEFAULTS), (OTHER_FMU, OTHER)], ids=["defaults", "other"])
def test_gamma_zero_and_variant4_are_the_closed_form_linear_law(l1_fmu, recorded, recorded_other, variant,
                                                                fmu_params, p):
    """Variant 3 with Gamma = 0 and variant 4 (whatever Gamma) equal the closed form within 1e-9 V."""
    recorded = recorded_other if fmu_params else recorded
    gamma = 0.0 if variant == 3 else 1e4
    u, diag = replay(l1_fmu, recorded, {"variant": variant, "Gamma": gamma, **fmu_params})
    expected = linear_law(inputs_s(recorded, p), **p)
    assert np.max(np.abs(expected)) < p["u_max"]            # the linear law holds throughout
    assert np.ptp(u) > 2.0                                  # a moving control signal
    assert np.max(np.abs(u - expected)) <= 1e-9
    # without the Omega_0 term the law differs visibly: the comparison sees that term
    assert np.max(np.abs(u - linear_law(inputs_s(recorded, p), **dict(p, Omega_0=0.0)))) > 1e-4


def test_variant4_diagnostics_of_the_unused_parts(l1_fmu, recorded):
    """Variant 4 computes no predictor, basis, sigma_hat or estimates: s_hat, s_tilde, eta and
    sigma_hat stay 0, Omega_hat and theta at their start values; s, d, a_used, beta are computed."""
    _, diag = replay(l1_fmu, recorded, {"variant": 4, **OTHER_FMU})
    for name in ("s_hat", "s_tilde", "eta", "sigma_hat"):
        assert np.all(column(diag, name) == 0.0), name
    assert np.all(column(diag, "Omega_hat") == OTHER["Omega_0"])
    assert np.all(diag[:, len(DIAGNOSTICS):] == OTHER["theta_0"])
    np.testing.assert_allclose(column(diag, "theta_norm"), math.sqrt(27) * abs(OTHER["theta_0"]), rtol=1e-15)
    a_used = recorded["a"] + beta_closed_form(recorded["v"], recorded["a"], H, 0.0)
    s = sliding_closed_form(recorded, OTHER["lam"], a_used)
    np.testing.assert_allclose(column(diag, "s"), s, rtol=0, atol=1e-12)
    d = (recorded["y_ref_ddd"] + 2 * OTHER["lam"] * (recorded["y_ref_dd"] - a_used)
         + OTHER["lam"] ** 2 * (recorded["y_ref_d"] - recorded["v"]) + OTHER["alpha"] * s)
    np.testing.assert_allclose(column(diag, "d"), d, rtol=0, atol=1e-11)


# ---------------------------------------------------------------- (b) variants 1-3 part by part

@pytest.mark.parametrize("variant", [1, 2, 3])
@pytest.mark.parametrize("gamma", [1e2, 1e4])
def test_piecewise_constant_law_predictor_and_filter(l1_fmu, recorded_by_variant, variant, gamma):
    """sigma_hat, the predictor and the filter of variants 1-3 against their closed forms, with
    the estimates moving (the FMU's eta and Omega_hat are the inputs of the check)."""
    p = DEFAULTS
    recorded = recorded_by_variant[variant]
    u, diag = replay(l1_fmu, recorded, {"variant": variant, "Gamma": gamma})
    assert np.max(np.abs(u)) < p["u_max"]                    # the filter is linear here
    s = inputs_s(recorded, p, with_beta=variant == 3)
    np.testing.assert_allclose(column(diag, "s"), s, rtol=0, atol=1e-12)
    s_tilde, sigma, eta = column(diag, "s_tilde"), column(diag, "sigma_hat"), column(diag, "eta")
    s_hat_next, omega_next = column(diag, "s_hat"), column(diag, "Omega_hat")
    s_hat = np.concatenate([[s[0]], s_hat_next[:-1]])        # the predictor starts at s_0
    np.testing.assert_allclose(s_tilde, s_hat - s, rtol=0, atol=1e-12)

    q, Phi = predictor_discretisation(p["alpha"], H)
    # sigma_hat: the constant input over the next sample that cancels the prediction error there
    np.testing.assert_allclose(sigma, -(q / Phi) * s_tilde, rtol=1e-12, atol=1e-15)
    assert np.max(np.abs(sigma)) > 1e-2                      # not trivially 0
    # the predictor is the exact discretisation, driven by r = eta + sigma_hat - Omega_hat u ...
    r = eta + sigma - omega_next * u
    np.testing.assert_allclose(s_hat_next, q * s_hat + Phi * r, rtol=0, atol=1e-12)
    # ... and so reset to the measurement: the prediction from s_k without sigma_hat
    np.testing.assert_allclose(s_hat_next, q * s + Phi * (eta - omega_next * u), rtol=0, atol=1e-12)
    # the filter u = K_pc D r (u_0 = 0)
    b, a = filter_polynomials(p["K_pc"], p["z_D"], H, second_order=variant >= 2)
    assert np.max(np.abs(u - signal.lfilter(b, a, r))) <= 1e-9
    if gamma > 1e2:
        assert np.ptp(omega_next) > 1e-2 and np.max(column(diag, "theta_norm")) > 1e-3   # adaptation moves


SATURATING = {"y_ref_d": 0.0, "y_ref_dd": 0.0, "y_ref_ddd": 0.0, "y": 0.0, "v": 0.0, "a": 0.0,
              "p_P": 4e5, "p_N": 4e5}


def saturate_then_release(l1_fmu, variant, sign, n_saturated, n_after=300):
    """A large constant error (s = lambda^2 e = 3.125 m/s^2) for n_saturated samples, then a
    small one of the other sign; Gamma = 0."""
    e = np.concatenate([np.full(n_saturated, 0.5 * sign), np.full(n_after, -0.05 * sign)])
    inputs = {name: np.full(len(e), value) for name, value in SATURATING.items()} | {"y_ref": e}
    u, _ = replay(l1_fmu, inputs, {"variant": variant, "Gamma": 0.0})
    return u, inputs


@pytest.mark.parametrize("variant", [1, 2, 3, 4])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_saturation_clamps_and_the_integrators_stop(l1_fmu, variant, sign):
    """The linear law up to u_max, then u clamped at exactly +-u_max; the integrators stop while
    it is (anti-windup), so the output after the release is the same whether the saturation
    lasted 100 or 1000 samples, and it leaves the limit at once."""
    p = DEFAULTS
    short_u, inputs = saturate_then_release(l1_fmu, variant, sign, 100)
    long_u, _ = saturate_then_release(l1_fmu, variant, sign, 1000)
    unclamped = linear_law(inputs_s(inputs, p), **p, second_order=variant >= 2)
    linear = unclamped[:100]
    first = int(np.argmax(np.abs(linear) > p["u_max"]))
    assert 5 < first < 50                                            # saturates early in the phase
    assert np.max(np.abs(short_u[:first] - linear[:first])) <= 1e-9
    assert np.all(short_u[first:101] == sign * p["u_max"])
    assert np.all(long_u[first:1001] == sign * p["u_max"])
    assert np.array_equal(short_u[101:], long_u[1001:])              # no memory of the duration
    assert sign * short_u[101] < p["u_max"]                          # out of the limit at once
    # the integrators would keep moving during the saturation, had they not stopped
    assert sign * (unclamped[100] - unclamped[40]) > 1.0


# ---------------------------------------------------------------- (c) beta

@pytest.mark.parametrize("variant", [3, 4])
@pytest.mark.parametrize("w_beta", [0.0, 30.0])
def test_beta_closed_form_on_noisy_inputs(l1_fmu, noisy, variant, w_beta):
    _, diag = replay(l1_fmu, noisy, {"variant": variant, "w_beta": w_beta})
    beta = beta_closed_form(noisy["v"], noisy["a"], H, w_beta)
    assert np.max(np.abs(beta)) > 0.1                                # the noise passes through v
    np.testing.assert_allclose(column(diag, "beta"), beta, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(column(diag, "a_used"), noisy["a"] + beta, rtol=0, atol=1e-12)


@pytest.mark.parametrize("variant", [0, 1, 2])
def test_no_beta_below_variant_3(l1_fmu, noisy, variant):
    _, diag = replay(l1_fmu, noisy, {"variant": variant})
    assert np.all(column(diag, "beta") == 0.0)
    assert np.array_equal(column(diag, "a_used"), noisy["a"])


# ---------------------------------------------------------------- the references' defaults

def toml_parameters(model: str) -> dict:
    iface = load_interface(ROOT / "fmu_src" / model)
    return {v.name: v.start for v in iface.variables if v.causality == "parameter"}


def test_l1params_defaults_are_the_model_toml_start_values():
    ours = {}
    for f in dataclasses.fields(L1Params):
        value = getattr(L1Params(), f.name)
        if isinstance(value, tuple):                  # the centres c_u = (c_u_1, c_u_2, c_u_3)
            ours.update({f"{f.name}_{i}": x for i, x in enumerate(value, 1)})
        else:
            ours["lambda" if f.name == "lam" else f.name] = value
    starts = toml_parameters("L1FuzzyController")
    assert set(ours) == set(starts)
    for name, start in starts.items():
        assert ours[name] == start and type(ours[name]) is type(start), name


def test_pidparams_defaults_are_the_model_toml_start_values():
    ours = dataclasses.asdict(PIDParams())
    starts = toml_parameters("PIDController")
    assert set(ours) == set(starts)
    for name, start in starts.items():
        assert ours[name] == start and type(ours[name]) is type(start), name
