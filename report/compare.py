"""Run several scenarios for one report (``cmmvib compare``).

Each scenario runs like ``cmmvib run`` (one log per case and ``j_table.json`` in its own
folder ``<out>/<scenario name>``). A run that fails midway stops the comparison; the
logs written so far, the failed one included (it is finalised up to the failure), are
returned with the error so that the report can still be written and show what happened.
Every scenario's folder loses its earlier ``j_table.*`` before the first case runs, so a
scenario that fails before a case finishes, or never runs, leaves no earlier table.
"""

import pathlib
from dataclasses import dataclass, field

from cmmvib.cosim.errors import CmmvibError, DataError, ScenarioError
from cmmvib.cosim.runner import (ScenarioResult, check_cases, remove_earlier_tables, run_case,
                                 write_j_table, write_j_table_after_failure)
from cmmvib.cosim.scenario import load_scenario, scenario_folder
from cmmvib.report.runs import RunRecord, _assign_labels, choose_baseline

__all__ = ["CompareResult", "run_for_compare"]


@dataclass
class CompareResult:
    """Logs of a comparison, the scenario results, and the error that stopped it (if any)."""

    log_paths: list = field(default_factory=list)
    results: list = field(default_factory=list)
    error: CmmvibError | None = None
    #: The log of the run that ``baseline`` names (None without a baseline).
    baseline_log: pathlib.Path | None = None


def run_for_compare(scenario_paths, out_dir, case_names=(), overrides=(), progress_factory=None,
                    baseline=None, report_path=None):
    """Run every scenario's cases (or only those named) and collect the logs.

    Parameters
    ----------
    scenario_paths : sequence of str or pathlib.Path
    out_dir : str or pathlib.Path
        Each scenario writes to ``out_dir/<scenario name>`` (``-2``, ``-3`` ... appended
        when two scenarios share a name).
    case_names : sequence of str, optional
        Only cases with these names; each scenario must have at least one of them.
    overrides : sequence of str
        ``key.path=value`` applied to every scenario.
    progress_factory : callable, optional
        As for :func:`cmmvib.cosim.runner.run_scenario`.
    baseline : str, optional
        The report's ``--baseline``: checked against the planned runs (labels, case names,
        log files) before anything runs.
    report_path : str or pathlib.Path, optional
        The report's ``-o``: refused, before anything runs, when it is a file the comparison
        writes (a run's log, its scenario's ``j_table.json`` or ``j_table.md``), which the
        report would overwrite.

    Returns
    -------
    CompareResult
        With ``baseline_log``, the log of the run ``baseline`` names.

    Raises
    ------
    ScenarioError
        A scenario is invalid, or has none of ``case_names`` (before anything runs).
    DataError
        ``baseline`` names none of the planned runs, or ``report_path`` is a file the
        comparison writes (before anything runs).
    """
    scenarios = [load_scenario(path, overrides) for path in scenario_paths]
    plans, used = [], {}
    for scenario in scenarios:
        cases = [c for c in scenario.cases if not case_names or c.name in set(case_names)]
        if not cases:
            raise ScenarioError(f"none of the cases {', '.join(case_names)} is in the scenario; its "
                                f"cases: {', '.join(c.name for c in scenario.cases)}",
                                file=scenario.path, key="cases")
        name = scenario_folder(scenario)
        count = used.get(name, 0) + 1
        used[name] = count
        folder = pathlib.Path(out_dir) / (name if count == 1 else f"{name}-{count}")
        plans.append((scenario, cases, folder))
    for scenario, cases, _ in plans:  # what run refuses, refused before anything runs
        scenario.check_events_act()
        check_cases(scenario, cases)
    baseline_log = None
    if baseline is not None:  # a typo found after every run would lose the report
        planned = [RunRecord(folder / f"{case.name}.mcap", None, scenario_name=scenario.name,
                             case_name=case.name)
                   for scenario, cases, folder in plans for case in cases]
        _assign_labels(planned)
        baseline_log = planned[choose_baseline(planned, baseline)].path
    if report_path is not None:  # (a log not written yet is no MCAP file for the CLI's check)
        report = pathlib.Path(report_path).resolve()
        for scenario, cases, folder in plans:
            written = [(folder / f"{case.name}.mcap", f"the log of case '{case.name}'") for case in cases]
            written += [(folder / name, "the table of its cases") for name in ("j_table.json", "j_table.md")]
            for path, what in written:
                if path.resolve() == report:
                    raise DataError(f"-o '{report_path}' is {what} of scenario '{scenario.name}', which "
                                    "this comparison writes: the report would overwrite it; name the "
                                    "report elsewhere")
    for _, _, folder in plans:  # no earlier run's table passes for this comparison's
        remove_earlier_tables(folder)
    outcome = CompareResult(baseline_log=baseline_log)
    for scenario, cases, folder in plans:
        result = ScenarioResult(scenario)
        for case in cases:
            try:
                if progress_factory is None:
                    case_result = run_case(scenario, case, folder)
                else:
                    with progress_factory(f"{scenario.name}/{case.name}") as progress:
                        case_result = run_case(scenario, case, folder, progress=progress)
            except CmmvibError as exc:
                partial = getattr(exc, "log_path", None)  # (only a log this run wrote)
                if partial is not None and pathlib.Path(partial).is_file():
                    outcome.log_paths.append(pathlib.Path(partial))
                if result.cases:
                    write_j_table_after_failure(result, folder, exc)
                    outcome.results.append(result)
                outcome.error = exc
                return outcome
            result.cases.append(case_result)
            outcome.log_paths.append(case_result.log_path)
        write_j_table(result, folder)
        outcome.results.append(result)
    return outcome
