"""Logs with missing signals, empty, cut short or from a failed run: a useful page or a clear error."""

import re

import pytest
from click.testing import CliRunner
from support.report_logs import ZV, cell_values, copy_log, parse_page, run_short, write_scenario

from cmmvib.cli.main import cli
from cmmvib.cosim.errors import DataError
from cmmvib.report import build_report, write_report


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bad")
    result = run_short(folder, "  - {name: none, type: none}\n" + ZV)
    return folder, {c.name: c.log_path for c in result.cases}


def _page(report, path):
    return parse_page(write_report(report, path))


def test_log_without_the_controller_channel_gives_notes_not_a_crash(logs):
    folder, paths = logs
    lacking = copy_log(paths["zv"], folder / "no_controller.mcap", drop_topics=("/controller",))
    report = build_report([paths["none"], lacking])
    run = report.runs[1]
    assert run.metrics is None and not run.has("controller.measurement")
    assert any("lacks 'controller.measurement'" in n for n in run.notes)
    assert any("zv: the log has no controller.velocity_command" in n
               for s in report.sections for n in s.notes)
    page = _page(report, folder / "no_controller.html")
    j = cell_values(page, "j")
    assert all(j[("zv", label, None)] is None for label in ("start(+X)", "stop(-X)"))
    assert j[("none", "start(+X)", None)] > 1.0  # the complete run is still reported
    assert [f.id for f in report.figures] == ["vibration-1", "spectrum-1", "timeline-1", "timeline-2"]
    assert "Runs: none: scenario short" in report.figures[0].caption
    assert "zv: scenario" not in report.figures[0].caption
    assert "lacks &#x27;controller.measurement&#x27;" in (folder / "no_controller.html").read_text()


def test_log_without_the_plant_channel_keeps_j_and_notes_travel(logs):
    folder, paths = logs
    lacking = copy_log(paths["zv"], folder / "no_plant.mcap", drop_topics=("/plant",))
    run = build_report([lacking]).runs[0]
    assert run.metrics is not None and len(run.metrics.events) == 4 and run.metrics.moves == []
    assert any("lacks 'plant.carriage_position'" in n for n in run.notes)
    assert any("lacks 'plant.carriage_velocity'" in n for n in run.notes)
    assert all(e.rise_time_s is None for e in run.metrics.events)


def test_plant_channel_without_samples_counts_as_missing(logs):
    folder, paths = logs
    lacking = copy_log(paths["zv"], folder / "empty_plant.mcap", empty_topics=("/plant",))
    run = build_report([lacking]).runs[0]
    assert "plant.carriage_position" in run.log.signals and not run.has("plant.carriage_position")
    assert run.metrics is not None and run.metrics.moves == []
    assert any("lacks 'plant.carriage_position'" in n for n in run.notes)


def test_log_without_run_metadata_is_reported_by_file_name(logs):
    folder, paths = logs
    bare = copy_log(paths["zv"], folder / "bare.mcap", drop_metadata=("cmmvib.run",))
    report = build_report([paths["none"], bare])
    run = report.runs[1]
    assert run.label == "bare" and run.scenario_name == "?" and run.metrics is None
    assert any("no 'cmmvib.run' metadata" in n for n in run.notes)
    assert run.status == "ok"  # the status record is still there
    j = cell_values(_page(report, folder / "bare.html"), "j")
    assert j[("bare", "start(+X)", None)] is None and j[("none", "start(+X)", None)] > 1.0


def test_log_with_channels_but_no_samples_gives_a_page(logs):
    folder, paths = logs
    empty = copy_log(paths["none"], folder / "no_samples.mcap", drop_messages=True)
    report = build_report([empty])
    assert any("has no samples" in n for n in report.runs[0].notes)
    assert report.figures == []
    page = _page(report, folder / "no_samples.html")
    assert page.errors == [] and page.images == []


@pytest.mark.parametrize("size, message", [(0, "the log is empty (0 bytes)"),
                                           (200, "not an MCAP log, or cut before its first channel")])
def test_empty_or_headless_file_is_a_clear_error_with_exit_code_2(logs, size, message):
    folder, paths = logs
    stub = folder / f"stub{size}.mcap"
    stub.write_bytes(paths["none"].read_bytes()[:size])
    with pytest.raises(DataError, match=re.escape(message)):
        build_report([stub])
    result = CliRunner().invoke(cli, ["report", str(stub), "-o", str(folder / "x.html")])
    assert result.exit_code == 2
    assert f"cmmvib: error: {stub}: " in result.output and message in result.output
    assert "Traceback" not in result.output and not (folder / "x.html").exists()


