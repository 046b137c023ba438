"""The scenario's role mapping: units, scale and offset, causality, unknown names, parameters."""

import re

import numpy as np
import pytest

from cmmvib.cosim.errors import ScenarioError
from cmmvib.cosim.logreader import read_log
from cmmvib.cosim.mapping import ScaledSlave
from cmmvib.cosim.runner import run_case
from cmmvib.cosim.scenario import load_scenario
from cmmvib.cosim.slave import PythonSlave, Variable

from support.pythonfmu_plant import VENDOR_MAPPING_YAML, build_vendor_plant
from support.thirdparty import SMALL, run_cli, write_scenario


@pytest.fixture(scope="module")
def vendor_fmu(tmp_path_factory):
    return build_vendor_plant(tmp_path_factory.mktemp("vendor"))


@pytest.fixture(scope="module")
def switch_fmu(tmp_path_factory):
    """The vendor plant with a Boolean parameter ``offset_on`` (true: the accelerometer
    carries ``offset_mV``, false: it does not), exported with pythonfmu."""
    import subprocess
    import sys

    from support.pythonfmu_plant import SCRIPT

    edits = [("class VendorPlant(", "class SwitchPlant("),
             ("from pythonfmu import Fmi2Causality,", "from pythonfmu import Boolean, Fmi2Causality,"),
             ("        self.state = [0.0] * 8", "        self.offset_on = True\n"
              "        self.register_variable(Boolean('offset_on', causality=Fmi2Causality.parameter,\n"
              "                                       variability=Fmi2Variability.fixed))\n"
              "        self.state = [0.0] * 8"),
             ("self.acc_out = s[6] + self.offset_mV", "self.acc_out = s[6] + (self.offset_mV if self.offset_on else 0.0)")]
    text = SCRIPT.read_text()
    for old, new in edits:
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    out = tmp_path_factory.mktemp("switch")
    script = out / "SwitchPlant.py"
    script.write_text(text)
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(out)],
                   check=True, capture_output=True, cwd=out)
    return out / "SwitchPlant.fmu"


def _scenario(tmp_path, fmu, mapping_yaml):
    text = SMALL + f"plant:\n  fmu: {fmu}\n" + mapping_yaml
    path = write_scenario(tmp_path, text)
    return path, text.splitlines()


def _line_of(lines, needle):
    return next(i for i, line in enumerate(lines, start=1) if needle in line)


def test_unit_mismatch_without_scale_names_file_line_key_fmu_variable_and_the_factor(tmp_path, vendor_fmu):
    mapping = VENDOR_MAPPING_YAML.replace("{variable: omega_rpm, scale: 0.10471975511965977}", "omega_rpm")
    path, lines = _scenario(tmp_path, vendor_fmu, mapping)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    error = info.value
    assert error.file == str(path) and error.line == _line_of(lines, "motor_speed: omega_rpm")
    assert error.key == "plant.mapping.motor_speed" and error.code == 2
    message = str(error)
    assert "'omega_rpm' of the FMU 'VendorPlant.fmu'" in message and "'rpm'" in message
    assert f"scale: {2 * np.pi / 60!r}" in message  # from the FMU's own unit definition


def test_incommensurable_units_without_scale_are_an_error(tmp_path, vendor_fmu):
    mapping = VENDOR_MAPPING_YAML.replace("carriage_velocity: v_carriage", "carriage_velocity: acc_out")
    path, lines = _scenario(tmp_path, vendor_fmu, mapping)
    with pytest.raises(ScenarioError, match=r"its unit is 'mV', the role needs 'm/s'; give a 'scale'") as info:
        load_scenario(path)
    assert info.value.key == "plant.mapping.carriage_velocity"
    assert info.value.line == _line_of(lines, "carriage_velocity: acc_out")


