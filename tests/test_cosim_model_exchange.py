"""The model-exchange wrapper (cosim/me_slave.py, FMI 3.0 and 2.0) against the co-simulation
build of the same model, against RK4's error order, against the linear model's eigenvalues, and
against an independent importer (fmpy's CVode driver); what it refuses, it refuses by name.
"""

import re
import shutil
import zipfile

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

from cmmvib.cosim.errors import FmuError
from cmmvib.cosim.fmu_slave import FmuSlave
from cmmvib.cosim.logreader import read_log
from cmmvib.cosim.me_slave import DEFAULT_SUBSTEP_S, STABILITY_LIMIT, Fmi2ModelExchangeSlave, ModelExchangeSlave
from cmmvib.fmus.build import ensure_built
from cmmvib.fmus.reference import REFERENCE_INPUTS, read_reference
from support.fmu_pair import default_parameters
from support.linear_reference import plant_open_loop

STEP_NS = 250_000  # the scenario's plant communication step
COMPARED = ("motor_speed", "carriage_position", "carriage_velocity", "carriage_acceleration", "tip_acceleration",
            "accelerometer", "belt_force", "travel_direction", "tip_deflection")


def me_fmu(fmi_version=3):
    return ensure_built("CmmPlant", fmi_version=fmi_version, interface="me")


def run(path, steps, parameters=None, torque=None, **options):
    """Step a plant slave with a torque program; rows of COMPARED at every point."""
    slave = FmuSlave("plant", path, parameters or {}, **options)
    slave.setup(0, steps * STEP_NS)
    try:
        slave.start()
        out = slave.real_port([slave.index(n) for n in COMPARED])
        inputs = slave.real_port(slave.index("motor_torque", "disturbance_force", "arm_extension"))
        step = slave.stepper(STEP_NS)
        rows = [out.read().copy()]
        for k in range(steps):
            t = k * STEP_NS * 1e-9
            inputs.values[:] = (torque(t), 2.0 if 0.05 < t < 0.06 else 0.0, 1.0 - 0.3 * t)
            inputs.write()
            step(k * STEP_NS)
            rows.append(out.read().copy())
        return slave, np.array(rows)
    finally:
        slave.end()


def sine_through_zero(t):
    return 0.3 * np.sin(40 * t) - 0.05  # the carriage reverses: step events


def test_construction_picks_the_model_exchange_slave():
    slave = FmuSlave("plant", me_fmu())
    assert type(slave) is ModelExchangeSlave and slave.n_states == 16
    slave = FmuSlave("plant", me_fmu(2))
    assert type(slave) is Fmi2ModelExchangeSlave and slave.n_states == 16
    assert validate_fmu(str(me_fmu(2))) == [] and validate_fmu(str(me_fmu(3))) == []
    assert type(FmuSlave("plant", ensure_built("CmmPlant", fmi_version=3))).__name__ == "Fmu3Slave"
    with pytest.raises(FmuError, match="without a model-exchange interface"):
        FmuSlave("plant", ensure_built("CmmPlant", fmi_version=3), interface="me")
    with pytest.raises(FmuError, match="needs a FmuSlave, not a Fmu3Slave"):
        type(FmuSlave("plant", ensure_built("CmmPlant", fmi_version=3)))("plant", ensure_built("CmmPlant"))

    class Subclass(FmuSlave):  # a subclass written elsewhere keeps its class (backward compatible)
        pass

    assert type(Subclass("plant", ensure_built("CmmPlant"))) is Subclass
    with pytest.raises(FmuError, match="needs a ModelExchangeSlave; Subclass derives from FmuSlave"):
        Subclass("plant", me_fmu())


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_me_wrapped_plant_reproduces_the_cs_fmu_at_the_default_substep(fmi_version):
    """Same derivative function, same RK4, same 62.5 us step, same direction rule applied
    after every step (a step event in ME): equal to round-off, direction switches included."""
    _, cs = run(ensure_built("CmmPlant", fmi_version=fmi_version), 1200, {"noise_seed": 5}, sine_through_zero)
    slave, me = run(me_fmu(fmi_version), 1200, {"noise_seed": 5}, sine_through_zero)
    assert slave.substeps == STEP_NS * 1e-9 / DEFAULT_SUBSTEP_S == 4
    direction = cs[:, COMPARED.index("travel_direction")]
    assert set(direction) == {-1.0, 1.0} and np.count_nonzero(np.diff(direction)) >= 2
    scale = np.max(np.abs(cs), axis=0)
    assert np.all(np.abs(me - cs) <= 1e-12 * scale)


