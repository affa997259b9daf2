/* L1 fuzzy adaptive controller, docs/model.md section 2 (variant 0), the variants 1-3 of
 * docs/tracking-study.md, variant 4, the linear law that variant 3 reduces to (section 2.6), and
 * variant 5, the gain-adaptive law of section 2.7 (the items of L1Variant, declared in
 * model.toml; law_sample dispatches on them through the generated table L1Variant_TABLE):
 * the discrete-time law at Ts with semi-implicit Euler (estimates first, then predictor and
 * filter with the new estimates). Expressions are written in the evaluation order of
 * controller/l1_fuzzy.py, the reference that the tests hold this code to within 1e-9 V. */
#include <math.h>
#include <stddef.h>
#include <string.h>

/* this model's own generated value references and state first: fmu_core.h needs them */
#include "variables.h"
#include "model.h"
#include "fmu_core.h"
#include "observer.h"

#define PA_PER_BAR 1e5  /* the fuzzy basis and the velocity regression take pressures in bar */

static double clamp(double x, double lo, double hi) { return fmin(fmax(x, lo), hi); }

static const double TWO_PI = 6.283185307179586;  /* M_PI is not ISO C */

/* log mu of the three Gaussian memberships of one input */
static void log_memberships(double x, const double centre[3], double width, double out[3]) {
    for (int i = 0; i < 3; i++) {
        double z = (x - centre[i]) / width;
        out[i] = -0.5 * (z * z);
    }
}

/* The rules are all combinations of three memberships of three inputs: a C99 compile-time check
 * that model.toml declares exactly that many theta elements. */
typedef char n_rules_is_3_cubed[N_RULES == 3 * 3 * 3 ? 1 : -1];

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

/* s and d of sample k from the inputs, with the velocity v_meas (the input v, or its estimate
 * in bench sensing) and the acceleration a_meas; returns s. */
static double sliding_variable(FmuInstance *inst, double v_meas, double a_meas, double *d_out) {
    const double lam = V(lambda), alpha = V(alpha);
    double e = V(y_ref) - V(y);
    double e1 = V(y_ref_d) - v_meas;
    double e2 = V(y_ref_dd) - a_meas;
    double s = e2 + 2.0 * lam * e1 + lam * lam * e;
    *d_out = V(y_ref_ddd) + 2.0 * lam * e2 + lam * lam * e1 + alpha * s;
    return s;
}

/* s, d and the basis phi of sample k from the inputs, with v_meas and a_meas. */
static void sliding_variables(FmuInstance *inst, double v_meas, double a_meas, double *s_out, double *d_out,
                              double phi[N_RULES]) {
    double p_bar = (V(p_P) + V(p_N)) / 2.0 / PA_PER_BAR;
    *s_out = sliding_variable(inst, v_meas, a_meas, d_out);
    fuzzy_basis(inst, inst->data.model.u, p_bar, *d_out, phi);
}

/* e^(-alpha Ts) and Phi = (1 - e^(-alpha Ts))/alpha (Ts for alpha = 0): the exact discretisation
 * of s' = -alpha s + r over one sample with r held, s_k+1 = e^(-alpha Ts) s_k + Phi r_k. */
static void predictor_coefficients(const FmuInstance *inst, double *ea, double *Phi) {
    const double alpha = V(alpha), Ts = V(Ts);
    *ea = exp(-alpha * Ts);
    *Phi = alpha > 0.0 ? (1.0 - *ea) / alpha : Ts;
}

/* One sample of D(s) = (s + z_D)/s^2 (variants 2-6): two forward-Euler integrators x1' = r,
 * x2' = x1; returns the unclamped output gain (x1 + z_D x2) after the sample. The integrators keep
 * the sample only while that output is within u_max (anti-windup: they stop while u is clamped). */
static double filter2_raw(FmuInstance *inst, double r, double gain) {
    ModelState *st = &inst->data.model;
    const double Ts = V(Ts);
    double x1 = st->x1 + Ts * r, x2 = st->x2 + Ts * st->x1;
    double raw = gain * (x1 + V(z_D) * x2);
    if (fabs(raw) <= V(u_max)) {
        st->x1 = x1;
        st->x2 = x2;
    }
    return raw;
}

/* The filter of variants 2-4: u = K_pc D r, clamped to u_max. */
static void filter2(FmuInstance *inst, double r) {
    inst->data.model.u = clamp(filter2_raw(inst, r, V(K_pc)), -V(u_max), V(u_max));
}

