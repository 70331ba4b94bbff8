"""
Gain sweeps of ``rov-depth compare --sweep``: each controller over its main gain(s).

A controller's gains are swept as multiples of the scenario's values (its
defaults): lambda, with every law retuned to it by the equal-tuning rule,
and the controller's own gains where they are free of the rule (the
observer's cut-off, the sliding mode's K). Every point is one chunk of seeds
through the engine, and a point's result is the mean of each metric over
its seeds. :mod:`.fronts` turns the
points into Pareto fronts.
"""

from __future__ import annotations

import itertools
import math
from typing import Any, Dict, List, Mapping, NamedTuple, Sequence, Tuple

import numpy as np

from . import compiled, engine
from .tasks import ChunkResult, ChunkTask
from ..core import tuning

# Factors of lambda, the closed-loop bandwidth: every law is retuned to it by
# the equal-tuning rule (core/tuning.py), so a controller's curve is its
# structure over the bandwidths, and the default (factor 1) is the matrix's.
BANDWIDTH = (0.25, 0.5, 1.0, 2.0, 4.0)
# controller -> ((parameter, factors of the scenario's value), ...) swept besides
# lambda; the grid is the product. The observer: its cut-off (the lag it trades
# against the accelerometer's noise); the sliding mode: K at its layer phi (the
# layer's gain K/phi, chatter against |e| <= phi/lambda); the PID's loop bandwidth
# and the equal-tuned cascade's gains follow lambda by the rule; INDI and the naive
# target fly Eq. 4 at every lambda. ArduSub as flown has no lambda: its position and
# velocity P gains are swept instead, halved and doubled from ArduSub's defaults.
GAINS: Dict[str, Tuple[Tuple[str, Tuple[float, ...]], ...]] = {
    'none': (), 'perceptron': (), 'rbf_gd': (), 'rbf_pinv': (), 'exact_model': (),
    'indi': (), 'indi_naive': (), 'pid': (), 'ardusub_equal': (),
    'ardusub': (('ardusub_posz_p', (0.5, 1.0, 2.0)), ('ardusub_velz_p', (0.5, 1.0, 2.0))),
    'disturbance_observer': (('observer_cutoff', (0.1, 0.25, 0.5, 1.0, 2.5)),),
    'sliding_mode': (('smc_gain', (0.3, 1.0, 3.0)),),
}
OBSERVER_BANDWIDTH = (0.5, 1.0, 2.0)  # fewer lambdas for the observer's 2-D grid
WITHOUT_LAMBDA = ('ardusub',)  # laws whose gains do not follow lambda: one lambda, 1


class Point(NamedTuple):
    """One gain setting of one controller in one scenario, its metrics' means and intervals."""

    scenario: str
    controller: str
    gains: Tuple[Tuple[str, float], ...]
    default: bool  # every factor 1: the controller as the matrix flies it
    metrics: Dict[str, float]
    # Half-width of the 95% confidence interval of each mean (NaN: fewer than 2 seeds).
    half_widths: Dict[str, float] = {}


def grid(controller: str, values: Mapping[str, Any]) -> List[Tuple[Tuple[str, float], ...]]:
    """
    Return the gain settings of ``controller`` in a scenario, as (name, value) overrides.

    Each setting starts with lambda and the swept parameters (what a table
    shows), then the laws' gains the equal-tuning rule gives for them.

    Raises
    ------
    KeyError
        ``controller`` has no sweep (not in :data:`GAINS`).

    """
    axes = GAINS[controller]
    lambdas = (OBSERVER_BANDWIDTH if controller == 'disturbance_observer'
               else (1.0,) if controller in WITHOUT_LAMBDA else BANDWIDTH)
    out = []
    for lam, *factors in itertools.product(lambdas, *(f for _, f in axes)):
        v = dict(values, **{n: float(values[n]) * f for (n, _), f in zip(axes, factors)})
        v['lambda'] = float(values['lambda']) * lam
        shown = (('lambda', v['lambda']),) + tuple((n, v[n]) for n, _ in axes)
        out.append(shown + tuple(sorted(tuning.equal_tuning(v).items())))
    return out


def shown(controller: str, gains: Tuple[Tuple[str, float], ...]) -> Tuple[Tuple[str, float], ...]:
    """Return the swept part of a setting of :func:`grid`: lambda and the controller's axes."""
    return gains[:1 + len(GAINS[controller])]


def tasks(scenarios: Sequence[str], controllers: Sequence[str], seeds: Sequence[int],
          overrides: Tuple[Tuple[str, Any], ...] = (), start_on_reference: bool = True
          ) -> List[ChunkTask]:
    """Return one chunk per (scenario, controller, gain setting); the gains are overrides."""
    out = []
    seeds = tuple(int(s) for s in seeds)
    for s in scenarios:
        values = engine.scenario_values(s, overrides)
        for c in controllers:
            for gains in grid(c, values):
                out.append(ChunkTask(s, c, seeds, False, overrides + gains, start_on_reference))
    return out


def run_point(task: ChunkTask) -> Tuple[ChunkTask, ChunkResult]:
    """Run one point's chunk (module level: executors pickle it); a loop may diverge."""
    with np.errstate(all='ignore'):  # a gain beyond the stable range overflows: inf, not noise
        return task, compiled.run_chunk(task)


def point(task: ChunkTask, result: ChunkResult, n_overrides: int) -> Point:
    """Return the :class:`Point` of a task's result; ``n_overrides``: the run's own overrides."""
    gains = shown(task.controller, task.overrides[n_overrides:])
    values = engine.scenario_values(task.scenario, task.overrides[:n_overrides])
    default = all(math.isclose(v, float(values[n]), rel_tol=1e-12) for n, v in gains)
    with np.errstate(invalid='ignore'):
        means = {m: _mean(x) for m, x in result.metrics.items()}
        halves = {m: _half_width(x) for m, x in result.metrics.items()}
    return Point(task.scenario, task.controller, gains, default, means, halves)


def _half_width(x: np.ndarray) -> float:
    """Half-width of the 95% confidence interval of the mean over the seeds (normal, 1.96)."""
    x = np.asarray(x, dtype=float)
    if x.size < 2 or not np.all(np.isfinite(x)):
        return math.nan
    return float(1.96 * np.std(x, ddof=1) / math.sqrt(x.size))


def _mean(x: np.ndarray) -> float:
    """Mean over the seeds: NaN if no seed has a value, inf if some seed has none or diverged."""
    x = np.asarray(x, dtype=float)
    if np.all(np.isnan(x)):  # e.g. no disturbance step in the scenario
        return math.nan
    return float(np.mean(x)) if np.all(np.isfinite(x)) else math.inf
