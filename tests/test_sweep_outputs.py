"""cosim sweep's outputs: the summary plot (order, title, many values), the run health columns,
what every run was (sweep.csv and the Parquet metadata), bad input refused before any run."""
from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from l1_pneumatic_cosim import cli
from l1_pneumatic_cosim.loop import CONTROLLERS, Scenario, run_closed_loop
from l1_pneumatic_cosim.loop.metrics import HEALTH_COLUMNS, health, health_columns, health_issue
from l1_pneumatic_cosim.master import FMUDescription
from l1_pneumatic_cosim.recording import project_version
from l1_pneumatic_cosim.sweep import read_csv_table
from l1_pneumatic_cosim.sweep import runs as sweep_runs
from l1_pneumatic_cosim.sweep.command import sweep_label
from l1_pneumatic_cosim.sweep.report import median_line, plot_summary


def test_median_line_orders_ints_and_floats_numerically():
    xs = [8.5, 17, 25.5, 17, 8.5, 25.5]                   # --grid plant.M=8.5,17,25.5: int 17 between floats
    ys = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    lx, ly = median_line(xs, ys)
    assert lx == [8.5, 17, 25.5] and ly == [3.0, 3.0, 4.5]
    lx, _ = median_line([10, 2.5, 100, 7], [1, 1, 1, 1])
    assert lx == [2.5, 7, 10, 100]
    # above 60 distinct values: medians over 20 bins of neighbouring points, x increasing
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 1, 400)
    lx, ly = median_line(list(x), list(2 * x))
    assert len(lx) == 20 and lx == sorted(lx) and ly == pytest.approx([2 * v for v in lx], rel=0.05)


def test_summary_title_is_filled_and_the_plot_is_report_ready(fmu_dir, tmp_path):
    defaults = FMUDescription("controller", fmu_dir / "L1FuzzyController.fmu").defaults()
    label = sweep_label(CONTROLLERS["l1"], defaults, {}, ["controller.k_vel", "plant.M"])
    assert "{" not in label and "variant 6 (" in label and "k_vel swept" in label      # the default: variant 6
    fixed = sweep_label(CONTROLLERS["l1"], defaults, {"controller.K_pc": 12.0, "plant.M": 25.0}, [],
                        ((7.5, "plant.M", "34"),))
    want = f"hunting floor {defaults['hunt_floor']:g}), with controller.K_pc = 12, plant.M = 25, at 7.5 s plant.M = 34"
    assert fixed.endswith(want), fixed
    assert "variant swept (swept;" in sweep_label(CONTROLLERS["l1"], defaults, {}, ["controller.variant"])
    assert "{" not in sweep_label(CONTROLLERS["pid"], {}, {}, [])          # a missing value is "?", no KeyError
    # 200 random values of one parameter (above 60: binned medians, a legend with entries)
    rng = np.random.default_rng(1)
    rows = [{"trajectory": t, "F_amp": 200.0, "plant.M": float(m), "mean_abs_e": 1e-4 * m, "du_rms": 1e-3,
             "finite": True, "healthy": m < 20} for m in rng.uniform(8.5, 25.5, 100) for t in ("0.2pi", "0.4pi")]
    with warnings.catch_warnings():
        warnings.simplefilter("error")                     # "No artists with labels" was a warning
        plot_summary(rows, ["plant.M"], tmp_path / "s.png", title="t", units={"plant.M": "kg"}, window=(5, 15))
    from PIL import Image
    with Image.open(tmp_path / "s.png") as im:
        assert min(im.info["dpi"]) >= 149 and im.size[0] >= 800
    assert not list(tmp_path.glob(".*tmp"))               # written under a temporary name, renamed


