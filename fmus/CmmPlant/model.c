/* CmmPlant physics: motor + belt + carriage, horizontal-arm bending modes
 * base-excited by the carriage acceleration, and an accelerometer with a
 * second-order anti-alias low-pass, offset and seeded noise.
 * Equations, parameters and the reasons for each default: readme.md. */
#include <math.h>
#include <stdint.h>

#include "model.h"

/* one derivative value reference per state */
typedef char derivative_references_match_states[(vr_der_last - vr_der_motor_angle + 1 == N_STATES) ? 1 : -1];

#define G_STANDARD 9.80665
#define TWO_PI 6.283185307179586

/* ---- defaults (documented in readme.md) --------------------------------- */

void setStartValues(ModelInstance *comp) {
    ModelData *d = &comp->data;
    int i;
    d->motor_torque = 0.0;
    d->disturbance_force = 0.0;
    d->arm_extension = 1.0;

    d->motor_inertia = 2e-4;
    d->pulley_radius = 0.02;
    d->belt_stiffness = 3e6;
    d->belt_damping = 300.0;
    d->carriage_mass = 15.0;
    d->guide_damping = 20.0;

    d->mode1_frequency_retracted = 19.0;
    d->mode1_frequency_extended = 15.0;
    d->mode1_participation_retracted = 0.45;
    d->mode1_participation_extended = 0.77;
    d->mode1_damping_ratio = 0.015;
    d->mode2_frequency = 21.2;
    d->mode2_participation_extended = 0.12;
    d->mode2_damping_ratio = 0.015;
    d->mode3_frequency = 26.5;
    d->mode3_participation_extended = 0.1;
    d->mode3_damping_ratio = 0.015;
    d->mode4_frequency = 34.2;
    d->mode4_participation_extended = 0.15;
    d->mode4_damping_ratio = 0.015;
    d->direction_mode_frequency = 30.8;
    d->direction_mode_participation = 0.35;
    d->direction_mode_damping_ratio = 0.015;
    d->direction_mode_direction = 1.0;
    d->direction_threshold = 1e-3;
    d->initial_direction = 1.0;

    d->accelerometer_sensitivity = 1.0 / G_STANDARD;
    d->antialias_cutoff = 50.0;
    d->antialias_damping_ratio = 0.7071067811865476;
    d->accelerometer_offset = 0.05;
    d->accelerometer_noise_std = 0.005;
    d->noise_seed = 1;

    for (i = 0; i < N_STATES; i++) d->x[i] = 0.0;
    d->travel_direction = d->initial_direction;
    d->carriage_acceleration = d->tip_acceleration = d->accelerometer = 0.0;
    d->belt_force = d->accelerometer_noise = 0.0;
}

/* ---- parameter ranges ---------------------------------------------------- */

static Status checkRange(ModelInstance *comp, const char *name, double value, double lo, double hi,
                         int openLow) {
    if ((openLow ? !(value > lo) : !(value >= lo)) || !(value <= hi)) {
        logError(comp, "%s: %s = %g is out of its range %s%g, %g].", FN_SET_FLOAT64, name, value, openLow ? "(" : "[", lo,
                 hi);
        return Error;
    }
    return OK;
}

/* ---- the physics ----------------------------------------------------------------- */

/* Modal frequency [rad/s], participation [1] and damping ratio of each arm mode
 * at the given extension (0 retracted .. 1 extended) and travel direction. */
static void armModes(const ModelData *d, double extension, double direction, double w[N_ARM_MODES],
                     double gamma[N_ARM_MODES], double zeta[N_ARM_MODES]) {
    double e = extension;
    w[0] = TWO_PI * (d->mode1_frequency_retracted + (d->mode1_frequency_extended - d->mode1_frequency_retracted) * e);
    gamma[0] = d->mode1_participation_retracted +
               (d->mode1_participation_extended - d->mode1_participation_retracted) * e;
    zeta[0] = d->mode1_damping_ratio;
    w[1] = TWO_PI * d->mode2_frequency;
    gamma[1] = d->mode2_participation_extended * e;
    zeta[1] = d->mode2_damping_ratio;
    w[2] = TWO_PI * d->mode3_frequency;
    gamma[2] = d->mode3_participation_extended * e;
    zeta[2] = d->mode3_damping_ratio;
    w[3] = TWO_PI * d->mode4_frequency;
    gamma[3] = d->mode4_participation_extended * e;
    zeta[3] = d->mode4_damping_ratio;
    w[4] = TWO_PI * d->direction_mode_frequency;
    gamma[4] = (direction * d->direction_mode_direction > 0.0) ? d->direction_mode_participation : 0.0;
    zeta[4] = d->direction_mode_damping_ratio;
}

