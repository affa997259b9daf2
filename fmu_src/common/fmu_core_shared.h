/* What the core's three files share (fmu_core.c defines it; fmu_state.c and fmu_me.c use it):
 * not part of the interface for the FMI layers or the models, which is fmu_core.h. The symbols
 * stay inside the FMU's binary (only the FMI functions are exported). */
#ifndef FMU_CORE_SHARED_H
#define FMU_CORE_SHARED_H

#include "fmu_core.h"

#define LOG_ERROR(inst, ...) fmu_log((inst), FMU_ERROR, "logStatusError", __VA_ARGS__)

/* names for messages, in the FMI version's own words */
const char *core_phase_name(const FmuInstance *inst, FmuPhase phase);
const char *core_type_name(const FmuInstance *inst, FmuType type);

/* FMU_ERROR with a message if p is NULL (`what` names the argument) */
FmuStatus core_check_pointer(const FmuInstance *inst, const char *function, const void *p, const char *what);

/* whether vr is FMI 3.0's independent variable (time); vr's index among the continuous states, or -1 */
int core_is_independent(unsigned vr);
int core_state_index(unsigned vr);

/* whether the model's equations are evaluated in the current phase */
int core_evaluates(const FmuInstance *inst);

/* outputs and locals brought up to date before a getter (function) reads them */
FmuStatus core_refresh_outputs(FmuInstance *inst, const char *function);

/* every value the model computed finite, else `failure` with a message naming the first that is not */
FmuStatus core_check_results(const FmuInstance *inst, const char *function, FmuStatus failure);

/* the status of a call that met a non-finite computed value: discard in Model Exchange, else error */
FmuStatus core_non_finite_status(const FmuInstance *inst);

#endif
