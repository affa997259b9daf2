"""Tests of the Python controller references (controller/), docs/model.md sections 2-3.

Expected values are computed independently here (naive formulas, hand-written samples).
"""

import math

import numpy as np
import pytest
from scipy import signal

from l1_pneumatic_cosim.controller import (L1_INPUTS, PI_PARAMS, L1FuzzyController, L1Params, PIDController,
                        PIDParams, SPIController, fuzzy_basis, g_l1_norm, reference_system)
from fmu_util import EXACT_L1_PARAMS

CU, CP, CD = (-2.0, 0.0, 2.0), (2.0, 4.0, 6.0), (-0.04, 0.0, 0.04)
WU, WP, WD = 0.5, 0.5, 0.01


def naive_basis(u, p_bar, d):
    """Direct product of Gaussians divided by the sum (fine inside the normal range)."""
    mu = lambda x, c, w: math.exp(-0.5 * ((x - c) / w) ** 2)  # noqa: E731
    prod = np.array([mu(u, cu, WU) * mu(p_bar, cp, WP) * mu(d, cd, WD)
                     for cu in CU for cp in CP for cd in CD])
    return prod / prod.sum()


# ---------------------------------------------------------------- fuzzy basis

def test_basis_far_inputs_are_normalised():
    phi = fuzzy_basis(50.0, 0.0, 10.0)
    assert phi.shape == (27,)
    assert np.all(np.isfinite(phi)) and np.all(phi >= 0.0)
    assert abs(phi.sum() - 1.0) < 1e-12
    # the nearest corner rule (u=+2, p=2 bar, d=+0.04) takes everything
    assert np.argmax(phi) == 9 * 2 + 3 * 0 + 2


def test_basis_far_inputs_vectorised_both_signs():
    u = np.array([-1e3, -50.0, 50.0, 1e3])[:, None]
    d = np.array([-10.0, 10.0])[None, :]
    phi = fuzzy_basis(u, 0.0, d)
    assert phi.shape == (4, 2, 27)
    assert np.all(np.isfinite(phi)) and np.all(phi >= 0.0)
    np.testing.assert_allclose(phi.sum(axis=-1), 1.0, atol=1e-12)


@pytest.mark.parametrize("i", range(3))
@pytest.mark.parametrize("j", range(3))
@pytest.mark.parametrize("l", range(3))
def test_basis_rule_order(i, j, l):
    phi = fuzzy_basis(CU[i], CP[j], CD[l])
    assert int(np.argmax(phi)) == 9 * i + 3 * j + l


def test_basis_matches_naive_product_in_normal_range():
    rng = np.random.default_rng(1)
    u = rng.uniform(-3.0, 3.0, 200)
    p = rng.uniform(1.0, 7.0, 200)
    d = rng.uniform(-0.06, 0.06, 200)
    phi = fuzzy_basis(u, p, d)
    assert phi.shape == (200, 27)
    for k in range(200):
        np.testing.assert_allclose(phi[k], naive_basis(u[k], p[k], d[k]), rtol=1e-12,
                                   atol=1e-15)


def test_basis_bitwise_equals_c_order_loop():
    """The C FMU's loop order: z*z per membership, (u + p) + d, max, libm exp, sequential sum."""
    def c_loop(x):
        ls = [[-0.5 * (((xi - c) / w) * ((xi - c) / w)) for c in cs]
              for xi, cs, w in zip(x, (CU, CP, CD), (WU, WP, WD))]
        ex = [(ls[0][i] + ls[1][j]) + ls[2][l] for i in range(3) for j in range(3)
              for l in range(3)]
        m = max(ex)
        w = [math.exp(e - m) for e in ex]
        tot = 0.0
        for wj in w:
            tot += wj
        return [wj / tot for wj in w]

    rng = np.random.default_rng(2)
    x = np.column_stack([rng.uniform(-4, 4, 500), rng.uniform(0, 8, 500),
                         rng.uniform(-0.08, 0.08, 500)])
    phi = fuzzy_basis(x[:, 0], x[:, 1], x[:, 2])
    for k in range(500):
        assert phi[k].tolist() == c_loop(x[k])


