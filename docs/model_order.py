"""How well ARX models of each order can represent the plant, noise-free.

    python docs/model_order.py [--orders 8,12,16]

For the nominal plant and the servo gain at -50 % (``docs/results.py``'s conditions 0 and
5), in both directions, a 2 V velocity step is replayed through the servo and plant FMUs
with the noise off (``calibrate.replay.step_responses``, 4 s, until the ringing has
decayed), an ARX model of each order is fitted to it by batch least squares
(``ident.batch.fit_arx``), and the model is run free from the same command. Printed: the
relative RMS error of its step response over the first 150 ms (60 controller samples, the
speed change and its first ringing), in %. An order that reproduces the plant gives 0.
The figures behind the tuned preset's ``max_order`` 16 (docs/controller.md, "Presets").
Takes about 10 s.
"""

import argparse
import pathlib
import sys
import tempfile

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import results  # noqa: E402  (the scenario and its plant conditions)

from cmmvib.calibrate.replay import step_responses  # noqa: E402
from cmmvib.controller.limits import levels_to_outputs  # noqa: E402
from cmmvib.cosim.scenario import load_scenario  # noqa: E402
from cmmvib.ident.batch import fit_arx  # noqa: E402

SAMPLES = 1600  # 4 s at 400 Hz
WINDOW = 60  # 150 ms
REST = 20


def free_run(a, b, u):
    """y of y(t) = sum a_i y(t-i) + sum b_i u(t-i), from rest."""
    m = len(a)
    y = np.zeros(u.size)
    for t in range(m, u.size):
        y[t] = a @ y[t - m:t][::-1] + b @ u[t - m:t][::-1]
    return y


def errors(scenario_path, direction, orders):
    """{order: relative RMS error [%] of the fitted model's step response, first 150 ms}."""
    overrides = [f"plant.parameters.initial_direction={float(direction)}"]
    scenario = load_scenario(scenario_path, overrides=overrides)
    response = step_responses(scenario, direction * 2.0, SAMPLES)
    u = np.r_[np.zeros(REST), np.ones(SAMPLES - REST)]
    y = levels_to_outputs(response.accel) @ u
    window = slice(REST, REST + WINDOW)
    out = {}
    for order in orders:
        fit = fit_arx(y, u, order)
        e = free_run(fit.a, fit.b, u)[window] - y[window]
        out[order] = 100.0 * np.sqrt(np.mean(e ** 2) / np.mean(y[window] ** 2))
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--orders", default="8,12,16")
    args = parser.parse_args(argv)
    try:
        orders = [int(v) for v in args.orders.split(",")]
    except ValueError:
        raise SystemExit(f"--orders must be comma-separated integers, got {args.orders!r}") from None
    names = [name for name, _ in results.conditions()]
    print("ARX(n) fitted to a noise-free 4 s step: step-response error over the first 150 ms [%]")
    print("condition              direction  " + "  ".join(f"n={n:<4d}" for n in orders))
    with tempfile.TemporaryDirectory() as directory:
        for condition in (0, 5):
            path = results._scenario_file(condition, 1, directory)
            for direction in (+1, -1):
                row = errors(path, direction, orders)
                print(f"{names[condition]:22s} {'+X' if direction > 0 else '-X':9s}  "
                      + "  ".join(f"{row[n]:6.1f}" for n in orders))


if __name__ == "__main__":
    main()
