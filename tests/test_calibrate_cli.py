"""``cmmvib calibrate``: bad data, the --json structure, the calibrated scenario runs, MCAP input,
the report; CliRunner and the installed console script."""

import json
import pathlib
import shutil
import subprocess

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from cmmvib.calibrate.data import read_measured_data
from cmmvib.cosim.errors import DataError, ScenarioError
from cmmvib.cosim.logreader import read_log
from cmmvib.cosim.scenario import load_scenario
from support.measured_data import STEP_S, measure, write_csv, write_scenario


def _cli():
    from cmmvib.cli.main import cli

    return cli


def _rows(n=40, step=STEP_S):
    t = np.arange(n) * step
    return ["time,command,accel,position"] + [f"{v:.6f},0.0,0.05,0.0" for v in t]


@pytest.mark.parametrize("edit, row, column, message", [
    (lambda rows: [rows[0].replace("accel", "acc")] + rows[1:], 1, "accel", "missing column"),
    (lambda rows: rows[:5] + ["0.0100,abc,0.05,0.0"] + rows[6:], 6, "command", "not a number"),
    (lambda rows: rows[:8] + ["0.0100,0.0,0.05,0.0"] + rows[9:], 9, "time", "does not increase"),
    (lambda rows: rows[:12] + [rows[12].replace(",0.05,", ",nan,")] + rows[13:], 13, "accel",
     "not finite"),
    (lambda rows: rows[:12] + [rows[12].replace(",0.05,", ",,")] + rows[13:], 13, "accel",
     "not a number"),
    (lambda rows: rows[:20] + rows[21:], 21, "time", "a gap of 2 controller steps: about 1 sample missing"),
])
def test_bad_data_names_row_and_column(tmp_path, edit, row, column, message):
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(edit(_rows())) + "\n")
    with pytest.raises(DataError, match=message) as info:
        read_measured_data(path, STEP_S)
    assert (info.value.row, info.value.column) == (row, column)
    scenario = write_scenario(tmp_path / "model.yaml")
    result = CliRunner().invoke(_cli(), ["calibrate", str(path), "--scenario", str(scenario),
                                         "--out", str(tmp_path / "out")])
    assert result.exit_code == 2
    assert f"row {row}" in result.output and f"column '{column}'" in result.output


def test_too_short_data_is_refused_before_any_fit(tmp_path):
    """The diagnostics need a Welch segment (512 samples); 511 are refused, 512 are read."""
    from cmmvib.calibrate.diagnostics import MIN_SAMPLES, SEGMENT

    assert MIN_SAMPLES == SEGMENT
    path = tmp_path / "short.csv"
    path.write_text("\n".join(_rows(MIN_SAMPLES - 1)) + "\n")
    with pytest.raises(DataError, match=f"only {MIN_SAMPLES - 1} samples .*at least {MIN_SAMPLES}") as info:
        read_measured_data(path, STEP_S)
    assert info.value.file == str(path)
    scenario = write_scenario(tmp_path / "model.yaml")
    result = CliRunner().invoke(_cli(), ["calibrate", str(path), "--scenario", str(scenario),
                                         "--out", str(tmp_path / "out")])
    assert result.exit_code == 2 and str(path) in result.output
    assert not (tmp_path / "out").exists()  # nothing written
    path.write_text("\n".join(_rows(MIN_SAMPLES)) + "\n")
    assert read_measured_data(path, STEP_S).time_s.size == MIN_SAMPLES
    rows = _rows(MIN_SAMPLES + 20)  # a sample missing after a blank line: the file's row is named
    path.write_text("\n".join(rows[:6] + [""] + rows[6:300] + rows[301:]) + "\n")
    with pytest.raises(DataError, match="sample interval") as info:
        read_measured_data(path, STEP_S)
    assert info.value.row == 302 and path.read_text().splitlines()[302 - 1].startswith(f"{300 * STEP_S:.6f}")
    path.write_text(_rows(0)[0] + "\n")  # the header alone: the same reason, not "need 3"
    with pytest.raises(DataError, match=f"only 0 samples .*at least {MIN_SAMPLES}"):
        read_measured_data(path, STEP_S)


