"""
Live node: the graph's topics over the Foxglove WebSocket protocol, for the Foxglove app.

``ros2 run rov_depth_control live --ros-args -p port:=8765`` (or ``rov-depth sil
--live``, or the launch argument ``live:=true``) serves every recorded topic
(``topics.RECORDED_TOPICS``) on ``ws://host:port`` with a Foxglove SDK server:
one channel per topic, encoding ``cdr``, its schema the ROS 2 message
definition the bags store (``ros2msg``), so the app decodes it as it decodes
foxglove_bridge's. The bytes forwarded are the serialized messages as received,
never decoded here; each one's log time is its receive time (the middleware's),
or ROS time under ``use_sim_time``, as the recorder stamps the bag.

It must not disturb the graph it watches. The streams are subscribed best
effort (the publishers neither resend to it nor wait for its acknowledgements;
a message it misses is a gap on the screen, not a retransmission in the loop),
the latched statuses reliable and transient local like their publishers (the
mode in effect when it starts is shown at once). A timer takes every queued
message every ``drain_period``, as the recorder does (the executor dispatches
none of them one by one), and a topic no client subscribes to is not taken at
all. A client that subscribes to a latched topic is sent its last message.
The process runs at niceness :data:`NICE` (its threads inherit it): on a busy
machine the control loops get the CPU first, and the picture lags instead.

Parameters: ``host`` (default 127.0.0.1: this machine only), ``port`` (8765,
the app's default; 0: a free one), ``drain_period`` [s]. Exit codes: 0 stopped
by a signal; 1 the server could not start (the port is taken); 2 bad parameters.
"""

from __future__ import annotations

from functools import partial
import math
import os
import threading
from typing import Dict, Optional

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .. import live, topics
from ..core.params import ParameterError
from ..ros.lifecycle import run
from ..ros.loops import DrainedGroup
from ..ros.rclpy_private import take_raw

# The streams: best effort, the newest 2 s of the 500 Hz depth: a node the scheduler
# held back (NICE) catches up on what is queued rather than dropping it.
LIVE_STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                             reliability=ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.VOLATILE)
# The latched statuses: reliable and transient local, or the publisher's history is
# not sent; the newest few (a status changes at most once per control tick).
LIVE_LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                              reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.TRANSIENT_LOCAL)
DEFAULT_DRAIN_PERIOD = 0.02
# The lowest priority of the fair scheduler (its weight 15 against a nice-0 thread's 1024):
# the node runs when the loops leave a CPU free, as they do between their ticks.
NICE = 19


class LiveServerError(RuntimeError):
    """The WebSocket server could not start; one line."""


class Live(Node):
    """Serves the graph's topics to Foxglove clients on ``ws://host:port``."""

    def __init__(self, **kwargs):
        super().__init__('live', **kwargs)
        host = self.declare_parameter(
            'host', live.DEFAULT_HOST,
            ParameterDescriptor(description='address the WebSocket server listens on '
                                '(127.0.0.1: this machine only; 0.0.0.0: every interface)')
        ).value
        port = self.declare_parameter(
            'port', live.DEFAULT_PORT,
            ParameterDescriptor(description='its TCP port (0: a free one)')).value
        drain = self.declare_parameter(
            'drain_period', DEFAULT_DRAIN_PERIOD,
            ParameterDescriptor(description='take the queued messages every this long [s]')
        ).value
        if not 0 <= port <= 65535:
            raise ParameterError(f"parameter 'port': {port} is not in 0-65535")
        if not (math.isfinite(drain) and 0 < drain <= 1):
            raise ParameterError(f"parameter 'drain_period': {drain:g} is not in (0, 1] s")
        self.driver = None  # rclpy.spin: the drain timer is all it runs
        self.failed = False
        self._last: Dict[str, bytes] = {}  # the latched topics' last message
        self._lock = threading.Lock()  # _last: the server's thread reads it on a subscribe
        self.server = None
        self._start_server(host, port)
        group = DrainedGroup()
        self._subs = {
            spec.topic: self.create_subscription(
                topics.message_class(spec.schema_name), spec.topic,
                partial(self._forward, spec.topic),
                LIVE_LATCHED_QOS if spec.topic in topics.LATCHED_TOPICS else LIVE_STREAM_QOS,
                raw=True, callback_group=group,
                event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
            for spec in self.specs}
        # Steady clock: under use_sim_time a paused simulation must not stop the forwarding.
        self._timer = self.create_timer(drain, self.drain,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(live.CONNECT_LINE.format(host=host, port=self.server.port)
                               + f' ({len(self.specs)} topics)')

    def _start_server(self, host: str, port: int) -> None:
        import foxglove
        from foxglove.websocket import ServerListener

        class Listener(ServerListener):
            """The server's callbacks (on its own thread): a subscription to a latched topic."""

            def on_subscribe(listener, client, channel) -> None:  # noqa: N805
                self.on_subscribe(channel.topic)

        self.specs = live.channels()
        self.fox_context = foxglove.Context()  # this node's channels only
        self.channels = {
            spec.topic: foxglove.Channel(
                spec.topic, message_encoding=live.MESSAGE_ENCODING, context=self.fox_context,
                schema=foxglove.Schema(name=spec.schema_name, encoding=spec.schema_encoding,
                                       data=spec.schema.encode('utf-8')))
            for spec in self.specs}
        try:
            self.server = foxglove.start_server(name='rov_depth_control', host=host, port=port,
                                                context=self.fox_context,
                                                server_listener=Listener())
        except Exception as exc:  # the SDK's error type is not public: say what it says
            raise LiveServerError(f'cannot serve ws://{host}:{port}: {exc}') from None

    def on_subscribe(self, topic: str) -> None:
        """Send a latched topic's last message again: a client has just subscribed to it."""
        with self._lock:
            data = self._last.get(topic)
        if data is not None:
            self.channels[topic].log(data, log_time=self._now())

    # -- forwarding

    def _now(self) -> int:
        return self.get_clock().now().nanoseconds

    def drain(self) -> int:
        """Forward every message queued on a subscription a client wants; returns how many."""
        n = 0
        sim = self.get_clock().ros_time_is_active
        for topic, sub in self._subs.items():
            latched = topic in topics.LATCHED_TOPICS
            if not latched and not self.channels[topic].has_sinks():
                continue
            for data, info in take_raw(sub):
                self._forward(topic, data, info, None if sim else info.get('received_timestamp'))
                n += 1
        return n

    def _forward(self, topic: str, data: bytes, info: dict,
                 log_time: Optional[int] = None) -> None:
        if topic in topics.LATCHED_TOPICS:
            with self._lock:
                self._last[topic] = data
        self.channels[topic].log(data, log_time=log_time or self._now())

    def destroy_node(self) -> None:
        if self.server is not None:
            self.server.stop()
            self.server = None
        super().destroy_node()


def main(args=None):
    # Before rclpy and the server start their threads, which inherit it.
    os.nice(NICE)
    return run(Live, args, 'live', fatal=(LiveServerError,))


if __name__ == '__main__':
    raise SystemExit(main())
