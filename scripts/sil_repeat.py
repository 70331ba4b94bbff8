#!/usr/bin/env python3
"""
Repeatability of the real-time graph: ``rov-depth sil`` N times against ``simulate``.

For each scenario (``--scenarios``: names of config/scenarios or paths, ``all``
for every one; default the paper's config/default.yaml), runs ``rov-depth
simulate`` once and ``rov-depth sil`` N times in a row (each a full run of
the chosen cases, real time, ``--accept-degraded`` so that every run's numbers
are kept), then prints, per Table 1 cell, the distribution of the relative
difference from simulate over the runs whose case was "ok", and the count of
degraded cases. ``--busy-core`` keeps one core busy with an unrelated
CPU-bound process during the sil runs. Writes DIR/repeat.json and DIR/repeat.md.

    .venv/bin/python scripts/sil_repeat.py --runs 10 --out results/repeat
    .venv/bin/python scripts/sil_repeat.py --scenarios all --estimators perceptron,pid \
        --runs 1 --out results/repeat_scenarios
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
from pathlib import Path
import platform
import subprocess
import sys
import time

import numpy as np

BIN = Path(sys.executable).parent
CELLS = ('u_mse', 'z_err_mse')


def cpu_model() -> str:
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def run(cmd, **kw) -> int:
    return subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, **kw
                          ).returncode


def scenario_files(spec):
    """{name: path} of ``--scenarios`` (None: {'default': None}, the paper's values)."""
    from rov_depth_control.core.params import ParameterError, scenario_file, scenario_names
    if spec is None:
        return {'default': None}
    names = scenario_names() if spec == 'all' else [s.strip() for s in spec.split(',')]
    try:
        files = {Path(n).stem: scenario_file(n) for n in names}
    except ParameterError as exc:
        raise ValueError(str(exc)) from None
    if len(files) != len(names):
        raise ValueError('two scenarios have the same name')
    return files


def sil_run(d: Path, extra, ref, i: int, scenario: str):
    """
    Run ``rov-depth sil`` once into ``d``.

    Returns its exit, wall time and each case's status and relative
    differences from ``ref`` (simulate's cells).
    """
    t0 = time.monotonic()
    code = run([str(BIN / 'rov-depth'), 'sil', '--accept-degraded', '--out', str(d), *extra])
    rec = {'scenario': scenario, 'run': i, 'exit': code,
           'wall_s': round(time.monotonic() - t0, 1)}
    try:
        doc = json.loads((d / 'sil_run.json').read_text())
        table = json.loads((d / 'table1.json').read_text())['cases']
    except (OSError, ValueError):
        doc, table = {'cases': {}}, {}
    rec['cases'] = {}
    for case, cell in table.items():
        status = doc['cases'].get(case, {}).get('status', '?')
        rec['cases'][case] = {'status': status,
                              **{k: (cell[k] - ref[case][k]) / ref[case][k] for k in CELLS}}
    print(f"{scenario} run {i}: exit {code}, {rec['wall_s']} s, "
          + ', '.join(f"{c}: {r['status'][:8]} u {100 * r['u_mse']:+.2f}% "
                      f"z {100 * r['z_err_mse']:+.2f}%" for c, r in rec['cases'].items()),
          flush=True)
    return rec


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--runs', type=int, default=10)
    ap.add_argument('--out', type=Path, required=True)
    ap.add_argument('--estimators', default='none,perceptron,rbf_gd,rbf_pinv')
    ap.add_argument('--duration', type=float, default=None)
    ap.add_argument('--busy-core', action='store_true',
                    help='one CPU-bound process runs during the sil runs')
    ap.add_argument('--bound', type=float, default=0.10,
                    help='relative difference from simulate an ok cell must stay within')
    ap.add_argument('--scenarios', default=None,
                    help="comma-separated scenarios (names or paths), 'all': every one of "
                         'config/scenarios (default: config/default.yaml alone)')
    args = ap.parse_args(argv)
    if args.runs < 1:
        print('sil_repeat: error: --runs must be at least 1', file=sys.stderr)
        return 2
    out = args.out
    if out.exists() and any(out.iterdir()):
        print(f'sil_repeat: error: {out} is not empty', file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    extra = ['--estimators', args.estimators]
    if args.duration is not None:
        extra += ['--duration', str(args.duration)]
    try:
        scenarios = scenario_files(args.scenarios)
    except ValueError as exc:
        print(f'sil_repeat: error: {exc}', file=sys.stderr)
        return 2
    busy = None
    if args.busy_core:
        busy = subprocess.Popen([sys.executable, '-c', 'while True: pass'])
    refs, runs = {}, []
    try:
        for name, path in scenarios.items():
            sc = extra + (['--params-file', str(path)] if path else [])
            base = out / name if path else out
            if run([str(BIN / 'rov-depth'), 'simulate', '--out', str(base / 'simulate'), *sc]):
                print(f'sil_repeat: error: rov-depth simulate failed ({name})', file=sys.stderr)
                return 1
            refs[name] = json.loads((base / 'simulate' / 'table1.json').read_text())['cases']
            for i in range(args.runs):
                runs.append(sil_run(base / f'sil_{i + 1:02d}', sc, refs[name], i + 1, name))
    finally:
        if busy is not None:
            busy.kill()
            busy.wait()
    doc = {'date': datetime.date.today().isoformat(), 'cpu': cpu_model(),
           'cores': os.cpu_count(), 'busy_core': args.busy_core, 'runs': runs,
           'bound': args.bound, 'command': ' '.join(sys.argv)}
    lines = [f"sil vs simulate over {args.runs} run(s) per scenario ({doc['date']}, "
             f"{doc['cpu']}, {doc['cores']} cores{', one core busy' if args.busy_core else ''})",
             '', '| scenario | case | cell | simulate | ok runs | min | median | max | degraded |',
             '|---|---|---|---|---|---|---|---|---|']
    failures = 0
    for name, ref in refs.items():
        mine = [r for r in runs if r['scenario'] == name]
        for case in ref:
            st = [r['cases'].get(case, {}).get('status', 'missing') for r in mine]
            ok = [r['cases'][case] for r in mine
                  if r['cases'].get(case, {}).get('status') == 'ok']
            degraded = sum(s.startswith('degraded') for s in st)
            failures += sum(not (s == 'ok' or s.startswith('degraded')) for s in st)
            for k in CELLS:
                v = np.array([c[k] for c in ok]) * 100
                cells = (f'{v.min():+.2f}% | {np.median(v):+.2f}% | {v.max():+.2f}%' if v.size
                         else '- | - | -')
                lines.append(f'| {name} | {case} | {k} | {ref[case][k]:.7g} | {v.size} | '
                             f'{cells} | {degraded} |')
                failures += int(np.sum(np.abs(v) > 100 * args.bound))
    why = sorted({r['cases'][c]['status'] for r in runs for c in r['cases']
                  if r['cases'][c]['status'] != 'ok'})
    if why:
        lines += ['', 'degraded cases, as sil named them:', ''] + [f'- {w}' for w in why]
    lines += ['', f'ok cells beyond {100 * args.bound:g}% or failed cases: {failures}']
    doc['beyond_bound_or_failed'] = failures
    (out / 'repeat.json').write_text(json.dumps(doc, indent=2) + '\n')
    (out / 'repeat.md').write_text('\n'.join(lines) + '\n')
    print('\n'.join(lines))
    return 0 if failures == 0 else 1


if __name__ == '__main__':
    sys.exit(main())
