#!/usr/bin/env python3
"""
Where the comparison's time goes (not a test): every cell of the matrix, one after another.

Flies each scenario x controller cell's seeds as one chunk on the compiled
engine (``compiled.run_chunk``, what ``rov-depth compare`` runs per chunk) in
this one process, in compare's order (a scenario's controllers one after
another, so the first of each draws the noise the others reuse), and prints
the seconds per scenario and per controller, with the machine.

    .venv/bin/python scripts/bench_cells.py [--seeds 1000]
"""

from __future__ import annotations

import argparse
import collections
import time

from rov_depth_control.bench.meters import cpu_model
from rov_depth_control.compare import compiled
from rov_depth_control.compare.tasks import ChunkTask
from rov_depth_control.core import controllers, params


def main() -> None:
    """Fly every cell once and print the seconds by scenario and by controller."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--seeds', type=int, default=1000)
    args = parser.parse_args()
    seeds = tuple(range(1, args.seeds + 1))
    by_scenario = collections.defaultdict(float)
    by_controller = collections.defaultdict(float)
    for scenario in params.scenario_names():
        for controller in controllers.BUILTIN_CONTROLLERS:
            t0 = time.perf_counter()
            compiled.run_chunk(ChunkTask(scenario, controller, seeds, False, ()))
            wall = time.perf_counter() - t0
            by_scenario[scenario] += wall
            by_controller[controller] += wall
    print(f'machine: {cpu_model()}; {args.seeds} seeds per cell, '
          f'{sum(by_scenario.values()):.1f} s in all')
    for title, table in (('scenario', by_scenario), ('controller', by_controller)):
        print(f'| {title} | s |\n|---|---:|')
        for name, seconds in sorted(table.items(), key=lambda kv: -kv[1]):
            print(f'| {name} | {seconds:.2f} |')


if __name__ == '__main__':
    main()
