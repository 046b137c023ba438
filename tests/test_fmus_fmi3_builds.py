"""FMI 3.0 builds of CmmPlant and ServoLoop from the same model code as the FMI 2.0 ones:
valid archives, descriptions that agree with the C code and with the FMI 2.0 description,
and the same trajectories to round-off.

The trajectories are compared through fmpy's own FMU2Slave / FMU3Slave wrappers (not
the project's ctypes slaves), so the comparison does not depend on the code that the
runner uses to drive the FMUs.
"""

import re
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from click.testing import CliRunner
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Model, FMU3Slave
from fmpy.validation import validate_fmu

from cmmvib.cli.main import cli
from cmmvib.fmus.build import MODELS, ensure_built, model_sources, source_hash

VARIANTS = [("CmmPlant", "cs"), ("ServoLoop", "cs"), ("CmmPlant", "me")]


def enum_values(config_h, enum_name):
    text = config_h.read_text()
    body = re.search(r"typedef enum \{([^}]*)\} " + enum_name + ";", text).group(1)
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"vr_(\w+)\s*=\s*(\d+)", body)}


def fmi3_xml(name, interface):
    with zipfile.ZipFile(ensure_built(name, fmi_version=3, interface=interface)) as zf:
        return ET.fromstring(zf.read("modelDescription.xml"))


def fmi2_variables(name):
    root = ET.parse(model_sources(name).model_description).getroot()
    return {sv.get("name"): (int(sv.get("valueReference")), sv.get("causality"), next(iter(sv)).tag,
                             next(iter(sv)).get("start")) for sv in root.iter("ScalarVariable")}


# ---------------------------------------------------------------- archives and descriptions

@pytest.mark.parametrize("name, interface", VARIANTS)
def test_fmi3_archives_validate_and_carry_their_sources(name, interface):
    path = ensure_built(name, fmi_version=3, interface=interface)
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert md.fmiVersion == "3.0"
    assert (md.coSimulation is not None) == (interface == "cs")
    assert (md.modelExchange is not None) == (interface == "me")
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
        build = ET.fromstring(zf.read("sources/buildDescription.xml"))
    assert {"sources/fmi3Functions.c", "sources/model.c", "sources/model.h", "sources/config.h",
            "documentation/readme.md", f"binaries/x86_64-linux/{name}.so"} <= names
    assert "sources/fmi2Functions.c" not in names
    defines = [d.get("name") for d in build.iter("PreprocessorDefinition")]
    assert defines == [f"CMMVIB_INTERFACE_{interface.upper()}"]


def test_cli_builds_the_fmi3_archives(tmp_path):
    result = CliRunner().invoke(cli, ["fmus", "build", "--out", str(tmp_path), "--fmi-version", "3"])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["CmmPlant_fmi3.fmu", "ServoLoop_fmi3.fmu"]
    result = CliRunner().invoke(cli, ["fmus", "build", "--out", str(tmp_path), "--fmi-version", "3",
                                      "--interface", "me"])
    assert result.exit_code == 0, result.output
    assert read_model_description(str(tmp_path / "CmmPlant_fmi3_me.fmu")).modelExchange is not None
    result = CliRunner().invoke(cli, ["fmus", "build", "--out", str(tmp_path), "--model", "ServoLoop",
                                      "--fmi-version", "3", "--interface", "me"])
    assert result.exit_code == 2
    assert "ServoLoop has no continuous states" in result.output


def test_variants_that_do_not_exist_are_refused_by_name():
    with pytest.raises(ValueError, match="ServoLoop has no continuous states"):
        ensure_built("ServoLoop", fmi_version=3, interface="me")
    with pytest.raises(ValueError, match="ServoLoop has no continuous states"):
        model_sources("ServoLoop", 2, "me")
    with pytest.raises(ValueError, match="FMI version 4"):
        model_sources("CmmPlant", 4)
    variants = ((2, "cs"), (2, "me"), (3, "cs"), (3, "me"))
    assert len({source_hash("CmmPlant", fmi_version=v, interface=i) for v, i in variants}) == 4


@pytest.mark.parametrize("name, interface", VARIANTS)
def test_fmi3_variables_are_the_fmi2_ones_plus_time(name, interface):
    """Value references, causality, start values and types match the FMI 2.0
    description (the source), and both match the C enum of config.h."""
    root = fmi3_xml(name, interface)
    fmi2 = fmi2_variables(name)
    types = {"Real": "Float64", "Integer": "Int32"}
    variables = {v.get("name"): v for v in root.find("ModelVariables")}
    time = variables.pop("time")
    assert (time.get("valueReference"), time.get("causality")) == ("0", "independent")
    for var, (vr, causality, kind, start) in fmi2.items():
        v = variables.pop(var)
        assert (int(v.get("valueReference")), v.get("causality"), v.tag, v.get("start")) == \
            (vr, causality, types[kind], start), var
    config_h = model_sources(name).model_dir / "config.h"
    assert {k: v[0] for k, v in fmi2.items()} == enum_values(config_h, "ValueReference")
    if interface == "cs":
        assert variables == {}
        step = re.search(r"#define FIXED_SOLVER_STEP (\S+)", config_h.read_text()).group(1)
        assert float(root.find("CoSimulation").get("fixedInternalStepSize")) == float(step)
    else:
        # what is left are the model-exchange states and derivatives, one per C enum entry
        extra = {name: int(v.get("valueReference")) for name, v in variables.items()}
        states = enum_values(config_h, "StateValueReference")
        derivative_vrs = sorted(vr for name, vr in extra.items() if name.startswith("der("))
        assert derivative_vrs == list(range(states["der_motor_angle"], states["der_last"] + 1))
        assert {n: vr for n, vr in extra.items() if not n.startswith("der(")} == {
            k: v for k, v in states.items() if not k.startswith("der_")}


