"""The master's native loop (cosim/native_loop.c) against its Python loop.

The C loop must make the same FMU calls with the same arguments in the same order as the
Python loop, so every test runs a master twice, ``native`` on and off, and asserts the
two runs equal to the last bit: what every observer saw (values, the order of the
slaves' blocks), the MCAP file, the progress reports, the errors. Each test also counts
the points the C loop really ran, so that a silent fallback to Python cannot pass for
agreement.
"""

import math

import numpy as np
import pytest

from cmmvib.cosim import native
from cmmvib.cosim.errors import SlaveError
from cmmvib.cosim.fmu_slave import FmuSlave
from cmmvib.cosim.logreader import read_log
from cmmvib.cosim.master import Event, Master, Observer
from cmmvib.cosim.mcaplog import McapLogger
from cmmvib.cosim.slave import PythonSlave, Variable
from cmmvib.fmus.build import ensure_built

from support.broken_fmus import build_broken_fmu

H = 250_000  # the fine step [ns]
MS = 1_000_000


class Command(PythonSlave):
    """A velocity command stepped every ten fine steps: a ramp to 2 V, then a hold."""

    def __init__(self):
        super().__init__("command", [Variable("velocity_command", "output", unit="V"),
                                     Variable("speed_seen", "input", unit="rad/s")])
        self.samples = 0

    def step(self, current_time_ns, step_ns):
        self.samples += 1
        self.values[0] = min(2.0, 0.05 * self.samples)


class Journal(Observer):
    """Every frame the master records, through a sink of ``capacity`` rows per slave: the
    blocks in the order they fill, as (slave number, bytes of the rows)."""

    def __init__(self, capacity=7):
        self.capacity = capacity
        self.blocks = []

    def start(self, master):
        self.rows = [np.zeros((self.capacity, len(master.frame_names(k))))
                     for k in range(len(master.slaves))]
        self.counts = [np.zeros(1, dtype=np.int64) for _ in master.slaves]

    def _empty(self, number):
        count = int(self.counts[number][0])
        if count:
            self.blocks.append((number, self.rows[number][:count].tobytes()))
            self.counts[number][0] = 0

    def bind(self, slave_number, values):
        rows, counter = self.rows[slave_number], self.counts[slave_number]

        def record(time_ns):
            rows[counter[0]] = values
            counter[0] += 1
            if counter[0] == len(rows):
                self._empty(slave_number)

        return record

    def sink(self, slave_number, values):
        return native.RowSink(self.rows[slave_number], self.counts[slave_number],
                              lambda: self._empty(slave_number))

    def finish(self, error=None):
        for number in range(len(self.rows)):
            self._empty(number)


class PointJournal(Observer):
    """Every call the master makes, as it makes it: no sink, so the master stays in Python."""

    def __init__(self):
        self.calls = []

    def observe(self, slave_number, time_ns, values):
        self.calls.append((slave_number, time_ns, values.tobytes()))


class _Calls(list):
    def __init__(self):
        super().__init__()
        self.failed = []


@pytest.fixture
def counted(monkeypatch):
    """The (first point, points done) of every call of the C loop; ``calls.failed``: the
    points at which a call stopped at a failing FMU call."""
    calls = _Calls()
    run = native.NativeLoop.run

    def counting(self, first_step, steps):
        done, failure = run(self, first_step, steps)
        calls.append((first_step, done))
        if failure is not None:
            calls.failed.append(first_step + done)
        return done, failure

    monkeypatch.setattr(native.NativeLoop, "run", counting)
    return calls


def _master(plant_fmu, use_native, observers, events=(), steps=(10 * H, H, H)):
    master = Master()
    master.native = use_native
    master.add_slave(Command(), steps[0])
    master.add_slave(FmuSlave("servo", ensure_built("ServoLoop")), steps[1])
    master.add_slave(FmuSlave("plant", plant_fmu), steps[2])
    master.connect("command.velocity_command", "servo.velocity_command")
    master.connect("plant.motor_speed", "servo.motor_speed")
    master.connect("servo.motor_torque", "plant.motor_torque")
    master.connect("plant.motor_speed", "command.speed_seen")
    for event in events:
        master.add_event(event)
    for observer in observers:
        master.add_observer(observer)
    return master


