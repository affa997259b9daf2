/* L1 fuzzy adaptive controller, MODEL.md section 2: the discrete-time law at Ts with
 * semi-implicit Euler (estimates first, then predictor and filter with the new estimates).
 * Expressions are written in the evaluation order of controller/l1_fuzzy.py, the reference
 * that the tests hold this code to within 1e-9 V. */
#include <math.h>

#include "fmu_framework.h"

static double clamp(double x, double lo, double hi) { return fmin(fmax(x, lo), hi); }

/* log mu of the three Gaussian memberships of one input */
static void log_memberships(double x, const double centre[3], double width, double out[3]) {
    for (int i = 0; i < 3; i++) {
        double z = (x - centre[i]) / width;
        out[i] = -0.5 * (z * z);
    }
}

/* The 27 normalised basis functions, rule j = 9*i_u + 3*i_p + i_d. Normalising with the
 * largest exponent (log space) keeps the sum >= 1, so far-away inputs never give 0/0. */
static void fuzzy_basis(const FmuInstance *inst, double p_u, double p_bar, double d, double phi[N_RULES]) {
    const double cu[3] = {V(c_u_1), V(c_u_2), V(c_u_3)};
    const double cp[3] = {V(c_p_1), V(c_p_2), V(c_p_3)};
    const double cd[3] = {V(c_d_1), V(c_d_2), V(c_d_3)};
    double lu[3], lp[3], ld[3], largest = -INFINITY, total;
    log_memberships(p_u, cu, V(w_u), lu);
    log_memberships(p_bar, cp, V(w_p), lp);
    log_memberships(d, cd, V(w_d), ld);
    for (int j = 0; j < N_RULES; j++) {
        phi[j] = (lu[j / 9] + lp[(j / 3) % 3]) + ld[j % 3];
        if (phi[j] > largest) largest = phi[j];
    }
    for (int j = 0; j < N_RULES; j++) phi[j] = exp(phi[j] - largest);
    total = phi[0];
    for (int j = 1; j < N_RULES; j++) total = total + phi[j];
    for (int j = 0; j < N_RULES; j++) phi[j] = phi[j] / total;
}

static double theta_norm(const double theta[N_RULES]) {
    double sum = 0.0;
    for (int j = 0; j < N_RULES; j++) sum += theta[j] * theta[j];
    return sqrt(sum);
}

/* One sample of the law with the inputs held: u_k -> u_{k+1}. */
static void update(FmuInstance *inst) {
    ModelState *st = &inst->data.model;
    const double lam = V(lambda), alpha = V(alpha), Ts = V(Ts), G = V(Gamma), u = st->u;
    double phi[N_RULES];

    double e = V(y_ref) - V(y);
    double e1 = V(y_ref_d) - V(v);
    double e2 = V(y_ref_dd) - V(a);
    double s = e2 + 2.0 * lam * e1 + lam * lam * e;
    double d = V(y_ref_ddd) + 2.0 * lam * e2 + lam * lam * e1 + alpha * s;
    double p_bar = (V(p_P) + V(p_N)) / 2.0 / 1e5;
    fuzzy_basis(inst, u, p_bar, d, phi);

    if (st->first_sample) {
        st->s_hat = s;
        st->first_sample = 0;
    }
    double s_tilde = st->s_hat - s;
    double Omega = clamp(st->Omega_hat + Ts * G * s_tilde * u, V(Omega_min), V(Omega_max));
    double gain = Ts * G * s_tilde, eta = 0.0;
    for (int j = 0; j < N_RULES; j++) {
        st->theta[j] = clamp(st->theta[j] - gain * phi[j], -V(theta_max), V(theta_max));
        eta += phi[j] * st->theta[j];
    }
    st->s_hat = st->s_hat + Ts * (-alpha * st->s_hat - Omega * u + eta);
    /* the state clamp of u is both the projection and the anti-windup */
    st->u = clamp(u + Ts * V(K) * (eta - Omega * u), -V(u_max), V(u_max));
    st->Omega_hat = Omega;

    V(s) = s;
    V(d) = d;
    V(s_tilde) = s_tilde;
    V(eta) = eta;
}

#define REQUIRE(cond, ...)                                                                          \
    do {                                                                                            \
        if (!(cond)) {                                                                              \
            fmu_log(inst, fmi2Error, "logStatusError", "fmi2ExitInitializationMode: " __VA_ARGS__); \
            return fmi2Error;                                                                       \
        }                                                                                           \
    } while (0)

fmi2Status model_check_parameters(FmuInstance *inst) {
    REQUIRE(V(Omega_min) > 0.0 && V(Omega_min) <= V(Omega_0) && V(Omega_0) <= V(Omega_max),
            "need 0 < Omega_min <= Omega_0 <= Omega_max (got %g, %g, %g)", V(Omega_min), V(Omega_0), V(Omega_max));
    REQUIRE(fabs(V(theta_0)) <= V(theta_max), "|theta_0| = %g exceeds theta_max = %g", fabs(V(theta_0)), V(theta_max));
    REQUIRE(V(u_max) > 0.0, "u_max = %g must be positive", V(u_max));
    REQUIRE(V(Ts) > 0.0, "Ts = %g must be positive", V(Ts));
    REQUIRE(V(w_u) > 0.0 && V(w_p) > 0.0 && V(w_d) > 0.0, "the membership widths w_u, w_p, w_d must be positive");
    return fmi2OK;
}

fmi2Status model_initialize(FmuInstance *inst) {
    ModelState *st = &inst->data.model;
    st->u = 0.0;
    st->s_hat = 0.0;
    st->Omega_hat = V(Omega_0);
    for (int j = 0; j < N_RULES; j++) st->theta[j] = V(theta_0);
    st->first_sample = 1;
    V(s) = V(s_tilde) = V(d) = V(eta) = 0.0;
    return fmi2OK;
}

void model_update_outputs(FmuInstance *inst) {
    const ModelState *st = &inst->data.model;
    double *theta_out = &inst->data.values[VR_theta_1];
    V(u) = st->u;
    V(s_hat) = st->s_hat;
    V(Omega_hat) = st->Omega_hat;
    for (int j = 0; j < N_RULES; j++) theta_out[j] = st->theta[j];
    V(theta_norm) = theta_norm(st->theta);
}

fmi2Status model_do_step(FmuInstance *inst, double t, double h) {
    long n;
    (void)t;
    if (fmu_samples_in_step(inst, h, V(Ts), &n) != fmi2OK) return fmi2Error;
    for (long k = 0; k < n; k++) update(inst);
    return fmi2OK;
}
