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
from rov_depth_control.core import simulation

ROV_DEPTH = Path(sys.executable).with_name('rov-depth')
# Past SETTLE_WINDOW (peak_abs_error has samples) and past the payload's pickup (10 s).
SHORT = (('duration', 14.0),)


def rov_depth(*args):
    return subprocess.run([str(ROV_DEPTH), *map(str, args)], capture_output=True, text=True,
                          timeout=300)


def _after(t, events, e, tolerance):
    """Largest time after an event until |e| stays within ``tolerance`` (NaN: never)."""
    out = np.zeros(e.shape[1])
    ends = list(events[1:]) + [np.inf]
    for start, end in zip(events, ends):
        inside = (t >= start) & (t < end)
        if not inside.any():
            continue
        ti, ei = t[inside], np.abs(e[inside])
        for lane in range(e.shape[1]):
            beyond = np.flatnonzero(ei[:, lane] > tolerance)
            if beyond.size == 0:
                continue
            if beyond[-1] == ti.size - 1:
                out[lane] = np.nan
            elif not np.isnan(out[lane]):
                out[lane] = max(out[lane], ti[beyond[-1] + 1] - start)
    return out


def direct_metrics(values, controller, seeds):
    """Return simulate()'s series, its error and every metric computed from them directly."""
    r = simulation.simulate(values, controller, seeds=np.asarray(seeds))
    t = r.t_ns / 1e9
    t_c = 1.0 / values['control_rate']
    j = r.t_ns // r.plant_t_ns[1]
    e = r.z[j] - r.z_d  # z at the latest sample at or before each tick
    events = [0.0] + list(values['setpoint_times'][1:]) if values['trajectory'] == 'steps' \
        else [0.0]
    window = np.zeros(len(t), bool)
    for ev in events:
        window |= (t >= ev) & (t < ev + engine.SETTLE_WINDOW)
    steps = engine.disturbance_steps(values)
    after_step = np.zeros(len(t), bool)
    for a, b in zip(steps, list(steps[1:]) + [np.inf]):
        after_step |= (t >= a) & (t < min(b, a + engine.SETTLE_WINDOW))
    lim = values['thrust_limit']
    applied = np.minimum(np.abs(r.u), lim)
    nan = np.full(len(seeds), np.nan)
    return r, e, {
        'u_mse': np.mean(r.u ** 2, axis=0), 'z_err_mse': np.mean(e ** 2, axis=0),
        'peak_abs_error': np.abs(e[~window]).max(axis=0),
        'settling_time': _after(t, events, e, engine.SETTLE_TOLERANCE),
        'peak_abs_thrust': np.abs(r.u).max(axis=0),
        'thrust_margin': np.abs(r.u).max(axis=0) / lim,
        'steady_rms_error': np.sqrt(np.mean(e[~window] ** 2, axis=0)),
        'iae': np.sum(np.abs(e), axis=0) * t_c,
        'disturbance_peak_error': np.abs(e[after_step]).max(axis=0) if steps else nan,
        'recovery_time': _after(t, steps, e, engine.RECOVERY_TOLERANCE) if steps else nan,
        'saturated_fraction': np.mean(np.abs(r.u) > lim, axis=0),
        'command_chatter': np.sqrt(np.mean(np.diff(r.u, axis=0) ** 2, axis=0)),
        'command_energy': np.sum(applied ** 1.5, axis=0) * t_c,
        # What the thrusters applied, at the sample each tick reads.
        'thrust_chatter': np.sqrt(np.mean(np.diff(r.thrust[j], axis=0) ** 2, axis=0)),
        'thrust_energy': np.sum(np.abs(r.thrust[j]) ** 1.5, axis=0) * t_c}


# Sums of 2800 terms in another order: a few ulps apart. Extremes and the
# times of a tick are the same numbers: exact.
EXACT = ('peak_abs_error', 'peak_abs_thrust', 'disturbance_peak_error', 'settling_time',
         'recovery_time', 'saturated_fraction')


@pytest.mark.parametrize('scenario,controller,start_on_reference', [
    ('paper', 'none', False), ('paper', 'rbf_pinv', True), ('payload', 'pid', True),
    ('payload', 'none', False), ('setpoint_steps', 'sliding_mode', True),
    ('thrusters', 'disturbance_observer', False), ('thrusters', 'pid', False)])
def test_chunk_metrics_are_table1_and_the_series(scenario, controller, start_on_reference):
    seeds = (5, 6, 7)
    task = ChunkTask(scenario, controller, seeds, True, SHORT, start_on_reference)
    res = engine.run_chunk(task)
    assert list(res.metrics) == list(METRICS)
    values = engine.chunk_values(task)
    r, e, direct = direct_metrics(values, controller, seeds)
    cell = table1_cell(from_simulation(r))
    assert_allclose(res.metrics['u_mse'], cell['u_mse'], rtol=1e-12)
    assert_allclose(res.metrics['z_err_mse'], cell['z_err_mse'], rtol=1e-12)
    for m in METRICS:
        if m in EXACT:
            assert np.array_equal(res.metrics[m], direct[m], equal_nan=True), m
        else:
            assert_allclose(res.metrics[m], direct[m], rtol=1e-12, atol=0.0, err_msg=m)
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
            assert k == 0 or (abs(e[k - 1, i]) > engine.SETTLE_TOLERANCE
                              and t[k] == pytest.approx(ts))
    # The trace is seed 5's run.
    single = simulation.simulate(dict(values, seed=5), controller)
    assert np.array_equal(res.trace['u'], single.u)
    assert np.array_equal(res.trace['d_hat'], single.d_hat)
    assert np.array_equal(res.trace['d'], single.d[np.asarray(r.t_ns // r.plant_t_ns[1])])
    assert res.steps == len(seeds) * len(r.plant_t_ns)


@pytest.mark.parametrize('scenario', ['paper', 'setpoint_steps'])
def test_a_comparison_starts_on_the_reference(scenario):
    values = engine.chunk_values(ChunkTask(scenario, 'none', (1,), overrides=SHORT))
    r = simulation.simulate(values, 'none')
    assert r.z[0] == r.z_d[0] and r.z_dot[0] == r.z_dot_d[0]
    kept = engine.chunk_values(ChunkTask(scenario, 'none', (1,), overrides=SHORT,
                                         start_on_reference=False))
    assert kept['initial_depth'] == engine.scenario_values(scenario, SHORT)['initial_depth']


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
    # Memory as the chunks' processes measured it (wherever they ran), the largest.
    assert 'MiB per process running chunks' in r1.stderr
    assert a['meta']['peak_rss_mib']['largest_chunk_process'] > 10.0  # numpy alone is more
    grid = simulation.Grid(engine.scenario_values('paper', (('duration', 4.0),)))
    assert a['meta']['plant_steps'] == 2 * 3 * 6 * grid.n_samples


@pytest.mark.parametrize('make_args,expect', [
    (lambda d: ['--scenarios', 'paper,arctic'], "unknown scenario 'arctic'"),
    (lambda d: ['--controllers', 'pid,lqr'], "unknown controller 'lqr'"),
    (lambda d: ['--reference', 'lqr'], "unknown --reference 'lqr'"),
    (lambda d: ['--seeds', 1], '--seeds must be at least 2'),
    (lambda d: ['--threshold', -0.001], '--threshold must be a depth >= 0 m'),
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
