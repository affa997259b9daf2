"""The joint retune for dry friction (study.friction_search) and the study's note on it
(bench_friction.retune_note), and the fixed law's search for friction (--law fixed) and its note
(bench_friction.fixed_search_note), checked on made-up badness and runs whose answer is known."""
import math
import threading
import warnings

import numpy as np
import pytest

from l1_pneumatic_cosim.study.bench_friction import FRICTION_RETUNE, retune_note
from l1_pneumatic_cosim.study.default_runs import fmu_defaults
from l1_pneumatic_cosim.study.friction_search import FRICTION_CASE, GAINS, evaluate, score
from l1_pneumatic_cosim.study.robustness import FRICTION, cases


def _badness(others: float, slow: float, fast: float) -> dict:
    b = {(c.name, t): others for c in cases() for t in ("0.2pi", "0.4pi")}
    b[(FRICTION_CASE, "0.2pi")], b[(FRICTION_CASE, "0.4pi")] = slow, fast
    return b


def test_the_friction_case_is_the_robustness_scenario_with_dry_friction():
    assert FRICTION_CASE == next(c.name for c in cases() if c.plant == FRICTION)


def test_score_is_the_friction_runs_while_the_others_stay_on_target():
    # the other 22 runs below the 3 % margin: no penalty, the 0.4 pi run plus a fifth of the 0.2 pi one
    assert score(_badness(0.5, 2.0, 1.0)) == pytest.approx(1.0 + 0.2 * 2.0)
    assert score(_badness(0.97, 2.0, 1.0)) == pytest.approx(1.4)


def test_score_penalises_another_run_leaving_its_target():
    # one other run at 1.07 (0.1 above the margin): 10 x 0.1 on top, so a retune that buys the
    # friction run with another one scores worse than one that leaves the friction run as it was
    b = _badness(0.5, 2.0, 0.9)
    b[("nominal", "0.2pi")] = 1.07
    assert score(b) == pytest.approx(0.9 + 0.4 + 1.0)
    assert score(b) > score(_badness(0.5, 2.0, 1.5))


def test_score_caps_a_saturating_friction_run_and_not_a_saturating_other_run():
    assert score(_badness(0.5, math.inf, math.inf)) == pytest.approx(5.0 + 0.2 * 10.0)
    assert score(_badness(math.inf, 1.0, 1.0)) == math.inf


def test_the_search_covers_gains_of_the_default_and_the_retune_names_each():
    shipped = fmu_defaults()
    assert all(k in shipped for k in GAINS) and set(FRICTION_RETUNE) == set(GAINS)
    assert FRICTION_RETUNE != {k: shipped[k] for k in GAINS}


def test_a_set_the_fmu_refuses_scores_as_the_worst_capped_run():
    # Omega_lo above Omega_n (40): fmi2ExitInitializationMode refuses it, the search must not stop
    shipped = fmu_defaults()
    refused = {k: shipped[k] for k in GAINS} | {"Omega_lo": 60.0}
    assert evaluate(refused) == pytest.approx(5.0 + 0.2 * 10.0 + 10.0)


def _run(e: float, du: float) -> dict:
    return {"finite": True, "mean_abs_e": e, "du_rms_all": du, "sat_after_1s": 0.0}


def _runs(nominal: tuple, friction: tuple) -> dict:
    runs = {(c.name, t): _run(1e-4, 0.01) for c in cases() for t in ("0.2pi", "0.4pi")}
    for t, e in zip(("0.2pi", "0.4pi"), nominal):
        runs[("nominal", t)] = _run(e, 0.01)
    for t, (e, du) in zip(("0.2pi", "0.4pi"), friction):
        runs[(FRICTION_CASE, t)] = _run(e, du)
    return runs


def test_retune_note_counts_each_sensing_and_states_the_price():
    retune = {"bench": _runs((3e-4, 4e-4), ((5e-4, 0.07), (6e-4, 0.04))),
              "noisy-bench": _runs((3e-4, 4e-4), ((5e-4, 0.07), (6e-4, 0.06)))}
    default = {s: _runs((1e-4, 2e-4), ((3e-4, 0.3), (3e-4, 0.15))) for s in retune}
    fixed = {s: _runs((2e-4, 2.5e-4), ((5e-4, 0.09), (5e-4, 0.06))) for s in retune}
    note = retune_note(retune, default, fixed)
    assert "23 of 24 (bench; misses: " in note and "22 of 24 (noisy-bench; misses: " in note
    assert "x3.00 / x2.00" in note                             # nominal: 3e-4 / 1e-4 and 4e-4 / 2e-4
    assert "at 0.2pi that one stays off target" in note and "keeps its shipped gains" in note
    assert f"k_vel {FRICTION_RETUNE['k_vel'] / fmu_defaults()['k_vel']:.1f}x" in note


