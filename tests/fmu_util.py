"""A thin test-side driver for one FMU instance: plain fmpy FMU2Slave calls, no cosim code,
with the FMU's log messages captured so tests can check what an error said."""
from __future__ import annotations

import ctypes
import functools

import numpy as np

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy import calloc, free

STATUS = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"]

#: the L1 FMU's exact-state parameters (its defaults before variant 6 on bench sensing became the
#: default; l1_pneumatic_cosim.loop.controllers.EXACT_GAINS with sensing = 0): what a test of an exact-state law
#: (v and a as inputs) sets explicitly, FMU parameter names
EXACT_L1 = {"sensing": 0, "lambda": 2.5, "K_pc": 15.0, "Omega_n": 28.0, "obs_k": 0.0, "obs_c": 0.0}
#: the same as L1Params fields (lambda -> lam)
EXACT_L1_PARAMS = {"lam" if k == "lambda" else k: v for k, v in EXACT_L1.items()}
#: the former default controller: variant 5 on exact sensing
EXACT_V5 = {"variant": 5, **EXACT_L1}


@functools.lru_cache(maxsize=None)
def unpacked(path: str):
    """(model description, unzip folder) of an FMU, extracted once per test session."""
    return read_model_description(path), extract(path)


#: finite inputs, so accepted, with which a model's next step computes inf or NaN and fails: the
#: piston leaves the cylinder; the controllers' position errors overflow
ABSURD_INPUTS = {"PneumaticActuator": dict(F_ext=1e30),
                 "L1FuzzyController": dict(y_ref=1e308, y=-1e308),
                 "PIDController": dict(y_ref=1e308, y_ref_d=-1e308, y=-1e308)}