def test_a_scale_makes_a_unit_mismatch_acceptable_and_is_applied(tmp_path, vendor_fmu):
    # Everything scaled: the accelerometer offset given in the mapping, not the FMU.
    mapping = VENDOR_MAPPING_YAML.replace("{variable: acc_out, scale: 0.001}",
                                          "{variable: acc_out, scale: 0.001, offset: 0.25}")
    path, _ = _scenario(tmp_path, vendor_fmu, mapping)
    scenario = load_scenario(path)
    assert scenario.plant.role_mappings["accelerometer"].offset == 0.25
    log = read_log(run_case(scenario, scenario.cases[0], tmp_path / "out").log_path)
    # at rest: acc_out = offset_mV (50 mV, a parameter set by name) -> 0.001 * 50 + 0.25 V
    np.testing.assert_allclose(log.signal("plant.acc_out")[1][:100], 0.001 * 50.0 + 0.25, rtol=1e-15)


def test_an_input_role_mapped_to_an_output_is_an_error(tmp_path, vendor_fmu):
    mapping = VENDOR_MAPPING_YAML.replace("motor_torque: tau_in", "motor_torque: v_carriage")
    path, lines = _scenario(tmp_path, vendor_fmu, mapping)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key == "plant.mapping.motor_torque"
    assert info.value.line == _line_of(lines, "motor_torque: v_carriage")
    assert ("role 'motor_torque' needs an input, but 'v_carriage' is an output of the FMU "
            "'VendorPlant.fmu'; its real inputs: tau_in, F_dist") in str(info.value)


def test_an_unknown_variable_is_an_error_listing_the_candidates(tmp_path, vendor_fmu):
    mapping = VENDOR_MAPPING_YAML.replace("carriage_velocity: v_carriage", "carriage_velocity: v_cart")
    path, _ = _scenario(tmp_path, vendor_fmu, mapping)
    with pytest.raises(ScenarioError, match=r"has no real output 'v_cart' for role 'carriage_velocity'; "
                                            r"its real outputs: omega_rpm, x_mm, v_carriage, acc_out"):
        load_scenario(path)


def test_a_required_role_cannot_be_left_out(tmp_path, vendor_fmu):
    mapping = VENDOR_MAPPING_YAML.replace("motor_torque: tau_in", "motor_torque: null")
    path, _ = _scenario(tmp_path, vendor_fmu, mapping)
    with pytest.raises(ScenarioError, match=r"role 'motor_torque' is required; map it to an input of") as info:
        load_scenario(path)
    assert info.value.key == "plant.mapping.motor_torque"


def test_a_missing_optional_role_says_that_null_leaves_it_out(tmp_path, vendor_fmu):
    mapping = VENDOR_MAPPING_YAML.replace("arm_extension: null", "arm_extension: arm")
    assert mapping != VENDOR_MAPPING_YAML
    path, _ = _scenario(tmp_path, vendor_fmu, mapping)
    with pytest.raises(ScenarioError, match=r"no real input 'arm' for role 'arm_extension'; .*"
                                            r"or 'arm_extension: null' to leave this optional role"):
        load_scenario(path)


@pytest.mark.parametrize("entry, expected", [
    ("{variable: x_mm, scale: 0}", "'scale' must not be 0"),
    ("{variable: x_mm, factor: 0.001}", "unknown key 'factor'"),
    ("{scale: 0.001}", "give the FMU variable as 'variable: name'"),
    ("{variable: x_mm, scale: fast}", "'scale' must be a finite number"),
    ("[x_mm]", "expected a variable name, null or {variable, scale, offset}"),
])
def test_malformed_mapping_entries(tmp_path, vendor_fmu, entry, expected):
    mapping = VENDOR_MAPPING_YAML.replace("{variable: x_mm, scale: 0.001}", entry)
    path, lines = _scenario(tmp_path, vendor_fmu, mapping)
    with pytest.raises(ScenarioError, match=expected.replace("{", r"\{").replace("}", r"\}")) as info:
        load_scenario(path, check_fmus=False)
    assert info.value.key == "plant.mapping.carriage_position"
    assert info.value.line == _line_of(lines, "carriage_position:")


def test_parameters_by_name_are_set_in_the_fmu(tmp_path, vendor_fmu):
    mapping = VENDOR_MAPPING_YAML.replace("offset_mV: 50.0", "offset_mV: 120.0")
    path, _ = _scenario(tmp_path, vendor_fmu, mapping)
    scenario = load_scenario(path)
    log = read_log(run_case(scenario, scenario.cases[0], tmp_path / "out").log_path)
    np.testing.assert_allclose(log.signal("plant.acc_out")[1][:100], 0.12, rtol=1e-15)


