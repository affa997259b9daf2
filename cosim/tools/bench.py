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
the ratios are meaningful on a noisy machine. Before the timings, the peak RSS growth of a run
and the RSS growth over repeated runs are measured (resource.getrusage, VmRSS and VmHWM of
/proc/self/status, tracemalloc). After them, the trajectories are cross-checked: the C kernel against the Python
kernel and the fmpy loop (bit for bit), the C program against the master (the default L1,
l1-bench and PID: the same signal values and calls, bit for bit), and OMSimulator against the
master.
"""
from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path
from statistics import median
from typing import Callable

import numpy as np

from l1_pneumatic_cosim import compiler
from l1_pneumatic_cosim.argtypes import positive_float, positive_int
from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.exchange import ssp as ssp_mod
from l1_pneumatic_cosim.fmu import store as fmu_files
from l1_pneumatic_cosim.loop import CONTROLLERS, PLANT, REFERENCE_SIGNALS, Scenario, closed_loop
from l1_pneumatic_cosim.loop.controllers import l1_unused_parameters
from l1_pneumatic_cosim.loop.metrics import compute_metrics
from l1_pneumatic_cosim.loop.sensing import sensing as sensing_of
from l1_pneumatic_cosim.master import CoSimulation, FMUDescription
from l1_pneumatic_cosim.master import kernel as ckernel
from l1_pneumatic_cosim.recording import check_block, check_writable, replace_block, write_text
from l1_pneumatic_cosim.tools import omsimulator as oms
from l1_pneumatic_cosim.tools import scaling

CONTROLLER = "l1"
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


class BenchError(CosimError):
    """The benchmark cannot run (one line)."""


# --- the loops -------------------------------------------------------------------------------

class LoopLayout:
    """The calls of one communication point of the plant + controller loop, as the master's
    schedule makes them: value references and names, for the C program and the fmpy loop.

    plant_out: the plant outputs read before the controller's step (what the master records and
    what the controller measures); meas: those the controller is given, in the order the master
    sets them (bench sensing: y, p_P, p_N, never v and a), meas_index their places in plant_out;
    plant_rec: what the master reads from the plant after setting u, to record only (the true
    position where the bench's sensor quantises y); parameters: (role, kind, value reference,
    value) of every parameter the master sets, kind "real" or "integer" (Integer, Enumeration)."""

    def __init__(self, sim: CoSimulation):
        batches = [(b.kind, b.role, list(b.names)) for b in sim.schedule()]
        shape = [(k, r) for k, r, _ in batches]
        if shape[:5] != [("set", "plant"), ("get", "plant"), ("set", "controller"), ("get", "controller"),
                         ("set", "plant")] or shape[5:] not in ([], [("get", "plant")]) \
                or batches[0][2] != ["F_ext"] or batches[4][2] != ["u"]:
            raise BenchError(f"unexpected schedule for the benchmark loop: {[str(b) for b in sim.schedule()]}")
        desc = {role: FMUDescription(role, p) for role, p in sim.fmu_paths.items()}
        self.desc = desc
        self.plant_out = batches[1][2]
        self.ctrl_out = batches[3][2]
        self.plant_rec = batches[5][2] if len(batches) > 5 else []
        if self.ctrl_out[0] != "u":
            raise BenchError("the controller's first output read must be u")
        sources = {dst: src for src, dst in sim.connections}
        ctrl_in = batches[2][2]
        self.refs = [n for n in ctrl_in if sources.get(f"controller.{n}") == n and n in REFERENCE_SIGNALS]
        self.meas = [n for n in ctrl_in if sources.get(f"controller.{n}") == f"plant.{n}" and n in self.plant_out]
        if self.refs + self.meas != ctrl_in or self.refs != list(REFERENCE_SIGNALS[:len(self.refs)]):
            raise BenchError(f"unexpected controller inputs for the benchmark loop: {ctrl_in}")
        self.meas_index = [self.plant_out.index(n) for n in self.meas]
        self.parameters = []
        for ref, value in sim.parameters.items():
            role, name = ref.split(".", 1)
            var = desc[role].variable(name)
            if var.type not in ("Real", "Integer", "Enumeration"):
                raise BenchError(f"the benchmark loops set Real, Integer and Enumeration parameters only, not "
                                 f"{ref} ({var.type})")
            self.parameters.append((role, "real" if var.type == "Real" else "integer", var.vr,
                                    desc[role].convert(name, value)))

    def vr(self, role: str, name: str) -> int:
        return self.desc[role].variables[name].vr

    def vrs(self, role: str, names) -> list[int]:
        return [self.vr(role, n) for n in names]


def _median(xs) -> float:
    return float(median(xs))


def master_run(sim_factory: Callable[[], CoSimulation], kernel: str) -> tuple[float, float, np.ndarray, str]:
    """(loop s, total s, result, kernel that ran) of one run of the master."""
    sim = sim_factory()
    sim.kernel = kernel
    t0 = time.perf_counter()
    raw = sim.run()
    total = time.perf_counter() - t0
    return sim.info.wall_time_s, total, raw, sim.info.kernel


BENCH_LOOP_SOURCE = Path(__file__).resolve().with_name("bench_loop.c")


def build_bench_loop(folder: Path | None = None) -> tuple[Path, str]:
    """The benchmark's C loop (bench_loop.c, an executable using fmpy's FMI 2.0 headers), built
    once into the kernel folder: (path, compiler output of a fresh build). Raises
    l1_pneumatic_cosim.compiler.CompileError."""
    import fmpy

    headers = Path(fmpy.__file__).parent / "c-code"
    return compiler.cached_build(BENCH_LOOP_SOURCE, folder or ckernel.kernel_dir(), suffix="", shared=False,
                                 extra=(f"-I{headers}",), libs=("-ldl", "-lm"))


class CLoop:
    """cosim/tools/bench_loop.c, built once, run on the FMUs unzipped into `workdir`."""

    def __init__(self, sim: CoSimulation, layout: LoopLayout, scenario: Scenario, workdir: Path):
        from fmpy import extract
        self.exe, self.compiler_output = build_bench_loop()
        self.layout, self.n, self.workdir = layout, sim.n_steps, workdir
        args = []
        for role, flag in ((PLANT, "--plant"), ("controller", "--controller")):
            d = layout.desc[role]
            unzip = workdir / role
            extract(str(d.path), unzipdir=str(unzip))
            lib = unzip / "binaries" / "linux64" / f"{d.md.coSimulation.modelIdentifier}.so"
            args += [flag, str(lib), d.md.guid, (unzip / "resources").as_uri()]
        # the signals of the scenario, sampled on the master's time grid (l1_pneumatic_cosim.loop.Scenario)
        sampled = scenario.sampled(sim.start + np.arange(sim.n_steps + 1) * sim.step)
        signals_file = workdir / "signals.bin"
        signals_file.parent.mkdir(parents=True, exist_ok=True)
        np.ascontiguousarray(np.column_stack([sampled[n] for n in ("F_ext", *REFERENCE_SIGNALS)]),
                             dtype=np.float64).tofile(signals_file)
        args += ["--steps", str(sim.n_steps), "--step", repr(sim.step), "--signals-file", str(signals_file),
                 "--f-ext", str(layout.vr(PLANT, "F_ext")), "--u", str(layout.vr(PLANT, "u")),
                 "--plant-out", ",".join(map(str, layout.vrs(PLANT, layout.plant_out))),
                 "--ctrl-ref", ",".join(map(str, layout.vrs("controller", layout.refs))),
                 "--ctrl-meas", ",".join(map(str, layout.vrs("controller", layout.meas))),
                 "--meas-index", ",".join(map(str, layout.meas_index)),
                 "--ctrl-out", ",".join(map(str, layout.vrs("controller", layout.ctrl_out)))]
        if layout.plant_rec:
            args += ["--plant-rec", ",".join(map(str, layout.vrs(PLANT, layout.plant_rec)))]
        for role, kind, vr, value in layout.parameters:
            args += ["--set", role, kind, str(vr), repr(float(value)) if kind == "real" else str(int(value))]
        if sim.start != 0.0:
            raise BenchError("bench_loop starts at t = 0")
        self.args = args
        self.columns = ["time", "F_ext", *REFERENCE_SIGNALS, *[f"plant.{n}" for n in layout.plant_out],
                        *[f"controller.{n}" for n in layout.ctrl_out], *[f"plant.{n}" for n in layout.plant_rec]]

    def run(self, reps: int, record: bool = False) -> tuple[list[float], np.ndarray | None]:
        """The loop times of `reps` repetitions, and the recorded points if `record`."""
        out = self.workdir / "c_loop.bin"
        cmd = [str(self.exe), *self.args, "--reps", str(reps)] + (["--out", str(out)] if record else [])
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        if proc.returncode != 0:
            raise BenchError(f"bench_loop failed (exit {proc.returncode}): {' '.join(proc.stderr.split())}")
        line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("loop_s "))
        times = [float(x) for x in line.split()[1:]]
        data = None
        if record:
            flat = np.fromfile(out, dtype=np.float64)
            data = flat.reshape(self.n + 1, len(self.columns)).copy().view(
                np.dtype([(c, np.float64) for c in self.columns])).reshape(self.n + 1)
        return times, data


class FmpyLoop:
    """The loop a user would write with fmpy's FMU2Slave: a list per getReal / setReal call."""

    def __init__(self, sim: CoSimulation, layout: LoopLayout, scenario: Scenario, workdir: Path):
        from fmpy import extract
        self.layout, self.sim = layout, sim
        self.unzip = {}
        for role in (PLANT, "controller"):
            d = layout.desc[role]
            self.unzip[role] = workdir / f"fmpy-{role}"
            extract(str(d.path), unzipdir=str(self.unzip[role]))
        times = sim.start + np.arange(sim.n_steps + 1) * sim.step
        sig = scenario.signals()
        self.F = sig["F_ext"](times).tolist()
        self.ref = np.column_stack([sig[n](times) for n in layout.refs]).tolist()
        self.times = times.tolist()
        self.columns = ([f"plant.{n}" for n in layout.plant_out] + [f"controller.{n}" for n in layout.ctrl_out]
                        + [f"plant.{n}" for n in layout.plant_rec])

    def _slave(self, role: str):
        from fmpy.fmi2 import FMU2Slave
        d = self.layout.desc[role]
        s = FMU2Slave(guid=d.md.guid, unzipDirectory=str(self.unzip[role]),
                      modelIdentifier=d.md.coSimulation.modelIdentifier, instanceName=role)
        s.instantiate()
        return s

    def run(self) -> tuple[float, np.ndarray]:
        L, sim = self.layout, self.sim
        p, c = self._slave(PLANT), self._slave("controller")
        try:
            slaves = {PLANT: p, "controller": c}
            for s in (p, c):
                s.setupExperiment(startTime=sim.start, stopTime=sim.stop)
            for role, kind, vr, value in L.parameters:
                if kind == "real":
                    slaves[role].setReal([vr], [float(value)])
                else:
                    slaves[role].setInteger([vr], [int(value)])
            for s in (p, c):
                s.enterInitializationMode()
                s.exitInitializationMode()
            f_vr, u_vr = [L.vr(PLANT, "F_ext")], [L.vr(PLANT, "u")]
            p_out, p_rec = L.vrs(PLANT, L.plant_out), L.vrs(PLANT, L.plant_rec)
            c_in = L.vrs("controller", L.refs + L.meas)
            c_out = L.vrs("controller", L.ctrl_out)
            meas, n, h = L.meas_index, sim.n_steps, sim.step
            rec = np.empty((n + 1, len(self.columns)))
            t0 = time.perf_counter()
            for k in range(n + 1):
                t = self.times[k]
                p.setReal(f_vr, [self.F[k]])
                y = p.getReal(p_out)
                c.setReal(c_in, self.ref[k] + [y[i] for i in meas])
                out = c.getReal(c_out)
                p.setReal(u_vr, [out[0]])
                rec[k] = y + out + (p.getReal(p_rec) if p_rec else [])
                if k == n:
                    break
                p.doStep(t, h)
                c.doStep(t, h)
            loop = time.perf_counter() - t0
            for s in (p, c):
                s.terminate()
        finally:
            for s in (p, c):
                s.freeInstance()
                s.freeLibrary()
        return loop, rec.view(np.dtype([(col, np.float64) for col in self.columns])).reshape(n + 1)


