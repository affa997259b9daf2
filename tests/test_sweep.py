"""l1_pneumatic_cosim.sweep: one closed-loop run, the grid on the process pool, the Gamma choice, the CLI."""
from __future__ import annotations

import math

import numpy as np
import pytest

from l1_pneumatic_cosim import cli
from l1_pneumatic_cosim.loop import Scenario
from l1_pneumatic_cosim.sweep import RunSpec, run_grid, simulate


def test_simulate_metrics_follow_the_model_doc(fmu_dir):
    spec = RunSpec("pid", Scenario(stop=1.0, window=(0.5, 1.0)), fmu_dir=str(fmu_dir))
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


# --- general sweeps: expansion, execution, reuse, Dask, tables, CLI ---------------------------------

from dataclasses import replace  # noqa: E402

from l1_pneumatic_cosim.sweep import parallel  # noqa: E402
from l1_pneumatic_cosim.master import CosimError  # noqa: E402
from l1_pneumatic_cosim.loop import CONTROLLERS, closed_loop, run_closed_loop  # noqa: E402
from l1_pneumatic_cosim.sweep.report import RUN_FIELDS  # noqa: E402
from l1_pneumatic_cosim.sweep import (RESULT_FIELDS, SweepError, expand, parse_grid, parse_random,  # noqa: E402
                         read_csv_table, sweep_specs, table_fields, write_table)


def _strip(rows):
    """Rows without the timing (the only field that differs between executions)."""
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def _same_rows(a, b):
    assert len(a) == len(b)
    for x, y in zip(_strip(a), _strip(b)):
        assert x.keys() == y.keys(), (x.get("error"), y.get("error"))     # a run that failed says why
        for k in x:
            if isinstance(x[k], float) and math.isnan(x[k]):
                assert isinstance(y[k], float) and math.isnan(y[k]), k
            else:
                assert x[k] == y[k], (k, x[k], y[k])


def test_grid_parsing():
    assert parse_grid("controller.Gamma=1e2:1e4:3:log").values == pytest.approx((1e2, 1e3, 1e4))
    assert parse_grid("controller.Gamma=1e2:1e4:3:log").log
    assert parse_grid("plant.M=10:20:3").values == (10.0, 15.0, 20.0)
    g = parse_grid(" controller.variant = 0,1,3")
    assert (g.name, g.values) == ("controller.variant", (0, 1, 3))
    assert parse_grid("plant.M=17").values == (17,)
    r = parse_random("plant.C_max=7e-9:1.3e-8")
    assert (r.name, r.lo, r.hi, r.log) == ("plant.C_max", 7e-9, 1.3e-8, False)
    assert parse_random("controller.Gamma=1e2:1e5:log").log
    for bad, msg in (("Gamma=1,2", "expected fmu.variable"), ("ctrl.Gamma=1,2", "unknown FMU 'ctrl'"),
                     ("plant.M=1:2", "LO:HI:N"), ("plant.M=1:2:0", "N = '0'"), ("plant.M=-1:2:3:log", "LO, HI > 0"),
                     ("plant.M=a:2:3", "not a number")):
        with pytest.raises(SweepError, match=msg):
            parse_grid(bad)
    for bad, msg in (("plant.M=2:1", "LO < HI"), ("plant.M=0:1:log", "LO > 0"), ("plant.M=1", "LO:HI")):
        with pytest.raises(SweepError, match=msg):
            parse_random(bad)


