"""A monolithic linear model of ServoLoop + CmmPlant, built with python-control.

It is the independent reference the FMU tests compare the co-simulation
against: the same equations as the C models (readme.md of each), written
once more here as matrices, with the nonlinear parts inactive (no current
saturation, no command clipping, one travel direction, fixed extension)
and the PI and the feedback continuous (no communication step, no
zero-order hold).

States: motor angle, motor speed, carriage position, carriage velocity,
five modal displacements, five modal velocities, filter output, filter
rate, PI integral.  Input: velocity command [V].  Outputs: motor speed,
carriage position, carriage velocity, carriage acceleration, tip
acceleration, filtered accelerometer (without offset and noise).
"""

import numpy as np
import control

OUTPUTS = ["motor_speed", "carriage_position", "carriage_velocity", "carriage_acceleration",
           "tip_acceleration", "accelerometer"]


def arm_modes(p, extension, direction):
    e = extension
    w = 2 * np.pi * np.array([
        p["mode1_frequency_retracted"] + (p["mode1_frequency_extended"] - p["mode1_frequency_retracted"]) * e,
        p["mode2_frequency"], p["mode3_frequency"], p["mode4_frequency"], p["direction_mode_frequency"]])
    gamma = np.array([
        p["mode1_participation_retracted"] + (p["mode1_participation_extended"] - p["mode1_participation_retracted"]) * e,
        p["mode2_participation_extended"] * e, p["mode3_participation_extended"] * e,
        p["mode4_participation_extended"] * e,
        p["direction_mode_participation"] if direction * p["direction_mode_direction"] > 0 else 0.0])
    zeta = np.array([p["mode1_damping_ratio"], p["mode2_damping_ratio"], p["mode3_damping_ratio"],
                     p["mode4_damping_ratio"], p["direction_mode_damping_ratio"]])
    return w, gamma, zeta


def closed_loop(plant, servo, extension=1.0, direction=1.0):
    """Continuous-time state space of the servo + plant, input velocity command [V]."""
    nm = 5
    n = 4 + 2 * nm + 2 + 1
    A = np.zeros((n, n))
    B = np.zeros((n, 1))
    r, k, c = plant["pulley_radius"], plant["belt_stiffness"], plant["belt_damping"]
    m, bg, Jm = plant["carriage_mass"], plant["guide_damping"], plant["motor_inertia"]
    kv, kp, ki, kt = servo["speed_gain"], servo["proportional_gain"], servo["integral_gain"], servo["torque_constant"]
    TH, W, X, V = 0, 1, 2, 3
    Q, QD = 4, 4 + nm
    F, FD = 4 + 2 * nm, 5 + 2 * nm
    I = n - 1
    # belt force row: k (r th - x) + c (r w - v)
    belt = np.zeros(n)
    belt[TH], belt[X], belt[W], belt[V] = k * r, -k, c * r, -c
    # carriage acceleration row (disturbance 0)
    ac = belt.copy()
    ac[V] -= bg
    ac /= m
    # PI: torque = kt (kp (kv u - w) + ki I),  dI = kv u - w
    A[TH, W] = 1.0
    A[W] = -r * belt / Jm
    A[W, W] += -kt * kp / Jm
    A[W, I] += kt * ki / Jm
    B[W, 0] = kt * kp * kv / Jm
    A[X, V] = 1.0
    A[V] = ac
    w, gamma, zeta = arm_modes(plant, extension, direction)
    tip = ac.copy()
    for i in range(nm):
        A[Q + i, QD + i] = 1.0
        row = -gamma[i] * ac
        row[QD + i] += -2 * zeta[i] * w[i]
        row[Q + i] += -w[i] ** 2
        A[QD + i] = row
        tip = tip + row
    wf = 2 * np.pi * plant["antialias_cutoff"]
    zf = plant["antialias_damping_ratio"]
    S = plant["accelerometer_sensitivity"]
    A[F, FD] = 1.0
    A[FD] = wf ** 2 * S * tip
    A[FD, F] += -wf ** 2
    A[FD, FD] += -2 * zf * wf
    A[I, W] = -1.0
    B[I, 0] = kv
    C = np.zeros((6, n))
    C[0, W] = 1.0
    C[1, X] = 1.0
    C[2, V] = 1.0
    C[3] = ac
    C[4] = tip
    C[5, F] = 1.0
    return control.ss(A, B, C, np.zeros((6, 1)), inputs=["velocity_command"], outputs=OUTPUTS)


def plant_open_loop(plant, extension=1.0, direction=1.0):
    """Continuous-time state space of the plant alone, input motor torque [N.m].

    The same matrices as :func:`closed_loop` with the servo removed: the PI
    integral state is kept (it is driven by nothing and feeds nothing) so
    that the state layout stays the same.
    """
    no_servo = {"speed_gain": 0.0, "proportional_gain": 0.0, "integral_gain": 0.0, "torque_constant": 1.0}
    sys_cl = closed_loop(plant, no_servo, extension, direction)
    A = sys_cl.A.copy()
    A[-1, :] = 0.0
    B = np.zeros((A.shape[0], 1))
    B[1, 0] = 1.0 / plant["motor_inertia"]
    return control.ss(A, B, sys_cl.C, np.zeros((6, 1)), inputs=["motor_torque"], outputs=OUTPUTS)
