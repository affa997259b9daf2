/* The FMI-version-independent core of this project's FMUs.
 *
 * Everything an FMU does apart from the C signatures of one FMI version lives here: the variable
 * table and its checks, the phases of the state machine and the transitions between them,
 * logging, getting and setting values, the FMU state (copies and serialization), the
 * co-simulation step, the Model Exchange functions and partial derivatives: defined in
 * fmu_core.c (checks, lifecycle, values, the step), fmu_state.c (FMU states) and fmu_me.c (Model
 * Exchange, partial derivatives), which share fmu_core_shared.h. The API layers
 * fmu_src/fmi2/fmi2_layer.c and fmu_src/fmi3/fmi3_layer.c are thin: each entry point converts
 * its arguments and calls one fmu_* function below with its own name (for messages) and the set
 * of phases its version's state table allows it in.
 *
 * A model supplies
 *   - model.toml        its variable table (variables.h / variables.c are generated from it),
 *   - model.h           `typedef struct {...} ModelState;`: plain data, no pointers, so that the
 *                       FMU state can be copied and serialized byte for byte,
 *   - model.c           the callbacks declared at the end of this file, which see no FMI type.
 * Every variable lives in `inst->data.values[vr]` (Integers and Booleans as exact doubles), so
 * value references index one array and the whole FMU state is one struct.
 *
 * Input derivatives (fmi2SetRealInputDerivatives, canInterpolateInputs): an input whose row in
 * the table has max_derivative_order >= 1 accepts its time derivatives of order 1 ..
 * max_derivative_order. They describe the input over the one communication step that starts at
 * the current communication point t_k: u(t) = u_k + sum_n u_k^(n) (t - t_k)^n / n!. The core
 * keeps them in inst->data.input_derivatives (part of the FMU state; DER(name, n) reads them),
 * sets them to 0 whenever the input itself is set and after every successful step, so that a
 * derivative applies to the step after the call only; the model decides how its step uses them.
 * Outputs are always computed with the input value u_k as set. (FMI 3.0 has no such function:
 * its inputs are held over a step.)
 *
 * Tunable parameters may also be set after initialization (between communication steps, in
 * Event Mode); the model's model_check_parameters then judges the new values with the others (a
 * call it refuses changes nothing), and the next step or evaluation uses them.
 *
 * Model Exchange (models whose model.toml declares continuous states, N_CONTINUOUS_STATES > 0):
 * the state vector is the model's own array (model_continuous_states), in the order of the
 * generated FMU_STATE_VRS; the state derivatives are variables of the table (FMU_DERIVATIVE_VRS),
 * computed by model_update_outputs like every other output, and so are the event indicators
 * (FMU_EVENT_INDICATOR_VRS: locals whose sign change marks where the right-hand side switches,
 * so that the host's integrator stops there). The relations behind them follow the state in
 * Initialization and Event Mode and are frozen in Continuous-Time Mode, as entering it left
 * them (model_update_relations, fmu_relations_frozen); there are no other discrete states and
 * no time events.
 */
#ifndef FMU_CORE_H
#define FMU_CORE_H

#include <stddef.h>
#include <stdint.h>
#include "variables.h"
#include "model.h"

/* The status of every call; the values are those of fmi2Status and fmi3Status. */
typedef enum { FMU_OK = 0, FMU_WARNING = 1, FMU_DISCARD = 2, FMU_ERROR = 3, FMU_FATAL = 4 } FmuStatus;

/* FMU_ENUMERATION: a variable of an enumeration type of model.toml (FMI 2.0 reaches it with the
 * Integer functions, FMI 3.0 with the Int64 ones); its values are the items' */
