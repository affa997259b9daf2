"""Abuse of the FMI API (extends tests/test_fmi_errors.py from single cases to every function,
state, variable and model): out-of-order calls, NULL arrays, unknown references, non-finite
values, 1,000 instances side by side, and FMU states that are foreign or corrupted. For FMI 2.0
co-simulation, FMI 2.0 Model Exchange (the plant), and FMI 3.0 co-simulation and Model Exchange:
the state tables of both versions and interfaces, every function in every state."""
from __future__ import annotations

import math
import random
import re
import shutil
from pathlib import Path
from ctypes import byref, c_char, c_char_p, c_double, c_int, c_size_t, c_void_p

import numpy as np
import pytest

from l1_pneumatic_cosim.fmu import build
from l1_pneumatic_cosim.fmu.checks.binaries import FMI2_CS_FUNCTIONS, FMI2_ME_FUNCTIONS, FMI3_FUNCTIONS
from fmu_util import ABSURD_INPUTS, STATE_FIELDS, RawFMU, RawFMU3, serialized_data, vr_array

OK, DISCARD, ERROR = 0, 2, 3
MODELS = ["PneumaticActuator", "L1FuzzyController", "PIDController"]
STATES = ["Instantiated", "InitializationMode", "StepComplete", "Terminated", "Error"]
ALL = set(STATES)
WRITABLE = {"Instantiated", "InitializationMode", "StepComplete"}
INTERPOLATED = {"PneumaticActuator": "F_ext"}  # an input that takes derivatives, per model that has one


@pytest.fixture(params=MODELS)
def raw(request, fmu_dir):
    return RawFMU(fmu_dir / f"{request.param}.fmu")


def first(f: RawFMU, causality: str, vtype: str = "Real") -> str:
    return next(v.name for v in f.md.modelVariables if v.causality == causality and v.type == vtype)


def force_error_state(f: RawFMU, c) -> None:
    """A failure inside the model's step: the instance goes to the error state."""
    assert f.set(c, **ABSURD_INPUTS[f.identifier]) == OK
    assert f.fmi2DoStep(c, 0.0, 1e-3, 1) == ERROR
    assert f.fmi2DoStep(c, 0.0, 1e-3, 1) == ERROR and "state Error" in f.messages()[-1]


def bring_to(f: RawFMU, state: str):
    c = f.instantiate(state)
    assert c
    if state == "Instantiated":
        return c
    assert f.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == OK and f.fmi2EnterInitializationMode(c) == OK
    if state == "InitializationMode":
        return c
    assert f.fmi2ExitInitializationMode(c) == OK
    if state == "Terminated":
        assert f.fmi2Terminate(c) == OK
    elif state == "Error":
        force_error_state(f, c)
    return c


def with_state(f: RawFMU | RawFMU3, fn):
    """A call of fn(c, state) with an FMU state of c taken just before and freed after."""
    def call(c):
        status, state = f.get_state(c)
        assert status == OK
        result = fn(c, state)
        f.free_state(c, state)
        return result
    return call


def deserialize_own_state(f: RawFMU | RawFMU3, c, state) -> int:
    """The status of deserialising c's own serialised state (the new state freed again)."""
    _, blob = f.serialize(c, state)
    status, new = f.deserialize(c, blob)
    if new:
        f.free_state(c, new)
    return status


def calls(f: RawFMU):
    """(function, allowed states per the FMI 2.0 co-simulation state table, call with valid
    arguments). An empty set: the function is not supported (capability flags false) and is
    always an error."""
    inp, out = f.vr[first(f, "input")], f.vr[first(f, "output")]
    interpolated = f.vr[INTERPOLATED[f.identifier]] if f.identifier in INTERPOLATED else None
    assert (interpolated is not None) == bool(f.md.coSimulation.canInterpolateInputs), f.identifier
    d1 = (c_double * 1)()
    i0 = (c_int * 1)()
    s0 = (c_char_p * 1)()

    size = c_size_t()
    return [
        ("fmi2SetDebugLogging", ALL, lambda c: f.fmi2SetDebugLogging(c, 1, 0, None)),
        ("fmi2SetupExperiment", {"Instantiated"}, lambda c: f.fmi2SetupExperiment(c, 1, 1e-6, 0.0, 1, 10.0)),
        ("fmi2EnterInitializationMode", {"Instantiated"}, lambda c: f.fmi2EnterInitializationMode(c)),
        ("fmi2ExitInitializationMode", {"InitializationMode"}, lambda c: f.fmi2ExitInitializationMode(c)),
        ("fmi2Terminate", {"StepComplete"}, lambda c: f.fmi2Terminate(c)),
        ("fmi2Reset", ALL, lambda c: f.fmi2Reset(c)),
        ("fmi2GetReal", ALL - {"Instantiated"}, lambda c: f.fmi2GetReal(c, vr_array([out]), 1, d1)),
        ("fmi2GetInteger", ALL - {"Instantiated"}, lambda c: f.fmi2GetInteger(c, None, 0, None)),
        ("fmi2GetBoolean", ALL - {"Instantiated"}, lambda c: f.fmi2GetBoolean(c, None, 0, None)),
        ("fmi2GetString", ALL - {"Instantiated"}, lambda c: f.fmi2GetString(c, None, 0, s0)),
        ("fmi2SetReal", WRITABLE,
         lambda c: f.fmi2SetReal(c, vr_array([inp]), 1, (c_double * 1)(0.0))),
        ("fmi2SetInteger", {"Instantiated", "InitializationMode", "StepComplete"},
         lambda c: f.fmi2SetInteger(c, None, 0, None)),
        ("fmi2SetBoolean", {"Instantiated", "InitializationMode", "StepComplete"},
         lambda c: f.fmi2SetBoolean(c, None, 0, None)),
        ("fmi2SetString", {"Instantiated", "InitializationMode", "StepComplete"},
         lambda c: f.fmi2SetString(c, None, 0, None)),
        ("fmi2GetFMUstate", ALL, with_state(f, lambda c, s: OK)),
        ("fmi2SetFMUstate", ALL, with_state(f, lambda c, s: f.fmi2SetFMUstate(c, s))),
        ("fmi2FreeFMUstate", ALL, lambda c: f.fmi2FreeFMUstate(c, byref(f.get_state(c)[1]))),
        ("fmi2SerializedFMUstateSize", ALL, with_state(f, lambda c, s: f.fmi2SerializedFMUstateSize(c, s, byref(size)))),
        ("fmi2SerializeFMUstate", ALL, with_state(f, lambda c, s: f.serialize(c, s)[0])),
        ("fmi2DeSerializeFMUstate", ALL, with_state(f, lambda c, s: deserialize_own_state(f, c, s))),
        # where the model provides partial derivatives (the plant), in the states of the getters
        ("fmi2GetDirectionalDerivative", ALL - {"Instantiated"} if f.md.coSimulation.providesDirectionalDerivative else set(),
         lambda c: f.fmi2GetDirectionalDerivative(c, vr_array([out]), 1, vr_array([inp]), 1, (c_double * 1)(1.0), d1)),
        # the states of fmi2SetReal where the FMU interpolates inputs (the plant: F_ext), else never
        ("fmi2SetRealInputDerivatives", WRITABLE if interpolated is not None else set(),
         lambda c: f.fmi2SetRealInputDerivatives(c, vr_array([inp if interpolated is None else interpolated]), 1,
                                                 (c_int * 1)(1), (c_double * 1)(0.0))),
        ("fmi2GetRealOutputDerivatives", set(),
         lambda c: f.fmi2GetRealOutputDerivatives(c, vr_array([out]), 1, (c_int * 1)(1), d1)),
        ("fmi2DoStep", {"StepComplete"}, lambda c: f.fmi2DoStep(c, 0.0, 1e-3, 1)),
        ("fmi2CancelStep", set(), lambda c: f.fmi2CancelStep(c)),  # only in stepInProgress (no async steps)
        ("fmi2GetRealStatus", {"StepComplete", "Terminated"}, lambda c: f.fmi2GetRealStatus(c, 2, d1)),
        ("fmi2GetBooleanStatus", {"StepComplete", "Terminated"}, lambda c: f.fmi2GetBooleanStatus(c, 3, i0)),
        # kinds that only exist for asynchronous steps: fmi2Discard (with a message) where the call is allowed
        ("fmi2GetStatus", {"StepComplete", "Terminated"}, lambda c: f.fmi2GetStatus(c, 0, i0)),
        ("fmi2GetIntegerStatus", {"StepComplete", "Terminated"}, lambda c: f.fmi2GetIntegerStatus(c, 0, i0)),
        ("fmi2GetStringStatus", {"StepComplete", "Terminated"}, lambda c: f.fmi2GetStringStatus(c, 1, s0)),
    ] + ([(name, set(), call) for name, _, call in me_calls(f)] if f.model_exchange else [])  # not on a CS instance


