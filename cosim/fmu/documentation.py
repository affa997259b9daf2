"""What an FMU says about itself: ``documentation/`` and, for FMI 2.0, ``model.png``.

Every FMU built by l1_pneumatic_cosim.fmu.build carries

    documentation/index.html            the model's section of docs/model.md (equations as
                                        MathML, the variable tables regenerated from model.toml),
                                        a header naming the FMU, and a usage example for fmpy
    documentation/reference.png         the usage example's result, plotted: the example is run
                                        on the freshly built binary and its output drawn
    documentation/LICENSE.txt           the repository's LICENSE (BSD-2-Clause)
    documentation/licenses/license.txt  the same text at the entry point FMI 3.0 section 2.5 names
    model.png                           (FMI 2.0) the icon, drawn here with matplotlib

The reference plot and the icon are cached (l1_pneumatic_cosim.cache, kind "documentation") under a hash of
what they are made from, so a rebuild that changes nothing costs no simulation. Markdown is
rendered with Python-Markdown, LaTeX with latex2mathml; both are imported only while building.
"""
from __future__ import annotations

import hashlib
import html
import json
import re
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from l1_pneumatic_cosim.cache import cache_dir
from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.fmu import model_doc
from l1_pneumatic_cosim import fmu_src as _fmu_src_package   # the C sources' folder, in a checkout or a wheel
from l1_pneumatic_cosim.fmu.interface import ModelInterface

ROOT = Path(__file__).resolve().parents[2]
MODEL_DOC = ROOT / "docs" / "model.md"
LICENSE = ROOT / "LICENSE"
#: the files of documentation/ (besides licenses/license.txt) and the FMI 2.0 icon
INDEX, PLOT, LICENSE_TXT, LICENSE_ENTRY, ICON = ("documentation/index.html", "documentation/reference.png",
                                                 "documentation/LICENSE.txt", "documentation/licenses/license.txt",
                                                 "model.png")
GRID = 1e-3  # the example's communication step and input grid, s


class DocumentationError(CosimError):
    """The documentation of an FMU cannot be made (no licence text, an example that fails)."""


@dataclass(frozen=True)
class Example:
    """A short open-loop run of one FMU: the usage example of its index.html and the source of
    its reference plot. signals: input -> numpy expression in t (inputs not named keep their
    start value); panels: the signals drawn in each panel of the plot."""
    stop: float
    signals: dict[str, str]
    panels: tuple[tuple[str, ...], ...]
    caption: str

    def outputs(self, iface: ModelInterface) -> list[str]:
        inputs = {v.name for v in iface.variables if v.causality == "input"}
        return [n for panel in self.panels for n in panel if n not in inputs]


_REF = "0.05 * np.sin(0.4 * np.pi * {t})"  # the paper's 50 sin(0.4 pi t) mm and its derivatives
_REF_D = "0.05 * 0.4 * np.pi * np.cos(0.4 * np.pi * {t})"
_REF_DD = "-0.05 * (0.4 * np.pi)**2 * np.sin(0.4 * np.pi * {t})"
_REF_DDD = "-0.05 * (0.4 * np.pi)**3 * np.cos(0.4 * np.pi * {t})"
_LAGGED = "(t - 0.02)"  # a measurement 20 ms behind the reference: a tracking error to react to
_CONTROLLER_CAPTION = ("open loop: the reference 50 sin(0.4π t) mm, a measurement 20 ms behind it, chamber "
                       "pressures at the plant's rest value")

EXAMPLES = {
    "PneumaticActuator": Example(
        3.0, {"u": "1.0 * np.sin(2 * np.pi * 0.5 * t)", "F_ext": "np.where(t >= 2.0, 200.0, 0.0)"},
        (("u",), ("F_ext",), ("y",), ("v",), ("p_P", "p_N")),
        "open loop: a 1 V, 0.5 Hz valve command, a 200 N force from t = 2 s"),
    "PIDController": Example(
        2.0, {"y_ref": _REF.format(t="t"), "y_ref_d": _REF_D.format(t="t"),
              "y": _REF.format(t=_LAGGED), "v": _REF_D.format(t=_LAGGED)},
        (("y_ref", "y"), ("u",)), _CONTROLLER_CAPTION),
    "L1FuzzyController": Example(
        2.0, {"y_ref": _REF.format(t="t"), "y_ref_d": _REF_D.format(t="t"), "y_ref_dd": _REF_DD.format(t="t"),
              "y_ref_ddd": _REF_DDD.format(t="t"), "y": _REF.format(t=_LAGGED), "v": _REF_D.format(t=_LAGGED),
              "a": _REF_DD.format(t=_LAGGED), "p_P": "5.3e5 + 0 * t", "p_N": "5.3e5 + 0 * t"},
        (("y_ref", "y"), ("u",)), _CONTROLLER_CAPTION + "; with no plant to answer the command, its "
                                  "adaptation drives u to the limit"),
}


