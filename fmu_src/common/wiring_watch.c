#include <math.h>

#include "wiring_watch.h"

double wiring_watch_step(WiringWatch *w, double y, double v, double a) {
    if (!w->started) {
        w->y_first = y;
        w->started = 1;
    }
    const double moved = fabs(y - w->y_first);
    if (w->fired || v != 0.0 || a != 0.0 || !(moved > WIRING_WATCH_DISTANCE)) return 0.0;
    w->fired = 1;
    return moved;
}
