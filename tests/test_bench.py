"""`python -m l1_pneumatic_cosim bench` on a short horizon with one round: the JSON has its keys, the
figures are positive, the cross-checks pass. The benchmark runs the default controller (variant
6) on the default sensing (bench), with l1-bench beside it; the C and fmpy loops wire bench
sensing as the master does (no v and a to the controller, the plant's bench sensors). No timing
assertions (the speed targets are judged by the printed benchmark on the real horizon, not by
tests)."""
from __future__ import annotations

import json

import pytest

from l1_pneumatic_cosim.loop import CONTROLLERS, Scenario, closed_loop
from l1_pneumatic_cosim.loop.sensing import BENCH_SENSORS
from l1_pneumatic_cosim.master import FMUDescription
from l1_pneumatic_cosim.tools import bench, bench_loops
from l1_pneumatic_cosim.cli import main

FIGURES = ("master_s", "master_total_s", "master_python_s", "master_fmi3_s", "master_me_s", "c_loop_s", "fmpy_loop_s",
           "master_l1_bench_s", "c_loop_l1_bench_s")
RATIOS = ("master_over_c_loop", "fmpy_loop_over_master", "master_me_over_master", "steps_per_s", "real_time_factor",
          "step_us", "l1_bench_step_us", "c_loop_step_us", "c_loop_l1_bench_step_us", "default_over_l1_bench",
          "c_loop_default_over_l1_bench")


