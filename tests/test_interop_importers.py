"""The closed loop in libcosim (libcosimpy) and ecos (ecospy) against l1_pneumatic_cosim.master.

What the importers' step semantics allow (cosim/exchange/importers.py): both are Jacobi, so
they differ from the ordered master only through outputs with direct feedthrough (the PID's u,
the plant's a from F_ext). The loops are the scenario's sensing, as on the master. Checked here:
- without the perturbation the L1 loop (u without feedthrough, F_ext = 0) is the master's up to
  rounding (ecos: bit for bit);
- in bench sensing (the default) the perturbed L1 loop too, over the full 15 s runs: a, the
  plant's output with feedthrough, is not connected;
- in exact sensing the PID loop differs by an amount first order in the step: halving it (with
  the controller's Ts) halves the difference;
- libcosim and ecos, two independent Jacobi masters, give the same trajectory (up to rounding);
- neither sets an Enumeration (the L1 variant): the L1 loops run the FMU's default, variant 6,
  which needs bench sensing, so an exact-state L1 loop (which fed the plant's a, F_ext of the
  previous point, to the law) cannot run in them; both refusals are one line before any step.
Each test skips with the import error when its package does not load here.
"""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from l1_pneumatic_cosim.exchange import importers
from l1_pneumatic_cosim.fmu import store
from l1_pneumatic_cosim.loop import Scenario, run_closed_loop

#: outputs without direct feedthrough: what a Jacobi and an ordered master compute alike
STATE_OUTPUTS = ("plant.y", "plant.v", "plant.p_P", "plant.p_N")


def needs(importer):
    reason = importers.availability(importer)
    return pytest.mark.skipif(reason is not None, reason=reason or "")


def fmus(fmu_dir, fmi):
    """the FMU paths of the session's build (FMI 3.0 in its fmi3/ folder)"""
    folder = fmu_dir if fmi == 2 else fmu_dir / "fmi3"
    return {m: folder / f"{m}.fmu" for m in store.MODELS}


def both(importer, controller, scenario, paths, overrides=None):
    """(importer result, master result) for the same loop; the master holds F_ext like the importers."""
    model = store.PID if controller == "pid" else store.L1
    got = importers.run(importer, controller, scenario, paths[store.PLANT], paths[model], overrides)
    ref = run_closed_loop(controller, scenario, overrides=overrides,
                          fmu_paths={store.PLANT: paths[store.PLANT], model: paths[model]}).data
    return got, ref


def same_up_to_rounding(a, b, name):
    """equal but for the last bits (libcosim's time is whole nanoseconds, the master's k h):
    1e-10 of the signal's size, five orders below the Jacobi differences measured here"""
    atol = 1e-10 * max(1.0, float(np.max(np.abs(b))))
    np.testing.assert_allclose(a, b, rtol=0, atol=atol, err_msg=name)


def max_diff(got, ref, name="plant.y"):
    short = name.split(".")[1]
    a, b = got[name][1:], ref[short][1:]        # row 0: libcosim's observer has no sample yet
    return float(np.max(np.abs(a - b)))


@pytest.mark.parametrize("importer,fmi", [("libcosim", 2), ("ecos", 2), ("ecos", 3)])
def test_l1_loop_without_perturbation_is_the_masters_bit_for_bit(importer, fmi, fmu_dir):
    if (reason := importers.availability(importer)):
        pytest.skip(reason)
    sc = Scenario(trajectory="0.4pi", perturbation=False, stop=3.0, input_derivatives=False)
    got, ref = both(importer, "l1", sc, fmus(fmu_dir, fmi))
    for name in (*STATE_OUTPUTS, "plant.a", "controller.u"):
        same_up_to_rounding(got[name][1:], ref[name.split(".")[1]][1:], name)
    if importer == "ecos":      # ecos makes the master's calls with the master's numbers
        assert all(max_diff(got, ref, name) == 0.0 for name in STATE_OUTPUTS)


