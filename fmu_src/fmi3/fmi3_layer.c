/* The FMI 3.0 API of this project's FMUs: every function of fmi3Functions.h as a thin wrapper
 * around the version-independent core (common/fmu_core.h), which holds the checks, the state
 * machine, the FMU state and the calls into the model, exactly as for FMI 2.0.
 *
 * Each wrapper passes its name (for messages) and the phases the FMI 3.0 state machines
 * (sections 2.3, 3.2 and 4.2) allow it in, its row of the MASK_ table below (CALL,
 * common/fmu_layer.h). Supported: Co-Simulation (without Event Mode,
 * intermediate update or early return) for every model; Model Exchange for models with
 * continuous states; Float64 (the table's Reals), Int32 (its Integers), Int64 (its enumerations) and Boolean variables;
 * FMU state get / set / serialize; directional and adjoint derivatives where the model provides
 * them. Every other function exists, as FMI 3.0 requires (section 2.5), and returns fmi3Error
 * with a message, as do the type-specific getters and setters for any value reference (this
 * project's models have no such variables).
 *
 * Differences to the FMI 2.0 layer that FMI 3.0 itself makes: getters may also be called in
 * Instantiated (they return the start values); memory comes from calloc/free (FMI 3.0 has no
 * memory callbacks); the independent variable `time` (value reference FMU_INDEPENDENT_VR) can be
 * read; log messages have no instance name, and a '#' in them is written "##" (section 2.3.1).
 * As in FMI 2.0, errors and warnings are always logged, OK-status messages only when logging
 * is on; getting after setting in Step Mode is accepted (outputs with direct feedthrough are
 * computed from the inputs set), which FMI 3.0 allows but does not require of an FMU.
 */
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#define FMU_LAYER_STATUS fmi3Status
#include "fmu_layer.h"

/* --- the FMI 3.0 state machines: the phases each function may be called in ----------------
 * Sections 2.3 (common), 3.2 (Model Exchange) and 4.2 (Co-Simulation); FMI 3.0 calls this
 * layer's ERR Terminated too. The functions without a row: fmi3SetDebugLogging, fmi3Reset and
 * fmi3FreeInstance are allowed in every state of an instance; the functions of features the
 * FMU does not provide (Configuration Mode, Event Mode and fmi3EnterStepMode in co-simulation,
 * output derivatives, variable dependencies, fmi3EvaluateDiscreteStates, Scheduled Execution)
 * are refused in every state. */
#define READABLE (INST | INIT | STEP | EVENT | CONT | TERM | ERR)
#define WRITABLE (INST | INIT | STEP | EVENT | CONT)
#define EVALUATED (INIT | EVENT | CONT | TERM | ERR) /* where the Model Exchange equations can be inquired */

