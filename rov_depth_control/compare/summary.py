"""
The statistics of ``rov-depth compare``: chunks -> cells -> statistics.

Chunks arrive in any order from any worker; :func:`assemble` puts each
(scenario, controller) cell back together in seed order, so that every
controller of a scenario sees the same seeds at the same index. Then a
controller minus the reference on one seed sees the same noise and the same
disturbance: the paired differences of :func:`compare_summary` say whether two
controllers differ by more than the seed-to-seed spread, which the two
separate confidence intervals cannot. The statistics are those of the Monte
Carlo of Table 1 (:func:`rov_depth_control.analysis.montecarlo.summarize`).
"""

from __future__ import annotations

import math
from typing import Any, Dict, Iterable, List, Mapping, NamedTuple, Optional, Sequence, Tuple

import numpy as np

from . import margins
from .tasks import ChunkResult, METRICS
from ..analysis.montecarlo import summarize

# The tracking error the vehicle keeps once the initial error is gone: Table 1's
# z_err_mse is dominated by that initial transient, the same for every FL variant.
RANK_METRIC = 'peak_abs_error'
# Depth differences below this are equal in practice [m]: the RMS noise of one
# Bar30 reading at its highest oversampling (0.2 mbar, about 2 mm of water;
# its resolution, 0.1 mbar, is finer): a pilot's depth reading cannot tell
# two controllers apart by less.
PRACTICAL_THRESHOLD = 0.002
TRACE_KEYS = ('t', 'z', 'z_d', 'u', 'd', 'd_hat')

Cell = Tuple[str, str]


class CellData(NamedTuple):
    """
    All seeds of one (scenario, controller) cell, in increasing seed order.

    Attributes
    ----------
    seeds : np.ndarray
        int64, shape (n,), sorted, no repeats.
    metrics : dict of str to np.ndarray
        Per-seed values (float64, shape (n,)), aligned with ``seeds``.
    trace : dict of str to np.ndarray or None
        Time series of one seed (the first seed of the chunk that kept it).

    """

    seeds: np.ndarray
    metrics: Dict[str, np.ndarray]
    trace: Optional[Dict[str, np.ndarray]]


def cell_name(cell: Cell) -> str:
    return f'({cell[0]!r}, {cell[1]!r})'


def assemble(results: Iterable[ChunkResult]) -> Dict[Cell, CellData]:
    """
    Return every (scenario, controller) cell with its chunks joined in seed order.

    Parameters
    ----------
    results : iterable of ChunkResult
        Chunks in any order (as they come back from the workers).

    Returns
    -------
    dict of (scenario, controller) to CellData

    Raises
    ------
    ValueError
        A cell got the same seed twice (overlapping chunks), or its chunks
        carry different metrics or arrays of the wrong length.

    """
    groups: Dict[Cell, List[ChunkResult]] = {}
    for r in results:
        groups.setdefault((r.scenario, r.controller), []).append(r)
    return {cell: _merge(cell, chunks) for cell, chunks in groups.items()}


def _merge(cell: Cell, chunks: Sequence[ChunkResult]) -> CellData:
    """Join the chunks of one cell; refuse repeated seeds and ragged metrics."""
    names = list(chunks[0].metrics)
    for c in chunks:
        if set(c.metrics) != set(names):
            raise ValueError(f'cell {cell_name(cell)}: chunks carry different metrics '
                             f'({sorted(names)} vs {sorted(c.metrics)})')
        for m in names:
            if np.shape(c.metrics[m]) != np.shape(c.seeds):
                raise ValueError(f'cell {cell_name(cell)}: metric {m!r} has shape '
                                 f'{np.shape(c.metrics[m])}, its seeds {np.shape(c.seeds)}')
    seeds = np.concatenate([np.asarray(c.seeds, dtype=np.int64) for c in chunks])
    order = np.argsort(seeds, kind='stable')
    seeds = seeds[order]
    repeated = seeds[1:][seeds[1:] == seeds[:-1]]
    if repeated.size:
        raise ValueError(f'cell {cell_name(cell)}: seed {int(repeated[0])} arrived twice '
                         '(overlapping chunks)')
    metrics = {m: np.concatenate([np.asarray(c.metrics[m], dtype=np.float64)
                                  for c in chunks])[order] for m in names}
    traced = [c for c in chunks if c.trace is not None]
    # If several chunks kept one, the lowest seed's: the same choice in any arrival order.
    trace = min(traced, key=lambda c: int(c.seeds[0])).trace if traced else None
    return CellData(seeds, metrics, trace)


def _empty_stats() -> Dict[str, Any]:
    return {'mean': math.nan, 'std': math.nan, 'ci95': [math.nan, math.nan], 'n': 0}