EVENTS = (
    Event(40 * MS, "plant", "disturbance_force", "override", 5.0),
    Event(60 * MS, "plant", "disturbance_force", "bias", 1.0),
    Event(75 * MS, "plant", "disturbance_force", "reset"),
    Event(90 * MS + 1, "plant", "arm_extension", "override", 0.5),  # between two points
    Event(95 * MS, "plant", "arm_extension", "reset"),
)


def _run_both(tmp_path, counted, plant_fmu, stop_ns, events=(), steps=(10 * H, H, H),
              capacity=7, block_steps=64):
    runs = {}
    for use_native in (True, False):
        journal = Journal(capacity)
        log = tmp_path / f"native_{use_native}.mcap"
        master = _master(plant_fmu, use_native,
                         [journal, McapLogger(log, {"test": "native"}, block_steps)], events, steps)
        reports = []
        error = None
        try:
            master.run(0, stop_ns, progress=reports.append)
        except SlaveError as exc:
            error = exc
        times = [slave._time_ns for slave in master.slaves[1:]]
        runs[use_native] = (journal.blocks, log.read_bytes(), reports, error, master.time_ns, times)
        if use_native:
            native_calls = list(counted)
        else:
            assert len(counted) == len(native_calls), "the Python loop called the C loop"
    return runs, native_calls


