"""The adaptive controller on the FMU plant: the paper's Table 2 figures, honestly measured.

Three cycles of ``scenarios/paper_table2_cycles.yaml``; every figure from the last cycle,
against the uncontrolled run and the ZV shaper of the same scenario. The J(s) values are
recomputed here from the logged measurement (numpy), not taken from the runner's metrics.
"""

import numpy as np
import pytest
import yaml

from cmmvib.cosim.logreader import read_log
from cmmvib.cosim.metrics import EVENT_LABELS
from cmmvib.cosim.runner import run_case
from cmmvib.cosim.scenario import CaseSpec, load_scenario
from cmmvib.scenarios import builtin_scenario

PAPER_IMPROVEMENT = dict(zip(EVENT_LABELS, (81.0, 79.6, 73.5, 76.1)))  # Table 2 [%]

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    scenario = load_scenario(builtin_scenario("paper_table2_cycles.yaml"), overrides=["motion.cycles=3"])
    out = tmp_path_factory.mktemp("table2")
    cases = {"none": CaseSpec("none", "none", {}),
             "zv": CaseSpec("zv", "zv", {"frequency_hz": 15.0, "damping_ratio": 0.015}),
             "tuned": CaseSpec("tuned", "adaptive", {"preset": "tuned"})}
    return {name: run_case(scenario, case, out_dir=out) for name, case in cases.items()}


def _last(metrics, label):
    return [e for e in metrics.events if e.label == label][-1]


def _centred_measurement(result):
    """(t, y): the logged measurement minus its mean over the initial rest (1 s)."""
    t, y = read_log(result.log_path).signal("controller.measurement")
    return t, y - np.mean(y[t < 1.0 - 1e-9])


def _j_from_log(result, event):
    t, y = _centred_measurement(result)
    k0 = int(np.searchsorted(t, event.time_s - 1e-9))
    return float(np.sum(y[k0:k0 + 256] ** 2))


def test_tuned_adaptive_beats_the_papers_improvement_in_every_column(runs):
    for label in EVENT_LABELS:
        none_j = _j_from_log(runs["none"], _last(runs["none"].metrics, label))
        tuned_j = _j_from_log(runs["tuned"], _last(runs["tuned"].metrics, label))
        assert tuned_j == pytest.approx(_last(runs["tuned"].metrics, label).j, rel=1e-9)
        improvement = 100 * (1 - tuned_j / none_j)
        assert improvement >= PAPER_IMPROVEMENT[label], label


def test_settling_time_is_80_percent_shorter(runs):
    for label in EVENT_LABELS:
        before = _last(runs["none"].metrics, label).settling_time_s
        after = _last(runs["tuned"].metrics, label).settling_time_s
        assert after is not None and after <= 0.2 * before, label


def test_travel_and_time_to_speed_are_preserved(runs):
    none_moves = runs["none"].metrics.moves
    for controlled, free in zip(runs["tuned"].metrics.moves, none_moves):
        assert abs(controlled.travel_m - free.travel_m) <= 0.01 * abs(free.travel_m)
    for label in ("start(+X)", "start(-X)"):
        zv_rise = _last(runs["zv"].metrics, label).rise_time_s
        rise = _last(runs["tuned"].metrics, label).rise_time_s
        assert rise is not None and rise <= zv_rise, label


def test_the_command_is_finite_and_within_the_converter_range(runs):
    log = read_log(runs["tuned"].log_path)
    _, command = log.signal("controller.velocity_command")
    assert np.all(np.isfinite(command)) and np.max(np.abs(command)) <= 10.0
    _, code = log.signal("controller.fallback_code")
    assert np.mean(code == 0) > 0.05  # the controller does control


def test_at_extension_0_the_rest_does_not_creep(tmp_path):
    # Retracted, the models scheduled at rest once made the carriage creep after the
    # stops (1.9 % of a move lost when a rest followed every turn of the carriage): the
    # rules must hold in every cycle, not only the last.
    moves = [f"motion.moves.{i}.arm_extension=0.0" for i in range(2)]
    scenario = load_scenario(builtin_scenario("paper_table2_cycles.yaml"),
                             overrides=["motion.cycles=3"] + moves)
    tuned = run_case(scenario, CaseSpec("tuned", "adaptive", {"preset": "tuned"}), out_dir=tmp_path)
    zv = run_case(scenario, CaseSpec("zv", "zv", {"frequency_hz": 15.0, "damping_ratio": 0.015}),
                  out_dir=tmp_path)
    assert len(tuned.metrics.moves) == 6
    for move in tuned.metrics.moves:
        assert abs(move.travel_m - move.commanded_travel_m) <= 0.01 * abs(move.commanded_travel_m), move
    zv_rise = max(e.rise_time_s for e in zv.metrics.events if e.label.startswith("start"))
    for event in tuned.metrics.events:
        if event.label.startswith("start"):
            assert event.rise_time_s is not None and event.rise_time_s <= zv_rise, event


