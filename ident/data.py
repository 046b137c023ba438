"""Read the input and output signals to identify: a CSV file or an MCAP log of a run.

A CSV has a header row; it must hold a ``time`` column (s, strictly increasing, one
sample interval; another name can be given) and the named input and output columns; every cell of those columns must be a
finite number. Errors are :class:`~cmmvib.cosim.errors.DataError` naming the
file, the row (the line number in the file, the header being row 1) and the
column.
"""

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cmmvib.cosim.errors import DataError, decode_utf8

#: The first bytes of every MCAP file.
MCAP_MAGIC = b"\x89MCAP0\r\n"

__all__ = ["Signals", "read_signals", "read_csv_signals", "read_csv_columns", "resolve_signal",
           "held_at", "check_uniform_sampling", "INTERVAL_TOLERANCE"]

#: Column names used when the caller names none: of a CSV ...
DEFAULT_INPUT_COLUMN = "velocity_command"
DEFAULT_OUTPUT_COLUMN = "accelerometer"
#: ... and of a run's MCAP log: the command the controller sent and the accelerometer it
#: sampled (12-bit A/D, controller rate), what its own identifier sees.
DEFAULT_MCAP_INPUT_COLUMN = "controller.velocity_command"
DEFAULT_MCAP_OUTPUT_COLUMN = "controller.measurement"
TIME_COLUMN = "time"


@dataclass(frozen=True)
class Signals:
    """Time, input and output of a recording.

    Parameters
    ----------
    time_s, input, output : numpy.ndarray
    input_name, output_name : str
    source : str
        The file they were read from.
    """

    time_s: np.ndarray
    input: np.ndarray
    output: np.ndarray
    input_name: str
    output_name: str
    source: str


#: The most a sample interval may differ from the recording's median interval, relative:
#: an ARX model is a model per sample, so a dropped or repeated sample misplaces every lag.
INTERVAL_TOLERANCE = 0.01


def check_uniform_sampling(path, time_s, column, rows, interval=None, tolerance=INTERVAL_TOLERANCE,
                           mismatch=None):
    """Raise DataError unless every sample interval of ``time_s`` is ``interval`` (default:
    the recording's median) within ``tolerance`` of it, naming the row of the first other one
    (``rows``: each sample's row, or the row of the first sample when they follow on), with
    its times from the first sample, to 1 us (absolute ones, Unix-epoch seconds, would print
    as 1.7e+09 -> 1.7e+09 s). ``mismatch`` says what the interval should be and what to do (the default: uniform)."""
    steps = np.diff(np.asarray(time_s, dtype=float))
    if not steps.size:
        return
    reference = float(np.median(steps)) if interval is None else float(interval)
    bad = np.flatnonzero(np.abs(steps - reference) > tolerance * reference)
    if bad.size:
        k = int(bad[0])
        mismatch = mismatch or (
            f"is not the recording's {reference:.9g} s ({1.0 / reference:.6g} Hz): the models "
            "need uniformly sampled data; resample it or cut it at the gap")
        raise DataError(
            f"the sample interval {steps[k]:.9g} s (time {round(time_s[k] - time_s[0], 6):.9g} -> "
            f"{round(time_s[k + 1] - time_s[0], 6):.9g} s from the first sample) "
            f"{mismatch}", file=path, row=_row(rows, k + 1), column=column)


def _row(rows, index):
    """The row of sample ``index``: from the rows read, or counted on from the first."""
    return int(rows[index]) if np.ndim(rows) else int(rows) + index


def read_signals(path, input_column=None, output_column=None, time_column=TIME_COLUMN):
    """Read the signals of a recording: a CSV file, or an MCAP log of a run (``.mcap``).

    Parameters
    ----------
    path : str or pathlib.Path
    input_column, output_column : str, optional
        Default: :data:`DEFAULT_INPUT_COLUMN` and :data:`DEFAULT_OUTPUT_COLUMN` for a CSV,
        :data:`DEFAULT_MCAP_INPUT_COLUMN` and :data:`DEFAULT_MCAP_OUTPUT_COLUMN` for a log.
    time_column : str, optional
        A CSV's time column [s] (default ``time``).

    Returns
    -------
    Signals

    Raises
    ------
    DataError
        On any invalid content (names row and column), a missing file or signal, or a
        sample interval that is not uniform (:func:`check_uniform_sampling`).

    Notes
    -----
    In an MCAP log a column is a signal ``"slave.variable"``, or just ``"variable"``
    when one slave has it; the input is sampled (zero-order hold) at the output's times.
    """
    path = Path(path)
    if path.suffix.lower() == ".mcap":
        signals = _read_mcap(path, input_column or DEFAULT_MCAP_INPUT_COLUMN,
                             output_column or DEFAULT_MCAP_OUTPUT_COLUMN)
        check_uniform_sampling(path, signals.time_s, signals.output_name, rows=0)
        return signals
    signals, rows = read_csv_signals(path, input_column or DEFAULT_INPUT_COLUMN,
                                     output_column or DEFAULT_OUTPUT_COLUMN, time_column,
                                     row_numbers=True)
    check_uniform_sampling(path, signals.time_s, time_column, rows)
    return signals


