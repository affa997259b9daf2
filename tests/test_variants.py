"""The variants of the L1 fuzzy controller FMU (Integer parameter `variant`, docs/tracking-study.md)
against the Python reference controller/l1_fuzzy.py, plus one short closed-loop property each.
Variants 0-5 are laws of the exact v and a: every run here is on exact sensing with the exact-state
gains (fmu_util.EXACT_L1; in the loop the preset l1-v5's gains on Scenario(sensing="exact"))."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from l1_pneumatic_cosim.controller import L1FuzzyController, L1Params
from l1_pneumatic_cosim.controller.l1_fuzzy import L1_INPUTS
from l1_pneumatic_cosim.loop import Scenario
from l1_pneumatic_cosim.study.runs import StudySpec, simulate
from fmu_util import EXACT_L1, EXACT_L1_PARAMS, EXACT_V5, Instance, call_status
from recordings import paper_force, record_closed_loop
from recordings import replay as replay_inputs

H = 1e-3
N_SAMPLES = 1500
DIAGNOSTICS = ("s", "s_hat", "s_tilde", "d", "eta", "Omega_hat", "theta_norm", "sigma_hat", "a_used", "beta")


@pytest.fixture(scope="module")
def recorded(plant_fmu, l1_fmu):
    """Controller inputs from a plant + L1 (variant 5 on exact sensing, the former default) closed
    loop, perturbation on, with a force step at 0.8 s."""
    return record_closed_loop(plant_fmu, l1_fmu, N_SAMPLES, EXACT_V5,
                              force=lambda t: paper_force(t) + 150.0 * (t > 0.8))


def replay(path, inputs, parameters):
    """The FMU on exact sensing with the exact-state gains (EXACT_L1), then `parameters`."""
    return replay_inputs(path, inputs, {**EXACT_L1, **parameters}, DIAGNOSTICS)


def exact(**parameters) -> L1Params:
    """The reference likewise: EXACT_L1_PARAMS, then `parameters`."""
    return L1Params(**{**EXACT_L1_PARAMS, **parameters})


@pytest.mark.parametrize("variant,gamma", [(0, 1e3), (0, 1e5), (1, 1e2), (1, 1e4), (2, 1e3), (3, 1e2), (3, 1e5), (4, 1e2)])
def test_variant_matches_reference(l1_fmu, recorded, variant, gamma):
    u_fmu, diag = replay(l1_fmu, recorded, {"variant": variant, "Gamma": gamma})
    ref = L1FuzzyController(exact(variant=variant, Gamma=gamma)).run(recorded)
    assert np.ptp(ref["u"]) > 0.5
    assert np.max(np.abs(u_fmu - ref["u"])) <= 1e-9
    for i, name in enumerate(DIAGNOSTICS):
        assert np.allclose(diag[:, i], ref[name], rtol=1e-9, atol=1e-9), name


def test_variant_parameters_are_wired(l1_fmu, recorded):
    fmu = {"variant": 2, "Gamma": 3e3, "K_pc": 12.0, "z_D": 7.0, "alpha": 8.0, "lambda": 3.0, "u_max": 2.0}
    params = exact(variant=2, Gamma=3e3, K_pc=12.0, z_D=7.0, alpha=8.0, lam=3.0, u_max=2.0)
    u_fmu, _ = replay(l1_fmu, recorded, fmu)
    ref = L1FuzzyController(params).run(recorded)
    assert np.any(np.abs(ref["u"]) == 2.0)          # the anti-windup path is exercised
    assert np.max(np.abs(u_fmu - ref["u"])) <= 1e-9


def test_variant4_parameters_are_wired(l1_fmu, recorded):
    """Variant 4 uses lambda, alpha, K_pc, z_D, u_max, w_beta, Omega_0 and theta_0 (its frozen
    estimates); move them all at once, with a Gamma that variant 4 must ignore."""
    fmu = {"variant": 4, "Gamma": 1e5, "K_pc": 12.0, "z_D": 7.0, "alpha": 8.0, "lambda": 3.0, "u_max": 2.0,
           "w_beta": 5.0, "Omega_0": 0.5, "theta_0": 0.1}
    params = exact(variant=4, Gamma=0.0, K_pc=12.0, z_D=7.0, alpha=8.0, lam=3.0, u_max=2.0, w_beta=5.0,
                      Omega_0=0.5, theta_0=0.1)
    u_fmu, diag = replay(l1_fmu, recorded, fmu)
    ref = L1FuzzyController(params).run(recorded)
    assert np.any(np.abs(ref["u"]) == 2.0)
    assert np.max(np.abs(u_fmu - ref["u"])) <= 1e-9


def test_variant_zero_is_the_model_md_law(l1_fmu, recorded):
    """variant = 0 gives exactly the reference's paper-literal law."""
    u_fmu, _ = replay(l1_fmu, recorded, {"variant": 0, "Gamma": 1e4})
    ref = L1FuzzyController(exact(variant=0, Gamma=1e4)).run(recorded)
    assert np.max(np.abs(u_fmu - ref["u"])) <= 1e-9


