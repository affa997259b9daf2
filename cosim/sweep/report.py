"""The outputs of a sweep: its rows written as sweep.csv (`write_csv`, `write_table`, which adds
sweep.parquet when pyarrow is installed) and read back (`read_csv_table`), the columns of a
general sweep's table (`table_fields`), and its plot: mean |e| and du_rms against each swept
parameter (`plot_summary`). Every file is written under a temporary name in its folder and
renamed into place (`atomic_path`), so that an interrupted write never leaves a half file.
"""
from __future__ import annotations

import csv
import json
import textwrap
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from l1_pneumatic_cosim.loop.metrics import HEALTH_COLUMNS
from l1_pneumatic_cosim.loop.metrics import KEYS as METRIC_KEYS
from l1_pneumatic_cosim.recording import atomic_path, write_text


def write_csv(rows, path: Path, fields: Sequence[str]) -> None:
    """Rows (dicts) as CSV with the columns `fields` (others ignored), written atomically."""
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(fields), extrasaction="ignore")
        writer.writeheader()
        for r in rows:
            writer.writerow(r)


# --- the table and the summary plot --------------------------------------------------------------

RESULT_FIELDS = (*METRIC_KEYS, "finite", "wall_s", "error")
#: what each run was, after its results: every parameter set on the FMUs, the time grid, the
#: events of --at, how the inputs and FMUs ran, and the identity that --resume matches
RUN_FIELDS = ("parameters", "sensing", "stop", "step", "events", "input_derivatives", "fmi_version",
              "plant_interface", "run_id")


def table_fields(rows: Sequence[dict], parameters: Sequence[str]) -> list[str]:
    """Columns of a general sweep's table: the run's description, its parameters, the metrics,
    its health, the outcome, then what the run was (RUN_FIELDS)."""
    head = ["run"] + (["sample"] if any("sample" in r for r in rows) else [])
    return head + ["controller", "trajectory", "perturbation", "F_amp", *parameters, *METRIC_KEYS,
                   *HEALTH_COLUMNS, "finite", "wall_s", "error", *RUN_FIELDS]


def parquet_table(rows: Sequence[dict], fields: Sequence[str], metadata: Mapping | None = None):
    """The rows as a pyarrow Table (run, sample: int64; all-bool columns: bool; all-number
    columns: float64; others: string), `metadata` as JSON under the schema key b"l1_pneumatic_cosim.sweep"."""
    import pyarrow as pa
    columns = {}
    for f in fields:
        col = [r.get(f) for r in rows]
        present = [x for x in col if x is not None]
        if f in ("run", "sample"):
            columns[f] = pa.array(col, type=pa.int64())
        elif present and all(isinstance(x, (bool, np.bool_)) for x in present):
            columns[f] = pa.array(col, type=pa.bool_())
        elif present and all(isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)
                             for x in present):
            columns[f] = pa.array([None if x is None else float(x) for x in col], type=pa.float64())
        else:
            columns[f] = pa.array([None if x is None else str(x) for x in col], type=pa.string())
    table = pa.table(columns)
    if metadata:
        table = table.replace_schema_metadata({b"l1_pneumatic_cosim.sweep": json.dumps(metadata, default=str).encode()})
    return table


def write_table(rows: Sequence[dict], fields: Sequence[str], out: Path, metadata: Mapping | None = None) -> list[Path]:
    """out/sweep.csv, out/sweep.json (`metadata`: what every run shares, also without pyarrow),
    and out/sweep.parquet (with `metadata`, see parquet_table) when pyarrow is installed; each
    written atomically. Returns the files."""
    out = Path(out)
    write_csv(rows, out / "sweep.csv", fields)
    files = [out / "sweep.csv"]
    if metadata:
        files.append(write_text(out / "sweep.json", json.dumps(metadata, default=str, indent=2) + "\n"))
    try:
        import pyarrow.parquet as pq
    except ImportError:
        return files
    with atomic_path(out / "sweep.parquet") as tmp:
        pq.write_table(parquet_table(rows, fields, metadata), tmp)
    files.append(out / "sweep.parquet")
    return files


def parse_cell(key: str, v: str):
    """One cell of sweep.csv: a number as float (run, sample as int), True/False as bool, an
    empty cell as None, else the text."""
    if v is None or v == "":         # None: a short row
        return None
    if v in ("True", "False"):
        return v == "True"
    if key in ("run", "sample"):
        return int(v)
    try:
        return float(v)
    except ValueError:
        return v


def read_csv_table(path: Path) -> list[dict]:
    """sweep.csv back as dicts (cells as parse_cell reads them)."""
    with open(path, newline="") as f:
        return [{k: parse_cell(k, v) for k, v in r.items()} for r in csv.DictReader(f)]


def _is_number(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))


def _order(values) -> list:
    """Distinct values in their natural order: numbers numerically (ints and floats mixed), the
    others as text after them."""
    return sorted(set(values), key=lambda x: (0, float(x), "") if _is_number(x) else (1, 0.0, str(x)))


#: above this many distinct values of a parameter, the median line is drawn over bins
MAX_LINE_POINTS = 60
BINS = 20


def median_line(xs: Sequence, ys: Sequence[float]) -> tuple[list, list]:
    """The median of ys at each distinct x, in the order of x; above MAX_LINE_POINTS distinct
    values (random samples), the medians of x and of y over BINS groups of neighbouring points
    of about equal size."""
    xs, ys = list(xs), [float(y) for y in ys]
    distinct = _order(xs)
    if len(distinct) <= MAX_LINE_POINTS or not all(_is_number(x) for x in xs):
        return distinct, [float(np.median([y for x, y in zip(xs, ys) if x == d])) for d in distinct]
    order = sorted(range(len(xs)), key=lambda i: float(xs[i]))
    groups = np.array_split(np.array(order), min(BINS, len(order)))
    return ([float(np.median([float(xs[i]) for i in g])) for g in groups],
            [float(np.median([ys[i] for i in g])) for g in groups])


