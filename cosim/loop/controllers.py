"""The controller presets of the closed loop: a key ("l1", "pid", "pi") names the controller
FMU, the parameters set on it and the diagnostics recorded (docs/model.md sections 2-3).
The PID's gains are the FMU's defaults; the PI preset is defined here and only here.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.fmu.interface import Enumeration, ModelInterface, source_interface
from l1_pneumatic_cosim.fmu.store import L1 as L1_MODEL
from l1_pneumatic_cosim.fmu.store import PID as PID_MODEL


@dataclass(frozen=True)
class ControllerSpec:
    key: str
    label: str                       # what the controller is; {name} fields: its parameter values
    model: str                       # FMU name
    parameters: Mapping[str, float] = field(default_factory=dict)
    diagnostics: tuple[str, ...] = ()

    def describe(self, defaults: Mapping[str, object], overrides: Mapping[str, object] | None = None,
                 events=(), swept=()) -> str:
        """The label with the preset's parameter values (its own over the FMU's defaults;
        {structure}: what the L1 variant computes, in a few words), then what the run changes:
        ", with plant.M = 25, controller.K_pc = 12, at 7.5 s plant.M = 34", or with events alone
        ", at 7.5 s plant.M = 34" (overrides: "role.name" -> value; events: (t, "role.name",
        value)). swept: "role.name" of swept parameters, whose placeholders read "swept"; a
        placeholder without a value reads "?"."""
        values = {k: _short(v) for k, v in {**defaults, **self.parameters}.items()}
        values.update({ref.split(".", 1)[1]: "swept" for ref in swept if ref.startswith("controller.")})
        if "variant" in values:
            v = values["variant"]
            values["structure"] = v if v == "swept" else variant_label(v)
        label = self.label.format_map(_Unknown(values))
        changes = [f"{ref} = {_short(v)}" for ref, v in (overrides or {}).items()]
        if changes:
            changes[0] = "with " + changes[0]
        changes += [f"at {_short(t)} s {ref} = {_short(v)}" for t, ref, v in events]
        return ", ".join([label, *changes])


class _Unknown(dict):
    def __missing__(self, key):
        return "?"


def _short(value) -> str:
    return f"{value:g}" if isinstance(value, (int, float)) and not isinstance(value, bool) else str(value)


#: recorded when the FMU has them (sigma_hat, a_used: variants 1-5; K_eff: variant 5)
L1_DIAGNOSTICS = ("s", "s_hat", "s_tilde", "d", "eta", "Omega_hat", "theta_norm", "sigma_hat", "a_used", "K_eff",
                  "v_est", "a_est", "gain_hf", "gain_vel", "chatter", "Omega_floor")
#: the paper's PI tuning (docs/model.md section 3); the PID's 250 / 40 / 15 are the FMU defaults
PI_GAINS = {"Kp": 250.0, "Ki": 50.0, "Kd": 0.0}
#: the FMU's defaults are the bench-sensing gains (docs/tracking-study.md, "What a bench measures":
#: the best worst case over the M x C_max grid of a sweep of K_pc, obs_w0 and Omega_n under both
#: bench sensings): a faster error dynamics (lambda 12: an acceleration-estimate error eps costs
#: about eps/lambda^2 of position), a lower loop gain (K_pc 4: less of the estimate's noise reaches
#: u), the observer at 100 rad/s with the nominal pneumatic stiffness (about 1262 1/s^2 at
#: mid-stroke, docs/model.md section 1.4) and damping b_v/M in its model, its input gain Omega_n
#: at 40 m/s^3/V (the start of variant 6's model gain; l1-bench's fixed one). l1-bench is the
#: fixed linear law of variant 4 with them, the yardstick of the bench-adaptive default.
#: the item of L1Variant that measures what a bench measures and runs on bench sensing only
BENCH_ADAPTIVE = "bench_adaptive"


def refuses_sensing(variant, sensing) -> bool:
    """Whether the L1 FMU refuses `variant` in the controller `sensing` mode (values as the FMU takes
    them, numbers or their text): bench_adaptive (its value from model.toml) needs bench sensing (1).
    The master, the SSP and the container check with this before they write or run anything."""
    bench_adaptive = next(item.value for item in l1_variants().items if item.name == BENCH_ADAPTIVE)
    return int(float(variant)) == bench_adaptive and int(float(sensing)) != 1


BENCH_GAINS = {"variant": 4, "lambda": 12.0, "K_pc": 4.0, "obs_w0": 100.0, "obs_k": 1262.0, "obs_c": 8.8,
               "Omega_n": 40.0}
#: the gains of the exact-state laws (the FMU's defaults before bench sensing became the default:
#: the paper's lambda 2.5, K_pc 15, the observer's model without stiffness at the nominal gain 28),
#: so that their presets reproduce the exact-state numbers
EXACT_GAINS = {"lambda": 2.5, "K_pc": 15.0, "Omega_n": 28.0, "obs_k": 0.0, "obs_c": 0.0}
#: the same for the study's own loops, which set the controller FMU's parameters directly (no
#: scenario sensing): the exact-state mode too
EXACT_FMU_PARAMETERS = {**EXACT_GAINS, "sensing": 0}


def reference_parameters(params: Mapping[str, object]) -> dict[str, object]:
    """The FMU's parameter names as the Python reference's (controller.L1Params): `lambda` is a
    Python keyword, so the reference calls it `lam`."""
    return {("lam" if k == "lambda" else k): v for k, v in params.items()}


#: and for the Python reference (controller.L1Params names)
EXACT_REFERENCE = reference_parameters(EXACT_FMU_PARAMETERS)
#: variant 0 has no K_pc (its filter gain is K)
_WITHOUT_K_PC = {k: v for k, v in EXACT_GAINS.items() if k != "K_pc"}
#: the paper-literal law's best Gamma in the tracking study's sweep (docs/tracking-study.md)
PAPER_LAW_BEST_GAMMA = 3162.2776601683795


# The L1 variants are declared once, as the Enumeration type of the FMU's `variant` in its
# model.toml: their names, what each computes and which parameters each uses come from there.

def l1_interface() -> ModelInterface:
    """The L1 FMU's interface, read from its model.toml (once)."""
    return source_interface(L1_MODEL)


