/* ServoLoop physics: the D/A-clipped velocity command sets a motor-speed
 * reference; a PI on the tacho speed demands a current that the amplifier
 * delivers up to its limit; torque = torque constant x current. The PI's
 * proportional part is direct feedthrough from motor_speed to motor_torque.
 * Anti-windup by conditional integration. Equations and defaults: readme.md. */
#include <math.h>

#include "model.h"

void setStartValues(ModelInstance *comp) {
    ModelData *d = &comp->data;
    d->velocity_command = 0.0;
    d->motor_speed = 0.0;
    d->speed_gain = 2.5;
    d->proportional_gain = 3.0;
    d->integral_gain = 30.0;
    d->current_limit = 15.0;
    d->torque_constant = 0.3;
    d->command_limit = 10.0;
    d->speed_error_integral = 0.0;
    d->speed_reference = d->speed_error = d->current_demand = 0.0;
    d->motor_current = d->motor_torque = d->current_saturated = 0.0;
}

Status initializeModel(ModelInstance *comp) {
    comp->data.speed_error_integral = 0.0;
    return OK;
}

static double clip(double v, double limit) { return v > limit ? limit : (v < -limit ? -limit : v); }

void calculateValues(ModelInstance *comp) {
    ModelData *d = &comp->data;
    d->speed_reference = d->speed_gain * clip(d->velocity_command, d->command_limit);
    d->speed_error = d->speed_reference - d->motor_speed;
    d->current_demand = d->proportional_gain * d->speed_error + d->integral_gain * d->speed_error_integral;
    d->motor_current = clip(d->current_demand, d->current_limit);
    d->current_saturated = fabs(d->current_demand) > d->current_limit ? 1.0 : 0.0;
    d->motor_torque = d->torque_constant * d->motor_current;
}

Status doFixedStep(ModelInstance *comp) {
    ModelData *d = &comp->data;
    calculateValues(comp);
    /* Conditional integration: hold the integral while the amplifier saturates
     * and the error would drive it further into saturation. */
    if (!((d->current_demand > d->current_limit && d->speed_error > 0.0) ||
          (d->current_demand < -d->current_limit && d->speed_error < 0.0)))
        d->speed_error_integral += d->speed_error * FIXED_SOLVER_STEP;
    return OK;
}

int variableKind(unsigned int vr) {
    if (vr == vr_velocity_command || vr == vr_motor_speed) return VarInput;
    if (vr == vr_motor_torque || vr == vr_motor_current) return VarOutput;
    if (vr >= 20 && vr <= 23) return VarLocal;
    if (vr >= 30 && vr <= 35) return VarFixedParameter;
    return -1;
}

Status getFloat64(ModelInstance *comp, unsigned int vr, double *value) {
    ModelData *d = &comp->data;
    switch (vr) {
        case vr_velocity_command: *value = d->velocity_command; return OK;
        case vr_motor_speed: *value = d->motor_speed; return OK;
        case vr_motor_torque: *value = d->motor_torque; return OK;
        case vr_motor_current: *value = d->motor_current; return OK;
        case vr_speed_reference: *value = d->speed_reference; return OK;
        case vr_speed_error: *value = d->speed_error; return OK;
        case vr_speed_error_integral: *value = d->speed_error_integral; return OK;
        case vr_current_saturated: *value = d->current_saturated; return OK;
        case vr_speed_gain: *value = d->speed_gain; return OK;
        case vr_proportional_gain: *value = d->proportional_gain; return OK;
        case vr_integral_gain: *value = d->integral_gain; return OK;
        case vr_current_limit: *value = d->current_limit; return OK;
        case vr_torque_constant: *value = d->torque_constant; return OK;
        case vr_command_limit: *value = d->command_limit; return OK;
        default:
            logError(comp, "%s: unknown value reference %u.", FN_GET_FLOAT64, vr);
            return Error;
    }
}

static Status positive(ModelInstance *comp, const char *name, double value, double *field) {
    if (!(value > 0.0)) {
        logError(comp, "%s: %s = %g must be positive.", FN_SET_FLOAT64, name, value);
        return Error;
    }
    *field = value;
    return OK;
}

Status setFloat64(ModelInstance *comp, unsigned int vr, double value) {
    ModelData *d = &comp->data;
    switch (vr) {
        case vr_velocity_command: d->velocity_command = value; return OK;
        case vr_motor_speed: d->motor_speed = value; return OK;
        case vr_speed_gain: return positive(comp, "speed_gain", value, &d->speed_gain);
        case vr_proportional_gain: return positive(comp, "proportional_gain", value, &d->proportional_gain);
        case vr_integral_gain:
            if (!(value >= 0.0)) {
                logError(comp, "%s: integral_gain = %g must not be negative.", FN_SET_FLOAT64, value);
                return Error;
            }
            d->integral_gain = value;
            return OK;
        case vr_current_limit: return positive(comp, "current_limit", value, &d->current_limit);
        case vr_torque_constant: return positive(comp, "torque_constant", value, &d->torque_constant);
        case vr_command_limit: return positive(comp, "command_limit", value, &d->command_limit);
        default:
            logError(comp, "%s: value reference %u is not a Real input or parameter.", FN_SET_FLOAT64, vr);
            return Error;
    }
}

Status getInt32(ModelInstance *comp, unsigned int vr, int *value) {
    (void)value;
    logError(comp, "%s: value reference %u is not an Integer variable.", FN_GET_INT32, vr);
    return Error;
}

Status setInt32(ModelInstance *comp, unsigned int vr, int value) {
    (void)value;
    logError(comp, "%s: value reference %u is not an Integer parameter.", FN_SET_INT32, vr);
    return Error;
}