def ssp_bindings(parameters: dict, defaults: dict) -> dict[str, dict[str, object]]:
    """component -> {name: value} to bind in the .ssp so that it runs the master's loop:
    parameters ("role.name" -> value: the sensing's, the plant's sensors and the controller's
    mode, and the preset's), and where the .ssp would bind the paper's value
    (l1_pneumatic_cosim.exchange.ssp.PAPER_PARAMETERS) over an FMU default that the master keeps, that
    default (the paper's lambda 2.5 against the bench-tuned 12). defaults: role -> the FMU's
    parameter defaults."""
    bind: dict[str, dict[str, object]] = {}
    for ref, value in parameters.items():
        role, name = ref.split(".", 1)
        bind.setdefault(role, {})[name] = value
    for comp, paper in ssp_mod.PAPER_PARAMETERS.items():
        mine, fmu = bind.setdefault(comp, {}), defaults.get(comp, {})
        unused = set()
        if ssp_mod.COMPONENTS.get(comp) == fmu_files.L1:
            unused = l1_unused_parameters(int({**fmu, **mine}["variant"]))
        for name, value in paper.items():
            if name not in mine and name not in unused and name in fmu and fmu[name] != value:
                mine[name] = fmu[name]
    return {comp: values for comp, values in bind.items() if values}


