"""Many closed loops: parameter sweeps and Monte Carlo runs (`python -m cosim sweep`).

A run is a RunSpec (controller, trajectory, perturbation, controller and plant parameters, time
grid). `simulate(spec)` runs it and returns the metrics of MODEL.md section 4; `run_grid(specs)`
runs many, on a local process pool or a Dask cluster (cosim.parallel), one metrics row each.

Every FMU-to-FMU run goes through cosim.master (scenarios.closed_loop, the wiring of
`cosim run`): each worker process keeps the loaded FMU instances and resets them with
fmi2Reset between runs (bit-identical to fresh instances). Only the two special experiments
of the tracking study use the small loop of cosim.study_loops: the Python fast-adaptation-limit
yardstick (controller "spi") and F_ext refreshed inside the plant step (f_substeps > 1).
Measurement noise (`noise`) is the plant FMU's (noise_std, noise_seed = seed); the error e is
always taken on the true position (plant.y_true), so noise perturbs the controller only.

    metrics = simulate(RunSpec(controller="l1", w=0.2 * np.pi, params=(("variant", 0),)))
    rows = run_grid(specs, workers=2)                     # or dask="tcp://scheduler:8786"

The command has two modes: the Gamma x K grid of the tracking study (the default, --variants,
--gammas, --ks) and general sweeps (--controller, --grid, --random, --set); see its --help.
"""
from __future__ import annotations

import argparse
import csv
import itertools
import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from . import fmus as fmu_files
from . import parallel
from .master import CosimError, FMUDescription
from .metrics import KEYS as METRIC_KEYS
from .metrics import compute_metrics

DEFAULT_FMU_DIR = Path("build") / "fmus"
W_SLOW, W_FAST = 0.2 * math.pi, 0.4 * math.pi
#: the paper's PI tuning (MODEL.md section 3)
PI_GAINS = {"Kp": 250.0, "Ki": 50.0, "Kd": 0.0}
#: the fast-adaptation-limit yardstick of MODEL.md section 2 (smooth up to K ~ 35 at 1 ms)
SPI_K = 30.0
GAMMAS = tuple(float(g) for g in np.logspace(2, 7, 11))        # 1e2 ... 1e7, half decades
KS = (5.0, 10.0, 20.0, 30.0, 40.0, 50.0, 65.0)
FMU_CONTROLLERS = ("l1", "pid", "pi")      # through cosim.master (cosim.scenarios.CONTROLLERS)


class SweepError(ValueError):
    """A sweep that cannot run as asked (a bad parameter name, value or range); one line."""


@dataclass(frozen=True)
class RunSpec:
    """One closed-loop run. controller: "l1", "pid", "pi" (FMUs) or "spi" (the yardstick)."""
    controller: str = "l1"
    w: float = W_SLOW                 # rad/s: 0.2 pi or 0.4 pi (the scenarios' trajectories)
    F_amp: float = 200.0              # N; 0 = unperturbed
    A: float = 0.05                   # m
    f_F: float = 0.15                 # Hz
    stop: float = 15.0                # s
    h: float = 1e-3                   # communication step, s
    window: tuple = (5.0, 15.0)       # metrics window, s (inclusive)
    params: tuple = ()                # controller parameters, ((name, value), ...)
    plant: tuple = ()                 # plant parameters, ((name, value), ...)
    noise: float = 0.0                # std of the plant's measurement noise on y (plant.noise_std), m
    seed: int = 0                     # its seed (plant.noise_seed)
    f_substeps: int = 1               # >1: the plant steps h/f_substeps at a time with F_ext(t) refreshed
                                      # at each (a finer hold of the force only; not MODEL.md section 4)
    fmu_dir: str = str(DEFAULT_FMU_DIR)
    tag: str = ""                     # free label carried into the result row

    def with_params(self, **values) -> "RunSpec":
        merged = dict(self.params)
        merged.update(values)
        return RunSpec(**{**asdict(self), "params": tuple(sorted(merged.items()))})

    @property
    def trajectory(self) -> str:
        from .scenarios import TRAJECTORIES
        for name, w_over_pi in TRAJECTORIES.items():
            if math.isclose(self.w, w_over_pi * math.pi, rel_tol=1e-12):
                return name
        raise SweepError(f"w = {self.w:g} rad/s is not a trajectory of cosim.scenarios "
                         f"({', '.join(TRAJECTORIES)} rad/s)")

    def scenario(self):
        from .scenarios import Scenario
        return Scenario(trajectory=self.trajectory, perturbation=self.F_amp != 0.0, amplitude=self.A,
                        F_amp=self.F_amp, f_F=self.f_F, stop=self.stop, step=self.h, window=tuple(self.window))

    def plant_parameters(self) -> dict:
        """The plant's parameters of this run (name -> value), the noise included."""
        out = dict(self.plant)
        if self.noise > 0.0:
            out.update(noise_std=self.noise, noise_seed=int(self.seed))
        return out

    def fmu_path(self, model: str) -> Path:
        """This process's copy of an FMU of fmu_dir (see cosim.parallel.local_fmu)."""
        return parallel.local_fmu(Path(self.fmu_dir) / f"{model}.fmu")


# --- one run ---------------------------------------------------------------------------------

def _metrics(t, y_ref, y, u, p_P, p_N, window) -> dict:
    e = y_ref - y
    out = compute_metrics(t, e, u, p_P, p_N, window)
    out["finite"] = bool(np.all(np.isfinite([out["mean_abs_e"], out["max_e"], out["min_e"]])))
    return out


