"""Peak-aware costs on the exact plant: what they buy towards the peak-to-peak point.

    python docs/peak_costs.py        # about 2 minutes (15 s without the speed constraint)

On the noise-free step responses of ``scenarios/paper_table2.yaml`` (as ``docs/tradeoff.py``
and ``controller/limits.py`` use them), every command value of the 256-sample window is
chosen freely, in advance, under the tuned preset's guard on the command (from 30 ms on at
most 3 % of the step withheld), to minimise

* J with its first K samples weighted 1 + alpha: ``sum_i w_i y_i^2 + R mean(w) sum_j c_j^2``;
* J plus a penalty on the rate of the total command, ``lambda sum_j (u_j - u_(j-1))^2``
  (GPC's move suppression; session 19);
* a p-norm of the accelerometer, ``sum_i |y_i|^p + R ...``, by iteratively reweighted least
  squares (the weights ``|y_i|^(p - 2)``, damped by half at each of 40 iterations).

Then the same costs (J, p = 4) with the guard on the command replaced by a constraint on the
carriage speed itself: from the sample ZV's move is at 95 % speed on (44.8 ms,
``docs/results.md``: the 45.0 ms sample, as ``docs/tradeoff.py``'s linear programme), the
speed stays at 95 % or more of the change; it never reverses (a start does not go backwards,
a stop not past standstill), the command stays in the D/A range and the servo current within
97 % of its limit over the first 64 samples, at every fine step (as the linear programme;
without it the p-norm's command drives 21-23 A against 15). This is what a law that knew the
carriage speed could do (session 15; ``docs/controller.md``). SLSQP solves these (the p-norm
with 30 reweightings), in most of the time the script takes.

It prints the peak-to-peak and J reductions against no control per column, start(+X) /
stop(+X) / start(-X) / stop(-X), and the controller sample at which the carriage is at 95 %
of its speed after each start (ZV's time to speed is 44.8 ms). The figures are quoted in
docs/controller.md: "Tried in session 13" (with the J-minimising command of
``limits.least_energy``), "the carriage speed as the law's constraint" and, for the command
rate, "Where the controlled peak sits".
"""

import pathlib
import sys
from typing import NamedTuple

import numpy as np
import scipy.optimize

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from tradeoff import CURRENT_MARGIN, SCENARIO  # noqa: E402  (the same scenario and margin)

from cmmvib.calibrate.replay import step_responses  # noqa: E402
from cmmvib.controller.bounded_qp import solve_bounded_qp  # noqa: E402
from cmmvib.controller.limits import levels_to_outputs, speed_change_rules  # noqa: E402
from cmmvib.controller.settings import TUNED  # noqa: E402
from cmmvib.cosim.scenario import load_scenario  # noqa: E402
from cmmvib.fmus.build import parameter_start_values  # noqa: E402

SAMPLES = 256
#: ZV's time to 95 % speed on this scenario [ms] (docs/results.md), the time-to-speed budget.
ZV_TIME_TO_SPEED_MS = 44.8
#: Controller samples after a step over which the speed-constrained optima keep the servo
#: current within the limit at every fine step (the current peaks in the speed change).
CURRENT_SAMPLES = 64


class Column(NamedTuple):
    """One event column: the unit step responses and the step."""

    accel: np.ndarray  # accelerometer per volt of command step, at the controller samples
    speed: np.ndarray  # speed fraction per unit step
    before: float  # reference before and after the step [V]
    after: float
    guard: int  # the tuned guard's first sample
    current: np.ndarray  # servo current per volt at the fine steps [A/V]
    base_current: float  # servo current before the step [A]
    sample_s: float  # controller sample time
    dac_limit_v: float


def events():
    """The four columns, start(+X) / stop(+X) / start(-X) / stop(-X)."""
    out = []
    for move in load_scenario(SCENARIO).motion.moves:
        scenario = load_scenario(SCENARIO, overrides=[
            f"plant.parameters.initial_direction={float(move.direction)}"])
        signed = move.direction * move.command_v
        responses = step_responses(scenario, signed, SAMPLES)
        sample_s = scenario.controller_step_ns * 1e-9
        guard = round(TUNED.speed_guard_s / sample_s)
        current = responses.fine["servo.motor_current"]
        running = responses.final["servo.motor_current"]
        for before, after, base in ((0.0, signed, 0.0), (signed, 0.0, running)):
            out.append(Column(responses.accel, responses.speed_fraction, before, after, guard,
                              current, base, sample_s, scenario.dac_range_v))
    return out


def p_norm_weights(p):
    """The reweighting of a p-norm: ``|y_i|^(p - 2)`` (scaled, floored), damped by half."""
    def reweight(w, y):
        return 0.5 * w + 0.5 * np.maximum(np.abs(y) / np.abs(y).max(), 1e-3) ** (p - 2)
    return reweight


