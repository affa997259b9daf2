"""Which L1 variant uses which parameter is declared once, in the items of the Enumeration type
L1Variant of fmu_src/L1FuzzyController/model.toml (what the SSP package binds, the master's
refusal of a parameter the variant ignores and the table of docs/model.md section 2.5 read it).
Here the declaration is held to the FMU and to the Python reference: changing a parameter a
variant ignores leaves its output identical, bit for bit, over recorded closed-loop inputs;
changing one it uses changes the output. Variants 0-5 are laws of the exact v and a: each runs on
exact sensing with the exact-state gains (fmu_util.EXACT_L1) over inputs recorded from the former
default's loop; variant 6 on bench sensing with its defaults, over its own closed loop, long
enough (3 s) for its gain estimates to leave their warm-up and settle."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from l1_pneumatic_cosim.controller.l1_fuzzy import VARIANT_NAMES, L1FuzzyController, L1Params
from l1_pneumatic_cosim.loop.controllers import l1_interface, l1_unused_parameters, l1_variants
from fmu_util import EXACT_L1, EXACT_V5
from recordings import record_closed_loop
from recordings import replay as replay_inputs

N = 600
#: variant 6's recording: its model gain leaves Omega_n after gain_warmup (1 s) and, on the nominal
#: plant, settles on the velocity branch (k_vel gain_vel above k_hf gain_hf) within 3 s
N6 = 3000
VARIANTS = tuple(i.value for i in l1_variants().items)
#: the parameters that depend on the variant, from the declaration
SELECTED = sorted(l1_variants().selected)


@pytest.fixture(scope="module")
def recorded(plant_fmu, l1_fmu):
    """The inputs of the former default's loop (variant 5 on exact sensing), for variants 0-5."""
    return record_closed_loop(plant_fmu, l1_fmu, N, EXACT_V5)


@pytest.fixture(scope="module")
def recorded6(plant_fmu, l1_fmu):
    """The inputs of the default's loop (variant 6 on bench sensing), for variant 6."""
    return record_closed_loop(plant_fmu, l1_fmu, N6)


@pytest.fixture(scope="module")
def recordings(recorded, recorded6):
    return lambda variant: recorded6 if variant == 6 else recorded


def _changed(name: str, defaults: dict) -> float:
    """A clearly different, still valid value of the parameter (bounds and orderings kept);
    defaults: the run's values of the others."""
    value = float(defaults[name])
    if name.startswith("c_"):                    # a centre moves by a fifth of its membership width
        return value + 0.2 * float(defaults["w_" + name.split("_")[1]])
    if name == "Omega_min":
        return 0.5 * value
    if name == "Omega_max":                      # down to Omega_0: the estimate cannot rise at all
        return float(defaults["Omega_0"])
    if name == "theta_max":                      # a bound the estimates reach at Gamma 1e3
        return 1e-4
    if name == "Omega_hi" or name == "Omega_lo":  # variant 5's bounds, down (up) to its start value
        return float(defaults["Omega_n"])
    if name == "N_probe":
        return 12
    if name == "dither_N":                       # an integer (the reference refuses others)
        return 48
    if name in ("vel_pressure", "lockin_comb"):  # a switch: the other regressor set, the other lock-in
        return 1 - value
    if name == "Omega_0":                        # far enough from the lower bound the estimate falls to
        return 1.0
    return value * 1.7 if value else 0.3


def _base(variant: int) -> dict:
    """Each variant where its estimates move: Gamma 1e4 / 1e3 for the gradient laws of 0-3,
    variant 5 at its own rate with theta_hat learning (so that the fuzzy parameters matter), all
    on exact sensing with the exact-state gains; variant 6 at its defaults (bench sensing)."""
    if variant == 6:
        return {"variant": 6}
    if variant == 5:
        return {**EXACT_L1, "variant": 5, "Omega_rate": 1.0, "theta_rate": 100.0}
    return {**EXACT_L1, "variant": variant, "Gamma": 1e4 if variant == 0 else 1e3}


@pytest.fixture(scope="module")
def defaults(l1_fmu):
    from l1_pneumatic_cosim.master import FMUDescription
    return FMUDescription("controller", l1_fmu).defaults()


def test_the_reference_names_the_declared_variants():
    assert VARIANT_NAMES == tuple(i.name for i in l1_variants().items)
    assert VARIANTS == tuple(range(len(VARIANT_NAMES)))
    with pytest.raises(ValueError, match="gain_adaptive"):
        L1Params(variant=len(VARIANT_NAMES))


def test_no_preset_sets_a_parameter_its_variant_ignores():
    from l1_pneumatic_cosim.loop.controllers import CONTROLLERS, L1_MODEL
    for key, spec in CONTROLLERS.items():
        if spec.model == L1_MODEL:
            values = {"variant": l1_interface().variable("variant").start, **spec.parameters}
            # ignored whatever the controller measures (l1-bench's Omega_n is its bench observer's)
            ignored = set.intersection(*(l1_unused_parameters(values["variant"], {**values, "sensing": mode})
                                         for mode in (0, 1)))
            assert not set(spec.parameters) & ignored, key


def test_the_bases_cover_every_variant():
    assert {_base(v)["variant"] for v in VARIANTS} == set(VARIANTS)
    assert _base(6).get("sensing", l1_interface().variable("sensing").start) == 1


