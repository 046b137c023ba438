"""ARX(n, n-1) -> state space (eq. 7) against the difference equation itself."""

import numpy as np
import pytest
import scipy.signal

from cmmvib.controller.state_space import arx_to_state_space, spectral_radius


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
    control = pytest.importorskip("control")
    a, b = np.array([1.6, -0.8]), np.array([0.5, 0.2])
    system = arx_to_state_space(a, b, sample_time_s=0.0025).to_control()
    assert system.dt == 0.0025
    tf = control.ss2tf(system)
    num = np.trim_zeros(np.ravel(tf.num[0][0]), "f")
    den = np.ravel(tf.den[0][0])
    np.testing.assert_allclose(num / den[0], b, rtol=1e-9)
    np.testing.assert_allclose(den / den[0], [1.0, -1.6, 0.8], rtol=1e-9)


@pytest.mark.parametrize("a, b", [([], []), ([0.5], [1.0, 2.0]), ([np.nan], [1.0])])
def test_bad_coefficients_are_rejected(a, b):
    with pytest.raises(ValueError, match="ARX coefficients"):
        arx_to_state_space(a, b)


def test_spectral_radius_of_non_finite_matrix_is_infinite():
    assert spectral_radius(np.array([[np.nan]])) == np.inf
