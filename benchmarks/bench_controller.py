"""Time one step of the supervisory adaptive controller (issue 5's speed target).

One step is everything the controller does per sample: on-line identification
(all orders, order test, detectors), supervision, Kalman filter and the
predictive law with its fallback checks. The loop is closed on the small
17 Hz mode plant of :mod:`cmmvib.controller.mode_plant` running the nominal
motion program (moves +X and -X with dwells), so the identifier and the
controller see realistic data; only the controller step is timed.

Targets: median <= 150 us, 99th percentile <= 400 us. Run::

    python benchmarks/bench_controller.py [--seconds 20] [--preset paper] [--repeat 3]

This machine is a virtual one whose pauses come and go over seconds: one 20 s run
can show a p99 of 250 us and the next 600 us for the same code. Each variant is
therefore measured ``--repeat`` times; the table shows the best run (the cost of the
code: a pause only ever adds time, as timeit's documentation argues) and the worst
run beside it, so that the spread is visible.

The speed of the machine itself also changes from day to day (the same commit measured
141 us on one day and 300-440 us on another). The first line therefore times two fixed
workloads that do not depend on this project, a pure-Python loop and a small numpy
product, best of five: compare runs on different days by them, not by the step alone.
"""

import argparse
import dataclasses
import time
import timeit

import numpy as np

from cmmvib.controller.adaptive import AdaptiveController
from cmmvib.controller.mode_plant import ModePlant, ModePlantParameters
from cmmvib.controller.settings import preset

TARGET_MEDIAN_US = 150.0
TARGET_P99_US = 400.0


def _program(seconds, sample_rate_hz, command_v=2.0, move_s=1.0, dwell_s=0.5):
    samples = int(seconds * sample_rate_hz)
    period = int(2 * (move_s + dwell_s) * sample_rate_hz)
    move, dwell = int(move_s * sample_rate_hz), int(dwell_s * sample_rate_hz)
    phase = np.arange(samples) % period
    forward = phase < move
    backward = (phase >= move + dwell) & (phase < 2 * move + dwell)
    reference = command_v * (forward.astype(float) - backward.astype(float))
    direction = np.where(phase < move + dwell, 1.0, -1.0)
    return reference, direction


def measure(settings, seconds):
    """Step durations [us] of the controller in closed loop over `seconds` of simulated time."""
    plant = ModePlant(ModePlantParameters(noise_v=0.005, offset_v=0.02), seed=1)
    controller = AdaptiveController(settings)
    reference, direction = _program(seconds, settings.sample_rate_hz)
    durations = np.empty(reference.size)
    clock = time.perf_counter_ns
    for k in range(reference.size):
        y = plant.measure()
        start = clock()
        command = controller.step(y, reference[k], direction[k])
        durations[k] = clock() - start
        plant.step(command)
    return durations * 1e-3


def machine_reference():
    """(pure-Python loop, 8x8 numpy product) [us], best of five: this machine's speed."""
    matrix = np.ones((8, 8))
    python_us = min(timeit.repeat(lambda: sum(range(100)), number=20000, repeat=5)) / 20000 * 1e6
    numpy_us = min(timeit.repeat(lambda: matrix @ matrix, number=20000, repeat=5)) / 20000 * 1e6
    return python_us, numpy_us


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated time [s]")
    parser.add_argument("--preset", default="paper", help="controller preset (paper, tuned)")
    parser.add_argument("--repeat", type=int, default=3, help="runs per variant (best and worst shown)")
    args = parser.parse_args()
    settings = preset(args.preset)
    measure(settings, 1.0)  # warm-up
    variants = {
        f"{args.preset}": settings,
        f"{args.preset}, no supervision": settings.without_supervision(),
        f"{args.preset}, order floor 8": dataclasses.replace(settings, control_order_floor=8),
    }
    python_us, numpy_us = machine_reference()
    print(f"this machine: sum(range(100)) {python_us:.2f} us, 8x8 matmul {numpy_us:.2f} us "
          "(best of 5)")
    print(f"controller step, closed loop on the 17 Hz mode plant, {args.seconds:g} s "
          f"simulated ({int(args.seconds * settings.sample_rate_hz)} steps), best of {args.repeat} runs")
    print(f"{'variant':34s} {'median us':>10s} {'p99 us':>8s} {'max us':>8s} "
          f"{'median/target':>14s} {'p99/target':>11s} {'worst run: median, p99 us':>27s}")
    for name, variant in variants.items():
        runs = []
        for _ in range(max(1, args.repeat)):
            durations = measure(variant, args.seconds)
            runs.append((np.median(durations), np.percentile(durations, 99), durations.max()))
        median = min(r[0] for r in runs)
        p99 = min(r[1] for r in runs)
        largest = min(r[2] for r in runs)
        worst = (max(r[0] for r in runs), max(r[1] for r in runs))
        print(f"{name:34s} {median:10.1f} {p99:8.1f} {largest:8.1f} "
              f"{median / TARGET_MEDIAN_US:14.2f} {p99 / TARGET_P99_US:11.2f} "
              f"{worst[0]:17.1f}, {worst[1]:.1f}")
    print(f"targets: median <= {TARGET_MEDIAN_US:g} us, p99 <= {TARGET_P99_US:g} us "
          "(ratio <= 1 meets the target)")


if __name__ == "__main__":
    main()
