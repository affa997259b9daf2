"""A run's plan, computed once before its first step: the columns of the record matrix
(Layout), the get/set calls of a communication point (PlannedCall), the doSteps (PlannedStep),
and the matrix they read and write (RunPlan), which the Python loop and the C kernel both
execute (l1_pneumatic_cosim.master.cosimulation).
"""
from __future__ import annotations

from ctypes import byref, c_double, c_int, c_size_t, c_uint, c_void_p
from dataclasses import dataclass
from functools import cached_property
from typing import Callable, Iterable, Mapping

import numpy as np

from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.master import kernel as ckernel
from l1_pneumatic_cosim.master.instance import FMUInstance, RawCall
from l1_pneumatic_cosim.master.ordering import Batch, split_ref

#: an external signal: a function of the time vector, an array over the grid, or a constant
Signal = Callable[[np.ndarray], np.ndarray] | np.ndarray | float


def add_recorded_reads(batches: list[Batch], record: Iterable[str]) -> list[Batch]:
    """Appends the reads of recorded variables that the order does not read anyway (locals,
    parameters, inputs, unconnected outputs are already in it): at the end of the point, after
    every input of their FMU is set, joined to the FMU's last call if that is a read."""
    batches = list(batches)
    read = {(b.role, n) for b in batches if b.kind == "get" for n in b.names}
    extra: dict[str, list[str]] = {}
    for ref in record:
        role, name = split_ref(ref)
        if (role, name) not in read and name not in extra.get(role, []):
            extra.setdefault(role, []).append(name)
    for role, names in extra.items():
        last = max((i for i, b in enumerate(batches) if b.role == role), default=None)
        if last is not None and batches[last].kind == "get":
            batches[last] = Batch("get", role, batches[last].names + tuple(names))
        else:
            batches.append(Batch("get", role, tuple(names)))
    return batches


@dataclass(frozen=True)
class Layout:
    """The columns of the record matrix, laid out in one place: time, the signals, the
    derivatives of the signals that have them, then the variables of each read in order. The
    signals are ordered by the call that sets them (unused ones first), so that the inputs of a
    call usually sit side by side in the row, whatever their sources: one call each."""
    columns: list[str]
    signals: list[str]                              # in column order
    derived: dict[str, list[tuple[str, str]]]       # signal -> the (role, input) its derivative goes to
    sources: dict[tuple[str, str], str]             # (role, input) -> its source

    @classmethod
    def of(cls, sim, inst: Mapping[str, FMUInstance], batches: list[Batch]) -> "Layout":
        """The layout of `sim` (the CoSimulation being run) with its instances and call batches."""
        sources = {split_ref(dst): src for src, dst in sim.connections}
        first_use: dict[str, int] = {}
        for i, b in enumerate(batches):
            for n in b.names if b.kind == "set" else ():
                src = sources[(b.role, n)]
                if src in sim.signals:
                    first_use.setdefault(src, i)
        signals = sorted(sim.signals, key=lambda s: first_use.get(s, -1))
        # derivatives of the signals that feed an input of an FMU that interpolates inputs
        derived: dict[str, list[tuple[str, str]]] = {src: [] for src in sim.input_derivatives}
        for src, dst in sim.connections:
            role, name = split_ref(dst)
            if src in derived and inst[role].can_interpolate_inputs:
                derived[src].append((role, name))
        derived = {src: targets for src, targets in derived.items() if targets}
        columns = ["time", *signals, *(f"der({s})" for s in derived)]
        for b in batches:
            if b.kind == "get":
                columns += [f"{b.role}.{n}" for n in b.names]
        return cls(columns, signals, derived, sources)

    @cached_property
    def index(self) -> dict[str, int]:
        return {c: i for i, c in enumerate(self.columns)}


@dataclass(frozen=True)
class PlannedCall:
    """One FMI call of every communication point: a get or set of `nvr` values at `column`
    of the current row (fmi2GetReal / fmi2SetReal, fmi3GetFloat64 / fmi3SetFloat64), or
    first-order input derivatives ("der": fmi2SetRealInputDerivatives, the values at `column`)."""
    kind: str                       # "get", "set" or "der"
    call: RawCall
    vrs: object                     # c_uint array
    column: int
    fmu: FMUInstance
    label: str                      # the call with its variables, for messages
    orders: object = None           # "der": c_int array of the derivative orders

    @property
    def nvr(self) -> int:
        return len(self.vrs)

    @property
    def value_length(self) -> bool:
        """Whether the value array's length follows it (FMI 3.0 get / set)."""
        return self.kind != "der" and self.call.values_take_length


