"""The struct codec of the graph's messages (cdr.py) against rclpy's own serialization."""

from __future__ import annotations

import math
import struct

import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock

from rov_depth_control import cdr, topics
from rov_depth_control.ros.messages import make_msg, msg_type, ns_to_stamp

STAMPS_VALUES = [(0, 0.0), (12 * 10**9 + 345, -0.125), (2**31 * 10**9 - 1, 1e300),
                 (5, math.inf), (7 * 10**9, -math.inf)]


@pytest.mark.parametrize('topic', sorted(topics.GRAPH_TOPICS))
@pytest.mark.parametrize('t_ns,value', STAMPS_VALUES)
def test_encode_is_the_message_rclpy_would_send(topic, t_ns, value):
    data = cdr.encode(topic, t_ns, value)
    reference = serialize_message(make_msg(topic, t_ns, value))
    # Same layout and length; padding bytes are unspecified in CDR (rclpy leaves
    # garbage there), so compare what a subscriber reads, every field of it.
    assert len(data) == len(reference)
    msg = deserialize_message(data, msg_type(topic))
    assert msg == make_msg(topic, t_ns, value)
    assert cdr.decode(reference) == (t_ns, value)


def test_decode_reads_nan_any_frame_and_big_endian():
    msg = make_msg(topics.THRUST, 3 * 10**9 + 7, math.nan)
    msg.header.frame_id = 'a_much_longer_frame_id_of_a_real_vehicle'
    t_ns, value = cdr.decode(serialize_message(msg))
    assert t_ns == 3 * 10**9 + 7 and math.isnan(value)
    # Big-endian CDR (another middleware may send it): header, frame, padding, doubles.
    frame = b'frd\0'
    body = struct.pack('>iII', 4, 9, len(frame)) + frame
    body += b'\0' * (-len(body) % 8) + struct.pack('>6d', 1.0, 2.0, -3.5, 0, 0, 0)
    assert cdr.decode(b'\x00\x00\x00\x00' + body) == (4 * 10**9 + 9, -3.5)


@pytest.mark.parametrize('data', [b'', b'\x00\x01\x00', b'\x00\x07' + b'\x00' * 40,
                                  b'\x00\x01\x00\x00' + struct.pack('<iII', 1, 2, 64) + b'x' * 30])
def test_decode_refuses_what_is_not_cdr(data):
    with pytest.raises(ValueError, match='not a CDR-encoded message'):
        cdr.decode(data)


def test_encode_clock():
    for t_ns in (0, 5, 40 * 10**9 - 2_000_000):
        assert cdr.encode_clock(t_ns) == serialize_message(
            Clock(clock=ns_to_stamp(t_ns)))
