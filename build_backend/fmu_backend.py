"""pyproject.toml's build backend: setuptools' own (setuptools.build_meta), except that a wheel
build also asks for the project's dependencies (pyproject.toml's [project] dependencies), since
setup.py's FMU build imports the package: fmpy, whose FMI headers the C sources compile against,
matplotlib for the reference plot of each FMU's documentation, and the rest of what cosim imports.
An editable install and an sdist ask for setuptools only, as before, and build no FMU (see setup.py).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

from setuptools import build_meta as _setuptools
from setuptools.build_meta import *  # noqa: F401,F403  (every hook but the one below: setuptools')

if sys.version_info >= (3, 11):
    import tomllib
else:                       # build-system.requires installs it there
    import tomli as tomllib


def fmu_build_requirements(pyproject: str | os.PathLike = "pyproject.toml") -> list[str]:
    """What the FMU build of a wheel imports: the project's dependencies ([] with COSIM_WHEEL_FMUS=0)."""
    if os.environ.get("COSIM_WHEEL_FMUS", "1") == "0":
        return []
    return list(tomllib.loads(Path(pyproject).read_text())["project"]["dependencies"])


def get_requires_for_build_wheel(config_settings=None):
    return [*_setuptools.get_requires_for_build_wheel(config_settings), *fmu_build_requirements()]
