"""The runs of a report: each MCAP log read once, with its metrics, labels and notes.

A :class:`RunRecord` is everything the tables and figures need from one log, computed
from the log alone (signals, the ``cmmvib.run`` and ``cmmvib.status`` metadata). The
metrics come from :func:`cmmvib.cosim.metrics.metrics_from_log`, the function the
runner uses for ``j_table.json``, so the numbers are the same. What a log lacks (a
signal, the metadata, samples after a failure) becomes a note, never an exception;
only a file that is not an MCAP log at all is an error.
"""

import dataclasses
import pathlib
import time
from dataclasses import dataclass, field

import numpy as np

from cmmvib.cosim.errors import DataError
from cmmvib.cosim.logreader import read_log
from cmmvib.cosim.metrics import EVENT_LABELS, metrics_from_log

__all__ = ["MEASUREMENT", "RunRecord", "load_run", "load_runs", "choose_baseline",
           "expand_log_paths"]

#: The signal every metric is computed from (A/D accelerometer at the controller rate).
MEASUREMENT = "controller.measurement"


@dataclass
class RunRecord:
    """One run of a report.

    Attributes
    ----------
    path : pathlib.Path
        The MCAP log.
    log : cmmvib.cosim.logreader.LogData
    label : str
        Unique name of the run in the report (the case name, qualified when needed).
    scenario_name, case_name, case_type : str
        From the log's metadata (``"?"`` when absent).
    case_parameters : dict
    overrides : list of str
        ``--set`` overrides of the run.
    version : str
        cmmvib version that wrote the log.
    status : str
        ``ok``, ``failed`` or ``incomplete`` (no status record: the file was cut short).
    error : str
        The error of a failed run.
    end_time_s : float or None
        Last sample time of the measurement (None without samples).
    metrics : cmmvib.cosim.metrics.RunMetrics or None
        None when the log cannot give metrics (see ``notes``).
    reached : list of bool
        Per event of ``metrics.events``: the log has samples at or after the event.
    move_coverage : list of str
        Per move of ``metrics.moves``: ``full`` (the log covers it up to its end point),
        ``partial`` (the log ends during it) or ``missing`` (the log ends before it).
    notes : list of str
        What the log lacks and what that leaves out of the report.
    timings : dict
        Seconds spent ``reading`` the log and computing its ``metrics``.
    improvement_refused : str
        Why this run's J(s) is not the baseline's quantity (another J(s) window, sample
        time or ``metrics.baseline``), so that no improvement is shown; "" when it is.
    """

    path: pathlib.Path
    log: object
    label: str = ""
    scenario_name: str = "?"
    case_name: str = "?"
    case_type: str = "?"
    case_parameters: dict = field(default_factory=dict)
    overrides: list = field(default_factory=list)
    version: str = "?"
    status: str = "incomplete"
    error: str = ""
    end_time_s: float | None = None
    metrics: object = None
    reached: list = field(default_factory=list)
    move_coverage: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    improvement_refused: str = ""

    @property
    def run_metadata(self):
        """The ``cmmvib.run`` metadata (empty dict when absent)."""
        return self.log.metadata.get("cmmvib.run", {})

    def has(self, name):
        """True if the log has signal ``name`` with at least one sample."""
        signal = self.log.signals.get(name)
        return signal is not None and len(signal[0]) > 0

    def unit(self, name, default=""):
        """Unit of signal ``name`` as logged."""
        return self.log.units.get(name) or default

    def y(self):
        """``(time_s, y)``: the measurement minus the metrics baseline [V] (the metrics' ``y``)."""
        t, values = self.log.signal(MEASUREMENT)
        baseline = self.metrics.baseline_v if self.metrics is not None else 0.0
        return t, values - baseline

    def reached_events(self):
        """The events of the metrics that the log reaches, in time order."""
        if self.metrics is None:
            return []
        return [e for e, ok in zip(self.metrics.events, self.reached) if ok]

    def cycles(self):
        """The reached events of each cycle, in order: a list of ``{label: event}``.

        An event's cycle is the how-manieth of its label it is, as in
        :meth:`RunMetrics.j_cycles` and the per-cycle rows of the event tables.
        """
        out, seen = [], {}
        for event in self.reached_events():
            number = seen.get(event.label, 0)
            seen[event.label] = number + 1
            if number == len(out):
                out.append({})
            out[number][event.label] = event
        return out

    def headline_cycle(self):
        """``(number, count)``: the cycle the J(s) table shows (1-based) and how many were reached.

        The last cycle in which every label's event was reached with a full J(s) window; if
        no cycle is that complete, the last one reached. ``(None, 0)`` when none was.
        """
        cycles = self.cycles()
        window = int(self.run_metadata.get("metrics", {}).get("samples", 256))
        for number in range(len(cycles), 0, -1):
            events = cycles[number - 1]
            if set(events) == set(EVENT_LABELS) and all(e.j_samples >= window for e in events.values()):
                return number, len(cycles)
        return (len(cycles) or None), len(cycles)

    def j_last_by_label(self):
        """J(s) of each label in :meth:`headline_cycle` [V^2] (None where not reached).

        For a complete run this is :meth:`RunMetrics.j_last_cycle`, the ``j_last_cycle``
        of ``j_table.json`` and the table ``cmmvib run`` prints: the last cycle, what the
        controller has learnt. Of a run cut short, the last cycle complete in the log, so
        that a row never mixes cycles or shows a cut window as the headline.
        """
        number, _ = self.headline_cycle()
        events = self.cycles()[number - 1] if number else {}
        return {label: (events[label].j if label in events else None) for label in EVENT_LABELS}

    def j_definition(self):
        """What this run's J(s) is: ``{"samples": n, "sample_time_s": s, "baseline": mode}``.

        J(s) sums y² over ``samples`` controller samples: two runs' J(s) are the same
        quantity only when the window, the sample time (the measurement's, from the log)
        and what is subtracted from y agree. None without metrics.
        """
        if self.metrics is None:
            return None
        t, _ = self.log.signal(MEASUREMENT)
        step = float(np.median(np.diff(t))) if len(t) > 1 else None
        settings = self.run_metadata.get("metrics", {})
        return {"samples": int(settings.get("samples", 256)),
                "sample_time_s": None if step is None else round(step, 9),
                "baseline": str(settings.get("baseline", "initial_rest"))}

    def seed(self):
        """The plant's noise seed of the run (None if the log does not say)."""
        for slave in self.run_metadata.get("slaves", []) or []:
            if isinstance(slave, dict) and slave.get("name") == "plant":
                seed = (slave.get("parameters") or {}).get("noise_seed")
                if seed is not None:
                    return int(seed)
        scenario = self.run_metadata.get("scenario")
        return scenario.get("seed") if isinstance(scenario, dict) else None

    def caption(self):
        """One line saying what was run: scenario, case, parameters, overrides, version."""
        parameters = ", ".join(f"{k}={v}" for k, v in self.case_parameters.items())
        text = f"scenario {self.scenario_name}, case {self.case_name} (type {self.case_type}"
        text += f"; {parameters})" if parameters else ")"
        if self.overrides:
            text += f", --set {' '.join(self.overrides)}"
        seed = self.seed()
        if seed is not None:
            text += f", seed {seed}"
        return text + f", cmmvib {self.version}"


