"""Supervision of the modelling: noise mean (eq. 11) and abrupt-change detectors.

* :class:`NoiseMeanEstimator`: M(k) = (k-1)/k M(k-1) + y(k)/k (equation 11).
* :class:`VarianceChangeDetector`: the two-window F-test of equations 12-13.
  The old window holds N1 + 1 residuals e(k-N1-N2-1 .. k-N2-1), the new window
  N2 + 1 residuals e(k-N2 .. k); f = S_2^2 / S_1^2 ~ F(N2, N1); an alarm starts
  when f >= F_alpha.
* :class:`CusumDetector`: the two-sided CUSUM of equation 14 with reference
  b = Delta / 2. The paper writes the low-side alarm as S_L < -h; since
  S_L >= 0 by construction we use S_L > h, the usual reading of [14]. Both sums
  restart from zero after an alarm.

* :class:`ExcitationDetector` (not in the paper): a dead zone for adaptation.
  The output is informative while its short-time mean square stands above the
  noise floor measured in quiet stretches; outside, the estimates are kept
  rather than fitted to noise (Astrom & Wittenmark's dead zone).

Alarms are reported once, when they start (rising edge), as
:class:`~cmmvib.ident.results.IdentificationEvent`.
"""

import math

from cmmvib.ident.results import IdentificationEvent

__all__ = ["NoiseMeanEstimator", "VarianceChangeDetector", "CusumDetector", "ExcitationDetector"]


class NoiseMeanEstimator:
    """The running mean of equation (11)."""

    def __init__(self):
        self.count = 0
        self.mean = 0.0

    def update(self, y):
        """Add ``y``; return the new mean M(k).

        Written as M += (y - M) / k, which is equation (11) and keeps M exactly
        constant when y is constant and equal to M.
        """
        self.count += 1
        self.mean += (y - self.mean) / self.count
        return self.mean


