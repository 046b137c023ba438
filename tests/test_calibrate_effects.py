"""``calibrate`` finds an effect the scenario does not declare, fits it, and finds nothing else.

The "measured" data come from ``tests/support/measured_data.py``: the built-in plant and
servo with the effect added by the test's own code (not by ``cmmvib.calibrate.effects``),
the plant's accelerometer noise (5 mV, another seed than the model) and a 12-bit A/D,
10 s at 400 Hz with a +X and a -X move. Each test states its tolerance on the fitted
parameter and the margin by which the NRMSE fit must improve.
"""

import numpy as np
import pytest

from cmmvib.calibrate.data import read_measured_data
from cmmvib.calibrate.effects import EFFECT_TYPES
from cmmvib.calibrate.loop import calibrate
from cmmvib.cosim.scenario import load_scenario
from support.measured_data import STEP_S, command_profile, measure, write_csv, write_scenario

SENSITIVITY = 1.0 / 9.80665  # V per m/s^2, the plant's accelerometer


def _calibrate(tmp_path, scenario_parameters=None, truth_parameters=None, candidates=None, **effect):
    scenario = load_scenario(write_scenario(tmp_path / "model.yaml", scenario_parameters))
    t, u, y, x = measure(truth_parameters, **effect)
    data = read_measured_data(write_csv(tmp_path / "measured.csv", t, u, y, x), STEP_S)
    return calibrate(scenario, data) if candidates is None else calibrate(scenario, data, candidates)


def _only(result, name):
    assert [e.name for e in result.effects] == [name], [(e.name, e.parameters) for e in result.effects]
    return result.effects[0]


def test_sensor_offset_and_drift(tmp_path):
    result = _calibrate(tmp_path, offset_v=0.04, drift_v_per_s=0.004)
    effect = _only(result, "sensor_offset_drift")
    assert effect.parameters["offset"] == pytest.approx(0.04, abs=0.002)     # 5 %
    assert effect.parameters["drift"] == pytest.approx(0.004, abs=0.0004)   # 10 %
    # the standard errors are honest for this linear effect: the truth within 4 of them
    for key, truth in (("offset", 0.04), ("drift", 0.004)):
        assert abs(effect.parameters[key] - truth) < 4 * effect.standard_errors[key]
    assert result.fit_percent_after - result.fit_percent_before > 20.0
    assert result.steps[-1].diagnostics.whiteness["white"]


@pytest.mark.parametrize("error", [0.08, -0.05])
def test_sensor_gain_error(tmp_path, error):
    # the truth is the plant's own sensitivity off by `error`: it scales what the sensor
    # measures, not its 0.05 V offset (nor its noise); nothing else may be added
    result = _calibrate(tmp_path, truth_parameters={"accelerometer_sensitivity": SENSITIVITY * (1 + error)})
    effect = _only(result, "sensor_gain")
    assert effect.parameters["gain_error"] == pytest.approx(error, abs=0.05 * abs(error))   # 5 %
    assert abs(effect.parameters["gain_error"] - error) < 2.576 * effect.standard_errors["gain_error"] + 1e-3
    assert effect.parameters["zero"] == pytest.approx(0.05, abs=0.002)  # the model's rest output
    assert result.fit_percent_after - result.fit_percent_before > 2.0
    assert result.fit_percent_after > 96.0


@pytest.mark.parametrize("delay_s", [0.004, 0.07, 0.15])
def test_pure_time_delay_on_the_command(tmp_path, delay_s):
    """70 ms, searched over 0-50 ms, came out as a 7 mm backlash, a 34 Hz mode, a 1.4 ms
    delay (the alias of 70 ms one period of the 15 Hz ringing, 67 ms, away) and a -10 %
    gain, with a residual far from white; within the 0-200 ms searched now it is itself."""
    result = _calibrate(tmp_path, delay_s=delay_s)
    effect = _only(result, "command_delay")
    assert effect.parameters["delay"] == pytest.approx(delay_s, abs=0.0002)    # 0.2 ms
    assert effect.standard_errors["delay"] < 1e-4
    assert result.fit_percent_after - result.fit_percent_before > 30.0
    assert result.warnings == []


