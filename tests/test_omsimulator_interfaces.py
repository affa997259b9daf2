"""OMSimulator (cosim/tools/omsimulator.py) with the new interfaces: the FMI 3.0 Co-Simulation
pair (plant + L1 controller) and the FMI 2.0 Model Exchange plant, each against fmpy-driven runs.

- FMI 3.0 co-simulation: the SSP of the loop with the FMI 3.0 FMUs as its resources (the SSD's
  parameter types Real / Integer are SSP's, not FMI's, so the same SSD serves both versions).
  OMSimulator's fixed-step master drives them through ComponentFMU3CS; the result is bit for
  bit that of an fmpy loop (FMU3Slave) with OMSimulator's time arithmetic, and that of
  OMSimulator with the FMI 2.0 FMUs.
- FMI 2.0 Model Exchange: the plant alone in a strongly coupled system with OMSimulator's CVODE.
  OMSimulator hands each integration step the input values set before it, but does not
  restart CVODE when an input changes, so a change takes effect when CVODE's next internal step
  starts (at most the maximum step size late); with a maximum step of 2e-5 s the run agrees with
  the Python reference and with fmpy's Model Exchange run (inputs as events) to 1e-6 m.
- FMI 3.0 Model Exchange: this OMSimulator (v3.0.0) has no FMI 3.0 Model Exchange component; the
  last test records its error message ("Unsupported FMI version: 3") and fails once that changes.
"""
from __future__ import annotations

import ctypes
import math
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi3 import FMU3Slave

from l1_pneumatic_cosim.exchange import ssp
from l1_pneumatic_cosim.tools import omsimulator
from fmu_util import held_input_events
from l1_pneumatic_cosim.plant.model import simulate as reference_simulate

H = 1e-3
OMS_SC, OMS_CVODE = 2, 3  # oms_system_sc, oms_solver_sc_cvode (include/OMSimulator/Types.h)

pytestmark = [pytest.mark.slow, pytest.mark.skipif(
    omsimulator.source() is None,
    reason=f"OMSimulator is not built in {omsimulator.cache_dir()} (run `python -m l1_pneumatic_cosim omsimulator-build`)")]


# --- FMI 3.0 co-simulation ---------------------------------------------------------------------------

def ssp_with(ssp_file: Path, fmu_folder: Path, out: Path) -> Path:
    """A copy of the .ssp whose resources/<name>.fmu come from fmu_folder."""
    with zipfile.ZipFile(ssp_file) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename.startswith("resources/") and item.filename.endswith(".fmu"):
                data = (fmu_folder / Path(item.filename).name).read_bytes()
            dst.writestr(item, data)
    return out


