"""Measured data for calibration: a CSV file or the MCAP log of a run, checked against the scenario.

A CSV has a header row and the columns ``time`` [s], ``command`` [V] (the velocity
command sent to the servo: reference plus control), ``accel`` [V] (the sampled
accelerometer) and optionally ``position`` [m]; any column name can be mapped. Cell
validation is :func:`cmmvib.ident.data.read_csv_columns` (non-numbers, NaN/inf gaps,
time not increasing: a :class:`~cmmvib.cosim.errors.DataError` naming row and column).
An MCAP log of ``cmmvib run`` gives ``controller.velocity_command``,
``controller.measurement`` and ``plant.carriage_position`` by default (for a third-party
plant, the variable the log's ``plant_mapping`` names for ``carriage_position``).

The samples must be at the scenario's controller step ``T`` (:func:`check_sample_times`):
the median interval within :data:`INTERVAL_TOLERANCE` of ``T`` (else the data's rate is
not the scenario's); every interval within :data:`INTERVAL_TOLERANCE` of ``T`` (a real
logger's time stamps jitter by microseconds; a gap or a repeated sample is a whole step);
and every time stamp within :data:`DRIFT_TOLERANCE` steps of ``first + k T`` (a clock
whose rate is off accumulates). Sample k is then taken at ``k T`` from the first sample,
as the replay has it.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.optimize

from cmmvib.calibrate.diagnostics import MAX_LAG, MIN_SAMPLES, SEGMENT
from cmmvib.cosim.errors import DataError
from cmmvib.ident.data import held_at, read_csv_columns, resolve_signal

__all__ = ["CSV_COLUMNS", "MCAP_COLUMNS", "INTERVAL_TOLERANCE", "DRIFT_TOLERANCE", "MeasuredData",
           "check_sample_times", "read_measured_data"]

#: Default column names of a CSV file: role -> column.
CSV_COLUMNS = {"time": "time", "command": "command", "accel": "accel", "position": "position"}
#: Default signals of an MCAP log of a run: role -> "slave.variable".
MCAP_COLUMNS = {"command": "controller.velocity_command", "accel": "controller.measurement",
                "position": "plant.carriage_position"}
#: Largest relative deviation of the median sample interval, and of any one interval,
#: from the controller step. A logger's time stamps jitter by microseconds (2 us of
#: jitter on each stamp moves an interval of 2.5 ms by up to ~0.5 %), a float written
#: to 1 us at Unix-epoch seconds is off by up to 1.5 us; a missing or repeated sample
#: is 100 %.
INTERVAL_TOLERANCE = 0.01
#: Largest deviation of a time stamp from ``first + k * step`` [steps]: beyond half a
#: step, sample k's stamp is nearer another sample's slot than its own (the data's rate
#: is not the scenario's, even if each interval is within :data:`INTERVAL_TOLERANCE`).
DRIFT_TOLERANCE = 0.5


@dataclass(frozen=True)
class MeasuredData:
    """Measured signals at the controller rate.

    Attributes
    ----------
    time_s : numpy.ndarray
        ``k * step`` from the first sample [s] (the data's own stamps are checked against
        it by :func:`check_sample_times`).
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


def _rate(interval_s):
    return f"{interval_s:.9g} s ({1.0 / interval_s:.6g} Hz)" if interval_s > 0 else f"{interval_s:g} s"


def _stamp_resolution(time_s, step_s):
    """The resolution the time stamps were written to [s] (1e-3 for '%.3f'), when it is
    coarser than the interval tolerance, finer than half a step and not a whole fraction of
    the step (it then explains intervals one resolution either side of the step); else 0.
    The coarsest decade (1e-2 ... 1e-6 s) of which every stamp, from the first, is a whole
    multiple (to a thousandth of it, or the float's spacing at the stamps' size)."""
    for resolution in (1e-2, 1e-3, 1e-4, 1e-5, 1e-6):
        if not INTERVAL_TOLERANCE * step_s < resolution < 0.5 * step_s:
            continue
        if abs(step_s / resolution - round(step_s / resolution)) < 1e-6:
            continue  # (the step is a whole number of it: the rounding moves no interval)
        time = np.asarray(time_s, dtype=float)
        units = (time - time[0]) / resolution  # (from the first: epoch stamps keep their digits)
        # to a thousandth, or to the float's own spacing at the stamps' size (epoch
        # seconds, 1.7e9, are spaced 2.4e-7 s apart: 0.0024 of 0.1 ms)
        allowed = 1e-3 + 4.0 * float(np.spacing(np.max(np.abs(time)))) / resolution
        if np.all(np.abs(units - np.round(units)) < allowed):
            return resolution
    return 0.0


