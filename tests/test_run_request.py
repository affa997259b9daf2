"""The resolved run request (recorded, replayed bit for bit), run health, and bad input found
before any work: staged outputs, runs too large, duplicates; the command line loads only what
the command uses."""
from __future__ import annotations

import dataclasses
import re
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from l1_pneumatic_cosim.cli import COMMANDS, main, make_parser
from l1_pneumatic_cosim.loop.metrics import CHATTER_DU_RMS, SATURATION_LIMIT, health, health_note
from l1_pneumatic_cosim.loop.request import check_size, request_from_dict, resolve_request, scenario_from_dict
from l1_pneumatic_cosim.loop.scenario import Scenario
from l1_pneumatic_cosim.recording import StagedFolder, project_version, read_json

ROOT = Path(__file__).resolve().parent.parent
ENV = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))


# --- the request ---------------------------------------------------------------------------

@pytest.mark.slow       # over a second: an end-to-end run
def test_run_records_its_request_and_replay_repeats_it_bit_for_bit(tmp_path, fmu_dir, capsys):
    first, again = tmp_path / "first", tmp_path / "again"
    argv = ["run", "--controller", "l1-v3", "--trajectory", "0.4pi", "--stop", "0.8", "--set", "plant.M=25",
            "--set", "controller.Gamma=50", "--at", "0.4:plant.C_max=8e-9", "--no-input-derivatives",
            "--fmu-dir", str(fmu_dir), "--out", str(first)]
    assert main(argv) == 0
    request = read_json(first / "metrics.json")["request"]
    assert request["controller"] == "l1-v3" and request["overrides"] == {"plant.M": "25", "controller.Gamma": "50"}
    assert request["scenario"]["events"] == [[0.4, "plant.C_max", "8e-9"]]
    assert request["scenario"]["stop"] == 0.8 and request["scenario"]["input_derivatives"] is False
    assert request["fmi_version"] == 2 and request["plant_interface"] == "cs" and request["version"] == project_version()
    assert set(request["fmus"]) == {"plant", "controller"} and all(f["guid"].startswith("{") for f in request["fmus"].values())
    assert main(["run", "--replay", str(first / "metrics.json"), "--out", str(again)]) == 0
    assert (again / "result.csv").read_bytes() == (first / "result.csv").read_bytes()
    a, b = read_json(first / "metrics.json"), read_json(again / "metrics.json")
    assert a["request"] == b["request"] and a["mean_abs_e"] == b["mean_abs_e"]
    # without the recorded settings the run differs (the replay did not just rerun the defaults)
    assert main(["run", "--controller", "l1-v3", "--trajectory", "0.4pi", "--stop", "0.8", "--fmu-dir", str(fmu_dir),
                 "--out", str(tmp_path / "plain")]) == 0
    assert (tmp_path / "plain" / "result.csv").read_bytes() != (first / "result.csv").read_bytes()
    out = capsys.readouterr().out
    assert "with plant.M = 25, controller.Gamma = 50, at 0.4 s plant.C_max = 8e-9" in out


