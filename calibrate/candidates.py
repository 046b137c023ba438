"""Fit each candidate effect to the residual of the current model, without re-simulating.

Each candidate predicts the change ``delta(theta)`` its effect would make to the
simulated output, from signals of the current replay; the fit minimises
``|r - delta(theta)|^2`` (``r`` the residual, measured minus simulated) with
:func:`scipy.optimize.least_squares` or closed-form least squares. The predictions:

* ``sensor_offset_drift``: ``offset + drift * t`` (linear), ``t`` from the replay's start
  (the lead-in's, when there is one).
* ``sensor_gain``: ``gain_error * (y_sim - zero)`` (linear), ``zero`` the model's output at rest.
* ``command_delay``: ``y_sim(t - delay) - y_sim(t)``, cubic-spline interpolation of the
  simulated output (exact for a time-invariant model started at rest).
* ``coulomb_friction``: ``force * s_F`` with ``s_F`` the change of the output when a
  1 N friction effect is added (one extra replay); when that explains at least 0.5 % of
  the residual, solved by Gauss-Newton on re-simulations at the estimate, the slope the
  secant through the last two forces, until the step is below :data:`FRICTION_TOLERANCE`
  of the force (the response is not quite proportional to the force: the servo's current
  limit, the linear zone).
* ``backlash``: the change of the command the play operator makes, convolved with the
  model's step responses (one per direction of travel, two short replays; linear
  superposition).
* ``missing_mode``: ``gain * mode_response(v_sim; frequency, damping_ratio)``, the same
  discrete filter the effect slave runs; frequency started at the residual's spectral
  maxima, direction 0, +1 and -1 each tried, the gain solved linearly (variable projection).

Standard errors come from the Jacobian at the optimum, ``cov = s^2 (J^T J)^-1``, with
``s^2`` the residual variance inflated by the residual's integrated autocorrelation time;
the loop recomputes them with the final residual (the Jacobian of the fit, the residual
of the final model), so an effect found early is not charged with what was found later.
Which candidate is kept, and whether, is decided after re-simulating
(:mod:`cmmvib.calibrate.loop`).
"""

from dataclasses import dataclass, field

import numpy as np
import scipy.interpolate
import scipy.ndimage
import scipy.optimize
import scipy.signal

from cmmvib.calibrate.diagnostics import effective_samples, spectrum
from cmmvib.calibrate.effects import (EFFECT_TYPES, backlash_command, mode_filter,
                                      travel_direction, validate_effect)
from cmmvib.calibrate.replay import replay

__all__ = ["CANDIDATES", "REFITTABLE", "PLAUSIBLE_GAIN_ERROR", "EDGE_FRACTION", "CandidateFit", "NotFitted", "FitContext",
           "fit_candidate", "edge_note", "mode_is_event_locked", "standard_errors"]

#: The candidate effects, in the order they are tried.
CANDIDATES = ("sensor_offset_drift", "sensor_gain", "command_delay", "coulomb_friction",
              "backlash", "missing_mode")
#: The candidates that refit an effect of the same name already in the scenario: the fit
#: of the change composes exactly with it (offsets and drifts add; gains about the same
#: zero multiply; delays add; Coulomb forces with the same velocity band add). A second
#: backlash in series or a second mode is another model, not a refit: those are not tried.
REFITTABLE = ("sensor_offset_drift", "sensor_gain", "command_delay", "coulomb_friction")
#: Search ranges.
MAX_DELAY_S = 0.2
MAX_GAP_M = 0.01
MODE_FREQUENCY_RANGE_HZ = (2.0, 150.0)
MODE_DAMPING_RANGE = (0.002, 0.2)
MODE_SEARCH_HALF_WIDTH_HZ = 1.5
#: A sensor gain error beyond this, either way, is noted as implausible for an
#: accelerometer's sensitivity (calibrated to a few %): units, or a stand-in for another error.
PLAUSIBLE_GAIN_ERROR = 0.5
#: A fitted value within this share of its search range from one of its ends is "at the
#: edge": the best value may lie beyond, and it gets a note saying so (:func:`edge_note`).
EDGE_FRACTION = 1e-3
#: Number of spectral maxima tried as starting frequencies of a missing mode.
MODE_STARTS = 3
#: At most this many re-simulations to settle the friction force (see ``_fit_friction``) ...
FRICTION_ITERATIONS = 8
#: ... until the Gauss-Newton step is below this share of the force.
FRICTION_TOLERANCE = 1e-3
#: ... done only when the 1 N sensitivity explains at least this share of the residual.
FRICTION_REFINE_SHARE = 0.005
#: Quiet time the event-lock check of a missing mode needs [s].
QUIET_MIN_S = 0.5
#: Length of the step responses used for backlash [s] (the ringing has decayed to < 1 %).
STEP_RESPONSE_S = 4.0


