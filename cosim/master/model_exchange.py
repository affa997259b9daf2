"""A Model Exchange FMU stepped as if it were a co-simulation one: the master integrates it
between communication points, so the rest of the master (call plan, Python loop, C kernel) runs
it like any other FMU.

MEInstance has the interface of l1_pneumatic_cosim.master.FMUInstance. Its raw get/set functions are the
FMU's own fmi2GetReal / fmi2SetReal (fmi3GetFloat64 / fmi3SetFloat64); its "step" has
fmi2DoStep's signature (so the C kernel calls it as it calls fmi2DoStep) and integrates the
continuous states from t_k to t_k + h with the inputs held; "der" stores first-order input
derivatives as fmi2SetRealInputDerivatives does, and the integration then follows
x(t_k) + x'(t_k) (t - t_k), as the co-simulation plant integrates them. State events are
handled: the FMU keeps the relations behind its event indicators frozen between events (the
plant's end stops), so both integrators watch the indicators after each of their internal
steps, locate each sign change, take the FMU through Event Mode there and go on from the
crossing. Time events and step events are not handled (an FMU that asks for one, or to end
the simulation, stops the run with that reason).

Two integrators (ModelExchange.integrator):
- "dopri5": the C stepper of l1_pneumatic_cosim.master.kernel (me_step.c): Dormand-Prince 5(4) with adaptive
  steps, the integrator of the co-simulation plant (fmu_src/common/integrator.c), at rel_tol
  with the FMU's nominal values as the absolute floor, calling the FMU's functions from C. A
  one-step method needs no restart where the held inputs jump: its step-size proposal carries
  over. Both kernels call the same C function, so they give the same bits.
- "cvode": fmpy's CVode (BDF, rtol) with Python callbacks, restarted at every communication
  point (the inputs jump there): ~100x slower, kept as the fallback without a C compiler and as
  an independent integrator to check the other against.
"auto" (the default) is "dopri5" when the kernel builds, else "cvode" with a KernelWarning.
"""
from __future__ import annotations

import math
from ctypes import CFUNCTYPE, POINTER, addressof, c_double, c_int, c_size_t, c_uint, c_void_p, cast
from dataclasses import dataclass
from pathlib import Path

from fmpy.sundials import CVodeSolver

from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.master import kernel as ckernel
from l1_pneumatic_cosim.master.instance import FMUInstance, RawCall

ME_INTEGRATORS = ("auto", "dopri5", "cvode")
#: what the kernel's warning names when "auto" falls back to "cvode"
CVODE_STAND_IN = "fmpy's CVode for Model Exchange"
_STEP = CFUNCTYPE(c_int, c_void_p, c_double, c_double, c_int)
_DERIVATIVES = CFUNCTYPE(c_int, c_void_p, c_void_p, c_size_t, c_void_p, c_void_p)
_H_INIT = 1e-4           # the first trial step of Dormand-Prince, as in the co-simulation plant


@dataclass(frozen=True)
class ModelExchange:
    """How the master integrates a Model Exchange FMU (see the module docstring)."""
    rel_tol: float = 1e-10
    integrator: str = "auto"
    max_steps: int = 100_000          # trial steps per communication step

    def __post_init__(self):
        if not (0 < self.rel_tol < 1):
            raise CosimError(f"Model Exchange tolerance must be in (0, 1), got {self.rel_tol}")
        if self.integrator not in ME_INTEGRATORS:
            raise CosimError(f"unknown Model Exchange integrator {self.integrator!r}; "
                             f"choose from {', '.join(ME_INTEGRATORS)}")


class _NoInputs:
    """fmpy's CVodeSolver applies an input object at root evaluations: none here."""

    def apply(self, t):
        return None


def _choose(integrator: str) -> str:
    if integrator != "auto":
        if integrator == "dopri5":
            try:
                ckernel.library()
            except ckernel.KernelUnavailable as e:
                raise CosimError(f"the master's Dormand-Prince stepper is not available: {e}") from e
        return integrator
    try:
        ckernel.library()
        return "dopri5"
    except ckernel.KernelUnavailable as e:
        ckernel.warn_unavailable(e, [CVODE_STAND_IN], stacklevel=4)
        return "cvode"


