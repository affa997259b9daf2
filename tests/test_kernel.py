"""The C stepping kernel (cosim/master/kernel/stepper.c) against the master's pure-Python loop.

* the kernel itself, driven with Python callbacks standing in for the FMU functions: the call
  order of a point, the last point evaluated but not stepped from, chunks, statuses (warnings
  go on, anything else stops with the point and the call);
* the master with kernel="c" and kernel="python": identical trajectories, bit for bit (L1 and
  PID, with extra recorded variables, any chunk size), the same progress calls, the same
  one-line CosimError for an FMU error inside the kernel;
* the fallback: no compiler -> kernel="auto" warns and runs Python, kernel="c" is an error;
* stepper.c (with me_step.c and the integrator) and bench_loop.c compile warning-free with
  -Wall -Wextra -pedantic.
"""
from __future__ import annotations

import ctypes
import subprocess
import warnings
from ctypes import CFUNCTYPE, POINTER, byref, c_double, c_int, c_size_t, c_uint, c_void_p
from pathlib import Path

import numpy as np
import pytest

import l1_pneumatic_cosim.master.cosimulation as master
from l1_pneumatic_cosim.master import kernel as ckernel
from l1_pneumatic_cosim.master import CoSimulation, CosimError, KernelWarning
from l1_pneumatic_cosim.loop import CONTROLLERS, Scenario, closed_loop
from l1_pneumatic_cosim.tools import bench_loops

GET = CFUNCTYPE(c_int, c_void_p, POINTER(c_uint), c_size_t, POINTER(c_double))
SET = CFUNCTYPE(c_int, c_void_p, POINTER(c_uint), c_size_t, POINTER(c_double))
STEP = CFUNCTYPE(c_int, c_void_p, c_double, c_double, c_int)


@pytest.fixture(scope="module")
def run_plan():
    return ckernel.load()


# --------------------------------------------------------------------------- the kernel alone

class FakeFMUs:
    """Two "FMUs" (components 1 and 2) as Python callbacks that log every call."""

    def __init__(self, fail=None):
        self.events = []
        self.fail = fail or {}      # (event name, point) -> status

        def status(name):
            return self.fail.get((name, self.point), 0)

        def get(comp, vrs, nvr, values):
            for i in range(nvr):
                values[i] = 100.0 * self.point + vrs[i]
            self.events.append(("get", comp, [vrs[i] for i in range(nvr)]))
            return status("get")

        def set_(comp, vrs, nvr, values):
            self.events.append(("set", comp, [(vrs[i], values[i]) for i in range(nvr)]))
            return status("set")

        def step(comp, t, h, flag):
            self.events.append(("step", comp, t, h, flag))
            result = status(f"step{comp}")
            if comp == 2:
                self.point += 1
            return result

        self.point = 0
        self.callbacks = (GET(get), SET(set_), STEP(step))   # kept alive
        get_fn, set_fn, step_fn = (ctypes.cast(f, c_void_p).value for f in self.callbacks)
        self.vrs = [(c_uint * 1)(7), (c_uint * 2)(8, 9)]
        self.calls = (ckernel.Call * 2)()
        self.calls[0].function, self.calls[0].component, self.calls[0].vrs = get_fn, 1, self.vrs[0]
        self.calls[0].nvr, self.calls[0].column, self.calls[0].kind = 1, 2, ckernel.CALL_GET_REAL
        self.calls[1].function, self.calls[1].component, self.calls[1].vrs = set_fn, 2, self.vrs[1]
        self.calls[1].nvr, self.calls[1].column, self.calls[1].kind = 2, 1, ckernel.CALL_SET_REAL
        self.steps = (ckernel.Step * 2)()
        for s, comp in zip(self.steps, (1, 2)):
            s.function, s.component = step_fn, comp

    def run(self, run_plan, data, times, first, last, h=0.5):
        fail = ckernel.Failure()
        status = run_plan(self.calls, 2, self.steps, 2, data.ctypes.data, data.shape[1], times.ctypes.data,
                          data.shape[0], h, first, last, byref(fail))
        return status, (fail.point, fail.call, fail.status)


def test_kernel_call_order_and_last_point(run_plan):
    fake = FakeFMUs()
    data = np.zeros((4, 3))
    data[:, 1] = [1.5, 2.5, 3.5, 4.5]       # a "signal" column
    times = np.array([0.0, 0.5, 1.0, 1.5])
    assert fake.run(run_plan, data, times, 0, 2)[0] == 0     # two chunks: [0, 2), [2, 4)
    assert fake.run(run_plan, data, times, 2, 4)[0] == 0
    expected = []
    for k in range(4):
        expected += [("get", 1, [7]), ("set", 2, [(8, data[k, 1]), (9, 100.0 * k + 7)])]
        if k < 3:                            # the last point is not stepped from
            expected += [("step", 1, times[k], 0.5, 1), ("step", 2, times[k], 0.5, 1)]
    assert fake.events == expected
    np.testing.assert_array_equal(data[:, 2], 100.0 * np.arange(4) + 7)


