/* Internal state of the PID controller (plain data: copied and serialized as bytes). */
#ifndef MODEL_H
#define MODEL_H

#include "observer.h"
#include "wiring_watch.h"

typedef struct {
    double I;      /* integral of the position error */
    Observer obs;  /* bench sensing: the estimate of y, v, a and the lumped disturbance */
    WiringWatch watch;  /* exact sensing: v never set while y moves (one warning) */
} ModelState;

#endif
