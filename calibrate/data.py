"""Measured data for calibration: a CSV file or the MCAP log of a run, checked against the scenario.

A CSV has a header row and the columns ``time`` [s], ``command`` [V] (the velocity
command sent to the servo: reference plus control), ``accel`` [V] (the sampled
accelerometer) and optionally ``position`` [m]; any column name can be mapped. Cell
validation is :func:`cmmvib.ident.data.read_csv_columns` (non-numbers, NaN/inf gaps,
time not increasing: a :class:`~cmmvib.cosim.errors.DataError` naming row and column).
An MCAP log of ``cmmvib run`` gives ``controller.velocity_command``,
``controller.measurement`` and ``plant.carriage_position`` by default.

The samples must be at the scenario's controller step: every time step must equal it
to 1 part in 10^6 (else a DataError naming the row); time is taken from the first
sample (sample k at ``k * step``).
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cmmvib.calibrate.diagnostics import MAX_LAG, MIN_SAMPLES, SEGMENT
from cmmvib.cosim.errors import DataError
from cmmvib.ident.data import check_uniform_sampling, read_csv_columns, resolve_signal

__all__ = ["CSV_COLUMNS", "MCAP_COLUMNS", "MeasuredData", "read_measured_data"]

#: Default column names of a CSV file: role -> column.
CSV_COLUMNS = {"time": "time", "command": "command", "accel": "accel", "position": "position"}
#: Default signals of an MCAP log of a run: role -> "slave.variable".
MCAP_COLUMNS = {"command": "controller.velocity_command", "accel": "controller.measurement",
                "position": "plant.carriage_position"}
#: Relative tolerance on the sample interval.
STEP_TOLERANCE = 1e-6


@dataclass(frozen=True)
class MeasuredData:
    """Measured signals at the controller rate.

    Attributes
    ----------
    time_s : numpy.ndarray
        From the first sample [s].
    command, accel : numpy.ndarray
        [V].
    position : numpy.ndarray or None
        [m], when the data has it.
    source : str
    columns : dict
        Role -> the column or signal it was read from.
    """

    time_s: np.ndarray
    command: np.ndarray
    accel: np.ndarray
    position: np.ndarray | None
    source: str
    columns: dict


def _check_step(path, time_s, step_s, time_column, rows):
    check_uniform_sampling(
        path, time_s, time_column, rows, interval=step_s, tolerance=STEP_TOLERANCE,
        mismatch=(f"does not match the scenario's controller step {step_s:g} s ({1.0 / step_s:g} Hz); "
                  "resample the data or set timing.controller_step"))


def read_measured_data(path, step_s, columns=None):
    """Read and check measured data.

    Parameters
    ----------
    path : str or pathlib.Path
        ``.mcap`` (a run's log) or CSV.
    step_s : float
        The scenario's controller step [s].
    columns : dict, optional
        Role (``time``, ``command``, ``accel``, ``position``) -> column name, overriding
        :data:`CSV_COLUMNS` or :data:`MCAP_COLUMNS`.

    Returns
    -------
    MeasuredData

    Raises
    ------
    DataError
        Missing file or column, bad cell, time not increasing, a sample interval that is
        not the controller step, fewer than :data:`MIN_SAMPLES` samples.
    """
    path = Path(path)
    given = {k: v for k, v in (columns or {}).items() if v}
    if path.suffix.lower() == ".mcap":
        measured = _read_mcap(path, step_s, {**MCAP_COLUMNS, **given}, "position" in given)
    else:
        measured = _read_csv(path, step_s, given)
    count = measured.time_s.size
    if count < MIN_SAMPLES:
        raise DataError(f"only {count} samples ({count * step_s:g} s); the residual diagnostics need "
                        f"at least {MIN_SAMPLES} ({MIN_SAMPLES * step_s:g} s at the controller step: "
                        f"spectra in segments of {SEGMENT}, whiteness over lags 1..{MAX_LAG})",
                        file=path)
    return measured


def _read_csv(path, step_s, given):
    names = {**CSV_COLUMNS, **given}
    hint = "map columns with --time-column, --command-column, --accel-column, --position-column"
    required = [names["time"], names["command"], names["accel"]]
    if "position" in given:  # named with --position-column: it must be there, like the others
        required.append(names["position"])
    data, rows = read_csv_columns(path, required, optional=[names["position"]],
                                  time_column=names["time"], hint=hint,
                                  min_rows=0,  # (read_measured_data says why it needs MIN_SAMPLES)
                                  row_numbers=True)
    time_s = data[names["time"]]
    _check_step(path, time_s, step_s, names["time"], rows)
    return MeasuredData(time_s - (time_s[0] if time_s.size else 0.0), data[names["command"]], data[names["accel"]],
                        data.get(names["position"]), str(path), names)


def _read_mcap(path, step_s, names, position_required=False):
    from cmmvib.cosim.logreader import read_log

    log = read_log(path)
    t_accel, accel = (np.asarray(a, dtype=float) for a in resolve_signal(log, names["accel"], path))
    t_cmd, command = (np.asarray(a, dtype=float) for a in resolve_signal(log, names["command"], path))
    for name, times, values in ((names["accel"], t_accel, accel), (names["command"], t_cmd, command)):
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise DataError(f"value {values[bad[0]]!r} is not finite (sample {bad[0]})",
                            file=path, row=int(bad[0]), column=name)
        back = np.flatnonzero(np.diff(times) <= 0.0)
        if back.size:
            raise DataError(f"time does not increase at sample {back[0] + 1}",
                            file=path, row=int(back[0] + 1), column=name)
    if t_accel.size < 3:
        raise DataError(f"only {t_accel.size} samples", file=path, column=names["accel"])
    _check_step(path, t_accel, step_s, names["accel"], rows=0)

    def held(times, values, name):
        index = np.searchsorted(times, t_accel + 1e-12, side="right") - 1
        if index[0] < 0:
            raise DataError(f"starts at {times[0]} s, after the accelerometer ({t_accel[0]} s)",
                            file=path, column=name)
        return values[index]

    position = None
    if position_required or (names.get("position") and (
            names["position"] in log.signals
            or any(k.endswith("." + names["position"]) for k in log.signals))):
        # (given explicitly, it must be there: resolve_signal names what the log has)
        t_pos, pos = (np.asarray(a, dtype=float) for a in resolve_signal(log, names["position"], path))
        position = held(t_pos, pos, names["position"])
    return MeasuredData(t_accel - t_accel[0], held(t_cmd, command, names["command"]), accel,
                        position, str(path), names)