@pytest.fixture(scope="module")
def result(fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    r = bench.run_bench(out, repeats=1, stop=0.2, fmu_dir=fmu_dir, omsimulator_build=False, memory_runs=1,
                        log=lambda m: None)
    assert json.loads((out / "bench.json").read_text()) == r
    return r


@pytest.mark.slow       # over a second: uses `result`, the benchmark run end to end (2.4 s)
def test_figures_and_ratios(result, l1_fmu):
    assert result["steps"] == 200 and result["repeats"] == 1
    for key in FIGURES + RATIOS:
        assert result[key] > 0, key
    assert len(result["samples"]["c_loop_s"]) == 3 and len(result["samples"]["c_loop_l1_bench_s"]) == 3
    assert result["master_kernel"] in ("c", "python")
    # the default controller on the default sensing, against l1-bench
    assert result["controller"] == "l1" and result["baseline"] == "l1-bench"
    assert result["variant"] == FMUDescription("controller", l1_fmu).defaults()["variant"] == 6
    assert result["sensing"] == Scenario().sensing == "bench"
    assert result["step_us"] == pytest.approx(result["master_s"] / result["steps"] * 1e6)
    assert result["default_over_l1_bench"] == pytest.approx(result["master_s"] / result["master_l1_bench_s"])
    assert result["c_loop_default_over_l1_bench"] == pytest.approx(result["c_loop_s"] / result["c_loop_l1_bench_s"])
    assert result["targets"]["default_step_within_1_2x_of_l1_bench"] == (result["default_over_l1_bench"] <= 1.2)
    assert set(result["targets"]) == {"master_over_c_loop_le_3", "fmi3_within_1_2x_of_fmi2", "real_time_factor_ge_100",
                                      "faster_than_omsimulator", "peak_rss_growth_per_run_lt_10mb",
                                      "model_exchange_within_5x_of_cs", "model_exchange_y_within_1e-7_m_of_cs",
                                      "default_step_within_1_2x_of_l1_bench"}
    m = result["memory"]
    assert m["record_array_mb"] > 0 and m["peak_rss_growth_per_run_mb"] >= 0 and m["rss_growth_per_run_mb"] >= 0


@pytest.mark.slow       # over a second: uses `result`, the benchmark run end to end (2.4 s)
def test_omsimulator_figure_or_reason(result):
    if result["omsimulator_skipped"]:
        assert result["omsimulator_s"] is None and result["targets"]["faster_than_omsimulator"] is None
        assert result["omsimulator_source"] is None
    else:
        assert result["omsimulator_s"] > 0 and result["omsimulator_version"]
        assert result["omsimulator_source"] in ("pypi", "vendored")
        assert result["verification"]["omsimulator_l1"]["metrics_max_rel_diff"] < 1e-6


@pytest.mark.slow       # over a second: uses `result`, the benchmark run end to end (2.4 s)
def test_cross_checks(result):
    v = result["verification"]
    assert v["c_kernel_identical_to_python"] is True
    assert v["fmpy_loop_identical_to_master"] is True
    for key in ("c_loop_l1", "c_loop_l1_bench", "c_loop_pid"):
        assert v[key]["identical_with_master_signals"] is True, key
    assert 0 <= v["me_y_max_abs_diff_vs_cs"] < 1e-7


@pytest.mark.parametrize("key", ["l1", "l1-bench"])
def test_the_loops_wire_bench_sensing_as_the_master(key, plant_fmu, l1_fmu):
    """The C and fmpy loops make the master's calls: on bench sensing the controller is given y,
    p_P and p_N (never v and a, which are read from the plant for the record only), the plant's
    sensors and the controller's mode are set, and the true position is read after u."""
    sim = closed_loop(CONTROLLERS[key], Scenario(input_derivatives=False, stop=0.05), plant_fmu, l1_fmu)
    layout = bench_loops.LoopLayout(sim)
    assert layout.meas == ["y", "p_P", "p_N"] and "v" in layout.plant_out and "a" in layout.plant_out
    assert [layout.plant_out[i] for i in layout.meas_index] == layout.meas
    assert layout.refs == ["y_ref", "y_ref_d", "y_ref_dd", "y_ref_ddd"] and layout.plant_rec == ["y_true"]
    kinds = {"Real": "real", "Integer": "integer", "Enumeration": "integer"}
    names = {(role, kinds.get(var.type), var.vr): name for role, d in layout.desc.items()
             for name, var in d.variables.items()}
    set_ = {(role, names[role, kind, vr]): (kind, value) for role, kind, vr, value in layout.parameters}
    assert set_[("plant", "y_resolution")] == ("real", BENCH_SENSORS["y_resolution"])
    assert set_[("plant", "p_noise_std")] == ("real", BENCH_SENSORS["p_noise_std"])
    assert set_[("controller", "sensing")] == ("integer", 1)
    assert len(set_) == len(sim.parameters)
    # an exact-state run is wired with v and a, nothing read after u
    exact = bench_loops.LoopLayout(closed_loop(CONTROLLERS["l1-v5"], Scenario(sensing="exact", input_derivatives=False,
                                                                         stop=0.05), plant_fmu, l1_fmu))
    assert exact.meas == ["y", "v", "a", "p_P", "p_N"] and exact.plant_rec == []


@pytest.mark.slow       # over a second: an end-to-end run
def test_cli(fmu_dir, tmp_path, capsys):
    assert main(["bench", "--out", str(tmp_path), "--repeats", "1", "--stop", "0.05", "--fmu-dir", str(fmu_dir),
                 "--no-omsimulator"]) == 0
    r = json.loads((tmp_path / "bench.json").read_text())
    assert r["steps"] == 50 and r["omsimulator_skipped"].startswith("disabled")
    out = capsys.readouterr().out
    assert "master / C loop" in out and "wrote" in out
    assert "cost per step: l1 (variant 6, bench sensing)" in out and "l1-bench" in out
    with pytest.raises(SystemExit):
        main(["bench", "--repeats", "0"])


@pytest.mark.slow
def test_sweep_scaling_report(fmu_dir, tmp_path, capsys):
    assert main(["bench", "--scaling", "4", "--stop", "0.3", "--fmu-dir", str(fmu_dir), "--no-build",
                     "--out", str(tmp_path)]) == 0
    import json
    report = json.loads((tmp_path / "scaling.json").read_text())
    assert [r["workers"] for r in report["results"]] == [1, 2]
    assert all(r["identical_to_first"] and r["runs"] == 4 and r["runs_per_s"] > 0 for r in report["results"])
    assert "runs/s" in capsys.readouterr().out


def test_the_performance_block_says_what_a_step_costs():
    """docs/usage.md's block from a result: the wall times and the step costs it compares."""
    r = {"master_s": 0.024, "master_fmi3_s": 0.025, "master_me_s": 0.031, "master_python_s": 0.12, "c_loop_s": 0.025,
         "fmpy_loop_s": 0.44, "omsimulator_s": None, "real_time_factor": 625.0, "master_over_c_loop": 0.96,
         "master_fmi3_over_c_loop": 1.0, "memory": {"peak_rss_growth_per_run_mb": 3.2, "peak_rss_growth_first_run_mb": 4.2},
         "step_us": 1.6, "l1_bench_step_us": 1.44, "default_over_l1_bench": 1.6 / 1.44, "c_loop_default_over_l1_bench": 1.08}
    text = bench.readme_table(r)
    assert "| this master (C stepping kernel executing the master's call plan) | 24.0 ms |" in text
    assert "OMSimulator" not in text and "peak RSS growth 4.2 MB per run" in text
    assert "costs 1.60 µs in the master against `l1-bench`'s 1.44 µs (1.11x; in the C loop 1.08x)" in text


def test_a_busy_machine_is_said_and_an_idle_one_is_not():
    """noise_note on made-up rounds: the spread is slowest / fastest of the loops that enter a ratio."""
    quiet = {"master_s": [0.024, 0.025, 0.026], "c_loop_s": [0.0245, 0.0250], "fmpy_loop_s": [0.4, 0.9]}
    spread = bench.round_spread(quiet)
    assert spread == pytest.approx({"master_s": 0.026 / 0.024, "c_loop_s": 0.0250 / 0.0245})   # fmpy: in no ratio
    assert bench.noise_note({"samples": quiet, "round_spread": spread}) is None
    busy = {**quiet, "c_loop_s": [0.0247, 0.0535, 0.0251]}
    note = bench.noise_note({"samples": busy, "round_spread": bench.round_spread(busy)})
    assert note.startswith("noise: the rounds of c_loop_s range 24.7-53.5 ms (x2.17, above x1.3)")


def test_the_default_and_l1_bench_take_turns_at_going_first(monkeypatch):
    """_time_rounds with every contender replaced by a recorder: in the master and in the C loop,
    the default runs first in even rounds and l1-bench in odd ones, so that what ran just before
    (the last round's loops) weighs on both alike; each sample lands under its own key."""
    order = []

    def master_run(factory, kernel):
        order.append((factory(), kernel))
        return 1.0, 2.0, None, kernel

    class Loop:
        def __init__(self, name):
            self.name = name

        def run(self, reps=None):
            """the C loops: a time per repetition; the fmpy loop: one time"""
            order.append((self.name, reps))
            stamp = float(len(order))
            return ([stamp] * reps if reps else stamp), None

    monkeypatch.setattr(bench, "master_run", master_run)
    runs = bench._Runs(None, None, {}, {}, {})
    monkeypatch.setattr(bench._Runs, "preset", lambda self, key=bench.CONTROLLER: "default")
    monkeypatch.setattr(bench._Runs, "baseline", lambda self: "l1-bench")
    monkeypatch.setattr(bench._Runs, "fmi3", lambda self: "fmi3")
    monkeypatch.setattr(bench._Runs, "model_exchange", lambda self: "me")
    contenders = bench._Contenders(Loop("c default"), Loop("c l1-bench"), Loop("fmpy"), None, "disabled")
    samples, kernels = bench._time_rounds(runs, contenders, 3, lambda line: None)

    def firsts(a, b):
        """which of a and b came first in each round (the default's Python-kernel run is another contender)"""
        seen = [name for name, how in order if name in (a, b) and how != "python"]
        return [seen[i] for i in range(0, len(seen), 2)]
    assert firsts("default", "l1-bench") == ["default", "l1-bench", "default"]
    assert firsts("c default", "c l1-bench") == ["c default", "c l1-bench", "c default"]
    assert len(samples["master_s"]) == len(samples["master_l1_bench_s"]) == 3
    assert len(samples["c_loop_s"]) == len(samples["c_loop_l1_bench_s"]) == 3 * bench.C_LOOP_REPETITIONS
    # the C loops' samples are the stamps of their own runs, so a swap of keys would show
    c_runs = [i + 1 for i, (name, _) in enumerate(order) if name == "c default"]
    assert samples["c_loop_s"] == [float(i) for i in c_runs for _ in range(bench.C_LOOP_REPETITIONS)]
    assert kernels == {"auto"}
