"""The measured command against the scenario's motion program: its steps, found in the data.

The replay is driven by the measured command, so the model sees what the machine was
sent; but the scenario's motion program still says what the data should be (its events
label the J(s) table, its moves set the arm extension), and a command that does not
follow it is a data problem that no effect can explain: a command logged in mV is 1000
times the program's, an inverted sign moves the carriage the other way.

:func:`command_steps` finds the steps of the measured command (reference plus control: a
controller may add large, fast corrections after an event, a ramp or a shaper may spread
a step over tens of ms); :func:`program_steps` lists those of the program;
:func:`check_command` matches them in order from the program's step where they fit (a
recording may start within the program), refuses a command whose steps are the
program's times a clear factor (:data:`SCALE_TOLERANCE`) or of the opposite sign, and
returns the events at the data's times, labelled by the program's when they match, with
warnings when they do not.
"""

from dataclasses import dataclass, field

import numpy as np

from cmmvib.cosim.errors import DataError

__all__ = ["SCALE_TOLERANCE", "STEP_TIME_TOLERANCE_S", "STEP_THRESHOLD", "LEVEL_WINDOW_S", "ProgramStep", "CommandStep", "CommandCheck",
           "program_steps", "lead_in", "command_steps", "check_command"]

#: A command whose steps are the program's times a factor outside
#: ``[1 / SCALE_TOLERANCE, SCALE_TOLERANCE]`` is refused (units, or another program).
SCALE_TOLERANCE = 1.25
#: A step found within this of the program's event (moved by the steps' common shift) is
#: taken to be there [s]: a controller's correction or a ramp blurs a step's first sample.
STEP_TIME_TOLERANCE_S = 0.025
#: A departure of this share of the program's smallest step (scaled by the data's size)
#: can be a step: below half, so that a ZV shaper's halves of the smallest step are found
#: (and joined into one step) rather than sitting on the threshold.
STEP_THRESHOLD = 0.4
#: Window over which the level after a candidate step is taken (its median) [s]; shorter
#: when the program has shorter moves or dwells (a quarter of the shortest).
LEVEL_WINDOW_S = 0.1


@dataclass(frozen=True)
class ProgramStep:
    """A step of the program's reference command: one or more events at one time.

    Attributes
    ----------
    time_s : float
    before_v, after_v : float
        The reference just before and from the step on [V].
    events : tuple of MotionEvent
        The program's events at that time (a stop and the next start when there is no dwell).
    """

    time_s: float
    before_v: float
    after_v: float
    events: tuple

    @property
    def jump_v(self):
        return self.after_v - self.before_v

    @property
    def label(self):
        return "+".join(e.label for e in self.events)


@dataclass(frozen=True)
class CommandStep:
    """A step found in the measured command.

    Attributes
    ----------
    index : int
        Its first sample.
    time_s : float
        ``index * step`` [s].
    before_v, after_v : float
        The command's level (median) over the segments before and after it [V].
    """

    index: int
    time_s: float
    before_v: float
    after_v: float

    @property
    def jump_v(self):
        return self.after_v - self.before_v


@dataclass
class CommandCheck:
    """What :func:`check_command` found.

    Attributes
    ----------
    steps : list of CommandStep
    program : list of ProgramStep
        The program's steps (all of them; the data may end before some).
    events : list of dict
        The events for J(s) per event (:func:`cmmvib.cosim.metrics.compute_metrics`), at
        the data's step times: when matched, the program's event plus the common shift
        (or the step's own time when it is more than :data:`STEP_TIME_TOLERANCE_S` from
        that), labelled by the program's; otherwise the data's own steps ("step N").
    matched : bool
        The data's steps are the program's, in order (signs and sizes within
        :data:`SCALE_TOLERANCE`).
    scale : float or None
        Median ratio of the data's step sizes to the program's (NaN without steps).
    shift_s : float or None
        Median time of the data's steps after the program's [s], a whole number of
        samples, when matched; 0 when it is within the steps' own scatter about it (the
        median absolute deviation).
    warnings : list of str
    """

    steps: list
    program: list
    events: list = field(default_factory=list)
    matched: bool = False
    scale: float = float("nan")
    shift_s: float = None
    warnings: list = field(default_factory=list)