#define MASK_fmi3EnterInitializationMode           INST
#define MASK_fmi3ExitInitializationMode            INIT
#define MASK_fmi3EnterEventMode                    CONT
#define MASK_fmi3Terminate                         (STEP | EVENT | CONT)
#define MASK_fmi3GetFloat64                        READABLE
#define MASK_fmi3SetFloat64                        WRITABLE
#define MASK_fmi3GetInt32                          READABLE
#define MASK_fmi3SetInt32                          WRITABLE
#define MASK_fmi3GetBoolean                        READABLE
#define MASK_fmi3SetBoolean                        WRITABLE
/* the value types no model here has: any reference is refused (fmu_no_such_type) */
#define MASK_fmi3GetFloat32                        READABLE
#define MASK_fmi3SetFloat32                        WRITABLE
#define MASK_fmi3GetInt8                           READABLE
#define MASK_fmi3SetInt8                           WRITABLE
#define MASK_fmi3GetUInt8                          READABLE
#define MASK_fmi3SetUInt8                          WRITABLE
#define MASK_fmi3GetInt16                          READABLE
#define MASK_fmi3SetInt16                          WRITABLE
#define MASK_fmi3GetUInt16                         READABLE
#define MASK_fmi3SetUInt16                         WRITABLE
#define MASK_fmi3GetUInt32                         READABLE
#define MASK_fmi3SetUInt32                         WRITABLE
#define MASK_fmi3GetInt64                          READABLE
#define MASK_fmi3SetInt64                          WRITABLE
#define MASK_fmi3GetUInt64                         READABLE
#define MASK_fmi3SetUInt64                         WRITABLE
#define MASK_fmi3GetString                         READABLE
#define MASK_fmi3SetString                         WRITABLE
#define MASK_fmi3GetBinary                         READABLE
#define MASK_fmi3SetBinary                         WRITABLE
#define MASK_fmi3GetClock                          ANY
#define MASK_fmi3SetClock                          ANY
#define MASK_fmi3GetIntervalDecimal                ANY
#define MASK_fmi3GetIntervalFraction               ANY
#define MASK_fmi3GetShiftDecimal                   ANY
#define MASK_fmi3GetShiftFraction                  ANY
#define MASK_fmi3SetIntervalDecimal                ANY
#define MASK_fmi3SetIntervalFraction               ANY
#define MASK_fmi3SetShiftDecimal                   ANY
#define MASK_fmi3SetShiftFraction                  ANY
/* FMU state, partial derivatives */
#define MASK_fmi3GetFMUState                       ANY
#define MASK_fmi3SetFMUState                       ANY
#define MASK_fmi3FreeFMUState                      ANY
#define MASK_fmi3SerializedFMUStateSize            ANY
#define MASK_fmi3SerializeFMUState                 ANY
#define MASK_fmi3DeserializeFMUState               ANY
#define MASK_fmi3GetDirectionalDerivative          (INIT | STEP | EVENT | CONT | TERM | ERR)
#define MASK_fmi3GetAdjointDerivative              (INIT | STEP | EVENT | CONT | TERM | ERR)
/* Model Exchange */
#define MASK_fmi3UpdateDiscreteStates              EVENT
#define MASK_fmi3EnterContinuousTimeMode           EVENT
#define MASK_fmi3CompletedIntegratorStep           CONT
#define MASK_fmi3SetTime                           (EVENT | CONT)
#define MASK_fmi3SetContinuousStates               CONT
#define MASK_fmi3GetContinuousStateDerivatives     EVALUATED
#define MASK_fmi3GetEventIndicators                EVALUATED
#define MASK_fmi3GetContinuousStates               EVALUATED
#define MASK_fmi3GetNominalsOfContinuousStates     (INST | EVALUATED)
#define MASK_fmi3GetNumberOfEventIndicators        ANY
#define MASK_fmi3GetNumberOfContinuousStates       ANY
/* co-simulation */
#define MASK_fmi3DoStep                            STEP

static const FmuNames NAMES = {"StepMode", "fmi3ExitInitializationMode", "instantiationToken",
                               {"Float64", "Int32", "Boolean", "Enumeration"}, 0};

/* Passes a message to the host's logMessage; '#' introduces a value reference in FMI 3.0
 * messages, so a literal one is doubled. */
static void emit(const FmuInstance *inst, FmuStatus status, const char *category, const char *message) {
    char text[2048];
    size_t k = 0;
    for (const char *p = message; *p && k + 2 < sizeof text; p++) {
        if (*p == '#') text[k++] = '#';
        text[k++] = *p;
    }
    text[k] = '\0';
    fmi3LogMessageCallback log = (fmi3LogMessageCallback)inst->host.logger;
    log(inst->host.environment, (fmi3Status)status, category, text);
}

static void *allocate(size_t n, size_t size) { return calloc(n, size); }

