/* Internal state of the electropneumatic actuator (plain data: copied and serialized as bytes). */
#ifndef MODEL_H
#define MODEL_H

#include <stdint.h>

typedef struct {
    double x[4];     /* y, v, p_P, p_N */
    int stop_contact; /* the end-stop relation (+1 upper, -1 lower, 0 free) that Model Exchange's
                         Continuous-Time Mode holds, stored on entering it */
    double h_next;   /* the integrator's step-size proposal, carried across communication steps */
    double noise;    /* standard-normal sample of the position noise at the current point */
    uint64_t rng;    /* splitmix64 state of the position-noise generator */
    double p_noise[2];  /* standard-normal samples of the two pressure sensors' noise at the current point */
    uint64_t rng_p;     /* splitmix64 state of the pressure-noise generator (its own, so that the
                           position noise is the same sequence with or without pressure noise) */
} ModelState;

#endif
