"""Supervisory rules of the adaptive controller, driven by a scripted identifier."""

import dataclasses
import math

import numpy as np
import pytest

from cmmvib.controller.adaptive import FALLBACK_REASONS, AdaptiveController, FixedModelController
from cmmvib.controller.identifier_adapter import DetectorEvent, IdentifierStep
from cmmvib.controller.settings import PAPER, TUNED, ControllerSettings, preset

# Paper: one 17 Hz mode, 1.5 % damping, at 400 Hz (ARX(2, 1)).
_W = 2 * np.pi * 17 / 400
_R = np.exp(-0.015 * _W)
MODE_A = np.array([2 * _R * np.cos(_W), -_R * _R])
MODE_B = np.array([0.05, -0.04])


class ScriptedIdentifier:
    """Returns a fixed model; raises the detector events scheduled per sample."""

    def __init__(self, a, b, events_at=(), noise_mean=0.0):
        self.a, self.b = np.asarray(a, float), np.asarray(b, float)
        self.events_at = set(events_at)
        self.noise_mean = noise_mean
        self.sample = 0
        self.inputs = []
        self.adapted = []

    def update(self, u_previous, y, adapt=True):
        self.inputs.append(u_previous)
        self.adapted.append(adapt)
        events = ((DetectorEvent("variance_change", 5.0, 2.73),)
                  if self.sample in self.events_at else ())
        self.sample += 1
        return IdentifierStep(self.a.size, self.a.copy(), self.b.copy(), 0.0, self.noise_mean,
                              True, events, {"variance_ratio": 1.0})

    def reset(self):
        self.sample = 0

    def reset_covariance(self):
        pass

    def save_models(self):
        return self.a.copy(), self.b.copy()

    def restore_models(self, saved):
        self.a, self.b = saved[0].copy(), saved[1].copy()


def _settings(**changes):
    base = dict(min_samples_after_cold_start=10, transient_samples=5)
    base.update(changes)
    return dataclasses.replace(PAPER, **base)


def _run(controller, samples, reference=1.0, direction=1.0, rng=None, arm_extension=None):
    rng = np.random.default_rng(0) if rng is None else rng
    records = []
    for _ in range(samples):
        controller.step(0.1 * rng.normal(), reference, direction, arm_extension)
        records.append(controller.last_record)
    return records


def test_paper_preset_holds_the_papers_parameters():
    assert (PAPER.initial_order, PAPER.max_order, PAPER.forgetting_factor) == (2, 8, 0.99)
    assert (PAPER.order_window, PAPER.order_confidence, PAPER.order_change_count) == (120, 0.99, 3)
    assert (PAPER.prediction_horizon, PAPER.control_weight) == (4, 0.05)
    assert (PAPER.detector_window_before, PAPER.detector_window_after) == (50, 50)
    assert (PAPER.detector_f_threshold, PAPER.cusum_shift, PAPER.smoothing_coefficient) == (2.73, 0.1, 0.95)
    assert PAPER.sample_rate_hz == 400.0
    assert preset("paper") is PAPER and preset("tuned") is TUNED
    with pytest.raises(ValueError, match="known presets: paper, tuned"):
        preset("fast")


@pytest.mark.parametrize("field, value", [("control_weight", 0.0), ("forgetting_factor", 1.5),
                                          ("initial_order", 9), ("reference_smoothing", "never"),
                                          ("prediction_horizon", 0)])
def test_invalid_settings_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        ControllerSettings(**{field: value})


def test_cold_start_falls_back_to_the_reference():
    controller = AdaptiveController(_settings(min_samples_after_cold_start=10),
                                    ScriptedIdentifier(MODE_A, MODE_B))
    records = _run(controller, 20, reference=2.0)
    assert [r.fallback_reason for r in records[:10]] == ["cold_start"] * 10
    assert all(r.command_v == 2.0 for r in records[:10])
    assert all(r.fallback_reason == "" for r in records[10:])
    assert any(r.command_v != 2.0 for r in records[10:])
    assert set(r.fallback_reason for r in records) <= set(FALLBACK_REASONS)


def test_identification_sees_the_total_command():
    identifier = ScriptedIdentifier(MODE_A, MODE_B)
    controller = AdaptiveController(_settings(), identifier)
    records = _run(controller, 30)
    # u(t-1) passed at sample k is the command sent at sample k-1.
    assert identifier.inputs[1:] == [r.command_v for r in records[:-1]]


def test_unstable_model_is_never_used():
    a = np.array([1.02])  # pole at z = 1.02
    controller = AdaptiveController(_settings(), ScriptedIdentifier(a, [0.5]))
    records = _run(controller, 40)
    assert all(r.fallback_reason == "model_unstable" for r in records[10:])
    assert all(r.command_v == 1.0 for r in records)
    assert all(r.model_stable is False for r in records[10:])


def test_a_slightly_unstable_mode_is_projected_and_controlled():
    # The paper's 17 Hz mode estimated just outside the unit circle (|z| = 1.002): with the
    # projection the model in use has the same angle on the projection radius, the law
    # controls and the record says so; a pole beyond the limit still gives the fallback.
    angle = 2 * np.pi * 17 / 400
    a = np.array([2 * 1.002 * np.cos(angle), -1.002 ** 2])
    settings = _settings(pole_projection_radius=0.998)
    records = _run(AdaptiveController(settings, ScriptedIdentifier(a, MODE_B)), 40)
    assert all(r.fallback_reason == "" and r.model_projected for r in records[10:])
    assert all(r.model_stable is True for r in records[10:])
    poles = np.roots(np.concatenate(([1.0], -records[-1].a)))
    np.testing.assert_allclose(np.abs(poles), 0.998, rtol=1e-12)
    np.testing.assert_allclose(np.sort(np.abs(np.angle(poles))), [angle, angle], rtol=1e-12)
    assert any(r.command_v != 1.0 for r in records[10:])
    plain = _run(AdaptiveController(_settings(), ScriptedIdentifier(a, MODE_B)), 40)
    assert all(r.fallback_reason == "model_unstable" and not r.model_projected for r in plain[10:])
    beyond = _run(AdaptiveController(settings, ScriptedIdentifier([1.06], [0.5])), 40)
    assert all(r.fallback_reason == "model_unstable" and not r.model_projected for r in beyond[10:])


@pytest.mark.parametrize("changes, field", [
    ({"pole_projection_radius": 1.0}, "pole_projection_radius"),
    ({"pole_projection_radius": -0.5}, "pole_projection_radius"),
    ({"pole_projection_radius": 0.99, "max_spectral_radius": 0.98}, "pole_projection_radius"),
    ({"pole_projection_radius": "0.998"}, "pole_projection_radius"),
    ({"pole_projection_radius": float("nan")}, "pole_projection_radius"),
    ({"pole_projection_limit": 1.0}, "pole_projection_limit"),
    ({"pole_projection_limit": float("nan")}, "pole_projection_limit")])
def test_invalid_pole_projection_names_the_field(changes, field):
    with pytest.raises(ValueError, match=field):
        ControllerSettings(**changes)


def test_closed_loop_instability_is_caught_and_would_diverge_otherwise():
    # A non-minimum-phase model (zero at z = -2) and a one-step horizon with a tiny
    # weight: the law cancels the zero, so the predicted closed loop is unstable.
    a, b = np.array([0.5, 0.0]), np.array([1.0, 2.0])
    aggressive = dict(prediction_horizon=1, control_weight=1e-6, washout_corner_hz=0.0,
                      max_correction_v=1e6)
    guarded = AdaptiveController(_settings(**aggressive), ScriptedIdentifier(a, b))
    records = _run(guarded, 60, reference=0.0)
    assert all(r.fallback_reason == "closed_loop_unstable" for r in records[10:])
    assert all(r.closed_loop_spectral_radius >= 1.0 for r in records[10:])
    # Independent evidence: the same law without the fallback runs into the D/A limit.
    unguarded = AdaptiveController(_settings(use_fallback=False, **aggressive),
                                   ScriptedIdentifier(a, b))
    records = _run(unguarded, 60, reference=0.0)
    assert max(abs(r.command_v) for r in records) == PAPER.dac_limit_v


class _Spy:
    def __init__(self, kalman):
        self.calls = 0
        self._reset = kalman.reset_covariance
        kalman.reset_covariance = self

    def __call__(self, *args):
        self.calls += 1
        self._reset(*args)


