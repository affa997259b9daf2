"""What each stop costs under dry friction (study.friction_stops): the least du^2 of a pulse against
a quadratic program solved here, the force-rate fit on signals of known gains, the speed above which
sliding holds against a central difference of the friction law, the note's arithmetic, and the fit
on the plant."""
import numpy as np
import pytest

from l1_pneumatic_cosim.study.friction_stops import (force_rate_fit, shortest_affordable_pulse, smoothest_pulse_cost,
                                                     stable_sliding_speed, stop_cost_note)

FRICTION = {"F_c": 100.0, "F_s": 150.0, "v_s": 0.01}


def _least_du2(area: float, n: int, h: float) -> float:
    """min sum_{k=1..n} (u_k - u_{k-1})^2 over u_1..u_{n-1} with u_0 = u_n = 0 and h sum(u) = area:
    the KKT system of the quadratic program (2 L u = mu h 1, L the second-difference matrix)."""
    m = n - 1
    L = 2 * np.eye(m) - np.eye(m, k=1) - np.eye(m, k=-1)
    direction = np.linalg.solve(L, np.ones(m))
    u = direction * area / (h * direction.sum())
    return float(np.sum(np.diff(np.concatenate([[0.0], u, [0.0]])) ** 2))


@pytest.mark.parametrize("n", [20, 40, 80])
def test_the_smoothest_pulse_costs_what_the_sampled_optimum_costs(n):
    h, area = 1e-3, 0.105
    exact = _least_du2(area, n, h)
    # the closed form is the continuous optimum: it undercuts the sampled one by O(1/n^2)
    assert smoothest_pulse_cost(area, n * h, h) == pytest.approx(exact, rel=2.0 / n ** 2)
    assert smoothest_pulse_cost(area, n * h, h) <= exact


def test_the_shortest_affordable_pulse_inverts_the_cost():
    for budget in (0.5, 2.0, 16.0):
        T = shortest_affordable_pulse(0.105, budget, 1e-3)
        assert smoothest_pulse_cost(0.105, T, 1e-3) == pytest.approx(budget, rel=1e-12)
    assert shortest_affordable_pulse(0.105, 1.0, 1e-3) > shortest_affordable_pulse(0.105, 2.0, 1e-3)