@pytest.mark.parametrize("edge", [0.0, 1e-300, 1e200, -1e200, math.inf, -math.inf, math.nan])
def test_one_samples_basis_is_the_vectors_bit_for_bit(edge):
    """A sample alone (Python floats, the closed loop's path) gives the bits of the same sample in
    an array, also where inputs are far, infinite or NaN (all NaN then)."""
    rng = np.random.default_rng(3)
    x = np.column_stack([rng.uniform(-4, 4, 60), rng.uniform(0, 8, 60), rng.uniform(-0.08, 0.08, 60)])
    x[::3, 0], x[1::3, 1], x[2::3, 2] = edge, edge, edge
    custom = dict(centres_u=(-1.0, 0.5, 3.0), w_u=0.7, centres_d=(-0.02, 0.01, 0.05), w_d=0.02)
    for kw in ({}, custom):
        with np.errstate(all="ignore"):
            vector = fuzzy_basis(x[:, 0], x[:, 1], x[:, 2], **kw)
        for k in range(len(x)):
            one = fuzzy_basis(*x[k], **kw)
            assert one.shape == (27,)
            np.testing.assert_array_equal(one, vector[k])
    with pytest.raises(ValueError, match="three centres"):
        fuzzy_basis(0.0, 0.0, 0.0, centres_u=(0.0, 1.0))


def test_basis_custom_centres_are_used():
    phi = fuzzy_basis(1.0, 0.0, 0.0, centres_u=(1.0, 5.0, 9.0), w_u=1.0,
                      centres_p=(0.0, 5.0, 9.0), w_p=1.0, centres_d=(0.0, 5.0, 9.0), w_d=1.0)
    assert int(np.argmax(phi)) == 0


# ---------------------------------------------------------------- L1 law

def test_initial_diagnostics_and_reset():
    p = L1Params(**EXACT_L1_PARAMS, variant=0, theta_0=0.3, Omega_0=0.5)
    ctl = L1FuzzyController(p)

    def check():
        assert ctl.u == 0.0
        assert ctl.s == ctl.s_hat == ctl.s_tilde == ctl.d == ctl.eta == 0.0
        assert ctl.Omega_hat == 0.5
        assert ctl.theta_hat.shape == (27,) and np.all(ctl.theta_hat == 0.3)
        assert ctl.theta_norm == pytest.approx(0.3 * math.sqrt(27), rel=1e-14)

    check()
    ctl.update(0.01, 0.02, 0.0, 0.0, 0.0, 0.0, 0.0, 4e5, 4e5)
    assert ctl.u != 0.0
    ctl.reset()
    check()


def test_default_parameters():
    """The values themselves (tests/test_l1_closed_forms.py holds them equal to model.toml): the
    default is variant 6 on bench sensing with the bench gains."""
    p = L1Params()
    assert (p.lam, p.alpha, p.K, p.Gamma, p.variant) == (12.0, 10.0, 65.0, 1.0, 6)
    assert (p.K_pc, p.z_D, p.w_beta) == (4.0, 20.0, 30.0)
    assert (p.sensing, p.obs_w0, p.obs_input, p.obs_k, p.obs_c, p.Omega_n) == (1, 100.0, 0, 1262.0, 8.8, 40.0)
    assert (p.Omega_min, p.Omega_max, p.Omega_0) == (0.01, 20.0, 0.01)
    assert (p.theta_max, p.theta_0, p.u_max, p.Ts) == (20.0, 0.0, 10.0, 1e-3)
    assert (tuple(p.c_u), p.w_u, tuple(p.c_p), p.w_p, tuple(p.c_d), p.w_d) == (
        CU, WU, CP, WP, CD, WD)


