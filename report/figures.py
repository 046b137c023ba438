"""The figures of a report (matplotlib, Agg), each rendered to PNG bytes.

* :func:`vibration_figures` - the paper's Fig. 8: y around each event, with and without
  control (the baseline in black).
* :func:`spectrum_figures` - Fig. 9: amplitude spectrum of y over the motion part.
* :func:`sweep_figure` - with more runs than :data:`OVERLAY_LIMIT`, J(s) of every run
  and event as grouped bars, the baseline's level as lines: the sweep at a glance.
* :func:`timeline_figure` - the command and, for cases with an identifier, the selected
  model order over time (Fig. 5) with markers for detector alarms, abrupt changes,
  covariance resets, order changes and fallback intervals.
* :func:`prediction_figure` - Fig. 6/7: the two-step-ahead prediction against the
  measured output.

Up to :data:`OVERLAY_LIMIT` runs are overlaid in one figure; with more, each figure
shows the baseline and the next ``OVERLAY_LIMIT - 1`` runs (a sweep gives a row of
figures that each compare against the same baseline). A figure that a log cannot give
is left out and its reason is returned as a note.
"""

import io
import warnings
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

from cmmvib.cosim.metrics import EVENT_LABELS  # noqa: E402
from cmmvib.report.runs import MEASUREMENT  # noqa: E402
from cmmvib.report.tables import CONTROLLER_FLAGS, fallback_reasons, signal_text  # noqa: E402

__all__ = ["OVERLAY_LIMIT", "DPI", "ReportFigure", "overlay_groups", "amplitude_spectrum",
           "two_step_prediction", "PredictionQuality", "prediction_quality", "vibration_figures", "spectrum_figures", "sweep_figure",
           "timeline_figure",
           "prediction_figure"]

#: Most runs drawn in one figure.
OVERLAY_LIMIT = 4
#: Resolution of the PNGs [dots per inch].
DPI = 90
#: Time shown before and (at most) after an event in the vibration figure [s].
PRE_EVENT_S, POST_EVENT_S = 0.1, 2.0
#: Upper end of the spectrum plot [Hz] (the A/D's anti-alias filter is at 50 Hz).
SPECTRUM_MAX_HZ = 100.0

_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
           "tab:pink", "tab:olive", "tab:cyan")
_MARKERS = {"controller.detector_alarm": ("v", "tab:red"),
            "controller.abrupt_change": ("x", "tab:purple"),
            "controller.covariance_reset": ("s", "tab:brown"),
            "controller.direction_change": ("D", "tab:gray")}


@dataclass
class ReportFigure:
    """A rendered figure.

    Attributes
    ----------
    id : str
        Unique in the report (file stem of the PNG in Markdown output).
    title, caption : str
    png : bytes
    """

    id: str
    title: str
    caption: str
    png: bytes


def _png(figure):
    with warnings.catch_warnings():  # a crowded layout is still a figure: no warning for it
        warnings.simplefilter("ignore", UserWarning)
        figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=DPI)
    plt.close(figure)
    return buffer.getvalue()


def _color(position, is_baseline):
    return "black" if is_baseline else _COLORS[position % len(_COLORS)]


def overlay_groups(count, baseline_index, limit=OVERLAY_LIMIT):
    """Indices of the runs of each overlay figure.

    All runs if ``count <= limit``; otherwise the baseline and the next ``limit - 1``
    other runs per figure.
    """
    if count <= limit:
        return [list(range(count))]
    others = [i for i in range(count) if i != baseline_index]
    return [[baseline_index] + others[k:k + limit - 1] for k in range(0, len(others), limit - 1)]


def _legend_label(record, index, baseline_index):
    return record.label + (" (baseline)" if index == baseline_index else "")


def _captions(records, indices):
    return "; ".join(f"{records[i].label}: {records[i].caption()}" for i in indices)