def _simulate_master(spec: RunSpec, record: bool) -> dict:
    """The run through cosim.master, on this process's kept instance set for these FMUs."""
    from .scenarios import PLANT, closed_loop, controller_spec
    cspec = controller_spec(spec.controller)
    scenario = spec.scenario()
    plant_fmu, ctrl_fmu = spec.fmu_path(fmu_files.PLANT), spec.fmu_path(cspec.model)
    plant_params = spec.plant_parameters()
    extra = ("plant.y_true",) if plant_params.get("noise_std") else ()
    key = ("closed_loop", cspec.model, cspec.diagnostics, extra,
           parallel.file_key(plant_fmu), parallel.file_key(ctrl_fmu))
    sim = parallel.instance_set(key, lambda: closed_loop(cspec, scenario, plant_fmu, ctrl_fmu, record=extra))
    parameters = {f"controller.{k}": v for k, v in cspec.parameters.items()}
    parameters.update({f"controller.{k}": v for k, v in spec.params})
    parameters.update({f"{PLANT}.{k}": v for k, v in plant_params.items()})
    try:
        raw = sim.rerun(parameters, scenario.signals(), start=scenario.start, stop=scenario.stop,
                        step=scenario.step)
    except BaseException:
        parallel.discard(key)        # an FMU that failed is reloaded for the next run
        raise
    y = raw["plant.y_true"] if extra else raw["plant.y"]
    sig = {"t": raw["time"], "y_ref": raw["y_ref"], "y": y, "u": raw["controller.u"], "F_ext": raw["F_ext"],
           "p_P": raw["plant.p_P"], "p_N": raw["plant.p_N"]}
    out = _metrics(sig["t"], sig["y_ref"], y, sig["u"], sig["p_P"], sig["p_N"], scenario.metric_window())
    out["wall_s"] = sim.info.wall_time_s
    if record:
        out["signals"] = {**sig, "e": sig["y_ref"] - y}
    return out


def _simulate_special(spec: RunSpec, record: bool) -> dict:
    from .scenarios import controller_spec
    from .study_loops import simulate_special
    scenario = spec.scenario()
    params = dict(spec.params)
    kw = {}
    if spec.controller == "spi":
        kw["spi_params"] = {"K": SPI_K, **params}
    else:
        cspec = controller_spec(spec.controller)
        kw.update(controller_fmu=spec.fmu_path(cspec.model), controller_params={**cspec.parameters, **params})
    sig = simulate_special(scenario, spec.fmu_path(fmu_files.PLANT), spec.plant_parameters(),
                           f_substeps=spec.f_substeps, **kw)
    out = _metrics(sig["t"], sig["y_ref"], sig["y"], sig["u"], sig["p_P"], sig["p_N"], scenario.metric_window())
    out["wall_s"] = sig.pop("wall_s")
    if record:
        out["signals"] = {**sig, "e": sig["y_ref"] - sig["y"]}
    return out


def check_spec(spec: RunSpec) -> None:
    """SweepError for a run that cannot be made: unknown controller, trajectory or parameter
    (checked against the FMUs' model descriptions), a value of the wrong type."""
    from .scenarios import controller_spec
    if spec.controller not in (*FMU_CONTROLLERS, "spi"):
        raise SweepError(f"unknown controller {spec.controller!r}; choose from {', '.join((*FMU_CONTROLLERS, 'spi'))}")
    spec.trajectory  # noqa: B018 - raises for an unknown one
    checks = [("plant", fmu_files.PLANT, spec.plant_parameters())]
    if spec.controller != "spi":
        checks.append(("controller", controller_spec(spec.controller).model, dict(spec.params)))
    for role, model, values in checks:
        desc = _description(role, str(spec.fmu_path(model)))
        for name, value in values.items():
            try:
                desc.convert(name, value)
            except CosimError as e:
                raise SweepError(str(e).replace(f"{role} has no parameter", f"{role} ({model}) has no variable")) from None


_DESCRIPTIONS: dict = {}


def _description(role: str, path: str) -> FMUDescription:
    key = (role, path)
    if key not in _DESCRIPTIONS:
        _DESCRIPTIONS[key] = FMUDescription(role, path)
    return _DESCRIPTIONS[key]


def simulate(spec: RunSpec, record: bool = False) -> dict:
    """Runs one closed loop; returns the metrics of MODEL.md section 4 (keys of cosim.metrics,
    finite, wall_s: the stepping loop) and, if record, the signals t, e, u, y, y_ref, F_ext,
    p_P, p_N. A parameter the FMU does not have is a SweepError (a ValueError)."""
    check_spec(spec)
    if spec.controller == "spi" or spec.f_substeps > 1:
        return _simulate_special(spec, record)
    return _simulate_master(spec, record)


def _fmt(value) -> str:
    return f"{value:g}" if isinstance(value, (int, float)) and not isinstance(value, bool) else str(value)


def _row(spec: RunSpec) -> dict:
    row = {"controller": spec.controller, "w_over_pi": round(spec.w / math.pi, 6), "F_amp": spec.F_amp,
           "noise": spec.noise, "tag": spec.tag,
           "params": ";".join(f"{k}={_fmt(v)}" for k, v in spec.params),
           "plant": ";".join(f"{k}={_fmt(v)}" for k, v in spec.plant)}
    for k, v in spec.params:
        row[k] = v
    for k, v in spec.params:
        row[f"controller.{k}"] = v
    for k, v in spec.plant:
        row[f"plant.{k}"] = v
    try:
        row.update(simulate(spec))
    except SweepError:
        raise                         # a mistake in the sweep, not a result
    except Exception as exc:  # an FMU that fails (e.g. a diverging loop) is a result, not a crash
        row.update({k: math.nan for k in METRIC_KEYS})
        row.update({"finite": False, "error": " ".join(f"{type(exc).__name__}: {exc}".split())})
    return row


