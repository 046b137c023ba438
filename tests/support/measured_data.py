"""'Measured' data for the calibration tests, made by the tests' own code.

The truth is the built-in plant and servo run by the cosim master with an effect that the
scenario under test does not declare, added here independently of
``cmmvib.calibrate.effects`` (own slaves, own formulas), plus the plant's own accelerometer
noise (a different seed from the scenario) and a 12-bit A/D:

* friction: a carriage force ``-Fc tanh(v / 1 mm/s)``, written at the fine step;
* delay: the command source plays the command ``delay`` late, at the fine step;
* backlash: a play of width ``gap`` on the commanded position, integrated at the fine step;
* a missing mode: the truth plant keeps a mode that the scenario switches off;
* offset, drift, gain, a sinusoid, a quadratic term: applied to the sampled signal.
"""

import numpy as np

from cmmvib.cosim.fmu_slave import FmuSlave
from cmmvib.cosim.master import Master
from cmmvib.cosim.slave import PythonSlave, Variable
from cmmvib.fmus.build import ensure_built

__all__ = ["STEP_S", "FINE_S", "SCENARIO_TEXT", "command_profile", "measure", "write_csv",
           "write_scenario"]

STEP_S = 0.0025
FINE_S = 0.00025
SPEED_PER_VOLT = 0.05
#: Velocity scale of the truth's friction, -Fc tanh(v / scale) [m/s].
FRICTION_SMOOTHING = 1e-3

#: The scenario under test: rest 1 s, +X 2 V for 2 s, dwell 2.5 s, -X 2 V for 2 s, dwell 2.5 s.
SCENARIO_TEXT = """schema_version: 1
name: calibration_test
plant:
  fmu: builtin
  parameters: {PLANT}
servo:
  fmu: builtin
timing: {{fine_step: 0.00025, controller_step: 0.0025, initial_rest: 1.0}}
motion:
  speed_per_volt: 0.05
  moves:
    - {{direction: +X, command: 2.0, duration: 2.0, dwell: 2.5}}
    - {{direction: -X, command: 2.0, duration: 2.0, dwell: 2.5}}
seed: 1
"""


def command_profile():
    """The command of :data:`SCENARIO_TEXT`, one value per controller sample [V]."""
    n = int(round(10.0 / STEP_S))
    t = np.arange(n) * STEP_S
    u = np.zeros(n)
    u[(t >= 1.0 - 1e-9) & (t < 3.0 - 1e-9)] = 2.0
    u[(t >= 5.5 - 1e-9) & (t < 7.5 - 1e-9)] = -2.0
    return u


def write_scenario(path, plant_parameters=None):
    """Write the scenario under test with ``plant_parameters`` (a dict) and return the path."""
    params = "{" + ", ".join(f"{k}: {v!r}" for k, v in (plant_parameters or {}).items()) + "}"
    path.write_text(SCENARIO_TEXT.format(PLANT=params))
    return path


class _Source(PythonSlave):
    """The command at the fine step, delayed by a whole number of fine steps."""

    def __init__(self, command, delay_steps, backlash_gap=0.0, backlash_side=1.0):
        super().__init__("truth_source", [Variable("u", "output")])
        self.command = command
        self.delay_steps = delay_steps
        self.ratio = int(round(STEP_S / FINE_S))
        self.k = 0
        self.gap = backlash_gap
        self.p_cmd = 0.0
        self.p_out = -backlash_side * 0.5 * backlash_gap
        self.values[0] = self._value(0)

    def _raw(self, k):
        j = (k - self.delay_steps) // self.ratio
        return self.command[min(max(j, 0), self.command.size - 1)]

    def _value(self, k):
        u = self._raw(k)
        if self.gap <= 0:
            return u
        # play on the commanded position over the fine step that starts at k
        p_next = self.p_cmd + SPEED_PER_VOLT * u * FINE_S
        half = 0.5 * self.gap
        if p_next - self.p_out > half:
            out = p_next - half
        elif p_next - self.p_out < -half:
            out = p_next + half
        else:
            out = self.p_out
        self._pending = (p_next, out)
        return (out - self.p_out) / (SPEED_PER_VOLT * FINE_S)

    def step(self, current_time_ns, step_ns):
        if self.gap > 0:
            self.p_cmd, self.p_out = self._pending
        self.k += 1
        self.values[0] = self._value(self.k)