class OMSimulatorLoop:
    """l1_pneumatic_cosim.tools.omsimulator.simulate_closed_loop on a prebuilt .ssp that binds the master's
    parameters (ssp_bindings); `skipped` says why not."""

    def __init__(self, fmu_dir: Path, scenario: Scenario, workdir: Path, build: bool, log=print,
                 bindings: dict | None = None):
        self.skipped: str | None = None
        self.bindings = dict(bindings or {})
        self.version = None
        self.source: str | None = None       # "pypi" or "vendored": which OMSimulator ran
        self.scenario = scenario
        try:
            if ssp_mod.COMPONENTS.get("controller") != CONTROLLERS[CONTROLLER].model:
                raise BenchError(f"the .ssp's controller is {ssp_mod.COMPONENTS.get('controller')}")
            # the pip package when importable, else the vendored build (made here if allowed)
            if oms.source() is None:
                if not build:
                    raise BenchError(f"no OMSimulator: not pip-installed and no build in {oms.cache_dir()} "
                                     "(run `python -m l1_pneumatic_cosim omsimulator-build`)")
                oms.find_tarball()   # no tarball: skipped with its message
                log("building OMSimulator from the vendored source (once, a few minutes) ...")
                oms.build_omsimulator(log=lambda m: print(m, file=sys.stderr))
            with compiler.quiet_stdout():
                self.version = oms.version()
            self.source = oms.loaded_from[0] if oms.loaded_from else None
            self.ssp = ssp_mod.build_ssp(fmu_dir, workdir / "ssp", parameters=self.bindings)
        except Exception as e:  # noqa: BLE001 - any reason is a reason to skip, reported
            self.skipped = " ".join(str(e).split()) or type(e).__name__

    def run(self, stop: float | None = None) -> tuple[float, np.ndarray]:
        sc = self.scenario
        t0 = time.perf_counter()
        with compiler.quiet_stdout():
            data = oms.simulate_closed_loop(self.ssp, scenario=sc, stop=stop or sc.stop)
        return time.perf_counter() - t0, data


