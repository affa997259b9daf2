"""cosim.sweep: one closed-loop run, the grid on the process pool, the Gamma choice, the CLI."""
from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from cosim import cli
from cosim.sweep import RunSpec, best_gamma, grid_specs, run_grid, simulate


def test_simulate_metrics_follow_model_md(fmu_dir):
    spec = RunSpec(controller="pid", stop=1.0, window=(0.5, 1.0), fmu_dir=str(fmu_dir))
    m = simulate(spec, record=True)
    sig = m["signals"]
    assert len(sig["t"]) == 1001
    sel = (sig["t"] >= 0.5 - 1e-9) & (sig["t"] <= 1.0 + 1e-9)
    assert sel.sum() == 501                                  # inclusive window
    e = sig["e"][sel]
    assert m["mean_abs_e"] == pytest.approx(np.mean(np.abs(e)))
    assert m["std_e"] == pytest.approx(np.std(e))
    assert m["du_rms"] == pytest.approx(np.sqrt(np.mean(np.diff(sig["u"][sel]) ** 2)))
    assert sig["F_ext"][100] == pytest.approx(200.0 * math.tanh(5.0 * math.sin(2 * math.pi * 0.15 * 0.1)))


def test_simulate_l1_variant_and_yardstick(fmu_dir):
    base = RunSpec(stop=1.0, window=(0.5, 1.0), fmu_dir=str(fmu_dir))
    v0 = simulate(base.with_params(variant=0, Gamma=1e4))
    v3 = simulate(base.with_params(variant=3, Gamma=1e3))
    spi = simulate(RunSpec(controller="spi", stop=1.0, window=(0.5, 1.0), fmu_dir=str(fmu_dir),
                           params=(("K", 30.0),)))
    assert v0["mean_abs_e"] != v3["mean_abs_e"]              # the parameter reaches the FMU
    assert all(np.isfinite(m["mean_abs_e"]) for m in (v0, v3, spi))
    with pytest.raises(ValueError, match="no variable"):
        simulate(base.with_params(nonsense=1.0))


def test_grid_on_two_workers_matches_serial(fmu_dir):
    specs = grid_specs(1, gammas=(1e3,), ks=(20.0,), fmu_dir=fmu_dir)
    specs = [RunSpec(**{**s.__dict__, "stop": 0.5, "window": (0.2, 0.5)}) for s in specs]
    assert len(specs) == 4 and all(dict(s.params)["K_pc"] == 20.0 for s in specs)
    parallel = run_grid(specs, workers=2)
    serial = run_grid(specs, workers=1)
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


def test_sweep_cli_writes_csv_and_plots(fmu_dir, tmp_path, capsys):
    out = tmp_path / "sw"
    assert cli.main(["sweep", "--variants", "3", "--gammas", "1e3", "--ks", "30", "--fmu-dir", str(fmu_dir),
                     "--out", str(out)]) == 0
    with open(out / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 12 + 4                       # PID, PI, fast-adaptation limit + the grid
    assert {r["controller"] for r in rows} == {"pid", "pi", "spi", "l1"}
    assert (out / "sweep_variant3.png").stat().st_size > 10_000
    assert "best Gamma" in capsys.readouterr().out