def test_sample_rate_of_the_whole_file_must_be_the_controller_rate(tmp_path):
    path = tmp_path / "slow.csv"
    path.write_text("\n".join(_rows(step=0.005)) + "\n")
    with pytest.raises(DataError, match=r"0.005 s .*controller step 0.0025 s \(400 Hz\)") as info:
        read_measured_data(path, STEP_S)
    assert (info.value.row, info.value.column) == (3, "time")


def test_columns_are_mapped_by_options(tmp_path):
    t, u, y, x = measure(offset_v=0.04)
    data = write_csv(tmp_path / "renamed.csv", t, u, y, x, columns=("t_s", "u_v", "a_v", "x_m"))
    columns = {"time": "t_s", "command": "u_v", "accel": "a_v", "position": "x_m"}
    measured = read_measured_data(data, STEP_S, columns)
    np.testing.assert_allclose(measured.accel, y, atol=1e-9)
    np.testing.assert_allclose(measured.position, x, atol=1e-9)
    with pytest.raises(DataError, match="--accel-column"):
        read_measured_data(data, STEP_S)


def test_json_structure_and_the_calibrated_scenario_runs(tmp_path):
    t, u, y, x = measure(offset_v=0.04, drift_v_per_s=0.004)
    data = write_csv(tmp_path / "measured.csv", t, u, y, x)
    scenario = write_scenario(tmp_path / "model.yaml")
    out = tmp_path / "cal"
    result = CliRunner().invoke(_cli(), ["calibrate", str(data), "--scenario", str(scenario),
                                         "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    document = json.loads(result.output)
    assert set(document) == {"effects", "fit_percent_before", "fit_percent_after", "unexplained",
                             "warnings", "calibrated_scenario"}
    assert document["warnings"] == []  # the data follow the program; the residual ends white
    assert [set(e) for e in document["effects"]] == [{"name", "parameters", "fit_percent_after", "notes"}]
    assert document["effects"][0]["notes"] == []
    effect = document["effects"][0]
    assert effect["name"] == "sensor_offset_drift"
    assert document["fit_percent_after"] == effect["fit_percent_after"] > document["fit_percent_before"]
    # NRMSE fit recomputed from the report's RMS residuals: 100 (1 - |r| / |y - mean y|)
    details = json.loads((out / "calibration.json").read_text())
    rms = [s["rms_residual"] for s in details["steps"]]
    spread = np.linalg.norm(y - y.mean())
    assert document["fit_percent_before"] == pytest.approx(100 * (1 - rms[0] * np.sqrt(y.size) / spread))
    assert document["fit_percent_after"] == pytest.approx(100 * (1 - rms[-1] * np.sqrt(y.size) / spread))
    calibrated = document["calibrated_scenario"]
    written = yaml.safe_load(pathlib.Path(calibrated).read_text())
    assert written["effects"][0]["name"] == "sensor_offset_drift"
    assert load_scenario(calibrated).effects[0].parameters["offset"] == effect["parameters"]["offset"]
    # cmmvib run runs it: the controller sees the plant's accelerometer plus offset + drift t
    run = CliRunner().invoke(_cli(), ["run", calibrated, "--out", str(tmp_path / "run")])
    assert run.exit_code == 0, run.output
    log = read_log(tmp_path / "run" / "none.mcap")
    tm, measurement = log.signal("controller.measurement")
    ta, raw = log.signal("plant.accelerometer")
    raw_at = raw[np.searchsorted(ta, tm)]
    added = effect["parameters"]["offset"] + effect["parameters"]["drift"] * tm
    lsb = 20.0 / 4096
    np.testing.assert_allclose(measurement - raw_at, added, atol=lsb / 2 + 1e-9)
    # the report has the figures and the same numbers
    text = (out / "calibration.md").read_text()
    assert f"{effect['parameters']['offset']:.6g}" in text
    for name in ("residual.png", "spectrum.png", "correlation.png"):
        assert f"]({name})" in text
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_mcap_log_of_a_run_is_data_and_nothing_is_found_in_it(tmp_path):
    from cmmvib.cosim.runner import run_case

    scenario = load_scenario(write_scenario(tmp_path / "model.yaml"))
    case = run_case(scenario, scenario.cases[0], tmp_path / "run")
    measured = read_measured_data(case.log_path, STEP_S)
    log = read_log(case.log_path)
    np.testing.assert_array_equal(measured.accel, log.signal("controller.measurement")[1])
    assert np.max(measured.command) == pytest.approx(2.0) and np.min(measured.command) == pytest.approx(-2.0)
    _, x = log.signal("plant.carriage_position")
    assert measured.position is not None and measured.position[-1] == pytest.approx(x[-1], abs=1e-4)
    # a position signal asked for by name must be there (as a CSV column must)
    with pytest.raises(DataError, match="nonsense_xyz"):
        read_measured_data(case.log_path, STEP_S, {"position": "nonsense_xyz"})
    stale = tmp_path / "cal" / "spectrum.png"  # an earlier calibration's, into the same --out
    stale.parent.mkdir()
    stale.write_bytes(b"\x89PNG old")
    result = CliRunner().invoke(_cli(), ["calibrate", str(case.log_path), "--scenario",
                                         str(scenario.path), "--out", str(tmp_path / "cal"),
                                         "--json", "--no-figures"])
    assert result.exit_code == 0, result.output
    assert not stale.exists() and "## Figures" not in (tmp_path / "cal" / "calibration.md").read_text()
    document = json.loads(result.output)
    assert document["effects"] == []
    assert document["fit_percent_after"] == document["fit_percent_before"] > 95.0


def test_set_overrides_the_model_to_check_and_the_calibrated_scenario_holds_it(tmp_path):
    # (journey: calibrate had no --set, unlike run and compare: checking the model with
    # another belt meant editing a copy of the scenario)
    from cmmvib.cosim.runner import run_case

    scenario = load_scenario(write_scenario(tmp_path / "model.yaml"))
    case = run_case(scenario, scenario.cases[0], tmp_path / "run")
    fits = {}
    for label, extra in (("as is", []), ("soft belt", ["--set", "plant.parameters.belt_stiffness=1.0e5"])):
        out = tmp_path / label.replace(" ", "_")
        result = CliRunner().invoke(_cli(), ["calibrate", str(case.log_path), "--scenario", str(scenario.path),
                                             "--out", str(out), "--json", "--no-figures",
                                             "--max-effects", "0", *extra])
        assert result.exit_code == 0, result.output
        document = json.loads(result.output)
        fits[label] = document["fit_percent_before"]
        written = pathlib.Path(document["calibrated_scenario"])
    assert fits["as is"] > 95.0 > fits["soft belt"]  # the data are the scenario's own plant's
    assert load_scenario(written).plant.parameters["belt_stiffness"] == 1.0e5
    assert "# with --set plant.parameters.belt_stiffness=1.0e5" in written.read_text()
    bad = CliRunner().invoke(_cli(), ["calibrate", str(case.log_path), "--scenario", str(scenario.path),
                                      "--out", str(tmp_path / "bad"), "--set", "plant.parameters.belt_stifness=1"])
    assert bad.exit_code == 2 and "belt_stifness" in bad.output and "(set by --set)" in bad.output


def test_an_mcap_channel_empty_cut_short_or_with_nan_is_named(tmp_path, monkeypatch):
    # (review: the defects fixed in ident.data's MCAP reader were in calibrate's too: an
    # empty command or position channel was an IndexError traceback, one that ended early
    # was held at its last value over the rest of the data without a word, and a NaN was
    # 'value np.float64(nan)')
    from cmmvib.cosim import logreader

    time = np.arange(600) * STEP_S
    accel = np.sin(time)
    log = logreader.LogData(signals={})
    monkeypatch.setattr(logreader, "read_log", lambda path: log)
    path = tmp_path / "run.mcap"
    path.write_bytes(b"")  # (read_log is replaced: the content is not read)
    cases = [
        ("controller.velocity_command", (np.zeros(0), np.zeros(0)), None,
         r"no samples of 'controller.velocity_command'; need it over the accelerometer's 0 \.\. 1.4975 s"),
        ("controller.velocity_command", (time[:100], np.zeros(100)), None,
         r"'controller.velocity_command' ends at 0.2475 s, before 'controller.measurement' "
         r"\(1.4975 s\): its value at the last 500 samples is unknown"),
        ("plant.carriage_position", (time, np.zeros(600)), (np.zeros(0), np.zeros(0)),
         "no samples of 'plant.carriage_position'"),
        ("plant.carriage_position", (time, np.zeros(600)), (time[:50], np.zeros(50)),
         "'plant.carriage_position' ends at 0.1225 s"),
    ]
    for column, command, position, message in cases:
        log.signals.clear()
        log.signals.update({"controller.measurement": (time, accel), "controller.velocity_command": command})
        if position is not None:
            log.signals["plant.carriage_position"] = position
        with pytest.raises(DataError, match=message) as info:
            read_measured_data(path, STEP_S)
        assert info.value.column == column
    # a command of the controller's rate and a position of the plant's fine step, both
    # ending with the accelerometer, are held as before
    fine = np.arange(6000) * STEP_S / 10
    log.signals.update({"controller.velocity_command": (time, np.arange(600.0)),
                        "plant.carriage_position": (fine, fine)})
    measured = read_measured_data(path, STEP_S)
    assert np.array_equal(measured.command, np.arange(600.0))
    np.testing.assert_allclose(measured.position, time, atol=1e-12)
    accel[5] = np.nan
    with pytest.raises(DataError) as info:
        read_measured_data(path, STEP_S)
    assert "value nan is not finite (sample 5)" in str(info.value)


def test_a_set_value_with_a_line_break_leaves_the_calibrated_scenario_loadable(tmp_path):
    # (review: the header's '# with --set description=a' comment ended at the line break
    # and ' b' began the YAML: 'malformed YAML: mapping values are not allowed here')
    from cmmvib.cosim.runner import run_case

    scenario = load_scenario(write_scenario(tmp_path / "model.yaml"))
    case = run_case(scenario, scenario.cases[0], tmp_path / "run")
    result = CliRunner().invoke(_cli(), ["calibrate", str(case.log_path), "--scenario", str(scenario.path),
                                         "--out", str(tmp_path / "out"), "--json", "--no-figures",
                                         "--max-effects", "0", "--set", "description=a\n b"])
    assert result.exit_code == 0, result.output
    written = pathlib.Path(json.loads(result.output)["calibrated_scenario"])
    assert "# with --set description=a  b\n" in written.read_text()
    assert load_scenario(written).description == "a b"


def test_the_log_of_a_third_party_plant_gives_its_carriage_position_by_the_runs_mapping(tmp_path):
    # A plant with its own name for the carriage position (CmmPlant's description with it
    # renamed: the binary serves value references) logs it as plant.x_m; the default
    # position signal plant.carriage_position is not there, and the measured position was
    # silently not read while the report said it was read from plant.carriage_position.
    from cmmvib.cosim.runner import run_case
    from cmmvib.fmus.build import ensure_built
    from support.thirdparty import edited_fmu

    plant = edited_fmu(ensure_built("CmmPlant"), tmp_path / "Renamed.fmu",
                       ('name="carriage_position"', 'name="x_m"'))
    text = write_scenario(tmp_path / "base.yaml").read_text().replace(
        "  fmu: builtin\n  parameters: {}", f"  fmu: {plant}\n  mapping: {{carriage_position: x_m}}", 1)
    assert "mapping: {carriage_position: x_m}" in text
    scenario_path = tmp_path / "model.yaml"
    scenario_path.write_text(text)
    scenario = load_scenario(scenario_path)
    case = run_case(scenario, scenario.cases[0], tmp_path / "run")
    log = read_log(case.log_path)
    assert "plant.x_m" in log.signals and "plant.carriage_position" not in log.signals
    measured = read_measured_data(case.log_path, STEP_S)
    assert measured.columns["position"] == "plant.x_m"
    t, x = log.signal("plant.x_m")
    held = x[np.searchsorted(t, log.signal("controller.measurement")[0] + 1e-12, side="right") - 1]
    np.testing.assert_array_equal(measured.position, held)
    # named explicitly, the name given is the one read
    assert read_measured_data(case.log_path, STEP_S, {"position": "plant.x_m"}).columns["position"] == "plant.x_m"
    # data without a position do not claim a column they were not read from
    rows = tmp_path / "no_position.csv"
    write_csv(rows, np.arange(600) * STEP_S, np.zeros(600), np.full(600, 0.05))
    without = read_measured_data(rows, STEP_S)
    assert without.position is None and "position" not in without.columns


def test_effects_key_errors_name_the_line(tmp_path):
    path = write_scenario(tmp_path / "model.yaml")
    path.write_text(path.read_text() + "effects:\n  - {name: command_delay, parameters: {delay: 0.002}}\n"
                    "  - {name: stiction, parameters: {force: 1.0}}\n")
    with pytest.raises(ScenarioError, match="unknown effect 'stiction'") as info:
        load_scenario(path)
    assert info.value.line == path.read_text().splitlines().index(
        "  - {name: stiction, parameters: {force: 1.0}}") + 1
    assert info.value.key == "effects[1]"


def test_console_script_exit_code_and_message(tmp_path):
    exe = shutil.which("cmmvib")
    assert exe is not None
    path = tmp_path / "bad.csv"
    rows = _rows()
    path.write_text("\n".join(rows[:7] + ["0.0150,0.0,oops,0.0"] + rows[8:]) + "\n")
    scenario = write_scenario(tmp_path / "model.yaml")
    done = subprocess.run([exe, "calibrate", str(path), "--scenario", str(scenario)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert "row 8" in done.stderr and "column 'accel'" in done.stderr and "not a number" in done.stderr


def test_plant_fmu_by_relative_path_and_a_scenario_event(tmp_path):
    """A plant given as a file next to the scenario (as a third-party one would be), and a
    timed disturbance-force event the replay applies: the model matches data from the same
    plant, and the calibrated scenario written elsewhere still finds the FMU and runs."""
    from cmmvib.fmus.build import ensure_built

    (tmp_path / "model").mkdir()
    shutil.copy(ensure_built("CmmPlant"), tmp_path / "model" / "ThirdPartyPlant.fmu")
    path = write_scenario(tmp_path / "model" / "model.yaml")
    text = path.read_text().replace("plant:\n  fmu: builtin", "plant:\n  fmu: ThirdPartyPlant.fmu")
    path.write_text(text + "events:\n  - {time: 4.0, variable: plant.disturbance_force, "
                           "action: override, value: 30.0}\n")
    scenario = load_scenario(path)
    assert scenario.plant.fmu.name == "ThirdPartyPlant.fmu"
    from cmmvib.cosim.runner import run_case

    case = run_case(scenario, scenario.cases[0], tmp_path / "run")
    out = tmp_path / "elsewhere"
    result = CliRunner().invoke(_cli(), ["calibrate", str(case.log_path), "--scenario", str(path),
                                         "--out", str(out), "--json", "--no-figures",
                                         "--candidates", "sensor_offset_drift,sensor_gain"])
    assert result.exit_code == 0, result.output
    document = json.loads(result.output)
    # the 30 N step at 4 s is in the data and in the replay: nothing to add
    assert document["effects"] == [] and document["fit_percent_after"] > 95.0
    calibrated = pathlib.Path(document["calibrated_scenario"])
    assert calibrated.parent == out
    assert load_scenario(calibrated).plant.fmu == (tmp_path / "model" / "ThirdPartyPlant.fmu").resolve()


def test_runner_wires_command_and_force_effects_around_the_plant(tmp_path):
    """cmmvib run with a command delay and a friction effect: the servo gets the controller's
    command 4 ms late, the plant gets -20 N sat(v / 1 mm/s) one fine step late."""
    from cmmvib.cosim.runner import run_case

    path = write_scenario(tmp_path / "model.yaml")
    path.write_text(path.read_text() + "effects:\n"
                    "  - {name: command_delay, parameters: {delay: 0.004}}\n"
                    "  - {name: coulomb_friction, parameters: {force: 20.0}}\n")
    scenario = load_scenario(path)
    log = read_log(run_case(scenario, scenario.cases[0], tmp_path / "run").log_path)
    tc, command = log.signal("controller.velocity_command")
    ts, servo_in = log.signal("servo.velocity_command")
    held = command[np.clip(np.searchsorted(tc, ts - 0.004 + 1e-9, side="right") - 1, 0, None)]
    np.testing.assert_allclose(servo_in, held, atol=1e-12)
    tv, velocity = log.signal("plant.carriage_velocity")
    tf, force = log.signal("plant.disturbance_force")
    np.testing.assert_array_equal(tv, tf)
    expected = np.r_[0.0, -20.0 * np.clip(velocity[:-1] / 1e-3, -1.0, 1.0)]
    np.testing.assert_allclose(force, expected, atol=1e-9)
    assert np.max(np.abs(force)) == pytest.approx(20.0)


def test_an_unwritable_out_folder_is_refused_before_the_fit(tmp_path, monkeypatch):
    import cmmvib.cli.calibrate as command

    path = tmp_path / "data.csv"
    path.write_text("\n".join(_rows(600)) + "\n")
    blocker = tmp_path / "afile"
    blocker.write_text("")
    monkeypatch.setattr(command, "run_calibration", lambda *a, **k: pytest.fail("the fit ran"))
    scenario = write_scenario(tmp_path / "model.yaml")
    result = CliRunner().invoke(_cli(), ["calibrate", str(path), "--scenario", str(scenario),
                                         "--out", str(blocker / "out")])
    assert result.exit_code == 2, result.output
    assert f"cannot write '{blocker / 'out'}' (--out): Not a directory" in result.output


@pytest.mark.parametrize("header, column, positions", [
    ("time,command,accel,accel", "accel", "3 and 4"),
    ("time,accel,command,accel", "accel", "2 and 4"),
    ("time,command,time,accel", "time", "1 and 3"),
    ("time,command,accel,position,position", "position", "4 and 5"),  # optional, read when there
])
def test_a_column_read_twice_in_the_header_is_an_error_naming_both_positions(tmp_path, header, column,
                                                                           positions):
    path = tmp_path / "dup.csv"
    width = len(header.split(","))
    path.write_text("\n".join([header] + [f"{k * STEP_S:.6f}" + ",0.0" * (width - 1)
                                          for k in range(600)]) + "\n")
    with pytest.raises(DataError, match=f"positions {positions}") as info:
        read_measured_data(path, STEP_S)
    assert (info.value.row, info.value.column) == (1, column)
    # a duplicate the calibration does not read is no problem
    path.write_text("\n".join(["time,command,accel,extra,extra"] + [
        f"{k * STEP_S:.6f},0.0,0.05,1,2" for k in range(600)]) + "\n")
    assert read_measured_data(path, STEP_S).accel.size == 600


def test_a_missing_position_column_gets_the_same_message_as_the_others(tmp_path):
    path = tmp_path / "data.csv"
    path.write_text("\n".join(_rows(600)) + "\n")
    with pytest.raises(DataError) as missing_accel:
        read_measured_data(path, STEP_S, {"accel": "acc"})
    with pytest.raises(DataError) as missing_position:
        read_measured_data(path, STEP_S, {"position": "x_m"})
    assert (missing_position.value.row, missing_position.value.column) == (1, "x_m")
    assert str(missing_position.value).replace("x_m", "acc") == str(missing_accel.value)
    assert "the header has time, command, accel, position" in str(missing_position.value)


@pytest.mark.parametrize("value", ["", " , "])
def test_an_empty_candidate_list_is_an_error_not_all(tmp_path, monkeypatch, value):
    import cmmvib.cli.calibrate as command

    path = tmp_path / "data.csv"
    path.write_text("\n".join(_rows(600)) + "\n")
    monkeypatch.setattr(command, "run_calibration", lambda *a, **k: pytest.fail("the fit ran"))
    result = CliRunner().invoke(_cli(), ["calibrate", str(path), "--scenario",
                                         str(write_scenario(tmp_path / "model.yaml")),
                                         "--candidates", value, "--out", str(tmp_path / "out")])
    assert result.exit_code == 2, result.output
    assert "--candidates" in result.output and "names no effect" in result.output


def _timed_rows(times, fmt="%.9f"):
    return ["time,command,accel"] + [f"{fmt % t},0.0,0.05" for t in times]


@pytest.mark.parametrize("name, times, fmt", [
    ("2 us of jitter", np.arange(6000) * STEP_S + np.random.default_rng(0).normal(0, 2e-6, 6000), "%.9f"),
    ("1 ns of jitter", np.arange(6000) * STEP_S + np.random.default_rng(1).normal(0, 1e-9, 6000), "%.12f"),
    ("Unix-epoch seconds to 1 us", 1.7e9 + np.arange(6000) * STEP_S, "%.6f"),
    ("Unix-epoch seconds to 1 us, 3 us jitter", 1.7e9 + np.arange(6000) * STEP_S
     + np.random.default_rng(2).normal(0, 3e-6, 6000), "%.6f"),
    # intervals of 2 and 3 ms, each stamp within 0.5 ms of k steps (the median interval is
    # 2 or 3 ms: the rate was refused as 333 Hz)
    ("stamps written to 1 ms", np.arange(6000) * STEP_S, "%.3f"),
    ("Unix-epoch seconds to 1 ms", 1.7e9 + 0.0004 + np.arange(6000) * STEP_S, "%.3f"),
])
def test_a_real_loggers_time_stamps_are_accepted_and_taken_as_k_steps(tmp_path, name, times, fmt):
    path = tmp_path / "data.csv"
    path.write_text("\n".join(_timed_rows(times, fmt)) + "\n")
    measured = read_measured_data(path, STEP_S)
    # sample k is at k steps from the first sample, as the replay has it (not the stamps)
    np.testing.assert_array_equal(measured.time_s, np.arange(6000) * STEP_S)


def test_time_stamps_whose_rate_is_off_are_refused_when_the_drift_reaches_half_a_step(tmp_path):
    # each interval 0.2 % long (within the 1 % a logger's jitter may be), 399.2 Hz: the stamps
    # fall behind k steps by 5 us a sample and are half a step (1.25 ms) off after ~250
    times = 1.7e9 + np.arange(800) * STEP_S * 1.002
    path = tmp_path / "data.csv"
    path.write_text("\n".join(_timed_rows(times, "%.6f")) + "\n")
    with pytest.raises(DataError, match="drift") as info:
        read_measured_data(path, STEP_S)
    written = np.loadtxt(path, delimiter=",", skiprows=1, usecols=0)
    deviation = (written - written[0]) - np.arange(written.size) * STEP_S
    first = int(np.flatnonzero(np.abs(deviation) > 0.5 * STEP_S)[0])
    assert first in (250, 251)
    assert info.value.row == first + 2 and info.value.column == "time"
    message = str(info.value)
    assert "+2000 ppm" in message and "(399.202 Hz)" in message and "not the scenario's" in message
    assert "1.7e+09" not in message
    assert f"at {round(written[first] - written[0], 6):.9g} s from the first sample" in message
    # the same rate over a record too short to drift half a step is accepted
    path.write_text("\n".join(_timed_rows(times[:240], "%.6f")) + "\n")
    with pytest.raises(DataError, match="only 240 samples"):  # (too short: but past the time checks)
        read_measured_data(path, STEP_S)


@pytest.mark.parametrize("edit, message", [
    (lambda t: np.r_[t[:301], t[304:]], r"a gap of 4 controller steps: about 3 samples missing"),
    (lambda t: np.sort(np.r_[t, t[300] + 0.0001]), r"0.04 of a controller step: a repeated or inserted"),
    (lambda t: np.r_[t[:301], t[301:] + 0.03 * STEP_S], r"by 3 %, more than the 1 %"),
])
def test_a_gap_a_repeated_sample_and_jitter_are_told_apart_with_times_from_the_first_sample(
        tmp_path, edit, message):
    times = edit(1.7e9 + np.arange(700) * STEP_S)
    path = tmp_path / "data.csv"
    path.write_text("\n".join(_timed_rows(times, "%.6f")) + "\n")
    with pytest.raises(DataError, match=message) as info:
        read_measured_data(path, STEP_S)
    assert info.value.row == 303  # sample 301, at the end of interval 300 (the header is row 1)
    assert f"(time {300 * STEP_S:.9g} -> " in str(info.value) and "1.7e+09" not in str(info.value)


@pytest.mark.parametrize("edit, message", [
    (lambda t: np.r_[t[:301], t[304:]], r"a gap of 4 controller steps: about 3 samples missing"),
    (lambda t: np.r_[t[:301], t[301:] - 0.0012], r"0.4 of a controller step: a repeated or inserted"),
])
def test_stamps_written_to_1_ms_still_show_a_gap_and_a_jump(tmp_path, edit, message):
    """With 1 ms stamps an interval may be 2 or 3 ms at 400 Hz, not 1 or 4: 3 missing
    samples are still a gap, and samples 1.2 ms early from sample 301 on (an interval of
    1.3 ms, written as 1 ms) still an inserted sample."""
    times = edit(np.arange(700) * STEP_S)
    path = tmp_path / "data.csv"
    path.write_text("\n".join(_timed_rows(times, "%.3f")) + "\n")
    with pytest.raises(DataError, match=message) as info:
        read_measured_data(path, STEP_S)
    assert info.value.row == 303


def test_stamps_written_to_1_ms_at_another_rate_are_refused(tmp_path):
    """333 Hz written to 1 ms (intervals of 3 ms): the mean interval is 3 ms, not the
    step, and the rate is refused as 333 Hz, as unquantised stamps are (over spans of
    several intervals, which the rounding moves by less than the tolerance)."""
    path = tmp_path / "data.csv"
    path.write_text("\n".join(_timed_rows(np.arange(700) * 0.003, "%.3f")) + "\n")
    with pytest.raises(DataError, match=r"the median over spans of several intervals, is 0.003 s \(333.333 Hz\)"):
        read_measured_data(path, STEP_S)
    # and a rate 0.4 % off, within a resolution per interval, drifts: refused as such
    path.write_text("\n".join(_timed_rows(np.arange(700) * STEP_S * 1.004, "%.3f")) + "\n")
    with pytest.raises(DataError, match=r"each interval is within 40 % with stamps written to "
                                        r"0.001 s, but they add up\); their mean interval is "):
        read_measured_data(path, STEP_S)


def test_stamps_written_to_1_ms_still_show_samples_taken_off_their_place():
    """100 samples 0.75 ms late (30 % of a step), written to 1 ms: intervals of 2 and 3 ms,
    within a resolution of the step, and within the drift check's half a step, so they
    were accepted (written to 1 us they are refused). A rounded stamp is within half a
    resolution of its sample's time: one of them stamped more than half a resolution (plus
    jitter) off the line nearest to all the stamps is refused, with its row."""
    from cmmvib.calibrate.data import check_sample_times

    k = np.arange(2000)
    true = k * STEP_S + np.where((k >= 300) & (k < 400), 0.00075, 0.0)
    for fmt in ("%.6f", "%.3f"):
        stamps = np.array([float(fmt % x) for x in true])
        with pytest.raises(DataError) as info:
            check_sample_times("d.csv", stamps, STEP_S, "time", 2)
        assert 2 + 300 <= info.value.row < 2 + 400  # one of the late samples (rows from 2)
    assert "later than its place on the line through the stamps, more than half their resolution (0.001 s)" in str(info.value)
    # the rounding alone (every sample in its place) is accepted
    check_sample_times("d.csv", np.array([float("%.3f" % x) for x in k * STEP_S]), STEP_S, "time", 2)


def test_epoch_stamps_written_to_0_1_ms_at_800_hz_are_accepted():
    """1.7e9 s written to 0.1 ms: the float's spacing there (2.4e-7 s) is 0.0024 of the
    resolution, more than the thousandth a stamp had to be a whole multiple to: the
    resolution was not found and the 1.25 ms step's stamps (1.2 or 1.3 ms apart) refused
    as an 833 Hz rate; counted from 0 they were accepted."""
    from cmmvib.calibrate.data import check_sample_times

    step = 0.00125
    for origin in (0.0, 1.7e9):
        stamps = np.array([float("%.4f" % (origin + n * step)) for n in range(4000)])
        check_sample_times("d.csv", stamps, step, "time", 2)