def test_two_hand_computed_samples():
    Ts, K, alpha, lam, Gamma = 1e-3, 65.0, 10.0, 2.5, 1e5
    p = L1Params(**EXACT_L1_PARAMS, variant=0, Gamma=Gamma, theta_0=0.5, Omega_0=1.0)
    ctl = L1FuzzyController(p)

    # sample 0: e = 0.001, e' = -0.001, e'' = -0.0005, p_bar = 4 bar
    s0 = -0.0005 + 2 * 2.5 * (-0.001) + 2.5 ** 2 * 0.001          # 0.00075
    d0 = 0.02 + 2 * 2.5 * (-0.0005) + 2.5 ** 2 * (-0.001) + 10 * s0  # 0.01875
    assert s0 == pytest.approx(0.00075) and d0 == pytest.approx(0.01875)
    u1 = ctl.update(0.001, 0.0, 0.0, 0.02, 0.0, 0.001, 0.0005, 5e5, 3e5)
    phi0 = naive_basis(0.0, 4.0, d0)
    # first sample: s_hat = s, s_tilde = 0 -> no adaptation; eta = 0.5 * sum(phi) = 0.5
    assert ctl.s == pytest.approx(s0, rel=1e-13)
    assert ctl.d == pytest.approx(d0, rel=1e-13)
    assert ctl.s_tilde == 0.0
    assert ctl.Omega_hat == 1.0
    np.testing.assert_array_equal(ctl.theta_hat, 0.5)
    np.testing.assert_allclose(ctl.phi, phi0, rtol=1e-12, atol=1e-15)
    assert ctl.eta == pytest.approx(0.5, rel=1e-14)
    s_hat1 = s0 + Ts * (-alpha * s0 - 1.0 * 0.0 + 0.5)
    assert ctl.s_hat == pytest.approx(s_hat1, rel=1e-13)
    assert u1 == pytest.approx(Ts * K * 0.5, rel=1e-14) and ctl.u == u1   # 0.0325

    # sample 1: e = 0.002, e' = 0.001, e'' = 0.0, p_bar = 4.5 bar, yr''' = -0.01
    s1 = 0.0 + 2 * lam * 0.001 + lam ** 2 * 0.002                   # 0.0175
    d1 = -0.01 + 0.0 + lam ** 2 * 0.001 + alpha * s1                # 0.17125
    d1 = 0.17125 - 0.2   # shift yr''' so that d stays near the d centres: d1 = -0.02875
    u2 = ctl.update(0.003, 0.002, 0.001, -0.01 - 0.2, 0.001, 0.001, 0.001, 5e5, 4e5)
    phi1 = naive_basis(u1, 4.5, d1)
    s_tilde1 = s_hat1 - s1
    Omega1 = min(max(1.0 + Ts * Gamma * s_tilde1 * u1, 0.01), 20.0)
    theta1 = np.clip(0.5 - Ts * Gamma * s_tilde1 * phi1, -20.0, 20.0)
    eta1 = float(np.dot(phi1, theta1))
    s_hat2 = s_hat1 + Ts * (-alpha * s_hat1 - Omega1 * u1 + eta1)
    u2_expected = min(max(u1 + Ts * K * (eta1 - Omega1 * u1), -10.0), 10.0)
    assert 0.01 < Omega1 < 20.0 and abs(Omega1 - 1.0) > 1e-3    # the update is visible
    assert ctl.s == pytest.approx(s1, rel=1e-13)
    assert ctl.d == pytest.approx(d1, rel=1e-12)
    assert ctl.s_tilde == pytest.approx(s_tilde1, rel=1e-12)
    assert ctl.Omega_hat == pytest.approx(Omega1, rel=1e-13)
    np.testing.assert_allclose(ctl.phi, phi1, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(ctl.theta_hat, theta1, rtol=1e-13)
    assert ctl.theta_norm == pytest.approx(np.linalg.norm(theta1), rel=1e-13)
    assert ctl.eta == pytest.approx(eta1, rel=1e-13)
    assert ctl.s_hat == pytest.approx(s_hat2, rel=1e-12)
    assert u2 == pytest.approx(u2_expected, rel=1e-13) and ctl.u == u2


def adversarial_inputs(rng, n):
    """Both signs, magnitudes log-uniform from 1e-6 up to `scale` (huge errors and d)."""
    def big(scale):
        return rng.choice([-1.0, 1.0], n) * 10.0 ** rng.uniform(-6, np.log10(scale), n)
    return dict(y_ref=big(1e2), y_ref_d=big(1e3), y_ref_dd=big(1e4), y_ref_ddd=big(1e5),
                y=big(1e2), v=big(1e3), a=big(1e5),
                p_P=rng.uniform(0.0, 1e7, n), p_N=rng.uniform(0.0, 1e7, n))


@pytest.mark.parametrize("Gamma", [1e4, 1e7, 1e10])
def test_projection_keeps_every_bound(Gamma):
    rng = np.random.default_rng(int(np.log10(Gamma)))
    p = L1Params(**EXACT_L1_PARAMS, variant=0, Gamma=Gamma)
    out = L1FuzzyController(p).run(adversarial_inputs(rng, 3000))
    for name in ("u", "u_next", "Omega_hat", "theta_hat", "s_hat", "eta", "phi"):
        assert np.all(np.isfinite(out[name])), name
    assert np.all((out["Omega_hat"] >= p.Omega_min) & (out["Omega_hat"] <= p.Omega_max))
    assert np.all(np.abs(out["theta_hat"]) <= p.theta_max)
    assert np.all(np.abs(out["u"]) <= p.u_max) and np.all(np.abs(out["u_next"]) <= p.u_max)
    # the bounds are actually reached, otherwise the test proves nothing
    assert np.any(np.abs(out["u_next"]) == p.u_max)
    assert np.any(np.abs(out["theta_hat"]) == p.theta_max)


def test_run_equals_update_loop():
    rng = np.random.default_rng(7)
    n = 200
    t = np.arange(n) * 1e-3
    inputs = dict(y_ref=0.05 * np.sin(t), y_ref_d=0.05 * np.cos(t), y_ref_dd=-0.05 * np.sin(t),
                  y_ref_ddd=-0.05 * np.cos(t), y=rng.normal(0, 1e-3, n),
                  v=rng.normal(0, 1e-2, n), a=rng.normal(0, 1e-2, n),
                  p_P=np.full(n, 5e5), p_N=np.full(n, 4e5))
    p = L1Params(**EXACT_L1_PARAMS, variant=0, Gamma=1e5)
    out = L1FuzzyController(p).run(inputs)
    ctl = L1FuzzyController(p)
    for k in range(n):
        assert out["u"][k] == ctl.u                   # output at k = state before update k
        u_next = ctl.update(*(inputs[name][k] for name in L1_INPUTS))
        assert out["u_next"][k] == u_next
        assert out["s_hat"][k] == ctl.s_hat and out["Omega_hat"][k] == ctl.Omega_hat
        np.testing.assert_array_equal(out["theta_hat"][k], ctl.theta_hat)
    np.testing.assert_array_equal(out["u"][1:], out["u_next"][:-1])


def test_predictor_and_filter_share_eta_minus_omega_u():
    """Unclamped: (u_{k+1} - u_k)/K = s_hat_{k+1} - s_hat_k + alpha*Ts*s_hat_k exactly."""
    n = 2000
    t = np.arange(n) * 1e-3
    A, w = 0.05, 0.4 * np.pi
    inputs = dict(y_ref=A * np.sin(w * t), y_ref_d=A * w * np.cos(w * t),
                  y_ref_dd=-A * w ** 2 * np.sin(w * t), y_ref_ddd=-A * w ** 3 * np.cos(w * t),
                  y=0.9 * A * np.sin(w * t), v=0.9 * A * w * np.cos(w * t),
                  a=-0.9 * A * w ** 2 * np.sin(w * t), p_P=np.full(n, 5e5), p_N=np.full(n, 4e5))
    p = L1Params(**EXACT_L1_PARAMS, variant=0, Gamma=1e6)
    out = L1FuzzyController(p).run(inputs)
    free = np.abs(out["u_next"]) < p.u_max                  # samples where u is not clamped
    assert free.sum() > n // 2
    s_hat_k = out["s"] + out["s_tilde"]                     # prediction used at sample k
    lhs = ((out["u_next"] - out["u"]) / p.K)[free]
    rhs = (out["s_hat"] - s_hat_k + p.alpha * p.Ts * s_hat_k)[free]
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-14)
    assert np.max(np.abs(lhs)) > 1e-6                        # not trivially zero


