"""The supervisory adaptive controller of Shi & Ni, and its fixed-model sibling.

One call of :meth:`AdaptiveController.step` per sample (400 Hz) does, in order:

1. guard the measurement (a NaN or inf sample is never used);
2. on-line identification of the ARX(n, n-1) model from the *total* command
   ``u = u_s + u_c`` that reached the servo and the accelerometer sample
   (through :mod:`cmmvib.controller.identifier_adapter`);
3. abrupt-change supervision: detector events of the identifier and the
   direction-change indicator of the motion program start a model transient
   and reset the Kalman covariance to ``P = P_s I``;
4. the Kalman measurement update on the identified model (eq. 7);
5. the predictive law (eqs. 8-10) on the model augmented with the washout,
   with the reference (ramped, smoothed by eq. 15) as a known input: held over
   the horizon, or the ramp's known values;
6. the fallback rules: no new control when the model or the predicted closed
   loop is not trustworthy, with the reason recorded;
7. clipping to the D/A range and the Kalman time update with the applied command.

Why the reference and the washout enter this way is explained in
``docs/controller.md``.
"""

import dataclasses
import math
import sys
from functools import lru_cache

import numpy as np

from cmmvib.controller.identifier_adapter import make_identifier
from cmmvib.controller.kalman import KalmanFilter
from cmmvib.controller.kernel import LawKernel
from cmmvib.controller.predictive import prediction_matrices, predictive_law
from cmmvib.controller.settings import PAPER
from cmmvib.controller.state_space import (arx_is_stable, arx_to_state_space, project_poles,
                                           spectral_radius)
from cmmvib.controller.washout import Washout
from cmmvib.cosim.errors import BuildError
from cmmvib.ident.supervision import ExcitationDetector

__all__ = [
    "FALLBACK_REASONS",
    "StepRecord",
    "ReferenceRamp",
    "SpeedGuard",
    "CarriageDirection",
    "PredictiveCore",
    "AdaptiveController",
    "FixedModelController",
]

#: Every reason the controller can give for not controlling at a sample.
FALLBACK_REASONS = {
    "": "control active",
    "measurement_not_finite": "the measured sample was NaN or inf",
    "model_not_finite": "the identified parameters were NaN or inf",
    "cold_start": "too few samples since cold start",
    "transient": "model transient after an abrupt change",
    "model_unstable": "a pole of the identified model is outside |z| < max_spectral_radius",
    "closed_loop_unstable": "the predicted closed loop's spectral radius is >= max_spectral_radius",
    "command_not_finite": "the computed command was NaN or inf",
    "quiet": "the output is inside the excitation dead zone (control_when_quiet off)",
    "prediction_unreliable": "the one-step prediction error is large against the output",
    "measurement_out_of_range": "the measured sample was beyond +-measurement_limit_v (no A/D gives it)",
    "measurement_stuck": "the measurement repeated exactly over stuck_samples samples (a stuck sensor)",
}


@dataclasses.dataclass(slots=True)  # not frozen: 2x faster to build, once per sample
class StepRecord:
    """Everything the controller decided at one sample.

    Attributes
    ----------
    sample : int
        Sample index since construction (0-based).
    command_v : float
        Total command sent to the D/A, u = u_s + u_c, clipped [V].
    correction_v : float
        Control correction after the washout, u_c [V].
    law_output_v : float
        Output v of the predictive law before the washout [V] (0 on fallback).
    smoothed_reference_v : float
        u_s after the rate limit (``reference_ramp_s``) and eq. 15 (equal to
        the reference when both are off) [V].
    order : int
        Model order in use.
    a, b : ndarray
        Model parameters in use.
    state : ndarray
        Filtered state estimate x(k|k) of the plant model.
    predicted_outputs : ndarray
        y(k+1|k)..y(k+N_p|k) for the chosen v (output units, mean removed) [V].
    residual : float
        Identifier residual of the highest order [V].
    noise_mean : float
        Output mean estimate removed before estimation [V].
    identifiable : bool
        Identifier's identifiability flag.
    detector_events : tuple of str
        Names of detector alarms raised at this sample.
    detector_statistics : dict
        Detector statistics at this sample.
    abrupt_change : bool
        An abrupt change was acted on (events or direction change).
    direction_change : bool
        The motion direction reversed at this sample.
    covariance_reset : bool
        P = P_s I was applied at this sample.
    in_transient : bool
        Inside a model transient (reference smoothing active if configured).
    model_stable : bool or None
        Whether the identified model's poles are inside max_spectral_radius
        (Schur-Cohn test; None when the check did not run).
    closed_loop_spectral_radius : float
        Spectral radius of the predicted closed loop (nan when not computed).
    fallback_reason : str
        Key of :data:`FALLBACK_REASONS`; empty when control is active.
    excited : bool
        The identifier adapted at this sample (always True without the dead zone).
    speed_guard : int
        What the time-to-speed guard did: 0 nothing, 1 the plan was bounded by the
        guard ahead (``speed_guard_planned``), 2 the correction was clipped to it.
    carriage_direction : float
        The carriage's direction estimated from the commands sent (+1, -1; 0 while
        ``rest_direction_lag_s`` is off or before the first move).
    model_regime : float
        The direction whose models are in use (``model_memory``: +1, -1; 0 before any).
    models_restored : bool
        Saved models were restored at this sample.
    model_projected : bool
        The model in use is the identified one with its unstable poles moved onto
        ``pole_projection_radius`` (``model_stable`` is then the projected model's).
    control_weight : float
        R of the law at this sample (``control_weight``, or its scaled value with
        ``weight_scaling_gain``).
    tested_order : float
        The order the F-test selected at this sample, before ``control_order_floor``
        (`order` is the one in use); nan without an identifier.
    model_position : float
        With ``position_memory_step``: the centre of the arm-position bin whose models
        are in use (``bin * position_memory_step``); nan otherwise.
    """

    sample: int
    command_v: float
    correction_v: float
    law_output_v: float
    smoothed_reference_v: float
    order: int
    a: np.ndarray
    b: np.ndarray
    state: np.ndarray
    predicted_outputs: np.ndarray
    residual: float
    noise_mean: float
    identifiable: bool
    detector_events: tuple
    detector_statistics: dict
    abrupt_change: bool
    direction_change: bool
    covariance_reset: bool
    in_transient: bool
    model_stable: bool | None
    closed_loop_spectral_radius: float
    fallback_reason: str
    excited: bool = True
    speed_guard: int = 0
    carriage_direction: float = 0.0
    model_regime: float = 0.0
    models_restored: bool = False
    model_projected: bool = False
    control_weight: float = math.nan
    tested_order: float = math.nan
    model_position: float = math.nan


