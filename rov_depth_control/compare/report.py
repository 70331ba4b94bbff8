"""
The files of ``rov-depth compare``: compare.json, compare.md and the figures.

The statistics come from :mod:`.summary`, the figures from :mod:`.figures`;
this module writes them (the markdown tables, JSON without NaN) in one place.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Dict, List, Mapping, Sequence

import numpy as np

from . import executors
from .figures import plot_best_worst, plot_heatmap
from .summary import Cell, CellData, RANK_METRIC, shown_controllers, significant, trace_of

# Tracking, then Table 1's; the robustness tables: the errors a pilot sees.
PAIRED_IN_MARKDOWN = ('peak_abs_error', 'steady_rms_error', 'z_err_mse', 'u_mse')
ROBUST_IN_MARKDOWN = ('peak_abs_error', 'steady_rms_error', 'disturbance_peak_error')


def scenario_labels(scenarios: Sequence[str]) -> Dict[str, str]:
    """
    Return the name each scenario has in the tables and figure files: its file's stem.

    An installed name is its own stem; a path ``/some/dir/x.yaml`` is ``x``.
    Stems that collide get ``_2``, ``_3``, ... in the order given, skipping a
    label that is taken or is another scenario's stem, so every label is unique
    and a valid file name.

    Parameters
    ----------
    scenarios : sequence of str
        As ``--scenarios`` names them (installed names or paths to params files).

    Returns
    -------
    dict of str to str
        Scenario as given -> label.

    Examples
    --------
    >>> scenario_labels(['paper', '/a/x.yaml', '/b/x.yaml', 'c/x_2.yml'])
    {'paper': 'paper', '/a/x.yaml': 'x', '/b/x.yaml': 'x_3', 'c/x_2.yml': 'x_2'}

    """
    stems = [Path(s).stem if s.endswith(('.yaml', '.yml')) else s for s in scenarios]
    labels: Dict[str, str] = {}
    taken = set()
    for s, stem in zip(scenarios, stems):
        label, k = stem, 2
        while label in taken or (label != stem and label in stems):
            label, k = f'{stem}_{k}', k + 1
        taken.add(label)
        labels[s] = label
    return labels


def _with_ci(s: Mapping[str, Any]) -> str:
    lo, hi = s['ci95']
    if lo is None or math.isnan(lo):  # a single seed: no interval
        return significant(s['mean'])
    return f"{significant(s['mean'])} [{significant(lo)}, {significant(hi)}]"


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
             'the means); **bold**: the CI excludes 0 (a difference larger than the noise); '
             f'= : equal in practice (a depth difference below {_mm(summary)}).', '']
    lines += _header('scenario', others)
    for s in summary['scenarios']:
        row = []
        for c in others:
            p = summary['paired'][s][c][m]
            rel = p['relative']
            text = _with_ci(p) + (f' ({100.0 * rel:+.3g}%)' if rel is not None
                                  and math.isfinite(rel) else '')
            row.append(f'**{text}**' if p['significant'] else
                       f'= {text}' if p.get('equal') else text)
        lines.append('| ' + ' | '.join([s, *row]) + ' |')
    return lines + ['']


def _mm(summary: Mapping[str, Any]) -> str:
    return f"{1e3 * summary.get('threshold', 0.0):g} mm"


def _robust_table(summary: Mapping[str, Any], m: str) -> List[str]:
    """Return the lines of one metric over the seeds: P50 / P95 / worst seed."""
    unit = summary['metrics'][m]['unit']
    lines = [f'## Robustness: {m} [{unit}] over the seeds', '',
             'P50 / P95 / worst seed (with a spread in the scenario, each seed is its own '
             'vehicle: the fleet, not the error of the mean).', '']
    lines += _header('scenario', summary['controllers'])
    for s in summary['scenarios']:
        row = ['/'.join(significant(summary['stats'][s][c][m].get(k)) for k in
                        ('p50', 'p95', 'worst')) for c in summary['controllers']]
        lines.append('| ' + ' | '.join([s, *row]) + ' |')
    return lines + ['']


def _ranking_table(summary: Mapping[str, Any]) -> List[str]:
    lines = [f'## Ranking by mean {RANK_METRIC} (best first)', '']
    lines += _header('scenario', ['ranking', 'best', 'worst'])
    for s in summary['scenarios']:
        lines.append(f"| {s} | {' < '.join(summary['ranking'][s])} | {summary['best'][s]} | "
                     f"{summary['worst'][s]} |")
    return lines + ['']


def _mm_text(x) -> str:
    return 'n/a' if x is None or (isinstance(x, float) and math.isnan(x)) else f'{1000 * x:.3g}'


def answer_table(summary: Mapping[str, Any]) -> List[str]:
    """Return the markdown table of the controller to fly per scenario (empty if none)."""
    answer = summary.get('answer') or {}
    if not answer:
        return []
    lines = ['## Which controller to fly', '',
             f"Rule: {next(iter(answer.values()))['rule']}.", '']
    lines += _header('scenario', ['fly', 'steady RMS [mm] mean (P50 / P95 / worst)',
                                  'applied chatter [N]',
                                  'equal in practice', 'runner-up', 'its steady RMS [mm]',
                                  'excluded'])
    for s in summary['scenarios']:
        a = answer[s]
        fly, ru, n = a['fly'], a['runner_up'], a['numbers']
        if fly is None:
            lines.append(f'| {s} | none eligible | | | | | {len(a["excluded"])} |')
            continue
        ru_err = _mm_text(n[ru]['steady_rms_error']) if ru else 'n/a'
        spread = ' / '.join(_mm_text(n[fly].get(f'steady_rms_error_{q}'))
                            for q in ('p50', 'p95', 'worst'))
        lines.append(f"| {s} | **{fly}** | {_mm_text(n[fly]['steady_rms_error'])} "
                     f'({spread}) | '
                     f"{significant(n[fly]['thrust_chatter'])} | "
                     f"{', '.join(c for c in a['equal'] if c != fly) or '-'} | {ru or '-'} | "
                     f"{ru_err} | {', '.join(sorted(a['excluded'])) or '-'} |")
    return lines + ['']


def answer_lines(summary: Mapping[str, Any]) -> List[str]:
    """Return the answer in one line per scenario, for the terminal."""
    out = []
    for s, a in (summary.get('answer') or {}).items():
        fly, ru, n = a['fly'], a['runner_up'], a['numbers']
        if fly is None:
            out.append(f'{s}: no controller stays within the thrust limit and the chatter bound')
            continue
        tied = [c for c in a['equal'] if c != fly]
        out.append(f"{s}: fly {fly} ({_mm_text(n[fly]['steady_rms_error'])} mm steady RMS, "
                   f"{significant(n[fly]['thrust_chatter'])} N chatter)"
                   + (f'; equal in practice: {", ".join(tied)}' if tied else '')
                   + (f"; runner-up {ru} ({_mm_text(n[ru]['steady_rms_error'])} mm)"
                      if ru and ru not in tied else ''))
    return out


def markdown(summary: Mapping[str, Any]) -> str:
    """
    Return compare.md: per metric a table and robustness, paired differences, the rankings.

    Parameters
    ----------
    summary : mapping
        From :func:`compare_summary` (or compare.json read back: null is 'n/a').

    Returns
    -------
    str

    """
    lines = [_title(summary), '']
    lines += answer_table(summary)
    for m in summary['metrics']:
        lines += _metric_table(summary, m)
    for m in ROBUST_IN_MARKDOWN:
        if m in summary['metrics']:
            lines += _robust_table(summary, m)
    for m in PAIRED_IN_MARKDOWN:
        if m in summary['metrics'] and len(summary['controllers']) > 1:
            lines += _paired_table(summary, m)
    lines += _ranking_table(summary)
    return '\n'.join(lines)


def jsonable(x: Any) -> Any:
    """Return x with numpy types as Python ones and NaN/inf as None (JSON has neither)."""
    if isinstance(x, Mapping):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, os.PathLike):
        return os.fspath(x)
    return x


def draw_figure(task) -> None:
    """Draw ('heatmap', summary, path) or ('scenario', cells, summary, name, path, limit)."""
    kind, *args = task
    if kind == 'heatmap':
        plot_heatmap(*args)
    else:
        cells, summary, scenario, path, limit = args
        plot_best_worst(cells, summary, scenario, path, thrust_limit=limit)


def write_compare(out: Path, cells: Mapping[Cell, CellData], summary: Mapping[str, Any],
                  thrust_limits: Mapping[str, float], meta: Mapping[str, Any],
                  workers: int = 1) -> None:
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
    workers : int
        Local processes drawing the figures, this one included (about 1 s each).

    """
    for s in summary['scenarios']:  # refuse before writing anything: no half-written report
        for c in shown_controllers(summary, s):
            trace_of(cells, s, c)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    doc = jsonable({**summary, 'meta': meta})
    (out / 'compare.json').write_text(json.dumps(doc, indent=2, allow_nan=False) + '\n')
    (out / 'compare.md').write_text(markdown(summary))
    figures = [('heatmap', summary, out / 'compare_heatmap.png')]
    for s in summary['scenarios']:
        shown = {(s, c): cells[(s, c)] for c in shown_controllers(summary, s)}
        figures.append(('scenario', shown, summary, s, out / f'scenario_{s}.png',
                        float(thrust_limits.get(s, math.inf))))
    for _ in executors.run_tasks(draw_figure, figures, workers=workers):  # any order
        pass
