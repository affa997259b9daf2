/* Electropneumatic actuator, docs/model.md section 1: chambers, ISO 6358 servo-valve, motion with
 * viscous and dry friction and end stops. In co-simulation it is integrated inside each
 * communication step by the shared adaptive Dormand-Prince 5(4) integrator
 * (common/integrator.c), with u and F_ext each held or, when the host gave its derivatives for
 * the step, following its Taylor polynomial; in Model Exchange the host integrates the state derivatives
 * (der_*) of the same right-hand side. Partial derivatives are exact: a forward-mode (dual
 * number) twin of the right-hand side (section "tangents" below).
 * The parameters are read from the variable table at every step (nothing derived from them is
 * cached), so a tunable parameter set between steps takes effect in the next step. */
#include <math.h>

/* this model's own generated value references and state first: fmu_core.h needs them */
#include "variables.h"
#include "model.h"
#include "fmu_core.h"
#include "integrator.h"

enum { Y, VEL, PP, PN, N_STATES };

/* The parameters as the equations use them (read from the variable table once per step). */
typedef struct {
    double M, S, V0, b_v, k, r, T, p_s, p_e, C_max, C_leak, b_crit, x_lam, u_max, y_stop, k_stop, d_stop;
    double F_c, F_s, v_s, v_t;
    double density_factor; /* rho0 * sqrt(T0 / T) */
} Plant;

static Plant plant_from(const FmuInstance *inst) {
    Plant p = {V(M), V(S), V(V0), V(b_v), V(k), V(r), V(T), V(p_s), V(p_e), V(C_max), V(C_leak), V(b_crit),
               V(x_lam), V(u_max), V(y_stop), V(k_stop), V(d_stop), V(F_c), V(F_s), V(v_s), V(v_t), 0.0};
    p.density_factor = V(rho0) * sqrt(V(T0) / p.T);
    return p;
}

/* --- servo-valve --------------------------------------------------------------------------- */

/* ISO 6358 flow function of the pressure ratio x = pd/pu: choked, subsonic ellipse, then a
 * straight line to 0 at x = 1 so that the flow stays Lipschitz near equal pressures. */
static double flow_function(double x, double b_crit, double x_lam) {
    if (x <= b_crit) return 1.0;
    if (x <= x_lam) {
        double z = (x - b_crit) / (1.0 - b_crit);
        return sqrt(1.0 - z * z);
    }
    double z = (x_lam - b_crit) / (1.0 - b_crit);
    return sqrt(1.0 - z * z) * (1.0 - x) / (1.0 - x_lam);
}

/* Signed mass flow from p1 to p2 through a path of sonic conductance C. */
static double orifice_flow(double C, double p1, double p2, const Plant *p) {
    double pu = p1 >= p2 ? p1 : p2, pd = p1 >= p2 ? p2 : p1;
    if (pu <= 0.0) return 0.0;
    double m = C * pu * p->density_factor * flow_function(pd / pu, p->b_crit, p->x_lam);
    return p1 >= p2 ? m : -m;
}

static void valve_flows(double u, double pP, double pN, const Plant *p, double *qP, double *qN) {
    double uc = fmin(fmax(u, -p->u_max), p->u_max);
    double A = p->C_max * fmax(uc, 0.0) / p->u_max + p->C_leak;  /* supply->P and N->exhaust */
    double B = p->C_max * fmax(-uc, 0.0) / p->u_max + p->C_leak; /* P->exhaust and supply->N */
    *qP = orifice_flow(A, p->p_s, pP, p) - orifice_flow(B, pP, p->p_e, p);
    *qN = orifice_flow(B, p->p_s, pN, p) - orifice_flow(A, pN, p->p_e, p);
}

/* The pressure in (p_e, p_s) where chamber P's leakage in and out balance at u = 0. The balance
 * is monotone in p, so bisection converges to the last bit without tuning. */
static double rest_pressure(const Plant *p) {
    double lo = p->p_e, hi = p->p_s, qP, qN;
    for (int i = 0; i < 200 && hi - lo > 0.0; i++) {
        double mid = 0.5 * (lo + hi);
        if (mid <= lo || mid >= hi) break;
        valve_flows(0.0, mid, mid, p, &qP, &qN);
        if (qP > 0.0) lo = mid; else hi = mid;
    }
    return 0.5 * (lo + hi);
}

