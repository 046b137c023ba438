"""The time-varying Kalman filter against python-control's steady-state estimator."""

import control
import numpy as np
import pytest

from cmmvib.controller.kalman import KalmanFilter
from cmmvib.controller.state_space import ArxStateSpace, arx_to_state_space


def _model():
    # A 17 Hz, 1.5 % damped mode at 400 Hz plus one real pole, ARX(3, 2).
    w = 2 * np.pi * 17 / 400
    r = np.exp(-0.015 * w)
    poly = np.convolve([1.0, -2 * r * np.cos(w), r * r], [1.0, -0.5])
    return arx_to_state_space(-poly[1:], [0.3, -0.1, 0.05], sample_time_s=0.0025)


def test_gain_and_covariance_converge_to_dlqe():
    model = _model()
    q, r = 1e-3, 1e-2
    kalman = KalmanFilter(model.order, q, r, initial_covariance=10.0)
    rng = np.random.default_rng(1)
    for _ in range(3000):
        update = kalman.measurement_update(model, rng.normal())
        kalman.time_update(model, rng.normal())
    n = model.order
    L, P, _ = control.dlqe(model.A, np.eye(n), model.C.reshape(1, -1), q * np.eye(n), [[r]])
    # python-control's L is the predictor gain A K and P the prior covariance.
    np.testing.assert_allclose(model.A @ update.gain, np.ravel(L), rtol=1e-6)
    np.testing.assert_allclose(kalman.covariance, P, rtol=1e-6)


def test_a_model_not_in_canonical_form_converges_to_dlqe_and_predicts_as_its_predictor():
    """The numpy path for a general C (a similarity transform of the canonical model,
    ``canonical=False``) against python-control's dlqe for that realisation: the gain and
    the prior covariance at steady state, and then the filter's priors against dlqe's
    steady-state predictor ``x(k+1|k) = A x(k|k-1) + B u + L (y - C x(k|k-1))`` on random
    data. The innovation variance is ``C P C^T + r`` (``P[0, 0] + r`` holds only for
    ``C = e_1``)."""
    model = _model()
    T = np.array([[1.0, 0.3, 0.0], [0.2, 1.0, -0.4], [0.0, 0.5, 2.0]])
    inverse = np.linalg.inv(T)
    other = ArxStateSpace(T @ model.A @ inverse, T @ model.B, model.C @ inverse,
                          model.sample_time_s, canonical=False)
    assert abs(other.C[0] - 1.0) > 0.05 and np.any(other.C[1:] != 0.0)  # not C = e_1
    q, r = 1e-3, 1e-2
    kalman = KalmanFilter(3, q, r, initial_covariance=10.0)
    for _ in range(300):
        update = kalman.measurement_update(other, 0.0)
        kalman.time_update(other, 0.0)
    L, P, _ = control.dlqe(other.A, np.eye(3), other.C.reshape(1, -1), q * np.eye(3), [[r]])
    L = np.ravel(L)
    np.testing.assert_allclose(other.A @ update.gain, L, rtol=1e-9)
    np.testing.assert_allclose(kalman.covariance, P, rtol=1e-9)
    rng = np.random.default_rng(4)
    predicted = kalman.state.copy()
    for _ in range(50):
        y, u = rng.normal(), rng.normal()
        kalman.measurement_update(other, y)
        kalman.time_update(other, u)
        predicted = other.A @ predicted + other.B * u + L * (y - other.C @ predicted)
        np.testing.assert_allclose(kalman.state, predicted, rtol=1e-9, atol=1e-12)


def test_the_initial_covariance_and_every_restart_are_ps_identity():
    """P(0) = P_s I (P_s = ``initial_covariance``, the settings' ``covariance_reset``),
    and an order change and a cold start give P_s I of the new order again, not I: with
    P_s = 5 the first gain on the output is P_s / (P_s + r), as in section 3.2."""
    model = _model()
    r = 1e-2
    kalman = KalmanFilter(3, 1e-3, r, initial_covariance=5.0)
    np.testing.assert_array_equal(kalman.covariance, 5.0 * np.eye(3))
    assert kalman.measurement_update(model, 0.3).gain[0] == pytest.approx(5.0 / (5.0 + r),
                                                                         rel=1e-12)
    kalman.change_order(5)
    np.testing.assert_array_equal(kalman.covariance, 5.0 * np.eye(5))
    kalman.reset(2)
    np.testing.assert_array_equal(kalman.covariance, 5.0 * np.eye(2))
    np.testing.assert_array_equal(kalman.state, np.zeros(2))
    kalman.covariance = np.eye(2)
    kalman.reset()
    np.testing.assert_array_equal(kalman.covariance, 5.0 * np.eye(2))


