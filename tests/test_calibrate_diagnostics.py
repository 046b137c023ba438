"""Residual diagnostics against direct numpy/scipy computations and analytic results on known signals;
the effect library's discrete pieces against independent implementations."""

import numpy as np
import pytest
import scipy.signal
import scipy.stats

from cmmvib.calibrate import diagnostics as dg
from cmmvib.calibrate.effects import (CommandDelay, backlash_command, mode_filter,
                                      travel_direction, validate_effect)
from cmmvib.cosim.master import Master
from cmmvib.cosim.slave import PythonSlave, Variable


def _ar1(n, phi, seed):
    rng = np.random.default_rng(seed)
    return scipy.signal.lfilter([1.0], [1.0, -phi], rng.standard_normal(n))


def test_autocorrelation_equals_the_direct_sum_and_the_ar1_law():
    x = _ar1(20000, 0.8, 1)
    rho = dg.autocorrelation(x, 10)
    xc = x - x.mean()
    direct = np.array([np.dot(xc[: xc.size - k], xc[k:]) for k in range(11)]) / np.dot(xc, xc)
    np.testing.assert_allclose(rho, direct, atol=1e-12)
    np.testing.assert_allclose(rho[1:6], 0.8 ** np.arange(1, 6), atol=0.03)


def test_whiteness_test_rejects_white_noise_at_its_level_and_finds_colour():
    rejected = sum(dg.ljung_box(np.random.default_rng(s).standard_normal(2000), 50)[1] < 0.01
                   for s in range(300))
    # binomial(300, 0.01): P(more than 9) < 0.1 %
    assert rejected <= 9
    x = np.random.default_rng(5).standard_normal(4000)
    q, p = dg.ljung_box(x, 20)
    rho = dg.autocorrelation(x, 20)[1:]
    n = x.size
    assert q == pytest.approx(n * (n + 2) * sum(rho[k - 1] ** 2 / (n - k) for k in range(1, 21)))
    assert p == pytest.approx(scipy.stats.chi2.sf(q, 20))
    assert dg.ljung_box(_ar1(4000, 0.3, 2), 20)[1] < 1e-6
    assert dg.correlation_band(4000) == pytest.approx(2.5758293 / np.sqrt(4000), rel=1e-6)


def test_cross_correlation_finds_the_delay_and_matches_numpy():
    rng = np.random.default_rng(3)
    u = rng.standard_normal(5000)
    r = np.roll(u, 7) * 0.5 + 0.1 * rng.standard_normal(5000)
    r[:7] = 0.0
    lags, rho = dg.cross_correlation(r, u, 20)
    assert lags[np.argmax(rho)] == 7
    rc, uc = r - r.mean(), u - u.mean()
    full = np.correlate(rc, uc, mode="full") / (r.size * rc.std() * uc.std())
    np.testing.assert_allclose(rho, full[r.size - 1 - 20: r.size + 20], atol=1e-10)


def test_spectrum_parseval_and_peaks_at_the_sinusoids_only():
    fs = 400.0
    t = np.arange(8000) / fs
    rng = np.random.default_rng(4)
    x = 0.05 * np.sin(2 * np.pi * 13.7 * t) + 0.03 * np.sin(2 * np.pi * 41.2 * t + 1.0) \
        + 0.01 * rng.standard_normal(t.size)
    f, psd, segments = dg.spectrum(x, fs)
    assert np.sum(psd) * (f[1] - f[0]) == pytest.approx(np.var(x), rel=0.05)
    peaks = dg.spectral_peaks(f, psd, segments)
    found = sorted(p["frequency_hz"] for p in peaks)
    assert len(found) == 2
    assert found[0] == pytest.approx(13.7, abs=0.2) and found[1] == pytest.approx(41.2, abs=0.2)
    # white noise: the Bonferroni threshold keeps false peaks rare (at most 1 in 20 records)
    false = 0
    for seed in range(20):
        noise = np.random.default_rng(100 + seed).standard_normal(8000)
        false += len(dg.spectral_peaks(*dg.spectrum(noise, fs)))
    assert false <= 1


def test_correlation_test_matches_pearson_and_bartletts_variance():
    n = 20000
    a, b = _ar1(n, 0.9, 6), _ar1(n, 0.9, 7)
    c = dg.correlation_test(a, b)
    assert c["r"] == pytest.approx(np.corrcoef(a, b)[0, 1], abs=1e-12)
    # two independent AR(1) with phi = 0.9: var(r) = (1 + phi^2) / (1 - phi^2) / N
    expected = 2.5758293 * np.sqrt((1 + 0.81) / (1 - 0.81) / n)
    assert c["bound"] == pytest.approx(expected, rel=0.15)
    white = dg.correlation_test(np.random.default_rng(8).standard_normal(n),
                                np.random.default_rng(9).standard_normal(n))
    assert white["bound"] == pytest.approx(2.5758293 / np.sqrt(n), rel=0.1)
    linked = dg.correlation_test(a + 0.5 * b, b)
    assert linked["significant"]


