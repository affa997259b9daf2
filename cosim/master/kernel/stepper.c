/* The stepping kernel of l1_pneumatic_cosim.master: executes the master's precomputed call plan for many
 * communication points per call, so that no Python runs between the FMI calls.
 *
 * The plan is what l1_pneumatic_cosim.master.plan.RunPlan builds for its pure-Python loop: for every point k a
 * sequence of fmi2GetReal / fmi2SetReal calls (or fmi3GetFloat64 / fmi3SetFloat64, and
 * fmi2SetRealInputDerivatives) on one row of the record matrix (the call's
 * values are the `nvr` doubles at column `column` of row k: GetReal writes them, SetReal reads
 * them), then, unless k is the last point, fmi2DoStep(t_k, h, fmi2True) of every FMU in order.
 * The function pointers are the FMUs' own fmi2 functions (taken from the loaded libraries by
 * the Python side), so the calls and their arguments are exactly those of the Python loop and
 * the trajectories are identical bit for bit.
 *
 * Status handling is the master's: fmi2OK and fmi2Warning go on, anything else stops the run
 * and is reported through *fail (the point, the index of the call: the i-th call of the plan,
 * or n_calls + j for the doStep of the j-th FMU, and the status). The FMU's log messages reach
 * the Python logger through the callbacks it was instantiated with, as in the Python loop.
 *
 * A Model Exchange FMU's doStep is cosim_me_do_step of me_step.c, built into the same library.
 *
 * No global state: everything the kernel touches is passed in. Build (l1_pneumatic_cosim.master.kernel.load):
 * cc -std=c99 -O2 -fPIC -shared -Wall -Wextra stepper.c me_step.c fmu_src/common/integrator.c
 * (warning-free).
 */
#include <stddef.h>

typedef void *fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Boolean;
typedef int fmi2Status;

typedef fmi2Status (*get_real_fn)(fmi2Component, const fmi2ValueReference *, size_t, fmi2Real *);
typedef fmi2Status (*set_real_fn)(fmi2Component, const fmi2ValueReference *, size_t, const fmi2Real *);
typedef fmi2Status (*do_step_fn)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
typedef fmi2Status (*set_derivatives_fn)(fmi2Component, const fmi2ValueReference *, size_t, const int *,
                                         const fmi2Real *);
/* FMI 3.0: the value arrays come with their length, fmi3DoStep reports more */
typedef fmi2Status (*get_float64_fn)(fmi2Component, const fmi2ValueReference *, size_t, double *, size_t);
typedef fmi2Status (*set_float64_fn)(fmi2Component, const fmi2ValueReference *, size_t, const double *, size_t);
typedef fmi2Status (*do_step3_fn)(fmi2Component, double, double, _Bool, _Bool *, _Bool *, _Bool *, double *);

enum { CALL_GET_REAL = 0, CALL_SET_REAL = 1, CALL_SET_REAL_INPUT_DERIVATIVES = 2,
       CALL_GET_FLOAT64 = 10, CALL_SET_FLOAT64 = 11 };

/* one fmi2GetReal / fmi2SetReal / fmi2SetRealInputDerivatives of a communication point
 * (layout: l1_pneumatic_cosim.master.kernel.Call) */
typedef struct {
    void *function;                   /* the FMU's fmi2GetReal, fmi2SetReal or fmi2SetRealInputDerivatives */
    fmi2Component component;
    const fmi2ValueReference *vrs;
    size_t nvr;
    const int *orders;                /* the derivative orders (CALL_SET_REAL_INPUT_DERIVATIVES only) */
    size_t column;                    /* the first of the nvr values in the row */
    int kind;                         /* CALL_GET_REAL, CALL_SET_REAL or CALL_SET_REAL_INPUT_DERIVATIVES */
} cosim_call;

/* one FMU's fmi2DoStep or fmi3DoStep (layout: l1_pneumatic_cosim.master.kernel.Step) */
typedef struct {
    void *function;
    fmi2Component component;
    int fmi_version;                  /* 2 or 3 */
} cosim_step;

/* where a run stopped (layout: l1_pneumatic_cosim.master.kernel.Failure) */
typedef struct {
    long long point;
    long long call;
    int status;
} cosim_failure;

/* Function pointers travel as void * (from ctypes); converting them back through a union of
 * the two keeps the conversion defined in ISO C without a cast between object and function
 * pointers. */
typedef union {
    void *object;
    get_real_fn get;
    set_real_fn set;
    set_derivatives_fn der;
    get_float64_fn get3;
    set_float64_fn set3;
    do_step_fn step;
    do_step3_fn step3;
} any_fn;

/* Runs the points first..last-1 (last <= n_points) of a plan over `data`, a row-major matrix
 * of n_points rows of `row_length` doubles; times[k] is t_k, h the communication step. The
 * last point of the run (k == n_points - 1) is evaluated but not stepped from.
 * Returns 0, or the status of the failing call (details in *fail). */
int cosim_run_plan(const cosim_call *calls, long long n_calls, const cosim_step *steps, long long n_steps,
                   double *data, long long row_length, const double *times, long long n_points, double h,
                   long long first, long long last, cosim_failure *fail)
{
    long long k, i;
    for (k = first; k < last; k++) {
        double *row = data + k * row_length;
        for (i = 0; i < n_calls; i++) {
            const cosim_call *c = &calls[i];
            any_fn f;
            fmi2Status status;
            f.object = c->function;
            if (c->kind == CALL_GET_REAL)
                status = f.get(c->component, c->vrs, c->nvr, row + c->column);
            else if (c->kind == CALL_SET_REAL)
                status = f.set(c->component, c->vrs, c->nvr, row + c->column);
            else if (c->kind == CALL_SET_REAL_INPUT_DERIVATIVES)
                status = f.der(c->component, c->vrs, c->nvr, c->orders, row + c->column);
            else if (c->kind == CALL_GET_FLOAT64)
                status = f.get3(c->component, c->vrs, c->nvr, row + c->column, c->nvr);
            else
                status = f.set3(c->component, c->vrs, c->nvr, row + c->column, c->nvr);
            if (status != 0 && status != 1) {     /* worse than fmi2Warning */
                fail->point = k;
                fail->call = i;
                fail->status = status;
                return status;
            }
        }
        if (k == n_points - 1)
            break;
        for (i = 0; i < n_steps; i++) {
            any_fn f;
            fmi2Status status;
            f.object = steps[i].function;
            if (steps[i].fmi_version == 3) {
                _Bool event = 0, terminate = 0, early = 0;
                double last = 0.0;
                status = f.step3(steps[i].component, times[k], h, 1, &event, &terminate, &early, &last);
            } else {
                status = f.step(steps[i].component, times[k], h, 1);
            }
            if (status != 0 && status != 1) {
                fail->point = k;
                fail->call = n_calls + i;
                fail->status = status;
                return status;
            }
        }
    }
    return 0;
}
