/* The FMI 2.0 co-simulation entry points shared by every model of this project.
 *
 * Policy on bad calls: a call that is rejected (wrong state, NULL pointer, unknown value
 * reference, wrong type, NaN or out-of-range value, bad step) returns fmi2Error with a message
 * and changes nothing, so the host loses nothing. A failure inside the model's own computation
 * (initialization, a step) returns fmi2Error, rolls the data back to before the call and puts
 * the instance into the error state, from which fmi2Reset, fmi2SetFMUstate or fmi2FreeInstance
 * lead out. A step or an initialization that yields a non-finite output or local variable is
 * such a failure. FMI 2.0 only requires the host to stop using an instance after fmi2Error; it
 * does not forbid an FMU from staying usable, so "change nothing" is the safer choice for hosts.
 *
 * There is no global or static mutable data: everything lives in the instance, so any number
 * of instances (of any number of loaded copies of the library) run side by side.
 * All memory comes from the host's allocateMemory and goes back through freeMemory; what an
 * instance allocated (its name, FMU states the host did not free) is freed in fmi2FreeInstance.
 */
#if defined(__MINGW32__) && !defined(__USE_MINGW_ANSI_STDIO)
#define __USE_MINGW_ANSI_STDIO 1 /* C99 printf (%zu, %g) also in msvcrt-based builds */
#endif
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "fmu_framework.h"

#define ANY_STATE (PHASE_INSTANTIATED | PHASE_INITIALIZATION_MODE | PHASE_STEP_COMPLETE | PHASE_TERMINATED | PHASE_ERROR)
#define READABLE (PHASE_INITIALIZATION_MODE | PHASE_STEP_COMPLETE | PHASE_TERMINATED | PHASE_ERROR)
#define WRITABLE (PHASE_INSTANTIATED | PHASE_INITIALIZATION_MODE | PHASE_STEP_COMPLETE)

static const char *const CATEGORY_NAMES[] = {"logEvents", "logStatusWarning", "logStatusError", "logAll"};
#define N_CATEGORIES (sizeof CATEGORY_NAMES / sizeof CATEGORY_NAMES[0])

/* --- logging ------------------------------------------------------------------------------ */

static unsigned category_bit(const char *category) {
    for (unsigned i = 0; i < N_CATEGORIES; i++)
        if (strcmp(category, CATEGORY_NAMES[i]) == 0) return 1u << i;
    return 0;
}

void fmu_log(const FmuInstance *inst, fmi2Status status, const char *category, const char *fmt, ...) {
    if (!inst || !inst->callbacks.logger) return;
    if (status == fmi2OK) {
        unsigned bit = category_bit(category);
        if (!inst->logging_on || !(inst->log_categories & (bit | LOG_ALL))) return;
    }
    char message[1024];
    va_list args;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    /* The logger treats the message as a format string: never pass a '%' through. Bytes that
     * are not printable ASCII (e.g. from a corrupted buffer) become '?', so the message is
     * always valid text for the host. */
    for (char *p = message; *p; p++) {
        unsigned char ch = (unsigned char)*p;
        if (ch == '%') *p = '#';
        else if (ch < 0x20 || ch > 0x7e) *p = '?';
    }
    inst->callbacks.logger(inst->callbacks.componentEnvironment, inst->name ? inst->name : "?", status,
                           category, message);
}

#define LOG_ERROR(inst, ...) fmu_log((inst), fmi2Error, "logStatusError", __VA_ARGS__)

static const char *phase_name(FmuPhase phase) {
    switch (phase) {
    case PHASE_INSTANTIATED: return "Instantiated";
    case PHASE_INITIALIZATION_MODE: return "InitializationMode";
    case PHASE_STEP_COMPLETE: return "StepComplete";
    case PHASE_TERMINATED: return "Terminated";
    case PHASE_ERROR: return "Error";
    }
    return "invalid";
}

