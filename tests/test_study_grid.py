"""The tracking study's runs (l1_pneumatic_cosim.study.runs: the master's runs plus the yardstick and the
force sub-steps) and its Gamma x K grid (l1_pneumatic_cosim.study.grid), against the sweep machinery."""
from __future__ import annotations

import csv
from dataclasses import replace

import numpy as np
import pytest

from l1_pneumatic_cosim import cli
from l1_pneumatic_cosim.loop import Scenario
from l1_pneumatic_cosim.study.grid import best_gamma, grid_specs
from l1_pneumatic_cosim.study.runs import StudySpec, run_specs, simulate

pytestmark = pytest.mark.slow


def test_simulate_l1_variant_and_yardstick(fmu_dir):
    base = StudySpec(scenario=Scenario(stop=1.0, window=(0.5, 1.0)), fmu_dir=str(fmu_dir))
    v0 = simulate(base.with_params(variant=0, Gamma=1e4))
    v3 = simulate(base.with_params(variant=3, Gamma=1e3))
    spi = simulate(replace(base, controller="spi", params=(("K", 30.0),)))
    assert v0["mean_abs_e"] != v3["mean_abs_e"]              # the parameter reaches the FMU
    assert all(np.isfinite(m["mean_abs_e"]) for m in (v0, v3, spi))
    with pytest.raises(ValueError, match="no variable"):
        simulate(base.with_params(nonsense=1.0))


#: the bench's sensors (docs/model.md section 1.6), set by hand
BENCH_SENSORS = {"y_resolution": 1e-6, "p_noise_std": 200.0}


@pytest.mark.parametrize("controller,sensing,mode,sensors", [
    ("pid", "exact", 0, {}), ("l1-v5", "exact", 0, {}), ("pid", "bench", 1, BENCH_SENSORS)])
def test_the_studys_own_loop_runs_the_scenarios_sensing(fmu_dir, plant_fmu, controller, sensing, mode, sensors):
    """A run on the study's own loop (f_substeps > 1) takes the scenario's sensing as the master
    does: the controller's `sensing` from it, not from the FMU's default (bench for both
    controllers), and the plant's sensors with it. It is the loop with those set by hand, and
    not the one with the other mode."""
    from l1_pneumatic_cosim.loop import controller_spec
    from l1_pneumatic_cosim.study.loops import run_loop
    scenario = Scenario(stop=0.6, window=(0.3, 0.6), sensing=sensing)
    spec = StudySpec(scenario=scenario, controller=controller, fmu_dir=str(fmu_dir), f_substeps=10)
    got = simulate(spec, record=True)["signals"]
    cspec = controller_spec(controller)
    ctrl_fmu = fmu_dir / f"{cspec.model}.fmu"
    by_hand = {m: run_loop(scenario, plant_fmu, sensors, controller_fmu=ctrl_fmu, f_substeps=10,
                           controller_params={**cspec.parameters, "sensing": m}) for m in (0, 1)}
    assert np.array_equal(got["u"], by_hand[mode]["u"]) and not np.array_equal(got["u"], by_hand[1 - mode]["u"])
    if sensors:
        assert not np.array_equal(got["u"], run_loop(scenario, plant_fmu, controller_fmu=ctrl_fmu, f_substeps=10,
                                                     controller_params={**cspec.parameters, "sensing": 1})["u"])


def test_grid_on_two_workers_matches_serial(fmu_dir):
    specs = grid_specs(1, gammas=(1e3,), ks=(20.0,), fmu_dir=fmu_dir)
    specs = [replace(s, scenario=replace(s.scenario, stop=0.5, window=(0.2, 0.5))) for s in specs]
    assert len(specs) == 4 and all(dict(s.params)["K_pc"] == 20.0 for s in specs)
    parallel = run_specs(specs, workers=2)
    serial = run_specs(specs, workers=1)
    assert [r["mean_abs_e"] for r in parallel] == [r["mean_abs_e"] for r in serial]


def test_best_gamma_prefers_smooth_runs():
    def row(g, w, e, du):
        return {"variant": 0, "K": 65.0, "Gamma": g, "w_over_pi": w, "F_amp": 200.0, "finite": True,
                "mean_abs_e": e, "du_rms": du}
    rows = [row(1e3, 0.2, 1e-3, 0.01), row(1e3, 0.4, 2e-3, 0.01),
            row(1e4, 0.2, 1e-4, 1.0), row(1e4, 0.4, 1e-4, 1.0),      # smaller error but chattering
            row(1e5, 0.2, 2e-3, 0.01), row(1e5, 0.4, 2e-3, 0.01)]
    assert best_gamma(rows, 0, 65.0) == (1e3, True)
    assert best_gamma([r for r in rows if r["du_rms"] > 0.5], 0, 65.0) == (1e4, False)


def test_grid_cli_writes_csv_and_plots(fmu_dir, tmp_path, capsys):
    out = tmp_path / "sw"
    assert cli.main(["study", "--grid-only", "--grid-dir", str(out), "--variants", "3", "--gammas", "1e3", "--ks", "30",
                     "--fmu-dir", str(fmu_dir), "--no-build", "--no-progress"]) == 0
    with open(out / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 12 + 4                       # PID, PI, fast-adaptation limit + the grid
    # the grid studies the exact-state laws: variant N as the l1-v5 preset with the exact-state gains
    assert {r["controller"] for r in rows} == {"pid", "pi", "spi", "l1-v5"}
    assert (out / "sweep_variant3.png").stat().st_size > 10_000
    assert "best Gamma" in capsys.readouterr().out