def test_the_health_columns_are_the_run_health():
    t = np.arange(0, 1.001, 0.001)
    bang = np.where(np.arange(t.size) % 2, 10.0, -10.0)                # chattering at the saturation
    row = health_columns(health(t, np.zeros_like(t), bang, 10.0, (0.5, 1.0), e_limit=0.05))
    assert set(row) == set(HEALTH_COLUMNS)
    assert row["saturation_fraction"] == 1.0 and row["du_alternation"] == 1.0
    assert row == {"healthy": False, "health_issue": "saturated; chattering", "saturation_fraction": 1.0,
                   "du_alternation": 1.0, "diverged": False}
    smooth = health(t, 1e-4 * np.sin(t), 2.0 * np.sin(2 * np.pi * t), 10.0, (0.0, 1.0), e_limit=0.05)
    assert health_issue(smooth) is None and health_columns(smooth)["healthy"] is True
    far = health(t, 0.06 * np.ones_like(t), 2.0 * np.sin(2 * np.pi * t), 10.0, (0.0, 1.0), e_limit=0.05)
    assert health_issue(far) == "diverged"


def test_a_sweep_row_has_the_health_of_the_same_run(fmu_dir, tmp_path, capsys):
    """One implementation: each row's health columns equal cosim run's health of that run."""
    out = tmp_path / "same"
    assert _sweep(fmu_dir, out, "--controller", "l1", "--grid", "controller.K_pc=15,60", "--trajectory", "0.4pi",
                  "--stop", "6") == 0
    rows = read_csv_table(out / "sweep.csv")
    assert [r["healthy"] for r in rows] == [True, False]
    for r in rows:
        run = run_closed_loop("l1", Scenario(trajectory="0.4pi", stop=6.0),
                              overrides={"controller.K_pc": r["controller.K_pc"]}, fmu_dir=fmu_dir, build=False)
        want = health_columns(run.health)
        assert {k: r[k] for k in HEALTH_COLUMNS} == want
        assert r["du_rms"] == run.health["du_rms"] == run.metrics["du_rms"]
    capsys.readouterr()


def _sweep(fmu_dir, out, *argv):
    return cli.main(["sweep", *argv, "--workers", "1", "--no-progress", "--fmu-dir", str(fmu_dir), "--no-build",
                     "--out", str(out)])


@pytest.mark.slow
def test_sweep_table_says_what_every_run_was_and_marks_unhealthy_runs(fmu_dir, tmp_path, capsys, monkeypatch):
    from l1_pneumatic_cosim.sweep import command
    drawn, real = {}, command.plot_summary
    monkeypatch.setattr(command, "plot_summary", lambda *a, **k: drawn.update(k) or real(*a, **k))
    out = tmp_path / "h"
    assert _sweep(fmu_dir, out, "--controller", "l1", "--grid", "controller.K_pc=15,60", "--set", "plant.F_c=20",
                  "--at", "5.5:plant.M=34", "--trajectory", "0.2pi", "--stop", "6") == 0
    rows = read_csv_table(out / "sweep.csv")
    assert [r["controller.K_pc"] for r in rows] == [15.0, 60.0]
    # K_pc 60 on the default L1 is past the sampling limit of the s loop: u switches between the bounds
    assert rows[0]["healthy"] is True and rows[0]["health_issue"] is None and rows[0]["saturation_fraction"] == 0.0
    assert rows[1]["healthy"] is False and "chattering" in rows[1]["health_issue"]
    assert rows[1]["saturation_fraction"] > 0.2
    assert "1 unhealthy" in capsys.readouterr().out
    for r in rows:
        assert r["events"] == "5.5:plant.M=34" and r["fmi_version"] == 2.0 and r["plant_interface"] == "cs"
        assert r["stop"] == 6.0 and r["step"] == 1e-3 and r["input_derivatives"] is True
        assert r["parameters"] == f"controller.K_pc={r['controller.K_pc']:g};plant.F_c=20"
    assert len({r["run_id"] for r in rows}) == 2
    shared = json.loads((out / "sweep.json").read_text())       # written with or without pyarrow
    assert shared["at"] == ["5.5:plant.M=34"] and shared["set"] == {"plant.F_c": 20}
    # the command line as given (the command named once), whoever called main()
    assert shared["command"].startswith("cosim sweep --controller l1 --grid controller.K_pc=15,60 --set plant.F_c=20 ")
    pq = pytest.importorskip("pyarrow.parquet")
    meta = json.loads(pq.read_schema(out / "sweep.parquet").metadata[b"l1_pneumatic_cosim.sweep"])
    assert meta == shared
    assert meta["at"] == ["5.5:plant.M=34"] and meta["fmi_version"] == 2 and meta["plant_interface"] == "cs"
    assert meta["set"] == {"plant.F_c": 20}
    assert meta["label"] in drawn["title"] and drawn["subtitle"].startswith(f"cosim {project_version()}: 6 s runs")
    assert "at 5.5:plant.M=34" in drawn["subtitle"]
    floor = FMUDescription("controller", fmu_dir / "L1FuzzyController.fmu").defaults()["hunt_floor"]
    assert meta["label"].endswith(f"hunting floor {floor:g}), with plant.F_c = 20, at 5.5 s plant.M = 34"), meta["label"]
    guid = FMUDescription("plant", fmu_dir / "PneumaticActuator.fmu").md.guid
    assert meta["fmus"]["PneumaticActuator"]["guid"] == guid and meta["version"] == project_version()
    # a preset's own parameters are part of what the run was
    assert _sweep(fmu_dir, tmp_path / "lin", "--controller", "l1-linear", "--grid", "plant.M=17", "--stop", "0.3") == 0
    # (l1-linear: variant 4 with the exact-state gains, l1_pneumatic_cosim.loop.controllers.EXACT_GAINS)
    assert read_csv_table(tmp_path / "lin" / "sweep.csv")[0]["parameters"] == (
        "controller.variant=4;controller.lambda=2.5;controller.K_pc=15;controller.Omega_n=28;controller.obs_k=0;"
        "controller.obs_c=0;plant.M=17")


