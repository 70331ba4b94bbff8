"""bench.md's comparison of the graph runs with the live run (``rov-depth bench --live``)."""

from rov_depth_control.bench.report import compare_executors, executors_table


def _stats(p99):
    return {'count': 100, 'p50_ms': 2.0, 'p99_ms': p99, 'max_ms': 2 * p99, 'late': 1,
            'late_pct': 1.0}


def _graph(p99, late, **extra):
    g = {'timer': {'plant': _stats(p99), 'controller': _stats(5.5)}, 'loop': _stats(3 * p99),
         'parts': {'transport': _stats(p99)},
         'cpu_percent': {'plant': 30.0, 'controller': 15.0},
         'cpu_us_per_message': {'plant': {'cpu_us': 110.0}, 'controller': {'cpu_us': 80.0}},
         'deadlines': {'budget_ms': 50.0, 'late': late, 'largest_gap_ms': 12.5,
                       'latest_tick_ms': 40.0}}
    g.update(extra)
    return g


def test_the_live_run_is_compared_with_the_run_before_it():
    live = _graph(2.6, ['plant loop 0.060 s late at t = 2.48 s'],
                  live={'received': {'/rov/depth': 10, '/rov/thrust': 4}})
    live['cpu_percent'].update(live=15.6, live_client=7.4)
    graphs = {'own_loop': _graph(2.5, []), 'own_loop+live': live}
    doc = {'graphs': graphs, 'verdict': {'executors': compare_executors(graphs, 'own_loop')}}
    assert doc['verdict']['executors']['own_loop+live']['holds'] is True  # x1.04 both
    lines = executors_table(doc)
    assert '| --- | --- | --- |' in lines
    rows = {line.split(' | ')[0].lstrip('| '): line for line in lines if line.startswith('|')}
    assert rows['largest stream gap / latest tick (budget 50 ms)'].endswith(
        '| 12.5 / 40 (within) | 12.5 / 40 (1 beyond) |')
    assert rows['CPU % of one core: live node / its client'].endswith('| - / - | 15.6 / 7.4 |')
    assert rows['messages the live client received'].endswith('| - | 14 |')
    assert any(line.startswith('own_loop+live against own_loop:') for line in lines)
