"""The least-peak-to-peak bound (controller/limits.py) on the built-in FMU plant.

The programme trusts linear superposition of step responses; the optimum it returns is
replayed through the real servo and plant FMUs (calibrate.replay, a separate
simulation) and must give the peak-to-peak and the speed the programme predicts. Being a
lower bound, it must also be below the peak-to-peak of commands that keep the rules,
here the plain step and the ZV-shaped step.
"""

import pathlib

import numpy as np
import pytest

from cmmvib.calibrate.replay import replay, step_responses
from cmmvib.controller.limits import (least_peak_to_peak, levels_to_outputs,
                                     speed_change_rules)
from cmmvib.controller.shaping import ShaperFilter, zv_shaper
from cmmvib.cosim.scenario import load_scenario
from cmmvib.fmus.build import parameter_start_values

SCENARIO = pathlib.Path(__file__).resolve().parents[1] / "scenarios" / "paper_table2.yaml"
SAMPLES, REST, BUDGET = 160, 8, 18  # window, samples before the step, 45 ms
CURRENT_MARGIN = 0.97  # the programme keeps the current within 97 % of the servo's limit


def _scenario(command_v):
    # The plant starts in the direction of the move: it does not switch its
    # direction-dependent modes when the carriage passes the 1 mm/s threshold, and so
    # stays linear (in the runs the switch comes within the first millisecond).
    return load_scenario(SCENARIO, overrides=[f"plant.parameters.initial_direction={np.sign(command_v)}"])


@pytest.fixture(scope="module")
def current_limit():
    return parameter_start_values("ServoLoop")["current_limit"]


@pytest.mark.parametrize("command_v", [2.0, -2.0], ids=["start(+X)", "start(-X)"])
def test_the_optimum_is_real_and_below_every_command_that_keeps_the_rules(current_limit, command_v):
    scenario = _scenario(command_v)
    responses = step_responses(scenario, command_v, SAMPLES, rest=REST)
    current = responses.fine["servo.motor_current"]
    fine = current.size // SAMPLES
    optimum = least_peak_to_peak(responses.accel, responses.speed_fraction, current,
                                 before_v=0.0, after_v=command_v, budget_samples=BUDGET,
                                 command_limit_v=scenario.dac_range_v,
                                 current_limit_a=CURRENT_MARGIN * current_limit,
                                 current_substeps=fine)
    # The constraints hold on the linear prediction.
    assert np.all(optimum.speed_fraction[BUDGET:] >= 0.95 - 1e-9)
    assert np.all(optimum.speed_fraction >= -1e-9)
    assert np.all(np.abs(optimum.current_a) <= current_limit + 1e-6)
    assert np.all(np.abs(optimum.command_v) <= scenario.dac_range_v + 1e-9)
    assert optimum.peak_to_peak == pytest.approx(np.ptp(optimum.accel_v), rel=1e-6)

    def replayed(command):
        result = replay(scenario, np.r_[np.zeros(REST), command, np.full(40, command_v)],
                        fine_signals=("servo.motor_current",))
        accel_v = result.accel[REST:REST + SAMPLES] - np.median(result.accel[:REST])
        speed = result.velocity[REST:REST + SAMPLES] / (command_v * scenario.motion.speed_per_volt)
        return accel_v, speed, result.fine["servo.motor_current"]

    # The real FMUs, driven by the optimal command, do what the programme predicted.
    accel_v, speed, current_a = replayed(optimum.command_v)
    # (To 0.5 % of the peak-to-peak: with the full current limit in the programme the
    # replay departed by 0.8 %, the discrete servo clipping where the optimum rides the
    # limit; with CURRENT_MARGIN by 0.15 %.)
    np.testing.assert_allclose(accel_v, optimum.accel_v, atol=5e-3 * np.ptp(optimum.accel_v))
    assert np.ptp(accel_v) == pytest.approx(optimum.peak_to_peak, rel=5e-3)
    assert np.all(speed[BUDGET:] >= 0.95 - 1e-6)
    assert np.abs(current_a).max() <= current_limit * (1 + 1e-6)

    # A lower bound: the plain step and the ZV-shaped step keep the rules (checked on
    # the same linear model) and have a larger peak-to-peak.
    shaper = ShaperFilter(zv_shaper(15.0, 0.015), scenario.controller_step_ns * 1e-9)
    for command in (np.full(SAMPLES, command_v),
                    np.array([shaper.step(command_v) for _ in range(SAMPLES)])):
        w = command / command_v
        assert np.all((levels_to_outputs(responses.speed_fraction) @ w)[BUDGET:] >= 0.95)
        assert np.all(np.abs(command_v * levels_to_outputs(current, fine) @ w) <= current_limit)
        assert np.ptp(replayed(command)[0]) > 1.5 * optimum.peak_to_peak