def test_default_variant_and_documentation(l1_fmu):
    inst = Instance(l1_fmu)
    var = {v.name: v for v in inst.md.modelVariables}
    assert var["variant"].type == "Enumeration" and int(var["variant"].start) == 6    # bench_adaptive ...
    assert int(var["sensing"].start) == 1                                               # ... on bench sensing
    items = {int(i.value): i.name for i in var["variant"].declaredType.items}
    assert items == {0: "paper_literal", 1: "piecewise_constant", 2: "second_order_filter",
                     3: "sample_mean_acceleration", 4: "linear", 5: "gain_adaptive", 6: "bench_adaptive"}
    assert "L1Variant" in var["variant"].description
    assert float(var["K"].start) == 65.0           # variant 0 keeps the paper's K
    assert float(var["K_pc"].start) == 4.0 == L1Params().K_pc and float(var["z_D"].start) == 20.0
    assert float(var["w_beta"].start) == L1Params().w_beta == 30.0


def test_unknown_variant_is_an_error(l1_fmu):
    inst = Instance(l1_fmu)
    inst.slave.setupExperiment(startTime=0.0)
    assert call_status(inst.slave.setInteger, [inst.vr["variant"]], [7]) == 3   # not an item
    assert "variant" in inst.errors()[-1]


BETA_STEPS = [  # (h, v, a) at consecutive communication points; the last two repeat v and a
    (1e-3, 0.001, 0.1), (2e-3, 0.0012, 0.3), (1e-3, 0.0015, 0.2), (1e-3, 0.0015, 0.2), (3e-3, 0.0015, 0.2)]


@pytest.mark.parametrize("w_beta", [0.0, 30.0])
def test_beta_is_defined_per_communication_step(l1_fmu, w_beta):
    """Variant 3: beta_raw_k = (v_k - v_k-1)/h_k-1 - (a_k-1 + a_k)/2 at every doStep (also when v and
    a repeat: then the mean acceleration over the step was 0), 0 at the first; low-pass filtered at
    w_beta (exact at h_k-1; 0 = raw); held over the h/Ts samples of a step. FMU and reference
    (do_step) agree with any step lengths."""
    fixed = {"y_ref": 0.01, "y_ref_d": 0.02, "y_ref_dd": 0.0, "y_ref_ddd": 0.0, "y": 0.0,
             "p_P": 5.3e5, "p_N": 5.2e5}
    inst = Instance(l1_fmu).initialize(**EXACT_L1, variant=3, w_beta=w_beta)
    ref = L1FuzzyController(exact(variant=3, w_beta=w_beta))
    t, prev, expected = 0.0, None, 0.0
    for h, v, acc in BETA_STEPS:
        inst.set(**fixed, v=v, a=acc)
        inst.slave.doStep(t, h)
        u_ref = ref.do_step(h, *(fixed[k] if k in fixed else {"v": v, "a": acc}[k] for k in L1_INPUTS))
        raw = 0.0 if prev is None else (v - prev[1]) / prev[0] - (prev[2] + acc) / 2.0
        if w_beta > 0.0 and prev is not None:
            eb = math.exp(-w_beta * prev[0])
            raw = eb * expected + (1.0 - eb) * raw
        expected = raw
        beta, a_used, u = inst.get("beta", "a_used", "u")
        assert beta == expected == ref.beta
        assert a_used == acc + expected
        assert abs(u - u_ref) <= 1e-9
        t, prev = t + h, (h, v, acc)
    if w_beta == 0.0:
        assert expected == -0.2                      # v repeated: beta = 0 - (a + a)/2


