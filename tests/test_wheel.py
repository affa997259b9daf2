"""The wheel carries the built FMUs and runs where no C compiler is installed (issue 23, part 3):
the FMU folder's order with packaged FMUs, `cosim fmus --copy-to`, the build backend's wheel-only
requirements, and (slow) a wheel built, installed in a fresh venv and run with no compiler on PATH."""
from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest
from setuptools import build_meta

from l1_pneumatic_cosim.cli import main
from l1_pneumatic_cosim.fmu import store

ROOT = Path(__file__).resolve().parent.parent
FMU_NAMES = sorted(f"{m}.fmu" for m in store.MODELS)


def _fmu_files(folder: Path) -> list[str]:
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*.fmu"))


# --- cosim fmus --copy-to ---------------------------------------------------------------------

def test_copy_to_a_folder_for_a_toolchain(fmu_dir, tmp_path, capsys):
    target = tmp_path / "toolchain" / "fmus"
    assert main(["fmus", "--fmu-dir", str(fmu_dir), "--no-build", "--copy-to", str(target)]) == 0
    out = capsys.readouterr().out
    assert f"FMU folder: {fmu_dir} (--fmu-dir)" in out and f"copied 6 FMUs to {target}" in out
    assert _fmu_files(target) == FMU_NAMES + [f"fmi3/{n}" for n in FMU_NAMES]
    for copy in target.rglob("*.fmu"):
        assert copy.read_bytes() == (fmu_dir / copy.relative_to(target)).read_bytes()
    assert not [p for p in target.rglob("*") if p.name.endswith(".tmp")]
    # one version only; the FMU folder itself is refused
    assert main(["fmus", "--fmu-dir", str(fmu_dir), "--no-build", "--fmi", "3", "--copy-to", str(tmp_path / "v3")]) == 0
    assert _fmu_files(tmp_path / "v3") == [f"fmi3/{n}" for n in FMU_NAMES]
    capsys.readouterr()
    assert main(["fmus", "--fmu-dir", str(fmu_dir), "--no-build", "--copy-to", str(fmu_dir)]) == 1
    assert "is the FMU folder itself" in capsys.readouterr().err


def test_the_list_comes_after_every_build(fmu_dir, tmp_path, monkeypatch, capsys):
    """`cosim fmus` on a folder where FMUs are missing: every "building" line comes before the list,
    which is one piece (stdout and stderr on one terminal here)."""
    folder = tmp_path / "fmus"
    built = []

    def fake_build(name, out_dir, log=None, fmi_version=2, **kw):      # the session's FMU, copied in
        path = store._fmu_build().version_dir(out_dir, fmi_version) / f"{name}.fmu"
        path.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(store._fmu_build().version_dir(fmu_dir, fmi_version) / f"{name}.fmu", path)
        built.append((name, fmi_version))

    monkeypatch.setattr(store._fmu_build(), "build_fmu", fake_build)
    monkeypatch.setattr(sys, "stderr", sys.stdout)
    assert main(["fmus", "--fmu-dir", str(folder)]) == 0
    lines = capsys.readouterr().out.splitlines()
    listed = [i for i, line in enumerate(lines) if line.startswith("  FMI ")]
    building = [i for i, line in enumerate(lines) if line.startswith("building ")]
    assert len(built) == len(building) == len(listed) == 6
    assert max(building) < min(listed) and listed == list(range(min(listed), min(listed) + 6))


# --- the FMU folder's order with packaged FMUs ------------------------------------------------

def _fake_package(fmu_dir: Path, folder: Path, platforms=("linux64", "x86_64-linux")) -> Path:
    """A copy of the FMUs with a manifest.json, as a wheel's build_py writes them."""
    fmus = []
    for rel in _fmu_files(fmu_dir):
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(fmu_dir / rel, folder / rel)
        version = 3 if rel.startswith("fmi3/") else 2
        fmus.append({"model": Path(rel).stem, "fmi_version": version, "path": rel, "guid": "",
                     "platforms": [platforms[version - 2]], "sha256": ""})
    (folder / store.MANIFEST).write_text(json.dumps({"format": store.MANIFEST_FORMAT, "fmus": fmus}))
    return folder


