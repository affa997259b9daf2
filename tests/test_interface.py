"""The one source of truth: model.toml -> modelDescription.xml, variables.h, variables.c."""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import warnings
import xml.etree.ElementTree as ET

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

import pytest
from fmpy import read_model_description

from l1_pneumatic_cosim import compiler
from l1_pneumatic_cosim.fmu import build
from l1_pneumatic_cosim.fmu.c_tables import render_header, render_table
from l1_pneumatic_cosim.fmu.description2 import interface_guid, render_model_description
from l1_pneumatic_cosim.fmu.interface import InterfaceError, Variable, load_interface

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
    assert (tmp_path / "sources" / "variables.h").read_text() == render_header(load_interface(model_dir), guid, 2,
                                                                                 build.state_layout(model_dir))


# --- sizes for the C code ---------------------------------------------------------------------

def _declared_counts(model_dir) -> dict[str, int]:
    """The `count = N` entries, read from model.toml directly."""
    raw = tomllib.loads((model_dir / "model.toml").read_text())
    return {e["name"]: e["count"] for e in raw["variables"] if "count" in e}


def test_header_defines_the_size_of_every_counted_entry(iface):
    counts = _declared_counts(iface.folder)
    header = render_header(iface, interface_guid(iface))
    assert dict((m[1], int(m[2])) for m in re.finditer(r"#define COUNT_(\w+) (\d+)", header)) == counts
    refs = {m[1]: int(m[2]) for m in re.finditer(r"#define VR_(\w+) (\d+)", header)}
    for name, n in counts.items():  # name_1 .. name_N, consecutive, and nothing beyond
        assert [refs[f"{name}_{i}"] for i in range(1, n + 1)] == list(range(refs[f"{name}_1"], refs[f"{name}_1"] + n))
        assert f"{name}_{n + 1}" not in refs


def test_the_l1_rule_count_comes_from_model_toml():
    assert _declared_counts(build.FMU_SRC / "L1FuzzyController") == {"theta": 27}
    model_h = (build.FMU_SRC / "L1FuzzyController" / "model.h").read_text()
    assert re.search(r"#define N_RULES COUNT_theta\b", model_h) and not re.search(r"#define N_RULES \d", model_h)


def _compile_state_size_probe(sources, tmp_path) -> int:
    """sizeof ModelState.theta / sizeof double, compiled against the generated variables.h."""
    probe = tmp_path / "probe.c"
    probe.write_text('#include <stdio.h>\n#include "model.h"\n'
                     "int main(void) { ModelState s; printf(\"%d\\n\", (int)(sizeof s.theta / sizeof s.theta[0])); "
                     "return 0; }\n")
    exe = tmp_path / "probe"
    assert compiler.compile_c([probe], exe, extra=["-Werror", f"-I{sources}"]) == ""
    return int(subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout)


@pytest.mark.skipif(compiler.find_compiler() is None, reason="no C compiler")
def test_a_changed_count_resizes_the_c_state_and_the_fuzzy_basis_refuses_it(tmp_path):
    """The C array follows model.toml; the 3 x 3 x 3 fuzzy basis then stops the build."""
    model_dir = _broken_copy(tmp_path, "L1FuzzyController", "count = 27", "count = 26")
    sources = tmp_path / "sources"
    build.write_sources(model_dir, sources)
    assert _compile_state_size_probe(sources, tmp_path) == 26
    with pytest.raises(compiler.CompileError, match="n_rules_is_3_cubed"):
        compiler.compile_c([sources / "all.c"], tmp_path / "all.o", extra=["-c", f"-I{sources}"])


@pytest.mark.parametrize("count", ["0", "2.5", '"27"'])
def test_a_count_that_is_not_a_positive_integer_is_refused(tmp_path, count):
    with pytest.raises(InterfaceError, match="count"):
        load_interface(_broken_copy(tmp_path, "L1FuzzyController", "count = 27", f"count = {count}"))


# --- modelDescription.xml -----------------------------------------------------------------------