class Instance:
    """One instantiated FMU with its value references by name and the log it wrote."""

    def __init__(self, path, name: str = "inst", logging_on: bool = False):
        self.md, folder = unpacked(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.log: list[tuple[str, str, str]] = []  # (status, category, message)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._logger)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=folder,
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.slave.instantiate(callbacks=self._callbacks, loggingOn=logging_on)

    def _logger(self, env, name, status, category, message):
        self.log.append((STATUS[status], category.decode(), message.decode()))

    # --- convenience ------------------------------------------------------------------------
    def set(self, **values):
        reals = {}                                      # set together, in one call: a loop's inputs
        for name, value in values.items():
            if self.types[name] in ("Integer", "Enumeration"):   # FMI 2.0 sets enumerations as Integers
                self.slave.setInteger([self.vr[name]], [int(value)])
            elif self.types[name] == "Boolean":
                self.slave.setBoolean([self.vr[name]], [bool(value)])
            else:
                reals[self.vr[name]] = float(value)
        if reals:
            self.slave.setReal(list(reals), list(reals.values()))

    def get(self, *names) -> list[float]:
        return self.slave.getReal([self.vr[n] for n in names])

    def initialize(self, start: float = 0.0, **parameters):
        self.slave.setupExperiment(startTime=start)
        self.set(**parameters)
        self.slave.enterInitializationMode()
        self.slave.exitInitializationMode()
        return self

    def errors(self) -> list[str]:
        return [m for s, _, m in self.log if s in ("Error", "Discard")]

    def free(self):
        self.slave.freeInstance()


def held_input_events(u_signal, f_signal, t_end: float, hold: float):
    """The plant's inputs u and F_ext sampled every hold s up to t_end and held in between, as an
    fmpy input table with repeated time stamps at the switches (input events)."""
    tk = np.arange(int(round(t_end / hold)) + 1) * hold
    signal = np.zeros(2 * len(tk) - 1, dtype=[("time", float), ("u", float), ("F_ext", float)])
    signal["time"] = np.repeat(tk, 2)[1:]
    signal["u"] = np.repeat(u_signal(tk), 2)[:-1]
    signal["F_ext"] = np.repeat(f_signal(tk), 2)[:-1]
    return signal


def call_status(function, *args) -> int:
    """The fmi2Status of an fmpy call (fmpy raises on Error/Discard; this returns it instead)."""
    try:
        function(*args)
        return 0
    except FMICallException as e:
        return e.status


# --- a raw ctypes driver: every fmi2* function with its C signature, statuses returned ----------
# (used by the conformance, robustness and fuzz tests, which call functions out of order, with
# NULL pointers and with many instances; fmpy's wrappers raise and are slower)

import os
from ctypes import POINTER, byref, c_char, c_char_p, c_double, c_int, c_size_t, c_uint, c_void_p

SANITIZED = os.environ.get("COSIM_SANITIZED") == "1"  # the suite runs against --sanitize FMUs
"""True when tests/test_sanitizers.py runs this suite under AddressSanitizer: checks of the
release binaries (dependencies, compiler flags, valgrind) do not apply to those FMUs."""

_C = c_void_p
SIGNATURES = {
    "fmi2GetTypesPlatform": (c_char_p, []),
    "fmi2GetVersion": (c_char_p, []),
    "fmi2SetDebugLogging": (c_int, [_C, c_int, c_size_t, POINTER(c_char_p)]),
    "fmi2Instantiate": (c_void_p, [c_char_p, c_int, c_char_p, c_char_p, POINTER(fmi2CallbackFunctions), c_int, c_int]),
    "fmi2FreeInstance": (None, [_C]),
    "fmi2SetupExperiment": (c_int, [_C, c_int, c_double, c_double, c_int, c_double]),
    "fmi2EnterInitializationMode": (c_int, [_C]),
    "fmi2ExitInitializationMode": (c_int, [_C]),
    "fmi2Terminate": (c_int, [_C]),
    "fmi2Reset": (c_int, [_C]),
    "fmi2GetReal": (c_int, [_C, POINTER(c_uint), c_size_t, POINTER(c_double)]),
    "fmi2GetInteger": (c_int, [_C, POINTER(c_uint), c_size_t, POINTER(c_int)]),
    "fmi2GetBoolean": (c_int, [_C, POINTER(c_uint), c_size_t, POINTER(c_int)]),
    "fmi2GetString": (c_int, [_C, POINTER(c_uint), c_size_t, POINTER(c_char_p)]),
    "fmi2SetReal": (c_int, [_C, POINTER(c_uint), c_size_t, POINTER(c_double)]),
    "fmi2SetInteger": (c_int, [_C, POINTER(c_uint), c_size_t, POINTER(c_int)]),
    "fmi2SetBoolean": (c_int, [_C, POINTER(c_uint), c_size_t, POINTER(c_int)]),
    "fmi2SetString": (c_int, [_C, POINTER(c_uint), c_size_t, POINTER(c_char_p)]),
    "fmi2GetFMUstate": (c_int, [_C, POINTER(c_void_p)]),
    "fmi2SetFMUstate": (c_int, [_C, c_void_p]),
    "fmi2FreeFMUstate": (c_int, [_C, POINTER(c_void_p)]),
    "fmi2SerializedFMUstateSize": (c_int, [_C, c_void_p, POINTER(c_size_t)]),
    "fmi2SerializeFMUstate": (c_int, [_C, c_void_p, POINTER(c_char), c_size_t]),
    "fmi2DeSerializeFMUstate": (c_int, [_C, POINTER(c_char), c_size_t, POINTER(c_void_p)]),
    "fmi2GetDirectionalDerivative": (c_int, [_C, POINTER(c_uint), c_size_t, POINTER(c_uint), c_size_t,
                                             POINTER(c_double), POINTER(c_double)]),
    "fmi2SetRealInputDerivatives": (c_int, [_C, POINTER(c_uint), c_size_t, POINTER(c_int), POINTER(c_double)]),
    "fmi2GetRealOutputDerivatives": (c_int, [_C, POINTER(c_uint), c_size_t, POINTER(c_int), POINTER(c_double)]),
    "fmi2DoStep": (c_int, [_C, c_double, c_double, c_int]),
    "fmi2CancelStep": (c_int, [_C]),
    "fmi2GetStatus": (c_int, [_C, c_int, POINTER(c_int)]),
    "fmi2GetRealStatus": (c_int, [_C, c_int, POINTER(c_double)]),
    "fmi2GetIntegerStatus": (c_int, [_C, c_int, POINTER(c_int)]),
    "fmi2GetBooleanStatus": (c_int, [_C, c_int, POINTER(c_int)]),
    "fmi2GetStringStatus": (c_int, [_C, c_int, POINTER(c_char_p)]),
}
#: the Model Exchange functions, exported only by FMUs with continuous states
ME_SIGNATURES = {
    "fmi2EnterEventMode": (c_int, [_C]),
    "fmi2NewDiscreteStates": (c_int, [_C, c_void_p]),
    "fmi2EnterContinuousTimeMode": (c_int, [_C]),
    "fmi2CompletedIntegratorStep": (c_int, [_C, c_int, POINTER(c_int), POINTER(c_int)]),
    "fmi2SetTime": (c_int, [_C, c_double]),
    "fmi2SetContinuousStates": (c_int, [_C, POINTER(c_double), c_size_t]),
    "fmi2GetDerivatives": (c_int, [_C, POINTER(c_double), c_size_t]),
    "fmi2GetEventIndicators": (c_int, [_C, POINTER(c_double), c_size_t]),
    "fmi2GetContinuousStates": (c_int, [_C, POINTER(c_double), c_size_t]),
    "fmi2GetNominalsOfContinuousStates": (c_int, [_C, POINTER(c_double), c_size_t]),
}


#: where each field of a serialized FMU state starts (fmu_state.c): an 8-byte magic, the 48-byte
#: token field, the 16-byte layout fingerprint, the data's size (uint64), the data, then an 8-byte checksum
STATE_FIELDS = {"magic": 0, "token": 8, "layout": 56, "size": 72, "data": 80}


def serialized_data(blob: bytes) -> np.ndarray:
    """The instance data of a serialized FMU state, as bytes."""
    start = STATE_FIELDS["data"]
    size = int(np.frombuffer(blob[STATE_FIELDS["size"]:start], dtype=np.uint64)[0])
    assert len(blob) == start + size + 8
    return np.frombuffer(blob[start:start + size], dtype=np.uint8)


def vr_array(refs):
    return (c_uint * len(refs))(*refs)


class RawFMU:
    """An FMU's linux64 binary loaded with plain ctypes. ``f.fmi2DoStep(c, t, h, 1)`` returns
    the status; the logger records (componentEnvironment, instance name, status, category,
    message) of every instance in ``log``; ``instantiate`` gives each instance its own callbacks
    struct, so ``componentEnvironment`` tells instances apart."""

    def __init__(self, path, library: str | None = None):
        self.md, self.folder = unpacked(str(path))
        self.identifier = self.md.coSimulation.modelIdentifier
        self.library = library or os.path.join(self.folder, "binaries", "linux64", self.identifier + ".so")
        self.dll = ctypes.CDLL(self.library)
        self.model_exchange = self.md.modelExchange is not None
        for name, (restype, argtypes) in {**SIGNATURES, **(ME_SIGNATURES if self.model_exchange else {})}.items():
            f = getattr(self.dll, name)
            f.restype, f.argtypes = restype, argtypes
            setattr(self, name, f)
        self.nx = len(self.md.derivatives)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.log: list[tuple[int, str, int, str, str]] = []
        self._logger = fmi2CallbackLoggerTYPE(self._log)
        self._keep: dict[int, fmi2CallbackFunctions] = {}

    def _log(self, env, name, status, category, message):
        self.log.append((env or 0, name.decode(), status, category.decode(), message.decode()))

    def callbacks(self, env: int | None = None) -> fmi2CallbackFunctions:
        cb = fmi2CallbackFunctions()
        cb.logger = self._logger
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        cb.componentEnvironment = env
        return cb

    def instantiate(self, name: str = "raw", env: int | None = None, logging_on: bool = False,
                    guid: str | None = None, callbacks: fmi2CallbackFunctions | None = None, me: bool = False):
        cb = callbacks or self.callbacks(env)
        c = self.fmi2Instantiate(name.encode(), 0 if me else 1, (guid or self.md.guid).encode(),
                                 f"file://{self.folder}/resources".encode(), byref(cb), 0, int(logging_on))
        if c:
            self._keep[c] = cb  # the FMU keeps a copy, but the function pointers must stay alive
        return c

    def free_instance(self, c):
        self.fmi2FreeInstance(c)
        self._keep.pop(c, None)

    def initialize(self, c, start: float = 0.0, **parameters) -> int:
        status = self.fmi2SetupExperiment(c, 0, 0.0, start, 0, 0.0)
        for name, value in parameters.items():
            status = max(status, self.set(c, **{name: value}))
        status = max(status, self.fmi2EnterInitializationMode(c))
        return max(status, self.fmi2ExitInitializationMode(c))

    def set(self, c, **values) -> int:
        status = 0
        for name, value in values.items():
            vr = vr_array([self.vr[name]])
            if self.variables[name].type == "Real":
                status = max(status, self.fmi2SetReal(c, vr, 1, (c_double * 1)(value)))
            else:
                f = self.fmi2SetInteger if self.variables[name].type in ("Integer", "Enumeration") else self.fmi2SetBoolean
                status = max(status, f(c, vr, 1, (c_int * 1)(int(value))))
        return status

    def get(self, c, *names) -> tuple[int, list[float]]:
        out = (c_double * len(names))()
        status = self.fmi2GetReal(c, vr_array([self.vr[n] for n in names]), len(names), out)
        return status, list(out)

    def get_state(self, c) -> tuple[int, c_void_p]:
        state = c_void_p()
        return self.fmi2GetFMUstate(c, byref(state)), state

    def free_state(self, c, state) -> int:
        return self.fmi2FreeFMUstate(c, byref(state))

    def serialize(self, c, state) -> tuple[int, bytes]:
        size = c_size_t()
        status = self.fmi2SerializedFMUstateSize(c, state, byref(size))
        if status:
            return status, b""
        buf = (c_char * size.value)()
        return self.fmi2SerializeFMUstate(c, state, buf, size.value), bytes(buf)

    def deserialize(self, c, blob: bytes, state: c_void_p | None = None) -> tuple[int, c_void_p]:
        state = state if state is not None else c_void_p()
        buf = (c_char * len(blob)).from_buffer_copy(blob) if blob else (c_char * 1)()
        return self.fmi2DeSerializeFMUstate(c, buf, len(blob), byref(state)), state

    def messages(self, status_at_least: int = 1) -> list[str]:
        return [m for _, _, s, _, m in self.log if s >= status_at_least]


# --- the FMI 3.0 counterpart: every fmi3* function with its C signature ------------------------

from fmpy.fmi3 import fmi3LogMessageCallback  # noqa: E402

from ctypes import c_bool, c_int32, c_uint64  # noqa: E402

_P = POINTER
SIGNATURES3 = {
    "fmi3GetVersion": (c_char_p, []),
    "fmi3SetDebugLogging": (c_int, [_C, c_bool, c_size_t, _P(c_char_p)]),
    "fmi3InstantiateModelExchange": (c_void_p, [c_char_p, c_char_p, c_char_p, c_bool, c_bool, c_void_p,
                                                fmi3LogMessageCallback]),
    "fmi3InstantiateCoSimulation": (c_void_p, [c_char_p, c_char_p, c_char_p, c_bool, c_bool, c_bool, c_bool,
                                               _P(c_uint), c_size_t, c_void_p, fmi3LogMessageCallback, c_void_p]),
    "fmi3InstantiateScheduledExecution": (c_void_p, [c_char_p, c_char_p, c_char_p, c_bool, c_bool, c_void_p,
                                                     fmi3LogMessageCallback, c_void_p, c_void_p, c_void_p]),
    "fmi3FreeInstance": (None, [_C]),
    "fmi3EnterInitializationMode": (c_int, [_C, c_bool, c_double, c_double, c_bool, c_double]),
    "fmi3ExitInitializationMode": (c_int, [_C]),
    "fmi3EnterEventMode": (c_int, [_C]),
    "fmi3Terminate": (c_int, [_C]),
    "fmi3Reset": (c_int, [_C]),
    "fmi3GetFloat64": (c_int, [_C, _P(c_uint), c_size_t, _P(c_double), c_size_t]),
    "fmi3SetFloat64": (c_int, [_C, _P(c_uint), c_size_t, _P(c_double), c_size_t]),
    "fmi3GetInt32": (c_int, [_C, _P(c_uint), c_size_t, _P(c_int32), c_size_t]),
    "fmi3SetInt32": (c_int, [_C, _P(c_uint), c_size_t, _P(c_int32), c_size_t]),
    "fmi3GetBoolean": (c_int, [_C, _P(c_uint), c_size_t, _P(c_bool), c_size_t]),
    "fmi3SetBoolean": (c_int, [_C, _P(c_uint), c_size_t, _P(c_bool), c_size_t]),
    "fmi3GetFloat32": (c_int, [_C, _P(c_uint), c_size_t, c_void_p, c_size_t]),
    "fmi3SetFloat32": (c_int, [_C, _P(c_uint), c_size_t, c_void_p, c_size_t]),
    "fmi3GetInt8": (c_int, [_C, _P(c_uint), c_size_t, c_void_p, c_size_t]),
    "fmi3SetInt8": (c_int, [_C, _P(c_uint), c_size_t, c_void_p, c_size_t]),
    **{f"fmi3{op}{t}": (c_int, [_C, _P(c_uint), c_size_t, c_void_p, c_size_t])
       for op in ("Get", "Set") for t in ("UInt8", "Int16", "UInt16", "UInt32", "Int64", "UInt64")},
    "fmi3GetString": (c_int, [_C, _P(c_uint), c_size_t, _P(c_char_p), c_size_t]),
    "fmi3SetString": (c_int, [_C, _P(c_uint), c_size_t, _P(c_char_p), c_size_t]),
    "fmi3GetBinary": (c_int, [_C, _P(c_uint), c_size_t, _P(c_size_t), c_void_p, c_size_t]),
    "fmi3SetBinary": (c_int, [_C, _P(c_uint), c_size_t, _P(c_size_t), c_void_p, c_size_t]),
    "fmi3GetClock": (c_int, [_C, _P(c_uint), c_size_t, _P(c_bool)]),
    "fmi3SetClock": (c_int, [_C, _P(c_uint), c_size_t, _P(c_bool)]),
    "fmi3GetNumberOfVariableDependencies": (c_int, [_C, c_uint, _P(c_size_t)]),
    "fmi3GetVariableDependencies": (c_int, [_C, c_uint, _P(c_size_t), _P(c_uint), _P(c_size_t), _P(c_int), c_size_t]),
    "fmi3GetFMUState": (c_int, [_C, _P(c_void_p)]),
    "fmi3SetFMUState": (c_int, [_C, c_void_p]),
    "fmi3FreeFMUState": (c_int, [_C, _P(c_void_p)]),
    "fmi3SerializedFMUStateSize": (c_int, [_C, c_void_p, _P(c_size_t)]),
    "fmi3SerializeFMUState": (c_int, [_C, c_void_p, _P(c_char), c_size_t]),
    "fmi3DeserializeFMUState": (c_int, [_C, _P(c_char), c_size_t, _P(c_void_p)]),
    "fmi3GetDirectionalDerivative": (c_int, [_C, _P(c_uint), c_size_t, _P(c_uint), c_size_t, _P(c_double), c_size_t,
                                             _P(c_double), c_size_t]),
    "fmi3GetAdjointDerivative": (c_int, [_C, _P(c_uint), c_size_t, _P(c_uint), c_size_t, _P(c_double), c_size_t,
                                         _P(c_double), c_size_t]),
    "fmi3EnterConfigurationMode": (c_int, [_C]),
    "fmi3ExitConfigurationMode": (c_int, [_C]),
    "fmi3GetIntervalDecimal": (c_int, [_C, _P(c_uint), c_size_t, _P(c_double), _P(c_int)]),
    "fmi3GetIntervalFraction": (c_int, [_C, _P(c_uint), c_size_t, _P(c_uint64), _P(c_uint64), _P(c_int)]),
    "fmi3GetShiftDecimal": (c_int, [_C, _P(c_uint), c_size_t, _P(c_double)]),
    "fmi3GetShiftFraction": (c_int, [_C, _P(c_uint), c_size_t, _P(c_uint64), _P(c_uint64)]),
    "fmi3SetIntervalDecimal": (c_int, [_C, _P(c_uint), c_size_t, _P(c_double)]),
    "fmi3SetIntervalFraction": (c_int, [_C, _P(c_uint), c_size_t, _P(c_uint64), _P(c_uint64)]),
    "fmi3SetShiftDecimal": (c_int, [_C, _P(c_uint), c_size_t, _P(c_double)]),
    "fmi3SetShiftFraction": (c_int, [_C, _P(c_uint), c_size_t, _P(c_uint64), _P(c_uint64)]),
    "fmi3EvaluateDiscreteStates": (c_int, [_C]),
    "fmi3UpdateDiscreteStates": (c_int, [_C, _P(c_bool), _P(c_bool), _P(c_bool), _P(c_bool), _P(c_bool), _P(c_double)]),
    "fmi3EnterContinuousTimeMode": (c_int, [_C]),
    "fmi3CompletedIntegratorStep": (c_int, [_C, c_bool, _P(c_bool), _P(c_bool)]),
    "fmi3SetTime": (c_int, [_C, c_double]),
    "fmi3SetContinuousStates": (c_int, [_C, _P(c_double), c_size_t]),
    "fmi3GetContinuousStateDerivatives": (c_int, [_C, _P(c_double), c_size_t]),
    "fmi3GetEventIndicators": (c_int, [_C, _P(c_double), c_size_t]),
    "fmi3GetContinuousStates": (c_int, [_C, _P(c_double), c_size_t]),
    "fmi3GetNominalsOfContinuousStates": (c_int, [_C, _P(c_double), c_size_t]),
    "fmi3GetNumberOfEventIndicators": (c_int, [_C, _P(c_size_t)]),
    "fmi3GetNumberOfContinuousStates": (c_int, [_C, _P(c_size_t)]),
    "fmi3EnterStepMode": (c_int, [_C]),
    "fmi3GetOutputDerivatives": (c_int, [_C, _P(c_uint), c_size_t, _P(c_int32), _P(c_double), c_size_t]),
    "fmi3DoStep": (c_int, [_C, c_double, c_double, c_bool, _P(c_bool), _P(c_bool), _P(c_bool), _P(c_double)]),
    "fmi3ActivateModelPartition": (c_int, [_C, c_uint, c_double]),
}


class RawFMU3:
    """An FMI 3.0 FMU's x86_64-linux binary with plain ctypes, like RawFMU for FMI 2.0:
    ``f.fmi3DoStep(...)`` returns the status; the log records (instanceEnvironment, instance
    name given at instantiation, status, category, message); ``do_step(c, t, h)`` wraps the
    output arguments. Variables are addressed by name (``set``/``get``: Float64, Int32)."""

    def __init__(self, path, library: str | None = None):
        self.md, self.folder = unpacked(str(path))
        self.identifier = self.md.coSimulation.modelIdentifier
        self.library = library or os.path.join(self.folder, "binaries", "x86_64-linux", self.identifier + ".so")
        self.dll = ctypes.CDLL(self.library)
        for name, (restype, argtypes) in SIGNATURES3.items():
            f = getattr(self.dll, name)
            f.restype, f.argtypes = restype, argtypes
            setattr(self, name, f)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.model_exchange = self.md.modelExchange is not None
        self.nx = len(self.md.derivatives)
        self.log: list[tuple[int, str, int, str, str]] = []
        self._logger = fmi3LogMessageCallback(self._log)
        self._names: dict[int, str] = {}
        self._flags = (c_bool(), c_bool(), c_bool(), c_double())

    def _log(self, env, status, category, message):
        env = env or 0
        self.log.append((env, self._names.get(env, "?"), status, category.decode() if category else "",
                         message.decode()))

    def instantiate(self, name: str = "raw", env: int | None = None, logging_on: bool = False,
                    token: str | None = None, me: bool = False):
        token = (token or self.md.instantiationToken).encode()
        env = env if env is not None else 0x3000 + len(self._names)
        self._names[env] = name
        resources = f"{self.folder}/resources/".encode()
        if me:
            return self.fmi3InstantiateModelExchange(name.encode(), token, resources, False, logging_on, env,
                                                     self._logger)
        return self.fmi3InstantiateCoSimulation(name.encode(), token, resources, False, logging_on, False, False,
                                                None, 0, env, self._logger, None)

    def free_instance(self, c):
        self.fmi3FreeInstance(c)

    def initialize(self, c, start: float = 0.0, **parameters) -> int:
        status = 0
        for name, value in parameters.items():
            status = max(status, self.set(c, **{name: value}))
        status = max(status, self.fmi3EnterInitializationMode(c, False, 0.0, start, False, 0.0))
        return max(status, self.fmi3ExitInitializationMode(c))

    def do_step(self, c, t: float, h: float) -> int:
        return self.fmi3DoStep(c, t, h, True, *map(byref, self._flags))

    def last_successful_time(self) -> float:
        return self._flags[3].value

    def set(self, c, **values) -> int:
        status = 0
        for name, value in values.items():
            vr = vr_array([self.vr[name]])
            if self.variables[name].type == "Int32":
                status = max(status, self.fmi3SetInt32(c, vr, 1, (c_int32 * 1)(int(value)), 1))
            elif self.variables[name].type == "Enumeration":   # FMI 3.0: enumerations are set as Int64
                status = max(status, self.fmi3SetInt64(c, vr, 1, (ctypes.c_int64 * 1)(int(value)), 1))
            elif self.variables[name].type == "Boolean":
                status = max(status, self.fmi3SetBoolean(c, vr, 1, (c_bool * 1)(bool(value)), 1))
            else:
                status = max(status, self.fmi3SetFloat64(c, vr, 1, (c_double * 1)(value), 1))
        return status

    def get(self, c, *names) -> tuple[int, list[float]]:
        out = (c_double * len(names))()
        status = self.fmi3GetFloat64(c, vr_array([self.vr[n] for n in names]), len(names), out, len(names))
        return status, list(out)

    def get_state(self, c) -> tuple[int, c_void_p]:
        state = c_void_p()
        return self.fmi3GetFMUState(c, byref(state)), state

    def free_state(self, c, state) -> int:
        return self.fmi3FreeFMUState(c, byref(state))

    def serialize(self, c, state) -> tuple[int, bytes]:
        size = c_size_t()
        status = self.fmi3SerializedFMUStateSize(c, state, byref(size))
        if status:
            return status, b""
        buf = (c_char * size.value)()
        return self.fmi3SerializeFMUState(c, state, buf, size.value), bytes(buf)

    def deserialize(self, c, blob: bytes, state: c_void_p | None = None) -> tuple[int, c_void_p]:
        state = state if state is not None else c_void_p()
        buf = (c_char * len(blob)).from_buffer_copy(blob) if blob else (c_char * 1)()
        return self.fmi3DeserializeFMUState(c, buf, len(blob), byref(state)), state

    def messages(self, status_at_least: int = 1) -> list[str]:
        return [m for _, _, s, _, m in self.log if s >= status_at_least]
