"""Closed loop on a lightly damped mode (17 Hz, zeta 0.015, 400 Hz), without FMUs.

The plant (:mod:`cmmvib.controller.mode_plant`) is the exact zero-order-hold
discretisation of a velocity servo, a base-excited mode and an accelerometer,
so the measurement holds the rigid-body acceleration of every move as well as
the vibration. Three cycles of +X and -X moves; figures of the last cycle.
"""

import dataclasses

import numpy as np
import pytest

from cmmvib.controller.adaptive import AdaptiveController, FixedModelController
from cmmvib.controller.mode_plant import ModePlant, ModePlantParameters
from cmmvib.controller.settings import PAPER, TUNED
from cmmvib.controller.shaping import ShaperFilter, zv_shaper

RATE_HZ, COMMAND_V, MOVE_S, DWELL_S, CYCLES = 400.0, 2.0, 1.0, 0.6, 3
OFFSET_V = 0.02
PARAMETERS = ModePlantParameters(noise_v=0.005, offset_v=OFFSET_V)
SPEED_M_PER_S = COMMAND_V * PARAMETERS.velocity_per_volt


def _program(idle_direction=None):
    """The moves; the direction through each dwell is the move's, or `idle_direction`
    (0: what the motion program says at rest, which the rest scheduling needs)."""
    move, dwell = int(MOVE_S * RATE_HZ), int(DWELL_S * RATE_HZ)
    reference, direction = [], []
    for _ in range(CYCLES):
        for sign in (1.0, -1.0):
            reference += [sign * COMMAND_V] * move + [0.0] * dwell
            direction += [sign] * move + [sign if idle_direction is None else idle_direction] * dwell
    return np.array(reference), np.array(direction), move, dwell


def _run(policy, idle_direction=None):
    """Run the program; policy(y, reference, direction) -> command, or None for no control."""
    reference, direction, move, dwell = _program(idle_direction)
    plant = ModePlant(PARAMETERS, seed=7)
    y = np.empty(reference.size)
    position = np.empty(reference.size)
    velocity = np.empty(reference.size)
    for k in range(reference.size):
        y[k] = plant.measure()
        command = reference[k] if policy is None else policy(y[k], reference[k], direction[k])
        assert np.isfinite(command) and abs(command) <= 10.0
        plant.step(command)
        position[k], velocity[k] = plant.position_m, plant.state[0]
    # The motion events of the last cycle: start(+X), stop(+X), start(-X), stop(-X).
    period = move + dwell
    first = 2 * (CYCLES - 1) * period
    events = [first, first + move, first + period, first + period + move]
    energy = [float(np.sum((y[e + 1:e + 257] - OFFSET_V) ** 2)) for e in events]
    travel = [position[first + period - 1] - position[first - 1],
              position[first + 2 * period - 1] - position[first + period - 1]]
    rise = []
    for start in (events[0], events[2]):
        reached = np.abs(velocity[start:start + 200]) >= 0.95 * SPEED_M_PER_S
        rise.append(int(np.argmax(reached)) if reached.any() else np.inf)
    return energy, np.array(travel), np.array(rise)


@pytest.fixture(scope="module")
def uncontrolled():
    return _run(None)


@pytest.fixture(scope="module")
def zv():
    shaper = ShaperFilter(zv_shaper(PARAMETERS.frequency_hz, PARAMETERS.damping_ratio),
                          1.0 / RATE_HZ)
    return _run(lambda y, reference, direction: shaper.step(reference))


def test_uncontrolled_move_travels_as_commanded(uncontrolled):
    _, travel, rise = uncontrolled
    expected = SPEED_M_PER_S * MOVE_S
    np.testing.assert_allclose(travel, [expected, -expected], rtol=1e-3)
    # First-order servo: 95 % of the speed after 3 time constants (+ one sample).
    assert np.all(rise <= 3 * PARAMETERS.servo_time_constant_s * RATE_HZ + 1)


def test_zv_baseline_removes_the_mode_and_delays_the_move(uncontrolled, zv):
    energy0, _, rise0 = uncontrolled
    energy, travel, rise = zv
    assert np.all(np.array(energy) < 0.2 * np.array(energy0))
    np.testing.assert_allclose(travel, uncontrolled[1], rtol=0.01)
    half_period_samples = 0.5 / PARAMETERS.frequency_hz * RATE_HZ
    assert np.all(rise >= rise0 + np.floor(half_period_samples) - 1)


@pytest.mark.parametrize("changes", [{}, {"rest_direction_lag_s": 0.0}, {"rest_direction_switches": 0}],
                         ids=["tuned", "not-scheduled-at-rest", "rest-switches-unlimited"])
