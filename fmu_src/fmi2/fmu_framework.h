/* The shared FMI 2.0 co-simulation layer of this project.
 *
 * It implements every fmi2* entry point, the state machine, argument checks, logging and the
 * FMU state; a model supplies only
 *   - model.toml        its variable table (variables.h / variables.c are generated from it),
 *   - model.h           `typedef struct {...} ModelState;`: plain data, no pointers, so that the
 *                       FMU state can be copied and serialized byte for byte,
 *   - model.c           the four callbacks declared at the end of this file.
 * Every variable lives in `inst->data.values[vr]` (Integers and Booleans as exact doubles), so
 * value references index one array and the whole FMU state is one struct.
 */
#ifndef FMU_FRAMEWORK_H
#define FMU_FRAMEWORK_H

#include <stddef.h>
#include <stdint.h>
#include "fmi2Functions.h"
#include "variables.h"
#include "model.h"

typedef enum { FMU_REAL, FMU_INTEGER, FMU_BOOLEAN } FmuType;
typedef enum { FMU_PARAMETER, FMU_CALCULATED_PARAMETER, FMU_INPUT, FMU_OUTPUT, FMU_LOCAL } FmuCausality;
typedef enum { FMU_CONSTANT, FMU_FIXED, FMU_TUNABLE, FMU_DISCRETE, FMU_CONTINUOUS } FmuVariability;

/* One row of the generated variable table (variables.c). */
typedef struct {
    const char *name;
    FmuType type;
    FmuCausality causality;
    FmuVariability variability;
    double start, min, max;
} FmuVariable;

extern const FmuVariable FMU_VARIABLES[N_VARIABLES];

/* The states of the FMI 2.0 co-simulation state machine (section 4.2.4). */
typedef enum {
    PHASE_INSTANTIATED = 1,
    PHASE_INITIALIZATION_MODE = 2,
    PHASE_STEP_COMPLETE = 4,
    PHASE_TERMINATED = 8,
    PHASE_ERROR = 16
} FmuPhase;

/* Everything that an FMU state snapshot holds. */
typedef struct {
    FmuPhase phase;
    double time;
    double values[N_VARIABLES];
    ModelState model;
} FmuData;

/* An FMU state handed to the host by fmi2GetFMUstate / fmi2DeSerializeFMUstate. The tag tells
 * a state of this model from anything else the host may pass; the owning instance keeps a
 * list of its states so that fmi2FreeInstance frees those the host never freed. */
typedef struct FmuStoredState {
    uint64_t tag;
    struct FmuInstance *owner;
    struct FmuStoredState *prev, *next;
    FmuData data;
} FmuStoredState;

typedef struct FmuInstance {
    char *name;                               /* own copy: the host may free its string */
    fmi2CallbackFunctions callbacks;          /* own copy of the host's struct */
    fmi2Boolean logging_on, logging_on_at_instantiation;
    unsigned log_categories;                  /* bit set of LOG_* below */
    fmi2Boolean stop_time_defined;
    double stop_time;
    int outputs_stale;                        /* inputs or state changed since outputs were computed */
    FmuStoredState *states;                   /* FMU states not yet freed */
    FmuData data;
} FmuInstance;

enum { LOG_EVENTS = 1, LOG_STATUS_WARNING = 2, LOG_STATUS_ERROR = 4, LOG_ALL = 8 };

/* Value of a variable by name: V(M) is inst->data.values[VR_M]. */
#define V(name) (inst->data.values[VR_##name])

/* Logs through the host's logger. Warnings and errors always reach the host; OK-status
 * messages only when debug logging is on for their category. */
#if defined(__MINGW32__)
#define FMU_PRINTF_FORMAT __attribute__((format(gnu_printf, 4, 5)))  /* mingw: C99 printf, see the .c */
#elif defined(__GNUC__)
#define FMU_PRINTF_FORMAT __attribute__((format(printf, 4, 5)))
#else
#define FMU_PRINTF_FORMAT
#endif
void fmu_log(const FmuInstance *inst, fmi2Status status, const char *category, const char *fmt, ...) FMU_PRINTF_FORMAT;

/* For model_check_parameters: unless cond holds, log the message as the reason why
 * fmi2ExitInitializationMode fails and return fmi2Error. */
#define FMU_REQUIRE_PARAMETERS(cond, ...)                                                           \
    do {                                                                                            \
        if (!(cond)) {                                                                              \
            fmu_log(inst, fmi2Error, "logStatusError", "fmi2ExitInitializationMode: " __VA_ARGS__); \
            return fmi2Error;                                                                       \
        }                                                                                           \
    } while (0)

/* Relative tolerance used when comparing communication points and step sizes. */
#define FMU_TIME_RTOL 1e-9

/* The most samples a sampled model performs in one fmi2DoStep, so that no call runs for long. */
#define FMU_MAX_SAMPLES_PER_STEP 1000000L

/* For sampled models: the number of samples of period Ts in a communication step h; logs and
 * returns fmi2Error unless h is a positive integer multiple of Ts (within FMU_TIME_RTOL) and
 * at most FMU_MAX_SAMPLES_PER_STEP samples. */
fmi2Status fmu_samples_in_step(const FmuInstance *inst, double h, double Ts, long *n);

/* --- supplied by each model (model.c) --------------------------------------------------- */

/* Checks the parameter values as a whole (ranges of single values are checked by the layer
 * from the table); logs and returns fmi2Error on a non-physical combination. */
fmi2Status model_check_parameters(FmuInstance *inst);

/* Sets the model state and the calculated parameters from the parameters (parameters are valid). */
fmi2Status model_initialize(FmuInstance *inst);

/* Computes outputs and locals from the state and the current inputs. */
void model_update_outputs(FmuInstance *inst);

/* Advances the state from t to t + h with the inputs held; the layer has checked t and h > 0. */
fmi2Status model_do_step(FmuInstance *inst, double t, double h);

#endif
