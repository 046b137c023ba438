"""Order determination on simulated ARX processes of known order, and steps 7-8 vs batch losses.

The processes look like the CMM's velocity-command -> acceleration path: lightly
damped modes and a zero at z = 1 (no static gain), 400 Hz, white input, noise.
"""

import numpy as np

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
