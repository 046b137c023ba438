"""The measured command against the scenario's motion program, and the accelerometer against
the model: data problems are refused before any fit (``calibrate/program.py``,
``calibrate/loop.py``), and J(s) per event is taken at the data's own steps."""

import numpy as np
import pytest
from click.testing import CliRunner

from cmmvib.calibrate.data import read_measured_data
from cmmvib.calibrate.loop import calibrate
from cmmvib.calibrate.program import check_command, program_steps
from cmmvib.cosim.errors import DataError
from cmmvib.cosim.scenario import load_scenario
from support.measured_data import STEP_S, command_profile, measure, write_csv, write_scenario


def _data(tmp_path, u, y=None, name="measured.csv"):
    t = np.arange(u.size) * STEP_S
    y = np.full(u.size, 0.05) if y is None else y
    return read_measured_data(write_csv(tmp_path / name, t, u, y), STEP_S)


def _no_fit(monkeypatch):
    import cmmvib.calibrate.loop as loop

    monkeypatch.setattr(loop, "replay", lambda *a, **k: pytest.fail("the model was replayed"))


def _to_and_fro(tmp_path):
    """The test scenario with moves of 0.15 s and dwells of 0.15 s, 12 cycles."""
    path = tmp_path / "to_and_fro.yaml"
    path.write_text(write_scenario(tmp_path / "model.yaml").read_text()
                    .replace("speed_per_volt: 0.05", "speed_per_volt: 0.05\n  cycles: 12")
                    .replace("duration: 2.0, dwell: 2.5", "duration: 0.15, dwell: 0.15"))
    return load_scenario(path)


def _cut(tmp_path, t, u, y, cut, name="cut.csv"):
    """The record from sample ``cut`` on, its time from 0, as measured data."""
    return read_measured_data(write_csv(tmp_path / name, t[:t.size - cut], u[cut:], y[cut:]),
                              STEP_S)


def test_the_programs_steps(tmp_path):
    scenario = load_scenario(write_scenario(tmp_path / "model.yaml"))
    steps = program_steps(scenario.motion)
    assert [(p.label, p.time_s, p.jump_v) for p in steps] == [
        ("start(+X)", 1.0, 2.0), ("stop(+X)", 3.0, -2.0), ("start(-X)", 5.5, -2.0), ("stop(-X)", 7.5, 2.0)]


@pytest.mark.parametrize("factor, message", [
    (1000.0, r"1000 times the scenario's motion program's .*logged in mV\? It must be in V"),
    (0.5, r"0.5 times the scenario's motion program's"),
    (1.5, r"1.5 times the scenario's motion program's"),
])
def test_a_command_that_is_the_programs_times_a_factor_is_refused_before_any_fit(
        tmp_path, monkeypatch, factor, message):
    # (in mV the calibration came out with a sensor gain of -81 % and a mode; it is a data problem)
    scenario = load_scenario(write_scenario(tmp_path / "model.yaml"))
    data = _data(tmp_path, factor * command_profile())
    _no_fit(monkeypatch)
    with pytest.raises(DataError, match=message) as info:
        calibrate(scenario, data)
    assert info.value.column == "command" and info.value.file == data.source


def test_a_command_within_the_scale_tolerance_is_accepted(tmp_path):
    scenario = load_scenario(write_scenario(tmp_path / "model.yaml"))
    check = check_command(scenario, _data(tmp_path, 1.1 * command_profile()))
    assert check.matched and check.scale == pytest.approx(1.1) and check.warnings == []


def test_an_inverted_command_is_refused_before_any_fit(tmp_path, monkeypatch):
    scenario = load_scenario(write_scenario(tmp_path / "model.yaml"))
    data = _data(tmp_path, -command_profile())
    _no_fit(monkeypatch)
    with pytest.raises(DataError, match="the command's sign is inverted") as info:
        calibrate(scenario, data)
    assert info.value.column == "command"
    assert "-2 V at 1 s where start(+X) is +2 V" in str(info.value)


def _brick_wall_slope(simulated, measured, before, corner_hz=3.0, max_lag_s=0.0):
    """The least-squares slope of ``measured`` on ``simulated`` below ``corner_hz``, each
    less its mean over the first ``before`` samples, by an FFT brick wall (not the check's
    Butterworth filter), at the lag within ``+-max_lag_s`` where their correlation (from
    ``scipy.signal.correlate`` and the overlaps' energies by cumulative sums, not the
    check's loop over lags) is largest in magnitude: what the sign check's gain should be
    near. Returns the slope, and with ``max_lag_s`` also the lag [s]."""
    import scipy.signal

    def low(v):
        v = np.asarray(v, float) - np.mean(v[:before])
        spectrum = np.fft.rfft(v)
        spectrum[np.fft.rfftfreq(v.size, STEP_S) > corner_hz] = 0.0
        v = np.fft.irfft(spectrum, v.size)
        return v - v.mean()

    x, y = low(simulated), low(measured)
    if not max_lag_s:
        return float(np.dot(x, y) / np.dot(x, x))
    n, m = x.size, int(round(max_lag_s / STEP_S))
    cross = scipy.signal.correlate(y, x, mode="full")[n - 1 - m:n + m]  # lag -m..m
    lags = np.arange(-m, m + 1)
    ex, ey = np.r_[0.0, np.cumsum(x * x)], np.r_[0.0, np.cumsum(y * y)]
    # lag k >= 0 pairs x[:n-k] with y[k:]; k < 0 pairs x[-k:] with y[:n+k]
    xx = np.where(lags >= 0, ex[n - np.maximum(lags, 0)], ex[n] - ex[np.maximum(-lags, 0)])
    yy = np.where(lags >= 0, ey[n] - ey[np.maximum(lags, 0)], ey[n + np.minimum(lags, 0)])
    best = int(np.argmax(np.abs(cross) / np.sqrt(xx * yy)))
    return float(cross[best] / xx[best]), float(lags[best] * STEP_S)


def _gain_in(message):
    import re

    return float(re.search(r"below 3 Hz \(the carriage's rigid-body acceleration\) is (-?[0-9.]+)",
                           message).group(1))


def test_an_inverted_accelerometer_is_refused_with_its_column_and_exit_code_2(tmp_path, monkeypatch):
    """accel = -y: the gain on the model's output is -1, which the sensor-gain candidate
    (1 + gain_error > 0) cannot be; it used to end in a ValueError traceback from _fit_gain."""
    import cmmvib.calibrate.loop as loop
    from cmmvib.calibrate.replay import replay
    from cmmvib.cli.main import cli

    t, u, y, _ = measure()
    path = write_csv(tmp_path / "flip.csv", t, u, -y, columns=("time", "command", "acc_v"))
    scenario_path = write_scenario(tmp_path / "model.yaml")
    monkeypatch.setattr(loop, "fit_candidate", lambda *a, **k: pytest.fail("a candidate was fitted"))
    with pytest.raises(DataError, match="moves opposite to the model's") as info:
        calibrate(load_scenario(scenario_path), read_measured_data(path, STEP_S, {"accel": "acc_v"}))
    assert info.value.column == "acc_v"
    # the gain it names, against a least-squares slope computed here from a replay
    slope = _brick_wall_slope(replay(load_scenario(scenario_path), u).accel, -y, 400)
    assert slope == pytest.approx(-1.0, abs=0.02)
    assert _gain_in(str(info.value)) == pytest.approx(slope, abs=0.02)
    result = CliRunner().invoke(cli, ["calibrate", str(path), "--scenario", str(scenario_path),
                                      "--accel-column", "acc_v", "--out", str(tmp_path / "out")])
    assert result.exit_code == 2, result.output
    assert "column 'acc_v'" in result.output and "inverted" in result.output
    assert "Traceback" not in result.output


