"""The package's layout: imports run one way. The graph is read from the source (every import
statement, those inside functions included), so a new import that breaks the layering fails."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
COSIM = ROOT / "cosim"
#: repository folder -> its import package (setup.py's PACKAGE_DIRS, reversed)
PACKAGE_OF_FOLDER = {"cosim": "l1_pneumatic_cosim", "plant": "l1_pneumatic_cosim.plant", "controller": "l1_pneumatic_cosim.controller",
                     "fmu_src": "l1_pneumatic_cosim.fmu_src"}
SUBPACKAGES = ("l1_pneumatic_cosim.controller", "l1_pneumatic_cosim.plant", "l1_pneumatic_cosim.fmu_src")

#: packages bottom up; a module may import its own package and lower layers only
LAYERS = [
    {"l1_pneumatic_cosim.errors"},
    {"l1_pneumatic_cosim.cache", "l1_pneumatic_cosim.recording", "l1_pneumatic_cosim.argtypes"},
    {"l1_pneumatic_cosim.figure"},                  # it saves through recording's atomic write
    {"l1_pneumatic_cosim.compiler"},
    {"l1_pneumatic_cosim.fmu"},
    {"l1_pneumatic_cosim.master"},
    {"l1_pneumatic_cosim.loop"},
    {"l1_pneumatic_cosim.report", "l1_pneumatic_cosim.sweep", "l1_pneumatic_cosim.exchange"},
    {"l1_pneumatic_cosim.study", "l1_pneumatic_cosim.tools"},
    {"l1_pneumatic_cosim.cli"},
    {"l1_pneumatic_cosim.__main__", "l1_pneumatic_cosim"},
]
RESEARCH = ("l1_pneumatic_cosim.study", "l1_pneumatic_cosim.tools")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join([PACKAGE_OF_FOLDER.get(parts[0], parts[0]), *parts[1:]])


MODULES = {module_name(p) for folder in PACKAGE_OF_FOLDER for p in (ROOT / folder).rglob("*.py")}


def imports_of(path: Path) -> set[str]:
    """The cosim modules (and controller.* / plant.*) a source file imports, anywhere in it:
    `from l1_pneumatic_cosim.sweep import parallel` imports the module l1_pneumatic_cosim.sweep.parallel."""
    name = module_name(path) if path.is_relative_to(ROOT) else path.stem
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            submodules = {f"{mod}.{a.name}" for a in node.names} & MODULES
            found.update(submodules or {mod})
    return {m for m in found if m.split(".")[0] == "l1_pneumatic_cosim"}


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    """module -> the modules it imports, parsed once per test process (the tests only read it)"""
    modules = {module_name(p): p for p in COSIM.rglob("*.py")}
    return {name: {m for m in imports_of(p) if m in modules or m.startswith(SUBPACKAGES)}
            for name, p in modules.items()}


def package_of(module: str) -> str:
    for layer in LAYERS:
        for pkg in sorted(layer, key=len, reverse=True):
            if pkg == "l1_pneumatic_cosim" and module != "l1_pneumatic_cosim":
                continue
            if module == pkg or module.startswith(pkg + "."):
                return pkg
    raise AssertionError(f"{module} is in no layer of tests/test_layout.py")


def layer_of(pkg: str) -> int:
    return next(i for i, layer in enumerate(LAYERS) if pkg in layer)


def test_every_module_has_a_layer(graph):
    for name in graph:
        package_of(name)


def test_imports_point_down_the_layers(graph):
    wrong = []
    for src, targets in graph.items():
        a = package_of(src)
        for dst in targets:
            if dst.startswith(SUBPACKAGES):
                continue
            b = package_of(dst)
            if b != a and layer_of(b) >= layer_of(a):
                wrong.append(f"{src} -> {dst}")
    assert not wrong, "imports against the layering:\n" + "\n".join(sorted(wrong))


def test_no_import_cycle(graph):
    g = {k: {d for d in v if d in graph} for k, v in graph.items()}
    state: dict[str, int] = {}

    def visit(node, path):
        state[node] = 1
        for nxt in sorted(g[node]):
            if state.get(nxt) == 1:
                cycle = path[path.index(nxt):] + [nxt]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for node in sorted(g):
        if node not in state:
            visit(node, [node])


def test_research_and_tools_are_imported_by_the_cli_only(graph):
    wrong = [f"{src} -> {dst}" for src, targets in graph.items() for dst in targets
             if dst.startswith(RESEARCH) and not src.startswith(RESEARCH) and src not in ("l1_pneumatic_cosim.cli",)]
    assert not wrong, "\n".join(wrong)
    references = [*ROOT.joinpath("controller").rglob("*.py"), *ROOT.joinpath("plant").rglob("*.py")]
    wrong = {str(p): foreign_imports(p) for p in references if "experimental" in p.read_text() or foreign_imports(p)}
    assert not wrong, wrong


REFERENCES = ("l1_pneumatic_cosim.controller", "l1_pneumatic_cosim.plant")


def foreign_imports(path: Path) -> list[str]:
    """What a Python reference imports of the project beyond the references themselves (they
    stand alone: nothing of the master or its tools)."""
    return sorted(m for m in imports_of(path) if m.split(".")[0] == "l1_pneumatic_cosim" and not m.startswith(REFERENCES))


def test_foreign_imports_sees_a_reference_importing_the_master(tmp_path):
    src = tmp_path / "model.py"
    src.write_text("from .params import PlantParams\n"
                   "def f():\n    from l1_pneumatic_cosim.study import tracking\n    import l1_pneumatic_cosim\n")
    assert foreign_imports(src) == ["l1_pneumatic_cosim", "l1_pneumatic_cosim.study.tracking"]


def test_the_public_api():
    import l1_pneumatic_cosim
    from l1_pneumatic_cosim import CoSimulation, CosimError, Scenario, build_fmus, run_closed_loop  # noqa: F401
    assert set(l1_pneumatic_cosim.__all__) >= {"Scenario", "run_closed_loop", "build_fmus", "CoSimulation", "CosimError"}


def test_the_graph_sees_imports_inside_functions(tmp_path):
    src = tmp_path / "m.py"
    src.write_text("def f():\n    from l1_pneumatic_cosim.study import tracking\n    from l1_pneumatic_cosim.loop import Scenario\n")
    assert imports_of(src) == {"l1_pneumatic_cosim.study.tracking", "l1_pneumatic_cosim.loop"}
