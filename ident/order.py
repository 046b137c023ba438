"""On-line order determination by the F-test (Table 1 steps 7-9 and the N_f rule).

The residual sums R_k(t) accumulate each sample's loss increment of order k.
Because order k's column is fitted to y(t - n + k) (it lags n - k samples),
the sums are compared at R_k(t - k, N), which covers the same outputs
y(t - n - N + 1 .. t - n) for every order (step 9). For a lower order i and a
higher order j,

    F_ij = [(R_i - R_j) / (2 (j - i))] / [R_j / (min(t - j, N) - 2 j)]
         ~ F(2 (j - i), min(t - j, N) - 2 j)

under the hypothesis that the extra 2 (j - i) parameters are zero. The
candidate order is the smallest k for which the highest order n_max is not
significantly better at the chosen confidence; it becomes the selected order only after
N_f consecutive samples proposed it (the paper's supervisory rule).
"""

from scipy.stats import f as f_distribution

from cmmvib.ident.results import IdentificationEvent

__all__ = ["OrderSelector", "OrderTest"]


class OrderTest:
    """Result of one order test.

    Attributes
    ----------
    candidate : int or None
        Proposed order, or None while no test is possible yet.
    statistic : float
        F_{candidate, n_max}, the first statistic below its critical value (or,
        when the candidate is n_max, the last significant F_{n_max - 1, n_max}).
    threshold : float
        The critical value that statistic was compared with.
    """

    __slots__ = ("candidate", "statistic", "threshold")

    def __init__(self, candidate, statistic, threshold):
        self.candidate = candidate
        self.statistic = statistic
        self.threshold = threshold


class OrderSelector:
    """Windowed residual sums, F-tests and the N_f confirmation rule.

    Parameters
    ----------
    max_order : int
    window : int
        N, in samples.
    confidence : float
        Confidence level of the F-test.
    initial_order : int
    confirmations : int
        N_f.
    sample_time_s : float
    """

    def __init__(self, max_order, window, confidence, initial_order, confirmations, sample_time_s):
        self.max_order = int(max_order)
        self.window = int(window)
        self.confidence = float(confidence)
        self.order = int(initial_order)
        self.confirmations = int(confirmations)
        self.sample_time_s = float(sample_time_s)
        self.count = 0
        self.length = self.window + self.max_order + 2
        # cumulative[k][c % length] = R_k(c); R_k(0) = 0 (the prior loss is not a residual).
        self.cumulative = [[0.0] * self.length for _ in range(self.max_order + 1)]
        self.totals = [0.0] * (self.max_order + 1)
        self.pending = None
        self.pending_count = 0
        self.last_test = OrderTest(None, float("nan"), float("nan"))
        # critical[df1][df2] for df1 = 2..2 n_max (even), df2 = 1..window.
        self.critical = {}
        df2_values = list(range(1, self.window + 1))
        for difference in range(1, self.max_order):
            df1 = 2 * difference
            values = f_distribution.ppf(self.confidence, df1, df2_values)
            self.critical[df1] = [float("nan")] + [float(v) for v in values]

    def critical_value(self, df1, df2):
        """Return the F(df1, df2) quantile at the confidence level (cached table)."""
        return self.critical[df1][df2]

    def windowed_sums(self, count=None):
        """Return [(R_k(c_k, N), samples_k)] for k = 0..n at c_k = count - k.

        Entries are None where c_k < 1.
        """
        count = self.count if count is None else count
        out = []
        for order in range(self.max_order + 1):
            c = count - order
            if c < 1:
                out.append(None)
                continue
            history = self.cumulative[order]
            if c > self.window:
                value = history[c % self.length] - history[(c - self.window) % self.length]
                out.append((value, self.window))
            else:
                out.append((history[c % self.length], c))
        return out

    def add(self, loss_increments):
        """Add one sample's loss increments (indexed by augmented column)."""
        self.count += 1
        slot = self.count % self.length
        totals = self.totals
        cumulative = self.cumulative
        for order in range(self.max_order + 1):
            totals[order] += loss_increments[2 * order]
            cumulative[order][slot] = totals[order]

    def test(self):
        """Run the F-tests on the current sums; return an :class:`OrderTest`.

        Each order k = 1, 2, ... is tested against the highest order n_max,
        F_{k,n_max} ~ F(2 (n_max - k), min(t - n_max, N) - 2 n_max); the candidate
        is the first k for which the highest order is not significantly better.
        (Testing k against every higher order, as a first prototype did, gives
        more false order changes for no gain in detection: see the docs.)
        """
        # The sums of windowed_sums(), taken only as far as the test goes (it runs at
        # every adapting sample): the highest order's, then the lower ones' in turn.
        n, count, window, length = self.max_order, self.count, self.window, self.length
        if count - n < 1:  # the highest order has no sample yet (the lower ones have)
            return OrderTest(None, float("nan"), float("nan"))
        cumulative = self.cumulative
        c = count - n
        history = cumulative[n]
        if c > window:
            r_high, samples = history[c % length] - history[(c - window) % length], window
        else:
            r_high, samples = history[c % length], c
        df2 = samples - 2 * n
        if df2 < 1 or r_high <= 0.0:
            return OrderTest(None, float("nan"), float("nan"))
        scale = df2 / r_high
        critical = self.critical
        value = threshold = float("nan")  # n_max = 1: no lower order to test, 1 it is
        for low in range(1, n):
            c = count - low
            history = cumulative[low]
            if c > window:
                r_low = history[c % length] - history[(c - window) % length]
            else:
                r_low = history[c % length]
            df1 = 2 * (n - low)
            value = (r_low - r_high) / df1 * scale
            threshold = critical[df1][df2]
            if value <= threshold:
                return OrderTest(low, value, threshold)
        return OrderTest(n, value, threshold)

    def decide(self, sample):
        """Test and apply the N_f rule; return the order-change event or None."""
        result = self.test()
        self.last_test = result
        candidate = result.candidate
        if candidate is None or candidate == self.order:
            self.pending = None
            self.pending_count = 0
            return None
        if candidate == self.pending:
            self.pending_count += 1
        else:
            self.pending = candidate
            self.pending_count = 1
        if self.pending_count < self.confirmations:
            return None
        previous = self.order
        self.order = candidate
        self.pending = None
        self.pending_count = 0
        return IdentificationEvent(
            kind="order_change",
            sample=sample,
            time_s=sample * self.sample_time_s,
            statistic=result.statistic,
            threshold=result.threshold,
            order=candidate,
            message=(
                f"order {previous} -> {candidate} after {self.confirmations} consecutive "
                f"F-tests (F = {result.statistic:.4g}, critical {result.threshold:.4g})"
            ),
        )