class ReferenceRamp:
    """Rate limit of the reference: each step becomes a linear ramp of a given duration.

    Parameters
    ----------
    duration_s : float
        Ramp duration [s]; 0 passes the reference through unchanged.
    sample_time_s : float
    """

    def __init__(self, duration_s, sample_time_s):
        self.samples = max(1, int(round(duration_s / sample_time_s))) if duration_s > 0 else 0
        self.value = 0.0
        self.target = 0.0
        self.rate = 0.0
        self.remaining = 0  # samples after this one until the ramp reaches its target

    def step(self, reference, horizon):
        """The ramped reference at this sample and its known values over the horizon.

        The ramp takes exactly ``samples`` steps, counted (not found by comparing values,
        which rounding can make one step longer).

        Returns
        -------
        tuple
            (value, future): ``future`` holds the values at samples k..k+horizon-1
            (None when the ramp is off or idle: the reference is then held); from
            ``future[remaining]`` on it is the target.
        """
        if not self.samples:
            return reference, None
        if reference != self.target:
            self.target = reference
            self.rate = abs(reference - self.value) / self.samples
            # (a step whose size overflows, e.g. 1e308 to -1e308, is not ramped: its
            # values would be inf and NaN, and so would the command)
            self.remaining = self.samples if 0.0 < self.rate < math.inf else 0
        if self.remaining == 0:
            self.value = self.target
            return self.value, None
        self.remaining -= 1
        slope = math.copysign(self.rate, self.target - self.value)
        self.value = self.target if self.remaining == 0 else self.value + slope
        future = self.value + slope * np.arange(horizon)
        future[self.remaining:] = self.target
        return self.value, future


class StuckMeasurement:
    """A stuck sensor: the same measured value over `samples` samples in a row, away from
    the output's rest level.

    A working accelerometer's noise moves the A/D by a code or more from sample to
    sample; one whose cable or amplifier failed, or that sits at the A/D's rail, gives
    one value for good. The identifier then fits the constant and the law's prediction
    agrees with it, so no other rule sees that the loop is blind, and the law goes on
    correcting a vibration it cannot measure (on the mode plant, a measurement stuck at
    9.995 V from 5 s on gave corrections of up to 8.5 V and 2-4 times the arm's
    uncontrolled vibration). A quiet sensor on a fine A/D, or a noise-free simulation,
    repeats its rest value too, also while it moves at constant speed: a value counts as
    stuck only when it is more than `offset_v` from the output's noise mean (eq. 11) as it
    was when the value began to repeat (the mean then follows the stuck value).

    Parameters
    ----------
    samples : int
        0 switches the rule off (:meth:`update` returns False).
    offset_v : float
        [V].
    """

    def __init__(self, samples, offset_v):
        self.samples = int(samples)
        self.offset_v = float(offset_v)
        self.last = math.nan
        self.repeats = 0  # samples in a row equal to the one before
        self.rest = 0.0  # the noise mean when the value began to repeat

    def update(self, y, noise_mean):
        """Take sample `y` (`noise_mean`: the output's noise mean before it); True while the
        last `samples` samples are one value, away from the rest level."""
        if not self.samples:
            return False
        if y == self.last:  # (nan: never equal)
            self.repeats += 1
        else:
            self.repeats, self.last, self.rest = 0, y, noise_mean
        return self.repeats >= self.samples - 1 and abs(y - self.rest) > self.offset_v


class CarriageDirection:
    """The carriage's direction as the controller can estimate it: from its own commands.

    ``s(k+1) = s(k) + (1 - exp(-T / tau)) (u(k) - s(k))``, the command through a
    first-order lag (the servo), and the direction the sign of ``s`` once
    ``|s|`` exceeds the threshold (kept in between).

    Parameters
    ----------
    lag_s : float
        tau [s]; 0 switches the estimate off (:meth:`update` returns 0).
    threshold_v : float
    sample_time_s : float
    """

    def __init__(self, lag_s, threshold_v, sample_time_s):
        self.gain = 1.0 - math.exp(-sample_time_s / lag_s) if lag_s > 0 else 0.0
        self.threshold = threshold_v
        self.speed = 0.0
        self.direction = 0.0

    def update(self, command_v):
        """Advance with the command sent at the previous sample; the direction (+1, -1, 0)."""
        if not self.gain:
            return 0.0
        self.speed += self.gain * (command_v - self.speed)
        if self.speed > self.threshold:
            self.direction = 1.0
        elif self.speed < -self.threshold:
            self.direction = -1.0
        return self.direction