/* --- motion ----------------------------------------------------------------------------------- */

static double end_stop_force(double y, double v, int contact, const Plant *p) {
    if (contact == 0) return 0.0;
    return -p->k_stop * (y - contact * p->y_stop) - p->d_stop * v;
}

/* Dry friction: Coulomb level F_c, Stribeck peak F_s at rest, sign(v) regularised by tanh(v/v_t).
 * Without it (F_c = F_s = 0) exactly 0, so the force balance is bit for bit the frictionless one. */
static double friction_force(double v, const Plant *p) {
    if (p->F_c == 0.0 && p->F_s == 0.0) return 0.0;
    double r = v / p->v_s;
    return (p->F_c + (p->F_s - p->F_c) * exp(-r * r)) * tanh(v / p->v_t);
}

static double acceleration(const double x[N_STATES], double F_ext, int contact, const Plant *p) {
    return (p->S * (x[PP] - x[PN]) - p->b_v * x[VEL] - friction_force(x[VEL], p) - F_ext +
            end_stop_force(x[Y], x[VEL], contact, p)) / p->M;
}

/* The end-stop relation: +1 against the upper stop, -1 against the lower, 0 free. Off a stop it
 * is the sign of the event indicators z_stop_up = y_stop - y and z_stop_down = y + y_stop (FMI's
 * relation z > 0: free). Exactly on a stop (z = 0) it is the side the motion enters: contact
 * when moving into the stop, or at rest and pushed into it; free when leaving it. So the
 * indicator leaves 0 to the side the relation already holds: a piston starting on a stop gets
 * its contact, and a host whose root finder stops exactly on z = 0 (CVODE does) needs no second
 * event to let it go. Co-simulation evaluates it at every point; Model Exchange keeps it frozen in
 * Continuous-Time Mode (ModelState.stop_contact). */
static int stop_contact(const double x[N_STATES], double F_ext, const Plant *p) {
    const double z_up = p->y_stop - x[Y], z_down = x[Y] + p->y_stop;
    if (z_up < 0.0) return 1;
    if (z_down < 0.0) return -1;
    if (z_up > 0.0 && z_down > 0.0) return 0;
    const int side = z_up == 0.0 ? 1 : -1;
    /* at v = 0 the contact force is 0 either way: the free acceleration says where it goes */
    double into = side * x[VEL];
    if (into == 0.0) into = side * acceleration(x, F_ext, 0, p);
    return into >= 0.0 ? side : 0;
}

static void rhs(const double x[N_STATES], double u, double F_ext, int contact, const Plant *p, double dx[N_STATES]) {
    double qP, qN, rT = p->r * p->T;
    double VP = p->V0 + p->S * x[Y], VN = p->V0 - p->S * x[Y];
    valve_flows(u, x[PP], x[PN], p, &qP, &qN);
    dx[Y] = x[VEL];
    dx[VEL] = acceleration(x, F_ext, contact, p);
    dx[PP] = p->k * rT / VP * (qP - p->S * x[PP] * x[VEL] / rT);
    dx[PN] = p->k * rT / VN * (qN + p->S * x[PN] * x[VEL] / rT);
}

/* --- tangents: the right-hand side in forward mode -------------------------------------------
 * Each function below is the one above it evaluated on dual numbers (value, tangent along one
 * direction of the inputs and states; the parameters are constants): the tangents are the exact
 * directional derivatives of the double functions, on the side of a branch (regime of the
 * flow function, end stop, clamp of u) that the value takes. Compared with central finite
 * differences in tests/test_model_exchange.py. */

typedef struct {
    double v, d;
} Dual;

