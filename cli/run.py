"""``cmmvib run``: run a scenario's cases, log them to MCAP and print the J(s) table."""

import contextlib
import pathlib
import sys

import click

from cmmvib.cosim.runner import format_j_table, run_scenario
from cmmvib.cosim.scenario import load_scenario, scenario_folder

__all__ = ["run"]


def _progress_factory():
    if not sys.stderr.isatty():
        return None

    @contextlib.contextmanager
    def factory(case_name):
        with click.progressbar(length=1000, label=f"case {case_name}", file=sys.stderr) as bar:
            done = [0]

            def progress(fraction):
                target = int(fraction * 1000)
                bar.update(target - done[0])
                done[0] = target

            yield progress

    return factory


@click.command("run")
@click.argument("scenario", type=click.Path(dir_okay=False), required=False)
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Output folder (default: runs/<scenario name>).")
@click.option("--case", "case_names", multiple=True,
              help="Run only this case (by name); repeat for several.")
@click.option("--set", "overrides", multiple=True, metavar="KEY.PATH=VALUE",
              help="Override a scenario value, e.g. --set motion.cycles=4 (value read as YAML).")
def run(scenario, out_dir, case_names, overrides):
    """Run SCENARIO (a YAML file): one MCAP log per case, j_table.json and j_table.md.

    Without SCENARIO, runs the built-in paper_table2.yaml (the paper's nominal case).
    """
    if scenario is None:
        from cmmvib.scenarios import builtin_scenario

        scenario = builtin_scenario()
    loaded = load_scenario(scenario, overrides)
    out_dir = out_dir or f"runs/{scenario_folder(loaded)}"
    result = run_scenario(loaded, out_dir, case_names, progress_factory=_progress_factory())
    click.echo(format_j_table(result))
    for case in result.cases:
        click.echo(f"case {case.name}: {case.simulated_s:.2f} s simulated in {case.wall_s:.2f} s "
                   f"(x{case.real_time_factor:.1f} real time), log {case.log_path}")
    click.echo(f"tables: {result.table_json}, {result.table_md}")
    written = {pathlib.Path(case.log_path).resolve() for case in result.cases}
    others = sorted(path.name for path in pathlib.Path(out_dir).glob("*.mcap")
                    if path.resolve() not in written)
    if others:
        click.echo(f"note: {out_dir} also holds logs this run did not write ({', '.join(others)}); "
                   f"'cmmvib report {out_dir}' would report them beside this run's", err=True)
