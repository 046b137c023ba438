"""Read a run's MCAP log back into arrays (used by ``run``, ``identify`` and ``report``).

:func:`read_log` reads the file record by record with ``mcap``'s stream reader, so a
file cut short (a run killed with SIGKILL, a full disk) gives everything up to the last
complete chunk, with ``complete`` False, instead of an error.
"""

import json
import pathlib
import struct
from dataclasses import dataclass, field

import numpy as np
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from cmmvib.cosim.errors import DataError

__all__ = ["LogData", "read_log", "decode_cdr_block"]


@dataclass
class LogData:
    """The content of a log.

    Attributes
    ----------
    signals : dict
        ``"slave.variable"`` -> ``(time_s, values)``, two float ndarrays.
    times_ns : dict
        ``"slave"`` -> int64 ndarray of the slave's communication points [ns].
    metadata : dict
        Metadata record name -> dict; ``cmmvib.run`` values that are JSON are decoded.
    units : dict
        ``"slave.variable"`` -> unit string.
    descriptions : dict
        ``"slave.variable"`` -> what the variable is (the slave's declaration; "" when it
        has none or the log predates descriptions).
    message_counts : dict
        Topic -> number of messages read.
    complete : bool
        False when the file ended early (no valid footer).
    """

    signals: dict = field(default_factory=dict)
    times_ns: dict = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)
    units: dict = field(default_factory=dict)
    descriptions: dict = field(default_factory=dict)
    message_counts: dict = field(default_factory=dict)
    complete: bool = True

    def signal(self, name):
        """``(time_s, values)`` of ``"slave.variable"``; DataError listing the names otherwise."""
        try:
            return self.signals[name]
        except KeyError:
            raise DataError(f"the log has no signal '{name}'; it has: {', '.join(sorted(self.signals))}",
                            column=name) from None


def _field_names(schema_text):
    names = []
    for line in schema_text.splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            kind, name = line.split()[:2]
            names.append((kind, name))
    return names


def decode_cdr_block(payload, fields):
    """Decode a CDR block written by :func:`cmmvib.cosim.mcaplog.encode_cdr_block`.

    Parameters
    ----------
    payload : bytes
        Message data.
    fields : list of (type, name)
        From the ``ros2msg`` schema (``int64[]`` or ``float64[]``).

    Returns
    -------
    dict
        Field name -> ndarray.
    """
    offset = 4
    out = {}
    for kind, name in fields:
        pad = (-(offset - 4)) % 4
        offset += pad
        (count,) = struct.unpack_from("<I", payload, offset)
        offset += 4
        offset += (-(offset - 4)) % 8 if count else 0
        dtype = "<i8" if kind.startswith("int64") else "<f8"
        out[name] = np.frombuffer(payload, dtype=dtype, count=count, offset=offset)
        offset += 8 * count
    return out


def _decode_channel(channel, schema, blocks):
    """``(time_ns, {name: values})`` of one channel of cmmvib signal blocks
    (CDR with a ``ros2msg`` schema of arrays, or JSON with a JSON schema); a channel of
    anything else raises ValueError, KeyError, OverflowError or struct.error."""
    if schema is None:  # (schema id 0, allowed in MCAP: a schemaless channel)
        raise ValueError("it has no schema")
    if channel.message_encoding == "cdr":
        fields = _field_names(schema.data.decode())
        if not fields or any(not kind.endswith("[]") for kind, _ in fields):
            raise ValueError("its schema is not a list of int64[]/float64[] arrays")
        decoded = [decode_cdr_block(b, fields) for b in blocks]
        names = [n for _, n in fields if n != "time_ns"]
    elif channel.message_encoding == "json":
        decoded = [json.loads(b) for b in blocks]
        names = [n for n in json.loads(schema.data)["properties"] if n != "time_ns"]
    else:
        raise ValueError("cmmvib writes only 'cdr' and 'json' channels")
    times = (np.concatenate([np.asarray(d["time_ns"], dtype=np.int64) for d in decoded])
             if decoded else np.zeros(0, dtype=np.int64))
    values = {name: (np.concatenate([np.asarray(d[name], dtype=float) for d in decoded])
                     if decoded else np.zeros(0)) for name in names}
    if any(len(v) != len(times) for v in values.values()):
        raise ValueError("its blocks hold arrays of other lengths than their time_ns")
    return times, values


def read_log(path):
    """Read an MCAP log written by a run.

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.mcap`` file.

    Returns
    -------
    LogData

    Raises
    ------
    DataError
        The file is missing or is not an MCAP file at all, or a channel does not hold
        cmmvib signal blocks (an MCAP file of another tool; the error's ``channel`` is its
        topic).
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise DataError("log file does not exist", file=path)
    schemas, channels, parts = {}, {}, {}
    result = LogData()
    complete = False
    with open(path, "rb") as stream:
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                    parts.setdefault(record.id, [])
                elif isinstance(record, Message):
                    parts.setdefault(record.channel_id, []).append(record.data)
                elif isinstance(record, Metadata):
                    result.metadata[record.name] = dict(record.metadata)
            complete = True
        except Exception as exc:  # noqa: BLE001 - a truncated file ends in any of several errors
            if not channels and not schemas:
                # (mcap's EndOfFile has no message, struct's says only 'unpack requires ...')
                detail = f"; {exc}" if str(exc) else ""
                raise DataError(f"not a readable MCAP file: no channel in its {path.stat().st_size} "
                                f"bytes (empty, cut short or not an MCAP log{detail}); give a log "
                                "written by cmmvib run", file=path) from None
    result.complete = complete and "cmmvib.status" in result.metadata
    run = result.metadata.get("cmmvib.run", {})
    for key, value in list(run.items()):
        try:
            run[key] = json.loads(value)
        except (TypeError, ValueError):
            pass
    for channel_id, channel in channels.items():
        schema = schemas.get(channel.schema_id)  # (None: a channel without a schema)
        slave = channel.topic.lstrip("/")
        blocks = parts.get(channel_id, [])
        result.message_counts[channel.topic] = len(blocks)
        try:
            times, values = _decode_channel(channel, schema, blocks)
        except (ValueError, KeyError, TypeError, IndexError, AttributeError, OverflowError,
                struct.error) as exc:
            schema_text = "no schema" if schema is None else f"schema '{schema.name}'"
            error = DataError(
                f"channel '{channel.topic}' (message encoding '{channel.message_encoding}', "
                f"{schema_text}) does not hold cmmvib signal blocks ({type(exc).__name__}: {exc}): "
                "give a log written by cmmvib run", file=path)
            error.channel = channel.topic  # (an MCAP file, but not a cmmvib log)
            raise error from None
        result.times_ns[slave] = times
        time_s = times * 1e-9
        units = json.loads(channel.metadata.get("units", "{}"))
        descriptions = json.loads(channel.metadata.get("descriptions", "{}"))
        for name, signal in values.items():
            result.signals[f"{slave}.{name}"] = (time_s, signal)
            result.units[f"{slave}.{name}"] = units.get(name, "")
            result.descriptions[f"{slave}.{name}"] = descriptions.get(name, "")
    return result