static Dual dual(double v, double d) {
    Dual r = {v, d};
    return r;
}
static Dual d_add(Dual a, Dual b) { return dual(a.v + b.v, a.d + b.d); }
static Dual d_sub(Dual a, Dual b) { return dual(a.v - b.v, a.d - b.d); }
static Dual d_mul(Dual a, Dual b) { return dual(a.v * b.v, a.d * b.v + a.v * b.d); }
static Dual d_scale(double c, Dual a) { return dual(c * a.v, c * a.d); }
static Dual d_div(Dual a, Dual b) {
    double q = a.v / b.v;
    return dual(q, (a.d - q * b.d) / b.v);
}
static Dual d_sqrt(Dual a) {
    double r = sqrt(a.v);
    return dual(r, r > 0.0 ? a.d / (2.0 * r) : 0.0);
}
static Dual d_exp(Dual a) {
    double e = exp(a.v);
    return dual(e, e * a.d);
}
static Dual d_tanh(Dual a) {
    double t = tanh(a.v);
    return dual(t, (1.0 - t * t) * a.d);
}

/* The tunable parameters with their tangents (the seeds on them: FMI 3.0's knowns include the
 * tunable parameters); the fixed ones enter as constants (Plant). */
typedef struct {
    Dual M, b_v, p_s, p_e, C_max, C_leak, u_max, k_stop, d_stop, F_c, F_s, v_s, v_t;
} Tunables;

static Tunables tunables_from(const Plant *p, const double seed[N_VARIABLES]) {
    Tunables q = {dual(p->M, seed[VR_M]),         dual(p->b_v, seed[VR_b_v]),       dual(p->p_s, seed[VR_p_s]),
                  dual(p->p_e, seed[VR_p_e]),     dual(p->C_max, seed[VR_C_max]),   dual(p->C_leak, seed[VR_C_leak]),
                  dual(p->u_max, seed[VR_u_max]), dual(p->k_stop, seed[VR_k_stop]), dual(p->d_stop, seed[VR_d_stop]),
                  dual(p->F_c, seed[VR_F_c]),     dual(p->F_s, seed[VR_F_s]),       dual(p->v_s, seed[VR_v_s]),
                  dual(p->v_t, seed[VR_v_t])};
    return q;
}

static Dual flow_function_d(Dual x, double b_crit, double x_lam) {
    if (x.v <= b_crit) return dual(1.0, 0.0);
    if (x.v <= x_lam) {
        Dual z = d_scale(1.0 / (1.0 - b_crit), d_sub(x, dual(b_crit, 0.0)));
        return d_sqrt(d_sub(dual(1.0, 0.0), d_mul(z, z)));
    }
    double z = (x_lam - b_crit) / (1.0 - b_crit);
    return d_scale(sqrt(1.0 - z * z) / (1.0 - x_lam), d_sub(dual(1.0, 0.0), x));
}

static Dual orifice_flow_d(Dual C, Dual p1, Dual p2, const Plant *p) {
    Dual pu = p1.v >= p2.v ? p1 : p2, pd = p1.v >= p2.v ? p2 : p1;
    if (pu.v <= 0.0) return dual(0.0, 0.0);
    Dual m = d_mul(d_scale(p->density_factor, d_mul(C, pu)), flow_function_d(d_div(pd, pu), p->b_crit, p->x_lam));
    return p1.v >= p2.v ? m : d_scale(-1.0, m);
}

static void valve_flows_d(Dual u, Dual pP, Dual pN, const Plant *p, const Tunables *q, Dual *qP, Dual *qN) {
    Dual uc = u.v < -q->u_max.v ? d_scale(-1.0, q->u_max) : u.v > q->u_max.v ? q->u_max : u;
    Dual open_A = uc.v > 0.0 ? uc : dual(0.0, 0.0), open_B = uc.v < 0.0 ? d_scale(-1.0, uc) : dual(0.0, 0.0);
    Dual per_volt = d_div(q->C_max, q->u_max);
    Dual A = d_add(d_mul(per_volt, open_A), q->C_leak);
    Dual B = d_add(d_mul(per_volt, open_B), q->C_leak);
    *qP = d_sub(orifice_flow_d(A, q->p_s, pP, p), orifice_flow_d(B, pP, q->p_e, p));
    *qN = d_sub(orifice_flow_d(B, q->p_s, pN, p), orifice_flow_d(A, pN, q->p_e, p));
}

static Dual end_stop_force_d(Dual y, Dual v, int contact, const Plant *p, const Tunables *q) {
    if (contact == 0) return dual(0.0, 0.0);
    return d_sub(d_mul(d_scale(-1.0, q->k_stop), d_sub(y, dual(contact * p->y_stop, 0.0))), d_mul(q->d_stop, v));
}

