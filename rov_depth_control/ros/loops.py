"""
A node's own loops, beside rclpy's executor: the drained inputs and the two loops.

rclpy dispatches a message or a timer callback for ~0.5-0.6 ms of CPU here
(a wait set rebuilt each time): the control loops take their inputs and keep
their time themselves, and give the executor the rest of the node (timers,
services, parameters, /clock) in their slack (:func:`housekeep`).

* :class:`DrainedInputs`: subscriptions read only when a tick takes them;
* :class:`PeriodicLoop`: a fixed-rate tick on the wall clock (real time);
* :class:`InputLoop`: a step per message (lockstep; the real-time estimator).

Under a plain executor (in-process tests) the loops run as an ordinary timer
or subscription callbacks with the same handlers, so both give the same steps.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path
import time
from typing import Any, Callable, Dict, Iterable, List, Optional, Tuple

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.callback_groups import CallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks

from .cpu_slice import request_cpu_slice
from .messages import msg_type
from .rclpy_private import SubscriptionWaitSet, take_raw
from .. import deadlines
from ..cdr import decode
from ..core.schedule import NS


class DrainedGroup(CallbackGroup):
    """A callback group whose entities an executor never waits on nor runs."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


class GatedGroup(DrainedGroup):
    """A callback group the executor waits on and runs only while ``is_open``."""

    is_open = True

    def can_execute(self, entity) -> bool:
        return self.is_open

    def beginning_execution(self, entity) -> bool:
        return self.is_open


class DrainedInputs:
    """
    Subscriptions the executor does not dispatch: their queues are taken on demand.

    rclpy dispatches a message for ~0.6 ms of CPU (a wait set rebuilt each time);
    a control loop that only needs the newest samples at its own tick takes what
    queued since the last one instead (one raw take per message, no wait set).
    ``handler(t_ns, value, received_ns)`` gets each message in arrival order per
    topic; ``received_ns`` is the middleware's reception time (system clock), as
    for every input of every driver (:func:`received_ns`).
    """

    def __init__(self, node, qos, inputs=()):
        self._node = node
        self._qos = qos
        self._group = DrainedGroup()
        self._subs: List[Tuple[Any, Callable[[int, float, int], None]]] = []
        for args in inputs:  # (topic, handler[, qos]), as add() takes them
            self.add(*args)

    def add(self, topic: str, handler: Callable[[int, float, int], None], qos=None) -> None:
        """Subscribe ``topic`` (with ``qos``, the loop's by default) for ``handler``."""
        # No QoS event handlers: in this group they would never run.
        sub = self._node.create_subscription(
            msg_type(topic), topic, _never_dispatched, qos or self._qos,
            callback_group=self._group,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False), raw=True)
        self._subs.append((sub, handler))

    def drain(self) -> int:
        """Hand every queued message to its handler; returns how many."""
        n = 0
        for sub, handler in self._subs:
            for data, info in take_raw(sub):
                handler(*decode(data), received_ns(info))
                n += 1
        return n


def received_ns(info: dict) -> int:
    """
    Return a message's arrival [ns, system clock]: the middleware's, or now if it has none.

    Every input handler of every driver gets it as its third argument:
    ``handler(t_ns, value, received_ns)``.
    """
    return info.get('received_timestamp') or time.time_ns()


def _never_dispatched(msg) -> None:
    raise AssertionError('a drained subscription was dispatched')


def housekeep(executor, own: GatedGroup) -> None:
    """
    Run one ``spin_once`` of the executor for the rest of the node.

    The rest: timers, services, parameters, /clock; the loop's ``own`` callbacks
    are held back meanwhile.
    """
    own.is_open = False
    try:
        executor.spin_once(timeout_sec=0)
    finally:
        own.is_open = True


def scheduled_ns(timer, period_ns: int, now: int) -> int:
    """Return when the rclpy timer's tick running at ``now`` was due: next call less a period."""
    until_next = timer.time_until_next_call()
    if until_next is not None and 0 <= until_next <= period_ns:
        return now + until_next - period_ns
    return now


