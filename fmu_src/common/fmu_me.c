/* The core's Model Exchange functions (fmu_core.h): time, continuous states, derivatives,
 * nominal values, event indicators, the event and continuous-time modes; and the partial
 * derivatives (directional, adjoint) that both interfaces provide. */
#if defined(__MINGW32__) && !defined(__USE_MINGW_ANSI_STDIO)
#define __USE_MINGW_ANSI_STDIO 1 /* C99 printf (%zu, %g) also in msvcrt-based builds */
#endif
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "fmu_core.h"
#include "fmu_core_shared.h"

/* --- Model Exchange ---------------------------------------------------------------------- */

FmuStatus fmu_me_check(FmuInstance *inst, const char *function, unsigned allowed) {
    if (!fmu_is_model_exchange(inst)) {
        LOG_ERROR(inst, "%s: not a Model Exchange instance (instantiated for co-simulation)", function);
        return FMU_ERROR;
    }
    return fmu_check_phase(inst, function, allowed);
}

/* The host's array size n (named n_name) is the model's count of `things`, and the array is
 * there when n > 0. */
static FmuStatus check_count(const FmuInstance *inst, const char *function, size_t n, const void *array, int count,
                             const char *n_name, const char *things, const char *array_name) {
    if (n != (size_t)count) {
        LOG_ERROR(inst, "%s: %s = %zu, but the model has %d %s", function, n_name, n, count, things);
        return FMU_ERROR;
    }
    if (n > 0 && !array) {
        LOG_ERROR(inst, "%s: %s is NULL while %s = %zu", function, array_name, n_name, n);
        return FMU_ERROR;
    }
    return FMU_OK;
}

static FmuStatus check_state_count(const FmuInstance *inst, const char *function, size_t n, const void *array) {
    return check_count(inst, function, n, array, N_CONTINUOUS_STATES, "nx", "continuous states", "the state vector");
}

FmuStatus fmu_set_time(FmuInstance *inst, const char *function, unsigned allowed, double t) {
    if (fmu_me_check(inst, function, allowed) != FMU_OK) return FMU_ERROR;
    if (!isfinite(t)) {
        LOG_ERROR(inst, "%s: time = %g is not a finite number", function, t);
        return FMU_ERROR;
    }
    /* not refused past the stop time: integrators evaluate beyond their last output point (fmpy's
     * CVODE fails if this refuses), and the equations do not depend on time */
    inst->data.time = t;
    inst->outputs_stale = 1;
    return FMU_OK;
}

FmuStatus fmu_set_continuous_states(FmuInstance *inst, const char *function, unsigned allowed, const double x[],
                                    size_t n) {
    if (fmu_me_check(inst, function, allowed) != FMU_OK || check_state_count(inst, function, n, x) != FMU_OK)
        return FMU_ERROR;
#if N_CONTINUOUS_STATES > 0
    for (size_t i = 0; i < n; i++) {
        if (!isfinite(x[i])) {
            LOG_ERROR(inst, "%s: %s = %g is not a finite number", function, FMU_VARIABLES[FMU_STATE_VRS[i]].name, x[i]);
            return FMU_ERROR;
        }
    }
    memcpy(model_continuous_states(inst), x, n * sizeof *x);
    inst->outputs_stale = 1;
#endif
    return FMU_OK;
}

FmuStatus fmu_get_continuous_states(FmuInstance *inst, const char *function, unsigned allowed, double x[], size_t n) {
    if (fmu_me_check(inst, function, allowed) != FMU_OK || check_state_count(inst, function, n, x) != FMU_OK)
        return FMU_ERROR;
    if (core_refresh_outputs(inst, function) != FMU_OK) return FMU_ERROR; /* in Initialization Mode: the initial state */
#if N_CONTINUOUS_STATES > 0
    memcpy(x, model_continuous_states(inst), n * sizeof *x);
#endif
    return FMU_OK;
}