def test_the_force_rate_fit_recovers_known_gains():
    # a force driven as F' = G u - K v + c with known gains, stepped exactly over each held step
    rng = np.random.default_rng(1)
    h, n, G, K, c = 1e-3, 5000, 476.0, 22500.0, -4.5
    u = np.repeat(rng.normal(0.0, 1.0, n // 10), 10)
    v = 0.03 * np.sin(np.arange(n) * h * 2 * np.pi * 0.7)
    force = np.concatenate([[0.0], np.cumsum((G * u[:-1] - K * (v[:-1] + v[1:]) / 2 + c) * h)])
    fit = force_rate_fit(u, v, force, h)
    assert fit["G"] == pytest.approx(G, rel=1e-9) and fit["K"] == pytest.approx(K, rel=1e-9)
    assert fit["c"] == pytest.approx(c, abs=1e-6) and fit["r2"] == pytest.approx(1.0)
    noisy = force_rate_fit(u, v, force + rng.normal(0.0, 0.05, n), h)      # 0.05 N of noise on the force
    assert noisy["G"] == pytest.approx(G, rel=0.02) and noisy["r2"] < 1.0


def test_sliding_holds_above_the_speed_where_the_stribeck_slope_falls_below_b_v():
    """Against a central difference of the friction law written here, F_c + (F_s - F_c) exp(-(v/v_s)^2)
    (the tanh is 1 at these speeds): the negative slope equals b_v at the speed, and is below it
    above."""
    def slope(v, dv=1e-7):
        f = lambda x: FRICTION["F_c"] + (FRICTION["F_s"] - FRICTION["F_c"]) * np.exp(-(x / FRICTION["v_s"]) ** 2)
        return -(f(v + dv) - f(v - dv)) / (2 * dv)
    for b_v in (50.0, 150.0, 1000.0):
        v = stable_sliding_speed(FRICTION, b_v)
        assert slope(v) == pytest.approx(b_v, rel=1e-5)
        assert slope(1.05 * v) < b_v < slope(0.95 * v)
        assert v > FRICTION["v_s"] / np.sqrt(2)
    # a viscous term steeper than the branch's steepest: sliding holds at every speed past it
    assert stable_sliding_speed(FRICTION, 1e5) == pytest.approx(FRICTION["v_s"] / np.sqrt(2))


def _stop_runs(du_rms: float, stops: int) -> dict:
    return {("law", t): {"du_rms_all": du_rms, "stick_events": stops} for t in ("0.2pi", "0.4pi")}


def test_the_stop_note_prices_each_stop_against_the_budget():
    fits = {t: {"G": 500.0, "K": 25000.0, "c": 0.0, "r2": 0.99} for t in ("0.2pi", "0.4pi")}
    text = stop_cost_note(fits, _stop_runs(0.1, 25), 15000, 1e-3)
    # Q = 50 / 500 = 0.1 V s; 12 Q^2 Ts / T^3 at 20 ms = 15 V^2; 2 x 50 / 25000 = 4 mm
    assert "Q = 50 N / G = 0.100 V s" in text and "15.0 V^2 over 20 ms" in text and "= 4.0 mm" in text
    # 0.1 V over 15000 steps = 150 V^2 over 25 stops, 6 a stop, x4 the 37.5 V^2; 1.5 V^2 a stop allowed:
    # (12 x 0.01 x 1e-3 / 1.5)^(1/3) = 43 ms
    assert "spends 150 V^2 and stops 25 times (6.0 V^2 a stop, x4.0 the budget)" in text
    assert "allows 1.50 V^2 a stop: a pulse of at least 43 ms" in text
    assert "more than the whole budget" in text
    within = stop_cost_note(fits, _stop_runs(0.04, 25), 15000, 1e-3)
    assert "more than the whole budget" not in within


@pytest.mark.slow
def test_the_fit_on_the_plant_explains_the_force_rate():
    # l1-bench's dry-friction run: the valve's force rate per volt and the air spring are positive and
    # the three terms explain the force's rate (the fit is the study's premise, not a tuning)
    from l1_pneumatic_cosim.study.friction_stops import force_rate_run
    from l1_pneumatic_cosim.study.friction_oracle import FORCE_RATE_GAINS
    fit = force_rate_run("0.4pi")
    assert fit["G"] > 0 and fit["K"] > 0 and fit["r2"] > 0.95
    # the upper bound's sweep starts at about the plant's own force rate, as the study says
    assert min(FORCE_RATE_GAINS) == pytest.approx(fit["G"], rel=0.03)


def test_stop_prices_divide_the_run_by_its_stops():
    from l1_pneumatic_cosim.study.friction_stops import stop_prices
    prices = stop_prices({"a": {"du_rms_all": 0.1, "stick_events": 25}, "b": {"du_rms_all": 0.02, "stick_events": 0}},
                         15000)
    # 0.1^2 x 15000 = 150 V^2 against the 0.05^2 x 15000 = 37.5 V^2 budget
    assert prices["a"] == pytest.approx({"spent": 150.0, "stops": 25, "per_stop": 6.0, "allowed": 1.5,
                                         "over_budget": 4.0})
    # a run that never stops counts as one stop
    assert prices["b"]["per_stop"] == pytest.approx(6.0) and prices["b"]["allowed"] == pytest.approx(37.5)


def test_a_run_is_counted_in_its_steps():
    from l1_pneumatic_cosim.loop import Scenario
    from l1_pneumatic_cosim.study.friction_stops import run_grid
    assert run_grid() == (15000, 1e-3)                         # 15 s at 1 ms
    assert run_grid(Scenario(stop=2.0, step=2e-3)) == (1000, 2e-3)
