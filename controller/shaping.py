"""Input shapers of the reference: the ZV and ZVD baselines.

An input shaper convolves the reference with a few impulses tuned at one mode
(natural frequency ``f_n`` [Hz], damping ratio ``zeta``) so that the residual
vibration of that mode is zero (ZV) or zero with zero derivative with respect
to the frequency (ZVD, more robust to a mistuned mode). With
``K = exp(-zeta pi / sqrt(1 - zeta^2))`` and the damped half period
``T_d/2 = pi / (w_n sqrt(1 - zeta^2))``:

* ZV: amplitudes ``[1, K] / (1 + K)`` at ``[0, T_d/2]``;
* ZVD: amplitudes ``[1, 2K, K^2] / (1 + K)^2`` at ``[0, T_d/2, T_d]``.

:class:`ShaperFilter` applies a shaper sample by sample; an impulse time that
falls between samples is split linearly over the two neighbouring samples, so
the shaped reference keeps its exact mean delay.
"""

import dataclasses
import math

import numpy as np

__all__ = ["InputShaper", "zv_shaper", "zvd_shaper", "residual_vibration", "ShaperFilter"]


@dataclasses.dataclass(frozen=True)
class InputShaper:
    """A sequence of impulses.

    Attributes
    ----------
    name : str
        ``"zv"`` or ``"zvd"``.
    times_s : ndarray
        Impulse times [s], the first 0.
    amplitudes : ndarray
        Impulse amplitudes, summing to 1.
    frequency_hz : float
        Natural frequency the shaper is tuned at [Hz].
    damping_ratio : float
        Damping ratio it is tuned at.
    """

    name: str
    times_s: np.ndarray
    amplitudes: np.ndarray
    frequency_hz: float
    damping_ratio: float

    @property
    def duration_s(self):
        """Time of the last impulse: the delay the shaper adds to a move [s]."""
        return float(self.times_s[-1])


def _check_mode(frequency_hz, damping_ratio):
    if not (math.isfinite(frequency_hz) and frequency_hz > 0):
        raise ValueError(f"input shaper: 'frequency_hz' must be positive, got {frequency_hz!r}")
    if not (0.0 <= damping_ratio < 1.0):
        raise ValueError(f"input shaper: 'damping_ratio' must be in [0, 1), got {damping_ratio!r}")
    root = math.sqrt(1.0 - damping_ratio ** 2)
    ratio = math.exp(-damping_ratio * math.pi / root)
    half_period = 0.5 / (frequency_hz * root)
    return ratio, half_period


def zv_shaper(frequency_hz, damping_ratio):
    """Zero-vibration shaper tuned at one mode.

    Parameters
    ----------
    frequency_hz : float
        Undamped natural frequency [Hz].
    damping_ratio : float
        Damping ratio zeta in [0, 1).

    Returns
    -------
    InputShaper

    Raises
    ------
    ValueError
        For a non-positive frequency or a damping ratio outside [0, 1).
    """
    ratio, half_period = _check_mode(frequency_hz, damping_ratio)
    amplitudes = np.array([1.0, ratio]) / (1.0 + ratio)
    return InputShaper("zv", np.array([0.0, half_period]), amplitudes,
                       float(frequency_hz), float(damping_ratio))


def zvd_shaper(frequency_hz, damping_ratio):
    """Zero-vibration-and-derivative shaper tuned at one mode (see :func:`zv_shaper`)."""
    ratio, half_period = _check_mode(frequency_hz, damping_ratio)
    amplitudes = np.array([1.0, 2.0 * ratio, ratio ** 2]) / (1.0 + ratio) ** 2
    return InputShaper("zvd", np.array([0.0, half_period, 2.0 * half_period]), amplitudes,
                       float(frequency_hz), float(damping_ratio))


def residual_vibration(shaper, frequency_hz, damping_ratio):
    """Residual vibration ratio of a shaper on a mode (1: unshaped step).

    ``V = exp(-zeta w_n t_N) |sum_i A_i exp(zeta w_n t_i) exp(j w_d t_i)|``, the
    standard percentage-vibration formula of Singer and Seering.

    Parameters
    ----------
    shaper : InputShaper
    frequency_hz, damping_ratio : float
        The mode the shaper is applied to (it may differ from the tuning).

    Returns
    -------
    float
    """
    wn = 2.0 * math.pi * frequency_hz
    wd = wn * math.sqrt(1.0 - damping_ratio ** 2)
    t = shaper.times_s
    total = np.sum(shaper.amplitudes * np.exp(damping_ratio * wn * t) * np.exp(1j * wd * t))
    return float(math.exp(-damping_ratio * wn * t[-1]) * abs(total))


class ShaperFilter:
    """Apply an :class:`InputShaper` to a sampled reference, one sample at a time.

    Parameters
    ----------
    shaper : InputShaper
    sample_time_s : float
        Sampling interval [s].
    """

    def __init__(self, shaper, sample_time_s):
        if not sample_time_s > 0:
            raise ValueError(f"ShaperFilter: 'sample_time_s' must be positive, got {sample_time_s!r}")
        self.shaper = shaper
        self.sample_time_s = float(sample_time_s)
        delays = shaper.times_s / self.sample_time_s
        length = int(math.floor(delays[-1])) + 2
        taps = np.zeros(length)
        for delay, amplitude in zip(delays, shaper.amplitudes):
            whole = int(math.floor(delay))
            fraction = delay - whole
            taps[whole] += amplitude * (1.0 - fraction)
            if fraction > 0.0:
                taps[whole + 1] += amplitude * fraction
        self.taps = taps
        self._history = np.zeros(length)
        self._position = 0

    def step(self, reference):
        """Shaped value for the newest reference sample.

        Parameters
        ----------
        reference : float

        Returns
        -------
        float
        """
        length = self.taps.size
        self._position = (self._position - 1) % length
        self._history[self._position] = reference
        ordered = np.roll(self._history, -self._position)
        return float(self.taps @ ordered)

    def reset(self):
        """Forget past reference samples."""
        self._history[:] = 0.0
        self._position = 0
