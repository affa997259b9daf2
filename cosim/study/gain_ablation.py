"""The ablation of variant 5, the L1 FMU's gain-adaptive default (docs/model.md section 2.7), on the
robustness scenarios of l1_pneumatic_cosim.study.robustness (`python -m l1_pneumatic_cosim.study.gain_ablation [FMU_DIR [JSON]]`),
for the section "Ablation of the gain-adaptive controller's parts" of docs/tracking-study.md.

Parts the FMU has a parameter for are switched with it (the probe, theta_hat's law, Omega_rate); the
others (the normalised filter gain, the piecewise-constant law, the leak-free filter input, beta)
with the options of the Python reference (controller.L1Options) in the loop with the plant FMU
(l1_pneumatic_cosim.study.loops.run_loop). The reference with default options is the FMU's law.
"""
from __future__ import annotations

import math
from pathlib import Path

from l1_pneumatic_cosim.argtypes import Parser
from l1_pneumatic_cosim.controller import L1FuzzyController, L1Options, L1Params
from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.fmu.store import L1, MODELS, ensure_fmus
from l1_pneumatic_cosim.loop import Scenario
from l1_pneumatic_cosim.loop.controllers import EXACT_REFERENCE
from l1_pneumatic_cosim.recording import write_json
from l1_pneumatic_cosim.study import robustness as R
from l1_pneumatic_cosim.loop.metrics import loop_metrics
from l1_pneumatic_cosim.study.loops import StepLoop, run_loop
from l1_pneumatic_cosim.study.runs import run_specs
from l1_pneumatic_cosim.sweep.parallel import local_fmu, map_runs


# --- the study: the robustness table of l1_pneumatic_cosim.study.robustness for variant 5, and its ablation ---------

#: the FMU variant 5 (docs/model.md section 2.7) and its fixed twin; the presets compared with them
GAIN_PARAMS = {"variant": 5, "Omega_rate": 1.0}
FMU_COLUMNS = {
    "l1-gain": ("l1-v5", GAIN_PARAMS),
    "l1-gain-gamma0": ("l1-v5", {**GAIN_PARAMS, "Omega_rate": 0.0}),
}
TABLE_COLUMNS = ("l1-gain", "l1-gain-gamma0")
LABELS = {"l1-gain": "variant 5 (Omega_rate 1)", "l1-gain-gamma0": "its twin (Omega_rate 0)"}
#: the ablation on the FMU: key -> (label, parameters over GAIN_PARAMS)
FMU_ABLATION = {
    "no-probe": ("probe off (A_probe 0)", {"A_probe": 0.0}),
    "theta-10": ("theta_hat on (theta_rate 10)", {"theta_rate": 10.0}),
    "theta-100": ("theta_hat on (theta_rate 100)", {"theta_rate": 100.0}),
    "gamma-100": ("Omega_rate 100 (the variant 3 default's Gamma)", {"Omega_rate": 100.0}),
}
#: the ablation with the Python reference (variant 5, its default parameters): key -> (label,
#: controller.L1Options fields); "reference" is the reference with default options, the FMU's law
REFERENCE_ABLATION = {
    "reference": ("reference = variant 5", {}),
    "no-normalise": ("Omega_hat estimated, K not normalised", {"normalise": False}),
    "no-sigma": ("sigma_hat off", {"pc": False}),
    "leak": ("r with -Omega_hat u_k (variant 3's r)", {"leakfree": False}),
    "no-beta": ("beta off", {"beta": False}),
}


def _reference_run(item) -> dict:
    """One closed loop of the reference on a robustness case: (case index, trajectory, L1Options
    fields, fmu_dir)."""
    ci, traj, opts, fmu_dir = item
    case = R.cases()[ci]
    sc = Scenario(trajectory=traj, events=case.events, sensing="exact")
    ctrl = L1FuzzyController(L1Params(**{**EXACT_REFERENCE, "variant": 5}), L1Options(**opts))
    try:
        sig = run_loop(sc, local_fmu(Path(fmu_dir) / "PneumaticActuator.fmu"), dict(case.plant),
                       controller=StepLoop(ctrl))
        out = loop_metrics(sig, sc.metric_window())
    except Exception as exc:     # a diverging loop is a result
        out = {"mean_abs_e": math.nan, "max_abs_u": math.nan, "du_rms": math.nan, "finite": False,
               "error": f"{type(exc).__name__}: {exc}"}
    out.update(trajectory=traj, case=case.name, Omega_end=ctrl.Omega_hat)
    return out


