"""Bad scenarios: each gives one clear error naming file, line and key, and exit code 2."""

import shutil
import subprocess
import sys
import textwrap

import pytest
from click.testing import CliRunner

from cmmvib.cli.main import cli
from cmmvib.cosim.errors import ScenarioError
from cmmvib.cosim.scenario import load_scenario, scenario_folder

GOOD = """\
schema_version: 1
name: small
timing:
  initial_rest: 0.5
motion:
  moves:
    - {direction: +X, command: 2.0, duration: 0.5, dwell: 0.5}
    - {direction: -X, speed: 0.1, duration: 0.5, dwell: 0.5}
cases:
  - none
"""


def _write(tmp_path, text, name="scenario.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_good_scenario_loads_with_defaults(tmp_path):
    scenario = load_scenario(_write(tmp_path, GOOD))
    assert scenario.fine_step_ns == 250_000 and scenario.controller_step_ns == 2_500_000
    moves = scenario.motion.moves
    assert moves[0].command_v == 2.0 and moves[1].command_v == pytest.approx(0.1 / 0.05)
    assert moves[1].direction == -1 and scenario.cases[0].type == "none"
    assert scenario.stop_time_ns() == int(2.5e9)
    events = scenario.motion.events()
    assert [e.label for e in events] == ["start(+X)", "stop(+X)", "start(-X)", "stop(-X)"]
    assert [e.time_ns for e in events] == [500_000_000, 1_000_000_000, 1_500_000_000, 2_000_000_000]


def test_a_key_path_points_at_its_line_or_its_nearest_parent_never_at_line_one(tmp_path):
    scenario = load_scenario(_write(tmp_path, GOOD))
    assert scenario.where(("motion", "moves", 1, "duration")) == (scenario.path, 8)
    assert scenario.where(("motion", "moves", 1, "arm_extension")) == (scenario.path, 8)
    assert scenario.where(("timing", "fine_step")) == (scenario.path, 3)
    # not in the file at all (the default servo's mapping): no line rather than line 1
    assert scenario.where(("servo", "mapping", "velocity_command")) == (scenario.path, None)


BAD = [
    ("malformed", GOOD.replace("  moves:\n", "  moves: [\n"), r"malformed YAML", None),
    ("unknown key", GOOD.replace("  initial_rest: 0.5\n", "  initial_rest: 0.5\n  fine_stpe: 0.001\n"),
     r"scenario.yaml:5: key 'timing.fine_stpe': unknown key", 5),
    ("wrong type", GOOD.replace("command: 2.0", "command: fast"),
     r"scenario.yaml:7: key 'motion.moves\[0\].command': expected a number", 7),
    ("negative duration", GOOD.replace("duration: 0.5, dwell: 0.5}\n    - {direction: -X",
                                       "duration: -0.5, dwell: 0.5}\n    - {direction: -X"),
     r"scenario.yaml:7: key 'motion.moves\[0\].duration': must be positive", 7),
    ("missing fmu", GOOD.replace("name: small\n", "name: small\nplant:\n  fmu: nowhere/plant.fmu\n"),
     r"scenario.yaml:4: key 'plant.fmu': FMU file .*nowhere/plant.fmu' does not exist", 4),
    # (an existing folder was said not to exist)
    ("fmu is a folder", GOOD.replace("name: small\n", "name: small\nplant:\n  fmu: .\n"),
     r"scenario.yaml:4: key 'plant.fmu': '.*' is a folder; expected an FMU file \(.fmu, a zip archive\)", 4),
    ("fmu is a device", GOOD.replace("name: small\n", "name: small\nplant:\n  fmu: /dev/null\n"),
     r"scenario.yaml:4: key 'plant.fmu': '/dev/null' is not a regular file; expected an FMU file", 4),
    ("bad version", GOOD.replace("schema_version: 1", "schema_version: 7"),
     r"scenario.yaml:1: key 'schema_version': unsupported schema version 7", 1),
    ("bad direction", GOOD.replace("direction: +X", "direction: +Y"),
     r"key 'motion.moves\[0\].direction': '\+Y' is not one of \+X, -X", 7),
    ("both speed and command", GOOD.replace("speed: 0.1,", "speed: 0.1, command: 1.0,"),
     r"key 'motion.moves\[1\]': give exactly one of 'speed'", 8),
    ("off-grid duration", GOOD.replace("duration: 0.5, dwell: 0.5}\n    - {direction: -X",
                                       "duration: 0.5001, dwell: 0.5}\n    - {direction: -X"),
     r"not a multiple of the controller step", 7),
    # the scenario goes into its logs as JSON: a TypeError traceback as the log started
    ("binary value", GOOD.replace("name: small\n", "name: small\ndescription: !!binary aGVsbG8=\n"),
     r"scenario.yaml:3: key 'description': a !!binary value, which a scenario cannot hold", 3),
    ("set value", GOOD.replace("name: small\n", "name: small\ndescription:\n  notes: !!set {a: null}\n"),
     r"scenario.yaml:4: key 'description.notes': a !!set value, which a scenario cannot hold", 4),
    # (a datetime.date: a TypeError traceback as the log started, as for !!binary)
    ("timestamp value", GOOD.replace("name: small\n", "name: small\ndescription: !!timestamp 2024-01-01\n"),
     r"scenario.yaml:3: key 'description': a !!timestamp value, which a scenario cannot hold", 3),
    ("timestamp key", GOOD.replace("name: small\n", "name: small\ndescription: {!!timestamp 2024-01-01: x}\n"),
     r"scenario.yaml:3: key 'description.2024-01-01': a !!timestamp key, which a scenario cannot hold", 3),
    # a tagged scalar its constructor cannot read: a ValueError, KeyError or AttributeError traceback
    ("bad int tag", GOOD.replace("name: small\n", "name: small\nseed: !!int 0b1\n"),
     r"scenario.yaml:3: malformed YAML: '0b1' is not a valid !!int", 3),
    ("bad bool tag", GOOD.replace("name: small\n", "name: small\ndescription: !!bool maybe\n"),
     r"scenario.yaml:3: malformed YAML: 'maybe' is not a valid !!bool", 3),
    # a lone surrogate (a double-quoted "\ud800", no character): a UnicodeEncodeError traceback as
    # the log's metadata (the name), the run's folder or the J(s) table (a case name) was written
    ("surrogate in the name", GOOD.replace("name: small\n", 'name: "small\\ud800"\n'),
     r"scenario.yaml:2: key 'name': it holds \\ud800, a lone UTF-16 surrogate", 2),
    ("surrogate in a case name", GOOD.replace("  - none\n", '  - {name: "n\\udc80", type: none}\n'),
     r"scenario.yaml:10: key 'cases\[0\].name': it holds \\udc80, a lone UTF-16 surrogate", 10),
    ("surrogate in a key", GOOD.replace("name: small\n", 'name: small\ndescription: {"k\\ud800": 1}\n'),
     r"scenario.yaml:3: key 'description': its key 'k\\ud800' holds \\ud800", 3),
    ("bad timestamp tag", GOOD.replace("name: small\n", "name: small\ndescription: !!timestamp soon\n"),
     r"scenario.yaml:3: malformed YAML: 'soon' is not a valid !!timestamp", 3),
]


@pytest.mark.parametrize("label, text, message, line", BAD, ids=[b[0] for b in BAD])
def test_bad_scenario_gives_one_clear_error_and_exit_2(tmp_path, label, text, message, line):
    path = _write(tmp_path, text)
    with pytest.raises(ScenarioError, match=message) as info:
        load_scenario(path)
    if line is not None:
        assert info.value.line == line
    assert info.value.file == str(path)
    result = CliRunner().invoke(cli, ["run", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2
    lines = [x for x in result.output.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("cmmvib: error: ") and str(path) in lines[0]
    assert not (tmp_path / "out").exists()


def test_fmu_lacking_a_mapped_variable(tmp_path):
    from cmmvib.fmus.build import ensure_built

    fmu = shutil.copy(ensure_built("CmmPlant"), tmp_path / "ThirdParty.fmu")
    text = GOOD.replace("name: small\n", "name: small\nplant:\n  fmu: ThirdParty.fmu\n  mapping:\n"
                                         "    accelerometer: accel_volts\n")
    path = _write(tmp_path, text)
    with pytest.raises(ScenarioError, match=r"no real output 'accel_volts' for role 'accelerometer'") as info:
        load_scenario(path)
    assert info.value.line == 6 and info.value.key == "plant.mapping.accelerometer"
    assert fmu.exists()
    bad_parameter = GOOD.replace("name: small\n", "name: small\nplant:\n  parameters:\n    belt_stifness: 1e5\n")
    with pytest.raises(ScenarioError, match=r"no parameter 'belt_stifness'") as info:
        load_scenario(_write(tmp_path, bad_parameter, "p.yaml"))
    assert info.value.line == 5


def test_set_overrides_are_validated_and_named(tmp_path):
    path = _write(tmp_path, GOOD)
    scenario = load_scenario(path, ["motion.cycles=3", "motion.moves.1.duration=1.0"])
    assert scenario.motion.cycles == 3 and scenario.motion.moves[1].duration_s == 1.0
    with pytest.raises(ScenarioError, match=r"key 'motion.moves\[0\].dwell': must be at least 0.0.*--set"):
        load_scenario(path, ["motion.moves.0.dwell=-1"])
    with pytest.raises(ScenarioError, match=r"no list item 5 \(the list has 2\)") as info:
        load_scenario(path, ["motion.moves.5.dwell=1"])
    assert info.value.file == str(path)
    result = CliRunner().invoke(cli, ["run", str(path), "--set", "seed=abc"])
    assert result.exit_code == 2 and "key 'seed': expected a number" in result.output
    # the notation of the errors works too
    scenario = load_scenario(path, ["motion.moves[0].duration=1.5"])
    assert scenario.motion.moves[0].duration_s == 1.5
    with pytest.raises(ScenarioError, match=r"key 'motion.moves\[1\].dwell': must be at least 0.0.*--set"):
        load_scenario(path, ["motion.moves[1].dwell=-1"])
    # a key whose own name holds brackets (a structured FMU parameter) stays one key
    from cmmvib.cosim.scenario import apply_overrides

    data = {"plant": {"parameters": {}}, "motion": {"moves": [{}]}}
    apply_overrides(data, ["plant.parameters.k[2]=5", "motion.moves[0].dwell=1"])
    assert data == {"plant": {"parameters": {"k[2]": 5}}, "motion": {"moves": [{"dwell": 1}]}}


def test_a_bad_case_parameter_names_the_case_its_key_and_the_setting(tmp_path):
    path = _write(tmp_path, GOOD.replace("  - none\n", "  - none\n  - {name: mine, type: adaptive, "
                                                      "parameters: {max_order: 0}}\n"))
    result = CliRunner().invoke(cli, ["run", str(path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert ("scenario.yaml:11: key 'cases[1].parameters': case 'mine': controller setting "
            "'max_order' must be an integer >= 1, got 0") in result.output
    # given by --set, the error says so and points at no line of the file
    result = CliRunner().invoke(cli, ["run", str(_write(tmp_path, GOOD, "good.yaml")), "--out",
                                      str(tmp_path / "o"), "--set",
                                      "cases=[{name: a, type: adaptive, parameters: {max_order: -1}}]"])
    assert result.exit_code == 2
    assert "good.yaml: key 'cases[0].parameters'" in result.output and "(set by --set)" in result.output
    assert "'max_order'" in result.output and "Traceback" not in result.output
    # one parameter of a file's case set by --set: the same
    result = CliRunner().invoke(cli, ["run", str(path), "--out", str(tmp_path / "o"), "--set",
                                      "cases.1.parameters.max_order=0"])
    assert result.exit_code == 2 and "(set by --set)" in result.output
    assert "scenario.yaml: key 'cases[1].parameters'" in result.output  # no line: the file does not say 0


def test_output_folders_that_cannot_be_created_are_named(tmp_path):
    """--out under a regular file: exit 2, the path and the reason, no traceback, nothing run."""
    path = _write(tmp_path, GOOD)
    blocker = tmp_path / "afile"
    blocker.write_text("")
    for args in (["run", str(path), "--out", str(blocker / "x")],
                 ["fmus", "build", "--out", str(blocker / "x")]):
        result = CliRunner().invoke(cli, args)
        assert result.exit_code == 2, (args, result.output)
        assert "Traceback" not in result.output and not isinstance(result.exception, OSError)
        assert f"cannot write '{blocker / 'x'}'" in result.output and "Not a directory" in result.output
    result = CliRunner().invoke(cli, ["fmus", "info", str(path)])
    assert result.exit_code == 2 and "is not an FMU fmpy can read" in result.output


@pytest.mark.parametrize("variable, time_s, acts", [
    ("plant.disturbance_force", 2.49975, True),   # the plant's last 0.25 ms step
    ("plant.disturbance_force", 2.4999, False),
    ("controller.measurement", 2.4975, True),     # the controller's last 2.5 ms step
    ("controller.measurement", 2.498, False),
    ("plant.disturbance_force", 100.0, False),
])
def test_an_event_that_would_never_act_is_refused_before_the_run(tmp_path, variable, time_s, acts):
    """The run ends at 2.5 s; an event acts at its slave's first step at or after its time."""
    path = _write(tmp_path, GOOD + f"events:\n  - {{time: {time_s}, variable: {variable}, action: override, "
                                   "value: 1.0}\n")
    scenario = load_scenario(path)  # loading accepts it (calibrate replays over its data's length)
    if acts:
        scenario.check_events_act()
        return
    with pytest.raises(ScenarioError, match=r"after the (plant|controller)'s last step of the run") as info:
        scenario.check_events_act()
    assert (info.value.file, info.value.line, info.value.key) == (str(path), 12, "events[0].time")
    result = CliRunner().invoke(cli, ["run", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2 and "would never take effect" in result.output
    assert not (tmp_path / "out").exists()


def test_unknown_case_type_names_the_registered_ones(tmp_path):
    path = _write(tmp_path, GOOD.replace("  - none\n", "  - {name: mine, type: magic}\n"))
    result = CliRunner().invoke(cli, ["run", str(path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert "unknown controller case type 'magic'" in result.output and "none" in result.output
    assert "scenario.yaml:10" in result.output


def test_installed_console_script_exits_2(tmp_path):
    path = _write(tmp_path, GOOD.replace("cycles", "cycles").replace("name: small", "name: small\nnonsense: 1"))
    exe = shutil.which("cmmvib") or pytest.fail("the cmmvib console script is not installed")
    done = subprocess.run([exe, "run", str(path)], capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 2
    assert "scenario.yaml:3: key 'nonsense': unknown key" in done.stderr
    assert sys.executable


@pytest.mark.parametrize("override, key", [
    ("timing.fine_step=.inf", "timing.fine_step"),
    ("motion.cycles=.nan", "motion.cycles"),
    ("motion.moves.0.duration=.inf", "motion.moves[0].duration"),
    ("converters.dac_range=.inf", "converters.dac_range"),
    ("events=[{time: .nan, variable: plant.disturbance_force, action: override, value: 1}]", "events[0].time"),
    ("cases=[{name: a, type: adaptive, parameters: {max_order: .inf}}]", "cases[0].parameters"),
    ("plant.parameters.carriage_mass=.nan", "plant.parameters.carriage_mass"),
    ("plant.parameters.noise_seed=1.5", "plant.parameters.noise_seed"),
    ("plant.parameters.belt_stiffness=1e15", "plant.parameters.belt_stiffness"),  # max 1e9
    ("cases=[{name: ../escaped, type: none}]", "cases[0].name"),
    ("cases=[{name: '', type: none}]", "cases[0].name"),
])
def test_non_finite_numbers_bad_parameter_values_and_path_like_case_names_are_refused(tmp_path, override, key):
    from cmmvib.cosim.runner import check_cases

    with pytest.raises(ScenarioError) as info:  # (case parameters: before any case runs)
        check_cases(load_scenario(_write(tmp_path, GOOD), [override]))
    assert info.value.key == key and "(set by --set)" in str(info.value)


def test_exponents_without_a_dot_are_numbers_as_in_yaml_1_2(tmp_path):
    """PyYAML (YAML 1.1) reads 4e-4 as a string; a scenario reads it as the number."""
    text = GOOD.replace("  - none\n", "  - {name: a, type: adaptive, parameters: {measurement_noise: 4e-4}}\n")
    scenario = load_scenario(_write(tmp_path, text), ["plant.parameters.noise_seed=1e3"])
    assert scenario.cases[0].parameters["measurement_noise"] == 4e-4
    assert scenario.plant.parameters["noise_seed"] == 1000
    assert load_scenario(_write(tmp_path, GOOD), ["name=1e5abc"]).name == "1e5abc"  # not a number


def test_a_scenario_that_is_not_utf8_is_named(tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes(GOOD.replace("name: small", "name: caf\xe9").encode("latin-1"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value) == f"{path}: not UTF-8 text: byte 0xe9 at line 2, column 10; save the file as UTF-8"
    from cmmvib.fmus.build import ensure_built

    for command in (["run", str(path)], ["fmus", "validate", str(ensure_built("CmmPlant")), "--scenario", str(path)]):
        result = CliRunner().invoke(cli, command)
        assert result.exit_code == 2 and "not UTF-8 text" in result.output, (command, result.output)


@pytest.mark.parametrize("name", ["../../escaped", "", ".hidden", "a/b", "a\\\\b"])
def test_a_scenario_name_that_is_not_a_folder_name_is_refused_as_the_output_folder(tmp_path, name):
    # the name is the default output folder, runs/<name>, and compare's OUT/<name>: a path
    # would write elsewhere; with --out, run does not use it
    path = _write(tmp_path, GOOD.replace("name: small", f'name: "{name}"'))
    scenario = load_scenario(path)
    with pytest.raises(ScenarioError) as info:
        scenario_folder(scenario)
    assert info.value.key == "name" and "scenario name" in str(info.value) and "--out" in str(info.value)
    result = CliRunner().invoke(cli, ["compare", str(path), "--out", str(tmp_path / "c")])
    assert result.exit_code == 2 and "is the output folder" in result.output, result.output
    result = CliRunner().invoke(cli, ["run", str(path), "--out", str(tmp_path / "r")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "r" / "none.mcap").is_file()


def test_errors_found_after_loading_about_a_key_set_by_set_say_so_and_name_no_line(tmp_path):
    # The output folder's name and an event that would never act are checked after the file
    # loads; for a key --set gave, they named the file's line of the value --set replaced
    # (line 2, "name: small", a good name) or nothing, where the loader says "(set by --set)".
    events = "events:\n  - {time: 0.2, variable: plant.disturbance_force, action: override, value: 1.0}\n"
    path = _write(tmp_path, GOOD + events)
    with pytest.raises(ScenarioError) as info:
        scenario_folder(load_scenario(path, ["name=a/b"]))
    assert (info.value.line, info.value.key) == (None, "name")
    assert str(info.value).endswith("give another name, or --out (set by --set)")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, ["events.0.time=100"]).check_events_act()
    assert (info.value.line, info.value.key) == (None, "events[0].time")
    assert str(info.value).endswith("the event would never take effect (set by --set)")
    # from the file itself: its line, and no note
    with pytest.raises(ScenarioError) as info:
        scenario_folder(load_scenario(_write(tmp_path, GOOD.replace("name: small", "name: a/b"), "f.yaml")))
    assert info.value.line == 2 and "--set" not in str(info.value)
    with pytest.raises(ScenarioError) as info:
        load_scenario(_write(tmp_path, GOOD + events.replace("0.2", "100"), "e.yaml"), ["name=other"]).check_events_act()
    assert info.value.line == 12 and "--set" not in str(info.value)
    result = CliRunner().invoke(cli, ["run", str(path), "--set", "name=a/b"])
    assert result.exit_code == 2
    assert result.output.startswith(f"cmmvib: error: {path}: key 'name': scenario name 'a/b'"), result.output
    # effects are connected when the run is built
    result = CliRunner().invoke(cli, ["run", str(path), "--out", str(tmp_path / "o"), "--set",
                                      "plant.mapping.disturbance_force=null", "--set",
                                      "effects=[{name: coulomb_friction, parameters: {force: 8}}]"])
    assert result.exit_code == 2
    assert result.output.strip() == (
        f"cmmvib: error: {path}: key 'effects': the plant FMU has no input for a force on the carriage "
        "(role 'disturbance_force'), which a force effect drives; map one with "
        "'plant.mapping.disturbance_force' (set by --set)"), result.output


def test_a_scenario_named_by_its_file_says_so(tmp_path):
    path = _write(tmp_path, GOOD.replace("name: small\n", ""), name=".hidden.yaml")
    with pytest.raises(ScenarioError, match=r"the file's name '.hidden' \(the scenario has no 'name'\)"):
        scenario_folder(load_scenario(path))
    assert load_scenario(_write(tmp_path, GOOD.replace("name: small", "name: 2024"), "n.yaml")).name == "2024"


def test_an_event_value_outside_the_fmus_declared_range_is_refused_when_the_file_loads(tmp_path):
    text = GOOD + "events:\n  - {time: 0.2, variable: plant.arm_extension, action: override, value: 5}\n"
    path = _write(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key == "events[0].value"
    assert "'arm_extension' of the FMU 'CmmPlant.fmu': the FMU declares it at most 1, got 5" in str(info.value)
    # a bias cannot be checked before the run (it adds to the value then), an in-range override passes
    load_scenario(_write(tmp_path, text.replace("value: 5", "value: 0.5"), "ok.yaml"))
    load_scenario(_write(tmp_path, text.replace("override, value: 5", "bias, value: 5"), "bias.yaml"))


def test_an_event_on_an_output_names_the_event_and_reads_well(tmp_path):
    path = _write(tmp_path, GOOD + "events:\n  - {time: 0.2, variable: controller.velocity_command, "
                                   "action: override, value: 1}\n")
    result = CliRunner().invoke(cli, ["run", str(path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2, result.output
    assert "key 'events[0].variable'" in result.output
    assert "only inputs and parameters can be manipulated, and this is an output" in result.output


@pytest.mark.parametrize("line, key, message", [
    ("  initial_rest: 1:30", "timing.initial_rest", "expected a number, got str '1:30'"),  # YAML 1.1: 90
    ("seed: yes", "seed", "expected a number, got str 'yes'"),
    ("seed: 2024-01-01", "seed", "expected a number, got str '2024-01-01'"),  # YAML 1.1: a date
])
def test_yaml_11_scalars_are_not_read_as_numbers_or_booleans(tmp_path, line, key, message):
    text = GOOD.replace("  initial_rest: 0.5", line) if "initial_rest" in line else GOOD + line + "\n"
    with pytest.raises(ScenarioError) as info:
        load_scenario(_write(tmp_path, text))
    assert info.value.key == key and message in str(info.value)
    on = GOOD.replace("  - none\n", "  - {name: a, type: adaptive, parameters: {use_cusum: yes}}\n")
    result = CliRunner().invoke(cli, ["run", str(_write(tmp_path, on, "on.yaml")), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "'use_cusum' must be true or false, got 'yes'" in result.output


def test_an_override_on_a_converted_variable_is_in_the_runners_unit(tmp_path):
    # arm_extension mapped with a scale: the override's 1.5 is the role's value, the FMU
    # gets 0.75, inside its [0, 1]; the load does not hold it against the FMU's range
    text = GOOD.replace("plant:", "plant:") + (
        "plant: {mapping: {arm_extension: {variable: arm_extension, scale: 2.0}}}\n"
        "events:\n  - {time: 0.2, variable: plant.arm_extension, action: override, value: 1.5}\n")
    scenario = load_scenario(_write(tmp_path, text))
    assert scenario.events[0].value == 1.5
    plain = text.replace("plant: {mapping: {arm_extension: {variable: arm_extension, scale: 2.0}}}\n", "")
    with pytest.raises(ScenarioError, match="declares it at most 1, got 1.5"):
        load_scenario(_write(tmp_path, plain, "plain.yaml"))


def test_a_parameter_the_built_in_fmu_refuses_at_0_is_refused_when_the_file_loads(tmp_path):
    """carriage_mass: 0 (min="0" in the description, refused by the C code) was refused only by
    the FMU at set-up (exit 4, no key, no line); the loader names the key and the range."""
    from cmmvib.fmus.build import exclusive_minimums

    text = GOOD.replace("name: small\n", "name: small\nplant:\n  parameters:\n    carriage_mass: 0\n")
    path = _write(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.line == 5 and info.value.key == "plant.parameters.carriage_mass"
    assert "must be in (0, 10000], got 0" in str(info.value)
    result = CliRunner().invoke(cli, ["run", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2 and not (tmp_path / "out").exists()
    assert result.output.splitlines() == [f"cmmvib: error: {info.value}"]
    good = _write(tmp_path, GOOD, "good.yaml")
    for role, model in (("plant", "CmmPlant"), ("servo", "ServoLoop")):
        for name, (low, high) in exclusive_minimums(model).items():
            with pytest.raises(ScenarioError) as info:
                load_scenario(good, [f"{role}.parameters.{name}={low}"])
            assert info.value.key == f"{role}.parameters.{name}"
            expected = f"greater than {low:g}" if high is None else f"in ({low:g}, {high:g}]"
            assert f"must be {expected}, got {low!r}" in str(info.value)
    scenario = load_scenario(good, ["plant.parameters.carriage_mass=10000", "servo.parameters.speed_gain=1e-3"])
    assert scenario.plant.parameters["carriage_mass"] == 10000


@pytest.mark.parametrize("override, key", [
    ("timing.fine_step=1e300", "timing.fine_step"),
    ("timing.controller_step=1e300", "timing.controller_step"),
    ("timing.initial_rest=1e300", "timing.initial_rest"),
    ("motion.moves.0.duration=1e300", "motion.moves[0].duration"),
    ("motion.moves.1.dwell=1e300", "motion.moves[1].dwell"),
    ("events=[{time: 1e300, variable: plant.disturbance_force, action: override, value: 1}]", "events[0].time"),
])
def test_a_time_beyond_the_runs_nanosecond_clock_is_refused(tmp_path, override, key):
    """1e300 s was finite, so accepted, and its nanoseconds overflowed: an OverflowError
    traceback (exit 1) while loading or checking the events."""
    path = _write(tmp_path, GOOD)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, [override]).check_events_act()
    assert info.value.key == key
    assert "1e+300 s is beyond the run's clock, which counts nanoseconds in 64 bits" in str(info.value)
    result = CliRunner().invoke(cli, ["run", str(path), "--out", str(tmp_path / "out"), "--set", override])
    assert result.exit_code == 2 and result.output.splitlines() == [f"cmmvib: error: {info.value}"]


def test_a_run_longer_than_its_clock_is_refused_naming_the_cycles(tmp_path):
    # each time fits, the whole does not (2**62 cycles of 2 s): it was accepted, and the run
    # then listed its moves one by one (an endless loop, then out of memory)
    with pytest.raises(ScenarioError, match=r"the run would last 9.2\d*e\+18 s .* beyond its clock") as info:
        load_scenario(_write(tmp_path, GOOD), [f"motion.cycles={2**62}"])
    assert info.value.key == "motion.cycles"
    assert load_scenario(_write(tmp_path, GOOD), ["motion.cycles=1000"]).motion.cycles == 1000


def test_a_seed_the_plants_noise_seed_cannot_hold_is_refused(tmp_path):
    """The seed becomes the plant's noise_seed, a 32-bit Integer: seed 2**32 was accepted and
    wrapped to 0 on its way into the FMU (the noise of seed 0, silently)."""
    path = _write(tmp_path, GOOD)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, [f"seed={2**32}"])
    assert info.value.key == "seed"
    assert "the seed is the plant's noise_seed" in str(info.value) and "to 2147483647, got 4294967296" in str(info.value)
    assert load_scenario(path, [f"seed={2**31 - 1}"]).seed == 2**31 - 1
    # with noise_seed set, the seed is the controller's only, which takes any
    assert load_scenario(path, [f"seed={2**32}", "plant.parameters.noise_seed=3"]).seed == 2**32


def test_an_override_into_a_list_the_scenario_lacks_says_so(tmp_path):
    # events.0.time=1 without events made events a mapping {0: {time: 1}}, refused as
    # "key 'events': expected a list of events", with no line and no word of --set
    path = _write(tmp_path, GOOD)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, ["events.0.time=1"])
    assert info.value.key == "events" and info.value.file == str(path)
    assert "--set 'events.0.time=1': the scenario has no list 'events' to take item 0 of; set the whole list: " \
           "--set 'events=[...]'" in str(info.value)
    scenario = load_scenario(path, ["events=[{time: 1, variable: plant.disturbance_force, action: override, "
                                    "value: 2}]", "events.0.time=1.5"])
    assert scenario.events[0].time_s == 1.5


def test_a_step_timeout_the_isolated_fmus_wait_cannot_hold_is_refused(tmp_path):
    # poll() waits a C int of milliseconds: step_timeout 1e300 failed the isolated FMU as its
    # process started, "plant: timestamp out of range for platform time_t" (a traceback before)
    path = _write(tmp_path, GOOD)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, ["plant.isolate=true", "plant.step_timeout=1e300"])
    assert info.value.key == "plant.step_timeout"
    assert "must be at most 2147483.647 s (24.8 days" in str(info.value) and "got 1e+300" in str(info.value)
    assert load_scenario(path, ["servo.step_timeout=2147483.647"]).servo.step_timeout_s == 2147483.647


@pytest.mark.parametrize("overrides, key", [
    (["timing.controller_step=1e-12"], "timing.controller_step"),  # 0 ns: a ZeroDivisionError traceback
    (["timing.fine_step=4e-10", "timing.controller_step=4e-10"], "timing.fine_step"),  # "not a multiple" of itself
    (["timing.fine_step=1.5e-9", "timing.controller_step=3e-9"], "timing.fine_step"),  # rounded to 2 ns
])
def test_a_step_that_is_not_a_whole_number_of_nanoseconds_is_refused(tmp_path, overrides, key):
    with pytest.raises(ScenarioError) as info:
        load_scenario(_write(tmp_path, GOOD), overrides)
    assert info.value.key == key
    assert "must be a whole number of nanoseconds (the run's clock counts them)" in str(info.value)
    scenario = load_scenario(_write(tmp_path, GOOD), ["timing.fine_step=6.25e-5"])
    assert scenario.fine_step_ns == 62_500


def test_a_fine_step_the_built_in_fmus_cannot_take_is_refused_when_the_file_loads(tmp_path):
    # (review-run: 0.1 ms loaded, and both built-in FMUs refused it at the first step, exit 4,
    # naming their solver step but not the key); the step is read from their config.h
    from cmmvib.fmus.build import ensure_built, fixed_solver_step_ns

    assert fixed_solver_step_ns("CmmPlant") == fixed_solver_step_ns("ServoLoop") == 62_500
    path = _write(tmp_path, GOOD)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, ["timing.fine_step=1e-4", "timing.controller_step=2e-3"])
    assert info.value.key == "timing.fine_step"
    assert "must be a multiple of the built-in CmmPlant FMU's fixed solver step, 6.25e-05 s" in str(info.value)
    assert load_scenario(path, ["timing.fine_step=1.25e-4"]).fine_step_ns == 125_000
    # the master integrates a model-exchange plant itself, and a file's FMU says for itself
    servo = shutil.copy(ensure_built("ServoLoop"), tmp_path / "Servo.fmu")
    scenario = load_scenario(path, ["timing.fine_step=1e-4", "timing.controller_step=2e-3",
                                    "plant.interface=me", f"servo.fmu={servo}"])
    assert scenario.fine_step_ns == 100_000


def test_an_override_that_is_not_yaml_is_one_line_naming_the_problem(tmp_path):
    # the message held PyYAML's excerpt: four lines, the value and a caret under it
    path = _write(tmp_path, GOOD)
    result = CliRunner().invoke(cli, ["run", str(path), "--set", "motion.cycles=[", "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert result.output.splitlines() == [
        f"cmmvib: error: {path}: key 'motion.cycles': --set 'motion.cycles=[': the value is not valid YAML: "
        "expected the node content, but found '<stream end>' (at character 2 of the value)"]
