/* What the FMI 2.0 and FMI 3.0 glue (fmi2Functions.c, fmi3Functions.c) share beyond
 * model.h: the log categories and the tolerance on a communication point. Included by
 * the glue only; one glue is compiled into a binary. */
#ifndef CMMVIB_GLUE_H
#define CMMVIB_GLUE_H

#include <math.h>
#include <stdbool.h>
#include <string.h>

#include "model.h"

/* The log categories the model descriptions declare (LogCategories). */
#define LOG_EVENTS "logEvents"
#define LOG_STATUS_WARNING "logStatusWarning"
#define LOG_STATUS_ERROR "logStatusError"

/* fmi2SetDebugLogging / fmi3SetDebugLogging: no category named selects all. An unknown
 * name is ignored with a warning (false returned: the caller answers with a warning
 * status; a log filter is no reason to end the instance). Warnings and errors are logged
 * whatever is selected. */
static inline bool setLogCategories(ModelInstance *comp, bool loggingOn, size_t nCategories,
                                    const char *const categories[], const char *function) {
    size_t i;
    bool events = nCategories == 0, known = true;
    if (nCategories > 0 && !categories) {
        logWarning(comp, "%s: categories = NULL with nCategories = %zu; all categories selected.", function,
                   nCategories);
        nCategories = 0;
        events = true;
        known = false;
    }
    for (i = 0; i < nCategories; i++) {
        const char *name = categories[i];
        if (name && strcmp(name, LOG_EVENTS) == 0) {
            events = true;
        } else if (!name || (strcmp(name, LOG_STATUS_ERROR) != 0 && strcmp(name, LOG_STATUS_WARNING) != 0)) {
            logWarning(comp, "%s: unknown log category %s ignored; %s declares %s, %s and %s.", function,
                       name ? name : "NULL", MODEL_IDENTIFIER, LOG_EVENTS, LOG_STATUS_WARNING, LOG_STATUS_ERROR);
            known = false;
        }
    }
    comp->loggingOn = loggingOn;
    comp->logEvents = loggingOn && events;
    return known;
}

/* How far a communication point may be from the expected one: a thousandth of the
 * solver step, plus the rounding a master that adds up its steps accumulates at large
 * times (1e-11 of the time), at most a quarter of a step (a skipped step is never
 * accepted). */
static inline double communicationTolerance(double time) {
    double tolerance = 1e-3 * FIXED_SOLVER_STEP + 1e-11 * fabs(time);
    return tolerance < 0.25 * FIXED_SOLVER_STEP ? tolerance : 0.25 * FIXED_SOLVER_STEP;
}

#endif
