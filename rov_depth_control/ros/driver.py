"""
What every driver shares: the start gate, the lockstep hooks' results, the deadline report.

A driver decides when a node's tick runs and wires the node's subscriptions,
publishers and tick, as rclpy's ``Node.create_*`` do, so that a node file
reads like a ROS 2 node. Each driver is one file:

* :mod:`.real_time`: :class:`~.real_time.RealTime`, a tick every period on the
  wall clock (or one per message of a trigger topic), the node's own loop,
  inputs taken raw and messages sent as CDR bytes;
* :mod:`.standard`: :class:`~.standard.StandardRealTime`, the same ticks from
  an rclpy timer and typed callbacks, spun by an rclpy executor (the node's
  ``executor`` parameter; measured against the own loop in benchmarks.md);
* :mod:`.lockstep`: :class:`~.lockstep.Lockstep`, step k as soon as the node's
  ``_lockstep_ready(k)`` returns :class:`Ready`, then ``_lockstep_step(k, inputs)``.

This module holds what they have in common: :class:`StartGate` (the first
output held until the publishers have their subscribers), :class:`Ready` and
:class:`Lacking`, the deadline record; :mod:`.loops` the parts of the
own loops (callback groups, housekeeping, arrival times, deadline report).
"""

from __future__ import annotations

from typing import Any, NamedTuple, Optional, Sequence, Tuple

from rclpy.clock import Clock, ClockType

from .loops import declare_loop_report, report_deadlines
from .. import deadlines
from ..core.schedule import NS


class Ready(NamedTuple):
    """A lockstep step's inputs, all in: what the node's ``_lockstep_step`` gets."""

    inputs: Any = None


class Lacking(NamedTuple):
    """A lockstep step not ready: the topics it still lacks, the one expected last at the end."""

    topics: Tuple[str, ...]


class StartGate:
    """
    Holds a node's first output until each of ``publishers`` has ``wanted`` subscriptions.

    ``wanted`` is one count for every publisher, or a sequence of one count per
    publisher. A volatile subscriber (the recorder) misses what was published
    before it matched, and a latched message reaches a subscriber only once
    matched. With ``timeout_s`` (real time), the gate opens anyway after that
    long, with a warning: a missing recorder must not keep a vehicle idle;
    without (lockstep), it waits: the loop cannot run without its subscribers.
    """

    def __init__(self, node, publishers: Sequence[Any], wanted,
                 timeout_s: Optional[float] = None):
        self._node = node
        publishers = list(publishers)
        counts = [wanted] * len(publishers) if isinstance(wanted, int) else list(wanted)
        self._wanted = [(p, n) for p, n in zip(publishers, counts) if n > 0]
        self._timeout_s = timeout_s
        self._created_ns = _steady_ns()
        self._logged = False
        self.is_open = not self._wanted

    def closed(self) -> bool:
        """Whether to hold the output still; logs the wait once, and its end."""
        if self.is_open:
            return False
        log = self._node.get_logger()
        missing = [f'{p.topic_name} ({n})' for p, n in self._wanted
                   if p.get_subscription_count() < n]
        if not missing:
            self.is_open = True
            if self._logged:
                log.info('subscribers matched: starting')
            return False
        if self._timeout_s is not None and \
                (_steady_ns() - self._created_ns) / NS > self._timeout_s:
            log.warning(f'starting without the subscribers of {", ".join(missing)} after '
                        f'{self._timeout_s:g} s')
            self.is_open = True
            return False
        if not self._logged:
            self._logged = True
            log.info(f'waiting for the subscribers of {", ".join(missing)}')
        return True


class Driver:
    """
    The part of a driver every driver has: the start gate, spin and finish.

    :func:`.lifecycle.run` calls :meth:`spin` (instead of ``rclpy.spin``)
    and :meth:`finish` (the deadline record, at the node's end).
    """

    def __init__(self, node):
        self._node = node
        self._gate: Optional[StartGate] = None
        self.record: Optional[deadlines.LoopRecord] = None  # real time: the deadlines
        self._report = ''

    def wait_for_subscribers(self, publishers: Sequence[Any], wanted,
                             timeout_s: Optional[float] = None) -> None:
        """Hold the node's first output until ``publishers`` are matched (:class:`StartGate`)."""
        self._gate = StartGate(self._node, publishers, wanted, timeout_s)

    def _held(self) -> bool:
        """Whether the output is held still (the gate closed)."""
        return self._gate is not None and self._gate.closed()

    def _keep_deadlines(self, period_ns: int) -> None:
        """Keep a deadline record of ticks due every ``period_ns``; reported at exit."""
        self.record = deadlines.LoopRecord(int(period_ns))
        self._report = declare_loop_report(self._node)

    def spin(self, executor=None) -> None:
        """Run the node until its context shuts down (``executor``: rclpy's global one)."""
        raise NotImplementedError

    def finish(self) -> None:
        """Report the deadline record, if the driver keeps one (at the node's end)."""
        if self.record is not None:
            report_deadlines(self._node, self.record, self._report)


def _steady_ns() -> int:
    return Clock(clock_type=ClockType.STEADY_TIME).now().nanoseconds
