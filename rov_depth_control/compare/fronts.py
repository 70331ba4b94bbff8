"""
Pareto fronts of a gain sweep: steady tracking error against thrust chatter and energy.

A point is on a controller's front when no other gain setting of that
controller is at least as good on both axes and better on one; a controller
owns the scenario's front where its points are on the front of all points.
Reading the answer off the fronts compares structures, not gain choices.
matplotlib is imported only when drawing.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Dict, List, Mapping, Sequence, Tuple

import numpy as np

from .summary import significant
from .sweep import Point

ERROR = 'steady_rms_error'
EFFORTS = ('thrust_chatter', 'thrust_energy')


def pareto(x: Sequence[float], y: Sequence[float]) -> List[int]:
    """
    Return the indices of the non-dominated points (both coordinates minimized), by increasing x.

    A point with a non-finite coordinate is on no front (diverged, or no value);
    of equal points the first is kept.
    """
    order = sorted((i for i in range(len(x)) if math.isfinite(x[i]) and math.isfinite(y[i])),
                   key=lambda i: (x[i], y[i]))
    front, best = [], math.inf
    for i in order:
        if y[i] < best:  # smaller error than every point of no more effort
            front.append(i)
            best = y[i]
    return front


def fronts(points: Sequence[Point], effort: str, error: str = ERROR
           ) -> Dict[str, Dict[str, Any]]:
    """
    Return per scenario: each controller's front and the front of all its points.

    ``fronts(...)[scenario]`` = {'controllers': {name: [Point, ...]}, 'overall': [Point, ...]},
    fronts by increasing effort.
    """
    out: Dict[str, Dict[str, Any]] = {}
    for s in dict.fromkeys(p.scenario for p in points):
        here = [p for p in points if p.scenario == s]
        per = {}
        for c in dict.fromkeys(p.controller for p in here):
            mine = [p for p in here if p.controller == c]
            per[c] = [mine[i] for i in pareto([p.metrics[effort] for p in mine],
                                              [p.metrics[error] for p in mine])]
        overall = [here[i] for i in pareto([p.metrics[effort] for p in here],
                                           [p.metrics[error] for p in here])]
        out[s] = {'controllers': per, 'overall': overall}
    return out


def gains_text(p: Point) -> str:
    return ', '.join(f'{n} {significant(v)}' for n, v in p.gains)


def markdown(points: Sequence[Point], meta: Mapping[str, Any]) -> str:
    """Return sweep.md: per scenario and effort, every controller's front (*: the overall one)."""
    lines = ['# Gain sweep: Pareto fronts of steady tracking error against effort', '',
             f"{meta['n_seeds']} seeds per point; mean over the seeds +- the half-width of its "
             f'95% confidence interval. {ERROR} [mm] against thrust_chatter [N] (RMS change '
             'of the applied thrust per control tick) and thrust_energy [N^1.5 s]. *: on the '
             'front of all controllers (of the means: points whose intervals overlap are not '
             'told apart by these seeds). (default): the gains the matrix flies.', '']
    for effort in EFFORTS:
        for s, f in fronts(points, effort).items():
            overall = {id(p) for p in f['overall']}
            lines += [f'## {s}: {ERROR} against {effort}', '',
                      '| controller | gains | steady RMS error [mm] | chatter [N] | '
                      'energy [N^1.5 s] |', '|---|---|---|---|---|']
            for c, front in f['controllers'].items():
                for p in front:
                    mark = ('*' if id(p) in overall else '') + (' (default)' if p.default else '')
                    half = p.half_widths.get(ERROR, math.nan)
                    pm = '' if math.isnan(half) else f' +- {significant(1e3 * half)}'
                    lines.append(f'| {c}{mark} | {gains_text(p)} | '
                                 f'{significant(1e3 * p.metrics[ERROR])}{pm} | '
                                 f"{significant(p.metrics['thrust_chatter'])} | "
                                 f"{significant(p.metrics['thrust_energy'])} |")
            lines.append('')
    return '\n'.join(lines)


def plot(points: Sequence[Point], scenario: str, path: Path) -> None:
    """Write one scenario's fronts: error against chatter (left) and energy (right), log-log."""
    import matplotlib
    matplotlib.use('Agg')  # files only
    import matplotlib.pyplot as plt
    here = [p for p in points if p.scenario == scenario]
    names = list(dict.fromkeys(p.controller for p in here))
    colors = plt.get_cmap('tab20')  # twelve controllers: ten colours would repeat
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5))
    for ax, effort in zip(axes, EFFORTS):
        per = fronts(here, effort)[scenario]['controllers']
        for k, c in enumerate(names):
            color = colors(k % 20)
            mine = [p for p in here if p.controller == c]
            x, y = _xy(mine, effort)
            ax.scatter(x, y, s=10, color=color, alpha=0.35)
            fx, fy = _xy(per[c], effort)
            ax.plot(fx, fy, '-o', color=color, ms=4, lw=1.3, label=c)
            # The front's 95% intervals of the mean error.
            fh = _halves(per[c], effort)
            ax.errorbar(fx, fy, yerr=fh, fmt='none', ecolor=color, elinewidth=0.8, capsize=2)
            dx, dy = _xy([p for p in mine if p.default], effort)
            ax.scatter(dx, dy, marker='*', s=90, color=color, edgecolor='black', lw=0.5,
                       zorder=3)
        ax.set_xscale('log')
        ax.set_yscale('log')
        ax.set_xlabel(f"{effort} [{'N' if effort == 'thrust_chatter' else 'N$^{1.5}$ s'}]")
        ax.set_ylabel(f'{ERROR} [mm]')
        ax.grid(True, which='both', lw=0.3)
    axes[0].legend(fontsize=7, ncol=2)
    fig.suptitle(f"scenario '{scenario}': Pareto front per controller over its gains "
                 '(dots: every setting; star: the default gains)', fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _halves(points: Sequence[Point], effort: str) -> np.ndarray:
    """Half-widths [mm] of the error's interval of the points :func:`_xy` keeps (0: none)."""
    rows = [(p.metrics[effort], 1e3 * p.metrics[ERROR], 1e3 * p.half_widths.get(ERROR, 0.0))
            for p in points]
    xyh = np.array(rows).reshape(-1, 3)
    keep = np.all(np.isfinite(xyh[:, :2]), axis=1) & np.all(xyh[:, :2] > 0.0, axis=1)
    return np.nan_to_num(xyh[keep, 2])


def _xy(points: Sequence[Point], effort: str) -> Tuple[np.ndarray, np.ndarray]:
    """Finite (effort, error [mm]) of the points."""
    xy = np.array([(p.metrics[effort], 1e3 * p.metrics[ERROR]) for p in points]).reshape(-1, 2)
    keep = np.all(np.isfinite(xy), axis=1) & np.all(xy > 0.0, axis=1)
    return xy[keep, 0], xy[keep, 1]