class SpeedGuard:
    """The time-to-speed rule: after a step, the correction may not withhold much of it.

    From `delay_s` after the reference (as sent, after a ramp) stops changing, the
    correction may not oppose the last step of the motion program's reference by more
    than `fraction` of that step.

    Parameters
    ----------
    delay_s : float
        0 switches the guard off.
    fraction : float
    sample_time_s : float
    stop_delay_s : float, optional
        The delay after a step to a zero reference (a stop), when it differs from
        `delay_s` (which then applies to starts only).
    from_step : bool, optional
        Count the delay from the motion program's step, not from when the reference
        sent stops changing: a ramp then runs inside the delay rather than before it.
    """

    def __init__(self, delay_s, fraction, sample_time_s, stop_delay_s=None, from_step=False):
        self.start_delay_samples = round(delay_s / sample_time_s) if delay_s > 0 else math.inf
        self.stop_delay_samples = (self.start_delay_samples if stop_delay_s is None or delay_s <= 0
                                   else round(stop_delay_s / sample_time_s))
        self.delay_samples = self.start_delay_samples
        self.fraction = fraction
        self.from_step = bool(from_step)
        self.reference = 0.0
        self.step = 0.0
        self.sent = 0.0
        self.age = 0

    def floor(self, reference, sent_reference):
        """``(sign, bound)`` with ``sign * correction >= -bound`` required, or None.

        Parameters
        ----------
        reference : float
            The motion program's reference at this sample [V].
        sent_reference : float
            The reference the controller sends (ramped, smoothed) [V].
        """
        if self.delay_samples == math.inf:
            return None
        stepped = reference != self.reference and math.isfinite(reference)
        if stepped:
            self.step = float(reference) - self.reference
            self.reference = float(reference)
            self.delay_samples = (self.stop_delay_samples if self.reference == 0.0
                                  else self.start_delay_samples)
        restart = stepped if self.from_step else sent_reference != self.sent
        self.age = 0 if restart else self.age + 1
        self.sent = sent_reference
        if self.step and self.age >= self.delay_samples:
            return math.copysign(1.0, self.step), self.fraction * abs(self.step)
        return None

    def window(self, horizon, settled_in=None):
        """The guard over the coming samples, for a plan that respects it in advance.

        Call after :meth:`floor` at this sample.

        Parameters
        ----------
        horizon : int
            Number of coming samples (k..k+horizon-1) the plan covers.
        settled_in : int, optional
            When the sent reference is still changing (a ramp): the number of
            samples until it reaches its target (0: at this sample); not used when the
            delay counts from the program's step.

        Returns
        -------
        tuple or None
            ``(sign, bound, first)``: from sample k+first on, ``sign * correction >=
            -bound``; None when the guard is off, no step was made, it does not start
            within the horizon, or it is in force already (``first`` 0: the clip of
            :meth:`floor` then holds it).
        """
        if self.delay_samples == math.inf or not self.step:
            return None
        if settled_in is None or self.from_step:
            first = max(0, self.delay_samples - self.age)
        else:
            first = settled_in + self.delay_samples
        if first == 0 or first >= horizon:
            return None
        return math.copysign(1.0, self.step), self.fraction * abs(self.step), first


def scaled_weight(model, settings):
    """R for the model's authority: ``control_weight * max(floor, g^T g / gain)``.

    g holds the first ``weight_scaling_markov`` Markov parameters ``C A^(i-1) B`` of the
    plant model (without the washout). A model with no authority (g = 0, as at a cold
    start) or a non-finite one keeps ``control_weight``.

    Parameters
    ----------
    model : ArxStateSpace
    settings : ControllerSettings
        With ``weight_scaling_gain`` > 0.

    Returns
    -------
    float
    """
    g = prediction_matrices(model.A, model.B, model.C, settings.weight_scaling_markov).forced
    authority = float(g @ g)
    if not (math.isfinite(authority) and authority > 0.0):
        return settings.control_weight
    weight = settings.control_weight * max(settings.weight_scaling_floor,
                                           authority / settings.weight_scaling_gain)
    # (a gain as small as 5e-324 overflows it: the largest R there is, a law that does
    # next to nothing, not inf, which no law can be built with)
    return weight if math.isfinite(weight) else sys.float_info.max


@lru_cache(maxsize=8)
def _washout_basis(count, pole):
    """M with ``v = M c + x_w(k)`` (the law's moves from the corrections sent) and M^-1."""
    basis = np.eye(count) + (1.0 - pole) * np.tri(count, count, -1)
    inverse = np.linalg.inv(basis)
    basis.setflags(write=False)
    inverse.setflags(write=False)
    return basis, inverse


