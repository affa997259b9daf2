"""Tests of the Python plant reference (plant/) against docs/model.md section 1.

Expected values come from independent computations written out here (closed forms, conserved
quantities, hand-coded ISO 6358 flows), never from the code under test.
"""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from l1_pneumatic_cosim.plant import (TUNABLE, PlantParams, PlantReference, acceleration, end_stop_force, flow_function,
                   friction_force, initial_state, orifice_flow, rest_pressure, rhs, simulate, valve_flows)

PAR = PlantParams()
GAIN = PAR.rho0 * math.sqrt(PAR.T0 / PAR.T)     # rho0*sqrt(T0/T) of the ISO 6358 flow


def f_ref(x, b=PAR.b_crit, xl=PAR.x_lam):
    """docs/model.md f(x), written independently of l1_pneumatic_cosim.plant.valve."""
    if x <= b:
        return 1.0
    if x <= xl:
        return math.sqrt(1.0 - ((x - b) / (1.0 - b)) ** 2)
    return math.sqrt(1.0 - ((xl - b) / (1.0 - b)) ** 2) * (1.0 - x) / (1.0 - xl)


def m_ref(C, pu, pd):
    """Mass flow kg/s from pu to pd (pu >= pd)."""
    return C * pu * GAIN * f_ref(pd / pu)


def chamber_balance(A_in, A_out, par=PAR):
    """Pressure where supply inflow through A_in equals exhaust outflow through A_out."""
    return brentq(lambda p: m_ref(A_in, par.p_s, p) - m_ref(A_out, p, par.p_e),
                  par.p_e, par.p_s, xtol=1e-10, rtol=1e-15)


# ---------------------------------------------------------------- rest pressure

def test_rest_pressure_closed_form_and_balance():
    p = rest_pressure(PAR)
    assert abs(p - 5.3005e5) < 1e2
    b, ps = PAR.b_crit, PAR.p_s
    # Exhaust leak is choked (p_e/p < b), supply leak subsonic: p_s*f(p/p_s) = p, i.e. with
    # z = p/p_s: (1 + (1-b)^2) z^2 - 2 b z + b^2 - (1-b)^2 = 0.
    assert PAR.p_e / p < b < p / ps < PAR.x_lam
    a2, a1, a0 = 1 + (1 - b) ** 2, -2 * b, b * b - (1 - b) ** 2
    z = (-a1 + math.sqrt(a1 * a1 - 4 * a2 * a0)) / (2 * a2)
    assert p == pytest.approx(z * ps, abs=1e-6)

    # qP(0, p_rest) == 0 relative to the leak flow at 1 bar difference (2 bar -> 1 bar).
    scale = PAR.C_leak * 2e5 * GAIN * math.sqrt(1 - ((0.5 - b) / (1 - b)) ** 2)
    qP, qN = valve_flows(0.0, p, p, PAR)
    assert abs(qP) < 1e-12 * scale and abs(qN) < 1e-12 * scale

    # Mass balance by the direct formulas: subsonic supply leak == choked exhaust leak.
    supply = PAR.C_leak * ps * GAIN * math.sqrt(1 - ((p / ps - b) / (1 - b)) ** 2)
    exhaust = PAR.C_leak * p * GAIN
    assert supply == pytest.approx(exhaust, rel=1e-12)
    assert orifice_flow(PAR.C_leak, ps, p, PAR) == pytest.approx(supply, rel=1e-14)
    assert orifice_flow(PAR.C_leak, p, PAR.p_e, PAR) == pytest.approx(exhaust, rel=1e-14)


def test_rest_pressure_independent_of_leak_and_initial_state():
    p = rest_pressure(PAR)
    assert rest_pressure(PAR.replace(C_leak=3e-9)) == pytest.approx(p, abs=1e-6)
    np.testing.assert_array_equal(initial_state(PAR), [0.0, 0.0, p, p])
    x0 = initial_state(PAR.replace(y_0=0.1, v_0=-0.2, p_P0=4e5))
    np.testing.assert_array_equal(x0, [0.1, -0.2, 4e5, p])
    with pytest.raises(ValueError):
        rest_pressure(PAR.replace(C_leak=0.0, p_P0=2e5, p_N0=2e5))


# ---------------------------------------------------------------- valve

