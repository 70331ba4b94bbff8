"""``rov-depth simulate``: the paper's cases in-process (ROS-free core), Table 1 and Figure 3."""

from __future__ import annotations

import sys
import time

from ..analysis.report import write_report
from ..analysis.series import from_simulation
from ..core.params import load_scenario
from ..core.simulation import simulate
from .common import add_scenario_arguments, estimator_list, scenario_overrides, writable_dir


def add_arguments(parser) -> None:
    add_scenario_arguments(parser)


def run(args) -> int:
    cases = estimator_list(args.estimators)
    scenario = load_scenario(args.params_file, scenario_overrides(args))
    out = writable_dir(args.out)
    series = {}
    for case in cases:
        t0 = time.perf_counter()
        series[case] = from_simulation(simulate(scenario, case))
        print(f'{case}: {scenario["duration"]:g} s simulated in '
              f'{time.perf_counter() - t0:.2f} s', file=sys.stderr)
    result = write_report(out, series, dict(scenario, estimator=None), source='simulate')
    print((out / 'table1.md').read_text(), end='')
    return 0 if result['cases'] else 1
