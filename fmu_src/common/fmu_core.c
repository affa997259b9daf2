/* The FMI-version-independent core of the FMUs: see fmu_core.h.
 *
 * Policy on bad calls: a call that is refused (wrong state, NULL pointer, unknown value
 * reference, wrong type, NaN or out-of-range value, bad step, wrong array size) returns
 * FMU_ERROR with a message and changes nothing, so the host loses nothing. A failure inside the
 * model's own computation (initialization, a step) returns FMU_ERROR, rolls the data back to
 * before the call and puts the instance into the error state, from which reset, setting an FMU
 * state or freeing the instance lead out. A step or an initialization that yields a non-finite
 * output or local variable is such a failure. In Model Exchange, a state at which the model's
 * equations are undefined gives FMU_DISCARD for the derivatives (the integrator may retry with a
 * smaller step) and changes nothing either. FMI only requires the host to stop using an
 * instance after an error; it does not forbid an FMU from staying usable, so "change nothing"
 * is the safer choice for hosts.
 *
 * There is no global or static mutable data: everything lives in the instance, so any number
 * of instances (of any number of loaded copies of the library) run side by side. All memory
 * comes from the host's allocation function (FMI 2.0) or calloc (FMI 3.0) through FmuHost;
 * what an instance allocated (its name, FMU states the host did not free) is freed with it.
 */
#if defined(__MINGW32__) && !defined(__USE_MINGW_ANSI_STDIO)
#define __USE_MINGW_ANSI_STDIO 1 /* C99 printf (%zu, %g) also in msvcrt-based builds */
#endif
#include <math.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "fmu_core.h"
#include "fmu_core_shared.h"

static const char *const CATEGORY_NAMES[] = {"logEvents", "logStatusWarning", "logStatusError", "logAll"};
#define N_CATEGORIES (sizeof CATEGORY_NAMES / sizeof CATEGORY_NAMES[0])
#define ALL_CATEGORIES (LOG_EVENTS | LOG_STATUS_WARNING | LOG_STATUS_ERROR | LOG_ALL)

/* --- logging ------------------------------------------------------------------------------ */

static unsigned category_bit(const char *category) {
    for (unsigned i = 0; i < N_CATEGORIES; i++)
        if (strcmp(category, CATEGORY_NAMES[i]) == 0) return 1u << i;
    return 0;
}

void fmu_log(const FmuInstance *inst, FmuStatus status, const char *category, const char *fmt, ...) {
    if (!inst || !inst->host.logger || !inst->host.emit) return;
    if (status == FMU_OK) {
        unsigned bit = category_bit(category);
        if (!inst->logging_on || !(inst->log_categories & (bit | LOG_ALL))) return;
    }
    char message[1024];
    va_list args;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    /* An FMI 2.0 logger treats the message as a format string, an FMI 3.0 one gives '#' a
     * meaning: never pass a '%' through. Bytes that are not printable ASCII (e.g. from a
     * corrupted buffer) become '?', so the message is always valid text for the host. */
    for (char *p = message; *p; p++) {
        unsigned char ch = (unsigned char)*p;
        if (ch == '%') *p = '#';
        else if (ch < 0x20 || ch > 0x7e) *p = '?';
    }
    inst->host.emit(inst, status, category, message);
}


const char *fmu_calling(const FmuInstance *inst) { return inst->calling ? inst->calling : "?"; }

int fmu_is_model_exchange(const FmuInstance *inst) { return inst->interface == FMU_MODEL_EXCHANGE; }

int fmu_is_running(const FmuInstance *inst) { return (inst->data.phase & FMU_RUNNING) != 0; }

int fmu_relations_frozen(const FmuInstance *inst) {
    return fmu_is_model_exchange(inst) && inst->data.phase == PHASE_CONTINUOUS_TIME_MODE;
}

double fmu_time(const FmuInstance *inst) { return inst->data.time; }

void fmu_parameter_error(const FmuInstance *inst, const char *fmt, ...) {
    char message[768];
    va_list args;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    LOG_ERROR(inst, "%s: %s", inst->calling ? inst->calling : inst->names->exit_initialization, message);
}

const char *core_phase_name(const FmuInstance *inst, FmuPhase phase) {
    switch (phase) {
    case PHASE_INSTANTIATED: return "Instantiated";
    case PHASE_INITIALIZATION_MODE: return "InitializationMode";
    case PHASE_STEP_COMPLETE: return inst->names->step_phase;
    case PHASE_TERMINATED: return "Terminated";
    case PHASE_ERROR: return "Error";
    case PHASE_EVENT_MODE: return "EventMode";
    case PHASE_CONTINUOUS_TIME_MODE: return "ContinuousTimeMode";
    }
    return "invalid";
}

