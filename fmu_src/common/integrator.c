/* Dormand-Prince 5(4) with adaptive steps: see integrator.h. The expressions keep the order of
 * evaluation of the plant's original integrator, so that its results stay bit-identical. */
#include <math.h>
#include <string.h>

#include "integrator.h"

/* Butcher tableau (Dormand & Prince 1980); prefixed because the FMUs amalgamate all C files
 * into one translation unit. */
static const double DP_C2 = 1.0 / 5, DP_C3 = 3.0 / 10, DP_C4 = 4.0 / 5, DP_C5 = 8.0 / 9;
static const double DP_A21 = 1.0 / 5;
static const double DP_A31 = 3.0 / 40, DP_A32 = 9.0 / 40;
static const double DP_A41 = 44.0 / 45, DP_A42 = -56.0 / 15, DP_A43 = 32.0 / 9;
static const double DP_A51 = 19372.0 / 6561, DP_A52 = -25360.0 / 2187, DP_A53 = 64448.0 / 6561,
                    DP_A54 = -212.0 / 729;
static const double DP_A61 = 9017.0 / 3168, DP_A62 = -355.0 / 33, DP_A63 = 46732.0 / 5247, DP_A64 = 49.0 / 176,
                    DP_A65 = -5103.0 / 18656;
static const double DP_B1 = 35.0 / 384, DP_B3 = 500.0 / 1113, DP_B4 = 125.0 / 192, DP_B5 = -2187.0 / 6784,
                    DP_B6 = 11.0 / 84;
/* difference between the 5th- and the embedded 4th-order weights */
static const double DP_E1 = 71.0 / 57600, DP_E3 = -71.0 / 16695, DP_E4 = 71.0 / 1920, DP_E5 = -17253.0 / 339200,
                    DP_E6 = 22.0 / 525, DP_E7 = -1.0 / 40;

OdeStatus ode_dopri5(const OdeProblem *problem, double t0, double h, double *x, double *h_next,
                     double *work, OdeReport *report) {
    const int n = problem->n;
    const double rtol = problem->rel_tol;
    const double *nominal = problem->nominal;
    void *ctx = problem->context;
    double *k1 = work, *k2 = work + n, *k3 = work + 2 * n, *k4 = work + 3 * n, *k5 = work + 4 * n,
           *k6 = work + 5 * n, *k7 = work + 6 * n, *xs = work + 7 * n, *xn = work + 8 * n;
    double done = 0.0, dt = *h_next > 0.0 ? *h_next : fmin(h, problem->h_init);
    long accepted = 0, rejected = 0, evaluations = 1;
    OdeStatus status = ODE_OK;
    problem->rhs(ctx, t0, x, k1);
    for (long steps = 0; done < h; steps++) {
        if (steps >= problem->max_steps || dt < 1e-14 * h) {
            status = steps >= problem->max_steps ? ODE_TOO_MANY_STEPS : ODE_STEP_TOO_SMALL;
            break;
        }
        int last = done + dt >= h * (1.0 - 1e-12);
        double step = last ? h - done : dt;
        double end = last ? h : done + step; /* lands on h exactly, whatever done + step rounds to */
        int i;
        for (i = 0; i < n; i++) xs[i] = x[i] + step * DP_A21 * k1[i];
        problem->rhs(ctx, t0 + (done + DP_C2 * step), xs, k2);
        for (i = 0; i < n; i++) xs[i] = x[i] + step * (DP_A31 * k1[i] + DP_A32 * k2[i]);
        problem->rhs(ctx, t0 + (done + DP_C3 * step), xs, k3);
        for (i = 0; i < n; i++) xs[i] = x[i] + step * (DP_A41 * k1[i] + DP_A42 * k2[i] + DP_A43 * k3[i]);
        problem->rhs(ctx, t0 + (done + DP_C4 * step), xs, k4);
        for (i = 0; i < n; i++)
            xs[i] = x[i] + step * (DP_A51 * k1[i] + DP_A52 * k2[i] + DP_A53 * k3[i] + DP_A54 * k4[i]);
        problem->rhs(ctx, t0 + (done + DP_C5 * step), xs, k5);
        for (i = 0; i < n; i++)
            xs[i] = x[i] + step * (DP_A61 * k1[i] + DP_A62 * k2[i] + DP_A63 * k3[i] + DP_A64 * k4[i] + DP_A65 * k5[i]);
        problem->rhs(ctx, t0 + end, xs, k6);
        for (i = 0; i < n; i++)
            xn[i] = x[i] + step * (DP_B1 * k1[i] + DP_B3 * k3[i] + DP_B4 * k4[i] + DP_B5 * k5[i] + DP_B6 * k6[i]);
        problem->rhs(ctx, t0 + end, xn, k7);
        evaluations += 6;
        double err = 0.0;
        for (i = 0; i < n; i++) {
            double e = step * (DP_E1 * k1[i] + DP_E3 * k3[i] + DP_E4 * k4[i] + DP_E5 * k5[i] + DP_E6 * k6[i] + DP_E7 * k7[i]);
            double scale = rtol * (nominal[i] + fmax(fabs(x[i]), fabs(xn[i])));
            err += (e / scale) * (e / scale);
        }
        err = sqrt(err / n);
        if (!isfinite(err)) err = 1e10; /* e.g. a trial stage outside the domain of f: retry smaller */
        double factor = err > 0.0 ? 0.9 * pow(err, -0.2) : 5.0;
        factor = fmin(fmax(factor, 0.2), 5.0);
        if (err <= 1.0) {
            double *k = k1;
            memcpy(x, xn, (size_t)n * sizeof *x);
            k1 = k7; /* first same as last: f at the new point is the next step's first stage */
            k7 = k;
            done = end;
            accepted++;
            if (!last || step >= dt) dt = step * factor; /* a step cut short to land on h keeps the proposal */
            if (problem->watch && problem->watch(ctx, t0 + done, x)) {
                status = ODE_STOPPED;
                break;
            }
        } else {
            dt = step * fmin(factor, 1.0);
            rejected++;
        }
    }
    if (status == ODE_OK || status == ODE_STOPPED) *h_next = dt;
    if (report) {
        report->accepted = accepted;
        report->rejected = rejected;
        report->evaluations = evaluations;
        report->reached = done;
        report->step = dt;
    }
    return status;
}