def test_the_native_loop_runs_the_same_points_as_the_python_loop(tmp_path, counted):
    stop_ns = 120 * MS
    runs, calls = _run_both(tmp_path, counted, ensure_built("CmmPlant"), stop_ns, EVENTS)
    native_run, python_run = runs[True], runs[False]
    assert native_run[0] == python_run[0]  # every frame, blocks in order, to the last bit
    assert len(native_run[0]) > 100
    assert native_run[1] == python_run[1]  # the MCAP file, byte for byte
    assert native_run[5] == python_run[5] == [stop_ns, stop_ns]  # the FMUs' own clocks
    total = stop_ns // H
    every = total // 100
    assert native_run[2] == python_run[2]  # progress reports: at every fourth point, then 1
    assert native_run[2] == [n / total for n in range(0, total, every)] + [1.0]
    assert native_run[3] is None and python_run[3] is None
    assert native_run[4] == python_run[4] == stop_ns
    # The plant moved: the comparison is not one of zeros.
    log = read_log(tmp_path / "native_True.mcap")
    assert np.abs(log.signal("plant.motor_speed")[1]).max() > 1.0
    # The C loop ran every point at which no Python slave is due and no input is
    # manipulated (the disturbance from 40 to 75 ms, the arm from 90.25 to 95 ms, the
    # reset points included: their writes clear the manipulation in Python).
    ran = {n for first, done in calls for n in range(first, first + done)}
    manipulated = set(range(40 * MS // H, 75 * MS // H + 1)) | set(range(90 * MS // H + 1, 95 * MS // H + 1))
    expected = {n for n in range(total) if n % 10 and n not in manipulated}
    assert ran == expected


@pytest.mark.parametrize("steps, capacity, block_steps", [
    ((10 * H, H, 2 * H), 1, 1),  # full blocks of the servo and the plant at the same point
    ((10 * H, H, 3 * H), 2, 2),
    ((5 * H, 2 * H, 2 * H), 3, 5),
])
def test_slaves_of_different_steps_fill_their_blocks_in_the_python_loop_s_order(
        tmp_path, counted, steps, capacity, block_steps):
    runs, calls = _run_both(tmp_path, counted, ensure_built("CmmPlant"), 30 * MS, EVENTS[:1],
                            steps, capacity, block_steps)
    assert runs[True][:5] == runs[False][:5]
    assert sum(done for _, done in calls) > 0


def test_an_observer_without_a_sink_keeps_the_master_in_python(tmp_path, counted):
    runs = {}
    for use_native in (True, False):
        journal = PointJournal()
        master = _master(ensure_built("CmmPlant"), use_native,
                         [journal, McapLogger(tmp_path / f"{use_native}.mcap", {}, 64)])
        master.run(0, 20 * MS)
        runs[use_native] = journal.calls, master.time_ns
    assert counted == []  # it sees every point as it is made, so none is the C loop's
    assert runs[True] == runs[False] and len(runs[True][0]) == 2 * 80 + 8


def test_a_subclass_s_own_step_or_port_is_not_bypassed(tmp_path, counted):
    from cmmvib.cosim.fmu_slave import _FmuPort

    steps = []

    class CountingFmu(FmuSlave):
        def stepper(self, step_ns):
            step = super().stepper(step_ns)

            def counting(time_ns):
                steps.append(time_ns)
                step(time_ns)

            return counting

    class Port(_FmuPort):
        def read(self, time_ns=None):
            return super().read(time_ns)

    class PortedFmu(FmuSlave):
        def real_port(self, indices, values=None):
            return Port(self, indices, values)

    for kind in (CountingFmu, PortedFmu):
        master = _master(ensure_built("CmmPlant"), True, [])
        plant = kind("plant", ensure_built("CmmPlant"))
        master.slaves[2], master._by_name["plant"] = plant, 2
        master.run(0, 10 * MS)
        assert counted == []
    assert len(steps) == 40  # every step of the subclass was its own


def test_a_sink_that_does_not_fit_its_frame_is_refused(tmp_path):
    class Narrow(Journal):
        def sink(self, slave_number, values):
            return native.RowSink(np.zeros((4, len(values) - 1)), self.counts[slave_number],
                                  lambda: None)

    master = _master(ensure_built("CmmPlant"), True, [Narrow()])
    with pytest.raises(ValueError, match="sink for slave 'command' must be a C-contiguous float64 "
                                         r"array of \(capacity, 2\), got \(4, 1\)"):
        master.run(0, 10 * MS)


def test_without_a_compiler_the_master_runs_in_python(tmp_path, counted, monkeypatch):
    monkeypatch.setattr(native, "run_function", lambda: None)
    runs, calls = _run_both(tmp_path, counted, ensure_built("CmmPlant"), 20 * MS)
    assert calls == []
    assert runs[True] == runs[False]


@pytest.mark.parametrize("plant", ["fmi3", "fmi3_me", "fmi2_me"])
def test_fmi3_and_model_exchange_plants(tmp_path, counted, plant):
    fmu = {"fmi3": lambda: ensure_built("CmmPlant", fmi_version=3),
           "fmi3_me": lambda: ensure_built("CmmPlant", fmi_version=3, interface="me"),
           "fmi2_me": lambda: ensure_built("CmmPlant", interface="me")}[plant]()
    runs, calls = _run_both(tmp_path, counted, fmu, 30 * MS, EVENTS[:1])
    assert runs[True] == runs[False]
    ran = sum(done for _, done in calls)
    if plant == "fmi3":  # the servo (FMI 2.0) and the plant (FMI 3.0) run in C together
        assert ran == sum(1 for n in range(30 * MS // H) if n % 10)
    else:  # a model-exchange plant integrates in Python: no point is the C loop's
        assert ran == 0


def test_an_fmi3_step_that_asks_to_terminate_fails_as_in_python(tmp_path):
    from cmmvib.cosim.errors import FmuError

    slave = FmuSlave("plant", ensure_built("CmmPlant", fmi_version=3))
    slave.setup(0, 10 * MS)
    slave.start()
    try:
        step = slave.native_stepper(H)
        assert step.fmi == 3
        flags = slave._native_flags
        flags.terminate_simulation = True
        with pytest.raises(FmuError, match="asked to terminate the simulation .* at t = 0.001000 s"):
            step.fail(MS, native.FLAGGED)
        flags.terminate_simulation, flags.early_return = False, True
        flags.last_successful_time = 0.0011
        with pytest.raises(FmuError, match="returned early at 0.001100000 s"):
            step.fail(MS, native.FLAGGED)
        with pytest.raises(FmuError, match="fmi3DoStep returned fmi3Error at t = 0.001000 s"):
            step.fail(MS, 3)
    finally:
        slave.end()


@pytest.fixture(scope="module")
def broken(tmp_path_factory):
    out = tmp_path_factory.mktemp("broken_fmus_native")
    return {kind: build_broken_fmu(kind, out) for kind in ("error_status", "nan")}


def _run_failing_both(tmp_path, plant_fmu, parameters=None):
    """Run the command, servo and `plant_fmu` into the plant's failure with either loop:
    {native: (message, time, blocks, clocks, broken, MCAP bytes)} and the blocks' plant rows."""
    runs = {}
    for use_native in (True, False):
        journal = Journal()
        log = tmp_path / f"failed_{use_native}.mcap"
        master = Master()
        master.native = use_native
        master.add_slave(Command(), 10 * H)
        master.add_slave(FmuSlave("servo", ensure_built("ServoLoop")), H)
        master.add_slave(FmuSlave("plant", plant_fmu, parameters), H)
        master.connect("command.velocity_command", "servo.velocity_command")
        master.connect("plant.motor_speed", "servo.motor_speed")
        master.connect("servo.motor_torque", "plant.motor_torque")
        master.add_observer(journal)
        master.add_observer(McapLogger(log, {"test": "failure"}, 16))
        with pytest.raises(SlaveError) as raised:
            master.run(0, 100 * MS)
        runs[use_native] = (str(raised.value), raised.value.time, journal.blocks, master.time_ns,
                            [slave._time_ns for slave in master.slaves[1:]], master.broken,
                            log.read_bytes())
        assert read_log(log).metadata["cmmvib.status"]["status"] == "failed"
    width = len(master.frame_names(2))
    rows = sum(len(data) for number, data in runs[True][2] if number == 2) // (8 * width)
    return runs, rows


@pytest.mark.parametrize("kind", ["error_status", "nan"])
@pytest.mark.parametrize("fail_at", [45, 50, 51])
def test_a_failure_in_the_native_loop_is_the_python_loop_s_failure(tmp_path, counted, broken, kind,
                                                                   fail_at):
    # The plant's fail_at-th fmi2DoStep (at point fail_at - 1) returns fmi2Error, or its
    # output is NaN from then on (read at point fail_at): points 44 and 45 are the C
    # loop's, 49 and 50 are the Python loop's (the command slave is due), 51 the C loop's.
    runs, rows = _run_failing_both(tmp_path, broken[kind], {"fail_at_step": fail_at})
    assert runs[True] == runs[False]
    message, time_s, *_ = runs[True]
    assert "plant" in message and ("fmi2DoStep" in message if kind == "error_status" else "non-finite" in message)
    assert rows in (fail_at, fail_at + 1)  # the points before the failure were all recorded
    assert math.isfinite(time_s) and time_s > 0.0
    assert sum(done for _, done in counted) > 0  # the C loop ran the points before it


@pytest.mark.parametrize("kind, text", [
    ("terminate", "asked to terminate the simulation (terminateSimulation)"),
    ("early_return", "returned early at"),
])
@pytest.mark.parametrize("at_step", [45, 50, 51])
def test_an_fmi3_step_flag_in_the_native_loop_is_the_python_loop_s_failure(
        tmp_path, counted, kind, text, at_step):
    # The FMI 3.0 plant's at_step-th fmi3DoStep (at point at_step - 1) returns fmi3OK with
    # terminateSimulation or earlyReturn set: the C loop must stop at that call and fail
    # as the Python loop does (points 44 and 49 are the C loop's, 50 the Python loop's).
    from support.flagging_fmu import build_flagging_fmu

    fmu = build_flagging_fmu(kind, at_step, tmp_path)
    runs, rows = _run_failing_both(tmp_path, fmu)
    assert runs[True] == runs[False]
    message, time_s, *_ = runs[True]
    assert "fmi3DoStep " + text in message
    step_s = (at_step - 1) * H * 1e-9
    assert f"t = {step_s:.6f} s" in message and time_s == pytest.approx(step_s)
    assert rows == at_step  # the initial frame and every step before the flagged one, not it
    ran = {n for first, done in counted for n in range(first, first + done)}
    assert at_step - 2 in ran  # the C loop ran the point before the flagged step
    # ... and the flagged step itself, unless the Python loop was due (the C loop stopped at it)
    assert counted.failed == ([] if (at_step - 1) % 10 == 0 else [at_step - 1])