def _describe(record):
    log = record.log
    run = log.metadata.get("cmmvib.run")
    if not run:
        record.notes.append("The log has no 'cmmvib.run' metadata (scenario, case, motion events): "
                            "no events, so no J(s) or per-event metrics.")
        run = {}
    case = run.get("case") if isinstance(run.get("case"), dict) else {}
    record.scenario_name = str(run.get("scenario_name", "?"))
    record.case_name = str(case.get("name", record.path.stem))
    record.case_type = str(case.get("type", "?"))
    record.case_parameters = dict(case.get("parameters") or {})
    record.overrides = list(run.get("overrides") or [])
    versions = run.get("versions") if isinstance(run.get("versions"), dict) else {}
    record.version = str(versions.get("cmmvib", "?"))
    status = log.metadata.get("cmmvib.status")
    if status is None:
        record.status = "incomplete"
        record.notes.append("The log has no end-of-run status: the file was cut short (the run "
                            "was killed or the disk filled). Everything up to the last complete "
                            "chunk is shown.")
    else:
        record.status = str(status.get("status", "?"))
        record.error = str(status.get("error", ""))
        if record.status != "ok":
            record.notes.append(f"The run {record.status}{_how_far(log)}: "
                                f"{record.error or 'no error recorded'}.")


def _how_far(log):
    """`` after N controller samples (its log ends at t = T s)``: how far a run that did not
    finish got ("" when the log has no measurement samples: other notes say so)."""
    t = log.signals.get(MEASUREMENT, ((),))[0]
    if len(t) == 0:
        return ""
    return (f" after {len(t)} controller sample{'' if len(t) == 1 else 's'} "
            f"(its log ends at t = {float(t[-1]):.4f} s)")