def test_null_arguments_are_errors_with_messages(raw):
    f = raw
    c = bring_to(f, "StepComplete")
    inp = vr_array([f.vr[first(f, "input")]])
    d1 = (c_double * 1)()
    i1 = (c_int * 1)()
    cases = {
        "fmi2GetReal": [(c, None, 1, d1), (c, inp, 1, None)],
        "fmi2SetReal": [(c, None, 1, d1), (c, inp, 1, None)],
        "fmi2GetInteger": [(c, None, 1, i1), (c, inp, 1, None)],
        "fmi2SetInteger": [(c, None, 1, i1), (c, inp, 1, None)],
        "fmi2GetBoolean": [(c, None, 1, i1), (c, inp, 1, None)],
        "fmi2SetBoolean": [(c, None, 1, i1), (c, inp, 1, None)],
        "fmi2GetString": [(c, None, 1, (c_char_p * 1)()), (c, inp, 1, None)],
        "fmi2SetString": [(c, None, 1, (c_char_p * 1)()), (c, inp, 1, None)],
        "fmi2SetDebugLogging": [(c, 1, 2, None)],
        "fmi2GetFMUstate": [(c, None)],
        "fmi2SetFMUstate": [(c, None)],
        "fmi2FreeFMUstate": [(c, None)],
        "fmi2SerializedFMUstateSize": [(c, None, byref(c_size_t())), (c, f.get_state(c)[1], None)],
        "fmi2SerializeFMUstate": [(c, None, None, 10_000), (c, f.get_state(c)[1], None, 10_000)],
        "fmi2DeSerializeFMUstate": [(c, None, 100, byref(c_void_p()))],
        "fmi2SetRealInputDerivatives": [(c, None, 1, i1, d1), (c, inp, 1, None, d1), (c, inp, 1, i1, None)],
        "fmi2GetRealStatus": [(c, 2, None)],
        "fmi2GetBooleanStatus": [(c, 3, None)],
    }
    for name, arg_lists in cases.items():
        for args in arg_lists:
            n_log = len(f.log)
            assert getattr(f, name)(*args) == ERROR, name
            assert len(f.log) > n_log and "NULL" in f.log[-1][4], f"{name}: {f.log[n_log:]}"
    assert f.fmi2DoStep(None, 0.0, 1e-3, 1) == ERROR  # NULL instance: no one to log to, but no crash
    assert f.fmi2GetReal(None, inp, 1, d1) == ERROR
    f.fmi2FreeInstance(None)
    assert f.fmi2DoStep(c, 0.0, 1e-3, 1) == OK  # none of it harmed the instance
    f.free_instance(c)


def test_unknown_references_and_wrong_types_change_nothing(raw):
    f = raw
    c = bring_to(f, "StepComplete")
    n = len(f.md.modelVariables)
    inp = f.vr[first(f, "input")]
    _, before = f.get(c, first(f, "input"))
    for bad in (n, n + 1, 2**31, 2**32 - 1):
        for name, buf in (("fmi2GetReal", c_double), ("fmi2SetReal", c_double), ("fmi2GetInteger", c_int),
                          ("fmi2SetInteger", c_int), ("fmi2GetBoolean", c_int), ("fmi2SetBoolean", c_int),
                          ("fmi2GetString", c_char_p)):
            values = (buf * 1)()
            assert getattr(f, name)(c, vr_array([bad]), 1, values) == ERROR, (name, bad)
            assert f"unknown value reference {bad}" in f.messages()[-1]
    # the known reference before the unknown one was not written either
    assert f.fmi2SetReal(c, vr_array([inp, n]), 2, (c_double * 2)(0.123, 0.0)) == ERROR
    assert f.get(c, first(f, "input"))[1] == before
    # a Real variable through the Integer / Boolean functions
    assert f.fmi2SetInteger(c, vr_array([inp]), 1, (c_int * 1)(1)) == ERROR and "not Integer" in f.messages()[-1]
    assert f.fmi2GetBoolean(c, vr_array([inp]), 1, (c_int * 1)()) == ERROR and "not Boolean" in f.messages()[-1]
    # locals, outputs and calculated parameters cannot be set
    for v in f.md.modelVariables:
        if v.causality in ("output", "local", "calculatedParameter") and v.type == "Real":
            assert f.fmi2SetReal(c, vr_array([v.valueReference]), 1, (c_double * 1)(0.0)) == ERROR
            assert v.name in f.messages()[-1]
    f.free_instance(c)


def test_non_finite_values_of_every_input_and_parameter(raw):
    """NaN and +-Inf are rejected for every Real input and parameter, with the variable named;
    nothing changes, and the instance is reset and run afterwards."""
    f = raw
    reals = [v for v in f.md.modelVariables if v.type == "Real" and v.causality in ("input", "parameter")]
    c = f.instantiate()
    for v in reals:
        for bad in (math.nan, math.inf, -math.inf):
            assert f.fmi2SetReal(c, vr_array([v.valueReference]), 1, (c_double * 1)(bad)) == ERROR, v.name
            assert v.name in f.messages()[-1] and "finite" in f.messages()[-1]
    assert f.initialize(c) == OK
    for v in reals:
        if v.causality == "input":
            _, before = f.get(c, v.name)
            assert f.fmi2SetReal(c, vr_array([v.valueReference]), 1, (c_double * 1)(math.nan)) == ERROR
            assert f.get(c, v.name)[1] == before
    # every value is still the start value: the run equals a fresh instance's
    fresh = f.instantiate("fresh")
    assert f.initialize(fresh) == OK
    outs = [v.name for v in f.md.modelVariables if v.causality in ("output", "local")]
    for k in range(3):
        assert f.fmi2DoStep(c, k * 1e-3, 1e-3, 1) == OK and f.fmi2DoStep(fresh, k * 1e-3, 1e-3, 1) == OK
    assert f.get(c, *outs) == f.get(fresh, *outs)
    assert f.fmi2Reset(c) == OK and f.initialize(c) == OK and f.fmi2DoStep(c, 0.0, 1e-3, 1) == OK
    f.free_instance(c)
    f.free_instance(fresh)


@pytest.mark.parametrize("model", ["PneumaticActuator", "L1FuzzyController"])  # the PID clamps all of it
def test_non_finite_results_put_the_instance_in_the_error_state(fmu_dir, model):
    """Finite but absurd inputs that make the model compute inf or NaN: fmi2Error with a
    message, the data as before the step, and reset leads out."""
    f = RawFMU(fmu_dir / f"{model}.fmu")
    c = bring_to(f, "StepComplete")
    huge = {name: -1e308 if i else 1e308 for i, name in enumerate(
        v.name for v in f.md.modelVariables if v.causality == "input")}
    f.set(c, **huge)
    assert f.fmi2DoStep(c, 0.0, 1e-3, 1) == ERROR
    assert f.messages()[-1]
    assert f.fmi2DoStep(c, 0.0, 1e-3, 1) == ERROR  # error state
    assert f.fmi2Reset(c) == OK and f.initialize(c) == OK and f.fmi2DoStep(c, 0.0, 1e-3, 1) == OK
    f.free_instance(c)


