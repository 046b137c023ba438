"""The bounded QP and the plan under the time-to-speed guard, against scipy's bounded least squares."""

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from cmmvib.controller import bounded_qp
from cmmvib.controller.adaptive import PredictiveCore, SpeedGuard
from cmmvib.controller.bounded_qp import solve_bounded_qp
from cmmvib.controller.predictive import predictive_law
from cmmvib.controller.settings import TUNED
from cmmvib.controller.state_space import arx_to_state_space
from cmmvib.controller.washout import Washout


def _random_problem(rng, n):
    factor = rng.normal(size=(n + 5, n))
    hessian = factor.T @ factor + 0.05 * np.eye(n)
    gradient = 3.0 * rng.normal(size=n)
    lower = np.where(rng.random(n) < 0.5, 0.3 * rng.normal(size=n), -np.inf)
    upper = np.where(rng.random(n) < 0.4,
                     np.where(np.isfinite(lower), lower, 0.0) + np.abs(rng.normal(size=n)) + 1e-3,
                     np.inf)
    return hessian, gradient, lower, upper


def _reference(hessian, gradient, lower, upper):
    """The same problem as bounded least squares: |L^T x + L^-1 g|^2 with L L^T = H."""
    cholesky = np.linalg.cholesky(hessian)
    return lsq_linear(cholesky.T, -np.linalg.solve(cholesky, gradient), bounds=(lower, upper),
                      method="bvls", tol=1e-14).x


def _cost(hessian, gradient, x):
    return 0.5 * x @ hessian @ x + gradient @ x


@pytest.mark.parametrize("primal_only", [False, True])
def test_bounded_qp_matches_bounded_least_squares(monkeypatch, primal_only):
    if primal_only:  # the fallback path alone: the primal active-set method (the C
        # iteration and its numpy twin are both behind _kernel_primal_dual)
        monkeypatch.setattr(bounded_qp, "_kernel_primal_dual", lambda *args, **kwargs: None)
    rng = np.random.default_rng(3)
    bound_active = 0
    for _ in range(300):
        problem = _random_problem(rng, int(rng.integers(1, 21)))
        result = solve_bounded_qp(*problem)
        expected = _reference(*problem)
        hessian, gradient, lower, upper = problem
        assert np.all(result.x >= lower) and np.all(result.x <= upper)
        assert _cost(hessian, gradient, result.x) <= _cost(hessian, gradient, expected) + 1e-10
        np.testing.assert_allclose(result.x, expected, atol=1e-7)
        bound_active += result.active.any()
    assert bound_active > 100  # most of the problems do have bounds that hold


def _kkt_violation(hessian, gradient, lower, upper, x):
    """How far x is from the KKT conditions of the bounded QP (0 at the minimiser): the
    bounds, a zero gradient on the free variables, and at a bound a gradient that pushes
    into it (>= 0 at a lower bound, <= 0 at an upper one); relative to |g| + |H| |x|."""
    slope = hessian @ x + gradient
    scale = np.abs(gradient) + np.abs(hessian) @ np.abs(x) + 1e-300
    at_lower, at_upper = x == lower, x == upper
    free = ~(at_lower | at_upper)
    return max(float(np.max(lower - x, initial=0.0)), float(np.max(x - upper, initial=0.0)),
               float(np.max(np.abs(slope[free]) / scale[free], initial=0.0)),
               float(np.max(-slope[at_lower & ~at_upper] / scale[at_lower & ~at_upper],
                            initial=0.0)),
               float(np.max(slope[at_upper & ~at_lower] / scale[at_upper & ~at_lower],
                            initial=0.0)))


