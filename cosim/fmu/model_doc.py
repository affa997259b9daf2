"""The variable tables of docs/model.md, generated from the models' model.toml files.

docs/model.md documents the model in prose; its tables of parameters, inputs, outputs and
diagnostics are rendered from the same model.toml that modelDescription.xml and the C headers
come from, so they cannot drift from the FMUs. Each table sits between two marker comments:

    <!-- generated from fmu_src/PneumaticActuator/model.toml (parameters) by `python -m l1_pneumatic_cosim.fmu.model_doc`; do not edit -->
    ...
    <!-- end of generated table -->

The text in parentheses names the table: ``parameters`` (every parameter and calculated
parameter, in value-reference order), ``inputs, outputs, locals`` (everything else) or, for a
model with an enumeration type whose items say which parameters they use, ``variants of <Type>``
(one row per item: value, name, meaning, the parameters it uses of those that depend on it). To
document a new model, put the two pairs of markers where its tables belong (the body may be
empty) and run

    python -m l1_pneumatic_cosim.fmu.model_doc [docs/model.md] [--check]

which rewrites the marked blocks in place (``--check``: only report, exit status 1 when a block
is out of date or a model under fmu_src/ has no tables). tests/test_model_doc.py runs the check.
"""
from __future__ import annotations

import argparse
import re
import sys
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path

from l1_pneumatic_cosim.fmu.interface import ModelInterface, Variable, load_interface
from l1_pneumatic_cosim.recording import write_text

#: the repository root (this file is cosim/fmu/model_doc.py); marker paths are relative to it
ROOT = Path(__file__).resolve().parents[2]
DOC = Path("docs") / "model.md"
COMMAND = "python -m l1_pneumatic_cosim.fmu.model_doc"
PARAMETERS, OTHERS = "parameters", "inputs, outputs, locals"
KINDS = (PARAMETERS, OTHERS)
VARIANTS = "variants of "   # + the enumeration type's name
END_MARKER = "<!-- end of generated table -->"

_BLOCK = re.compile(
    r"<!-- generated from (?P<source>\S+?)/model\.toml \((?P<kind>[^)]*)\) by `[^`]*`; do not edit -->\n"
    r"(?P<body>.*?)" + re.escape(END_MARKER), re.S)
_PARAMETER_CAUSALITIES = ("parameter", "calculatedParameter")


class ModelDocError(ValueError):
    """A marked block that names no model or no known table."""


def begin_marker(source: str, kind: str) -> str:
    """The opening comment of the block of table `kind` of the model folder `source`
    (relative to the repository root, e.g. "fmu_src/PneumaticActuator")."""
    return f"<!-- generated from {source}/model.toml ({kind}) by `{COMMAND}`; do not edit -->"


# --- cells ------------------------------------------------------------------------------------

def format_number(x) -> str:
    """Shortest round-trip text of a start value or bound: 17, 0.999, 4.5e-3, 7e5, 1e-8."""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x)
    x = float(x)
    if x == 0.0:
        return "0"
    if not 1e-2 <= abs(x) < 1e4:
        sign, digits, exponent = Decimal(repr(x)).normalize().as_tuple()
        text = "".join(map(str, digits))
        mantissa = text[0] + ("." + text[1:] if len(text) > 1 else "")
        return f"{'-' if sign else ''}{mantissa}e{len(text) - 1 + exponent}"
    text = repr(x)
    return text[:-2] if text.endswith(".0") else text


def own_words(text: str) -> str:
    """A description as docs/model.md itself shows it: "docs/model.md section 2" (how
    model.toml cites it) becomes "section 2"."""
    return re.sub(r"docs/model\.md,? (sections?) ", r"\1 ", text)


def escape(text: str) -> str:
    """Plain text for a Markdown table cell: no cell breaks, emphasis, links, HTML or math."""
    text = " ".join(text.split())
    text = re.sub(r"([\\`*|\[\]$])", r"\\\1", text).replace("<", "&lt;").replace(">", "&gt;")
    # an underscore inside a word (theta_hat) is literal; anywhere else it could open emphasis
    return re.sub(r"(?<![A-Za-z0-9])_|_(?![A-Za-z0-9])", r"\\_", text)


def _unit(v: Variable) -> str:
    return v.unit or "-"


def _range(v: Variable) -> str:
    if v.vtype == "Enumeration":
        return f"an item of {v.declared_type}"
    lo = None if v.min is None else format_number(int(v.min) if v.vtype == "Integer" else v.min)
    hi = None if v.max is None else format_number(int(v.max) if v.vtype == "Integer" else v.max)
    if lo is not None and hi is not None:
        return f"[{lo}, {hi}]"
    if lo is not None:
        return f"≥ {lo}"
    if hi is not None:
        return f"≤ {hi}"
    return ""