def _fmus_of(specs: Sequence[RunSpec]) -> list[Path]:
    from .scenarios import controller_spec
    paths = set()
    for s in specs:
        paths.add(Path(s.fmu_dir) / f"{fmu_files.PLANT}.fmu")
        if s.controller != "spi":
            paths.add(Path(s.fmu_dir) / f"{controller_spec(s.controller).model}.fmu")
    return sorted(paths)


def run_grid(specs: Iterable[RunSpec], workers: int | None = 2, *, dask=None, progress: bool = False,
             chunksize: int | None = None) -> list[dict]:
    """One row per spec (its description and metrics; a run an FMU stopped has the error and
    NaN metrics), in order. workers: local processes (None: the cores; 1: in this process);
    dask: a scheduler address or a distributed.Client (the FMU files are uploaded to the
    workers). Every spec is checked first (SweepError)."""
    specs = [s if os.path.isabs(s.fmu_dir) else replace(s, fmu_dir=os.path.abspath(s.fmu_dir)) for s in specs]
    for path in _fmus_of(specs):
        if not path.is_file():
            raise SweepError(f"FMU not found: {path} (build it with `python -m cosim build --out {path.parent}`)")
    seen = set()
    for s in specs:               # distinct parameter sets only: the model descriptions are cached
        k = (s.controller, s.w, s.params, s.plant, s.noise, s.fmu_dir)
        if k not in seen:
            seen.add(k)
            check_spec(s)
    return parallel.map_runs(_row, specs, workers=workers, dask=dask, fmu_files=_fmus_of(specs) if dask else (),
                             progress=progress, desc="sweep", chunksize=chunksize)


# --- the Gamma x K grid of the tracking study -----------------------------------------------

def grid_specs(variant: int, gammas=GAMMAS, ks=KS, fmu_dir=DEFAULT_FMU_DIR, extra=()) -> list[RunSpec]:
    """Gamma x K x {0.2 pi, 0.4 pi} x {perturbed, not} for one variant of the L1 controller.
    K is the variant's filter gain: the parameter K in variant 0, K_pc in variants 1-3."""
    gain = "K" if variant == 0 else "K_pc"
    specs = []
    for g, k, w, F in itertools.product(gammas, ks, (W_SLOW, W_FAST), (200.0, 0.0)):
        params = {"variant": variant, "Gamma": g, gain: k, **dict(extra)}
        specs.append(RunSpec(controller="l1", w=w, F_amp=F, params=tuple(sorted(params.items())),
                             fmu_dir=str(fmu_dir), tag=f"variant{variant}"))
    return specs


def reference_specs(fmu_dir=DEFAULT_FMU_DIR) -> list[RunSpec]:
    """PID, PI and the fast-adaptation limit (K = 30) at both trajectories, with and without F."""
    out = []
    for ctrl, w, F in itertools.product(("pid", "pi", "spi"), (W_SLOW, W_FAST), (200.0, 0.0)):
        params = (("K", SPI_K),) if ctrl == "spi" else ()
        out.append(RunSpec(controller=ctrl, w=w, F_amp=F, params=params, fmu_dir=str(fmu_dir), tag=ctrl))
    return out


CSV_FIELDS = ("tag", "controller", "variant", "Gamma", "K", "K_pc", "w_over_pi", "F_amp", "noise", "params",
              "plant", "mean_abs_e", "min_e", "max_e", "std_e", "max_abs_u", "du_rms", "p_min", "p_max",
              "finite", "wall_s", "error")


def write_csv(rows, path: Path, fields: Sequence[str] = CSV_FIELDS) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(fields), extrasaction="ignore")
        writer.writeheader()
        for r in rows:
            writer.writerow(r)


def best_gamma(rows, variant: int, k: float, du_limit: float = 0.05):
    """The Gamma of `variant` at gain k with the smallest geometric mean of mean|e| over the two
    perturbed trajectories, among the Gammas whose du_rms <= du_limit on both (if none is smooth:
    among all). Returns (Gamma, smooth?)."""
    gain = "K" if variant == 0 else "K_pc"
    by_g = {}
    for r in rows:
        if r.get("variant") == variant and r.get(gain) == k and r["F_amp"] > 0 and r.get("finite"):
            by_g.setdefault(r["Gamma"], []).append(r)
    return best_of({g: rs for g, rs in by_g.items() if len(rs) == 2}, du_limit)


def best_of(rows_by_gamma: dict, du_limit: float = 0.05):
    """{Gamma: (row at 0.2 pi, row at 0.4 pi)} -> (the Gamma with the smallest geometric mean of
    mean|e|, preferring those with du_rms <= du_limit on both; smooth?)."""
    smooth = {g: rs for g, rs in rows_by_gamma.items() if all(r["du_rms"] <= du_limit for r in rs)}
    pool = smooth or rows_by_gamma
    if not pool:
        return None, False
    score = {g: math.sqrt(rs[0]["mean_abs_e"] * rs[1]["mean_abs_e"]) for g, rs in pool.items()}
    return min(score, key=score.get), bool(smooth)


