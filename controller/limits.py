"""What any controller acting through the velocity command can achieve: a linear programme.

The plant is linear while the servo current stays within its limit, so after a step of
the reference the accelerometer, the carriage velocity and the servo current are sums
of their responses to the steps of the command. Given those responses to a unit step
(measured on the noise-free plant), :func:`least_peak_to_peak` chooses *every* command
value of a window freely, with exact knowledge of the plant and in advance (a bound, not
a controller), to minimise the peak-to-peak of the accelerometer over the window,
subject to

* the speed change having reached ``speed_fraction`` (95 %) at ``budget_samples`` and
  staying there to the end of the window (the time-to-speed rule of the issue, for the
  fall of the speed at a stop as well),
* the carriage never reversing (at a start it does not move backwards, at a stop it does
  not go past standstill: the plant's direction-dependent modes then stay those of the
  response),
* the D/A range and the servo current limit (where the linear model holds).

Two rules of a real controller can be added, to see what each costs: a range of the
command within the D/A range (``command_range``; ``(0, 1)``: never beyond the new level
and never against the step), and the time-to-speed guard of the tuned controller, which
cannot see the carriage speed and so keeps the rule on its command instead
(``guard_samples``, ``guard_fraction``: from that sample on at most that fraction of the
step withheld, as in :func:`least_energy`).

Leaving out any other rule (travel, the rest of the event window) only lowers the
optimum, so the result is a lower bound of the event's peak-to-peak for every controller
that keeps the servo out of current saturation. Solved by HiGHS
(``scipy.optimize.linprog``); ``docs/tradeoff.py`` applies it to the built-in plant.
"""

import dataclasses

import numpy as np
import scipy.optimize

from cmmvib.controller.bounded_qp import solve_bounded_qp

__all__ = ["LeastPeakToPeak", "least_peak_to_peak", "levels_to_outputs", "LeastEnergy",
           "least_energy", "speed_change_rules"]


@dataclasses.dataclass(frozen=True)
class LeastPeakToPeak:
    """The optimum of :func:`least_peak_to_peak`.

    Attributes
    ----------
    peak_to_peak : float
        Least peak-to-peak of the accelerometer over the window [V].
    command_v : ndarray, shape (samples,)
        The optimal command, one value per controller sample from the step on [V].
    accel_v : ndarray, shape (samples,)
        The accelerometer change it gives (the linear prediction) [V].
    speed_fraction : ndarray, shape (samples,)
        The speed change in units of the step's.
    current_a : ndarray, shape (samples * current_substeps,)
        The servo current [A].
    """

    peak_to_peak: float
    command_v: np.ndarray
    accel_v: np.ndarray
    speed_fraction: np.ndarray
    current_a: np.ndarray


def levels_to_outputs(unit_step_response, substeps=1):
    """Matrix mapping command levels ``w_0..w_{n-1}`` (``w_{-1} = 0``) to outputs.

    ``y_i = sum_j s_{i - j m} (w_j - w_{j-1})`` for the unit step response ``s`` sampled
    ``m = substeps`` times per command sample (``s`` has ``n m`` values; rows: its samples).
    """
    s = np.asarray(unit_step_response, dtype=float)
    m = int(substeps)
    n = s.size // m
    lag = np.arange(s.size)[:, None] - m * np.arange(n)[None, :]
    steps = np.where(lag >= 0, s[np.clip(lag, 0, None)], 0.0)
    return steps - np.c_[steps[:, 1:], np.zeros(s.size)]


