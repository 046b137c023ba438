/* A shim that makes a model-exchange FMU (FMI 3.0 or 2.0) raise what the model-exchange
 * wrapper must refuse: the tests' way to exercise cmmvib.cosim.me_slave's refusals, which
 * the project's own FMUs never trigger. The linking is that of flag_shim.c: the real
 * binary (the built-in CmmPlant's model-exchange build, REAL_BINARY) is a dependency of the
 * shim, which defines only the instantiation (the counter restarts), the
 * completed-integrator-step call and the discrete-state update, and forwards each to the
 * real function.
 *
 * FMI_VERSION 3 or 2. On the FLAG_AT_STEP-th completed integrator step (counted from 1),
 * FLAG_KIND
 *   1 sets terminateSimulation there;
 *   2 asks for Event Mode there, and the update that follows sets terminateSimulation;
 *   3 asks for Event Mode there, and the update that follows defines a time event at 1 s;
 *   4 asks for Event Mode there, and every update from then on needs another.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stddef.h>
#include <string.h>

#ifndef FMI_VERSION
#error "FMI_VERSION must be 3 or 2"
#endif
#ifndef REAL_BINARY
#error "REAL_BINARY must be the file name of the real binary, beside the shim"
#endif
#ifndef FLAG_KIND
#error "FLAG_KIND must be 1..4"
#endif
#ifndef FLAG_AT_STEP
#error "FLAG_AT_STEP must be the number of the completed step that raises the flag"
#endif

static long steps = 0;
static int armed = 0; /* a later update raises the flag */

#include "real_library.h"

#define REAL(type, name) \
    static type *real = NULL; \
    if (real == NULL && real_library() != NULL) real = (type *)dlsym(real_library(), name)

/* After the real completed step: the flags it returned, possibly overridden. */
static void completed(int *enter, int *terminate) {
    if (++steps != FLAG_AT_STEP) return;
    if (FLAG_KIND == 1) {
        *terminate = 1;
    } else {
        *enter = 1;
        armed = 1;
    }
}

/* After the real update: its flags, possibly overridden. */
static void updated(int *need, int *terminate, int *time_defined, double *next_time) {
    if (!armed) return;
    if (FLAG_KIND == 2) *terminate = 1;
    if (FLAG_KIND == 3) {
        *time_defined = 1;
        *next_time = 1.0;
    }
    if (FLAG_KIND == 4) *need = 1;
}

#if FMI_VERSION == 3
#include "fmi3Functions.h"

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn, fmi3InstanceEnvironment environment,
                                          fmi3LogMessageCallback logMessage) {
    REAL(fmi3InstantiateModelExchangeTYPE, "fmi3InstantiateModelExchange");
    if (real == NULL) return NULL;
    steps = 0;
    armed = 0;
    return real(instanceName, instantiationToken, resourcePath, visible, loggingOn, environment,
                logMessage);
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    fmi3Status status;
    int enter, terminate;
    REAL(fmi3CompletedIntegratorStepTYPE, "fmi3CompletedIntegratorStep");
    if (real == NULL) return fmi3Fatal;
    status = real(instance, noSetFMUStatePriorToCurrentPoint, enterEventMode, terminateSimulation);
    enter = *enterEventMode;
    terminate = *terminateSimulation;
    completed(&enter, &terminate);
    *enterEventMode = enter ? fmi3True : fmi3False;
    *terminateSimulation = terminate ? fmi3True : fmi3False;
    return status;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime) {
    fmi3Status status;
    int need, terminate, time_defined;
    REAL(fmi3UpdateDiscreteStatesTYPE, "fmi3UpdateDiscreteStates");
    if (real == NULL) return fmi3Fatal;
    status = real(instance, discreteStatesNeedUpdate, terminateSimulation,
                  nominalsOfContinuousStatesChanged, valuesOfContinuousStatesChanged,
                  nextEventTimeDefined, nextEventTime);
    need = *discreteStatesNeedUpdate;
    terminate = *terminateSimulation;
    time_defined = *nextEventTimeDefined;
    updated(&need, &terminate, &time_defined, nextEventTime);
    *discreteStatesNeedUpdate = need ? fmi3True : fmi3False;
    *terminateSimulation = terminate ? fmi3True : fmi3False;
    *nextEventTimeDefined = time_defined ? fmi3True : fmi3False;
    return status;
}

#else
#include "fmi2Functions.h"

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    REAL(fmi2InstantiateTYPE, "fmi2Instantiate");
    if (real == NULL) return NULL;
    steps = 0;
    armed = 0;
    return real(instanceName, fmuType, fmuGUID, fmuResourceLocation, functions, visible, loggingOn);
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    fmi2Status status;
    int enter, terminate;
    REAL(fmi2CompletedIntegratorStepTYPE, "fmi2CompletedIntegratorStep");
    if (real == NULL) return fmi2Fatal;
    status = real(c, noSetFMUStatePriorToCurrentPoint, enterEventMode, terminateSimulation);
    enter = *enterEventMode;
    terminate = *terminateSimulation;
    completed(&enter, &terminate);
    *enterEventMode = enter ? fmi2True : fmi2False;
    *terminateSimulation = terminate ? fmi2True : fmi2False;
    return status;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    fmi2Status status;
    int need, terminate, time_defined;
    double next_time;
    REAL(fmi2NewDiscreteStatesTYPE, "fmi2NewDiscreteStates");
    if (real == NULL) return fmi2Fatal;
    status = real(c, info);
    need = info->newDiscreteStatesNeeded;
    terminate = info->terminateSimulation;
    time_defined = info->nextEventTimeDefined;
    next_time = info->nextEventTime;
    updated(&need, &terminate, &time_defined, &next_time);
    info->newDiscreteStatesNeeded = need ? fmi2True : fmi2False;
    info->terminateSimulation = terminate ? fmi2True : fmi2False;
    info->nextEventTimeDefined = time_defined ? fmi2True : fmi2False;
    info->nextEventTime = next_time;
    return status;
}
#endif
