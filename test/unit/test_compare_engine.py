"""
The chunk engine against the reference analysis; `rov-depth compare` as a user runs it.

The engine keeps running sums instead of time series; its Table 1 cells must
be the analysis' (analysis/table1.py over simulate()'s series) up to the order
of summation (rtol 1e-12 on 2000 terms), and its other metrics what the series
say when computed directly here.
"""

import json
import math
from pathlib import Path
import subprocess
import sys

import numpy as np
from numpy.testing import assert_allclose
import pytest

from rov_depth_control.analysis.series import from_simulation
from rov_depth_control.analysis.table1 import table1_cell
from rov_depth_control.compare import engine
from rov_depth_control.compare.tasks import ChunkTask, METRICS
from rov_depth_control.core import controllers, simulation

ROV_DEPTH = Path(sys.executable).with_name('rov-depth')
SHORT = (('duration', 14.0),)  # past SETTLE_WINDOW: peak_abs_error has samples


def rov_depth(*args):
    return subprocess.run([str(ROV_DEPTH), *map(str, args)], capture_output=True, text=True,
                          timeout=300)


def direct_metrics(values, controller, seeds):
    """Return simulate()'s series, its error and metrics computed from them directly."""
    r = simulation.simulate(values, controller, seeds=np.asarray(seeds))
    t = r.t_ns / 1e9
    j = r.t_ns // r.plant_t_ns[1]
    e = r.z[j] - r.z_d  # z at the latest sample at or before each tick
    events = [0.0] + list(values['setpoint_times'][1:]) if values['trajectory'] == 'steps' \
        else [0.0]
    window = np.zeros(len(t), bool)
    for ev in events:
        window |= (t >= ev) & (t < ev + engine.SETTLE_WINDOW)
    return r, e, {'peak_abs_error': np.abs(e[~window]).max(axis=0),
                  'peak_abs_thrust': np.abs(r.u).max(axis=0)}


@pytest.mark.parametrize('scenario,controller', [
    ('paper', 'none'), ('paper', 'rbf_pinv'), ('payload', 'pid'),
    ('setpoint_steps', 'sliding_mode'), ('thrusters', 'disturbance_observer')])
def test_chunk_metrics_are_table1_and_the_series(scenario, controller):
    seeds = (5, 6, 7)
    res = engine.run_chunk(ChunkTask(scenario, controller, seeds, True, SHORT))
    assert list(res.metrics) == list(METRICS)
    values = controllers.configure(engine.scenario_values(scenario, SHORT), controller)
    r, e, direct = direct_metrics(values, controller, seeds)
    cell = table1_cell(from_simulation(r))
    assert_allclose(res.metrics['u_mse'], cell['u_mse'], rtol=1e-12)
    assert_allclose(res.metrics['z_err_mse'], cell['z_err_mse'], rtol=1e-12)
    for m in ('peak_abs_error', 'peak_abs_thrust'):
        assert np.array_equal(res.metrics[m], direct[m]), m
    assert_allclose(res.metrics['thrust_margin'],
                    direct['peak_abs_thrust'] / values['thrust_limit'], rtol=1e-15)
    # Settling (one event: the start): from it on the error stays within the
    # tolerance and one tick before it did not; NaN: still outside at the end.
    if values['trajectory'] == 'cosine':
        t = r.t_ns / 1e9
        for i, ts in enumerate(res.metrics['settling_time']):
            if math.isnan(ts):
                assert abs(e[-1, i]) > engine.SETTLE_TOLERANCE
                continue
            k = int(round(ts * values['control_rate']))
            assert np.all(np.abs(e[k:, i]) <= engine.SETTLE_TOLERANCE)
            assert abs(e[k - 1, i]) > engine.SETTLE_TOLERANCE and t[k] == pytest.approx(ts)
    # The trace is seed 5's run.
    single = simulation.simulate(dict(values, seed=5), controller)
    assert np.array_equal(res.trace['u'], single.u)
    assert np.array_equal(res.trace['d_hat'], single.d_hat)
    assert res.steps == len(seeds) * len(r.plant_t_ns)


def test_a_chunk_is_a_pure_function_of_its_seeds():
    whole = engine.run_chunk(ChunkTask('waves', 'perceptron', (1, 2, 3, 4), False, SHORT))
    parts = [engine.run_chunk(ChunkTask('waves', 'perceptron', s, False, SHORT))
             for s in ((3, 4), (1, 2))]
    for m in METRICS:
        assert np.array_equal(whole.metrics[m],
                              np.concatenate([parts[1].metrics[m], parts[0].metrics[m]]),
                              equal_nan=True), m


def test_compare_writes_the_matrix_and_is_the_same_however_chunked(tmp_path):
    args = ['--scenarios', 'paper,positive_buoyancy', '--controllers', 'pid,rbf_gd',
            '--seeds', 6, '--duration', 4, '--reference', 'none']
    r1 = rov_depth('compare', '--out', tmp_path / 'a', '--chunk', 2, '--workers', 2, *args)
    assert r1.returncode == 0, r1.stderr
    r2 = rov_depth('compare', '--out', tmp_path / 'b', '--chunk', 6, '--workers', 1, *args)
    assert r2.returncode == 0, r2.stderr
    a, b = (json.loads((tmp_path / d / 'compare.json').read_text()) for d in 'ab')
    assert a['stats'] == b['stats'] and a['paired'] == b['paired']
    assert a['controllers'] == ['none', 'pid', 'rbf_gd']  # the reference joins the matrix
    assert a['n_seeds'] == {'paper': 6, 'positive_buoyancy': 6}
    for f in ('compare.md', 'compare_heatmap.png', 'scenario_paper.png',
              'scenario_positive_buoyancy.png'):
        assert (tmp_path / 'a' / f).stat().st_size > 0, f
    assert 'steps/s' in r1.stderr and 'peak memory' in r1.stderr
    grid = simulation.Grid(engine.scenario_values('paper', (('duration', 4.0),)))
    assert a['meta']['plant_steps'] == 2 * 3 * 6 * grid.n_samples


@pytest.mark.parametrize('make_args,expect', [
    (lambda d: ['--scenarios', 'paper,arctic'], "unknown scenario 'arctic'"),
    (lambda d: ['--controllers', 'pid,lqr'], "unknown controller 'lqr'"),
    (lambda d: ['--reference', 'lqr'], "unknown --reference 'lqr'"),
    (lambda d: ['--seeds', 1], '--seeds must be at least 2'),
    (lambda d: ['--scenarios', str(d / 'bad.yaml')],
     "parameter 'thruster_time_constant' = -1.0 is out of range"),
    (lambda d: ['--scenarios', str(d / 'missing.yaml')], 'not found'),
    (lambda d: ['--scheduler', 'tcp://127.0.0.1:9'], 'cannot reach the Dask scheduler'),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, make_args, expect):
    (tmp_path / 'bad.yaml').write_text(
        '/**:\n  ros__parameters:\n    thruster_time_constant: -1.0\n')
    r = rov_depth('compare', '--out', tmp_path / 'o', *make_args(tmp_path))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and expect in lines[0], r.stderr
    assert not (tmp_path / 'o' / 'compare.json').exists()


def test_a_run_shorter_than_the_settling_window_has_no_peak_error():
    res = engine.run_chunk(ChunkTask('paper', 'perceptron', (1, 2), False,
                                     (('duration', engine.SETTLE_WINDOW - 1.0),)))
    assert np.isnan(res.metrics['peak_abs_error']).all()
    assert np.isfinite(res.metrics['u_mse']).all()
