"""A minimal, independent driver of the ServoLoop + CmmPlant FMUs through FMPy.

Used by the FMU tests so that they do not depend on the runner under test.
The exchange is Gauss-Seidel in the order the model descriptions declare:
the plant's outputs do not depend directly on its inputs, the servo's torque
depends directly on its speed input; so at each communication step the
plant's speed goes to the servo, the servo's torque (for that speed) goes to
the plant, then both step. The velocity command is held for ``hold_steps``
communication steps (the controller's D/A at 400 Hz by default).
"""

from dataclasses import dataclass

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from cmmvib.fmus.build import ensure_built

PLANT_OUTPUTS = ("motor_speed", "carriage_position", "carriage_velocity", "carriage_acceleration",
                 "tip_acceleration", "accelerometer")


def default_parameters(name):
    md = read_model_description(str(ensure_built(name)))
    return {v.name: (int(v.start) if v.type == "Integer" else float(v.start))
            for v in md.modelVariables if v.causality == "parameter"}


class Instance:
    def __init__(self, name, parameters=None, start_inputs=None):
        path = str(ensure_built(name))
        self.md = read_model_description(path)
        self.unzip_dir = extract(path)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip_dir,
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.slave.instantiate()
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()
        for key, value in {**(parameters or {}), **(start_inputs or {})}.items():
            self.set(key, value)
        self.slave.exitInitializationMode()

    def set(self, name, value):
        if self.types[name] == "Integer":
            self.slave.setInteger([self.vr[name]], [int(value)])
        else:
            self.slave.setReal([self.vr[name]], [float(value)])

    def get(self, names):
        return self.slave.getReal([self.vr[n] for n in names])

    def close(self):
        self.slave.terminate()
        self.slave.freeInstance()


@dataclass
class PairResult:
    time: np.ndarray          # [s], at every communication step
    command: np.ndarray       # [V]
    outputs: dict             # plant output name -> ndarray

    def sampled(self, name, every):
        return self.outputs[name][::every]


def run_pair(command, duration, plant_parameters=None, servo_parameters=None, step=2.5e-4, hold_steps=10,
             plant_inputs=None):
    """Simulate servo + plant; ``command(t)`` gives the velocity command [V]."""
    plant = Instance("CmmPlant", plant_parameters, plant_inputs)
    servo = Instance("ServoLoop", servo_parameters)
    n = int(round(duration / step))
    out = np.zeros((n, len(PLANT_OUTPUTS)))
    cmd = np.zeros(n)
    t = np.arange(n) * step
    pv = [plant.vr[k] for k in PLANT_OUTPUTS]
    vr_cmd, vr_speed, vr_torque = servo.vr["velocity_command"], servo.vr["motor_speed"], servo.vr["motor_torque"]
    vr_plant_torque = plant.vr["motor_torque"]
    u = 0.0
    try:
        for k in range(n):
            if k % hold_steps == 0:
                u = float(command(t[k]))
                servo.slave.setReal([vr_cmd], [u])
            y = plant.slave.getReal(pv)
            out[k] = y
            cmd[k] = u
            servo.slave.setReal([vr_speed], [y[0]])
            torque = servo.slave.getReal([vr_torque])[0]
            plant.slave.setReal([vr_plant_torque], [torque])
            servo.slave.doStep(t[k], step)
            plant.slave.doStep(t[k], step)
    finally:
        plant.close()
        servo.close()
    return PairResult(time=t, command=cmd, outputs={k: out[:, i] for i, k in enumerate(PLANT_OUTPUTS)})
