"""The master against mock slaves whose outputs are known functions of their inputs."""

import numpy as np
import pytest

from cmmvib.cosim.errors import ScenarioError, SlaveError
from cmmvib.cosim.master import Event, Master, Observer
from cmmvib.cosim.slave import PythonSlave, Variable

MS = 1_000_000


class Clock(PythonSlave):
    """Source: output ``time_s`` is the communication point in seconds; counts its steps."""

    def __init__(self, name="clock"):
        super().__init__(name, [Variable("time_s", "output", unit="s")])
        self.steps = []

    def calculate_outputs(self, current_time_ns):
        self.values[0] = current_time_ns * 1e-9

    def step(self, current_time_ns, step_ns):
        self.steps.append((current_time_ns, step_ns))


class Gain(PythonSlave):
    """Direct feedthrough: ``y = gain * (r - u)``."""

    def __init__(self, name="gain", gain=1.0):
        super().__init__(name, [
            Variable("r", "input"), Variable("u", "input"),
            Variable("y", "output", depends_on=("r", "u")),
            Variable("gain", "parameter", start=gain),
        ])
        self.seen = []

    def calculate_outputs(self, current_time_ns):
        r, u, _, gain = self.values
        self.values[2] = gain * (r - u)

    def step(self, current_time_ns, step_ns):
        self.seen.append((current_time_ns, self.values[0], self.values[1]))


class Integrator(PythonSlave):
    """No feedthrough: ``x(t + h) = x(t) + h * u(t)``, output ``x``."""

    def __init__(self, name="integrator"):
        super().__init__(name, [Variable("u", "input"), Variable("x", "output")])

    def step(self, current_time_ns, step_ns):
        self.values[1] += step_ns * 1e-9 * self.values[0]


class Recorder(Observer):
    def __init__(self):
        self.rows = []
        self.finished = None

    def start(self, master):
        self.master = master

    def observe(self, slave_number, time_ns, values):
        width = len(self.master.input_names(slave_number))
        self.rows.append((self.master.slaves[slave_number].name, time_ns,
                          values[:width].copy(), values[width:].copy()))

    def finish(self, error=None):
        self.finished = ("error", error) if error is not None else ("ok", None)

    def of(self, name):
        return [(t, i, o) for n, t, i, o in self.rows if n == name]


def test_gauss_seidel_loop_matches_the_analytic_recurrence():
    # x' = k (r - x) closed through a feedthrough gain: Gauss-Seidel gives exactly
    # x_n = r (1 - (1 - h k)^n); a strict Jacobi exchange would lag one step.
    h_ns, k, r = 250_000, 40.0, 2.0
    master = Master()
    master.add_slave(Gain(gain=k), h_ns)
    master.add_slave(Integrator(), h_ns)
    master.connect("gain.y", "integrator.u")
    master.connect("integrator.x", "gain.u")
    master.add_event(Event(0, "gain", "r", "override", r))
    recorder = Recorder()
    master.add_observer(recorder)
    steps = master.run(0, 100 * h_ns)
    assert steps == 100
    assert [master.slaves[n].name for n in master.order()] == ["integrator", "gain"]
    x = np.array([o[0] for _, _, o in recorder.of("integrator")])
    n = np.arange(100)
    np.testing.assert_allclose(x, r * (1 - (1 - h_ns * 1e-9 * k) ** n), rtol=1e-12, atol=1e-15)
    # The gain saw the integrator output of the same point, not of the previous one.
    for (t, inputs, _), xi in zip(recorder.of("gain"), x):
        assert inputs[1] == xi
    assert recorder.finished == ("ok", None)