def read_csv_signals(path, input_column=DEFAULT_INPUT_COLUMN, output_column=DEFAULT_OUTPUT_COLUMN,
                     time_column=TIME_COLUMN, row_numbers=False):
    """Read and validate the time, input and output columns of a CSV file.

    Parameters
    ----------
    path : str or pathlib.Path
    input_column, output_column, time_column : str
    row_numbers : bool, optional
        Also return each sample's row in the file (``(signals, rows)``).

    Returns
    -------
    Signals

    Raises
    ------
    DataError
        Missing file or column, non-numeric or non-finite cell, non-increasing
        time, fewer than 3 rows.
    """
    columns, rows = read_csv_columns(path, [time_column, input_column, output_column],
                                     time_column=time_column, row_numbers=True,
                                     hint="choose columns with --time/--input/--output")
    signals = Signals(
        time_s=columns[time_column],
        input=columns[input_column],
        output=columns[output_column],
        input_name=input_column,
        output_name=output_column,
        source=str(Path(path)),
    )
    return (signals, rows) if row_numbers else signals


def read_csv_columns(path, columns, optional=(), time_column=TIME_COLUMN, hint="", min_rows=3,
                     row_numbers=False):
    """Read and validate named columns of a CSV file with a header row.

    Parameters
    ----------
    path : str or pathlib.Path
    columns : sequence of str
        Required columns; every cell must be a finite number.
    optional : sequence of str, optional
        Columns read the same way when the header has them.
    time_column : str or None, optional
        The column that must increase strictly (one of ``columns``); None: no check.
    hint : str, optional
        Appended to the missing-column message (e.g. which option chooses columns).
    min_rows : int, optional
        Fewer data rows are an error (the caller may check a larger minimum itself).
    row_numbers : bool, optional
        Also return each value's row (line number in the file; blank lines are skipped).

    Returns
    -------
    dict
        Column name -> float ndarray, for the required columns and the optional ones found;
        with ``row_numbers``, ``(that dict, int ndarray of rows)``.

    Raises
    ------
    DataError
        Missing file or column, a column read that the header names more than once,
        non-numeric or non-finite cell (row and column named: the header is row 1),
        non-increasing time, fewer than 3 data rows.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise DataError(f"cannot open the data file: {exc.strerror}", file=path) from exc
    if raw.startswith(MCAP_MAGIC):
        raise DataError("this is an MCAP log, read as CSV because its name does not end in .mcap: "
                        "rename it to .mcap", file=path)
    try:
        text = decode_utf8(raw, strip_bom=True)  # (a spreadsheet's BOM)
    except ValueError as exc:
        raise DataError(str(exc), file=path) from None
    with io.StringIO(text, newline="") as handle:
        reader = csv.reader(handle)
        try:
            header = next(reader)
        except StopIteration:
            raise DataError("the file is empty; expected a header row", file=path, row=1) from None
        header = [name.strip() for name in header]
        wanted = list(columns)
        for name in wanted:
            if name not in header:
                raise DataError(
                    f"missing column; the header has {', '.join(header) or 'no columns'}"
                    + (f" ({hint})" if hint else ""),
                    file=path, row=1, column=name,
                )
        wanted += [name for name in optional if name in header and name not in wanted]
        for name in wanted:  # a second column of the same name would be silently ignored
            where = [i + 1 for i, cell in enumerate(header) if cell == name]
            if len(where) > 1:
                raise DataError(
                    f"the header names this column {len(where)} times, at positions "
                    f"{', '.join(map(str, where[:-1]))} and {where[-1]} (counting from 1); "
                    "rename or remove all but one, so that it is clear which is read",
                    file=path, row=1, column=name,
                )
        positions = [header.index(name) for name in wanted]
        time_slot = wanted.index(time_column) if time_column in wanted else None
        values = [[] for _ in wanted]
        rows = []
        previous_time = -math.inf
        for row_number, row in enumerate(reader, start=2):
            if not row or all(not cell.strip() for cell in row):
                continue
            rows.append(row_number)
            for slot, (name, position) in enumerate(zip(wanted, positions)):
                cell = row[position].strip() if position < len(row) else ""
                try:
                    value = float(cell)
                except ValueError:
                    raise DataError(
                        f"'{cell}' is not a number", file=path, row=row_number, column=name
                    ) from None
                if not math.isfinite(value):
                    raise DataError(
                        f"'{cell}' is not finite; remove or interpolate the sample",
                        file=path, row=row_number, column=name,
                    )
                values[slot].append(value)
            if time_slot is not None:
                time_value = values[time_slot][-1]
                if time_value <= previous_time:
                    raise DataError(
                        f"time {time_value!r} s does not increase (previous {previous_time!r} s)",
                        file=path, row=row_number, column=time_column,
                    )
                previous_time = time_value
    if len(values[0]) < min_rows:
        raise DataError(f"only {len(values[0])} data rows; need at least {min_rows}", file=path)
    data = {name: np.array(column) for name, column in zip(wanted, values)}
    return (data, np.array(rows, dtype=int)) if row_numbers else data


def resolve_signal(log, name, path):
    """Find ``name`` ("slave.variable", or a variable name unique among slaves) in a log.

    Returns ``(time_s, values)``; DataError naming the file and the column otherwise.
    """
    if name in log.signals:
        return log.signals[name]
    matches = sorted(key for key in log.signals if key.split(".", 1)[-1] == name)
    if len(matches) == 1:
        return log.signals[matches[0]]
    if not matches:
        raise DataError(
            f"the log has no signal '{name}'; it has: {', '.join(sorted(log.signals))}"
            if log.signals else f"the log has no signal '{name}', nor any other",
            file=path, column=name,
        )
    raise DataError(
        f"'{name}' is ambiguous in the log ({', '.join(matches)}); name it as slave.variable",
        file=path, column=name,
    )


def held_at(times, values, at, name, reference, path, *, over, unknown, slack=0.0, advice=""):
    """The log channel ``name`` (samples ``values`` at ``times``) held (zero-order hold)
    at the times ``at`` of the channel ``reference``, refused where the hold would invent it.

    Identical time bases give the values unchanged. The channel must have samples, start
    no later than ``at`` and reach its end: it is held up to one of its own intervals
    after its last sample (the one its next sample would start), no further (in a log cut
    short each slave's channel ends at another time).

    Parameters
    ----------
    times, values : numpy.ndarray
    at : numpy.ndarray
        Increasing times [s], at least one.
    name, reference : str
        The channels' names, for the messages.
    path : str or pathlib.Path
        The log, for the messages.
    over : str
        What ``at`` is, possessive ("the output's").
    unknown : str
        The samples without a value, a format of their count ("the input of its last {}
        samples").
    slack : float
        [s] added to ``at`` (a time written in another rounding).
    advice : str
        Appended to the message of a channel that ends early.

    Raises
    ------
    DataError
        Naming the file and ``name``.
    """
    if not times.size:  # (a channel without messages, as in a log cut short)
        raise DataError(f"the log holds no samples of '{name}'; need it over {over} "
                        f"{at[0]:.9g} .. {at[-1]:.9g} s", file=path, column=name)
    index = np.searchsorted(times, at + slack, side="right") - 1
    if index[0] < 0:
        raise DataError(f"'{name}' starts at {times[0]} s, after '{reference}' ({at[0]} s)",
                        file=path, column=name)
    interval = float(np.median(np.diff(times))) if times.size > 1 else 0.0
    held_until = times[-1] + interval * (1.0 - INTERVAL_TOLERANCE) + slack  # (its next would start)
    if at[-1] > held_until:
        count = at.size - int(np.searchsorted(at, held_until, side="right"))
        raise DataError(f"'{name}' ends at {times[-1]:.9g} s, before '{reference}' ({at[-1]:.9g} s): "
                        f"{unknown.format(count)} is unknown (a log cut short?){advice}",
                        file=path, column=name)
    return values[index]


def _read_mcap(path, input_column, output_column):
    from cmmvib.cosim.logreader import read_log

    log = read_log(path)
    output_time, output_values = resolve_signal(log, output_column, path)
    input_time, input_values = resolve_signal(log, input_column, path)
    output_time = np.asarray(output_time, dtype=float)
    output_values = np.asarray(output_values, dtype=float)
    input_time = np.asarray(input_time, dtype=float)
    input_values = np.asarray(input_values, dtype=float)
    for name, times, values in ((output_column, output_time, output_values),
                                (input_column, input_time, input_values)):
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise DataError(f"value {float(values[bad[0]])!r} is not finite (message sample {bad[0]})",
                            file=path, row=int(bad[0]), column=name)
        steps = np.flatnonzero(np.diff(times) <= 0.0)
        if steps.size:
            raise DataError(f"time does not increase at sample {steps[0] + 1}",
                            file=path, row=int(steps[0] + 1), column=name)
    if output_time.size < 3:
        raise DataError(f"only {output_time.size} samples of '{output_column}'; need at least 3",
                        file=path, column=output_column)
    held = held_at(input_time, input_values, output_time, input_column, output_column, path,
                   over="the output's", unknown="the input of its last {} samples",
                   advice="; choose an input and an output of one slave, which end together")
    return Signals(
        time_s=output_time,
        input=held,
        output=output_values,
        input_name=input_column,
        output_name=output_column,
        source=str(path),
    )
