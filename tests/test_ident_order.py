"""Order determination on simulated ARX processes of known order, and steps 7-8 vs batch losses.

The processes look like the CMM's velocity-command -> acceleration path: lightly
damped modes and a zero at z = 1 (no static gain), 400 Hz, white input, noise.
"""

import numpy as np
import pytest

from cmmvib.ident import IdentifierSettings, OnlineIdentifier


def _mode(frequency_hz, radius, sample_rate_hz=400.0):
    angle = 2 * np.pi * frequency_hz / sample_rate_hz
    return np.array([1.0, -2 * radius * np.cos(angle), radius * radius])


def _simulate(segments, seed, noise=0.01):
    """segments: list of (samples, denominator polynomial, numerator without the (1 - z^-1))."""
    rng = np.random.default_rng(seed)
    count = sum(length for length, _, _ in segments)
    u = rng.standard_normal(count)
    e = noise * rng.standard_normal(count)
    y = np.zeros(count)
    t = 0
    for length, denominator, numerator in segments:
        a = -denominator[1:]
        b = np.zeros(a.size)
        full = np.convolve([1.0, -1.0], numerator)
        b[: full.size] = full[: a.size]
        for _ in range(length):
            value = e[t]
            for lag in range(1, a.size + 1):
                if t - lag >= 0:
                    value += a[lag - 1] * y[t - lag] + b[lag - 1] * u[t - lag]
            y[t] = value
            t += 1
    return y, u


ONE_MODE = _mode(20.0, 0.97)
TWO_MODES = np.convolve(_mode(20.0, 0.97), _mode(31.0, 0.96))


def _orders(y, u, settings=None):
    identifier = OnlineIdentifier(settings or IdentifierSettings())
    orders = np.empty(y.size, dtype=int)
    for t in range(y.size):
        orders[t] = identifier.update(y[t], u[t - 1] if t else 0.0).order
    return orders


def test_one_mode_settles_on_order_two_and_false_change_rate():
    y, u = _simulate([(6000, ONE_MODE, [0.5])], seed=1)
    orders = _orders(y, u)
    settled = orders[600:]  # after five order windows
    assert np.bincount(settled).argmax() == 2
    share = np.mean(settled == 2)
    changes = np.count_nonzero(np.diff(settled))
    rate_per_1000 = 1000.0 * changes / settled.size
    print(f"one mode: order 2 for {share:.1%} of samples, {rate_per_1000:.2f} false changes per 1000")
    assert share >= 0.9
    assert rate_per_1000 <= 5.0


def test_two_modes_settle_on_order_four():
    y, u = _simulate([(4000, TWO_MODES, [0.5, 0.2])], seed=2)
    orders = _orders(y, u)
    settled = orders[600:]
    assert np.bincount(settled).argmax() == 4
    assert np.mean(settled == 4) >= 0.9


def test_follows_an_abrupt_change_from_two_to_four_modes():
    """A higher order is accepted within 60 samples (0.15 s) of the change; the
    mixed old/new data then favour orders above 4 for a few hundred samples, and
    from 600 samples (1.5 s, five windows) on the order is 4 in >= 95 % of samples."""
    switch = 3000
    delays = []
    for seed in (3, 4, 5):
        y, u = _simulate([(switch, ONE_MODE, [0.5]), (2000, TWO_MODES, [0.5, 0.2])], seed=seed)
        orders = _orders(y, u)
        after = orders[switch:]
        delay = int(np.argmax(after >= 4))
        assert after[delay] >= 4
        delays.append(delay)
        assert np.mean(after[600:] == 4) >= 0.95
    print(f"2 -> 4 modes: order >= 4 accepted after {delays} samples")
    assert max(delays) <= 60


