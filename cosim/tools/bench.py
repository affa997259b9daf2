"""The benchmark: `python -m l1_pneumatic_cosim bench [--out DIR]` -> DIR/bench.json (and a printed table).

One closed loop, plant + the default L1 controller (the preset "l1": variant 6, bench-adaptive)
on the default sensing (bench: the plant's sensors quantise y to 1 um and add 200 Pa rms to the
pressures, the controller takes y, p_P, p_N and estimates v and a itself; docs/model.md section 4:
0.2 pi, perturbation on, 15 s at 1 ms = 15 000 steps), run by

  master_s         our master (l1_pneumatic_cosim.master.CoSimulation, its default kernel: the C stepping
                   kernel when it builds), the stepping loop only (RunInfo.wall_time_s);
                   master_total_s: the whole run() (unzip, load, instantiate, initialise, loop,
                   free); master_python_s: the loop with the pure-Python reference kernel;
  master_me_s      master_s with the plant as Model Exchange, integrated by the master
                   (l1_pneumatic_cosim.master.model_exchange, rel_tol 1e-10), against master_s: the cost of the
                   Model Exchange path (target: within 5x), and its max |y_ME - y_CS|;
  c_loop_s         cosim/tools/bench_loop.c, a minimal C program dlopen-ing the two FMU
                   binaries and making the same fmi2 calls (signals computed in C): the physical
                   limit of this co-simulation on this machine (its stepping loop);
  fmpy_loop_s      the same loop written naively with fmpy's FMU2Slave (getReal / setReal with
                   lists, per call), the baseline a user would write (its stepping loop);
  omsimulator_s    the same system in OMSimulator (l1_pneumatic_cosim.tools.omsimulator.simulate_closed_loop on
                   the .ssp of l1_pneumatic_cosim.exchange.ssp): the whole call, as OMSimulator has no separate
                   loop timing; omsimulator_loop_s estimates its loop by subtracting the median
                   of a 10-step run. The pip package `omsimulator` when importable, else the
                   build of the vendored sources (omsimulator_source: "pypi" / "vendored").
                   Skipped, with the reason in omsimulator_skipped, when there is neither and
                   no build can be made.
  master_l1_bench_s, c_loop_l1_bench_s
                   master_s and c_loop_s of the same loop with l1-bench (variant 4's fixed law
                   on the same bench sensing): the yardstick of the default's cost per step
                   (step_us, l1_bench_step_us; target: the default's step within 1.2x of
                   l1-bench's, what the gain estimator and its dither add).

Model Exchange has no sensor model (its outputs are the states): the Model Exchange run and the
Co-Simulation run its y is compared with have the plant's sensors off (y exact, no pressure noise),
the controller as in the benchmark.

All measurements are interleaved round by round in this one process (the C program is a
child process timing itself), and every figure is the median over the rounds (default 7), so
the ratios are meaningful on a noisy machine; the default and l1-bench take turns at going first
(in the master and in the C loop), so an order effect weighs on both alike. Before the timings,
the peak RSS growth of a run and the RSS growth over repeated runs are measured (resource.getrusage, VmRSS and VmHWM of
/proc/self/status, tracemalloc). After them, the trajectories are cross-checked: the C kernel against the Python
kernel and the fmpy loop (bit for bit), the C program against the master (the default L1,
l1-bench and PID: the same signal values and calls, bit for bit), and OMSimulator against the
master.
"""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from statistics import median

import numpy as np

from l1_pneumatic_cosim.argtypes import positive_float, positive_int
from l1_pneumatic_cosim.fmu import store as fmu_files
from l1_pneumatic_cosim.loop import CONTROLLERS, PLANT, Scenario, closed_loop
from l1_pneumatic_cosim.loop.metrics import compute_metrics
from l1_pneumatic_cosim.loop.sensing import sensing as sensing_of
from l1_pneumatic_cosim.master import CoSimulation
from l1_pneumatic_cosim.master import kernel as ckernel
from l1_pneumatic_cosim.recording import check_block, check_writable, replace_block, write_text
from l1_pneumatic_cosim.tools import scaling
from l1_pneumatic_cosim.tools.bench_loops import (CONTROLLER, BenchError, CLoop, FmpyLoop, LoopLayout, OMSimulatorLoop,
                                                  master_run, ssp_bindings)
from l1_pneumatic_cosim.tools.memory import measure_memory

#: the yardstick of the default's cost per step: variant 4's fixed law on the same bench sensing
BASELINE = "l1-bench"
DEFAULT_REPEATS = 7
TARGETS = {"master_over_c_loop_max": 3.0, "real_time_factor_min": 100.0, "rss_growth_per_run_mb_max": 10.0,
           "me_over_master_max": 5.0, "me_y_diff_max_m": 1e-7, "default_over_l1_bench_max": 1.2}
