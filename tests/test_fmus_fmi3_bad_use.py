"""Bad use of the FMI 3.0 builds gets an FMI error status and a log message, never a crash
(the FMI 3.0 counterpart of test_fmus_bad_use.py); FMU state get/set/serialise restores
a simulation exactly; each build refuses the interface it does not declare."""

import ctypes

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Model, FMU3Slave

from cmmvib.fmus.build import ensure_built


class Logged3:
    """An FMI 3.0 instance (co-simulation or model exchange) whose log messages are collected."""

    def __init__(self, name, interface="cs", instantiate=True, **options):
        path = str(ensure_built(name, fmi_version=3, interface=interface))
        self.md = read_model_description(path)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages = []
        identifier = (self.md.coSimulation or self.md.modelExchange).modelIdentifier
        cls = FMU3Slave if interface == "cs" else FMU3Model
        self.fmu = cls(guid=self.md.guid, unzipDirectory=extract(path), modelIdentifier=identifier,
                       instanceName=name)
        if instantiate:
            self.fmu.instantiate(loggingOn=True, logMessage=self.log, **options)

    def log(self, env, status, category, message):
        self.messages.append((status, message.decode()))

    def initialise(self):
        self.fmu.enterInitializationMode(startTime=0.0)
        self.fmu.exitInitializationMode()

    def errors(self):
        return [m for s, m in self.messages if s >= 3]

    def close(self):
        self.fmu.freeInstance()


@pytest.fixture
def plant():
    inst = Logged3("CmmPlant")
    yield inst
    inst.close()


@pytest.fixture
def plant_me():
    inst = Logged3("CmmPlant", "me")
    yield inst
    inst.close()


def test_illegal_call_sequence(plant):
    with pytest.raises(FMICallException, match="fmi3DoStep"):
        plant.fmu.doStep(0.0, 2.5e-4)  # before initialisation
    assert any("Illegal call sequence" in m and "fmi3DoStep" in m for m in plant.errors())


def test_unexpected_communication_point(plant):
    plant.initialise()
    plant.fmu.doStep(0.0, 2.5e-4)
    with pytest.raises(FMICallException):
        plant.fmu.doStep(0.0, 2.5e-4)  # the expected point is 2.5e-4
    assert any("currentCommunicationPoint" in m and "expected 0.00025" in m for m in plant.errors())


def test_step_that_is_not_a_multiple_of_the_solver_step(plant):
    plant.initialise()
    with pytest.raises(FMICallException):
        plant.fmu.doStep(0.0, 1e-4)
    assert any("not a positive multiple" in m for m in plant.errors())


def test_out_of_range_nan_and_fixed_parameters_are_refused():
    inst = Logged3("CmmPlant")
    try:
        inst.fmu.enterInitializationMode(startTime=0.0)
        with pytest.raises(FMICallException, match="fmi3SetFloat64"):
            inst.fmu.setFloat64([inst.vr["carriage_mass"]], [-1.0])
        assert any("fmi3SetFloat64: carriage_mass = -1 is out of its range" in m for m in inst.errors())
    finally:
        inst.close()
    for name, value, text in (("motor_torque", float("nan"), "must be finite"),
                              ("belt_stiffness", 1e6, "fixed parameter"),
                              ("accelerometer", 0.0, "cannot be set")):
        inst = Logged3("CmmPlant")
        try:
            inst.initialise()
            with pytest.raises(FMICallException):
                inst.fmu.setFloat64([inst.vr[name]], [value])
            assert any(text in m for m in inst.errors()), name
        finally:
            inst.close()


def test_time_is_readable_and_not_settable_and_counts_must_match(plant):
    plant.initialise()
    plant.fmu.doStep(0.0, 5e-4)
    assert plant.fmu.getFloat64([0]) == [5e-4]
    with pytest.raises(FMICallException):
        plant.fmu.setFloat64([0], [1.0])
    assert any("independent variable time" in m for m in plant.errors())
    other = Logged3("CmmPlant")
    try:
        other.initialise()
        vrs = (ctypes.c_uint * 2)(other.vr["motor_speed"], other.vr["accelerometer"])
        values = (ctypes.c_double * 2)()
        with pytest.raises(FMICallException):
            other.fmu.fmi3GetFloat64(other.fmu.component, vrs, 2, values, 1)
        assert any("1 values for 2 value references" in m for m in other.errors())
    finally:
        other.close()


