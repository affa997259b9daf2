"""documentation/: the model's page (well-formed XHTML, every variable and parameter, MathML,
images), the licence and the FMI 2.0 icon."""
from __future__ import annotations

import re
from pathlib import Path
from xml.etree import ElementTree

from l1_pneumatic_cosim.fmu.checks.report import Report

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_size(path: Path) -> tuple[int, int] | None:
    """(width, height) of a PNG file, None if it is none (checked: signature and IHDR chunk)."""
    data = path.read_bytes()[:24] if path.is_file() else b""
    if len(data) < 24 or not data.startswith(_PNG_SIGNATURE) or data[12:16] != b"IHDR":
        return None
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


_XHTML, _MATHML = "http://www.w3.org/1999/xhtml", "http://www.w3.org/1998/Math/MathML"


def _prose(element) -> str:
    """The text of an XHTML element outside code, pre and MathML (where TeX would be left over)."""
    if element.tag in (f"{{{_XHTML}}}pre", f"{{{_XHTML}}}code", f"{{{_MATHML}}}math"):
        return element.tail or ""
    return (element.text or "") + "".join(_prose(child) for child in element) + (element.tail or "")


def _parameter_table_mismatches(root, md) -> list[str]:
    """Parameters of the modelDescription missing from the page's parameter table (the table
    whose header starts with name and has a default column) or listed with another default."""
    tables = []
    for table in root.iter(f"{{{_XHTML}}}table"):
        rows = [["".join(c.itertext()).strip() for c in tr] for tr in table.iter(f"{{{_XHTML}}}tr")]
        if rows and rows[0][:1] == ["name"] and "default" in rows[0]:
            tables.append(rows)
    if not tables:
        return ["no parameter table"]
    rows = {r[0]: r for t in tables for r in t[1:] if r}
    column = tables[0][0].index("default")
    wrong = []
    for v in md.modelVariables:
        if v.causality != "parameter":
            continue
        row = rows.get(v.name)
        if row is None or len(row) <= column:
            wrong.append(f"{v.name} missing")
        elif v.start is not None and not _same_value(row[column], v.start, _item_names(v)):
            wrong.append(f"{v.name}: {row[column]!r} vs start {v.start!r}")
    return wrong


def _item_names(variable) -> dict[str, str]:
    """An Enumeration's item values (as text) -> names; {} for other types."""
    items = getattr(getattr(variable, "declaredType", None), "items", None) or []
    return {str(item.value): item.name for item in items}


def _same_value(cell: str, start, items: dict[str, str] | None = None) -> bool:
    """A table cell (its first token, e.g. "20" or "0 (paper)") shows the start value; an
    Enumeration's may show its item's name instead."""
    token = (cell.replace("\u2212", "-").split() or [""])[0]
    try:
        return float(token) == float(start)
    except (TypeError, ValueError):
        name = (items or {}).get(str(start))
        return str(start) in cell or (name is not None and name in cell)


def check_documentation(report: Report, folder: Path, md) -> None:
    """documentation/index.html (well-formed, naming the model and every variable, with a usage
    example and images that exist), the licence and, for FMI 2.0, the model.png icon."""
    docs = folder / "documentation"
    index = docs / "index.html"
    report.add("documentation/index.html present", index.is_file())
    if index.is_file():
        try:
            root = ElementTree.parse(index).getroot()
        except ElementTree.ParseError as e:
            report.add("documentation/index.html is well-formed (X)HTML", False, str(e))
            root = None
        if root is not None:
            ns = {"h": "http://www.w3.org/1999/xhtml"}
            title = root.findtext(".//h:title", default="", namespaces=ns)
            text = "".join(root.itertext())
            report.add("documentation/index.html is well-formed XHTML with a title naming the model",
                       md.modelName in title or md.coSimulation.modelIdentifier in title, title)
            missing = [v.name for v in md.modelVariables if v.causality != "independent"
                       and v.name not in text and re.sub(r"_\d+$", "", v.name) not in text]
            report.add("documentation/index.html documents every variable", not missing, ", ".join(missing[:8]))
            report.add("documentation/index.html has a usage example (fmpy simulate_fmu)", "simulate_fmu(" in text)
            images = [img.get("src", "") for img in root.iter("{http://www.w3.org/1999/xhtml}img")]
            bad = [src for src in images if png_size(docs / src) is None]
            report.add("documentation/index.html shows a reference plot; every image it shows is a PNG in the FMU",
                       bool(images) and not bad, ", ".join(bad) if bad else ", ".join(images))
            equations = sum(1 for _ in root.iter(f"{{{_MATHML}}}math"))
            tex = sorted(set(re.findall(r"\$|\\[A-Za-z]+", _prose(root))))
            report.add("documentation/index.html renders its equations as MathML (no TeX left in the text)",
                       equations > 0 and not tex, f"{equations} equations" + (f"; TeX: {' '.join(tex[:6])}" if tex else ""))
            wrong = _parameter_table_mismatches(root, md)
            report.add("documentation/index.html lists every parameter at its modelDescription.xml start value",
                       not wrong, ", ".join(wrong[:6]))
    licences = [docs / "LICENSE.txt", docs / "licenses" / "license.txt"]
    texts = [f.read_text(errors="replace") if f.is_file() else "" for f in licences]
    report.add("documentation/LICENSE.txt and licenses/license.txt (FMI 3.0 section 2.5): the same licence",
               all("Copyright" in t for t in texts) and texts[0] == texts[1],
               ", ".join(f.relative_to(folder).as_posix() for f, t in zip(licences, texts) if not t) or "")
    if not md.fmiVersion.startswith("3"):
        size = png_size(folder / "model.png")
        report.add("model.png (the FMI 2.0 icon) is a PNG of 16-1024 px", size is not None and
                   all(16 <= n <= 1024 for n in size), "missing or no PNG" if size is None else f"{size[0]}x{size[1]}")