class NotFitted(ValueError):
    """A candidate that has nothing to fit in this residual, or no valid fit; the message
    says why (the loop lists it in the round's table)."""


@dataclass
class CandidateFit:
    """A fitted candidate.

    Attributes
    ----------
    name : str
    parameters : dict
        Every parameter of the effect (fitted and fixed).
    standard_errors : dict
        Fitted parameter -> standard error.
    delta : numpy.ndarray
        Predicted change of the simulated output [V].
    rss : float
        Sum of squares of ``r - delta``.
    notes : list of str
    jacobian : numpy.ndarray
        d delta / d (fitted parameters), one column each, for :func:`standard_errors`.
    """

    name: str
    parameters: dict
    standard_errors: dict
    delta: np.ndarray = field(repr=False)
    rss: float = 0.0
    notes: list = field(default_factory=list)
    jacobian: np.ndarray = field(default=None, repr=False)

    @property
    def fitted_count(self):
        """Number of fitted parameters."""
        return len(EFFECT_TYPES[self.name].fitted)


@dataclass
class FitContext:
    """What the candidate fits use: the data, the current model and its replay.

    Attributes
    ----------
    scenario : Scenario
    effects : list of (name, parameters)
        The effects already in the model.
    time_s, measured, command : numpy.ndarray
    simulated, velocity, position : numpy.ndarray
        The current replay.
    cache : dict
        Sensitivities shared between rounds.
    refit : dict
        Candidate name -> the parameters of the effect of that name in the model, for the
        :data:`REFITTABLE` candidates that refit it (their fit is the effect's new total).
    program_shift_s : float
        The data's steps after the program's [s]: every replay plays the motion program
        (the arm extension) that much later (:func:`~cmmvib.calibrate.replay.replay`).
    lead_in : numpy.ndarray or None
        The program's command before the data (:func:`~cmmvib.calibrate.program.lead_in`),
        replayed before the data's own.
    lead_simulated : numpy.ndarray or None
        The current model's output over :attr:`lead_in` [V]
        (:attr:`~cmmvib.calibrate.replay.ReplayResult.lead_accel`): the model's history
        before the data's first sample.
    """

    scenario: object
    effects: list
    time_s: np.ndarray
    measured: np.ndarray
    command: np.ndarray
    simulated: np.ndarray
    velocity: np.ndarray
    position: np.ndarray
    cache: dict = field(default_factory=dict, repr=False)
    refit: dict = field(default_factory=dict)
    program_shift_s: float = 0.0
    lead_in: np.ndarray = None
    lead_simulated: np.ndarray = None

    def replay(self, effects, command=None):
        """The replay of ``command`` through the model with ``effects``; by default the
        data's, after the program's command before it (:attr:`lead_in`)."""
        if command is None:
            return replay(self.scenario, self.command, effects,
                          program_shift_s=self.program_shift_s, lead_in=self.lead_in)
        return replay(self.scenario, command, effects, program_shift_s=self.program_shift_s)

    def with_effect(self, name, parameters):
        """The model's effects with ``name`` set to ``parameters``: in place of the one
        being refitted, else added at the end."""
        if name in self.refit:
            return [(n, dict(parameters) if n == name else p) for n, p in self.effects]
        return self.effects + [(name, dict(parameters))]

    @property
    def residual(self):
        return self.measured - self.simulated

    @property
    def step_s(self):
        return self.scenario.controller_step_ns * 1e-9

    def _dynamic_effects(self):
        # the effects that change the mechanics; sensor effects only transform the output
        return tuple((name, tuple(sorted(p.items()))) for name, p in self.effects
                     if EFFECT_TYPES[name].kind != "sensor")

    def friction_parameters(self, force):
        """The Coulomb friction effect with a total ``force`` [N] (the refitted one's
        velocity band when there is one)."""
        return {**self.refit.get("coulomb_friction", {}), "force": float(force)}

    def friction_sensitivity(self):
        """Change of the output for 1 N more Coulomb friction (one replay): an added 1 N
        effect, or 1 N more on the one being refitted.

        Kept in :attr:`cache` while only sensor effects are added (they change this
        sensitivity little; a friction candidate that is tried is re-simulated anyway).
        """
        key = ("friction", self._dynamic_effects())
        if key not in self.cache:
            base = self.refit.get("coulomb_friction", {}).get("force", 0.0)
            with_friction = self.replay(self.with_effect("coulomb_friction",
                                                         self.friction_parameters(base + 1.0)))
            self.cache[key] = with_friction.accel - self.simulated
        return self.cache[key]

    def step_responses(self):
        """Output change per volt of command jump, from rest, moving +X (key 1.0) and -X (key -1.0).

        From replays of a +1 V and a -1 V step (the model with its effects); the -X one is
        negated so that both are per +1 V of jump.
        """
        key = ("steps", self._dynamic_effects())
        if key not in self.cache:
            n = min(self.command.size, int(round(STEP_RESPONSE_S / self.step_s)))
            zero = self.replay(self.effects, np.zeros(n)).accel
            out = {}
            for sign in (1.0, -1.0):
                out[sign] = sign * (self.replay(self.effects, np.full(n, sign)).accel - zero)
            self.cache[key] = out
        return self.cache[key]


