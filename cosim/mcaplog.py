"""MCAP logging of a run: one channel per slave, packed blocks, self-explaining metadata.

Each slave gets a channel ``/<slave>`` whose messages each hold ``block_steps`` of its
steps as arrays: ``time_ns`` (int64, the communication points) and one float64 array per
input, output and local. Two encodings, both decoded by common MCAP viewers (Foxglove)
without plugins:

``cdr`` (default)
    ``ros2msg`` schema (``int64[] time_ns``, ``float64[] motor_speed``, ...), CDR
    little-endian payload: the arrays go in as raw bytes, so logging costs little.
``json``
    ``jsonschema`` schema, JSON payload (``{"time_ns": [...], "motor_speed": [...]}``);
    easy to read anywhere, several times slower to write. Strict JSON: a nan (or an
    infinite value) is ``null``, read back as nan.

Message ``log_time`` and ``publish_time`` are the first ``time_ns`` of the block. The
file's metadata records ``cmmvib.run`` (scenario path and text, resolved data, case,
versions, slaves with their FMU hashes and parameters, motion events) at the start,
and ``cmmvib.status`` (``ok`` or ``failed`` with the error and the time reached) at the
end. :class:`McapLogger` finishes the file in every case, so a failed or interrupted
run leaves a valid file with everything up to the failure. The one exception is a write
that fails (a full disk): from then on nothing more is written, since it would follow a
partial record, and the file ends at its last complete chunk, without the status and
the summary (:func:`~cmmvib.cosim.logreader.read_log` reads such a file, with
``complete`` False); :attr:`McapLogger.write_error` is then that error. A file that
cannot be started (its folder read-only, a full disk, Ctrl-C as it starts) is not left
behind half-made: :attr:`McapLogger.started` then stays False.
"""

import ctypes
import json
import math
import os
import struct

import numpy as np
from mcap.writer import CompressionType, Writer

from cmmvib.cosim.master import Observer

__all__ = ["ENCODINGS", "McapLogger", "encode_cdr_block", "ros2msg_schema"]

ENCODINGS = ("cdr", "json")
_CDR_HEADER = b"\x00\x01\x00\x00"


def ros2msg_schema(names):
    """The ``ros2msg`` schema text of a block with ``time_ns`` and float64 arrays ``names``."""
    return "int64[] time_ns\n" + "".join(f"float64[] {n}\n" for n in names)


def encode_cdr_block(times_ns, columns):
    """CDR (little endian) payload of a block.

    Parameters
    ----------
    times_ns : numpy.ndarray of int64
        The time stamps.
    columns : numpy.ndarray, shape (n_fields, n_rows)
        Contiguous float64 rows, one per field, in schema order.

    Returns
    -------
    bytes
    """
    rows = len(times_ns)
    parts = [_CDR_HEADER]
    # Each sequence: uint32 length (4-aligned) then elements (8-aligned). After a
    # length at an 8-aligned offset, 4 bytes of padding; the data is a multiple of 8.
    count = struct.pack("<I", rows) + b"\x00\x00\x00\x00"
    parts.append(count)
    parts.append(np.ascontiguousarray(times_ns, dtype="<i8").tobytes())
    data = np.ascontiguousarray(columns, dtype="<f8")
    for row in data:
        parts.append(count)
        parts.append(row.tobytes())
    return b"".join(parts)


def _json_schema(names):
    properties = {"time_ns": {"type": "array", "items": {"type": "integer"},
                              "description": "communication points [ns]"}}
    for name in names:
        properties[name] = {"type": "array", "items": {"type": ["number", "null"]},
                            "description": "null: not a number (nan, or infinite)"}
    return json.dumps({"type": "object", "properties": properties}).encode()


def _json_column(values):
    """A column for a JSON payload: JSON has no NaN or infinity, so those are null (a
    strict parser, JavaScript's or Go's, refuses a bare NaN); read back as nan."""
    if np.isfinite(values).all():
        return values.tolist()
    return [v if math.isfinite(v) else None for v in values.tolist()]


class _Block:
    """Rows of one slave since the last message, in a preallocated array that the master's
    Python loop and its native loop both write (:class:`~cmmvib.cosim.native.RowSink`).
    Rows are consecutive steps, so times are first + k * step."""

    def __init__(self, names, step_ns, start_ns, capacity):
        self.names = names
        self.step_ns = step_ns
        self.first_ns = start_ns
        self.rows = np.zeros((capacity, len(names)))
        self.count = np.zeros(1, dtype=np.int64)
        self.messages = 0