def test_truncated_log_is_reported_up_to_the_cut(logs):
    folder, paths = logs
    data = paths["zv"].read_bytes()
    cut = folder / "cut.mcap"
    cut.write_bytes(data[: len(data) * 3 // 5])
    report = build_report([paths["none"], cut])
    run = report.runs[1]
    assert run.status == "incomplete" and any("cut short" in n for n in run.notes)
    assert 1.5 < run.end_time_s < 4.0
    missed = [e.label for e, ok in zip(run.metrics.events, run.reached) if not ok]
    assert missed and all(e.time_s > run.end_time_s for e in run.metrics.events if e.label in missed)
    page = _page(report, folder / "cut.html")
    j = cell_values(page, "j")
    for label in missed:
        assert j[(run.label, label, None)] is None  # shown as a dash, not as J = 0
    reached = [e for e, ok in zip(run.metrics.events, run.reached) if ok]
    assert j[(run.label, reached[0].label, None)] == reached[0].j > 0
    assert {"vibration-1", "spectrum-1", "timeline-2"} <= {f.id for f in report.figures}


def test_failed_run_log_shows_the_error(tmp_path):
    path = write_scenario(tmp_path, "  - {name: bad, type: test_report_fails, parameters: {at: 1.2}}\n")
    run = CliRunner().invoke(cli, ["run", str(path), "--out", str(tmp_path / "out")])
    assert run.exit_code == 4
    result = CliRunner().invoke(cli, ["report", str(tmp_path / "out" / "bad.mcap"), "-o",
                                      str(tmp_path / "bad.html")])
    assert result.exit_code == 0, result.output
    report = build_report([tmp_path / "out" / "bad.mcap"])
    run = report.runs[0]
    assert run.status == "failed" and "test failure" in run.error
    assert run.end_time_s == pytest.approx(1.2, abs=1e-9)
    assert [e.label for e, ok in zip(run.metrics.events, run.reached) if ok] == ["start(+X)"]
    assert run.move_coverage == ["partial", "missing"]
    text = (tmp_path / "bad.html").read_text()
    assert "The run failed" in text and "test failure" in text


@pytest.fixture(scope="module")
def one_sample(tmp_path_factory):
    """The logs of an uncontrolled run and of one whose controller failed at its first step
    (``cmmvib run`` finalised its log with one sample)."""
    folder = tmp_path_factory.mktemp("one_sample")
    path = write_scenario(folder, "  - {name: none, type: none}\n"
                                  "  - {name: bad, type: test_report_fails, parameters: {at: 0.0}}\n")
    run = CliRunner().invoke(cli, ["run", str(path), "--out", str(folder / "out")])
    assert run.exit_code == 4, run.output
    return [folder / "out" / "none.mcap", folder / "out" / "bad.mcap"]


@pytest.mark.parametrize("baseline", ["none", "bad"])
def test_a_run_failed_after_one_sample_is_noted_as_such(one_sample, baseline):
    # Beside the baseline, the run was said to have "J(s) ... at unknown rate ...: not the
    # same quantity, so no improvement is shown (run both with the same
    # timing.controller_step and metrics)": one sample tells no sample time, and the run had
    # the baseline's. As the baseline, the same note went on the other run. The note on the
    # failure did not say how far the run got.
    from cmmvib.report.runs import MEASUREMENT

    report = build_report(one_sample, baseline=baseline)
    bad = report.runs[1]
    assert bad.status == "failed" and len(bad.log.signal(MEASUREMENT)[0]) == 1
    notes = [n for r in report.runs for n in r.notes]
    assert not any("J(s) is over" in n or "not the same quantity" in n for n in notes), notes
    assert [r.improvement_refused for r in report.runs] == ["", ""]
    assert "controller failed at t = 0.000000 s: controller: test failure" in bad.error
    assert (f"The run failed after 1 controller sample (its log ends at t = 0.0000 s): "
            f"{bad.error}.") in bad.notes, bad.notes


def test_figures_left_out_of_a_run_that_ended_before_its_first_event_say_so(one_sample, logs):
    # The figure notes said "no vibration figure (no metrics; see the run's notes)" for a
    # run that has metrics (of its one sample) but whose log ends before the first event.
    report = build_report(one_sample + [copy_log(logs[1]["zv"], logs[0] / "no_ctrl_fig.mcap",
                                                 drop_topics=("/controller",))])
    notes = {n for s in report.sections[:2] for n in s.notes}
    assert notes == {"bad: no vibration figure (the log ends before its first event; see the run's notes).",
                     "bad: no spectrum (the log ends before its first event; see the run's notes).",
                     "zv: no vibration figure (no metrics; see the run's notes).",
                     "zv: no spectrum (no metrics; see the run's notes)."}, notes


def test_a_run_cut_in_its_second_cycle_shows_its_first_complete_cycle(tmp_path):
    """The headline J(s) row never mixes cycles or puts a cut window first: cut at 5.7 s,
    cycle 2 has start(+X) and 80 samples of stop(+X); the row is cycle 1's, every cycle below."""
    from support.report_logs import SHORT

    path = write_scenario(tmp_path, "  - {name: bad, type: test_report_fails, parameters: {at: 5.7}}\n",
                          SHORT.replace("motion:\n", "motion:\n  cycles: 2\n"))
    run = CliRunner().invoke(cli, ["run", str(path), "--out", str(tmp_path / "out")])
    assert run.exit_code == 4
    report = build_report([tmp_path / "out" / "bad.mcap"])
    record = report.runs[0]
    assert record.headline_cycle() == (1, 2)
    cycles = record.cycles()
    assert sorted(cycles[1]) == ["start(+X)", "stop(+X)"] and cycles[1]["stop(+X)"].j_samples < 256
    page = _page(report, tmp_path / "bad.html")
    j = cell_values(page, "j")
    for label, event in cycles[0].items():
        assert j[("bad", label, None)] == event.j  # all four from cycle 1
    assert j[("bad", "start(+X)", None)] != cycles[1]["start(+X)"].j
    assert any("shows cycle 1, the last one complete" in n for n in record.notes)


def _foreign_log(path, schema, channel):
    """An MCAP file another tool wrote: one channel and one message, no cmmvib metadata."""
    from mcap.writer import Writer

    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        schema_id = writer.register_schema(schema[0], schema[1], schema[2])
        channel_id = writer.register_channel(channel[0], channel[1], schema_id)
        writer.add_message(channel_id, 1000, channel[2], 1000)
        writer.finish()
    return path


@pytest.mark.parametrize("schema, channel", [
    (("std_msgs/msg/String", "ros2msg", b"string data"),  # a ROS 2 bag
     ("/chatter", "cdr", b"\x00\x01\x00\x00\x06\x00\x00\x00hello\x00")),
    (("Foo", "jsonschema", b'{"type": "object"}'), ("/foo", "json", b'{"a": 1}')),
    (("Foo", "jsonschema", b'{"type": "object", "properties": {"a": {"type": "number"}}}'),
     ("/foo", "json", b'{"a": 1}')),  # no time_ns
    (("foo.Bar", "protobuf", b"\x0a\x00"), ("/bar", "protobuf", b"\x08\x01")),
])
def test_an_mcap_file_of_another_tool_is_a_clear_error(tmp_path, schema, channel):
    # Each was a traceback (ValueError, KeyError, JSONDecodeError) from the log reader.
    path = _foreign_log(tmp_path / "foreign.mcap", schema, channel)
    done = CliRunner().invoke(cli, ["report", str(path), "-o", str(tmp_path / "x.html")])
    assert done.exit_code == 2, done.output
    assert done.output.startswith(f"cmmvib: error: {path}: channel '{channel[0]}' (message encoding "
                                  f"'{channel[1]}', schema '{schema[0]}') does not hold cmmvib signal "
                                  "blocks"), done.output
    assert "give a log written by cmmvib run" in done.output
    assert not (tmp_path / "x.html").exists()


@pytest.mark.parametrize("message, said", [
    (b'{"text": "hi"}', "no schema"),
    (None, "OverflowError"),
])
def test_a_schemaless_channel_or_a_huge_integer_is_a_clear_error(tmp_path, message, said):
    # A channel without a schema (schema id 0, allowed in MCAP: JSON of many tools) ended in
    # a traceback 'KeyError: 0' from the log reader; a time_ns beyond int64 in
    # 'OverflowError: Python int too large to convert to C long'.
    from mcap.writer import Writer

    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        if message is None:
            schema_id = writer.register_schema(
                "Foo", "jsonschema", b'{"type": "object", "properties": {"time_ns": {}, "a": {}}}')
            message = b'{"time_ns": [100000000000000000000000000000], "a": [1.0]}'
        else:
            schema_id = 0
        channel_id = writer.register_channel("/chatter", "json", schema_id)
        writer.add_message(channel_id, 1000, message, 1000)
        writer.finish()
    done = CliRunner().invoke(cli, ["report", str(path), "-o", str(tmp_path / "x.html")])
    assert done.exit_code == 2, done.output
    assert done.output.startswith(f"cmmvib: error: {path}: channel '/chatter' (message encoding "
                                  "'json', "), done.output
    assert said in done.output and "does not hold cmmvib signal blocks" in done.output, done.output
    assert not (tmp_path / "x.html").exists()