def test_flow_function_shape():
    b, xl = PAR.b_crit, PAR.x_lam
    f = lambda x: flow_function(x, b, xl)
    eps = 1e-10
    assert abs(f(b + eps) - f(b - eps)) < 1e-9
    assert abs(f(xl + eps) - f(xl - eps)) < 1e-7       # slopes there are O(50)
    assert f(1.0) == 0.0
    assert f(0.0) == 1.0 and f(-0.5) == 1.0
    assert f(0.65) == pytest.approx(math.sqrt(0.75), rel=1e-15)   # (0.65-0.3)/0.7 = 0.5
    xs = np.linspace(0.0, 1.0, 200001)
    fs = flow_function(xs, b, xl)
    assert np.all(np.diff(fs) <= 0.0)
    np.testing.assert_allclose(fs, [f_ref(x) for x in xs], rtol=1e-14, atol=1e-16)
    # The scalar fast path (used inside the integrator) must agree with the definition too.
    scalar = [f(float(x)) for x in xs[::20]]
    np.testing.assert_allclose(scalar, [f_ref(x) for x in xs[::20]], rtol=1e-14, atol=1e-16)
    # Laminar branch is the straight line from (x_lam, f(x_lam)) to (1, 0).
    assert f(0.9995) == pytest.approx(0.5 * f_ref(xl), rel=1e-9)


def test_orifice_flow_sign_and_regimes():
    C = 2e-9
    assert orifice_flow(C, 5e5, 5e5, PAR) == 0.0
    assert orifice_flow(C, 6e5, 1e5, PAR) == pytest.approx(C * 6e5 * GAIN, rel=1e-15)  # choked
    hot = PAR.replace(T=330.0)                           # flow scales with sqrt(T0/T)
    want_hot = C * 6e5 * 1.185 * math.sqrt(293.15 / 330.0)
    assert orifice_flow(C, 6e5, 1e5, hot) == pytest.approx(want_hot, rel=1e-15)
    assert orifice_flow(np.array([C]), 6e5, 1e5, hot)[0] == pytest.approx(want_hot, rel=1e-15)
    w = orifice_flow(C, 3e5, 4e5, PAR)
    assert w < 0 and w == pytest.approx(-m_ref(C, 4e5, 3e5), rel=1e-14)
    assert orifice_flow(C, 4e5, 3e5, PAR) == pytest.approx(-w, rel=1e-15)
    p1 = np.array([1e5, 3e5, 6e5, 4e5])
    p2 = np.array([6e5, 3e5, 1e5, 3.999e5])
    want = [-m_ref(C, 6e5, 1e5), 0.0, m_ref(C, 6e5, 1e5), m_ref(C, 4e5, 3.999e5)]
    np.testing.assert_allclose(orifice_flow(C, p1, p2, PAR), want, rtol=1e-14)


@pytest.mark.parametrize("u", [-25.0, -10.0, -3.0, 0.0, 4.0, 10.0, 25.0])
def test_valve_flows_conductances(u):
    pP, pN = 4.2e5, 2.7e5
    uc = min(max(u, -10.0), 10.0)
    A = PAR.C_max * max(uc, 0) / 10.0 + PAR.C_leak
    B = PAR.C_max * max(-uc, 0) / 10.0 + PAR.C_leak
    qP_want = m_ref(A, PAR.p_s, pP) - m_ref(B, pP, PAR.p_e)
    qN_want = m_ref(B, PAR.p_s, pN) - m_ref(A, pN, PAR.p_e)
    qP, qN = valve_flows(u, pP, pN, PAR)
    assert qP == pytest.approx(qP_want, rel=1e-13)
    assert qN == pytest.approx(qN_want, rel=1e-13)
    qPv, qNv = valve_flows(np.array([u, u]), np.array([pP, pP]), np.array([pN, pN]), PAR)
    np.testing.assert_allclose(qPv, qP, rtol=1e-14)
    np.testing.assert_allclose(qNv, qN, rtol=1e-14)


# ---------------------------------------------------------------- equations

def test_rhs_matches_hand_written_equations():
    par = PAR
    x = np.array([0.07, -0.3, 4.4e5, 2.1e5])
    u, F = 3.5, 120.0
    y, v, pP, pN = x
    A = par.C_max * 0.35 + par.C_leak
    B = par.C_leak
    qP = m_ref(A, par.p_s, pP) - m_ref(B, pP, par.p_e)
    qN = m_ref(B, par.p_s, pN) - m_ref(A, pN, par.p_e)
    VP, VN = par.V0 + par.S * y, par.V0 - par.S * y
    # Chamber energy balance: dp/dt = k/V * (r*T*q - p*dV/dt).
    dpP = par.k / VP * (par.r * par.T * qP - pP * par.S * v)
    dpN = par.k / VN * (par.r * par.T * qN + pN * par.S * v)
    acc = (par.S * (pP - pN) - par.b_v * v - F) / par.M
    np.testing.assert_allclose(rhs(0.0, x, u, F, par), [v, acc, dpP, dpN], rtol=1e-13)
    # a has direct feedthrough from F_ext: da/dF = -1/M.
    assert acceleration(x, F, par) - acceleration(x, 0.0, par) == pytest.approx(-F / par.M)
    assert acceleration(x, F, par) == pytest.approx(acc, rel=1e-14)