/* --- checks shared by the entry points ---------------------------------------------------- */

/* NULL instance: nothing to log through, so only the status tells. */
#define REQUIRE_INSTANCE(c) \
    if (!(c)) return fmi2Error; \
    FmuInstance *inst = (FmuInstance *)(c)

static fmi2Status check_state(const FmuInstance *inst, const char *function, unsigned allowed) {
    if (inst->data.phase & allowed) return fmi2OK;
    LOG_ERROR(inst, "%s must not be called in state %s", function, phase_name(inst->data.phase));
    return fmi2Error;
}

static fmi2Status check_array(const FmuInstance *inst, const char *function, size_t n, const void *vr,
                              const void *value) {
    if (n > 0 && (!vr || !value)) {
        LOG_ERROR(inst, "%s: vr or value is NULL while nvr = %zu", function, n);
        return fmi2Error;
    }
    return fmi2OK;
}

static const char *type_name(FmuType type) {
    return type == FMU_REAL ? "Real" : type == FMU_INTEGER ? "Integer" : "Boolean";
}

static fmi2Status check_reference(const FmuInstance *inst, const char *function, fmi2ValueReference vr,
                                  FmuType type) {
    if (vr >= N_VARIABLES) {
        LOG_ERROR(inst, "%s: unknown value reference %u", function, vr);
        return fmi2Error;
    }
    if (FMU_VARIABLES[vr].type != type) {
        LOG_ERROR(inst, "%s: variable %s (value reference %u) is of type %s, not %s", function,
                  FMU_VARIABLES[vr].name, vr, type_name(FMU_VARIABLES[vr].type), type_name(type));
        return fmi2Error;
    }
    return fmi2OK;
}

/* Whether the FMI 2.0 rules let the host set this variable in the current state. */
static fmi2Status check_settable(const FmuInstance *inst, const char *function, fmi2ValueReference vr) {
    const FmuVariable *var = &FMU_VARIABLES[vr];
    unsigned allowed = 0;
    if (var->causality == FMU_INPUT)
        allowed = WRITABLE;
    else if (var->causality == FMU_PARAMETER)
        allowed = var->variability == FMU_TUNABLE ? WRITABLE : (PHASE_INSTANTIATED | PHASE_INITIALIZATION_MODE);
    if (inst->data.phase & allowed) return fmi2OK;
    if (!allowed)
        LOG_ERROR(inst, "%s: variable %s cannot be set (it is not an input or a parameter)", function, var->name);
    else
        LOG_ERROR(inst, "%s: variable %s cannot be set in state %s", function, var->name,
                  phase_name(inst->data.phase));
    return fmi2Error;
}

static fmi2Status check_value(const FmuInstance *inst, const char *function, fmi2ValueReference vr, double value) {
    const FmuVariable *var = &FMU_VARIABLES[vr];
    if (!isfinite(value)) {
        LOG_ERROR(inst, "%s: %s = %g is not a finite number", function, var->name, value);
        return fmi2Error;
    }
    if (value < var->min) { /* a bound of +-DBL_MAX stands for "unbounded" and is never hit */
        LOG_ERROR(inst, "%s: %s = %.17g is outside its range: below its minimum %g", function, var->name, value,
                  var->min);
        return fmi2Error;
    }
    if (value > var->max) {
        LOG_ERROR(inst, "%s: %s = %.17g is outside its range: above its maximum %g", function, var->name, value,
                  var->max);
        return fmi2Error;
    }
    return fmi2OK;
}

/* Brings outputs and locals up to date before a getter reads them. */
static fmi2Status refresh_outputs(FmuInstance *inst) {
    if (!inst->outputs_stale) return fmi2OK;
    if (inst->data.phase == PHASE_INITIALIZATION_MODE) {
        /* initial outputs follow from the parameters set so far */
        if (model_check_parameters(inst) != fmi2OK || model_initialize(inst) != fmi2OK) return fmi2Error;
    }
    if (inst->data.phase & (PHASE_INITIALIZATION_MODE | PHASE_STEP_COMPLETE)) model_update_outputs(inst);
    inst->outputs_stale = 0;
    return fmi2OK;
}

