"""Per-step cost of the same model built as FMI 2.0 CS, FMI 3.0 CS and FMI 2.0/3.0 ME (wrapped).

Each FMU is driven through the slave the runner uses (``FmuSlave(...)``: raw ctypes
calls; for the ME build, the fixed-step RK4 wrapper of ``cosim/me_slave.py``) with the
same loop the master runs at every 0.25 ms communication point: write the inputs
through a port, step, read the outputs through a port. ``doStep only`` is the step
call alone. Best of ``--repeat`` interleaved runs, in microseconds per communication step.

    python benchmarks/bench_fmi_versions.py [--steps 20000] [--repeat 5]
"""

import argparse
import time

import numpy as np

from cmmvib.cosim.fmu_slave import FmuSlave
from cmmvib.fmus.build import ensure_built

STEP_NS = 250_000
INPUTS = {"CmmPlant": ("motor_torque", "disturbance_force", "arm_extension"),
          "ServoLoop": ("velocity_command", "motor_speed")}


def per_step_us(name, fmi_version, interface, steps, **options):
    """(full loop, doStep only) in us per communication step, one run."""
    slave = FmuSlave(name, ensure_built(name, fmi_version=fmi_version, interface=interface), **options)
    slave.setup(0, 2 * steps * STEP_NS)
    try:
        slave.start()
        inputs = slave.real_port(slave.index(*INPUTS[name]))
        outputs = slave.real_port(slave.indices_with("output"))
        step = slave.stepper(STEP_NS)
        values = inputs.values
        values[:] = [0.1, 0.0, 1.0][:len(values)]
        start = time.perf_counter()
        for k in range(steps):
            values[0] = 0.1 if (k // 4000) % 2 else -0.1
            inputs.write()
            step(k * STEP_NS)
            outputs.read()
        full = (time.perf_counter() - start) / steps * 1e6
        start = time.perf_counter()
        for k in range(steps, 2 * steps):
            step(k * STEP_NS)
        return full, (time.perf_counter() - start) / steps * 1e6
    finally:
        slave.end()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    me_steps = max(1, args.steps // 5)
    variants = [("CmmPlant", "FMI 2.0 CS", 2, "cs", args.steps, {}),
                ("CmmPlant", "FMI 3.0 CS", 3, "cs", args.steps, {}),
                ("ServoLoop", "FMI 2.0 CS", 2, "cs", args.steps, {}),
                ("ServoLoop", "FMI 3.0 CS", 3, "cs", args.steps, {}),
                ("CmmPlant", "FMI 2.0 ME, RK4 4 x 62.5 us", 2, "me", me_steps, {}),
                ("CmmPlant", "FMI 3.0 ME, RK4 4 x 62.5 us", 3, "me", me_steps, {}),
                ("CmmPlant", "FMI 3.0 ME, RK4 1 x 250 us", 3, "me", me_steps, {"me_substep_s": 2.5e-4})]
    best = {v[:2]: (float("inf"), float("inf")) for v in variants}
    # Interleaved repeats: a load spike on the shared machine hits every variant alike.
    for _ in range(args.repeat):
        for name, build, version, interface, steps, options in variants:
            full, step = per_step_us(name, version, interface, steps, **options)
            best[name, build] = (min(best[name, build][0], full), min(best[name, build][1], step))
    rows = [(name, build, *best[name, build]) for name, build, *_ in variants]
    print(f"per 0.25 ms communication step, best of {args.repeat} ({args.steps} steps; ME {me_steps})")
    print(f"{'model':10s} {'build':28s} {'set+step+get [us]':>18s} {'doStep only [us]':>17s}")
    for name, build, full, step in rows:
        print(f"{name:10s} {build:28s} {full:18.2f} {step:17.2f}")
    base = {name: (full, step) for name, build, full, step in rows if build == "FMI 2.0 CS"}
    print("ratios against FMI 2.0 CS of the same model (set+step+get, doStep only):")
    for name, build, full, step in rows:
        if build != "FMI 2.0 CS":
            print(f"  {name:10s} {build:28s} {full / base[name][0]:6.2f}x {step / base[name][1]:6.2f}x")
    cs3 = next(r for r in rows if r[:2] == ("CmmPlant", "FMI 3.0 CS"))
    me = next(r for r in rows if r[0] == "CmmPlant" and r[1].startswith("FMI 3.0 ME, RK4 4"))
    print(f"ME-wrapped vs FMI 3.0 CS CmmPlant: {me[2] / cs3[2]:.1f}x per step "
          f"(+{me[2] - cs3[2]:.1f} us: 16 derivative calls and numpy RK4 arithmetic in Python)")
    return np.array([r[2] for r in rows])


if __name__ == "__main__":
    main()