# --- memory -----------------------------------------------------------------------------------

def _status_mb(field: str) -> float | None:
    """A memory figure of /proc/self/status (VmRSS, VmHWM) in MB, None where there is none."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _reset_peak() -> bool:
    """Resets the kernel's peak-RSS mark of this process (Linux >= 4.0: clear_refs 5)."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def _maxrss_mb() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / 2 ** 20 if sys.platform == "darwin" else r / 1024


def _rss_mb() -> float:
    rss = _status_mb("VmRSS")
    return _maxrss_mb() if rss is None else rss


def _peak_mb() -> float:
    hwm = _status_mb("VmHWM")
    return _maxrss_mb() if hwm is None else hwm


def measure_memory(sim_factory: Callable[[], CoSimulation], runs: int) -> dict:
    """The peak RSS growth of each of 1 + `runs` runs (the peak during the run minus the RSS
    before it; the first run is the process's first, loading the FMU libraries and the kernel),
    the RSS growth per run over the `runs` later ones (a leak would show there), and
    tracemalloc's peak (Python + numpy allocations) of one run."""
    resettable = _reset_peak()
    growth = []
    rss_after_first = None
    for i in range(1 + runs):
        if resettable:
            _reset_peak()
        before = _rss_mb()
        peak_before = _peak_mb()
        raw = sim_factory().run()
        # with a resettable mark the peak is this run's; else only a new high-water mark shows
        growth.append(max(_peak_mb() - (before if resettable else peak_before), 0.0))
        nbytes = raw.nbytes
        del raw
        if i == 0:
            rss_after_first = _rss_mb()
    rss_end = _rss_mb()
    tracemalloc.start()
    try:
        sim_factory().run()
        _, traced_peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return {
        "record_array_mb": nbytes / 2 ** 20,
        "peak_rss_growth_first_run_mb": growth[0],
        "peak_rss_growth_per_run_mb": max(growth[1:]) if runs else growth[0],
        "peak_rss_growth_per_run_median_mb": _median(growth[1:]) if runs else growth[0],
        "rss_growth_per_run_mb": max(rss_end - rss_after_first, 0.0) / runs if runs else 0.0,
        "runs": 1 + runs,
        "tracemalloc_peak_per_run_mb": traced_peak / 2 ** 20,
        "rss_mb": rss_end,
        "method": ("per run: peak RSS during the run (VmHWM, reset before each run via /proc/self/clear_refs) "
                   "minus the RSS before it" if resettable else
                   "per run: growth of the peak RSS (ru_maxrss) over the run (no resettable peak here)")
                  + f"; first run = the process's first; rss_growth_per_run: RSS after run 1 -> after run "
                    f"{1 + runs}, divided by {runs}",
    }