static fmi3Instance instantiate(const char *function, fmi3String instanceName, fmi3String token,
                                FmuInterface interface, fmi3Boolean loggingOn, fmi3InstanceEnvironment env,
                                fmi3LogMessageCallback logMessage) {
    FmuInstantiation args = {function, instanceName, token, interface, loggingOn,
                             {allocate, free, emit, (FmuHostFunction)logMessage, env}, &NAMES};
    return fmu_instantiate(&args);
}

/* A failure before an instance exists: told through the host's logger if it gave one. */
static fmi3Instance refuse_instantiation(fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage,
                                         const char *message) {
    if (logMessage) logMessage(env, fmi3Error, "logStatusError", message);
    return NULL;
}

/* --- inquiry, logging, creation and destruction ------------------------------------------ */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_set_debug_logging(inst, "fmi3SetDebugLogging", loggingOn, nCategories, categories);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)resourcePath, (void)visible; /* the models need no resources */
    return instantiate("fmi3InstantiateModelExchange", instanceName, instantiationToken, FMU_MODEL_EXCHANGE,
                       loggingOn, instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath, (void)visible, (void)requiredIntermediateVariables, (void)intermediateUpdate;
    (void)earlyReturnAllowed; /* allowed or not, the FMU never returns early */
    if (eventModeUsed)
        return refuse_instantiation(instanceEnvironment, logMessage,
                                    "fmi3InstantiateCoSimulation: eventModeUsed = true, but the FMU has no Event Mode "
                                    "in co-simulation (hasEventMode = false)");
    if (nRequiredIntermediateVariables > 0)
        return refuse_instantiation(instanceEnvironment, logMessage,
                                    "fmi3InstantiateCoSimulation: no variable has intermediateUpdate = true "
                                    "(nRequiredIntermediateVariables must be 0)");
    return instantiate("fmi3InstantiateCoSimulation", instanceName, instantiationToken, FMU_CO_SIMULATION, loggingOn,
                       instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    return refuse_instantiation(instanceEnvironment, logMessage,
                                "fmi3InstantiateScheduledExecution: " MODEL_IDENTIFIER
                                " has no Scheduled Execution interface");
}

void fmi3FreeInstance(fmi3Instance instance) { fmu_free_instance((FmuInstance *)instance); }

/* --- initialization, termination, reset -------------------------------------------------- */

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    REQUIRE_INSTANCE(instance);
    FmuExperiment e = {toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime};
    return (fmi3Status)fmu_enter_initialization_mode(inst, CALL(fmi3EnterInitializationMode), &e);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_exit_initialization_mode(inst, CALL(fmi3ExitInitializationMode));
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    REQUIRE_INSTANCE(instance);
    if (!fmu_is_model_exchange(inst))
        return (fmi3Status)fmu_not_provided(inst, "fmi3EnterEventMode",
                                            "the FMU has no Event Mode in co-simulation (hasEventMode = false)");
    return (fmi3Status)fmu_enter_event_mode(inst, CALL(fmi3EnterEventMode));
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_terminate(inst, CALL(fmi3Terminate));
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_reset(inst, "fmi3Reset");
}

/* --- getters and setters ----------------------------------------------------------------- */

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Float64 values[], size_t nValues) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_get_values(inst, CALL(fmi3GetFloat64), FMU_REAL, FMU_C_DOUBLE, valueReferences,
                                      nValueReferences, values, nValues);
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Int32 values[], size_t nValues) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_get_values(inst, CALL(fmi3GetInt32), FMU_INTEGER, FMU_C_INT32, valueReferences,
                                      nValueReferences, values, nValues);
}