@pytest.mark.parametrize("where,status,point,call", [
    (("set", 2), 3, 2, 1),          # fmi2Error in the second call of point 2
    (("get", 0), 4, 0, 0),          # fmi2Fatal at once
    (("step2", 1), 3, 1, 3),        # the doStep of the second FMU: n_calls + 1
    (("step1", 2), -1, 2, 2),       # an invalid status stops as well
])
def test_kernel_reports_the_failing_call(run_plan, where, status, point, call):
    fake = FakeFMUs(fail={where: status})
    data, times = np.zeros((4, 3)), np.arange(4) * 0.5
    assert fake.run(run_plan, data, times, 0, 4) == (status, (point, call, status))
    assert fake.events[-1][0] == where[0][:4]             # nothing after the failing call


def test_kernel_goes_on_after_warnings(run_plan):
    fake = FakeFMUs(fail={("set", 1): 1, ("step1", 2): 1})
    data, times = np.zeros((4, 3)), np.arange(4) * 0.5
    assert fake.run(run_plan, data, times, 0, 4)[0] == 0
    assert len(fake.events) == 4 * 2 + 3 * 2


# --------------------------------------------------------------------------- the master, both kernels

def _run(sim: CoSimulation, kernel: str, **kw):
    sim.kernel = kernel
    raw = sim.run(**kw)
    assert sim.info.kernel == kernel
    return raw


@pytest.mark.parametrize("ctrl,stop", [("l1", 3.0), ("pid", 2.0), ("pi", 0.5)])
def test_c_kernel_identical_to_python(plant_fmu, fmu_dir, ctrl, stop):
    spec = CONTROLLERS[ctrl]
    record = ["plant.q_P", "controller.y", "plant.y_true"]
    if ctrl == "l1":
        record.append("controller.Gamma")      # a parameter read back every point
    sim = closed_loop(spec, Scenario(stop=stop), plant_fmu, fmu_dir / f"{spec.model}.fmu", record=record)
    py, c = _run(sim, "python"), _run(sim, "c")
    assert c.dtype.names == py.dtype.names and c.shape == py.shape == (round(stop * 1000) + 1,)
    for name in py.dtype.names:
        np.testing.assert_array_equal(c[name], py[name], err_msg=name)


def test_chunks_and_progress_are_the_same(plant_fmu, pid_fmu):
    sim = closed_loop(CONTROLLERS["pid"], Scenario(stop=0.1), plant_fmu, pid_fmu)
    calls = {"python": [], "c": []}
    ref = _run(sim, "python", progress=lambda k, n: calls["python"].append((k, n)), chunk=7)
    for chunk in (1, 7, 1000):
        got = []
        out = _run(sim, "c", progress=lambda k, n: got.append((k, n)), chunk=chunk)
        assert np.array_equal(out.view(np.float64), ref.view(np.float64))
        if chunk == 7:
            assert got == calls["python"]
    assert calls["python"][-1] == (100, 100)


def test_fmu_error_inside_the_kernel_is_the_same_line(plant_fmu, pid_fmu, l1_fmu):
    messages = {}
    for kernel in ("python", "c"):
        sim = closed_loop(CONTROLLERS["pid"], Scenario(stop=1.0), plant_fmu, pid_fmu)
        sim.signals["F_ext"] = lambda t: np.where(t >= 0.5, 1e300, 0.0)   # the plant's integrator gives up
        with pytest.raises(CosimError) as info:
            _run(sim, kernel)
        messages[kernel] = str(info.value)
    assert messages["c"] == messages["python"]
    assert messages["c"].startswith("plant (PneumaticActuator): fmi2DoStep returned fmi2Error at t = 0.5 s: ")
    assert "integrator" in messages["c"] and "\n" not in messages["c"]
    # the controller's doStep, the second stepper, at t = 0
    sim = closed_loop(CONTROLLERS["l1"], Scenario(stop=0.3, step=1.5e-3), plant_fmu, l1_fmu)
    with pytest.raises(CosimError, match=r"^controller \(L1FuzzyController\): fmi2DoStep returned "
                                         r"fmi2Error at t = 0 s: .*multiple of Ts"):
        _run(sim, "c")


def test_kernel_option(plant_fmu, pid_fmu, monkeypatch):
    with pytest.raises(CosimError, match="unknown kernel 'fortran'"):
        CoSimulation({"plant": plant_fmu}, [], kernel="fortran", stop=0.01)
    monkeypatch.setenv("COSIM_KERNEL", "python")
    sim = closed_loop(CONTROLLERS["pid"], Scenario(stop=0.01), plant_fmu, pid_fmu)
    sim.run()
    assert sim.kernel == "python" and sim.info.kernel == "python"
    monkeypatch.delenv("COSIM_KERNEL")
    sim = closed_loop(CONTROLLERS["pid"], Scenario(stop=0.01), plant_fmu, pid_fmu)
    sim.run()
    assert sim.kernel == "auto" and sim.info.kernel == "c"