def standard_errors(jacobian, residual):
    """Standard errors from a Jacobian (columns: parameters) and a residual.

    ``cov = s^2 (J^T J)^-1`` with ``s^2 = |r|^2 / (N - p)`` times ``N / N_eff`` (the
    residual's integrated autocorrelation time, :func:`~cmmvib.calibrate.diagnostics.effective_samples`).
    """
    n, p = jacobian.shape
    inflation = n / effective_samples(residual)
    sigma2 = float(np.sum(residual ** 2)) / max(n - p, 1) * inflation
    try:
        cov = np.linalg.inv(jacobian.T @ jacobian) * sigma2
    except np.linalg.LinAlgError:
        return [float("inf")] * p
    return [float(np.sqrt(max(c, 0.0))) for c in np.diag(cov)]


def edge_note(name, parameter, value, low, high, ends=("low", "high"), range_text=None):
    """A note when ``value`` ends at an end of its search range ``[low, high]``, else None.

    Parameters
    ----------
    name, parameter : str
        The effect and its parameter (for the unit).
    value, low, high : float
    ends : tuple, optional
        Which ends count: a physical limit (no delay, no gap) is not a search limit.
    range_text : str, optional
        How the range was chosen, when it is not fixed.

    Returns
    -------
    str or None
        "at the edge of its search range: ...", saying which end, the range, and that
        the value is not a found one.
    """
    unit = EFFECT_TYPES[name].units[parameter]
    unit = "" if unit == "1" else unit
    tolerance = EDGE_FRACTION * (high - low)
    at = [end for end, bound in (("low", low), ("high", high))
          if end in ends and abs(value - bound) <= tolerance]
    if not at:
        return None
    where = range_text or f"[{low:g}, {high:g}] {unit}".rstrip()
    return (f"at the edge of its search range: {parameter} = {value:.4g}{' ' + unit if unit else ''} is the "
            f"{'lowest' if at[0] == 'low' else 'highest'} value tried ({where}); the best value "
            "may lie beyond, or the effect stands in for something else: this is not a "
            "found value")