@pytest.mark.skipif(not store.host_platforms(), reason="the FMUs have no binary for this platform")
def test_packaged_fmus_come_after_an_explicit_folder(fmu_dir, tmp_path, monkeypatch):
    monkeypatch.delenv(store.ENV_VAR, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    cache = tmp_path / "cache" / "l1-pneumatic-cosim" / "fmus"
    assert store.packaged_fmu_dir() is None                  # a checkout, an editable install: none
    host = store.host_platforms()
    package = _fake_package(fmu_dir, tmp_path / "site" / "fmus", (host[2], host[3]))
    monkeypatch.setattr(store, "PACKAGED_DIR", package)
    assert store.locate() == (package, "package")
    assert store.locate(tmp_path / "mine") == (tmp_path / "mine", "--fmu-dir")
    assert store.build_dir() == cache                          # cosim build never writes into the package
    monkeypatch.setenv(store.ENV_VAR, str(tmp_path / "env"))
    assert store.locate() == (tmp_path / "env", "$COSIM_FMU_DIR")
    monkeypatch.delenv(store.ENV_VAR)
    # used as they are: never rebuilt, even when older than their sources
    plant = package / "PneumaticActuator.fmu"
    os.utime(plant, (1_000_000, 1_000_000))
    paths = store.ensure_fmus(store.MODELS, fmi_version=2)
    assert paths[store.PLANT] == plant and plant.stat().st_mtime == 1_000_000
    assert store.ensure_fmus([store.L1], fmi_version=3)[store.L1] == package / "fmi3" / "L1FuzzyController.fmu"
    assert not cache.exists()
    # incomplete, or built for another platform: the cache is the folder again
    (package / "fmi3" / "PIDController.fmu").unlink()
    assert store.locate() == (cache, "cache")
    monkeypatch.setattr(store, "PACKAGED_DIR", _fake_package(fmu_dir, tmp_path / "other", ("darwin64", "x86_64-darwin")))
    assert store.locate() == (cache, "cache")


# --- the build backend --------------------------------------------------------------------------

def _backend():
    spec = importlib.util.spec_from_file_location("fmu_backend", ROOT / "build_backend" / "fmu_backend.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_only_a_wheel_build_asks_for_the_fmu_build_requirements(monkeypatch):
    backend = _backend()
    requirements = backend.fmu_build_requirements(ROOT / "pyproject.toml")
    assert any(r.startswith("fmpy") for r in requirements) and any(r.startswith("matplotlib") for r in requirements)
    # the editable install and the sdist keep setuptools' hooks: no fmpy, no FMU build
    for hook in ("get_requires_for_build_editable", "build_editable", "get_requires_for_build_sdist", "build_sdist"):
        assert getattr(backend, hook) is getattr(build_meta, hook), hook
    assert backend.get_requires_for_build_wheel is not build_meta.get_requires_for_build_wheel
    monkeypatch.setenv("COSIM_WHEEL_FMUS", "0")
    assert backend.fmu_build_requirements(ROOT / "pyproject.toml") == []


# --- the wheel, installed where no C compiler is ------------------------------------------------

def _source_copy(dest: Path) -> Path:
    """The tree a fresh clone has (tracked files, and new ones not ignored), so that an in-tree
    build leaves nothing in the checkout."""
    try:
        files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, check=True,
                               capture_output=True, text=True).stdout.split("\0")
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    for rel in filter(None, files):
        if (ROOT / rel).is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, dest / rel)
    return dest


def _no_compiler_env(tmp_path: Path, bin_dir: Path) -> dict:
    """The environment of a machine without a C compiler: PATH is the venv's bin/ (and CMake,
    which the pip package brings along with fmpy, if installed here), no CC, and empty caches."""
    tools = tmp_path / "tools"
    tools.mkdir()
    if shutil.which("cmake"):
        (tools / "cmake").symlink_to(shutil.which("cmake"))
    env = {k: v for k, v in os.environ.items()
           if k not in ("CC", "MINGW_CC", "PYTHONPATH", store.ENV_VAR, "COSIM_KERNEL", "COSIM_KERNEL_DIR")}
    env.update(PATH=f"{bin_dir}{os.pathsep}{tools}", XDG_CACHE_HOME=str(tmp_path / "cache"), MPLBACKEND="Agg")
    for name in ("cc", "gcc", "clang", "x86_64-w64-mingw32-gcc"):
        assert shutil.which(name, path=env["PATH"]) is None, name
    return env


