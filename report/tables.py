"""The tables of a report, as plain data that the HTML and Markdown writers render.

Every numeric cell keeps its exact value (``Cell.value``) beside its text, so the HTML
carries it (``data-value``) and a test can compare it with ``j_table.json`` and with
its own computation. Definitions of the numbers: ``docs/metrics.md`` and ``docs/report.md``.
"""

from dataclasses import dataclass, field

import numpy as np

from cmmvib.cosim.metrics import EVENT_LABELS, improvement_percent

__all__ = ["Cell", "Table", "run_table", "j_table", "event_tables",
           "travel_table", "controller_table", "controller_activity", "fallback_reasons", "all_tables",
           "CONTROLLER_FLAGS"]

#: Controller flags counted in the controller-activity table (signal, column title).
CONTROLLER_FLAGS = (
    ("controller.detector_alarm", "detector alarms"),
    ("controller.abrupt_change", "abrupt changes"),
    ("controller.covariance_reset", "covariance resets"),
    ("controller.direction_change", "direction changes"),
)

_DASH = "—"


@dataclass
class Cell:
    """One table cell.

    Attributes
    ----------
    text : str
        What is shown.
    value : float or None
        The exact number behind ``text`` (None for text cells).
    metric, label, run : str
        What the number is (``j``, ``improvement``, ``peak_to_peak_v`` ...), its event
        label or move, and its run; written as ``data-`` attributes in HTML.
    event : int or None
        Index of the event (or move) in the run's metrics.
    """

    text: str
    value: float | None = None
    metric: str = ""
    label: str = ""
    run: str = ""
    event: int | None = None


@dataclass
class Table:
    """A table: ``header`` strings, ``rows`` of :class:`Cell` (first cell is the row name)."""

    id: str
    title: str
    header: list
    rows: list = field(default_factory=list)
    note: str = ""


def _fmt(value, digits=3):
    if value is None:
        return _DASH
    if not np.isfinite(value):
        return str(value)
    if abs(value) >= 100:
        return f"{value:.1f}"
    return f"{value:.{digits}g}" if digits else f"{value}"


def run_table(records, baseline_index):
    """What was run: scenario, case, parameters, status, version, log of each run."""
    table = Table("runs", "Runs", ["run", "scenario", "case (type)", "parameters", "status",
                                   "log ends [s]", "cmmvib", "log file"])
    for i, r in enumerate(records):
        parameters = ", ".join(f"{k}={v}" for k, v in r.case_parameters.items())
        if r.overrides:
            parameters = (parameters + "; " if parameters else "") + "--set " + " ".join(r.overrides)
        name = r.label + (" (baseline)" if i == baseline_index else "")
        status = r.status if not r.error else f"{r.status}: {r.error}"
        table.rows.append([Cell(name), Cell(r.scenario_name), Cell(f"{r.case_name} ({r.case_type})"),
                           Cell(parameters or _DASH), Cell(status),
                           Cell(_fmt(r.end_time_s, 6), r.end_time_s, "end_time_s", run=r.label),
                           Cell(r.version), Cell(str(r.path))])
    return table


def j_table(records, baseline_index):
    """J(s) of every run per event label, with the improvement against the baseline."""
    base = records[baseline_index]
    header = ["run"]
    for label in EVENT_LABELS:
        header += [f"{label} J(s) [V²]", f"{label} vs {base.label} [%]"]
    table = Table("j-table", "J(s) per event and improvement", header)
    reference = base.j_last_by_label()
    for r in records:
        j = r.j_last_by_label()
        row = [Cell(r.label)]
        for label in EVENT_LABELS:
            imp = None if r.improvement_refused else improvement_percent(reference[label], j[label])
            row.append(Cell(_fmt(j[label]), j[label], "j", label, r.label))
            row.append(Cell(_DASH if imp is None else f"{imp:+.1f}", imp, "improvement", label, r.label))
        table.rows.append(row)
    table.note = (f"J(s) = sum of y² over the {_samples(records)} controller samples at or after each "
                  f"event, {signal_text(records)}; of the last "
                  "cycle a run reached when it has several (what the controller has learnt, as in "
                  "the table of cmmvib run; of a run cut short, its last complete cycle; every "
                  f"cycle in 'J(s) per event'). Improvement = 100 (J_{base.label} − J) / "
                  f"J_{base.label}: positive is less vibration than the baseline.")
    return table


def signal_text(records):
    """What y is in the runs' metrics: minus the rest's mean, or as measured (per run when
    the runs differ)."""
    texts = {r.metrics.signal_text() for r in records if r.metrics is not None}
    if len(texts) <= 1:
        return texts.pop() if texts else "y = A/D accelerometer"
    return "y = A/D accelerometer minus its mean over the initial rest, or as measured in runs with " \
           "metrics.baseline: none (" + ", ".join(r.label for r in records if r.metrics is not None
                                                   and not r.metrics.baseline_used) + ")"


