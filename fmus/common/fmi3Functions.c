/* Shared FMI 3.0 glue for every cmmvib model: co-simulation and, for a model
 * with continuous states (HAS_CONTINUOUS_STATES in config.h), model exchange.
 *
 * This file is never edited per model: a model is config.h + model.c (see
 * model.h), the same two files the FMI 2.0 glue (fmi2Functions.c) builds. The
 * build selects the interface the archive declares with one definition:
 * CMMVIB_INTERFACE_CS or CMMVIB_INTERFACE_ME; instantiating the other one is
 * refused, so the binary does what its model description says and no more.
 *
 * As in the FMI 2.0 glue, every entry point checks the allowed states and logs
 * "Illegal call sequence", co-simulation time is an integer count of fixed
 * solver steps and a communication point other than the expected one is
 * refused, NaN inputs are rejected, any error moves the instance to the error
 * state, and FMU state get/set/serialise copies the model's plain-data struct.
 *
 * Model exchange: the importer sets time and states; the derivatives are the
 * ones the co-simulation step integrates (getDerivatives). The model's
 * discrete rule (e.g. CmmPlant's travel direction) is a step event: after
 * fmi3CompletedIntegratorStep the glue asks the model whether a discrete state
 * must change and, if so, requests Event Mode, where fmi3UpdateDiscreteStates
 * applies it. There are no event indicators and no time events.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "glue.h"
#include "model.h"

#if defined(CMMVIB_INTERFACE_CS) == defined(CMMVIB_INTERFACE_ME)
#error "define exactly one of CMMVIB_INTERFACE_CS and CMMVIB_INTERFACE_ME"
#endif
#if defined(CMMVIB_INTERFACE_ME) && !defined(HAS_CONTINUOUS_STATES)
#error "model exchange needs a model with continuous states (HAS_CONTINUOUS_STATES)"
#endif

/* Value reference of the independent variable "time" in every FMI 3.0 model
 * description (models number their variables from 1). */
#define VR_TIME 0u

#define MASK_ANY (StartAndEnd | Instantiated | InitializationMode | StepComplete | StepFailed | Terminated | \
                  ErrorState | EventMode | ContinuousTimeMode)
#define MASK_SET (Instantiated | InitializationMode | StepComplete | EventMode | ContinuousTimeMode)
#define MASK_GET (InitializationMode | StepComplete | StepFailed | Terminated | ErrorState | EventMode | \
                  ContinuousTimeMode)
#define MASK_FMU_STATE (Instantiated | InitializationMode | StepComplete | StepFailed | Terminated | EventMode | \
                        ContinuousTimeMode)
/* Setting an FMU state is allowed in the error state too, so that an instance can be
 * restored from a state saved before the error (FMI 3.0 section 2.3.6). */
#define MASK_SET_FMU_STATE (MASK_FMU_STATE | ErrorState)

#define STATE_MAGIC 0x434d4d33u /* "CMM3" */
#define STATE_FORMAT 1u

typedef struct {
    uint32_t magic;
    uint32_t format;
    uint64_t dataSize;
    double startTime;
    uint64_t nSteps;
    double time;
    int state;
    ModelData data;
} SavedState;

const char *const FN_GET_FLOAT64 = "fmi3GetFloat64";
const char *const FN_SET_FLOAT64 = "fmi3SetFloat64";
const char *const FN_GET_INT32 = "fmi3GetInt32";
const char *const FN_SET_INT32 = "fmi3SetInt32";

/* ---- logging ------------------------------------------------------------- */

static void logv(ModelInstance *comp, fmi3Status status, const char *category, const char *fmt, va_list args) {
    char buffer[1024];
    if (!comp || !comp->logMessage) return;
    if (status == fmi3OK && !comp->logEvents) return;
    vsnprintf(buffer, sizeof(buffer), fmt, args);
    comp->logMessage(comp->componentEnvironment, (int)status, category, buffer);
}

void logError(ModelInstance *comp, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    logv(comp, fmi3Error, LOG_STATUS_ERROR, fmt, args);
    va_end(args);
}

void logWarning(ModelInstance *comp, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    logv(comp, fmi3Warning, LOG_STATUS_WARNING, fmt, args);
    va_end(args);
}

void logEvent(ModelInstance *comp, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    logv(comp, fmi3OK, LOG_EVENTS, fmt, args);
    va_end(args);
}

double modelTime(const ModelInstance *comp) {
    if (comp->modelExchange) return comp->time;
    return comp->startTime + (double)comp->nSteps * FIXED_SOLVER_STEP;
}

/* ---- state machine helpers ---------------------------------------------- */

static bool invalidState(ModelInstance *comp, const char *function, int allowed) {
    if (!comp) return true;
    if (!(comp->state & allowed)) {
        logError(comp, "%s: Illegal call sequence (not allowed in the current state).", function);
        comp->state = ErrorState;
        return true;
    }
    return false;
}

static bool nullPointer(ModelInstance *comp, const char *function, const char *arg, const void *p) {
    if (!p) {
        logError(comp, "%s: Invalid argument %s = NULL.", function, arg);
        comp->state = ErrorState;
        return true;
    }
    return false;
}