def _linear(ctx, name, columns, keys, extra=None):
    r = ctx.residual
    x = np.column_stack(columns)
    beta, *_ = np.linalg.lstsq(x, r, rcond=None)
    delta = x @ beta
    se = standard_errors(x, r - delta)
    params = validate_effect(name, {**(extra or {}), **dict(zip(keys, map(float, beta)))})
    return CandidateFit(name, params, dict(zip(keys, se)), delta, float(np.sum((r - delta) ** 2)),
                        jacobian=x)


def _fit_offset_drift(ctx):
    # at the effect's time, the replay's: from the lead-in's start (the program's) when the
    # data start within the program (fitted at the data's own, offset + drift t was
    # replayed drift times the lead-in's length off: 0.03 V + 0.004 V/s cut at 4 s came out
    # as 0.0458 V, the data's offset at their start, and fitted 89.7 %; now 0.0295 V, 96.8 %)
    t = ctx.time_s + (0 if ctx.lead_in is None else len(ctx.lead_in)) * ctx.step_s
    prior = ctx.refit.get("sensor_offset_drift")
    if prior is None:
        return _linear(ctx, "sensor_offset_drift", [np.ones_like(t), t], ["offset", "drift"])
    change = _linear(ctx, "sensor_offset_drift", [np.ones_like(t), t], ["offset", "drift"])
    change.parameters = validate_effect("sensor_offset_drift", {
        key: prior[key] + change.parameters[key] for key in ("offset", "drift")})  # (they add)
    return change


def rest_level(ctx):
    """The model's output at rest: its mean before the command first changes (the sensor's
    offset), 0 when there is no rest (fewer than 20 samples of it).

    With a lead-in (:attr:`FitContext.lead_in`) the command and the output are the
    lead-in's and the data's: a recording that starts within the program has its rest
    before the program's first move. From the data alone the rest was the mean of the
    move or the dwell they start in: 0.0506 V in a move, 0.0493 V in the ringing after a
    stop, where the model rests at 0.0500 V.
    """
    command, simulated = ctx.command, ctx.simulated
    lead = getattr(ctx, "lead_in", None)
    lead_simulated = getattr(ctx, "lead_simulated", None)
    if lead is not None and len(lead) and lead_simulated is not None \
            and len(lead_simulated) == len(lead):
        command, simulated = np.r_[lead, command], np.r_[lead_simulated, simulated]
    moving = np.flatnonzero(command != command[0])
    rest = simulated[: moving[0] if moving.size else simulated.size]
    return float(np.mean(rest)) if rest.size >= 20 else 0.0


def _gain_notes(gain_error):
    if abs(gain_error) <= PLAUSIBLE_GAIN_ERROR:
        return []
    return [f"implausible as a sensitivity error: {100 * gain_error:+.4g} % (an accelerometer is "
            "calibrated to a few %); check the data's units and the plant's "
            "accelerometer_sensitivity, or what else this gain stands in for"]


def _fit_gain(ctx):
    # about the output at rest: a sensitivity error scales what is measured, not the offset
    prior = ctx.refit.get("sensor_gain")
    zero = rest_level(ctx) if prior is None else prior["zero"]  # (a refit keeps its zero)
    x = ctx.simulated - zero
    xx = float(np.dot(x, x))
    if xx == 0.0:
        raise NotFitted("the model's output does not move from its rest level: no gain to fit")
    change = float(np.dot(x, ctx.residual)) / xx
    if change <= -1.0:  # (checked before validate_effect, which would raise)
        raise NotFitted(f"the best gain is {1.0 + change:.3g} (gain_error {change:.3g}): "
                        "not a sensitivity error, which keeps the sign; the measured signal "
                        "moves against the model's")
    if prior is None:
        fit = _linear(ctx, "sensor_gain", [x], ["gain_error"], extra={"zero": zero})
        fit.notes += _gain_notes(fit.parameters["gain_error"])
        return fit
    # zero + (1 + c)(y_s - zero) with y_s = zero + (1 + g)(y - zero): the gains multiply,
    # g' = (1 + g)(1 + c) - 1, and d(output)/dg' = (y_s - zero) / (1 + g)
    scale = 1.0 + prior["gain_error"]
    column = (x / scale).reshape(-1, 1)
    delta = change * x
    r = ctx.residual - delta
    params = validate_effect("sensor_gain", {"zero": zero, "gain_error": scale * (1.0 + change) - 1.0})
    return CandidateFit("sensor_gain", params,
                        {"gain_error": standard_errors(column, r)[0]}, delta,
                        float(np.dot(r, r)), _gain_notes(params["gain_error"]), jacobian=column)


