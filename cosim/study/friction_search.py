"""Can a retune handle dry friction? Two searches, of the default's gains and of the fixed law's.

    python -m l1_pneumatic_cosim.study.friction_search [--evaluations 220]
    python -m l1_pneumatic_cosim.study.friction_search --law fixed [--samples 3000 --seed 0 --evaluations 500]

The study's dry-friction table (docs/tracking-study.md, "The bench-adaptive default (variant 6)")
moves one lever at a time. The first search retunes the default's seven gains jointly: Nelder-Mead
(scipy) on their logarithms, from the shipped values, minimising

    badness of the dry-friction run at 0.4 pi + 0.2 x that at 0.2 pi
    + 10 x how far the worst of the other 22 bench-sensing runs is above 0.97

(badness: the larger of mean |e| and du_rms over their targets, 1 on the edge; study.bench_sensing).
The 0.4 pi run comes first because it is the one within reach; the penalty keeps the other robustness
runs on target with a 3 % margin. Each evaluation is the 24 bench-sensing runs (about 2 s); the 220
evaluations take about 8 minutes. It prints the best gains, which the study keeps as
bench_friction.FRICTION_RETUNE and measures again on all its runs.

The second (--law fixed) asks whether any fixed law of `l1-bench`'s structure (variant 4 on the
observer) is on target on the two dry-friction runs alone, whatever it costs elsewhere: `samples`
laws drawn log-uniform from FIXED_BOX (seeded) are run at 0.2 pi, the hard one, and Nelder-Mead
from the best of them minimises the worse badness of the two friction runs (bench sensing). A few
minutes on two workers. It prints how many of the drawn laws are on target at 0.2 pi and the best law,
which the study keeps as bench_friction.FRICTION_FIXED and measures again on all its runs.
"""
from __future__ import annotations

import json
import math

import numpy as np

from l1_pneumatic_cosim.study.robustness import FRICTION_CASE
from l1_pneumatic_cosim.sweep.parallel import map_runs

#: the gains searched, in the order of the search vector
GAINS = ("k_hf", "Omega_lo", "z_D", "K_pc", "lambda", "obs_w0", "k_vel")
MARGIN = 0.97          # the other runs' worst badness allowed before the penalty starts
PENALTY = 10.0
WEIGHT_SLOW = 0.2      # the 0.2 pi friction run's weight beside the 0.4 pi one's
CAP = (10.0, 5.0)      # badness caps (0.2 pi, 0.4 pi): a saturating run is inf, and simplex points stay comparable
#: the fixed law's search: `l1-bench`'s eight gains, each drawn log-uniform from its range (wide
#: around l1-bench's 12, 10, 4, 20, 40, 100, 1262, 8.8)
FIXED_BOX = {"lambda": (3.0, 30.0), "alpha": (2.0, 40.0), "K_pc": (0.7, 12.0), "z_D": (3.0, 80.0),
             "Omega_n": (15.0, 150.0), "obs_w0": (40.0, 400.0), "obs_k": (50.0, 3000.0), "obs_c": (0.5, 40.0)}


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


def nelder_mead(evaluate_gains, start: dict, evaluations: int, progress=print) -> tuple[dict, float]:
    """Nelder-Mead from `start` on the logarithms of its gains, so each stays positive and moves by
    ratios; the best gains and their value."""
    from scipy.optimize import minimize
    names = tuple(start)

    def objective(x):
        gains = dict(zip(names, np.exp(x)))
        value = evaluate_gains(gains)
        progress(f"{value:.4f} " + json.dumps({k: round(float(v), 4) for k, v in gains.items()}))
        return value
    res = minimize(objective, np.log([float(start[k]) for k in names]), method="Nelder-Mead",
                   options={"maxfev": evaluations, "xatol": 1e-3, "fatol": 1e-3})
    return {k: float(v) for k, v in zip(names, np.exp(res.x))}, float(res.fun)


def search(start: dict, evaluations: int, progress=print) -> tuple[dict, float]:
    """The default's retune: nelder_mead of evaluate() from `start` (every name of GAINS)."""
    return nelder_mead(evaluate, {k: start[k] for k in GAINS}, evaluations, progress)


