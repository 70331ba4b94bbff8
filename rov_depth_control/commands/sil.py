"""
``rov-depth sil``: the paper's cases on the ROS 2 node graph, one process per node.

Each case runs on a private ROS_DOMAIN_ID; the bags go to DIR/<case>, the
nodes' logs to DIR/logs/<case>/<node>.log, the run's record to DIR/sil_run.json,
Table 1 and Figure 3 to DIR (as ``rov-depth simulate`` writes them).
"""

from __future__ import annotations

import json
import signal
import sys

from .common import (add_scenario_arguments, controller_list, scenario_overrides,
                     terminate_like_ctrl_c as _terminate, writable_dir)
from ..cli import UsageError
from ..live import DEFAULT_ADDRESS as DEFAULT_LIVE


# A run that completed, but with a case beyond its deadline budget (its status in
# sil_run.json and its cells in table1.md say which and why): distinct from a
# failure (1) and from bad input (2).
EXIT_DEGRADED = 3


def add_arguments(parser) -> None:
    add_scenario_arguments(parser)
    parser.add_argument('--lockstep', action='store_true',
                        help='step the nodes in lockstep on simulated time (use_sim_time) '
                             'instead of real time')
    parser.add_argument('--accept-degraded', action='store_true',
                        help=f'exit 0 also when a real-time case missed its deadlines '
                             f'(default: exit {EXIT_DEGRADED})')
    parser.add_argument('--live', nargs='?', const=DEFAULT_LIVE, default=None,
                        metavar='HOST:PORT',
                        help='serve the graph over the Foxglove WebSocket protocol while it '
                             'runs (a live node per case); HOST:PORT default '
                             f'{DEFAULT_LIVE} (this machine only)')
    parser.add_argument('--timeout', type=float, default=30.0, metavar='S',
                        help='seconds allowed for the graph to come up, and without progress '
                             '(default: %(default)s)')


def run(args) -> int:
    from .. import sil

    cases = controller_list(args.controllers)
    try:  # every check before anything is created or started
        cfg = sil.prepare(args.out, cases, args.params_file, scenario_overrides(args),
                          lockstep=args.lockstep, timeout=args.timeout, live=args.live)
    except sil.SilError as exc:
        raise UsageError(str(exc)) from None
    out = writable_dir(args.out)
    old = {s: signal.signal(s, _terminate) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        sil.run_sil(cfg)
        status = json.loads((out / 'sil_run.json').read_text()).get('status')
    except sil.UnavailableError as exc:
        print(f'rov-depth sil: error: {exc}', file=sys.stderr)
        return 2
    except sil.SilError as exc:
        print(f'rov-depth sil: error: {exc} (logs: {out / "logs"})', file=sys.stderr)
        return 1
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    print((out / 'table1.md').read_text(), end='')
    if status == 'degraded' and not args.accept_degraded:
        print('rov-depth sil: degraded: a case missed its deadline budget (see the notes '
              f'under the table, {out / "sil_run.json"}); --accept-degraded to exit 0',
              file=sys.stderr)
        return EXIT_DEGRADED
    return 0
