"""Vibration metrics of a run: J(s) per motion event and what goes with it.

Definitions (``docs/metrics.md`` has the same text, with the reasons):

* ``y(k)``: the A/D-sampled accelerometer at the controller rate (400 Hz) minus the
  *baseline*, the mean of ``y`` over the rest before the first move (the sensor offset;
  the paper stresses supervising the noise mean).
* Events: the times at which the reference command steps: start and stop of each move.
* ``J(s) = sum of y(k)^2`` over the ``samples`` (256) controller samples starting at the
  first sample at or after the event (paper, eq. 16). If the log ends earlier, the sum
  covers what exists and ``j_samples`` says how many.
* Peak-to-peak: ``max(y) - min(y)`` over the samples from the event up to, not including,
  the next event (or the end of the log).
* Residual peak-to-peak: the same over the samples from the instant the carriage has
  made its speed change (start: reached ``speed_fraction`` of the commanded speed; stop:
  fallen to ``1 - speed_fraction`` of it) up to the next event: the vibration left once
  the rigid-body acceleration of the speed change is over (what delays a measurement).
  None without a velocity signal or if the speed change is not made before the next event.
* Settling time: from the event to the first sample after which ``|y|`` stays below the
  threshold (0.1 V) up to the next event. 0 if ``|y|`` never reaches the threshold; None
  (``settled`` False) if it is still at or above the threshold at the last sample before
  the next event.
* Late RMS: ``sqrt(mean(y^2))`` over the samples after the J(s) window up to, not
  including, the next event: the vibration J(s) does not see (after a stop, what the
  machine's probe sees while it measures; in a move, at constant speed). The sensor noise
  alone gives its RMS. None when nothing is left after the window (the next event or the
  end of the log comes within it).
* Rise time (start events): from the event to the first fine-rate instant at which the
  carriage velocity in the direction of the move reaches ``speed_fraction`` (95 %) of the
  commanded speed; None if it never does before the next event.
* Travel per move: carriage position at the next move's start (or the end of the log)
  minus the position at the move's start, against the commanded ``speed * duration``.
"""

from dataclasses import asdict, dataclass, field

import numpy as np

__all__ = ["EVENT_LABELS", "EventMetrics", "MoveMetrics", "RunMetrics", "compute_metrics",
           "metrics_from_log", "improvement_percent"]

#: The column order of the paper's Table 2.
EVENT_LABELS = ("start(+X)", "stop(+X)", "start(-X)", "stop(-X)")


@dataclass(frozen=True)
class EventMetrics:
    """Metrics of one motion event (see the module docstring for definitions).

    Attributes
    ----------
    label : str
        ``"start(+X)"`` etc.
    time_s : float
        Event time [s].
    move_index : int
        The move the event belongs to.
    j : float
        J(s) [V^2].
    j_samples : int
        Samples summed (``samples`` unless the log ended).
    peak_to_peak_v : float
        [V].
    settling_time_s : float or None
        [s]; None if not settled before the next event.
    settled : bool
    rise_time_s : float or None
        [s], start events only.
    residual_peak_to_peak_v : float or None
        [V], after the speed change is made (see the module docstring).
    speed_change_time_s : float or None
        [s], from the event to the speed change being made: at a start the rise time,
        at a stop the time until the speed has fallen to ``1 - speed_fraction`` of the
        commanded one (time to stand still); None if not made before the next event.
    late_rms_v : float or None
        [V], RMS after the J(s) window up to the next event (see the module docstring);
        None when the next event or the end of the log comes within the window.
    """

    label: str
    time_s: float
    move_index: int
    j: float
    j_samples: int
    peak_to_peak_v: float
    settling_time_s: float | None
    settled: bool
    rise_time_s: float | None
    residual_peak_to_peak_v: float | None = None
    speed_change_time_s: float | None = None
    late_rms_v: float | None = None


@dataclass(frozen=True)
class MoveMetrics:
    """Travel of one move: measured and commanded [m], the relative error [%], the overshoot.

    ``overshoot_m`` is how far the carriage runs past the position at which it waits for
    the next move (the position at the next move's start, or at the end of the log):
    ``max(0, max direction * (x(t) - x_end))`` from the move's stop event on [m]; None
    when the move has no stop event or the log ends before it. For the last move the rest
    position is the last logged one: a log that ends soon after the stop under-reports.
    """

    move_index: int
    direction: int
    travel_m: float
    commanded_travel_m: float
    travel_error_percent: float
    overshoot_m: float | None = None