def declare_loop_report(node) -> str:
    """Declare the loop's ``loop_report`` parameter; its value."""
    return node.declare_parameter('loop_report', '', ParameterDescriptor(
        type=ParameterType.PARAMETER_STRING, read_only=True,
        description="file to write the loop's deadline record to at exit, as JSON "
                    "('' = only the summary line in the log)")).value


def report_deadlines(node, rec: deadlines.LoopRecord, path: str) -> None:
    """
    Report a loop's deadline record at exit.

    As a log line (a warning beyond the budget), and as the JSON file if ``path``.
    """
    if rec.ticks == 0:
        return
    over = max(rec.largest_late_ns, max((n for _, n in rec.skips), default=0))
    log = node.get_logger()
    (log.warning if over > deadlines.BUDGET_S * NS else log.info)(f'deadlines: {rec.summary()}')
    if path:
        try:
            rec.write(Path(path), node.get_name())
        except OSError as exc:
            log.error(f"loop_report: cannot write '{path}': {exc.strerror}")


class InputLoop:
    """
    A node's message-driven inputs and its own wait loop, bypassing the executor.

    Every lockstep step is a message (and the real-time estimator's tick is
    one), and rclpy's executor costs ~0.6 ms of CPU per dispatched message
    here: the node's driver (:meth:`.drivers.Driver.spin`) runs :meth:`spin`
    instead: one wait set over these subscriptions, every queue taken raw at
    each wake-up and ``on_ready()`` called once after; the executor only
    serves the node's timers, services and /clock in between (every
    ``HOUSEKEEPING_PERIOD`` of wall time). Under a plain executor (in-process
    tests) the same subscriptions are dispatched one message at a time to the
    same handlers, so both give the same steps. No QoS event handlers: the
    loop would not run them.

    ``handler(t_ns, value, received_ns)`` gets each message in arrival order
    per topic (dispatched: ``received_ns`` is the callback's time).
    ``on_ready()`` returns the topics the node's next step still lacks, the
    one expected last at the end: the loop wakes only for that one and takes
    the others along (an input that is normally early, such as a reference
    published ahead, costs no wake-up; a plant sample's topics cost one, not
    three). Waiting for any one lacking input cannot deadlock: it is needed,
    so it comes, and the rest is re-evaluated then. None or empty: wake for
    any input.
    """

    HOUSEKEEPING_PERIOD = 0.02  # [s] wall
    WAIT_PERIOD = 0.05          # [s] longest wait: how soon a signal ends the loop

    def __init__(self, node, qos, on_ready: Callable[[], Optional[Iterable[str]]],
                 deadline_period_ns: Optional[int] = None):
        self._node = node
        self._qos = qos
        self._on_ready = on_ready
        # Real time: each step is due one period after the stamp it serves (the node
        # calls record.tick); the record is reported at exit like PeriodicLoop's.
        self.record = (deadlines.LoopRecord(int(deadline_period_ns))
                       if deadline_period_ns else None)
        self._report = declare_loop_report(node) if self.record is not None else ''
        self._times = deadlines.ThreadTimes()  # the node's thread runs the loop too
        self._cpu, self._wait = self._times.read()
        self._group = GatedGroup()
        self._subs: List[Tuple[Any, Callable[[int, float, int], None]]] = []
        self._by_topic: Dict[str, Any] = {}

    def add(self, topic: str, handler: Callable[[int, float, int], None]) -> None:
        def dispatched(data: bytes) -> None:
            handler(*decode(data), time.time_ns())
            self._on_ready()
        sub = self._node.create_subscription(
            msg_type(topic), topic, dispatched, self._qos, callback_group=self._group,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False), raw=True)
        self._subs.append((sub, handler))
        self._by_topic[topic] = sub

    def drain(self) -> int:
        """Hand every queued message to its handler; returns how many."""
        n = 0
        for sub, handler in self._subs:
            for data, info in take_raw(sub):
                handler(*decode(data), received_ns(info))
                n += 1
        return n

    def tick(self, scheduled_ns: int, arrived_ns: int) -> None:
        """
        Record a real-time step due at ``scheduled_ns`` as done now (its deadline record).

        ``arrived_ns``: the arrival of the message that completed the step; the
        time it arrived after ``scheduled_ns`` is its publisher's lateness.
        """
        if self.record is None:
            return
        now = time.time_ns()
        cpu, wait = self._times.read()
        arrived = min(max(0, arrived_ns - scheduled_ns), now - scheduled_ns)
        self.record.tick(scheduled_ns, now, wait - self._wait, cpu - self._cpu, arrived)
        self._cpu, self._wait = cpu, wait

    def finish(self) -> None:
        """Report the deadline record, if the loop keeps one."""
        if self.record is not None:
            report_deadlines(self._node, self.record, self._report)

    def spin(self, executor) -> None:
        """Run the node until its context shuts down."""
        context = self._node.context
        every = [sub for sub, _ in self._subs]
        timeout_ns = int(min(self.WAIT_PERIOD, self.HOUSEKEEPING_PERIOD) * NS)
        with SubscriptionWaitSet(context, every) as wait_set:
            waited = every
            housekeeping_ns = 0
            while context.ok():
                if self.drain():
                    lacking = self._on_ready()
                    waited = [self._by_topic[lacking[-1]]] if lacking else every
                now = time.monotonic_ns()
                if now >= housekeeping_ns:
                    housekeep(executor, self._group)
                    self._times.refresh()
                    housekeeping_ns = now + int(self.HOUSEKEEPING_PERIOD * NS)
                wait_set.wait(waited, timeout_ns)