def amplitude_spectrum(values, sample_time_s):
    """Single-sided amplitude spectrum with a Hann window.

    Parameters
    ----------
    values : array_like
        Signal [unit].
    sample_time_s : float
        Sample period [s].

    Returns
    -------
    frequency_hz, amplitude : ndarray
        ``amplitude = 2 |FFT(w y)| / sum(w)``: a sine of amplitude A at a bin frequency
        shows as A [unit].
    """
    y = np.asarray(values, dtype=float)
    window = np.hanning(len(y))
    spectrum = 2.0 * np.abs(np.fft.rfft(y * window)) / np.sum(window)
    return np.fft.rfftfreq(len(y), sample_time_s), spectrum


def two_step_prediction(record):
    """The logged two-step-ahead prediction aligned with the sample it predicts.

    ``controller.y_pred_2`` at sample k is y(k+2|k) of the output with the noise mean
    removed, so the prediction of y(k) is ``y_pred_2(k-2) + noise_mean(k-2)``.

    Returns
    -------
    (time_s, measured_v, predicted_v, steps) or None
        ``steps`` is 2, or 1 when only ``y_pred_1`` is logged; None without either or
        without the measurement.
    """
    for steps in (2, 1):
        name = f"controller.y_pred_{steps}"
        if record.has(name) and record.has(MEASUREMENT):
            break
    else:
        return None
    t, measured = record.log.signal(MEASUREMENT)
    _, predicted = record.log.signal(name)
    mean = np.zeros_like(predicted)
    if record.has("controller.noise_mean"):
        mean = np.nan_to_num(record.log.signal("controller.noise_mean")[1], nan=0.0)
    count = min(len(t), len(predicted))
    aligned = np.full(count, np.nan)
    aligned[steps:] = (predicted + mean)[:count - steps]
    return t[:count], measured[:count], aligned, steps


def _event_lines(axis, record):
    for event in record.run_metadata.get("motion_events", []) or []:
        axis.axvline(event["time_s"], color="0.6", ls=":", lw=0.8)


def _runs_with_events(records, baseline_index, missing):
    """(indices of the runs with metrics and events, a note for each other run, the baseline).

    The baseline is `baseline_index` if that run is usable, else the first usable run
    (None when there is none).
    """
    usable = [i for i, r in enumerate(records) if r.metrics is not None and r.reached_events()]
    notes = [f"{records[i].label}: {missing} ("
             + ("no metrics" if records[i].metrics is None else "the log ends before its first event")
             + "; see the run's notes)." for i in range(len(records)) if i not in usable]
    base = baseline_index if baseline_index in usable else (usable[0] if usable else None)
    return usable, notes, base


def _last_reached(record, label):
    events = [e for e in record.reached_events() if e.label == label]
    return events[-1] if events else None


def vibration_figures(records, baseline_index):
    """Fig. 8: y from just before each event to the next (at most 2 s), runs overlaid.

    Returns
    -------
    figures : list of ReportFigure
    notes : list of str
    """
    usable, notes, base = _runs_with_events(records, baseline_index, "no vibration figure")
    if not usable:
        return [], notes
    labels = [lab for lab in EVENT_LABELS if any(_last_reached(records[i], lab) for i in usable)]
    groups = overlay_groups(len(usable), usable.index(base))
    figures = []
    threshold = float(records[base].run_metadata.get("metrics", {}).get("settling_threshold_v", 0.1))
    for number, group in enumerate(groups):
        indices = [usable[g] for g in group]
        figure, axes = plt.subplots(1, len(labels), figsize=(3.2 * len(labels) + 0.6, 3.4),
                                    sharey=True, squeeze=False)
        for column, label in enumerate(labels):
            axis = axes[0, column]
            for position, i in enumerate(indices):
                record = records[i]
                event = _last_reached(record, label)
                if event is None:
                    continue
                t, y = record.y()
                following = [e.time_s for e in record.metrics.events if e.time_s > event.time_s + 1e-9]
                end = min(event.time_s + POST_EVENT_S, following[0] if following else np.inf)
                mask = (t >= event.time_s - PRE_EVENT_S) & (t < end)
                axis.plot(t[mask] - event.time_s, y[mask], lw=0.9 if i == base else 0.8,
                          color=_color(position, i == base), label=_legend_label(record, i, base))
            for level in (threshold, -threshold):
                axis.axhline(level, color="0.5", ls="--", lw=0.6)
            axis.axvline(0.0, color="0.6", ls=":", lw=0.8)
            axis.set_title(label)
            axis.set_xlabel("time after event [s]")
            axis.grid(True, alpha=0.3)
        axes[0, 0].set_ylabel(f"y [{records[base].unit(MEASUREMENT, 'V')}]")
        axes[0, -1].legend(loc="upper right", fontsize=7)
        cycles = {len([e for e in records[i].reached_events() if e.label == labels[0]]) for i in indices}
        cycle_text = "" if cycles == {1} else " Each panel shows the last cycle the run reached."
        figures.append(ReportFigure(
            f"vibration-{number + 1}", "Vibration around each event, with and without control (Fig. 8)",
            f"{signal_text([records[i] for i in indices])}, from 0.1 s before each "
            f"event to the next event (at most {POST_EVENT_S:g} s); dashed: settling threshold "
            f"±{threshold:g} V.{cycle_text} Runs: {_captions(records, indices)}.",
            _png(figure)))
    return figures, notes


