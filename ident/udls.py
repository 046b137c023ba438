"""Multiple-model least squares in UDU^T form (augmented UD identification).

This is the estimation core of the on-line DDS modelling (Shi & Ni, Table 1
steps 1-7; Niu, Fisher & Xiao's augmented UD identification). One Bierman
UDU^T update of the (2n+1)-dimensional augmented regressor

    phi(t) = [y(t-n), u(t-n), ..., y(t-1), u(t-1), y(t)]

identifies ARX(k, k-1) models of every order k = 1..n at once: column 2k of
the unit upper-triangular U holds minus the parameters of order k and entry
2k of the diagonal D holds the reciprocal of its loss (0-based indices).
The derivation is in ``docs/identification.md``.

The update itself runs in C (``udls_kernel.c``, built on first use:
:mod:`cmmvib.ident.kernel`): at 17 x 17 factors numpy's per-call overhead is
larger than the arithmetic, and interpreted loops took a third of the
controller's time budget. Without a C compiler the same recursion runs in Python
(:func:`python_update`, about 25 times slower). ``tests/test_ident_kernel.py``
checks the two against each other bit for bit, and ``tests/test_ident_udls.py``
both against batch least squares.
"""

import math
from operator import mul

import numpy as np

from cmmvib.cosim.errors import BuildError
from cmmvib.ident.kernel import udls_update
from cmmvib.ident.results import ARXModel

__all__ = ["MultipleModelLeastSquares", "UpdateOutcome", "models_from_factors", "python_update"]


class UpdateOutcome:
    """What one :meth:`MultipleModelLeastSquares.update` computed (no copies, no checks).

    Attributes
    ----------
    prediction_errors : list of float
        f_j(t): a-priori prediction error of column j (column 2k is order k).
    loss_increments : list of float
        lambda * f_j^2 / alpha_{j-1}: the increase of the loss of column j caused
        by this sample (Table 1 step 7), also computed when frozen.
    accepted : bool
        False when the identifiability check rejected the update.
    largest_covariance : float
        max_j of the tentative D_jj(t) (inf when not finite).
    """

    __slots__ = ("prediction_errors", "loss_increments", "accepted", "largest_covariance")

    def __init__(self, prediction_errors, loss_increments, accepted, largest_covariance):
        self.prediction_errors = prediction_errors
        self.loss_increments = loss_increments
        self.accepted = accepted
        self.largest_covariance = largest_covariance


def models_from_factors(unit, diagonal):
    """Read the models of orders 1..n out of the factors.

    Parameters
    ----------
    unit : ndarray, shape (2n+1, 2n+1)
        U; only its strictly upper part is read.
    diagonal : sequence of float
        Diagonal of D.

    Returns
    -------
    list of ARXModel
        Orders 1..n, with n = (len(diagonal) - 1) // 2.
    """
    max_order = (len(diagonal) - 1) // 2
    return [_model(unit, diagonal, order) for order in range(1, max_order + 1)]


def _parameters(unit, order):
    """(a, b) of ``order`` in U: minus column 2 order, rows 2(order-lag) and 2(order-lag)+1."""
    # y(t-n+k) is regressed on y(t-n+k-i) at row 2(k-i) and u(t-n+k-i) at row 2(k-i)+1.
    column = 2 * order
    return -unit[column - 2::-2, column], -unit[column - 1::-2, column]


def _model(unit, diagonal, order):
    a, b = _parameters(unit, order)
    return ARXModel(order=order, a=a, b=b, loss=1.0 / float(diagonal[2 * order]))


def python_update(columns, diagonal, phi, lam, limit, adapt):
    """Table 1 steps 2-7 with Bierman's sweep in plain Python: what the C kernel computes.

    The fallback when no C compiler is available (about 25 times slower), and the
    reference the kernel is tested against. The inputs are not changed.

    Returns
    -------
    tuple
        (columns, diagonal, f, increments, accepted, largest): the factors after the
        update (unchanged when rejected or not adapting), the prediction errors, the loss
        increments, whether the update was accepted (True when only evaluated) and the
        largest tentative D_jj.
    """
    size = len(diagonal)
    f = [phi[j] + sum(map(mul, columns[j], phi)) for j in range(size)]
    g = list(map(mul, diagonal, f))
    alphas, tentative, increments = [lam], [], []
    alpha = lam
    for j in range(size):
        following = alpha + f[j] * g[j]
        tentative.append(diagonal[j] * alpha / (following * lam))
        increments.append(lam * f[j] * f[j] / alpha)
        alpha = following
        alphas.append(alpha)
    finite = all(map(math.isfinite, tentative)) and math.isfinite(alpha)
    largest = max(tentative) if finite else math.inf
    accepted = finite and largest <= limit and min(tentative) > 0.0
    if not adapt or not accepted:
        return [list(c) for c in columns], list(diagonal), f, increments, accepted or not adapt, largest
    new_columns = [list(columns[0])]
    gains = [g[0]]
    for j in range(1, size):
        old = columns[j]
        factor = -f[j] / alphas[j]
        new_columns.append([u + k * factor for u, k in zip(old, gains)])
        gains = [k + u * g[j] for k, u in zip(gains, old)] + [g[j]]
    return new_columns, tentative, f, increments, True, largest