ME_TOLERANCE = 1e-10      # the master's default for a Model Exchange plant
#: the loops whose medians enter a ratio target, and the spread of their rounds (slowest / fastest)
#: above which the report says the machine was busy: a ratio near its target may then read either way
RATIO_LOOPS = ("master_s", "master_l1_bench_s", "master_fmi3_s", "master_me_s", "c_loop_s", "c_loop_l1_bench_s")
QUIET_SPREAD_MAX = 1.3


def _median(xs) -> float:
    return float(median(xs))


def round_spread(samples: dict) -> dict[str, float]:
    """Slowest over fastest round of each timed loop of RATIO_LOOPS that has samples (1: all alike)."""
    return {k: max(samples[k]) / min(samples[k]) for k in RATIO_LOOPS if samples.get(k) and min(samples[k]) > 0}


def noise_note(result: dict) -> str | None:
    """One line when a loop's rounds spread wider than QUIET_SPREAD_MAX (the machine was busy), else None."""
    spread = result.get("round_spread") or {}
    if not spread or max(spread.values()) <= QUIET_SPREAD_MAX:
        return None
    worst = max(spread, key=spread.get)
    times = result["samples"][worst]
    return (f"noise: the rounds of {worst} range {min(times) * 1e3:.1f}-{max(times) * 1e3:.1f} ms "
            f"(x{spread[worst]:.2f}, above x{QUIET_SPREAD_MAX:g}): the machine was busy, so a ratio near its target "
            "may read either way; rerun when it is idle or with more --repeats")


def _max_abs_diff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) if len(a) else 0.0


def _same(a: np.ndarray, b: np.ndarray, names) -> bool:
    return all(np.array_equal(a[n], b[n]) for n in names)


def _record_metrics(rec: np.ndarray, window) -> dict:
    """The loop's metrics from a record with the master's column names."""
    return compute_metrics(rec["time"], rec["y_ref"] - rec["plant.y"], rec["controller.u"], rec["plant.p_P"],
                           rec["plant.p_N"], window)


def _metric_diffs(m1: dict, m2: dict) -> dict:
    return {k: abs(m1[k] - m2[k]) / max(abs(m1[k]), 1e-300) for k in m1}


#: the timed samples, in the order of the report's "samples" (every round appends to each)
SAMPLE_KEYS = ("master_s", "master_total_s", "master_python_s", "c_loop_s", "fmpy_loop_s",
               "omsimulator_s", "omsimulator_setup_s", "master_fmi3_s", "master_me_s",
               "master_l1_bench_s", "c_loop_l1_bench_s")
C_LOOP_REPETITIONS = 3        # per round: the C program is quick, its timing noisy
#: the verification key of the baseline's C loop check
BASELINE_CHECK = f"c_loop_{BASELINE.replace('-', '_')}"


@dataclass(frozen=True)
class _Runs:
    """Factories of the master's runs: every run gets a fresh CoSimulation."""
    spec: object                      # CONTROLLERS[CONTROLLER]
    scenario: Scenario
    paths: dict                       # FMI 2.0 FMUs by name
    paths3: dict                      # FMI 3.0 FMUs by name
    no_sensors: dict                  # the plant's sensor parameters, all off

    @property
    def folder(self) -> Path:
        return self.paths[fmu_files.PLANT].parent

    def preset(self, key: str = CONTROLLER) -> CoSimulation:
        s = CONTROLLERS[key]
        return closed_loop(s, self.scenario, self.paths[fmu_files.PLANT], self.paths[s.model])

    def baseline(self) -> CoSimulation:
        return self.preset(BASELINE)

    def fmi3(self) -> CoSimulation:
        return closed_loop(self.spec, self.scenario, self.paths3[fmu_files.PLANT], self.paths3[self.spec.model])

    def model_exchange(self) -> CoSimulation:
        return closed_loop(self.spec, self.scenario, self.paths[fmu_files.PLANT], self.paths[self.spec.model],
                           self.no_sensors, plant_me_tolerance=ME_TOLERANCE)

    def cs_without_sensors(self) -> CoSimulation:
        return closed_loop(self.spec, self.scenario, self.paths[fmu_files.PLANT], self.paths[self.spec.model],
                           self.no_sensors)


def _prepare_runs(stop: float | None, fmu_dir, build: bool, log) -> _Runs:
    """The scenario and the FMUs (built when missing) of every run."""
    spec = CONTROLLERS[CONTROLLER]
    # every contender makes the same calls: F_ext held over the step (the C loop, the fmpy loop
    # and OMSimulator pass no input derivatives); the default sensing (bench)
    scenario = Scenario(input_derivatives=False, **({"stop": stop} if stop else {}))
    paths = fmu_files.ensure_fmus([fmu_files.PLANT, spec.model, fmu_files.PID], fmu_dir, build=build, log=log)
    paths3 = fmu_files.ensure_fmus([fmu_files.PLANT, spec.model], fmu_dir, build=build, log=log, fmi_version=3)
    # Model Exchange has no sensor model: its run, and the Co-Simulation run its y is compared
    # with, have the plant's sensors off
    no_sensors = {f"{PLANT}.{k}": 0.0 for k in sensing_of(scenario.sensing).plant}
    return _Runs(spec, scenario, paths, paths3, no_sensors)


