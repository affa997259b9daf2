"""study.friction_map: the grid's plants, the reading of its table (how far each law's on-target
region reaches), and its anchor, the robustness study's friction case, run as that case is."""
from __future__ import annotations

import numpy as np
import pytest

from l1_pneumatic_cosim.loop.paper_values import TARGET_DU_RMS, TARGET_MEAN_ABS_E
from l1_pneumatic_cosim.study import friction_map as fm
from l1_pneumatic_cosim.loop import Scenario, run_closed_loop
from l1_pneumatic_cosim.study.bench_sensing import TRAJECTORIES, badness, measure, run_metrics
from l1_pneumatic_cosim.study.default_runs import DEFAULT, FIXED
from l1_pneumatic_cosim.study.robustness import FRICTION

INF = float("inf")


def runs_from(scores: dict) -> dict:
    """A map_runs()-shaped dict from {(law, F_c, excess): (e_over, du_over, sat)}, every plant of the
    grid given (missing ones: far on target)."""
    out = {}
    for law, *_ in fm.LAWS:
        for c in fm.COULOMB:
            for x in fm.EXCESS:
                e, du, sat = scores.get((law, c, x), (0.1, 0.05, 0.0))
                for t in TRAJECTORIES:
                    out[(law, c, x, t)] = {"mean_abs_e": e * TARGET_MEAN_ABS_E[t], "du_rms_all": du * TARGET_DU_RMS,
                                           "sat_after_1s": sat, "finite": True}
    return out


def test_a_grid_plant_moves_only_the_two_friction_levels():
    plant = dict(fm.friction_plant(30.0, 12.0))
    assert plant == {**dict(FRICTION), "F_c": 30.0, "F_s": 42.0}
    assert dict(fm.friction_plant(100.0, 50.0)) == dict(FRICTION)        # the robustness case is on the grid
    assert (100.0 in fm.COULOMB) and (50.0 in fm.EXCESS)


def test_worst_is_the_worse_reference_and_names_its_term():
    runs = runs_from({(DEFAULT, 100.0, 5.0): (0.8, 1.3, 0.0)})
    assert fm.worst(runs, DEFAULT, 100.0, 5.0) == pytest.approx(1.3)
    assert fm.worst_term(runs, DEFAULT, 100.0, 5.0) == "du"
    runs[(DEFAULT, 100.0, 5.0, "0.4pi")]["mean_abs_e"] = 1.6 * TARGET_MEAN_ABS_E["0.4pi"]
    assert fm.worst(runs, DEFAULT, 100.0, 5.0) == pytest.approx(1.6)
    assert fm.worst_term(runs, DEFAULT, 100.0, 5.0) == "e"
    runs = runs_from({(FIXED, 50.0, 0.0): (0.5, 0.5, 0.01)})                 # saturating after 1 s
    assert fm.worst(runs, FIXED, 50.0, 0.0) == INF


def test_largest_excess_counts_only_an_unbroken_run_from_no_excess():
    # on target at 0, 5, 10 N, off at 20 N, on target again at 30 N: the reach is 10 N
    runs = runs_from({(DEFAULT, 100.0, 20.0): (1.2, 0.5, 0.0), (DEFAULT, 100.0, 50.0): (2.0, 0.5, 0.0)})
    assert fm.largest_excess(runs, DEFAULT, 100.0) == 10.0
    # a miss without any excess: None, whatever follows
    runs = runs_from({(DEFAULT, 200.0, 0.0): (1.01, 0.2, 0.0)})
    assert fm.largest_excess(runs, DEFAULT, 200.0) is None
    # on the edge (badness exactly 1) is on target, as study.bench_sensing.on_target counts it
    runs = runs_from({(FIXED, 50.0, x): (1.0, 0.5, 0.0) for x in fm.EXCESS})
    assert fm.largest_excess(runs, FIXED, 50.0) == fm.EXCESS[-1]


def test_the_note_says_which_law_takes_more_only_where_the_table_shows_it():
    # l1-bench reaches further in one row and as far elsewhere: the note says so, with the counts
    runs = runs_from({**{(DEFAULT, 100.0, x): (1.5, 0.5, 0.0) for x in fm.EXCESS if x >= 10.0}})
    note = fm.map_note({"bench": runs})
    assert ("`l1-bench` reaches the larger excess in 1 of the 3 rows, the default in 0, the two the same one in 2: "
            "on a cylinder with marked stiction `l1-bench` is the better choice of the two") in note
    assert "the default, 50 N at F_c 50 N, 5 N at F_c 100 N, 50 N at F_c 200 N" in note
    assert "`l1-bench`, 50 N at F_c 50 N, 50 N at F_c 100 N, 50 N at F_c 200 N" in note
    assert "the Stribeck excess, the break-away force above the sliding one, not the friction's level" in note
    # the default reaching further somewhere: no such claim
    runs = runs_from({(FIXED, 50.0, 0.0): (1.5, 0.5, 0.0)})
    note = fm.map_note({"bench": runs})
    assert "better choice" not in note
    assert ("`l1-bench` reaches the larger excess in 0 of the 3 rows, the default in 1, the two the same one in 2: "
            "the default takes at least `l1-bench`'s excess everywhere") in note
    assert "`l1-bench`, none (off target without one) at F_c 50 N" in note
    # each law reaching further in one row: no such claim either
    runs = runs_from({(FIXED, 50.0, 0.0): (1.5, 0.5, 0.0), (DEFAULT, 200.0, 5.0): (1.5, 0.5, 0.0)})
    note = fm.map_note({"bench": runs})
    assert "better choice" not in note and "everywhere" not in note
    assert "`l1-bench` reaches the larger excess in 1 of the 3 rows, the default in 1, the two the same one in 1." in note
    # Coulomb friction alone at the robustness case's level off target: the level is named too
    runs = runs_from({(DEFAULT, 100.0, 0.0): (1.2, 0.5, 0.0)})
    assert "the friction's level as well as its Stribeck excess" in fm.map_note({"bench": runs})