def least_peak_to_peak(accel_step, speed_step, current_step, *, before_v, after_v,
                       budget_samples, command_limit_v, current_limit_a, base_current_a=0.0,
                       current_substeps=1, speed_fraction=0.95, command_range=None,
                       guard_samples=None, guard_fraction=0.0):
    """Least accelerometer peak-to-peak of a speed change within a time budget.

    Parameters
    ----------
    accel_step : array_like, shape (n,)
        Accelerometer change per volt of command step, at the controller samples from the
        step on [V/V].
    speed_step : array_like, shape (n,)
        Speed change in units of the final one (0 -> 1), per unit command step.
    current_step : array_like, shape (n * current_substeps,)
        Servo current change per volt of command step [A/V], sampled
        `current_substeps` times per controller sample (the limit is then kept between
        the controller samples too).
    before_v, after_v : float
        The reference before and after the step [V].
    budget_samples : int
        The speed change must have reached `speed_fraction` at this sample and stay there.
    command_limit_v, current_limit_a : float
        D/A range and servo current limit.
    base_current_a : float, optional
        Servo current before the step [A].
    command_range : tuple of float, optional
        ``(low, high)`` bounds of the command in units of the step from the level before
        it (0 the old level, 1 the new one), within the D/A range. None: the D/A range.
    guard_samples : int, optional
        From this sample on the command withholds at most `guard_fraction` of the step
        (its level is at least ``1 - guard_fraction`` in units of the step). None: no guard.
    guard_fraction : float, optional

    Returns
    -------
    LeastPeakToPeak

    Raises
    ------
    ValueError
        Inconsistent lengths, no step, a budget or guard outside the window, or an
        empty command range.
    RuntimeError
        The programme has no solution (e.g. the budget is shorter than the servo allows).
    """
    accel_step, speed_step, current_step = (np.asarray(x, dtype=float)
                                            for x in (accel_step, speed_step, current_step))
    n = accel_step.size
    if speed_step.size != n or current_step.size != n * int(current_substeps):
        raise ValueError("the step responses must cover the same window (the current with "
                         "current_substeps values per sample)")
    step = _step(before_v, after_v)
    if not 0 <= budget_samples < n:
        raise ValueError(f"budget_samples must be in 0..{n - 1}, got {budget_samples}")
    if guard_samples is not None and not (0 <= guard_samples < n and 0 <= guard_fraction <= 1):
        raise ValueError(f"guard_samples must be in 0..{n - 1} and guard_fraction in [0, 1], "
                         f"got {guard_samples}, {guard_fraction}")
    # In units of the step: w = (u - before) / step, 0 before the step, 1 for the plain step.
    Y = step * levels_to_outputs(accel_step)
    rules, limits, (low, high) = speed_change_rules(
        speed_step, current_step, before_v=before_v, after_v=after_v,
        budget_samples=budget_samples, command_limit_v=command_limit_v,
        current_limit_a=current_limit_a, base_current_a=base_current_a,
        current_substeps=current_substeps, speed_fraction=speed_fraction)
    a_ub = np.vstack([np.c_[Y, -np.ones(n), np.zeros(n)],        # y <= z_max
                      np.c_[-Y, np.zeros(n), np.ones(n)],        # y >= z_min
                      np.c_[rules, np.zeros((rules.shape[0], 2))]])
    b_ub = np.r_[np.zeros(2 * n), limits]
    if command_range is not None:
        low, high = max(low, float(command_range[0])), min(high, float(command_range[1]))
        if not low <= high:
            raise ValueError(f"command_range {tuple(command_range)} leaves no command within "
                             f"the D/A range of +-{command_limit_v} V")
    bounds = np.tile([low, high], (n, 1))
    if guard_samples is not None:
        bounds[guard_samples:, 0] = np.maximum(low, 1.0 - guard_fraction)
    result = scipy.optimize.linprog(np.r_[np.zeros(n), 1.0, -1.0], A_ub=a_ub, b_ub=b_ub,
                                    bounds=[tuple(b) for b in bounds] + [(None, None)] * 2,
                                    method="highs")
    if result.status != 0:
        raise RuntimeError(f"the least-peak-to-peak programme has no solution: {result.message}")
    w = result.x[:n]
    return LeastPeakToPeak(float(result.fun), before_v + step * w, Y @ w,
                           levels_to_outputs(speed_step) @ w,
                           base_current_a + step * levels_to_outputs(current_step,
                                                                     current_substeps) @ w)


