"""Reports of runs: J(s) tables side by side and the paper's figures, from MCAP logs alone.

``cmmvib report RUN.mcap ... -o report.html`` and ``cmmvib compare A.yaml B.yaml ...``
are thin layers over :func:`build_report` and :func:`write_report` (and
:func:`run_for_compare`). What a report shows and how each number is computed:
``docs/report.md``.
"""

from cmmvib.report.compare import run_for_compare
from cmmvib.report.document import FORMATS, Report, build_report, write_report
from cmmvib.report.runs import RunRecord, choose_baseline, load_run, load_runs

__all__ = ["FORMATS", "Report", "RunRecord", "build_report", "write_report", "load_run",
           "load_runs", "choose_baseline", "run_for_compare"]
