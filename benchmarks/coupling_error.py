"""Coupling error of the ServoLoop + CmmPlant co-simulation against a monolithic model.

Runs the two FMUs (Gauss-Seidel exchange, as the model descriptions' declared
dependencies order it) for a 0.5 V velocity-command step with the nonlinear
parts inactive, and compares with the same linear equations solved as one
continuous-time system by python-control. Prints the relative L2 error per
output at three communication steps, and the same for a strict-Jacobi
exchange (torque from the previous step's speed) to show why the order matters.
Then the plant alone against the exact zero-order-hold solution of its linear
model: the error of its own RK4 sub-steps.

    python benchmarks/coupling_error.py
"""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from support.coupling import (COMMAND_V, DURATION_S, NAMES, STEP_TIME_S, gauss_seidel_errors,  # noqa: E402
                              linear_parameters, plant_integration_errors, relative_errors)
from support.fmu_pair import Instance  # noqa: E402


def jacobi(plant, servo, step, duration):
    p, s = Instance("CmmPlant", plant), Instance("ServoLoop", servo)
    n = int(round(duration / step))
    hold = int(round(2.5e-3 / step))
    out = np.zeros((n, len(NAMES)))
    speed, torque = 0.0, 0.0
    try:
        for k in range(n):
            t = k * step
            if k % hold == 0:
                s.set("velocity_command", COMMAND_V if t >= STEP_TIME_S else 0.0)
            out[k] = p.get(NAMES)
            s.set("motor_speed", speed)         # speed of the previous exchange
            p.set("motor_torque", torque)       # torque of the previous exchange
            s.slave.doStep(t, step)
            p.slave.doStep(t, step)
            speed = p.get(["motor_speed"])[0]
            torque = s.get(["motor_torque"])[0]
    finally:
        p.close()
        s.close()
    return np.arange(n) * step, {k: out[:, i] for i, k in enumerate(NAMES)}


def main():
    plant, servo = linear_parameters()
    print(f"relative L2 error vs monolithic python-control model, {COMMAND_V} V step, {DURATION_S} s")
    print(f"{'exchange':>14} {'step [ms]':>10} " + " ".join(f"{n:>22}" for n in NAMES))
    for step in (2.5e-4, 1.25e-4, 6.25e-5):
        errs = gauss_seidel_errors(step)
        print(f"{'Gauss-Seidel':>14} {step * 1e3:>10.4f} " + " ".join(f"{errs[n]:>21.3%} " for n in NAMES))
    t, outs = jacobi(plant, servo, 2.5e-4, DURATION_S)
    errs = relative_errors(t, outs, plant, servo)
    print(f"{'strict Jacobi':>14} {0.25:>10.4f} " + " ".join(f"{errs[n]:>21.3%} " for n in NAMES))
    errors = plant_integration_errors()
    print("the plant alone (RK4 sub-steps) vs the exact zero-order-hold solution, relative L2:")
    print("  " + ", ".join(f"{name} {error:.1e}" for name, error in errors.items()))


if __name__ == "__main__":
    main()
