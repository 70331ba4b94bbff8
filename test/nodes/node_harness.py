"""
In-process harness for the node tests: private Context and domain, one executor.

Every test gets its own ``rclpy.Context`` initialised on a domain id unique on
the machine (domain_coordinator) with localhost-only discovery; nodes are
spun on one SingleThreadedExecutor with ``spin_once`` until a condition or a
deadline, never a fixed sleep.
"""

from __future__ import annotations

import contextlib
import os
import time
from typing import Callable, Dict, List, Optional, Tuple

import domain_coordinator
import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from rov_depth_control import topics
from rov_depth_control.ros.messages import make_msg, msg_type, read_msg

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
DEADLINE_SLACK = 3.0


class Graph:
    """Nodes of one test on one executor in a private context."""

    def __init__(self, context: rclpy.Context):
        self.context = context
        self.executor = SingleThreadedExecutor(context=context)
        self.nodes: List[Node] = []

    def add(self, factory, **params):
        """Construct ``factory`` in this context with parameter overrides and spin it."""
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        # Every service is an entity the executor waits on at each spin: the graph
        # shares one Python thread here, so leave out the ones the tests do not call.
        overrides.append(Parameter('start_type_description_service', value=False))
        node = factory(context=self.context, parameter_overrides=overrides,
                       start_parameter_services=False)
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def remove(self, node) -> None:
        self.executor.remove_node(node)
        self.nodes.remove(node)
        node.destroy_node()

    def spin_until(self, condition: Callable[[], bool], timeout: float) -> bool:
        """
        Spin until ``condition()`` holds (True) or the deadline passes (False).

        The deadline is ``DEADLINE_SLACK`` times ``timeout`` (the time it takes on
        an idle machine, with margin): other suites sharing the two cores can
        slow this process down several times. A passing test never waits for it.
        """
        deadline = time.monotonic() + timeout * DEADLINE_SLACK
        while not condition():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def spin_for(self, seconds: float) -> None:
        """Spin the graph for a stretch of (wall) time: the scenario itself runs meanwhile."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.01, max(0.0, end - time.monotonic())))

    def probe(self, qos, topics_: Tuple[str, ...] = ()) -> 'Probe':
        probe = Probe(self.context, qos, topics_)
        self.nodes.append(probe)
        self.executor.add_node(probe)
        return probe

    def close(self) -> None:
        for node in list(self.nodes):
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()


@contextlib.contextmanager
def graph():
    with domain_coordinator.domain_id() as domain:
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=domain)
        g = Graph(ctx)
        try:
            yield g
        finally:
            g.close()
            rclpy.try_shutdown(context=ctx)


class Probe(Node):
    """Records (stamp, value, receive time) of graph topics; publishes as a foreign node."""

    def __init__(self, context, qos, topics_):
        super().__init__('probe', context=context)
        self.qos = qos
        self.data: Dict[str, List[Tuple[int, float, float]]] = {}
        self.status: List[Tuple[float, str]] = []
        self.logs: List[Tuple[str, str]] = []
        self._pubs = {}
        for topic in topics_:
            self.listen(topic)

    def listen(self, topic: str) -> None:
        self.data.setdefault(topic, [])
        self.create_subscription(msg_type(topic), topic,
                                 lambda msg, t=topic: self._on_msg(t, msg), self.qos)

    def _on_msg(self, topic, msg) -> None:
        t_ns, value = read_msg(topic, msg)
        self.data[topic].append((t_ns, value, time.monotonic()))

    def listen_status(self, topic: str = topics.CONTROLLER_STATUS) -> None:
        from std_msgs.msg import String
        from rov_depth_control.ros.qos import STATUS_QOS
        self.create_subscription(String, topic,
                                 lambda msg: self.status.append((time.monotonic(), msg.data)),
                                 STATUS_QOS)

    def listen_rosout(self) -> None:
        from rcl_interfaces.msg import Log
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        # rcl's rosout publishers are reliable and transient_local (depth 1000).
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(Log, '/rosout', lambda m: self.logs.append((m.name, m.msg)),
                                 qos)

    def publish(self, topic: str, t_ns: int, value: float) -> None:
        pub = self._pubs.get(topic)
        if pub is None:
            from rov_depth_control.ros.qos import STREAM_QOS
            pub = self._pubs[topic] = self.create_publisher(msg_type(topic), topic,
                                                            STREAM_QOS)
        pub.publish(make_msg(topic, t_ns, value))

    def count(self, topic: str) -> int:
        return len(self.data[topic])

    def series(self, topic: str, since: Optional[float] = None) -> Tuple[np.ndarray, np.ndarray]:
        """(stamps [ns], values) received (after monotonic time ``since``)."""
        rows = [r for r in self.data[topic] if since is None or r[2] >= since]
        return (np.array([r[0] for r in rows], dtype=np.int64),
                np.array([r[1] for r in rows], dtype=float))

    def last(self, topic: str) -> Optional[float]:
        rows = self.data[topic]
        return rows[-1][1] if rows else None

    def last_status(self) -> Optional[str]:
        return self.status[-1][1] if self.status else None
