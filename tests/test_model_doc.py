"""docs/model.md: its generated variable tables match the model.toml files, every variable of
every model is in them, and the document stands on its own."""
from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

from l1_pneumatic_cosim.fmu import model_doc
from l1_pneumatic_cosim.fmu.interface import load_interface

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "model.md"
MODELS = sorted(p.parent for p in (ROOT / "fmu_src").glob("*/model.toml"))
REGENERATE = "run `python -m l1_pneumatic_cosim.fmu.model_doc` and commit docs/model.md"


@pytest.fixture(scope="module")
def text() -> str:
    return DOC.read_text(encoding="utf-8")


def table_names(body: str) -> set[str]:
    """The variable names in the first column of a generated table; a row `x_1` … `x_N`
    stands for x_1, ..., x_N."""
    names = set()
    for line in body.splitlines():
        if not line.startswith("| `"):
            continue
        cell = line.split(" | ")[0][2:]
        found = re.findall(r"`([^`]+)`", cell)
        if len(found) == 2 and "…" in cell:
            (base, lo), (_, hi) = (re.fullmatch(r"(.+)_(\d+)", n).groups() for n in found)
            names |= {f"{base}_{i}" for i in range(int(lo), int(hi) + 1)}
        else:
            names |= set(found)
    return names


def test_the_models_are_found():
    assert {m.name for m in MODELS} >= {"PneumaticActuator", "L1FuzzyController", "PIDController"}


def test_generated_tables_are_current(text):
    new, changed = model_doc.update_text(text, ROOT)
    assert not changed, f"docs/model.md is out of date for {', '.join(changed)}: {REGENERATE}"
    assert new == text


def test_every_model_has_both_tables(text):
    missing = model_doc.missing_tables(text, ROOT)
    assert not missing, (f"docs/model.md has no table for {', '.join(missing)}: add the marker comments "
                         f"where they belong and {REGENERATE}")


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_every_variable_is_in_its_table(text, model):
    source = model.relative_to(ROOT).as_posix()
    tables = {b.kind: table_names(b.body) for b in model_doc.blocks(text) if b.source == source}
    iface = load_interface(model)
    parameters = {v.name for v in iface.variables if v.causality in ("parameter", "calculatedParameter")}
    others = {v.name for v in iface.variables} - parameters
    assert parameters - tables.get(model_doc.PARAMETERS, set()) == set(), REGENERATE
    assert others - tables.get(model_doc.OTHERS, set()) == set(), REGENERATE
    assert tables[model_doc.PARAMETERS] == parameters and tables[model_doc.OTHERS] == others


SPEC_FILE = "MODEL" + ".md"     # the specification the repository must not point to


def test_the_document_stands_on_its_own(text):
    assert SPEC_FILE not in text
    assert "shared folder" not in text.lower() and "/shared/" not in text


def test_sections_other_files_cite(text):
    headings = re.findall(r"^## (\d+)\. ", text, re.M)
    assert headings == ["1", "2", "3", "4", "5"]


def test_a_new_parameter_fails_until_regenerated(tmp_path, text):
    """Adding a parameter to a model.toml makes the check fail; regenerating fixes it."""
    (tmp_path / "fmu_src").mkdir()
    shutil.copy(ROOT / "fmu_src" / "units.toml", tmp_path / "fmu_src")
    for m in MODELS:
        shutil.copytree(m, tmp_path / "fmu_src" / m.name)
    doc = tmp_path / "model.md"
    doc.write_text(text, encoding="utf-8")
    assert model_doc.main([str(doc), "--check"], root=tmp_path) == 0

    toml = tmp_path / "fmu_src" / "PneumaticActuator" / "model.toml"
    source = toml.read_text()
    anchor = '  # calculated parameter and diagnostics\n'
    assert anchor in source
    toml.write_text(source.replace(anchor, '  { name = "F_new", causality = "parameter", variability = "tunable", '
                                   'type = "Force", start = 0.0, min = 0.0, description = "a new force" },\n'
                                   + anchor))
    assert model_doc.main([str(doc), "--check"], root=tmp_path) == 1
    assert doc.read_text(encoding="utf-8") == text  # --check changes nothing

    assert model_doc.main([str(doc)], root=tmp_path) == 0
    updated = doc.read_text(encoding="utf-8")
    assert "| `F_new` | N | 0 | ≥ 0 | tunable | a new force |" in updated
    assert model_doc.main([str(doc), "--check"], root=tmp_path) == 0
    # only the plant's parameter table changed
    old_blocks, new_blocks = model_doc.blocks(text), model_doc.blocks(updated)
    changed = [(b.source, b.kind) for a, b in zip(old_blocks, new_blocks) if a.body != b.body]
    assert changed == [("fmu_src/PneumaticActuator", model_doc.PARAMETERS)]


def test_a_new_model_without_tables_is_reported(tmp_path, text):
    (tmp_path / "fmu_src").mkdir()
    shutil.copy(ROOT / "fmu_src" / "units.toml", tmp_path / "fmu_src")
    for m in MODELS:
        shutil.copytree(m, tmp_path / "fmu_src" / m.name)
    shutil.copytree(ROOT / "fmu_src" / "PIDController", tmp_path / "fmu_src" / "OtherController")
    assert model_doc.missing_tables(text, tmp_path) == [
        f"fmu_src/OtherController ({model_doc.PARAMETERS})", f"fmu_src/OtherController ({model_doc.OTHERS})"]
    doc = tmp_path / "model.md"
    doc.write_text(text, encoding="utf-8")
    assert model_doc.main([str(doc), "--check"], root=tmp_path) == 1
    # empty markers are enough: the generator fills them
    doc.write_text(text + "\n" + "".join(f"{model_doc.begin_marker('fmu_src/OtherController', k)}\n"
                                         f"{model_doc.END_MARKER}\n" for k in model_doc.KINDS), encoding="utf-8")
    assert model_doc.main([str(doc)], root=tmp_path) == 0
    assert model_doc.main([str(doc), "--check"], root=tmp_path) == 0
    assert "| `Kp` |" in doc.read_text(encoding="utf-8").split("OtherController", 1)[1]


def test_cells():
    assert [model_doc.format_number(x) for x in (17.0, 4.5e-3, 7e5, 1e-8, 293.15, 0.01, -0.04, 2000.0, 0.0, 3)] == \
        ["17", "4.5e-3", "7e5", "1e-8", "293.15", "0.01", "-0.04", "2000", "0", "3"]
    assert model_doc.escape("K_pc*b*Ts < 1 | x_ _y") == r"K_pc\*b\*Ts &lt; 1 \| x\_ \_y"
    assert model_doc.own_words("the law of docs/model.md section 2 exactly") == "the law of section 2 exactly"
    assert model_doc.own_words("docs/model.md sections 2-3") == "sections 2-3"
