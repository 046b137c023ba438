"""``cmmvib fmus validate``: a good FMU passes (exit 0), each broken one is named (exit 5)."""

import shutil
import subprocess

import pytest

from cmmvib.cosim.errors import FmuValidationError
from cmmvib.fmus.build import ensure_built

from support.broken_fmus import build_broken_fmu
from support.pythonfmu_plant import VENDOR_MAPPING_YAML, build_vendor_plant
from support.thirdparty import SMALL, fmu_without_binaries, run_cli, write_scenario


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("validate")
    found = {kind: build_broken_fmu(kind, out)
             for kind in ("good", "error_status", "nan", "segfault", "hang", "liar")}
    found["vendor"] = build_vendor_plant(out / "vendor")
    return found


def test_good_fmus_pass_with_exit_code_0(fmus):
    for path in (fmus["good"], ensure_built("CmmPlant"), ensure_built("CmmPlant", fmi_version=3, interface="me")):
        result = run_cli("fmus", "validate", path)
        assert result.exit_code == 0, result.output
        assert "no problems" in result.output and "trial run (400 steps of 0.25 ms, isolated)" in result.output


@pytest.mark.parametrize("kind, expected", [
    ("error_status", "trial run: FMU 'trial' (BrokenPlant_error_status.fmu): fmi2DoStep returned fmi2Error "
                     "at t = 0.009750 s; the FMU said: BrokenPlant: the internal solver diverged"),
    ("nan", "returned a non-finite value for accelerometer at t = 0.010000 s"),
    ("segfault", "in fmi2DoStep at step 40 (t = 0.009750 s): the process was killed by signal 11 (SIGSEGV)"),
    ("hang", "in fmi2DoStep at step 40 (t = 0.009750 s): no answer within 0.5 s"),
    ("liar", "fmi2GetReal for motor_speed, carriage_position, carriage_velocity, accelerometer, "
             "carriage_acceleration returned fmi2Error at t = 0.000000 s; the FMU said: fmi2GetReal: "
             "unknown value reference 14"),
])
def test_each_broken_fmu_is_a_problem_with_exit_code_5(fmus, kind, expected):
    result = run_cli("fmus", "validate", fmus[kind], "--step-timeout", "0.5")
    assert result.exit_code == FmuValidationError.code == 5, result.output
    assert "1 problem(s):" in result.output
    assert expected in result.output


def test_role_checks_against_a_scenario(tmp_path, fmus):
    good = write_scenario(tmp_path, SMALL + f"plant:\n  fmu: {fmus['vendor']}\n" + VENDOR_MAPPING_YAML)
    result = run_cli("fmus", "validate", fmus["vendor"], "--scenario", good, "--trial-steps", "40")
    assert result.exit_code == 0, result.output
    assert "as the plant" in result.output and "plant mapping, units, causality, parameters" in result.output
    # Every problem at once, each with file:line and key (the scenario loader stops at the first).
    bad_mapping = (VENDOR_MAPPING_YAML.replace("{variable: omega_rpm, scale: 0.10471975511965977}", "omega_rpm")
                   .replace("motor_torque: tau_in", "motor_torque: acc_out")
                   .replace("offset_mV: 50.0", "offset_volts: 0.05"))
    bad = write_scenario(tmp_path, SMALL + f"plant:\n  fmu: {fmus['vendor']}\n" + bad_mapping, "bad.yaml")
    lines = bad.read_text().splitlines()
    line = {word: next(i for i, text in enumerate(lines, 1) if word in text)
            for word in ("motor_torque:", "motor_speed:", "offset_volts:")}
    result = run_cli("fmus", "validate", fmus["vendor"], "--scenario", bad, "--trial-steps", "0")
    assert result.exit_code == 5, result.output
    assert "4 problem(s):" in result.output
    assert (f"{bad}:{line['motor_torque:']}: key 'plant.mapping.motor_torque': role 'motor_torque' needs an "
            "input, but 'acc_out' is an output") in result.output
    assert (f"{bad}:{line['motor_speed:']}: key 'plant.mapping.motor_speed': 'omega_rpm' of the FMU "
            "'VendorPlant.fmu' for role 'motor_speed': its unit 'rpm' is 0.10472 rad/s") in result.output
    assert (f"{bad}:{line['offset_volts:']}: key 'plant.parameters.offset_volts': the FMU 'VendorPlant.fmu' "
            "has no parameter 'offset_volts'") in result.output
    accelerometer = next(i for i, text in enumerate(lines, 1) if "accelerometer:" in text)
    assert (f"{bad}:{accelerometer}: key 'plant.mapping.accelerometer': roles 'motor_torque', 'accelerometer' "
            "map to one variable, 'acc_out' of the FMU 'VendorPlant.fmu'") in result.output