def _compute_metrics(record):
    log = record.log
    if MEASUREMENT not in log.signals:
        record.notes.append(f"The log lacks '{MEASUREMENT}' (the A/D accelerometer): no J(s), "
                            "peak-to-peak, settling, spectrum or vibration figure.")
        return
    t, _ = log.signals[MEASUREMENT]
    if len(t) == 0:
        record.notes.append(f"'{MEASUREMENT}' has no samples (the run stopped before its first "
                            "logged block): no metrics.")
        return
    record.end_time_s = float(t[-1])
    events = record.run_metadata.get("motion_events") or []
    if not events:
        if record.run_metadata:
            record.notes.append("The log's metadata lists no motion events: no per-event metrics.")
        return
    # Signals without samples (a channel whose first block never came) count as absent.
    present = dataclasses.replace(log, signals={k: v for k, v in log.signals.items() if len(v[0])})
    metrics = metrics_from_log(present)
    record.metrics = metrics
    tol = 1e-9
    record.reached = [e.time_s <= record.end_time_s + tol for e in metrics.events]
    missed = [e.label for e, ok in zip(metrics.events, record.reached) if not ok]
    if missed:
        record.notes.append(f"The log ends at t = {record.end_time_s:.4f} s, before event(s) "
                            f"{', '.join(missed)}: they are shown as '—'.")
    window = int(record.run_metadata.get("metrics", {}).get("samples", 256))
    partial = [f"{e.label} ({e.j_samples} of {window} samples)"
               for e, ok in zip(metrics.events, record.reached) if ok and e.j_samples < window]
    if partial:
        record.notes.append("J(s) covers fewer samples than the window for: " + ", ".join(partial) + ".")
    number, count = record.headline_cycle()
    if number is not None and number < count:
        record.notes.append(f"The J(s) table shows cycle {number}, the last one complete in the log "
                            f"(cycle {count} is not); every cycle is in 'J(s) per event'.")
    starts = [e for e in record.run_metadata.get("motion_events", []) if e.get("kind") == "start"]
    position_signal = "plant." + record.run_metadata.get("plant_mapping", {}).get(
        "carriage_position", "carriage_position")
    if not record.has(position_signal):
        record.notes.append(f"The log lacks '{position_signal}': no travel per move.")
    record.move_coverage = []
    for i, _ in enumerate(metrics.moves):
        begin = starts[i]["time_s"]
        end = starts[i + 1]["time_s"] if i + 1 < len(starts) else None
        if begin > record.end_time_s + tol:
            record.move_coverage.append("missing")
        elif (end is not None and end <= record.end_time_s + tol) or (end is None and record.status == "ok"):
            record.move_coverage.append("full")
        else:
            record.move_coverage.append("partial")
    velocity_signal = "plant." + record.run_metadata.get("plant_mapping", {}).get(
        "carriage_velocity", "carriage_velocity")
    if not record.has(velocity_signal):
        record.notes.append(f"The log lacks '{velocity_signal}': no time to speed.")


def load_run(path):
    """Read one log and compute what the report needs.

    Parameters
    ----------
    path : str or pathlib.Path
        An MCAP log written by ``cmmvib run``.

    Returns
    -------
    RunRecord
        Its ``timings`` are ``{"reading": s, "metrics": s}``.

    Raises
    ------
    DataError
        The file does not exist or is not an MCAP file (names the file).
    """
    path = pathlib.Path(path)
    start = time.perf_counter()
    if path.is_file() and path.stat().st_size == 0:
        raise DataError("the log is empty (0 bytes): the run wrote nothing, so there is nothing to "
                        "report; run it again", file=path)
    try:
        log = read_log(path)
    except DataError as exc:
        if not path.is_file() or getattr(exc, "channel", None) is not None:
            raise  # (missing, or an MCAP file whose channel the reader names)
        raise DataError(f"cannot be reported: not an MCAP log, or cut before its first channel "
                        f"({path.stat().st_size} bytes)", file=path) from None
    read_s = time.perf_counter() - start
    record = RunRecord(path, log)
    _describe(record)
    start = time.perf_counter()
    if not log.signals:
        record.notes.append("The log holds no signals at all (empty log).")
    else:
        _compute_metrics(record)
    record.timings = {"reading": read_s, "metrics": time.perf_counter() - start}
    return record


