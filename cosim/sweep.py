"""Closed-loop tracking runs of MODEL.md section 4 and the Gamma x K sweep (`python -m cosim sweep`).

One run couples the plant FMU with a controller FMU (L1FuzzyController or PIDController) or with
the fast-adaptation-limit yardstick (controller.SPIController, Python) in the order of MODEL.md
section 4: at each t_k set F_ext(t_k), read the plant, set the controller inputs, read u_k, set
the plant's u, step both over [t_k, t_k + h]. The loop is written out here (no cosim.master) so
that a sweep is a plain function of its parameters and runs in worker processes.

    metrics = simulate(RunSpec(controller="l1", w=0.2 * np.pi, params={"variant": 0}))
    rows = run_grid(specs, workers=2)
"""
from __future__ import annotations

import csv
import functools
import itertools
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

DEFAULT_FMU_DIR = Path("build") / "fmus"
W_SLOW, W_FAST = 0.2 * math.pi, 0.4 * math.pi
#: the paper's PI tuning (MODEL.md section 3)
PI_GAINS = {"Kp": 250.0, "Ki": 50.0, "Kd": 0.0}
#: the fast-adaptation-limit yardstick of MODEL.md section 2 (smooth up to K ~ 35 at 1 ms)
SPI_K = 30.0
GAMMAS = tuple(float(g) for g in np.logspace(2, 7, 11))        # 1e2 ... 1e7, half decades
KS = (5.0, 10.0, 20.0, 30.0, 40.0, 50.0, 65.0)


@dataclass(frozen=True)
class RunSpec:
    """One closed-loop run. controller: "l1", "pid", "pi" or "spi" (the yardstick)."""
    controller: str = "l1"
    w: float = W_SLOW                 # rad/s
    F_amp: float = 200.0              # N; 0 = unperturbed
    A: float = 0.05                   # m
    f_F: float = 0.15                 # Hz
    stop: float = 15.0                # s
    h: float = 1e-3                   # communication step, s
    window: tuple = (5.0, 15.0)       # metrics window, s (inclusive)
    params: tuple = ()                # controller parameters, ((name, value), ...)
    plant: tuple = ()                 # plant parameters, ((name, value), ...)
    noise: float = 0.0                # std of white noise added to the measured y, m
    seed: int = 0
    f_substeps: int = 1               # >1: the plant steps h/f_substeps at a time with F_ext(t) refreshed
                                      # at each (a finer hold of the force only; not MODEL.md section 4)
    fmu_dir: str = str(DEFAULT_FMU_DIR)
    tag: str = ""                     # free label carried into the result row

    def with_params(self, **values) -> "RunSpec":
        merged = dict(self.params)
        merged.update(values)
        return RunSpec(**{**asdict(self), "params": tuple(sorted(merged.items()))})


@functools.lru_cache(maxsize=None)
def _unpacked(path: str):
    from fmpy import extract, read_model_description
    md = read_model_description(path)
    return md, extract(path)


