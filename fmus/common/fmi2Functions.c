/* Shared FMI 2.0 glue for every cmmvib model: co-simulation and, built with
 * CMMVIB_INTERFACE_ME for a model with continuous states, model exchange.
 *
 * This file is never edited per model: a model is config.h + model.c (see
 * model.h). The glue enforces the FMI 2.0 state machine (every
 * entry point checks the allowed states and logs "Illegal call sequence"),
 * keeps time as an integer count of fixed solver steps, refuses a
 * communication point that is not the expected one, rejects NaN inputs, moves
 * the instance to the error state on any error, and implements FMU state
 * get/set/serialise as a copy of the model's plain-data struct.
 *
 * Model exchange works as in the FMI 3.0 glue (fmi3Functions.c): the importer
 * sets time and states, the derivatives are the ones the co-simulation step
 * integrates, the model's discrete rule is a step event reported by
 * fmi2CompletedIntegratorStep and applied by fmi2NewDiscreteStates; no event
 * indicators, no time events. A model-exchange build refuses co-simulation and
 * the other way round.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "glue.h"
#include "model.h"

#if defined(CMMVIB_INTERFACE_ME) && !defined(HAS_CONTINUOUS_STATES)
#error "model exchange needs a model with continuous states (HAS_CONTINUOUS_STATES)"
#endif

#ifdef CMMVIB_INTERFACE_ME
/* Value reference of the independent variable "time" the FMI 2.0 model-exchange description
 * declares (models number their variables from 1; the co-simulation description has none). */
#define VR_TIME 0u
#endif

#define MASK_ANY (StartAndEnd | Instantiated | InitializationMode | StepComplete | StepFailed | Terminated | \
                  ErrorState | EventMode | ContinuousTimeMode)
#define MASK_SET_REAL (Instantiated | InitializationMode | StepComplete | EventMode | ContinuousTimeMode)
#define MASK_GET (InitializationMode | StepComplete | StepFailed | Terminated | ErrorState | EventMode | \
                  ContinuousTimeMode)
#define MASK_FMU_STATE (Instantiated | InitializationMode | StepComplete | StepFailed | Terminated | EventMode | \
                        ContinuousTimeMode)
/* Setting an FMU state is allowed in the error state too, so that an instance can be
 * restored from a state saved before the error (FMI 2.0 section 2.1.3). */
#define MASK_SET_FMU_STATE (MASK_FMU_STATE | ErrorState)

/* Serialised state layout: magic, format version, size of ModelData, then the
 * instance's time counters and ModelData itself. */
#define STATE_MAGIC 0x434d4d56u /* "CMMV" */
#define STATE_FORMAT 2u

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

/* ---- logging ------------------------------------------------------------- */

static void logv(ModelInstance *comp, fmi2Status status, const char *category, const char *fmt, va_list args) {
    char buffer[1024];
    if (!comp || !comp->logger) return;
    if (status == fmi2OK && !comp->logEvents) return;
    vsnprintf(buffer, sizeof(buffer), fmt, args);
    /* The formatted text is passed as the message itself (importers such as
     * FMPy print it without formatting); a '%' left in it would be read as a
     * conversion by an importer that does format, so it is replaced. */
    for (char *p = buffer; *p; p++)
        if (*p == '%') *p = '#';
    comp->logger(comp->componentEnvironment, comp->instanceName, status, category, buffer);
}

void logError(ModelInstance *comp, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    logv(comp, fmi2Error, LOG_STATUS_ERROR, fmt, args);
    va_end(args);
}

void logWarning(ModelInstance *comp, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    logv(comp, fmi2Warning, LOG_STATUS_WARNING, fmt, args);
    va_end(args);
}

void logEvent(ModelInstance *comp, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    logv(comp, fmi2OK, LOG_EVENTS, fmt, args);
    va_end(args);
}

double modelTime(const ModelInstance *comp) {
    if (comp->modelExchange) return comp->time;
    return comp->startTime + (double)comp->nSteps * FIXED_SOLVER_STEP;
}