# --- many instances ------------------------------------------------------------------------------

def excite(f: RawFMU, names, i: int, k: int) -> dict[str, float]:
    """Instance i's own inputs at step k: different for every instance."""
    scale = {"u": 3.0, "F_ext": 80.0, "p_P": 4e5, "p_N": 3e5}
    w = 1.0 + 0.37 * i
    values = {}
    for j, name in enumerate(names):
        base = scale.get(name, 0.02)
        offset = base if name in ("p_P", "p_N") else 0.0
        values[name] = offset + 0.5 * base * math.sin(w * (k + 1) * 1e-2 + j)
    return values


class RealIO:
    """The calls of the side-by-side test in one FMI version: set and get Reals/Float64s, step."""

    def __init__(self, version: int, fmu_dir):
        self.version = version
        self.f = RawFMU(fmu_dir) if version == 2 else RawFMU3(fmu_dir)

    def set(self, c, vr, n, buf):
        f = self.f
        return f.fmi2SetReal(c, vr, n, buf) if self.version == 2 else f.fmi3SetFloat64(c, vr, n, buf, n)

    def get(self, c, vr, n, buf):
        f = self.f
        return f.fmi2GetReal(c, vr, n, buf) if self.version == 2 else f.fmi3GetFloat64(c, vr, n, buf, n)

    def step(self, c, t, h):
        return self.f.fmi2DoStep(c, t, h, 1) if self.version == 2 else self.f.do_step(c, t, h)


@pytest.mark.parametrize("version, n_steps", [(2, 60), (3, 40)])
@pytest.mark.parametrize("model", MODELS)
@pytest.mark.slow       # over a second: an end-to-end run
def test_a_thousand_instances_give_the_results_of_each_alone(fmu_dir, model, version, n_steps):
    io = RealIO(version, fmu_dir / ("" if version == 2 else "fmi3") / f"{model}.fmu")
    f = io.f
    inputs = [v.name for v in f.md.modelVariables if v.causality == "input"]
    outs = [v.name for v in f.md.modelVariables if v.causality in ("output", "local")]
    in_vr = vr_array([f.vr[n] for n in inputs])
    out_vr = vr_array([f.vr[n] for n in outs])
    n = 1000

    def run(cs: list, order_seed: int | None):
        """Steps every instance in cs (index i -> component) together; returns outputs."""
        rng = random.Random(order_seed)
        result = np.empty((len(cs), len(outs)))
        buf = (c_double * len(inputs))()
        out = (c_double * len(outs))()
        for k in range(n_steps):
            order = list(range(len(cs)))
            if order_seed is not None:
                rng.shuffle(order)  # a different interleaving at every step
            for idx in order:
                i, c = cs[idx]
                buf[:] = list(excite(f, inputs, i, k).values())
                assert io.set(c, in_vr, len(inputs), buf) == OK
                assert io.step(c, k * 1e-3, 1e-3) == OK
        for idx, (i, c) in enumerate(cs):
            assert io.get(c, out_vr, len(outs), out) == OK
            result[idx] = list(out)
        return result

    together = [(i, f.instantiate(f"inst{i}", env=i + 1)) for i in range(n)]
    for _, c in together:
        assert c and f.initialize(c) == OK
    shared = run(together, order_seed=version - 1)
    for _, c in together:
        f.free_instance(c)
    assert len({tuple(row) for row in shared}) == n  # every instance really had its own inputs

    alone = np.empty_like(shared)
    for i in range(n):
        c = f.instantiate(f"alone{i}")
        assert f.initialize(c) == OK
        alone[i] = run([(i, c)], order_seed=None)[0]
        f.free_instance(c)
    assert np.array_equal(shared, alone)
    assert not f.messages()


# --- FMU state ---------------------------------------------------------------------------------

def drive(f: RawFMU, c, k0: int, n: int) -> list[list[float]]:
    inputs = [v.name for v in f.md.modelVariables if v.causality == "input"]
    outs = [v.name for v in f.md.modelVariables if v.causality in ("output", "local")]
    rows = []
    for k in range(k0, k0 + n):
        f.set(c, **excite(f, inputs, 7, k))
        assert f.fmi2DoStep(c, k * 1e-3, 1e-3, 1) == OK
        rows.append(f.get(c, *outs)[1])
    return rows


def test_state_round_trips_continue_bit_exactly(raw):
    f = raw
    c = f.instantiate()
    f.initialize(c)
    drive(f, c, 0, 40)
    status, state = f.get_state(c)
    assert status == OK
    _, blob = f.serialize(c, state)
    reference = drive(f, c, 40, 40)
    # set: the same instance goes back and repeats the run bit for bit
    assert f.fmi2SetFMUstate(c, state) == OK and drive(f, c, 40, 40) == reference
    # get into an existing state overwrites it in place
    again = c_void_p(state.value)
    assert f.fmi2GetFMUstate(c, byref(again)) == OK and again.value == state.value
    # deserialize into another, fresh instance (and into an existing state)
    other = f.instantiate("other")
    status, restored = f.deserialize(other, blob)
    assert status == OK and f.fmi2SetFMUstate(other, restored) == OK
    assert drive(f, other, 40, 40) == reference
    assert f.deserialize(other, blob, restored)[0] == OK
    # free: NULL stays NULL, a freed pointer becomes NULL
    assert f.fmi2FreeFMUstate(c, byref(state)) == OK and not state.value
    assert f.fmi2FreeFMUstate(c, byref(state)) == OK
    # a state freed through another instance than the one that made it
    _, mine = f.get_state(c)
    assert f.fmi2FreeFMUstate(other, byref(mine)) == OK
    # states the host never frees go with the instance (checked for leaks under valgrind/ASan)
    f.get_state(c)
    f.get_state(c)
    # a state of c passed to other to reuse: other's own new state takes its place (c's memory, and
    # FMI 2.0 its host callbacks, go with c)
    _, lent = f.get_state(c)
    old = lent.value
    assert f.fmi2GetFMUstate(other, byref(lent)) == OK and lent.value != old
    ahead = drive(f, other, 80, 10)
    f.free_instance(c)
    assert f.fmi2SetFMUstate(other, lent) == OK and drive(f, other, 80, 10) == ahead
    f.free_instance(other)


def initialized_states(fs: dict):
    """One initialised instance per model of fs, its FMU state and that state serialised."""
    comps = {m: f.instantiate(m) for m, f in fs.items()}
    states, blobs = {}, {}
    for m, f in fs.items():
        assert f.initialize(comps[m]) == OK
        _, states[m] = f.get_state(comps[m])
        _, blobs[m] = f.serialize(comps[m], states[m])
    return comps, states, blobs


