"""The FMI cross-check files (cosim/exchange/crosscheck.py): the layout and CSV rules of the
modelica/fmi-cross-check repository, and each FMU re-simulated with fmpy from its _in.csv
reproducing its _ref.csv; for the FMI 2.0 tree and the FMI 3.0 one."""
from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.util import read_csv

from l1_pneumatic_cosim.exchange import crosscheck as cc
from l1_pneumatic_cosim.fmu.build import version_dir
from l1_pneumatic_cosim.loop import Scenario, closed_loop, controller_spec

MODELS = (cc.PLANT, cc.L1, cc.PID)
VERSIONS = (2, 3)
#: FMI version -> the tree's (FMI_Version, Platform) folders
TREES = {2: ("2.0", "linux64"), 3: ("3.0", "x86_64-linux")}
NUMBER = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")
CASES = [(v, m) for v in VERSIONS for m in MODELS]


def _paths(fmu_dir, fmi_version):
    return {m: version_dir(fmu_dir, fmi_version) / f"{m}.fmu" for m in MODELS}


@pytest.fixture(scope="module")
def fmu_paths(fmu_dir):
    return _paths(fmu_dir, 2)


@pytest.fixture(scope="module")
def out(fmu_dir, tmp_path_factory):
    """Both trees in one folder, as `cosim crosscheck --out DIR` writes them."""
    root = tmp_path_factory.mktemp("crosscheck")
    for fmi_version in VERSIONS:
        summaries = cc.write_crosscheck(root, _paths(fmu_dir, fmi_version), log=lambda m: None,
                                        fmi_version=fmi_version)
        assert [s["passed"] for s in summaries] == [True, True, True], summaries
        assert {s["fmi_version"] for s in summaries} == {TREES[fmi_version][0]}
    return root


def _files(out, model, fmi_version=2):
    folder = cc.model_folder(out, model, fmi_version)
    return {kind: folder / f"{model}{kind}" for kind in (".fmu", "_in.csv", "_ref.csv", "_ref.opt")}


@pytest.mark.slow       # over a second: uses `out`, the cross-check export run end to end (4.4 s)
@pytest.mark.parametrize("fmi_version, model", CASES)
def test_layout(out, fmi_version, model):
    version, platform = TREES[fmi_version]
    folder = cc.model_folder(out, model, fmi_version)
    assert folder.relative_to(out).parts[:5] == ("fmus", version, "cs", platform, "l1-pneumatic-cosim")
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        [f"{model}.fmu", f"{model}_in.csv", f"{model}_ref.csv", f"{model}_ref.opt", "ReadMe.md"])
    assert read_model_description(str(folder / f"{model}.fmu")).fmiVersion == version
    assert f"FMI {version} co-simulation, {platform}" in (folder / "ReadMe.md").read_text()
    res = cc.result_folder(out, model, fmi_version)
    assert res.relative_to(out).parts[:5] == ("results", version, "cs", platform, "FMPy")
    assert (res / "passed").is_file() and not (res / "failed").exists()


@pytest.mark.slow       # over a second: uses `out`, the cross-check export run end to end (4.4 s)
@pytest.mark.parametrize("fmi_version, model", CASES)
def test_csv_rules(out, fmi_version, model, fmu_dir):
    md = read_model_description(str(_paths(fmu_dir, fmi_version)[model]))
    variables = {v.name for v in md.modelVariables}
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    files = _files(out, model, fmi_version)
    for kind in ("_in.csv", "_ref.csv"):
        path = files[kind]
        assert path.stat().st_size <= 1_000_000, f"{path.name}: the rules cap a CSV at 1 MB"
        lines = path.read_text().splitlines()
        header = lines[0].split(",")
        assert all(h.startswith('"') and h.endswith('"') for h in header), "names must be quoted"
        names = [h.strip('"') for h in header]
        assert names[0] == "time"
        assert set(names[1:]) <= variables, "only variables of the modelDescription"
        if kind == "_in.csv":
            assert names[1:] == inputs, "every input, in modelDescription order"
        for line in lines[1:]:
            cells = line.split(",")
            assert len(cells) == len(names) and all(NUMBER.match(c) for c in cells), line
        t = read_csv(str(path))["time"]
        assert t[0] == 0.0 and np.all(np.diff(t) > 0)