/* After the model computed: every value must be a finite number (a NaN would otherwise travel
 * silently into the host's other FMUs). */
static fmi2Status check_results(const FmuInstance *inst, const char *function) {
    for (size_t i = 0; i < N_VARIABLES; i++) {
        if (!isfinite(inst->data.values[i])) {
            LOG_ERROR(inst, "%s: the model computed %s = %g at t = %.17g (not a finite number)", function,
                      FMU_VARIABLES[i].name, inst->data.values[i], inst->data.time);
            return fmi2Error;
        }
    }
    return fmi2OK;
}

static void set_defaults(FmuInstance *inst) {
    memset(&inst->data, 0, sizeof inst->data);
    inst->data.phase = PHASE_INSTANTIATED;
    for (size_t i = 0; i < N_VARIABLES; i++) inst->data.values[i] = FMU_VARIABLES[i].start;
    inst->stop_time_defined = fmi2False;
    inst->stop_time = 0.0;
    inst->logging_on = inst->logging_on_at_instantiation;
    inst->log_categories = LOG_EVENTS | LOG_STATUS_WARNING | LOG_STATUS_ERROR | LOG_ALL;
    inst->outputs_stale = 1;
}

/* --- inquiry, logging, creation and destruction ------------------------------------------ */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    REQUIRE_INSTANCE(c);
    if (check_array(inst, "fmi2SetDebugLogging", nCategories, categories, categories) != fmi2OK) return fmi2Error;
    unsigned bits = 0;
    for (size_t i = 0; i < nCategories; i++) {
        unsigned bit = categories[i] ? category_bit(categories[i]) : 0;
        if (!bit) {
            LOG_ERROR(inst, "fmi2SetDebugLogging: unknown log category %s", categories[i] ? categories[i] : "(NULL)");
            return fmi2Error;
        }
        bits |= bit;
    }
    inst->logging_on = loggingOn;
    inst->log_categories = nCategories ? bits : (LOG_EVENTS | LOG_STATUS_WARNING | LOG_STATUS_ERROR | LOG_ALL);
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)fmuResourceLocation; /* the models need no resources */
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    /* a stand-in for logging before the instance exists */
    FmuInstance probe;
    memset(&probe, 0, sizeof probe);
    probe.callbacks = *functions;
    probe.name = (char *)(instanceName ? instanceName : "?");
    if (!instanceName || !*instanceName) {
        LOG_ERROR(&probe, "fmi2Instantiate: instanceName must be a non-empty string");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        LOG_ERROR(&probe, "fmi2Instantiate: %s supports co-simulation only", MODEL_IDENTIFIER);
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0) {
        LOG_ERROR(&probe, "fmi2Instantiate: GUID %s does not match %s of this binary (modelDescription.xml from another build?)",
                  fmuGUID ? fmuGUID : "(NULL)", MODEL_GUID);
        return NULL;
    }
    FmuInstance *inst = functions->allocateMemory(1, sizeof *inst);
    char *name = functions->allocateMemory(strlen(instanceName) + 1, 1);
    if (!inst || !name) {
        if (inst) functions->freeMemory(inst);
        if (name) functions->freeMemory(name);
        LOG_ERROR(&probe, "fmi2Instantiate: out of memory");
        return NULL;
    }
    memset(inst, 0, sizeof *inst);
    strcpy(name, instanceName);
    inst->name = name;
    inst->callbacks = *functions;
    inst->logging_on_at_instantiation = loggingOn;
    set_defaults(inst);
    fmu_log(inst, fmi2OK, "logEvents", "fmi2Instantiate: %s instantiated", MODEL_IDENTIFIER);
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    if (!c) return;
    FmuInstance *inst = c;
    fmi2CallbackFreeMemory free_memory = inst->callbacks.freeMemory;
    while (inst->states) { /* FMU states the host did not free */
        FmuStoredState *next = inst->states->next;
        inst->states->tag = 0;
        free_memory(inst->states);
        inst->states = next;
    }
    free_memory(inst->name);
    memset(inst, 0, sizeof *inst); /* a later call with this dangling pointer finds no logger */
    free_memory(inst);
}