def assert_corrupted_blobs_rejected(f: RawFMU | RawFMU3, c, blob: bytes, rng: random.Random, m: str) -> None:
    """Truncated, extended, zeroed, random and bit-flipped copies of c's serialised state blob are
    errors with a message."""
    bad = [b"", blob[:-1], blob + b"\0", bytes(len(blob)), bytes(rng.getrandbits(8) for _ in range(len(blob)))]
    for pos in [*STATE_FIELDS.values(), 7, 30, 64, len(blob) // 2, len(blob) - 9, len(blob) - 1]:
        flipped = bytearray(blob)
        flipped[pos] ^= 1 << rng.randrange(8)
        bad.append(bytes(flipped))
    for b in bad:
        n_log = len(f.log)
        assert f.deserialize(c, b)[0] == ERROR, (m, len(b))
        assert len(f.log) > n_log


@pytest.mark.slow       # over a second: builds an FMU
def test_a_state_of_another_build_is_refused(fmu_dir, tmp_path, monkeypatch):
    """A build whose headers lay out the FMU state otherwise (here the PID's model.h with one more
    comment: the same interface, so the same GUID and the same data size) has another state
    layout; a state it serialized is refused by this build with a message, not misread."""
    src = tmp_path / "fmu_src"
    shutil.copytree(build.FMU_SRC, src)
    header = src / "PIDController" / "model.h"
    header.write_text(header.read_text() + "/* another build */\n")
    assert build.state_layout(src / "PIDController") != build.state_layout(build.FMU_SRC / "PIDController")
    monkeypatch.setattr(build, "FMU_SRC", src)
    other = RawFMU(build.build_fmu("PIDController", tmp_path / "out", win64=False).path)
    this = RawFMU(fmu_dir / "PIDController.fmu")
    assert other.md.guid == this.md.guid
    comps, _, blobs = initialized_states({"other": other, "this": this})
    assert len(blobs["other"]) == len(blobs["this"])
    assert this.deserialize(comps["this"], blobs["other"])[0] == ERROR
    assert "another build of PIDController" in this.messages()[-1]
    assert this.deserialize(comps["this"], blobs["this"])[0] == OK          # its own state it takes
    assert other.deserialize(comps["other"], blobs["this"])[0] == ERROR


def test_foreign_and_corrupted_states_are_rejected(fmu_dir):
    fs = {m: RawFMU(fmu_dir / f"{m}.fmu") for m in MODELS}
    comps, states, blobs = initialized_states(fs)
    rng = random.Random(5)
    for m, f in fs.items():
        c = comps[m]
        for other in MODELS:
            if other == m:
                continue
            # an in-memory state of another model
            for name, call in (("fmi2SetFMUstate", lambda: f.fmi2SetFMUstate(c, states[other])),
                               ("fmi2SerializedFMUstateSize",
                                lambda: f.fmi2SerializedFMUstateSize(c, states[other], byref(c_size_t()))),
                               ("fmi2FreeFMUstate", lambda: f.fmi2FreeFMUstate(c, byref(c_void_p(states[other].value)))),
                               ("fmi2GetFMUstate", lambda: f.fmi2GetFMUstate(c, byref(c_void_p(states[other].value))))):
                assert call() == ERROR, (m, other, name)
                assert "not a state of" in f.messages()[-1]
            # a serialized state of another model
            assert f.deserialize(c, blobs[other])[0] == ERROR
        blob = blobs[m]
        assert_corrupted_blobs_rejected(f, c, blob, rng, m)
        # a too-small buffer for serialization
        assert f.fmi2SerializeFMUstate(c, states[m], (c_char * 4)(), 4) == ERROR
        assert "smaller" in f.messages()[-1]
        # and the instance is still fine
        assert f.deserialize(c, blob)[0] == OK and f.fmi2DoStep(c, 0.0, 1e-3, 1) == OK
    for m, f in fs.items():
        f.free_instance(comps[m])



# --- states with a valid checksum whose content is impossible ------------------------------------

def fnv1a64(data: bytes) -> int:
    """The 64-bit FNV-1a hash (its published offset basis and prime), the serialized state's checksum."""
    h = 0xCBF29CE484222325
    for b in data:
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def resealed(blob: bytes, patches: dict[int, bytes]) -> bytes:
    """blob with bytes of its instance data replaced (offset into the data -> bytes) and its checksum
    made right again, so that only the checks behind the checksum can refuse it."""
    out = bytearray(blob)
    for offset, value in patches.items():
        out[STATE_FIELDS["data"] + offset:STATE_FIELDS["data"] + offset + len(value)] = value
    out[-8:] = fnv1a64(bytes(out[:-8])).to_bytes(8, "little")
    return bytes(out)


def header_define(f: RawFMU, name: str) -> int:
    """A #define of the FMU's generated sources/variables.h."""
    text = (Path(f.folder) / "sources" / "variables.h").read_text()
    return int(re.search(rf"#define {name} (\d+)", text).group(1))


def data_offsets(f: RawFMU, blob_of) -> dict:
    """Where FmuData's fields lie in a serialized state's data, each found by a value put there
    through the API (blob_of(values, derivatives) serializes an instance given them): the time,
    the value table (indexed by value reference) and the input-derivative table ([vr][order - 1])."""
    slots = max(header_define(f, "MAX_INPUT_DERIVATIVE_ORDER"), 1)
    name = first(f, "input")
    data = bytes(serialized_data(blob_of({name: 0.123456789}, {})))
    values = data.index(np.float64(0.123456789).tobytes()) - 8 * f.vr[name]
    derivatives = values + 8 * header_define(f, "N_VARIABLES")
    interpolated = INTERPOLATED.get(f.identifier)
    if interpolated:      # the table where a derivative set through the API lands
        data = bytes(serialized_data(blob_of({}, {interpolated: (2, 987.654321)})))
        assert data.index(np.float64(987.654321).tobytes()) == derivatives + 8 * (slots * f.vr[interpolated] + 1)
    return {"time": 8, "values": values, "derivatives": derivatives, "slots": slots}


@pytest.mark.parametrize("model", MODELS)
def test_states_resealed_with_impossible_content_are_refused(fmu_dir, model):
    """A serialized state whose checksum is right but whose content no instance can reach (a phase
    that is none or two, a time or value that is not finite, a derivative of a variable that
    takes none) is refused with a message; the same state
    resealed with content an instance can reach (a derivative it takes) is taken, and the
    derivative applies to the next step as if set through the API."""
    f = RawFMU(fmu_dir / f"{model}.fmu")
    c = f.instantiate(model)
    assert f.initialize(c, start=0.25) == OK

    def blob_of(values: dict, derivatives: dict) -> bytes:
        assert f.set(c, **values) == OK
        for name, (order, value) in derivatives.items():
            assert f.fmi2SetRealInputDerivatives(c, vr_array([f.vr[name]]), 1, (c_int * 1)(order),
                                                 (c_double * 1)(value)) == OK
        state = f.get_state(c)[1]
        blob = f.serialize(c, state)[1]
        assert f.free_state(c, state) == OK
        return blob

    at = data_offsets(f, blob_of)
    blob = blob_of({}, {})
    data = serialized_data(blob)
    assert np.frombuffer(data[8:16].tobytes())[0] == 0.25       # the time where data_offsets says
    output = first(f, "output")
    impossible = {
        "phase 0": ({0: (0).to_bytes(4, "little")}, "phase 0"),
        "two phases": ({0: (4 | 2).to_bytes(4, "little")}, "phase 6"),
        "no such phase": ({0: (128).to_bytes(4, "little")}, "phase 128"),
        "time NaN": ({at["time"]: np.float64("nan").tobytes()}, "is not finite"),
        "output inf": ({at["values"] + 8 * f.vr[output]: np.float64("inf").tobytes()}, f"{output} is not finite"),
        "a derivative of an output": ({at["derivatives"] + 8 * at["slots"] * f.vr[output]: np.float64(1.0).tobytes()},
                                      f"derivative of {output}, which takes none"),
    }
    if model not in INTERPOLATED:          # its inputs are held over each step: they take none
        held = first(f, "input")
        impossible["a derivative of a held input"] = (
            {at["derivatives"] + 8 * at["slots"] * f.vr[held]: np.float64(1.0).tobytes()},
            f"derivative of {held}, which takes none")
    for case, (patch, message) in impossible.items():
        n_log = len(f.log)
        assert f.deserialize(c, resealed(blob, patch))[0] == ERROR, case
        assert len(f.log) > n_log and "corrupted" in f.messages()[-1] and message in f.messages()[-1], \
            (case, f.messages()[-1])
    assert f.deserialize(c, resealed(blob, {}))[0] == OK        # resealing alone changes nothing
    earlier = bytearray(blob)       # a state of the format before: its magic "L1PCST02"
    earlier[6:8] = b"02"
    assert f.deserialize(c, bytes(earlier))[0] == ERROR
    assert "serialized by an earlier build (format 02; this build reads 03)" in f.messages()[-1]

    name = INTERPOLATED.get(model)
    if name:            # a derivative the input takes: taken, and it drives the next step
        entry = at["derivatives"] + 8 * (at["slots"] * f.vr[name] + 1)
        ok, state = f.deserialize(c, resealed(blob, {entry: np.float64(4.0e5).tobytes()}))
        assert ok == OK and f.fmi2SetFMUstate(c, state) == OK
        assert f.fmi2DoStep(c, 0.25, 1e-3, 1) == OK
        restored = f.get(c, "a")[1]
        assert f.deserialize(c, blob)[0] == OK
        ok, state = f.deserialize(c, blob)
        assert f.fmi2SetFMUstate(c, state) == OK
        assert f.fmi2SetRealInputDerivatives(c, vr_array([f.vr[name]]), 1, (c_int * 1)(2),
                                             (c_double * 1)(4.0e5)) == OK
        assert f.fmi2DoStep(c, 0.25, 1e-3, 1) == OK
        through_api = f.get(c, "a")[1]
        assert f.fmi2SetFMUstate(c, state) == OK and f.fmi2DoStep(c, 0.25, 1e-3, 1) == OK
        assert restored == through_api != f.get(c, "a")[1]
    f.free_instance(c)

# --- FMI 2.0 Model Exchange (the plant) ----------------------------------------------------------

ME_STATES = ["Instantiated", "InitializationMode", "EventMode", "ContinuousTimeMode", "Terminated", "Error"]
ME_ALL = set(ME_STATES)
EVALUATED = {"InitializationMode", "EventMode", "ContinuousTimeMode", "Terminated", "Error"}
# parameters with which the plant's initial outputs are not finite: the initialization fails
BAD_INITIAL_STATE = dict(y_0=0.26, v_0=1e300, d_stop=1e10)


def test_no_inf_reaches_the_host_and_every_state_taken_reads_back(fmu_dir):
    """Values the model cannot compute are never handed over with OK: a getter discards at an
    integrator's trial state (Model Exchange) and refuses in Initialization Mode; a tunable
    parameter that would make them is refused and changes nothing; and an FMU state taken after
    a trial state deserializes again."""
    f = RawFMU(fmu_dir / "PneumaticActuator.fmu")
    def round_trip(c) -> int:
        status, state = f.get_state(c)
        assert status == OK
        _, blob = f.serialize(c, state)
        return f.deserialize(c, blob)[0]
    # Model Exchange: a trial state too fast for the equations, then a good one again
    c = bring_to_me(f, "ContinuousTimeMode")
    assert f.fmi2SetContinuousStates(c, (c_double * 4)(0.01, 1e308, 4e5, 4e5), 4) == OK
    assert f.fmi2GetDerivatives(c, (c_double * 4)(), 4) == DISCARD
    assert f.get(c, "a")[0] == DISCARD and "a = " in f.messages()[-1] and "not a finite number" in f.messages()[-1]
    assert f.get_state(c)[0] == DISCARD          # no state of a trial point, and no error either: the run goes on
    assert f.fmi2SetContinuousStates(c, (c_double * 4)(0.01, 0.0, 4e5, 4e5), 4) == OK
    assert round_trip(c) == OK
    status, (a,) = f.get(c, "a")
    assert status == OK and math.isfinite(a)
    # a tunable mass that overflows the acceleration is judged at the state now, not by the
    # values a discarded trial state left behind
    assert f.set(c, F_ext=1e3) == OK
    assert f.fmi2SetContinuousStates(c, (c_double * 4)(0.01, 1e308, 4e5, 4e5), 4) == OK
    assert f.fmi2GetDerivatives(c, (c_double * 4)(), 4) == DISCARD
    assert f.fmi2SetContinuousStates(c, (c_double * 4)(0.01, 0.0, 4e5, 4e5), 4) == OK
    assert f.fmi2EnterEventMode(c) == OK
    assert f.set(c, M=1e-310) == ERROR and "not a finite number" in f.messages()[-1]
    f.free_instance(c)
    # co-simulation: a tunable mass so small that the acceleration overflows
    c = bring_to(f, "StepComplete")
    assert f.fmi2DoStep(c, 0.0, 1e-3, 1) == OK
    assert f.set(c, F_ext=1e3) == OK
    before = f.get(c, "M")
    assert f.set(c, M=1e-310) == ERROR and "a = " in f.messages()[-1] and "not a finite number" in f.messages()[-1]
    assert f.get(c, "M") == before and f.fmi2DoStep(c, 1e-3, 1e-3, 1) == OK
    assert round_trip(c) == OK
    f.free_instance(c)
    # Initialization Mode: parameters whose initial outputs are not finite
    c = f.instantiate("init")
    assert f.set(c, **BAD_INITIAL_STATE) == OK
    assert f.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == OK and f.fmi2EnterInitializationMode(c) == OK
    assert f.get(c, "a")[0] == ERROR and "not a finite number" in f.messages()[-1]
    assert f.get_state(c)[0] == ERROR and "not a finite number" in f.messages()[-1]
    assert f.set(c, v_0=0.0) == OK and f.get(c, "a")[0] == OK and round_trip(c) == OK
    f.free_instance(c)


def me_calls(f: RawFMU):
    """The FMI 2.0 Model Exchange functions with the Model Exchange states that allow them
    (FMI 2.0 section 3.2.3; fmi2SetTime in Event Mode only for pure discrete-time FMUs)."""
    n = f.nx
    x = (c_double * max(n, 1))()
    flag, flag2 = c_int(), c_int()
    from fmpy.fmi2 import fmi2EventInfo
    info = fmi2EventInfo()

    def set_states(c):  # a physical state: y, v, p_P, p_N
        return f.fmi2SetContinuousStates(c, (c_double * 4)(0.01, 0.0, 5e5, 5e5), n)

    return [
        ("fmi2EnterEventMode", {"EventMode", "ContinuousTimeMode"}, lambda c: f.fmi2EnterEventMode(c)),
        ("fmi2NewDiscreteStates", {"EventMode"}, lambda c: f.fmi2NewDiscreteStates(c, byref(info))),
        ("fmi2EnterContinuousTimeMode", {"EventMode"}, lambda c: f.fmi2EnterContinuousTimeMode(c)),
        ("fmi2CompletedIntegratorStep", {"ContinuousTimeMode"},
         lambda c: f.fmi2CompletedIntegratorStep(c, 1, byref(flag), byref(flag2))),
        ("fmi2SetTime", {"ContinuousTimeMode"}, lambda c: f.fmi2SetTime(c, 0.0)),
        ("fmi2SetContinuousStates", {"ContinuousTimeMode"}, set_states),
        ("fmi2GetDerivatives", EVALUATED, lambda c: f.fmi2GetDerivatives(c, x, n)),
        ("fmi2GetEventIndicators", EVALUATED, lambda c: f.fmi2GetEventIndicators(c, (c_double * 2)(), 2)),
        ("fmi2GetContinuousStates", EVALUATED, lambda c: f.fmi2GetContinuousStates(c, x, n)),
        ("fmi2GetNominalsOfContinuousStates", ME_ALL, lambda c: f.fmi2GetNominalsOfContinuousStates(c, x, n)),
    ]


def bring_to_me(f: RawFMU, state: str):
    c = f.instantiate(state, me=True)
    assert c
    if state == "Instantiated":
        return c
    if state == "Error":
        f.set(c, **BAD_INITIAL_STATE)
    assert f.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == OK and f.fmi2EnterInitializationMode(c) == OK
    if state == "InitializationMode":
        return c
    if state == "Error":
        assert f.fmi2ExitInitializationMode(c) == ERROR and "not a finite number" in f.messages()[-1]
        assert f.fmi2EnterEventMode(c) == ERROR and "state Error" in f.messages()[-1]
        return c
    assert f.fmi2ExitInitializationMode(c) == OK  # -> Event Mode
    if state == "ContinuousTimeMode":
        assert f.fmi2EnterContinuousTimeMode(c) == OK
    elif state == "Terminated":
        assert f.fmi2Terminate(c) == OK
    return c


def me2_rows(f: RawFMU):
    """The FMI 2.0 Model Exchange state table: the common functions in the Model Exchange states,
    the co-simulation-only ones never, and the Model Exchange functions."""
    table = {name: (allowed, call) for name, allowed, call in calls(f)}
    # the common functions in the Model Exchange states (FMI 2.0 section 3.2.3) ...
    me = {
        "fmi2SetupExperiment": {"Instantiated"}, "fmi2EnterInitializationMode": {"Instantiated"},
        "fmi2ExitInitializationMode": {"InitializationMode"}, "fmi2Terminate": {"EventMode", "ContinuousTimeMode"},
        "fmi2GetReal": ME_ALL - {"Instantiated"}, "fmi2GetInteger": ME_ALL - {"Instantiated"},
        "fmi2GetBoolean": ME_ALL - {"Instantiated"}, "fmi2GetString": ME_ALL - {"Instantiated"},
        "fmi2SetReal": ME_ALL - {"Terminated", "Error"}, "fmi2SetInteger": ME_ALL - {"Terminated", "Error"},
        "fmi2SetBoolean": ME_ALL - {"Terminated", "Error"}, "fmi2SetString": ME_ALL - {"Terminated", "Error"},
        "fmi2GetDirectionalDerivative": EVALUATED,
    }
    # ... the co-simulation-only ones never, the rest in every state
    cs_only = {"fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives", "fmi2DoStep", "fmi2CancelStep",
               "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus", "fmi2GetBooleanStatus",
               "fmi2GetStringStatus"}
    rows = [(name, me.get(name, set() if name in cs_only else ME_ALL), call)
            for name, (_, call) in table.items() if name not in FMI2_ME_FUNCTIONS]
    rows += me_calls(f)
    return rows


def run_state_table(f, states, bring_to_state, rows, after, reset, discard_kinds=frozenset()):
    """Every call in every state: allowed ones succeed (without an error message), the others
    return an error with a message naming the function; reset and `after` work afterwards."""
    covered = set()
    for name, allowed, call in rows:
        covered.add(name)
        for state in states:
            c = bring_to_state(state)
            n_log = len(f.log)
            status = call(c)
            new_errors = [m for _, _, s, _, m in f.log[n_log:] if s >= DISCARD]
            where = f"{f.identifier}: {name} in {state}"
            if state in allowed:
                assert status == (DISCARD if name in discard_kinds else OK), f"{where}: {status} {new_errors}"
                assert (status == OK) == (not new_errors), where
            else:
                assert status == ERROR, f"{where} returned {status}"
                assert new_errors and name.split("[")[0] in new_errors[-1], \
                    f"{where}: no message naming the function: {new_errors}"
            assert reset(c) == OK, where
            assert after(c), where
            f.free_instance(c)
    return covered


# --- FMI 3.0: the state machines of Co-Simulation and Model Exchange ----------------------------

CS3_STATES = ["Instantiated", "InitializationMode", "StepMode", "Terminated", "Error"]
# instantiation (tested in tests/test_fmi3.py), freeing and the version inquiry have no state
UNTESTABLE3 = {"fmi3GetVersion", "fmi3InstantiateModelExchange", "fmi3InstantiateCoSimulation",
               "fmi3InstantiateScheduledExecution", "fmi3FreeInstance"}


@pytest.fixture(params=MODELS)
def raw3(request, fmu_dir):
    return RawFMU3(fmu_dir / "fmi3" / f"{request.param}.fmu")


def force_error_state3(f: RawFMU3, c) -> None:
    assert f.set(c, **ABSURD_INPUTS[f.identifier]) == OK
    assert f.do_step(c, 0.0, 1e-3) == ERROR
    assert f.do_step(c, 0.0, 1e-3) == ERROR and "state Error" in f.messages()[-1]


def bring_to3(f: RawFMU3, state: str, me: bool = False):
    c = f.instantiate(state, me=me)
    assert c
    if state == "Instantiated":
        return c
    if me and state == "Error":
        f.set(c, **BAD_INITIAL_STATE)
    assert f.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0) == OK
    if state == "InitializationMode":
        return c
    if me and state == "Error":
        assert f.fmi3ExitInitializationMode(c) == ERROR
        return c
    assert f.fmi3ExitInitializationMode(c) == OK
    if state == "Terminated":
        assert f.fmi3Terminate(c) == OK
    elif state == "Error":
        force_error_state3(f, c)
    elif state == "ContinuousTimeMode":
        assert f.fmi3EnterContinuousTimeMode(c) == OK
    return c


