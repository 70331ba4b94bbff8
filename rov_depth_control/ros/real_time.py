"""
The real-time driver: a node's subscriptions, publishers and tick on its own loop.

A node wires itself through it as through rclpy's ``Node.create_*``:

* :meth:`RealTime.create_subscription`: ``handler(t_ns, value, received_ns)``
  gets each message, taken just before the node's tick (:meth:`RealTime.drain`);
* :meth:`RealTime.create_publisher`: ``publish(t_ns, value)`` sends CDR bytes;
* :meth:`RealTime.create_timer`: ``on_tick(scheduled_ns)`` every period on the
  wall clock; or :meth:`RealTime.create_trigger`: ``on_trigger(t_ns, value)``
  for each message of one topic (the estimator's tick is the thrust).

:meth:`RealTime.spin` (from :func:`.lifecycle.run`) is the tick's loop. Why
not rclpy's executor: it dispatches a message or a timer callback for
~0.5-0.6 ms of CPU here (a wait set rebuilt each time); a tick that needs only
the newest samples takes what queued since the last one instead (one raw take
per message, no wait set), and the loop keeps its own time
(benchmarks.md: the standard path, :mod:`.standard`, measured against this
one). The executor serves the rest of the node (parameters, services,
/clock) in the loop's slack. Under a plain executor (the in-process tests)
the same tick runs from an ordinary rclpy timer or subscription callback.
"""

from __future__ import annotations

import time
from typing import Any, Callable, List, Optional, Tuple

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.event_handler import SubscriptionEventCallbacks

from .cpu_slice import request_cpu_slice
from .driver import Driver
from .loops import DrainedGroup, GatedGroup, housekeep, received_ns, scheduled_ns
from .messages import msg_type
from .qos import CONTROL_QOS, STREAM_QOS
from .rclpy_private import SubscriptionWaitSet, take_raw
from .. import deadlines
from ..cdr import decode, encode
from ..core.params import ParameterError
from ..core.schedule import NS

Handler = Callable[[int, float, int], None]  # (t_ns, value, received_ns)
EXECUTORS = ('own_loop', 'events', 'single')


def real_time(node, cpu_slice_s: float = 0.0):
    """Return the real-time driver the node's ``executor`` parameter names."""
    kind = declare_executor(node)
    if kind == 'own_loop':
        return RealTime(node, cpu_slice_s)
    from .standard import StandardRealTime
    return StandardRealTime(node, cpu_slice_s, kind)


def declare_executor(node) -> str:
    """Declare the node's ``executor`` parameter (real time): its value, one of EXECUTORS."""
    value = node.declare_parameter('executor', EXECUTORS[0], ParameterDescriptor(
        type=ParameterType.PARAMETER_STRING, read_only=True,
        additional_constraints='one of ' + ', '.join(EXECUTORS),
        description="real-time: own_loop (the node's own loop, drained inputs, CDR bytes), "
                    "events (rclpy's EventsExecutor, a timer, typed callbacks and messages) "
                    'or single (the same on a SingleThreadedExecutor)')).value
    if value not in EXECUTORS:
        raise ParameterError(f"parameter 'executor' = {value!r} is not one of "
                             f"{', '.join(EXECUTORS)}")
    return value