def fixed_badness(gains: dict, trajectory: str) -> float:
    """badness of `l1-bench` with these gains on the dry-friction run (bench sensing); a set the FMU
    refuses is infinitely bad."""
    from l1_pneumatic_cosim.errors import CosimError
    from l1_pneumatic_cosim.study.bench_sensing import badness, measure
    from l1_pneumatic_cosim.study.default_runs import FIXED
    from l1_pneumatic_cosim.study.robustness import FRICTION
    try:
        m = measure(FIXED, trajectory, "bench", {f"controller.{k}": float(v) for k, v in gains.items()}, plant=FRICTION)
    except CosimError:
        return math.inf
    return badness(m, trajectory)


def fixed_evaluate(gains: dict) -> float:
    """The fixed law's objective: the worse badness of the two dry-friction runs, capped (CAP) so that
    simplex points stay comparable; the 0.4 pi run is skipped where the 0.2 pi one already decides."""
    slow = min(fixed_badness(gains, "0.2pi"), CAP[0])
    return slow if slow >= CAP[1] else max(slow, min(fixed_badness(gains, "0.4pi"), CAP[1]))


def draw_laws(samples: int, seed: int) -> list[dict]:
    """`samples` sets of the fixed law's gains, each gain log-uniform in FIXED_BOX (numpy, seeded)."""
    rng = np.random.default_rng(seed)
    lo, hi = (np.log([r[i] for r in FIXED_BOX.values()]) for i in (0, 1))
    return [dict(zip(FIXED_BOX, map(float, np.exp(x)))) for x in rng.uniform(lo, hi, size=(samples, len(FIXED_BOX)))]


def _slow_badness(gains: dict) -> float:
    return fixed_badness(gains, "0.2pi")


def search_fixed(samples: int, seed: int, evaluations: int, workers: int = 2,
                 progress=print) -> tuple[dict, float, dict]:
    """The fixed law's search: draw_laws() run at 0.2 pi (on `workers` processes), then nelder_mead of
    fixed_evaluate() from the best of them. Returns the best gains, their value and what the draw
    found: how many laws, how many on target at 0.2 pi, and the best 0.2 pi badness."""
    laws = draw_laws(samples, seed)
    slow = map_runs(_slow_badness, laws, workers=workers, chunksize=16)     # the sweeps' pool: no fork of threads
    best = int(np.argmin(slow))
    drawn = {"samples": samples, "on_target_slow": int(sum(b <= 1.0 for b in slow)), "best_slow": float(slow[best])}
    progress(f"drawn: {drawn['on_target_slow']} of {samples} on target at 0.2pi, the best at {drawn['best_slow']:.4f}")
    gains, value = nelder_mead(fixed_evaluate, laws[best], evaluations, progress)
    return gains, value, drawn


def main(argv=None) -> int:
    from l1_pneumatic_cosim.argtypes import Parser, positive_int, seed
    from l1_pneumatic_cosim.study.default_runs import fmu_defaults
    p = Parser(prog="python -m l1_pneumatic_cosim.study.friction_search",
               description=__doc__.split("\n\n")[0])
    p.add_argument("--law", choices=("default", "fixed"), default="default",
                   help="retune the default's gains (its 24 runs per evaluation) or search the fixed law's for friction")
    p.add_argument("--evaluations", type=positive_int, default=None,
                   help="how many sets of gains Nelder-Mead runs (default 220, or 500 with --law fixed)")
    p.add_argument("--samples", type=positive_int, default=3000, help="--law fixed: how many laws to draw")
    p.add_argument("--seed", type=seed, default=0, help="--law fixed: the draw's seed")
    p.add_argument("--workers", type=positive_int, default=2, help="--law fixed: processes for the draw")
    p.add_argument("--quiet", action="store_true", help="print only the result, not each evaluation")
    args = p.parse_args(argv)
    progress = (lambda _: None) if args.quiet else print
    if args.law == "fixed":
        best, value, drawn = search_fixed(args.samples, args.seed, args.evaluations or 500, args.workers, progress)
        if args.quiet:                     # else the progress lines have said it before the simplex ran
            print(f"drawn {drawn['samples']}: {drawn['on_target_slow']} on target at 0.2pi, the best at "
                  f"{drawn['best_slow']:.4f}")
    else:
        shipped = fmu_defaults()
        best, value = search({k: shipped[k] for k in GAINS}, args.evaluations or 220, progress)
    print(f"best score {value:.4f}:", json.dumps({k: float(f"{v:.4g}") for k, v in best.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
