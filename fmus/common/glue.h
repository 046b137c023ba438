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

/* How far a communication step may be from a whole number of solver steps: a millionth of
 * the solver step, plus the rounding of a master that passes the difference of two of its
 * points near the time (t0 + (k+1) h - (t0 + k h) is 1.2e-6 of a 62.5 us step off at 1e6 s;
 * 1e-15 of the time is a few units in the last place), at most a quarter of a step. */
static inline double stepSizeTolerance(double time) {
    double tolerance = 1e-6 * FIXED_SOLVER_STEP + 1e-15 * fabs(time);
    return tolerance < 0.25 * FIXED_SOLVER_STEP ? tolerance : 0.25 * FIXED_SOLVER_STEP;
}

/* The most fixed solver steps an instance counts from its start time: 2^53, the largest count
 * a double holds exactly (time = startTime + nSteps * FIXED_SOLVER_STEP, 5.6e11 s at 62.5 us).
 * A step or a model-exchange time beyond it is refused: converting a larger double to the
 * 64-bit count is undefined behaviour (a step of 1e20 s became 0 solver steps and fmi2OK),
 * and between 2^53 and 2^64 steps a step would run for centuries. */
#define MAX_SOLVER_STEPS 9007199254740992.0

/* Whether nSub more solver steps (a double, already rounded) keep the count within MAX_SOLVER_STEPS. */
static inline bool solverStepsFit(uint64_t nSteps, double nSub) {
    return nSub <= MAX_SOLVER_STEPS - (double)nSteps;
}

#endif