#if N_CONTINUOUS_STATES > 0
/* Copies the values of vrs (the n derivatives or event indicators) into out. Freshly evaluated
 * ones must be finite: else FMU_DISCARD with a message, out untouched (the integrator may try a
 * smaller step); in Terminated and Error the values of the last evaluation, for debugging. */
static FmuStatus copy_evaluated(const FmuInstance *inst, const char *function, const char *what, const unsigned vrs[],
                                size_t n, double out[]) {
    for (size_t i = 0; i < n && core_evaluates(inst); i++) {
        double x = inst->data.values[vrs[i]];
        if (!isfinite(x)) {
            fmu_log(inst, FMU_DISCARD, "logStatusError", "%s: the %s %s = %g at t = %.17g is not a finite number",
                    function, what, FMU_VARIABLES[vrs[i]].name, x, inst->data.time);
            return FMU_DISCARD;
        }
    }
    for (size_t i = 0; i < n; i++) out[i] = inst->data.values[vrs[i]];
    return FMU_OK;
}
#endif

FmuStatus fmu_get_derivatives(FmuInstance *inst, const char *function, unsigned allowed, double dx[], size_t n) {
    if (fmu_me_check(inst, function, allowed) != FMU_OK || check_state_count(inst, function, n, dx) != FMU_OK)
        return FMU_ERROR;
    if (core_refresh_outputs(inst, function) != FMU_OK) return FMU_ERROR;
#if N_CONTINUOUS_STATES > 0
    /* Terminated and Error: the values of the last evaluation (for debugging), no new one */
    inst->calling = function;
    FmuStatus status = core_evaluates(inst) ? model_check_state(inst) : FMU_OK;
    inst->calling = NULL;
    if (status != FMU_OK) return status;
    return copy_evaluated(inst, function, "derivative", FMU_DERIVATIVE_VRS, n, dx);
#else
    return FMU_OK;
#endif
}

FmuStatus fmu_get_nominals(FmuInstance *inst, const char *function, unsigned allowed, double nominal[], size_t n) {
    if (fmu_me_check(inst, function, allowed) != FMU_OK || check_state_count(inst, function, n, nominal) != FMU_OK)
        return FMU_ERROR;
#if N_CONTINUOUS_STATES > 0
    memcpy(nominal, FMU_STATE_NOMINALS, n * sizeof *nominal);
#endif
    return FMU_OK;
}

FmuStatus fmu_get_event_indicators(FmuInstance *inst, const char *function, unsigned allowed, double z[], size_t n) {
    if (fmu_me_check(inst, function, allowed) != FMU_OK ||
        check_count(inst, function, n, z, N_EVENT_INDICATORS, "ni", "event indicators", "the event indicator array") !=
            FMU_OK)
        return FMU_ERROR;
#if N_EVENT_INDICATORS > 0
    if (core_refresh_outputs(inst, function) != FMU_OK) return FMU_ERROR;
    return copy_evaluated(inst, function, "event indicator", FMU_EVENT_INDICATOR_VRS, n, z);
#else
    (void)z;
    return FMU_OK;
#endif
}

FmuStatus fmu_number_of(FmuInstance *inst, const char *function, unsigned allowed, size_t *n, size_t value) {
    if (fmu_me_check(inst, function, allowed) != FMU_OK || core_check_pointer(inst, function, n, "the result pointer") != FMU_OK)
        return FMU_ERROR;
    *n = value;
    return FMU_OK;
}

FmuStatus fmu_enter_event_mode(FmuInstance *inst, const char *function, unsigned allowed) {
    if (fmu_me_check(inst, function, allowed) != FMU_OK) return FMU_ERROR;
    inst->data.phase = PHASE_EVENT_MODE;
    inst->outputs_stale = 1; /* the relations follow the state again */
    return FMU_OK;
}

