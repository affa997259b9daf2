/* The FMI 2.0 API of this project's FMUs: every fmi2* entry point as a thin wrapper around the
 * version-independent core (common/fmu_core.h), which holds the checks, the state machine,
 * the FMU state and the calls into the model.
 *
 * Each wrapper passes its name (for messages) and the phases the FMI 2.0 state tables allow it
 * in, its row of the MASK_ table below (CALL, common/fmu_layer.h): the co-simulation table
 * (section 4.2.4) and, for models with continuous states, the Model Exchange table (section
 * 3.2.3). One binary serves both interfaces; the core refuses a
 * function of one interface on an instance of the other. The Model Exchange functions exist
 * only in binaries of models that have continuous states (N_CONTINUOUS_STATES > 0).
 */
#include <string.h>

#include "fmi2Functions.h"
#define FMU_LAYER_STATUS fmi2Status
#include "fmu_layer.h"

/* --- the FMI 2.0 state tables: the phases each function may be called in -------------------
 * Co-simulation: section 4.2.4 (instantiated, initializationMode, stepComplete, terminated,
 * error); Model Exchange: section 3.2.3 (besides those: eventMode, continuousTimeMode). The
 * functions without a row: fmi2SetDebugLogging, fmi2Reset and fmi2FreeInstance are allowed in
 * every state of an instance; fmi2GetRealOutputDerivatives and fmi2CancelStep are refused in
 * every state (not provided). */
#define READABLE (INIT | STEP | TERM | ERR | EVENT | CONT)
#define WRITABLE (INST | INIT | STEP | EVENT | CONT)
#define EVALUATED (INIT | EVENT | CONT | TERM | ERR) /* where the Model Exchange equations can be inquired */

#define MASK_fmi2SetupExperiment               INST
#define MASK_fmi2EnterInitializationMode       INST
#define MASK_fmi2ExitInitializationMode        INIT
#define MASK_fmi2Terminate                     (STEP | EVENT | CONT)
#define MASK_fmi2GetReal                       READABLE
#define MASK_fmi2GetInteger                    READABLE
#define MASK_fmi2GetBoolean                    READABLE
#define MASK_fmi2GetString                     READABLE
#define MASK_fmi2SetReal                       WRITABLE
#define MASK_fmi2SetInteger                    WRITABLE
#define MASK_fmi2SetBoolean                    WRITABLE
#define MASK_fmi2SetString                     WRITABLE
#define MASK_fmi2GetFMUstate                   ANY
#define MASK_fmi2SetFMUstate                   ANY
#define MASK_fmi2FreeFMUstate                  ANY
#define MASK_fmi2SerializedFMUstateSize        ANY
#define MASK_fmi2SerializeFMUstate             ANY
#define MASK_fmi2DeSerializeFMUstate           ANY
#define MASK_fmi2GetDirectionalDerivative      READABLE
/* co-simulation */
#define MASK_fmi2SetRealInputDerivatives       (INST | INIT | STEP)
#define MASK_fmi2DoStep                        STEP
#define MASK_fmi2GetStatus                     (STEP | TERM)
#define MASK_fmi2GetRealStatus                 (STEP | TERM)
#define MASK_fmi2GetIntegerStatus              (STEP | TERM)
#define MASK_fmi2GetBooleanStatus              (STEP | TERM)
#define MASK_fmi2GetStringStatus               (STEP | TERM)
/* Model Exchange */
#define MASK_fmi2EnterEventMode                (EVENT | CONT)
#define MASK_fmi2NewDiscreteStates             EVENT
#define MASK_fmi2EnterContinuousTimeMode       EVENT
#define MASK_fmi2CompletedIntegratorStep       CONT
#define MASK_fmi2SetTime                       CONT
#define MASK_fmi2SetContinuousStates           CONT
#define MASK_fmi2GetDerivatives                EVALUATED
#define MASK_fmi2GetEventIndicators            EVALUATED
#define MASK_fmi2GetContinuousStates           EVALUATED
#define MASK_fmi2GetNominalsOfContinuousStates (INST | EVALUATED)

static const FmuNames NAMES = {"StepComplete", "fmi2ExitInitializationMode", "GUID",
                               {"Real", "Integer", "Boolean", "Enumeration"}, 1};