def test_coulomb_friction_on_the_carriage(tmp_path):
    result = _calibrate(tmp_path, friction_n=20.0)
    effect = _only(result, "coulomb_friction")
    # the truth is -Fc tanh(v / 1 mm/s), the effect -Fc sat(v / 1 mm/s): 5 % apart at most
    assert effect.parameters["force"] == pytest.approx(20.0, rel=0.05)
    assert result.fit_percent_after - result.fit_percent_before > 4.0
    assert result.fit_percent_after > 96.0


def test_backlash_in_the_belt_drive(tmp_path):
    result = _calibrate(tmp_path, backlash_m=0.002)
    effect = _only(result, "backlash")
    assert effect.parameters["gap"] == pytest.approx(0.002, rel=0.05)
    assert effect.parameters["initial_side"] == 1.0
    assert result.fit_percent_after - result.fit_percent_before > 50.0
    # the residual around start(-X), the event the lost motion shifts, is back to the noise
    t = result.data.time_s
    window = (t >= 5.5) & (t < 6.0)
    assert np.std(result.steps[0].residual[window]) > 0.1
    assert np.std(result.steps[-1].residual[window]) < 0.008
    assert all(abs(e["j_error_percent"]) < 3.0 for e in result.steps[-1].j_events)


def test_missing_structural_mode(tmp_path):
    # the model lacks the plant's 21.2 Hz mode (participation 0.12 at full extension)
    result = _calibrate(tmp_path, {"mode2_participation_extended": 0.0})
    effect = _only(result, "missing_mode")
    p = effect.parameters
    assert p["frequency"] == pytest.approx(21.2, abs=0.1)
    assert p["damping_ratio"] == pytest.approx(0.015, abs=0.002)
    assert p["gain"] == pytest.approx(0.12 * SENSITIVITY, rel=0.05)
    assert p["direction"] == 0.0
    assert result.fit_percent_after - result.fit_percent_before > 8.0


def test_missing_mode_present_in_one_direction_only(tmp_path):
    # the model lacks the 30.8 Hz mode that the plant has only moving +X
    result = _calibrate(tmp_path, {"direction_mode_participation": 0.0})
    effect = _only(result, "missing_mode")
    p = effect.parameters
    assert p["frequency"] == pytest.approx(30.8, abs=0.1)
    assert p["direction"] == 1.0
    assert p["gain"] == pytest.approx(0.35 * SENSITIVITY, rel=0.05)
    assert result.fit_percent_after - result.fit_percent_before > 20.0


def test_two_effects_at_once(tmp_path):
    result = _calibrate(tmp_path, {"direction_mode_participation": 0.0},
                        offset_v=0.03, drift_v_per_s=0.003)
    found = {e.name: e.parameters for e in result.effects}
    assert sorted(found) == ["missing_mode", "sensor_offset_drift"]
    assert found["sensor_offset_drift"]["offset"] == pytest.approx(0.03, abs=0.002)
    assert found["sensor_offset_drift"]["drift"] == pytest.approx(0.003, abs=0.0004)
    assert found["missing_mode"]["frequency"] == pytest.approx(30.8, abs=0.1)
    assert found["missing_mode"]["direction"] == 1.0
    assert result.fit_percent_after - result.fit_percent_before > 30.0
    # each effect improved the fit when it was added
    assert all(e.fit_percent_after > e.fit_percent_before + 5.0 for e in result.effects)


def test_an_effect_outside_the_candidates_is_reported_unexplained(tmp_path):
    # a 7.3 Hz, 30 mV sinusoid on the sensor (floor vibration): no candidate models it
    result = _calibrate(tmp_path, sinusoid=(0.03, 7.3))
    assert result.effects == []
    peaks = [u for u in result.unexplained if u["kind"] == "spectral_peak"]
    assert peaks and peaks[0]["frequency_hz"] == pytest.approx(7.3, abs=0.3)
    # the missing-mode candidate was fitted there and refused, with the reason
    mode = [r for r in result.rounds if r.name == "missing_mode"]
    assert mode and "not a mode driven by the carriage" in mode[0].note
    assert not result.steps[-1].diagnostics.whiteness["white"]


