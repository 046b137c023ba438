"""Bad use of the FMUs gets an FMI error status and a log message, never a crash;
FMU state get/set/serialise restores a simulation exactly."""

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
])
def test_out_of_range_values_are_refused(plant, name, value, text):
    plant.slave.setupExperiment(startTime=0.0)
    plant.slave.enterInitializationMode()
    with pytest.raises(FMICallException, match="fmi2SetReal"):
        plant.slave.setReal([plant.vr[name]], [value])
    assert any(text in m for m in plant.errors())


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