/* --- initialization, termination, reset -------------------------------------------------- */

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    REQUIRE_INSTANCE(c);
    if (check_state(inst, "fmi2SetupExperiment", PHASE_INSTANTIATED) != fmi2OK) return fmi2Error;
    if (!isfinite(startTime) || (stopTimeDefined && (!isfinite(stopTime) || stopTime < startTime))) {
        LOG_ERROR(inst, "fmi2SetupExperiment: invalid start time %g or stop time %g", startTime, stopTime);
        return fmi2Error;
    }
    if (toleranceDefined)  /* the model's own rel_tol parameter governs its integrator */
        fmu_log(inst, fmi2OK, "logEvents", "fmi2SetupExperiment: tolerance %g noted; the integrator uses its rel_tol parameter", tolerance);
    inst->data.time = startTime;
    inst->stop_time_defined = stopTimeDefined;
    inst->stop_time = stopTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    REQUIRE_INSTANCE(c);
    if (check_state(inst, "fmi2EnterInitializationMode", PHASE_INSTANTIATED) != fmi2OK) return fmi2Error;
    inst->data.phase = PHASE_INITIALIZATION_MODE;
    inst->outputs_stale = 1;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    REQUIRE_INSTANCE(c);
    if (check_state(inst, "fmi2ExitInitializationMode", PHASE_INITIALIZATION_MODE) != fmi2OK) return fmi2Error;
    if (model_check_parameters(inst) != fmi2OK) return fmi2Error; /* the host may correct and retry */
    if (model_initialize(inst) != fmi2OK) {
        inst->data.phase = PHASE_ERROR;
        return fmi2Error;
    }
    model_update_outputs(inst);
    inst->outputs_stale = 0;
    if (check_results(inst, "fmi2ExitInitializationMode") != fmi2OK) {
        inst->data.phase = PHASE_ERROR;
        return fmi2Error;
    }
    inst->data.phase = PHASE_STEP_COMPLETE;
    fmu_log(inst, fmi2OK, "logEvents", "fmi2ExitInitializationMode: initialized at t = %g", inst->data.time);
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    REQUIRE_INSTANCE(c);
    if (check_state(inst, "fmi2Terminate", PHASE_STEP_COMPLETE) != fmi2OK) return fmi2Error;
    if (refresh_outputs(inst) != fmi2OK) return fmi2Error; /* getters stay valid after terminate */
    inst->data.phase = PHASE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    REQUIRE_INSTANCE(c);
    set_defaults(inst);
    fmu_log(inst, fmi2OK, "logEvents", "fmi2Reset: back to the state after instantiation");
    return fmi2OK;
}

/* --- getters and setters ----------------------------------------------------------------- */