class McapLogger(Observer):
    """An observer writing every slave's inputs, outputs and locals to an MCAP file.

    Parameters
    ----------
    path : str or pathlib.Path
        The file to write.
    metadata : dict
        JSON-able run description, stored as metadata ``cmmvib.run``.
    block_steps : int, optional
        Steps per message (default 400: 0.1 s of the fine step).
    encoding : {"cdr", "json"}, optional
        Payload encoding (see the module docstring).
    """

    def __init__(self, path, metadata, block_steps=400, encoding="cdr"):
        if encoding not in ENCODINGS:
            raise ValueError(f"encoding '{encoding}' is not one of {ENCODINGS}")
        if int(block_steps) < 1:
            raise ValueError(f"block_steps must be at least 1, got {block_steps!r}")
        self.path = path
        self.metadata = metadata
        self.block_steps = int(block_steps)
        self.encoding = encoding
        self._file = None
        self.message_counts = {}
        self.last_time_ns = None
        #: The OSError of the first write that failed (None while every write succeeded).
        self.write_error = None
        #: Whether :meth:`start` made the file (before, or when it failed, there is none).
        self.started = False

    def start(self, master):
        try:
            self._start(master)
        except BaseException as exc:  # no file of this run is left: a log is all there or not there
            if isinstance(exc, OSError):  # (not Ctrl-C, or metadata that is not JSON)
                self.write_error = exc
            if self._file is not None:
                file, self._file = self._file, None
                try:
                    file.close()
                finally:
                    os.unlink(self.path)
            raise
        self.started = True

    def _start(self, master):
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, chunk_size=256 * 1024, compression=CompressionType.LZ4)
        self._writer.start(profile="", library="cmmvib")
        self._writer.add_metadata("cmmvib.run", {k: v if isinstance(v, str) else json.dumps(v)
                                                  for k, v in self.metadata.items()})
        self._blocks, self._channels, self._topics = [], [], []
        for number, slave in enumerate(master.slaves):
            inputs, outputs = master.input_names(number), master.output_names(number)
            names = master.frame_names(number)
            if self.encoding == "cdr":
                schema = self._writer.register_schema(
                    name=f"cmmvib/msg/{slave.name.capitalize()}Block", encoding="ros2msg",
                    data=ros2msg_schema(names).encode())
                message_encoding = "cdr"
            else:
                schema = self._writer.register_schema(
                    name=f"cmmvib.{slave.name}_block", encoding="jsonschema", data=_json_schema(names))
                message_encoding = "json"
            units = {v.name: v.unit for v in slave.variables}
            descriptions = {v.name: v.description for v in slave.variables}
            channel = self._writer.register_channel(
                topic=f"/{slave.name}", message_encoding=message_encoding, schema_id=schema,
                metadata={"units": json.dumps({n: units.get(n, "") for n in names}),
                          "descriptions": json.dumps({n: descriptions.get(n) or "" for n in names}),
                          "step_ns": str(master.step_ns[number]),
                          "inputs": json.dumps(inputs), "outputs": json.dumps(outputs)})
            self._channels.append(channel)
            # no more rows than the slave has points in the run: block_steps 1e12 (one message
            # per slave) is not 1e12 rows allocated (a MemoryError) for a run of 1e4
            points = self.block_steps
            if getattr(master, "stop_time_ns", None) is not None:
                points = max(1, (master.stop_time_ns - master.time_ns) // master.step_ns[number])
            self._blocks.append(_Block(names, master.step_ns[number], master.time_ns,
                                       min(self.block_steps, points)))
            self.message_counts[f"/{slave.name}"] = 0
            self._topics.append(f"/{slave.name}")

    def observe(self, slave_number, time_ns, values):
        block = self._blocks[slave_number]
        count = block.count[0]
        block.rows[count] = values
        block.count[0] = count + 1
        if count + 1 == len(block.rows):
            self._flush(slave_number)

    def bind(self, slave_number, values):
        block = self._blocks[slave_number]
        # Byte slices of the block and a ctypes counter: the cheapest row copy in Python.
        rows, frame = memoryview(block.rows).cast("B"), memoryview(values).cast("B")
        counter = (ctypes.c_int64 * 1).from_buffer(block.count)
        width, limit = len(frame), len(block.rows)
        flush = self._flush

        def record(time_ns):
            count = counter[0]
            start = count * width
            rows[start:start + width] = frame
            count += 1
            counter[0] = count
            if count == limit:
                flush(slave_number)

        return record

    def sink(self, slave_number, values):
        from cmmvib.cosim.native import RowSink

        if type(self).bind is not McapLogger.bind or type(self).observe is not McapLogger.observe:
            return None  # a subclass that sees points its own way: the master stays in Python
        block = self._blocks[slave_number]
        return RowSink(block.rows, block.count, lambda: self._flush(slave_number))

    def _flush(self, slave_number):
        """Write the block's rows as one message and empty it."""
        if self.write_error is not None:
            raise self.write_error  # nothing after a failed write: it may have left half a record
        try:
            self._write_block(slave_number)
        except OSError as exc:
            self.write_error = exc
            raise

    def _write_block(self, slave_number):
        block = self._blocks[slave_number]
        rows = int(block.count[0])
        if rows == 0:
            return
        times = block.first_ns + block.step_ns * np.arange(rows, dtype=np.int64)
        columns = block.rows[:rows].T.copy()
        if self.encoding == "cdr":
            payload = encode_cdr_block(times, columns)
        else:
            payload = json.dumps({"time_ns": times.tolist(),
                                  **{n: _json_column(c) for n, c in zip(block.names, columns)}},
                                 allow_nan=False).encode()
        first = int(times[0])
        self._writer.add_message(self._channels[slave_number], log_time=first, data=payload,
                                 publish_time=first, sequence=block.messages)
        block.messages += 1
        self.message_counts[self._topics[slave_number]] += 1
        last = int(times[-1])
        self.last_time_ns = last if self.last_time_ns is None else max(self.last_time_ns, last)
        block.first_ns = last + block.step_ns
        block.count[0] = 0

    def finish(self, error=None):
        if self._file is None:
            return
        try:
            if self.write_error is not None:
                return  # the file ends at its last complete chunk (see the module docstring)
            for number in range(len(self._blocks)):
                self._flush(number)
            text = str(error) if error is not None else ""
            if isinstance(error, KeyboardInterrupt) and not text:
                text = "the run was interrupted (Ctrl-C); the log holds every point up to then"
            status = {"status": "ok" if error is None else "failed",
                      "error": "" if error is None else f"{type(error).__name__}: {text}",
                      "last_time_ns": str(self.last_time_ns if self.last_time_ns is not None else "")}
            try:
                self._writer.add_metadata("cmmvib.status", status)
                self._writer.finish()
            except OSError as exc:
                self.write_error = exc
                raise
        finally:
            file, self._file = self._file, None
            file.close()
