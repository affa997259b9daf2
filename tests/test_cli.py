"""The command line: run, paper, build on first use, and one-line errors."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from l1_pneumatic_cosim.fmu import build
from l1_pneumatic_cosim.fmu import store as fmu_files
from l1_pneumatic_cosim.cli import main
from l1_pneumatic_cosim.loop.metrics import compute_metrics
from l1_pneumatic_cosim.recording import read_csv, read_json

ROOT = Path(__file__).resolve().parent.parent
METRIC_KEYS = {"mean_abs_e", "min_e", "max_e", "std_e", "max_abs_u", "du_rms", "p_min", "p_max",
               "wall_time_s", "setup_time_s", "steps"}
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow       # over a second: an end-to-end run
def test_run_writes_csv_metrics_and_plot(tmp_path, fmu_dir, capsys):
    out = tmp_path / "run"
    assert main(["run", "--controller", "pid", "--stop", "6", "--out", str(out), "--fmu-dir", str(fmu_dir)]) == 0
    stdout = capsys.readouterr().out
    assert "mean |e|" in stdout and "du_rms" in stdout and "steps/s" in stdout
    header = (out / "result.csv").read_text().splitlines()[0].split(",")
    assert header[:9] == ["time", "y_ref", "y", "y_true", "e", "u", "F_ext", "p_P", "p_N"] and "I" in header
    metrics = read_json(out / "metrics.json")
    assert METRIC_KEYS <= set(metrics)
    assert metrics["steps"] == 6000 and metrics["window_s"] == [5.0, 6.0]
    assert metrics["setup_time_s"] > 0             # measured, not left at its default 0
    assert "set-up time" in stdout
    data = read_csv(out / "result.csv")
    again = compute_metrics(data["time"], data["e"], data["u"], data["p_P"], data["p_N"], (5.0, 6.0))
    for k, v in again.items():
        assert metrics[k] == v, k
    assert (out / "run-0.2pi.png").read_bytes()[:8] == PNG


@pytest.mark.slow       # over a second: an end-to-end run
def test_run_set_parameters(tmp_path, fmu_dir):
    common = ["run", "--controller", "l1", "--stop", "0.5", "--fmu-dir", str(fmu_dir)]
    assert main(common + ["--out", str(tmp_path / "a")]) == 0
    assert main(common + ["--out", str(tmp_path / "b"), "--set", "controller.k_vel=500",
                          "--set", "plant.noise_std=1e-6", "--set", "plant.noise_seed=3",
                          "--no-perturbation"]) == 0
    a, b = read_csv(tmp_path / "a" / "result.csv"), read_csv(tmp_path / "b" / "result.csv")
    assert not np.array_equal(a["y"], b["y"])
    assert np.all(b["F_ext"] == 0) and np.any(a["F_ext"] != 0)


@pytest.mark.parametrize("args,expect", [
    (["--set", "Gamma=1e4"], "bad --set 'Gamma=1e4': expected fmu.variable=value"),
    (["--set", "motor.x=1"], "unknown FMU 'motor'"),
    (["--set", "controller.Gamma2=1"], "controller has no parameter 'Gamma2'; valid: lambda, alpha, K, Gamma"),
    (["--set", "plant.noise_seed=0.5"], "plant.noise_seed is Integer"),
    # a parameter the default (variant 6) ignores: refused, naming the variant and what it uses
    (["--set", "controller.Gamma=1e4"],
     "controller.Gamma: variant 6 (bench_adaptive) does not use Gamma; it uses k_vel instead"),
    (["--controller", "l1-v5", "--set", "controller.Gamma=1e4"],
     "controller.Gamma: variant 5 (gain_adaptive) does not use Gamma; it uses Omega_rate instead"),
    # the default needs bench sensing
    (["--sensing", "exact"], "l1: variant 6 (bench_adaptive) measures what a bench measures and needs bench sensing, "
                             "which --sensing exact takes away; for exact v and a take an exact-state preset, e.g. "
                             "--sensing exact --controller l1-v5"),
    (["--set", "controller.sensing=0"], "needs bench sensing, which --set controller.sensing takes away"),
    (["--controller", "l1-linear", "--set", "controller.theta_rate=3"],
     "controller.theta_rate: variant 4 (linear) does not use theta_rate; the parameters it uses are in docs/model.md"),
    (["--set", "controller.variant=7"], "controller.variant = '7' is not an item: choose from 0 (paper_literal)"),
    (["--step", "0.0015", "--stop", "0.3"], "controller (L1FuzzyController): fmi2DoStep returned fmi2Error at t = 0 s"),
    (["--stop", "0.0105"], "not a whole number of steps"),
])
def test_run_errors_are_one_line(tmp_path, fmu_dir, capsys, args, expect):
    assert main(["run", "--fmu-dir", str(fmu_dir), "--out", str(tmp_path), "--stop", "0.1", *args]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("cosim run: error: ")
    assert expect in err


def test_missing_fmu_is_one_line(tmp_path, capsys):
    assert main(["run", "--no-build", "--fmu-dir", str(tmp_path / "none"), "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "FMU not found" in err and "PneumaticActuator.fmu" in err


@pytest.mark.parametrize("args", [["run", "--controller", "foo"], ["run", "--trajectory", "1pi"],
                                  ["run", "--stop", "-1"], ["paper", "--stop", "x"],
                                  ["run", "--typo", "1"], ["sweep", "--typo"]])
def test_bad_choices_are_one_line_errors_with_exit_code_1(args, capsys):
    """Bad values and unknown options alike are named by their command: "cosim run: error: ..."."""
    with pytest.raises(SystemExit) as info:
        main(args)
    assert info.value.code == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"cosim {args[0]}: error: ") and "--help" in err



@pytest.mark.parametrize("args, stray", [(["--bogus"], "--bogus"), (["--typo", "run"], "--typo"),
                                         (["-x", "--vers"], "-x")])
def test_an_unknown_option_before_the_command_is_named(args, stray, capsys):
    """argparse would say that COMMAND is missing, and not which option it did not know."""
    with pytest.raises(SystemExit) as info:
        main(args)
    assert info.value.code == 1
    assert capsys.readouterr().err == f"cosim: error: unrecognized arguments: {stray} (see cosim --help)\n"


@pytest.mark.parametrize("args", [["--vers"], ["--version"]])
def test_the_version_option_and_its_prefix_still_work(args, capsys):
    with pytest.raises(SystemExit) as info:
        main(args)
    assert info.value.code == 0 and capsys.readouterr().out.startswith("cosim ")

@pytest.mark.slow       # over a second: an end-to-end run
def test_entry_point_prints_no_traceback(tmp_path, fmu_dir):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run([sys.executable, "-m", "l1_pneumatic_cosim", "run", "--controller", "pid", "--stop", "0.3",
                           "--step", "0.0015", "--fmu-dir", str(fmu_dir), "--out", str(tmp_path)],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120)
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1
    assert "controller (PIDController): fmi2DoStep returned fmi2Error at t = 0 s" in proc.stderr


@pytest.mark.slow       # over a second: an end-to-end run
def test_paper_tables_and_figures(tmp_path, fmu_dir, capsys):
    out = tmp_path / "paper"
    assert main(["paper", "--stop", "5.5", "--out", str(out), "--fmu-dir", str(fmu_dir)]) == 0
    tables = (out / "tables.md").read_text()
    assert "Table 1." in tables and "Table 2." in tables and "[5 s, 5.5 s]" in tables
    rows = ("| L1 default: variant 6 (linear law, its model gain adapted from bench signals; dither 0.05 V, k_vel 720, "
            "k_hf 0.38, hunting floor 40) |",
            "| l1-bench: fixed linear law (variant 4, lambda 12, K_pc 4, z_D 20) on the observer (obs_w0 100, input gain "
            "Omega_n 40, stiffness obs_k 1262); adaptive parts off |",
            "| L1 variant 5 (the former exact-state default: input-gain estimate normalising the loop gain), Omega_rate 1, "
            "lambda 2.5, K_pc 15 |",
            "| L1 variant 5 with Omega_rate = 0: every estimate fixed at its start (its fixed twin) |",
            "| L1 variant 3 (a former default: in effect a fixed linear law on s, + beta), Gamma 100 |",
            "| l1-linear: fixed linear twin (variant 4, K_pc 15, z_D 20, beta) |",
            "| paper-literal L1 law (variant 0, K 65), Gamma 3162.28 (its best) (unhealthy) |",   # it chatters
            "| paper-literal L1 law (variant 0, K 65), Gamma 100 (variant 3's) (unhealthy) |",
            "| PID (Kp 250, Ki 40, Kd 15) |", "| PI (Kp 250, Ki 50) |", "| ratio L1 default / PID")
    for row in rows:
        assert tables.count(row) == (2 if "ratio" in row else 4), row   # the error table + the effort table
    for paper_value in ("4.187e-04", "3.400e-03", "7.224e-04", "5.700e-03", "5.900e-03", "(-1.15e-02, 1.22e-02)"):
        assert paper_value in tables
    for name in ("fig03_error_force", "fig04_position", "fig05_control", "fig06_s_prediction",
                 "fig07_pressure_N", "fig08_pressure_P", "fig09_omega_hat", "fig10_theta_norm"):
        assert (out / f"{name}_0.4pi.png").read_bytes()[:8] == PNG, name
    for name in ("compare_0.2pi", "compare_0.4pi"):
        assert (out / f"{name}.png").read_bytes()[:8] == PNG, name
    metrics = read_json(out / "metrics.json")
    assert set(metrics) == {"0.2pi", "0.4pi"} and set(metrics["0.4pi"]) == {
        "l1", "l1-bench", "l1-v5", "l1-gamma0", "l1-v3", "l1-linear", "l1-paper", "l1-paper-fmu-gamma", "pid", "pi"}
    assert METRIC_KEYS <= set(metrics["0.2pi"]["l1"])
    # the default, l1-bench and the PIDs on the run's sensing (bench by default), the exact-state presets on exact
    assert {k: v["sensing"] for k, v in metrics["0.4pi"].items()} == {
        **dict.fromkeys(("l1", "l1-bench", "pid", "pi"), "bench"),
        **dict.fromkeys(("l1-v5", "l1-gamma0", "l1-v3", "l1-linear", "l1-paper", "l1-paper-fmu-gamma"), "exact")}
    assert tables.count("Unhealthy runs") == 2 and tables.count("chattering (du_rms") == 4
    assert " (unhealthy)" not in tables.replace("paper-literal L1 law (variant 0, K 65), Gamma 3162.28 (its best) "
                                                "(unhealthy)", "").replace(
        "paper-literal L1 law (variant 0, K 65), Gamma 100 (variant 3's) (unhealthy)", "")
    captured = capsys.readouterr()
    assert "Table 1." in captured.out
    assert "warning: 4 of 20 runs unhealthy" in captured.err

@pytest.mark.slow       # compiles the FMUs
def test_build_on_first_use_and_when_stale(tmp_path, monkeypatch, capsys):
    """The README's fresh-clone path: run builds the missing FMUs into the cache folder."""
    cache = tmp_path / "cache"
    monkeypatch.setenv("COSIM_FMU_DIR", str(cache))
    assert fmu_files.default_fmu_dir() == cache
    assert main(["run", "--controller", "pid", "--stop", "0.05", "--out", str(tmp_path / "r")]) == 0
    assert f"building PIDController.fmu into {cache} ..." in capsys.readouterr().err
    pid = cache / "PIDController.fmu"
    assert pid.is_file() and (cache / "PneumaticActuator.fmu").is_file()
    assert not (cache / "L1FuzzyController.fmu").exists()     # only what the run needs
    stamp = pid.stat().st_mtime_ns
    fmu_files.ensure_fmus(["PIDController"])                    # up to date: untouched
    assert pid.stat().st_mtime_ns == stamp
    built_from = build.digest_path(pid)                          # built from other sources
    assert built_from.read_text().strip() == build.sources_digest("PIDController")
    built_from.write_text("0" * 64 + "\n")
    os.utime(pid, (1_000_000, 1_000_000))
    fmu_files.ensure_fmus(["PIDController"])
    assert pid.stat().st_mtime > 1_000_000 and built_from.read_text().strip() == build.sources_digest("PIDController")
    said = []                                                   # FMI 3.0: the folder it is built into
    fmu_files.ensure_fmus(["PIDController"], log=said.append, fmi_version=3)
    assert f"building PIDController.fmu into {cache / 'fmi3'} ..." in said and (cache / "fmi3" / "PIDController.fmu").is_file()


