"""The study options of the Python L1 reference (controller.L1Options, controller/l1_options.py):
each switch against an exact equivalent where the law has one, the remedies against properties
of their formulas, and options a variant does not use are refused."""
from __future__ import annotations

import math

import numpy as np
import pytest

from l1_pneumatic_cosim.controller import L1FuzzyController, L1Options, L1Params
from l1_pneumatic_cosim.controller.l1_fuzzy import L1_INPUTS
from l1_pneumatic_cosim.controller.l1_options import proj_ball, proj_scalar
from fmu_util import EXACT_L1_PARAMS, EXACT_V5
from recordings import paper_force, record_closed_loop

N_SAMPLES = 1200
H = 1e-3


@pytest.fixture(scope="module")
def recorded(plant_fmu, l1_fmu):
    """Inputs of the former default's loop (variant 5 on exact sensing): the laws here take v and a."""
    return record_closed_loop(plant_fmu, l1_fmu, N_SAMPLES, EXACT_V5, force=lambda t: paper_force(t) + 150.0 * (t > 0.6))


def exact(**parameters) -> L1Params:
    """L1Params on exact sensing with the exact-state gains (EXACT_L1_PARAMS), then `parameters`."""
    return L1Params(**{**EXACT_L1_PARAMS, **parameters})


def drive(recorded, params, options=None):
    """u and s_hat at every communication point (one do_step of Ts each), and the controller."""
    ctrl = L1FuzzyController(params, options)
    u, s_hat = np.empty(N_SAMPLES), np.empty(N_SAMPLES)
    for k in range(N_SAMPLES):
        u[k] = ctrl.u
        ctrl.do_step(H, *(recorded[name][k] for name in L1_INPUTS))
        s_hat[k] = ctrl.s_hat
    return u, s_hat, ctrl


@pytest.mark.parametrize("variant,options,same_as", [
    (3, {"beta": False}, 2),                          # variant 3 is variant 2 with beta
    (3, {"beta": False, "filter2": False}, 1),        # variant 2 is variant 1 with D = (s + z_D)/s^2
])
def test_switches_give_the_simpler_variant(recorded, variant, options, same_as):
    u, _, _ = drive(recorded, exact(variant=variant, Gamma=1e3), L1Options(**options))
    want, _, _ = drive(recorded, exact(variant=same_as, Gamma=1e3))
    full, _, _ = drive(recorded, exact(variant=variant, Gamma=1e3))
    assert np.array_equal(u, want)
    assert not np.array_equal(u, full)


def test_low_pass_beyond_the_sampling_rate_is_no_filter(recorded):
    """e^(-lpf Ts) underflows to 0 for lpf = 1e6 1/s: the filtered error is the error itself."""
    params = exact(variant=0, Gamma=1e4)
    plain, _, _ = drive(recorded, params)
    fast, _, _ = drive(recorded, params, L1Options(lpf=1e6))
    slow, _, _ = drive(recorded, params, L1Options(lpf=20.0))
    assert np.array_equal(fast, plain)
    assert np.max(np.abs(slow - plain)) > 1e-3


def test_sub_sampling_with_frozen_estimates_leaves_variant0s_u(recorded):
    """Variant 0's u does not depend on the predictor: with Gamma = 0 (eta and Omega_hat fixed) and u
    held, n_sub Euler steps of Ts/n_sub add up to the one step of Ts, while s_hat changes."""
    params = exact(variant=0, Gamma=0.0, Omega_0=0.5, theta_0=0.1)
    u1, s1, c1 = drive(recorded, params)
    u10, s10, c10 = drive(recorded, params, L1Options(n_sub=10))
    assert np.ptp(u1) > 0.1                          # u settles at eta/Omega_hat = 0.2 V
    assert np.allclose(u10, u1, rtol=0.0, atol=1e-12)
    assert np.max(np.abs(s10 - s1)) > 1e-6
    assert (c1.n_laws, c10.n_laws) == (N_SAMPLES, 10 * N_SAMPLES)


@pytest.mark.parametrize("projection", ["smooth", "smooth-norm"])
def test_projection_in_the_interior_is_the_gradient_law(recorded, projection):
    """Far from the bounds (h < 0) the projection operator passes the gradient through: the law is the
    clamped one up to rounding, and nothing counts as projected."""
    params = exact(variant=3, Gamma=10.0, Omega_0=5.0, Omega_min=0.01, Omega_max=20.0)
    u, _, clamp = drive(recorded, params)
    up, _, proj = drive(recorded, params, L1Options(projection=projection, eps=0.1))
    assert np.allclose(up, u, rtol=0.0, atol=1e-10)
    assert clamp.proj_active == proj.proj_active == 0
    assert proj.n_laws == N_SAMPLES


