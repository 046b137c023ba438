"""Metrics against independent computations on synthetic signals with known answers."""

import math

import numpy as np
import pytest

from cmmvib.cosim.metrics import compute_metrics

RATE_HZ = 400.0
FREQ_HZ, DECAY_PER_S, AMPLITUDE_V, OFFSET_V = 15.0, 3.0, 2.0, 0.25
EVENT_TIMES = (1.0, 3.0)


def _signal():
    t = np.arange(0, int(5.0 * RATE_HZ)) / RATE_HZ
    y = np.full_like(t, OFFSET_V)
    for t0 in EVENT_TIMES:
        tau = t - t0
        on = tau >= 0
        y[on] += AMPLITUDE_V * np.exp(-DECAY_PER_S * tau[on]) * np.sin(2 * np.pi * FREQ_HZ * tau[on])
    return t, y


def _events():
    return [
        {"time_s": 1.0, "kind": "start", "label": "start(+X)", "direction": 1, "move_index": 0,
         "commanded_speed_m_per_s": 0.1, "duration_s": 2.0},
        {"time_s": 3.0, "kind": "stop", "label": "stop(+X)", "direction": 1, "move_index": 0,
         "commanded_speed_m_per_s": 0.1, "duration_s": 2.0},
    ]


def test_j_is_the_sum_of_squares_of_256_samples_after_the_baseline():
    t, y = _signal()
    result = compute_metrics(t, y, _events())
    assert result.baseline_v == pytest.approx(OFFSET_V, abs=1e-12)
    # Independent: the analytic sum over k = 0..255 of (A e^{-a k T} sin(w k T))^2,
    # written as a geometric series: sin^2 = (1 - cos)/2, e^{-2akT} cos(2wkT) = Re(z^k).
    period = 1 / RATE_HZ
    r = math.exp(-2 * DECAY_PER_S * period)
    z = r * complex(math.cos(4 * math.pi * FREQ_HZ * period), math.sin(4 * math.pi * FREQ_HZ * period))
    n = 256
    geometric = (1 - r ** n) / (1 - r)
    oscillating = ((1 - z ** n) / (1 - z)).real
    expected_first = AMPLITUDE_V ** 2 * 0.5 * (geometric - oscillating)
    first = result.events[0]
    assert first.j == pytest.approx(expected_first, rel=1e-9)
    assert first.j_samples == 256
    # The second event's window also holds the tail of the first decay: add it exactly.
    k = np.arange(256)
    tail = AMPLITUDE_V * np.exp(-DECAY_PER_S * (2.0 + k * period)) * np.sin(2 * np.pi * FREQ_HZ * (2.0 + k * period))
    fresh = AMPLITUDE_V * np.exp(-DECAY_PER_S * k * period) * np.sin(2 * np.pi * FREQ_HZ * k * period)
    assert result.events[1].j == pytest.approx(float(np.sum((tail + fresh) ** 2)), rel=1e-9)


def test_without_baseline_the_offset_stays_in_j_and_the_settling():
    """``metrics.baseline: none``: nothing is subtracted, so J(s) of the first event is
    the sum of (offset + decay)^2, i.e. the decay's J plus 256 offset^2 plus the cross
    term, and the settling threshold applies to the raw signal."""
    t, y = _signal()
    result = compute_metrics(t, y, _events(), use_baseline=False)
    assert result.baseline_v == 0.0
    k = np.arange(256) / RATE_HZ
    decay = AMPLITUDE_V * np.exp(-DECAY_PER_S * k) * np.sin(2 * np.pi * FREQ_HZ * k)
    expected = float(np.sum(decay ** 2) + 256 * OFFSET_V ** 2 + 2 * OFFSET_V * np.sum(decay))
    assert result.events[0].j == pytest.approx(expected, rel=1e-9)
    with_baseline = compute_metrics(t, y, _events())
    assert result.events[0].j - with_baseline.events[0].j == pytest.approx(
        256 * OFFSET_V ** 2 + 2 * OFFSET_V * np.sum(decay), rel=1e-9)
    # |y| stays at the 0.25 V offset, above the 0.1 V threshold: never settled.
    assert not result.events[0].settled and with_baseline.events[0].settled


