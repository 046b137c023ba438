"""``cmmvib fmus``: build and describe the project's FMUs."""

from pathlib import Path

import click

from cmmvib.cosim.errors import OutputError
from cmmvib.fmus.build import MODELS, build_fmu, ensure_built, fmu_file_name, model_sources

__all__ = ["fmus"]


@click.group()
def fmus():
    """Build and inspect the CmmPlant and ServoLoop FMUs."""


@fmus.command()
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Folder to write CmmPlant.fmu and ServoLoop.fmu into (created if missing).")
@click.option("--model", "models", multiple=True, type=click.Choice(MODELS),
              help="Build only this model (repeatable); default: all (with --interface me: those that have it).")
@click.option("--fmi-version", type=click.Choice(["2", "3"]), default="2", show_default=True,
              help="FMI version of the archives (3: CmmPlant_fmi3.fmu ..., me: CmmPlant_me.fmu ...).")
@click.option("--interface", type=click.Choice(["cs", "me"]), default="cs", show_default=True,
              help="Co-simulation or model exchange (CmmPlant only).")
def build(out_dir, models, fmi_version, interface):
    """Compile the FMUs from C and write the .fmu archives (sources included)."""
    version = int(fmi_version)
    names = list(models) or [n for n in MODELS if _has_variant(n, version, interface)] or list(MODELS)
    for name in names:
        try:
            model_sources(name, version, interface)
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint="--interface") from None
    OutputError.make_folder(out_dir, option="--out")
    for name in names:
        path = build_fmu(name, out_dir / fmu_file_name(name, version, interface), fmi_version=version,
                         interface=interface)
        click.echo(str(path))


def _has_variant(name, fmi_version, interface):
    try:
        model_sources(name, fmi_version, interface)
    except ValueError:
        return False
    return True


@fmus.command()
@click.argument("model", required=False)
def info(model):
    """Show an FMU's variables: a built-in MODEL name or a path to any .fmu (default: both
    built-in models)."""
    from fmpy import read_model_description

    names = [model] if model else list(MODELS)
    for name in names:
        path = str(ensure_built(name)) if name in MODELS else name
        if name not in MODELS and not Path(name).is_file():
            raise click.BadParameter(f"{name!r} is neither a built-in model ({', '.join(MODELS)}) nor an FMU file",
                                     param_hint="MODEL")
        try:
            md = read_model_description(path)
        except Exception as exc:  # fmpy raises zipfile, XML and its own errors alike
            raise click.BadParameter(f"{name!r} is not an FMU fmpy can read: {exc}", param_hint="MODEL") from None
        click.echo(f"{md.modelName}  FMI {md.fmiVersion}  guid {md.guid}")
        click.echo(f"  file: {path}")
        if md.description:
            click.echo(f"  {md.description}")
        for causality in ("input", "output", "parameter", "local"):
            rows = [v for v in md.modelVariables if v.causality == causality]
            if not rows:
                continue
            click.echo(f"  {causality}s:")
            for v in rows:
                unit = v.unit or v.declaredType and v.declaredType.unit or ""
                start = "" if v.start is None else f" = {v.start}"
                shown = f" [{unit}]" if unit else " (no unit declared)"
                click.echo(f"    {v.name}{shown}{start}  {v.description or ''}".rstrip())


@fmus.command()
@click.argument("path", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--scenario", "scenario_path", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Also check that the FMU can play its role (mapping, units, causality, parameters) there.")
@click.option("--role", type=click.Choice(["plant", "servo"]),
              help="The role it plays in the scenario (default: the one whose fmu is PATH, else plant).")
@click.option("--trial-steps", type=click.IntRange(min=0), default=None,
              help="Steps of the isolated trial run (default 400; 0 skips it).")
@click.option("--step-timeout", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Longest wall time of one call in the trial run [s] (default: the role's step_timeout, 10 s).")
def validate(path, scenario_path, role, trial_steps, step_timeout):
    """Check an FMU: fmpy's validation, FMI version and interface, and (with --scenario) its role.

    Prints the problems found and exits 5 when there are any, 0 when there are none
    (2 for an invalid scenario file).
    """
    from cmmvib.cosim.errors import FmuValidationError
    from cmmvib.cosim.scenario import load_scenario
    from cmmvib.cosim.validation import DEFAULT_TRIAL_STEPS, validate_fmu_for_role

    scenario = load_scenario(scenario_path, check_fmus=False) if scenario_path else None
    report = validate_fmu_for_role(path, scenario, role,
                                   DEFAULT_TRIAL_STEPS if trial_steps is None else trial_steps, step_timeout)
    click.echo(report.format())
    if not report.ok:
        raise FmuValidationError(f"{path}: {len(report.problems)} problem(s)", problems=report.problems)
