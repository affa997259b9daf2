"""The master with the other interfaces of the FMUs: the FMI 3.0 co-simulation pair (fmpy's
FMU3Slave, the C kernel's fmi3 calls) and the plant as Model Exchange, integrated by the master
between communication points (Dormand-Prince 5(4) in C, cosim/master/kernel/me_step.c).

The Model Exchange plant has no bench sensors (a quantised or noisy output is no function of its
state: it refuses y_resolution and p_noise_std), so its loops run in exact sensing, the L1 one with
the former default, variant 5 on its exact-state gains (l1-v5)."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from l1_pneumatic_cosim.cli import main
from l1_pneumatic_cosim.loop import CONTROLLERS, Scenario, closed_loop

HELD = Scenario(stop=2.0, input_derivatives=False)     # FMI 3.0 co-simulation has no input derivatives
EXACT = Scenario(sensing="exact")                       # the Model Exchange plant has no bench sensors


def _pair(fmu_dir, key, version):
    folder = fmu_dir if version == 2 else fmu_dir / "fmi3"
    spec = CONTROLLERS[key]
    return spec, folder / "PneumaticActuator.fmu", folder / f"{spec.model}.fmu"


@pytest.mark.parametrize("key", ["l1", "pid"])
@pytest.mark.parametrize("kernel", ["python", "c"])
def test_fmi3_pair_equals_the_fmi2_pair_bit_for_bit(fmu_dir, key, kernel):
    spec, plant2, ctrl2 = _pair(fmu_dir, key, 2)
    _, plant3, ctrl3 = _pair(fmu_dir, key, 3)
    ref = closed_loop(spec, HELD, plant2, ctrl2).run()
    sim = closed_loop(spec, HELD, plant3, ctrl3)
    sim.kernel = kernel
    got = sim.run()
    assert sim.info.kernel == kernel
    assert got.dtype == ref.dtype and got.tobytes() == ref.tobytes()


def test_fmi3_parameter_change_during_a_run(fmu_dir):
    spec, plant2, ctrl2 = _pair(fmu_dir, "pid", 2)
    _, plant3, ctrl3 = _pair(fmu_dir, "pid", 3)
    sc = replace(HELD, events=((1.0, "plant.M", 34.0),))
    assert closed_loop(spec, sc, plant3, ctrl3).run().tobytes() == closed_loop(spec, sc, plant2, ctrl2).run().tobytes()


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("derivatives", [False, True])
def test_model_exchange_plant_follows_the_co_simulation_plant(fmu_dir, version, derivatives):
    """The ME plant under the master's integrator (rtol 1e-10) against the CS plant with its own
    Dormand-Prince (rel_tol 1e-8), in the L1 loop: within 1e-6 m (measured: about 4e-8 m over 3 s)."""
    spec, plant, ctrl = _pair(fmu_dir, "l1-v5", version)
    cs_plant = fmu_dir / "PneumaticActuator.fmu"     # the FMI 2.0 CS plant passes input derivatives
    sc = replace(EXACT, stop=3.0, input_derivatives=derivatives)
    cs = closed_loop(spec, sc, cs_plant, ctrl).run()
    me = closed_loop(spec, sc, plant, ctrl, plant_me_tolerance=1e-10).run()
    assert np.max(np.abs(me["plant.y"] - cs["plant.y"])) < 1e-6
    assert np.max(np.abs(me["controller.u"] - cs["controller.u"])) < 1e-3


def test_model_exchange_parameter_change_and_kernels_agree(fmu_dir):
    spec, plant, ctrl = _pair(fmu_dir, "pid", 2)
    sc = replace(EXACT, stop=2.0, events=((1.0, "plant.M", 34.0),))
    cs = closed_loop(spec, sc, plant, ctrl).run()
    runs = []
    for kernel in ("python", "c"):
        sim = closed_loop(spec, sc, plant, ctrl, plant_me_tolerance=1e-10)
        sim.kernel = kernel
        runs.append(sim.run())
    assert runs[0].tobytes() == runs[1].tobytes()
    assert np.max(np.abs(runs[0]["plant.y"] - cs["plant.y"])) < 1e-6


@pytest.mark.slow       # over a second: an end-to-end run
def test_cli_interfaces(fmu_dir, tmp_path, capsys):
    assert main(["run", "--fmi", "3", "--stop", "0.2", "--fmu-dir", str(fmu_dir), "--no-build",
                 "--out", str(tmp_path / "a")]) == 0
    assert "FMI 3.0 co-simulation has no input derivatives" in capsys.readouterr().err
    exact = ["--sensing", "exact", "--controller", "l1-v5"]      # the ME plant has no bench sensors
    assert main(["run", "--plant-interface", "me", "--me-tolerance", "1e-9", "--stop", "0.2", *exact,
                 "--fmu-dir", str(fmu_dir), "--no-build", "--out", str(tmp_path / "b")]) == 0
    assert main(["run", "--plant-interface", "me", "--me-tolerance", "2", "--stop", "0.2", *exact,
                 "--fmu-dir", str(fmu_dir), "--no-build", "--out", str(tmp_path / "c")]) == 1
    assert "tolerance must be in (0, 1)" in capsys.readouterr().err


def test_the_help_names_the_model_exchange_integrator_that_runs(fmu_dir):
    """--plant-interface me runs the C Dormand-Prince stepper where the kernel builds; the help
    texts say so (they said CVode, the fallback)."""
    from l1_pneumatic_cosim.argtypes import interface_options
    spec, plant, ctrl = _pair(fmu_dir, "pid", 2)
    sim = closed_loop(spec, replace(EXACT, stop=0.05), plant, ctrl, plant_me_tolerance=1e-10)
    sim.open()
    try:
        assert sim._inst["plant"].integrator == "dopri5"
    finally:
        sim.close()
    helps = {a.dest: a.help for a in interface_options()._actions}
    assert "Dormand-Prince 5(4) in C" in helps["plant_interface"] and "with CVode" not in helps["plant_interface"]
    assert "CVode" not in helps["me_tolerance"]
