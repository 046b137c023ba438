"""Multiple-model least squares in UDU^T form (augmented UD identification).

This is the estimation core of the on-line DDS modelling (Shi & Ni, Table 1
steps 1-7; Niu, Fisher & Xiao's augmented UD identification). One Bierman
UDU^T update of the (2n+1)-dimensional augmented regressor

    phi(t) = [y(t-n), u(t-n), ..., y(t-1), u(t-1), y(t)]

identifies ARX(k, k-1) models of every order k = 1..n at once: column 2k of
the unit upper-triangular U holds minus the parameters of order k and entry
2k of the diagonal D holds the reciprocal of its loss (0-based indices).
The derivation is in ``docs/identification.md``.

Plain Python floats and lists are used on purpose: for 17 x 17 factors the
per-call overhead of numpy is larger than the arithmetic.
"""

import math
from operator import mul

import numpy as np

from cmmvib.ident.results import ARXModel

__all__ = ["MultipleModelLeastSquares", "UpdateOutcome", "models_from_factors"]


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


def models_from_factors(columns, diagonal):
    """Read the models of orders 1..n out of the factors.

    Parameters
    ----------
    columns : sequence of sequence of float
        Strictly-upper parts of the columns of U: ``columns[j][i] = U[i, j]``, i < j.
    diagonal : sequence of float
        Diagonal of D.

    Returns
    -------
    list of ARXModel
        Orders 1..n, with n = (len(diagonal) - 1) // 2.
    """
    max_order = (len(diagonal) - 1) // 2
    return [_model(columns, diagonal, order) for order in range(1, max_order + 1)]


def _model(columns, diagonal, order):
    column = columns[2 * order]
    # y(t-n+k) is regressed on y(t-n+k-i) at row 2(k-i) and u(t-n+k-i) at row 2(k-i)+1.
    a = np.array([-column[2 * (order - lag)] for lag in range(1, order + 1)])
    b = np.array([-column[2 * (order - lag) + 1] for lag in range(1, order + 1)])
    return ARXModel(order=order, a=a, b=b, loss=1.0 / diagonal[2 * order])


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
        self.size = 2 * self.max_order + 1
        self.columns = [[0.0] * j for j in range(self.size)]
        self.diagonal = [self.initial_covariance] * self.size
        self.history = [0.0] * (self.size - 1)

    # -- state access -------------------------------------------------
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
        return _model(self.columns, self.diagonal, order)

    def losses(self):
        """Return the losses J_0..J_n (order 0 is y alone) as a list of floats."""
        return [1.0 / self.diagonal[2 * order] for order in range(self.max_order + 1)]

    def factors(self):
        """Return (U, D) as numpy arrays: unit upper-triangular U and diagonal D."""
        unit = np.eye(self.size)
        for j, column in enumerate(self.columns):
            unit[:j, j] = column
        return unit, np.diag(self.diagonal)

    def reset_covariance(self, covariance):
        """Set D = covariance * I, keeping U (the parameter estimates)."""
        self.diagonal = [float(covariance)] * self.size

    # -- the recursion -------------------------------------------------
    def update(self, phi, adapt=True):
        """Process one regressor (Table 1 steps 2-7).

        Parameters
        ----------
        phi : list of float
            The augmented regressor of :meth:`regressor`.
        adapt : bool, optional
            False computes the prediction errors and loss increments of this
            sample without changing U and D (no update, no forgetting).

        Returns
        -------
        UpdateOutcome
        """
        lam = self.forgetting_factor
        columns = self.columns
        diagonal = self.diagonal
        size = self.size
        # Step 2: f = U^T phi (U unit upper triangular), g = D f.
        f = [phi[j] + sum(map(mul, columns[j], phi)) for j in range(size)]
        g = list(map(mul, diagonal, f))
        # Steps 3-4: alpha_j = alpha_{j-1} + f_j g_j, tentative D_jj(t).
        alphas = [lam]
        new_diagonal = []
        increments = []
        alpha = lam
        for j in range(size):
            alpha_next = alpha + f[j] * g[j]
            new_diagonal.append(diagonal[j] * alpha / (alpha_next * lam))
            increments.append(lam * f[j] * f[j] / alpha)
            alpha = alpha_next
            alphas.append(alpha)
        finite = all(map(math.isfinite, new_diagonal)) and math.isfinite(alpha)
        largest = max(new_diagonal) if finite else math.inf
        accepted = finite and largest <= self.covariance_limit and min(new_diagonal) > 0.0
        if not adapt:
            return UpdateOutcome(f, increments, True, largest)
        if not accepted:
            return UpdateOutcome(f, increments, False, largest)
        # Steps 5-6: Bierman's column sweep; gains use the old U_ij.
        gains = [g[0]]
        for j in range(1, size):
            old = columns[j]
            factor = -f[j] / alphas[j]
            columns[j] = [u + k * factor for u, k in zip(old, gains)]
            g_j = g[j]
            gains = [k + u * g_j for k, u in zip(gains, old)]
            gains.append(g_j)
        self.diagonal = new_diagonal
        return UpdateOutcome(f, increments, True, largest)
