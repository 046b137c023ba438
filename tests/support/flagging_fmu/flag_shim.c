/* A shim that makes an FMI 3.0 co-simulation FMU raise a step flag: the tests' way to
 * exercise a master's handling of fmi3DoStep's terminateSimulation and earlyReturn,
 * which the project's own FMUs never raise.
 *
 * The shim is the FMU's binary; the real one (the built-in CmmPlant) sits beside it
 * under a name of its own (REAL_BINARY) and is a dependency of the shim, so every fmi3
 * symbol a loader looks up in the shim is found in the real binary, except the two the
 * shim defines, fmi3InstantiateCoSimulation and fmi3DoStep. These forward each call to
 * the real function; on the FLAG_AT_STEP-th fmi3DoStep since the last instantiation
 * (counted from 1) the shim sets the flag FLAG_KIND names after the real step returned:
 *   1 terminateSimulation,
 *   2 earlyReturn, with lastSuccessfulTime half-way through the step.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stddef.h>
#include <string.h>

#include "fmi3Functions.h"

#ifndef REAL_BINARY
#error "REAL_BINARY must be the file name of the real binary, beside the shim"
#endif
#ifndef FLAG_KIND
#error "FLAG_KIND must be 1 (terminateSimulation) or 2 (earlyReturn)"
#endif
#ifndef FLAG_AT_STEP
#error "FLAG_AT_STEP must be the number of the step that raises the flag"
#endif

typedef fmi3Status DoStep(fmi3Instance, fmi3Float64, fmi3Float64, fmi3Boolean, fmi3Boolean *,
                          fmi3Boolean *, fmi3Boolean *, fmi3Float64 *);

typedef fmi3Instance Instantiate(fmi3String, fmi3String, fmi3String, fmi3Boolean, fmi3Boolean,
                                 fmi3Boolean, fmi3Boolean, const fmi3ValueReference[], size_t,
                                 fmi3InstanceEnvironment, fmi3LogMessageCallback,
                                 fmi3IntermediateUpdateCallback);

static long steps = 0;

#include "real_library.h"

fmi3Instance fmi3InstantiateCoSimulation(
        fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
        fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
        fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
        size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
        fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    void *library = real_library();
    Instantiate *real = library ? (Instantiate *)dlsym(library, "fmi3InstantiateCoSimulation") : NULL;
    if (real == NULL) return NULL;
    steps = 0;
    return real(instanceName, instantiationToken, resourcePath, visible, loggingOn, eventModeUsed,
                earlyReturnAllowed, requiredIntermediateVariables, nRequiredIntermediateVariables,
                instanceEnvironment, logMessage, intermediateUpdate);
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    static DoStep *real = NULL;
    fmi3Status status;
    if (real == NULL) {
        void *library = real_library();
        real = library ? (DoStep *)dlsym(library, "fmi3DoStep") : NULL;
        if (real == NULL) return fmi3Fatal;
    }
    status = real(instance, currentCommunicationPoint, communicationStepSize,
                  noSetFMUStatePriorToCurrentPoint, eventHandlingNeeded, terminateSimulation,
                  earlyReturn, lastSuccessfulTime);
    if (++steps == FLAG_AT_STEP && status == fmi3OK) {
        if (FLAG_KIND == 1) {
            *terminateSimulation = fmi3True;
        } else {
            *earlyReturn = fmi3True;
            *lastSuccessfulTime = currentCommunicationPoint + 0.5 * communicationStepSize;
        }
    }
    return status;
}
