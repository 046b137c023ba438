"""The controller's C kernel against the numpy code it replaces, and against LAPACK.

The law rebuild and the fallback checks (``LawKernel``) against ``predictive_law``,
``arx_is_stable`` and ``numpy.linalg.eigvals``; the Kalman updates against the filter's
numpy path; the controller with the kernel against the same controller without it.
"""

import dataclasses

import numpy as np
import pytest

from cmmvib.controller import kernel
from cmmvib.controller.adaptive import AdaptiveController, PredictiveCore
from cmmvib.controller.kalman import KalmanFilter
from cmmvib.controller.mode_plant import ModePlant, ModePlantParameters
from cmmvib.controller.predictive import predictive_law
from cmmvib.controller.settings import preset
from cmmvib.controller.state_space import arx_is_stable, arx_to_state_space
from cmmvib.cosim.errors import BuildError

TUNED = preset("tuned")


def _random_model(rng, order, unstable=False):
    """An ARX model with poles of random radius (one outside the unit circle if asked)."""
    pairs, reals = order // 2, order % 2
    radius = rng.uniform(0.2, 0.999, pairs + reals)
    if unstable:
        radius[0] = rng.uniform(1.001, 1.2)
    angle = rng.uniform(0.05, np.pi - 0.05, pairs)
    poles = np.concatenate([radius[:pairs] * np.exp(1j * angle),
                            radius[:pairs] * np.exp(-1j * angle),
                            radius[pairs:] * rng.choice([-1.0, 1.0], reals)])
    a = -np.real(np.poly(poles))[1:]
    b = rng.normal(size=order) * rng.uniform(0.01, 1.0)
    return arx_to_state_space(a, b, TUNED.sample_time_s)


def _rounding_scale(A, vector, count):
    """``|v| |A|^i`` for i = 0..count-1: the scale of the rounding error of ``v A^i``,
    however its products are ordered (the standard bound for a product is n eps times
    the product of the absolute values)."""
    rows = [np.abs(vector)]
    for _ in range(count - 1):
        rows.append(rows[-1] @ np.abs(A))
    return np.array(rows)


@pytest.mark.parametrize("horizon, control_horizon, travel", [
    (20, 20, 0.0), (12, 5, 0.0), (4, 2, 0.0), (4, 1, 0.0), (20, 1, 0.0),
    (20, 20, 0.3), (4, 1, 0.3)])
