"""The predictive control law of equations 8-10 (Shi & Ni, section 2.2).

With the model ``x(k+1) = A x(k) + B u(k)``, ``y = C x`` and the future
control moves set to zero, the i-step prediction is (eq. 8)::

    y(k+i|k) = C A^i x(k) + C A^(i-1) B u(k) + f_i,    i = 1..N_p

where ``f_i`` is the response to inputs known in advance (here: the velocity
reference held over the horizon; zero in the paper's equation). Minimising::

    J(k) = 1/2 { sum_i y(k+i|k)^2 + R u(k)^2 }

gives (eq. 10, extended by ``f``)::

    u(k) = - sum_i g_i (C A^i x(k) + f_i) / (sum_i g_i^2 + R),   g_i = C A^(i-1) B

Note on equation 9: read literally it adds ``R u^2`` once per horizon step
(``N_p R u^2`` in total), while equation 10 has ``R`` once. The law here is
equation 10, the paper's implemented law; it minimises equation 9 with the
per-step weight ``R / N_p`` (checked by the tests against scipy).
"""

import dataclasses
import math
from functools import lru_cache

import numpy as np

from cmmvib.controller.bounded_qp import solve_bounded_qp, solve_positive_definite

__all__ = [
    "PredictionMatrices",
    "prediction_matrices",
    "PredictiveLaw",
    "predictive_law",
    "known_input_response",
]


def _observability_rows(A, C, count):
    """``C A^i`` for i = 0..count-1 as the rows of an array.

    By doubling: the rows known so far times ``A^(2^m)`` give the next as many, so
    that a horizon of 20 costs 5 products and 4 squarings instead of 20 products
    (the controller rebuilds its law at every adapting sample).
    """
    rows = np.empty((count, A.shape[0]))
    rows[0] = C
    known, power = 1, A
    while known < count:
        step = min(known, count - known)
        rows[known:known + step] = rows[:step] @ power
        known += step
        if known < count:
            power = power @ power
    return rows


@lru_cache(maxsize=None)
def _toeplitz_index(horizon, control_horizon):
    """Index into ``[0, g_1..g_Np]`` that forms the lower-triangular Toeplitz matrix G."""
    index = np.arange(horizon)[:, None] - np.arange(control_horizon)[None, :] + 1
    index[index < 0] = 0
    index.setflags(write=False)
    return index


@dataclasses.dataclass(slots=True)  # not frozen: 3x faster to build, at every adapting sample
class PredictionMatrices:
    """The terms of equation 8 for one model and horizon.

    Attributes
    ----------
    free : ndarray, shape (N_p, n)
        Row i-1 is ``C A^i`` (response to the state).
    forced : ndarray, shape (N_p,)
        Entry i-1 is ``g_i = C A^(i-1) B`` (response to u(k)).
    """

    free: np.ndarray
    forced: np.ndarray


def prediction_matrices(A, B, C, horizon):
    """Stack ``C A^i`` and ``C A^(i-1) B`` for i = 1..horizon.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B, C : ndarray, shape (n,)
    horizon : int
        Prediction horizon N_p >= 1.

    Returns
    -------
    PredictionMatrices

    Raises
    ------
    ValueError
        If `horizon` < 1.
    """
    horizon = int(horizon)
    if horizon < 1:
        raise ValueError(f"prediction horizon N_p must be >= 1, got {horizon}")
    rows = _observability_rows(A, np.asarray(C, dtype=float), horizon + 1)  # C A^(i-1)
    return PredictionMatrices(rows[1:], rows[:-1] @ B)


def known_input_response(A, E, C, horizon):
    """Response ``f_i / w`` of the output to a known input ``w`` held over the horizon.

    ``f_i = C sum_{j=0}^{i-1} A^j E w`` for i = 1..horizon (the input acts from
    sample k on, through the input matrix `E`).

    Parameters
    ----------
    A : ndarray, shape (n, n)
    E, C : ndarray, shape (n,)
    horizon : int

    Returns
    -------
    ndarray, shape (horizon,)
    """
    response = np.empty(int(horizon))
    accumulated = np.zeros_like(np.asarray(E, dtype=float))
    power = np.asarray(E, dtype=float)
    for i in range(int(horizon)):
        accumulated = accumulated + power
        response[i] = C @ accumulated
        power = A @ power
    return response