class VarianceChangeDetector:
    """Two sliding windows and the variance-ratio F statistic (equations 12-13).

    Parameters
    ----------
    window_old : int
        N1.
    window_new : int
        N2.
    threshold : float
        F_alpha.
    sample_time_s : float
    recompute_every : int
        The running sums are recomputed from the buffer this often (samples),
        so that rounding errors of add/remove cannot accumulate.

    Notes
    -----
    The sums are one-pass (sum and sum of squares, of each value minus a shift per
    window, 0 until needed), and ``sum x^2 - (sum x)^2 / n`` cancels when a window's
    mean is far above its spread, or after a large value left it. When a window's result
    falls below :data:`CANCELLATION` times the largest sum of squares since the last
    recomputation (half of the 16 digits lost), the sums are recomputed from the buffer
    about each window's own mean, which is equation 13 as written.
    """

    #: See the notes: below this fraction of the sums' scale, the windows are recomputed.
    CANCELLATION = 1e-8

    def __init__(self, window_old, window_new, threshold, sample_time_s, recompute_every=256):
        self.window_old = int(window_old)
        self.window_new = int(window_new)
        self.threshold = float(threshold)
        self.sample_time_s = float(sample_time_s)
        self.recompute_every = int(recompute_every)
        self.length = self.window_old + self.window_new + 2
        self.buffer = [0.0] * self.length
        self.count = 0
        self.sums = [0.0, 0.0, 0.0, 0.0]  # old sum, old squares, new sum, new squares
        self.shifts = [0.0, 0.0]  # subtracted from the old and the new window's values
        self._scale = 0.0  # the largest sum of squares since the last recomputation
        self.alarm = False
        self.statistic = float("nan")

    def _recompute(self, centre=False):
        """The sums from the buffer; with `centre`, about each window's own mean."""
        buffer = self.buffer
        newest = self.count
        new = [buffer[(newest - i) % self.length] for i in range(self.window_new + 1)]
        old = [
            buffer[(newest - self.window_new - 1 - i) % self.length]
            for i in range(self.window_old + 1)
        ]
        if centre:
            self.shifts = [sum(old) / len(old), sum(new) / len(new)]
        shift_old, shift_new = self.shifts
        old = [x - shift_old for x in old]
        new = [x - shift_new for x in new]
        self.sums = [sum(old), sum(x * x for x in old), sum(new), sum(x * x for x in new)]
        self._scale = max(self.sums[1], self.sums[3])

    def update(self, residual, sample, armed=True):
        """Add one residual; return an event when an alarm starts, else None.

        Parameters
        ----------
        residual : float
        sample : int
            Sample index, for the event.
        armed : bool
            When False the buffers fill but no alarm is raised.
        """
        self.count += 1
        length = self.length
        buffer = self.buffer
        slot = self.count % length
        shift_old, shift_new = self.shifts
        leaving = buffer[slot] - shift_old  # e(k - N1 - N2 - 2) leaves the old window
        buffer[slot] = residual
        moving = buffer[(self.count - self.window_new - 1) % length]  # new -> old
        moving_old, moving_new, entering = moving - shift_old, moving - shift_new, residual - shift_new
        sums = self.sums
        sums[0] += moving_old - leaving
        sums[1] += moving_old * moving_old - leaving * leaving
        sums[2] += entering - moving_new
        sums[3] += entering * entering - moving_new * moving_new
        scale = self._scale
        if sums[1] > scale or sums[3] > scale:
            self._scale = sums[1] if sums[1] > sums[3] else sums[3]
        if self.count % self.recompute_every == 0:
            self._recompute()
            sums = self.sums
        if self.count < length:
            self.statistic = float("nan")
            return None
        n_old = self.window_old + 1
        n_new = self.window_new + 1
        spread_old = sums[1] - sums[0] * sums[0] / n_old
        spread_new = sums[3] - sums[2] * sums[2] / n_new
        bound = self.CANCELLATION * self._scale
        if spread_old < bound or spread_new < bound:  # digits lost
            self._recompute(centre=True)
            sums = self.sums
            spread_old = sums[1] - sums[0] * sums[0] / n_old
            spread_new = sums[3] - sums[2] * sums[2] / n_new
        var_old = spread_old / self.window_old
        var_new = spread_new / self.window_new
        if var_old > 0.0:
            statistic = var_new / var_old
        else:
            statistic = float("inf") if var_new > 0.0 else 1.0
        self.statistic = statistic
        triggered = statistic >= self.threshold
        event = None
        if triggered and armed and not self.alarm:
            event = IdentificationEvent(
                kind="variance_change",
                sample=sample,
                time_s=sample * self.sample_time_s,
                statistic=statistic,
                threshold=self.threshold,
                message=(
                    f"residual variance ratio S2^2/S1^2 = {statistic:.4g} >= F_alpha = "
                    f"{self.threshold:.4g} (N1 = {self.window_old}, N2 = {self.window_new})"
                ),
            )
        self.alarm = triggered and armed
        return event


class CusumDetector:
    """Two-sided CUSUM chart of equation (14).

    Parameters
    ----------
    shift : float
        Delta, the mean shift to detect (output units); b = Delta / 2.
    threshold : float
        h (output units).
    sample_time_s : float
    """

    def __init__(self, shift, threshold, sample_time_s):
        self.reference = 0.5 * float(shift)
        self.threshold = float(threshold)
        self.sample_time_s = float(sample_time_s)
        self.high = 0.0
        self.low = 0.0

    def reset(self):
        """Restart both sums from zero."""
        self.high = 0.0
        self.low = 0.0

    def update(self, residual, sample, armed=True):
        """Add one residual; return an event on an alarm (the sums restart), else None.

        While not `armed` (the detector's warm-up) the sums stay at zero: they start when
        the detector arms, so the start-up transient of the residuals it did not watch
        cannot raise an alarm at the first armed sample.
        """
        if not armed:
            self.high = self.low = 0.0
            return None
        high = self.high + residual - self.reference
        low = self.low - residual - self.reference
        self.high = high if high > 0.0 else 0.0
        self.low = low if low > 0.0 else 0.0
        if self.high > self.threshold:
            kind, statistic, direction = "mean_shift_up", self.high, "S_H"
        elif self.low > self.threshold:
            kind, statistic, direction = "mean_shift_down", self.low, "S_L"
        else:
            return None
        self.reset()
        return IdentificationEvent(
            kind=kind,
            sample=sample,
            time_s=sample * self.sample_time_s,
            statistic=statistic,
            threshold=self.threshold,
            message=(
                f"CUSUM {direction} = {statistic:.4g} > h = {self.threshold:.4g} "
                f"(Delta = {2 * self.reference:.4g})"
            ),
        )