def test_law_is_predictive_law(horizon, control_horizon, travel):
    rng = np.random.default_rng(horizon + control_horizon)
    core = PredictiveCore(TUNED, 8)
    law_kernel = kernel.LawKernel(horizon, control_horizon)
    eps = np.finfo(float).eps
    for trial in range(60):
        model = _random_model(rng, int(rng.integers(1, 17)))
        A, B, E, C = core.augmented(model)
        n = A.shape[0]
        w = None
        if travel:  # the controller's travel weight: sqrt(q) on the washout's state
            w = np.zeros(n)
            w[-1] = np.sqrt(travel)
        weight = float(rng.uniform(0.01, 1.0))
        reference = predictive_law(A, B, C, horizon, weight, known_input_matrix=E,
                                   control_horizon=control_horizon, state_weight=w)
        law, stable, radius = law_kernel.build(A, B, E, C, weight, state_weight=w)
        assert stable is None and np.isnan(radius)  # not checked
        # 1. The powers C A^i (sequential products here, doubling in numpy) and the Markov
        # parameters agree within twice the rounding bound of either.
        scale = _rounding_scale(A, C, horizon + 1)
        bound = 4.0 * (horizon + 1) * n * eps
        assert np.all(np.abs(law.matrices.free - reference.matrices.free) <= bound * scale[1:])
        for ours, theirs, vector in ((law.matrices.forced, reference.matrices.forced, B),
                                     (law.known_markov, reference.known_markov, E)):
            assert np.all(np.abs(ours - theirs) <= bound * (scale[:-1] @ np.abs(vector)))
        np.testing.assert_allclose(law.known_response, np.cumsum(law.known_markov), rtol=1e-13,
                                   atol=1e-16)
        if travel:
            assert law.weighted is not None
            scale_w = _rounding_scale(A, w, horizon + 1)
            assert np.all(np.abs(law.weighted.free - reference.weighted.free)
                          <= bound * scale_w[1:])
            assert np.all(np.abs(law.weighted.forced - reference.weighted.forced)
                          <= bound * (scale_w[:-1] @ np.abs(B)))
        else:
            assert law.weighted is None
        # 2. The law from those: what predictive_law's algebra gives on the kernel's own
        # powers (the plan solves a system whose conditioning bounds the agreement of two
        # backward-stable solvers, LAPACK's Cholesky and the kernel's).
        g, free = law.matrices.forced, law.matrices.free
        h, free_w = ((law.weighted.forced, law.weighted.free) if travel
                     else (np.zeros(horizon), np.zeros((horizon, n))))
        if control_horizon == 1:  # equation 10 has no plan
            assert law.plan_gain is law.plan_response is law.plan_hessian is None
            denominator = g @ g + weight + h @ h
            np.testing.assert_allclose(law.known_gain, g / denominator, rtol=1e-13, atol=1e-300)
            assert np.all(np.abs(law.state_gain - (g @ free + h @ free_w) / denominator)
                          <= 1e-13 * (np.abs(g) @ np.abs(free) + np.abs(h) @ np.abs(free_w))
                          / denominator)
        else:
            def toeplitz(markov):
                return np.array([[markov[i - j] if i >= j else 0.0
                                  for j in range(control_horizon)] for i in range(horizon)])

            G, G_w = toeplitz(g), toeplitz(h)
            np.testing.assert_array_equal(law.plan_response, G)
            if travel:
                np.testing.assert_array_equal(law.weighted_response, G_w)
            hessian = G.T @ G + G_w.T @ G_w + weight * np.eye(control_horizon)
            assert np.all(np.abs(law.plan_hessian - hessian) <= 4.0 * horizon * eps * (
                np.abs(G).T @ np.abs(G) + np.abs(G_w).T @ np.abs(G_w) + weight))
            right = np.hstack((G.T, G_w.T)) if travel else G.T
            plan = np.linalg.solve(hessian, right)
            tolerance = 1e-14 * np.linalg.cond(hessian) * np.max(np.abs(plan))
            assert law.plan_gain.shape == right.shape
            assert np.max(np.abs(law.plan_gain - plan)) <= tolerance
            first = law.plan_gain[0]
            np.testing.assert_array_equal(law.known_gain, first[:horizon])
            expected = first[:horizon] @ free + (first[horizon:] @ free_w if travel else 0.0)
            assert np.all(np.abs(law.state_gain - expected) <= 1e-13 * (
                np.abs(first[:horizon]) @ np.abs(free)
                + (np.abs(first[horizon:]) @ np.abs(free_w) if travel else 0.0)))
        # 3. And the command, prediction and cost of the two laws for a state and a held
        # reference.
        state = rng.normal(size=n)
        known, known_reference = law.known_response * 0.5, reference.known_response * 0.5
        command = law.command(state, known)
        np.testing.assert_allclose(command, reference.command(state, known_reference),
                                   rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(law.cost(state, command, known),
                                   reference.cost(state, command, known_reference),
                                   rtol=1e-8, atol=1e-12)


@pytest.mark.parametrize("travel", [0.0, 0.02])
def test_the_kernel_forms_the_augmented_system_of_the_core(travel):
    rng = np.random.default_rng(11)
    core = PredictiveCore(TUNED, 8)
    law_kernel = kernel.LawKernel(20, 20)
    for order in range(1, 17):
        model = _random_model(rng, order)
        law, stable, radius, system = law_kernel.build_arx(model, core.washout.pole, 0.04,
                                                           check=True, travel_weight=travel)
        for ours, theirs in zip(system, core.augmented(model)):
            np.testing.assert_array_equal(ours, theirs)
        w = None
        if travel:
            w = np.zeros(order + 1)
            w[-1] = np.sqrt(travel)
        expected = law_kernel.build(*core.augmented(model), 0.04, model.order, check=True,
                                    state_weight=w)
        np.testing.assert_array_equal(law.plan_gain, expected[0].plan_gain)
        assert (stable, radius) == expected[1:] or np.isnan(radius) and np.isnan(expected[2])


def _law_arrays(law):
    """Every array of a law, by field (the nested prediction matrices' too)."""
    out = {}
    for name in type(law).__slots__:
        value = getattr(law, name)
        if hasattr(value, "__slots__"):
            out.update({f"{name}.{inner}": getattr(value, inner) for inner in value.__slots__})
        elif isinstance(value, np.ndarray):
            out[name] = value
    return out


@pytest.mark.parametrize("horizon, control_horizon, travel", [(20, 20, 0.0), (4, 1, 0.02)])
def test_a_reusing_kernel_builds_the_same_laws_valid_until_the_second_call_after(
        horizon, control_horizon, travel):
    rng = np.random.default_rng(5)
    core = PredictiveCore(TUNED, 8)
    fresh = kernel.LawKernel(horizon, control_horizon)
    reusing = kernel.LawKernel(horizon, control_horizon, reuse=True)
    previous = None
    for trial in range(40):
        model = _random_model(rng, int(rng.choice([3, 8])), unstable=trial % 5 == 0)
        weight = float(rng.choice([0.04, 0.1]))
        expected = fresh.build_arx(model, core.washout.pole, weight, 1.0, True, travel)
        built = reusing.build_arx(model, core.washout.pole, weight, 1.0, True, travel)
        assert built[0].weight == expected[0].weight == weight
        assert built[1] == expected[1]
        assert built[2] == expected[2] or np.isnan(built[2]) and np.isnan(expected[2])
        for name, array in _law_arrays(expected[0]).items():
            np.testing.assert_array_equal(_law_arrays(built[0])[name], array, err_msg=name)
        for ours, theirs in zip(built[3], expected[3]):
            np.testing.assert_array_equal(ours, theirs)
        if previous is not None:  # the last call's result is still intact
            model_before, arrays_before = previous
            if model_before == model.order:
                assert built[0] is not arrays_before[0]
            for name, array in arrays_before[1].items():
                np.testing.assert_array_equal(_law_arrays(arrays_before[0])[name], array)
        previous = model.order, (built[0], {k: v.copy() for k, v in _law_arrays(built[0]).items()})
    # The buffers are reused: the same law object every second call of an order, also
    # across a build the kernel declines (R = 0: None, its buffer used up).
    model = _random_model(rng, 5)
    first = reusing.build_arx(model, core.washout.pole, 0.04, 1.0, True, travel)[0]
    second = reusing.build_arx(model, core.washout.pole, 0.04, 1.0, True, travel)[0]
    assert reusing.build_arx(model, core.washout.pole, 0.0, 1.0, True, travel) is None
    fourth = reusing.build_arx(model, core.washout.pole, 0.1, 1.0, True, travel)
    assert first is not second and fourth[0] is second and fourth[0].weight == 0.1
    expected = fresh.build_arx(model, core.washout.pole, 0.1, 1.0, True, travel)
    for name, array in _law_arrays(expected[0]).items():
        np.testing.assert_array_equal(_law_arrays(fourth[0])[name], array, err_msg=name)


def test_checks_are_schur_cohn_and_the_closed_loop_eigenvalues():
    rng = np.random.default_rng(7)
    core = PredictiveCore(TUNED, 8)
    law_kernel = kernel.LawKernel(20, 20)
    outcomes = set()
    for trial in range(200):
        model = _random_model(rng, int(rng.integers(1, 17)), unstable=trial % 4 == 0)
        limit = float(rng.choice([1.0, 0.99, 1.05]))
        A, B, E, C = core.augmented(model)
        law, stable, radius = law_kernel.build(A, B, E, C, 0.04, model.order, limit, True)
        assert stable == arx_is_stable(model.A[:, 0], limit)
        if stable:
            loop = A - np.outer(B, law.state_gain)
            expected = np.max(np.abs(np.linalg.eigvals(loop)))
            assert radius == pytest.approx(expected, rel=1e-10)
            outcomes.add(radius < limit)
        else:
            assert np.isnan(radius)
            outcomes.add("unstable model")
    assert outcomes == {True, False, "unstable model"}  # every branch was met


@pytest.mark.parametrize("a, radius", [([1.0], 1.0), ([-1.0], 1.0), ([0.0, 1.0], 1.0),
                                       ([0.9], 0.9), ([0.0, 0.25], 0.5)])
def test_the_kernel_counts_a_pole_on_the_radius_as_unstable_as_numpy_does(a, radius):
    """A model with a pole exactly on ``max_radius`` (an integrator at 1; np.roots says
    where its poles are): the C Schur-Cohn test says unstable, as arx_is_stable does. A
    kernel that let ``|k| = 1`` pass would control an integrator that the numpy controller
    refuses (and the closed-loop check would run on it)."""
    assert np.max(np.abs(np.roots(np.r_[1.0, -np.asarray(a)]))) == pytest.approx(radius)
    core = PredictiveCore(TUNED, len(a))
    model = arx_to_state_space(a, np.full(len(a), 0.1))
    A, B, E, C = core.augmented(model)
    _, stable, radius_found = kernel.LawKernel(20, 20).build(A, B, E, C, 0.04, model.order,
                                                             radius, True)
    assert stable is False and arx_is_stable(a, radius) is False
    assert np.isnan(radius_found)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 9, 12, 17])
