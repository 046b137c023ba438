"""Residual diagnostics: whiteness, cross-correlation, spectrum peaks, correlations, mean and drift.

Every test is at a stated level (99 % by default, :data:`LEVEL`) and says what it found:

* **Whiteness**: the normalised autocorrelation ``rho(k) = sum r_t r_{t+k} / sum r_t^2``
  (mean removed) for lags 1..``max_lag``, its 99 % band ``+-z_{0.995} / sqrt(N)`` and the
  Ljung-Box statistic ``Q = N (N + 2) sum rho(k)^2 / (N - k)`` against chi-square with
  ``max_lag`` degrees of freedom; white when ``p > 1 - level``.
* **Cross-correlation with the input** ``rho_ru(k) = sum r_{t+k} u_t / (N s_r s_u)`` for
  ``k = -K..K`` (positive k: the residual follows the input, as dynamics do), with the same
  band (valid when the residual is white, whatever the input).
* **Spectrum**: Welch's estimate (Hann window, 50 % overlap); a *peak* is a local maximum
  (its frequency refined by a parabola through the log spectrum at the three bins)
  above its running median (over :data:`FLOOR_WIDTH_HZ`) by more than the chi-square
  quantile of the estimate at ``1 - (1 - level) / n_frequencies`` (Bonferroni over the
  frequencies), with the estimate's equivalent degrees of freedom ``1.89 n_segments``.
* **Correlations** of the residual with the sign of the velocity, the velocity, the
  position and the direction of motion: Pearson's r, significant when
  ``|r| > z_{0.995} * sqrt(sum_k w_k rho_r(k) rho_g(k)) / sqrt(N)`` (Bartlett's variance for
  two autocorrelated series; over lags |k| <= 400 with the triangular weights
  ``w_k = 1 - |k| / 401``, so that the sum is never negative).
* **Mean and drift**: the mean and the least-squares slope against time, with standard
  errors inflated by the residual's integrated autocorrelation time
  (:func:`effective_samples`).
"""

from dataclasses import dataclass, field

import numpy as np
import scipy.ndimage
import scipy.signal
import scipy.stats

__all__ = [
    "LEVEL",
    "FLOOR_WIDTH_HZ",
    "autocorrelation",
    "correlation_band",
    "ljung_box",
    "effective_samples",
    "cross_correlation",
    "spectrum",
    "spectral_peaks",
    "correlation_test",
    "mean_and_drift",
    "Diagnostics",
    "diagnose",
    "MIN_SAMPLES",
]

#: Confidence level of every test.
LEVEL = 0.99
#: Width of the running median that is the spectrum's floor [Hz].
FLOOR_WIDTH_HZ = 8.0
#: Lags of the whiteness test (0.125 s at 400 Hz).
MAX_LAG = 50
#: Lags of the cross-correlation with the input (0.25 s at 400 Hz).
MAX_CROSS_LAG = 100
#: Samples per Welch segment.
SEGMENT = 512
#: The fewest samples the diagnostics mean something on: one Welch segment, which also
#: holds the whiteness test's and the cross-correlation's lags several times over.
MIN_SAMPLES = SEGMENT


def autocorrelation(x, max_lag):
    """Normalised autocorrelation ``rho(0..max_lag)`` of ``x`` (mean removed, biased estimate)."""
    x = np.asarray(x, dtype=float) - np.mean(x)
    n = x.size
    size = 1 << int(np.ceil(np.log2(2 * n)))
    spec = np.fft.rfft(x, size)
    acov = np.fft.irfft(spec * np.conj(spec), size)[: max_lag + 1]
    return acov / acov[0] if acov[0] > 0 else np.zeros(max_lag + 1)


def correlation_band(n, level=LEVEL):
    """Half-width of the two-sided ``level`` band of a correlation of white noise: z / sqrt(n)."""
    return scipy.stats.norm.ppf(0.5 + 0.5 * level) / np.sqrt(n)


def ljung_box(x, max_lag):
    """Ljung-Box ``Q`` over lags 1..max_lag and its p-value (chi-square, max_lag dof)."""
    n = np.asarray(x).size
    rho = autocorrelation(x, max_lag)[1:]
    q = n * (n + 2) * np.sum(rho ** 2 / (n - np.arange(1, max_lag + 1)))
    return float(q), float(scipy.stats.chi2.sf(q, max_lag))


def effective_samples(x, max_lag=400):
    """``N / tau``, tau = 1 + 2 sum rho(k) over the initial positive lags (at least 1)."""
    x = np.asarray(x, dtype=float)
    rho = autocorrelation(x, min(max_lag, x.size - 1))[1:]
    negative = np.flatnonzero(rho <= 0)
    stop = negative[0] if negative.size else rho.size
    tau = max(1.0, 1.0 + 2.0 * float(np.sum(rho[:stop])))
    return x.size / tau