def test_me_error_falls_as_the_fourth_power_of_the_substep():
    """RK4 is fourth order: with errors E(h) = c h^4 against the exact solution, the
    differences to the 62.5 us co-simulation are E(4h0)-E(h0) = 255 c h0^4 and
    E(2h0)-E(h0) = 15 c h0^4, a ratio of 17. (No direction switch here: its timing is
    quantised to the substep, a first-order effect by design.)"""
    quiet = {"direction_threshold": 1.0, "accelerometer_noise_std": 0.0}
    torque = lambda t: 0.3 * np.sin(40 * t) + 0.1  # noqa: E731
    _, cs = run(ensure_built("CmmPlant"), 800, quiet, torque)
    errors = {}
    for substep in (2 * DEFAULT_SUBSTEP_S, 4 * DEFAULT_SUBSTEP_S):
        _, me = run(me_fmu(), 800, quiet, torque, me_substep_s=substep)
        errors[substep] = np.max(np.abs(me - cs), axis=0)
    for name in ("motor_speed", "carriage_velocity", "carriage_acceleration", "tip_acceleration", "accelerometer"):
        i = COMPARED.index(name)
        ratio = errors[4 * DEFAULT_SUBSTEP_S][i] / errors[2 * DEFAULT_SUBSTEP_S][i]
        assert 17 / 1.3 < ratio < 17 * 1.3, (name, ratio)
        # and small: below 0.2 % of the signal's range even at one substep per 250 us step
        assert errors[4 * DEFAULT_SUBSTEP_S][i] < 2e-3 * np.ptp(cs[:, i]), name


def test_stability_check_uses_the_plants_eigenvalues_and_refuses_a_long_substep():
    slave = FmuSlave("plant", me_fmu())
    slave.setup(0, 10 * STEP_NS)
    try:
        slave.start()
        slave.do_step(0, STEP_NS)
        radius = slave.spectral_radius
    finally:
        slave.end()
    # the linear python-control model of the same equations (the PI state dropped)
    a = plant_open_loop(default_parameters("CmmPlant")).A[:16, :16]
    assert radius == pytest.approx(np.max(np.abs(np.linalg.eigvals(a))), rel=1e-5)
    assert 2400 < radius < 2600  # the belt mode, ~396 Hz
    slave = FmuSlave("plant", me_fmu(), me_substep_s=1e-3)
    slave.setup(0, 10 * 4_000_000)
    try:
        slave.start()
        with pytest.raises(FmuError, match=r"RK4 substep 0.001 s is too long.*set me_substep_s to at most") as info:
            slave.do_step(0, 4_000_000)
    finally:
        slave.end()
    advised = float(re.search(r"at most ([0-9.e-]+) s", str(info.value)).group(1))
    assert advised == pytest.approx(STABILITY_LIMIT / radius, rel=1e-2)
    _, rows = run(me_fmu(), 40, {}, lambda t: 0.1, me_substep_s=advised)
    assert np.all(np.isfinite(rows))


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_an_independent_importer_integrates_the_me_fmu_to_the_cs_reference(fmi_version):
    """fmpy's own model-exchange driver (CVode, variable step, its own event handling)
    on the ME build against the stored co-simulation reference result: the CS RK4 error
    is ~1e-6 of each signal's range and CVode runs at rtol 1e-8, so a 1e-4 agreement
    checks the FMU's model-exchange interface, not the integrators."""
    inputs = REFERENCE_INPUTS["CmmPlant"]
    signals = np.array([(0.0, *inputs.values()), (1.0, *inputs.values())],
                       dtype=[("time", float)] + [(k, float) for k in inputs])
    result = simulate_fmu(str(me_fmu(fmi_version)), stop_time=1.0, output_interval=2.5e-3, input=signals,
                          fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-8)
    reference = read_reference("CmmPlant")
    assert np.array_equal(result["time"], reference["time"])
    for name in ("motor_speed", "carriage_position", "carriage_velocity", "carriage_acceleration",
                 "tip_acceleration", "accelerometer"):
        assert np.max(np.abs(result[name] - reference[name])) < 1e-4 * np.ptp(reference[name]), name