def _minimax_residual(time_s, resolution):
    """Each stamp less the line ``a + b k`` whose largest distance to any stamp is least
    (the half-range of ``t_k - b k`` is convex in ``b``: a bounded scalar search about the
    least-squares slope, within 4 resolutions over the record)."""
    k = np.arange(time_s.size, dtype=float)
    slope = float(np.polyfit(k, time_s, 1)[0]) if time_s.size > 1 else 0.0
    reach = 4.0 * resolution / max(time_s.size - 1, 1)

    def half_range(b):
        r = time_s - b * k
        return 0.5 * float(r.max() - r.min())

    best = scipy.optimize.minimize_scalar(half_range, bounds=(slope - reach, slope + reach),
                                          method="bounded",
                                          options={"xatol": 1e-6 * resolution / max(time_s.size, 1)})
    r = time_s - best.x * k
    return r - 0.5 * (r.max() + r.min())


def check_sample_times(path, time_s, step_s, column, rows):
    """Check that the time stamps are samples at the controller step; raise DataError if not.

    Parameters
    ----------
    path : str or pathlib.Path
        For the message.
    time_s : numpy.ndarray
        The data's time stamps [s] (increasing).
    step_s : float
        The scenario's controller step [s].
    column : str
        The time column (or signal) named in the message.
    rows : numpy.ndarray or int
        Each sample's row in the file, or the row (sample index) of the first sample.

    Raises
    ------
    DataError
        Naming the row and saying what is wrong: the data's rate is not the scenario's
        (median interval, or time stamps drifting by more than :data:`DRIFT_TOLERANCE`
        steps), a gap (missing samples), a repeated sample, or jitter beyond
        :data:`INTERVAL_TOLERANCE`. Times are given from the first sample.
    """
    time_s = np.asarray(time_s, dtype=float)
    steps = np.diff(time_s)
    if not steps.size:
        return
    step_s = float(step_s)

    def row(index):
        return int(rows[index]) if np.ndim(rows) else int(rows) + int(index)

    def where(k):  # interval k: from sample k to k + 1
        return (f"(time {round(time_s[k] - time_s[0], 6):.9g} -> "
                f"{round(time_s[k + 1] - time_s[0], 6):.9g} s from the first sample)")

    resample = "resample the data to the controller rate or set timing.controller_step"
    # stamps written to a resolution coarser than the 1 % tolerance (1 ms at 400 Hz: '%.3f')
    # give intervals one resolution either side of the step; each stamp is still within
    # half a resolution of k * T, which the drift check below requires
    resolution = _stamp_resolution(time_s, step_s)
    tolerance = max(INTERVAL_TOLERANCE * step_s, resolution)
    if resolution:  # over spans of m intervals, where the rounding is within the tolerance
        m = min(steps.size, int(np.ceil(resolution / (0.5 * INTERVAL_TOLERANCE * step_s))))
        median = float(np.median((time_s[m:] - time_s[:-m]) / m))
    else:
        median = float(np.median(steps))
    if abs(median - step_s) > INTERVAL_TOLERANCE * step_s:
        ratio = median / step_s
        unit = ""
        if abs(ratio / 1000.0 - 1.0) < 0.01:
            unit = " (the time is in ms? it must be in s)"
        elif abs(ratio * 1000.0 - 1.0) < 0.01:
            unit = " (the time is in ks? it must be in s)"
        k = int(np.r_[np.flatnonzero(np.abs(steps - step_s) > tolerance), 0][0])
        raise DataError(f"the data's sample interval, the "
                        f"{'median over spans of several' if resolution else 'median of its'} intervals, is "
                        f"{_rate(median)}; it does not match the scenario's controller step "
                        f"{_rate(step_s)}{unit}: the data's rate is not the scenario's; {resample}",
                        file=path, row=row(k + 1), column=column)
    bad = np.flatnonzero(np.abs(steps - step_s) > tolerance)
    if bad.size:
        k = int(bad[0])
        interval = float(steps[k])
        if interval >= 1.5 * step_s:
            missing = int(round(interval / step_s)) - 1
            what = (f"is a gap of {interval / step_s:.3g} controller steps: about {missing} "
                    f"sample{'s' if missing != 1 else ''} missing here; the replay takes sample "
                    "k at k times the step, so cut the data at the gap (calibrate each part) "
                    "or fill the gap")
        elif interval <= 0.5 * step_s:
            what = (f"is {interval / step_s:.3g} of a controller step: a repeated or inserted "
                    "sample; remove it")
        else:
            what = (f"differs from the scenario's controller step {step_s:g} s by "
                    f"{100 * abs(interval / step_s - 1):.3g} %, more than the "
                    f"{100 * tolerance / step_s:g} % a logger's jitter may be"
                    + (f" with stamps written to {resolution:g} s" if resolution else "")
                    + ": the time stamps are not those of samples at the controller step")
        raise DataError(f"the sample interval {interval:.9g} s {where(k)} {what}",
                        file=path, row=row(k + 1), column=column)
    k = np.arange(time_s.size)
    deviation = (time_s - time_s[0]) - k * step_s
    off = np.flatnonzero(np.abs(deviation) > DRIFT_TOLERANCE * step_s)
    if off.size:
        j = int(off[0])
        slope = float(np.polyfit(k, time_s - time_s[0], 1)[0])
        raise DataError(
            f"the time stamps drift from the controller step: sample {j}, at "
            f"{round(time_s[j] - time_s[0], 6):.9g} s from the first sample, is stamped "
            f"{abs(deviation[j]) * 1e3:.4g} ms {'later' if deviation[j] > 0 else 'earlier'} than "
            f"{j} x {step_s:g} s, more than {DRIFT_TOLERANCE:g} of a step (each interval is "
            f"within {100 * tolerance / step_s:g} %"
            + (f" with stamps written to {resolution:g} s" if resolution else "")
            + f", but they add up); their mean interval is "
            f"{_rate(slope)}, {1e6 * (slope / step_s - 1):+.0f} ppm from the scenario's: the "
            f"data's rate is not the scenario's; {resample}",
            file=path, row=row(j), column=column)
    if resolution:
        # a rounded stamp is within half its resolution of the sample's time: about the
        # line nearest to all stamps at once (minimax; a clock's rate error is the drift
        # check's), no further than that plus a logger's jitter. (A least-squares line is
        # tilted by the ties, every other stamp at 400 Hz to 1 ms, by up to 0.07 ms.)
        residual = _minimax_residual(time_s - time_s[0], resolution)
        bound = 0.5 * resolution + INTERVAL_TOLERANCE * step_s
        if np.max(np.abs(residual)) > bound:
            # which: about the line through the stamps' median (the minimax line sits
            # halfway between the samples in their places and those that are not)
            residual = residual - float(np.median(residual))
            off = np.flatnonzero(np.abs(residual) > bound)
            j = int(off[0]) if off.size else int(np.argmax(np.abs(residual)))
            raise DataError(
                f"sample {j}, at {round(time_s[j] - time_s[0], 6):.9g} s from the first "
                f"sample, is stamped {abs(residual[j]) * 1e3:.4g} ms "
                f"{'later' if residual[j] > 0 else 'earlier'} than its place on the line "
                f"through the stamps, more than half their resolution ({resolution:g} s) plus "
                f"{100 * INTERVAL_TOLERANCE:g} % of a step of jitter ({bound * 1e3:.4g} ms): "
                "the sample was not taken at its place on the controller step",
                file=path, row=row(j), column=column)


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
        Missing file or column, bad cell, time not increasing, time stamps that are not
        samples at the controller step (:func:`check_sample_times`), fewer than
        :data:`MIN_SAMPLES` samples.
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
    check_sample_times(path, time_s, step_s, names["time"], rows)
    return MeasuredData(np.arange(time_s.size) * step_s, data[names["command"]], data[names["accel"]],
                        data.get(names["position"]), str(path), _read_columns(names, data.get(names["position"])))


