"""A plant FMU from another exporter (pythonfmu), its own names and units, through a mapping.

``VendorPlant`` (tests/support/pythonfmu_plant) implements the CmmPlant equations with
one arm mode; the built-in plant with its other modes and its noise switched off has
the same physics. Both integrate with RK4 at the same 62.5 us sub-step from zero
states, so the two runs may differ only by round-off: the order of floating-point
operations and the unit conversions (rpm, mm, mV through the mapping's scale). Over
3000 steps of a stable linear system that stays near 1e-13 of each signal's peak; the
tolerance is 1e-9 of the peak, and a 0.1 % change of one parameter (the mode
frequency) is shown to exceed it by orders of magnitude, so the check discriminates.
"""

import numpy as np
import pytest

from cmmvib.cosim.logreader import read_log
from cmmvib.cosim.runner import run_case
from cmmvib.cosim.scenario import load_scenario

from support.pythonfmu_plant import BUILTIN_EQUIVALENT, VENDOR_MAPPING_YAML, build_vendor_plant
from support.thirdparty import SMALL, edited_fmu, run_cli, write_scenario

TOLERANCE = 1e-9  # of each signal's peak; see the module docstring
PAIRS = [("motor_speed", "omega_rpm"), ("accelerometer", "acc_out"),
         ("carriage_position", "x_mm"), ("carriage_velocity", "v_carriage")]


@pytest.fixture(scope="module")
def vendor_fmu(tmp_path_factory):
    return build_vendor_plant(tmp_path_factory.mktemp("vendor"))


def _builtin_log(tmp_path, extra=None):
    parameters = {**BUILTIN_EQUIVALENT, **(extra or {})}
    text = SMALL + "plant:\n  parameters:\n" + "".join(f"    {k}: {v}\n" for k, v in parameters.items())
    scenario = load_scenario(write_scenario(tmp_path, text, "builtin.yaml"))
    return read_log(run_case(scenario, scenario.cases[0], tmp_path / "builtin").log_path)


@pytest.fixture(scope="module")
def builtin_log(tmp_path_factory):
    return _builtin_log(tmp_path_factory.mktemp("builtin"))


def _deviation(reference, other, name, other_name):
    u, v = reference.signal(name)[1], other.signal(other_name)[1]
    assert len(u) == len(v) == 3000  # 0.75 s of 0.25 ms points
    return np.max(np.abs(u - v)) / np.max(np.abs(u))


@pytest.mark.parametrize("isolate", [False, True])
def test_vendor_plant_through_the_mapping_agrees_with_the_builtin_plant(tmp_path, vendor_fmu, builtin_log,
                                                                        isolate):
    text = SMALL + f"plant:\n  fmu: {vendor_fmu}\n  isolate: {str(isolate).lower()}\n" + VENDOR_MAPPING_YAML
    scenario = load_scenario(write_scenario(tmp_path, text))
    log = read_log(run_case(scenario, scenario.cases[0], tmp_path / "vendor").log_path)
    for role, variable in PAIRS:
        assert log.units[f"plant.{variable}"] == builtin_log.units[f"plant.{role}"]  # converted units
        assert _deviation(builtin_log, log, f"plant.{role}", f"plant.{variable}") < TOLERANCE, role
    # the loop closed through the mapped names: the servo and the controller saw the same values
    assert _deviation(builtin_log, log, "servo.motor_torque", "servo.motor_torque") < TOLERANCE
    np.testing.assert_array_equal(log.signal("controller.measurement")[1],
                                  builtin_log.signal("controller.measurement")[1])
    assert np.ptp(log.signal("plant.v_carriage")[1]) > 0.09  # it moved (0.1 m/s commanded)
    run = log.metadata["cmmvib.run"]
    assert run["plant_mapping"]["motor_speed"] == "omega_rpm"
    plant = next(s for s in run["slaves"] if s["name"] == "plant")
    assert plant["generation_tool"].startswith("PythonFMU")
    assert plant["unit_conversions"]["acc_out"] == {"scale": 0.001, "offset": 0.0, "unit": "V"}


def test_the_tolerance_discriminates_a_small_physics_change(tmp_path, builtin_log):
    changed = _builtin_log(tmp_path, {"mode1_frequency_extended": 15.015})
    assert _deviation(builtin_log, changed, "plant.accelerometer", "plant.accelerometer") > 1e3 * TOLERANCE


def _vendor_scenario(tmp_path, fmu, mapping_extra=""):
    mapping = VENDOR_MAPPING_YAML.replace("    arm_extension: null\n",
                                          "    arm_extension: null\n" + mapping_extra)
    text = SMALL + f"plant:\n  fmu: {fmu}\n" + mapping
    return write_scenario(tmp_path, text, "vendor.yaml")


