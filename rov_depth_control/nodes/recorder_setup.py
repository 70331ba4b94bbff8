"""
What the recorder records and how: its parameters, the topics, their QoS and events.

The :class:`~.recorder.Recorder` node's setup, apart from the recording itself.
"""

from __future__ import annotations

import contextlib
from pathlib import Path
import signal
import threading
from typing import Callable, Dict, List, NamedTuple, Tuple

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType
from rclpy.event_handler import QoSSubscriptionEventType, UnsupportedEventTypeError
from rclpy.qos import QoSProfile

from .. import topics
from ..bag.writer import DEFAULT_FLUSH_INTERVAL, DEFAULT_KEEP_FREE, qos_dict
from ..core.params import ParameterError
from ..ros.qos import LOCKSTEP_LATCHED_QOS, STATUS_QOS, STREAM_QOS
from ..ros.rclpy_private import destroy_event, subscription_event, take_event

DEFAULT_DRAIN_PERIOD = 0.05  # [s]
# The recorder's queue per stream in real time: 20 s of the 500 Hz stream. A reader's
# KEEP_LAST history drops its oldest message, silently (no lost event, acknowledged to
# the writer), once a recorder starved of the CPU is that far behind; a soak with one
# busy core lost 391-525 messages in a row so behind STREAM_QOS's 2000 (4 s).
RECORD_QUEUE_DEPTH = 10000
IF_EXISTS = ('refuse', 'next')
# Latched topics: transient local like their publishers (a volatile subscription would
# miss the state latched before it matched), at least as deep as their writers' history
# (what a recorder joining late is sent) and as the streams' queues (a starved recorder
# falls as far behind on a status as on the thrust of the same ticks).
LATCHED_RECORD_QOS = QoSProfile(history=STATUS_QOS.history,
                                depth=max(STATUS_QOS.depth, RECORD_QUEUE_DEPTH),
                                reliability=STATUS_QOS.reliability,
                                durability=STATUS_QOS.durability)


def subscription_qos(topic: str, latched: bool, depth: int = 0) -> QoSProfile:
    """
    Return the QoS the recorder subscribes ``topic`` with.

    Parameters
    ----------
    topic : str
        The topic name.
    latched : bool
        Whether the stamped streams' publishers are transient local (lockstep).
    depth : int
        The queue's depth of a real-time stream (0: STREAM_QOS's own).

    Returns
    -------
    QoSProfile
        Reliable always; transient local for the graph's latched topics (as deep
        as their writers' history and ``depth`` at least), and for every topic
        when ``latched`` (the lockstep profile, whatever ``depth``).

    """
    if topic in topics.LATCHED_TOPICS:
        if depth <= LATCHED_RECORD_QOS.depth:
            return LATCHED_RECORD_QOS
        return QoSProfile(history=LATCHED_RECORD_QOS.history, depth=depth,
                          reliability=LATCHED_RECORD_QOS.reliability,
                          durability=LATCHED_RECORD_QOS.durability)
    if latched:
        return LOCKSTEP_LATCHED_QOS
    base = STREAM_QOS
    if not depth:
        return base
    return QoSProfile(history=base.history, depth=depth, reliability=base.reliability,
                      durability=base.durability)


def plain(value):
    # rclpy gives arrays as array.array / tuples: JSON wants lists.
    if hasattr(value, 'tolist'):
        return value.tolist()
    return list(value) if isinstance(value, tuple) else value


def qos_profile_dict(qos) -> dict:
    """Return an rclpy QoSProfile (as discovered for a publisher) in rosbag2's v9 metadata form."""
    return qos_dict(history=qos.history.name, depth=qos.depth,
                    reliability=qos.reliability.name, durability=qos.durability.name,
                    deadline_ns=qos.deadline.nanoseconds, lifespan_ns=qos.lifespan.nanoseconds,
                    liveliness=qos.liveliness.name,
                    liveliness_lease_duration_ns=qos.liveliness_lease_duration.nanoseconds,
                    avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions)


