"""ControllerSettings refuses a bad value naming its field, whatever the field's type."""

import dataclasses

import pytest

from cmmvib.controller.identifier_adapter import IDENTIFIER_FIELDS, identifier_settings
from cmmvib.controller.settings import PAPER, PRESETS, ControllerSettings


def _fields(kind):
    return [f.name for f in dataclasses.fields(ControllerSettings) if f.type is kind]


@pytest.mark.parametrize("name", _fields(int))
@pytest.mark.parametrize("value", [4.5, float("nan"), float("inf"), "4", True])
def test_an_integer_field_takes_integers_only(name, value):
    with pytest.raises(ValueError, match=rf"controller setting '{name}' must be an integer, got"):
        dataclasses.replace(PAPER, **{name: value})


@pytest.mark.parametrize("name", _fields(float))
@pytest.mark.parametrize("value", [float("nan"), float("inf"), float("-inf"), "0.5", False])
def test_a_number_field_takes_finite_numbers_only(name, value):
    with pytest.raises(ValueError, match=rf"controller setting '{name}' must be a finite number, got"):
        dataclasses.replace(PAPER, **{name: value})


@pytest.mark.parametrize("name", _fields(float))
def test_an_integer_too_large_for_a_float_is_not_a_finite_number(name):
    # 10**400 (a YAML literal of 400 digits) made math.isfinite raise OverflowError, a
    # traceback naming no field, here and from a scenario (cmmvib run)
    from cmmvib.controller.cases import settings_from_parameters
    from cmmvib.cosim.cases import CaseContext

    with pytest.raises(ValueError, match=rf"controller setting '{name}' must be a finite number, got"):
        dataclasses.replace(PAPER, **{name: 10**400})
    if name not in ("sample_rate_hz", "dac_limit_v", "measurement_limit_v"):  # (the run's)
        with pytest.raises(ValueError, match=rf"controller parameter '{name}' must be a finite number"):
            settings_from_parameters({name: 10**400}, CaseContext())


@pytest.mark.parametrize("name", _fields(bool))
@pytest.mark.parametrize("value", ["false", 0, 1.0, None])
def test_a_switch_takes_true_or_false_only(name, value):
    # "false" is a true value in Python: a switch given as a string would be on
    with pytest.raises(ValueError, match=rf"controller setting '{name}' must be true or false, got"):
        dataclasses.replace(PAPER, **{name: value})


@pytest.mark.parametrize("changes, message", [
    ({"control_order_floor": 0}, "'control_order_floor' must be an integer >= 1, got 0"),
    ({"max_spectral_radius": 5.0}, "'max_spectral_radius' must be in (0, 1]"),
    ({"excitation_input_step": -0.1}, "'excitation_input_step' must be >= 0"),
    # refused by the identifier, named by the controller's field
    ({"detector_f_threshold": 0.5}, "'detector_f_threshold' = 0.5: must exceed 1"),
    ({"detector_window_before": 1}, "'detector_window_before' = 1: must be at least 2"),
    ({"identifier_covariance_limit": 1.0}, "'identifier_covariance_limit' = 1.0: must exceed"),
])
def test_a_value_out_of_range_names_the_field(changes, message):
    with pytest.raises(ValueError) as info:
        dataclasses.replace(PAPER, **changes)
    assert message in str(info.value)


def test_the_presets_and_integer_valued_numbers_are_accepted():
    for settings in PRESETS.values():
        assert identifier_settings(settings).max_order == settings.max_order
    # a YAML 1 for a float field, numpy scalars
    import numpy as np

    settings = dataclasses.replace(PAPER, control_weight=1, prediction_horizon=np.int64(5),
                                   forgetting_factor=np.float64(0.98))
    assert settings.control_weight == 1 and settings.prediction_horizon == 5