@pytest.mark.parametrize("use_direction_change", [True, False])
def test_direction_change_resets_the_kalman_covariance(use_direction_change):
    controller = AdaptiveController(_settings(use_direction_change=use_direction_change),
                                    ScriptedIdentifier(MODE_A, MODE_B))
    spy = _Spy(controller.core.kalman)
    _run(controller, 30, direction=1.0)
    _run(controller, 10, reference=0.0, direction=0.0)  # idle: no change
    assert spy.calls == 0
    records = _run(controller, 20, reference=-1.0, direction=-1.0)
    assert records[0].direction_change
    assert spy.calls == (1 if use_direction_change else 0)
    assert records[0].covariance_reset == use_direction_change
    expected = ["transient"] * 5 if use_direction_change else [""] * 5
    assert [r.fallback_reason for r in records[:5]] == expected
    assert records[5].fallback_reason == ""


@pytest.mark.parametrize("size", [2.0, 0.5, 1e300])
def test_a_direction_counts_by_its_sign(size):
    """The direction is documented +1, -1 (0 idle), and a reversal is +1 <-> -1. Given as
    `size` and 1 in turn (the same direction), every change was taken as a reversal
    (a covariance reset and a transient each time) and, with model_memory, each value kept
    models of its own. Now the commands and records are those of the directions' signs:
    one reversal, at the sign change."""
    def run(directions):
        controller = AdaptiveController(_settings(model_memory=True),
                                        ScriptedIdentifier(MODE_A, MODE_B))
        rng = np.random.default_rng(4)
        commands, changes = [], []
        for direction in directions:
            reference = 0.0 if direction == 0.0 else math.copysign(1.0, direction)
            commands.append(controller.step(0.1 * rng.normal(), reference, direction))
            changes.append(controller.last_record.direction_change)
        return commands, changes

    given = [1.0] * 30 + [size, 1.0] * 20 + [0.0] * 10 + [-size, -1.0] * 20
    commands, changes = run(given)
    expected, expected_changes = run([float(np.sign(d)) for d in given])
    assert changes == expected_changes and sum(changes) == 1 and changes[80]
    assert commands == expected


def test_detector_event_starts_a_transient_with_reference_smoothing():
    a_s = 0.6
    controller = AdaptiveController(_settings(smoothing_coefficient=a_s, transient_samples=6),
                                    ScriptedIdentifier(MODE_A, MODE_B, events_at={40}))
    spy = _Spy(controller.core.kalman)
    records = _run(controller, 40, reference=0.0)
    records += _run(controller, 20, reference=3.0)
    assert spy.calls == 1 and records[40].covariance_reset
    assert records[40].detector_events == ("variance_change",)
    # Eq. 15 over the transient, computed here: u_s(k) = u_s(k-1) + a_s (u_ref - u_s(k-1)).
    smoothed, expected = 0.0, []
    for _ in range(6):
        smoothed += a_s * (3.0 - smoothed)
        expected.append(smoothed)
    np.testing.assert_allclose([r.smoothed_reference_v for r in records[40:46]], expected, rtol=1e-12)
    assert all(r.fallback_reason == "transient" for r in records[40:46])
    # During the transient no new control: the command is u_s plus the washout's decay.
    assert all(r.law_output_v == 0.0 for r in records[40:46])
    assert records[46].smoothed_reference_v == 3.0 and records[46].fallback_reason == ""


def test_switched_off_rules_do_nothing():
    settings = _settings().without_supervision()
    controller = AdaptiveController(settings, ScriptedIdentifier(MODE_A, MODE_B, events_at={5}))
    spy = _Spy(controller.core.kalman)
    records = _run(controller, 10, direction=1.0) + _run(controller, 10, direction=-1.0)
    assert spy.calls == 0
    assert all(r.fallback_reason == "" and not r.in_transient for r in records)
    assert all(r.smoothed_reference_v == 1.0 for r in records)  # no eq. 15 smoothing


@pytest.mark.parametrize("switch", ["use_covariance_reset", "use_transient_supervision"])
def test_each_rule_of_an_abrupt_change_switches_off_alone(switch):
    # one rule off, the others on: only that rule's action is missing at the reversal
    controller = AdaptiveController(_settings(**{switch: False}), ScriptedIdentifier(MODE_A, MODE_B))
    spy = _Spy(controller.core.kalman)
    _run(controller, 30, direction=1.0)
    records = _run(controller, 20, reference=-1.0, direction=-1.0)
    assert records[0].abrupt_change
    assert spy.calls == (0 if switch == "use_covariance_reset" else 1)
    assert records[0].covariance_reset == (switch != "use_covariance_reset")
    transient = [r.in_transient for r in records[:5]]
    assert transient == ([False] * 5 if switch == "use_transient_supervision" else [True] * 5)


def test_reference_smoothing_always_smooths_every_step_of_the_reference():
    a_s = 0.5
    controller = AdaptiveController(_settings(reference_smoothing="always", smoothing_coefficient=a_s),
                                    ScriptedIdentifier(MODE_A, MODE_B))
    records = _run(controller, 30, reference=0.0) + _run(controller, 6, reference=2.0)
    smoothed, expected = 0.0, []
    for _ in range(6):
        smoothed += a_s * (2.0 - smoothed)
        expected.append(smoothed)
    np.testing.assert_allclose([r.smoothed_reference_v for r in records[30:]], expected, rtol=1e-12)
    assert not any(r.in_transient for r in records)  # no transient: the smoothing is always on


def _identifier_run(**changes):
    """The real identifier (make_identifier) on noise whose variance steps up at sample 300
    and whose mean shifts at sample 600, the input at rest: the events and noise means."""
    from cmmvib.controller.identifier_adapter import make_identifier

    settings = dataclasses.replace(PAPER, **changes)
    identifier = make_identifier(settings)
    rng = np.random.default_rng(5)
    y = 0.4 + 0.01 * rng.normal(size=900)
    y[300:] += 0.05 * rng.normal(size=600)  # variance x 26
    y[600:] += 1.0  # mean shift
    steps = [identifier.update(0.0, value) for value in y]
    kinds = [{e.name for e in step.events} for step in steps]
    return kinds, np.array([step.noise_mean for step in steps]), identifier


@pytest.mark.parametrize("switch, kinds", [("use_variance_test", {"variance_change"}),
                                           ("use_cusum", {"mean_shift_up", "mean_shift_down"})])
def test_each_detector_switches_off_alone(switch, kinds):
    on, _, _ = _identifier_run()
    off, _, _ = _identifier_run(**{switch: False})
    assert any(k & kinds for k in on), "the detector fires on this signal"
    assert not any(k & kinds for k in off)
    other = ({"mean_shift_up", "mean_shift_down"} if switch == "use_variance_test"
             else {"variance_change"})
    assert [k & other for k in off] == [k & other for k in on]  # the other detector is untouched


def test_noise_mean_supervision_switches_off():
    _, on, _ = _identifier_run()
    _, off, _ = _identifier_run(use_noise_mean=False)
    assert on[290] == pytest.approx(0.4, abs=0.01)  # eq. 11 follows the sensor offset
    assert np.all(off == 0.0)


@pytest.mark.parametrize("switch", ["use_order_rule", "use_identifiability", "use_noise_mean"])
def test_the_identifier_is_built_with_each_switch(switch):
    from cmmvib.controller.identifier_adapter import identifier_settings, make_identifier

    settings = dataclasses.replace(PAPER, **{switch: False})
    built = make_identifier(settings).identifier.settings
    assert built == identifier_settings(settings) != identifier_settings(PAPER)
    field = {"use_order_rule": "order_confirmations", "use_identifiability": "covariance_limit",
             "use_noise_mean": "remove_mean"}[switch]
    assert getattr(built, field) == {"use_order_rule": 1, "use_identifiability": 1e300,
                                     "use_noise_mean": False}[switch]


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_never_nan_or_inf_and_always_within_the_dac_range(bad):
    # Large measurements on a model with a useful input gain push the law to large commands.
    controller = AdaptiveController(_settings(max_correction_v=100.0),
                                    ScriptedIdentifier(MODE_A, MODE_B))
    rng = np.random.default_rng(1)
    commands = []
    for k in range(200):
        y = bad if k % 7 == 3 else 50.0 * rng.normal()
        commands.append(controller.step(y, 9.5 if k % 40 < 20 else -9.5, 1.0))
        if k % 7 == 3:
            assert controller.last_record.fallback_reason == "measurement_not_finite"
    commands = np.array(commands)
    assert np.all(np.isfinite(commands))
    assert np.max(np.abs(commands)) == PAPER.dac_limit_v
    assert controller.step(0.0, math.nan, math.nan) == controller.last_record.command_v
    assert math.isfinite(controller.last_record.command_v)