@pytest.mark.parametrize("importer,fmi", [("libcosim", 2), ("ecos", 2), ("ecos", 3)])
def test_bench_l1_loop_with_perturbation_is_the_masters(importer, fmi, fmu_dir):
    """Bench sensing, the default: v and a are not connected, so the plant's a, computed from
    F_ext of the previous point by a Jacobi master, reaches nothing; u has no feedthrough. The
    loop is the master's up to rounding (ecos: bit for bit), only the recorded a differs."""
    if (reason := importers.availability(importer)):
        pytest.skip(reason)
    sc = Scenario(trajectory="0.4pi", stop=3.0, input_derivatives=False)
    assert sc.sensing == "bench"
    got, ref = both(importer, "l1", sc, fmus(fmu_dir, fmi))
    for name in (*STATE_OUTPUTS, "controller.u"):
        same_up_to_rounding(got[name][1:], ref[name.split(".")[1]][1:], name)
    if importer == "ecos":
        assert all(max_diff(got, ref, name) == 0.0 for name in (*STATE_OUTPUTS, "controller.u"))
    assert max_diff(got, ref, "plant.a") > 1e-3       # measured 0.055 m/s^2: a is read a point late


@needs("libcosim")
@needs("ecos")
def test_libcosim_and_ecos_agree(fmu_dir):
    """Two independent Jacobi masters, the same trajectory (where the ordered master differs)."""
    sc = Scenario(stop=2.0, input_derivatives=False)
    paths = fmus(fmu_dir, 2)
    a = importers.run("libcosim", "pid", sc, paths[store.PLANT], paths[store.PID])
    b = importers.run("ecos", "pid", sc, paths[store.PLANT], paths[store.PID])
    for name in STATE_OUTPUTS:
        same_up_to_rounding(a[name][1:], b[name][1:], name)
    ref = run_closed_loop("pid", sc, fmu_paths={store.PLANT: paths[store.PLANT], store.PID: paths[store.PID]}).data
    assert np.max(np.abs(b["plant.y"] - ref["y"])) > 1e-6       # the ordered master is not Jacobi


def first_order(importer, controller, paths, trajectory="0.2pi", stop=15.0):
    """The largest difference in y from the master at steps of 1 and 0.5 ms, in exact sensing
    (the plant's exact y and v reach the PID, whose u feeds through from them; bench sensing's
    1 um steps of y would blur the measure)."""
    diffs = []
    for h in (1e-3, 5e-4):
        sc = Scenario(trajectory=trajectory, stop=stop, step=h, input_derivatives=False, sensing="exact")
        got, ref = both(importer, controller, sc, paths, {"controller.Ts": h})
        diffs.append(max_diff(got, ref))
    return diffs


@pytest.mark.slow       # three loops per importer
@pytest.mark.parametrize("importer", importers.IMPORTERS)
def test_pid_loop_jacobi_delay_is_first_order_in_the_step(importer, fmu_dir):
    if (reason := importers.availability(importer)):
        pytest.skip(reason)
    # 2 s hold the largest difference (the start); measured 3.29e-5 m at 1 ms, 1.61e-5 m at 0.5 ms
    d1, d2 = first_order(importer, "pid", fmus(fmu_dir, 2), stop=2.0)
    assert 1e-6 < d1 < 1e-4
    assert 1.8 < d1 / d2 < 2.2, (d1, d2)


@pytest.mark.slow
@pytest.mark.parametrize("fmi", [2, 3])
def test_ecos_full_pid_runs_first_order(fmi, fmu_dir):
    """The 15 s PID loop at 0.4 pi (exact sensing): measured 3.4e-5 m at 1 ms, 1.7e-5 m at 0.5 ms."""
    if (reason := importers.availability("ecos")):
        pytest.skip(reason)
    d1, d2 = first_order("ecos", "pid", fmus(fmu_dir, fmi), "0.4pi")
    assert 1e-6 < d1 < 5e-4
    assert 1.8 < d1 / d2 < 2.2, (d1, d2)


@pytest.mark.slow
@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("trajectory", ["0.2pi", "0.4pi"])
def test_ecos_full_l1_runs_are_the_masters(trajectory, fmi, fmu_dir):
    """The 15 s default L1 loops (bench sensing, perturbation on), at 1 and 0.5 ms: nothing with
    feedthrough is connected, so the Jacobi ecos makes the master's trajectory bit for bit."""
    if (reason := importers.availability("ecos")):
        pytest.skip(reason)
    for h in (1e-3, 5e-4):
        sc = Scenario(trajectory=trajectory, step=h, input_derivatives=False)
        got, ref = both("ecos", "l1", sc, fmus(fmu_dir, fmi), {"controller.Ts": h})
        for name in (*STATE_OUTPUTS, "controller.u"):
            assert max_diff(got, ref, name) == 0.0, (h, name)


def test_libcosim_refuses_fmi3_before_loading(fmu_dir):
    """libcosimpy 0.0.6 crashes the process on an FMI 3.0 FMU: the runner says so first."""
    paths = fmus(fmu_dir, 3)
    setup = importers.loop_setup("pid", paths[store.PLANT], paths[store.PID])
    with pytest.raises(importers.ImporterError, match="FMI 1.0/2.0 only"):
        importers.run_libcosim(setup, Scenario(stop=0.01))