def test_description_is_pretty_printed_and_schema_valid(iface, tmp_path):
    text = render_model_description(iface, interface_guid(iface), "2020-01-01T00:00:00Z")
    lines = text.splitlines()
    assert lines[0] == '<?xml version="1.0" encoding="UTF-8"?>' and lines[1].startswith("<fmiModelDescription ")
    depth = {ln.strip(): (len(ln) - len(ln.lstrip())) // 2 for ln in lines}   # two spaces per level
    assert depth["<ModelVariables>"] == 1 and depth["</ModelStructure>"] == 1 and depth["<Outputs>"] == 2
    (tmp_path / "modelDescription.xml").write_text(text)
    md = read_model_description(str(tmp_path / "modelDescription.xml"), validate=True)   # fmpy: schema + rules
    assert [v.name for v in md.modelVariables] == [v.name for v in iface.variables]


def test_a_model_without_units_gets_no_empty_definitions(iface, tmp_path):
    """The schema wants at least one Unit / SimpleType inside those elements: leave them out."""
    for v in iface.variables:
        v.declared_type = v.unit = None
        if v.vtype == "Enumeration":        # without its declared type an enumeration is an Integer
            v.vtype = "Integer"
    text = render_model_description(iface, "{00000000-0000-0000-0000-000000000000}", "2020-01-01T00:00:00Z")
    assert "UnitDefinitions" not in text and "TypeDefinitions" not in text
    (tmp_path / "modelDescription.xml").write_text(text)
    read_model_description(str(tmp_path / "modelDescription.xml"), validate=True)


# --- the shared layers and the build's messages ---------------------------------------------------

def test_the_common_layer_is_shipped_compiled_and_tracked(tmp_path):
    model_dir = build.FMU_SRC / "PneumaticActuator"
    build.write_sources(model_dir, tmp_path)
    for f in build.hand_written_c(build.COMMON_DIR):
        assert (tmp_path / f.name).read_bytes() == f.read_bytes()
        assert f in build.source_files(model_dir)                 # staleness
    assert '#line 1 "integrator.c"' in (tmp_path / "all.c").read_text()


def test_the_inputs_digest_follows_every_source_and_the_compiler(tmp_path, monkeypatch):
    """The digest that names the tests' cached build (tests/conftest.py) changes with any file an
    FMU is made from and with the compiler, and with nothing else."""
    extra = tmp_path / "model.c"
    extra.write_text("int x;\n")
    listed = build.source_files
    monkeypatch.setattr(build, "source_files", lambda *a: [*listed(*a), extra])
    first = build.inputs_digest()
    assert build.inputs_digest() == first
    extra.write_text("int x = 1;\n")
    changed = build.inputs_digest()
    assert changed != first
    monkeypatch.setattr(build.compiler, "compiler_id", lambda cc: "gcc (other) 99.1")
    assert build.inputs_digest() != changed


def test_an_fmu_is_stale_when_its_sources_change_whatever_their_dates(tmp_path, fmu_dir, monkeypatch):
    """Staleness goes by the digest of the sources an FMU was built from (build_fmu writes it
    beside the FMU), not by dates: a cache folder shared by two checkouts never serves one the
    other's FMU, and a source touched without a change rebuilds nothing. An FMU without that
    digest (copied in) is stale when older than its sources."""
    built = fmu_dir / "PIDController.fmu"
    assert build.digest_path(built).read_text().strip() == build.sources_digest("PIDController")
    fmu = tmp_path / "PIDController.fmu"
    shutil.copyfile(built, fmu)
    extra = tmp_path / "model.c"                           # a source of this FMU, from one checkout
    extra.write_text("int x;\n")
    listed = build.source_files
    monkeypatch.setattr(build, "source_files", lambda *a: [*listed(*a), extra])
    build.digest_path(fmu).write_text(build.sources_digest("PIDController") + "\n")    # as build_fmu does
    assert not build.is_stale(fmu, "PIDController")
    past = fmu.stat().st_mtime - 1000
    extra.write_text("int x = 1;\n")                     # another checkout's source, dated before the FMU
    os.utime(extra, (past, past))
    assert build.is_stale(fmu, "PIDController")
    extra.write_text("int x;\n")                          # back to what it was built from, dated after it
    os.utime(extra, (past + 2000, past + 2000))
    assert not build.is_stale(fmu, "PIDController")
    assert build.is_stale(fmu, "PIDController", fmi_version=3)     # the digest is per FMI version
    build.digest_path(fmu).write_bytes(b"\xff\xfe not a digest")   # damaged: not what it was built from
    assert build.is_stale(fmu, "PIDController")
    build.digest_path(fmu).unlink()                        # copied in: its date against the sources'
    assert build.is_stale(fmu, "PIDController")
    os.utime(extra, (past, past))
    assert not build.is_stale(fmu, "PIDController")       # the copy is newer than every source
    assert build.is_stale(tmp_path / "missing.fmu", "PIDController")


@pytest.mark.slow       # compiles the FMUs
def test_missing_mingw_is_one_plain_line_on_stderr(tmp_path, monkeypatch, capfd):
    missing = f"no-such-mingw-gcc-{tmp_path.name}"   # the note is said once per process and name
    monkeypatch.setenv("MINGW_CC", missing)
    with warnings.catch_warnings():
        warnings.simplefilter("error")                            # no Python warning any more
        built = build.build_all(tmp_path)
        build.build_fmu("PIDController", tmp_path)                # said already: not again
    assert all(b.platforms == (build.PLATFORMS[b.fmi_version][0],) for b in built)  # linux64 / x86_64-linux
    assert sorted(b.fmi_version for b in built) == [2] * len(MODELS) + [3] * len(MODELS)
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"note: {missing} not found: building the FMUs for linux64 only")
    lines = []
    build.build_fmu("PIDController", tmp_path, log=lines.append)  # a caller's log gets it instead
    assert len(lines) == 1 and f"{missing} not found" in lines[0] and capfd.readouterr().err == ""


