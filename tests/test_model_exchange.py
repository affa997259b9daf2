"""Model Exchange of the plant (FMI 2.0 and 3.0) and the exact partial derivatives.

- fmpy's simulate_fmu(fmi_type='ModelExchange', solver='CVode') matches the Python reference
  (plant/, DOP853 at rtol 1e-12) to 1e-6 m open loop, in both FMI versions, and the two versions
  give the same trajectory;
- fmi2/fmi3GetDirectionalDerivative (and fmi3GetAdjointDerivative) agree with central finite
  differences of the derivative function and the outputs at random states and inputs, to a
  relative 1e-6, in Model Exchange (knowns: states and inputs) and co-simulation (knowns: inputs);
- the Model Exchange calls keep to the rules of the core: no noise, state vectors of the right
  size and finite, derivatives outside the physical range discarded, states settable by value
  in Continuous-Time Mode;
- the master's integration of the ME plant (l1_pneumatic_cosim.master.model_exchange): its Dormand-Prince
  stepper in C follows the co-simulation plant to 1e-7 m over the 15 s loop and agrees with
  fmpy's CVode, an independent integrator, to 1e-7 m; reruns give the same bits; bad input
  derivatives and an unmeetable tolerance stop the run with one line; without a C compiler
  "auto" falls back to CVode with a warning. The ME plant has no bench sensors (a quantised or
  noisy y is no function of the state), so these loops run in exact sensing, the L1 one with the
  former default, variant 5 on its exact-state gains (the preset l1-v5).
"""
from __future__ import annotations

import math
import random
from ctypes import byref, c_bool, c_double, c_int, c_size_t

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.fmi2 import fmi2EventInfo

from fmu_util import RawFMU, RawFMU3, held_input_events, vr_array
from l1_pneumatic_cosim.plant.model import simulate as reference_simulate

OK, DISCARD, ERROR = 0, 2, 3
STATES = ["y_true", "v", "p_P_true", "p_N_true"]
DERIVATIVES = ["der_y_true", "der_v", "der_p_P", "der_p_N"]
OUTPUTS = ["y", "v", "a", "p_P", "p_N"]
INPUTS = ["u", "F_ext"]
LOCALS = ["q_P", "q_N", "F_stop", "F_fric"]


@pytest.fixture(params=[2, 3], ids=["fmi2", "fmi3"])
def version(request):
    return request.param


def plant_path(fmu_dir, version):
    return fmu_dir / "PneumaticActuator.fmu" if version == 2 else fmu_dir / "fmi3" / "PneumaticActuator.fmu"


# --- a uniform driver over both versions (Model Exchange and co-simulation instances) -----------

class Plant:
    """One plant instance with the calls the tests need, the same for FMI 2.0 and 3.0."""

    def __init__(self, fmu_dir, version, me=True, **parameters):
        self.version = version
        self.f = RawFMU(plant_path(fmu_dir, 2)) if version == 2 else RawFMU3(plant_path(fmu_dir, 3))
        self.me = me
        self.c = self.f.instantiate("plant", me=me)
        assert self.c
        if version == 2:
            assert self.f.fmi2SetupExperiment(self.c, 0, 0.0, 0.0, 0, 0.0) == OK
            for k, v in parameters.items():
                assert self.f.set(self.c, **{k: v}) == OK
            assert self.f.fmi2EnterInitializationMode(self.c) == OK
            self.status_init = self.f.fmi2ExitInitializationMode(self.c)
        else:
            self.status_init = self.f.initialize(self.c, **parameters)
        if me and self.status_init == OK:  # Event Mode after initialization; nothing to update there
            assert self.call("EnterContinuousTimeMode") == OK

    def call(self, name, *args):
        return getattr(self.f, f"fmi{self.version}{name}")(self.c, *args)

    def vrs(self, names):
        return vr_array([self.f.vr[n] for n in names])

    def set_states(self, x):
        return self.call("SetContinuousStates", (c_double * 4)(*x), 4)

    def event(self):
        """An event in Continuous-Time Mode: the relations taken anew at the state (a host does
        this where an event indicator changes sign); back in Continuous-Time Mode."""
        assert self.call("EnterEventMode") == OK
        if self.version == 2:
            info = fmi2EventInfo()
            assert self.f.fmi2NewDiscreteStates(self.c, byref(info)) == OK and not info.newDiscreteStatesNeeded
        else:
            flags = [c_bool() for _ in range(5)] + [c_double()]
            assert self.f.fmi3UpdateDiscreteStates(self.c, *map(byref, flags)) == OK and not flags[0].value
        assert self.call("EnterContinuousTimeMode") == OK

    def states(self):
        x = (c_double * 4)()
        assert self.call("GetContinuousStates", x, 4) == OK
        return list(x)

    def derivatives(self):
        dx = (c_double * 4)()
        status = self.call("GetDerivatives" if self.version == 2 else "GetContinuousStateDerivatives", dx, 4)
        return status, list(dx)

    def set(self, **values):
        return self.f.set(self.c, **values)

    def get(self, *names):
        status, values = self.f.get(self.c, *names)
        assert status == OK
        return values

    def directional(self, unknowns, knowns, seed):
        out = (c_double * len(unknowns))()
        args = [self.vrs(unknowns), len(unknowns), self.vrs(knowns), len(knowns), (c_double * len(seed))(*seed)]
        if self.version == 2:
            status = self.f.fmi2GetDirectionalDerivative(self.c, *args, out)
        else:
            status = self.f.fmi3GetDirectionalDerivative(self.c, *args, len(seed), out, len(unknowns))
        return status, list(out)

    def adjoint(self, unknowns, knowns, seed):
        out = (c_double * len(knowns))()
        status = self.f.fmi3GetAdjointDerivative(self.c, self.vrs(unknowns), len(unknowns), self.vrs(knowns),
                                                 len(knowns), (c_double * len(seed))(*seed), len(seed), out,
                                                 len(knowns))
        return status, list(out)

    def free(self):
        self.f.free_instance(self.c)


# --- fmpy's Model Exchange simulation against the Python reference ------------------------------

T_END, HOLD = 2.0, 0.01


def u_signal(t):
    return 1.5 * np.sin(2 * np.pi * 0.7 * t) + 0.3


def f_signal(t):
    return 40.0 * np.sin(2 * np.pi * 0.3 * t) - 10.0


