"""A report: runs, tables, figures and notes, built from MCAP logs and written to a file.

:func:`build_report` reads the logs (:mod:`cmmvib.report.runs`), makes the tables
(:mod:`cmmvib.report.tables`) and figures (:mod:`cmmvib.report.figures`);
:func:`write_report` writes one self-contained HTML file (:mod:`cmmvib.report.html`)
or a Markdown file with its PNGs in a folder beside it (:mod:`cmmvib.report.markdown`).
``Report.timings`` holds the seconds spent reading, computing metrics, plotting and
writing.
"""

import datetime
import os
import pathlib
import time
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version

from cmmvib.cosim.errors import DataError
from cmmvib.report.runs import choose_baseline, load_runs
from cmmvib.report.tables import all_tables

__all__ = ["FORMATS", "Section", "Report", "build_report", "write_report"]

#: Output formats of :func:`write_report`.
FORMATS = ("html", "md")


@dataclass
class Section:
    """A titled group of figures, with notes on what could not be drawn."""

    title: str
    figures: list = field(default_factory=list)
    notes: list = field(default_factory=list)


@dataclass
class Report:
    """Everything a report shows.

    Attributes
    ----------
    title : str
    generated : str
        Who and when: ``cmmvib <version>, <UTC time>``; the time is ``SOURCE_DATE_EPOCH``
        when that is set (a reproducible report).
    runs : list of RunRecord
    baseline_index : int
    tables : list of Table
    sections : list of Section
    timings : dict
        Seconds: ``reading``, ``metrics``, ``plotting`` and, after :func:`write_report`,
        ``writing``.
    """

    title: str
    generated: str
    runs: list
    baseline_index: int
    tables: list
    sections: list
    timings: dict = field(default_factory=dict)

    @property
    def figures(self):
        """Every figure, in page order."""
        return [f for s in self.sections for f in s.figures]

    @property
    def baseline(self):
        """The baseline run."""
        return self.runs[self.baseline_index]


def _version():
    try:
        return version("cmmvib")
    except PackageNotFoundError:  # pragma: no cover - running from a bare checkout
        return "unknown"


def _motion(record):
    """The motion program a run followed: each event's label, time [s], kind, direction,
    commanded speed [m/s] and move duration [s] (a move at another speed is another move,
    whatever its times)."""
    events = record.log.metadata.get("cmmvib.run", {}).get("motion_events", [])

    def number(value):
        return None if value is None else round(float(value), 9)

    return [(e.get("label"), number(e.get("time_s", 0.0)), e.get("kind"), e.get("direction"),
             number(e.get("commanded_speed_m_per_s")), number(e.get("duration_s")))
            for e in events]


def _describe_j(definition):
    step = definition["sample_time_s"]
    rate = f"{1.0 / step:g} Hz" if step else "unknown rate"
    return f"{definition['samples']} samples at {rate}, metrics.baseline {definition['baseline']}"


def _differ(own, reference):
    """True if two J(s) definitions differ in a part both logs tell (None: not told)."""
    return any(own[key] != reference[key] for key in own
               if own[key] is not None and reference[key] is not None)


def _note_other_motion(runs, baseline_index):
    """A note on each run whose motion program is not the baseline's: its improvements
    compare different moves (a folder can hold the logs of several scenarios). A run whose
    J(s) is another quantity than the baseline's (another window, sample rate or
    ``metrics.baseline``) gets no improvement at all (``improvement_refused``), and a note.
    A log of fewer than two samples (a run that failed at its first step) does not tell its
    sample time: that part is not compared (the log's own notes say how far the run got)."""
    baseline = runs[baseline_index]
    reference = _motion(baseline)
    reference_j = baseline.j_definition()
    for record in runs:
        if record is baseline:
            continue
        if _motion(record) != reference:
            record.notes.append(
                f"its motion program (scenario '{record.scenario_name}') is not the baseline's "
                f"({baseline.label}, scenario '{baseline.scenario_name}'): its improvements "
                "compare different moves")
        own_j = record.j_definition()
        if own_j is not None and reference_j is not None and _differ(own_j, reference_j):
            record.improvement_refused = (
                f"its J(s) is over {_describe_j(own_j)}, the baseline's ({baseline.label}) over "
                f"{_describe_j(reference_j)}: not the same quantity, so no improvement is shown "
                "(run both with the same timing.controller_step and metrics)")
            record.notes.append(record.improvement_refused)


