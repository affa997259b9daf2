"""PNG figures of closed-loop results (matplotlib's Agg canvas: no display, no pyplot state).

`data` is a tidy result (l1_pneumatic_cosim.loop.tidy): fields time, y_ref, y, e, u, F_ext, p_P, p_N
and the controller diagnostics. Positions are drawn in mm and pressures in bar, as the paper.
Every figure has a title (wrapped to fit), an optional subtitle (how the run was made,
l1_pneumatic_cosim.loop.request.RunRequest.subtitle), a unit on every axis and legends outside the data.
"""
from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from l1_pneumatic_cosim import figure

MM, BAR = 1e3, 1e-5
WIDTH_IN = 10.0                    # 1500 px wide at figure.DPI
TITLE_CHARS, SUBTITLE_CHARS = 110, 150   # what fits on one line of the figure's width


def _figure(rows: int, height: float = 2.4, width: float = WIDTH_IN) -> tuple[Figure, list]:
    fig, grid = figure.subplots(rows, 1, figsize=(width, 1.0 + height * rows), layout="constrained",
                                sharex=True, squeeze=False)
    axes = grid[:, 0]
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time t (s)")
    return fig, list(axes)


def _titles(fig: Figure, title: str, subtitle: str = "", caption: str = "") -> None:
    """The title (wrapped, never clipped), the subtitle in small grey type over the top axes,
    and a caption under the axes."""
    if title:
        fig.suptitle(textwrap.fill(title, TITLE_CHARS), fontsize=10)
    if subtitle:
        fig.axes[0].set_title(textwrap.fill(subtitle, SUBTITLE_CHARS), fontsize=8, color="0.35")
    if caption:
        fig.supxlabel(textwrap.fill(caption, int(TITLE_CHARS * 1.15)), fontsize=8, ha="center", color="0.25")


def _legend(ax) -> None:
    """The legend to the right of the axes, off the data."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)


def plot_run(data: np.ndarray, path: str | Path, title: str = "", subtitle: str = "") -> Path:
    """Position and reference, tracking error, control input."""
    t = data["time"]
    fig, (a1, a2, a3) = _figure(3)
    a1.plot(t, data["y_ref"] * MM, "k:", lw=1.4, label="reference $y_r$", zorder=3)
    a1.plot(t, data["y"] * MM, "C0", lw=1.0, label="position $y$", zorder=2)
    a1.set_ylabel("position (mm)")
    _legend(a1)
    a2.plot(t, data["e"] * MM, "C3", lw=0.8)
    a2.set_ylabel("error $e$ (mm)")
    a3.plot(t, data["u"], "C2", lw=0.6)
    a3.set_ylabel("control $u$ (V)")
    _titles(fig, title, subtitle)
    return figure.save(fig, path)


def prediction_aligned(data: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_k, s_k, s_hat_k): the controller's locals are read at t_k after its update k-1, so row
    k holds s_{k-1} and the prediction s_hat_k made for sample k; s_k is in row k+1."""
    return data["time"][:-1], data["s"][1:], data["s_hat"][:-1]


FIG6_CAPTION = ("s_hat is the prediction of s made one sample (Ts = 1 ms) earlier. In the sampled-data "
                "variants 1-5 the predictor restarts from the measured s at every sample (docs/model.md "
                "section 2.6), so s_hat - s is only the one-sample change of s that the model "
                "ds/dt = -alpha s + eta - Omega_hat u did not foresee, which sigma_hat takes out at the next "
                "sample: a large s_hat beside a small s is that correction at work, not a tracking error.")


#: the paper's figures of one trace each: (number, what, file name, column, scale, colour, line width, y label)
SINGLE_TRACE_FIGURES = (
    (5, "control input", "fig05_control", "u", 1.0, "C2", 0.6, "control input $u$ (V)"),
    (7, "pressure in chamber N", "fig07_pressure_N", "p_N", BAR, "C4", 1.0, "pressure $p_N$ (bar)"),
    (8, "pressure in chamber P", "fig08_pressure_P", "p_P", BAR, "C5", 1.0, "pressure $p_P$ (bar)"),
    (9, "estimate Omega_hat of the input gain", "fig09_omega_hat", "Omega_hat", 1.0, "C0", 1.0,
     r"$\hat{\Omega}$ (m/s$^3$/V)"),
    (10, "Euclidean norm of the fuzzy estimates theta_hat", "fig10_theta_norm", "theta_norm", 1.0, "C0", 1.0,
     r"$\|\hat{\theta}\|$ (m/s$^3$)"),
)