def test_libcosim_refuses_a_step_of_no_whole_nanoseconds_before_loading(fmu_dir):
    """libcosim's clock counts nanoseconds: a step it would round is refused, with or without libcosimpy."""
    paths = fmus(fmu_dir, 2)
    setup = importers.loop_setup("pid", paths[store.PLANT], paths[store.PID])
    with pytest.raises(importers.ImporterError, match="whole nanoseconds; 2.5e-10 s"):
        importers.run_libcosim(setup, Scenario(stop=0.01, step=2.5e-10))


@pytest.mark.slow
@needs("libcosim")
def test_libcosim_fmi3_limit_still_holds(fmu_dir):
    """The limit the README records: loading an FMI 3.0 FMU kills the process. If a newer
    libcosimpy loads it, this fails: then lift FMI_VERSIONS and the README's row."""
    code = ("from libcosimpy.CosimExecution import CosimExecution\n"
            "from libcosimpy.CosimSlave import CosimLocalSlave\n"
            "ex = CosimExecution.from_step_size(1000000)\n"
            f"i = ex.add_local_slave(CosimLocalSlave(fmu_path={str(fmus(fmu_dir, 3)[store.PID])!r}, instance_name='c'))\n"
            "print('index', i)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0 or "index -1" in proc.stdout, proc.stdout[-500:]


@pytest.mark.parametrize("importer", importers.IMPORTERS)
def test_a_preset_that_sets_the_variant_is_refused(importer, fmu_dir):
    """Neither importer sets an Enumeration: l1-v5 (variant 5) cannot run there; one line."""
    if (reason := importers.availability(importer)):
        pytest.skip(reason)
    paths = fmus(fmu_dir, 2)
    sc = Scenario(stop=0.01, sensing="exact")
    with pytest.raises(importers.ImporterError, match=r"cannot set controller\.variant: .* Enumeration"):
        importers.run(importer, "l1-v5", sc, paths[store.PLANT], paths[store.L1])
    # and the default, variant 6, needs bench sensing: refused as by the master, before the
    # importer (ecos would run on past the FMU's error, libcosim abort the process)
    with pytest.raises(importers.CosimError, match="variant 6 .* needs bench sensing.*l1-v5"):
        importers.run(importer, "l1", sc, paths[store.PLANT], paths[store.L1])


def test_the_loop_follows_the_sensing(fmu_dir):
    """As on the master: bench sensing (the default) sets the plant's sensors and the
    controller's sensing = 1 and connects no v and a; exact sensing connects them; an override
    of the controller's sensing decides the wiring."""
    paths = fmus(fmu_dir, 2)
    for controller, model, estimated in (("l1", store.L1, ("v", "a")), ("pid", store.PID, ("v",)),
                                         ("l1-v5", store.L1, ("v", "a"))):
        bench = importers.loop_setup(controller, paths[store.PLANT], paths[model])
        assert bench.parameters["plant"] == {"y_resolution": 1e-6, "p_noise_std": 200.0}
        assert bench.parameters["controller"]["sensing"] == 1
        assert ("plant", "y", "controller", "y") in bench.internal
        assert not {d for *_, d in bench.internal} & set(estimated)
        if controller == "l1":
            continue                      # variant 6 needs bench sensing (test above)
        exact = importers.loop_setup(controller, paths[store.PLANT], paths[model], sensing="exact")
        assert exact.parameters["plant"] == {} and exact.parameters["controller"]["sensing"] == 0
        assert all(("plant", n, "controller", n) in exact.internal for n in estimated)
    over = importers.loop_setup("l1-v5", paths[store.PLANT], paths[store.L1], {"controller.sensing": 0})
    assert ("plant", "a", "controller", "a") in over.internal


def test_bad_overrides_are_errors(fmu_dir):
    paths = fmus(fmu_dir, 2)
    with pytest.raises(importers.CosimError, match="no variable 'nope'"):
        importers.loop_setup("pid", paths[store.PLANT], paths[store.PID], {"controller.nope": 1.0})
    with pytest.raises(importers.CosimError, match="role.name"):
        importers.loop_setup("pid", paths[store.PLANT], paths[store.PID], {"Ts": 1.0})
    with pytest.raises(importers.CosimError, match="unknown importer"):
        importers.require("simulink")