const char *core_type_name(const FmuInstance *inst, FmuType type) { return inst->names->types[type]; }

/* --- checks shared by the entry points ---------------------------------------------------- */

FmuStatus fmu_check_phase(const FmuInstance *inst, const char *function, unsigned allowed) {
    if (inst->data.phase & allowed) return FMU_OK;
    LOG_ERROR(inst, "%s must not be called in state %s", function, core_phase_name(inst, inst->data.phase));
    return FMU_ERROR;
}

FmuStatus fmu_not_provided(const FmuInstance *inst, const char *function, const char *why) {
    LOG_ERROR(inst, "%s: %s", function, why);
    return FMU_ERROR;
}

static FmuStatus check_array(const FmuInstance *inst, const char *function, size_t n, const void *vr,
                             const void *value) {
    if (n > 0 && (!vr || !value)) {
        LOG_ERROR(inst, "%s: vr or value is NULL while nvr = %zu", function, n);
        return FMU_ERROR;
    }
    return FMU_OK;
}

FmuStatus core_check_pointer(const FmuInstance *inst, const char *function, const void *p, const char *what) {
    if (p) return FMU_OK;
    LOG_ERROR(inst, "%s: %s is NULL", function, what);
    return FMU_ERROR;
}

/* The value references of FMI 3.0's independent variable (time), one past the table. */
int core_is_independent(unsigned vr) {
#ifdef FMU_INDEPENDENT_VR
    return vr == FMU_INDEPENDENT_VR;
#else
    (void)vr;
    return 0;
#endif
}

static FmuStatus check_reference(const FmuInstance *inst, const char *function, unsigned vr, FmuType type) {
    if (core_is_independent(vr) && type == FMU_REAL) return FMU_OK;
    if (vr >= N_VARIABLES) {
        if (core_is_independent(vr))
            LOG_ERROR(inst, "%s: variable time (value reference %u) is of type %s, not %s", function, vr,
                      core_type_name(inst, FMU_REAL), core_type_name(inst, type));
        else
            LOG_ERROR(inst, "%s: unknown value reference %u", function, vr);
        return FMU_ERROR;
    }
    FmuType own = FMU_VARIABLES[vr].type;
    if (own != type && !(own == FMU_ENUMERATION && type == FMU_INTEGER && inst->names->integer_enumerations)) {
        LOG_ERROR(inst, "%s: variable %s (value reference %u) is of type %s, not %s", function,
                  FMU_VARIABLES[vr].name, vr, core_type_name(inst, FMU_VARIABLES[vr].type), core_type_name(inst, type));
        return FMU_ERROR;
    }
    return FMU_OK;
}

/* The index of vr in the continuous state vector, or -1. */
int core_state_index(unsigned vr) {
#if N_CONTINUOUS_STATES > 0
    for (int i = 0; i < N_CONTINUOUS_STATES; i++)
        if (FMU_STATE_VRS[i] == vr) return i;
#else
    (void)vr;
#endif
    return -1;
}

/* Whether the rules of FMI 2.0 and 3.0 (the same for this project's variables) let the host set
 * this variable in the current phase: inputs before initialization and while running (in
 * Continuous-Time Mode only continuous ones), tunable parameters before initialization, between
 * steps and in Event Mode, fixed parameters before initialization only, and in Model Exchange
 * the continuous states in Continuous-Time Mode. */
static FmuStatus check_settable(const FmuInstance *inst, const char *function, unsigned vr) {
    if (core_is_independent(vr)) {
        LOG_ERROR(inst, "%s: time is the independent variable: it cannot be set", function);
        return FMU_ERROR;
    }
    const FmuVariable *var = &FMU_VARIABLES[vr];
    unsigned allowed = 0;
    if (var->causality == FMU_INPUT) {
        allowed = PHASE_INSTANTIATED | PHASE_INITIALIZATION_MODE | PHASE_STEP_COMPLETE | PHASE_EVENT_MODE;
        if (var->variability == FMU_CONTINUOUS) allowed |= PHASE_CONTINUOUS_TIME_MODE;
    } else if (var->causality == FMU_PARAMETER) {
        allowed = PHASE_INSTANTIATED | PHASE_INITIALIZATION_MODE;
        if (var->variability == FMU_TUNABLE) allowed |= PHASE_STEP_COMPLETE | PHASE_EVENT_MODE;
    } else if (fmu_is_model_exchange(inst) && core_state_index(vr) >= 0) {
        allowed = PHASE_CONTINUOUS_TIME_MODE;
    }
    if (inst->data.phase & allowed) return FMU_OK;
    if (!allowed)
        LOG_ERROR(inst, "%s: variable %s cannot be set (it is not an input or a parameter)", function, var->name);
    else if (var->causality == FMU_PARAMETER && var->variability != FMU_TUNABLE && fmu_is_running(inst))
        LOG_ERROR(inst, "%s: %s is a fixed parameter: it can be set only before %s "
                  "(only tunable parameters may change between steps)", function, var->name,
                  inst->names->exit_initialization);
    else
        LOG_ERROR(inst, "%s: variable %s cannot be set in state %s", function, var->name,
                  core_phase_name(inst, inst->data.phase));
    return FMU_ERROR;
}

