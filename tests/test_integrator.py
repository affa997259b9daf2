"""The shared Dormand-Prince 5(4) integrator (fmu_src/common/integrator.c) alone, through the
C driver tests/integrator_driver.c, against closed-form solutions:

- order: with every step accepted and one step per call (fixed steps), halving the step
  divides the global error by 2^5;
- landing: every call ends exactly on t0 + h (bit for bit) and never evaluates beyond it;
- error control: a tighter rel_tol gives a smaller error, within a small multiple of rel_tol;
  a sharp transient (a stiff contact) and a trial stage outside f's domain are rejected and
  retried; the step-size proposal is carried from call to call, so that a restored
  (state, proposal) pair continues bit-identically.

The driver is built twice: as released (-O2) and with AddressSanitizer + UBSan, and every
test runs against both.
"""
from __future__ import annotations

import math
import os
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

from l1_pneumatic_cosim import compiler

HERE = Path(__file__).resolve().parent
COMMON = HERE.parent / "fmu_src" / "common"
OK, TOO_MANY_STEPS, STEP_TOO_SMALL = 0, 1, 2


def _has_runtime(cc: str, name: str) -> bool:
    out = subprocess.run([cc, f"-print-file-name={name}"], capture_output=True, text=True).stdout.strip()
    return os.path.isabs(out) and Path(out).exists()


@pytest.fixture(scope="module", params=["release", "sanitized"])
def driver(request, tmp_path_factory) -> Path:
    cc = compiler.find_compiler()
    if cc is None:
        pytest.skip("no C compiler")
    sanitize = request.param == "sanitized"
    if sanitize and not (_has_runtime(cc, "libasan.so") and _has_runtime(cc, "libubsan.so")):
        pytest.skip("the compiler's libasan / libubsan are not installed")
    exe = tmp_path_factory.mktemp("integrator") / f"integrator_driver_{request.param}"
    messages = compiler.compile_c([HERE / "integrator_driver.c", COMMON / "integrator.c"], exe, cc=cc,
                                  sanitize=sanitize, extra=["-Werror", f"-I{COMMON}"], libs=["-lm"])
    assert messages == ""
    return exe


@dataclass
class Call:
    status: int
    t0: float
    h: float
    accepted: int
    rejected: int
    evaluations: int
    reached: float
    h_next: float
    t_last: float    # time of the last rhs evaluation
    t_max: float     # the latest time rhs was given
    x: list[float]


def run(driver: Path, problem: str, rel_tol: float, t0: float, *steps: str | float, **options) -> list[Call]:
    """One Call per ode_dopri5 call. options: x0=[...], h_next=..., fixed=True, max_steps=N."""
    args = [problem, repr(rel_tol), repr(t0), *(s if isinstance(s, str) else repr(s) for s in steps)]
    if "x0" in options:
        args += ["--x0", ",".join(x.hex() for x in options["x0"])]
    if "h_next" in options:
        args += ["--h-next", options["h_next"].hex()]
    if options.get("fixed"):
        args.append("--fixed")
    if "max_steps" in options:
        args += ["--max-steps", str(options["max_steps"])]
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=0:halt_on_error=1", UBSAN_OPTIONS="halt_on_error=1")
    proc = subprocess.run([str(driver), *args], capture_output=True, text=True, timeout=60, env=env)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    calls = []
    for line in proc.stdout.splitlines():
        f = line.split()
        assert f[0] == "call"
        calls.append(Call(int(f[1]), *map(float.fromhex, f[2:4]), *map(int, f[4:7]), *map(float.fromhex, f[7:11]),
                          [float.fromhex(v) for v in f[11:]]))
    return calls


def oscillator(t: float) -> list[float]:
    return [math.cos(t), -math.sin(t)]


def decay(t: float) -> list[float]:
    return [math.exp(-t)]


EXACT = {"oscillator": oscillator, "decay": decay}


def error(call: Call, exact) -> float:
    return max(abs(a - b) for a, b in zip(call.x, exact(call.t0 + call.h)))


# --- order ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("problem, counts", [("oscillator", (50, 100, 200, 400)), ("decay", (100, 200, 400, 800))])
def test_fifth_order_with_fixed_steps(driver, problem, counts):
    """Error control off (rel_tol huge: every step accepted) and one step per call: the global
    error at T = 10 falls by 2^5 per halving of the step (log2 of the ratio within 5 +- 0.25)."""
    errors = []
    for n in counts:
        calls = run(driver, problem, 1e10, 0.0, f"{10.0 / n!r}*{n}", fixed=True)
        assert len(calls) == n and all(c.accepted == 1 and c.rejected == 0 for c in calls)
        errors.append(error(calls[-1], EXACT[problem]))
    orders = [math.log2(a / b) for a, b in zip(errors, errors[1:])]
    assert all(abs(p - 5.0) < 0.25 for p in orders), (errors, orders)


