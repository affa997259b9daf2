"""Where OMSimulator comes from (the pip package when importable, else the vendored build) and
the FMI 3.0 limit measured with it: v3.0.0 refuses the FMI 3.0 PIDController with "erroneous
dependencies detected in modelDescription.xml", reading FMI 3.0's `dependencies` (value
references) as FMI 2.0's (1-based indices into ModelVariables): the PID's u lists the value
references 0 1 2 3 of its inputs, and "index 0" does not exist in FMI 2.0's numbering.
The FMI 3.0 Model Exchange limit is in tests/test_omsimulator_interfaces.py.
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from l1_pneumatic_cosim.fmu import store
from l1_pneumatic_cosim.tools import omsimulator


# --- which OMSimulator runs: the pip package when importable, else the vendored build ----------
# (`pip install omsimulator` cannot work on these machines, its build downloads binaries: the pip
# side is proven with a stand-in package of the pip layout, OMSimulator/capi.py with a Capi
# object and libOMSimulator.so beside it; the vendored side with a stand-in cached build.)

STAND_IN_CAPI = """
import os, types
_so = os.path.join(os.path.dirname(os.path.abspath(__file__)), "libOMSimulator.so")
class _Capi:
    obj = types.SimpleNamespace(_name=_so, oms_importFile=types.SimpleNamespace(),
                                oms_setSolver=types.SimpleNamespace())
    def getVersion(self):
        return "{version}"