typedef struct {
    double beltForce, carriageAcceleration, tipAcceleration;
} Algebraic;

/* Derivatives dx of state x with the inputs in d held; also the algebraic
 * quantities the outputs need. */
static void derivatives(const ModelData *d, const double *x, double *dx, Algebraic *alg) {
    double w[N_ARM_MODES], gamma[N_ARM_MODES], zeta[N_ARM_MODES];
    double r = d->pulley_radius;
    double stretch = r * x[X_MOTOR_ANGLE] - x[X_CARRIAGE_POSITION];
    double stretchRate = r * x[X_MOTOR_SPEED] - x[X_CARRIAGE_VELOCITY];
    double beltForce = d->belt_stiffness * stretch + d->belt_damping * stretchRate;
    double ac = (beltForce - d->guide_damping * x[X_CARRIAGE_VELOCITY] + d->disturbance_force) / d->carriage_mass;
    double tip = ac;
    double wf = TWO_PI * d->antialias_cutoff;
    int i;

    armModes(d, d->arm_extension, d->travel_direction, w, gamma, zeta);
    dx[X_MOTOR_ANGLE] = x[X_MOTOR_SPEED];
    dx[X_MOTOR_SPEED] = (d->motor_torque - r * beltForce) / d->motor_inertia;
    dx[X_CARRIAGE_POSITION] = x[X_CARRIAGE_VELOCITY];
    dx[X_CARRIAGE_VELOCITY] = ac;
    for (i = 0; i < N_ARM_MODES; i++) {
        double q = x[X_MODE_DISPLACEMENT + i], qd = x[X_MODE_VELOCITY + i];
        double qdd = -gamma[i] * ac - 2.0 * zeta[i] * w[i] * qd - w[i] * w[i] * q;
        dx[X_MODE_DISPLACEMENT + i] = qd;
        dx[X_MODE_VELOCITY + i] = qdd;
        tip += qdd;
    }
    /* second-order anti-alias low-pass on the sensor voltage */
    dx[X_FILTER_OUTPUT] = x[X_FILTER_RATE];
    dx[X_FILTER_RATE] = wf * wf * (d->accelerometer_sensitivity * tip - x[X_FILTER_OUTPUT]) -
                        2.0 * d->antialias_damping_ratio * wf * x[X_FILTER_RATE];
    if (alg) {
        alg->beltForce = beltForce;
        alg->carriageAcceleration = ac;
        alg->tipAcceleration = tip;
    }
}

/* Counter-based standard normal deviate: the noise at solver step n depends
 * only on (seed, n), so a run is reproducible and independent of how the
 * importer chooses its communication steps. splitmix64 + Box-Muller. */
static uint64_t splitmix64(uint64_t z) {
    z += 0x9e3779b97f4a7c15ull;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}

static double gaussianAt(int seed, uint64_t n) {
    uint64_t key = splitmix64((uint64_t)(uint32_t)seed * 0x100000001b3ull ^ splitmix64(n));
    uint64_t a = splitmix64(key), b = splitmix64(key ^ 0xd1b54a32d192ed03ull);
    double u1 = ((double)(a >> 11) + 1.0) * (1.0 / 9007199254740993.0); /* (0, 1] */
    double u2 = (double)(b >> 11) * (1.0 / 9007199254740992.0);         /* [0, 1) */
    return sqrt(-2.0 * log(u1)) * cos(TWO_PI * u2);
}

void calculateValues(ModelInstance *comp) {
    ModelData *d = &comp->data;
    double dx[N_STATES];
    Algebraic alg;
    derivatives(d, d->x, dx, &alg);
    d->belt_force = alg.beltForce;
    d->carriage_acceleration = alg.carriageAcceleration;
    d->tip_acceleration = alg.tipAcceleration;
    d->accelerometer_noise = d->accelerometer_noise_std * gaussianAt(d->noise_seed, comp->nSteps);
    d->accelerometer = d->x[X_FILTER_OUTPUT] + d->accelerometer_offset + d->accelerometer_noise;
}

