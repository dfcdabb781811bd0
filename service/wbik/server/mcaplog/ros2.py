"""ROS 2 channels beside the protobuf ones: ``std_msgs/msg/String`` in CDR, for what Foxglove reads as ROS.

Foxglove's (and Lichtblick's) URDF layer lists and subscribes a topic source only if its schema is
``std_msgs/String`` or ``std_msgs/msg/String``; MCAP lets such a channel (schema encoding
``ros2msg``, message encoding ``cdr``) live beside protobuf ones. ``/robot_description`` is one: the
URDF as a ROS 2 string, so a 3D panel's URDF layer finds it by topic.

:data:`ROS2_STRING` is the schema (:class:`RosSchema` is what :class:`~.writer.McapLog` takes
instead of a protobuf class); :func:`cdr_string` encodes and :func:`decode_cdr_string` decodes the
message (``string data``: the CDR encapsulation header, little endian, then the length with its
terminating NUL and the bytes); :class:`RosStringDecoderFactory` lets the ``mcap`` library's
readers decode it next to ``mcap_protobuf``'s factory.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from mcap.decoder import DecoderFactory

CDR_LE = b"\x00\x01\x00\x00"  # encapsulation: plain CDR, little endian, no options


@dataclass(frozen=True)
class RosSchema:
    """A ROS 2 message type as an MCAP schema: its name, its definition (``ros2msg`` text) and the
    encoding of its messages."""

    name: str
    definition: str
    encoding: str = "ros2msg"
    message_encoding: str = "cdr"


ROS2_STRING = RosSchema("std_msgs/msg/String", "string data")
# The names Foxglove's URDF layer accepts for a topic source (its URDF_TOPIC_SCHEMAS)
URDF_TOPIC_SCHEMAS = ("std_msgs/String", "std_msgs/msg/String")


@dataclass
class RosString:
    """A decoded ``std_msgs/msg/String``."""

    data: str


def cdr_string(text: str) -> bytes:
    """``std_msgs/msg/String`` with ``data`` = ``text``, CDR little endian."""
    raw = text.encode("utf-8") + b"\x00"
    return CDR_LE + struct.pack("<I", len(raw)) + raw


def decode_cdr_string(data: bytes) -> RosString:
    """The ``std_msgs/msg/String`` in ``data`` (CDR, either byte order); ValueError if it is not one."""
    if len(data) < 8 or data[0] != 0 or data[1] not in (0, 1):
        raise ValueError("not a CDR std_msgs/msg/String: bad encapsulation header")
    (n,) = struct.unpack("<I" if data[1] == 1 else ">I", data[4:8])
    if n < 1 or 8 + n > len(data) or data[8 + n - 1] != 0:
        raise ValueError("not a CDR std_msgs/msg/String: bad string length")
    return RosString(data[8:8 + n - 1].decode("utf-8"))


class RosStringDecoderFactory(DecoderFactory):
    """For ``mcap.reader.make_reader(..., decoder_factories=[...])``: decodes ``std_msgs/msg/String`` (cdr)."""

    def decoder_for(self, message_encoding, schema):
        if message_encoding == "cdr" and schema is not None and schema.name in URDF_TOPIC_SCHEMAS:
            return decode_cdr_string
        return None