FmuStatus fmu_enter_continuous_time_mode(FmuInstance *inst, const char *function, unsigned allowed) {
    if (fmu_me_check(inst, function, allowed) != FMU_OK) return FMU_ERROR;
#if N_EVENT_INDICATORS > 0
    /* the relations as Event Mode leaves them, frozen until the next event */
    if (model_update_relations(inst)) {
        inst->outputs_stale = 1;
        fmu_log(inst, FMU_OK, "logEvents", "%s: a relation switched at t = %.17g", function, inst->data.time);
    }
#endif
    inst->data.phase = PHASE_CONTINUOUS_TIME_MODE;
    return FMU_OK;
}

FmuStatus fmu_update_discrete_states(FmuInstance *inst, const char *function, unsigned allowed, FmuEventInfo *info) {
    if (fmu_me_check(inst, function, allowed) != FMU_OK || core_check_pointer(inst, function, info, "eventInfo") != FMU_OK)
        return FMU_ERROR;
    if (core_refresh_outputs(inst, function) != FMU_OK) return FMU_ERROR;
    /* settled at once (the relations already follow the state in Event Mode): no re-initialized
     * states, no time events */
    memset(info, 0, sizeof *info);
    return FMU_OK;
}

FmuStatus fmu_completed_integrator_step(FmuInstance *inst, const char *function, unsigned allowed,
                                        int *enter_event_mode, int *terminate) {
    if (fmu_me_check(inst, function, allowed) != FMU_OK ||
        core_check_pointer(inst, function, enter_event_mode, "enterEventMode") != FMU_OK ||
        core_check_pointer(inst, function, terminate, "terminateSimulation") != FMU_OK)
        return FMU_ERROR;
    *enter_event_mode = 0; /* no step events */
    *terminate = 0;
    return FMU_OK;
}

/* --- partial derivatives ------------------------------------------------------------------ */

#if MODEL_PROVIDES_DIRECTIONAL_DERIVATIVES
static FmuStatus check_unknown(const FmuInstance *inst, const char *function, unsigned vr) {
    if (vr < N_VARIABLES && FMU_VARIABLES[vr].type == FMU_REAL &&
        (FMU_VARIABLES[vr].causality == FMU_OUTPUT || FMU_VARIABLES[vr].causality == FMU_LOCAL))
        return FMU_OK;
    if (vr < N_VARIABLES)
        LOG_ERROR(inst, "%s: %s cannot be an unknown (only outputs, state derivatives and locals of type %s)",
                  function, FMU_VARIABLES[vr].name, core_type_name(inst, FMU_REAL));
    else
        LOG_ERROR(inst, "%s: unknown value reference %u among the unknowns", function, vr);
    return FMU_ERROR;
}

static FmuStatus check_known(const FmuInstance *inst, const char *function, unsigned vr, int tunable_knowns) {
    if (core_is_independent(vr)) return FMU_OK;
    if (vr >= N_VARIABLES) {
        LOG_ERROR(inst, "%s: unknown value reference %u among the knowns", function, vr);
        return FMU_ERROR;
    }
    const FmuVariable *var = &FMU_VARIABLES[vr];
    if (var->type == FMU_REAL && var->causality == FMU_INPUT) return FMU_OK;
    if (tunable_knowns && var->type == FMU_REAL && var->causality == FMU_PARAMETER && var->variability == FMU_TUNABLE)
        return FMU_OK;
    if (var->type == FMU_REAL && core_state_index(vr) >= 0 && fmu_is_model_exchange(inst) &&
        inst->data.phase != PHASE_INITIALIZATION_MODE)
        return FMU_OK;
    LOG_ERROR(inst, "%s: %s cannot be a known: the knowns are the inputs%s%s", function, var->name,
              tunable_knowns ? ", the tunable parameters" : "",
              fmu_is_model_exchange(inst) ? " and, after initialization, the continuous states"
                                          : " (in co-simulation the states are internal)");
    return FMU_ERROR;
}
#endif

