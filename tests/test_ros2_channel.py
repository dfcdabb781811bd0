"""The ROS 2 channel of the log: std_msgs/msg/String in CDR, byte for byte as ROS 2 and Foxglove write it."""

from __future__ import annotations

import pytest
from hypothesis import given, strategies as st

from wbik.server.mcaplog.ros2 import cdr_string, decode_cdr_string


def test_the_bytes_are_cdr_little_endian_with_the_length_and_its_nul():
    assert cdr_string("go1") == b"\x00\x01\x00\x00" + b"\x04\x00\x00\x00" + b"go1\x00"
    assert cdr_string("") == b"\x00\x01\x00\x00\x01\x00\x00\x00\x00"


def test_big_endian_is_read_too_and_a_bad_header_or_length_refused():
    assert decode_cdr_string(b"\x00\x00\x00\x00\x00\x00\x00\x03ab\x00").data == "ab"
    for bad in (b"", b"\x01\x01\x00\x00\x01\x00\x00\x00\x00", b"\x00\x01\x00\x00\x09\x00\x00\x00ab\x00",
                b"\x00\x01\x00\x00\x02\x00\x00\x00ab"):
        with pytest.raises(ValueError):
            decode_cdr_string(bad)


@given(st.text())
def test_any_text_round_trips(text):
    assert decode_cdr_string(cdr_string(text)).data == text
