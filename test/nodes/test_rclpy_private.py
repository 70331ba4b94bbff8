"""
The rclpy internals of ros/rclpy_private.py still there and still working.

Each test uses one of them for real, in a context and domain of its own
(node_harness.graph): when an rclpy release moves or changes one, a test here
fails, naming it, before the nodes fail in less obvious ways.
"""

from __future__ import annotations

import time

from node_harness import graph
import pytest
import rclpy
from rclpy.event_handler import QoSSubscriptionEventType, UnsupportedEventTypeError
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy

from rov_depth_control import topics
from rov_depth_control.cdr import decode, encode
from rov_depth_control.ros import rclpy_private
from rov_depth_control.ros.loops import DrainedGroup
from rov_depth_control.ros.messages import msg_type
from rov_depth_control.ros.qos import STREAM_QOS
from rov_depth_control.sil.processes import wait_until

TOPIC = topics.DEPTH
WAIT = 10.0  # [s] discovery and delivery on a loaded machine


@pytest.fixture
def node():
    """Yield a node of its own context, never spun: only the calls under test touch it."""
    with graph() as g:
        n = rclpy.create_node('rclpy_private_test', context=g.context,
                              parameter_overrides=[Parameter('mass', value=60)],
                              start_parameter_services=False)
        try:
            yield n
        finally:
            n.destroy_node()


def _pair(node, pub_qos=STREAM_QOS, sub_qos=STREAM_QOS):
    sub = node.create_subscription(msg_type(TOPIC), TOPIC, lambda _m: None, sub_qos, raw=True,
                                   callback_group=DrainedGroup())
    pub = node.create_publisher(msg_type(TOPIC), TOPIC, pub_qos)
    return pub, sub


def test_take_raw_takes_serialized_messages_and_their_info(node):
    pub, sub = _pair(node)
    assert wait_until(lambda: pub.get_subscription_count() == 1, WAIT), 'no match'
    sent = [(5 * 10**9 + i, 0.25 * i) for i in range(3)]
    for t_ns, value in sent:
        pub.publish(encode(TOPIC, t_ns, value))
    got = []
    # The wait set wakes for a queued message (or times out); take_raw then takes it.
    with rclpy_private.SubscriptionWaitSet(node.context, [sub]) as wait_set:
        deadline = time.monotonic() + WAIT
        while len(got) < len(sent) and time.monotonic() < deadline:
            wait_set.wait([sub], 100_000_000)
            got += list(rclpy_private.take_raw(sub, limit=2))  # at most 2 at a time
    assert [decode(data) for data, _ in got] == sent
    seqs = [info['publication_sequence_number'] for _, info in got]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert all(info['received_timestamp'] > 0 for _, info in got)
    assert list(rclpy_private.take_raw(sub)) == []  # the queue is empty now

    pub.publish(encode(TOPIC, 1, 1.0))
    assert wait_until(lambda: len(list(rclpy_private.take_raw(sub, limit=1))) == 1, WAIT)
    pub.publish(encode(TOPIC, 2, 2.0))
    node.destroy_subscription(sub)
    assert list(rclpy_private.take_raw(sub)) == []  # destroyed: nothing, no error


def test_the_wait_set_times_out_without_a_message(node):
    _, sub = _pair(node)
    with rclpy_private.SubscriptionWaitSet(node.context, [sub]) as wait_set:
        start = time.monotonic()
        wait_set.wait([sub], 50_000_000)
        assert time.monotonic() - start >= 0.04


def test_a_subscription_event_is_polled_without_a_wait_set(node):
    # A reliable subscription and a best-effort publisher: the subscription's
    # requested-incompatible-QoS event fires once they discover each other.
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    _, sub = _pair(node, pub_qos=best_effort)
    handle = rclpy_private.subscription_event(
        sub, QoSSubscriptionEventType.RCL_SUBSCRIPTION_REQUESTED_INCOMPATIBLE_QOS)
    changes = []

    def fired():
        status = rclpy_private.take_event(handle)
        if status is not None and status.total_count_change:
            changes.append(status)
        return bool(changes)
    assert wait_until(fired, WAIT), 'no incompatible-QoS event'
    assert changes[0].total_count >= 1
    try:  # the middleware may not report lost messages: then this event is not there
        lost = rclpy_private.subscription_event(
            sub, QoSSubscriptionEventType.RCL_SUBSCRIPTION_MESSAGE_LOST)
    except UnsupportedEventTypeError:
        lost = None
    if lost is not None:
        rclpy_private.take_event(lost)
        rclpy_private.destroy_event(lost)
    rclpy_private.destroy_event(handle)


def test_parameter_overrides_are_what_the_node_was_given(node):
    given = rclpy_private.parameter_overrides(node)
    assert given['mass'].value == 60 and given['mass'].type_ == Parameter.Type.INTEGER
    assert 'lambda' not in given  # never given; nothing is declared by looking


def test_rcl_error_is_what_init_raises_for_bad_ros_args():
    assert issubclass(rclpy_private.RCLError, Exception)
    context = rclpy.Context()
    with pytest.raises(rclpy_private.RCLError):
        rclpy.init(context=context, args=['x', '--ros-args', '-p', 'no_assignment'])
    rclpy.try_shutdown(context=context)
