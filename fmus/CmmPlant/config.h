/* CmmPlant: X-axis mechanics of a horizontal-arm CMM (motor, belt, carriage,
 * arm bending modes) and its accelerometer. See readme.md for the equations.
 * The ValueReference numbers below must match modelDescription.xml; the test
 * tests/test_fmus_model_description.py parses both and compares them. */
#ifndef CMMPLANT_CONFIG_H
#define CMMPLANT_CONFIG_H

#include <stdint.h>

#define MODEL_IDENTIFIER "CmmPlant"
#define INSTANTIATION_TOKEN "{6f3c2a1e-8d4b-4e37-9a2c-5b1d0c7e9f01}"
/* Internal fixed solver step [s]: communication steps must be multiples of it. */
#define FIXED_SOLVER_STEP 6.25e-5

#define N_ARM_MODES 5

typedef enum {
    vr_motor_torque = 1,
    vr_disturbance_force = 2,
    vr_arm_extension = 3,

    vr_motor_speed = 10,
    vr_carriage_position = 11,
    vr_carriage_velocity = 12,
    vr_carriage_acceleration = 13,
    vr_tip_acceleration = 14,
    vr_accelerometer = 15,

    vr_motor_angle = 20,
    vr_belt_force = 21,
    vr_travel_direction = 22,
    vr_mode1_frequency = 23,
    vr_tip_deflection = 24,
    vr_accelerometer_noise = 25,

    vr_motor_inertia = 30,
    vr_pulley_radius = 31,
    vr_belt_stiffness = 32,
    vr_belt_damping = 33,
    vr_carriage_mass = 34,
    vr_guide_damping = 35,

    vr_mode1_frequency_retracted = 40,
    vr_mode1_frequency_extended = 41,
    vr_mode1_participation_retracted = 42,
    vr_mode1_participation_extended = 43,
    vr_mode1_damping_ratio = 44,
    vr_mode2_frequency = 45,
    vr_mode2_participation_extended = 46,
    vr_mode2_damping_ratio = 47,
    vr_mode3_frequency = 48,
    vr_mode3_participation_extended = 49,
    vr_mode3_damping_ratio = 50,
    vr_mode4_frequency = 51,
    vr_mode4_participation_extended = 52,
    vr_mode4_damping_ratio = 53,
    vr_direction_mode_frequency = 54,
    vr_direction_mode_participation = 55,
    vr_direction_mode_damping_ratio = 56,
    vr_direction_mode_direction = 57,
    vr_direction_threshold = 58,
    vr_initial_direction = 59,

    vr_accelerometer_sensitivity = 60,
    vr_antialias_cutoff = 61,
    vr_antialias_damping_ratio = 62,
    vr_accelerometer_offset = 63,
    vr_accelerometer_noise_std = 64,
    vr_noise_seed = 65
} ValueReference;

/* Model exchange (FMI 3.0 model-exchange build): the continuous states not
 * exposed above and the derivatives of every state, value reference
 * vr_der_motor_angle + state index. The FMI 3.0 model-exchange description
 * declares them from modelExchange.xml (a test compares the two). */
typedef enum {
    vr_mode1_displacement = 100,
    vr_mode2_displacement = 101,
    vr_mode3_displacement = 102,
    vr_mode4_displacement = 103,
    vr_direction_mode_displacement = 104,
    vr_mode1_velocity = 105,
    vr_mode2_velocity = 106,
    vr_mode3_velocity = 107,
    vr_mode4_velocity = 108,
    vr_direction_mode_velocity = 109,
    vr_filter_output = 110,
    vr_filter_rate = 111,

    vr_der_motor_angle = 200,
    vr_der_last = 215
} StateValueReference;

/* State vector layout for the integrator. */
enum {
    X_MOTOR_ANGLE = 0,
    X_MOTOR_SPEED,
    X_CARRIAGE_POSITION,
    X_CARRIAGE_VELOCITY,
    X_MODE_DISPLACEMENT,                              /* N_ARM_MODES entries */
    X_MODE_VELOCITY = X_MODE_DISPLACEMENT + N_ARM_MODES, /* N_ARM_MODES entries */
    X_FILTER_OUTPUT = X_MODE_VELOCITY + N_ARM_MODES,
    X_FILTER_RATE,
    N_STATES
};

/* The physics has continuous states: the FMI 3.0 glue offers model exchange. */
#define HAS_CONTINUOUS_STATES 1
#define N_CONTINUOUS_STATES ((size_t)N_STATES)

typedef struct {
    /* inputs */
    double motor_torque, disturbance_force, arm_extension;
    /* mechanics parameters */
    double motor_inertia, pulley_radius, belt_stiffness, belt_damping, carriage_mass, guide_damping;
    /* arm modes */
    double mode1_frequency_retracted, mode1_frequency_extended;
    double mode1_participation_retracted, mode1_participation_extended, mode1_damping_ratio;
    double mode2_frequency, mode2_participation_extended, mode2_damping_ratio;
    double mode3_frequency, mode3_participation_extended, mode3_damping_ratio;
    double mode4_frequency, mode4_participation_extended, mode4_damping_ratio;
    double direction_mode_frequency, direction_mode_participation, direction_mode_damping_ratio;
    double direction_mode_direction, direction_threshold, initial_direction;
    /* sensor */
    double accelerometer_sensitivity, antialias_cutoff, antialias_damping_ratio;
    double accelerometer_offset, accelerometer_noise_std;
    int noise_seed;
    /* states */
    double x[N_STATES];
    double travel_direction;
    /* outputs computed by calculateValues */
    double carriage_acceleration, tip_acceleration, accelerometer, belt_force, accelerometer_noise;
} ModelData;

#endif