def _stats(x: np.ndarray) -> Dict[str, Any]:
    """Return summarize() of the non-NaN values, P50, P95, the worst seed, the NaN count."""
    # Only NaN is left out (a run that never settled): an inf of a diverged run stays and
    # makes the mean inf, rather than making that controller look better.
    kept = x[~np.isnan(x)]
    with np.errstate(invalid='ignore'):  # inf - inf in the std of a diverged cell
        s = summarize(kept) if kept.size else _empty_stats()
    # Over the seeds (and with a spread, the vehicles): what a fleet sees, not the
    # Monte Carlo error of the mean. Smaller is better for every metric: the worst is the max.
    p50, p95 = np.percentile(kept, (50.0, 95.0)) if kept.size else (math.nan, math.nan)
    s.update(p50=float(p50), p95=float(p95), worst=float(kept.max()) if kept.size else math.nan)
    s['nan_count'] = int(x.size - kept.size)
    return s


def _paired(x: np.ndarray, ref: np.ndarray, threshold: float = 0.0) -> Dict[str, Any]:
    """
    Return the statistics of x - ref over the seeds where both are finite.

    'equal': |mean difference| < ``threshold`` (equal in practice, whatever the
    interval); 'significant': the 95% interval excludes 0 and they are not equal.
    """
    both = np.isfinite(x) & np.isfinite(ref)
    diff = x[both] - ref[both]
    s = summarize(diff) if diff.size else _empty_stats()
    lo, hi = s['ci95']
    s['equal'] = bool(abs(s['mean']) < threshold)  # False when the mean is NaN
    # False when the CI is NaN (n < 2).
    s['significant'] = bool(lo > 0.0 or hi < 0.0) and not s['equal']
    ref_mean = float(np.mean(ref[both])) if diff.size else math.nan
    # mean(x)/mean(ref) - 1 on the same seeds, written so that it needs no second mean.
    s['relative'] = s['mean'] / ref_mean if ref_mean != 0.0 else math.nan
    s['nan_count'] = int(both.size - np.count_nonzero(both))
    return s


def _check_matrix(cells: Mapping[Cell, CellData], scenarios: Sequence[str],
                  controllers: Sequence[str], reference: str) -> List[str]:
    """Return the metric names; refuse missing cells and seeds unlike the reference's."""
    if reference not in controllers:
        raise ValueError(f'reference controller {reference!r} is not among {list(controllers)}')
    missing = [cell_name((s, c)) for s in scenarios for c in controllers if (s, c) not in cells]
    if missing:
        raise ValueError('no results for cell(s) ' + ', '.join(missing))
    names = list(cells[(scenarios[0], reference)].metrics)
    if RANK_METRIC not in names:
        raise ValueError(f'the results carry no {RANK_METRIC!r} to rank the controllers by')
    for s in scenarios:
        ref_seeds = cells[(s, reference)].seeds
        for c in controllers:
            cell = cells[(s, c)]
            if set(cell.metrics) != set(names):
                raise ValueError(f'cell {cell_name((s, c))} carries metrics '
                                 f'{sorted(cell.metrics)}, not {sorted(names)}')
            if not np.array_equal(cell.seeds, ref_seeds):
                raise ValueError(
                    f'scenario {s!r}: the seeds of controller {c!r} ({cell.seeds.size} seeds) '
                    f'differ from those of the reference {reference!r} ({ref_seeds.size} seeds);'
                    ' paired differences need the same seeds')
    # METRICS' order first, so that the tables read the same whatever the engine's dict order.
    return [m for m in METRICS if m in names] + [m for m in names if m not in METRICS]


def _rank(stats: Mapping[str, Mapping[str, Any]], controllers: Sequence[str]) -> List[str]:
    """Return the controllers by mean RANK_METRIC, best first; NaN means last."""
    def key(c: str) -> Tuple[bool, float]:
        mean = stats[c][RANK_METRIC]['mean']
        return (math.isnan(mean), 0.0 if math.isnan(mean) else mean)
    return sorted(controllers, key=key)  # stable: ties keep the order asked for


# The answer's constraints (:func:`recommend`): a controller to fly keeps its
# command within the thrusters' limit on all but 1% of the ticks, and its
# applied thrust's chatter (RMS change per control tick) below 5% of that limit.
SATURATION_BOUND = margins.SATURATION_FRACTION
CHATTER_BOUND = 0.05


