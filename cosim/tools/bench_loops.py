"""The loops the benchmark times against the master (l1_pneumatic_cosim.tools.bench): the call
layout of one communication point as the master's schedule makes it (LoopLayout), one run of
the master, the minimal C program (bench_loop.c, CLoop), a naive fmpy FMU2Slave loop
(FmpyLoop) and OMSimulator on the loop's .ssp (OMSimulatorLoop).
"""
from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

from l1_pneumatic_cosim import compiler
from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.exchange import ssp as ssp_mod
from l1_pneumatic_cosim.fmu import store as fmu_files
from l1_pneumatic_cosim.loop import CONTROLLERS, PLANT, REFERENCE_SIGNALS, Scenario
from l1_pneumatic_cosim.loop.controllers import l1_unused_parameters
from l1_pneumatic_cosim.master import CoSimulation, FMUDescription
from l1_pneumatic_cosim.master import kernel as ckernel
from l1_pneumatic_cosim.tools import omsimulator as oms


#: the controller preset the benchmark runs (its default)
CONTROLLER = "l1"


class BenchError(CosimError):
    """The benchmark cannot run (one line)."""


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


