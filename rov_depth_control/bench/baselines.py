"""
The baseline programs of ``rov-depth bench``, each a process of its own.

A bare rclpy timer (``timer``), and the two ends of a bare round trip
(``rt-source`` sends PointStamped, ``rt-echo`` sends each back as a
WrenchStamped). Each writes its rows to a timing log::

    python -m rov_depth_control.bench timer --rate HZ --duration S --out FILE
    python -m rov_depth_control.bench rt-source --rate HZ --duration S --out FILE
    python -m rov_depth_control.bench rt-echo --out FILE
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import time
from typing import List, Optional, Sequence

from .stats import after_warmup, logged_cpu_percent, period_stats, WARMUP_S
from ..timing_log import CPU, ECHO_IN, TIMER, write_rows

RT_OUT_TOPIC = '/bench/round_trip/out'
RT_BACK_TOPIC = '/bench/round_trip/back'


def _init_node(name: str, executor_kind: str = 'single'):
    """
    Return rclpy, a node and its executor.

    The executor is a SingleThreadedExecutor (what ``rclpy.spin`` runs, as the nodes do) or, to
    compare, rclpy's experimental EventsExecutor.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    rclpy.init()
    node = rclpy.create_node(name)
    if executor_kind == 'events':
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
    else:
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    return rclpy, node, executor


class _CpuWindow:
    """CPU and wall time of this process between :meth:`start` and :meth:`close`."""

    def __init__(self):
        self.cpu0 = self.wall0 = None
        self.row = None

    def start(self) -> None:
        if self.cpu0 is None:
            self.cpu0, self.wall0 = time.process_time_ns(), time.monotonic_ns()

    def close(self) -> None:
        if self.cpu0 is not None:
            self.row = (CPU, time.process_time_ns() - self.cpu0,
                        time.monotonic_ns() - self.wall0, 0)

    def rows(self) -> list:
        return [] if self.row is None else [self.row]


def _spin_until(rclpy, executor, times: List[int], duration: float, window: _CpuWindow) -> None:
    """Spin like ``rclpy.spin`` until ``times`` spans warm-up + ``duration`` seconds."""
    end = None
    while rclpy.ok():
        executor.spin_once(timeout_sec=0.1)
        if times and end is None:
            end = times[0] + int((WARMUP_S + duration) * 1e9)
            window.start()
        if end is not None and times[-1] >= end:
            break
    window.close()


def baseline_timer(rate: float, duration: float, out: Path, executor_kind: str = 'single'
                   ) -> int:
    """
    Run a bare rclpy timer at ``rate``, whose callback only reads the clock.

    Reading the clock is what the plant's first statement does. Spun like ``rclpy.spin``; writes
    TIMER and CPU rows to ``out`` and prints a one-line summary.
    """
    from rclpy.executors import ExternalShutdownException
    rclpy, node, executor = _init_node('bench_timer', executor_kind)
    times: List[int] = []
    clock = node.get_clock()
    node.create_timer(1.0 / rate, lambda: times.append(clock.now().nanoseconds))
    window = _CpuWindow()
    try:
        _spin_until(rclpy, executor, times, duration, window)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        write_rows(out, [(TIMER, t, 1, i) for i, t in enumerate(times)] + window.rows())
        node.destroy_node()
        rclpy.try_shutdown()
    stats = period_stats(after_warmup(times), int(round(1e9 / rate)))
    print(f'timer {rate:g} Hz ({executor_kind} executor): {json.dumps(stats)}, '
          f'cpu {logged_cpu_percent(out)} % of one core')
    return 0


def baseline_echo(out: Path) -> int:
    """
    Run the echo of the bare round trip: every PointStamped back as a WrenchStamped.

    Each goes back with the same header, at once. Runs until SIGINT; writes its CPU over the time
    between the first and the last message to ``out``.
    """
    from geometry_msgs.msg import PointStamped, WrenchStamped
    from rclpy.executors import ExternalShutdownException

    from ..ros.qos import CONTROL_QOS, STREAM_QOS
    rclpy, node, executor = _init_node('bench_echo')
    pub = node.create_publisher(WrenchStamped, RT_BACK_TOPIC, STREAM_QOS)
    window = _CpuWindow()

    def echo(msg):
        back = WrenchStamped()
        back.header = msg.header
        back.wrench.force.z = msg.point.z
        pub.publish(back)
        window.start()
        window.close()  # (re)closed at every message: the window ends at the last one
    node.create_subscription(PointStamped, RT_OUT_TOPIC, echo, CONTROL_QOS)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        write_rows(out, window.rows())
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def baseline_rt_source(rate: float, duration: float, out: Path, connect_timeout: float = 20.0
                       ) -> int:
    """
    Run the source of the bare round trip.

    A timer at ``rate`` publishes a PointStamped stamped with the tick time (as the plant stamps
    samples); the echo's WrenchStamped is timed on receipt (as the plant times thrust). Writes
    TIMER, ECHO_IN, CPU rows.
    """
    from geometry_msgs.msg import PointStamped, WrenchStamped
    from rclpy.executors import ExternalShutdownException

    from ..ros.messages import ns_to_stamp
    from ..ros.qos import CONTROL_QOS, STREAM_QOS
    rclpy, node, executor = _init_node('bench_rt_source')
    pub = node.create_publisher(PointStamped, RT_OUT_TOPIC, STREAM_QOS)
    data: List[tuple] = []
    ticks: List[int] = []
    clock = node.get_clock()
    window = _CpuWindow()

    def back(msg):
        data.append((ECHO_IN, msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                     time.time_ns(), 0))

    def tick():
        now = clock.now().nanoseconds
        ticks.append(now)
        msg = PointStamped()
        msg.header.stamp = ns_to_stamp(now)
        msg.header.frame_id = 'world_ned'
        msg.point.z = float(len(ticks))
        pub.publish(msg)

    sub = node.create_subscription(WrenchStamped, RT_BACK_TOPIC, back, CONTROL_QOS)
    deadline = time.monotonic() + connect_timeout
    code = 0
    try:
        while pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1:
            if time.monotonic() > deadline:
                print('rt-source: the echo did not connect', file=sys.stderr)
                return 1
            executor.spin_once(timeout_sec=0.05)
        node.create_timer(1.0 / rate, tick)
        _spin_until(rclpy, executor, ticks, duration, window)
        # The replies of the last ticks are still on their way.
        drain = time.monotonic() + 0.2
        while time.monotonic() < drain:
            executor.spin_once(timeout_sec=0.02)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130
    finally:
        write_rows(out, data + [(TIMER, t, 1, i) for i, t in enumerate(ticks)] + window.rows())
        node.destroy_node()
        rclpy.try_shutdown()
    return code


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m rov_depth_control.bench``: run one baseline program."""
    parser = argparse.ArgumentParser(prog='python -m rov_depth_control.bench',
                                     description='baseline processes of rov-depth bench')
    sub = parser.add_subparsers(dest='what', required=True)
    for name in ('timer', 'rt-source'):
        p = sub.add_parser(name)
        p.add_argument('--rate', type=float, required=True)
        p.add_argument('--duration', type=float, required=True)
        p.add_argument('--out', type=Path, required=True)
    sub.add_parser('rt-echo').add_argument('--out', type=Path, required=True)
    sub.choices['timer'].add_argument('--executor', choices=('single', 'events'),
                                      default='single')
    args = parser.parse_args(argv)
    if args.what == 'timer':
        return baseline_timer(args.rate, args.duration, args.out, args.executor)
    if args.what == 'rt-source':
        return baseline_rt_source(args.rate, args.duration, args.out)
    return baseline_echo(args.out)