def plot_grid(rows, refs, variant: int, path: Path) -> None:
    """mean|e| and du_rms versus Gamma, one line per K; panels: trajectory x perturbation."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    gain = "K" if variant == 0 else "K_pc"
    cases = [(wp, F) for wp in (0.2, 0.4) for F in (200.0, 0.0)]
    fig, axes = plt.subplots(2, 4, figsize=(17, 7.5), sharex=True)
    ks = sorted({r[gain] for r in rows if r.get("variant") == variant})
    cmap = plt.get_cmap("viridis")
    for col, (wp, F) in enumerate(cases):
        for i, k in enumerate(ks):
            sel = sorted((r for r in rows if r.get("variant") == variant and r[gain] == k
                          and r["w_over_pi"] == wp and r["F_amp"] == F), key=lambda r: r["Gamma"])
            g = [r["Gamma"] for r in sel]
            color = cmap(i / max(1, len(ks) - 1))
            axes[0, col].loglog(g, [r["mean_abs_e"] for r in sel], "o-", ms=3, color=color, label=f"{gain}={k:g}")
            axes[1, col].loglog(g, [max(r["du_rms"], 1e-4) for r in sel], "o-", ms=3, color=color)
        for r in refs:
            if r["w_over_pi"] == wp and r["F_amp"] == F and r["controller"] in ("pid", "spi"):
                style = {"pid": ("k--", "PID"), "spi": ("r:", f"PI on s, K={SPI_K:g} (fast-adaptation limit)")}
                axes[0, col].axhline(r["mean_abs_e"], color=style[r["controller"]][0][0],
                                     ls=style[r["controller"]][0][1:], label=style[r["controller"]][1])
        axes[1, col].axhline(0.05, color="gray", ls="--", label="du_rms = 0.05 V")
        axes[0, col].set_title(f"w = {wp:g} pi rad/s, {'F_amp = 200 N' if F else 'no perturbation'}")
        axes[1, col].set_xlabel("Gamma")
    axes[0, 0].set_ylabel("mean |e| over [5, 15] s (m)")
    axes[1, 0].set_ylabel("du_rms (V)")
    axes[0, 0].legend(fontsize=7)
    axes[1, 0].legend(fontsize=7)
    fig.suptitle(f"L1 fuzzy controller, variant {variant}: Gamma x {gain} sweep")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


# --- general sweeps: grids and random samples over FMU parameters -----------------------------

ROLES = ("plant", "controller")


@dataclass(frozen=True)
class GridAxis:
    """--grid NAME=SPEC: the values of one parameter ("role.name") in a Cartesian grid."""
    name: str
    values: tuple
    log: bool = False             # geometric spacing (plots use a log axis)


@dataclass(frozen=True)
class RandomAxis:
    """--random NAME=LO:HI[:log]: independent uniform (or log-uniform) draws in [LO, HI]."""
    name: str
    lo: float
    hi: float
    log: bool = False


def _split_assignment(text: str, option: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    role, dot, name = key.strip().partition(".")
    if not sep or not dot or not role or not name.strip() or not value.strip():
        raise SweepError(f"bad {option} {text!r}: expected fmu.variable=..., e.g. controller.Gamma=1e2:1e7:11:log")
    if role not in ROLES:
        raise SweepError(f"bad {option} {text!r}: unknown FMU {role!r}; choose from {', '.join(ROLES)}")
    return f"{role}.{name.strip()}", value.strip()


def _number(text: str, what: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise SweepError(f"{what}: not a number: {text!r}") from None
    if not math.isfinite(x):
        raise SweepError(f"{what}: not finite: {text!r}")
    return x


def _value(text: str):
    """A grid value: an int for integer literals, a float for other numbers, else the text
    (e.g. true / false for Boolean parameters); the FMU's type decides in the end."""
    t = text.strip()
    try:
        return int(t)
    except ValueError:
        pass
    try:
        return float(t)
    except ValueError:
        return t


def parse_grid(text: str) -> GridAxis:
    """NAME=V1,V2,...  (a list; one value fixes the parameter)
       NAME=LO:HI:N     (N values evenly spaced from LO to HI)
       NAME=LO:HI:N:log (N values geometrically spaced, LO and HI > 0)"""
    name, spec = _split_assignment(text, "--grid")
    if ":" not in spec:
        values = tuple(_value(v) for v in spec.split(",") if v.strip())
        if not values:
            raise SweepError(f"bad --grid {text!r}: no values")
        return GridAxis(name, values)
    parts = spec.split(":")
    if len(parts) not in (3, 4) or (len(parts) == 4 and parts[3].strip().lower() not in ("log", "lin")):
        raise SweepError(f"bad --grid {text!r}: expected LO:HI:N or LO:HI:N:log")
    lo, hi = _number(parts[0], f"--grid {name}"), _number(parts[1], f"--grid {name}")
    try:
        n = int(parts[2])
    except ValueError:
        n = 0
    if n < 1:
        raise SweepError(f"bad --grid {text!r}: N = {parts[2]!r} must be a whole number >= 1")
    log = len(parts) == 4 and parts[3].strip().lower() == "log"
    if log:
        if lo <= 0 or hi <= 0:
            raise SweepError(f"bad --grid {text!r}: a log grid needs LO, HI > 0")
        values = np.geomspace(lo, hi, n) if n > 1 else np.array([lo])
    else:
        values = np.linspace(lo, hi, n) if n > 1 else np.array([lo])
    return GridAxis(name, tuple(float(v) for v in values), log)


def parse_random(text: str) -> RandomAxis:
    """NAME=LO:HI (uniform) or NAME=LO:HI:log (log-uniform, LO > 0)."""
    name, spec = _split_assignment(text, "--random")
    parts = spec.split(":")
    if len(parts) not in (2, 3) or (len(parts) == 3 and parts[2].strip().lower() not in ("log", "lin")):
        raise SweepError(f"bad --random {text!r}: expected LO:HI or LO:HI:log")
    lo, hi = _number(parts[0], f"--random {name}"), _number(parts[1], f"--random {name}")
    log = len(parts) == 3 and parts[2].strip().lower() == "log"
    if not lo < hi:
        raise SweepError(f"bad --random {text!r}: need LO < HI")
    if log and lo <= 0:
        raise SweepError(f"bad --random {text!r}: a log-uniform range needs LO > 0")
    return RandomAxis(name, lo, hi, log)