Capi = _Capi()
"""


def _stand_in(root: Path, version: str, pip: bool) -> Path:
    package = root / "OMSimulator"
    package.mkdir(parents=True)
    files = {"__init__.py": "", "capi.py": STAND_IN_CAPI.format(version=version), "libOMSimulator.so": ""}
    for name, text in files.items():
        (package / name).write_text(text)
    if pip:     # what pip leaves beside the package: the distribution's metadata
        info = root / "omsimulator-3.0.0.dist-info"
        info.mkdir()
        (info / "METADATA").write_text("Metadata-Version: 2.1\nName: OMSimulator\nVersion: 3.0.0\n")
        (info / "RECORD").write_text("".join(f"OMSimulator/{n},,\n" for n in files))
    return root


@pytest.fixture
def stand_ins(tmp_path, monkeypatch):
    """A pip-layout package (not yet on sys.path) and a cached vendored build (the cache of
    $COSIM_OMSIMULATOR_DIR), with no real OMSimulator importable or loaded meanwhile."""
    import importlib
    real = omsimulator.find_installation()
    monkeypatch.setattr(sys, "path", [p for p in sys.path if not (real and Path(p) == real)])
    for name in [m for m in sys.modules if m.split(".")[0] == "OMSimulator"]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setattr(omsimulator, "_capi", None)
    monkeypatch.setattr(omsimulator, "loaded_from", None)
    pip = _stand_in(tmp_path / "site-packages", "pip-stand-in", pip=True)
    cache = tmp_path / "oms-cache"
    _stand_in(cache / "python", "vendored-stand-in", pip=False)
    (cache / "python" / omsimulator.INFO_FILE).write_text("{}")
    monkeypatch.setenv(omsimulator.CACHE_ENV_VAR, str(cache))
    importlib.invalidate_caches()
    yield pip, cache
    for name in [m for m in sys.modules if m.split(".")[0] == "OMSimulator"]:
        del sys.modules[name]       # the stand-ins; monkeypatch then restores what was there


def test_load_capi_takes_the_pip_package_over_the_vendored_build(stand_ins, monkeypatch):
    pip, cache = stand_ins
    monkeypatch.syspath_prepend(str(pip))
    assert omsimulator.source() == ("pypi", pip)
    assert omsimulator.version() == "pip-stand-in"
    assert omsimulator.loaded_from == ("pypi", pip)


def test_load_capi_falls_back_to_the_vendored_build_or_says_what_to_do(stand_ins, monkeypatch, tmp_path):
    _, cache = stand_ins
    assert omsimulator.source() == ("vendored", cache / "python")
    assert omsimulator.version() == "vendored-stand-in"
    assert omsimulator.loaded_from == ("vendored", cache / "python")
    # load_capi put the build on sys.path: importable now, it is still not "the pip package"
    assert omsimulator.pypi_package() is None and omsimulator.source()[0] == "vendored"
    monkeypatch.setattr(omsimulator, "_capi", None)
    assert omsimulator.source(tmp_path / "no-build") is None
    with pytest.raises(omsimulator.OMSimulatorError, match="omsimulator-build"):
        omsimulator.load_capi(tmp_path / "no-build")


def test_bench_runs_the_pip_package_when_importable(stand_ins, monkeypatch, fmu_dir, tmp_path):
    from l1_pneumatic_cosim.loop import Scenario
    from l1_pneumatic_cosim.tools import bench_loops
    pip, _ = stand_ins
    monkeypatch.syspath_prepend(str(pip))
    monkeypatch.setenv(omsimulator.CACHE_ENV_VAR, str(tmp_path / "empty-cache"))   # no vendored build needed
    loop = bench_loops.OMSimulatorLoop(fmu_dir, Scenario(stop=0.01), tmp_path, build=False, log=lambda m: None)
    assert loop.skipped is None and (loop.version, loop.source) == ("pip-stand-in", "pypi")


def test_bench_falls_back_to_the_vendored_build_or_says_why(stand_ins, monkeypatch, fmu_dir, tmp_path):
    from l1_pneumatic_cosim.loop import Scenario
    from l1_pneumatic_cosim.tools import bench_loops
    loop = bench_loops.OMSimulatorLoop(fmu_dir, Scenario(stop=0.01), tmp_path / "a", build=False, log=lambda m: None)
    assert loop.skipped is None and (loop.version, loop.source) == ("vendored-stand-in", "vendored")
    monkeypatch.setattr(omsimulator, "_capi", None)
    monkeypatch.setenv(omsimulator.CACHE_ENV_VAR, str(tmp_path / "empty-cache"))
    loop = bench_loops.OMSimulatorLoop(fmu_dir, Scenario(stop=0.01), tmp_path / "b", build=False, log=lambda m: None)
    assert "not pip-installed and no build" in loop.skipped and loop.source is None


def test_the_pid_fmi3_dependencies_are_value_references(fmu_dir):
    """The project's side of the limit: FMI 3.0 dependencies name the inputs' value references."""
    md = read_model_description(str(fmu_dir / "fmi3" / f"{store.PID}.fmu"))
    (u,) = [o for o in md.outputs if o.variable.name == "u"]
    inputs = {v.name for v in md.modelVariables if v.causality == "input"}
    assert {d.name for d in u.dependencies} == inputs
    assert min(d.valueReference for d in u.dependencies) == 0       # what an FMI 2.0 reader calls "index 0"


@pytest.mark.slow
@pytest.mark.skipif(omsimulator.source() is None, reason="no OMSimulator: pip install omsimulator, or "
                    "`python -m l1_pneumatic_cosim omsimulator-build` from its source tarball")
def test_omsimulator_misreads_the_fmi3_pid_dependencies(fmu_dir):
    """Fails once an OMSimulator reads FMI 3.0 dependencies right: then update the README."""
    capi = omsimulator.load_capi()
    with tempfile.TemporaryDirectory() as tmp:
        session = omsimulator._Session(capi, Path(tmp))
        with session:
            session.check(capi.newModel("m"), "oms_newModel")
            session.model = "m"
            session.check(capi.addSystem("m.root", 1), "oms_addSystem")        # oms_system_wc
            status = capi.addSubModel("m.root.pid", str(fmu_dir / "fmi3" / f"{store.PID}.fmu"))
        assert getattr(status, "value", status) == 3, session.messages       # oms_status_error
        assert any("erroneous dependencies detected" in m for m in session.messages), session.messages
        assert any("index 0" in m for m in session.messages), session.messages


def test_ssp_fmi3_packages_the_fmi3_pair_and_validates(fmu_dir, tmp_path):
    import zipfile
    from l1_pneumatic_cosim import cli
    from l1_pneumatic_cosim.exchange import ssp
    from fmpy.ssp.ssd import read_ssd
    assert cli.main(["ssp", "--fmi", "3", "--out", str(tmp_path), "--fmu-dir", str(fmu_dir), "--no-build"]) == 0
    path = tmp_path / f"{ssp.SSP_NAME}.ssp"
    with zipfile.ZipFile(path) as zf:
        ssp.validate_ssd(zf.read("SystemStructure.ssd"))
        for model in ssp.COMPONENTS.values():
            assert zf.read(f"resources/{model}.fmu") == (fmu_dir / "fmi3" / f"{model}.fmu").read_bytes()
    assert {e.name for e in read_ssd(str(path)).system.elements} == set(ssp.COMPONENTS)
    with tempfile.TemporaryDirectory() as tmp:
        fmu = Path(tmp) / "plant.fmu"
        fmu.write_bytes(zipfile.ZipFile(path).read(f"resources/{store.PLANT}.fmu"))
        assert read_model_description(str(fmu)).fmiVersion == "3.0"


@pytest.mark.slow
@pytest.mark.skipif(omsimulator.source() is None, reason="no OMSimulator")
def test_omsimulator_imports_and_runs_the_fmi3_ssp(fmu_dir, tmp_path):
    """`cosim ssp --fmi 3` as a user gets it: OMSimulator imports it without a warning and runs
    it, bit for bit as the FMI 2.0 package (the same C model; tests/test_omsimulator_interfaces.py
    checks the FMI 3.0 run against an fmpy FMU3Slave loop)."""
    import numpy as np
    from l1_pneumatic_cosim import cli
    from l1_pneumatic_cosim.exchange import ssp
    for version in ("2", "3"):
        assert cli.main(["ssp", "--fmi", version, "--out", str(tmp_path / version), "--fmu-dir", str(fmu_dir),
                         "--no-build"]) == 0
    three, two = (tmp_path / v / f"{ssp.SSP_NAME}.ssp" for v in ("3", "2"))
    assert omsimulator.import_messages(three) == []
    messages: list[str] = []
    result = omsimulator.simulate_closed_loop(three, stop=0.5, messages=messages)
    assert messages == [] and len(result) == 501 and np.ptp(result["plant.y"]) > 1e-3
    reference = omsimulator.simulate_closed_loop(two, stop=0.5)
    for name in omsimulator.DEFAULT_RECORD:
        np.testing.assert_array_equal(result[name], reference[name], err_msg=name)