static Dual friction_force_d(Dual v, const Tunables *q) {
    /* no friction, and no seed on its levels: 0 (v_s and v_t need not be positive then) */
    if (q->F_c.v == 0.0 && q->F_s.v == 0.0 && q->F_c.d == 0.0 && q->F_s.d == 0.0) return dual(0.0, 0.0);
    Dual r = d_div(v, q->v_s);
    Dual level = d_add(q->F_c, d_mul(d_sub(q->F_s, q->F_c), d_exp(d_scale(-1.0, d_mul(r, r)))));
    return d_mul(level, d_tanh(d_div(v, q->v_t)));
}

static Dual acceleration_d(const Dual x[N_STATES], Dual F_ext, int contact, const Plant *p, const Tunables *q) {
    Dual force = d_sub(d_scale(p->S, d_sub(x[PP], x[PN])), d_mul(q->b_v, x[VEL]));
    force = d_add(d_sub(d_sub(force, friction_force_d(x[VEL], q)), F_ext), end_stop_force_d(x[Y], x[VEL], contact, p, q));
    return d_div(force, q->M);
}

static void rhs_d(const Dual x[N_STATES], Dual u, Dual F_ext, int contact, const Plant *p, const Tunables *q,
                  Dual dx[N_STATES], Dual *qP, Dual *qN) {
    double rT = p->r * p->T;
    Dual VP = d_add(dual(p->V0, 0.0), d_scale(p->S, x[Y])), VN = d_sub(dual(p->V0, 0.0), d_scale(p->S, x[Y]));
    valve_flows_d(u, x[PP], x[PN], p, q, qP, qN);
    dx[Y] = x[VEL];
    dx[VEL] = acceleration_d(x, F_ext, contact, p, q);
    dx[PP] = d_div(d_scale(p->k * rT, d_sub(*qP, d_scale(p->S / rT, d_mul(x[PP], x[VEL])))), VP);
    dx[PN] = d_div(d_scale(p->k * rT, d_add(*qN, d_scale(p->S / rT, d_mul(x[PN], x[VEL])))), VN);
}

/* --- integration ------------------------------------------------------------------------ */

#define MAX_STEPS_PER_CALL 200000

/* One input over the step: its value x and the derivatives dx, ddx the host set at the start
 * (both 0 unless given: then the input is held). */
typedef struct {
    double x, dx, ddx;
} InputPolynomial;

/* x + dx s + ddx s^2 / 2 at s seconds into the step; exactly x when the input is held. */
static double input_at(const InputPolynomial *in, double s) {
    return in->dx == 0.0 && in->ddx == 0.0 ? in->x : in->x + s * (in->dx + 0.5 * s * in->ddx);
}

/* What the right-hand side needs besides the state: the inputs over the step, each its Taylor
 * polynomial from the communication point (the valve clamps u(s) to +-u_max). */
typedef struct {
    const Plant *plant;
    InputPolynomial u, F_ext;
} PlantInputs;

static void plant_rhs(void *context, double s, const double *x, double *dx) {
    const PlantInputs *in = context;
    /* the integrator runs on the time since the communication point, s in [0, h]; its error
     * control steps across an end stop, the relation taken at every trial point */
    const double F_ext = input_at(&in->F_ext, s);
    rhs(x, input_at(&in->u, s), F_ext, stop_contact(x, F_ext, in->plant), in->plant, dx);
}

/* Integrates the state over [t0, t0 + h]; the last step lands exactly on t0 + h and the
 * step-size proposal lives in the FMU state. */
