"""
``rov-depth compare --sweep`` and ``--delay-margin``: the studies beyond the matrix.

``--sweep`` flies each controller over its main gains (compare/sweep.py) and
writes the Pareto fronts of steady tracking error against thrust chatter and
energy per scenario (compare/fronts.py): sweep.json, sweep.md,
sweep_<scenario>.png. ``--delay-margin`` bisects the smallest
``measurement_delay`` at which each loop fails (compare/margins.py):
margins.json, margins.md. Both run their chunks on the same executors as
the matrix.
"""

from __future__ import annotations

import json
from pathlib import Path
import sys
import time
from typing import Any, Dict, List, Sequence, Tuple

from ..cli import UsageError
from ..compare import engine, executors, fronts, margins, report, sweep
from ..compare.tasks import ChunkTask
from ..core import params, schedule

SWEEP_SEEDS = 16  # per point: the gain moves the means far more than the seeds' spread
MARGIN_SEEDS = 4  # per evaluation: a loop fails on its worst seed
MAX_DELAY = 0.5  # the bisection's upper end [s]: ten times a Bar30's slowest conversion


def _run(tasks: List[ChunkTask], args) -> List[Tuple[ChunkTask, Any]]:
    """Run the chunks on the executors; return (task, result) in the order of ``tasks``."""
    from tqdm import tqdm
    index = {t: i for i, t in enumerate(tasks)}
    with tqdm(total=len(tasks), unit='chunk', file=sys.stderr, mininterval=1.0) as bar:
        done = list(executors.run_tasks(sweep.run_point, tasks, args.scheduler, args.workers,
                                        lambda _r: bar.update()))
    return sorted(done, key=lambda tr: index[tr[0]])


def _write_json(path: Path, doc: Any) -> None:
    path.write_text(json.dumps(report.jsonable(doc), indent=2, allow_nan=False) + '\n')


def run_sweep(args, scenarios: Sequence[str], names: Sequence[str],
              overrides: Tuple[Tuple[str, Any], ...], out: Path, meta: Dict[str, Any]) -> int:
    """Fly the sweep, write its files, print sweep.md and a closing line with the wall time."""
    swept = [c for c in names if c in sweep.GAINS]
    skipped = [c for c in names if c not in sweep.GAINS]
    if not swept:
        raise UsageError(f"--sweep: no gains to sweep for {', '.join(names)} "
                         f"(swept: {', '.join(sweep.GAINS)})")
    n_seeds = args.seeds or SWEEP_SEEDS
    seeds = list(range(args.first_seed, args.first_seed + n_seeds))
    tasks = sweep.tasks(scenarios, swept, seeds, overrides, not args.keep_initial_error)
    print(f'compare --sweep: {len(scenarios)} scenarios, {len(swept)} controllers, '
          f'{len(tasks)} gain settings x {n_seeds} seeds'
          + (f" (no sweep for {', '.join(skipped)})" if skipped else ''), file=sys.stderr)
    t0 = time.perf_counter()
    done = _run(tasks, args)
    wall = time.perf_counter() - t0
    labels = report.scenario_labels(scenarios)
    points = [sweep.point(t, r, len(overrides))._replace(scenario=labels[t.scenario])
              for t, r in done]
    meta = dict(meta, n_seeds=n_seeds, wall_s=wall, points=len(points))
    _write_json(out / 'sweep.json', {'meta': meta, 'points': [p._asdict() for p in points]})
    md = fronts.markdown(points, meta)
    (out / 'sweep.md').write_text(md)
    for s in scenarios:
        fronts.plot(points, labels[s], out / f'sweep_{labels[s]}.png')
    print(md, end='')
    print(f'compare --sweep: {len(points)} gain settings x {n_seeds} seeds in {wall:.1f} s '
          f"on {meta['executor']}; wrote {out}/sweep.json, sweep.md, sweep_*.png",
          file=sys.stderr)
    return 0