@dataclasses.dataclass(slots=True)  # not frozen: 3x faster to build, at every adapting sample
class PredictiveLaw:
    """The control law of equation 10 for one model.

    ``u(k) = -(state_gain @ x(k) + known_gain @ f)``; evaluate with :meth:`command`.

    Attributes
    ----------
    matrices : PredictionMatrices
    weight : float
        R.
    known_response : ndarray, shape (N_p,) or None
        Response of the predicted outputs to a unit known input held over the
        horizon (see :func:`known_input_response`), when a known-input matrix
        was given.
    state_gain : ndarray, shape (n,)
        ``K = sum_i g_i C A^i / (sum_i g_i^2 + R)``.
    known_gain : ndarray, shape (N_p,)
        ``g / (sum_i g_i^2 + R)``: weight of the known-input response ``f``
        (with a control horizon N_u > 1: the first row of ``plan_gain``).
    plan_gain : ndarray, shape (N_u, N_p) or None
        With N_u > 1: ``(G^T G + R I)^-1 G^T``, the map from the free response
        ``F x + f`` to minus the optimal moves u(k)..u(k+N_u-1).
    plan_response : ndarray, shape (N_p, N_u) or None
        With N_u > 1: ``G``, the lower-triangular Toeplitz matrix of the
        Markov parameters (response of y(k+i) to the move u(k+j)).
    known_markov : ndarray, shape (N_p,) or None
        ``C A^(i-1) E``, i = 1..N_p: the Markov parameters of the known input
        (for a known input that changes over the horizon, see
        :meth:`known_response_to`).
    weighted : PredictionMatrices or None
        With a ``state_weight`` w: ``w A^i`` and ``w A^(i-1) B``, the predictions of
        the weighted output z = w x that the cost also counts. With N_u > 1,
        ``plan_gain`` then maps ``[F x + f, F_w x]`` (2 N_p values) to the moves.
    weighted_response : ndarray, shape (N_p, N_u) or None
        With N_u > 1 and a state weight: ``G_w``, the response of z to the moves.
    plan_hessian : ndarray, shape (N_u, N_u) or None
        With N_u > 1: ``G^T G (+ G_w^T G_w) + R I``, the Hessian of the plan's cost
        (for a plan under bounds, :meth:`bounded_plan`).
    """

    matrices: PredictionMatrices
    weight: float
    state_gain: np.ndarray
    known_gain: np.ndarray
    known_response: np.ndarray | None = None
    plan_gain: np.ndarray | None = None
    plan_response: np.ndarray | None = None
    known_markov: np.ndarray | None = None
    weighted: PredictionMatrices | None = None
    weighted_response: np.ndarray | None = None
    plan_hessian: np.ndarray | None = None

    # The evaluations at every sample (the free response, the command, the plan) take their
    # products with ndarray.dot rather than @: for these contiguous float arrays both make
    # the same BLAS call, so the same result to the bit, and dot skips the ufunc dispatch
    # of @, about 1 us a product.

    def _plan(self, free, state, command):
        """The moves of the plan for the free response `free` (``F x + f``), with u(k)
        replaced by `command`."""
        moves = self._moves(free, state)
        moves[0] = command
        return moves

    def _moves(self, free, state):
        if self.weighted is not None:
            free = np.concatenate((free, self.weighted.free.dot(state)))
        return -self.plan_gain.dot(free)

    def _free(self, state, known):
        """``F x + f``: the predicted outputs without any move."""
        free = self.matrices.free.dot(state)
        return free if known is None else free + known

    def plan(self, state, known=None):
        """The optimal moves u(k)..u(k+N_u-1) for this state (N_u > 1 only)."""
        return self._moves(self._free(state, known), state)

    def bounded_plan(self, state, known, lower, upper, basis=None, offset=None, best=None,
                     start=None):
        """The moves that minimise the plan's cost under bounds (N_u > 1 only).

        The moves are ``u = basis @ c + offset`` and the bounds hold for ``c``:
        ``lower <= c <= upper`` (with `basis` and `offset` omitted, ``c = u``). The
        cost is the plan's, ``1/2 {sum_i y(k+i|k)^2 (+ z^2) + R sum_j u(k+j)^2}``; for
        any moves it exceeds the unconstrained optimum ``u*`` by
        ``1/2 (u - u*)^T H (u - u*)`` (:attr:`plan_hessian`), which is what is
        minimised, by :func:`~cmmvib.controller.bounded_qp.solve_bounded_qp`.

        Parameters
        ----------
        state : ndarray, shape (n,)
        known : ndarray, shape (N_p,) or None
        lower, upper : ndarray, shape (N_u,)
            Bounds on c (``-inf`` / ``inf``: none).
        basis : ndarray, shape (N_u, N_u), optional
            Invertible.
        offset : ndarray, shape (N_u,), optional
        best : ndarray, shape (N_u,), optional
            :meth:`plan` for this state, when the caller has it.
        start : ndarray, shape (N_u,), optional
            ``c`` of that plan, ``basis^-1 (best - offset)``, when the caller has it
            (saves a solve).

        Returns
        -------
        tuple
            (moves, c, active): the moves, c and which bounds hold with equality.
        """
        if best is None:
            best = self.plan(state, known)
        hessian = self.plan_hessian
        if basis is None:
            basis = np.eye(best.size)
        if offset is None:
            offset = np.zeros(best.size)
        pulled = basis.T @ hessian
        result = solve_bounded_qp(pulled @ basis, pulled @ (offset - best), lower, upper,
                                  start=start)
        return basis @ result.x + offset, result.x, result.active

    def plan_outputs(self, state, moves, known=None):
        """Predicted outputs y(k+1|k)..y(k+N_p|k) for the given moves (N_u > 1 only)."""
        return self._free(state, known) + self.plan_response.dot(moves)

    def known_response_to(self, future):
        """Response f of the predicted outputs to a known input sequence.

        ``f_i = sum_{j=0}^{i-1} C A^(i-1-j) E w(k+j)``, i = 1..N_p.

        Parameters
        ----------
        future : ndarray, shape (N_p,)
            The known input w(k)..w(k+N_p-1).

        Returns
        -------
        ndarray, shape (N_p,)
        """
        h = self.known_markov
        return np.convolve(h, future)[:h.size]

    def command(self, state, known=None):
        """The minimising control u(k).

        Parameters
        ----------
        state : ndarray, shape (n,)
            State estimate x(k|k).
        known : ndarray, shape (N_p,), optional
            Known-input response f (zero when omitted).

        Returns
        -------
        float
        """
        value = self.state_gain.dot(state)
        if known is not None:
            value += self.known_gain.dot(known)
        return -float(value)

    def predicted_outputs(self, state, command, known=None):
        """Predicted outputs y(k+1|k)..y(k+N_p|k) of equation 8 for a given u(k).

        With a control horizon N_u > 1 the later moves u(k+1)..u(k+N_u-1) are
        those of the optimal plan for this state; u(k) is the one given.
        """
        free = self._free(state, known)
        if self.plan_gain is None:
            return free + self.matrices.forced * command
        return free + self.plan_response.dot(self._plan(free, state, command))

    def cost(self, state, command, known=None):
        """J(k) = 1/2 (sum_i y(k+i|k)^2 + R u^2), the cost equation 10 minimises.

        With N_u > 1 the cost of the plan: ``R`` times the sum of its squared moves.
        With a state weight, ``sum_i z(k+i|k)^2`` is added.
        """
        y = self.predicted_outputs(state, command, known)
        if self.plan_gain is None:
            moves = np.array([command])
            z = None if self.weighted is None else (
                self.weighted.free @ state + self.weighted.forced * command)
        else:
            moves = self._plan(self._free(state, known), state, command)
            z = None if self.weighted is None else (
                self.weighted.free @ state + self.weighted_response @ moves)
        extra = 0.0 if z is None else float(z @ z)
        return 0.5 * (float(y @ y) + extra + self.weight * float(moves @ moves))