def test_spectral_radius_is_lapacks(n):
    rng = np.random.default_rng(n)
    for trial in range(100):
        matrix = rng.normal(size=(n, n)) * 10.0 ** rng.uniform(-3, 3)
        if trial % 5 == 0:  # badly scaled rows and columns: what the balancing is for
            scale = 10.0 ** rng.uniform(-4, 4, n)
            matrix = matrix * scale[:, None] / scale[None, :]
        expected = np.max(np.abs(np.linalg.eigvals(matrix)))
        assert kernel.spectral_radius(matrix) == pytest.approx(expected, rel=1e-10)


def test_spectral_radius_of_structured_matrices():
    rotation = [[0.0, -1.0], [1.0, 0.0]]
    assert kernel.spectral_radius(rotation) == pytest.approx(1.0, rel=1e-14)
    assert kernel.spectral_radius(np.zeros((4, 4))) == 0.0
    assert kernel.spectral_radius(np.eye(6, k=1)) == 0.0  # nilpotent
    assert kernel.spectral_radius(np.diag([0.5, -2.0, 1.0])) == 2.0
    roots = [0.9 * np.exp(0.3j), 0.9 * np.exp(-0.3j), -0.5, 0.999, 0.999]  # a double root
    companion = arx_to_state_space(-np.real(np.poly(roots))[1:], np.ones(5)).A
    assert kernel.spectral_radius(companion) == pytest.approx(0.999, rel=1e-7)
    assert kernel.spectral_radius([[np.nan, 0.0], [0.0, 1.0]]) == np.inf
    with pytest.raises(ValueError, match="square"):
        kernel.spectral_radius(np.zeros((2, 3)))