def _variant(layout: LoopLayout, spec) -> object:
    return {**layout.desc["controller"].defaults(), **spec.parameters}.get("variant")


@dataclass(frozen=True)
class _Contenders:
    """The loops timed against the master."""
    c_loop: CLoop
    c_loop_base: CLoop                # the same with BASELINE
    fmpy_loop: FmpyLoop
    oms: OMSimulatorLoop | None       # None: disabled
    oms_skipped: str | None           # why OMSimulator does not run (None: it runs)

    @property
    def oms_running(self) -> OMSimulatorLoop | None:
        return None if self.oms_skipped else self.oms


def _set_up_contenders(runs: _Runs, sim: CoSimulation, layout: LoopLayout, baseline: CoSimulation, tmp: Path,
                       omsimulator: bool, omsimulator_build: bool, log) -> _Contenders:
    c_loop = CLoop(sim, layout, runs.scenario, tmp)
    c_loop_base = CLoop(baseline, LoopLayout(baseline), runs.scenario, tmp / BASELINE)
    fmpy_loop = FmpyLoop(sim, layout, runs.scenario, tmp)
    bindings = ssp_bindings(sim.parameters, {role: d.defaults() for role, d in layout.desc.items()})
    oms = OMSimulatorLoop(runs.folder, runs.scenario, tmp, build=omsimulator_build, log=log,
                          bindings=bindings) if omsimulator else None
    oms_skipped = oms.skipped if oms is not None else "disabled (--no-omsimulator)"
    if oms_skipped:
        log(f"OMSimulator skipped: {oms_skipped}")
    return _Contenders(c_loop, c_loop_base, fmpy_loop, oms, oms_skipped)


def _warm_up(runs: _Runs, contenders: _Contenders) -> None:
    """One untimed run of every contender: page cache, kernel build, lazy imports."""
    master_run(runs.preset, "auto")
    master_run(runs.preset, "python")
    master_run(runs.model_exchange, "auto")
    master_run(runs.baseline, "auto")
    contenders.c_loop.run(1)
    contenders.c_loop_base.run(1)
    contenders.fmpy_loop.run()
    if contenders.oms_running is not None:
        contenders.oms_running.run()


def _in_turn(pair: tuple, r: int) -> tuple:
    """The pair in round r's order: the default first in even rounds, BASELINE first in odd ones, so
    that what runs just before a contender (the last round's loops) weighs on both alike."""
    return pair if r % 2 == 0 else pair[::-1]


def _time_round(runs: _Runs, contenders: _Contenders, samples: dict[str, list[float]], kernels: set[str],
                r: int) -> None:
    """Round r: every contender once (the C loops C_LOOP_REPETITIONS times), appended to samples."""
    def default() -> None:
        loop, total, _, used = master_run(runs.preset, "auto")
        kernels.add(used)
        samples["master_s"].append(loop)
        samples["master_total_s"].append(total)

    def baseline() -> None:
        samples["master_l1_bench_s"].append(master_run(runs.baseline, "auto")[0])
    for timed in _in_turn((default, baseline), r):
        timed()
    for key, sim_factory, kernel in (("master_python_s", runs.preset, "python"),
                                     ("master_fmi3_s", runs.fmi3, "auto"),
                                     ("master_me_s", runs.model_exchange, "auto")):
        samples[key].append(master_run(sim_factory, kernel)[0])
    for key, loop in _in_turn((("c_loop_s", contenders.c_loop), ("c_loop_l1_bench_s", contenders.c_loop_base)), r):
        samples[key] += loop.run(C_LOOP_REPETITIONS)[0]
    samples["fmpy_loop_s"].append(contenders.fmpy_loop.run()[0])
    oms = contenders.oms_running
    if oms is not None:
        samples["omsimulator_s"].append(oms.run()[0])
        samples["omsimulator_setup_s"].append(oms.run(stop=10 * runs.scenario.step)[0])


def _round_line(r: int, repeats: int, samples: dict[str, list[float]], with_oms: bool) -> str:
    last = {k: v[-1] for k, v in samples.items() if v}
    return (f"  round {r + 1}/{repeats}: master {last['master_s'] * 1e3:.1f} ms ({BASELINE} "
            f"{last['master_l1_bench_s'] * 1e3:.1f} ms), C loop {last['c_loop_s'] * 1e3:.1f} ms "
            f"({BASELINE} {last['c_loop_l1_bench_s'] * 1e3:.1f} ms), fmpy {last['fmpy_loop_s'] * 1e3:.0f} ms"
            + (f", OMSimulator {last['omsimulator_s'] * 1e3:.0f} ms" if with_oms else ""))


