"""ARX(n, n-1) models in state-space form (equation 7 of Shi & Ni).

The sign convention is the project's (``docs/controller.md``)::

    y(t) = a_1 y(t-1) + ... + a_n y(t-n) + b_1 u(t-1) + ... + b_n u(t-n) + e(t)

so the transfer function is ``B(z)/A(z)`` with ``A(z) = 1 - a_1 z^-1 - ... -
a_n z^-n`` and ``B(z) = b_1 z^-1 + ... + b_n z^-n``. The observer canonical
form realises it without computation: the first column of ``A`` holds the
``a_i``, ``B`` holds the ``b_i`` and ``C = [1, 0, ..., 0]``; there is no direct
feed-through, as equation 8 assumes.
"""

import dataclasses
import math
from functools import lru_cache

import numpy as np
from scipy.linalg import lapack

__all__ = ["ArxStateSpace", "arx_to_state_space", "spectral_radius", "arx_is_stable", "project_poles"]


@dataclasses.dataclass(slots=True)  # not frozen: 3x faster to build, at every adapting sample
class ArxStateSpace:
    """A discrete-time SISO model ``x(k+1) = A x(k) + B u(k)``, ``y(k) = C x(k)``.

    Attributes
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n,)
    C : ndarray, shape (n,)
    sample_time_s : float or None
        Sampling interval [s] the model belongs to (None: not stated).
    canonical : bool
        True when the model is in observer canonical form (as
        :func:`arx_to_state_space` makes it): ``C = [1, 0, ..., 0]``, the ARX
        coefficients in the first column of A and ones on its superdiagonal, which
        the Kalman filter exploits.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    sample_time_s: float | None = None
    canonical: bool = False

    @property
    def order(self):
        """The state dimension n."""
        return self.A.shape[0]

    def to_control(self):
        """The model as a :class:`control.StateSpace` (needs python-control)."""
        import control

        dt = True if self.sample_time_s is None else self.sample_time_s
        return control.ss(self.A, self.B.reshape(-1, 1), self.C.reshape(1, -1),
                          np.zeros((1, 1)), dt)


def arx_to_state_space(a, b, sample_time_s=None):
    """Observer canonical realisation of an ARX(n, n-1) model.

    Parameters
    ----------
    a : array_like, shape (n,)
        Autoregressive coefficients a_1..a_n (project sign convention).
    b : array_like, shape (n,)
        Input coefficients b_1..b_n.
    sample_time_s : float, optional
        Sampling interval [s], carried along.

    Returns
    -------
    ArxStateSpace

    Raises
    ------
    ValueError
        If `a` and `b` are empty, have different lengths or are not finite.
    """
    try:
        if not (type(a) is np.ndarray and a.dtype == np.float64 and a.ndim == 1):
            a = np.asarray(a, dtype=float).ravel()
        if not (type(b) is np.ndarray and b.dtype == np.float64 and b.ndim == 1):
            b = np.asarray(b, dtype=float).ravel()
    except OverflowError:  # (an integer too large for a float, 10**400: not finite either)
        raise ValueError("ARX coefficients 'a' and 'b' must be finite") from None
    if a.size == 0 or a.size != b.size:
        raise ValueError(f"ARX coefficients 'a' (length {a.size}) and 'b' (length {b.size}) "
                         "must have the same non-zero length n")
    if not math.isfinite(sum(a.tolist()) + sum(b.tolist())):  # (Python sums: 3x faster for n <= 8)
        raise ValueError("ARX coefficients 'a' and 'b' must be finite")
    n = a.size
    shift, C = _canonical_parts(n)
    A = shift.copy()
    A[:, 0] = a
    return ArxStateSpace(A, b.copy(), C, sample_time_s, True)


@lru_cache(maxsize=None)
def _canonical_parts(n):
    """The superdiagonal of ones and the read-only ``C = [1, 0, ..., 0]`` of order n."""
    shift = np.eye(n, k=1)
    C = np.zeros(n)
    C[0] = 1.0
    shift.setflags(write=False)
    C.setflags(write=False)
    return shift, C


def spectral_radius(matrix):
    """Largest absolute eigenvalue of a square matrix (inf if not finite).

    Parameters
    ----------
    matrix : array_like, shape (n, n)

    Returns
    -------
    float
    """
    matrix = np.asarray(matrix, dtype=float)
    if matrix.size == 0:
        return 0.0
    if not math.isfinite(float(matrix.sum())):
        return float("inf")
    # LAPACK dgeev without eigenvectors on a Fortran-ordered copy it may
    # overwrite: a third of the time of numpy.linalg.eigvals for n ~ 9.
    real, imaginary, _, _, info = lapack.dgeev(np.array(matrix, order="F"), compute_vl=0,
                                               compute_vr=0, overwrite_a=1)
    if info != 0:
        return float("inf")
    return float(np.sqrt(real * real + imaginary * imaginary).max())


def arx_is_stable(a, max_radius=1.0):
    """Whether all poles of ``1 - a_1 z^-1 - ... - a_n z^-n`` lie inside ``|z| < max_radius``.

    The Schur-Cohn (step-down) recursion on the characteristic polynomial: the
    model is stable iff every reflection coefficient has magnitude below one.
    It needs no eigenvalues, so it is cheap enough for every sample.

    Parameters
    ----------
    a : sequence of float
        a_1..a_n (project sign convention).
    max_radius : float, optional
        Radius the poles must stay inside.

    Returns
    -------
    bool
        False also for non-finite coefficients.
    """
    scale = 1.0 / float(max_radius)
    p = [1.0]
    factor = 1.0
    for value in a:
        factor *= scale
        p.append(-float(value) * factor)
    n = len(p) - 1
    while n > 0:
        k = p[n] / p[0]
        if not -1.0 < k < 1.0:  # also False for NaN
            return False
        d = 1.0 - k * k
        p = [(p[i] - k * p[n - i]) / d for i in range(n)]
        n -= 1
    return True


def project_poles(a, radius, limit):
    """Move the poles of ``1 - a_1 z^-1 - ... - a_n z^-n`` that lie at or outside `radius`
    radially onto `radius`, if none lies beyond `limit`.

    A lightly damped mode has its poles close to the unit circle (0.996 for 17 Hz,
    zeta 0.015 at 400 Hz), and an estimate from noisy closed-loop data can put them just
    outside. Pulled back onto `radius` along their own angle, each keeps its frequency and
    the model its resonances; a pole beyond `limit` is taken as a model that is wrong, not
    one that is noisy.

    Parameters
    ----------
    a : array_like, shape (n,)
        a_1..a_n (project sign convention).
    radius : float
        Where the poles are put, 0 < radius.
    limit : float
        The largest pole magnitude that is projected, limit >= radius.

    Returns
    -------
    ndarray or None
        The coefficients of the projected polynomial (real: complex poles move in
        conjugate pairs), `a` itself when every pole is inside `radius`, None when a pole
        lies beyond `limit`, the coefficients are not finite or the roots cannot be found.
    """
    a = np.asarray(a, dtype=float).ravel()
    if not np.all(np.isfinite(a)):
        return None
    if arx_is_stable(a, radius):
        return a
    try:
        roots = np.roots(np.concatenate(([1.0], -a)))
    except np.linalg.LinAlgError:  # the eigenvalues did not converge: no model to project
        return None
    magnitude = np.abs(roots)
    if not magnitude.max() <= limit:
        return None
    outside = magnitude >= radius
    roots[outside] *= radius / magnitude[outside]
    return -np.real(np.poly(roots))[1:]