@pytest.mark.parametrize("isolate", [False, True])
@pytest.mark.parametrize("offset_on, acc_at_rest_v", [("false", 0.0), ("true", 0.05)])
def test_a_boolean_parameter_is_set_with_true_or_false(tmp_path, switch_fmu, offset_on, acc_at_rest_v, isolate):
    mapping = VENDOR_MAPPING_YAML.replace("    gamma_mode: 0.77\n", f"    gamma_mode: 0.77\n    offset_on: {offset_on}\n")
    path, _ = _scenario(tmp_path, switch_fmu, mapping + f"  isolate: {str(isolate).lower()}\n")
    scenario = load_scenario(path)
    log = read_log(run_case(scenario, scenario.cases[0], tmp_path / "out").log_path)
    # at rest the accelerometer is the offset, 50 mV (offset_on: true) or none (false)
    np.testing.assert_allclose(log.signal("plant.acc_out")[1][:100], acc_at_rest_v, rtol=1e-15, atol=0)
    plant = next(s for s in log.metadata["cmmvib.run"]["slaves"] if s["name"] == "plant")
    assert plant["parameters"]["offset_on"] is (offset_on == "true")


@pytest.mark.parametrize("parameter, value, expected", [
    ("offset_on", "0", "'offset_on' of the FMU 'SwitchPlant.fmu': expects true or false, got 0"),
    ("offset_on", "yes", "expected a number (or true/false for a Boolean parameter), got str 'yes'"),
    ("offset_mV", "true", "'offset_mV' of the FMU 'SwitchPlant.fmu': expects a number, got True"),
])
def test_a_boolean_takes_true_or_false_and_a_number_takes_no_boolean(tmp_path, switch_fmu, parameter, value,
                                                                    expected):
    mapping = VENDOR_MAPPING_YAML.replace("    gamma_mode: 0.77\n", f"    gamma_mode: 0.77\n    {parameter}: {value}\n")
    if parameter == "offset_mV":
        mapping = mapping.replace("    offset_mV: 50.0\n", "")
    path, lines = _scenario(tmp_path, switch_fmu, mapping)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value).endswith(expected)
    assert info.value.key == f"plant.parameters.{parameter}"
    assert info.value.line == _line_of(lines, f"    {parameter}: {value}")


@pytest.mark.parametrize("parameter, expected", [
    ("offset_volts", "the FMU 'VendorPlant.fmu' has no parameter 'offset_volts'; its parameters: J_rotor,"),
    ("acc_out", "'acc_out' of the FMU 'VendorPlant.fmu' is an output, not a parameter: it cannot be set"),
])
def test_a_parameter_by_name_must_exist_and_be_a_parameter(tmp_path, vendor_fmu, parameter, expected):
    mapping = VENDOR_MAPPING_YAML.replace("offset_mV: 50.0", f"{parameter}: 50.0")
    path, lines = _scenario(tmp_path, vendor_fmu, mapping)
    with pytest.raises(ScenarioError, match=expected) as info:
        load_scenario(path)
    assert info.value.key == f"plant.parameters.{parameter}"
    assert info.value.line == _line_of(lines, f"{parameter}: 50.0")


class _Doubler(PythonSlave):
    """y = 2 u, in its own units."""

    def __init__(self):
        super().__init__("vendor", [Variable("u", "input", unit="mA"),
                                    Variable("y", "output", unit="mV", depends_on=("u",)),
                                    Variable("k", "parameter", unit="mV", start=3.0)])

    def calculate_outputs(self, current_time_ns):
        self.values[1] = 2.0 * self.values[0]


def test_scaled_slave_converts_inputs_one_way_and_outputs_the_other():
    inner = _Doubler()
    slave = ScaledSlave(inner, {"u": (1e-3, 0.5, "A"), "y": (1e-3, -1.0, "V")})
    assert slave.variable("u").unit == "A" and slave.variable("y").unit == "V"
    assert slave.variable("k").unit == "mV"  # not mapped: untouched
    slave.setup(0, 10)
    u_port = slave.real_port([slave.index("u")])
    y_port = slave.real_port([slave.index("y")])
    u_port.values[:] = 2.5  # A, in the runner's unit: inner u = (2.5 - 0.5) / 1e-3 = 2000 mA
    u_port.write()
    assert inner.values[0] == pytest.approx(2000.0)
    assert y_port.read()[0] == pytest.approx(1e-3 * 4000.0 - 1.0)  # V
    assert slave.get_real([slave.index("k")])[0] == 3.0
    assert slave.real_port([slave.index("k")]).__class__.__name__ == "_SlicePort"  # no conversion cost


