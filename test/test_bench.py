"""``rov-depth bench``: one short smoke run (a benchmark, not a timed test).

Timings on a shared 2-core machine are noisy, so nothing here bounds a
latency or a jitter. What is checked holds on any machine that runs the graph
at all: the report's documented keys, rates near nominal (the plant's samples
stay on their grid even when its callbacks come late), causality of every
matched pair (a thrust arrives after the sample it was computed from was
stamped, a d_hat is older than the tick using it), and that no
process of the run is left behind. Like the real-time sil tests, it presumes a
machine that keeps the graph near real time (not one loaded several times over).
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from rov_depth_control import bench, sil
from rov_depth_control.nodes import common

ROV_DEPTH = Path(sys.executable).parent / 'rov-depth'
STAT_KEYS = {'count', 'mean_ms', 'p50_ms', 'p99_ms', 'max_ms'}


def _ordered(stats):
    assert STAT_KEYS <= set(stats), stats
    assert stats['count'] > 0
    assert 0 < stats['p50_ms'] <= stats['p99_ms'] <= stats['max_ms'], stats


def test_bench_smoke(tmp_path):
    # The nodes write the rows this module reads.
    log = common.TimingLog
    assert (log.TIMER, log.THRUST_IN, log.TICK, log.STATE_IN) == \
        (bench.TIMER, bench.THRUST_IN, bench.TICK, bench.STATE_IN)

    bad = subprocess.run([str(ROV_DEPTH), 'bench', '--out', str(tmp_path / 'x'),
                          '--duration', '-1'], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
    assert '--duration' in bad.stderr

    out = tmp_path / 'bench'
    duration = 3.0
    proc = subprocess.run([str(ROV_DEPTH), 'bench', '--out', str(out), '--duration',
                           str(duration)], capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-2000:]
    doc = json.loads((out / 'bench.json').read_text())
    assert proc.stdout == (out / 'bench.md').read_text()
    assert doc['machine']['cpu'] in proc.stdout and doc['machine']['rmw'] in proc.stdout
    assert {'machine', 'config', 'graph', 'baseline', 'verdict'} <= set(doc)
    assert doc['config']['estimator'] == 'rbf_pinv'
    g, b = doc['graph'], doc['baseline']

    for role, nominal in (('plant', 2.0), ('controller', 5.0)):
        gs, bs = g['timer'][role], b['timer'][role]
        for s in (gs, bs):
            assert s['nominal_ms'] == nominal
            assert s['min_ms'] <= s['p50_ms'] <= s['p99_ms'] <= s['max_ms']
            assert 0 <= s['late'] <= s['count']
        # The callbacks cover the window: periods sum to it (less one period at each end).
        for s, window_s in ((gs, g['window_s']), (bs, duration)):
            assert abs(s['mean_ms'] * s['count'] - 1000 * window_s) < 2 * nominal + s['max_ms']
            # A timer can come late, not early on average (the rate is the configured one).
            assert s['mean_ms'] > 0.95 * nominal, s
    rates = g['topic_rates_hz']
    assert abs(rates['/rov/depth']['published'] - 500) < 0.2 * 500, rates
    assert abs(rates['/rov/thrust']['published'] - 200) < 0.2 * 200, rates
    for r in rates.values():
        assert r['recorded'] <= r['published']

    # Nearly every thrust of the window was matched with its receipt at the plant.
    assert g['loop']['count'] >= 0.8 * g['ticks_with_state'] > 0
    parts = g['parts']
    for stats in (g['loop'], parts['sample_to_controller'], parts['tick_to_plant'],
                  parts['transport'], g['d_hat_age'], b['round_trip']):
        _ordered(stats)
        assert stats['min_ms'] > 0, stats  # causality: nothing arrives before it is sent
    # Nothing is published before its stamp. (A tick may use a state that came in
    # after its clock reading, before it took its inputs: wait_for_tick can be < 0.)
    assert parts['plant_publish']['min_ms'] >= 0
    # The parts are those of every matched tick, and add up to the loop.
    assert parts['transport']['count'] == g['loop']['count']
    assert sum(parts[k]['mean_ms'] for k in ('plant_publish', 'sample_to_controller',
                                             'wait_for_tick', 'tick_to_plant')) == \
        pytest.approx(g['loop']['mean_ms'], abs=1e-3)
    assert b['round_trip']['count'] >= 0.8 * b['round_trip']['sent']

    cpu = g['cpu_percent']
    for name in sil.NODES:
        assert 0 < cpu[name] < 100 * doc['machine']['cores'], cpu
    for name in ('timer_500Hz', 'timer_200Hz', 'rt_source', 'rt_echo'):
        assert 0 < b['cpu_percent'][name] < 100, b['cpu_percent']
    v = doc['verdict']
    assert v['plant_p99_within_0.5ms'] == (abs(v['plant_p99_period_ms'] - 2.0) <= 0.5)

    # Nothing of the run is left: the graph's children, the baselines'.
    for marker in (str((out / 'graph').absolute()), str(out.absolute()) + ':bench'):
        assert sil.find_run_processes(marker) == []


def test_bench_dds_smoke():
    """scripts/bench_dds.py (the README's per-message middleware costs) runs and reports
    every subscriber receiving every message (it exits non-zero otherwise)."""
    script = Path(__file__).resolve().parents[1] / 'scripts' / 'bench_dds.py'
    done = subprocess.run([sys.executable, str(script), '--messages', '300', '--readers', '1,2'],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    rows = [line.split('|')[1:-1] for line in done.stdout.splitlines()
            if line.startswith('| 1 ') or line.startswith('| 2 ')]
    assert [int(r[0]) for r in rows] == [1, 2]
    for r in rows:
        publish, receive, wakes = (float(x) for x in r[1:])
        assert publish > 0 and receive > 0 and 0 < wakes <= 1.0