/* Int64: this project's enumerations (FMI 3.0 sets an Enumeration variable with fmi3SetInt64) */
fmi3Status fmi3GetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Int64 values[], size_t nValues) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_get_values(inst, CALL(fmi3GetInt64), FMU_ENUMERATION, FMU_C_INT64, valueReferences,
                                      nValueReferences, values, nValues);
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Boolean values[], size_t nValues) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_get_values(inst, CALL(fmi3GetBoolean), FMU_BOOLEAN, FMU_C_BOOL, valueReferences,
                                      nValueReferences, values, nValues);
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Float64 values[], size_t nValues) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_set_values(inst, CALL(fmi3SetFloat64), FMU_REAL, FMU_C_DOUBLE, valueReferences,
                                      nValueReferences, values, nValues);
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Int32 values[], size_t nValues) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_set_values(inst, CALL(fmi3SetInt32), FMU_INTEGER, FMU_C_INT32, valueReferences,
                                      nValueReferences, values, nValues);
}

fmi3Status fmi3SetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Int64 values[], size_t nValues) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_set_values(inst, CALL(fmi3SetInt64), FMU_ENUMERATION, FMU_C_INT64, valueReferences,
                                      nValueReferences, values, nValues);
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Boolean values[], size_t nValues) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_set_values(inst, CALL(fmi3SetBoolean), FMU_BOOLEAN, FMU_C_BOOL, valueReferences,
                                      nValueReferences, values, nValues);
}

/* The value types no model here has: nothing to get or set, any reference is refused. */
#define NO_SUCH_GETTER(Type, CType)                                                                                  \
    fmi3Status fmi3Get##Type(fmi3Instance instance, const fmi3ValueReference valueReferences[],                     \
                             size_t nValueReferences, CType values[], size_t nValues) {                             \
        REQUIRE_INSTANCE(instance);                                                                                  \
        (void)nValues;                                                                                               \
        return (fmi3Status)fmu_no_such_type(inst, CALL(fmi3Get##Type), #Type, valueReferences, nValueReferences, \
                                            values);                                                                 \
    }
#define NO_SUCH_SETTER(Type, CType)                                                                                  \
    fmi3Status fmi3Set##Type(fmi3Instance instance, const fmi3ValueReference valueReferences[],                     \
                             size_t nValueReferences, const CType values[], size_t nValues) {                       \
        REQUIRE_INSTANCE(instance);                                                                                  \
        (void)nValues;                                                                                               \
        return (fmi3Status)fmu_no_such_type(inst, CALL(fmi3Set##Type), #Type, valueReferences, nValueReferences, \
                                            values);                                                                 \
    }
#define NO_SUCH_TYPE(Type, CType) NO_SUCH_GETTER(Type, CType) NO_SUCH_SETTER(Type, CType)

NO_SUCH_TYPE(Float32, fmi3Float32)
NO_SUCH_TYPE(Int8, fmi3Int8)
NO_SUCH_TYPE(UInt8, fmi3UInt8)
NO_SUCH_TYPE(Int16, fmi3Int16)
NO_SUCH_TYPE(UInt16, fmi3UInt16)
NO_SUCH_TYPE(UInt32, fmi3UInt32)
NO_SUCH_TYPE(UInt64, fmi3UInt64)
NO_SUCH_TYPE(String, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    REQUIRE_INSTANCE(instance);
    (void)valueSizes, (void)nValues;
    return (fmi3Status)fmu_no_such_type(inst, CALL(fmi3GetBinary), "Binary", valueReferences, nValueReferences,
                                        values);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    REQUIRE_INSTANCE(instance);
    (void)valueSizes, (void)nValues;
    return (fmi3Status)fmu_no_such_type(inst, CALL(fmi3SetBinary), "Binary", valueReferences, nValueReferences,
                                        values);
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Clock values[]) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_no_such_type(inst, CALL(fmi3GetClock), "Clock", valueReferences, nValueReferences, values);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Clock values[]) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_no_such_type(inst, CALL(fmi3SetClock), "Clock", valueReferences, nValueReferences, values);
}