class MEInstance(FMUInstance):
    """A Model Exchange FMU integrated by the master (see the module docstring)."""

    INTERFACE = "modelExchange"

    def __init__(self, role: str, path: str | Path, settings: ModelExchange = ModelExchange(), log_size: int = 200,
                 md=None):
        if not isinstance(settings, ModelExchange):
            settings = ModelExchange(rel_tol=float(settings))
        self.settings = settings
        self.rtol, self.max_steps = settings.rel_tol, settings.max_steps
        self.integrator = _choose(settings.integrator)
        self._solver = None
        self._me = None
        self._cvode_events = 0
        self._derivatives: dict[int, float] = {}      # cvode: input vr -> its derivative for the next step
        super().__init__(role, path, log_size, md)
        self.nx = self.md.numberOfContinuousStates
        self.ni = self.md.numberOfEventIndicators
        self.can_interpolate_inputs = True
        # the Real inputs that may get a derivative, by value reference
        self._real_inputs = sorted(v.vr for v in self.variables.values() if v.causality == "input" and v.type == "Real")
        self.step_signature = 2          # raw["step"] has fmi2DoStep's signature whatever the FMI version
        if self.integrator == "dopri5":
            self._make_c_stepper()
        else:
            self._step_cb = _STEP(self._do_step)           # alive as long as the instance
            self._der_cb = _DERIVATIVES(self._set_derivatives)
            self.raw["step"] = RawCall(self._step_cb, self.raw["get"].component, "DoStep (ME, CVode)")
            self.raw["der"] = RawCall(self._der_cb, self.raw["get"].component, "SetRealInputDerivatives (ME)")

    # -- the C stepper (me_step.c)
    def _make_c_stepper(self) -> None:
        lib = ckernel.library()
        nx, ni, nz = self.nx, len(self._real_inputs), max(1, self.ni)
        me = ckernel.ModelExchange()
        for field, name in self.fmi.me_calls.items():
            setattr(me, field, ckernel.function_address(self._raw_function(name)))
        me.component = self.slave.component
        me.fmi_version, me.nx, me.ni = self.fmi.version, nx, self.ni
        # the arrays live as long as the instance (me only points at them)
        self._arrays = {"x": (c_double * nx)(), "x_start": (c_double * nx)(), "x_cross": (c_double * nx)(),
                        "z": (c_double * nz)(), "z_trial": (c_double * nz)(), "nominal": (c_double * nx)(),
                        "work": (c_double * ckernel.me_work_size(nx))(),
                        "input_vrs": (c_uint * max(1, ni))(*self._real_inputs),
                        "derivative": (c_double * max(1, ni))(), "has_derivative": (c_int * max(1, ni))(),
                        "active_vrs": (c_uint * max(1, ni))(), "active_held": (c_double * max(1, ni))(),
                        "active_der": (c_double * max(1, ni))(), "active_values": (c_double * max(1, ni))()}
        pointer_types = dict(ckernel.ModelExchange._fields_)
        for field, array in self._arrays.items():
            setattr(me, field, cast(array, pointer_types[field]))
        me.n_inputs = ni
        me.rel_tol, me.h_init, me.max_steps = self.rtol, _H_INIT, self.max_steps
        self._me = me
        pointer = c_void_p(addressof(me))
        self.raw["step"] = RawCall(lib.cosim_me_do_step, pointer, "DoStep (ME, Dormand-Prince)")
        self.raw["der"] = RawCall(lib.cosim_me_set_derivatives, pointer, "SetRealInputDerivatives (ME)")

    def last_error(self) -> str:
        """The FMU's latest messages, after the stepper's own reason when it has one."""
        own = self._me.message.decode("utf-8", "replace") if self._me is not None else ""
        rest = super().last_error()
        return " | ".join(m for m in (own, rest) if m)

    @property
    def statistics(self) -> dict[str, int]:
        """The Dormand-Prince stepper's accepted and rejected steps, derivative evaluations (the
        event location's included) and state events since the set-up (with CVode: the state
        events only)."""
        me = self._me
        if me is None:
            return {"events": self._cvode_events}
        return {"accepted": me.accepted, "rejected": me.rejected, "evaluations": me.evaluations, "events": me.events}

    # -- set-up: initialisation, then continuous-time mode and a fresh integrator
    def setup(self, start: float, stop: float | None, parameters) -> None:
        super().setup(start, stop, parameters)
        s = self.slave
        self._call("event iteration", self._event_iteration, t=start)
        self._call("EnterContinuousTimeMode", s.enterContinuousTimeMode, t=start)
        self._time = float(start)
        self._derivatives.clear()
        if self._me is not None:
            self._call("GetNominalsOfContinuousStates",
                       lambda: s.getNominalsOfContinuousStates(self._arrays["nominal"], self.nx), t=start)
            me = self._me
            me.h_next = 0.0                    # no step-size proposal yet
            me.accepted = me.rejected = me.evaluations = me.events = 0
            me.message = b""
            for i in range(len(self._real_inputs)):
                self._arrays["has_derivative"][i] = 0
            return
        self._cvode_events = 0
        self._solver = CVodeSolver(nx=self.nx, nz=self.ni, get_x=s.getContinuousStates, set_x=s.setContinuousStates,
                                   get_dx=self.fmi.get_derivatives(s), get_z=s.getEventIndicators,
                                   get_nominals=s.getNominalsOfContinuousStates, set_time=self._set_time,
                                   input=_NoInputs(), startTime=start, relativeTolerance=self.rtol,
                                   maxNumSteps=self.max_steps)

    def set_parameter(self, name: str, value, t: float | None = None) -> None:
        """During a run a tunable parameter changes in Event Mode (the ME rule); the
        integration goes on from the state at t."""
        if not self._initialized:
            return super().set_parameter(name, value, t)
        self.check_tunable(name)
        self._call("EnterEventMode", self.slave.enterEventMode, t=t)
        super().set_parameter(name, value, t)
        self._call("event iteration", self._event_iteration, t=t)
        self._call("EnterContinuousTimeMode", self.slave.enterContinuousTimeMode, t=t)

    def _event_iteration(self) -> int:
        """The discrete-state update after initialisation or an event (CosimError where the FMU
        asks for what the master does not do: a time event, the end of the simulation)."""
        for _ in range(100):
            needed, terminate, time_event = self.fmi.update_discrete_states(self.slave)
            if terminate:
                raise CosimError(f"{self.label}: the FMU asks to end the simulation at an event")
            if time_event:
                raise CosimError(f"{self.label}: the FMU asks for a time event, which the master's integration "
                                 "does not handle")
            if not needed:
                return 0
        raise CosimError(f"{self.label}: the discrete states do not settle after initialisation or an event")

    # -- CVode: Python callbacks
    def _set_time(self, t: float) -> None:
        """The time of an evaluation, and the inputs with a derivative at their value then."""
        self.slave.setTime(t)
        if self._derivatives:
            tau = t - self._time
            vrs = list(self._derivatives)
            self.fmi.set_values(self.slave)(vrs, [self._held[vr] + self._derivatives[vr] * tau for vr in vrs])

    def _set_derivatives(self, component, vrs, nvr, orders, values) -> int:
        try:
            vrs, orders = cast(vrs, POINTER(c_uint)), cast(orders, POINTER(c_int))
            values = cast(values, POINTER(c_double))
            for i in range(nvr):
                vr, order, value = int(vrs[i]), int(orders[i]), float(values[i])
                if vr not in self._real_inputs or order != 1 or not math.isfinite(value):
                    self.log.append((3, "logStatusError", f"input derivative refused: vr {vr}, order {order}"))
                    return 3
                self._derivatives[vr] = value
            return 0
        except Exception as e:  # noqa: BLE001 - never let an exception cross the C boundary
            self.log.append((3, "logStatusError", f"input derivatives: {e}"))
            return 3

    def _do_step(self, component, t, h, no_set_prior) -> int:
        try:
            self._time = t
            if self._derivatives:           # the values set at t_k, which the derivatives extrapolate
                vrs = list(self._derivatives)
                self._held = dict(zip(vrs, self.fmi.get_values(self.slave)(vrs)))
            self.slave.setTime(t)
            self._solver.reset(t)           # the inputs jump at t_k: restart the multistep method
            t_end = t
            for _ in range(100):            # segments from state event to state event
                state_event, _, t_end = self._solver.step(t_end, t + h)
                if not state_event:
                    break
                self._set_time(t_end)       # CVode stopped at a located crossing (state set there)
                self._cvode_event()
                self._solver.reset(t_end)
            if abs(t_end - (t + h)) > 1e-12 * max(1.0, abs(t + h)):
                self.log.append((3, "logStatusError", f"CVode stopped at t = {t_end} before {t + h}"))
                return 3
            self._set_time(t + h)           # the outputs at t_k+1 are those of the final state
            if self._derivatives:           # the inputs back at their set values (as the CS plant)
                vrs = list(self._derivatives)
                self.fmi.set_values(self.slave)(vrs, [self._held[vr] for vr in vrs])
            self._derivatives.clear()
            return 0
        except Exception as e:  # noqa: BLE001
            self.log.append((3, "logStatusError", " ".join(str(e).split())))
            return 3

    def _cvode_event(self) -> None:
        """A state event CVode located: Event Mode, the discrete-state update, back."""
        self.slave.enterEventMode()
        self._event_iteration()
        self.slave.enterContinuousTimeMode()
        self._cvode_events += 1

    def close(self) -> None:
        self._solver = None
        super().close()
        self._me = None