def expand(grid: Sequence[GridAxis] = (), random: Sequence[RandomAxis] = (), samples: int = 0, seed: int = 0,
           integer: Iterable[str] = ()) -> list[dict]:
    """The parameter points of a sweep: the Cartesian product of the grid axes (the last axis
    varies fastest) times `samples` random points (the same draws at every grid point). The
    draws are made per axis, in order, from numpy's default_rng(seed); parameters named in
    `integer` get uniform integers in [ceil(LO), floor(HI)]. Each point: {name: value}, plus
    "sample" (0..samples-1) when there are random axes."""
    names = [a.name for a in grid] + [a.name for a in random]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise SweepError(f"parameter {sorted(dup)[0]} is swept twice")
    if random and samples < 1:
        raise SweepError("--random needs --samples N (N >= 1)")
    if samples and not random:
        raise SweepError("--samples needs at least one --random parameter")
    integer = set(integer)
    rng = np.random.default_rng(seed)
    draws: dict[str, np.ndarray] = {}
    for a in random:
        if a.name in integer:
            lo, hi = math.ceil(a.lo), math.floor(a.hi)
            if lo > hi:
                raise SweepError(f"--random {a.name}: no integer in [{a.lo:g}, {a.hi:g}]")
            draws[a.name] = rng.integers(lo, hi + 1, size=samples)
        elif a.log:
            draws[a.name] = np.exp(rng.uniform(math.log(a.lo), math.log(a.hi), size=samples))
        else:
            draws[a.name] = rng.uniform(a.lo, a.hi, size=samples)
    points = []
    for combo in itertools.product(*(a.values for a in grid)):
        base = dict(zip((a.name for a in grid), combo))
        if not random:
            points.append(base)
            continue
        for i in range(samples):
            p = dict(base)
            for a in random:
                x = draws[a.name][i]
                p[a.name] = int(x) if a.name in integer else float(x)
            p["sample"] = i
            points.append(p)
    return points


TRAJECTORY_CHOICES = ("0.2pi", "0.4pi", "both")
PERTURBATION_CHOICES = ("on", "off", "both")


def sweep_specs(controller: str, points: Sequence[dict], *, trajectories=("0.2pi", "0.4pi"),
                perturbations=(True,), fixed: dict | None = None, stop: float = 15.0, step: float = 1e-3,
                fmu_dir=DEFAULT_FMU_DIR, F_amp: float = 200.0) -> tuple[list[RunSpec], list[dict]]:
    """The runs of a general sweep: every point x trajectory x perturbation (innermost), with
    the `fixed` parameters ("role.name" -> value, --set) under the swept ones. Returns the
    specs and, per run, its description columns (run, sample, trajectory, perturbation and
    every parameter as "role.name")."""
    from .scenarios import TRAJECTORIES
    fixed = dict(fixed or {})
    specs, meta = [], []
    for point in points:
        values = {**fixed, **{k: v for k, v in point.items() if k != "sample"}}
        clash = set(fixed) & set(point)
        if clash:
            raise SweepError(f"parameter {sorted(clash)[0]} is both --set and swept")
        ctrl = tuple(sorted((k.split(".", 1)[1], v) for k, v in values.items() if k.startswith("controller.")))
        plant = tuple(sorted((k.split(".", 1)[1], v) for k, v in values.items() if k.startswith("plant.")))
        for traj, pert in itertools.product(trajectories, perturbations):
            specs.append(RunSpec(controller=controller, w=TRAJECTORIES[traj] * math.pi, F_amp=F_amp if pert else 0.0,
                                 stop=stop, h=step, params=ctrl, plant=plant, fmu_dir=str(fmu_dir)))
            meta.append({"run": len(meta), **({"sample": point["sample"]} if "sample" in point else {}),
                         "trajectory": traj, "perturbation": bool(pert), **values})
    return specs, meta


def check_parameters(controller: str, values: dict[str, Sequence], fmu_paths: dict[str, Path]) -> dict[str, str]:
    """Checks every "role.name" of a sweep against the FMUs (each value, or the bounds of a
    random range, converted to the parameter's type): SweepError naming the valid parameters.
    Returns name -> FMI type."""
    from .scenarios import controller_spec
    models = {"plant": fmu_files.PLANT, "controller": controller_spec(controller).model}
    types = {}
    for ref, vals in values.items():
        role, name = ref.split(".", 1)
        desc = _description(role, str(fmu_paths[models[role]]))
        try:
            for v in vals:
                desc.convert(name, v)
        except CosimError as e:
            raise SweepError(str(e)) from None
        types[ref] = desc.variables[name].type
    return types


# --- the table and the summary plot --------------------------------------------------------------

RESULT_FIELDS = (*METRIC_KEYS, "finite", "wall_s", "error")


def table_fields(rows: Sequence[dict], parameters: Sequence[str]) -> list[str]:
    """Columns of a general sweep's table: the run's description, its parameters, the metrics."""
    head = ["run"] + (["sample"] if any("sample" in r for r in rows) else [])
    return head + ["controller", "trajectory", "perturbation", "F_amp", *parameters, *RESULT_FIELDS]


def write_table(rows: Sequence[dict], fields: Sequence[str], out: Path) -> list[Path]:
    """out/sweep.csv, and out/sweep.parquet when pyarrow is installed. Returns the files."""
    out.mkdir(parents=True, exist_ok=True)
    write_csv(rows, out / "sweep.csv", fields)
    files = [out / "sweep.csv"]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return files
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
    pq.write_table(pa.table(columns), out / "sweep.parquet")
    files.append(out / "sweep.parquet")
    return files


def read_csv_table(path: Path) -> list[dict]:
    """sweep.csv back as dicts: numbers as float (run, sample as int), True/False as bool,
    empty cells as None."""
    rows = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            row = {}
            for k, v in r.items():
                if v == "":
                    row[k] = None
                elif v in ("True", "False"):
                    row[k] = v == "True"
                elif k in ("run", "sample"):
                    row[k] = int(v)
                else:
                    try:
                        row[k] = float(v)
                    except ValueError:
                        row[k] = v
            rows.append(row)
    return rows