def test_peak_to_peak_and_settling_time():
    t, y = _signal()
    result = compute_metrics(t, y, _events(), settling_threshold_v=0.1)
    first = result.events[0]
    # Peak-to-peak over [1, 3): the envelope is largest near the first extrema.
    mask = (t >= 1.0) & (t < 3.0)
    assert first.peak_to_peak_v == pytest.approx(np.ptp(y[mask]), rel=1e-12)
    assert first.peak_to_peak_v > 0.9 * 2 * AMPLITUDE_V * math.exp(-DECAY_PER_S / (2 * FREQ_HZ))
    # Settling: the envelope A e^{-a tau} falls to 0.1 V at tau = ln(A / 0.1) / a; the
    # last sample at or above the threshold lies within one oscillation period before it.
    envelope_time = math.log(AMPLITUDE_V / 0.1) / DECAY_PER_S
    assert first.settled
    assert envelope_time - 1 / FREQ_HZ <= first.settling_time_s <= envelope_time + 1 / RATE_HZ
    # Independent brute force: the first time after which |y| < 0.1 until t = 3 s.
    seg_t, seg_y = t[mask], np.abs(y[mask] - OFFSET_V)
    last = max(i for i in range(len(seg_y)) if seg_y[i] >= 0.1)
    assert first.settling_time_s == pytest.approx(seg_t[last + 1] - 1.0, abs=1e-12)


def test_not_settled_and_never_reached():
    t, y = _signal()
    events = _events()
    result = compute_metrics(t, y, events, settling_threshold_v=1e-9)
    assert result.events[0].settled is False and result.events[0].settling_time_s is None
    quiet = compute_metrics(t, np.full_like(t, OFFSET_V), events)
    assert quiet.events[0].settling_time_s == 0.0 and quiet.events[0].j == pytest.approx(0.0, abs=1e-20)


def test_late_rms_is_the_rms_after_the_j_window_up_to_the_next_event():
    t, y = _signal()
    result = compute_metrics(t, y, _events())
    # Independent: the first ring alone from sample 256 to 799 (the next event at 3 s),
    # sum_k (A e^{-a kT} sin(w kT))^2 = A^2/2 sum_k (r^k - Re z^k), a geometric series.
    period = 1 / RATE_HZ
    r = math.exp(-2 * DECAY_PER_S * period)
    z = r * complex(math.cos(4 * math.pi * FREQ_HZ * period), math.sin(4 * math.pi * FREQ_HZ * period))
    first, last = 256, int(2.0 * RATE_HZ)
    total = AMPLITUDE_V ** 2 / 2 * ((r ** first - r ** last) / (1 - r)
                                    - ((z ** first - z ** last) / (1 - z)).real)
    assert result.events[0].late_rms_v == pytest.approx(math.sqrt(total / (last - first)), rel=1e-9)
    # A full-period sine after the window: its RMS is A / sqrt(2) whatever the phase.
    ring = np.where(np.arange(t.size) >= int(RATE_HZ) + 256, 0.3 * np.sin(2 * np.pi * 20.0 * t + 0.4), 0.0)
    events = _events()[:1] + [dict(_events()[1], time_s=1.0 + (256 + 20 * 20) / RATE_HZ)]
    sine = compute_metrics(t, ring + OFFSET_V, events)  # 20 periods of 20 samples
    assert sine.events[0].late_rms_v == pytest.approx(0.3 / math.sqrt(2), rel=1e-9)
    # The next event within the window: nothing after it.
    close = _events()[:1] + [dict(_events()[1], time_s=1.5)]
    assert compute_metrics(t, y, close).events[0].late_rms_v is None


def test_rise_time_and_travel_against_a_first_order_speed():
    # Carriage speed v(t) = V (1 - e^{-(t - 1)/tau}) from 1 s to 3 s, then decays.
    tau, speed = 0.02, 0.1
    tf = np.arange(0, int(5.0 / 0.00025)) * 0.00025
    v = np.where(tf >= 1.0, speed * (1 - np.exp(-(tf - 1.0) / tau)), 0.0)
    v = np.where(tf >= 3.0, v[np.searchsorted(tf, 3.0)] * np.exp(-(tf - 3.0) / tau), v)
    x = np.concatenate([[0.0], np.cumsum((v[1:] + v[:-1]) / 2 * np.diff(tf))])
    t, y = _signal()
    result = compute_metrics(t, y, _events(), velocity=(tf, v), position=(tf, x))
    # 95 %: t95 = -tau ln(0.05), reached at the first fine sample at or after it.
    t95 = -tau * math.log(0.05)
    assert t95 <= result.events[0].rise_time_s <= t95 + 0.00025
    assert result.events[1].rise_time_s is None
    # The stop: v3 e^{-s/tau} falls to 5 % of V at s = tau ln(v3 / (0.05 V)).
    v3 = speed * (1 - math.exp(-2.0 / tau))
    t_still = tau * math.log(v3 / (0.05 * speed))
    assert result.events[0].speed_change_time_s == result.events[0].rise_time_s
    assert t_still <= result.events[1].speed_change_time_s <= t_still + 0.00025
    # Travel from 1 s to the end of the log: V (2 - tau (1 - e^{-2/tau})) + the decay tail.
    v3 = speed * (1 - math.exp(-2.0 / tau))
    expected = speed * (2.0 - tau * (1 - math.exp(-2.0 / tau))) + v3 * tau * (1 - math.exp(-(tf[-1] - 3.0) / tau))
    move = result.moves[0]
    assert move.travel_m == pytest.approx(expected, rel=1e-5)
    assert move.commanded_travel_m == pytest.approx(0.2)
    assert move.travel_error_percent == pytest.approx(100 * (expected - 0.2) / 0.2, abs=1e-3)