static FmuStatus integrate(FmuInstance *inst, const Plant *p, double t0, double h) {
    ModelState *s = &inst->data.model;
    PlantInputs in = {p, {V(u), DER(u, 1), DER(u, 2)}, {V(F_ext), DER(F_ext, 1), DER(F_ext, 2)}};
    const double nominal[N_STATES] = {p->y_stop, 1.0, p->p_s, p->p_s}; /* absolute floor of the error scale */
    const OdeProblem problem = {N_STATES, plant_rhs, &in, nominal, V(rel_tol), 1e-4, MAX_STEPS_PER_CALL, NULL};
    double work[ODE_DOPRI5_WORK(N_STATES)];
    OdeReport report;
    OdeStatus status = ode_dopri5(&problem, 0.0, h, s->x, &s->h_next, work, &report);
    if (status == ODE_TOO_MANY_STEPS) {
        fmu_log(inst, FMU_ERROR, "logStatusError",
                "%s: the integrator took %ld steps and reached only t = %.17g of this communication step (to %.17g): "
                "take shorter communication steps; state y = %g, p_P = %g, p_N = %g",
                fmu_calling(inst), (long)MAX_STEPS_PER_CALL, t0 + report.reached, t0 + h, s->x[Y], s->x[PP], s->x[PN]);
        return FMU_ERROR;
    }
    if (status != ODE_OK) {
        fmu_log(inst, FMU_ERROR, "logStatusError",
                "%s: the integrator cannot meet rel_tol = %g near t = %.17g (step %g); state y = %g, p_P = %g, p_N = %g",
                fmu_calling(inst), problem.rel_tol, t0 + report.reached, report.step, s->x[Y], s->x[PP], s->x[PN]);
        return FMU_ERROR;
    }
    return FMU_OK;
}

/* --- measurement noise ------------------------------------------------------------------- */