def run_study(fmu_dir, workers: int = 2) -> dict:
    """All runs: {"table": rows of l1_pneumatic_cosim.study.robustness for TABLE_COLUMNS and the FMU ablation,
    "reference": {key: rows}} (rows carry tag "case|key" and trajectory)."""
    extra = dict(FMU_COLUMNS)
    extra.update({k: ("l1-v5", {**GAIN_PARAMS, **p}) for k, (_, p) in FMU_ABLATION.items()})
    keys = (*TABLE_COLUMNS, *FMU_ABLATION)
    rows = run_specs(R.specs(keys, fmu_dir=fmu_dir, extra=extra), workers=workers)
    items = [(ci, t, opts, str(fmu_dir)) for _, opts in REFERENCE_ABLATION.values()
             for ci in range(len(R.cases())) for t in R.TRAJECTORIES]
    prows = map_runs(_reference_run, items, workers=workers)
    n = len(R.cases()) * len(R.TRAJECTORIES)
    ref = {k: prows[i * n:(i + 1) * n] for i, k in enumerate(REFERENCE_ABLATION)}
    return {"table": rows, "reference": ref}


def report(res: dict) -> list[str]:
    """Markdown: the ablation of variant 5's adaptive parts on every robustness scenario."""
    index = R.by_case(res["table"])
    out = ["Cells: mean abs(e) m / max abs(u) V / du_rms V at 0.2 pi ; 0.4 pi. FMU columns: variant 5 with one "
           "parameter changed; reference columns: the Python reference (controller/l1_fuzzy.py, the FMU's law) "
           "with one part switched off by its options (controller.L1Options).", ""]
    cols = [LABELS["l1-gain"], *(lab for lab, _ in FMU_ABLATION.values()), *(lab for lab, _ in REFERENCE_ABLATION.values())]
    out += ["| scenario | " + " | ".join(cols) + " |", "|---|" + "---|" * len(cols)]

    def cell(r):
        if not r.get("finite", False):
            return "diverged"
        return f"{r['mean_abs_e']:.2e}/{r['max_abs_u']:.1f}/{r['du_rms']:.3f}"
    for ci, case in enumerate(R.cases()):
        cells = [" ; ".join(cell(index[(case.name, k, t)]) for t in R.TRAJECTORIES) for k in ("l1-gain", *FMU_ABLATION)]
        for k in REFERENCE_ABLATION:
            pr = res["reference"][k]
            cells.append(" ; ".join(cell(pr[2 * ci + j]) for j in range(2)))
        out.append(f"| {case.name} | " + " | ".join(cells) + " |")
    omega = {(r["case"], r["trajectory"]): r["Omega_end"] for r in res["reference"]["reference"]}
    out += ["", "Omega_hat at t = 15 s (the reference; the plant's gain is about 28 m/s^3/V x (C_max / 1e-8) / "
            "(M / 17 kg)): " + "; ".join(f"{c.name} {omega[(c.name, '0.4pi')]:.1f}" for c in R.cases()) + "."]
    return out


def main(argv=None) -> int:
    p = Parser(prog="python -m l1_pneumatic_cosim.study.gain_ablation", description=__doc__.split("\n\n")[0])
    p.add_argument("fmu_dir", nargs="?", type=Path, default=None, metavar="FMU_DIR",
                   help="the FMU folder (default: the one every command uses, built there on first use)")
    p.add_argument("json", nargs="?", type=Path, default=None, metavar="JSON", help="also write the runs here")
    args = p.parse_args(argv)
    try:
        folder = ensure_fmus(MODELS, args.fmu_dir)[L1].parent
        res = run_study(folder)
        if args.json is not None:
            write_json(res, args.json)
    except (CosimError, OSError) as e:
        return p.report(e)
    print("\n".join(report(res)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
