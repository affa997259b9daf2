/* Internal state of the L1 fuzzy adaptive controller (plain data: copied and serialized as bytes). */
#ifndef MODEL_H
#define MODEL_H

#define N_RULES 27

typedef struct {
    double u;               /* u_k: the filter state and the output */
    double s_hat;           /* predictor state */
    double Omega_hat;       /* input-gain estimate */
    double theta[N_RULES];  /* fuzzy consequent estimates */
    int first_sample;       /* the predictor starts at s on the first sample */
} ModelState;

#endif