FmuStatus fmu_partial_derivatives(FmuInstance *inst, const char *function, unsigned allowed, int adjoint,
                                  int tunable_knowns, const unsigned unknowns[], size_t n_unknowns, const unsigned knowns[],
                                  size_t n_knowns, const double seed[], size_t n_seed, double sensitivity[],
                                  size_t n_sensitivity) {
#if MODEL_PROVIDES_DIRECTIONAL_DERIVATIVES
    if (fmu_check_phase(inst, function, allowed) != FMU_OK) return FMU_ERROR;
    if ((n_unknowns > 0 && !unknowns) || (n_knowns > 0 && !knowns) || (n_seed > 0 && !seed) ||
        (n_sensitivity > 0 && !sensitivity)) {
        LOG_ERROR(inst, "%s: an array (unknowns, knowns, seed or sensitivity) is NULL while its size is not 0", function);
        return FMU_ERROR;
    }
    size_t want_seed = adjoint ? n_unknowns : n_knowns, want_sensitivity = adjoint ? n_knowns : n_unknowns;
    if (n_seed != want_seed || n_sensitivity != want_sensitivity) {
        LOG_ERROR(inst, "%s: nSeed = %zu and nSensitivity = %zu, but %zu and %zu were expected (every variable is a scalar)",
                  function, n_seed, n_sensitivity, want_seed, want_sensitivity);
        return FMU_ERROR;
    }
    for (size_t i = 0; i < n_unknowns; i++)
        if (check_unknown(inst, function, unknowns[i]) != FMU_OK) return FMU_ERROR;
    for (size_t j = 0; j < n_knowns; j++)
        if (check_known(inst, function, knowns[j], tunable_knowns) != FMU_OK) return FMU_ERROR;
    for (size_t k = 0; k < n_seed; k++) {
        if (!isfinite(seed[k])) {
            LOG_ERROR(inst, "%s: seed[%zu] = %g is not a finite number", function, k, seed[k]);
            return FMU_ERROR;
        }
    }
    if (core_refresh_outputs(inst, function) != FMU_OK) return FMU_ERROR;
    double tangent[N_VARIABLES], result[N_VARIABLES];
    /* directional: one forward sweep with the seed on the knowns; adjoint: one sweep per known
     * (column j of J), each contracted with the seed over the unknowns */
    size_t sweeps = adjoint ? n_knowns : (n_knowns > 0 || n_unknowns > 0);
    for (size_t j = 0; j < sweeps; j++) {
        memset(tangent, 0, sizeof tangent);
        if (adjoint) {
            if (!core_is_independent(knowns[j])) tangent[knowns[j]] = 1.0;
        } else {
            for (size_t k = 0; k < n_knowns; k++)
                if (!core_is_independent(knowns[k])) tangent[knowns[k]] += seed[k];
        }
        memset(result, 0, sizeof result);
        model_directional_derivative(inst, tangent, result);
        if (adjoint) {
            double sum = 0.0;
            for (size_t i = 0; i < n_unknowns; i++) sum += seed[i] * result[unknowns[i]];
            sensitivity[j] = sum;
        } else {
            for (size_t i = 0; i < n_unknowns; i++) sensitivity[i] = result[unknowns[i]];
        }
    }
    for (size_t i = 0; i < n_sensitivity; i++) {
        if (!isfinite(sensitivity[i])) {
            fmu_log(inst, FMU_DISCARD, "logStatusError", "%s: sensitivity[%zu] = %g is not a finite number at t = %.17g",
                    function, i, sensitivity[i], inst->data.time);
            return FMU_DISCARD;
        }
    }
    return FMU_OK;
#else
    (void)allowed, (void)adjoint, (void)tunable_knowns, (void)unknowns, (void)n_unknowns, (void)knowns, (void)n_knowns, (void)seed;
    (void)n_seed, (void)sensitivity, (void)n_sensitivity;
    return fmu_not_provided(inst, function, "partial derivatives are not provided by this model "
                            "(its capability flags for directional and adjoint derivatives are false)");
#endif
}