typedef enum { FMU_REAL, FMU_INTEGER, FMU_BOOLEAN, FMU_ENUMERATION } FmuType;
typedef enum { FMU_PARAMETER, FMU_CALCULATED_PARAMETER, FMU_INPUT, FMU_OUTPUT, FMU_LOCAL } FmuCausality;
typedef enum { FMU_CONSTANT, FMU_FIXED, FMU_TUNABLE, FMU_DISCRETE, FMU_CONTINUOUS } FmuVariability;

/* An enumeration type of model.toml: its items (variables.c). */
typedef struct {
    long long value;
    const char *name;
} FmuItem;
typedef struct {
    const char *name;
    int n_items;
    const FmuItem *items;
} FmuEnumeration;

/* One row of the generated variable table (variables.c). */
typedef struct {
    const char *name;
    FmuType type;
    FmuCausality causality;
    FmuVariability variability;
    double start, min, max;
    int max_derivative_order; /* inputs: highest order of input derivatives accepted (0: held, none) */
    const FmuEnumeration *enumeration; /* FMU_ENUMERATION: its type (the values it takes), else NULL */
} FmuVariable;

extern const FmuVariable FMU_VARIABLES[N_VARIABLES];

#if N_CONTINUOUS_STATES > 0
/* Model Exchange: the state variables, their derivatives and nominal values, in state order. */
extern const unsigned FMU_STATE_VRS[N_CONTINUOUS_STATES];
extern const unsigned FMU_DERIVATIVE_VRS[N_CONTINUOUS_STATES];
extern const double FMU_STATE_NOMINALS[N_CONTINUOUS_STATES];
#endif
#if N_EVENT_INDICATORS > 0
extern const unsigned FMU_EVENT_INDICATOR_VRS[N_EVENT_INDICATORS];
#endif

/* The interface an instance was created for. */
typedef enum { FMU_CO_SIMULATION = 1, FMU_MODEL_EXCHANGE = 2 } FmuInterface;

/* The phases of the state machines of FMI 2.0 and 3.0 (co-simulation and Model Exchange). A
 * failure inside the model's computation leads to PHASE_ERROR (FMI 3.0 calls that state
 * Terminated), from which reset, restoring an FMU state and freeing lead out. */
typedef enum {
    PHASE_INSTANTIATED = 1,
    PHASE_INITIALIZATION_MODE = 2,
    PHASE_STEP_COMPLETE = 4,         /* FMI 2.0 stepComplete, FMI 3.0 Step Mode (co-simulation) */
    PHASE_TERMINATED = 8,
    PHASE_ERROR = 16,
    PHASE_EVENT_MODE = 32,           /* Model Exchange */
    PHASE_CONTINUOUS_TIME_MODE = 64  /* Model Exchange */
} FmuPhase;

#define FMU_ANY_PHASE                                                                                  \
    (PHASE_INSTANTIATED | PHASE_INITIALIZATION_MODE | PHASE_STEP_COMPLETE | PHASE_TERMINATED | PHASE_ERROR | \
     PHASE_EVENT_MODE | PHASE_CONTINUOUS_TIME_MODE)
/* after initialization, before termination: where the model runs */
#define FMU_RUNNING (PHASE_STEP_COMPLETE | PHASE_EVENT_MODE | PHASE_CONTINUOUS_TIME_MODE)

/* Room for the derivatives of each variable (MAX_INPUT_DERIVATIVE_ORDER is generated from the
 * table: the highest max_derivative_order of the model's inputs, 0 if none interpolates). */
#define FMU_DERIVATIVE_SLOTS (MAX_INPUT_DERIVATIVE_ORDER > 0 ? MAX_INPUT_DERIVATIVE_ORDER : 1)

/* Everything that an FMU state snapshot holds. */
typedef struct {
    FmuPhase phase;
    double time;
    double values[N_VARIABLES];
    double input_derivatives[N_VARIABLES][FMU_DERIVATIVE_SLOTS]; /* [vr][n - 1]: the n-th derivative */
    ModelState model;
} FmuData;