def _late_rms_from_log(result):
    """RMS of y after each event's J(s) window up to the next event, from the log (numpy)."""
    t, y = _centred_measurement(result)
    starts = [int(np.searchsorted(t, e.time_s - 1e-9)) for e in result.metrics.events] + [t.size]
    out = []
    for k0, k1 in zip(starts[:-1], starts[1:]):
        assert k1 > k0 + 256, "no samples after the J(s) window"
        out.append(float(np.sqrt(np.mean(y[k0 + 256:k1] ** 2))))
    return out


def test_after_the_j_window_the_controller_does_not_feed_the_noise_back(runs, tmp_path):
    # The tuned preset controls only while it adapts, in the 0.5 s after each event
    # (control_when_quiet false). Controlling on through the dwells fed the sensor noise
    # back: 1.4-4.5 times its RMS after the J(s) window, more than behind ZV at the stops.
    log = read_log(runs["tuned"].log_path)
    _, noise = log.signal("plant.accelerometer_noise")
    sigma = float(np.std(noise))
    scenario = load_scenario(builtin_scenario("paper_table2_cycles.yaml"), overrides=["motion.cycles=3"])
    always = run_case(scenario, CaseSpec("always", "adaptive", {"preset": "tuned",
                                                                "control_when_quiet": True}),
                      out_dir=tmp_path)
    last = range(len(runs["tuned"].metrics.events) - 4, len(runs["tuned"].metrics.events))
    late = {name: _late_rms_from_log(result)
            for name, result in (("tuned", runs["tuned"]), ("zv", runs["zv"]), ("always", always))}
    for index in last:
        tuned = late["tuned"][index]
        assert tuned == pytest.approx(runs["tuned"].metrics.events[index].late_rms_v, rel=1e-9)
        label = runs["tuned"].metrics.events[index].label
        assert 0.9 * sigma <= tuned <= 2.0 * sigma, (label, tuned, sigma)  # seed 1: 1.05-1.50
        assert tuned < late["zv"][index], label
        assert tuned < late["always"][index], label     # 0.0075-0.019 V
    # The J(s) of the first 0.64 s is no worse for it (seed 1: within 5 % in every column).
    for index in last:
        assert _j_from_log(runs["tuned"], runs["tuned"].metrics.events[index]) <= 1.05 * _j_from_log(
            always, always.metrics.events[index])


def test_the_law_fading_out_does_not_kick_the_arm_at_the_end_of_the_window(tmp_path):
    # Seed 6 at extension 0.5: with the law cut at once when its window ends, its last
    # output stepped the correction and stop(+X) rang on past the settling threshold
    # (51 % shorter than uncontrolled; seed 4: 56 %). Faded out over 0.1 s: 95 %.
    overrides = ["motion.cycles=4", "seed=6"] + [f"motion.moves.{i}.arm_extension=0.5" for i in range(2)]
    scenario = load_scenario(builtin_scenario("paper_table2_cycles.yaml"), overrides=overrides)
    cases = {"none": ("none", {}), "fade": ("adaptive", {"preset": "tuned"}),
             "cut": ("adaptive", {"preset": "tuned", "quiet_fade_samples": 0})}
    settling = {}
    for name, (kind, parameters) in cases.items():
        result = run_case(scenario, CaseSpec(name, kind, parameters), out_dir=tmp_path)
        settling[name] = _last(result.metrics, "stop(+X)").settling_time_s
    assert settling["fade"] <= 0.2 * settling["none"], settling
    assert settling["cut"] > 0.4 * settling["none"], settling


def test_a_kick_in_the_dwell_is_corrected_with_quiet_control_ratio(tmp_path):
    # A 200 N, 5 ms push on the carriage 2 s into the last dwell. The tuned preset is
    # quiet there and lets the arm ring as without control (about 0.95 s to settle);
    # with quiet_control_ratio 3 the law comes back while the arm rings (0.49 s).
    with open(builtin_scenario("paper_table2_cycles.yaml")) as file:
        data = yaml.safe_load(file)
    data["motion"]["cycles"] = 3
    data["events"] = [{"time": 41.0, "variable": "plant.disturbance_force", "action": "override",
                       "value": 200.0},
                      {"time": 41.005, "variable": "plant.disturbance_force", "action": "reset"}]
    path = tmp_path / "kick.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    scenario = load_scenario(path)
    settled = {}
    for name, parameters in (("tuned", {"preset": "tuned"}),
                             ("ratio", {"preset": "tuned", "quiet_control_ratio": 3.0})):
        t, y = _centred_measurement(run_case(scenario, CaseSpec(name, "adaptive", parameters),
                                             out_dir=tmp_path))
        after = t >= 41.0
        ringing = np.flatnonzero(np.abs(y[after]) >= 0.1)
        settled[name] = t[after][ringing[-1]] - 41.0
    assert settled["tuned"] > 0.8, settled  # nothing corrects it
    assert settled["ratio"] < 0.7 * settled["tuned"], settled