def held_inputs():
    """The smooth signals sampled every HOLD s and held in between, as fmpy input events: a table
    with repeated time stamps at the switches. fmpy then stops CVode at every switch and
    restarts it, so the FMU sees exactly the piecewise-constant inputs that the Python reference
    (l1_pneumatic_cosim.plant.model.simulate: the inputs of t_k held over [t_k, t_k+1]) integrates. (A table of
    smooth samples without the repeated stamps is interpolated by fmpy only at its output
    points, and CVode, which steps past them, sees the new value late: that error is fmpy's, of
    some 1e-5 m here, and says nothing about the FMU.)"""
    return held_input_events(u_signal, f_signal, T_END, HOLD)


@pytest.fixture(scope="module")
def reference():
    def held(f):
        return lambda t: float(f(math.floor(t / HOLD + 1e-9) * HOLD))
    return reference_simulate(held(u_signal), held(f_signal), T_END, 1e-3)


def me_run(path):
    return simulate_fmu(str(path), fmi_type="ModelExchange", solver="CVode", stop_time=T_END, output_interval=1e-3,
                        relative_tolerance=1e-8, input=held_inputs(), output=["y", "v", "p_P", "p_N", "y_true"])


@pytest.mark.slow
def test_fmpy_model_exchange_matches_the_python_reference(fmu_dir, version, reference):
    result = me_run(plant_path(fmu_dir, version))
    y_ref = np.interp(result["time"], reference["t"], reference["y"])
    error = np.max(np.abs(result["y"] - y_ref))
    assert np.ptp(result["y"]) > 0.01             # the piston moves: tens of mm
    assert error < 1e-6, f"max |y - y_ref| = {error:.3g} m"
    assert np.array_equal(result["y"], result["y_true"])  # no noise in Model Exchange
    p_err = np.max(np.abs(result["p_P"] - np.interp(result["time"], reference["t"], reference["p_P"])))
    assert p_err < 1.0, f"max |p_P - p_P,ref| = {p_err:.3g} Pa"


def test_fmi2_and_fmi3_model_exchange_give_the_same_trajectory(fmu_dir):
    a, b = me_run(plant_path(fmu_dir, 2)), me_run(plant_path(fmu_dir, 3))
    for name in ("y", "v", "p_P", "p_N"):
        assert np.array_equal(a[name], b[name]), name


# --- partial derivatives against central finite differences ----------------------------------

FRICTION = dict(F_c=30.0, F_s=45.0, v_s=0.02, v_t=2e-3)
NOMINAL = {"y_true": 0.25, "v": 1.0, "p_P_true": 7e5, "p_N_true": 7e5, "u": 1.0, "F_ext": 100.0}


def random_point(rng):
    x = [rng.uniform(-0.2, 0.2), rng.uniform(-0.4, 0.4), rng.uniform(1.3e5, 6.8e5), rng.uniform(1.3e5, 6.8e5)]
    if rng.random() < 0.2:  # now and then on an end stop
        x[0] = rng.choice([-1, 1]) * rng.uniform(0.2505, 0.26)
    return x, {"u": rng.uniform(-12.0, 12.0), "F_ext": rng.uniform(-300.0, 300.0)}


def me_values(p: Plant, x, inputs, unknowns):
    """The unknowns (state derivatives, outputs, locals) at state x and the inputs."""
    assert p.set_states(x) == OK and p.set(**inputs) == OK
    status, dx = p.derivatives()
    assert status == OK
    values = dict(zip(DERIVATIVES, dx))
    values.update(zip(OUTPUTS + LOCALS, p.get(*(OUTPUTS + LOCALS))))
    return [values[n] for n in unknowns]


def compare(jac, fd, rows, columns, values, where):
    """Entry by entry: relative 1e-6, with a floor for entries that are 0 or negligible (their
    finite difference is a difference of two equal or nearly equal values): 1e-9 of the row's
    largest entry, or 1e-9 of the unknown's size per nominal size of the known."""
    for i, row in enumerate(rows):
        scale = max(abs(v) for v in jac[i])
        for j, col in enumerate(columns):
            err = abs(jac[i][j] - fd[i][j])
            floor = 1e-9 * max(scale, (abs(values[i]) + 1.0) / NOMINAL[col])
            assert err <= max(1e-6 * abs(jac[i][j]), floor), \
                f"{where}: d{row}/d{col} = {jac[i][j]:.12g}, finite differences {fd[i][j]:.12g}"


def central_differences(values_at, point, columns, lower=None):
    """d values / d column by central differences with a relative step of 1e-6 (of the value or,
    near 0, of its nominal size): O(h^2) truncation and O(eps/h) rounding, both ~1e-10 here. A
    column whose step down would leave its range (below lower[col]) takes a forward difference
    (exact where the values are linear in it)."""
    columns_fd = []
    for col in columns:
        h = 1e-6 * max(abs(point[col]), NOMINAL[col])
        up, down = dict(point), dict(point)
        up[col] += h
        if lower is None or point[col] - h >= lower[col]:
            down[col] -= h
            span = 2 * h
        else:
            span = h
        columns_fd.append([(a - b) / span for a, b in zip(values_at(up), values_at(down))])
    return [list(r) for r in zip(*columns_fd)]


@pytest.mark.parametrize("friction", [False, True], ids=["viscous", "dry-friction"])
def test_model_exchange_jacobian_equals_central_differences(fmu_dir, version, friction):
    p = Plant(fmu_dir, version, me=True, **(FRICTION if friction else {}))
    rng = random.Random(11 + version + 2 * friction)
    unknowns = DERIVATIVES + OUTPUTS + LOCALS
    knowns = STATES + INPUTS
    for trial in range(25):
        x, inputs = random_point(rng)
        point = dict(zip(STATES, x), **inputs)
        assert p.set_states(x) == OK
        p.event()  # the end-stop relation of the point, frozen over the differences

        def values_at(pt):
            return me_values(p, [pt[s] for s in STATES], {k: pt[k] for k in INPUTS}, unknowns)

        fd = central_differences(values_at, point, knowns)
        values = values_at(point)  # back to the point itself
        jac = [[0.0] * len(knowns) for _ in unknowns]
        for j in range(len(knowns)):
            seed = [1.0 if k == j else 0.0 for k in range(len(knowns))]
            status, column = p.directional(unknowns, knowns, seed)
            assert status == OK, p.f.messages()[-1:]
            for i, v in enumerate(column):
                jac[i][j] = v
        compare(jac, fd, unknowns, knowns, values, f"fmi{version} ME trial {trial} at {point}")
        # a mixed seed is the same linear combination of the columns
        seed = [rng.uniform(-1, 1) for _ in knowns]
        status, mixed = p.directional(unknowns, knowns, seed)
        assert status == OK
        for i in range(len(unknowns)):
            expected = sum(jac[i][j] * seed[j] for j in range(len(knowns)))
            assert abs(mixed[i] - expected) <= 1e-10 * (sum(abs(jac[i][j] * seed[j]) for j in range(len(knowns))) + 1e-300)
        if version == 3:
            assert_adjoint_is_the_transpose(p, unknowns, knowns, jac, rng)
    p.free()


