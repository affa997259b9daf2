"""Text that cannot go stale silently: every repository path and every module of this project
named in the README, docs/*.md, and the docstrings and comments of the Python and C sources
exists (a file, a folder, or a module with the attribute named after it).

What counts as a reference (an extractor that errs on the side of silence, so that it can run
on prose):
- a path that starts with one of the repository's top-level folders (`cosim/loop/scenario.py`,
  fmu_src/common/, tests/test_layout.py) or is a top-level file (README.md, pyproject.toml), with
  or without backticks, ending in a file name or a folder;
- a dotted name that starts with a package of the repository (l1_pneumatic_cosim.master.kernel,
  l1_pneumatic_cosim.plant.model.rhs): the longest prefix that is a module must exist, and what follows it must be
  one name defined at the top level of that module (what follows that name, the attribute of
  a class, is not checked). `plant` and `controller` are also the master's role names
  (`plant.M` is the plant FMU's parameter M), so a dotted name starting with them counts only
  when its second part is a module of that package.
Skipped: URLs, paths with placeholders (<Name>, {x}, *, ..., DIR), paths under generated
folders (out/, build/, the cache), and file names without a folder (model.c means each
model's)."""
from __future__ import annotations

import ast
import io
import re
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TOP_FOLDERS = ("cosim", "fmu_src", "plant", "controller", "tests", "docs", ".ci")
TOP_FILES = ("README.md", "pyproject.toml")
PACKAGES = ("cosim", "plant", "controller", "fmu_src")
ROLES = ("plant", "controller")  # packages whose names are also the master's FMU roles
GENERATED = ("out/", "build/", "dist/")  # written by the commands, never committed

PATH = re.compile(r"(?<![\w./~-])((?:%s)/[\w./-]*)" % "|".join(re.escape(t) for t in TOP_FOLDERS))
TOP_FILE = re.compile(r"(?<![\w./-])(%s)(?![\w/-])" % "|".join(re.escape(t) for t in TOP_FILES))
IMPORT_PACKAGE = "l1_pneumatic_cosim"  # the one import package; its subpackages are the folders above
DOTTED = re.compile(r"(?<![\w./-])((?:%s)(?:\.[A-Za-z_]\w*)+)" % IMPORT_PACKAGE)
URL = re.compile(r"\w+://\S+")
PLACEHOLDER = re.compile(r"[<>{}*]|\.\.\.|\bDIR\b|\bX\b|\bN\b")


def documents() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def sources() -> list[Path]:
    files = [p for folder in PACKAGES + ("tests",) for p in sorted((ROOT / folder).rglob("*"))
             if p.suffix in (".py", ".c", ".h") and "__pycache__" not in p.parts]
    return files + [ROOT / ".ci" / "run"]


def python_prose(text: str) -> str:
    """Comments and docstrings of a Python file (strings that stand alone as statements)."""
    parts = [tok.string for tok in tokenize.generate_tokens(io.StringIO(text).readline)
             if tok.type == tokenize.COMMENT]
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
            parts.append(node.value.value)
    return "\n".join(parts)


def c_prose(text: str) -> str:
    return "\n".join(re.findall(r"/\*.*?\*/|//[^\n]*", text, flags=re.S))


def shell_prose(text: str) -> str:
    return "\n".join(line for line in text.splitlines() if line.lstrip().startswith("#"))


def prose(path: Path) -> str:
    text = path.read_text()
    if path.suffix == ".py":
        return python_prose(text)
    if path.suffix in (".c", ".h"):
        return c_prose(text)
    if path.suffix == ".md":
        return text
    return shell_prose(text)


def references(text: str) -> set[str]:
    text = URL.sub(" ", text)
    found = set()
    for m in PATH.finditer(text):
        ref = m.group(1).rstrip(".-")
        rest = text[m.end():m.end() + 1]
        if PLACEHOLDER.search(ref + rest) or any(ref.startswith(g) for g in GENERATED):
            continue
        found.add(ref)
    found.update(m.group(1) for m in TOP_FILE.finditer(text))
    for m in DOTTED.finditer(text):
        name = m.group(1).rstrip(".")
        parts = name.split(".")
        if parts[0] in ROLES and _module_file(parts[:2]) is None:
            continue                                   # role.variable, e.g. plant.M
        if not PLACEHOLDER.search(text[m.end():m.end() + 1]):
            found.add(name)
    return found


