"""The motion program's outputs and the controller converters, against hand computations."""

import pathlib

import numpy as np
import pytest

from cmmvib.cosim.cases import CaseContext, PassThrough, build_case, case_types, quantize, register_case
from cmmvib.cosim.master import Master, Observer
from cmmvib.cosim.motion import MotionProgram, MotionSlave, Move
from cmmvib.cosim.scenario import load_scenario

MS = 1_000_000
SCENARIOS = pathlib.Path(__file__).resolve().parents[1] / "scenarios"


def _outputs_over_time(slave, times_ns):
    slave.setup(0, times_ns[-1])
    rows = []
    for t in times_ns:
        slave.current_time_ns = t
        slave._outputs_stale = True
        rows.append(slave.get_real(list(range(5))).copy())
    return np.array(rows)


def test_motion_program_steps_the_command_at_the_event_times():
    program = MotionProgram((Move(+1, 2.0, 0.5, 0.25, 1.0), Move(-1, 1.0, 0.25, 0.5, 0.0)),
                            cycles=2, initial_rest_s=0.1)
    slave = MotionSlave(program)
    events = program.events()
    # Hand-computed: rest 0.1, +X 0.1-0.6, dwell to 0.85, -X 0.85-1.1, dwell to 1.6, repeat.
    expected_ms = [100, 600, 850, 1100, 1600, 2100, 2350, 2600]
    assert [e.time_ns // MS for e in events] == expected_ms
    assert program.duration_ns() == 3100 * MS
    assert [e.label for e in events[:4]] == ["start(+X)", "stop(+X)", "start(-X)", "stop(-X)"]
    assert events[0].commanded_speed_m_per_s == pytest.approx(0.1)
    assert events[2].commanded_speed_m_per_s == pytest.approx(-0.05)
    rows = _outputs_over_time(slave, [0, 99 * MS, 100 * MS, 599 * MS, 600 * MS, 850 * MS, 1100 * MS, 1600 * MS])
    np.testing.assert_array_equal(rows[:, 0], [0, 0, 2.0, 2.0, 0, -1.0, 0, 2.0])   # command [V]
    np.testing.assert_array_equal(rows[:, 1], [0, 0, 1, 1, 0, -1, 0, 1])           # direction
    np.testing.assert_array_equal(rows[:, 2], [-1, -1, 0, 0, 0, 1, 1, 2])          # move index
    np.testing.assert_array_equal(rows[:, 3], [0, 0, 1, 1, 2, 3, 4, 5])            # event index
    np.testing.assert_array_equal(rows[:, 4], [1, 1, 1, 1, 1, 0, 0, 1])            # arm extension


def test_quantize_is_a_12_bit_converter():
    lsb = 20.0 / 4096
    rng = np.random.default_rng(0)
    for value in rng.uniform(-9.9, 9.9, 200):
        q = quantize(value, 12, 10.0)
        assert abs(q - value) <= lsb / 2 + 1e-12
        assert q / lsb == pytest.approx(round(q / lsb), abs=1e-9)
    assert quantize(25.0, 12, 10.0) == pytest.approx(10.0 - lsb)
    assert quantize(-25.0, 12, 10.0) == -10.0
    # an infinite input saturates like a large one; NaN stays NaN (the controller skips it)
    assert quantize(float("inf"), 12, 10.0) == quantize(1e300, 12, 10.0) == pytest.approx(10.0 - lsb)
    assert quantize(float("-inf"), 12, 10.0) == -10.0
    assert np.isnan(quantize(float("nan"), 12, 10.0))


def test_case_none_passes_the_reference_through_the_converters():
    context = CaseContext()
    controller = build_case("none", "controller", {}, context)
    assert isinstance(controller, PassThrough) and "none" in case_types()
    controller.setup(0, 10 * MS)
    ref, accel, out, meas = controller.index("reference_command", "accelerometer", "velocity_command",
                                             "measurement")
    controller.set_real([ref, accel], [2.0, 0.0123])
    assert controller.get_real([out])[0] == 2.0
    assert controller.get_real([meas])[0] == pytest.approx(quantize(0.0123, 12, 10.0))
    controller.set_real([ref], [12.0])
    assert controller.get_real([out])[0] == 10.0  # D/A clip
    with pytest.raises(ValueError, match="takes no parameters"):
        build_case("none", "controller", {"gain": 1}, context)


def test_registering_a_case_is_one_call_and_it_sees_the_reference_without_delay():
    class Doubling(PassThrough):
        def command(self, sample):
            return 2.0 * sample.reference_v

    register_case("test_doubling", lambda name, parameters, context: Doubling(name, context))
    master = Master()
    program = MotionProgram((Move(+1, 1.0, 0.01, 0.005),), initial_rest_s=0.005)
    master.add_slave(MotionSlave(program), 2_500_000)
    master.add_slave(build_case("test_doubling", "controller", {}, CaseContext()), 2_500_000)
    master.connect("motion.reference_command", "controller.reference_command")
    seen = {}

    class Probe(Observer):
        def observe(self, slave_number, time_ns, values):
            if slave_number == 1:
                names = master.frame_names(1)
                seen[time_ns] = values[names.index("velocity_command")]

    master.add_observer(Probe())
    master.run(0, 20 * MS)
    # Reference 1 V from 5 ms to 15 ms: the command doubles it at the same sample.
    assert seen == {0: 0.0, 2_500_000: 0.0, 5 * MS: 2.0, 7_500_000: 2.0, 10 * MS: 2.0,
                    12_500_000: 2.0, 15 * MS: 0.0, 17_500_000: 0.0}


@pytest.mark.parametrize("name", ["paper_table2", "paper_table2_cycles", "retracted_arm"])
def test_shipped_scenarios_load(name):
    scenario = load_scenario(SCENARIOS / f"{name}.yaml")
    moves = scenario.motion.moves
    assert [m.direction for m in moves] == [1, -1]
    assert all(m.command_v == 2.0 and m.duration_s == 3.0 and m.dwell_s == 4.0 for m in moves)
    assert scenario.motion.initial_rest_s == 1.0
    assert scenario.motion.cycles == {"paper_table2": 3, "paper_table2_cycles": 4}.get(name, 1)
    assert all(m.arm_extension == (0.0 if name == "retracted_arm" else 1.0) for m in moves)


@pytest.mark.parametrize("overrides, wired", [([], True), (["plant.mapping.arm_extension=null"], False)])
def test_the_controller_knows_the_arm_extension_only_when_the_plant_follows_it(overrides, wired):
    # The runner gives the controller the motion program's arm extension where the plant
    # has that role; a plant without it has no arm position for the controller to know.
    from cmmvib.cosim.runner import build_master
    from cmmvib.cosim.scenario import CaseSpec
    from cmmvib.scenarios import builtin_scenario

    scenario = load_scenario(builtin_scenario("paper_table2.yaml"), overrides=overrides)
    master = build_master(scenario, CaseSpec("adaptive", "adaptive", {"preset": "tuned"}))
    targets = {(c.target_slave, c.target_variable) for c in master.connections
               if (c.source_slave, c.source_variable) == ("motion", "arm_extension")}
    assert (("controller", "arm_extension") in targets) == wired
    assert (("plant", "arm_extension") in targets) == wired