def speed_change_rules(speed_step, current_step, *, before_v, after_v, budget_samples,
                       command_limit_v, current_limit_a, base_current_a=0.0, current_substeps=1,
                       speed_fraction=0.95, current_samples=None):
    """The rules of :func:`least_peak_to_peak` on the command levels, for other costs too.

    The levels are ``w = (u - before) / step`` (0 before the step, 1 for the plain step).

    Parameters
    ----------
    speed_step, current_step, before_v, after_v, budget_samples, command_limit_v,
    current_limit_a, base_current_a, current_substeps, speed_fraction
        As :func:`least_peak_to_peak`.
    current_samples : int, optional
        Keep the current within its limit over the first this many controller samples
        only (None: the whole window).

    Returns
    -------
    tuple
        ``(A, b, (low, high))``: ``A w <= b`` holds the speed at `speed_fraction` from
        `budget_samples` on, no reversal and the servo current within its limit; low and
        high bound every level to the D/A range.
    """
    step = _step(before_v, after_v)
    n = np.asarray(speed_step).size
    # At a start the speed change may not go below 0 (backwards), at a stop not above 1
    # (past standstill).
    stop = abs(after_v) < abs(before_v)
    reversal = 1.0 if stop else -1.0
    V = levels_to_outputs(speed_step)
    C = step * levels_to_outputs(current_step, current_substeps)
    if current_samples is not None:
        C = C[:int(current_samples) * int(current_substeps)]
    rows = n - budget_samples
    A = np.vstack([-V[budget_samples:], reversal * V, C, -C])
    b = np.r_[-speed_fraction * np.ones(rows), (1.0 if stop else 0.0) * np.ones(n),
              (current_limit_a - base_current_a) * np.ones(C.shape[0]),
              (current_limit_a + base_current_a) * np.ones(C.shape[0])]
    low, high = sorted(((-command_limit_v - before_v) / step, (command_limit_v - before_v) / step))
    return A, b, (low, high)


@dataclasses.dataclass(frozen=True)
class LeastEnergy:
    """The optimum of :func:`least_energy`.

    Attributes
    ----------
    peak_to_peak : float
        Accelerometer peak-to-peak over the window of the optimal command [V].
    energy : float
        Its sum of squared accelerometer samples over the window [V^2].
    command_v : ndarray, shape (samples,)
    accel_v : ndarray, shape (samples,)
    speed_fraction : ndarray, shape (samples,)
    """

    peak_to_peak: float
    energy: float
    command_v: np.ndarray
    accel_v: np.ndarray
    speed_fraction: np.ndarray


def _step(before_v, after_v):
    """The reference step [V]; an error if there is none."""
    step = float(after_v) - float(before_v)
    if step == 0.0:
        raise ValueError("the reference does not change: there is no speed change to plan")
    return step


def least_energy(accel_step, speed_step, *, before_v, after_v, guard_samples, guard_fraction,
                 weight):
    """The command a J-minimising controller would send on the exact plant, under a guard.

    Minimises ``sum_i y_i^2 + R sum_j (u_j - after_v)^2`` over every command value of the
    window (``u_j - after_v`` is the correction), with the plant known exactly and in
    advance, subject to the time-to-speed guard of the tuned controller: from sample
    `guard_samples` on the correction withholds at most `guard_fraction` of the step.
    It is close to what the adaptive controller's cost aims at, with a perfect model and
    an unlimited horizon, but relaxed in two ways: R weighs the correction sent (the law
    weighs its output before the washout, which differs by the washout's state), and the
    washout's condition that the correction returns all the travel it holds back is left
    out (the optimum keeps about 3 samples of full-speed travel). Its peak-to-peak shows
    how far minimising an energy goes towards a small peak-to-peak
    (:func:`least_peak_to_peak` minimises that directly).

    Parameters
    ----------
    accel_step, speed_step : array_like, shape (n,)
        As for :func:`least_peak_to_peak`.
    before_v, after_v : float
    guard_samples : int
    guard_fraction : float
    weight : float
        R [1], as the controller's ``control_weight``.

    Returns
    -------
    LeastEnergy
    """
    accel_step, speed_step = (np.asarray(x, dtype=float) for x in (accel_step, speed_step))
    n = accel_step.size
    if speed_step.size != n:
        raise ValueError("the step responses must cover the same window")
    step = _step(before_v, after_v)
    if not 0 <= guard_samples < n or not weight > 0:
        raise ValueError(f"guard_samples must be in 0..{n - 1} and weight > 0, got "
                         f"{guard_samples}, {weight}")
    # In units of the step: w = 1 + c, c the correction.
    Y = step * levels_to_outputs(accel_step)
    V = levels_to_outputs(speed_step)
    hessian = Y.T @ Y + weight * step * step * np.eye(n)
    gradient = Y.T @ (Y @ np.ones(n))
    lower = np.full(n, -np.inf)
    lower[guard_samples:] = -float(guard_fraction)
    c = solve_bounded_qp(hessian, gradient, lower, np.full(n, np.inf)).x
    w = 1.0 + c
    y = Y @ w
    return LeastEnergy(float(np.ptp(y)), float(y @ y), before_v + step * w, y, V @ w)
