"""
An observer node in the orchestrator's process: sees the graph, watches a few topics.

rclpy is imported when a :class:`GraphProbe` is made, not with this module.
"""

from __future__ import annotations

from collections import deque
import math
import os
import time
from typing import Callable, Dict, Iterable, List, Optional

from .errors import SilError
from .processes import Supervisor
from .. import cdr, topics

# Samples of each watched topic a run's probe keeps: the run needs the first and the
# last, the tests all (they make their own probes).
RUN_KEEP = 1000
# The topics a probe watches from their first message (volatile, unlike the start's
# watch): the nodes publishing them wait for its subscription too (sil/case.py).
WATCHED = (topics.DEPTH, topics.REF_DEPTH, topics.THRUST, topics.DISTURBANCE_ESTIMATE)
# A watched topic outside the graph's analysed ones is read as a stamped wrench.
_OTHER_TOPIC_TYPE = 'geometry_msgs/msg/WrenchStamped'


class TopicWatch:
    """
    What the probe received on one topic.

    Header stamps, the publishers' sequence numbers (``publication_sequence_number``: how many
    messages the publisher had sent), the values and when each arrived: all of them, or
    with ``keep`` the last ``keep`` only (the count, the first stamp and its time stay).
    A run of half an hour held ~11 MB a minute of them in the orchestrator.
    """

    def __init__(self, keep: Optional[int] = None):
        def make():
            return [] if keep is None else deque(maxlen=keep)
        self.stamps = make()
        self.values = make()
        self.walls = make()  # time.monotonic() when taken
        self.received = make()  # the middleware's reception time [ns, system clock] or None
        self.seqs = make()
        self.nonfinite = 0
        self._count = 0
        self._first: Optional[tuple] = None  # (stamp, wall)

    @property
    def count(self) -> int:
        return self._count

    @property
    def first_ns(self) -> Optional[int]:
        return self._first[0] if self._first else None

    @property
    def first_wall(self) -> Optional[float]:
        return self._first[1] if self._first else None

    @property
    def last_ns(self) -> Optional[int]:
        return self.stamps[-1] if self.stamps else None

    @property
    def last_wall(self) -> Optional[float]:
        return self.walls[-1] if self.walls else None

    def add(self, stamp_ns: int, value: float, seq: Optional[int] = None,
            received_ns: Optional[int] = None) -> None:
        wall = time.monotonic()
        if self._first is None:
            self._first = (stamp_ns, wall)
        self._count += 1
        self.stamps.append(stamp_ns)
        self.values.append(value)
        self.walls.append(wall)
        self.received.append(received_ns)
        self.seqs.append(seq)
        if not math.isfinite(value):
            self.nonfinite += 1


