"""The Gamma x K grid of the tracking study: its runs (`grid_specs`, `reference_specs`), the
choice of the best Gamma (`best_gamma`, `best_of`), its CSV columns and its plot (`plot_grid`),
and `run_tracking_grid`, the grid run that `cosim study --run-grid` makes.
"""
from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np

from l1_pneumatic_cosim.loop import Scenario
from l1_pneumatic_cosim.loop.controllers import EXACT_GAINS, l1_interface, l1_variants
from l1_pneumatic_cosim.study.runs import SPI_K, StudySpec, run_specs
from l1_pneumatic_cosim.sweep.report import plot_summary, write_table

W_SLOW, W_FAST = 0.2 * math.pi, 0.4 * math.pi


def _gains() -> dict[int, tuple[str, float]]:
    """The filter gain of each L1 variant of the Gamma sweep and its value in the study (its
    default): K where the variant uses it (variant 0), else K_pc. The sweep's variants are those
    with the gradient laws of Gamma (0-3) and variant 4, their fixed linear twin (Gamma does
    nothing in it: a flat line beside them); variant 5 has its own rate, Omega_rate."""
    iface = l1_interface()
    sweep = [i for i in l1_variants().items if "Gamma" in i.uses or i.name == "linear"]
    gain = lambda item: "K" if "K" in item.uses else "K_pc"
    # the exact-state value where the FMU's default is the bench one (K_pc 15, not 4)
    return {i.value: (gain(i), float(EXACT_GAINS.get(gain(i), iface.variable(gain(i)).start))) for i in sweep}


#: variant -> (its filter gain, the gain's value in the study)
GAIN = _gains()
GAMMAS = tuple(float(g) for g in np.logspace(2, 7, 11))        # 1e2 ... 1e7, half decades
KS = (5.0, 10.0, 20.0, 30.0, 40.0, 50.0, 65.0)
CSV_FIELDS = ("tag", "controller", "variant", "Gamma", "K", "K_pc", "w_over_pi", "F_amp", "noise", "params",
              "plant", "mean_abs_e", "min_e", "max_e", "std_e", "max_abs_u", "du_rms", "p_min", "p_max",
              "finite", "wall_s", "error")


def scenarios() -> list[Scenario]:
    """Both trajectories, with and without the perturbation (in this order)."""
    return [Scenario(trajectory=t, perturbation=p, sensing="exact") for t in ("0.2pi", "0.4pi") for p in (True, False)]


def grid_specs(variant: int, gammas=GAMMAS, ks=KS, fmu_dir=None, extra=()) -> list[StudySpec]:
    """Gamma x K x {0.2 pi, 0.4 pi} x {perturbed, not} for one variant of the L1 controller.
    K is the variant's filter gain (GAIN): the parameter K in variant 0, K_pc in variants 1-4."""
    gain = GAIN[variant][0]
    specs = []
    for g, k, sc in itertools.product(gammas, ks, scenarios()):
        params = {"variant": variant, "Gamma": g, gain: k, **dict(extra)}
        specs.append(StudySpec("l1-v5", sc, params=tuple(sorted(params.items())), fmu_dir=fmu_dir,
                               tag=f"variant{variant}"))
    return specs


def reference_specs(fmu_dir=None) -> list[StudySpec]:
    """PID, PI and the fast-adaptation limit (K = 30) at both trajectories, with and without F."""
    out = []
    for ctrl, sc in itertools.product(("pid", "pi", "spi"), scenarios()):
        params = (("K", SPI_K),) if ctrl == "spi" else ()
        out.append(StudySpec(ctrl, sc, params=params, fmu_dir=fmu_dir, tag=ctrl))
    return out


def best_gamma(rows, variant: int, k: float, du_limit: float = 0.05):
    """The Gamma of `variant` at gain k with the smallest geometric mean of mean|e| over the two
    perturbed trajectories, among the Gammas whose du_rms <= du_limit on both (if none is smooth:
    among all). Returns (Gamma, smooth?)."""
    gain = GAIN[variant][0]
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



def finish_gamma_figure(fig, axes, path: Path, legends) -> None:
    """The dressing both Gamma plots share: the du_rms limit, the axis labels, the legends, the file."""
    from l1_pneumatic_cosim import figure
    for ax in axes[1]:
        ax.axhline(0.05, color="gray", ls="--", label="du_rms = 0.05 V")
        ax.set_xlabel("Gamma")
    axes[0, 0].set_ylabel("mean |e| over [5, 15] s (m)")
    axes[1, 0].set_ylabel("du_rms (V)")
    for ax in legends:
        ax.legend(fontsize=7)
    fig.tight_layout()
    figure.save(fig, path, reproducible=True)   # committed to docs: the same bytes whatever the matplotlib version


def plot_grid(rows, refs, variant: int, path: Path) -> None:
    """mean|e| and du_rms versus Gamma, one line per K; panels: trajectory x perturbation."""
    from l1_pneumatic_cosim import figure
    gain = GAIN[variant][0]
    cases = [(wp, F) for wp in (0.2, 0.4) for F in (200.0, 0.0)]
    fig, axes = figure.subplots(2, 4, figsize=(17, 7.5), sharex=True)
    ks = sorted({r[gain] for r in rows if r.get("variant") == variant})
    cmap = figure.colormap("viridis")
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
        axes[0, col].set_title(f"w = {wp:g} pi rad/s, {'F_amp = 200 N' if F else 'no perturbation'}")
    fig.suptitle(f"L1 fuzzy controller, variant {variant}: Gamma x {gain} sweep")
    finish_gamma_figure(fig, axes, path, legends=(axes[0, 0], axes[1, 0]))


def run_tracking_grid(out: Path, fmu_dir=None, variants=tuple(GAIN), gammas=GAMMAS, ks=KS, workers=2,
                      dask=None, progress: bool = False, log=None) -> list[dict]:
    """The Gamma x K grid of each variant plus PID, PI and the yardstick at both trajectories,
    with and without F: out/sweep.csv (+ .parquet), out/sweep_variantV.png, out/summary.png.
    `log` gets the best Gamma per K. Returns the rows."""
    specs = reference_specs(fmu_dir)
    for v in variants:
        specs += grid_specs(v, gammas, ks, fmu_dir)
    rows = run_specs(specs, workers=workers, dask=dask, progress=progress)
    refs = [r for r in rows if r["controller"] != "l1-v5"]
    out = Path(out)
    write_table(rows, CSV_FIELDS, out)
    for v in variants:
        plot_grid(rows, refs, v, out / f"sweep_variant{v}.png")
        gain = GAIN[v][0]
        for k in ks:
            g, smooth = best_gamma(rows, v, k)
            if g is None or log is None:
                continue
            sel = [r for r in rows if r.get("variant") == v and r[gain] == k and r["Gamma"] == g and r["F_amp"] > 0]
            txt = "  ".join(f"{r['w_over_pi']:g}pi: {r['mean_abs_e']:.3e} m du_rms {r['du_rms']:.3f} V"
                            for r in sorted(sel, key=lambda r: r["w_over_pi"]))
            log(f"variant {v} {gain}={k:g}: best Gamma {g:.3g}{'' if smooth else ' (none smooth)'}  {txt}")
    l1 = [{**r, "filter gain (K or K_pc)": r[GAIN[r["variant"]][0]]} for r in rows if r["controller"] == "l1-v5"]
    plot_summary(l1, ["Gamma", "filter gain (K or K_pc)"] + (["variant"] if len(variants) > 1 else []),
                 out / "summary.png", title="L1 Gamma x K grid", log_axes=["Gamma"])
    return rows