def test_each_build_refuses_the_interface_it_does_not_declare():
    cs = Logged3("CmmPlant", "cs", instantiate=False)
    with pytest.raises(Exception, match="Failed to instantiate"):
        FMU3Model.instantiate(cs.fmu, logMessage=cs.log)
    assert any("this build of CmmPlant is for co-simulation only" in m for m in cs.errors())
    me = Logged3("CmmPlant", "me", instantiate=False)
    with pytest.raises(Exception, match="Failed to instantiate"):
        FMU3Slave.instantiate(me.fmu, logMessage=me.log)
    assert any("this build of CmmPlant is for model exchange only" in m for m in me.errors())
    event = Logged3("CmmPlant", "cs", instantiate=False)
    with pytest.raises(Exception, match="Failed to instantiate"):
        event.fmu.instantiate(eventModeUsed=True, logMessage=event.log)
    assert any("eventModeUsed must be false" in m for m in event.errors())


def test_wrong_instantiation_token_is_refused():
    inst = Logged3("ServoLoop", instantiate=False)
    inst.fmu.guid = "{00000000-0000-0000-0000-000000000000}"
    with pytest.raises(Exception, match="Failed to instantiate"):
        inst.fmu.instantiate(logMessage=inst.log)
    assert any("wrong instantiation token" in m for m in inst.errors())


def test_model_exchange_call_sequence_and_state_count(plant_me):
    with pytest.raises(FMICallException, match="fmi3SetContinuousStates"):
        plant_me.fmu.setContinuousStates((ctypes.c_double * 16)(), 16)  # before initialisation
    assert any("Illegal call sequence" in m and "fmi3SetContinuousStates" in m for m in plant_me.errors())
    other = Logged3("CmmPlant", "me")
    try:
        other.initialise()
        other.fmu.updateDiscreteStates()
        other.fmu.enterContinuousTimeMode()
        with pytest.raises(FMICallException):
            other.fmu.setContinuousStates((ctypes.c_double * 15)(), 15)
        assert any("15 continuous states given, CmmPlant has 16" in m for m in other.errors())
    finally:
        other.close()
    stepping = Logged3("CmmPlant", "me")
    try:
        stepping.initialise()
        with pytest.raises(FMICallException, match="fmi3DoStep"):
            stepping.fmu.fmi3DoStep(stepping.fmu.component, 0.0, 2.5e-4, True, None, None, None, None)
        assert any("model exchange only" in m for m in stepping.errors())
    finally:
        stepping.close()


def test_step_event_requests_event_mode_and_switches_direction(plant_me):
    """A carriage speed beyond the threshold in the other direction is a step event:
    fmi3CompletedIntegratorStep asks for Event Mode, fmi3UpdateDiscreteStates switches."""
    fmu, vr = plant_me.fmu, plant_me.vr
    plant_me.initialise()
    fmu.updateDiscreteStates()
    fmu.enterContinuousTimeMode()
    x = (ctypes.c_double * 16)()
    fmu.getContinuousStates(x, 16)
    assert fmu.getFloat64([vr["travel_direction"]]) == [1.0]
    assert fmu.completedIntegratorStep() == (False, False)
    x[3] = -0.01  # carriage velocity -10 mm/s, threshold 1 mm/s
    fmu.setContinuousStates(x, 16)
    assert fmu.completedIntegratorStep() == (True, False)
    fmu.enterEventMode()
    need_update, terminate, _, values_changed, time_event, _ = fmu.updateDiscreteStates()
    assert (need_update, terminate, values_changed, time_event) == (False, False, False, False)
    assert fmu.getFloat64([vr["travel_direction"]]) == [-1.0]
    fmu.enterContinuousTimeMode()
    assert fmu.completedIntegratorStep() == (False, False)


def test_fmu_state_get_set_and_serialise_restore_the_trajectory(plant):
    plant.initialise()
    outputs = [plant.vr[n] for n in ("carriage_velocity", "accelerometer", "tip_acceleration")]
    torque = plant.vr["motor_torque"]
    step = 2.5e-4

    def advance(k0, n):
        rows = []
        for k in range(k0, k0 + n):
            plant.fmu.setFloat64([torque], [0.2 * np.sin(30 * k * step)])
            plant.fmu.doStep(k * step, step)
            rows.append(plant.fmu.getFloat64(outputs))
        return np.array(rows)

    advance(0, 400)
    state = plant.fmu.getFMUState()
    blob = plant.fmu.serializeFMUState(state)
    first = advance(400, 400)
    plant.fmu.setFMUState(state)
    again = advance(400, 400)
    assert np.array_equal(first, again)
    restored = plant.fmu.deserializeFMUState(blob)
    plant.fmu.setFMUState(restored)
    assert np.array_equal(first, advance(400, 400))
    plant.fmu.freeFMUState(state)
    plant.fmu.freeFMUState(restored)
    broken = bytearray(blob)
    broken[0] ^= 0xFF
    with pytest.raises(FMICallException):
        plant.fmu.deserializeFMUState(bytes(broken))
    assert any("not made by this version" in m for m in plant.errors())