def test_own_fmus_older_than_the_sources_run_as_they_are_without_a_compiler(tmp_path, fmu_dir, monkeypatch, capsys):
    """FMUs of one's own build beside a wheel install, whose sources pip stamped later: with no C
    compiler to rebuild them, a run uses them as they are and says so once; nothing is built or
    written (no lock file, no generated header)."""
    folder = tmp_path / "mine"
    folder.mkdir()
    for name in ("PneumaticActuator", "PIDController"):
        (folder / f"{name}.fmu").write_bytes((fmu_dir / f"{name}.fmu").read_bytes())
        os.utime(folder / f"{name}.fmu", (1_000_000, 1_000_000))          # older than every source
    monkeypatch.setenv("CC", "no-such-compiler-here")
    build = fmu_files._fmu_build()
    monkeypatch.setattr(build, "build_fmu", lambda *a, **k: pytest.fail("built without a compiler"))
    assert main(["run", "--controller", "pid", "--stop", "0.02", "--fmu-dir", str(folder),
                 "--out", str(tmp_path / "r")]) == 0
    err = capsys.readouterr().err
    assert err.count("not built from the sources in") == 1 and "used as they are" in err and "--no-build" in err, err
    assert sorted(p.name for p in folder.iterdir()) == ["PIDController.fmu", "PneumaticActuator.fmu"]
    os.remove(folder / "PIDController.fmu")                                # a missing one cannot be used
    assert main(["run", "--controller", "pid", "--stop", "0.02", "--fmu-dir", str(folder),
                 "--out", str(tmp_path / "r2")]) == 1
    err = capsys.readouterr().err
    assert "FMU not found" in err and "PIDController.fmu" in err and "no C compiler" in err, err