def test_the_force_input_is_mapped_found_by_name_or_left_out(tmp_path, vendor_fmu):
    """The optional role ``disturbance_force`` (what calibrate's friction effect drives): a
    variable of that name serves it unmapped (the built-in plant), a mapping names the
    vendor's own, and a plant with neither does not serve it."""
    builtin = load_scenario(write_scenario(tmp_path, SMALL, "builtin.yaml"))
    assert builtin.plant.mapping["disturbance_force"] == "disturbance_force"
    assert load_scenario(_vendor_scenario(tmp_path, vendor_fmu)).plant.mapping["disturbance_force"] is None
    mapped = load_scenario(_vendor_scenario(tmp_path, vendor_fmu, "    disturbance_force: F_dist\n"))
    assert mapped.plant.mapping["disturbance_force"] == "F_dist"
    from cmmvib.cosim.errors import ScenarioError
    for name in ("F_push", "disturbance_force"):  # a name the scenario gives must be there
        with pytest.raises(ScenarioError) as info:
            load_scenario(_vendor_scenario(tmp_path, vendor_fmu, f"    disturbance_force: {name}\n"))
        message = str(info.value)
        assert "plant.mapping.disturbance_force" in message and "its real inputs: tau_in, F_dist" in message


def test_an_unmapped_force_role_never_refuses_a_plant(tmp_path):
    """A plant with a variable called ``disturbance_force`` that cannot serve the role (here
    an output) loads as before the role existed: the role is simply not served; mapped
    explicitly to that variable, it is an error naming the role."""
    import sys
    import subprocess

    from cmmvib.cosim.errors import ScenarioError
    from support.pythonfmu_plant import SCRIPT

    text = (SCRIPT.read_text().replace("class VendorPlant(", "class OutPlant(")
            .replace('"tau_in": "N.m", "F_dist": "N",', '"tau_in": "N.m", "F_dist": "N", "disturbance_force": "N",')
            .replace("        self.F_dist = 0.0\n", "        self.F_dist = 0.0\n        self.disturbance_force = 0.0\n")
            .replace('for name in ("omega_rpm", "x_mm", "v_carriage", "acc_out"):',
                     'for name in ("omega_rpm", "x_mm", "v_carriage", "acc_out", "disturbance_force"):'))
    assert text.count("disturbance_force") == 3
    script = tmp_path / "OutPlant.py"
    script.write_text(text)
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(tmp_path)],
                   check=True, capture_output=True, cwd=tmp_path)
    scenario = load_scenario(_vendor_scenario(tmp_path, tmp_path / "OutPlant.fmu"))
    assert scenario.plant.mapping["disturbance_force"] is None
    with pytest.raises(ScenarioError, match="role 'disturbance_force' needs an input"):
        load_scenario(_vendor_scenario(tmp_path, tmp_path / "OutPlant.fmu",
                                       "    disturbance_force: disturbance_force\n"))


def test_calibration_friction_on_a_vendor_plant(tmp_path, vendor_fmu):
    """Through ``disturbance_force: F_dist`` the friction effect acts on the vendor plant as
    on the built-in one with the same physics (their replays agree); without a force input
    the calibration does not try friction and says why, instead of failing."""
    from cmmvib.calibrate.data import MeasuredData
    from cmmvib.calibrate.loop import calibrate
    from cmmvib.calibrate.replay import replay

    command = np.zeros(300)
    command[100:200] = 2.0
    friction = [("coulomb_friction", {"force": 20.0})]
    vendor = load_scenario(_vendor_scenario(tmp_path, vendor_fmu, "    disturbance_force: F_dist\n"))
    text = SMALL + "plant:\n  parameters:\n" + "".join(
        f"    {k}: {v}\n" for k, v in {**BUILTIN_EQUIVALENT, "accelerometer_offset": 0.05}.items())
    builtin = load_scenario(write_scenario(tmp_path, text, "builtin.yaml"))
    plain = replay(vendor, command).velocity
    with_friction = replay(vendor, command, friction)
    reference = replay(builtin, command, friction)
    assert np.max(plain - with_friction.velocity) > 1e-3  # 20 N slows the 0.1 m/s carriage
    for name in ("velocity", "accel"):
        other, ours = getattr(reference, name), getattr(with_friction, name)
        assert np.max(np.abs(ours - other)) <= 1e-9 * np.max(np.abs(other))

    without = load_scenario(_vendor_scenario(tmp_path, vendor_fmu))
    data = MeasuredData(with_friction.time_s, command, with_friction.accel, None, "test", {})
    result = calibrate(without, data, candidates=("coulomb_friction",))
    assert result.effects == []
    assert [(r.name, r.resimulated) for r in result.rounds] == [("coulomb_friction", False)]
    assert "no input for a force on the carriage" in result.rounds[0].note


