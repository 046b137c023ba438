"""The plant and servo FMUs against independent references and the paper's facts.

- coupled co-simulation vs a monolithic python-control model of the same
  linear equations (tests/support/linear_reference.py);
- the plant's fixed-step RK4 vs the exact zero-order-hold discretisation;
- spectra (paper Fig. 3 and 4) found by a peak finder on the computed spectrum;
- travel, settling time, sensor offset and noise.
"""

import numpy as np
import pytest
from scipy import signal

from support.coupling import gauss_seidel_errors, plant_integration_errors
from support.fmu_pair import Instance, default_parameters, run_pair

SAMPLE = 2.5e-3  # controller / A-D sample period [s]
EVERY = 10       # communication steps per A/D sample at 0.25 ms


def quiet_plant(**extra):
    p = default_parameters("CmmPlant")
    p.update(accelerometer_noise_std=0.0, accelerometer_offset=0.0, **extra)
    return p


def rel_l2(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


# ---------------------------------------------------------------- coupling error

def test_coupled_fmus_match_the_monolithic_linear_model():
    """Documented bound (docs/runner.md): at the 0.25 ms communication step the
    relative L2 error is below 2 % on the accelerometer and tip acceleration and
    below 0.2 % on the carriage velocity, and it falls as the step (first order:
    the torque is held over a step)."""
    coarse = gauss_seidel_errors(2.5e-4)
    fine = gauss_seidel_errors(1.25e-4)
    assert coarse["carriage_velocity"] < 2e-3
    assert coarse["accelerometer"] < 2e-2
    assert coarse["tip_acceleration"] < 2e-2
    for name in coarse:
        assert 1.5 < coarse[name] / fine[name] < 2.6, name


def test_plant_integration_error_against_exact_zoh_discretisation():
    """The plant alone, driven by a torque held per communication step, vs the
    exact ZOH discretisation of its linear model: the RK4 sub-steps (62.5 us)
    leave a relative L2 error below 2e-5 on every output (measured 1.0e-5 on the
    carriage acceleration and 8e-6 on motor speed, where the free belt mode at
    ~390 Hz acts most; ``python benchmarks/coupling_error.py`` prints them)."""
    errors = plant_integration_errors()
    assert set(errors) >= {"motor_speed", "carriage_velocity", "accelerometer"}
    for name, error in errors.items():
        assert error < 2e-5, name


# ---------------------------------------------------------------- spectra (paper Fig. 3, 4)

def _spectrum_after_move(direction, extension):
    plant = default_parameters("CmmPlant")
    plant["initial_direction"] = direction
    res = run_pair(lambda t: 2.0 * direction if 0.2 <= t < 3.2 else 0.0, 3.2, plant,
                   plant_inputs={"arm_extension": extension})
    t = res.time[::EVERY]
    y = res.sampled("accelerometer", EVERY)
    segment = y[t >= 0.2]
    f, p = signal.periodogram(segment - segment.mean(), fs=1 / SAMPLE, window="hann", nfft=8192)
    return f, 10 * np.log10(p + 1e-30)


def _has_peak(f, p_db, f0, tolerance_hz=0.4, above_floor_db=15.0, prominence_db=10.0):
    """A peak within tolerance of f0, standing out of the spectrum's floor."""
    peaks, props = signal.find_peaks(p_db, prominence=prominence_db)
    band = (f > 8) & (f < 45)
    floor = np.median(p_db[band])
    for i in peaks:
        if abs(f[i] - f0) <= tolerance_hz and p_db[i] > floor + above_floor_db:
            return True
    return False


@pytest.fixture(scope="module")
def spectra():
    return {(d, e): _spectrum_after_move(d, e) for d, e in [(1.0, 1.0), (-1.0, 1.0), (1.0, 0.0)]}


@pytest.mark.parametrize("f0", [21.2, 26.5, 34.2])
def test_extension_dependent_peaks(spectra, f0):
    assert _has_peak(*spectra[(1.0, 1.0)], f0), f"{f0} Hz missing with the arm extended"
    assert not _has_peak(*spectra[(1.0, 0.0)], f0), f"{f0} Hz present with the arm retracted"


def test_direction_dependent_peak(spectra):
    assert _has_peak(*spectra[(1.0, 1.0)], 30.8), "30.8 Hz missing moving +X"
    assert not _has_peak(*spectra[(-1.0, 1.0)], 30.8), "30.8 Hz present moving -X"


def test_dominant_mode_falls_as_the_arm_extends(spectra):
    def dominant(f, p):
        band = (f > 10) & (f < 25)
        return f[band][np.argmax(p[band])]

    assert dominant(*spectra[(1.0, 1.0)]) == pytest.approx(15.0, abs=0.3)
    assert dominant(*spectra[(1.0, 0.0)]) == pytest.approx(19.0, abs=0.3)


# ---------------------------------------------------------------- travel, settling, sensor

@pytest.fixture(scope="module")
def nominal_move():
    return run_pair(lambda t: 2.0 if 0.5 <= t < 3.5 else 0.0, 6.0, default_parameters("CmmPlant"))


def test_travel_is_velocity_times_time(nominal_move):
    res = nominal_move
    speed = 2.0 * default_parameters("ServoLoop")["speed_gain"] * default_parameters("CmmPlant")["pulley_radius"]
    travel = res.outputs["carriage_position"][-1] - res.outputs["carriage_position"][0]
    assert travel == pytest.approx(speed * 3.0, rel=0.01)


def test_uncontrolled_settling_is_of_the_order_of_a_second(nominal_move):
    res = nominal_move
    t = res.time[::EVERY]
    y = res.sampled("accelerometer", EVERY)
    y = y - y[t < 0.5].mean()
    after = (t >= 3.5)
    above = np.nonzero(np.abs(y[after]) > 0.1)[0]
    settling = (above[-1] + 1) * SAMPLE
    assert 0.5 < settling < 2.5
    # analytic check of the same figure: the dominant mode decays as exp(-zeta w t)
    p = default_parameters("CmmPlant")
    sigma = p["mode1_damping_ratio"] * 2 * np.pi * p["mode1_frequency_extended"]
    peak = np.abs(y[after][:40]).max()
    assert settling == pytest.approx(np.log(peak / 0.1) / sigma, rel=0.35)


def test_offset_and_noise_are_what_the_parameters_say():
    plant = default_parameters("CmmPlant")
    plant.update(accelerometer_offset=0.123, accelerometer_noise_std=0.02, noise_seed=11)
    res = run_pair(lambda t: 0.0, 5.0, plant)
    y = res.sampled("accelerometer", EVERY)
    n = len(y)
    assert y.mean() == pytest.approx(0.123, abs=4 * 0.02 / np.sqrt(n))
    assert y.std(ddof=1) == pytest.approx(0.02, rel=0.05)
    # white: lag-1 autocorrelation within the 99 % band
    r1 = np.corrcoef(y[:-1], y[1:])[0, 1]
    assert abs(r1) < 2.58 / np.sqrt(n)
    # reproducible for a seed, different for another
    again = run_pair(lambda t: 0.0, 0.5, plant).sampled("accelerometer", EVERY)
    assert np.array_equal(again, y[: len(again)])
    plant["noise_seed"] = 12
    other = run_pair(lambda t: 0.0, 0.5, plant).sampled("accelerometer", EVERY)
    assert not np.allclose(other, again)


def test_saturation_limits_the_current():
    servo = default_parameters("ServoLoop")
    res = run_pair(lambda t: 10.0 if t >= 0.05 else 0.0, 0.3, default_parameters("CmmPlant"), servo)
    p = default_parameters("CmmPlant")
    total_inertia = p["motor_inertia"] + p["carriage_mass"] * p["pulley_radius"] ** 2
    max_accel = servo["current_limit"] * servo["torque_constant"] / total_inertia * p["pulley_radius"]
    accel = np.diff(res.outputs["carriage_velocity"]) / 2.5e-4
    # on average over the acceleration phase the carriage cannot beat the torque limit
    window = slice(int(0.06 / 2.5e-4), int(0.08 / 2.5e-4))
    assert accel[window].mean() <= max_accel * 1.01
    assert accel[window].mean() >= max_accel * 0.8


def test_disturbance_force_acts_on_the_carriage_at_once():
    plant = quiet_plant()
    inst = Instance("CmmPlant", plant)
    try:
        inst.set("disturbance_force", 30.0)
        # direct feedthrough: the carriage acceleration is F/m before any step
        assert inst.get(["carriage_acceleration"])[0] == pytest.approx(30.0 / plant["carriage_mass"])
        for k in range(400):
            inst.slave.doStep(k * 2.5e-4, 2.5e-4)
        assert inst.get(["carriage_velocity"])[0] > 0.0
    finally:
        inst.close()


def test_arm_extension_is_an_input_that_can_change_during_a_run():
    plant = default_parameters("CmmPlant")
    inst = Instance("CmmPlant", plant, {"arm_extension": 0.0})
    try:
        assert inst.get(["mode1_frequency"])[0] == pytest.approx(plant["mode1_frequency_retracted"])
        inst.slave.doStep(0.0, 2.5e-4)
        inst.set("arm_extension", 0.5)
        expected = 0.5 * (plant["mode1_frequency_retracted"] + plant["mode1_frequency_extended"])
        assert inst.get(["mode1_frequency"])[0] == pytest.approx(expected)
    finally:
        inst.close()


@pytest.mark.parametrize("initial_direction, travel_direction", [(-1.0, -1.0), (0.0, 1.0), (1.0, 1.0)])
def test_initial_values_in_initialization_mode_follow_the_initial_direction(initial_direction, travel_direction):
    # The initial unknowns read in Initialization Mode are those of the parameters set: with
    # initial_direction -1 the direction mode (present in +X) is not excited. It was: the
    # direction was taken from initial_direction only on leaving Initialization Mode, so
    # tip_acceleration read -0.49 m/s2 there and -0.14 m/s2 just after, for one and the same point.
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from cmmvib.fmus.build import ensure_built

    path = str(ensure_built("CmmPlant"))
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier="CmmPlant", instanceName="init")
    slave.instantiate()
    try:
        slave.setupExperiment(startTime=0.0)
        slave.setReal([vr["initial_direction"], vr["disturbance_force"]], [initial_direction, 15.0])
        slave.enterInitializationMode()
        outputs = [vr["tip_acceleration"], vr["travel_direction"]]
        during = slave.getReal(outputs)
        slave.exitInitializationMode()
        after = slave.getReal(outputs)
        assert during == after
        assert after[1] == travel_direction
    finally:
        slave.freeInstance()