def _time_rounds(runs: _Runs, contenders: _Contenders, repeats: int, log) -> tuple[dict[str, list[float]], set[str]]:
    """The interleaved rounds: (samples by SAMPLE_KEYS, the kernels the master ran)."""
    samples: dict[str, list[float]] = {k: [] for k in SAMPLE_KEYS}
    kernels: set[str] = set()
    for r in range(repeats):
        _time_round(runs, contenders, samples, kernels, r)
        log(_round_line(r, repeats, samples, contenders.oms_running is not None))
    return samples, kernels


def _c_loop_vs_master(loop: CLoop, master: np.ndarray, window) -> dict:
    """The C program against the master's record: the same signal values and calls, so identical, bit for bit."""
    cols = [c for c in loop.columns if c in master.dtype.names]
    _, cl = loop.run(1, record=True)
    return {"identical_with_master_signals": _same(cl, master, cols) and cols == loop.columns,
            "metrics_identical_with_master_signals": _record_metrics(cl, window) == _record_metrics(master, window)}


def _omsimulator_vs_master(oms: OMSimulatorLoop, master: np.ndarray, window) -> dict:
    _, od = oms.run()
    return {"y_max_abs_diff": _max_abs_diff(od["plant.y"], master["plant.y"]),
            "u_max_abs_diff": _max_abs_diff(od["controller.u"], master["controller.u"]),
            "metrics_max_rel_diff": max(_metric_diffs(_record_metrics(master, window),
                                                      _record_metrics(od, window)).values())}


def _verify(runs: _Runs, contenders: _Contenders, tmp: Path) -> dict:
    """Cross-checks of the trajectories (not timed): the C kernel against the Python kernel and the
    fmpy loop, the C program against the master (default, BASELINE, PID), OMSimulator against the master."""
    window = runs.scenario.metric_window()
    c_res = master_run(runs.preset, "c" if _c_kernel_ok() else "python")[2]
    py_res = master_run(runs.preset, "python")[2]
    out: dict = {"c_kernel_identical_to_python": _same(c_res, py_res, list(py_res.dtype.names))}
    _, fm = contenders.fmpy_loop.run()
    out["fmpy_loop_identical_to_master"] = _same(fm, py_res, fm.dtype.names)
    out["c_loop_l1"] = _c_loop_vs_master(contenders.c_loop, py_res, window)
    out[BASELINE_CHECK] = _c_loop_vs_master(contenders.c_loop_base, master_run(runs.baseline, "python")[2], window)
    pid = runs.preset("pid")
    pid_loop = CLoop(pid, LoopLayout(pid), runs.scenario, tmp / "pid")
    out["c_loop_pid"] = _c_loop_vs_master(pid_loop, pid.run(), window)
    if contenders.oms_running is not None:
        out["omsimulator_l1"] = _omsimulator_vs_master(contenders.oms_running, py_res, window)
    return out


def _model_exchange_y_diff(runs: _Runs) -> float:
    """max |y_ME - y_CS|, both with the plant's sensors off."""
    y_me, y_cs = (master_run(f, "auto")[2]["plant.y"] for f in (runs.model_exchange, runs.cs_without_sensors))
    return _max_abs_diff(y_me, y_cs)


def _c_kernel_ok() -> bool:
    try:
        ckernel.load()
        return True
    except ckernel.KernelUnavailable:
        return False


def _description(scenario: Scenario, variant, n: int, repeats: int) -> dict:
    sim_seconds = scenario.stop - scenario.start
    return {
        "benchmark": f"closed loop plant + {CONTROLLER} controller (variant {variant}) on {scenario.sensing} sensing "
                     f"(F_ext held), {scenario.trajectory}, perturbation "
                     f"{'on' if scenario.perturbation else 'off'}, {sim_seconds:g} s at {scenario.step:g} s",
        "controller": CONTROLLER,
        "variant": variant,
        "sensing": scenario.sensing,
        "baseline": BASELINE,
        "steps": n,
        "simulated_s": sim_seconds,
        "repeats": repeats,
    }