@dataclass(frozen=True)
class PlannedStep:
    """One FMU's doStep of every communication point but the last."""
    call: RawCall
    fmu: FMUInstance
    signature: int                  # 2: fmi2DoStep's (also the ME steppers'), 3: fmi3DoStep's
    flags: tuple = ()               # fmi3DoStep's out arguments (by reference)


def _runs(pairs: list[tuple[int, str]]) -> list[tuple[int, list[str]]]:
    """(column, name) pairs grouped into runs of consecutive columns: one call each."""
    runs: list[tuple[int, list[str]]] = []
    for c, n in pairs:
        if runs and c == runs[-1][0] + len(runs[-1][1]):
            runs[-1][1].append(n)
        else:
            runs.append((c, [n]))
    return runs


def _plan_calls(inst: Mapping[str, FMUInstance], batches: list[Batch], layout: Layout) -> list[PlannedCall]:
    """The calls of one communication point, in order: one per run of consecutive columns of
    each batch, then after a set the derivatives of the inputs it set, one call each."""
    col, sources = layout.index, layout.sources
    calls: list[PlannedCall] = []
    for b in batches:
        fmu = inst[b.role]
        if b.kind == "get":
            pairs = [(col[f"{b.role}.{n}"], n) for n in b.names]
        else:
            pairs = sorted((col[sources[(b.role, n)]], n) for n in b.names)
        raw = fmu.raw[b.kind]
        for c, names in _runs(pairs):
            vrs = (c_uint * len(names))(*[fmu.variables[n].vr for n in names])
            calls.append(PlannedCall(b.kind, raw, vrs, c, fmu, f"{raw.name}({', '.join(names)})"))
        if b.kind == "set":
            for n in b.names:
                src = sources[(b.role, n)]
                if (b.role, n) in layout.derived.get(src, ()):
                    der = fmu.raw["der"]
                    calls.append(PlannedCall("der", der, (c_uint * 1)(fmu.variables[n].vr), col[f"der({src})"], fmu,
                                             f"{der.name}({n})", orders=(c_int * 1)(1)))
    return calls


def _plan_steps(inst: Mapping[str, FMUInstance]) -> list[PlannedStep]:
    steps = []
    for f in inst.values():
        # fmi3DoStep also reports events, termination, early return, the last successful time
        flags = tuple(byref(x) for x in (c_int(), c_int(), c_int(), c_double())) if f.step_signature == 3 else ()
        steps.append(PlannedStep(f.raw["step"], f, f.step_signature, flags))
    return steps


