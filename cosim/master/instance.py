"""One co-simulation FMU, FMI 2.0 or 3.0, loaded with fmpy: its variable table (Variable,
FMUDescription, read from modelDescription.xml; FMI 3.0's Float64 / Int32 are listed as Real /
Integer, the types the master works with), its instance (FMUInstance: extract, load,
instantiate, set-up, reset, close, and the raw C functions the master steps with), the routing
of every instance's log messages to its own log.
"""
from __future__ import annotations

import contextlib
import itertools
import os
import shutil
import tempfile
import threading
from collections import deque
from ctypes import byref, c_int, c_void_p
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE)

from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.master.fmi_versions import FMI2, Fmi2, adapter

STATUS_NAMES = FMI2.status_names
#: FMI 3.0 type -> the FMI 2.0 type the master treats it as
_TYPES = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean", "String": "String",
          "Enumeration": "Enumeration"}


# --- loading a shared library with fmpy --------------------------------------------------------
#
# fmpy loads an FMU's library with the process's working directory changed to the library's
# folder and back (fmpy.fmi1._FMU.__init__): two threads loading at once (a Dask worker with
# several threads) can leave the process in another instance's folder, deleted when that
# instance closes, and a failed load leaves it there too. So loads take turns, and the working
# directory is put back whatever happens.

_LOADING = threading.Lock()
# fmpy's read_model_description validates against the XML Schema with lxml: two threads doing
# it at once (a Dask worker with two threads) once left one of them spinning in libxml2's schema
# validation, at 100 % CPU for good; so reads take turns too (they take milliseconds).
_READING = threading.Lock()


def _reset_locks() -> None:
    """In a forked child: another thread may have held a lock at the fork."""
    global _LOADING, _READING
    _LOADING, _READING = threading.Lock(), threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_reset_locks)


def read_description(path: Path):
    """fmpy's ModelDescription of the FMU file at path (validated), one thread at a time."""
    with _READING:
        return read_model_description(str(path))


@contextlib.contextmanager
def fmpy_loading():
    """Holds the loading lock and restores the working directory at the end."""
    with _LOADING:
        try:
            cwd = os.getcwd()
        except OSError:                 # already gone: nothing to put back
            cwd = None
        try:
            yield
        finally:
            if cwd is not None:
                with contextlib.suppress(OSError):     # removed meanwhile: leave it
                    os.chdir(cwd)


# --- FMU log messages --------------------------------------------------------------------------
#
# fmpy formats the FMU's variadic log messages in a small C proxy (fmpy.logging.addLoggerProxy)
# that holds ONE process-wide Python logger. So every instance created here gets its own
# callbacks struct with the same dispatching logger, and its componentEnvironment set to a key
# that routes the message to that instance's log. Messages of instances this module does not
# know (e.g. fmpy's own simulate_fmu after a master ran) are printed as fmpy does by default.

_LOGS: dict[int, "deque"] = {}
_log_keys = itertools.count(1)      # next() is atomic: instances may be made in several threads


def _dispatch_log(env, instance_name, status, category, message) -> None:
    log = _LOGS.get(env or 0)
    text = message.decode("utf-8", "replace") if message else ""
    if log is None:
        label = STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else str(status)
        print(f"[{label}] {text}")
        return
    log.append((int(status), category.decode("utf-8", "replace") if category else "", text))


_LOGGER = fmi2CallbackLoggerTYPE(_dispatch_log)


def _make_callbacks(log: deque) -> tuple[fmi2CallbackFunctions, int]:
    key = next(_log_keys)
    _LOGS[key] = log
    cb = fmi2CallbackFunctions()
    cb.logger = _LOGGER
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    cb.componentEnvironment = key
    from fmpy.logging import addLoggerProxy
    addLoggerProxy(byref(cb))
    return cb, key


# --- one FMU instance -------------------------------------------------------------------------

