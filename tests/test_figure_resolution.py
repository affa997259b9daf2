"""Every figure the project writes is fit for a report: at least 150 dpi (the run and paper
figures, the sweep summary and the tracking study's figures alike)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from l1_pneumatic_cosim.study import tracking
from l1_pneumatic_cosim.study.grid import finish_gamma_figure


def _dpi(path: Path) -> float:
    with Image.open(path) as im:
        return min(im.info["dpi"])


def test_the_study_gamma_figure_is_150_dpi(tmp_path):
    from l1_pneumatic_cosim import figure
    fig, axes = figure.subplots(2, 2)
    for ax in axes.flat:
        ax.semilogx([1e2, 1e3], [1.0, 2.0], label="x")
    finish_gamma_figure(fig, axes, tmp_path / "g.png", legends=(axes[0, 0],))
    assert _dpi(tmp_path / "g.png") >= 149.9


def test_the_study_trace_figure_is_150_dpi(tmp_path, monkeypatch):
    t = np.linspace(0, 15, 200)
    monkeypatch.setattr(tracking, "simulate", lambda spec, record: {"signals": {"t": t, "e": 1e-4 * np.sin(t),
                                                                               "u": np.cos(t)}})
    tracking._trace_plot([("a", None), ("b", None)], tmp_path / "t.png")
    assert _dpi(tmp_path / "t.png") >= 149.9


def test_the_run_figure_is_150_dpi(tmp_path):
    from l1_pneumatic_cosim.report.plots import plot_run
    t = np.linspace(0, 1, 50)
    data = np.zeros(t.size, dtype=[(n, float) for n in ("time", "y_ref", "y", "e", "u")])
    data["time"] = t
    plot_run(data, tmp_path / "r.png", title="a long title " * 20, subtitle="s")
    assert _dpi(tmp_path / "r.png") >= 149.9