def test_correlation_test_keeps_its_level_for_a_slow_regressor_and_an_oscillating_residual():
    # (review: Bartlett's sum cut off at the last lag went negative, so the bound fell to
    # its floor, 2e-8, and an AR(1) residual with phi = -0.9 against an independent random
    # walk, the kind of slow regressor the position is, was "significant" in 11 % of 300
    # trials at the 99 % level; with the triangular lag window 0.7 %)
    rng = np.random.default_rng(1)
    n, trials = 4000, 200
    significant = 0
    for _ in range(trials):
        residual = scipy.signal.lfilter([1.0], [1.0, 0.9], rng.standard_normal(n))
        walk = np.cumsum(rng.standard_normal(n))
        test = dg.correlation_test(residual, walk)
        assert test["bound"] > 0.1 * dg.correlation_band(n)  # never the floor
        significant += test["significant"]
    assert significant <= 0.03 * trials  # the level asks 1 %: 2 of 200, 3 sigma is 6


def test_mean_and_drift_against_least_squares():
    rng = np.random.default_rng(10)
    t = np.arange(4000) * 0.0025
    noise = 0.01 * rng.standard_normal(t.size)
    md = dg.mean_and_drift(t, 0.02 + 0.003 * t + noise)
    slope, _ = np.polyfit(t, 0.02 + 0.003 * t + noise, 1)
    assert md["drift"] == pytest.approx(slope, rel=1e-9)
    se = np.std(noise) / np.sqrt(np.sum((t - t.mean()) ** 2))
    assert md["drift_se"] == pytest.approx(se, rel=0.1)
    assert md["drift_significant"] and md["mean_significant"]
    flat = dg.mean_and_drift(t, noise)
    assert not flat["drift_significant"] and not flat["mean_significant"]


def test_mean_and_drift_standard_errors_of_coloured_noise():
    """For AR(1) noise (phi 0.9) the autocorrelation-corrected standard errors match the
    spread of the estimates over 1000 realisations, and the mean's the analytic
    sigma_x sqrt((1 + phi) / (1 - phi) / N); a zero-mean, drift-free series is flagged
    at about the test's 1 % level (without the correction: most of the time)."""
    phi, n, runs = 0.9, 4000, 1000
    t = np.arange(n) * 0.0025
    rng = np.random.default_rng(3)
    results = [dg.mean_and_drift(t, scipy.signal.lfilter([1.0], [1.0, -phi], rng.standard_normal(n)))
               for _ in range(runs)]
    means = np.array([r["mean"] for r in results])
    drifts = np.array([r["drift"] for r in results])
    analytic = np.sqrt(1.0 / (1.0 - phi ** 2) * (1.0 + phi) / (1.0 - phi) / n)
    mean_se = np.mean([r["mean_se"] for r in results])
    drift_se = np.mean([r["drift_se"] for r in results])
    print(f"mean SE {mean_se:.4f} (spread {np.std(means):.4f}, analytic {analytic:.4f}); "
          f"drift SE {drift_se:.4f} (spread {np.std(drifts):.4f})")
    assert mean_se == pytest.approx(analytic, rel=0.05)
    assert mean_se == pytest.approx(np.std(means), rel=0.1)
    assert drift_se == pytest.approx(np.std(drifts), rel=0.1)
    assert np.mean([r["mean_significant"] for r in results]) < 0.03
    assert np.mean([r["drift_significant"] for r in results]) < 0.03


def test_mode_filter_equals_the_zero_order_hold_state_space_model():
    w, wf, zeta, zf, step = 2 * np.pi * 21.2, 2 * np.pi * 50.0, 0.015, 0.7071, 0.0025
    a = np.array([[0, 1, 0, 0], [-w * w, -2 * zeta * w, 0, 0], [0, 0, 0, 1],
                  [-wf * wf * w * w, -wf * wf * 2 * zeta * w, -wf * wf, -2 * zf * wf]])
    b = np.array([[0.0], [-1.0], [0.0], [-wf * wf]])
    ad, bd, *_ = scipy.signal.cont2discrete((a, b, np.eye(4), np.zeros((4, 1))), step, "zoh")
    accel = np.random.default_rng(11).standard_normal(1500)
    x, expected = np.zeros(4), []
    for value in accel:           # the input of sample k is held over the step ending at k
        x = ad @ x + bd[:, 0] * value
        expected.append(x[2])
    num, den = mode_filter(21.2, 0.015, 50.0, 0.7071, step)
    np.testing.assert_allclose(scipy.signal.lfilter(num, den, accel), expected, atol=1e-9)


def test_travel_direction_follows_the_plants_rule():
    v = np.array([0.0, 0.002, 0.0005, -0.0005, -0.002, 0.0, 0.0009, 0.003])
    expected, d = [], 1.0
    for value in v:
        if value > 1e-3:
            d = 1.0
        elif value < -1e-3:
            d = -1.0
        expected.append(d)
    np.testing.assert_array_equal(travel_direction(v, 1e-3), expected)