def test_fixed_model_controller_refuses_an_unstable_model_and_bad_samples():
    fixed = FixedModelController([1.05], [1.0], PAPER)
    assert fixed.step(0.3, 1.0) == 1.0
    assert fixed.last_record.fallback_reason == "model_unstable"
    assert fixed.step(0.2, 1.0) == 1.0 and fixed.last_record.fallback_reason == "model_unstable"
    good = FixedModelController(MODE_A, MODE_B, PAPER)
    assert math.isfinite(good.step(math.nan, 1.0))
    assert good.last_record.fallback_reason == "measurement_not_finite"
    good.step(0.5, 1.0)
    assert good.last_record.fallback_reason == "" and good.last_record.command_v != 1.0


def test_dead_zone_stops_adaptation_and_control_on_noise_and_counts_only_informative_samples():
    settings = _settings(excitation_ratio=4.0, excitation_window=20, control_when_quiet=False,
                         min_samples_after_cold_start=30, transient_samples=0)
    identifier = ScriptedIdentifier(MODE_A, MODE_B)
    controller = AdaptiveController(settings, identifier)
    rng = np.random.default_rng(5)
    records = []
    for _ in range(400):  # noise only, reference constant: nothing to learn
        controller.step(0.005 * rng.normal(), 0.0, 0.0)
        records.append(controller.last_record)
    assert np.mean(identifier.adapted[20:]) < 0.01
    assert {r.fallback_reason for r in records[200:]} <= {"quiet", "cold_start"}
    assert all(r.correction_v == 0.0 for r in records)
    # A vibration burst: adaptation, and control once 30 informative samples were seen.
    for k in range(200):
        controller.step(0.5 * np.sin(2 * np.pi * 17 * k / 400), 0.0, 0.0)
        records.append(controller.last_record)
    burst = records[400:]
    assert all(r.excited for r in burst[5:])
    first_control = next(i for i, r in enumerate(burst) if r.fallback_reason == "")
    informative_before = sum(identifier.adapted[:400 + first_control + 1])  # this one included
    assert informative_before == settings.min_samples_after_cold_start


def test_the_law_fades_out_when_the_adaptation_window_ends():
    # Adaptation and control only in the 40 samples after a reference step (the tuned
    # preset's rule); with quiet_fade_samples N the law's output is scaled by N/(N+1),
    # (N-1)/(N+1), ..., 1/(N+1) over the next N samples, then the fallback 'quiet' holds.
    fade = 10
    base = _settings(excitation_hold_samples=40, control_when_quiet=False,
                     transient_samples=0, min_samples_after_cold_start=5)
    variants = {"fade": dataclasses.replace(base, quiet_fade_samples=fade), "cut": base,
                "always": dataclasses.replace(base, control_when_quiet=True)}
    records = {}
    for name, settings in variants.items():
        controller = AdaptiveController(settings, ScriptedIdentifier(MODE_A, MODE_B))
        rng = np.random.default_rng(3)
        records[name] = []
        for k in range(120):  # a step of the reference at sample 0, then a ringing output
            y = 0.4 * np.sin(2 * np.pi * 17 * k / 400) * np.exp(-k / 200) + 0.01 * rng.normal()
            controller.step(y, 1.0, 1.0)
            records[name].append(controller.last_record)
    end = next(k for k, r in enumerate(records["fade"]) if not r.excited)
    assert end == 40
    for k in range(end):  # the same loop until the window ends
        assert records["fade"][k].law_output_v == records["always"][k].law_output_v
    # The first faded sample: the same state, the law's output scaled by N/(N+1).
    assert records["always"][end].law_output_v != 0.0
    assert records["fade"][end].law_output_v == pytest.approx(
        fade / (fade + 1) * records["always"][end].law_output_v, rel=1e-12)
    assert [r.fallback_reason for r in records["fade"][end:end + fade]] == [""] * fade
    assert all(r.fallback_reason == "quiet" and r.law_output_v == 0.0
               for r in records["fade"][end + fade:])
    assert records["cut"][end].fallback_reason == "quiet" and records["cut"][end].law_output_v == 0.0
    # Cut at once, the correction steps by the law's last output; faded, it does not.
    def largest_step(name):
        sent = [r.correction_v for r in records[name][end - 1:]]
        return max(abs(b - a) for a, b in zip(sent[:-1], sent[1:]))
    assert largest_step("fade") < 0.5 * largest_step("cut")


def test_the_fade_is_a_linear_ramp_that_a_bad_sample_does_not_restart():
    # The law stubbed to always ask for 1 V: what reaches the washout is the fade itself.
    fade = 4
    settings = _settings(excitation_hold_samples=10, control_when_quiet=False,
                         quiet_fade_samples=fade, transient_samples=0,
                         min_samples_after_cold_start=1)
    controller = AdaptiveController(settings, ScriptedIdentifier(MODE_A, MODE_B))
    controller.core.compute = lambda *args, **kwargs: (1.0, lambda v: np.zeros(0), True, 0.5, "")
    outputs, reasons = [], []

    def run(references, samples=None):
        for k, reference in enumerate(references):
            controller.step(math.nan if k == samples else 0.001, reference, 1.0)
            outputs.append(controller.last_record.law_output_v)
            reasons.append(controller.last_record.fallback_reason)

    run([1.0] * 30, samples=20)                    # a step, its window, the fade; a NaN at 20
    assert outputs[:10] == [1.0] * 10                              # the window (10 samples)
    assert outputs[10:10 + fade] == [(fade - i) / (fade + 1) for i in range(fade)]
    assert outputs[10 + fade:] == [0.0] * (20 - fade)              # quiet, the NaN included
    assert reasons[10 + fade:20] == ["quiet"] * (10 - fade)
    assert reasons[20] == "measurement_not_finite" and reasons[21:] == ["quiet"] * 9
    run([-1.0] * 12)                                               # the next event
    assert outputs[30:40] == [1.0] * 10 and outputs[40] == fade / (fade + 1)


def test_with_quiet_control_ratio_a_vibration_in_the_dwell_brings_the_law_back():
    # The law stubbed at 1 V; outside its window it comes back while the output's
    # short-time RMS exceeds 3 times the noise floor, without adapting the models, and
    # fades out again once the vibration has died down.
    settings = _settings(excitation_hold_samples=10, control_when_quiet=False,
                         quiet_fade_samples=4, quiet_control_ratio=3.0, transient_samples=0,
                         min_samples_after_cold_start=1)

    def run(settings):
        """Law outputs and adaptation flags: a step, then noise, a 17 Hz burst at 60-90."""
        identifier = ScriptedIdentifier(MODE_A, MODE_B)
        controller = AdaptiveController(settings, identifier)
        controller.core.compute = lambda *args, **kwargs: (1.0, lambda v: np.zeros(0), True,
                                                           0.5, "")
        rng = np.random.default_rng(2)
        outputs = []
        for k in range(200):
            burst = 0.5 * np.sin(2 * np.pi * 17 * k / 400) if 60 <= k < 90 else 0.0
            controller.step(0.002 * rng.normal() + burst, 1.0, 1.0)
            outputs.append(controller.last_record.law_output_v)
        return outputs, identifier.adapted

    outputs, adapted = run(settings)
    assert outputs[20:60] == [0.0] * 40                      # quiet after the window and fade
    assert max(outputs[61:90]) == 1.0 and not any(adapted[60:200])  # back, models kept
    assert outputs[-1] == 0.0                                 # and gone once it died down
    outputs, _ = run(dataclasses.replace(settings, quiet_control_ratio=0.0))
    assert outputs[14:] == [0.0] * 186                        # without it: never back


@pytest.mark.parametrize("field", ["excitation_ratio", "quiet_control_ratio"])
def test_a_ratio_too_large_to_square_is_a_rule_that_never_fires(field):
    """The settings accept any finite ratio > 1; squared with ** 2, one above 1.3e154 raised
    OverflowError (excitation_ratio when the controller was built, quiet_control_ratio at
    every sample of the dead zone). Now it is a threshold no output power exceeds: the run
    is that of a ratio of 1e100 (1e200 squared, which no power reaches either)."""
    base = _settings(excitation_hold_samples=10, control_when_quiet=False, transient_samples=0,
                     min_samples_after_cold_start=1,
                     **({"quiet_control_ratio": 3.0} if field == "excitation_ratio" else {}))

    def run(ratio):
        controller = AdaptiveController(dataclasses.replace(base, **{field: ratio}),
                                        ScriptedIdentifier(MODE_A, MODE_B))
        rng = np.random.default_rng(3)
        records = []
        for k in range(200):
            burst = 0.5 * np.sin(2 * np.pi * 17 * k / 400) if 60 <= k < 90 else 0.0
            controller.step(0.002 * rng.normal() + burst, 1.0 if k >= 5 else 0.0, 1.0)
            records.append(controller.last_record)
        return [(r.command_v, r.excited, r.fallback_reason) for r in records]

    huge = run(1e200)
    assert huge == run(1e100)
    assert [excited for _, excited, _ in huge[20:]] == [False] * 180  # (the burst included)
    assert all(math.isfinite(command) for command, _, _ in huge)