def test_an_impossible_budget_and_a_missing_step_are_reported():
    # A first-order lag cannot reach 95 % in one sample with the command limited to 1.25x.
    n = 40
    speed = 1.0 - np.exp(-np.arange(n) / 5.0)
    with pytest.raises(RuntimeError, match="no solution"):
        least_peak_to_peak(np.diff(np.r_[0.0, speed]), speed, np.zeros(n), before_v=0.0,
                           after_v=2.0, budget_samples=1, command_limit_v=2.5, current_limit_a=1.0)
    with pytest.raises(ValueError, match="does not change"):
        least_peak_to_peak(speed, speed, speed, before_v=1.0, after_v=1.0, budget_samples=5,
                           command_limit_v=10.0, current_limit_a=1.0)


def test_least_energy_is_the_bounded_least_squares_of_j_and_beats_the_plain_step():
    # On a short exact response: the optimum is that of scipy's bounded least squares
    # on [Y; sqrt(R) step I] w ~ [0; sqrt(R) step 1], and it keeps the guard.
    from scipy.optimize import lsq_linear

    from cmmvib.controller.limits import least_energy

    scenario = load_scenario(SCENARIO)
    samples = 120
    responses = step_responses(scenario, 2.0, samples, rest=REST)
    weight, guard, fraction = 0.04, 12, 0.03
    result = least_energy(responses.accel, responses.speed_fraction, before_v=0.0, after_v=2.0,
                          guard_samples=guard, guard_fraction=fraction, weight=weight)
    Y = 2.0 * levels_to_outputs(responses.accel)
    matrix = np.vstack((Y, np.sqrt(weight) * 2.0 * np.eye(samples)))
    target = np.r_[np.zeros(samples), np.sqrt(weight) * 2.0 * np.ones(samples)]
    lower = np.full(samples, -np.inf)
    lower[guard:] = 1.0 - fraction
    w = lsq_linear(matrix, target, bounds=(lower, np.full(samples, np.inf)), method="bvls",
                   tol=1e-14).x
    np.testing.assert_allclose(result.command_v, 2.0 * w, atol=1e-6)
    assert np.all(result.command_v[guard:] >= 2.0 * (1.0 - fraction) - 1e-9)
    plain = Y @ np.ones(samples)
    assert result.energy < 0.2 * float(plain @ plain)
    assert result.peak_to_peak < np.ptp(plain)
    np.testing.assert_allclose(result.accel_v, Y @ w, atol=1e-6)


