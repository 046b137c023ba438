"""The runner's co-simulation against a monolithic reference of the same linear system.

The runner (master, FmuSlaves, Gauss-Seidel exchange by declared dependencies,
D/A hold at 400 Hz) runs a 0.5 V velocity step with the nonlinear parts
inactive; python-control solves the same equations as one continuous system
(tests/support/linear_reference.py). Documented bound (docs/runner.md, README):
relative L2 error below 2 % on the accelerometer and below 0.2 % on the carriage
velocity at the default 0.25 ms fine step.
"""

import textwrap

import control
import numpy as np

from cmmvib.cosim.logreader import read_log
from cmmvib.cosim.runner import run_scenario
from cmmvib.cosim.scenario import load_scenario
from support.fmu_pair import default_parameters
from support.linear_reference import OUTPUTS, closed_loop

SCENARIO = """\
schema_version: 1
name: coupling
plant:
  fmu: builtin
  parameters: {accelerometer_noise_std: 0.0, accelerometer_offset: 0.0, direction_mode_participation: 0.0}
servo:
  fmu: builtin
timing: {fine_step: 0.00025, controller_step: 0.0025, initial_rest: 0.1}
motion:
  cycles: 1
  moves:
    - {direction: +X, command: 0.5, duration: 1.4, dwell: 0.0, arm_extension: 1.0}
cases: [none]
"""


def test_runner_coupling_error_is_within_the_documented_bound(tmp_path):
    path = tmp_path / "coupling.yaml"
    path.write_text(textwrap.dedent(SCENARIO))
    run_scenario(load_scenario(path), tmp_path / "out")
    log = read_log(tmp_path / "out" / "none.mcap")
    plant = default_parameters("CmmPlant")
    plant.update(accelerometer_noise_std=0.0, accelerometer_offset=0.0, direction_mode_participation=0.0)
    model = closed_loop(plant, default_parameters("ServoLoop"))
    t, velocity = log.signal("plant.carriage_velocity")
    _, accelerometer = log.signal("plant.accelerometer")
    window = t < 1.5 - 1e-9
    t, velocity, accelerometer = t[window], velocity[window], accelerometer[window]
    reference = control.forced_response(model, t, np.where(t >= 0.1 - 1e-12, 0.5, 0.0))
    ref_v = reference.outputs[OUTPUTS.index("carriage_velocity")]
    ref_a = reference.outputs[OUTPUTS.index("accelerometer")]
    err_v = np.linalg.norm(velocity - ref_v) / np.linalg.norm(ref_v)
    err_a = np.linalg.norm(accelerometer - ref_a) / np.linalg.norm(ref_a)
    assert err_v < 2e-3
    assert err_a < 2e-2