def test_the_log_shows_the_models_scheduled_at_rest_turning_once_per_rest(runs):
    log = read_log(runs["tuned"].log_path)
    t, regime = log.signal("controller.model_regime")
    _, direction = log.signal("motion.direction")
    _, restored = log.signal("controller.models_restored")
    _, carriage = log.signal("controller.carriage_direction")
    moving = direction != 0.0
    # Split the run into rests (program direction 0) after a move; count the turns.
    edges = np.flatnonzero(np.diff(moving.astype(int))) + 1
    bounds = np.r_[0, edges, t.size]
    turned = 0
    for start, end in zip(bounds[:-1], bounds[1:]):
        if moving[start] or start == 0:
            continue
        changes = np.count_nonzero(np.diff(regime[start - 1:end]))
        assert changes <= 1, (t[start], changes)                 # rest_direction_switches 1
        turned += changes
        assert np.all(regime[start:end] != 0.0)
    assert turned >= 1                                            # the servo's overshoot turns it
    # Each move after the first in its direction starts from its saved models.
    starts = np.flatnonzero(np.diff(moving.astype(int)) == 1) + 1
    assert np.all(restored[starts[2:]] == 1.0)
    assert set(np.unique(carriage)) <= {-1.0, 0.0, 1.0} and {-1.0, 1.0} <= set(np.unique(carriage))


def _improvement(case, none, index):
    """J improvement [%] of event `index`, from the logged measurement."""
    event = none.metrics.events[index]
    return 100.0 * (1.0 - _j_from_log(case, case.metrics.events[index]) / _j_from_log(none, event))


def test_a_return_to_an_arm_position_starts_on_its_own_models(tmp_path):
    # The arm at extension 1 for a cycle, at 0 for one, then back at 1. With the models
    # kept per arm position (the tuned preset's position_memory_step), the return cycle
    # starts on extension 1's models; without, on extension 0's.
    with open(builtin_scenario("paper_table2_cycles.yaml")) as file:
        data = yaml.safe_load(file)
    moves = data["motion"]["moves"]
    data["motion"]["cycles"] = 1
    data["motion"]["moves"] = [dict(move, arm_extension=e) for e in (1.0, 0.0, 1.0) for move in moves]
    path = tmp_path / "return.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    scenario = load_scenario(path)
    cases = {"none": ("none", {}), "zv": ("zv", {"frequency_hz": 15.0, "damping_ratio": 0.015}),
             "memory": ("adaptive", {"preset": "tuned"}),
             "one_memory": ("adaptive", {"preset": "tuned", "position_memory_step": 0.0})}
    runs = {name: run_case(scenario, CaseSpec(name, kind, parameters), out_dir=tmp_path)
            for name, (kind, parameters) in cases.items()}
    log = read_log(runs["memory"].log_path)
    _, extension = log.signal("controller.arm_extension")
    _, position = log.signal("controller.model_position")
    assert set(np.unique(extension)) == {0.0, 1.0}  # the motion program's, wired in
    np.testing.assert_allclose(position[1:], extension[1:])  # its bin (0.1 wide) in use
    back = range(8, 12)  # the return cycle's four events
    memory = [_improvement(runs["memory"], runs["none"], i) for i in back]
    one = [_improvement(runs["one_memory"], runs["none"], i) for i in back]
    # Three seeds: 94.7 / 93.7 / 94.5 / 94.4 % with, 79.5 / 85.5 / 85.5 / 94.2 % without.
    assert min(memory) >= 90.0, memory
    assert np.mean(memory) >= np.mean(one) + 5.0, (memory, one)
    zv_rise = max(e.rise_time_s for e in runs["zv"].metrics.events if e.label.startswith("start"))
    for move in runs["memory"].metrics.moves:
        assert abs(move.travel_m - move.commanded_travel_m) <= 0.01 * abs(move.commanded_travel_m)
    for event in runs["memory"].metrics.events:
        if event.label.startswith("start"):
            assert event.rise_time_s is not None and event.rise_time_s <= zv_rise, event
