"""Effects added around the plant: Python slaves on the connections of servo, plant and sensor.

An effect changes what the co-simulation computes without touching the plant's code,
so it applies to a third-party plant FMU as well as to the built-in one. Each is one
:class:`~cmmvib.cosim.slave.PythonSlave` that the runner (``cmmvib run``) and the
calibration replay insert on a connection (:func:`insert_effects`):

===================== ======== ==================================================================
effect                kind     what it does (parameters)
===================== ======== ==================================================================
coulomb_friction      force    ``plant.disturbance_force += -force * sat(v / velocity_band)``
                               on the carriage (``force`` [N], ``velocity_band`` [m/s])
command_delay         command  the servo gets the command ``delay`` [s] late
backlash              command  lost motion of ``gap`` [m] at every reversal: a play operator on
                               the commanded position (``gap``, ``initial_side``)
sensor_offset_drift   sensor   ``y + offset + drift * t`` (``offset`` [V], ``drift`` [V/s])
sensor_gain           sensor   ``zero + (1 + gain_error) * (y - zero)``
missing_mode          sensor   ``y + gain * LPF(q'')`` with ``q'' + 2 zeta w q' + w^2 q = -a_c``,
                               ``a_c`` the carriage acceleration, optionally only while moving in
                               one direction (``frequency`` [Hz], ``damping_ratio``, ``gain``
                               [V s^2/m], ``direction``, ``filter_cutoff`` [Hz],
                               ``filter_damping_ratio``, ``direction_threshold`` [m/s])
===================== ======== ==================================================================

Command effects sit between the controller (or the replayed command) and the servo's
``velocity_command``; sensor effects between the plant's ``accelerometer`` and the
controller; force effects read the plant's ``carriage_velocity`` and write its
``disturbance_force``. Models, limits and units: ``docs/calibration.md``.

Rates: force and delay effects run at the fine step (they act inside the servo-plant
loop); backlash and sensor effects at the controller step (their output is only used
there). The missing mode takes the carriage acceleration as constant over a controller
step, equal to the velocity change over the step divided by the step; the same
discrete filter (:func:`mode_filter`) is what the calibration fits, so the fitted and
the simulated effect are the same numbers.
"""

from dataclasses import dataclass

import numpy as np

from cmmvib.cosim.slave import PythonSlave, Variable

__all__ = [
    "EFFECT_KINDS",
    "EffectType",
    "EFFECT_TYPES",
    "validate_effect",
    "build_effect_slave",
    "insert_effects",
    "plant_force_input",
    "mode_filter",
    "mode_response",
    "travel_direction",
    "backlash_command",
    "CommandDelay",
    "Backlash",
    "CoulombFriction",
    "SensorOffsetDrift",
    "SensorGain",
    "MissingMode",
]

#: Where an effect sits: on the command, on the sensor output, or as a carriage force.
EFFECT_KINDS = ("command", "sensor", "force")


@dataclass(frozen=True)
class EffectType:
    """A candidate effect: its kind, parameters with defaults and allowed ranges.

    Attributes
    ----------
    name : str
    kind : {"command", "sensor", "force"}
    defaults : dict
        Parameter name -> default value.
    bounds : dict
        Parameter name -> (lowest, highest) allowed value.
    units : dict
        Parameter name -> unit.
    fitted : tuple of str
        The parameters the calibration fits (the others stay at their default or given value).
    description : str
    """

    name: str
    kind: str
    defaults: dict
    bounds: dict
    units: dict
    fitted: tuple
    description: str


_INF = float("inf")

