"""The one way the package draws a figure: a matplotlib Figure on its own Agg canvas, never pyplot.

No pyplot state: the user's backend is never switched (matplotlib.use would change it under a
Jupyter or interactive session that calls a figure maker), no figure is registered anywhere, so
there is nothing to close: a figure is garbage-collected as any object. Import this module where
a figure is drawn, so that importing a study or the sweep loads no matplotlib.
"""
from __future__ import annotations

import contextlib
from pathlib import Path

import matplotlib
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from l1_pneumatic_cosim.recording import atomic_path

#: the resolution of every figure the package writes (run, paper, sweep and study figures): fit for a report
DPI = 150


def new(figsize: tuple[float, float] | None = None, **figure_kw) -> Figure:
    """A Figure on its own Agg canvas; figure_kw (dpi, layout, ...) go to the Figure."""
    fig = Figure(figsize=figsize, **figure_kw)
    FigureCanvasAgg(fig)
    return fig


def subplots(rows: int = 1, cols: int = 1, figsize: tuple[float, float] | None = None, *, layout: str | None = None,
             **subplots_kw):
    """(figure, axes) as pyplot.subplots gives them, on an Agg canvas; subplots_kw (sharex, sharey,
    squeeze, ...) go to Figure.subplots, layout (e.g. "constrained") to the Figure."""
    fig = new(figsize, layout=layout)
    return fig, fig.subplots(rows, cols, **subplots_kw)


def colormap(name: str):
    """A registered colormap by name (pyplot.get_cmap without pyplot)."""
    return matplotlib.colormaps[name]


#: per format, the metadata that stamps a file with matplotlib's version or the date
VERSION_STAMPS = {"png": ("Software",), "svg": ("Creator", "Date"), "pdf": ("Creator", "Producer", "CreationDate")}


def save(fig: Figure, path: str | Path, dpi: float | str = DPI, *, reproducible: bool = False, **savefig_kw) -> Path:
    """The figure at `path` (its folder made if missing) in the format its suffix names, as
    matplotlib reads it (.png for every figure the package writes; .svg, .pdf, ...), written all
    at once (a failed or interrupted save leaves the file as it was); returns the path. dpi
    "figure" keeps the figure's own; reproducible leaves out VERSION_STAMPS (the same figure,
    the same bytes, whatever the matplotlib version or the day); savefig_kw go to Figure.savefig."""
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    if reproducible:
        savefig_kw["metadata"] = {**dict.fromkeys(VERSION_STAMPS.get(fmt, ())), **savefig_kw.get("metadata", {})}
    # an SVG's clip-path ids are random unless salted; the setting is restored after the save
    salted = (matplotlib.rc_context({"svg.hashsalt": "l1-pneumatic-cosim"}) if reproducible and fmt == "svg"
              else contextlib.nullcontext())
    with atomic_path(path) as tmp, salted:     # tmp ends in .tmp: the format is said
        fig.savefig(tmp, dpi=dpi, format=fmt, **savefig_kw)
    return path