# --- input derivatives and tunable parameters --------------------------------------------------

def test_input_derivative_orders_reach_the_description_header_and_table(iface):
    """`max_derivative_order` of an input: canInterpolateInputs (written only where true, so the
    other models' descriptions and GUIDs stay as they were), the C storage size and the table
    column the layer checks fmi2SetRealInputDerivatives against."""
    orders = {v.name: v.max_derivative_order for v in iface.variables if v.max_derivative_order}
    guid = interface_guid(iface)
    root = ET.fromstring(render_model_description(iface, guid, "2020-01-01T00:00:00Z"))
    cs = root.find("CoSimulation")
    assert cs.get("canInterpolateInputs") == ("true" if orders else None)
    assert cs.get("maxOutputDerivativeOrder") is None  # the default 0: no output derivatives
    header = render_header(iface, guid)
    assert f"#define MAX_INPUT_DERIVATIVE_ORDER {max(orders.values(), default=0)}\n" in header
    rows = dict(re.findall(r'\{"(\w+)", FMU_\w+, FMU_\w+, FMU_\w+, [^,]+, [^,]+, [^,]+, (\d+), [^,]+\},',
                           render_table(iface)))
    assert len(rows) == len(iface.variables)
    assert {name: int(n) for name, n in rows.items() if n != "0"} == orders
    if iface.name == "PneumaticActuator":
        assert orders == {"u": 2, "F_ext": 2}  # every continuous input (canInterpolateInputs is one flag)


@pytest.mark.parametrize("old, new, message", [
    ("max_derivative_order = 2,", "max_derivative_order = 3,", "from 0 to 2"),
    ("max_derivative_order = 2,", "max_derivative_order = 1.5,", "must be an integer"),
    ("max_derivative_order = 2,", "max_derivative_order = true,", "must be an integer"),
    ('{ name = "y",   causality = "output",', '{ name = "y",   causality = "output", max_derivative_order = 1,',
     "only Real inputs"),
    ('{ name = "u",      causality = "input",', '{ name = "u",      causality = "input", variability = "tunable",',
     "cannot be tunable"),
    ('variability = "tunable", type = "Mass"', 'variability = "tunabel", type = "Mass"', "unknown variability"),
])
def test_an_illegal_derivative_order_or_variability_is_refused(tmp_path, old, new, message):
    with pytest.raises(InterfaceError, match=message):
        load_interface(_broken_copy(tmp_path, "PneumaticActuator", old, new))