def test_covariance_reset_restores_ps_identity_and_a_large_gain():
    model = _model()
    kalman = KalmanFilter(model.order, 1e-5, 1e-1, initial_covariance=5.0)
    for _ in range(500):
        steady = kalman.measurement_update(model, 0.0)
        kalman.time_update(model, 0.0)
    kalman.reset_covariance()
    np.testing.assert_array_equal(kalman.covariance, 5.0 * np.eye(model.order))
    after = kalman.measurement_update(model, 0.0)
    # After P = P_s I the gain on the output is P_s / (P_s + r), far above steady state.
    assert after.gain[0] == pytest.approx(5.0 / (5.0 + 1e-1), rel=1e-12)
    assert after.gain[0] > 2 * steady.gain[0]


def test_filter_tracks_the_true_state_of_a_noisy_simulation():
    model = _model()
    rng = np.random.default_rng(2)
    q, r = 1e-4, 1e-2
    kalman = KalmanFilter(model.order, q, r, initial_covariance=1.0)
    x = np.zeros(model.order)
    errors, raw = [], []
    for _ in range(4000):
        u = rng.normal()
        y = model.C @ x + np.sqrt(r) * rng.normal()
        estimate = kalman.measurement_update(model, y).state
        errors.append(estimate[0] - model.C @ x)
        raw.append(y - model.C @ x)
        kalman.time_update(model, u)
        x = model.A @ x + model.B * u + np.sqrt(q) * rng.normal(size=model.order)
    # The empirical error variance of the filtered output is the Riccati value
    # C P+ C^T, P+ = P - P C^T (C P C^T + r)^-1 C P with P from python-control.
    n = model.order
    _, P, _ = control.dlqe(model.A, np.eye(n), model.C.reshape(1, -1), q * np.eye(n), [[r]])
    c = model.C
    predicted = c @ P @ c - (c @ P @ c) ** 2 / (c @ P @ c + r)
    # 3500 samples estimate a variance to about sqrt(2 / 3500) = 2.4 %: 8 % is over three of
    # those (measured: 0.3 %).
    assert np.var(errors[500:]) == pytest.approx(predicted, rel=0.08)
    assert predicted < 0.6 * np.var(raw[500:])


def test_order_change_keeps_the_leading_state():
    kalman = KalmanFilter(3, 1e-3, 1e-2, 1.0)
    kalman.state[:] = [1.0, 2.0, 3.0]
    kalman.change_order(5)
    np.testing.assert_array_equal(kalman.state, [1.0, 2.0, 3.0, 0.0, 0.0])
    kalman.change_order(2)
    np.testing.assert_array_equal(kalman.state, [1.0, 2.0])
    assert kalman.covariance.shape == (2, 2)


@pytest.mark.parametrize("reference, v, floor, sent", [
    (1.0, 0.5, None, 1.5),             # within the D/A range: the command itself
    (9.5, 2.0, None, 10.0),            # beyond it: the D/A's 10 V
    (-9.5, -2.0, None, -10.0),
    (2.0, -0.5, (1.0, 0.06), 1.94)])   # the time-to-speed guard's clip
def test_the_time_update_uses_the_command_sent(reference, v, floor, sent):
    """PredictiveCore.apply advances the filter with the command that reaches the plant,
    after the guard's clip and the D/A's: x(k+1|k) = A x(k|k) + B u_sent, computed here
    with numpy (the washout at rest, so the correction is v). The command before the clips
    would predict a state the plant never reaches."""
    import dataclasses

    from cmmvib.controller.adaptive import PredictiveCore
    from cmmvib.controller.settings import TUNED

    model = _model()
    core = PredictiveCore(dataclasses.replace(TUNED, dac_limit_v=10.0), model.order)
    state = np.array([0.2, -0.1, 0.05])
    core.kalman.state = state
    command, _ = core.apply(model, reference, v, floor)
    assert command == pytest.approx(sent, abs=1e-12)
    np.testing.assert_allclose(core.kalman.state, model.A @ state + model.B * sent,
                               rtol=1e-12, atol=1e-15)