@pytest.mark.slow       # over a second: uses `out`, the cross-check export run end to end (4.4 s)
@pytest.mark.parametrize("fmi_version, model", CASES)
def test_opt_and_reference_span(out, fmi_version, model):
    files = _files(out, model, fmi_version)
    opt = cc.read_opt(files["_ref.opt"])
    assert opt == {"StartTime": 0.0, "StopTime": cc.STOP, "StepSize": 1e-3, "RelTol": 1e-8}
    ref = read_csv(str(files["_ref.csv"]))
    inputs = read_csv(str(files["_in.csv"]))
    for data in (ref, inputs):
        assert data["time"][0] == opt["StartTime"]
        assert data["time"][-1] == pytest.approx(opt["StopTime"], abs=1e-12)
    assert len(ref) == round((opt["StopTime"] - opt["StartTime"]) / opt["StepSize"]) + 1


@pytest.mark.slow       # over a second: uses `out`, the cross-check export run end to end (4.4 s)
@pytest.mark.parametrize("fmi_version, model", CASES)
def test_fmpy_resimulation_reproduces_the_reference(out, fmi_version, model):
    """What an importer does: the FMU, its _in.csv and _ref.opt -> a result that matches _ref.csv."""
    files = _files(out, model, fmi_version)
    opt = cc.read_opt(files["_ref.opt"])
    ref = read_csv(str(files["_ref.csv"]))
    names = [n for n in ref.dtype.names if n != "time"]
    result = simulate_fmu(str(files[".fmu"]), start_time=opt["StartTime"], stop_time=opt["StopTime"],
                          output_interval=opt["StepSize"], relative_tolerance=opt["RelTol"],
                          input=read_csv(str(files["_in.csv"])), output=names)
    assert len(result) == len(ref)
    np.testing.assert_allclose(result["time"], ref["time"], rtol=0, atol=1e-12)
    # the same FMU with the same inputs: the same doubles (the CSV holds repr()-exact numbers)
    for name in names:
        np.testing.assert_array_equal(result[name], ref[name], err_msg=name)


@pytest.mark.slow       # over a second: uses `out`, the cross-check export run end to end (4.4 s)
def test_inputs_are_the_closed_loop_and_the_replay_follows_it(out, fmu_paths):
    """The open-loop replay of the recorded inputs retraces the closed loop for the outputs
    without direct feedthrough (fmpy's steps (k+1) h - k h and its interpolation differ from the
    loop's in the last bits only). The replay runs each FMU at its defaults, so each loop is in
    the sensing of its model's defaults: the L1 and PID loops in bench sensing (both controllers'
    default), the plant's inputs from a PID loop in exact sensing (no sensors, as the plant's defaults)."""
    def loop(recorded_for, key, controller, sensing):
        sc = Scenario(trajectory="0.4pi", stop=cc.STOP, input_derivatives=False, sensing=sensing)
        assert cc.loop_scenario(fmu_paths[recorded_for]) == replace(cc.SCENARIO, sensing=sensing)
        return closed_loop(controller_spec(key), sc, fmu_paths[cc.PLANT], fmu_paths[controller]).run()
    l1_loop = loop(cc.L1, "l1", cc.L1, "bench")
    pid_bench = loop(cc.PID, "pid", cc.PID, "bench")
    pid_loop = loop(cc.PLANT, "pid", cc.PID, "exact")                 # the plant's inputs
    for bench in (l1_loop, pid_bench):
        assert np.any(bench["plant.y"] != bench["plant.y_true"])      # the bench's y: 1 um steps
    l1_in = read_csv(str(_files(out, cc.L1)["_in.csv"]))
    for name in ("y_ref", "y_ref_ddd", "y", "a", "p_N"):
        src = name if name.startswith("y_ref") else f"plant.{name}"
        np.testing.assert_array_equal(l1_in[name], l1_loop[src])
    pid_in = read_csv(str(_files(out, cc.PID)["_in.csv"]))
    for name in ("y_ref", "y_ref_d", "y", "v"):
        np.testing.assert_array_equal(pid_in[name], pid_bench[name if name.startswith("y_ref") else f"plant.{name}"])
    pid_ref = read_csv(str(_files(out, cc.PID)["_ref.csv"]))
    assert np.max(np.abs(pid_ref["I"] - pid_bench["controller.I"])) < 1e-12
    plant_in = read_csv(str(_files(out, cc.PLANT)["_in.csv"]))
    np.testing.assert_array_equal(plant_in["u"], pid_loop["controller.u"])
    np.testing.assert_array_equal(plant_in["F_ext"], pid_loop["F_ext"])

    l1_ref = read_csv(str(_files(out, cc.L1)["_ref.csv"]))
    assert np.max(np.abs(l1_ref["u"] - l1_loop["controller.u"])) < 1e-8
    plant_ref = read_csv(str(_files(out, cc.PLANT)["_ref.csv"]))
    for name, scale in (("y", 0.05), ("v", 0.1), ("p_P", 7e5), ("p_N", 7e5)):
        assert np.max(np.abs(plant_ref[name] - pid_loop[f"plant.{name}"])) < 1e-12 * scale, name


