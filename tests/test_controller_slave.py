"""The controller cases as slaves: registry, lifecycle, A/D, logging of decisions."""

import numpy as np
import pytest

from cmmvib.controller.adaptive import FALLBACK_REASONS, AdaptiveController
from cmmvib.controller.mode_plant import ModePlant, ModePlantParameters
from cmmvib.controller.settings import TUNED
from cmmvib.controller.shaping import ShaperFilter, zv_shaper
from cmmvib.controller.slave import FALLBACK_CODES
from cmmvib.cosim.cases import CaseContext, build_case, case_types, quantize

CONTEXT = CaseContext()
STEP_NS = CONTEXT.step_ns


def _drive(slave, samples, reference=2.0, direction=1.0, read_twice=False, local_names=(),
           frames=None, arm_extension=None):
    """Step a slave in closed loop with the mode plant as the master would.

    With `local_names`, their values as the master logs them (read with the command,
    before the step) are appended to `frames`, one row per sample."""
    plant = ModePlant(ModePlantParameters(noise_v=0.005, offset_v=0.02), seed=5)
    names = ("reference_command", "direction", "move_index", "event_index", "accelerometer")
    inputs = list(slave.index(*names))
    output = slave.index("velocity_command")
    slave.setup(0, samples * STEP_NS)
    slave.start()
    measurements, commands = [], []
    for k in range(samples):
        y = plant.measure()
        measurements.append(y)
        slave.set_real(inputs, np.array([reference, direction, 0.0, 1.0, y]))
        if arm_extension is not None:
            slave.set_real([slave.index("arm_extension")], np.array([arm_extension(k)]))
        command = float(slave.get_real([output])[0])
        if read_twice:
            assert float(slave.get_real([output])[0]) == command
        commands.append(command)
        if local_names:
            frames.append(slave.get_real(list(slave.index(*local_names))).copy())
        slave.do_step(k * STEP_NS, STEP_NS)
        plant.step(command)
    slave.end()
    return np.array(measurements), np.array(commands)


def test_all_cases_are_registered():
    assert {"none", "adaptive", "adaptive_no_supervision", "fixed_model", "zv", "zvd"} <= set(case_types())


def test_adaptive_slave_equals_the_bare_controller_on_the_quantised_samples():
    slave = build_case("adaptive", "controller", {"preset": "tuned"}, CONTEXT)
    measurements, commands = _drive(slave, 400, read_twice=True)
    # The same controller, fed the A/D values computed here, gives the same commands.
    bare = AdaptiveController(TUNED)
    expected = [bare.step(quantize(y, CONTEXT.adc_bits, CONTEXT.adc_range_v), 2.0, 1.0)
                for y in measurements]
    np.testing.assert_array_equal(commands, expected)
    assert list(FALLBACK_CODES) == list(FALLBACK_REASONS) and FALLBACK_CODES[""] == 0


def test_the_locals_of_a_sample_are_logged_with_its_command():
    # The master logs a slave's frame before stepping it: the record of sample k must be
    # in the locals by then, not one sample later.
    slave = build_case("adaptive", "controller", {"preset": "tuned"}, CONTEXT)
    names = ("law_output", "washout_correction", "fallback_code", "excited", "x_1", "model_order",
             "a_1", "y_pred_1", "speed_guard", "carriage_direction", "model_regime",
             "models_restored", "model_projected", "control_weight", "tested_order")
    frames = []
    measurements, _ = _drive(slave, 300, local_names=names, frames=frames)
    bare = AdaptiveController(TUNED)
    expected = []
    for y in measurements:
        bare.step(quantize(y, CONTEXT.adc_bits, CONTEXT.adc_range_v), 2.0, 1.0)
        r = bare.last_record
        expected.append([r.law_output_v, r.correction_v, FALLBACK_CODES[r.fallback_reason],
                         float(r.excited), r.state[0], r.order, r.a[0],
                         r.predicted_outputs[0] if r.predicted_outputs.size else np.nan,
                         r.speed_guard, r.carriage_direction, r.model_regime,
                         float(r.models_restored), float(r.model_projected), r.control_weight,
                         r.tested_order])
    np.testing.assert_array_equal(np.array(frames), np.array(expected))
    assert len({row[2] for row in expected}) > 1  # cold start, then control: the codes change


