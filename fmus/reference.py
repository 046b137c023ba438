"""Reference results of the built-in FMUs simulated alone (a third-party view).

Each model's ``reference.csv`` is what :func:`simulate_reference` returns for
it, written by ``python -m cmmvib.fmus.reference``; a test checks that a
fresh build reproduces the stored file, so any change of the physics shows
up as a reviewed change of the reference.
"""

import csv
import sys
from pathlib import Path

import numpy as np

from cmmvib.fmus.build import MODELS, ensure_built, model_sources

__all__ = ["REFERENCE_INPUTS", "simulate_reference", "read_reference", "write_reference"]

#: Constant inputs each reference run holds (documented in the model readmes).
REFERENCE_INPUTS = {
    "CmmPlant": {"motor_torque": 0.05, "disturbance_force": 0.0, "arm_extension": 1.0},
    "ServoLoop": {"velocity_command": 1.0, "motor_speed": 2.0},
}
_STOP_TIME = 1.0
#: fmpy's co-simulation driver steps at the output interval (its step_size is for model
#: exchange's fixed-step solvers): communication points every 2.5 ms.
_OUTPUT_INTERVAL = 2.5e-3


def simulate_reference(name):
    """Simulate a built-in model alone with :data:`REFERENCE_INPUTS` through ``fmpy.simulate_fmu``.

    Returns
    -------
    numpy.ndarray
        Structured array with ``time`` and every output.
    """
    from fmpy import simulate_fmu

    inputs = REFERENCE_INPUTS[name]
    signals = np.array([(0.0, *inputs.values()), (_STOP_TIME, *inputs.values())],
                       dtype=[("time", float)] + [(k, float) for k in inputs])
    return simulate_fmu(str(ensure_built(name)), stop_time=_STOP_TIME,
                        output_interval=_OUTPUT_INTERVAL, input=signals, fmi_type="CoSimulation")


def write_reference(name, path=None):
    """Write ``reference.csv`` of a model (default: in its source folder)."""
    result = simulate_reference(name)
    path = Path(path) if path else model_sources(name).model_dir / "reference.csv"
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(result.dtype.names)
        for row in result:
            writer.writerow([repr(float(v)) for v in row])
    return path


def read_reference(name):
    """Read a model's stored ``reference.csv`` as a dict of column name -> ndarray."""
    path = model_sources(name).model_dir / "reference.csv"
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, values = rows[0], np.array(rows[1:], dtype=float)
    return {h: values[:, i] for i, h in enumerate(header)}


if __name__ == "__main__":  # pragma: no cover - maintenance entry point
    for model in sys.argv[1:] or MODELS:
        print(write_reference(model))
