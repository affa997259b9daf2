"""What the FMUs' modelDescriptions say of their variables, held to the FMUs.

A parameter described as "variant 5: ..." or "variants 5 and 6: ..." is used by exactly those
variants, as the variant table of model.toml declares (which tests/test_variant_parameters.py holds
to the FMU's behaviour).

What the L1 FMU's modelDescription says a diagnostic holds in the variants that do not compute it
("0 in variants 4 and 6", "theta_0 in variants 4 and 6", "Omega_0 in variant 4", "0 in exact
sensing", "... and in bench sensing") is what the FMU gives: each variant, under each sensing it
accepts, is fed the inputs of a recorded closed loop, and every such local keeps that value at every
sample, and in every run that no claim covers it leaves that value. So a description that names a
variant that moves the variable fails here, and so does one that forgets a variant that holds it."""
from __future__ import annotations

import re

import numpy as np
import pytest

from fmu_util import EXACT_L1, unpacked
from recordings import record_closed_loop, replay

N_SAMPLES = 1500
VARIANTS = range(7)
#: each variant with its adaptive parts moving (their defaults leave some still: variant 5's theta_rate 0)
MOVING = {**{v: {"Gamma": 1e4} for v in range(4)}, 5: {"theta_rate": 1.0}}
#: the parameters of each sensing (exact: the exact-state gains the other FMU tests use)
SENSING_PARAMETERS = {0: EXACT_L1, 1: {"sensing": 1}}
#: a list of variants as the descriptions write it: "4", "0-2 and 6", "0, 4 and 6" (variant_list reads it)
VARIANT_LIST = r"\d+(?:-\d+)?(?:(?:, | and )\d+(?:-\d+)?)*"
#: "<value> in variant(s) <list>" or "<value> in <exact|bench> sensing"
CLAIM = re.compile(r"(?<![\w.])(?P<value>0|[A-Za-z]\w*)(?: at the first communication point,)? in "
                   rf"(?:(?P<sensing>exact|bench) sensing|variants? (?P<variants>{VARIANT_LIST})"
                   r"(?P<bench> and in bench sensing)?)")
#: a parameter's description that opens with the variants using it: "variant 5: ", "variants 5 and 6: "
OPENING = re.compile(rf"variants? ({VARIANT_LIST}): ")


def variant_list(text: str) -> set[int]:
    out = set()
    for part in re.split(r", | and ", text):
        lo, _, hi = part.partition("-")
        out |= set(range(int(lo), int(hi or lo) + 1))
    return out


def claims(description: str, parameters: set[str]) -> list[tuple[str, set[int] | None, int | None]]:
    """(value, variants or None for all, sensing or None for both) of each claim in a description;
    the value is 0 or a parameter's name. "starts at X in variant N" is a start, not a claim."""
    found = []
    for m in CLAIM.finditer(description):
        value = m["value"]
        if (value != "0" and value not in parameters) or description[:m.start()].endswith("starts at "):
            continue
        if m["sensing"]:
            found.append((value, None, 0 if m["sensing"] == "exact" else 1))
        else:
            found.append((value, variant_list(m["variants"]), None))
            if m["bench"]:
                found.append((value, None, 1))
    return found


def test_claims_are_read_as_written():
    params = {"Omega_0", "Omega_n"}
    assert claims("x; 0 in variants 0-4 and 6", params) == [("0", {0, 1, 2, 3, 4, 6}, None)]
    assert claims("(variants 1-3 and 5; 0 in variants 0, 4 and 6)", params) == [("0", {0, 4, 6}, None)]
    assert claims("gain; Omega_0 in variant 4; starts at Omega_n in variant 5", params) == [("Omega_0", {4}, None)]
    assert claims("0 at the first communication point, in variants 0-2 and 6 and in bench sensing (m/s^2)",
                  params) == [("0", {0, 1, 2, 6}, None), ("0", None, 1)]
    assert claims("estimate used by the last sample (0 in exact sensing)", params) == [("0", None, 0)]
    assert claims("a, or a + beta in variants 3-5", params) == []
    assert claims("0 in variants 4 and 6, and in variant 5 at its default theta_rate 0", params) == [("0", {4, 6}, None)]