class PredictiveCore:
    """Kalman filter, washout-augmented predictive law and D/A limits.

    Shared by :class:`AdaptiveController` (model changes every sample) and
    :class:`FixedModelController` (one model).

    Parameters
    ----------
    settings : ControllerSettings
    order : int
        Initial model order.
    """

    def __init__(self, settings, order):
        self.settings = settings
        self.kalman = KalmanFilter(order, settings.process_noise, settings.measurement_noise,
                                   settings.covariance_reset)
        self.washout = Washout(settings.washout_corner_hz, settings.sample_time_s)
        self._cache = None  # (check, A, law, stable, radius, reason, R) of the last law
        self.weight = settings.control_weight  # R of the law (weight_scaling_gain changes it)
        self.planned = False  # the latest compute() planned within the guard
        self.clipped = False  # the latest apply() clipped the correction to the guard
        # The law and its checks in C where the kernel covers them (the washout on);
        # otherwise, or without a C compiler, in numpy.
        self.kernel = None
        if self.washout.enabled:
            try:
                self.kernel = LawKernel(settings.prediction_horizon, settings.control_horizon,
                                         reuse=True)
            except BuildError:
                pass

    def augmented(self, model):
        """Plant model with the washout appended: (A, B, E, C) of the law's system.

        State ``[x_p, x_w]``, law output v through ``B``, known input (the
        reference) through ``E``: ``x_p+ = A x_p + B_p (u_s + v - x_w)``,
        ``x_w+ = a_w x_w + (1 - a_w) v``.
        """
        if not self.washout.enabled:
            return model.A, model.B, model.B, model.C
        n = model.order
        pole = self.washout.pole
        A = np.zeros((n + 1, n + 1))
        A[:n, :n] = model.A
        A[:n, n] = -model.B
        A[n, n] = pole
        B = np.empty(n + 1)
        B[:n] = model.B
        B[n] = 1.0 - pole
        E = np.zeros(n + 1)
        E[:n] = model.B
        C = np.zeros(n + 1)
        C[:n] = model.C
        return A, B, E, C

    def compute(self, model, reference_v, check_stability, model_changed=True, guard=None):
        """Law output v, the prediction for a given v and stability figures for the current state.

        Parameters
        ----------
        model : ArxStateSpace
            Plant model of this sample.
        reference_v : float or ndarray
            Known input: the (smoothed) reference, held over the horizon, or
            its known values over the horizon, shape (N_p,) [V].
        check_stability : bool
            Run the fallback checks (model poles, predicted closed loop).
        model_changed : bool, optional
            False when `model` has the parameters of the previous call's: the law
            and the stability figures are then reused.
        guard : tuple, optional
            ``(sign, bound, first)`` of :meth:`SpeedGuard.window`: the plan (N_u > 1,
            washout on) then keeps ``sign * correction >= -bound`` from its move
            `first` on, instead of having its correction clipped when the time comes.

        Returns
        -------
        tuple
            (v, predict, model_stable, closed_loop_radius, reason); ``predict(v)``
            gives y(k+1|k)..y(k+N_p|k) for the v finally applied (a later fallback
            may set it to 0); ``model_stable`` is None and the radius nan when not
            checked.
        """
        settings = self.settings
        cached = self._cache
        if (not model_changed and cached is not None and cached[0] == check_stability
                and cached[6] == self.weight):
            # The same model as at the last sample (the identifier holds it outside the
            # adaptation windows): the law and the stability figures are the same too.
            _, A, law, model_stable, loop_radius, reason, _ = cached
        else:
            built = None
            if self.kernel is not None and model.canonical:
                built = self.kernel.build_arx(model, self.washout.pole, self.weight,
                                              settings.max_spectral_radius, check_stability,
                                              settings.travel_weight)
            if built is not None:  # the kernel formed the augmented system itself
                law, model_stable, loop_radius, (A, B, E, C) = built
                reason = self._stability_reason(model_stable, loop_radius)
            else:
                A, B, E, C = self.augmented(model)
                state_weight = None
                if settings.travel_weight > 0.0 and self.washout.enabled:
                    state_weight = np.zeros(A.shape[0])  # the washout state: the travel held back
                    state_weight[-1] = math.sqrt(settings.travel_weight)
                law = predictive_law(A, B, C, settings.prediction_horizon, self.weight,
                                     known_input_matrix=E, control_horizon=settings.control_horizon,
                                     state_weight=state_weight)
                model_stable, loop_radius, reason = self._stability(model, A, B, law,
                                                                    check_stability)
            self._cache = (check_stability, A, law, model_stable, loop_radius, reason, self.weight)
        if self.washout.enabled:
            state = np.empty(A.shape[0])
            state[:-1] = self.kalman.state
            state[-1] = self.washout.state
        else:
            state = self.kalman.state
        if not isinstance(reference_v, (float, int)) and np.ndim(reference_v):  # (floats: fast)
            known = law.known_response_to(reference_v)
        else:
            known = law.known_response * reference_v
        moves = None
        if (guard is not None and law.plan_gain is not None and self.washout.enabled
                and not reason):
            moves = self._guarded_plan(law, state, known, guard)
        self.planned = moves is not None
        v = law.command(state, known) if moves is None else float(moves[0])
        if not math.isfinite(v) and not reason:
            reason = "command_not_finite"
        if reason:
            v = 0.0
        v = min(max(v, -settings.max_correction_v), settings.max_correction_v)

        def predict(applied_v):
            if moves is None:
                return law.predicted_outputs(state, applied_v, known)
            planned = moves.copy()
            planned[0] = applied_v
            return law.plan_outputs(state, planned, known)

        return v, predict, model_stable, loop_radius, reason

    def _guarded_plan(self, law, state, known, guard):
        """The plan's moves with the time-to-speed guard as bounds on the sent correction.

        The correction sent at move j is ``c_j = v_j - x_w(k+j)`` and the washout state
        integrates it, ``x_w(k+j) = x_w(k) + (1 - a_w) sum_{i<j} c_i``; so
        ``v = M c + x_w(k)`` with M lower triangular (ones on the diagonal, 1 - a_w
        below), and the guard is a bound on c_j for j >= first. None if the solver
        fails (the clip at the output then still applies).
        """
        sign, bound, first = guard
        count = law.plan_hessian.shape[0]
        basis, inverse = _washout_basis(count, self.washout.pole)
        offset = np.full(count, self.washout.state)
        best = law.plan(state, known)
        sent = inverse @ (best - offset)
        if (sign * sent[first:] >= -bound).all():  # the plan keeps the guard as it is
            return None
        lower = np.full(count, -np.inf)
        upper = np.full(count, np.inf)
        if sign > 0:
            lower[first:] = -bound
        else:
            upper[first:] = bound
        try:
            moves, _, _ = law.bounded_plan(state, known, lower, upper, basis, offset, best, sent)
        except (RuntimeError, np.linalg.LinAlgError):
            return None
        return moves if np.isfinite(moves).all() else None

    def _stability(self, model, A, B, law, check_stability):
        """(model_stable, closed-loop spectral radius, fallback reason) of a model and law."""
        if not check_stability:
            return None, math.nan, ""
        if not arx_is_stable(model.A[:, 0], self.settings.max_spectral_radius):
            return False, math.nan, self._stability_reason(False, math.nan)
        radius = spectral_radius(A - np.outer(B, law.state_gain))
        return True, radius, self._stability_reason(True, radius)

    def _stability_reason(self, model_stable, radius):
        """The fallback reason of the checks' outcome ("" when the law may act)."""
        if model_stable is None:
            return ""
        if not model_stable:
            return "model_unstable"
        return "" if radius < self.settings.max_spectral_radius else "closed_loop_unstable"

    def apply(self, model, reference_v, v, correction_floor=None):
        """Pass v through the washout, clip the total command, advance filter and washout.

        Returns
        -------
        tuple
            (command_v, correction_v)
        """
        limit = self.settings.dac_limit_v
        correction = self.washout.output(v)
        clipped = False
        if correction_floor is not None:  # (sign, bound): sign * correction >= -bound
            sign, bound = correction_floor
            if sign * correction < -bound:
                correction, clipped = -sign * bound, True
        self.clipped = clipped
        command = reference_v + correction
        if not math.isfinite(command):
            command, correction = reference_v, 0.0
            self.washout.reset()
        command = min(max(command, -limit), limit)
        if clipped:  # the travel stays exact: the washout returns what was withheld
            self.washout.update_sent(correction)
        else:
            self.washout.update(v)
        self.kalman.time_update(model, command)
        return command, correction