def test_a_quadratic_sensor_nonlinearity_is_not_absorbed_as_offset_or_gain(tmp_path):
    # y + 0.3 (y - y0)^2: its mean looks like an offset, its shape like a gain; neither fits
    result = _calibrate(tmp_path, quadratic=0.3)
    assert result.effects == []
    kinds = {u["kind"] for u in result.unexplained}
    assert {"mean", "not_white"} <= kinds
    # the square of the 15 Hz ringing: a peak at twice the dominant mode's frequency
    peaks = [u["frequency_hz"] for u in result.unexplained if u["kind"] == "spectral_peak"]
    assert any(abs(f - 30.0) < 1.0 for f in peaks)
    offset = [r for r in result.rounds if r.name == "sensor_offset_drift"][0]
    assert offset.explained_percent > 5.0 and not offset.accepted


def test_no_effect_no_false_discovery(tmp_path):
    result = _calibrate(tmp_path)
    assert result.effects == []
    assert result.fit_percent_after == result.fit_percent_before
    assert result.steps[-1].diagnostics.whiteness["white"]
    # the residual is the measurement noise: 5 mV plus the A/D's 1.4 mV
    lsb = 20.0 / 4096
    assert result.steps[-1].rms == pytest.approx(np.hypot(0.005, lsb / np.sqrt(12)), rel=0.1)


def test_the_rest_level_is_the_output_before_the_command_first_moves():
    from types import SimpleNamespace

    from cmmvib.calibrate.candidates import rest_level

    command = np.r_[np.zeros(100), np.full(300, 2.0)]
    simulated = np.r_[np.full(100, 0.05), np.full(300, 1.05)]  # the whole mean would be 0.8
    assert rest_level(SimpleNamespace(command=command, simulated=simulated)) == pytest.approx(0.05)
    short = SimpleNamespace(command=command[85:], simulated=simulated[85:])  # 15 samples of rest
    assert rest_level(short) == 0.0


def test_a_known_friction_is_recovered_within_its_interval_at_the_replayed_optimum(tmp_path):
    """The truth is the calibration's own effect model (-8 N sat(v / 1 mm/s), run by cmmvib
    run with the plant's noise), so the fit must land on it: it used to stop short, here at
    7.75 +- 0.076 N for a true 8.0 N, before the replayed residual was smallest (now 7.99 +- 0.13)."""
    from cmmvib.calibrate.replay import replay
    from cmmvib.cosim.runner import run_case

    truth = write_scenario(tmp_path / "truth.yaml")
    truth.write_text(truth.read_text() + "effects:\n  - {name: coulomb_friction, parameters: {force: 8.0}}\n")
    truth_scenario = load_scenario(truth)
    log = run_case(truth_scenario, truth_scenario.cases[0], tmp_path / "run").log_path
    scenario = load_scenario(write_scenario(tmp_path / "model.yaml"))
    data = read_measured_data(log, STEP_S)
    result = calibrate(scenario, data, candidates=("coulomb_friction",))
    effect = _only(result, "coulomb_friction")
    force, se = effect.parameters["force"], effect.standard_errors["force"]
    assert abs(force - 8.0) < 2.576 * se and se < 0.25
    # independently: the replayed residual sum of squares at force -+ se and at the fit (the
    # loop's re-simulation); the vertex of the parabola through them is the fit
    rss = [float(np.sum((data.accel - replay(scenario, data.command, [
        ("coulomb_friction", {"force": f})]).accel) ** 2)) for f in (force - se, force + se)]
    kept = [r for r in result.rounds if r.accepted][0]
    low, mid, high = rss[0], kept.test["rss_after"], rss[1]
    vertex = force + se * (low - high) / (2.0 * (low + high - 2.0 * mid))
    assert abs(vertex - force) < 0.1 * se


def _with_effects(path, *effects):
    """Append ``effects:`` items (YAML flow mappings) to the scenario at ``path``."""
    path.write_text(path.read_text() + "effects:\n" + "".join(f"  - {e}\n" for e in effects))
    return load_scenario(path)


