"""Every example the README and the docs it leads to (docs/usage.md, docs/toolchains.md,
docs/design.md) mark with `<!-- example -->` (the code block after the marker) runs and is
healthy with the controller it names; so are the examples of `--set`/`--at` in --help and the
command lines of `cosim sweep --help` (every run of each example sweep healthy)."""
from __future__ import annotations

import re
import shlex
from pathlib import Path

import numpy as np
import pytest

from l1_pneumatic_cosim.argtypes import parameter_options
from l1_pneumatic_cosim.cli import main
from l1_pneumatic_cosim.recording import read_json
from l1_pneumatic_cosim.sweep import read_csv_table
from l1_pneumatic_cosim.sweep.command import HELP as SWEEP_HELP

from test_readme import DOCUMENTS

MARKER = "<!-- example -->"
#: the FMU folder the examples name (the default one); the tests run them on the session's
DEFAULT_FMU_DIR = "~/.cache/l1-pneumatic-cosim/fmus"


def marked_blocks(text: str) -> list[tuple[str, str]]:
    """(language, code) of each fenced block right after a MARKER line."""
    return re.findall(re.escape(MARKER) + r"\s*\n```(\w+)\n(.*?)\n```", text, flags=re.S)


def command_lines(code: str) -> list[list[str]]:
    """The `python -m l1_pneumatic_cosim ...` lines of a shell block (continuations joined, comments dropped)."""
    lines = code.replace("\\\n", " ").splitlines()
    words = [shlex.split(line, comments=True) for line in lines if line.strip().startswith("python -m l1_pneumatic_cosim ")]
    return [w[3:] for w in words]


TEXTS = {doc: doc.read_text() for doc in DOCUMENTS}
#: (document, language, code) of every marked block, the README's first, each document's in order
MARKED = [(doc, lang, code) for doc, text in TEXTS.items() for lang, code in marked_blocks(text)]
BLOCKS = [(lang, code) for _, lang, code in MARKED]
SHELL = [cmd for lang, code in BLOCKS if lang in ("sh", "bash") for cmd in command_lines(code)]
COMMANDS = [cmd for cmd in SHELL if cmd[0] != "sweep"]
#: the example sweeps: the README's marked ones and those of `cosim sweep --help`, each once
SWEEPS = list({tuple(cmd): cmd for cmd in [*(c for c in SHELL if c[0] == "sweep"),
                                           *command_lines(SWEEP_HELP)]}.values())
PYTHON = [(doc, code) for doc, lang, code in MARKED if lang == "python"]


def test_the_readme_marks_examples():
    assert len(COMMANDS) >= 3 and len(PYTHON) >= 2
    assert len(SWEEPS) >= 3 and all(len(c) > 3 for c in SWEEPS)   # the docs' and the help's, parsed whole
    for doc, text in TEXTS.items():                   # every marker is followed by a block
        markers = re.findall(rf"^{re.escape(MARKER)}$", text, flags=re.M)   # a marker is a line of its own
        assert len(markers) == len(marked_blocks(text)), doc.name
    assert {doc.name for doc, _, _ in MARKED} >= {"README.md", "usage.md", "toolchains.md"}


def _out_of(argv: list[str]) -> str:
    return argv[argv.index("--out") + 1]


@pytest.fixture
def in_tmp(tmp_path, monkeypatch, fmu_dir):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("COSIM_FMU_DIR", str(fmu_dir))
    return tmp_path


@pytest.mark.slow       # over a second: an end-to-end run
def test_every_marked_command_runs_healthy(in_tmp, capsys):
    for argv in COMMANDS:        # in order: a --replay reads what an earlier line wrote
        assert argv[0] == "run", f"only `run` examples are checked here: {argv}"
        assert main(argv) == 0, argv
        err = capsys.readouterr().err
        assert "unhealthy" not in err, (argv, err)
        metrics = read_json(in_tmp / _out_of(argv) / "metrics.json")
        assert metrics["health"]["healthy"], (argv, metrics["health"])
        if "--replay" in argv:
            original = argv[argv.index("--replay") + 1]
            again = (in_tmp / _out_of(argv) / "result.csv").read_bytes()
            assert again == (in_tmp / Path(original).parent / "result.csv").read_bytes()


def test_every_marked_python_block_runs_healthy(in_tmp, capsys, fmu_dir):
    """A block that runs the closed loop gives healthy runs; one that loads an FMU file itself
    (docs/toolchains.md's fmpy example) runs on the session's FMU folder."""
    for doc, code in PYTHON:
        scope: dict = {}
        exec(compile(code.replace(DEFAULT_FMU_DIR, str(fmu_dir)), str(doc), "exec"), scope)
        capsys.readouterr()
        results = [v for v in scope.values() if hasattr(v, "health") and hasattr(v, "request")]
        if "run_closed_loop" in code:
            assert results and all(r.health["healthy"] for r in results), [r.health for r in results]
        else:                                          # fmpy's results: finite, and as long as asked
            arrays = [v for v in scope.values() if isinstance(v, np.ndarray) and v.dtype.names]
            assert arrays and all(np.isfinite(a["y"]).all() and a["time"][-1] > 1.9 for a in arrays)


@pytest.mark.slow       # over a second: an end-to-end run
def test_the_help_examples_are_healthy(in_tmp, capsys):
    text = " ".join(a.help for a in parameter_options()._actions if a.help)
    sets = re.findall(r"(?<![:\w.])((?:plant|controller)\.\w+=[^\s,)]+)", text)
    ats = re.findall(r"\b(\d+(?:\.\d+)?:(?:plant|controller)\.\w+=[^\s,)]+)", text)
    assert sets and ats
    for i, args in enumerate([["--set", x] for x in sets] + [["--at", x] for x in ats]):
        item = args[1]
        assert main(["run", *args, "--out", f"h{i}"]) == 0
        assert read_json(in_tmp / f"h{i}" / "metrics.json")["health"]["healthy"], item
    capsys.readouterr()


def _size(argv: list[str]) -> int:
    """The number of runs a sweep example makes, roughly: its samples, or 1."""
    return int(argv[argv.index("--samples") + 1]) if "--samples" in argv else 1


@pytest.mark.parametrize("argv", [pytest.param(a, marks=[pytest.mark.slow] if _size(a) > 20 else [],
                                               id=" ".join(a[:4])) for a in SWEEPS])
@pytest.mark.slow       # over a second: an end-to-end run
def test_every_example_sweep_runs_healthy(in_tmp, capsys, argv):
    assert main([*argv, "--no-progress"]) == 0, argv
    capsys.readouterr()
    out = in_tmp / (_out_of(argv) if "--out" in argv else "out/sweep")
    rows = read_csv_table(out / "sweep.csv")
    assert rows and all(r["healthy"] is True for r in rows), [
        (r["run"], r["health_issue"]) for r in rows if r["healthy"] is not True]
