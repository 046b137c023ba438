"""The built FMUs as a third-party FMI user sees them: valid, loadable, self-contained."""

import os
import subprocess
import sys
import zipfile

import control
import numpy as np
import pytest
from click.testing import CliRunner
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

from cmmvib.cli.main import cli
from cmmvib.fmus.build import MODELS, ensure_built, model_sources, source_hash
from cmmvib.fmus.reference import REFERENCE_INPUTS, read_reference, simulate_reference

from support.fmu_pair import default_parameters
from support.linear_reference import OUTPUTS, plant_open_loop


@pytest.mark.parametrize("name", MODELS)
def test_validate_fmu_finds_no_problem(name):
    assert validate_fmu(str(ensure_built(name))) == []


def test_servo_alone_with_constant_input_follows_the_pi_law():
    # 1 V command, tacho held at 2 rad/s: error 0.5 rad/s; i = Kp e + Ki e t until 15 A.
    result = simulate_fmu(str(ensure_built("ServoLoop")), stop_time=1.0, step_size=2.5e-4, output_interval=2.5e-3,
                          input=np.array([(0.0, 1.0, 2.0), (1.0, 1.0, 2.0)],
                                         dtype=[("time", float), ("velocity_command", float), ("motor_speed", float)]),
                          fmi_type="CoSimulation")
    t, current = result["time"], result["motor_current"]
    expected = np.minimum(3.0 * 0.5 + 30.0 * 0.5 * t, 15.0)
    assert np.allclose(current, expected, atol=1e-9)
    assert np.allclose(result["motor_torque"], 0.3 * expected, atol=1e-9)


def test_plant_alone_with_constant_torque_moves_as_newton_says():
    # constant torque from rest: after the belt transient, the whole drive accelerates as
    # tau r / (J_m + m r^2) less the guide damping: check the velocity at 1 s analytically.
    result = simulate_fmu(str(ensure_built("CmmPlant")), stop_time=1.0, step_size=2.5e-4, output_interval=2.5e-3,
                          input=np.array([(0.0, 0.05, 0.0, 1.0), (1.0, 0.05, 0.0, 1.0)],
                                         dtype=[("time", float), ("motor_torque", float), ("disturbance_force", float),
                                                ("arm_extension", float)]),
                          fmi_type="CoSimulation")
    J, m, r, b = 2e-4, 15.0, 0.02, 20.0
    m_eff = m + J / r**2
    force = 0.05 / r
    v_end = force / b * (1 - np.exp(-b / m_eff * 1.0))
    assert result["carriage_velocity"][-1] == pytest.approx(v_end, rel=2e-3)