def test_backlash_delays_the_move_after_a_reversal_by_gap_over_speed():
    step, speed = 0.0025, 0.05
    u = np.r_[np.zeros(10), np.full(100, 2.0), np.zeros(50), np.full(100, -2.0), np.zeros(40)]
    out = backlash_command(u, step, 0.002, speed, 1.0)
    np.testing.assert_allclose(out[:160], u[:160], atol=1e-9)        # engaged for +X
    # 2 mm at 0.1 m/s: 20 ms = 8 samples without motion after the reversal
    np.testing.assert_allclose(out[160:168], 0.0, atol=1e-9)
    np.testing.assert_allclose(out[168:260], -2.0, atol=1e-9)
    assert np.sum(out) * step * speed == pytest.approx(np.sum(u) * step * speed + 0.002)


def test_backlash_operator_equals_a_sample_by_sample_play():
    def play(u, step, gap, speed, side):
        out, half, p_in, p_out = np.empty(u.size), gap / 2, 0.0, -side * gap / 2
        for k, value in enumerate(u):
            p_in += speed * step * value
            new = min(max(p_out, p_in - half), p_in + half)
            out[k], p_out = (new - p_out) / (speed * step), new
        return out

    rng = np.random.default_rng(12)
    for _ in range(10):
        u = np.repeat(rng.choice([-2.0, 0.0, 2.0, 1.3, -0.7], size=60), rng.integers(1, 40, size=60))
        for side in (1.0, -1.0):
            gap = rng.uniform(0.0, 0.005)
            np.testing.assert_allclose(backlash_command(u, 0.0025, gap, 0.05, side),
                                       play(u, 0.0025, gap, 0.05, side), atol=1e-7)


class _Ramp(PythonSlave):
    def __init__(self):
        super().__init__("ramp", [Variable("y", "output")])

    def step(self, current_time_ns, step_ns):
        self.values[0] = (current_time_ns + step_ns) * 1e-9


class _Probe(PythonSlave):
    def __init__(self):
        super().__init__("probe", [Variable("x", "input")])
        self.seen = []

    def step(self, current_time_ns, step_ns):
        self.seen.append((current_time_ns * 1e-9, self.values[0]))


def test_command_delay_slave_shifts_its_input():
    master = Master()
    delay = CommandDelay("delay", validate_effect("command_delay", {"delay": 0.0031}), 0.00025)
    probe = _Probe()
    for slave in (_Ramp(), delay, probe):
        master.add_slave(slave, 250_000)
    master.connect("ramp.y", "delay.input")
    master.connect("delay.output", "probe.x")
    master.run(0, 100 * 250_000)
    t, x = np.array(probe.seen).T
    late = t >= 0.0031
    np.testing.assert_allclose(x[late], t[late] - 0.0031, atol=1e-12)
    np.testing.assert_allclose(x[~late], 0.0, atol=1e-12)


def test_effect_parameters_are_validated():
    with pytest.raises(KeyError, match="unknown effect 'stiction'"):
        validate_effect("stiction", {})
    with pytest.raises(ValueError, match="no parameter 'speed'"):
        validate_effect("command_delay", {"speed": 1.0})
    with pytest.raises(ValueError, match="outside"):
        validate_effect("command_delay", {"delay": -0.1})
    with pytest.raises(ValueError, match="direction must be"):
        validate_effect("missing_mode", {"direction": 0.5})


def test_parameter_standard_errors_are_ols_and_corrected_for_colour():
    """``candidates.standard_errors``: for white residuals the textbook OLS errors
    sqrt(diag(s^2 (X^T X)^-1)), s^2 = RSS / (N - p); for AR(1) residuals (phi 0.8) the
    spread of the least-squares estimates over 400 realisations, which the OLS formula
    understates by about sqrt((1 + phi) / (1 - phi)) = 3."""
    from cmmvib.calibrate.candidates import standard_errors

    n = 3000
    t = np.arange(n) * 0.0025
    x = np.column_stack([np.ones(n), t, np.sin(2 * np.pi * 3.0 * t)])
    rng = np.random.default_rng(21)
    white = 0.01 * rng.standard_normal(n)
    beta, *_ = np.linalg.lstsq(x, white, rcond=None)
    residual = white - x @ beta
    ols = np.sqrt(np.diag(np.sum(residual ** 2) / (n - 3) * np.linalg.inv(x.T @ x)))
    assert standard_errors(x, residual) == pytest.approx(ols, rel=0.1)

    estimates, reported = [], []
    for _ in range(400):
        noise = _ar1(n, 0.8, int(rng.integers(1 << 31)))
        beta, *_ = np.linalg.lstsq(x, noise, rcond=None)
        estimates.append(beta)
        reported.append(standard_errors(x, noise - x @ beta))
    spread = np.std(estimates, axis=0)
    print("SE", np.mean(reported, axis=0), "spread", spread)
    assert np.mean(reported, axis=0) == pytest.approx(spread, rel=0.15)
