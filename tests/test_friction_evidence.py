"""The dry-friction evidence of the study's section "The bench-adaptive default (variant 6)": the
counts it is built on, checked on signals whose answer is known."""
import numpy as np
import pytest

from l1_pneumatic_cosim.study.bench_friction import stick_events
from l1_pneumatic_cosim.study.friction_oracle import reversals


def test_stick_events_counts_each_stop_once():
    t = np.linspace(0.0, 10.0, 10001)
    v = 0.03 * np.cos(0.2 * np.pi * t)          # the 0.2 pi reference's velocity: at rest near 2.5 and 7.5 s
    assert stick_events(v, 1e-3) == 2
    # a velocity that hovers at the threshold (noise of 0.2 mm/s) still counts one stop per reversal
    rng = np.random.default_rng(0)
    assert stick_events(v + 2e-4 * rng.standard_normal(t.size), 1e-3) == 2


def test_stick_events_counts_a_stick_slip_cycle():
    # 20 slips of 50 mm/s from rest, each followed by a stop: 20 stops
    cycle = np.concatenate([np.zeros(30), 0.05 * np.sin(np.linspace(0.0, np.pi, 40))])
    assert stick_events(np.tile(cycle, 20), 1e-3) == 20
    assert stick_events(np.zeros(1000), 1e-3) == 0     # never moved: never came to rest


def test_reversals_of_the_two_references():
    # y_r = A sin(w t) over [0, 15] s: cos(w t) = 0 at t = (k + 1/2) pi / w
    assert reversals("0.2pi") == len([k for k in range(20) if (k + 0.5) / 0.2 < 15.0]) == 3
    assert reversals("0.4pi") == len([k for k in range(20) if (k + 0.5) / 0.4 < 15.0]) == 6


def _made_up_lever_runs(e_over: dict, du_over: dict) -> dict:
    """A run per lever row and trajectory with mean abs(e) and du_rms at the given multiples of their
    targets (row index -> multiple; the rest at 2x), the other fields fixed."""
    from l1_pneumatic_cosim.study.bench_friction import FRICTION_LEVERS
    from l1_pneumatic_cosim.study.bench_sensing import TARGET_DU_RMS, TARGET_MEAN_ABS_E
    runs = {}
    for i, (what, *_) in enumerate(FRICTION_LEVERS):
        for t in ("0.2pi", "0.4pi"):
            runs[(what, t)] = {"finite": True, "sat_after_1s": 0.0, "stick_events": 12,
                               "mean_abs_e": e_over.get(i, 2.0) * TARGET_MEAN_ABS_E[t],
                               "du_rms_all": du_over.get(i, 2.0) * TARGET_DU_RMS,
                               "fast_du2_share": 0.5, "fast_time_share": 0.5, "fast_second_du_rms": (0.01, 0.2)}
    return runs


def test_friction_summary_reads_the_trade_off_and_the_verdict_from_the_rows():
    from l1_pneumatic_cosim.study.bench_friction import FRICTION_LEVERS, friction_summary
    # row 1 is accurate but chatters (0.5 x 3 = 1.5), row 2 smooth but off (1.6 x 0.9 = 1.44): no row on target
    text = friction_summary(_made_up_lever_runs({1: 0.5, 2: 1.6}, {1: 3.0, 2: 0.9}))
    assert "each over its target, is at least 1.44 at 0.2pi and 1.44 at 0.4pi" in text
    assert text.endswith("On target in both trajectories: none of these.")
    assert "have mean abs(e) 1.60-1.60x the target" in text       # the one smooth row
    # a row within both targets: the product falls to 1 or below and the row is named
    text = friction_summary(_made_up_lever_runs({3: 0.9}, {3: 0.8}))
    assert "is at least 0.72 at 0.2pi and 0.72 at 0.4pi" in text
    assert text.endswith(f"On target in both trajectories: {FRICTION_LEVERS[3][0]}.")


