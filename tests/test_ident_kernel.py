"""The C kernel of the UDU^T update against the same recursion in Python (the fallback), and its build."""

import math

import numpy as np
import pytest

from cmmvib.ident import kernel
from cmmvib.cosim.errors import BuildError
from cmmvib.ident import udls
from cmmvib.ident.udls import MultipleModelLeastSquares, python_update


@pytest.mark.parametrize("max_order", [1, 3, 8])
def test_kernel_is_the_python_recursion_bit_for_bit(max_order):
    rng = np.random.default_rng(max_order)
    lam, limit = 0.99, 1.0e8
    estimator = MultipleModelLeastSquares(max_order, lam, 100.0, limit)
    columns, diagonal = estimator.columns, estimator.diagonal
    signal = np.cumsum(rng.standard_normal(600 + estimator.size)) * 0.1
    for t in range(600):
        phi = (signal[t:t + estimator.size] + 0.01 * rng.standard_normal(estimator.size)).tolist()
        adapt = t % 7 != 3  # some samples only evaluated
        outcome = estimator.update(phi, adapt)
        columns, diagonal, f, increments, accepted, largest = python_update(
            columns, diagonal, phi, lam, limit, adapt)
        assert outcome.prediction_errors == f
        assert outcome.loss_increments == increments
        assert outcome.accepted == accepted and outcome.largest_covariance == largest
        assert estimator.columns == columns and estimator.diagonal == diagonal


def test_rejected_and_non_finite_updates_leave_the_factors_alone():
    estimator = MultipleModelLeastSquares(2, 0.99, 1.0e6, 1.0e6 * 1.001)
    before = estimator.snapshot()
    outcome = estimator.update([0.0, 0.0, 0.0, 0.0, 0.0])  # no information: D grows by 1/lambda
    assert not outcome.accepted and outcome.largest_covariance == pytest.approx(1.0e6 / 0.99)
    np.testing.assert_array_equal(estimator.unit, before[0])
    np.testing.assert_array_equal(estimator._diagonal, before[1])
    outcome = estimator.update([1.0, math.nan, 0.5, 0.0, 2.0])
    assert not outcome.accepted and outcome.largest_covariance == math.inf
    np.testing.assert_array_equal(estimator._diagonal, before[1])


def test_the_library_is_built_once_per_source_and_compiler(tmp_path, monkeypatch):
    monkeypatch.setenv("CMMVIB_CACHE", str(tmp_path))
    path = kernel.library_path()
    assert path.parent == tmp_path / "kernels" and not path.exists()
    kernel._build(kernel.c_compiler(), path)
    first = path.stat().st_mtime_ns
    assert path.is_file() and list(path.parent.iterdir()) == [path]  # no temporary left
    edited = tmp_path / "udls_kernel.c"
    edited.write_text(kernel.SOURCE.read_text() + "\n/* edited */\n")
    monkeypatch.setattr(kernel, "SOURCE", edited)
    assert kernel.library_path() != path  # another source: another library
    assert path.stat().st_mtime_ns == first


def test_a_source_that_does_not_compile_names_the_file(tmp_path, monkeypatch):
    monkeypatch.setenv("CMMVIB_CACHE", str(tmp_path))
    broken = tmp_path / "udls_kernel.c"
    broken.write_text("int cmmvib_udls_update(void) { return x; }\n")
    monkeypatch.setattr(kernel, "SOURCE", broken)
    with pytest.raises(kernel.BuildError, match="udls_kernel.c"):
        kernel._build(kernel.c_compiler(), kernel.library_path())
    assert not any((tmp_path / "kernels").iterdir())


def test_without_a_compiler_the_python_recursion_gives_the_same_factors(monkeypatch):
    rng = np.random.default_rng(4)
    compiled = MultipleModelLeastSquares(8, 0.99, 1.0e4, 1.0e10)

    def no_compiler():
        raise BuildError("no C compiler found")

    monkeypatch.setattr(udls, "udls_update", no_compiler)
    fallback = MultipleModelLeastSquares(8, 0.99, 1.0e4, 1.0e10)
    assert fallback._kernel is None and compiled._kernel is not None
    for t in range(300):
        phi = rng.standard_normal(compiled.size).tolist()
        a, b = compiled.update(phi, t % 5 != 0), fallback.update(phi, t % 5 != 0)
        assert (a.prediction_errors, a.loss_increments, a.accepted, a.largest_covariance) == \
            (b.prediction_errors, b.loss_increments, b.accepted, b.largest_covariance)
    assert compiled.columns == fallback.columns and compiled.diagonal == fallback.diagonal


def test_a_regressor_or_factor_of_the_wrong_size_is_refused():
    estimator = MultipleModelLeastSquares(2, 0.99, 1.0e4, 1.0e10)
    with pytest.raises(ValueError, match="regressor has 5 entries, got 1"):
        estimator.update([1.0])
    with pytest.raises(ValueError, match="D has 5 entries, got 1"):
        estimator.diagonal = [5.0]
    with pytest.raises(ValueError, match="U has 5 columns, got 2"):
        estimator.columns = [[], [0.0]]
