"""
``rov-depth bench``: timing, latency and CPU of the node graph, beside baselines.

Runs bare baselines (an rclpy timer alone at the plant's and at the
controller's rate; a two-hop round trip through an echo process), then the
node graph with the recorder as ``rov-depth sil`` starts it, each on a private
ROS_DOMAIN_ID with localhost-only discovery. Writes DIR/bench.json and
DIR/bench.md (printed), the graph's bag to DIR/graph/<estimator>, timing logs
to DIR/timing, process logs to DIR/logs. See :mod:`rov_depth_control.bench`.
"""

from __future__ import annotations

import math
from pathlib import Path
import signal
import sys

from .common import terminate_like_ctrl_c as _terminate, writable_dir
from ..cli import UsageError


def add_arguments(parser) -> None:
    from ..bench import DEFAULT_DURATION, DEFAULT_ESTIMATOR, DEFAULT_EXECUTORS
    parser.add_argument('--out', required=True, type=Path, metavar='DIR',
                        help='output directory (created if needed)')
    parser.add_argument('--duration', type=float, default=DEFAULT_DURATION, metavar='S',
                        help='seconds measured, for the graph and for each baseline '
                             '(default: %(default)s)')
    parser.add_argument('--estimator', default=DEFAULT_ESTIMATOR, metavar='KIND',
                        help='estimator of the graph run (default: %(default)s, the heaviest)')
    parser.add_argument('--params-file', type=Path, metavar='FILE',
                        help='ROS 2 parameters YAML overriding config/default.yaml')
    parser.add_argument('--sched-fifo', default='', metavar='NODES',
                        help='experiment: comma-separated nodes whose threads run SCHED_FIFO '
                             '(e.g. plant,controller; needs root or CAP_SYS_NICE)')
    parser.add_argument('--executors', default=','.join(DEFAULT_EXECUTORS), metavar='KINDS',
                        help='one graph run per executor of the plant and the controller, in '
                             'this order: own_loop (their own loops), events (the '
                             'EventsExecutor of rclpy, typed callbacks), single '
                             '(SingleThreadedExecutor) '
                             '(default: %(default)s)')
    parser.add_argument('--live', nargs='?', const='after', default='',
                        choices=('after', 'before'), metavar='after|before',
                        help='one more graph run of the first executor, with the live node '
                             '(rov-depth sil --live) and a Foxglove WebSocket client '
                             'subscribed to every topic, against the run without; right '
                             'after it (default) or before it')
    parser.add_argument('--timeout', type=float, default=30.0, metavar='S',
                        help='seconds allowed for processes to come up, and without progress '
                             '(default: %(default)s)')


def run(args) -> int:
    from .. import bench, sil

    if not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f'--duration must be a positive number of seconds, not {args.duration:g}')
    try:
        cfg = bench.prepare(args.out, args.duration, args.estimator, args.params_file,
                            timeout=args.timeout,
                            fifo=[n.strip() for n in args.sched_fifo.split(',') if n.strip()],
                            executors=[n.strip() for n in args.executors.split(',')
                                       if n.strip()], live=args.live)
    except sil.SilError as exc:
        raise UsageError(str(exc)) from None
    writable_dir(args.out)
    old = {s: signal.signal(s, _terminate) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        bench.run_bench(cfg)
    except (sil.SilError, bench.BenchError) as exc:
        print(f'rov-depth bench: error: {exc}', file=sys.stderr)
        print(f'rov-depth bench: logs in {args.out / "logs"}', file=sys.stderr)
        return 1
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    print((args.out / 'bench.md').read_text(), end='')
    return 0