@pytest.mark.parametrize("prior, truth, candidate, key, value", [
    # (the scenario's effect, the truth, what the refit must give: the fit from scratch)
    ("{name: sensor_offset_drift, parameters: {offset: 0.01, drift: 0.001}}",
     {"offset_v": 0.04, "drift_v_per_s": 0.004}, "sensor_offset_drift", "offset", 0.04),
    ("{name: sensor_gain, parameters: {gain_error: 0.03, zero: 0.05}}",
     {"plant_parameters": {"accelerometer_sensitivity": SENSITIVITY * 1.08}}, "sensor_gain",
     "gain_error", 0.08),
    ("{name: command_delay, parameters: {delay: 0.002}}", {"delay_s": 0.004}, "command_delay",
     "delay", 0.004),
    ("{name: command_delay, parameters: {delay: 0.007}}", {"delay_s": 0.004}, "command_delay",
     "delay", 0.004),  # (a refit may lower it)
])
def test_an_effect_already_in_the_scenario_is_refitted_in_its_place(tmp_path, prior, truth,
                                                                    candidate, key, value):
    """It used to be skipped silently (a 0.2 V offset more than the scenario's stayed
    unexplained); its refit composes exactly with it, so it must equal the fit from a
    scenario without it, and the calibrated scenario has it once, with the new value."""
    from cmmvib.calibrate.report import write_calibrated_scenario

    t, u, y, x = measure(**truth)
    data = read_measured_data(write_csv(tmp_path / "measured.csv", t, u, y, x), STEP_S)
    fresh = _only(calibrate(load_scenario(write_scenario(tmp_path / "fresh.yaml")), data,
                            candidates=(candidate,)), candidate)
    scenario = _with_effects(write_scenario(tmp_path / "model.yaml"), prior)
    result = calibrate(scenario, data, candidates=(candidate,))
    effect = _only(result, candidate)
    assert effect.replaces == dict(scenario.effects[0].parameters)
    assert effect.parameters[key] == pytest.approx(value, rel=0.05)
    for name in EFFECT_TYPES[candidate].fitted:
        assert effect.parameters[name] == pytest.approx(fresh.parameters[name], rel=1e-4, abs=1e-9)
        assert effect.standard_errors[name] == pytest.approx(fresh.standard_errors[name], rel=0.02)
    assert "refits the scenario's" in result.rounds[0].note
    written = load_scenario(write_calibrated_scenario(result, tmp_path / "out"))
    assert [(e.name, e.parameters[key]) for e in written.effects] == [(candidate, effect.parameters[key])]


def test_a_friction_already_in_the_scenario_is_refitted_to_the_same_total(tmp_path):
    from cmmvib.calibrate.replay import replay

    scenario = _with_effects(write_scenario(tmp_path / "model.yaml"),
                             "{name: coulomb_friction, parameters: {force: 12.0}}")
    u = command_profile()
    y = replay(scenario, u, [("coulomb_friction", {"force": 8.0})], quiet=False).accel
    data = read_measured_data(write_csv(tmp_path / "measured.csv", np.arange(u.size) * STEP_S, u, y),
                              STEP_S)
    effect = _only(calibrate(scenario, data, candidates=("coulomb_friction",)), "coulomb_friction")
    # less than the scenario's 12 N: the refit may lower it
    assert abs(effect.parameters["force"] - 8.0) < 2.576 * effect.standard_errors["force"]
    assert effect.replaces["force"] == 12.0


def test_an_effect_in_the_scenario_that_cannot_be_refitted_is_listed_as_not_tried(tmp_path):
    scenario = _with_effects(write_scenario(tmp_path / "model.yaml"),
                             "{name: backlash, parameters: {gap: 0.001}}")
    t, u, y, x = measure(backlash_m=0.002)
    data = read_measured_data(write_csv(tmp_path / "measured.csv", t, u, y, x), STEP_S)
    result = calibrate(scenario, data, candidates=("backlash", "sensor_offset_drift"))
    backlash = [r for r in result.rounds if r.name == "backlash"]
    assert len(backlash) == 1 and not backlash[0].accepted
    assert backlash[0].note.startswith("not tried: already in the scenario")
    assert "remove it from the scenario's effects" in backlash[0].note