/* Travel direction after a step: switches abruptly once the carriage speed
 * exceeds the threshold in the other direction (the direction-dependent mode's
 * switch). Applied after every fixed co-simulation step, and after every
 * completed integrator step in model exchange (a step event). */
static double travelDirection(const ModelData *d) {
    double v = d->x[X_CARRIAGE_VELOCITY];
    if (v > d->direction_threshold) return 1.0;
    if (v < -d->direction_threshold) return -1.0;
    return d->travel_direction;
}

/* The travel direction before the first move: initial_direction's sign, +1 for 0. */
static double initialDirection(const ModelData *d) { return d->initial_direction >= 0.0 ? 1.0 : -1.0; }

/* Apply the direction rule to the state at time t; a switch is a model event (logged under
 * logEvents, with t). */
static void setTravelDirection(ModelInstance *comp, double t) {
    double direction = travelDirection(&comp->data);
    if (direction != comp->data.travel_direction)
        logEvent(comp, "CmmPlant: travel direction %+g -> %+g at t = %.7f s (carriage speed %g m/s).",
                 comp->data.travel_direction, direction, t, comp->data.x[X_CARRIAGE_VELOCITY]);
    comp->data.travel_direction = direction;
}

Status doFixedStep(ModelInstance *comp) {
    ModelData *d = &comp->data;
    const double h = FIXED_SOLVER_STEP;
    double k1[N_STATES], k2[N_STATES], k3[N_STATES], k4[N_STATES], xt[N_STATES];
    int i;

    derivatives(d, d->x, k1, NULL);
    for (i = 0; i < N_STATES; i++) xt[i] = d->x[i] + 0.5 * h * k1[i];
    derivatives(d, xt, k2, NULL);
    for (i = 0; i < N_STATES; i++) xt[i] = d->x[i] + 0.5 * h * k2[i];
    derivatives(d, xt, k3, NULL);
    for (i = 0; i < N_STATES; i++) xt[i] = d->x[i] + h * k3[i];
    derivatives(d, xt, k4, NULL);
    for (i = 0; i < N_STATES; i++) {
        d->x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        if (!isfinite(d->x[i])) {
            logError(comp, "CmmPlant: state %d became %g at t = %g s.", i, d->x[i], modelTime(comp));
            return Error;
        }
    }
    /* the state is now that of the end of the step (the glue counts the step after this returns) */
    setTravelDirection(comp, modelTime(comp) + h);
    return OK;
}

/* ---- model exchange: the same derivatives and the same discrete rule ----------------- */

void getContinuousStates(const ModelInstance *comp, double x[]) {
    int i;
    for (i = 0; i < N_STATES; i++) x[i] = comp->data.x[i];
}

void setContinuousStates(ModelInstance *comp, const double x[]) {
    int i;
    for (i = 0; i < N_STATES; i++) comp->data.x[i] = x[i];
}

void getDerivatives(ModelInstance *comp, double dx[]) { derivatives(&comp->data, comp->data.x, dx, NULL); }

bool discreteStatesNeedUpdate(const ModelInstance *comp) {
    return travelDirection(&comp->data) != comp->data.travel_direction;
}

void updateDiscreteStates(ModelInstance *comp) { setTravelDirection(comp, modelTime(comp)); }