def test_the_primal_method_settles_within_its_iteration_limit(monkeypatch):
    """2000 box-bounded problems with strongly coupled variables, where the unconstrained
    minimiser is far outside the box, solved by the primal active-set method alone (the
    primal-dual start bypassed): each must settle (no RuntimeError) at the KKT point (for
    a strictly convex QP, the minimiser), and on every tenth scipy's bounded least squares
    finds no lower cost (its BVLS stops short of the minimiser on a few of these
    ill-conditioned problems, so the costs are compared, not the points). Each iteration
    adds or drops one bound, and many of these problems need more than n iterations: a
    limit of n would raise on them where the default 4 n + 10 does not."""
    monkeypatch.setattr(bounded_qp, "_kernel_primal_dual", lambda *args, **kwargs: None)
    rng = np.random.default_rng(11)
    beyond_n = 0
    for trial in range(2000):
        n = int(rng.integers(1, 17))
        factor = rng.normal(size=(n, n))
        hessian = factor.T @ factor + 0.01 * np.eye(n)
        gradient = 10.0 * rng.normal(size=n)
        lower, upper = -np.ones(n), np.ones(n)
        result = solve_bounded_qp(hessian, gradient, lower, upper)
        beyond_n += result.iterations > n
        assert _kkt_violation(hessian, gradient, lower, upper, result.x) < 1e-9
        if trial % 10 == 0:
            expected = _cost(hessian, gradient, _reference(hessian, gradient, lower, upper))
            assert _cost(hessian, gradient, result.x) <= expected + 1e-9 * (1 + abs(expected))
    assert beyond_n > 50


@pytest.mark.parametrize("primal_only", [False, True])
def test_the_solution_scales_with_the_problem(monkeypatch, primal_only):
    """x(s g, s l, s u) = s x(g, l, u): the same plan in volts or in tenths of a millivolt
    (s = 1e-4), against scipy's bounded least squares of the unscaled problem. The
    optimality test on the multipliers must be exact (>= 0), not absolute: a tolerance such
    as -1e-3 accepts, at small scale, bounds that should have been dropped."""
    if primal_only:
        monkeypatch.setattr(bounded_qp, "_kernel_primal_dual", lambda *args, **kwargs: None)
    rng = np.random.default_rng(3)
    scale = 1e-4
    for _ in range(200):
        hessian, gradient, lower, upper = _random_problem(rng, int(rng.integers(1, 21)))
        x = solve_bounded_qp(hessian, scale * gradient, scale * lower, scale * upper).x
        np.testing.assert_allclose(x / scale, _reference(hessian, gradient, lower, upper),
                                   atol=1e-7)


def test_bounded_qp_without_active_bounds_is_the_linear_solve():
    rng = np.random.default_rng(4)
    hessian, gradient, _, _ = _random_problem(rng, 8)
    free = np.linalg.solve(hessian, -gradient)
    result = solve_bounded_qp(hessian, gradient, free - 1.0, free + 1.0)
    np.testing.assert_allclose(result.x, free, rtol=1e-12)
    assert result.iterations == 0 and not result.active.any()


def test_bounded_qp_rejects_bad_input():
    with pytest.raises(ValueError, match="do not agree"):
        solve_bounded_qp(np.eye(3), np.zeros(2), np.zeros(3), np.ones(3))
    with pytest.raises(ValueError, match="lower <= upper"):
        solve_bounded_qp(np.eye(2), np.zeros(2), np.ones(2), np.zeros(2))


def _mode_model():
    w = 2 * np.pi * 17 / 400
    r = np.exp(-0.015 * w)
    # Rigid body (zero at z = 1) and a 17 Hz mode, ARX(4).
    a = np.poly([r * np.exp(1j * w), r * np.exp(-1j * w), 0.6, 0.2]).real[1:] * -1.0
    b = np.array([0.05, 0.03, -0.06, -0.02])
    return arx_to_state_space(a, b, 1 / 400)


def test_bounded_plan_is_the_bounded_least_squares_of_the_plan_cost():
    # The law's own matrices give the cost of a plan v: |F x + f + G v|^2 + R |v|^2. With
    # v = M c + m and bounds on c it is a bounded least-squares problem in c.
    model = _mode_model()
    core = PredictiveCore(TUNED, model.order)
    A, B, E, C = core.augmented(model)
    horizon = 20
    law = predictive_law(A, B, C, horizon, 0.04, known_input_matrix=E, control_horizon=horizon)
    rng = np.random.default_rng(8)
    state = rng.normal(size=A.shape[0])
    known = law.known_response * 2.0
    pole = core.washout.pole
    basis = np.eye(horizon) + (1 - pole) * np.tri(horizon, horizon, -1)
    offset = np.full(horizon, state[-1])
    lower = np.full(horizon, -np.inf)
    lower[8:] = -0.06
    upper = np.full(horizon, np.inf)
    moves, c, active = law.bounded_plan(state, known, lower, upper, basis, offset)
    free = law.matrices.free @ state + known
    G = law.plan_response
    R = law.weight
    matrix = np.vstack((G @ basis, np.sqrt(R) * basis))
    target = -np.concatenate((free + G @ offset, np.sqrt(R) * offset))
    expected = lsq_linear(matrix, target, bounds=(lower, upper), method="bvls", tol=1e-14).x
    np.testing.assert_allclose(c, expected, atol=1e-8)
    np.testing.assert_allclose(moves, basis @ expected + offset, atol=1e-8)
    assert active.any()  # the unconstrained plan holds the move back: the bounds matter
    # The outputs of that plan are the law's prediction for it.
    np.testing.assert_allclose(law.plan_outputs(state, moves, known), free + G @ moves)