def _fit_friction(ctx):
    # in total forces: the model has `base` (0, or the force of the effect being refitted)
    base = ctx.refit.get("coulomb_friction", {}).get("force", 0.0)
    s = ctx.friction_sensitivity()  # the change for base + 1 N
    if not np.any(s):
        raise NotFitted("a friction force changes nothing in the replay (the carriage does not move)")
    r = ctx.residual
    force = base + float(np.dot(s, r) / np.dot(s, s))
    notes = []
    jacobian = s
    negative = ("the best friction force is negative (less friction than modelled); clipped at 0"
                if not base else "the best friction force is negative; clipped at 0")
    if force <= 0.0:
        notes.append(negative)
        force, delta = 0.0, -base * s
    elif np.sum((r - (force - base) * s) ** 2) > (1.0 - FRICTION_REFINE_SHARE) * np.sum(r ** 2):
        delta = (force - base) * s  # explains too little to be worth the re-simulations
    else:
        # The response is not proportional to the force (the servo's current limit, the
        # linear zone): Gauss-Newton on the re-simulated change, with the slope the secant
        # through the last two forces (base and base + 1 N to start with), until the step
        # is below FRICTION_TOLERANCE of the force; the last step is applied (to first order).
        last_force, last_delta = base + 1.0, s
        for _ in range(FRICTION_ITERATIONS):
            d = ctx.replay(ctx.with_effect(
                "coulomb_friction", ctx.friction_parameters(force))).accel - ctx.simulated
            if force != last_force:
                jacobian = (d - last_delta) / (force - last_force)
            jj = float(np.dot(jacobian, jacobian))
            step = float(np.dot(jacobian, r - d)) / jj if jj > 0 else 0.0
            last_force, last_delta = force, d
            if force + step <= 0.0:
                notes.append(negative)
                force, delta = 0.0, d - force * jacobian
                break
            force += step
            delta = d + step * jacobian
            if abs(step) <= FRICTION_TOLERANCE * force:
                break
        else:
            notes.append(f"the friction force had not settled after {FRICTION_ITERATIONS} "
                         f"re-simulations (last step {step:+.3g} N)")
    se = standard_errors(jacobian.reshape(-1, 1), r - delta)
    params = validate_effect("coulomb_friction", ctx.friction_parameters(force))
    return CandidateFit("coulomb_friction", params, {"force": se[0]}, delta,
                        float(np.sum((r - delta) ** 2)), notes, jacobian.reshape(-1, 1))


def _fit_delay(ctx):
    t, y, r = ctx.time_s, ctx.simulated, ctx.residual
    spline = scipy.interpolate.CubicSpline(t, y)
    # the change `tau` of the delay; a refit's total (prior + tau) stays in [0, MAX_DELAY_S]
    prior = ctx.refit.get("command_delay", {}).get("delay", 0.0)

    def delta(tau):
        return spline(np.clip(t - tau, t[0], t[-1])) - y

    def cost(tau):
        d = r - delta(tau)
        return float(np.dot(d, d))

    # a quarter sample's grid over the range, its cost taken at every fourth point (a
    # sample: the cost's valleys are the ringing's 67 ms wide) and then about the best of
    # those: over 0-200 ms the 321 spline evaluations took 0.61 s on 60 s of data, 4 times
    # those over 0-50 ms, in every round; now 89, the same delay found
    grid = np.arange(-prior, MAX_DELAY_S - prior + 1e-12, ctx.step_s / 4)
    costs = np.full(grid.size, np.inf)
    coarse = np.unique(np.r_[np.arange(0, grid.size, 4), grid.size - 1])
    for j in coarse:
        costs[j] = cost(grid[j])
    around = int(coarse[np.argmin(costs[coarse])])
    for j in range(max(around - 4, 0), min(around + 5, grid.size)):
        if not np.isfinite(costs[j]):
            costs[j] = cost(grid[j])
    best = int(np.argmin(costs))
    low, high = grid[max(best - 1, 0)], grid[min(best + 1, grid.size - 1)]
    if high > low:
        tau = float(scipy.optimize.minimize_scalar(cost, bounds=(low, high), method="bounded",
                                                   options={"xatol": 1e-6}).x)
    else:
        tau = float(grid[best])
    d = delta(tau)
    jac = -spline(np.clip(t - tau, t[0], t[-1]), 1).reshape(-1, 1)
    se = standard_errors(jac, r - d)
    total = min(max(prior + tau, 0.0), MAX_DELAY_S)  # (delays add; rounding kept in range)
    note = edge_note("command_delay", "delay", total, 0.0, MAX_DELAY_S, ends=("high",),
                     range_text=f"0 to {MAX_DELAY_S * 1e3:g} ms, MAX_DELAY_S")
    return CandidateFit("command_delay", validate_effect("command_delay", {"delay": total}),
                        {"delay": se[0]}, d, cost(tau), [note] if note else [], jacobian=jac)