/* --- variable dependencies ------------------------------------------------------------------ */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    REQUIRE_INSTANCE(instance);
    (void)valueReference, (void)nDependencies;
    return (fmi3Status)fmu_not_provided(inst, "fmi3GetNumberOfVariableDependencies",
                                        "not provided (providesPerElementDependencies = false; see <ModelStructure>)");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    REQUIRE_INSTANCE(instance);
    (void)dependent, (void)elementIndicesOfDependent, (void)independents, (void)elementIndicesOfIndependents;
    (void)dependencyKinds, (void)nDependencies;
    return (fmi3Status)fmu_not_provided(inst, "fmi3GetVariableDependencies",
                                        "not provided (providesPerElementDependencies = false; see <ModelStructure>)");
}

/* --- FMU state ------------------------------------------------------------------------------ */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_get_state(inst, CALL(fmi3GetFMUState), FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_set_state(inst, CALL(fmi3SetFMUState), FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_free_state(inst, CALL(fmi3FreeFMUState), FMUState);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_serialized_state_size(inst, CALL(fmi3SerializedFMUStateSize), FMUState, size);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_serialize_state(inst, CALL(fmi3SerializeFMUState), FMUState, serializedState, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_deserialize_state(inst, CALL(fmi3DeserializeFMUState), serializedState, size, FMUState);
}

/* --- partial derivatives ------------------------------------------------------------------ */

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_partial_derivatives(inst, CALL(fmi3GetDirectionalDerivative), 0, 1, unknowns,
                                               nUnknowns, knowns, nKnowns, seed, nSeed, sensitivity, nSensitivity);
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_partial_derivatives(inst, CALL(fmi3GetAdjointDerivative), 1, 1, unknowns,
                                               nUnknowns, knowns, nKnowns, seed, nSeed, sensitivity, nSensitivity);
}

/* --- configuration, clocks, discrete states ------------------------------------------------ */

#define NO_STRUCTURAL_PARAMETERS "the model has no structural parameters (no Configuration Mode)"

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_not_provided(inst, "fmi3EnterConfigurationMode", NO_STRUCTURAL_PARAMETERS);
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_not_provided(inst, "fmi3ExitConfigurationMode", NO_STRUCTURAL_PARAMETERS);
}

/* The clock functions: the models have no clocks, so every reference is unknown. */
#define NO_CLOCKS(function, ...)                                                                             \
    fmi3Status function(fmi3Instance instance, const fmi3ValueReference valueReferences[],                  \
                        size_t nValueReferences, __VA_ARGS__) {                                              \
        REQUIRE_INSTANCE(instance);                                                                          \
        return (fmi3Status)fmu_no_such_type(inst, CALL(function), "Clock", valueReferences, nValueReferences, \
                                            valueReferences);                                                \
    }

