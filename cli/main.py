"""The ``cmmvib`` command line: a thin click layer over importable library code.

Each sub-command lives in its own module of this package and only parses
options, calls library code and writes results. Errors derived from
:class:`cmmvib.cosim.errors.CmmvibError` are printed as one line and turn
into their exit code; anything else is a bug and keeps its traceback.
"""

import os
import sys
from importlib.metadata import version as _dist_version

import click

from cmmvib.cosim.errors import CmmvibError, RunInterrupted

__all__ = ["cli", "main"]


class _Group(click.Group):
    """A click group that turns cmmvib errors into one clear line and an exit code."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except CmmvibError as exc:
            click.echo(f"cmmvib: error: {exc}", err=True)
            sys.exit(exc.code)
        except KeyboardInterrupt:  # outside a run's stepping (which says what it kept)
            click.echo("cmmvib: interrupted", err=True)
            sys.exit(RunInterrupted.code)


@click.group(cls=_Group)
@click.version_option(_dist_version("cmmvib"), prog_name="cmmvib")
def cli():
    """Active vibration control of a CMM by co-simulation."""


def _check_source_date_epoch():
    """A malformed ``SOURCE_DATE_EPOCH`` is one line and exit 2, not a traceback.

    numpy.f2py, which scipy imports with the sub-commands, reads the variable with
    ``int()`` at import: "yesterday", "1.7e9" or "" ended every command, ``--help``
    included, in a ValueError traceback before any of cmmvib's own checks. An empty value
    means unset (as for the report's "Made by" time), so it is removed.
    """
    value = os.environ.get("SOURCE_DATE_EPOCH")
    if value is None:
        return
    if not value.strip():
        del os.environ["SOURCE_DATE_EPOCH"]
        return
    try:
        int(value)
    except ValueError:
        sys.stderr.write(f"cmmvib: error: SOURCE_DATE_EPOCH is {value!r}: expected a whole number "
                         "of seconds since 1970-01-01 UTC (unset it for the current time)\n")
        sys.exit(2)


def _register():
    from cmmvib.cli.fmus import fmus

    cli.add_command(fmus)
    from cmmvib.cli.run import run

    cli.add_command(run)
    from cmmvib.cli.identify import identify

    cli.add_command(identify)
    from cmmvib.cli.report import compare, report

    cli.add_command(report)
    cli.add_command(compare)
    from cmmvib.cli.calibrate import calibrate

    cli.add_command(calibrate)


_check_source_date_epoch()  # (before the imports that read it)
try:
    _register()  # (imports numpy, scipy, fmpy ...: the second or so after the command is typed)
except KeyboardInterrupt:
    sys.stderr.write("cmmvib: interrupted\n")
    sys.exit(RunInterrupted.code)


def main():  # pragma: no cover - console entry point
    cli()


if __name__ == "__main__":  # pragma: no cover
    main()
