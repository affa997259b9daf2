/* Internal state of the L1 fuzzy adaptive controller (plain data: copied and serialized as bytes). */
#ifndef MODEL_H
#define MODEL_H

#include "variables.h"
#include "observer.h"
#include "wiring_watch.h"

/* one rule per theta element: the size comes from `count` in model.toml, so they cannot drift */
#define N_RULES COUNT_theta

/* Variant 6: the plant's gains read from bench signals (docs/model.md section 2.9). Two signals
 * pass through each filter chain: index 0 the position side, 1 the command u. */
typedef struct {
    double c_hp, c_lock, c_vlp, c_vhp, c_vel, c_model;  /* e^(-w Ts) of each filter, set at the start */
    double hp_in[2][3], hp_out[2][3];  /* [signal][section]: the high-passes of y - y_ref and u */
    double comb_sum[2][2];             /* [signal][re, im]: the running sums of the ring below */
    int comb_pos;                      /* the ring's oldest entry, 0 .. dither_N - 1 */
    double lock[2][2][2];              /* [signal][re, im][section]: the lock-in's low-passes */
    double vlp[3][2];                  /* [signal][section]: the low-passes of the measured velocity, u and
                                        * the pressure rate (the last with vel_pressure = 1 only) */
    double vhp_in[3], vhp_out[3];      /* [signal]: their high-pass */
    double P_vu, P_uu;                 /* the velocity-gain regression's forgetting sums ... */
    double P_vp, P_up, P_pp;           /* ... and those of the pressure-rate regressor */
    double dp_prev;                    /* p_P - p_N (bar) of the last fresh sample */
    double gain_hf, gain_vel;          /* the two gain estimates (0 until defined) */
    double c_hunt_lp, c_hunt, c_rise, c_fall; /* the hunting detector's e^(-w Ts), set at the start */
    double raw_prev;                   /* the law's command (before the dither) of the last fresh sample */
    double hunt_lp[2];                 /* [section]: the two low-passes of its change */
    double hunt_power;                 /* their output's mean square over hunt_tau */
    double floor;                      /* the model gain's floor, Omega_lo until the command hunts */
    double y_prev;                     /* y of the last fresh sample */
    long n_fresh;                      /* fresh samples since the start */
    int phase;                         /* the dither's phase, 0 .. dither_N - 1 */
    /* last, so that the entries a step never writes (dither_N's max, from model.toml, holds the
     * ring of the longest period) are the tail of FmuData (model_step_extent) */
    double comb[MAX_dither_N][2][2];   /* [i][signal][re, im]: the demodulated products of the last
                                        * dither period (lockin_comb = 1) */
} GainEstimator;

typedef struct {
    double u;               /* u_k: the filter state and the output */
    double s_hat;           /* predictor state */
    double Omega_hat;       /* input-gain estimate */
    double theta[N_RULES];  /* fuzzy consequent estimates */
    int first_sample;       /* the predictor starts at s on the first sample (variant 4: r_0 = m_0) */
    double x1, x2;          /* variants 2-5: the integrators of D(s) = (s + z_D)/s^2, u = K (x1 + z_D x2) */
    double v_prev, a_prev;  /* variants 3-5: v and a of the previous sample */
    double beta;            /* variants 3-5: correction of the sampled acceleration */
    double h_prev;          /* variants 3-5: length of the previous communication step (0 before the first) */
    double s_prev, m_prev;  /* variants 4, 5: s of the previous sample (variant 4: and theta_0 - Omega_0 u) */
    double z1, z2;          /* variant 5: z = (s_k - e^(-alpha Ts) s_k-1)/Phi of the last two samples */
    double u1, u2, u3;      /* variant 5: u of the last three samples */
    int n_fresh;            /* variant 5: consecutive one-sample communication steps, capped at 4 */
    int phase;              /* variant 5: phase of the probing square wave, 0 .. N_probe - 1 */
    WiringWatch watch;      /* exact sensing: v and a never set while y moves (one warning) */
    Observer obs;           /* bench sensing: the estimate of y, v, a and the lumped disturbance */
    GainEstimator est;      /* variant 6: the gain estimates; last, its ring ends FmuData */
} ModelState;

/* A failed step puts back only the leading bytes of FmuData that it may change (fmu_core.h). */
#define MODEL_STEP_EXTENT 1

#endif