@dataclass(frozen=True)
class RawCall:
    """A C function the master steps with, and the first argument it takes (the FMU's
    component, or what stands in for it)."""
    function: object          # a ctypes function without argtypes
    component: c_void_p
    name: str                 # for messages: "fmi2GetReal", ...
    values_take_length: bool = False   # get/set: the value array's length follows it (FMI 3.0)


@dataclass
class Variable:
    name: str
    vr: int
    type: str            # Real, Integer, Boolean, String, Enumeration
    causality: str
    variability: str
    start: object = None
    items: dict[str, int] | None = None   # Enumeration: item name -> value
    min: float | None = None              # the declared range (the variable's, else its type's)
    max: float | None = None


def _items(v) -> dict[str, int] | None:
    declared = getattr(v, "declaredType", None)
    items = getattr(declared, "items", None) if v.type == "Enumeration" else None
    return {i.name: int(i.value) for i in items} if items else None


def _bound(v, which: str) -> float | None:
    """The variable's min or max attribute, else its declared type's; None where neither has one."""
    value = getattr(v, which, None)
    if value is None:
        value = getattr(getattr(v, "declaredType", None), which, None)
    return None if value is None or v.type not in ("Real", "Float64", "Integer", "Int32") else float(value)


class FMUDescription:
    """The variable table of an FMU, read from its modelDescription.xml with fmpy (md: that
    file's fmpy ModelDescription if already read, e.g. another FMUDescription's .md)."""

    def __init__(self, role: str, path: str | Path, md=None):
        self.role = role
        self.path = Path(path)
        if not self.path.is_file():
            raise CosimError(f"{role}: FMU not found: {self.path}")
        try:
            self.md = md if md is not None else read_description(self.path)
        except Exception as e:  # noqa: BLE001 - fmpy raises plain Exceptions
            raise CosimError(f"{role}: cannot read {self.path}: {' '.join(str(e).split())}") from e
        if self.md.coSimulation is None:
            raise CosimError(f"{role}: {self.path.name} is not a co-simulation FMU")
        self.model_name = self.md.modelName
        self.fmi: Fmi2 = adapter(self.md.fmiVersion)       # what differs between the versions
        self.fmi_version = self.fmi.version
        self.variables: dict[str, Variable] = {
            v.name: Variable(v.name, v.valueReference, _TYPES.get(v.type, v.type), v.causality, v.variability,
                             v.start, _items(v), _bound(v, "min"), _bound(v, "max"))
            for v in self.md.modelVariables}
        self.inputs = [v.name for v in self.md.modelVariables if v.causality == "input"]
        # direct feedthrough: output -> the inputs it depends on (no attribute: on all of them)
        self.feedthrough: dict[str, list[str]] = {}
        for unknown in self.md.outputs:
            deps = unknown.dependencies
            names = self.inputs if deps is None else [d.name for d in deps if d.causality == "input"]
            self.feedthrough[unknown.variable.name] = list(names)
        self.outputs = list(self.feedthrough)
        # inputs that may get first-order derivatives (fmi2SetRealInputDerivatives)
        self.can_interpolate_inputs = self.fmi.interpolates_inputs(self.md)

    @property
    def label(self) -> str:
        return f"{self.role} ({self.model_name})"

    def defaults(self) -> dict[str, float | int | bool]:
        """parameter -> its start value, converted to its type."""
        return {v.name: self.convert(v.name, v.start) for v in self.variables.values()
                if v.causality == "parameter" and v.start is not None}

    def check_tunable(self, name: str) -> None:
        """CosimError unless `name` is a parameter that may change during a run (tunable)."""
        var = self.variables.get(name)
        if var is None or var.causality != "parameter":
            raise CosimError(f"{self.role} has no parameter {name!r}; valid: {', '.join(self.parameter_names())}")
        if var.variability != "tunable":
            tunable = [v.name for v in self.variables.values() if v.variability == "tunable"]
            raise CosimError(f"{self.role}.{name} is not tunable ({var.variability}): it cannot change during a run; "
                             f"tunable: {', '.join(tunable) or 'none'}")

    def check_range(self, name: str, x) -> None:
        """CosimError if x lies outside the declared range of variable `name` (the FMU would
        refuse it at its first setter call; a sweep refuses it before its first run)."""
        var = self.variable(name)
        if var.min is not None and x < var.min:
            raise CosimError(f"{self.role}.{name} = {x:g} is outside its range: below its minimum {var.min:g}")
        if var.max is not None and x > var.max:
            raise CosimError(f"{self.role}.{name} = {x:g} is outside its range: above its maximum {var.max:g}")

    def parameter_names(self) -> list[str]:
        return [v.name for v in self.variables.values() if v.causality == "parameter"]

    def variable(self, name: str) -> Variable:
        try:
            return self.variables[name]
        except KeyError:
            raise CosimError(f"{self.label} has no variable {name!r}") from None

    def convert(self, name: str, value) -> float | int | bool:
        """value (a number or a string; an Enumeration's item also by name) converted to the type
        of parameter `name`."""
        var = self.variables.get(name)
        if var is None or var.causality != "parameter":
            raise CosimError(f"{self.role} has no parameter {name!r}; valid: {', '.join(self.parameter_names())}")
        if var.items and isinstance(value, str) and value.strip() in var.items:
            return var.items[value.strip()]
        try:
            if var.type == "Real":
                x = float(value)
            elif var.type in ("Integer", "Enumeration"):
                x = float(value)
                if not x.is_integer():
                    raise ValueError
                x = int(x)
            elif var.type == "Boolean":
                text = str(value).strip().lower()
                if text not in ("1", "0", "true", "false"):
                    raise ValueError
                x = text in ("1", "true")
            else:
                raise CosimError(f"{self.role}.{name}: {var.type} parameters are not supported")
        except (TypeError, ValueError, OverflowError):
            raise CosimError(f"{self.role}.{name} is {var.type}: cannot use {value!r}") from None
        if var.items and x not in var.items.values():
            raise CosimError(f"{self.role}.{name} = {value!r} is not an item: choose from "
                             + ", ".join(f"{v} ({k})" for k, v in var.items.items()))
        return x


