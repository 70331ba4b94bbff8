"""
``rov-depth compare``: every scenario x every controller over N seeds, with 95 % intervals.

The matrix is cut into chunks of seeds (compare/tasks.py), flown by the
core's closed loop with running metrics only (compare/engine.py), on local
worker processes or a Dask cluster (compare/executors.py), and reported as
compare.json, compare.md and figures (compare/summary.py, figures.py,
report.py). Memory is bounded
by the chunk, not by N.
"""

from __future__ import annotations

import datetime
import os
from pathlib import Path
import platform
import resource
import sys
import time
from typing import Dict, List

import numpy as np

from . import compare_studies as studies
from .common import controller_list, writable_dir
from ..cli import UsageError
from ..compare import compiled, engine, executors, report, summary as cmp
from ..compare.tasks import ChunkTask
from ..core import controllers, params, plugins


MATRIX_SEEDS = 1000
# Seeds of the chunk both engines fly for the closing line's comparison.
BASELINE_SEEDS = 100


def add_arguments(parser) -> None:
    parser.add_argument('--out', required=True, type=str, metavar='DIR',
                        help='output directory (created if needed)')
    parser.add_argument('--scenarios', default='all', metavar='LIST',
                        help='comma-separated scenarios of config/scenarios/ (or paths to '
                             f"params files), or all ({', '.join(params.scenario_names())})")
    parser.add_argument('--controllers', default='all', metavar='LIST',
                        help='comma-separated controllers, or all '
                             f"({', '.join(controllers.CONTROLLERS)})")
    parser.add_argument('--seeds', type=int, metavar='N',
                        help='noise seeds per cell: first-seed, first-seed+1, ... (default '
                             f'{MATRIX_SEEDS}; per point {studies.SWEEP_SEEDS} with --sweep, '
                             f'{studies.MARGIN_SEEDS} with --delay-margin)')
    parser.add_argument('--first-seed', type=int, default=1, metavar='S',
                        help='the first seed (default %(default)s)')
    parser.add_argument('--reference', default='exact_model', metavar='CONTROLLER',
                        help='paired differences are against this controller (default '
                             '%(default)s: FL with the true drag, the bound of an estimator)')
    parser.add_argument('--duration', type=float, metavar='S',
                        help="simulated duration of every scenario (default: each scenario's)")
    parser.add_argument('--chunk', type=int, default=1000, metavar='N',
                        help='seeds per task; memory is bounded by it (default %(default)s)')
    parser.add_argument('--workers', type=int, metavar='N',
                        help='local processes running chunks, this one included (default: one per '
                             'CPU)')
    parser.add_argument('--threshold', type=float, default=cmp.PRACTICAL_THRESHOLD,
                        metavar='M', help='depth differences below this are equal in practice '
                                          "(default %(default)s m, a Bar30 reading's RMS "
                                          'noise)')
    parser.add_argument('--keep-initial-error', action='store_true',
                        help="start from each scenario's initial state (default: on the "
                             'reference, so no controller is scored on an initial step)')
    parser.add_argument('--sweep', action='store_true',
                        help='each controller over its main gains: Pareto fronts of steady '
                             'error against thrust chatter and energy (sweep.md, sweep_*.png)')
    parser.add_argument('--delay-margin', action='store_true',
                        help="the smallest delay added to the scenario's measurement_delay at "
                             'which each loop fails (unstable, saturated on more than 1%% of '
                             'its ticks, or its error doubled), by bisection (margins.md)')
    parser.add_argument('--scheduler', metavar='ADDRESS',
                        help='a Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: local '
                             'processes, nothing to start)')


def scenario_list(text: str, overrides=()) -> List[str]:
    """Parse ``--scenarios``; every scenario is loaded (and so checked) here."""
    names = [n.strip() for n in text.split(',') if n.strip()]
    if names == ['all']:
        known = params.scenario_names()
        names = ['paper'] + [n for n in known if n != 'paper'] if 'paper' in known else list(known)
    if not names:
        raise UsageError('--scenarios is empty')
    files = [params.scenario_file(n).resolve() for n in names]  # ParameterError: unknown
    if len(set(files)) != len(files):
        raise UsageError('--scenarios names a scenario twice')
    for n in names:
        engine.scenario_values(n, overrides)  # ParameterError: one line, naming the value
    return names


