"""Settings of the supervisory adaptive controller, with every default in one place.

The :data:`PAPER` preset holds the values of Shi & Ni, section 3.3 (the
experiment's parameters). :data:`TUNED` starts from them and changes what the
simulated plant needs; each change is explained in ``docs/controller.md``.
Values that the paper does not give (Kalman noise levels, P_s, CUSUM
threshold h, washout corner, transient length) are our choices and are marked
*not in the paper* below.

Use :func:`preset` to get a preset by name and :func:`dataclasses.replace` to
change single fields.
"""

import dataclasses
import math
import numbers
import sys

__all__ = [
    "ControllerSettings",
    "PAPER",
    "TUNED",
    "PRESETS",
    "preset",
]


@dataclasses.dataclass(frozen=True)
class ControllerSettings:
    """All parameters of :class:`cmmvib.controller.adaptive.AdaptiveController`.

    Parameters
    ----------
    sample_rate_hz : float
        Controller sampling rate [Hz] (paper: 400).
    initial_order : int
        Model order used at cold start (paper: 2).
    max_order : int
        Largest ARX order of the candidate set, n_max (paper: 8).
    forgetting_factor : float
        Forgetting factor of the on-line identification (paper: 0.99).
    order_window : int
        Receding window N of the order F-test [samples] (paper: 120).
    order_confidence : float
        Confidence level of the order F-test (paper: 0.99).
    order_change_count : int
        N_f: consecutive agreeing F-tests before a new order is accepted (paper: 3).
    identifier_initial_covariance : float
        rho of D(0) = rho I, the initial covariance of the identifier (*not in the paper*: 1e4).
    identifier_covariance_limit : float
        Identifiability bound of the identifier: estimation freezes while an
        update would push a D entry above it (*not in the paper*: 1e10).
    detector_warmup : int
        Samples after start or a reset during which the abrupt-change
        detectors raise no alarm (*not in the paper*: 120).
    reset_identifier_on_change : bool
        Also re-open the identifier (D = rho I) on an abrupt change (*not in
        the paper*, which resets only the Kalman covariance; off in ``paper``).
    control_order_floor : int
        The controller uses the model of order max(F-test order, floor), at most
        max_order (*not in the paper*; 1 in ``paper``: the F-test's order as is; 16 in
        ``tuned``, so that the tuned preset with a lower max_order uses its highest).
    prediction_horizon : int
        N_p of equations 8-10 (paper: 4).
    control_weight : float
        R of equation 10 (paper: 0.05) [1/V^2 relative to the output in V].
    control_horizon : int
        N_u, the number of future moves the law optimises together (1 <= N_u <=
        N_p). 1 is equation 10 (later moves zero, as in eq. 8); N_u > 1 is the
        generalised predictive form (not in the paper).
    excitation_ratio : float
        Dead zone of adaptation (not in the paper; 0 = off): the identifier
        updates only while the output RMS over about ``excitation_window``
        samples exceeds this multiple of the noise RMS measured at rest, or
        just after the reference moved by more than ``excitation_input_step``
        [V]. Outside, the models are kept instead of being refitted to noise.
        See :class:`cmmvib.ident.supervision.ExcitationDetector`.
    excitation_window : int
        Samples of the short-time output power of the dead zone.
    excitation_input_step : float
        Reference change that counts as excitation [V].
    excitation_hold_samples : int
        Samples counted as excited after such a reference change (0: the
        ``excitation_window``). With ``excitation_ratio`` 0 and a hold > 0 the
        identifier adapts only in that window after each motion event (the
        tuned preset: 200 samples, 0.5 s), never in between, where the loop's
        own noise would otherwise make the models drift.
    model_memory : bool
        Keep one identified model per direction of motion (from the motion
        program; not in the paper): when a move ends (or reverses), the
        identifier's models are saved under its direction; when a move starts,
        the models last identified in that direction, if any, are restored, so
        that it starts on a model of its own direction instead of on the model
        of the previous move. At a stop the models go on (but see
        ``rest_direction_lag_s``).
    rest_direction_lag_s : float
        With ``model_memory``, schedule the models at rest as well (*not in the
        paper*; 0: off). After a stop the servo's overshoot and the correction's
        return move the carriage, and the plant's direction-dependent modes follow
        the carriage's direction, not the motion program's (0 at rest). The
        controller estimates that direction from the commands it sent, through a
        first-order lag of this time constant [s] (the servo's), and at rest
        keeps one set of models per estimated direction; each move still starts
        from the models of the end of its direction's last move.
    rest_direction_threshold_v : float
        The lagged command beyond which the carriage counts as moving in a
        direction [V] (sticky in between; 0.02 V = 1 mm/s with the built-in
        servo's 0.05 m/s per V, the plant's threshold).
    position_memory_step : float
        With ``model_memory``, keep the models per arm position as well (*not in the
        paper*; 0: off, one memory for every position). The motion program knows the
        arm's extension; positions are grouped in bins of this width (in extension
        units, 0..1), and each bin has its own models per direction. When the arm
        moves to another bin, the models of the old one are not restored there: the
        identifier goes on from the models it has and learns the new position's, and
        a return to a bin restores the models last identified in it. Without this, a
        move after the arm moved started from its direction's models of the old
        position.
    rest_direction_switches : int
        With ``rest_direction_lag_s``: how often a rest may change to the other
        direction's models (*not in the paper*; 0: no limit). The servo's overshoot
        at a stop turns the carriage once; later turns come from the correction
        itself, and following them closes a loop (the law moves the carriage, the
        models change, the law changes) that made the carriage creep at rest. 1
        keeps the first turn only.
    prediction_error_ratio : float
        Closed-loop prediction supervision (not in the paper; 0 = off): no
        control (fallback ``prediction_unreliable``) while the mean square of
        the one-step prediction error y(k) - y(k|k-1), over about
        ``prediction_error_window`` samples, exceeds this multiple of the mean
        square of the output, or of ``measurement_noise`` where that is larger
        (errors at the level of the noise the Kalman filter is told to expect say
        nothing of the model; note that raising ``measurement_noise`` to lower the
        filter's gain also raises this floor): the model no longer predicts what
        the loop does. A prediction that is not finite makes its error a fallback
        (prediction_unreliable) and restarts both averages from 0.
    prediction_error_window : int
        Samples of those two averages.
    control_when_quiet : bool
        With the dead zone on: False gives no correction while the output is
        not excited (fallback ``quiet``); True controls at every sample.
    quiet_fade_samples : int
        With ``control_when_quiet`` False: over this many samples after the output
        stops being excited, the law's output is scaled down linearly to zero
        before the fallback ``quiet`` takes over (*not in the paper*; 0: at once).
        Cut at once, the law's last output is a step of the correction, which
        kicks the arm as a small move would. Every excited sample starts the fade
        afresh; the washout goes on returning what it holds.
    quiet_control_ratio : float
        With ``control_when_quiet`` False: outside the adaptation window the law
        still acts while the short-time RMS of the output (the dead zone's, over
        ``excitation_window`` samples) exceeds this multiple of its noise floor, so
        that a disturbance in a dwell is corrected; the models are not adapted then
        (*not in the paper*; 0: off, both presets). Use it with the fade: cut at
        once, the law's own kick switched it on again.
    detector_window_before : int
        N_1 of the variance F-test of eqs. 12-13 [samples] (paper: 50).
    detector_window_after : int
        N_2 of eqs. 12-13 [samples] (paper: 50).
    detector_f_threshold : float
        F_alpha of the variance F-test (paper: 2.73).
    cusum_shift : float
        Delta of the CUSUM of eq. 14, in residual units [V] (paper: 0.1).
    cusum_threshold : float
        h of the CUSUM (*not in the paper*: 5 Delta).
    smoothing_coefficient : float
        a_s of the reference smoothing of eq. 15 (paper: 0.95).
    reference_smoothing : str
        When eq. 15 applies: ``"transient"`` (only during a model transient,
        as the paper's section 3.2), ``"always"`` or ``"off"``.
    speed_guard_s : float
        Time-to-speed guard (*not in the paper*; 0: off): from this time after a step
        of the reference on [s], the correction never withholds more than
        `speed_guard_fraction` of the step (it is clipped; the washout then counts the
        correction actually sent, so the travel stays exact).
    speed_guard_fraction : float
        The most of a step the correction may withhold after `speed_guard_s` (0.03).
    speed_guard_stop_s : float
        The guard's delay after a stop (a step to a zero reference) [s], when it
        differs from `speed_guard_s`, which then applies to starts only (*not in the
        paper*; 0: the same as `speed_guard_s`). Ignored when the guard is off.
    speed_guard_from_step : bool
        Count the guard's delay from the motion program's step (*not in the paper*;
        both presets: false, from when the reference sent, ramped by `reference_ramp_s`
        or smoothed, stops changing). With a ramp, the ramp then runs inside the delay,
        so the guard still holds the move to its time: docs/controller.md, "Tried in
        session 17".
    weight_scaling_gain : float
        R scaled by the model's authority (*not in the paper*; 0: off). At each step of
        the reference, R becomes ``control_weight * max(weight_scaling_floor, g^T g /
        weight_scaling_gain)``, with g the first `weight_scaling_markov` Markov parameters
        of the plant model then (its response to the command), until the next step: the
        law's balance between vibration and command no longer follows the plant's gain,
        so a weaker servo gets a bolder law. Set it to the g^T g of the plant for which
        `control_weight` was chosen.
    weight_scaling_markov : int
        Number of Markov parameters in that g (4: the servo's quick response, 10 ms).
    weight_scaling_floor : float
        The least factor on R (0: none): how bold the scaled law may get.
    speed_guard_planned : bool
        The law's plan respects the guard in advance, as bounds on the correction
        of its later moves, instead of meeting it as a clip when the time comes
        (*not in the paper*). Only in the samples before the guard takes effect,
        and only with a plan of several moves (``control_horizon`` > 1), the washout
        on and no reference smoothing (eq. 15) in force; otherwise the clip alone.
    reference_ramp_s : float
        Rate limit of the reference (*not in the paper*; 0: off): each step of
        the motion program's reference becomes a linear ramp of this duration
        [s], whose values over the horizon the law knows in advance.
    transient_samples : int
        Length of the model transient after a reset [samples]: no control,
        reference smoothed (*not in the paper*: 20, i.e. 50 ms).
    min_samples_after_cold_start : int
        Samples before control is allowed after a cold start (*not in the
        paper*: 120, one order-test window). With the excitation dead zone on,
        only informative (excited) samples count.
    covariance_reset : float
        P_s of the Kalman covariance reset P = P_s I (*not in the paper*: 1.0).
    process_noise : float
        Kalman process-noise variance q of Q = q I [V^2] (*not in the paper*).
    measurement_noise : float
        Kalman measurement-noise variance r [V^2] (*not in the paper*).
    washout_corner_hz : float
        Corner frequency of the first-order high-pass (washout) through which
        the control correction reaches the velocity command [Hz]; 0 turns the
        washout off (*not in the paper*: 2 Hz, see docs/controller.md).
    travel_weight : float
        q >= 0 (*not in the paper*; 0: off, both presets): the law's cost also
        counts q times the squared washout state over the horizon, i.e. the travel
        the correction holds back. It trades J for less overshoot at the stops
        (docs/controller.md, "The overshoot at the stops").
    max_spectral_radius : float
        The identified model and the predicted closed loop must have a
        spectral radius below this value, or the controller falls back to no
        control (1.0: stability itself).
    pole_projection_radius : float
        0 (off, both presets) or the radius, below `max_spectral_radius`, onto which
        the poles of an unstable identified model are moved along their angles
        before the Kalman filter and the law use it (*not in the paper*, whose
        rule is the fallback): a lightly damped mode's estimate from closed-loop
        noise can cross the unit circle. The model's poles beyond
        `pole_projection_limit` still give the fallback ``model_unstable``.
    pole_projection_limit : float
        The largest pole magnitude that is projected (> 1).
    dac_limit_v : float
        D/A range: the total command is clipped to +-dac_limit_v [V].
    measurement_limit_v : float
        A/D range [V]: a sample beyond +-measurement_limit_v cannot come from the A/D and is
        not used, like a NaN (fallback ``measurement_out_of_range``; *not in the paper*).
    max_correction_v : float
        Limit of the control correction itself [V] (*not in the paper*).
    stuck_samples : int
        A measurement that repeats exactly over this many samples in a row, more than
        ``stuck_offset_v`` from the output's rest level, is a stuck sensor (or one at the
        A/D's rail): no new control (fallback ``measurement_stuck``) until it moves (*not
        in the paper*; both presets 40, 0.1 s at 400 Hz; 0: off; the rest of the
        supervision goes on as before).
    stuck_offset_v : float
        [V]; the rest level is the noise mean (eq. 11) when the value began to repeat: a
        quiet sensor or a noise-free simulation repeats that level itself (both presets 0.1).
    use_order_rule, use_noise_mean, use_identifiability, use_variance_test, \
use_cusum, use_direction_change, use_transient_supervision, \
use_covariance_reset, use_fallback : bool
        Switches of the supervisory rules (all on in both presets); the
        ablation ``adaptive_no_supervision`` turns all of them off.
    """

    sample_rate_hz: float = 400.0
    initial_order: int = 2
    max_order: int = 8
    forgetting_factor: float = 0.99
    order_window: int = 120
    order_confidence: float = 0.99
    order_change_count: int = 3
    identifier_initial_covariance: float = 1.0e4
    identifier_covariance_limit: float = 1.0e10
    detector_warmup: int = 120
    reset_identifier_on_change: bool = False
    control_order_floor: int = 1
    prediction_horizon: int = 4
    control_weight: float = 0.05
    control_horizon: int = 1
    excitation_ratio: float = 0.0
    excitation_window: int = 20
    excitation_input_step: float = 0.05
    excitation_hold_samples: int = 0
    control_when_quiet: bool = True
    quiet_fade_samples: int = 0
    quiet_control_ratio: float = 0.0
    model_memory: bool = False
    rest_direction_lag_s: float = 0.0
    rest_direction_threshold_v: float = 0.02
    rest_direction_switches: int = 0
    position_memory_step: float = 0.0
    prediction_error_ratio: float = 0.0
    prediction_error_window: int = 20
    detector_window_before: int = 50
    detector_window_after: int = 50
    detector_f_threshold: float = 2.73
    cusum_shift: float = 0.1
    cusum_threshold: float = 0.5
    smoothing_coefficient: float = 0.95
    reference_smoothing: str = "transient"
    reference_ramp_s: float = 0.0
    speed_guard_s: float = 0.0
    speed_guard_fraction: float = 0.03
    speed_guard_stop_s: float = 0.0
    speed_guard_from_step: bool = False
    weight_scaling_gain: float = 0.0
    weight_scaling_markov: int = 4
    weight_scaling_floor: float = 0.0
    speed_guard_planned: bool = False
    transient_samples: int = 20
    min_samples_after_cold_start: int = 120
    covariance_reset: float = 1.0
    process_noise: float = 1.0e-2
    measurement_noise: float = 1.0e-4
    washout_corner_hz: float = 2.0
    travel_weight: float = 0.0
    max_spectral_radius: float = 1.0
    pole_projection_radius: float = 0.0
    pole_projection_limit: float = 1.05
    dac_limit_v: float = 10.0
    measurement_limit_v: float = 10.0
    max_correction_v: float = 5.0
    stuck_samples: int = 40
    stuck_offset_v: float = 0.1
    use_order_rule: bool = True
    use_noise_mean: bool = True
    use_identifiability: bool = True
    use_variance_test: bool = True
    use_cusum: bool = True
    use_direction_change: bool = True
    use_transient_supervision: bool = True
    use_covariance_reset: bool = True
    use_fallback: bool = True

    def __post_init__(self):
        # Every field of the type it is declared with: a bool a bool (not "false"), an int
        # an integer (not 4.5 or nan), a float a finite number.
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if field.type is bool:
                ok, expected = isinstance(value, bool), "true or false"
            elif field.type is int:
                ok, expected = isinstance(value, numbers.Integral) and not isinstance(value, bool), "an integer"
            elif field.type is float:
                ok = (isinstance(value, numbers.Real) and not isinstance(value, bool)
                      and _is_finite(value))
                expected = "a finite number"
            else:
                ok, expected = isinstance(value, field.type), f"a {field.type.__name__}"
            if not ok:
                raise ValueError(f"controller setting '{field.name}' must be {expected}, got {value!r}")
        _positive = ("sample_rate_hz", "identifier_initial_covariance", "control_weight",
                     "detector_f_threshold", "cusum_shift", "cusum_threshold",
                     "covariance_reset", "process_noise", "measurement_noise",
                     "max_spectral_radius", "dac_limit_v", "measurement_limit_v", "max_correction_v")
        for name in _positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"controller setting '{name}' must be a positive finite "
                                 f"number, got {value!r}")
        if not (isinstance(self.max_order, int) and not isinstance(self.max_order, bool)
                and self.max_order >= 1):
            raise ValueError("controller setting 'max_order' must be an integer >= 1, "
                             f"got {self.max_order!r}")
        if not 1 <= self.initial_order <= self.max_order:
            raise ValueError(f"controller setting 'initial_order' must be in 1..max_order="
                             f"{self.max_order}, got {self.initial_order!r}")
        radius, limit = self.pole_projection_radius, self.pole_projection_limit
        if not (isinstance(radius, (int, float)) and not isinstance(radius, bool)
                and (radius == 0.0 or 0.0 < radius < self.max_spectral_radius)):
            raise ValueError("controller setting 'pole_projection_radius' must be 0 (off) or in "
                             f"(0, max_spectral_radius = {self.max_spectral_radius}), got {radius!r}")
        if not (isinstance(limit, (int, float)) and not isinstance(limit, bool)
                and math.isfinite(limit) and limit > 1.0):
            raise ValueError("controller setting 'pole_projection_limit' must be a number > 1, "
                             f"got {limit!r}")
        if not 0.0 < self.forgetting_factor <= 1.0:
            raise ValueError("controller setting 'forgetting_factor' must be in (0, 1], "
                             f"got {self.forgetting_factor!r}")
        if not 0.0 < self.order_confidence < 1.0:
            raise ValueError("controller setting 'order_confidence' must be in (0, 1), "
                             f"got {self.order_confidence!r}")
        if not 0.0 < self.smoothing_coefficient <= 1.0:
            raise ValueError("controller setting 'smoothing_coefficient' (a_s) must be in "
                             f"(0, 1], got {self.smoothing_coefficient!r}")
        if self.reference_smoothing not in ("transient", "always", "off"):
            raise ValueError("controller setting 'reference_smoothing' must be 'transient', "
                             f"'always' or 'off', got {self.reference_smoothing!r}")
        if not (math.isfinite(self.speed_guard_s) and self.speed_guard_s >= 0.0):
            raise ValueError("controller setting 'speed_guard_s' must be >= 0 (0: off), "
                             f"got {self.speed_guard_s!r}")
        for name, zero in (("weight_scaling_gain", "off"), ("weight_scaling_floor", "none"),
                           ("speed_guard_stop_s", "as 'speed_guard_s'")):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool)
                    and math.isfinite(value) and value >= 0.0):
                raise ValueError(f"controller setting '{name}' must be a finite number >= 0 "
                                 f"(0: {zero}), got {value!r}")
        markov = self.weight_scaling_markov
        if not (isinstance(markov, int) and not isinstance(markov, bool) and markov >= 1):
            raise ValueError("controller setting 'weight_scaling_markov' must be an integer "
                             f">= 1, got {markov!r}")
        if not 0.0 <= self.speed_guard_fraction < 1.0:
            raise ValueError("controller setting 'speed_guard_fraction' must be in [0, 1), "
                             f"got {self.speed_guard_fraction!r}")
        if not (math.isfinite(self.rest_direction_lag_s) and self.rest_direction_lag_s >= 0.0):
            raise ValueError("controller setting 'rest_direction_lag_s' must be >= 0 (0: off), "
                             f"got {self.rest_direction_lag_s!r}")
        if not (math.isfinite(self.position_memory_step) and self.position_memory_step >= 0.0):
            raise ValueError("controller setting 'position_memory_step' must be >= 0 (0: off), "
                             f"got {self.position_memory_step!r}")
        if not (math.isfinite(self.rest_direction_threshold_v)
                and self.rest_direction_threshold_v > 0.0):
            raise ValueError("controller setting 'rest_direction_threshold_v' must be > 0, "
                             f"got {self.rest_direction_threshold_v!r}")
        if not (math.isfinite(self.reference_ramp_s) and self.reference_ramp_s >= 0.0):
            raise ValueError("controller setting 'reference_ramp_s' must be >= 0 (0: off), "
                             f"got {self.reference_ramp_s!r}")
        for name in ("reference_ramp_s", "speed_guard_s", "speed_guard_stop_s"):
            # counted in samples (an int): a duration whose count overflows is none
            if not math.isfinite(getattr(self, name) / self.sample_time_s):
                raise ValueError(f"controller setting '{name}' must be at most "
                                 f"{sys.float_info.max * self.sample_time_s:.3g} s (a finite number "
                                 f"of samples at {self.sample_rate_hz!r} Hz), got "
                                 f"{getattr(self, name)!r}")
        if not (math.isfinite(self.travel_weight) and self.travel_weight >= 0.0):
            raise ValueError("controller setting 'travel_weight' must be >= 0 (0: off), "
                             f"got {self.travel_weight!r}")
        if not 0.0 <= self.washout_corner_hz < self.sample_rate_hz / 2:
            raise ValueError("controller setting 'washout_corner_hz' must be in "
                             f"[0, Nyquist), got {self.washout_corner_hz!r}")
        for name in ("prediction_horizon", "order_window", "order_change_count",
                     "detector_window_before", "detector_window_after"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"controller setting '{name}' must be an integer >= 1, "
                                 f"got {getattr(self, name)!r}")
        switches = self.rest_direction_switches
        if switches < 0:  # (an integer: checked with every field's type above)
            raise ValueError("controller setting 'rest_direction_switches' must be an integer "
                             f">= 0 (0: no limit), got {self.rest_direction_switches!r}")
        ratio = self.quiet_control_ratio
        if not (ratio == 0.0 or ratio > 1.0):
            raise ValueError("controller setting 'quiet_control_ratio' must be 0 (off) or > 1, "
                             f"got {ratio!r}")
        stuck = self.stuck_samples
        if stuck < 0 or stuck == 1:
            raise ValueError("controller setting 'stuck_samples' must be 0 (off) or an integer >= 2, "
                             f"got {stuck!r}")
        if not self.stuck_offset_v >= 0.0:
            raise ValueError("controller setting 'stuck_offset_v' must be a number >= 0 [V], "
                             f"got {self.stuck_offset_v!r}")
        fade = self.quiet_fade_samples
        if fade < 0:
            raise ValueError("controller setting 'quiet_fade_samples' must be an integer >= 0 "
                             f"(0: no fade), got {fade!r}")
        if int(self.excitation_hold_samples) < 0:
            raise ValueError("controller setting 'excitation_hold_samples' must be an integer "
                             f">= 0, got {self.excitation_hold_samples!r}")
        if self.excitation_ratio != 0.0 and not self.excitation_ratio > 1.0:
            raise ValueError("controller setting 'excitation_ratio' must be 0 (off) or > 1, "
                             f"got {self.excitation_ratio!r}")
        if int(self.excitation_window) < 1:
            raise ValueError("controller setting 'excitation_window' must be an integer >= 1, "
                             f"got {self.excitation_window!r}")
        if not (math.isfinite(self.prediction_error_ratio) and self.prediction_error_ratio >= 0.0):
            raise ValueError("controller setting 'prediction_error_ratio' must be >= 0 (0: off), "
                             f"got {self.prediction_error_ratio!r}")
        if int(self.prediction_error_window) < 1:
            raise ValueError("controller setting 'prediction_error_window' must be an integer "
                             f">= 1, got {self.prediction_error_window!r}")
        if not 1 <= int(self.control_horizon) <= int(self.prediction_horizon):
            raise ValueError("controller setting 'control_horizon' (N_u) must be in "
                             f"1..prediction_horizon = {self.prediction_horizon}, "
                             f"got {self.control_horizon!r}")
        for name in ("transient_samples", "min_samples_after_cold_start", "detector_warmup"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"controller setting '{name}' must be an integer >= 0, "
                                 f"got {getattr(self, name)!r}")
        if not self.control_order_floor >= 1:  # (above max_order: max_order, the identifier's highest)
            raise ValueError("controller setting 'control_order_floor' must be an integer >= 1, "
                             f"got {self.control_order_floor!r}")
        if not self.max_spectral_radius <= 1.0:
            raise ValueError("controller setting 'max_spectral_radius' must be in (0, 1] (a model or "
                             "predicted loop with a pole beyond it is not used), got "
                             f"{self.max_spectral_radius!r}")
        if not self.excitation_input_step >= 0.0:
            raise ValueError("controller setting 'excitation_input_step' must be >= 0 [V], "
                             f"got {self.excitation_input_step!r}")
        # What the identifier refuses, named by the field here (not by the identifier's own).
        from cmmvib.controller.identifier_adapter import identifier_settings

        identifier_settings(self)

    @property
    def sample_time_s(self):
        """Sampling interval [s]."""
        return 1.0 / self.sample_rate_hz

    def without_supervision(self):
        """These settings with every supervisory rule switched off (the ablation)."""
        return dataclasses.replace(
            self, use_order_rule=False, use_noise_mean=False, use_identifiability=False,
            use_variance_test=False, use_cusum=False, use_direction_change=False,
            use_transient_supervision=False, use_covariance_reset=False,
            use_fallback=False, reference_smoothing="off",
            reset_identifier_on_change=False, excitation_ratio=0.0, excitation_hold_samples=0,
            model_memory=False,
            prediction_error_ratio=0.0, speed_guard_s=0.0)


