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
#define LOG_STATUS_ERROR "logStatusError"

/* fmi2SetDebugLogging / fmi3SetDebugLogging: no category named selects all; an unknown
 * name is refused (logged, and the caller returns an error). Errors are logged whatever
 * is selected. */
static inline bool setLogCategories(ModelInstance *comp, bool loggingOn, size_t nCategories,
                                    const char *const categories[], const char *function) {
    size_t i;
    bool events = nCategories == 0;
    if (nCategories > 0 && !categories) {
        logError(comp, "%s: Invalid argument categories = NULL with nCategories = %zu.", function, nCategories);
        return false;
    }
    for (i = 0; i < nCategories; i++) {
        if (categories[i] && strcmp(categories[i], LOG_EVENTS) == 0) {
            events = true;
        } else if (!categories[i] || strcmp(categories[i], LOG_STATUS_ERROR) != 0) {
            logError(comp, "%s: unknown log category %s; %s declares %s and %s.", function,
                     categories[i] ? categories[i] : "NULL", MODEL_IDENTIFIER, LOG_EVENTS, LOG_STATUS_ERROR);
            return false;
        }
    }
    comp->loggingOn = loggingOn;
    comp->logEvents = loggingOn && events;
    return true;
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