static void emit(const FmuInstance *inst, FmuStatus status, const char *category, const char *message) {
    fmi2CallbackLogger logger = (fmi2CallbackLogger)inst->host.logger;
    logger(inst->host.environment, inst->name ? inst->name : "?", (fmi2Status)status, category, message);
}

/* --- inquiry, logging, creation and destruction ------------------------------------------ */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_set_debug_logging(inst, "fmi2SetDebugLogging", loggingOn, nCategories, categories);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)fmuResourceLocation; /* the models need no resources */
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    FmuInstantiation args = {
        "fmi2Instantiate", instanceName, fmuGUID,
        fmuType == fmi2CoSimulation ? FMU_CO_SIMULATION : fmuType == fmi2ModelExchange ? FMU_MODEL_EXCHANGE : (FmuInterface)0,
        loggingOn,
        {functions->allocateMemory, functions->freeMemory, emit, (FmuHostFunction)functions->logger,
         functions->componentEnvironment},
        &NAMES};
    return fmu_instantiate(&args);
}

void fmi2FreeInstance(fmi2Component c) { fmu_free_instance((FmuInstance *)c); }

/* --- initialization, termination, reset -------------------------------------------------- */

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    REQUIRE_INSTANCE(c);
    FmuExperiment e = {toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime};
    return (fmi2Status)fmu_setup_experiment(inst, CALL(fmi2SetupExperiment), &e);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_enter_initialization_mode(inst, CALL(fmi2EnterInitializationMode), NULL);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_exit_initialization_mode(inst, CALL(fmi2ExitInitializationMode));
}

fmi2Status fmi2Terminate(fmi2Component c) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_terminate(inst, CALL(fmi2Terminate));
}

fmi2Status fmi2Reset(fmi2Component c) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_reset(inst, "fmi2Reset");
}