static fmi3Status toFmi(ModelInstance *comp, Status status) {
    switch (status) {
        case OK: return fmi3OK;
        case Warning: return fmi3Warning;
        case Discard: return fmi3Discard;
        case Error: comp->state = ErrorState; return fmi3Error;
        default: comp->state = ErrorState; return fmi3Fatal;
    }
}

static fmi3Status fail(ModelInstance *comp) {
    comp->state = ErrorState;
    return fmi3Error;
}

static fmi3Status notSupported(fmi3Instance instance, const char *function) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!comp) return fmi3Error;
    logError(comp, "%s: not supported by %s (the model description does not declare it).", function,
             MODEL_IDENTIFIER);
    comp->state = ErrorState;
    return fmi3Error;
}

/* ---- inquiry, logging ---------------------------------------------------------- */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (invalidState(comp, "fmi3SetDebugLogging", MASK_ANY)) return fmi3Error;
    if (!setLogCategories(comp, loggingOn ? true : false, nCategories, categories, "fmi3SetDebugLogging"))
        return fmi3Warning;
    return fmi3OK;
}

/* ---- creation and destruction ------------------------------------------------ */

static ModelInstance *instantiate(fmi3String instanceName, fmi3String instantiationToken, fmi3Boolean loggingOn,
                                  fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage,
                                  const char *function) {
    ModelInstance *comp = (ModelInstance *)calloc(1, sizeof(ModelInstance));
    if (!comp) return NULL;
    snprintf(comp->instanceName, sizeof(comp->instanceName), "%s", instanceName ? instanceName : "?");
    comp->componentEnvironment = instanceEnvironment;
    comp->logMessage = (LogMessage3Fn)logMessage;
    comp->allocateMemory = calloc;
    comp->freeMemory = free;
    comp->loggingOn = comp->logEvents = loggingOn ? true : false;
    comp->state = Instantiated;
    if (!instanceName || !instanceName[0]) {
        logError(comp, "%s: the instance name must not be empty.", function);
        free(comp);
        return NULL;
    }
    if (!instantiationToken || strcmp(instantiationToken, INSTANTIATION_TOKEN) != 0) {
        logError(comp, "%s: wrong instantiation token %s, expected %s.", function,
                 instantiationToken ? instantiationToken : "NULL", INSTANTIATION_TOKEN);
        free(comp);
        return NULL;
    }
    setStartValues(comp);
    comp->valuesDirty = true;
    return comp;
}

static void refuseInterface(fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage, const char *function,
                            const char *what) {
    char buffer[256];
    if (!logMessage) return;
    snprintf(buffer, sizeof(buffer), "%s: this build of %s is %s.", function, MODEL_IDENTIFIER, what);
    logMessage(env, fmi3Error, LOG_STATUS_ERROR, buffer);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)resourcePath;
    (void)visible;
#ifndef CMMVIB_INTERFACE_ME
    (void)instanceName;
    (void)instantiationToken;
    (void)loggingOn;
    refuseInterface(instanceEnvironment, logMessage, "fmi3InstantiateModelExchange", "for co-simulation only");
    return NULL;
#else
    ModelInstance *comp = instantiate(instanceName, instantiationToken, loggingOn, instanceEnvironment, logMessage,
                                      "fmi3InstantiateModelExchange");
    if (comp) comp->modelExchange = true;
    return comp;
#endif
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed; /* the FMU never returns early: allowed or not, nothing changes */
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
#ifndef CMMVIB_INTERFACE_CS
    (void)instanceName;
    (void)instantiationToken;
    (void)loggingOn;
    (void)eventModeUsed;
    (void)nRequiredIntermediateVariables;
    refuseInterface(instanceEnvironment, logMessage, "fmi3InstantiateCoSimulation", "for model exchange only");
    return NULL;
#else
    if (eventModeUsed) {
        refuseInterface(instanceEnvironment, logMessage, "fmi3InstantiateCoSimulation",
                        "without co-simulation event mode (hasEventMode=\"false\"); eventModeUsed must be false");
        return NULL;
    }
    if (nRequiredIntermediateVariables > 0) {
        refuseInterface(instanceEnvironment, logMessage, "fmi3InstantiateCoSimulation",
                        "without intermediate update (providesIntermediateUpdate=\"false\")");
        return NULL;
    }
    return instantiate(instanceName, instantiationToken, loggingOn, instanceEnvironment, logMessage,
                       "fmi3InstantiateCoSimulation");
#endif
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    refuseInterface(instanceEnvironment, logMessage, "fmi3InstantiateScheduledExecution",
                    "without scheduled execution");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!comp) return;
    free(comp);
}

