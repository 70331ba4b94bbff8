"""
The figures of ``rov-depth compare``: the matrix as a heat map, Figure 3-style panels per scenario.

matplotlib is imported only when drawing (Agg backend: files only).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Optional, Tuple

import numpy as np

from .summary import Cell, CellData, RANK_METRIC, shown_controllers, significant, trace_of
from .tasks import METRICS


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
    a percentage of that mean. A cell that breaks the answer's constraints
    (beyond the thrust limit or the chatter bound, :func:`.summary.recommend`)
    is hatched and marked with its reason's first word; the controller to fly
    is framed.
    """
    from matplotlib import colormaps
    from matplotlib.patches import Rectangle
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
            text = f'{significant(mean[i, j])}\n\u00b1{significant(pct[i, j], 2)}%'
            answer = (summary.get('answer') or {}).get(scen[i])
            if answer and ctrl[j] in answer['excluded']:
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch='xx',
                                       edgecolor='black', lw=0.0, alpha=0.5))
                why = answer['excluded'][ctrl[j]]
                mark = 'saturates' if 'limit' in why else 'chatters' if 'chatter' in why \
                    else 'fails'
                text += '\n' + mark
            if answer and ctrl[j] == answer['fly']:
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, lw=2.0,
                                       edgecolor='black'))
            ax.text(j, i, text, ha='center', va='center', fontsize=7,
                    color='white' if dark else 'black')
    ax.set_xticks(range(len(ctrl)), labels=[c + (' (ref)' if c == ref else '') for c in ctrl],
                  rotation=30, ha='right')
    ax.set_yticks(range(len(scen)), labels=scen)
    fig.colorbar(img, ax=ax).set_label(f'log10(mean / mean of {ref})', fontsize=8)
    unit = METRICS.get(RANK_METRIC, ('?', ''))[0]
    ax.set_title(f'mean {RANK_METRIC} [{unit}] \u00b1 95% CI half-width (% of the mean); '
                 'framed: the controller to fly; hatched: breaks the thrust or chatter bound',
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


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
    pair = shown_controllers(summary, scenario)
    answer = (summary.get('answer') or {}).get(scenario)
    roles = ('fly', "paper's FL") if answer and answer['fly'] == pair[0] and len(pair) > 1 and \
        pair[1] == 'none' else ('best', 'worst')
    shown = [(roles[0], pair[0], ('tab:blue', '-'), 'black'),
             (roles[1], pair[-1], ('tab:red', '--'), 'grey')][:len(pair)]
    traces = [trace_of(cells, scenario, name) for _, name, _, _ in shown]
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
    what = ("the controller to fly against the paper's FL" if roles[0] == 'fly'
            else f'best and worst controller by mean {RANK_METRIC}')
    fig.suptitle(f"scenario '{scenario}': {what} (one seed each)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