@pytest.fixture(scope="module")
def described(l1_fmu):
    """{local's name: (its FMU variable names, its claims)} for each local of the FMU with claims,
    and the parameters' start values."""
    md, _ = unpacked(str(l1_fmu))
    params = {v.name: v for v in md.modelVariables if v.causality == "parameter"}
    out = {}
    for v in md.modelVariables:
        if v.causality != "local" or not v.description:
            continue
        element = re.search(r" \(element (\d+)\)$", v.description)     # theta_1 ... theta_27: one local
        base = v.name.removesuffix(f"_{element[1]}") if element else v.name
        found = claims(v.description, set(params))
        if found:
            out.setdefault(base, ([], found))[0].append(v.name)
    return out, {k: float(p.start) for k, p in params.items() if p.type == "Real"}


@pytest.fixture(scope="module")
def recorded(plant_fmu, l1_fmu):
    return record_closed_loop(plant_fmu, l1_fmu, N_SAMPLES, {**EXACT_L1, "Gamma": 1e4, "variant": 0})


@pytest.fixture(scope="module")
def runs(l1_fmu, recorded, described):
    """{(variant, sensing): {variable: its values over the replay}} for every variant under each
    sensing it accepts (variant 6 is bench-only), its adaptive parts moving (MOVING)."""
    locals_, _ = described
    names = [n for names, _ in locals_.values() for n in names]
    out = {}
    for variant in VARIANTS:
        for sensing, params in SENSING_PARAMETERS.items():
            if variant == 6 and sensing == 0:
                continue
            _, diag = replay(l1_fmu, recorded, {**params, **MOVING.get(variant, {}), "variant": variant}, names)
            out[(variant, sensing)] = dict(zip(names, diag.T))
    return out


def test_the_descriptions_make_claims(described):
    locals_, _ = described
    assert {"s_hat", "s_tilde", "eta", "K_eff", "theta", "sigma_hat", "beta", "v_est", "a_est", "Omega_hat"} <= set(locals_)


def test_each_local_holds_what_its_description_says(described, runs):
    locals_, starts = described
    checked = 0
    for base, (names, found) in locals_.items():
        for value, variants, sensing in found:
            want = 0.0 if value == "0" else starts[value]
            for (variant, s), values in runs.items():
                if (variants is None or variant in variants) and (sensing is None or s == sensing):
                    for name in names:
                        bad = np.flatnonzero(values[name] != want)
                        assert bad.size == 0, (f"{name} in variant {variant}, sensing {s}: {values[name][bad[0]]!r} "
                                               f"at sample {bad[0]}, its description says {value}")
                        checked += 1
    assert checked > 50


def test_each_claimed_local_moves_in_every_run_no_claim_covers(described, runs):
    """A claim names every variant that holds the value: in each run its claims leave out, the local
    leaves that value (so a description that forgets a variant fails), and some run is left out."""
    locals_, starts = described
    for base, (names, found) in locals_.items():
        def covered(variant, s):
            return any((v is None or variant in v) and (sn is None or s == sn) for _, v, sn in found)
        free = [key for key in runs if not covered(*key)]
        assert free, f"{base}: its claims cover every run"
        wants = [0.0 if value == "0" else starts[value] for value, _, _ in found]
        still = [key for key in free if not np.any(~np.isin(runs[key][names[0]], wants))]
        assert not still, f"{base} keeps its claimed value in (variant, sensing) {still}, which no claim names"


def test_the_pid_fmus_velocity_estimate_is_0_in_exact_sensing_as_described(pid_fmu, recorded):
    described_as = {v.name: v.description for v in unpacked(str(pid_fmu))[0].modelVariables}["v_est"]
    assert claims(described_as, set()) == [("0", None, 0)]
    names = ("y_ref", "y_ref_d", "y", "v")
    (_, exact), (_, bench) = (replay(pid_fmu, recorded, {"sensing": s}, ("v_est",), names=names) for s in (0, 1))
    assert np.all(exact == 0.0) and np.ptp(bench) > 0.01     # the loop moves at up to 0.16 m/s


def test_a_parameter_described_as_some_variants_is_used_by_exactly_those(l1_fmu):
    from l1_pneumatic_cosim.loop.controllers import l1_variants
    items = l1_variants().items
    opened = {v.name: OPENING.match(v.description or "") for v in unpacked(str(l1_fmu))[0].modelVariables
              if v.causality == "parameter"}
    opened = {name: variant_list(m[1]) for name, m in opened.items() if m}
    assert {"Omega_lo", "w_beta", "dither_A", "psi_0"} <= set(opened)
    for name, said in opened.items():
        assert {i.value for i in items if name in i.uses} == said, name
