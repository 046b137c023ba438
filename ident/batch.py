"""Batch least-squares ARX fit: the off-line counterpart of the on-line identifier.

Used to identify a model once (the fixed-model baseline, "identified at the nominal
position") and as an independent check of the recursive estimates. The model and sign
convention are the project's::

    y(t) = a_1 y(t-1) + ... + a_n y(t-n) + b_1 u(t-1) + ... + b_n u(t-n) + e(t)
"""

import dataclasses

import numpy as np

__all__ = ["BatchFit", "fit_arx"]


@dataclasses.dataclass(frozen=True)
class BatchFit:
    """Result of :func:`fit_arx`.

    Attributes
    ----------
    a, b : ndarray, shape (order,)
        ARX parameters.
    residual_rms : float
        RMS of the one-step prediction errors (output units).
    samples : int
        Equations used.
    """

    a: np.ndarray
    b: np.ndarray
    residual_rms: float
    samples: int


def fit_arx(y, u, order):
    """Fit an ARX(order, order) model to (y, u) by linear least squares.

    Parameters
    ----------
    y, u : array_like, shape (N,)
        Output and input samples; ``u[t]`` is the input applied over the interval
        that ends at sample ``t + 1``.
    order : int
        n >= 1.

    Returns
    -------
    BatchFit

    Raises
    ------
    ValueError
        If the lengths differ, a value is not finite, or there are fewer than
        ``4 order + 1`` samples.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> u = rng.standard_normal(500); y = np.zeros(500)
    >>> for t in range(1, 500): y[t] = 0.5 * y[t - 1] + 2.0 * u[t - 1]
    >>> fit = fit_arx(y, u, 1)
    >>> round(float(fit.a[0]), 6), round(float(fit.b[0]), 6)
    (0.5, 2.0)
    """
    y = np.asarray(y, dtype=float)
    u = np.asarray(u, dtype=float)
    order = int(order)
    if order < 1:
        raise ValueError(f"ARX order must be >= 1, got {order}")
    if y.shape != u.shape or y.ndim != 1:
        raise ValueError(f"y and u must be 1-D of equal length, got {y.shape} and {u.shape}")
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(u))):
        raise ValueError("y and u must be finite")
    if y.size < 4 * order + 1:
        raise ValueError(f"need at least {4 * order + 1} samples for order {order}, got {y.size}")
    rows = y.size - order
    regressors = np.empty((rows, 2 * order))
    for lag in range(1, order + 1):
        regressors[:, lag - 1] = y[order - lag:y.size - lag]
        regressors[:, order + lag - 1] = u[order - lag:u.size - lag]
    target = y[order:]
    theta, *_ = np.linalg.lstsq(regressors, target, rcond=None)
    residual = target - regressors @ theta
    return BatchFit(theta[:order].copy(), theta[order:].copy(),
                    float(np.sqrt(np.mean(residual ** 2))), rows)
