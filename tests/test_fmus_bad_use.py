"""Bad use of the FMUs gets an FMI error status and a log message, never a crash;
FMU state get/set/serialise restores a simulation exactly."""

import ctypes

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2StepFinishedTYPE)
from fmpy.fmi1 import calloc, free

from cmmvib.fmus.build import ensure_built


class Logged:
    """An FMU instance whose log messages are collected."""

    def __init__(self, name):
        path = str(ensure_built(name))
        self.md = read_model_description(path)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages = []

        def logger(env, instance, status, category, message):
            self.messages.append((status, message.decode()))

        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._callbacks.stepFinished = fmi2StepFinishedTYPE()
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=extract(path),
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.slave.instantiate(callbacks=self._callbacks, loggingOn=True)

    def initialise(self):
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()
        self.slave.exitInitializationMode()

    def errors(self):
        return [m for s, m in self.messages if s >= 3]

    def close(self):
        self.slave.freeInstance()


@pytest.fixture
def plant():
    inst = Logged("CmmPlant")
    yield inst
    inst.close()


def test_illegal_call_sequence(plant):
    with pytest.raises(FMICallException, match="fmi2DoStep"):
        plant.slave.doStep(0.0, 2.5e-4)  # before initialisation
    assert any("Illegal call sequence" in m and "fmi2DoStep" in m for m in plant.errors())


def test_unexpected_communication_point(plant):
    plant.initialise()
    plant.slave.doStep(0.0, 2.5e-4)
    with pytest.raises(FMICallException):
        plant.slave.doStep(0.0, 2.5e-4)  # the expected point is 2.5e-4
    assert any("currentCommunicationPoint" in m and "expected 0.00025" in m for m in plant.errors())


def test_step_that_is_not_a_multiple_of_the_solver_step(plant):
    plant.initialise()
    with pytest.raises(FMICallException):
        plant.slave.doStep(0.0, 1e-4)
    assert any("not a positive multiple" in m for m in plant.errors())


@pytest.mark.parametrize("name, value, text", [
    ("carriage_mass", -1.0, "carriage_mass = -1"),
    ("motor_inertia", 0.0, "motor_inertia = 0"),
    ("arm_extension", 1.5, "arm_extension = 1.5"),
    ("arm_extension", -0.1, "arm_extension = -0.1"),
    ("mode1_damping_ratio", 2.0, "mode1_damping_ratio = 2"),
    # a direction, +1 or -1: 0 silently removed the 30.8 Hz mode, 0.5 kept it
    ("direction_mode_direction", 0.0, "direction_mode_direction = 0: expected +1"),
    ("direction_mode_direction", 0.5, "direction_mode_direction = 0.5: expected +1"),
])
def test_out_of_range_values_are_refused(plant, name, value, text):
    plant.slave.setupExperiment(startTime=0.0)
    plant.slave.enterInitializationMode()
    with pytest.raises(FMICallException, match="fmi2SetReal"):
        plant.slave.setReal([plant.vr[name]], [value])
    assert any(text in m for m in plant.errors())


def test_the_direction_modes_direction_takes_either_sign(plant):
    plant.slave.setupExperiment(startTime=0.0)
    plant.slave.enterInitializationMode()
    for value in (-1.0, 1.0):
        plant.slave.setReal([plant.vr["direction_mode_direction"]], [value])
        assert plant.slave.getReal([plant.vr["direction_mode_direction"]]) == [value]
    assert plant.errors() == []


def test_nan_input_is_refused(plant):
    plant.initialise()
    with pytest.raises(FMICallException):
        plant.slave.setReal([plant.vr["motor_torque"]], [float("nan")])
    assert any("must be finite" in m for m in plant.errors())


def test_fixed_parameter_after_initialisation_and_outputs_cannot_be_set(plant):
    plant.initialise()
    with pytest.raises(FMICallException):
        plant.slave.setReal([plant.vr["belt_stiffness"]], [1e6])
    assert any("fixed parameter" in m for m in plant.errors())
    other = Logged("CmmPlant")
    try:
        other.initialise()
        with pytest.raises(FMICallException):
            other.slave.setReal([other.vr["accelerometer"]], [0.0])
        assert any("cannot be set" in m for m in other.errors())
    finally:
        other.close()