def _commanded_direction(u):
    """+1/-1 per sample: the sign of the last non-zero command (+1 before any)."""
    sign = np.sign(u)
    idx = np.flatnonzero(sign)
    out = np.ones(u.size)
    if idx.size:
        filled = np.maximum.accumulate(np.where(sign != 0, np.arange(u.size), -1))
        out = np.where(filled >= 0, sign[np.maximum(filled, 0)], 1.0)
    return out


def _fit_backlash(ctx):
    # over the lead-in and the data, the data's part kept: the direction and the play's
    # state at the data's first sample are the lead-in's (a recording that starts in the
    # dwell after a -X move was fitted with the play engaged for -X at its start, i.e.
    # initial_side -1, which the calibrated scenario then had at the program's start)
    lead = np.zeros(0) if ctx.lead_in is None else np.asarray(ctx.lead_in, dtype=float)
    u, r = np.r_[lead, ctx.command], ctx.residual
    n, m = u.size, lead.size
    steps = ctx.step_responses()
    direction = _commanded_direction(u)
    speed = ctx.scenario.motion.speed_per_volt
    if not np.any(ctx.command):
        raise NotFitted("the command is 0 throughout: no reversal for a backlash")

    def delta(gap, side):
        du = backlash_command(u, ctx.step_s, gap, speed, side) - u
        jumps = np.diff(du, prepend=0.0)
        out = np.zeros(n)
        for sign, response in steps.items():
            part = jumps * (direction == sign)
            if np.any(part):
                out += scipy.signal.fftconvolve(part, response)[:n]
        return out[m:]

    # the side the play starts on only matters until the first reversal: when the lead-in
    # has reversed, both leave the play where it is at the data's start, and the data
    # cannot tell them apart; the default (+1) is kept
    sides = (1.0, -1.0)
    if m:
        half, scale = 0.5 * MAX_GAP_M, speed * ctx.step_s  # (reversed at the widest gap: at all)
        ends = [-side * half + scale * np.sum(backlash_command(lead, ctx.step_s, MAX_GAP_M, speed, side))
                for side in sides]
        if abs(ends[0] - ends[1]) <= 1e-9 * MAX_GAP_M:
            sides = (1.0,)
    best = None
    for side in sides:
        def cost(gap, side=side):
            d = r - delta(gap, side)
            return float(np.dot(d, d))

        grid = np.linspace(0.0, MAX_GAP_M, 41)
        costs = [cost(g) for g in grid]
        k = int(np.argmin(costs))
        low, high = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
        result = scipy.optimize.minimize_scalar(cost, bounds=(low, high), method="bounded",
                                                options={"xatol": 1e-7})
        gap = float(result.x)
        value = cost(gap)
        if best is None or value < best[0]:
            best = (value, gap, side)
    value, gap, side = best
    d = delta(gap, side)
    h = max(gap * 1e-3, 1e-7)
    jac = ((delta(gap + h, side) - delta(max(gap - h, 0.0), side)) / (gap + h - max(gap - h, 0.0)))
    se = standard_errors(jac.reshape(-1, 1), r - d)
    params = validate_effect("backlash", {"gap": gap, "initial_side": side})
    note = edge_note("backlash", "gap", gap, 0.0, MAX_GAP_M, ends=("high",),
                     range_text=f"0 to {MAX_GAP_M * 1e3:g} mm, MAX_GAP_M")
    return CandidateFit("backlash", params, {"gap": se[0]}, d, value, [note] if note else [],
                        jacobian=jac.reshape(-1, 1))