def _sent_corrections(moves, washout_state):
    """The corrections u_c(k+j) = v_j - x_w(k+j) a plan's moves send, by stepping the
    controller's washout (TUNED's corner) from `washout_state`, as PredictiveCore.apply does."""
    washout = Washout(TUNED.washout_corner_hz, TUNED.sample_time_s, washout_state)
    sent = []
    for v in moves:
        sent.append(washout.output(v))
        washout.update(v)
    return np.array(sent)


def _guard_problem():
    """A core on the ARX(4) mode model, its state, the law and the unguarded plan."""
    model = _mode_model()
    core = PredictiveCore(TUNED, model.order)
    rng = np.random.default_rng(9)
    core.kalman.state = 0.1 * rng.normal(size=model.order)
    core.washout.state = 0.2
    state = np.append(core.kalman.state, core.washout.state)
    free_v, _, _, _, _ = core.compute(model, 2.0, check_stability=False)
    law = core._cache[2]
    known = law.known_response * 2.0
    return model, core, state, free_v, law, known, law.plan(state, known)


def test_the_core_plans_the_guard_only_when_the_plan_would_break_it():
    """The guard (sign, bound, first) bounds the corrections the plan sends, which are the
    moves through the washout (stepped here with Washout itself): a guard the plan breaks
    gives the first move of the bounded plan, whose corrections keep it; its mirror image
    the negated command; a guard the plan keeps leaves the law's command unchanged."""
    model, core, state, free_v, law, known, plan = _guard_problem()
    sent = _sent_corrections(plan, 0.2)
    assert free_v == pytest.approx(plan[0])
    # A guard this plan breaks: the first move of the bounded plan is applied.
    breaking = (1.0, 0.05, 6)
    assert np.any(sent[6:] < -0.05)
    guarded_v, predict, _, _, _ = core.compute(model, 2.0, check_stability=False,
                                               model_changed=False, guard=breaking)
    lower = np.full(plan.size, -np.inf)
    lower[6:] = -0.05
    basis = np.eye(plan.size) + (1 - core.washout.pole) * np.tri(plan.size, plan.size, -1)
    moves, c, _ = law.bounded_plan(state, known, lower, np.full(plan.size, np.inf), basis,
                                   np.full(plan.size, 0.2))
    assert guarded_v == pytest.approx(moves[0], abs=1e-12) and guarded_v != pytest.approx(free_v)
    assert np.all(c[6:] >= -0.05 - 1e-12)
    np.testing.assert_allclose(_sent_corrections(moves, 0.2), c, atol=1e-12)
    np.testing.assert_allclose(predict(guarded_v), law.plan_outputs(state, moves, known))
    # The mirror image, a step down (a stop of a +X move, a start in -X): state, washout,
    # reference and guard negated give the negated command, and the bound is kept from above.
    core.kalman.state = -core.kalman.state
    core.washout.state = -0.2
    mirrored_v, _, _, _, _ = core.compute(model, -2.0, check_stability=False,
                                          model_changed=False, guard=(-1.0, 0.05, 6))
    assert mirrored_v == pytest.approx(-guarded_v, abs=1e-12)
    moves_down, c_down, _ = law.bounded_plan(-state, -known, np.full(plan.size, -np.inf),
                                             np.where(np.arange(plan.size) >= 6, 0.05, np.inf),
                                             basis, np.full(plan.size, -0.2))
    assert np.all(c_down[6:] <= 0.05 + 1e-12) and np.any(c_down[6:] == pytest.approx(0.05))
    np.testing.assert_allclose(moves_down, -moves, atol=1e-12)
    core.kalman.state = -core.kalman.state
    core.washout.state = 0.2
    # A guard it keeps anyway (the bound below everything it sends): the law unchanged.
    kept = (1.0, float(np.max(-sent)) + 1.0, 6)
    kept_v, _, _, _, _ = core.compute(model, 2.0, check_stability=False, model_changed=False,
                                      guard=kept)
    assert kept_v == free_v


