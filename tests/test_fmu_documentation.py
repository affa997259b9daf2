"""The documentation inside every FMU (cosim/fmu/documentation.py): documentation/index.html
made from docs/model.md and model.toml, its usage example and the reference plot it made, the
licence, model.png; and that `cosim validate` notices when any of it is missing or broken."""
from __future__ import annotations

import html
import re
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from l1_pneumatic_cosim.fmu import build as fmu_build
from l1_pneumatic_cosim.fmu import documentation, model_doc
from l1_pneumatic_cosim.fmu.checks import documentation as documentation_checks
from l1_pneumatic_cosim.fmu.checks.report import Report
from l1_pneumatic_cosim.fmu.interface import load_interface

MODELS = ["PneumaticActuator", "L1FuzzyController", "PIDController"]
XHTML = "{http://www.w3.org/1999/xhtml}"
ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(params=[(m, v) for v in (2, 3) for m in MODELS], ids=lambda p: f"{p[0]}-fmi{p[1]}")
def unpacked(request, fmu_dir, tmp_path):
    model, version = request.param
    fmu = fmu_build.version_dir(fmu_dir, version) / f"{model}.fmu"
    zipfile.ZipFile(fmu).extractall(tmp_path)
    return model, version, fmu, tmp_path


def _check(folder: Path) -> Report:
    from fmpy import read_model_description
    report = Report(folder)
    documentation_checks.check_documentation(report, folder, read_model_description(str(folder)))
    return report


def test_validate_finds_the_documentation_complete(unpacked):
    model, version, _, folder = unpacked
    report = _check(folder)
    assert report.checks and not report.failed, report.text()
    assert (folder / "model.png").is_file() == (version == 2)


def test_index_holds_the_models_section_with_its_equations_as_mathml(unpacked):
    model, version, _, folder = unpacked
    page = (folder / "documentation" / "index.html").read_text()
    section = documentation.model_section((ROOT / "docs" / "model.md").read_text(), model)
    headings = re.findall(r"^#{2,3} (.+)$", section, re.M)
    assert len(headings) >= 2
    text = html.unescape(re.sub(r"<[^>]+>", "", page))
    for h in headings:
        assert re.sub(r"`", "", h) in text
    root = ET.fromstring(page)
    display = [m for m in root.iter("{http://www.w3.org/1998/Math/MathML}math") if m.get("display") == "block"]
    assert len(display) == section.count("$$") // 2 > 0
    assert "$" not in "".join(root.find(f"{XHTML}body").itertext()).replace("\\$", "")  # no TeX left behind


def test_index_tables_are_generated_from_model_toml(unpacked):
    """The page holds the two tables model_doc renders from model.toml now, cell for cell."""
    model, _, _, folder = unpacked
    page = (folder / "documentation" / "index.html").read_text()
    for kind in model_doc.KINDS:
        table = documentation.markdown_to_html(model_doc.render(fmu_build.FMU_SRC / model, kind))
        assert table.startswith("<table>") and table in page, kind


def _example(folder: Path) -> str:
    root = ET.parse(folder / "documentation" / "index.html").getroot()
    return next("".join(pre.itertext()) for pre in root.iter(f"{XHTML}pre") if "simulate_fmu" in "".join(pre.itertext()))


def test_the_usage_example_runs_and_made_the_reference_plot(unpacked, tmp_path_factory):
    """The script in index.html runs as printed on the FMU file, and drawing its result gives the
    shipped reference.png byte for byte."""
    model, version, fmu, folder = unpacked
    code = _example(folder)
    name = f"{model}.fmu" if version == 2 else f"fmi3/{model}.fmu"
    assert f'simulate_fmu("{name}"' in code
    ns: dict = {}
    exec(code.replace(f'"{name}"', repr(str(fmu))).replace("print(", "("), ns)
    result = ns["result"]
    assert len(result) == round(documentation.EXAMPLES[model].stop / 1e-3) + 1
    assert all(np.isfinite(result[n]).all() for n in result.dtype.names)
    redrawn = tmp_path_factory.mktemp("plot") / "reference.png"
    documentation.draw_reference(load_interface(fmu_build.FMU_SRC / model), ns["signals"], result, redrawn, version)
    assert redrawn.read_bytes() == (folder / "documentation" / "reference.png").read_bytes()