/* An enumeration takes only its items' values; the message lists them. */
static FmuStatus check_item(const FmuInstance *inst, const char *function, const FmuVariable *var, double value) {
    const FmuEnumeration *e = var->enumeration;
    char list[512];
    size_t used = 0;
    for (int i = 0; i < e->n_items; i++)
        if ((double)e->items[i].value == value) return FMU_OK;
    list[0] = '\0';
    for (int i = 0; i < e->n_items && used < sizeof list; i++) {
        int k = snprintf(list + used, sizeof list - used, "%s%lld %s", i ? ", " : "", e->items[i].value, e->items[i].name);
        if (k < 0) break;
        used += (size_t)k;
    }
    LOG_ERROR(inst, "%s: %s = %.17g is not an item of %s (%s)", function, var->name, value, e->name, list);
    return FMU_ERROR;
}

static FmuStatus check_value(const FmuInstance *inst, const char *function, unsigned vr, double value) {
    const FmuVariable *var = &FMU_VARIABLES[vr];
    if (!isfinite(value)) {
        LOG_ERROR(inst, "%s: %s = %g is not a finite number", function, var->name, value);
        return FMU_ERROR;
    }
    if (var->enumeration) return check_item(inst, function, var, value);
    if (value < var->min) { /* a bound of +-DBL_MAX stands for "unbounded" and is never hit */
        LOG_ERROR(inst, "%s: %s = %.17g is outside its range: below its minimum %g", function, var->name, value,
                  var->min);
        return FMU_ERROR;
    }
    if (value > var->max) {
        LOG_ERROR(inst, "%s: %s = %.17g is outside its range: above its maximum %g", function, var->name, value,
                  var->max);
        return FMU_ERROR;
    }
    return FMU_OK;
}

/* model_check_parameters on behalf of the API function `function` (named in its messages). */
static FmuStatus check_parameters(FmuInstance *inst, const char *function) {
    inst->calling = function;
    FmuStatus status = model_check_parameters(inst);
    inst->calling = NULL;
    return status;
}

/* Whether the model's equations are evaluated in the current phase (not in Instantiated,
 * Terminated or Error, where getters see the last values). */
int core_evaluates(const FmuInstance *inst) {
    return (inst->data.phase & (PHASE_INITIALIZATION_MODE | FMU_RUNNING)) != 0;
}

/* Brings outputs and locals up to date before a getter (function) reads them. */
FmuStatus core_refresh_outputs(FmuInstance *inst, const char *function) {
    if (!inst->outputs_stale) return FMU_OK;
    if (inst->data.phase == PHASE_INITIALIZATION_MODE) {
        /* initial outputs follow from the parameters set so far */
        if (check_parameters(inst, function) != FMU_OK) return FMU_ERROR;
        inst->calling = function;
        FmuStatus status = model_initialize(inst);
        inst->calling = NULL;
        if (status != FMU_OK) return FMU_ERROR;
    }
    if (core_evaluates(inst)) model_update_outputs(inst);
    inst->outputs_stale = 0;
    return FMU_OK;
}

/* The first variable of data that is inf or NaN, or N_VARIABLES if all are finite. */
static size_t first_non_finite(const FmuData *data) {
    size_t i = 0;
    while (i < N_VARIABLES && isfinite(data->values[i])) i++;
    return i;
}

/* After the model computed: every value must be a finite number (a NaN would otherwise travel
 * silently into the host's other FMUs). */
FmuStatus core_check_results(const FmuInstance *inst, const char *function, FmuStatus failure) {
    size_t i = first_non_finite(&inst->data);
    if (i == N_VARIABLES) return FMU_OK;
    fmu_log(inst, failure, "logStatusError", "%s: the model computed %s = %g at t = %.17g (not a finite number)",
            function, FMU_VARIABLES[i].name, inst->data.values[i], inst->data.time);
    return failure;
}