class AdaptiveController:
    """The supervisory adaptive controller.

    Parameters
    ----------
    settings : ControllerSettings, optional
        Defaults to the ``paper`` preset.
    identifier : OnlineIdentifier, optional
        Defaults to :func:`~cmmvib.controller.identifier_adapter.make_identifier`.

    Attributes
    ----------
    last_record : StepRecord or None
        The record of the latest :meth:`step`.
    prediction_error_power, output_power : float
        The averages of ``prediction_error_ratio``: the mean squares of the one-step
        prediction error and of the output (0 at the start). When either would not be
        finite (a prediction that is inf or NaN, or an error whose square overflows), it
        restarts from 0, as at the start, so that the supervision goes on after it; that
        sample is a fallback (``prediction_unreliable``), not a reliable one.
    """

    def __init__(self, settings=PAPER, identifier=None):
        self.settings = settings
        self.identifier = make_identifier(settings) if identifier is None else identifier
        self.core = PredictiveCore(settings, settings.initial_order)
        self.sample = 0
        self.samples_since_reset = 0
        self.transient_remaining = 0
        self.previous_command = 0.0
        self.smoothed_reference = 0.0
        self.ramp = ReferenceRamp(settings.reference_ramp_s, settings.sample_time_s)
        self.speed_guard = SpeedGuard(settings.speed_guard_s, settings.speed_guard_fraction,
                                      settings.sample_time_s, settings.speed_guard_stop_s or None,
                                      settings.speed_guard_from_step)
        self.previous_direction = 0.0
        self.previous_noise_mean = 0.0
        self.regime = 0.0
        self.saved_models = {}  # the current arm-position bin's (see _schedule_models)
        self.position = None  # that bin (_position_bin), None without position memory
        self.position_memories = {None: self.saved_models}
        self.rest_switches = 0
        self.moving = False
        self.stuck = StuckMeasurement(settings.stuck_samples, settings.stuck_offset_v)
        self.carriage = CarriageDirection(settings.rest_direction_lag_s,
                                          settings.rest_direction_threshold_v,
                                          settings.sample_time_s)
        self.excited_samples = 0
        self.predicted_next = 0.0
        self.prediction_error_power = 0.0
        self.output_power = 0.0
        dead_zone = settings.excitation_ratio > 0.0 or settings.excitation_hold_samples > 0
        self.excitation = (ExcitationDetector(settings.excitation_ratio, settings.excitation_window,
                                              settings.excitation_input_step,
                                              settings.excitation_hold_samples or None)
                           if dead_zone else None)
        self.last_record = None
        self.model_projected = False
        self.previous_reference = 0.0  # the program's, for weight_scaling_gain
        self.fade = 0  # samples of the law's fade-out left (quiet_fade_samples)
        self._model = arx_to_state_space(np.zeros(settings.initial_order),
                                         np.zeros(settings.initial_order),
                                         settings.sample_time_s)

    def reset(self):
        """Cold start: identifier, Kalman filter and washout back to their initial state."""
        self.__init__(self.settings, self.identifier)
        self.identifier.reset()

    def _position_bin(self, arm_extension):
        """The arm-position bin of `arm_extension` (None without position memory; the
        current bin when the extension is not known)."""
        step = self.settings.position_memory_step
        if step <= 0.0:
            return None
        if arm_extension is None or not math.isfinite(arm_extension):
            return self.position
        scaled = float(arm_extension) / step + 0.5
        if not math.isfinite(scaled):  # (an extension of 1e308: no bin, as not known)
            return self.position
        return math.floor(scaled)  # half up, not to even

    def _schedule_models(self, direction, carriage, position=None):
        """Model memory: save and restore the identifier's models per direction.

        Keys: the motion program's direction while moving; at rest the carriage's
        estimated direction (:class:`CarriageDirection`, when ``rest_direction_lag_s``
        is set; otherwise the last move's, so that at a stop the models go on). When
        the key or the moving state changes, the models are saved under the old key,
        and also as the end of that direction's move (``("move", key)``) when a move
        ends. A move starts from the end of its direction's last move; a rest takes the
        models last used at rest (or in a move) in the carriage's new direction. With
        ``rest_direction_switches`` N > 0, a rest changes its key at most N times (the
        servo's overshoot at the stop is the first); later turns keep the models.

        With ``position_memory_step``, every arm-position bin (`position`) has its own
        such memory: when the bin changes, the models are saved under the old bin and
        the new bin's are restored, if it has any for the new key (a first visit goes on
        from the identifier's current models).

        Returns
        -------
        bool
            Whether models were restored.
        """
        moving = direction != 0.0
        key = direction if moving else (carriage or self.regime)
        if moving:
            self.rest_switches = 0
        elif key != self.regime and self.regime != 0.0:  # the carriage turned at rest
            limit = self.settings.rest_direction_switches
            if limit and self.rest_switches >= limit:
                key = self.regime  # latched: cuts the loop law -> carriage -> model -> law
            else:
                self.rest_switches += 1
        moved = position != self.position
        if (key, moving) == (self.regime, self.moving) and not moved:
            return False
        if self.regime != 0.0:
            saved = self.identifier.save_models()
            self.saved_models[self.regime] = saved
            if self.moving:
                self.saved_models[("move", self.regime)] = saved
        if moved:
            self.saved_models = self.position_memories.setdefault(position, {})
            self.position = position
        source = ("move", key) if moving and ("move", key) in self.saved_models else key
        restore = source in self.saved_models and (moving or key != self.regime or moved)
        if restore:
            self.identifier.restore_models(self.saved_models[source])
        self.regime, self.moving = key, moving
        return restore

    def step(self, y_sample, reference_command, direction, arm_extension=None):
        """One controller sample.

        Parameters
        ----------
        y_sample : float
            Accelerometer sample (after A/D) [V].
        reference_command : float
            Velocity reference of the motion program at this sample [V].
        direction : float
            Direction of travel from the motion program (+1, -1; 0 when idle). Its sign
            is what counts (nan or inf: idle).
        arm_extension : float, optional
            The arm's extension from the motion program (0..1), for
            ``position_memory_step``; None, nan or one too large for a bin: not known.

        Returns
        -------
        float
            Command to the D/A [V]: finite and within +-dac_limit_v.
        """
        settings = self.settings
        reference = float(reference_command) if math.isfinite(reference_command) else 0.0
        # Its sign (+1, -1; 0 idle): a 2 after a 1 is no reversal, nor its own models.
        direction = (math.copysign(1.0, direction) if math.isfinite(direction) and direction
                     else 0.0)
        direction_change = (direction != 0.0 and self.previous_direction != 0.0
                            and direction != self.previous_direction)
        if direction != 0.0:
            self.previous_direction = direction
        carriage = self.carriage.update(self.previous_command)
        restored = settings.model_memory and self._schedule_models(
            direction, carriage, self._position_bin(arm_extension))

        y = float(y_sample)
        reason = _bad_sample(y, settings)
        usable = not reason
        stuck = self.stuck.update(y, self.previous_noise_mean)
        identification = None
        excited = True
        if usable:
            if self.excitation is None:
                identification = self.identifier.update(self.previous_command, y)
            else:
                excited = self.excitation.update(y - self.previous_noise_mean, reference)
                identification = self.identifier.update(self.previous_command, y, excited)
            self.previous_noise_mean = identification.noise_mean
            self.excited_samples += excited
            if not math.isfinite(sum(identification.a.tolist()) + sum(identification.b.tolist())):
                reason = "model_not_finite"
                identification = None
        if stuck and not reason:  # (the samples still go to the identifier, as the others)
            reason = "measurement_stuck"

        model_changed = True
        events = identification.events if identification is not None else ()
        abrupt = bool(events) or (settings.use_direction_change and direction_change)
        covariance_reset = False
        if abrupt:
            self.samples_since_reset = 0
            if settings.use_covariance_reset:
                self.core.kalman.reset_covariance()
                covariance_reset = True
            if settings.reset_identifier_on_change and identification is not None:
                self.identifier.reset_covariance()
            if settings.use_transient_supervision:
                self.transient_remaining = settings.transient_samples
        in_transient = self.transient_remaining > 0
        if self.transient_remaining > 0:
            self.transient_remaining -= 1

        # Rate limit (a ramp after each reference step), then the smoothing of eq. 15.
        reference, future = self.ramp.step(reference, settings.prediction_horizon)
        smoothing = (settings.reference_smoothing == "always"
                     or (settings.reference_smoothing == "transient" and in_transient))
        if smoothing:
            self.smoothed_reference += settings.smoothing_coefficient * (
                reference - self.smoothed_reference)
            if not math.isfinite(self.smoothed_reference):  # a step whose size overflows
                self.smoothed_reference = reference  # (inf, then NaN for good)
            future = None
        else:
            self.smoothed_reference = reference
        u_s = self.smoothed_reference

        prediction_lost = False  # (the prediction of this sample was not finite)
        if identification is not None:
            order_changed = identification.order != self._model.order
            if order_changed:
                self.core.kalman.change_order(identification.order)
            # The identifier holds its models while it does not adapt: then the model, and
            # with it the law, is the last sample's.
            model_changed = excited or restored or order_changed or self.sample == 0
            if model_changed:
                a, self.model_projected = identification.a, False
                if settings.pole_projection_radius > 0.0 and not arx_is_stable(
                        a, settings.max_spectral_radius):
                    projected = project_poles(a, settings.pole_projection_radius,
                                              settings.pole_projection_limit)
                    if projected is not None:
                        a, self.model_projected = projected, True
                self._model = arx_to_state_space(a, identification.b, settings.sample_time_s)
            y_centred = y - identification.noise_mean if settings.use_noise_mean else y
            if settings.prediction_error_ratio > 0.0:
                weight = 1.0 / settings.prediction_error_window
                error = y_centred - self.predicted_next
                power = self.prediction_error_power + weight * (
                    error * error - self.prediction_error_power)
                output = self.output_power + weight * (y_centred * y_centred - self.output_power)
                # A prediction that is not finite (a law on an overflowing model) would keep
                # inf in the average (NaN at the next error: inf - inf) or NaN, with which
                # the test below never fires again: that sample is unreliable, and the
                # averages restart from 0.
                prediction_lost = not (math.isfinite(power) and math.isfinite(output))
                self.prediction_error_power = power if math.isfinite(power) else 0.0
                self.output_power = output if math.isfinite(output) else 0.0
            estimate = self.core.kalman.measurement_update(self._model, y_centred).state
        else:
            estimate = self.core.kalman.state

        model = self._model
        if settings.weight_scaling_gain > 0.0 and math.isfinite(reference_command):
            if reference_command != self.previous_reference:  # a step of the program
                self.core.weight = scaled_weight(model, settings)
            self.previous_reference = float(reference_command)
        floor = self.speed_guard.floor(reference_command, u_s)
        guard = None
        if settings.speed_guard_planned and not smoothing:
            settled_in = None if future is None else self.ramp.remaining  # a ramp runs
            guard = self.speed_guard.window(settings.control_horizon, settled_in)
        v, predict, model_stable, loop_radius = 0.0, None, None, math.nan
        if not reason:
            v, predict, model_stable, loop_radius, reason = self.core.compute(
                model, u_s if future is None else future, check_stability=settings.use_fallback,
                model_changed=model_changed, guard=guard)
        if settings.use_fallback and not reason:
            informative = self.excited_samples if self.excitation is not None else self.sample
            if informative < settings.min_samples_after_cold_start:
                reason = "cold_start"
            elif in_transient:
                reason = "transient"
        fade = 1.0  # quiet_fade_samples: the law's output fades out as the dead zone begins
        # quiet_control_ratio: outside the window the law still acts while the output
        # vibrates (a disturbance in a dwell), without adapting the models.
        vibrating = (settings.quiet_control_ratio > 0.0 and self.excitation is not None
                     and self.excitation.power  # (r * r: r ** 2 raised OverflowError at 1e155)
                     > settings.quiet_control_ratio * settings.quiet_control_ratio
                     * self.excitation.floor)
        if not reason and not excited and not vibrating and not settings.control_when_quiet:
            if self.fade > 0:
                fade = self.fade / (settings.quiet_fade_samples + 1)
                self.fade -= 1
            else:
                reason = "quiet"
        elif (excited or vibrating) and usable:  # (a bad sample tells nothing)
            self.fade = settings.quiet_fade_samples
        if (not reason and settings.prediction_error_ratio > 0.0
                and (prediction_lost or self.prediction_error_power > settings.prediction_error_ratio
                     * max(self.output_power, settings.measurement_noise))):
            reason = "prediction_unreliable"
        if reason:
            v = 0.0
        v *= fade
        predicted = predict(v) if predict is not None else np.zeros(0)
        self.predicted_next = float(predicted[0]) if predicted.size else 0.0
        command, correction = self.core.apply(model, u_s, v, floor)
        # StepRecord.speed_guard: the clip acted, or a plan within the guard was applied.
        if self.core.clipped:
            speed_guard = 2
        else:
            speed_guard = 1 if self.core.planned and predict is not None and not reason else 0

        self.previous_command = command
        self.sample += 1
        self.samples_since_reset += 1
        self.last_record = StepRecord(
            sample=self.sample - 1, command_v=command, correction_v=correction,
            law_output_v=v, smoothed_reference_v=u_s, order=model.order,
            a=model.A[:, 0], b=model.B, state=estimate, predicted_outputs=predicted,
            residual=identification.residual if identification is not None else math.nan,
            noise_mean=identification.noise_mean if identification is not None else math.nan,
            identifiable=identification.identifiable if identification is not None else False,
            detector_events=tuple(event.name for event in events),
            detector_statistics=dict(identification.statistics) if identification is not None else {},
            abrupt_change=abrupt, direction_change=direction_change,
            covariance_reset=covariance_reset, in_transient=in_transient,
            model_stable=model_stable, closed_loop_spectral_radius=loop_radius,
            fallback_reason=reason, excited=excited, speed_guard=speed_guard,
            carriage_direction=carriage, model_regime=self.regime, models_restored=bool(restored),
            model_projected=self.model_projected, control_weight=self.core.weight,
            tested_order=_tested_order(identification),
            model_position=(math.nan if self.position is None
                            else self.position * settings.position_memory_step))
        return command