def program_steps(motion):
    """The steps of the program's reference command, in time order (events at one time merged).

    Parameters
    ----------
    motion : MotionProgram

    Returns
    -------
    list of ProgramStep
        Steps whose before and after levels are equal (a stop and a start of the same
        command with no dwell) are left out: nothing in the command shows them.
    """
    segments = motion.segments()

    def level(time_ns, just_before):
        total = 0.0
        for start, stop, _, move in segments:
            inside = (start < time_ns <= stop) if just_before else (start <= time_ns < stop)
            if inside:
                total += move.direction * move.command_v
        return total

    by_time = {}
    for event in motion.events():
        by_time.setdefault(event.time_ns, []).append(event)
    out = []
    for time_ns in sorted(by_time):
        before, after = level(time_ns, True), level(time_ns, False)
        if after != before:
            out.append(ProgramStep(time_ns / 1e9, before, after, tuple(by_time[time_ns])))
    return out


def lead_in(motion, start_s, step_s):
    """The program's reference command before a recording that starts at program time
    ``start_s`` [s]: one value per controller sample, from the program's start up to
    ``start_s`` (empty when that is the start).

    Replayed first (:func:`~cmmvib.calibrate.replay.replay`'s ``lead_in``), it brings the
    model to the recording's first sample in the state the machine was in: moving, or in a
    dwell with what is left of the last stop's ringing and the servo's hold against
    friction, which lasts through the next move too. Replayed from rest instead, 8 N of
    friction came out as 13.8 N from a recording that starts in a dwell, 70.7 N from one
    that starts in a move, and one that starts in the -X move was refused as an inverted
    sensor (the replay's start pulse, which the data does not hold); from the start of the
    move before the recording only, as 14.1 N from that one. The command before the
    recording is the program's, not the machine's (a controller's corrections, a shaper
    are not in it).
    """
    n = int(round(start_s / step_s))
    if n <= 0:
        return np.zeros(0)
    t = np.arange(n) * step_s
    command = np.zeros(n)
    for p in program_steps(motion):  # the level from each step on
        command[t >= p.time_s - 1e-9] = p.after_v
    return command


def _shortest_segment_s(motion):
    lengths = [motion.initial_rest_s] + [x for m in motion.moves for x in (m.duration_s, m.dwell_s)]
    lengths = [x for x in lengths if x > 0]
    return min(lengths) if lengths else LEVEL_WINDOW_S