def test_a_guard_broken_only_at_its_first_move_is_planned():
    """A guard from move `first` on that the plan breaks at that move only (the correction
    sent there is below -bound, all later ones above it; from the washout stepped here):
    the plan must be bounded, its first move differs from the law's, and the bounded plan's
    correction at `first` keeps the bound. A check of the plan from ``first + 1`` on would
    find nothing broken and send the unbounded plan."""
    model, core, state, free_v, law, known, plan = _guard_problem()
    sent = _sent_corrections(plan, 0.2)
    gaps = [(min(sent[j + 1:]) - sent[j], j) for j in range(1, plan.size - 1)]
    gap, first = max(gaps)
    bound = -(sent[first] + gap / 2)  # between the move at `first` and all later ones
    assert gap > 0.01 and bound > 0.0
    assert sent[first] < -bound and np.all(sent[first + 1:] > -bound)
    guarded_v, _, _, _, _ = core.compute(model, 2.0, check_stability=False, model_changed=False,
                                         guard=(1.0, bound, first))
    lower = np.full(plan.size, -np.inf)
    lower[first:] = -bound
    basis = np.eye(plan.size) + (1 - core.washout.pole) * np.tri(plan.size, plan.size, -1)
    moves, _, _ = law.bounded_plan(state, known, lower, np.full(plan.size, np.inf), basis,
                                   np.full(plan.size, 0.2))
    assert guarded_v == pytest.approx(moves[0], abs=1e-12)
    assert abs(guarded_v - free_v) > 1e-6
    assert np.all(_sent_corrections(moves, 0.2)[first:] >= -bound - 1e-12)


def test_speed_guard_window_counts_down_to_the_guard():
    guard = SpeedGuard(0.03, 0.03, 0.0025)  # 12 samples
    assert guard.window(20) is None            # no step yet
    windows = []
    for k in range(14):
        floor = guard.floor(2.0 if k >= 1 else 0.0, 2.0 if k >= 1 else 0.0)
        windows.append((floor, guard.window(20)))
    assert windows[0] == (None, None)
    assert windows[1][1] == (1.0, 0.06, 12)    # the step: the guard in 12 samples
    assert windows[5][1] == (1.0, 0.06, 8)
    short = SpeedGuard(0.03, 0.03, 0.0025)
    short.floor(2.0, 2.0)
    assert short.window(12) is None and short.window(13) == (1.0, 0.06, 12)  # horizon 12: beyond
    assert windows[12][1] == (1.0, 0.06, 1)
    assert windows[13] == ((1.0, 0.06), None)  # in force: the clip holds it
    assert guard.window(20, settled_in=3) == (1.0, 0.06, 15)  # a ramp that settles in 3
    off = SpeedGuard(0.0, 0.03, 0.0025)
    off.floor(2.0, 2.0)
    assert off.window(20) is None


@pytest.mark.parametrize("duration_s", [0.005, 0.01, 0.0225, 0.04])
def test_speed_guard_window_predicts_the_floor_behind_a_ramp(duration_s):
    # Behind a reference ramp the guard starts `delay` samples after the ramp reaches its
    # target; the window computed at each ramp sample must name the sample at which floor()
    # then acts, whatever rounding does to the ramp's last step.
    from cmmvib.controller.adaptive import ReferenceRamp

    T = 0.0025
    mismatches, checked = [], 0
    for start in (-0.7, 0.0, 1.3):
        for target in np.linspace(-2.0, 2.0, 41):
            if abs(target - start) < 1e-6:  # no step (or one below the rounding of the ramp)
                continue
            ramp, guard = ReferenceRamp(duration_s, T), SpeedGuard(0.03, 0.03, T)
            for _ in range(40):  # settle at the start value
                value, _ = ramp.step(start, 20)
                guard.floor(start, value)
            predicted = []
            for k in range(60):
                value, future = ramp.step(target, 20)
                floor = guard.floor(target, value)
                window = guard.window(40, None if future is None else ramp.remaining)
                if window is not None:
                    predicted.append(k + window[2])
                if floor is not None:
                    checked += 1
                    if any(p != k for p in predicted):
                        mismatches.append((start, target, predicted, k))
                    break
    assert checked > 100 and not mismatches