def _is_finite(value):
    """math.isfinite, False for an integer too large for a float (math.isfinite raises
    OverflowError for 10**400, e.g. a YAML literal of 400 digits)."""
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


#: The parameters of the paper's experiment (section 3.3).
PAPER = ControllerSettings()

#: Tuned on the FMU plant of ``scenarios/paper_table2_cycles.yaml`` (the table and the reasons,
#: each measured: docs/controller.md "Presets" and docs/results.md): models up to order 16 with
#: slower forgetting, 0.998 (the plant is an ARX(16): at the paper's order 8 a noise-free fit
#: of its step response is 56-71 % off, docs/model_order.py), control with the full order-16
#: model (the F-test's order drops to 1 in quiet stretches), no control-free transient after a
#: direction change, a plan of N_u = N_p = 20 moves (50 ms, the whole speed change) with R =
#: 0.025 (J against the time to speed, which must stay before the ZV shaper's), adaptation only
#: in the 0.5 s after each motion event (without a dead zone the models are refitted to noise
#: in every dwell and each move starts on a wrong model), and control only there too
#: (controlling on at rest fed the sensor noise back: after the J(s) window the accelerometer
#: RMS was 1.4-4.5 times the noise, the arm's deflection 3-9 um rms, more than behind ZV at the
#: stops; the law fades out over 0.1 s, since cut at once its last output kicked the arm: cut,
#: one seed's stop(+X) at extension 0.5 settled only 51 % sooner, faded 95 %), one model per
#: direction of motion, and at rest per direction of the carriage, which the servo's overshoot
#: turns at each stop (one turn per rest: more made it creep, measured while it still
#: controlled at rest), and per arm position (bins of 0.1 of the extension: a move after the
#: arm moved started on the old position's models), less Kalman gain (less sensor noise fed
#: back), the closed-loop prediction supervision as a safety net and the time-to-speed guard
#: (with a stiffer servo the law held the move back past ZV's time), which the plan respects in
#: advance.
TUNED = dataclasses.replace(PAPER, max_order=16, control_order_floor=16,
                            forgetting_factor=0.998, transient_samples=0,
                            control_weight=0.025, prediction_horizon=20, control_horizon=20,
                            excitation_hold_samples=200, control_when_quiet=False,
                            quiet_fade_samples=40, prediction_error_ratio=2.0,
                            model_memory=True, measurement_noise=4.0e-4, speed_guard_s=0.03,
                            speed_guard_planned=True, rest_direction_lag_s=0.005,
                            rest_direction_switches=1, position_memory_step=0.1)

PRESETS = {"paper": PAPER, "tuned": TUNED}


def preset(name):
    """Return the settings preset called `name`.

    Parameters
    ----------
    name : str
        ``"paper"`` or ``"tuned"``.

    Returns
    -------
    ControllerSettings

    Raises
    ------
    ValueError
        If `name` is not a known preset; the message lists the known ones.
    """
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown controller preset {name!r}; known presets: "
                         f"{', '.join(sorted(PRESETS))}") from None
