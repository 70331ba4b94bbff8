"""
``rov-depth bench``: one short smoke run (a benchmark, not a timed test).

Timings on a shared 2-core machine are noisy, so nothing here bounds a
latency, a jitter or how many ticks ran in a wall-clock window. What is checked
holds on any machine that runs the graph at all: the report's documented keys,
counts against the nodes' own logs (every sample on the plant's grid, published
once and counted by the bag's sequence numbers, even when its callbacks come
late; one thrust per controller tick; the plant receives only thrusts the
controller sent), causality of every matched pair (a thrust arrives after the
sample it was computed from was stamped, a d_hat is older than the tick using
it), and that no process of the run is left behind.
"""

import json
from pathlib import Path
import re
import subprocess
import sys

import numpy as np
import pytest

from rov_depth_control import topics
from rov_depth_control.sil.graph import NODES
from rov_depth_control.sil.processes import find_run_processes
from rov_depth_control.timing_log import read_log, rows, THRUST_IN, TICK, TIMER

ROV_DEPTH = Path(sys.executable).parent / 'rov-depth'
STAT_KEYS = {'count', 'mean_ms', 'p50_ms', 'p99_ms', 'max_ms'}


def _ordered(stats):
    assert STAT_KEYS <= set(stats), stats
    assert stats['count'] > 0
    assert 0 < stats['p50_ms'] <= stats['p99_ms'] <= stats['max_ms'], stats