def test_servo_refuses_negative_gain():
    servo = Logged("ServoLoop")
    try:
        servo.slave.setupExperiment(startTime=0.0)
        servo.slave.enterInitializationMode()
        with pytest.raises(FMICallException):
            servo.slave.setReal([servo.vr["proportional_gain"]], [-3.0])
        assert any("proportional_gain = -3 must be positive" in m for m in servo.errors())
    finally:
        servo.close()


@pytest.mark.parametrize("name", ["CmmPlant", "ServoLoop"])
def test_exclusive_minimums_are_the_parameters_the_fmu_refuses_at_their_declared_min(name):
    """``exclusive_minimums`` (read from model.c, what the scenario loader checks) names every
    parameter whose setter refuses the min="..." its model description declares, and no other."""
    from cmmvib.fmus.build import exclusive_minimums

    table = exclusive_minimums(name)
    md = read_model_description(str(ensure_built(name)))
    refused, declared = set(), {}
    for v in md.modelVariables:
        if v.causality == "parameter" and v.type == "Real" and v.min not in (None, ""):
            declared[v.name] = (float(v.min), None if v.max in (None, "") else float(v.max))
            inst = Logged(name)  # (an instance that refused a value stays in its error state)
            try:
                inst.slave.setupExperiment(startTime=0.0)
                inst.slave.enterInitializationMode()
                inst.slave.setReal([v.valueReference], [float(v.min)])
            except FMICallException:
                refused.add(v.name)
            finally:
                inst.close()
    assert refused and refused == set(table)
    assert all(table[n] == declared[n] for n in table)  # the same (low, high) as the description
    if name == "CmmPlant":
        assert table["carriage_mass"] == (0.0, 1e4)


def test_fmu_state_get_set_and_serialise_restore_the_trajectory(plant):
    plant.initialise()
    outputs = [plant.vr[n] for n in ("carriage_velocity", "accelerometer", "tip_acceleration")]
    torque = plant.vr["motor_torque"]
    step = 2.5e-4

    def advance(k0, n):
        rows = []
        for k in range(k0, k0 + n):
            plant.slave.setReal([torque], [0.2 * np.sin(30 * k * step)])
            plant.slave.doStep(k * step, step)
            rows.append(plant.slave.getReal(outputs))
        return np.array(rows)

    advance(0, 400)
    state = plant.slave.getFMUstate()
    blob = plant.slave.serializeFMUstate(state)
    first = advance(400, 400)
    plant.slave.setFMUstate(state)
    again = advance(400, 400)
    assert np.array_equal(first, again)
    restored = plant.slave.deSerializeFMUstate(blob)
    plant.slave.setFMUstate(restored)
    third = advance(400, 400)
    assert np.array_equal(first, third)
    plant.slave.freeFMUstate(state)
    plant.slave.freeFMUstate(restored)


def test_corrupt_serialised_state_is_refused(plant):
    plant.initialise()
    state = plant.slave.getFMUstate()
    blob = bytearray(plant.slave.serializeFMUstate(state))
    blob[0] ^= 0xFF
    with pytest.raises(FMICallException):
        plant.slave.deSerializeFMUstate(bytes(blob))
    assert any("not made by this version" in m for m in plant.errors())


def _error_then_restore(plant, advance_error):
    """Save a state, provoke an error, restore the state: the instance steps on as before."""
    plant.initialise()
    plant.slave.doStep(0.0, 2.5e-4)
    state = plant.slave.getFMUstate()
    expected_next = plant.slave.getReal([plant.vr["carriage_velocity"]])
    with pytest.raises(FMICallException):
        advance_error()
    with pytest.raises(FMICallException):  # the instance is in the error state now
        plant.slave.doStep(2.5e-4, 2.5e-4)
    assert any("Illegal call sequence" in m for m in plant.errors())
    plant.slave.setFMUstate(state)  # allowed in the error state (FMI 2.0 section 2.1.3)
    assert plant.slave.getReal([plant.vr["carriage_velocity"]]) == expected_next
    plant.slave.doStep(2.5e-4, 2.5e-4)
    plant.slave.freeFMUstate(state)


def test_a_state_saved_before_an_error_restores_the_instance(plant):
    _error_then_restore(plant, lambda: plant.slave.setReal([plant.vr["arm_extension"]], [2.0]))


def test_a_call_not_supported_is_an_error_that_ends_stepping(plant):
    _error_then_restore(plant, lambda: plant.slave.cancelStep())
    assert any("fmi2CancelStep: not supported" in m for m in plant.errors())


