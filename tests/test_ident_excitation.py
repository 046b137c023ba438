"""The excitation dead zone: the detector, and the identifier's update without adaptation."""

import numpy as np
import pytest
import scipy.signal

from cmmvib.ident import IdentifierSettings, OnlineIdentifier
from cmmvib.ident.batch import fit_arx
from cmmvib.ident.supervision import ExcitationDetector


def test_short_time_power_is_an_exponential_average_of_y_squared():
    rng = np.random.default_rng(0)
    y = np.concatenate([0.01 * rng.standard_normal(400), 0.5 * rng.standard_normal(200)])
    window = 20
    detector = ExcitationDetector(4.0, window)
    powers = []
    for value in y:
        detector.update(value, 0.0)
        powers.append(detector.power)
    # After the first window (floor learning), power follows y^2 through 1/w / (1 - (1 - 1/w) z^-1).
    k = window
    expected, _ = scipy.signal.lfilter([1 / window], [1, -(1 - 1 / window)], y[k:] ** 2,
                                       zi=[(1 - 1 / window) * powers[k - 1]])
    np.testing.assert_allclose(powers[k:], expected, rtol=1e-12)


def test_noise_is_quiet_a_burst_is_excited_and_a_reference_step_excites_at_once():
    rng = np.random.default_rng(1)
    sigma = 0.005
    detector = ExcitationDetector(4.0, 20, input_step=0.05)
    noise = [detector.update(sigma * rng.standard_normal(), 0.0) for _ in range(4000)]
    assert np.mean(noise[20:]) < 0.002  # false excitation on pure noise
    burst = [detector.update(20 * sigma * np.sin(0.3 * k), 0.0) for k in range(100)]
    assert all(burst[20:])
    # Decay back to noise: quiet again within a few windows.
    after = [detector.update(sigma * rng.standard_normal(), 0.0) for _ in range(200)]
    assert not any(after[120:])
    # A reference step excites at its own sample, before the output moves.
    assert detector.update(0.0, 2.0) is True
    assert detector.update(0.0, 2.0) is True


@pytest.mark.parametrize("ratio, window", [(1.0, 20), (4.0, 0)])
def test_bad_detector_parameters_are_rejected(ratio, window):
    with pytest.raises(ValueError, match="ratio|window"):
        ExcitationDetector(ratio, window)


def _process(rng, samples):
    u = rng.standard_normal(samples)
    y = np.zeros(samples)
    for t in range(2, samples):
        y[t] = 1.5 * y[t - 1] - 0.7 * y[t - 2] + 0.5 * u[t - 1] + 0.25 * u[t - 2] \
            + 0.01 * rng.standard_normal()
    return y, u


def test_updates_without_adaptation_keep_the_models_and_adaptation_matches_batch_ls():
    rng = np.random.default_rng(2)
    y, u = _process(rng, 1200)
    identifier = OnlineIdentifier(IdentifierSettings(max_order=3, forgetting_factor=1.0,
                                                     remove_mean=False))
    informative = np.ones(y.size, bool)
    informative[400:800] = False
    for t in range(y.size):
        if t == 400:
            before = identifier.model(2)
        step = identifier.update(y[t], u[t - 1] if t else 0.0, bool(informative[t]))
        if t == 799:
            during = identifier.model(2)
            assert np.isfinite(step.residual)
    np.testing.assert_array_equal(before.a, during.a)
    np.testing.assert_array_equal(before.b, during.b)
    # What was learnt equals batch least squares on the informative equations only, with
    # the identifier's prior (D = initial_covariance I, the regularisation 1/rho). The
    # ladder's order-n model of an order-3 estimator regresses y(t - (3 - n)) on the lags
    # before it, so the sample t an update adapts on carries the equation of y(t - 1).
    u_previous = np.concatenate([[0.0], u[:-1]])

    def lagged(x, t, lag):
        return x[t - lag] if t - lag >= 0 else 0.0

    def batch(rows_of):
        rows = [[lagged(y, t - 1, 1), lagged(y, t - 1, 2), lagged(u_previous, t - 1, 0),
                 lagged(u_previous, t - 1, 1)] for t in rows_of]
        targets = [lagged(y, t - 1, 0) for t in rows_of]
        prior = np.sqrt(1.0 / identifier.settings.initial_covariance) * np.eye(4)
        theta, *_ = np.linalg.lstsq(np.vstack([rows, prior]), np.concatenate([targets, np.zeros(4)]),
                                    rcond=None)
        return theta

    theta = batch(np.flatnonzero(informative))
    final = identifier.model(2)
    np.testing.assert_allclose(final.a, theta[:2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(final.b, theta[2:], rtol=0, atol=1e-9)
    # and not least squares on every equation (an identifier that learnt in the window anyway)
    everything = batch(np.arange(y.size))
    assert np.max(np.abs(np.concatenate([final.a, final.b]) - everything)) > 1e-5


def test_saved_models_come_back_and_the_signal_history_goes_on():
    rng = np.random.default_rng(3)
    y, u = _process(rng, 600)
    identifier = OnlineIdentifier(IdentifierSettings(max_order=3))
    for t in range(300):
        identifier.update(y[t], u[t - 1] if t else 0.0)
    saved = identifier.parameter_state()
    kept = identifier.model(3)
    for t in range(300, 600):
        identifier.update(-y[t], u[t - 1])  # another "regime": the sign of the gain flips
    assert not np.allclose(identifier.model(3).b, kept.b)
    identifier.restore_parameter_state(saved)
    np.testing.assert_array_equal(identifier.model(3).a, kept.a)
    np.testing.assert_array_equal(identifier.model(3).b, kept.b)
    assert identifier.order == saved[2]


def test_batch_fit_recovers_a_known_process_and_rejects_bad_input():
    rng = np.random.default_rng(4)
    y, u = _process(rng, 3000)
    fit = fit_arx(y, u, 2)
    np.testing.assert_allclose(fit.a, [1.5, -0.7], atol=5e-3)
    np.testing.assert_allclose(fit.b, [0.5, 0.25], atol=5e-3)
    assert fit.residual_rms == pytest.approx(0.01, rel=0.1)
    with pytest.raises(ValueError, match="equal length"):
        fit_arx(y, u[:-1], 2)
    with pytest.raises(ValueError, match="finite"):
        fit_arx(np.r_[y[:-1], np.nan], u, 2)


def test_input_rule_alone_adapts_only_in_a_window_after_each_step():
    rng = np.random.default_rng(8)
    detector = ExcitationDetector(0.0, 20, input_step=0.05, hold=200)
    reference = np.zeros(2000)
    reference[300:1300] = 2.0  # a move: steps at 300 and 1300
    excited = np.array([detector.update(0.5 * rng.standard_normal(), r) for r in reference])
    expected = np.zeros(2000, bool)
    expected[300:500] = True
    expected[1300:1500] = True
    np.testing.assert_array_equal(excited, expected)  # large output alone never excites