def assert_adjoint_is_the_transpose(p: Plant, unknowns, knowns, jac, rng):
    """fmi3GetAdjointDerivative of a random seed w is w^T J, to 1e-10 of the sum of its terms' sizes."""
    wseed = [rng.uniform(-1, 1) for _ in unknowns]
    status, adj = p.adjoint(unknowns, knowns, wseed)
    assert status == OK
    for j in range(len(knowns)):
        expected = sum(wseed[i] * jac[i][j] for i in range(len(unknowns)))
        assert abs(adj[j] - expected) <= 1e-10 * (sum(abs(wseed[i] * jac[i][j]) for i in range(len(unknowns))) + 1e-300)


def test_declared_dependencies_hold_every_known_that_moves_an_unknown(fmu_dir, version):
    """<ModelStructure>'s dependencies of each output and state derivative name every known (input
    or continuous state) whose central difference moves it, at random states, end stops included:
    a host may take the Jacobian's sparsity from them."""
    from fmpy import read_model_description
    md = read_model_description(str(plant_path(fmu_dir, version)))
    declared = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs + md.derivatives}
    assert set(declared) == set(OUTPUTS + DERIVATIVES)
    p = Plant(fmu_dir, version, me=True, **FRICTION)
    rng = random.Random(23 + version)
    unknowns, knowns = OUTPUTS + DERIVATIVES, STATES + INPUTS
    moving = {u: set() for u in unknowns}
    # FMI 3.0's knowns include the tunable parameters (set in Event Mode); FMI 2.0's do not
    tunable = [v.name for v in md.modelVariables if v.causality == "parameter" and v.variability == "tunable"]
    for _ in range(20):
        x, inputs = random_point(rng)
        point = dict(zip(STATES, x), **inputs)
        assert p.set_states(x) == OK
        p.event()  # the end-stop relation of the point, frozen over the differences
        fd = central_differences(lambda pt: me_values(p, [pt[s] for s in STATES], {k: pt[k] for k in INPUTS},
                                                      unknowns), point, knowns)
        for i, u in enumerate(unknowns):
            moving[u] |= {k for j, k in enumerate(knowns) if fd[i][j] != 0.0}
        if version == 3:
            base = me_values(p, x, inputs, unknowns)
            for name in tunable:
                value = p.get(name)[0]
                for changed in (value * (1 + 1e-3) + 1e-6, value):
                    assert p.call("EnterEventMode") == OK and p.set(**{name: changed}) == OK
                    assert p.call("EnterContinuousTimeMode") == OK
                    if changed != value:
                        moved = me_values(p, x, inputs, unknowns)
                        moving.update({u: moving[u] | {name} for u, a, b in zip(unknowns, moved, base) if a != b})
    p.free()
    assert all(moving[u] <= declared[u] for u in unknowns), {u: sorted(moving[u] - declared[u]) for u in unknowns}
    assert moving["y"] == {"y_true"} and moving["v"] == {"v"} and "p_P_true" in moving["a"]  # the test can see
    assert version == 2 or {"M", "F_c", "k_stop"} <= moving["a"] and "C_max" in moving["der_p_P"]


#: the plant's tunable parameters (FMI 3.0's knowns) and their nominal sizes, for the differences' steps
TUNABLE = {"M": 17.0, "b_v": 150.0, "p_s": 7e5, "p_e": 1e5, "C_max": 1e-8, "C_leak": 1e-10, "u_max": 10.0,
           "k_stop": 1e6, "d_stop": 2e3, "F_c": 100.0, "F_s": 150.0, "v_s": 0.01, "v_t": 1e-3}


@pytest.mark.parametrize("friction", [False, True], ids=["viscous", "dry-friction"])
def test_fmi3_jacobian_with_respect_to_the_tunable_parameters(fmu_dir, friction, monkeypatch):
    """FMI 3.0's knowns are whatever <ModelStructure>'s dependencies may name, the tunable
    parameters included: their columns of the Jacobian against central differences (each parameter
    set in Event Mode; a forward difference at a parameter's lower bound, where the model is linear
    in it: F_c and F_s at 0), at random states, end stops and the valve's clamp included; a mixed
    seed over states, inputs and parameters; the adjoint is the transpose."""
    from fmpy import read_model_description
    md = read_model_description(str(plant_path(fmu_dir, 3)))
    assert sorted(v.name for v in md.modelVariables if v.causality == "parameter" and v.variability == "tunable") \
        == sorted(TUNABLE)
    for name, size in TUNABLE.items():
        monkeypatch.setitem(NOMINAL, name, size)
    p = Plant(fmu_dir, 3, me=True, **(FRICTION if friction else {}))
    rng = random.Random(41 + friction)
    unknowns = DERIVATIVES + OUTPUTS + LOCALS
    knowns = list(TUNABLE)
    start = dict(zip(knowns, p.get(*knowns)))
    moved = set()
    for trial in range(12):
        x, inputs = random_point(rng)
        assert p.set_states(x) == OK
        p.event()  # the end-stop relation of the point, frozen over the differences

        def values_at(pt):
            assert p.call("EnterEventMode") == OK and p.set(**{k: pt[k] for k in knowns}) == OK
            assert p.call("EnterContinuousTimeMode") == OK
            return me_values(p, x, inputs, unknowns)

        fd = central_differences(values_at, start, knowns, lower={k: 0.0 for k in knowns})  # every min is 0
        values = values_at(start)
        jac = [[0.0] * len(knowns) for _ in unknowns]
        for j in range(len(knowns)):
            status, column = p.directional(unknowns, knowns, [1.0 if k == j else 0.0 for k in range(len(knowns))])
            assert status == OK, p.f.messages()[-1:]
            for i, v in enumerate(column):
                jac[i][j] = v
        compare(jac, fd, unknowns, knowns, values, f"fmi3 ME trial {trial}, friction {friction}, at {x}, {inputs}")
        # a mixed seed over states, inputs and parameters is the sum of its columns
        mixed_knowns = STATES + INPUTS + knowns
        seed = [rng.uniform(-1, 1) for _ in mixed_knowns]
        status, mixed = p.directional(unknowns, mixed_knowns, seed)
        assert status == OK
        status, on_states = p.directional(unknowns, STATES + INPUTS, seed[:6])
        assert status == OK
        for i in range(len(unknowns)):
            terms = [on_states[i]] + [jac[i][j] * seed[6 + j] for j in range(len(knowns))]
            assert abs(mixed[i] - sum(terms)) <= 1e-10 * (sum(abs(x) for x in terms) + 1e-300)
        assert_adjoint_is_the_transpose(p, unknowns, knowns, jac, rng)
        moved |= {k for j, k in enumerate(knowns) if any(row[j] != 0.0 for row in jac)}
    p.free()
    # every column is nonzero somewhere (the test can see it), but v_s and v_t without friction
    assert moved == set(knowns) - (set() if friction else {"v_s", "v_t"})