def _read_columns(names, position):
    """``names`` without the optional position when the data has none (it is not read from)."""
    return names if position is not None else {k: v for k, v in names.items() if k != "position"}


def _read_mcap(path, step_s, names, position_required=False):
    from cmmvib.cosim.logreader import read_log

    log = read_log(path)
    if not position_required:
        # A third-party plant logs its carriage position under its own variable name (the
        # run's plant_mapping, in the role's unit m): the default is the role's variable.
        mapped = log.metadata.get("cmmvib.run", {}).get("plant_mapping", {}).get("carriage_position")
        if isinstance(mapped, str) and names["position"] == MCAP_COLUMNS["position"]:
            names = {**names, "position": f"plant.{mapped}"}
    t_accel, accel = (np.asarray(a, dtype=float) for a in resolve_signal(log, names["accel"], path))
    t_cmd, command = (np.asarray(a, dtype=float) for a in resolve_signal(log, names["command"], path))
    for name, times, values in ((names["accel"], t_accel, accel), (names["command"], t_cmd, command)):
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise DataError(f"value {float(values[bad[0]])!r} is not finite (sample {bad[0]})",
                            file=path, row=int(bad[0]), column=name)
        back = np.flatnonzero(np.diff(times) <= 0.0)
        if back.size:
            raise DataError(f"time does not increase at sample {back[0] + 1}",
                            file=path, row=int(back[0] + 1), column=name)
    if t_accel.size < 3:
        raise DataError(f"only {t_accel.size} samples", file=path, column=names["accel"])
    check_sample_times(path, t_accel, step_s, names["accel"], rows=0)

    def held(times, values, name):  # (1e-12: the plant's fine-step times against the controller's)
        return held_at(times, values, t_accel, name, names["accel"], path, over="the accelerometer's",
                       unknown="its value at the last {} samples", slack=1e-12)

    position = None
    if position_required or (names.get("position") and (
            names["position"] in log.signals
            or any(k.endswith("." + names["position"]) for k in log.signals))):
        # (given explicitly, it must be there: resolve_signal names what the log has)
        t_pos, pos = (np.asarray(a, dtype=float) for a in resolve_signal(log, names["position"], path))
        position = held(t_pos, pos, names["position"])
    return MeasuredData(np.arange(t_accel.size) * step_s, held(t_cmd, command, names["command"]), accel,
                        position, str(path), _read_columns(names, position))
