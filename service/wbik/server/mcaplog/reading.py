"""Reading wbik logs back: every message with its channel and schema, tolerant of a torn tail.

:func:`read_log` streams the records in file order (no index needed, so an unfinished or
recovered file reads the same way) and decodes nothing; :func:`decoder_for` builds a message class
from the schema embedded in the file (the FileDescriptorSet), so the reader needs no generated code.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from .ros2 import URDF_TOPIC_SCHEMAS, decode_cdr_string


@dataclass
class LogMessage:
    topic: str
    schema: str            # protobuf full name, e.g. "wbik.v1.SolveRequest" (or "std_msgs/msg/String")
    log_time: int          # ns
    publish_time: int      # ns
    sequence: int
    data: bytes


@dataclass
class LogContents:
    path: Path
    messages: list[LogMessage] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    schemas: dict[str, bytes] = field(default_factory=dict)   # name -> FileDescriptorSet bytes
    channels: dict[str, str] = field(default_factory=dict)    # topic -> schema name
    complete: bool = True                                     # False: reading stopped at a torn tail
    error: str = ""


def read_log(path: str | Path) -> LogContents:
    path = Path(path)
    out = LogContents(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, tuple[str, str]] = {}
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                    out.schemas[rec.name] = rec.data
                elif isinstance(rec, Channel):
                    name = schemas[rec.schema_id].name if rec.schema_id in schemas else ""
                    channels[rec.id] = (rec.topic, name)
                    out.channels[rec.topic] = name
                elif isinstance(rec, Message):
                    topic, name = channels.get(rec.channel_id, ("?", ""))
                    out.messages.append(LogMessage(topic, name, rec.log_time, rec.publish_time, rec.sequence, rec.data))
                elif isinstance(rec, Metadata):
                    out.metadata[rec.name] = dict(rec.metadata)
        except Exception as exc:  # a torn tail: keep what was complete
            out.complete = False
            out.error = f"{type(exc).__name__}: {exc}"
    return out


class _RosStringClass:
    """``FromString`` for the log's one ROS 2 schema, ``std_msgs/msg/String`` in CDR (ros2.py)."""

    FromString = staticmethod(decode_cdr_string)


def decoder_for(schema_name: str, fds_bytes: bytes) -> Any:
    """The message class for ``schema_name`` built from its embedded FileDescriptorSet (for
    ``std_msgs/msg/String``, the ROS 2 channel beside them, a decoder of its CDR)."""
    if schema_name in URDF_TOPIC_SCHEMAS:
        return _RosStringClass
    fds = descriptor_pb2.FileDescriptorSet.FromString(fds_bytes)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def decode_all(contents: LogContents) -> Iterator[tuple[LogMessage, Any]]:
    """Every message decoded with the schema embedded in the log itself."""
    classes = {name: decoder_for(name, data) for name, data in contents.schemas.items()}
    for m in contents.messages:
        yield m, classes[m.schema].FromString(m.data)