static fmi2Status get_values(fmi2Component c, const char *function, FmuType type, const fmi2ValueReference vr[],
                             size_t nvr, void *value) {
    REQUIRE_INSTANCE(c);
    if (check_state(inst, function, READABLE) != fmi2OK || check_array(inst, function, nvr, vr, value) != fmi2OK)
        return fmi2Error;
    for (size_t i = 0; i < nvr; i++)
        if (check_reference(inst, function, vr[i], type) != fmi2OK) return fmi2Error;
    if (refresh_outputs(inst) != fmi2OK) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        double x = inst->data.values[vr[i]];
        if (type == FMU_REAL) ((fmi2Real *)value)[i] = x;
        else if (type == FMU_INTEGER) ((fmi2Integer *)value)[i] = (fmi2Integer)x;
        else ((fmi2Boolean *)value)[i] = x != 0.0 ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

/* All values are checked before the first is written, so a rejected call changes nothing. */
static fmi2Status set_values(fmi2Component c, const char *function, FmuType type, const fmi2ValueReference vr[],
                             size_t nvr, const void *value) {
    REQUIRE_INSTANCE(c);
    if (check_state(inst, function, WRITABLE) != fmi2OK || check_array(inst, function, nvr, vr, value) != fmi2OK)
        return fmi2Error;
    for (int pass = 0; pass < 2; pass++) {
        for (size_t i = 0; i < nvr; i++) {
            double x = type == FMU_REAL      ? ((const fmi2Real *)value)[i]
                       : type == FMU_INTEGER ? (double)((const fmi2Integer *)value)[i]
                                             : (((const fmi2Boolean *)value)[i] ? 1.0 : 0.0);
            if (pass == 1) {
                inst->data.values[vr[i]] = x;
            } else if (check_reference(inst, function, vr[i], type) != fmi2OK ||
                       check_settable(inst, function, vr[i]) != fmi2OK ||
                       check_value(inst, function, vr[i], x) != fmi2OK) {
                return fmi2Error;
            }
        }
    }
    if (nvr > 0) inst->outputs_stale = 1;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    return get_values(c, "fmi2GetReal", FMU_REAL, vr, nvr, value);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    return get_values(c, "fmi2GetInteger", FMU_INTEGER, vr, nvr, value);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    return get_values(c, "fmi2GetBoolean", FMU_BOOLEAN, vr, nvr, value);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    return set_values(c, "fmi2SetReal", FMU_REAL, vr, nvr, value);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    return set_values(c, "fmi2SetInteger", FMU_INTEGER, vr, nvr, value);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    return set_values(c, "fmi2SetBoolean", FMU_BOOLEAN, vr, nvr, value);
}

/* The models have no String variables: every reference is unknown. */
static fmi2Status no_strings(fmi2Component c, const char *function, const fmi2ValueReference vr[], size_t nvr,
                             const void *value, unsigned allowed) {
    REQUIRE_INSTANCE(c);
    if (check_state(inst, function, allowed) != fmi2OK || check_array(inst, function, nvr, vr, value) != fmi2OK)
        return fmi2Error;
    if (nvr == 0) return fmi2OK;
    LOG_ERROR(inst, "%s: unknown value reference %u (this model has no String variables)", function, vr[0]);
    return fmi2Error;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    return no_strings(c, "fmi2GetString", vr, nvr, value, READABLE);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    return no_strings(c, "fmi2SetString", vr, nvr, value, WRITABLE);
}

/* --- FMU state ------------------------------------------------------------------------------ */

/* Serialized layout: magic, GUID (so a state of another model is refused), payload size,
 * the FmuData bytes, and an FNV-1a checksum over all that precedes it (so corruption is caught). */
#define STATE_MAGIC "L1PCST01"
#define GUID_FIELD 48
#define STATE_HEADER (8 + GUID_FIELD + 8)
#define SERIALIZED_SIZE (STATE_HEADER + sizeof(FmuData) + 8)

static uint64_t fnv1a(const unsigned char *bytes, size_t n) {
    uint64_t h = 1469598103934665603ull;
    for (size_t i = 0; i < n; i++) h = (h ^ bytes[i]) * 1099511628211ull;
    return h;
}

/* The tag of an in-memory FMU state of this model (a state of another model has another). */
static uint64_t state_tag(void) {
    return fnv1a((const unsigned char *)MODEL_GUID, strlen(MODEL_GUID)) ^ 0x4C31504353543031ull;
}

/* The host's FMUstate as a state of this model, or NULL (logged) if it is not one. */
static FmuStoredState *stored_state(const FmuInstance *inst, const char *function, fmi2FMUstate state) {
    FmuStoredState *s = state;
    if (!s) {
        LOG_ERROR(inst, "%s: FMUstate is NULL", function);
        return NULL;
    }
    if (s->tag != state_tag() || !s->owner) {
        LOG_ERROR(inst, "%s: FMUstate is not a state of %s (another model, or already freed)", function,
                  MODEL_IDENTIFIER);
        return NULL;
    }
    return s;
}

/* Stores data in *state: a new state if *state is NULL, else the host's earlier state in place. */
static fmi2Status store_state(FmuInstance *inst, const char *function, fmi2FMUstate *state, const FmuData *data) {
    if (!state) {
        LOG_ERROR(inst, "%s: FMUstate pointer is NULL", function);
        return fmi2Error;
    }
    FmuStoredState *s;
    if (*state) {
        if (!(s = stored_state(inst, function, *state))) return fmi2Error;
    } else {
        s = inst->callbacks.allocateMemory(1, sizeof *s);
        if (!s) {
            LOG_ERROR(inst, "%s: out of memory", function);
            return fmi2Error;
        }
        memset(s, 0, sizeof *s);
        s->tag = state_tag();
        s->owner = inst;
        s->next = inst->states;
        if (inst->states) inst->states->prev = s;
        inst->states = s;
        *state = s;
    }
    memcpy(&s->data, data, sizeof(FmuData));
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    REQUIRE_INSTANCE(c);
    if (check_state(inst, "fmi2GetFMUstate", ANY_STATE) != fmi2OK) return fmi2Error;
    return store_state(inst, "fmi2GetFMUstate", FMUstate, &inst->data);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    REQUIRE_INSTANCE(c);
    if (check_state(inst, "fmi2SetFMUstate", ANY_STATE) != fmi2OK) return fmi2Error;
    const FmuStoredState *s = stored_state(inst, "fmi2SetFMUstate", FMUstate);
    if (!s) return fmi2Error;
    memcpy(&inst->data, &s->data, sizeof(FmuData));
    inst->outputs_stale = 1;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    REQUIRE_INSTANCE(c);
    if (!FMUstate) {
        LOG_ERROR(inst, "fmi2FreeFMUstate: FMUstate pointer is NULL");
        return fmi2Error;
    }
    if (!*FMUstate) return fmi2OK; /* like free(NULL) */
    FmuStoredState *s = stored_state(inst, "fmi2FreeFMUstate", *FMUstate);
    if (!s) return fmi2Error;
    FmuInstance *owner = s->owner; /* usually inst; a state may be freed through another instance */
    if (s->prev) s->prev->next = s->next;
    else owner->states = s->next;
    if (s->next) s->next->prev = s->prev;
    s->tag = 0;
    owner->callbacks.freeMemory(s);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    REQUIRE_INSTANCE(c);
    if (!size) {
        LOG_ERROR(inst, "fmi2SerializedFMUstateSize: size is NULL");
        return fmi2Error;
    }
    if (!stored_state(inst, "fmi2SerializedFMUstateSize", FMUstate)) return fmi2Error;
    *size = SERIALIZED_SIZE;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    REQUIRE_INSTANCE(c);
    const FmuStoredState *s = stored_state(inst, "fmi2SerializeFMUstate", FMUstate);
    if (!s) return fmi2Error;
    if (!serializedState) {
        LOG_ERROR(inst, "fmi2SerializeFMUstate: serializedState is NULL");
        return fmi2Error;
    }
    if (size < SERIALIZED_SIZE) {
        LOG_ERROR(inst, "fmi2SerializeFMUstate: buffer of %zu bytes is smaller than the %zu needed", size,
                  (size_t)SERIALIZED_SIZE);
        return fmi2Error;
    }
    unsigned char *out = (unsigned char *)serializedState;
    uint64_t payload = sizeof(FmuData);
    memset(out, 0, STATE_HEADER);
    memcpy(out, STATE_MAGIC, 8);
    memcpy(out + 8, MODEL_GUID, strlen(MODEL_GUID));
    memcpy(out + 8 + GUID_FIELD, &payload, 8);
    memcpy(out + STATE_HEADER, &s->data, sizeof(FmuData));
    uint64_t sum = fnv1a(out, STATE_HEADER + sizeof(FmuData));
    memcpy(out + STATE_HEADER + sizeof(FmuData), &sum, 8);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    REQUIRE_INSTANCE(c);
    const char *function = "fmi2DeSerializeFMUstate";
    if (!serializedState) {
        LOG_ERROR(inst, "%s: serializedState is NULL", function);
        return fmi2Error;
    }
    const unsigned char *in = (const unsigned char *)serializedState;
    char guid[GUID_FIELD + 1] = {0};
    uint64_t payload = 0, sum = 0;
    if (size != SERIALIZED_SIZE || memcmp(in, STATE_MAGIC, 8) != 0) {
        LOG_ERROR(inst, "%s: not a serialized %s state (%zu bytes)", function, MODEL_IDENTIFIER, size);
        return fmi2Error;
    }
    memcpy(guid, in + 8, GUID_FIELD);
    memcpy(&payload, in + 8 + GUID_FIELD, 8);
    memcpy(&sum, in + STATE_HEADER + sizeof(FmuData), 8);
    if (strcmp(guid, MODEL_GUID) != 0 || payload != sizeof(FmuData)) {
        LOG_ERROR(inst, "%s: the state belongs to another model or build (GUID %.40s)", function, guid);
        return fmi2Error;
    }
    if (sum != fnv1a(in, STATE_HEADER + sizeof(FmuData))) {
        LOG_ERROR(inst, "%s: the serialized state is corrupted (checksum mismatch)", function);
        return fmi2Error;
    }
    FmuData data;
    memcpy(&data, in + STATE_HEADER, sizeof data);
    if (!(data.phase & ANY_STATE) || (data.phase & (data.phase - 1))) {
        LOG_ERROR(inst, "%s: the serialized state is corrupted (phase %d)", function, (int)data.phase);
        return fmi2Error;
    }
    for (size_t i = 0; i < N_VARIABLES; i++) {
        if (!isfinite(data.values[i]) || !isfinite(data.time)) {
            LOG_ERROR(inst, "%s: the serialized state is corrupted (%s is not finite)", function, FMU_VARIABLES[i].name);
            return fmi2Error;
        }
    }
    return store_state(inst, function, FMUstate, &data);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    REQUIRE_INSTANCE(c);
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    LOG_ERROR(inst, "fmi2GetDirectionalDerivative is not provided (providesDirectionalDerivative=false)");
    return fmi2Error;
}

/* --- co-simulation ------------------------------------------------------------------------- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    REQUIRE_INSTANCE(c);
    (void)vr, (void)nvr, (void)order, (void)value;
    LOG_ERROR(inst, "fmi2SetRealInputDerivatives: inputs are held constant (canInterpolateInputs=false)");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    REQUIRE_INSTANCE(c);
    (void)vr, (void)nvr, (void)order, (void)value;
    LOG_ERROR(inst, "fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder=0)");
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    REQUIRE_INSTANCE(c);
    (void)noSetFMUStatePriorToCurrentPoint;
    const double t = currentCommunicationPoint, h = communicationStepSize, now = inst->data.time;
    if (check_state(inst, "fmi2DoStep", PHASE_STEP_COMPLETE) != fmi2OK) return fmi2Error;
    if (!isfinite(h) || h <= 0.0) {
        LOG_ERROR(inst, "fmi2DoStep: communicationStepSize = %g must be positive and finite", h);
        return fmi2Error;
    }
    /* a relative tolerance on t: masters that accumulate t += h round differently from t0 + k h */
    if (!isfinite(t) || fabs(t - now) > FMU_TIME_RTOL * fmax(fabs(now), fabs(t))) {
        LOG_ERROR(inst, "fmi2DoStep: currentCommunicationPoint = %.17g is not the current time %.17g", t, now);
        return fmi2Error;
    }
    if (!isfinite(t + h)) {
        LOG_ERROR(inst, "fmi2DoStep: a step of %g from t = %.17g leaves the range of time", h, t);
        return fmi2Error;
    }
    if (inst->stop_time_defined && t + h > inst->stop_time + FMU_TIME_RTOL * fmax(fabs(inst->stop_time), h)) {
        LOG_ERROR(inst, "fmi2DoStep: a step to t = %.17g passes the stop time %.17g", t + h, inst->stop_time);
        return fmi2Error;
    }
    FmuData before;
    memcpy(&before, &inst->data, sizeof before);
    fmi2Status status = model_do_step(inst, t, h);
    if (status == fmi2OK) {
        inst->data.time = t + h; /* the host's clock, so rounding never accumulates */
        model_update_outputs(inst);
        status = check_results(inst, "fmi2DoStep");
    }
    if (status != fmi2OK) {
        memcpy(&inst->data, &before, sizeof before);
        inst->data.phase = PHASE_ERROR;
        inst->outputs_stale = 1;
        return fmi2Error;
    }
    inst->outputs_stale = 0;
    return fmi2OK;
}

