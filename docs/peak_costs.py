"""Peak-aware costs on the exact plant: what they buy towards the peak-to-peak point.

    python docs/peak_costs.py        # about 2 minutes (15 s without the speed constraint)

On the noise-free step responses of ``scenarios/paper_table2.yaml`` (as ``docs/tradeoff.py``
and ``controller/limits.py`` use them), every command value of the 256-sample window is
chosen freely, in advance, under the tuned preset's guard on the command (from 30 ms on at
most 3 % of the step withheld), to minimise

* J with its first K samples weighted 1 + alpha: ``sum_i w_i y_i^2 + R mean(w) sum_j c_j^2``;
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
docs/controller.md ("Tried in session 13", with the J-minimising command of
``limits.least_energy``, and "the carriage speed as the law's constraint").
"""

import pathlib
import sys

import numpy as np
import scipy.optimize

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from tradeoff import CURRENT_MARGIN, SCENARIO  # noqa: E402  (the same scenario and margin)

from cmmvib.calibrate.replay import step_responses  # noqa: E402
from cmmvib.controller.bounded_qp import solve_bounded_qp  # noqa: E402
from cmmvib.controller.limits import levels_to_outputs  # noqa: E402
from cmmvib.controller.settings import TUNED  # noqa: E402
from cmmvib.cosim.scenario import load_scenario  # noqa: E402
from cmmvib.fmus.build import parameter_start_values  # noqa: E402

SAMPLES = 256
#: ZV's time to 95 % speed on this scenario [ms] (docs/results.md), the time-to-speed budget.
ZV_TIME_TO_SPEED_MS = 44.8
#: Controller samples after a step over which the speed-constrained optima keep the servo
#: current within the limit at every fine step (the current peaks in the speed change).
CURRENT_SAMPLES = 64


def events():
    """(accelerometer and speed-fraction step responses, before, after, guard sample, servo
    current step response at the fine steps [A/V], current before the step [A]) per column."""
    out = []
    for move in load_scenario(SCENARIO).motion.moves:
        scenario = load_scenario(SCENARIO, overrides=[
            f"plant.parameters.initial_direction={float(move.direction)}"])
        signed = move.direction * move.command_v
        responses = step_responses(scenario, signed, SAMPLES)
        guard = round(TUNED.speed_guard_s / (scenario.controller_step_ns * 1e-9))
        current = responses.fine["servo.motor_current"]
        running = responses.final["servo.motor_current"]
        for before, after, base in ((0.0, signed, 0.0), (signed, 0.0, running)):
            out.append((responses.accel, responses.speed_fraction, before, after, guard,
                        current, base))
    return out


def optimum(event, weights_of, weight=TUNED.control_weight, iterations=1):
    """(accelerometer, speed fraction) of the command minimising the weighted cost."""
    accel, speed, before, after, guard = event[:5]
    step = after - before
    Y = step * levels_to_outputs(accel)
    n = Y.shape[1]
    lower = np.full(n, -np.inf)
    lower[guard:] = -TUNED.speed_guard_fraction
    w = np.ones(SAMPLES)
    for _ in range(iterations):
        hessian = Y.T @ (w[:, None] * Y) + weight * step * step * w.mean() * np.eye(n)
        gradient = Y.T @ (w * (Y @ np.ones(n)))
        c = solve_bounded_qp(hessian, gradient, lower, np.full(n, np.inf)).x
        y = Y @ (1.0 + c)
        w = weights_of(w, y)
    return y, levels_to_outputs(speed) @ (1.0 + c)


def speed_constrained(event, p=2, weight=TUNED.control_weight, iterations=30,
                      dac_limit_v=10.0, sample_ms=2.5):
    """(accelerometer, speed fraction) of the command minimising J (p = 2) or the p-norm
    under the speed constraint of the module docstring instead of the command guard."""
    accel, speed, before, after, _, current, base = event
    step = after - before
    Y = step * levels_to_outputs(accel)
    V = levels_to_outputs(speed)
    substeps = current.size // SAMPLES
    C = step * levels_to_outputs(current, substeps)[:CURRENT_SAMPLES * substeps]
    limit = CURRENT_MARGIN * parameter_start_values("ServoLoop")["current_limit"]
    budget = int(np.ceil(ZV_TIME_TO_SPEED_MS / sample_ms))
    stop = abs(after) < abs(before)
    # x: the command level in units of the step (1: the plain step); at speed: V x >= 0.95
    # from the budget on; no reversal: V x >= 0 (start) or V x <= 1 (stop); the servo
    # current within the limit: |base + C x| <= limit (as controller/limits.py's programme).
    a_ineq = np.vstack([V[budget:], -V if stop else V, -C, C])
    b_ineq = np.r_[np.full(SAMPLES - budget, 0.95), np.full(SAMPLES, -1.0 if stop else 0.0),
                   np.full(C.shape[0], base - limit), np.full(C.shape[0], -base - limit)]
    low, high = sorted(((-dac_limit_v - before) / step, (dac_limit_v - before) / step))
    w = np.ones(SAMPLES)
    levels = np.ones(SAMPLES)
    for _ in range(1 if p == 2 else iterations):
        r = weight * step * step * w.mean()
        hessian = Y.T @ (w[:, None] * Y) + r * np.eye(SAMPLES)
        # The cost of the levels x: 1/2 x^T H x - r sum(x) (r (x - 1)^2 on the correction).
        result = scipy.optimize.minimize(
            lambda x: 0.5 * x @ hessian @ x - r * x.sum(), levels,
            jac=lambda x: hessian @ x - r, method="SLSQP",
            bounds=[(low, high)] * SAMPLES,
            constraints=[{"type": "ineq", "fun": lambda x: a_ineq @ x - b_ineq,
                          "jac": lambda x: a_ineq}],
            options={"maxiter": 300, "ftol": 1e-12})
        if not result.success:
            raise RuntimeError(f"SLSQP did not converge: {result.message}")
        levels = result.x
        y = Y @ levels
        w = 0.5 * w + 0.5 * np.maximum(np.abs(y) / np.abs(y).max(), 1e-3) ** (p - 2)
    return Y @ levels, V @ levels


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
    none = [e[0] * (e[3] - e[2]) for e in columns]
    report("J (the law's cost, plain)", [optimum(e, lambda w, y: w) for e in columns], none)
    for alpha, first in ((2, 16), (5, 16), (10, 16), (5, 24)):
        fixed = np.ones(SAMPLES)
        fixed[:first] += alpha
        report(f"J, first {2.5 * first:.0f} ms x{1 + alpha}",
               [optimum(e, lambda w, y, f=fixed: f, iterations=2) for e in columns], none)
    for p in (4, 6):
        def reweight(w, y, p=p):
            return 0.5 * w + 0.5 * np.maximum(np.abs(y) / np.abs(y).max(), 1e-3) ** (p - 2)
        report(f"p-norm, p = {p}", [optimum(e, reweight, iterations=40) for e in columns], none)
    for p in (2, 4):
        report(f"{'J' if p == 2 else f'p-norm, p = {p}'}, speed constraint",
               [speed_constrained(e, p) for e in columns], none)


if __name__ == "__main__":
    main()
