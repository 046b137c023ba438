"""Boundedness: the identifiability freeze against covariance wind-up.

With forgetting, a direction the data do not excite has its D entry divided by
lambda every sample (wind-up, 0.99^-1e6 overflows). An update whose tentative D
would exceed ``covariance_limit`` is rejected; a rejected update changes nothing,
so with constant data the state is a fixed point from the first rejection on:
if two consecutive states and inputs are identical, every later one is (the
update is a deterministic function of state and input), which proves the
million-update claim from a short run. ``benchmarks/bench_ident.py --million``
runs the full million as well.
"""

import math

import numpy as np

from cmmvib.ident import IdentifierSettings, OnlineIdentifier


def _state(identifier):
    return (
        [list(column) for column in identifier.estimator.columns],
        list(identifier.estimator.diagonal),
        identifier.mean_estimator.mean,
    )


def test_constant_input_without_noise_freezes_and_stays_a_fixed_point():
    settings = IdentifierSettings(forgetting_factor=0.99)
    identifier = OnlineIdentifier(settings)
    events = []
    # A steady state: constant input, constant output (no noise).
    for _ in range(5000):
        step = identifier.update(0.7, 2.0)
        events += step.events
        diagonal = identifier.estimator.diagonal
        assert all(0.0 < value <= settings.covariance_limit for value in diagonal)
        assert all(math.isfinite(value) for column in identifier.estimator.columns for value in column)
    assert any(event.kind == "identifiability_lost" for event in events)
    assert step.frozen
    before = _state(identifier)
    identifier.update(0.7, 2.0)
    assert _state(identifier) == before  # fixed point: all later updates give this state


def test_wind_up_grows_d_geometrically_when_nothing_excites_it():
    """The failure the limit prevents: D_jj multiplies by 1/lambda per sample."""
    settings = IdentifierSettings(forgetting_factor=0.9, covariance_limit=1e300)
    identifier = OnlineIdentifier(settings)
    growth = []
    for _ in range(400):
        before = max(identifier.estimator.diagonal)
        step = identifier.update(0.0, 0.0)
        growth.append(max(identifier.estimator.diagonal) / before)
    assert not step.frozen
    assert np.allclose(growth, 1 / 0.9, rtol=1e-12)


def test_estimation_resumes_when_excitation_returns():
    rng = np.random.default_rng(0)
    identifier = OnlineIdentifier(IdentifierSettings(max_order=4))
    kinds = []
    for _ in range(4000):
        kinds += [event.kind for event in identifier.update(0.0, 1.0).events]
    assert "identifiability_lost" in kinds
    y = [0.0, 0.0]
    u = [0.0, 0.0]
    for t in range(3000):
        u.append(rng.standard_normal())
        y.append(1.84 * y[-1] - 0.94 * y[-2] + 0.5 * u[-2] - 0.5 * u[-3] + 0.01 * rng.standard_normal())
        step = identifier.update(y[-1], u[-2])
        kinds += [event.kind for event in step.events]
    assert "identifiability_restored" in kinds
    assert not step.frozen
    model = identifier.model(2)
    assert np.allclose(model.a, [1.84, -0.94], atol=0.02)
    assert np.allclose(model.b, [0.5, -0.5], atol=0.02)


def test_badly_scaled_data_stay_finite_and_positive():
    rng = np.random.default_rng(1)
    settings = IdentifierSettings()
    identifier = OnlineIdentifier(settings)
    for t in range(20_000):
        u = 1e4 * rng.standard_normal() if t % 2000 < 1000 else 3e3
        y = 1e-5 * rng.standard_normal() + (1e3 if t % 5000 == 0 else 0.0)
        step = identifier.update(y, u)
        assert math.isfinite(step.residual)
    diagonal = identifier.estimator.diagonal
    assert all(0.0 < value <= settings.covariance_limit for value in diagonal)
    assert all(math.isfinite(value) for column in identifier.estimator.columns for value in column)
    assert all(math.isfinite(value) for model in step.models for value in [*model.a, *model.b, model.loss])


def test_samples_without_adaptation_neither_lift_nor_raise_the_freeze():
    """``adapt=False`` only evaluates a sample (no update, so nothing is rejected): while
    frozen it keeps the freeze and reports no ``identifiability_restored``, and the next
    adapting sample of the same data is still rejected, without a second
    ``identifiability_lost``. (Without the ``adapt`` condition on the state change, every
    such sample reported the estimation resumed, and no test saw it.)"""
    identifier = OnlineIdentifier(IdentifierSettings(max_order=2))
    kinds = []
    for _ in range(3000):
        kinds += [event.kind for event in identifier.update(0.7, 2.0).events]
    assert identifier.frozen and kinds.count("identifiability_lost") == 1
    identifiability = ("identifiability_lost", "identifiability_restored")
    for adapt in (False, False, False, True, False, True):
        step = identifier.update(0.7, 2.0, adapt=adapt)
        assert step.frozen and identifier.frozen
        assert [event.kind for event in step.events if event.kind in identifiability] == []