def test_model_memory_restores_the_model_of_each_direction():
    settings = _settings(model_memory=True, transient_samples=0)
    identifier = ScriptedIdentifier(MODE_A, MODE_B)
    controller = AdaptiveController(settings, identifier)
    _run(controller, 50, reference=1.0, direction=1.0)        # +X with model P
    _run(controller, 1, reference=-1.0, direction=-1.0)        # -X: nothing saved yet, P goes on
    np.testing.assert_allclose(identifier.a, MODE_A)
    identifier.a = MODE_A * 0.9                                # the identifier learns Q in -X
    _run(controller, 49, reference=-1.0, direction=-1.0)
    _run(controller, 1, reference=1.0, direction=1.0)          # back to +X: P again
    np.testing.assert_allclose(identifier.a, MODE_A)
    _run(controller, 1, reference=-1.0, direction=-1.0)        # and -X: Q again
    np.testing.assert_allclose(identifier.a, MODE_A * 0.9)
    identifier.a = MODE_A * 0.8                                # learnt during this -X move
    _run(controller, 20, reference=0.0, direction=0.0)         # a stop: the models go on
    np.testing.assert_allclose(identifier.a, MODE_A * 0.8)
    _run(controller, 1, reference=1.0, direction=1.0)          # a +X start: P
    np.testing.assert_allclose(identifier.a, MODE_A)
    _run(controller, 20, reference=0.0, direction=0.0)
    _run(controller, 1, reference=-1.0, direction=-1.0)        # a -X start: saved at its end
    np.testing.assert_allclose(identifier.a, MODE_A * 0.8)


def test_position_memory_keeps_the_models_of_each_arm_position():
    settings = _settings(model_memory=True, transient_samples=0, position_memory_step=0.1)
    identifier = ScriptedIdentifier(MODE_A, MODE_B)
    controller = AdaptiveController(settings, identifier)
    P, Q, R, S = MODE_A, MODE_A * 0.9, MODE_A * 0.8, MODE_A * 0.7
    _run(controller, 50, 1.0, 1.0, arm_extension=1.0)         # +X at extension 1: P
    _run(controller, 1, -1.0, -1.0, arm_extension=1.0)
    identifier.a = Q
    _run(controller, 49, -1.0, -1.0, arm_extension=1.0)       # -X at 1: Q
    records = _run(controller, 20, 0.0, 0.0, arm_extension=1.0)
    assert records[-1].model_position == pytest.approx(1.0)
    # The arm moves to 0 with the next move: nothing of extension 1 is restored there,
    # the identifier goes on from its models (without the bins +X would bring back P).
    records = _run(controller, 1, 1.0, 1.0, arm_extension=0.0)
    assert not records[-1].models_restored and records[-1].model_position == 0.0
    np.testing.assert_allclose(identifier.a, Q)
    identifier.a = R                                           # +X at 0: R
    _run(controller, 49, 1.0, 1.0, arm_extension=0.0)
    _run(controller, 1, -1.0, -1.0, arm_extension=0.0)         # -X at 0: nothing saved yet
    np.testing.assert_allclose(identifier.a, R)
    identifier.a = S                                           # -X at 0: S
    _run(controller, 49, -1.0, -1.0, arm_extension=0.04)       # the same bin (0.04 / 0.1 -> 0)
    # Back to extension 1 (0.96 is in its bin): its +X models, then its -X ones.
    records = _run(controller, 1, 1.0, 1.0, arm_extension=0.96)
    assert records[-1].models_restored and records[-1].model_position == pytest.approx(1.0)
    np.testing.assert_allclose(identifier.a, P)
    _run(controller, 1, -1.0, -1.0, arm_extension=1.0)
    np.testing.assert_allclose(identifier.a, Q)
    # And to 0 again: its own -X, then +X models.
    _run(controller, 1, -1.0, -1.0, arm_extension=0.0)
    np.testing.assert_allclose(identifier.a, S)
    _run(controller, 1, 1.0, 1.0, arm_extension=0.0)
    np.testing.assert_allclose(identifier.a, R)
    # An unknown extension (nan, None) keeps the bin in use.
    records = _run(controller, 1, 1.0, 1.0, arm_extension=float("nan"))
    assert records[-1].model_position == 0.0 and not records[-1].models_restored


@pytest.mark.parametrize("extension, step", [(1e308, 0.1), (-1e308, 0.1), (1.0, 5e-324)])
def test_an_arm_extension_whose_bin_overflows_is_not_known(extension, step):
    """An extension over the bin width that overflows (1e308 / 0.1, or 1 over the least
    positive step) has no bin: math.floor(inf) raised OverflowError and ended the run (the
    slave passes the motion program's input as it comes). It is taken as not known, as
    nan is: the bin in use stays, and the command is the one an unknown extension gives."""
    settings = _settings(model_memory=True, transient_samples=0, position_memory_step=step)

    def run(extensions):
        controller = AdaptiveController(settings, ScriptedIdentifier(MODE_A, MODE_B))
        commands = []
        for k, value in enumerate(extensions):
            commands.append(controller.step(0.01 * np.sin(k), 1.0, 1.0, value))
            assert math.isfinite(commands[-1])
        return commands, controller.last_record.model_position

    commands, position = run([0.0] * 20 + [extension] * 20)
    assert position == 0.0
    assert commands == run([0.0] * 20 + [math.nan] * 20)[0]


def test_position_memory_with_the_rest_scheduling_of_the_tuned_preset():
    # The tuned preset also keys the models at rest by the carriage's direction. A bin
    # change at rest restores the new bin's models of the carriage's direction; one in
    # mid-move saves the move's models in the old bin, and they come back with it.
    settings = _settings(model_memory=True, transient_samples=0, position_memory_step=0.1,
                         rest_direction_lag_s=0.005, rest_direction_switches=1)
    identifier = ScriptedIdentifier(MODE_A, MODE_B)
    controller = AdaptiveController(settings, identifier)
    P, Q, R = MODE_A, MODE_A * 0.9, MODE_A * 0.8
    _run(controller, 60, 1.0, 1.0, arm_extension=1.0)          # +X at 1: P
    records = _run(controller, 60, 0.0, 0.0, arm_extension=1.0)
    assert records[-1].carriage_direction == 1.0           # at rest, still +X's models
    _run(controller, 1, 1.0, 1.0, arm_extension=0.5)           # a +X move at 0.5
    identifier.a = Q
    _run(controller, 59, 1.0, 1.0, arm_extension=0.5)
    records = _run(controller, 60, 0.0, 0.0, arm_extension=0.5)
    assert records[-1].model_position == pytest.approx(0.5)
    identifier.a = R                                            # learnt at rest at 0.5
    records = _run(controller, 1, 0.0, 0.0, arm_extension=1.0)  # the arm moves at rest
    assert records[-1].models_restored and records[-1].model_position == pytest.approx(1.0)
    np.testing.assert_allclose(identifier.a, P)                 # 1's +X models
    records = _run(controller, 1, 0.0, 0.0, arm_extension=0.5)  # and back: 0.5's rest models
    np.testing.assert_allclose(identifier.a, R)
    # In mid-move: the +X move at 0.5 ends in bin 1, its models saved in bin 0.5.
    _run(controller, 1, 1.0, 1.0, arm_extension=0.5)           # 0.5's end-of-move models
    np.testing.assert_allclose(identifier.a, Q)
    identifier.a = Q * 0.9
    records = _run(controller, 1, 1.0, 1.0, arm_extension=1.0)
    np.testing.assert_allclose(identifier.a, P)
    records = _run(controller, 1, 1.0, 1.0, arm_extension=0.5)
    np.testing.assert_allclose(identifier.a, Q * 0.9)


