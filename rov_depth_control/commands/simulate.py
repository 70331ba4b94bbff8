"""``rov-depth simulate``: the paper's cases in-process (ROS-free core), Table 1 and Figure 3."""

from __future__ import annotations

import sys
import time

from .common import add_scenario_arguments, controller_list, scenario_overrides, writable_dir
from ..analysis.report import write_report
from ..analysis.series import from_simulation
from ..cli import UsageError
from ..core.params import load_scenario
from ..core.plugins import failures_named, PluginFailure
from ..core.simulation import simulate


def add_arguments(parser) -> None:
    add_scenario_arguments(parser)
    parser.add_argument('--seeds', type=int, default=1, metavar='N',
                        help='Monte Carlo: N noise seeds (seed, seed+1, ...) run at once, '
                             'vectorized; reports mean, std and 95%% CI of each cell')
    parser.add_argument('--bags', action='store_true',
                        help='also write each case as a rosbag2 bag DIR/bags/<case>/, the '
                             "recorder's layout (for rov-depth analyze or any ROS 2 tool)")


def run(args) -> int:
    cases = controller_list(args.controllers)
    scenario = load_scenario(args.params_file, scenario_overrides(args))
    if args.seeds < 1:
        raise UsageError(f'--seeds must be at least 1 (got {args.seeds})')
    out = writable_dir(args.out)
    if args.seeds > 1:
        return _montecarlo(out, scenario, cases, args.seeds)
    series = {}
    for case in cases:
        t0 = time.perf_counter()
        try:
            with failures_named(case):  # a plugin's failure: one line naming it
                series[case] = from_simulation(simulate(scenario, case))
        except PluginFailure as exc:
            print(f'rov-depth simulate: error: {exc}', file=sys.stderr)
            return 1
        if args.bags:
            from ..bag.export import write_series_bag
            write_series_bag(out / 'bags' / case, series[case])
        print(f'{case}: {scenario["duration"]:g} s simulated in '
              f'{time.perf_counter() - t0:.2f} s', file=sys.stderr)
    result = write_report(out, series, dict(scenario, estimator=None), source='simulate')
    print((out / 'table1.md').read_text().rstrip('\n'))  # Table 1 on stdout, as written
    return 0 if result['cases'] else 1


def _montecarlo(out, scenario, cases, n_seeds) -> int:
    from ..analysis.montecarlo import markdown, run_montecarlo, write_montecarlo
    t0 = time.perf_counter()
    try:
        with failures_named(cases):
            mc = run_montecarlo(scenario, cases, n_seeds)
    except PluginFailure as exc:
        print(f'rov-depth simulate: error: {exc}', file=sys.stderr)
        return 1
    print(f'{n_seeds} seeds x {len(cases)} cases in {time.perf_counter() - t0:.1f} s',
          file=sys.stderr)
    write_montecarlo(out, mc, dict(scenario, estimator=None))
    print(markdown(mc).rstrip('\n'))
    return 0