static uint64_t splitmix64(uint64_t *state) {
    uint64_t z = (*state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

/* A standard-normal sample (Box-Muller on two uniforms in (0, 1]). */
static double gaussian(uint64_t *state) {
    double u1 = ((double)(splitmix64(state) >> 11) + 1.0) / 9007199254740992.0;
    double u2 = (double)(splitmix64(state) >> 11) / 9007199254740992.0;
    return sqrt(-2.0 * log(u1)) * cos(6.283185307179586 * u2);
}

/* The pressure sensors' generator: seeded from noise_seed, but on a stream of its own. */
static void draw_pressure_noise(ModelState *s) {
    s->p_noise[0] = gaussian(&s->rng_p);
    s->p_noise[1] = gaussian(&s->rng_p);
}

/* The position sensor: the true position plus noise, rounded to the resolution (0: exact). */
static double measured_position(const FmuInstance *inst, double y_true, double noise) {
    double y = y_true + V(noise_std) * noise;
    return V(y_resolution) > 0.0 ? V(y_resolution) * nearbyint(y / V(y_resolution)) : y;
}

/* --- callbacks of the FMI layer ---------------------------------------------------------- */

/* Before initialization all the rules; between steps (a tunable parameter set, the new values
 * written tentatively) those that hold at every instant, not the ones about the initial state. */
FmuStatus model_check_parameters(FmuInstance *inst) {
    const int initial = !fmu_is_running(inst);
    /* the noise is one sample per communication point, which Model Exchange has not */
    FMU_REQUIRE_PARAMETERS(!fmu_is_model_exchange(inst) || (V(noise_std) == 0.0 && V(p_noise_std) == 0.0),
            "noise_std = %g, p_noise_std = %g: the sensor noise is sampled per communication step, so Model Exchange "
            "has none (the outputs are the states there); set both to 0", V(noise_std), V(p_noise_std));
    FMU_REQUIRE_PARAMETERS(!fmu_is_model_exchange(inst) || V(y_resolution) == 0.0,
            "y_resolution = %g: a quantised y is discontinuous in the state, so Model Exchange has none; set it to 0",
            V(y_resolution));
    FMU_REQUIRE_PARAMETERS(V(M) > 0.0, "M = %g must be positive", V(M));
    FMU_REQUIRE_PARAMETERS(V(S) > 0.0, "S = %g must be positive", V(S));
    FMU_REQUIRE_PARAMETERS(V(k) > 0.0 && V(r) > 0.0 && V(T) > 0.0 && V(rho0) > 0.0 && V(T0) > 0.0,
            "k, r, T, rho0 and T0 must be positive");
    FMU_REQUIRE_PARAMETERS(V(y_stop) > 0.0, "y_stop = %g must be positive", V(y_stop));
    FMU_REQUIRE_PARAMETERS(V(V0) > V(S) * V(y_stop), "V0 = %g must exceed S*y_stop = %g (a chamber would vanish inside the stroke)",
            V(V0), V(S) * V(y_stop));
    FMU_REQUIRE_PARAMETERS(V(p_e) > 0.0 && V(p_e) < V(p_s), "need 0 < p_e < p_s (p_e = %g, p_s = %g)", V(p_e), V(p_s));
    FMU_REQUIRE_PARAMETERS(V(b_crit) < 1.0 && V(x_lam) > V(b_crit) && V(x_lam) < 1.0,
            "need 0 <= b_crit < x_lam < 1 (b_crit = %g, x_lam = %g)", V(b_crit), V(x_lam));
    FMU_REQUIRE_PARAMETERS(V(u_max) > 0.0, "u_max = %g must be positive", V(u_max));
    FMU_REQUIRE_PARAMETERS(V(rel_tol) > 0.0, "rel_tol = %g must be positive", V(rel_tol));
    FMU_REQUIRE_PARAMETERS(V(v_s) > 0.0 && V(v_t) > 0.0, "the friction velocities v_s = %g and v_t = %g must be positive",
            V(v_s), V(v_t));
    if (!initial) return FMU_OK;
    FMU_REQUIRE_PARAMETERS(fabs(V(y_0)) * V(S) < V(V0), "y_0 = %g puts the piston outside the cylinder", V(y_0));
    FMU_REQUIRE_PARAMETERS(V(C_leak) > 0.0 || (V(p_P0) > 0.0 && V(p_N0) > 0.0),
            "with C_leak = 0 there is no rest pressure: set p_P0 and p_N0");
    return FMU_OK;
}

/* p_rest is a calculated parameter of the initial state: computed here once, it keeps its value
 * when p_s, p_e or C_leak are tuned later. */
FmuStatus model_initialize(FmuInstance *inst) {
    ModelState *s = &inst->data.model;
    Plant p = plant_from(inst);
    V(p_rest) = p.C_leak > 0.0 ? rest_pressure(&p) : 0.0;
    s->x[Y] = V(y_0);
    s->x[VEL] = V(v_0);
    s->x[PP] = V(p_P0) > 0.0 ? V(p_P0) : V(p_rest);
    s->x[PN] = V(p_N0) > 0.0 ? V(p_N0) : V(p_rest);
    s->stop_contact = stop_contact(s->x, V(F_ext), &p);
    s->h_next = 0.0;
    s->rng = (uint64_t)V(noise_seed);
    s->noise = gaussian(&s->rng);
    s->rng_p = (uint64_t)V(noise_seed) ^ 0x5DEECE66Dull;
    draw_pressure_noise(s);
    return FMU_OK;
}

/* The end-stop relation the equations use now: in Model Exchange's Continuous-Time Mode the one
 * frozen when it was entered, elsewhere the state's own. */
static int current_contact(const FmuInstance *inst, const Plant *p) {
    const ModelState *s = &inst->data.model;
    return fmu_relations_frozen(inst) ? s->stop_contact : stop_contact(s->x, V(F_ext), p);
}

int model_update_relations(FmuInstance *inst) {
    ModelState *s = &inst->data.model;
    Plant p = plant_from(inst);
    int before = s->stop_contact;
    s->stop_contact = stop_contact(s->x, V(F_ext), &p);
    return s->stop_contact != before;
}

void model_update_outputs(FmuInstance *inst) {
    const ModelState *s = &inst->data.model;
    Plant p = plant_from(inst);
    const int contact = current_contact(inst, &p);
    double qP, qN;
    valve_flows(V(u), s->x[PP], s->x[PN], &p, &qP, &qN);
    V(y_true) = s->x[Y];
    V(y) = measured_position(inst, s->x[Y], s->noise);
    V(v) = s->x[VEL];
    V(a) = acceleration(s->x, V(F_ext), contact, &p);
    V(p_P_true) = s->x[PP];
    V(p_N_true) = s->x[PN];
    V(p_P) = s->x[PP] + V(p_noise_std) * s->p_noise[0];
    V(p_N) = s->x[PN] + V(p_noise_std) * s->p_noise[1];
    V(q_P) = qP;
    V(q_N) = qN;
    V(F_stop) = end_stop_force(s->x[Y], s->x[VEL], contact, &p);
    V(F_fric) = friction_force(s->x[VEL], &p);
    double dx[N_STATES];
    rhs(s->x, V(u), V(F_ext), contact, &p, dx);
    V(der_y_true) = dx[Y];
    V(der_v) = dx[VEL];
    V(der_p_P) = dx[PP];
    V(der_p_N) = dx[PN];
    V(z_stop_up) = p.y_stop - s->x[Y];
    V(z_stop_down) = s->x[Y] + p.y_stop;
}

FmuStatus model_do_step(FmuInstance *inst, double t, double h) {
    ModelState *s = &inst->data.model;
    Plant p = plant_from(inst);
    if (integrate(inst, &p, t, h) != FMU_OK) return FMU_ERROR;
    if (s->x[PP] <= 0.0 || s->x[PN] <= 0.0 || fabs(s->x[Y]) * p.S >= p.V0) {
        fmu_log(inst, FMU_ERROR, "logStatusError", "%s: the state left the physical range at t = %g (y = %g, p_P = %g, p_N = %g)",
                fmu_calling(inst), t + h, s->x[Y], s->x[PP], s->x[PN]);
        return FMU_ERROR;
    }
    s->noise = gaussian(&s->rng);
    draw_pressure_noise(s);
    return FMU_OK;
}

/* --- Model Exchange and partial derivatives ------------------------------------------------ */

double *model_continuous_states(FmuInstance *inst) { return inst->data.model.x; }

/* The equations need positive pressures and both chambers of positive volume. */
FmuStatus model_check_state(FmuInstance *inst) {
    const double *x = inst->data.model.x;
    if (x[PP] > 0.0 && x[PN] > 0.0 && fabs(x[Y]) * V(S) < V(V0)) return FMU_OK;
    fmu_log(inst, FMU_DISCARD, "logStatusError",
            "%s: the state is outside the physical range at t = %.17g (y = %g, p_P = %g, p_N = %g)", fmu_calling(inst),
            inst->data.time, x[Y], x[PP], x[PN]);
    return FMU_DISCARD;
}

void model_directional_derivative(FmuInstance *inst, const double seed[N_VARIABLES], double sensitivity[N_VARIABLES]) {
    const double *x = inst->data.model.x;
    Plant p = plant_from(inst);
    Dual xd[N_STATES] = {dual(x[Y], seed[VR_y_true]), dual(x[VEL], seed[VR_v]), dual(x[PP], seed[VR_p_P_true]),
                         dual(x[PN], seed[VR_p_N_true])};
    Dual dx[N_STATES], qP, qN;
    const int contact = current_contact(inst, &p);
    const Tunables q = tunables_from(&p, seed);
    rhs_d(xd, dual(V(u), seed[VR_u]), dual(V(F_ext), seed[VR_F_ext]), contact, &p, &q, dx, &qP, &qN);
    /* Model Exchange has no sensor noise or quantisation: the measured outputs are the states */
    sensitivity[VR_y_true] = sensitivity[VR_y] = xd[Y].d;
    sensitivity[VR_v] = xd[VEL].d;
    sensitivity[VR_a] = dx[VEL].d;
    sensitivity[VR_p_P_true] = sensitivity[VR_p_P] = xd[PP].d;
    sensitivity[VR_p_N_true] = sensitivity[VR_p_N] = xd[PN].d;
    sensitivity[VR_q_P] = qP.d;
    sensitivity[VR_q_N] = qN.d;
    sensitivity[VR_F_stop] = end_stop_force_d(xd[Y], xd[VEL], contact, &p, &q).d;
    sensitivity[VR_F_fric] = friction_force_d(xd[VEL], &q).d;
    sensitivity[VR_der_y_true] = dx[Y].d;
    sensitivity[VR_der_v] = dx[VEL].d;
    sensitivity[VR_der_p_P] = dx[PP].d;
    sensitivity[VR_der_p_N] = dx[PN].d;
    sensitivity[VR_z_stop_up] = -xd[Y].d;
    sensitivity[VR_z_stop_down] = xd[Y].d;
}