def make_tasks(scenarios, names, seeds: np.ndarray, chunk: int, overrides=(),
               start_on_reference: bool = True) -> List[ChunkTask]:
    """Chunks of every cell; the first chunk of each keeps its first seed's trace."""
    tasks = []
    for s in scenarios:
        for c in names:
            for i in range(0, len(seeds), chunk):
                tasks.append(ChunkTask(s, c, tuple(int(x) for x in seeds[i:i + chunk]), i == 0,
                                       overrides, start_on_reference))
    # A scenario's chunks one after the other, so that a worker reuses their noise
    # (compiled._Streams); within it the slowest controller first.
    order = {s: i for i, s in enumerate(scenarios)}
    return sorted(tasks, key=lambda t: (order[t.scenario], t.controller != 'rbf_pinv'))


def _baseline_steps_per_s(n_seeds: int) -> Dict[str, float]:
    """
    Plant steps per second in this process, here and now, of one chunk (paper, rbf_pinv, 4 s).

    The numpy engine (engine.run_chunk: core.simulation.closed_loop on arrays,
    which ``rov-depth simulate --seeds`` flies too) and the compiled one
    (compiled.run_chunk, what the matrix ran), on the same chunk.
    """
    task = ChunkTask('paper', 'rbf_pinv', tuple(range(1, n_seeds + 1)), False,
                     (('duration', 4.0),))
    compiled.run_chunk(task._replace(seeds=(1,)))  # compiled (or loaded) before the clock
    out = {}
    for name, fn in (('numpy', engine.run_chunk), ('compiled', compiled.run_chunk)):
        t0 = time.perf_counter()
        steps = fn(task).steps
        out[name] = steps / (time.perf_counter() - t0)
    return out


def fly_chunk(task: ChunkTask):
    """
    Return compiled.run_chunk(task); a plugin's failure as one line naming it.

    Module-level, so that the workers (local processes, Dask) can run it.
    """
    with plugins.failures_named(task.controller, f" in scenario '{task.scenario}'"):
        return compiled.run_chunk(task)


def _engine_lines(results, scenarios, names, overrides, keep_initial) -> Dict[str, Dict]:
    """
    Return, per plugin controller, its engine and its seconds per cell (the chunks' sum).

    A plugin flies the numpy engine: the compiled kernels hold only the
    built-in laws and estimators (compiled.supported).
    """
    reg = plugins.registry()
    out = {}
    for c in names:
        plugin = next((reg.plugin(n) for n in controllers.CONTROLLERS[c]
                       if reg.plugin(n) is not None), None)
        if plugin is None:
            continue
        compiled_cells = sum(compiled.supported(engine.chunk_values(ChunkTask(
            s, c, (1,), False, overrides, not keep_initial))) for s in scenarios)
        wall = sum(r.wall_s for r in results if r.controller == c)
        out[c] = {'plugin': plugin.label, 'compiled_cells': compiled_cells,
                  'cells': len(scenarios), 's_per_cell': wall / len(scenarios)}
    return out


