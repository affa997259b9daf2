"""Input derivatives for every continuous input (FMI 2.0 section 4.2.1, canInterpolateInputs): a
plain ctypes master that, like OMSimulator or fmpy's simulate_fmu(set_input_derivatives=True),
gives fmi2SetRealInputDerivatives to every continuous Real input the plant declares, checked
against an independent computation: scipy integrating the Python reference's right-hand side
(l1_pneumatic_cosim.plant.model.rhs) over the whole run with the inputs as functions of continuous time.

The inputs are polynomials of the degree of the derivative order given, so the FMU's Taylor
polynomial over each step is the input itself and the only differences left are the two
integrators' errors; u crosses u_max, so the valve's clamp acts inside the steps.

And OMSimulator with --inputExtrapolation on, behind a test FMU with output derivatives
(tests/ramp_fmu: a ramp r(t) = 1 + 15 t, maxOutputDerivativeOrder = 1) connected to plant.u."""
from __future__ import annotations

import ctypes
import zipfile
from ctypes import c_double, c_int
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from l1_pneumatic_cosim import compiler
from l1_pneumatic_cosim.fmu import build
from l1_pneumatic_cosim.tools import omsimulator
from fmu_util import RawFMU, vr_array
from l1_pneumatic_cosim.plant import PlantParams, initial_state, rhs

H = 1e-3
T_END = 0.8


def polynomial(coefficients):
    """(p, [p', p'']) of sum c_n t^n: the input and its first two time derivatives."""
    p = np.polynomial.Polynomial(coefficients)
    return p, [p.deriv(1), p.deriv(2)]


# order -> input -> its polynomial in t: linear for order 1, quadratic for order 2; u rises through
# u_max = 10 V (clamped from t = 0.6 s on, resp. over about [0.35, 0.65] s)
INPUTS = {
    1: {"u": polynomial([1.0, 15.0]), "F_ext": polynomial([100.0, 400.0])},
    2: {"u": polynomial([2.0, 40.0, -40.0]), "F_ext": polynomial([100.0, 500.0, -300.0])},
}


def continuous_inputs(f: RawFMU) -> list[str]:
    return [v.name for v in f.md.modelVariables
            if v.causality == "input" and v.type == "Real" and v.variability == "continuous"]


def ctypes_run(f: RawFMU, inputs: dict, order: int) -> np.ndarray:
    """y_true at t_k = k h: every input set to its value at t_k, then its derivatives of order
    1 .. order in one call per order (order 0: held), then fmi2DoStep."""
    c = f.instantiate("derivatives")
    assert c and f.initialize(c) == 0
    names = continuous_inputs(f)
    refs = vr_array([f.vr[n] for n in names])
    ys = []
    n = round(T_END / H)
    for k in range(n + 1):
        t = k * H
        values = (c_double * len(names))(*[inputs[name][0](t) for name in names])
        assert f.fmi2SetReal(c, refs, len(names), values) == 0
        for m in range(1, order + 1):
            derivatives = (c_double * len(names))(*[inputs[name][1][m - 1](t) for name in names])
            status = f.fmi2SetRealInputDerivatives(c, refs, len(names), (c_int * len(names))(*[m] * len(names)),
                                                   derivatives)
            assert status == 0, f.messages()
        status, (y,) = f.get(c, "y_true")
        assert status == 0
        ys.append(y)
        if k < n:
            assert f.fmi2DoStep(c, t, H, 1) == 0, f.messages()
    f.free_instance(c)
    return np.array(ys)


def scipy_run(inputs: dict) -> np.ndarray:
    """The same plant with the inputs as functions of continuous time, one solve_ivp over the run."""
    par = PlantParams()
    u, F = inputs["u"][0], inputs["F_ext"][0]
    t_grid = np.arange(round(T_END / H) + 1) * H
    sol = solve_ivp(lambda t, x: rhs(t, x, u(t), F(t), par), (0.0, T_END), initial_state(par), method="DOP853",
                    t_eval=t_grid, rtol=1e-11, atol=[1e-12, 1e-10, 1e-4, 1e-4], max_step=H)
    assert sol.success
    return sol.y[0]


