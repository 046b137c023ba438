"""``cmmvib calibrate``: fit the scenario's plant model to measured data, effect by effect."""

import json

import click

from cmmvib.calibrate.candidates import CANDIDATES
from cmmvib.calibrate.data import read_measured_data
from cmmvib.calibrate.diagnostics import LEVEL
from cmmvib.calibrate.loop import MAX_EFFECTS, calibrate as run_calibration
from cmmvib.calibrate.report import summary_json, write_report
from cmmvib.cosim.errors import OutputError
from cmmvib.cosim.scenario import load_scenario

__all__ = ["calibrate"]


def _candidates(ctx, param, value):
    if value is None:  # not given: all of them
        return CANDIDATES
    names = tuple(v.strip() for v in value.split(",") if v.strip())
    if not names:
        raise click.BadParameter(f"names no effect; give one or more of {', '.join(CANDIDATES)} "
                                 "(or leave the option out to try all)")
    names = tuple(dict.fromkeys(names))  # (each once, in the order given)
    unknown = [n for n in names if n not in CANDIDATES]
    if unknown:
        raise click.BadParameter(f"unknown effect {', '.join(unknown)}; candidates: "
                                 f"{', '.join(CANDIDATES)}")
    return names


@click.command("calibrate")
@click.argument("data", type=click.Path(dir_okay=False))
@click.option("--scenario", "scenario_path", type=click.Path(dir_okay=False), required=True,
              help="The scenario whose plant and servo are the model to check.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default="calibration",
              show_default=True, help="Folder for the calibrated scenario, figures and report.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@click.option("--time-column", default=None, help="Column of the time [s] (CSV: 'time').")
@click.option("--command-column", default=None,
              help="Column of the velocity command [V] (CSV: 'command'; MCAP: "
                   "'controller.velocity_command').")
@click.option("--accel-column", default=None,
              help="Column of the sampled accelerometer [V] (CSV: 'accel'; MCAP: "
                   "'controller.measurement').")
@click.option("--position-column", default=None,
              help="Column of the carriage position [m], optional (CSV: 'position'; MCAP: "
                   "'plant.carriage_position').")
@click.option("--candidates", callback=_candidates, default=None,
              help=f"Comma-separated effects to try (default: all: {', '.join(CANDIDATES)}).")
@click.option("--max-effects", type=click.IntRange(min=0), default=MAX_EFFECTS, show_default=True,
              help="Add at most this many effects.")
@click.option("--level", type=click.FloatRange(0.5, 1.0, min_open=False, max_open=True),
              default=LEVEL, show_default=True, help="Confidence level of the stopping rule.")
@click.option("--no-figures", is_flag=True, help="Skip the PNG figures.")
@click.option("--set", "overrides", multiple=True, metavar="KEY.PATH=VALUE",
              help="Override a scenario value, as for 'cmmvib run', e.g. --set "
                   "plant.parameters.belt_stiffness=2e5 (value read as YAML); the calibrated "
                   "scenario holds it.")
def calibrate(data, scenario_path, out_dir, as_json, time_column, command_column, accel_column,
              position_column, candidates, max_effects, level, no_figures, overrides):
    """Replay DATA's velocity command through the scenario's servo and plant, diagnose the
    residual, add the candidate effects that explain a significant part of it, and write
    the calibrated scenario (runs with 'cmmvib run'), figures and calibration.md to --out.
    DATA is a CSV (time, command, accel[, position]) at the controller rate or a run's
    MCAP log."""
    scenario = load_scenario(scenario_path, overrides)
    measured = read_measured_data(data, scenario.controller_step_ns * 1e-9,
                                  {"time": time_column, "command": command_column,
                                   "accel": accel_column, "position": position_column})
    OutputError.make_folder(out_dir, option="--out")  # before the fit: not a whole calibration lost
    result = run_calibration(scenario, measured, candidates=candidates, level=level,
                             max_effects=max_effects)
    paths = write_report(result, out_dir, figures=not no_figures)
    if as_json:
        click.echo(json.dumps(summary_json(result, paths["scenario"])))
        return
    click.echo(f"{measured.source}: {measured.time_s.size} samples; model: {scenario.path}")
    click.echo(f"fit before: {result.fit_percent_before:.2f} %   RMS residual "
               f"{result.steps[0].rms:.4g} V")
    for effect in result.effects:
        values = ", ".join(f"{k} = {effect.parameters[k]:.5g} +- {effect.standard_errors[k]:.2g}"
                           for k in effect.standard_errors)
        click.echo(f"  + {effect.name}: {values}  -> fit {effect.fit_percent_after:.2f} %")
        for note in effect.notes:
            click.echo(f"      note: {note}")
    if not result.effects:
        click.echo("  no effect explains a significant part of the residual")
    click.echo(f"fit after: {result.fit_percent_after:.2f} %   RMS residual {result.steps[-1].rms:.4g} V"
               f"   residual white: {'yes' if result.steps[-1].diagnostics.whiteness['white'] else 'no'}")
    for item in result.unexplained:
        click.echo("  unexplained: " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                                 for k, v in item.items() if k != "kind")
                   + f" ({item['kind']})")
    for warning in result.warnings:
        click.echo(f"warning: {warning}")
    click.echo(f"calibrated scenario: {paths['scenario']}")
    click.echo(f"report: {paths['markdown']}")