def test_the_servo_role_and_an_fmu_that_cannot_play_it(tmp_path, fmus):
    scenario = write_scenario(tmp_path, SMALL)
    result = run_cli("fmus", "validate", fmus["good"], "--scenario", scenario, "--role", "servo",
                     "--trial-steps", "0")
    assert result.exit_code == 5
    assert "key 'servo.mapping.velocity_command': the FMU 'BrokenPlant_good.fmu' has no real input " \
           "'velocity_command' for role 'velocity_command'; its real inputs: motor_torque" in result.output
    result = run_cli("fmus", "validate", ensure_built("ServoLoop"), "--scenario", scenario, "--role", "servo")
    assert result.exit_code == 0, result.output


def test_installed_console_script(tmp_path, fmus):
    """As a user runs it: the console script, its output and exit codes."""
    script = shutil.which("cmmvib")
    assert script is not None
    done = subprocess.run([script, "fmus", "validate", str(fmus["liar"]), "--trial-steps", "10"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 5
    assert "FMI 2.0, co-simulation" in done.stdout and "unknown value reference 14" in done.stdout
    assert "cmmvib: error:" in done.stderr and "1 problem(s)" in done.stderr


def test_an_override_on_a_scaled_variable_is_checked_in_the_runners_unit_as_run_does(tmp_path):
    # arm_extension is declared 0..1; in percent (scale 100 from the FMU value) 50 is half way
    text = SMALL + ("plant:\n  mapping:\n    arm_extension: {variable: arm_extension, scale: 100}\n"
                    "events:\n  - {time: 0.3, variable: plant.arm_extension, action: override, value: 50}\n")
    scenario = write_scenario(tmp_path, text)
    from cmmvib.cosim.scenario import load_scenario

    load_scenario(scenario)  # what run accepts
    result = run_cli("fmus", "validate", ensure_built("CmmPlant"), "--scenario", scenario, "--trial-steps", "0")
    assert result.exit_code == 0, result.output
    assert "no problems" in result.output
    # a value the FMU's range refuses after the conversion is still refused, by both
    bad = write_scenario(tmp_path, text.replace("value: 50}", "value: 150}").replace("scale: 100}", "scale: 1.0}"),
                         "bad.yaml")
    result = run_cli("fmus", "validate", ensure_built("CmmPlant"), "--scenario", bad, "--trial-steps", "0")
    assert result.exit_code == 5 and "key 'events[0].value'" in result.output
    assert "the FMU declares it at most 1, got 150.0" in result.output


@pytest.mark.parametrize("fmi_version, interface, member", [
    (2, "cs", "binaries/linux64/CmmPlant.so"),
    (3, "cs", "binaries/x86_64-linux/CmmPlant.so"),
    (3, "me", "binaries/x86_64-linux/CmmPlant.so"),
])
def test_an_fmu_without_a_binary_for_this_platform_is_a_problem_without_the_trial_run(
        tmp_path, fmi_version, interface, member):
    # A vendor's archive built for Windows only: the loader reads the description alone, so
    # with the trial run skipped it was "no problems" for an FMU that cmmvib run cannot load.
    import sys
    import zipfile

    if not sys.platform.startswith("linux"):
        pytest.skip("the platform folders named here are Linux x86-64's")
    source = ensure_built("CmmPlant", fmi_version=fmi_version, interface=interface)
    with zipfile.ZipFile(source) as zin:
        assert member in zin.namelist()
    windows_only = fmu_without_binaries(source, tmp_path / "windows_only.fmu",
                                        {"binaries/win64/CmmPlant.dll": b"MZ"})
    for trial in ("0", "40"):
        result = run_cli("fmus", "validate", windows_only, "--trial-steps", trial)
        assert result.exit_code == 5, result.output
        assert "1 problem(s):" in result.output
        assert (f"no binary for this platform: the archive has no {member} (binaries for win64 only); "
                "cmmvib runs the FMU's compiled binary, not its sources") in result.output
        assert "trial run (" not in result.output  # not tried: nothing to run
    result = run_cli("fmus", "validate", source, "--trial-steps", "0")
    assert result.exit_code == 0 and "no problems" in result.output, result.output