def calls3(f: RawFMU3, me: bool):
    """(function, allowed states of the FMI 3.0 state machine of the interface, call with valid
    arguments). Functions of capabilities the FMUs lack (Event Mode in co-simulation, clocks,
    configuration, output derivatives, scheduled execution, per-element dependencies) are
    always an error; their getters and setters with no reference have nothing to refuse."""
    states = ME_STATES if me else CS3_STATES
    every = set(states)
    running = {"EventMode", "ContinuousTimeMode"} if me else {"StepMode"}
    inp, out = f.vr[next(v.name for v in f.md.modelVariables if v.causality == "input")], \
        f.vr[next(v.name for v in f.md.modelVariables if v.causality == "output")]
    provides = f.md.coSimulation.providesAdjointDerivatives
    d1, d4 = (c_double * 1)(), (c_double * 4)()
    b = [c_bool() for _ in range(5)]
    n = f.nx
    size = c_size_t()

    def set_states(c):  # a physical state: y, v, p_P, p_N
        return f.fmi3SetContinuousStates(c, (c_double * 4)(0.01, 0.0, 5e5, 5e5), n)

    flags = (c_bool(), c_bool(), c_bool(), c_double())
    derivative = EVALUATED | {"StepMode"} if provides else set()
    no_vr = (None, 0, None, 0)
    rows = [
        ("fmi3SetDebugLogging", every, lambda c: f.fmi3SetDebugLogging(c, True, 0, None)),
        ("fmi3EnterInitializationMode", {"Instantiated"},
         lambda c: f.fmi3EnterInitializationMode(c, True, 1e-6, 0.0, True, 10.0)),
        ("fmi3ExitInitializationMode", {"InitializationMode"}, lambda c: f.fmi3ExitInitializationMode(c)),
        ("fmi3EnterEventMode", {"ContinuousTimeMode"} if me else set(), lambda c: f.fmi3EnterEventMode(c)),
        ("fmi3Terminate", running, lambda c: f.fmi3Terminate(c)),
        ("fmi3Reset", every, lambda c: f.fmi3Reset(c)),
        ("fmi3GetFloat64", every, lambda c: f.fmi3GetFloat64(c, vr_array([out]), 1, d1, 1)),
        ("fmi3SetFloat64", {"Instantiated", "InitializationMode"} | running,
         lambda c: f.fmi3SetFloat64(c, vr_array([inp]), 1, (c_double * 1)(0.0), 1)),
        ("fmi3GetInt32", every, lambda c: f.fmi3GetInt32(c, *no_vr)),
        ("fmi3SetInt32", {"Instantiated", "InitializationMode"} | running, lambda c: f.fmi3SetInt32(c, *no_vr)),
        ("fmi3GetBoolean", every, lambda c: f.fmi3GetBoolean(c, *no_vr)),
        ("fmi3SetBoolean", {"Instantiated", "InitializationMode"} | running, lambda c: f.fmi3SetBoolean(c, *no_vr)),
        ("fmi3GetFMUState", every, with_state(f, lambda c, s: OK)),
        ("fmi3SetFMUState", every, with_state(f, lambda c, s: f.fmi3SetFMUState(c, s))),
        ("fmi3FreeFMUState", every, lambda c: f.fmi3FreeFMUState(c, byref(f.get_state(c)[1]))),
        ("fmi3SerializedFMUStateSize", every, with_state(f, lambda c, s: f.fmi3SerializedFMUStateSize(c, s, byref(size)))),
        ("fmi3SerializeFMUState", every, with_state(f, lambda c, s: f.serialize(c, s)[0])),
        ("fmi3DeserializeFMUState", every, with_state(f, lambda c, s: deserialize_own_state(f, c, s))),
        ("fmi3GetDirectionalDerivative", derivative & every,
         lambda c: f.fmi3GetDirectionalDerivative(c, vr_array([out]), 1, vr_array([inp]), 1, (c_double * 1)(1.0), 1,
                                                  d1, 1)),
        ("fmi3GetAdjointDerivative", derivative & every,
         lambda c: f.fmi3GetAdjointDerivative(c, vr_array([out]), 1, vr_array([inp]), 1, (c_double * 1)(1.0), 1, d1, 1)),
        ("fmi3EnterConfigurationMode", set(), lambda c: f.fmi3EnterConfigurationMode(c)),
        ("fmi3ExitConfigurationMode", set(), lambda c: f.fmi3ExitConfigurationMode(c)),
        ("fmi3EvaluateDiscreteStates", set(), lambda c: f.fmi3EvaluateDiscreteStates(c)),
        ("fmi3UpdateDiscreteStates", {"EventMode"} if me else set(),
         lambda c: f.fmi3UpdateDiscreteStates(c, *map(byref, b), byref(c_double()))),
        ("fmi3GetNumberOfVariableDependencies", set(), lambda c: f.fmi3GetNumberOfVariableDependencies(c, out, byref(size))),
        ("fmi3GetVariableDependencies", set(),
         lambda c: f.fmi3GetVariableDependencies(c, out, None, None, None, None, 0)),
        ("fmi3EnterStepMode", set(), lambda c: f.fmi3EnterStepMode(c)),
        ("fmi3GetOutputDerivatives", set(),
         lambda c: f.fmi3GetOutputDerivatives(c, vr_array([out]), 1, (ctypes_int32 * 1)(1), d1, 1)),
        ("fmi3DoStep", set() if me else {"StepMode"},
         lambda c: f.fmi3DoStep(c, 0.0, 1e-3 if f.identifier == "PneumaticActuator" else 2e-3, True, *map(byref, flags))),
        ("fmi3ActivateModelPartition", set(), lambda c: f.fmi3ActivateModelPartition(c, 0, 0.0)),
        # Model Exchange
        ("fmi3EnterContinuousTimeMode", {"EventMode"} if me else set(), lambda c: f.fmi3EnterContinuousTimeMode(c)),
        ("fmi3CompletedIntegratorStep", {"ContinuousTimeMode"} if me else set(),
         lambda c: f.fmi3CompletedIntegratorStep(c, True, byref(b[0]), byref(b[1]))),
        ("fmi3SetTime", running if me else set(), lambda c: f.fmi3SetTime(c, 0.0)),
        ("fmi3SetContinuousStates", {"ContinuousTimeMode"} if me else set(), set_states),
        ("fmi3GetContinuousStateDerivatives", EVALUATED if me else set(),
         lambda c: f.fmi3GetContinuousStateDerivatives(c, d4, n)),
        ("fmi3GetEventIndicators", EVALUATED if me else set(), lambda c: f.fmi3GetEventIndicators(c, (c_double * 2)(), 2 if me else 0)),
        ("fmi3GetContinuousStates", EVALUATED if me else set(), lambda c: f.fmi3GetContinuousStates(c, d4, n)),
        ("fmi3GetNominalsOfContinuousStates", ME_ALL if me else set(),
         lambda c: f.fmi3GetNominalsOfContinuousStates(c, d4, n)),
        ("fmi3GetNumberOfEventIndicators", ME_ALL if me else set(),
         lambda c: f.fmi3GetNumberOfEventIndicators(c, byref(size))),
        ("fmi3GetNumberOfContinuousStates", ME_ALL if me else set(),
         lambda c: f.fmi3GetNumberOfContinuousStates(c, byref(size))),
    ]
    # the types and clocks no model has: nothing asked, nothing refused, in the states of their kind
    readable, writable = every, {"Instantiated", "InitializationMode"} | running
    for t in ("Float32", "Int8", "UInt8", "Int16", "UInt16", "UInt32", "Int64", "UInt64"):
        rows.append((f"fmi3Get{t}", readable, lambda c, t=t: getattr(f, f"fmi3Get{t}")(c, *no_vr)))
        rows.append((f"fmi3Set{t}", writable, lambda c, t=t: getattr(f, f"fmi3Set{t}")(c, *no_vr)))
    rows += [
        ("fmi3GetString", readable, lambda c: f.fmi3GetString(c, *no_vr)),
        ("fmi3SetString", writable, lambda c: f.fmi3SetString(c, *no_vr)),
        ("fmi3GetBinary", readable, lambda c: f.fmi3GetBinary(c, None, 0, None, None, 0)),
        ("fmi3SetBinary", writable, lambda c: f.fmi3SetBinary(c, None, 0, None, None, 0)),
        ("fmi3GetClock", every, lambda c: f.fmi3GetClock(c, None, 0, None)),
        ("fmi3SetClock", every, lambda c: f.fmi3SetClock(c, None, 0, None)),
        ("fmi3GetIntervalDecimal", every, lambda c: f.fmi3GetIntervalDecimal(c, None, 0, None, None)),
        ("fmi3GetIntervalFraction", every, lambda c: f.fmi3GetIntervalFraction(c, None, 0, None, None, None)),
        ("fmi3GetShiftDecimal", every, lambda c: f.fmi3GetShiftDecimal(c, None, 0, None)),
        ("fmi3GetShiftFraction", every, lambda c: f.fmi3GetShiftFraction(c, None, 0, None, None)),
        ("fmi3SetIntervalDecimal", every, lambda c: f.fmi3SetIntervalDecimal(c, None, 0, None)),
        ("fmi3SetIntervalFraction", every, lambda c: f.fmi3SetIntervalFraction(c, None, 0, None, None)),
        ("fmi3SetShiftDecimal", every, lambda c: f.fmi3SetShiftDecimal(c, None, 0, None)),
        ("fmi3SetShiftFraction", every, lambda c: f.fmi3SetShiftFraction(c, None, 0, None, None)),
        # ... and with a reference: there is no clock to refer to
        ("fmi3GetClock[vr]", set(), lambda c: f.fmi3GetClock(c, vr_array([out]), 1, (c_bool * 1)())),
        ("fmi3SetIntervalDecimal[vr]", set(), lambda c: f.fmi3SetIntervalDecimal(c, vr_array([out]), 1, d1)),
    ]
    return rows