/* ---- initialisation, events, termination, reset ---------------------------------- */

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    ModelInstance *comp = (ModelInstance *)instance;
    (void)toleranceDefined;
    (void)tolerance;
    if (invalidState(comp, "fmi3EnterInitializationMode", Instantiated)) return fmi3Error;
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime))) {
        logError(comp, "fmi3EnterInitializationMode: invalid start time %g or stop time %g.", startTime, stopTime);
        return fail(comp);
    }
    comp->startTime = startTime;
    comp->time = startTime;
    comp->stopTimeDefined = stopTimeDefined ? true : false;
    comp->stopTime = stopTimeDefined ? stopTime : 0.0;
    comp->nSteps = 0;
    comp->state = InitializationMode;
    comp->valuesDirty = true;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    ModelInstance *comp = (ModelInstance *)instance;
    Status status;
    if (invalidState(comp, "fmi3ExitInitializationMode", InitializationMode)) return fmi3Error;
    status = initializeModel(comp);
    if (status > Warning) return toFmi(comp, status);
    comp->valuesDirty = true;
    /* Model exchange continues in Event Mode (FMI 3.0 section 3.2), co-simulation in Step Mode. */
    comp->state = comp->modelExchange ? EventMode : StepComplete;
    return toFmi(comp, status);
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (invalidState(comp, "fmi3EnterEventMode", ContinuousTimeMode)) return fmi3Error;
    comp->state = EventMode;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (invalidState(comp, "fmi3Terminate", StepComplete | StepFailed | EventMode | ContinuousTimeMode))
        return fmi3Error;
    comp->state = Terminated;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (invalidState(comp, "fmi3Reset", MASK_ANY)) return fmi3Error;
    comp->state = Instantiated;
    comp->startTime = 0.0;
    comp->stopTimeDefined = false;
    comp->stopTime = 0.0;
    comp->time = 0.0;
    comp->nSteps = 0;
    setStartValues(comp);
    comp->valuesDirty = true;
    return fmi3OK;
}

/* ---- get and set ------------------------------------------------------------------- */

static void refresh(ModelInstance *comp) {
    if (comp->valuesDirty) {
        calculateValues(comp);
        comp->valuesDirty = false;
    }
}

/* FMI 3.0 passes the number of values separately; every variable here is a scalar. */
static bool scalarCounts(ModelInstance *comp, const char *function, size_t nvr, size_t nValues) {
    if (nValues != nvr) {
        logError(comp, "%s: %zu values for %zu value references; every variable of %s is a scalar.", function,
                 nValues, nvr, MODEL_IDENTIFIER);
        comp->state = ErrorState;
        return false;
    }
    return true;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    ModelInstance *comp = (ModelInstance *)instance;
    size_t i;
    if (invalidState(comp, "fmi3GetFloat64", MASK_GET)) return fmi3Error;
    if (!scalarCounts(comp, "fmi3GetFloat64", nValueReferences, nValues)) return fmi3Error;
    if (nValueReferences == 0) return fmi3OK;
    if (nullPointer(comp, "fmi3GetFloat64", "valueReferences[]", valueReferences) ||
        nullPointer(comp, "fmi3GetFloat64", "values[]", values))
        return fmi3Error;
    refresh(comp);
    for (i = 0; i < nValueReferences; i++) {
        Status s;
        if (valueReferences[i] == VR_TIME) {
            values[i] = modelTime(comp);
            continue;
        }
        s = getFloat64(comp, valueReferences[i], &values[i]);
        if (s > Warning) return toFmi(comp, s);
    }
    return fmi3OK;
}