def _folder(dotted: list[str]) -> Path:
    """The repository path of a dotted module name (setup.py's PACKAGE_DIRS)."""
    if dotted[:1] != [IMPORT_PACKAGE]:
        return ROOT.joinpath(*dotted)
    if len(dotted) > 1 and dotted[1] in ("plant", "controller", "fmu_src"):
        return ROOT.joinpath(*dotted[1:])
    return ROOT.joinpath("cosim", *dotted[1:])


def _module_file(dotted: list[str]) -> Path | None:
    base = _folder(dotted)
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _top_level_names(module: Path) -> set[str]:
    names = set()
    for node in ast.parse(module.read_text()).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names.update(t.id for t in targets if isinstance(t, ast.Name))
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names.update((a.asname or a.name).split(".")[0] for a in node.names)
    # a package's lazy public names (module __getattr__ over a literal table in __all__)
    names.update(name for name in _lazy_names(module))
    return names


def _lazy_names(module: Path) -> set[str]:
    """The string keys of the top-level dict literals of a module that defines __getattr__."""
    tree = ast.parse(module.read_text())
    if not any(isinstance(n, ast.FunctionDef) and n.name == "__getattr__" for n in tree.body):
        return set()
    out = set()
    for node in tree.body:
        if isinstance(node, ast.Assign) and isinstance(node.value, (ast.Dict, ast.List)):
            items = node.value.keys if isinstance(node.value, ast.Dict) else node.value.elts
            out.update(k.value for k in items if isinstance(k, ast.Constant) and isinstance(k.value, str))
    return out


def exists(ref: str) -> bool:
    if "/" in ref or ref in TOP_FILES:
        return (ROOT / ref).exists()
    if ref.split(".")[-1] in ("py", "md", "c", "h", "toml", "json", "csv", "png"):
        return (ROOT / ref).exists()                   # a file name that happens to be dotted
    parts = ref.split(".")
    for n in range(len(parts), 0, -1):
        module = _module_file(parts[:n])
        if module is None:
            if _folder(parts[:n]).is_dir() and n == len(parts):
                return True                            # a package folder without __init__.py
            continue
        rest = parts[n:]
        if not rest:
            return True
        return rest[0] in _top_level_names(module)
    return False


def missing_in(path: Path) -> list[str]:
    return sorted(ref for ref in references(prose(path)) if not exists(ref))


@pytest.mark.parametrize("path", documents() + sources(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_named_path_and_module_exists(path):
    assert missing_in(path) == []


def test_the_extractor_finds_what_it_should_and_skips_what_it_should():
    text = """See `cosim/loop/scenario.py` and fmu_src/common/, l1_pneumatic_cosim.master.kernel.Failure and
    l1_pneumatic_cosim.plant.model.rhs; not https://github.com/x/cosim/y.py, out/paper/tables.md, cosim/<name>.py,
    docs/*.md, model.c, nor the parameters plant.M and controller.Gamma. README.md and
    pyproject.toml are files."""
    assert references(text) == {"cosim/loop/scenario.py", "fmu_src/common/", "l1_pneumatic_cosim.master.kernel.Failure",
                                "l1_pneumatic_cosim.plant.model.rhs", "README.md", "pyproject.toml"}
    assert exists("cosim/loop/scenario.py") and exists("fmu_src/common/") and exists("l1_pneumatic_cosim.plant.model.rhs")
    assert not exists("cosim/loop/no_such_module.py")
    assert not exists("l1_pneumatic_cosim.kernel.Failure")          # the module moved to l1_pneumatic_cosim.master.kernel
    assert not exists("l1_pneumatic_cosim.plant.model.no_such_function")
