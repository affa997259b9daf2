"""l1_pneumatic_cosim.study.loops: the one closed loop of the tracking study beside the master (FMU or Python
controller, f_substeps, measurement noise), against l1_pneumatic_cosim.master and against itself."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from l1_pneumatic_cosim.controller import L1FuzzyController, L1Params, SPIController
from l1_pneumatic_cosim.study import remedies as study_remedies
from l1_pneumatic_cosim.loop import Scenario, run_closed_loop
from l1_pneumatic_cosim.loop.closed_loop import parameters_by_role, sensing_parameters
from l1_pneumatic_cosim.loop.controllers import EXACT_FMU_PARAMETERS, EXACT_REFERENCE
from l1_pneumatic_cosim.loop.metrics import loop_metrics
from l1_pneumatic_cosim.study.loops import MeasurementNoise, SPILoop, StepLoop, run_loop, simulate_special

pytestmark = pytest.mark.slow

#: (the master's result column, run_loop's): run_loop's y is the true position (the master's
#: y_true; its y is the measured one, which differs on bench sensing)
SIGNALS = (("time", "t"), ("y_ref", "y_ref"), ("y_true", "y"), ("u", "u"), ("F_ext", "F_ext"), ("p_P", "p_P"),
           ("p_N", "p_N"))


def _same(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("controller,scenario", [
    ("l1", Scenario(stop=1.0, window=(0.5, 1.0))),                        # the default, on bench sensing
    ("l1-v5", Scenario(stop=1.0, window=(0.5, 1.0), sensing="exact")),    # the former exact-state default
    ("pid", Scenario(trajectory="0.4pi", perturbation=False, stop=0.6, window=(0.3, 0.6), sensing="exact")),
])
def test_fmu_controller_equals_the_master(plant_fmu, fmu_dir, controller, scenario):
    """No options: the loop is docs/model.md section 4's protocol, as l1_pneumatic_cosim.master runs it, with
    the sensing's parameters (the plant's sensors, the controller's mode; a bench-sensing
    controller ignores the v and a run_loop gives it, which the master leaves unconnected)."""
    from l1_pneumatic_cosim.loop import controller_spec
    spec = controller_spec(controller)
    ctrl_fmu = fmu_dir / f"{spec.model}.fmu"
    ref = run_closed_loop(controller, scenario, fmu_paths={"PneumaticActuator": plant_fmu, spec.model: ctrl_fmu})
    sensing = parameters_by_role(sensing_parameters(scenario.sensing))
    plant_params = sensing["plant"]
    ctrl_params = {**sensing["controller"], **spec.parameters}
    assert bool(plant_params) == (scenario.sensing == "bench")
    got = run_loop(scenario, plant_fmu, plant_params, controller_fmu=ctrl_fmu, controller_params=ctrl_params)
    for master_name, name in SIGNALS:
        assert _same(ref.data[master_name], got[name]), name
    assert np.ptp(got["u"]) > 0.1
    assert loop_metrics(got, scenario.metric_window()) == {**ref.metrics, "finite": True}
    # the defaults of the options are no options
    again = run_loop(scenario, plant_fmu, plant_params, controller_fmu=ctrl_fmu, controller_params=ctrl_params,
                     f_substeps=1, noise=MeasurementNoise(seed=5))
    assert all(_same(got[n], again[n]) for _, n in SIGNALS)


@pytest.mark.parametrize("params", [study_remedies.STUDIED, {"variant": 5}], ids=["variant3-remedies", "variant5"])
def test_reference_at_default_options_equals_the_l1_fmu(plant_fmu, l1_fmu, params):
    """The Python path: controller.L1FuzzyController with default options in the loop is the L1 FMU,
    bit for bit, on exact-state inputs with the exact-state gains (EXACT_FMU_PARAMETERS, as the
    study runs them): at variant 3 (the check row of the report's remedies section, which studies
    variant 3 at its Gamma 100) and at variant 5 (the reference column of variant 5's ablation)."""
    scenario = Scenario(stop=1.5, window=(0.5, 1.5), sensing="exact")
    fmu = run_loop(scenario, plant_fmu, controller_fmu=l1_fmu, controller_params={**EXACT_FMU_PARAMETERS, **params})
    ref = L1FuzzyController(L1Params(**{**EXACT_REFERENCE, **params}))
    py = run_loop(scenario, plant_fmu, controller=StepLoop(ref))
    for _, name in SIGNALS:
        assert _same(fmu[name], py[name]), name
    assert np.ptp(py["u"]) > 0.1


def test_remedy_specs_run_the_reference_as_the_fmu(plant_fmu, l1_fmu, fmu_dir):
    """study_remedies (LoopSpec -> metrics) with the reference and with the FMU agree, with noise on v
    and a too; the reference counts its law evaluations (one per sample at n_sub 1)."""
    scenario = Scenario(stop=1.5, window=(0.5, 1.5), sensing="exact")
    fmu = run_loop(scenario, plant_fmu, controller_fmu=l1_fmu,
                   controller_params={**EXACT_FMU_PARAMETERS, **study_remedies.STUDIED})
    base = study_remedies.LoopSpec(stop=1.5, window=(0.5, 1.5), fmu_dir=str(fmu_dir))
    for spec in (base, replace(base, noise_v=1e-4, noise_a=1e-2, seed=7)):
        p = study_remedies.simulate_loop(spec)
        f = study_remedies.simulate_loop(replace(spec, ctrl="fmu"))
        assert {k: p[k] for k in f} == f
        assert 0.0 < p["proj_active"] < 1.0           # Omega_hat starts on its lower bound
    assert study_remedies.simulate_loop(base)["mean_abs_e"] == loop_metrics(fmu, scenario.metric_window())["mean_abs_e"]


def test_noise_is_seeded_and_reaches_the_controller_only(plant_fmu, l1_fmu):
    # an exact-state controller (variant 5, the exact-state gains): the noise on v and a reaches it
    scenario = Scenario(stop=0.5, window=(0.2, 0.5), sensing="exact")
    exact = {**EXACT_FMU_PARAMETERS, "variant": 5}
    clean = run_loop(scenario, plant_fmu, controller_fmu=l1_fmu, controller_params=exact)
    noise = MeasurementNoise(y=1e-5, v=1e-4, a=1e-2, seed=3)
    a = run_loop(scenario, plant_fmu, controller_fmu=l1_fmu, controller_params=exact, noise=noise)
    b = run_loop(scenario, plant_fmu, controller_fmu=l1_fmu, controller_params=exact, noise=noise)
    assert all(_same(a[n], b[n]) for _, n in SIGNALS)
    assert not _same(a["u"], clean["u"])
    v_only = run_loop(scenario, plant_fmu, controller_fmu=l1_fmu, controller_params=exact,
                      noise=MeasurementNoise(v=1e-4, seed=3))
    assert not _same(v_only["u"], clean["u"])
    assert _same(a["y_ref"], clean["y_ref"])                   # the error is on the true position
    draws = noise.draws(4)
    rng = np.random.default_rng(3)
    want = [sd * rng.standard_normal(4) for sd in (1e-5, 1e-4, 1e-2)]
    assert all(_same(draws[k], w) for k, w in zip("yva", want))
    assert list(MeasurementNoise(v=1.0, seed=3).draws(4)) == ["v"]
    assert _same(MeasurementNoise(v=1.0, seed=3).draws(4)["v"], np.random.default_rng(3).standard_normal(4))


def test_spi_adapter_and_force_substeps(plant_fmu, l1_fmu):
    scenario = Scenario(stop=0.5, window=(0.2, 0.5))
    sig = simulate_special(scenario, plant_fmu, {}, spi_params={"K": 20.0})
    direct = run_loop(scenario, plant_fmu, controller=SPILoop(SPIController(K=20.0)))
    assert all(_same(sig[n], direct[n]) for _, n in SIGNALS)
    assert sig["u"][0] == 0.0 and np.ptp(sig["u"]) > 0.1
    held = run_loop(scenario, plant_fmu, controller_fmu=l1_fmu)
    fine = run_loop(scenario, plant_fmu, controller_fmu=l1_fmu, f_substeps=10)
    assert _same(held["F_ext"], fine["F_ext"]) and not _same(held["y"], fine["y"])   # the force inside the step
    assert loop_metrics(fine, (0.2, 0.5))["finite"]
    with pytest.raises(ValueError, match="exactly one"):
        run_loop(scenario, plant_fmu)


def test_run_loops_on_the_pool_equals_in_process(fmu_dir):
    specs = [study_remedies.LoopSpec(stop=0.3, window=(0.1, 0.3), fmu_dir=str(fmu_dir), tag="a"),
             study_remedies.LoopSpec(ctrl="fmu", params=(("variant", 2),), noise_v=1e-4, seed=7, stop=0.3,
                                     window=(0.1, 0.3), fmu_dir=str(fmu_dir), tag="b"),
             study_remedies.LoopSpec(base=0, params=(("Gamma", 1e4),), opts=(("projection", "smooth"),),
                                     stop=0.3, window=(0.1, 0.3), fmu_dir=str(fmu_dir), tag="c")]
    pool, serial = study_remedies.run_loops(specs, workers=2), study_remedies.run_loops(specs, workers=1)
    assert pool == serial and [r["tag"] for r in pool] == ["a", "b", "c"]
    assert all(r["finite"] and "error" not in r for r in pool)