def test_co_simulation_jacobian_with_respect_to_the_inputs(fmu_dir, version):
    """In co-simulation the knowns are the inputs, at a communication point of a running plant."""
    p = Plant(fmu_dir, version, me=False, **FRICTION)
    f, c = p.f, p.c
    rng = random.Random(5 + version)
    unknowns = OUTPUTS + LOCALS + DERIVATIVES
    t = 0.0
    for trial in range(10):
        for _ in range(20):  # move the plant somewhere
            assert p.set(u=rng.uniform(-4, 4), F_ext=rng.uniform(-100, 100)) == OK
            assert (f.fmi2DoStep(c, t, 1e-3, 1) if version == 2 else f.do_step(c, t, 1e-3)) == OK
            t += 1e-3
        point = {"u": rng.uniform(-12, 12), "F_ext": rng.uniform(-300, 300)}

        def values_at(pt):
            assert p.set(**pt) == OK
            return p.get(*unknowns)

        fd = central_differences(values_at, point, INPUTS)
        values = values_at(point)
        jac = [[0.0, 0.0] for _ in unknowns]
        for j in range(2):
            status, column = p.directional(unknowns, INPUTS, [1.0 if k == j else 0.0 for k in range(2)])
            assert status == OK
            for i, v in enumerate(column):
                jac[i][j] = v
        compare(jac, fd, unknowns, INPUTS, values, f"fmi{version} CS trial {trial}")
        assert jac[unknowns.index("a")][1] == pytest.approx(-1.0 / 17.0, rel=1e-15)  # da/dF_ext = -1/M
    # the states are internal in co-simulation: not knowns
    n_log = len(f.log)
    assert p.directional(["a"], ["p_P"], [1.0])[0] == ERROR and "known" in f.log[-1][4] and len(f.log) > n_log
    p.free()


def test_bad_derivative_requests_are_refused_with_a_message(fmu_dir, version):
    p = Plant(fmu_dir, version, me=True)
    f = p.f
    refused = [(["u"], ["F_ext"], "cannot be an unknown"), (["M"], ["u"], "cannot be an unknown"),
               (["a"], ["y"], "cannot be a known"), (["a"], ["noise_seed"], "cannot be a known"),
               (["a"], ["S"], "cannot be a known")]           # a fixed parameter: frozen after initialization
    if version == 2:                                          # FMI 2.0's knowns have no parameters
        refused.append((["a"], ["M"], "cannot be a known"))
    for unknowns, knowns, text in refused:
        status, _ = p.directional(unknowns, knowns, [1.0])
        assert status == ERROR and text in f.messages()[-1], (unknowns, knowns, f.messages()[-1:])
    status, _ = p.directional(["a"], ["u"], [math.nan])
    assert status == ERROR and "finite" in f.messages()[-1]
    bad = vr_array([10_000])
    out = (c_double * 1)()
    if version == 2:
        assert f.fmi2GetDirectionalDerivative(p.c, bad, 1, p.vrs(["u"]), 1, (c_double * 1)(1.0), out) == ERROR
    else:
        assert f.fmi3GetDirectionalDerivative(p.c, p.vrs(["a"]), 1, p.vrs(["u"]), 1, (c_double * 1)(1.0), 2, out,
                                              1) == ERROR
        assert "nSeed" in f.messages()[-1]
        time_vr = vr_array([f.vr["time"]])  # nothing depends on time: a zero column
        assert f.fmi3GetDirectionalDerivative(p.c, p.vrs(["der_v"]), 1, time_vr, 1, (c_double * 1)(1.0), 1, out,
                                              1) == OK and out[0] == 0.0
    p.free()


# --- the rules of Model Exchange -------------------------------------------------------------------

def test_noise_is_refused_in_model_exchange_only(fmu_dir, version):
    me = Plant(fmu_dir, version, me=True, noise_std=1e-4)
    assert me.status_init == ERROR
    assert "noise_std" in me.f.messages()[-1] and "Model Exchange" in me.f.messages()[-1]
    me.free()
    cs = Plant(fmu_dir, version, me=False, noise_std=1e-4)
    assert cs.status_init == OK
    cs.free()