def spectrum_figures(records, baseline_index):
    """Fig. 9: amplitude spectrum of y from the first event to the end of the log.

    Returns
    -------
    figures : list of ReportFigure
    notes : list of str
    """
    usable, notes, base = _runs_with_events(records, baseline_index, "no spectrum")
    if not usable:
        return [], notes
    figures = []
    for number, group in enumerate(overlay_groups(len(usable), usable.index(base))):
        indices = [usable[g] for g in group]
        figure, axis = plt.subplots(figsize=(9, 3.6))
        for position, i in enumerate(indices):
            record = records[i]
            t, y = record.y()
            segment = y[t >= record.metrics.events[0].time_s - 1e-9]
            if len(segment) < 8 or len(t) < 2:
                continue
            frequency, amplitude = amplitude_spectrum(segment, float(t[1] - t[0]))
            keep = frequency <= SPECTRUM_MAX_HZ
            axis.semilogy(frequency[keep], np.maximum(amplitude[keep], 1e-9), lw=0.9 if i == base else 0.8,
                          color=_color(position, i == base), label=_legend_label(record, i, base))
        axis.set_xlabel("frequency [Hz]")
        axis.set_ylabel(f"amplitude of y [{records[base].unit(MEASUREMENT, 'V')}]")
        axis.set_xlim(0, SPECTRUM_MAX_HZ)
        axis.grid(True, which="both", alpha=0.3)
        axis.legend(loc="upper right", fontsize=7)
        figures.append(ReportFigure(
            f"spectrum-{number + 1}", "Output spectrum with and without control (Fig. 9)",
            "Single-sided amplitude spectrum (Hann window, amplitude-corrected) of y from the first "
            f"event to the end of the log. Runs: {_captions(records, indices)}.", _png(figure)))
    return figures, notes


def sweep_figure(records, baseline_index):
    """J(s) per run and event label as grouped bars (only with more than OVERLAY_LIMIT runs).

    Returns
    -------
    ReportFigure or None
    """
    if len(records) <= OVERLAY_LIMIT:
        return None
    figure, axis = plt.subplots(figsize=(max(8.0, 0.7 * len(records) + 2.0), 3.8))
    width = 0.8 / len(EVENT_LABELS)
    positions = np.arange(len(records))
    base = records[baseline_index].j_last_by_label()
    for k, label in enumerate(EVENT_LABELS):
        values = [r.j_last_by_label()[label] for r in records]
        heights = [np.nan if v is None else v for v in values]
        axis.bar(positions + (k - 1.5) * width, heights, width, color=_COLORS[k], label=label)
        if base[label] is not None:
            axis.axhline(base[label], color=_COLORS[k], lw=0.7, ls="--")
    axis.set_xticks(positions, [r.label for r in records], rotation=45, ha="right", fontsize=8)
    axis.set_ylabel("J(s) [V²]")
    axis.grid(True, axis="y", alpha=0.3)
    axis.legend(loc="upper right", fontsize=7, ncol=4)
    return ReportFigure("sweep-1", "J(s) of every run (sweep overview)",
                        f"Bars: J(s) per event label of each run (last cycle); dashed lines: the "
                        f"baseline {records[baseline_index].label}. Values are those of the J(s) table. "
                        f"Runs: {_captions(records, range(len(records)))}.", _png(figure))