@pytest.mark.slow       # builds a wheel (compiles the FMUs), makes a venv, runs and validates from it
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the venv layout and FMU binaries of Linux")
def test_the_wheel_runs_without_a_c_compiler(tmp_path):
    src = _source_copy(tmp_path / "src")
    dist = tmp_path / "dist"
    # no build isolation: the test environment has setuptools, wheel and the FMU build's imports
    # (an isolated `pip wheel .` fetches them, as build_backend/fmu_backend.py asks)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(dist),
                    str(src)], check=True, cwd=tmp_path)
    (wheel,) = dist.glob("*.whl")
    assert "-py3-none-manylinux" in wheel.name           # the platforms of the FMUs' binaries
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        (manifest_name,) = [n for n in names if n.endswith("/fmus/manifest.json")]
        packaged = manifest_name.rsplit("/", 1)[0]
        manifest = json.loads(z.read(manifest_name))
        assert sorted(n[len(packaged) + 1:] for n in names if n.startswith(packaged) and n.endswith(".fmu")) \
            == FMU_NAMES + [f"fmi3/{n}" for n in FMU_NAMES]
        assert {(f["model"], f["fmi_version"]) for f in manifest["fmus"]} == {(m, v) for m in store.MODELS for v in (2, 3)}
        with z.open(f"{packaged}/PneumaticActuator.fmu") as f, zipfile.ZipFile(f) as fmu:
            assert "sources/all.c" in fmu.namelist() and "binaries/linux64/PneumaticActuator.so" in fmu.namelist()
        assert any(n.endswith("fmu_src/PneumaticActuator/model.toml") for n in names)   # cosim build still works
        assert not [n for n in names if "__pycache__" in n or n.endswith("variables.h") or n.startswith("tests/")]
        assert not [n for n in names if n.endswith(".sources.sha256")]     # the manifest says what they are

    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    python = env_dir / "bin" / "python"
    # numpy, scipy, fmpy from the test environment, behind the venv's own site-packages: its folders
    # in a .pth file (system_site_packages would give the base interpreter's, which a venv's lack)
    inner = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                           check=True, capture_output=True, text=True).stdout.strip()
    outer = [p for p in sys.path if Path(p).name in ("site-packages", "dist-packages")]
    Path(inner, "test_environment.pth").write_text("".join(f"{p}\n" for p in outer))
    subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-deps", "--ignore-installed", str(wheel)],
                   check=True, cwd=tmp_path)
    env = _no_compiler_env(tmp_path, env_dir / "bin")
    work = tmp_path / "work"          # not the checkout: `python -m` imports from the current folder
    work.mkdir()

    def cosim(*args, expect=0):
        proc = subprocess.run([str(python), "-m", "l1_pneumatic_cosim", *args], cwd=work, env=env, capture_output=True,
                              text=True, timeout=600)
        assert proc.returncode == expect, f"cosim {' '.join(args)}:\n{proc.stdout}\n{proc.stderr}"
        return proc

    probe = subprocess.run([str(python), "-c", "import l1_pneumatic_cosim, sys; from l1_pneumatic_cosim import compiler; from l1_pneumatic_cosim.fmu import store; "
                            "print(l1_pneumatic_cosim.__file__); print(compiler.find_compiler()); print(store.PACKAGED_DIR)"],
                           cwd=work, env=env, capture_output=True, text=True, check=True).stdout.split("\n")
    assert Path(probe[0]).is_relative_to(env_dir) and probe[1] == "None"       # the wheel's copy; no compiler
    package_fmus = Path(probe[2])
    assert f"FMU folder: {package_fmus} (the FMUs packaged with this installation)" in cosim("fmus").stdout

    run = cosim("run", "--stop", "0.5", "--out", str(work / "run"))
    assert "building" not in run.stderr
    assert "cosim run: warning: the C stepping kernel is not available: no C compiler found" in run.stderr
    metrics = json.loads((work / "run" / "metrics.json").read_text())
    assert metrics["kernel"] == "python" and "no C compiler found" in metrics["kernel_reason"]
    assert metrics["steps"] == 500
    for fmu in metrics["request"]["fmus"].values():
        assert Path(fmu["path"]).parent == package_fmus, fmu
    assert metrics["request"]["version"] == manifest["version"]

    validate = cosim("validate")
    assert "6 of 6 FMUs passed" in validate.stdout and validate.stdout.count(str(package_fmus)) >= 6
    assert "no C compiler" in validate.stdout
    cosim("paper", "--stop", "0.05", "--no-progress", "--out", str(work / "paper"))
    paper = json.loads((work / "paper" / "metrics.json").read_text())
    assert {r["kernel"] for runs in paper.values() for r in runs.values()} == {"python"}
    assert not (tmp_path / "cache" / "l1-pneumatic-cosim" / "fmus").exists()    # nothing was built

    cosim("fmus", "--copy-to", str(work / "toolchain"))
    assert _fmu_files(work / "toolchain") == FMU_NAMES + [f"fmi3/{n}" for n in FMU_NAMES]
    assert (work / "toolchain" / "PIDController.fmu").read_bytes() == (package_fmus / "PIDController.fmu").read_bytes()
    # cosim build needs a compiler: it says so, and never touches the packaged FMUs
    build = cosim("build", expect=1).stderr
    assert build.startswith("cosim build: error: no C compiler found") and f"packaged with this installation ({package_fmus})" in build
    assert not (tmp_path / "cache" / "l1-pneumatic-cosim").exists()