FRICTION = dict(F_c=100.0, F_s=150.0, v_s=0.01, v_t=1e-3)


@pytest.mark.parametrize("v", [0.0, 1e-3, -1e-3, 4e-4, 0.01, -0.02, 0.5, -3.0])
def test_friction_force_formula(v):
    par = PAR.replace(**FRICTION)
    stribeck = 100.0 + 50.0 * math.exp(-((v / 0.01) ** 2))       # F_c + (F_s - F_c) e^-(v/v_s)^2
    assert friction_force(v, par) == pytest.approx(stribeck * math.tanh(v / 1e-3), rel=1e-15, abs=0.0)
    assert friction_force(-v, par) == -friction_force(v, par)  # odd: it opposes the motion
    assert friction_force(v, PAR) == 0.0                       # default: no dry friction
    if abs(v) >= 0.5:
        assert friction_force(v, par) == math.copysign(100.0, v)  # the Coulomb level far from rest


def test_rhs_with_dry_friction():
    par = PAR.replace(**FRICTION)
    x = np.array([0.02, 4e-3, 4.1e5, 3.3e5])
    y, v, pP, pN = x
    F_fric = (100.0 + 50.0 * math.exp(-0.16)) * math.tanh(4.0)
    acc = (par.S * (pP - pN) - par.b_v * v - F_fric - 30.0) / par.M
    assert rhs(0.0, x, 1.0, 30.0, par)[1] == pytest.approx(acc, rel=1e-14)
    assert acceleration(x, 30.0, par) == pytest.approx(acc, rel=1e-14)
    # the chambers do not see the friction
    np.testing.assert_array_equal(rhs(0.0, x, 1.0, 30.0, par)[[0, 2, 3]], rhs(0.0, x, 1.0, 30.0, PAR)[[0, 2, 3]])


def test_end_stop_force_mirrored():
    par = PAR
    assert end_stop_force(0.2499, 1.0, par) == 0.0
    assert end_stop_force(0.25, 1.0, par) == 0.0
    assert end_stop_force(0.252, 0.1, par) == pytest.approx(-1e6 * 0.002 - 2e3 * 0.1)
    assert end_stop_force(-0.252, -0.1, par) == pytest.approx(1e6 * 0.002 + 2e3 * 0.1)


# ---------------------------------------------------------------- simulations

def test_adiabatic_closed_valve_conserves_pV_k():
    # u = 0 and C_leak = 0: A = B = 0, no mass flow; a force sine drives the piston.
    par = PAR.replace(C_leak=0.0, p_P0=4e5, p_N0=3e5)
    out = simulate(0.0, lambda t: 300.0 * math.sin(2 * math.pi * 1.3 * t), 3.0, 1e-2, par)
    VP = par.V0 + par.S * out["y"]
    VN = par.V0 - par.S * out["y"]
    assert np.ptp(out["y"]) > 5e-3                       # the motion is real
    invP = out["p_P"] * VP ** par.k / (4e5 * par.V0 ** par.k)
    invN = out["p_N"] * VN ** par.k / (3e5 * par.V0 ** par.k)
    assert np.max(np.abs(invP - 1.0)) < 1e-9
    assert np.max(np.abs(invN - 1.0)) < 1e-9


def test_gas_spring_equilibrium():
    # Closed valve, no leakage: the piston settles where S*(pP - pN) = F_ext with
    # p*V^k conserved in each chamber (damped only by b_v).
    par = PAR.replace(C_leak=0.0, p_P0=4e5, p_N0=4e5)
    F = 500.0
    p0, V0, S, k = 4e5, par.V0, par.S, par.k
    net = lambda y: S * p0 * ((V0 / (V0 + S * y)) ** k - (V0 / (V0 - S * y)) ** k) - F
    y_eq = brentq(net, -0.2, 0.0, xtol=1e-15)
    out = simulate(0.0, F, 7.0, 5e-2, par)
    assert out["y"][-1] == pytest.approx(y_eq, abs=1e-9)
    assert abs(out["v"][-1]) < 1e-8
    assert par.S * (out["p_P"][-1] - out["p_N"][-1]) == pytest.approx(F, abs=1e-3)
    assert abs(out["a"][-1]) < 1e-6