@dataclass
class RunMetrics:
    """All metrics of a run.

    Attributes
    ----------
    baseline_v : float
        Mean measurement over the initial rest [V] (0 when no baseline is used).
    events : list of EventMetrics
    moves : list of MoveMetrics
    baseline_used : bool
        Whether ``baseline_v`` was subtracted (``metrics.baseline: initial_rest``).
    """

    baseline_v: float
    events: list = field(default_factory=list)
    moves: list = field(default_factory=list)
    baseline_used: bool = True

    def signal_text(self):
        """What y is, for a table's note or a figure's caption."""
        if self.baseline_used:
            return "y = A/D accelerometer minus its mean over the initial rest"
        return "y = A/D accelerometer as measured (metrics.baseline: none, nothing subtracted)"

    def j_by_label(self):
        """Mean J(s) over the events of each Table-2 label [V^2] (over cycles); None if absent."""
        return {label: (float(np.mean(values)) if values else None)
                for label, values in self.j_cycles().items()}

    def j_cycles(self):
        """J(s) of every event of each Table-2 label, in time order (one per cycle) [V^2]."""
        return {label: [e.j for e in self.events if e.label == label] for label in EVENT_LABELS}

    def j_last_cycle(self):
        """J(s) of the last event of each Table-2 label [V^2] (the learnt state); None if absent."""
        return {label: (values[-1] if values else None) for label, values in self.j_cycles().items()}

    def to_dict(self):
        """JSON-able dictionary."""
        return {"baseline_v": self.baseline_v, "j_by_label": self.j_by_label(),
                "j_last_cycle": self.j_last_cycle(), "j_cycles": self.j_cycles(),
                "events": [asdict(e) for e in self.events], "moves": [asdict(m) for m in self.moves]}


def improvement_percent(reference, value):
    """``100 (reference - value) / reference`` [%]; None if either is None or reference is 0."""
    if reference is None or value is None or reference == 0:
        return None
    return 100.0 * (reference - value) / reference