def test_stored_reference_results_match_independent_solutions():
    """The shipped ``reference.csv`` files are right, not only reproducible.

    ServoLoop (command 1 V, speed 2 rad/s held): the PI's current ramps as
    ``K_p e + K_i e t`` with ``e = K_v u - w`` until it saturates at the limit.
    CmmPlant (torque held): every mechanical output against python-control's
    solution of the linear model (tests/support/linear_reference.py); the
    accelerometer against the same plus the sensor offset, its remainder being
    the sensor's seeded noise (mean near 0, standard deviation the parameter's).
    """
    servo = read_reference("ServoLoop")
    p = default_parameters("ServoLoop")
    inputs = REFERENCE_INPUTS["ServoLoop"]
    error = p["speed_gain"] * inputs["velocity_command"] - inputs["motor_speed"]
    current = np.minimum(p["proportional_gain"] * error + p["integral_gain"] * error * servo["time"],
                         p["current_limit"])
    assert servo["time"][-1] > (p["current_limit"] / error - p["proportional_gain"]) / p["integral_gain"]
    np.testing.assert_allclose(servo["motor_current"], current, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(servo["motor_torque"], p["torque_constant"] * current, rtol=1e-12, atol=1e-12)

    plant = read_reference("CmmPlant")
    p = default_parameters("CmmPlant")
    inputs = REFERENCE_INPUTS["CmmPlant"]
    model = plant_open_loop(p, extension=inputs["arm_extension"], direction=1.0)
    exact = control.forced_response(model, plant["time"], np.full(plant["time"].size, inputs["motor_torque"]))
    for i, name in enumerate(OUTPUTS):
        if name == "accelerometer":
            continue
        relative = np.linalg.norm(plant[name] - exact.outputs[i]) / np.linalg.norm(exact.outputs[i])
        assert relative < 1e-5, name  # measured at most 8e-7 (the carriage acceleration)
    remainder = plant["accelerometer"] - p["accelerometer_offset"] - exact.outputs[OUTPUTS.index("accelerometer")]
    assert abs(remainder.mean()) < 4 * p["accelerometer_noise_std"] / np.sqrt(remainder.size)
    assert remainder.std() == pytest.approx(p["accelerometer_noise_std"], rel=0.1)


@pytest.mark.parametrize("name", MODELS)
def test_fresh_build_reproduces_the_stored_reference_result(name):
    """A change detector, not a correctness test (the one above checks the stored
    results): any change of the physics must show up as a reviewed change of the
    shipped reference, which FMI tools compare against."""
    stored = read_reference(name)
    fresh = simulate_reference(name)
    for column in stored:
        assert np.allclose(fresh[column], stored[column], rtol=1e-9, atol=1e-12), column


def test_archives_carry_sources_and_documentation(tmp_path):
    result = CliRunner().invoke(cli, ["fmus", "build", "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    for name in MODELS:
        path = tmp_path / "out" / f"{name}.fmu"
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
        assert {"modelDescription.xml", "sources/model.c", "sources/config.h", "sources/fmi2Functions.c",
                "sources/model.h", "documentation/readme.md"} <= names
        assert any(n.startswith("binaries/") and n.endswith((".so", ".dylib")) for n in names)
        assert validate_fmu(str(path)) == []


def test_the_cache_key_follows_the_sources(tmp_path, monkeypatch):
    import shutil

    from cmmvib.fmus import build as build_module

    copy = tmp_path / "fmus"
    shutil.copytree(build_module._HERE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    before = source_hash("CmmPlant")
    monkeypatch.setattr(build_module, "_HERE", copy)
    monkeypatch.setattr(build_module, "_COMMON", copy / "common")
    assert source_hash("CmmPlant") == before
    model_c = copy / "CmmPlant" / "model.c"
    model_c.write_text(model_c.read_text().replace("d->carriage_mass = 15.0;", "d->carriage_mass = 16.0;"))
    assert source_hash("CmmPlant") != before


def test_the_cache_key_follows_the_fmi_headers_and_the_packing(tmp_path, monkeypatch):
    # another FMPy (its FMI headers) or another build.py (how archives are packed) builds anew
    import shutil

    from cmmvib.fmus import build as build_module

    before = {variant: source_hash("CmmPlant", fmi_version=variant[0], interface=variant[1])
              for variant in ((2, "cs"), (2, "me"), (3, "cs"))}
    headers = tmp_path / "c-code"
    headers.mkdir()
    for header in build_module._fmi_headers():
        shutil.copy(header, headers / header.name)
    monkeypatch.setattr(build_module, "_fmi_header_dir", lambda: headers)
    build_module._fmi_headers.cache_clear()
    try:
        assert source_hash("CmmPlant") == before[(2, "cs")]
        header = headers / "fmi2FunctionTypes.h"
        header.write_text(header.read_text() + "\n/* another FMPy */\n")
        build_module._fmi_headers.cache_clear()
        assert source_hash("CmmPlant") != before[(2, "cs")]
    finally:
        build_module._fmi_headers.cache_clear()
    assert any(path.name == "build.py" for path in model_sources("CmmPlant").all_files())


def test_an_unwritable_cache_is_a_build_error_naming_it(tmp_path, monkeypatch):
    from cmmvib.cosim.errors import BuildError

    not_a_folder = tmp_path / "afile"
    not_a_folder.write_text("")
    monkeypatch.setenv("CMMVIB_CACHE", str(not_a_folder))
    with pytest.raises(BuildError, match=r"the FMU build cache .*afile.* cannot be written.*set CMMVIB_CACHE"):
        ensure_built("ServoLoop")
    result = subprocess.run([sys.executable, "-m", "cmmvib.cli.main", "fmus", "info", "ServoLoop"],
                            capture_output=True, text=True, check=False, env=dict(os.environ))
    assert result.returncode != 0 and "Traceback" not in result.stderr
    assert "cannot be written" in result.stderr


def test_the_fmi2_model_exchange_archive_builds_from_its_own_sources(tmp_path):
    # FMI 2.0 cannot declare a define for its sources: the files the description lists
    # must build the model-exchange binary by themselves (an importer compiling them)
    from cmmvib.fmus import build as build_module

    archive = ensure_built("CmmPlant", interface="me")
    unzipped = tmp_path / "me"
    with zipfile.ZipFile(archive) as zf:
        zf.extractall(unzipped)
    import xml.etree.ElementTree as ET

    description = ET.parse(unzipped / "modelDescription.xml").getroot()
    listed = [f.get("name") for f in description.find("ModelExchange").iter("File")]
    assert listed == ["fmi2FunctionsME.c", "model.c"]
    binary = next((unzipped / "binaries").rglob("CmmPlant.so"))
    original = simulate_fmu(str(unzipped), fmi_type="ModelExchange", stop_time=0.2, output=["carriage_velocity"],
                            input=np.array([(0.0, 0.5)], dtype=[("time", float), ("motor_torque", float)]))
    command = [build_module.c_compiler(), "-std=c99", "-O2", "-fPIC", "-shared", "-I", str(unzipped / "sources"),
               "-I", str(build_module._fmi_header_dir()), *[str(unzipped / "sources" / f) for f in listed],
               "-o", str(binary), "-lm"]
    subprocess.run(command, check=True, capture_output=True)
    rebuilt = simulate_fmu(str(unzipped), fmi_type="ModelExchange", stop_time=0.2, output=["carriage_velocity"],
                           input=np.array([(0.0, 0.5)], dtype=[("time", float), ("motor_torque", float)]))
    assert np.allclose(rebuilt["carriage_velocity"], original["carriage_velocity"], rtol=0, atol=1e-12)
    assert np.ptp(original["carriage_velocity"]) > 0.01


def test_a_compile_error_is_a_clear_build_error(tmp_path, monkeypatch):
    import shutil

    from cmmvib.cosim.errors import BuildError
    from cmmvib.fmus import build as build_module

    copy = tmp_path / "fmus"
    shutil.copytree(build_module._HERE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    (copy / "ServoLoop" / "model.c").write_text("this is not C\n")
    monkeypatch.setattr(build_module, "_HERE", copy)
    monkeypatch.setattr(build_module, "_COMMON", copy / "common")
    monkeypatch.setenv("CMMVIB_CACHE", str(tmp_path / "cache"))
    with pytest.raises(BuildError, match="building the ServoLoop FMU failed"):
        build_module.ensure_built("ServoLoop")


def test_fmus_info_lists_the_contract_variables():
    result = subprocess.run([sys.executable, "-m", "cmmvib.cli.main", "fmus", "info", "CmmPlant"],
                            capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
    for name in ("motor_torque", "disturbance_force", "arm_extension", "motor_speed", "carriage_position",
                 "carriage_velocity", "carriage_acceleration", "tip_acceleration", "accelerometer"):
        assert f"    {name} [" in result.stdout or f"    {name} (no unit declared)" in result.stdout
    assert "    arm_extension (no unit declared)" in result.stdout  # dimensionless, not "[1]"