def test_grid_and_random_expansion():
    a, b = parse_grid("controller.Gamma=1e2,1e3"), parse_grid("plant.M=8.5,17,25.5")
    points = expand([a, b])
    assert len(points) == 6 and points[0] == {"controller.Gamma": 100, "plant.M": 8.5}
    assert points[1] == {"controller.Gamma": 100, "plant.M": 17}          # the last axis varies fastest
    assert points[3] == {"controller.Gamma": 1000, "plant.M": 8.5}
    r = [parse_random("plant.C_max=7e-9:1.3e-8"), parse_random("controller.Gamma=1e2:1e5:log"),
         parse_random("controller.variant=0:3")]
    a = parse_grid("plant.M=8.5,17")
    mc = expand([a], r, samples=50, seed=1, integer=["controller.variant"])
    assert len(mc) == 100 and [p["sample"] for p in mc[:3]] == [0, 1, 2]
    first, second = mc[:50], mc[50:]
    assert [p["plant.C_max"] for p in first] == [p["plant.C_max"] for p in second]  # same draws per grid point
    c = np.array([p["plant.C_max"] for p in first])
    g = np.array([p["controller.Gamma"] for p in first])
    assert c.min() >= 7e-9 and c.max() <= 1.3e-8 and len(set(c)) == 50
    assert g.min() >= 1e2 and g.max() <= 1e5 and np.median(np.log10(g)) == pytest.approx(3.5, abs=0.6)
    assert {p["controller.variant"] for p in first} <= {0, 1, 2, 3} and all(
        isinstance(p["controller.variant"], int) for p in first)
    assert expand([a], r, 50, seed=1, integer=["controller.variant"]) == mc            # reproducible
    assert expand([a], r, 50, seed=2, integer=["controller.variant"]) != mc
    with pytest.raises(SweepError, match="needs --samples"):
        expand([a], r)
    with pytest.raises(SweepError, match="swept twice"):
        expand([a], [parse_random("plant.M=1:2")], samples=2)
    specs, meta = sweep_specs("pid", expand([b]), perturbations=(True, False), fixed={"controller.Kd": 0.0})
    assert len(specs) == 3 * 2 * 2
    assert [(m["trajectory"], m["perturbation"]) for m in meta[:4]] == [
        ("0.2pi", True), ("0.2pi", False), ("0.4pi", True), ("0.4pi", False)]
    assert specs[1].scenario.force_amplitude == 0.0 and specs[2].scenario.trajectory == "0.4pi"
    assert specs[4].plant == (("M", 17),) and specs[4].params == (("Kd", 0.0),)
    assert meta[4] == {"run": 4, "trajectory": "0.2pi", "perturbation": True, "controller.Kd": 0.0, "plant.M": 17}
    with pytest.raises(SweepError, match="both --set and swept"):
        sweep_specs("pid", expand([b]), fixed={"plant.M": 1.0})


def _short_specs(fmu_dir, stop=0.6):
    # the default L1 (variant 6 on bench sensing: the plant's sensor noise in every run) with a
    # parameter of its own swept: the dither's amplitude, which acts from the first sample
    points = expand([parse_grid("controller.dither_A=0.02,0.1"), parse_grid("plant.M=8.5,25.5")])
    specs, _ = sweep_specs("l1", points, base=Scenario(stop=stop), fmu_dir=fmu_dir)
    pid, _ = sweep_specs("pid", expand([parse_grid("plant.C_max=7e-9,1.3e-8")]), base=Scenario(stop=stop),
                         fmu_dir=fmu_dir)
    return specs + pid


@pytest.mark.slow
def test_pool_and_serial_give_identical_rows(fmu_dir):
    specs = _short_specs(fmu_dir)
    serial = run_grid(specs, workers=1)
    pool = run_grid(specs, workers=2, chunksize=3)
    _same_rows(serial, pool)
    assert not any(r.get("error") for r in serial) and len({r["mean_abs_e"] for r in serial}) == len(specs)


def test_master_reset_rerun_is_bit_identical(plant_fmu, l1_fmu):
    def sim(overrides=None, sc=Scenario(stop=0.8)):
        return closed_loop(CONTROLLERS["l1"], sc, plant_fmu, l1_fmu, overrides)

    def full(overrides, sc=Scenario(stop=0.8)):
        """rerun's parameters are the run's complete set: the sensing's (the plant's bench sensors,
        the controller's mode) and the overrides, as closed_loop makes them"""
        return sim(overrides, sc).parameters

    # the default L1 on bench sensing: after fmi2Reset the plant's sensor noise restarts from its seed
    base, other = Scenario(stop=0.8), Scenario(trajectory="0.4pi", perturbation=False, stop=0.5)
    fresh_a = sim({"controller.dither_A": 0.1}).run()
    fresh_b = sim({"controller.variant": 0, "plant.M": 8.5}).run()
    fresh_c = sim({}, other).run()
    s = sim({"controller.dither_A": 0.1})
    with s:
        assert s.is_open
        runs = [s.run(), s.rerun(full({"controller.variant": 0, "plant.M": 8.5})),
                s.rerun(full({}, other), other.signals(), stop=other.stop,
                        input_derivatives=other.input_derivative_signals()),
                s.rerun(full({"controller.dither_A": 0.1}), base.signals(), stop=0.8,
                        input_derivatives=base.input_derivative_signals())]
        # an FMU error (the plant's integrator gives up) leaves the set usable after fmi2Reset
        with pytest.raises(CosimError, match="fmi2DoStep returned fmi2Error"):
            s.rerun(signals={"F_ext": lambda t: np.where(t >= 0.2, 1e300, 0.0)})
        runs.append(s.rerun(full({"controller.variant": 0, "plant.M": 8.5}), base.signals(),
                            input_derivatives=base.input_derivative_signals()))
    assert not s.is_open
    for got, want in zip(runs, [fresh_a, fresh_b, fresh_c, fresh_a, fresh_b]):
        assert got.dtype == want.dtype and got.tobytes() == want.tobytes()
    assert "plant.y_true" in fresh_a.dtype.names            # the bench's sensors were on (y quantised)
    with pytest.raises(CosimError, match="unknown FMU"):
        s.rerun({"ctrl.dither_A": 1.0})


