"""R scaled by the model's authority (``weight_scaling_gain``): the factor, and the law that uses it."""

import dataclasses

import control
import numpy as np
import pytest

from cmmvib.controller.adaptive import AdaptiveController, PredictiveCore, scaled_weight
from cmmvib.controller.predictive import predictive_law
from cmmvib.controller.settings import TUNED, ControllerSettings
from cmmvib.controller.state_space import arx_to_state_space

from test_controller_supervision import MODE_A, MODE_B, ScriptedIdentifier

# An ARX(3) model of a mode and a lag (its Markov parameters are all non-zero).
A3 = np.array([MODE_A[0] + 0.3, MODE_A[1] - 0.3 * MODE_A[0], -0.3 * MODE_A[1]])
B3 = np.array([0.05, -0.01, 0.02])


def _markov_by_python_control(a, b, count):
    """C A^(i-1) B, i = 1..count, as the impulse response of the model (python-control)."""
    system = arx_to_state_space(a, b, 1.0).to_control()
    response = control.impulse_response(system, T=np.arange(count + 1))
    return np.ravel(response.outputs)[1:]  # y(0) = D = 0


@pytest.mark.parametrize("count", [1, 4, 10])
def test_the_factor_is_the_models_markov_energy_over_the_gain(count):
    settings = dataclasses.replace(TUNED, weight_scaling_gain=0.02, weight_scaling_markov=count)
    g = _markov_by_python_control(A3, B3, count)
    expected = TUNED.control_weight * float(g @ g) / 0.02
    assert scaled_weight(arx_to_state_space(A3, B3), settings) == pytest.approx(expected, rel=1e-12)


def test_the_floor_bounds_the_factor_and_a_model_without_authority_keeps_r():
    weak = 1e-3 * B3
    g = _markov_by_python_control(A3, weak, 4)
    floored = dataclasses.replace(TUNED, weight_scaling_gain=0.02, weight_scaling_floor=0.5)
    assert float(g @ g) / 0.02 < 0.5
    assert scaled_weight(arx_to_state_space(A3, weak), floored) == pytest.approx(
        0.5 * TUNED.control_weight, rel=1e-12)
    assert scaled_weight(arx_to_state_space(A3, B3), floored) > 0.5 * TUNED.control_weight
    # The cold start's zero model: no authority to scale by.
    assert scaled_weight(arx_to_state_space(np.zeros(2), np.zeros(2)), floored) == TUNED.control_weight


def test_a_scaled_weight_that_overflows_is_the_largest_r_and_the_controller_runs():
    """A gain of 5e-324 (finite and positive, so accepted) makes g^T g / gain inf: R = inf
    made the law's build raise ValueError at the first step of the reference, ending the
    run. R is the largest float instead, and the run is that of R = 1.8e308 set directly."""
    import sys

    settings = dataclasses.replace(TUNED, weight_scaling_gain=5e-324, min_samples_after_cold_start=10)
    assert scaled_weight(arx_to_state_space(MODE_A, MODE_B), settings) == sys.float_info.max
    scaled = AdaptiveController(settings, ScriptedIdentifier(MODE_A, MODE_B))
    fixed = AdaptiveController(dataclasses.replace(settings, weight_scaling_gain=0.0,
                                                   control_weight=sys.float_info.max),
                               ScriptedIdentifier(MODE_A, MODE_B))
    rng = np.random.default_rng(3)
    reference, direction = _program(180)
    for r, d in zip(reference, direction):
        y = 0.05 * rng.normal()
        assert scaled.step(y, r, d) == fixed.step(y, r, d)
    assert scaled.last_record.control_weight == sys.float_info.max