def test_fmi3_dependencies_are_the_fmi2_ones():
    for name in MODELS:
        md2 = read_model_description(str(ensure_built(name)))
        md3 = read_model_description(str(ensure_built(name, fmi_version=3)))
        deps2 = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md2.outputs}
        deps3 = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md3.outputs}
        assert deps2 == deps3
    assert deps3["motor_torque"] == ["motor_speed", "velocity_command"]  # ServoLoop's P part


def test_model_exchange_states_are_in_the_order_of_the_c_state_vector():
    """Set 16 distinct states, read them back by the value references that the
    derivative variables name (``derivative=``), and read the derivative variables
    against fmi3GetContinuousStateDerivatives: the XML order is the C layout."""
    path = ensure_built("CmmPlant", fmi_version=3, interface="me")
    md = read_model_description(str(path))
    fmu = FMU3Model(guid=md.guid, unzipDirectory=extract(str(path)),
                    modelIdentifier=md.modelExchange.modelIdentifier, instanceName="order")
    fmu.instantiate()
    try:
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        assert fmu.updateDiscreteStates()[0] is False
        fmu.enterContinuousTimeMode()
        n = fmu.getNumberOfContinuousStates()
        assert n == md.numberOfContinuousStates == 16
        assert fmu.getNumberOfEventIndicators() == 0
        x = np.arange(1, n + 1) * 1e-3
        fmu.setContinuousStates((np.ctypeslib.ctypes.c_double * n)(*x), n)
        state_vrs = [d.variable.derivative.valueReference for d in md.derivatives]
        assert np.allclose(fmu.getFloat64(state_vrs), x, rtol=0, atol=0)
        derivatives = (np.ctypeslib.ctypes.c_double * n)()
        fmu.getContinuousStateDerivatives(derivatives, n)
        assert np.array_equal(fmu.getFloat64([d.variable.valueReference for d in md.derivatives]),
                              np.array(derivatives))
        # and der(position) is the velocity state: the kinematic rows hold
        by_name = dict(zip([d.variable.name for d in md.derivatives], np.array(derivatives)))
        assert by_name["der(carriage_position)"] == x[3]
        assert by_name["der(motor_angle)"] == x[1]
    finally:
        fmu.terminate()
        fmu.freeInstance()


# ---------------------------------------------------------------- same trajectories

def _inputs(name, k, step):
    t = k * step
    if name == "CmmPlant":  # torque through zero (direction switches), a force pulse, an extension ramp
        return {"motor_torque": 0.3 * np.sin(40 * t) - 0.05, "disturbance_force": 2.0 if 0.1 < t < 0.15 else 0.0,
                "arm_extension": 1.0 - 0.5 * t}
    return {"velocity_command": 12.0 * np.sin(15 * t), "motor_speed": 20.0 * np.cos(9 * t)}  # clipping, saturation


def _simulate(name, fmi_version, n=1600, step=2.5e-4):
    path = ensure_built(name, fmi_version=fmi_version)
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    reals = [v.name for v in md.modelVariables if v.type in ("Real", "Float64") and v.causality != "independent"]
    seed = {"noise_seed": 7} if name == "CmmPlant" else {}
    if fmi_version == 2:
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        set_real, get_real, set_int = fmu.setReal, fmu.getReal, fmu.setInteger
        for key, value in seed.items():
            set_int([vr[key]], [value])
        fmu.enterInitializationMode()
    else:
        fmu = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        fmu.instantiate()
        set_real, get_real, set_int = fmu.setFloat64, fmu.getFloat64, fmu.setInt32
        for key, value in seed.items():
            set_int([vr[key]], [value])
        fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()
    rows = []
    try:
        for k in range(n):
            inputs = _inputs(name, k, step)
            set_real([vr[i] for i in inputs], list(inputs.values()))
            rows.append(get_real([vr[r] for r in reals]))
            fmu.doStep(k * step, step)
        rows.append(get_real([vr[r] for r in reals]))
    finally:
        fmu.terminate()
        fmu.freeInstance()
    return reals, np.array(rows)


@pytest.mark.parametrize("name", MODELS)
def test_fmi2_and_fmi3_builds_give_the_same_trajectories(name):
    names2, fmi2 = _simulate(name, 2)
    names3, fmi3 = _simulate(name, 3)
    assert names2 == names3
    scale = np.maximum(np.max(np.abs(fmi2), axis=0), 1e-300)
    assert np.all(np.abs(fmi3 - fmi2) <= 1e-12 * scale)
    # the run is not trivial: the inputs moved every output
    moved = np.ptp(fmi2, axis=0) > 0
    outputs = [i for i, n in enumerate(names2) if n in {u.variable.name for u in read_model_description(
        str(ensure_built(name))).outputs}]
    assert moved[outputs].all()
    if name == "CmmPlant":
        direction = fmi2[:, names2.index("travel_direction")]
        assert set(direction) == {-1.0, 1.0}
    else:
        assert fmi2[:, names2.index("current_saturated")].max() == 1.0