def test_sweep_reuses_instances_and_matches_fresh_runs(fmu_dir, plant_fmu, l1_fmu):
    parallel.clear_cache()
    specs = [RunSpec(scenario=Scenario(stop=0.6), fmu_dir=str(fmu_dir), params=(("dither_A", g),), plant=(("M", m),))
             for g in (0.02, 0.1) for m in (8.5, 17.0)]
    bad = RunSpec(scenario=Scenario(stop=0.6), fmu_dir=str(fmu_dir), plant=(("b_crit", 2.0),))      # refused by the plant FMU
    rows = run_grid([specs[0], bad, *specs[1:]], workers=1)
    assert parallel.cached_sets() == 1                       # loaded once, reset between the runs
    assert "b_crit" in rows[1]["error"] and math.isnan(rows[1]["mean_abs_e"]) and not rows[1]["finite"]
    for spec, row in zip(specs, [rows[0], *rows[2:]]):
        fresh = run_closed_loop("l1", Scenario(stop=0.6), fmu_paths={"PneumaticActuator": plant_fmu,
                                                                      "L1FuzzyController": l1_fmu},
                                overrides={"controller.dither_A": dict(spec.params)["dither_A"],
                                           "plant.M": dict(spec.plant)["M"]})
        for k, v in fresh.metrics.items():
            assert row[k] == v, k                              # exactly, not approximately
    noisy = simulate(replace(specs[0], noise=1e-5, seed=3), record=True)
    assert noisy["mean_abs_e"] != rows[0]["mean_abs_e"]     # the plant's noise reaches the controller
    np.testing.assert_array_equal(noisy["signals"]["e"], noisy["signals"]["y_ref"] - noisy["signals"]["y"])
    parallel.clear_cache()
    assert parallel.cached_sets() == 0


@pytest.mark.slow       # over a second: an end-to-end run
def test_dask_local_cluster_equals_local_run(fmu_dir, plant_fmu, pid_fmu):
    distributed = pytest.importorskip("distributed")
    specs = _short_specs(fmu_dir, stop=0.4)
    local = run_grid(specs, workers=1)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster, distributed.Client(cluster) as client:
        remote = run_grid(specs, dask=cluster.scheduler_address)
        _same_rows(local, remote)
        # the FMU files travel with a worker plugin: a copy on every worker, not the client's file
        plugin = parallel.FMUUpload.from_files([plant_fmu, pid_fmu])
        client.register_plugin(plugin, name=plugin.name)
        copies = client.run(parallel.uploaded_fmus)
        assert len(copies) == 2
        for worker_copies in copies.values():
            assert set(worker_copies) == {str(plant_fmu.resolve()), str(pid_fmu.resolve())}
            for src, dst in worker_copies.items():
                assert dst != src and open(dst, "rb").read() == open(src, "rb").read()
        client.unregister_worker_plugin(plugin.name)
        assert all(not c for c in client.run(parallel.uploaded_fmus).values())
    # one worker with two threads: each thread keeps its own instance sets
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
        _same_rows(local, run_grid(specs, dask=cluster.scheduler_address, chunksize=1))