def recommend(stats: Mapping[str, Mapping[str, Any]], controllers: Sequence[str],
              thrust_limit: float, threshold: float = PRACTICAL_THRESHOLD,
              oracles: Sequence[str] = ()) -> Dict[str, Any]:
    """
    Return the controller to fly in one scenario, by the stated rule, with its runner-up.

    The rule: among the controllers whose mean ``saturated_fraction`` is at most
    :data:`SATURATION_BOUND` and whose mean ``thrust_chatter`` is at most
    :data:`CHATTER_BOUND` x ``thrust_limit`` (the eligible ones), the lowest mean
    ``steady_rms_error``; the controllers within ``threshold`` of that error are
    equal in practice (a depth sensor cannot tell them apart), and among them
    the lowest chatter is chosen. The runner-up is the best of the rest by the
    same rule.

    Parameters
    ----------
    stats : mapping
        ``stats[controller][metric]`` of one scenario (:func:`compare_summary`).
    controllers : sequence of str
        The candidates, in the order the tables list them (a full tie keeps it).
    thrust_limit : float
        The scenario's thrust limit [N].
    threshold : float
        Practical equality of the steady error [m].
    oracles : sequence of str
        Controllers that use what the vehicle cannot know in this scenario
        (the plant's true drag where it differs from the nominal model):
        never recommended.

    Returns
    -------
    dict
        ``fly`` (None if no controller is eligible), ``runner_up``, ``equal``
        (the controllers tied with ``fly``), ``excluded`` ({controller: reason}),
        ``rule`` (the rule in words) and ``numbers`` ({controller: steady RMS
        mean, P50, P95 and worst seed [m], applied chatter [N], saturated
        fraction}).

    Examples
    --------
    >>> st = {'a': {'steady_rms_error': {'mean': 0.0100, 'p95': 0.012},
    ...             'thrust_chatter': {'mean': 1.0}, 'saturated_fraction': {'mean': 0.0}},
    ...       'b': {'steady_rms_error': {'mean': 0.0095, 'p95': 0.011},
    ...             'thrust_chatter': {'mean': 0.5}, 'saturated_fraction': {'mean': 0.0}},
    ...       'c': {'steady_rms_error': {'mean': 0.0010, 'p95': 0.002},
    ...             'thrust_chatter': {'mean': 30.0}, 'saturated_fraction': {'mean': 0.8}}}
    >>> r = recommend(st, ['a', 'b', 'c'], thrust_limit=100.0)
    >>> r['fly'], r['runner_up'], r['equal'], sorted(r['excluded'])
    ('b', 'a', ['a', 'b'], ['c'])

    """
    def mean(c, m):
        v = stats[c][m]['mean']
        return math.inf if v is None or math.isnan(v) else v

    excluded, eligible = {}, []
    for c in controllers:
        sat, chat, err = (mean(c, 'saturated_fraction'), mean(c, 'thrust_chatter'),
                          mean(c, 'steady_rms_error'))
        if c in oracles:
            excluded[c] = "an oracle here: the plant's true drag, which the vehicle does not know"
        elif not math.isfinite(err):
            excluded[c] = 'no steady error (diverged or never settled)'
        elif sat > SATURATION_BOUND:
            excluded[c] = f'beyond the thrust limit on {100 * sat:.0f}% of the ticks'
        elif chat > CHATTER_BOUND * thrust_limit:
            excluded[c] = (f'{chat:.3g} N of chatter (bound {CHATTER_BOUND * thrust_limit:.3g} N)')
        else:
            eligible.append(c)

    def pick(pool):
        if not pool:
            return None, []
        best_err = min(mean(c, 'steady_rms_error') for c in pool)
        tied = [c for c in pool if mean(c, 'steady_rms_error') <= best_err + threshold]
        return min(tied, key=lambda c: (mean(c, 'thrust_chatter'), controllers.index(c))), tied

    fly, equal = pick(eligible)
    runner_up, _ = pick([c for c in eligible if c != fly])
    numbers = {c: {'steady_rms_error': stats[c]['steady_rms_error']['mean'],
                   'steady_rms_error_p50': stats[c]['steady_rms_error'].get('p50'),
                   'steady_rms_error_p95': stats[c]['steady_rms_error'].get('p95'),
                   'steady_rms_error_worst': stats[c]['steady_rms_error'].get('worst'),
                   'thrust_chatter': stats[c]['thrust_chatter']['mean'],
                   'saturated_fraction': stats[c]['saturated_fraction']['mean']}
               for c in controllers}
    rule = (f'lowest mean steady RMS error among the controllers within the thrust limit on '
            f'at least {100 * (1 - SATURATION_BOUND):.0f}% of the ticks and with a chatter of '
            f"at most {100 * CHATTER_BOUND:.0f}% of the scenario's thrust limit; errors within "
            f'{1000 * threshold:.3g} mm are equal in practice, the lower chatter wins; an '
            'oracle (a signal the vehicle lacks) is never chosen')
    return {'fly': fly, 'runner_up': runner_up, 'equal': equal, 'excluded': excluded,
            'rule': rule, 'numbers': numbers}