def test_the_plant_example_moves_the_plant(fmu_dir, tmp_path):
    """Not a flat line: the 1 V command moves the piston by millimetres, the 200 N force shifts the
    pressures apart (p_P above p_N) as a force balance needs."""
    folder = tmp_path / "plant"
    zipfile.ZipFile(fmu_dir / "PneumaticActuator.fmu").extractall(folder)
    _, result = documentation.run_example(load_interface(fmu_build.FMU_SRC / "PneumaticActuator"), folder)
    before = result["time"] < 2.0
    assert 5e-3 < np.abs(result["y"][before]).max() < 0.05
    assert result["p_P"][-1] - result["p_N"][-1] > 1e4


def test_the_licence_is_the_repositorys(unpacked):
    _, _, _, folder = unpacked
    licence = (ROOT / "LICENSE").read_text()
    assert licence.startswith("BSD 2-Clause License") and "the l1-pneumatic-cosim authors" in licence
    assert (folder / "documentation" / "LICENSE.txt").read_text() == licence
    assert (folder / "documentation" / "licenses" / "license.txt").read_text() == licence


def test_every_model_has_a_section_and_an_example():
    doc = (ROOT / "docs" / "model.md").read_text()
    for model in fmu_build.model_names():
        section = documentation.model_section(doc, model)
        assert section is not None and section.startswith("## ") and f"(`{model}`)" in section.splitlines()[0]
        assert not re.search(r"^## ", section.split("\n", 1)[1], re.M)  # stops at the next section
        assert model in documentation.EXAMPLES
    assert documentation.model_section(doc, "NoSuchModel") is None


@pytest.mark.parametrize("damage, failing", [
    ("drop-index", "documentation/index.html present"),
    ("bad-xml", "documentation/index.html is well-formed (X)HTML"),
    ("drop-plot", "documentation/index.html shows a reference plot"),
    ("drop-licence", "documentation/LICENSE.txt and licenses/license.txt"),
    ("drop-icon", "model.png (the FMI 2.0 icon)"),
    ("raw-tex", "documentation/index.html renders its equations as MathML"),
    ("no-mathml", "documentation/index.html renders its equations as MathML"),
    ("stale-default", "documentation/index.html lists every parameter at its modelDescription.xml start value"),
    ("drop-parameter-row", "documentation/index.html lists every parameter"),
])
def test_validate_reports_broken_documentation(fmu_dir, tmp_path, damage, failing):
    folder = tmp_path / "fmu"
    zipfile.ZipFile(fmu_dir / "PIDController.fmu").extractall(folder)
    docs = folder / "documentation"
    if damage == "drop-index":
        (docs / "index.html").unlink()
    elif damage == "bad-xml":
        (docs / "index.html").write_text((docs / "index.html").read_text().replace("</table>", "", 1))
    elif damage == "drop-plot":
        (docs / "reference.png").unlink()
    elif damage == "drop-licence":
        (docs / "licenses" / "license.txt").unlink()
    elif damage == "drop-icon":
        (folder / "model.png").write_bytes(b"not a png")
    elif damage == "raw-tex":      # an equation the converter left as TeX
        page = (docs / "index.html").read_text()
        (docs / "index.html").write_text(page.replace("</body>", "<p>$u = K_p e$</p></body>", 1))
    elif damage == "no-mathml":
        page = (docs / "index.html").read_text()
        (docs / "index.html").write_text(re.sub(r"<math\b.*?</math>", "<span>x</span>", page, flags=re.S))
    elif damage == "stale-default":  # the FMU's Kp changed, its documentation not
        md = (folder / "modelDescription.xml").read_text()
        kp = re.compile(r'(<ScalarVariable name="Kp".*?<Real\b[^>]*?start=")250\.0"', re.S)
        assert len(kp.findall(md)) == 1
        (folder / "modelDescription.xml").write_text(kp.sub(r'\g<1>251.0"', md))
    elif damage == "drop-parameter-row":   # Ki still named in the text, its table row gone
        page = (docs / "index.html").read_text()
        (docs / "index.html").write_text(re.sub(r"<tr>\s*<td>(<code>)?Ki(</code>)?</td>.*?</tr>", "", page,
                                                count=1, flags=re.S))
    failed = [c.name for c in _check(folder).failed]
    assert len(failed) == 1 and failed[0].startswith(failing), failed


def test_the_parameter_check_reads_numbers_and_enumeration_names():
    """A default cell shows the start value as a number ("20", "0 (paper)", "−1") or, for an
    Enumeration, as the name of its item; another value is a mismatch."""
    same = documentation_checks._same_value
    assert same("20", 20.0) and same("0 (paper)", 0) and same("\u22121", -1) and same("1e-08", 1e-8)
    assert not same("21", 20.0) and not same("", 1)
    assert same("exact", 1, {"0": "paper", "1": "exact"}) and not same("paper", 1, {"0": "paper", "1": "exact"})
