"""A small discrete-time plant for closed-loop checks without the FMUs.

Velocity command [V] -> first-order velocity servo (gain ``velocity_per_volt``
[m/s per V], time constant ``servo_time_constant_s``) -> carriage velocity;
one lightly damped arm mode base-excited by the carriage acceleration
``a_c``: ``q'' + 2 zeta w q' + w^2 q = -participation a_c``; the accelerometer
reads the tip acceleration ``a_c + q''`` in g (1 V/g), plus an offset and
Gaussian noise. The continuous model is discretised exactly (zero-order hold)
at the controller's sample rate with python-control, so a controller and this
plant exchange one value each per sample.
"""

import dataclasses
import math

import numpy as np

__all__ = ["ModePlantParameters", "ModePlant"]

STANDARD_GRAVITY = 9.80665


@dataclasses.dataclass(frozen=True)
class ModePlantParameters:
    """Parameters of :class:`ModePlant` (defaults: the 17 Hz mode of the brief).

    Parameters
    ----------
    frequency_hz : float
        Natural frequency of the mode [Hz].
    damping_ratio : float
        Its damping ratio.
    participation : float
        Gamma: base-excitation participation of the mode [1].
    servo_time_constant_s : float
        Time constant of the velocity servo [s].
    velocity_per_volt : float
        Steady carriage speed per command volt [m/s/V].
    sample_rate_hz : float
        Sampling rate of the discretisation [Hz].
    offset_v : float
        Accelerometer offset [V].
    noise_v : float
        Standard deviation of the accelerometer noise [V].
    """

    frequency_hz: float = 17.0
    damping_ratio: float = 0.015
    participation: float = 1.0
    servo_time_constant_s: float = 0.01
    velocity_per_volt: float = 0.05
    sample_rate_hz: float = 400.0
    offset_v: float = 0.0
    noise_v: float = 0.0


class ModePlant:
    """The discretised plant; :meth:`step` applies one command for one sample.

    Parameters
    ----------
    parameters : ModePlantParameters, optional
    seed : int, optional
        Seed of the noise generator.
    """

    def __init__(self, parameters=ModePlantParameters(), seed=0):
        import control

        self.parameters = p = parameters
        w = 2.0 * math.pi * p.frequency_hz
        tau = p.servo_time_constant_s
        g = p.velocity_per_volt
        # states: carriage velocity v, mode q, mode rate qd, carriage position x
        # a_c = (g u - v) / tau
        A = np.array([[-1 / tau, 0, 0, 0],
                      [0, 0, 1, 0],
                      [p.participation / tau, -w * w, -2 * p.damping_ratio * w, 0],
                      [1, 0, 0, 0]])
        B = np.array([[g / tau], [0], [-p.participation * g / tau], [0]])
        # outputs: tip acceleration [g] = a_c + qdd, position [m]
        C = np.array([[(-1 / tau + p.participation / tau) / STANDARD_GRAVITY, -w * w / STANDARD_GRAVITY,
                       -2 * p.damping_ratio * w / STANDARD_GRAVITY, 0],
                      [0, 0, 0, 1]])
        D = np.array([[(g / tau - p.participation * g / tau) / STANDARD_GRAVITY], [0]])
        continuous = control.ss(A, B, C, D)
        self.discrete = control.c2d(continuous, 1.0 / p.sample_rate_hz, method="zoh")
        self._A = np.asarray(self.discrete.A)
        self._B = np.asarray(self.discrete.B).ravel()
        self._C = np.asarray(self.discrete.C)
        self._D = np.asarray(self.discrete.D).ravel()
        self.state = np.zeros(4)
        self._rng = np.random.default_rng(seed)
        self._held = 0.0

    @property
    def position_m(self):
        """Carriage position [m]."""
        return float(self.state[3])

    def measure(self):
        """Accelerometer sample [V] at the current instant (before the next command).

        The zero-order-held command of the previous interval is what the
        direct-feedthrough term sees, so the sample depends only on the past.
        """
        y = float(self._C[0] @ self.state + self._D[0] * self._held)
        return y + self.parameters.offset_v + self.parameters.noise_v * float(self._rng.standard_normal())

    def step(self, command_v):
        """Hold `command_v` over one sample interval."""
        self._held = float(command_v)
        self.state = self._A @ self.state + self._B * self._held