def _label(name: str, units: Mapping[str, str]) -> str:
    unit = units.get(name)
    return f"{name} ({unit})" if unit else name


def _case(row: dict) -> tuple[str, bool]:
    """A run's colour in the summary: its trajectory and whether the perturbation is on."""
    return (row.get("trajectory") or f"{row['w_over_pi']:g}pi", bool(row.get("F_amp")))


def _legend_handles(rows: Sequence[dict], cases: list, colors) -> list:
    from matplotlib.lines import Line2D
    handles = [Line2D([], [], color=colors(c % 10), marker=".", label=f"{traj}, {'F on' if pert else 'F off'}")
               for c, (traj, pert) in enumerate(cases)]
    if any(r.get("healthy") is False and r.get("finite") for r in rows):
        handles.append(Line2D([], [], color="0.3", marker="x", ls="none", label="unhealthy run"))
    handles.append(Line2D([], [], color="0.3", ls="-", label="median over the other parameters"))
    return handles


def _plot_parameter(column, name: str, rows: Sequence[dict], cases: list, colors, log_axes: set) -> None:
    """One column of the summary: mean |e| (top) and du_rms (bottom) against the parameter `name`."""
    numeric = all(_is_number(r.get(name)) for r in rows)
    distinct = _order([r.get(name) for r in rows])
    pos = {x: (x if numeric else i) for i, x in enumerate(distinct)}
    for c, cs in enumerate(cases):
        sel = [r for r in rows if _case(r) == cs and r.get("finite")]
        if not sel:
            continue
        for ax, metric in zip(column, ("mean_abs_e", "du_rms")):
            for bad in (False, True):
                pts = [r for r in sel if (r.get("healthy") is False) == bad]
                if pts:
                    ax.plot([pos[r[name]] for r in pts], [max(r[metric], 1e-6) for r in pts],
                            "x" if bad else ".", color=colors(c % 10), alpha=0.45, ms=4 if bad else 5)
            lx, ly = median_line([r[name] for r in sel], [r[metric] for r in sel])
            ax.plot([pos.get(x, x) for x in lx], np.maximum(ly, 1e-6), "-", color=colors(c % 10), lw=1.4)
    for ax in column:
        ax.set_yscale("log")
        log_x = numeric and (name in log_axes or _spans_decades([r[name] for r in rows]))
        if log_x:
            ax.set_xscale("log")
        if not numeric:
            ax.set_xticks(range(len(distinct)), [str(x) for x in distinct])
        elif not log_x and len(distinct) <= 8 and all(float(x).is_integer() for x in distinct):
            ax.set_xticks([float(x) for x in distinct], [f"{x:g}" for x in distinct])
        ax.grid(True, which="both", alpha=0.25)


def _summary_title(rows: Sequence[dict], title: str, subtitle: str, width: float) -> str:
    """The title with the run counts, wrapped to the figure's width, and the subtitle under it."""
    n_bad = sum(1 for r in rows if not r.get("finite"))
    n_ill = sum(1 for r in rows if r.get("healthy") is False and r.get("finite"))
    counts = f"{len(rows)} runs" + (f", {n_bad} failed" if n_bad else "") + (f", {n_ill} unhealthy" if n_ill else "")
    chars = int(width * 72 / 7.5)       # characters of an 11 pt title per figure width
    head = textwrap.fill(f"{title} ({counts})" if title else counts, chars)
    if subtitle:
        head += "\n" + textwrap.fill(subtitle, int(chars * 1.2))
    return head


def plot_summary(rows: Sequence[dict], axes: Sequence[str], path: Path, title: str = "",
                 log_axes: Iterable[str] = (), units: Mapping[str, str] | None = None, subtitle: str = "",
                 window: tuple[float, float] | None = None) -> None:
    """mean |e| and du_rms (rows) against each swept parameter (columns), one colour per
    trajectory x perturbation case: every run a dot (an unhealthy run, healthy = False, a
    cross), the median over the other parameters a line. units: parameter -> unit for the
    x labels; subtitle: a second title line (e.g. what every run shares); window: the metric
    window (s) for the y labels. Written atomically."""
    from l1_pneumatic_cosim import figure
    axes = list(axes) or ["run"]
    log_axes, units = set(log_axes), dict(units or {})
    width = 4.6 * len(axes) + 1.0
    fig, ax = figure.subplots(2, len(axes), figsize=(width, 7.6), squeeze=False, layout="constrained")
    cases = sorted({_case(r) for r in rows})
    colors = figure.colormap("tab10")
    for j, name in enumerate(axes):
        _plot_parameter(ax[:, j], name, rows, cases, colors, log_axes)
        ax[1, j].set_xlabel(_label(name, units))
    span = "in the window" if window is None else f"over [{window[0]:g}, {window[1]:g}] s"
    ax[0, 0].set_ylabel(f"mean |e| {span} (m)")
    ax[1, 0].set_ylabel(f"du_rms {span} (V)")
    fig.suptitle(_summary_title(rows, title, subtitle, width), fontsize=11)
    handles = _legend_handles(rows, cases, colors)
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 4), fontsize=8, frameon=False)
    figure.save(fig, path)


def _spans_decades(values) -> bool:
    xs = [abs(x) for x in values if _is_number(x) and x]
    return bool(xs) and min(xs) > 0 and max(xs) / min(xs) >= 100 and all(_is_number(x) and x > 0 for x in values)
