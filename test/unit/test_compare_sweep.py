"""Gain sweeps, Pareto fronts and the delay margin's bisection, on cases with a known answer."""

import itertools
import math

import numpy as np
import pytest

from rov_depth_control.compare import fronts, margins, sweep


@pytest.mark.parametrize('x,y,expect', [
    ([1, 2, 3], [3, 2, 1], [0, 1, 2]),            # a trade-off: all on the front
    ([1, 2, 3], [1, 2, 3], [0]),                  # one point dominates
    ([3, 1, 2, 2], [1, 3, 2, 5], [1, 2, 0]),      # (2, 5) dominated by (2, 2)
    ([1, 1, 2], [2, 2, 1], [0, 2]),               # equal points: the first kept
    ([1, math.inf, 0.5, 2], [math.nan, 0.1, 3, 1], [2, 3]),  # non-finite: on no front
])
def test_pareto_keeps_exactly_the_non_dominated_points(x, y, expect):
    assert fronts.pareto(x, y) == expect


def test_pareto_agrees_with_the_definition_on_random_points():
    rng = np.random.default_rng(3)
    x, y = rng.uniform(size=200), rng.uniform(size=200)
    front = set(fronts.pareto(x, y))
    for i in range(200):
        dominated = any(x[j] <= x[i] and y[j] <= y[i] and (x[j] < x[i] or y[j] < y[i])
                        for j in range(200))
        assert (i in front) is not dominated


def _point(scenario, controller, effort, error, default=False):
    metrics = {'thrust_chatter': effort, 'thrust_energy': 10.0 * effort,
               'steady_rms_error': error}
    return sweep.Point(scenario, controller, (('lambda', effort),), default, metrics)


def test_fronts_per_controller_and_overall():
    pts = [_point('paper', 'a', 1.0, 3e-3), _point('paper', 'a', 2.0, 1e-3),
           _point('paper', 'a', 3.0, 2e-3), _point('paper', 'b', 1.5, 1.5e-3, True),
           _point('waves', 'a', 1.0, 1e-3)]
    f = fronts.fronts(pts, 'thrust_chatter')
    assert f['paper']['controllers']['a'] == [pts[0], pts[1]]
    assert f['paper']['controllers']['b'] == [pts[3]]
    assert f['paper']['overall'] == [pts[0], pts[3], pts[1]]
    assert f['waves']['overall'] == [pts[4]]
    md = fronts.markdown(pts, {'n_seeds': 4})
    assert '| b* (default) | lambda 1.5 | 1.5 | 1.5 | 15 |' in md
    assert '| a | lambda 3 |' not in md  # dominated: not listed


def test_the_grid_is_the_product_of_factors_of_the_scenarios_values():
    values = {'smc_gain': 40.0, 'smc_boundary': 0.2}
    g = sweep.grid('sliding_mode', values)
    (_, fk), (_, fp) = sweep.GAINS['sliding_mode']
    assert g == [(('smc_gain', 40.0 * a), ('smc_boundary', 0.2 * b))
                 for a, b in itertools.product(fk, fp)]
    assert sum(all(v == values[n] for n, v in gains) for gains in g) == 1  # the default once


@pytest.mark.parametrize('low,high', [(0, 250), (0, 1), (3, 17)])
def test_bisection_finds_the_first_failing_integer_of_a_monotone_function(low, high):
    thresholds = {'below': low, 'inside': (low + high + 1) // 2, 'last': high,
                  'never': high + 1, 'first_step': low + 1}
    calls = []

    def fails(batch):
        calls.append(batch)
        return {k: n >= thresholds[k] for k, n in batch.items()}

    got = margins.bisect(fails, thresholds, low, high)
    assert got == {k: (t if t <= high else None) for k, t in thresholds.items()}
    per_key = {k: sum(k in c for c in calls) for k in thresholds}
    assert max(per_key.values()) <= margins.rounds(low, high)


@pytest.mark.parametrize('metrics,expect', [
    ({'steady_rms_error': [0.001, 0.019], 'peak_abs_thrust': [10.0, 12.0]}, False),
    ({'steady_rms_error': [0.001, 0.021], 'peak_abs_thrust': [10.0, 12.0]}, True),
    ({'steady_rms_error': [0.001, math.nan], 'peak_abs_thrust': [10.0, 12.0]}, True),
    ({'steady_rms_error': [0.001, 0.002], 'peak_abs_thrust': [10.0, math.inf]}, True),
])
def test_a_loop_fails_when_unstable_or_beyond_the_bound(metrics, expect):
    assert margins.failed({k: np.array(v) for k, v in metrics.items()}) is expect
