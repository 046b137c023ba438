"""The calibration loop: replay, diagnose, rank the candidates, fit, add, re-simulate, stop.

One round:

1. replay the measured command through the current model (the scenario's servo and plant
   plus the effects found so far) and take the residual ``r = y - y_sim``;
2. fit every remaining candidate to ``r`` (:mod:`cmmvib.calibrate.candidates`) and rank
   them by the residual sum of squares they leave (the variance they explain);
3. take the best, re-simulate with it added, and keep it when the **stopping rule** says the
   improvement is significant; otherwise try the next one; stop when none passes.

Stopping rule (each round, ``m`` candidates compared): an effect with ``p`` fitted
parameters that lowers the re-simulated RSS from ``RSS0`` to ``RSS1`` is kept when

    F = ((RSS0 - RSS1) / p) / (RSS1 / (N_eff - k))  >  F_{1 - 0.01/m}(p, N_eff - k)

(an F-test at 99 % with a Bonferroni correction for the ``m`` candidates; ``k`` the
number of fitted parameters of all kept effects; ``N_eff = N / tau`` the residual's
effective number of samples, so that a coloured residual does not count as N independent
samples), **and** it explains at least :data:`MIN_IMPROVEMENT` of ``RSS0`` (a practical
floor, so that a large data set cannot make a negligible effect "significant"). A missing
mode must also pass :func:`~cmmvib.calibrate.candidates.mode_is_event_locked`. What is left
is reported by :func:`unexplained` from the final residual's diagnostics.
"""

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import scipy.signal
import scipy.stats

from cmmvib.calibrate.candidates import (CANDIDATES, MAX_DELAY_S, REFITTABLE, FitContext,
                                         NotFitted, fit_candidate, mode_is_event_locked,
                                         standard_errors)
from cmmvib.calibrate.diagnostics import LEVEL, diagnose, effective_samples
from cmmvib.calibrate.effects import EFFECT_TYPES, plant_force_input
from cmmvib.calibrate.program import check_command, lead_in
from cmmvib.calibrate.replay import replay
from cmmvib.cosim.errors import DataError
from cmmvib.cosim.metrics import compute_metrics

__all__ = ["MIN_IMPROVEMENT", "MAX_EFFECTS", "INVERTED_GAIN", "SIGN_CORNER_HZ", "SIGN_EDGE_TAPER_S",
           "LAG_SEARCH_S", "SIGN_AMBIGUITY", "SIGN_REPEAT",
           "Step", "RoundEntry", "CalibrationResult", "SignCheck", "fit_percent", "f_test",
           "check_accelerometer", "sign_warnings", "lag_warnings", "calibrate", "unexplained", "caveats"]

#: Smallest share of the residual sum of squares an effect must explain to be kept.
MIN_IMPROVEMENT = 0.01
#: At most this many effects are added.
MAX_EFFECTS = 5
#: A measured accelerometer whose gain on the model's output below SIGN_CORNER_HZ (about their rest
#: levels) is below this moves against the model: a sign is inverted (refused).
INVERTED_GAIN = -0.5
#: The gain is taken below this [Hz]: where the accelerometer is the carriage's rigid-body
#: acceleration, below the arm's modes (15 Hz and up).
SIGN_CORNER_HZ = 3.0
#: A recording that starts within the program, after a lead-in that moved, has both
#: signals tapered from 0 over this [s] at its start before they are low-passed below
#: SIGN_CORNER_HZ (a raised cosine; more than the arm's ringing period, so that it passes
#: none of it below the corner). Not at the end: a short record whose step is near its end
#: (1.28 s from rest, the start 0.28 s before the end, behind 100 ms) lost its pulse to it.
SIGN_EDGE_TAPER_S = 0.25
#: The sign check's gain is taken at the lag within +-LAG_SEARCH_S [s] where the two
#: low-passed signals correlate most in magnitude: twice the delay candidate's range, so
#: that a delay beyond that range is seen (and warned of, :func:`lag_warnings`) rather than
#: turning the sign.
LAG_SEARCH_S = 2 * MAX_DELAY_S
#: The sign check is undecided when the accelerometer correlates with the other sign, at
#: another lag, this share of the best one or more, and the model's output correlates with
#: itself, within twice the lags, at minus SIGN_REPEAT or below (the program repeats with
#: the other sign: short moves to and fro): the data's share is 0.05-0.34 for the tests'
#: program (2 s moves) with delays of 0-150 ms, whole or cut, up to 0.69 for a record of
#: 1.28-1.6 s with its step near its end (the model's -0.47 at most); 0.74-0.99 for moves
#: of 0.15-0.2 s with dwells of 0.1-0.15 s to and fro, cut (the model's -0.59 to -0.97).
SIGN_AMBIGUITY = 0.7
SIGN_REPEAT = 0.5