def test_residual_peak_to_peak_starts_once_the_speed_change_is_made():
    # Speed: first order (tau) up at 1 s, down at 3 s; y: the decaying 15 Hz ring of _signal.
    tau, speed = 0.02, 0.1
    tf = np.arange(0, int(5.0 / 0.00025)) * 0.00025
    v = np.where(tf >= 1.0, speed * (1 - np.exp(-(tf - 1.0) / tau)), 0.0)
    v = np.where(tf >= 3.0, v[np.searchsorted(tf, 3.0)] * np.exp(-(tf - 3.0) / tau), v)
    t, y = _signal()
    result = compute_metrics(t, y, _events(), velocity=(tf, v))
    # Independent: the speed change is made at t95 = -tau ln(0.05) after each event (the
    # stop falls from ~V to 5 % of V in the same time); from the first controller sample
    # at or after it to the next event, the ring's max - min computed directly.
    t95 = -tau * math.log(0.05)
    for event, t0, t1 in ((result.events[0], 1.0, 3.0), (result.events[1], 3.0, 5.0)):
        made = tf[np.searchsorted(tf, t0 + t95 - 1e-12)]
        window = (t >= made - 1e-9) & (t < t1 - 1e-9)
        expected = float(np.ptp(y[window]))
        assert event.residual_peak_to_peak_v == pytest.approx(expected, rel=1e-12)
        assert event.residual_peak_to_peak_v < event.peak_to_peak_v
    # Without a velocity signal there is none.
    assert compute_metrics(t, y, _events()).events[0].residual_peak_to_peak_v is None


def test_overshoot_is_how_far_the_carriage_runs_past_where_it_rests():
    # Position after the stop at 3 s: x_end + A e^{-(t-3)/tau} sin(w (t-3)) with x_end the
    # rest position; before it a ramp up to x_end. The largest excursion past x_end is at
    # tan(w s) = w tau (the derivative's zero), the analytic answer below.
    amplitude, tau, w, x_end = 0.002, 0.05, 2 * np.pi * 4.0, 0.2
    tf = np.arange(0, int(5.0 / 0.00025)) * 0.00025
    s = tf - 3.0
    x = np.where(tf < 1.0, 0.0, np.where(tf < 3.0, x_end * (tf - 1.0) / 2.0,
                                         x_end + amplitude * np.exp(-s / tau) * np.sin(w * s)))
    t, y = _signal()
    s_peak = math.atan(w * tau) / w
    expected = amplitude * math.exp(-s_peak / tau) * math.sin(w * s_peak)
    move = compute_metrics(t, y, _events(), position=(tf, x)).moves[0]
    assert move.overshoot_m == pytest.approx(expected, rel=1e-5)
    # A -X move mirrored: the same overshoot; a carriage that stops short: none.
    events = [dict(e, direction=-1, label=e["label"].replace("+", "-")) for e in _events()]
    assert compute_metrics(t, y, events, position=(tf, -x)).moves[0].overshoot_m == pytest.approx(expected, rel=1e-5)
    short = np.where(tf < 3.0, x, x_end - amplitude * np.exp(-s / tau) * np.abs(np.sin(w * s)))
    assert compute_metrics(t, y, _events(), position=(tf, short)).moves[0].overshoot_m == 0.0


def test_no_overshoot_without_a_stop_in_the_log():
    tf = np.arange(0, int(2.5 / 0.00025)) * 0.00025  # the log ends before the stop at 3 s
    x = np.where(tf < 1.0, 0.0, 0.1 * (tf - 1.0))
    t, y = _signal()
    keep = t < 2.5
    move = compute_metrics(t[keep], y[keep], _events(), position=(tf, x)).moves[0]
    assert move.overshoot_m is None
