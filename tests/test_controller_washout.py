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
