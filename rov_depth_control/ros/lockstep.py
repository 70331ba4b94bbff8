"""
The lockstep driver: step k of n as soon as its inputs are in, deterministic, then done.

A node wires itself through it as through the real-time driver
(:meth:`Lockstep.create_subscription`, :meth:`Lockstep.create_publisher`)
and hands it its two hooks: ``_lockstep_ready(k)`` returns :class:`.Ready`
with step k's inputs, or :class:`.Lacking` with the topics still missing
(the one expected last at the end), and ``_lockstep_step(k, inputs)`` does the
step. No timeouts: a step waits for exactly what core/schedule.py says it
uses, so the graph gives core.simulation's numbers bit for bit.

Every step is a message, and rclpy's executor costs ~0.6 ms of CPU per
dispatched message here: :meth:`Lockstep.spin` waits in one wait set over the
node's subscriptions instead, takes every queue raw at each wake-up and steps
as far as the inputs allow; the executor serves the node's timers, services
and /clock in between. Under a plain executor (the in-process tests) the same
subscriptions are dispatched one message at a time to the same handlers, so
both give the same steps.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Dict, List, Optional, Tuple, Union

from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks

from .driver import Driver, Lacking, Ready
from .loops import GatedGroup, housekeep
from .messages import msg_type
from .qos import LOCKSTEP_LATCHED_QOS
from .rclpy_private import SubscriptionWaitSet
from .real_time import drain, StampedPublisher  # queues taken, bytes sent as in real time
from ..cdr import decode, encode
from ..core.schedule import NS

Handler = Callable[[int, float, int], None]  # (t_ns, value, received_ns)


class Lockstep(Driver):
    """
    Step k = 0 .. n-1 in order, each as soon as ``ready(k)`` finds its inputs; then done.

    A warning every ``stall_warning_s`` of wall time without a step names what
    step k lacks. The first steps run once the node is spun (a step needs no
    message to come first: the trajectory's first references need none) and
    its subscribers are matched (:meth:`~.Driver.wait_for_subscribers`, no
    timeout: the loop cannot run without them). Subscriptions and publishers
    are latched (``LOCKSTEP_LATCHED_QOS``): a node that joins late still gets
    every step.
    """

    HOUSEKEEPING_PERIOD = 0.02  # [s] wall
    WAIT_PERIOD = 0.02          # [s] longest wait: how soon a signal ends the loop

    def __init__(self, node, n_steps: int,
                 ready: Callable[[int], Union[Ready, Lacking]],
                 on_step: Callable[[int, Any], None],
                 stall_warning_s: float, what: str = 'step'):
        super().__init__(node)
        self._ready = ready
        self._on_step = on_step
        self._what = what
        self.n_steps = int(n_steps)
        self.k = 0  # the next step
        self.done = False
        self._lacking: List[str] = []
        self._group = GatedGroup()
        self._subs: List[Tuple[Any, Handler]] = []
        self._by_topic: Dict[str, Any] = {}
        # Polls the gate until it opens (steady: no /clock yet), then starts the steps;
        # without a gate it starts them at its first call, once the node is spun.
        self._start_timer = node.create_timer(
            0.01, self._start, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._stalled_at: Optional[Tuple[int, Tuple[str, ...]]] = None
        node.create_timer(stall_warning_s, self._check_stall,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def create_subscription(self, topic: str, handler: Handler) -> None:
        """Subscribe ``topic``: ``handler(t_ns, value, received_ns)``, then the steps it allows."""
        def dispatched(data: bytes) -> None:  # under a plain executor
            handler(*decode(data), time.time_ns())
            self._advance()
        # No QoS event handlers: the loop would not run them.
        sub = self._node.create_subscription(
            msg_type(topic), topic, dispatched, LOCKSTEP_LATCHED_QOS, callback_group=self._group,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False), raw=True)
        self._subs.append((sub, handler))
        self._by_topic[topic] = sub

    def create_publisher(self, topic: str, qos=LOCKSTEP_LATCHED_QOS) -> StampedPublisher:
        """Return the publisher of ``topic``: ``publish(t_ns, value)`` sends CDR bytes."""
        return StampedPublisher(self._node.create_publisher(msg_type(topic), topic, qos),
                                encode)

    def _advance(self) -> Optional[Tuple[str, ...]]:
        """Every step whose inputs are in; returns the topics the next one lacks."""
        if self._start_timer is not None:
            return None  # not started: not spun yet, or the subscribers not all there
        while self.k < self.n_steps:
            got = self._ready(self.k)
            if isinstance(got, Lacking):
                self._lacking = list(got.topics)
                return got.topics
            if not isinstance(got, Ready):
                raise TypeError(f'lockstep: ready({self.k}) returned {got!r}, '
                                'neither Ready nor Lacking')
            self._on_step(self.k, got.inputs)
            self.k += 1
        if not self.done:
            self.done = True
            self._node.get_logger().info(f'lockstep: done after {self.n_steps} {self._what}s')
        return None

    def spin(self, executor=None) -> None:
        """
        Run the steps until the context shuts down: wait, take every queue, step.

        The loop wakes only for the topic the next step lacks last and takes the
        others along (an input that is normally early, such as a reference
        published ahead, costs no wake-up; a plant sample's topics cost one, not
        three). Waiting for any one lacking input cannot deadlock: it is needed,
        so it comes, and the rest is re-evaluated then. None lacking: wake for any.
        """
        if executor is None:
            import rclpy
            executor = rclpy.get_global_executor()
            executor.add_node(self._node)
        context = self._node.context
        every = [sub for sub, _ in self._subs]
        timeout_ns = int(self.WAIT_PERIOD * NS)
        with SubscriptionWaitSet(context, every) as wait_set:
            waited = every
            housekeeping_ns = 0
            while context.ok():
                if drain(self._subs):
                    lacking = self._advance()
                    waited = [self._by_topic[lacking[-1]]] if lacking else every
                now = time.monotonic_ns()
                if now >= housekeeping_ns:
                    housekeep(executor, self._group)
                    housekeeping_ns = now + int(self.HOUSEKEEPING_PERIOD * NS)
                wait_set.wait(waited, timeout_ns)

    def _start(self) -> None:
        if self._held():
            return
        self._node.destroy_timer(self._start_timer)
        self._start_timer = None
        self._advance()

    def _check_stall(self) -> None:
        # The same step lacking the same inputs at two checks in a row: no progress.
        if self.done:
            return
        now = (self.k, tuple(self._lacking))
        if now == self._stalled_at:
            what = ('the subscribers of its outputs' if self._start_timer is not None
                    else ', '.join(self._lacking) or 'its inputs')
            self._node.get_logger().warning(
                f'lockstep: no {self._what} for the last check period, waiting for '
                f'{what} ({self._what} {self.k})')
        self._stalled_at = now