def test_state_vector_calls(fmu_dir, version):
    p = Plant(fmu_dir, version, me=True, y_0=0.01, p_P0=3e5, p_N0=2e5)
    f = p.f
    assert p.states() == [0.01, 0.0, 3e5, 2e5]
    nominals = (c_double * 4)()
    assert p.call("GetNominalsOfContinuousStates", nominals, 4) == OK and list(nominals) == [0.25, 1.0, 7e5, 7e5]
    x = [0.02, 0.1, 4e5, 3.5e5]
    assert p.set_states(x) == OK and p.states() == x and p.get(*STATES) == x
    status, dx = p.derivatives()
    assert status == OK and dx[0] == 0.1 and dx[1] == p.get("a")[0]
    # refused, and nothing changed: a wrong size, a NaN, NULL
    n_log = len(f.log)
    assert p.call("SetContinuousStates", (c_double * 3)(1, 2, 3), 3) == ERROR and "nx = 3" in f.log[-1][4]
    assert p.set_states([0.0, math.nan, 4e5, 4e5]) == ERROR and "finite" in f.log[-1][4]
    assert p.call("SetContinuousStates", None, 4) == ERROR and "NULL" in f.log[-1][4]
    assert len(f.log) == n_log + 3 and p.states() == x
    # a state outside the physical range: the derivatives are discarded, with a message
    assert p.set_states([0.02, 0.1, -1e3, 3.5e5]) == OK
    status, _ = p.derivatives()
    assert status == DISCARD and "physical range" in f.messages(DISCARD)[-1]
    # a state set by value in Continuous-Time Mode is the state
    assert f.set(p.c, p_N_true=2.5e5) == OK and p.states()[3] == 2.5e5
    # the event indicators: the distances to the two end stops, negative on a stop
    z = (c_double * 2)()
    assert p.set_states([0.1, 0.0, 3.5e5, 3.5e5]) == OK and p.call("GetEventIndicators", z, 2) == OK
    y_stop = p.get("y_stop")[0]
    assert list(z) == [y_stop - 0.1, 0.1 + y_stop]
    assert p.set_states([y_stop + 1e-3, 0.0, 3.5e5, 3.5e5]) == OK and p.call("GetEventIndicators", z, 2) == OK
    assert z[0] < 0 < z[1]
    for n in (0, 1, 3):
        assert p.call("GetEventIndicators", (c_double * 3)(), n) == ERROR and "2 event indicators" in f.messages()[-1]
    assert p.call("GetEventIndicators", None, 2) == ERROR
    p.free()


def test_fmpy_stops_at_the_end_stop_where_the_indicator_says(fmu_dir, version):
    """fmpy's CVode, which finds the roots of the event indicators, records a state event
    exactly where the piston reaches the end stop, and only there."""
    result = simulate_fmu(str(plant_path(fmu_dir, version)), fmi_type="ModelExchange", solver="CVode",
                          stop_time=2.0, output_interval=0.01, record_events=True,
                          start_values={"u": 10.0, "noise_std": 0.0}, output=["y"])
    t = result["time"]
    events = sorted({float(a) for a, b in zip(t[:-1], t[1:]) if a == b})
    y_stop = 0.25
    assert len(events) == 1, events
    at = result["y"][np.flatnonzero(t == events[0])]
    assert 1.0 < events[0] < 1.3 and np.all(np.abs(at - y_stop) < 1e-8), (events, at)
    # the event switched the frozen relation: the piston rests on the stop as in co-simulation
    # (measured 2e-11 m apart), where without the switch it would run on through the stop
    cs = simulate_fmu(str(plant_path(fmu_dir, version)), fmi_type="CoSimulation", stop_time=2.0, output_interval=0.01,
                      start_values={"u": 10.0, "noise_std": 0.0, "y_resolution": 0.0}, output=["y", "F_stop"])
    assert cs["F_stop"][-1] < -1e3 and abs(result["y"][-1] - cs["y"][-1]) < 1e-8


def test_end_stop_relation_is_frozen_between_events(fmu_dir, version):
    """FMI: relations change only at events. In Continuous-Time Mode the end-stop force stays what
    it was when the mode was entered, whichever side of the stop the state is set to; in Event
    Mode it follows the state at once (the getters of the event iteration see it); the relation
    is the indicator's sign (exactly on a stop, z = 0: contact); an FMU state carries it."""
    p = Plant(fmu_dir, version, me=True)
    y_stop, k_stop, d_stop, M = p.get("y_stop", "k_stop", "d_stop", "M")

    def at(y, v):
        assert p.set_states([y, v, 4e5, 3e5]) == OK
        status, dx = p.derivatives()
        assert status == OK
        return p.get("F_stop")[0], dx[1]

    free_force, free_accel = at(0.0, 0.0)
    assert free_force == 0.0
    _, no_stop = at(y_stop + 1e-3, 0.1)          # past the stop, the relation still the free one
    assert p.get("F_stop")[0] == 0.0
    assert p.call("EnterEventMode") == OK        # Event Mode: the relation of the state, before any update
    assert p.get("F_stop")[0] == pytest.approx(-k_stop * 1e-3 - d_stop * 0.1, rel=1e-12)
    assert p.call("EnterContinuousTimeMode") == OK
    force, accel = at(y_stop + 1e-3, 0.1)
    assert force == pytest.approx(-k_stop * 1e-3 - d_stop * 0.1, rel=1e-12)
    assert accel - no_stop == pytest.approx(force / M, rel=1e-9)
    status, state = p.f.get_state(p.c)
    assert status == OK
    _, blob = p.f.serialize(p.c, state)
    # back inside, still in contact until the next event: the contact law pulls
    force, _ = at(y_stop - 1e-3, -0.1)
    assert force == pytest.approx(k_stop * 1e-3 + d_stop * 0.1, rel=1e-12)
    p.event()
    assert at(y_stop - 1e-3, -0.1)[0] == 0.0
    # exactly on a stop (indicator 0) the side the motion enters: contact moving into the stop or
    # at rest pushed into it (p_P > p_N pushes up), free leaving it
    for y, v, p_P, p_N, contact in [(y_stop, 0.1, 4e5, 3e5, True), (y_stop, -0.1, 4e5, 3e5, False),
                                    (-y_stop, -0.1, 4e5, 3e5, True), (-y_stop, 0.1, 4e5, 3e5, False),
                                    (y_stop, 0.0, 4e5, 3e5, True), (y_stop, 0.0, 3e5, 4e5, False),
                                    (-y_stop, 0.0, 3e5, 4e5, True), (-y_stop, 0.0, 4e5, 3e5, False)]:
        assert p.set_states([y, v, p_P, p_N]) == OK
        p.event()
        assert p.set_states([0.0, 0.0, p_P, p_N]) == OK   # frozen: the contact law also away from the stop
        assert (p.get("F_stop")[0] != 0.0) == contact, (y, v, p_P, p_N)
    # the relation is part of the FMU state: restored, and deserialized in a fresh instance
    assert p.call("SetFMUstate" if version == 2 else "SetFMUState", state) == OK
    assert p.get("F_stop")[0] == pytest.approx(-k_stop * 1e-3 - d_stop * 0.1, rel=1e-12)
    q = Plant(fmu_dir, version, me=True)
    status, restored = q.f.deserialize(q.c, blob)
    assert status == OK
    assert q.call("SetFMUstate" if version == 2 else "SetFMUState", restored) == OK
    assert q.get("F_stop")[0] == p.get("F_stop")[0]
    for x in (p, q):
        x.free()