def fit_percent(measured, simulated):
    """NRMSE fit [%]: ``100 (1 - |y - y_sim| / |y - mean(y)|)`` (System Identification Toolbox)."""
    y = np.asarray(measured, dtype=float)
    denominator = np.linalg.norm(y - y.mean())
    if denominator == 0:
        return float("nan")
    return float(100.0 * (1.0 - np.linalg.norm(y - np.asarray(simulated)) / denominator))


def f_test(rss0, rss1, added, total, n_eff, alpha):
    """The stopping rule's F-test (see the module docstring).

    Returns
    -------
    dict
        ``f``, ``critical``, ``dof`` and ``significant``.
    """
    dof = max(n_eff - total, 1.0)
    if rss1 <= 0:
        return {"f": float("inf"), "critical": 0.0, "dof": dof, "significant": rss0 > 0}
    f = ((rss0 - rss1) / added) / (rss1 / dof)
    critical = float(scipy.stats.f.ppf(1.0 - alpha, added, dof))
    return {"f": float(f), "critical": critical, "dof": float(dof), "significant": bool(f > critical)}


@dataclass
class Step:
    """The model after a number of effects: its replay, residual and figures of merit."""

    effects: list
    simulated: np.ndarray = field(repr=False)
    residual: np.ndarray = field(repr=False)
    velocity: np.ndarray = field(repr=False)
    position: np.ndarray = field(repr=False)
    diagnostics: object = field(repr=False)
    fit_percent: float = 0.0
    rms: float = 0.0
    j_events: list = field(default_factory=list)
    lead_simulated: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)

    def summary(self):
        """JSON-able figures of merit."""
        return {"effects": [name for name, _ in self.effects], "fit_percent": self.fit_percent,
                "rms_residual": self.rms, "white": bool(self.diagnostics.whiteness["white"]),
                "ljung_box_p": self.diagnostics.whiteness["p_value"], "j_events": self.j_events}


@dataclass
class RoundEntry:
    """One candidate in one round: its fit, what it explains and the test verdict."""

    round: int
    name: str
    parameters: dict
    standard_errors: dict
    explained_percent: float
    resimulated: bool = False
    test: dict = field(default_factory=dict)
    accepted: bool = False
    note: str = ""


@dataclass
class FoundEffect:
    """An effect kept by the loop.

    ``replaces`` is the parameters of the scenario's effect of that name when this one
    refits it (:data:`~cmmvib.calibrate.candidates.REFITTABLE`; the calibrated scenario
    then has this one in its place); ``notes`` what the reader must know about the value.
    """

    name: str
    parameters: dict
    standard_errors: dict
    fit_percent_before: float
    fit_percent_after: float
    test: dict
    replaces: dict = None
    notes: list = field(default_factory=list)


@dataclass
class CalibrationResult:
    """Everything the loop found (see :func:`calibrate`)."""

    scenario: object
    data: object
    steps: list
    effects: list
    rounds: list
    unexplained: list
    prior_effects: list
    warnings: list = field(default_factory=list)
    command_check: object = None

    @property
    def fit_percent_before(self):
        return self.steps[0].fit_percent

    @property
    def fit_percent_after(self):
        return self.steps[-1].fit_percent


def _j_events(scenario, t, measured, simulated, events):
    if not events:
        return []
    spec = scenario.metrics
    use_baseline = spec.baseline == "initial_rest"
    m = compute_metrics(t, measured, events, samples=spec.samples, use_baseline=use_baseline)
    s = compute_metrics(t, simulated, events, samples=spec.samples, use_baseline=use_baseline)
    out = []
    for em, es in zip(m.events, s.events):
        error = 100.0 * (es.j - em.j) / em.j if em.j else float("nan")
        out.append({"label": em.label, "time_s": em.time_s, "j_measured": em.j, "j_simulated": es.j,
                    "j_error_percent": error})
    return out