from ctypes import c_bool, c_int32 as ctypes_int32  # noqa: E402


def after3(f: RawFMU3, me: bool):
    def check(c):
        if f.initialize(c) != OK:
            return False
        if me:
            return f.fmi3EnterContinuousTimeMode(c) == OK and f.fmi3GetContinuousStateDerivatives(c, (c_double * 4)(), 4) == OK
        return f.do_step(c, 0.0, 1e-3) == OK
    return check


UNTESTABLE2 = {"fmi2Instantiate", "fmi2FreeInstance", "fmi2GetTypesPlatform", "fmi2GetVersion"}
#: functions whose allowed calls return fmi2Discard: their kinds exist for asynchronous steps only
DISCARD_KINDS2 = frozenset({"fmi2GetStatus", "fmi2GetIntegerStatus", "fmi2GetStringStatus"})


def state_table(version: int, interface: str, f):
    """The adapter of each FMI version and interface for run_state_table: (its states, how to bring
    a new instance to one, the rows (function, allowed states, call), the check after a reset, the
    reset function, the functions whose allowed calls discard, the functions to cover)."""
    if version == 2 and interface == "cs":
        return (STATES, lambda s: bring_to(f, s), calls(f),
                lambda c: f.initialize(c) == OK and f.fmi2DoStep(c, 0.0, 1e-3, 1) == OK, f.fmi2Reset, DISCARD_KINDS2,
                (FMI2_CS_FUNCTIONS | (FMI2_ME_FUNCTIONS if f.model_exchange else set())) - UNTESTABLE2)
    if version == 2:
        return (ME_STATES, lambda s: bring_to_me(f, s), me2_rows(f),
                lambda c: f.initialize(c) == OK and f.fmi2EnterContinuousTimeMode(c) == OK
                and f.fmi2GetDerivatives(c, (c_double * 4)(), 4) == OK, f.fmi2Reset, frozenset(),
                (FMI2_CS_FUNCTIONS | FMI2_ME_FUNCTIONS) - UNTESTABLE2)
    me = interface == "me"
    return (ME_STATES if me else CS3_STATES, lambda s: bring_to3(f, s, me=me), calls3(f, me=me), after3(f, me),
            f.fmi3Reset, frozenset(), FMI3_FUNCTIONS - UNTESTABLE3)


