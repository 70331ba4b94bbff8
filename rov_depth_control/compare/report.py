"""
The report of ``rov-depth compare``: chunks -> cells -> statistics -> files.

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

import json
import math
import os
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, NamedTuple, Optional, Sequence, Tuple

import numpy as np

from .tasks import ChunkResult, METRICS
from ..analysis.montecarlo import summarize

# The tracking error the vehicle keeps once the initial error is gone: Table 1's
# z_err_mse is dominated by that initial transient, the same for every FL variant.
RANK_METRIC = 'peak_abs_error'
PAIRED_IN_MARKDOWN = ('peak_abs_error', 'z_err_mse', 'u_mse')  # tracking, then Table 1's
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


def _cell_name(cell: Cell) -> str:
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
            raise ValueError(f'cell {_cell_name(cell)}: chunks carry different metrics '
                             f'({sorted(names)} vs {sorted(c.metrics)})')
        for m in names:
            if np.shape(c.metrics[m]) != np.shape(c.seeds):
                raise ValueError(f'cell {_cell_name(cell)}: metric {m!r} has shape '
                                 f'{np.shape(c.metrics[m])}, its seeds {np.shape(c.seeds)}')
    seeds = np.concatenate([np.asarray(c.seeds, dtype=np.int64) for c in chunks])
    order = np.argsort(seeds, kind='stable')
    seeds = seeds[order]
    repeated = seeds[1:][seeds[1:] == seeds[:-1]]
    if repeated.size:
        raise ValueError(f'cell {_cell_name(cell)}: seed {int(repeated[0])} arrived twice '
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
    """Return summarize() of the non-NaN values and how many were NaN."""
    # Only NaN is left out (a run that never settled): an inf of a diverged run stays and
    # makes the mean inf, rather than making that controller look better.
    kept = x[~np.isnan(x)]
    with np.errstate(invalid='ignore'):  # inf - inf in the std of a diverged cell
        s = summarize(kept) if kept.size else _empty_stats()
    s['nan_count'] = int(x.size - kept.size)
    return s


def _paired(x: np.ndarray, ref: np.ndarray) -> Dict[str, Any]:
    """Return the statistics of x - ref over the seeds where both are finite."""
    both = np.isfinite(x) & np.isfinite(ref)
    diff = x[both] - ref[both]
    s = summarize(diff) if diff.size else _empty_stats()
    lo, hi = s['ci95']
    s['significant'] = bool(lo > 0.0 or hi < 0.0)  # False when the CI is NaN (n < 2)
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
    missing = [_cell_name((s, c)) for s in scenarios for c in controllers if (s, c) not in cells]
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
                raise ValueError(f'cell {_cell_name((s, c))} carries metrics '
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


def compare_summary(cells: Mapping[Cell, CellData], scenarios: list, controllers: list,
                    reference: str) -> Dict[str, Any]:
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

    Returns
    -------
    dict
        Plain floats, ints, bools, str and lists (NaN where undefined):
        ``stats[scenario][controller][metric]`` = summarize() + 'nan_count';
        ``paired[scenario][controller][metric]`` (controller - reference)
        = summarize() + 'significant', 'relative', 'nan_count';
        ``ranking[scenario]`` (by mean RANK_METRIC, best first), ``best``,
        ``worst``, ``n_seeds``, ``metrics`` (units), ``reference``.

    Raises
    ------
    ValueError
        A cell is missing, or a controller's seeds differ from the
        reference's in some scenario.

    """
    names = _check_matrix(cells, scenarios, controllers, reference)
    stats = {s: {c: {m: _stats(cells[(s, c)].metrics[m]) for m in names} for c in controllers}
             for s in scenarios}
    paired = {s: {c: {m: _paired(cells[(s, c)].metrics[m], cells[(s, reference)].metrics[m])
                      for m in names} for c in controllers if c != reference}
              for s in scenarios}
    ranking = {s: _rank(stats[s], controllers) for s in scenarios}
    return {
        'reference': reference, 'scenarios': list(scenarios), 'controllers': list(controllers),
        'metrics': {m: {'unit': METRICS.get(m, ('?', ''))[0],
                        'description': METRICS.get(m, ('', m))[1]} for m in names},
        'n_seeds': {s: int(cells[(s, reference)].seeds.size) for s in scenarios},
        'stats': stats, 'paired': paired, 'ranking': ranking,
        'best': {s: r[0] for s, r in ranking.items()},
        'worst': {s: r[-1] for s, r in ranking.items()},
    }