def _sample_step_s(data):
    """The data's sample step [s] (1 for a record of one sample)."""
    return float(data.time_s[1] - data.time_s[0]) if data.time_s.size > 1 else 1.0


def _low_frequency(signal, before, step_s, taper_start=False):
    """``signal`` less its rest level (its mean before the command first moves, else its
    mean), tapered from 0 over :data:`SIGN_EDGE_TAPER_S` at its start when
    ``taper_start`` (raised cosine), low-passed below :data:`SIGN_CORNER_HZ` without phase
    (second-order Butterworth, forward and backward), less its least-squares line (an
    offset and a drift); None for a record too short."""
    v = np.asarray(signal, dtype=float)
    rest = v[:before]
    v = v - (float(np.mean(rest)) if rest.size else float(np.mean(v)))
    # tapered: a recording cut within the program starts in the arm's ringing or the
    # servo's transient, whose value at the first sample the filter holds as a level for
    # ~0.2 s, more than the rigid-body acceleration of a stop; in a model that lacks a
    # command delay it is at another phase: cut at 6 s (in the -X move), a right sensor
    # behind 100 ms gave -0.51 and was refused, inverted ones behind 50 and 150 ms passed
    m = int(round(SIGN_EDGE_TAPER_S / step_s))
    if taper_start and 0 < m and 2 * m < v.size:
        v[:m] *= 0.5 - 0.5 * np.cos(np.pi * np.arange(m) / m)
    sos = scipy.signal.butter(2, SIGN_CORNER_HZ, fs=1.0 / step_s, output="sos")
    try:
        v = scipy.signal.sosfiltfilt(sos, v)
    except ValueError:  # (shorter than the filter's padding)
        return None
    # less an offset and a linear trend: a sensor's drift is a candidate effect, and left
    # in it projects on the rigid-body acceleration of a program not symmetric in time (a
    # recording that ends early: 0.05 V/s turned a right sensor's gain to -0.49)
    return scipy.signal.detrend(v, type="linear")