def test_the_rules_of_a_controller_blind_to_the_speed_are_kept_and_only_raise_the_bound(
        current_limit):
    # The command within the step and the tuned guard on the command (controller/limits.py)
    # are kept by each optimum, every added rule can only raise the least peak-to-peak, and
    # the optimum with both is what the real FMUs give when it is replayed through them.
    command_v, guard, fraction = 2.0, 12, 0.03
    scenario = _scenario(command_v)
    responses = step_responses(scenario, command_v, SAMPLES, rest=REST)
    current = responses.fine["servo.motor_current"]

    def optimum(**rules):
        return least_peak_to_peak(responses.accel, responses.speed_fraction, current,
                                  before_v=0.0, after_v=command_v, budget_samples=BUDGET,
                                  command_limit_v=scenario.dac_range_v,
                                  current_limit_a=CURRENT_MARGIN * current_limit,
                                  current_substeps=current.size // SAMPLES, **rules)

    free = optimum()
    within = optimum(command_range=(0.0, 1.0))
    guarded = optimum(guard_samples=guard, guard_fraction=fraction)
    both = optimum(guard_samples=guard, guard_fraction=fraction, command_range=(0.0, 1.0))
    assert np.abs(free.command_v).max() > 1.5 * command_v  # the free optimum overdrives
    for result in (within, both):
        assert np.all((result.command_v >= -1e-9) & (result.command_v <= command_v + 1e-9))
    for result in (guarded, both):
        assert np.all(result.command_v[guard:] >= (1.0 - fraction) * command_v - 1e-9)
        assert np.all(result.speed_fraction[BUDGET:] >= 0.95 - 1e-9)
    tol = 1e-9
    assert free.peak_to_peak <= within.peak_to_peak + tol
    assert free.peak_to_peak <= guarded.peak_to_peak + tol
    assert max(within.peak_to_peak, guarded.peak_to_peak) <= both.peak_to_peak + tol
    assert guarded.peak_to_peak > free.peak_to_peak * 1.05  # the guard costs something
    result = replay(scenario, np.r_[np.zeros(REST), both.command_v, np.full(40, command_v)])
    accel_v = result.accel[REST:REST + SAMPLES] - np.median(result.accel[:REST])
    assert np.ptp(accel_v) == pytest.approx(both.peak_to_peak, rel=5e-3)
    # The plain step keeps both rules, so it cannot beat their optimum.
    assert np.ptp(responses.accel * command_v) > both.peak_to_peak


def test_under_the_guard_no_stop_keeps_the_carriage_from_turning(current_limit):
    # At a stop the servo overshoots the speed it is sent (to below standstill). With at
    # most `fraction` of the step withheld from the guard on, the carriage cannot be kept
    # from turning once the overshoot is larger than that; a guard that lets the command
    # stay above the overshoot can.
    command_v, guard = 2.0, 12
    scenario = _scenario(command_v)
    responses = step_responses(scenario, command_v, SAMPLES, rest=REST)
    current = responses.fine["servo.motor_current"]
    overshoot = responses.speed_fraction.max() - 1.0
    assert overshoot > 0.03

    def stop(fraction):
        return least_peak_to_peak(
            responses.accel, responses.speed_fraction, current, before_v=command_v,
            after_v=0.0, budget_samples=BUDGET, command_limit_v=scenario.dac_range_v,
            current_limit_a=CURRENT_MARGIN * current_limit,
            base_current_a=float(current[-1]), current_substeps=current.size // SAMPLES,
            guard_samples=guard, guard_fraction=fraction)

    with pytest.raises(RuntimeError, match="no solution"):
        stop(0.03)
    result = stop(overshoot + 0.01)
    assert np.all(result.speed_fraction <= 1.0 + 1e-9)  # never past standstill


def test_empty_command_ranges_and_guards_outside_the_window_are_refused():
    n = 40
    speed = 1.0 - np.exp(-np.arange(n) / 5.0)
    common = dict(before_v=0.0, after_v=2.0, budget_samples=20, command_limit_v=10.0,
                  current_limit_a=1e3)
    with pytest.raises(ValueError, match="command_range"):
        least_peak_to_peak(speed, speed, np.zeros(n), command_range=(1.0, 0.5), **common)
    with pytest.raises(ValueError, match="guard_samples"):
        least_peak_to_peak(speed, speed, np.zeros(n), guard_samples=n, **common)
    with pytest.raises(ValueError, match="guard_fraction"):
        least_peak_to_peak(speed, speed, np.zeros(n), guard_samples=5, guard_fraction=1.5,
                           **common)


def test_speed_change_rules_check_the_speed_the_reversal_and_the_current_of_a_command():
    """On a first-order servo (speed 1 - exp(-k/4), current exp(-k/4) A per volt of step):
    the plain step keeps every rule (its speed is at 95 % from sample 12, the budget); a
    command that holds the move back breaks the speed rows, one at three times the step
    for two samples the current rows (6 A against 5), a stop that turns the carriage the
    reversal rows; the D/A range comes back in units of the step."""
    n, budget = 64, 12
    k = np.arange(n)
    speed, current = 1.0 - np.exp(-k / 4.0), np.exp(-k / 4.0)
    kwargs = dict(budget_samples=budget, command_limit_v=10.0, current_limit_a=5.0)

    def broken(A, b, levels):
        """Which groups of rows the levels break: (speed, reversal, current)."""
        bad = A @ levels > b + 1e-12
        speed_rows, reversal_rows = slice(0, n - budget), slice(n - budget, 2 * n - budget)
        return (bad[speed_rows].any(), bad[reversal_rows].any(),
                bad[reversal_rows.stop:].any())

    A, b, bounds = speed_change_rules(speed, current, before_v=0.0, after_v=2.0, **kwargs)
    assert bounds == (-5.0, 5.0)  # +-10 V over the 2 V step
    assert broken(A, b, np.ones(n)) == (False, False, False)
    assert broken(A, b, np.where(k < 20, 0.5, 1.0)) == (True, False, False)
    assert broken(A, b, np.where(k < 2, 3.0, 1.0)) == (False, False, True)
    assert broken(A, b, np.where(k < 8, -0.5, 1.0)) == (True, True, False)  # backwards first
    A, b, _ = speed_change_rules(speed, current, before_v=2.0, after_v=0.0, **kwargs)
    assert broken(A, b, np.ones(n)) == (False, False, False)
    assert broken(A, b, np.where(k < 8, 1.5, 1.0))[1]  # past standstill
    short, _, _ = speed_change_rules(speed, current, before_v=0.0, after_v=2.0,
                                     current_samples=8, **kwargs)
    assert short.shape[0] == (n - budget) + n + 2 * 8  # the current over 8 samples only


@pytest.mark.parametrize("current_samples", [None, 5])
def test_the_current_rows_are_the_servo_current_against_its_limit_on_each_side(current_samples):
    """At a stop (base current 3 A, limit 5 A) with the current sampled 3 times per
    controller sample: for random levels, the upper current rows give ``i - limit`` and the
    lower ones ``-limit - i`` at every fine sample (A w - b), with i the current computed
    here by convolving the level steps with the fine step response; with
    `current_samples` 5 only the first 5 * 3 fine samples have rows. Swapped upper and
    lower rows, or a truncation to 5 fine samples rather than 5 controller samples,
    would not give these values."""
    n, budget, substeps = 24, 12, 3
    base, limit, before, after = 3.0, 5.0, 2.0, 0.0
    fine = np.exp(-np.arange(n * substeps) / (4.0 * substeps))  # A per volt of step
    speed = 1.0 - np.exp(-np.arange(n) / 4.0)
    A, b, _ = speed_change_rules(speed, fine, before_v=before, after_v=after,
                                 budget_samples=budget, command_limit_v=10.0,
                                 current_limit_a=limit, base_current_a=base,
                                 current_substeps=substeps, current_samples=current_samples)
    rows = n * substeps if current_samples is None else current_samples * substeps
    speed_rows = (n - budget) + n  # the speed rule and the reversal rule come first
    assert A.shape == (speed_rows + 2 * rows, n) and b.shape == (A.shape[0],)
    rng = np.random.default_rng(12)
    above = below = False
    for _ in range(20):
        levels = 3.0 * rng.normal(size=n)
        steps = np.zeros(n * substeps)
        steps[::substeps] = np.diff(np.r_[0.0, levels])  # w_j - w_{j-1} at fine sample j m
        current = base + (after - before) * np.convolve(steps, fine)[:n * substeps]
        excess = A[speed_rows:] @ levels - b[speed_rows:]
        np.testing.assert_allclose(excess[:rows], current[:rows] - limit, atol=1e-12)
        np.testing.assert_allclose(excess[rows:], -limit - current[:rows], atol=1e-12)
        above |= bool(np.any(current[:rows] > limit))
        below |= bool(np.any(current[:rows] < -limit))
    assert above and below  # both sides of the limit were met
