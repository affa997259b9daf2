"""The package draws its figures without pyplot (l1_pneumatic_cosim.figure): a figure maker writes
a PNG of its figure size x DPI and leaves the caller's matplotlib backend as it was, so that a
Jupyter or interactive session that calls one keeps its own; no module may bring pyplot back."""
from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

from l1_pneumatic_cosim import figure

ROOT = Path(__file__).resolve().parent.parent
PNG = b"\x89PNG\r\n\x1a\n"


def _png_size(path: Path) -> tuple[int, int]:
    assert path.read_bytes()[:8] == PNG
    with Image.open(path) as im:
        return im.size


def test_save_writes_a_png_of_figsize_times_dpi_into_a_new_folder(tmp_path):
    fig, (a, b) = figure.subplots(1, 2, figsize=(4, 3), sharey=True)
    a.plot([0, 1], [0, 1], color=figure.colormap("viridis")(0.5))
    assert b.get_shared_y_axes().joined(a, b)
    path = figure.save(fig, tmp_path / "new" / "f.png")
    assert path == tmp_path / "new" / "f.png"
    assert _png_size(path) == (4 * figure.DPI, 3 * figure.DPI)


@pytest.mark.parametrize("suffix", ["png", "svg", "pdf"])
def test_a_reproducible_figure_has_the_same_bytes_at_every_save_and_no_version_stamp(tmp_path, suffix):
    import matplotlib

    def draw():
        fig, ax = figure.subplots(figsize=(2, 1))
        ax.plot([0, 1], [0, 1])
        ax.set_clip_on(True)
        return fig
    first = figure.save(draw(), tmp_path / f"a.{suffix}", reproducible=True).read_bytes()
    second = figure.save(draw(), tmp_path / f"b.{suffix}", reproducible=True).read_bytes()
    assert first == second
    assert matplotlib.__version__.encode() not in first
    assert matplotlib.rcParams["svg.hashsalt"] is None            # the salt is the save's only
    stamped = figure.save(draw(), tmp_path / f"c.{suffix}").read_bytes()
    assert matplotlib.__version__.encode() in stamped               # what reproducible leaves out


#: run in a fresh interpreter under a backend that is not Agg (svg: headless), as a user's would be
MAKERS = """
import json, sys
import numpy as np
import matplotlib
from l1_pneumatic_cosim import figure
from l1_pneumatic_cosim.study import tracking
from l1_pneumatic_cosim.sweep.report import plot_summary

out = sys.argv[1]
fig, ax = figure.subplots(figsize=(2, 1))
figure.save(fig, out + "/helper.png")
rows = [{"trajectory": "0.2pi", "F_amp": 200.0, "K": k, "mean_abs_e": 1e-4 * k, "du_rms": 1e-2, "finite": True}
        for k in (1.0, 2.0)]
plot_summary(rows, ["K"], out + "/summary.png", title="tiny")
t = np.linspace(0, 15, 100)
tracking.simulate = lambda spec, record: {"signals": {"t": t, "e": 1e-4 * np.sin(t), "u": np.cos(t)}}
tracking._trace_plot([("a", None)], out + "/trace.png")
# pyplot first: get_backend() may import it to resolve an automatic backend
print(json.dumps({"pyplot": "matplotlib.pyplot" in sys.modules, "backend": matplotlib.get_backend()}))
"""


@pytest.mark.slow
def test_figure_makers_leave_the_users_backend_and_load_no_pyplot(tmp_path):
    proc = subprocess.run([sys.executable, "-c", MAKERS, str(tmp_path)], capture_output=True, text=True,
                          env=dict(os.environ, MPLBACKEND="svg"), timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    state = json.loads(proc.stdout.splitlines()[-1])
    assert state == {"pyplot": False, "backend": "svg"}
    assert _png_size(tmp_path / "helper.png") == (2 * figure.DPI, 1 * figure.DPI)
    assert _png_size(tmp_path / "summary.png") == (int(5.6 * figure.DPI), int(7.6 * figure.DPI))   # one swept axis
    assert _png_size(tmp_path / "trace.png") == (int(11 * figure.DPI), int(6.5 * figure.DPI))


def _pyplot_uses(source: str) -> list[str]:
    """Where source code imports pyplot or calls matplotlib.use (inside functions too)."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [f"line {node.lineno}: import {a.name}" for a in node.names
                      if a.name.startswith("matplotlib.pyplot")]
        elif isinstance(node, ast.ImportFrom) and node.module and (
                node.module.startswith("matplotlib.pyplot")
                or (node.module == "matplotlib" and any(a.name == "pyplot" for a in node.names))):
            found.append(f"line {node.lineno}: from {node.module} import ...")
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "use"
              and isinstance(node.func.value, ast.Name) and node.func.value.id == "matplotlib"):
            found.append(f"line {node.lineno}: matplotlib.use(...)")
    return found


def test_no_module_imports_pyplot_or_switches_the_backend():
    sources = [p for folder in ("cosim", "plant", "controller") for p in (ROOT / folder).rglob("*.py")]
    assert len(sources) > 50
    wrong = [f"{p.relative_to(ROOT)} {use}" for p in sources for use in _pyplot_uses(p.read_text())]
    assert not wrong, "draw with l1_pneumatic_cosim.figure instead:\n" + "\n".join(wrong)


def test_the_static_check_sees_every_way_in():
    source = ("import matplotlib\nmatplotlib.use('Agg')\nimport matplotlib.pyplot as plt\n"
              "def f():\n    from matplotlib import pyplot\n")
    assert sorted(_pyplot_uses(source)) == ["line 2: matplotlib.use(...)", "line 3: import matplotlib.pyplot",
                                            "line 5: from matplotlib import ..."]