const char *const FN_GET_FLOAT64 = "fmi2GetReal";
const char *const FN_SET_FLOAT64 = "fmi2SetReal";
const char *const FN_GET_INT32 = "fmi2GetInteger";
const char *const FN_SET_INT32 = "fmi2SetInteger";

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

static fmi2Status toFmi(ModelInstance *comp, Status status) {
    switch (status) {
        case OK: return fmi2OK;
        case Warning: return fmi2Warning;
        case Discard: return fmi2Discard;
        case Error: comp->state = ErrorState; return fmi2Error;
        default: comp->state = ErrorState; return fmi2Fatal;
    }
}

/* ---- inquiry --------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    ModelInstance *comp = (ModelInstance *)c;
    if (invalidState(comp, "fmi2SetDebugLogging", MASK_ANY)) return fmi2Error;
    if (!setLogCategories(comp, loggingOn ? true : false, nCategories, categories, "fmi2SetDebugLogging"))
        return fmi2Warning;
    return fmi2OK;
}

/* ---- creation and destruction ------------------------------------------------ */

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    ModelInstance *comp;
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    comp = (ModelInstance *)functions->allocateMemory(1, sizeof(ModelInstance));
    if (!comp) return NULL;
    memset(comp, 0, sizeof(*comp));
    snprintf(comp->instanceName, sizeof(comp->instanceName), "%s", instanceName ? instanceName : "?");
    comp->componentEnvironment = functions->componentEnvironment;
    comp->logger = (LogMessageFn)functions->logger;
    comp->allocateMemory = functions->allocateMemory;
    comp->freeMemory = functions->freeMemory;
    comp->loggingOn = comp->logEvents = loggingOn ? true : false;
    comp->state = Instantiated;
    if (!instanceName || !instanceName[0]) {
        logError(comp, "fmi2Instantiate: the instance name must not be empty.");
        functions->freeMemory(comp);
        return NULL;
    }
#ifdef CMMVIB_INTERFACE_ME
    if (fmuType != fmi2ModelExchange) {
        logError(comp, "fmi2Instantiate: this build of %s is for model exchange only.", MODEL_IDENTIFIER);
        functions->freeMemory(comp);
        return NULL;
    }
    comp->modelExchange = true;
#else
    if (fmuType != fmi2CoSimulation) {
        logError(comp, "fmi2Instantiate: %s supports co-simulation only.", MODEL_IDENTIFIER);
        functions->freeMemory(comp);
        return NULL;
    }
#endif
    if (!fmuGUID || strcmp(fmuGUID, INSTANTIATION_TOKEN) != 0) {
        logError(comp, "fmi2Instantiate: wrong GUID %s, expected %s.", fmuGUID ? fmuGUID : "NULL",
                 INSTANTIATION_TOKEN);
        functions->freeMemory(comp);
        return NULL;
    }
    setStartValues(comp);
    comp->valuesDirty = true;
    return comp;
}

void fmi2FreeInstance(fmi2Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!comp) return;
    comp->freeMemory(comp);
}