def test_table_round_trip(tmp_path):
    rows = [{"run": 0, "sample": 0, "controller": "l1", "trajectory": "0.2pi", "perturbation": True, "F_amp": 200.0,
             "controller.Gamma": 100.0, "controller.variant": 3, "mean_abs_e": 6.486e-05, "min_e": -1 / 3,
             "max_e": 2.5e-4, "std_e": 1e-4, "max_abs_u": 1.5, "du_rms": 0.0024, "p_min": 5e5, "p_max": 5.5e5,
             "finite": True, "wall_s": 0.011, "error": None},
            {"run": 1, "sample": 1, "controller": "l1", "trajectory": "0.4pi", "perturbation": False, "F_amp": 0.0,
             "controller.Gamma": 1e7, "controller.variant": 0, **{k: math.nan for k in RESULT_FIELDS[:8]},
             "finite": False, "wall_s": 0.0, "error": "CosimError: plant (PneumaticActuator): fmi2DoStep, x, y"}]
    fields = table_fields(rows, ["controller.Gamma", "controller.variant"])
    assert fields[:3] == ["run", "sample", "controller"]
    assert fields[-3 - len(RUN_FIELDS):] == ["finite", "wall_s", "error", *RUN_FIELDS]
    files = write_table(rows, fields, tmp_path)
    want = [{k: r.get(k) for k in fields} for r in rows]
    back = read_csv_table(tmp_path / "sweep.csv")
    want[0]["controller.variant"] = 3.0          # CSV numbers come back as float
    want[1]["controller.variant"] = 0.0
    _same_rows(want, back)
    pq = pytest.importorskip("pyarrow.parquet")
    assert tmp_path / "sweep.parquet" in files
    table = pq.read_table(tmp_path / "sweep.parquet")
    assert table.column_names == fields
    assert str(table.schema.field("run").type) == "int64" and str(table.schema.field("finite").type) == "bool"
    _same_rows(want, table.to_pylist())


@pytest.mark.slow       # a sweep through the CLI
def test_general_sweep_cli(fmu_dir, tmp_path, capsys):
    out = tmp_path / "g"
    assert cli.main(["sweep", "--controller", "l1", "--grid", "controller.dither_A=1e-2:1e-1:2:log",
                     "--random", "plant.C_max=7e-9:1.3e-8", "--samples", "2", "--seed", "1", "--trajectory", "0.4pi",
                     "--perturbation", "both", "--set", "plant.M=20", "--stop", "0.5", "--workers", "1",
                     "--no-progress", "--fmu-dir", str(fmu_dir), "--no-build", "--out", str(out)]) == 0
    rows = read_csv_table(out / "sweep.csv")
    assert len(rows) == 2 * 2 * 2
    assert list(rows[0])[:7] == ["run", "sample", "controller", "trajectory", "perturbation", "F_amp",
                                 "controller.dither_A"]
    assert {r["plant.M"] for r in rows} == {20.0} and {r["trajectory"] for r in rows} == {"0.4pi"}
    assert [r["perturbation"] for r in rows[:2]] == [True, False] and rows[1]["F_amp"] == 0.0
    assert rows[0]["plant.C_max"] == rows[4]["plant.C_max"] != rows[2]["plant.C_max"]
    assert all(r["finite"] for r in rows)
    assert (out / "summary.png").stat().st_size > 10_000
    if (out / "sweep.parquet").exists():
        import pyarrow.parquet as pq
        assert pq.read_table(out / "sweep.parquet").num_rows == 8
    assert "8 runs" in capsys.readouterr().out


@pytest.mark.parametrize("argv,msg", [
    (["--grid", "controller.Gama=1e2,1e3"], "controller has no parameter 'Gama'; valid: "),
    (["--controller", "pid", "--random", "plant.Mass=1:2", "--samples", "2"], "plant has no parameter 'Mass'"),
    (["--set", "controller.variant=1.5"], "controller.variant is Enumeration: cannot use 1.5"),
    # the FMU's declared range, before the first run (the FMU would fail every run that has it)
    (["--grid", "plant.M=-5,17"], "plant.M = -5 is outside its range: below its minimum 0"),
    (["--random", "plant.b_crit=0.5:2", "--samples", "2"], "plant.b_crit = 2 is outside its range: above its maximum 1"),
    (["--grid", "controller.Gamma=1e2", "--set", "plant.M=-1"], "plant.M = -1 is outside its range"),
    (["--grid", "controller.Gamma=1e2:1e3"], "bad --grid"),
    ([], "nothing to sweep"),
])
def test_sweep_cli_errors_are_one_line(fmu_dir, tmp_path, capsys, argv, msg):
    assert cli.main(["sweep", *argv, "--fmu-dir", str(fmu_dir), "--no-build", "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("cosim sweep: error: ") and msg in err and err.count("\n") == 1
    assert not (tmp_path / "sweep.csv").exists()