@pytest.mark.parametrize("side", [+1, -1])
def test_end_stop_penetration(side):
    # Full valve opening drives the piston into a stop against a constant F_ext; the chamber
    # pressures go to their own leakage balances (v = 0 at rest), independent of the volume.
    u = 10.0 * side
    F = 500.0 * side                                     # opposes the push
    A, B = PAR.C_max + PAR.C_leak, PAR.C_leak
    p_high = chamber_balance(A, B)                       # pressurised chamber
    p_low = chamber_balance(B, A)                        # exhausted chamber
    pP, pN = (p_high, p_low) if side > 0 else (p_low, p_high)
    # Static balance in the stop: S*(pP - pN) - F_ext - k_stop*(y -+ y_stop) = 0.
    pen_want = side * (PAR.S * (pP - pN) - F) / PAR.k_stop
    par = PAR.replace(y_0=side * PAR.y_stop, p_P0=pP, p_N0=pN)
    out = simulate(u, F, 2.0, 1e-2, par)
    pen = side * (out["y"][-1] - side * PAR.y_stop)
    assert pen_want > 1e-3                               # a real penetration (about 2 mm)
    assert pen == pytest.approx(pen_want, abs=1e-9)
    assert out["p_P"][-1] == pytest.approx(pP, abs=1e-4)
    assert out["p_N"][-1] == pytest.approx(pN, abs=1e-4)


@pytest.mark.slow       # over a second: an end-to-end run
def test_chirp_and_end_stop_run_is_bounded():
    def u_of_t(t):
        if t < 1.5:
            return 10.0                                  # full opening: into the upper stop
        return 6.0 * math.sin(2 * math.pi * (0.5 * (t - 1.5) + 2.0 * (t - 1.5) ** 2))

    F_of_t = lambda t: 200.0 * math.tanh(5.0 * math.sin(2 * math.pi * 0.15 * t))
    out = simulate(u_of_t, F_of_t, 3.0, 1e-3)
    assert len(out["t"]) == 3001 and out["t"][-1] == 3.0
    for key in ("y", "v", "a", "p_P", "p_N"):
        assert np.all(np.isfinite(out[key]))
    assert out["y"].max() > PAR.y_stop                   # the stop was hit
    # Penetration bound: static (S*(p_s - p_e) + 200 N)/k_stop ~ 2.9 mm plus impact.
    assert np.max(np.abs(out["y"])) < PAR.y_stop + 5e-3
    for key in ("p_P", "p_N"):
        assert out[key].min() > PAR.p_e - 1.0 and out[key].max() < PAR.p_s + 1.0
    np.testing.assert_array_equal(out["u"][:1500], 10.0)


def test_inputs_are_zero_order_held():
    # u is 0 at every t_k = k*h and 10 V in between: held inputs never see the 10 V.
    h = 1e-2
    u_wiggle = lambda t: 0.0 if abs(t / h - round(t / h)) < 1e-9 else 10.0
    out = simulate(u_wiggle, 50.0, 0.5, h)
    ref = simulate(0.0, 50.0, 0.5, h)
    np.testing.assert_allclose(out["y"], ref["y"], rtol=0, atol=1e-15)
    np.testing.assert_allclose(out["p_P"], ref["p_P"], rtol=1e-15)


def test_plant_reference_lock_step():
    plant = PlantReference()
    p_rest = rest_pressure(PAR)
    o = plant.outputs(100.0)
    assert o["y"] == 0.0 and o["v"] == 0.0 and o["p_P"] == p_rest and o["p_N"] == p_rest
    assert o["a"] == pytest.approx(-100.0 / PAR.M, rel=1e-12)   # only F_ext acts at rest
    h = 1e-3
    for _ in range(200):
        plant.do_step(2.0, 100.0, h)
    assert plant.time == pytest.approx(0.2)
    x_after = plant.x.copy()
    out = simulate(2.0, 100.0, 0.2, h)
    np.testing.assert_array_equal([out[k][-1] for k in ("y", "v", "p_P", "p_N")], x_after)
    assert x_after[0] > 0 and x_after[2] > p_rest > x_after[3]  # u > 0 pressurises P
    plant.reset()
    assert plant.time == 0.0
    np.testing.assert_array_equal(plant.x, [0.0, 0.0, p_rest, p_rest])
    with pytest.raises(ValueError):
        plant.do_step(float("nan"), 0.0, h)


