#!/usr/bin/env python3
"""
CPU cost of one DDS message here: publishing it, and each subscriber receiving it.

The lockstep graph is bound by these costs (docs/benchmarks.md): this measures
them alone, without the nodes' Python, so the floor they set can be compared
with the CPU a lockstep tick may use. One publisher process sends serialized
PointStamped messages in bursts (a plant step publishes several at once) to
``--readers`` subscriber processes, each waiting on a wait set and taking raw
bytes as the lockstep nodes do, with the graph's lockstep QoS and the sil's
Fast DDS profile. CPU is each process's own (all threads, /proc via
``time.process_time`` at the end of its loop).

    .venv/bin/python scripts/bench_dds.py [--messages 5000] [--readers 1,2,4]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

TOPIC = '/bench_dds'


def publisher(n: int, readers: int, burst: int) -> None:
    import rclpy
    from geometry_msgs.msg import PointStamped

    from rov_depth_control import cdr, topics
    from rov_depth_control.ros.qos import LOCKSTEP_LATCHED_QOS
    rclpy.init()
    node = rclpy.create_node('bench_dds_pub')
    pub = node.create_publisher(PointStamped, TOPIC, LOCKSTEP_LATCHED_QOS)
    deadline = time.monotonic() + 30
    while pub.get_subscription_count() < readers:
        if time.monotonic() > deadline:
            raise SystemExit('bench_dds: subscribers did not match within 30 s')
        time.sleep(0.01)
    time.sleep(0.5)
    data = [cdr.encode(topics.DEPTH, i, float(i)) for i in range(n)]  # a PointStamped
    c0, t0 = time.process_time(), time.monotonic()
    for i, msg in enumerate(data):
        pub.publish(msg)
        if i % burst == burst - 1:
            time.sleep(0.0005)  # the other side of a lockstep step: let it run
    cpu, wall = time.process_time() - c0, time.monotonic() - t0
    print(json.dumps({'cpu_s': cpu, 'wall_s': wall, 'n': n}), flush=True)
    time.sleep(1.0)  # acknowledgements before the writer goes
    node.destroy_node()
    rclpy.try_shutdown()


def subscriber(n: int) -> None:
    from geometry_msgs.msg import PointStamped
    import rclpy
    from rov_depth_control.ros.qos import LOCKSTEP_LATCHED_QOS
    from rov_depth_control.ros.rclpy_private import SubscriptionWaitSet, take_raw
    rclpy.init()
    node = rclpy.create_node('bench_dds_sub')
    sub = node.create_subscription(PointStamped, TOPIC, lambda m: None, LOCKSTEP_LATCHED_QOS,
                                   raw=True)
    got, wakes, c0 = 0, 0, None
    deadline = time.monotonic() + 120
    with SubscriptionWaitSet(node.context, [sub]) as wait_set:
        while got < n and time.monotonic() < deadline:
            wait_set.wait([sub], 100_000_000)
            wakes += c0 is not None  # from the first message on, as the CPU
            for _ in take_raw(sub):
                if c0 is None:
                    c0 = time.process_time()  # from the first message: not the idle wait
                got += 1
    cpu = time.process_time() - (c0 or time.process_time())
    print(json.dumps({'cpu_s': cpu, 'n': got, 'wakes': wakes}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def measure(readers: int, n: int, burst: int, env) -> dict:
    me = [sys.executable, str(Path(__file__).resolve())]
    subs = [subprocess.Popen(me + ['--role', 'sub', '--messages', str(n)], env=env,
                             stdout=subprocess.PIPE, text=True) for _ in range(readers)]
    pub = subprocess.Popen(me + ['--role', 'pub', '--messages', str(n), '--readers',
                                 str(readers), '--burst', str(burst)], env=env,
                           stdout=subprocess.PIPE, text=True)
    p_out = json.loads(pub.communicate(timeout=180)[0].strip().splitlines()[-1])
    s_out = [json.loads(s.communicate(timeout=180)[0].strip().splitlines()[-1]) for s in subs]
    if any(s['n'] != n for s in s_out):
        raise SystemExit(f'bench_dds: a subscriber got {[s["n"] for s in s_out]} of {n}')
    return {'readers': readers,
            'publish_us': 1e6 * p_out['cpu_s'] / n,
            'receive_us': 1e6 * sum(s['cpu_s'] for s in s_out) / (n * readers),
            'wakes_per_message': sum(s['wakes'] for s in s_out) / (n * readers)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--role', choices=('pub', 'sub'), help=argparse.SUPPRESS)
    ap.add_argument('--messages', type=int, default=5000)
    ap.add_argument('--readers', default='1,2,4')
    ap.add_argument('--burst', type=int, default=5, help='messages per burst (a plant step: 5)')
    a = ap.parse_args(argv)
    if a.role == 'pub':
        publisher(a.messages, int(a.readers), a.burst)
        return 0
    if a.role == 'sub':
        subscriber(a.messages)
        return 0
    import domain_coordinator

    from rov_depth_control.sil.dds import child_env, use_fastdds_profile
    rows = []
    with tempfile.TemporaryDirectory() as tmp, domain_coordinator.domain_id() as dom:
        use_fastdds_profile(Path(tmp))
        env = child_env(dom, 'bench_dds')
        for readers in (int(r) for r in a.readers.split(',')):
            rows.append(measure(readers, a.messages, a.burst, env))
    print(f'{a.messages} messages in bursts of {a.burst}, CPU per message [us] '
          f'({os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}):')
    print('| readers | publish | receive, per reader | wake-ups per received message |')
    print('|---|---|---|---|')
    for r in rows:
        print(f"| {r['readers']} | {r['publish_us']:.1f} | {r['receive_us']:.1f} | "
              f"{r['wakes_per_message']:.2f} |")
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
