"""Gain sweeps, Pareto fronts and the delay margin's bisection, on cases with a known answer."""

import itertools
import json
import math
from pathlib import Path
import subprocess
import sys

import numpy as np
from numpy.testing import assert_allclose
import pytest

from rov_depth_control.compare import engine, fronts, margins, sweep
from rov_depth_control.compare.tasks import ChunkResult, ChunkTask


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


def test_the_grid_retunes_every_law_to_each_bandwidth():
    values = engine.scenario_values('paper')
    g = sweep.grid('sliding_mode', values)
    (_, fk), = sweep.GAINS['sliding_mode']
    assert len(g) == len(sweep.BANDWIDTH) * len(fk)
    for gains, (lam, k) in zip(g, itertools.product(sweep.BANDWIDTH, fk)):
        v = dict(gains)
        assert v['lambda'] == values['lambda'] * lam and v['smc_gain'] == values['smc_gain'] * k
        # Its layer phi is its own, not the rule's: K alone sweeps the layer's gain K/phi.
        assert 'smc_boundary' not in v
        assert sweep.shown('sliding_mode', gains) == gains[:2]
    # Factor 1 everywhere is the scenario's own setting: the matrix's controller.
    defaults = [gains for gains in g if all(math.isclose(x, values[n], rel_tol=1e-12)
                                            for n, x in gains)]
    assert len(defaults) == 1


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
    # Holding, but by saturating on 2% of the ticks of one seed: failed.
    ({'steady_rms_error': [0.001, 0.002], 'peak_abs_thrust': [10.0, 12.0],
      'saturated_fraction': [0.0, 0.02]}, True),
    ({'steady_rms_error': [0.001, 0.002], 'peak_abs_thrust': [10.0, 12.0],
      'saturated_fraction': [0.0, 0.01]}, False),
])
def test_a_loop_fails_when_unstable_or_beyond_the_bound(metrics, expect):
    assert margins.failed({k: np.array(v) for k, v in metrics.items()}) is expect


ROV_DEPTH = Path(sys.executable).with_name('rov-depth')
SHORT = 11.0  # past the settling window: a steady error to score


def rov_depth(*args):
    return subprocess.run([str(ROV_DEPTH), *map(str, args)], capture_output=True, text=True,
                          timeout=600)


def test_sweep_writes_every_setting_and_its_fronts(tmp_path):
    r = rov_depth('compare', '--sweep', '--out', tmp_path, '--scenarios', 'payload',
                  '--controllers', 'indi,sliding_mode', '--seeds', 2, '--duration', SHORT)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / 'sweep.json').read_text())
    values = engine.scenario_values('payload', (('duration', SHORT),))
    assert len(doc['points']) == len(sweep.grid('indi', values)) + len(
        sweep.grid('sliding_mode', values))
    assert sum(p['default'] for p in doc['points']) == 2  # one per controller
    # A point is its chunk: the same seeds and gains give the same means.
    p = doc['points'][-1]
    gains = sweep.grid('sliding_mode', values)[-1]
    res = engine.run_chunk(ChunkTask('payload', 'sliding_mode', (1, 2), False,
                                     (('duration', SHORT),) + gains))
    assert p['gains'] == [list(g) for g in sweep.shown('sliding_mode', gains)]
    assert_allclose(p['metrics']['steady_rms_error'], np.mean(res.metrics['steady_rms_error']),
                    rtol=1e-15)
    assert (tmp_path / 'sweep_payload.png').stat().st_size > 10000
    assert 'steady_rms_error against thrust_chatter' in (tmp_path / 'sweep.md').read_text()
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith('compare --sweep: 20 gain settings x 2 seeds in ') and ' s on ' in last


def test_delay_margin_is_the_first_delay_that_fails(tmp_path):
    r = rov_depth('compare', '--delay-margin', '--out', tmp_path, '--scenarios', 'paper',
                  '--controllers', 'indi', '--seeds', 1, '--duration', SHORT)
    assert r.returncode == 0, r.stderr
    margin = json.loads((tmp_path / 'margins.json').read_text())['delay_margin_s']['paper']['indi']
    assert margin is not None and margin > 0.0  # the loop holds without delay, fails by 0.5 s
    period = 1.0 / engine.scenario_values('paper')['plant_rate']
    n = round(margin / period)

    def metrics(k):
        task = ChunkTask('paper', 'indi', (1,), False,
                         (('duration', SHORT), ('measurement_delay', k * period)))
        return sweep.run_point(task)[1].metrics

    bound = margins.bound_for(metrics(0))
    assert bound == max(margins.ERROR_BOUND, margins.GROWTH * metrics(0)['steady_rms_error'][0])
    assert margins.failed(metrics(n), bound) and not margins.failed(metrics(n - 1), bound)
    assert '| paper |' in (tmp_path / 'margins.md').read_text()


@pytest.mark.parametrize('args,expect', [
    (['--sweep', '--delay-margin'], '--sweep and --delay-margin are separate runs'),
    (['--sweep', '--seeds', 0], '--seeds must be at least 1'),
])
def test_bad_study_input_is_one_line_and_exit_2(tmp_path, args, expect):
    r = rov_depth('compare', '--out', tmp_path, *args)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and expect in lines[0], r.stderr


def test_a_points_interval_is_the_95_percent_interval_of_its_seeds_mean():
    ERROR = fronts.ERROR
    # Four seeds' steady errors: mean 2.5 mm, sample std sqrt(5/3) mm.
    task = ChunkTask('paper', 'pid', (1, 2, 3, 4), False, ())
    err = np.array([1e-3, 2e-3, 3e-3, 4e-3])
    result = ChunkResult('paper', 'pid', np.arange(1, 5), {ERROR: err}, None, 0, 0.0)
    p = sweep.point(task, result, 0)
    assert p.metrics[ERROR] == pytest.approx(2.5e-3, rel=1e-12)
    assert p.half_widths[ERROR] == pytest.approx(1.96 * math.sqrt(5 / 3) * 1e-3 / 2, rel=1e-12)
    one = sweep.point(task._replace(seeds=(1,)), result._replace(metrics={ERROR: err[:1]}), 0)
    assert math.isnan(one.half_widths[ERROR])


def test_ardusub_is_swept_over_its_own_gains_not_lambda():
    values = engine.scenario_values('realistic')
    g = sweep.grid('ardusub', values)
    assert len(g) == 9 and all(dict(p)['lambda'] == values['lambda'] for p in g)
    posz = sorted({dict(p)['ardusub_posz_p'] for p in g})
    assert posz == [0.5 * values['ardusub_posz_p'], values['ardusub_posz_p'],
                    2.0 * values['ardusub_posz_p']]
