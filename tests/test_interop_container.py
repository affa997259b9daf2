"""`cosim container`: the closed loop as one FMU (fmpy's container), simulated with fmpy and
held against l1_pneumatic_cosim.master and ecos.

fmpy's container steps every nested FMU, then copies the connections (Jacobi, see
cosim/exchange/container.py). The loop is in bench sensing by default, as on the master (the
plant's sensors bound, v and a not connected). So: the L1 loop is the master's bit for bit,
without the perturbation and, as a (the plant's output with feedthrough) is not connected, with
it, and so ecos's (another Jacobi master); the PID loop in exact sensing differs from the master
by a first-order amount in the step (6.1e-5 m at 1 ms, 3.0e-5 m at 0.5 ms). The L1 FMU's
default, variant 6, needs bench sensing and the container binds no Enumeration (the variant):
an exact-state L1 container is refused with one line.
"""
from __future__ import annotations

import zipfile

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from l1_pneumatic_cosim import cli
from l1_pneumatic_cosim.exchange import container, importers
from l1_pneumatic_cosim.fmu import store
from l1_pneumatic_cosim.loop import Scenario, run_closed_loop


def loop_paths(fmu_dir, controller):
    model = store.PID if controller == "pid" else store.L1
    return {store.PLANT: fmu_dir / f"{store.PLANT}.fmu", model: fmu_dir / f"{model}.fmu"}, model


def build(fmu_dir, tmp_path, controller, step=1e-3, sensing=None):
    paths, model = loop_paths(fmu_dir, controller)
    params = {"controller.Ts": step} if step != 1e-3 else None
    return container.build_container(paths[store.PLANT], paths[model], tmp_path / f"c{step}{sensing or ''}",
                                     controller, parameters=params, step=step, sensing=sensing), paths


@pytest.mark.parametrize("controller", ["l1", "pid"])
def test_container_is_a_valid_fmu_with_the_loops_interface(controller, fmu_dir, tmp_path):
    fmu, _ = build(fmu_dir, tmp_path, controller)
    assert validate_fmu(str(fmu)) == []
    from fmpy import read_model_description
    md = read_model_description(str(fmu))
    inputs = {v.name for v in md.modelVariables if v.causality == "input"}
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    expected = {"y_ref", "y_ref_d", "F_ext"} | ({"y_ref_dd", "y_ref_ddd"} if controller == "l1" else set())
    assert inputs == expected
    assert outputs[:2] == ["y", "u"]
    names = zipfile.ZipFile(fmu).namelist()
    assert "Container.zip" not in names and "resources/container.json" in names
    assert f"resources/{store.PLANT}/binaries/linux64/{store.PLANT}.so" in names


@pytest.mark.slow       # builds and runs a container per controller
@pytest.mark.parametrize("controller", ["l1", "pid"])
def test_container_follows_the_sensing(controller, fmu_dir, tmp_path):
    """Bench sensing (the default): the plant's sensors and the controller's sensing = 1 bound,
    v and a not connected inside; exact sensing: v (and a) connected, no sensors bound."""
    import json
    from fmpy import read_model_description
    paths, model = loop_paths(fmu_dir, controller)
    vr = {v.name: v.valueReference for v in read_model_description(str(paths[model])).modelVariables}
    measured = ("y", "v", "a", "p_P", "p_N") if controller == "l1" else ("y", "v")
    estimated = ("v", "a") if controller == "l1" else ("v",)
    for sensing, bench in ((None, True), ("exact", False))[:2 if controller == "pid" else 1]:
        fmu, _ = build(fmu_dir, tmp_path, controller, sensing=sensing)
        starts = {v.name: v.start for v in read_model_description(str(fmu)).modelVariables
                  if v.causality == "parameter"}
        config = json.loads(zipfile.ZipFile(fmu).read("resources/container.json"))
        fed = {r for c in config["connections"] if c["dstComponent"] == 1 for r in c["dstValueReferences"]}
        if bench:
            assert float(starts["plant.y_resolution"]) == 1e-6 and float(starts["plant.p_noise_std"]) == 200.0
            assert int(starts["controller.sensing"]) == 1
            assert fed == {vr[n] for n in measured if n not in estimated}
        else:
            assert "plant.y_resolution" not in starts and int(starts["controller.sensing"]) == 0
            assert fed == {vr[n] for n in measured}


@pytest.mark.slow       # a container run against the master
def test_l1_container_without_perturbation_is_the_master_bit_for_bit(fmu_dir, tmp_path):
    fmu, paths = build(fmu_dir, tmp_path, "l1")
    sc = Scenario(trajectory="0.4pi", perturbation=False, stop=3.0, input_derivatives=False)
    got = container.simulate(fmu, sc)
    ref = run_closed_loop("l1", sc, fmu_paths=paths).data
    for name in ("y", "u", "v", "p_P", "p_N"):
        np.testing.assert_array_equal(got[name], ref[name], err_msg=name)