class GraphProbe:
    """
    An observer node in this process, on the case's domain.

    It sees the graph (node names, endpoints) and watches a few topics: header
    stamps, values and publication sequence numbers of stamped topics, and
    status strings. It never publishes. Subscriptions are raw and drained by
    :meth:`poll` without an executor (rclpy's per-message dispatch would cost
    a third of a core at these rates on a 2-core machine; this costs ~3 %).
    They are reliable with a deep queue and, with ``latched`` (lockstep,
    whose publishers are transient-local), also receive what was published
    before they matched. ``keep`` bounds what each watch holds (``rov-depth sil``
    keeps the last :data:`RUN_KEEP` samples). The experiment's start (/rov/reference/start) is
    always watched, latched like its publisher: a probe that matched after t = 0
    still learns it, where the first reference sample it saw may be a later one.
    """

    def __init__(self, domain_id: int,
                 watch: Iterable[str] = WATCHED,
                 status_topics: Iterable[str] = (topics.CONTROLLER_STATUS,),
                 name: str = 'sil_probe', latched: bool = False, keep: Optional[int] = None):
        # LOCALHOST here, whatever the children get: this process's Fast DDS may have
        # read its profiles before ours was set (one read per process), and SUBNET
        # without our profile's locators would discover over multicast.
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        import rclpy
        from rclpy.context import Context
        from rclpy.signals import SignalHandlerOptions

        from ..ros.qos import LOCKSTEP_LATCHED_QOS, STATUS_QOS, STREAM_QOS

        self.domain_id = domain_id
        self.keep = keep  # samples each watch keeps (None: all)
        self.context = Context()
        # No rclpy signal handlers: Ctrl-C must reach the orchestrator as KeyboardInterrupt.
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context, enable_rosout=False,
                                      start_parameter_services=False)
        self.watches: Dict[str, TopicWatch] = {}
        self.statuses: Dict[str, List[tuple]] = {}
        self._subs: List[tuple] = []  # (subscription, handler of (bytes, info))
        qos = LOCKSTEP_LATCHED_QOS if latched else STREAM_QOS
        for topic in watch:
            self.add_watch(topic, qos)
        self.add_watch(topics.REFERENCE_START, STATUS_QOS)
        for topic in status_topics:
            self.add_status(topic)

    def add_watch(self, topic: str, qos=None) -> TopicWatch:
        """Watch a stamped topic: its stamps, values and sequence numbers."""
        from ..ros.qos import STREAM_QOS
        known = topics.STAMPED_TOPICS
        type_name = known[topic][0] if topic in known else _OTHER_TOPIC_TYPE
        w = self.watches[topic] = TopicWatch(self.keep)
        sub = self.node.create_subscription(topics.message_class(type_name), topic,
                                            _never_called, qos or STREAM_QOS, raw=True)

        def handle(data, info, w=w):
            stamp, value = cdr.decode(data)
            w.add(stamp, value, info.get('publication_sequence_number'),
                  info.get('received_timestamp'))
        self._subs.append((sub, handle))
        return w

    def add_status(self, topic: str) -> List[tuple]:
        """Log a std_msgs/String topic as (time.monotonic(), text) in ``statuses[topic]``."""
        from rclpy.qos import QoSProfile

        from ..ros.qos import STATUS_QOS

        # Latched like the publisher, but a deep queue: no status change is missed
        # between two polls.
        status_qos = QoSProfile(history=STATUS_QOS.history, depth=100,
                                reliability=STATUS_QOS.reliability,
                                durability=STATUS_QOS.durability)
        log = self.statuses[topic] = []
        sub = self.node.create_subscription(
            topics.message_class(topics.CONTROLLER_STATUS_TYPE), topic, _never_called,
            status_qos, raw=True)
        self._subs.append((sub, lambda data, _info, log=log:
                           log.append((time.monotonic(), cdr.decode_string(data)))))
        return log

    def poll(self) -> int:
        """Take every message waiting on every subscription; returns how many."""
        from ..ros.rclpy_private import take_raw
        n = 0
        for sub, handle in self._subs:
            for data, info in take_raw(sub):
                handle(data, info)
                n += 1
        return n

    def spin(self, timeout: float = 0.05) -> None:
        """Poll, then wait ``timeout`` s (the queues hold seconds of every stream)."""
        self.poll()
        if timeout > 0:
            time.sleep(timeout)

    def close(self) -> None:
        import rclpy
        try:
            self.poll()
            self.node.destroy_node()
        finally:
            rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> 'GraphProbe':
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def node_names(self) -> set:
        return {n for n, _ns in self.node.get_node_names_and_namespaces()}

    def endpoints(self, node_name: str, namespace: str = '/') -> tuple:
        """Return (published topics, subscribed topics) of a node, as the graph knows them."""
        try:
            pubs = self.node.get_publisher_names_and_types_by_node(node_name, namespace)
            subs = self.node.get_subscriber_names_and_types_by_node(node_name, namespace)
        except Exception:  # NodeNameNonExistentError until discovered
            return set(), set()
        return {t for t, _ in pubs}, {t for t, _ in subs}

    def subscriber_nodes(self, topic: str) -> List[str]:
        return [i.node_name for i in self.node.get_subscriptions_info_by_topic(topic)]

    def wait_for(self, condition: Callable[[], bool], timeout: float, what: str,
                 supervisor: Optional[Supervisor] = None,
                 on_timeout: Optional[Callable[[], str]] = None, poll: float = 0.02) -> float:
        """
        Poll until ``condition()``.

        Raise :class:`SilError` at the deadline or if a supervised child dies. Returns the
        seconds it took.
        """
        t0 = time.monotonic()
        deadline = t0 + timeout
        self.poll()
        while not condition():
            if supervisor is not None:
                supervisor.check()
            now = time.monotonic()
            if now >= deadline:
                detail = on_timeout() if on_timeout else ''
                raise SilError(f'{what} not reached within {timeout:g} s'
                               + (f': {detail}' if detail else ''))
            self.spin(min(poll, deadline - now))
        return time.monotonic() - t0

    def get_parameter(self, node_name: str, name: str, timeout: float = 5.0):
        """Value of a node's parameter through its parameter service (None if undeclared)."""
        import rclpy
        from rcl_interfaces.msg import ParameterType
        from rcl_interfaces.srv import GetParameters
        from rclpy.executors import SingleThreadedExecutor

        node = rclpy.create_node('sil_probe_client', context=self.context,
                                 enable_rosout=False, start_parameter_services=False)
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(node)
        try:
            client = node.create_client(GetParameters, f'/{node_name}/get_parameters')
            deadline = time.monotonic() + timeout
            while not client.service_is_ready():
                if time.monotonic() > deadline:
                    raise SilError(f"parameter service of node '{node_name}' not ready within "
                                   f'{timeout:g} s')
                self.spin(0.02)
            future = client.call_async(GetParameters.Request(names=[name]))
            while not future.done():
                if time.monotonic() > deadline:
                    raise SilError(f"node '{node_name}' did not answer for parameter "
                                   f"'{name}' within {timeout:g} s")
                executor.spin_once(timeout_sec=0.02)
                self.poll()
            values = future.result().values
        finally:
            executor.shutdown(timeout_sec=1.0)
            node.destroy_node()
        if not values or values[0].type == ParameterType.PARAMETER_NOT_SET:
            return None
        v = values[0]
        return {ParameterType.PARAMETER_BOOL: v.bool_value,
                ParameterType.PARAMETER_INTEGER: v.integer_value,
                ParameterType.PARAMETER_DOUBLE: v.double_value,
                ParameterType.PARAMETER_STRING: v.string_value}.get(v.type)


def _never_called(_msg) -> None:
    """Probe subscriptions are drained by GraphProbe.poll, not by an executor."""