#: (FMI version, interface, model): co-simulation for every model, Model Exchange for the plant
STATE_TABLE_CASES = [(v, "cs", m) for v in (2, 3) for m in MODELS] + [(v, "me", "PneumaticActuator") for v in (2, 3)]


@pytest.mark.parametrize("version,interface,model", STATE_TABLE_CASES)
def test_every_function_in_every_state(fmu_dir, version, interface, model):
    """Allowed calls succeed; every call the version's state table forbids (or that a capability
    flag rules out) returns an error with a log message naming the function; none crashes, and the
    instance can always be reset and run afterwards. Every function of the API is covered."""
    f = RawFMU(fmu_dir / f"{model}.fmu") if version == 2 else RawFMU3(fmu_dir / "fmi3" / f"{model}.fmu")
    states, bring, rows, after, reset, discard_kinds, functions = state_table(version, interface, f)
    covered = run_state_table(f, states, bring, rows, after, reset, discard_kinds)
    assert {name.split("[")[0] for name in covered} == functions


# --- FMI 3.0: NULL arguments, unknown references, non-finite values --------------------------------

def test_fmi3_null_arguments_are_errors_with_messages(raw3):
    f = raw3
    c = bring_to3(f, "StepMode")
    inp = vr_array([f.vr[next(v.name for v in f.md.modelVariables if v.causality == "input")]])
    d1 = (c_double * 1)()
    cases = {
        "fmi3GetFloat64": [(c, None, 1, d1, 1), (c, inp, 1, None, 1)],
        "fmi3SetFloat64": [(c, None, 1, d1, 1), (c, inp, 1, None, 1)],
        "fmi3GetInt32": [(c, None, 1, (ctypes_int32 * 1)(), 1), (c, inp, 1, None, 1)],
        "fmi3SetBoolean": [(c, None, 1, (c_bool * 1)(), 1), (c, inp, 1, None, 1)],
        "fmi3GetString": [(c, None, 1, (c_char_p * 1)(), 1), (c, inp, 1, None, 1)],
        "fmi3SetDebugLogging": [(c, True, 2, None)],
        "fmi3GetFMUState": [(c, None)],
        "fmi3SetFMUState": [(c, None)],
        "fmi3FreeFMUState": [(c, None)],
        "fmi3SerializedFMUStateSize": [(c, None, byref(c_size_t())), (c, f.get_state(c)[1], None)],
        "fmi3SerializeFMUState": [(c, None, None, 10_000), (c, f.get_state(c)[1], None, 10_000)],
        "fmi3DeserializeFMUState": [(c, None, 100, byref(c_void_p()))],
        "fmi3DoStep": [(c, 0.0, 1e-3, True, None, None, None, None)],
    }
    for name, arg_lists in cases.items():
        for args in arg_lists:
            n_log = len(f.log)
            assert getattr(f, name)(*args) == ERROR, name
            assert len(f.log) > n_log and "NULL" in f.log[-1][4], f"{name}: {f.log[n_log:]}"
    assert f.fmi3DoStep(None, 0.0, 1e-3, True, None, None, None, None) == ERROR  # NULL instance: no crash
    assert f.fmi3GetFloat64(None, inp, 1, d1, 1) == ERROR
    f.fmi3FreeInstance(None)
    assert f.do_step(c, 0.0, 1e-3) == OK
    f.free_instance(c)