def _loop_times(fig: dict, kernels: set[str], contenders: _Contenders, oms_loop: float | None) -> dict:
    oms = contenders.oms_running
    return {
        "master_s": fig["master_s"],
        "master_kernel": "/".join(sorted(kernels)),
        "master_total_s": fig["master_total_s"],
        "master_python_s": fig["master_python_s"],
        "c_loop_s": fig["c_loop_s"],
        "fmpy_loop_s": fig["fmpy_loop_s"],
        "omsimulator_s": fig["omsimulator_s"],
        "omsimulator_loop_s": oms_loop,
        "omsimulator_skipped": contenders.oms_skipped,
        "omsimulator_version": oms.version if oms is not None else None,
        "omsimulator_source": oms.source if oms is not None else None,
        "master_l1_bench_s": fig["master_l1_bench_s"],
        "c_loop_l1_bench_s": fig["c_loop_l1_bench_s"],
    }


def _step_costs(fig: dict, n: int) -> dict:
    """The default controller's cost per step against BASELINE's, in the master and in the C loop."""
    return {
        "step_us": fig["master_s"] / n * 1e6,
        "l1_bench_step_us": fig["master_l1_bench_s"] / n * 1e6,
        "c_loop_step_us": fig["c_loop_s"] / n * 1e6,
        "c_loop_l1_bench_step_us": fig["c_loop_l1_bench_s"] / n * 1e6,
        "default_over_l1_bench": fig["master_s"] / fig["master_l1_bench_s"],
        "c_loop_default_over_l1_bench": fig["c_loop_s"] / fig["c_loop_l1_bench_s"],
    }


def _ratios(fig: dict, n: int, sim_seconds: float, oms_loop: float | None) -> dict:
    """oms_loop None: OMSimulator did not run."""
    ran = oms_loop is not None
    return {
        "master_over_c_loop": fig["master_s"] / fig["c_loop_s"],
        "master_fmi3_s": fig["master_fmi3_s"],
        "master_fmi3_over_c_loop": fig["master_fmi3_s"] / fig["c_loop_s"],
        "fmpy_loop_over_master": fig["fmpy_loop_s"] / fig["master_s"],
        "master_me_s": fig["master_me_s"],
        "master_me_over_master": fig["master_me_s"] / fig["master_s"],
        "master_python_over_c_loop": fig["master_python_s"] / fig["c_loop_s"],
        "omsimulator_over_master_total": (fig["omsimulator_s"] / fig["master_total_s"]) if ran else None,
        "omsimulator_loop_over_master": (oms_loop / fig["master_s"]) if ran else None,
        "steps_per_s": n / fig["master_s"],
        "real_time_factor": sim_seconds / fig["master_s"],
        "real_time_factor_total": sim_seconds / fig["master_total_s"],
        "master_overhead_per_step_us": (fig["master_s"] - fig["c_loop_s"]) / n * 1e6,
        "master_python_overhead_per_step_us": (fig["master_python_s"] - fig["c_loop_s"]) / n * 1e6,
    }


DEFINITIONS = {
    "master_s": "CoSimulation.run() stepping loop (RunInfo.wall_time_s), default kernel",
    "master_total_s": "the whole CoSimulation.run(): unzip, load, instantiate, initialise, loop, free",
    "master_python_s": "stepping loop with kernel='python' (the reference)",
    "master_fmi3_s": "master_s with the FMI 3.0 co-simulation pair (fmi3GetFloat64 / fmi3DoStep)",
    "c_loop_s": f"stepping loop of cosim/tools/bench_loop.c ({C_LOOP_REPETITIONS} repetitions per round)",
    "master_me_s": f"master_s with the plant as Model Exchange, integrated by the master "
                   f"(rel_tol {ME_TOLERANCE:g}; the plant's sensors off: Model Exchange has none)",
    "fmpy_loop_s": "stepping loop written with fmpy FMU2Slave getReal/setReal lists",
    "omsimulator_s": "the whole simulate_closed_loop() call on a prebuilt .ssp",
    "omsimulator_loop_s": "omsimulator_s minus the median of a 10-step call (its set-up)",
    "master_l1_bench_s": f"master_s with the controller preset {BASELINE} (variant 4's fixed law, "
                         "the same sensing)",
    "c_loop_l1_bench_s": f"c_loop_s with the controller preset {BASELINE}",
    "step_us": "master_s per step (us): the default's cost per step; l1_bench_step_us: "
               f"{BASELINE}'s; c_loop_*: the same in the C loop",
    "medians": "every figure is the median of its samples, the rounds interleaved in one process",
    "round_spread": f"slowest / fastest round of each loop of a ratio target; above {QUIET_SPREAD_MAX:g} "
                    "the report warns that the machine was busy",
}


def _machine() -> dict:
    return {"python": platform.python_version(), "platform": platform.platform(),
            "cpus": os.cpu_count(), "processor": platform.processor() or platform.machine()}