def test_the_kernel_declines_what_numpy_must_decide():
    law_kernel = kernel.LawKernel(20, 20)
    core = PredictiveCore(TUNED, 2)
    model = arx_to_state_space([1.2, -0.5], [0.1, 0.05])
    A, B, E, C = core.augmented(model)
    bad = A.copy()
    bad[0, 0] = np.nan
    assert law_kernel.build(bad, B, E, C, 0.04) is None
    assert law_kernel.build(A, B, E, C, 0.0) is None  # R must be positive
    # Markov parameters so large that R is lost: Cholesky fails in floating point.
    huge = arx_to_state_space([1.0, 0.0], [1e200, 1e200])
    assert law_kernel.build(*core.augmented(huge), 1e-300) is None
    responding = np.zeros(A.shape[0])
    responding[0] = 1.0  # z = x_1 responds to the known input: numpy refuses it
    assert law_kernel.build(A, B, E, C, 0.04, state_weight=responding) is None
    with pytest.raises(ValueError, match="known input"):
        predictive_law(A, B, C, 20, 0.04, known_input_matrix=E, control_horizon=20,
                       state_weight=responding)
    with pytest.raises(ValueError, match="N_u"):
        kernel.LawKernel(4, 5)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_kernel_refuses_a_weighted_state_that_sees_the_known_input_as_numpy_does(sign):
    """A state weight w whose z = w x responds to the known input, with either sign
    (w = +-e_1 on a first-order model: w A^i E = +-0.1 * 0.5^i), or only from the second
    step on (w E = 0 exactly, w A E != 0): the kernel returns None, as predictive_law
    raises. A test on ``s > 0`` only would let the kernel build, for w = -e_1, a law that
    numpy refuses."""
    core = PredictiveCore(TUNED, 1)
    A, B, E, C = core.augmented(arx_to_state_space([0.5], [0.1]))
    w = np.zeros(A.shape[0])
    w[0] = sign
    assert np.all(sign * np.array([w @ np.linalg.matrix_power(A, i) @ E for i in range(20)]) > 0)
    later = np.array([0.5, 1.0, 0.0, 0.0])  # the plant's states of an ARX(3) and the washout's
    A3, B3, E3, C3 = core.augmented(arx_to_state_space([1.2, -0.5, 0.1], [0.5, -0.25, 0.125]))
    assert later @ E3 == 0.0 and later @ A3 @ E3 != 0.0
    law_kernel = kernel.LawKernel(20, 20)
    travel = np.zeros(A3.shape[0])  # the washout's state, which the reference never reaches:
    travel[-1] = 1.0                # built (the refusals are not the kernel declining all)
    assert law_kernel.build(A3, B3, E3, C3, 0.04, state_weight=travel) is not None
    for system, weight in (((A, B, E, C), w), ((A3, B3, E3, C3), later)):
        assert law_kernel.build(*system, 0.04, state_weight=weight) is None
        with pytest.raises(ValueError, match="known input"):
            predictive_law(system[0], system[1], system[3], 20, 0.04, known_input_matrix=system[2],
                           control_horizon=20, state_weight=weight)