def _g(x: Optional[float], digits: int = 3) -> str:
    """Format with ``digits`` significant digits; 'n/a' for NaN or None (null in JSON)."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return 'n/a'
    return f'{x:.{digits}g}'


def _with_ci(s: Mapping[str, Any]) -> str:
    lo, hi = s['ci95']
    if lo is None or math.isnan(lo):  # a single seed: no interval
        return _g(s['mean'])
    return f"{_g(s['mean'])} [{_g(lo)}, {_g(hi)}]"


def _header(first: str, columns: Sequence[str]) -> List[str]:
    return ['| ' + ' | '.join([first, *columns]) + ' |', '|---' * (len(columns) + 1) + '|']


def _title(summary: Mapping[str, Any]) -> str:
    counts = sorted(set(summary['n_seeds'].values()))
    n = str(counts[0]) if len(counts) == 1 else f'{counts[0]}-{counts[-1]}'
    ref = summary['reference']
    return f"# Controller comparison: {n} seeds per cell, reference controller '{ref}'"


def _metric_table(summary: Mapping[str, Any], m: str) -> List[str]:
    """Return the lines of one metric's table: scenarios x controllers, mean [95% CI]."""
    info, ref = summary['metrics'][m], summary['reference']
    lines = [f"## {m} [{info['unit']}]", '',
             f"{info['description']}: mean [95% CI of the mean] over the seeds; smaller is "
             'better. (k NaN): k seeds had no value (never settled) and are left out.', '']
    lines += _header('scenario', [c + (' (ref)' if c == ref else '')
                                  for c in summary['controllers']])
    for s in summary['scenarios']:
        row = []
        for c in summary['controllers']:
            st = summary['stats'][s][c][m]
            row.append(_with_ci(st) + (f" ({st['nan_count']} NaN)" if st['nan_count'] else ''))
        lines.append('| ' + ' | '.join([s, *row]) + ' |')
    return lines + ['']


def _paired_table(summary: Mapping[str, Any], m: str) -> List[str]:
    """Return the lines of the paired differences of one metric against the reference."""
    ref, unit = summary['reference'], summary['metrics'][m]['unit']
    others = [c for c in summary['controllers'] if c != ref]
    lines = [f"## Paired differences against '{ref}': {m} [{unit}]", '',
             f'controller - {ref} on the same seeds: mean [95% CI] (relative difference of '
             'the means); **bold**: the CI excludes 0 (a difference larger than the noise).', '']
    lines += _header('scenario', others)
    for s in summary['scenarios']:
        row = []
        for c in others:
            p = summary['paired'][s][c][m]
            rel = p['relative']
            text = _with_ci(p) + (f' ({100.0 * rel:+.3g}%)' if rel is not None
                                  and math.isfinite(rel) else '')
            row.append(f'**{text}**' if p['significant'] else text)
        lines.append('| ' + ' | '.join([s, *row]) + ' |')
    return lines + ['']


def _ranking_table(summary: Mapping[str, Any]) -> List[str]:
    lines = [f'## Ranking by mean {RANK_METRIC} (best first)', '']
    lines += _header('scenario', ['ranking', 'best', 'worst'])
    for s in summary['scenarios']:
        lines.append(f"| {s} | {' < '.join(summary['ranking'][s])} | {summary['best'][s]} | "
                     f"{summary['worst'][s]} |")
    return lines + ['']


def markdown(summary: Mapping[str, Any]) -> str:
    """
    Return compare.md: a table per metric, paired differences, the rankings.

    Parameters
    ----------
    summary : mapping
        From :func:`compare_summary` (or compare.json read back: null is 'n/a').

    Returns
    -------
    str

    """
    lines = [_title(summary), '']
    for m in summary['metrics']:
        lines += _metric_table(summary, m)
    for m in PAIRED_IN_MARKDOWN:
        if m in summary['metrics'] and len(summary['controllers']) > 1:
            lines += _paired_table(summary, m)
    lines += _ranking_table(summary)
    return '\n'.join(lines)


