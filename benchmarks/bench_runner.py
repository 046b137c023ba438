"""Speed of `cmmvib run` on the nominal scenario: real-time factor, cost of logging,
and the share of wall time spent outside the FMUs' own C code.

Usage: python benchmarks/bench_runner.py [--repeat N] [--scenario PATH]

Real-time factor = simulated time / wall time of the stepping loop (best of N runs, to
keep other load on the machine out of the figure). The C-code time is measured apart:
the same sequence of FMI calls (per fine step: plant fmi2GetReal, servo fmi2SetReal and
fmi2GetReal, plant fmi2SetReal, two fmi2DoStep) is made in a tight loop on fresh
instances, and the ctypes cost of a call that does no work (fmi2GetReal of zero
variables) times the number of calls is subtracted. Targets (issue 3): open loop at
least 30x real time; logging at most 20 % of the run.
"""

import argparse
import ctypes
import pathlib
import tempfile
import time

from cmmvib.cosim.fmu_slave import FmuSlave
from cmmvib.cosim.runner import run_case
from cmmvib.cosim.scenario import load_scenario

ROOT = pathlib.Path(__file__).resolve().parents[1]


def best_run(scenario, repeat, log, out):
    walls = []
    for _ in range(repeat):
        result = run_case(scenario, scenario.cases[0], out, log=log)
        walls.append(result.wall_s)
    return result.simulated_s, min(walls)


def fmu_c_time(scenario, steps):
    """Seconds spent in the FMUs' C code for ``steps`` fine steps of the servo-plant pair."""
    from cmmvib.fmus.build import ensure_built

    plant = FmuSlave("plant", scenario.plant.fmu or ensure_built("CmmPlant"), {"noise_seed": 1})
    servo = FmuSlave("servo", scenario.servo.fmu or ensure_built("ServoLoop"))
    for slave in (plant, servo):
        slave.setup(0, steps * scenario.fine_step_ns)
        slave.start()
    try:
        plant_out = plant.real_port(plant.indices_with("output") + plant.indices_with("local"))
        plant_in = plant.real_port(plant.indices_with("input"))
        plant_in.values[:] = [0.0, 0.0, 1.0]
        servo_in = servo.real_port(servo.indices_with("input"))
        servo_in.values[:] = [2.0, 0.0]
        servo_out = servo.real_port(servo.indices_with("output") + servo.indices_with("local"))
        pg, ps, sg, ss = plant._get_real_raw, plant._set_real_raw, servo._get_real_raw, servo._set_real_raw
        pc, sc = plant._component, servo._component
        pds, sds = plant._do_step, servo._do_step
        h = scenario.fine_step_ns * 1e-9
        start = time.perf_counter()
        for n in range(steps):
            t = n * h
            pg(pc, plant_out._vrs, plant_out._count, plant_out._pointer)
            ss(sc, servo_in._vrs, servo_in._count, servo_in._pointer)
            sg(sc, servo_out._vrs, servo_out._count, servo_out._pointer)
            ps(pc, plant_in._vrs, plant_in._count, plant_in._pointer)
            pds(pc, t, h, 1)
            sds(sc, t, h, 1)
        loop = time.perf_counter() - start
        empty = ctypes.c_size_t(0)
        start = time.perf_counter()
        for n in range(steps):
            pg(pc, plant_out._vrs, empty, plant_out._pointer)
            pg(pc, plant_out._vrs, empty, plant_out._pointer)
            pg(pc, plant_out._vrs, empty, plant_out._pointer)
            pg(pc, plant_out._vrs, empty, plant_out._pointer)
            pg(pc, plant_out._vrs, empty, plant_out._pointer)
            pg(pc, plant_out._vrs, empty, plant_out._pointer)
        overhead = time.perf_counter() - start
        return max(loop - overhead, 0.0), loop
    finally:
        plant.end()
        servo.end()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper_table2.yaml"))
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as out:
        configs = (("logging off", [], False), ("logging on (cdr)", [], True),
                   ("logging on (json)", ["logging.encoding=json"], True))
        scenarios = {label: load_scenario(args.scenario, overrides) for label, overrides, _ in configs}
        figures = {label: float("inf") for label, _, _ in configs}
        # Interleaved repeats, best of each: other load on the machine hits all alike.
        for _ in range(args.repeat):
            for label, _, log in configs:
                simulated, wall = best_run(scenarios[label], 1, log, out)
                figures[label] = min(figures[label], wall)
        for label, _, _ in configs:
            wall = figures[label]
            print(f"{label:20s} {simulated:6.2f} s simulated in {wall:6.3f} s wall: "
                  f"x{simulated / wall:6.1f} real time")
        off, on = figures["logging off"], figures["logging on (cdr)"]
        print(f"logging (cdr) costs {100 * (on - off) / on:5.1f} % of the logged run "
              f"(target <= 20 %); json: {100 * (figures['logging on (json)'] - off) / figures['logging on (json)']:5.1f} %")
        scenario = load_scenario(args.scenario)
        steps = scenario.stop_time_ns() // scenario.fine_step_ns
        c_time, raw_loop = min((fmu_c_time(scenario, steps) for _ in range(args.repeat)), key=lambda x: x[0])
        print(f"FMU C code: {c_time:6.3f} s of {off:6.3f} s (logging off); outside the FMUs' C code: "
              f"{100 * (1 - c_time / off):5.1f} % of wall time")
        print(f"bare FMI call loop (no master): {raw_loop:6.3f} s, x{steps * scenario.fine_step_ns * 1e-9 / raw_loop:6.1f} real time")


if __name__ == "__main__":
    main()