def _bad_sample(y, settings):
    """The fallback reason of a sample the controller must not use, or "": NaN or inf, or
    beyond the A/D's range (one absurd sample would otherwise stay in eq. 11's mean and
    the models for good)."""
    if not math.isfinite(y):
        return "measurement_not_finite"
    if abs(y) > settings.measurement_limit_v:
        return "measurement_out_of_range"
    return ""


def _tested_order(identification):
    """The F-test's order of an identifier step (nan without one)."""
    if identification is None:
        return math.nan
    tested = identification.tested_order
    return float(identification.order if tested is None else tested)


class FixedModelController:
    """Predictive control with one given ARX model: the non-adaptive baseline.

    The same Kalman filter, washout and law as :class:`AdaptiveController`,
    without identification or supervision (except the never-NaN guard and the
    stability fallback, which is checked once for the fixed model).

    Parameters
    ----------
    a, b : array_like, shape (n,)
        The ARX(n, n-1) model (project sign convention).
    settings : ControllerSettings, optional
        Only the Kalman, law, washout and limit fields are used.
    noise_mean_v : float, optional
        Output offset removed before state estimation [V].

    Raises
    ------
    ValueError
        If the model or `noise_mean_v` is not finite or the lengths are inconsistent.
    """

    def __init__(self, a, b, settings=PAPER, noise_mean_v=0.0):
        self.settings = settings
        self.model = arx_to_state_space(a, b, settings.sample_time_s)
        self.noise_mean_v = float(noise_mean_v)
        if not math.isfinite(self.noise_mean_v):  # (nan: every state estimate nan)
            raise ValueError(f"FixedModelController: noise_mean_v must be a finite number [V], "
                             f"got {noise_mean_v!r}")
        self.core = PredictiveCore(settings, self.model.order)
        self.sample = 0
        self.last_record = None
        self._unstable_reason = None  # decided at the first sample
        self.stuck = StuckMeasurement(settings.stuck_samples, settings.stuck_offset_v)

    def step(self, y_sample, reference_command, direction=0.0, arm_extension=None):
        """One sample; see :meth:`AdaptiveController.step` (direction and arm_extension
        are ignored)."""
        reference = float(reference_command) if math.isfinite(reference_command) else 0.0
        y = float(y_sample)
        reason = _bad_sample(y, self.settings)
        stuck = self.stuck.update(y, self.noise_mean_v)
        v, predict, model_stable, loop_radius = 0.0, None, None, math.nan
        estimate = self.core.kalman.state
        if not reason:
            estimate = self.core.kalman.measurement_update(self.model, y - self.noise_mean_v).state
            first = self._unstable_reason is None
            v, predict, model_stable, loop_radius, reason = self.core.compute(
                self.model, reference, check_stability=first, model_changed=first)
            if first:
                self._unstable_reason = reason
            elif self._unstable_reason:
                reason = self._unstable_reason
            if stuck and not reason:
                reason = "measurement_stuck"
        if reason:
            v = 0.0
        predicted = predict(v) if predict is not None else np.zeros(0)
        command, correction = self.core.apply(self.model, reference, v)
        self.sample += 1
        self.last_record = StepRecord(
            sample=self.sample - 1, command_v=command, correction_v=correction,
            law_output_v=v, smoothed_reference_v=reference, order=self.model.order,
            a=self.model.A[:, 0], b=self.model.B, state=estimate, predicted_outputs=predicted,
            residual=math.nan, noise_mean=self.noise_mean_v, identifiable=True,
            detector_events=(), detector_statistics={}, abrupt_change=False,
            direction_change=False, covariance_reset=False, in_transient=False,
            model_stable=model_stable, closed_loop_spectral_radius=loop_radius,
            fallback_reason=reason, control_weight=self.core.weight)
        return command