/* The gradient laws of docs/model.md (semi-implicit: the new estimates are used at once), clamped.
 * Updates Omega_hat and theta; returns eta = phi . theta_hat. */
static double gradient_laws(FmuInstance *inst, double s_tilde, const double phi[N_RULES]) {
    ModelState *st = &inst->data.model;
    const double Ts = V(Ts), G = V(Gamma), u = st->u;
    double gain = Ts * G * s_tilde, eta = 0.0;
    st->Omega_hat = clamp(st->Omega_hat + Ts * G * s_tilde * u, V(Omega_min), V(Omega_max));
    for (int j = 0; j < N_RULES; j++) {
        st->theta[j] = clamp(st->theta[j] - gain * phi[j], -V(theta_max), V(theta_max));
        eta += phi[j] * st->theta[j];
    }
    return eta;
}

/* The sliding variables of a sample and the prediction error s_tilde = s_hat - s; the predictor
 * starts at the first sample's s. */
static double prediction_error(FmuInstance *inst, double v_meas, double a_meas, double *s, double *d,
                               double phi[N_RULES]) {
    ModelState *st = &inst->data.model;
    sliding_variables(inst, v_meas, a_meas, s, d, phi);
    if (st->first_sample) {
        st->s_hat = *s;
        st->first_sample = 0;
    }
    return st->s_hat - *s;
}

/* The diagnostics every variant with a predictor publishes. */
static void publish(FmuInstance *inst, double s, double d, double s_tilde, double eta, double a_used) {
    V(s) = s;
    V(d) = d;
    V(s_tilde) = s_tilde;
    V(eta) = eta;
    V(a_used) = a_used;
}

/* Variant 0, one sample of the law with the inputs held: u_k -> u_{k+1}. */
static void update(FmuInstance *inst, double v_meas, double a_meas) {
    ModelState *st = &inst->data.model;
    const double alpha = V(alpha), Ts = V(Ts), u = st->u;
    double phi[N_RULES], s, d;

    double s_tilde = prediction_error(inst, v_meas, a_meas, &s, &d, phi);
    double eta = gradient_laws(inst, s_tilde, phi);
    double Omega = st->Omega_hat;
    st->s_hat = st->s_hat + Ts * (-alpha * st->s_hat - Omega * u + eta);
    /* the state clamp of u is both the projection and the anti-windup */
    st->u = clamp(u + Ts * V(K) * (eta - Omega * u), -V(u_max), V(u_max));

    publish(inst, s, d, s_tilde, eta, a_meas);
}

/* Variants 1-3, one sample: the gradient laws of variant 0 plus the piecewise-constant law
 * (Hovakimyan & Cao 2010, sec. 3.3) on the exactly discretised predictor
 * s' = -alpha s + eta + sigma - Omega u: sigma_hat = -Phi^-1 exp(-alpha Ts) s_tilde cancels the
 * prediction error in one sample. Filter: u = K_pc D(s) r, r = eta + sigma_hat - Omega_hat u,
 * with D(s) = 1/s (variant 1) or (s + z_D)/s^2 (variants 2, 3). */
static void update_pc(FmuInstance *inst, int variant, double v_meas, double a_meas) {
    ModelState *st = &inst->data.model;
    const double Ts = V(Ts), Kpc = V(K_pc), u = st->u;
    double ea, Phi, phi[N_RULES], s, d;
    predictor_coefficients(inst, &ea, &Phi);

    double s_tilde = prediction_error(inst, v_meas, a_meas, &s, &d, phi);
    double eta = gradient_laws(inst, s_tilde, phi);
    double sigma = -(ea / Phi) * s_tilde;
    double r = (eta + sigma) - st->Omega_hat * u;
    st->s_hat = ea * st->s_hat + Phi * r;
    if (variant == L1Variant_piecewise_constant)
        st->u = clamp(u + Ts * Kpc * r, -V(u_max), V(u_max));
    else
        filter2(inst, r);

    publish(inst, s, d, s_tilde, eta, a_meas);
    V(sigma_hat) = sigma;
}

/* Variant 4, one sample: variant 3 with the estimates frozen at their start values (Gamma = 0),
 * written as the linear time-invariant law it is (docs/model.md section 2.6). With
 * m = theta_0 - Omega_0 u, the input of the predictor without sigma_hat,
 *     r_k = (e^(-alpha Ts)/Phi) (s_k - e^(-alpha Ts) s_k-1) + (m_k - e^(-alpha Ts) m_k-1)
 * (the sampled (p + alpha) s, plus a term that vanishes with Ts) drives the filter
 * K_pc (p + z_D)/p^2 of variants 2-3; r_0 = m_0, as variant 3's predictor starts at s_0.
 * No predictor, fuzzy basis, sigma_hat or adaptation. */