@pytest.mark.slow       # closed-loop runs through the CLI
def test_a_runs_label_names_every_override_and_event(tmp_path, fmu_dir, capsys, monkeypatch):
    """metrics.json's label, the terminal's first line and run.png's title and subtitle say what
    --set and --at changed (a plant parameter too)."""
    from l1_pneumatic_cosim.report import plots
    drawn = {}
    real = plots.plot_run
    monkeypatch.setattr(plots, "plot_run", lambda data, path, title="", subtitle="":
                        drawn.update(title=title, subtitle=subtitle) or real(data, path, title, subtitle))
    changes = "with plant.M = 25, controller.K_pc = 12, at 0.4 s plant.M = 30"
    assert main(["run", "--stop", "0.8", "--set", "plant.M=25", "--set", "controller.K_pc=12",
                 "--at", "0.4:plant.M=30", "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "r")]) == 0
    label = read_json(tmp_path / "r" / "metrics.json")["label"]
    assert label.startswith("L1 default: variant ") and label.endswith(", " + changes)
    first = capsys.readouterr().out.splitlines()[0]
    assert first.count("plant.M") == 2 and changes in first          # named once, by the label
    assert changes in drawn["title"] and "plant.M=25" in drawn["subtitle"]
    # without changes the label is the preset's alone
    assert main(["run", "--stop", "0.05", "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "d")]) == 0
    assert " with " not in read_json(tmp_path / "d" / "metrics.json")["label"]


def test_a_label_with_events_alone_reads_at_not_with_at():
    """--at without --set: ", at 7.5 s plant.M = 34", where it used to read ", with at 7.5 s ..."."""
    from l1_pneumatic_cosim.loop.controllers import controller_spec
    spec = controller_spec("pid")
    plain = spec.describe({})
    assert spec.describe({}, events=[(7.5, "plant.M", 34.0)]) == plain + ", at 7.5 s plant.M = 34"
    assert (spec.describe({}, {"plant.M": 25.0, "controller.Kp": 100.0}, [(7.5, "plant.M", 34.0)])
            == plain + ", with plant.M = 25, controller.Kp = 100, at 7.5 s plant.M = 34")


@pytest.mark.slow       # over a second: an end-to-end run
def test_paper_labels_and_header_name_the_overrides(tmp_path, fmu_dir, capsys):
    assert main(["paper", "--stop", "0.2", "--set", "plant.M=25", "--at", "0.1:plant.p_s=6e5", "--no-progress",
                 "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "p")]) == 0
    capsys.readouterr()
    tables = (tmp_path / "p" / "tables.md").read_text()
    assert "simulation with stop=0.2, plant.M=25, at 0.1 s plant.p_s=6e5 beside" in tables
    rows = [line for line in tables.splitlines() if line.startswith("| ")
            and not line.startswith(("| Control", "| ratio"))]
    assert rows and all("with plant.M = 25, at 0.1 s plant.p_s = 6e5" in r for r in rows), rows
    metrics = read_json(tmp_path / "p" / "metrics.json")
    assert all(m["label"].endswith(", with plant.M = 25, at 0.1 s plant.p_s = 6e5")
               for runs in metrics.values() for m in runs.values())


def test_request_round_trip_takes_every_scenario_field(fmu_dir):
    scenario = Scenario(trajectory="0.4pi", perturbation=False, amplitude=0.04, F_amp=150.0, f_F=0.2,
                        stop=3.0, step=2e-3, window=(1.0, 2.0), input_derivatives=False,
                        events=((1.5, "plant.M", 30.0),))
    req = resolve_request("pid", scenario, overrides={"plant.F_c": 20.0}, fmu_dir=fmu_dir, build=False)
    data = json.loads(json.dumps(req.to_dict()))
    assert set(data["scenario"]) == {f.name for f in dataclasses.fields(Scenario)}
    back = request_from_dict(data)
    assert back == req and back.scenario == scenario
    assert scenario_from_dict(dataclasses.asdict(Scenario())) == Scenario()
    with pytest.raises(Exception, match="does not know: colour"):
        scenario_from_dict({**dataclasses.asdict(Scenario()), "colour": "red"})


def test_replay_refuses_what_it_cannot_repeat(tmp_path, fmu_dir, capsys):
    out = tmp_path / "r"
    assert main(["run", "--stop", "0.05", "--fmu-dir", str(fmu_dir), "--out", str(out)]) == 0
    recorded = read_json(out / "metrics.json")
    recorded["request"]["fmus"]["controller"]["guid"] = "{00000000-0000-0000-0000-000000000000}"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(recorded))
    (tmp_path / "none.json").write_text("{}")
    capsys.readouterr()
    for argv, msg in ((["--replay", str(bad)], "the recorded run used {00000000"),
                      (["--replay", str(tmp_path / "none.json")], "records no run request"),
                      (["--replay", str(out / "metrics.json"), "--stop", "1"], "cannot be combined with --stop")):
        assert main(["run", *argv, "--out", str(tmp_path / "x")]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and msg in err, err
    assert not (tmp_path / "x").exists()


def test_figures_and_tables_say_how_they_were_made(tmp_path, fmu_dir):
    # the Model Exchange plant has no bench sensors: exact sensing, with an exact-state preset
    req = resolve_request("l1-v5", Scenario(events=((1.0, "plant.M", 30.0),), sensing="exact"),
                          overrides={"plant.M": "25"}, fmu_dir=fmu_dir, build=False, fmi_version=2,
                          plant_interface="me", me_tolerance=1e-9)
    assert req.settings() == ["sensing=exact", "plant.M=25", "at 1 s plant.M=30", "plant ME (rtol 1e-09)"]
    assert "plant.M=25" in req.subtitle() and project_version() in req.subtitle()
    header = " ".join(req.header())
    assert all(f.guid in header for f in req.fmus) and "Model Exchange" in header
    # the default sensing, bench, is no setting to name
    req = resolve_request("l1", Scenario(events=((1.0, "plant.M", 30.0),)), overrides={"plant.M": "25"},
                          fmu_dir=fmu_dir, build=False, fmi_version=2)
    assert req.settings() == ["plant.M=25", "at 1 s plant.M=30"] and req.scenario.sensing == "bench"


# --- health --------------------------------------------------------------------------------

T = np.arange(0, 10.001, 1e-3)


def test_health_of_a_smooth_run():
    u = 2.0 * np.sin(0.4 * np.pi * T)
    h = health(T, 1e-4 * np.sin(T), u, 10.0, (5.0, 10.0), e_limit=0.05)
    du = np.diff(u[T >= 5.0 - 1e-9])
    assert h["healthy"] and not h["diverged"] and h["saturation_fraction"] == 0.0
    assert h["du_rms"] == pytest.approx(np.sqrt(np.mean(du ** 2)))
    assert h["du_alternation"] < 0.01 and health_note(h) == ""


def test_health_finds_chattering_saturation_and_divergence():
    chatter = 0.5 * np.where(np.arange(T.size) % 2 == 0, 1.0, -1.0)         # reverses every step
    h = health(T, 0 * T, chatter, 10.0, (5.0, 10.0), e_limit=0.05)
    assert not h["healthy"] and h["du_rms"] == pytest.approx(1.0) and 1.0 > CHATTER_DU_RMS
    assert h["du_alternation"] == 1.0 and "chattering" in health_note(h)
    u = np.clip(20 * np.sin(T), -10, 10)                                       # at +-10 V about 2/3 of the time
    h = health(T, 0 * T, u, 10.0, (5.0, 10.0))
    expect = np.mean(np.abs(u[(T >= 5 - 1e-9) & (T <= 10 + 1e-9)]) >= 10.0)
    assert h["saturation_fraction"] == pytest.approx(expect) and expect > SATURATION_LIMIT and not h["healthy"]
    e = np.where(T > 8, np.nan, 0.0)
    h = health(T, e, 0 * T, 10.0, (1.0, 2.0))                                  # NaN outside the window counts too
    assert h["diverged"] and not h["healthy"] and "diverged" in health_note(h)
    assert health(T, 0.06 + 0 * T, 0 * T, 10.0, e_limit=0.05)["diverged"]


def test_an_unhealthy_run_warns_in_one_line(tmp_path, fmu_dir, capsys):
    assert main(["run", "--controller", "l1-paper", "--stop", "1", "--fmu-dir", str(fmu_dir),
                 "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("warning: unhealthy run (l1-paper, 0.2pi): chattering")
    assert read_json(tmp_path / "metrics.json")["health"]["healthy"] is False


# --- bad input before work -----------------------------------------------------------------

def test_a_failed_run_leaves_nothing_behind(tmp_path, fmu_dir, capsys):
    fresh, kept = tmp_path / "fresh", tmp_path / "kept"
    kept.mkdir()
    (kept / "notes.txt").write_text("mine")
    failing = ["run", "--controller", "pid", "--step", "0.0015", "--stop", "0.3", "--fmu-dir", str(fmu_dir)]
    for out in (fresh, kept):
        assert main([*failing, "--out", str(out)]) == 1
    assert "fmi2DoStep returned fmi2Error" in capsys.readouterr().err
    assert not fresh.exists() and sorted(os.listdir(kept)) == ["notes.txt"]
    assert sorted(os.listdir(tmp_path)) == ["kept"]                  # no staging folder left either
    assert main(["run", "--stop", "0.05", "--fmu-dir", str(fmu_dir), "--out", str(kept)]) == 0
    assert sorted(os.listdir(kept)) == ["metrics.json", "notes.txt", "result.csv", "run-0.2pi.png"]
    assert (kept / "notes.txt").read_text() == "mine"


def test_staged_folder_checks_first():
    with pytest.raises(Exception, match="is a file"):
        with StagedFolder(Path(__file__)):
            pass
    with pytest.raises(Exception, match="cannot write the output folder"):
        with StagedFolder("/proc/no/such/folder"):
            pass


def test_output_problems_are_found_before_the_run(tmp_path, fmu_dir, capsys):
    (tmp_path / "file").write_text("")
    readme = tmp_path / "README.md"
    readme.write_text("no block here\n")
    for argv, msg in ((["run", "--out", str(tmp_path / "file")], "is a file"),
                      (["paper", "--out", str(tmp_path / "file")], "is a file"),
                      (["run", "--out", str(tmp_path / "file" / "sub")], f"{tmp_path / 'file'} is a file, not a folder"),
                      (["paper", "--out", str(tmp_path / "file" / "a" / "b")],
                       f"{tmp_path / 'file'} is a file, not a folder"),
                      (["paper", "--out", str(tmp_path / "p"), "--readme", str(readme)], "has no block")):
        assert main([*argv, "--fmu-dir", str(fmu_dir), "--no-build"]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and msg in err, err
    assert not (tmp_path / "p").exists()


def test_a_run_too_large_is_refused_with_its_size(tmp_path, capsys):
    assert main(["run", "--stop", "1e7", "--no-build", "--fmu-dir", str(tmp_path / "none"),
                 "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "too large: 1e+10 steps" in err and "TB" in err
    assert not (tmp_path / "o").exists()
    need = check_size(Scenario(stop=10.0), 20, available=10 ** 9)
    assert need == 10001 * 20 * 24
    with pytest.raises(Exception, match="need about 4.8 MB, 1 MB of memory"):
        check_size(Scenario(stop=10.0), 20, available=10 ** 6)


@pytest.mark.parametrize("args,msg", [
    (["--set", "plant.M=20", "--set", "plant.M=25"], "--set plant.M is given twice (20 and 25)"),
    (["--at", "0.5:plant.M=30", "--at", "0.5:plant.M=34"], "plant.M is set twice at t = 0.5 s (30 and 34)"),
    (["--at", "20:plant.M=30"], "event plant.M at t = 20 s: not a communication point of [0, 15]"),
    (["--at", "0.0005:plant.M=30"], "not a communication point"),
    (["--at", "15:plant.M=30"], "the last communication point has no step after it"),
])
def test_duplicates_are_refused(tmp_path, args, msg, capsys):
    assert main(["run", *args, "--no-build", "--fmu-dir", str(tmp_path), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and msg in err


def test_events_are_normalised_and_checked_once_by_the_scenario():
    """One form for every caller (the CLI's text, the API's lists and ints, the study's cases)."""
    sc = Scenario(stop=2.0, events=[[1, "plant.M", "30"], (0.5, "plant.p_s", 6e5), (1.0 + 1e-12, "plant.F_c", 5)])
    assert sc.events == ((1.0, "plant.M", "30"), (0.5, "plant.p_s", 6e5), (1.0 + 1e-12, "plant.F_c", 5))
    assert sc.event_points() == {1000: [("plant.M", "30"), ("plant.F_c", 5)], 500: [("plant.p_s", 6e5)]}
    assert dataclasses.replace(sc, stop=3.0).events == sc.events
    for events, msg in (([(1.0, "plant.M", 30), (1.0, "plant.M", 31)], "plant.M is set twice at t = 1 s"),
                        ([(1.0, "M", 30)], "is not \"role.name\""), ([(1.0, "plant.M")], "an event is"),
                        ([(float("inf"), "plant.M", 3)], "not a communication point"),
                        ([(2.0, "plant.M", 3)], "no step after it"), ([(-0.001, "plant.M", 3)], "not a communication")):
        with pytest.raises(Exception, match=msg):
            Scenario(stop=2.0, events=events)
    with pytest.raises(Exception, match="not a communication point"):     # replace() checks the new grid
        dataclasses.replace(sc, stop=0.8)


def test_the_same_parameter_at_two_times_is_fine(tmp_path, fmu_dir):
    assert main(["run", "--stop", "0.3", "--at", "0.1:plant.M=30", "--at", "0.2:plant.M=34",
                 "--fmu-dir", str(fmu_dir), "--out", str(tmp_path)]) == 0


# --- the command line loads what it uses ---------------------------------------------------

HEAVY = ("fmpy", "matplotlib", "numpy", "scipy", "lxml", "l1_pneumatic_cosim.study", "l1_pneumatic_cosim.master", "dask")


def _loaded(code: str) -> set[str]:
    proc = subprocess.run([sys.executable, "-c", code + "\nimport sys; print(' '.join(sys.modules))"],
                          capture_output=True, text=True, env=ENV, timeout=60, check=True)
    return set(proc.stdout.split())


def test_importing_cosim_and_its_cli_loads_nothing_heavy():
    loaded = _loaded("import l1_pneumatic_cosim, l1_pneumatic_cosim.cli; l1_pneumatic_cosim.cli.make_parser(['--help'])")
    assert not {m for m in loaded if m.split(".")[0] in HEAVY or m.startswith(HEAVY)}


def test_a_commands_parser_loads_no_fmpy_plotting_or_study():
    loaded = _loaded("import l1_pneumatic_cosim.cli; l1_pneumatic_cosim.cli.make_parser(['run']).parse_args(['run', '--stop', '1'])")
    assert not {m for m in loaded if m.startswith(("fmpy", "matplotlib", "l1_pneumatic_cosim.study", "l1_pneumatic_cosim.master"))}


def test_cosim_loads_its_public_names_on_use():
    import l1_pneumatic_cosim
    assert l1_pneumatic_cosim.__version__ == project_version() != "unknown"
    from l1_pneumatic_cosim import RunResult, Scenario as S, run_closed_loop   # noqa: F401
    assert S is Scenario and set(l1_pneumatic_cosim.__all__) <= set(dir(l1_pneumatic_cosim))
    with pytest.raises(AttributeError):
        l1_pneumatic_cosim.no_such_name


def test_the_top_level_help_lists_each_command_as_its_module_does(capsys):
    sub = next(a for a in make_parser(every_command=True)._actions if a.dest == "command")
    helps = {c.dest: c.help for c in sub._choices_actions}
    assert helps == {name: text for name, (_, _, text) in COMMANDS.items()}
    proc = subprocess.run([sys.executable, "-m", "l1_pneumatic_cosim", "--version"], capture_output=True, text=True, env=ENV)
    assert proc.returncode == 0 and proc.stdout == f"cosim {project_version()}\n"


def test_usage_errors_follow_the_error_policy():
    proc = subprocess.run([sys.executable, "-m", "l1_pneumatic_cosim", "run", "--stop", "x"], capture_output=True, text=True,
                          env=ENV, timeout=60)
    assert proc.returncode == 1 and proc.stderr.count("\n") == 1
    assert proc.stderr.startswith("cosim run: error: argument --stop: not a number: 'x'")
    proc = subprocess.run([sys.executable, "-m", "l1_pneumatic_cosim"], capture_output=True, text=True, env=ENV, timeout=60)
    assert proc.returncode == 1 and proc.stderr.count("\n") == 1 and "COMMAND" in proc.stderr


def test_a_run_reads_each_model_description_once(fmu_dir, monkeypatch):
    """The request reads them; the master and its instances take them from it."""
    import l1_pneumatic_cosim.master.instance as instance
    from l1_pneumatic_cosim.loop import run_closed_loop
    read, real = [], instance.read_model_description
    monkeypatch.setattr(instance, "read_model_description", lambda path, *a, **k: read.append(Path(path).name)
                        or real(path, *a, **k))
    # the Model Exchange plant has no bench sensors: exact sensing, with an exact-state preset
    for controller, sensing, options in (("l1", "bench", {}),
                                         ("l1-v5", "exact", {"plant_interface": "me", "fmi_version": 3})):
        read.clear()
        run_closed_loop(controller, Scenario(stop=0.05, sensing=sensing), fmu_dir=fmu_dir, build=False, **options)
        assert sorted(read) == ["L1FuzzyController.fmu", "PneumaticActuator.fmu"], (options, read)


def test_the_api_docstrings_name_every_column_metric_and_health_key():
    from l1_pneumatic_cosim.loop import CONTROLLERS, RESULT_COLUMNS, RunResult, run_closed_loop
    from l1_pneumatic_cosim.loop.metrics import HEALTH_KEYS, KEYS
    doc = " ".join(RunResult.__doc__.split())
    names = [*RESULT_COLUMNS, *CONTROLLERS["l1"].diagnostics, *CONTROLLERS["pid"].diagnostics, *KEYS, *HEALTH_KEYS]
    missing = [n for n in names if not re.search(rf"(?<![\w.]){re.escape(n)}\b", doc)]
    assert not missing, missing
    for unit in ("(s)", "(m)", "(V)", "(N)", "(Pa)", "(m/s)", "(m/s^2)"):
        assert unit in doc
    assert "RunResult" in run_closed_loop.__doc__ and "record" in run_closed_loop.__doc__
    scenario_doc = " ".join(Scenario.__doc__.split())
    assert all(f.name in scenario_doc for f in dataclasses.fields(Scenario) if f.name not in ("f_F", "F_amp")) \
        and "F_amp tanh(5 sin(2 pi f_F t))" in scenario_doc


def test_paper_checks_its_events_on_its_own_stop_time(tmp_path, monkeypatch):
    """--at 15.5 with --stop 16 is on the run's grid (the default stop, 15 s, would refuse it)."""
    from l1_pneumatic_cosim.report import paper
    seen = {}
    monkeypatch.setattr(paper, "run_paper", lambda out, **k: seen.update(k) or {"results": {}, "files": []})
    (tmp_path / "p").mkdir()
    (tmp_path / "p" / "tables.md").write_text("")          # what cmd_paper prints
    assert main(["paper", "--stop", "16", "--at", "15.5:plant.M=30", "--out", str(tmp_path / "p")]) == 0
    assert seen["base"].events == ((15.5, "plant.M", "30"),) and seen["base"].stop == 16.0