def _targets(result: dict, fig: dict, oms_loop: float | None) -> dict[str, bool | None]:
    """Each target met or not (None: not measured)."""
    memory, verification = result["memory"], result["verification"]
    return {
        "master_over_c_loop_le_3": result["master_over_c_loop"] <= TARGETS["master_over_c_loop_max"],
        "fmi3_within_1_2x_of_fmi2": result["master_fmi3_over_c_loop"] <= 1.2 * result["master_over_c_loop"],
        "real_time_factor_ge_100": result["real_time_factor"] >= TARGETS["real_time_factor_min"],
        "default_step_within_1_2x_of_l1_bench": result["default_over_l1_bench"] <= TARGETS["default_over_l1_bench_max"],
        "model_exchange_within_5x_of_cs": result["master_me_over_master"] <= TARGETS["me_over_master_max"],
        "model_exchange_y_within_1e-7_m_of_cs": verification["me_y_max_abs_diff_vs_cs"] <= TARGETS["me_y_diff_max_m"],
        "faster_than_omsimulator": (fig["master_total_s"] < fig["omsimulator_s"] and fig["master_s"] < oms_loop)
        if oms_loop is not None else None,
        "peak_rss_growth_per_run_lt_10mb": max(memory["peak_rss_growth_first_run_mb"],
                                               memory["peak_rss_growth_per_run_mb"],
                                               memory["rss_growth_per_run_mb"]) < TARGETS["rss_growth_per_run_mb_max"],
    }


def _result(scenario: Scenario, variant, n: int, repeats: int, samples: dict[str, list[float]], kernels: set[str],
            contenders: _Contenders, memory: dict, verification: dict) -> dict:
    """bench.json: the medians of the samples, their ratios and targets, with what was measured and checked."""
    fig = {k: (_median(v) if v else None) for k, v in samples.items()}
    oms_loop = (fig["omsimulator_s"] - fig["omsimulator_setup_s"]) if contenders.oms_running is not None else None
    result = {**_description(scenario, variant, n, repeats),
              **_loop_times(fig, kernels, contenders, oms_loop),
              **_step_costs(fig, n),
              **_ratios(fig, n, scenario.stop - scenario.start, oms_loop),
              "memory": memory,
              "verification": verification,
              "samples": {k: v for k, v in samples.items() if v},
              "round_spread": round_spread(samples),
              "definitions": dict(DEFINITIONS),
              "machine": _machine()}
    result["targets"] = _targets(result, fig, oms_loop)
    return result


def run_bench(out_dir: str | Path = ".", *, repeats: int = DEFAULT_REPEATS, stop: float | None = None,
              fmu_dir=None, build: bool = True, omsimulator: bool = True, omsimulator_build: bool = True,
              memory_runs: int = 20, log=print) -> dict:
    """Runs the benchmark, writes out_dir/bench.json and returns its content."""
    if repeats < 1:
        raise BenchError("repeats must be at least 1")
    runs = _prepare_runs(stop, fmu_dir, build, log)
    scenario = runs.scenario
    sim = runs.preset()
    layout = LoopLayout(sim)
    baseline = runs.baseline()
    n, variant = sim.n_steps, _variant(layout, runs.spec)
    with tempfile.TemporaryDirectory(prefix="cosim-bench-") as tmp:
        tmp = Path(tmp)
        log(f"benchmark: plant + {CONTROLLER} controller (variant {variant}, {scenario.sensing} sensing; against "
            f"{BASELINE}), {scenario.stop:g} s = {n} steps, {repeats} interleaved rounds")
        memory = measure_memory(runs.preset, max(1, memory_runs))
        contenders = _set_up_contenders(runs, sim, layout, baseline, tmp, omsimulator, omsimulator_build, log)
        _warm_up(runs, contenders)
        samples, kernels = _time_rounds(runs, contenders, repeats, log)
        verification = _verify(runs, contenders, tmp)
        verification["me_y_max_abs_diff_vs_cs"] = _model_exchange_y_diff(runs)
    result = _result(scenario, variant, n, repeats, samples, kernels, contenders, memory, verification)
    write_text(Path(out_dir) / "bench.json", json.dumps(result, indent=2, allow_nan=False) + "\n")
    return result


def _fmt(x, unit="s") -> str:
    if x is None:
        return "-"
    return f"{x * 1e3:9.2f} ms" if unit == "s" else f"{x:9.2f}{unit}"