def _samples(records):
    values = {int(r.run_metadata.get("metrics", {}).get("samples", 256)) for r in records}
    return "/".join(str(v) for v in sorted(values))


def _speed_fractions(records):
    """The runs' ``metrics.speed_fraction`` in % (``90/95`` when they differ)."""
    values = {100.0 * float(r.run_metadata.get("metrics", {}).get("speed_fraction", 0.95)) for r in records}
    return "/".join(f"{v:g}" for v in sorted(values))


def _cycles(record):
    """(cycle number, label, index) of each reached event of a run."""
    seen = {}
    out = []
    if record.metrics is None:
        return out
    for index, (event, ok) in enumerate(zip(record.metrics.events, record.reached)):
        cycle = seen.get(event.label, 0) + 1
        seen[event.label] = cycle
        out.append((cycle, event, index, ok))
    return out


def event_tables(records):
    """J(s), peak-to-peak, settling time, the RMS after the J(s) window and time to speed per event
    (rows: run, or run and cycle).

    When the metrics give a residual peak-to-peak (``residual_peak_to_peak_v``), it gets a
    table too.
    """
    specs = (
        ("j-events", "J(s) per event [V²]", "j", EVENT_LABELS,
         "sum of y² over the J(s) window after the event; with several cycles, the learning "
         "over cycles."),
        ("peak-to-peak", "Peak-to-peak per event [V]", "peak_to_peak_v", EVENT_LABELS,
         "max(y) − min(y) from the event to the next event."),
        ("settling", "Settling time per event [s]", "settling_time_s", EVENT_LABELS,
         "From the event until |y| stays below the settling threshold up to the next event; "
         "'not settled' if it is still above it then."),
        ("late-rms", "RMS after the J(s) window per event [V]", "late_rms_v", EVENT_LABELS,
         "sqrt(mean(y²)) from the end of the J(s) window to the next event: the vibration J(s) "
         "does not see (after a stop, while the machine measures); the sensor noise alone gives "
         "its RMS."),
        ("move-time", f"Move time: time to {_speed_fractions(records)} % of the commanded speed [s]",
         "rise_time_s",
         tuple(lab for lab in EVENT_LABELS if lab.startswith("start")),
         "From the start event to the first fine-rate sample at which the carriage velocity in "
         "the direction of the move reaches the speed fraction of the commanded speed."),
    )
    residual = ("residual-peak-to-peak", "Residual peak-to-peak after the speed change [V]",
                "residual_peak_to_peak_v", EVENT_LABELS,
                "max(y) − min(y) from the instant the carriage has made its speed change to the next "
                "event (docs/metrics.md).")
    if any(getattr(e, residual[2], None) is not None for r in records for e in r.reached_events()):
        specs = specs[:2] + (residual,) + specs[2:]  # shown when the metrics provide it
    multi = any(max((c for c, _, _, _ in _cycles(r)), default=1) > 1 for r in records)
    tables = []
    for table_id, title, metric, labels, note in specs:
        header = ["run"] + (["cycle"] if multi else []) + list(labels)
        table = Table(table_id, title, header, note=note)
        for r in records:
            by_cycle = {}
            for cycle, event, index, ok in _cycles(r):
                by_cycle.setdefault(cycle, {})[event.label] = (event, index, ok)
            if not by_cycle:
                table.rows.append([Cell(r.label)] + ([Cell(_DASH)] if multi else [])
                                  + [Cell(_DASH) for _ in labels])
                continue
            for cycle in sorted(by_cycle):
                row = [Cell(r.label)] + ([Cell(str(cycle))] if multi else [])
                for label in labels:
                    entry = by_cycle[cycle].get(label)
                    if entry is None or not entry[2]:
                        # (a J(s) cell without an event would read as the J(s) table's own)
                        row.append(Cell(_DASH) if metric == "j" else Cell(_DASH, None, metric, label, r.label))
                        continue
                    event, index, _ = entry
                    value = getattr(event, metric, None)
                    if metric == "settling_time_s" and not event.settled:
                        text = "not settled"
                    else:
                        text = _fmt(value, 4 if metric in ("rise_time_s", "late_rms_v") else 3)
                    row.append(Cell(text, value, metric, label, r.label, index))
                table.rows.append(row)
        tables.append(table)
    return tables