# --- the usage example ------------------------------------------------------------------------

def example_code(iface: ModelInterface, fmu_path: str) -> str:
    """A complete fmpy script that runs the model's Example and prints its last outputs."""
    ex = EXAMPLES[iface.name]
    inputs = [v for v in iface.variables if v.causality == "input"]
    lines = ["import numpy as np", "from fmpy import simulate_fmu", "",
             f"t = np.arange(0.0, {ex.stop!r} + {GRID / 2!r}, {GRID!r})  # the inputs on a {GRID * 1e3:g} ms grid",
             "signals = np.zeros(len(t), dtype=[(\"time\", float)] + [(name, float) for name in",
             f"                                 {json.dumps([v.name for v in inputs])}])",
             "signals[\"time\"] = t"]
    for v in inputs:
        expr = ex.signals.get(v.name, f"{float(v.start or 0.0)!r}  # its start value")
        lines.append(f"signals[{json.dumps(v.name)}] = {expr}")
    lines += [f"result = simulate_fmu({json.dumps(fmu_path)}, fmi_type=\"CoSimulation\", stop_time={ex.stop!r},",
              f"                      output_interval={GRID!r}, input=signals, output={json.dumps(ex.outputs(iface))})",
              "print({name: result[name][-1] for name in result.dtype.names})"]
    return "\n".join(lines) + "\n"


def run_example(iface: ModelInterface, folder: Path):
    """Runs the usage example itself on the FMU unpacked in folder: (input signals, result)."""
    namespace: dict = {}
    code = example_code(iface, str(folder)).replace("print(", "(")
    try:
        exec(compile(code, f"<usage example of {iface.name}>", "exec"), namespace)
    except Exception as e:
        raise DocumentationError(f"{iface.name}: the usage example of index.html fails: {type(e).__name__}: {e}") from e
    return namespace["signals"], namespace["result"]


# --- the pictures -------------------------------------------------------------------------------

def draw_reference(iface: ModelInterface, signals, result, path: Path, fmi_version: int) -> None:
    from l1_pneumatic_cosim import figure

    ex = EXAMPLES[iface.name]
    units = {v.name: v.unit or "-" for v in iface.variables}
    fig = figure.new((8.0, 1.7 * len(ex.panels) + 0.8), dpi=120, layout="constrained")
    axes = fig.subplots(len(ex.panels), 1, sharex=True, squeeze=False)[:, 0]
    for ax, panel in zip(axes, ex.panels):
        for name in panel:
            source = signals if name in signals.dtype.names and name not in result.dtype.names else result
            ax.plot(source["time"], source[name], label=name, lw=1.2)
        ax.set_ylabel(f"[{units[panel[0]]}]")
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8, frameon=False)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"{iface.name} (FMI {fmi_version}.0)\n" + textwrap.fill(ex.caption, 110), fontsize=9)
    figure.save(fig, path, dpi="figure", reproducible=True)


def draw_icon(iface: ModelInterface, path: Path) -> None:
    """A 200 x 200 px icon: the cylinder for the plant, a labelled block for a controller, with
    a tick per input on the left and per output on the right."""
    from matplotlib.patches import FancyBboxPatch, Rectangle

    from l1_pneumatic_cosim import figure
    fig = figure.new((2.0, 2.0), dpi=100)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.axis("off")
    ax.add_patch(FancyBboxPatch((0.12, 0.12), 0.76, 0.76, boxstyle="round,pad=0.02", fc="#eef3fb", ec="#1f4e79", lw=3))
    for causality, x0, x1 in (("input", 0.0, 0.1), ("output", 0.9, 1.0)):
        n = sum(v.causality == causality for v in iface.variables)
        for k in range(n):
            y = 0.2 + 0.6 * (k + 0.5) / n
            ax.plot([x0, x1], [y, y], color="#1f4e79", lw=2)
    if iface.name == "PneumaticActuator":
        ax.add_patch(Rectangle((0.22, 0.38), 0.46, 0.24, fc="white", ec="#333333", lw=2))   # the cylinder
        ax.add_patch(Rectangle((0.42, 0.39), 0.05, 0.22, fc="#555555", ec="none"))          # the piston
        ax.add_patch(Rectangle((0.47, 0.48), 0.33, 0.04, fc="#555555", ec="none"))          # its rod
        for x in (0.30, 0.60):                                                              # chambers P, N
            ax.plot([x, x], [0.62, 0.74], color="#333333", lw=2)
    else:
        label = "L1" if iface.name.startswith("L1") else "PID"
        ax.text(0.5, 0.55, label, ha="center", va="center", fontsize=38, weight="bold", color="#1f4e79")
        ax.text(0.5, 0.28, "u [V]", ha="center", va="center", fontsize=11, color="#1f4e79")
    figure.save(fig, path, dpi="figure", reproducible=True)