def l1_variants() -> Enumeration:
    """The items of the L1 FMU's `variant` (docs/model.md section 2.5)."""
    return l1_interface().enumeration_of("variant")


def variant_label(variant) -> str:
    """What an L1 variant computes, in a few words (table rows); "?" for no variant."""
    try:
        return l1_variants().item(int(float(variant))).label
    except (KeyError, ValueError, TypeError):
        return "?"


def l1_unused_parameters(variant: int, parameters: Mapping[str, object] | None = None) -> set[str]:
    """The parameters of the L1 FMU that `variant` ignores (with the other `parameters` of the
    run: a bench-sensing observer uses Omega_n whatever the variant)."""
    return set(l1_interface().ignored_parameters({**(parameters or {}), "variant": int(variant)}))


def check_used(spec: "ControllerSpec", set_names, parameters: Mapping[str, object]) -> None:
    """CosimError (one line) if the run sets (set_names: "controller.x" names) a parameter that
    the L1 variant it runs ignores. parameters: the run's controller values ("x" -> value: the
    FMU's defaults under the sensing's, the preset's and the run's)."""
    if spec.model != L1_MODEL:
        return
    values = {k: float(v) if isinstance(v, str) else v for k, v in parameters.items()}
    ignored = l1_interface().ignored_parameters(values)
    for ref in set_names:
        name = ref.split(".", 1)[1]
        if name in ignored:
            selector, item = ignored[name]
            instead = dict(item.instead).get(name)
            hint = f"it uses {instead} instead" if instead else "the parameters it uses are in docs/model.md section 2.5"
            raise CosimError(f"{ref}: {selector} {item.value} ({item.name}) does not use {name}; {hint}")