def test_a_model_error_outside_the_candidates_is_said_to_be_stood_in_for(tmp_path):
    """The model's dominant mode at 15 Hz where the machine's is at 15.5 Hz: no candidate is a
    frequency error, so a 15.47 Hz "missing mode" and a sensor gain of -35 % are kept; the
    residual stays coloured, and the report, the JSON and the calibrated scenario say that
    the model still lacks something these effects may partly stand in for."""
    import json

    from cmmvib.calibrate.report import summary_json, write_report

    result = _calibrate(tmp_path, truth_parameters={"mode1_frequency_extended": 15.5},
                        candidates=("sensor_gain", "missing_mode"))
    assert sorted(e.name for e in result.effects) == ["missing_mode", "sensor_gain"]
    gain = [e for e in result.effects if e.name == "sensor_gain"][0].parameters["gain_error"]
    assert gain < -0.2  # (implausible for an accelerometer's calibration: the point)
    white = result.steps[-1].diagnostics.whiteness
    assert not white["white"]
    warning = [w for w in result.warnings if w.startswith("the final residual is not white")]
    assert len(warning) == 1
    assert f"Ljung-Box p = {white['p_value']:.2g}" in warning[0]
    assert "still lacks something" in warning[0] and "stand in for it" in warning[0]
    assert f"sensor_gain (gain error {100 * gain:+.3g} %)" in warning[0]
    assert "physically plausible" in warning[0]
    paths = write_report(result, tmp_path / "out", figures=False)
    assert warning[0] in json.loads(paths["json"].read_text())["warnings"]
    assert warning[0] in summary_json(result, paths["scenario"])["warnings"]
    markdown = paths["markdown"].read_text()
    assert markdown.index("## Warnings") < markdown.index("## Fit after each step")
    assert f"- **{warning[0]}**" in markdown
    assert f"# warning: {warning[0]}" in paths["scenario"].read_text()


def test_a_white_residual_gets_no_such_warning(tmp_path):
    result = _calibrate(tmp_path, offset_v=0.04, drift_v_per_s=0.004,
                        candidates=("sensor_offset_drift",))
    assert result.steps[-1].diagnostics.whiteness["white"] and result.warnings == []


@pytest.mark.parametrize("scenario_parameters, truth, candidate, parameter, bound", [
    # a 55 ms delay with the delay searched over 0..50 ms (MAX_DELAY_S set so: with the
    # 200 ms searched, a delay past it is fitted as its alias, a ringing period shorter)
    (None, {"delay_s": 0.055}, "command_delay", "delay", 0.05),
    # a mode with 30 % damping: the damping ratio searched is 0.002..0.2
    ({"mode2_participation_extended": 0.0},
     {"truth_parameters": {"mode2_participation_extended": 0.6, "mode2_damping_ratio": 0.3}},
     "missing_mode", "damping_ratio", 0.2),
])
def test_a_fit_at_the_edge_of_its_search_range_is_not_presented_as_found(
        tmp_path, monkeypatch, scenario_parameters, truth, candidate, parameter, bound):
    import cmmvib.calibrate.candidates as candidates
    from cmmvib.calibrate.report import summary_json

    monkeypatch.setattr(candidates, "MAX_DELAY_S", 0.05)
    result = _calibrate(tmp_path, scenario_parameters, candidates=(candidate,), **truth)
    effect = _only(result, candidate)
    assert effect.parameters[parameter] == pytest.approx(bound, rel=1e-3)
    assert len(effect.notes) == 1 and effect.notes[0].startswith("at the edge of its search range")
    assert f"{parameter} = {bound:.4g}" in effect.notes[0] and "not a found value" in effect.notes[0]
    assert f"{candidate} was kept, {effect.notes[0]}" in result.warnings
    assert summary_json(result, "x.yaml")["effects"][0]["notes"] == effect.notes