@pytest.fixture
def no_runs(monkeypatch):
    """Fails the test if any closed loop starts."""
    def refuse(*a, **k):
        raise AssertionError("a run started")
    monkeypatch.setattr(sweep_runs, "_simulate_master", refuse)


@pytest.mark.parametrize("argv,msg", [
    (["--grid", "plant.M=1,2", "--grid", "plant.M=3"], "plant.M is swept twice"),
    (["--grid", "plant.M=1,2", "--random", "plant.M=1:2", "--samples", "2"], "plant.M is swept twice"),
    (["--grid", "plant.M=17,17.0"], "--grid plant.M lists 17 twice"),
    (["--grid", "plant.M=17", "--set", "plant.M=3"], "both --set and swept"),
    (["--grid", "plant.Mass=17"], "plant has no parameter 'Mass'"),
    (["--grid", "plant.M=17", "--dask", "local:0"], "bad --dask 'local:0'"),
    (["--grid", "plant.M=17", "--at", "20:plant.M=30"], "not a communication point of [0, 15]"),
    (["--grid", "plant.M=17", "--at", "7.5:plant.Mass=30"], "has no variable 'Mass'"),
    (["--grid", "plant.M=17", "--at", "7.5:plant.S=1e-3"], "plant.S is not tunable"),
    (["--grid", "plant.M=17", "--at", "7.5:plant.M=heavy"], "cannot use 'heavy'"),
    (["--grid", "plant.M=17", "--stop", "1e7"], "the run is too large: 1e+10 steps"),
])
def test_bad_sweeps_are_refused_before_any_run_and_leave_no_folder(fmu_dir, tmp_path, capsys, no_runs, argv, msg):
    out = tmp_path / "new" / "sweep"
    assert _sweep(fmu_dir, out, *argv) == 1
    err = capsys.readouterr().err
    assert err.startswith("cosim sweep: error: ") and msg in err and err.count("\n") == 1
    assert not out.exists()


def test_bad_out_is_refused_before_any_run(fmu_dir, tmp_path, capsys, no_runs):
    a_file = tmp_path / "a-file"
    a_file.write_text("keep me")
    for out, msg in ((a_file, "not a folder"), (a_file / "sub", "cannot write there")):
        assert _sweep(fmu_dir, out, "--grid", "plant.M=17") == 1
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1
    assert a_file.read_text() == "keep me"
    with pytest.raises(SystemExit) as e:
        _sweep(fmu_dir, tmp_path / "w", "--grid", "plant.M=17", "--workers", "0")
    assert e.value.code == 1 and "must be at least 1" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:         # numpy's generators take no negative seed: say which option
        _sweep(fmu_dir, tmp_path / "w", "--random", "plant.M=10:20", "--samples", "2", "--seed", "-1")
    assert e.value.code == 1 and "argument --seed: must be 0 or more" in capsys.readouterr().err