def test_a_command_delay_in_the_search_range_is_fitted_not_refused_as_an_inverted_sign(tmp_path):
    """A 30 ms delay of the command is about half a period of the response: the gain of
    the accelerometer on the model output over the whole band is negative (computed here,
    -0.6), and the data was refused as 'sign inverted'. Below 3 Hz, where the check now
    looks, it is positive, and the candidate finds the delay."""
    from cmmvib.calibrate.replay import replay

    t, u, y, _ = measure(delay_s=0.03)
    scenario = load_scenario(write_scenario(tmp_path / "model.yaml"))
    x = replay(scenario, u).accel
    x = x - x.mean()
    assert np.dot(x, y - y.mean()) / np.dot(x, x) < -0.5  # the whole band's gain: refused
    data = read_measured_data(write_csv(tmp_path / "d30.csv", t, u, y), STEP_S)
    result = calibrate(scenario, data, candidates=("command_delay",))
    assert [e.name for e in result.effects] == ["command_delay"]
    assert result.effects[0].parameters["delay"] == pytest.approx(0.03, abs=1e-3)


@pytest.fixture(scope="module")
def model_output(tmp_path_factory):
    """The test scenario's replay of the nominal command (the model whose 15 Hz mode the
    truths below miss)."""
    from cmmvib.calibrate.replay import replay

    path = write_scenario(tmp_path_factory.mktemp("model") / "model.yaml")
    return replay(load_scenario(path), command_profile()).accel


def _lag_in(message):
    import re

    return 1e-3 * float(re.search(r"at a lag of ([-+0-9.e]+) ms", message).group(1))


@pytest.mark.parametrize("mode_hz, delay_s, sensitivity", [
    (15.75, 0.0, 1.3), (16.0, 0.0, 1.3), (15.5, 0.0, 1.0), (17.0, 0.0, 1.0), (13.0, 0.0, 1.0),
    (14.0, 0.03, 1.0), (16.0, 0.05, 0.8), (15.0, 0.1, 1.0), (14.0, 0.2, 1.0)])
def test_the_sign_check_tells_a_right_from_an_inverted_sensor_whatever_the_mode_and_delay(
        tmp_path, model_output, mode_hz, delay_s, sensitivity):
    """The truth's 15 Hz mode moved (13-17 Hz), a command delay up to 200 ms, a sensitivity
    error: over the whole band a sign flip looks like a half-period delay, and the check
    refused right sensors (15.75 and 16 Hz at +30 %) and accepted inverted ones (15.5 Hz).
    Below 3 Hz at lag 0 a delay turned the gain down (0.52 behind 100 ms, 0 behind 200 ms:
    an inverted sensor there was accepted). At the best lag the right sign gives the
    sensitivity, the inverted one is refused, each gain within 0.05 of a brick-wall
    low-pass computed here, and the lag is the delay."""
    from cmmvib.calibrate.loop import check_accelerometer

    t, u, y, _ = measure({"mode1_frequency_extended": mode_hz}, delay_s=delay_s)
    rest = float(np.mean(y[:400]))
    y = rest + sensitivity * (y - rest)
    expected, lag = _brick_wall_slope(model_output, y, 400, max_lag_s=0.2)
    assert expected == pytest.approx(sensitivity, rel=0.06)
    assert lag == pytest.approx(delay_s, abs=1.5 * STEP_S)
    right = read_measured_data(write_csv(tmp_path / "right.csv", t, u, y), STEP_S)
    check = check_accelerometer(right, model_output)
    assert check.gain == pytest.approx(expected, abs=0.05)
    assert check.lag_s == pytest.approx(delay_s, abs=1.5 * STEP_S)
    inverted = read_measured_data(write_csv(tmp_path / "inverted.csv", t, u, 2 * rest - y), STEP_S)
    with pytest.raises(DataError, match="moves opposite to the model's") as info:
        check_accelerometer(inverted, model_output)
    assert _gain_in(str(info.value)) == pytest.approx(-expected, abs=0.05)
    assert _lag_in(str(info.value)) == pytest.approx(delay_s, abs=1.5 * STEP_S)


@pytest.mark.parametrize("delay_s", [0.03, 0.15])
def test_an_inverted_accelerometer_behind_a_delay_is_still_refused(tmp_path, monkeypatch, delay_s):
    """-y with a 30 or 150 ms delay: below 3 Hz at lag 0 the gain was -0.95 and -0.2 (a
    brick-wall slope on the undelayed model output, computed here: the second passed the
    check, and went into the fits); at the best lag it is -1, and the data is refused."""
    import cmmvib.calibrate.loop as loop
    from cmmvib.calibrate.replay import replay

    t, u, y, _ = measure(delay_s=delay_s)
    scenario = load_scenario(write_scenario(tmp_path / "model.yaml"))
    monkeypatch.setattr(loop, "fit_candidate", lambda *a, **k: pytest.fail("a candidate was fitted"))
    model = replay(scenario, u).accel
    assert _brick_wall_slope(model, -y, 400) > loop.INVERTED_GAIN + (0.4 if delay_s > 0.1 else -0.5)
    slope, lag = _brick_wall_slope(model, -y, 400, max_lag_s=0.2)
    assert slope == pytest.approx(-1.0, abs=0.05) and lag == pytest.approx(delay_s, abs=1.5 * STEP_S)
    data = read_measured_data(write_csv(tmp_path / "flip.csv", t, u, -y), STEP_S)
    with pytest.raises(DataError, match="moves opposite to the model's") as info:
        calibrate(scenario, data)
    assert _gain_in(str(info.value)) == pytest.approx(slope, abs=0.02)
    assert _lag_in(str(info.value)) == pytest.approx(delay_s, abs=1.5 * STEP_S)


def test_the_gain_candidate_never_raises_on_a_gain_below_minus_one(tmp_path, monkeypatch):
    """Past the sign check (turned off here), the candidate says why it has no fit."""
    import cmmvib.calibrate.loop as loop

    t, u, y, _ = measure()
    data = read_measured_data(write_csv(tmp_path / "flip.csv", t, u, -y), STEP_S)
    monkeypatch.setattr(loop, "INVERTED_GAIN", -np.inf)
    result = calibrate(load_scenario(write_scenario(tmp_path / "model.yaml")), data,
                       candidates=("sensor_gain",))
    assert result.effects == []
    gain = [r for r in result.rounds if r.name == "sensor_gain"]
    assert len(gain) == 1 and gain[0].note.startswith("not fitted: the best gain is -1")


@pytest.mark.parametrize("ramp_s", [0.03, 0.2, 0.25])
def test_a_controllers_corrections_and_a_reference_ramp_are_not_steps(tmp_path, ramp_s):
    """In a controlled run the command is the reference plus corrections of up to +-1.8 V
    after each event (and, here, a ramp of the reference): the steps found are the
    program's four, at its times, without a warning. (With the 0.2 s ramp the -X steps,
    blurred by corrections, were found 10 ms late and the data said to be 12.5 ms late.)"""
    from cmmvib.cosim.runner import run_case

    path = write_scenario(tmp_path / "model.yaml")
    path.write_text(path.read_text() + "cases:\n  - {name: adaptive, type: adaptive, parameters: "
                    f"{{preset: tuned, reference_ramp_s: {ramp_s}}}}}\n")
    scenario = load_scenario(path)
    data = read_measured_data(run_case(scenario, scenario.cases[0], tmp_path / "run").log_path, STEP_S)
    # (corrections, not a clean staircase or ramp: jumps three times the ramp's increments)
    assert np.max(np.abs(np.diff(data.command))) > 3 * 2.0 * STEP_S / ramp_s
    check = check_command(scenario, data)
    assert check.matched and check.warnings == [] and check.shift_s == 0.0
    assert [(e["label"], e["time_s"]) for e in check.events] == [
        ("start(+X)", 1.0), ("stop(+X)", 3.0), ("start(-X)", 5.5), ("stop(-X)", 7.5)]
    assert check.scale == pytest.approx(1.0, abs=0.02)
    assert [s.index for s in check.steps] == [400, 1200, 2200, 3000]
    # a logger's delay of the command, 2.5 or 5 ms, is reported as itself (with the -X
    # steps found 7.5-10 ms late it came out doubled)
    for samples in (1, 2):
        u = np.r_[np.zeros(samples), data.command[:-samples]]
        delayed = check_command(scenario, _data(tmp_path, u, name=f"late{samples}.csv"))
        assert delayed.shift_s == pytest.approx(samples * STEP_S)
        assert [s.index for s in delayed.steps] == [400 + samples, 1200 + samples, 2200 + samples,
                                                     3000 + samples]