# ---------------------------------------------------------------- SPI yardstick

def test_spi_is_pi_on_s_when_unclamped():
    n = 500
    rng = np.random.default_rng(3)
    yr, yr1, yr2 = rng.normal(0, 1e-3, (3, n))
    K, alpha, lam, Ts = 30.0, 10.0, 2.5, 1e-3
    spi = SPIController(K=K, alpha=alpha, lam=lam, u_max=1e9, Ts=Ts)
    u = np.array([spi.update(yr[k], yr1[k], yr2[k], 0.0, 0.0, 0.0) for k in range(n)])
    s = yr2 + 2 * lam * yr1 + lam ** 2 * yr
    expected = K * (s - s[0] + alpha * Ts * np.cumsum(s))      # u_{k+1}
    np.testing.assert_allclose(u, expected, rtol=0, atol=1e-12)


def test_spi_run():
    n = 100
    rng = np.random.default_rng(4)
    inputs = {name: rng.normal(0, 1e-2, n) for name in L1_INPUTS}
    out = SPIController().run(inputs)
    spi = SPIController()
    for k in range(n):
        assert out["u"][k] == spi.u
        assert out["u_next"][k] == spi.update(*(inputs[name][k] for name in
                                                ("y_ref", "y_ref_d", "y_ref_dd", "y", "v", "a")))
    np.testing.assert_array_equal(out["u"][1:], out["u_next"][:-1])