def compare_summary(cells: Mapping[Cell, CellData], scenarios: list, controllers: list,
                    reference: str, threshold: float = PRACTICAL_THRESHOLD,
                    thrust_limits: Optional[Mapping[str, float]] = None,
                    oracles: Optional[Mapping[str, Sequence[str]]] = None) -> Dict[str, Any]:
    """
    Return the statistics of every cell, paired differences and a ranking per scenario.

    Parameters
    ----------
    cells : mapping of (scenario, controller) to CellData
        From :func:`assemble`.
    scenarios, controllers : list of str
        The matrix to report, in the order of the tables.
    reference : str
        Controller every other is compared with, seed by seed.
    threshold : float
        Differences of a metric in metres below this are equal in practice [m].
    thrust_limits : mapping of scenario to float, optional
        Each scenario's thrust limit [N]: with it, ``answer[scenario]`` is
        :func:`recommend`'s controller to fly.
    oracles : mapping of scenario to controllers, optional
        :func:`recommend`'s oracles per scenario.

    Returns
    -------
    dict
        Plain floats, ints, bools, str and lists (NaN where undefined):
        ``stats[scenario][controller][metric]`` = summarize() + 'p50', 'p95',
        'worst', 'nan_count'; ``paired[scenario][controller][metric]``
        (controller - reference) = summarize() + 'equal', 'significant',
        'relative', 'nan_count';
        ``ranking[scenario]`` (by mean RANK_METRIC, best first), ``best``,
        ``worst``, ``n_seeds``, ``metrics`` (units), ``reference``;
        ``answer[scenario]`` (:func:`recommend`) where the thrust limits are given.

    Raises
    ------
    ValueError
        A cell is missing, or a controller's seeds differ from the
        reference's in some scenario.

    """
    names = _check_matrix(cells, scenarios, controllers, reference)
    stats = {s: {c: {m: _stats(cells[(s, c)].metrics[m]) for m in names} for c in controllers}
             for s in scenarios}
    limit = {m: threshold if METRICS.get(m, ('',))[0] == 'm' else 0.0 for m in names}
    paired = {s: {c: {m: _paired(cells[(s, c)].metrics[m], cells[(s, reference)].metrics[m],
                                 limit[m])
                      for m in names} for c in controllers if c != reference}
              for s in scenarios}
    ranking = {s: _rank(stats[s], controllers) for s in scenarios}
    answer = {}
    if thrust_limits is not None and {'steady_rms_error', 'thrust_chatter',
                                      'saturated_fraction'} <= set(names):
        answer = {s: recommend(stats[s], controllers, float(thrust_limits[s]), threshold,
                               (oracles or {}).get(s, ())) for s in scenarios}
    return {
        'answer': answer,
        'reference': reference, 'threshold': threshold, 'scenarios': list(scenarios),
        'controllers': list(controllers),
        'metrics': {m: {'unit': METRICS.get(m, ('?', ''))[0],
                        'description': METRICS.get(m, ('', m))[1]} for m in names},
        'n_seeds': {s: int(cells[(s, reference)].seeds.size) for s in scenarios},
        'stats': stats, 'paired': paired, 'ranking': ranking,
        'best': {s: r[0] for s, r in ranking.items()},
        'worst': {s: r[-1] for s, r in ranking.items()},
    }


def shown_controllers(summary: Mapping[str, Any], scenario: str) -> List[str]:
    """
    Return the two controllers a scenario's figure shows.

    The one to fly against the paper's FL (``none``) where the answer and
    ``none`` are there; else the best and the worst by mean RANK_METRIC.
    """
    a = (summary.get('answer') or {}).get(scenario)
    if a and a['fly'] and 'none' in summary['controllers']:
        return list(dict.fromkeys([a['fly'], 'none']))
    return list(dict.fromkeys([summary['best'][scenario], summary['worst'][scenario]]))


def trace_of(cells: Mapping[Cell, CellData], scenario: str, controller: str) -> Dict[str, Any]:
    """Return the trace of a cell; refuse, naming the cell, when there is none."""
    cell = cells.get((scenario, controller))
    if cell is None or cell.trace is None:
        raise ValueError(f'cell {cell_name((scenario, controller))} has no trace: run the '
                         'chunk of its first seed with trace=True')
    missing = [k for k in TRACE_KEYS if k not in cell.trace]
    if missing:
        raise ValueError(f'the trace of cell {cell_name((scenario, controller))} lacks '
                         f'{missing}')
    return cell.trace


def significant(x: Optional[float], digits: int = 3) -> str:
    """Format with ``digits`` significant digits; 'n/a' for NaN or None (null in JSON)."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return 'n/a'
    return f'{x:.{digits}g}'
