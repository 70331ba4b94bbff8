"""
Gain sweeps of ``rov-depth compare --sweep``: each controller over its main gain(s).

A controller's gains are swept as multiples of the scenario's values (its
defaults, tuned by a common rule), so the grid follows whatever the defaults
are; every point is one chunk of seeds through the engine, and a point's
result is the mean of each metric over its seeds. :mod:`.fronts` turns the
points into Pareto fronts.
"""

from __future__ import annotations

import itertools
import math
from typing import Any, Dict, List, Mapping, NamedTuple, Sequence, Tuple

import numpy as np

from . import engine
from .tasks import ChunkResult, ChunkTask

LAMBDA = (0.25, 0.5, 1.0, 2.0, 4.0)
# controller -> ((parameter, factors of the scenario's value), ...): the grid is
# their product. FL with any estimator: lambda of Eq. 4; the observer: also its
# cut-off (the lag it trades against noise); the PID: its two loop bandwidths;
# the sliding mode: K and the boundary layer phi (chatter against |e| <= phi/lambda).
GAINS: Dict[str, Tuple[Tuple[str, Tuple[float, ...]], ...]] = {
    'none': (('lambda', LAMBDA),),
    'perceptron': (('lambda', LAMBDA),),
    'rbf_gd': (('lambda', LAMBDA),),
    'rbf_pinv': (('lambda', LAMBDA),),
    'exact_model': (('lambda', LAMBDA),),
    'indi': (('lambda', LAMBDA),),
    'disturbance_observer': (('lambda', (0.5, 1.0, 2.0)),
                             ('observer_cutoff', (0.5, 2.5, 10.0, 25.0))),
    'pid': (('lambda', (0.5, 1.0, 2.0)), ('pid_velocity_bandwidth', (0.5, 1.0, 2.0))),
    'sliding_mode': (('smc_gain', (0.3, 1.0, 3.0)), ('smc_boundary', (0.3, 1.0, 3.0))),
}


class Point(NamedTuple):
    """One gain setting of one controller in one scenario, and its metrics' means."""

    scenario: str
    controller: str
    gains: Tuple[Tuple[str, float], ...]
    default: bool  # every factor 1: the controller as the matrix flies it
    metrics: Dict[str, float]


def grid(controller: str, values: Mapping[str, Any]) -> List[Tuple[Tuple[str, float], ...]]:
    """
    Return the gain settings of ``controller`` in a scenario, as (name, value) pairs.

    Raises
    ------
    KeyError
        ``controller`` has no sweep (not in :data:`GAINS`).

    """
    axes = GAINS[controller]
    names = [n for n, _ in axes]
    return [tuple((n, float(values[n]) * f) for n, f in zip(names, factors))
            for factors in itertools.product(*(f for _, f in axes))]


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
    """Run one point's chunk (module level: the executors pickle it); a diverging loop is allowed."""
    with np.errstate(all='ignore'):  # a gain beyond the stable range overflows: inf, not noise
        return task, engine.run_chunk(task)


def point(task: ChunkTask, result: ChunkResult, n_overrides: int) -> Point:
    """Return the :class:`Point` of a task's result; ``n_overrides``: the run's own overrides."""
    gains = task.overrides[n_overrides:]
    values = engine.scenario_values(task.scenario, task.overrides[:n_overrides])
    default = all(math.isclose(v, float(values[n]), rel_tol=1e-12) for n, v in gains)
    with np.errstate(invalid='ignore'):
        means = {m: _mean(x) for m, x in result.metrics.items()}
    return Point(task.scenario, task.controller, gains, default, means)


def _mean(x: np.ndarray) -> float:
    """Mean over the seeds: NaN if no seed has a value, inf if some seed has none or diverged."""
    x = np.asarray(x, dtype=float)
    if np.all(np.isnan(x)):  # e.g. no disturbance step in the scenario
        return math.nan
    return float(np.mean(x)) if np.all(np.isfinite(x)) else math.inf