class PeriodicLoop:
    """
    A node's fixed-rate loop on the wall clock, bypassing the executor.

    rclpy dispatches a timer callback for ~0.5 ms of CPU here (a bare 500 Hz
    timer alone takes ~20 % of a core): a real-time node's driver runs it with
    :meth:`spin` instead, which sleeps to each deadline of the grid
    ``t_0 + n period`` (system clock, as the node's ROS clock) and calls
    ``on_tick(scheduled_ns)``; the executor serves timers, services and
    parameters in the slack after a tick. Under a plain executor (in-process
    tests) an ordinary timer in the same role calls ``on_tick`` with its own
    scheduled time.

    A tick later than a whole period is not repeated: ``on_tick`` gets the
    latest scheduled time and catches up itself (the plant integrates the
    steps that fell due). :meth:`align` moves the grid to another phase (the
    plant's, to its world's t = 0, so that each sample is published by the
    tick scheduled at its stamp).
    """

    HOUSEKEEPING_PERIOD = 0.1   # [s] wall
    HOUSEKEEPING_SLACK = 0.001  # [s] least time to the next tick for housekeeping

    def __init__(self, node, period_ns: int, on_tick: Callable[[int], None],
                 cpu_slice_s: float = 0.0):
        self._node = node
        self._cpu_slice_s = cpu_slice_s
        self.period_ns = int(period_ns)
        self._on_tick = on_tick
        self.record = deadlines.LoopRecord(self.period_ns)
        self._report = declare_loop_report(node)
        self._group = GatedGroup()
        self._timer = node.create_timer(self.period_ns / NS, self._on_timer,
                                        callback_group=self._group)
        self._align_ns: Optional[int] = None

    def align(self, t_ns: int) -> None:
        """From the next tick on, tick on the grid ``t_ns + n period`` (own loop only)."""
        self._align_ns = int(t_ns)

    def _on_timer(self) -> None:
        now = time.time_ns()
        scheduled = scheduled_ns(self._timer, self.period_ns, now)
        self.record.tick(scheduled, now)
        self._on_tick(scheduled)

    def finish(self) -> None:
        """Report the loop's deadline record: a log line, and the JSON file if asked."""
        report_deadlines(self._node, self.record, self._report)

    def spin(self, executor) -> None:
        """Run the node until its context shuts down."""
        context = self._node.context
        self._timer.cancel()  # this loop keeps the time now
        if self._cpu_slice_s > 0:
            log = self._node.get_logger()
            if request_cpu_slice(self._cpu_slice_s):
                log.info(f'cpu_slice: requested {self._cpu_slice_s * 1e3:g} ms slices of the '
                         'Linux scheduler for this loop')
            else:
                log.warning('cpu_slice: the scheduler refused a custom slice: default one')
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
                self._on_tick(due)
                due += period
                if self._align_ns is not None:  # the first grid point not before the next
                    due = self._align_ns - (self._align_ns - due) // period * period
                    self._align_ns = None
                now = time.time_ns()
            if now >= housekeeping_ns and due - now > self.HOUSEKEEPING_SLACK * NS:
                housekeep(executor, self._group)
                times.refresh()
                housekeeping_ns = now + int(self.HOUSEKEEPING_PERIOD * NS)
                now = time.time_ns()
            if due > now:
                time.sleep((due - now) / NS)