def plot_summary(rows: Sequence[dict], axes: Sequence[str], path: Path, title: str = "",
                 log_axes: Iterable[str] = ()) -> None:
    """mean |e| and du_rms (rows) against each swept parameter (columns), one colour per
    trajectory x perturbation case: every run a dot, the median over the other parameters a line."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    axes = list(axes) or ["run"]
    log_axes = set(log_axes)
    fig, ax = plt.subplots(2, len(axes), figsize=(4.6 * len(axes) + 1.0, 7.0), squeeze=False)
    cases = sorted({(r.get("trajectory") or f"{r['w_over_pi']:g}pi", bool(r.get("F_amp"))) for r in rows})
    colors = plt.get_cmap("tab10")
    for j, name in enumerate(axes):
        numeric = all(isinstance(r.get(name), (int, float)) and not isinstance(r.get(name), bool) for r in rows)
        for c, (traj, pert) in enumerate(cases):
            sel = [r for r in rows if (r.get("trajectory") or f"{r['w_over_pi']:g}pi") == traj
                   and bool(r.get("F_amp")) == pert and r.get("finite")]
            if not sel:
                continue
            label = f"{traj}, {'F on' if pert else 'F off'}"
            xs = sorted({r[name] for r in sel}, key=lambda x: (str(type(x)), x))
            pos = {x: (x if numeric else i) for i, x in enumerate(xs)}
            for i, metric in enumerate(("mean_abs_e", "du_rms")):
                ax[i, j].plot([pos[r[name]] for r in sel], [max(r[metric], 1e-6) for r in sel], ".",
                              color=colors(c), alpha=0.35, ms=4)
                if len(xs) <= 60:
                    med = [float(np.median([r[metric] for r in sel if r[name] == x])) for x in xs]
                    ax[i, j].plot([pos[x] for x in xs], np.maximum(med, 1e-6), "-", color=colors(c),
                                  label=label if i == 0 else None)
        for i in range(2):
            ax[i, j].set_yscale("log")
            if numeric and (name in log_axes or _spans_decades([r[name] for r in rows])):
                ax[i, j].set_xscale("log")
            distinct = sorted({r[name] for r in rows}, key=lambda x: (str(type(x)), x))
            if not numeric:
                ax[i, j].set_xticks(range(len(distinct)), [str(x) for x in distinct])
            elif len(distinct) <= 8 and all(float(x).is_integer() for x in distinct):
                ax[i, j].set_xticks(distinct, [f"{x:g}" for x in distinct])
            ax[i, j].grid(True, which="both", alpha=0.25)
        ax[1, j].set_xlabel(name)
    ax[0, 0].set_ylabel("mean |e| in the window (m)")
    ax[1, 0].set_ylabel("du_rms (V)")
    ax[0, 0].legend(fontsize=7)
    n_bad = sum(1 for r in rows if not r.get("finite"))
    fig.suptitle((title + "  " if title else "") + f"({len(rows)} runs" + (f", {n_bad} failed" if n_bad else "") + ")")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _spans_decades(values) -> bool:
    xs = [abs(x) for x in values if isinstance(x, (int, float)) and x]
    return bool(xs) and min(xs) > 0 and max(xs) / min(xs) >= 100 and all(x > 0 for x in values)


# --- scaling -------------------------------------------------------------------------------------

def scaling_specs(n_runs: int, fmu_dir, stop: float = 15.0) -> list[RunSpec]:
    """n_runs L1 runs (FMU default variant) of `stop` s: Gamma log-spaced 1e2..1e4, the two
    trajectories alternating, perturbation on."""
    gammas = np.geomspace(1e2, 1e4, n_runs) if n_runs > 1 else np.array([1e2])
    return [RunSpec(controller="l1", w=(W_SLOW, W_FAST)[i % 2], params=(("Gamma", float(g)),), stop=stop,
                    fmu_dir=str(fmu_dir), tag="scaling")
            for i, g in enumerate(gammas)]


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


# --- the command -----------------------------------------------------------------------------------

def _floats(text: str):
    return tuple(float(x) for x in text.split(",") if x.strip())


def _fmu_dir(args, names) -> Path:
    paths = fmu_files.ensure_fmus(names, args.fmu_dir, build=not args.no_build,
                                  log=lambda m: print(m, file=sys.stderr))
    return next(iter(paths.values())).parent


def _tracking(args, out: Path) -> int:
    """The Gamma x K grid of the tracking study (the default mode)."""
    fmu_dir = _fmu_dir(args, [fmu_files.PLANT, fmu_files.L1, fmu_files.PID])
    gammas = _floats(args.gammas) if args.gammas else GAMMAS
    ks = _floats(args.ks) if args.ks else KS
    variants = [int(v) for v in args.variants.split(",")]
    specs = reference_specs(fmu_dir)
    for v in variants:
        specs += grid_specs(v, gammas, ks, fmu_dir)
    t0 = time.perf_counter()
    rows = run_grid(specs, workers=args.workers, dask=args.dask, progress=not args.no_progress)
    refs = [r for r in rows if r["controller"] != "l1"]
    for r in rows:
        r["trajectory"] = f"{r['w_over_pi']:g}pi"
    files = write_table(rows, CSV_FIELDS, out)
    print(f"{len(rows)} runs in {time.perf_counter() - t0:.1f} s -> {', '.join(map(str, files))}")
    for v in variants:
        plot_grid(rows, refs, v, out / f"sweep_variant{v}.png")
        gain = "K" if v == 0 else "K_pc"
        for k in ks:
            g, smooth = best_gamma(rows, v, k)
            if g is None:
                continue
            sel = [r for r in rows if r.get("variant") == v and r[gain] == k and r["Gamma"] == g and r["F_amp"] > 0]
            txt = "  ".join(f"{r['w_over_pi']:g}pi: {r['mean_abs_e']:.3e} m du_rms {r['du_rms']:.3f} V"
                            for r in sorted(sel, key=lambda r: r["w_over_pi"]))
            print(f"variant {v} {gain}={k:g}: best Gamma {g:.3g}{'' if smooth else ' (none smooth)'}  {txt}")
    for r in refs:
        if r["F_amp"] > 0:
            print(f"{r['controller']:>4} {r['w_over_pi']:g}pi: mean|e| {r['mean_abs_e']:.3e} m")
    l1 = [{**r, "filter gain (K or K_pc)": r["K" if r["variant"] == 0 else "K_pc"]} for r in rows
          if r["controller"] == "l1"]
    plot_summary(l1, ["Gamma", "filter gain (K or K_pc)"] + (["variant"] if len(variants) > 1 else []),
                 out / "summary.png", title="L1 Gamma x K grid", log_axes=["Gamma"])
    return 0


def _general(args, out: Path) -> int:
    """--grid / --random over FMU parameters of one controller."""
    from .cli import parse_assignments
    from .scenarios import controller_spec
    controller = args.controller or "l1"
    cspec = controller_spec(controller)
    grid = [parse_grid(g) for g in args.grid or []]
    random = [parse_random(r) for r in args.random or []]
    fixed = {k: _value(v) for k, v in parse_assignments(args.set).items()}
    paths = fmu_files.ensure_fmus([fmu_files.PLANT, cspec.model], args.fmu_dir, build=not args.no_build,
                                  log=lambda m: print(m, file=sys.stderr))
    to_check = {a.name: a.values for a in grid}
    to_check.update({a.name: (a.lo, a.hi) for a in random})
    for k, v in fixed.items():
        to_check.setdefault(k, ())
        to_check[k] = (*to_check[k], v)
    types = check_parameters(controller, to_check, paths)
    integer = [n for n, t in types.items() if t in ("Integer", "Enumeration")]
    points = expand(grid, random, args.samples or 0, args.seed, integer)
    trajectories = ("0.2pi", "0.4pi") if args.trajectory in (None, "both") else (args.trajectory,)
    pert = "off" if args.no_perturbation else (args.perturbation or "on")
    perturbations = {"on": (True,), "off": (False,), "both": (True, False)}[pert]
    specs, meta = sweep_specs(controller, points, trajectories=trajectories, perturbations=perturbations,
                              fixed=fixed, stop=args.stop, step=args.step, fmu_dir=paths[fmu_files.PLANT].parent)
    print(f"sweep: {len(specs)} runs ({len(points)} parameter points x {len(trajectories)} trajectories x "
          f"{len(perturbations)} perturbation cases) of {controller}, {args.stop:g} s each", file=sys.stderr)
    t0 = time.perf_counter()
    rows = run_grid(specs, workers=args.workers, dask=args.dask, progress=not args.no_progress)
    wall = time.perf_counter() - t0
    for r, m in zip(rows, meta):
        r.update(m)
    names = [a.name for a in grid] + [a.name for a in random]
    fields = table_fields(rows, names + [k for k in fixed if k not in names])
    files = write_table(rows, fields, out)
    title = f"{cspec.label}: " + (", ".join(names) if names else "fixed parameters")
    plot_summary(rows, names, out / "summary.png", title=title,
                 log_axes=[a.name for a in grid if a.log] + [a.name for a in random if a.log])
    failed = sum(1 for r in rows if r.get("error"))
    finite = [r for r in rows if r.get("finite")]
    print(f"{len(rows)} runs in {wall:.1f} s ({len(rows) / wall:.1f} runs/s)" + (f", {failed} failed" if failed else "")
          + f" -> {', '.join(map(str, files))}, {out / 'summary.png'}")
    if finite:
        best = min(finite, key=lambda r: r["mean_abs_e"])
        desc = ", ".join(f"{n} = {_fmt(best[n])}" for n in names)
        print(f"smallest mean |e|: {best['mean_abs_e']:.3e} m (run {best['run']}, {best['trajectory']}, "
              f"F {'on' if best['perturbation'] else 'off'}{', ' + desc if desc else ''})")
    return 0


def cmd_sweep(args) -> int:
    out = Path(args.out)
    general = bool(args.grid or args.random or args.set or args.controller or args.samples)
    tracking = bool(args.variants or args.gammas or args.ks)
    if args.scaling:
        counts = [int(x) for x in args.scaling.split(",")]
        if any(c < 1 for c in counts):
            raise SweepError(f"bad --scaling {args.scaling!r}: run counts must be >= 1")
        fmu_dir = _fmu_dir(args, [fmu_files.PLANT, fmu_files.L1])
        workers = sorted({1, 2, *( [args.workers] if args.workers else [])})
        reports = []
        for n in counts:
            report = measure_scaling(fmu_dir, n, workers=workers, stop=args.stop, dask=args.dask, repeats=args.repeats)
            print_scaling(report)
            reports.append(report)
        out.mkdir(parents=True, exist_ok=True)
        (out / "scaling.json").write_text(json.dumps(reports if len(reports) > 1 else reports[0], indent=2) + "\n")
        print(f"wrote {out / 'scaling.json'}")
        return 0
    if general and tracking:
        raise SweepError("--variants/--gammas/--ks (the tracking-study grid) cannot be combined with "
                         "--controller/--grid/--random/--set")
    if not general:
        for opt, value in (("--trajectory", args.trajectory), ("--perturbation", args.perturbation),
                           ("--no-perturbation", args.no_perturbation or None)):
            if value is not None:
                raise SweepError(f"{opt} applies to --grid/--random sweeps; the tracking-study grid runs both "
                                 "trajectories with and without the perturbation")
        if args.stop != 15.0 or args.step != 1e-3:
            raise SweepError("--stop/--step apply to --grid/--random sweeps; the tracking-study grid runs 15 s at 1 ms")
        args.variants = args.variants or "0"
        return _tracking(args, out)
    return _general(args, out)


HELP = """\
Two modes.