/* An FMU state handed to the host by the get-state / deserialize functions. The tag tells a
 * state of this model from anything else the host may pass; the owning instance keeps a list
 * of its states so that freeing the instance frees those the host never freed. */
typedef struct FmuStoredState {
    uint64_t tag;
    struct FmuInstance *owner;  /* the instance whose memory it is and whose list holds it */
    struct FmuStoredState *prev, *next;
    FmuData data;
} FmuStoredState;

typedef struct FmuInstance FmuInstance;

/* A function pointer of no particular type: the host's logger as the API layer received it
 * (the layer's `emit` casts it back to its own type). */
typedef void (*FmuHostFunction)(void);

/* What the host gave and how to reach it: memory (zeroed, like calloc) and the logger. */
typedef struct {
    void *(*allocate)(size_t n, size_t size);
    void (*release)(void *p);
    /* the API layer's adapter: passes one finished message to the host's logger */
    void (*emit)(const FmuInstance *inst, FmuStatus status, const char *category, const char *message);
    FmuHostFunction logger;  /* NULL: the host takes no messages */
    void *environment;       /* the host's componentEnvironment / instanceEnvironment */
} FmuHost;

/* How an API layer names things in messages. */
typedef struct {
    const char *step_phase;          /* the name of PHASE_STEP_COMPLETE: "StepComplete" / "StepMode" */
    const char *exit_initialization; /* "fmi2ExitInitializationMode" / "fmi3ExitInitializationMode" */
    const char *token;               /* "GUID" / "instantiationToken" */
    const char *types[4];            /* the names of FMU_REAL, FMU_INTEGER, FMU_BOOLEAN, FMU_ENUMERATION */
    int integer_enumerations;        /* the Integer functions reach enumerations too (FMI 2.0) */
} FmuNames;

struct FmuInstance {
    char *name;                   /* own copy: the host may free its string */
    FmuHost host;
    const FmuNames *names;
    FmuInterface interface;
    int logging_on, logging_on_at_instantiation;
    unsigned log_categories;      /* bit set of LOG_* below */
    int stop_time_defined;
    double stop_time;
    int outputs_stale;            /* inputs or state changed since outputs were computed */
    const char *calling;          /* the API function the model's callbacks run for (messages) */
    long step_samples;            /* sampled models: the samples of the step being run (fmu_step_samples) */
    FmuStoredState *states;       /* FMU states not yet freed */
    FmuData data;
};

enum { LOG_EVENTS = 1, LOG_STATUS_WARNING = 2, LOG_STATUS_ERROR = 4, LOG_ALL = 8 };

/* Value of a variable by name: V(M) is inst->data.values[VR_M]. */
#define V(name) (inst->data.values[VR_##name])

/* The n-th time derivative (1 <= n <= its max_derivative_order) of an input at the current
 * communication point, as the host set it for the next step (0 if it did not). */
#define DER(name, n) (inst->data.input_derivatives[VR_##name][(n) - 1])

/* Logs through the host's logger. Warnings and errors always reach the host; OK-status
 * messages only when debug logging is on for their category. */
#if defined(__MINGW32__)
#define FMU_PRINTF_FORMAT(f, a) __attribute__((format(gnu_printf, f, a)))  /* mingw: C99 printf */
#elif defined(__GNUC__)
#define FMU_PRINTF_FORMAT(f, a) __attribute__((format(printf, f, a)))
#else
#define FMU_PRINTF_FORMAT(f, a)
#endif
void fmu_log(const FmuInstance *inst, FmuStatus status, const char *category, const char *fmt, ...)
    FMU_PRINTF_FORMAT(4, 5);

/* The API function the model's callbacks are running for, e.g. "fmi2DoStep" (for messages). */
const char *fmu_calling(const FmuInstance *inst);

/* Whether the instance is a Model Exchange one (the model's rules may differ, e.g. no noise). */
int fmu_is_model_exchange(const FmuInstance *inst);