def _gain_at_best_lag(x, y, max_lag):
    """The least-squares slope of ``y`` on ``x`` at the lag ``k`` (``y[n]`` against
    ``x[n - k]``, ``|k| <= max_lag`` samples, over the samples the two overlap) where they
    correlate most in magnitude; ``(gain, k, r, r_other, k_other)``, with ``r`` that
    correlation's magnitude and ``r_other`` the largest with the other sign, at
    ``k_other``; ``(nan, 0, 0, 0, 0)`` when ``x`` is zero.

    The correlation of a signal with itself is largest at lag 0 (Cauchy-Schwarz), so for
    ``y = c x(n - d)`` the magnitude peaks at ``k = d`` with the sign of ``c``: a delay
    does not turn the sign, and an inverted signal peaks with the other sign. A program
    that repeats within the lags (short moves to and fro) also correlates with the other
    sign at half its period: ``r_other`` says how nearly."""
    n = x.size
    max_lag = min(int(max_lag), n // 2)
    best = {1.0: (0.0, float("nan"), 0), -1.0: (0.0, float("nan"), 0)}  # by the sign
    for k in range(-max_lag, max_lag + 1):
        xs, ys = (x[:n - k], y[k:]) if k >= 0 else (x[-k:], y[:n + k])
        xx, yy = float(np.dot(xs, xs)), float(np.dot(ys, ys))
        if xx == 0.0:
            continue
        xy = float(np.dot(xs, ys))
        r = abs(xy) / np.sqrt(xx * yy) if yy > 0.0 else 0.0
        sign = 1.0 if xy >= 0.0 else -1.0
        if r > best[sign][0] or not np.isfinite(best[sign][1]):
            best[sign] = (r, xy / xx, k)
    won = 1.0 if best[1.0][0] >= best[-1.0][0] else -1.0
    (r, gain, k), (r_other, _, k_other) = best[won], best[-won]
    if not np.isfinite(best[-won][1]):
        r_other, k_other = 0.0, 0
    return gain, k, r, r_other, k_other


class SignCheck(NamedTuple):
    """What :func:`check_accelerometer` measured."""

    #: The accelerometer's gain on the model's output below SIGN_CORNER_HZ, at ``lag_s``.
    gain: float
    #: The lag [s] of the accelerometer behind the model's output where they correlate
    #: most below SIGN_CORNER_HZ: the command delay the model lacks (negative: it leads).
    lag_s: float
    #: The largest correlation with the other sign, over that at ``lag_s`` (0-1); from
    #: :data:`SIGN_AMBIGUITY` on, the sign cannot be told (not refused: :func:`sign_warnings`).
    other_ratio: float = 0.0
    #: Where that other correlation is [s].
    other_lag_s: float = 0.0
    #: The least correlation of the model's output with itself within twice the lags (-1
    #: to 1; near -1 when the program repeats with the other sign).
    model_repeat: float = 0.0

    @property
    def ambiguous(self):
        return self.other_ratio >= SIGN_AMBIGUITY and self.model_repeat <= -SIGN_REPEAT


def check_accelerometer(data, simulated, command_follows_program=True, starts_moving=False):
    """Refuse a measured accelerometer that moves against the model's output, or is in mV.

    The gain ``c`` is the least-squares slope of the accelerometer on the model's output,
    each less its least-squares line, tapered at the start of a recording that starts
    within the program (:data:`SIGN_EDGE_TAPER_S`) and low-passed below :data:`SIGN_CORNER_HZ` (zero phase): the
    carriage's rigid-body acceleration, which a mode error does not turn round. It is taken
    at the lag within :data:`LAG_SEARCH_S` where the two correlate most in magnitude, so
    that a command delay does not turn it either (at lag 0 it fell from 0.85 behind 50 ms to
    0.52 behind 100 ms and -0.01 behind 200 ms, and an inverted sensor behind 150 ms gave
    -0.2 and was accepted). It is about 1 for a model that is roughly right, whatever it
    lacks (0.96-1.0 with the model's 15 Hz mode between 13 and 17 Hz in the truth and a
    command delay of 0-200 ms); about -1 when the accelerometer's sign or the command's is
    inverted, which no effect can explain (the sensor-gain candidate keeps the sign); 1000
    (within a factor of 2) when it is logged in mV (it came out as a sensor gain error of
    +99 900 %). On the whole band the sign was ambiguous: a real 30 ms command delay, about
    half a period of the response, gave -0.64, and a mode 0.5-1 Hz off made a right and an
    inverted sensor look alike.

    Parameters
    ----------
    data : MeasuredData
    simulated : numpy.ndarray
        The first replay's accelerometer [V].
    command_follows_program : bool, optional
        Whether the command's steps are the scenario's (said in the message: then the
        accelerometer's sign is the likelier culprit).
    starts_moving : bool, optional
        Whether the data start within the program after a lead-in that moved (the replay's
        ``lead_in``): then in the ringing or a move, and the start is tapered.

    Returns
    -------
    SignCheck
        ``c`` and the lag (NaN and 0 when the model's output does not move).

    Raises
    ------
    DataError
        ``c`` < :data:`INVERTED_GAIN`, or ``c`` is 1000 or 1/1000 within a factor of 2, naming the
        accelerometer column.
    """
    moving = np.flatnonzero(data.command != data.command[0])
    before = moving[0] if moving.size else simulated.size
    step_s = _sample_step_s(data)
    # below SIGN_CORNER_HZ, where the accelerometer is the carriage's rigid-body
    # acceleration, a model's mode error is filtered out; at the best lag, a delay does not
    # matter; so the sign is that of the correlation there (over all delays and mode errors
    # the whole band's sign is not: a half-period delay, or a mode 0.5-1 Hz off, makes the
    # right sign correlate negatively)
    x = _low_frequency(simulated, before, step_s, starts_moving)
    y = _low_frequency(np.asarray(data.accel, dtype=float), before, step_s, starts_moving)
    if x is None or not np.any(x):
        return SignCheck(float("nan"), 0.0)
    gain, lag, r, r_other, lag_other = _gain_at_best_lag(x, y, round(LAG_SEARCH_S / step_s))
    if not np.isfinite(gain):
        return SignCheck(float("nan"), 0.0)
    n, xx = x.size, float(np.dot(x, x))
    repeat = min((float(np.dot(x[:n - k], x[k:])) / xx
                  for k in range(1, min(2 * round(LAG_SEARCH_S / step_s), n - 1) + 1)), default=0.0)
    check = SignCheck(gain, lag * step_s, r_other / r if r > 0.0 else 0.0, lag_other * step_s, repeat)
    at = f" (at a lag of {lag * step_s * 1e3:+.4g} ms, where they correlate most)"
    # a program that repeats within the lags searched correlates nearly as well with the
    # other sign half its period away: a sign flip is that shift (short moves to and fro,
    # 0.15 s with 0.15 s dwells, cut at both ends: a right sensor behind 100 ms correlated
    # best at -200 ms with the other sign, gain -0.96, and was refused): the sign is not told
    if gain < INVERTED_GAIN and not check.ambiguous:
        accel, command = data.columns.get("accel"), data.columns.get("command")
        raise DataError(
            f"the measured accelerometer moves opposite to the model's: its gain on the "
            f"model's output below {SIGN_CORNER_HZ:g} Hz (the carriage's rigid-body "
            f"acceleration) is {gain:.2f}{at} (about -1: the same signal with the other sign)"
            + (", while the command's steps are the scenario's motion program's" if
               command_follows_program else "")
            + "; the sensor's sign or the command's is inverted (the accelerometer mounted "
            f"or wired the other way, or "
            f"the command logged with the other sign). Negate the column '{accel}' (or "
            f"'{command}', whichever is wrong) and calibrate again; no effect can explain this",
            file=data.source, column=accel)
    # (within a factor of 2: no accelerometer's sensitivity is off by 500 times)
    for factor, what in ((1000.0, "logged in mV? It must be in V, as the model's"),
                         (0.001, "logged in kV, or the plant's sensitivity in mV?")):
        if 0.5 <= abs(gain) / factor <= 2.0:
            raise DataError(
                f"the measured accelerometer is {gain:.4g} times the model's output (its best "
                f"gain on it below {SIGN_CORNER_HZ:g} Hz{at}): {what}. A calibration cannot "
                "tell this from a sensitivity error (it came out as a sensor gain error of +99 900 %): convert the column",
                file=data.source, column=data.columns.get("accel"))
    return check


def sign_warnings(check):
    """The warning for a :class:`SignCheck` that cannot tell the sign
    (:attr:`SignCheck.ambiguous`), else none."""
    if not check.ambiguous:
        return []
    return [f"the accelerometer's sign cannot be told from the model's: below "
            f"{SIGN_CORNER_HZ:g} Hz it correlates with the model's output at a lag of "
            f"{check.lag_s * 1e3:+.4g} ms (gain {check.gain:.2f}) and nearly as well "
            f"({100 * check.other_ratio:.0f} %) with the other sign at "
            f"{check.other_lag_s * 1e3:+.4g} ms: the program repeats within the "
            f"{LAG_SEARCH_S * 1e3:g} ms searched, where a sign flip is a shift of half its "
            "period. The data is not refused as inverted; check the sensor's and the command's "
            "signs (a record with a longer move, or from rest to rest, tells them), and the "
            "lag (the command delay the model lacks) may be either"]


def lag_warnings(lag_s, step_s, prior_delay_s=0.0):
    """Warnings about the lag :func:`check_accelerometer` found, that the delay candidate
    cannot fit: its total with the scenario's own ``command_delay`` (``prior_delay_s``)
    beyond :data:`~cmmvib.calibrate.candidates.MAX_DELAY_S` (the candidate then fits an
    alias, one period of the ringing shorter: a true 210 ms came out as 144 ms), or below
    -2 samples (the accelerometer leads the command: a logging lag; negative delays are
    not searched). The lag's own error is within a sample (13-17 Hz modes, 0-200 ms)."""
    total = prior_delay_s + lag_s
    ms = f"{lag_s * 1e3:.4g} ms"
    if total > MAX_DELAY_S + step_s:
        return [f"below {SIGN_CORNER_HZ:g} Hz the measured accelerometer lags the model's output "
                f"by {ms}" + (f" (the scenario's command delay of {prior_delay_s * 1e3:.4g} ms "
                              "included)" if prior_delay_s else "")
                + f": a command delay beyond the {MAX_DELAY_S * 1e3:g} ms searched "
                "(MAX_DELAY_S), which the delay candidate fits as a shorter one, a period of "
                "the ringing off, or other effects stand in for; check the logger's and the "
                "machine's delays, and put that delay in the scenario's effects "
                "(command_delay) before calibrating"]
    if total <= -2.0 * step_s:
        return [f"below {SIGN_CORNER_HZ:g} Hz the measured accelerometer leads the model's output "
                f"by {-lag_s * 1e3:.4g} ms: the machine would answer before it is commanded. The "
                "command is likely logged later than the accelerometer (negative delays are not "
                "searched, and the effects fitted stand in for the lag): align the columns "
                f"(the command {-total * 1e3:.4g} ms earlier) and calibrate again"]
    return []


def _refit_note(name, parameters):
    kind = EFFECT_TYPES[name]
    was = ", ".join(f"{key} = {parameters[key]:.4g} {kind.units[key]}" for key in kind.fitted)
    return f"refits the scenario's {name} (was {was})"


def _step(scenario, data, effects, sim, velocity_threshold, events):
    residual = data.accel - sim.accel
    position = data.position if data.position is not None else sim.position
    diagnostics = diagnose(data.time_s, residual, data.command, sim.velocity, position,
                           1.0 / (scenario.controller_step_ns * 1e-9), velocity_threshold)
    return Step(list(effects), sim.accel, residual, sim.velocity, position, diagnostics,
                fit_percent(data.accel, sim.accel), float(np.sqrt(np.mean(residual ** 2))),
                _j_events(scenario, data.time_s, data.accel, sim.accel, events), sim.lead_accel)


def calibrate(scenario, data, candidates=CANDIDATES, level=LEVEL, max_effects=MAX_EFFECTS,
              min_improvement=MIN_IMPROVEMENT, progress=None):
    """Run the calibration loop.

    Parameters
    ----------
    scenario : Scenario
        The model to check (its ``effects`` are part of it).
    data : MeasuredData
        At the scenario's controller step.
    candidates : sequence of str, optional
        Effect names to try (default: all, :data:`~cmmvib.calibrate.candidates.CANDIDATES`).
    level : float, optional
        Confidence level of the stopping rule and the diagnostics.
    max_effects : int, optional
    min_improvement : float, optional
        See :data:`MIN_IMPROVEMENT`.
    progress : callable, optional
        ``progress(message)``.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    DataError
        Before any fit: the measured command is not the scenario's motion program's (its
        steps of the opposite sign, or a clear factor off:
        :func:`~cmmvib.calibrate.program.check_command`), or the accelerometer moves
        against the model's (:func:`check_accelerometer`).
    """
    say = progress or (lambda message: None)
    threshold = float(scenario.plant.parameters.get("direction_threshold", 1e-3))
    command_check = check_command(scenario, data)  # (a data problem is not an effect)
    for warning in command_check.warnings:
        say(f"warning: {warning}")
    events = command_check.events
    prior = [(e.name, dict(e.parameters)) for e in getattr(scenario, "effects", [])]
    effects = list(prior)
    # the arm extension as the data's moves had it: the program at the data's times; a
    # recording that starts within the program is replayed after the program's command
    # from its start, at the size of the data's steps (accepted within SCALE_TOLERANCE: at
    # the program's own, a run at 0.9 times it cut in the +X move started with a 0.2 V
    # step the data does not hold, and 8 N of friction came out as 5.5 N)
    shift = command_check.shift_s if command_check.matched and command_check.shift_s else 0.0
    lead = (command_check.scale * lead_in(scenario.motion, -shift, scenario.controller_step_ns * 1e-9)
            if shift < 0.0 else np.zeros(0))
    sim = replay(scenario, data.command, effects, program_shift_s=shift, lead_in=lead)
    sign = check_accelerometer(data, sim.accel, command_check.matched, bool(np.any(lead)))
    step_s = _sample_step_s(data)
    prior_delay_s = sum(p.get("delay", 0.0) for n, p in prior if n == "command_delay")
    data_warnings = list(command_check.warnings) + (
        sign_warnings(sign) if sign.ambiguous else lag_warnings(sign.lag_s, step_s, prior_delay_s))
    for warning in data_warnings[len(command_check.warnings):]:
        say(f"warning: {warning}")
    steps = [_step(scenario, data, effects, sim, threshold, events)]
    found, jacobians = [], []
    rounds = []
    in_scenario = [name for name, _ in prior]
    refit = {}  # candidate -> the scenario's effect it refits
    for name in candidates:
        if name in REFITTABLE and in_scenario.count(name) == 1:
            refit[name] = dict(prior[in_scenario.index(name)][1])
        elif name in in_scenario:
            rounds.append(RoundEntry(1, name, {}, {}, 0.0, note=(
                "not tried: already in the scenario" + (
                    f" {in_scenario.count(name)} times" if in_scenario.count(name) > 1 else
                    f" (a second {name} is another model, not a refit of it)")
                + "; to fit it afresh, remove it from the scenario's effects")))
    remaining = [c for c in candidates if c not in in_scenario or c in refit]
    if plant_force_input(scenario.plant.mapping) is None:
        for name in [c for c in remaining if EFFECT_TYPES[c].kind == "force"]:
            remaining.remove(name)  # it has nothing to act on
            rounds.append(RoundEntry(1, name, {}, {}, 0.0, note=(
                "not tried: the plant FMU has no input for a force on the carriage (map one "
                "with 'plant.mapping.disturbance_force')")))
    fitted_total = 0
    fs = 1.0 / (scenario.controller_step_ns * 1e-9)
    round_number = 0
    cache = {}  # sensitivities shared between rounds (see FitContext)
    while remaining and len(found) < max_effects:
        round_number += 1
        current = steps[-1]
        rss0 = float(np.sum(current.residual ** 2))
        ctx = FitContext(scenario, effects, data.time_s, data.accel, data.command,
                         current.simulated, current.velocity, current.position, cache,
                         refit={name: refit[name] for name in remaining if name in refit},
                         program_shift_s=shift, lead_in=lead,
                         lead_simulated=current.lead_simulated)
        fits = []
        for name in remaining:
            try:
                fits.append(fit_candidate(name, ctx))
            except NotFitted as reason:
                rounds.append(RoundEntry(round_number, name, {}, {}, 0.0,
                                         note=f"not fitted: {reason}"))
        fits.sort(key=lambda f: f.rss)
        alpha = (1.0 - level) / max(len(fits), 1)
        accepted = None
        for fit in fits:
            if fit.name in refit:
                fit.notes.insert(0, _refit_note(fit.name, refit[fit.name]))
            entry = RoundEntry(round_number, fit.name, fit.parameters, fit.standard_errors,
                               100.0 * (rss0 - fit.rss) / rss0 if rss0 > 0 else 0.0,
                               note="; ".join(fit.notes))
            rounds.append(entry)
            if accepted is not None:
                entry.note = (entry.note + "; " if entry.note else "") + "not tried: a better one was kept"
                continue
            k = fitted_total + fit.fitted_count
            surrogate = f_test(rss0, fit.rss, fit.fitted_count, k,
                               effective_samples(current.residual - fit.delta), alpha)
            if not surrogate["significant"] or rss0 - fit.rss < min_improvement * rss0:
                entry.test = surrogate
                entry.note = (entry.note + "; " if entry.note else "") + "not significant"
                continue
            if fit.name == "missing_mode":
                locked, ratio = mode_is_event_locked(current.residual, fit.delta, fs,
                                                     fit.parameters["frequency"])
                if not locked:
                    entry.note = (f"the residual at {fit.parameters['frequency']:.2f} Hz is there "
                                  f"while the carriage is still (quiet/active ratio {ratio:.2f}): "
                                  "not a mode driven by the carriage")
                    continue
            say(f"round {round_number}: trying {fit.name}")
            trial_effects = ctx.with_effect(fit.name, fit.parameters)
            trial = replay(scenario, data.command, trial_effects, program_shift_s=shift,
                           lead_in=lead)
            rss1 = float(np.sum((data.accel - trial.accel) ** 2))
            entry.resimulated = True
            entry.test = f_test(rss0, rss1, fit.fitted_count, k,
                                effective_samples(data.accel - trial.accel), alpha)
            entry.test["rss_before"], entry.test["rss_after"] = rss0, rss1
            if entry.test["significant"] and rss0 - rss1 >= min_improvement * rss0:
                entry.accepted = True
                accepted = (fit, trial_effects, trial, entry.test)
            else:
                entry.note = (entry.note + "; " if entry.note else "") + \
                    "not significant after re-simulation"
        if accepted is None:
            break
        fit, effects, trial, test = accepted
        fitted_total += fit.fitted_count
        before = steps[-1].fit_percent
        steps.append(_step(scenario, data, effects, trial, threshold, events))
        found.append(FoundEffect(fit.name, fit.parameters, fit.standard_errors, before,
                                 steps[-1].fit_percent, test, refit.get(fit.name), list(fit.notes)))
        jacobians.append(fit.jacobian)
        remaining.remove(fit.name)
    final = steps[-1].residual
    for effect, jacobian in zip(found, jacobians):
        if jacobian is not None:
            values = standard_errors(jacobian, final)
            effect.standard_errors = dict(zip(effect.standard_errors, values))
    result = CalibrationResult(scenario, data, steps, found, rounds, [], prior, data_warnings,
                               command_check)
    result.unexplained = unexplained(result)
    result.warnings += caveats(result)
    return result


def _effect_text(effect):
    kind = EFFECT_TYPES[effect.name]
    values = []
    for key in kind.fitted:
        value, unit = effect.parameters[key], kind.units[key]
        if key == "gain_error":
            values.append(f"gain error {100 * value:+.3g} %")
        elif unit in ("s", "m"):
            values.append(f"{key} {1e3 * value:.4g} m{unit}")
        else:
            values.append(f"{key} {value:.4g}" + ("" if unit == "1" else f" {unit}"))
    return f"{effect.name} ({', '.join(values)})"


def caveats(result):
    """What the reader must know before using the calibrated scenario, from the final model.

    * The final residual is not white: the model still lacks something none of the
      candidates describes, and the effects kept may partly stand in for it (a mode
      frequency 15 -> 15.5 Hz came out as a sensor gain of -34.5 % plus a 15.54 Hz mode).
    * A kept effect's note: its fit ended at the edge of its search range
      (:func:`~cmmvib.calibrate.candidates.edge_note`), a sensor gain implausible as a
      sensitivity error, a friction force that had not settled.

    Returns
    -------
    list of str
    """
    out = []
    final = result.steps[-1].diagnostics.whiteness
    if not final["white"]:
        kept = "; ".join(_effect_text(e) for e in result.effects)
        out.append(
            f"the final residual is not white (Ljung-Box p = {final['p_value']:.2g}, "
            f"{final['outside']} of {final['lags']} lags outside the 99 % band): the model "
            "still lacks something that none of the candidates describes (see 'unexplained')"
            + (f", and the effects kept may partly stand in for it: {kept}. Check that their "
               "sizes are physically plausible before using the calibrated scenario "
               "(docs/calibration.md, 'What calibrate cannot tell apart')" if result.effects
               else "; no effect was kept, the calibrated scenario is the original one"))
    for effect in result.effects:
        for note in effect.notes:
            if not note.startswith("refits the scenario's"):  # (that one is no doubt)
                out.append(f"{effect.name} was kept, {note}")
    return out


def unexplained(result):
    """What the final residual still shows, each item with its signature.

    Items (dicts with ``kind`` and the figures): ``spectral_peak`` (frequency, dB over the
    floor), ``correlation`` (with what, r, bound), ``input_cross_correlation`` (lag, rho),
    ``mean`` / ``drift`` (value, standard error), ``not_white`` (Ljung-Box p). A missing mode
    rejected as not event-locked is named in the peak's note. None of these is attributed
    to a candidate effect.
    """
    d = result.steps[-1].diagnostics
    out = []
    rejected_modes = [e for e in result.rounds if e.name == "missing_mode" and "not a mode" in e.note]
    for peak in d.peaks:
        item = {"kind": "spectral_peak", "frequency_hz": peak["frequency_hz"],
                "ratio_db": peak["ratio_db"]}
        for e in rejected_modes:
            if abs(e.parameters["frequency"] - peak["frequency_hz"]) < 2.0:
                item["note"] = e.note
        out.append(item)
    for name, c in d.correlations.items():
        if c["significant"]:
            out.append({"kind": "correlation", "with": name, "r": c["r"], "bound": c["bound"]})
    if d.cross_peak["significant"]:
        out.append({"kind": "input_cross_correlation", "lag_s": d.cross_peak["lag_s"],
                    "rho": d.cross_peak["rho"], "band": d.cross_peak["band"]})
    md = d.mean_drift
    if md["mean_significant"]:
        out.append({"kind": "mean", "value": md["mean"], "standard_error": md["mean_se"]})
    if md["drift_significant"]:
        out.append({"kind": "drift", "value": md["drift"], "standard_error": md["drift_se"]})
    if not d.whiteness["white"]:
        out.append({"kind": "not_white", "ljung_box_p": d.whiteness["p_value"],
                    "lags_outside_band": d.whiteness["outside"], "lags": d.whiteness["lags"]})
    return out