Status initializeModel(ModelInstance *comp) {
    ModelData *d = &comp->data;
    int i;
    if (d->antialias_cutoff * FIXED_SOLVER_STEP > 0.05) {
        logError(comp, "CmmPlant: antialias_cutoff = %g Hz is too high for the fixed solver step %g s "
                       "(at most %g Hz).", d->antialias_cutoff, FIXED_SOLVER_STEP, 0.05 / FIXED_SOLVER_STEP);
        return Error;
    }
    if (!comp->modelExchange) {
        /* The fixed RK4 step (co-simulation; in model exchange the importer integrates)
         * must resolve the drive's fastest motion: the belt's, whose
         * stretch s obeys s'' + (c mu + c_g / m) s' + k mu s = ... with mu = r^2 / J + 1 / m
         * (the guide damping added as a bound). RK4 is stable for |h lambda| up to about 2.8
         * along the real and imaginary axes; refuse beyond 2.5, naming the parameters (the
         * nominal drive is at 0.16). */
        double mu = d->pulley_radius * d->pulley_radius / d->motor_inertia + 1.0 / d->carriage_mass;
        double a = d->belt_damping * mu + d->guide_damping / d->carriage_mass, b = d->belt_stiffness * mu;
        double fastest = a * a > 4.0 * b ? 0.5 * (a + sqrt(a * a - 4.0 * b)) : sqrt(b);
        if (!(fastest * FIXED_SOLVER_STEP <= 2.5)) {
            logError(comp, "CmmPlant: the drive (motor_inertia = %g, pulley_radius = %g, belt_stiffness = %g, "
                           "belt_damping = %g, carriage_mass = %g, guide_damping = %g) has a rate of %g 1/s, too "
                           "fast for the fixed solver step %g s (at most %g 1/s): raise motor_inertia or "
                           "carriage_mass, or lower belt_stiffness or belt_damping.",
                     d->motor_inertia, d->pulley_radius, d->belt_stiffness, d->belt_damping, d->carriage_mass,
                     d->guide_damping, fastest, FIXED_SOLVER_STEP, 2.5 / FIXED_SOLVER_STEP);
            return Error;
        }
    }
    for (i = 0; i < N_STATES; i++) d->x[i] = 0.0;
    d->travel_direction = initialDirection(d);
    return OK;
}

/* ---- get / set by value reference ------------------------------------------------------ */

int variableKind(unsigned int vr) {
    if (vr >= 1 && vr <= 3) return VarInput;
    if (vr >= 10 && vr <= 15) return VarOutput;
    if (vr >= 20 && vr <= 25) return VarLocal;
    if ((vr >= 30 && vr <= 35) || (vr >= 40 && vr <= 59) || (vr >= 60 && vr <= 65)) return VarFixedParameter;
    if ((vr >= vr_mode1_displacement && vr <= vr_filter_rate) || (vr >= vr_der_motor_angle && vr <= vr_der_last))
        return VarLocal;
    return -1;
}

