"""Time to report two nominal runs: cases none and zv of scenarios/paper_table2.yaml.

Runs the two cases once (not timed), then builds and writes the HTML report ``--repeats``
times and prints the best total and its split (reading the MCAP logs, metrics and
tables, plotting, writing), then the wall time of the whole ``cmmvib report`` command
(a fresh process: Python start, imports, the same work). Usage::

    python benchmarks/bench_report.py [--repeats 3] [--keep DIR]
"""

import argparse
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time

from cmmvib.cosim.runner import run_scenario
from cmmvib.cosim.scenario import load_scenario
from cmmvib.report import build_report, write_report
from cmmvib.scenarios import builtin_scenario

#: The shaper baseline tuned at the nominal dominant mode (15 Hz, arm extended).
CASES = ("cases=[{name: none, type: none}, "
         "{name: zv, type: zv, parameters: {frequency_hz: 15.0, damping_ratio: 0.015}}]")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--keep", type=pathlib.Path, default=None,
                        help="Keep the logs and the report in this folder.")
    args = parser.parse_args()
    folder = args.keep or pathlib.Path(tempfile.mkdtemp(prefix="bench_report_"))
    try:
        scenario = load_scenario(builtin_scenario(), [CASES])
        result = run_scenario(scenario, folder)
        logs = [c.log_path for c in result.cases]
        sizes = sum(p.stat().st_size for p in logs) / 1e6
        print(f"two runs of {scenario.name} ({result.cases[0].simulated_s:.1f} s simulated each, "
              f"logs {sizes:.1f} MB): {', '.join(c.name for c in result.cases)}")
        best = None
        for _ in range(args.repeats):
            start = time.perf_counter()
            report = build_report(logs)
            write_report(report, folder / "report.html")
            total = time.perf_counter() - start
            if best is None or total < best[0]:
                best = (total, dict(report.timings), len(report.figures))
        total, timings, figures = best
        print(f"report (best of {args.repeats}): {total:.2f} s, {figures} figures, "
              f"{(folder / 'report.html').stat().st_size / 1e6:.2f} MB")
        for key in ("reading", "metrics", "plotting", "writing"):
            print(f"  {key:<9} {timings[key]:6.3f} s  {100 * timings[key] / total:5.1f} %")
        script = shutil.which("cmmvib") or sys.exit("the cmmvib console script is not installed")
        start = time.perf_counter()
        subprocess.run([script, "report", *map(str, logs), "-o", str(folder / "cli.html")], check=True,
                       capture_output=True)
        print(f"cmmvib report (fresh process, imports included): {time.perf_counter() - start:.2f} s")
    finally:
        if args.keep is None:
            shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