def _smoothstep(n):
    x = np.arange(1, n + 1) / n
    return np.diff(np.r_[0.0, x * x * (3 - 2 * x)])


@pytest.mark.parametrize("shape", ["linear", "s-curve"])
@pytest.mark.parametrize("ramp_s", [0.05, 0.1, 0.2, 0.25])
def test_a_ramp_from_each_event_is_found_at_the_event(tmp_path, ramp_s, shape):
    """A linear ramp or an S-curve (smoothstep) of the command from each event (the step
    convolved with the ramp's increments): its first sample is the event's, and no shift
    is said. The walk back over departing samples stopped at 5 % of the step: 0.1 s ramps
    were placed 5 ms late, 0.25 s ones 27.5 ms, a 0.2 s S-curve 22.5 ms."""
    u = command_profile()
    n = int(round(ramp_s / STEP_S))
    ramped = np.convolve(u, np.ones(n) / n if shape == "linear" else _smoothstep(n))[:u.size]
    assert ramped[400] > 0.0 and ramped[399] == 0.0  # (its first sample)
    check = check_command(load_scenario(write_scenario(tmp_path / "model.yaml")), _data(tmp_path, ramped))
    assert check.matched and check.warnings == [] and check.shift_s == 0.0
    assert [s.index for s in check.steps] == [400, 1200, 2200, 3000]


def test_a_zv_staircase_starts_at_its_first_tread(tmp_path):
    """A ZV-shaped command (half of each step, the rest 13 samples later): the line
    through the run does not explain a staircase, so the step is its first tread, not a
    point extrapolated before it."""
    u = command_profile()
    shaped = 0.5 * u + 0.5 * np.r_[np.zeros(13), u[:-13]]
    check = check_command(load_scenario(write_scenario(tmp_path / "model.yaml")), _data(tmp_path, shaped))
    assert check.matched and check.warnings == []
    assert [s.index for s in check.steps] == [400, 1200, 2200, 3000]


@pytest.mark.parametrize("cut_s, first, warns", [(4.0, "start(-X)", False), (2.0, "stop(+X)", True)])
def test_data_that_starts_within_the_program_is_paired_at_its_place(tmp_path, cut_s, first, warns):
    """A recording cut from the program's run at 4 s (in the dwell after +X) holds -X's
    start and stop; they were paired with the program's first two steps, every ratio -1,
    and the data refused as inverted. Cut at 2 s (in the +X move) it was refused as -1
    times the program. Now the data's steps are paired from the program's step that
    matches, the events labelled as the program's, at the data's times, with a note; a
    recording that starts during a move is said to (the replay starts from rest)."""
    u = command_profile()[int(round(cut_s / STEP_S)):]
    check = check_command(load_scenario(write_scenario(tmp_path / "model.yaml")), _data(tmp_path, u))
    assert check.matched and check.shift_s == pytest.approx(-cut_s)
    program = {"start(+X)": 1.0, "stop(+X)": 3.0, "start(-X)": 5.5, "stop(-X)": 7.5}
    labels = list(program)[list(program).index(first):]
    assert [(e["label"], e["time_s"]) for e in check.events] == [
        (label, pytest.approx(program[label] - cut_s)) for label in labels]
    assert any(f"its first step is the program's {first}" in w for w in check.warnings)
    assert any("the data starts during a move" in w for w in check.warnings) is warns


def test_a_recording_that_starts_within_the_program_is_replayed_at_its_moves_arm_extension(tmp_path):
    """The +X move at extension 1, the -X move at 0; a recording cut from the program's run
    at 4 s holds the -X move. The replay played the program from the data's start, so the
    -X move (1.5 s in the data) was replayed at the +X move's extension: the model's
    output there was off by 1.9 times the signal (computed here, unshifted, from rest).
    Now the program is played at the data's times (the steps' shift, -4 s), after its own
    command from its start (the lead-in): the model's run of the whole program, cut."""
    from cmmvib.calibrate.replay import replay
    from support.measured_data import SCENARIO_TEXT

    text = (SCENARIO_TEXT.format(PLANT="{}")
            .replace("dwell: 2.5}", "dwell: 2.5, arm_extension: 1.0}", 1)
            .replace("dwell: 2.5}", "dwell: 2.5, arm_extension: 0.0}", 1))
    (tmp_path / "model.yaml").write_text(text)
    scenario = load_scenario(tmp_path / "model.yaml")
    assert [m.arm_extension for m in scenario.motion.moves] == [1.0, 0.0]
    u, cut = command_profile(), 1600
    truth = replay(scenario, u).accel[cut:]
    result = calibrate(scenario, _data(tmp_path, u[cut:], truth), candidates=())
    assert result.command_check.shift_s == pytest.approx(-4.0)
    window = slice(600, 1400)  # the -X move's start and stop, 1.5-3.5 s in the data

    def error(simulated):
        return float(np.std(simulated[window] - truth[window]) / np.std(truth[window]))

    assert error(replay(scenario, u[cut:]).accel) > 1.0
    assert np.max(np.abs(result.steps[0].simulated - truth)) < 1e-9
    assert any("arm extension at the program's times -4 s" in w for w in result.warnings)
    # the candidates' own replays (friction's sensitivity and re-simulations) are the same
    # replay: 8 N of friction in the model's run of the whole program is found as itself
    rubbing = replay(scenario, u, [("coulomb_friction", {"force": 8.0})]).accel[cut:]
    fitted = calibrate(scenario, _data(tmp_path, u[cut:], rubbing, name="friction.csv"),
                       candidates=("coulomb_friction",))
    assert [e.name for e in fitted.effects] == ["coulomb_friction"]
    assert fitted.effects[0].parameters["force"] == pytest.approx(8.0, rel=1e-3)


def test_the_lead_in_is_the_programs_reference_up_to_the_recordings_start(tmp_path):
    """Against the motion slave's own ``reference_command`` of the runner, sampled."""
    from cmmvib.calibrate.program import lead_in
    from cmmvib.cosim.motion import MotionSlave

    motion = load_scenario(write_scenario(tmp_path / "model.yaml")).motion
    slave = MotionSlave(motion)
    slave.setup(0, 10**10)
    reference = []
    for k in range(2800):
        slave.calculate_outputs(k * 2_500_000)
        reference.append(slave.values[0])
    for start_s in (0.5, 4.0, 6.0, 7.0):
        n = int(round(start_s / STEP_S))
        np.testing.assert_array_equal(lead_in(motion, start_s, STEP_S), reference[:n])
    assert lead_in(motion, 0.0, STEP_S).size == 0


