/* Embedded Runge-Kutta integration shared by the models, independent of the FMI version.
 *
 * ode_dopri5 advances an ODE system x' = f(t, x) of n states over one interval [t0, t0 + h]
 * with the Dormand-Prince 5(4) pair (5th-order solution, local extrapolation, first same as
 * last) and adaptive steps:
 *   - error norm: RMS over the states of e_i / (rel_tol * (nominal_i + max(|x_i|, |x_new_i|))),
 *     e the difference of the 5th- and 4th-order solutions; a step is accepted if the norm <= 1;
 *   - step-size controller: h_new = h * clamp(0.9 * err^(-1/5), 0.2, 5), never larger after a
 *     rejection; a non-finite error (e.g. a trial stage outside the domain of f) is a rejection;
 *   - the last step lands exactly on t0 + h (a step within 1e-12 h of the end is stretched to it);
 *   - the step-size proposal is carried across calls in *h_next, which the caller stores (in its
 *     FMU state, so that restoring a state restores the integrator's history bit for bit).
 * No allocation and no global state: the caller passes the work array.
 */
#ifndef INTEGRATOR_H
#define INTEGRATOR_H

/* f(t, x): writes dx[0..n-1]; t is t0 + the offset inside the call's interval. */
typedef void (*OdeRhs)(void *context, double t, const double *x, double *dx);

/* Called after every accepted step with its end (t, x); nonzero stops the integration there
 * (ODE_STOPPED). The master's Model Exchange stepper watches event indicators with it. */
typedef int (*OdeStepWatch)(void *context, double t, const double *x);

typedef struct {
    int n;                  /* number of states */
    OdeRhs rhs;
    void *context;          /* passed to rhs unchanged */
    const double *nominal;  /* n absolute floors of the error scale (the states' typical sizes) */
    double rel_tol;         /* > 0 */
    double h_init;          /* first trial step when there is no proposal: min(h, h_init) */
    long max_steps;         /* trial steps allowed per call (accepted and rejected) */
    OdeStepWatch watch;     /* NULL, or called after each accepted step (same context) */
} OdeProblem;

/* The doubles of work space ode_dopri5 needs for n states (seven stages and two trial states). */
#define ODE_DOPRI5_WORK(n) (9 * (n))

typedef enum {
    ODE_OK = 0,
    ODE_TOO_MANY_STEPS,     /* max_steps trial steps did not reach the end */
    ODE_STEP_TOO_SMALL,     /* the step fell below 1e-14 h: rel_tol cannot be met */
    ODE_STOPPED             /* the watch stopped it after an accepted step (x, reached: its end) */
} OdeStatus;

/* What one call did; on failure also where it stopped. */
typedef struct {
    long accepted, rejected;  /* steps */
    long evaluations;         /* calls of rhs */
    double reached;           /* offset from t0 of the state in x: exactly h on success */
    double step;              /* on failure: the step size that was to be tried next */
} OdeReport;

/* Advances x (n states, in place) from t0 to t0 + h, h > 0. *h_next: the step-size proposal in
 * (<= 0: none, start with min(h, h_init)) and out. work: ODE_DOPRI5_WORK(n) doubles.
 * report may be NULL. On failure or a stop x holds the last accepted state (at t0 +
 * report->reached); on a stop *h_next is the proposal for the next step. */
OdeStatus ode_dopri5(const OdeProblem *problem, double t0, double h, double *x, double *h_next,
                     double *work, OdeReport *report);

#endif
