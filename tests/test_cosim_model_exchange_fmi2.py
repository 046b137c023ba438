"""The FMI 2.0 model-exchange build of CmmPlant through fmpy's FMU2Model: the call sequence,
the state count, the step event and the FMU state, as an importer other than cmmvib sees them."""

import ctypes

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Model, FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2StepFinishedTYPE)
from fmpy.fmi1 import calloc, free

from cmmvib.fmus.build import ensure_built


class Logged2:
    def __init__(self, cls=FMU2Model):
        path = str(ensure_built("CmmPlant", interface="me"))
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
        self.fmu = cls(guid=self.md.guid, unzipDirectory=extract(path),
                       modelIdentifier=self.md.modelExchange.modelIdentifier, instanceName="me2")

    def instantiate(self):
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        return self

    def to_continuous_time(self):
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        assert self.fmu.newDiscreteStates()[0] is False  # no further update needed
        self.fmu.enterContinuousTimeMode()

    def errors(self):
        return [m for s, m in self.messages if s >= 3]


@pytest.fixture
def me():
    inst = Logged2().instantiate()
    yield inst
    inst.fmu.freeInstance()


def test_me_build_refuses_co_simulation():
    inst = Logged2(FMU2Slave)
    with pytest.raises(Exception, match="Failed to instantiate"):
        inst.fmu.instantiate(callbacks=inst._callbacks, loggingOn=True)
    assert any("this build of CmmPlant is for model exchange only" in m for m in inst.errors())


def test_call_sequence_and_state_count(me):
    x = (ctypes.c_double * 16)()
    with pytest.raises(FMICallException):
        me.fmu.setContinuousStates(x, 16)  # before initialisation
    assert any("Illegal call sequence" in m and "fmi2SetContinuousStates" in m for m in me.errors())
    other = Logged2().instantiate()
    try:
        other.to_continuous_time()
        with pytest.raises(FMICallException):
            other.fmu.setContinuousStates((ctypes.c_double * 15)(), 15)
        assert any("15 continuous states given, CmmPlant has 16" in m for m in other.errors())
    finally:
        other.fmu.freeInstance()
    stepping = Logged2().instantiate()
    try:
        stepping.to_continuous_time()
        do_step = stepping.fmu.dll.fmi2DoStep
        status = do_step(ctypes.c_void_p(stepping.fmu.component), ctypes.c_double(0.0), ctypes.c_double(2.5e-4), 1)
        assert status == 3  # fmi2Error
        assert any("Illegal call sequence" in m and "fmi2DoStep" in m for m in stepping.errors())
    finally:
        stepping.fmu.freeInstance()


def test_step_event_and_derivatives(me):
    me.to_continuous_time()
    x = (ctypes.c_double * 16)()
    me.fmu.getContinuousStates(x, 16)
    x[1], x[3] = 2.0, -0.01  # motor speed, carriage velocity beyond the -1 mm/s threshold
    me.fmu.setContinuousStates(x, 16)
    dx = (ctypes.c_double * 16)()
    me.fmu.getDerivatives(dx, 16)
    assert dx[0] == 2.0 and dx[2] == -0.01  # the kinematic rows: der(angle) = speed, der(x) = v
    assert me.fmu.completedIntegratorStep() == (True, False)
    me.fmu.enterEventMode()
    assert me.fmu.newDiscreteStates()[:2] == (False, False)
    assert me.fmu.getReal([me.vr["travel_direction"]]) == [-1.0]
    me.fmu.enterContinuousTimeMode()
    assert me.fmu.completedIntegratorStep() == (False, False)


def test_fmu_state_restores_time_and_states(me):
    me.to_continuous_time()
    x = (ctypes.c_double * 16)(*np.linspace(0.001, 0.016, 16))
    me.fmu.setTime(0.5)
    me.fmu.setContinuousStates(x, 16)
    state = me.fmu.getFMUstate()
    me.fmu.setTime(0.75)
    me.fmu.setContinuousStates((ctypes.c_double * 16)(), 16)
    me.fmu.setFMUstate(state)
    back = (ctypes.c_double * 16)()
    me.fmu.getContinuousStates(back, 16)
    assert list(back) == list(x)
    assert me.fmu.getReal([me.vr["motor_speed"]]) == [x[1]]
    me.fmu.freeFMUstate(state)


def test_fmi2_and_fmi3_me_descriptions_declare_the_same_states():
    """Both generated from modelExchange.xml: the same derivatives of the same states, in
    the same order (the FMI 3.0 order is checked against the binary in test_fmus_fmi3_builds)."""
    md2 = read_model_description(str(ensure_built("CmmPlant", interface="me")))
    md3 = read_model_description(str(ensure_built("CmmPlant", fmi_version=3, interface="me")))

    def states(md):
        return [(d.variable.name, d.variable.valueReference, d.variable.derivative.name,
                 d.variable.derivative.valueReference) for d in md.derivatives]

    assert states(md2) == states(md3) and len(states(md2)) == 16
    assert md2.numberOfEventIndicators == 0
    reals2 = {v.name: (v.valueReference, v.causality) for v in md2.modelVariables}
    reals3 = {v.name: (v.valueReference, v.causality) for v in md3.modelVariables}  # time too
    assert reals2 == reals3


def test_a_time_beyond_the_solver_step_count_is_refused(me):
    # 1e30 s is 1.6e34 solver steps: the noise index was converted with undefined behaviour
    me.to_continuous_time()
    with pytest.raises(Exception, match="fmi2SetTime"):
        me.fmu.setTime(1e30)
    assert any("fmi2SetTime" in m and "solver steps" in m for m in me.errors())


def test_fmi2_model_exchange_declares_which_outputs_depend_on_time(me):
    # As in the FMI 3.0 build: with the states and inputs held, the accelerometer changes with
    # the time the importer sets (its noise sample is indexed by time), and FMI 2.0 lists the
    # independent variable among an output's knowns too. The description declared no
    # independent variable, so that the accelerometer's dependencies (the states only) told an
    # importer it could cache the output across time; FMI 2.0 lets an FMU declare `time`
    # (causality "independent") and list its index.
    me.to_continuous_time()
    me.fmu.setContinuousStates((ctypes.c_double * 16)(*np.linspace(1e-4, 2e-3, 16)), 16)
    time = [v for v in me.md.modelVariables if v.causality == "independent"]
    assert [v.name for v in time] == ["time"]
    changes = {}
    for output in me.md.outputs:
        vr = [output.variable.valueReference]
        me.fmu.setTime(0.01)
        before = me.fmu.getReal(vr)
        me.fmu.setTime(0.02)
        changes[output.variable.name] = me.fmu.getReal(vr) != before
    declared = {o.variable.name: time[0] in o.dependencies for o in me.md.outputs}
    assert changes["accelerometer"]
    assert declared == changes
    assert me.fmu.getReal([time[0].valueReference]) == [0.02]  # read as in FMI 3.0; set by fmi2SetTime only
    with pytest.raises(FMICallException):
        me.fmu.setReal([time[0].valueReference], [0.03])
    assert any("independent variable time" in m for m in me.errors())
