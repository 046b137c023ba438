"""Speed of one full on-line identification update (issue 4), and boundedness over a million.

Prints the median and 99th percentile of one ``OnlineIdentifier.update`` (all
n_max = 8 orders, the order F-test and both detectors) on a simulated two-mode
process at 400 Hz, and the ratios to

* 8 independent recursive least-squares estimators (orders 1..8, covariance
  form, plain Python lists like the identifier: what the multiple-model
  factorisation replaces);
* a batch refit per step (numpy.linalg.lstsq of all 8 orders on the last
  120 samples).

``--million`` also runs 10^6 updates with forgetting 0.99 on non-exciting data
(constant input, no noise) and on badly scaled data and checks for NaN/inf and
D > 0 (about two minutes per case).

Run: ``python benchmarks/bench_ident.py [--samples 20000] [--million]``
"""

import argparse
import math
import time

import numpy as np

from cmmvib.ident import IdentifierSettings, OnlineIdentifier


def _process(count, seed=0):
    rng = np.random.default_rng(seed)
    denominator = np.convolve([1, -2 * 0.97 * np.cos(2 * np.pi * 20 / 400), 0.97 ** 2],
                              [1, -2 * 0.96 * np.cos(2 * np.pi * 31 / 400), 0.96 ** 2])
    a = -denominator[1:]
    b = np.array([0.5, -0.3, -0.3, 0.1])
    u = rng.standard_normal(count)
    y = np.zeros(count)
    for t in range(4, count):
        y[t] = a @ y[t - 4:t][::-1] + b @ u[t - 4:t][::-1] + 0.01 * rng.standard_normal()
    return y.tolist(), u.tolist()


class _Rls:
    """Covariance-form RLS of one ARX(n, n-1) model, Python lists."""

    def __init__(self, order, forgetting, rho=1e4):
        self.size = 2 * order
        self.theta = [0.0] * self.size
        self.p = [[rho if i == j else 0.0 for j in range(self.size)] for i in range(self.size)]
        self.forgetting = forgetting

    def update(self, regressor, y):
        p = self.p
        pphi = [sum(map(float.__mul__, row, regressor)) for row in p]
        denominator = self.forgetting + sum(map(float.__mul__, regressor, pphi))
        gain = [value / denominator for value in pphi]
        error = y - sum(map(float.__mul__, regressor, self.theta))
        self.theta = [t + g * error for t, g in zip(self.theta, gain)]
        scale = 1.0 / self.forgetting
        self.p = [[(pij - gi * pj) * scale for pij, pj in zip(row, pphi)] for row, gi in zip(p, gain)]
        return error


def _time(function, count):
    samples = []
    clock = time.perf_counter_ns
    for k in range(count):
        start = clock()
        function(k)
        samples.append(clock() - start)
    samples = np.array(samples[min(1000, count // 10):]) / 1000.0
    return float(np.median(samples)), float(np.percentile(samples, 99))


def bench(count):
    y, u = _process(count)
    identifier = OnlineIdentifier(IdentifierSettings())
    update = identifier.update
    median, p99 = _time(lambda k: update(y[k], u[k - 1] if k else 0.0), count)
    print(f"OnlineIdentifier.update (8 orders + order test + detectors): "
          f"median {median:.1f} us, p99 {p99:.1f} us  (target <= 100 / <= 250 us)")

    estimators = [_Rls(order, 0.99) for order in range(1, 9)]

    def rls_step(k):
        for order, estimator in enumerate(estimators, start=1):
            regressor = []
            for lag in range(1, order + 1):
                regressor.append(y[k - lag] if k >= lag else 0.0)
                regressor.append(u[k - lag] if k >= lag else 0.0)
            estimator.update(regressor, y[k])

    rls_median, rls_p99 = _time(rls_step, min(count, 5000))
    print(f"8 independent RLS estimators:       median {rls_median:.1f} us, p99 {rls_p99:.1f} us"
          f"  -> ratio RLS / identifier {rls_median / median:.2f} (median)")

    y_array, u_array = np.array(y), np.array(u)
    window = 120

    def batch_step(k):
        k = max(k, window + 8)
        for order in range(1, 9):
            rows = np.arange(k - window, k)
            columns = [y_array[rows - lag] for lag in range(1, order + 1)]
            columns += [u_array[rows - lag] for lag in range(1, order + 1)]
            np.linalg.lstsq(np.column_stack(columns), y_array[rows], rcond=None)

    batch_median, batch_p99 = _time(batch_step, min(count, 3000))
    print(f"batch refit per step (lstsq, 8 orders, N = {window}): median {batch_median:.1f} us, "
          f"p99 {batch_p99:.1f} us  -> ratio batch / identifier {batch_median / median:.1f} (median)")


def million(kind):
    identifier = OnlineIdentifier(IdentifierSettings(forgetting_factor=0.99))
    rng = np.random.default_rng(7)
    start = time.perf_counter()
    noise = rng.standard_normal(1_000_000).tolist()
    for k in range(1_000_000):
        if kind == "non-exciting":
            step = identifier.update(0.5, 1.0)
        else:
            step = identifier.update(1e-6 * noise[k] + (1e3 if k % 100_000 == 0 else 0.0),
                                     1e5 * noise[k - 1] if (k // 50_000) % 2 else 2e4)
        if not math.isfinite(step.residual):
            raise SystemExit(f"{kind}: non-finite residual at update {k}")
    diagonal = identifier.estimator.diagonal
    finite = all(math.isfinite(v) for column in identifier.estimator.columns for v in column)
    print(f"10^6 updates, {kind}: D in [{min(diagonal):.3g}, {max(diagonal):.3g}] (all > 0: "
          f"{min(diagonal) > 0}), U finite: {finite}, frozen at end: {identifier.frozen}, "
          f"{time.perf_counter() - start:.0f} s")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument("--million", action="store_true")
    arguments = parser.parse_args()
    bench(arguments.samples)
    if arguments.million:
        million("non-exciting")
        million("badly scaled")


if __name__ == "__main__":
    main()