def test_stribeck_damping_is_the_slope_of_the_friction_curve():
    """Against a central difference of the plant's friction law (docs/model.md section 1.3), written
    here: (F_c + (F_s - F_c) exp(-(v/v_s)^2)) tanh(v/v_t), away from v = 0 where the tanh is 1."""
    from l1_pneumatic_cosim.plant.params import PlantParams
    from l1_pneumatic_cosim.study.bench_sensing import stribeck_damping, stribeck_pole
    fr = {"F_c": 100.0, "F_s": 150.0, "v_s": 0.01}
    v_t = 1e-3

    def force(v):
        return (fr["F_c"] + (fr["F_s"] - fr["F_c"]) * np.exp(-(v / fr["v_s"]) ** 2)) * np.tanh(v / v_t)
    v = np.linspace(0.012, 0.03, 50)             # tanh(v/v_t) = 1 to 1e-10 here
    h = 1e-7
    slope = -(force(v + h) - force(v - h)) / (2 * h)
    assert np.allclose([stribeck_damping(fr, x) for x in v], slope, rtol=1e-6, atol=1e-3)
    # the steepest: the largest central-difference slope of the Stribeck term over a fine grid
    grid = np.linspace(1e-4, 0.05, 200001)
    stribeck = (fr["F_s"] - fr["F_c"]) * np.exp(-(grid / fr["v_s"]) ** 2)
    assert stribeck_damping(fr) == pytest.approx(np.max(-np.gradient(stribeck, grid)), rel=1e-6)
    plant = PlantParams()
    assert stribeck_pole(fr) == (stribeck_damping(fr) - plant.b_v) / plant.M
    assert stribeck_pole(fr, 0.05) < 0                  # far above v_s the viscous term wins: sliding holds


def _speed_runs(du_nominal: dict, du_friction: dict) -> dict:
    """observer_speed_table's runs with the given du_rms per obs_w0 (the same at both speeds), errors
    within their target."""
    from l1_pneumatic_cosim.study.bench_friction import OBSERVER_SPEEDS
    return {(w, name, t): {"finite": True, "sat_after_1s": 0.0, "mean_abs_e": 1e-4,
                           "du_rms_all": (du_nominal if name == "no friction" else du_friction)[w]}
            for w in OBSERVER_SPEEDS for name in ("no friction", "dry friction") for t in ("0.2pi", "0.4pi")}


def test_observer_speed_note_reads_the_crossing_and_the_verdict_from_the_runs():
    from l1_pneumatic_cosim.study.bench_friction import observer_speed_note
    rising = {100.0: 0.09, 150.0: 0.16, 200.0: 0.21, 300.0: 0.3, 400.0: 0.4}
    text = observer_speed_note(_speed_runs({100.0: 0.008, 150.0: 0.02, 200.0: 0.04, 300.0: 0.12, 400.0: 0.25}, rising))
    assert "takes du_rms above 0.05 V between 200 and 300 rad/s" in text
    assert "rises at every faster observer in both trajectories (on target with friction: none)" in text
    assert text.endswith("before its own noise costs more chatter than the target allows.")
    # quiet up to 300 rad/s, above the 243 1/s pole, and one friction run on target: the verdict turns
    text = observer_speed_note(_speed_runs({100.0: 0.008, 150.0: 0.02, 200.0: 0.04, 300.0: 0.045, 400.0: 0.25},
                                           {**rising, 150.0: 0.04}))
    assert "between 300 and 400 rad/s" in text and "(on target with friction: 150 (0.2pi), 150 (0.4pi))" in text
    assert text.endswith("stays within the chatter target without friction here.")