/* The status of a call that met a value the model computed as inf or NaN: in Model Exchange
 * the host's integrator may retry at another state (discard); in co-simulation it is an error. */
FmuStatus core_non_finite_status(const FmuInstance *inst) {
    return fmu_is_model_exchange(inst) ? FMU_DISCARD : FMU_ERROR;
}

static void set_defaults(FmuInstance *inst) {
    memset(&inst->data, 0, sizeof inst->data);
    inst->data.phase = PHASE_INSTANTIATED;
    for (size_t i = 0; i < N_VARIABLES; i++) inst->data.values[i] = FMU_VARIABLES[i].start;
    inst->stop_time_defined = 0;
    inst->stop_time = 0.0;
    inst->logging_on = inst->logging_on_at_instantiation;
    inst->log_categories = ALL_CATEGORIES;
    inst->outputs_stale = 1;
}

/* --- logging, creation and destruction ---------------------------------------------------- */

FmuStatus fmu_set_debug_logging(FmuInstance *inst, const char *function, int logging_on, size_t n,
                                const char *const categories[]) {
    if (check_array(inst, function, n, categories, categories) != FMU_OK) return FMU_ERROR;
    unsigned bits = 0;
    for (size_t i = 0; i < n; i++) {
        unsigned bit = categories[i] ? category_bit(categories[i]) : 0;
        if (!bit) {
            LOG_ERROR(inst, "%s: unknown log category %s", function, categories[i] ? categories[i] : "(NULL)");
            return FMU_ERROR;
        }
        bits |= bit;
    }
    inst->logging_on = logging_on != 0;
    inst->log_categories = n ? bits : ALL_CATEGORIES;
    return FMU_OK;
}

FmuInstance *fmu_instantiate(const FmuInstantiation *a) {
    if (!a->host.allocate || !a->host.release) return NULL;
    /* a stand-in for logging before the instance exists */
    FmuInstance probe;
    memset(&probe, 0, sizeof probe);
    probe.host = a->host;
    probe.names = a->names;
    probe.name = (char *)(a->instance_name ? a->instance_name : "?");
    if (!a->instance_name || !*a->instance_name) {
        LOG_ERROR(&probe, "%s: instanceName must be a non-empty string", a->function);
        return NULL;
    }
    if (a->interface == FMU_MODEL_EXCHANGE && N_CONTINUOUS_STATES == 0) {
        LOG_ERROR(&probe, "%s: %s supports co-simulation only", a->function, MODEL_IDENTIFIER);
        return NULL;
    }
    if (a->interface != FMU_MODEL_EXCHANGE && a->interface != FMU_CO_SIMULATION) {
        LOG_ERROR(&probe, "%s: %s supports co-simulation%s only", a->function, MODEL_IDENTIFIER,
                  N_CONTINUOUS_STATES > 0 ? " and Model Exchange" : "");
        return NULL;
    }
    if (!a->token || strcmp(a->token, MODEL_TOKEN) != 0) {
        LOG_ERROR(&probe, "%s: %s %s does not match %s of this binary (modelDescription.xml from another build?)",
                  a->function, a->names->token, a->token ? a->token : "(NULL)", MODEL_TOKEN);
        return NULL;
    }
    FmuInstance *inst = a->host.allocate(1, sizeof *inst);
    char *name = a->host.allocate(strlen(a->instance_name) + 1, 1);
    if (!inst || !name) {
        if (inst) a->host.release(inst);
        if (name) a->host.release(name);
        LOG_ERROR(&probe, "%s: out of memory", a->function);
        return NULL;
    }
    memset(inst, 0, sizeof *inst);
    strcpy(name, a->instance_name);
    inst->name = name;
    inst->host = a->host;
    inst->names = a->names;
    inst->interface = a->interface;
    inst->logging_on_at_instantiation = a->logging_on != 0;
    set_defaults(inst);
    fmu_log(inst, FMU_OK, "logEvents", "%s: %s instantiated for %s", a->function, MODEL_IDENTIFIER,
            a->interface == FMU_MODEL_EXCHANGE ? "Model Exchange" : "co-simulation");
    return inst;
}

void fmu_free_instance(FmuInstance *inst) {
    if (!inst) return;
    void (*release)(void *) = inst->host.release;
    while (inst->states) { /* FMU states the host did not free */
        FmuStoredState *next = inst->states->next;
        inst->states->tag = 0;
        release(inst->states);
        inst->states = next;
    }
    release(inst->name);
    memset(inst, 0, sizeof *inst); /* a later call with this dangling pointer finds no logger */
    release(inst);
}

