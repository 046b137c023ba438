"""An MCAP written by a run, read back with the mcap library: channels, counts, values."""

import json
import math

import numpy as np
import pytest
from mcap.reader import make_reader

from cmmvib.cosim.logreader import decode_cdr_block, read_log
from cmmvib.cosim.master import Observer
from cmmvib.cosim.mcaplog import McapLogger
from cmmvib.cosim.runner import run_case
from cmmvib.cosim.scenario import load_scenario

SMALL = """\
schema_version: 1
name: small
timing: {initial_rest: 0.25}
motion:
  moves:
    - {direction: +X, command: 2.0, duration: 0.25, dwell: 0.25}
events:
  - {time: 0.1, variable: plant.disturbance_force, action: override, value: 3.0}
logging: {block_steps: 300, encoding: ENCODING}
"""


class Keeper(Observer):
    """Keeps a copy of every frame the master hands to observers."""

    def start(self, master):
        self.names = {master.slaves[k].name: master.frame_names(k) for k in range(len(master.slaves))}
        self.numbers = {k: master.slaves[k].name for k in range(len(master.slaves))}
        self.rows = {name: [] for name in self.names}
        self.times = {name: [] for name in self.names}

    def observe(self, slave_number, time_ns, values):
        name = self.numbers[slave_number]
        self.rows[name].append(values.copy())
        self.times[name].append(time_ns)