def test_event_mode_and_time(fmu_dir, version):
    p = Plant(fmu_dir, version, me=True)
    f = p.f
    assert p.call("SetTime", 0.5) == OK and p.call("EnterEventMode") == OK
    if version == 2:
        info = fmi2EventInfo(1, 1, 1, 1, 1, -1.0)
        assert f.fmi2NewDiscreteStates(p.c, byref(info)) == OK
        assert (info.newDiscreteStatesNeeded, info.terminateSimulation, info.nominalsOfContinuousStatesChanged,
                info.valuesOfContinuousStatesChanged, info.nextEventTimeDefined) == (0, 0, 0, 0, 0)
        assert f.fmi2NewDiscreteStates(p.c, None) == ERROR and "NULL" in f.messages()[-1]
        enter, term = c_int(), c_int()
    else:
        flags = [c_bool(True) for _ in range(5)] + [c_double(-1.0)]
        assert f.fmi3UpdateDiscreteStates(p.c, *map(byref, flags)) == OK
        assert [b.value for b in flags[:5]] == [False] * 5
        enter, term = c_bool(True), c_bool(True)
    assert p.call("SetContinuousStates", (c_double * 4)(*p.states()), 4) == ERROR  # only in Continuous-Time Mode
    assert p.call("EnterContinuousTimeMode") == OK
    assert p.call("CompletedIntegratorStep", 1, byref(enter), byref(term)) == OK and not enter.value and not term.value
    assert p.call("SetTime", math.inf) == ERROR
    # a co-simulation function on a Model Exchange instance, and the other way round
    if version == 2:
        assert f.fmi2DoStep(p.c, 0.5, 1e-3, 1) == ERROR and "not a co-simulation instance" in f.messages()[-1]
    else:
        assert f.do_step(p.c, 0.5, 1e-3) == ERROR and "not a co-simulation instance" in f.messages()[-1]
    assert p.call("Terminate") == OK
    cs = Plant(fmu_dir, version, me=False)
    assert cs.call("SetTime", 0.0) == ERROR and "not a Model Exchange instance" in cs.f.messages()[-1]
    # an FMU state of a Model Exchange instance in Continuous-Time Mode cannot be set in a co-simulation one
    q = Plant(fmu_dir, version, me=True)
    status, state = q.f.get_state(q.c)
    assert status == OK
    _, blob = q.f.serialize(q.c, state)
    assert cs.f.deserialize(cs.c, blob)[0] == ERROR and "Model Exchange" in cs.f.messages()[-1]
    for x in (p, q, cs):
        x.free()


# --- the interface table: states, derivatives, nominal values ----------------------------------

def _copy_with(tmp_path, old, new):
    import shutil
    from l1_pneumatic_cosim.fmu import build
    dst = tmp_path / "fmu_src"
    shutil.copytree(build.FMU_SRC, dst)
    toml = dst / "PneumaticActuator" / "model.toml"
    text = toml.read_text()
    assert old in text
    toml.write_text(text.replace(old, new, 1))
    return dst / "PneumaticActuator"


def test_the_state_tables_come_from_model_toml():
    from l1_pneumatic_cosim.fmu import build
    from l1_pneumatic_cosim.fmu.c_tables import render_header, render_table
    from l1_pneumatic_cosim.fmu.interface import load_interface
    iface = load_interface(build.FMU_SRC / "PneumaticActuator")
    assert iface.states == STATES and iface.derivatives == DERIVATIVES and iface.directional_derivatives
    header, table = render_header(iface, "{x}", 2), render_table(iface)
    assert "#define N_CONTINUOUS_STATES 4" in header and "#define MODEL_PROVIDES_DIRECTIONAL_DERIVATIVES 1" in header
    assert "FMU_INDEPENDENT_VR" not in header and "#define FMU_INDEPENDENT_VR N_VARIABLES" in render_header(iface, "{x}", 3)
    assert "FMU_STATE_VRS[N_CONTINUOUS_STATES] = {VR_y_true, VR_v, VR_p_P_true, VR_p_N_true}" in table
    assert "FMU_DERIVATIVE_VRS[N_CONTINUOUS_STATES] = {VR_der_y_true, VR_der_v, VR_der_p_P, VR_der_p_N}" in table
    assert "FMU_STATE_NOMINALS[N_CONTINUOUS_STATES] = {0.25, 1.0, 700000.0, 700000.0}" in table
    for model in ("PIDController", "L1FuzzyController"):
        other = load_interface(build.FMU_SRC / model)
        assert not other.model_exchange and "#define N_CONTINUOUS_STATES 0" in render_header(other, "{x}")
        assert "FMU_STATE_VRS" not in render_table(other)


@pytest.mark.parametrize("old, new, message", [
    ('derivative = "p_N_true",', 'derivative = "p_X",', "not a variable"),
    ('derivative = "p_N_true",', 'derivative = "p_P_true",', "two derivatives"),
    ('derivative = "p_N_true",', 'derivative = "u",', "continuous Real outputs or locals"),
    ('nominal = 7e5, description = "pressure in chamber N', 'description = "pressure in chamber N',
     "nominal is given for the continuous states"),
    ('nominal = 1.0,', 'nominal = -1.0,', "must be positive"),
    ('depends_on_states = ["y_true"]', 'depends_on_states = ["a"]', "not a continuous state"),
    ('depends = ["u"],   depends_on_states = ["y_true", "v", "p_P_true"]',
     'depends = ["p_P"],   depends_on_states = ["y_true", "v", "p_P_true"]', "not an input"),
    ("directional_derivatives = true", 'directional_derivatives = "yes"', "must be true or false"),
    ('name = "z_stop_up",   causality = "local"', 'name = "z_stop_up",   causality = "output"',
     "marks a continuous Real local"),
    ('type = "Position", event_indicator = true, depends = [], depends_on_states = ["y_true"], description = "event indicator y_stop',
     'type = "Position", event_indicator = 1, depends = [], depends_on_states = ["y_true"], description = "event indicator y_stop',
     "marks a continuous Real local"),
])
def test_an_illegal_state_declaration_is_refused(tmp_path, old, new, message):
    from l1_pneumatic_cosim.fmu.interface import InterfaceError, load_interface
    with pytest.raises(InterfaceError, match=message):
        load_interface(_copy_with(tmp_path, old, new))


