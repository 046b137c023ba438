"""How far the controller's C kernel and its numpy reference drift apart in closed loop.

    python benchmarks/kernel_agreement.py [--scenario scenarios/paper_table2_cycles.yaml]

Runs the tuned adaptive controller on the scenario twice, once with the kernel
(``controller/controller_kernel.c``: law, fallback checks, Kalman updates, bounded QP)
and once with every one of those in numpy, and prints when their velocity commands
first differ by more than 1e-12, 1e-9, 1e-6, 1e-3 and 0.1 V, and the last cycle's J(s)
improvement of both. The two agree to rounding at every sample (the tests check 1e-9 of
the command over 6 s on the mode plant); what this shows is how the closed loop on the
FMU plant amplifies a rounding-level difference, and so how much a single run's figures
can move with the machine's floating-point details (another BLAS, another compiler).
"""

import argparse
import pathlib
import tempfile

import numpy as np

from cmmvib.controller import adaptive, bounded_qp, kalman
from cmmvib.cosim.logreader import read_log
from cmmvib.cosim.metrics import EVENT_LABELS, improvement_percent, metrics_from_log
from cmmvib.cosim.runner import run_case
from cmmvib.cosim.scenario import CaseSpec, load_scenario

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _run(scenario, case, out, with_kernel):
    """The log of one run, with the kernel or with numpy only."""
    core_init, filter_init, qp_kernel = (adaptive.PredictiveCore.__init__,
                                         kalman.KalmanFilter.__init__, bounded_qp._kernel)
    if not with_kernel:
        def numpy_core(self, *args, **kwargs):
            core_init(self, *args, **kwargs)
            self.kernel = None

        def numpy_filter(self, *args, **kwargs):
            filter_init(self, *args, **kwargs)
            self._measurement_c = self._time_c = None

        adaptive.PredictiveCore.__init__ = numpy_core
        kalman.KalmanFilter.__init__ = numpy_filter
        bounded_qp._kernel = lambda: None
    try:
        run_case(scenario, case, out_dir=out, log=True)
    finally:
        adaptive.PredictiveCore.__init__ = core_init
        kalman.KalmanFilter.__init__ = filter_init
        bounded_qp._kernel = qp_kernel
    return read_log(pathlib.Path(out) / f"{case.name}.mcap")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper_table2_cycles.yaml"))
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario)
    adaptive_case = CaseSpec("adaptive", "adaptive", {"preset": "tuned"})
    with tempfile.TemporaryDirectory() as kernel_dir, tempfile.TemporaryDirectory() as numpy_dir:
        kernel_log = _run(scenario, adaptive_case, kernel_dir, True)
        numpy_log = _run(scenario, adaptive_case, numpy_dir, False)
        none_log = _run(scenario, CaseSpec("none", "none", {}), numpy_dir, False)
        time_s, ours = kernel_log.signal("controller.velocity_command")
        _, theirs = numpy_log.signal("controller.velocity_command")
        difference = np.abs(ours - theirs)
        print(f"{args.scenario}: tuned adaptive controller, velocity command with the kernel "
              "against numpy only")
        for threshold in (1e-12, 1e-9, 1e-6, 1e-3, 0.1):
            above = np.flatnonzero(difference > threshold)
            when = f"{time_s[above[0]]:.4f} s" if above.size else "never"
            print(f"  first difference > {threshold:g} V: {when}")
        print(f"  largest difference: {difference.max():.3g} V")
        baseline = metrics_from_log(none_log).j_last_cycle()
        for name, log in (("kernel", kernel_log), ("numpy", numpy_log)):
            last = metrics_from_log(log).j_last_cycle()
            print(f"  last cycle, J(s) improvement against no control ({name}): " + " / ".join(
                f"{improvement_percent(baseline[label], last[label]):.1f}"
                for label in EVENT_LABELS) + " %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
