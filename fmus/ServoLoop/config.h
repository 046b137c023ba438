/* ServoLoop: EG&G-like velocity servo (PI on tacho speed, current-controlled
 * amplifier with saturation). See readme.md. The ValueReference numbers must
 * match modelDescription.xml (checked by tests/test_fmus_model_description.py). */
#ifndef SERVOLOOP_CONFIG_H
#define SERVOLOOP_CONFIG_H

#define MODEL_IDENTIFIER "ServoLoop"
#define INSTANTIATION_TOKEN "{a2d94b7c-3e15-4c8a-b6f0-71e2c95d4a38}"
/* Fixed solver step [s]: communication steps must be multiples of it. */
#define FIXED_SOLVER_STEP 6.25e-5

typedef enum {
    vr_velocity_command = 1,
    vr_motor_speed = 2,

    vr_motor_torque = 10,
    vr_motor_current = 11,

    vr_speed_reference = 20,
    vr_speed_error = 21,
    vr_speed_error_integral = 22,
    vr_current_saturated = 23,

    vr_speed_gain = 30,
    vr_proportional_gain = 31,
    vr_integral_gain = 32,
    vr_current_limit = 33,
    vr_torque_constant = 34,
    vr_command_limit = 35
} ValueReference;

typedef struct {
    /* inputs */
    double velocity_command, motor_speed;
    /* parameters */
    double speed_gain, proportional_gain, integral_gain, current_limit, torque_constant, command_limit;
    /* state */
    double speed_error_integral;
    /* computed */
    double speed_reference, speed_error, current_demand, motor_current, motor_torque, current_saturated;
} ModelData;

#endif