def run_margins(args, scenarios: Sequence[str], names: Sequence[str],
                overrides: Tuple[Tuple[str, Any], ...], out: Path, meta: Dict[str, Any]) -> int:
    """Bisect every cell's delay margin, write margins.json and margins.md, print the table."""
    if 'measurement_delay' not in params.SPECS:
        raise UsageError('--delay-margin needs the scenario parameter measurement_delay')
    n_seeds = args.seeds or MARGIN_SEEDS
    seeds = tuple(range(args.first_seed, args.first_seed + n_seeds))
    start = not args.keep_initial_error
    own = {s: engine.scenario_values(s, overrides) for s in scenarios}
    period = {s: schedule.period_ns(own[s]['plant_rate']) / schedule.NS for s in scenarios}
    base = {s: own[s]['measurement_delay'] for s in scenarios}  # the delay is added to it
    high = {s: int(round(MAX_DELAY / period[s])) for s in scenarios}

    bound: Dict[Tuple[str, str], float] = {}  # from each cell's run without delay

    def fails(batch: Dict[Tuple[str, str], int]) -> Dict[Tuple[str, str], bool]:
        if not batch:
            return {}
        tasks = [ChunkTask(s, c, seeds, False,
                           overrides + (('measurement_delay', base[s] + n * period[s]),),
                           start)
                 for (s, c), n in batch.items()]
        out = {}
        for t, r in _run(tasks, args):
            key = (t.scenario, t.controller)
            if batch[key] == 0:
                bound[key] = margins.bound_for(r.metrics)
            out[key] = margins.failed(r.metrics, bound[key])
        return out

    print(f'compare --delay-margin: {len(scenarios)} scenarios x {len(names)} controllers, '
          f'{n_seeds} seeds, delays 0-{MAX_DELAY:g} s', file=sys.stderr)
    t0 = time.perf_counter()
    found = {}
    for s in scenarios:  # one range per plant rate; the cells of a scenario bisect together
        found.update(margins.bisect(fails, [(s, c) for c in names], 0, high[s]))
    wall = time.perf_counter() - t0
    labels = report.scenario_labels(scenarios)
    table = {labels[s]: {c: (None if found[(s, c)] is None else found[(s, c)] * period[s])
                         for c in names} for s in scenarios}
    bounds = {labels[s]: {c: bound[(s, c)] for c in names} for s in scenarios}
    meta = dict(meta, n_seeds=n_seeds, wall_s=wall, error_bound=margins.ERROR_BOUND,
                growth=margins.GROWTH, max_delay=MAX_DELAY,
                saturation_fraction=margins.SATURATION_FRACTION)
    _write_json(out / 'margins.json', {'meta': meta, 'delay_margin_s': table,
                                       'error_bound_m': bounds})
    md = margins_markdown(table, names, meta)
    (out / 'margins.md').write_text(md)
    print(md, end='')
    print(f'compare --delay-margin: {wall:.1f} s on {meta["executor"]}; wrote '
          f'{out}/margins.json, margins.md', file=sys.stderr)
    return 0


def margins_markdown(table: Dict[str, Dict[str, Any]], names: Sequence[str],
                     meta: Dict[str, Any]) -> str:
    """Return margins.md: the delay margin [ms] of every cell."""
    lines = ['# Delay margin [ms]', '',
             "The smallest delay added to every sensor (on top of the scenario's own "
             'measurement_delay) at which the loop goes unstable, saturates on more than '
             f"{100 * meta['saturation_fraction']:g}% of its ticks, or its steady RMS error "
             f"exceeds {meta['growth']:g}x its error without the added delay (at least "
             f"{1e3 * meta['error_bound']:g} mm), on one of {meta['n_seeds']} seeds "
             f"(bisection on whole plant periods); > {1e3 * meta['max_delay']:g}: no failure "
             'up to there; 0: failing without added delay.', '',
             '| scenario | ' + ' | '.join(names) + ' |', '|---' * (len(names) + 1) + '|']
    for s, row in table.items():
        cells = [f"> {1e3 * meta['max_delay']:g}" if row[c] is None else f'{1e3 * row[c]:g}'
                 for c in names]
        lines.append(f'| {s} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'