/* ---- initialisation, termination, reset ---------------------------------------- */

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    ModelInstance *comp = (ModelInstance *)c;
    (void)toleranceDefined;
    (void)tolerance;
    if (invalidState(comp, "fmi2SetupExperiment", Instantiated)) return fmi2Error;
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime))) {
        logError(comp, "fmi2SetupExperiment: invalid start time %g or stop time %g.", startTime, stopTime);
        comp->state = ErrorState;
        return fmi2Error;
    }
    comp->startTime = startTime;
    comp->time = startTime;
    comp->stopTimeDefined = stopTimeDefined ? true : false;
    comp->stopTime = stopTimeDefined ? stopTime : 0.0;
    comp->nSteps = 0;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (invalidState(comp, "fmi2EnterInitializationMode", Instantiated)) return fmi2Error;
    comp->state = InitializationMode;
    comp->valuesDirty = true;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    Status status;
    if (invalidState(comp, "fmi2ExitInitializationMode", InitializationMode)) return fmi2Error;
    status = initializeModel(comp);
    if (status > Warning) return toFmi(comp, status);
    comp->valuesDirty = true;
    /* Model exchange continues in Event Mode (FMI 2.0 section 3.1), co-simulation stepping. */
    comp->state = comp->modelExchange ? EventMode : StepComplete;
    return toFmi(comp, status);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (invalidState(comp, "fmi2Terminate", StepComplete | StepFailed | EventMode | ContinuousTimeMode))
        return fmi2Error;
    comp->state = Terminated;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (invalidState(comp, "fmi2Reset", MASK_ANY)) return fmi2Error;
    comp->state = Instantiated;
    comp->startTime = 0.0;
    comp->stopTimeDefined = false;
    comp->stopTime = 0.0;
    comp->time = 0.0;
    comp->nSteps = 0;
    setStartValues(comp);
    comp->valuesDirty = true;
    return fmi2OK;
}

/* ---- get and set ---------------------------------------------------------------- */

