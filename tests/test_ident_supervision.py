"""Noise mean (eq. 11), the two-window variance F-test (eqs. 12-13) and the CUSUM (eq. 14)."""

import numpy as np
import pytest

from cmmvib.ident import IdentifierSettings, OnlineIdentifier
from cmmvib.ident.supervision import CusumDetector, NoiseMeanEstimator, VarianceChangeDetector


def test_noise_mean_is_the_running_sample_mean():
    values = np.random.default_rng(0).normal(0.3, 1.0, 500)
    estimator = NoiseMeanEstimator()
    means = [estimator.update(value) for value in values]
    assert np.allclose(means, np.cumsum(values) / np.arange(1, values.size + 1), rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("window_old, window_new", [(50, 50), (30, 70), (80, 20)])
def test_variance_statistic_equals_numpy_window_variances(window_old, window_new):
    """Equal windows (the paper's N1 = N2 = 50) and unequal ones, where a wrong divisor
    (N1 + 1 for N1, say) would no longer cancel in the ratio."""
    residuals = np.random.default_rng(1).standard_normal(2000)
    detector = VarianceChangeDetector(window_old, window_new, 2.73, 0.0025, recompute_every=256)
    span = window_old + window_new + 2
    checked = 0
    for k, value in enumerate(residuals, start=1):
        detector.update(value, k)
        if k >= span and k % 37 == 0:
            # residuals[k-1] is e(k); the new window is the last N2 + 1 residuals, the old
            # window the N1 + 1 before them (the windows of N1 and N2 degrees of freedom).
            new = residuals[k - window_new - 1:k]
            old = residuals[k - window_new - window_old - 2:k - window_new - 1]
            expected = np.var(new, ddof=1) / np.var(old, ddof=1)
            assert detector.statistic == pytest.approx(expected, rel=1e-9)
            checked += 1
    assert checked > 40


def _equation_13(residuals, window_old=50, window_new=50):
    """f(k) = S_2^2 / S_1^2 of equations 12-13 by numpy's two-pass variances (index k - 1 is
    sample k; NaN until both windows are full), and the samples where f first reaches 2.73."""
    span = window_old + window_new + 2
    f = np.full(residuals.size, np.nan)
    for k in range(span, residuals.size + 1):
        new = residuals[k - window_new - 1:k]
        old = residuals[k - span:k - window_new - 1]
        s1, s2 = np.var(old, ddof=1), np.var(new, ddof=1)
        f[k - 1] = s2 / s1 if s1 > 0 else (np.inf if s2 > 0 else 1.0)
    above = f >= 2.73
    rising = [k for k in range(span, residuals.size + 1) if above[k - 1] and not above[k - 2]]
    return f, rising


@pytest.mark.parametrize("case", ["mean far above the spread", "after a start-up transient"])
def test_variance_statistic_is_equation_13_where_one_pass_sums_cancel(case):
    """The running sum and sum of squares of a window give its variance as
    sum x^2 - (sum x)^2 / n, which cancels when the mean is far above the spread (a frozen
    model's residual on an offset) or after a large value left the window (the start-up
    residuals, before the model has converged). There the statistic was rounding noise: inf
    against eq. 13's 1.16, with 59 alarms in these 3000 samples of 0.3 + 1e-9 noise, which
    does not change; -3.8e-16 after the transient, a negative variance ratio for 134 samples.
    Now it is eq. 13 and its alarms are eq. 13's."""
    rng = np.random.default_rng(9)
    if case == "mean far above the spread":
        residuals = 0.3 + 1e-9 * rng.standard_normal(3000)
    else:
        residuals = np.concatenate([rng.standard_normal(20), 1e-9 * rng.standard_normal(3000)])
    detector = VarianceChangeDetector(50, 50, 2.73, 0.0025)
    statistics, alarms = [], []
    for k, value in enumerate(residuals, start=1):
        if detector.update(value, k) is not None:
            alarms.append(k)
        statistics.append(detector.statistic)
    expected, rising = _equation_13(residuals)
    np.testing.assert_allclose(statistics[101:], expected[101:], rtol=1e-6)
    assert alarms == rising


def test_variance_alarms_are_the_rising_edges_of_equation_13():
    """An alarm is reported once, when f = S_2^2 / S_1^2 reaches F_alpha (docs section 8:
    rising edge), and again only after f fell below it: the alarm samples are exactly eq. 13's
    rising edges, fewer than the samples at or above F_alpha. (Reporting every such sample
    passed every test, which looked at the first alarm only.)"""
    rng = np.random.default_rng(11)
    residuals = np.concatenate([rng.standard_normal(500), 3.0 * rng.standard_normal(400),
                                rng.standard_normal(400), 4.0 * rng.standard_normal(300)])
    detector = VarianceChangeDetector(50, 50, 2.73, 0.0025)
    alarms = [k for k, value in enumerate(residuals, start=1) if detector.update(value, k)]
    f, rising = _equation_13(residuals)
    assert alarms == rising
    assert 2 <= len(rising) and np.count_nonzero(f >= 2.73) >= 10 * len(rising)


def _first_alarm(detector, residuals, start):
    for k, value in enumerate(residuals, start=1):
        event = detector.update(value, k)
        if event is not None and k > start:
            return k - start, event
    return None, None


def test_variance_step_is_caught_within_40_samples_and_false_alarm_rate():
    rng = np.random.default_rng(2)
    delays = []
    for _ in range(20):
        residuals = np.concatenate([rng.standard_normal(300), 3.0 * rng.standard_normal(100)])
        delay, event = _first_alarm(VarianceChangeDetector(50, 50, 2.73, 0.0025), residuals, 300)
        assert event is not None and event.statistic >= 2.73 and event.kind == "variance_change"
        delays.append(delay)
    print(f"variance x9: delays {sorted(delays)} samples")
    assert max(delays) <= 40
    detector = VarianceChangeDetector(50, 50, 2.73, 0.0025)
    stationary = rng.standard_normal(50_000)
    alarms = sum(detector.update(value, k) is not None for k, value in enumerate(stationary, 1))
    print(f"variance test: {alarms} false alarms in 50000 stationary samples")
    assert alarms <= 10


def test_cusum_equals_the_closed_form_before_the_first_alarm():
    """S_H(k) = C(k) - min(0, min_{j<=k} C(j)) with C the cumulative sum of e - b (Lindley)."""
    residuals = np.random.default_rng(3).normal(0.0, 0.02, 3000)
    detector = CusumDetector(0.1, 1e9, 0.0025)
    high, low = [], []
    for k, value in enumerate(residuals, start=1):
        assert detector.update(value, k) is None
        high.append(detector.high)
        low.append(detector.low)
    cumulative = np.cumsum(residuals - 0.05)
    expected_high = cumulative - np.minimum(0.0, np.minimum.accumulate(cumulative))
    cumulative_low = np.cumsum(-residuals - 0.05)
    expected_low = cumulative_low - np.minimum(0.0, np.minimum.accumulate(cumulative_low))
    assert np.allclose(high, expected_high, atol=1e-12)
    assert np.allclose(low, expected_low, atol=1e-12)


def test_cusum_restarts_both_sums_after_each_alarm():
    """Eq. 14 with the restart of docs section 8: from each alarm on, S_H and S_L are the
    closed form of the test above started afresh, and an alarm is raised exactly at the first
    sample where one of them exceeds h, up if S_H. (Without the restart, alarms followed on
    every sample until the sums fell back, and no test noticed.)"""
    rng = np.random.default_rng(10)
    residuals = rng.normal(0.0, 0.05, 3000)
    residuals[1000:1400] += 0.2
    residuals[2000:2300] -= 0.2
    reference, threshold = 0.05, 0.5
    detector = CusumDetector(2 * reference, threshold, 0.0025)
    found = []
    for k, value in enumerate(residuals, start=1):
        event = detector.update(value, k)
        if event is not None:
            found.append((k, event.kind))
            assert detector.high == detector.low == 0.0
    expected, start = [], 0
    while start < residuals.size:
        sides = []
        for signed in (residuals[start:], -residuals[start:]):
            cumulative = np.cumsum(signed - reference)
            sides.append(cumulative - np.minimum(0.0, np.minimum.accumulate(cumulative)))
        over = np.flatnonzero((sides[0] > threshold) | (sides[1] > threshold))
        if not over.size:
            break
        expected.append((start + over[0] + 1,
                         "mean_shift_up" if sides[0][over[0]] > threshold else "mean_shift_down"))
        start += over[0] + 1
    assert found == expected
    kinds = [kind for _, kind in found]
    assert kinds.count("mean_shift_up") >= 10 and kinds.count("mean_shift_down") >= 10


def test_cusum_catches_mean_steps_within_10_samples_and_false_alarm_rate():
    rng = np.random.default_rng(4)
    for sign, kind in ((1.0, "mean_shift_up"), (-1.0, "mean_shift_down")):
        delays = []
        for _ in range(20):
            residuals = rng.normal(0.0, 0.05, 400)
            residuals[300:] += sign * 0.2
            delay, event = _first_alarm(CusumDetector(0.1, 0.5, 0.0025), residuals, 300)
            assert event is not None and event.kind == kind and event.statistic > 0.5
            delays.append(delay)
        print(f"{kind} of 0.2 (noise 0.05): delays {sorted(delays)} samples")
        assert max(delays) <= 10
    detector = CusumDetector(0.1, 0.5, 0.0025)
    alarms = sum(detector.update(value, k) is not None
                 for k, value in enumerate(rng.normal(0.0, 0.05, 50_000), 1))
    print(f"CUSUM: {alarms} false alarms in 50000 stationary samples (noise 0.05)")
    assert alarms <= 5



def test_cusum_starts_when_armed_so_the_start_up_transient_raises_no_alarm():
    """On a stationary order-2 process (nothing changes), the CUSUM does not carry the
    residuals of the warm-up (the estimator's start-up transient) into its first armed
    sample. It did: 9 of these 20 cold starts alarmed at exactly sample 121."""
    warmup = IdentifierSettings().detector_warmup
    alarms = []
    for seed in range(20):
        rng = np.random.default_rng(seed)
        u = rng.standard_normal(400)
        y = np.zeros(400)
        for t in range(2, 400):
            y[t] = 1.84 * y[t - 1] - 0.94 * y[t - 2] + 0.5 * u[t - 1] - 0.5 * u[t - 2] \
                + 0.01 * rng.standard_normal()
        identifier = OnlineIdentifier(IdentifierSettings(max_order=4))
        for t in range(400):
            step = identifier.update(y[t], u[t - 1] if t else 0.0)
            if t < warmup:
                assert identifier.cusum.high == identifier.cusum.low == 0.0
            alarms += [(seed, event.sample) for event in step.events
                       if event.kind.startswith("mean_shift")]
    assert alarms == []


ALARMS = ("variance_change", "mean_shift_up", "mean_shift_down")


def _events_after_a_noise_step(step_at, reset_at=None, count=1000, factor=6.0, kinds=ALARMS):
    """The identifier's events of ``kinds`` when the process noise of an order-2 process
    grows ``factor``-fold at sample `step_at` (and D is reset at `reset_at`)."""
    rng = np.random.default_rng(5)
    u = rng.standard_normal(count)
    noise = 0.01 * rng.standard_normal(count)
    noise[step_at:] *= factor
    y = np.zeros(count)
    for t in range(2, count):
        y[t] = 1.84 * y[t - 1] - 0.94 * y[t - 2] + 0.5 * u[t - 1] - 0.5 * u[t - 2] + noise[t]
    identifier = OnlineIdentifier(IdentifierSettings(max_order=4))
    found = []
    for t in range(count):
        if t == reset_at:
            identifier.reset_covariance()
        step = identifier.update(y[t], u[t - 1] if t else 0.0)
        found += [event for event in step.events if event.kind in kinds]
    return found


def _alarms_after_a_noise_step(step_at, reset_at=None):
    """The samples of the abrupt-change alarms after a six-fold noise step."""
    return [event.sample for event in _events_after_a_noise_step(step_at, reset_at)]


def test_identifier_reports_a_variance_step_of_the_process_noise():
    change = 1000
    found = _events_after_a_noise_step(change, count=1500, factor=4.0, kinds=("variance_change",))
    assert [event for event in found if event.sample <= change] == []
    assert found and found[0].sample - change <= 40
    assert found[0].time_s == pytest.approx(found[0].sample * 0.0025)


def test_mean_removal_keeps_the_parameters_under_a_sensor_offset():
    """Equation 11: with a 0.3 offset on y, removing M(t) recovers the true model;
    without it the offset biases the order-2 model (the paper: supervision is critical)."""
    rng = np.random.default_rng(6)
    count = 3000
    u = rng.standard_normal(count)
    y = np.zeros(count)
    for t in range(2, count):
        y[t] = 1.84 * y[t - 1] - 0.94 * y[t - 2] + 0.5 * u[t - 1] - 0.5 * u[t - 2] + 0.01 * rng.standard_normal()
    errors = {}
    for remove in (True, False):
        identifier = OnlineIdentifier(IdentifierSettings(remove_mean=remove))
        for t in range(count):
            step = identifier.update(y[t] + 0.3, u[t - 1] if t else 0.0)
        model = identifier.model(2)
        errors[remove] = np.max(np.abs(np.concatenate([model.a - [1.84, -0.94], model.b - [0.5, -0.5]])))
        if remove:
            assert step.mean_estimate == pytest.approx(0.3 + np.mean(y), abs=1e-12)
    assert errors[True] < 0.01
    assert errors[False] > 3 * errors[True]


def test_advance_takes_the_same_path_as_update():
    """advance() (the controller's call) and update() (the public one, which builds its step
    on top of advance) stay one path: fed the same samples, with a variance step and
    dead-zone samples, both identifiers report the same residuals, means, events and order
    and end with the same models, bit for bit. (This guards against the two drifting apart;
    that the controller's call behaves as before session 15 was checked against 27829ad's
    code by a review, on 3000 samples with order floors and each detector switched off.)"""
    rng = np.random.default_rng(8)
    count = 1200
    u = rng.standard_normal(count)
    noise = 0.01 * rng.standard_normal(count)
    noise[800:] *= 5.0
    y = np.zeros(count)
    for t in range(2, count):
        y[t] = 1.84 * y[t - 1] - 0.94 * y[t - 2] + 0.5 * u[t - 1] - 0.5 * u[t - 2] + noise[t] + 0.1
    settings = IdentifierSettings(max_order=6)
    updated, advanced = OnlineIdentifier(settings), OnlineIdentifier(settings)
    kinds = set()
    for t in range(count):
        adapt = t % 7 != 3
        step = updated.update(y[t], u[t - 1] if t else 0.0, adapt)
        residual, mean, events = advanced.advance(y[t], u[t - 1] if t else 0.0, adapt)
        assert (residual, mean) == (step.residual, step.mean_estimate)
        assert [(e.kind, e.sample) for e in events] == [(e.kind, e.sample) for e in step.events]
        assert (advanced.order, advanced.frozen, advanced.sample) == (step.order, step.frozen,
                                                                       step.sample)
        kinds.update(e.kind for e in events)
    assert "variance_change" in kinds  # the events path was exercised
    for order in range(1, 7):
        a1, b1 = updated.estimator.parameters(order)
        a2, b2 = advanced.estimator.parameters(order)
        assert np.array_equal(a1, a2) and np.array_equal(b1, b2)


def test_detectors_raise_no_alarm_in_their_warm_up():
    """``detector_warmup`` (120): after the cold start and after a covariance reset the
    detectors fill their windows but do not alarm. The same step that is caught within a
    few samples once they are armed is then reported at the first armed sample at the
    earliest (its windows still differ there) or not at all (they no longer do)."""
    warmup = IdentifierSettings().detector_warmup
    armed = _alarms_after_a_noise_step(300)
    assert armed and 300 <= armed[0] <= 340
    cold = _alarms_after_a_noise_step(80)
    assert cold and min(cold) == warmup + 1  # the first sample is sample 1
    plain = _alarms_after_a_noise_step(620)
    assert plain and 620 <= plain[0] <= 660
    reset = _alarms_after_a_noise_step(620, reset_at=600)
    assert all(sample > 600 + warmup for sample in reset)
    rearmed = _alarms_after_a_noise_step(760, reset_at=600)  # after the reset's warm-up
    assert rearmed and 760 <= rearmed[0] <= 800