def test_a_replay_after_a_lead_in_is_the_whole_runs_tail(tmp_path):
    """The accelerometer, the fine-step signals and the scenario's events (a force pushed
    on at 6.5 s of the program) of a replay of the data from 4 s on, after the program's
    command before it, are those of the replay of the whole program from 4 s on."""
    from cmmvib.calibrate.replay import replay

    path = write_scenario(tmp_path / "model.yaml")
    path.write_text(path.read_text() + "events:\n  - {time: 6.5, variable: plant.disturbance_force, "
                                       "action: override, value: 30.0}\n")
    scenario = load_scenario(path)
    u, cut = command_profile(), 1600
    whole = replay(scenario, u, fine_signals=("servo.motor_current",))
    tail = replay(scenario, u[cut:], program_shift_s=-4.0, lead_in=u[:cut],
                  fine_signals=("servo.motor_current",))
    pushed = replay(scenario, np.zeros(u.size - cut), program_shift_s=-4.0)  # (no lead-in)
    assert np.max(np.abs(tail.accel - whole.accel[cut:])) < 1e-12
    np.testing.assert_allclose(tail.time_s, whole.time_s[:u.size - cut])
    per = int(round(scenario.controller_step_ns / scenario.fine_step_ns))
    fine = whole.fine["servo.motor_current"][cut * per:]
    assert np.max(np.abs(tail.fine["servo.motor_current"] - fine)) < 1e-12
    # the push is at 2.5 s in the data (program 6.5 s), not at 6.5 s
    k = int(round(2.5 / STEP_S))
    assert np.ptp(pushed.accel[k - 40:k]) < 0.02 < np.ptp(pushed.accel[k:k + 40])


@pytest.mark.parametrize("cut_s", [2.0, 4.0, 6.0])
def test_a_recording_that_starts_within_the_program_starts_in_the_machines_state(tmp_path, cut_s):
    """8 N of friction (the truth's tanh, not the effect's) in the program's run, cut at
    2 s (in the +X move), 4 s (in the dwell) and 6 s (in the -X move). Replayed from rest at
    the data's first sample, the model lacked the move under way, the last stop's ringing
    and the servo's hold against the friction: 70.7 N and 13.8 N came out, and the 6 s
    recording was refused as an inverted sensor (the replay's start pulse, which the data
    does not hold). After the program's command from its start, the force is the truth's
    within 3 standard errors, as from the whole run."""
    t, u, y, _ = measure(friction_n=8.0)
    cut = int(round(cut_s / STEP_S))
    data = _cut(tmp_path, t, u, y, cut)
    result = calibrate(load_scenario(write_scenario(tmp_path / "model.yaml")), data,
                       candidates=("coulomb_friction",))
    assert [e.name for e in result.effects] == ["coulomb_friction"]
    force, se = result.effects[0].parameters["force"], result.effects[0].standard_errors["force"]
    assert abs(force - 8.0) < 3 * se and abs(force - 8.0) < 0.06 * 8.0
    residual = result.steps[-1].residual
    assert np.std(residual[:400]) < 1.3 * np.std(residual[-400:])  # the first second: noise


def test_a_recording_at_another_size_that_starts_in_a_move_is_led_in_at_its_size(tmp_path):
    """The program's run at 0.9 times its command (within SCALE_TOLERANCE: the data is the
    program's), with 8 N of friction, cut at 2 s (in the +X move). The lead-in at the
    program's 2 V ended in a 0.2 V step to the data's 1.8 V, which the machine never made:
    the residual of its first 0.2 s was 7 times the noise and 5.5 N came out. At the
    data's size: the force as from the run at the program's size, the start noise."""
    t, u, y, _ = measure(friction_n=8.0, command=0.9 * command_profile())
    cut = int(round(2.0 / STEP_S))
    data = _cut(tmp_path, t, u, y, cut)
    result = calibrate(load_scenario(write_scenario(tmp_path / "model.yaml")), data,
                       candidates=("coulomb_friction",))
    assert result.command_check.scale == pytest.approx(0.9, rel=1e-3)
    assert [e.name for e in result.effects] == ["coulomb_friction"]
    assert result.effects[0].parameters["force"] == pytest.approx(8.0, rel=0.04)
    residual = result.steps[-1].residual
    assert np.std(residual[:80]) < 1.3 * np.std(residual[-400:])
    assert any("from the program's start up to the data's first sample" in w
               for w in result.warnings)


@pytest.mark.parametrize("cut_s", [8.5, 9.0])
def test_a_recording_of_a_later_repeat_of_a_move_pairs_with_that_repeat(tmp_path, cut_s):
    """A third move, +X for 1 s from 10 s, recorded from 8.5 s: its start and stop are
    0.5 s either side of the first +X move's (1 and 3 s), their median shift 0, and the
    data was taken as recorded from the program's start (shift 0, no lead-in); from 9 s
    the median was -0.5 s and it paired right. Each step's own distance says it is not
    at the program's times."""
    from support.measured_data import SCENARIO_TEXT
    from cmmvib.calibrate.program import lead_in

    third = "    - {direction: +X, command: 2.0, duration: 1.0, dwell: 2.0}\n"
    last = "    - {direction: -X, command: 2.0, duration: 2.0, dwell: 2.5}\n"
    (tmp_path / "three.yaml").write_text(SCENARIO_TEXT.format(PLANT="{}").replace(last, last + third))
    scenario = load_scenario(tmp_path / "three.yaml")
    u = lead_in(scenario.motion, scenario.motion.duration_ns() * 1e-9, STEP_S)
    check = check_command(scenario, _data(tmp_path, u[int(round(cut_s / STEP_S)):]))
    assert check.matched and check.shift_s == pytest.approx(-cut_s)
    assert [(e["label"], e["time_s"]) for e in check.events] == [
        ("start(+X)", pytest.approx(10.0 - cut_s)), ("stop(+X)", pytest.approx(11.0 - cut_s))]


def test_a_recording_within_a_repeated_program_pairs_with_the_nearest_cycle(tmp_path):
    """Moves of 0.15 s with 0.15 s dwells to and fro, 12 cycles, recorded from 2 s: its
    first step, a stop(-X), is that of the program at 1.45 s, 2.05 s, 2.65 s, ...; every
    cycle pairs alike, and the nearest, -1.4 s, is taken (the docs' rule). The time
    shifts' spread was compared to the float's rounding: 1e-15 s chose the shift -5 s."""
    scenario = _to_and_fro(tmp_path)
    from cmmvib.calibrate.program import lead_in

    u = lead_in(scenario.motion, scenario.motion.duration_ns() * 1e-9, STEP_S)
    for start_s, shift_s in ((2.0, -1.4), (2.1, -0.9), (5.0, -1.4)):
        a = int(round(start_s / STEP_S))
        check = check_command(scenario, _data(tmp_path, u[a:a + 1000]))
        assert check.matched
        assert check.shift_s == pytest.approx(shift_s, abs=1e-9)


def test_a_program_that_repeats_within_the_lags_does_not_decide_the_sign(tmp_path):
    """Moves of 0.15 s with dwells of 0.15 s to and fro, 12 cycles, behind a 100 ms delay,
    recorded from 2 s to 4.6 s (within the program at both ends). Below 3 Hz the pattern
    is nearly a sinusoid, and a sign flip is a shift by half its period: the right sensor
    correlated best at -200 ms, with the other sign (gain -0.96), and was refused as
    inverted. Now
    neither sign is refused, and a warning says the sign cannot be told."""
    from cmmvib.calibrate.program import lead_in

    scenario = _to_and_fro(tmp_path)
    u = lead_in(scenario.motion, scenario.motion.duration_ns() * 1e-9, STEP_S)
    t, u, y, _ = measure(command=u, delay_s=0.1)
    a, b = int(round(2.0 / STEP_S)), int(round(4.6 / STEP_S))
    for name, accel in (("right", y[a:b]), ("inverted", 0.1 - y[a:b])):
        data = read_measured_data(write_csv(tmp_path / f"{name}.csv", t[:b - a], u[a:b], accel),
                                  STEP_S)
        result = calibrate(scenario, data, candidates=("sensor_offset_drift",))
        assert any("the accelerometer's sign cannot be told" in w for w in result.warnings)