/* --- initialization, termination, reset -------------------------------------------------- */

static FmuStatus check_experiment(FmuInstance *inst, const char *function, const FmuExperiment *e) {
    if (!isfinite(e->start_time) || (e->stop_time_defined && (!isfinite(e->stop_time) || e->stop_time < e->start_time))) {
        LOG_ERROR(inst, "%s: invalid start time %g or stop time %g", function, e->start_time, e->stop_time);
        return FMU_ERROR;
    }
    return FMU_OK;
}

static void apply_experiment(FmuInstance *inst, const char *function, const FmuExperiment *e) {
    if (e->tolerance_defined) /* the model's own parameters govern its integrator */
        fmu_log(inst, FMU_OK, "logEvents", "%s: tolerance %g noted; the integrator uses its rel_tol parameter",
                function, e->tolerance);
    inst->data.time = e->start_time;
    inst->stop_time_defined = e->stop_time_defined != 0;
    inst->stop_time = e->stop_time;
}

FmuStatus fmu_setup_experiment(FmuInstance *inst, const char *function, unsigned allowed, const FmuExperiment *e) {
    if (fmu_check_phase(inst, function, allowed) != FMU_OK || check_experiment(inst, function, e) != FMU_OK)
        return FMU_ERROR;
    apply_experiment(inst, function, e);
    return FMU_OK;
}

FmuStatus fmu_enter_initialization_mode(FmuInstance *inst, const char *function, unsigned allowed,
                                        const FmuExperiment *e) {
    if (fmu_check_phase(inst, function, allowed) != FMU_OK) return FMU_ERROR;
    if (e) {
        if (check_experiment(inst, function, e) != FMU_OK) return FMU_ERROR;
        apply_experiment(inst, function, e);
    }
    inst->data.phase = PHASE_INITIALIZATION_MODE;
    inst->outputs_stale = 1;
    return FMU_OK;
}

FmuStatus fmu_exit_initialization_mode(FmuInstance *inst, const char *function, unsigned allowed) {
    if (fmu_check_phase(inst, function, allowed) != FMU_OK) return FMU_ERROR;
    if (check_parameters(inst, function) != FMU_OK) return FMU_ERROR; /* the host may correct and retry */
    FmuData before;
    memcpy(&before, &inst->data, sizeof before);
    inst->calling = function;
    FmuStatus status = model_initialize(inst);
    inst->calling = NULL;
    if (status == FMU_OK) {
        model_update_outputs(inst);
        status = core_check_results(inst, function, FMU_ERROR);
    }
    if (status != FMU_OK) { /* the data as before the call, in the error state */
        memcpy(&inst->data, &before, sizeof before);
        inst->data.phase = PHASE_ERROR;
        inst->outputs_stale = 1;
        return FMU_ERROR;
    }
    inst->outputs_stale = 0;
    inst->data.phase = fmu_is_model_exchange(inst) ? PHASE_EVENT_MODE : PHASE_STEP_COMPLETE;
    fmu_log(inst, FMU_OK, "logEvents", "%s: initialized at t = %g", function, inst->data.time);
    return FMU_OK;
}

FmuStatus fmu_terminate(FmuInstance *inst, const char *function, unsigned allowed) {
    if (fmu_check_phase(inst, function, allowed) != FMU_OK) return FMU_ERROR;
    if (core_refresh_outputs(inst, function) != FMU_OK) return FMU_ERROR; /* getters stay valid after terminate */
    inst->data.phase = PHASE_TERMINATED;
    return FMU_OK;
}

FmuStatus fmu_reset(FmuInstance *inst, const char *function) {
    set_defaults(inst);
    fmu_log(inst, FMU_OK, "logEvents", "%s: back to the state after instantiation", function);
    return FMU_OK;
}

/* --- getters and setters ----------------------------------------------------------------- */

static FmuStatus check_sizes(const FmuInstance *inst, const char *function, size_t n, size_t n_values) {
    if (n_values == n) return FMU_OK;
    LOG_ERROR(inst, "%s: nValues = %zu differs from nValueReferences = %zu (every variable is a scalar)", function,
              n_values, n);
    return FMU_ERROR;
}