EXECUTORS = ('own_loop', 'events', 'single')


def make_executor(kind: str):
    """Return the rclpy executor ``kind`` names: ``events`` (rclpy's C++ one), ``single``."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor()


class TimerLoop:
    """
    A node's fixed-rate tick as an rclpy timer, spun by an rclpy executor (the standard path).

    ``on_tick(scheduled_ns)`` gets the timer's scheduled time (from
    ``time_until_next_call``), the role :class:`PeriodicLoop` plays on the
    node's own loop; the executor (``executor_kind``: ``events`` or
    ``single``) dispatches the timer and every subscription. :meth:`align`
    moves the timer's grid to another phase by replacing the timer.
    """

    WAIT_PERIOD = 0.05  # [s] longest wait of one spin_once: how soon a signal ends the loop

    def __init__(self, node, period_ns: int, on_tick: Callable[[int], None],
                 cpu_slice_s: float = 0.0, executor_kind: str = 'events'):
        self._node = node
        self._cpu_slice_s = cpu_slice_s
        self.period_ns = int(period_ns)
        self.executor_kind = executor_kind
        self._on_tick = on_tick
        self.record = deadlines.LoopRecord(self.period_ns)
        self._report = declare_loop_report(node)
        self._timer = node.create_timer(self.period_ns / NS, self._on_timer)
        self._phase = None  # the one-shot timer that starts an aligned grid
        self._align_ns: Optional[int] = None

    def make_executor(self):
        """Return the executor the node's driver spins it with."""
        return make_executor(self.executor_kind)

    def align(self, t_ns: int) -> None:
        """After the next tick, tick on the grid ``t_ns + n period`` (a new timer)."""
        self._align_ns = int(t_ns)

    def _on_timer(self) -> None:
        now = time.time_ns()
        scheduled = scheduled_ns(self._timer, self.period_ns, now)
        self._run(scheduled, now)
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
        self._on_tick(scheduled)

    def finish(self) -> None:
        """Report the loop's deadline record: a log line, and the JSON file if asked."""
        report_deadlines(self._node, self.record, self._report)

    def spin(self, executor) -> None:
        """
        Spin ``executor`` (the node added) until the context shuts down, as ``rclpy.spin`` does.

        ``spin_once`` in a loop: the EventsExecutor's own ``spin()`` (rclpy 7.1.5) holds
        the node process without dispatching anything, nor ending on SIGINT.
        """
        if self._cpu_slice_s > 0:
            request_cpu_slice(self._cpu_slice_s)
        context = self._node.context
        while context.ok():
            executor.spin_once(timeout_sec=self.WAIT_PERIOD)