def test_t4_note_names_the_nearest_row_and_the_price_of_a_stop(monkeypatch):
    from l1_pneumatic_cosim.study import bench_friction as bf
    # row 6 is 1.3x off in its worse trajectory (e), row 2 1.4x (du): row 6 is the nearest
    runs = _made_up_lever_runs({6: 1.3, 2: 0.5}, {6: 0.9, 2: 1.4})
    shipped = [what for what, _, ov in bf.FRICTION_LEVERS if not ov]
    for k, what in enumerate(shipped):        # 10 stops; 0.1 / 0.2 V over 15000 steps: 150 / 600 V^2
        for t in ("0.2pi", "0.4pi"):
            runs[(what, t)].update(du_rms_all=0.1 * (k + 1), stick_events=10)
    monkeypatch.setattr(bf, "friction_table", lambda: ([], runs))
    monkeypatch.setattr(bf, "damping_t4_clause", lambda: "the damping law's clause")   # its own test
    monkeypatch.setattr(bf, "latency_t4_clause", lambda: "; the latency clause")        # its own test
    monkeypatch.setattr(bf.friction_map, "t4_clause", lambda: "; the map's clause")     # tests/test_friction_map.py
    text = bf.t4_note()
    assert text.endswith("(\"What each stop costs\"); the damping law's clause; the latency clause; the map's clause")
    assert text.startswith(f"the nearest to target of the dry-friction table's rows in both trajectories is "
                           f"{bf.FRICTION_LEVERS[6][0]}: x1.30 / x1.30 of its targets")
    # 150 / 10 = 15 and 600 / 10 = 60 V^2 a stop; 37.5 / 10 = 3.75 allowed for both
    assert "spend 15.0-60.0 V^2 of du^2 a stop where the run's budget allows 3.75-3.75 V^2 a stop" in text


def _latency_runs(du: dict, fine_du: dict, late_du: dict) -> tuple[dict, dict]:
    """encoder_table's runs with du_rms per (friction) on the bench encoder and on the fine one (the same
    for every law and trajectory, errors within target), and latency_runs' with du_rms per delay."""
    from l1_pneumatic_cosim.study import bench_friction as bf
    base = {"finite": True, "sat_after_1s": 0.0, "mean_abs_e": 1e-4}
    laws = [what for what, *_ in bf.ENCODER_LAWS] + [bf.DAMPING_WHAT]
    encoder = {(what, r, f, t): {**base, "du_rms_all": (du if r == bf.bench_resolution() else fine_du)[f]}
               for what in laws for r in (bf.bench_resolution(), bf.ENCODER_FINE) for f in (False, True)
               for t in ("0.2pi", "0.4pi")}
    late = {("delay", d, t): {**base, "du_rms_all": late_du[d]} for d in bf.DELAYS for t in ("0.2pi", "0.4pi")}
    late[("delayed-searched", bf.DELAYED_TRAJECTORY)] = {**base, "du_rms_all": 0.055}      # x1.10 of 0.05 V
    for t, du in (("0.2pi", 0.058), ("0.4pi", 0.049)):                                    # x1.16, on target
        late[("feedthrough-searched", t)] = {**base, "du_rms_all": du}
    return encoder, late


#: the law searched on the bench observer, x1.20 of its du_rms target
BENCH_SEARCHED = {t: {"finite": True, "sat_after_1s": 0.0, "mean_abs_e": 1e-4, "du_rms_all": 0.06}
                  for t in ("0.2pi", "0.4pi")}