/* The i-th of the host's values as the double the variable table stores. */
static double host_value(FmuType type, FmuCType ctype, const void *values, size_t i) {
    switch (ctype) {
    case FMU_C_DOUBLE: return ((const double *)values)[i];
    case FMU_C_INT: /* fmi2Boolean: any non-zero int is true */
        return type == FMU_BOOLEAN ? (((const int *)values)[i] ? 1.0 : 0.0) : (double)((const int *)values)[i];
    case FMU_C_INT32: return (double)((const int32_t *)values)[i];
    case FMU_C_INT64: return (double)((const int64_t *)values)[i];
    case FMU_C_BOOL: return ((const bool *)values)[i] ? 1.0 : 0.0;
    }
    return 0.0;
}

/* For FMU_BOOLEAN variables with FMU_C_INT the host gets 1 or 0 (fmi2True / fmi2False). */
static void put_value(FmuType type, FmuCType ctype, void *values, size_t i, double x) {
    switch (ctype) {
    case FMU_C_DOUBLE: ((double *)values)[i] = x; break;
    case FMU_C_INT: ((int *)values)[i] = type == FMU_BOOLEAN ? x != 0.0 : (int)x; break;
    case FMU_C_INT32: ((int32_t *)values)[i] = (int32_t)x; break;
    case FMU_C_INT64: ((int64_t *)values)[i] = (int64_t)x; break;
    case FMU_C_BOOL: ((bool *)values)[i] = x != 0.0; break;
    }
}

FmuStatus fmu_get_values(FmuInstance *inst, const char *function, unsigned allowed, FmuType type, FmuCType ctype,
                         const unsigned vr[], size_t n, void *values, size_t n_values) {
    if (fmu_check_phase(inst, function, allowed) != FMU_OK || check_array(inst, function, n, vr, values) != FMU_OK ||
        check_sizes(inst, function, n, n_values) != FMU_OK)
        return FMU_ERROR;
    for (size_t i = 0; i < n; i++)
        if (check_reference(inst, function, vr[i], type) != FMU_OK) return FMU_ERROR;
    if (core_refresh_outputs(inst, function) != FMU_OK) return FMU_ERROR;
    for (size_t i = 0; i < n; i++) /* no inf or NaN reaches the host with an OK */
        if (!core_is_independent(vr[i]) && !isfinite(inst->data.values[vr[i]])) {
            fmu_log(inst, core_non_finite_status(inst), "logStatusError",
                    "%s: the model computes %s = %g at t = %.17g (not a finite number) from the current values",
                    function, FMU_VARIABLES[vr[i]].name, inst->data.values[vr[i]], inst->data.time);
            return core_non_finite_status(inst);
        }
    for (size_t i = 0; i < n; i++)
        put_value(type, ctype, values, i, core_is_independent(vr[i]) ? inst->data.time : inst->data.values[vr[i]]);
    return FMU_OK;
}

/* All values are checked before the first is written, so a refused call changes nothing.
 * Setting an input also sets its derivatives to 0 (a new value without derivatives is held).
 * Tunable parameters set while running are judged with all the others by
 * model_check_parameters on the new values; if it refuses them, everything is put back. */
FmuStatus fmu_set_values(FmuInstance *inst, const char *function, unsigned allowed, FmuType type, FmuCType ctype,
                         const unsigned vr[], size_t n, const void *values, size_t n_values) {
    if (fmu_check_phase(inst, function, allowed) != FMU_OK || check_array(inst, function, n, vr, values) != FMU_OK ||
        check_sizes(inst, function, n, n_values) != FMU_OK)
        return FMU_ERROR;
    int retune = 0; /* a parameter set while running */
    for (size_t i = 0; i < n; i++) {
        if (check_reference(inst, function, vr[i], type) != FMU_OK || check_settable(inst, function, vr[i]) != FMU_OK ||
            check_value(inst, function, vr[i], host_value(type, ctype, values, i)) != FMU_OK)
            return FMU_ERROR;
        if (FMU_VARIABLES[vr[i]].causality == FMU_PARAMETER && fmu_is_running(inst)) retune = 1;
    }
    FmuData before;
    if (retune) {
        model_update_outputs(inst); /* fresh values under the old parameters, not a stale table */
        memcpy(&before, &inst->data, sizeof before);
    }
    for (size_t i = 0; i < n; i++) {
        double x = host_value(type, ctype, values, i);
        inst->data.values[vr[i]] = x;
        if (FMU_VARIABLES[vr[i]].causality == FMU_INPUT)
            memset(inst->data.input_derivatives[vr[i]], 0, sizeof inst->data.input_derivatives[vr[i]]);
#if N_CONTINUOUS_STATES > 0
        int k = core_state_index(vr[i]);
        if (k >= 0 && FMU_VARIABLES[vr[i]].causality != FMU_INPUT && FMU_VARIABLES[vr[i]].causality != FMU_PARAMETER)
            model_continuous_states(inst)[k] = x; /* a state set by value (Continuous-Time Mode) */
#endif
    }
    if (retune) {
        FmuStatus status = check_parameters(inst, function);
        /* parameters that turn finite values into inf or NaN are refused (when the state or the
         * inputs already give such values, the parameters are not what is wrong) */
        if (status == FMU_OK && first_non_finite(&before) == N_VARIABLES) {
            model_update_outputs(inst);
            status = core_check_results(inst, function, FMU_ERROR);
        }
        if (status != FMU_OK) {
            memcpy(&inst->data, &before, sizeof before);
            return FMU_ERROR;
        }
        fmu_log(inst, FMU_OK, "logEvents", "%s: tunable parameters changed at t = %.17g; the next step uses them",
                function, inst->data.time);
    }
    if (n > 0) inst->outputs_stale = 1;
    return FMU_OK;
}

