"""The output folder of a sweep: checked (or created) before any run (`prepare_out`), and the
journal of its finished runs (`Journal`): DIR/sweep.partial.csv, one CSV row appended and
flushed per run as it arrives, so that an interrupted sweep keeps every run it finished and
`--resume` can skip them. Runs are matched by run_id (their full parameter set, see
RunSpec.run_id), not by their place in the sweep; the final files replace the journal.
"""
from __future__ import annotations

import contextlib
import csv
import io
import os
import tempfile
from collections import defaultdict
from pathlib import Path
from typing import Sequence

from l1_pneumatic_cosim.recording import atomic_path
from l1_pneumatic_cosim.sweep.report import parse_cell
from l1_pneumatic_cosim.sweep.runs import SweepError

JOURNAL = "sweep.partial.csv"


def prepare_out(out: Path) -> bool:
    """The output folder made ready before any run: SweepError if it is a file, cannot be
    created or cannot be written to (a probe file is written and deleted). Returns whether
    it was created here (see remove_if_empty)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SweepError(f"--out {out}: not a folder")
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".write-probe-"):
            pass
    except OSError as e:
        raise SweepError(f"--out {out}: cannot write there ({e.strerror or e})") from None
    return created


def remove_if_empty(out: Path) -> None:
    """Deletes a folder prepare_out created when nothing was written into it."""
    with contextlib.suppress(OSError):
        Path(out).rmdir()


def _read_complete_rows(path: Path) -> list[dict]:
    """The rows of a journal, without a last line cut short (a writer killed mid-line)."""
    with open(path, newline="") as f:
        text = f.read()
    if not text.endswith("\n"):
        text = text[:text.rfind("\n") + 1]
    return list(csv.DictReader(io.StringIO(text, newline="")))


def read_finished(path: Path) -> dict[str, list[dict]]:
    """A journal's (or a finished sweep.csv's) rows, cells as parse_cell reads them, grouped
    by run_id in file order. SweepError when the file has no run_id column."""
    rows = _read_complete_rows(path)
    if rows and "run_id" not in rows[0]:
        raise SweepError(f"{path} has no run_id column (written by an older version): cannot resume from it")
    out: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        out[r["run_id"]].append({k: parse_cell(k, v) for k, v in r.items() if k is not None})
    return dict(out)


def match_finished(run_ids: Sequence[str], finished: dict[str, list[dict]], source: Path) -> dict[int, dict]:
    """The finished row of each run (index -> row) by run_id: the k-th run of one parameter
    set takes its k-th finished row. SweepError when `finished` holds runs that are not part of
    this sweep (resuming with other arguments would drop them)."""
    pools = {k: list(v) for k, v in finished.items()}
    done = {}
    for i, rid in enumerate(run_ids):
        if pools.get(rid):
            done[i] = pools[rid].pop(0)
    extra = sum(len(v) for v in pools.values())
    if extra:
        raise SweepError(f"--resume: {source} holds {extra} finished run(s) that are not part of this sweep "
                         f"(other parameters or settings); resume with the arguments of the interrupted sweep, "
                         f"or choose another --out")
    return done


class Journal:
    """DIR/sweep.partial.csv: the rows of the finished runs with the columns `fields`, one line
    appended and flushed per run."""

    def __init__(self, out: Path, fields: Sequence[str]):
        self.path = Path(out) / JOURNAL
        self.fields = list(fields)
        self._file = None
        self._writer = None
        self.rows = 0

    def start(self, kept: Sequence[dict] = ()) -> None:
        """A new journal holding the rows `kept` (those of a resumed sweep), open for appending."""
        with atomic_path(self.path) as tmp, open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.fields, extrasaction="ignore")
            w.writeheader()
            w.writerows(kept)
        self.rows = len(kept)
        self._file = open(self.path, "a", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=self.fields, extrasaction="ignore")

    def append(self, row: dict) -> None:
        self._writer.writerow(row)
        self._file.flush()
        self.rows += 1

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def remove(self) -> None:
        self.close()
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