static void refresh(ModelInstance *comp) {
    if (comp->valuesDirty) {
        calculateValues(comp);
        comp->valuesDirty = false;
    }
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    ModelInstance *comp = (ModelInstance *)c;
    size_t i;
    if (invalidState(comp, "fmi2GetReal", MASK_GET)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    if (nullPointer(comp, "fmi2GetReal", "vr[]", vr) || nullPointer(comp, "fmi2GetReal", "value[]", value))
        return fmi2Error;
    refresh(comp);
    for (i = 0; i < nvr; i++) {
        Status s;
#ifdef CMMVIB_INTERFACE_ME
        if (vr[i] == VR_TIME) {
            value[i] = modelTime(comp);
            continue;
        }
#endif
        s = getFloat64(comp, vr[i], &value[i]);
        if (s > Warning) return toFmi(comp, s);
    }
    return fmi2OK;
}

static bool settable(ModelInstance *comp, const char *function, unsigned int vr) {
    int kind = variableKind(vr);
#ifdef CMMVIB_INTERFACE_ME
    if (vr == VR_TIME) {
        logError(comp, "%s: value reference 0 is the independent variable time; set it with fmi2SetTime.", function);
        return false;
    }
#endif
    if (kind < 0) {
        logError(comp, "%s: unknown value reference %u.", function, vr);
        return false;
    }
    if (kind == VarOutput || kind == VarLocal) {
        logError(comp, "%s: value reference %u is not an input or parameter; it cannot be set.", function, vr);
        return false;
    }
    if (kind == VarFixedParameter && !(comp->state & (Instantiated | InitializationMode))) {
        logError(comp, "%s: value reference %u is a fixed parameter; set it before fmi2ExitInitializationMode.",
                 function, vr);
        return false;
    }
    return true;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    ModelInstance *comp = (ModelInstance *)c;
    size_t i;
    if (invalidState(comp, "fmi2SetReal", MASK_SET_REAL)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    if (nullPointer(comp, "fmi2SetReal", "vr[]", vr) || nullPointer(comp, "fmi2SetReal", "value[]", value))
        return fmi2Error;
    for (i = 0; i < nvr; i++) {
        Status s;
        if (!settable(comp, "fmi2SetReal", vr[i])) return toFmi(comp, Error);
        if (!isfinite(value[i])) {
            logError(comp, "fmi2SetReal: value reference %u set to %g; values must be finite.", vr[i], value[i]);
            return toFmi(comp, Error);
        }
        s = setFloat64(comp, vr[i], value[i]);
        if (s > Warning) return toFmi(comp, s);
    }
    comp->valuesDirty = true;
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    ModelInstance *comp = (ModelInstance *)c;
    size_t i;
    if (invalidState(comp, "fmi2GetInteger", MASK_GET)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    if (nullPointer(comp, "fmi2GetInteger", "vr[]", vr) || nullPointer(comp, "fmi2GetInteger", "value[]", value))
        return fmi2Error;
    refresh(comp);
    for (i = 0; i < nvr; i++) {
        Status s = getInt32(comp, vr[i], &value[i]);
        if (s > Warning) return toFmi(comp, s);
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    ModelInstance *comp = (ModelInstance *)c;
    size_t i;
    if (invalidState(comp, "fmi2SetInteger", MASK_SET_REAL)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    if (nullPointer(comp, "fmi2SetInteger", "vr[]", vr) || nullPointer(comp, "fmi2SetInteger", "value[]", value))
        return fmi2Error;
    for (i = 0; i < nvr; i++) {
        Status s;
        if (!settable(comp, "fmi2SetInteger", vr[i])) return toFmi(comp, Error);
        s = setInt32(comp, vr[i], value[i]);
        if (s > Warning) return toFmi(comp, s);
    }
    comp->valuesDirty = true;
    return fmi2OK;
}

static fmi2Status noVariablesOfType(ModelInstance *comp, const char *function, int allowed, size_t nvr) {
    if (invalidState(comp, function, allowed)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    logError(comp, "%s: %s has no variables of this type.", function, MODEL_IDENTIFIER);
    comp->state = ErrorState;
    return fmi2Error;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    (void)vr;
    (void)value;
    return noVariablesOfType((ModelInstance *)c, "fmi2GetBoolean", MASK_GET, nvr);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    (void)vr;
    (void)value;
    return noVariablesOfType((ModelInstance *)c, "fmi2SetBoolean", MASK_SET_REAL, nvr);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    (void)vr;
    (void)value;
    return noVariablesOfType((ModelInstance *)c, "fmi2GetString", MASK_GET, nvr);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    (void)vr;
    (void)value;
    return noVariablesOfType((ModelInstance *)c, "fmi2SetString", MASK_SET_REAL, nvr);
}

/* ---- FMU state ------------------------------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ModelInstance *comp = (ModelInstance *)c;
    SavedState *saved;
    if (invalidState(comp, "fmi2GetFMUstate", MASK_FMU_STATE)) return fmi2Error;
    if (nullPointer(comp, "fmi2GetFMUstate", "FMUstate", FMUstate)) return fmi2Error;
    saved = (SavedState *)*FMUstate;
    if (!saved) {
        saved = (SavedState *)comp->allocateMemory(1, sizeof(SavedState));
        if (!saved) {
            logError(comp, "fmi2GetFMUstate: out of memory.");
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
    *FMUstate = saved;
    return fmi2OK;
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

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    ModelInstance *comp = (ModelInstance *)c;
    const SavedState *saved = (const SavedState *)FMUstate;
    if (invalidState(comp, "fmi2SetFMUstate", MASK_SET_FMU_STATE)) return fmi2Error;
    if (nullPointer(comp, "fmi2SetFMUstate", "FMUstate", FMUstate)) return fmi2Error;
    if (!validSaved(comp, "fmi2SetFMUstate", saved)) return toFmi(comp, Error);
    comp->startTime = saved->startTime;
    comp->nSteps = saved->nSteps;
    comp->time = saved->time;
    comp->state = (ModelState)saved->state;
    comp->data = saved->data;
    comp->valuesDirty = true;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ModelInstance *comp = (ModelInstance *)c;
    if (invalidState(comp, "fmi2FreeFMUstate", MASK_ANY)) return fmi2Error;
    if (!FMUstate || !*FMUstate) return fmi2OK;
    comp->freeMemory(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    ModelInstance *comp = (ModelInstance *)c;
    (void)FMUstate;
    if (invalidState(comp, "fmi2SerializedFMUstateSize", MASK_ANY)) return fmi2Error;
    if (nullPointer(comp, "fmi2SerializedFMUstateSize", "size", size)) return fmi2Error;
    *size = sizeof(SavedState);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    ModelInstance *comp = (ModelInstance *)c;
    if (invalidState(comp, "fmi2SerializeFMUstate", MASK_ANY)) return fmi2Error;
    if (nullPointer(comp, "fmi2SerializeFMUstate", "FMUstate", FMUstate) ||
        nullPointer(comp, "fmi2SerializeFMUstate", "serializedState", serializedState))
        return fmi2Error;
    if (size < sizeof(SavedState)) {
        logError(comp, "fmi2SerializeFMUstate: buffer of %zu bytes, %zu needed.", size, sizeof(SavedState));
        return toFmi(comp, Error);
    }
    memcpy(serializedState, FMUstate, sizeof(SavedState));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    ModelInstance *comp = (ModelInstance *)c;
    SavedState *saved, incoming;
    if (invalidState(comp, "fmi2DeSerializeFMUstate", MASK_ANY)) return fmi2Error;
    if (nullPointer(comp, "fmi2DeSerializeFMUstate", "serializedState", serializedState) ||
        nullPointer(comp, "fmi2DeSerializeFMUstate", "FMUstate", FMUstate))
        return fmi2Error;
    if (size != sizeof(SavedState)) {
        logError(comp, "fmi2DeSerializeFMUstate: %zu bytes given, %zu expected.", size, sizeof(SavedState));
        return toFmi(comp, Error);
    }
    /* checked before anything is written: a refused state leaves the caller's FMU state as it
     * was (one saved before an error must still restore the instance) */
    memcpy(&incoming, serializedState, sizeof(SavedState));
    if (!validSaved(comp, "fmi2DeSerializeFMUstate", &incoming)) return toFmi(comp, Error);
    saved = (SavedState *)*FMUstate;
    if (!saved) {
        saved = (SavedState *)comp->allocateMemory(1, sizeof(SavedState));
        if (!saved) {
            logError(comp, "fmi2DeSerializeFMUstate: out of memory.");
            return toFmi(comp, Error);
        }
    }
    *saved = incoming;
    *FMUstate = saved;
    return fmi2OK;
}

/* ---- capabilities not provided: answer with a logged error ------------------------ */

static fmi2Status notSupported(fmi2Component c, const char *function) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!comp) return fmi2Error;
    logError(comp, "%s: not supported by %s (the model description does not declare it).", function,
             MODEL_IDENTIFIER);
    comp->state = ErrorState;
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    return notSupported(c, "fmi2GetDirectionalDerivative");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return notSupported(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return notSupported(c, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2CancelStep(fmi2Component c) { return notSupported(c, "fmi2CancelStep"); }

/* The status inquiries: informational (an importer may ask after any step), and this FMU
 * never returns fmi2Pending, so there is no status to give: fmi2Discard, the instance
 * left as it is (an error would end it over a question). */
static fmi2Status statusNotAvailable(fmi2Component c, const char *function) {
    ModelInstance *comp = (ModelInstance *)c;
    if (invalidState(comp, function, MASK_GET)) return fmi2Error;
    if (comp->logger)
        comp->logger(comp->componentEnvironment, comp->instanceName, fmi2Discard, LOG_STATUS_WARNING,
                     "status not available: this FMU completes every step (never fmi2Pending)");
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s;
    (void)value;
    return statusNotAvailable(c, "fmi2GetStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    (void)s;
    (void)value;
    return statusNotAvailable(c, "fmi2GetRealStatus");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s;
    (void)value;
    return statusNotAvailable(c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s;
    (void)value;
    return statusNotAvailable(c, "fmi2GetBooleanStatus");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s;
    (void)value;
    return statusNotAvailable(c, "fmi2GetStringStatus");
}

/* ---- stepping ------------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    ModelInstance *comp = (ModelInstance *)c;
    double expected, ratio;
    uint64_t nSub, k;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (invalidState(comp, "fmi2DoStep", StepComplete)) return fmi2Error;
    expected = modelTime(comp);
    if (!isfinite(currentCommunicationPoint) ||
        fabs(currentCommunicationPoint - expected) > communicationTolerance(expected)) {
        logError(comp, "fmi2DoStep: currentCommunicationPoint = %.17g, expected %.17g (the end of the last step).",
                 currentCommunicationPoint, expected);
        comp->state = ErrorState;
        return fmi2Error;
    }
    ratio = communicationStepSize / FIXED_SOLVER_STEP;
    if (!isfinite(ratio) || ratio < 0.5 ||
        fabs(ratio - floor(ratio + 0.5)) * FIXED_SOLVER_STEP > stepSizeTolerance(expected)) {
        logError(comp, "fmi2DoStep: communicationStepSize = %.17g is not a positive multiple of the fixed solver "
                       "step %.17g s.", communicationStepSize, FIXED_SOLVER_STEP);
        comp->state = ErrorState;
        return fmi2Error;
    }
    if (!solverStepsFit(comp->nSteps, floor(ratio + 0.5))) {
        logError(comp, "fmi2DoStep: communicationStepSize = %.17g s is too long: %.17g solver steps of %g s, "
                       "and the instance counts at most %.17g from its start time.", communicationStepSize,
                 floor(ratio + 0.5), FIXED_SOLVER_STEP, MAX_SOLVER_STEPS);
        comp->state = ErrorState;
        return fmi2Error;
    }
    nSub = (uint64_t)floor(ratio + 0.5);
    if (comp->stopTimeDefined &&
        expected + (double)nSub * FIXED_SOLVER_STEP > comp->stopTime + communicationTolerance(comp->stopTime)) {
        logError(comp, "fmi2DoStep: a step from %.17g s by %.17g s passes the stop time %.17g s set by "
                       "fmi2SetupExperiment.", currentCommunicationPoint, communicationStepSize, comp->stopTime);
        comp->state = ErrorState;
        return fmi2Error;
    }
    for (k = 0; k < nSub; k++) {
        Status s = doFixedStep(comp);
        if (s > Warning) {
            logError(comp, "fmi2DoStep: the model failed at t = %.17g s.", modelTime(comp));
            comp->state = ErrorState;
            return fmi2Error;
        }
        comp->nSteps++;
    }
    comp->valuesDirty = true;
    return fmi2OK;
}

/* ---- model exchange -------------------------------------------------------------------- */

#ifdef CMMVIB_INTERFACE_ME

static bool stateCount(ModelInstance *comp, const char *function, size_t n) {
    if (n != N_CONTINUOUS_STATES) {
        logError(comp, "%s: %zu continuous states given, %s has %zu.", function, n, MODEL_IDENTIFIER,
                 (size_t)N_CONTINUOUS_STATES);
        comp->state = ErrorState;
        return false;
    }
    return true;
}

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (invalidState(comp, "fmi2EnterEventMode", ContinuousTimeMode)) return fmi2Error;
    comp->state = EventMode;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    ModelInstance *comp = (ModelInstance *)c;
    if (invalidState(comp, "fmi2NewDiscreteStates", EventMode)) return fmi2Error;
    if (nullPointer(comp, "fmi2NewDiscreteStates", "eventInfo", eventInfo)) return fmi2Error;
    if (discreteStatesNeedUpdate(comp)) {
        updateDiscreteStates(comp);
        comp->valuesDirty = true;
    }
    eventInfo->newDiscreteStatesNeeded = fmi2False; /* the rule reaches its fixed point in one update */
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = fmi2False;
    eventInfo->nextEventTimeDefined = fmi2False;
    eventInfo->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (invalidState(comp, "fmi2EnterContinuousTimeMode", EventMode)) return fmi2Error;
    comp->state = ContinuousTimeMode;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    ModelInstance *comp = (ModelInstance *)c;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (invalidState(comp, "fmi2CompletedIntegratorStep", ContinuousTimeMode)) return fmi2Error;
    if (nullPointer(comp, "fmi2CompletedIntegratorStep", "enterEventMode", enterEventMode) ||
        nullPointer(comp, "fmi2CompletedIntegratorStep", "terminateSimulation", terminateSimulation))
        return fmi2Error;
    *enterEventMode = discreteStatesNeedUpdate(comp) ? fmi2True : fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    ModelInstance *comp = (ModelInstance *)c;
    double steps;
    if (invalidState(comp, "fmi2SetTime", EventMode | ContinuousTimeMode)) return fmi2Error;
    if (!isfinite(time) || time < comp->startTime) {
        logError(comp, "fmi2SetTime: time = %.17g is before the start time %.17g.", time, comp->startTime);
        comp->state = ErrorState;
        return fmi2Error;
    }
    steps = floor((time - comp->startTime) / FIXED_SOLVER_STEP + 1e-6);
    if (!solverStepsFit(0, steps)) {
        logError(comp, "fmi2SetTime: time = %.17g is %.17g solver steps of %g s after the start time %.17g; "
                       "the instance counts at most %.17g.", time, steps, FIXED_SOLVER_STEP, comp->startTime,
                 MAX_SOLVER_STEPS);
        comp->state = ErrorState;
        return fmi2Error;
    }
    comp->time = time;
    /* the co-simulation solver-step counter, so that the noise sample at a time is the same */
    comp->nSteps = (uint64_t)steps;
    comp->valuesDirty = true;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    ModelInstance *comp = (ModelInstance *)c;
    size_t i;
    if (invalidState(comp, "fmi2SetContinuousStates", ContinuousTimeMode)) return fmi2Error;
    if (!stateCount(comp, "fmi2SetContinuousStates", nx)) return fmi2Error;
    if (nullPointer(comp, "fmi2SetContinuousStates", "x[]", x)) return fmi2Error;
    for (i = 0; i < nx; i++) {
        if (!isfinite(x[i])) {
            logError(comp, "fmi2SetContinuousStates: state %zu set to %g at t = %g s; states must be finite.", i,
                     x[i], comp->time);
            comp->state = ErrorState;
            return fmi2Error;
        }
    }
    setContinuousStates(comp, x);
    comp->valuesDirty = true;
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    ModelInstance *comp = (ModelInstance *)c;
    if (invalidState(comp, "fmi2GetDerivatives", MASK_GET)) return fmi2Error;
    if (!stateCount(comp, "fmi2GetDerivatives", nx)) return fmi2Error;
    if (nullPointer(comp, "fmi2GetDerivatives", "derivatives[]", derivatives)) return fmi2Error;
    getDerivatives(comp, derivatives);
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    ModelInstance *comp = (ModelInstance *)c;
    (void)eventIndicators;
    if (invalidState(comp, "fmi2GetEventIndicators", MASK_GET)) return fmi2Error;
    if (ni != 0) {
        logError(comp, "fmi2GetEventIndicators: %zu event indicators asked for; %s has none.", ni, MODEL_IDENTIFIER);
        comp->state = ErrorState;
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    ModelInstance *comp = (ModelInstance *)c;
    if (invalidState(comp, "fmi2GetContinuousStates", MASK_GET)) return fmi2Error;
    if (!stateCount(comp, "fmi2GetContinuousStates", nx)) return fmi2Error;
    if (nullPointer(comp, "fmi2GetContinuousStates", "x[]", x)) return fmi2Error;
    getContinuousStates(comp, x);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    ModelInstance *comp = (ModelInstance *)c;
    size_t i;
    if (invalidState(comp, "fmi2GetNominalsOfContinuousStates", MASK_GET | Instantiated)) return fmi2Error;
    if (!stateCount(comp, "fmi2GetNominalsOfContinuousStates", nx)) return fmi2Error;
    if (nullPointer(comp, "fmi2GetNominalsOfContinuousStates", "x_nominal[]", x_nominal)) return fmi2Error;
    for (i = 0; i < nx; i++) x_nominal[i] = 1.0;
    return fmi2OK;
}

#endif
