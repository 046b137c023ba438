"""ARX(n, n-1) -> state space (eq. 7) against the difference equation itself."""

import control
import numpy as np
import pytest
import scipy.signal

from cmmvib.controller.state_space import (arx_is_stable, arx_to_state_space, project_poles,
                                           spectral_radius)


def _simulate_state_space(model, u):
    x = np.zeros(model.order)
    y = np.empty(u.size)
    for k, value in enumerate(u):
        y[k] = model.C @ x
        x = model.A @ x + model.B * value
    return y


@pytest.mark.parametrize("order", [1, 2, 5, 8])
def test_state_space_reproduces_the_arx_difference_equation(order):
    rng = np.random.default_rng(order)
    # A stable AR polynomial: roots inside the unit circle.
    roots = 0.9 * rng.uniform(0.2, 1.0, order) * np.exp(1j * rng.uniform(0, np.pi, order))
    roots = np.where(np.arange(order) % 2 == 0, roots.real, roots)
    poly = np.real(np.poly(roots))  # 1 + c_1 z^-1 + ...
    a = -poly[1:]
    b = rng.normal(size=order)
    u = rng.normal(size=300)
    model = arx_to_state_space(a, b)
    # Independent: y(t) = sum a_i y(t-i) + sum b_i u(t-i) via scipy's lfilter.
    y_reference = scipy.signal.lfilter(np.concatenate([[0.0], b]), poly, u)
    np.testing.assert_allclose(_simulate_state_space(model, u), y_reference, rtol=1e-9, atol=1e-9)
    # The poles are the roots of the AR polynomial.
    np.testing.assert_allclose(spectral_radius(model.A), np.max(np.abs(np.roots(poly))), rtol=1e-9)


def test_to_control_has_the_same_transfer_function():
    a, b = np.array([1.6, -0.8]), np.array([0.5, 0.2])
    system = arx_to_state_space(a, b, sample_time_s=0.0025).to_control()
    assert system.dt == 0.0025
    tf = control.ss2tf(system)
    num = np.trim_zeros(np.ravel(tf.num[0][0]), "f")
    den = np.ravel(tf.den[0][0])
    np.testing.assert_allclose(num / den[0], b, rtol=1e-9)
    np.testing.assert_allclose(den / den[0], [1.0, -1.6, 0.8], rtol=1e-9)


# (10**400: an integer too large for a float raised OverflowError, not this ValueError)
@pytest.mark.parametrize("a, b", [([], []), ([0.5], [1.0, 2.0]), ([np.nan], [1.0]),
                                  ([10**400], [1.0]), ([0.5], [-10**400])])
def test_bad_coefficients_are_rejected(a, b):
    with pytest.raises(ValueError, match="ARX coefficients"):
        arx_to_state_space(a, b)


def test_spectral_radius_of_non_finite_matrix_is_infinite():
    assert spectral_radius(np.array([[np.nan]])) == np.inf


def _poles(a):
    return np.roots(np.concatenate(([1.0], -np.asarray(a))))


def test_project_poles_moves_only_the_poles_outside_along_their_angles():
    # Two lightly damped modes, one estimated just outside the circle, and a real pole.
    wanted = np.array([1.003 * np.exp(0.27j), 1.003 * np.exp(-0.27j), 0.99 * np.exp(0.9j),
                       0.99 * np.exp(-0.9j), -0.4, 0.0])
    a = -np.real(np.poly(wanted))[1:]
    projected = project_poles(a, 0.998, 1.05)
    assert projected.shape == a.shape and projected.dtype == float
    magnitude = np.abs(wanted)
    expected = np.where(magnitude >= 0.998, wanted * 0.998 / np.maximum(magnitude, 1e-300), wanted)
    key = lambda z: (round(z.real, 6), round(z.imag, 6))  # noqa: E731
    np.testing.assert_allclose(sorted(_poles(projected), key=key), sorted(expected, key=key),
                               atol=1e-9)
    # The denominator changes by the moved poles' factors only (1 - p z^-1 each).
    w = np.exp(1j * 0.6)
    den = lambda c: 1 - sum(c[i] * w ** -(i + 1) for i in range(c.size))  # noqa: E731
    ratio = np.prod((1 - expected[:2] / w) / (1 - wanted[:2] / w))
    np.testing.assert_allclose(den(projected) / den(a), ratio, rtol=1e-9)


def test_project_poles_also_moves_the_poles_between_the_radius_and_the_unit_circle():
    """Poles at 0.9995 (inside the unit circle but outside the projection radius 0.998)
    are moved onto 0.998 as well as the one at 1.002; checked with np.roots of the
    projected polynomial. A projection that moved only the poles outside the unit circle
    would leave a model less damped than the radius promises (and one that
    ``arx_is_stable(a, max_spectral_radius)`` still refuses)."""
    wanted = np.array([0.9995 * np.exp(0.3j), 0.9995 * np.exp(-0.3j), 1.002, 0.5])
    a = -np.real(np.poly(wanted))[1:]
    projected = project_poles(a, 0.998, 1.05)
    np.testing.assert_allclose(np.sort(np.abs(_poles(projected))), [0.5, 0.998, 0.998, 0.998],
                               atol=1e-9)
    np.testing.assert_allclose(np.sort(np.abs(np.angle(_poles(projected)))), [0.0, 0.0, 0.3, 0.3],
                               atol=1e-9)


@pytest.mark.parametrize("a, radius", [([1.0], 1.0), ([-1.0], 1.0), ([0.0, 1.0], 1.0),
                                       ([0.9], 0.9), ([0.0, 0.25], 0.5)])
def test_a_pole_on_the_radius_is_not_stable(a, radius):
    """A pole exactly on ``max_radius`` (an integrator at radius 1; np.roots confirms where
    the poles are) is not inside it: the Schur-Cohn test must say unstable (a reflection
    coefficient of magnitude one), not treat the integrator as a stable model or divide by
    ``1 - k^2 = 0``."""
    assert np.max(np.abs(_poles(a))) == pytest.approx(radius, rel=1e-12)
    assert arx_is_stable(a, radius) is False
    assert arx_is_stable(a, radius * (1 + 1e-9)) is True


def test_project_poles_leaves_stable_models_and_refuses_wrong_ones():
    stable = np.array([1.2, -0.5])
    np.testing.assert_array_equal(project_poles(stable, 0.998, 1.05), stable)
    assert project_poles([1.2], 0.998, 1.05) is None  # a pole at 1.2, beyond the limit
    assert project_poles([np.nan, 0.1], 0.998, 1.05) is None
    np.testing.assert_allclose(_poles(project_poles([1.01], 0.998, 1.05)), [0.998])


def test_project_poles_gives_none_when_the_roots_cannot_be_found(monkeypatch):
    def no_convergence(coefficients):
        raise np.linalg.LinAlgError("Eigenvalues did not converge")

    monkeypatch.setattr(np, "roots", no_convergence)
    assert project_poles([1.01], 0.998, 1.05) is None