static bool settable(ModelInstance *comp, const char *function, unsigned int vr) {
    int kind = variableKind(vr);
    if (vr == VR_TIME) {
        logError(comp, "%s: value reference 0 is the independent variable time; it cannot be set.", function);
        return false;
    }
    if (kind < 0) {
        logError(comp, "%s: unknown value reference %u.", function, vr);
        return false;
    }
    if (kind == VarOutput || kind == VarLocal) {
        logError(comp, "%s: value reference %u is not an input or parameter; it cannot be set.", function, vr);
        return false;
    }
    if (kind == VarFixedParameter && !(comp->state & (Instantiated | InitializationMode))) {
        logError(comp, "%s: value reference %u is a fixed parameter; set it before fmi3ExitInitializationMode.",
                 function, vr);
        return false;
    }
    return true;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    ModelInstance *comp = (ModelInstance *)instance;
    size_t i;
    if (invalidState(comp, "fmi3SetFloat64", MASK_SET)) return fmi3Error;
    if (!scalarCounts(comp, "fmi3SetFloat64", nValueReferences, nValues)) return fmi3Error;
    if (nValueReferences == 0) return fmi3OK;
    if (nullPointer(comp, "fmi3SetFloat64", "valueReferences[]", valueReferences) ||
        nullPointer(comp, "fmi3SetFloat64", "values[]", values))
        return fmi3Error;
    for (i = 0; i < nValueReferences; i++) {
        Status s;
        if (!settable(comp, "fmi3SetFloat64", valueReferences[i])) return toFmi(comp, Error);
        if (!isfinite(values[i])) {
            logError(comp, "fmi3SetFloat64: value reference %u set to %g; values must be finite.",
                     valueReferences[i], values[i]);
            return toFmi(comp, Error);
        }
        s = setFloat64(comp, valueReferences[i], values[i]);
        if (s > Warning) return toFmi(comp, s);
    }
    comp->valuesDirty = true;
    return fmi3OK;
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Int32 values[], size_t nValues) {
    ModelInstance *comp = (ModelInstance *)instance;
    size_t i;
    if (invalidState(comp, "fmi3GetInt32", MASK_GET)) return fmi3Error;
    if (!scalarCounts(comp, "fmi3GetInt32", nValueReferences, nValues)) return fmi3Error;
    if (nValueReferences == 0) return fmi3OK;
    if (nullPointer(comp, "fmi3GetInt32", "valueReferences[]", valueReferences) ||
        nullPointer(comp, "fmi3GetInt32", "values[]", values))
        return fmi3Error;
    refresh(comp);
    for (i = 0; i < nValueReferences; i++) {
        int value = 0;
        Status s = getInt32(comp, valueReferences[i], &value);
        if (s > Warning) return toFmi(comp, s);
        values[i] = (fmi3Int32)value;
    }
    return fmi3OK;
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Int32 values[], size_t nValues) {
    ModelInstance *comp = (ModelInstance *)instance;
    size_t i;
    if (invalidState(comp, "fmi3SetInt32", MASK_SET)) return fmi3Error;
    if (!scalarCounts(comp, "fmi3SetInt32", nValueReferences, nValues)) return fmi3Error;
    if (nValueReferences == 0) return fmi3OK;
    if (nullPointer(comp, "fmi3SetInt32", "valueReferences[]", valueReferences) ||
        nullPointer(comp, "fmi3SetInt32", "values[]", values))
        return fmi3Error;
    for (i = 0; i < nValueReferences; i++) {
        Status s;
        if (!settable(comp, "fmi3SetInt32", valueReferences[i])) return toFmi(comp, Error);
        s = setInt32(comp, valueReferences[i], (int)values[i]);
        if (s > Warning) return toFmi(comp, s);
    }
    comp->valuesDirty = true;
    return fmi3OK;
}

static fmi3Status noVariablesOfType(fmi3Instance instance, const char *function, int allowed, size_t nvr) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (invalidState(comp, function, allowed)) return fmi3Error;
    if (nvr == 0) return fmi3OK;
    logError(comp, "%s: %s has no variables of this type.", function, MODEL_IDENTIFIER);
    return fail(comp);
}

/* Types the models do not use: any value reference is an error. */
#define NO_VARIABLES_GET(fn, type)                                                                             \
    fmi3Status fn(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,  \
                  type values[], size_t nValues) {                                                             \
        (void)valueReferences;                                                                                 \
        (void)values;                                                                                          \
        (void)nValues;                                                                                         \
        return noVariablesOfType(instance, #fn, MASK_GET, nValueReferences);                                   \
    }
#define NO_VARIABLES_SET(fn, type)                                                                             \
    fmi3Status fn(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,  \
                  const type values[], size_t nValues) {                                                       \
        (void)valueReferences;                                                                                 \
        (void)values;                                                                                          \
        (void)nValues;                                                                                         \
        return noVariablesOfType(instance, #fn, MASK_SET, nValueReferences);                                   \
    }

NO_VARIABLES_GET(fmi3GetFloat32, fmi3Float32)
NO_VARIABLES_GET(fmi3GetInt8, fmi3Int8)
NO_VARIABLES_GET(fmi3GetUInt8, fmi3UInt8)
NO_VARIABLES_GET(fmi3GetInt16, fmi3Int16)
NO_VARIABLES_GET(fmi3GetUInt16, fmi3UInt16)
NO_VARIABLES_GET(fmi3GetUInt32, fmi3UInt32)
NO_VARIABLES_GET(fmi3GetInt64, fmi3Int64)
NO_VARIABLES_GET(fmi3GetUInt64, fmi3UInt64)
NO_VARIABLES_GET(fmi3GetBoolean, fmi3Boolean)
NO_VARIABLES_GET(fmi3GetString, fmi3String)
NO_VARIABLES_SET(fmi3SetFloat32, fmi3Float32)
NO_VARIABLES_SET(fmi3SetInt8, fmi3Int8)
NO_VARIABLES_SET(fmi3SetUInt8, fmi3UInt8)
NO_VARIABLES_SET(fmi3SetInt16, fmi3Int16)
NO_VARIABLES_SET(fmi3SetUInt16, fmi3UInt16)
NO_VARIABLES_SET(fmi3SetUInt32, fmi3UInt32)
NO_VARIABLES_SET(fmi3SetInt64, fmi3Int64)
NO_VARIABLES_SET(fmi3SetUInt64, fmi3UInt64)
NO_VARIABLES_SET(fmi3SetBoolean, fmi3Boolean)
NO_VARIABLES_SET(fmi3SetString, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)valueReferences;
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return noVariablesOfType(instance, "fmi3GetBinary", MASK_GET, nValueReferences);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)valueReferences;
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return noVariablesOfType(instance, "fmi3SetBinary", MASK_SET, nValueReferences);
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Clock values[]) {
    (void)valueReferences;
    (void)values;
    return noVariablesOfType(instance, "fmi3GetClock", MASK_GET, nValueReferences);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Clock values[]) {
    (void)valueReferences;
    (void)values;
    return noVariablesOfType(instance, "fmi3SetClock", MASK_SET, nValueReferences);
}