/* Whether the instance is past initialization (tunable parameters set while running are
 * judged without the rules about the initial state). */
int fmu_is_running(const FmuInstance *inst);

/* Whether the relations behind the event indicators are frozen now: Model Exchange in
 * Continuous-Time Mode, where they keep what they were when Event Mode was left (FMI 2.0
 * section 3.1, FMI 3.0 section 3.1); everywhere else they follow the state. */
int fmu_relations_frozen(const FmuInstance *inst);

/* For model_check_parameters: logs a refused parameter combination as the error of the API
 * function the check runs for (ExitInitializationMode, or the setter of a tunable parameter
 * while running), e.g. "fmi2SetReal: M = 0 must be positive". */
void fmu_parameter_error(const FmuInstance *inst, const char *fmt, ...) FMU_PRINTF_FORMAT(2, 3);

/* For model_check_parameters: unless cond holds, log the message and return FMU_ERROR. */
#define FMU_REQUIRE_PARAMETERS(cond, ...)           \
    do {                                            \
        if (!(cond)) {                              \
            fmu_parameter_error(inst, __VA_ARGS__); \
            return FMU_ERROR;                       \
        }                                           \
    } while (0)

/* Relative tolerance used when comparing communication points and step sizes. */
#define FMU_TIME_RTOL 1e-9

/* The most samples a sampled model performs in one step, so that no call runs for long. */
#define FMU_MAX_SAMPLES_PER_STEP 1000000L

/* For sampled models (model.toml names their period: MODEL_SAMPLE_PERIOD_VR): the number of
 * samples in the communication step model_do_step runs. The core has checked before the call
 * that the step is a positive whole number of periods, at most FMU_MAX_SAMPLES_PER_STEP, and
 * refused any other step without changing anything. */
long fmu_step_samples(const FmuInstance *inst);

/* --- the entry points of the API layers ------------------------------------------------------
 * `function` is the caller's name (for messages); `allowed` the phases its state table allows
 * it in. A call that is refused returns FMU_ERROR with a message and changes nothing. */

/* What an instantiation function received. */
typedef struct {
    const char *function, *instance_name, *token;
    FmuInterface interface;
    int logging_on;
    FmuHost host;
    const FmuNames *names;
} FmuInstantiation;

FmuInstance *fmu_instantiate(const FmuInstantiation *args);
void fmu_free_instance(FmuInstance *inst);
FmuStatus fmu_check_phase(const FmuInstance *inst, const char *function, unsigned allowed);
/* A message for a function this model does not provide (capability false): FMU_ERROR. */
FmuStatus fmu_not_provided(const FmuInstance *inst, const char *function, const char *why);
FmuStatus fmu_set_debug_logging(FmuInstance *inst, const char *function, int logging_on, size_t n,
                                const char *const categories[]);

/* Start and stop time (and the tolerance, which the models' own rel_tol parameters override). */
typedef struct {
    int tolerance_defined;
    double tolerance, start_time;
    int stop_time_defined;
    double stop_time;
} FmuExperiment;

FmuStatus fmu_setup_experiment(FmuInstance *inst, const char *function, unsigned allowed, const FmuExperiment *e);
/* e: the experiment if this version passes it here (FMI 3.0), else NULL. */
FmuStatus fmu_enter_initialization_mode(FmuInstance *inst, const char *function, unsigned allowed,
                                        const FmuExperiment *e);
FmuStatus fmu_exit_initialization_mode(FmuInstance *inst, const char *function, unsigned allowed);
FmuStatus fmu_terminate(FmuInstance *inst, const char *function, unsigned allowed);
FmuStatus fmu_reset(FmuInstance *inst, const char *function);

/* The C type of the host's value array. */
typedef enum {
    FMU_C_DOUBLE,  /* fmi2Real, fmi3Float64 */
    FMU_C_INT,     /* fmi2Integer, fmi2Boolean */
    FMU_C_INT32,   /* fmi3Int32 */
    FMU_C_INT64,   /* fmi3Int64 (enumerations) */
    FMU_C_BOOL     /* fmi3Boolean */
} FmuCType;