def _start(v: Variable) -> str:
    if v.start is None:
        return "calculated" if v.causality == "calculatedParameter" else "-"
    if v.vtype == "Integer":
        return str(int(v.start))
    if v.vtype == "Boolean":
        return format_number(bool(v.start))
    return format_number(float(v.start))


def _variability(v: Variable) -> str:
    kind = "calculated" if v.causality == "calculatedParameter" else v.variability
    return kind if v.vtype == "Real" else f"{kind}, {v.vtype}"


# --- rows -------------------------------------------------------------------------------------

@dataclass
class Row:
    """One table row: a variable, or the elements name_1 .. name_N of a `count = N` entry."""
    first: Variable
    names: list[str]
    description: str

    @property
    def name_cell(self) -> str:
        if len(self.names) == 1:
            return f"`{self.names[0]}`"
        return f"`{self.names[0]}` … `{self.names[-1]}`"


def rows(variables: list[Variable]) -> list[Row]:
    """The variables in order, with the scalars that one `count = N` entry expands to (names
    base_1 .. base_N, descriptions "... (element i)", same attributes) folded into one row."""
    out: list[Row] = []
    i = 0
    while i < len(variables):
        v = variables[i]
        m = re.fullmatch(r"(.+)_1", v.name)
        suffix = " (element 1)"
        if m and v.description.endswith(suffix):
            base, text = m.group(1), v.description[: -len(suffix)]
            n = 1
            while (i + n < len(variables) and variables[i + n].name == f"{base}_{n + 1}"
                   and variables[i + n].description == f"{text} (element {n + 1})"
                   and _same_attributes(variables[i + n], v)):
                n += 1
            if n > 1:
                out.append(Row(v, [x.name for x in variables[i:i + n]], f"{text} ({n} elements)"))
                i += n
                continue
        out.append(Row(v, [v.name], v.description))
        i += 1
    return out


def _same_attributes(a: Variable, b: Variable) -> bool:
    keys = ("causality", "variability", "initial", "vtype", "start", "unit", "min", "max", "depends")
    return all(getattr(a, k) == getattr(b, k) for k in keys)


def _table(header: list[str], body: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(cells) + " |" for cells in body]
    return "\n".join(lines)


def parameter_table(iface: ModelInterface) -> str:
    """Every parameter and calculated parameter: name, unit, default (start value), allowed
    range, variability (fixed, tunable, calculated; the type if not Real), meaning."""
    chosen = [v for v in iface.variables if v.causality in _PARAMETER_CAUSALITIES]
    body = [[r.name_cell, _unit(r.first), _start(r.first), _range(r.first), _variability(r.first),
             escape(own_words(r.description))] for r in rows(chosen)]
    return _table(["name", "unit", "default", "range", "variability", "meaning"], body)


def other_table(iface: ModelInterface) -> str:
    """Inputs, outputs and locals (diagnostics): name, causality, unit, start value, the inputs
    an output depends on directly (ModelStructure), meaning."""
    chosen = [v for v in iface.variables if v.causality not in _PARAMETER_CAUSALITIES]
    body = []
    for r in rows(chosen):
        v = r.first
        if v.causality == "output":
            feed = ", ".join(f"`{d}`" for d in v.depends) if v.depends else "none"
        else:
            feed = ""
        body.append([r.name_cell, v.causality, _unit(v), _start(v), feed, escape(own_words(r.description))])
    return _table(["name", "causality", "unit", "start", "direct feedthrough from", "meaning"], body)


def variant_table(iface: ModelInterface, type_name: str) -> str:
    """The items of an enumeration type: value, name, what it computes, the parameters it uses
    of those that only some items use (in table order), and those it ignores."""
    enum = iface.enumerations.get(type_name)
    if enum is None:
        raise ModelDocError(f"{iface.name} has no enumeration type {type_name!r}")
    order = [v.name for v in iface.variables if v.name in enum.selected]
    cells = lambda names: ", ".join(f"`{n}`" for n in order if n in names) or "none"
    body = [[str(i.value), f"`{i.name}`", escape(own_words(i.description)), cells(i.uses),
             cells(enum.selected - i.uses)] for i in enum.items]
    return _table(["value", "name", "what it computes", "uses", "ignores"], body)