class RealTime(Driver):
    """
    A tick every period on the wall clock, or per trigger message; its inputs taken first.

    The periodic loop sleeps to each deadline of the grid ``t_0 + n period``
    (system clock, as the node's ROS clock); a tick later than a whole period
    is not repeated: ``on_tick`` gets the latest scheduled time and catches
    up itself (the plant integrates the steps that fell due). :meth:`align`
    moves the grid to another phase (the plant's, to its world's t = 0).
    """

    HOUSEKEEPING_PERIOD = 0.1         # [s] wall, periodic loop
    HOUSEKEEPING_SLACK = 0.001        # [s] least time to the next tick for housekeeping
    TRIGGER_HOUSEKEEPING = 0.02       # [s] wall, triggered loop
    WAIT_PERIOD = 0.02                # [s] longest wait: how soon a signal ends the loop

    def __init__(self, node, cpu_slice_s: float = 0.0):
        super().__init__(node)
        self._cpu_slice_s = cpu_slice_s
        self._drained = DrainedGroup()  # the executor never dispatches these
        self._own = GatedGroup()        # the tick's timer or trigger: held while housekeeping
        self._subs: List[Tuple[Any, Handler]] = []
        self._on_tick: Optional[Callable[[int], None]] = None
        self.period_ns = 0
        self._timer = None
        self._align_ns: Optional[int] = None
        self._trigger: Optional[Tuple[Any, Callable[[int, float], None]]] = None
        self._received_ns = 0  # the arrival of the trigger being handled

    # -- wiring, as the node's constructor calls it ------------------------------------

    def create_subscription(self, topic: str, handler: Handler, qos=CONTROL_QOS) -> None:
        """Subscribe ``topic``: ``handler(t_ns, value, received_ns)`` before each tick."""
        # Raw, in a group the executor never runs: drain() takes the queue. No QoS
        # event handlers: in this group they would never run.
        sub = self._node.create_subscription(
            msg_type(topic), topic, _never_dispatched, qos, callback_group=self._drained,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False), raw=True)
        self._subs.append((sub, handler))

    def create_publisher(self, topic: str, qos=STREAM_QOS) -> StampedPublisher:
        """Return the publisher of ``topic``: ``publish(t_ns, value)`` sends CDR bytes."""
        return StampedPublisher(self._node.create_publisher(msg_type(topic), topic, qos),
                                encode)

    def create_timer(self, period_ns: int, on_tick: Callable[[int], None]) -> None:
        """Call ``on_tick(scheduled_ns)`` every ``period_ns`` of wall time, inputs drained."""
        self.period_ns = int(period_ns)
        self._on_tick = on_tick
        self._keep_deadlines(self.period_ns)
        # The tick under a plain executor; spin() cancels it and keeps the time itself.
        self._timer = self._node.create_timer(self.period_ns / NS, self._on_timer,
                                              callback_group=self._own)

    def create_trigger(self, topic: str, on_trigger: Callable[[int, float], None],
                       deadline_period_ns: int) -> None:
        """
        Call ``on_trigger(t_ns, value)`` for each message of ``topic``, inputs drained.

        A tick serving stamp t is due one ``deadline_period_ns`` after it: the
        node reports it done with :meth:`tick` (the deadline record).
        """
        self._keep_deadlines(deadline_period_ns)
        self._times = deadlines.ThreadTimes()  # the node's thread runs the loop too
        self._cpu, self._wait = self._times.read()
        sub = self._node.create_subscription(
            msg_type(topic), topic, self._on_trigger_msg, CONTROL_QOS,
            callback_group=self._own,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False), raw=True)
        self._trigger = (sub, on_trigger)

    # -- the tick ------------------------------------------------------------------------

    def drain(self) -> int:
        """Hand every queued input message to its handler, oldest first; returns how many."""
        return drain(self._subs)

    def _tick(self, scheduled: int) -> None:
        self.drain()
        if not self._held():
            self._on_tick(scheduled)

    def _triggered(self, data: bytes, arrived_ns: int) -> None:
        self._received_ns = arrived_ns
        self.drain()
        if not self._held():
            self._trigger[1](*decode(data))

    def _on_timer(self) -> None:  # under a plain executor
        now = time.time_ns()
        scheduled = scheduled_ns(self._timer, self.period_ns, now)
        self.record.tick(scheduled, now)
        self._tick(scheduled)

    def _on_trigger_msg(self, data: bytes) -> None:  # under a plain executor
        self._triggered(data, time.time_ns())

    def align(self, t_ns: int) -> None:
        """From the next tick on, tick on the grid ``t_ns + n period``."""
        self._align_ns = int(t_ns)

    def skip(self, t_ns: int, lost_ns: int) -> None:
        """Record ``lost_ns`` of the node's time skipped at ``t_ns`` (the deadline record)."""
        self.record.skip(t_ns, lost_ns)

    def tick(self, t_ns: int) -> None:
        """
        Record the triggered tick serving stamp ``t_ns`` as done now (from ``on_trigger``).

        The time its trigger arrived after the tick was due is its publisher's lateness.
        """
        now = time.time_ns()
        cpu, wait = self._times.read()
        arrived = min(max(0, self._received_ns - t_ns), now - t_ns)
        self.record.tick(t_ns, now, wait - self._wait, cpu - self._cpu, arrived)
        self._cpu, self._wait = cpu, wait

    # -- the loop --------------------------------------------------------------------

    def spin(self, executor=None) -> None:
        """Run the node's tick until its context shuts down; the executor in the slack."""
        if executor is None:
            import rclpy
            executor = rclpy.get_global_executor()
            executor.add_node(self._node)
        if self._cpu_slice_s > 0:
            log = self._node.get_logger()
            if request_cpu_slice(self._cpu_slice_s):
                log.info(f'cpu_slice: requested {self._cpu_slice_s * 1e3:g} ms slices of the '
                         'Linux scheduler for this loop')
            else:
                log.warning('cpu_slice: the scheduler refused a custom slice: default one')
        if self._trigger is not None:
            self._spin_triggered(executor)
        else:
            self._spin_periodic(executor)

    def _spin_periodic(self, executor) -> None:
        context = self._node.context
        self._timer.cancel()  # this loop keeps the time now
        period = self.period_ns
        due = time.time_ns()
        housekeeping_ns = 0
        times = deadlines.ThreadTimes()  # made on the loop's thread
        cpu, wait = times.read()
        while context.ok():
            now = time.time_ns()
            if now >= due:
                cpu_prev, wait_prev = cpu, wait
                cpu, wait = times.read()
                self.record.tick(due, now, wait - wait_prev, cpu - cpu_prev)
                late = (now - due) // period  # whole periods missed: not repeated
                due += late * period
                self._tick(due)
                due += period
                if self._align_ns is not None:  # the first grid point not before the next
                    due = self._align_ns - (self._align_ns - due) // period * period
                    self._align_ns = None
                now = time.time_ns()
            if now >= housekeeping_ns and due - now > self.HOUSEKEEPING_SLACK * NS:
                housekeep(executor, self._own)
                times.refresh()
                housekeeping_ns = now + int(self.HOUSEKEEPING_PERIOD * NS)
                now = time.time_ns()
            if due > now:
                time.sleep((due - now) / NS)

    def _spin_triggered(self, executor) -> None:
        context = self._node.context
        sub = self._trigger[0]
        timeout_ns = int(self.WAIT_PERIOD * NS)
        housekeeping_ns = 0
        with SubscriptionWaitSet(context, [sub]) as wait_set:
            while context.ok():
                for data, info in take_raw(sub):
                    self._triggered(data, received_ns(info))
                now = time.monotonic_ns()
                if now >= housekeeping_ns:
                    housekeep(executor, self._own)
                    self._times.refresh()
                    housekeeping_ns = now + int(self.TRIGGER_HOUSEKEEPING * NS)
                wait_set.wait([sub], timeout_ns)


class StampedPublisher:
    """
    A publisher of one stamped stream: ``publish(t_ns, value)``.

    ``build(topic, t_ns, value)`` makes what is sent: CDR bytes
    (``cdr.encode``) on the own loops, a message object on the standard path
    (:mod:`.standard`).
    """

    def __init__(self, publisher, build):
        self.publisher = publisher
        self.topic_name = publisher.topic_name
        self._publish = publisher.publish
        self._build = build

    def publish(self, t_ns: int, value: float) -> None:
        self._publish(self._build(self.topic_name, t_ns, value))

    def get_subscription_count(self) -> int:
        return self.publisher.get_subscription_count()


def drain(subs: List[Tuple[Any, Handler]]) -> int:
    """Take every message queued on each subscription raw, decode it, hand it on; how many."""
    n = 0
    for sub, handler in subs:
        for data, info in take_raw(sub):
            handler(*decode(data), received_ns(info))
            n += 1
    return n


def _never_dispatched(msg) -> None:
    raise AssertionError('a drained subscription was dispatched')
