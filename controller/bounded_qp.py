"""A small strictly convex quadratic programme with bounds on some variables.

``minimise 1/2 x^T H x + g^T x  subject to  lower <= x <= upper``

with ``H`` symmetric positive definite and bounds that may be infinite. The
controller solves one of these, of 20 variables, at the samples where the
time-to-speed rule lies within its plan (``docs/controller.md``, "The guard in
the plan"). Two methods:

* first the primal-dual active-set iteration (Hintermueller, Ito & Kunisch,
  SIAM J. Optim. 13, 2002): guess the bounds that hold from the last point and
  its multipliers, solve, repeat until the guess repeats; on the controller's
  problems it settles in 1-3 solves, and its answer is accepted only if the KKT
  conditions hold. It runs in C (``controller_kernel.c``,
  :func:`cmmvib.controller.kernel.bounded_qp_function`) when the kernel builds;
  :func:`_primal_dual` is the same iteration in numpy, the reference and the
  fallback;
* otherwise a primal active-set method (Nocedal & Wright, *Numerical
  Optimization*, 2nd ed., algorithm 16.3, specialised to bounds), which starts
  from the unconstrained minimiser projected onto the bounds and ends, in
  finitely many steps, at the point whose KKT conditions hold.
"""

from functools import lru_cache

import numpy as np
from scipy.linalg import lapack

from cmmvib.cosim.errors import BuildError

__all__ = ["BoundedQpResult", "solve_bounded_qp", "solve_positive_definite"]


class BoundedQpResult:
    """The minimiser of a bounded QP.

    Attributes
    ----------
    x : ndarray
        The minimiser.
    active : ndarray of bool
        The variables held at a bound.
    iterations : int
        Active-set iterations used.
    """

    __slots__ = ("x", "active", "iterations")

    def __init__(self, x, active, iterations):
        self.x = x
        self.active = active
        self.iterations = iterations


def solve_bounded_qp(hessian, gradient, lower, upper, max_iterations=None, start=None):
    """Minimise ``1/2 x^T H x + g^T x`` with ``lower <= x <= upper``.

    Parameters
    ----------
    hessian : ndarray, shape (n, n)
        Symmetric positive definite.
    gradient : ndarray, shape (n,)
    lower, upper : ndarray, shape (n,)
        Bounds, ``-inf`` / ``inf`` where there is none; ``lower <= upper``.
    max_iterations : int, optional
        Default ``4 n + 10``; every iteration adds or drops one bound.
    start : ndarray, shape (n,), optional
        The unconstrained minimiser ``-H^-1 g``, if the caller has it already.

    Returns
    -------
    BoundedQpResult

    Raises
    ------
    ValueError
        If the shapes disagree, a bound is NaN, or ``lower > upper`` somewhere.
    RuntimeError
        If the active set does not settle within `max_iterations` (it cannot for a
        positive definite ``H`` in exact arithmetic; the message says so if rounding
        makes it cycle).
    numpy.linalg.LinAlgError
        If ``H`` (or a block of it) is singular in floating point.
    """
    hessian = np.asarray(hessian, dtype=float)
    gradient = np.asarray(gradient, dtype=float)
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    n = gradient.size
    if hessian.shape != (n, n) or lower.shape != (n,) or upper.shape != (n,):
        raise ValueError(f"bounded QP: hessian {hessian.shape}, gradient {gradient.shape}, "
                         f"bounds {lower.shape} / {upper.shape} do not agree")
    if not (lower <= upper).all():  # False where either is NaN, as where lower > upper
        raise ValueError("bounded QP: bounds must not be NaN and lower <= upper")
    if max_iterations is None:
        max_iterations = 4 * n + 10

    x = solve_positive_definite(hessian, -gradient) if start is None else np.array(start, dtype=float)
    if (x >= lower).all() and (x <= upper).all():  # (array methods: np.all costs 2x)
        return BoundedQpResult(x, np.zeros(n, dtype=bool), 0)
    fast = _kernel_primal_dual(hessian, gradient, lower, upper, x)
    if fast is not None:
        return fast
    x = np.minimum(np.maximum(x, lower), upper)
    at_lower = x == lower
    at_upper = (x == upper) & ~at_lower
    for iteration in range(1, max_iterations + 1):
        active = at_lower | at_upper
        free = ~active
        # The minimiser over the free variables with the active ones held.
        target = x.copy()
        if free.any():
            rhs = -(gradient[free] + hessian[np.ix_(free, active)] @ x[active])
            target[free] = solve_positive_definite(hessian[np.ix_(free, free)], rhs)
        step = target - x
        if np.any(step[free] != 0.0):
            # Walk towards it up to the first bound in the way.
            fraction, blocking, blocking_lower = 1.0, -1, False
            with np.errstate(divide="ignore", invalid="ignore"):
                down = free & (step < 0.0) & np.isfinite(lower)
                up = free & (step > 0.0) & np.isfinite(upper)
                to_lower = np.where(down, (lower - x) / step, np.inf)
                to_upper = np.where(up, (upper - x) / step, np.inf)
            j_low, j_up = int(np.argmin(to_lower)), int(np.argmin(to_upper))
            if to_lower[j_low] < fraction:
                fraction, blocking, blocking_lower = to_lower[j_low], j_low, True
            if to_upper[j_up] < fraction:
                fraction, blocking, blocking_lower = to_upper[j_up], j_up, False
            x = x + max(fraction, 0.0) * step
            if blocking >= 0:
                if blocking_lower:
                    x[blocking], at_lower[blocking] = lower[blocking], True
                else:
                    x[blocking], at_upper[blocking] = upper[blocking], True
                continue
            x[free] = target[free]
        # At the minimiser over this active set: a bound that pulls the wrong way is dropped.
        g = hessian @ x + gradient
        multiplier = np.where(at_lower, g, np.where(at_upper, -g, 0.0))  # >= 0 at the optimum
        worst = int(np.argmin(multiplier))
        if multiplier[worst] >= 0.0:
            return BoundedQpResult(x, at_lower | at_upper, iteration)
        at_lower[worst] = at_upper[worst] = False
    raise RuntimeError(f"bounded QP: the active set did not settle in {max_iterations} "
                       "iterations (rounding in an ill-conditioned Hessian)")


