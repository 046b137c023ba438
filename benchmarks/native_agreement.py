"""The master's native loop against its Python loop on the built-in scenario, to the last bit.

    python benchmarks/native_agreement.py [--case adaptive|none]

Runs ``scenarios/paper_table2.yaml`` (43 s simulated) with the adaptive controller (tuned
preset) twice, ``Master.native`` on and off, and compares every logged signal of every
slave (132 with the tuned preset) and every communication time: the native loop makes the same FMU calls
with the same arguments in the same order, so the two logs must be equal, NaN for NaN
(``tests/test_cosim_native.py`` checks the same on short runs with events, failures and
several observers). Prints the number of signals that differ (0 expected), the largest
difference, and both wall times.
"""

import argparse
import tempfile
import time

import numpy as np

from cmmvib.cosim.logreader import read_log
from cmmvib.cosim.master import Master
from cmmvib.cosim.runner import run_case
from cmmvib.cosim.scenario import CaseSpec, load_scenario
from cmmvib.scenarios import builtin_scenario


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", choices=("adaptive", "none"), default="adaptive")
    args = parser.parse_args(argv)
    scenario = load_scenario(builtin_scenario("paper_table2.yaml"))
    case = (CaseSpec("adaptive", "adaptive", {"preset": "tuned"}) if args.case == "adaptive"
            else CaseSpec("none", "none", {}))
    logs, walls = {}, {}
    with tempfile.TemporaryDirectory() as out:
        for native in (True, False):
            Master.native = native
            try:
                start = time.perf_counter()
                result = run_case(scenario, case, out_dir=f"{out}/{native}")
                walls[native] = time.perf_counter() - start
            finally:
                Master.native = True
            logs[native] = read_log(result.log_path)
    c_log, python_log = logs[True], logs[False]
    differ, largest = [], 0.0
    for name in sorted(set(c_log.signals) | set(python_log.signals)):
        if name not in c_log.signals or name not in python_log.signals:
            differ.append(name)
            continue
        (t_c, v_c), (t_p, v_p) = c_log.signal(name), python_log.signal(name)
        if not (np.array_equal(t_c, t_p) and np.array_equal(v_c, v_p, equal_nan=True)):
            differ.append(name)
            if v_c.shape == v_p.shape:
                largest = max(largest, float(np.nanmax(np.abs(v_c - v_p))))
    print(f"case {case.name}: {len(c_log.signals)} signals, "
          f"{sum(len(t) for t in c_log.times_ns.values())} logged points")
    print(f"signals that differ between the native and the Python loop: {len(differ)} "
          f"(largest difference {largest:g}){': ' + ', '.join(differ[:8]) if differ else ''}")
    print(f"wall time with the log and metrics: native {walls[True]:.2f} s, "
          f"Python {walls[False]:.2f} s (ratio {walls[False] / walls[True]:.2f})")
    return 1 if differ else 0


if __name__ == "__main__":
    raise SystemExit(main())