def print_report(r: dict) -> None:
    print(r["benchmark"] + f": medians of {r['repeats']} rounds")
    rows = [("master (kernel " + r["master_kernel"] + ")", _fmt(r["master_s"])),
            ("master, whole run()", _fmt(r["master_total_s"])),
            ("master, Python kernel", _fmt(r["master_python_s"])),
            ("master, FMI 3.0 pair", _fmt(r["master_fmi3_s"])),
            ("master, Model Exchange plant", _fmt(r["master_me_s"])),
            ("C loop (physical limit)", _fmt(r["c_loop_s"])),
            ("fmpy FMU2Slave loop", _fmt(r["fmpy_loop_s"])),
            (f"OMSimulator ({r.get('omsimulator_source') or '-'}), whole call",
             _fmt(r["omsimulator_s"]) if r["omsimulator_s"] is not None else f"skipped: {r['omsimulator_skipped']}"),
            ("OMSimulator, loop (est.)", _fmt(r["omsimulator_loop_s"]))]
    w = max(len(a) for a, _ in rows)
    for a, b in rows:
        print(f"  {a:<{w}}  {b}")
    print(f"  master / C loop = {r['master_over_c_loop']:.2f} (target <= 3; FMI 3.0 pair: "
          f"{r['master_fmi3_over_c_loop']:.2f}, target within 1.2x; Model Exchange plant / master: "
          f"{r['master_me_over_master']:.2f}, target <= 5, max |y_ME - y_CS| "
          f"{r['verification']['me_y_max_abs_diff_vs_cs']:.1e} m), fmpy / master = "
          f"{r['fmpy_loop_over_master']:.1f}, Python kernel / C loop = {r['master_python_over_c_loop']:.2f}")
    if r["omsimulator_over_master_total"] is not None:
        print(f"  OMSimulator / master: {r['omsimulator_over_master_total']:.1f} (whole runs), "
              f"{r['omsimulator_loop_over_master']:.1f} (loops)")
    print(f"  cost per step: {r['controller']} (variant {r['variant']}, {r['sensing']} sensing) {r['step_us']:.2f} us, "
          f"{r['baseline']} {r['l1_bench_step_us']:.2f} us: {r['default_over_l1_bench']:.2f}x (target <= "
          f"{TARGETS['default_over_l1_bench_max']:g}); C loop {r['c_loop_step_us']:.2f} us vs "
          f"{r['c_loop_l1_bench_step_us']:.2f} us: {r['c_loop_default_over_l1_bench']:.2f}x")
    print(f"  {r['steps_per_s']:.0f} steps/s, real-time factor {r['real_time_factor']:.0f} "
          f"({r['real_time_factor_total']:.0f} with set-up; target >= 100); overhead "
          f"{r['master_overhead_per_step_us']:.2f} us/step (Python kernel {r['master_python_overhead_per_step_us']:.2f})")
    m = r["memory"]
    print(f"  memory: peak RSS growth per run {m['peak_rss_growth_per_run_mb']:.2f} MB (max of {m['runs'] - 1}; "
          f"first run of the process {m['peak_rss_growth_first_run_mb']:.2f} MB), RSS growth "
          f"{m['rss_growth_per_run_mb']:.3f} MB per run, record array {m['record_array_mb']:.2f} MB, "
          f"tracemalloc peak {m['tracemalloc_peak_per_run_mb']:.2f} MB")
    v = r["verification"]
    cl, cp = v["c_loop_l1"], v["c_loop_pid"]
    cb = v.get(BASELINE_CHECK)
    print(f"  check: C kernel == Python kernel: {v['c_kernel_identical_to_python']}, fmpy loop == master: "
          f"{v['fmpy_loop_identical_to_master']}, C loop == master (same signal values): PID "
          f"{cp['identical_with_master_signals']}, L1 {cl['identical_with_master_signals']}"
          + (f", {BASELINE} {cb['identical_with_master_signals']}" if cb else ""))
    if "omsimulator_l1" in v:
        print(f"         OMSimulator: L1 metrics within {v['omsimulator_l1']['metrics_max_rel_diff']:.1e} of the master")
    t = r["targets"]
    print("  targets: " + ", ".join(f"{k} {'met' if ok else ('n/a' if ok is None else 'MISSED')}" for k, ok in t.items()))
    note = noise_note(r)
    if note:
        print("  " + note)


def cmd_scaling(args) -> int:
    """--scaling N,...: runs per second of sweeps at 1 and 2 workers (l1_pneumatic_cosim.tools.scaling)."""
    counts = [int(x) for x in args.scaling.split(",")]
    if any(c < 1 for c in counts):
        raise BenchError(f"bad --scaling {args.scaling!r}: run counts must be >= 1")
    paths = fmu_files.ensure_fmus([fmu_files.PLANT, fmu_files.L1], args.fmu_dir, build=not args.no_build,
                                  log=lambda m: print(m, file=sys.stderr))
    reports = []
    for n in counts:
        report = scaling.measure_scaling(paths[fmu_files.PLANT].parent, n, workers=(1, 2), stop=args.stop or 15.0,
                                         dask=args.dask, repeats=args.repeats or 1)
        scaling.print_scaling(report)
        reports.append(report)
    out = Path(args.out)
    write_text(out / "scaling.json", json.dumps(reports if len(reports) > 1 else reports[0], indent=2) + "\n")
    print(f"wrote {out / 'scaling.json'}")
    return 0