def _description_with(variable_name, unit_name=None, base_unit=None, **changes):
    """The built-in CmmPlant's model description with one variable changed."""
    import fmpy
    from fmpy.model_description import BaseUnit, Unit

    from cmmvib.fmus.build import ensure_built

    md = fmpy.read_model_description(str(ensure_built("CmmPlant")))
    variable = next(v for v in md.modelVariables if v.name == variable_name)
    if unit_name is not None:
        variable.unit = unit_name
        if base_unit is not None:
            md.unitDefinitions.append(Unit(name=unit_name, baseUnit=BaseUnit(**base_unit)))
    for key, value in changes.items():
        setattr(variable, key, value)
    return md


def _problems(md, parameters=None):
    from cmmvib.cosim.mapping import RoleMapping, check_mapping, check_parameters
    from cmmvib.cosim.scenario import PLANT_ROLES

    entries = {role: RoleMapping(role) for role in PLANT_ROLES}
    return (check_mapping(md, "X.fmu", "plant", PLANT_ROLES, entries)
            + check_parameters(md, "X.fmu", "plant", parameters or {}))


def test_units_are_compared_by_their_si_definition_not_only_by_name():
    assert _problems(_description_with("motor_torque")) == []  # the contract itself
    # 'Nm' defined as kg m2 s-2: the same unit under another name
    assert _problems(_description_with("motor_torque", "Nm", {"kg": 1, "m": 2, "s": -2})) == []
    # 'kN.m' = 1000 N.m: the problem says which scale to give
    (problem,) = _problems(_description_with("motor_torque", "kN.m", {"kg": 1, "m": 2, "s": -2, "factor": 1000.0}))
    assert problem.key == ("plant", "mapping", "motor_torque")
    assert "its unit 'kN.m' is 1000 N.m; give scale: 1000.0 in the mapping" in problem.message
    # an undefined unit of another name: a mismatch without a hint
    (problem,) = _problems(_description_with("motor_torque", "lbf.ft"))
    assert "its unit is 'lbf.ft', the role needs 'N.m'" in problem.message
    # no declared unit: not checked
    assert _problems(_description_with("motor_torque", "")) == []


def test_a_constant_cannot_be_set_by_name():
    md = _description_with("carriage_mass", variability="constant")
    (problem,) = _problems(md, {"carriage_mass": 20.0})
    assert problem.key == ("plant", "parameters", "carriage_mass")
    assert "'carriage_mass' of the FMU 'X.fmu' is a constant: it cannot be set" in problem.message


@pytest.mark.parametrize("variable, expected", [
    ("carriage_mass", "'carriage_mass' of the FMU 'CmmPlant.fmu' is a fixed parameter: it can only be set "
                      "before the run (under plant.parameters), not by an event"),
    ("motor_speed", "'motor_speed' of the FMU 'CmmPlant.fmu' is an output: events can change inputs and "
                    "tunable parameters only: motor_torque, disturbance_force, arm_extension"),
    ("tip_mass", "the FMU 'CmmPlant.fmu' has no real variable 'tip_mass' for the event on 'plant.tip_mass'"),
])
def test_events_may_change_inputs_and_tunable_parameters_only(tmp_path, variable, expected):
    text = SMALL + f"events:\n  - {{time: 0.1, variable: plant.disturbance_force, action: override, value: 1}}\n" \
                   f"  - {{time: 0.3, variable: plant.{variable}, action: override, value: 20.0}}\n"
    path = write_scenario(tmp_path, text)
    with pytest.raises(ScenarioError, match=re.escape(expected)) as info:
        load_scenario(path)
    assert info.value.key == "events[1].variable"
    assert info.value.line == len(text.splitlines())


