"""
CDR bytes of the graph's messages, built and read with ``struct`` (no ROS import).

The one codec of the package: the nodes publish and take these bytes raw, the
orchestrator's probe, the bag writer and the bag reader read them. Equal to
what rclpy would serialize (test/unit/test_codec.py).

Layout (classic CDR): a 4-byte encapsulation header (its second byte 0 for big
endian, 1 for little endian), then the fields aligned relative to the end of
that header. ``std_msgs/Header`` is ``int32 sec, uint32 nanosec`` and the
``frame_id`` string (``uint32`` length with the NUL, the bytes, the NUL).
"""

from __future__ import annotations

import struct
from typing import Dict, Optional, Tuple

from . import topics
from .core.schedule import NS

_CDR_LE = b'\x00\x01\x00\x00'  # encapsulation header: little-endian CDR, no options
_ORDER = {0: '>', 1: '<'}  # CDR_BE, CDR_LE (second byte of the encapsulation header)
_STAMP = {k: struct.Struct(o + 'iI') for k, o in _ORDER.items()}
_HEAD = {k: struct.Struct(o + 'iII') for k, o in _ORDER.items()}
_F64 = {k: struct.Struct(o + 'd') for k, o in _ORDER.items()}
_U32 = {k: struct.Struct(o + 'I') for k, o in _ORDER.items()}


def header_stamp_ns(data: bytes) -> Optional[int]:
    """
    Return ``header.stamp`` [ns] of a message whose first field is a Header.

    None if the bytes are not CDR.
    """
    if len(data) < 12 or data[0] != 0 or data[1] > 1:
        return None
    sec, nanosec = _STAMP[data[1]].unpack_from(data, 4)
    return sec * NS + nanosec


def decode_stamped(data: bytes, n_doubles: int, index: int) -> Optional[Tuple[int, float]]:
    """
    Return (stamp [ns], float64 number ``index``) of a stamped message.

    The message is a Header followed by exactly ``n_doubles`` float64; None unless the bytes have
    exactly that layout.
    """
    if len(data) < 16 or data[0] != 0 or data[1] > 1:
        return None
    kind = data[1]
    sec, nanosec, length = _HEAD[kind].unpack_from(data, 4)
    end = 16 + length
    if length == 0 or end > len(data) or data[end - 1] != 0:
        return None
    start = 4 + ((end - 4 + 7) & ~7)
    if not 0 <= len(data) - (start + 8 * n_doubles) < 4:  # rmw may pad the end to 4
        return None
    return sec * NS + nanosec, _F64[kind].unpack_from(data, start + 8 * index)[0]


def decode_string(data: bytes) -> str:
    """Return the text of a serialized std_msgs/String."""
    if len(data) < 8 or data[1] > 1:
        raise ValueError('not a CDR-encoded message')
    n = _U32[data[1]].unpack_from(data, 4)[0]
    return data[8:8 + max(0, n - 1)].decode('utf-8', 'replace')


class StampedCodec:
    """
    Serialized (CDR) form of a topic's message: a header and a few doubles.

    Every stamped topic of the graph is ``std_msgs/Header`` followed by 3
    (PointStamped) or 6 (Twist/Accel/WrenchStamped) float64, the value being the
    third (``.z`` of the first vector). Building or reading those bytes with
    ``struct`` takes ~1.3 us here; building a message object and serializing
    it ~40 us, which at 500 Hz on five topics is most of a lockstep step. The
    bytes are what rclpy would publish (tested), padding zeroed; :meth:`decode`
    reads any frame_id and either byte order.
    """

    def __init__(self, topic: str):
        self.topic = topic
        self.n_doubles = 3 if topics.STAMPED_TOPICS[topic][0].endswith('/PointStamped') else 6
        frame = topics.frame_id(topic).encode() + b'\0'
        # CDR aligns relative to the payload, after the 4-byte encapsulation header.
        payload = 12 + len(frame)
        pad = -payload % 8
        self._pack = struct.Struct(f'<iII{len(frame)}s{pad}x{self.n_doubles}d').pack
        self._frame = frame
        self._zeros = (0.0,) * (self.n_doubles - 3)

    def encode(self, t_ns: int, value: float) -> bytes:
        sec, nanosec = divmod(t_ns, NS)
        return _CDR_LE + self._pack(sec, nanosec, len(self._frame), self._frame,
                                    0.0, 0.0, value, *self._zeros)

    @classmethod
    def decode(cls, data: bytes) -> Tuple[int, float]:
        """(stamp [ns], value) of serialized bytes of any of the graph's stamped types."""
        if len(data) < 16 or data[1] > 1:
            raise ValueError('not a CDR-encoded message')
        kind = data[1]
        try:
            sec, nanosec, n = _HEAD[kind].unpack_from(data, 4)
            offset = 4 + 12 + n
            offset += -(offset - 4) % 8
            (value,) = _F64[kind].unpack_from(data, offset + 16)
        except struct.error:
            raise ValueError('not a CDR-encoded message (truncated)') from None
        return sec * NS + nanosec, value


_CODECS: Dict[str, StampedCodec] = {}


def encode(topic: str, t_ns: int, value: float) -> bytes:
    """
    Return the bytes of ``topic``'s message stamped ``t_ns`` carrying ``value``.

    For publishing raw.
    """
    codec = _CODECS.get(topic)
    if codec is None:
        codec = _CODECS[topic] = StampedCodec(topic)
    return codec.encode(t_ns, value)


decode = StampedCodec.decode


def encode_clock(t_ns: int) -> bytes:
    """Return the serialized rosgraph_msgs/Clock of ``t_ns``."""
    sec, nanosec = divmod(t_ns, NS)
    return _CDR_LE + struct.pack('<iI', sec, nanosec)