def _pyplot():
    """Return pyplot on the Agg backend, imported only by those who draw."""
    import matplotlib
    matplotlib.use('Agg')  # files only; no display on these machines
    import matplotlib.pyplot as plt
    return plt


def _num(x: Optional[float]) -> float:
    return math.nan if x is None else float(x)


def _heat_values(summary: Mapping[str, Any]) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return mean RANK_METRIC, its CI half-width [% of the mean], log10(mean / reference's)."""
    ctrl = summary['controllers']
    cells = [[summary['stats'][s][c][RANK_METRIC] for c in ctrl] for s in summary['scenarios']]
    mean = np.array([[_num(x['mean']) for x in row] for row in cells])
    half = np.array([[(_num(x['ci95'][1]) - _num(x['ci95'][0])) / 2.0 for x in row]
                     for row in cells])
    ref = mean[:, [ctrl.index(summary['reference'])]]
    with np.errstate(divide='ignore', invalid='ignore'):
        pct = 100.0 * half / mean
        ratio = np.log10(mean / ref)
    ratio[~np.isfinite(ratio)] = np.nan  # zero, negative or missing means: no colour
    return mean, pct, ratio


def plot_heatmap(summary: Mapping[str, Any], path: Path) -> None:
    """
    Write scenarios x controllers coloured by log10 of mean RANK_METRIC over the reference's.

    Blue is better than the reference, red worse (a diverging map centred at 0);
    each cell is annotated with its mean RANK_METRIC and the 95% CI half-width as
    a percentage of that mean.
    """
    from matplotlib import colormaps
    plt = _pyplot()
    scen, ctrl, ref = summary['scenarios'], summary['controllers'], summary['reference']
    mean, pct, ratio = _heat_values(summary)
    finite = np.abs(ratio[np.isfinite(ratio)])
    vmax = max(float(finite.max()) if finite.size else 0.0, 1e-3)  # symmetric: 0 is white
    fig, ax = plt.subplots(figsize=(2.0 + 1.3 * len(ctrl), 1.5 + 0.6 * len(scen)))
    img = ax.imshow(np.ma.masked_invalid(ratio), aspect='auto', vmin=-vmax, vmax=vmax,
                    cmap=colormaps['RdBu_r'].with_extremes(bad='lightgrey'))
    for i in range(len(scen)):
        for j in range(len(ctrl)):
            dark = np.isfinite(ratio[i, j]) and abs(ratio[i, j]) > 0.6 * vmax
            ax.text(j, i, f'{_g(mean[i, j])}\n\u00b1{_g(pct[i, j], 2)}%', ha='center',
                    va='center', fontsize=7, color='white' if dark else 'black')
    ax.set_xticks(range(len(ctrl)), labels=[c + (' (ref)' if c == ref else '') for c in ctrl],
                  rotation=30, ha='right')
    ax.set_yticks(range(len(scen)), labels=scen)
    fig.colorbar(img, ax=ax).set_label(f'log10(mean / mean of {ref})', fontsize=8)
    unit = METRICS.get(RANK_METRIC, ('?', ''))[0]
    ax.set_title(f'mean {RANK_METRIC} [{unit}] \u00b1 95% CI half-width (% of the mean)',
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _trace(cells: Mapping[Cell, CellData], scenario: str, controller: str) -> Dict[str, Any]:
    """Return the trace of a cell; refuse, naming the cell, when there is none."""
    cell = cells.get((scenario, controller))
    if cell is None or cell.trace is None:
        raise ValueError(f'cell {_cell_name((scenario, controller))} has no trace: run the '
                         'chunk of its first seed with trace=True')
    missing = [k for k in TRACE_KEYS if k not in cell.trace]
    if missing:
        raise ValueError(f'the trace of cell {_cell_name((scenario, controller))} lacks '
                         f'{missing}')
    return cell.trace


def _draw(ax: np.ndarray, tr: Mapping[str, np.ndarray], label: str, style: Tuple[str, str],
          d_color: str) -> None:
    """Overlay one controller's trace on the four panels."""
    (a, b), (c, d) = ax
    color, ls = style
    t = np.asarray(tr['t'])
    a.plot(t, tr['z'], color=color, ls=ls, lw=1.2, label=label)
    b.plot(t, tr['u'], color=color, ls=ls, lw=0.8, label=label)
    c.plot(t, tr['d'], color=d_color, lw=1.0, label=f'$d$ ({label})')
    c.plot(t, tr['d_hat'], color=color, ls=ls, lw=0.8, label=rf'$\hat d$ ({label})')
    err = np.asarray(tr['z']) - np.asarray(tr['z_d'])
    # The trace has no velocity: the derivative of the sampled error, central differences.
    d.plot(err, np.gradient(err, t), color=color, ls=ls, lw=0.8, label=label)


def plot_best_worst(cells: Mapping[Cell, CellData], summary: Mapping[str, Any], scenario: str,
                    path: Path, thrust_limit: float = math.inf) -> None:
    """
    Write the Figure 3 panels of one scenario's best and worst controller, overlaid.

    (a) z and z_d, (b) u and the thruster limit if finite, (c) d and d_hat,
    (d) phase portrait of z - z_d, from the traces kept in ``cells``.

    Raises
    ------
    ValueError
        The best or the worst cell has no trace (the cell is named).

    """
    best, worst = summary['best'][scenario], summary['worst'][scenario]
    shown = [('best', best, ('tab:blue', '-'), 'black'),
             ('worst', worst, ('tab:red', '--'), 'grey')][:1 if best == worst else 2]
    traces = [_trace(cells, scenario, name) for _, name, _, _ in shown]
    plt = _pyplot()
    fig, ax = plt.subplots(2, 2, figsize=(11, 8))
    a, b = ax[0]
    a.plot(traces[0]['t'], traces[0]['z_d'], color='black', lw=1.0, ls='--', label='$z_d$')
    for (role, name, style, d_color), tr in zip(shown, traces):
        _draw(ax, tr, f'{role}: {name}', style, d_color)
    if math.isfinite(thrust_limit):
        b.axhline(thrust_limit, color='black', ls=':', lw=0.8, label='thruster limit')
        b.axhline(-thrust_limit, color='black', ls=':', lw=0.8)
    from ..analysis.figure3 import label_panels  # imports matplotlib: only when drawing
    label_panels(ax)
    fig.suptitle(f"scenario '{scenario}': best and worst controller by mean {RANK_METRIC} "
                 '(one seed each)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _jsonable(x: Any) -> Any:
    """Return x with numpy types as Python ones and NaN/inf as None (JSON has neither)."""
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, os.PathLike):
        return os.fspath(x)
    return x


def write_compare(out: Path, cells: Mapping[Cell, CellData], summary: Mapping[str, Any],
                  thrust_limits: Mapping[str, float], meta: Mapping[str, Any]) -> None:
    """
    Write compare.json, compare.md, compare_heatmap.png and scenario_<name>.png.

    Parameters
    ----------
    out : Path
        Directory (made if missing).
    cells, summary
        From :func:`assemble` and :func:`compare_summary`.
    thrust_limits : mapping of scenario to float
        Thruster limit [N] drawn on panel (b); a missing or infinite one is not drawn.
    meta : mapping
        Stored in compare.json under 'meta' (machine, timing, ...).

    """
    for s in summary['scenarios']:  # refuse before writing anything: no half-written report
        for c in {summary['best'][s], summary['worst'][s]}:
            _trace(cells, s, c)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    doc = _jsonable({**summary, 'meta': meta})
    (out / 'compare.json').write_text(json.dumps(doc, indent=2, allow_nan=False) + '\n')
    (out / 'compare.md').write_text(markdown(summary))
    plot_heatmap(summary, out / 'compare_heatmap.png')
    for s in summary['scenarios']:
        plot_best_worst(cells, summary, s, out / f'scenario_{s}.png',
                        thrust_limit=float(thrust_limits.get(s, math.inf)))
