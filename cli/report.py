"""``cmmvib report`` and ``cmmvib compare``: one page of tables and figures from runs."""

import os
import pathlib

import click

from cmmvib.report.compare import run_for_compare
from cmmvib.report.document import FORMATS, build_report, write_report
from cmmvib.report.markdown import STREAM_REFUSED, figure_folder

__all__ = ["report", "compare"]


#: The first bytes of an MCAP file.
_MCAP_MAGIC = b"\x89MCAP0\r\n"

#: The file suffixes of each format.
SUFFIXES = {"html": (".html", ".htm"), "md": (".md", ".markdown")}


def _output_and_format(output, output_format):
    """The report file and its format: the format from ``--format``, or else from the
    file's suffix; a suffix that says another format, or none known, is a usage error."""
    if output is None:
        output_format = output_format or "html"
        output = "report.md" if output_format == "md" else "report.html"
        _check_writable(output, output_format)
        return output, output_format
    suffix = pathlib.Path(output).suffix.lower()
    implied = next((name for name, known in SUFFIXES.items() if suffix in known), None)
    if output_format is None and implied is None:
        raise click.BadParameter(
            f"'{output}': cannot tell the format from the suffix '{suffix}'; name the file "
            "*.html or *.md, or give --format", param_hint="'-o' / '--output'")
    if output_format is not None and implied is not None and implied != output_format:
        raise click.BadParameter(
            f"'{output}' is a {implied} name but --format is {output_format}",
            param_hint="'-o' / '--output'")
    output_format = output_format or implied
    _check_writable(output, output_format)
    return output, output_format


def _check_writable(output, output_format):
    """Refuse, before any log is read or scenario run, a report file that cannot be
    written: a file where a folder on its path must be, a folder that cannot be written, or
    (Markdown) a file where its figure folder goes; nor overwrite an MCAP log (a run's data).
    Through a symbolic link, where the report is written: beside the file it names."""
    path = pathlib.Path(output)
    start = b""
    try:
        if path.is_file():  # (a regular file: reading a FIFO or /dev/stdout waits for input)
            with open(path, "rb") as stream:
                start = stream.read(len(_MCAP_MAGIC))
    except OSError:  # (not readable: writing it says why)
        pass
    if start == _MCAP_MAGIC:
        raise click.BadParameter(f"'{output}' is an MCAP log: the report would overwrite it; "
                                 "name the report *.html or *.md", param_hint="'-o' / '--output'")
    target = path.resolve() if path.is_symlink() else path  # (as write_report writes it)
    for parent in target.parents:  # the nearest that exists: the folders below it are made
        if parent.exists():
            if not parent.is_dir():
                raise click.BadParameter(f"'{output}': '{parent}' is a file, not a folder",
                                         param_hint="'-o' / '--output'")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise click.BadParameter(f"'{output}': the folder '{parent}' cannot be written",
                                         param_hint="'-o' / '--output'")
            break
    if output_format == "md":
        if path.exists() and not path.is_file() and not path.is_dir():
            raise click.BadParameter(f"'{output}' is {STREAM_REFUSED}", param_hint="'-o' / '--output'")
        folder = figure_folder(target)
        if folder.exists() and not folder.is_dir():
            raise click.BadParameter(f"'{output}': its figures go to the folder '{folder}', which is "
                                     "a file", param_hint="'-o' / '--output'")


def _write(paths, baseline, output, output_format, baseline_note=None):
    """Build and write the report; ``baseline_note`` goes into its notes (on the baseline
    run) without being echoed again."""
    built = build_report(paths, baseline=baseline)
    if baseline_note:
        built.baseline.notes.append(baseline_note)
    path = write_report(built, output, output_format)
    t = built.timings
    click.echo(f"report of {len(built.runs)} run(s), baseline {built.baseline.label}: {path} "
               f"({len(built.figures)} figures; read {t['reading']:.2f} s, metrics {t['metrics']:.2f} s, "
               f"plots {t['plotting']:.2f} s, write {t['writing']:.2f} s)")
    for record in built.runs:
        for note in record.notes:
            if record is built.baseline and note == baseline_note:
                continue  # (said by the caller)
            click.echo(f"note: {record.label}: {note}", err=True)
    return path


_OUTPUT = click.option("-o", "--output", type=click.Path(dir_okay=False), default=None,
                       help="Report file (default report.html, or report.md with --format md); "
                            "its suffix, .html or .md, sets the format.")
_FORMAT = click.option("--format", "output_format", type=click.Choice(FORMATS), default=None,
                       help="html (default): one self-contained page; md: Markdown with PNGs in "
                            "<file name>_files/ (report.md_files/). Default: from the -o file's suffix.")
_BASELINE = click.option("--baseline", default=None, metavar="RUN",
                         help="Run to compare against (case name, run label or log file); "
                              "default: case 'none' if present, else the first run.")


@click.command("report")
@click.argument("logs", nargs=-1, required=True, type=click.Path())
@_OUTPUT
@_FORMAT
@_BASELINE
def report(logs, output, output_format, baseline):
    """Report the runs in LOGS (MCAP files written by 'cmmvib run', or folders of them)."""
    output, output_format = _output_and_format(output, output_format)
    _write(logs, baseline, output, output_format)


@click.command("compare")
@click.argument("scenarios", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default="runs/compare",
              show_default=True, help="Logs go to OUT/<scenario name>/.")
@click.option("--case", "case_names", multiple=True, help="Run only this case; repeat for several.")
@click.option("--set", "overrides", multiple=True, metavar="KEY.PATH=VALUE",
              help="Override a value in every scenario (read as YAML).")
@_OUTPUT
@_FORMAT
@_BASELINE
def compare(scenarios, out_dir, case_names, overrides, output, output_format, baseline):
    """Run each of SCENARIOS (YAML files), then report all their runs on one page."""
    from cmmvib.cli.run import _progress_factory

    output, output_format = _output_and_format(output, output_format)  # (before running)
    outcome = run_for_compare(scenarios, out_dir, case_names, overrides, _progress_factory(),
                              baseline=baseline, report_path=output)
    for result in outcome.results:
        click.echo(f"{result.scenario.name}: {len(result.cases)} case(s), table {result.table_json}")
    if outcome.log_paths:
        baseline_note = None
        if outcome.baseline_log is not None:  # (named by its log: labels of fewer runs differ)
            written = {pathlib.Path(p).resolve() for p in outcome.log_paths}
            if outcome.baseline_log.resolve() in written:
                baseline = str(outcome.baseline_log)
            else:  # the comparison stopped before the baseline ran (the page says so too)
                baseline_note = (f"the baseline '{baseline}' did not run (the comparison stopped "
                                 "before it): the report compares against the default baseline")
                click.echo(f"note: {baseline_note}", err=True)
                baseline = None
        _write(outcome.log_paths, baseline, output, output_format, baseline_note)
    if outcome.error is not None:
        raise outcome.error
