"""Enumeration types declared in model.toml (the L1 variants): what the generator makes of the
declaration (the items in both descriptions, the C enum and dispatch table, the item check of the
FMI 2.0 layer) and the declarations it refuses."""
from __future__ import annotations

import shutil
import xml.etree.ElementTree as ET
import zipfile
from ctypes import c_int
from pathlib import Path

import pytest

from l1_pneumatic_cosim.fmu.build import FMU_SRC
from l1_pneumatic_cosim.fmu.c_tables import render_header, render_table
from l1_pneumatic_cosim.fmu.interface import InterfaceError, load_interface
from fmu_util import RawFMU, vr_array

L1_DIR = FMU_SRC / "L1FuzzyController"
OK, ERROR = 0, 3


@pytest.fixture(scope="module")
def iface():
    return load_interface(L1_DIR)


def test_the_fmi2_description_lists_the_items(iface, fmu_dir):
    root = ET.fromstring(zipfile.ZipFile(fmu_dir / "L1FuzzyController.fmu").read("modelDescription.xml"))
    simple = root.find("TypeDefinitions/SimpleType[@name='L1Variant']")
    items = [(i.get("name"), int(i.get("value")), i.get("description")) for i in simple.find("Enumeration")]
    assert items == [(i.name, i.value, i.description) for i in iface.enumeration_of("variant").items]
    variant = root.find("ModelVariables/ScalarVariable[@name='variant']/Enumeration")
    assert variant.get("declaredType") == "L1Variant" and variant.get("start") == "6"     # bench_adaptive


def test_the_header_has_the_enum_and_a_dispatch_table_per_item(iface):
    header = render_header(iface, "{token}")
    for item in iface.enumeration_of("variant").items:
        assert f"    L1Variant_{item.name} = {item.value}," in header
        assert f"[L1Variant_{item.name}] = f##_{item.name}" in header
    assert "#define L1Variant_COUNT 7" in header
    table = render_table(iface)
    assert '{5, "gain_adaptive"}' in table and '{6, "bench_adaptive"}' in table
    assert "&FMU_ENUMERATION_L1Variant}" in table


def test_fmi2_sets_the_enumeration_as_integer_and_only_to_an_item(fmu_dir):
    f = RawFMU(fmu_dir / "L1FuzzyController.fmu")
    c = f.instantiate()
    vr = vr_array([f.vr["variant"]])
    out = (c_int * 1)()
    assert f.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == OK and f.fmi2EnterInitializationMode(c) == OK
    assert f.fmi2SetInteger(c, vr, 1, (c_int * 1)(7)) == ERROR
    message = f.messages()[-1]
    assert "variant = 7 is not an item of L1Variant" in message and "0 paper_literal" in message
    assert f.fmi2GetInteger(c, vr, 1, out) == OK and out[0] == 6          # refused: the default is left
    assert f.fmi2SetInteger(c, vr, 1, (c_int * 1)(4)) == OK
    assert f.fmi2GetInteger(c, vr, 1, out) == OK and out[0] == 4
    assert f.fmi2ExitInitializationMode(c) == OK
    f.free_instance(c)


def _model_copy(tmp_path: Path, edit) -> Path:
    folder = tmp_path / "fmu_src" / "L1FuzzyController"
    folder.parent.mkdir(parents=True)
    shutil.copy(FMU_SRC / "units.toml", folder.parent / "units.toml")
    shutil.copytree(L1_DIR, folder)
    toml = folder / "model.toml"
    toml.write_text(edit(toml.read_text()))
    return folder


@pytest.mark.parametrize("edit,message", [
    (lambda t: t.replace('value = 2, label', 'value = 7, label'), "needs an identifier name, value 2"),
    (lambda t: t.replace('name = "linear",', 'name = "two words",'), "needs an identifier name"),
    (lambda t: t.replace('uses = ["K_pc", "z_D", "w_beta", "Omega_0"]', 'uses = ["K_pc", "z_D", "w_beta", "Omega_00"]'),
     "uses 'Omega_00', which is no parameter or group"),
    (lambda t: t.replace('type = "L1Variant", start = 6', 'type = "L1Variant", start = 7'), "is not an item"),
    (lambda t: t.replace('type = "L1Variant", start = 6', 'type = "L1Variants", start = 6'), "unknown type"),
    (lambda t: t.replace('instead = { K = "K_pc" } },\n  { name = "gain_adaptive"',
                         'instead = { K = "Gamma" } },\n  { name = "gain_adaptive"'), "must map an ignored"),
    (lambda t: t.replace("also_used_when = { sensing = 1,", "also_used_when = { sensor = 1,"), "not a parameter"),
])
def test_bad_declarations_are_refused(tmp_path, edit, message):
    folder = _model_copy(tmp_path, edit)
    with pytest.raises(InterfaceError, match=message):
        load_interface(folder)


def test_ignored_parameters_follow_the_chosen_item(iface):
    v5 = iface.ignored_parameters({"variant": 5})
    assert v5["Gamma"][1].name == "gain_adaptive" and dict(v5["Gamma"][1].instead)["Gamma"] == "Omega_rate"
    assert "Omega_rate" in iface.ignored_parameters({"variant": 3}) and "Omega_rate" not in v5
    assert iface.ignored_parameters({"variant": "linear"}) == iface.ignored_parameters({"variant": 4})
    v6 = iface.ignored_parameters({"variant": 6})
    assert v6["Gamma"][1].name == "bench_adaptive" and dict(v6["Gamma"][1].instead)["Gamma"] == "k_vel"
    assert "k_vel" in v5 and "k_vel" not in v6 and "Omega_rate" in v6
    assert iface.ignored_parameters({"variant": "bench_adaptive"}) == iface.ignored_parameters({})   # the default