# --- the master's integration of the Model Exchange plant ------------------------------------------

def _me_loop(fmu_dir, version, stop, derivatives=True, integrator="auto", rel_tol=1e-10, max_steps=100_000,
             key="l1-v5"):
    from l1_pneumatic_cosim.loop import CONTROLLERS, PLANT, Scenario, closed_loop
    from l1_pneumatic_cosim.master import ModelExchange
    folder = fmu_dir if version == 2 else fmu_dir / "fmi3"
    spec = CONTROLLERS[key]
    sim = closed_loop(spec, Scenario(stop=stop, input_derivatives=derivatives, sensing="exact"),
                      folder / "PneumaticActuator.fmu", folder / f"{spec.model}.fmu", plant_me_tolerance=rel_tol)
    sim.model_exchange[PLANT] = ModelExchange(rel_tol, integrator, max_steps)
    return sim


def _cs_loop(fmu_dir, version, stop, derivatives=True, key="l1-v5"):
    from l1_pneumatic_cosim.loop import CONTROLLERS, Scenario, closed_loop
    folder = fmu_dir if version == 2 else fmu_dir / "fmi3"
    spec = CONTROLLERS[key]
    # the FMI 2.0 co-simulation plant: the one that takes input derivatives
    return closed_loop(spec, Scenario(stop=stop, input_derivatives=derivatives, sensing="exact"),
                       fmu_dir / "PneumaticActuator.fmu", folder / f"{spec.model}.fmu")


@pytest.mark.parametrize("derivatives", [False, True], ids=["held", "dF_ext"])
def test_master_model_exchange_follows_the_co_simulation_plant_over_15_s(fmu_dir, version, derivatives):
    me_sim = _me_loop(fmu_dir, version, 15.0, derivatives)
    me = me_sim.run()
    cs = _cs_loop(fmu_dir, version, 15.0, derivatives).run()
    assert me_sim.info.steps == 15000
    assert np.max(np.abs(me["plant.y"] - cs["plant.y"])) < 1e-7
    assert np.max(np.abs(me["controller.u"] - cs["controller.u"])) < 1e-4


@pytest.mark.slow
@pytest.mark.parametrize("stop", [3.0, 15.0])
def test_master_dopri5_agrees_with_cvode(fmu_dir, stop):
    """Two integrators that share nothing (an embedded Runge-Kutta in C, fmpy's BDF with
    restarts): measured 3e-8 m (F_ext with its derivative) and 5e-8 m (held) over 15 s."""
    for derivatives in (True, False):
        dopri = _me_loop(fmu_dir, 2, stop, derivatives, integrator="dopri5").run()
        cvode = _me_loop(fmu_dir, 2, stop, derivatives, integrator="cvode").run()
        assert np.max(np.abs(dopri["plant.y"] - cvode["plant.y"])) < 1e-7, derivatives


@pytest.mark.parametrize("integrator", ["dopri5", "cvode"])
def test_master_model_exchange_locates_the_end_stop_events(fmu_dir, version, integrator):
    """With y_stop 40 mm the 50 mm reference drives the piston onto the stop (at 1.56 s). The
    master locates the indicator's crossings and takes the FMU through Event Mode there, so the
    Model Exchange plant, whose relation is frozen between events, follows the co-simulation
    plant, whose integrator takes the relation at every trial point (measured: at most 4.4e-8 m;
    with the events left unhandled the piston passes through the stop, 1.2e-2 m)."""
    from l1_pneumatic_cosim.loop import CONTROLLERS, PLANT, Scenario, closed_loop
    from l1_pneumatic_cosim.master import ModelExchange
    folder = fmu_dir if version == 2 else fmu_dir / "fmi3"
    spec = CONTROLLERS["l1-v5"]
    runs = {}
    for me in (False, True):
        sim = closed_loop(spec, Scenario(stop=2.0, input_derivatives=False, sensing="exact"),
                          (folder if me else fmu_dir) / "PneumaticActuator.fmu", folder / f"{spec.model}.fmu",
                          overrides={"plant.y_stop": 0.04}, record=("plant.F_stop",),
                          plant_me_tolerance=1e-10 if me else None)
        if me:
            sim.model_exchange[PLANT] = ModelExchange(1e-10, integrator)
        with sim:
            runs[me] = sim.run()
            if me:
                events = sim._inst[PLANT].statistics["events"]
    cs, me = runs[False], runs[True]
    assert cs["plant.F_stop"].min() < -10.0 and cs["plant.y"].max() > 0.04   # the stop is hit
    assert events >= 2, events                                             # onto the stop and off it
    assert np.max(np.abs(me["plant.y"] - cs["plant.y"])) < 1e-7
    assert np.array_equal(me["plant.F_stop"] != 0.0, cs["plant.F_stop"] != 0.0)    # on the stop at the same samples
    assert np.max(np.abs(me["plant.F_stop"] - cs["plant.F_stop"])) < 0.1          # k_stop times 1e-7 m