def travel_table(records):
    """Travel per move against the commanded travel."""
    moves = max((len(r.metrics.moves) for r in records if r.metrics is not None), default=0)
    header = ["run"]
    for m in range(moves):
        header += [f"move {m} travel [m]", f"move {m} error [%]"]
    table = Table("travel", "Travel per move", header,
                  note="Carriage position at the next move's start (end of the log for the last "
                       "move) minus the position at the move's start; error in % of the commanded "
                       "travel speed × duration.")
    for r in records:
        row = [Cell(r.label)]
        for m in range(moves):
            if r.metrics is None or m >= len(r.metrics.moves) or r.move_coverage[m] == "missing":
                row += [Cell(_DASH, None, "travel_m", str(m), r.label),
                        Cell(_DASH, None, "travel_error_percent", str(m), r.label)]
                continue
            move = r.metrics.moves[m]
            mark = " (partial)" if r.move_coverage[m] == "partial" else ""
            row += [Cell(f"{move.travel_m:+.5f}{mark}", move.travel_m, "travel_m", str(m), r.label, m),
                    Cell(f"{move.travel_error_percent:+.2f}", move.travel_error_percent,
                         "travel_error_percent", str(m), r.label, m)]
        table.rows.append(row)
    return table


def fallback_reasons(record):
    """Fallback code -> reason, from the controller's metadata (empty if not logged)."""
    for slave in record.run_metadata.get("slaves", []) or []:
        if isinstance(slave, dict) and slave.get("name") == "controller" and slave.get("fallback_codes"):
            return {int(code): reason for reason, code in slave["fallback_codes"].items()}
    return {}


def controller_activity(record):
    """Counts of what the controller decided, from its logged flags; None without an order signal.

    Returns
    -------
    dict or None
        ``order_min``, ``order_max``, ``order_final``, ``order_changes``, one count per
        :data:`CONTROLLER_FLAGS` signal present (by signal name), ``fallback_percent`` and
        ``fallback_by_reason`` (reason -> samples) when ``controller.fallback_code`` is logged.
    """
    if not record.has("controller.model_order"):
        return None
    _, order = record.log.signal("controller.model_order")
    out = {"order_min": float(np.min(order)), "order_max": float(np.max(order)),
           "order_final": float(order[-1]),
           "order_changes": int(np.count_nonzero(np.diff(order) != 0))}
    for name, _ in CONTROLLER_FLAGS:
        if record.has(name):
            out[name] = int(np.count_nonzero(record.log.signal(name)[1] > 0.5))
    if record.has("controller.fallback_code"):
        _, code = record.log.signal("controller.fallback_code")
        names = fallback_reasons(record)
        out["fallback_percent"] = 100.0 * np.count_nonzero(code != 0) / len(code)
        out["fallback_by_reason"] = {names.get(int(c), f"code {int(c)}"): int(np.count_nonzero(code == c))
                                     for c in np.unique(code) if c != 0}
    return out


def controller_table(records):
    """Controller activity per run (runs that log no model order get dashes)."""
    header = ["run", "order (min–max, final)", "order changes"] + [t for _, t in CONTROLLER_FLAGS] + [
        "fallback [% of samples]", "fallback reasons [samples]"]
    table = Table("controller", "Controller activity", header,
                  note="Counted from the controller's logged flags (controller.model_order, "
                       "detector_alarm, abrupt_change, covariance_reset, direction_change, "
                       "fallback_code). Cases without an identifier log none of them.")
    for r in records:
        activity = controller_activity(r)
        if activity is None:
            table.rows.append([Cell(r.label)] + [Cell(_DASH) for _ in header[1:]])
            continue
        row = [Cell(r.label),
               Cell(f"{activity['order_min']:.0f}–{activity['order_max']:.0f}, {activity['order_final']:.0f}"),
               Cell(str(activity["order_changes"]), activity["order_changes"], "order_changes", run=r.label)]
        for name, _ in CONTROLLER_FLAGS:
            count = activity.get(name)
            row.append(Cell(_DASH if count is None else str(count), count, name.split(".", 1)[1],
                            run=r.label))
        percent = activity.get("fallback_percent")
        row.append(Cell(_DASH if percent is None else f"{percent:.1f}", percent, "fallback_percent",
                        run=r.label))
        reasons = activity.get("fallback_by_reason")
        row.append(Cell(_DASH if not reasons else ", ".join(f"{k} {v}" for k, v in reasons.items())))
        table.rows.append(row)
    return table


def all_tables(records, baseline_index):
    """Every table of a report, in order."""
    tables = [run_table(records, baseline_index), j_table(records, baseline_index)]
    tables += event_tables(records)
    tables.append(travel_table(records))
    if any(r.has("controller.model_order") for r in records):
        tables.append(controller_table(records))
    return tables