FmuStatus fmu_no_such_type(FmuInstance *inst, const char *function, unsigned allowed, const char *wanted,
                           const unsigned vr[], size_t n, const void *values) {
    if (fmu_check_phase(inst, function, allowed) != FMU_OK || check_array(inst, function, n, vr, values) != FMU_OK)
        return FMU_ERROR;
    if (n == 0) return FMU_OK;
    if (vr[0] < N_VARIABLES)
        LOG_ERROR(inst, "%s: variable %s (value reference %u) is of type %s, not %s", function,
                  FMU_VARIABLES[vr[0]].name, vr[0], core_type_name(inst, FMU_VARIABLES[vr[0]].type), wanted);
    else if (core_is_independent(vr[0]))
        LOG_ERROR(inst, "%s: variable time (value reference %u) is of type %s, not %s", function, vr[0],
                  core_type_name(inst, FMU_REAL), wanted);
    else
        LOG_ERROR(inst, "%s: unknown value reference %u (this model has no %s variables)", function, vr[0], wanted);
    return FMU_ERROR;
}

/* --- co-simulation ------------------------------------------------------------------------- */

FmuStatus fmu_cs_check(const FmuInstance *inst, const char *function, unsigned allowed) {
    if (fmu_is_model_exchange(inst)) {
        LOG_ERROR(inst, "%s: not a co-simulation instance (instantiated for Model Exchange)", function);
        return FMU_ERROR;
    }
    return fmu_check_phase(inst, function, allowed);
}

/* The derivatives of order 1 .. max_derivative_order of the inputs whose table row allows them,
 * for the step from the current communication point (see fmu_core.h). Every entry is checked
 * before the first is written. */
FmuStatus fmu_set_input_derivatives(FmuInstance *inst, const char *function, unsigned allowed, const unsigned vr[],
                                    size_t n, const int order[], const double value[]) {
    if (fmu_cs_check(inst, function, allowed) != FMU_OK || check_array(inst, function, n, vr, value) != FMU_OK)
        return FMU_ERROR;
    if (n > 0 && !order) {
        LOG_ERROR(inst, "%s: order is NULL while nvr = %zu", function, n);
        return FMU_ERROR;
    }
    for (size_t i = 0; i < n; i++) {
        if (check_reference(inst, function, vr[i], FMU_REAL) != FMU_OK) return FMU_ERROR;
        if (core_is_independent(vr[i]) || FMU_VARIABLES[vr[i]].causality != FMU_INPUT) {
            LOG_ERROR(inst, "%s: %s is not an input (only inputs take derivatives)", function,
                      core_is_independent(vr[i]) ? "time" : FMU_VARIABLES[vr[i]].name);
            return FMU_ERROR;
        }
        const FmuVariable *var = &FMU_VARIABLES[vr[i]];
        if (var->max_derivative_order < 1) {
            LOG_ERROR(inst, "%s: input %s is held constant over each communication step and takes no derivatives",
                      function, var->name);
            return FMU_ERROR;
        }
        if (order[i] < 1 || order[i] > var->max_derivative_order) {
            LOG_ERROR(inst, "%s: order %d of input %s is not allowed: it takes derivatives of order 1 to %d "
                      "(order 0, the value itself, is set with the setter)", function, order[i], var->name,
                      var->max_derivative_order);
            return FMU_ERROR;
        }
        if (!isfinite(value[i])) {
            LOG_ERROR(inst, "%s: derivative of order %d of %s = %g is not a finite number", function, order[i],
                      var->name, value[i]);
            return FMU_ERROR;
        }
    }
    for (size_t i = 0; i < n; i++) inst->data.input_derivatives[vr[i]][order[i] - 1] = value[i];
    return FMU_OK;
}

