"""Compare variants of the tuned preset over noise seeds and plant conditions.

    python docs/variants.py '{"f1": {"forgetting_factor": 1.0}}' \\
        [--conditions 0,5] [--seeds 1,2,3,4,5,6] [--cycles 4] [--jobs 2]
        [--mode-plant | --position-change 1.0,0.0[,1.0]]

The figures of the "tried" lists of docs/controller.md come from this script. Each variant
is a set of controller settings over the tuned preset (JSON: name -> {field: value}); the
tuned preset itself and the ZV shaper of docs/results.py are always run. The conditions
are the indices of ``docs/results.py``'s ``conditions()`` (0 nominal, 1 extension 0,
2 extension 0.5, 3/4 belt stiffness -/+50 %, 5/6 servo gain -/+50 %). For each case it
prints, over the seeds, the mean (and in brackets the lowest) improvement of J(s) and of
the peak-to-peak against no control with the same seed, in the columns start(+X) /
stop(+X) / start(-X) / stop(-X) of the last cycle, of the residual peak-to-peak (from the
speed change made on, docs/metrics.md) and of the settling time, the accelerometer's RMS
after the J(s) window [mV] (in brackets the highest), the latest time to 95 % speed over every
cycle and seed [ms] and the worst move's travel error [%] (the issue's rules), and the
latest time to stand still after a stop [ms] (the project's own rule: no later than ZV).

``--mode-plant`` runs the variants instead on the 17 Hz mode plant of
``tests/test_controller_closed_loop.py`` (no FMUs; its program, three cycles, last cycle):
the J improvement of the four events, the travel error of both moves [%] and the time to
speed of both starts against ZV's [samples].

``--position-change A,B[,C...]`` runs the nominal moves with the arm at extension A for
``--cycles`` cycles, then at B for as many, and so on, in one run (the arm moved between
measurements; ``1,0,1`` comes back): the J improvement of every cycle (mean over the
seeds), to show how fast each case re-adapts.
"""

import argparse
import json
import multiprocessing
import pathlib
import statistics
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import results  # noqa: E402  (docs/results.py: the same runs, conditions and metrics)

from cmmvib.cosim.metrics import EVENT_LABELS  # noqa: E402