def test_an_event_on_a_tunable_parameter_is_accepted(vendor_fmu, tmp_path):
    text = (SMALL + f"plant:\n  fmu: {vendor_fmu}\n" + VENDOR_MAPPING_YAML
            + "events:\n  - {time: 0.1, variable: plant.offset_mV, action: override, value: 80.0}\n")
    scenario = load_scenario(write_scenario(tmp_path, text))
    log = read_log(run_case(scenario, scenario.cases[0], tmp_path / "out").log_path)
    t, acc = log.signal("plant.acc_out")
    # The vendor FMU computes its outputs in doStep: the new offset shows from the point after.
    np.testing.assert_allclose(acc[t <= 0.1 + 1e-9], 0.05, rtol=1e-15)
    np.testing.assert_allclose(acc[(t > 0.1 + 1e-9) & (t < 0.25)], 0.08, rtol=1e-15)  # at rest: offset only


def test_a_float32_role_is_refused_at_load_not_missed_at_run_time():
    # The slaves exchange Real (FMI 2.0) and Float64 (FMI 3.0) only: a Float32 role must be a
    # mapping problem naming the type, not a "no variable" failure in the middle of a run.
    (problem,) = _problems(_description_with("accelerometer", type="Float32"))
    assert problem.key == ("plant", "mapping", "accelerometer")
    assert "needs a real variable (FMI 2.0 Real or FMI 3.0 Float64)" in problem.message
    assert "is a Float32" in problem.message