#ifdef MODEL_SAMPLE_PERIOD_VR
/* The number of samples of period Ts in a communication step h (into *n); logs and returns
 * FMU_ERROR unless h is a positive integer multiple of Ts (within FMU_TIME_RTOL) and at most
 * FMU_MAX_SAMPLES_PER_STEP samples. */
static FmuStatus samples_in_step(const FmuInstance *inst, const char *function, double h, double Ts, long *n) {
    double ratio = h / Ts, whole = floor(ratio + 0.5);
    if (!(whole >= 1.0 && whole < 1e15 && fabs(whole * Ts - h) <= FMU_TIME_RTOL * h)) {
        LOG_ERROR(inst, "%s: communicationStepSize = %.17g is not a positive integer multiple of Ts = %.17g",
                  function, h, Ts);
        return FMU_ERROR;
    }
    if (whole > (double)FMU_MAX_SAMPLES_PER_STEP) {
        LOG_ERROR(inst, "%s: communicationStepSize = %.17g holds %.0f samples of Ts = %.17g, more than the %ld one step may take",
                  function, h, whole, Ts, FMU_MAX_SAMPLES_PER_STEP);
        return FMU_ERROR;
    }
    *n = (long)whole;
    return FMU_OK;
}
#endif

/* The part of FmuData that a step may change (from its start): what a failed step puts back. */
static size_t step_extent(const FmuInstance *inst) {
#ifdef MODEL_STEP_EXTENT
    const size_t n = model_step_extent(inst);
    return n < sizeof(FmuData) ? n : sizeof(FmuData);
#else
    (void)inst;
    return sizeof(FmuData);
#endif
}

FmuStatus fmu_do_step(FmuInstance *inst, const char *function, unsigned allowed, double t, double h) {
    const double now = inst->data.time;
    if (fmu_cs_check(inst, function, allowed) != FMU_OK) return FMU_ERROR;
    if (!isfinite(h) || h <= 0.0) {
        LOG_ERROR(inst, "%s: communicationStepSize = %g must be positive and finite", function, h);
        return FMU_ERROR;
    }
    /* a relative tolerance on t: masters that accumulate t += h round differently from t0 + k h */
    if (!isfinite(t) || fabs(t - now) > FMU_TIME_RTOL * fmax(fabs(now), fabs(t))) {
        LOG_ERROR(inst, "%s: currentCommunicationPoint = %.17g is not the current time %.17g", function, t, now);
        return FMU_ERROR;
    }
    if (!isfinite(t + h)) {
        LOG_ERROR(inst, "%s: a step of %g from t = %.17g leaves the range of time", function, h, t);
        return FMU_ERROR;
    }
    if (inst->stop_time_defined && t + h > inst->stop_time + FMU_TIME_RTOL * fmax(fabs(inst->stop_time), h)) {
        LOG_ERROR(inst, "%s: a step to t = %.17g passes the stop time %.17g", function, t + h, inst->stop_time);
        return FMU_ERROR;
    }
#ifdef MODEL_SAMPLE_PERIOD_VR /* a sampled model: a step of no whole number of periods is refused, not failed */
    if (samples_in_step(inst, function, h, inst->data.values[MODEL_SAMPLE_PERIOD_VR], &inst->step_samples) != FMU_OK)
        return FMU_ERROR;
#endif
    FmuData before;
    const size_t extent = step_extent(inst);
    memcpy(&before, &inst->data, extent);
    inst->calling = function;
    FmuStatus status = model_do_step(inst, t, h);
    inst->calling = NULL;
    if (status == FMU_OK) {
        inst->data.time = t + h; /* the host's clock, so rounding never accumulates */
        model_update_outputs(inst);
        status = core_check_results(inst, function, FMU_ERROR);
    }
    if (status != FMU_OK) {
        memcpy(&inst->data, &before, extent);
        inst->data.phase = PHASE_ERROR;
        inst->outputs_stale = 1;
        return FMU_ERROR;
    }
#if MAX_INPUT_DERIVATIVE_ORDER > 0
    /* the derivatives applied to this step only: from t + h the inputs are held at their values
     * until the host sets new values or new derivatives (a model none of whose inputs takes
     * derivatives never writes them: they stay zero without a clear at every step) */
    memset(inst->data.input_derivatives, 0, sizeof inst->data.input_derivatives);
#endif
    inst->outputs_stale = 0;
    return FMU_OK;
}

long fmu_step_samples(const FmuInstance *inst) { return inst->step_samples; }
