"""Replay a measured velocity command through the scenario's servo and plant.

The replay master has the scenario's ``servo`` and ``plant`` FMUs (built-in or
third-party, with the scenario's parameters and role mapping, made as the runner makes
them: :func:`cmmvib.cosim.mapping.fmu_slave_for`), a ``source`` slave that
plays the measured command at the controller rate (held between samples, like the D/A),
the ``motion`` slave for the arm extension, the effects being tried
(:func:`~cmmvib.calibrate.effects.insert_effects`) and a ``recorder`` slave that samples
the accelerometer (after the sensor effects), the carriage velocity and position at the
controller rate, like the A/D. The scenario's events on ``plant`` and ``servo`` are
applied (those on the controller are not: the replay has none). Sample k of the replay
is at ``k * controller_step``; nothing is logged.

The replay predicts the model's deterministic output: plant parameters named in
:data:`NOISE_PARAMETERS` that the plant has are set to 0 (the measured noise is what
the residual's whiteness test looks for), and the prediction is not quantised.
"""

from dataclasses import dataclass, field

import numpy as np

from cmmvib.calibrate.effects import insert_effects
from cmmvib.cosim.errors import ScenarioError
from cmmvib.cosim.mapping import fmu_slave_for
from cmmvib.cosim.master import Event, Master
from cmmvib.cosim.motion import MotionSlave
from cmmvib.cosim.runner import _fmu_path
from cmmvib.cosim.slave import PythonSlave, Variable

__all__ = ["NOISE_PARAMETERS", "ReplayResult", "CommandSource", "Recorder", "replay",
           "StepResponses", "step_responses"]

#: Plant parameters set to 0 in a replay (measurement noise), when the plant has them.
NOISE_PARAMETERS = ("accelerometer_noise_std",)


@dataclass
class ReplayResult:
    """Sampled outputs of a replay, one value per controller sample.

    Attributes
    ----------
    time_s, accel, velocity, position : numpy.ndarray
        Sample time from the start [s], accelerometer after the sensor effects [V],
        carriage velocity [m/s] and position [m].
    fine : dict
        ``"slave.variable"`` -> values at every fine step (sample k of the controller
        rate is value ``k * fine_per_sample``), for the names asked with ``fine_signals``.
    lead_accel : numpy.ndarray
        The accelerometer over the lead-in [V] (``replay``'s ``lead_in``), one value per
        its sample; empty without one: the model's history before the data (its output
        at rest, the sensor gain's zero: :func:`~cmmvib.calibrate.candidates.rest_level`).
    """

    time_s: np.ndarray
    accel: np.ndarray
    velocity: np.ndarray
    position: np.ndarray
    fine: dict = field(default_factory=dict)
    lead_accel: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)


class CommandSource(PythonSlave):
    """Plays ``command[k]`` from ``k * step`` to ``(k + 1) * step`` (output ``velocity_command``)."""

    def __init__(self, command, name="source"):
        super().__init__(name, [Variable("velocity_command", "output", unit="V")])
        self._command = np.asarray(command, dtype=float)
        self._k = 0
        self.values[0] = self._command[0]

    def setup(self, start_time_ns, stop_time_ns):
        super().setup(start_time_ns, stop_time_ns)
        self._k = 0
        self.values[0] = self._command[0]

    def step(self, current_time_ns, step_ns):
        self._k += 1
        self.values[0] = self._command[min(self._k, self._command.size - 1)]


class Recorder(PythonSlave):
    """Stores its inputs (``accelerometer``, ``velocity``, ``position``) at every step."""

    def __init__(self, samples, name="recorder",
                 inputs=(("accelerometer", "V"), ("velocity", "m/s"), ("position", "m"))):
        super().__init__(name, [Variable(n, "input", unit=unit) for n, unit in inputs])
        self.data = np.zeros((samples, len(inputs)))
        self._k = 0

    def setup(self, start_time_ns, stop_time_ns):
        super().setup(start_time_ns, stop_time_ns)
        self._k = 0

    def step(self, current_time_ns, step_ns):
        if self._k < self.data.shape[0]:
            self.data[self._k] = self.values
        self._k += 1


