/* The master's integration of a Model Exchange FMU between communication points, in C: the
 * project's Dormand-Prince 5(4) (fmu_src/common/integrator.c, the integrator the co-simulation
 * plant uses inside its doStep) drives the FMU's own fmi2SetTime / fmi2SetContinuousStates /
 * fmi2GetDerivatives (FMI 3.0: fmi3SetTime / fmi3SetContinuousStates /
 * fmi3GetContinuousStateDerivatives), so no Python runs inside a step.
 *
 * cosim_me_do_step has fmi2DoStep's signature, its "component" being a cosim_me: the master's
 * call plan runs it like any co-simulation FMU's doStep (l1_pneumatic_cosim.master.model_exchange). A
 * Runge-Kutta method keeps no history but its step-size proposal, so the inputs jumping at the
 * communication points (u is held over each step) need no restart: the proposal carries across
 * steps as inside the co-simulation plant. cosim_me_set_derivatives has
 * fmi2SetRealInputDerivatives' signature: a Real input given a first-order derivative d at t_k
 * follows x(t_k) + d s over the step (s the time since t_k), set before every evaluation of the
 * derivatives, and is set back to x(t_k) at the end of the step (as the co-simulation plant
 * holds its input variables).
 *
 * State events: the FMU keeps the relations behind its event indicators frozen between events
 * (FMI's Continuous-Time Mode), so a step integrates from event to event. The indicators are
 * read after every accepted integrator step (as FMI asks of an importer: a sign change with
 * respect to the previously completed integrator step); where one changed sign, the crossing is
 * located within that step by bisection on re-integrations from its start (to 1e-9 of the
 * communication step), the FMU goes through Event Mode there, just past it, and the step goes on
 * from there. Time events are not handled: an FMU that asks for one stops the run.
 *
 * Status: an evaluation the FMU discards (a trial state outside its domain) rejects the trial
 * step, which the integrator retries smaller; an error stops the step with the FMU's status; an
 * integrator failure returns fmi2Error with the reason in `message`. No global state: everything
 * lives in the cosim_me the Python side allocates (layout: l1_pneumatic_cosim.master.kernel.ModelExchange).
 */
#include <math.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#include "integrator.h"

typedef int (*set_time_fn)(void *, double);
typedef int (*get_vector_fn)(void *, double *, size_t);
typedef int (*set_vector_fn)(void *, const double *, size_t);
typedef int (*get_real_fn)(void *, const unsigned *, size_t, double *);
typedef int (*set_real_fn)(void *, const unsigned *, size_t, const double *);
typedef int (*get_float64_fn)(void *, const unsigned *, size_t, double *, size_t);
typedef int (*set_float64_fn)(void *, const unsigned *, size_t, const double *, size_t);
typedef int (*completed2_fn)(void *, int, int *, int *);
typedef int (*completed3_fn)(void *, bool, bool *, bool *);
typedef int (*instance_fn)(void *);
typedef struct { /* fmi2EventInfo */
    int new_discrete_states_needed, terminate_simulation, nominals_changed, values_changed, next_event_time_defined;
    double next_event_time;
} event_info2;
typedef int (*update2_fn)(void *, event_info2 *);
typedef int (*update3_fn)(void *, bool *, bool *, bool *, bool *, bool *, double *);

typedef union {
    void *object;
    set_time_fn set_time;
    get_vector_fn get_vector;
    set_vector_fn set_vector;
    get_real_fn get_real;
    set_real_fn set_real;
    get_float64_fn get_float64;
    set_float64_fn set_float64;
    completed2_fn completed2;
    completed3_fn completed3;
    instance_fn on_instance;
    update2_fn update2;
    update3_fn update3;
} any_fn;

enum { ME_OK = 0, ME_DISCARD = 2, ME_ERROR = 3 };