static void update_linear(FmuInstance *inst, double v_meas, double a_meas) {
    ModelState *st = &inst->data.model;
    double ea, Phi, d;
    predictor_coefficients(inst, &ea, &Phi);
    double s = sliding_variable(inst, v_meas, a_meas, &d);
    double m = V(theta_0) - V(Omega_0) * st->u;
    double r = st->first_sample ? m : (ea / Phi) * (s - ea * st->s_prev) + (m - ea * st->m_prev);
    st->first_sample = 0;
    st->s_prev = s;
    st->m_prev = m;
    filter2(inst, r);

    V(s) = s;
    V(d) = d;
    V(a_used) = a_meas;
}

/* Variant 5, one sample (docs/model.md section 2.7): variant 3's s, basis and piecewise-constant
 * law; Omega_hat by a normalised gradient law on second differences (fresh inputs only) at the
 * rate Omega_rate, which normalises the filter gain K = K_pc Omega_n / Omega_hat; the filter input
 * without the internal -Omega_hat u feedback, r = eta + sigma_hat - e^(-alpha Ts) Omega_hat u_k-1;
 * a probing square wave on u; theta_hat by the gradient law with the gain Omega_rate theta_rate. */
static void update5(FmuInstance *inst, double v_meas, double a_meas) {
    ModelState *st = &inst->data.model;
    const double Ts = V(Ts), G = V(Omega_rate), u = st->u, psi0 = V(psi_0);
    const int N = (int)V(N_probe);
    double ea, Phi, phi[N_RULES], s, d;
    predictor_coefficients(inst, &ea, &Phi);

    double s_tilde = prediction_error(inst, v_meas, a_meas, &s, &d, phi);
    double z = (s - ea * st->s_prev) / Phi;   /* the sampled s' + alpha s over the last step */
    const double Omega_k = st->Omega_hat;     /* the estimate of the last prediction */
    if (st->n_fresh >= 4) {
        double psi = (st->u1 - 2.0 * st->u2) + st->u3;
        double eps = -((z - 2.0 * st->z1) + st->z2) - Omega_k * psi;
        st->Omega_hat = clamp(Omega_k + Ts * G * eps * psi / (psi0 * psi0 + psi * psi), V(Omega_lo), V(Omega_hi));
    }
    const double Omega = st->Omega_hat;
    double gain = Ts * G * V(theta_rate) * s_tilde, eta = 0.0;
    for (int j = 0; j < N_RULES; j++) {
        st->theta[j] = clamp(st->theta[j] - gain * phi[j], -V(theta_max), V(theta_max));
        eta += phi[j] * st->theta[j];
    }
    double sigma = -(ea / Phi) * s_tilde;
    double r = (eta + sigma) - ea * Omega_k * st->u1;
    double K = V(K_pc) * V(Omega_n) / Omega;
    double raw = filter2_raw(inst, K * r, 1.0);   /* the gain K inside the first integrator */
    st->phase = (st->phase + 1) % N;
    double w = st->phase < N / 2 ? V(A_probe) : -V(A_probe);
    st->u = clamp(raw + w, -V(u_max), V(u_max));
    st->s_hat = ea * st->s_hat + Phi * ((eta + sigma) - Omega * u);
    st->z2 = st->z1;
    st->z1 = z;
    st->s_prev = s;
    st->u3 = st->u2;
    st->u2 = st->u1;
    st->u1 = u;

    publish(inst, s, d, s_tilde, eta, a_meas);
    V(sigma_hat) = sigma;
    V(K_eff) = K;
}

/* variant 6's velocity regression: the least squares' singularity guard (its determinant relative
 * to the product of the two regressors' energies) */
#define DET_MIN 1e-9

/* Variant 6's filters: one first-order section each, with c = e^(-w Ts) set at the start. */
static double low_pass(double *state, double c, double in) {
    *state = c * *state + (1.0 - c) * in;
    return *state;
}

static double high_pass(double *in_prev, double *out_prev, double c, double in) {
    *out_prev = c * (*out_prev + (in - *in_prev));
    *in_prev = in;
    return *out_prev;
}

