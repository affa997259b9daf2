"""A fixed-step co-simulation master for FMI 2.0 and 3.0 FMUs on top of fmpy.

The FMUs are loaded with fmpy (`read_model_description`, `extract`, `FMU2Slave` / `FMU3Slave`,
what differs between the versions in l1_pneumatic_cosim.master.fmi_versions); the set-up calls go through
fmpy's wrappers, the per-step calls through the FMUs' raw C functions. A Model Exchange FMU is
integrated by the master between communication points (l1_pneumatic_cosim.master.model_exchange).

    sim = CoSimulation(
        fmus={"plant": "PneumaticActuator.fmu", "controller": "PIDController.fmu"},
        connections=[("plant.y", "controller.y"), ("controller.u", "plant.u"),
                     ("y_ref", "controller.y_ref"), ...],
        signals={"y_ref": lambda t: 0.05 * np.sin(t), ...},   # vectorised functions of t
        parameters={"controller.Kd": 0.0},
        record=["controller.I"],
        step=1e-3, stop=15.0)
    result = sim.run()          # numpy structured array, one row per communication point

Many runs of the same FMUs (sweeps) keep one instance set loaded and reset it with fmi2Reset
between runs, which gives the same trajectories, bit for bit, as fresh instances:

    with sim:                   # open(): extract, load and instantiate once
        a = sim.run()
        b = sim.rerun(parameters={"controller.Kd": 5.0}, signals={"y_ref": 0.0}, stop=5.0)

Sources of a connection are FMU outputs ("role.variable") or external signals (a name in
`signals`, evaluated for the whole time grid before the run); targets are FMU inputs. At each
communication point t_k the master reads outputs and sets inputs in an order derived from the
FMUs' ModelStructure (`evaluation_order`): an output is read only after every input it depends
on (direct feedthrough) has been set to its value of t_k, an input is set once its source has
been read. This is a topological order of the variable graph; a cycle in it is an algebraic
loop and raises AlgebraicLoopError naming its variables. Then every FMU steps over
[t_k, t_k + h]; the last point t_N is recorded but not stepped from. For plant + controller
this gives the order of docs/model.md section 4: plant F_ext; read the plant; set the controller's reference and
measurements; read u; set the plant's u; doStep both.

Every value of point k lives in row k of one preallocated float64 matrix (time, the signals,
then the variables read from the FMUs): fmi2GetReal writes straight into the current row,
fmi2SetReal reads straight from it, so nothing is allocated and nothing is looked up by name
while stepping. The result is a structured view of that matrix. FMU errors (any status worse
than fmi2Warning) stop the run with a CosimError of one line: the FMU, the call, the time and
the FMU's own log message.

The stepping loop has two implementations of the same call plan (`kernel`): "python", the
reference, a loop over prebuilt ctypes calls (2-3 us of overhead per step), and "c", the
kernel of cosim/master/kernel/stepper.c (compiled on first use, see l1_pneumatic_cosim.master.kernel), which makes the
same FMI calls with the same arguments in C for a chunk of points per call: the trajectories
are identical bit for bit. "auto" (the default; $COSIM_KERNEL overrides it) uses the C kernel
when it can be built and falls back to Python with a KernelWarning otherwise (no C compiler,
e.g. a wheel install on a machine without one); RunInfo.kernel says which loop ran and
RunInfo.kernel_reason why it was Python (metrics.json: "kernel", "kernel_reason").

The FMUs are loaded and their log messages routed by l1_pneumatic_cosim.master.instance, the evaluation order
comes from l1_pneumatic_cosim.master.ordering.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.master import kernel as ckernel
from l1_pneumatic_cosim.master.instance import FMUDescription, FMUInstance, Variable
from l1_pneumatic_cosim.master.model_exchange import CVODE_STAND_IN, MEInstance, ModelExchange
from l1_pneumatic_cosim.master.ordering import Batch, evaluation_order, split_ref
from l1_pneumatic_cosim.master.plan import RunPlan, Signal, add_recorded_reads
from l1_pneumatic_cosim.recording import write_csv

TIME_RTOL = 1e-9


KERNELS = ("auto", "c", "python")
KERNEL_ENV_VAR = "COSIM_KERNEL"


# --- the master --------------------------------------------------------------------------------

@dataclass
class RunInfo:
    steps: int = 0
    wall_time_s: float = 0.0          # the stepping loop only
    setup_time_s: float = 0.0         # loading, instantiation, initialisation
    warnings: list[str] = field(default_factory=list)
    kernel: str = ""                  # the stepping loop that ran: "c" or "python"
    kernel_reason: str = ""           # why "python" ran: kernel="python" asked for, or why the C kernel is unavailable
    me_integrators: dict[str, str] = field(default_factory=dict)   # ME role -> "dopri5" (the kernel's) or "cvode"

    @property
    def steps_per_s(self) -> float:
        return self.steps / self.wall_time_s if self.wall_time_s > 0 else math.inf




class CoSimulation:
    """A fixed-step co-simulation of several FMUs (see the module docstring).

    fmus:        role -> path of a co-simulation FMU (role names are the prefixes used below)
    connections: (source, target) pairs; source "role.output" or a signal name, target "role.input"
    signals:     name -> a vectorised function of the time grid, an array over it, or a constant
    parameters:  "role.parameter" -> value (a number or its text), set before initialisation
    record:      extra "role.variable" (Real) to record; connected outputs are always recorded
    input_derivatives: signal name -> its time derivative (a Signal): wherever the signal feeds
                 an input of an FMU that can interpolate inputs (canInterpolateInputs), the
                 master passes the derivative at t_k with fmi2SetRealInputDerivatives (order 1)
                 right after setting the input, so the FMU integrates the input as
                 x(t_k) + x'(t_k) (t - t_k) over the step instead of holding it; recorded as
                 the column "der(name)"
    model_exchange: role -> a relative tolerance or a ModelExchange (tolerance, integrator): that
                 FMU runs as Model Exchange, integrated by the master between communication
                 points (l1_pneumatic_cosim.master.model_exchange: Dormand-Prince in C, or fmpy's CVode)
    events:      (t, "role.parameter", value): a tunable parameter set at the communication
                 point t, after that point's outputs are read and inputs set, before its doStep
                 (so the step from t on uses the new value; everything up to t is unchanged)
    kernel:      the stepping loop, "auto" (default: $COSIM_KERNEL, else "auto"), "c" or "python"
                 (see the module docstring); the attribute can be changed before run()
    descriptions: role -> the FMUDescription of that role's file, if already read: the master
                 then reads no modelDescription.xml again
    """

    def __init__(self, fmus: Mapping[str, str | Path], connections: Sequence[tuple[str, str]],
                 signals: Mapping[str, Signal] | None = None, parameters: Mapping[str, object] | None = None,
                 record: Sequence[str] = (), step: float = 1e-3, stop: float = 15.0, start: float = 0.0,
                 kernel: str | None = None, input_derivatives: Mapping[str, Signal] | None = None,
                 events: Sequence[tuple[float, str, object]] = (), model_exchange: Mapping[str, float | ModelExchange] | None = None,
                 descriptions: Mapping[str, FMUDescription] | None = None):
        self.kernel = kernel or os.environ.get(KERNEL_ENV_VAR) or "auto"
        _check_kernel(self.kernel)
        self.fmu_paths = {role: Path(p) for role, p in fmus.items()}
        self._descriptions = {role: d for role, d in (descriptions or {}).items()
                              if role in self.fmu_paths and Path(d.path).resolve() == self.fmu_paths[role].resolve()}
        self.connections = [tuple(c) for c in connections]
        self.signals = dict(signals or {})
        self.parameters = dict(parameters or {})
        self.record = list(record)
        self.input_derivatives = dict(input_derivatives or {})
        self.events = [(float(t), ref, value) for t, ref, value in events]
        self.model_exchange = {role: m if isinstance(m, ModelExchange) else ModelExchange(rel_tol=float(m))
                               for role, m in (model_exchange or {}).items()}
        for role in self.model_exchange:
            if role not in self.fmu_paths:
                raise CosimError(f"model_exchange names an unknown FMU {role!r}; FMUs: {', '.join(self.fmu_paths)}")
        self._set_grid(start, stop, step)
        self._check_signal_names()
        self._check_parameter_syntax()
        self.info = RunInfo()
        self._inst: dict[str, FMUInstance] | None = None   # kept between runs by open()
        self._used = False                                 # the kept instances need fmi2Reset

    def _set_grid(self, start: float, stop: float, step: float) -> None:
        if not (step > 0 and math.isfinite(step)):
            raise CosimError(f"communication step must be positive, got {step}")
        if not (stop > start):
            raise CosimError(f"stop time {stop} must be after the start time {start}")
        n = round((stop - start) / step)
        if abs(n * step - (stop - start)) > TIME_RTOL * max(1.0, abs(stop)):
            raise CosimError(f"the interval [{start}, {stop}] is not a whole number of steps of {step}")
        self.start, self.stop, self.step, self.n_steps = float(start), float(stop), float(step), int(n)

    def _check_signal_names(self) -> None:
        for name in self.signals:
            if "." in name or name == "time":
                raise CosimError(f"signal name {name!r} must not contain '.' nor be 'time'")
        for name in self.input_derivatives:
            if name not in self.signals:
                raise CosimError(f"input derivative of {name!r}, which is not a signal "
                                 f"(signals: {', '.join(self.signals) or 'none'})")

    def _check_parameter_syntax(self) -> None:
        for ref in [*self.parameters, *(ref for _, ref, _ in self.events)]:
            role, _ = split_ref(ref)
            if role not in self.fmu_paths:
                raise CosimError(f"unknown FMU {role!r} in {ref!r}; FMUs: {', '.join(self.fmu_paths)}")

    def event_points(self) -> dict[int, list[tuple[str, object]]]:
        """The events by communication point index (CosimError for a time off the grid)."""
        out: dict[int, list[tuple[str, object]]] = {}
        for t, ref, value in sorted(self.events, key=lambda e: e[0]):
            k = round((t - self.start) / self.step)
            if not (0 <= k <= self.n_steps) or abs(self.start + k * self.step - t) > TIME_RTOL * max(1.0, abs(t)):
                raise CosimError(f"--at {t:g}: not a communication point of [{self.start:g}, {self.stop:g}] "
                                 f"at steps of {self.step:g} s")
            if k == self.n_steps:
                raise CosimError(f"--at {t:g}: the last communication point has no step after it")
            out.setdefault(k, []).append((ref, value))
        return out

    # -- static checks from the model descriptions, shared by run() and schedule()
    def _resolve(self, inst: Mapping[str, FMUDescription]) -> list[Batch]:
        targets = set()
        for src, dst in self.connections:
            role, name = split_ref(dst)
            var = self._var(inst, role, name)
            if var.causality != "input":
                raise CosimError(f"connection target {dst} is not an input (it is a {var.causality})")
            if dst in targets:
                raise CosimError(f"input {dst} has more than one source")
            targets.add(dst)
            if var.type != "Real":
                raise CosimError(f"{dst} is {var.type}: only Real connections are supported")
            if src in self.signals:
                continue
            if "." not in src:
                raise CosimError(f"connection source {src!r} is neither an output 'role.variable' nor a signal "
                                 f"(signals: {', '.join(self.signals) or 'none'})")
            srole, sname = split_ref(src)
            svar = self._var(inst, srole, sname)
            if svar.causality != "output":
                raise CosimError(f"connection source {src} is neither an output nor a signal "
                                 f"(signals: {', '.join(self.signals) or 'none'})")
            if svar.type != "Real":
                raise CosimError(f"{src} is {svar.type}: only Real connections are supported")
        for ref in self.record:
            role, name = split_ref(ref)
            if self._var(inst, role, name).type != "Real":
                raise CosimError(f"{ref}: only Real variables can be recorded")
        for _, ref, value in self.events:
            role, name = split_ref(ref)
            self._var(inst, role, name)
            inst[role].convert(name, value)
            inst[role].check_tunable(name)
        self.event_points()
        feed = {role: i.feedthrough for role, i in inst.items()}
        batches = evaluation_order(feed, self.connections, self.signals, self.record, list(inst),
                                   {role: list(i.variables) for role, i in inst.items()})
        return add_recorded_reads(batches, self.record)

    def _cvode_fallback(self) -> bool:
        """Whether a Model Exchange FMU picks its integrator ("auto": fmpy's CVode without the kernel)."""
        return any(m.integrator == "auto" for m in self.model_exchange.values())

    def _load(self, role: str, path: Path) -> FMUInstance:
        """A co-simulation instance, or a Model Exchange one integrated by the master."""
        known = self._descriptions.get(role)
        md = known.md if known is not None else None
        if role in self.model_exchange:
            return MEInstance(role, path, self.model_exchange[role], md=md)
        return FMUInstance(role, path, md=md)

    @staticmethod
    def _var(inst: Mapping[str, FMUDescription], role: str, name: str) -> Variable:
        if role not in inst:
            raise CosimError(f"unknown FMU {role!r} in {role}.{name}; FMUs: {', '.join(inst)}")
        return inst[role].variable(name)

    def schedule(self) -> list[Batch]:
        """The get/set calls of every communication point, in order (after them come the
        doSteps of all FMUs), derived from the model descriptions alone."""
        return self._resolve({role: self._descriptions.get(role) or FMUDescription(role, p)
                              for role, p in self.fmu_paths.items()})

    # -- reusing one instance set for several runs
    def open(self) -> "CoSimulation":
        """Loads the FMUs (extract, load, instantiate) and keeps them for the runs that follow:
        each run() then starts from fmi2Reset instead of loading the FMUs again, and gives
        the same result, bit for bit, as a fresh CoSimulation with the same settings.
        close() (or the end of a `with` block) frees them. Returns self."""
        if self._inst is None:
            self.schedule()              # wiring errors before anything is loaded
            if self.kernel == "auto":    # the fallback said before a Model Exchange FMU's, in one warning
                _kernel_choice(self.kernel, self._cvode_fallback())
            inst: dict[str, FMUInstance] = {}
            try:
                for role, path in self.fmu_paths.items():
                    inst[role] = self._load(role, path)
            except BaseException:
                for i in inst.values():
                    i.close()
                raise
            self._inst, self._used = inst, False
        return self

    @property
    def is_open(self) -> bool:
        return self._inst is not None

    def close(self) -> None:
        """Frees the instances kept by open() (nothing to do otherwise)."""
        inst, self._inst = self._inst, None
        for i in (inst or {}).values():
            i.close()

    def __enter__(self) -> "CoSimulation":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def reset(self) -> None:
        """fmi2Reset on every kept instance (after fmi2Terminate): back to the state right
        after instantiation, every parameter at its start value. run() does this itself
        before each run but the first, so calling it is only needed to leave an FMU's error
        state early. A failing reset frees the instances (the next run loads them again)."""
        if self._inst is None:
            return
        try:
            for i in self._inst.values():
                i.terminate()
                i.reset()
        except CosimError:
            self.close()
            raise
        self._used = False

    def rerun(self, parameters: Mapping[str, object] | None = None, signals: Mapping[str, Signal] | None = None,
              *, start: float | None = None, stop: float | None = None, step: float | None = None,
              input_derivatives: Mapping[str, Signal] | None = None,
              events: Sequence[tuple[float, str, object]] | None = None,
              progress: Callable[[int, int], None] | None = None, chunk: int = 1000) -> np.ndarray:
        """Runs again on the kept instance set (opening it first if needed) after fmi2Reset.

        parameters: the complete set of this run ("role.parameter" -> value), replacing
                    self.parameters (those not given keep the FMUs' start values, as in a
                    fresh CoSimulation); None keeps the current ones
        signals:    replace the signals of the same name (new names are added)
        start, stop, step: a new time grid (default: unchanged)
        input_derivatives, events: replace the current ones (None: unchanged; a signal replaced
                    without a new derivative loses its old one, it is held)
        """
        saved = (self.parameters, self.signals, self.start, self.stop, self.step, self.n_steps,
                 self.input_derivatives, self.events)
        try:
            if input_derivatives is not None:
                self.input_derivatives = dict(input_derivatives)
            elif signals:
                self.input_derivatives = {k: v for k, v in self.input_derivatives.items() if k not in signals}
            if events is not None:
                self.events = [(float(t), ref, value) for t, ref, value in events]
            if parameters is not None or events is not None:
                if parameters is not None:
                    self.parameters = dict(parameters)
                self._check_parameter_syntax()
            if signals or input_derivatives is not None:
                self.signals = {**self.signals, **(signals or {})}
                self._check_signal_names()
            if start is not None or stop is not None or step is not None:
                self._set_grid(self.start if start is None else start, self.stop if stop is None else stop,
                               self.step if step is None else step)
        except CosimError:     # nothing changes
            (self.parameters, self.signals, self.start, self.stop, self.step, self.n_steps,
             self.input_derivatives, self.events) = saved
            raise
        self.open()
        return self.run(progress=progress, chunk=chunk)

    # -- running
    def run(self, progress: Callable[[int, int], None] | None = None, chunk: int = 1000,
            csv: str | Path | None = None) -> np.ndarray:
        """Runs start -> stop and returns the recorded values (structured array, one row per
        communication point t_k = start + k*step, k = 0..n_steps; fields "time", the signal
        names and "role.variable"), also written to `csv` if given. progress(k, n_steps) is
        called every `chunk` steps. Timings and warnings: self.info.

        Without open() the FMUs are loaded for this run and freed after it; with open() the
        kept instances are used (reset first if they have run before) and stay loaded."""
        t_setup = time.perf_counter()
        keep = self._inst is not None
        if not keep:
            self.schedule()              # wiring errors before anything is loaded
        run_c, why_python = _kernel_choice(self.kernel, self._cvode_fallback())
        inst: dict[str, FMUInstance] = self._inst if keep else {}
        ok = False
        try:
            if keep:
                if self._used:
                    self.reset()
                    inst = self._inst
                self._used = True
            else:
                for role, path in self.fmu_paths.items():
                    inst[role] = self._load(role, path)
            batches = self._resolve(inst)
            params: dict[str, dict] = {role: {} for role in inst}
            for ref, value in self.parameters.items():
                role, name = split_ref(ref)
                inst[role].convert(name, value)     # unknown names fail before any FMU call
                params[role][name] = value
            for role, i in inst.items():
                i.setup(self.start, self.stop, params[role])
            plan = RunPlan(self, inst, batches)
            self.info = RunInfo(setup_time_s=time.perf_counter() - t_setup, kernel="c" if run_c else "python",
                                kernel_reason=why_python,
                                me_integrators={r: i.integrator for r, i in inst.items() if hasattr(i, "integrator")})
            t0 = time.perf_counter()
            (plan.execute_c if run_c else plan.execute)(progress, chunk)
            self.info.wall_time_s = time.perf_counter() - t0
            self.info.steps = self.n_steps
            self.info.warnings = [f"{i.label}: {m}" for i in inst.values() for s, _, m in i.log if s == 1]
            ok = True
        finally:
            if not keep:
                for i in inst.values():
                    i.close()
            elif ok:
                for i in inst.values():
                    i.terminate()
        result = plan.result()
        if csv is not None:
            write_csv(result, csv)
        return result


def _check_kernel(kernel: str) -> None:
    if kernel not in KERNELS:
        raise CosimError(f"unknown kernel {kernel!r}; choose from {', '.join(KERNELS)}")


def announce_kernel(kernel: str = "auto", model_exchange: bool = False) -> None:
    """Warns here, once, if the runs will step in Python (KernelWarning), and with model_exchange
    that fmpy's CVode integrates the Model Exchange plant: for a command whose runs go to worker
    processes, which do not warn."""
    _kernel_choice(kernel, model_exchange)


def _kernel_choice(kernel: str, model_exchange: bool = False) -> tuple[bool, str]:
    """(whether to run the C kernel, building it on first use; why not: "" when it runs,
    recorded as RunInfo.kernel_reason). "c" without one is a CosimError; "auto" falls back to
    Python, with a KernelWarning once per reason, which also names fmpy's CVode where an "auto"
    Model Exchange FMU will fall back to it (model_exchange), so that the run warns once."""
    _check_kernel(kernel)
    if kernel == "python":
        return False, "the Python loop was asked for (kernel='python')"
    try:
        ckernel.load()
        return True, ""
    except ckernel.KernelUnavailable as e:
        if kernel == "c":
            raise CosimError(f"the C stepping kernel is not available: {e}") from e
        ckernel.warn_unavailable(e, ["the Python loop", *([CVODE_STAND_IN] if model_exchange else [])], stacklevel=3)
        return False, f"the C stepping kernel is not available: {e}"