CONTROLLERS = {
    "l1": ControllerSpec("l1", "L1 default: variant {variant} ({structure}; dither {dither_A} V, k_vel {k_vel}, "
                         "k_hf {k_hf}, hunting floor {hunt_floor})", L1_MODEL, {}, L1_DIAGNOSTICS),
    # with its estimate frozen at Omega_n and no dither, variant 6 is l1-bench (tests/test_l1_variant6.py)
    "l1-frozen": ControllerSpec("l1-frozen", "L1 default with its model gain frozen at Omega_n {Omega_n}, no dither "
                                "(variant {variant}, = l1-bench)", L1_MODEL,
                                {"dither_A": 0.0, "Omega_lo": 40.0, "Omega_hi": 40.0}, L1_DIAGNOSTICS),
    "l1-v5": ControllerSpec("l1-v5", "L1 variant 5 (the former exact-state default: {structure}), Omega_rate "
                            "{Omega_rate}, lambda {lambda}, K_pc {K_pc}", L1_MODEL, {"variant": 5, **EXACT_GAINS},
                            L1_DIAGNOSTICS),
    # Omega_rate = 0 freezes Omega_hat and theta_hat (whose gain is Omega_rate theta_rate)
    "l1-gamma0": ControllerSpec("l1-gamma0", "L1 variant 5 with Omega_rate = 0: every estimate fixed at its start "
                                "(its fixed twin)", L1_MODEL, {"variant": 5, "Omega_rate": 0.0, **EXACT_GAINS},
                                L1_DIAGNOSTICS),
    "l1-v3": ControllerSpec("l1-v3", "L1 variant 3 (a former default: {structure}), Gamma {Gamma}", L1_MODEL,
                            {"variant": 3, "Gamma": 100.0, **EXACT_GAINS}, L1_DIAGNOSTICS),
    "l1-linear": ControllerSpec("l1-linear", "l1-linear: fixed linear twin (variant 4, K_pc {K_pc}, z_D {z_D}, beta)",
                                L1_MODEL, {"variant": 4, **EXACT_GAINS}, L1_DIAGNOSTICS),
    "l1-paper": ControllerSpec("l1-paper", "paper-literal L1 law (variant 0, K {K}), Gamma {Gamma} (its best)",
                               L1_MODEL, {"variant": 0, "Gamma": PAPER_LAW_BEST_GAMMA, **_WITHOUT_K_PC},
                               L1_DIAGNOSTICS),
    "l1-paper-fmu-gamma": ControllerSpec("l1-paper-fmu-gamma",
                                         "paper-literal L1 law (variant 0, K {K}), Gamma {Gamma} (variant 3's)",
                                         L1_MODEL, {"variant": 0, "Gamma": 100.0, **_WITHOUT_K_PC}, L1_DIAGNOSTICS),
    "l1-bench": ControllerSpec("l1-bench", "l1-bench: fixed linear law (variant {variant}, lambda {lambda}, K_pc {K_pc}, "
                               "z_D {z_D}) on the observer (obs_w0 {obs_w0}, input gain Omega_n {Omega_n}, stiffness obs_k {obs_k}); "
                               "adaptive parts off",
                               L1_MODEL, BENCH_GAINS, L1_DIAGNOSTICS),
    "pid": ControllerSpec("pid", "PID (Kp {Kp}, Ki {Ki}, Kd {Kd})", PID_MODEL, {}, ("I", "v_est")),
    "pi": ControllerSpec("pi", "PI (Kp {Kp}, Ki {Ki})", PID_MODEL, PI_GAINS, ("I", "v_est")),
}


def controller_spec(key: str) -> ControllerSpec:
    try:
        return CONTROLLERS[key]
    except KeyError:
        raise CosimError(f"unknown controller {key!r}; choose from {', '.join(CONTROLLERS)}") from None
