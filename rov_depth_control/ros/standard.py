"""
The standard real-time driver: an rclpy timer, typed callbacks, an rclpy executor.

The same wiring as :class:`.real_time.RealTime` (``create_subscription``,
``create_publisher``, ``create_timer``) on rclpy's own machinery: each input
a typed subscription callback, the tick an rclpy timer, message objects
published, spun by ``rclpy.experimental.EventsExecutor`` (``executor`` =
``events``) or a SingleThreadedExecutor (``single``). The nodes' own loop is
the default because ``rov-depth bench --executors`` measured this path slower
(docs/benchmarks.md); it is here to measure it again.
"""

from __future__ import annotations

from functools import partial
import time
from typing import Callable, Optional

from .cpu_slice import request_cpu_slice
from .driver import Driver
from .loops import scheduled_ns
from .messages import make_msg, msg_type, read_msg
from .qos import CONTROL_QOS, STREAM_QOS
from .real_time import StampedPublisher
from ..core.schedule import NS


def make_executor(kind: str):
    """Return the rclpy executor ``kind`` names: ``events`` (rclpy's C++ one), ``single``."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor()


class StandardRealTime(Driver):
    """``on_tick(scheduled_ns)`` from an rclpy timer; ``handler`` from typed callbacks."""

    WAIT_PERIOD = 0.05  # [s] longest wait of one spin_once: how soon a signal ends the loop

    def __init__(self, node, cpu_slice_s: float = 0.0, executor_kind: str = 'events'):
        super().__init__(node)
        self._cpu_slice_s = cpu_slice_s
        self.executor_kind = executor_kind
        self.period_ns = 0
        self._on_tick: Optional[Callable[[int], None]] = None
        self._timer = None
        self._phase = None  # the one-shot timer that starts an aligned grid
        self._align_ns: Optional[int] = None

    def create_subscription(self, topic: str, handler, qos=CONTROL_QOS) -> None:
        """Subscribe ``topic``: ``handler(t_ns, value, received_ns)`` as each is dispatched."""
        self._node.create_subscription(msg_type(topic), topic, partial(_typed, topic, handler),
                                       qos)

    def create_publisher(self, topic: str, qos=STREAM_QOS) -> StampedPublisher:
        """Return the publisher of ``topic``: ``publish(t_ns, value)`` sends a message object."""
        return StampedPublisher(self._node.create_publisher(msg_type(topic), topic, qos),
                                make_msg)

    def create_timer(self, period_ns: int, on_tick: Callable[[int], None]) -> None:
        """Call ``on_tick(scheduled_ns)`` from an rclpy timer every ``period_ns``."""
        self.period_ns = int(period_ns)
        self._on_tick = on_tick
        self._keep_deadlines(self.period_ns)
        self._timer = self._node.create_timer(self.period_ns / NS, self._on_timer)

    def align(self, t_ns: int) -> None:
        """After the next tick, tick on the grid ``t_ns + n period`` (a new timer)."""
        self._align_ns = int(t_ns)

    def skip(self, t_ns: int, lost_ns: int) -> None:
        """Record ``lost_ns`` of the node's time skipped at ``t_ns`` (the deadline record)."""
        self.record.skip(t_ns, lost_ns)

    def _on_timer(self) -> None:
        now = time.time_ns()
        self._run(scheduled_ns(self._timer, self.period_ns, now), now)
        if self._align_ns is not None:
            period = self.period_ns
            now = time.time_ns()
            due = self._align_ns - (self._align_ns - now) // period * period  # first >= now
            self._align_ns = None
            self._node.destroy_timer(self._timer)
            self._phase = self._node.create_timer(
                max(due - now, 1000) / NS, partial(self._start_grid, due))

    def _start_grid(self, due: int) -> None:
        self._node.destroy_timer(self._phase)
        self._phase = None
        self._timer = self._node.create_timer(self.period_ns / NS, self._on_timer)
        self._run(due, time.time_ns())

    def _run(self, scheduled: int, now: int) -> None:
        self.record.tick(scheduled, now)
        if not self._held():
            self._on_tick(scheduled)

    def spin(self) -> None:
        """
        Spin the node on the executor ``executor_kind`` names until the context shuts down.

        ``spin_once`` in a loop, as ``rclpy.spin`` does: the EventsExecutor's own
        ``spin()`` (rclpy 7.1.5) holds the node process without dispatching
        anything, nor ending on SIGINT.
        """
        executor = make_executor(self.executor_kind)
        executor.add_node(self._node)
        if self._cpu_slice_s > 0:
            request_cpu_slice(self._cpu_slice_s)
        context = self._node.context
        while context.ok():
            executor.spin_once(timeout_sec=self.WAIT_PERIOD)


def _typed(topic: str, handler, msg) -> None:
    handler(*read_msg(topic, msg), time.time_ns())