def _plant_parameters(scenario, plant_fmu, quiet):
    params = dict(scenario.plant.parameters)
    names = fmu_slave_for(scenario.plant, "plant", plant_fmu, {}).parameter_names()
    if "noise_seed" not in params and "noise_seed" in names:
        params["noise_seed"] = scenario.seed
    if quiet:
        for name in NOISE_PARAMETERS:
            if name in names:
                params[name] = 0.0
    return params


def replay(scenario, command, effects=(), *, quiet=True, fine_signals=(), program_shift_s=0.0,
           lead_in=None):
    """Simulate the scenario's servo and plant driven by ``command``.

    Parameters
    ----------
    scenario : Scenario
        Plant, servo, parameters, mapping, steps, arm extension (motion program).
    command : array_like
        Velocity command [V], one value per controller sample.
    effects : sequence of (name, parameters), optional
        Effects inserted around the plant.
    quiet : bool, optional
        Set the plant's noise parameters to 0 (see :data:`NOISE_PARAMETERS`).
    fine_signals : sequence of str, optional
        Outputs of ``plant`` or ``servo`` (``"servo.motor_current"``) to record at every
        fine step as well.
    program_shift_s : float, optional
        Time of the data's steps after the program's [s]
        (:attr:`~cmmvib.calibrate.program.CommandCheck.shift_s`): the motion program, which
        sets the arm extension, and the scenario's events are played that much later
        (earlier when negative), so that each move is replayed at its own extension in a
        recording that starts within the program.
    lead_in : array_like, optional
        Command played before ``command`` [V] (:func:`~cmmvib.calibrate.program.lead_in`:
        the program's, from its start up to a recording that starts within the program),
        so that the replay reaches ``command``'s first sample in the state
        the machine was in; of its outputs only the accelerometer's is returned
        (:attr:`ReplayResult.lead_accel`).

    Returns
    -------
    ReplayResult

    Raises
    ------
    ScenarioError
        An effect cannot be inserted (e.g. the plant has no ``disturbance_force``).
    """
    lead = np.zeros(0) if lead_in is None else np.asarray(lead_in, dtype=float)
    command = np.r_[lead, np.asarray(command, dtype=float)]
    samples = command.size
    ctrl_ns, fine_ns = scenario.controller_step_ns, scenario.fine_step_ns
    # the program's (and its events') time at the replay's time t: t - shift_ns
    shift_ns = round(program_shift_s * 1e9) + lead.size * ctrl_ns
    pm, sm = scenario.plant.mapping, scenario.servo.mapping
    plant_fmu = _fmu_path(scenario.plant, "CmmPlant")
    master = Master()
    plant = fmu_slave_for(scenario.plant, "plant", plant_fmu,
                          _plant_parameters(scenario, plant_fmu, quiet))
    servo = fmu_slave_for(scenario.servo, "servo", _fmu_path(scenario.servo, "ServoLoop"),
                          scenario.servo.parameters)
    source = CommandSource(command)
    recorder = Recorder(samples)
    master.add_slave(source, ctrl_ns)
    master.add_slave(plant, fine_ns)
    master.add_slave(servo, fine_ns)
    master.add_slave(recorder, ctrl_ns)
    if pm.get("arm_extension"):
        master.add_slave(MotionSlave(scenario.motion, time_shift_ns=shift_ns), ctrl_ns)
        master.connect("motion.arm_extension", f"plant.{pm['arm_extension']}")
    master.connect(f"plant.{pm['motor_speed']}", f"servo.{sm['motor_speed']}")
    master.connect(f"servo.{sm['motor_torque']}", f"plant.{pm['motor_torque']}")
    master.connect(f"plant.{pm['carriage_velocity']}", "recorder.velocity")
    master.connect(f"plant.{pm['carriage_position']}", "recorder.position")
    effects = list(effects)
    try:
        sensor = insert_effects(master, effects, plant_mapping=pm, fine_step_ns=fine_ns,
                                controller_step_ns=ctrl_ns,
                                speed_per_volt=scenario.motion.speed_per_volt,
                                command_source="source.velocity_command",
                                command_target=f"servo.{sm['velocity_command']}",
                                sensor_source=f"plant.{pm['accelerometer']}")
    except (KeyError, ValueError) as exc:
        message = exc.args[0] if exc.args else str(exc)
        raise ScenarioError(f"cannot add the effects around the plant: {message}",
                            file=scenario.path, key="effects") from None
    master.connect(sensor, "recorder.accelerometer")
    fine_names = list(fine_signals)
    if fine_names:
        fine_recorder = Recorder(samples * int(round(ctrl_ns / fine_ns)), name="fine_recorder",
                                 inputs=[(name.replace(".", "_"), "") for name in fine_names])
        master.add_slave(fine_recorder, fine_ns)
        for name in fine_names:
            master.connect(name, f"fine_recorder.{name.replace('.', '_')}")
    for event in scenario.events:  # the scenario's manipulations of plant and servo
        if event.slave in ("plant", "servo"):
            master.add_event(Event(int(round(event.time_s * 1e9)) + shift_ns, event.slave,
                                   event.variable, event.action, event.value))
    master.run(0, samples * ctrl_ns)
    data = recorder.data[lead.size:]
    per_sample = int(round(ctrl_ns / fine_ns))
    fine = ({name: fine_recorder.data[lead.size * per_sample:, i].copy()
             for i, name in enumerate(fine_names)} if fine_names else {})
    return ReplayResult(np.arange(samples - lead.size) * (ctrl_ns * 1e-9), data[:, 0].copy(),
                        data[:, 1].copy(), data[:, 2].copy(), fine,
                        recorder.data[:lead.size, 0].copy())