def command_steps(command, step_s, threshold_v, window):
    """Find the steps of a measured command.

    A sample that departs from the current level (the median of the segment's recent
    samples) by more than ``threshold_v`` is a step when the median of the ``window``
    samples from it is also that far from the level (a controller's correction, however
    large, that returns is not a step); while the median of each next ``window`` samples
    moves on the same way by more than half ``threshold_v`` (a shaper's later treads, a ramp
    longer than the window), it is the same step. The step starts at the earliest sample
    of the run of samples before it that depart already by more than 5 % of the step in
    its direction, gaps of up to 2 samples allowed, at most ``4 window`` back, and then
    over those that depart by more than the level's noise (:func:`_first_departure`) (a
    ramp, a shaper's staircase, a correction that comes with it; a controller's correction
    at rest, in both directions, is not such a run). The levels before and after are the
    medians of the segments between steps, over their later half (after a controller's
    transient).

    Parameters
    ----------
    command : numpy.ndarray
        [V], one value per controller sample.
    step_s : float
        The controller step [s].
    threshold_v : float
        Smallest departure that can be a step [V] (:data:`STEP_THRESHOLD` of the smallest
        step expected).
    window : int
        Samples over which the level after a candidate step is taken.

    Returns
    -------
    list of CommandStep
    """
    u = np.asarray(command, dtype=float)
    n = u.size
    window = max(int(window), 1)
    if n < 2 or threshold_v <= 0:
        return []
    starts = []
    level = float(np.median(u[:window]))  # the current segment's level, refreshed as it goes
    settled, refreshed = 0, 0  # where the current segment's samples count for its level
    k = 1
    while k < n:
        if k - refreshed >= window and k - settled >= window:
            level = float(np.median(u[max(settled, k - 4 * window):k]))
            refreshed = k
        if abs(u[k] - level) > threshold_v:
            after = float(np.median(u[k:k + window]))
            if abs(after - level) > threshold_v:
                # a ramp or a shaper longer than the window goes on moving the same way:
                # one step, up to where the level holds (a ZV's second half 13 samples on,
                # a 0.1 s S-curve, in the 10-sample window of a program with 0.1 s dwells);
                # by half the threshold, so that what is left of a step never sits on it
                # (a 0.25 s ramp in 40-sample windows: 0.8 V on a threshold of 0.8 V)
                direction, end = np.sign(after - level), k + window
                while end < n:  # (the last window may be short: the data's end)
                    further = float(np.median(u[end:end + window]))
                    if direction * (further - after) <= 0.5 * threshold_v:
                        break
                    after, end = further, end + window
                # a ramp, a shaper or a controller's correction may spread the step: walk
                # back over the samples that depart already (gaps of up to 2 samples)
                size = abs(after - level)
                lowest = max(settled, k - 4 * window + 1, 1)
                start = k
                while True:
                    earlier = [j for j in (start - 1, start - 2, start - 3)
                               if j >= lowest and direction * (u[j] - level) > 0.05 * size]
                    if not earlier:
                        break
                    start = earlier[0]
                starts.append(_first_departure(u, start, level, direction, size, lowest, window, settled))
                level = after
                settled = refreshed = k = end
                continue
        k += 1
    bounds = [0] + starts + [n]
    levels = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        later = u[a + (b - a) // 2:b]
        levels.append(float(np.median(later)) if later.size else float(u[a]))
    return [CommandStep(s, round(s * step_s, 9), levels[i], levels[i + 1]) for i, s in enumerate(starts)]


def _first_departure(u, start, level, direction, size, lowest, reach, rest_from):
    """The first sample of a step whose run of samples departing by 5 % begins at
    ``start``: the walk goes on back over the samples that still depart from the level,
    in the step's direction, by more than the level's noise (4 times its robust standard
    deviation over the rest since ``rest_from`` (the previous step's end), at most 4
    ``reach`` or 120 samples back, up to ``reach`` samples before the run, or up to the run
    if those are too few; 1.5 times the code spacing of a logger's A/D where the
    rest sits between codes; at least 0.01 % of the step; gaps of up to 2 samples), to
    where the command leaves its rest. A departure in the step's direction that leads
    straight into it (a correction just before the event) is part of the step. A ramp's
    or an S-curve's first samples depart by less than 5 % (a 0.1 s linear ramp from the
    event was placed 7.5 ms late, a 0.2 s S-curve 22.5 ms); a jump, or a staircase's
    first tread, leaves from the level at once."""
    # the level's noise over the rest before the run, less its last reach samples (where
    # a long ramp's or S-curve's first samples may be) when at least 3 are left (a short
    # dwell): 4 robust standard deviations, and, where the rest sits between codes of a
    # logger's A/D (40 % of the samples one code up: a median deviation of 0), 1.5 times
    # the code spacing (a deviation that 10 % of the samples, and 3, share; a controller's
    # correction burst is a few scattered values, which the plain deviation would count)
    # (over the rest since the last step, 4 windows back as the walk or 120 samples where
    # that is more: 30 samples gave 1.0 mV for 2 mV of noise, and a 2-sigma sample walked
    # a step 3 early; not further back, where the tail of a controller's corrections
    # after the last step lifts the floor)
    first = max(min(max(rest_from, start - max(4 * int(reach), 120)), lowest - 1), 0)
    before = u[first:max(start - max(int(reach), 0), first)]
    if before.size < 3:
        before = u[first:start]
    floor = 1e-4 * size
    if before.size >= 3:
        deviation = np.abs(before - level)
        floor = max(floor, 4.0 * 1.4826 * float(np.median(deviation)))
        values, counts = np.unique(deviation[deviation > 0], return_counts=True)
        shared = values[counts >= max(3, 0.1 * deviation.size)]
        if shared.size:
            floor = max(floor, 1.5 * float(shared[0]))
    while True:
        earlier = [j for j in (start - 1, start - 2, start - 3)
                   if j >= lowest and direction * (u[j] - level) > floor]
        if not earlier:
            return start
        start = earlier[0]


def _event_dict(event, time_s):
    return {"time_s": time_s, "label": event.label, "kind": event.kind,
            "direction": event.direction, "move_index": event.move_index,
            "commanded_speed_m_per_s": event.commanded_speed_m_per_s,
            "duration_s": event.duration_s}


def _own_events(steps, speed_per_volt, end_s):
    """Events named after the data's own steps (when they do not follow the program)."""
    out = []
    for i, step in enumerate(steps):
        start = abs(step.after_v) > abs(step.before_v)
        moving = step.after_v if start else step.before_v
        direction = 1 if moving >= 0 else -1
        next_time = steps[i + 1].time_s if i + 1 < len(steps) else end_s
        out.append({"time_s": step.time_s, "label": f"step {i + 1} ({step.jump_v:+.3g} V)",
                    "kind": "start" if start else "stop", "direction": direction,
                    "move_index": i, "commanded_speed_m_per_s": moving * speed_per_volt,
                    "duration_s": next_time - step.time_s})
    return out


def _levels_match(step, program_step):
    """The data's levels before and after ``step`` are the program's (within 30 % of its
    jump: a stop(-X) from -2 V and a start(+X) from 0 V are both +2 V jumps)."""
    tolerance = 0.3 * abs(program_step.jump_v)
    return (abs(step.before_v - program_step.before_v) <= tolerance
            and abs(step.after_v - program_step.after_v) <= tolerance)


def _offset(steps, program):
    """Where in the program the data's first step is: the offset ``o`` at which the
    data's steps, paired in order with the program's from ``o`` on, all have the program's
    sign and size within :data:`SCALE_TOLERANCE` and its levels before and after
    (:func:`_levels_match`), and, past the first, whose time shifts agree (within twice
    :data:`STEP_TIME_TOLERANCE_S`); of several, the one whose time shifts agree best, then
    the smallest shift. 0 when none does (the refusals then name the first steps) or when the
    data has more steps than the program."""
    best = None
    for offset in range(max(len(program) - len(steps), 0) + 1):
        pairs = list(zip(steps, program[offset:]))
        if not all(1.0 / SCALE_TOLERANCE <= s.jump_v / p.jump_v <= SCALE_TOLERANCE
                   and _levels_match(s, p) for s, p in pairs):
            continue
        shifts = np.array([s.time_s - p.time_s for s, p in pairs])
        if offset and np.ptp(shifts) > 2 * STEP_TIME_TOLERANCE_S:
            continue  # (a recording that starts within the program has one common shift)
        # (to 1 us: the shifts of the cycles of a repeated program agree alike but for the
        # float's rounding, which chose among them, not the smallest shift)
        key = (round(float(np.ptp(shifts)), 6), abs(float(np.median(shifts))))
        if best is None or key < best[0]:
            best = key, offset
    return 0 if best is None else best[1]


def _share_one_factor(ratios, reference, width):
    """Whether every ratio has the sign of ``reference`` and is within ``width`` of it in
    log (e^width times it at most either way)."""
    ratios = np.asarray(ratios, dtype=float)
    if reference == 0 or not np.all(ratios * reference > 0):
        return False
    return bool(np.all(np.abs(np.log(ratios / reference)) <= width))


def _elsewhere(steps, program):
    """The other reading of steps inverted at the program's times, when there is one: a
    recording that starts within the program, where its steps are the program's."""
    offset = _offset(steps, program)
    if not offset:
        return ""
    first = program[offset]
    return (f"; or, if the recording starts {first.time_s - steps[0].time_s:g} s into the "
            f"program rather than at its start (its steps would then be the program's "
            f"{first.label} on), give the scenario a motion program that starts where the "
            "recording does")


def check_command(scenario, data):
    """Match the measured command's steps with the scenario's motion program.

    Parameters
    ----------
    scenario : Scenario
    data : MeasuredData

    Returns
    -------
    CommandCheck

    Raises
    ------
    DataError
        Naming the command column: every step has the opposite sign of the program's
        (the command's sign is inverted), or the steps are the program's times a factor
        outside ``[1 / SCALE_TOLERANCE, SCALE_TOLERANCE]`` (units: mV give 1000; or the
        data is from another program than the scenario's).
    """
    step_s = scenario.controller_step_ns * 1e-9
    motion = scenario.motion
    u = np.asarray(data.command, dtype=float)
    end_s = u.size * step_s
    program = program_steps(motion)
    check = CommandCheck([], program)
    if not program or not u.size:
        return check
    expected = [p for p in program if p.time_s < end_s]
    largest = max(abs(p.after_v) for p in program)
    # the data's size: a high quantile of |u|, below the share of samples the program moves
    # (moves of 20 ms in 10 s are 0.4 % of the samples: the 99 % quantile was 0)
    moving = sum(m.duration_s for m in motion.moves) / max(motion.duration_ns() * 1e-9, 1e-12)
    spread = float(np.quantile(np.abs(u), 1.0 - min(0.01, 0.5 * moving)))
    if spread == 0.0:
        check.warnings.append(
            f"the measured command ('{data.columns.get('command')}') is 0 throughout; the "
            f"scenario's motion program has {len(expected)} steps in the data's "
            f"{end_s:.3g} s: no J(s) per event")
        return check
    scale_guess = spread / largest  # the data's steps may be the program's times a factor
    smallest = min(abs(p.jump_v) for p in program)
    window = max(4, int(round(min(LEVEL_WINDOW_S, 0.25 * _shortest_segment_s(motion)) / step_s)))
    steps = command_steps(u, step_s, STEP_THRESHOLD * smallest * scale_guess, window)
    check.steps = steps
    column = data.columns.get("command")
    if not steps:
        check.warnings.append(
            f"no step found in the measured command ('{column}'), where the scenario's motion "
            f"program has {len(expected)} in the data's {end_s:.3g} s "
            f"({', '.join(f'{p.label} at {p.time_s:g} s' for p in expected[:4])}"
            f"{', ...' if len(expected) > 4 else ''}): no J(s) per event; is the data from "
            "this program?")
        return check
    from_start = list(zip(steps, program))
    # at the program's own times: most steps each (the median of their distances), not the
    # steps' median (a recording of a program's last +X move, cut 8.5 s in, had its start and
    # stop 0.5 s either side of the first +X move's: median shift 0, paired with it)
    at_its_times = (float(np.median([abs(s.time_s - p.time_s) for s, p in from_start]))
                    <= STEP_TIME_TOLERANCE_S)
    factors = np.array([s.jump_v / p.jump_v for s, p in from_start])
    one_factor = _share_one_factor(factors, factors[0], 2 * np.log(SCALE_TOLERANCE))
    # steps at the program's own times that share one factor (of the other sign, or 0.5 or
    # 1000 times) are the program's, inverted or in other units, not a recording that
    # starts within the program (which the data's times cannot tell), even where a later
    # step of the program has their sign and size
    offset = 0 if at_its_times and one_factor else _offset(steps, program)
    pairs = list(zip(steps, program[offset:]))
    ratios = np.array([s.jump_v / p.jump_v for s, p in pairs])
    check.scale = float(np.median(ratios))
    # the refusals below need steps that are the program's, one for one: as many as it has
    # in the data's span (the data may end within the last window); other counts (a
    # shaper's half steps found apart in short dwells, another program) are warned of
    corresponds = offset > 0 or len(expected) - 1 <= len(steps) <= len(program)
    # ... and one factor for all of them (a step missed in the middle pairs the rest with
    # the wrong ones: ratios of both signs and any size, which are no units error)
    alike = _share_one_factor(ratios, check.scale, np.log(SCALE_TOLERANCE))
    if corresponds and np.all(ratios < 0):
        examples = "; ".join(f"{s.jump_v:+.3g} V at {s.time_s:g} s where {p.label} is "
                             f"{p.jump_v:+.3g} V" for s, p in pairs[:2])
        raise DataError(
            f"the measured command steps the opposite way to the scenario's motion program at "
            f"every step ({examples}{'; ...' if len(pairs) > 2 else ''}): the command's sign "
            "is inverted (in the logger or in the data): negate the column; or the machine "
            "ran the moves the other way round: make the scenario's motion.moves what it ran"
            + _elsewhere(steps, program),
            file=data.source, column=column)
    if corresponds and alike and not (
            1.0 / SCALE_TOLERANCE <= check.scale <= SCALE_TOLERANCE):
        hint = ""
        for factor, what in ((1000.0, "Is it logged in mV? It must be in V. "),
                             (0.001, "Is it logged in kV, or is the program's in mV? ")):
            if abs(check.scale / factor - 1.0) < 0.05:
                hint = what
        raise DataError(
            f"the measured command's steps are {check.scale:.4g} times the scenario's motion "
            f"program's (the median over {len(pairs)} steps; {pairs[0][0].jump_v:+.4g} V at "
            f"{pairs[0][0].time_s:g} s where {pairs[0][1].label} is {pairs[0][1].jump_v:+.4g} V). "
            f"{hint}A calibration cannot tell this from an effect (a command 1000 times too "
            "large came out as a sensor gain of -81 %): convert the column to volts, or make "
            "the scenario's motion.moves the program the data was measured with",
            file=data.source, column=column)
    shifts = np.array([s.time_s - p.time_s for s, p in pairs])
    shift = float(np.median(shifts))
    # a common shift within the steps' own scatter about it is none (a controller's
    # corrections on a long ramp place each step a few samples either way)
    if abs(shift) <= float(np.median(np.abs(shifts - shift))) <= STEP_TIME_TOLERANCE_S:
        shift = 0.0
    shift = round(shift / step_s) * step_s  # (a whole number of samples)
    if offset:  # the program's steps the data's span holds (it starts within the program)
        expected = [p for p in program if -shift - STEP_TIME_TOLERANCE_S <= p.time_s < end_s - shift]
    matched = (len(steps) <= len(program) - offset
               and all(1.0 / SCALE_TOLERANCE <= r <= SCALE_TOLERANCE for r in ratios)
               and len(steps) >= len(expected) - 1)  # (the data may end within the last window)
    check.matched = matched
    if abs(steps[0].before_v) > 0.5 * smallest * scale_guess:
        during = (f"the measured command ('{column}') is {steps[0].before_v:+.3g} V from its "
                  f"first sample to its first step: the data starts during a move")
        check.warnings.append(
            during + (", and the replay plays the program's command from the program's "
                      "start up to the data's first sample (lead_in, at the size of the "
                      "data's steps): what the machine was sent before the data (a "
                      "controller's corrections, a shaper) is not in it"
                      if matched and shift < 0.0 else
                      ", and the replay starts the machine from rest there, a start the data "
                      f"does not hold (its first {steps[0].time_s:g} s fit badly); cut the "
                      "data to begin at rest"))
    if matched:
        check.shift_s = shift
        apart = np.abs(shifts - shift) > STEP_TIME_TOLERANCE_S
        # within the tolerance a step is where the program's is, moved by the common shift
        # (a controller's correction or a ramp blurs each step's first sample by a few)
        check.events = [_event_dict(event, s.time_s if off else round(p.time_s + shift, 9))
                        for (s, p), off in zip(pairs, apart) for event in p.events]
        notes = []
        if offset:
            notes.append(f"the data starts within the program: its first step is the "
                         f"program's {pairs[0][1].label} at {pairs[0][1].time_s:g} s (step "
                         f"{offset + 1} of {len(program)}), at {pairs[0][0].time_s:g} s in the data")
        elif abs(shift) >= 0.5 * step_s:
            example, program_step = pairs[int(np.argmin(np.abs(shifts - shift)))]
            scatter = float(np.median(np.abs(shifts - shift)))
            notes.append(f"they come {1e3 * shift:+.4g} ms after the scenario's events "
                         f"({program_step.label} at {example.time_s:g} s, not "
                         f"{program_step.time_s:g} s"
                         + (f"; the median over {len(pairs)} steps, which scatter by "
                            f"{1e3 * scatter:.3g} ms about it (a noisy or corrected command "
                            "blurs where each starts)" if scatter >= 0.5 * step_s else "") + ")")
        for (s, p), off in zip(pairs, apart):
            if off:
                notes.append(f"{p.label} at {s.time_s:g} s is {1e3 * (s.time_s - p.time_s - shift):+.4g} "
                             f"ms from where the others put it ({p.time_s + shift:g} s)")
        if notes:
            extension = {m.arm_extension for m in motion.moves}
            check.warnings.append(
                "the measured command's steps are not at the scenario's motion event times: "
                + "; ".join(notes[:4]) + ("; ..." if len(notes) > 4 else "")
                + ". J(s) per event is taken at the data's steps, labelled by the program's"
                + ("" if len(extension) <= 1 else
                   f"; the replay changes the arm extension at the program's times "
                   f"{shift:+.4g} s, as the steps are"
                   + (" (not at the steps off that shift)" if np.any(apart) else "")))
    else:
        check.events = _own_events(steps, motion.speed_per_volt, end_s)
        found = ", ".join(f"{s.jump_v:+.3g} V at {s.time_s:g} s" for s in steps[:6])
        wanted = ", ".join(f"{p.label} {p.jump_v:+.3g} V at {p.time_s:g} s" for p in expected[:6])
        check.warnings.append(
            f"the measured command's steps do not follow the scenario's motion program: "
            f"{len(steps)} found ({found}{', ...' if len(steps) > 6 else ''}), the program has "
            f"{len(expected)} in the data's {end_s:.3g} s ({wanted}"
            f"{', ...' if len(expected) > 6 else ''}); J(s) per event is taken at the data's "
            "own steps (labelled 'step N'); is the data from this program?")
    return check