def test_the_core_rebuilds_its_law_when_r_changes_and_the_model_does_not():
    model = arx_to_state_space(A3, B3, TUNED.sample_time_s)
    core, fresh = PredictiveCore(TUNED, 3), PredictiveCore(TUNED, 3)
    for c in (core, fresh):
        c.kalman.state = np.array([0.03, -0.01, 0.005])
    core.compute(model, 0.2, check_stability=True, model_changed=True)
    core.weight = fresh.weight = 0.5 * TUNED.control_weight
    v, _, _, radius, _ = core.compute(model, 0.2, check_stability=True, model_changed=False)
    v_fresh, _, _, radius_fresh, _ = fresh.compute(model, 0.2, check_stability=True)
    assert v == v_fresh and radius == radius_fresh
    assert abs(v) < TUNED.max_correction_v  # not clipped: the law's own value
    # Independent: the law of eq. 10 built directly with that R gives the same command.
    A, B, E, C = fresh.augmented(model)
    law = predictive_law(A, B, C, TUNED.prediction_horizon, fresh.weight, known_input_matrix=E,
                         control_horizon=TUNED.control_horizon)
    state = np.append(fresh.kalman.state, fresh.washout.state)
    assert v == pytest.approx(law.command(state, law.known_response * 0.2), rel=1e-12)
    unscaled = PredictiveCore(TUNED, 3)
    unscaled.kalman.state = fresh.kalman.state.copy()
    assert unscaled.compute(model, 0.2, check_stability=True)[0] != pytest.approx(v, rel=1e-3)


def _program(samples):
    """A start at sample 0, a stop at 60, the other direction at 120: three steps."""
    k = np.arange(samples)
    reference = np.where(k < 60, 2.0, np.where(k < 120, 0.0, -2.0))
    direction = np.where(k < 120, 1.0, -1.0)
    return reference, direction


def test_r_changes_at_the_programs_steps_only_and_drives_the_law():
    settings = dataclasses.replace(TUNED, weight_scaling_gain=0.004, min_samples_after_cold_start=10)
    model = arx_to_state_space(MODE_A, MODE_B)
    expected = scaled_weight(model, settings)
    assert expected != pytest.approx(TUNED.control_weight, rel=0.1)
    # The same model throughout: the scaled controller is the unscaled one with R set to
    # the scaled value, command for command.
    scaled = AdaptiveController(settings, ScriptedIdentifier(MODE_A, MODE_B))
    fixed = AdaptiveController(dataclasses.replace(settings, weight_scaling_gain=0.0,
                                                   control_weight=expected),
                               ScriptedIdentifier(MODE_A, MODE_B))
    rng = np.random.default_rng(3)
    reference, direction = _program(180)
    weights, commands = [], []
    for r, d in zip(reference, direction):
        y = 0.05 * rng.normal()
        commands.append((scaled.step(y, r, d), fixed.step(y, r, d)))
        weights.append(scaled.last_record.control_weight)
        assert fixed.last_record.control_weight == expected
    np.testing.assert_array_equal(*np.array(commands).T)
    np.testing.assert_allclose(weights, expected, rtol=1e-12)
    # Before the first step R is the setting's; a new model only counts at the next step.
    late = AdaptiveController(settings, ScriptedIdentifier(MODE_A, MODE_B))
    for k in range(10):
        late.step(0.0, 0.0, 0.0)
        assert late.last_record.control_weight == TUNED.control_weight
    late.identifier.b = 2.0 * MODE_B
    late.step(0.0, 2.0, 1.0)  # the step: the model of this sample (b doubled) sets R
    assert late.last_record.control_weight == pytest.approx(4.0 * expected, rel=1e-12)
    late.identifier.b = MODE_B.copy()
    late.step(0.0, 2.0, 1.0)  # no step: R stays
    assert late.last_record.control_weight == pytest.approx(4.0 * expected, rel=1e-12)


@pytest.mark.parametrize("changes, field", [
    ({"weight_scaling_gain": -1.0}, "weight_scaling_gain"),
    ({"weight_scaling_gain": float("nan")}, "weight_scaling_gain"),
    ({"weight_scaling_gain": "0.03"}, "weight_scaling_gain"),
    ({"weight_scaling_floor": -0.5}, "weight_scaling_floor"),
    ({"weight_scaling_floor": float("inf")}, "weight_scaling_floor"),
    ({"weight_scaling_markov": 0}, "weight_scaling_markov"),
    ({"weight_scaling_markov": 2.5}, "weight_scaling_markov"),
    ({"weight_scaling_markov": True}, "weight_scaling_markov")])
def test_invalid_weight_scaling_names_the_field(changes, field):
    with pytest.raises(ValueError, match=field):
        ControllerSettings(**changes)