def _edited_fmu(tmp_path, source, name, edit):
    path = tmp_path / name
    shutil.copyfile(source, path)
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(path, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = edit(data.decode()).encode()
            zout.writestr(item, data)
    return path


def test_what_the_wrapper_does_not_support_is_refused_by_name(tmp_path):
    indicator = _edited_fmu(tmp_path, me_fmu(), "indicator.fmu", lambda xml: xml.replace(
        "</ModelStructure>", '  <EventIndicator valueReference="12" />\n  </ModelStructure>'))
    with pytest.raises(FmuError, match="1 event indicator.*state events are not supported"):
        FmuSlave("plant", indicator)
    discrete = _edited_fmu(tmp_path, me_fmu(), "discrete.fmu", lambda xml: xml.replace(
        'name="arm_extension" valueReference="3" causality="input" variability="continuous"',
        'name="arm_extension" valueReference="3" causality="input" variability="discrete"'))
    with pytest.raises(FmuError, match="arm_extension are not continuous reals"):
        FmuSlave("plant", discrete)
    with pytest.raises(FmuError, match="FMI 2.0 without a model-exchange interface"):
        FmuSlave("plant", ensure_built("CmmPlant"), interface="me")
    # an archive whose description says model exchange around a co-simulation binary:
    # the missing entry point is named, as an FmuError
    fmi2_me = _edited_fmu(tmp_path, ensure_built("CmmPlant"), "fmi2me.fmu", lambda xml: re.sub(
        r"<CoSimulation .*?</CoSimulation>", '<ModelExchange modelIdentifier="CmmPlant"/>', xml, flags=re.S))
    slave = FmuSlave("plant", fmi2_me)
    assert type(slave) is Fmi2ModelExchangeSlave
    with pytest.raises(FmuError, match="cannot load its binary.*undefined symbol: fmi2"):
        slave.setup(0, STEP_NS)
    slave.end()
    with pytest.raises(FmuError, match="me_substep_s must be a positive"):
        FmuSlave("plant", me_fmu(), me_substep_s=0.0)


@pytest.mark.parametrize("fmi_version", [3, 2])
@pytest.mark.parametrize("kind, text, status", [
    ("completed_terminate", r"{p}CompletedIntegratorStep asked to terminate the simulation at "
                            r"t = 0\.002813 s", "terminateSimulation"),
    ("update_terminate", r"{update} asked to terminate the simulation at t = 0\.002813 s",
     "terminateSimulation"),
    ("time_event", r"defines a time event at 1 s: time events are not supported by the "
                   r"model-exchange wrapper", "nextEventTimeDefined"),
    ("no_convergence", r"the event iteration did not converge in 100 {update} calls at "
                       r"t = 0\.002813 s", None),
])
def test_what_an_fmu_asks_for_at_a_step_event_is_refused_by_name(tmp_path, fmi_version, kind,
                                                                 text, status):
    # The plant's 45th completed integrator step (RK4 substeps of 62.5 us: the first
    # substep of the step from 2.75 ms) asks to terminate, or asks for Event Mode, after
    # which its discrete-state update asks to terminate, defines a time event, or never
    # converges (tests/support/flagging_fmu). Each is refused with the function and time.
    from support.flagging_fmu import build_flagging_me_fmu

    fmu = build_flagging_me_fmu(kind, 45, tmp_path, fmi_version)
    prefix = f"fmi{fmi_version}"
    update = "fmi3UpdateDiscreteStates" if fmi_version == 3 else "fmi2NewDiscreteStates"
    with pytest.raises(FmuError, match=text.format(p=prefix, update=update)) as raised:
        run(fmu, 40, torque=lambda t: 0.2)
    assert raised.value.status == status
    assert raised.value.time == pytest.approx(11 * STEP_NS * 1e-9 + DEFAULT_SUBSTEP_S)
    assert raised.value.function == (f"{prefix}CompletedIntegratorStep"
                                     if kind == "completed_terminate" else update)
    # The same shim with a flag that never comes runs through, and is the plant to the
    # last bit: the refusal is the flag's, not the shim's.
    quiet = build_flagging_me_fmu(kind, 10**9, tmp_path / "quiet", fmi_version)
    _, rows = run(quiet, 40, torque=lambda t: 0.2)
    _, plain = run(me_fmu(fmi_version), 40, torque=lambda t: 0.2)
    np.testing.assert_array_equal(rows, plain)
    assert np.abs(rows[:, 0]).max() > 0.0


def test_a_run_whose_model_exchange_plant_asks_to_terminate_keeps_its_log(tmp_path):
    # The 4161st substep is the first of fine step 1040 (0.26 s), inside the move.
    from support.flagging_fmu import build_flagging_me_fmu
    from support.thirdparty import FINE_STEP_S, SMALL, run_cli, write_scenario

    fmu = build_flagging_me_fmu("update_terminate", 4 * 1040 + 1, tmp_path)
    result = run_cli("run", write_scenario(tmp_path, SMALL + f"plant: {{fmu: {fmu}}}\n"),
                     "--out", tmp_path / "out")
    assert result.exit_code == 4, result.output
    assert ("fmi3UpdateDiscreteStates asked to terminate the simulation at t = 0.260063 s"
            in result.output)
    log = read_log(tmp_path / "out" / "none.mcap")
    assert log.complete and log.metadata["cmmvib.status"]["status"] == "failed"
    t, speed = log.signal("plant.motor_speed")
    np.testing.assert_allclose(t, np.arange(1041) * FINE_STEP_S, rtol=0, atol=1e-12)
    assert np.abs(speed).max() > 1.0  # the move had started: the points before were kept


def test_log_metadata_names_the_integrator():
    slave = FmuSlave("plant", me_fmu(), me_substep_s=1.25e-4)
    slave.setup(0, 4 * STEP_NS)
    try:
        slave.start()
        slave.stepper(STEP_NS)
        meta = slave.metadata()
    finally:
        slave.end()
    assert meta["interface"].startswith("model exchange")
    assert meta["integrator"] == {"method": "RK4 (classical, fixed step)", "max_substep_s": 1.25e-4,
                                  "substeps_per_step": 2}


def test_fmi3_array_variables_are_not_exchanged(tmp_path):
    """An FMI 3.0 array variable is left out (the ports move float64 scalars), and an
    output depending on it keeps its scalar dependencies only."""
    def add_array(xml):
        xml = xml.replace("</ModelVariables>", '  <Float64 name="gains" valueReference="300" causality="input" '
                          'variability="continuous" start="1 2 3"><Dimension start="3" /></Float64>\n'
                          "  </ModelVariables>")
        return xml.replace('<Output valueReference="14" dependencies="2 3" />',
                           '<Output valueReference="14" dependencies="2 3 300" />')
    path = _edited_fmu(tmp_path, ensure_built("CmmPlant", fmi_version=3), "array.fmu", add_array)
    slave = FmuSlave("plant", path)
    assert not slave.has_variable("gains")
    assert slave.variable("tip_acceleration").depends_on == ("disturbance_force", "arm_extension")
    _, rows = run(path, 20, {}, lambda t: 0.1)
    assert np.all(np.isfinite(rows))


def test_a_step_from_the_wrong_communication_point_is_refused():
    slave = FmuSlave("plant", me_fmu())
    slave.setup(0, 10 * STEP_NS)
    try:
        slave.start()
        step = slave.stepper(STEP_NS)
        step(0)
        with pytest.raises(FmuError, match=r"a step from t = 0.000000000 s, but the model-exchange slave is at "
                                           r"t = 0.000250000 s"):
            step(0)
    finally:
        slave.end()


class _RecordingLibrary:
    """Forwards to the FMU's shared library and records the FMI function names called."""

    def __init__(self, library, calls):
        self._library, self._calls = library, calls

    def __getattr__(self, name):
        if name.startswith("fmi"):
            self._calls.append(name)
        return getattr(self._library, name)


@pytest.mark.parametrize("fmi_version, interface", [(2, "cs"), (3, "cs"), (3, "me"), (2, "me")])
def test_end_terminates_and_frees_with_the_functions_of_its_own_standard(fmi_version, interface):
    slave = FmuSlave("plant", ensure_built("CmmPlant", fmi_version=fmi_version, interface=interface))
    slave.setup(0, 10_000_000)
    slave.start()
    calls = []
    slave._fmu.dll = _RecordingLibrary(slave._fmu.dll, calls)
    slave.end()
    assert calls == [f"fmi{fmi_version}Terminate", f"fmi{fmi_version}FreeInstance"]