#: Every effect type, by name (the ``name`` of an ``effects:`` item in a scenario).
EFFECT_TYPES = {
    "coulomb_friction": EffectType(
        "coulomb_friction", "force",
        {"force": 0.0, "velocity_band": 1e-3},
        {"force": (-_INF, _INF), "velocity_band": (1e-9, _INF)},
        {"force": "N", "velocity_band": "m/s"},
        ("force",),
        "Coulomb friction on the carriage, -force*sign(v) (linear inside +-velocity_band)"),
    "command_delay": EffectType(
        "command_delay", "command",
        {"delay": 0.0},
        {"delay": (0.0, 1.0)},
        {"delay": "s"},
        ("delay",),
        "pure time delay of the velocity command"),
    "backlash": EffectType(
        "backlash", "command",
        {"gap": 0.0, "initial_side": 1.0},
        {"gap": (0.0, 0.1), "initial_side": (-1.0, 1.0)},
        {"gap": "m", "initial_side": "1"},
        ("gap",),
        "backlash in the belt drive: lost motion of 'gap' at each reversal"),
    "sensor_offset_drift": EffectType(
        "sensor_offset_drift", "sensor",
        {"offset": 0.0, "drift": 0.0},
        {"offset": (-_INF, _INF), "drift": (-_INF, _INF)},
        {"offset": "V", "drift": "V/s"},
        ("offset", "drift"),
        "accelerometer offset and linear drift"),
    "sensor_gain": EffectType(
        "sensor_gain", "sensor",
        {"gain_error": 0.0, "zero": 0.0},
        {"gain_error": (-1.0, _INF), "zero": (-_INF, _INF)},
        {"gain_error": "1", "zero": "V"},
        ("gain_error",),
        "accelerometer sensitivity error, y -> zero + (1 + gain_error) (y - zero), zero the "
        "sensor's output at rest (its offset, which a sensitivity error does not scale)"),
    "missing_mode": EffectType(
        "missing_mode", "sensor",
        {"frequency": 20.0, "damping_ratio": 0.015, "gain": 0.0, "direction": 0.0,
         "filter_cutoff": 50.0, "filter_damping_ratio": 0.7071, "direction_threshold": 1e-3},
        {"frequency": (1e-3, _INF), "damping_ratio": (1e-4, 1.0), "gain": (-_INF, _INF),
         "direction": (-1.0, 1.0), "filter_cutoff": (1e-3, _INF),
         "filter_damping_ratio": (1e-3, 2.0), "direction_threshold": (0.0, _INF)},
        {"frequency": "Hz", "damping_ratio": "1", "gain": "V s2/m", "direction": "1",
         "filter_cutoff": "Hz", "filter_damping_ratio": "1", "direction_threshold": "m/s"},
        ("frequency", "damping_ratio", "gain"),
        "a structural mode driven by the carriage acceleration, added to the sensor output"),
}