def test_without_position_memory_the_arm_position_changes_nothing():
    def run(extensions):
        identifier = ScriptedIdentifier(MODE_A, MODE_B)
        controller = AdaptiveController(_settings(model_memory=True, transient_samples=0),
                                        identifier)
        out = []
        for k, extension in enumerate(extensions):
            if k == 60:
                identifier.a = MODE_A * 0.9
            direction = 1.0 if (k // 40) % 2 == 0 else -1.0
            out.append(controller.step(0.01 * np.sin(k), direction, direction, extension))
            assert math.isnan(controller.last_record.model_position)
        return out

    assert run([1.0] * 200) == run([1.0] * 100 + [0.0] * 100) == run([None] * 200)


def test_wrong_closed_loop_prediction_falls_back_and_recovers():
    settings = _settings(prediction_error_ratio=2.0, prediction_error_window=20,
                         transient_samples=0, min_samples_after_cold_start=0)
    identifier = ScriptedIdentifier(MODE_A, MODE_B)
    controller = AdaptiveController(settings, identifier)
    rng = np.random.default_rng(6)
    records = []
    for k in range(600):
        if k < 300:  # the measurement is what the model predicts: y = model output + small noise
            y = 0.0 if not records else records[-1].predicted_outputs[0] + 0.001 * rng.normal()
        else:        # the plant changed: a large oscillation the model does not predict
            y = 1.0 * np.sign(np.sin(2 * np.pi * 60 * k / 400))
        controller.step(y, 0.0, 1.0)
        records.append(controller.last_record)
    assert not any(r.fallback_reason == "prediction_unreliable" for r in records[:300])
    flagged = [r.fallback_reason == "prediction_unreliable" for r in records[300:]]
    assert any(flagged[:20])
    assert all(np.isfinite(r.command_v) for r in records)
    assert all(r.law_output_v == 0.0 for r, f in zip(records[300:], flagged) if f)


@pytest.mark.parametrize("amplitude_v, fires", [(0.005, False), (0.5, True)])
def test_prediction_errors_at_the_sensor_noise_level_do_not_fall_back(amplitude_v, fires):
    # At rest the output is sensor noise, which no model predicts: the error power is then
    # several times the output's (here 8x, an alternating sign against a 17 Hz mode), yet it
    # says nothing about the model. The error power is compared with the larger of the
    # output's and the noise the Kalman filter assumes (measurement_noise, 4e-4 V^2): at
    # 5 mV (2.5e-5 V^2) the pattern is not counted, at 0.5 V it is.
    settings = _settings(prediction_error_ratio=2.0, prediction_error_window=20,
                         measurement_noise=4e-4, transient_samples=0,
                         min_samples_after_cold_start=0)
    controller = AdaptiveController(settings, ScriptedIdentifier(MODE_A, MODE_B))
    reasons = []
    for k in range(200):
        controller.step(amplitude_v * (-1.0) ** k, 0.0, 1.0)
        reasons.append(controller.last_record.fallback_reason)
    assert controller.prediction_error_power > 4.0 * controller.output_power
    assert ("prediction_unreliable" in reasons[40:]) is fires


@pytest.mark.parametrize("field, value", [("excitation_ratio", 0.5), ("excitation_window", 0),
                                          ("prediction_error_ratio", -1.0),
                                          ("control_horizon", 5), ("travel_weight", -0.1),
                                          ("travel_weight", float("nan")),
                                          ("rest_direction_switches", -1),
                                          ("rest_direction_switches", 1.5),
                                          ("rest_direction_switches", True),
                                          ("rest_direction_switches", "1"),
                                          ("position_memory_step", -0.1),
                                          ("position_memory_step", float("inf"))])
def test_invalid_new_settings_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        ControllerSettings(**{field: value})


def test_carriage_direction_is_the_lagged_command_with_a_sticky_threshold():
    from scipy.signal import lfilter

    from cmmvib.controller.adaptive import CarriageDirection

    T, lag, threshold = 0.0025, 0.005, 0.02
    estimate = CarriageDirection(lag, threshold, T)
    rng = np.random.default_rng(4)
    commands = np.concatenate((np.full(40, -2.0), 0.1 * np.sin(np.arange(200) / 7.0),
                               0.01 * rng.normal(size=100)))
    directions = [estimate.update(u) for u in commands]
    gain = 1.0 - np.exp(-T / lag)
    lagged = lfilter([gain], [1.0, -(1.0 - gain)], commands)
    np.testing.assert_allclose(estimate.speed, lagged[-1], rtol=1e-12)
    expected, held = [], 0.0
    for s in lagged:
        held = 1.0 if s > threshold else -1.0 if s < -threshold else held
        expected.append(held)
    assert directions == expected
    assert {-1.0, 1.0} <= set(directions)                       # it did turn both ways
    assert CarriageDirection(0.0, threshold, T).update(5.0) == 0.0  # off


def test_rest_scheduling_keeps_a_model_per_carriage_direction_at_rest():
    # Scripted: the moves' and the rests' models are told apart by their values.
    settings = _settings(model_memory=True, rest_direction_lag_s=0.005, transient_samples=0)
    identifier = ScriptedIdentifier(MODE_A, MODE_B)
    controller = AdaptiveController(settings, identifier)
    schedule = controller._schedule_models
    move_plus, rest_plus, rest_minus, move_minus = (MODE_A * f for f in (0.9, 0.8, 0.7, 0.6))
    assert not schedule(1.0, 1.0)                 # a +X move starts: nothing saved yet
    identifier.a = move_plus.copy()
    assert not schedule(0.0, 1.0)                 # the stop, carriage still in +X: models go on
    np.testing.assert_allclose(identifier.a, move_plus)
    identifier.a = rest_plus.copy()               # learnt at rest
    assert not schedule(0.0, -1.0)                # carriage back in -X: no -X models yet
    identifier.a = rest_minus.copy()
    assert schedule(0.0, 1.0)                     # +X again: the +X rest's models
    np.testing.assert_allclose(identifier.a, rest_plus)
    assert schedule(0.0, -1.0)                    # and -X again: the -X rest's
    np.testing.assert_allclose(identifier.a, rest_minus)
    assert schedule(-1.0, -1.0)                   # a -X move, none before: the -X rest's
    np.testing.assert_allclose(identifier.a, rest_minus)
    identifier.a = move_minus.copy()
    schedule(0.0, -1.0)                           # its stop: models go on
    np.testing.assert_allclose(identifier.a, move_minus)
    assert schedule(0.0, 1.0)                     # at rest in +X: the +X rest's models
    np.testing.assert_allclose(identifier.a, rest_plus)
    assert schedule(1.0, 1.0)                     # a +X move: the end of the last +X move
    np.testing.assert_allclose(identifier.a, move_plus)
    schedule(0.0, 1.0)
    assert schedule(-1.0, 1.0)                    # a -X move: the end of the last -X move
    np.testing.assert_allclose(identifier.a, move_minus)


def test_a_rest_changes_its_models_at_most_rest_direction_switches_times():
    settings = _settings(model_memory=True, rest_direction_lag_s=0.005, transient_samples=0,
                         rest_direction_switches=1)
    identifier = ScriptedIdentifier(MODE_A, MODE_B)
    controller = AdaptiveController(settings, identifier)
    schedule = controller._schedule_models
    move_plus, rest_minus, move_minus = (MODE_A * f for f in (0.9, 0.8, 0.6))
    schedule(1.0, 1.0)
    identifier.a = move_plus.copy()
    schedule(0.0, 1.0)                            # the stop: not a turn
    assert controller.regime == 1.0 and controller.rest_switches == 0
    schedule(0.0, -1.0)                           # the servo's overshoot: the one turn
    assert controller.regime == -1.0 and controller.rest_switches == 1
    identifier.a = rest_minus.copy()
    for _ in range(3):                            # the correction turns it back and forth:
        assert not schedule(0.0, 1.0)             # latched, the models go on
        assert not schedule(0.0, -1.0)
    assert controller.regime == -1.0
    np.testing.assert_allclose(identifier.a, rest_minus)
    assert 1.0 in controller.saved_models and -1.0 not in controller.saved_models
    assert schedule(-1.0, -1.0)                   # a move resets the count ...
    identifier.a = move_minus.copy()
    schedule(0.0, -1.0)
    assert controller.rest_switches == 0
    assert schedule(0.0, 1.0)                     # ... and its rest may turn once again:
    np.testing.assert_allclose(identifier.a, move_plus)   # the +X models saved at the stop
    assert not schedule(0.0, -1.0)
    assert controller.regime == 1.0
    # A stop at which the carriage has turned already: that is the rest's one turn.
    schedule(1.0, 1.0)
    schedule(0.0, -1.0)
    assert controller.regime == -1.0 and controller.rest_switches == 1
    assert not schedule(0.0, 1.0) and controller.regime == -1.0


@pytest.mark.parametrize("limit", [2, 3])
def test_a_rest_may_turn_as_often_as_the_limit_says(limit):
    settings = _settings(model_memory=True, rest_direction_lag_s=0.005, transient_samples=0,
                         rest_direction_switches=limit)
    controller = AdaptiveController(settings, ScriptedIdentifier(MODE_A, MODE_B))
    schedule = controller._schedule_models
    schedule(0.0, 1.0)                            # before any move: not a turn
    assert controller.regime == 1.0 and controller.rest_switches == 0
    schedule(1.0, 1.0)
    schedule(0.0, 1.0)
    regimes = []
    for k in range(2 * limit + 2):
        schedule(0.0, -1.0 if k % 2 == 0 else 1.0)
        regimes.append(controller.regime)
    expected = [-1.0 if k % 2 == 0 else 1.0 for k in range(limit)]
    assert regimes == expected + [expected[-1]] * (len(regimes) - limit)


def test_without_rest_scheduling_the_carriage_is_not_estimated():
    controller = AdaptiveController(_settings(model_memory=True), ScriptedIdentifier(MODE_A, MODE_B))
    _run(controller, 30, reference=2.0, direction=1.0)
    assert controller.carriage.gain == 0.0 and controller.carriage.direction == 0.0


def test_the_order_in_use_is_the_f_tests_raised_to_the_floor():
    # The law uses max(F-test order, control_order_floor) (the paper's "robust boundary"
    # remark); the record keeps both. A second identifier fed the same samples gives the
    # F-test's own order.
    from cmmvib.controller.identifier_adapter import make_identifier
    from cmmvib.controller.mode_plant import ModePlant, ModePlantParameters

    settings = dataclasses.replace(TUNED, max_order=8, control_order_floor=5)
    controller = AdaptiveController(settings)
    plant = ModePlant(ModePlantParameters(noise_v=0.005, offset_v=0.02), seed=3)
    second = make_identifier(settings).identifier
    tested, used = [], []
    previous = 0.0
    for k in range(1600):
        y = plant.measure()
        reference = 2.0 if 200 <= k % 800 < 600 else 0.0
        command = controller.step(y, reference, 1.0 if k % 1600 < 800 else -1.0)
        plant.step(command)
        record = controller.last_record
        own = second.update(y, previous, record.excited).order
        previous = command
        assert record.tested_order == own
        assert record.order == max(own, settings.control_order_floor)
        np.testing.assert_array_equal(record.a, second.estimator.parameters(record.order)[0])
        tested.append(own)
        used.append(record.order)
    assert min(tested) < settings.control_order_floor <= max(used)  # the floor acted
    assert max(tested) > settings.control_order_floor  # and the F-test went above it


def test_without_an_identifier_the_tested_order_is_not_a_number():
    controller = FixedModelController(MODE_A, MODE_B, PAPER)
    controller.step(0.0, 1.0)
    assert math.isnan(controller.last_record.tested_order)


@pytest.mark.parametrize("absurd", [1e200, -1e3, 10.5])
def test_a_sample_beyond_the_ad_range_is_not_used(absurd):
    # one absurd sample (the Python API; the runner's A/D clips to its range) must not
    # enter eq. 11's mean or the models: the run goes on as if the sample were missing
    def run(bad):
        controller = AdaptiveController(_settings())
        rng = np.random.default_rng(3)
        records = []
        for k in range(1500):
            y = 0.05 + 0.02 * rng.normal()
            controller.step(bad if k == 700 else y, 1.0 if (k // 300) % 2 else 0.0, 1.0)
            records.append(controller.last_record)
        return records

    bad, missing = run(absurd), run(math.nan)
    assert bad[700].fallback_reason == "measurement_out_of_range"
    assert missing[700].fallback_reason == "measurement_not_finite"
    assert [r.command_v for r in bad] == [r.command_v for r in missing]
    assert abs(bad[-1].noise_mean - 0.05) < 0.02
    assert sum(r.fallback_reason == "" for r in bad[800:]) > 0  # control goes on


def test_the_ad_range_is_the_runs():
    from cmmvib.controller.cases import settings_from_parameters
    from cmmvib.cosim.cases import CaseContext

    settings = settings_from_parameters({"preset": "tuned"}, CaseContext(adc_range_v=5.0))
    assert settings.measurement_limit_v == 5.0
    with pytest.raises(ValueError, match="'measurement_limit_v' is set by the run"):
        settings_from_parameters({"measurement_limit_v": 20.0}, CaseContext())


def test_the_fixed_model_controller_does_not_use_a_sample_beyond_the_ad_range():
    controller = FixedModelController(MODE_A, MODE_B, _settings())
    controller.step(0.01, 1.0)
    state = controller.core.kalman.state.copy()
    controller.step(10.5, 1.0)
    assert controller.last_record.fallback_reason == "measurement_out_of_range"
    np.testing.assert_array_equal(controller.last_record.state, state)  # no measurement update


def _first_filtered_state(y_centred, order, settings):
    """x(0|0) of the filter's first measurement update, analytically: from x = 0 and
    P = P_s I the gain is ``P_s e_1 / (P_s + r)`` (C = e_1 in observer canonical form)."""
    state = np.zeros(order)
    state[0] = settings.covariance_reset / (settings.covariance_reset
                                            + settings.measurement_noise) * y_centred
    return state


def _offset_signal(samples, offset, seed=4):
    rng = np.random.default_rng(seed)
    k = np.arange(samples)
    return offset + 0.05 * np.sin(2 * np.pi * 17 * k / 400) + 0.005 * rng.normal(size=samples)


@pytest.mark.parametrize("use_noise_mean", [True, False])
def test_the_kalman_filter_sees_the_output_less_the_noise_mean(use_noise_mean):
    """With ``use_noise_mean`` the filter is given y - (the identifier's noise mean): its
    first update is the analytic ``P_s / (P_s + r) (y - m)`` on the first state, and a run
    with the output offset by m and the mean reported as m is the run without either (to
    rounding). Without it the mean is not removed, whatever the identifier reports. A
    ``y_centred = y`` that ignored the mean would give the filter the offset."""
    settings = _settings(use_noise_mean=use_noise_mean, prediction_error_ratio=2.0,
                         min_samples_after_cold_start=5, transient_samples=0)
    mean = 0.3

    def run(reported, offset):
        controller = AdaptiveController(settings, ScriptedIdentifier(MODE_A, MODE_B,
                                                                     noise_mean=reported))
        records = []
        for y in _offset_signal(200, offset):
            controller.step(y, 1.0, 1.0)
            records.append(controller.last_record)
        return records

    records = run(mean, mean)
    y0 = _offset_signal(1, mean)[0]
    removed = mean if use_noise_mean else 0.0
    np.testing.assert_allclose(records[0].state, _first_filtered_state(y0 - removed, 2, settings),
                               rtol=1e-12)
    same = run(0.0, mean - removed)  # nothing reported, the output as the filter should see it
    np.testing.assert_allclose([r.command_v for r in records], [r.command_v for r in same],
                               rtol=1e-9, atol=1e-12)
    assert np.ptp([r.command_v for r in records[10:]]) > 1e-3  # the law did act


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_the_fixed_model_controller_refuses_a_noise_mean_that_is_not_finite(bad):
    # taken, it made every state estimate nan and every sample command_not_finite
    with pytest.raises(ValueError, match="noise_mean_v must be a finite number"):
        FixedModelController(MODE_A, MODE_B, PAPER, noise_mean_v=bad)


def test_the_fixed_model_controller_removes_its_noise_mean():
    """FixedModelController(noise_mean_v=m) gives the filter y - m: its first state is the
    analytic ``P_s / (P_s + r) (y - m)``, and on an output offset by m it sends what the
    controller with m = 0 sends on the output without the offset. Ignoring `noise_mean_v`
    would leave the offset in the state estimate and the commands."""
    settings = _settings()
    mean = 0.3
    offset = FixedModelController(MODE_A, MODE_B, settings, noise_mean_v=mean)
    plain = FixedModelController(MODE_A, MODE_B, settings)
    y = _offset_signal(200, 0.0)
    sent = [offset.step(y[0] + mean, 1.0)]
    np.testing.assert_allclose(offset.last_record.state, _first_filtered_state(y[0], 2, settings),
                               rtol=1e-12)
    sent += [offset.step(value + mean, 1.0) for value in y[1:]]
    expected = [plain.step(value, 1.0) for value in y]
    np.testing.assert_allclose(sent, expected, rtol=1e-9, atol=1e-12)
    assert np.ptp(sent[10:]) > 1e-3


def test_the_law_output_is_limited_to_max_correction_v():
    """The core's v is the law's command (predictive_law on the washout-augmented system,
    built here in numpy) clipped to +-max_correction_v: states scaled so that the law asks
    for less than the limit, and for more on either side. Without the clamp the larger
    commands would pass."""
    from cmmvib.controller.adaptive import PredictiveCore
    from cmmvib.controller.predictive import predictive_law
    from cmmvib.controller.state_space import arx_to_state_space

    limit = 0.2
    settings = _settings(max_correction_v=limit)
    model = arx_to_state_space(MODE_A, MODE_B, settings.sample_time_s)
    core = PredictiveCore(settings, model.order)
    A, B, E, C = core.augmented(model)
    law = predictive_law(A, B, C, settings.prediction_horizon, settings.control_weight,
                         known_input_matrix=E)
    core.washout.state = 0.01
    asked, given = [], []
    for scale in (-40.0, -0.05, 0.0, 0.05, 40.0):
        core.kalman.state = scale * np.array([0.3, -0.1])
        state = np.append(core.kalman.state, core.washout.state)
        asked.append(law.command(state, law.known_response * 0.2))
        given.append(core.compute(model, 0.2, check_stability=False)[0])
    assert min(asked) < -limit and max(asked) > limit and min(np.abs(asked)) < limit
    np.testing.assert_allclose(given, np.clip(asked, -limit, limit), rtol=1e-9, atol=1e-12)


def test_a_model_order_change_keeps_the_leading_state_of_the_filter():
    """When the identifier's order changes, the filter keeps the common leading part of
    x(k|k-1) (in observer canonical form the output and its recent past) with P = P_s I;
    the record's x(k|k) is then the analytic update of ``[x_1, x_2, 0]`` with the gain
    ``P_s e_1 / (P_s + r)``. A reset to zero there (``reset`` for ``change_order``) would
    lose x_2 and start x_1 from 0."""
    settings = _settings(transient_samples=0)
    identifier = ScriptedIdentifier(MODE_A, MODE_B)
    controller = AdaptiveController(settings, identifier)
    _run(controller, 40)
    predicted = controller.core.kalman.state.copy()  # x(k|k-1), order 2
    assert np.all(np.abs(predicted) > 1e-3)
    poles = np.concatenate((np.roots(np.r_[1.0, -MODE_A]), [0.5]))
    identifier.a, identifier.b = -np.real(np.poly(poles))[1:], np.array([0.05, -0.04, 0.01])
    y = 0.2
    controller.step(y, 1.0, 1.0)
    record = controller.last_record
    assert record.order == 3
    kept = np.r_[predicted, 0.0]
    gain = settings.covariance_reset / (settings.covariance_reset + settings.measurement_noise)
    np.testing.assert_allclose(record.state, kept + gain * (y - kept[0]) * np.eye(3)[0],
                               rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("smoothing", ["always", "transient"])
def test_with_reference_smoothing_the_law_holds_the_smoothed_reference(smoothing):
    """A reference step behind a 30 ms ramp (12 samples: 2 (k + 1) / 12 V) through eq. 15
    (``always``): the law's known input is the smoothed value u_s, held over the horizon,
    not the ramp's known future (which is not what the smoothing will send); u_s is eq. 15
    of the ramp computed here. Without smoothing (``transient``, no transient here) the
    law is given the ramp's values. Keeping ``future`` under smoothing would give the law
    the ramp's values in both cases."""
    a_s = 0.5
    settings = _settings(reference_smoothing=smoothing, smoothing_coefficient=a_s,
                         reference_ramp_s=0.03, transient_samples=0)
    controller = AdaptiveController(settings, ScriptedIdentifier(MODE_A, MODE_B))
    given = []
    original = controller.core.compute

    def spy(model, reference_v, *args, **kwargs):
        given.append(reference_v)
        return original(model, reference_v, *args, **kwargs)

    controller.core.compute = spy
    records = _run(controller, 20, reference=0.0) + _run(controller, 30, reference=2.0)
    ramp = np.minimum(2.0 * np.arange(1, 31) / 12, 2.0)
    if smoothing == "always":
        smoothed, expected = 0.0, []
        for value in ramp:
            smoothed += a_s * (value - smoothed)
            expected.append(smoothed)
        np.testing.assert_allclose([r.smoothed_reference_v for r in records[20:]], expected,
                                   rtol=1e-12)
        assert all(np.ndim(value) == 0 for value in given)
        assert [float(value) for value in given] == [r.smoothed_reference_v for r in records]
    else:
        np.testing.assert_allclose([r.smoothed_reference_v for r in records[20:]], ramp,
                                   rtol=1e-12)
        futures = [value for value in given[20:] if np.ndim(value)]
        assert len(futures) == 12  # the ramp's values at each of its samples
        np.testing.assert_allclose(futures[0][:3], 2.0 * np.arange(1, 4) / 12, rtol=1e-12)


def test_the_dead_zone_sees_the_output_less_the_noise_mean():
    """The excitation detector is fed y(k) less the noise mean of the previous identifier
    step (0 before the first): on noise at a 0.5 V sensor offset, then a 0.1 V burst of
    the 17 Hz mode, the flags are those of an ExcitationDetector fed those values, the
    noise is not excited and the burst is. Fed the uncentred y, the offset's 0.25 V^2
    would be the noise floor and the burst (5e-3 V^2) would never count."""
    from cmmvib.ident.supervision import ExcitationDetector

    settings = _settings(excitation_ratio=4.0, excitation_window=20, control_when_quiet=False,
                         transient_samples=0)
    mean = 0.5
    controller = AdaptiveController(settings, ScriptedIdentifier(MODE_A, MODE_B, noise_mean=mean))
    rng = np.random.default_rng(7)
    k = np.arange(600)
    y = mean + 0.005 * rng.normal(size=k.size) + np.where(
        k >= 400, 0.1 * np.sin(2 * np.pi * 17 * k / 400), 0.0)
    excited = []
    for value in y:
        controller.step(value, 0.0, 0.0)
        excited.append(controller.last_record.excited)
    detector = ExcitationDetector(4.0, 20, settings.excitation_input_step)
    expected = [detector.update(value - (mean if i else 0.0), 0.0) for i, value in enumerate(y)]
    assert excited == expected
    assert not any(excited[:400]) and all(excited[410:])


def test_a_command_that_is_not_finite_falls_back_to_the_reference():
    """A model whose input gains overflow the law (b = 1e160: g^T g = inf, so the law of
    eq. 10, built here in numpy, gives NaN) with the stability checks off: each such sample
    is the fallback ``command_not_finite``, with v = 0 and the command the reference (the
    washout is at rest), and once the model is usable again control goes on, finite.
    Without the fallback the NaN would reach the record and the washout's state."""
    from cmmvib.controller.adaptive import PredictiveCore
    from cmmvib.controller.predictive import predictive_law
    from cmmvib.controller.state_space import arx_to_state_space

    settings = _settings(use_fallback=False)
    huge = np.array([1e160, 1e160])
    core = PredictiveCore(settings, 2)
    A, B, E, C = core.augmented(arx_to_state_space(MODE_A, huge, settings.sample_time_s))
    with np.errstate(over="ignore", invalid="ignore"):
        law = predictive_law(A, B, C, settings.prediction_horizon, settings.control_weight,
                             known_input_matrix=E)
        assert not np.isfinite(law.command(np.array([0.01, 0.0, 0.0])))
    identifier = ScriptedIdentifier(MODE_A, huge)
    controller = AdaptiveController(settings, identifier)
    with np.errstate(over="ignore", invalid="ignore"):
        records = _run(controller, 10, reference=0.0)
    assert all(r.fallback_reason == "command_not_finite" for r in records)
    assert all(r.law_output_v == 0.0 and r.command_v == 0.0 for r in records)
    identifier.b = MODE_B.copy()
    records = _run(controller, 40, reference=1.0)
    assert all(r.fallback_reason == "" for r in records)
    assert all(math.isfinite(r.command_v) and math.isfinite(r.law_output_v) for r in records)
    assert np.ptp([r.command_v for r in records]) > 1e-3


@pytest.mark.parametrize("bad", [math.inf, math.nan])
def test_the_prediction_supervision_recovers_from_a_prediction_that_is_not_finite(bad):
    """The one-step prediction y(k+1|k) not finite for five samples (the law's predictions
    stubbed so; an overflowing model gives such values): the error power must not keep
    the inf (which turns into NaN at the next finite error, inf - inf) or the NaN (with
    which the test never fires again). It restarts from 0: after the excursion it is the
    exponential average of the squared errors from the last non-finite one on, computed
    here from the records, the predicted outputs are not flagged, and a large oscillation
    the model does not predict is flagged again within a window. Each sample whose error
    is not finite is itself a fallback (prediction_unreliable, no control): the restart
    to 0 must not make it read as reliable."""
    window = 20
    settings = _settings(prediction_error_ratio=2.0, prediction_error_window=window,
                         transient_samples=0, min_samples_after_cold_start=0)
    controller = AdaptiveController(settings, ScriptedIdentifier(MODE_A, MODE_B))
    original = controller.core.compute

    def compute(*args, **kwargs):
        v, predict, stable, radius, reason = original(*args, **kwargs)
        if 100 <= controller.sample < 105:
            return v, lambda applied: np.full(settings.prediction_horizon, bad), stable, radius, reason
        return v, predict, stable, radius, reason

    controller.core.compute = compute
    rng = np.random.default_rng(6)
    records, ys = [], []
    for k in range(400):
        if k < 300:  # the model's own prediction, with a little noise
            previous = records[-1].predicted_outputs[0] if records else 0.0
            y = (previous if math.isfinite(previous) else 0.0) + 0.001 * rng.normal()
        else:        # what the model does not predict
            y = float(np.sign(np.sin(2 * np.pi * 60 * k / 400)))
        controller.step(y, 0.0, 1.0)
        records.append(controller.last_record)
        ys.append(y)
        if k == 299:
            power = controller.prediction_error_power
    errors = np.array(ys[106:300]) - [r.predicted_outputs[0] for r in records[105:299]]
    expected = 0.0  # from the last sample whose error was not finite (105) on
    for error in errors:
        expected += (error * error - expected) / window
    assert power == pytest.approx(expected, rel=1e-9)
    reasons = [r.fallback_reason for r in records]
    assert reasons[101:106] == ["prediction_unreliable"] * 5  # (each error after a bad prediction)
    assert all(r.law_output_v == 0.0 for r in records[101:106])
    assert "prediction_unreliable" not in reasons[106:300]
    assert "prediction_unreliable" in reasons[300:300 + window]
    assert all(math.isfinite(r.command_v) for r in records)


@pytest.mark.parametrize("changes", [{"reference_smoothing": "always"}, {"reference_ramp_s": 0.05}],
                         ids=["smoothing", "ramp"])
def test_a_reference_step_whose_size_overflows_gives_finite_commands(changes):
    """References of +-1e308 V (finite, so not replaced by 0) alternating: their difference
    overflows. Eq. 15's u_s += a_s (r - u_s) became -inf and then NaN for good (NaN +
    anything), the ramp's slope inf and its values inf and NaN, and the command NaN. Now
    such a step is taken at once: every command is finite and within the D/A range, and
    once the reference is 1 V again u_s goes to it."""
    settings = _settings(transient_samples=0, **changes)
    controller = AdaptiveController(settings, ScriptedIdentifier(MODE_A, MODE_B))
    rng = np.random.default_rng(2)
    commands = []
    with np.errstate(all="ignore"):
        for k in range(500):  # (from 1e308, eq. 15's a_s = 0.95 takes 240 samples to 1 V)
            reference = (1e308 if (k // 30) % 2 else -1e308) if 40 <= k < 160 else 1.0
            commands.append(controller.step(0.01 * rng.normal(), reference, 1.0))
            assert math.isfinite(controller.last_record.smoothed_reference_v)
    commands = np.array(commands)
    assert np.all(np.isfinite(commands)) and np.max(np.abs(commands)) <= settings.dac_limit_v
    assert np.max(np.abs(commands[40:160])) == settings.dac_limit_v  # the reference, clipped
    assert controller.last_record.smoothed_reference_v == pytest.approx(1.0, abs=1e-9)


def _to_and_fro(samples, command=2.0, move=400, dwell=240):
    """(reference, direction) of +X and -X moves with dwells, one value per sample."""
    k = np.arange(samples) % (2 * (move + dwell))
    reference = np.select([k < move, k < move + dwell, k < 2 * move + dwell], [command, 0.0, -command], 0.0)
    direction = np.where(reference > 0, 1.0, np.where(reference < 0, -1.0, 0.0))
    return reference, direction


@pytest.mark.parametrize("name", ["paper", "tuned"])
@pytest.mark.parametrize("stuck_at", [9.9951171875, -10.0, 0.5])
def test_a_stuck_sensor_stops_the_control_until_it_moves_again(name, stuck_at):
    # (review: a measurement stuck at a constant, a failed cable or the A/D's rail, agreed
    # with the law's prediction once the identifier had fitted it, so no rule fired and the
    # tuned preset corrected a vibration it could not see: up to 8.5 V of correction and the
    # arm 2-4 times as far from rest as without control)
    from cmmvib.controller.mode_plant import ModePlant, ModePlantParameters

    samples, fails, returns = 6000, 2000, 4500
    reference, direction = _to_and_fro(samples)

    def run(controller):
        plant = ModePlant(ModePlantParameters(noise_v=0.005, offset_v=0.02), seed=1)
        true_y, records = [], []
        for k in range(samples):
            y = plant.measure()
            true_y.append(y - 0.02)
            seen = stuck_at if fails <= k < returns else y
            plant.step(reference[k] if controller is None else controller.step(seen, reference[k], direction[k]))
            records.append(None if controller is None else controller.last_record)
        return np.array(true_y), records

    uncontrolled, _ = run(None)
    settings = preset(name)
    true_y, records = run(AdaptiveController(settings))
    detected = fails + settings.stuck_samples - 1  # the 40th sample of one value
    reasons = [r.fallback_reason for r in records]
    assert "measurement_stuck" not in reasons[:detected] + reasons[returns:]
    assert all(reason == "measurement_stuck" for reason in reasons[detected:returns])
    assert all(r.law_output_v == 0.0 for r in records[detected:returns])
    blind = slice(detected + 400, returns)  # once the washout has returned what it held
    assert np.sqrt(np.mean(true_y[blind] ** 2)) <= 1.05 * np.sqrt(np.mean(uncontrolled[blind] ** 2))


@pytest.mark.parametrize("name", ["paper", "tuned"])
@pytest.mark.parametrize("bits, noise_v", [(12, 0.0), (16, 2e-5)])
def test_a_healthy_sensor_that_repeats_its_rest_level_is_not_stuck(name, bits, noise_v):
    # (review of the rule: a noise-free plant on the 12-bit A/D, or a quiet accelerometer on
    # a 16-bit one, repeats its rest level for 0.1 s and more, also while the carriage moves
    # at constant speed; counted as stuck, the paper preset lost 435 samples of control and
    # its J changed by a factor of 2-4) the commands are those with the rule off
    from cmmvib.controller.mode_plant import ModePlant, ModePlantParameters
    from cmmvib.cosim.cases import quantize

    reference, direction = _to_and_fro(3000)

    def run(settings):
        controller = AdaptiveController(settings)
        plant = ModePlant(ModePlantParameters(noise_v=noise_v, offset_v=0.02), seed=1)
        commands, repeats, longest, previous = [], 0, 0, None
        for k in range(reference.size):
            y = quantize(plant.measure(), bits, 10.0)
            repeats = repeats + 1 if y == previous else 0
            longest, previous = max(longest, repeats + 1), y
            commands.append(controller.step(y, reference[k], direction[k]))
            plant.step(commands[-1])
            assert controller.last_record.fallback_reason != "measurement_stuck"
        return np.array(commands), longest

    on, longest = run(preset(name))
    off, _ = run(dataclasses.replace(preset(name), stuck_samples=0))
    assert longest >= preset(name).stuck_samples  # the data do repeat a value that long
    np.testing.assert_array_equal(on, off)


def test_the_fixed_model_controller_stops_on_a_stuck_sensor_too():
    controller = FixedModelController(MODE_A, MODE_B, PAPER)
    reasons = []
    for k in range(100):
        controller.step(0.3 if k >= 10 else 0.01 * (-1) ** k, 1.0)
        reasons.append(controller.last_record.fallback_reason)
    first = 10 + PAPER.stuck_samples - 1
    assert "measurement_stuck" not in reasons[:first]
    assert set(reasons[first:]) == {"measurement_stuck"}
    controller.step(0.31, 1.0)  # it moves: the rule lets go at once
    assert controller.last_record.fallback_reason != "measurement_stuck"


def test_stuck_samples_0_switches_the_rule_off_and_other_values_are_checked():
    controller = AdaptiveController(_settings(stuck_samples=0))
    for _ in range(200):
        controller.step(0.25, 1.0, 1.0)
    assert controller.last_record.fallback_reason != "measurement_stuck"
    for bad in (1, -1, 2.5, True, "40"):
        with pytest.raises((ValueError, TypeError), match="stuck_samples"):
            ControllerSettings(stuck_samples=bad)
    for bad in (-0.1, float("nan")):
        with pytest.raises(ValueError, match="stuck_offset_v"):
            ControllerSettings(stuck_offset_v=bad)