def predictive_law(A, B, C, horizon, weight, known_input_matrix=None, control_horizon=1,
                   state_weight=None):
    """Build the law of equation 10 for the model (A, B, C).

    With ``control_horizon`` N_u = 1 (the paper) only u(k) is optimised and the
    later moves are zero, as in equation 8. With N_u > 1 the moves
    u(k)..u(k+N_u-1) are optimised together (moves after N_u are zero) for
    ``J = 1/2 {sum_i y(k+i|k)^2 + R sum_j u(k+j)^2}``, a generalised predictive
    law, and only u(k) is applied (receding horizon).

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B, C : ndarray, shape (n,)
    horizon : int
        N_p.
    weight : float
        R > 0.
    known_input_matrix : ndarray, shape (n,), optional
        E of a known input held over the horizon; the law then also holds its
        unit response (:attr:`PredictiveLaw.known_response`), computed in the
        same pass as the prediction matrices.
    control_horizon : int, optional
        N_u, 1 <= N_u <= N_p: number of future moves optimised (1: eq. 10).
    state_weight : ndarray, shape (n,), optional
        w of a second output z = w x whose predictions the cost counts as well,
        ``+ 1/2 sum_i z(k+i|k)^2`` (the controller weights the washout's state with
        it: the travel the correction holds back). z must not respond to the known
        input.

    Returns
    -------
    PredictiveLaw

    Raises
    ------
    ValueError
        If `weight` is not positive, `horizon` < 1, `control_horizon` is
        outside 1..horizon, or z responds to the known input.
    """
    if not (weight > 0 and math.isfinite(weight)):
        raise ValueError(f"control weight R must be positive, got {weight!r}")
    horizon = int(horizon)
    if horizon < 1:
        raise ValueError(f"prediction horizon N_p must be >= 1, got {horizon}")
    rows = _observability_rows(A, C, horizon + 1)  # C A^(i-1), i = 1..N_p+1
    free = rows[1:]
    forced = rows[:-1] @ B
    markov = None if known_input_matrix is None else rows[:-1] @ known_input_matrix
    known = None if markov is None else np.cumsum(markov)
    control_horizon = int(control_horizon)
    if not 1 <= control_horizon <= horizon:
        raise ValueError(f"control horizon N_u must be in 1..N_p = {horizon}, got {control_horizon}")
    weighted = None
    if state_weight is not None:
        rows_w = _observability_rows(A, np.asarray(state_weight, dtype=float), horizon + 1)
        if known_input_matrix is not None and np.any(rows_w[:-1] @ known_input_matrix != 0.0):
            raise ValueError("the weighted state responds to the known input; not supported")
        weighted = PredictionMatrices(rows_w[1:], rows_w[:-1] @ B)
    if control_horizon == 1:
        denominator = float(forced @ forced) + float(weight)
        numerator = forced @ free
        if weighted is not None:
            denominator += float(weighted.forced @ weighted.forced)
            numerator = numerator + weighted.forced @ weighted.free
        return PredictiveLaw(PredictionMatrices(free, forced), float(weight),
                             numerator / denominator, forced / denominator, known,
                             known_markov=markov, weighted=weighted)
    # G[i, j] = C A^(i-j) B for i >= j: response of y(k+i+1) to the move u(k+j).
    index = _toeplitz_index(horizon, control_horizon)
    response = _padded(forced)[index]
    hessian = response.T @ response
    right = response.T
    weighted_response = None
    if weighted is not None:
        weighted_response = _padded(weighted.forced)[index]
        hessian += weighted_response.T @ weighted_response
        right = np.hstack((right, weighted_response.T))
    hessian.flat[::control_horizon + 1] += float(weight)
    try:  # the Hessian (+ R I) is positive definite, if not always numerically (Markov
        # parameters so large that R is lost): then LU
        plan = solve_positive_definite(hessian, right)
    except np.linalg.LinAlgError:  # singular or not finite: the law is NaN, the controller falls back
        plan = np.full(right.shape, np.nan)
    first = plan[0]
    state_gain = first[:horizon] @ free
    if weighted is not None:
        state_gain = state_gain + first[horizon:] @ weighted.free
    return PredictiveLaw(PredictionMatrices(free, forced), float(weight), state_gain,
                         first[:horizon], known, plan, response, markov, weighted,
                         weighted_response, hessian)


def _padded(markov):
    """``[0, g_1..g_Np]``, indexed by :func:`_toeplitz_index`."""
    padded = np.empty(markov.size + 1)
    padded[0] = 0.0
    padded[1:] = markov
    return padded