def test_fmi3_a_state_saved_before_an_error_restores_the_instance(plant):
    plant.initialise()
    plant.fmu.doStep(0.0, 2.5e-4)
    state = plant.fmu.getFMUState()
    velocity = [plant.vr["carriage_velocity"]]
    before = plant.fmu.getFloat64(velocity)
    with pytest.raises(FMICallException):
        plant.fmu.enterConfigurationMode()  # not supported: an error
    assert any("fmi3EnterConfigurationMode: not supported" in m for m in plant.errors())
    with pytest.raises(FMICallException):  # the instance is in the error state
        plant.fmu.doStep(2.5e-4, 2.5e-4)
    plant.fmu.setFMUState(state)  # allowed in the error state
    assert plant.fmu.getFloat64(velocity) == before
    plant.fmu.doStep(2.5e-4, 2.5e-4)
    plant.fmu.freeFMUState(state)


def test_fmi3_a_step_past_the_stop_time_is_refused(plant):
    plant.fmu.enterInitializationMode(startTime=0.0, stopTime=5e-4)
    plant.fmu.exitInitializationMode()
    plant.fmu.doStep(0.0, 2.5e-4)
    plant.fmu.doStep(2.5e-4, 2.5e-4)
    with pytest.raises(FMICallException):
        plant.fmu.doStep(5e-4, 2.5e-4)
    assert any("passes the stop time 0.0005" in m for m in plant.errors())


def test_fmi3_states_unknown_to_co_simulation_and_log_categories_checked(plant):
    plant.fmu.setDebugLogging(True, ["logEvents"])
    assert [c.name for c in plant.md.logCategories] == ["logEvents", "logStatusWarning", "logStatusError"]
    plant.initialise()
    with pytest.raises(FMICallException):
        plant.fmu.getFloat64([205])  # a derivative of modelExchange.xml
    assert any("unknown value reference 205" in m for m in plant.errors())
    other = Logged3("CmmPlant")
    try:
        other.fmu.setDebugLogging(True, ["logEverything"])  # a warning: ignored
        assert any(s == 1 and "unknown log category logEverything ignored" in m for s, m in other.messages)
        other.initialise()
        other.fmu.doStep(0.0, 2.5e-4)
        assert other.errors() == []
    finally:
        other.close()


def test_fmi3_model_exchange_outputs_depend_on_the_states():
    md = read_model_description(str(ensure_built("CmmPlant", fmi_version=3, interface="me")))
    states = {d.variable.derivative.valueReference for d in md.derivatives}
    assert len(states) == 16
    for output in md.outputs:
        vrs = {d.valueReference for d in output.dependencies}
        assert states <= vrs, output.variable.name
    acceleration = next(o for o in md.outputs if o.variable.name == "carriage_acceleration")
    assert "disturbance_force" in {d.name for d in acceleration.dependencies}
    assert "motor_torque" not in {d.name for d in acceleration.dependencies}


def test_the_drive_check_is_for_the_co_simulation_step_only():
    # belt damping 2e4 N s/m is beyond what the fixed 62.5 us RK4 step integrates
    # (co-simulation refuses it); in model exchange the importer's integrator takes the step
    for interface, refused in (("cs", True), ("me", False)):
        plant = Logged3("CmmPlant", interface)
        try:
            plant.fmu.setFloat64([plant.vr["belt_damping"]], [2e4])
            plant.fmu.enterInitializationMode(startTime=0.0)
            if refused:
                with pytest.raises(FMICallException):
                    plant.fmu.exitInitializationMode()
                assert any("too fast for the fixed solver step" in m for m in plant.errors())
            else:
                plant.fmu.exitInitializationMode()
                assert plant.errors() == []
        finally:
            plant.close()


def test_fmi3_the_stop_time_absorbs_rounding_and_a_late_start_accepts_the_masters_sum(plant):
    plant.fmu.enterInitializationMode(startTime=0.0, stopTime=2.25e-3)
    plant.fmu.exitInitializationMode()
    t = 0.0
    for _ in range(9):
        plant.fmu.doStep(t, 2.5e-4)
        t += 2.5e-4
    late = Logged3("CmmPlant")
    try:
        start = 1e6
        late.fmu.enterInitializationMode(startTime=start)
        late.fmu.exitInitializationMode()
        t = start
        for _ in range(2000):
            late.fmu.doStep(t, 2.5e-4)
            t += 2.5e-4
        assert late.errors() == []
    finally:
        late.close()
    assert plant.errors() == []