Status getFloat64(ModelInstance *comp, unsigned int vr, double *value) {
    ModelData *d = &comp->data;
    double w[N_ARM_MODES], gamma[N_ARM_MODES], zeta[N_ARM_MODES];
    int i;
    switch (vr) {
        case vr_motor_torque: *value = d->motor_torque; return OK;
        case vr_disturbance_force: *value = d->disturbance_force; return OK;
        case vr_arm_extension: *value = d->arm_extension; return OK;
        case vr_motor_speed: *value = d->x[X_MOTOR_SPEED]; return OK;
        case vr_carriage_position: *value = d->x[X_CARRIAGE_POSITION]; return OK;
        case vr_carriage_velocity: *value = d->x[X_CARRIAGE_VELOCITY]; return OK;
        case vr_carriage_acceleration: *value = d->carriage_acceleration; return OK;
        case vr_tip_acceleration: *value = d->tip_acceleration; return OK;
        case vr_accelerometer: *value = d->accelerometer; return OK;
        case vr_motor_angle: *value = d->x[X_MOTOR_ANGLE]; return OK;
        case vr_belt_force: *value = d->belt_force; return OK;
        case vr_travel_direction: *value = d->travel_direction; return OK;
        case vr_mode1_frequency:
            armModes(d, d->arm_extension, d->travel_direction, w, gamma, zeta);
            *value = w[0] / TWO_PI;
            return OK;
        case vr_tip_deflection:
            *value = 0.0;
            for (i = 0; i < N_ARM_MODES; i++) *value += d->x[X_MODE_DISPLACEMENT + i];
            return OK;
        case vr_accelerometer_noise: *value = d->accelerometer_noise; return OK;
        case vr_motor_inertia: *value = d->motor_inertia; return OK;
        case vr_pulley_radius: *value = d->pulley_radius; return OK;
        case vr_belt_stiffness: *value = d->belt_stiffness; return OK;
        case vr_belt_damping: *value = d->belt_damping; return OK;
        case vr_carriage_mass: *value = d->carriage_mass; return OK;
        case vr_guide_damping: *value = d->guide_damping; return OK;
        case vr_mode1_frequency_retracted: *value = d->mode1_frequency_retracted; return OK;
        case vr_mode1_frequency_extended: *value = d->mode1_frequency_extended; return OK;
        case vr_mode1_participation_retracted: *value = d->mode1_participation_retracted; return OK;
        case vr_mode1_participation_extended: *value = d->mode1_participation_extended; return OK;
        case vr_mode1_damping_ratio: *value = d->mode1_damping_ratio; return OK;
        case vr_mode2_frequency: *value = d->mode2_frequency; return OK;
        case vr_mode2_participation_extended: *value = d->mode2_participation_extended; return OK;
        case vr_mode2_damping_ratio: *value = d->mode2_damping_ratio; return OK;
        case vr_mode3_frequency: *value = d->mode3_frequency; return OK;
        case vr_mode3_participation_extended: *value = d->mode3_participation_extended; return OK;
        case vr_mode3_damping_ratio: *value = d->mode3_damping_ratio; return OK;
        case vr_mode4_frequency: *value = d->mode4_frequency; return OK;
        case vr_mode4_participation_extended: *value = d->mode4_participation_extended; return OK;
        case vr_mode4_damping_ratio: *value = d->mode4_damping_ratio; return OK;
        case vr_direction_mode_frequency: *value = d->direction_mode_frequency; return OK;
        case vr_direction_mode_participation: *value = d->direction_mode_participation; return OK;
        case vr_direction_mode_damping_ratio: *value = d->direction_mode_damping_ratio; return OK;
        case vr_direction_mode_direction: *value = d->direction_mode_direction; return OK;
        case vr_direction_threshold: *value = d->direction_threshold; return OK;
        case vr_initial_direction: *value = d->initial_direction; return OK;
        case vr_accelerometer_sensitivity: *value = d->accelerometer_sensitivity; return OK;
        case vr_antialias_cutoff: *value = d->antialias_cutoff; return OK;
        case vr_antialias_damping_ratio: *value = d->antialias_damping_ratio; return OK;
        case vr_accelerometer_offset: *value = d->accelerometer_offset; return OK;
        case vr_accelerometer_noise_std: *value = d->accelerometer_noise_std; return OK;
        default:
            /* the states and derivatives of modelExchange.xml: declared by the model-exchange
             * descriptions only */
            if (!comp->modelExchange) {
                logError(comp, "%s: unknown value reference %u.", FN_GET_FLOAT64, vr);
                return Error;
            }
            if (vr >= vr_mode1_displacement && vr <= vr_filter_rate) {
                *value = d->x[X_MODE_DISPLACEMENT + (vr - vr_mode1_displacement)];
                return OK;
            }
            if (vr >= vr_der_motor_angle && vr <= vr_der_last) {
                double dx[N_STATES];
                derivatives(d, d->x, dx, NULL);
                *value = dx[vr - vr_der_motor_angle];
                return OK;
            }
            logError(comp, "%s: unknown value reference %u.", FN_GET_FLOAT64, vr);
            return Error;
    }
}