/* ---- dependencies, derivatives, configuration, clocks: not declared ----------------- */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference;
    (void)nDependencies;
    return notSupported(instance, "fmi3GetNumberOfVariableDependencies");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent;
    (void)elementIndicesOfDependent;
    (void)independents;
    (void)elementIndicesOfIndependents;
    (void)dependencyKinds;
    (void)nDependencies;
    return notSupported(instance, "fmi3GetVariableDependencies");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns;
    (void)nUnknowns;
    (void)knowns;
    (void)nKnowns;
    (void)seed;
    (void)nSeed;
    (void)sensitivity;
    (void)nSensitivity;
    return notSupported(instance, "fmi3GetDirectionalDerivative");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns;
    (void)nUnknowns;
    (void)knowns;
    (void)nKnowns;
    (void)seed;
    (void)nSeed;
    (void)sensitivity;
    (void)nSensitivity;
    return notSupported(instance, "fmi3GetAdjointDerivative");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    return notSupported(instance, "fmi3EnterConfigurationMode");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    return notSupported(instance, "fmi3ExitConfigurationMode");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    (void)qualifiers;
    return notSupported(instance, "fmi3GetIntervalDecimal");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    (void)qualifiers;
    return notSupported(instance, "fmi3GetIntervalFraction");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    return notSupported(instance, "fmi3GetShiftDecimal");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    return notSupported(instance, "fmi3GetShiftFraction");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    return notSupported(instance, "fmi3SetIntervalDecimal");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    return notSupported(instance, "fmi3SetIntervalFraction");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    return notSupported(instance, "fmi3SetShiftDecimal");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    return notSupported(instance, "fmi3SetShiftFraction");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    return notSupported(instance, "fmi3EvaluateDiscreteStates");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference;
    (void)activationTime;
    return notSupported(instance, "fmi3ActivateModelPartition");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)orders;
    (void)values;
    (void)nValues;
    return notSupported(instance, "fmi3GetOutputDerivatives");
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    /* Only reachable from co-simulation Event Mode, which this FMU does not have. */
    ModelInstance *comp = (ModelInstance *)instance;
    if (invalidState(comp, "fmi3EnterStepMode", EventMode)) return fmi3Error;
    return notSupported(instance, "fmi3EnterStepMode");
}

/* ---- FMU state ------------------------------------------------------------------- */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ModelInstance *comp = (ModelInstance *)instance;
    SavedState *saved;
    if (invalidState(comp, "fmi3GetFMUState", MASK_FMU_STATE)) return fmi3Error;
    if (nullPointer(comp, "fmi3GetFMUState", "FMUState", FMUState)) return fmi3Error;
    saved = (SavedState *)*FMUState;
    if (!saved) {
        saved = (SavedState *)calloc(1, sizeof(SavedState));
        if (!saved) {
            logError(comp, "fmi3GetFMUState: out of memory.");
            return toFmi(comp, Error);
        }
    }
    saved->magic = STATE_MAGIC;
    saved->format = STATE_FORMAT;
    saved->dataSize = sizeof(ModelData);
    saved->startTime = comp->startTime;
    saved->nSteps = comp->nSteps;
    saved->time = comp->time;
    saved->state = (int)comp->state;
    saved->data = comp->data;
    *FMUState = saved;
    return fmi3OK;
}

/* The instance states a saved FMU state of this interface can hold. */
#ifdef CMMVIB_INTERFACE_ME
#define MASK_SAVED (Instantiated | InitializationMode | Terminated | EventMode | ContinuousTimeMode)
#else
#define MASK_SAVED (Instantiated | InitializationMode | StepComplete | StepFailed | Terminated)
#endif