@pytest.mark.parametrize("samples", [512, 560])
def test_a_short_record_with_its_step_near_its_end_still_decides_the_sign(tmp_path, samples):
    """1.28 s and 1.4 s from rest, the start(+X) at 1 s, behind 100 ms: the accelerometer
    correlates with the other sign 0.58 times as well as with its own at the best lag (few
    samples after the step), but the model's output does not repeat with the other sign
    (-0.47 at most): the inverted sensor is refused, the right one passes."""
    from cmmvib.calibrate.loop import check_accelerometer
    from cmmvib.calibrate.replay import replay

    scenario = load_scenario(write_scenario(tmp_path / "model.yaml"))
    t, u, y, _ = measure(delay_s=0.1, command=command_profile()[:samples])
    model = replay(scenario, u).accel
    right = read_measured_data(write_csv(tmp_path / "right.csv", t, u, y), STEP_S)
    check = check_accelerometer(right, model)
    assert check.gain > 0.8 and not check.ambiguous
    inverted = read_measured_data(write_csv(tmp_path / "inverted.csv", t, u, 0.1 - y), STEP_S)
    with pytest.raises(DataError, match="moves opposite to the model's"):
        check_accelerometer(inverted, model)


@pytest.mark.parametrize("delay_s", [0.05, 0.1, 0.15])
def test_a_recording_cut_in_a_move_behind_a_delay_keeps_the_accelerometers_sign(
        tmp_path, monkeypatch, delay_s):
    """The program's run behind a command delay, cut at 6 s (in the -X move): the data
    start in the arm's ringing, at another phase than in the model, which lacks the delay.
    The sign check's low-pass held that first sample as a level for ~0.2 s, more than the
    rigid-body acceleration of the stop: behind 100 ms a right sensor gave -0.51 and was
    refused as inverted, and inverted ones behind 50 and 150 ms gave -0.11 and -0.40 and
    passed. Now the right one gives about 1, its delay is fitted, the inverted one is
    refused."""
    import cmmvib.calibrate.loop as loop

    t, u, y, _ = measure(delay_s=delay_s)
    cut = int(round(6.0 / STEP_S))
    scenario = load_scenario(write_scenario(tmp_path / "model.yaml"))
    right = _cut(tmp_path, t, u, y, cut, "right.csv")
    result = calibrate(scenario, right, candidates=("command_delay",))
    assert [e.name for e in result.effects] == ["command_delay"]
    assert result.effects[0].parameters["delay"] == pytest.approx(delay_s, abs=1e-3)
    assert not any("lags the model's output" in w or "leads" in w for w in result.warnings)
    monkeypatch.setattr(loop, "fit_candidate", lambda *a, **k: pytest.fail("a candidate was fitted"))
    inverted = _cut(tmp_path, t, u, 0.1 - y, cut, "inverted.csv")
    with pytest.raises(DataError, match="moves opposite to the model's"):
        calibrate(scenario, inverted, candidates=("command_delay",))


def test_an_inverted_command_that_starts_within_the_program_is_caught_by_the_accelerometer(
        tmp_path, monkeypatch):
    """The same cut at 4 s with the command logged inverted pairs with start(+X) and
    stop(+X) (the data has no absolute time); the replay then moves the other way from
    the accelerometer, which is refused as inverted before any fit."""
    import cmmvib.calibrate.loop as loop

    start = int(round(4.0 / STEP_S))
    t, u, y, _ = measure(command=command_profile()[start:])
    monkeypatch.setattr(loop, "fit_candidate", lambda *a, **k: pytest.fail("a candidate was fitted"))
    data = read_measured_data(write_csv(tmp_path / "flip.csv", t, -u, y), STEP_S)
    with pytest.raises(DataError, match="moves opposite to the model's"):
        calibrate(load_scenario(write_scenario(tmp_path / "model.yaml")), data)


def test_a_program_of_short_moves_is_found(tmp_path):
    """Moves of 20 ms in 10 s are 0.4 % of the samples: the 99 % quantile of |u| that
    sized the data's steps was 0, and the command was said to be 0 throughout."""
    path = tmp_path / "short.yaml"
    path.write_text(write_scenario(tmp_path / "model.yaml").read_text()
                    .replace("duration: 2.0, dwell: 2.5", "duration: 0.02, dwell: 4.0"))
    t = np.arange(4000) * STEP_S
    u = np.zeros(t.size)
    u[(t >= 1 - 1e-9) & (t < 1.02 - 1e-9)] = 2.0
    u[(t >= 5.02 - 1e-9) & (t < 5.04 - 1e-9)] = -2.0
    check = check_command(load_scenario(path), _data(tmp_path, u))
    assert check.matched and check.warnings == []
    assert [(e["label"], e["time_s"]) for e in check.events] == [
        ("start(+X)", 1.0), ("stop(+X)", 1.02), ("start(-X)", 5.02), ("stop(-X)", 5.04)]


def _j(y, t, events, samples=256):
    """J(s) per event computed here: sum of (y - mean over the rest before the first event)^2."""
    baseline = y[t < events[0] - 1e-9].mean()
    out = []
    for event in events:
        k = int(np.searchsorted(t, event - 1e-9))
        out.append(float(np.sum((y[k:k + samples] - baseline) ** 2)))
    return out


def test_j_per_event_is_taken_at_the_datas_steps_when_the_moves_start_late(tmp_path):
    """Moves 1 s late: J(s) at the scenario's times gave errors of -100 %; at the data's
    steps, labelled by the program's events, measured and simulated agree, with a warning."""
    late = np.r_[np.zeros(400), command_profile()[:-400]]
    t, u, y, _ = measure(command=late)
    data = read_measured_data(write_csv(tmp_path / "late.csv", t, u, y), STEP_S)
    result = calibrate(load_scenario(write_scenario(tmp_path / "model.yaml")), data, candidates=())
    events = result.steps[0].j_events
    assert [(e["label"], e["time_s"]) for e in events] == [
        ("start(+X)", 2.0), ("stop(+X)", 4.0), ("start(-X)", 6.5), ("stop(-X)", 8.5)]
    expected = _j(y, t, [2.0, 4.0, 6.5, 8.5])
    np.testing.assert_allclose([e["j_measured"] for e in events], expected, rtol=1e-9)
    simulated = _j(result.steps[0].simulated, t, [2.0, 4.0, 6.5, 8.5])
    np.testing.assert_allclose([e["j_simulated"] for e in events], simulated, rtol=1e-9)
    assert all(abs(e["j_error_percent"]) < 3.0 for e in events)  # (the model is the truth here)
    assert len(result.warnings) == 1 and "+1000 ms after the scenario's events" in result.warnings[0]


def test_steps_that_do_not_follow_the_program_are_used_with_their_own_labels_and_a_warning(tmp_path):
    # a third move (+X again) the scenario does not have
    u = command_profile()
    u[(np.arange(u.size) >= 3400) & (np.arange(u.size) < 3700)] = 2.0  # 8.5 .. 9.25 s
    check = check_command(load_scenario(write_scenario(tmp_path / "model.yaml")), _data(tmp_path, u))
    assert not check.matched
    assert [(e["label"], e["time_s"]) for e in check.events] == [
        ("step 1 (+2 V)", 1.0), ("step 2 (-2 V)", 3.0), ("step 3 (-2 V)", 5.5), ("step 4 (+2 V)", 7.5),
        ("step 5 (+2 V)", 8.5), ("step 6 (-2 V)", 9.25)]
    assert len(check.warnings) == 1
    assert "do not follow the scenario's motion program: 6 found" in check.warnings[0]
    assert "the program has 4" in check.warnings[0]