def solve_positive_definite(matrix, rhs):
    """``matrix^-1 rhs`` for a symmetric positive definite matrix.

    Cholesky (LAPACK ``dposv``); where that fails numerically (a matrix positive
    definite in theory but not in floating point), LU by ``numpy.linalg.solve``.

    Raises
    ------
    numpy.linalg.LinAlgError
        If the matrix is singular.
    """
    _, solution, info = lapack.dposv(matrix, rhs)
    if info != 0:
        return np.linalg.solve(matrix, rhs)
    return solution


@lru_cache(maxsize=1)
def _kernel():
    """The C iteration, or None without a compiler. Imported here, not at the top:
    :mod:`cmmvib.controller.kernel` imports :mod:`~cmmvib.controller.predictive`, which
    imports this module."""
    from cmmvib.controller.kernel import bounded_qp_function, new_array

    try:
        return bounded_qp_function(), new_array
    except BuildError:
        return None


def _kernel_primal_dual(hessian, gradient, lower, upper, x, max_iterations=8):
    """:func:`_primal_dual` in C; the numpy one where the kernel is missing or its
    Cholesky factorisation failed (numpy then falls back to LU)."""
    kernel = _kernel()
    if kernel is None:
        return _primal_dual(hessian, gradient, lower, upper, x, max_iterations)
    function, new_array = kernel
    n = x.size
    buffer, base = new_array(2 * n * n + 9 * n)  # H, g, lower, upper, x, active; work
    step = buffer.itemsize
    buffer[:n * n] = hessian.reshape(-1)
    buffer[n * n:n * n + n] = gradient
    buffer[n * n + n:n * n + 2 * n] = lower
    buffer[n * n + 2 * n:n * n + 3 * n] = upper
    buffer[n * n + 3 * n:n * n + 4 * n] = x
    offsets = [base + (n * n + i * n) * step for i in range(6)]
    status = function(n, base, *offsets[:5], max_iterations, base + (n * n + 5 * n) * step)
    if status < 0:
        return _primal_dual(hessian, gradient, lower, upper, x, max_iterations)
    if status == 0:
        return None
    active = buffer[n * n + 4 * n:n * n + 5 * n].view(np.intc)[:n] != 0
    return BoundedQpResult(buffer[n * n + 3 * n:n * n + 4 * n].copy(), active, status)


def _primal_dual(hessian, gradient, lower, upper, x, max_iterations=8):
    """The primal-dual active-set iteration (Hintermueller, Ito & Kunisch, SIAM J. Optim.
    13, 2002): guess the active bounds from the last point and its multipliers, solve,
    repeat until the guess repeats. Usually 2-3 solves; None if it has not settled in
    `max_iterations` or its answer fails the KKT check (the primal method then decides).
    """
    has_lower = np.isfinite(lower)
    has_upper = np.isfinite(upper)
    at_lower = x < lower
    at_upper = x > upper
    for iteration in range(1, max_iterations + 1):
        active = at_lower | at_upper
        free = np.flatnonzero(~active)
        held = np.flatnonzero(active)
        x = np.where(at_lower, lower, upper)
        if free.size:
            rhs = -gradient[free]
            if held.size:
                rhs -= hessian[free[:, None], held] @ x[held]
            x[free] = solve_positive_definite(hessian[free[:, None], free], rhs)
        multiplier = hessian @ x + gradient  # at a held bound: > 0 lower, < 0 upper
        multiplier[free] = 0.0
        new_lower = has_lower & (multiplier + lower > x)
        new_upper = has_upper & (x - multiplier > upper) & ~new_lower
        if (new_lower == at_lower).all() and (new_upper == at_upper).all():
            if (multiplier[at_lower] >= 0.0).all() and (multiplier[at_upper] <= 0.0).all():
                return BoundedQpResult(np.minimum(np.maximum(x, lower), upper), active, iteration)
            return None
        at_lower, at_upper = new_lower, new_upper
    return None