def kinds(iface: ModelInterface) -> list[str]:
    """The tables a model has: parameters, the others, and one per enumeration whose items say
    which parameters they use."""
    return [*KINDS, *(VARIANTS + e.name for e in iface.enumerations.values() if e.selected)]


def render(model_dir: Path, kind: str) -> str:
    """The table `kind` (PARAMETERS, OTHERS or VARIANTS + type) of the model in model_dir."""
    iface = load_interface(Path(model_dir))
    if kind == PARAMETERS:
        return parameter_table(iface)
    if kind == OTHERS:
        return other_table(iface)
    if kind.startswith(VARIANTS):
        return variant_table(iface, kind[len(VARIANTS):])
    raise ModelDocError(f"unknown table {kind!r}; choose from {', '.join(map(repr, KINDS))} or "
                        f"{VARIANTS!r} + an enumeration type")


def block_body(model_dir: Path, kind: str) -> str:
    """What goes between the two markers: the table with a blank line on each side."""
    return "\n" + render(model_dir, kind) + "\n\n"


# --- the document -----------------------------------------------------------------------------

@dataclass
class Block:
    source: str        # model folder relative to the root, e.g. "fmu_src/PneumaticActuator"
    kind: str
    body: str
    span: tuple[int, int]


def blocks(text: str) -> list[Block]:
    """The generated blocks of a document, in order."""
    return [Block(m["source"], m["kind"], m["body"], m.span("body")) for m in _BLOCK.finditer(text)]


def update_text(text: str, root: Path = ROOT) -> tuple[str, list[str]]:
    """The document with every generated block rendered afresh from root/<source>/model.toml,
    and the blocks that changed ("source (kind)")."""
    found = blocks(text)
    if not found:
        raise ModelDocError(f"no generated blocks (they start with {begin_marker('<folder>', PARAMETERS)!r})")
    pieces, changed, pos = [], [], 0
    for b in found:
        model_dir = Path(root) / b.source
        if not (model_dir / "model.toml").is_file():
            raise ModelDocError(f"a generated block names {b.source}/model.toml, which does not exist")
        body = block_body(model_dir, b.kind)
        if body != b.body:
            changed.append(f"{b.source} ({b.kind})")
        pieces += [text[pos:b.span[0]], body]
        pos = b.span[1]
    pieces.append(text[pos:])
    return "".join(pieces), changed


def model_folders(root: Path = ROOT) -> list[str]:
    """Every model folder under fmu_src/ (those with a model.toml), relative to root."""
    return sorted(p.parent.relative_to(root).as_posix() for p in (Path(root) / "fmu_src").glob("*/model.toml"))


def missing_tables(text: str, root: Path = ROOT) -> list[str]:
    """Tables that the document lacks: "source (kind)" for every model folder and kind
    without a block."""
    have = {(b.source, b.kind) for b in blocks(text)}
    return [f"{s} ({k})" for s in model_folders(root) for k in kinds(load_interface(Path(root) / s))
            if (s, k) not in have]


def main(argv: list[str] | None = None, root: Path = ROOT) -> int:
    parser = argparse.ArgumentParser(prog=COMMAND, description="Regenerate the variable tables of docs/model.md "
                                     "from the model.toml files.")
    parser.add_argument("doc", nargs="?", type=Path, default=None, help=f"the document (default: {DOC.as_posix()})")
    parser.add_argument("--check", action="store_true", help="change nothing; exit 1 if a table is out of date "
                        "or missing")
    args = parser.parse_args(argv)
    doc = args.doc if args.doc is not None else Path(root) / DOC
    try:
        text = doc.read_text(encoding="utf-8")
        new, changed = update_text(text, root)
    except (OSError, ModelDocError, ValueError, KeyError) as exc:
        print(f"{COMMAND}: {doc}: {exc}", file=sys.stderr)
        return 2
    missing = missing_tables(text, root)
    status = 0
    if changed and args.check:
        print(f"{doc}: out of date: {', '.join(changed)}; run `{COMMAND}`", file=sys.stderr)
        status = 1
    elif changed:
        write_text(doc, new)
        print(f"{doc}: regenerated {', '.join(changed)}")
    else:
        print(f"{doc}: {len(blocks(text))} generated tables up to date")
    if missing:
        print(f"{doc}: no table for {', '.join(missing)}; add the markers "
              f"{begin_marker('<folder>', '<table>')!r} ... {END_MARKER!r} and run `{COMMAND}`", file=sys.stderr)
        status = 1
    return status


if __name__ == "__main__":
    sys.exit(main())
