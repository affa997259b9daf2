"""The one custom build step of l1-pneumatic-cosim (the metadata is in pyproject.toml): a wheel
carries the built FMUs.

- build_py copies the packages as usual, then, for a wheel, builds the six FMUs (the three models in
  FMI 2.0 and 3.0; linux64, and win64 where x86_64-w64-mingw32-gcc is installed; sources inside)
  into the package's fmus/ folder with its manifest.json (l1_pneumatic_cosim.fmu.store.build_packaged: the FMU
  folder's layout, where l1_pneumatic_cosim.fmu.store.packaged_fmu_dir finds them). The build imports the
  package from the build folder, so the FMUs are made from exactly the C sources the wheel ships,
  and their documentation/ from the repository's docs/model.md and LICENSE, as `cosim build`'s.
  It needs a C compiler; without one the wheel build stops with "no C compiler found".
- bdist_wheel tags the wheel with the platforms of the FMUs' binaries (manylinux2014 x86_64, the
  glibc 2.17 baseline the Linux binaries are built for, and win_amd64 with the mingw build), since
  the Python code is pure but the FMUs are not.
- An editable install (pip install -e .) builds no FMU (setuptools sets build_py.editable_mode):
  it stays as fast as before and its FMUs come from the FMU cache, built on first use. So does a
  wheel build with COSIM_WHEEL_FMUS=0 (a pure-Python wheel, as before).

build_backend/fmu_backend.py (pyproject.toml's build backend, setuptools' own otherwise) asks for
the packages the FMU build imports for wheel builds only.
"""
from __future__ import annotations

import json
import os
import platform
import shutil
import subprocess
import sys
from pathlib import Path

from setuptools import find_packages, setup
from setuptools.command.build_py import build_py

try:
    from setuptools.command.bdist_wheel import bdist_wheel
except ImportError:          # setuptools < 70.1
    from wheel.bdist_wheel import bdist_wheel

#: the import package that carries the FMUs (its fmus/ folder) and the one with the C sources
PACKAGE, SOURCES_PACKAGE = "l1_pneumatic_cosim", "l1_pneumatic_cosim/fmu_src"
#: the import packages and the repository folders they are made from (setuptools package-dir);
#: the subpackages of each folder come along under its name
PACKAGE_DIRS = {"l1_pneumatic_cosim": "cosim", "l1_pneumatic_cosim.plant": "plant", "l1_pneumatic_cosim.controller": "controller",
                "l1_pneumatic_cosim.fmu_src": "fmu_src"}
FMUS = "fmus"
MANIFEST = "manifest.json"
ROOT = Path(__file__).resolve().parent
#: the repository's files that the FMUs' documentation/ is made from (cosim/fmu/documentation.py)
DOCUMENTATION = ("docs/model.md", "LICENSE")


def _wants_fmus() -> bool:
    return os.environ.get("COSIM_WHEEL_FMUS", "1") != "0"


class BuildPyWithFMUs(build_py):
    """build_py, then the FMUs into <build_lib>/l1_pneumatic_cosim/fmus/ (not for an editable install)."""

    def run(self):
        super().run()
        if self.editable_mode:
            return
        lib = Path(self.build_lib).resolve()
        out = lib / PACKAGE / FMUS
        shutil.rmtree(out, ignore_errors=True)          # nothing of an earlier build stays
        if not _wants_fmus():
            return
        code = ("import sys; sys.path.insert(0, sys.argv[1]); "
                f"from {PACKAGE}.fmu import store; "
                "store.build_packaged(sys.argv[2], version=sys.argv[3], log=print)")
        print(f"building the FMUs into {out}", flush=True)
        # the FMUs' documentation/ renders docs/model.md and LICENSE, which l1_pneumatic_cosim.fmu.documentation
        # finds beside the package folder: there for the build only, never in the wheel
        borrowed = [lib / rel for rel in DOCUMENTATION if (ROOT / rel).is_file() and not (lib / rel).exists()]
        try:
            for target in borrowed:
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(ROOT / target.relative_to(lib), target)
            # a fresh interpreter that imports the built copy first (-B: no __pycache__ in the wheel;
            # PYTHONPATH is kept: pip's isolated build environment is set up through it)
            subprocess.run([sys.executable, "-B", "-c", code, str(lib), str(out), self.distribution.get_version()],
                           check=True, cwd=ROOT)
        finally:
            for target in borrowed:
                target.unlink(missing_ok=True)
            if (lib / "docs").is_dir() and not any((lib / "docs").iterdir()):
                (lib / "docs").rmdir()
        for header in (lib / SOURCES_PACKAGE).glob("*/variables.h"):
            header.unlink()       # generated beside the sources for editors; never shipped

    def get_outputs(self, include_bytecode=1):
        outputs = super().get_outputs(include_bytecode)
        folder = Path(self.build_lib) / PACKAGE / FMUS
        if not self.editable_mode and folder.is_dir():
            outputs += [str(p) for p in sorted(folder.rglob("*")) if p.is_file()]
        return outputs


def platform_tag(manifest: dict) -> str | None:
    """The wheel's platform tag from the FMUs' binaries; None: the default (no FMUs)."""
    platforms = {p for f in manifest.get("fmus", []) for p in f.get("platforms", [])}
    tags = []
    if "linux64" in platforms:
        machine = platform.machine().lower()
        if platform.libc_ver()[0] == "glibc" and machine == "x86_64":
            tags += ["manylinux_2_17_x86_64", "manylinux2014_x86_64"]
        else:
            tags.append(f"linux_{machine}")
    if "win64" in platforms:
        tags.append("win_amd64")
    return ".".join(tags) or None


class BdistWheelWithFMUs(bdist_wheel):
    """bdist_wheel whose platform tag names the platforms of the packaged FMUs' binaries."""

    def get_tag(self):
        impl, abi, plat = super().get_tag()
        manifest = Path(self.get_finalized_command("build_py").build_lib) / PACKAGE / FMUS / MANIFEST
        if manifest.is_file():
            plat = platform_tag(json.loads(manifest.read_text())) or plat
            impl, abi = "py3", "none"
        return impl, abi, plat


def packages() -> list[str]:
    """Every import package: each of PACKAGE_DIRS and the packages in its folder."""
    found = []
    for name, folder in PACKAGE_DIRS.items():
        found += [name] + [f"{name}.{sub}" for sub in find_packages(folder)]
    return found


setup(packages=packages(), package_dir=PACKAGE_DIRS,
      cmdclass={"build_py": BuildPyWithFMUs, "bdist_wheel": BdistWheelWithFMUs})