def test_latency_note_reads_the_encoder_and_the_delay_from_the_runs(monkeypatch):
    from l1_pneumatic_cosim.study import bench_friction as bf
    # the fine encoder takes the noise off (0.04 -> 0.004 V) and leaves the chatter (0.2 -> 0.18 V);
    # a sample of delay takes the exact-state law from 0.03 V to 2 V
    encoder, late = _latency_runs({False: 0.04, True: 0.2}, {False: 0.004, True: 0.18}, {0: 0.03, 1: 2.0, 2: 3.0})
    assert bf.latency_limited(encoder, late)
    text = bf.latency_note(encoder, late, BENCH_SEARCHED)
    assert text.startswith("**What limits the bench laws: latency, not resolution.** The same laws with an encoder "
                           "1000 times finer (1 nm instead of 1 µm")
    assert "falls to x0.10-x0.10 of the bench encoder's" in text and "it stays at x0.90-x0.90" in text
    assert "So their chatter with friction is not the sensor's noise." in text
    assert "One sample (1 ms) of delay takes it off target at 0.2π, 0.4π" in text
    assert "x1.10 of its targets there, against x1.20 for the law searched on the bench observer. One sample of " \
           "latency alone, with no sensor noise, keeps this law off target." in text
    assert ": x1.16 / x0.98 of its targets, against x1.20 / x1.20 without (on target with feedthrough: 0.4π)." in text
    assert "which no finer encoder gives. Searched on exact v and a one sample older" in text
    assert text.endswith("without (on target with feedthrough: 0.4π).")
    monkeypatch.setattr(bf, "encoder_table", lambda: ([], encoder))
    monkeypatch.setattr(bf, "latency_runs", lambda: late)
    clause = bf.latency_t4_clause()
    assert clause.startswith("; what keeps the bench laws off target with dry friction is the delay")
    assert clause.endswith("the damping law searched for it is x1.16 / x0.98, on target at 0.4π)")
    # a fine encoder that takes the chatter off too: resolution, not latency
    encoder, _ = _latency_runs({False: 0.04, True: 0.2}, {False: 0.004, True: 0.04}, {0: 0.03, 1: 2.0, 2: 3.0})
    assert not bf.latency_limited(encoder, late)
    text = bf.latency_note(encoder, late, BENCH_SEARCHED)
    assert "a finer encoder takes off more than 50 % of some friction run's chatter" in text
    assert "(on target with friction on the finer encoder: `l1-bench` (0.2π)" in text
    monkeypatch.setattr(bf, "encoder_table", lambda: ([], encoder))
    assert bf.latency_t4_clause() == ""
    # a delay that changes nothing
    encoder, late = _latency_runs({False: 0.04, True: 0.2}, {False: 0.004, True: 0.18}, {0: 0.03, 1: 0.03, 2: 0.03})
    assert not bf.latency_limited(encoder, late)
    late[("delayed-searched", bf.DELAYED_TRAJECTORY)]["du_rms_all"] = 0.04                 # on target
    text = bf.latency_note(encoder, late, BENCH_SEARCHED)
    assert "does not take it off target where it is on target without." in text
    assert "With one sample of latency and no sensor noise this law can be on target. The loop itself" in text
    assert text.endswith("without (on target with feedthrough: 0.4π).")


def _run(e: float, du: float) -> dict:
    return {"finite": True, "sat_after_1s": 0.0, "mean_abs_e": e, "du_rms_all": du}


def test_off_friction_note_names_the_misses_and_the_nominal_comparison():
    """The damping law's runs without friction, made up: it misses only at one C_max (the note says
    so, and that it is no default); on every plant on target and more accurate than `l1-bench`, the
    note says neither."""
    from l1_pneumatic_cosim.study.bench_friction import off_friction_note
    from l1_pneumatic_cosim.study.bench_sensing import TARGET_MEAN_ABS_E
    from l1_pneumatic_cosim.study.robustness import plant_cases
    plants = plant_cases()
    good = {(c.name, t): _run(0.5 * TARGET_MEAN_ABS_E[t], 0.01) for c in plants for t in ("0.2pi", "0.4pi")}
    fixed = {t: _run(0.6 * TARGET_MEAN_ABS_E[t], 0.01) for t in ("0.2pi", "0.4pi")}
    default = {t: _run(0.3 * TARGET_MEAN_ABS_E[t], 0.01) for t in ("0.2pi", "0.4pi")}
    text = off_friction_note(good, fixed, default)
    assert f"is on target in {len(good)} of the {len(good)} runs" in text and "no default" not in text
    low = [c.name for c in plants if c.grid and c.grid[1] == 6e-9]
    bad = dict(good)
    for name in low:
        bad[(name, "0.2pi")] = _run(1.5 * TARGET_MEAN_ABS_E["0.2pi"], 0.01)
    bad[(low[0], "0.2pi")] = _run(1.7 * TARGET_MEAN_ABS_E["0.2pi"], 0.01)
    text = off_friction_note(bad, fixed, default)
    assert f"on target in {len(good) - len(low)} of the {len(good)} runs" in text
    assert f"its worst is {low[0]}, 0.2π" in text and "x1.70, and every miss is at C_max 6e-09" in text
    assert text.endswith("it would need its G and K learned per plant.")
    bad[("nominal", "0.4pi")] = _run(0.7 * TARGET_MEAN_ABS_E["0.4pi"], 0.01)   # on target, behind l1-bench
    assert off_friction_note(bad, fixed, default).endswith("less accurate than `l1-bench` at 0.4π.")