typedef struct {
    /* the FMU's functions (FMI 2.0 or 3.0 by fmi_version) and its instance */
    void *set_time, *get_states, *set_states, *get_derivatives, *get_real, *set_real, *completed_step;
    void *get_event_indicators, *enter_event_mode, *update_discrete_states, *enter_continuous_time_mode;
    void *component;
    int fmi_version;
    int nx;
    int ni;                 /* event indicators */
    double *x;              /* nx: the state during a step */
    double *x_start;        /* nx: the state at the last accepted step (where a crossing is located from) */
    double *x_cross;        /* nx: the state just past a located crossing */
    double *z;              /* ni: the indicators at the last accepted step */
    double *z_trial;        /* ni: the indicators at a trial point */
    const double *nominal;  /* nx: the states' nominal values, the absolute floor of the error scale */
    double *work;           /* ODE_DOPRI5_WORK(nx) */
    double rel_tol, h_init;
    long max_steps;         /* trial steps per communication step */
    double h_next;          /* the step-size proposal carried across steps (<= 0: none) */
    /* the Real inputs that take derivatives, and those given one for the step under way */
    size_t n_inputs;
    const unsigned *input_vrs;
    double *derivative;     /* n_inputs */
    int *has_derivative;    /* n_inputs */
    size_t n_active;
    unsigned *active_vrs;   /* n_inputs: the inputs given a derivative, compacted */
    double *active_held;    /* n_inputs: their values set at t_k */
    double *active_der;     /* n_inputs: their derivatives */
    double *active_values;  /* n_inputs: scratch, their values at t_k + s */
    /* the step under way */
    double t0;
    double s_start;         /* the offset from t0 of x_start */
    int status;             /* the worst FMU status met by an evaluation */
    /* totals since the set-up */
    long accepted, rejected, evaluations, events;
    char message[256];
} cosim_me;

static int fmu_get_real(const cosim_me *me, const unsigned *vrs, size_t n, double *values) {
    any_fn f;
    f.object = me->get_real;
    return me->fmi_version == 3 ? f.get_float64(me->component, vrs, n, values, n)
                                : f.get_real(me->component, vrs, n, values);
}

static int fmu_set_real(const cosim_me *me, const unsigned *vrs, size_t n, const double *values) {
    any_fn f;
    f.object = me->set_real;
    return me->fmi_version == 3 ? f.set_float64(me->component, vrs, n, values, n)
                                : f.set_real(me->component, vrs, n, values);
}

static int set_time(const cosim_me *me, double t) {
    any_fn f;
    f.object = me->set_time;
    return f.set_time(me->component, t);
}

static int set_states(const cosim_me *me, const double *x) {
    any_fn f;
    f.object = me->set_states;
    return f.set_vector(me->component, x, (size_t)me->nx);
}

static void fill_nan(double *v, int n) {
    for (int i = 0; i < n; i++) v[i] = NAN;
}

/* The inputs given a derivative at their values s seconds into the step. */
static int set_inputs_at(cosim_me *me, double s) {
    if (!me->n_active) return ME_OK;
    for (size_t i = 0; i < me->n_active; i++) me->active_values[i] = me->active_held[i] + s * me->active_der[i];
    return fmu_set_real(me, me->active_vrs, me->n_active, me->active_values);
}

/* The integrator's right-hand side at s seconds into the step: time, state and the inputs with
 * a derivative set in the FMU, then its state derivatives. A discarded or failed evaluation
 * gives NaN derivatives (the integrator rejects the trial step); a failure is kept in status
 * and every later evaluation of the step fails at once. */
static void rhs(void *context, double s, const double *x, double *dx) {
    cosim_me *me = context;
    int status;
    any_fn f;
    if (me->status >= ME_ERROR) {
        fill_nan(dx, me->nx);
        return;
    }
    for (int i = 0; i < me->nx; i++) {
        if (!isfinite(x[i])) {                 /* from a rejected stage: never handed to the FMU */
            fill_nan(dx, me->nx);
            return;
        }
    }
    me->evaluations++;
    status = set_time(me, me->t0 + s);
    if (status <= 1) status = set_states(me, x);
    if (status <= 1) status = set_inputs_at(me, s);
    if (status <= 1) {
        f.object = me->get_derivatives;
        status = f.get_vector(me->component, dx, (size_t)me->nx);
    }
    if (status > 1) {
        if (status > me->status) me->status = status;
        fill_nan(dx, me->nx);
    }
}