def parse_topics(entries: List[str]) -> List[Tuple[str, str]]:
    """``topics`` parameter -> [(topic, type)]: a graph topic, or ``name:pkg/msg/Type``."""
    known = topics.RECORDED_TOPICS
    out: List[Tuple[str, str]] = []
    for entry in entries:
        name, sep, msgtype = entry.partition(':')
        if not sep:
            if name not in known:
                raise ParameterError(
                    f"parameter 'topics': unknown topic {name!r}; give its type as "
                    f"'{name}:pkg/msg/Type' or use one of {', '.join(known)}")
            msgtype = known[name]
        if len(msgtype.split('/')) != 3:
            raise ParameterError(f"parameter 'topics': type {msgtype!r} of {name} is not "
                                 'pkg/msg/Type')
        if name not in (t for t, _ in out):
            out.append((name, msgtype))
    if not out:
        raise ParameterError("parameter 'topics' is empty: nothing to record")
    return out


def message_class_of(msgtype: str) -> type:
    try:
        return topics.message_class(msgtype)
    except (ImportError, AttributeError):
        raise ParameterError(f"parameter 'topics': message type {msgtype} is not "
                             'installed') from None


class PolledEvents:
    """The QoS events of one subscription, polled (``take_event`` returns the change)."""

    KINDS = ('message_lost', 'incompatible_qos', 'incompatible_type')

    def __init__(self, sub):
        types = {'message_lost': QoSSubscriptionEventType.RCL_SUBSCRIPTION_MESSAGE_LOST,
                 'incompatible_qos':
                     QoSSubscriptionEventType.RCL_SUBSCRIPTION_REQUESTED_INCOMPATIBLE_QOS,
                 'incompatible_type': QoSSubscriptionEventType.RCL_SUBSCRIPTION_INCOMPATIBLE_TYPE}
        self.handles = {}
        for kind in self.KINDS:
            try:
                self.handles[kind] = subscription_event(sub, types[kind])
            except UnsupportedEventTypeError:  # an rmw without it: nothing to poll
                pass

    def take(self):
        """Yield ``(kind, status)`` of every event whose count changed since the last take."""
        for kind, handle in self.handles.items():
            status = take_event(handle)
            if status is not None and status.total_count_change:
                yield kind, status

    def destroy(self) -> None:
        for handle in self.handles.values():
            destroy_event(handle)
        self.handles = {}


class HeldSignals:
    """
    SIGINT and SIGTERM held while the recorder takes messages and writes them.

    The node's life cycle (:func:`rov_depth_control.ros.lifecycle.run`) turns
    them into KeyboardInterrupt, which Python raises wherever it runs: between
    a take and the write of the message it took, that message is gone (taken
    from the middleware, so acknowledged to its writer and counted nowhere), and
    the final drain records the rest: one message missing in the middle of
    the stream. Held, the signal's handler runs once the drain has written all
    it took. Installed from the main thread only (elsewhere Python refuses
    handlers); it replaces rclpy's own handler, so the context is shut down by
    the life cycle after the bag is closed rather than at the signal.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self._previous: Dict[int, Callable] = {}
        self._pending: List[int] = []
        self._holding = False
        if threading.current_thread() is not threading.main_thread():
            return
        for sig in self.SIGNALS:
            previous = signal.getsignal(sig)
            if callable(previous):
                self._previous[sig] = previous
                signal.signal(sig, self._on_signal)

    def _on_signal(self, signum, frame) -> None:
        if self._holding:
            self._pending.append(signum)
        else:
            self._previous[signum](signum, frame)

    @contextlib.contextmanager
    def held(self):
        """Hold the signals for the block; the first one received is handled at its end."""
        self._holding = True
        try:
            yield
        finally:
            self._holding = False
            if self._pending:
                signum = self._pending[0]
                self._pending.clear()
                self._previous[signum](signum, None)  # e.g. raises KeyboardInterrupt: now

    def restore(self) -> None:
        """Put back the handlers found at construction."""
        for sig, previous in self._previous.items():
            if signal.getsignal(sig) == self._on_signal:
                signal.signal(sig, previous)
        self._previous = {}


class RecorderParams(NamedTuple):
    """The recorder's parameters, checked (see their descriptions)."""

    bag_path: str
    flush_interval: float  # [s]
    drain_period: float    # [s]
    latched: bool
    topics: List[Tuple[str, str]]  # (topic, type)
    keep_free: int  # [bytes]
    if_exists: str  # 'refuse' or 'next'
    queue_depth: int  # 0: STREAM_QOS's


