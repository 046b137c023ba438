"""ZV and ZVD input shapers against the analytic response of a damped mode."""

import math

import numpy as np
import pytest
import scipy.signal

from cmmvib.controller.shaping import (ShaperFilter, residual_vibration, zv_shaper,
                                       zvd_shaper)

FREQUENCY_HZ, DAMPING = 17.0, 0.015


def _residual_amplitude(times, amplitudes, frequency_hz, damping):
    """Vibration amplitude after the last impulse of a shaped step, by scipy.lsim.

    The mode ``x'' + 2 zeta w x' + w^2 x = w^2 u`` is simulated exactly for the
    staircase input; the residual is the envelope of x - 1 after the last step.
    """
    w = 2 * math.pi * frequency_hz
    system = scipy.signal.lti([w * w], [1.0, 2 * damping * w, w * w])
    t = np.linspace(0.0, times[-1] + 1.0, 40001)
    u = np.zeros_like(t)
    for time, amplitude in zip(times, amplitudes):
        u[t >= time - 1e-12] += amplitude
    _, x, _ = scipy.signal.lsim(system, u, t)
    after = t >= times[-1] + 0.2
    # Undo the decay to get the amplitude referred to the last impulse.
    envelope = np.abs(x[after] - 1.0) * np.exp(damping * w * (t[after] - times[-1]))
    return envelope.max()


def test_unshaped_step_reference_amplitude():
    # The unshaped step of the mode rings with amplitude ~1 (sanity of the helper).
    assert _residual_amplitude([0.0], [1.0], FREQUENCY_HZ, DAMPING) == pytest.approx(1.0, rel=0.02)


@pytest.mark.parametrize("make", [zv_shaper, zvd_shaper])
def test_shaper_cancels_the_tuned_mode(make):
    shaper = make(FREQUENCY_HZ, DAMPING)
    assert shaper.amplitudes.sum() == pytest.approx(1.0, rel=1e-12)
    half_period = 0.5 / (FREQUENCY_HZ * math.sqrt(1 - DAMPING ** 2))
    assert shaper.times_s[1] == pytest.approx(half_period, rel=1e-12)
    residual = _residual_amplitude(shaper.times_s, shaper.amplitudes, FREQUENCY_HZ, DAMPING)
    assert residual < 1e-3
    assert residual_vibration(shaper, FREQUENCY_HZ, DAMPING) < 1e-12


def test_zvd_is_more_robust_than_zv():
    zv, zvd = zv_shaper(FREQUENCY_HZ, DAMPING), zvd_shaper(FREQUENCY_HZ, DAMPING)
    mistuned = 0.85 * FREQUENCY_HZ
    zv_residual = _residual_amplitude(zv.times_s, zv.amplitudes, mistuned, DAMPING)
    zvd_residual = _residual_amplitude(zvd.times_s, zvd.amplitudes, mistuned, DAMPING)
    assert zvd_residual < 0.5 * zv_residual
    # The formula used by residual_vibration agrees with the simulation.
    assert residual_vibration(zv, mistuned, DAMPING) == pytest.approx(zv_residual, rel=0.02)
    # ZVD: zero derivative with respect to frequency at the tuning point.
    h = 1e-3
    slope = (residual_vibration(zvd, FREQUENCY_HZ + h, DAMPING)
             - residual_vibration(zvd, FREQUENCY_HZ - h, DAMPING)) / (2 * h)
    zv_slope = (residual_vibration(zv, FREQUENCY_HZ + h, DAMPING)
                - residual_vibration(zv, FREQUENCY_HZ - h, DAMPING)) / (2 * h)
    assert abs(slope) < 1e-3 * abs(zv_slope)


def test_filter_splits_fractional_delays_and_keeps_the_mean_delay():
    shaper = zv_shaper(FREQUENCY_HZ, DAMPING)
    dt = 0.0025
    shaped = ShaperFilter(shaper, dt)
    out = np.array([shaped.step(1.0) for _ in range(40)])
    # The shaped step ends at the full value and never overshoots.
    assert out[-1] == pytest.approx(1.0, rel=1e-12)
    assert np.all(np.diff(out) >= -1e-15)
    # Mean delay of the taps equals that of the impulses.
    taps = np.diff(np.concatenate([[0.0], out]))
    mean_delay = np.sum(taps * np.arange(taps.size) * dt)
    assert mean_delay == pytest.approx(np.sum(shaper.amplitudes * shaper.times_s), rel=1e-9)


@pytest.mark.parametrize("frequency, damping", [(0.0, 0.01), (10.0, 1.0), (10.0, -0.1)])
def test_bad_modes_are_rejected(frequency, damping):
    with pytest.raises(ValueError, match="input shaper"):
        zv_shaper(frequency, damping)