@pytest.fixture(scope="module")
def ssp_files(fmu_dir, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ssp")
    two = ssp.build_ssp(fmu_dir, tmp)
    return two, ssp_with(two, fmu_dir / "fmi3", tmp / "loop-fmi3.ssp")


def fmpy_fmi3_loop(ssp_file, fmu_dir, stop: float) -> np.ndarray:
    """The loop with fmpy's FMU3Slave, the parameters of the .ssp's bindings, the call order of
    docs/model.md section 4 and OMSimulator's time arithmetic (t_(k+1) = t_k + h accumulated)."""
    bound = ssp.bound_parameters(ssp_file)
    n = int(round(stop / H))
    times = np.arange(n + 1) * H
    sig = {k: f(times) for k, f in ssp.external_signals().items()}
    slaves, vrs = {}, {}
    for role, model in ssp.COMPONENTS.items():
        path = fmu_dir / "fmi3" / f"{model}.fmu"
        md = read_model_description(str(path))
        vr = {v.name: (v.valueReference, v.type) for v in md.modelVariables}
        s = FMU3Slave(guid=md.instantiationToken, unzipDirectory=extract(str(path)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=role)
        s.instantiate()
        for name, value in bound[role].items():
            ref, kind = vr[name]
            if kind == "Int32":
                s.setInt32([ref], [int(value)])
            elif kind == "Enumeration":               # FMI 3.0 sets an enumeration with fmi3SetInt64
                s.setInt64([ref], [int(value)])
            else:
                s.setFloat64([ref], [float(value)])
        s.enterInitializationMode(startTime=0.0)
        s.exitInitializationMode()
        slaves[role], vrs[role] = s, {k: v[0] for k, v in vr.items()}
    plant, ctrl = slaves["plant"], slaves["controller"]
    pv, cv = vrs["plant"], vrs["controller"]
    out = np.empty((n + 1, 6))
    t = 0.0
    try:
        for k in range(n + 1):
            plant.setFloat64([pv["F_ext"]], [sig["F_ext"][k]])
            meas = plant.getFloat64([pv[m] for m in ssp.MEASUREMENTS])
            names = list(ssp.EXTERNAL_INPUTS[:4]) + list(ssp.MEASUREMENTS)
            ctrl.setFloat64([cv[m] for m in names], [sig[s][k] for s in ssp.EXTERNAL_INPUTS[:4]] + list(meas))
            (u,) = ctrl.getFloat64([cv["u"]])
            plant.setFloat64([pv["u"]], [u])
            out[k] = (*meas, u)
            if k == n:
                break
            t_next = t + H
            plant.doStep(t, t_next - t)
            ctrl.doStep(t, t_next - t)
            t = t_next
    finally:
        for s in slaves.values():
            s.terminate()
            s.freeInstance()
    return out


COLUMNS = [f"plant.{m}" for m in ssp.MEASUREMENTS] + ["controller.u"]


def test_omsimulator_runs_the_fmi3_co_simulation_pair(ssp_files, fmu_dir):
    two, three = ssp_files
    messages: list[str] = []
    result = omsimulator.simulate_closed_loop(three, stop=3.0, messages=messages)
    assert messages == []
    assert len(result) == 3001 and np.ptp(result["plant.y"]) > 0.01
    ref = fmpy_fmi3_loop(three, fmu_dir, 3.0)
    for j, name in enumerate(COLUMNS):
        np.testing.assert_array_equal(result[name], ref[:, j], err_msg=name)
    # and the FMI 2.0 pair in OMSimulator: the same model code, the same numbers
    fmi2 = omsimulator.simulate_closed_loop(two, stop=3.0)
    for name in COLUMNS:
        np.testing.assert_array_equal(result[name], fmi2[name], err_msg=name)


# --- FMI 2.0 Model Exchange ---------------------------------------------------------------------------

T_END, HOLD = 2.0, 0.01


def u_signal(t):
    return 1.5 * np.sin(2 * np.pi * 0.7 * t) + 0.3


def f_signal(t):
    return 40.0 * np.sin(2 * np.pi * 0.3 * t) - 10.0


def oms_model_exchange(fmu: Path, u, f, max_step: float, rtol: float = 1e-10) -> np.ndarray:
    """The plant alone in an OMSimulator SC system with CVODE; the inputs u(t_k), f(t_k) set
    before each step to t_k+1 = t_k + HOLD; returns y at t_k. Each stepUntil aims half a
    maximum step short of t_k+1: OMSimulator steps by the maximum step size until its
    accumulated time reaches the target, so rounding never adds a step."""
    capi = omsimulator.load_capi()
    with tempfile.TemporaryDirectory(prefix="cosim-oms-me-") as tmp:
        session = omsimulator._Session(capi, Path(tmp))
        with session:
            check = session.check
            check(capi.newModel("me"), "oms_newModel")
            session.model = "me"
            check(capi.addSystem("me.root", OMS_SC), "oms_addSystem(sc)")
            check(capi.addSubModel("me.root.plant", str(fmu)), "oms_addSubModel")
            check(capi.obj.oms_setSolver(b"me.root", OMS_CVODE), "oms_setSolver(cvode)")
            check(capi.setTolerance("me.root", rtol), "oms_setTolerance")
            check(capi.setVariableStepSize("me.root", 1e-6, 1e-12, max_step), "oms_setVariableStepSize")
            check(capi.setStartTime("me", 0.0), "oms_setStartTime")
            check(capi.setStopTime("me", T_END + 0.5 * HOLD), "oms_setStopTime")
            check(capi.setResultFile("me", ""), "oms_setResultFile")
            check(capi.instantiate("me"), "oms_instantiate")
            n = int(round(T_END / HOLD))
            y = np.empty(n + 1)
            value = ctypes.c_double()
            for k in range(n + 1):
                t = k * HOLD
                for _ in range(2 if k == 0 else 1):  # at t_0 before and after the initialization
                    check(capi.obj.oms_setReal(b"me.root.plant.u", float(u(t))), "oms_setReal(u)")
                    check(capi.obj.oms_setReal(b"me.root.plant.F_ext", float(f(t))), "oms_setReal(F_ext)")
                    if k == 0 and _ == 0:
                        check(capi.initialize("me"), "oms_initialize")
                check(capi.obj.oms_getReal(b"me.root.plant.y", ctypes.byref(value)), "oms_getReal(y)")
                y[k] = value.value
                if k < n:
                    check(capi.obj.oms_stepUntil(b"me", (k + 1) * HOLD - 0.5 * max_step), "oms_stepUntil")
            check(capi.terminate("me"), "oms_terminate")
        assert session.messages == [], session.messages
    return y


def held(f):
    return lambda t: float(f(math.floor(t / HOLD + 1e-9) * HOLD))


def test_omsimulator_runs_the_fmi2_model_exchange_plant_with_constant_inputs(fmu_dir):
    y = oms_model_exchange(fmu_dir / "PneumaticActuator.fmu", lambda t: 1.3, lambda t: 25.0, max_step=1e-3)
    ref = reference_simulate(1.3, 25.0, T_END, 1e-3)["y"][::10]
    assert np.ptp(y) > 0.04
    assert np.max(np.abs(y - ref)) < 1e-8


def test_omsimulator_model_exchange_agrees_with_fmpy_and_the_reference(fmu_dir):
    fmu = fmu_dir / "PneumaticActuator.fmu"
    y = oms_model_exchange(fmu, u_signal, f_signal, max_step=2e-5)
    ref = reference_simulate(held(u_signal), held(f_signal), T_END, 1e-3)
    y_ref = ref["y"][::10]
    assert np.max(np.abs(y - y_ref)) < 1e-6
    # fmpy's Model Exchange run of the same FMU, the held inputs given as input events
    signal = held_input_events(u_signal, f_signal, T_END, HOLD)
    fm = simulate_fmu(str(fmu), fmi_type="ModelExchange", solver="CVode", stop_time=T_END, output_interval=HOLD,
                      relative_tolerance=1e-10, input=signal, output=["y"])
    # one row per t_k (at an input event fmpy records the left and the right value: the same y)
    _, first = np.unique(np.round(fm["time"] / HOLD).astype(int), return_index=True)
    assert len(first) == len(y)
    assert np.max(np.abs(fm["y"][first] - y)) < 1e-6
    # a coarse maximum step shows the lag: the input changes take effect late
    late = oms_model_exchange(fmu, u_signal, f_signal, max_step=1e-3)
    assert np.max(np.abs(late - y_ref)) > 5e-6


def test_omsimulator_has_no_fmi3_model_exchange(fmu_dir):
    """Recorded limitation: OMSimulator v3.0.0 imports FMI 3.0 FMUs for co-simulation only."""
    capi = omsimulator.load_capi()
    with tempfile.TemporaryDirectory(prefix="cosim-oms-me3-") as tmp:
        session = omsimulator._Session(capi, Path(tmp))
        with session:
            session.check(capi.newModel("me3"), "oms_newModel")
            session.model = "me3"
            session.check(capi.addSystem("me3.root", OMS_SC), "oms_addSystem(sc)")
            capi.addSubModel("me3.root.plant", str(fmu_dir / "fmi3" / "PneumaticActuator.fmu"))
        assert any("Unsupported FMI version: 3" in m for m in session.messages), session.messages