def test_retune_note_says_so_when_the_retune_costs_no_accuracy():
    same = {s: _runs((1e-4, 2e-4), ((3e-4, 0.04), (3e-4, 0.04))) for s in ("bench", "noisy-bench")}
    note = retune_note(same, same, same)
    assert "24 of 24 (bench)" in note and "keeps the nominal accuracy" in note and "keeps its shipped" not in note


@pytest.mark.slow
def test_the_search_command_starts_from_the_shipped_gains(capsys):
    # one evaluation: Nelder-Mead has only its start, the shipped gains, to report
    import json
    from l1_pneumatic_cosim.study.friction_search import main
    assert main(["--evaluations", "1", "--quiet"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    shipped = {k: float(fmu_defaults()[k]) for k in GAINS}
    assert json.loads(line.split(": ", 1)[1]) == shipped
    # Nelder-Mead runs on the gains' logarithms: its start is exp(log(gain)), which may differ from the gain
    # in the last bit, and the dry-friction run's stick-slip is chaotic enough for that to show
    start = {k: float(np.exp(np.log(v))) for k, v in shipped.items()}
    assert float(line.split()[2].rstrip(":")) == pytest.approx(evaluate(start), abs=1e-4)


# --- the fixed law's search (--law fixed) ---

def test_draw_laws_is_seeded_log_uniform_within_the_box():
    from l1_pneumatic_cosim.study.friction_search import FIXED_BOX, draw_laws
    laws = draw_laws(4000, seed=3)
    assert draw_laws(5, seed=3) == laws[:5] and draw_laws(5, seed=4) != laws[:5]
    for k, (lo, hi) in FIXED_BOX.items():
        x = np.log([law[k] for law in laws])
        assert lo <= math.exp(x.min()) and math.exp(x.max()) <= hi
        # log-uniform: the logs' mean is mid-range within 4 standard errors, their spread the uniform's
        width = math.log(hi / lo)
        assert abs(x.mean() - math.log(lo * hi) / 2) < 4 * width / math.sqrt(12 * x.size)
        assert x.std() == pytest.approx(width / math.sqrt(12), rel=0.05)


def test_fixed_evaluate_is_the_worse_friction_run_capped(monkeypatch):
    from l1_pneumatic_cosim.study import friction_search as fs
    asked = []

    def fake(gains, trajectory):
        asked.append(trajectory)
        return gains[trajectory]
    monkeypatch.setattr(fs, "fixed_badness", fake)
    assert fs.fixed_evaluate({"0.2pi": 1.3, "0.4pi": 0.9}) == pytest.approx(1.3)
    assert fs.fixed_evaluate({"0.2pi": 0.8, "0.4pi": 1.6}) == pytest.approx(1.6)
    assert fs.fixed_evaluate({"0.2pi": 0.8, "0.4pi": math.inf}) == pytest.approx(CAP_FAST)
    asked.clear()
    # a 0.2 pi run already at the fast run's cap decides: the 0.4 pi run is not run
    assert fs.fixed_evaluate({"0.2pi": math.inf, "0.4pi": 0.5}) == pytest.approx(CAP_SLOW) and asked == ["0.2pi"]


CAP_SLOW, CAP_FAST = 10.0, 5.0


def test_the_caps_are_the_searches_caps():
    from l1_pneumatic_cosim.study.friction_search import CAP
    assert CAP == (CAP_SLOW, CAP_FAST)


def test_a_fixed_law_the_fmu_refuses_is_infinitely_bad():
    from l1_pneumatic_cosim.study.friction_search import fixed_badness
    assert fixed_badness({"obs_w0": 0.0}, "0.2pi") == math.inf


def test_the_fixed_law_searched_names_the_box_gains():
    from l1_pneumatic_cosim.study.bench_friction import FIXED_DRAW, FRICTION_FIXED
    from l1_pneumatic_cosim.study.friction_search import FIXED_BOX
    assert set(FRICTION_FIXED) == set(FIXED_BOX)
    assert FIXED_DRAW["samples"] == 3000 and 0 <= FIXED_DRAW["on_target_slow"] <= FIXED_DRAW["samples"]


def test_fixed_search_note_states_the_miss_and_the_price():
    from l1_pneumatic_cosim.study.bench_friction import fixed_search_note
    searched = {"bench": _runs((3e-4, 3.5e-4), ((5.234e-4, 0.0625), (6e-4, 0.049))),
                "noisy-bench": _runs((3e-4, 3.5e-4), ((5.5e-4, 0.07), (6.5e-4, 0.06)))}
    fixed = {s: _runs((2e-4, 2.5e-4), ((5e-4, 0.09), (5e-4, 0.06))) for s in searched}
    note = fixed_search_note(searched, fixed)
    assert "0.2pi x1.25 / x1.25 of their targets" in note and "0.4pi x0.83 / x0.98" in note
    assert "23 of 24 (bench; misses: " in note and "22 of 24 (noisy-bench; misses: " in note
    assert "x1.50 / x1.40 `l1-bench`'s" in note and "no fixed law of this structure" in note
    on = {s: _runs((3e-4, 3.5e-4), ((4e-4, 0.04), (6e-4, 0.049))) for s in searched}
    assert "is on target with friction at both speeds" in fixed_search_note(on, fixed)


@pytest.mark.slow
def test_the_fixed_search_starts_from_the_best_drawn_law():
    # three laws at 0.2 pi drawn on two processes, one Nelder-Mead evaluation: its start, the best
    # of the draw, is the result
    from l1_pneumatic_cosim.study.friction_search import draw_laws, fixed_badness, fixed_evaluate, search_fixed
    laws = draw_laws(3, seed=0)
    slow = [fixed_badness(g, "0.2pi") for g in laws]
    release = threading.Event()
    waiting = threading.Thread(target=release.wait)     # the caller has a thread, as under pytest-xdist
    waiting.start()
    try:
        with warnings.catch_warnings(record=True) as caught:   # Python 3.12+ warns of a fork with threads
            warnings.simplefilter("always")
            best, value, drawn = search_fixed(3, 0, 1, workers=2, progress=lambda _: None)
    finally:
        release.set()
        waiting.join()
    assert not [w for w in caught if "multi-threaded" in str(w.message)]
    assert drawn == {"samples": 3, "on_target_slow": sum(b <= 1.0 for b in slow), "best_slow": min(slow)}
    assert best == pytest.approx(laws[int(np.argmin(slow))], rel=1e-12)
    assert value == pytest.approx(fixed_evaluate(best))


@pytest.mark.slow
def test_the_quoted_draw_is_no_better_than_any_law_of_it():
    # FIXED_DRAW's best is the minimum over its 3000 laws (seed 0): no law of the draw may beat it,
    # and none of them is on target at 0.2 pi if the draw says none is (checked on its first 24)
    from l1_pneumatic_cosim.study.bench_friction import FIXED_DRAW
    from l1_pneumatic_cosim.study.friction_search import draw_laws, fixed_badness
    slow = [fixed_badness(g, "0.2pi") for g in draw_laws(FIXED_DRAW["samples"], seed=0)[:24]]
    assert min(slow) >= FIXED_DRAW["best_slow"] - 5e-4
    assert sum(b <= 1.0 for b in slow) <= FIXED_DRAW["on_target_slow"]


@pytest.mark.parametrize("quiet", [False, True])
def test_the_fixed_search_command_says_the_draw_once(quiet, monkeypatch, capsys):
    # the draw's summary comes once: as a progress line, or (--quiet) with the result
    from l1_pneumatic_cosim.study import friction_search as fs

    def fake(samples, seed, evaluations, workers, progress):
        progress("drawn: 1 of 7 on target at 0.2pi, the best at 0.9000")
        progress("evaluation 1")
        return {"lam": 12.0}, 0.9, {"samples": 7, "on_target_slow": 1, "best_slow": 0.9}
    monkeypatch.setattr(fs, "search_fixed", fake)
    assert fs.main(["--law", "fixed", *(["--quiet"] if quiet else [])]) == 0
    out = capsys.readouterr().out.splitlines()
    assert sum(line.startswith("drawn") for line in out) == 1
    assert ("evaluation 1" in out) is not quiet and out[-1] == 'best score 0.9000: {"lam": 12.0}'


@pytest.mark.parametrize("option, value, message", [("--samples", "0", "must be at least 1"),
                                                    ("--workers", "0", "must be at least 1"),
                                                    ("--evaluations", "0", "must be at least 1"),
                                                    ("--seed", "-1", "must be 0 or more")])
def test_the_search_command_refuses_bad_counts_in_one_line(option, value, message, capsys):
    from l1_pneumatic_cosim.study.friction_search import main
    with pytest.raises(SystemExit) as stop:
        main(["--law", "fixed", option, value])
    assert stop.value.code == 1                      # the command line's error policy: one line, exit 1
    prog = "python -m l1_pneumatic_cosim.study.friction_search"
    assert capsys.readouterr().err.strip().splitlines() == [
        f"{prog}: error: argument {option}: {message} (see {prog} --help)"]