def test_projection_acts_on_the_bounds(recorded):
    """Omega_hat starts on its lower bound (the default Omega_0 = Omega_min): clamped there, the
    operator acts there too, and the two laws differ."""
    params = exact(variant=3, Gamma=1e5)
    u, _, clamp = drive(recorded, params)
    up, _, proj = drive(recorded, params, L1Options(projection="smooth"))
    assert clamp.proj_active > 0 and proj.proj_active > 0
    assert not np.array_equal(u, up)
    assert params.Omega_min <= proj.Omega_hat <= params.Omega_max


def test_projection_operator_formulas():
    # interval [0, 2], eps 0.5: h = (1.5 z^2 - 1)/0.5, z = x - 1; boundary layer 1/sqrt(1.5) < |z| <= 1
    assert proj_scalar(1.2, 3.0, 0.0, 2.0, 0.5) == 3.0                     # inside: h < 0
    x = 1.0 + 0.9                                                          # z = 0.9, h = 0.43
    h = (1.5 * 0.9 ** 2 - 1.0) / 0.5
    assert proj_scalar(x, 3.0, 0.0, 2.0, 0.5) == pytest.approx(3.0 * (1.0 - h), rel=1e-12)
    assert proj_scalar(x, -3.0, 0.0, 2.0, 0.5) == -3.0                     # pointing inwards: free
    assert proj_scalar(2.0, 3.0, 0.0, 2.0, 0.5) == pytest.approx(0.0, abs=1e-12)   # on the bound: h = 1
    # the ball of radius 2: on its surface (h = 1) the outward part of y is removed
    theta = np.array([2.0, 0.0, 0.0])
    y = np.array([1.0, 1.0, -0.5])
    assert np.allclose(proj_ball(theta, y, 2.0, 0.1), [0.0, 1.0, -0.5], atol=1e-12)
    assert np.array_equal(proj_ball(theta, -y, 2.0, 0.1), -y)              # inwards: free
    inner = np.array([0.5, 0.5, 0.0])
    assert np.array_equal(proj_ball(inner, y, 2.0, 0.1), y)
    assert math.isclose(float(theta @ proj_ball(theta, y, 2.0, 0.1)), 0.0, abs_tol=1e-12)


@pytest.mark.parametrize("variant,options,names", [
    (4, {"projection": "smooth"}, "projection"),
    (5, {"n_sub": 4, "lpf": 10.0}, "lpf, n_sub"),
    (0, {"pc": False}, "pc"),
    (1, {"filter2": False}, "filter2"),
    (2, {"beta": False}, "beta"),
    (3, {"normalise": False, "leakfree": False}, "normalise, leakfree"),
])
def test_an_option_the_variant_does_not_use_is_refused(variant, options, names):
    with pytest.raises(ValueError, match=f"variant {variant} does not use the option\\(s\\) {names}$"):
        L1FuzzyController(exact(variant=variant), L1Options(**options))


@pytest.mark.parametrize("options,message", [
    ({"projection": "box"}, "unknown projection 'box'"),
    ({"eps": 0.0}, "need eps > 0"),
    ({"lpf": -1.0}, "lpf >= 0"),
    ({"n_sub": 0}, "n_sub must be an integer >= 1"),
    ({"n_sub": 2.0}, "n_sub must be an integer >= 1"),
])
def test_bad_options_are_refused(options, message):
    with pytest.raises(ValueError, match=message):
        L1Options(**options)


@pytest.mark.slow       # over a second: an end-to-end run
def test_variant5_switches(recorded):
    """Variant 5's parts: with Omega_rate = 0 Omega_hat stays at Omega_n, so K = K_pc either way and
    the normalisation changes nothing; the other switches change u; beta off leaves beta as a diagnostic."""
    frozen = exact(variant=5, Omega_rate=0.0)
    base, _, _ = drive(recorded, frozen)
    same, _, _ = drive(recorded, frozen, L1Options(normalise=False))
    assert np.array_equal(base, same)
    full, _, ref = drive(recorded, exact(variant=5))
    for opts in ({"normalise": False}, {"pc": False}, {"leakfree": False}, {"beta": False}):
        u, _, c = drive(recorded, exact(variant=5), L1Options(**opts))
        assert np.max(np.abs(u - full)) > 1e-4, opts
    assert c.beta == ref.beta != 0.0 and c.a_used != ref.a_used