def test_the_table_has_a_cell_per_excess_and_marks_the_misses():
    runs = runs_from({(DEFAULT, 50.0, 10.0): (0.4, 1.42, 0.0), (FIXED, 200.0, 50.0): (0.5, 0.5, 0.02)})
    lines = fm.map_table({"bench": runs})
    assert len(lines) == 2 + len(fm.COULOMB)
    row = next(line for line in lines if line.startswith("| bench | 50 N |"))
    cells = [c.strip() for c in row.strip("|").split("|")][2:]
    assert len(cells) == len(fm.EXCESS)
    assert cells[fm.EXCESS.index(10.0)] == "x1.42 du ✗ / x0.10 e / x0.10 e"     # default / no floor / l1-bench
    assert lines[-1].rstrip(" |").endswith("x0.10 e / x0.10 e / sat")


def test_the_grid_anchor_is_the_robustness_friction_run():
    """The grid's point F_c 100 N, excess 50 N is the robustness study's friction plant: a run there
    equals one set up by hand with that plant's parameters, and the excess reaches the plant (the
    same F_c without it runs otherwise)."""
    anchor = measure(DEFAULT, "0.4pi", "bench", plant=fm.friction_plant(100.0, 50.0))
    by_hand = run_closed_loop(DEFAULT, Scenario(trajectory="0.4pi", sensing="bench"),
                              overrides={"plant.F_c": 100.0, "plant.F_s": 150.0, "plant.v_s": 0.01})
    assert anchor == run_metrics(by_hand)
    assert measure(DEFAULT, "0.4pi", "bench", plant=fm.friction_plant(100.0, 0.0)) != anchor


def test_the_ablated_law_is_the_default_without_its_hunting_floor():
    """NO_FLOOR runs the default with hunt_floor 0: on the nominal plant, where the floor never rises,
    it is the default bit for bit; on the friction case, where the command hunts, it is not."""
    (_, controller, overrides, _), = [law for law in fm.LAWS if law[0] == fm.NO_FLOOR]
    assert controller == DEFAULT and overrides == {"controller.hunt_floor": 0.0}
    for plant, same in (((), True), (FRICTION, False)):
        runs = [measure(DEFAULT, "0.4pi", "bench", ov, plant=plant) for ov in ({}, overrides)]
        assert (runs[0] == runs[1]) == same


def test_the_t4_clause_reads_the_map_at_the_robustness_cases_coulomb_level(monkeypatch):
    runs = runs_from({(DEFAULT, 100.0, 10.0): (0.5, 1.4, 0.0), (FIXED, 100.0, 50.0): (0.5, 1.8, 0.0),
                      (DEFAULT, 50.0, 0.0): (2.0, 0.5, 0.0)})         # another level: not read
    monkeypatch.setattr(fm, "map_runs", lambda sensing: runs if sensing == "bench" else pytest.fail(sensing))
    clause = fm.t4_clause()
    assert ("at F_c 100 N under bench sensing, the default up to a Stribeck excess of 5 N, the default without its "
            "hunting floor (hunt_floor 0) up to a Stribeck excess of 50 N, `l1-bench` up to a Stribeck excess of 30 N, "
            "where the case has 50 N)") in clause


def test_the_hunting_floor_brings_the_default_on_target_with_moderate_stiction():
    """On the plant of F_c 100 N and a Stribeck excess of 20 N (bench, 0.2π) the default without its
    hunting floor hunts off target on du_rms; with it the floor rises towards hunt_floor and the run
    is on target, its chatter cut by more than half."""
    plant = fm.friction_plant(100.0, 20.0)
    with_floor = measure(DEFAULT, "0.2pi", "bench", plant=plant)
    without = measure(DEFAULT, "0.2pi", "bench", {"controller.hunt_floor": 0.0}, plant=plant)
    assert badness(without, "0.2pi") > 1.5 and without["du_rms_all"] > TARGET_DU_RMS
    assert badness(with_floor, "0.2pi") <= 1.0
    assert with_floor["du_rms_all"] < 0.5 * without["du_rms_all"]


def test_the_hunting_figure_shows_the_floor_rising_only_where_the_command_hunts(tmp_path):
    """The figure is written; its summary reads the runs: the floor stays between Omega_lo and
    hunt_floor, the model gain runs higher with the floor than without it, and the command hunts
    more of the time at the larger excess. A run without friction never hunts, and its floor stays at
    Omega_lo."""
    from l1_pneumatic_cosim.study.default_runs import fmu_defaults
    d = fmu_defaults()
    summary = fm.hunting_figure(tmp_path / fm.FIGURE)
    assert (tmp_path / fm.FIGURE).stat().st_size > 10_000
    assert set(summary) == set(fm.FIGURE_EXCESS)
    for s in summary.values():
        assert float(d["Omega_lo"]) <= s["floor_mean"] <= float(d["hunt_floor"])
        assert s["Omega_mean"] > 1.5 * s["Omega_mean_off"]
    small, large = (summary[x]["hunting_share"] for x in sorted(fm.FIGURE_EXCESS))
    assert 0.0 < small < large < 1.0
    calm = fm.hunting_run(0.0, {"plant.F_c": 0.0, "plant.F_s": 0.0}, trajectory="0.4pi")
    assert np.all(calm["floor"] == float(d["Omega_lo"]))
    note = fm.hunting_note(summary)
    assert f"{100 * small:.0f} % of the time after the warm-up at an excess of {min(fm.FIGURE_EXCESS):g} N" in note