def _declare_period(node, name: str, default: float, top: float, description: str) -> float:
    """Declare a read-only period in (0, top] [s]; its value, checked."""
    value = node.declare_parameter(name, default, ParameterDescriptor(
        type=ParameterType.PARAMETER_DOUBLE, read_only=True, description=description,
        additional_constraints=f'0 < {name} <= {top:g}',
        floating_point_range=[FloatingPointRange(
            from_value=0.0, to_value=top, step=0.0)])).value
    if not value > 0.0:  # the descriptor's range is closed at 0
        raise ParameterError(f"parameter '{name}' = {value!r} is out of range (0, {top:g}]")
    return value


def declare_parameters(node) -> RecorderParams:
    """
    Declare the recorder's parameters; their values, checked.

    Raises
    ------
    ParameterError
        A value is refused (one line naming the parameter).

    """
    bag_path = node.declare_parameter(
        'bag_path', '', ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING, read_only=True,
            description='output bag directory (created; refused if it exists and is '
                        'not empty)')).value
    flush_interval = _declare_period(
        node, 'flush_interval', DEFAULT_FLUSH_INTERVAL, 60.0,
        '[s] period of closing the MCAP chunk and syncing the file: a crash loses at most '
        'this much')
    drain_period = _declare_period(
        node, 'drain_period', DEFAULT_DRAIN_PERIOD, 1.0,
        '[s] period of taking the queued messages (steady clock); the queues hold '
        'STREAM_QOS depth messages per topic')
    latched = node.declare_parameter(
        'latched', False, ParameterDescriptor(
            type=ParameterType.PARAMETER_BOOL, read_only=True,
            description='subscribe transient local, so that what transient-local '
                        'publishers sent before the recorder matched is recorded too '
                        '(lockstep; such a subscription does not match volatile '
                        'publishers; the latched status is always subscribed so)')).value
    entries = node.declare_parameter(
        'topics', list(topics.RECORDED_TOPICS), ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True,
            description="topics to record: graph topics, or 'name:pkg/msg/Type'")).value
    keep_free = node.declare_parameter(
        'keep_free', DEFAULT_KEEP_FREE, ParameterDescriptor(
            type=ParameterType.PARAMETER_INTEGER, read_only=True,
            description="[bytes] free space kept on the bag's filesystem beside the room "
                        'finalizing the bag needs: below it the recorder stops and '
                        'finalizes the bag (exit code 4)')).value
    if_exists = node.declare_parameter(
        'if_exists', 'refuse', ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING, read_only=True,
            description="what a bag_path that exists and is not empty gets: 'refuse' (exit "
                        "1) or 'next', a new bag beside it, <bag_path>.1, .2, ..., never "
                        'overwriting it (a recorder restarted by a supervisor)')).value
    queue_depth = node.declare_parameter(
        'queue_depth', RECORD_QUEUE_DEPTH, ParameterDescriptor(
            type=ParameterType.PARAMETER_INTEGER, read_only=True,
            description="messages each real-time stream's queue holds between drains: how "
                        'far behind a starved recorder may fall before the oldest are '
                        "dropped (0: STREAM_QOS's 2000)")).value
    if queue_depth < 0:
        raise ParameterError(f"parameter 'queue_depth' = {queue_depth} is negative")
    if if_exists not in IF_EXISTS:
        raise ParameterError(f"parameter 'if_exists' = {if_exists!r} is not one of "
                             f"{', '.join(IF_EXISTS)}")
    if not bag_path:
        raise ParameterError("parameter 'bag_path' is required: the output bag directory")
    if keep_free < 0:
        raise ParameterError(f"parameter 'keep_free' = {keep_free} is negative")
    return RecorderParams(bag_path, flush_interval, drain_period, latched,
                          parse_topics(list(entries)), keep_free, if_exists, queue_depth)


def next_bag_path(bag_path: str) -> str:
    """
    Return ``bag_path`` if it is free (missing or an empty directory), else the first free ``.N``.

    A restarted recorder's bag goes beside the one before, which stays as it is.
    """
    def free(p: Path) -> bool:
        return not p.exists() or (p.is_dir() and not any(p.iterdir()))

    path = Path(bag_path)
    n = 0
    while not free(path if n == 0 else path.with_name(f'{path.name}.{n}')):
        n += 1
    return str(path if n == 0 else path.with_name(f'{path.name}.{n}'))