@pytest.mark.parametrize("delay_s, prior_s, late, says", [
    (0.21, 0.0, 0, "lags the model's output by 210 ms"),
    (0.21, 0.1, 0, "lags the model's output by 110 ms (the scenario's command delay of 100 ms"),
    (0.0, 0.0, 4, "leads the model's output by 10 ms"),
    (0.0, 0.005, 4, "leads the model's output by 15 ms"),
])
def test_a_lag_the_delay_candidate_cannot_fit_is_warned_of(tmp_path, delay_s, prior_s, late, says):
    """A delay past the 200 ms searched is fitted as its alias (210 ms as 144 ms), a
    negative one (the command logged ``late`` samples after the accelerometer) not at all:
    the sign check's lag below 3 Hz, which has no alias, says so."""
    path = write_scenario(tmp_path / "model.yaml")
    if prior_s:
        _with_effects(path, f"{{name: command_delay, parameters: {{delay: {prior_s}}}}}")
    scenario = load_scenario(path)
    t, u, y, x = measure(delay_s=delay_s)
    u = np.r_[np.zeros(late), u[:u.size - late]]
    data = read_measured_data(write_csv(tmp_path / "measured.csv", t, u, y, x), STEP_S)
    result = calibrate(scenario, data, candidates=("command_delay",))
    lagged = [w for w in result.warnings if "the measured accelerometer" in w]
    assert len(lagged) == 1 and says in lagged[0], result.warnings


def test_a_lag_within_the_range_gets_no_such_warning(tmp_path):
    result = _calibrate(tmp_path, candidates=("command_delay",), delay_s=0.15)
    assert not [w for w in result.warnings if "the measured accelerometer" in w]


def test_a_sensor_gain_implausible_for_an_accelerometer_is_noted(tmp_path):
    # +80 %: fitted, it explains the data, but no accelerometer is that far off its calibration
    result = _calibrate(tmp_path, truth_parameters={"accelerometer_sensitivity": SENSITIVITY * 1.8},
                        candidates=("sensor_gain",))
    effect = _only(result, "sensor_gain")
    assert effect.parameters["gain_error"] == pytest.approx(0.8, rel=0.05)
    assert effect.notes == [f"implausible as a sensitivity error: {100 * effect.parameters['gain_error']:+.4g} "
                            "% (an accelerometer is calibrated to a few %); check the data's units "
                            "and the plant's accelerometer_sensitivity, or what else this gain "
                            "stands in for"]
    assert f"sensor_gain was kept, {effect.notes[0]}" in result.warnings


@pytest.mark.parametrize("delay_s", [0.0007, 0.07, 0.199])
def test_the_delay_fit_takes_the_grids_best_with_a_quarter_of_its_costs(tmp_path, monkeypatch,
                                                                      delay_s):
    """The delay candidate's grid is a quarter sample over 0-200 ms (321 points: 4 times
    the 0-50 ms grid, 0.61 s on the benchmark's 60 s of data in every round). Its cost is
    taken at every sample and then about the best: at most 100 spline evaluations besides
    the bounded minimisation's, and the delay found is that from the whole grid."""
    import types

    import scipy.interpolate

    import cmmvib.calibrate.candidates as candidates
    from cmmvib.calibrate.replay import replay

    scenario = load_scenario(write_scenario(tmp_path / "model.yaml"))
    u = command_profile()
    base = replay(scenario, u).accel
    truth = replay(scenario, u, [("command_delay", {"delay": delay_s})]).accel
    noisy = truth + 0.005 * np.random.default_rng(3).standard_normal(u.size)
    ctx = types.SimpleNamespace(time_s=np.arange(u.size) * STEP_S, simulated=base,
                                residual=noisy - base, refit={}, step_s=STEP_S)
    spline = scipy.interpolate.CubicSpline(ctx.time_s, base)
    grid = np.arange(0.0, candidates.MAX_DELAY_S + 1e-12, STEP_S / 4)
    costs = [float(np.sum((ctx.residual - spline(np.clip(ctx.time_s - tau, 0.0, ctx.time_s[-1]))
                           + base) ** 2)) for tau in grid]
    evaluations = []

    class Counted(scipy.interpolate.CubicSpline):
        def __call__(self, x, nu=0, extrapolate=None):
            evaluations.append(nu)
            return super().__call__(x, nu, extrapolate)

    monkeypatch.setattr(candidates.scipy.interpolate, "CubicSpline", Counted)
    fit = candidates._fit_delay(ctx)
    best = int(np.argmin(costs))
    assert grid[max(best - 1, 0)] <= fit.parameters["delay"] <= grid[min(best + 1, grid.size - 1)]
    assert fit.parameters["delay"] == pytest.approx(delay_s, abs=2e-4)
    assert len(evaluations) <= 100 + 40  # (the grid's, then the bounded minimisation's)