def compute_metrics(sample_time_s, measurement_v, events, velocity=None, position=None,
                    samples=256, settling_threshold_v=0.1, speed_fraction=0.95,
                    use_baseline=True):
    """Compute :class:`RunMetrics` from signals.

    Parameters
    ----------
    sample_time_s : array_like
        Controller sample times [s], increasing.
    measurement_v : array_like
        A/D measurement at those times [V].
    events : sequence of dict
        Each with ``time_s``, ``label``, ``kind`` (``start``/``stop``), ``direction``,
        ``move_index``, ``commanded_speed_m_per_s`` and ``duration_s``; in time order.
    velocity, position : tuple of arrays, optional
        ``(time_s, carriage_velocity [m/s])`` and ``(time_s, carriage_position [m])``.
    samples : int
        J(s) window [samples].
    settling_threshold_v : float
        [V].
    speed_fraction : float
        Fraction of the commanded speed for the rise time.
    use_baseline : bool
        Subtract the mean over the rest before the first event.

    Returns
    -------
    RunMetrics
    """
    t = np.asarray(sample_time_s, dtype=float)
    y = np.asarray(measurement_v, dtype=float)
    events = list(events)
    baseline = 0.0
    if use_baseline and events:
        rest = t < events[0]["time_s"] - 1e-12
        if rest.any():
            baseline = float(np.mean(y[rest]))
    y = y - baseline
    result = RunMetrics(baseline, baseline_used=bool(use_baseline))
    if velocity is not None:
        vt, vv = (np.asarray(a, dtype=float) for a in velocity)
    end_time = t[-1] + (t[1] - t[0] if len(t) > 1 else 0.0) if len(t) else 0.0
    tol = 1e-9
    for i, event in enumerate(events):
        t0 = event["time_s"]
        t1 = events[i + 1]["time_s"] if i + 1 < len(events) else end_time + tol
        k0 = int(np.searchsorted(t, t0 - tol, side="left"))
        window = y[k0:k0 + samples]
        j = float(np.sum(window ** 2))
        k1 = int(np.searchsorted(t, t1 - tol, side="left"))
        segment = y[k0:k1]
        p2p = float(segment.max() - segment.min()) if len(segment) else 0.0
        late = segment[samples:]
        late_rms = float(np.sqrt(np.mean(late ** 2))) if len(late) else None
        above = np.nonzero(np.abs(segment) >= settling_threshold_v)[0]
        if len(above) == 0:
            settling, settled = 0.0, True
        elif above[-1] == len(segment) - 1:
            settling, settled = None, False
        else:
            settling, settled = float(t[k0 + above[-1] + 1] - t0), True
        rise = residual = made = None
        if velocity is not None:
            speed = abs(event["commanded_speed_m_per_s"])
            mask = (vt >= t0 - tol) & (vt < t1 - tol)
            along = event["direction"] * vv[mask]
            if event["kind"] == "start":
                reached = np.nonzero(along >= speed_fraction * speed)[0]
            else:
                reached = np.nonzero(np.abs(vv[mask]) <= (1.0 - speed_fraction) * speed)[0]
            if len(reached):
                t_made = float(vt[mask][reached[0]])
                made = t_made - t0
                if event["kind"] == "start":
                    rise = made
                after = y[int(np.searchsorted(t, t_made - tol, side="left")):k1]
                if len(after):
                    residual = float(after.max() - after.min())
        result.events.append(EventMetrics(event["label"], t0, int(event["move_index"]), j,
                                          len(window), p2p, settling, settled, rise, residual,
                                          made, late_rms))
    if position is not None:
        pt, pv = (np.asarray(a, dtype=float) for a in position)
        starts = [e for e in events if e["kind"] == "start"]
        for i, event in enumerate(starts):
            t0 = event["time_s"]
            t1 = starts[i + 1]["time_s"] if i + 1 < len(starts) else pt[-1]
            p0 = float(np.interp(t0, pt, pv))
            p1 = float(np.interp(t1, pt, pv))
            commanded = event["commanded_speed_m_per_s"] * event["duration_s"]
            error = 100.0 * (p1 - p0 - commanded) / abs(commanded) if commanded else float("nan")
            stop = next((e for e in events if e["kind"] == "stop"
                         and e["move_index"] == event["move_index"]), None)
            overshoot = None
            if stop is not None:
                dwell = (pt >= stop["time_s"] - tol) & (pt <= t1)
                past = event["direction"] * (pv[dwell] - p1)
                overshoot = max(0.0, float(past.max())) if past.size else None
            result.moves.append(MoveMetrics(int(event["move_index"]), int(event["direction"]),
                                            p1 - p0, commanded, error, overshoot))
    return result


def metrics_from_log(log, spec=None):
    """Metrics of a run from its log (:class:`~cmmvib.cosim.logreader.LogData`).

    Parameters
    ----------
    log : LogData
        Needs ``controller.measurement``, ``plant.carriage_velocity`` (the plant's
        mapped velocity), ``plant.carriage_position`` and the motion events in the
        metadata ``cmmvib.run``.
    spec : cmmvib.cosim.scenario.MetricsSpec, optional
        Windows; the one stored in the log's metadata by default.

    Returns
    -------
    RunMetrics
    """
    run = log.metadata.get("cmmvib.run", {})
    settings = dict(run.get("metrics", {}))
    if spec is not None:
        settings = {"samples": spec.samples, "settling_threshold_v": spec.settling_threshold_v,
                    "speed_fraction": spec.speed_fraction, "baseline": spec.baseline}
    roles = run.get("plant_mapping", {})
    velocity_name = "plant." + roles.get("carriage_velocity", "carriage_velocity")
    position_name = "plant." + roles.get("carriage_position", "carriage_position")
    t, y = log.signal("controller.measurement")
    return compute_metrics(
        t, y, run.get("motion_events", []),
        velocity=log.signals.get(velocity_name), position=log.signals.get(position_name),
        samples=int(settings.get("samples", 256)),
        settling_threshold_v=float(settings.get("settling_threshold_v", 0.1)),
        speed_fraction=float(settings.get("speed_fraction", 0.95)),
        use_baseline=settings.get("baseline", "initial_rest") == "initial_rest",
    )