def test_noisy_measurements_match_reference(l1_fmu, recorded):
    """Variant 3 on the recorded inputs with white noise on v and a (beta differentiates v)."""
    rng = np.random.default_rng(1)
    noisy = dict(recorded)
    noisy["v"] = recorded["v"] + 1e-3 * rng.standard_normal(N_SAMPLES)
    noisy["a"] = recorded["a"] + 1e-1 * rng.standard_normal(N_SAMPLES)
    u_fmu, diag = replay(l1_fmu, noisy, {"variant": 3})
    ref = L1FuzzyController(exact(variant=3)).run(noisy)
    assert np.max(np.abs(u_fmu - ref["u"])) <= 1e-9
    assert np.allclose(diag[:, DIAGNOSTICS.index("beta")], ref["beta"], rtol=1e-9, atol=1e-9)


def test_gamma_zero_freezes_the_fuzzy_estimates(l1_fmu, recorded):
    """Gamma = 0 (allowed: min 0) keeps theta_hat and Omega_hat at their initial values (ablation)."""
    u_fmu, diag = replay(l1_fmu, recorded, {"variant": 3, "Gamma": 0.0})
    assert np.all(diag[:, DIAGNOSTICS.index("Omega_hat")] == 0.01)
    assert np.all(diag[:, DIAGNOSTICS.index("theta_norm")] == 0.0)
    ref = L1FuzzyController(exact(variant=3, Gamma=0.0)).run(recorded)
    assert np.max(np.abs(u_fmu - ref["u"])) <= 1e-9


# --- one short closed-loop property per kept variant ------------------------------------------------

#: the force held over each step, as the variants were designed for (beta corrects that hold)
SHORT = Scenario(trajectory="0.4pi", stop=7.0, window=(5.0, 7.0), input_derivatives=False, sensing="exact")


def short(fmu_dir, controller="l1-v5", scenario=SHORT, **params):
    """A short run; by default of the preset l1-v5 (the exact-state gains) with `params` (its variant)."""
    return simulate(StudySpec(controller, scenario, params=tuple(sorted(params.items())), fmu_dir=str(fmu_dir)))


@pytest.fixture(scope="module")
def short_runs(fmu_dir):
    return {v: short(fmu_dir, variant=v, Gamma=1e3) for v in (0, 1, 2, 3)} | {
        "pid": short(fmu_dir, "pid")}


def test_variant1_reaches_the_fast_adaptation_limit_smoothly(fmu_dir, short_runs):
    spi = short(fmu_dir, "spi", K=15.0)                     # the same gain as K_pc
    m = short_runs[1]
    assert m["du_rms"] < 0.05 and m["max_abs_u"] < 10.0
    assert m["mean_abs_e"] < 1.2 * spi["mean_abs_e"]
    assert m["mean_abs_e"] < 0.5 * short_runs[0]["mean_abs_e"]


def test_variant2_improves_on_variant1(short_runs):
    assert short_runs[2]["du_rms"] < 0.05
    assert short_runs[2]["mean_abs_e"] < short_runs[1]["mean_abs_e"]


def test_variant3_tracks_far_better_than_pid(short_runs):
    m = short_runs[3]
    assert m["du_rms"] < 0.05 and m["max_abs_u"] < 10.0
    assert m["mean_abs_e"] < 0.7 * short_runs[2]["mean_abs_e"]
    assert m["mean_abs_e"] < 0.1 * short_runs["pid"]["mean_abs_e"]


def test_beta_only_corrects_the_held_force(fmu_dir, short_runs):
    """With dF_ext/dt passed to the plant (the default), the force is no longer held and
    variant 2 (no beta) tracks as well as variant 3: beta corrected the hold, nothing else."""
    smooth = replace(SHORT, input_derivatives=True)
    v2, v3 = (short(fmu_dir, scenario=smooth, variant=v, Gamma=1e3) for v in (2, 3))
    assert abs(v2["mean_abs_e"] / v3["mean_abs_e"] - 1.0) < 0.05
    assert v2["mean_abs_e"] < 0.6 * short_runs[2]["mean_abs_e"]     # the hold was variant 2's error floor


def test_variant4_is_the_default_without_adaptation(fmu_dir):
    """In the loop, variant 4 is variant 3 with Gamma = 0 (to rounding), and within 1 % of the
    default's mean |e| (docs/model.md section 2.6)."""
    m4, m3 = short(fmu_dir, variant=4), short(fmu_dir, variant=3)
    assert m4["mean_abs_e"] == pytest.approx(short(fmu_dir, variant=3, Gamma=0.0)["mean_abs_e"], rel=1e-9)
    assert m4["du_rms"] < 0.05 and m4["max_abs_u"] < 10.0
    assert abs(m4["mean_abs_e"] / m3["mean_abs_e"] - 1.0) < 0.01