@pytest.fixture(scope="module")
def raw_plant(plant_fmu):
    return RawFMU(plant_fmu)


def test_every_continuous_input_takes_derivatives(raw_plant):
    """canInterpolateInputs is one flag for the FMU: each continuous Real input accepts orders 1, 2."""
    assert raw_plant.md.coSimulation.canInterpolateInputs
    assert set(continuous_inputs(raw_plant)) == {"u", "F_ext"}


@pytest.mark.parametrize("order", [1, 2])
def test_derivatives_of_every_input_follow_the_continuous_inputs(raw_plant, order):
    inputs = INPUTS[order]
    fmu = ctypes_run(raw_plant, inputs, order)
    exact = scipy_run(inputs)
    held = ctypes_run(raw_plant, inputs, 0)
    assert np.ptp(exact) > 0.05                         # the piston moves a good part of its stroke
    err, held_err = np.max(np.abs(fmu - exact)), np.max(np.abs(held - exact))
    assert err <= 2e-8, err                             # the integrators' tolerances, not the hold
    assert held_err > 1e3 * err, (held_err, err)        # holding u and F_ext is off by far more


def test_zero_derivatives_of_u_are_the_held_input_bit_for_bit(raw_plant):
    """Derivatives of 0 for every input give exactly the run without any derivative call."""
    inputs = {name: (p, [p.deriv(1) * 0, p.deriv(2) * 0]) for name, (p, _) in INPUTS[2].items()}
    assert np.array_equal(ctypes_run(raw_plant, inputs, 2), ctypes_run(raw_plant, INPUTS[2], 0))


def test_derivatives_apply_to_their_step_only(raw_plant):
    """Derivatives set before one step are gone after it (FMI 2.0 section 4.2.1: they are for the
    step from the current communication point): a second step without a derivative call equals,
    bit for bit, one after the derivatives were set to 0 by hand, and differs from one after they
    were set again."""
    names = continuous_inputs(raw_plant)
    refs = vr_array([raw_plant.vr[n] for n in names])
    orders = (c_int * len(names))(*[1] * len(names))

    def second_step_y(again):
        c = raw_plant.instantiate("expiry")
        assert c and raw_plant.initialize(c) == 0
        values = {"u": 5.0, "F_ext": 100.0}
        assert raw_plant.fmi2SetReal(c, refs, len(names), (c_double * len(names))(*[values[n] for n in names])) == 0
        rates = (c_double * len(names))(*[{"u": 400.0, "F_ext": 5e4}[n] for n in names])
        assert raw_plant.fmi2SetRealInputDerivatives(c, refs, len(names), orders, rates) == 0
        assert raw_plant.fmi2DoStep(c, 0.0, H, 1) == 0
        if again is not None:
            again_rates = (c_double * len(names))(*[again] * len(names))
            assert raw_plant.fmi2SetRealInputDerivatives(c, refs, len(names), orders, again_rates) == 0
        assert raw_plant.fmi2DoStep(c, H, H, 1) == 0, raw_plant.messages()
        status, (y,) = raw_plant.get(c, "y_true")
        assert status == 0
        raw_plant.free_instance(c)
        return y

    assert second_step_y(None) == second_step_y(0.0)
    assert second_step_y(None) != second_step_y(400.0)


# --- OMSimulator with its input extrapolation, behind a controller with output derivatives ------

RAMP_SOURCES = Path(__file__).resolve().parent / "ramp_fmu"
RAMP = {"u": polynomial([1.0, 15.0]), "F_ext": polynomial([0.0])}  # what the ramp FMU gives (ramp.c)
OMS_WC = 1  # oms_system_wc (include/OMSimulator/Types.h)


@pytest.fixture(scope="module")
def ramp_fmu(tmp_path_factory) -> Path:
    """tests/ramp_fmu as an FMU: r(t) = 1 + 15 t, maxOutputDerivativeOrder = 1."""
    folder = tmp_path_factory.mktemp("ramp")
    library = folder / "ramp.so"
    assert compiler.compile_c([RAMP_SOURCES / "ramp.c"], library, shared=True,
                              extra=[f"-I{build.FMI_HEADERS_DIR}", "-Werror"]) == ""
    fmu = folder / "Ramp.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.write(RAMP_SOURCES / "modelDescription.xml", "modelDescription.xml")
        z.write(library, "binaries/linux64/ramp.so")
    return fmu


