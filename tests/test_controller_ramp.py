"""The reference rate limit (``reference_ramp_s``): a ramp after each step, known ahead."""

import dataclasses

import numpy as np
import pytest

from cmmvib.controller.adaptive import AdaptiveController, ReferenceRamp
from cmmvib.controller.settings import TUNED, ControllerSettings

T = 0.0025


def test_a_step_becomes_a_linear_ramp_of_the_given_duration():
    ramp = ReferenceRamp(0.03, T)  # 12 samples
    values = [ramp.step(0.0, 5)[0] for _ in range(3)]
    values += [ramp.step(2.0, 5)[0] for _ in range(20)]
    np.testing.assert_allclose(values[:3], 0.0)
    np.testing.assert_allclose(values[3:15], 2.0 * np.arange(1, 13) / 12, rtol=1e-12)
    np.testing.assert_allclose(values[15:], 2.0)
    # A change in the middle of a ramp: a new ramp of the same duration from there.
    ramp = ReferenceRamp(0.03, T)
    for _ in range(6):
        middle, _ = ramp.step(2.0, 5)
    after = [ramp.step(-1.0, 5)[0] for _ in range(12)]
    np.testing.assert_allclose(after, middle + (-1.0 - middle) * np.arange(1, 13) / 12, atol=1e-12)


def test_the_future_over_the_horizon_is_what_the_ramp_will_give():
    horizon = 6
    ramp = ReferenceRamp(0.02, T)  # 8 samples
    reference = np.r_[np.zeros(3), np.full(14, -2.0), np.zeros(14)]
    outputs, futures = [], []
    for r in reference:
        value, future = ramp.step(r, horizon)
        outputs.append(value)
        futures.append(future)
    outputs = np.array(outputs + [0.0] * horizon)
    checked = 0
    for k, future in enumerate(futures):
        # Known exactly as long as the reference does not step again inside the horizon.
        if np.any(np.diff(reference[k:k + horizon]) != 0) or k + horizon > reference.size:
            continue
        expected = outputs[k:k + horizon]
        if future is None:  # idle: the reference is held, which is exact
            np.testing.assert_allclose(expected, outputs[k])
        else:
            checked += 1
            np.testing.assert_allclose(future, expected, rtol=1e-12)
    assert checked >= 12  # both ramps, each over most of its 8 samples


def test_off_passes_the_reference_through():
    ramp = ReferenceRamp(0.0, T)
    assert ramp.step(1.5, 4) == (1.5, None)


@pytest.mark.parametrize("value", [-0.01, float("nan"), float("inf")])
def test_bad_ramp_duration_is_rejected_by_name(value):
    with pytest.raises(ValueError, match="reference_ramp_s"):
        ControllerSettings(reference_ramp_s=value)


def test_the_controller_sends_the_ramp_and_logs_it():
    controller = AdaptiveController(dataclasses.replace(TUNED, reference_ramp_s=0.025))
    logged = []
    for k in range(40):
        controller.step(0.0, 2.0 if k >= 10 else 0.0, 1.0 if k >= 10 else 0.0)
        logged.append(controller.last_record.smoothed_reference_v)
    np.testing.assert_allclose(logged[10:20], 2.0 * np.arange(1, 11) / 10, rtol=1e-12)
    np.testing.assert_allclose(logged[20:], 2.0)


def test_the_speed_guard_starts_its_delay_when_the_sent_reference_stops_changing():
    from cmmvib.controller.adaptive import SpeedGuard

    assert SpeedGuard(0.0, 0.03, T).floor(2.0, 2.0) is None  # off
    guard, ramp = SpeedGuard(0.01, 0.03, T), ReferenceRamp(0.02, T)  # 4 samples, 8 samples
    floors = []
    for k in range(30):
        raw = 2.0 if k >= 5 else 0.0
        sent, _ = ramp.step(raw, 3)
        floors.append(guard.floor(raw, sent))
    # The ramp runs over samples 5..12; its value then stays, and from 4 samples later the
    # correction may no longer withhold more than 3 % of the 2 V step.
    assert all(f is None for f in floors[:16])
    assert all(f == (1.0, pytest.approx(0.06)) for f in floors[16:])
    # A stop: the sign turns, the delay starts again.
    stop = [guard.floor(0.0, 0.0) for _ in range(6)]
    assert stop[:4] == [None] * 4 and stop[4] == (-1.0, pytest.approx(0.06))


def test_the_speed_guard_waits_its_own_delay_after_a_stop():
    from cmmvib.controller.adaptive import SpeedGuard

    guard = SpeedGuard(0.01, 0.03, T, stop_delay_s=0.02)  # starts 4 samples, stops 8
    start = [guard.floor(2.0, 2.0) for _ in range(6)]
    assert start[:4] == [None] * 4 and start[4] == (1.0, pytest.approx(0.06))
    assert guard.window(20) is None  # in force
    stop = [(guard.floor(0.0, 0.0), guard.window(20)) for _ in range(10)]
    assert [f for f, _ in stop[:8]] == [None] * 8
    assert stop[8][0] == (-1.0, pytest.approx(0.06))
    assert stop[0][1] == (-1.0, pytest.approx(0.06), 8)  # the plan sees the stop's delay
    # A reversal straight to the other direction is a start: the start's delay.
    reverse = [guard.floor(-2.0, -2.0) for _ in range(6)]
    assert reverse[:4] == [None] * 4 and reverse[4] == (-1.0, pytest.approx(0.06))
    # Off stays off, whatever the stop's delay.
    off = SpeedGuard(0.0, 0.03, T, stop_delay_s=0.02)
    assert [off.floor(v, v) for v in (2.0, 0.0, 0.0)] == [None] * 3


@pytest.mark.parametrize("value", [-0.01, float("nan"), float("inf"), "0.035", True])
def test_invalid_stop_guard_delay_names_the_field(value):
    with pytest.raises(ValueError, match="speed_guard_stop_s"):
        ControllerSettings(speed_guard_stop_s=value)


def test_the_speed_guard_can_count_its_delay_from_the_programs_step():
    """``speed_guard_from_step``: the delay runs from the motion program's step, so a ramp
    longer than it is held to the program's time (the floor acts while the ramp runs),
    and the plan sees the guard's first sample counted the same way."""
    from cmmvib.controller.adaptive import SpeedGuard

    guard, ramp = SpeedGuard(0.01, 0.03, T, from_step=True), ReferenceRamp(0.02, T)  # 4, 8 samples
    floors, windows = [], []
    for k in range(20):
        raw = 2.0 if k >= 5 else 0.0
        sent, _ = ramp.step(raw, 3)
        floors.append(guard.floor(raw, sent))
        windows.append(guard.window(20, ramp.remaining))
    assert all(f is None for f in floors[:9])  # the step at 5, the delay of 4 samples
    assert all(f == (1.0, pytest.approx(0.06)) for f in floors[9:])
    assert windows[5] == (1.0, pytest.approx(0.06), 4)  # not 4 after the ramp's 8
    assert ControllerSettings(speed_guard_from_step=True).speed_guard_from_step