def _fallback_masks(record):
    if not record.has("controller.fallback_code"):
        return None, []
    t, code = record.log.signal("controller.fallback_code")
    names = fallback_reasons(record)
    return t, [(names.get(int(c), f"code {int(c)}"), code == c) for c in np.unique(code) if c != 0]


def timeline_figure(record, number):
    """The command over time and, if logged, the model order with the controller's markers.

    Returns
    -------
    figure : ReportFigure or None
    notes : list of str
    """
    notes = []
    reference = next((n for n in ("controller.reference_command", "motion.reference_command")
                      if record.has(n)), None)
    command = "controller.velocity_command" if record.has("controller.velocity_command") else None
    if reference is None and command is None:
        return None, [f"{record.label}: no command figure (the log lacks controller.velocity_command "
                      "and the reference command)."]
    if command is None:
        notes.append(f"{record.label}: the log has no controller.velocity_command: the command "
                     "figure shows the reference only.")
    has_order = record.has("controller.model_order")
    if not has_order:
        notes.append(f"{record.label}: no model-order figure: the log has no controller.model_order "
                     f"(case type {record.case_type} logs no identifier).")
    rows = 2 if has_order else 1
    figure, axes = plt.subplots(rows, 1, figsize=(10, 2.6 * rows + 0.4), sharex=True, squeeze=False)
    axis = axes[0, 0]
    if reference is not None:
        axis.plot(*record.log.signal(reference), color="0.4", lw=0.9, label="reference command")
    if command is not None:
        axis.plot(*record.log.signal(command), color="tab:blue", lw=0.8, label="command to the servo")
    axis.set_ylabel(f"command [{record.unit(command or reference, 'V')}]")
    axis.grid(True, alpha=0.3)
    fallback_t, fallbacks = _fallback_masks(record)
    shades = plt.get_cmap("Pastel1")
    for row in range(rows):
        _event_lines(axes[row, 0], record)
        for k, (reason, mask) in enumerate(fallbacks):
            axes[row, 0].fill_between(fallback_t, 0, 1, where=mask, step="post", alpha=0.6,
                                      color=shades(k % 9), transform=axes[row, 0].get_xaxis_transform(),
                                      label=f"fallback: {reason}" if row == rows - 1 else None, lw=0)
    axis.legend(loc="upper right", fontsize=7)
    marked = []
    if has_order:
        axis = axes[1, 0]
        t, order = record.log.signal("controller.model_order")
        tested = None
        if record.has("controller.tested_order"):  # nan throughout for the fixed model
            tested = record.log.signal("controller.tested_order")
            tested = tested if np.isfinite(tested[1]).any() else None
        if tested is not None:  # the F-test's own order, below the floor the law may use
            axis.step(*tested, where="post", color="0.45", lw=0.8, ls="--",
                      label="selected by the F-test")
        axis.step(t, order, where="post", color="tab:blue", lw=0.9, label="order in use")
        changes = np.nonzero(np.diff(order) != 0)[0] + 1
        axis.plot(t[changes], order[changes], ".", color="tab:blue", ms=3, label="order change")
        for name, title in CONTROLLER_FLAGS:
            if record.has(name):
                ft, flag = record.log.signal(name)
                hits = np.nonzero(flag > 0.5)[0]
                hits = hits[hits < len(order)]
                marker, color = _MARKERS[name]
                axis.plot(ft[hits], order[hits] + 0.35, marker, color=color, ms=5, ls="none",
                          label=title)
                marked.append(title)
            else:
                notes.append(f"{record.label}: the log has no {name}; those markers are missing.")
        axis.set_ylabel(f"model order [{record.unit('controller.model_order', '1')}]")
        top = max(float(np.max(order)), 1.0)
        axis.set_ylim(-0.5, 1.5 * top + 2.0)  # headroom above the order for the legend
        axis.grid(True, alpha=0.3)
        axis.legend(loc="upper center", fontsize=7, ncol=4)
    axes[-1, 0].set_xlabel("time [s]")
    what = "Command and selected model order (Fig. 5)" if has_order else "Command"
    caption = ("Grey: reference command from the motion program; blue: command after the D/A. "
               "Dotted lines: motion events.")
    if has_order:
        caption += (" Lower panel, blue: the model order in use"
                    + (" (the order the F-test selected, raised to the preset's "
                       "control_order_floor where that is higher); dashed grey: the F-test's "
                       "own order" if tested is not None else
                       " (this log holds no F-test order: an older log, or a case without an "
                       "identifier)")
                    + "; markers: " + ", ".join(["order change"] + marked) + ".")
    if fallbacks:
        caption += " Shaded: samples in fallback (no control), by reason."
    return ReportFigure(f"timeline-{number}", f"{what}: {record.label}",
                        caption + f" Run: {record.caption()}.", _png(figure)), notes