# --- landing -------------------------------------------------------------------------------------

# Where the steps are known: the error is far below rel_tol here, so the controller grows each
# step by its maximum 5x, and the step that reaches the end is cut to land there.
@pytest.mark.parametrize("t0, h, h_next, steps", [
    (0.0, 1e-3, 0.0, None),                 # from h_init = 1e-4
    (0.1, 0.7e-3, 0.0, None),
    (1.0 / 3.0, 0.1, 0.0, None),
    (12345.678, 7.3e-5, 0.0, None),         # t0 much larger than h
    (0.2, 2.9, 1e-3, None),
    (0.3, 1e-3, 1e-3 / 3.0, 2),             # h/3, then the rest (5h/3 would overshoot)
    (0.0, 0.123456789, 0.123456789 / 13, 3),  # h/13 + 5h/13 + the rest: no sliver step after it
    (0.0, 0.1, 0.1 * (1 - 1e-13), 1),       # a hair short of h: stretched to h, no sliver step
    (5.0, 1e-3, 0.25, 1),                   # far beyond h: one step, cut short
])
def test_each_call_lands_exactly_on_its_end(driver, t0, h, h_next, steps):
    (call,) = run(driver, "oscillator", 1e-8, t0, h, x0=[0.3, -0.2], h_next=h_next)
    assert call.status == OK and call.reached == h and call.rejected == 0
    assert call.t_last == t0 + h and call.t_max == t0 + h   # the end, bit for bit, and nothing beyond
    assert steps is None or call.accepted == steps
    # first same as last: 6 new evaluations per trial step plus the first stage of the call
    assert call.evaluations == 1 + 6 * (call.accepted + call.rejected)


def test_a_chain_of_odd_calls_ends_on_the_summed_time(driver):
    steps = [0.7e-3, 1.0 / 3.0, 1e-3, 0.123456789, 2.5e-5, 1.1]
    calls = run(driver, "oscillator", 1e-9, 0.0, *steps)
    t = 0.0
    for c, h in zip(calls, steps):
        assert c.t0 == t and c.t_last == t + h and c.reached == h
        t = t + h
    assert error(calls[-1], oscillator) < 10 * 1e-9


# --- error control -------------------------------------------------------------------------------

@pytest.mark.parametrize("problem", ["oscillator", "decay"])
def test_tighter_tolerance_gives_smaller_error_within_a_few_tolerances(driver, problem):
    tolerances = [1e-4, 1e-6, 1e-8, 1e-10]
    calls = [run(driver, problem, tol, 0.0, 10.0)[0] for tol in tolerances]
    errors = [error(c, EXACT[problem]) for c in calls]
    assert all(c.status == OK and c.rejected == 0 for c in calls)       # smooth: no step is refused
    assert all(b < a / 10 for a, b in zip(errors, errors[1:])), errors   # 100x tighter: >10x smaller
    assert all(e < 10 * tol for e, tol in zip(errors, tolerances)), errors
    steps = [c.accepted for c in calls]
    assert steps == sorted(steps) and steps[0] < steps[-1]


def test_the_error_norm_is_a_mean_over_the_states(driver):
    """Two identical copies of a system take exactly the steps of one (RMS, not a sum)."""
    (one,) = run(driver, "decay", 1e-8, 0.0, 10.0)
    (two,) = run(driver, "twin", 1e-8, 0.0, 10.0)
    assert two.x == [one.x[0], one.x[0]]
    assert (two.accepted, two.rejected, two.h_next) == (one.accepted, one.rejected, one.h_next)


def test_the_tolerance_is_relative_to_the_state(driver):
    """x0 = 1e6 (nominal 1): its relative error stays within a few rel_tol, and it takes about
    the steps of x0 = 1, not the 1e6^(1/5) = 16 times more that an absolute tolerance would."""
    (small,) = run(driver, "decay", 1e-8, 0.0, 10.0)
    (large,) = run(driver, "decay", 1e-8, 0.0, 10.0, x0=[1e6])
    assert abs(large.x[0] / 1e6 - math.exp(-10.0)) < 10 * 1e-8 * math.exp(-10.0)
    assert large.accepted < 4 * small.accepted