@pytest.mark.parametrize("mapping_yaml, key, roles, variable", [
    # two output roles: the servo would get the carriage velocity's conversion of the speed
    ("  mapping:\n    carriage_velocity: {variable: motor_speed, scale: 0.02}\n    motor_speed: motor_speed\n",
     "plant.mapping.carriage_velocity", "'motor_speed', 'carriage_velocity'", "motor_speed"),
    # an output role on the variable another role takes by default (its own name)
    ("  mapping:\n    carriage_velocity: {variable: motor_speed, scale: 0.02}\n",
     "plant.mapping.carriage_velocity", "'motor_speed' (not mapped: its own name), 'carriage_velocity'",
     "motor_speed"),
    # two input roles: one input, two connections
    ("  mapping:\n    arm_extension: {variable: motor_torque, scale: 1.0}\n",
     "plant.mapping.arm_extension", "'motor_torque' (not mapped: its own name), 'arm_extension'",
     "motor_torque"),
])
def test_one_variable_cannot_play_two_roles(tmp_path, mapping_yaml, key, roles, variable):
    text = SMALL + "plant:\n  fmu: builtin\n" + mapping_yaml
    path = write_scenario(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key == key
    assert info.value.line == _line_of(text.splitlines(), key.rsplit(".", 1)[1] + ":")
    assert (f"roles {roles} map to one variable, '{variable}' of the FMU 'CmmPlant.fmu'" in str(info.value))
    assert "map each role to a variable of its own" in str(info.value)
    result = run_cli("run", path, "--out", tmp_path / "out")
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert f"key '{key}'" in result.output and not (tmp_path / "out").exists()


def test_an_unmapped_optional_role_leaves_a_variable_another_role_plays(tmp_path):
    # disturbance_force is served by the variable of its name only if that variable is free
    text = SMALL + "plant:\n  mapping:\n    arm_extension: {variable: disturbance_force, scale: 1.0}\n"
    scenario = load_scenario(write_scenario(tmp_path, text))
    assert scenario.plant.mapping["arm_extension"] == "disturbance_force"
    assert scenario.plant.mapping["disturbance_force"] is None


@pytest.fixture(scope="module")
def fmi3_runs(tmp_path_factory):
    """Logs of the built-in FMI 3.0 plant with the accelerometer noise seeded 7 and 1."""
    folder = tmp_path_factory.mktemp("fmi3_seeds")
    logs = {}
    for seed in (7, 1):
        text = SMALL + f"seed: {seed}\nplant: {{fmi_version: 3}}\n"
        scenario = load_scenario(write_scenario(folder, text, f"seed{seed}.yaml"))
        logs[seed] = read_log(run_case(scenario, scenario.cases[0], folder / f"seed{seed}").log_path)
    return logs


@pytest.mark.parametrize("type_name", ["Int8", "UInt8", "Int64", "UInt64"])
def test_fmi3_integer_parameters_of_any_width_are_set(tmp_path, fmi3_runs, type_name):
    from support.flagging_fmu import build_integer_seed_fmu

    fmu = build_integer_seed_fmu(type_name, tmp_path)
    text = SMALL + f"plant:\n  fmu: {fmu}\n  parameters: {{noise_seed: 7}}\n"
    scenario = load_scenario(write_scenario(tmp_path, text))
    log = read_log(run_case(scenario, scenario.cases[0], tmp_path / "out").log_path)
    # the seed reached the plant: its noise is the seed-7 noise, not the default seed's
    acc = log.signal("plant.accelerometer")[1]
    np.testing.assert_array_equal(acc, fmi3_runs[7].signal("plant.accelerometer")[1])
    assert np.max(np.abs(acc - fmi3_runs[1].signal("plant.accelerometer")[1])) > 1e-3


@pytest.mark.parametrize("declared, parameter, value, expected", [
    ('<Int32 name="noise_seed"', "noise_seed", "300", "is a UInt8, from 0 to 255, got 300"),
    ('<Int32 name="noise_seed"', "noise_seed", "-1", "is a UInt64, from 0 to 18446744073709551615, got -1"),
    ('<Int32 name="noise_seed"', "noise_seed", "2147483648", "is an Int32, from -2147483648 to 2147483647, "
                                                           "got 2147483648"),
    ('<Float64 name="carriage_mass"', "carriage_mass", "20.0",
     "'carriage_mass' of the FMU 'edited.fmu' is a Float32: cmmvib sets parameters of type Real, "
     "Float64, Integer, Int8 to Int64, UInt8 to UInt64 and Boolean (FMI 3.0 Float32 is not supported)"),
])
def test_what_an_fmi3_parameter_cannot_take_is_refused_when_the_file_loads(tmp_path, declared, parameter, value,
                                                                           expected):
    from cmmvib.fmus.build import ensure_built
    from support.thirdparty import edited_fmu

    kind = {"300": "UInt8", "-1": "UInt64", "2147483648": "Int32", "20.0": "Float32"}[value]
    fmu = edited_fmu(ensure_built("CmmPlant", fmi_version=3), tmp_path / "edited.fmu",
                     (declared, declared.replace(declared.split()[0], "<" + kind)))
    text = SMALL + f"plant:\n  fmu: {fmu}\n  parameters: {{{parameter}: {value}}}\n"
    with pytest.raises(ScenarioError) as info:
        load_scenario(write_scenario(tmp_path, text))
    assert info.value.key == f"plant.parameters.{parameter}"
    assert expected in str(info.value)


def test_an_explicit_scale_of_one_logs_the_variable_in_the_roles_unit(tmp_path):
    # an FMU whose accelerometer says 'volt' (a name the role's 'V' is not): scale 1.0 says the
    # values are the role's volts, so the log must say V, as for any other scale
    from cmmvib.fmus.build import ensure_built
    from support.thirdparty import edited_fmu

    fmu = edited_fmu(ensure_built("CmmPlant"), tmp_path / "volt.fmu", ('      description="Accelerometer signal '
                     'after the anti-alias low-pass, with offset and noise">\n      <Real unit="V"/>',
                     '      description="Accelerometer signal after the anti-alias low-pass, with offset and '
                     'noise">\n      <Real unit="volt"/>'),
                     ("<UnitDefinitions>", '<UnitDefinitions>\n    <Unit name="volt"/>'))
    plain = SMALL + f"plant:\n  fmu: {fmu}\n"
    with pytest.raises(ScenarioError, match="its unit is 'volt', the role needs 'V'"):
        load_scenario(write_scenario(tmp_path, plain))
    scenario = load_scenario(write_scenario(
        tmp_path, plain + "  mapping:\n    accelerometer: {variable: accelerometer, scale: 1.0}\n"))
    log = read_log(run_case(scenario, scenario.cases[0], tmp_path / "out").log_path)
    assert log.units["plant.accelerometer"] == "V"
    assert log.units["plant.motor_speed"] == "rad/s"  # the others as the FMU declares them
