/* A deliberately breakable third-party plant: a self-contained FMI 2.0 co-simulation
 * FMU (no project glue: it stands for code cmmvib does not control).
 *
 * Physics (rigid drive, explicit Euler at the communication step h):
 *   J w' = tau - b w,   theta' = w,   x = r theta,   v = r w,
 *   accelerometer = S r (w_new - w_old) / h   (no direct feedthrough)
 *
 * BROKEN_MODE selects how it breaks at step `fail_at_step` (Integer parameter):
 *   0 never (the good one; also used with a lying model description),
 *   1 fmi2DoStep returns fmi2Error, 2 the accelerometer becomes NaN,
 *   3 segfault, 4 hang (sleeps forever in fmi2DoStep), 5 abort(), 6 exit(3).
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"

#ifndef BROKEN_MODE
#define BROKEN_MODE 0
#endif

enum { VR_TORQUE = 1, VR_SPEED = 10, VR_POSITION = 11, VR_VELOCITY = 12, VR_ACCEL = 13,
       VR_INERTIA = 30, VR_RADIUS = 31, VR_DAMPING = 32, VR_SENSITIVITY = 33, VR_FAIL_AT = 40 };

typedef struct {
    fmi2CallbackFunctions cb;
    char name[64];
    double tau, w, theta, accel, J, r, b, S;
    int failAt;
    long steps;
    double time;
} Plant;

static void logError(Plant *p, const char *message) {
    if (p->cb.logger) p->cb.logger(p->cb.componentEnvironment, p->name, fmi2Error, "logStatusError", "%s", message);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    (void)c; (void)on; (void)n; (void)cats;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean loggingOn) {
    Plant *p;
    (void)guid; (void)resources; (void)visible; (void)loggingOn;
    if (type != fmi2CoSimulation) return NULL;
    p = (Plant *)calloc(1, sizeof(Plant));
    if (!p) return NULL;
    p->cb = *cb;
    strncpy(p->name, name ? name : "", sizeof(p->name) - 1);
    p->J = 6.2e-3; p->r = 0.02; p->b = 8e-3; p->S = 0.10197162129779283; p->failAt = 40;
    return p;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDefined, fmi2Real stop) {
    (void)tolDefined; (void)tol; (void)stopDefined; (void)stop;
    ((Plant *)c)->time = start;
    return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { (void)c; return fmi2Error; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Plant *p = (Plant *)c;
    size_t i;
    for (i = 0; i < n; i++) {
        switch (vr[i]) {
            case VR_TORQUE: value[i] = p->tau; break;
            case VR_SPEED: value[i] = p->w; break;
            case VR_POSITION: value[i] = p->r * p->theta; break;
            case VR_VELOCITY: value[i] = p->r * p->w; break;
            case VR_ACCEL: value[i] = p->accel; break;
            case VR_INERTIA: value[i] = p->J; break;
            case VR_RADIUS: value[i] = p->r; break;
            case VR_DAMPING: value[i] = p->b; break;
            case VR_SENSITIVITY: value[i] = p->S; break;
            default: {
                char message[96];
                snprintf(message, sizeof message, "fmi2GetReal: unknown value reference %u", (unsigned)vr[i]);
                logError(p, message);
                return fmi2Error;
            }
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Plant *p = (Plant *)c;
    size_t i;
    for (i = 0; i < n; i++) {
        switch (vr[i]) {
            case VR_TORQUE: p->tau = value[i]; break;
            case VR_INERTIA: p->J = value[i]; break;
            case VR_RADIUS: p->r = value[i]; break;
            case VR_DAMPING: p->b = value[i]; break;
            case VR_SENSITIVITY: p->S = value[i]; break;
            default: logError(p, "fmi2SetReal: not a real input or parameter"); return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer value[]) {
    Plant *p = (Plant *)c;
    size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] != VR_FAIL_AT) return fmi2Error;
        value[i] = p->failAt;
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[]) {
    Plant *p = (Plant *)c;
    size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] != VR_FAIL_AT) return fmi2Error;
        p->failAt = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    (void)c; (void)vr; (void)v;
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    (void)c; (void)vr; (void)v;
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    (void)c; (void)vr; (void)v;
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    (void)c; (void)vr; (void)v;
    return n ? fmi2Error : fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)c; (void)s; (void)n;
    return fmi2Error;
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)c; (void)s; (void)b; (void)n;
    return fmi2Error;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)c; (void)b; (void)n; (void)s;
    return fmi2Error;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    (void)c; (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    return fmi2Error;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)c; (void)vr; (void)n; (void)order; (void)value;
    return fmi2Error;
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)c; (void)vr; (void)n; (void)order; (void)value;
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Plant *p = (Plant *)c;
    double w_old = p->w;
    (void)noSetPrior;
    p->steps++;
    if (BROKEN_MODE != 0 && p->steps == p->failAt) {
        if (BROKEN_MODE == 1) {
            logError(p, "BrokenPlant: the internal solver diverged");
            return fmi2Error;
        }
        if (BROKEN_MODE == 3) {
            volatile int *nowhere = NULL;
            *nowhere = 1;
        }
        if (BROKEN_MODE == 4) {
            struct timespec second = {1, 0};
            for (;;) nanosleep(&second, NULL);
        }
        if (BROKEN_MODE == 5) abort();
        if (BROKEN_MODE == 6) exit(3);
    }
    p->w += h * (p->tau - p->b * p->w) / p->J;
    p->theta += h * p->w;
    p->accel = p->S * p->r * (p->w - w_old) / h;
    if (BROKEN_MODE == 2 && p->steps >= p->failAt) p->accel = NAN;
    p->time = t + h;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) {
    (void)c; (void)s; (void)v;
    return fmi2Error;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) {
    (void)c; (void)s; (void)v;
    return fmi2Error;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) {
    (void)c; (void)s; (void)v;
    return fmi2Error;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) {
    (void)c; (void)s; (void)v;
    return fmi2Error;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) {
    (void)c; (void)s; (void)v;
    return fmi2Error;
}