class FMUInstance(FMUDescription):
    """One co-simulation FMU loaded with fmpy, with its variable table and raw C functions.

    Life cycle: __init__ (extract, load, instantiate) -> setup(params) -> ... -> close().
    The FMU's log messages (all statuses it reports) collect in `log`.
    """

    def __init__(self, role: str, path: str | Path, log_size: int = 200, md=None):
        self._unzipdir = None
        self.slave = None
        self._instantiated = self._initialized = False
        super().__init__(role, path, md)
        self.log: deque = deque(maxlen=log_size)
        self._unzipdir = tempfile.mkdtemp(prefix=f"cosim-{role}-")
        try:
            extract(str(self.path), unzipdir=self._unzipdir)
            self._instantiate(role)
            self._instantiated = True
        except Exception as e:  # noqa: BLE001
            self.close()
            raise CosimError(f"{self.label}: cannot load {self.path.name}: {self.last_error() or e}") from e
        component = c_void_p(self.slave.component)
        # Own function objects (not fmpy's, whose argtypes its wrappers rely on), without
        # argtypes: every argument is passed as a prebuilt ctypes object, the fastest ctypes call.
        self.raw: dict[str, RawCall] = {
            kind: RawCall(self._raw_function(name), component, name, self.fmi.values_take_length)
            for kind, name in self.fmi.step_calls.items() if name}
        #: the signature of raw["step"]: fmi2DoStep's (2) or fmi3DoStep's (3)
        self.step_signature = self.fmi.step_signature

    #: the interface whose model identifier is loaded
    INTERFACE = "coSimulation"

    def _instantiate(self, role: str) -> None:
        interface = getattr(self.md, self.INTERFACE)
        if interface is None:
            raise CosimError(f"it has no {self.INTERFACE} interface")
        with fmpy_loading():
            self.slave = self.fmi.slaves[self.INTERFACE](guid=self.md.guid, unzipDirectory=self._unzipdir,
                                                         instanceName=role, modelIdentifier=interface.modelIdentifier)
        self._callbacks, self._log_key = self.fmi.instantiate(self.slave, lambda: _make_callbacks(self.log),
                                                              self._log_plain)

    def _log_plain(self, env, status, category, message) -> None:
        text = message.decode("utf-8", "replace") if message else ""
        self.log.append((int(status), category.decode("utf-8", "replace") if category else "", text))

    def _raw_function(self, name: str):
        fn = self.slave.dll[name]
        fn.restype = c_int
        return fn

    # -- messages
    def last_error(self) -> str:
        """The FMU's latest log messages with a non-OK status, as one line."""
        msgs = [m for s, _, m in self.log if s != 0]
        return " | ".join(" ".join(m.split()) for m in msgs[-3:])

    def error(self, call: str, status: int, t: float | None = None) -> CosimError:
        name = self.fmi.status_name(status)
        at = "" if t is None else f" at t = {t:.6g} s"
        msg = self.last_error()
        return CosimError(f"{self.label}: {call} returned {name}{at}" + (f": {msg}" if msg else ""))

    def _call(self, call: str, fn, *args, t=None) -> None:
        """An fmpy wrapper call during set-up: FMI errors become CosimError."""
        try:
            status = fn(*args)
        except Exception as e:  # noqa: BLE001 - fmpy's FMICallException
            status = getattr(e, "status", 3)
            raise self.error(call, status, t) from e
        if isinstance(status, int) and status > 1:
            raise self.error(call, status, t)

    # -- set-up
    def set_parameter(self, name: str, value, t: float | None = None) -> None:
        """Sets a parameter: before initialisation any, during a run a tunable one (at time t)."""
        var = self.variables[name]
        x = self.convert(name, value)
        if self._initialized:
            self.check_tunable(name)
        setter, call = self.fmi.setters(self.slave)[var.type]
        self._call(f"{call}({name} = {x!r})", setter, [var.vr], [x], t=t)

    def setup(self, start: float, stop: float | None, parameters: Mapping[str, object]) -> None:
        before = self.fmi.before_parameters(self.slave, start, stop)
        if before is not None:
            self._call(*before)
        for name, value in parameters.items():
            self.set_parameter(name, value)
        self._call(*self.fmi.enter_initialization(self.slave, start, stop), t=start)
        self._call(f"{self.fmi.prefix}ExitInitializationMode", self.slave.exitInitializationMode, t=start)
        self._initialized = True

    def terminate(self) -> None:
        """fmi2Terminate after a run that is to be followed by fmi2Reset (errors ignored: an
        FMU in the error state refuses, and fmi2Reset leaves that state anyway)."""
        if self._initialized:
            try:
                self.slave.terminate()
            except Exception:  # noqa: BLE001
                pass
            self._initialized = False

    def reset(self) -> None:
        """fmi2Reset: back to the state right after fmi2Instantiate (every variable at its
        start value), ready for setup() with new parameters. The log is cleared."""
        self._call(f"{self.fmi.prefix}Reset", self.slave.reset)
        self._initialized = False
        self.log.clear()

    def close(self) -> None:
        """Terminate (if initialised and healthy), free the instance, unload, delete files."""
        s = self.slave
        if s is not None:
            if self._instantiated:
                if self._initialized:
                    try:
                        s.terminate()
                    except Exception:  # noqa: BLE001 - an FMU in the error state refuses
                        pass
                try:
                    s.freeInstance()
                except Exception:  # noqa: BLE001
                    pass
            try:
                s.freeLibrary()
            except Exception:  # noqa: BLE001
                pass
            self.slave = None
            self._instantiated = self._initialized = False
            self.raw = {}
        _LOGS.pop(getattr(self, "_log_key", None), None)
        if self._unzipdir:
            shutil.rmtree(self._unzipdir, ignore_errors=True)
            self._unzipdir = None