def test_fmi3_a_saved_state_of_another_instance_state_is_refused(plant):
    plant.initialise()
    state = plant.fmu.getFMUState()
    blob = bytearray(plant.fmu.serializeFMUState(state))
    offset = 4 + 4 + 8 + 8 + 8 + 8  # magic, format, dataSize, startTime, nSteps, time
    assert int.from_bytes(blob[offset:offset + 4], "little") == 1 << 3  # Step Mode
    for bad in (0, 1 << 7, (1 << 3) | (1 << 2)):
        blob[offset:offset + 4] = bad.to_bytes(4, "little")
        with pytest.raises(FMICallException):
            plant.fmu.deserializeFMUState(bytes(blob))
        assert any(f"instance state {bad}," in m for m in plant.errors())
    plant.fmu.freeFMUState(state)


def test_fmi2_model_exchange_outputs_depend_on_the_states():
    md = read_model_description(str(ensure_built("CmmPlant", interface="me")))
    states = {d.variable.derivative.name for d in md.derivatives}
    assert len(states) == 16
    for output in md.outputs:
        assert states <= {d.name for d in output.dependencies}, output.variable.name


def test_fmi3_a_step_too_long_for_the_solver_step_count_is_refused(plant):
    # 1e20 s: 1.6e24 solver steps, more than a 64-bit count holds; was fmi3OK with no step taken
    plant.initialise()
    with pytest.raises(FMICallException, match="fmi3DoStep"):
        plant.fmu.doStep(0.0, 1e20)
    assert any("too long" in m for m in plant.errors())


def test_fmi3_model_exchange_refuses_a_time_beyond_the_solver_step_count(plant_me):
    # the noise index of a time past 2^53 solver steps (5.6e11 s) cannot be formed: refused,
    # not converted with undefined behaviour
    plant_me.initialise()
    with pytest.raises(FMICallException, match="fmi3SetTime"):
        plant_me.fmu.setTime(1e30)
    assert any("fmi3SetTime" in m and "solver steps" in m for m in plant_me.errors())


def test_fmi3_a_refused_serialised_state_leaves_the_state_it_was_to_overwrite(plant):
    # a corrupt blob de-serialised into an existing FMU state destroyed that state
    plant.initialise()
    plant.fmu.doStep(0.0, 2.5e-4)
    state = plant.fmu.getFMUState()
    expected = plant.fmu.getFloat64([plant.vr["carriage_velocity"]])
    broken = bytearray(plant.fmu.serializeFMUState(state))
    broken[0] ^= 0xFF
    with pytest.raises(FMICallException, match="fmi3DeserializeFMUState"):
        plant.fmu.deserializeFMUState(bytes(broken), state)
    plant.fmu.setFMUState(state)
    assert plant.fmu.getFloat64([plant.vr["carriage_velocity"]]) == expected
    plant.fmu.doStep(2.5e-4, 2.5e-4)
    plant.fmu.freeFMUState(state)


def test_fmi3_model_exchange_declares_which_outputs_depend_on_time():
    # With the states and inputs held, the accelerometer changes with the time the importer
    # sets (its noise sample is indexed by time): in model exchange time is a known, and the
    # description must list it (value reference 0) among the accelerometer's dependencies. It
    # listed only the inputs and states, telling an importer the output could be cached.
    inst = Logged3("CmmPlant", "me")
    try:
        md = inst.md
        inst.initialise()
        inst.fmu.updateDiscreteStates()
        inst.fmu.enterContinuousTimeMode()
        x = (ctypes.c_double * 16)(*np.linspace(1e-4, 2e-3, 16))
        inst.fmu.setContinuousStates(x, 16)
        changes = {}
        for output in md.outputs:
            vr = [output.variable.valueReference]
            inst.fmu.setTime(0.01)
            before = inst.fmu.getFloat64(vr)
            inst.fmu.setTime(0.02)
            changes[output.variable.name] = inst.fmu.getFloat64(vr) != before
        declared = {o.variable.name: 0 in {d.valueReference for d in o.dependencies} for o in md.outputs}
        assert changes["accelerometer"]
        assert declared == changes
    finally:
        inst.close()


def test_fmi3_a_master_passing_the_difference_of_its_points_at_a_late_start_is_accepted(plant):
    # at t = 1e6 s, (t0 + (k+1) h) - (t0 + k h) is 1.2e-6 of a solver step off a whole number
    # of them: it was refused as not a multiple, at the second step
    start, h = 1e6, 2.5e-4
    plant.fmu.enterInitializationMode(startTime=start)
    plant.fmu.exitInitializationMode()
    for k in range(2000):
        t, t_next = start + k * h, start + (k + 1) * h
        plant.fmu.doStep(t, t_next - t)
    assert plant.errors() == []
    with pytest.raises(FMICallException):
        plant.fmu.doStep(start + 2000 * h, 1e-4)
    assert any("not a positive multiple" in m for m in plant.errors())
