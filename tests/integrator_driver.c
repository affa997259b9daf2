/* Runs fmu_src/common/integrator.c alone on test problems, for tests/test_integrator.py.
 *
 *   integrator_driver PROBLEM REL_TOL T0 H1 [H2 ...] [--x0 A,B] [--h-next H] [--fixed] [--max-steps N]
 *
 * makes one ode_dopri5 call per H_k (H*N: N calls of H), from T0 on (the next call starts at t + H_k, as an FMU's
 * communication points do), carrying the step-size proposal from call to call. --x0 and
 * --h-next set the initial state and proposal (default: the problem's x(0), no proposal);
 * --fixed sets the proposal above H_k before each call, so that each call is exactly one step.
 * One line per call, every double in C99 hex (%a) so that Python reads it back bit for bit:
 *   call STATUS T0 H ACCEPTED REJECTED EVALUATIONS REACHED H_NEXT T_LAST T_MAX X_1 .. X_n
 * T_LAST: the time of the last rhs evaluation, T_MAX: the largest time rhs was given.
 *
 * Problems: decay x' = -x; twin: two copies of decay; oscillator x'' = -x (as x' = v, v' = -x);
 * contact: a mass falling
 * under gravity onto a stiff damped spring at x = 0 (the plant's end stops); domain: x' = -x
 * with f undefined (NaN) for x < 0, as the plant's f is outside the cylinder.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "integrator.h"

#define MAX_N 2

typedef struct {
    const char *name;
    int n;
    double x0[MAX_N], nominal[MAX_N];
    OdeRhs rhs;
} Problem;

typedef struct {
    OdeRhs rhs;        /* the problem's */
    double t_last, t_max;
} Trace;

static void decay(void *c, double t, const double *x, double *dx) { (void)c; (void)t; dx[0] = -x[0]; }

static void twin(void *c, double t, const double *x, double *dx) {
    decay(c, t, x, dx);
    decay(c, t, x + 1, dx + 1);
}

static void oscillator(void *c, double t, const double *x, double *dx) {
    (void)c; (void)t;
    dx[0] = x[1];
    dx[1] = -x[0];
}

static const double G = 10.0, K_CONTACT = 1e5, D_CONTACT = 20.0; /* m/s^2, 1/s^2, 1/s */
static void contact(void *c, double t, const double *x, double *dx) {
    (void)c; (void)t;
    dx[0] = x[1];
    dx[1] = -G + (x[0] < 0.0 ? -K_CONTACT * x[0] - D_CONTACT * x[1] : 0.0);
}

static void domain(void *c, double t, const double *x, double *dx) {
    (void)c; (void)t;
    dx[0] = x[0] >= 0.0 ? -x[0] : NAN;
}

static const Problem PROBLEMS[] = {
    {"decay", 1, {1.0, 0.0}, {1.0, 0.0}, decay},
    {"twin", 2, {1.0, 1.0}, {1.0, 1.0}, twin},
    {"oscillator", 2, {1.0, 0.0}, {1.0, 1.0}, oscillator},
    {"contact", 2, {0.05, 0.0}, {0.05, 1.0}, contact},
    {"domain", 1, {1.0, 0.0}, {1.0, 0.0}, domain},
};

/* Records the times the integrator asks for, then evaluates the problem. */
static void traced(void *context, double t, const double *x, double *dx) {
    Trace *trace = context;
    trace->t_last = t;
    if (t > trace->t_max) trace->t_max = t;
    trace->rhs(NULL, t, x, dx);
}

static int usage(void) {
    fprintf(stderr, "usage: integrator_driver PROBLEM REL_TOL T0 H1[*N] [H2 ...] [--x0 A,B] [--h-next H] [--fixed] "
                    "[--max-steps N]\n");
    return 2;
}

int main(int argc, char **argv) {
    if (argc < 5) return usage();
    const Problem *problem = NULL;
    for (size_t i = 0; i < sizeof PROBLEMS / sizeof PROBLEMS[0]; i++)
        if (strcmp(argv[1], PROBLEMS[i].name) == 0) problem = &PROBLEMS[i];
    if (!problem) return usage();
    double x[MAX_N], work[ODE_DOPRI5_WORK(MAX_N)], h_next = 0.0, steps[64];
    long repeats[64];
    int n_steps = 0, fixed = 0;
    long max_steps = 1000000;
    memcpy(x, problem->x0, sizeof x);
    double rel_tol = strtod(argv[2], NULL), t = strtod(argv[3], NULL);
    for (int a = 4; a < argc; a++) {
        if (strcmp(argv[a], "--x0") == 0 && a + 1 < argc) {
            char *end = argv[++a];
            for (int i = 0; i < problem->n; i++) x[i] = strtod(end + (i > 0), &end);
        } else if (strcmp(argv[a], "--h-next") == 0 && a + 1 < argc) {
            h_next = strtod(argv[++a], NULL);
        } else if (strcmp(argv[a], "--max-steps") == 0 && a + 1 < argc) {
            max_steps = strtol(argv[++a], NULL, 10);
        } else if (strcmp(argv[a], "--fixed") == 0) {
            fixed = 1;
        } else if (n_steps < 64) {
            char *end;
            steps[n_steps] = strtod(argv[a], &end);
            repeats[n_steps++] = *end == '*' ? strtol(end + 1, NULL, 10) : 1;
        } else {
            return usage();
        }
    }
    Trace trace = {problem->rhs, 0.0, 0.0};
    const OdeProblem ode = {problem->n, traced, &trace, problem->nominal, rel_tol, 1e-4, max_steps, NULL};
    for (int k = 0; k < n_steps; k++) {
        for (long r = 0; r < repeats[k]; r++) {
            OdeReport report;
            double h = steps[k];
            trace.t_last = trace.t_max = -INFINITY;
            if (fixed) h_next = 2.0 * h;
            OdeStatus status = ode_dopri5(&ode, t, h, x, &h_next, work, &report);
            printf("call %d %a %a %ld %ld %ld %a %a %a %a", (int)status, t, h, report.accepted, report.rejected,
                   report.evaluations, report.reached, h_next, trace.t_last, trace.t_max);
            for (int i = 0; i < problem->n; i++) printf(" %a", x[i]);
            printf("\n");
            if (status != ODE_OK) return 0;
            t = t + h;
        }
    }
    return 0;
}