static bool validSaved(ModelInstance *comp, const char *function, const SavedState *saved) {
    if (saved->magic != STATE_MAGIC || saved->format != STATE_FORMAT || saved->dataSize != sizeof(ModelData)) {
        logError(comp, "%s: the FMU state was not made by this version of %s.", function, MODEL_IDENTIFIER);
        return false;
    }
    if (!(saved->state & MASK_SAVED) || (saved->state & (saved->state - 1))) {
        logError(comp, "%s: the FMU state holds the instance state %d, which this %s build never saves "
                       "(a state of the other interface, or corrupted).", function, saved->state,
                 comp->modelExchange ? "model-exchange" : "co-simulation");
        return false;
    }
    return true;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    ModelInstance *comp = (ModelInstance *)instance;
    const SavedState *saved = (const SavedState *)FMUState;
    if (invalidState(comp, "fmi3SetFMUState", MASK_SET_FMU_STATE)) return fmi3Error;
    if (nullPointer(comp, "fmi3SetFMUState", "FMUState", FMUState)) return fmi3Error;
    if (!validSaved(comp, "fmi3SetFMUState", saved)) return toFmi(comp, Error);
    comp->startTime = saved->startTime;
    comp->nSteps = saved->nSteps;
    comp->time = saved->time;
    comp->state = (ModelState)saved->state;
    comp->data = saved->data;
    comp->valuesDirty = true;
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (invalidState(comp, "fmi3FreeFMUState", MASK_ANY)) return fmi3Error;
    if (!FMUState || !*FMUState) return fmi3OK;
    free(*FMUState);
    *FMUState = NULL;
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    ModelInstance *comp = (ModelInstance *)instance;
    (void)FMUState;
    if (invalidState(comp, "fmi3SerializedFMUStateSize", MASK_ANY)) return fmi3Error;
    if (nullPointer(comp, "fmi3SerializedFMUStateSize", "size", size)) return fmi3Error;
    *size = sizeof(SavedState);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (invalidState(comp, "fmi3SerializeFMUState", MASK_ANY)) return fmi3Error;
    if (nullPointer(comp, "fmi3SerializeFMUState", "FMUState", FMUState) ||
        nullPointer(comp, "fmi3SerializeFMUState", "serializedState", serializedState))
        return fmi3Error;
    if (size < sizeof(SavedState)) {
        logError(comp, "fmi3SerializeFMUState: buffer of %zu bytes, %zu needed.", size, sizeof(SavedState));
        return toFmi(comp, Error);
    }
    memcpy(serializedState, FMUState, sizeof(SavedState));
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    ModelInstance *comp = (ModelInstance *)instance;
    SavedState *saved, incoming;
    if (invalidState(comp, "fmi3DeserializeFMUState", MASK_ANY)) return fmi3Error;
    if (nullPointer(comp, "fmi3DeserializeFMUState", "serializedState", serializedState) ||
        nullPointer(comp, "fmi3DeserializeFMUState", "FMUState", FMUState))
        return fmi3Error;
    if (size != sizeof(SavedState)) {
        logError(comp, "fmi3DeserializeFMUState: %zu bytes given, %zu expected.", size, sizeof(SavedState));
        return toFmi(comp, Error);
    }
    /* checked before anything is written: a refused state leaves the caller's FMU state as it
     * was (one saved before an error must still restore the instance) */
    memcpy(&incoming, serializedState, sizeof(SavedState));
    if (!validSaved(comp, "fmi3DeserializeFMUState", &incoming)) return toFmi(comp, Error);
    saved = (SavedState *)*FMUState;
    if (!saved) {
        saved = (SavedState *)calloc(1, sizeof(SavedState));
        if (!saved) {
            logError(comp, "fmi3DeserializeFMUState: out of memory.");
            return toFmi(comp, Error);
        }
    }
    *saved = incoming;
    *FMUState = saved;
    return fmi3OK;
}

/* ---- model exchange ---------------------------------------------------------------- */

#ifdef CMMVIB_INTERFACE_ME

/* The model's rule, under a name no FMI argument shadows. */
static bool stepEventPending(const ModelInstance *comp) { return discreteStatesNeedUpdate(comp); }