@dataclass
class PredictionQuality:
    """The prediction of a run on the report's basis, and how good it was where it was used.

    Attributes
    ----------
    time_s : ndarray
        Time of the predicted sample k [s].
    y_v, predicted_v : ndarray
        y(k) and its prediction made ``steps`` samples earlier, both less the metrics
        baseline (the mean of the measurement over the initial rest) [V]; the prediction
        is nan where none was made.
    steps : int
        2, or 1 when only ``y_pred_1`` is logged.
    start_s : float
        The first motion event [s] (the first sample without one); the NRMSE counts from it.
    used : ndarray of bool or None
        The samples from ``start_s`` on with a prediction made at a sample where the law
        ran (``controller.fallback_code`` 0 at ``k - steps``): the predictions the control
        acted on. None when the log has no ``controller.fallback_code``.
    nrmse_used, nrmse_all : float
        ``rms(y - ŷ) / std(y)`` over ``used`` and over every sample from ``start_s`` on
        with a prediction (nan without such samples, or without ``used``).
    """

    time_s: np.ndarray
    y_v: np.ndarray
    predicted_v: np.ndarray
    steps: int
    start_s: float
    used: object
    nrmse_used: float
    nrmse_all: float


def _nrmse(y, predicted, mask):
    if mask is None or not mask.any():
        return float("nan")
    error = y[mask] - predicted[mask]
    spread = y[mask] - np.mean(y[mask])
    return float(np.sqrt(np.mean(error ** 2)) / np.sqrt(np.mean(spread ** 2))) if np.any(spread) \
        else float("nan")


def prediction_quality(record):
    """The prediction of y(k) made at ``k - steps``, on the basis of the report's y.

    The NRMSE over every sample includes the samples where the controller was in a
    fallback (no control: ``cold_start``, ``quiet`` at rest, ...), where its prediction
    was made but not acted on; at rest y is the sensor noise, which no model predicts,
    so that NRMSE says little about the model the law used. Both are returned.

    Returns
    -------
    PredictionQuality or None
        None without a logged prediction or measurement.
    """
    aligned = two_step_prediction(record)
    if aligned is None:
        return None
    t, measured, predicted, steps = aligned
    baseline = record.metrics.baseline_v if record.metrics is not None else 0.0
    y, predicted = measured - baseline, predicted - baseline
    events = record.run_metadata.get("motion_events", []) or []
    start = float(events[0]["time_s"]) if events else float(t[0])
    predicted_from_start = np.isfinite(predicted) & (t >= start - 1e-9)
    used = None
    if record.has("controller.fallback_code"):
        code = record.log.signal("controller.fallback_code")[1]
        law_ran = np.zeros(len(t), dtype=bool)
        made_at = np.arange(len(t)) - steps  # the sample each prediction was made at
        known = (made_at >= 0) & (made_at < len(code))
        law_ran[known] = code[made_at[known]] == 0
        used = predicted_from_start & law_ran
    return PredictionQuality(t, y, predicted, steps, start, used, _nrmse(y, predicted, used),
                             _nrmse(y, predicted, predicted_from_start))


