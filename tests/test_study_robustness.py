"""The robustness scenarios of the study (l1_pneumatic_cosim.study.robustness): the runs they make and the
way the table judges them."""
from __future__ import annotations

from dataclasses import replace

import pytest

from l1_pneumatic_cosim.study import robustness
from l1_pneumatic_cosim.study.runs import simulate


def test_the_scenarios_are_the_issue_s():
    cases = {c.name: c for c in robustness.cases()}
    assert len(cases) == 1 + 8 + 3                      # nominal, the other 8 grid points, friction, 2 changes
    grid = {c.grid for c in cases.values() if c.grid}
    assert grid == {(m, c) for m in (8.5, 17.0, 34.0) for c in (6e-9, 1e-8, 1.4e-8)} - {(17.0, 1e-8)}
    assert dict(cases["dry friction (F_c 100 N, F_s 150 N)"].plant) == {"F_c": 100.0, "F_s": 150.0, "v_s": 0.01}
    assert cases["payload 17 -> 34 kg at 7.5 s"].events == ((7.5, "plant.M", 34.0),)
    assert cases["supply 7 -> 5 bar at 7.5 s"].events == ((7.5, "plant.p_s", 5e5),)
    specs = robustness.specs(("l1", "pid"))
    assert len(specs) == 2 * len(cases) * 2
    assert all(s.scenario.perturbation and s.scenario.input_derivatives for s in specs)


def test_on_target_and_ratio():
    row = {"finite": True, "trajectory": "0.2pi", "mean_abs_e": 4e-4, "du_rms": 0.01, "tag": "nominal|a"}
    assert robustness.on_target(row)
    assert not robustness.on_target({**row, "mean_abs_e": 4.3e-4})
    assert not robustness.on_target({**row, "du_rms": 0.06})
    assert not robustness.on_target({**row, "finite": False})
    rows = [{**row, "tag": f"nominal|{k}", "trajectory": t, "mean_abs_e": e}
            for k, t, e in (("a", "0.2pi", 1.0), ("a", "0.4pi", 4.0), ("b", "0.2pi", 2.0), ("b", "0.4pi", 2.0))]
    assert robustness.ratio(rows, "b", "a", "nominal") == pytest.approx(1.0)   # sqrt(2/1 * 2/4)


def test_the_table_marks_unhealthy_runs():
    """As paper and sweep do, from the run health every row carries (l1_pneumatic_cosim.loop.metrics.health)."""
    good = {"finite": True, "mean_abs_e": 4e-4, "max_abs_u": 2.0, "du_rms": 0.01, "healthy": True, "health_issue": None}
    bad = {**good, "du_rms": 1.5, "max_abs_u": 10.0, "healthy": False, "health_issue": "saturated; chattering"}
    rows = [{**(bad if k == "b" and t == "0.4pi" else good), "tag": f"{c.name}|{k}", "trajectory": t}
            for c in robustness.cases() for k in ("a", "b") for t in robustness.TRAJECTORIES]
    lines = robustness.table(rows, {"a": "A", "b": "B"}, controllers=("a", "b"))
    cells = [line.split(" | ")[1:] for line in lines if line.startswith("| ") and "scenario" not in line]
    assert cells and all("unhealthy" not in a for a, _ in cells)
    marked = [b for _, b in cells if "(unhealthy: saturated; chattering)" in b]
    assert len(marked) == len(robustness.cases())           # the 0.4 pi rows of B, every scenario


def test_a_payload_change_run_differs_from_the_nominal_one_after_the_change(fmu_dir):
    spec = next(s for s in robustness.specs(("l1-linear",), fmu_dir)
                if s.tag.startswith("payload") and s.scenario.trajectory == "0.4pi")
    short = replace(spec, scenario=replace(spec.scenario, stop=8.0, window=(7.0, 8.0)))
    nominal = replace(short, scenario=replace(short.scenario, events=()))
    before = replace(short, scenario=replace(short.scenario, window=(7.0, 7.5)))
    before_nominal = replace(nominal, scenario=replace(nominal.scenario, window=(7.0, 7.5)))
    assert simulate(before)["mean_abs_e"] == simulate(before_nominal)["mean_abs_e"]
    assert simulate(short)["mean_abs_e"] != simulate(nominal)["mean_abs_e"]


def test_plant_cases_are_the_nominal_plant_and_the_grid():
    from l1_pneumatic_cosim.study.robustness import MASSES, C_MAXES, cases, plant_cases
    got = plant_cases()
    assert [c.name for c in got] == [c.name for c in cases()][:len(MASSES) * len(C_MAXES)]
    assert got[0].name == "nominal" and all(c.grid is not None for c in got[1:])
    assert not any(c.events or "F_c" in dict(c.plant) for c in got)
