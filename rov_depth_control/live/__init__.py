"""
The graph live over the Foxglove WebSocket protocol (no ROS import here).

The ``live`` node (:mod:`rov_depth_control.nodes.live`) forwards the graph's
topics, as the CDR bytes it receives, to channels of a Foxglove SDK server,
each with its ROS 2 message definition as the bags store it
(:func:`channels`). :mod:`.client` is a small client of that protocol, for
the tests and ``rov-depth bench --live``. The Foxglove layout of Figure 3
ships in ``data/foxglove_layout.json`` (:data:`LAYOUT_PATH`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, NamedTuple, Optional, Tuple

from .. import topics

DEFAULT_HOST = '127.0.0.1'
DEFAULT_PORT = 8765
DEFAULT_ADDRESS = f'{DEFAULT_HOST}:{DEFAULT_PORT}'
# The protocol's message encoding and schema encoding of ROS 2 messages, as
# foxglove_bridge advertises them.
MESSAGE_ENCODING = 'cdr'
SCHEMA_ENCODING = 'ros2msg'
LAYOUT_PATH = Path(__file__).resolve().parent.parent / 'data' / 'foxglove_layout.json'
# The line the node logs once it listens; ``rov-depth sil --live`` prints the same.
CONNECT_LINE = 'live: open ws://{host}:{port} in Foxglove (Open connection, Foxglove WebSocket)'


class ChannelSpec(NamedTuple):
    """A channel the live server advertises: one topic of the graph."""

    topic: str
    schema_name: str  # the ROS type, e.g. 'geometry_msgs/msg/PointStamped'
    schema_encoding: str
    schema: str  # the complete message definition, as in the bags


def channels(wanted: Optional[Mapping[str, str]] = None) -> Tuple[ChannelSpec, ...]:
    """
    Return the channels of ``wanted`` (topic -> ROS type; default every recorded topic).

    The schemas are the bag writer's (:func:`..bag.definitions.message_definition`), so
    Foxglove decodes the live messages as it decodes a bag's.
    """
    from ..bag.definitions import message_definition

    out = []
    for topic, type_name in (wanted or topics.RECORDED_TOPICS).items():
        encoding, text = message_definition(type_name)
        out.append(ChannelSpec(topic, type_name, encoding or SCHEMA_ENCODING, text))
    return tuple(out)


def parse_address(text: str) -> Tuple[str, int]:
    """
    Return (host, port) of ``HOST:PORT``, ``HOST`` or ``:PORT``; raise ValueError.

    The defaults fill what is left out: 127.0.0.1 and 8765. Port 0 asks the system
    for a free one.
    """
    host, sep, port = text.strip().rpartition(':')
    if not sep:
        host, port = port, ''
    host = host.strip('[]') or DEFAULT_HOST
    try:
        number = int(port) if port else DEFAULT_PORT
    except ValueError:
        raise ValueError(f'{text!r} is not HOST:PORT (port {port!r} is not a number)') from None
    if not 0 <= number <= 65535:
        raise ValueError(f'{text!r} is not HOST:PORT (port {number} out of 0-65535)')
    return host, number