def test_windowed_residual_sums_are_batch_loss_differences_without_forgetting():
    """With lambda = 1, R_k(t) = J_k(t) - J_k(0) (step 7), so R_k(t, N) = J_k(t) - J_k(t - N)."""
    y, u = _simulate([(700, TWO_MODES, [0.5, 0.2])], seed=6)
    settings = IdentifierSettings(forgetting_factor=1.0, remove_mean=False, max_order=5)
    identifier = OnlineIdentifier(settings)
    losses = []
    window = settings.order_window
    for t in range(y.size):
        identifier.update(y[t], u[t - 1] if t else 0.0)
        losses.append(identifier.estimator.losses())
        count = t + 1
        if count in (130, 400, 700):
            sums = identifier.selector.windowed_sums(count)
            for order in range(1, settings.max_order + 1):
                value, samples = sums[order]
                c = count - order
                expected = losses[c - 1][order] - (losses[c - window - 1][order] if c > window else settings.initial_covariance ** -1)
                assert samples == min(c, window)
                assert np.isclose(value, expected, rtol=1e-7, atol=1e-12)


def _batch_losses(y, u, max_order, forgetting, rho):
    """J_k(t), t = 0..T, k = 0..max_order: the weighted, regularised least-squares loss of
    y(t - n + k) on its ARX(k, k-1) regressors over the first t rows (numpy lstsq), with the
    zero padding and the prior lambda^t / rho (|theta|^2 + 1) of the identifier."""
    n, count = max_order, y.size
    padded_y, padded_u = np.concatenate([np.zeros(n), y]), np.concatenate([np.zeros(n), u])
    phi = np.zeros((count, 2 * n + 1))  # [y(t-n), u(t-n), ..., y(t-1), u(t-1), y(t)]
    for k in range(n):
        phi[:, 2 * k] = padded_y[k:k + count]
        phi[:, 2 * k + 1] = padded_u[k:k + count]
    phi[:, 2 * n] = y
    losses = np.full((count + 1, n + 1), 1.0 / rho)
    for t in range(1, count + 1):
        root = np.sqrt(forgetting ** np.arange(t - 1, -1, -1, dtype=float))
        prior = forgetting ** t / rho
        for k in range(n + 1):
            column = 2 * k
            matrix = np.vstack([root[:, None] * phi[:t, :column], np.sqrt(prior) * np.eye(column)])
            target = np.concatenate([root * phi[:t, column], np.zeros(column)])
            theta = np.linalg.lstsq(matrix, target, rcond=None)[0]
            losses[t, k] = np.sum((target - matrix @ theta) ** 2) + prior
    return losses


def test_windowed_residual_sums_with_forgetting_sum_the_batch_loss_increments():
    """Step 7 with lambda < 1: each sample adds lambda f^2 / alpha = J_k(t) - lambda J_k(t - 1)
    to R_k, so R_k(c, N) is the sum of those batch-loss increments over the window's samples.
    (With lambda = 1 the test above cannot see the lambda of step 7: a version without it
    passed every test.)"""
    forgetting, window, max_order = 0.99, 40, 3
    y, u = _simulate([(300, ONE_MODE, [0.5])], seed=10)
    settings = IdentifierSettings(forgetting_factor=forgetting, remove_mean=False,
                                  max_order=max_order, order_window=window, initial_covariance=1e4,
                                  covariance_limit=1e12)
    losses = _batch_losses(y, u, max_order, forgetting, settings.initial_covariance)
    increments = losses[1:] - forgetting * losses[:-1]  # row c - 1: the increment of sample c
    identifier = OnlineIdentifier(settings)
    checked = 0
    for t in range(y.size):
        identifier.update(y[t], u[t - 1] if t else 0.0)
        count = t + 1
        sums = identifier.selector.windowed_sums(count)
        for order in range(1, max_order + 1):
            c = count - order
            if c < 1:
                assert sums[order] is None
                continue
            value, samples = sums[order]
            assert samples == min(c, window)
            expected = np.sum(increments[max(c - window, 0):c, order])
            assert value == pytest.approx(expected, rel=1e-7, abs=1e-12), (count, order)
            checked += 1
    assert checked > 800