def test_an_accelerometer_in_mv_is_refused_with_its_column(tmp_path, monkeypatch):
    """1000 times the model's output: it came out as a sensor gain error of +99 900 %."""
    import cmmvib.calibrate.loop as loop

    t, u, y, _ = measure()
    data = read_measured_data(write_csv(tmp_path / "mv.csv", t, u, 1000 * y), STEP_S)
    monkeypatch.setattr(loop, "fit_candidate", lambda *a, **k: pytest.fail("a candidate was fitted"))
    with pytest.raises(DataError, match=r"is (1000|99\d\.\d) times the model's output .*logged in mV") as info:
        calibrate(load_scenario(write_scenario(tmp_path / "model.yaml")), data)
    assert info.value.column == "accel"


def test_an_inverted_command_of_a_recording_that_ends_early_is_refused(tmp_path, monkeypatch):
    """The logger stopped at 4.5 s, in the dwell after +X, with the command's sign
    inverted: its two steps are at the program's own times with the other sign. They also
    pair, with the right sign, with -X's start and stop 4.5 s on, and were taken so; the
    accelerometer was then blamed (negating it, as advised, let the data into the fits).
    Steps of the other sign at the program's times are refused as an inverted command, and
    the message names the other reading."""
    end = int(round(4.5 / STEP_S))
    t, u, y, _ = measure(command=command_profile()[:end])
    _no_fit(monkeypatch)
    data = read_measured_data(write_csv(tmp_path / "d.csv", t, -u, y), STEP_S)
    with pytest.raises(DataError, match="the command's sign is inverted") as info:
        calibrate(load_scenario(write_scenario(tmp_path / "model.yaml")), data)
    assert info.value.column == "command"
    assert ("if the recording starts 4.5 s into the program rather than at its start (its steps "
            "would then be the program's start(-X) on)") in str(info.value)


def test_a_recording_that_starts_in_a_move_pairs_its_step_by_the_levels(tmp_path):
    """Cut at 6 s, in the -X move: its one step, -2 V -> 0, is stop(-X); a start(+X),
    0 -> +2 V, is the same jump, and it was paired with it (labelled a start, with a
    +500 ms shift). The levels before and after tell them apart."""
    u = command_profile()[int(round(6.0 / STEP_S)):]
    check = check_command(load_scenario(write_scenario(tmp_path / "model.yaml")), _data(tmp_path, u))
    assert check.matched and check.shift_s == pytest.approx(-6.0)
    assert [(e["label"], e["kind"], e["time_s"]) for e in check.events] == [
        ("stop(-X)", "stop", pytest.approx(1.5))]
    assert any("the data starts during a move" in w for w in check.warnings)


@pytest.mark.parametrize("drift", [0.02, 0.05, 0.08])
def test_a_sensor_drift_does_not_decide_the_sign_of_a_record_that_ends_early(tmp_path, model_output,
                                                                           drift):
    """A record that ends at 6 s (not symmetric in time) with a sensor drift: the drift
    ramp passed the 3 Hz low-pass and projected on the rigid-body acceleration (0.05 V/s
    turned a right sensor's gain to -0.49, 0.08 V/s refused it, and inverted ones were
    accepted). With the line removed the gain is the brick-wall slope of the record
    without drift, computed here."""
    from cmmvib.calibrate.loop import check_accelerometer

    end = int(round(6.0 / STEP_S))
    t, u, y, _ = measure(command=command_profile()[:end])
    model = model_output[:end]
    expected = _brick_wall_slope(model, y, 400)
    drifting = y + drift * t
    right = read_measured_data(write_csv(tmp_path / "right.csv", t, u, drifting), STEP_S)
    assert check_accelerometer(right, model).gain == pytest.approx(expected, abs=0.05)
    inverted = read_measured_data(write_csv(tmp_path / "inverted.csv", t, u, 2 * y[0] - y + drift * t),
                                  STEP_S)
    with pytest.raises(DataError, match="moves opposite to the model's"):
        check_accelerometer(inverted, model)


@pytest.mark.parametrize("delay_s", [0.0, 0.03, 0.05, 0.2])
def test_an_accelerometer_in_mv_is_refused_behind_a_command_delay(tmp_path, model_output, delay_s):
    """Behind a 30 or 50 ms delay the gain below 3 Hz at lag 0 is 0.94 or 0.85 of the
    sensitivity, behind 200 ms 0 (brick-wall slopes computed here); at the best lag it is 1:
    an accelerometer in mV, 850-1000 times the model, was accepted by a 5 % window about
    1000 and went into the fits."""
    from cmmvib.calibrate.loop import check_accelerometer

    t, u, y, _ = measure(delay_s=delay_s)
    assert 0.95 < _brick_wall_slope(model_output, y, 400, max_lag_s=0.2)[0] < 1.05
    data = read_measured_data(write_csv(tmp_path / "mv.csv", t, u, 1000 * y), STEP_S)
    with pytest.raises(DataError, match="logged in mV"):
        check_accelerometer(data, model_output)


def test_a_rest_between_two_codes_of_a_loggers_ad_is_not_a_ramp(tmp_path):
    """The command read by a 16-bit A/D (20 V range), its rest between two codes: 40 % of
    the rest samples one code up. The median deviation is 0, and the walk to where the
    command leaves its rest went back over every one-code flicker: start(+X) was placed
    40 ms early."""
    lsb = 20.0 / 65536
    u = command_profile()
    pattern = np.random.default_rng(1).permutation(np.r_[np.ones(2), np.zeros(3)])
    flicker = lsb * np.resize(pattern, u.size)  # (two of every five samples one code up)
    u = np.round(u / lsb) * lsb + flicker * (np.abs(u) < 1e-9)
    check = check_command(load_scenario(write_scenario(tmp_path / "model.yaml")), _data(tmp_path, u))
    assert check.matched and check.warnings == []
    assert [s.index for s in check.steps] == [400, 1200, 2200, 3000]


@pytest.mark.parametrize("shape", ["sine", "hann"])
@pytest.mark.parametrize("amplitude, length", [(0.2, 5), (1.0, 10)])
def test_a_correction_burst_in_the_dwell_does_not_delay_a_ramped_step(tmp_path, amplitude, length,
                                                                     shape):
    """A 0.2 s S-curve from each event, and correction bursts (a sine period and a Hann
    pulse of 0.2 or 1 V over 5 or 10 samples) in the dwell before start(-X): counted in a plain
    standard deviation of the rest, the burst raised the noise floor above the walk's 5 %,
    and start(-X) was found up to 9 samples late (a controlled run with a push in the
    dwell: 27.5 ms, past the tolerance)."""
    u = np.convolve(command_profile(), _smoothstep(80))[:4000]
    u[2100:2100 + length] += amplitude * (np.sin(np.linspace(0, 2 * np.pi, length)) if shape == "sine"
                                          else np.hanning(length + 2)[1:-1])
    check = check_command(load_scenario(write_scenario(tmp_path / "model.yaml")), _data(tmp_path, u))
    assert check.matched and check.warnings == []
    assert [s.index for s in check.steps] == [400, 1200, 2200, 3000]