@dataclass
class StepResponses:
    """Responses of the servo and plant to one step of the velocity command, per volt.

    Attributes
    ----------
    accel : numpy.ndarray
        Accelerometer change per volt of step, one value per controller sample from the
        step on [V/V].
    speed_fraction : numpy.ndarray
        Carriage velocity change in units of the step's final one (0 -> 1).
    fine : dict
        ``"slave.variable"`` -> change per volt at every fine step from the step on.
    final : dict
        ``"slave.variable"`` -> value at the end of the replay (the steady value of the
        move, e.g. the running current).
    """

    accel: np.ndarray
    speed_fraction: np.ndarray
    fine: dict
    final: dict


def step_responses(scenario, step_v, samples, *, rest=8, settle=400,
                   fine_signals=("servo.motor_current",)):
    """Replay a step of ``step_v`` from rest (noise off) and return its responses per volt.

    The plant is linear while the servo current stays within its limit and the carriage
    does not reverse, so these give the response to any command of that move by
    superposition (``cmmvib.controller.limits``).

    Parameters
    ----------
    scenario : Scenario
    step_v : float
        The step [V]; its sign sets the direction of travel.
    samples : int
        Controller samples of response returned.
    rest, settle : int, optional
        Samples at rest before the step, and after the returned window (to reach the
        steady values of :attr:`StepResponses.final`).
    """
    command = np.r_[np.zeros(rest), np.full(samples + settle, float(step_v))]
    result = replay(scenario, command, fine_signals=fine_signals)
    per_sample = int(round(scenario.controller_step_ns / scenario.fine_step_ns))
    window = slice(rest, rest + samples)
    accel = (result.accel[window] - np.median(result.accel[:rest])) / step_v
    speed = result.velocity[window] / (step_v * scenario.motion.speed_per_volt)
    fine_window = slice(rest * per_sample, (rest + samples) * per_sample)
    fine = {name: (values[fine_window] - values[rest * per_sample - 1]) / step_v
            for name, values in result.fine.items()}
    final = {name: float(values[-1]) for name, values in result.fine.items()}
    return StepResponses(accel, speed, fine, final)
