#!/usr/bin/env python3
"""
Benchmark of the ROS-free core (not a test): speed of each estimator.

Reports, for every estimator, the compute time of one control step of the
estimator alone (``step``: train + predict, the paper's "time" comparison) as
median and p99 in microseconds, and the speed of a whole in-process run in
simulated seconds per wall-clock second, with the machine it ran on.

    .venv/bin/python scripts/bench_core.py [--duration 40] [--repeat 3] [--json out.json]

``--repeat N`` measures each estimator's steps and whole run N times and
reports the fastest of each (the steps: the repetition with the lowest
median); on a shared machine the slower ones measure the neighbours. With PYTHONPATH set
to another checkout, the same script measures that checkout's core.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import numpy as np

from rov_depth_control.bench.meters import cpu_model
from rov_depth_control.core import estimators, law, params, simulation
try:
    from rov_depth_control.core.estimator_base import EstimatorInput
except ImportError:  # a checkout from before estimator_base.py (e.g. 0b1849d)
    from rov_depth_control.core.estimators import EstimatorInput


def machine() -> dict:
    return {'cpu': cpu_model(), 'cores': os.cpu_count(), 'python': platform.python_version(),
            'numpy': np.__version__, 'os': platform.platform()}


def step_times(kind: str, values: dict, n: int) -> np.ndarray:
    """Per-call time [us] of est.step on the inputs of a real closed-loop run."""
    run = simulation.simulate(values, kind)
    t_p = simulation.period_ns(values['plant_rate'])
    j = run.t_ns // t_p
    lam = values['lambda']
    z, z_dot = run.z[j], run.z_dot[j]
    sigma = law.sliding_variable(z - run.z_d, z_dot - run.z_dot_d, lam)
    target = run.u - values['mass'] * run.z_ddot[j]
    # INDI separates u from z_ddot: it needs the sample's thrust (the applied one here).
    thrust = getattr(run, 'thrust', run.u)
    fields = getattr(EstimatorInput, '_fields', ())
    est = estimators.make_estimator(kind, values)
    out = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        k = i % len(z)
        sample = (float(z[k]), float(z_dot[k]), float(sigma[k]), float(target[k]))
        if 'thrust' in fields:
            sample += (float(thrust[k]),)
        inp = EstimatorInput(*sample)
        t0 = clock()
        est.step(inp)
        out[i] = clock() - t0
    return out / 1e3


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--duration', type=float, default=40.0)
    ap.add_argument('--steps', type=int, default=20000)
    ap.add_argument('--repeat', type=int, default=1, help='measures per estimator; the fastest')
    ap.add_argument('--json', help='also write the results here')
    args = ap.parse_args()
    values = params.load_scenario(overrides={'duration': args.duration})
    rows = {}
    for kind in estimators.ESTIMATORS:
        us = min((step_times(kind, values, args.steps) for _ in range(max(1, args.repeat))),
                 key=np.median)
        wall = math.inf
        for _ in range(max(1, args.repeat)):
            t0 = time.perf_counter()
            simulation.simulate(values, kind)
            wall = min(wall, time.perf_counter() - t0)
        rows[kind] = {'step_us_median': float(np.median(us)),
                      'step_us_p99': float(np.percentile(us, 99)),
                      'sim_seconds_per_wall_second': args.duration / wall}
    doc = {'machine': machine(), 'duration_s': args.duration, 'estimators': rows}
    core = os.path.dirname(os.path.dirname(os.path.abspath(estimators.__file__)))
    print(f'core: {core}')
    print(f"machine: {doc['machine']['cpu']}, {doc['machine']['cores']} cores, "
          f"Python {doc['machine']['python']}, numpy {doc['machine']['numpy']}")
    print('| estimator | step median [us] | step p99 [us] | sim s / wall s |')
    print('|---|---|---|---|')
    for kind, r in rows.items():
        print(f"| {kind} | {r['step_us_median']:.1f} | {r['step_us_p99']:.1f} | "
              f"{r['sim_seconds_per_wall_second']:.0f} |")
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(doc, f, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())
