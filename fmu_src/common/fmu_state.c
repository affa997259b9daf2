/* The core's FMU states (fmu_core.h): get, set and free them, and their serialization. An
 * in-memory state is a copy of the instance's FmuData, owned by the instance that made it
 * (freed with it); a serialized one carries the model's token and a checksum, so that a state
 * of another model, another FMI version or a corrupted one is refused with a message. */
#if defined(__MINGW32__) && !defined(__USE_MINGW_ANSI_STDIO)
#define __USE_MINGW_ANSI_STDIO 1 /* C99 printf (%zu, %g) also in msvcrt-based builds */
#endif
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "fmu_core.h"
#include "fmu_core_shared.h"

/* --- FMU state ------------------------------------------------------------------------------ */

/* Serialized layout: magic, token (so a state of another model or FMI version is refused), the
 * fingerprint of the headers that lay out FmuData (MODEL_STATE_LAYOUT: so a state of a build
 * whose data differs is refused, not misread), payload size, the FmuData bytes, and an FNV-1a
 * checksum over all that precedes it (so corruption is caught). */
#define STATE_MAGIC "L1PCST03" /* the last two characters: the format (03: FNV-1a's published offset basis) */
#define MAGIC_FAMILY 6          /* "L1PCST": a state of this project, in one format or another */
#define TOKEN_FIELD 48
#define LAYOUT_FIELD 16
#define STATE_HEADER (8 + TOKEN_FIELD + LAYOUT_FIELD + 8)
typedef char layout_fits_its_field[sizeof MODEL_STATE_LAYOUT <= LAYOUT_FIELD + 1 ? 1 : -1];
#define SERIALIZED_SIZE (STATE_HEADER + sizeof(FmuData) + 8)

static uint64_t fnv1a(const unsigned char *bytes, size_t n) {
    uint64_t h = 14695981039346656037ull; /* FNV-1a 64: offset basis, then the prime */
    for (size_t i = 0; i < n; i++) h = (h ^ bytes[i]) * 1099511628211ull;
    return h;
}

/* The tag of an in-memory FMU state of this model (a state of another model has another). */
static uint64_t state_tag(void) {
    return fnv1a((const unsigned char *)MODEL_TOKEN, strlen(MODEL_TOKEN)) ^ 0x4C31504353543031ull;
}