static bool stateCount(ModelInstance *comp, const char *function, size_t n) {
    if (n != N_CONTINUOUS_STATES) {
        logError(comp, "%s: %zu continuous states given, %s has %zu.", function, n, MODEL_IDENTIFIER,
                 (size_t)N_CONTINUOUS_STATES);
        comp->state = ErrorState;
        return false;
    }
    return true;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (invalidState(comp, "fmi3UpdateDiscreteStates", EventMode)) return fmi3Error;
    if (nullPointer(comp, "fmi3UpdateDiscreteStates", "discreteStatesNeedUpdate", discreteStatesNeedUpdate) ||
        nullPointer(comp, "fmi3UpdateDiscreteStates", "terminateSimulation", terminateSimulation) ||
        nullPointer(comp, "fmi3UpdateDiscreteStates", "nominalsOfContinuousStatesChanged",
                    nominalsOfContinuousStatesChanged) ||
        nullPointer(comp, "fmi3UpdateDiscreteStates", "valuesOfContinuousStatesChanged",
                    valuesOfContinuousStatesChanged) ||
        nullPointer(comp, "fmi3UpdateDiscreteStates", "nextEventTimeDefined", nextEventTimeDefined) ||
        nullPointer(comp, "fmi3UpdateDiscreteStates", "nextEventTime", nextEventTime))
        return fmi3Error;
    if (stepEventPending(comp)) {
        updateDiscreteStates(comp);
        comp->valuesDirty = true;
    }
    *discreteStatesNeedUpdate = fmi3False; /* the rule reaches its fixed point in one update */
    *terminateSimulation = fmi3False;
    *nominalsOfContinuousStatesChanged = fmi3False;
    *valuesOfContinuousStatesChanged = fmi3False; /* only the discrete travel direction changes */
    *nextEventTimeDefined = fmi3False;
    *nextEventTime = 0.0;
    return fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (invalidState(comp, "fmi3EnterContinuousTimeMode", EventMode)) return fmi3Error;
    comp->state = ContinuousTimeMode;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    ModelInstance *comp = (ModelInstance *)instance;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (invalidState(comp, "fmi3CompletedIntegratorStep", ContinuousTimeMode)) return fmi3Error;
    if (nullPointer(comp, "fmi3CompletedIntegratorStep", "enterEventMode", enterEventMode) ||
        nullPointer(comp, "fmi3CompletedIntegratorStep", "terminateSimulation", terminateSimulation))
        return fmi3Error;
    *enterEventMode = stepEventPending(comp) ? fmi3True : fmi3False;
    *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    ModelInstance *comp = (ModelInstance *)instance;
    double steps;
    if (invalidState(comp, "fmi3SetTime", EventMode | ContinuousTimeMode)) return fmi3Error;
    if (!isfinite(time) || time < comp->startTime) {
        logError(comp, "fmi3SetTime: time = %.17g is before the start time %.17g.", time, comp->startTime);
        return fail(comp);
    }
    /* The solver-step counter of co-simulation, so that quantities indexed by it
     * (CmmPlant's noise sample) are the same at the same time. */
    steps = floor((time - comp->startTime) / FIXED_SOLVER_STEP + 1e-6);
    if (!solverStepsFit(0, steps)) {
        logError(comp, "fmi3SetTime: time = %.17g is %.17g solver steps of %g s after the start time %.17g; "
                       "the instance counts at most %.17g.", time, steps, FIXED_SOLVER_STEP, comp->startTime,
                 MAX_SOLVER_STEPS);
        return fail(comp);
    }
    comp->time = time;
    comp->nSteps = (uint64_t)steps;
    comp->valuesDirty = true;
    return fmi3OK;
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    ModelInstance *comp = (ModelInstance *)instance;
    size_t i;
    if (invalidState(comp, "fmi3SetContinuousStates", ContinuousTimeMode)) return fmi3Error;
    if (!stateCount(comp, "fmi3SetContinuousStates", nContinuousStates)) return fmi3Error;
    if (nullPointer(comp, "fmi3SetContinuousStates", "continuousStates[]", continuousStates)) return fmi3Error;
    for (i = 0; i < nContinuousStates; i++) {
        if (!isfinite(continuousStates[i])) {
            logError(comp, "fmi3SetContinuousStates: state %zu set to %g at t = %g s; states must be finite.", i,
                     continuousStates[i], comp->time);
            return fail(comp);
        }
    }
    setContinuousStates(comp, continuousStates);
    comp->valuesDirty = true;
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (invalidState(comp, "fmi3GetContinuousStateDerivatives",
                     InitializationMode | EventMode | ContinuousTimeMode | Terminated | ErrorState))
        return fmi3Error;
    if (!stateCount(comp, "fmi3GetContinuousStateDerivatives", nContinuousStates)) return fmi3Error;
    if (nullPointer(comp, "fmi3GetContinuousStateDerivatives", "derivatives[]", derivatives)) return fmi3Error;
    getDerivatives(comp, derivatives);
    return fmi3OK;
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    ModelInstance *comp = (ModelInstance *)instance;
    (void)eventIndicators;
    if (invalidState(comp, "fmi3GetEventIndicators",
                     InitializationMode | EventMode | ContinuousTimeMode | Terminated | ErrorState))
        return fmi3Error;
    if (nEventIndicators != 0) {
        logError(comp, "fmi3GetEventIndicators: %zu event indicators asked for; %s has none.", nEventIndicators,
                 MODEL_IDENTIFIER);
        return fail(comp);
    }
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (invalidState(comp, "fmi3GetContinuousStates", MASK_GET)) return fmi3Error;
    if (!stateCount(comp, "fmi3GetContinuousStates", nContinuousStates)) return fmi3Error;
    if (nullPointer(comp, "fmi3GetContinuousStates", "continuousStates[]", continuousStates)) return fmi3Error;
    getContinuousStates(comp, continuousStates);
    return fmi3OK;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    ModelInstance *comp = (ModelInstance *)instance;
    size_t i;
    if (invalidState(comp, "fmi3GetNominalsOfContinuousStates", MASK_GET | Instantiated)) return fmi3Error;
    if (!stateCount(comp, "fmi3GetNominalsOfContinuousStates", nContinuousStates)) return fmi3Error;
    if (nullPointer(comp, "fmi3GetNominalsOfContinuousStates", "nominals[]", nominals)) return fmi3Error;
    for (i = 0; i < nContinuousStates; i++) nominals[i] = 1.0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (invalidState(comp, "fmi3GetNumberOfEventIndicators", MASK_ANY)) return fmi3Error;
    if (nullPointer(comp, "fmi3GetNumberOfEventIndicators", "nEventIndicators", nEventIndicators)) return fmi3Error;
    *nEventIndicators = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (invalidState(comp, "fmi3GetNumberOfContinuousStates", MASK_ANY)) return fmi3Error;
    if (nullPointer(comp, "fmi3GetNumberOfContinuousStates", "nContinuousStates", nContinuousStates))
        return fmi3Error;
    *nContinuousStates = N_CONTINUOUS_STATES;
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    (void)currentCommunicationPoint;
    (void)communicationStepSize;
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)eventHandlingNeeded;
    (void)terminateSimulation;
    (void)earlyReturn;
    (void)lastSuccessfulTime;
    return notSupported(instance, "fmi3DoStep (this build is for model exchange only)");
}