def optimum(event, weights_of, weight=TUNED.control_weight, iterations=1, rate_weight=0.0):
    """(accelerometer, speed fraction) of the command minimising the weighted cost.

    With `rate_weight` lambda the cost also counts ``lambda sum_j (u_j - u_(j-1))^2``, the
    rate of the total command u (u_(-1): the level before the step), GPC's move suppression.
    """
    step = event.after - event.before
    Y = step * levels_to_outputs(event.accel)
    n = Y.shape[1]
    lower = np.full(n, -np.inf)
    lower[event.guard:] = -TUNED.speed_guard_fraction
    # The levels are 1 + c (units of the step, 0 before it): their rate is D c + e_0.
    difference = np.eye(n) - np.eye(n, k=-1)
    rate = rate_weight * step * step
    w = np.ones(SAMPLES)
    for _ in range(iterations):
        hessian = (Y.T @ (w[:, None] * Y) + weight * step * step * w.mean() * np.eye(n)
                   + rate * difference.T @ difference)
        gradient = Y.T @ (w * (Y @ np.ones(n))) + rate * difference[0]
        c = solve_bounded_qp(hessian, gradient, lower, np.full(n, np.inf)).x
        y = Y @ (1.0 + c)
        w = weights_of(w, y)
    return y, levels_to_outputs(event.speed) @ (1.0 + c)


def speed_constrained(event, weights_of, weight=TUNED.control_weight, iterations=1):
    """(accelerometer, speed fraction) of the command minimising the weighted cost, as
    :func:`optimum`, under the rules of ``limits.least_peak_to_peak`` (the speed, no
    reversal, the D/A range, the current over the first `CURRENT_SAMPLES`) instead of
    the command guard."""
    step = event.after - event.before
    Y = step * levels_to_outputs(event.accel)
    # x: the command level in units of the step (1: the plain step); A x <= b.
    A, b, (low, high) = speed_change_rules(
        event.speed, event.current, before_v=event.before, after_v=event.after,
        budget_samples=int(np.ceil(ZV_TIME_TO_SPEED_MS * 1e-3 / event.sample_s)),
        command_limit_v=event.dac_limit_v,
        current_limit_a=CURRENT_MARGIN * parameter_start_values("ServoLoop")["current_limit"],
        base_current_a=event.base_current, current_substeps=event.current.size // SAMPLES,
        current_samples=CURRENT_SAMPLES)
    w = np.ones(SAMPLES)
    levels = np.ones(SAMPLES)
    for _ in range(iterations):
        r = weight * step * step * w.mean()
        hessian = Y.T @ (w[:, None] * Y) + r * np.eye(SAMPLES)
        # The cost of the levels x: 1/2 x^T H x - r sum(x) (r (x - 1)^2 on the correction).
        result = scipy.optimize.minimize(
            lambda x: 0.5 * x @ hessian @ x - r * x.sum(), levels,
            jac=lambda x: hessian @ x - r, method="SLSQP",
            bounds=[(low, high)] * SAMPLES,
            constraints=[{"type": "ineq", "fun": lambda x: b - A @ x, "jac": lambda x: -A}],
            options={"maxiter": 300, "ftol": 1e-12})
        if not result.success:
            raise RuntimeError(f"SLSQP did not converge: {result.message}")
        levels = result.x
        w = weights_of(w, Y @ levels)
    return Y @ levels, levels_to_outputs(event.speed) @ levels


def report(label, results, none):
    ptp = [100 * (1 - np.ptp(y) / np.ptp(n)) for (y, _), n in zip(results, none)]
    j = [100 * (1 - (y @ y) / (n @ n)) for (y, _), n in zip(results, none)]
    # The starts; 1e-9 below 0.95: the constrained optima meet the rule to the solver's tolerance.
    at_speed = [2.5 * int(np.argmax(s >= 0.95 - 1e-9)) for _, s in results[::2]]
    print(f"{label:34s} peak-to-peak {' / '.join(f'{v:.1f}' for v in ptp)} %   "
          f"J {' / '.join(f'{v:.1f}' for v in j)} %   95 % speed at the "
          f"{' / '.join(f'{v:.1f}' for v in at_speed)} ms sample")


def main():
    columns = events()
    none = [e.accel * (e.after - e.before) for e in columns]
    report("J (the law's cost, plain)", [optimum(e, lambda w, y: w) for e in columns], none)
    for alpha, first in ((2, 16), (5, 16), (10, 16), (5, 24)):
        fixed = np.ones(SAMPLES)
        fixed[:first] += alpha
        report(f"J, first {2.5 * first:.0f} ms x{1 + alpha}",
               [optimum(e, lambda w, y, f=fixed: f, iterations=2) for e in columns], none)
    for rate in (0.03, 0.3, 3.0):
        report(f"J + {rate:g} x command rate^2", [optimum(e, lambda w, y: w, rate_weight=rate)
                                                 for e in columns], none)
    for p in (4, 6):
        report(f"p-norm, p = {p}", [optimum(e, p_norm_weights(p), iterations=40)
                                    for e in columns], none)
    report("J, speed constraint",
           [speed_constrained(e, lambda w, y: w) for e in columns], none)
    report("p-norm, p = 4, speed constraint",
           [speed_constrained(e, p_norm_weights(4), iterations=30) for e in columns], none)


if __name__ == "__main__":
    main()
