"""Speed of `cmmvib calibrate` on 60 s of data at 400 Hz with the full candidate set.

Usage: python benchmarks/bench_calibrate.py [--seconds S] [--figures]

The data: six cycles of a +X and a -X move (2 V, 2 s, 2.95 s dwells) after a 1 s rest
(60.4 s, 24 160 samples) from the built-in plant with two effects the model lacks (the
30.8 Hz direction mode and a sensor offset with drift), noise and a 12-bit A/D, made by
``tests/support/measured_data.py``. The loop finds both (three rounds, the last one
finding nothing). Printed: the wall time of ``calibrate`` (target, issue 8: under a
minute), its split (replays of the co-simulation, each candidate's fit, diagnostics) and
what was found. With ``--figures`` the report (figures, calibration.md) is timed too.
"""

import argparse
import collections
import pathlib
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from support.measured_data import STEP_S, measure, write_csv  # noqa: E402

import cmmvib.calibrate.candidates as candidates  # noqa: E402
import cmmvib.calibrate.loop as loop  # noqa: E402
from cmmvib.calibrate.data import read_measured_data  # noqa: E402
from cmmvib.cosim.scenario import load_scenario  # noqa: E402

SCENARIO = """schema_version: 1
name: bench_calibrate
plant:
  fmu: builtin
  parameters: {{direction_mode_participation: 0.0}}
timing: {{fine_step: 0.00025, controller_step: 0.0025, initial_rest: 1.0}}
motion:
  cycles: {cycles}
  moves:
    - {{direction: +X, command: 2.0, duration: 2.0, dwell: 2.95}}
    - {{direction: -X, command: 2.0, duration: 2.0, dwell: 2.95}}
"""


def command(cycles):
    n = int(round((1.0 + cycles * 9.9) / STEP_S))
    t = np.arange(n) * STEP_S
    u = np.zeros(n)
    for c in range(cycles):
        start = 1.0 + 9.9 * c
        u[(t >= start - 1e-9) & (t < start + 2.0 - 1e-9)] = 2.0
        u[(t >= start + 4.95 - 1e-9) & (t < start + 6.95 - 1e-9)] = -2.0
    return u


def timed(table, key, function):
    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        try:
            return function(*args, **kwargs)
        finally:
            table[key][0] += 1
            table[key][1] += time.perf_counter() - start

    return wrapper


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=6, help="cycles of 9.9 s (6: 60.4 s)")
    parser.add_argument("--figures", action="store_true", help="time the report as well")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        (tmp / "model.yaml").write_text(SCENARIO.format(cycles=args.cycles))
        scenario = load_scenario(tmp / "model.yaml")
        u = command(args.cycles)
        start = time.perf_counter()
        t, u, y, x = measure(command=u, offset_v=0.03, drift_v_per_s=0.0005)
        print(f"data: {u.size} samples ({u.size * STEP_S:.1f} s) made in "
              f"{time.perf_counter() - start:.1f} s")
        data = read_measured_data(write_csv(tmp / "measured.csv", t, u, y, x), STEP_S)

        split = collections.defaultdict(lambda: [0, 0.0])
        replay = loop.replay
        loop.replay = timed(split, "replay (co-simulation)", replay)
        candidates.replay = timed(split, "replay (co-simulation)", replay)
        loop.diagnose = timed(split, "diagnostics", loop.diagnose)
        for name, fitter in list(candidates._FITTERS.items()):
            candidates._FITTERS[name] = timed(split, f"fit {name} (incl. its replays)", fitter)
        start = time.perf_counter()
        result = loop.calibrate(scenario, data)
        wall = time.perf_counter() - start
        print(f"calibrate: {wall:.1f} s  (target < 60 s)  "
              f"fit {result.fit_percent_before:.2f} % -> {result.fit_percent_after:.2f} %")
        for effect in result.effects:
            print(f"  found {effect.name}: " + ", ".join(
                f"{k} = {effect.parameters[k]:.5g} +- {v:.2g}" for k, v in effect.standard_errors.items()))
        print(f"  unexplained: {result.unexplained or 'nothing'}")
        print("split (calls, seconds, share of the wall time; fits include their own replays):")
        for key, (calls, seconds) in sorted(split.items(), key=lambda kv: -kv[1][1]):
            print(f"  {key:42s} {calls:4d} {seconds:7.2f} s {100 * seconds / wall:5.1f} %")
        if args.figures:
            from cmmvib.calibrate.report import write_report

            start = time.perf_counter()
            write_report(result, tmp / "out")
            print(f"report (figures, calibration.md/.json): {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
