"""The block diagram of the closed loop (`python -m l1_pneumatic_cosim diagram`, docs/closed-loop.png): the
reference generator, the controller FMU with its observer, the plant FMU with its bench sensors,
the perturbation force, and the signals the master passes between them every 1 ms.

Drawn as the bench-sensing loop (`--sensing bench`): the controller is given the reference, the
position y (1 um resolution) and the chamber pressures p_P, p_N (200 Pa rms noise) and estimates
v and a with its observer; the plant's exact v and a (`--sensing exact`) are the dashed option.
matplotlib patches and arrows only (Agg canvas, no pyplot state)."""
from __future__ import annotations

import sys
from pathlib import Path

DEFAULT_OUT = "docs/closed-loop.png"
HELP = "draw the closed loop's block diagram (PNG, docs/closed-loop.png)"
WIDTH_IN, HEIGHT_IN = 11.0, 6.0      # 1650 x 900 px at figure.DPI; one data unit is 0.1 in

#: the signals the diagram names (tests/test_diagram.py checks they are drawn)
SIGNALS = ("u", "y", "p_P", "p_N", "F_ext", "v", "a")

_BLUE, _GREEN, _GREY, _ORANGE = "#dbe8f6", "#dcefdc", "#f1f1f1", "#fbe3c9"


def _box(ax, x0, y0, x1, y1, color, title="", body="", *, title_size=10.5, body_size=9, lw=1.2, top=False):
    """A rounded box with a bold title and a body below it (top: a container, its title at the top edge)."""
    from matplotlib.patches import FancyBboxPatch
    ax.add_patch(FancyBboxPatch((x0, y0), x1 - x0, y1 - y0, boxstyle="round,pad=0,rounding_size=1.2",
                                fc=color, ec="0.2", lw=lw))
    xc = (x0 + x1) / 2
    if top:
        ax.text(xc, y1 - 1.0, title, ha="center", va="top", fontsize=title_size, weight="bold")
        return
    if body:
        ax.text(xc, (y0 + y1) / 2 + 1.6, title, ha="center", va="bottom", fontsize=title_size, weight="bold")
        ax.text(xc, (y0 + y1) / 2 + 1.2, body, ha="center", va="top", fontsize=body_size, linespacing=1.35)
    else:
        ax.text(xc, (y0 + y1) / 2, title, ha="center", va="center", fontsize=title_size, weight="bold")


def _arrow(ax, points, label="", at=None, *, dashed=False, color="0.1", ha="center", va="bottom", size=9.5):
    """An arrow along the polyline `points` (its head on the last segment), labelled at `at`
    (default: above the last segment's middle)."""
    from matplotlib.patches import FancyArrowPatch
    path_x, path_y = zip(*points)
    style = (0, (4, 3)) if dashed else "solid"
    if len(points) > 2:
        ax.plot(path_x[:-1], path_y[:-1], color=color, lw=1.4, ls=style, solid_capstyle="butt")
    ax.add_patch(FancyArrowPatch(points[-2], points[-1], arrowstyle="-|>", mutation_scale=14,
                                 color=color, lw=1.4, ls=style, shrinkA=0, shrinkB=0))
    if label:
        x, y = at if at is not None else ((path_x[-2] + path_x[-1]) / 2, (path_y[-2] + path_y[-1]) / 2 + 0.6)
        ax.text(x, y, label, ha=ha, va=va, fontsize=size, color=color)


