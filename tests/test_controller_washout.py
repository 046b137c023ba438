"""The washout is the discrete filter (z - 1)/(z - a_w) and returns all travel."""

import dataclasses
import math

import numpy as np
import pytest
import scipy.signal

from cmmvib.controller.adaptive import PredictiveCore
from cmmvib.controller.settings import TUNED
from cmmvib.controller.state_space import arx_to_state_space
from cmmvib.controller.washout import Washout


def test_washout_equals_its_transfer_function():
    washout = Washout(corner_hz=2.0, sample_time_s=0.0025)
    pole = math.exp(-2 * math.pi * 2.0 * 0.0025)
    assert washout.pole == pytest.approx(pole, rel=1e-15)
    rng = np.random.default_rng(3)
    v = rng.normal(size=500)
    out = []
    for value in v:
        out.append(washout.output(value))
        washout.update(value)
    np.testing.assert_allclose(out, scipy.signal.lfilter([1.0, -1.0], [1.0, -pole], v),
                               rtol=1e-10, atol=1e-12)


def test_a_transient_correction_moves_nothing_in_the_end():
    washout = Washout(corner_hz=2.0, sample_time_s=0.0025)
    v = np.zeros(2000)
    v[:100] = -1.5  # a correction that would take 0.375 V s of command away
    total = 0.0
    for value in v:
        total += washout.output(value)
        washout.update(value)
    assert abs(total) < 1e-6 * 100 * 1.5
    # Without washout the same correction keeps its whole integral.
    passthrough = Washout(corner_hz=0.0, sample_time_s=0.0025)
    assert sum(passthrough.output(value) for value in v) == pytest.approx(-150.0)


def test_a_washout_with_corner_zero_passes_the_correction_through():
    """Corner 0 is documented as a pass-through: used as PredictiveCore.apply uses it
    (output, then update), the corrections sent are the law's outputs v themselves, at
    every sample (a washout that filtered at corner 0 would send v(k) - v(k-1), a
    differentiator, and the law's v would no longer be what reaches the servo)."""
    washout = Washout(corner_hz=0.0, sample_time_s=0.0025)
    v = np.random.default_rng(2).normal(size=50)
    out = []
    for value in v:
        out.append(washout.output(value))
        washout.update(value)
        washout.update_sent(value)
    np.testing.assert_array_equal(out, v)
    assert not washout.enabled and washout.state == 0.0


def test_bad_washout_parameters_are_rejected():
    with pytest.raises(ValueError, match="corner_hz"):
        Washout(corner_hz=-1.0, sample_time_s=0.0025)


def test_a_clipped_correction_still_returns_all_travel():
    # The time-to-speed guard clips the correction after the washout; the core then
    # advances the washout with the correction actually sent, so the sum of what was
    # sent still comes back to zero (the travel stays exact), and the clip holds.
    core = PredictiveCore(dataclasses.replace(TUNED, washout_corner_hz=2.0), 2)
    model = arx_to_state_space(np.array([0.5, -0.2]), np.array([0.1, 0.05]))
    v = np.zeros(3000)
    v[:150] = -1.5
    sent, unclipped = [], []
    for k, value in enumerate(v):
        floor = (1.0, 0.06) if 20 <= k < 400 else None  # sign * correction >= -0.06
        unclipped.append(core.washout.output(value))
        _, correction = core.apply(model, 2.0, value, floor)
        sent.append(correction)
    sent = np.array(sent)
    assert np.all(sent[20:400] >= -0.06 - 1e-12)
    assert np.any(np.array(unclipped[20:400]) < -0.06 - 1e-3)  # the clip did act
    assert abs(sent.sum()) < 1e-6 * 150 * 1.5
    # Without the state correction the clipped part would come back too: net travel.
    naive = Washout(corner_hz=2.0, sample_time_s=0.0025)
    total = 0.0
    for k, value in enumerate(v):
        c = naive.output(value)
        total += max(c, -0.06) if 20 <= k < 400 else c
        naive.update(value)
    assert abs(total) > 1e3 * abs(sent.sum())


def test_the_laws_augmented_model_predicts_the_plant_behind_the_washout():
    # (A, B, E, C) of the law's system against a direct simulation: the correction v
    # through (z - 1)/(z - a_w), added to the reference u_s, into the ARX difference
    # equation y(k) = sum a_i y(k-i) + sum b_i u(k-i) (scipy's lfilter, not the realisation)
    rng = np.random.default_rng(8)
    a = np.array([1.2, -0.5, 0.1])
    b = np.array([0.3, -0.1, 0.05])
    model = arx_to_state_space(a, b, 0.0025)
    core = PredictiveCore(TUNED, model.order)
    A, B, E, C = core.augmented(model)
    v = rng.normal(size=300)
    u_s = np.repeat([0.0, 2.0, -1.0], 100)
    x = np.zeros(A.shape[0])
    y_augmented = []
    for k in range(v.size):
        y_augmented.append(C @ x)
        x = A @ x + B * v[k] + E * u_s[k]
    pole = core.washout.pole
    correction = scipy.signal.lfilter([1.0, -1.0], [1.0, -pole], v)
    y_direct = scipy.signal.lfilter(np.concatenate([[0.0], b]), np.concatenate([[1.0], -a]), u_s + correction)
    np.testing.assert_allclose(y_augmented, y_direct, rtol=1e-9, atol=1e-9)
    assert np.ptp(y_direct) > 1.0


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_guard_clips_only_a_correction_beyond_its_bound(sign):
    """With the floor (sign, bound) a correction u_c = v - x_w is sent as it is while
    ``sign * u_c >= -bound`` (withholding less than the bound, or adding to the step) and
    as ``-sign * bound`` beyond; ``clipped`` says which. Corrections on a grid across
    -0.2..0.2 V against bound 0.065: a test ``sign * u_c < bound`` would also clip the
    allowed ones in [-0.065, 0.065)."""
    bound, state = 0.065, 0.03
    model = arx_to_state_space(np.array([0.5, -0.2]), np.array([0.1, 0.05]))
    for c in np.linspace(-0.2, 0.2, 41):  # steps of 0.01 V: none within 0.005 V of the bound
        core = PredictiveCore(TUNED, 2)
        core.washout.state = state
        command, correction = core.apply(model, 2.0, c + state, (sign, bound))
        beyond = sign * c < -bound
        expected = -sign * bound if beyond else c
        assert correction == pytest.approx(expected, abs=1e-12)
        assert command == pytest.approx(2.0 + expected, abs=1e-12)
        assert core.clipped == beyond