/* Variant 6's high-frequency gain: lock-in of y - y_ref and u at the dither frequency (cos_t,
 * sin_t: the dither's phasor at this sample); lockin_comb = 1 adds a third high-pass and
 * averages the demodulated products over one dither period, whose zeros at the dither's
 * harmonics cancel what the slow motion leaks through the high-passes. */
static void lock_in_gain(FmuInstance *inst, const double x[2], double cos_t, double sin_t) {
    GainEstimator *g = &inst->data.model.est;
    const int comb = (int)V(lockin_comb) == 1, n_hp = comb ? 3 : 2, N = (int)V(dither_N);
    double mag[2];
    for (int i = 0; i < 2; i++) {
        double xf = x[i];
        for (int k = 0; k < n_hp; k++) {
            if (g->n_fresh == 0 && k > 0) g->hp_in[i][k] = xf;
            xf = high_pass(&g->hp_in[i][k], &g->hp_out[i][k], g->c_hp, xf);
        }
        double z[2] = {xf * cos_t, -(xf * sin_t)};
        if (comb)
            for (int c = 0; c < 2; c++) {
                g->comb_sum[i][c] = g->comb_sum[i][c] + (z[c] - g->comb[g->comb_pos][i][c]);
                g->comb[g->comb_pos][i][c] = z[c];
                z[c] = g->comb_sum[i][c] / N;
            }
        double re = low_pass(&g->lock[i][0][0], g->c_lock, z[0]);
        double im = low_pass(&g->lock[i][1][0], g->c_lock, z[1]);
        re = low_pass(&g->lock[i][0][1], g->c_lock, re);
        im = low_pass(&g->lock[i][1][1], g->c_lock, im);
        mag[i] = sqrt(re * re + im * im);
    }
    if (comb) g->comb_pos = (g->comb_pos + 1) % N;
    if (V(dither_A) > 0.0 && mag[1] > 0.0) {
        const double w = TWO_PI / (V(dither_N) * V(Ts));
        g->gain_hf = ((w * w) * w) * (mag[0] / mag[1]);
    }
}

/* Variant 6's velocity gain: regression of the measured velocity on u (and on the pressure
 * rate), all band-passed. */
static void velocity_gain(FmuInstance *inst, double y, double u) {
    GainEstimator *g = &inst->data.model.est;
    const double Ts = V(Ts), dp = (V(p_P) - V(p_N)) / PA_PER_BAR;
    if (g->n_fresh == 0) g->dp_prev = dp;
    const int pressure = (int)V(vel_pressure) == 1, n_signals = pressure ? 3 : 2;
    const double vm[3] = {(y - g->y_prev) / Ts, u, (dp - g->dp_prev) / Ts};
    double vf[3];
    for (int i = 0; i < n_signals; i++) {
        double z = low_pass(&g->vlp[i][0], g->c_vlp, vm[i]);
        z = low_pass(&g->vlp[i][1], g->c_vlp, z);
        if (g->n_fresh == 0) g->vhp_in[i] = z;
        vf[i] = high_pass(&g->vhp_in[i], &g->vhp_out[i], g->c_vhp, z);
    }
    g->P_vu = low_pass(&g->P_vu, g->c_vel, vf[0] * vf[1]);
    g->P_uu = low_pass(&g->P_uu, g->c_vel, vf[1] * vf[1]);
    if (pressure) {
        g->P_vp = low_pass(&g->P_vp, g->c_vel, vf[0] * vf[2]);
        g->P_up = low_pass(&g->P_up, g->c_vel, vf[1] * vf[2]);
        g->P_pp = low_pass(&g->P_pp, g->c_vel, vf[2] * vf[2]);
    }
    /* the slope on u of the two-regressor least squares (Cramer's rule), while the sums are far from
     * singular (a pressure rate with no energy, or one proportional to u, is not); else on u alone:
     * vel_pressure = 0, or pressures that do not move (not connected) */
    const double det = pressure ? g->P_uu * g->P_pp - g->P_up * g->P_up : 0.0;
    if (pressure && det > DET_MIN * g->P_uu * g->P_pp)
        g->gain_vel = (g->P_vu * g->P_pp - g->P_vp * g->P_up) / det;
    else if (g->P_uu > 0.0)
        g->gain_vel = g->P_vu / g->P_uu;
    g->dp_prev = dp;
}

/* Variant 6's hunting floor: the chatter of the law's command (raw, before the dither: its change
 * per sample, low-passed twice at hunt_lp, rms over hunt_tau) and, after the warm-up, the floor
 * that rises to hunt_floor while the chatter exceeds hunt_level and falls back to Omega_lo once it
 * does not. Dry friction's stick-slip puts that chatter at about 5 to 40 Hz; the quantiser's and
 * the noise's lies above the low-passes. */
