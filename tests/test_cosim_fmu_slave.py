"""FmuSlave against the project's FMUs: model description, raw calls, errors."""

import math
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from cmmvib.cosim.errors import FmuError
from cmmvib.cosim.fmu_slave import FmuSlave
from cmmvib.fmus.build import ensure_built


def _xml_variables(fmu):
    with zipfile.ZipFile(fmu) as archive:
        root = ET.fromstring(archive.read("modelDescription.xml"))
    variables = root.find("ModelVariables").findall("ScalarVariable")
    outputs = {}
    for unknown in root.find("ModelStructure").find("Outputs"):
        deps = unknown.get("dependencies")
        outputs[variables[int(unknown.get("index")) - 1].get("name")] = (
            None if deps is None else [variables[int(i) - 1].get("name") for i in deps.split()])
    return variables, outputs


@pytest.mark.parametrize("model", ["CmmPlant", "ServoLoop"])
def test_variables_follow_the_model_description(model):
    fmu = ensure_built(model)
    slave = FmuSlave("x", fmu)
    xml_vars, outputs = _xml_variables(fmu)
    real = [v for v in xml_vars if v.find("Real") is not None
            and v.get("causality") in ("input", "output", "parameter", "local", "calculatedParameter")]
    assert [v.name for v in slave.variables] == [v.get("name") for v in real]
    for mine, xml in zip(slave.variables, real):
        assert mine.value_reference == int(xml.get("valueReference"))
        assert mine.unit == (xml.find("Real").get("unit") or "")
        if mine.causality == "output":
            assert list(mine.depends_on) == outputs[mine.name]


def test_servo_feedthrough_and_plant_without():
    servo = FmuSlave("servo", ensure_built("ServoLoop"))
    plant = FmuSlave("plant", ensure_built("CmmPlant"))
    assert "motor_speed" in servo.variable("motor_torque").depends_on
    assert plant.variable("motor_speed").depends_on == ()
    assert "motor_torque" not in plant.feedthrough_inputs()


def test_get_after_set_sees_the_new_input_and_steps_are_finite():
    servo = FmuSlave("servo", ensure_built("ServoLoop"), {"proportional_gain": 2.0})
    servo.setup(0, 10**9)
    servo.start()
    try:
        torque, speed, command = servo.index("motor_torque", "motor_speed", "velocity_command")
        servo.set_real([command], [0.0])
        servo.set_real([speed], [0.0])
        t0 = servo.get_real([torque])[0]
        servo.set_real([speed], [1.0])
        t1 = servo.get_real([torque])[0]
        # Proportional part: torque falls by Kp * Kt per rad/s of speed (direct feedthrough).
        kt = servo.get_real([servo.index("torque_constant")])[0]
        assert t1 - t0 == pytest.approx(-2.0 * kt * 1.0, rel=1e-9)
        servo.do_step(0, 250_000)
        assert math.isfinite(servo.get_real([torque])[0])
    finally:
        servo.end()


def test_unknown_parameter_and_missing_file():
    with pytest.raises(FmuError, match=r"has no real parameter or input 'belt_stifness'; it has: .*belt_stiffness"):
        FmuSlave("plant", ensure_built("CmmPlant"), {"belt_stifness": 1e5})
    with pytest.raises(FmuError, match=r"FMU file 'nope.fmu' of slave 'p' does not exist"):
        FmuSlave("p", "nope.fmu")


def test_error_status_names_fmu_function_status_and_time():
    plant = FmuSlave("plant", ensure_built("CmmPlant"))
    plant.setup(0, 10**9)
    plant.start()
    try:
        plant.do_step(0, 250_000)
        port = plant.real_port([plant.index("arm_extension")])
        port.values[0] = 7.0
        with pytest.raises(FmuError) as info:
            port.write()
        error = info.value
        assert error.fmu == "plant" and error.function == "fmi2SetReal" and error.status == "fmi2Error"
        assert error.time == pytest.approx(0.00025)
        assert "arm_extension" in str(error) and "out of its range" in str(error)
    finally:
        plant.end()


def test_non_finite_output_is_an_error():
    # The project's FMUs refuse to produce NaN themselves (they fail the step), so the
    # C getter is replaced by one that hands back NaN, as a diverging third-party FMU would.
    plant = FmuSlave("plant", ensure_built("CmmPlant"))
    plant.setup(0, 10**9)
    plant.start()
    try:
        port = plant.real_port(plant.index("motor_speed", "accelerometer"))
        real_getter = plant._get_real_raw

        def diverged(component, references, count, pointer):
            status = real_getter(component, references, count, pointer)
            port.values[1] = np.inf
            return status

        plant._get_real_raw = diverged
        with pytest.raises(FmuError, match=r"non-finite value for accelerometer at t = 0.000000 s") as info:
            port.read()
        assert info.value.function == "fmi2GetReal" and info.value.fmu == "plant"
        plant._get_real_raw = real_getter
        assert np.isfinite(port.read()).all()
    finally:
        plant.end()


CRASH_SCRIPT = """
import gc
from fmpy import simulate_fmu
from cmmvib.cosim.fmu_slave import FmuSlave
from cmmvib.fmus.build import ensure_built

path = ensure_built("CmmPlant")
slave = FmuSlave("plant", path, {})
slave.setup(0, 250_000)
slave.start()
slave.end()
del slave
gc.collect()
try:  # fmpy's default callbacks: its logger proxy calls the one global Python logger
    simulate_fmu(str(path), start_values={"arm_extension": 5.0}, stop_time=0.01, output_interval=2.5e-4)
except Exception as exc:
    print("raised:", exc)
"""


def test_an_fmu_logging_after_a_slave_is_gone_does_not_crash_the_process():
    # fmpy's logger proxy keeps the Python callback last given to it for every FMU of the
    # process; a slave's own callback, freed with the slave, made the next message of any
    # FMU (here one loaded by fmpy.simulate_fmu) call freed memory: a segmentation fault
    import subprocess
    import sys

    result = subprocess.run([sys.executable, "-c", CRASH_SCRIPT], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, (result.returncode, result.stderr[-2000:])
    assert "[ERROR] fmi2SetReal: arm_extension = 5 is out of its range [0, 1]." in result.stdout  # fmpy prints it
    assert "raised: fmi2SetReal failed with status 3" in result.stdout


def test_a_slaves_fmu_messages_are_filed_under_its_instance():
    from cmmvib.cosim.fmu_slave import _INSTANCE_LOGS

    slave = FmuSlave("plant_messages", ensure_built("CmmPlant"), {})
    slave.setup(0, 250_000)
    slave.start()
    with pytest.raises(FmuError, match="arm_extension = 2 is out of its range"):
        slave.set_real([slave.index("arm_extension")], np.array([2.0]))
    assert any("arm_extension = 2" in line for line in _INSTANCE_LOGS["plant_messages"])
    slave.end()
