"""The test sessions' own machinery (conftest.py): a cached FMU build that a running session
uses is never pruned by another session."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from conftest import _held_elsewhere, _hold

HERE = Path(__file__).resolve().parent


def _held_for_another_process(folder: Path) -> bool:
    probe = (f"import sys; from pathlib import Path; sys.path.insert(0, {str(HERE)!r}); "
             f"from conftest import _held_elsewhere; sys.exit(0 if _held_elsewhere(Path({str(folder)!r})) else 1)")
    return subprocess.run([sys.executable, "-c", probe]).returncode == 0


@pytest.mark.slow
def test_a_build_in_use_is_held_until_its_session_lets_go(tmp_path):
    build = tmp_path / "abc123"
    build.mkdir()
    assert not _held_elsewhere(build)            # no session has used it
    held = _hold(build)
    assert _held_elsewhere(build) and _held_for_another_process(build)
    held.close()
    assert not _held_elsewhere(build) and not _held_for_another_process(build)