/* The host's FMU state as a state of this model, or NULL (logged) if it is not one. */
static FmuStoredState *stored_state(const FmuInstance *inst, const char *function, void *state) {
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

/* Whether a state in this phase belongs to an instance of this one's interface. */
static FmuStatus check_state_phase(const FmuInstance *inst, const char *function, FmuPhase phase) {
    unsigned foreign = fmu_is_model_exchange(inst) ? PHASE_STEP_COMPLETE
                                                   : (PHASE_EVENT_MODE | PHASE_CONTINUOUS_TIME_MODE);
    if (!(phase & foreign)) return FMU_OK;
    LOG_ERROR(inst, "%s: the state was taken in phase %s of a %s instance and cannot be set in a %s instance",
              function, core_phase_name(inst, phase), fmu_is_model_exchange(inst) ? "co-simulation" : "Model Exchange",
              fmu_is_model_exchange(inst) ? "Model Exchange" : "co-simulation");
    return FMU_ERROR;
}

static void unlink_state(FmuStoredState *s) {
    if (s->prev) s->prev->next = s->next;
    else s->owner->states = s->next;
    if (s->next) s->next->prev = s->prev;
    s->prev = s->next = NULL;
}

static void link_state(FmuInstance *inst, FmuStoredState *s) {
    s->owner = inst;
    s->prev = NULL;
    s->next = inst->states;
    if (inst->states) inst->states->prev = s;
    inst->states = s;
}

static void release_state(FmuStoredState *s) {
    FmuInstance *owner = s->owner;
    unlink_state(s);
    s->tag = 0;
    owner->host.release(s);
}

/* Stores data in *state: a new state if *state is NULL, else the host's earlier state in place.
 * A state of another instance is not reused in place: its memory is that instance's (FMI 2.0:
 * its host callbacks, which may go with it), so it is freed and *state becomes a new state of
 * this instance. */
static FmuStatus store_state(FmuInstance *inst, const char *function, void **state, const FmuData *data) {
    if (!state) {
        LOG_ERROR(inst, "%s: FMUstate pointer is NULL", function);
        return FMU_ERROR;
    }
    FmuStoredState *s = NULL;
    if (*state && !(s = stored_state(inst, function, *state))) return FMU_ERROR;
    if (!s || s->owner != inst) {
        FmuStoredState *fresh = inst->host.allocate(1, sizeof *fresh);
        if (!fresh) {
            LOG_ERROR(inst, "%s: out of memory", function);
            return FMU_ERROR;
        }
        memset(fresh, 0, sizeof *fresh);
        fresh->tag = state_tag();
        link_state(inst, fresh);
        if (s) release_state(s);
        *state = s = fresh;
    }
    memcpy(&s->data, data, sizeof(FmuData));
    return FMU_OK;
}

/* A state holds only finite values, so that its serialization can be read back: outputs left
 * stale by a state set since (Model Exchange) are brought up to date first. */
FmuStatus fmu_get_state(FmuInstance *inst, const char *function, unsigned allowed, void **state) {
    if (fmu_check_phase(inst, function, allowed) != FMU_OK) return FMU_ERROR;
    if (fmu_is_running(inst) && core_refresh_outputs(inst, function) != FMU_OK) return FMU_ERROR;
    FmuStatus finite = core_check_results(inst, function, core_non_finite_status(inst)); /* ME: a trial state, discard */
    if (finite != FMU_OK) return finite;
    return store_state(inst, function, state, &inst->data);
}

FmuStatus fmu_set_state(FmuInstance *inst, const char *function, unsigned allowed, void *state) {
    if (fmu_check_phase(inst, function, allowed) != FMU_OK) return FMU_ERROR;
    const FmuStoredState *s = stored_state(inst, function, state);
    if (!s || check_state_phase(inst, function, s->data.phase) != FMU_OK) return FMU_ERROR;
    memcpy(&inst->data, &s->data, sizeof(FmuData));
    inst->outputs_stale = 1;
    return FMU_OK;
}

FmuStatus fmu_free_state(FmuInstance *inst, const char *function, unsigned allowed, void **state) {
    if (fmu_check_phase(inst, function, allowed) != FMU_OK) return FMU_ERROR;
    if (!state) {
        LOG_ERROR(inst, "%s: FMUstate pointer is NULL", function);
        return FMU_ERROR;
    }
    if (!*state) return FMU_OK; /* like free(NULL) */
    FmuStoredState *s = stored_state(inst, function, *state);
    if (!s) return FMU_ERROR;
    release_state(s); /* through its owner: usually inst, but a state may be freed through another instance */
    *state = NULL;
    return FMU_OK;
}

FmuStatus fmu_serialized_state_size(FmuInstance *inst, const char *function, unsigned allowed, void *state,
                                    size_t *size) {
    if (fmu_check_phase(inst, function, allowed) != FMU_OK) return FMU_ERROR;
    if (!size) {
        LOG_ERROR(inst, "%s: size is NULL", function);
        return FMU_ERROR;
    }
    if (!stored_state(inst, function, state)) return FMU_ERROR;
    *size = SERIALIZED_SIZE;
    return FMU_OK;
}

FmuStatus fmu_serialize_state(FmuInstance *inst, const char *function, unsigned allowed, void *state,
                              unsigned char *out, size_t size) {
    if (fmu_check_phase(inst, function, allowed) != FMU_OK) return FMU_ERROR;
    const FmuStoredState *s = stored_state(inst, function, state);
    if (!s) return FMU_ERROR;
    if (!out) {
        LOG_ERROR(inst, "%s: serializedState is NULL", function);
        return FMU_ERROR;
    }
    if (size < SERIALIZED_SIZE) {
        LOG_ERROR(inst, "%s: buffer of %zu bytes is smaller than the %zu needed", function, size,
                  (size_t)SERIALIZED_SIZE);
        return FMU_ERROR;
    }
    uint64_t payload = sizeof(FmuData);
    memset(out, 0, STATE_HEADER);
    memcpy(out, STATE_MAGIC, 8);
    memcpy(out + 8, MODEL_TOKEN, strlen(MODEL_TOKEN));
    memcpy(out + 8 + TOKEN_FIELD, MODEL_STATE_LAYOUT, strlen(MODEL_STATE_LAYOUT));
    memcpy(out + 8 + TOKEN_FIELD + LAYOUT_FIELD, &payload, 8);
    memcpy(out + STATE_HEADER, &s->data, sizeof(FmuData));
    uint64_t sum = fnv1a(out, STATE_HEADER + sizeof(FmuData));
    memcpy(out + STATE_HEADER + sizeof(FmuData), &sum, 8);
    return FMU_OK;
}

FmuStatus fmu_deserialize_state(FmuInstance *inst, const char *function, unsigned allowed, const unsigned char *in,
                                size_t size, void **state) {
    if (fmu_check_phase(inst, function, allowed) != FMU_OK) return FMU_ERROR;
    if (!in) {
        LOG_ERROR(inst, "%s: serializedState is NULL", function);
        return FMU_ERROR;
    }
    char token[TOKEN_FIELD + 1] = {0}, layout[LAYOUT_FIELD + 1] = {0};
    uint64_t payload = 0, sum = 0;
    if (size >= 8 && memcmp(in, STATE_MAGIC, MAGIC_FAMILY) == 0 && memcmp(in, STATE_MAGIC, 8) != 0) {
        LOG_ERROR(inst, "%s: the state was serialized by an earlier build (format %.2s; this build reads %s)",
                  function, (const char *)in + MAGIC_FAMILY, STATE_MAGIC + MAGIC_FAMILY);
        return FMU_ERROR;
    }
    if (size != SERIALIZED_SIZE || memcmp(in, STATE_MAGIC, 8) != 0) {
        LOG_ERROR(inst, "%s: not a serialized %s state (%zu bytes)", function, MODEL_IDENTIFIER, size);
        return FMU_ERROR;
    }
    memcpy(token, in + 8, TOKEN_FIELD);
    memcpy(layout, in + 8 + TOKEN_FIELD, LAYOUT_FIELD);
    memcpy(&payload, in + 8 + TOKEN_FIELD + LAYOUT_FIELD, 8);
    memcpy(&sum, in + STATE_HEADER + sizeof(FmuData), 8);
    if (strcmp(token, MODEL_TOKEN) != 0 || payload != sizeof(FmuData)) {
        LOG_ERROR(inst, "%s: the state belongs to another model or build (token %.40s)", function, token);
        return FMU_ERROR;
    }
    if (sum != fnv1a(in, STATE_HEADER + sizeof(FmuData))) {
        LOG_ERROR(inst, "%s: the serialized state is corrupted (checksum mismatch)", function);
        return FMU_ERROR;
    }
    if (strcmp(layout, MODEL_STATE_LAYOUT) != 0) {
        LOG_ERROR(inst, "%s: the state was serialized by another build of %s, whose state data is laid out "
                  "differently (layout %.16s, this build's %s)", function, MODEL_IDENTIFIER, layout,
                  MODEL_STATE_LAYOUT);
        return FMU_ERROR;
    }
    FmuData data;
    memcpy(&data, in + STATE_HEADER, sizeof data);
    if (!(data.phase & FMU_ANY_PHASE) || (data.phase & (data.phase - 1))) {
        LOG_ERROR(inst, "%s: the serialized state is corrupted (phase %d)", function, (int)data.phase);
        return FMU_ERROR;
    }
    if (check_state_phase(inst, function, data.phase) != FMU_OK) return FMU_ERROR;
    for (size_t i = 0; i < N_VARIABLES; i++) {
        int finite = isfinite(data.values[i]) && isfinite(data.time);
        for (size_t k = 0; k < FMU_DERIVATIVE_SLOTS; k++) finite = finite && isfinite(data.input_derivatives[i][k]);
        if (!finite) {
            LOG_ERROR(inst, "%s: the serialized state is corrupted (%s is not finite)", function, FMU_VARIABLES[i].name);
            return FMU_ERROR;
        }
        /* only what fmu_set_input_derivatives accepts: the next step would apply anything else */
        const FmuVariable *var = &FMU_VARIABLES[i];
        int takes = core_is_independent((unsigned)i) || var->causality != FMU_INPUT ? 0 : var->max_derivative_order;
        for (size_t k = (size_t)takes; k < FMU_DERIVATIVE_SLOTS; k++)
            if (data.input_derivatives[i][k] != 0.0) {
                if (takes > 0)
                    LOG_ERROR(inst, "%s: the serialized state is corrupted (it holds a derivative of order %zu of %s, "
                              "which takes them up to order %d)", function, k + 1, var->name, takes);
                else
                    LOG_ERROR(inst, "%s: the serialized state is corrupted (it holds a derivative of %s, which takes "
                              "none)", function, var->name);
                return FMU_ERROR;
            }
    }
    return store_state(inst, function, state, &data);
}