def _cached(key: str, suffix: str, make: Callable[[Path], None], dest: Path) -> None:
    """dest := the cached file of `key`, made with make(path) when missing."""
    import shutil

    folder = cache_dir("documentation")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        cached = folder / f"{key}{suffix}"
        if not cached.is_file():
            make(cached)
        shutil.copyfile(cached, dest)
    except OSError:  # no writable cache: make it in place
        make(dest)


def _key(*parts: bytes | str) -> str:
    h = hashlib.sha256(Path(__file__).read_bytes())
    for p in parts:
        h.update(b"\0" + (p.encode() if isinstance(p, str) else p))
    return h.hexdigest()[:20]


# --- index.html ---------------------------------------------------------------------------------

_SECTION = re.compile(r"^## (?P<number>\d+)\. .*\(`(?P<model>\w+)`\)\s*$", re.M)


def model_section(doc: str, model: str) -> str | None:
    """The section of docs/model.md whose heading names the model (``## 1. ... (`Name`)``),
    down to the next ``## `` heading; None if there is none."""
    for m in _SECTION.finditer(doc):
        if m.group("model") == model:
            end = re.compile(r"^## ", re.M).search(doc, m.end())
            return doc[m.start():end.start() if end else len(doc)].rstrip() + "\n"
    return None


_MATH = re.compile(r"(?P<code>```.*?```|`[^`\n]*`)|\$\$(?P<display>.+?)\$\$|(?<![\\$])\$(?P<inline>(?:[^$\n]|\n(?!\n))+?)\$", re.S)
_RELATIVE_LINK = re.compile(r"\[(?P<text>[^\]]+)\]\((?!https?:|#)[^)]+\)")


def markdown_to_html(text: str) -> str:
    """Markdown with $...$ / $$...$$ LaTeX as HTML with MathML; links into the repository become
    their text (the files they point to are not in the FMU)."""
    import latex2mathml.converter
    import markdown

    maths: list[str] = []

    def protect(m: re.Match) -> str:
        if m.group("code"):
            return m.group("code")
        tex = m.group("display") or m.group("inline")
        display = "block" if m.group("display") else "inline"
        try:
            maths.append(latex2mathml.converter.convert(tex.strip(), display=display))
        except Exception:  # latex2mathml raises assorted errors on TeX it does not know: show the source
            maths.append(f'<code class="tex">{html.escape(tex)}</code>')
        return f"MATHPLACEHOLDER{len(maths) - 1}X"

    text = _RELATIVE_LINK.sub(lambda m: m.group("text"), text)
    body = markdown.markdown(_MATH.sub(protect, text), extensions=["tables", "fenced_code", "toc", "sane_lists"],
                             output_format="xhtml")
    return re.sub(r"MATHPLACEHOLDER(\d+)X", lambda m: maths[int(m.group(1))], body)


def model_markdown(iface: ModelInterface) -> str:
    """The model's section of docs/model.md with its tables regenerated from model.toml, or, in
    an installation without docs/, the tables alone."""
    doc = MODEL_DOC.read_text() if MODEL_DOC.is_file() else ""
    section = model_section(doc, iface.name)
    if section is not None:
        updated, _ = model_doc.update_text(section, Path(_fmu_src_package.__file__).resolve().parents[1])
        return updated
    folder = iface.folder
    return "\n".join([f"## {iface.name}", "", "The model's prose documentation (docs/model.md) is not part of this "
                      "installation; the variables:", "", "### Parameters", "",
                      model_doc.render(folder, model_doc.PARAMETERS), "", "### Inputs, outputs and locals", "",
                      model_doc.render(folder, model_doc.OTHERS), ""])