def run(args) -> int:
    overrides = () if args.duration is None else (('duration', args.duration),)
    scenarios = scenario_list(args.scenarios, overrides)
    names = controller_list(args.controllers)
    if args.reference not in controllers.CONTROLLERS:
        raise UsageError(f"unknown --reference '{args.reference}' "
                         f"(known: {', '.join(controllers.CONTROLLERS)})")
    study = args.sweep or args.delay_margin
    if args.sweep and args.delay_margin:
        raise UsageError('--sweep and --delay-margin are separate runs: give one')
    if args.reference not in names and not study:
        names.insert(0, args.reference)
    if args.seeds is not None and args.seeds < (1 if study else 2):
        raise UsageError(f'--seeds must be at least {1 if study else 2}'
                         f"{'' if study else ' for an interval'} (got {args.seeds})")
    if args.chunk < 1 or (args.workers is not None and args.workers < 1):
        raise UsageError('--chunk and --workers must be at least 1')
    if not args.threshold >= 0.0:
        raise UsageError(f'--threshold must be a depth >= 0 m (got {args.threshold})')
    out = writable_dir(Path(args.out))
    if study:
        try:
            where = executors.describe(args.scheduler, args.workers)
        except executors.SchedulerError as exc:
            raise UsageError(str(exc)) from None
        meta = {'command': ' '.join(sys.argv), 'date': _now(), 'executor': where,
                'machine': {'cpu': _cpu(), 'python': platform.python_version(),
                            'numpy': np.__version__}}
        run_study = studies.run_sweep if args.sweep else studies.run_margins
        return run_study(args, scenarios, names, overrides, out, meta)
    args.seeds = args.seeds or MATRIX_SEEDS
    seeds = args.first_seed + np.arange(args.seeds, dtype=np.int64)
    tasks = make_tasks(scenarios, names, seeds, args.chunk, overrides,
                       not args.keep_initial_error)
    try:
        where = executors.describe(args.scheduler, args.workers)
    except executors.SchedulerError as exc:
        raise UsageError(str(exc)) from None
    print(f'compare: {len(scenarios)} scenarios x {len(names)} controllers x {args.seeds} seeds '
          f'= {len(tasks)} tasks on {where}', file=sys.stderr)
    from tqdm import tqdm
    t0 = time.perf_counter()
    try:
        with tqdm(total=len(tasks), unit='chunk', file=sys.stderr, mininterval=1.0) as bar:
            results = list(executors.run_tasks(fly_chunk, tasks, args.scheduler,
                                               args.workers, lambda _r: bar.update()))
    except plugins.PluginFailure as exc:
        print(f'rov-depth compare: error: {exc}', file=sys.stderr)
        return 1
    wall = time.perf_counter() - t0
    engines = _engine_lines(results, scenarios, names, overrides, args.keep_initial_error)
    # The matrix's memory, before the baseline below and the figures add theirs.
    rss = {'this_process': _rss_mib(resource.RUSAGE_SELF),
           'largest_chunk_process': max(r.peak_rss_mib for r in results)}
    # Tables and figure files name a scenario by its file's stem, not the path given.
    labels = report.scenario_labels(scenarios)
    cells = {(labels[s], c): cell for (s, c), cell in cmp.assemble(results).items()}
    worlds = {labels[s]: engine.scenario_values(s, overrides) for s in scenarios}
    limits = {s: v['thrust_limit'] for s, v in worlds.items()}
    # The exact drag model is the nominal model only where the plant's drag is the nominal one.
    oracles = {s: ('exact_model',) for s, v in worlds.items()
               if v['plant_drag_scale'] != 1.0 or v['plant_drag_scale_spread'] != 0.0}
    summary = cmp.compare_summary(cells, [labels[s] for s in scenarios], names, args.reference,
                                  args.threshold, limits, oracles)
    steps = sum(r.steps for r in results)
    baseline = _baseline_steps_per_s(min(args.chunk, args.seeds, BASELINE_SEEDS))
    meta = {
        'command': ' '.join(sys.argv), 'date': _now(),
        'machine': {'cpu': _cpu(), 'python': platform.python_version(),
                    'numpy': np.__version__},
        'executor': where, 'seeds': [int(seeds[0]), int(seeds[-1])], 'chunk': args.chunk,
        'wall_s': wall, 'plant_steps': steps, 'plant_steps_per_s': steps / wall,
        'chunk_steps_per_s_per_worker': steps / sum(r.wall_s for r in results),
        'baseline_chunk_steps_per_s': baseline,
        'peak_rss_mib': rss,
        'plugins': engines,
        'scenario_files': {labels[s]: str(params.scenario_file(s)) for s in scenarios},
    }
    report.write_compare(out, cells, summary, limits, meta, args.workers or os.cpu_count() or 1)
    for c, e in engines.items():  # the plugins: which engine flew them, how fast
        where = ('numpy engine (not compiled)' if not e['compiled_cells'] else
                 f"compiled in {e['compiled_cells']} of {e['cells']} scenarios")
        print(f"{c}: {where}, {e['s_per_cell']:.3g} s per cell ({e['plugin']})",
              file=sys.stderr)
    # The answer on the terminal; the tables are in compare.md.
    print('\n'.join(report.answer_lines(summary)))
    print(f'compare: {steps / 1e6:.0f} M plant steps in {wall:.1f} s: {steps / wall / 1e6:.1f} M '
          'steps/s; one chunk in one process: the compiled engine '
          f"{baseline['compiled'] / 1e6:.1f} M steps/s, the numpy engine "
          f"{baseline['numpy'] / 1e6:.2f} M steps/s ("
          f"{baseline['compiled'] / baseline['numpy']:.0f} x); peak memory {_memory_text(rss)}; "
          f'wrote {out}/compare.json (the answer under "answer"), compare.md (every table), '
          'compare_heatmap.png, scenario_*.png',
          file=sys.stderr)
    return 0


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')


def _cpu() -> str:
    from ..bench.meters import cpu_model
    return cpu_model()


def _memory_text(rss) -> str:
    text = f"{rss['this_process']:.0f} MiB here"
    if rss['largest_chunk_process']:  # 0: not measured
        text += f", at most {rss['largest_chunk_process']:.0f} MiB per process running chunks"
    return text


def _rss_mib(who: int) -> float:
    return resource.getrusage(who).ru_maxrss / 1024.0  # ru_maxrss is in KiB on Linux
