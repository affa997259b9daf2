"""Can a retune of the default alone handle dry friction? A search over its seven gains.

    python -m l1_pneumatic_cosim.study.friction_search [--evaluations 220]

The study's dry-friction table (docs/tracking-study.md, "The bench-adaptive default (variant 6)")
moves one lever at a time. This searches the default's gains jointly: Nelder-Mead (scipy) on their
logarithms, from the shipped values, minimising

    badness of the dry-friction run at 0.4 pi + 0.2 x that at 0.2 pi
    + 10 x how far the worst of the other 22 bench-sensing runs is above 0.97

(badness: the larger of mean |e| and du_rms over their targets, 1 on the edge; study.bench_sensing).
The 0.4 pi run comes first because it is the one within reach; the penalty keeps the other robustness
runs on target with a 3 % margin. Each evaluation is the 24 bench-sensing runs (about 2 s); the 220
evaluations take about 8 minutes. It prints the best gains, which the study keeps as
bench_friction.FRICTION_RETUNE and measures again on all its runs.
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from l1_pneumatic_cosim.study.robustness import FRICTION_CASE

#: the gains searched, in the order of the search vector
GAINS = ("k_hf", "Omega_lo", "z_D", "K_pc", "lambda", "obs_w0", "k_vel")
MARGIN = 0.97          # the other runs' worst badness allowed before the penalty starts
PENALTY = 10.0
WEIGHT_SLOW = 0.2      # the 0.2 pi friction run's weight beside the 0.4 pi one's
CAP = (10.0, 5.0)      # badness caps (0.2 pi, 0.4 pi): a saturating run is inf, and simplex points stay comparable


def score(badness: dict) -> float:
    """The objective from each run's badness, keyed (scenario name, trajectory)."""
    others = max(b for (name, _), b in badness.items() if name != FRICTION_CASE)
    slow = min(badness[(FRICTION_CASE, "0.2pi")], CAP[0])
    fast = min(badness[(FRICTION_CASE, "0.4pi")], CAP[1])
    return fast + WEIGHT_SLOW * slow + PENALTY * max(0.0, others - MARGIN)


def evaluate(gains: dict) -> float:
    """score() of the default with these gains on the 24 bench-sensing runs; a set the FMU refuses
    (Omega_lo above Omega_n, say) scores as badly as a capped run can."""
    from l1_pneumatic_cosim.errors import CosimError
    from l1_pneumatic_cosim.study.bench_sensing import badness, scenario_runs
    try:
        runs = scenario_runs("l1", "bench", {f"controller.{k}": float(v) for k, v in gains.items()})
    except CosimError:
        return CAP[1] + WEIGHT_SLOW * CAP[0] + PENALTY
    return score({key: badness(m, key[1]) for key, m in runs.items()})


def search(start: dict, evaluations: int, progress=print) -> tuple[dict, float]:
    """Nelder-Mead from `start` (every name of GAINS) on the logarithms of the gains, so each stays
    positive and moves by ratios; the best gains and their score."""
    from scipy.optimize import minimize

    def objective(x):
        gains = dict(zip(GAINS, np.exp(x)))
        value = evaluate(gains)
        progress(f"{value:.4f} " + json.dumps({k: round(float(v), 4) for k, v in gains.items()}))
        return value
    res = minimize(objective, np.log([float(start[k]) for k in GAINS]), method="Nelder-Mead",
                   options={"maxfev": evaluations, "xatol": 1e-3, "fatol": 1e-3})
    return {k: float(v) for k, v in zip(GAINS, np.exp(res.x))}, float(res.fun)


def main(argv=None) -> int:
    from l1_pneumatic_cosim.study.default_runs import fmu_defaults
    p = argparse.ArgumentParser(prog="python -m l1_pneumatic_cosim.study.friction_search",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--evaluations", type=int, default=220, help="how many sets of gains to run (each: 24 runs)")
    p.add_argument("--quiet", action="store_true", help="print only the result, not each evaluation")
    args = p.parse_args(argv)
    shipped = fmu_defaults()
    best, value = search({k: shipped[k] for k in GAINS}, args.evaluations,
                         progress=(lambda _: None) if args.quiet else print)
    print(f"best score {value:.4f}:", json.dumps({k: float(f"{v:.4g}") for k, v in best.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