static void hunting_floor(FmuInstance *inst, double raw, int warm) {
    GainEstimator *g = &inst->data.model.est;
    const double du = g->n_fresh == 0 ? 0.0 : raw - g->raw_prev;
    double z = low_pass(&g->hunt_lp[0], g->c_hunt_lp, du);
    z = low_pass(&g->hunt_lp[1], g->c_hunt_lp, z);
    g->hunt_power = low_pass(&g->hunt_power, g->c_hunt, z * z);
    g->raw_prev = raw;
    if (!warm || !(V(hunt_floor) > V(Omega_lo))) return;
    if (sqrt(g->hunt_power) > V(hunt_level))
        g->floor = V(hunt_floor) - (V(hunt_floor) - g->floor) * g->c_rise;
    else
        g->floor = V(Omega_lo) + (g->floor - V(Omega_lo)) * g->c_fall;
}

/* Variant 6: takes the fresh sample (y, y_ref, and u_k, the command applied over the sample; raw,
 * the law's next command before the dither) into the two gain estimates and the hunting floor,
 * and moves the model gain Omega_hat towards its target (docs/model.md section 2.9): what the
 * accuracy asks for, never below the chatter floor or the hunting floor, within bounds. */
static void estimate_gains(FmuInstance *inst, double u, double raw, double cos_t, double sin_t) {
    ModelState *st = &inst->data.model;
    GainEstimator *g = &st->est;
    const double y = V(y);
    const double x[2] = {y - V(y_ref), u};
    if (g->n_fresh == 0) { /* the filters start at the first sample's values: no start-up step */
        for (int i = 0; i < 2; i++) g->hp_in[i][0] = x[i];
        g->y_prev = y;
    }
    lock_in_gain(inst, x, cos_t, sin_t);
    velocity_gain(inst, y, u);
    const int warm = (double)(g->n_fresh + 1) * V(Ts) > V(gain_warmup);
    hunting_floor(inst, raw, warm);
    g->y_prev = y;
    g->n_fresh++;
    if (warm) {
        double need = fmax(fmax(V(k_vel) * g->gain_vel, V(k_hf) * g->gain_hf), g->floor);
        st->Omega_hat = low_pass(&st->Omega_hat, g->c_model, clamp(need, V(Omega_lo), V(Omega_hi)));
    }
}

/* Variant 6, one sample (docs/model.md section 2.9): variant 4's linear law on s; the command
 * adds a sine dither; on a fresh sample the gain estimates move the model gain that the bench
 * observer uses (observer_input). */
static void update6(FmuInstance *inst, double v_meas, double a_meas, int fresh) {
    ModelState *st = &inst->data.model;
    GainEstimator *g = &st->est;
    const double u = st->u;
    double ea, Phi, d;
    predictor_coefficients(inst, &ea, &Phi);
    double s = sliding_variable(inst, v_meas, a_meas, &d);
    double m = V(theta_0) - V(Omega_0) * u;
    double r = st->first_sample ? m : (ea / Phi) * (s - ea * st->s_prev) + (m - ea * st->m_prev);
    double raw = filter2_raw(inst, r, V(K_pc));
    /* the dither, and the gain estimates from this sample */
    const double theta = TWO_PI * g->phase / V(dither_N);
    const double cos_t = cos(theta), sin_t = sin(theta);
    if (fresh) estimate_gains(inst, u, raw, cos_t, sin_t);
    g->phase = (g->phase + 1) % (int)V(dither_N);
    double w = V(dither_A) * sin(TWO_PI * g->phase / V(dither_N));
    st->u = clamp(raw + w, -V(u_max), V(u_max));
    st->first_sample = 0;
    st->s_prev = s;
    st->m_prev = m;

    V(s) = s;
    V(d) = d;
    V(a_used) = a_meas;
    V(gain_hf) = g->gain_hf;
    V(gain_vel) = g->gain_vel;
    V(chatter) = sqrt(g->hunt_power);
    V(Omega_floor) = g->floor;
}

/* The lock-in's ring ends FmuData (model.h); a step writes its first dither_N entries when
 * variant 6 averages over a dither period (lockin_comb = 1), none otherwise. */
typedef char ring_ends_the_data[offsetof(FmuData, model.est.comb) + sizeof(((FmuData *)0)->model.est.comb) ==
                                        sizeof(FmuData) ? 1 : -1];

