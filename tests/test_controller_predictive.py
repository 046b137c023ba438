"""The law of eq. 10 against a direct numerical minimisation of eq. 9 (scipy)."""

import numpy as np
import pytest
import scipy.optimize

from cmmvib.controller.predictive import known_input_response, prediction_matrices, predictive_law
from cmmvib.controller.state_space import arx_to_state_space


def _random_model(rng, order):
    roots = rng.uniform(0.3, 0.98, order) * np.exp(1j * rng.uniform(0, np.pi, order))
    poly = np.real(np.poly(np.concatenate([roots[: order // 2], roots[: order // 2].conj(),
                                           roots[order // 2 * 2:].real])))
    return arx_to_state_space(-poly[1:], rng.normal(size=order))


def _simulated_outputs(model, state, u0, horizon, known_input=0.0):
    """y(k+1..k+N_p) by stepping the model: u(k) = u0 + w, then u = w (w known, held)."""
    x = state.copy()
    outputs = []
    for i in range(horizon):
        u = (u0 if i == 0 else 0.0) + known_input
        x = model.A @ x + model.B * u
        outputs.append(model.C @ x)
    return np.array(outputs)


@pytest.mark.parametrize("seed", range(8))
def test_law_minimises_equation_9(seed):
    rng = np.random.default_rng(seed)
    order = int(rng.integers(1, 9))
    horizon = int(rng.integers(1, 9))
    weight = float(rng.uniform(0.01, 1.0))
    model = _random_model(rng, order)
    state = rng.normal(size=order)
    known_input = float(rng.normal())
    law = predictive_law(model.A, model.B, model.C, horizon, weight)
    known = known_input_response(model.A, model.B, model.C, horizon) * known_input
    u = law.command(state, known)

    def equation_9(values, per_step_weight):
        y = _simulated_outputs(model, state, values[0], horizon, known_input)
        return 0.5 * np.sum(y ** 2 + per_step_weight * values[0] ** 2)

    # Equation 10 is the minimiser of eq. 9 with the per-step weight R / N_p.
    result = scipy.optimize.minimize(equation_9, [0.0], args=(weight / horizon,),
                                     method="BFGS", options={"gtol": 1e-12})
    assert u == pytest.approx(result.x[0], rel=1e-5, abs=1e-7)
    # Its predictions are the simulated ones.
    np.testing.assert_allclose(law.predicted_outputs(state, u, known),
                               _simulated_outputs(model, state, u, horizon, known_input),
                               rtol=1e-9, atol=1e-12)


def test_paper_sized_case_without_known_input():
    rng = np.random.default_rng(42)
    model = _random_model(rng, 4)
    state = rng.normal(size=4)
    law = predictive_law(model.A, model.B, model.C, 4, 0.05)
    u = law.command(state)
    result = scipy.optimize.minimize_scalar(lambda v: law.cost(state, v), bracket=(-10, 10),
                                            tol=1e-12)
    assert u == pytest.approx(result.x, rel=1e-6, abs=1e-9)
    # The closed form eq. 10 evaluated term by term.
    g = [model.C @ np.linalg.matrix_power(model.A, i - 1) @ model.B for i in range(1, 5)]
    h = [model.C @ np.linalg.matrix_power(model.A, i) @ state for i in range(1, 5)]
    assert u == pytest.approx(-np.dot(g, h) / (np.dot(g, g) + 0.05), rel=1e-12)


@pytest.mark.parametrize("horizon, weight", [(0, 0.05), (4, 0.0), (4, -1.0)])
def test_bad_law_parameters_are_rejected(horizon, weight):
    model = arx_to_state_space([0.5], [1.0])
    with pytest.raises(ValueError, match="horizon|weight"):
        predictive_law(model.A, model.B, model.C, horizon, weight)


def _simulated_plan_outputs(model, state, moves, horizon, known_input=0.0):
    """y(k+1..k+N_p) by stepping the model with the moves u(k+j) (zero after N_u) plus w."""
    x = state.copy()
    outputs = []
    for i in range(horizon):
        u = (moves[i] if i < len(moves) else 0.0) + known_input
        x = model.A @ x + model.B * u
        outputs.append(model.C @ x)
    return np.array(outputs)


def _random_plan(rng, min_horizon):
    """A random multi-move problem: order, horizon (from ``min_horizon``), moves, weight,
    model, state and known input, drawn in that order."""
    order = int(rng.integers(1, 9))
    horizon = int(rng.integers(min_horizon, 12))
    moves_count = int(rng.integers(2, horizon + 1))
    weight = float(rng.uniform(0.01, 1.0))
    model = _random_model(rng, order)
    return order, horizon, moves_count, weight, model, rng.normal(size=order), float(rng.normal())


@pytest.mark.parametrize("seed", range(6))
def test_control_horizon_law_minimises_the_multi_move_cost(seed):
    rng = np.random.default_rng(100 + seed)
    order, horizon, moves_count, weight, model, state, known_input = _random_plan(rng, 2)
    law = predictive_law(model.A, model.B, model.C, horizon, weight,
                         known_input_matrix=model.B, control_horizon=moves_count)
    known = law.known_response * known_input

    def cost(moves):
        y = _simulated_plan_outputs(model, state, moves, horizon, known_input)
        return 0.5 * (np.sum(y ** 2) + weight * np.sum(np.asarray(moves) ** 2))

    # The cost is quadratic in the moves: its minimiser by linear least squares on the
    # responses simulated move by move ([G; sqrt(R) I] u = [-y_free; 0]).
    free = _simulated_plan_outputs(model, state, np.zeros(moves_count), horizon, known_input)
    columns = [(_simulated_plan_outputs(model, state, np.eye(moves_count)[j], horizon, known_input)
                - free) for j in range(moves_count)]
    stacked = np.vstack([np.array(columns).T, np.sqrt(weight) * np.eye(moves_count)])
    best, *_ = np.linalg.lstsq(stacked, np.concatenate([-free, np.zeros(moves_count)]), rcond=None)
    u = law.command(state, known)
    assert u == pytest.approx(best[0], rel=1e-9, abs=1e-12)
    assert law.cost(state, u, known) == pytest.approx(cost(best), rel=1e-9, abs=1e-12)
    # A general-purpose minimiser finds no lower cost.
    result = scipy.optimize.minimize(cost, np.zeros(moves_count), method="BFGS")
    assert law.cost(state, u, known) <= result.fun + 1e-12
    # The predictions are those of the plan, stepped on the model.
    plan = -(law.plan_gain @ (law.matrices.free @ state + known))
    np.testing.assert_allclose(plan, best, rtol=1e-8, atol=1e-11)
    np.testing.assert_allclose(law.predicted_outputs(state, u, known),
                               _simulated_plan_outputs(model, state, plan, horizon, known_input),
                               rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_the_prediction_and_cost_of_a_plan_use_the_move_given(seed):
    """With N_u > 1, predicted_outputs(x, u) and cost(x, u) are those of the plan whose
    first move is the u given (the controller passes the v it finally applies: a clipped,
    faded or zeroed one) and whose later moves are the optimal plan's: against stepping
    the model with those moves, and the multi-move cost summed directly from that
    simulation. Without ``moves[0] = command`` in ``_plan`` both would be those of the
    optimal first move, whatever move is given."""
    rng = np.random.default_rng(200 + seed)
    order, horizon, moves_count, weight, model, state, known_input = _random_plan(rng, 3)
    state_weight = rng.normal(size=order) if seed % 2 else None
    law = predictive_law(model.A, model.B, model.C, horizon, weight, control_horizon=moves_count,
                         state_weight=state_weight,
                         known_input_matrix=None if seed % 2 else model.B)
    known = None if seed % 2 else law.known_response * known_input
    held = 0.0 if seed % 2 else known_input
    optimal = law.command(state, known)
    for given in (0.0, optimal + 0.5, -2.0 * optimal):
        moves = law.plan(state, known)
        moves[0] = given
        expected = _simulated_plan_outputs(model, state, moves, horizon, held)
        np.testing.assert_allclose(law.predicted_outputs(state, given, known), expected,
                                   rtol=1e-9, atol=1e-12)
        extra = 0.0
        if state_weight is not None:  # z = w x over the horizon, stepped alongside
            x = state.copy()
            for i in range(horizon):
                x = model.A @ x + model.B * (moves[i] if i < moves_count else 0.0)
                extra += (state_weight @ x) ** 2
        direct = 0.5 * (np.sum(expected ** 2) + extra + weight * np.sum(moves ** 2))
        assert law.cost(state, given, known) == pytest.approx(direct, rel=1e-9, abs=1e-12)
        assert law.cost(state, given, known) >= law.cost(state, optimal, known)


def test_control_horizon_one_is_equation_10_and_out_of_range_is_rejected():
    rng = np.random.default_rng(7)
    model = _random_model(rng, 3)
    state = rng.normal(size=3)
    single = predictive_law(model.A, model.B, model.C, 5, 0.1)
    explicit = predictive_law(model.A, model.B, model.C, 5, 0.1, control_horizon=1)
    assert single.command(state) == explicit.command(state)
    for bad in (0, 6):
        with pytest.raises(ValueError, match="control horizon N_u"):
            predictive_law(model.A, model.B, model.C, 5, 0.1, control_horizon=bad)


@pytest.mark.parametrize("seed", range(4))
def test_known_input_sequence_response_is_the_simulated_one(seed):
    # A known input that changes over the horizon (the ramped reference): the law's
    # response f and its command against stepping the model and minimising with scipy.
    rng = np.random.default_rng(100 + seed)
    order, horizon, weight = int(rng.integers(2, 9)), int(rng.integers(2, 9)), 0.2
    model = _random_model(rng, order)
    state = rng.normal(size=order)
    future = rng.normal(size=horizon)
    law = predictive_law(model.A, model.B, model.C, horizon, weight, known_input_matrix=model.B)

    def simulated(u0):
        x, outputs = state.copy(), []
        for i in range(horizon):
            x = model.A @ x + model.B * ((u0 if i == 0 else 0.0) + future[i])
            outputs.append(model.C @ x)
        return np.array(outputs)

    known = law.known_response_to(future)
    np.testing.assert_allclose(law.predicted_outputs(state, 0.3, known), simulated(0.3),
                               rtol=1e-9, atol=1e-12)
    u = law.command(state, known)
    result = scipy.optimize.minimize(
        lambda values: 0.5 * np.sum(simulated(values[0]) ** 2 + weight / horizon * values[0] ** 2),
        [0.0], method="BFGS", options={"gtol": 1e-12})
    assert u == pytest.approx(result.x[0], rel=1e-5, abs=1e-7)
    # Held constant, the sequence gives the held-input response of equation 8.
    np.testing.assert_allclose(law.known_response_to(np.full(horizon, 1.7)),
                               law.known_response * 1.7, rtol=1e-12, atol=1e-14)


def test_a_failed_cholesky_solve_falls_back_to_lu(monkeypatch):
    # dposv can report a numerically indefinite G^T G + R I for huge Markov parameters
    # (R is lost in the rounding); the law is then solved by LU and is still the minimiser.
    from cmmvib.controller import bounded_qp

    rng = np.random.default_rng(9)
    model = _random_model(rng, 4)
    reference = predictive_law(model.A, model.B, model.C, 12, 0.04, known_input_matrix=model.B,
                               control_horizon=12)
    monkeypatch.setattr(bounded_qp.lapack, "dposv", lambda a, b: (a, np.zeros_like(b), 1))
    fallback = predictive_law(model.A, model.B, model.C, 12, 0.04, known_input_matrix=model.B,
                              control_horizon=12)
    np.testing.assert_allclose(fallback.plan_gain, reference.plan_gain, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fallback.state_gain, reference.state_gain, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("horizon", [1, 2, 5, 16, 21])
def test_prediction_matrices_are_the_powers_of_a(horizon):
    # Rows by doubling against explicit matrix powers: free_i = C A^i, forced_i = C A^(i-1) B.
    rng = np.random.default_rng(horizon)
    model = _random_model(rng, 6)
    matrices = prediction_matrices(model.A, model.B, model.C, horizon)
    for i in range(1, horizon + 1):
        power = np.linalg.matrix_power(model.A, i)
        np.testing.assert_allclose(matrices.free[i - 1], model.C @ power, rtol=1e-10, atol=1e-13)
        np.testing.assert_allclose(matrices.forced[i - 1],
                                   model.C @ np.linalg.matrix_power(model.A, i - 1) @ model.B,
                                   rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize("seed", range(6))
def test_a_weighted_state_adds_its_predictions_to_the_cost(seed):
    # J = 1/2 {sum y^2 + sum (w x)^2 + R sum u^2}: the law's moves against a linear least
    # squares on responses simulated move by move, and no lower cost found by BFGS.
    rng = np.random.default_rng(300 + seed)
    order = int(rng.integers(2, 9))
    horizon = int(rng.integers(2, 12))
    moves_count = int(rng.integers(1, horizon + 1))
    weight = float(rng.uniform(0.01, 1.0))
    model = _random_model(rng, order)
    state_weight = rng.normal(size=order)
    state = rng.normal(size=order)
    law = predictive_law(model.A, model.B, model.C, horizon, weight, control_horizon=moves_count,
                         state_weight=state_weight)

    def outputs(moves):
        x, stacked = state.copy(), []
        for i in range(horizon):
            x = model.A @ x + model.B * (moves[i] if i < len(moves) else 0.0)
            stacked.append([model.C @ x, state_weight @ x])
        return np.array(stacked).T.ravel()  # y(k+1..k+N_p), then z(k+1..k+N_p)

    def cost(moves):
        return 0.5 * (np.sum(outputs(moves) ** 2) + weight * np.sum(np.asarray(moves) ** 2))

    free = outputs(np.zeros(moves_count))
    columns = [outputs(np.eye(moves_count)[j]) - free for j in range(moves_count)]
    stacked = np.vstack([np.array(columns).T, np.sqrt(weight) * np.eye(moves_count)])
    best, *_ = np.linalg.lstsq(stacked, np.concatenate([-free, np.zeros(moves_count)]), rcond=None)
    u = law.command(state)
    assert u == pytest.approx(best[0], rel=1e-9, abs=1e-12)
    assert law.cost(state, u) == pytest.approx(cost(best), rel=1e-9, abs=1e-12)
    result = scipy.optimize.minimize(cost, np.zeros(moves_count), method="BFGS")
    assert law.cost(state, u) <= result.fun + 1e-12
    # The y predictions are still those of the plan (y only).
    np.testing.assert_allclose(law.predicted_outputs(state, u), outputs(best)[:horizon],
                               rtol=1e-8, atol=1e-11)
    # Without the weight the law is another one.
    plain = predictive_law(model.A, model.B, model.C, horizon, weight, control_horizon=moves_count)
    assert abs(plain.command(state) - u) > 1e-9


def test_a_weighted_state_that_sees_the_known_input_only_later_is_refused():
    """z = w x with ``w E = 0`` but ``w A E != 0`` responds to the known input from the
    second step of the horizon on (values exact in binary, so ``w E`` is exactly 0): the
    law must refuse it as it refuses ``w E != 0``; its plan would otherwise count a
    response of z to the reference that the law does not model. (A refusal only when
    every ``w A^i E`` is non-zero, ``all`` for ``any``, would build it.)"""
    model = arx_to_state_space([1.2, -0.5, 0.1], [0.5, -0.25, 0.125])
    w = np.array([0.5, 1.0, 0.0])
    assert w @ model.B == 0.0 and abs(w @ model.A @ model.B) > 0.01
    with pytest.raises(ValueError, match="responds to the known input"):
        predictive_law(model.A, model.B, model.C, 5, 0.1, known_input_matrix=model.B,
                       control_horizon=3, state_weight=w)


def test_a_weighted_state_that_sees_the_known_input_is_refused():
    model = _random_model(np.random.default_rng(5), 3)
    with pytest.raises(ValueError, match="responds to the known input"):
        predictive_law(model.A, model.B, model.C, 5, 0.1, known_input_matrix=model.B,
                       control_horizon=3, state_weight=model.C)