def _assign_labels(records):
    """Case names; when two runs share one, every label gets the scenario name, then the
    folder; runs still alike get a number (those only)."""
    from collections import Counter

    labels = [r.case_name for r in records]
    for widen in (lambda r: f"{r.scenario_name}/{r.case_name}", lambda r: f"{r.path.parent.name}/{r.path.stem}"):
        if len(set(labels)) < len(labels):
            labels = [widen(r) for r in records]
    counts, seen = Counter(labels), Counter()
    for record, label in zip(records, labels):
        if counts[label] > 1:
            seen[label] += 1
            label = f"{label} #{seen[label]}"
        record.label = label


def expand_log_paths(paths):
    """Log files from the arguments: files as given, folders by their ``*.mcap`` (sorted); a
    file given twice (say, itself and in its folder) is read once.

    Raises
    ------
    DataError
        A path does not exist, or a folder has no ``.mcap`` file.
    """
    out = []
    for path in map(pathlib.Path, paths):
        if path.is_dir():
            found = sorted(path.glob("*.mcap"))
            if not found:
                below = sorted({p.parent for p in path.glob("*/*.mcap")})
                hint = ("; its sub-folders hold logs (cmmvib compare writes OUT/<scenario>/): give "
                        + " ".join(str(p) for p in below)) if below else ""
                raise DataError("folder has no .mcap log" + hint, file=path)
            out.extend(found)
        elif path.exists():
            out.append(path)
        else:
            raise DataError("log file does not exist", file=path)
    unique, seen = [], set()
    for path in out:  # a file named twice (itself and through its folder) is one run
        key = path.resolve()
        if key not in seen:
            seen.add(key)
            unique.append(path)
    return unique


def load_runs(paths):
    """Read every log and give each run a unique label.

    Parameters
    ----------
    paths : sequence of str or pathlib.Path
        Log files or folders of logs (see :func:`expand_log_paths`).

    Returns
    -------
    list of RunRecord
        In the order given.

    Raises
    ------
    DataError
        No paths, or a file is missing or not an MCAP log.
    """
    files = expand_log_paths(paths)
    if not files:
        raise DataError("no log given: name one or more .mcap files (or folders of them)")
    records = [load_run(p) for p in files]
    _assign_labels(records)
    return records


def choose_baseline(records, baseline=None):
    """The index of the baseline run ("without control").

    Parameters
    ----------
    records : list of RunRecord
    baseline : str, optional
        A run label, case name, log file name or path. Default: the first run of case
        type ``none`` (else case named ``none``), else the first run.

    Returns
    -------
    int

    Raises
    ------
    DataError
        ``baseline`` matches no run (the message lists the labels), or several (two case
        names ``none`` of two scenarios).
    """
    if baseline is None:
        for key in ("case_type", "case_name"):
            for i, record in enumerate(records):
                if getattr(record, key) == "none":
                    return i
        return 0
    for key in (lambda r: r.label, lambda r: r.case_name, lambda r: r.path.name,
                lambda r: r.path.stem, lambda r: str(r.path)):
        matches = [i for i, record in enumerate(records) if key(record) == baseline]
        if len(matches) == 1:
            return matches[0]
        if matches:
            raise DataError(f"--baseline '{baseline}' matches several runs ("
                            + ", ".join(records[i].label for i in matches)
                            + "); name one by its label")
    given = pathlib.Path(baseline)
    for i, record in enumerate(records):  # the same file, however the path is spelt (./, absolute, ..)
        if given.resolve() == record.path.resolve():
            return i
        if given.exists() and record.path.exists() and record.path.samefile(given):
            return i
    raise DataError(f"--baseline '{baseline}' matches no run; the runs are: "
                    + ", ".join(r.label for r in records))