def prediction_figure(record, number):
    """Fig. 6/7: the two-step-ahead prediction against the measured output y.

    y and the prediction are the measurement less its mean over the initial rest, as
    everywhere in the report. The NRMSE is over the samples whose prediction the law
    used (made at a sample where the controller was not in a fallback), and over every
    sample from the first event for comparison; shaded: predictions not used.

    Returns
    -------
    figure : ReportFigure or None
    notes : list of str
    """
    quality = prediction_quality(record)
    if quality is None:
        if record.has("controller.model_order"):
            return None, [f"{record.label}: no prediction figure: the log has no controller.y_pred_2."]
        return None, []
    t, y, predicted, steps, start = (quality.time_s, quality.y_v, quality.predicted_v,
                                     quality.steps, quality.start_s)
    figure, axes = plt.subplots(2, 1, figsize=(10, 5.6))
    unit = record.unit(MEASUREMENT, "V")
    zoom = (t >= start - 0.05) & (t <= start + 0.6)
    for row, (axis, mask) in enumerate(((axes[0], slice(None)), (axes[1], zoom))):
        if quality.used is not None:
            axis.fill_between(t, 0, 1, where=~quality.used & (t >= start - 1e-9), step="post",
                              color="0.88", lw=0, transform=axis.get_xaxis_transform(),
                              label="prediction not used (fallback)" if row == 0 else None)
        axis.plot(t[mask], predicted[mask], color="tab:orange", lw=1.1,
                  label=f"{steps}-step-ahead prediction")
        axis.plot(t[mask], y[mask], color="black", lw=0.7, label="measured y")
        axis.set_ylabel(f"y [{unit}]")
        axis.grid(True, alpha=0.3)
        _event_lines(axis, record)
    axes[1].set_xlim(start - 0.05, start + 0.6)
    axes[0].legend(loc="upper right", fontsize=7)
    axes[1].set_xlabel("time [s]")
    all_text = f"over every sample from the first event {quality.nrmse_all:.3g}"
    if quality.used is None:
        title = f"whole run (NRMSE {all_text})"
        how = (f"NRMSE = rms(y − ŷ) / std(y) {all_text} (this log has no "
               "controller.fallback_code, so the samples where the law ran are not known).")
    else:
        count = int(np.count_nonzero(quality.used))
        title = f"whole run (NRMSE where the law ran {quality.nrmse_used:.3g}; {all_text})"
        how = (f"NRMSE = rms(y − ŷ) / std(y) (0 is perfect, 1 is no better than the mean) over "
               f"the {count} samples from the first event whose prediction the law used (made at a "
               f"sample without a fallback): {quality.nrmse_used:.3g}; {all_text}, the fallbacks "
               "included (shaded: no control, the prediction not acted on; at rest y is the "
               "sensor noise).")
    axes[0].set_title(title, fontsize=9)
    axes[1].set_title(f"zoom: {start - 0.05:.2f} s to {start + 0.6:.2f} s", fontsize=9)
    return ReportFigure(
        f"prediction-{number}", f"{steps}-step-ahead prediction against the measured output (Fig. 6/7): "
        f"{record.label}",
        f"The prediction of y(k) made at sample k−{steps} (controller.y_pred_{steps} plus the "
        "noise mean removed before estimation), against the A/D measurement; both less the "
        f"measurement's mean over the initial rest, as y everywhere in the report. {how} "
        f"Run: {record.caption()}.", _png(figure)), []
