"""The scaling measurement of `cosim bench --scaling`: runs per second for the same L1 runs
(`scaling_specs`) in this process, on local process pools of several sizes and on a Dask
cluster (`measure_scaling`), with a check that every executor gives the same metrics, and its
printed table (`print_scaling`).
"""
from __future__ import annotations

import math
import os
import time
from typing import Sequence

import numpy as np

from l1_pneumatic_cosim.loop import Scenario
from l1_pneumatic_cosim.loop.metrics import KEYS as METRIC_KEYS
from l1_pneumatic_cosim.sweep import parallel
from l1_pneumatic_cosim.sweep.runs import RunSpec, run_grid


def scaling_specs(n_runs: int, fmu_dir, stop: float = 15.0) -> list[RunSpec]:
    """n_runs L1 runs (FMU default variant) of `stop` s: its rate Omega_rate log-spaced 0.1..10,
    the two trajectories alternating, perturbation on."""
    rates = np.geomspace(0.1, 10.0, n_runs) if n_runs > 1 else np.array([1.0])
    return [RunSpec("l1", Scenario(trajectory=("0.2pi", "0.4pi")[i % 2], stop=stop), params=(("Omega_rate", float(g)),),
                    fmu_dir=str(fmu_dir), tag="scaling")
            for i, g in enumerate(rates)]


def measure_scaling(fmu_dir, n_runs: int = 16, workers: Sequence[int] = (1, 2), stop: float = 15.0,
                    dask=None, repeats: int = 1) -> dict:
    """Runs per second for the same n_runs runs at each worker count (1: in this process;
    more: a fresh local pool, its start-up included) and on a Dask cluster if given. Every
    measurement starts without loaded FMUs (each worker loads them once). Best of `repeats`."""
    specs = scaling_specs(n_runs, fmu_dir, stop)
    results, reference = [], None
    configs = [("local", w) for w in workers] + ([("dask", None)] if dask is not None else [])
    for kind, w in configs:
        best = math.inf
        for _ in range(max(1, repeats)):
            parallel.clear_cache()
            t0 = time.perf_counter()
            rows = run_grid(specs, workers=w, dask=dask if kind == "dask" else None)
            best = min(best, time.perf_counter() - t0)
        metrics = [[r[k] for k in METRIC_KEYS] for r in rows]
        reference = metrics if reference is None else reference
        results.append({"executor": "in-process" if kind == "local" and w == 1 else
                        ("process pool" if kind == "local" else f"dask {dask}"),
                        "workers": w, "runs": len(rows), "wall_s": best, "runs_per_s": len(rows) / best,
                        "loop_s_per_run": float(np.mean([r["wall_s"] for r in rows])),
                        "identical_to_first": metrics == reference,
                        "errors": sum(1 for r in rows if r.get("error"))})
    base = results[0]["runs_per_s"]
    for r in results:
        r["speedup"] = r["runs_per_s"] / base
    parallel.clear_cache()
    try:
        load = os.getloadavg()
    except OSError:
        load = None
    return {"runs": n_runs, "stop_s": stop, "steps_per_run": int(round(stop / 1e-3)), "cores": parallel.default_workers(),
            "load_average_before": load, "results": results}


def print_scaling(report: dict) -> None:
    print(f"scaling: {report['runs']} runs of {report['stop_s']:g} s (L1, {report['steps_per_run']} steps each), "
          f"{report['cores']} cores, load average {', '.join(f'{x:.2f}' for x in report['load_average_before'] or [])}")
    print(f"  {'executor':<14} {'workers':>7} {'wall (s)':>9} {'runs/s':>8} {'speedup':>8} {'loop/run (ms)':>14}  identical")
    for r in report["results"]:
        print(f"  {r['executor'][:14]:<14} {r['workers'] if r['workers'] else '-':>7} {r['wall_s']:>9.3f} "
              f"{r['runs_per_s']:>8.1f} {r['speedup']:>8.2f} {1e3 * r['loop_s_per_run']:>14.2f}  "
              f"{'yes' if r['identical_to_first'] else 'NO'}")
