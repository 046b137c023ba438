"""The multiple-model UDU^T identifier against batch least squares (numpy.linalg.lstsq)."""

import numpy as np
import pytest

from cmmvib.ident import IdentifierSettings, OnlineIdentifier

MAX_ORDER = 4
RHO = 1.0e4


def _data(count, seed):
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(count)
    y = np.zeros(count)
    for t in range(count):
        past = [y[t - i] if t - i >= 0 else 0.0 for i in (1, 2, 3)]
        inputs = [u[t - i] if t - i >= 0 else 0.0 for i in (1, 2, 3)]
        y[t] = 1.6 * past[0] - 0.89 * past[1] + 0.1 * past[2] + 0.5 * inputs[0] - 0.3 * inputs[1] \
            + 0.05 * inputs[2] + 0.05 * rng.standard_normal()
    return y, u


def _regressors(y, u, max_order):
    """phi(t) = [y(t-n), u(t-n), ..., y(t-1), u(t-1), y(t)], zero before the first sample."""
    rows = []
    for t in range(y.size):
        row = []
        for lag in range(max_order, 0, -1):
            row += [y[t - lag] if t - lag >= 0 else 0.0, u[t - lag] if t - lag >= 0 else 0.0]
        row.append(y[t])
        rows.append(row)
    return np.array(rows)


def _batch(phi, count, order, forgetting):
    """Regularised weighted LS of column 2*order on the columns before it, with lstsq."""
    weights = forgetting ** np.arange(count - 1, -1, -1, dtype=float)
    prior = forgetting ** count / RHO
    target = 2 * order
    regressors = phi[:count, :target]
    root = np.sqrt(weights)[:, None]
    matrix = np.vstack([root * regressors, np.sqrt(prior) * np.eye(target)])
    rhs = np.concatenate([root[:, 0] * phi[:count, target], np.zeros(target)])
    theta = np.linalg.lstsq(matrix, rhs, rcond=None)[0]
    loss = float(np.sum((rhs - matrix @ theta) ** 2) + prior)  # prior on the target's 1 as well
    return theta, loss


def _run(y, u, forgetting, instants):
    identifier = OnlineIdentifier(IdentifierSettings(
        max_order=MAX_ORDER, forgetting_factor=forgetting, initial_covariance=RHO,
        covariance_limit=1e12, remove_mean=False,
    ))
    snapshots = {}
    for t in range(y.size):
        identifier.update(y[t], u[t - 1] if t else 0.0)
        if t + 1 in instants:
            unit, diagonal = identifier.estimator.factors()
            snapshots[t + 1] = (identifier.models(), unit, diagonal)
    return snapshots


@pytest.mark.parametrize("forgetting", [1.0, 0.97])
def test_every_order_equals_batch_least_squares_at_many_instants(forgetting):
    y, u = _data(1500, seed=11)
    phi = _regressors(y, u, MAX_ORDER)
    instants = [12, 30, 75, 160, 400, 777, 1100, 1500]
    snapshots = _run(y, u, forgetting, set(instants))
    for count in instants:
        models, unit, diagonal = snapshots[count]
        for model in models:
            theta, loss = _batch(phi, count, model.order, forgetting)
            # theta holds [y(s-k) coefficient, u(s-k) coefficient, ..., y(s-1), u(s-1)].
            a_batch = theta[0::2][::-1]
            b_batch = theta[1::2][::-1]
            scale = np.max(np.abs(theta))
            assert np.max(np.abs(model.a - a_batch)) <= 1e-8 * scale, (count, model.order)
            assert np.max(np.abs(model.b - b_batch)) <= 1e-8 * scale, (count, model.order)
            # D holds the reciprocal losses: 1 / D_2k,2k is the residual sum of squares.
            assert model.loss == pytest.approx(loss, rel=1e-8)
            assert 1.0 / diagonal[2 * model.order, 2 * model.order] == pytest.approx(loss, rel=1e-8)


@pytest.mark.parametrize("forgetting", [1.0, 0.97])
def test_udut_rebuilds_the_inverse_information_matrix(forgetting):
    y, u = _data(600, seed=5)
    phi = _regressors(y, u, MAX_ORDER)
    instants = [40, 250, 600]
    snapshots = _run(y, u, forgetting, set(instants))
    for count in instants:
        _, unit, diagonal = snapshots[count]
        assert np.allclose(np.tril(unit, -1), 0.0) and np.allclose(np.diag(unit), 1.0)
        weights = forgetting ** np.arange(count - 1, -1, -1, dtype=float)
        information = (phi[:count].T * weights) @ phi[:count] + forgetting ** count / RHO * np.eye(phi.shape[1])
        rebuilt = unit @ diagonal @ unit.T
        assert np.max(np.abs(rebuilt @ information - np.eye(phi.shape[1]))) < 1e-8
        assert np.all(np.diag(diagonal) > 0.0)