def test_f_statistic_degrees_of_freedom_and_candidate_against_scipy():
    """Steps 8-9 recomputed from the windowed sums: F_{k,n} with (2 (n - k), min(t - n,
    N) - 2 n) degrees of freedom, the critical value from scipy's F quantile at the
    configured confidence, and the candidate as the first k whose F is not significant.
    From the first sample on: before the window is full the sums hold t - n samples."""
    from scipy.stats import f as f_distribution

    y, u = _simulate([(3000, ONE_MODE, [0.5]), (1500, TWO_MODES, [0.5, 0.2])], seed=7)
    for confidence in (0.99, 0.9):
        settings = IdentifierSettings(order_confidence=confidence)
        identifier = OnlineIdentifier(settings)
        n, window = settings.max_order, settings.order_window
        checked, early, candidates = 0, 0, set()
        for t in range(y.size):
            identifier.update(y[t], u[t - 1] if t else 0.0)
            count = t + 1
            if count > 2 * window and t % 7:
                continue
            result = identifier.selector.test()
            if count - n < 1:
                assert result.candidate is None
                continue
            sums = identifier.selector.windowed_sums()
            r_high, samples = sums[n]
            assert samples == min(count - n, window)
            df2 = samples - 2 * n
            if df2 < 1:
                assert result.candidate is None
                continue
            early += samples < window
            expected = None
            for low in range(1, n):
                df1 = 2 * (n - low)
                statistic = (sums[low][0] - r_high) / df1 / (r_high / df2)
                threshold = f_distribution.ppf(confidence, df1, df2)
                if statistic <= threshold:
                    expected = (low, statistic, threshold)
                    break
            if expected is None:
                expected = (n, statistic, threshold)
            assert result.candidate == expected[0]
            assert np.isclose(result.statistic, expected[1], rtol=1e-9)
            assert np.isclose(result.threshold, expected[2], rtol=1e-12)
            checked += 1
            candidates.add(result.candidate)
        assert checked > 400 and early > 50
        assert len(candidates) >= 2  # both a low and a high candidate were tested


def test_a_first_order_process_settles_on_order_one():
    """Order 1 is a candidate like any other (a first-order lag, ARX(1, 0))."""
    rng = np.random.default_rng(8)
    count = 3000
    u = rng.standard_normal(count)
    y = np.zeros(count)
    for t in range(1, count):
        y[t] = 0.8 * y[t - 1] + 0.5 * u[t - 1] + 0.01 * rng.standard_normal()
    orders = _orders(y, u, IdentifierSettings(remove_mean=False))
    assert np.all(orders[-1000:] == 1)


def test_samples_without_adaptation_do_not_enter_the_order_test():
    """``adapt=False`` (a dead zone): the windowed sums and the N_f count stand still."""
    y, u = _simulate([(600, ONE_MODE, [0.5])], seed=9)
    identifier = OnlineIdentifier(IdentifierSettings())
    for t in range(400):
        identifier.update(y[t], u[t - 1])
    selector = identifier.selector
    before = (selector.count, selector.windowed_sums(), selector.pending, selector.pending_count)
    for t in range(400, 600):
        identifier.update(y[t], u[t - 1], adapt=False)
    assert (selector.count, selector.windowed_sums(), selector.pending,
            selector.pending_count) == before


def test_an_order_change_needs_n_f_consecutive_proposals():
    """The N_f rule driven by scripted test outcomes: an order changes at the N_f-th
    consecutive proposal of the same candidate, and any other outcome in between
    (another candidate, the current order, no test) starts the count again."""
    from cmmvib.ident.order import OrderSelector, OrderTest

    script = [4, 4, 5, 4, 4, None, 4, 4, 2, 4, 4, 4, 6, 6, 6]
    expected = {1: [(0, 4), (2, 5), (3, 4), (8, 2), (9, 4), (12, 6)],
                2: [(1, 4), (13, 6)],
                3: [(11, 4), (14, 6)]}
    for confirmations, changes_expected in expected.items():
        selector = OrderSelector(max_order=8, window=120, confidence=0.99, initial_order=2,
                                 confirmations=confirmations, sample_time_s=0.0025)
        outcomes = iter(script)
        selector.test = lambda: OrderTest(next(outcomes), 1.0, 2.0)
        changes = []
        for sample in range(len(script)):
            event = selector.decide(sample)
            if event is not None:
                assert event.kind == "order_change" and event.time_s == sample * 0.0025
                changes.append((sample, event.order))
        assert changes == changes_expected
        assert selector.order == 6