class _Friction(PythonSlave):
    def __init__(self, force):
        super().__init__("truth_friction", [Variable("v", "input"), Variable("f", "output")])
        self.force = force

    def step(self, current_time_ns, step_ns):
        v = self.values[0]
        self.values[1] = -self.force * np.tanh(v / FRICTION_SMOOTHING)


class _Recorder(PythonSlave):
    def __init__(self, n):
        super().__init__("truth_recorder", [Variable("a", "input"), Variable("x", "input")])
        self.data = np.zeros((n, 2))
        self.k = 0

    def step(self, current_time_ns, step_ns):
        if self.k < len(self.data):
            self.data[self.k] = self.values[:2]
        self.k += 1


def measure(plant_parameters=None, *, delay_s=0.0, friction_n=0.0, backlash_m=0.0,
            backlash_side=1.0, offset_v=0.0, drift_v_per_s=0.0,
            sinusoid=None, quadratic=0.0, noise_seed=7, command=None):
    """Simulate the truth and return ``(time, command, accel, position)`` at 400 Hz.

    ``sinusoid`` is ``(amplitude [V], frequency [Hz])`` added to the sensor output;
    ``quadratic`` adds ``quadratic * (y - y0)^2`` (y0 the plant's offset).
    """
    u = command_profile() if command is None else np.asarray(command, float)
    n = u.size
    params = {"noise_seed": noise_seed, **(plant_parameters or {})}
    master = Master()
    plant = FmuSlave("plant", ensure_built("CmmPlant"), params)
    servo = FmuSlave("servo", ensure_built("ServoLoop"), {})
    source = _Source(u, int(round(delay_s / FINE_S)), backlash_m, backlash_side)
    recorder = _Recorder(n)
    fine, ctrl = int(FINE_S * 1e9), int(STEP_S * 1e9)
    for slave, step in ((source, fine), (plant, fine), (servo, fine), (recorder, ctrl)):
        master.add_slave(slave, step)
    master.connect("truth_source.u", "servo.velocity_command")
    master.connect("plant.motor_speed", "servo.motor_speed")
    master.connect("servo.motor_torque", "plant.motor_torque")
    master.connect("plant.accelerometer", "truth_recorder.a")
    master.connect("plant.carriage_position", "truth_recorder.x")
    if friction_n:
        friction = _Friction(friction_n)
        master.add_slave(friction, fine)
        master.connect("plant.carriage_velocity", "truth_friction.v")
        master.connect("truth_friction.f", "plant.disturbance_force")
    master.run(0, n * ctrl)
    t = np.arange(n) * STEP_S
    y = recorder.data[:, 0].copy()
    y0 = float(params.get("accelerometer_offset", 0.05))
    if quadratic:
        y = y + quadratic * (y - y0) ** 2
    y = y + offset_v + drift_v_per_s * t
    if sinusoid is not None:
        amplitude, frequency = sinusoid
        y = y + amplitude * np.sin(2 * np.pi * frequency * t + 0.3)
    lsb = 20.0 / 4096
    y = np.clip(np.round(y / lsb), -2048, 2047) * lsb
    return t, u, y, recorder.data[:, 1].copy()


def write_csv(path, t, u, y, x=None, columns=("time", "command", "accel", "position")):
    """Write the data as CSV with a header."""
    data = [t, u, y] + ([x] if x is not None else [])
    header = ",".join(columns[: len(data)])
    np.savetxt(path, np.column_stack(data), delimiter=",", header=header, comments="", fmt="%.10g")
    return path
