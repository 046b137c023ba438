"""Settings of the on-line DDS modelling, with every default in one place.

The defaults are the paper's experimental values (Shi & Ni, section 3.3):
maximum order 8, initial order 2, forgetting factor 0.99, order window 120,
confidence 0.99, N_f = 3, N1 = N2 = 50, F_alpha = 2.73, Delta = 0.1, and the
controller's sampling interval of 2.5 ms (400 Hz).
"""

from dataclasses import dataclass, fields
import math

__all__ = ["IdentifierSettings", "DEFAULT_SETTINGS"]


@dataclass(frozen=True)
class IdentifierSettings:
    """All parameters of :class:`cmmvib.ident.online.OnlineIdentifier`.

    Parameters
    ----------
    max_order : int
        Highest order n_max of the candidate set ARX(n, n-1), n = 1..n_max.
    forgetting_factor : float
        Exponential forgetting factor lambda in (0, 1]; 1 is ordinary least squares.
    initial_covariance : float
        rho of D(0) = rho * I (U(0) = I): the prior covariance, in (data units)^-2.
        Equivalent to adding lambda^t / rho * (|theta|^2 + 1) to every loss.
    covariance_limit : float
        Identifiability bound: an update that would make any diagonal entry of D
        exceed this value (or be non-finite / non-positive) is rejected and the
        estimation is frozen until an update passes again. Must exceed
        ``initial_covariance / forgetting_factor``.
    initial_order : int
        The order selected before the first accepted order test (paper: 2).
    order_window : int
        Window N (samples) of the windowed residual sums R_i(t, N) (paper: 120).
    order_confidence : float
        Confidence level of the order F-test (paper: 0.99).
    order_confirmations : int
        N_f: a new order is accepted only after this many consecutive tests
        have proposed it (paper: 3).
    remove_mean : bool
        Estimate the output mean by equation (11) and identify on y - M(t).
    variance_window_old, variance_window_new : int
        N1 and N2 of equations (12)-(13); each window holds N + 1 residuals.
    variance_threshold : float
        F_alpha of the two-window variance test (paper: 2.73).
    cusum_shift : float
        Delta of equation (14), in output units; the reference value is Delta / 2.
    cusum_threshold : float
        h of the two-sided CUSUM, in output units.
    detector_warmup : int
        Number of samples after start (or after a covariance reset) during which
        the abrupt-change detectors only fill their buffers and raise no alarm.
    sample_time_s : float
        Sampling interval in seconds; event times are ``sample * sample_time_s``.

    Raises
    ------
    ValueError
        If a value is out of range; the message names the field.
    """

    max_order: int = 8
    forgetting_factor: float = 0.99
    initial_covariance: float = 1.0e4
    covariance_limit: float = 1.0e10
    initial_order: int = 2
    order_window: int = 120
    order_confidence: float = 0.99
    order_confirmations: int = 3
    remove_mean: bool = True
    variance_window_old: int = 50
    variance_window_new: int = 50
    variance_threshold: float = 2.73
    cusum_shift: float = 0.1
    cusum_threshold: float = 0.5
    detector_warmup: int = 120
    sample_time_s: float = 0.0025

    def __post_init__(self):
        def fail(name, why):
            value = getattr(self, name)
            raise ValueError(f"IdentifierSettings.{name} = {value!r}: {why}")

        for item in fields(self):
            value = getattr(self, item.name)
            if item.type in ("int", int):
                if isinstance(value, bool) or not isinstance(value, int):
                    fail(item.name, "must be an integer")
            elif item.type in ("float", float):
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    fail(item.name, "must be a number")
                if not math.isfinite(value):
                    fail(item.name, "must be finite")
        if self.max_order < 1:
            fail("max_order", "must be at least 1")
        if not 0.0 < self.forgetting_factor <= 1.0:
            fail("forgetting_factor", "must be in (0, 1]")
        if self.initial_covariance <= 0.0:
            fail("initial_covariance", "must be positive")
        if self.covariance_limit <= self.initial_covariance / self.forgetting_factor:
            fail("covariance_limit", "must exceed initial_covariance / forgetting_factor")
        if not 1 <= self.initial_order <= self.max_order:
            fail("initial_order", f"must be in 1..max_order ({self.max_order})")
        if self.order_window <= 2 * self.max_order + 1:
            fail("order_window", f"must exceed 2 * max_order + 1 = {2 * self.max_order + 1}")
        if not 0.0 < self.order_confidence < 1.0:
            fail("order_confidence", "must be in (0, 1)")
        if self.order_confirmations < 1:
            fail("order_confirmations", "must be at least 1")
        for name in ("variance_window_old", "variance_window_new"):
            if getattr(self, name) < 2:
                fail(name, "must be at least 2")
        if self.variance_threshold <= 1.0:
            fail("variance_threshold", "must exceed 1")
        if self.cusum_shift <= 0.0:
            fail("cusum_shift", "must be positive")
        if self.cusum_threshold <= 0.0:
            fail("cusum_threshold", "must be positive")
        if self.detector_warmup < 0:
            fail("detector_warmup", "must not be negative")
        if self.sample_time_s <= 0.0:
            fail("sample_time_s", "must be positive")


DEFAULT_SETTINGS = IdentifierSettings()