def _indices(text, name):
    try:
        return [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise SystemExit(f"--{name} must be comma-separated integers, got {text!r}") from None


def _latest(times):
    """The largest of a run's {event: time [ms] or None}; inf if one was never reached."""
    return max(float("inf") if t is None else t for t in times.values())


def mode_plant(variants):
    """The variants (and the tuned preset) on the closed-loop tests' mode plant."""
    import dataclasses

    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
    import test_controller_closed_loop as loop

    from cmmvib.controller.adaptive import AdaptiveController
    from cmmvib.controller.settings import TUNED

    energy0, travel0, _ = loop._run(None)
    shaper = loop.ShaperFilter(loop.zv_shaper(loop.PARAMETERS.frequency_hz,
                                              loop.PARAMETERS.damping_ratio), 1.0 / loop.RATE_HZ)
    zv_rise = loop._run(lambda y, reference, direction: shaper.step(reference))[2]
    print(f"mode plant ({loop.CYCLES} cycles, last cycle); ZV reaches speed after {zv_rise} samples")
    for name, changes in {"tuned": {}, **variants}.items():
        controller = AdaptiveController(dataclasses.replace(TUNED, **changes))
        energy, travel, rise = loop._run(controller.step, idle_direction=0.0)
        improvement = 100.0 * (1.0 - np.array(energy) / np.array(energy0))
        print(f"  {name:12s} J " + " / ".join(f"{v:.1f}" for v in improvement)
              + "  travel error " + " / ".join(f"{v:.2f}" for v in 100 * (travel / travel0 - 1))
              + f" %  time to speed {rise} samples")


def position_change(cases, extensions, cycles, seeds, jobs):
    """Every cycle's J improvement when the arm moves through `extensions` in turn."""
    runs = [(name, kind, parameters, extensions, cycles, seed)
            for seed in seeds for name, (kind, parameters) in {"none": ("none", {}), **cases}.items()]
    with multiprocessing.Pool(jobs) as pool:
        done = pool.map(results.run_positions, runs)
    print(f"arm extension {' then '.join(str(e) for e in extensions)}, {cycles} cycles each "
          f"({len(seeds)} seeds, mean J improvement per cycle; columns as above)")
    for name in cases:
        improvement, travel, rise = results.position_summary(done, name, seeds)
        print(f"  {name:12s} " + " | ".join(
            " / ".join(f"{v:.1f}" for v in improvement[4 * c:4 * c + 4])
            for c in range(len(extensions) * cycles)))
        print(f"  {'':12s} time to speed <= {rise:.1f} ms, travel error <= {travel:.2f} %")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("variants", help="JSON object: name -> {controller setting: value}")
    parser.add_argument("--conditions", default="0")
    parser.add_argument("--seeds", default="1,2,3,4,5,6")
    parser.add_argument("--cycles", type=int, default=4)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--mode-plant", action="store_true",
                        help="run on the closed-loop tests' mode plant instead of the FMUs")
    parser.add_argument("--position-change", metavar="A,B[,C...]",
                        help="arm extension A, then B, ... in one run (re-adaptation)")
    args = parser.parse_args(argv)
    try:
        variants = json.loads(args.variants)
    except json.JSONDecodeError as error:
        raise SystemExit(f"variants: not JSON ({error})") from None
    if not isinstance(variants, dict) or not all(isinstance(v, dict) for v in variants.values()):
        raise SystemExit("variants: expected a JSON object of name -> {setting: value}")
    if args.mode_plant:
        mode_plant(variants)
        return
    conditions, seeds = _indices(args.conditions, "conditions"), _indices(args.seeds, "seeds")
    names = [name for name, _ in results.conditions()]
    for index in conditions:
        if not 0 <= index < len(names):
            raise SystemExit(f"--conditions: {index} is not one of 0..{len(names) - 1}")
    cases = {"zv": ("zv", {"frequency_hz": results.NOMINAL_MODE_HZ,
                           "damping_ratio": results.NOMINAL_DAMPING}),
             "tuned": ("adaptive", {"preset": "tuned"})}
    for name, changes in variants.items():
        cases[name] = ("adaptive", {"preset": "tuned", **changes})
    if args.position_change is not None:
        try:
            extensions = [float(v) for v in args.position_change.split(",")]
        except ValueError:
            extensions = []
        if len(extensions) < 2 or not all(0.0 <= v <= 1.0 for v in extensions):
            raise SystemExit("--position-change: expected two or more arm extensions in [0, 1] "
                             f"as A,B[,C...], got {args.position_change!r}")
        position_change(cases, extensions, args.cycles, seeds, args.jobs)
        return
    jobs = [(c, "none", "none", {}, args.cycles, s) for c in conditions for s in seeds]
    jobs += [(c, name, kind, parameters, args.cycles, s) for c in conditions for s in seeds
             for name, (kind, parameters) in cases.items()]
    with multiprocessing.Pool(args.jobs) as pool:
        runs = pool.map(results.run_one, jobs)
    by = {(r["condition"], r["case"], r["seed"]): r for r in runs}

    def summary(values, scale=1.0, worst=min):
        # None: not measured (a residual peak-to-peak whose speed change was not made, a
        # settling that did not happen). In brackets the worst seed: the lowest reduction.
        return " / ".join(
            "—" if None in values[label] else
            f"{scale * statistics.mean(values[label]):.1f} ({scale * worst(values[label]):.1f})"
            for label in EVENT_LABELS)

    for c in conditions:
        print(f"{names[c]} ({len(seeds)} seeds, {args.cycles} cycles, last cycle)")
        for name in cases:
            j = {label: [] for label in EVENT_LABELS}
            ptp = {label: [] for label in EVENT_LABELS}
            residual = {label: [] for label in EVENT_LABELS}
            settling = {label: [] for label in EVENT_LABELS}
            late = {label: [] for label in EVENT_LABELS}
            rise, travel, still = 0.0, 0.0, 0.0
            for s in seeds:
                run, none = by[(c, name, s)], by[(c, "none", s)]
                for label in EVENT_LABELS:
                    j[label].append(results.improvement_percent(none["j"][label], run["j"][label]))
                    ptp[label].append(results.improvement_percent(
                        none["peak_to_peak"][label], run["peak_to_peak"][label]))
                    residual[label].append(results.improvement_percent(
                        none["residual_peak_to_peak"][label], run["residual_peak_to_peak"][label]))
                    settling[label].append(results.improvement_percent(
                        none["settling"][label], run["settling"][label]))
                    late[label].append(run["late_rms"][label])
                rise = max(rise, _latest(run["worst_rise_ms"]))
                travel = max(travel, run["worst_travel_error_percent"])
                still = max(still, _latest(run["worst_still_ms"]))
            print(f"  {name:12s} J {summary(j)}\n  {'':12s} peak-to-peak {summary(ptp)}\n"
                  f"  {'':12s} residual peak-to-peak {summary(residual)}\n"
                  f"  {'':12s} settling time {summary(settling)}\n"
                  f"  {'':12s} RMS after the J window [mV] {summary(late, 1e3, max)}\n"
                  f"  {'':12s} time to speed <= {rise:.1f} ms, travel error <= {travel:.2f} %, "
                  f"to stand still <= {still:.1f} ms")


if __name__ == "__main__":
    main()