/* sizeof(cosim_me), against which the Python side checks its layout (kernel.ModelExchange). */
size_t cosim_me_size(void) { return sizeof(cosim_me); }

int cosim_me_set_derivatives(cosim_me *me, const unsigned *vrs, size_t nvr, const int *orders, const double *values) {
    for (size_t k = 0; k < nvr; k++) {
        size_t i = 0;
        while (i < me->n_inputs && me->input_vrs[i] != vrs[k]) i++;
        if (i == me->n_inputs || orders[k] != 1 || !isfinite(values[k])) {
            snprintf(me->message, sizeof me->message,
                     "input derivative refused: value reference %u, order %d, value %g (first-order derivatives "
                     "of Real inputs only, finite)", vrs[k], orders[k], values[k]);
            return ME_ERROR;
        }
        me->derivative[i] = values[k];
        me->has_derivative[i] = 1;
    }
    return ME_OK;
}

static int fail(cosim_me *me, int status, const char *what, double t) {
    snprintf(me->message, sizeof me->message, "%s at t = %.17g", what, t);
    return status;
}

/* The integrator's problem for this FMU; watch: NULL or called after every accepted step. */
static OdeProblem ode_problem(cosim_me *me, OdeStepWatch watch) {
    const OdeProblem problem = {me->nx, rhs, me, me->nominal, me->rel_tol, me->h_init, me->max_steps, watch};
    return problem;
}

/* Integrates x over [from, from + span] (offsets from t_k), counting the steps. */
static OdeStatus integrate(cosim_me *me, double from, double span, OdeStepWatch watch, OdeReport *report) {
    const OdeProblem problem = ode_problem(me, watch);
    OdeStatus ode = ode_dopri5(&problem, from, span, me->x, &me->h_next, me->work, report);
    me->accepted += report->accepted;
    me->rejected += report->rejected;
    return ode;
}

/* A failed integration from `from`: the FMU's failure, else the integrator's. */
static int integrator_failure(cosim_me *me, OdeStatus ode, const OdeReport *report, double from) {
    double reached = me->t0 + from + report->reached;
    if (me->status >= ME_ERROR) return fail(me, me->status, "the FMU failed evaluating its derivatives", reached);
    snprintf(me->message, sizeof me->message,
             "the integrator (Dormand-Prince 5(4)) cannot meet rel_tol = %g near t = %.17g (%s, step %g)",
             me->rel_tol, reached, ode == ODE_TOO_MANY_STEPS ? "too many steps" : "step too small",
             report->step);
    return ME_ERROR;
}

/* The event indicators at time t and state x (into z). */
static int indicators_at(cosim_me *me, double t, const double *x, double *z) {
    any_fn f;
    int status = set_time(me, t);
    if (status <= 1) status = set_states(me, x);
    if (status <= 1) {
        f.object = me->get_event_indicators;
        status = f.get_vector(me->component, z, (size_t)me->ni);
    }
    return status;
}

/* FMI's state event: an indicator changed from > 0 to <= 0 or back. */
static bool crossed(const cosim_me *me, const double *before, const double *after) {
    for (int j = 0; j < me->ni; j++)
        if ((before[j] > 0.0) != (after[j] > 0.0)) return true;
    return false;
}

/* The integrator's watch: the indicators after each accepted step (s: its end, offset from
 * t_k). A sign change against the last accepted step stops the integration, the crossing then
 * lying within this step; else this step becomes the last accepted one. */
static int watch_indicators(void *context, double s, const double *x) {
    cosim_me *me = context;
    int status = indicators_at(me, me->t0 + s, x, me->z_trial);
    if (status > 1) {
        if (status > me->status) me->status = status;
        return 1;
    }
    if (crossed(me, me->z, me->z_trial)) return 1;
    memcpy(me->z, me->z_trial, (size_t)me->ni * sizeof *me->z);
    memcpy(me->x_start, x, (size_t)me->nx * sizeof *x);
    me->s_start = s;
    return 0;
}

