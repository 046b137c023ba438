"""The figures CmmPlant's readme quotes about its defaults are what the model gives."""

import re

import numpy as np
import pytest

from cmmvib.fmus.build import model_sources, parameter_start_values
from support.fmu_pair import Instance
from support.linear_reference import closed_loop

README = model_sources("CmmPlant").readme


def _quoted(pattern):
    match = re.search(pattern, README.read_text(), re.S)
    assert match, f"{README} no longer says {pattern!r}"
    return [float(g) for g in match.groups()]


def test_the_belt_damping_ratios_quoted_are_those_of_the_defaults():
    # the readme said 0.04 "against the carriage": the figure of plant.md's start values
    # (k 3e5 N/m, c 150 N s/m), not of the defaults (3e6 N/m, 300 N s/m)
    held, free, low_hz, high_hz = _quoted(
        r"\| belt_damping \|[^|]*\| 300 \| damping ratio ≈ ([0-9.]+) of the carriage on the belt against a held "
        r"pulley, ≈ ([0-9.]+) of the free belt mode.*?belt poles are real, at ≈ ([0-9.]+) and ([0-9.]+) Hz")
    p = parameter_start_values("CmmPlant")
    k, c, m = p["belt_stiffness"], p["belt_damping"], p["carriage_mass"]
    mu = p["pulley_radius"] ** 2 / p["motor_inertia"] + 1.0 / m
    assert held == pytest.approx(c / (2.0 * np.sqrt(k * m)), rel=0.03)
    assert free == pytest.approx(c * mu / (2.0 * np.sqrt(k * mu)), rel=0.03)
    poles = np.linalg.eigvals(closed_loop(p, parameter_start_values("ServoLoop")).A)
    real_fast = sorted(abs(e) / (2 * np.pi) for e in poles if abs(e.imag) < 1e-6 and abs(e) > 2 * np.pi * 100)
    assert real_fast == pytest.approx([low_hz, high_hz], rel=0.01)


def test_the_turn_after_a_stop_is_what_the_readme_says():
    start_ms, duration_ms = _quoted(r"from some (\d+) ms\s+after every stop it moves the other way faster than the "
                                    r"threshold, for some (\d+) ms")
    plant, servo = Instance("CmmPlant"), Instance("ServoLoop")
    h, stop = 2.5e-4, 1.5
    threshold = plant.get(["direction_threshold"])[0]
    vr = [plant.vr[n] for n in ("motor_speed", "carriage_velocity", "travel_direction")]
    rows = []
    try:
        for k in range(int(2.0 / h)):
            t = k * h
            servo.set("velocity_command", 2.0 if t < stop else 0.0)  # 0.1 m/s, then a stop
            speed, velocity, direction = plant.slave.getReal(vr)
            rows.append((t, velocity, direction))
            servo.set("motor_speed", speed)
            plant.set("motor_torque", servo.get(["motor_torque"])[0])
            servo.slave.doStep(t, h)
            plant.slave.doStep(t, h)
    finally:
        plant.close()
        servo.close()
    t, v, d = np.array(rows).T
    assert (v[t < stop].max() - 0.1) / 0.1 == pytest.approx(0.045, abs=0.003)  # "about 4.5 %"
    back = t[(t > stop) & (v < -threshold)]
    assert back.min() - stop == pytest.approx(start_ms * 1e-3, abs=1.5e-3)
    assert back.max() - back.min() == pytest.approx(duration_ms * 1e-3, abs=3e-3)
    assert np.all(v[(t > back.min()) & (t < back.max())] < -threshold)  # one turn, no bounce in between
    assert np.all(d[t > back.min() + h] == -1.0)  # "stays switched until the next move"
