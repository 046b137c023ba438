"""Coupling error of the ServoLoop + CmmPlant co-simulation against a monolithic model.

Runs the two FMUs (Gauss-Seidel exchange, as the model descriptions' declared
dependencies order it) for a 0.5 V velocity-command step with the nonlinear
parts inactive, and compares with the same linear equations solved as one
continuous-time system by python-control. Prints the relative L2 error per
output at three communication steps, and the same for a strict-Jacobi
exchange (torque from the previous step's speed) to show why the order matters.

    python benchmarks/coupling_error.py
"""

import sys
from pathlib import Path

import control
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from support.fmu_pair import Instance, default_parameters, run_pair  # noqa: E402
from support.linear_reference import OUTPUTS, closed_loop  # noqa: E402

COMMAND_V = 0.5
NAMES = ("carriage_velocity", "accelerometer", "tip_acceleration")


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
                s.set("velocity_command", COMMAND_V if t >= 0.1 else 0.0)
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
    plant = default_parameters("CmmPlant")
    plant.update(accelerometer_noise_std=0.0, accelerometer_offset=0.0)
    servo = default_parameters("ServoLoop")
    model = closed_loop(plant, servo)
    print("relative L2 error vs monolithic python-control model, 0.5 V step, 1.5 s")
    print(f"{'exchange':>14} {'step [ms]':>10} " + " ".join(f"{n:>22}" for n in NAMES))
    for step in (2.5e-4, 1.25e-4, 6.25e-5):
        res = run_pair(lambda t: COMMAND_V if t >= 0.1 else 0.0, 1.5, plant, servo, step=step,
                       hold_steps=int(round(2.5e-3 / step)))
        ref = control.forced_response(model, res.time, np.where(res.time >= 0.1 - 1e-12, COMMAND_V, 0.0))
        errs = [np.linalg.norm(res.outputs[n] - ref.outputs[OUTPUTS.index(n)]) /
                np.linalg.norm(ref.outputs[OUTPUTS.index(n)]) for n in NAMES]
        print(f"{'Gauss-Seidel':>14} {step * 1e3:>10.4f} " + " ".join(f"{e:>21.3%} " for e in errs))
    t, outs = jacobi(plant, servo, 2.5e-4, 1.5)
    ref = control.forced_response(model, t, np.where(t >= 0.1 - 1e-12, COMMAND_V, 0.0))
    errs = [np.linalg.norm(outs[n] - ref.outputs[OUTPUTS.index(n)]) / np.linalg.norm(ref.outputs[OUTPUTS.index(n)])
            for n in NAMES]
    print(f"{'strict Jacobi':>14} {0.25:>10.4f} " + " ".join(f"{e:>21.3%} " for e in errs))


if __name__ == "__main__":
    main()