def validate_effect(name, parameters):
    """Check an effect's name and parameters; return the full parameter set.

    Parameters
    ----------
    name : str
        An :data:`EFFECT_TYPES` key.
    parameters : dict
        Parameter values (numbers); missing ones take the defaults.

    Returns
    -------
    dict
        Every parameter of the type, given or default, as floats.

    Raises
    ------
    KeyError
        Unknown effect name (the message lists the known ones).
    ValueError
        Unknown parameter, non-number, or a value out of its range.
    """
    if name not in EFFECT_TYPES:
        raise KeyError(f"unknown effect '{name}'; known effects: {', '.join(EFFECT_TYPES)}")
    kind = EFFECT_TYPES[name]
    out = dict(kind.defaults)
    for key, value in (parameters or {}).items():
        if key not in kind.defaults:
            raise ValueError(f"effect '{name}' has no parameter '{key}'; its parameters: "
                             f"{', '.join(kind.defaults)}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
            raise ValueError(f"effect '{name}': parameter '{key}' must be a finite number, "
                             f"got {value!r}")
        low, high = kind.bounds[key]
        if not low <= value <= high:
            raise ValueError(f"effect '{name}': parameter '{key}' = {value!r} is outside "
                             f"[{low:g}, {high:g}] {kind.units[key]}")
        out[key] = float(value)
    if name == "missing_mode" and out["direction"] not in (-1.0, 0.0, 1.0):
        raise ValueError("effect 'missing_mode': direction must be -1, 0 (both) or +1")
    if name == "backlash" and out["initial_side"] not in (-1.0, 1.0):
        raise ValueError("effect 'backlash': initial_side must be -1 or +1")
    return out


# -- shared numerics (the slaves and the calibration use the same functions) -------------
def travel_direction(velocity, threshold, initial=1.0):
    """Direction of travel with the plant's rule: it switches when the speed passes
    ``threshold`` in the other direction.

    Parameters
    ----------
    velocity : array_like
        Carriage velocity samples [m/s].
    threshold : float
        [m/s].
    initial : float
        Direction before the first switch (+1 or -1).

    Returns
    -------
    numpy.ndarray
        +1 or -1 per sample.
    """
    v = np.asarray(velocity, dtype=float)
    out = np.empty(v.size)
    d = 1.0 if initial >= 0 else -1.0
    # Only samples beyond the threshold can switch; fill forward between them.
    marks = np.where(v > threshold, 1.0, np.where(v < -threshold, -1.0, 0.0))
    idx = np.flatnonzero(marks)
    if idx.size == 0:
        out[:] = d
        return out
    out[:idx[0]] = d
    vals = marks[idx]
    bounds = np.append(idx, v.size)
    for i, start in enumerate(idx):
        out[start:bounds[i + 1]] = vals[i]
    return out


def mode_filter(frequency_hz, damping_ratio, filter_cutoff_hz, filter_damping_ratio, step_s):
    """Discrete filter from the carriage acceleration to the mode's filtered tip acceleration.

    The continuous model is ``q'' + 2 zeta w q' + w^2 q = -a``, the tip acceleration ``q''``
    through the sensor's second-order low-pass ``z'' + 2 zeta_f w_f z' + w_f^2 z = w_f^2 q''``,
    i.e. ``Z(s) = -w_f^2 s^2 / ((s^2 + 2 zeta w s + w^2)(s^2 + 2 zeta_f w_f s + w_f^2)) A(s)``;
    ``a`` is held constant over each step (zero-order hold, step-invariant discretisation by
    partial fractions of ``Z(s)/s``). Sample k's input is the mean acceleration over the step
    that *ends* at sample k, so the output at k includes it (the filter has a direct term).

    Returns
    -------
    b, a : numpy.ndarray
        Transfer-function coefficients in powers of z^-1 for :func:`scipy.signal.lfilter`.
    """
    w = 2.0 * np.pi * frequency_hz
    wf = 2.0 * np.pi * filter_cutoff_hz
    den = np.polymul([1.0, 2.0 * damping_ratio * w, w * w],
                     [1.0, 2.0 * filter_damping_ratio * wf, wf * wf])
    poles = np.roots(den)
    if np.min(np.abs(poles[:, None] - poles[None, :]) + np.eye(4) * 1e300) < 1e-9 * np.max(np.abs(poles)):
        poles = poles * (1.0 + 1e-7 * np.arange(4))  # repeated poles: a negligible split
    num = np.array([-wf * wf, 0.0])  # Z(s)/s = -wf^2 s / den(s)
    dden = np.polyder(np.poly(poles))
    residues = np.polyval(num, poles) / np.polyval(dden, poles)
    zs = np.exp(poles * step_s)
    denominator = np.poly(zs)  # prod (1 - z_j z^-1) in powers of z^-1
    numerator = np.zeros(4, dtype=complex)
    for i in range(4):
        numerator += residues[i] * np.poly(np.delete(zs, i))
    numerator = np.convolve(numerator, [1.0, -1.0])  # times (1 - z^-1): step -> held input
    # the leading coefficient is sum(residues) = 0 (no direct term in the standard form);
    # our input indexing (the step ending at k) shifts the numerator one sample earlier.
    return np.real(numerator[1:]), np.real(denominator)


def mode_response(velocity, step_s, frequency_hz, damping_ratio, filter_cutoff_hz=50.0,
                  filter_damping_ratio=0.7071, direction=0.0, direction_threshold=1e-3):
    """The unit-gain missing-mode signal for a sampled carriage velocity.

    Parameters
    ----------
    velocity : array_like
        Carriage velocity at the controller samples [m/s], from rest.
    step_s : float
        Sample period [s].
    frequency_hz, damping_ratio, filter_cutoff_hz, filter_damping_ratio : float
        See :func:`mode_filter`.
    direction : {0, 1, -1}
        Excited only while travelling in this direction (0: always).
    direction_threshold : float
        [m/s], see :func:`travel_direction`.

    Returns
    -------
    numpy.ndarray
        Multiply by the effect's ``gain`` [V s^2/m] for volts.
    """
    v = np.asarray(velocity, dtype=float)
    accel = np.diff(v, prepend=v[0]) / step_s
    if direction:
        accel = accel * (travel_direction(v, direction_threshold) == direction)
    import scipy.signal  # here: the runner imports this module for every scenario with effects

    b, a = mode_filter(frequency_hz, damping_ratio, filter_cutoff_hz, filter_damping_ratio, step_s)
    return scipy.signal.lfilter(b, a, accel)


def backlash_command(command, step_s, gap_m, speed_per_volt, initial_side=1.0):
    """The command after the backlash (play) operator, sample by sample.

    The commanded position ``p = speed_per_volt * sum(u) * step`` drives a play of width
    ``gap_m``; the output command is the play output's rate over each step.

    Parameters
    ----------
    command : array_like
        [V], one value per controller sample (held over the step).
    step_s, gap_m, speed_per_volt : float
    initial_side : {1, -1}
        +1: at the start the drive is engaged for +X motion.

    Returns
    -------
    numpy.ndarray
        [V].
    """
    u = np.asarray(command, dtype=float)
    half = 0.5 * gap_m
    scale = speed_per_volt * step_s
    p_in = np.cumsum(scale * u)
    p_out = np.empty(u.size)
    # Within a run of commands of one sign the commanded position is monotone, so the play
    # output is a running maximum (moving +X) or minimum (moving -X): one vector operation
    # per run; zero commands join the run they are in.
    sign = np.sign(u)
    moving = np.flatnonzero(sign)
    last = -initial_side * half
    if moving.size == 0:
        p_out[:] = last
    else:
        changes = moving[np.flatnonzero(np.diff(sign[moving]) != 0) + 1]
        starts = np.concatenate(([0], changes))
        stops = np.concatenate((changes, [u.size]))
        for start, stop in zip(starts, stops):
            segment = p_in[start:stop]
            if sign[moving[np.searchsorted(moving, start)]] > 0:
                p_out[start:stop] = np.maximum(np.maximum.accumulate(segment - half), last)
            else:
                p_out[start:stop] = np.minimum(np.minimum.accumulate(segment + half), last)
            last = p_out[stop - 1]
    return np.diff(p_out, prepend=-initial_side * half) / scale


# -- slaves -------------------------------------------------------------------------------
class _Effect(PythonSlave):
    """An effect slave: ``input`` -> ``output`` plus the effect's parameters."""

    def __init__(self, name, parameters, extra=()):
        extra = list(extra)
        depends = ("input",) + tuple(v.name for v in extra if v.causality == "input")
        variables = [Variable("input", "input", unit="V"),
                     Variable("output", "output", unit="V", depends_on=depends)]
        variables += extra
        variables += [Variable(k, "parameter", start=v) for k, v in parameters.items()]
        super().__init__(name, variables)
        self.parameters = dict(parameters)
        self._in, self._out = self.index("input", "output")

    def metadata(self):
        return {"name": self.name, "kind": type(self).__name__, "parameters": self.parameters}


class CommandDelay(_Effect):
    """``output(t) = input(t - delay)``, linear interpolation between fine steps.

    Parameters
    ----------
    name : str
    parameters : dict
        ``delay`` [s].
    step_s : float
        The step the slave runs at (the fine step).
    """

    def __init__(self, name, parameters, step_s):
        super().__init__(name, parameters)
        steps = parameters["delay"] / step_s
        self._whole = int(np.floor(steps))
        self._fraction = steps - self._whole
        self._history = np.zeros(self._whole + 2)
        self._count = 0

    def setup(self, start_time_ns, stop_time_ns):
        super().setup(start_time_ns, stop_time_ns)
        self._count = 0

    def _past(self, j, current):
        # input j steps ago (j = 0: now); before the start the first input is held
        if j == 0:
            return current
        size = self._history.size
        if j > self._count:
            return self._history[0] if self._count else current
        return self._history[(self._count - j) % size]

    def calculate_outputs(self, current_time_ns):
        current = self.values[self._in]
        if self._count == 0:
            self._history[:] = current
        i, f = self._whole, self._fraction
        value = (1.0 - f) * self._past(i, current) + (f * self._past(i + 1, current) if f else 0.0)
        self.values[self._out] = value

    def step(self, current_time_ns, step_ns):
        if self._count == 0:
            self._history[:] = self.values[self._in]
        self._history[self._count % self._history.size] = self.values[self._in]
        self._count += 1


class Backlash(_Effect):
    """Play of width ``gap`` on the commanded position (see :func:`backlash_command`).

    Parameters
    ----------
    name : str
    parameters : dict
        ``gap`` [m], ``initial_side`` (+1/-1).
    step_s : float
        Controller step [s].
    speed_per_volt : float
        [m/s per V].
    """

    def __init__(self, name, parameters, step_s, speed_per_volt):
        super().__init__(name, parameters)
        self._half = 0.5 * parameters["gap"]
        self._side = parameters["initial_side"]
        self._scale = speed_per_volt * step_s
        self._state = (0.0, -self._side * self._half)
        self._next = self._state

    def setup(self, start_time_ns, stop_time_ns):
        super().setup(start_time_ns, stop_time_ns)
        self._state = (0.0, -self._side * self._half)

    def calculate_outputs(self, current_time_ns):
        p_in, p_out = self._state
        p_in += self._scale * self.values[self._in]
        new = min(max(p_out, p_in - self._half), p_in + self._half)
        self.values[self._out] = (new - p_out) / self._scale
        self._next = (p_in, new)

    def step(self, current_time_ns, step_ns):
        self._state = self._next


class CoulombFriction(PythonSlave):
    """``force_out = force_in - force * clip(v / velocity_band, -1, 1)`` on the carriage.

    The plant's force input feeds its acceleration outputs directly, so the friction
    force cannot depend directly on the velocity of the same instant without an
    algebraic loop: the force applied over a fine step is the one for the velocity at
    the step's start (a lag of one fine step, 0.25 ms by default).

    Parameters
    ----------
    name : str
    parameters : dict
        ``force`` [N], ``velocity_band`` [m/s].
    """

    def __init__(self, name, parameters):
        super().__init__(name, [
            Variable("velocity", "input", unit="m/s"),
            Variable("force_in", "input", unit="N"),
            Variable("force_out", "output", unit="N"),
        ] + [Variable(k, "parameter", start=v) for k, v in parameters.items()])
        self.parameters = dict(parameters)
        self._v, self._fin, self._fout = self.index("velocity", "force_in", "force_out")
        self._force = parameters["force"]
        self._band = parameters["velocity_band"]

    def setup(self, start_time_ns, stop_time_ns):
        super().setup(start_time_ns, stop_time_ns)
        self.values[self._fout] = 0.0

    def step(self, current_time_ns, step_ns):
        ratio = self.values[self._v] / self._band
        ratio = 1.0 if ratio > 1.0 else (-1.0 if ratio < -1.0 else ratio)
        self.values[self._fout] = self.values[self._fin] - self._force * ratio

    def metadata(self):
        return {"name": self.name, "kind": type(self).__name__, "parameters": self.parameters}


class SensorOffsetDrift(_Effect):
    """``output = input + offset + drift * t``."""

    def __init__(self, name, parameters):
        super().__init__(name, parameters)
        self._offset, self._drift = parameters["offset"], parameters["drift"]

    def calculate_outputs(self, current_time_ns):
        self.values[self._out] = (self.values[self._in] + self._offset
                                  + self._drift * (current_time_ns * 1e-9))


class SensorGain(_Effect):
    """``output = zero + (1 + gain_error) * (input - zero)``: a sensitivity error scales what
    the sensor measures, not its offset (``zero``, its output at rest)."""

    def __init__(self, name, parameters):
        super().__init__(name, parameters)
        self._factor = 1.0 + parameters["gain_error"]
        self._zero = parameters.get("zero", 0.0)

    def calculate_outputs(self, current_time_ns):
        self.values[self._out] = self._zero + self._factor * (self.values[self._in] - self._zero)


class MissingMode(_Effect):
    """``output = input + gain * z``, z the filtered mode response (see :func:`mode_filter`).

    Parameters
    ----------
    name : str
    parameters : dict
        See :data:`EFFECT_TYPES`.
    step_s : float
        Controller step [s].
    """

    def __init__(self, name, parameters, step_s):
        super().__init__(name, parameters, extra=[Variable("velocity", "input", unit="m/s")])
        self._vel = self.index("velocity")
        p = parameters
        b, a = mode_filter(p["frequency"], p["damping_ratio"], p["filter_cutoff"],
                           p["filter_damping_ratio"], step_s)
        self._b, self._a = b / a[0], a / a[0]
        self._gain, self._direction = p["gain"], p["direction"]
        self._threshold, self._step_s = p["direction_threshold"], step_s
        self._reset()

    def _reset(self):
        n = len(self._a)
        self._xs = [0.0] * n  # past inputs, newest first
        self._ys = [0.0] * n  # past outputs, newest first
        self._v_prev = None
        self._d = 1.0
        self._next = None

    def setup(self, start_time_ns, stop_time_ns):
        super().setup(start_time_ns, stop_time_ns)
        self._reset()

    def calculate_outputs(self, current_time_ns):
        v = float(self.values[self._vel])
        v_prev = v if self._v_prev is None else self._v_prev
        d = self._d
        if v > self._threshold:
            d = 1.0
        elif v < -self._threshold:
            d = -1.0
        accel = (v - v_prev) / self._step_s
        if self._direction and d != self._direction:
            accel = 0.0
        xs = [accel] + self._xs[:-1]
        b, a, ys = self._b, self._a, self._ys
        y = sum(b[i] * xs[i] for i in range(len(b))) - sum(a[i] * ys[i - 1] for i in range(1, len(a)))
        self.values[self._out] = self.values[self._in] + self._gain * y
        self._next = (xs, [y] + ys[:-1], v, d)

    def step(self, current_time_ns, step_ns):
        self._xs, self._ys, self._v_prev, self._d = self._next


def build_effect_slave(index, name, parameters, *, fine_step_s, controller_step_s, speed_per_volt):
    """The slave of effect number ``index`` and the step it runs at [s].

    Returns
    -------
    (Slave, float)
    """
    params = validate_effect(name, parameters)
    slave_name = f"effect{index}_{name}"
    if name == "command_delay":
        return CommandDelay(slave_name, params, fine_step_s), fine_step_s
    if name == "backlash":
        return Backlash(slave_name, params, controller_step_s, speed_per_volt), controller_step_s
    if name == "coulomb_friction":
        return CoulombFriction(slave_name, params), fine_step_s
    if name == "sensor_offset_drift":
        return SensorOffsetDrift(slave_name, params), controller_step_s
    if name == "sensor_gain":
        return SensorGain(slave_name, params), controller_step_s
    return MissingMode(slave_name, params, controller_step_s), controller_step_s


def plant_force_input(plant_mapping):
    """The plant variable a force effect drives (role ``disturbance_force``; by default the
    variable of that name), or None when the plant has none (the loader resolved it so)."""
    return plant_mapping.get("disturbance_force", "disturbance_force")


def insert_effects(master, effects, *, plant_mapping, fine_step_ns, controller_step_ns,
                   speed_per_volt, command_source, command_target, sensor_source):
    """Add effect slaves to ``master`` and connect their chains.

    Parameters
    ----------
    master : Master
        With the slave ``plant`` (and those named in the endpoints) already added.
    effects : sequence of (name, parameters)
        In order; effects of one kind are chained in this order.
    plant_mapping : dict
        Role -> plant variable name (``carriage_velocity``; ``disturbance_force``, None when the
        plant has none, by default the variable of that name).
    fine_step_ns, controller_step_ns : int
    speed_per_volt : float
    command_source : str
        ``"slave.output"`` of the command (e.g. ``controller.velocity_command``).
    command_target : str
        ``"servo.<velocity_command>"``.
    sensor_source : str
        ``"plant.<accelerometer>"``.

    Returns
    -------
    str
        The output that carries the accelerometer after the sensor effects (connect it to
        the consumer). The command chain is connected from ``command_source`` to
        ``command_target`` here.

    Raises
    ------
    KeyError, ValueError
        An invalid effect, or the plant lacks a variable an effect needs.
    """
    velocity = f"plant.{plant_mapping['carriage_velocity']}"
    force_input = plant_force_input(plant_mapping)
    command, sensor, force = command_source, sensor_source, None
    for index, (name, parameters) in enumerate(effects):
        slave, step_s = build_effect_slave(
            index, name, parameters, fine_step_s=fine_step_ns * 1e-9,
            controller_step_s=controller_step_ns * 1e-9, speed_per_volt=speed_per_volt)
        step_ns = fine_step_ns if step_s == fine_step_ns * 1e-9 else controller_step_ns
        master.add_slave(slave, step_ns)
        kind = EFFECT_TYPES[name].kind
        if kind == "command":
            master.connect(command, f"{slave.name}.input")
            command = f"{slave.name}.output"
        elif kind == "sensor":
            master.connect(sensor, f"{slave.name}.input")
            sensor = f"{slave.name}.output"
            if name == "missing_mode":
                master.connect(velocity, f"{slave.name}.velocity")
        else:
            master.connect(velocity, f"{slave.name}.velocity")
            if force is not None:
                master.connect(force, f"{slave.name}.force_in")
            force = f"{slave.name}.force_out"
    master.connect(command, command_target)
    if force is not None:
        if force_input is None:
            raise ValueError(
                "the plant FMU has no input for a force on the carriage (role "
                "'disturbance_force'), which a force effect drives; map one with "
                "'plant.mapping.disturbance_force'")
        master.connect(force, f"plant.{force_input}")
    return sensor