The tracking-study grid (default; no --grid/--random/--set/--controller):
  Gamma x K of the L1 controller for each --variants, both trajectories, with and without the
  perturbation, plus PID, PI and the fast-adaptation limit (reference lines):
  DIR/sweep.csv (+ sweep.parquet), DIR/sweep_variantV.png, DIR/summary.png, the best Gamma per K.
    python -m cosim sweep --variants 0,3 --gammas 1e2,1e3,1e4 --ks 15,30

General sweeps over any parameter that `cosim run --set` accepts (role.name, role = plant or
controller), for one --controller:
  --grid NAME=V1,V2,...       these values (one value fixes the parameter)
  --grid NAME=LO:HI:N         N values evenly spaced from LO to HI
  --grid NAME=LO:HI:N:log     N values geometrically spaced (LO, HI > 0)
  --random NAME=LO:HI[:log]   uniform (log-uniform) draws, --samples N of them, --seed S;
                              Integer parameters draw whole numbers in [LO, HI]
  --set NAME=VALUE            a fixed parameter (as for `cosim run`)
  The runs: the product of the grids (the last one varies fastest) x the N samples (the same
  draws at every grid point) x --trajectory x --perturbation. One row per run in DIR/sweep.csv
  (and DIR/sweep.parquet when pyarrow is installed): run, sample, controller, trajectory,
  perturbation, F_amp, every parameter (as role.name), the metrics of MODEL.md section 4 over
  [5, 15] s (clipped to the run as in `cosim run`) with e = y_ref - plant.y_true,
  wall_s (the stepping loop), error (a run an FMU stopped has NaN metrics and its message).
  DIR/summary.png: mean |e| and du_rms against each swept parameter. An unknown parameter or
  a value of the wrong type is an error before anything runs.
    python -m cosim sweep --controller l1 --grid controller.Gamma=1e2:1e7:11:log \\
        --grid plant.M=8.5,17,25.5 --out build/sweep-gamma-mass
    python -m cosim sweep --controller pid --random plant.C_max=7e-9:1.3e-8 \\
        --random plant.M=8.5:25.5 --samples 100 --seed 1 --perturbation both