size_t model_step_extent(const FmuInstance *inst) {
    const int ring = (int)V(variant) == L1Variant_bench_adaptive && (int)V(lockin_comb) == 1;
    const size_t used = ring ? (size_t)V(dither_N) : 0;
    return offsetof(FmuData, model.est.comb) + used * sizeof inst->data.model.est.comb[0];
}

FmuStatus model_check_parameters(FmuInstance *inst) {
    FMU_REQUIRE_PARAMETERS(V(Omega_min) > 0.0 && V(Omega_min) <= V(Omega_0) && V(Omega_0) <= V(Omega_max),
            "need 0 < Omega_min <= Omega_0 <= Omega_max (got %g, %g, %g)", V(Omega_min), V(Omega_0), V(Omega_max));
    FMU_REQUIRE_PARAMETERS(fabs(V(theta_0)) <= V(theta_max), "|theta_0| = %g exceeds theta_max = %g", fabs(V(theta_0)), V(theta_max));
    FMU_REQUIRE_PARAMETERS(V(u_max) > 0.0, "u_max = %g must be positive", V(u_max));
    FMU_REQUIRE_PARAMETERS(V(Ts) > 0.0, "Ts = %g must be positive", V(Ts));
    FMU_REQUIRE_PARAMETERS(V(w_u) > 0.0 && V(w_p) > 0.0 && V(w_d) > 0.0, "the membership widths w_u, w_p, w_d must be positive");
    FMU_REQUIRE_PARAMETERS(V(w_beta) >= 0.0, "w_beta = %g must not be negative", V(w_beta));
    /* the core admits only L1Variant's items; this guards the index of the dispatch table */
    FMU_REQUIRE_PARAMETERS(V(variant) >= 0.0 && V(variant) < L1Variant_COUNT, "variant = %g is not an item of L1Variant",
            V(variant));
    FMU_REQUIRE_PARAMETERS(V(Omega_lo) > 0.0 && V(Omega_lo) <= V(Omega_n) && V(Omega_n) <= V(Omega_hi),
            "need 0 < Omega_lo <= Omega_n <= Omega_hi (got %g, %g, %g)", V(Omega_lo), V(Omega_n), V(Omega_hi));
    FMU_REQUIRE_PARAMETERS(V(psi_0) > 0.0, "psi_0 = %g must be positive", V(psi_0));
    FMU_REQUIRE_PARAMETERS(V(sensing) == 0.0 || V(sensing) == 1.0, "sensing = %g is not 0 (exact) or 1 (bench)", V(sensing));
    /* variant 6's estimates set the bench observer's model gain: on exact v and a they would act on nothing */
    FMU_REQUIRE_PARAMETERS((int)V(variant) != L1Variant_bench_adaptive || V(sensing) == 1.0,
            "variant 6 (bench_adaptive) needs sensing = 1 (bench): with exact v and a (sensing = 0) take a variant 0-5");
    FMU_REQUIRE_PARAMETERS(V(obs_input) == 0.0 || V(obs_input) == 1.0,
            "obs_input = %g is not 0 (the command u) or 1 (the pressure force)", V(obs_input));
    FMU_REQUIRE_PARAMETERS(V(obs_w0) > 0.0 && V(obs_w0) * V(Ts) < 700.0, "obs_w0 = %g must be positive (and obs_w0 Ts < 700)", V(obs_w0));
    FMU_REQUIRE_PARAMETERS(V(S_n) > 0.0 && V(M_n) > 0.0, "S_n = %g and M_n = %g must be positive", V(S_n), V(M_n));
    FMU_REQUIRE_PARAMETERS(V(lockin_tau) > 0.0 && V(vel_tau) > 0.0 && V(model_tau) > 0.0,
            "lockin_tau, vel_tau and model_tau must be positive (got %g, %g, %g)", V(lockin_tau), V(vel_tau), V(model_tau));
    FMU_REQUIRE_PARAMETERS(V(hunt_lp) > 0.0 && V(hunt_tau) > 0.0 && V(hunt_rise) > 0.0 && V(hunt_fall) > 0.0,
            "hunt_lp, hunt_tau, hunt_rise and hunt_fall must be positive (got %g, %g, %g, %g)", V(hunt_lp), V(hunt_tau),
            V(hunt_rise), V(hunt_fall));
    /* the core's range check guards the set calls; this one guards the ring of the lock-in's average */
    FMU_REQUIRE_PARAMETERS(V(dither_N) >= 4.0 && V(dither_N) <= MAX_dither_N, "dither_N = %g must be in 4 .. %d",
            V(dither_N), MAX_dither_N);
    FMU_REQUIRE_PARAMETERS(V(N_probe) >= 2.0 && fmod(V(N_probe), 2.0) == 0.0, "N_probe = %g must be even and at least 2", V(N_probe));
    return FMU_OK;
}