def cross_correlation(r, u, max_lag):
    """``rho_ru(k)`` for ``k = -max_lag..max_lag`` (see the module docstring).

    Returns
    -------
    lags : numpy.ndarray of int
    rho : numpy.ndarray
    """
    r = np.asarray(r, dtype=float) - np.mean(r)
    u = np.asarray(u, dtype=float) - np.mean(u)
    n = r.size
    scale = n * np.std(r) * np.std(u)
    lags = np.arange(-max_lag, max_lag + 1)
    if scale == 0:
        return lags, np.zeros(lags.size)
    full = scipy.signal.correlate(r, u, mode="full", method="fft")  # index n-1 is lag 0
    return lags, full[n - 1 + lags] / scale


def spectrum(x, fs, segment=SEGMENT):
    """Welch power spectral density (Hann, 50 % overlap) and the number of segments.

    Returns
    -------
    frequency : numpy.ndarray
        [Hz].
    psd : numpy.ndarray
        [unit^2/Hz].
    segments : int
    """
    x = np.asarray(x, dtype=float)
    segment = min(segment, x.size)
    f, p = scipy.signal.welch(x - np.mean(x), fs=fs, nperseg=segment, noverlap=segment // 2,
                              window="hann", detrend="constant")
    segments = max(1, (x.size - segment) // (segment // 2) + 1)
    return f, p, segments


def spectral_peaks(frequency, psd, segments, level=LEVEL, floor_width_hz=FLOOR_WIDTH_HZ,
                   min_frequency_hz=0.5):
    """Significant peaks of a Welch spectrum (see the module docstring).

    Returns
    -------
    list of dict
        ``frequency_hz``, ``power`` (PSD at the peak), ``floor`` (running median),
        ``ratio_db``, strongest first.
    """
    df = frequency[1] - frequency[0]
    width = max(3, int(round(floor_width_hz / df)) | 1)
    floor = scipy.ndimage.median_filter(psd, size=width, mode="nearest")
    dof = max(2.0, 1.89 * segments)
    usable = frequency >= min_frequency_hz
    count = int(np.count_nonzero(usable))
    # PSD / true ~ chi2(dof)/dof; the running median estimates true * median(chi2(dof))/dof.
    threshold = scipy.stats.chi2.ppf(1.0 - (1.0 - level) / max(count, 1), dof) / \
        scipy.stats.chi2.ppf(0.5, dof)
    index, _ = scipy.signal.find_peaks(psd)
    peaks = []
    for i in index:
        if not usable[i] or floor[i] <= 0 or psd[i] <= threshold * floor[i]:
            continue
        f_peak = float(frequency[i])
        if 0 < i < psd.size - 1 and min(psd[i - 1], psd[i + 1]) > 0:
            # parabolic interpolation of the log spectrum around the maximum
            lo, mid, hi = np.log(psd[i - 1]), np.log(psd[i]), np.log(psd[i + 1])
            curvature = lo - 2.0 * mid + hi
            if curvature < 0:
                f_peak += 0.5 * (lo - hi) / curvature * df
        peaks.append({"frequency_hz": float(f_peak), "power": float(psd[i]),
                      "floor": float(floor[i]), "ratio_db": float(10 * np.log10(psd[i] / floor[i]))})
    return sorted(peaks, key=lambda p: -p["power"])


def correlation_test(r, g, level=LEVEL, max_lag=400):
    """Pearson correlation of ``r`` and ``g`` and its ``level`` significance bound.

    Returns
    -------
    dict
        ``r`` (correlation), ``bound`` and ``significant``; ``r`` is 0 when either is constant.
    """
    r = np.asarray(r, dtype=float)
    g = np.asarray(g, dtype=float)
    if np.std(r) == 0 or np.std(g) == 0:
        return {"r": 0.0, "bound": float("inf"), "significant": False}
    rho = float(np.corrcoef(r, g)[0, 1])
    lags = min(max_lag, r.size - 1)
    # Bartlett's sum of rho_r(k) rho_g(k) over the lags, with the triangular (Bartlett) lag
    # window: cut off at the last lag instead, it can be negative (the biased
    # autocorrelations of a mean-removed series sum to 0 over all lags; a slow regressor,
    # the position, has rho_g near 1 over every lag kept, so the sum was the residual's
    # partial sum), and the bound fell to its 1e-12 floor (2e-8): every correlation
    # "significant". The windowed sum is the product spectrum seen through a Fejer kernel,
    # never negative.
    weights = 1.0 - np.arange(1, lags + 1) / (lags + 1.0)
    bartlett = 1.0 + 2.0 * float(np.sum(weights * autocorrelation(r, lags)[1:]
                                        * autocorrelation(g, lags)[1:]))
    bound = float(scipy.stats.norm.ppf(0.5 + 0.5 * level) * np.sqrt(max(bartlett, 1e-12) / r.size))
    return {"r": rho, "bound": bound, "significant": bool(abs(rho) > bound)}


def mean_and_drift(t, r, level=LEVEL):
    """Mean and linear drift of ``r`` with standard errors (autocorrelation-corrected).

    Returns
    -------
    dict
        ``mean``, ``mean_se``, ``drift`` [unit/s], ``drift_se``, ``mean_significant``,
        ``drift_significant``.
    """
    t = np.asarray(t, dtype=float)
    r = np.asarray(r, dtype=float)
    n = r.size
    slope, intercept = np.polyfit(t, r, 1)
    detrended = r - (slope * t + intercept)
    inflation = n / effective_samples(detrended)
    sigma2 = float(np.var(detrended)) * inflation
    mean_se = float(np.sqrt(np.var(r) * n / effective_samples(r) / n))
    drift_se = float(np.sqrt(sigma2 / np.sum((t - t.mean()) ** 2)))
    z = scipy.stats.norm.ppf(0.5 + 0.5 * level)
    mean = float(np.mean(r))
    return {"mean": mean, "mean_se": mean_se, "drift": float(slope), "drift_se": drift_se,
            "mean_significant": bool(abs(mean) > z * mean_se),
            "drift_significant": bool(abs(slope) > z * drift_se)}


@dataclass
class Diagnostics:
    """Every diagnostic of one residual (see the module docstring)."""

    rms: float
    whiteness: dict
    autocorrelation: np.ndarray = field(repr=False)
    cross_lags: np.ndarray = field(repr=False)
    cross_correlation: np.ndarray = field(repr=False)
    cross_peak: dict = field(default_factory=dict)
    frequency: np.ndarray = field(default=None, repr=False)
    psd: np.ndarray = field(default=None, repr=False)
    peaks: list = field(default_factory=list)
    correlations: dict = field(default_factory=dict)
    mean_drift: dict = field(default_factory=dict)

    def to_dict(self):
        """JSON-able summary (no arrays)."""
        return {"rms": self.rms, "whiteness": self.whiteness, "cross_peak": self.cross_peak,
                "peaks": self.peaks, "correlations": self.correlations,
                "mean_drift": self.mean_drift}


def diagnose(t, residual, command, velocity, position, fs, direction_threshold=1e-3,
             level=LEVEL):
    """All diagnostics of a residual.

    Parameters
    ----------
    t : array_like
        [s].
    residual : array_like
        Measured minus simulated [V].
    command : array_like
        The input [V].
    velocity, position : array_like
        Carriage velocity [m/s] and position [m] (simulated when not measured).
    fs : float
        Sample rate [Hz].
    direction_threshold : float
        [m/s]: |v| below it counts as rest for the sign of velocity.
    level : float

    Returns
    -------
    Diagnostics
    """
    from cmmvib.calibrate.effects import travel_direction

    r = np.asarray(residual, dtype=float)
    n = r.size
    band = correlation_band(n, level)
    rho = autocorrelation(r, MAX_LAG)
    q, p = ljung_box(r, MAX_LAG)
    outside = int(np.count_nonzero(np.abs(rho[1:]) > band))
    whiteness = {"lags": MAX_LAG, "band": float(band), "outside": outside,
                 "ljung_box_q": q, "p_value": p, "white": bool(p > 1.0 - level)}
    lags, xc = cross_correlation(r, command, MAX_CROSS_LAG)
    k = int(np.argmax(np.abs(xc)))
    cross_peak = {"lag_samples": int(lags[k]), "lag_s": float(lags[k] / fs), "rho": float(xc[k]),
                  "band": float(band), "significant": bool(abs(xc[k]) > band)}
    f, psd, segments = spectrum(r, fs)
    peaks = spectral_peaks(f, psd, segments, level)
    v = np.asarray(velocity, dtype=float)
    sign_v = np.where(v > direction_threshold, 1.0, np.where(v < -direction_threshold, -1.0, 0.0))
    regressors = {"sign_velocity": sign_v, "velocity": v, "position": np.asarray(position, float),
                  "direction": travel_direction(v, direction_threshold)}
    correlations = {name: correlation_test(r, g, level) for name, g in regressors.items()}
    mean_drift = mean_and_drift(t, r, level)
    return Diagnostics(float(np.sqrt(np.mean(r ** 2))), whiteness, rho, lags, xc, cross_peak,
                       f, psd, peaks, correlations, mean_drift)