def _open_loop(fmu_dir, parameters, u_of_t, h, stop, integrator=None):
    """y_true at the communication points of the FMI 2.0 plant driven by u(t_k) held over each
    step h: the co-simulation FMU (integrator None) or the Model Exchange one stepped by the
    master (its raw doStep, as the master's call plan makes it); and the ME statistics."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from l1_pneumatic_cosim.master import ModelExchange
    from l1_pneumatic_cosim.master.model_exchange import MEInstance
    path = str(plant_path(fmu_dir, 2))
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    n = int(round(stop / h))
    if integrator is None:
        plant = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                          instanceName="cs")
        plant.instantiate()
        plant.setupExperiment(startTime=0.0)
        plant.setReal([vr[k] for k in parameters], list(parameters.values()))
        plant.enterInitializationMode()
        plant.exitInitializationMode()
        y = []
        for k in range(n):
            plant.setReal([vr["u"]], [u_of_t(k * h)])
            plant.doStep(k * h, h)                     # raises on an error status
            y.append(plant.getReal([vr["y_true"]])[0])
        plant.terminate()
        plant.freeInstance()
        return np.array(y), {}
    me = MEInstance("plant", path, ModelExchange(1e-10, integrator))
    me.setup(0.0, None, parameters)
    step, y = me.raw["step"], []
    for k in range(n):
        me.slave.setReal([vr["u"]], [u_of_t(k * h)])
        assert step.function(step.component, c_double(k * h), c_double(h), c_int(1)) == OK, me.last_error()
        y.append(me.slave.getReal([vr["y_true"]])[0])
    stats = me.statistics
    me.close()
    return np.array(y), stats


@pytest.mark.parametrize("integrator", ["dopri5", "cvode"])
def test_master_sees_a_bounce_inside_one_communication_step(fmu_dir, integrator):
    """A stiff stop (k_stop 1e8 N/m) hit at full valve with 20 ms communication steps: the piston
    bounces on and off the stop several times within one step. The master watches the indicators
    after every internal step of its integrator, so each bounce is an event and the Model
    Exchange plant follows the co-simulation one (measured: 141 events, 1.5e-7 m with either
    integrator; 1e-3 m off when Dormand-Prince compared the signs only at the communication
    points)."""
    parameters = {"y_stop": 0.04, "k_stop": 1e8, "d_stop": 200.0}
    cs, _ = _open_loop(fmu_dir, parameters, lambda t: 10.0, 0.02, 1.0)
    me, stats = _open_loop(fmu_dir, parameters, lambda t: 10.0, 0.02, 1.0, integrator)
    assert cs.max() > 0.04                                   # on the stop
    assert stats["events"] > 2 * int(np.count_nonzero(np.diff(cs > 0.04)))   # more than the points show
    assert np.max(np.abs(me - cs)) < 1e-6


def test_a_piston_starting_on_a_stop_pushed_into_it_stays_there(fmu_dir, version):
    """Exactly on the stop at rest (indicator 0), pushed into it at full valve: the relation is
    contact from the start (the side the motion enters), so fmpy's CVode, which sees no sign
    change there, keeps the piston on the stop as the co-simulation plant does (without it the
    piston ran through the stop and out of the cylinder within 0.08 s)."""
    for y_0, u in [(0.25, 10.0), (-0.25, -10.0)]:
        start = {"y_0": y_0, "u": u, "noise_std": 0.0}
        me = simulate_fmu(str(plant_path(fmu_dir, version)), fmi_type="ModelExchange", solver="CVode", stop_time=0.5,
                          output_interval=0.01, start_values=start, output=["y"])
        cs = simulate_fmu(str(plant_path(fmu_dir, version)), fmi_type="CoSimulation", stop_time=0.5,
                          output_interval=0.01, start_values={**start, "y_resolution": 0.0}, output=["y"])
        assert abs(cs["y"][-1]) > 0.25 and np.max(np.abs(me["y"] - cs["y"])) < 1e-8, y_0


def test_master_model_exchange_reruns_and_kernels_give_the_same_bits(fmu_dir):
    sim = _me_loop(fmu_dir, 2, 1.0)
    fresh = sim.run()
    with sim:
        a, b = sim.run(), sim.run()          # the second after fmi2Reset: no step proposal left over
        stats = sim._inst["plant"].statistics
    sim.kernel = "python"
    py = sim.run()
    assert fresh.tobytes() == a.tobytes() == b.tobytes() == py.tobytes()
    assert stats["accepted"] >= 1000 and stats["evaluations"] >= 6 * stats["accepted"]


def test_master_model_exchange_refuses_bad_input_derivatives(fmu_dir, version):
    from ctypes import c_uint
    sim = _me_loop(fmu_dir, version, 0.01)
    with sim:
        sim.run()
        plant = sim._inst["plant"]
        der = plant.raw["der"]
        u_vr, y_vr = plant.variables["u"].vr, plant.variables["y"].vr
        for vr, order, value in [(y_vr, 1, 1.0), (u_vr, 2, 1.0), (u_vr, 1, math.nan)]:
            status = der.function(der.component, (c_uint * 1)(vr), c_size_t(1), (c_int * 1)(order),
                                  (c_double * 1)(value))
            assert status == ERROR and "input derivative refused" in plant.last_error(), (vr, order, value)
        ok = der.function(der.component, (c_uint * 1)(u_vr), c_size_t(1), (c_int * 1)(1), (c_double * 1)(2.0))
        assert ok == OK


@pytest.mark.parametrize("kernel", ["c", "python"])
def test_master_model_exchange_tolerance_it_cannot_meet_is_one_line(fmu_dir, kernel):
    from l1_pneumatic_cosim.master import CosimError
    sim = _me_loop(fmu_dir, 2, 0.01, rel_tol=1e-17, max_steps=3)
    sim.kernel = kernel
    with pytest.raises(CosimError) as e:
        sim.run()
    text = str(e.value)
    assert "\n" not in text and "plant" in text and "at t = 0 s" in text
    assert "cannot meet rel_tol = 1e-17" in text and "too many steps" in text


def test_master_model_exchange_without_a_compiler_falls_back_to_cvode(fmu_dir, monkeypatch, tmp_path):
    import warnings
    from l1_pneumatic_cosim.master import CosimError, KernelWarning
    from l1_pneumatic_cosim.master import kernel as ckernel
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setenv(ckernel.ENV_VAR, str(tmp_path / "kernel"))
    monkeypatch.setattr(ckernel, "_library", None)
    monkeypatch.setattr(ckernel, "_error", None)
    monkeypatch.setattr(ckernel, "_announced", set())
    sim = _me_loop(fmu_dir, 2, 0.05)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with sim:
            got = sim.run()
            assert sim._inst["plant"].integrator == "cvode"
    # one warning for the run, naming both stand-ins (the loop and the ME plant's integrator)
    said = [str(w.message) for w in caught if issubclass(w.category, KernelWarning)]
    assert len(said) == 1 and "no C compiler" in said[0], said
    assert said[0].endswith("using the Python loop and fmpy's CVode for Model Exchange"), said
    with warnings.catch_warnings(record=True) as caught:        # said once per reason
        warnings.simplefilter("always")
        _me_loop(fmu_dir, 2, 0.05).run()
    assert not [w for w in caught if issubclass(w.category, KernelWarning)]
    expected = _me_loop(fmu_dir, 2, 0.05, integrator="cvode")
    expected.kernel = "python"
    assert got.tobytes() == expected.run().tobytes()
    with pytest.raises(CosimError, match="Dormand-Prince stepper is not available: no C compiler"):
        _me_loop(fmu_dir, 2, 0.05, integrator="dopri5").run()