FmuStatus model_initialize(FmuInstance *inst) {
    ModelState *st = &inst->data.model;
    st->u = 0.0;
    st->s_hat = 0.0;
    st->Omega_hat = (int)V(variant) == L1Variant_gain_adaptive ? V(Omega_n) : V(Omega_0);
    for (int j = 0; j < N_RULES; j++) st->theta[j] = V(theta_0);
    st->first_sample = 1;
    st->x1 = st->x2 = 0.0;
    st->v_prev = st->a_prev = st->beta = 0.0;
    st->h_prev = 0.0;
    st->s_prev = st->m_prev = 0.0;
    st->z1 = st->z2 = 0.0;
    st->u1 = st->u2 = st->u3 = 0.0;
    st->n_fresh = 0;
    st->phase = 0;
    memset(&st->est, 0, sizeof st->est);
    memset(&st->watch, 0, sizeof st->watch);
    st->est.c_hp = exp(-V(lockin_hp) * V(Ts));
    st->est.c_lock = exp(-V(Ts) / V(lockin_tau));
    st->est.c_vlp = exp(-V(vel_lp) * V(Ts));
    st->est.c_vhp = exp(-V(vel_hp) * V(Ts));
    st->est.c_vel = exp(-V(Ts) / V(vel_tau));
    st->est.c_model = exp(-V(Ts) / V(model_tau));
    st->est.c_hunt_lp = exp(-V(hunt_lp) * V(Ts));
    st->est.c_hunt = exp(-V(Ts) / V(hunt_tau));
    st->est.c_rise = exp(-V(Ts) / V(hunt_rise));
    st->est.c_fall = exp(-V(Ts) / V(hunt_fall));
    st->est.floor = V(Omega_lo);
    if ((int)V(variant) == L1Variant_bench_adaptive) st->Omega_hat = V(Omega_n);
    if (observer_init(&st->obs, V(obs_w0), V(Ts), (int)V(obs_input) == 1 ? 2 : 3) != 0) {
        fmu_log(inst, FMU_ERROR, "logStatusError", "the observer cannot be set up for obs_w0 = %g, Ts = %g", V(obs_w0), V(Ts));
        return FMU_ERROR;
    }
    V(v_est) = V(a_est) = 0.0;
    V(s) = V(s_tilde) = V(d) = V(eta) = V(sigma_hat) = V(K_eff) = 0.0;
    V(a_used) = V(beta) = 0.0;
    V(gain_hf) = V(gain_vel) = 0.0;
    V(chatter) = 0.0;
    V(Omega_floor) = V(Omega_lo);
    return FMU_OK;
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

/* The known input of the observer over the next sample (observer.h): the command u_k it holds
 * (m = 3) or the pressure force per unit mass (m = 2). */
static double observer_input(const FmuInstance *inst, double u) {
    const Observer *obs = &inst->data.model.obs;
    if ((int)V(obs_input) == 1) return V(S_n) * (V(p_P) - V(p_N)) / V(M_n);
    /* the nominal linearised plant: y^(3) = Omega_n u - obs_k y' - obs_c y'' + f; variant 6 puts
     * its model gain Omega_hat in place of Omega_n */
    const double gain = (int)V(variant) == L1Variant_bench_adaptive ? inst->data.model.Omega_hat : V(Omega_n);
    return gain * u - V(obs_k) * obs->x[1] - V(obs_c) * obs->x[2];
}

/* Variants 3-5: the sample-mean acceleration correction beta of the communication step that just
 * ended, from v and a at the consecutive communication points t_k-1 and t_k. Over [t_k-1, t_k]
 * the mean of a is (v_k - v_k-1)/h_k-1 exactly; its excess over the trapezoid (a_k-1 + a_k)/2 of
 * the two samples is the jump that a zero-order-held force input causes at each communication
 * point. beta = 0 at the first communication point; held over the h/Ts samples. beta is a slowly
 * varying bias (the force's change per step over 2M) but the difference quotient has gain 1/h on
 * noise in v: a first-order low-pass at w_beta (exact at h_k-1; w_beta = 0: unfiltered) averages
 * it. Bench sensing has no sampled a to correct: beta stays 0 there. */
static void update_beta(FmuInstance *inst, double h) {
    ModelState *st = &inst->data.model;
    double raw = st->h_prev > 0.0 ? (V(v) - st->v_prev) / st->h_prev - (st->a_prev + V(a)) / 2.0 : 0.0;
    if (V(w_beta) > 0.0) {
        double eb = exp(-V(w_beta) * st->h_prev);
        raw = eb * st->beta + (1.0 - eb) * raw;
    }
    st->beta = raw;
    st->v_prev = V(v);
    st->a_prev = V(a);
    st->h_prev = h;
    V(beta) = st->beta;
}

/* One sample of each item of L1Variant, with the velocity and acceleration it is given. */
typedef void (*LawSample)(FmuInstance *inst, double v_meas, double a_meas);
static void law_paper_literal(FmuInstance *inst, double v, double a) { update(inst, v, a); }
static void law_piecewise_constant(FmuInstance *inst, double v, double a) { update_pc(inst, 1, v, a); }
static void law_second_order_filter(FmuInstance *inst, double v, double a) { update_pc(inst, 2, v, a); }
static void law_sample_mean_acceleration(FmuInstance *inst, double v, double a) { update_pc(inst, 3, v, a); }
static void law_linear(FmuInstance *inst, double v, double a) { update_linear(inst, v, a); }
static void law_gain_adaptive(FmuInstance *inst, double v, double a) { update5(inst, v, a); }
/* variant 6's estimates take only fresh samples: those of one-sample communication steps */
static void law_bench_adaptive(FmuInstance *inst, double v, double a) { update6(inst, v, a, inst->data.model.n_fresh > 0); }
/* generated from model.toml: one entry per item, so a new item does not compile without its law */
static const LawSample LAW_SAMPLE[L1Variant_COUNT] = L1Variant_TABLE(law);

/* Whether the variant corrects the sampled acceleration with beta (variants 3-5). */
static int corrects_acceleration(int variant) {
    return variant == L1Variant_sample_mean_acceleration || variant == L1Variant_linear ||
           variant == L1Variant_gain_adaptive;
}

/* Exact sensing: one warning if v and a stay unset while y moves (wiring_watch.h). */
static void warn_if_unconnected(FmuInstance *inst) {
    const double moved = wiring_watch_step(&inst->data.model.watch, V(y), V(v), V(a));
    if (moved > 0.0)
        fmu_log(inst, FMU_WARNING, "logStatusWarning",
                "sensing = 0 (exact) takes the plant's v and a as inputs, but they are still 0 while y has moved by "
                "%g m: connect v and a, or set sensing = 1 (bench: v and a estimated from y)", moved);
}

FmuStatus model_do_step(FmuInstance *inst, double t, double h) {
    const long n = fmu_step_samples(inst); /* h = n Ts, checked by the core */
    (void)t;
    ModelState *st = &inst->data.model;
    const int variant = (int)V(variant), bench = (int)V(sensing) == 1;
    if (!bench) warn_if_unconnected(inst);
    if (corrects_acceleration(variant) && !bench) update_beta(inst, h);
    if (variant == L1Variant_gain_adaptive) /* the gain law needs fresh inputs at every sample: one-sample steps only */
        st->n_fresh = n == 1 ? (st->n_fresh < 4 ? st->n_fresh + 1 : 4) : 0;
    if (variant == L1Variant_bench_adaptive) /* its estimates likewise: n_fresh > 0 marks a one-sample step */
        st->n_fresh = n == 1;
    if (bench) /* the measurement is fresh at the first sample of the step only */
        observer_correct(&st->obs, V(y));
    for (long k = 0; k < n; k++) {
        double v_meas = V(v), a_meas = corrects_acceleration(variant) ? V(a) + st->beta : V(a);
        if (bench) { /* obs_input = 1: z3 is the acceleration beside the pressure force's */
            v_meas = st->obs.x[1];
            a_meas = (int)V(obs_input) == 1 ? observer_input(inst, st->u) + st->obs.x[2] : st->obs.x[2];
        }
        const double u_held = st->u;
        V(v_est) = bench ? v_meas : 0.0;
        V(a_est) = bench ? a_meas : 0.0;
        LAW_SAMPLE[variant](inst, v_meas, a_meas);
        if (bench) observer_predict(&st->obs, observer_input(inst, u_held));
    }
    return FMU_OK;
}