def test_a_sample_without_a_prediction_logs_nan_predictions():
    slave = build_case("adaptive", "controller", {"preset": "tuned"}, CONTEXT)
    inputs = list(slave.index("reference_command", "direction", "move_index", "event_index", "accelerometer"))
    predicted = [slave.index(f"y_pred_{i}") for i in (1, TUNED.prediction_horizon)]
    slave.setup(0, 10 * STEP_NS)
    slave.start()
    rows = []
    for k in range(10):
        y = np.nan if k == 6 else 0.01 * k  # a bad sample: no update, no prediction
        slave.set_real(inputs, np.array([0.0, 0.0, 0.0, 0.0, y]))
        slave.get_real([slave.index("velocity_command")])
        rows.append(slave.get_real(predicted).copy())
        slave.do_step(k * STEP_NS, STEP_NS)
    rows = np.array(rows)
    assert np.isnan(rows[6]).all() and np.isfinite(rows[5]).all() and np.isfinite(rows[7]).all()


@pytest.mark.parametrize("events, code", [((), 0), (("variance_change",), 1), (("mean_shift_up",), 2),
                                          (("mean_shift_down", "variance_change"), 5)])
def test_the_alarm_code_says_which_detectors_fired(events, code):
    import dataclasses

    slave = build_case("adaptive", "controller", {"preset": "paper"}, CONTEXT)
    _drive(slave, 5)
    slave.controller.last_record = dataclasses.replace(slave.controller.last_record, detector_events=events)
    slave._write_record()
    assert slave.values[slave.index("detector_alarm")] == code


def test_at_a_cusum_alarm_the_logged_sum_is_the_one_that_fired():
    # the CUSUM restarts at its alarm; the adapter reports the sum that crossed h
    from cmmvib.controller.identifier_adapter import make_identifier
    from cmmvib.controller.settings import PAPER

    identifier = make_identifier(PAPER)
    rng = np.random.default_rng(5)
    y = 0.4 + 0.01 * rng.normal(size=900)
    y[300:] += 0.05 * rng.normal(size=600)
    y[600:] += 1.0
    fired = []
    for value in y:
        step = identifier.update(0.0, value)
        for event in step.events:
            side = {"mean_shift_up": ("cusum_high", "high"), "mean_shift_down": ("cusum_low", "low")}.get(event.name)
            if side is not None:
                fired.append((step.statistics[side[0]], event.statistic, getattr(identifier.identifier.cusum, side[1])))
    assert fired
    for logged, statistic, after in fired:
        assert logged == statistic > PAPER.cusum_threshold and after == 0.0


def test_an_unconnected_arm_extension_is_not_known_and_a_connected_one_picks_the_bin():
    # Unconnected, the input is nan ("not known"): one memory, model_position nan, and the
    # command can be read twice at a sample (nan != nan must not look like a new input).
    slave = build_case("adaptive", "controller", {"preset": "tuned"}, CONTEXT)
    frames = []
    _drive(slave, 40, read_twice=True, local_names=("model_position", "arm_extension"),
           frames=frames)
    assert np.all(np.isnan(np.array(frames)))
    slave = build_case("adaptive", "controller", {"preset": "tuned"}, CONTEXT)
    frames = []
    _drive(slave, 40, read_twice=True, local_names=("model_position", "arm_extension"),
           frames=frames, arm_extension=lambda k: 1.0 if k < 20 else 0.26)
    position, extension = np.array(frames).T
    np.testing.assert_array_equal(extension, [1.0] * 20 + [0.26] * 20)
    np.testing.assert_allclose(position[:20], 1.0)    # logged with the sample's command
    np.testing.assert_allclose(position[20:], 0.3)    # 0.26 is in the bin of 0.3


