"""The model descriptions agree with the C code they describe."""

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from cmmvib.fmus.build import MODELS, model_sources
from support.fmu_pair import Instance


def c_value_references(config_h):
    text = Path(config_h).read_text()
    body = re.search(r"typedef enum \{(.*?)\} ValueReference;", text, re.S).group(1)
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"vr_(\w+)\s*=\s*(\d+)", body)}


def xml_variables(model_description):
    root = ET.parse(model_description).getroot()
    out = {}
    for sv in root.iter("ScalarVariable"):
        kind = next(iter(sv))
        out[sv.get("name")] = (int(sv.get("valueReference")), sv.get("causality"), kind.tag, kind.get("start"))
    return root, out


@pytest.mark.parametrize("name", MODELS)
def test_value_references_match_the_c_enum(name):
    src = model_sources(name)
    enum = c_value_references(src.model_dir / "config.h")
    _, variables = xml_variables(src.model_description)
    assert {k: v[0] for k, v in variables.items()} == enum


@pytest.mark.parametrize("name", MODELS)
def test_guid_and_identifier_match_config(name):
    src = model_sources(name)
    config = (src.model_dir / "config.h").read_text()
    token = re.search(r'#define INSTANTIATION_TOKEN "(.*?)"', config).group(1)
    ident = re.search(r'#define MODEL_IDENTIFIER "(.*?)"', config).group(1)
    root, _ = xml_variables(src.model_description)
    assert root.get("guid") == token
    assert root.find("CoSimulation").get("modelIdentifier") == ident == name


@pytest.mark.parametrize("name", MODELS)
def test_declared_start_values_are_what_the_c_code_sets(name):
    src = model_sources(name)
    _, variables = xml_variables(src.model_description)
    inst = Instance(name)
    try:
        for var, (vr, causality, kind, start) in variables.items():
            if start is None:
                continue
            if kind == "Integer":
                got = inst.slave.getInteger([vr])[0]
                assert got == int(start), var
            else:
                got = inst.slave.getReal([vr])[0]
                assert got == pytest.approx(float(start), rel=1e-12, abs=1e-15), var
    finally:
        inst.close()


def test_direct_feedthrough_is_declared_where_the_c_code_has_it():
    # ServoLoop: torque depends at once on the speed input (P part); CmmPlant:
    # motor_speed has no direct dependency on the torque input.
    def deps(name):
        root, _ = xml_variables(model_sources(name).model_description)
        names = [sv.get("name") for sv in root.iter("ScalarVariable")]
        return {names[int(u.get("index")) - 1]: [names[int(i) - 1] for i in (u.get("dependencies") or "").split()]
                for u in root.find("ModelStructure").find("Outputs")}

    servo, plant = deps("ServoLoop"), deps("CmmPlant")
    assert "motor_speed" in servo["motor_torque"]
    assert plant["motor_speed"] == []
    assert plant["accelerometer"] == []
    # and the behaviour matches: changing the servo's speed input changes the torque before any step
    inst = Instance("ServoLoop")
    try:
        inst.set("velocity_command", 1.0)
        t0 = inst.get(["motor_torque"])[0]
        inst.set("motor_speed", 1.0)
        t1 = inst.get(["motor_torque"])[0]
        kp, kt = inst.get(["proportional_gain", "torque_constant"])
        assert t0 - t1 == pytest.approx(kp * kt * 1.0)
    finally:
        inst.close()


@pytest.mark.parametrize("name", MODELS)
def test_parameter_start_values_are_those_fmpy_reads_from_the_built_fmu(name):
    import fmpy

    from cmmvib.fmus.build import ensure_built, parameter_start_values

    description = fmpy.read_model_description(str(ensure_built(name)))
    expected = {v.name: float(v.start) for v in description.modelVariables
                if v.causality == "parameter" and v.type == "Real" and v.start is not None}
    assert parameter_start_values(name) == expected
    assert expected  # the models have real parameters


def test_parameter_start_values_are_a_copy_a_caller_may_edit():
    # the cached dict itself was returned: a caller that edited its defaults (a scenario
    # builder scaling a parameter) changed them for every later caller in the process
    from cmmvib.fmus.build import parameter_start_values

    mine = parameter_start_values("CmmPlant")
    mine["carriage_mass"] *= 2.0
    del mine["belt_stiffness"]
    again = parameter_start_values("CmmPlant")
    assert again["carriage_mass"] == 15.0 and again["belt_stiffness"] == 3e6