Execution: a local process pool of --workers processes (default: the cores; 1 = in this
process), or a Dask cluster with --dask tcp://SCHEDULER:8786 (workers need this package
installed, not the FMU files: those are uploaded to every worker; --dask local[:N] starts a
LocalCluster here). Each worker loads the FMUs once and resets them with fmi2Reset between
runs. --scaling [N,...] measures runs/s for N runs of --stop s (default 16 of 15 s) at 1 and
2 workers (and on --dask) and writes DIR/scaling.json.
"""


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("sweep", help="parameter sweeps / Monte Carlo runs (CSV, Parquet, plots), "
                                            "local pool or Dask", description=HELP,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_argument_group("tracking-study grid")
    g.add_argument("--variants", default=None, help="comma-separated L1 controller variants (default: 0)")
    g.add_argument("--gammas", default="", help="comma-separated Gammas (default: 11 from 1e2 to 1e7)")
    g.add_argument("--ks", default="", help="comma-separated filter gains (default: 5,10,20,30,40,50,65)")
    g = p.add_argument_group("general sweeps")
    g.add_argument("--controller", choices=FMU_CONTROLLERS, default=None, help="the controller FMU (default: l1)")
    g.add_argument("--grid", action="append", metavar="FMU.VAR=SPEC", help="a grid axis (repeatable), see above")
    g.add_argument("--random", action="append", metavar="FMU.VAR=LO:HI[:log]", help="a random axis (repeatable)")
    g.add_argument("--samples", type=int, default=None, help="number of random points")
    g.add_argument("--seed", type=int, default=0, help="seed of the random points (default: %(default)s)")
    g.add_argument("--set", action="append", metavar="FMU.VAR=VALUE", help="a fixed parameter (repeatable)")
    g.add_argument("--trajectory", choices=TRAJECTORY_CHOICES, default=None, help="default: both")
    g.add_argument("--perturbation", choices=PERTURBATION_CHOICES, default=None, help="F_ext (default: on)")
    g.add_argument("--no-perturbation", action="store_true", help="same as --perturbation off")
    g.add_argument("--stop", type=float, default=15.0, help="stop time of every run in s (default: %(default)s)")
    g.add_argument("--step", type=float, default=1e-3, help="communication step in s (default: %(default)s)")
    g = p.add_argument_group("execution and output")
    g.add_argument("--workers", type=int, default=None, help="local worker processes (default: the cores)")
    g.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run on a dask.distributed scheduler (tcp://host:8786), or local[:N]")
    g.add_argument("--scaling", nargs="?", const="16", default=None, metavar="N[,N...]",
                   help="measure runs/s at 1 and 2 workers for N runs (default 16) instead of sweeping")
    g.add_argument("--repeats", type=int, default=1, help="--scaling: best of this many (default: %(default)s)")
    g.add_argument("--fmu-dir", default=None,
                   help="FMU folder (default: $COSIM_FMU_DIR, else ~/.cache/l1-pneumatic-cosim/fmus)")
    g.add_argument("--no-build", action="store_true", help="use the FMUs in the folder as they are, never build")
    g.add_argument("--out", default="build/sweep", help="output folder (default: %(default)s)")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)