@pytest.mark.parametrize("order", [1, 2])
def test_input_derivatives_follow_a_polynomial_force_exactly(order):
    """A force that is a polynomial in time (degree = order), given by its value and derivatives
    at every communication point, is the force itself: the stepped reference equals one
    integration over the whole run with F(t) continuous."""
    from scipy.integrate import solve_ivp
    c1, c2 = 900.0, -1500.0 if order == 2 else 0.0
    F = lambda t: -150.0 + c1 * t + 0.5 * c2 * t * t
    dF = lambda t: c1 + c2 * t
    out = simulate(2.0, F, 0.5, 5e-3, dF_of_t=dF, ddF_of_t=(lambda t: c2) if order == 2 else None)
    whole = solve_ivp(lambda t, x: rhs(t, x, 2.0, F(t), PAR), (0.0, 0.5), initial_state(PAR), method="DOP853",
                      rtol=1e-12, atol=[1e-13, 1e-12, 1e-6, 1e-6], t_eval=out["t"])
    np.testing.assert_allclose(out["y"], whole.y[0], rtol=0, atol=1e-10)
    np.testing.assert_allclose(out["v"], whole.y[1], rtol=0, atol=1e-9)
    held = simulate(2.0, F, 0.5, 5e-3)
    assert np.max(np.abs(held["y"] - whole.y[0])) > 1e-6           # the hold is visibly different
    np.testing.assert_array_equal(out["F_ext"], [F(t) for t in out["t"]])  # the samples are the set values


def test_retune_checks_like_the_fmu():
    assert PAR.retune(M=34.0).M == 34.0
    assert PAR.retune(C_leak=0.0).C_leak == 0.0           # the rest-pressure rule is for the initial state
    with pytest.raises(ValueError, match="not tunable"):
        PAR.retune(S=1e-3)
    with pytest.raises(ValueError, match="not tunable"):
        PAR.retune(y_0=0.1, M=20.0)
    for bad in (dict(M=0.0), dict(p_e=8e5), dict(v_t=0.0), dict(F_c=-1.0)):
        with pytest.raises(ValueError):
            PAR.retune(**bad)
    assert {"S", "V0", "y_0", "p_P0", "rel_tol", "y_stop"}.isdisjoint(TUNABLE)
    assert TUNABLE <= {f for f in PlantParams.__dataclass_fields__}


def test_plant_reference_retune_acts_from_the_next_step():
    a, b = PlantReference(), PlantReference()
    for _ in range(50):
        a.do_step(2.0, 0.0, 1e-3)
        b.do_step(2.0, 0.0, 1e-3)
    b.retune(M=34.0)
    np.testing.assert_array_equal(a.x, b.x)
    a.do_step(2.0, 0.0, 1e-3)
    b.do_step(2.0, 0.0, 1e-3)
    assert b.par.M == 34.0 and abs(b.x[1]) < abs(a.x[1])   # the heavier carriage accelerates less


# ---------------------------------------------------------------- validation

def test_defaults_are_valid():
    assert PAR.validate() is PAR
    assert PAR.rel_tol == 1e-8


@pytest.mark.parametrize("bad", [
    dict(M=0.0), dict(S=-1e-3), dict(V0=4.5e-3 * 0.25), dict(p_e=7e5), dict(p_e=0.0),
    dict(T=0.0), dict(k=0.0), dict(r=-1.0), dict(C_max=-1e-9), dict(C_leak=-1e-12),
    dict(b_crit=1.0), dict(b_crit=-0.1), dict(x_lam=0.3), dict(x_lam=1.0), dict(u_max=0.0),
    dict(y_stop=0.0), dict(k_stop=-1.0), dict(d_stop=-1.0), dict(b_v=-1.0),
    dict(y_0=1.2e-3 / 4.5e-3), dict(y_0=-0.3, y_stop=0.2), dict(p_P0=-1.0),
    dict(p_N0=-1.0), dict(C_leak=0.0), dict(C_leak=0.0, p_P0=3e5),
    dict(M=float("nan")), dict(p_s=float("inf")),
    dict(F_c=-1.0), dict(F_s=-1.0), dict(v_s=0.0), dict(v_t=0.0), dict(v_t=-1e-3),
])
def test_validate_rejects(bad):
    with pytest.raises(ValueError):
        PAR.replace(**bad).validate()
    with pytest.raises(ValueError):
        PlantReference(PAR.replace(**bad))