def test_bench_smoke(tmp_path):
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

    # Counts and rates below are of what the nodes did, never of what a wall-clock
    # window should have held: how many ticks a loaded machine lets run is its own.
    rounding = 0.5e-4  # [ms] of a rounded mean, times the count: the sums' slack
    for role, nominal in (('plant', 2.0), ('controller', 5.0)):
        gs, bs = g['timer'][role], b['timer'][role]
        for s in (gs, bs):
            assert s['nominal_ms'] == nominal
            assert s['min_ms'] <= s['p50_ms'] <= s['p99_ms'] <= s['max_ms']
            assert 0 <= s['late'] <= s['count']
            # A grid timer (the own loop's, rcl's) runs each tick at or after its grid time
            # and at most once per grid time, so its mean period is at least nominal less
            # the first tick's lateness over the count: 5 % of 3 s would take a 150 ms stall.
            assert s['mean_ms'] > 0.95 * nominal, s
        # The baseline's periods start after its warm-up and end at the first callback
        # past its duration.
        assert bs['mean_ms'] * bs['count'] < 1000 * duration + bs['max_ms'] + \
            rounding * bs['count']
    rates = g['topic_rates_hz']
    for r in rates.values():
        assert r['recorded'] <= r['published']
    # Rates are rounded to 0.1 Hz: times the window (3 s), within 0.15 of a message.
    start = g['window_start_ns']
    end = start + int(round(g['window_s'] * 1e9))
    timing = out / 'timing'
    plant_log = read_log(timing / 'plant.bin')
    # Each sample is stamped with its time on the plant's grid and published once,
    # however late the callbacks (one publishes every sample that fell due): the
    # stamps its log says it published are distinct, those of the world (from its
    # t = 0, the first reference stamp) points of one grid, the held vehicle's before
    # them; and the bag's sequence numbers of the window count exactly those.
    t_p = 2_000_000
    stamps = np.sort(np.concatenate([newest - t_p * np.arange(steps) for _, steps, newest
                                     in rows(plant_log, TIMER).tolist()]))
    assert np.all(np.diff(stamps) > 0)
    world = (stamps >= start) & ((stamps - start) % t_p == 0)
    first = int(np.argmax(world))
    assert world[first:].all()
    # The plant holds (and publishes held samples) until the latched start reaches it,
    # which it reports ("received X ms after it"): a held sample is stamped after t = 0
    # only within that lateness (and the tick that took it), and the world's samples
    # stamped up to the last held one are not published (a topic's stamps never go back).
    plant_text = (out / 'graph' / 'logs' / doc['config']['estimator'] / 'plant.log').read_text()
    late_ms = float(re.search(r'reference start, received ([0-9.]+) ms after it',
                              plant_text).group(1))
    held_after_t0 = stamps[:first][stamps[:first] >= start]
    assert np.all(held_after_t0 < start + int(late_ms * 1e6) + t_p), (late_ms, held_after_t0)
    withheld = (int(stamps[first]) - start) // t_p  # world samples not published
    in_window = int(((stamps >= start) & (stamps < end)).sum())
    assert round(rates[topics.DEPTH]['published'] * g['window_s']) == in_window, rates
    # That is every grid point of the window, less the withheld, plus the held samples
    # after t = 0, unless the plant fell more than 0.1 s behind and skipped the lost
    # time (which it logs).
    if 'behind the clock' not in plant_text:
        assert in_window == round(1000 * g['window_s'] / 2.0) - withheld + held_after_t0.size
    # One thrust per controller tick that ran (a tick later than a period is skipped, not
    # sent twice): the thrusts of the window, by sequence number, are its ticks.
    assert round(rates[topics.THRUST]['published'] * g['window_s']) == \
        g['timer']['controller']['count'] + 1, rates

    # What the plant received is what the controller sent, each once (best effort may
    # drop some: how many is the machine's, reported as thrusts_not_received).
    thrust_in = rows(plant_log, THRUST_IN)[:, 0]
    sent = rows(read_log(timing / 'controller.bin'), TICK)[:, 0]
    assert thrust_in.size == np.unique(thrust_in).size > 0
    assert np.isin(thrust_in, sent).all()
    assert g['loop']['count'] > 0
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
    assert 0 < b['round_trip']['count'] <= b['round_trip']['sent']  # one echo per message at most

    cpu = g['cpu_percent']
    for name in NODES:
        assert 0 < cpu[name] < 100 * doc['machine']['cores'], cpu
    for name in ('timer_500Hz', 'timer_200Hz', 'rt_source', 'rt_echo'):
        assert 0 < b['cpu_percent'][name] < 100, b['cpu_percent']
    v = doc['verdict']
    assert v['plant_p99_within_0.5ms'] == (abs(v['plant_p99_period_ms'] - 2.0) <= 0.5)

    # The same graph again with the plant and the controller on rclpy's EventsExecutor
    # (a timer, typed callbacks and messages), compared with the first run.
    assert doc['config']['executors'] == ['own_loop', 'events']
    assert doc['graphs']['own_loop'] == g
    events = doc['graphs']['events']
    assert events['executor'] == 'events'
    for stats in (events['timer']['plant'], events['timer']['controller'], events['loop']):
        _ordered(stats)
    for run in (g, events):
        assert set(run['cpu_us_per_message']) == {'plant', 'controller'}
    c = v['executors']['events']
    assert c['against'] == 'own_loop' and c['holds'] == (
        c['plant_p99_period_ratio'] <= 1.1 and c['loop_p99_ratio'] <= 1.1)
    assert '| plant and controller on [ms] | own_loop | events |' in proc.stdout

    # Nothing of the run is left: the graphs' children, the baselines'.
    for marker in (str((out / 'graph').absolute()), str((out / 'graph-events').absolute()),
                   str(out.absolute()) + ':bench'):
        assert find_run_processes(marker) == []


def test_bench_dds_smoke():
    """
    Check that scripts/bench_dds.py runs and reports every subscriber receiving every message.

    The script measures the README's per-message middleware costs; it exits non-zero
    otherwise.
    """
    script = Path(__file__).resolve().parents[2] / 'scripts' / 'bench_dds.py'
    done = subprocess.run([sys.executable, str(script), '--messages', '300', '--readers', '1,2'],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    rows = [line.split('|')[1:-1] for line in done.stdout.splitlines()
            if line.startswith('| 1 ') or line.startswith('| 2 ')]
    assert [int(r[0]) for r in rows] == [1, 2]
    for r in rows:
        publish, receive, wakes = (float(x) for x in r[1:])
        assert publish > 0 and receive > 0 and 0 < wakes <= 1.0