def omsimulator_ramp_run(ramp: Path, plant_path: Path, extrapolate: bool, folder: Path) -> np.ndarray:
    """plant.y_true at t_k with the ramp FMU's r connected to plant.u, OMSimulator's fixed-step
    master at H, --inputExtrapolation on or off."""
    capi = omsimulator.load_capi()
    n = round(T_END / H)
    ys = np.empty(n + 1)
    value = ctypes.c_double()
    with omsimulator._Session(capi, folder) as session:
        check = session.check
        check(capi.setCommandLineOption(f"--inputExtrapolation={'true' if extrapolate else 'false'}"),
              "oms_setCommandLineOption")
        try:
            check(capi.newModel("ex"), "oms_newModel")
            session.model = "ex"
            check(capi.addSystem("ex.root", OMS_WC), "oms_addSystem(wc)")
            check(capi.addSubModel("ex.root.ramp", str(ramp)), "oms_addSubModel(ramp)")
            check(capi.addSubModel("ex.root.plant", str(plant_path)), "oms_addSubModel(plant)")
            check(capi.addConnection("ex.root.ramp.r", "ex.root.plant.u"), "oms_addConnection")
            check(capi.obj.oms_setSolver(b"ex.root", omsimulator.oms_solver_wc_ma), "oms_setSolver(oms-ma)")
            check(capi.setFixedStepSize("ex.root", H), "oms_setFixedStepSize")
            check(capi.setStartTime("ex", 0.0), "oms_setStartTime")
            check(capi.setStopTime("ex", T_END + 0.5 * H), "oms_setStopTime")
            check(capi.setResultFile("ex", ""), "oms_setResultFile")
            check(capi.instantiate("ex"), "oms_instantiate")
            check(capi.initialize("ex"), "oms_initialize")
            for k in range(n + 1):
                check(capi.obj.oms_getReal(b"ex.root.plant.y_true", ctypes.byref(value)), "oms_getReal(y_true)")
                ys[k] = value.value
                if k < n:
                    check(capi.obj.oms_stepUntil(b"ex", ctypes.c_double((k + 0.5) * H)), f"oms_stepUntil (k = {k})")
            check(capi.terminate("ex"), "oms_terminate")
        finally:
            capi.setCommandLineOption("--inputExtrapolation=false")
    return ys


@pytest.mark.slow
@pytest.mark.skipif(omsimulator.find_installation() is None,
                    reason=f"OMSimulator is not built in {omsimulator.cache_dir()} (`python -m l1_pneumatic_cosim omsimulator-build`)")
def test_omsimulator_input_extrapolation_drives_u_through_its_derivative(ramp_fmu, plant_fmu, raw_plant, tmp_path):
    """OMSimulator passes the ramp's derivative to plant.u at every step (fmi2SetRealInputDerivatives
    after fmi2SetReal): the run goes on to the end and equals the ctypes master with du/dt; with the
    extrapolation off, u is held and the run equals the held one."""
    (tmp_path / "on").mkdir(), (tmp_path / "off").mkdir()
    on = omsimulator_ramp_run(ramp_fmu, plant_fmu, True, tmp_path / "on")
    off = omsimulator_ramp_run(ramp_fmu, plant_fmu, False, tmp_path / "off")
    with_derivative, held = ctypes_run(raw_plant, RAMP, 1), ctypes_run(raw_plant, RAMP, 0)
    exact = scipy_run(RAMP)
    assert np.max(np.abs(on - with_derivative)) <= 1e-12     # only OMSimulator's time sums differ
    assert np.max(np.abs(off - held)) <= 1e-12
    assert np.max(np.abs(on - exact)) <= 2e-8
    assert np.max(np.abs(off - exact)) > 1e3 * np.max(np.abs(on - exact))
