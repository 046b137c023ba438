"""``cmmvib fmus``: build and describe the project's FMUs."""

from pathlib import Path

import click

from cmmvib.fmus.build import MODELS, build_fmu, ensure_built

__all__ = ["fmus"]


@click.group()
def fmus():
    """Build and inspect the CmmPlant and ServoLoop FMUs."""


@fmus.command()
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Folder to write CmmPlant.fmu and ServoLoop.fmu into (created if missing).")
@click.option("--model", "models", multiple=True, type=click.Choice(MODELS),
              help="Build only this model (repeatable); default: all.")
def build(out_dir, models):
    """Compile the FMUs from C and write the .fmu archives (sources included)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    for name in models or MODELS:
        path = build_fmu(name, out_dir / f"{name}.fmu")
        click.echo(str(path))


@fmus.command()
@click.argument("model", required=False)
def info(model):
    """Show an FMU's variables: a built-in MODEL name or a path to any .fmu."""
    from fmpy import read_model_description

    names = [model] if model else list(MODELS)
    for name in names:
        path = str(ensure_built(name)) if name in MODELS else name
        if name not in MODELS and not Path(name).is_file():
            raise click.BadParameter(f"{name!r} is neither a built-in model ({', '.join(MODELS)}) nor an FMU file",
                                     param_hint="MODEL")
        md = read_model_description(path)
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
                click.echo(f"    {v.name} [{unit or '1'}]{start}  {v.description or ''}".rstrip())