@pytest.mark.parametrize("seed", [0, 1])
def test_a_step_after_a_short_dwell_is_not_placed_early(tmp_path, seed):
    """A 0.02 s dwell between the moves (8 samples) and 2 mV of noise on the command: the
    rest before the -X start is shorter than the samples the noise estimate leaves out
    for a ramp's start, so the noise was 0 and the walk went back over the noise, 4
    samples before the event."""
    path = tmp_path / "short_dwell.yaml"
    path.write_text(write_scenario(tmp_path / "model.yaml").read_text().replace(
        "duration: 2.0, dwell: 2.5}\n    - {direction: -X", "duration: 2.0, dwell: 0.02}\n    - {direction: -X"))
    u = np.zeros(2800)
    u[400:1200], u[1208:2008] = 2.0, -2.0
    u += 0.002 * np.random.default_rng(seed).standard_normal(u.size)
    check = check_command(load_scenario(path), _data(tmp_path, u))
    assert check.matched
    assert [s.index for s in check.steps] == [400, 1200, 1208, 2008]


def _random_program(rng):
    """1-4 moves of random direction, command, duration and dwell; the last dwell 1.5 s."""
    moves = [(str(rng.choice(["+X", "-X"])), float(rng.choice([0.5, 1.0, 2.0, 3.0])),
              float(rng.choice([0.3, 0.5, 1.0, 2.0])), float(rng.choice([0.1, 0.3, 1.0, 2.0])))
             for _ in range(int(rng.integers(1, 5)))]
    moves[-1] = moves[-1][:3] + (1.5,)
    return float(rng.choice([0.25, 0.5, 1.0])), moves


@pytest.mark.parametrize("seed", range(4))
def test_random_programs_shaped_delayed_and_quantised_are_found_at_their_steps(tmp_path, seed):
    """25 random programs per seed (1-4 moves, commands 0.5-3 V, segments 0.1-2 s), each
    command shaped (none, a linear ramp or an S-curve of 10-100 ms, a ZV staircase),
    delayed by 0-2 samples, and in a third of them read by a 16-bit A/D: every step is
    found at its first sample, the steps match the program, and no data is refused. The
    step finder's window is a quarter of the shortest segment: a ZV's halves 13 samples
    apart and ramps longer than the window were found as several steps, and refused as
    'times the program' when one was missed. (A ramp as long as half the shortest segment
    leaves no rest between two steps and is left out.)"""
    rng = np.random.default_rng(1000 + seed)
    lsb = 20.0 / 65536
    for trial in range(25):
        rest, moves = _random_program(rng)
        path = _program_file(tmp_path, rest, moves, f"random{trial}.yaml")
        u, truth = _program_command(rest, moves)
        n = u.size
        shortest = min([rest] + [x for m in moves for x in m[2:]])
        samples = int(rng.choice([4, 12, 20, 40]))
        shape = str(rng.choice(["step", "linear", "s-curve", "zv"]))
        if shape in ("linear", "s-curve") and samples * STEP_S > 0.5 * shortest:
            shape = "step"
        kernel = {"step": np.ones(1), "linear": np.ones(samples) / samples, "s-curve": _smoothstep(samples),
                  "zv": np.r_[0.5, np.zeros(12), 0.5]}[shape]
        delay = int(rng.integers(0, 3))
        u = np.r_[np.zeros(delay), np.convolve(u, kernel)[:n - delay]]
        if rng.random() < 1 / 3:
            u = np.round(u / lsb) * lsb
        check = check_command(load_scenario(path), _data(tmp_path, u, name=f"random{trial}.csv"))
        assert check.matched, (trial, shape, samples, moves, check.warnings)
        assert [s.index for s in check.steps] == [t + delay for t in truth], (trial, shape, samples, moves)
        assert check.shift_s == pytest.approx(delay * STEP_S)


def _program_command(rest, moves):
    """The command of a program, one value per controller sample, and its steps' samples."""
    n = int(round((rest + sum(m[2] + m[3] for m in moves)) / STEP_S))
    u, k, steps = np.zeros(n), int(round(rest / STEP_S)), []
    for direction, command, duration, dwell in moves:
        end = k + int(round(duration / STEP_S))
        u[k:end] = (1 if direction == "+X" else -1) * command
        steps += [k, end]
        k = end + int(round(dwell / STEP_S))
    return u, steps


def _program_file(tmp_path, rest, moves, name="program.yaml"):
    head, _ = write_scenario(tmp_path / "model.yaml").read_text().split("  moves:\n")
    path = tmp_path / name
    path.write_text(head.replace("initial_rest: 1.0", f"initial_rest: {rest}") + "  moves:\n" + "".join(
        f"    - {{direction: {d}, command: {c}, duration: {du}, dwell: {dw}}}\n" for d, c, du, dw in moves)
        + "seed: 1\n")
    return path


def test_steps_that_pair_wrongly_are_warned_of_not_refused_as_a_factor(tmp_path):
    """0.1 s S-curves on a program with 0.1 s dwells: a stop's ramp runs into the next
    start's, and one step is not found. The other seven, paired in order with the
    program's eight, have ratios of both signs and any size; their median (-0.98) was
    refused as 'the command is -0.98 times the program', which is no units error. Steps
    that do not share one factor are warned of as not following the program."""
    moves = [("+X", 1.0, 0.3, 0.1), ("-X", 3.0, 0.5, 0.1), ("-X", 0.5, 0.5, 1.0), ("-X", 2.0, 1.0, 1.5)]
    path = _program_file(tmp_path, 1.0, moves)
    u, _ = _program_command(1.0, moves)
    u = np.convolve(u, _smoothstep(40))[:u.size]
    check = check_command(load_scenario(path), _data(tmp_path, u))
    assert not check.matched and len(check.steps) < 8
    assert len(check.warnings) == 1 and "do not follow the scenario's motion program" in check.warnings[0]


def test_zv_halves_of_the_smallest_step_on_a_noisy_command_are_one_step(tmp_path):
    """A ZV-shaped command whose smallest step is 0.5 V (halves of 0.25 V, 13 samples
    apart) with 1 mV of noise, in the 10-sample window of a program with a 0.1 s dwell:
    at a threshold of half the smallest step each half sat on it, and noise made some
    halves steps of their own. At 0.4 of it both halves are found and joined."""
    moves = [("+X", 3.0, 1.0, 1.0), ("+X", 0.5, 1.0, 0.1), ("+X", 1.0, 0.5, 1.5)]
    path = _program_file(tmp_path, 1.0, moves)
    u, truth = _program_command(1.0, moves)
    n = u.size
    u = np.convolve(u, np.r_[0.5, np.zeros(12), 0.5])[:n]
    for seed in range(10):
        noisy = u + 0.001 * np.random.default_rng(seed).standard_normal(n)
        check = check_command(load_scenario(path), _data(tmp_path, noisy, name=f"zv{seed}.csv"))
        assert check.matched, (seed, check.warnings)
        assert [s.index for s in check.steps] == truth


@pytest.mark.parametrize("rest, moves, factor, end", [
    (1.0, [("+X", 2.0, 1.0, 1.0), ("+X", 1.0, 0.5, 1.5)], 0.5, 1000),
    (0.25, [("+X", 1.0, 1.0, 2.0), ("+X", 0.5, 2.0, 0.0), ("+X", 0.5, 1.0, 1.5)], 0.5, 900),
    (1.0, [("-X", 2.0, 2.0, 0.3), ("-X", 3.0, 2.0, 0.0), ("+X", 1.0, 0.1, 1.5)], 1.5, 800),
])
def test_a_command_a_factor_off_that_ends_early_is_refused(tmp_path, rest, moves, factor, end):
    """The program's command times 0.5 or 1.5, recorded from its start and ending early:
    its steps, at the program's own times, paired in size with later steps of the program
    (a 1 V move taken for the program's second, 0.5 s long, move) and were accepted as
    a recording that starts within it. Steps at the program's own times sharing one
    factor are the program's; a later place needs time shifts that agree."""
    path = _program_file(tmp_path, rest, moves)
    u, _ = _program_command(rest, moves)
    with pytest.raises(DataError, match=f"steps are {factor:g} times the scenario's motion program's"):
        check_command(load_scenario(path), _data(tmp_path, factor * u[:end]))