def test_spi_state_clamp():
    spi = SPIController(K=30.0)
    assert spi.u == 0.0
    for _ in range(100):
        u = spi.update(1.0, 0.0, 0.0, 0.0, 0.0, 0.0)           # large constant s
        assert abs(u) <= 10.0
    assert u == 10.0
    # the state clamp is the anti-windup: s of the other sign leaves the limit at once
    u = spi.update(-1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert u < 10.0


# ---------------------------------------------------------------- reference system

@pytest.mark.parametrize("Omega", [0.01, 0.1, 10.0 / 65.0, 1.0, 20.0])
def test_reference_system_G_and_its_L1_norm(Omega):
    K, alpha = 65.0, 10.0
    ref = reference_system(Omega, K, alpha)
    # G = H (1 - C)
    cn, cd = ref["C"]
    hn, hd = ref["H"]
    num = np.polymul(hn, np.polysub(cd, cn))
    den = np.polymul(hd, cd)
    np.testing.assert_allclose(np.trim_zeros(num, "f"), np.trim_zeros(ref["G"][0], "f"))
    np.testing.assert_allclose(den, ref["G"][1])
    # ||G||_L1 by numerical integration of |impulse response|
    fast, slow = 1.0 / max(alpha, Omega * K), 1.0 / min(alpha, Omega * K)
    t = np.unique(np.concatenate([np.linspace(0.0, 20 * fast, 200001),
                                  np.linspace(20 * fast, 40 * slow, 200001)]))
    if math.isclose(alpha, Omega * K):
        g = (1.0 - alpha * t) * np.exp(-alpha * t)           # s/(s+a)^2 = 1/(s+a) - a/(s+a)^2
    else:
        r, poles, _ = signal.residue(*ref["G"])              # g(t) = sum r_i exp(p_i t)
        g = np.real(sum(ri * np.exp(pi * t) for ri, pi in zip(r, poles)))
    numeric = np.trapezoid(np.abs(g), t)
    assert ref["G_L1"] == pytest.approx(numeric, rel=1e-6)
    assert g_l1_norm(Omega, K, alpha) == ref["G_L1"]
    assert ref["L_max"] == pytest.approx(1.0 / numeric, rel=1e-6)


# ---------------------------------------------------------------- PID / PI

def test_pid_parameters():
    p = PIDParams()
    assert (p.Kp, p.Ki, p.Kd, p.u_max, p.Ts) == (250.0, 40.0, 15.0, 10.0, 1e-3)
    assert (PI_PARAMS.Kp, PI_PARAMS.Ki, PI_PARAMS.Kd) == (250.0, 50.0, 0.0)
    assert (PI_PARAMS.u_max, PI_PARAMS.Ts) == (10.0, 1e-3)


#: the PID law on its velocity input (exact sensing; the default, bench, estimates v from y)
EXACT_PID = PIDParams(sensing=0)


def test_pid_hand_computed():
    pid = PIDController(EXACT_PID)
    # e = 0.002, yr' - v = 0.01: u = 250*0.002 + 40*0 + 15*0.01 = 0.65
    assert pid.output(0.01, 0.02, 0.008, 0.01) == pytest.approx(0.65, rel=1e-14)
    assert pid.I == 0.0                                       # output() keeps the state
    assert pid.update(0.01, 0.02, 0.008, 0.01) == pytest.approx(0.65, rel=1e-14)
    assert pid.I == pytest.approx(2e-6, rel=1e-14)
    assert pid.output(0.01, 0.02, 0.008, 0.01) == pytest.approx(0.65 + 40 * 2e-6, rel=1e-14)
    pi = PIDController(PI_PARAMS)
    pi.I = 0.01
    # Kd = 0: the velocity is ignored; u = 250*(-0.001) + 50*0.01 = 0.25
    assert pi.output(0.0, 5.0, 0.001, -3.0) == pytest.approx(0.25, rel=1e-14)
    assert pid.output(1.0, 0.0, 0.0, 0.0) == 10.0 and pid.output(-1.0, 0.0, 0.0, 0.0) == -10.0


def test_pid_conditional_integration():
    pid = PIDController(EXACT_PID)
    # saturated at +10 with e > 0: frozen
    assert pid.update(0.1, 0.0, 0.0, 0.0) == 10.0 and pid.I == 0.0
    # saturated at -10 with e < 0: frozen
    assert pid.update(-0.1, 0.0, 0.0, 0.0) == -10.0 and pid.I == 0.0
    # saturated at +10 by the derivative term while e < 0: integrates (leaves saturation)
    assert pid.update(0.0, 1.0, 0.001, 0.0) == 10.0
    assert pid.I == pytest.approx(-1e-6, rel=1e-14)
    # saturated at -10 while e > 0: integrates
    pid.reset()
    assert pid.update(0.001, -1.0, 0.0, 0.0) == -10.0
    assert pid.I == pytest.approx(1e-6, rel=1e-14)
    # not saturated: integrates
    pid.reset()
    pid.update(0.001, 0.0, 0.0, 0.0)
    assert pid.I == pytest.approx(1e-6, rel=1e-14)


def test_pid_saturation_boundary_counts_as_saturated():
    pid = PIDController(PIDParams(Kp=1.0, Ki=0.0, Kd=0.0, u_max=10.0))
    assert pid.update(10.0, 0.0, 0.0, 0.0) == 10.0 and pid.I == 0.0     # |raw| == u_max
    assert pid.update(9.5, 0.0, 0.0, 0.0) == 9.5 and pid.I == pytest.approx(9.5e-3)


def test_pid_run():
    n = 50
    rng = np.random.default_rng(5)
    inputs = dict(y_ref=rng.normal(0, 0.05, n), y_ref_d=rng.normal(0, 0.1, n),
                  y=rng.normal(0, 0.05, n), v=rng.normal(0, 0.1, n))
    out = PIDController().run(inputs)
    pid = PIDController()
    for k in range(n):
        args = [inputs[name][k] for name in ("y_ref", "y_ref_d", "y", "v")]
        assert out["I"][k] == pid.I
        assert out["u"][k] == pid.output(*args) == pid.update(*args)