class ExcitationDetector:
    """Is the signal informative? A dead zone on the short-time output power.

    ``power(k) = power(k-1) + (y_c(k)^2 - power(k-1)) / window`` (exponential
    average of the centred output over about ``window`` samples). The noise
    floor is the same average taken over a slower window (``8 window``), updated
    only while the signal is not excited, and started from the first ``window``
    samples (a cold start is normally at rest); when the short-time power falls
    below the floor, the floor follows it within a window, so that a start in
    the middle of a vibration does not leave the floor too high. A sample is excited while
    ``power > ratio^2 floor``, or for ``window`` samples after the input moved by
    more than ``input_step`` (``hold`` samples when given): a velocity step is
    known to excite before the output shows it. With ``ratio`` 0 the output rule
    is off and only the input rule decides: adaptation in a window after each
    step of the input (a motion event), none in between.

    Parameters
    ----------
    ratio : float
        Output RMS over the noise RMS above which the output is informative
        (> 1; 0 switches the output rule off).
    window : int
        Samples of the short-time average (>= 1).
    input_step : float
        Change of the input between two samples that counts as excitation
        (input units); ``inf`` disables the input rule.
    hold : int, optional
        Samples counted as excited after such a change (default: ``window``).

    Attributes
    ----------
    power, floor : float
        Short-time output power and noise floor (output units squared).
    excited : bool
        The decision of the latest :meth:`update`.
    """

    def __init__(self, ratio, window, input_step=float("inf"), hold=None):
        if not (ratio == 0.0 or ratio > 1.0):
            raise ValueError(f"excitation ratio must be 0 (output rule off) or > 1, got {ratio!r}")
        if int(window) < 1:
            raise ValueError(f"excitation window must be >= 1 sample, got {window!r}")
        hold = int(window) if hold is None else int(hold)
        if hold < 1:
            raise ValueError(f"excitation hold must be >= 1 sample, got {hold!r}")
        # (a product, not ** 2, which raises OverflowError above 1.3e154: inf, no power exceeds it)
        self.ratio_squared = float(ratio) * float(ratio) if ratio else math.inf
        self.window = int(window)
        self.hold_samples = hold
        self.input_step = float(input_step)
        self.power = 0.0
        self.floor = 0.0
        self.count = 0
        self.hold = 0
        self.previous_input = 0.0
        self.excited = False

    def update(self, centred_output, input_value):
        """Add one sample (output with its mean removed, and the input); return excited."""
        y2 = centred_output * centred_output
        self.count += 1
        if abs(input_value - self.previous_input) > self.input_step:
            self.hold = self.hold_samples
        self.previous_input = input_value
        if self.count <= self.window:  # cold start at rest: learn the floor
            self.floor += (y2 - self.floor) / self.count
            self.power = self.floor
            self.excited = self.hold > 0
        else:
            self.power += (y2 - self.power) / self.window
            self.excited = self.hold > 0 or self.power > self.ratio_squared * self.floor
            if self.power < self.floor:  # follows a falling floor within a window
                self.floor += (self.power - self.floor) / self.window
            elif not self.excited:
                self.floor += (self.power - self.floor) / (8 * self.window)
        if self.hold > 0:
            self.hold -= 1
        return self.excited