def test_adaptive_controller_reduces_vibration_and_keeps_the_move(uncontrolled, zv, changes):
    # With the direction 0 at rest, as the motion program gives it (the rest scheduling
    # acts only then; the three variants give different commands).
    energy0, travel0, _ = uncontrolled
    controller = AdaptiveController(dataclasses.replace(TUNED, **changes))
    energy, travel, rise = _run(controller.step, idle_direction=0.0)
    improvement = 1.0 - np.array(energy) / np.array(energy0)
    assert np.all(improvement >= 0.75), improvement
    # Travel within 1 % of the uncontrolled move, speed reached no later than behind ZV.
    np.testing.assert_allclose(travel, travel0, rtol=0.01)
    assert np.all(rise <= zv[2]), (rise, zv[2])


def test_paper_preset_also_reduces_vibration_without_losing_travel(uncontrolled):
    energy0, travel0, _ = uncontrolled
    controller = AdaptiveController(PAPER)
    energy, travel, _ = _run(controller.step)
    assert sum(energy) < 0.7 * sum(energy0)
    np.testing.assert_allclose(travel, travel0, rtol=0.01)


def test_the_washout_is_what_keeps_the_travel(uncontrolled, zv):
    # The design question of docs/controller.md: applied directly, the correction
    # also minimises the rigid-body acceleration and its net integral costs
    # travel (and time to speed); through the washout its integral is zero.
    travel0, zv_rise = uncontrolled[1], zv[2]
    errors, nets, rises = {}, {}, {}
    for corner_hz in (0.0, TUNED.washout_corner_hz):
        controller = AdaptiveController(dataclasses.replace(TUNED, washout_corner_hz=corner_hz))
        sent, references = [], []

        def policy(y, reference, direction):
            command = controller.step(y, reference, direction)
            sent.append(controller.last_record.correction_v)
            references.append(reference)
            return command

        _, travel, rises[corner_hz] = _run(policy)
        errors[corner_hz] = np.max(np.abs(travel / travel0 - 1.0))
        # The net correction sent over each move and its dwell [V s] (the move's travel
        # error is that times the speed per volt), summed over every move of the run.
        moving = np.asarray(references) != 0.0
        starts = np.flatnonzero(np.r_[moving[0], moving[1:] & ~moving[:-1]])
        bounds = np.r_[starts, moving.size]
        assert starts.size == 2 * CYCLES
        nets[corner_hz] = sum(abs(sum(sent[a:b])) for a, b in zip(bounds[:-1], bounds[1:])) / RATE_HZ
    washout = TUNED.washout_corner_hz
    assert errors[washout] < 1e-3 and errors[0.0] > 3 * errors[washout]  # (5x measured)
    assert nets[0.0] > 20 * nets[washout]  # (54x measured; with control at rest 34x)
    assert np.all(rises[washout] <= zv_rise) and np.any(rises[0.0] > zv_rise)


def test_fixed_model_controller_with_a_batch_identified_model(uncontrolled):
    energy0, travel0, _ = uncontrolled
    # Identify ARX(4, 3) once, by batch least squares on open-loop data with noise.
    rng = np.random.default_rng(3)
    plant = ModePlant(PARAMETERS, seed=11)
    u = np.repeat(rng.choice([-2.0, 0.0, 2.0], size=200), 10)
    y = np.empty(u.size)
    for k, value in enumerate(u):
        y[k] = plant.measure() - OFFSET_V
        plant.step(value)
    n = 4
    rows = [np.concatenate([y[t - n:t][::-1], u[t - n:t][::-1]]) for t in range(n, u.size)]
    theta, *_ = np.linalg.lstsq(np.array(rows), y[n:], rcond=None)
    controller = FixedModelController(theta[:n], theta[n:], TUNED, noise_mean_v=OFFSET_V)
    energy, travel, _ = _run(controller.step)
    assert np.all(np.array(energy) < 0.5 * np.array(energy0))
    np.testing.assert_allclose(travel, travel0, rtol=0.01)


def test_a_reference_ramp_trades_time_to_speed_for_vibration(uncontrolled):
    # reference_ramp_s: less rigid-body acceleration and less excitation of the mode,
    # paid for with time to speed; the travel stays that of the uncontrolled move.
    _, travel0, rise0 = uncontrolled
    results = {}
    for ramp_s in (0.0, 0.03):
        controller = AdaptiveController(dataclasses.replace(TUNED, reference_ramp_s=ramp_s))
        results[ramp_s] = _run(controller.step)
    (energy_step, _, rise_step), (energy_ramp, travel, rise_ramp) = results[0.0], results[0.03]
    np.testing.assert_allclose(travel, travel0, rtol=1e-3)
    assert np.all(np.array(energy_ramp) < np.array(energy_step))
    assert np.all(rise_ramp > rise_step)