def _mode_basis(ctx, direction, threshold):
    v = ctx.velocity
    accel = np.diff(v, prepend=v[0]) / ctx.step_s
    if direction:
        accel = accel * (travel_direction(v, threshold) == direction)
    return accel


def _filter_settings(ctx):
    defaults = EFFECT_TYPES["missing_mode"].defaults
    params = ctx.scenario.plant.parameters
    return (float(params.get("antialias_cutoff", defaults["filter_cutoff"])),
            float(params.get("antialias_damping_ratio", defaults["filter_damping_ratio"])),
            float(params.get("direction_threshold", defaults["direction_threshold"])))


def _start_frequencies(ctx):
    f, psd, _ = spectrum(ctx.residual, 1.0 / ctx.step_s)
    low, high = MODE_FREQUENCY_RANGE_HZ
    index, _ = scipy.signal.find_peaks(psd)
    index = [i for i in index if low <= f[i] <= min(high, 0.45 / ctx.step_s)]
    index.sort(key=lambda i: -psd[i])
    return [float(f[i]) for i in index[:MODE_STARTS]]


def _fit_mode(ctx):
    r = ctx.residual
    cutoff, filter_zeta, threshold = _filter_settings(ctx)
    starts = _start_frequencies(ctx)
    if not starts:
        raise NotFitted(f"the residual's spectrum has no maximum between "
                        f"{MODE_FREQUENCY_RANGE_HZ[0]:g} and {MODE_FREQUENCY_RANGE_HZ[1]:g} Hz")
    best = None
    for direction in (0.0, 1.0, -1.0):
        accel = _mode_basis(ctx, direction, threshold)
        if not np.any(accel):
            continue

        def shape(theta, accel=accel):
            b, a = mode_filter(theta[0], theta[1], cutoff, filter_zeta, ctx.step_s)
            return scipy.signal.lfilter(b, a, accel)

        def residuals(theta, shape=shape):
            m = shape(theta)
            mm = float(np.dot(m, m))
            gain = float(np.dot(m, r)) / mm if mm > 0 else 0.0
            return r - gain * m

        for f0 in starts:
            lo = max(MODE_FREQUENCY_RANGE_HZ[0], f0 - MODE_SEARCH_HALF_WIDTH_HZ)
            hi = min(MODE_FREQUENCY_RANGE_HZ[1], f0 + MODE_SEARCH_HALF_WIDTH_HZ)
            result = scipy.optimize.least_squares(
                residuals, x0=[f0, 0.02], bounds=([lo, MODE_DAMPING_RANGE[0]],
                                                  [hi, MODE_DAMPING_RANGE[1]]),
                x_scale=[0.1, 0.005], diff_step=[1e-4, 1e-3])
            value = float(np.dot(result.fun, result.fun))
            if best is None or value < best[0]:
                best = (value, result.x.copy(), direction, shape, (f0, lo, hi))
    if best is None:
        raise NotFitted("the model's carriage does not accelerate: nothing drives a mode")
    value, theta, direction, shape, (f0, lo, hi) = best
    around = (f"{lo:g} to {hi:g} Hz: +-{MODE_SEARCH_HALF_WIDTH_HZ:g} Hz around the residual's "
              f"spectral maximum at {f0:.3g} Hz, within {MODE_FREQUENCY_RANGE_HZ[0]:g} to "
              f"{MODE_FREQUENCY_RANGE_HZ[1]:g} Hz")
    notes = [n for n in (
        edge_note("missing_mode", "frequency", float(theta[0]), lo, hi, range_text=around),
        edge_note("missing_mode", "damping_ratio", float(theta[1]), *MODE_DAMPING_RANGE,
                  range_text=f"{MODE_DAMPING_RANGE[0]:g} to {MODE_DAMPING_RANGE[1]:g}, "
                             "MODE_DAMPING_RANGE")) if n]
    m = shape(theta)
    gain = float(np.dot(m, r) / np.dot(m, m))
    d = gain * m
    # Jacobian of gain * m(f, zeta) in (f, zeta, gain), by central differences.
    cols = []
    for i, h in enumerate((1e-3 * theta[0], 1e-3 * theta[1])):
        up, down = theta.copy(), theta.copy()
        up[i] += h
        down[i] -= h
        cols.append(gain * (shape(up) - shape(down)) / (2 * h))
    cols.append(m)
    jacobian = np.column_stack(cols)
    se = standard_errors(jacobian, r - d)
    params = validate_effect("missing_mode", {
        "frequency": float(theta[0]), "damping_ratio": float(theta[1]), "gain": gain,
        "direction": direction, "filter_cutoff": cutoff, "filter_damping_ratio": filter_zeta,
        "direction_threshold": threshold})
    fit = CandidateFit("missing_mode", params,
                       {"frequency": se[0], "damping_ratio": se[1], "gain": se[2]}, d, value,
                       notes, jacobian=jacobian)
    return fit