/* The event at the FMU's current time and state: Event Mode, the discrete-state update until it
 * settles, Continuous-Time Mode; the state read back if the update re-initialized it. */
static int handle_event(cosim_me *me, double t) {
    any_fn f;
    int status, values_changed = 0, terminate = 0, needed = 1, time_event = 0;
    f.object = me->enter_event_mode;
    if ((status = f.on_instance(me->component)) > 1) return fail(me, status, "EnterEventMode failed", t);
    for (int i = 0; needed && i < 100; i++) {
        f.object = me->update_discrete_states;
        if (me->fmi_version == 3) {
            bool need = false, term = false, nominals = false, values = false, defined = false;
            double next = 0.0;
            status = f.update3(me->component, &need, &term, &nominals, &values, &defined, &next);
            needed = need, terminate |= term, values_changed |= values, time_event |= defined;
        } else {
            event_info2 info = {0, 0, 0, 0, 0, 0.0};
            status = f.update2(me->component, &info);
            needed = info.new_discrete_states_needed, terminate |= info.terminate_simulation;
            values_changed |= info.values_changed, time_event |= info.next_event_time_defined;
        }
        if (status > 1) return fail(me, status, "the discrete-state update failed", t);
    }
    if (needed) return fail(me, ME_ERROR, "the discrete states do not settle after a state event", t);
    if (terminate) return fail(me, ME_ERROR, "the FMU asks to end the simulation at a state event", t);
    if (time_event)
        return fail(me, ME_ERROR, "the FMU asks for a time event, which the master's integration does not handle", t);
    f.object = me->enter_continuous_time_mode;
    if ((status = f.on_instance(me->component)) > 1) return fail(me, status, "EnterContinuousTimeMode failed", t);
    f.object = me->get_states;
    if (values_changed && (status = f.get_vector(me->component, me->x, (size_t)me->nx)) > 1)
        return fail(me, status, "reading the continuous states after an event", t);
    me->events++;
    return ME_OK;
}

#define MAX_EVENTS_PER_STEP 100
/* the crossing is located to this fraction of the communication step */
#define EVENT_TIME_TOLERANCE 1e-9

/* Where in (0, span] past s_start (the last accepted step, x_start) an indicator first crosses,
 * to EVENT_TIME_TOLERANCE h, and in x the state just past it: bisection on the end of a fresh
 * one-step integration from x_start (the crossing lies within one accepted step). On entry x is
 * the state at s_start + span, past the crossing. The re-integrations do not count as steps. */
static int locate_crossing(cosim_me *me, double span, double h, double *where) {
    const OdeProblem problem = ode_problem(me, NULL);
    double lo = 0.0, hi = span;
    OdeReport report;
    memcpy(me->x_cross, me->x, (size_t)me->nx * sizeof *me->x);
    while (hi - lo > EVENT_TIME_TOLERANCE * h) {
        double mid = 0.5 * (lo + hi), proposal = span;
        if (mid <= lo || mid >= hi) break;
        memcpy(me->x, me->x_start, (size_t)me->nx * sizeof *me->x);
        OdeStatus ode = ode_dopri5(&problem, me->s_start, mid, me->x, &proposal, me->work, &report);
        if (ode != ODE_OK || me->status >= ME_ERROR) return integrator_failure(me, ode, &report, me->s_start);
        int status = indicators_at(me, me->t0 + me->s_start + mid, me->x, me->z_trial);
        if (status > 1) return fail(me, status, "reading the event indicators", me->t0 + me->s_start + mid);
        if (crossed(me, me->z, me->z_trial)) {
            hi = mid;
            memcpy(me->x_cross, me->x, (size_t)me->nx * sizeof *me->x);
        } else {
            lo = mid;
        }
    }
    memcpy(me->x, me->x_cross, (size_t)me->nx * sizeof *me->x);
    *where = hi;
    return ME_OK;
}