def test_fmi3_unknown_references_wrong_types_and_non_finite_values_change_nothing(raw3):
    f = raw3
    c = bring_to3(f, "StepMode")
    n = len(f.md.modelVariables)  # the table plus time: n - 1 is time, n the first unknown reference
    inp_name = next(v.name for v in f.md.modelVariables if v.causality == "input")
    inp = f.vr[inp_name]
    _, before = f.get(c, inp_name)
    for bad in (n, n + 1, 2**31, 2**32 - 1):
        for name, buf in (("fmi3GetFloat64", c_double), ("fmi3SetFloat64", c_double), ("fmi3GetInt32", ctypes_int32),
                          ("fmi3SetInt32", ctypes_int32), ("fmi3GetBoolean", c_bool), ("fmi3SetBoolean", c_bool)):
            assert getattr(f, name)(c, vr_array([bad]), 1, (buf * 1)(), 1) == ERROR, (name, bad)
            assert f"unknown value reference {bad}" in f.messages()[-1]
    assert f.fmi3SetFloat64(c, vr_array([inp, n]), 2, (c_double * 2)(0.123, 0.0), 2) == ERROR
    assert f.get(c, inp_name)[1] == before
    for bad in (math.nan, math.inf, -math.inf):
        assert f.fmi3SetFloat64(c, vr_array([inp]), 1, (c_double * 1)(bad), 1) == ERROR and "finite" in f.messages()[-1]
    assert f.get(c, inp_name)[1] == before
    for v in f.md.modelVariables:
        if v.causality in ("output", "local", "calculatedParameter") and v.type == "Float64":
            assert f.fmi3SetFloat64(c, vr_array([v.valueReference]), 1, (c_double * 1)(0.0), 1) == ERROR
            assert v.name in f.messages()[-1]
    # every Real parameter refuses NaN before initialization too, naming it
    fresh = f.instantiate("fresh")
    for v in f.md.modelVariables:
        if v.causality == "parameter" and v.type == "Float64":
            assert f.fmi3SetFloat64(fresh, vr_array([v.valueReference]), 1, (c_double * 1)(math.nan), 1) == ERROR
            assert v.name in f.messages()[-1]
    f.free_instance(fresh)
    assert f.do_step(c, 0.0, 1e-3) == OK
    f.free_instance(c)


# --- FMI 3.0: FMU states ---------------------------------------------------------------------

def test_fmi3_foreign_and_corrupted_states_are_rejected(fmu_dir):
    fs = {m: RawFMU3(fmu_dir / "fmi3" / f"{m}.fmu") for m in MODELS}
    comps, states, blobs = initialized_states(fs)
    rng = random.Random(6)
    for m, f in fs.items():
        c = comps[m]
        for other in MODELS:
            if other == m:
                continue
            assert f.fmi3SetFMUState(c, states[other]) == ERROR and "not a state of" in f.messages()[-1]
            assert f.fmi3FreeFMUState(c, byref(c_void_p(states[other].value))) == ERROR
            assert f.deserialize(c, blobs[other])[0] == ERROR
        blob = blobs[m]
        assert_corrupted_blobs_rejected(f, c, blob, rng, m)
        assert f.fmi3SerializeFMUState(c, states[m], (c_char * 4)(), 4) == ERROR and "smaller" in f.messages()[-1]
        assert f.deserialize(c, blob)[0] == OK and f.do_step(c, 0.0, 1e-3) == OK
    for m, f in fs.items():
        f.free_instance(comps[m])