class MultipleModelLeastSquares:
    """Recursive UDU^T least squares of all ARX(k, k-1) models, k = 1..max_order.

    Parameters
    ----------
    max_order : int
        n_max; the augmented regressor has 2 n_max + 1 entries.
    forgetting_factor : float
        lambda in (0, 1].
    initial_covariance : float
        rho: D(0) = rho I, U(0) = I.
    covariance_limit : float
        An update whose tentative D has an entry above this bound, or a
        non-finite or non-positive entry, is rejected (the factors stay as they
        were: no forgetting happens while frozen, which is what bounds them).

    Notes
    -----
    The samples before the first update are taken as zero (the regressor history
    starts empty), exactly like a batch fit over the same rows with zero padding.
    """

    def __init__(self, max_order, forgetting_factor, initial_covariance, covariance_limit):
        self.max_order = int(max_order)
        self.forgetting_factor = float(forgetting_factor)
        self.initial_covariance = float(initial_covariance)
        self.covariance_limit = float(covariance_limit)
        self.size = size = 2 * self.max_order + 1
        # U (unit upper triangular; its strictly upper part is what is stored) and D,
        # updated in place by the C kernel, plus the kernel's input and output buffers.
        self.unit = np.zeros((size, size))
        self._diagonal = np.full(size, self.initial_covariance)
        self._phi = np.zeros(size)
        self._errors = np.zeros(size)
        self._increments = np.zeros(size)
        self._largest = np.zeros(1)
        self._work = np.zeros(3 * size)
        try:
            self._kernel = udls_update()
        except BuildError:  # no C compiler: the same recursion in Python (python_update)
            self._kernel = None
        self._pointers = tuple(array.ctypes.data for array in (
            self.unit, self._diagonal, self._phi, self._errors, self._increments,
            self._largest, self._work))
        self.history = [0.0] * (self.size - 1)

    # -- state access -------------------------------------------------
    @property
    def columns(self):
        """Strictly-upper parts of U's columns as lists: ``columns[j][i] = U[i, j]``, i < j."""
        return [self.unit[:j, j].tolist() for j in range(self.size)]

    @columns.setter
    def columns(self, columns):
        if len(columns) != self.size:
            raise ValueError(f"U has {self.size} columns, got {len(columns)}")
        unit = np.zeros((self.size, self.size))
        for j, column in enumerate(columns):
            unit[:j, j] = column
        self.unit[...] = unit

    @property
    def diagonal(self):
        """The diagonal of D as a list."""
        return self._diagonal.tolist()

    @diagonal.setter
    def diagonal(self, values):
        if len(values) != self.size:
            raise ValueError(f"D has {self.size} entries, got {len(values)}")
        self._diagonal[...] = values

    def snapshot(self):
        """Copies of (U, D) as arrays, for reading every order's model later."""
        return self.unit.copy(), self._diagonal.copy()

    def regressor(self, y):
        """Return phi(t) for a new output ``y`` (Table 1 step 1), as a list."""
        return self.history + [y]

    def push(self, y, u_previous):
        """Shift ``y(t)`` and the input ``u(t)`` into the regressor history."""
        history = self.history
        del history[:2]
        history.append(y)
        history.append(u_previous)

    def model(self, order):
        """Return the current :class:`ARXModel` of ``order`` (1..max_order)."""
        if not 1 <= order <= self.max_order:
            raise ValueError(f"order {order!r} is outside 1..{self.max_order}")
        return _model(self.unit, self._diagonal, order)

    def parameters(self, order):
        """(a, b) of the current model of ``order`` as arrays, without the loss (per sample)."""
        return _parameters(self.unit, order)

    def losses(self):
        """Return the losses J_0..J_n (order 0 is y alone) as a list of floats."""
        return [1.0 / self._diagonal[2 * order] for order in range(self.max_order + 1)]

    def factors(self):
        """Return (U, D) as numpy arrays: unit upper-triangular U and diagonal D."""
        return np.triu(self.unit, 1) + np.eye(self.size), np.diag(self._diagonal)

    def reset_covariance(self, covariance):
        """Set D = covariance * I, keeping U (the parameter estimates)."""
        self._diagonal[...] = float(covariance)

    # -- the recursion -------------------------------------------------
    def update(self, phi, adapt=True):
        """Process one regressor (Table 1 steps 2-7), in the C kernel (``udls_kernel.c``).

        Parameters
        ----------
        phi : sequence of float
            The augmented regressor of :meth:`regressor`.
        adapt : bool, optional
            False computes the prediction errors and loss increments of this
            sample without changing U and D (no update, no forgetting).

        Returns
        -------
        UpdateOutcome
        """
        if len(phi) != self.size:
            raise ValueError(f"the regressor has {self.size} entries, got {len(phi)}")
        if self._kernel is None:
            columns, diagonal, f, increments, accepted, largest = python_update(
                self.columns, self.diagonal, list(phi), self.forgetting_factor,
                self.covariance_limit, adapt)
            if adapt and accepted:
                self.columns, self.diagonal = columns, diagonal
            return UpdateOutcome(f, increments, accepted, largest)
        self._phi[...] = phi
        unit, diagonal, phi_p, errors, increments, largest, work = self._pointers
        accepted = self._kernel(self.size, self.forgetting_factor, self.covariance_limit, unit,
                                diagonal, phi_p, 1 if adapt else 0, errors, increments, largest,
                                work)
        return UpdateOutcome(self._errors.tolist(), self._increments.tolist(), bool(accepted),
                             float(self._largest[0]))
