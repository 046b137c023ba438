/* The interface between the shared FMI glue (fmi2Functions.c or
 * fmi3Functions.c; one of them is compiled into a binary) and one model's
 * physics (model.c). The glue owns the FMI state machine, logging, time and
 * FMU-state copies; a model only sets start values, checks and stores values
 * by value reference, and advances its state by one fixed solver step.
 * A model with continuous states (config.h defines HAS_CONTINUOUS_STATES) also
 * exposes them and their derivatives, so that the FMI 3.0 glue can offer it
 * for model exchange; its fixed step then uses the same derivative function.
 *
 * Each model folder provides config.h with:
 *   MODEL_IDENTIFIER, INSTANTIATION_TOKEN, FIXED_SOLVER_STEP [s],
 *   the ValueReference enum (must match modelDescription.xml: a test checks it),
 *   and `typedef struct {...} ModelData;` holding ALL parameters, inputs and
 *   states as plain values (no pointers), so that an FMU state is a memcpy.
 */
#ifndef CMMVIB_MODEL_H
#define CMMVIB_MODEL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "config.h"

typedef enum { OK, Warning, Discard, Error, Fatal } Status;

/* FMI co-simulation and model-exchange states, as bits so that a call can name
 * its allowed set. StepComplete is FMI 3.0's Step Mode; EventMode and
 * ContinuousTimeMode are used by FMI 3.0 model exchange only. */
typedef enum {
    StartAndEnd        = 1 << 0,
    Instantiated       = 1 << 1,
    InitializationMode = 1 << 2,
    StepComplete       = 1 << 3,
    StepFailed         = 1 << 4,
    Terminated         = 1 << 5,
    ErrorState         = 1 << 6,
    EventMode          = 1 << 7,
    ContinuousTimeMode = 1 << 8
} ModelState;

/* Variability classes a model reports for a value reference, to police set calls. */
typedef enum { VarFixedParameter, VarTunableParameter, VarInput, VarOutput, VarLocal } VarKind;

typedef struct ModelInstance ModelInstance;

typedef void (*LogMessageFn)(void *environment, const char *instanceName, int status,
                             const char *category, const char *message, ...);
/* FMI 3.0's logger: no instance name, no formatting. */
typedef void (*LogMessage3Fn)(void *environment, int status, const char *category, const char *message);

struct ModelInstance {
    char instanceName[128];
    void *componentEnvironment;
    LogMessageFn logger;      /* FMI 2.0 */
    LogMessage3Fn logMessage; /* FMI 3.0 */
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    bool loggingOn;
    bool logEvents;           /* loggingOn and the category logEvents selected (all when none named) */
    ModelState state;
    double startTime;
    bool stopTimeDefined;     /* a step may not pass stopTime (FMI: the FMU returns an error) */
    double stopTime;
    uint64_t nSteps;          /* fixed solver steps since startTime: time = startTime + nSteps*FIXED_SOLVER_STEP */
    bool modelExchange;       /* FMI 3.0 model exchange: the importer sets time (and nSteps follows it) */
    double time;              /* model-exchange time, set by fmi3SetTime */
    bool valuesDirty;         /* outputs must be recomputed before the next get */
    ModelData data;           /* everything the model knows: copied whole by fmi2GetFMUstate */
};

/* Log through the importer's callback, formatted; a no-op when no logger. */
void logError(ModelInstance *comp, const char *fmt, ...);
void logWarning(ModelInstance *comp, const char *fmt, ...);
void logEvent(ModelInstance *comp, const char *fmt, ...);

/* Current simulation time: from the integer step count in co-simulation, as
 * set by the importer in model exchange. */
double modelTime(const ModelInstance *comp);

/* Names of the glue's entry points, for the model's error messages
 * ("fmi2SetReal" or "fmi3SetFloat64" ...). */
extern const char *const FN_GET_FLOAT64;
extern const char *const FN_SET_FLOAT64;
extern const char *const FN_GET_INT32;
extern const char *const FN_SET_INT32;

/* --- implemented by each model's model.c --------------------------------- */
void setStartValues(ModelInstance *comp);
/* Called on leaving initialization mode: check the parameter set as a whole and
 * compute derived quantities (initial equilibrium, filter coefficients ...). */
Status initializeModel(ModelInstance *comp);
/* Recompute outputs from states and inputs (called lazily before a get). */
void calculateValues(ModelInstance *comp);
/* Advance the state by one FIXED_SOLVER_STEP with inputs held. */
Status doFixedStep(ModelInstance *comp);
/* Kind of a value reference, or -1 when unknown. */
int variableKind(unsigned int vr);
Status getFloat64(ModelInstance *comp, unsigned int vr, double *value);
Status setFloat64(ModelInstance *comp, unsigned int vr, double value);
Status getInt32(ModelInstance *comp, unsigned int vr, int *value);
Status setInt32(ModelInstance *comp, unsigned int vr, int value);

#ifdef HAS_CONTINUOUS_STATES
/* Model exchange (N_CONTINUOUS_STATES states, in the order of the model
 * description's ContinuousStateDerivative elements). */
void getContinuousStates(const ModelInstance *comp, double x[]);
void setContinuousStates(ModelInstance *comp, const double x[]);
/* Derivatives at the current states, inputs and time: the function the fixed
 * co-simulation step integrates, shared. */
void getDerivatives(ModelInstance *comp, double dx[]);
/* Whether a discrete state must change at the current point (a step event,
 * checked after every completed step) and the change itself; the fixed
 * co-simulation step applies the same rule after each solver step. */
bool discreteStatesNeedUpdate(const ModelInstance *comp);
void updateDiscreteStates(ModelInstance *comp);
#endif

#endif