def build_report(paths, baseline=None, title=None):
    """Build the report of one or more runs.

    Parameters
    ----------
    paths : sequence of str or pathlib.Path
        MCAP logs (or folders of them).
    baseline : str, optional
        The run the improvements are computed against (label, case name or log file);
        default: the case ``none`` if present, else the first run.
    title : str, optional
        Page title (default from the scenario names).

    Returns
    -------
    Report

    Raises
    ------
    DataError
        A file is missing or not an MCAP log, or ``baseline`` matches no run.
    """
    # matplotlib is imported here, not at module import: the cmmvib command line loads
    # this module for every command.
    from cmmvib.report.figures import (prediction_figure, spectrum_figures, sweep_figure,
                                       timeline_figure, vibration_figures)

    runs = load_runs(paths)
    baseline_index = choose_baseline(runs, baseline)
    _note_other_motion(runs, baseline_index)
    timings = {"reading": sum(r.timings["reading"] for r in runs),
               "metrics": sum(r.timings["metrics"] for r in runs)}
    start = time.perf_counter()
    tables = all_tables(runs, baseline_index)
    timings["metrics"] += time.perf_counter() - start
    start = time.perf_counter()
    vibration, vibration_notes = vibration_figures(runs, baseline_index)
    spectrum, spectrum_notes = spectrum_figures(runs, baseline_index)
    sweep = sweep_figure(runs, baseline_index)
    sections = [Section("Sweep overview", [sweep])] if sweep is not None else []
    sections += [Section("Vibration around each event (Fig. 8)", vibration, vibration_notes),
                Section("Output spectrum (Fig. 9)", spectrum, spectrum_notes)]
    for number, record in enumerate(runs, start=1):
        section = Section(f"Run {record.label}: command, model order and prediction (Fig. 5, 6/7)")
        for make in (timeline_figure, prediction_figure):
            figure, notes = make(record, number)
            if figure is not None:
                section.figures.append(figure)
            section.notes.extend(notes)
        sections.append(section)
    timings["plotting"] = time.perf_counter() - start
    scenarios = list(dict.fromkeys(r.scenario_name for r in runs))
    title = title or f"cmmvib report: {', '.join(scenarios)}"
    now = _made_at().strftime("%Y-%m-%d %H:%M UTC")
    return Report(title, f"cmmvib {_version()}, {now}", runs, baseline_index, tables, sections, timings)


def _made_at():
    """The time a report says it was made at: ``SOURCE_DATE_EPOCH`` (seconds since 1970,
    UTC) when set, so that the same logs give the same file byte for byte (the
    reproducible-builds convention), else now.

    Raises
    ------
    DataError
        ``SOURCE_DATE_EPOCH`` is set but not a whole number of seconds.
    """
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    if epoch is None or epoch == "":
        return datetime.datetime.now(datetime.timezone.utc)
    try:
        return datetime.datetime.fromtimestamp(int(epoch), datetime.timezone.utc)
    except (ValueError, OverflowError, OSError):
        raise DataError(f"SOURCE_DATE_EPOCH is {epoch!r}: expected a whole number of seconds since "
                        "1970-01-01 UTC (unset it for the current time)") from None


def write_report(report, path, format="html"):
    """Write a report.

    Parameters
    ----------
    report : Report
    path : str or pathlib.Path
        The HTML or Markdown file. For ``md`` the PNGs go to ``<name>_files/`` beside it
        (``report.md_files/``).
    format : {"html", "md"}

    Returns
    -------
    pathlib.Path
        The written file.

    Raises
    ------
    DataError
        Unknown format, or the file cannot be written (names the file).
    """
    from cmmvib.report.html import render_html
    from cmmvib.report.markdown import write_markdown, write_whole

    if format not in FORMATS:
        raise DataError(f"unknown report format '{format}'; expected one of: {', '.join(FORMATS)}",
                        column="format")
    path = pathlib.Path(path)
    start = time.perf_counter()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if format == "html":
            write_whole(path, render_html(report))
        else:
            write_markdown(report, path)
    except OSError as exc:
        raise DataError(f"cannot write the report: {exc.strerror or exc}", file=path) from None
    report.timings["writing"] = time.perf_counter() - start
    return path