@pytest.mark.slow       # over a second: uses `out`, the cross-check export run end to end (4.4 s)
@pytest.mark.parametrize("model", MODELS)
def test_the_fmi3_tree_holds_the_fmi2_signals(out, model):
    """The FMI 3.0 FMUs are the same C model: their loops record the same inputs and fmpy's
    replay gives the same references, byte for byte (the FMI 3.0 tree is not a copy: its
    inputs come from the FMI 3.0 loops and its references from the FMI 3.0 FMUs)."""
    two, three = _files(out, model, 2), _files(out, model, 3)
    for kind in ("_in.csv", "_ref.csv", "_ref.opt"):
        assert three[kind].read_bytes() == two[kind].read_bytes(), kind
    assert three[".fmu"].read_bytes() != two[".fmu"].read_bytes()


@pytest.mark.slow       # over a second: uses `out`, the cross-check export run end to end (4.4 s)
@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_fmpy_cross_check_validators_accept_the_files(out, fmi_version):
    """fmpy's own validators of a vendor repository: the exporter's FMU folders
    (validate_test_fmu: the FMU's fmiVersion against the path's, the CSV names against its
    variables) and the importer's result folders, whose <Model>_out.csv it compares with
    _ref.csv (validate_cross_check_result)."""
    from fmpy.cross_check.validate_vendor_repo import validate_cross_check_result, validate_test_fmu
    for model in MODELS:
        assert validate_test_fmu(str(cc.model_folder(out, model, fmi_version))) == [], model
        result_dir = cc.result_folder(out, model, fmi_version)
        assert (result_dir / f"{model}_out.csv").is_file()
        assert validate_cross_check_result(str(result_dir)) == [], model


@pytest.mark.slow       # over a second: uses `out`, the cross-check export run end to end (4.4 s)
def test_fmpy_validator_rejects_an_fmu_in_the_wrong_tree(out, tmp_path):
    """The validators are not blind to the version: the FMI 2.0 FMU filed under 3.0 fails."""
    import shutil
    from fmpy.cross_check.validate_vendor_repo import validate_test_fmu
    wrong = tmp_path / cc.model_folder(out, cc.PLANT, 3).relative_to(out)
    shutil.copytree(cc.model_folder(out, cc.PLANT, 3), wrong)
    shutil.copy2(_files(out, cc.PLANT, 2)[".fmu"], wrong / f"{cc.PLANT}.fmu")
    problems = validate_test_fmu(str(wrong))
    assert len(problems) == 1 and "is not an FMI 3.0 FMU" in problems[0]


def test_write_crosscheck_refuses_fmus_of_the_other_version(fmu_dir, tmp_path):
    with pytest.raises(cc.CrossCheckError, match="not FMI 3.0"):
        cc.write_crosscheck(tmp_path, _paths(fmu_dir, 2), log=lambda m: None, fmi_version=3)
    with pytest.raises(cc.CrossCheckError, match="FMI version 4"):
        cc.model_folder(tmp_path, cc.PLANT, 4)
    assert not any(tmp_path.iterdir()), "nothing written"


@pytest.mark.slow       # over a second: an end-to-end run
def test_cli(fmu_dir, tmp_path):
    import json
    from l1_pneumatic_cosim.cli import main
    assert main(["crosscheck", "--out", str(tmp_path), "--fmu-dir", str(fmu_dir), "--no-build"]) == 0
    summary = json.loads((tmp_path / "crosscheck-summary.json").read_text())
    assert [(s["fmi_version"], s["model"]) for s in summary] == [(TREES[v][0], m) for v, m in CASES]
    for fmi_version, model in CASES:
        assert (cc.result_folder(tmp_path, model, fmi_version) / "passed").is_file()


@pytest.mark.slow       # over a second: an end-to-end run
def test_cli_one_version(fmu_dir, tmp_path):
    from l1_pneumatic_cosim.cli import main
    assert main(["crosscheck", "--out", str(tmp_path), "--fmi", "3", "--fmu-dir", str(fmu_dir), "--no-build"]) == 0
    assert sorted(p.name for p in (tmp_path / "fmus").iterdir()) == ["3.0"]
    assert sorted(p.name for p in (tmp_path / "results").iterdir()) == ["3.0"]