#define SET_CHECKED(field, lo, hi, openLow)                                  \
    do {                                                                     \
        if (checkRange(comp, #field, value, lo, hi, openLow) != OK) return Error; \
        d->field = value;                                                    \
        return OK;                                                           \
    } while (0)

Status setFloat64(ModelInstance *comp, unsigned int vr, double value) {
    ModelData *d = &comp->data;
    switch (vr) {
        case vr_motor_torque: d->motor_torque = value; return OK;
        case vr_disturbance_force: d->disturbance_force = value; return OK;
        case vr_arm_extension: SET_CHECKED(arm_extension, 0.0, 1.0, 0);
        case vr_motor_inertia: SET_CHECKED(motor_inertia, 0.0, 1.0, 1);
        case vr_pulley_radius: SET_CHECKED(pulley_radius, 0.0, 1.0, 1);
        case vr_belt_stiffness: SET_CHECKED(belt_stiffness, 0.0, 1e9, 1);
        case vr_belt_damping: SET_CHECKED(belt_damping, 0.0, 1e6, 0);
        case vr_carriage_mass: SET_CHECKED(carriage_mass, 0.0, 1e4, 1);
        case vr_guide_damping: SET_CHECKED(guide_damping, 0.0, 1e6, 0);
        case vr_mode1_frequency_retracted: SET_CHECKED(mode1_frequency_retracted, 0.0, 150.0, 1);
        case vr_mode1_frequency_extended: SET_CHECKED(mode1_frequency_extended, 0.0, 150.0, 1);
        case vr_mode1_participation_retracted: SET_CHECKED(mode1_participation_retracted, -10.0, 10.0, 0);
        case vr_mode1_participation_extended: SET_CHECKED(mode1_participation_extended, -10.0, 10.0, 0);
        case vr_mode1_damping_ratio: SET_CHECKED(mode1_damping_ratio, 0.0, 1.0, 0);
        case vr_mode2_frequency: SET_CHECKED(mode2_frequency, 0.0, 150.0, 1);
        case vr_mode2_participation_extended: SET_CHECKED(mode2_participation_extended, -10.0, 10.0, 0);
        case vr_mode2_damping_ratio: SET_CHECKED(mode2_damping_ratio, 0.0, 1.0, 0);
        case vr_mode3_frequency: SET_CHECKED(mode3_frequency, 0.0, 150.0, 1);
        case vr_mode3_participation_extended: SET_CHECKED(mode3_participation_extended, -10.0, 10.0, 0);
        case vr_mode3_damping_ratio: SET_CHECKED(mode3_damping_ratio, 0.0, 1.0, 0);
        case vr_mode4_frequency: SET_CHECKED(mode4_frequency, 0.0, 150.0, 1);
        case vr_mode4_participation_extended: SET_CHECKED(mode4_participation_extended, -10.0, 10.0, 0);
        case vr_mode4_damping_ratio: SET_CHECKED(mode4_damping_ratio, 0.0, 1.0, 0);
        case vr_direction_mode_frequency: SET_CHECKED(direction_mode_frequency, 0.0, 150.0, 1);
        case vr_direction_mode_participation: SET_CHECKED(direction_mode_participation, -10.0, 10.0, 0);
        case vr_direction_mode_damping_ratio: SET_CHECKED(direction_mode_damping_ratio, 0.0, 1.0, 0);
        case vr_direction_mode_direction:
            /* a direction, not a weight: 0 or 0.5 would remove the mode, or keep it, silently
             * (the mode is present while d * direction_mode_direction > 0) */
            if (value != 1.0 && value != -1.0) {
                logError(comp, "%s: direction_mode_direction = %g: expected +1 (the mode present "
                         "moving +X) or -1 (-X); direction_mode_participation = 0 removes it.",
                         FN_SET_FLOAT64, value);
                return Error;
            }
            d->direction_mode_direction = value;
            return OK;
        case vr_direction_threshold: SET_CHECKED(direction_threshold, 0.0, 1.0, 1);
        case vr_initial_direction:
            /* a fixed parameter, set before initialisation ends: the initial values read in
             * Initialization Mode already follow it (initializeModel applies the same rule) */
            if (checkRange(comp, "initial_direction", value, -1.0, 1.0, 0) != OK) return Error;
            d->initial_direction = value;
            d->travel_direction = initialDirection(d);
            return OK;
        case vr_accelerometer_sensitivity: SET_CHECKED(accelerometer_sensitivity, 0.0, 100.0, 1);
        case vr_antialias_cutoff: SET_CHECKED(antialias_cutoff, 0.0, 800.0, 1);
        case vr_antialias_damping_ratio: SET_CHECKED(antialias_damping_ratio, 0.0, 2.0, 1);
        case vr_accelerometer_offset: SET_CHECKED(accelerometer_offset, -10.0, 10.0, 0);
        case vr_accelerometer_noise_std: SET_CHECKED(accelerometer_noise_std, 0.0, 10.0, 0);
        default:
            logError(comp, "%s: value reference %u is not a Real input or parameter.", FN_SET_FLOAT64, vr);
            return Error;
    }
}

Status getInt32(ModelInstance *comp, unsigned int vr, int *value) {
    if (vr == vr_noise_seed) {
        *value = comp->data.noise_seed;
        return OK;
    }
    logError(comp, "%s: value reference %u is not an Integer variable.", FN_GET_INT32, vr);
    return Error;
}

Status setInt32(ModelInstance *comp, unsigned int vr, int value) {
    if (vr == vr_noise_seed) {
        comp->data.noise_seed = value;
        return OK;
    }
    logError(comp, "%s: value reference %u is not an Integer parameter.", FN_SET_INT32, vr);
    return Error;
}