def test_a_status_inquiry_is_answered_with_discard_and_stepping_goes_on(plant):
    # informational, asked by some importers after any step: no status to give (every step
    # completes), and no reason to end the instance
    from fmpy.fmi2 import fmi2LastSuccessfulTime

    plant.initialise()
    plant.slave.doStep(0.0, 2.5e-4)
    raw = plant.slave.dll.fmi2GetRealStatus  # the C function itself: fmpy raises on Discard
    raw.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.POINTER(ctypes.c_double)]
    raw.restype = ctypes.c_int
    assert raw(plant.slave.component, fmi2LastSuccessfulTime, ctypes.byref(ctypes.c_double())) == 2  # fmi2Discard
    plant.slave.doStep(2.5e-4, 2.5e-4)  # still stepping
    assert plant.errors() == [] and any(s == 2 and "status not available" in m for s, m in plant.messages)


def test_a_step_past_the_stop_time_is_refused(plant):
    plant.slave.setupExperiment(startTime=0.0, stopTime=1e-3)
    plant.slave.enterInitializationMode()
    plant.slave.exitInitializationMode()
    for k in range(4):  # up to the stop time exactly, with the rounding of t += h
        plant.slave.doStep(k * 2.5e-4, 2.5e-4)
    with pytest.raises(FMICallException):
        plant.slave.doStep(1e-3, 2.5e-4)
    assert any("passes the stop time 0.001" in m for m in plant.errors())


def test_a_master_adding_up_its_steps_at_a_late_start_time_is_accepted(plant):
    # at t = 1e6 s a master's t += h drifts by more than 1e-3 of the 62.5 us solver step
    start, h = 1e6, 2.5e-4
    plant.slave.setupExperiment(startTime=start)
    plant.slave.enterInitializationMode()
    plant.slave.exitInitializationMode()
    t = start
    for _ in range(2000):
        plant.slave.doStep(t, h)
        t += h
    assert abs(t - (start + 2000 * h)) > 1e-3 * 6.25e-5  # the drift the tolerance must absorb
    with pytest.raises(FMICallException):  # a skipped step is still refused
        plant.slave.doStep(t + h, h)
    assert any("expected" in m for m in plant.errors())


def test_the_model_exchange_states_are_unknown_to_a_co_simulation_build(plant):
    plant.initialise()
    with pytest.raises(FMICallException):
        plant.slave.getReal([110])  # a state of modelExchange.xml
    assert any("unknown value reference 110" in m for m in plant.errors())


def test_a_saved_state_of_another_instance_state_is_refused(plant):
    plant.initialise()
    state = plant.slave.getFMUstate()
    blob = bytearray(plant.slave.serializeFMUstate(state))
    # SavedState: magic, format (uint32), dataSize (uint64), startTime, nSteps, time, state (int)
    offset = 4 + 4 + 8 + 8 + 8 + 8
    saved = int.from_bytes(blob[offset:offset + 4], "little")
    assert saved == 1 << 3  # StepComplete
    for bad in (0, 1 << 7, (1 << 3) | (1 << 2)):  # none, EventMode (model exchange), two at once
        blob[offset:offset + 4] = bad.to_bytes(4, "little")
        with pytest.raises(FMICallException):
            plant.slave.deSerializeFMUstate(bytes(blob))
        assert any(f"instance state {bad}," in m for m in plant.errors())
    plant.slave.freeFMUstate(state)


def test_log_categories_are_checked(plant):
    plant.slave.setDebugLogging(True, ["logEvents", "logStatusWarning", "logStatusError"])
    plant.slave.setDebugLogging(True, [])
    categories = [c.name for c in plant.md.logCategories]
    assert categories == ["logEvents", "logStatusWarning", "logStatusError"]
    plant.slave.setDebugLogging(True, ["nonsense"])  # a warning: the name is ignored
    assert any(s == 1 and "unknown log category nonsense ignored" in m for s, m in plant.messages)
    plant.initialise()  # the instance goes on
    plant.slave.doStep(0.0, 2.5e-4)
    assert plant.errors() == []