_STYLE = """body { font-family: sans-serif; max-width: 60em; margin: 2em auto; padding: 0 1em; line-height: 1.45; }
table { border-collapse: collapse; font-size: 0.9em; } th, td { border: 1px solid #ccc; padding: 0.2em 0.5em; }
pre { background: #f4f4f4; padding: 0.8em; overflow-x: auto; } code { font-size: 0.95em; }
math[display="block"] { margin: 0.8em 0; } img { max-width: 100%; }"""


def render_index(iface: ModelInterface, fmi_version: int, token: str, platforms: list[str], date: str) -> str:
    token_name = "GUID" if fmi_version == 2 else "instantiationToken"
    fmu_path = f"{iface.name}.fmu" if fmi_version == 2 else f"fmi3/{iface.name}.fmu"
    ex = EXAMPLES[iface.name]
    esc = html.escape
    head = f"""<!DOCTYPE html>
<html xmlns="http://www.w3.org/1999/xhtml" lang="en">
<head>
<meta charset="utf-8" />
<title>{esc(iface.name)}: FMI {fmi_version}.0 FMU</title>
<style>{_STYLE}</style>
</head>
<body>
<h1>{esc(iface.name)}</h1>
<p>{esc(iface.description)}</p>
<table>
<tr><th>FMI version</th><td>{fmi_version}.0: Co-Simulation{", Model Exchange" if any(v.derivative for v in iface.variables) else ""}</td></tr>
<tr><th>{token_name}</th><td><code>{esc(token)}</code></td></tr>
<tr><th>binaries</th><td>{esc(", ".join(platforms))}; sources/all.c compiles alone</td></tr>
<tr><th>generated</th><td>{esc(date)} by l1-pneumatic-cosim</td></tr>
<tr><th>licence</th><td>BSD-2-Clause: <a href="LICENSE.txt">LICENSE.txt</a></td></tr>
</table>
<h2 id="usage">Using it from Python (fmpy)</h2>
<p>{esc(ex.caption[0].upper() + ex.caption[1:])}. This script made the plot below (with the FMU just built):</p>
<pre><code class="language-python">{esc(example_code(iface, fmu_path))}</code></pre>
<p><img src="reference.png" alt="{esc(iface.name)}: the usage example's result" /></p>
"""
    return head + markdown_to_html(model_markdown(iface)) + "\n</body>\n</html>\n"


def license_text() -> str:
    """The repository's LICENSE, else the one installed with the package's metadata."""
    if LICENSE.is_file():
        return LICENSE.read_text()
    try:
        from importlib.metadata import distribution
        dist = distribution("l1-pneumatic-cosim")
        for f in dist.files or []:
            if Path(str(f)).name == "LICENSE":
                return f.read_text()
    except Exception:
        pass
    raise DocumentationError(f"no licence text to put into the FMUs: {LICENSE} is missing")


# --- the whole folder ---------------------------------------------------------------------------

def write_documentation(root: Path, iface: ModelInterface, fmi_version: int, token: str, platforms: list[str],
                        date: str) -> None:
    """Writes documentation/ (and model.png for FMI 2.0) into the FMU folder root, which holds
    modelDescription.xml and the built binaries already (the example runs on them)."""
    docs = root / "documentation"
    (docs / "licenses").mkdir(parents=True, exist_ok=True)
    (root / INDEX).write_text(render_index(iface, fmi_version, token, platforms, date), encoding="utf-8")
    text = license_text()
    (root / LICENSE_TXT).write_text(text)
    (root / LICENSE_ENTRY).write_text(text)
    code = (root / "sources" / "all.c").read_bytes()

    def plot(path: Path) -> None:
        signals, result = run_example(iface, root)
        draw_reference(iface, signals, result, path, fmi_version)

    _cached(_key(code, str(fmi_version), repr(EXAMPLES[iface.name])), "-reference.png", plot, root / PLOT)
    if fmi_version == 2:
        _cached(_key(iface.name, str(sum(v.causality == "input" for v in iface.variables)),
                     str(sum(v.causality == "output" for v in iface.variables))),
                "-icon.png", lambda p: draw_icon(iface, p), root / ICON)


def source_files() -> list[Path]:
    """The files the documentation is made from (for the build's staleness check)."""
    return [f for f in (Path(__file__), MODEL_DOC, LICENSE, Path(model_doc.__file__)) if f.is_file()]