def _draw_blocks(ax) -> None:
    """The reference generator, the controller FMU (the default's law, docs/model.md section 2.9,
    and its observer), the plant FMU with its bench sensors, the perturbation force."""
    _box(ax, 1, 30, 23, 42, _GREY, "reference generator", "$y_r = 50\\,\\sin(\\omega t)$ mm,\n"
         "$\\omega$ = 0.2π or 0.4π rad/s,\nand its three derivatives")
    _box(ax, 31, 8, 63, 51, _BLUE, "controller FMU\nL1FuzzyController.fmu, Ts = 1 ms", top=True)
    _box(ax, 34, 29, 60, 40, "white", "control law", "default (variant 6): fixed linear\nlaw on $s$, plus a 50 mV dither → u")
    _box(ax, 34, 13, 60, 23, "white", "observer", "estimates $\\hat v$, $\\hat a$; its model gain\nadapts to the plant (sensing = 1)")
    _arrow(ax, [(40, 29), (40, 23)], "$u$", at=(40.8, 26), ha="left", va="center")
    _arrow(ax, [(54, 23), (54, 29)], "$\\hat v$, $\\hat a$", at=(54.8, 26), ha="left", va="center")
    _box(ax, 73, 8, 107, 51, _GREEN, "plant FMU\nPneumaticActuator.fmu", top=True)
    _box(ax, 76, 29, 104, 40, "white", "servo-valve + cylinder", "states $y$, $v$, $p_P$, $p_N$\n(its own ODE solver)")
    _box(ax, 76, 12, 104, 23, _ORANGE, "bench sensors", "$y$ at 1 µm resolution,\n$p_P$, $p_N$ with 200 Pa rms noise")
    _arrow(ax, [(90, 29), (90, 23)], "$y$, $p_P$, $p_N$", at=(90.8, 26), ha="left", va="center")
    _box(ax, 86, 53.5, 106, 58, _GREY, "perturbation force $F_{ext}(t)$", title_size=9.5)


def _draw_signals(ax) -> None:
    """What the master passes between the blocks; the exact v and a, an option, dashed."""
    _arrow(ax, [(101.5, 53.5), (101.5, 40)], "$F_{ext}$, $dF_{ext}/dt$", at=(100.7, 42.4), ha="right", va="center")
    _arrow(ax, [(23, 36), (34, 36)], "$y_{ref}$ and\nderivatives", at=(28.5, 36.6), size=9)
    _arrow(ax, [(60, 35.5), (76, 35.5)], "$u$ (V)", at=(68, 36.1), size=10.5)
    # the measurements back to the controller: into the observer and the law
    _arrow(ax, [(76, 17.5), (60, 17.5)], "measured $y$, $p_P$, $p_N$", at=(68, 16.7), va="top")
    _arrow(ax, [(66, 17.5), (66, 31.5), (60, 31.5)])
    ax.plot([66], [17.5], "o", color="0.1", ms=4)
    grey = "0.45"
    _arrow(ax, [(97, 8), (97, 4), (32.5, 4), (32.5, 31.5), (34, 31.5)], dashed=True, color=grey)
    ax.text(65, 4.6, "$v$, $a$: exact sensing (option, --sensing exact: the plant's states, which no bench measures)",
            ha="center", va="bottom", fontsize=9, color=grey)


def closed_loop_figure():
    """The diagram as a matplotlib Figure (attached to an Agg canvas)."""
    from l1_pneumatic_cosim import figure
    fig = figure.new((WIDTH_IN, HEIGHT_IN))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, 110)
    ax.set_ylim(0, 62)
    ax.axis("off")
    ax.text(55, 61.2, "The closed loop: the master (fmpy) exchanges every signal at each 1 ms communication point",
            ha="center", va="top", fontsize=11.5, weight="bold")
    _draw_blocks(ax)
    _draw_signals(ax)
    return fig


def draw_closed_loop(out: str | Path = DEFAULT_OUT) -> Path:
    """Write the diagram to `out` (150 dpi; PNG, or the format of its suffix), the same bytes at
    every run (figure.save's reproducible); written under a temporary name, then renamed."""
    out = Path(out)
    from l1_pneumatic_cosim import figure
    from l1_pneumatic_cosim.recording import check_writable
    check_writable(out.parent)
    return figure.save(closed_loop_figure(), out, reproducible=True)


def cmd_diagram(args) -> int:
    print(f"wrote {draw_closed_loop(args.out)}", file=sys.stdout)
    return 0


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("diagram", help=HELP)
    p.add_argument("--out", default=DEFAULT_OUT, help=f"the file to write, in the format its suffix names: .png, .svg, .pdf (default: {DEFAULT_OUT})")
    p.set_defaults(func=cmd_diagram)