# --- the benchmark ----------------------------------------------------------------------------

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


def _metrics(t, y_ref, y, u, p_P, p_N, window) -> dict:
    return compute_metrics(t, y_ref - y, u, p_P, p_N, window)


def _metric_diffs(m1: dict, m2: dict) -> dict:
    return {k: abs(m1[k] - m2[k]) / max(abs(m1[k]), 1e-300) for k in m1}


def run_bench(out_dir: str | Path = ".", *, repeats: int = DEFAULT_REPEATS, stop: float | None = None,
              fmu_dir=None, build: bool = True, omsimulator: bool = True, omsimulator_build: bool = True,
              memory_runs: int = 20, log=print) -> dict:
    """Runs the benchmark, writes out_dir/bench.json and returns its content."""
    if repeats < 1:
        raise BenchError("repeats must be at least 1")
    spec = CONTROLLERS[CONTROLLER]
    # every contender makes the same calls: F_ext held over the step (the C loop, the fmpy loop
    # and OMSimulator pass no input derivatives); the default sensing (bench)
    scenario = Scenario(input_derivatives=False, **({"stop": stop} if stop else {}))
    paths = fmu_files.ensure_fmus([fmu_files.PLANT, spec.model, fmu_files.PID], fmu_dir, build=build, log=log)
    folder = paths[fmu_files.PLANT].parent

    paths3 = fmu_files.ensure_fmus([fmu_files.PLANT, spec.model], fmu_dir, build=build, log=log, fmi_version=3)
    # Model Exchange has no sensor model: its run, and the Co-Simulation run its y is compared
    # with, have the plant's sensors off
    no_sensors = {f"{PLANT}.{k}": 0.0 for k in sensing_of(scenario.sensing).plant}

    def make(key=CONTROLLER):
        s = CONTROLLERS[key]
        return closed_loop(s, scenario, paths[fmu_files.PLANT], paths[s.model])

    def make_baseline():
        return make(BASELINE)

    def make_fmi3():
        return closed_loop(spec, scenario, paths3[fmu_files.PLANT], paths3[spec.model])

    def make_me():
        return closed_loop(spec, scenario, paths[fmu_files.PLANT], paths[spec.model], no_sensors,
                           plant_me_tolerance=ME_TOLERANCE)

    def make_cs_without_sensors():
        return closed_loop(spec, scenario, paths[fmu_files.PLANT], paths[spec.model], no_sensors)

    sim = make()
    n = sim.n_steps
    layout = LoopLayout(sim)
    baseline = make_baseline()
    controller_defaults = layout.desc["controller"].defaults()
    variant = {**controller_defaults, **spec.parameters}.get("variant")
    with tempfile.TemporaryDirectory(prefix="cosim-bench-") as tmp:
        tmp = Path(tmp)
        log(f"benchmark: plant + {CONTROLLER} controller (variant {variant}, {scenario.sensing} sensing; against "
            f"{BASELINE}), {scenario.stop:g} s = {n} steps, {repeats} interleaved rounds")
        memory = measure_memory(make, max(1, memory_runs))
        c_loop = CLoop(sim, layout, scenario, tmp)
        c_loop_base = CLoop(baseline, LoopLayout(baseline), scenario, tmp / BASELINE)
        fmpy_loop = FmpyLoop(sim, layout, scenario, tmp)
        bindings = ssp_bindings(sim.parameters, {role: d.defaults() for role, d in layout.desc.items()})
        oms = OMSimulatorLoop(folder, scenario, tmp, build=omsimulator_build, log=log,
                              bindings=bindings) if omsimulator else None
        if oms is None:
            oms_skipped = "disabled (--no-omsimulator)"
        else:
            oms_skipped = oms.skipped
        if oms_skipped:
            log(f"OMSimulator skipped: {oms_skipped}")


        # warm-up of every contender (page cache, kernel build, lazy imports)
        master_run(make, "auto")
        master_run(make, "python")
        master_run(make_me, "auto")
        master_run(make_baseline, "auto")
        c_loop.run(1)
        c_loop_base.run(1)
        fmpy_loop.run()
        if not oms_skipped:
            oms.run()
        samples: dict[str, list[float]] = {k: [] for k in (
            "master_s", "master_total_s", "master_python_s", "c_loop_s", "fmpy_loop_s",
            "omsimulator_s", "omsimulator_setup_s", "master_fmi3_s", "master_me_s",
            "master_l1_bench_s", "c_loop_l1_bench_s")}
        kernel_used = set()
        for r in range(repeats):
            loop, total, _, used = master_run(make, "auto")
            kernel_used.add(used)
            samples["master_s"].append(loop)
            samples["master_total_s"].append(total)
            samples["master_l1_bench_s"].append(master_run(make_baseline, "auto")[0])
            samples["master_python_s"].append(master_run(make, "python")[0])
            samples["master_fmi3_s"].append(master_run(make_fmi3, "auto")[0])
            samples["master_me_s"].append(master_run(make_me, "auto")[0])
            samples["c_loop_s"] += c_loop.run(3)[0]
            samples["c_loop_l1_bench_s"] += c_loop_base.run(3)[0]
            samples["fmpy_loop_s"].append(fmpy_loop.run()[0])
            if not oms_skipped:
                samples["omsimulator_s"].append(oms.run()[0])
                samples["omsimulator_setup_s"].append(oms.run(stop=10 * scenario.step)[0])
            log(f"  round {r + 1}/{repeats}: master {loop * 1e3:.1f} ms ({BASELINE} "
                f"{samples['master_l1_bench_s'][-1] * 1e3:.1f} ms), C loop {samples['c_loop_s'][-1] * 1e3:.1f} ms "
                f"({BASELINE} {samples['c_loop_l1_bench_s'][-1] * 1e3:.1f} ms), "
                f"fmpy {samples['fmpy_loop_s'][-1] * 1e3:.0f} ms"
                + (f", OMSimulator {samples['omsimulator_s'][-1] * 1e3:.0f} ms" if not oms_skipped else ""))

        verification = _verify(make, c_loop, fmpy_loop, oms if not oms_skipped else None, scenario, tmp,
                               baseline=(make_baseline, c_loop_base))
        y_me, y_cs = (master_run(f, "auto")[2]["plant.y"] for f in (make_me, make_cs_without_sensors))
        verification["me_y_max_abs_diff_vs_cs"] = _max_abs_diff(y_me, y_cs)

    fig = {k: (_median(v) if v else None) for k, v in samples.items()}
    sim_seconds = scenario.stop - scenario.start
    oms_loop = (fig["omsimulator_s"] - fig["omsimulator_setup_s"]) if not oms_skipped else None
    result = {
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
        "master_s": fig["master_s"],
        "master_kernel": "/".join(sorted(kernel_used)),
        "master_total_s": fig["master_total_s"],
        "master_python_s": fig["master_python_s"],
        "c_loop_s": fig["c_loop_s"],
        "fmpy_loop_s": fig["fmpy_loop_s"],
        "omsimulator_s": fig["omsimulator_s"],
        "omsimulator_loop_s": oms_loop,
        "omsimulator_skipped": oms_skipped,
        "omsimulator_version": oms.version if oms is not None and not oms_skipped else None,
        "omsimulator_source": oms.source if oms is not None and not oms_skipped else None,
        "master_l1_bench_s": fig["master_l1_bench_s"],
        "c_loop_l1_bench_s": fig["c_loop_l1_bench_s"],
        "step_us": fig["master_s"] / n * 1e6,
        "l1_bench_step_us": fig["master_l1_bench_s"] / n * 1e6,
        "c_loop_step_us": fig["c_loop_s"] / n * 1e6,
        "c_loop_l1_bench_step_us": fig["c_loop_l1_bench_s"] / n * 1e6,
        "default_over_l1_bench": fig["master_s"] / fig["master_l1_bench_s"],
        "c_loop_default_over_l1_bench": fig["c_loop_s"] / fig["c_loop_l1_bench_s"],
        "master_over_c_loop": fig["master_s"] / fig["c_loop_s"],
        "master_fmi3_s": fig["master_fmi3_s"],
        "master_fmi3_over_c_loop": fig["master_fmi3_s"] / fig["c_loop_s"],
        "fmpy_loop_over_master": fig["fmpy_loop_s"] / fig["master_s"],
        "master_me_s": fig["master_me_s"],
        "master_me_over_master": fig["master_me_s"] / fig["master_s"],
        "master_python_over_c_loop": fig["master_python_s"] / fig["c_loop_s"],
        "omsimulator_over_master_total": (fig["omsimulator_s"] / fig["master_total_s"]) if not oms_skipped else None,
        "omsimulator_loop_over_master": (oms_loop / fig["master_s"]) if not oms_skipped else None,
        "steps_per_s": n / fig["master_s"],
        "real_time_factor": sim_seconds / fig["master_s"],
        "real_time_factor_total": sim_seconds / fig["master_total_s"],
        "master_overhead_per_step_us": (fig["master_s"] - fig["c_loop_s"]) / n * 1e6,
        "master_python_overhead_per_step_us": (fig["master_python_s"] - fig["c_loop_s"]) / n * 1e6,
        "memory": memory,
        "verification": verification,
        "samples": {k: v for k, v in samples.items() if v},
        "round_spread": round_spread(samples),
        "definitions": {
            "master_s": "CoSimulation.run() stepping loop (RunInfo.wall_time_s), default kernel",
            "master_total_s": "the whole CoSimulation.run(): unzip, load, instantiate, initialise, loop, free",
            "master_python_s": "stepping loop with kernel='python' (the reference)",
            "master_fmi3_s": "master_s with the FMI 3.0 co-simulation pair (fmi3GetFloat64 / fmi3DoStep)",
            "c_loop_s": "stepping loop of cosim/tools/bench_loop.c (3 repetitions per round)",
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
        },
        "machine": {"python": platform.python_version(), "platform": platform.platform(),
                    "cpus": os.cpu_count(), "processor": platform.processor() or platform.machine()},
    }
    result["targets"] = {
        "master_over_c_loop_le_3": result["master_over_c_loop"] <= TARGETS["master_over_c_loop_max"],
        "fmi3_within_1_2x_of_fmi2": result["master_fmi3_over_c_loop"] <= 1.2 * result["master_over_c_loop"],
        "real_time_factor_ge_100": result["real_time_factor"] >= TARGETS["real_time_factor_min"],
        "default_step_within_1_2x_of_l1_bench": result["default_over_l1_bench"] <= TARGETS["default_over_l1_bench_max"],
        "model_exchange_within_5x_of_cs": result["master_me_over_master"] <= TARGETS["me_over_master_max"],
        "model_exchange_y_within_1e-7_m_of_cs": verification["me_y_max_abs_diff_vs_cs"] <= TARGETS["me_y_diff_max_m"],
        "faster_than_omsimulator": (fig["master_total_s"] < fig["omsimulator_s"] and fig["master_s"] < oms_loop)
        if not oms_skipped else None,
        "peak_rss_growth_per_run_lt_10mb": max(memory["peak_rss_growth_first_run_mb"],
                                               memory["peak_rss_growth_per_run_mb"],
                                               memory["rss_growth_per_run_mb"]) < TARGETS["rss_growth_per_run_mb_max"],
    }
    write_text(Path(out_dir) / "bench.json", json.dumps(result, indent=2, allow_nan=False) + "\n")
    return result