class _Slave:
    """A bare fmpy FMU2Slave with value references by name (one per run, freed after it)."""

    def __init__(self, path: Path, name: str, params: dict):
        from fmpy.fmi2 import FMU2Slave
        md, folder = _unpacked(str(path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        types = {v.name: v.type for v in md.modelVariables}
        self.slave = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                               modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.slave.instantiate()
        self.slave.setupExperiment(startTime=0.0)
        for key, value in params.items():
            if key not in self.vr:
                raise ValueError(f"{path.name} has no variable {key!r}")
            if types[key] == "Integer":
                self.slave.setInteger([self.vr[key]], [int(value)])
            else:
                self.slave.setReal([self.vr[key]], [float(value)])
        self.slave.enterInitializationMode()
        self.slave.exitInitializationMode()

    def refs(self, *names):
        return [self.vr[n] for n in names]

    def free(self):
        self.slave.terminate()
        self.slave.freeInstance()


def simulate(spec: RunSpec, record: bool = False) -> dict:
    """Runs one closed loop; returns the metrics of MODEL.md section 4 (and the signals if record)."""
    from controller import SPIController
    fmu_dir = Path(spec.fmu_dir)
    n = int(round(spec.stop / spec.h))
    t = np.arange(n + 1) * spec.h
    A, w = spec.A, spec.w
    yr = np.stack([A * np.sin(w * t), A * w * np.cos(w * t), -A * w ** 2 * np.sin(w * t),
                   -A * w ** 3 * np.cos(w * t)], axis=1)
    F = spec.F_amp * np.tanh(5.0 * np.sin(2.0 * np.pi * spec.f_F * t))
    rng = np.random.default_rng(spec.seed)
    noise = spec.noise * rng.standard_normal(n + 1) if spec.noise > 0.0 else np.zeros(n + 1)
    params = dict(spec.params)

    plant = _Slave(fmu_dir / "PneumaticActuator.fmu", "plant", dict(spec.plant))
    meas_refs = plant.refs("y", "v", "a", "p_P", "p_N")
    (F_ref,), (u_plant,) = plant.refs("F_ext"), plant.refs("u")
    ctrl = spi = None
    if spec.controller == "l1":
        ctrl = _Slave(fmu_dir / "L1FuzzyController.fmu", "ctrl", params)
        in_refs = ctrl.refs("y_ref", "y_ref_d", "y_ref_dd", "y_ref_ddd", "y", "v", "a", "p_P", "p_N")
    elif spec.controller in ("pid", "pi"):
        gains = {**(PI_GAINS if spec.controller == "pi" else {}), **params}
        ctrl = _Slave(fmu_dir / "PIDController.fmu", "ctrl", gains)
        in_refs = ctrl.refs("y_ref", "y_ref_d", "y", "v")
    elif spec.controller == "spi":
        spi = SPIController(K=params.get("K", SPI_K), alpha=params.get("alpha", 10.0),
                            lam=params.get("lambda", 2.5))
    else:
        raise ValueError(f"unknown controller {spec.controller!r}")
    u_ref = ctrl.refs("u")[0] if ctrl else None

    y = np.empty(n + 1)
    u = np.empty(n + 1)
    pP = np.empty(n + 1)
    pN = np.empty(n + 1)
    wall = time.perf_counter()
    try:
        for k in range(n + 1):
            plant.slave.setReal([F_ref], [F[k]])
            yk, vk, ak, pPk, pNk = plant.slave.getReal(meas_refs)
            ym = yk + noise[k]
            y[k], pP[k], pN[k] = yk, pPk, pNk
            if spi is not None:
                uk = spi.u
                spi.update(yr[k, 0], yr[k, 1], yr[k, 2], ym, vk, ak)
            else:
                if spec.controller == "l1":
                    ctrl.slave.setReal(in_refs, [*yr[k], ym, vk, ak, pPk, pNk])
                else:
                    ctrl.slave.setReal(in_refs, [yr[k, 0], yr[k, 1], ym, vk])
                (uk,) = ctrl.slave.getReal([u_ref])
            u[k] = uk
            if k == n:
                break
            plant.slave.setReal([u_plant], [uk])
            if spec.f_substeps <= 1:
                plant.slave.doStep(t[k], spec.h)
            else:
                dt = spec.h / spec.f_substeps
                for j in range(spec.f_substeps):
                    tj = t[k] + j * dt
                    if j:
                        plant.slave.setReal([F_ref], [spec.F_amp * math.tanh(5.0 * math.sin(2.0 * math.pi * spec.f_F * tj))])
                    plant.slave.doStep(tj, dt)
            if ctrl is not None:
                ctrl.slave.doStep(t[k], spec.h)
    finally:
        plant.free()
        if ctrl is not None:
            ctrl.free()
    wall = time.perf_counter() - wall

    e = yr[:, 0] - y
    lo, hi = spec.window
    sel = (t >= lo - 1e-9) & (t <= hi + 1e-9)
    ew, uw = e[sel], u[sel]
    out = {
        "mean_abs_e": float(np.mean(np.abs(ew))), "min_e": float(ew.min()), "max_e": float(ew.max()),
        "std_e": float(np.std(ew)), "max_abs_u": float(np.max(np.abs(uw))),
        "du_rms": float(np.sqrt(np.mean(np.diff(uw) ** 2))),
        "p_min": float(min(pP[sel].min(), pN[sel].min())), "p_max": float(max(pP[sel].max(), pN[sel].max())),
        "finite": bool(np.all(np.isfinite(ew))), "wall_s": wall,
    }
    if record:
        out["signals"] = {"t": t, "e": e, "u": u, "y": y, "y_ref": yr[:, 0], "F_ext": F, "p_P": pP, "p_N": pN}
    return out


def _row(spec: RunSpec) -> dict:
    row = {"controller": spec.controller, "w_over_pi": round(spec.w / math.pi, 6), "F_amp": spec.F_amp,
           "noise": spec.noise, "tag": spec.tag,
           "params": ";".join(f"{k}={v:g}" for k, v in spec.params),
           "plant": ";".join(f"{k}={v:g}" for k, v in spec.plant)}
    for k, v in spec.params:
        row[k] = v
    try:
        row.update(simulate(spec))
    except Exception as exc:  # an FMU that fails (e.g. a diverging loop) is a result, not a crash
        row.update({"mean_abs_e": math.nan, "max_abs_u": math.nan, "du_rms": math.nan, "finite": False,
                    "error": f"{type(exc).__name__}: {exc}"})
    return row


def run_grid(specs, workers: int = 2) -> list[dict]:
    """Runs the specs on a process pool (at most `workers`, default 2: the machine has 2 cores)."""
    specs = list(specs)
    workers = max(1, min(workers, 2, os.cpu_count() or 1))
    if workers == 1 or len(specs) < 2:
        return [_row(s) for s in specs]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(_row, specs, chunksize=4))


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


def write_csv(rows, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_FIELDS, extrasaction="ignore")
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
    full = {g: rs for g, rs in by_g.items() if len(rs) == 2}
    smooth = {g: rs for g, rs in full.items() if all(r["du_rms"] <= du_limit for r in rs)}
    pool = smooth or full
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


def _floats(text: str):
    return tuple(float(x) for x in text.split(",") if x.strip())


def cmd_sweep(args) -> int:
    out = Path(args.out)
    gammas = _floats(args.gammas) if args.gammas else GAMMAS
    ks = _floats(args.ks) if args.ks else KS
    variants = [int(v) for v in args.variants.split(",")]
    specs = reference_specs(args.fmu_dir)
    for v in variants:
        specs += grid_specs(v, gammas, ks, args.fmu_dir)
    t0 = time.perf_counter()
    rows = run_grid(specs, workers=args.workers)
    refs = [r for r in rows if r["controller"] != "l1"]
    write_csv(rows, out / "sweep.csv")
    print(f"{len(rows)} runs in {time.perf_counter() - t0:.0f} s -> {out / 'sweep.csv'}")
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
    return 0


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("sweep", help="Gamma x K sweep of the L1 controller (CSV + plots)")
    p.add_argument("--variants", default="0", help="comma-separated controller variants (default: %(default)s)")
    p.add_argument("--gammas", default="", help="comma-separated Gammas (default: 11 from 1e2 to 1e7)")
    p.add_argument("--ks", default="", help="comma-separated filter gains (default: 5,10,20,30,40,50,65)")
    p.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR), help="folder of the built FMUs (default: %(default)s)")
    p.add_argument("--out", default="build/sweep", help="output folder (default: %(default)s)")
    p.add_argument("--workers", type=int, default=2, help="worker processes, at most 2 (default: %(default)s)")
    p.set_defaults(func=cmd_sweep)