@pytest.mark.parametrize("variant", VARIANTS)
def test_ignored_parameters_change_nothing_and_used_ones_do(l1_fmu, recordings, defaults, variant):
    base, recorded = _base(variant), recordings(variant)
    ref, _ = replay_inputs(l1_fmu, recorded, base)
    unused = l1_unused_parameters(variant, base)
    assert unused < set(SELECTED)
    wrong = []
    for name in SELECTED:
        if variant == 6 and name in HUNTING:     # they act only while the command hunts: the test below
            continue
        u, _ = replay_inputs(l1_fmu, recorded, {**base, name: _changed(name, {**defaults, **base})})
        if np.array_equal(u, ref) != (name in unused):
            wrong.append(f"{name} ({'declared ignored, but changes u' if name in unused else 'declared used, but changes nothing'})")
    assert not wrong, f"variant {variant}: " + "; ".join(wrong)


#: variant 6's hunting floor: parameters that act only while the law's command hunts
HUNTING = ("hunt_floor", "hunt_level", "hunt_lp", "hunt_tau", "hunt_rise", "hunt_fall")


def test_variant6_hunting_parameters_act_while_the_command_hunts(l1_fmu, recorded6, defaults):
    """With hunt_level at the median of this loop's own chatter after the warm-up, the floor rises
    and falls in the run, and each hunting parameter changes u; without friction, at the defaults,
    the floor never rises and none of them changes anything."""
    assert set(HUNTING) <= set(SELECTED) - l1_unused_parameters(6, {"variant": 6})
    warm = {"variant": 6, "gain_warmup": 0.3}
    u_default, diag = replay_inputs(l1_fmu, recorded6, warm, ("chatter", "Omega_floor"))
    assert np.all(diag[:, 1] == float(defaults["Omega_lo"]))            # no hunting on this loop
    for name in HUNTING:
        u, _ = replay_inputs(l1_fmu, recorded6, {**warm, name: _changed(name, {**defaults, **warm})})
        assert np.array_equal(u, u_default), name
    base = {**warm, "hunt_level": float(np.median(diag[300:, 0]))}
    ref, diag = replay_inputs(l1_fmu, recorded6, base, ("Omega_floor",))
    floor = diag[:, 0]
    assert np.max(floor) > float(defaults["Omega_lo"]) + 1.0 and np.any(np.diff(floor) < 0)   # it rose and fell
    for name in HUNTING:
        u, _ = replay_inputs(l1_fmu, recorded6, {**base, name: _changed(name, {**defaults, **base})})
        assert not np.array_equal(u, ref), name


def test_bench_sensing_uses_omega_n_whatever_the_variant(l1_fmu, recorded, defaults):
    """Omega_n is variant 5's, and also the bench observer's model gain (also_used_when): on the
    default bench sensing too."""
    bench = {"variant": 4, "sensing": 1, "obs_input": 0}
    assert "Omega_n" in l1_unused_parameters(4, {"sensing": 0}) and "Omega_n" not in l1_unused_parameters(4, bench)
    assert "Omega_n" not in l1_unused_parameters(4)
    ref, _ = replay_inputs(l1_fmu, recorded, bench)
    u, _ = replay_inputs(l1_fmu, recorded, {**bench, "Omega_n": _changed("Omega_n", defaults)})
    assert not np.array_equal(u, ref)


def _reference_params(fmu_values: dict) -> L1Params:
    """L1Params from FMU parameter names (lambda -> lam, c_u_2 -> c_u[1], ...)."""
    fields = {f.name for f in dataclasses.fields(L1Params)}
    out, base = {}, L1Params()
    for name, value in fmu_values.items():
        head, _, index = name.rpartition("_")
        if name == "lambda":
            out["lam"] = value
        elif head in fields and index.isdigit():           # one centre of a membership tuple
            centres = list(out.get(head, getattr(base, head)))
            centres[int(index) - 1] = value
            out[head] = tuple(centres)
        else:
            assert name in fields, name
            out[name] = value
    return L1Params(**out)


@pytest.mark.slow       # the Python reference, 7 x 50 closed-loop replays
@pytest.mark.parametrize("variant", VARIANTS)
def test_the_reference_uses_what_the_declaration_says(recordings, defaults, variant):
    n = N6 if variant == 6 else 200                 # variant 6: past its warm-up (module docstring)
    short = {k: v[:n] for k, v in recordings(variant).items()}
    base = _base(variant)
    ref = L1FuzzyController(_reference_params(base)).run(short)["u"]
    unused = l1_unused_parameters(variant, base)
    wrong = []
    for name in SELECTED:
        if variant == 6 and name in HUNTING:     # they act only while the command hunts (the FMU's test above;
            continue                             # tests/test_l1_variant6.py holds the reference to it there)
        u = L1FuzzyController(_reference_params({**base, name: _changed(name, {**defaults, **base})})).run(short)["u"]
        if np.array_equal(u, ref) != (name in unused):
            wrong.append(f"{name} ({'declared ignored, but changes u' if name in unused else 'declared used, but changes nothing'})")
    assert not wrong, f"variant {variant}: " + "; ".join(wrong)
