"""A full short scenario run with the FMI 3.0 plant and servo (and with the FMI 3.0 or 2.0
model-exchange plant) gives the same J(s) and the same logged signals as with the FMI 2.0 builds; the
scenario keys that select a build are checked."""

import json

import numpy as np
import pytest

from cmmvib.cosim.errors import ScenarioError
from cmmvib.cosim.logreader import read_log
from cmmvib.cosim.runner import run_case
from cmmvib.cosim.scenario import load_scenario

SCENARIO = """\
schema_version: 1
name: short
plant: PLANT
servo: SERVO
timing: {initial_rest: 0.25}
motion:
  moves:
    - {direction: +X, command: 2.0, duration: 0.4, dwell: 0.7}
    - {direction: -X, command: 2.0, duration: 0.4, dwell: 0.7}
"""


def _run(tmp_path, label, plant="{fmu: builtin}", servo="{fmu: builtin}"):
    path = tmp_path / f"{label}.yaml"
    path.write_text(SCENARIO.replace("PLANT", plant).replace("SERVO", servo))
    scenario = load_scenario(path)
    result = run_case(scenario, scenario.cases[0], tmp_path / label)
    return result, read_log(result.log_path)


@pytest.fixture(scope="module")
def fmi2_run(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("fmi2"), "fmi2")


def _slave_metadata(log, name):
    slaves = log.metadata["cmmvib.run"]["slaves"]
    slaves = json.loads(slaves) if isinstance(slaves, str) else slaves
    return next(s for s in slaves if s["name"] == name)


@pytest.mark.parametrize("plant, kind, version", [("{fmi_version: 3}", "Fmu3Slave", "3.0"),
                                                  ("{fmi_version: 3, interface: me}", "ModelExchangeSlave", "3.0"),
                                                  ("{interface: me}", "Fmi2ModelExchangeSlave", "2.0")])
def test_fmi3_plant_and_servo_give_the_j_of_fmi2(tmp_path, fmi2_run, plant, kind, version):
    reference, reference_log = fmi2_run
    result, log = _run(tmp_path, "fmi3", plant, "{fmi_version: 3}")
    j2 = [e.j for e in reference.metrics.events]
    j3 = [e.j for e in result.metrics.events]
    assert len(j2) == 4 and min(j2) > 1.0  # four events with real vibration
    # Same model code, same arithmetic: equal to round-off (the ME plant integrates the
    # same derivatives with the same RK4 at the same 62.5 us substep).
    assert np.allclose(j3, j2, rtol=1e-12, atol=0)
    for signal in ("plant.accelerometer", "plant.carriage_position", "servo.motor_torque", "plant.tip_acceleration"):
        t2, v2 = reference_log.signals[signal]
        t3, v3 = log.signals[signal]
        assert np.array_equal(t2, t3)
        assert np.allclose(v3, v2, rtol=0, atol=1e-12 * np.max(np.abs(v2))), signal
    meta = _slave_metadata(log, "plant")
    assert (meta["kind"], meta["fmi_version"]) == (kind, version)
    assert _slave_metadata(log, "servo")["kind"] == "Fmu3Slave"
    assert _slave_metadata(reference_log, "plant")["kind"] == "FmuSlave"


@pytest.mark.parametrize("plant, key, text", [
    ("{fmi_version: 4}", "plant.fmi_version", "expected 2 or 3, got 4"),
    ("{fmi_version: '3'}", "plant.fmi_version", "expected 2 or 3, got '3'"),
    ("{fmi_version: 3, interface: xx}", "plant.interface", "'xx' is not one of cs, me"),
    ("{fmu: other.fmu, fmi_version: 3}", "plant.fmi_version", "read from its model description"),
])
def test_build_selection_keys_are_checked(tmp_path, plant, key, text):
    (tmp_path / "other.fmu").write_bytes(b"")
    path = tmp_path / "bad.yaml"
    path.write_text(SCENARIO.replace("PLANT", plant).replace("SERVO", "{fmu: builtin}"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, check_fmus=False)
    assert f"key '{key}'" in str(info.value) and text in str(info.value)
    assert info.value.code == 2


def test_servo_has_no_model_exchange_build(tmp_path):
    path = tmp_path / "servo.yaml"
    path.write_text(SCENARIO.replace("PLANT", "{fmu: builtin}").replace("SERVO", "{fmi_version: 3, interface: me}"))
    with pytest.raises(ScenarioError, match="servo.interface.*ServoLoop has no continuous states"):
        load_scenario(path, check_fmus=False)