def test_no_compiler_falls_back_to_python(plant_fmu, pid_fmu, monkeypatch, tmp_path):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setenv(ckernel.ENV_VAR, str(tmp_path / "kernel"))
    monkeypatch.setattr(ckernel, "_library", None)
    monkeypatch.setattr(ckernel, "_error", None)
    monkeypatch.setattr(ckernel, "_announced", set())
    sim = closed_loop(CONTROLLERS["pid"], Scenario(stop=0.05), plant_fmu, pid_fmu)
    with pytest.warns(KernelWarning, match="no C compiler found.*using the Python loop"):
        raw = sim.run()
    assert sim.info.kernel == "python" and raw.shape == (51,)
    with warnings.catch_warnings():
        warnings.simplefilter("error")       # warned once per reason
        sim.run()
    sim.kernel = "c"
    with pytest.raises(CosimError, match="^the C stepping kernel is not available: no C compiler found"):
        sim.run()


@pytest.mark.slow
def test_without_a_compiler_a_sweep_warns_once_and_its_workers_do_not(fmu_dir, monkeypatch, tmp_path):
    """The fallback is said once by the command, in its own words; a worker process, whose runs
    record it in their kernel_reason, stays quiet (sweep workers printed Python's raw warning)."""
    import multiprocessing
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setenv(ckernel.ENV_VAR, str(tmp_path / "kernel"))
    monkeypatch.setattr(ckernel, "_library", None)
    monkeypatch.setattr(ckernel, "_error", None)
    monkeypatch.setattr(ckernel, "_announced", set())
    with monkeypatch.context() as worker:
        worker.setattr(multiprocessing, "parent_process", lambda: object())
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            master.announce_kernel()                                   # a worker: no warning
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, "-m", "l1_pneumatic_cosim", "sweep", "--controller", "pid", "--grid",
                           "controller.Kp=200,300", "--stop", "0.02", "--workers", "2", "--fmu-dir", str(fmu_dir),
                           "--no-build", "--no-progress", "--out", str(tmp_path / "s")],
                          capture_output=True, text=True, timeout=300)     # warnings as a user sees them
    err = proc.stderr
    assert proc.returncode == 0 and err.count("warning: the C stepping kernel is not available") == 1 and "KernelWarning" not in err, err
    assert "cosim sweep: warning:" in err and "1 perturbation case)" in err


@pytest.mark.parametrize("source", [ckernel.STEPPER_SOURCE, bench_loops.BENCH_LOOP_SOURCE])
def test_c_sources_build_without_warnings(source: Path, tmp_path):
    import fmpy
    cc = ckernel.find_compiler()
    if cc is None:
        pytest.skip("no C compiler")
    headers = Path(fmpy.__file__).parent / "c-code"
    kernel = source == ckernel.STEPPER_SOURCE     # the kernel library: with the Model Exchange stepper
    shared = ["-shared", f"-I{ckernel.INTEGRATOR_DIR}", *map(str, ckernel.ME_SOURCES)] if kernel else []
    cmd = [cc, *ckernel.CFLAGS, "-pedantic", "-Werror", f"-I{headers}", *shared, str(source),
           "-o", str(tmp_path / "out"), "-ldl", "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0 and (proc.stdout + proc.stderr).strip() == "", proc.stderr


def test_kernel_build_is_cached_by_content(tmp_path, monkeypatch):
    if ckernel.find_compiler() is None:
        pytest.skip("no C compiler")
    src = tmp_path / "k.c"
    src.write_text("int f(void) { return 1; }\n")
    path, output = ckernel.build(src, folder=tmp_path / "cache")
    assert path.is_file() and output == ""
    assert ckernel.build(src, folder=tmp_path / "cache") == (path, "")     # cached
    src.write_text("int f(void) { return 2; }\n")
    assert ckernel.build(src, folder=tmp_path / "cache")[0] != path
    src.write_text("int f(void) { return }\n")
    with pytest.raises(ckernel.KernelUnavailable, match="compiling k.c failed: .*error"):
        ckernel.build(src, folder=tmp_path / "cache")
    assert not list((tmp_path / "cache").glob("*.tmp"))


def test_the_model_exchange_stepper_layout_is_the_same_on_both_sides():
    """kernel.ModelExchange (ctypes) and me_step.c's cosim_me are written twice: a field added to
    one only shifts the other's, and load() refuses the kernel then (a test run with the C
    stepper would fall back to Python)."""
    import ctypes
    lib = ckernel.library()
    assert lib.cosim_me_size() == ctypes.sizeof(ckernel.ModelExchange)
