"""What crash isolation costs: per-step overhead of an isolated FMU, and the nominal run.

Usage: python benchmarks/bench_isolation.py [--steps N] [--repeat R]

1. Per step: the built-in CmmPlant alone, stepped the way the master steps it (per
   communication point: write its feedthrough inputs, read its outputs and locals, write
   its other inputs, do the step), in process (FmuSlave) and isolated (IsolatedSlave: one
   pipe round trip per step, values in shared memory). Best of R runs of N steps; the
   difference is the price of isolation per step.
2. The nominal scenario (scenarios/paper_table2.yaml, MCAP logging on): real-time factor
   (simulated time / wall time of the stepping loop, child start-up included) with the
   plant in process and isolated, and with both plant and servo isolated. Best of R runs.
"""

import argparse
import dataclasses
import pathlib
import tempfile
import time

from cmmvib.cosim.fmu_slave import FmuSlave
from cmmvib.cosim.isolation import IsolatedSlave
from cmmvib.cosim.master import Master
from cmmvib.cosim.runner import run_case
from cmmvib.cosim.scenario import load_scenario
from cmmvib.fmus.build import ensure_built

ROOT = pathlib.Path(__file__).resolve().parents[1]
STEP_NS = 250_000


def per_step_us(slave, steps):
    """Wall time per communication point [us], the master's operations on one slave."""
    master = Master()  # only for the feedthrough split of the inputs, as the master makes it
    master.add_slave(slave, STEP_NS)
    early, late = master._split_inputs(0)
    early_port = slave.real_port([slave.index(n) for n in early]) if early else None
    late_port = slave.real_port([slave.index(n) for n in late])
    out_port = slave.real_port(slave.indices_with("output") + slave.indices_with("local"))
    late_port.values[:] = 0.05  # a constant motor torque: the plant moves
    slave.setup(0, steps * STEP_NS)
    try:
        slave.start()
        step = slave.stepper(STEP_NS)
        start = time.perf_counter()
        for n in range(steps):
            if early_port is not None:
                early_port.write()
            out_port.read()
            late_port.write()
            step(n * STEP_NS)
        return (time.perf_counter() - start) / steps * 1e6
    finally:
        slave.end()


def scenario_rtf(scenario, repeat, out):
    best = None
    for _ in range(repeat):
        result = run_case(scenario, scenario.cases[0], out)
        best = result if best is None or result.wall_s < best.wall_s else best
    return best.real_time_factor, best.wall_s, best.simulated_s


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    fmu = ensure_built("CmmPlant")
    inproc = min(per_step_us(FmuSlave("plant", fmu, {"noise_seed": 1}), args.steps) for _ in range(args.repeat))
    isolated = min(per_step_us(IsolatedSlave("plant", fmu, {"noise_seed": 1}), args.steps)
                   for _ in range(args.repeat))
    print(f"CmmPlant per communication step ({args.steps} steps, best of {args.repeat}):")
    print(f"  in process        {inproc:8.2f} us")
    print(f"  isolated          {isolated:8.2f} us")
    print(f"  isolation costs   {isolated - inproc:8.2f} us per step, ratio {isolated / inproc:.1f}x")

    base = load_scenario(ROOT / "scenarios" / "paper_table2.yaml")
    variants = {
        "in process": base,
        "plant isolated": dataclasses.replace(base, plant=dataclasses.replace(base.plant, isolate=True)),
        "plant and servo isolated": dataclasses.replace(
            base, plant=dataclasses.replace(base.plant, isolate=True),
            servo=dataclasses.replace(base.servo, isolate=True)),
    }
    print(f"\nnominal scenario ({base.path.name}, logging on, best of {args.repeat}):")
    with tempfile.TemporaryDirectory() as tmp:
        reference = None
        for label, scenario in variants.items():
            rtf, wall, simulated = scenario_rtf(scenario, args.repeat, pathlib.Path(tmp) / label.replace(" ", "_"))
            reference = reference or wall
            print(f"  {label:26s} x{rtf:6.1f} real time ({simulated:.1f} s simulated in {wall:.2f} s, "
                  f"{wall / reference:.2f}x the in-process wall time)")


if __name__ == "__main__":
    main()