def test_the_fast_path_solves_every_plan_of_a_closed_loop_run(monkeypatch):
    # The primal-dual iteration must settle on the law's own QPs (up and down steps): the
    # primal fallback would hide an error in it, so here a fallback is a failure. Each
    # answer is also checked against scipy's bounded least squares.
    from cmmvib.controller.adaptive import AdaptiveController
    from cmmvib.controller.mode_plant import ModePlant, ModePlantParameters

    solved = []
    original = bounded_qp._kernel_primal_dual  # the iteration in C (numpy without a compiler)

    def recording(hessian, gradient, lower, upper, x, *args):
        result = original(hessian, gradient, lower, upper, x, *args)
        solved.append((hessian, gradient, lower, upper, x.copy(), result))
        return result

    monkeypatch.setattr(bounded_qp, "_kernel_primal_dual", recording)
    controller = AdaptiveController(TUNED)
    plant = ModePlant(ModePlantParameters(noise_v=0.005, offset_v=0.02), seed=7)
    program = [2.0] * 400 + [0.0] * 240 + [-2.0] * 400 + [0.0] * 240
    for reference in program * 2:
        plant.step(controller.step(plant.measure(), reference, float(np.sign(reference))))
    assert len(solved) > 20
    assert all(result is not None for *_, result in solved)
    upper_bounded = 0
    for hessian, gradient, lower, upper, start, result in solved:
        upper_bounded += bool(np.isfinite(upper).any())
        np.testing.assert_allclose(result.x, _reference(hessian, gradient, lower, upper), atol=1e-7)
        # and the C iteration is the numpy one: the same bounds held, the same minimiser
        expected = bounded_qp._primal_dual(hessian, gradient, lower, upper, start)
        np.testing.assert_array_equal(result.active, expected.active)
        assert result.iterations == expected.iterations
        np.testing.assert_allclose(result.x, expected.x, rtol=1e-9, atol=1e-12)
    assert 0 < upper_bounded < len(solved)  # guards from above (down steps) and from below


def test_the_c_iteration_is_the_numpy_iteration_on_random_problems():
    rng = np.random.default_rng(21)
    outcomes = set()
    for trial in range(300):
        n = int(rng.integers(1, 25))
        factor = rng.normal(size=(n, n))
        hessian = factor @ factor.T + 0.1 * np.eye(n)
        gradient = rng.normal(size=n) * 3.0
        lower = np.where(rng.random(n) < 0.6, rng.normal(size=n) - 0.5, -np.inf)
        upper = np.where(rng.random(n) < 0.3, np.maximum(lower, 0.0) + rng.random(n), np.inf)
        start = np.linalg.solve(hessian, -gradient)
        ours = bounded_qp._kernel_primal_dual(hessian, gradient, lower, upper, start)
        theirs = bounded_qp._primal_dual(hessian, gradient, lower, upper, start)
        outcomes.add(theirs is None)
        if theirs is None:  # did not settle (or failed its KKT check): the primal method decides
            assert ours is None
            continue
        np.testing.assert_array_equal(ours.active, theirs.active)
        assert ours.iterations == theirs.iterations
        np.testing.assert_allclose(ours.x, theirs.x, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(ours.x, _reference(hessian, gradient, lower, upper), atol=1e-6)
    assert outcomes == {True, False}  # both outcomes were met


def test_without_the_kernel_the_numpy_iteration_runs(monkeypatch):
    rng = np.random.default_rng(5)
    factor = rng.normal(size=(6, 6))
    hessian = factor @ factor.T + np.eye(6)
    gradient = rng.normal(size=6) * 3.0
    lower, upper = np.full(6, -0.2), np.full(6, np.inf)
    compiled = solve_bounded_qp(hessian, gradient, lower, upper)
    monkeypatch.setattr(bounded_qp, "_kernel", lambda: None)
    fallback = solve_bounded_qp(hessian, gradient, lower, upper)
    assert compiled.active.any()  # a bound holds: the iteration ran
    np.testing.assert_array_equal(fallback.active, compiled.active)
    np.testing.assert_allclose(fallback.x, compiled.x, rtol=1e-9, atol=1e-12)
