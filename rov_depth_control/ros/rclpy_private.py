"""
The rclpy internals the package relies on, in one place.

Checked against rclpy 7.1 (ROS 2 Jazzy, ros-jazzy-rclpy 7.1.6);
``test/nodes/test_rclpy_private.py`` fails when one of them moves. What each is and
why it is used:

- ``Subscription.handle.take_message(type, raw=True)`` (:func:`take_raw`):
  take serialized bytes and the message info without the executor: the
  real-time loops and the recorder drain their queues at their own times; the
  executor costs ~0.6 ms of CPU per dispatched message on these machines.
- ``_rclpy.WaitSet`` (:class:`SubscriptionWaitSet`): an rcl wait set over a
  few subscriptions of a node, for the lockstep and the triggered real-time
  loops (``Lockstep.spin``, ``RealTime.spin``), which wait for their inputs
  themselves (the executor rebuilds a wait set over every entity per message).
- ``_rclpy.EventHandle`` (:func:`subscription_event`, :func:`take_event`): a
  subscription's QoS event (message lost, incompatible QoS or type), polled
  without a wait set by the recorder (an rclpy ``EventHandler`` is waited on
  by the executor, which Fast DDS wakes on every message).
- ``_rclpy.RCLError`` (:data:`RCLError`): what asking the graph raises once
  the context is shut down (the recorder's last drain after a signal), and
  ``rclpy.init`` for malformed ``--ros-args``.
- ``Node._parameter_overrides`` (:func:`parameter_overrides`): the parameters
  given to a node (``-p``, params files, the constructor) before they are
  declared: NodeParameters accepts an integer for a double, the recorder
  stores the scenario it was given.
"""

from __future__ import annotations

import contextlib
from typing import Any, Iterable, Iterator, Mapping, Optional, Tuple

from rclpy.exceptions import InvalidHandle
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

RCLError = _rclpy.RCLError


def take_raw(sub, limit: Optional[int] = None) -> Iterator[Tuple[bytes, dict]]:
    """
    Yield (serialized bytes, message info) of each message queued on ``sub``.

    Oldest first, at most ``limit``; nothing more once the subscription is destroyed.
    """
    n = 0
    take = sub.handle.take_message
    cls = sub.msg_type
    while limit is None or n < limit:
        try:
            with sub.handle:
                got = take(cls, True)
        except InvalidHandle:  # destroyed (node shutting down): nothing more to take
            return
        if got is None:
            return
        n += 1
        yield got


class SubscriptionWaitSet:
    """
    An rcl wait set over subscriptions of one context, nothing else.

    A context manager: the subscriptions' handles are held (cannot be
    destroyed) from ``with`` to its end, while they may be waited on.
    """

    def __init__(self, context, subs: Iterable[Any]):
        self._context = context
        self._subs = list(subs)
        self._held = contextlib.ExitStack()
        self._wait_set = None

    def __enter__(self) -> 'SubscriptionWaitSet':
        try:
            for sub in self._subs:
                self._held.enter_context(sub.handle)
            self._wait_set = _rclpy.WaitSet(len(self._subs), 0, 0, 0, 0, 0,
                                            self._context.handle)
        except BaseException:
            self._held.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self._wait_set = None
        self._held.close()

    def wait(self, subs: Iterable[Any], timeout_ns: int) -> None:
        """
        Block until a message is queued on one of ``subs``, or for ``timeout_ns``.

        ``subs`` are of those given at construction.
        """
        wait_set = self._wait_set
        wait_set.clear_entities()
        for sub in subs:
            wait_set.add_subscription(sub.handle)
        wait_set.wait(timeout_ns)


def subscription_event(sub, event_type):
    """
    Return the handle of one QoS event of ``sub`` (a ``QoSSubscriptionEventType``).

    Raises
    ------
    rclpy.event_handler.UnsupportedEventTypeError
        The middleware does not report this event.

    """
    with sub.handle:
        return _rclpy.EventHandle(sub.handle, event_type)


def take_event(handle):
    """
    Take the event's status since the last take, or None.

    Its ``total_count_change`` says how many happened.
    """
    with handle:
        return handle.take_event()


def destroy_event(handle) -> None:
    """Release an event handle (before its subscription)."""
    handle.destroy_when_not_in_use()


def parameter_overrides(node) -> Mapping[str, Any]:
    """``{name: rclpy.parameter.Parameter}`` given to ``node``, declared or not."""
    return node._parameter_overrides