/* n_values: the length of values (FMI 3.0's nValues; n for FMI 2.0). */
FmuStatus fmu_get_values(FmuInstance *inst, const char *function, unsigned allowed, FmuType type, FmuCType ctype,
                         const unsigned vr[], size_t n, void *values, size_t n_values);
FmuStatus fmu_set_values(FmuInstance *inst, const char *function, unsigned allowed, FmuType type, FmuCType ctype,
                         const unsigned vr[], size_t n, const void *values, size_t n_values);
/* For value types the models never have (String, Float32, Int8, ..., Binary, Clock): OK for no
 * references, else an error naming the variable and its type. */
FmuStatus fmu_no_such_type(FmuInstance *inst, const char *function, unsigned allowed, const char *type_name,
                           const unsigned vr[], size_t n, const void *values);

FmuStatus fmu_get_state(FmuInstance *inst, const char *function, unsigned allowed, void **state);
FmuStatus fmu_set_state(FmuInstance *inst, const char *function, unsigned allowed, void *state);
FmuStatus fmu_free_state(FmuInstance *inst, const char *function, unsigned allowed, void **state);
FmuStatus fmu_serialized_state_size(FmuInstance *inst, const char *function, unsigned allowed, void *state,
                                    size_t *size);
FmuStatus fmu_serialize_state(FmuInstance *inst, const char *function, unsigned allowed, void *state,
                              unsigned char *buffer, size_t size);
FmuStatus fmu_deserialize_state(FmuInstance *inst, const char *function, unsigned allowed,
                                const unsigned char *buffer, size_t size, void **state);

/* Co-simulation; every function refuses a Model Exchange instance. */
FmuStatus fmu_cs_check(const FmuInstance *inst, const char *function, unsigned allowed);
FmuStatus fmu_do_step(FmuInstance *inst, const char *function, unsigned allowed, double t, double h);
FmuStatus fmu_set_input_derivatives(FmuInstance *inst, const char *function, unsigned allowed, const unsigned vr[],
                                    size_t n, const int order[], const double values[]);
/* The current time (the last communication point reached). */
double fmu_time(const FmuInstance *inst);

/* Model Exchange; every function refuses a co-simulation instance. */
FmuStatus fmu_me_check(FmuInstance *inst, const char *function, unsigned allowed);
FmuStatus fmu_set_time(FmuInstance *inst, const char *function, unsigned allowed, double t);
FmuStatus fmu_set_continuous_states(FmuInstance *inst, const char *function, unsigned allowed, const double x[],
                                    size_t n);
FmuStatus fmu_get_continuous_states(FmuInstance *inst, const char *function, unsigned allowed, double x[], size_t n);
FmuStatus fmu_get_derivatives(FmuInstance *inst, const char *function, unsigned allowed, double dx[], size_t n);
FmuStatus fmu_get_nominals(FmuInstance *inst, const char *function, unsigned allowed, double nominal[], size_t n);
FmuStatus fmu_get_event_indicators(FmuInstance *inst, const char *function, unsigned allowed, double z[], size_t n);
FmuStatus fmu_number_of(FmuInstance *inst, const char *function, unsigned allowed, size_t *n, size_t value);
FmuStatus fmu_enter_event_mode(FmuInstance *inst, const char *function, unsigned allowed);
FmuStatus fmu_enter_continuous_time_mode(FmuInstance *inst, const char *function, unsigned allowed);

/* What an event update reports: no discrete state needs another update, no state is
 * re-initialized and there are no time events (a state event only switches relations). */
typedef struct {
    int discrete_states_need_update, terminate, nominals_changed, values_changed, next_event_time_defined;
    double next_event_time;
} FmuEventInfo;