def mode_is_event_locked(residual, mode_signal, fs, frequency_hz, quiet_fraction=0.05,
                         ratio_limit=0.5):
    """Whether the residual's content at a fitted mode's frequency comes with the mode's excitation.

    A structural mode driven by the carriage is silent while the carriage has been still
    long enough; a disturbance that is there all the time (a floor vibration, a
    sinusoidal pick-up) is not. The residual is band-passed around ``frequency_hz``
    (+-1.5 Hz, 4th-order Butterworth, zero phase); its RMS where the fitted mode's
    envelope (running maximum of its magnitude over 1.5 periods) is below
    ``quiet_fraction`` of its peak must be below ``ratio_limit`` times its RMS where the
    envelope is above 20 % of the peak. The rest before the first move is always quiet.

    Returns
    -------
    (bool, float)
        The verdict and the ratio (NaN when there are fewer than :data:`QUIET_MIN_S` of
        quiet samples: then the verdict is True, the check cannot tell).
    """
    nyquist = 0.5 * fs
    low = max(0.1, frequency_hz - 1.5) / nyquist
    high = min(frequency_hz + 1.5, 0.95 * nyquist) / nyquist
    sos = scipy.signal.butter(4, [low, high], btype="bandpass", output="sos")
    band = scipy.signal.sosfiltfilt(sos, residual)
    period = max(3, int(round(1.5 * fs / frequency_hz)))
    envelope = scipy.ndimage.maximum_filter1d(np.abs(mode_signal), size=period)
    peak = float(envelope.max()) if envelope.size else 0.0
    if peak <= 0:
        return False, float("inf")
    quiet = envelope < quiet_fraction * peak
    active = envelope > 0.2 * peak
    if np.count_nonzero(quiet) < max(QUIET_MIN_S * fs, 4 * period) or not np.any(active):
        return True, float("nan")
    ratio = float(np.sqrt(np.mean(band[quiet] ** 2)) / np.sqrt(np.mean(band[active] ** 2)))
    return ratio < ratio_limit, ratio


_FITTERS = {
    "sensor_offset_drift": _fit_offset_drift,
    "sensor_gain": _fit_gain,
    "command_delay": _fit_delay,
    "coulomb_friction": _fit_friction,
    "backlash": _fit_backlash,
    "missing_mode": _fit_mode,
}


def fit_candidate(name, ctx):
    """Fit candidate ``name`` (one of :data:`CANDIDATES`) to the residual of ``ctx``.

    Returns
    -------
    CandidateFit

    Raises
    ------
    NotFitted
        The candidate does not apply (nothing it could explain) or has no valid fit (a
        sensor gain that would change the sign); the message says why.
    """
    return _FITTERS[name](ctx)