def paper_figures(data: np.ndarray, out_dir: str | Path, suffix: str = "", title: str = "",
                  subtitle: str = "") -> list[Path]:
    """The counterparts of the paper's Figs. 3-10 for an L1 run; returns the files written,
    named figNN_<what><suffix>.png (suffix: e.g. "_0.4pi", the trajectory)."""
    out_dir = Path(out_dir)
    t = data["time"]
    tag = f" - {title}" if title else ""
    written = {}

    def page(number: int, what: str, rows: int = 1, height: float = 3.0):
        fig, axes = _figure(rows, height)
        return fig, axes, f"Fig. {number}: {what}{tag}"

    def save(number: int, fig, file: str) -> None:
        written[number] = figure.save(fig, out_dir / f"{file}{suffix}.png")

    fig, (a1, a2), name = page(3, "tracking error (top), perturbation force (bottom)", 2, 2.4)
    a1.plot(t, data["e"] * MM, "C3", lw=0.8)
    a1.set_ylabel("tracking error $e$ (mm)")
    a2.plot(t, data["F_ext"], "C1", lw=1.0)
    a2.set_ylabel("perturbation $F_{ext}$ (N)")
    _titles(fig, name, subtitle)
    save(3, fig, "fig03_error_force")

    fig, (ax,), name = page(4, "position and reference")
    ax.plot(t, data["y_ref"] * MM, "k:", lw=1.4, label="reference $y_r$", zorder=3)
    ax.plot(t, data["y"] * MM, "C0", lw=1.0, label="position $y$", zorder=2)
    ax.set_ylabel("position (mm)")
    _legend(ax)
    _titles(fig, name, subtitle)
    save(4, fig, "fig04_position")

    fig, (ax,), name = page(6, "filtered tracking error s and its one-sample prediction s_hat")
    tk, s, s_hat = prediction_aligned(data)
    ax.plot(tk, s_hat, "C1", lw=0.6, alpha=0.8, label=r"prediction $\hat{s}$", zorder=2)
    ax.plot(tk, s, "C0", lw=1.2, label="$s$", zorder=3)
    ax.set_ylabel("s, $\\hat{s}$ (m/s$^2$)")
    _legend(ax)
    _titles(fig, name, subtitle, FIG6_CAPTION)
    save(6, fig, "fig06_s_prediction")

    for number, what, file, column, scale, colour, lw, ylabel in SINGLE_TRACE_FIGURES:
        fig, (ax,), name = page(number, what)
        ax.plot(t, data[column] * scale, colour, lw=lw)
        ax.set_ylabel(ylabel)
        _titles(fig, name, subtitle)
        save(number, fig, file)
    return [written[n] for n in sorted(written)]


def _roughness(data: np.ndarray) -> float:
    du = np.diff(np.asarray(data["u"], dtype=float))
    return float(np.sqrt(np.mean(du * du))) if du.size else 0.0


#: line styles of the compared runs, in the order given: the first (the default) widest
STYLES = ({"lw": 2.2, "ls": "-"}, {"lw": 1.2, "ls": "--"}, {"lw": 1.0, "ls": "-."}, {"lw": 1.0, "ls": ":"})


def plot_comparison(runs: dict[str, np.ndarray], path: str | Path, title: str = "", subtitle: str = "") -> Path:
    """Tracking error and control of several controllers (label -> tidy data) on one page.
    The roughest u (a chattering run) is drawn lightest and behind the others; each run has
    its own line style, so that curves on top of each other stay visible."""
    fig, (a1, a2) = _figure(2, 2.8)
    rough = sorted(runs, key=lambda k: _roughness(runs[k]), reverse=True)
    for i, (label, data) in enumerate(runs.items()):
        depth = rough.index(label)         # 0: the roughest, drawn at the back
        style = dict(STYLES[i % len(STYLES)], color=f"C{i}", zorder=2 + depth,
                     alpha=0.45 if depth == 0 and len(runs) > 1 else 1.0)
        a1.plot(data["time"], data["e"] * MM, label=textwrap.fill(label, 45), **style)
        a2.plot(data["time"], data["u"], **dict(style, lw=style["lw"] * 0.6))
    a1.set_ylabel("error $e$ (mm)")
    a2.set_ylabel("control $u$ (V)")
    _legend(a1)
    _titles(fig, title, subtitle)
    return figure.save(fig, path)
