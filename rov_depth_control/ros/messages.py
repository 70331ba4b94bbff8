"""
The graph's messages and the core's numbers: stamps, message classes, stamped values.

Every stream of the graph is a stamped message carrying one float in a field
named by :data:`rov_depth_control.topics.STAMPED_TOPICS`. On their own loops the
nodes send and take them as CDR bytes (:mod:`rov_depth_control.cdr`); the
message objects below serve the standard path (:class:`.standard.StandardRealTime`)
and the tests and tools that want rclpy messages.
"""

from __future__ import annotations

from typing import Tuple

from builtin_interfaces.msg import Time

from ..core.schedule import NS
from ..topics import frame_id, message_class, STAMPED_TOPICS


def stamp_to_ns(stamp: Time) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return stamp.sec * NS + stamp.nanosec


def ns_to_stamp(t_ns: int) -> Time:
    """Integer nanoseconds (>= 0) -> builtin_interfaces/Time."""
    sec, nanosec = divmod(int(t_ns), NS)
    return Time(sec=sec, nanosec=nanosec)


def msg_type(topic: str) -> type:
    """Return the message class of a topic of the graph."""
    return message_class(STAMPED_TOPICS[topic][0])


def make_msg(topic: str, t_ns: int, value: float):
    """Return a stamped message of ``topic`` carrying ``value`` in the topic's value field."""
    msg = msg_type(topic)()
    msg.header.stamp = ns_to_stamp(t_ns)
    msg.header.frame_id = frame_id(topic)
    *path, leaf = STAMPED_TOPICS[topic][1].split('.')
    obj = msg
    for part in path:
        obj = getattr(obj, part)
    setattr(obj, leaf, float(value))
    return msg


def read_msg(topic: str, msg) -> Tuple[int, float]:
    """(stamp [ns], value) of a message of ``topic``."""
    obj = msg
    for part in STAMPED_TOPICS[topic][1].split('.'):
        obj = getattr(obj, part)
    return stamp_to_ns(msg.header.stamp), float(obj)
