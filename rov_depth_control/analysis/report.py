"""Table 1 and Figure 3 as files: table1.json, table1.md, figure3.png."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Dict, Mapping

from .figure3 import plot_figure3
from .series import Series
from .table1 import CASE_TITLES, PAPER_TABLE1, relative_difference, table1_cell

ROWS = (('u_mse', 'Control signal (u)'), ('z_err_mse', 'Position error (z~)'))


def table1(cases: Mapping[str, Mapping[str, Series]], duration_s=None
           ) -> Dict[str, Dict[str, float]]:
    return {case: table1_cell(data, duration_s) for case, data in cases.items()}


def markdown(result: Mapping[str, Any]) -> str:
    """Our table beside the paper's, with the relative difference of each cell."""
    cases = result['cases']
    head = '| Variable | ' + ' | '.join(CASE_TITLES.get(c, c) for c in cases) + ' |'
    lines = [f"Table 1 (mean squares), source: {result.get('source', '?')}", '', head,
             '|---|' + '---|' * len(cases)]
    # A case that is not "ok" (e.g. degraded: a loop missed its deadlines) has every
    # cell marked, and the reason below the table.
    status = {c: s for c, s in result.get('case_status', {}).items() if s != 'ok'}
    for key, title in ROWS:
        cells = []
        for case, cell in cases.items():
            paper = result['paper'].get(case)
            mark = ' †' if case in status else ''
            if paper:
                rel = relative_difference(cell[key], paper[key])
                cells.append(f'{cell[key]:.7g}{mark} (paper {paper[key]:.7g}, '
                             f'{100 * rel:+.1f}%)')
            else:
                cells.append(f'{cell[key]:.7g}{mark}')
        lines.append(f'| {title} | ' + ' | '.join(cells) + ' |')
    lines += ['', 'Mean squares over the reference (control-tick) grid; z~ = z - z_d with z '
              'the latest depth sample at or before each tick.']
    for case, text in status.items():
        lines.append(f'† {CASE_TITLES.get(case, case)}: {text}')
    if result.get('notes'):
        lines += [''] + [f'- {n}' for n in result['notes']]
    return '\n'.join(lines) + '\n'


def _jsonable(v):
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return v


def write_report(out_dir: Path | str, cases: Mapping[str, Mapping[str, Series]],
                 scenario: Mapping[str, Any], source: str,
                 extra: Mapping[str, Any] | None = None) -> Dict[str, Any]:
    """Write DIR/table1.json, DIR/table1.md and DIR/figure3.png; return the JSON document."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    result: Dict[str, Any] = {
        'cases': table1(cases, scenario.get('duration')),
        'paper': {c: PAPER_TABLE1[c] for c in cases if c in PAPER_TABLE1},
        'scenario': {k: _jsonable(v) for k, v in scenario.items()},
        'source': source,
    }
    result.update(extra or {})
    (out / 'table1.json').write_text(json.dumps(result, indent=2) + '\n')
    (out / 'table1.md').write_text(markdown(result))
    plot_figure3(cases, out / 'figure3.png')
    return result
