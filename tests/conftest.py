"""Shared fixtures: the FMUs are built once per test session into a temporary folder."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from l1_pneumatic_cosim.fmu import build


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    if os.environ.get("COSIM_FMU_DIR"):  # prebuilt FMUs, e.g. the --sanitize build of tests/test_sanitizers.py
        return Path(os.environ["COSIM_FMU_DIR"])
    out = tmp_path_factory.mktemp("fmus")
    for fmu in build.build_all(out):
        assert fmu.compiler_output.strip() == "", f"compiler warnings for {fmu.name}:\n{fmu.compiler_output}"
    return out


@pytest.fixture(scope="session")
def plant_fmu(fmu_dir):
    return fmu_dir / "PneumaticActuator.fmu"


@pytest.fixture(scope="session")
def l1_fmu(fmu_dir):
    return fmu_dir / "L1FuzzyController.fmu"


@pytest.fixture(scope="session")
def pid_fmu(fmu_dir):
    return fmu_dir / "PIDController.fmu"
