"""Coupling error of the ServoLoop + CmmPlant pair against the monolithic linear model,
and the plant's own integration error against the exact zero-order-hold solution.

One computation each, shared by the FMU tests (which bound them) and
``benchmarks/coupling_error.py`` (which prints them).
"""

import control
import numpy as np

from support.fmu_pair import Instance, default_parameters, run_pair
from support.linear_reference import OUTPUTS, closed_loop, plant_open_loop

#: Velocity-command step [V]: 1.25 rad/s, 3.75 A peak demand, far from the 15 A limit.
COMMAND_V = 0.5
STEP_TIME_S = 0.1
DURATION_S = 1.5
NAMES = ("carriage_velocity", "accelerometer", "tip_acceleration")


def linear_parameters():
    """Plant and servo parameters with the sensor offset and noise switched off."""
    plant = default_parameters("CmmPlant")
    plant.update(accelerometer_noise_std=0.0, accelerometer_offset=0.0)
    return plant, default_parameters("ServoLoop")


def step_command(t):
    return COMMAND_V if t >= STEP_TIME_S else 0.0


def relative_errors(time, outputs, plant, servo):
    """Relative L2 error of each of :data:`NAMES` against the monolithic model's step response."""
    reference = control.forced_response(closed_loop(plant, servo), time,
                                        np.where(time >= STEP_TIME_S - 1e-12, COMMAND_V, 0.0))
    return {name: np.linalg.norm(outputs[name] - reference.outputs[OUTPUTS.index(name)]) /
            np.linalg.norm(reference.outputs[OUTPUTS.index(name)]) for name in NAMES}


def gauss_seidel_errors(step):
    """Co-simulate at communication step ``step`` [s] (D/A hold 2.5 ms) and compare."""
    plant, servo = linear_parameters()
    res = run_pair(step_command, DURATION_S, plant, servo, step=step, hold_steps=int(round(2.5e-3 / step)))
    return relative_errors(res.time, res.outputs, plant, servo)


def plant_integration_errors(step=2.5e-4, count=2000, seed=3):
    """The plant alone against the exact ZOH discretisation of its linear model.

    The plant FMU is driven by a random torque held for 40 communication steps
    (``step`` [s]) and compared, output by output, with python-control's exact
    zero-order-hold solution of the same linear equations. The random torque
    reverses the carriage, so the direction-dependent mode is switched off (the
    linear reference holds in one direction only). The carriage position drifts
    with the torque and is left out (it is checked through the velocity).

    Returns
    -------
    dict
        Output name -> relative L2 error.
    """
    plant, _ = linear_parameters()
    plant["direction_mode_participation"] = 0.0
    torque = np.repeat(np.random.default_rng(seed).normal(0.0, 0.3, count // 40), 40)
    instance = Instance("CmmPlant", plant)
    names = list(OUTPUTS)
    got = np.zeros((count, len(names)))
    try:
        for k in range(count):
            got[k] = instance.get(names)
            instance.set("motor_torque", torque[k])
            instance.slave.doStep(k * step, step)
    finally:
        instance.close()
    exact = control.forced_response(control.c2d(plant_open_loop(plant), step, method="zoh"),
                                    np.arange(count) * step, torque)
    return {name: float(np.linalg.norm(got[:, i] - exact.outputs[i]) / np.linalg.norm(exact.outputs[i]))
            for i, name in enumerate(names) if name != "carriage_position"}