fmi2Status fmu_samples_in_step(const FmuInstance *inst, double h, double Ts, long *n) {
    double ratio = h / Ts, whole = floor(ratio + 0.5);
    if (!(whole >= 1.0 && whole < 1e15 && fabs(whole * Ts - h) <= FMU_TIME_RTOL * h)) {
        LOG_ERROR(inst, "fmi2DoStep: communicationStepSize = %.17g is not a positive integer multiple of Ts = %.17g", h, Ts);
        return fmi2Error;
    }
    if (whole > (double)FMU_MAX_SAMPLES_PER_STEP) {
        LOG_ERROR(inst, "fmi2DoStep: communicationStepSize = %.17g holds %.0f samples of Ts = %.17g, more than the %ld one step may take",
                  h, whole, Ts, FMU_MAX_SAMPLES_PER_STEP);
        return fmi2Error;
    }
    *n = (long)whole;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    REQUIRE_INSTANCE(c);
    LOG_ERROR(inst, "fmi2CancelStep: steps are synchronous, there is no step to cancel");
    return fmi2Error;
}

/* Status inquiries: only the last successful time and "terminated" are meaningful here. */
static fmi2Status status_inquiry(fmi2Component c, const char *function, int kind_ok, const void *value) {
    REQUIRE_INSTANCE(c);
    if (check_state(inst, function, PHASE_STEP_COMPLETE | PHASE_TERMINATED) != fmi2OK) return fmi2Error;
    if (!value) {
        LOG_ERROR(inst, "%s: value is NULL", function);
        return fmi2Error;
    }
    if (!kind_ok) {
        fmu_log(inst, fmi2Discard, "logStatusError", "%s: this status kind is not available (steps are synchronous)", function);
        return fmi2Discard;
    }
    return fmi2OK;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s;
    return status_inquiry(c, "fmi2GetStatus", 0, value);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    fmi2Status status = status_inquiry(c, "fmi2GetRealStatus", s == fmi2LastSuccessfulTime, value);
    if (status == fmi2OK) *value = ((FmuInstance *)c)->data.time;
    return status;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s;
    return status_inquiry(c, "fmi2GetIntegerStatus", 0, value);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    fmi2Status status = status_inquiry(c, "fmi2GetBooleanStatus", s == fmi2Terminated, value);
    if (status == fmi2OK) *value = fmi2False; /* the FMU never asks to end the simulation */
    return status;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s;
    return status_inquiry(c, "fmi2GetStringStatus", 0, value);
}
