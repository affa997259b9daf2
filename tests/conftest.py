"""Shared fixtures: the FMUs, built once for every test session with the same sources (fmu_dir)."""
from __future__ import annotations

import fcntl
import json
import os
import shutil
import tempfile
from pathlib import Path

import pytest
from filelock import FileLock

from l1_pneumatic_cosim.cache import cache_dir
from l1_pneumatic_cosim.fmu import build

#: the compiler's messages of each FMU of a cached build (they must be empty)
WARNINGS = "compiler-warnings.json"
#: the builds kept, the most recently used
KEEP = 6


@pytest.fixture(scope="session")
def fmu_dir():
    """The FMUs every test runs: built from this checkout's sources, once, into the user cache
    (l1_pneumatic_cosim.cache: ~/.cache/l1-pneumatic-cosim/test-fmus/) under the digest of
    everything they are made from (build.inputs_digest), so a session whose sources and
    compilers are those of an earlier one reuses its build, and any change builds afresh. The
    pytest-xdist workers and concurrent sessions wait on a lock, not on a clock, while one builds;
    a build a running session uses is never pruned (it holds a shared lock on it)."""
    if os.environ.get("COSIM_FMU_DIR"):  # prebuilt FMUs, e.g. the --sanitize build of tests/test_sanitizers.py
        yield Path(os.environ["COSIM_FMU_DIR"])
        return
    root = cache_dir("test-fmus")
    root.mkdir(parents=True, exist_ok=True)
    out = root / build.inputs_digest()[:20]
    with FileLock(str(root / "build.lock")):
        for abandoned in root.glob("building-*"):   # a session killed while it built
            shutil.rmtree(abandoned, ignore_errors=True)
        if not (out / WARNINGS).is_file():
            scratch = Path(tempfile.mkdtemp(prefix="building-", dir=root))
            warnings = {f"{fmu.fmi_version}/{fmu.name}": fmu.compiler_output for fmu in build.build_all(scratch)}
            (scratch / WARNINGS).write_text(json.dumps(warnings, indent=1))
            shutil.rmtree(out, ignore_errors=True)
            scratch.rename(out)          # complete or not there: a build cut short is never used
        os.utime(out)
        in_use = _hold(out)              # for the whole session: no other session prunes it meanwhile
        for stale in sorted((d for d in root.iterdir() if d.is_dir()), key=lambda d: d.stat().st_mtime)[:-KEEP]:
            if not _held_elsewhere(stale):
                shutil.rmtree(stale, ignore_errors=True)
    warnings = json.loads((out / WARNINGS).read_text())
    for name, output in warnings.items():
        assert output.strip() == "", f"compiler warnings for {name}:\n{output}"
    yield out
    in_use.close()


def _hold(folder: Path):
    """A shared lock on folder/.in-use, held as long as the returned file stays open."""
    f = open(folder / ".in-use", "a")
    fcntl.flock(f, fcntl.LOCK_SH)
    return f


def _held_elsewhere(folder: Path) -> bool:
    """Whether a running session holds folder's build (a shared lock on its .in-use)."""
    marker = folder / ".in-use"
    if not marker.is_file():
        return False
    with open(marker, "a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(f, fcntl.LOCK_UN)
    return False


@pytest.fixture(scope="session")
def plant_fmu(fmu_dir):
    return fmu_dir / "PneumaticActuator.fmu"


@pytest.fixture(scope="session")
def l1_fmu(fmu_dir):
    return fmu_dir / "L1FuzzyController.fmu"


@pytest.fixture(scope="session")
def pid_fmu(fmu_dir):
    return fmu_dir / "PIDController.fmu"