int cosim_me_do_step(cosim_me *me, double t, double h, int no_set_prior) {
    int status;
    any_fn f;
    OdeReport report;
    (void)no_set_prior;
    me->message[0] = '\0';
    me->n_active = 0;
    for (size_t i = 0; i < me->n_inputs; i++) {
        if (!me->has_derivative[i]) continue;
        me->active_vrs[me->n_active] = me->input_vrs[i];
        me->active_der[me->n_active] = me->derivative[i];
        me->n_active++;
        me->has_derivative[i] = 0;         /* a derivative holds for one step */
    }
    /* the values set at t_k, which the derivatives extrapolate */
    if (me->n_active && (status = fmu_get_real(me, me->active_vrs, me->n_active, me->active_held)) > 1)
        return fail(me, status, "reading the inputs with derivatives", t);
    f.object = me->get_states;
    if ((status = f.get_vector(me->component, me->x, (size_t)me->nx)) > 1)
        return fail(me, status, "reading the continuous states", t);
    me->t0 = t;
    me->status = ME_OK;
    if (me->ni > 0 && (status = indicators_at(me, t, me->x, me->z)) > 1)
        return fail(me, status, "reading the event indicators", t);
    /* segments from event to event: the FMU keeps its relations frozen in between, and the
     * watch stops a segment at the first accepted step over which an indicator changes sign */
    double from = 0.0;
    for (int events = 0;; events++) {
        if (events > MAX_EVENTS_PER_STEP)
            return fail(me, ME_ERROR, "more than 100 state events in one communication step", t);
        memcpy(me->x_start, me->x, (size_t)me->nx * sizeof *me->x);
        me->s_start = from;
        OdeStatus ode = integrate(me, from, h - from, me->ni > 0 ? watch_indicators : NULL, &report);
        if (ode == ODE_OK && me->status < ME_ERROR) break;
        if (ode != ODE_STOPPED || me->status >= ME_ERROR) return integrator_failure(me, ode, &report, from);
        const double span = from + report.reached - me->s_start, h_next = me->h_next;
        double where = span;
        if ((status = locate_crossing(me, span, h, &where)) != ME_OK) return status;
        me->h_next = h_next;                   /* the proposal of the step that stopped, not the trials' */
        from = me->s_start + where;
        if ((status = set_time(me, t + from)) > 1 || (status = set_states(me, me->x)) > 1 ||
            (status = set_inputs_at(me, from)) > 1)
            return fail(me, status, "setting the state at a state event", t + from);
        if ((status = handle_event(me, t + from)) != ME_OK) return status;
        if ((status = indicators_at(me, t + from, me->x, me->z)) > 1)
            return fail(me, status, "reading the event indicators", t + from);
        if (from >= h * (1.0 - 1e-12)) break;
    }
    /* the state at t_k+1, the inputs back at the values set at t_k */
    if ((status = set_time(me, t + h)) > 1 || (status = set_states(me, me->x)) > 1)
        return fail(me, status, "setting the final state", t + h);
    if (me->n_active && (status = fmu_set_real(me, me->active_vrs, me->n_active, me->active_held)) > 1)
        return fail(me, status, "setting the inputs back", t + h);
    f.object = me->completed_step;
    if (me->fmi_version == 3) {
        bool enter = false, terminate = false;
        status = f.completed3(me->component, true, &enter, &terminate);
        if (status <= 1 && (enter || terminate)) status = -1;
    } else {
        int enter = 0, terminate = 0;
        status = f.completed2(me->component, 1, &enter, &terminate);
        if (status <= 1 && (enter || terminate)) status = -1;
    }
    if (status == -1)
        return fail(me, ME_ERROR, "the FMU asks for a step event or the end of the simulation, which the master's "
                    "integration does not handle", t + h);
    if (status > 1)
        return fail(me, status, "CompletedIntegratorStep failed", t + h);
    return ME_OK;
}
