"""CDR bytes of the graph's stamped messages, built and read with ``struct`` (no ROS import).

The nodes publish and take these bytes raw (nodes/common.py re-exports them);
the orchestrator's probe reads them too. Equal to what rclpy would serialize
(test/test_codec.py).
"""

from __future__ import annotations

import struct
from typing import Dict, Tuple

from . import topics
from .core.schedule import NS

_CDR_LE = b'\x00\x01\x00\x00'  # encapsulation header: little-endian CDR, no options


class StampedCodec:
    """Serialized (CDR) form of a topic's message: a header and a few doubles.

    Every stamped topic of the graph is ``std_msgs/Header`` followed by 3
    (PointStamped) or 6 (Twist/Accel/WrenchStamped) float64, the value being the
    third (``.z`` of the first vector). Building or reading those bytes with
    ``struct`` takes ~1.3 us here; building a message object and serializing
    it ~40 us, which at 500 Hz on five topics is most of a lockstep step. The
    bytes are what rclpy would publish (tested), padding zeroed; :meth:`decode`
    reads any frame_id and either byte order.
    """

    _ENCAPSULATION = {0: '>', 1: '<'}  # CDR_BE, CDR_LE (second byte of the header)

    def __init__(self, topic: str):
        self.topic = topic
        self.n_doubles = 3 if topics.GRAPH_TOPICS[topic][0].endswith('/PointStamped') else 6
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
        order = cls._ENCAPSULATION.get(data[1]) if len(data) >= 16 else None
        if order is None:
            raise ValueError('not a CDR-encoded message')
        try:
            sec, nanosec, n = struct.unpack_from(order + 'iII', data, 4)
            offset = 4 + 12 + n
            offset += -(offset - 4) % 8
            (value,) = struct.unpack_from(order + 'd', data, offset + 16)
        except struct.error:
            raise ValueError('not a CDR-encoded message (truncated)') from None
        return sec * NS + nanosec, value


_CODECS: Dict[str, StampedCodec] = {}


def encode(topic: str, t_ns: int, value: float) -> bytes:
    """The bytes of ``topic``'s message stamped ``t_ns`` carrying ``value`` (publish raw)."""
    codec = _CODECS.get(topic)
    if codec is None:
        codec = _CODECS[topic] = StampedCodec(topic)
    return codec.encode(t_ns, value)


decode = StampedCodec.decode


def encode_clock(t_ns: int) -> bytes:
    """Serialized rosgraph_msgs/Clock of ``t_ns``."""
    sec, nanosec = divmod(t_ns, NS)
    return _CDR_LE + struct.pack('<iI', sec, nanosec)