@pytest.mark.parametrize("parameters", [{"motor_inertia": 1e-6}, {"belt_damping": 1e6}])
def test_a_drive_too_fast_for_the_solver_step_is_refused_at_initialisation(plant, parameters):
    # inside each parameter's declared range, but the belt's rate is beyond what the fixed
    # RK4 step integrates: refused when initialisation ends, naming the parameters
    plant.slave.setupExperiment(startTime=0.0)
    for name, value in parameters.items():
        plant.slave.setReal([plant.vr[name]], [value])
    plant.slave.enterInitializationMode()
    with pytest.raises(FMICallException):
        plant.slave.exitInitializationMode()
    message = next(m for m in plant.errors() if "too fast for the fixed solver step" in m)
    assert all(f"{name} = {value:g}" in message for name, value in parameters.items())


def _plant_with_belt_rate(rate):
    """A plant in initialisation mode whose undamped belt has h sqrt(k mu) = `rate` (the
    fixed step h = 62.5 us, mu = r^2 / J + 1 / m with the nominal radius and mass and half
    the nominal inertia, so that the stiffness stays inside its declared range)."""
    h, mu = 6.25e-5, 0.02 ** 2 / 1e-4 + 1 / 15.0
    plant = Logged("CmmPlant")
    plant.slave.setupExperiment(startTime=0.0)
    plant.slave.setReal([plant.vr["belt_stiffness"], plant.vr["belt_damping"], plant.vr["motor_inertia"]],
                        [(rate / h) ** 2 / mu, 0.0, 1e-4])
    plant.slave.enterInitializationMode()
    return plant


def test_the_drive_check_matches_where_the_integration_diverges():
    # the limit the check enforces (h |lambda| <= 2.5) against the fixed step's own
    # behaviour: RK4's amplification R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24 of an undamped
    # belt (z = i h w) stays within the unit circle at 2.4 and leaves it at 2.9 (2.83 is
    # the edge); the plant integrates at 2.4 and refuses 2.9
    def amplification(z):
        return abs(1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24)

    assert amplification(2.4j) <= 1.0 < amplification(2.9j)
    for rate, accepted in ((2.4, True), (2.9, False)):
        plant = _plant_with_belt_rate(rate)
        try:
            if not accepted:
                with pytest.raises(FMICallException):
                    plant.slave.exitInitializationMode()
                assert any("too fast for the fixed solver step" in m for m in plant.errors())
                continue
            plant.slave.exitInitializationMode()
            plant.slave.setReal([plant.vr["motor_torque"]], [1.0])
            for k in range(200):
                plant.slave.doStep(k * 2.5e-4, 2.5e-4)
            velocity = plant.slave.getReal([plant.vr["carriage_velocity"]])[0]
            assert np.isfinite(velocity) and velocity > 0.0
        finally:
            plant.close()


def test_the_stop_time_absorbs_the_rounding_of_the_masters_sum(plant):
    # 9 steps of 0.25 ms to a stop time of 2.25 ms: the model's 36 solver steps of
    # 62.5 us land 4e-19 s past the double 2.25e-3; the step that ends there is accepted
    plant.slave.setupExperiment(startTime=0.0, stopTime=2.25e-3)
    plant.slave.enterInitializationMode()
    plant.slave.exitInitializationMode()
    t = 0.0
    for _ in range(9):
        plant.slave.doStep(t, 2.5e-4)
        t += 2.5e-4
    assert plant.errors() == []


def test_the_tolerance_never_accepts_a_point_a_solver_step_off_at_late_times(plant):
    # at t = 1e7 s, 1e-11 of the time would be 1e-4 s, more than a solver step: capped
    start = 1e7
    plant.slave.setupExperiment(startTime=start)
    plant.slave.enterInitializationMode()
    plant.slave.exitInitializationMode()
    plant.slave.doStep(start, 2.5e-4)
    with pytest.raises(FMICallException):
        plant.slave.doStep(start + 2.5e-4 + 6.25e-5, 2.5e-4)
    assert any("currentCommunicationPoint" in m for m in plant.errors())


@pytest.mark.parametrize("rate, accepted", [(2.49, True), (2.51, False)])
def test_the_drive_check_refuses_at_its_edge(rate, accepted):
    plant = _plant_with_belt_rate(rate)
    try:
        if accepted:
            plant.slave.exitInitializationMode()
        else:
            with pytest.raises(FMICallException):
                plant.slave.exitInitializationMode()
    finally:
        plant.close()