def test_zv_slave_shapes_the_reference():
    slave = build_case("zv", "controller", {"frequency_hz": 17.0, "damping_ratio": 0.015}, CONTEXT)
    _, commands = _drive(slave, 40)
    shaper = ShaperFilter(zv_shaper(17.0, 0.015), STEP_NS * 1e-9)
    np.testing.assert_allclose(commands, [shaper.step(2.0) for _ in range(40)], rtol=1e-12)


def test_fixed_model_slave_runs_and_stays_finite():
    w = 2 * np.pi * 17 / 400
    r = np.exp(-0.015 * w)
    slave = build_case("fixed_model", "controller",
                       {"a": [2 * r * np.cos(w), -r * r], "b": [0.05, -0.04], "preset": "tuned"},
                       CONTEXT)
    _, commands = _drive(slave, 200)
    assert np.all(np.isfinite(commands)) and np.max(np.abs(commands)) <= 10.0
    assert np.any(commands != 2.0)


@pytest.mark.parametrize("type_name, parameters, message", [
    ("adaptive", {"horizon": 4}, "unknown controller parameter 'horizon'; known parameters: preset"),
    ("adaptive", {"preset": "fast"}, "known presets: paper, tuned"),
    ("adaptive", {"sample_rate_hz": 1000.0}, "set by the run"),
    ("adaptive", {"use_cusum": 1}, "must be true or false"),
    ("adaptive", {"prediction_horizon": 4.5}, "must be an integer"),
    ("fixed_model", {"a": [0.5]}, "missing b"),
    ("fixed_model", {"a": [0.5], "b": [0.1], "noise_mean_v": float("nan")},
     "'noise_mean_v' must be a finite number"),  # (was taken: every sample a fallback)
    ("fixed_model", {"a": [0.5], "b": [0.1], "noise_mean_v": "0.1"}, "'noise_mean_v' must be a"),
    ("fixed_model", {"a": ["x"], "b": [0.1]}, "'a' must be a list of numbers"),
    ("fixed_model", {"a": [0.5], "b": 0.1}, "'b' must be a list of numbers"),
    # (an integer too large for a float, a 400-digit YAML literal: OverflowError, no key)
    ("fixed_model", {"a": [10**400], "b": [0.1]}, "'a' must be a list of numbers .*finite"),
    ("fixed_model", {"a": [0.5], "b": [-10**400]}, "'b' must be a list of numbers .*finite"),
    ("zv", {"frequency_hz": 17.0}, "missing: damping_ratio"),
    ("zvd", {"frequency_hz": 17.0, "damping_ratio": 0.01, "order": 2}, "unknown: order"),
    # (ctrl-fuzz review: 'x' gave "could not convert string to float", naming no key; '17' and
    # true were taken as numbers; 1e-300 Hz "Maximum allowed dimension exceeded")
    ("zv", {"frequency_hz": "x", "damping_ratio": 0.01}, "'zv': 'frequency_hz' must be a finite number"),
    ("zv", {"frequency_hz": "17", "damping_ratio": 0.01}, "'frequency_hz' must be a finite number"),
    ("zvd", {"frequency_hz": 17.0, "damping_ratio": True}, "'damping_ratio' must be a finite number"),
    ("zv", {"frequency_hz": float("inf"), "damping_ratio": 0.01}, "'frequency_hz' must be a finite"),
    ("zv", {"frequency_hz": 1e-300, "damping_ratio": 0.01}, "delays a move by 5e\\+299 s, more than"),
    # (the delay of a damping ratio next to 1 named only 'frequency_hz', 10 Hz, as its cause)
    ("zv", {"frequency_hz": 10.0, "damping_ratio": 0.9999999999999999},
     "'frequency_hz' 10 Hz with 'damping_ratio' 0.9999999999999999 delays a move by 3.36e\\+06 s"),
    ("zvd", {"frequency_hz": 300.0, "damping_ratio": 0.01}, "above the controller's Nyquist frequency, 200 Hz"),
])
def test_bad_case_parameters_say_what_is_wrong(type_name, parameters, message):
    with pytest.raises((ValueError, TypeError), match=message):
        build_case(type_name, "controller", parameters, CONTEXT)
