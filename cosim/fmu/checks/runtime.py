"""Runtime rules that compliance checkers exercise, called through the Linux binary with ctypes
(fmpy's wrappers raise on an error status, and these checks need the status and the logger's
arguments)."""
from __future__ import annotations

import ctypes
from pathlib import Path
from typing import NamedTuple

from l1_pneumatic_cosim.fmu.checks.binaries import binary_paths
from l1_pneumatic_cosim.fmu.checks.report import Report


def _load_binary(report: Report, so: Path, platform: str) -> ctypes.CDLL | None:
    """The FMU's binary so, loaded; None (the runtime rules reported as not checked) where there is
    none or it is a sanitizer build that needs libasan preloaded."""
    import os

    if not so.is_file():
        report.add("runtime rules", None, f"no {platform} binary")
        return None
    if b"__asan_init" in so.read_bytes() and "libasan" not in os.environ.get("LD_PRELOAD", ""):
        report.add("runtime rules", None, "sanitizer build: loadable only with libasan preloaded")
        return None
    return ctypes.CDLL(str(so))


class _Logged(NamedTuple):
    env: int
    status: int
    instance: bytes  # the instance name the FMU passed (FMI 2.0; b"" in FMI 3.0, whose logger has none)


class _Fmi2Runtime:
    """The FMI 2.0 calls of check_runtime (Co-Simulation), through ctypes."""
    prefix, platform, token_name, env_name = "fmi2", "linux64", "GUID", "componentEnvironment"
    instantiate_name = "fmi2Instantiate"
    checks_wrong_token = False
    logs_instance_name = True
    run_check = "a run, terminate, reset (time back to 0) and a second run"

    def __init__(self, dll: ctypes.CDLL, folder: Path):
        from fmpy import calloc, free
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                               fmi2CallbackLoggerTYPE)
        self.dll, self.seen = dll, []
        self._logger = fmi2CallbackLoggerTYPE(lambda env, name, status, cat, msg: self.seen.append(
            _Logged(env or 0, status, name)))
        self._cb = fmi2CallbackFunctions()
        self._cb.logger = self._logger
        self._cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._cb.componentEnvironment = 0x5A5A
        dll.fmi2GetTypesPlatform.restype = dll.fmi2GetVersion.restype = ctypes.c_char_p
        dll.fmi2Instantiate.restype = ctypes.c_void_p
        dll.fmi2Instantiate.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p,
                                        ctypes.POINTER(fmi2CallbackFunctions), ctypes.c_int, ctypes.c_int]
        for f in ("fmi2FreeInstance", "fmi2Reset", "fmi2Terminate", "fmi2EnterInitializationMode",
                  "fmi2ExitInitializationMode"):
            getattr(dll, f).argtypes = [ctypes.c_void_p]
        dll.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        dll.fmi2SetupExperiment.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_double,
                                            ctypes.c_int, ctypes.c_double]

    def strings(self) -> list[tuple[str, bytes, str]]:
        return [("fmi2GetTypesPlatform", self.dll.fmi2GetTypesPlatform(), "default"),
                ("fmi2GetVersion", self.dll.fmi2GetVersion(), "2.0")]

    def instantiate(self, name, token: str):
        return self.dll.fmi2Instantiate(name, 1, token.encode(), b"file:///nonexistent", ctypes.byref(self._cb), 0, 1)

    def step(self, c, t: float) -> bool | int:
        return self.dll.fmi2DoStep(c, t, 1e-3, 1)

    def step_went_to_the_end(self) -> bool:
        return True  # FMI 2.0's fmi2DoStep reports nothing more than its status

    def initialize(self, c) -> bool:
        d = self.dll
        return d.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == 0 and d.fmi2EnterInitializationMode(c) == 0 \
            and d.fmi2ExitInitializationMode(c) == 0

    def terminate_and_reset(self, c) -> bool:
        return self.dll.fmi2Terminate(c) == 0 and self.dll.fmi2Reset(c) == 0

    def free(self, c) -> None:
        self.dll.fmi2FreeInstance(c)