def test_every_identifier_field_is_passed_on():
    # each mapped field reaches the identifier: change it and the identifier's value follows
    changed = {"max_order": 6, "forgetting_factor": 0.97, "identifier_initial_covariance": 100.0,
               "identifier_covariance_limit": 1e8, "initial_order": 3, "order_window": 80,
               "order_confidence": 0.95, "order_change_count": 4, "use_noise_mean": False,
               "detector_window_before": 40, "detector_window_after": 30, "detector_f_threshold": 3.5,
               "cusum_shift": 0.2, "cusum_threshold": 0.7, "detector_warmup": 90, "sample_rate_hz": 500.0}
    assert set(changed) == set(IDENTIFIER_FIELDS)
    ident = identifier_settings(dataclasses.replace(PAPER, **changed))
    # the identifier's own field names, written out (not read from the mapping under test)
    expected = {"max_order": 6, "forgetting_factor": 0.97, "initial_covariance": 100.0,
                "covariance_limit": 1e8, "initial_order": 3, "order_window": 80, "order_confidence": 0.95,
                "order_confirmations": 4, "remove_mean": False, "variance_window_old": 40,
                "variance_window_new": 30, "variance_threshold": 3.5, "cusum_shift": 0.2,
                "cusum_threshold": 0.7, "detector_warmup": 90, "sample_time_s": 1.0 / 500.0}
    for target, value in expected.items():
        assert getattr(ident, target) == pytest.approx(value), target
    # the switches that act through the identifier's settings
    off = identifier_settings(dataclasses.replace(PAPER, use_order_rule=False, use_identifiability=False))
    assert off.order_confirmations == 1 and off.covariance_limit == 1e300


def test_the_tuned_preset_with_a_lower_max_order_uses_its_highest_order():
    # tuned's floor is 16: with max_order 8 the law uses order 8 (the identifier's highest)
    from cmmvib.controller.identifier_adapter import make_identifier
    from cmmvib.controller.settings import TUNED

    settings = dataclasses.replace(TUNED, max_order=8)
    identifier = make_identifier(settings)
    step = identifier.update(0.0, 0.01)
    assert settings.control_order_floor == 16 and step.order == 8


@pytest.mark.parametrize("name", ["paper", "tuned"])
def test_max_order_1_the_documented_least_runs_a_closed_loop(name):
    # max_order >= 1 is what the settings accept; at 1 the order test has no lower order
    # to try, and its result (an unset statistic) ended the run at the third sample.
    import math

    from cmmvib.controller.adaptive import AdaptiveController
    from cmmvib.controller.mode_plant import ModePlant, ModePlantParameters

    settings = dataclasses.replace(PRESETS[name], max_order=1, initial_order=1)
    controller = AdaptiveController(settings)
    plant = ModePlant(ModePlantParameters(noise_v=0.005), seed=1)
    reasons = set()
    for k in range(800):
        command = controller.step(plant.measure(), 2.0 if k % 400 < 200 else 0.0,
                                  1.0 if k % 400 < 200 else 0.0)
        assert math.isfinite(command) and abs(command) <= settings.dac_limit_v
        assert controller.last_record.order == 1
        reasons.add(controller.last_record.fallback_reason)
        plant.step(command)
    assert "" in reasons  # it controls, not only falls back


@pytest.mark.parametrize("name", ["reference_ramp_s", "speed_guard_s", "speed_guard_stop_s"])
def test_a_duration_of_more_samples_than_a_float_holds_names_the_field(name):
    # 1e306 s is finite and >= 0, but at 400 Hz its samples overflow: the controller's
    # construction raised OverflowError (cannot convert float infinity to integer).
    from cmmvib.controller.adaptive import AdaptiveController

    changes = {name: 1e306}
    if name == "speed_guard_stop_s":
        changes["speed_guard_s"] = 0.03  # (used only with the guard on)
    with pytest.raises(ValueError, match=rf"controller setting '{name}' must be at most 4.49e\+305 s"):
        AdaptiveController(dataclasses.replace(PAPER, **changes))
    changes[name] = 4e305  # below that: accepted, and the controller builds
    AdaptiveController(dataclasses.replace(PAPER, **changes))