BENCH_BEGIN = "<!-- bench: generated by `python -m l1_pneumatic_cosim bench --readme docs/usage.md`; do not edit -->"
BENCH_END = "<!-- end of bench -->"


def readme_table(r: dict) -> str:
    """The performance table and line of docs/usage.md, from one benchmark result."""
    rows = [("this master (C stepping kernel executing the master's call plan)", r["master_s"]),
            ("this master, FMI 3.0 pair", r["master_fmi3_s"]),
            ("this master, the plant as Model Exchange (integrated by the master)", r["master_me_s"]),
            ("this master, pure-Python stepping loop (the reference the kernel is tested against)", r["master_python_s"]),
            ("minimal C program making the same fmi2 calls (the physical limit)", r["c_loop_s"]),
            ("naive fmpy `FMU2Slave` loop", r["fmpy_loop_s"])]
    if r["omsimulator_s"] is not None:
        rows.append(("OMSimulator (built from its source tarball), same FMUs, whole call", r["omsimulator_s"]))
    lines = ["| loop | wall time |", "|---|---:|"] + [f"| {name} | {t * 1e3:.1f} ms |" for name, t in rows]
    m = r["memory"]
    lines += ["", f"Real-time factor {r['real_time_factor']:.0f}, master / C loop {r['master_over_c_loop']:.2f} "
              f"(FMI 3.0 pair: {r['master_fmi3_over_c_loop']:.2f}), peak RSS growth "
              f"{max(m['peak_rss_growth_per_run_mb'], m['peak_rss_growth_first_run_mb']):.1f} MB per run. "
              f"A step of the default controller (variant 6) costs {r['step_us']:.2f} µs in the master against "
              f"`l1-bench`'s {r['l1_bench_step_us']:.2f} µs ({r['default_over_l1_bench']:.2f}x; in the C loop "
              f"{r['c_loop_default_over_l1_bench']:.2f}x)."]
    return "\n".join(lines)


def cli_help_time(repeats: int = 5, argv=("-m", "l1_pneumatic_cosim", "--help")) -> float:
    """Median wall time (s) of `python -m l1_pneumatic_cosim --help` in a fresh interpreter (target < 0.3 s;
    argv=("-c", "pass"): the interpreter's own start, which the target includes)."""
    def once() -> float:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, *argv], capture_output=True, check=True)
        return time.perf_counter() - t0
    return median(once() for _ in range(repeats))


def cmd_bench(args) -> int:
    if args.readme and not args.scaling:      # before the measurements: a bad --readme or --out loses nothing
        check_block(args.readme, BENCH_BEGIN, BENCH_END)
    check_writable(args.out)
    if args.scaling:
        return cmd_scaling(args)
    r = run_bench(args.out, repeats=args.repeats or DEFAULT_REPEATS, stop=args.stop, fmu_dir=args.fmu_dir, build=not args.no_build,
                  omsimulator=not args.no_omsimulator, omsimulator_build=not args.no_omsimulator_build,
                  log=lambda m: print(m, file=sys.stderr))
    print_report(r)
    print(f"  cosim --help: {cli_help_time() * 1e3:.0f} ms (target < 300 ms; the bare interpreter's start: "
          f"{cli_help_time(argv=('-c', 'pass')) * 1e3:.0f} ms)")
    if args.readme:
        replace_block(args.readme, BENCH_BEGIN, BENCH_END, readme_table(r))
    print(f"wrote {Path(args.out) / 'bench.json'}" + (f" and the table of {args.readme}" if args.readme else ""))
    return 0


def add_parser(subparsers, parents) -> None:
    p = subparsers.add_parser("bench", help="benchmark the master against a C loop, fmpy and OMSimulator",
                              parents=parents)
    p.add_argument("--out", default=".", help="folder for bench.json (default: the current folder)")
    p.add_argument("--repeats", type=positive_int, default=None,
                   help=f"interleaved rounds; every figure is the median (default: {DEFAULT_REPEATS}; "
                        "--scaling: best of this many, default 1)")
    p.add_argument("--stop", type=positive_float, default=None, help="shorter horizon in s, for tests (default: 15)")
    p.add_argument("--no-omsimulator", action="store_true", help="leave OMSimulator out")
    p.add_argument("--no-omsimulator-build", action="store_true",
                   help="use an existing OMSimulator build only, never build it (else: skipped)")
    p.add_argument("--readme", default=None, help="also write the table into this file's performance block (docs/usage.md)")
    g = p.add_argument_group("sweep scaling")
    g.add_argument("--scaling", default=None, metavar="N[,N...]",
                   help="instead: runs/s of N sweep runs (of --stop s, default 15) at 1 and 2 workers -> scaling.json")
    g.add_argument("--dask", default=None, metavar="ADDRESS", help="--scaling: also on this Dask scheduler, or local[:N]")
    p.set_defaults(func=cmd_bench)
