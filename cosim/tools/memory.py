"""What a run costs in memory (l1_pneumatic_cosim.tools.bench): the peak RSS growth of a run and
the RSS growth over repeated runs (/proc/self/status VmRSS and VmHWM, else resource.getrusage),
and tracemalloc's peak of one run.
"""
from __future__ import annotations

import resource
import sys
import tracemalloc
from pathlib import Path
from statistics import median
from typing import Callable


from l1_pneumatic_cosim.master import CoSimulation


def _status_mb(field: str) -> float | None:
    """A memory figure of /proc/self/status (VmRSS, VmHWM) in MB, None where there is none."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _reset_peak() -> bool:
    """Resets the kernel's peak-RSS mark of this process (Linux >= 4.0: clear_refs 5)."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def _maxrss_mb() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / 2 ** 20 if sys.platform == "darwin" else r / 1024


def _rss_mb() -> float:
    rss = _status_mb("VmRSS")
    return _maxrss_mb() if rss is None else rss


def _peak_mb() -> float:
    hwm = _status_mb("VmHWM")
    return _maxrss_mb() if hwm is None else hwm


def measure_memory(sim_factory: Callable[[], CoSimulation], runs: int) -> dict:
    """The peak RSS growth of each of 1 + `runs` runs (the peak during the run minus the RSS
    before it; the first run is the process's first, loading the FMU libraries and the kernel),
    the RSS growth per run over the `runs` later ones (a leak would show there), and
    tracemalloc's peak (Python + numpy allocations) of one run."""
    resettable = _reset_peak()
    growth = []
    rss_after_first = None
    for i in range(1 + runs):
        if resettable:
            _reset_peak()
        before = _rss_mb()
        peak_before = _peak_mb()
        raw = sim_factory().run()
        # with a resettable mark the peak is this run's; else only a new high-water mark shows
        growth.append(max(_peak_mb() - (before if resettable else peak_before), 0.0))
        nbytes = raw.nbytes
        del raw
        if i == 0:
            rss_after_first = _rss_mb()
    rss_end = _rss_mb()
    tracemalloc.start()
    try:
        sim_factory().run()
        _, traced_peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return {
        "record_array_mb": nbytes / 2 ** 20,
        "peak_rss_growth_first_run_mb": growth[0],
        "peak_rss_growth_per_run_mb": max(growth[1:]) if runs else growth[0],
        "peak_rss_growth_per_run_median_mb": float(median(growth[1:])) if runs else growth[0],
        "rss_growth_per_run_mb": max(rss_end - rss_after_first, 0.0) / runs if runs else 0.0,
        "runs": 1 + runs,
        "tracemalloc_peak_per_run_mb": traced_peak / 2 ** 20,
        "rss_mb": rss_end,
        "method": ("per run: peak RSS during the run (VmHWM, reset before each run via /proc/self/clear_refs) "
                   "minus the RSS before it" if resettable else
                   "per run: growth of the peak RSS (ru_maxrss) over the run (no resettable peak here)")
                  + f"; first run = the process's first; rss_growth_per_run: RSS after run 1 -> after run "
                    f"{1 + runs}, divided by {runs}",
    }


# --- the benchmark ----------------------------------------------------------------------------