def test_decimation_and_zero_order_hold():
    master = Master()
    clock = master.add_slave(Clock(), 1 * MS)
    gain = master.add_slave(Gain(gain=1.0), MS // 4)
    master.connect("clock.time_s", "gain.r")
    recorder = Recorder()
    master.add_observer(recorder)
    master.run(0, 5 * MS)
    assert clock.steps == [(t * MS, MS) for t in range(5)]
    assert [t for t, _, _ in gain.seen] == [t * MS // 4 for t in range(20)]
    # Between clock steps the gain holds the last clock output (zero-order hold).
    for t, r, _ in gain.seen:
        assert r == pytest.approx((t // MS) * 1e-3, abs=1e-15)
    assert master.base_step_ns == MS // 4


def test_event_takes_effect_at_first_step_at_or_after_its_time():
    master = Master()
    master.add_slave(Gain("slow"), 1 * MS)
    master.add_slave(Gain("fast"), MS // 4)
    t_event = 1_100_000  # between steps of both slaves
    for name in ("slow", "fast"):
        master.add_event(Event(t_event, name, "r", "override", 3.0))
    master.add_event(Event(2 * MS, "fast", "r", "bias", 0.5))       # exactly on a step
    master.add_event(Event(3 * MS, "fast", "r", "reset"))
    master.add_event(Event(2 * MS, "slow", "gain", "override", 10.0))  # a parameter
    master.add_event(Event(4 * MS, "slow", "gain", "reset"))
    recorder = Recorder()
    master.add_observer(recorder)
    master.run(0, 5 * MS)
    slow_r = {t: i[0] for t, i, _ in recorder.of("slow")}
    fast_r = {t: i[0] for t, i, _ in recorder.of("fast")}
    assert slow_r == {0: 0.0, MS: 0.0, 2 * MS: 3.0, 3 * MS: 3.0, 4 * MS: 3.0}
    assert fast_r[1_000_000] == 0.0 and fast_r[1_250_000] == 3.0
    assert fast_r[1_750_000] == 3.0 and fast_r[2_000_000] == 3.5 and fast_r[2_750_000] == 3.5
    assert fast_r[3_000_000] == 0.0 and fast_r[4_750_000] == 0.0
    slow_y = {t: o[0] for t, _, o in recorder.of("slow")}
    assert slow_y[MS] == 0.0 and slow_y[2 * MS] == 30.0 and slow_y[3 * MS] == 30.0
    assert slow_y[4 * MS] == 3.0  # gain back to its original 1.0


class Failing(Integrator):
    def __init__(self, name, fail_at_ns):
        super().__init__(name)
        self.fail_at_ns = fail_at_ns
        self.ended = False

    def step(self, current_time_ns, step_ns):
        if current_time_ns >= self.fail_at_ns:
            raise RuntimeError(f"{self.name} exploded")
        super().step(current_time_ns, step_ns)

    def end(self):
        self.ended = True


def test_failures_of_a_step_are_collected_into_one_error():
    master = Master()
    a = master.add_slave(Failing("a", 2 * MS), MS)
    b = master.add_slave(Failing("b", 2 * MS), MS)
    c = master.add_slave(Failing("c", 10 * MS), MS)
    recorder = Recorder()
    master.add_observer(recorder)
    with pytest.raises(SlaveError) as info:
        master.run(0, 5 * MS)
    error = info.value
    assert "a exploded" in str(error) and "b exploded" in str(error)
    assert "t = 0.002000 s" in str(error)
    assert error.time == pytest.approx(0.002) and len(error.causes) == 2
    assert master.broken == {0, 1}
    assert a.ended and b.ended and c.ended
    assert recorder.finished[0] == "error" and recorder.finished[1] is error
    assert max(t for _, t, _, _ in recorder.rows) == 2 * MS


class FailingToStart(Failing):
    """Raises ``error`` in its ``setup`` or ``start`` (``method``)."""

    def __init__(self, name, method, error):
        super().__init__(name, 10 * MS)
        self.method, self.error = method, error

    def setup(self, start_time_ns, stop_time_ns):
        super().setup(start_time_ns, stop_time_ns)
        if self.method == "setup":
            raise self.error

    def start(self):
        super().start()
        if self.method == "start":
            raise self.error


@pytest.mark.parametrize("method", ["setup", "start"])
@pytest.mark.parametrize("error", [ValueError("no table"), FileNotFoundError(2, "No such file", "gains.csv")])
def test_a_python_slave_failing_in_setup_or_start_is_a_slave_error_naming_it(method, error):
    """A Python slave's setup() or start() that raised ended master.run with the bare error
    (cmmvib run: a traceback, or for an OSError with a file name 'cannot write' that file, as
    if the output were at fault); it is the slave's failure, as in a step."""
    master = Master()
    a = master.add_slave(Failing("a", 10 * MS), MS)
    b = master.add_slave(FailingToStart("b", method, error), MS)
    recorder = Recorder()
    master.add_observer(recorder)
    with pytest.raises(SlaveError) as info:
        master.run(0, 5 * MS)
    assert str(info.value) == f"slave(s) b failed at t = 0.000000 s: b: {error}"
    assert info.value.slave == "b" and info.value.causes == [error] and info.value.__cause__ is error
    assert a.ended and b.ended and recorder.finished is None  # (no observer started, none finished)


class Asserting(Integrator):
    def step(self, current_time_ns, step_ns):
        if current_time_ns >= 2 * MS:
            raise AssertionError  # as a bare assert does (pytest would rewrite one here)
        super().step(current_time_ns, step_ns)


def test_a_slave_error_without_a_message_is_named_by_its_type():
    # "slave(s) b failed at t = 0.002000 s: b: " said nothing of what happened
    master = Master()
    master.add_slave(Asserting("b"), MS)
    with pytest.raises(SlaveError) as info:
        master.run(0, 5 * MS)
    assert str(info.value) == "slave(s) b failed at t = 0.002000 s: b: AssertionError"


class Diverging(PythonSlave):
    """Outputs ``y`` (and ``z``, not consecutive with it) become non-finite from a given time;
    the local ``note`` is nan throughout ("not computed"), which is allowed."""

    def __init__(self, name, from_ns, value, contiguous=True):
        variables = [Variable("y", "output"), Variable("note", "local", start=float("nan")),
                     Variable("z", "output")]
        super().__init__(name, variables if not contiguous else [variables[0], variables[2], variables[1]])
        self.from_ns, self.value = from_ns, value
        self.y, self.z = self.index("y", "z")

    def calculate_outputs(self, current_time_ns):
        self.values[self.y] = self.value if current_time_ns >= self.from_ns else 1.0
        self.values[self.z] = 2.0


@pytest.mark.parametrize("value", [float("nan"), float("-inf")])
@pytest.mark.parametrize("contiguous", [True, False])
def test_a_python_slaves_non_finite_output_is_named(value, contiguous):
    master = Master()
    master.add_slave(Diverging("source", 3 * MS, value, contiguous), MS)
    master.add_slave(Integrator(), MS)
    master.connect("source.y", "integrator.u")
    recorder = Recorder()
    master.add_observer(recorder)
    with pytest.raises(SlaveError) as info:
        master.run(0, 6 * MS)
    message = str(info.value)
    assert "slave 'source' (Diverging) output a non-finite value for y at t = 0.003000 s" in message
    assert "note" not in message.split("output", 1)[1] and ", z" not in message
    assert info.value.slave == "source" and info.value.time == pytest.approx(0.003)
    # what came before is kept, the bad value is not passed on
    rows = recorder.of("integrator")
    assert rows[-1][0] == 2 * MS and rows[-1][2][0] == pytest.approx(2e-3)
    assert np.isfinite([o[0] for _, _, o in rows]).all()
    assert recorder.finished[0] == "error"


def test_a_python_slaves_nan_local_is_not_an_error():
    master = Master()
    master.add_slave(Diverging("source", 10 * MS, float("nan")), MS)
    recorder = Recorder()
    master.add_observer(recorder)
    master.run(0, 5 * MS)
    assert recorder.finished == ("ok", None)
    assert all(np.isnan(o[-1]) for _, _, o in recorder.of("source"))


def test_algebraic_loop_and_bad_timing_are_scenario_errors():
    master = Master()
    master.add_slave(Gain("g1"), MS)
    master.add_slave(Gain("g2"), MS)
    master.connect("g1.y", "g2.u")
    master.connect("g2.y", "g1.u")
    with pytest.raises(ScenarioError) as info:
        master.run(0, 2 * MS)
    # the loop's connections and variables, and the declared feedthrough that closes it
    assert str(info.value) == (
        "the connections form an algebraic loop (direct feedthrough in a cycle) between slaves g1, g2: "
        "g1.y -> g2.u, on which g2.y depends directly; g2.y -> g1.u, on which g1.y depends directly; "
        "break it with a slave whose outputs do not depend directly on its inputs")
    other = Master()
    other.add_slave(Clock(), 2 * MS)
    with pytest.raises(ScenarioError, match="not a multiple"):
        other.run(0, 3 * MS)


def test_connection_errors_name_the_variable():
    master = Master()
    master.add_slave(Gain("g"), MS)
    master.add_slave(Integrator("i"), MS)
    with pytest.raises(KeyError, match="no variable 'nope'"):
        master.connect("g.nope", "i.u")
    with pytest.raises(ValueError, match="not an output"):
        master.connect("g.r", "i.u")
    master.connect("g.y", "i.u")
    with pytest.raises(ValueError, match="connected twice"):
        master.connect("g.y", "i.u")


def test_a_ctrl_c_while_one_slave_ends_still_ends_the_others():
    # Ctrl-C arriving in one slave's end() (an isolated FMU waiting for its child to
    # terminate): before, it left the master's loop of end() calls, so the slaves after it
    # were never ended (FMUs left instantiated, isolated children left running).
    ended = []

    class Ending(Clock):
        def __init__(self, name, interrupt=False):
            super().__init__(name)
            self.interrupt = interrupt

        def end(self):
            ended.append(self.name)
            if self.interrupt:
                raise KeyboardInterrupt

    master = Master()
    master.add_slave(Ending("first", interrupt=True), MS)
    master.add_slave(Ending("second"), MS)
    with pytest.raises(KeyboardInterrupt):
        master.run(0, 3 * MS)
    assert ended == ["first", "second"]
    assert master.slave("first").steps and master.slave("second").steps  # the run itself ran
