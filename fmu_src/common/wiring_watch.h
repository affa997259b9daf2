/* Exact sensing takes the plant's v (and a) as inputs. A master that wires only what a bench has
 * (u, y, the pressures) leaves them at their start values 0, and the loop runs wrong without a
 * hint: the watch notices y moving while they stay exactly 0, so that the controller can say so
 * once per run (docs/model.md sections 2.9 and 3). Plain data: part of the FMU state. */
#ifndef WIRING_WATCH_H
#define WIRING_WATCH_H

/* how far y must move (m) with v and a still exactly 0 before the watch fires */
#define WIRING_WATCH_DISTANCE 1e-3

typedef struct {
    double y_first;  /* y at the first step */
    int started;     /* a step was taken */
    int fired;       /* the watch fired (once per run) */
} WiringWatch;

/* Called once per communication step with the inputs; returns the distance y has moved when the
 * watch fires (once: y moved by more than WIRING_WATCH_DISTANCE while v and a are exactly 0),
 * else 0. */
double wiring_watch_step(WiringWatch *w, double y, double v, double a);

#endif