class _Fmi3Runtime:
    """The FMI 3.0 calls of check_runtime (Co-Simulation), through ctypes."""
    prefix, platform, token_name, env_name = "fmi3", "x86_64-linux", "instantiationToken", "instanceEnvironment"
    instantiate_name = "fmi3InstantiateCoSimulation"
    checks_wrong_token = True
    logs_instance_name = False
    run_check = ("a run (lastSuccessfulTime = t + h, no event / termination / early return), terminate, reset and a "
                 "second run")

    def __init__(self, dll: ctypes.CDLL, folder: Path):
        from fmpy.fmi3 import fmi3LogMessageCallback
        self.dll, self.seen, self.folder = dll, [], folder
        self._logger = fmi3LogMessageCallback(lambda env, status, cat, msg: self.seen.append(
            _Logged(env or 0, status, b"")))
        P, B, D = ctypes.c_void_p, ctypes.c_bool, ctypes.c_double
        dll.fmi3GetVersion.restype = ctypes.c_char_p
        dll.fmi3InstantiateCoSimulation.restype = P
        dll.fmi3InstantiateCoSimulation.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, B, B, B, B, P,
                                                    ctypes.c_size_t, P, fmi3LogMessageCallback, P]
        for f in ("fmi3FreeInstance", "fmi3Reset", "fmi3Terminate", "fmi3ExitInitializationMode"):
            getattr(dll, f).argtypes = [P]
        dll.fmi3EnterInitializationMode.argtypes = [P, B, D, D, B, D]
        dll.fmi3DoStep.argtypes = [P, D, D, B, ctypes.POINTER(B), ctypes.POINTER(B), ctypes.POINTER(B),
                                   ctypes.POINTER(D)]
        self._flags = [B(), B(), B(), D()]  # eventHandlingNeeded, terminateSimulation, earlyReturn, lastSuccessfulTime
        self._t = 0.0

    def strings(self) -> list[tuple[str, bytes, str]]:
        return [("fmi3GetVersion", self.dll.fmi3GetVersion(), "3.0")]

    def instantiate(self, name, token: str):
        return self.dll.fmi3InstantiateCoSimulation(name, token.encode(), f"{self.folder}/resources/".encode(), False,
                                                    False, False, False, None, 0, 0x5A5A, self._logger, None)

    def step(self, c, t: float) -> int:
        self._t = t
        return self.dll.fmi3DoStep(c, t, 1e-3, True, *map(ctypes.byref, self._flags))

    def step_went_to_the_end(self) -> bool:
        event, terminate, early, last = (f.value for f in self._flags)
        return abs(last - (self._t + 1e-3)) < 1e-15 and not (event or terminate or early)

    def initialize(self, c) -> bool:
        return self.dll.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0) == 0 \
            and self.dll.fmi3ExitInitializationMode(c) == 0

    def terminate_and_reset(self, c) -> bool:
        return self.dll.fmi3Terminate(c) == 0 and self.dll.fmi3Reset(c) == 0

    def free(self, c) -> None:
        self.dll.fmi3FreeInstance(c)


def check_runtime(report: Report, folder: Path, token: str, identifier: str, fmi_version: str = "2.0") -> None:
    """Loads the Linux binary and checks, on the Co-Simulation interface of FMI `fmi_version`,
    rules that compliance checkers exercise; the calls of each version are in its adapter."""
    adapter = _Fmi3Runtime if fmi_version.startswith("3") else _Fmi2Runtime
    dll = _load_binary(report, binary_paths(folder, identifier, fmi_version)[0], adapter.platform)
    if dll is None:
        return
    rt = adapter(dll, folder)
    for function, got, want in rt.strings():
        report.add(f'{function} returns "{want}"', got == want.encode(), repr(got))
    if rt.checks_wrong_token:
        rt.seen.clear()
        wrong = rt.instantiate(b"validate", "{not-the-token}")
        report.add(f"{rt.instantiate_name} refuses another {rt.token_name}, with a message",
                   not wrong and bool(rt.seen) and rt.seen[-1].status == 3)
    name = ctypes.create_string_buffer(b"validate-instance")
    c = rt.instantiate(name, token)
    report.add(f"{rt.instantiate_name} with the {rt.token_name} of modelDescription.xml", bool(c))
    if not c:
        return
    ctypes.memset(name, ord("x"), len(name) - 1)  # the host reuses its string
    rt.seen.clear()
    status = rt.step(c, 0.0)  # out of order: must log
    seen = rt.seen
    report.add(f"an out-of-order call returns {rt.prefix}Error with a log message", status == 3 and bool(seen))
    if rt.logs_instance_name:
        report.add("the instance name is copied at instantiation", bool(seen) and seen[-1].instance == b"validate-instance",
                   repr(seen[-1].instance) if seen else "no message")
    report.add(f"the host's {rt.env_name} is passed to the logger", bool(seen) and seen[-1].env == 0x5A5A)
    ok = rt.initialize(c) and rt.step(c, 0.0) == 0 and rt.step_went_to_the_end() and rt.terminate_and_reset(c) \
        and rt.initialize(c) and rt.step(c, 0.0) == 0
    report.add(rt.run_check, ok)
    rt.free(c)