def test_losses_never_increase_with_order():
    """With lambda = 1, order k+1 at t and order k at t+1 see the same outputs (the
    k-th column lags one sample more), and the models are nested: J_{k+1}(t) <= J_k(t+1)."""
    y, u = _data(800, seed=3)
    identifier = OnlineIdentifier(IdentifierSettings(
        max_order=MAX_ORDER, forgetting_factor=1.0, initial_covariance=RHO, remove_mean=False,
    ))
    history = []
    for t in range(y.size):
        identifier.update(y[t], u[t - 1] if t else 0.0)
        history.append(identifier.estimator.losses())
    history = np.array(history)
    for order in range(0, MAX_ORDER):
        lower_next = history[1:, order]
        higher_now = history[:-1, order + 1]
        assert np.all(higher_now <= lower_next * (1 + 1e-12))


def test_a_covariance_reset_keeps_every_estimate_and_sets_d():
    """``reset_covariance`` (the supervisor's reaction to an abrupt change) sets D = rho I
    and keeps U, so every order's parameters are those before the reset."""
    y, u = _data(400, seed=11)
    identifier = OnlineIdentifier(IdentifierSettings(
        max_order=MAX_ORDER, initial_covariance=RHO, covariance_limit=1e12, remove_mean=False))
    for t in range(y.size):
        identifier.update(y[t], u[t - 1] if t else 0.0)
    before = identifier.models()
    unit_before, _ = identifier.estimator.factors()
    identifier.reset_covariance()
    unit_after, diagonal = identifier.estimator.factors()
    np.testing.assert_array_equal(unit_after, unit_before)
    np.testing.assert_array_equal(diagonal, RHO * np.eye(diagonal.shape[0]))
    for order, model in enumerate(identifier.models(), start=1):
        np.testing.assert_array_equal(model.a, before[order - 1].a)
        np.testing.assert_array_equal(model.b, before[order - 1].b)
        assert np.any(model.a != 0.0)


@pytest.mark.parametrize("forgetting", [1.0, 0.99])
def test_every_order_and_its_residual_equal_batch_least_squares_at_every_sample(forgetting):
    """At every sample t, not only at a few instants: each order's parameters are the
    weighted batch fit of the first t rows, and its a-priori residual f_2k(t) is the error on
    row t of the batch fit of the rows before it. The highest order's is
    ``IdentificationStep.residual``, the signal of the abrupt-change detectors (a version
    that passed them order n_max - 1's residual passed every other test)."""
    y, u = _data(300, seed=21)
    phi = _regressors(y, u, MAX_ORDER)
    identifier = OnlineIdentifier(IdentifierSettings(
        max_order=MAX_ORDER, forgetting_factor=forgetting, initial_covariance=RHO,
        covariance_limit=1e12, remove_mean=False,
    ))
    errors = []
    update = identifier.estimator.update

    def recording(regressor, adapt=True):
        outcome = update(regressor, adapt)
        errors.append(list(outcome.prediction_errors))
        return outcome

    identifier.estimator.update = recording
    size = np.max(np.abs(phi))
    before = {order: np.zeros(2 * order) for order in range(1, MAX_ORDER + 1)}  # the prior's
    for t in range(y.size):
        step = identifier.update(y[t], u[t - 1] if t else 0.0)
        for model in step.models:
            order = model.order
            expected_error = phi[t, 2 * order] - phi[t, :2 * order] @ before[order]
            assert errors[t][2 * order] == pytest.approx(expected_error, abs=1e-9 * size), (t, order)
            if order == MAX_ORDER:
                assert step.residual == pytest.approx(expected_error, abs=1e-9 * size), t
            theta, _ = _batch(phi, t + 1, order, forgetting)
            scale = np.max(np.abs(theta))
            assert np.max(np.abs(model.a - theta[0::2][::-1])) <= 1e-8 * scale, (t, order)
            assert np.max(np.abs(model.b - theta[1::2][::-1])) <= 1e-8 * scale, (t, order)
            before[order] = theta