@pytest.mark.parametrize("factor", [1.0, 1000.0, 0.5, 1.5, -1.0])
def test_data_that_ends_just_after_a_ramped_step_keeps_it_one_step(tmp_path, factor):
    """12-sample S-curves; the data ends 20 samples after a stop begins (8 samples of rest
    after it): the last window is short, and the step was cut there, its rest found as a
    step of its own, so the steps no longer paired one for one and the refusals of 1000x,
    0.5x, 1.5x and an inverted command were lost."""
    rest = 0.25
    moves = [("+X", 3.0, 0.3, 0.1), ("+X", 2.0, 2.0, 0.1), ("+X", 1.0, 0.5, 1.0), ("-X", 2.0, 0.3, 1.5)]
    path = _program_file(tmp_path, rest, moves)
    u, truth = _program_command(rest, moves)
    u = factor * np.convolve(u, _smoothstep(12))[:u.size][:1080]
    if factor == 1.0:
        check = check_command(load_scenario(path), _data(tmp_path, u))
        assert check.matched and [s.index for s in check.steps] == truth[:4]
    else:
        with pytest.raises(DataError, match="inverted" if factor < 0 else f"{factor:g} times"):
            check_command(load_scenario(path), _data(tmp_path, u))


def test_a_place_in_the_program_needs_one_time_shift():
    """_offset pairs the data's steps with the program's from a later step only when their
    time shifts agree: a 1 V move of 1 s is not the program's 0.5 s move of 1 V, whose
    steps are 0.5 s apart, though their signs, sizes and levels match."""
    from cmmvib.calibrate.program import CommandStep, ProgramStep, _offset

    program = [ProgramStep(1.0, 0.0, 2.0, ()), ProgramStep(2.0, 2.0, 0.0, ()),
               ProgramStep(3.0, 0.0, 1.0, ()), ProgramStep(3.5, 1.0, 0.0, ())]
    one_second = [CommandStep(400, 1.0, 0.0, 1.0), CommandStep(800, 2.0, 1.0, 0.0)]
    assert _offset(one_second, program) == 0  # (no place: the refusals name the first steps)
    half_second = [CommandStep(400, 1.0, 0.0, 1.0), CommandStep(600, 1.5, 1.0, 0.0)]
    assert _offset(half_second, program) == 2


def _three_moves(tmp_path):
    """The test scenario with a third move, +X at 1.5 V (2 s, dwell 2.5 s): a recording
    from the dwell after -X holds a +X move, paired with the program's third by its size."""
    path = write_scenario(tmp_path / "three_moves.yaml")
    path.write_text(path.read_text().replace(
        "    - {direction: -X, command: 2.0, duration: 2.0, dwell: 2.5}\n",
        "    - {direction: -X, command: 2.0, duration: 2.0, dwell: 2.5}\n"
        "    - {direction: +X, command: 1.5, duration: 2.0, dwell: 2.5}\n"))
    scenario = load_scenario(path)
    from cmmvib.calibrate.program import lead_in

    return scenario, lead_in(scenario.motion, scenario.motion.duration_ns() * 1e-9, STEP_S)


@pytest.mark.parametrize("cut_s", [6.5, 7.6])
def test_a_backlash_fitted_after_a_lead_in_starts_the_play_where_the_program_does(tmp_path, cut_s):
    """A 2 mm backlash, engaged for +X at the program's start, in the run of a +X, -X, +X
    program, cut at 6.5 s (in the -X move) and 7.6 s (in the dwell after it). The play was
    started at the data's first sample: engaged for -X there, it came out as initial_side
    -1, which the calibrated scenario then had at the program's start (its whole run fitted
    26.1 % instead of 97.2 %, its first move's -17.9 %). Over the lead-in and the data, the
    lead-in's reversal leaves both sides alike at the data's start, and the default +1,
    the truth's, is kept; the gap is 2.001 mm as before."""
    from cmmvib.calibrate.loop import fit_percent
    from cmmvib.calibrate.replay import replay

    scenario, u = _three_moves(tmp_path)
    t, u, y, _ = measure(backlash_m=0.002, command=u)
    cut = int(round(cut_s / STEP_S))
    data = _cut(tmp_path, t, u, y, cut)
    result = calibrate(scenario, data, candidates=("backlash",))
    assert result.command_check.shift_s == pytest.approx(-cut_s)
    assert [e.name for e in result.effects] == ["backlash"]
    parameters = result.effects[0].parameters
    assert parameters["gap"] == pytest.approx(0.002, rel=0.01)
    assert parameters["initial_side"] == 1.0
    assert fit_percent(y, replay(scenario, u, [("backlash", parameters)]).accel) > 96.0


def test_a_sensor_drift_fitted_after_a_lead_in_is_at_the_replays_time(tmp_path):
    """0.03 V of offset and 0.004 V/s of drift from the program's start, in its run cut at
    4 s (in the dwell after +X). The sensor effect adds ``offset + drift t`` at the replay's
    time, which starts with the lead-in, 4 s before the data: fitted at the data's own time,
    the offset came out as the data's at their start, 0.0458 V, replayed 0.016 V too high
    (fit 89.7 %; 97.3 % from the whole run). Fitted at the replay's time: 0.0295 V
    (+-0.0005), 0.00407 V/s, fit 96.8 %."""
    t, u, y, _ = measure(offset_v=0.03, drift_v_per_s=0.004)
    cut = int(round(4.0 / STEP_S))
    data = _cut(tmp_path, t, u, y, cut)
    result = calibrate(load_scenario(write_scenario(tmp_path / "model.yaml")), data,
                       candidates=("sensor_offset_drift",))
    assert [e.name for e in result.effects] == ["sensor_offset_drift"]
    effect = result.effects[0]
    assert abs(effect.parameters["offset"] - 0.03) < 3 * effect.standard_errors["offset"] + 2e-4
    assert effect.parameters["drift"] == pytest.approx(0.004, rel=0.05)
    assert result.fit_percent_after > 96.0


@pytest.mark.parametrize("cut_s", [2.0, 3.1])
def test_a_sensor_gain_fitted_after_a_lead_in_is_about_the_programs_rest(tmp_path, cut_s):
    """A +10 % sensitivity error in the program's run cut at 2 s (in the +X move) and 3.1 s
    (in the ringing 0.1 s after its stop). The gain's zero, the model's output at rest, was
    the mean before the data's command first changes: that of the move, 0.0506 V, or of
    the ringing dwell, 0.0509 V, where the model rests at 0.0500 V (the sensor's offset);
    now the mean before the lead-in's first move. The gain did not move with it (the same
    to 0.01 %)."""
    t, u, y, _ = measure({"accelerometer_sensitivity": 1.1 / 9.80665})
    cut = int(round(cut_s / STEP_S))
    data = _cut(tmp_path, t, u, y, cut)
    result = calibrate(load_scenario(write_scenario(tmp_path / "model.yaml")), data,
                       candidates=("sensor_gain",))
    assert [e.name for e in result.effects] == ["sensor_gain"]
    effect = result.effects[0]
    assert effect.parameters["zero"] == pytest.approx(0.05, abs=2e-5)
    assert effect.parameters["gain_error"] == pytest.approx(0.1, abs=0.003)