def _verify(make, c_loop: CLoop, fmpy_loop: FmpyLoop, oms, scenario: Scenario, tmp: Path, baseline=None) -> dict:
    """Cross-checks of the trajectories (not timed). baseline: (factory, CLoop) of the yardstick
    preset, whose C loop is checked against the master too."""
    window = scenario.metric_window()
    _, _, c_res, _ = master_run(make, "c") if _c_kernel_ok() else master_run(make, "python")
    _, _, py_res, _ = master_run(make, "python")
    names = list(py_res.dtype.names)
    out: dict = {"c_kernel_identical_to_python": _same(c_res, py_res, names)}
    _, fm = fmpy_loop.run()
    out["fmpy_loop_identical_to_master"] = _same(fm, py_res, fm.dtype.names)

    def master_metrics(r):
        return _metrics(r["time"], r["y_ref"], r["plant.y"], r["controller.u"], r["plant.p_P"], r["plant.p_N"], window)

    # the C program against the master, for the default L1 (the benchmark), the baseline and PID:
    # the same signal values and the same calls, so the trajectories are identical, bit for bit
    def against(loop: CLoop, res: np.ndarray) -> dict:
        cols = [c for c in loop.columns if c in res.dtype.names]
        _, cl = loop.run(1, record=True)
        return {"identical_with_master_signals": _same(cl, res, cols) and cols == loop.columns,
                "metrics_identical_with_master_signals": master_metrics(cl) == master_metrics(res)}

    out["c_loop_l1"] = against(c_loop, py_res)
    if baseline is not None:
        make_baseline, c_loop_base = baseline
        out[f"c_loop_{BASELINE.replace('-', '_')}"] = against(c_loop_base, master_run(make_baseline, "python")[2])
    pid = make("pid")
    pid_loop = CLoop(pid, LoopLayout(pid), scenario, tmp / "pid")
    out["c_loop_pid"] = against(pid_loop, pid.run())
    m_master = master_metrics(py_res)
    if oms is not None:
        _, od = oms.run()
        om = _metrics(od["time"], od["y_ref"], od["plant.y"], od["controller.u"], od["plant.p_P"], od["plant.p_N"],
                      window)
        out["omsimulator_l1"] = {
            "y_max_abs_diff": _max_abs_diff(od["plant.y"], py_res["plant.y"]),
            "u_max_abs_diff": _max_abs_diff(od["controller.u"], py_res["controller.u"]),
            "metrics_max_rel_diff": max(_metric_diffs(m_master, om).values()),
        }
    return out


def _c_kernel_ok() -> bool:
    try:
        ckernel.load()
        return True
    except ckernel.KernelUnavailable:
        return False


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
    cb = v.get(f"c_loop_{BASELINE.replace('-', '_')}")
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
              f"{max(m['peak_rss_growth_per_run_mb'], m['peak_rss_growth_first_run_mb']):.1f} MB per run."]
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
