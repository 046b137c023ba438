"""Short runs and edited MCAP logs for the report tests (a few seconds of simulated time)."""

import pathlib
from html.parser import HTMLParser

from mcap.reader import make_reader
from mcap.writer import Writer

from cmmvib.cosim.cases import PassThrough, register_case
from cmmvib.cosim.runner import run_scenario
from cmmvib.cosim.scenario import load_scenario

#: Two moves of 1 s with 1 s dwells after 0.5 s of rest: 4.5 s simulated, the four
#: Table-2 events, each case about 0.2 s of wall time (adaptive 0.5 s).
SHORT = """\
schema_version: 1
name: short
timing: {initial_rest: 0.5}
motion:
  moves:
    - {direction: +X, command: 2.0, duration: 1.0, dwell: 1.0}
    - {direction: -X, command: 2.0, duration: 1.0, dwell: 1.0}
logging: {block_steps: 100}
"""

ZV = "  - {name: zv, type: zv, parameters: {frequency_hz: 15.0, damping_ratio: 0.015}}\n"


class FailsAt(PassThrough):
    """Case ``test_report_fails``: no control, raises in its step at ``parameters.at`` [s]."""

    def __init__(self, name, context, at_s):
        super().__init__(name, context)
        self.at_ns = int(at_s * 1e9)

    def update(self, sample, command_v):
        if sample.time_ns >= self.at_ns:
            raise RuntimeError("test failure")


def _build_fails_at(name, parameters, context):
    return FailsAt(name, context, parameters["at"])


register_case("test_report_fails", _build_fails_at)


def write_scenario(folder, cases_yaml, text=SHORT, name="short.yaml"):
    """Write a scenario file with ``cases:`` then ``cases_yaml``; return its path."""
    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(text + "cases:\n" + cases_yaml)
    return path


def run_short(folder, cases_yaml, text=SHORT):
    """Run a short scenario's cases into ``folder/out``; return the ScenarioResult."""
    path = write_scenario(folder, cases_yaml, text)
    return run_scenario(load_scenario(path), pathlib.Path(folder) / "out")


def copy_log(source, target, drop_topics=(), drop_messages=False, empty_topics=(), drop_metadata=()):
    """Copy an MCAP log, leaving out the channels ``drop_topics``, every message
    (``drop_messages``), the messages of ``empty_topics`` (their channels stay) or the
    metadata records ``drop_metadata``.

    Returns
    -------
    pathlib.Path
        ``target``.
    """
    with open(source, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        metadata = [(m.name, dict(m.metadata)) for m in reader.iter_metadata() if m.name not in drop_metadata]
        messages = [] if drop_messages else [
            (channel.topic, message) for _, channel, message in reader.iter_messages()
            if channel.topic not in drop_topics and channel.topic not in empty_topics]
    with open(target, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        for name, data in metadata:
            if name == "cmmvib.run":
                writer.add_metadata(name, data)
        schema_ids, channel_ids = {}, {}
        for channel in summary.channels.values():
            if channel.topic in drop_topics:
                continue
            schema = summary.schemas[channel.schema_id]
            if schema.id not in schema_ids:
                schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            channel_ids[channel.topic] = writer.register_channel(
                channel.topic, channel.message_encoding, schema_ids[schema.id], dict(channel.metadata))
        for topic, message in messages:
            writer.add_message(channel_ids[topic], message.log_time, message.data, message.publish_time)
        for name, data in metadata:
            if name != "cmmvib.run":
                writer.add_metadata(name, data)
        writer.finish()
    return pathlib.Path(target)


class PageParser(HTMLParser):
    """Collects the images, links, numeric cells and the tag balance of a page."""

    VOID = {"meta", "img", "br", "hr", "link", "input"}

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.images, self.references, self.cells, self.stack, self.errors = [], [], [], [], []
        self.figures = []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "img":
            self.images.append(attrs)
        if tag == "figure":
            self.figures.append(attrs.get("id"))
        for key in ("src", "href"):
            if key in attrs:
                self.references.append(attrs[key])
        if tag == "td" and "data-metric" in attrs:
            self.cells.append(attrs)
        if tag not in self.VOID:
            self.stack.append(tag)

    def handle_startendtag(self, tag, attrs):
        self.handle_starttag(tag, attrs)
        if tag not in self.VOID:
            self.stack.pop()

    def handle_endtag(self, tag):
        if tag in self.VOID:
            return
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes <{self.stack[-1] if self.stack else None}>")
            return
        self.stack.pop()


def parse_page(path):
    """A :class:`PageParser` fed with the HTML file ``path``."""
    parser = PageParser()
    parser.feed(pathlib.Path(path).read_text(encoding="utf-8"))
    parser.close()
    return parser


def cell_values(parser, metric):
    """``{(run, label, event): float or None}`` of the page's cells of ``metric``."""
    out = {}
    for attrs in parser.cells:
        if attrs["data-metric"] == metric:
            event = int(attrs["data-event"]) if "data-event" in attrs else None
            value = float(attrs["data-value"]) if "data-value" in attrs else None
            out[(attrs["data-run"], attrs["data-label"], event)] = value
    return out