/* --- getters and setters ----------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_get_values(inst, CALL(fmi2GetReal), FMU_REAL, FMU_C_DOUBLE, vr, nvr, value, nvr);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_get_values(inst, CALL(fmi2GetInteger), FMU_INTEGER, FMU_C_INT, vr, nvr, value, nvr);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_get_values(inst, CALL(fmi2GetBoolean), FMU_BOOLEAN, FMU_C_INT, vr, nvr, value, nvr);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_no_such_type(inst, CALL(fmi2GetString), "String", vr, nvr, value);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_set_values(inst, CALL(fmi2SetReal), FMU_REAL, FMU_C_DOUBLE, vr, nvr, value, nvr);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_set_values(inst, CALL(fmi2SetInteger), FMU_INTEGER, FMU_C_INT, vr, nvr, value, nvr);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_set_values(inst, CALL(fmi2SetBoolean), FMU_BOOLEAN, FMU_C_INT, vr, nvr, value, nvr);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_no_such_type(inst, CALL(fmi2SetString), "String", vr, nvr, value);
}

/* --- FMU state ------------------------------------------------------------------------------ */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_get_state(inst, CALL(fmi2GetFMUstate), FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_set_state(inst, CALL(fmi2SetFMUstate), FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_free_state(inst, CALL(fmi2FreeFMUstate), FMUstate);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_serialized_state_size(inst, CALL(fmi2SerializedFMUstateSize), FMUstate, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_serialize_state(inst, CALL(fmi2SerializeFMUstate), FMUstate,
                                           (unsigned char *)serializedState, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_deserialize_state(inst, CALL(fmi2DeSerializeFMUstate),
                                             (const unsigned char *)serializedState, size, FMUstate);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_partial_derivatives(inst, CALL(fmi2GetDirectionalDerivative), 0, 0, vUnknown_ref,
                                               nUnknown, vKnown_ref, nKnown, dvKnown, nKnown, dvUnknown, nUnknown);
}

/* --- co-simulation ------------------------------------------------------------------------- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_set_input_derivatives(inst, CALL(fmi2SetRealInputDerivatives), vr, nvr,
                                                 order, value);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    REQUIRE_INSTANCE(c);
    (void)vr, (void)nvr, (void)order, (void)value;
    return (fmi2Status)fmu_not_provided(inst, "fmi2GetRealOutputDerivatives", "not provided (maxOutputDerivativeOrder=0)");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    REQUIRE_INSTANCE(c);
    (void)noSetFMUStatePriorToCurrentPoint;
    return (fmi2Status)fmu_do_step(inst, CALL(fmi2DoStep), currentCommunicationPoint, communicationStepSize);
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_not_provided(inst, "fmi2CancelStep", "steps are synchronous, there is no step to cancel");
}

/* Status inquiries: only the last successful time and "terminated" are meaningful here. */
static fmi2Status status_inquiry(FmuInstance *inst, const char *function, unsigned allowed, int kind_ok,
                                 const void *value) {
    if (fmu_cs_check(inst, function, allowed) != FMU_OK) return fmi2Error;
    if (!value) {
        fmu_log(inst, FMU_ERROR, "logStatusError", "%s: value is NULL", function);
        return fmi2Error;
    }
    if (!kind_ok) {
        fmu_log(inst, FMU_DISCARD, "logStatusError", "%s: this status kind is not available (steps are synchronous)", function);
        return fmi2Discard;
    }
    return fmi2OK;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    REQUIRE_INSTANCE(c);
    (void)s;
    return status_inquiry(inst, CALL(fmi2GetStatus), 0, value);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    REQUIRE_INSTANCE(c);
    fmi2Status status = status_inquiry(inst, CALL(fmi2GetRealStatus), s == fmi2LastSuccessfulTime, value);
    if (status == fmi2OK) *value = fmu_time(inst);
    return status;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    REQUIRE_INSTANCE(c);
    (void)s;
    return status_inquiry(inst, CALL(fmi2GetIntegerStatus), 0, value);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    REQUIRE_INSTANCE(c);
    fmi2Status status = status_inquiry(inst, CALL(fmi2GetBooleanStatus), s == fmi2Terminated, value);
    if (status == fmi2OK) *value = fmi2False; /* the FMU never asks to end the simulation */
    return status;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    REQUIRE_INSTANCE(c);
    (void)s;
    return status_inquiry(inst, CALL(fmi2GetStringStatus), 0, value);
}

/* --- Model Exchange ------------------------------------------------------------------------ */

#if N_CONTINUOUS_STATES > 0
fmi2Status fmi2EnterEventMode(fmi2Component c) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_enter_event_mode(inst, CALL(fmi2EnterEventMode));
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    REQUIRE_INSTANCE(c);
    FmuEventInfo info;
    if (!eventInfo) return (fmi2Status)fmu_update_discrete_states(inst, CALL(fmi2NewDiscreteStates), NULL);
    FmuStatus status = fmu_update_discrete_states(inst, CALL(fmi2NewDiscreteStates), &info);
    if (status == FMU_OK) {
        eventInfo->newDiscreteStatesNeeded = info.discrete_states_need_update;
        eventInfo->terminateSimulation = info.terminate;
        eventInfo->nominalsOfContinuousStatesChanged = info.nominals_changed;
        eventInfo->valuesOfContinuousStatesChanged = info.values_changed;
        eventInfo->nextEventTimeDefined = info.next_event_time_defined;
        eventInfo->nextEventTime = info.next_event_time;
    }
    return (fmi2Status)status;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_enter_continuous_time_mode(inst, CALL(fmi2EnterContinuousTimeMode));
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    REQUIRE_INSTANCE(c);
    (void)noSetFMUStatePriorToCurrentPoint;
    int enter = 0, terminate = 0;
    FmuStatus status = fmu_completed_integrator_step(inst, CALL(fmi2CompletedIntegratorStep),
                                                     enterEventMode ? &enter : NULL, terminateSimulation ? &terminate : NULL);
    if (status == FMU_OK) {
        *enterEventMode = enter ? fmi2True : fmi2False;
        *terminateSimulation = terminate ? fmi2True : fmi2False;
    }
    return (fmi2Status)status;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_set_time(inst, CALL(fmi2SetTime), time);
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_set_continuous_states(inst, CALL(fmi2SetContinuousStates), x, nx);
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_get_derivatives(inst, CALL(fmi2GetDerivatives), derivatives, nx);
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_get_event_indicators(inst, CALL(fmi2GetEventIndicators),
                                                eventIndicators, ni);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_get_continuous_states(inst, CALL(fmi2GetContinuousStates), x, nx);
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    REQUIRE_INSTANCE(c);
    return (fmi2Status)fmu_get_nominals(inst, CALL(fmi2GetNominalsOfContinuousStates),
                                        x_nominal, nx);
}
#endif