@pytest.mark.parametrize("encoding", ["cdr", "json"])
def test_log_channels_counts_and_values_match_the_run(tmp_path, encoding):
    path = tmp_path / "small.yaml"
    path.write_text(SMALL.replace("ENCODING", encoding))
    scenario = load_scenario(path)
    keeper = Keeper()
    result = run_case(scenario, scenario.cases[0], tmp_path / "out", observers=[keeper])
    steps = {"motion": 300, "plant": 3000, "servo": 3000, "controller": 300}  # 0.75 s
    with open(result.log_path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == {f"/{name}" for name in steps}
        counts = summary.statistics.channel_message_counts
        for name, n in steps.items():
            assert counts[topics[f"/{name}"].id] == math.ceil(n / 300)
        schema = summary.schemas[topics["/plant"].schema_id]
        assert schema.encoding == ("ros2msg" if encoding == "cdr" else "jsonschema")
        assert topics["/plant"].message_encoding == encoding
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        first = next(reader.iter_messages(topics=["/plant"]))
        message = first[2]
    run = metadata["cmmvib.run"]
    assert json.loads(run["case"])["type"] == "none"
    assert "schema_version: 1" in run["scenario_yaml"] and "fmpy" in json.loads(run["versions"])
    assert json.loads(run["slaves"])[1]["kind"] == "FmuSlave"
    assert metadata["cmmvib.status"]["status"] == "ok"
    # The first message decodes on its own, with integer-nanosecond time stamps.
    if encoding == "cdr":
        fields = [line.split() for line in schema.data.decode().splitlines()]
        decoded = decode_cdr_block(message.data, fields)
    else:
        decoded = json.loads(message.data)
    assert message.log_time == 0 and list(decoded["time_ns"][:3]) == [0, 250_000, 500_000]
    # Every value equals what the master handed out during the run.
    log = read_log(result.log_path)
    for name, names in keeper.names.items():
        kept = np.array(keeper.rows[name])
        assert len(kept) == steps[name]
        np.testing.assert_array_equal(log.times_ns[name], np.array(keeper.times[name]))
        for column, variable in enumerate(names):
            np.testing.assert_array_equal(log.signals[f"{name}.{variable}"][1], kept[:, column])
    t, force = log.signal("plant.disturbance_force")
    assert force[t < 0.1 - 1e-12].max() == 0.0 and force[t >= 0.1 - 1e-12].min() == 3.0
    assert log.units["plant.motor_speed"] == "rad/s" and log.units["controller.measurement"] == "V"
    # what each variable is travels with its unit, in the channel metadata a plain reader sees
    descriptions = json.loads(topics["/plant"].metadata["descriptions"])
    assert set(descriptions) == set(keeper.names["plant"])
    assert log.descriptions["plant.motor_speed"] == descriptions["motor_speed"] != ""
    assert log.descriptions["controller.measurement"] != ""


def test_the_adaptive_controllers_decisions_are_described_in_the_log(tmp_path):
    path = tmp_path / "small.yaml"
    path.write_text(SMALL.replace("ENCODING", "cdr").replace("logging:", "cases: [{name: a, type: adaptive}]\nlogging:"))
    scenario = load_scenario(path)
    result = run_case(scenario, scenario.cases[0], tmp_path / "out")
    log = read_log(result.log_path)
    described = {"closed_loop_spectral_radius": "Spectral radius of the predicted closed loop",
                 "fallback_code": "index of the reason in FALLBACK_REASONS", "a_1": "ARX parameter a_1",
                 "x_1": "Kalman state estimate x_1", "y_pred_1": "Predicted output y(k+1|k)",
                 "model_order": "Model order in use"}
    for name, text in described.items():
        assert text in log.descriptions[f"controller.{name}"], name
    assert all(log.descriptions[name] for name in log.signals if name.startswith("controller."))


def test_truncated_log_is_read_up_to_the_cut(tmp_path):
    path = tmp_path / "small.yaml"
    path.write_text(SMALL.replace("ENCODING", "cdr").replace("block_steps: 300", "block_steps: 40"))
    scenario = load_scenario(path)
    result = run_case(scenario, scenario.cases[0], tmp_path / "out")
    data = result.log_path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    whole, part = read_log(result.log_path), read_log(cut)
    assert whole.complete and not part.complete
    t_whole, v_whole = whole.signal("plant.motor_speed")
    t_part, v_part = part.signal("plant.motor_speed")
    assert 0 < len(t_part) < len(t_whole)
    np.testing.assert_array_equal(v_part, v_whole[: len(v_part)])
    assert part.metadata["cmmvib.run"]["scenario_name"] == "small"


def test_a_json_log_is_strict_json_and_reads_back_as_the_cdr_log(tmp_path):
    # a strict parser refuses a bare NaN: nan goes in as null and comes back as nan
    def refuse(constant):
        raise ValueError(f"bare {constant} in a JSON payload")

    logs = {}
    for encoding in ("cdr", "json"):
        path = tmp_path / f"{encoding}.yaml"
        path.write_text(SMALL.replace("ENCODING", encoding).replace(
            "logging:", "cases: [{name: a, type: adaptive, parameters: {preset: paper}}]\nlogging:"))
        scenario = load_scenario(path)
        logs[encoding] = run_case(scenario, scenario.cases[0], tmp_path / encoding).log_path
    with open(logs["json"], "rb") as stream:
        reader = make_reader(stream)
        schema = next(s for s in reader.get_summary().schemas.values() if s.name == "cmmvib.controller_block")
        assert json.loads(schema.data)["properties"]["variance_ratio"]["items"]["type"] == ["number", "null"]
        nulls = 0
        for _, channel, message in reader.iter_messages():
            decoded = json.loads(message.data, parse_constant=refuse)
            nulls += sum(v is None for values in decoded.values() for v in values)
    assert nulls > 0
    cdr, strict = read_log(logs["cdr"]), read_log(logs["json"])
    assert set(cdr.signals) == set(strict.signals)
    for name, (_, values) in cdr.signals.items():
        np.testing.assert_array_equal(strict.signals[name][1], values)
    assert np.isnan(cdr.signals["controller.closed_loop_spectral_radius"][1]).any()


@pytest.mark.parametrize("error", [KeyboardInterrupt, TypeError])
def test_a_log_whose_start_fails_is_not_left_half_made(tmp_path, monkeypatch, error):
    """Ctrl-C as the log starts (or metadata that is not JSON) left the file's first bytes,
    which no reader opens, while the run said no log was written; as for a full disk, the
    file is removed."""
    import types

    from cmmvib.cosim import mcaplog

    def dumps(*args, **kwargs):
        raise error()

    monkeypatch.setattr(mcaplog, "json", types.SimpleNamespace(dumps=dumps))
    path = tmp_path / "case.mcap"
    logger = McapLogger(path, {"scenario": {"name": "x"}})
    with pytest.raises(error):
        logger.start(None)
    assert not path.exists() and not logger.started and logger.write_error is None
    logger.finish(error())  # (the master does not finish an observer that did not start)
    assert not path.exists()


@pytest.mark.parametrize("native", [True, False])
def test_a_block_longer_than_the_run_is_one_message_per_slave_not_a_memory_error(tmp_path, monkeypatch, native):
    """logging.block_steps: 1e12 preallocated 1e12 rows per slave: a numpy MemoryError
    traceback for a run of 3000 steps. A block holds at most the slave's points in the run."""
    from cmmvib.cosim.master import Master

    monkeypatch.setattr(Master, "native", native)  # the C loop's sinks and the Python loop's rows
    path = tmp_path / "small.yaml"
    path.write_text(SMALL.replace("ENCODING", "cdr"))
    reference = load_scenario(path)
    reference = read_log(run_case(reference, reference.cases[0], tmp_path / "a").log_path)
    scenario = load_scenario(path, ["logging.block_steps=1e12"])
    result = run_case(scenario, scenario.cases[0], tmp_path / "b")
    with open(result.log_path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert sorted(summary.statistics.channel_message_counts.values()) == [1, 1, 1, 1]
    log = read_log(result.log_path)
    assert log.complete and log.metadata["cmmvib.status"]["status"] == "ok"
    assert set(log.signals) == set(reference.signals)
    for name in reference.signals:
        assert np.array_equal(log.signal(name)[0], reference.signal(name)[0])
        assert np.array_equal(log.signal(name)[1], reference.signal(name)[1])
