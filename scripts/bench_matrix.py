#!/usr/bin/env python3
"""
Benchmark of ``rov-depth compare``'s full matrix against the machine's speed (not a test).

A virtual machine's speed moves from minute to minute (here by up to 1.7x),
and the matrix's time with it. So each round times a fixed arithmetic loop
on every core at once (the calibration: no memory traffic, no library calls,
compiled once), then the matrix as a user runs it, then the loop again; the
matrix's time is then read beside the speed the machine had meanwhile.

    .venv/bin/python scripts/bench_matrix.py [--rounds 6] [-- compare options]

Prints one line per round (UTC time, the loop's seconds before and after on
each core and their mean, the matrix's seconds as ``rov-depth compare`` prints
them, and those seconds in loops: a figure the machine's speed moves less) and,
last, the rounds whose mean loop was within 10% of the lowest: the matrix's
time at the machine's full speed.
"""

from __future__ import annotations

import argparse
import datetime
import os
from pathlib import Path
import re
import subprocess
import sys
import tempfile
import time

LOOP_REPS = 300_000
_MATRIX = re.compile(r'compare: (\d+) M plant steps in ([0-9.]+) s')


def _loop_seconds() -> float:
    """Time the calibration loop: a degree-5 polynomial over 1024 numbers, LOOP_REPS times."""
    import numba
    import numpy as np

    @numba.njit(cache=False)
    def work(a, n):
        s = 0.0
        for _ in range(n):
            for i in range(a.shape[0]):
                x = a[i]
                s += ((((x * 1.1 + 0.3) * x + 0.7) * x + 0.1) * x + 0.2) * x
        return s

    a = np.linspace(0.0, 1.0, 1024)
    work(a, 1)  # compiled before the clock
    t0 = time.perf_counter()
    work(a, LOOP_REPS)
    return time.perf_counter() - t0


def calibrate(cores: int) -> list:
    """Run the loop in ``cores`` processes at once; return each one's seconds."""
    procs = [subprocess.Popen([sys.executable, __file__, '--loop'], stdout=subprocess.PIPE,
                              text=True) for _ in range(cores)]
    return [float(p.communicate()[0]) for p in procs]


def matrix(compare_args: list, out: Path) -> tuple:
    """Run ``rov-depth compare`` once; return (plant steps in millions, seconds)."""
    exe = Path(sys.executable).parent / 'rov-depth'
    done = subprocess.run([str(exe), 'compare', '--out', str(out), *compare_args],
                          capture_output=True, text=True)
    found = _MATRIX.search(done.stderr)
    if done.returncode != 0 or found is None:
        raise SystemExit(f'bench_matrix: rov-depth compare failed (exit {done.returncode}): '
                         + (done.stderr.strip().splitlines() or ['no output'])[-1])
    return int(found.group(1)), float(found.group(2))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--rounds', type=int, default=6)
    parser.add_argument('--loop', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('compare_args', nargs='*', help='given to rov-depth compare')
    args = parser.parse_args(argv)
    if args.loop:
        print(f'{_loop_seconds():.4f}')
        return 0
    if args.rounds < 1:
        parser.error('--rounds must be at least 1')
    from rov_depth_control.bench.meters import cpu_model
    cores = os.cpu_count() or 1
    print(f'machine: {cpu_model()}, {cores} cores; loop: {LOOP_REPS} x 1024 polynomial steps')
    rounds = []
    with tempfile.TemporaryDirectory(prefix='bench-matrix-') as tmp:
        for _ in range(args.rounds):
            before = calibrate(cores)
            steps, seconds = matrix(args.compare_args, Path(tmp))
            after = calibrate(cores)
            when = datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M:%S')
            loop = sum(before + after) / len(before + after)
            rounds.append((loop, seconds))
            print(f'{when} UTC  loop {" ".join(f"{x:.3f}" for x in before)} s before, '
                  f'{" ".join(f"{x:.3f}" for x in after)} s after (mean {loop:.3f})  '
                  f'matrix {steps} M steps in {seconds:.1f} s = {seconds / loop:.1f} loops',
                  flush=True)
    fastest = min(loop for loop, _ in rounds)
    full = [s for loop, s in rounds if loop <= 1.1 * fastest]
    ratios = [s / loop for loop, s in rounds]
    print(f'{len(full)} of {len(rounds)} rounds at full speed (mean loop within 10% of the '
          f'lowest, {fastest:.3f} s): the matrix {min(full):.1f}-{max(full):.1f} s')
    print(f'all rounds: the matrix {min(s for _, s in rounds):.1f}-'
          f'{max(s for _, s in rounds):.1f} s, {min(ratios):.1f}-{max(ratios):.1f} loops')
    return 0


if __name__ == '__main__':
    sys.exit(main())