#else /* CMMVIB_INTERFACE_CS */

/* Model-exchange entry points of a co-simulation build: refused. */
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    ModelInstance *comp = (ModelInstance *)instance;
    (void)discreteStatesNeedUpdate;
    (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined;
    (void)nextEventTime;
    if (invalidState(comp, "fmi3UpdateDiscreteStates", EventMode)) return fmi3Error;
    return notSupported(instance, "fmi3UpdateDiscreteStates");
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    return notSupported(instance, "fmi3EnterContinuousTimeMode (this build is for co-simulation only)");
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    return notSupported(instance, "fmi3CompletedIntegratorStep (this build is for co-simulation only)");
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    return notSupported(instance, "fmi3SetTime (this build is for co-simulation only)");
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates;
    (void)nContinuousStates;
    return notSupported(instance, "fmi3SetContinuousStates (this build is for co-simulation only)");
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    (void)derivatives;
    (void)nContinuousStates;
    return notSupported(instance, "fmi3GetContinuousStateDerivatives (this build is for co-simulation only)");
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    (void)eventIndicators;
    (void)nEventIndicators;
    return notSupported(instance, "fmi3GetEventIndicators (this build is for co-simulation only)");
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    (void)continuousStates;
    (void)nContinuousStates;
    return notSupported(instance, "fmi3GetContinuousStates (this build is for co-simulation only)");
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    (void)nominals;
    (void)nContinuousStates;
    return notSupported(instance, "fmi3GetNominalsOfContinuousStates (this build is for co-simulation only)");
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    (void)nEventIndicators;
    return notSupported(instance, "fmi3GetNumberOfEventIndicators (this build is for co-simulation only)");
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    (void)nContinuousStates;
    return notSupported(instance, "fmi3GetNumberOfContinuousStates (this build is for co-simulation only)");
}

/* ---- co-simulation stepping -------------------------------------------------------- */

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    ModelInstance *comp = (ModelInstance *)instance;
    double expected, ratio;
    uint64_t nSub, k;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (invalidState(comp, "fmi3DoStep", StepComplete)) return fmi3Error;
    if (nullPointer(comp, "fmi3DoStep", "eventHandlingNeeded", eventHandlingNeeded) ||
        nullPointer(comp, "fmi3DoStep", "terminateSimulation", terminateSimulation) ||
        nullPointer(comp, "fmi3DoStep", "earlyReturn", earlyReturn) ||
        nullPointer(comp, "fmi3DoStep", "lastSuccessfulTime", lastSuccessfulTime))
        return fmi3Error;
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    expected = modelTime(comp);
    *lastSuccessfulTime = expected;
    if (!isfinite(currentCommunicationPoint) ||
        fabs(currentCommunicationPoint - expected) > communicationTolerance(expected)) {
        logError(comp, "fmi3DoStep: currentCommunicationPoint = %.17g, expected %.17g (the end of the last step).",
                 currentCommunicationPoint, expected);
        return fail(comp);
    }
    ratio = communicationStepSize / FIXED_SOLVER_STEP;
    if (!isfinite(ratio) || ratio < 0.5 ||
        fabs(ratio - floor(ratio + 0.5)) * FIXED_SOLVER_STEP > stepSizeTolerance(expected)) {
        logError(comp, "fmi3DoStep: communicationStepSize = %.17g is not a positive multiple of the fixed solver "
                       "step %.17g s.", communicationStepSize, FIXED_SOLVER_STEP);
        return fail(comp);
    }
    if (!solverStepsFit(comp->nSteps, floor(ratio + 0.5))) {
        logError(comp, "fmi3DoStep: communicationStepSize = %.17g s is too long: %.17g solver steps of %g s, "
                       "and the instance counts at most %.17g from its start time.", communicationStepSize,
                 floor(ratio + 0.5), FIXED_SOLVER_STEP, MAX_SOLVER_STEPS);
        return fail(comp);
    }
    nSub = (uint64_t)floor(ratio + 0.5);
    if (comp->stopTimeDefined &&
        expected + (double)nSub * FIXED_SOLVER_STEP > comp->stopTime + communicationTolerance(comp->stopTime)) {
        logError(comp, "fmi3DoStep: a step from %.17g s by %.17g s passes the stop time %.17g s set by "
                       "fmi3EnterInitializationMode.", currentCommunicationPoint, communicationStepSize,
                 comp->stopTime);
        return fail(comp);
    }
    for (k = 0; k < nSub; k++) {
        Status s = doFixedStep(comp);
        if (s > Warning) {
            logError(comp, "fmi3DoStep: the model failed at t = %.17g s.", modelTime(comp));
            *lastSuccessfulTime = modelTime(comp);
            return fail(comp);
        }
        comp->nSteps++;
    }
    *lastSuccessfulTime = modelTime(comp);
    comp->valuesDirty = true;
    return fmi3OK;
}

#endif
