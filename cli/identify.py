"""``cmmvib identify``: on-line DDS modelling of a recorded input/output pair."""

import json
import pathlib

import click
import numpy as np

from cmmvib.ident.data import (DEFAULT_INPUT_COLUMN, DEFAULT_MCAP_INPUT_COLUMN, DEFAULT_MCAP_OUTPUT_COLUMN,
                               DEFAULT_OUTPUT_COLUMN, TIME_COLUMN, read_signals)
from cmmvib.ident.series import identify_series
from cmmvib.ident.settings import DEFAULT_SETTINGS, IdentifierSettings

__all__ = ["identify"]


def _figure_path(value):
    """The --plot file, refused before anything runs unless matplotlib writes its format."""
    if value is None:
        return None
    from matplotlib.backend_bases import FigureCanvasBase

    # pgf needs a LaTeX installation; the others are matplotlib's own (or Pillow's)
    formats = {k: v for k, v in FigureCanvasBase.get_supported_filetypes().items() if k != "pgf"}
    suffix = pathlib.Path(value).suffix[1:].lower()
    if suffix not in formats:
        raise click.BadParameter(
            f"'{value}': the figure's format is taken from its extension; expected one of "
            f"{', '.join('.' + name for name in sorted(formats))}", param_hint="'--plot'")
    return value


def _frozen_note(result, signals, settings):
    """The line that says how often the identifiability check froze the estimation ("" never):
    the models printed are then fitted to the other samples only."""
    frozen = int(np.count_nonzero(result.frozen))
    if not frozen:
        return ""
    count = result.frozen.size
    rms_y, rms_u = (float(np.sqrt(np.mean(np.square(v)))) for v in (signals.output, signals.input))
    return (f"note: the identifiability check froze the estimation at {frozen} of {count} samples "
            f"({100.0 * frozen / count:.3g} %), where the data do not identify every order up to "
            f"--max-order {settings.max_order} or are too small for the covariance limit "
            f"{settings.covariance_limit:.3g} (rms y = {rms_y:.3g}, u = {rms_u:.3g}): the models are "
            "fitted to the other samples (docs/identification.md, section 7)")


#: The identifier setting whose refusal an option's range cannot foresee (the window
#: against the order), for the option the error names; the others' ranges are click's.
_OPTIONS = {"order_window": "--window"}


@click.command("identify")
@click.argument("data", type=click.Path(dir_okay=False))
@click.option("--input", "input_column", default=None,
              help=f"Column of the input signal u (CSV: '{DEFAULT_INPUT_COLUMN}'; MCAP: "
                   f"'{DEFAULT_MCAP_INPUT_COLUMN}').")
@click.option("--output", "output_column", default=None,
              help=f"Column of the output signal y (CSV: '{DEFAULT_OUTPUT_COLUMN}'; MCAP: "
                   f"'{DEFAULT_MCAP_OUTPUT_COLUMN}').")
@click.option("--time", "time_column", default=TIME_COLUMN, show_default=True,
              help="CSV column of the sample time [s].")
@click.option("--max-order", type=click.IntRange(min=1), default=DEFAULT_SETTINGS.max_order,
              show_default=True, help="Highest ARX(n, n-1) order identified.")
@click.option("--forgetting", type=click.FloatRange(0.0, 1.0, min_open=True),
              default=DEFAULT_SETTINGS.forgetting_factor, show_default=True,
              help="Forgetting factor lambda.")
@click.option("--window", type=click.IntRange(min=2), default=DEFAULT_SETTINGS.order_window,
              show_default=True, help="Order-test window N, samples.")
@click.option("--confidence", type=click.FloatRange(0.0, 1.0, min_open=True, max_open=True),
              default=DEFAULT_SETTINGS.order_confidence, show_default=True,
              help="Confidence level of the order F-test.")
@click.option("--mean-removal/--no-mean-removal", default=DEFAULT_SETTINGS.remove_mean,
              show_default=True,
              help="Remove the running mean of y (the paper's noise mean, eq. 11). Right when y "
                   "does not respond to the mean of u (an accelerometer behind a velocity "
                   "command); switch it off for a process with a static gain driven by an input "
                   "with a mean, where it biases the models (docs/identification.md).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False), default=None,
              callback=lambda ctx, param, value: _figure_path(value),
              help="Write the order-over-time and two-step-prediction figure to FILE "
                   "(.png, .pdf, .svg, ...).")
@click.option("--output-unit", default="V", show_default=True,
              help="Unit of the output signal, for the plot axis.")
def identify(data, input_column, output_column, time_column, max_order, forgetting, window,
             confidence, mean_removal, as_json, plot_path, output_unit):
    """Identify ARX models of orders 1..MAX_ORDER on line from DATA: a CSV with a
    'time' column [s] and the input and output columns, or an MCAP log of a run
    (columns named 'variable' or 'slave.variable')."""
    try:
        settings = IdentifierSettings(
            max_order=max_order,
            forgetting_factor=forgetting,
            order_window=window,
            order_confidence=confidence,
            remove_mean=mean_removal,
            initial_order=min(DEFAULT_SETTINGS.initial_order, max_order),
        )
    except ValueError as exc:
        message = str(exc)
        for field, option in _OPTIONS.items():  # name the option, not the settings field
            if message.startswith(f"IdentifierSettings.{field} = "):
                raise click.BadParameter(message.split(": ", 1)[-1].replace("max_order", "--max-order"),
                                         param_hint=f"'{option}'") from exc
        raise click.BadParameter(message) from exc
    signals = read_signals(data, input_column, output_column, time_column)
    interval = float(np.median(np.diff(signals.time_s)))
    result = identify_series(signals.time_s, signals.output, signals.input, settings)
    if plot_path is not None:
        from cmmvib.ident.plot import plot_identification

        plot_identification(result, signals.output, signals.output_name, plot_path, output_unit)
    frozen = _frozen_note(result, signals, settings)
    if as_json:
        click.echo(json.dumps(result.as_dict()))
        if frozen:
            click.echo(f"cmmvib identify: {frozen}", err=True)
        return
    click.echo(f"{signals.source}: {signals.time_s.size} samples at {1.0 / interval:.6g} Hz, "
               f"u = '{signals.input_name}', y = '{signals.output_name}'")
    click.echo(f"final order: {result.final_order}   two-step NRMSE: {result.two_step_nrmse:.4g}")
    if frozen:
        click.echo(frozen)
    for change in result.order_changes:
        click.echo(f"  t = {change['time']:.4f} s: order -> {change['order']}")
    for model in result.models:
        marker = "*" if model.order == result.final_order else " "
        a = ", ".join(f"{value:.5g}" for value in model.a)
        b = ", ".join(f"{value:.5g}" for value in model.b)
        click.echo(f"{marker} order {model.order}: loss {model.loss:.5g}  a = [{a}]  b = [{b}]")
    if plot_path is not None:
        click.echo(f"figure written to {plot_path}")
