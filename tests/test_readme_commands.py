"""Every command line the README and the docs it leads to (docs/usage.md, docs/toolchains.md,
docs/design.md) name (in code blocks, inline code and generated-block markers), and every one the
package's own messages tell a user to type, is one the command line accepts: the command exists,
every option it uses is one of that command's, and a line without placeholders parses whole; the
modules of `python -m l1_pneumatic_cosim.<module>` exist. The README's and docs/usage.md's command tables list
every command."""
from __future__ import annotations

import argparse
import importlib.util
import re
import shlex

import pytest

from l1_pneumatic_cosim.cli import COMMANDS, make_parser

from test_readme import DOCUMENTS, ROOT

README = (ROOT / "README.md").read_text()
USAGE = (ROOT / "docs" / "usage.md").read_text()


def readme_commands(text: str) -> list[str]:
    """The text of each `python -m l1_pneumatic_cosim ...` / `cosim ...` command: inline code spans (also
    those inside HTML comments) and the lines of fenced shell blocks (continuations joined)."""
    found = []
    for block in re.findall(r"```(?:sh|bash)\n(.*?)\n```", text, flags=re.S):
        found += [ln.strip() for ln in block.replace("\\\n", " ").splitlines()
                  if ln.strip().startswith("python -m l1_pneumatic_cosim")]
    without_blocks = re.sub(r"```.*?```", "", text, flags=re.S)
    found += re.findall(r"`((?:python -m l1_pneumatic_)?cosim(?:\.[\w.]+)? [^`]*)`", without_blocks)
    return found


def _placeholder(word: str) -> bool:
    return ("..." in word or "|" in word or word.startswith("<")
            or re.fullmatch(r"\[?[A-Z][A-Z_]*:?\]?", word) is not None)


COMMAND_LINES = [line for doc in DOCUMENTS for line in readme_commands(doc.read_text())]


def test_the_readme_names_commands():
    assert len(COMMAND_LINES) >= 20 and len(readme_commands(README)) >= 5
    assert any("study --docs --readme README.md" in c for c in readme_commands(README))


@pytest.mark.parametrize("text", [README, USAGE], ids=["README.md", "usage.md"])
def test_the_command_tables_list_every_command(text):
    table = re.search(r"\| command \| what it does \|\n((?:\|.*\n)+)", text).group(1)
    listed = {name for row in table.splitlines()[1:] for name in re.findall(r"`([\w-]+)[ `]", row.split("|")[1])}
    assert listed == set(COMMANDS)


def source_commands() -> list[str]:
    """The `python -m l1_pneumatic_cosim ...` commands quoted in the package's sources (messages, help,
    docstrings); an f-string's {field} becomes the placeholder DIR."""
    found = []
    for path in sorted((ROOT / "cosim").rglob("*.py")):
        for cmd in re.findall(r"`(python -m l1_pneumatic_cosim [^`]*)`", path.read_text()):
            found.append(re.sub(r"\{[^}]*\}", "DIR", cmd))
    return found


@pytest.mark.parametrize("line", sorted(set(COMMAND_LINES)) + sorted(set(source_commands()) - set(COMMAND_LINES)))
def test_every_readme_command_is_accepted(line):
    words = shlex.split(line.split(" | ")[0].split(" && ")[0], comments=True)
    words = words[3:] if words[:3] == ["python", "-m", "l1_pneumatic_cosim"] else words[1:] if words[0] == "cosim" else words
    if words[:2] == ["python", "-m"]:                 # python -m l1_pneumatic_cosim.<module>: a module of the package
        assert importlib.util.find_spec(words[2]) is not None, line
        return
    if not words or _placeholder(words[0]) or words[0] in ("--help", "--version"):
        return                                        # "cosim COMMAND: error: ..." and the like
    command = words[0]
    assert command in COMMANDS, f"{line}: no command {command!r}"
    parser = make_parser([command])
    sub = next(a for a in parser._actions if hasattr(a, "choices") and isinstance(a.choices, dict))
    options = sub.choices[command]._option_string_actions
    for w in words[1:]:
        name = w.strip("[]").split("=")[0]
        if name.startswith("--"):
            assert name in options, f"{line}: `{command}` has no option {name}"
            assert options[name].help != argparse.SUPPRESS, f"{line}: {name} is a deprecated name"
    # "`cosim run --set` accepts ...": an option named without its value is not a command line
    named_only = words[-1] in options and options[words[-1]].nargs != 0
    if not named_only and not any(_placeholder(w) for w in words):
        try:
            parser.parse_args(words)
        except SystemExit as e:
            assert e.code == 0, f"{line}: the command line refuses it"
