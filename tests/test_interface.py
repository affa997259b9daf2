"""The one source of truth: model.toml -> modelDescription.xml, variables.h, variables.c."""
from __future__ import annotations

import re
import shutil
import xml.etree.ElementTree as ET

import pytest

from cosim import build
from cosim.interface import (InterfaceError, Variable, interface_guid, load_interface, render_header,
                             render_model_description, render_table)

MODELS = build.model_names()


@pytest.fixture(params=MODELS)
def iface(request):
    return load_interface(build.FMU_SRC / request.param)


def test_guid_changes_when_a_variable_is_added(iface):
    before = interface_guid(iface)
    assert interface_guid(load_interface(iface.folder)) == before  # deterministic
    iface.variables.append(Variable(name="extra", vr=len(iface.variables), causality="local",
                                    variability="continuous", initial="calculated"))
    assert interface_guid(iface) != before


def test_guid_ignores_the_generation_date(iface):
    guid = interface_guid(iface)
    a = render_model_description(iface, guid, "2020-01-01T00:00:00Z")
    b = render_model_description(iface, guid, "2030-06-30T12:00:00Z")
    assert a != b and interface_guid(iface) == guid


def test_header_table_and_description_agree(iface):
    guid = interface_guid(iface)
    root = ET.fromstring(render_model_description(iface, guid, "2020-01-01T00:00:00Z"))
    xml_refs = {sv.get("name"): int(sv.get("valueReference")) for sv in root.iter("ScalarVariable")}
    header = render_header(iface, guid)
    header_refs = {m[1]: int(m[2]) for m in re.finditer(r"#define VR_(\w+) (\d+)", header)}
    assert header_refs == xml_refs
    assert f'#define MODEL_GUID "{guid}"' in header and root.get("guid") == guid
    rows = re.findall(r'\{"(\w+)", FMU_(\w+),', render_table(iface))
    assert [name for name, _ in rows] == sorted(xml_refs, key=xml_refs.get)


def _broken_copy(tmp_path, model, old, new):
    dst = tmp_path / "fmu_src"
    shutil.copytree(build.FMU_SRC, dst)
    toml = dst / model / "model.toml"
    text = toml.read_text()
    assert old in text
    toml.write_text(text.replace(old, new, 1))
    return dst / model


@pytest.mark.parametrize("old, new, message", [
    ('depends = ["F_ext"], ', "", "must state its direct feedthrough"),
    ('start = 17.0,', "", "needs a start value"),
    ('depends = ["F_ext"]', 'depends = ["M"]', "not an input"),
    ('causality = "output", type = "Position",     depends = []', 'causality = "outlet", type = "Position"', "causality"),
])
def test_an_illegal_table_is_refused(tmp_path, old, new, message):
    with pytest.raises(InterfaceError, match=message):
        load_interface(_broken_copy(tmp_path, "PneumaticActuator", old, new))


def test_a_stale_header_beside_the_sources_is_never_used(tmp_path):
    """`cosim build` leaves a copy of variables.h in the model folder for editors; the FMU's
    sources/ must always get the freshly generated one."""
    model_dir = _broken_copy(tmp_path, "PIDController", 'start = 250.0', 'start = 250.0')
    (model_dir / "variables.h").write_text("#error stale copy\n")
    guid, _ = build.write_sources(model_dir, tmp_path / "sources")
    assert (tmp_path / "sources" / "variables.h").read_text() == render_header(load_interface(model_dir), guid)