def test_the_speed_guard_keeps_the_time_to_speed_and_the_travel(uncontrolled, zv):
    # A law that holds the move back (one move, N_p 8, R 0.1 here) reaches speed after
    # ZV; the guard (from 30 ms after a step the correction never withholds more than
    # 3 % of the step) brings it before, with the travel still that of the uncontrolled move.
    # The guard acts on the command, not the speed, so it guarantees no time: with the
    # direction 0 at rest (the motion program's) this law reaches speed one sample after ZV
    # at start(+X), 22 against 21 samples. The tuned law keeps it there (test above).
    _, travel0, _ = uncontrolled
    aggressive = dataclasses.replace(TUNED, prediction_horizon=8, control_horizon=1,
                                     control_weight=0.1, speed_guard_s=0.0)
    _, travel_off, rise_off = _run(AdaptiveController(aggressive).step)
    guarded = dataclasses.replace(aggressive, speed_guard_s=0.03)
    _, travel_on, rise_on = _run(AdaptiveController(guarded).step)
    assert np.any(rise_off > zv[2]), (rise_off, zv[2])
    assert np.all(rise_on <= zv[2]), (rise_on, zv[2])
    np.testing.assert_allclose(travel_on, travel0, rtol=1e-3)
    np.testing.assert_allclose(travel_off, travel0, rtol=1e-3)


def test_reusing_the_law_while_the_identifier_holds_its_model_changes_nothing(monkeypatch):
    # Outside the adaptation windows the model, and so the law and the stability
    # figures, are the last sample's; the core then reuses them. The commands must be
    # those of a controller that rebuilds everything at every sample.
    from cmmvib.controller.adaptive import PredictiveCore

    reference, direction, _, _ = _program()

    def commands():
        controller = AdaptiveController(TUNED)
        plant = ModePlant(PARAMETERS, seed=7)
        sent = []
        for k in range(reference.size):
            sent.append(controller.step(plant.measure(), reference[k], direction[k]))
            plant.step(sent[-1])
        return np.array(sent)

    reused = []
    original = PredictiveCore.compute

    def counting(self, model, reference_v, check_stability, model_changed=True, guard=None):
        reused.append(not model_changed)
        return original(self, model, reference_v, check_stability, model_changed, guard)

    monkeypatch.setattr(PredictiveCore, "compute", counting)
    cached = commands()
    assert 0.2 < np.mean(reused) < 0.9  # the reuse did happen, and not always
    monkeypatch.setattr(PredictiveCore, "compute",
                        lambda self, model, reference_v, check_stability, model_changed=True,
                        guard=None: original(self, model, reference_v, check_stability, True, guard))
    np.testing.assert_array_equal(cached, commands())


def test_the_travel_weight_holds_less_travel_back(uncontrolled):
    # With travel_weight q the law's cost counts the washout state (the travel its
    # correction holds back): the largest held-back travel falls, J rises, travel stays.
    _, travel0, _ = uncontrolled
    held, energies = {}, {}
    for q in (0.0, 3.0):
        controller = AdaptiveController(dataclasses.replace(TUNED, travel_weight=q))
        largest = [0.0]

        def policy(y, reference, direction, controller=controller, largest=largest):
            command = controller.step(y, reference, direction)
            largest[0] = max(largest[0], abs(controller.core.washout.state))
            return command

        energy, travel, _ = _run(policy)
        np.testing.assert_allclose(travel, travel0, rtol=0.01)
        held[q], energies[q] = largest[0], sum(energy)
    assert held[3.0] < 0.7 * held[0.0], held
    assert energies[3.0] > energies[0.0], energies


def test_the_guard_is_planned_before_it_takes_effect_and_clipped_after():
    # StepRecord.speed_guard: 1 where the plan was bounded by the guard ahead (only in the
    # samples between a step and the guard's delay), 2 where the correction was clipped
    # (only from the delay on), and the correction sent keeps the guard from then on.
    reference, direction, _, _ = _program()
    controller = AdaptiveController(TUNED)
    plant = ModePlant(PARAMETERS, seed=7)
    delay = round(TUNED.speed_guard_s / TUNED.sample_time_s)
    since_step, last, step, actions = 0, 0.0, 0.0, []
    for k in range(reference.size):
        if reference[k] != last:
            since_step, step, last = 0, reference[k] - last, reference[k]
        else:
            since_step += 1
        plant.step(controller.step(plant.measure(), reference[k], direction[k]))
        record = controller.last_record
        actions.append((since_step, record.speed_guard))
        if since_step >= delay and step:
            assert np.sign(step) * record.correction_v >= -TUNED.speed_guard_fraction * abs(step) - 1e-12
    planned = [age for age, action in actions if action == 1]
    clipped = [age for age, action in actions if action == 2]
    assert planned and max(planned) < delay
    assert all(age >= delay for age in clipped)