@pytest.mark.parametrize("categories, shown", [([], True), (["logEvents"], True), (["logStatusError"], False)])
def test_the_direction_switch_is_an_event_logged_only_under_log_events(plant, categories, shown):
    plant.slave.setDebugLogging(True, categories)
    plant.initialise()
    plant.slave.setReal([plant.vr["motor_torque"]], [-0.5])  # the carriage starts in -X
    for k in range(40):
        plant.slave.doStep(k * 2.5e-4, 2.5e-4)
    events = [m for s, m in plant.messages if s == 0 and "travel direction +1 -> -1" in m]
    assert (len(events) == 1) == shown and len(events) <= 1


def test_a_step_too_long_for_the_solver_step_count_is_refused(plant):
    # 1e20 s is 1.6e24 solver steps: converted to the 64-bit count it was undefined
    # behaviour, in practice 0 steps, and the FMU answered fmi2OK without advancing
    plant.initialise()
    with pytest.raises(FMICallException, match="fmi2DoStep"):
        plant.slave.doStep(0.0, 1e20)
    assert any("too long" in m for m in plant.errors())
    other = Logged("CmmPlant")
    try:
        other.initialise()
        other.slave.doStep(0.0, 1.0)  # a long step that fits is taken (16000 solver steps)
        other.slave.doStep(1.0, 2.5e-4)
    finally:
        other.close()


def test_a_refused_serialised_state_leaves_the_state_it_was_to_overwrite(plant):
    # De-serialising into an existing FMU state wrote the bytes into it before checking them:
    # a corrupt blob destroyed a good saved state, and the error it caused could no longer
    # be recovered from by restoring that state.
    plant.initialise()
    plant.slave.doStep(0.0, 2.5e-4)
    state = plant.slave.getFMUstate()
    expected = plant.slave.getReal([plant.vr["carriage_velocity"]])
    broken = bytearray(plant.slave.serializeFMUstate(state))
    broken[0] ^= 0xFF
    with pytest.raises(FMICallException, match="fmi2DeSerializeFMUstate"):
        plant.slave.deSerializeFMUstate(bytes(broken), state)
    plant.slave.setFMUstate(state)  # the error state allows it, and the state is intact
    assert plant.slave.getReal([plant.vr["carriage_velocity"]]) == expected
    plant.slave.doStep(2.5e-4, 2.5e-4)
    plant.slave.freeFMUstate(state)


def test_the_direction_switch_is_logged_at_the_time_of_the_switch(plant):
    # The log gave the start of the 62.5 us solver step whose end state switched (t = 0.000875 s
    # for a switch read at 0.0009375 s, with that point's carriage speed); model exchange logs
    # the time of the completed step: the two builds disagreed by a solver step.
    import re

    plant.slave.setDebugLogging(True, ["logEvents"])
    plant.initialise()
    plant.slave.setReal([plant.vr["motor_torque"]], [-0.5])
    h = 6.25e-5
    for k in range(400):
        plant.slave.doStep(k * h, h)
        if plant.slave.getReal([plant.vr["travel_direction"]])[0] < 0.0:
            break
    switched_at = (k + 1) * h
    logged = [float(re.search(r"at t = ([0-9.e+-]+) s", m).group(1)) for s, m in plant.messages
              if "travel direction +1 -> -1" in m]
    assert logged == [pytest.approx(switched_at, abs=1e-9)]


def test_a_master_passing_the_difference_of_its_points_at_a_late_start_is_accepted(plant):
    # A master that computes its points as t0 + k h and passes each step as the difference of
    # two of them: at t = 1e6 s the difference is 2.4999992e-4 s, 1.2e-6 of a solver step off
    # 4 solver steps; the step-size check allowed 1e-6 and refused the second step, though
    # the step ends on the point the next call starts from, within the communication point's
    # tolerance. A step that does not end on the solver grid is still refused.
    start, h = 1e6, 2.5e-4
    plant.slave.setupExperiment(startTime=start)
    plant.slave.enterInitializationMode()
    plant.slave.exitInitializationMode()
    for k in range(2000):
        t, t_next = start + k * h, start + (k + 1) * h
        plant.slave.doStep(t, t_next - t)
    assert plant.errors() == []
    with pytest.raises(FMICallException):
        plant.slave.doStep(start + 2000 * h, 1e-4)
    assert any("not a positive multiple" in m for m in plant.errors())