@pytest.fixture(scope="module")
def stock_export(vendor_fmu, tmp_path_factory):
    """The vendor plant as a stock pythonfmu 0.7 export writes it: its outputs' ``Unknown``
    elements without ``dependencies`` (so, by FMI's rule, each depends on every input)."""
    return edited_fmu(vendor_fmu, tmp_path_factory.mktemp("stock") / "VendorPlant.fmu",
                      (' dependencies=""', ""))


STOCK_LOOP = ("plant.omega_rpm -> servo.motor_speed, on which servo.motor_torque depends directly; "
              "servo.motor_torque -> plant.tau_in, on which plant.omega_rpm depends directly (not declared: "
              "assumed). The FMU of 'plant' declares no dependencies for its output(s) omega_rpm, x_mm, "
              "v_carriage, acc_out in its ModelStructure, and FMI then takes each to depend directly on every "
              'input: declare the dependencies each output has, dependencies="" for one without direct '
              "feedthrough")


def test_outputs_without_declared_dependencies_are_named_as_the_algebraic_loop_they_make(tmp_path,
                                                                                          stock_export):
    scenario = _vendor_scenario(tmp_path, stock_export)
    result = run_cli("run", scenario, "--out", tmp_path / "out")
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert "the connections form an algebraic loop (direct feedthrough in a cycle) between slaves " in result.output
    assert STOCK_LOOP in result.output
    # fmus validate says the same for the plant role, and nothing else is wrong with it
    result = run_cli("fmus", "validate", stock_export, "--scenario", scenario, "--trial-steps", "10")
    assert result.exit_code == 5, result.output
    assert "1 problem(s):" in result.output
    assert "connections in the scenario's run: the connections form an algebraic loop" in result.output
    assert STOCK_LOOP in result.output


def test_validate_without_a_scenario_says_what_it_did_not_check_and_names_undeclared_dependencies(
        vendor_fmu, stock_export):
    """Without --scenario there is no loop to check, so validate says so (exit 0: nothing
    is wrong with the FMU alone); for the stock export, whose outputs declare no
    dependencies, it names those outputs as what would close a loop, and not for the
    export that declares them."""
    result = run_cli("fmus", "validate", stock_export, "--trial-steps", "10")
    assert result.exit_code == 0, result.output
    assert ("note: not checked without --scenario: the role's mapping, units, causality and "
            "parameters, and the run's connections (an algebraic loop)") in result.output
    assert ("note: the ModelStructure declares no dependencies for the output(s) omega_rpm, x_mm, "
            "v_carriage, acc_out: FMI then takes each to depend directly on every input") in result.output
    declared = run_cli("fmus", "validate", vendor_fmu, "--trial-steps", "10")
    assert declared.exit_code == 0, declared.output
    assert "not checked without --scenario" in declared.output
    assert "declares no dependencies" not in declared.output


def test_the_docs_example_plant_block_runs_as_written(tmp_path, vendor_fmu):
    """The ``plant:`` block of docs/third_party_fmus.md, copied verbatim beside a motion
    program, with the vendor plant at the path it names: it loads, validates and runs,
    isolated, with the mapping and the parameter it gives (a doc that drifts from the
    roles, the keys or the checks fails here)."""
    import pathlib
    import re
    import shutil

    docs = (pathlib.Path(__file__).resolve().parents[1] / "docs" / "third_party_fmus.md").read_text()
    block = re.search(r"```yaml\n(plant:\n.*?)```", docs, flags=re.S).group(1)
    assert "fmu: vendor/VendorPlant.fmu" in block and "isolate: true" in block
    (tmp_path / "vendor").mkdir()
    shutil.copy(vendor_fmu, tmp_path / "vendor" / "VendorPlant.fmu")
    scenario = write_scenario(tmp_path, SMALL + block)
    result = run_cli("fmus", "validate", tmp_path / "vendor" / "VendorPlant.fmu", "--scenario", scenario,
                     "--trial-steps", "10")
    assert result.exit_code == 0 and "no problems" in result.output, result.output
    result = run_cli("run", scenario, "--out", tmp_path / "out")
    assert result.exit_code == 0, result.output
    log = read_log(tmp_path / "out" / "none.mcap")
    assert log.metadata["cmmvib.run"]["plant_mapping"] == {
        "motor_torque": "tau_in", "motor_speed": "omega_rpm", "accelerometer": "acc_out",
        "carriage_position": "x_mm", "carriage_velocity": "v_carriage", "arm_extension": None,
        "disturbance_force": "F_dist"}
    _, accel = log.signal("plant.acc_out")
    assert log.units["plant.acc_out"] == "V" and accel[0] == pytest.approx(0.050)  # offset_mV: 50.0, in V