#if defined(__GNUC__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif
NO_CLOCKS(fmi3GetIntervalDecimal, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
NO_CLOCKS(fmi3GetIntervalFraction, fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
NO_CLOCKS(fmi3GetShiftDecimal, fmi3Float64 shifts[])
NO_CLOCKS(fmi3GetShiftFraction, fmi3UInt64 counters[], fmi3UInt64 resolutions[])
NO_CLOCKS(fmi3SetIntervalDecimal, const fmi3Float64 intervals[])
NO_CLOCKS(fmi3SetIntervalFraction, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
NO_CLOCKS(fmi3SetShiftDecimal, const fmi3Float64 shifts[])
NO_CLOCKS(fmi3SetShiftFraction, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
#if defined(__GNUC__)
#pragma GCC diagnostic pop
#endif

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_not_provided(inst, "fmi3EvaluateDiscreteStates",
                                        "not provided (providesEvaluateDiscreteStates = false)");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    REQUIRE_INSTANCE(instance);
    const char *function = "fmi3UpdateDiscreteStates";
    if (!fmu_is_model_exchange(inst))
        return (fmi3Status)fmu_not_provided(inst, function,
                                            "the FMU has no Event Mode in co-simulation (hasEventMode = false)");
    int complete = discreteStatesNeedUpdate && terminateSimulation && nominalsOfContinuousStatesChanged &&
                   valuesOfContinuousStatesChanged && nextEventTimeDefined && nextEventTime;
    FmuEventInfo info;
    FmuStatus status = fmu_update_discrete_states(inst, CALL(fmi3UpdateDiscreteStates), complete ? &info : NULL);
    if (status == FMU_OK) {
        *discreteStatesNeedUpdate = info.discrete_states_need_update;
        *terminateSimulation = info.terminate;
        *nominalsOfContinuousStatesChanged = info.nominals_changed;
        *valuesOfContinuousStatesChanged = info.values_changed;
        *nextEventTimeDefined = info.next_event_time_defined;
        *nextEventTime = info.next_event_time;
    }
    return (fmi3Status)status;
}

/* --- Model Exchange ------------------------------------------------------------------------ */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_enter_continuous_time_mode(inst, CALL(fmi3EnterContinuousTimeMode));
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    REQUIRE_INSTANCE(instance);
    (void)noSetFMUStatePriorToCurrentPoint;
    int enter = 0, terminate = 0;
    FmuStatus status = fmu_completed_integrator_step(inst, CALL(fmi3CompletedIntegratorStep),
                                                     enterEventMode ? &enter : NULL,
                                                     terminateSimulation ? &terminate : NULL);
    if (status == FMU_OK) {
        *enterEventMode = enter != 0;
        *terminateSimulation = terminate != 0;
    }
    return (fmi3Status)status;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_set_time(inst, CALL(fmi3SetTime), time);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_set_continuous_states(inst, CALL(fmi3SetContinuousStates), continuousStates,
                                                 nContinuousStates);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_get_derivatives(inst, CALL(fmi3GetContinuousStateDerivatives), derivatives,
                                           nContinuousStates);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_get_event_indicators(inst, CALL(fmi3GetEventIndicators), eventIndicators,
                                                nEventIndicators);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_get_continuous_states(inst, CALL(fmi3GetContinuousStates), continuousStates,
                                                 nContinuousStates);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_get_nominals(inst, CALL(fmi3GetNominalsOfContinuousStates), nominals,
                                        nContinuousStates);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_number_of(inst, CALL(fmi3GetNumberOfEventIndicators), nEventIndicators, N_EVENT_INDICATORS);
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_number_of(inst, CALL(fmi3GetNumberOfContinuousStates), nContinuousStates,
                                     (size_t)N_CONTINUOUS_STATES);
}

/* --- co-simulation ------------------------------------------------------------------------- */

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    REQUIRE_INSTANCE(instance);
    return (fmi3Status)fmu_not_provided(inst, "fmi3EnterStepMode",
                                        "the FMU has no Event Mode in co-simulation (hasEventMode = false): "
                                        "fmi3ExitInitializationMode leads to Step Mode");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    REQUIRE_INSTANCE(instance);
    (void)valueReferences, (void)nValueReferences, (void)orders, (void)values, (void)nValues;
    return (fmi3Status)fmu_not_provided(inst, "fmi3GetOutputDerivatives", "not provided (maxOutputDerivativeOrder = 0)");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    REQUIRE_INSTANCE(instance);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime)
        return (fmi3Status)fmu_not_provided(inst, "fmi3DoStep",
                                            "eventHandlingNeeded, terminateSimulation, earlyReturn or "
                                            "lastSuccessfulTime is NULL");
    FmuStatus status = fmu_do_step(inst, CALL(fmi3DoStep), currentCommunicationPoint, communicationStepSize);
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = fmu_time(inst); /* t + h after a step, the current time after a refused or failed one */
    return (fmi3Status)status;
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    REQUIRE_INSTANCE(instance);
    (void)clockReference, (void)activationTime;
    return (fmi3Status)fmu_not_provided(inst, "fmi3ActivateModelPartition",
                                        "the FMU has no Scheduled Execution interface");
}