def test_default_cache_folder(monkeypatch, tmp_path):
    monkeypatch.delenv("COSIM_FMU_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert fmu_files.default_fmu_dir() == tmp_path / "l1-pneumatic-cosim" / "fmus"
    assert fmu_files.default_fmu_dir("/x/y") == Path("/x/y")


@pytest.mark.slow       # compiles the FMUs
def test_build_command_still_works(tmp_path, capsys):
    assert main(["build", "--fmu-dir", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.glob("*.fmu")) == [
        "L1FuzzyController.fmu", "PIDController.fmu", "PneumaticActuator.fmu"]


@pytest.mark.slow       # validates six FMUs
def test_every_command_uses_the_one_fmu_folder(tmp_path, monkeypatch, fmu_dir, capsys):
    """After `paper` (which builds into the FMU folder), `validate` with no arguments checks the
    FMUs that paper used; `ssp` finds them there too."""
    folder = tmp_path / "fmus"
    for fmu in fmu_dir.glob("**/*.fmu"):             # FMI 2.0, and FMI 3.0 in fmi3/
        target = folder / fmu.relative_to(fmu_dir)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(fmu.read_bytes())
    monkeypatch.setenv("COSIM_FMU_DIR", str(folder))
    assert main(["paper", "--stop", "0.05", "--out", str(tmp_path / "paper"), "--no-progress", "--no-build"]) == 0
    capsys.readouterr()
    assert main(["validate", "--no-build", "--no-compile"]) == 0
    out = capsys.readouterr().out
    assert out.count(str(folder)) >= 6 and "6 of 6 FMUs passed" in out
    assert main(["ssp", "--out", str(tmp_path / "ssp"), "--no-build"]) == 0


@pytest.mark.slow       # over a second: an end-to-end run
def test_the_commands_of_the_controller_issue(tmp_path, fmu_dir, capsys):
    """run --controller l1-linear, --set plant.F_c=100, --at 0.3:plant.M=34, --no-input-derivatives."""
    common = ["--stop", "0.5", "--fmu-dir", str(fmu_dir), "--no-build"]
    assert main(["run", "--controller", "l1-linear", *common, "--out", str(tmp_path / "a")]) == 0
    assert "l1-linear: fixed linear twin (variant 4" in capsys.readouterr().out
    assert main(["run", "--set", "plant.F_c=100", "--set", "plant.F_s=150", *common, "--out", str(tmp_path / "b")]) == 0
    assert main(["run", "--at", "0.3:plant.M=34", *common, "--out", str(tmp_path / "c")]) == 0
    assert main(["run", "--no-input-derivatives", *common, "--out", str(tmp_path / "d")]) == 0
    capsys.readouterr()
    runs = {k: read_csv(tmp_path / k / "result.csv") for k in "bcd"}
    base_args = ["run", *common, "--out", str(tmp_path / "base")]
    assert main(base_args) == 0
    base = read_csv(tmp_path / "base" / "result.csv")
    assert not np.array_equal(runs["b"]["y"], base["y"])                       # friction acts
    assert np.array_equal(runs["c"]["y"][:301], base["y"][:301])                # the change from t = 0.3 s on
    assert not np.array_equal(runs["c"]["y"][301:], base["y"][301:])
    assert not np.array_equal(runs["d"]["y"], base["y"])                        # the held force differs
    for bad, msg in ((["--at", "0.3:plant.S=1"], "not tunable"), (["--at", "x:plant.M=3"], "bad --at")):
        assert main(["run", *bad, *common, "--out", str(tmp_path / "e")]) == 1
        assert msg in capsys.readouterr().err


@pytest.mark.parametrize("args,msg", [
    (["--out", "FILE"], "output folder FILE is a file"),
    (["--readme", "NOBLOCK"], "has no block <!-- bench-rows"),
    (["--docs", "--out", "x"], "not allowed with argument"),
    (["--workers", "0"], "--workers: must be at least 1"),
    (["--grid", "g"], "ambiguous option: --grid"),    # the grid's folder is --grid-dir; --grid is sweep's axis
])
def test_study_refuses_bad_options_before_any_run(tmp_path, fmu_dir, monkeypatch, capsys, args, msg):
    from l1_pneumatic_cosim.study import tracking
    monkeypatch.chdir(tmp_path)
    (tmp_path / "FILE").write_text("")
    (tmp_path / "NOBLOCK").write_text("no block\n")
    monkeypatch.setattr(tracking, "run_study", lambda *a, **k: pytest.fail("the study ran"))
    try:
        code = main(["study", "--fmu-dir", str(fmu_dir), "--no-build", *args])
    except SystemExit as e:              # a usage error: the parser exits
        code = e.code
    assert code == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and msg in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["FILE", "NOBLOCK"]     # nothing created


@pytest.mark.parametrize("argv,msg", [
    (["build", "--fmu-dir", "FILE"], "output folder FILE is a file"),
    (["build", "--fmu-dir", "FILE/fmus"], "output folder FILE/fmus: FILE is a file, not a folder"),
    (["bench", "--out", "FILE", "--no-omsimulator"], "output folder FILE is a file"),
    (["bench", "--out", "new", "--readme", "NOBLOCK", "--no-omsimulator"], "has no block <!-- bench"),
])
def test_build_and_bench_check_their_outputs_before_the_work(tmp_path, monkeypatch, capsys, argv, msg):
    from l1_pneumatic_cosim.fmu import build as fmu_build
    from l1_pneumatic_cosim.tools import bench
    monkeypatch.chdir(tmp_path)
    (tmp_path / "FILE").write_text("")
    (tmp_path / "NOBLOCK").write_text("no block\n")
    monkeypatch.setattr(fmu_build, "build_all", lambda *a, **k: pytest.fail("the build ran"))
    monkeypatch.setattr(bench, "run_bench", lambda *a, **k: pytest.fail("the benchmark ran"))
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and msg in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["FILE", "NOBLOCK"]


def test_an_os_error_is_one_plain_line(tmp_path, fmu_dir, capsys, monkeypatch):
    from l1_pneumatic_cosim.exchange import ssp
    taken = tmp_path / "F"

    def build_ssp(*args, **kwargs):       # an OSError deep in a command's work
        raise FileExistsError(17, "File exists", str(taken))
    monkeypatch.setattr(ssp, "build_ssp", build_ssp)
    assert main(["ssp", "--out", str(tmp_path / "out"), "--fmu-dir", str(fmu_dir), "--no-build"]) == 1
    err = capsys.readouterr().err
    assert err == f"cosim ssp: error: {taken}: File exists\n", err
    assert not (tmp_path / "out").exists()          # the staged output is gone with the failure


def test_the_study_writes_its_report_and_figures_all_at_once(tmp_path, fmu_dir, monkeypatch, capsys):
    from l1_pneumatic_cosim.study import tracking
    monkeypatch.chdir(tmp_path)

    def study(fmu, doc, grid, workers=2, readme=None, fail=False, **options):
        (doc.parent / "tracking-study-gamma.png").write_bytes(b"png")
        if fail:
            raise ValueError("a run failed")
        doc.write_text("report")
    monkeypatch.setattr(tracking, "run_study", lambda *a, **k: study(*a, **k, fail=True))
    assert main(["study", "--out", "s", "--fmu-dir", str(fmu_dir), "--no-build"]) == 1
    assert not (tmp_path / "s").exists()                       # nothing half-written
    monkeypatch.setattr(tracking, "run_study", study)
    assert main(["study", "--out", "s", "--fmu-dir", str(fmu_dir), "--no-build"]) == 0
    assert sorted(p.name for p in (tmp_path / "s").iterdir()) == ["tracking-study-gamma.png", "tracking-study.md"]
    capsys.readouterr()


def test_no_progress_bar_where_stderr_is_no_terminal(capsys):
    """A log file or CI gets no carriage-return bar spliced into its lines (capsys's stderr is no
    terminal): paper's bar and the sweep's; --no-progress is for a terminal."""
    from l1_pneumatic_cosim.report.paper import _run_all
    from l1_pneumatic_cosim.sweep.parallel import _Bar
    assert _run_all({}, progress=True) == {}
    bar = _Bar(3, True, "sweep")
    bar.update(3)
    bar.close()
    err = capsys.readouterr().err
    assert "\r" not in err and "step" not in err and "run" not in err, err
