"""Where the controlled peak of each event sits: the table of docs/controller.md,
"Where the controlled peak sits".

    python docs/peak_location.py [--seed 1] [--cycles 3]      # about 10 s

Runs no control and the tuned preset on the nominal plant (docs/results.py's condition 0,
the scenario scenarios/paper_table2_cycles.yaml), and prints for each event of the last
cycle the uncontrolled peak-to-peak, the tuned preset's largest excursion and its time
after the event, the excursion of the other sign and its time, and the reduction. ``y`` is
the logged A/D measurement minus the mean over the initial rest (docs/metrics.md); the
window runs from the event to the next one, as the metrics' peak-to-peak does.
"""

import argparse
import pathlib
import sys
import tempfile

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import results  # noqa: E402  (docs/results.py: the same scenario and conditions)

from cmmvib.cosim.logreader import read_log  # noqa: E402
from cmmvib.cosim.metrics import metrics_from_log  # noqa: E402
from cmmvib.cosim.runner import run_case  # noqa: E402
from cmmvib.cosim.scenario import CaseSpec, load_scenario  # noqa: E402


def last_cycle_windows(case_type, parameters, seed, cycles):
    """``[(label, time after the event [s], y [V], peak-to-peak of the metrics [V])]``."""
    with tempfile.TemporaryDirectory() as folder:
        scenario = load_scenario(results._scenario_file(0, cycles, folder, seed))
        result = run_case(scenario, CaseSpec(case_type, case_type, parameters), out_dir=folder)
        log = read_log(result.log_path)
    metrics = metrics_from_log(log)
    t, y = log.signal("controller.measurement")
    y = y - metrics.baseline_v
    events = metrics.events[-4:]
    out = []
    for i, event in enumerate(events):
        end = events[i + 1].time_s if i + 1 < len(events) else t[-1] + 1.0
        window = (t >= event.time_s - 1e-9) & (t < end - 1e-9)
        out.append((event.label, t[window] - event.time_s, y[window], event.peak_to_peak_v))
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--cycles", type=int, default=3)
    args = parser.parse_args(argv)
    none = last_cycle_windows("none", {}, args.seed, args.cycles)
    tuned = last_cycle_windows("adaptive", {"preset": "tuned"}, args.seed, args.cycles)
    print("| event | uncontrolled p-p [V] | tuned: peak [V] at [ms] | the other side [V] at [ms] | reduction |")
    print("|---|---|---|---|---|")
    for (label, _, _, reference), (_, time, y, controlled) in zip(none, tuned):
        peak = int(np.argmax(np.abs(y)))
        other = int(np.argmin(y)) if y[peak] > 0 else int(np.argmax(y))
        print(f"| {label} | {reference:.3f} | {y[peak]:+.3f} at {1e3 * time[peak]:.1f} | "
              f"{y[other]:+.3f} at {1e3 * time[other]:.1f} | {100 * (1 - controlled / reference):.1f} % |")


if __name__ == "__main__":
    main()