FmuStatus fmu_update_discrete_states(FmuInstance *inst, const char *function, unsigned allowed, FmuEventInfo *info);
FmuStatus fmu_completed_integrator_step(FmuInstance *inst, const char *function, unsigned allowed,
                                        int *enter_event_mode, int *terminate);

/* Partial derivatives: sensitivity = J seed (directional) or seed^T J (adjoint), J the Jacobian
 * of the unknowns (outputs, state derivatives, locals) with respect to the knowns (inputs; in
 * Model Exchange also the continuous states; with tunable_knowns, FMI 3.0's, the tunable
 * parameters, which its <ModelStructure> lists among the dependencies; the independent variable, on which nothing
 * depends, as FMU_INDEPENDENT_VR when the layer has one). */
FmuStatus fmu_partial_derivatives(FmuInstance *inst, const char *function, unsigned allowed, int adjoint,
                                  int tunable_knowns, const unsigned unknowns[], size_t n_unknowns, const unsigned knowns[],
                                  size_t n_knowns, const double seed[], size_t n_seed, double sensitivity[],
                                  size_t n_sensitivity);

/* --- supplied by each model (model.c) --------------------------------------------------- */

/* Checks the parameter values as a whole (ranges of single values are checked by the core
 * from the table); logs (FMU_REQUIRE_PARAMETERS) and returns FMU_ERROR on a non-physical
 * combination. Called before initialization and, with the new values written tentatively, when
 * the host sets tunable parameters while running (fmu_is_running: the rules about the initial
 * state no longer apply then). */
FmuStatus model_check_parameters(FmuInstance *inst);

/* Sets the model state and the calculated parameters from the parameters (parameters are valid). */
FmuStatus model_initialize(FmuInstance *inst);

/* Computes outputs and locals (state derivatives included) from the state and the current inputs. */
void model_update_outputs(FmuInstance *inst);

/* Advances the state from t to t + h; the core has checked t, h > 0 and, for a sampled model,
 * that h is a whole number of periods. */
FmuStatus model_do_step(FmuInstance *inst, double t, double h);

#ifdef MODEL_STEP_EXTENT
/* Optional, for a model whose model.h defines MODEL_STEP_EXTENT: how many leading bytes of
 * FmuData a step may change under the current parameters, when FmuData ends in room that they
 * leave unused (the L1 controller's lock-in ring). A failed step puts back only those, so the
 * rollback does not copy what no step writes; without it, the whole of FmuData. */
size_t model_step_extent(const FmuInstance *inst);
#endif

#if N_CONTINUOUS_STATES > 0
/* Model Exchange: the continuous states, N_CONTINUOUS_STATES values in the order of FMU_STATE_VRS. */
double *model_continuous_states(FmuInstance *inst);

/* Model Exchange: FMU_OK if the model's equations are defined at the current state, else a
 * message and FMU_DISCARD (the integrator should try a smaller step). */
FmuStatus model_check_state(FmuInstance *inst);
#endif

#if N_EVENT_INDICATORS > 0
/* Model Exchange, entering Continuous-Time Mode: stores the relations that the event indicators
 * watch, taken from the current state, to hold while fmu_relations_frozen (FMI: the right-hand
 * side may switch only at an event); nonzero if one changed since the last time. */
int model_update_relations(FmuInstance *inst);
#endif

#if MODEL_PROVIDES_DIRECTIONAL_DERIVATIVES
/* Forward-mode derivatives at the current state and inputs: seed[vr] is the tangent of every
 * known (inputs; continuous states in Model Exchange; in FMI 3.0 the tunable parameters, so a
 * model that provides derivatives carries each of their seeds; 0 elsewhere); writes into
 * sensitivity[vr] the tangent of every output and local (0 for the rest). Changes nothing. */
void model_directional_derivative(FmuInstance *inst, const double seed[N_VARIABLES],
                                  double sensitivity[N_VARIABLES]);
#endif

#endif