class RunPlan:
    """The precomputed per-step work: the row layout (Layout), the calls of a point
    (PlannedCall), the doSteps (PlannedStep), and the matrix they read and write."""

    def __init__(self, sim, inst: Mapping[str, FMUInstance], batches: list[Batch]):
        self.sim, self.inst = sim, inst
        n_rows = sim.n_steps + 1
        self.times = sim.start + np.arange(n_rows) * sim.step
        self.layout = layout = Layout.of(sim, inst, batches)
        self.batches, self.columns = batches, layout.columns
        col = layout.index
        self.data = np.zeros((n_rows, len(self.columns)))
        self.data[:, 0] = self.times
        for name in layout.signals:
            self.data[:, col[name]] = self._evaluate(name, sim.signals[name])
        for name in layout.derived:
            self.data[:, col[f"der({name})"]] = self._evaluate(f"der({name})", sim.input_derivatives[name])
        self.events = sim.event_points()
        self.calls = _plan_calls(inst, batches, layout)
        self.steps = _plan_steps(inst)
        #: who made the i-th call of a point (then the doSteps), for messages
        self.callers = [(c.fmu, c.label) for c in self.calls] + [(s.fmu, s.call.name) for s in self.steps]

    def _python_calls(self) -> list[tuple]:
        """The calls as the Python loop makes them: (function, the arguments before the value
        pointer, the pointer, the arguments after it, the byte offset of the values in a row,
        the index of the call); the pointer is moved to the current row before each call,
        which then writes or reads the row in place."""
        out = []
        for i, c in enumerate(self.calls):
            nvr = c_size_t(c.nvr)
            head = (c.call.component, c.vrs, nvr) + ((c.orders,) if c.kind == "der" else ())
            tail = (nvr,) if c.value_length else ()
            out.append((c.call.function, head, c_void_p(), tail, 8 * c.column, i))
        return out

    def _evaluate(self, name: str, sig: Signal) -> np.ndarray:
        values = sig(self.times) if callable(sig) else sig
        values = np.broadcast_to(np.asarray(values, dtype=float), self.times.shape)
        if not np.all(np.isfinite(values)):
            raise CosimError(f"signal {name} is not finite on the time grid")
        return values

    def _apply_events(self, k: int) -> None:
        """The parameter changes of point k, between its calls and its doStep."""
        for ref, value in self.events.get(k, ()):
            role, name = split_ref(ref)
            self.inst[role].set_parameter(name, value, t=float(self.times[k]))

    def execute(self, progress, chunk: int, first: int = 0, last: int | None = None) -> None:
        """The reference loop over the points first..last-1 (default: all)."""
        data, times = self.data, self.times.tolist()
        base, stride = data.ctypes.data, data.strides[0]
        calls, events, callers = self._python_calls(), self.events, self.callers
        steps = [(s.call.function, s.call.component, s.flags, len(calls) + j) for j, s in enumerate(self.steps)]
        t, h, no_set_prior = c_double(), c_double(self.sim.step), c_int(1)
        n = self.sim.n_steps
        last = n + 1 if last is None else last
        chunk = max(1, int(chunk))
        for start in range(first, last, chunk):
            for k in range(start, min(start + chunk, last)):
                row = base + k * stride
                for fn, head, ptr, tail, offset, i in calls:
                    ptr.value = row + offset
                    status = fn(*head, ptr, *tail)
                    if status:
                        self._status(status, callers[i], times[k])
                if k == n:
                    break
                if k in events:
                    self._apply_events(k)
                t.value = times[k]
                for do_step, comp, flags, i in steps:
                    status = do_step(comp, t, h, no_set_prior, *flags)
                    if status:
                        self._status(status, callers[i], times[k])
            if progress is not None:
                progress(min(start + chunk, last, n), n)

    def _kernel_calls(self):
        """The calls and doSteps as the C kernel's arrays (l1_pneumatic_cosim.master.kernel.Call / Step)."""
        kinds = {"get": ckernel.CALL_GET_REAL, "set": ckernel.CALL_SET_REAL,
                 "der": ckernel.CALL_SET_REAL_INPUT_DERIVATIVES}
        calls = (ckernel.Call * max(1, len(self.calls)))()
        for out, c in zip(calls, self.calls):
            out.function = ckernel.function_address(c.call.function)
            out.component = c.call.component.value
            out.vrs = c.vrs
            out.nvr = c.nvr
            out.orders = c.orders
            out.column = c.column
            out.kind = kinds[c.kind] + (ckernel.FMI3_CALL_OFFSET if c.value_length else 0)
        steps = (ckernel.Step * len(self.steps))()
        for out, s in zip(steps, self.steps):
            out.function = ckernel.function_address(s.call.function)
            out.component = s.call.component.value
            out.fmi_version = s.signature
        return calls, steps

    def execute_c(self, progress, chunk: int) -> None:
        """The same loop in the C kernel (cosim/master/kernel/stepper.c), `chunk` points per call."""
        run_plan = ckernel.load()
        calls, steps = self._kernel_calls()
        data, times = self.data, self.times
        assert data.flags.c_contiguous and times.flags.c_contiguous and data.dtype == times.dtype == np.float64
        n_points = self.sim.n_steps + 1
        n = self.sim.n_steps
        chunk = max(1, int(chunk))
        fail = ckernel.Failure()
        args = (calls, len(self.calls), steps, len(self.steps), data.ctypes.data, data.shape[1],
                times.ctypes.data, n_points, self.sim.step)
        # an event point is run by the Python loop (its parameter change sits between the calls
        # and the doStep); the stretches between them by the kernel
        bounds = [0, *sorted(k for k in self.events), n_points]
        for lo, hi in zip(bounds, bounds[1:]):
            begin = lo
            if lo in self.events:
                self.execute(None, 1, lo, lo + 1)
                begin = lo + 1
            for first in range(begin, hi, chunk):
                last = min(first + chunk, hi)
                status = run_plan(*args, first, last, byref(fail))
                if status:
                    self._status(fail.status, self.callers[fail.call], float(times[fail.point]))
                if progress is not None:
                    progress(min(last, n), n)

    @staticmethod
    def _status(status: int, who, t: float) -> None:
        fmu, call = who
        if status == 1:   # fmi2Warning: the call did its job; the message stays in the log
            return
        raise fmu.error(call, status, t)

    def result(self) -> np.ndarray:
        dtype = np.dtype([(c, np.float64) for c in self.columns])
        return self.data.view(dtype).reshape(self.data.shape[0])
