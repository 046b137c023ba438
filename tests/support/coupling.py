"""Coupling error of the ServoLoop + CmmPlant pair against the monolithic linear model.

One computation shared by the FMU test (which bounds it) and
``benchmarks/coupling_error.py`` (which prints it).
"""

import control
import numpy as np

from support.fmu_pair import default_parameters, run_pair
from support.linear_reference import OUTPUTS, closed_loop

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
