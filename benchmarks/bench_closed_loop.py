"""Real-time factor of the closed loop: the built-in paper scenario with the adaptive controller.

    python benchmarks/bench_closed_loop.py [--repeat 3]

Runs ``scenarios/paper_table2.yaml`` (three cycles, 43 s simulated) with the cases
``none`` and ``adaptive`` (tuned preset), with the MCAP log on and off, and prints the
best real-time factor of each (simulated time over wall time). Target (issue 5): the
closed-loop nominal scenario at least 10x faster than real time.

The last two rows run both cases again with the master's native loop off
(``Master.native = False``: every point in Python, as before cosim/native_loop.c), for
the ratio it buys; the runs are the same to the last bit (tests/test_cosim_native.py).
"""

import argparse
import tempfile
import time

from cmmvib.cosim.master import Master
from cmmvib.cosim.runner import run_case
from cmmvib.cosim.scenario import CaseSpec, load_scenario
from cmmvib.scenarios import builtin_scenario

TARGET = 10.0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    scenario = load_scenario(builtin_scenario("paper_table2.yaml"))
    cases = [CaseSpec("none", "none", {}), CaseSpec("adaptive", "adaptive", {"preset": "tuned"})]
    print(f"{'case':10s} {'log':5s} {'loop':6s} {'simulated s':>11s} {'best wall s':>11s} "
          f"{'x real time':>11s} {'/target':>8s}")
    rows = [(case, log, True) for case in cases for log in (True, False)]
    rows += [(case, True, False) for case in cases]
    with tempfile.TemporaryDirectory() as out:
        for case, log, native in rows:
            Master.native = native
            walls = []
            try:
                for _ in range(args.repeat):
                    start = time.perf_counter()
                    result = run_case(scenario, case, out_dir=out, log=log)
                    walls.append(time.perf_counter() - start)
            finally:
                Master.native = True
            factor = result.simulated_s / min(walls)
            print(f"{case.name:10s} {str(log):5s} {'C' if native else 'Python':6s} "
                  f"{result.simulated_s:11.1f} {min(walls):11.2f} {factor:11.1f} {factor / TARGET:8.2f}")
    print(f"target: closed loop (adaptive, log on) >= {TARGET:.0f}x real time (ratio >= 1 meets it)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