G, K, D, Y0 = 10.0, 1e5, 20.0, 0.05     # integrator_driver.c's contact problem


def contact(t: float) -> list[float]:
    """Free fall from Y0, then (t > t_c) the damped spring x'' = -G - K x - D x' in closed form."""
    t_c = math.sqrt(2 * Y0 / G)
    if t <= t_c:
        return [Y0 - G * t * t / 2, -G * t]
    tau, wd = t - t_c, math.sqrt(K - D * D / 4)
    z0, dz0 = G / K, -G * t_c            # about the spring's rest point -G/K
    e = math.exp(-D * tau / 2)
    b = (dz0 + D / 2 * z0) / wd
    z = e * (z0 * math.cos(wd * tau) + b * math.sin(wd * tau))
    dz = -D / 2 * z + e * wd * (-z0 * math.sin(wd * tau) + b * math.cos(wd * tau))
    return [z - G / K, dz]


@pytest.mark.parametrize("rel_tol", [1e-4, 1e-6, 1e-8, 1e-10])
def test_sharp_transient_steps_are_rejected_and_retried(driver, rel_tol):
    """Free flight is exact for the 5th-order method, so the steps grow by 5x per step; at the
    contact (a kink in x, a jump in x'') the error estimate refuses them until they fit."""
    T = 0.105                            # 5 ms into the contact, which lasts about 10 ms
    assert contact(T)[0] < 0.0
    (call,) = run(driver, "contact", rel_tol, 0.0, T)
    assert call.status == OK and call.rejected > 0 and call.reached == T
    exact = contact(T)
    scale = [rel_tol * (0.05 + 0.05), rel_tol * (1.0 + 1.0)]   # rel_tol (nominal + |x|), generously
    assert all(abs(a - b) < 20 * s for a, b, s in zip(call.x, exact, scale)), (call.x, exact)


def test_a_trial_stage_outside_the_domain_is_a_rejection(driver):
    """f is NaN for x < 0 (the plant's outside the cylinder): a first trial step over the whole
    interval leaves the domain; it is refused and retried smaller, never accepted."""
    (call,) = run(driver, "domain", 1e-8, 0.0, 10.0, h_next=10.0)
    assert call.status == OK and call.rejected > 0
    assert abs(call.x[0] - math.exp(-10.0)) < 10 * 1e-8


def test_the_proposal_is_carried_and_a_restored_state_continues_bit_identically(driver):
    """An FMU keeps (x, h_next) in its state: restarting the third call from the second call's
    x and h_next gives the uninterrupted run bit for bit; without the proposal it does not."""
    first = run(driver, "oscillator", 1e-8, 0.0, 0.5, 0.5, 0.5)
    assert first[1].h_next != first[0].h_next
    resumed = run(driver, "oscillator", 1e-8, 1.0, 0.5, x0=first[1].x, h_next=first[1].h_next)[0]
    assert resumed == first[2]
    fresh = run(driver, "oscillator", 1e-8, 1.0, 0.5, x0=first[1].x, h_next=0.0)[0]
    assert fresh.accepted > first[2].accepted and fresh.x != first[2].x


def test_a_step_cut_short_to_land_keeps_the_proposal_a_full_one_updates_it(driver):
    (short,) = run(driver, "decay", 1e-6, 0.0, 1e-3, h_next=0.25)
    assert short.accepted == 1 and short.h_next == 0.25       # cut to 1e-3 only to land: keeps 0.25
    (full,) = run(driver, "decay", 1e-6, 0.0, 1e-3, h_next=1e-3)
    assert full.accepted == 1 and full.h_next == 5 * 1e-3     # tiny error: the controller's maximum 5x


def test_failures_leave_the_last_accepted_state_and_the_proposal(driver):
    (call,) = run(driver, "oscillator", 1e-8, 0.0, 10.0, max_steps=3)
    assert call.status == TOO_MANY_STEPS and call.accepted + call.rejected == 3
    assert 0.0 < call.reached < 10.0 and call.h_next == 0.0   # the caller's proposal, untouched
    assert max(abs(a - b) for a, b in zip(call.x, oscillator(call.reached))) < 1e-12
    (call,) = run(driver, "decay", 1e-300, 0.0, 1.0, h_next=0.5)   # rel_tol that no step can meet
    assert call.status == STEP_TOO_SMALL and call.reached < 1e-3 and call.h_next == 0.5
    assert abs(call.x[0] - math.exp(-call.reached)) < 1e-12
