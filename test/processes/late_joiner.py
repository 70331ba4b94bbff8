"""
A process that joins a running graph's domain for a while, then leaves.

Run as ``python late_joiner.py KIND SECONDS [BAG_PATH]``: it imports what it
needs, prints ``ready`` and waits for the domain id on a line of stdin, then
joins: the interpreter's start-up is over before the join, so a loaded
machine delays the join only by the join itself. Kinds: ``subscriber``
(default QoS subscriptions to /rov/depth and /rov/thrust, as ``ros2 topic
echo`` makes), ``params`` (lists and gets the plant's and the controller's
parameters through their services, as ``ros2 param`` does), ``blink`` (a
subscriber that comes and goes three times: each time it stays until its first
message, at most :data:`DISCOVERY_S`, then a little longer), ``recorder`` (the
``recorder`` executable's main into BAG_PATH, until SIGINT). It uses the
middleware as the environment configures it (here: Fast DDS defaults, shared
memory included). Prints one line: what it received.
"""

import os
import sys
import time

from geometry_msgs.msg import PointStamped, WrenchStamped
from rcl_interfaces.srv import GetParameters, ListParameters
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from rov_depth_control import topics

# How long a blinking subscriber waits for its first message. A joiner's initial
# announcements reach only the first few participant ids (Fast DDS's default
# initial peers); a graph participant beyond them discovers the joiner from its own
# announcement, sent every 3 s: a joiner that leaves sooner may not be seen. The
# 2 s beyond it are a margin for the match (endpoints exchanged, a first sample
# sent) with the joiner at nice 19 on a loaded machine; measured here: 0.01-2.38 s.
DISCOVERY_S = 5.0
BLINK_STAY_S = 0.3  # after the first message: it has been matched, now it leaves


def _session(domain: int, name: str, seconds: float, setup, first_within: float = 0.0):
    """
    Join as node NAME, stay, leave; return (SETUP's getter's count, seconds to the first).

    It stays until the getter counts one (at most FIRST_WITHIN s), then SECONDS.
    """
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node(name, context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    got = setup(node, executor)
    joined = time.monotonic()
    while got() == 0 and time.monotonic() < joined + first_within:
        executor.spin_once(timeout_sec=0.05)
    waited = time.monotonic() - joined
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    return got(), waited


def _subscriber(node, executor):
    count = [0]

    def on_msg(_msg):
        count[0] += 1
    node.create_subscription(PointStamped, topics.DEPTH, on_msg, 10)
    node.create_subscription(WrenchStamped, topics.THRUST, on_msg, 10)
    return lambda: count[0]


def _params(node, executor):
    answers = [0]
    for target in ('plant', 'controller'):
        lister = node.create_client(ListParameters, f'/{target}/list_parameters')
        getter = node.create_client(GetParameters, f'/{target}/get_parameters')
        for client, request in ((lister, ListParameters.Request()),
                                (getter, GetParameters.Request(names=['mass', 'lambda']))):
            if client.wait_for_service(timeout_sec=5.0):
                future = client.call_async(request)
                executor.spin_until_future_complete(future, timeout_sec=5.0)
                answers[0] += future.done()
    return lambda: answers[0]


def main() -> None:
    kind, seconds = sys.argv[1], float(sys.argv[2])
    if kind == 'recorder':
        from rov_depth_control.nodes import recorder
    print('ready', flush=True)
    domain = int(sys.stdin.readline())
    if kind == 'subscriber':
        n, _ = _session(domain, 'late_subscriber', seconds, _subscriber)
        print(f'subscriber: {n} messages')
    elif kind == 'params':
        n, _ = _session(domain, 'late_param_client', seconds, _params)
        print(f'params: {n} answers')
    elif kind == 'blink':
        # SECONDS is not used: each session's stay is its discovery's.
        sessions = [_session(domain, f'blinking_subscriber_{i}', BLINK_STAY_S, _subscriber,
                             first_within=DISCOVERY_S) for i in range(3)]
        counts = [n for n, _ in sessions]
        firsts = ', '.join(f'{w:.2f}' for _, w in sessions)
        print(f'blink: {min(counts)} messages in the emptiest of 3 sessions {counts}, '
              f'the first after {firsts} s')
    elif kind == 'recorder':  # the executable's main, as `recorder --ros-args ...` runs it
        os.environ['ROS_DOMAIN_ID'] = str(domain)
        raise SystemExit(recorder.main(['recorder', '--ros-args', '-p',
                                        f'bag_path:={sys.argv[3]}']))
    else:
        raise SystemExit(f'unknown kind {kind!r}')


if __name__ == '__main__':
    main()