def _kalman_pair(order):
    compiled = KalmanFilter(order, 0.01, 0.0004, 1.0)
    reference = KalmanFilter(order, 0.01, 0.0004, 1.0)
    reference._measurement_c = reference._time_c = None
    assert compiled._measurement_c is not None
    return compiled, reference


def test_kalman_updates_are_the_numpy_updates():
    rng = np.random.default_rng(3)
    compiled, reference = _kalman_pair(4)
    model = _random_model(rng, 4)
    for k in range(400):
        if k % 50 == 0:  # a new model, a new order, a covariance reset
            order = int(rng.integers(1, 17))
            model = _random_model(rng, order)
            for f in (compiled, reference):
                f.change_order(order)
        if k % 70 == 0:
            for f in (compiled, reference):
                f.reset_covariance()
        y = float(rng.normal())
        ours, theirs = compiled.measurement_update(model, y), reference.measurement_update(model, y)
        np.testing.assert_allclose(ours.state, theirs.state, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(ours.gain, theirs.gain, rtol=1e-9, atol=1e-12)
        assert ours.innovation == pytest.approx(theirs.innovation, rel=1e-9, abs=1e-12)
        before = ours.state.copy()
        u = float(rng.normal())
        compiled.time_update(model, u)
        reference.time_update(model, u)
        np.testing.assert_array_equal(ours.state, before)  # replaced, not written into
        np.testing.assert_allclose(compiled.state, reference.state, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(compiled.covariance, reference.covariance, rtol=1e-9,
                                   atol=1e-12)
    # One measurement update from the same state is the numpy one bit for bit.
    compiled.state, compiled.covariance = reference.state, reference.covariance
    ours, theirs = compiled.measurement_update(model, 0.3), reference.measurement_update(model, 0.3)
    np.testing.assert_array_equal(ours.state, theirs.state)
    np.testing.assert_array_equal(compiled.covariance, reference.covariance)


def _closed_loop(with_kernel, settings, seconds=6.0):
    plant = ModePlant(ModePlantParameters(noise_v=0.005, offset_v=0.02), seed=2)
    controller = AdaptiveController(settings)
    assert controller.core.kernel is not None
    if not with_kernel:
        controller.core.kernel = None
        controller.core.kalman._measurement_c = controller.core.kalman._time_c = None
    samples = int(seconds * settings.sample_rate_hz)
    phase = np.arange(samples) % 1200
    reference = 2.0 * ((phase < 400).astype(float) - ((phase >= 600) & (phase < 1000)))
    direction = np.where(phase < 600, 1.0, -1.0)
    commands, reasons, radii = [], [], []
    for k in range(samples):
        command = controller.step(plant.measure(), reference[k], direction[k])
        plant.step(command)
        commands.append(command)
        reasons.append(controller.last_record.fallback_reason)
        radii.append(controller.last_record.closed_loop_spectral_radius)
    return np.array(commands), reasons, np.array(radii)


@pytest.mark.parametrize("name, changes", [("tuned", {}), ("paper", {}),
                                           ("tuned", {"travel_weight": 0.2})])
def test_controller_with_the_kernel_is_the_numpy_controller(name, changes):
    settings = dataclasses.replace(preset(name), **changes)
    commands, reasons, radii = _closed_loop(True, settings)
    expected, expected_reasons, expected_radii = _closed_loop(False, settings)
    assert reasons == expected_reasons
    assert {"", "cold_start"} <= set(reasons)
    np.testing.assert_allclose(commands, expected, rtol=0, atol=1e-9 * np.max(np.abs(expected)))
    np.testing.assert_allclose(radii, expected_radii, rtol=1e-9)  # NaN where not checked


def test_without_a_compiler_the_controller_runs_in_numpy(monkeypatch):
    def no_compiler(source):
        raise BuildError("no C compiler found")

    monkeypatch.setattr(kernel, "load_library", no_compiler)
    controller = AdaptiveController(TUNED)
    assert controller.core.kernel is None and controller.core.kalman._measurement_c is None
    plant = ModePlant(ModePlantParameters(noise_v=0.005), seed=1)
    for k in range(300):
        command = controller.step(plant.measure(), 2.0 if k > 150 else 0.0, 1.0)
        assert np.isfinite(command)
        plant.step(command)