@pytest.mark.slow       # a container run in fmpy and in ecos
def test_l1_container_with_perturbation_is_the_master_and_ecos_bit_for_bit(fmu_dir, tmp_path):
    """The default, bench sensing: nothing with feedthrough is connected (a is not), so the
    Jacobi container is the ordered master also with the perturbation, and ecos."""
    fmu, paths = build(fmu_dir, tmp_path, "l1")
    sc = Scenario(trajectory="0.4pi", stop=3.0, input_derivatives=False)
    assert sc.sensing == "bench"
    got = container.simulate(fmu, sc)
    ref = run_closed_loop("l1", sc, fmu_paths=paths).data
    for name in ("y", "u", "v", "p_P", "p_N"):
        np.testing.assert_array_equal(got[name], ref[name], err_msg=name)
    assert np.max(np.abs(got["a"] - ref["a"])) > 1e-3           # a is read with F_ext a point late
    if (reason := importers.availability("ecos")):
        pytest.skip(reason)
    eco = importers.run("ecos", "l1", sc, paths[store.PLANT], paths[store.L1])
    np.testing.assert_array_equal(got["y"], eco["plant.y"])
    np.testing.assert_array_equal(got["a"], eco["plant.a"])


@pytest.mark.slow       # over a second: an end-to-end run
def test_pid_container_delay_is_first_order_in_the_step(fmu_dir, tmp_path):
    diffs = []
    for h in (1e-3, 5e-4):
        fmu, paths = build(fmu_dir, tmp_path, "pid", step=h, sensing="exact")
        sc = Scenario(trajectory="0.4pi", stop=3.0, step=h, input_derivatives=False, sensing="exact")
        got = container.simulate(fmu, sc)
        ref = run_closed_loop("pid", sc, overrides={"controller.Ts": h}, fmu_paths=paths).data
        diffs.append(float(np.max(np.abs(got["y"] - ref["y"]))))
    assert 1e-6 < diffs[0] < 2e-4
    assert 1.8 < diffs[0] / diffs[1] < 2.2, diffs


def test_bad_input_is_a_clear_error(fmu_dir, tmp_path):
    paths, model = loop_paths(fmu_dir, "l1")
    with pytest.raises(container.ContainerError, match="names no parameter"):
        container.build_container(paths[store.PLANT], paths[model], tmp_path, "l1", parameters={"plant.nope": 1})
    with pytest.raises(container.ContainerError, match="runs PIDController"):
        container.build_container(paths[store.PLANT], paths[model], tmp_path, "pid")
    with pytest.raises(container.ContainerError, match="not an FMI 2.0"):
        container.build_container(paths[store.PLANT], fmu_dir / "fmi3" / f"{model}.fmu", tmp_path, "l1")
    # the default L1, variant 6, needs bench sensing (as on the master), and the variant cannot be bound
    with pytest.raises(container.ContainerError, match="variant 6, needs bench sensing"):
        container.build_container(paths[store.PLANT], paths[model], tmp_path, "l1", sensing="exact")
    with pytest.raises(container.ContainerError, match="'controller.variant' is an Enumeration"):
        container.build_container(paths[store.PLANT], paths[model], tmp_path, "l1", parameters={"controller.variant": 4})
    with pytest.raises(container.CosimError, match="does not use K"):
        container.build_container(paths[store.PLANT], paths[model], tmp_path, "l1", parameters={"controller.K": 30.0})
    assert not list(tmp_path.glob("*.fmu"))


@pytest.mark.slow       # the command end to end: a container built, run and checked
def test_cli_writes_the_container(fmu_dir, tmp_path, capsys):
    assert cli.main(["container", "--out", str(tmp_path), "--fmu-dir", str(fmu_dir), "--no-build",
                     "--controller", "pid"]) == 0
    assert (tmp_path / "PIDPneumaticLoop.fmu").is_file()
    assert "wrote" in capsys.readouterr().out
    # --sensing reaches the container: the PID in exact sensing; the L1 (variant 6) refused in one line
    assert cli.main(["container", "--out", str(tmp_path / "exact"), "--fmu-dir", str(fmu_dir), "--no-build",
                     "--controller", "pid", "--sensing", "exact"]) == 0
    from fmpy import read_model_description
    starts = {v.name: v.start for v in read_model_description(str(tmp_path / "exact" / "PIDPneumaticLoop.fmu")).modelVariables}
    assert int(starts["controller.sensing"]) == 0 and "plant.y_resolution" not in starts
    assert cli.main(["container", "--out", str(tmp_path / "l1"), "--fmu-dir", str(fmu_dir), "--no-build",
                     "--sensing", "exact"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "needs bench sensing" in err
    assert not (tmp_path / "l1").exists()
