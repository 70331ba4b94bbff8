"""Deadline accounting: loop records, stream gaps, the degraded verdict (ROS-free)."""

import json
import time

import numpy as np
import pytest

from rov_depth_control import deadlines, topics
from rov_depth_control.analysis.report import markdown
from rov_depth_control.analysis.series import Series

MS = 1_000_000


def test_loop_record_counts_lateness_and_skips(tmp_path):
    rec = deadlines.LoopRecord(2 * MS)
    for k, late in enumerate([0, 1 * MS, 5 * MS, 0, int(2.5 * MS)]):
        rec.tick(k * 2 * MS, k * 2 * MS + late)
    assert rec.ticks == 5
    assert rec.late_ticks == 2                 # 5 ms and 2.5 ms exceed one 2 ms period
    assert rec.missed_periods == 2 + 1
    assert (rec.largest_late_ns, rec.largest_late_at_ns) == (5 * MS, 4 * MS)
    rec.skip(100 * MS, 336 * MS)
    assert rec.skipped_ns == 336 * MS and rec.skips == [(100 * MS, 336 * MS)]
    rec.write(tmp_path / 'plant.loop.json', 'plant')
    back = deadlines.read_loop_report(tmp_path / 'plant.loop.json')
    assert back['node'] == 'plant' and back['largest_late_ns'] == 5 * MS
    assert deadlines.read_loop_report(tmp_path / 'missing.json') is None


def test_stream_gaps_include_the_window_edges():
    period = 5 * MS
    start, end = 1000 * MS, 1000 * MS + 200 * period
    grid = start + np.arange(200, dtype=np.int64) * period
    lost = (grid < start + 50 * period) | (grid >= start + 60 * period)  # 10 periods lost
    late_start = grid[grid >= start + 20 * period]                      # first 20 missing
    early_end = grid[grid < start + 190 * period]                       # last 10 missing
    series = {'/a': Series(grid, np.zeros(200)), '/b': Series(grid[lost], np.zeros(190)),
              '/c': Series(late_start, np.zeros(180)), '/d': Series(early_end, np.zeros(190))}
    gaps = deadlines.stream_gaps(series, {t: period for t in series} | {'/none': period},
                                 start, end)
    assert gaps['/a']['periods'] == 1.0
    assert gaps['/b']['periods'] == 11.0 and gaps['/b']['at_s'] == pytest.approx(0.245)
    assert gaps['/c']['periods'] == 20.0 and gaps['/c']['at_s'] == 0.0
    assert gaps['/d']['periods'] == 10.0
    assert gaps['/none']['count'] == 0 and gaps['/none']['periods'] == 199.0


def test_verdict_names_what_was_late():
    start = 10 * 1_000_000_000
    gaps = {topics.DEPTH: {'gap_s': 0.336, 'at_s': 0.0, 'periods': 168, 'count': 1},
            topics.THRUST: {'gap_s': 0.02, 'at_s': 3.0, 'periods': 4, 'count': 1}}
    loops = {'plant': {'largest_late_ns': 120 * MS, 'largest_late_at_ns': start + 3_100 * MS,
                       'skips': [(start, 336 * MS)]},
             'controller': {'largest_late_ns': 12 * MS, 'largest_late_at_ns': start, 'skips': []},
             'trajectory': None}
    assert deadlines.verdict(gaps, loops, start) == [
        f'{topics.DEPTH} lost 0.336 s at t = 0.00 s', 'plant loop 0.120 s late at t = 3.10 s',
        'plant skipped 0.336 s at t = 0.00 s']
    assert deadlines.verdict({topics.THRUST: gaps[topics.THRUST]}, {}, start) == []


def test_table_marks_every_cell_of_a_degraded_case():
    result = {'cases': {'none': {'u_mse': 13.4, 'z_err_mse': 0.0109},
                        'perceptron': {'u_mse': 20.6, 'z_err_mse': 0.0078}},
              'paper': {}, 'source': 'sil',
              'case_status': {'none': 'ok',
                              'perceptron': f'degraded: {topics.DEPTH} lost 0.336 s'}}
    md = markdown(result)
    rows = [line for line in md.splitlines() if line.startswith('| Control') or
            line.startswith('| Position')]
    assert all(r.count('†') == 1 and '20.6 †' in r or '0.0078 †' in r for r in rows)
    assert f"† Rosenblatt's perceptron: degraded: {topics.DEPTH} lost 0.336 s" in md


def test_sil_states_each_cases_largest_gap_and_latest_tick():
    from rov_depth_control.sil.checks import deadline_summary
    run_doc = {'cases': {'none': {'status': 'ok', 'deadlines': {
        'streams': {topics.DEPTH: {'gap_s': 0.002, 'at_s': 0.0, 'periods': 1.0},
                    topics.THRUST: {'gap_s': 0.0123, 'at_s': 3.25, 'periods': 2.46}},
        'loops': {'plant': {'largest_late_ns': 4_100_000}, 'controller': None}}},
        'rbf_gd': {'status': 'degraded: x', 'deadlines': {
            'streams': {topics.DEPTH: {'gap_s': 0.336, 'at_s': 0.0, 'periods': 168.0}},
            'loops': {}}}}}
    assert deadline_summary(run_doc) == [
        f'sil none: largest gap {topics.THRUST} 12.3 ms (2.5 periods) at t = 3.25 s, latest tick '
        'plant 4.1 ms late',
        f'sil rbf_gd: largest gap {topics.DEPTH} 336.0 ms (168.0 periods) at t = 0.00 s '
        '- degraded: x']
    # The window's records when present, and a window with no tick late by a period.
    run_doc['cases']['none']['deadlines']['loops_in_window'] = {
        'plant': {'largest_late_ns': 0}, 'controller': None}
    assert deadline_summary(run_doc)[0].endswith('no tick later than one period')


def test_the_window_judges_only_its_own_ticks(tmp_path):
    # A start-up tick 66 ms late (before t = 0) does not count against the experiment;
    # one 60 ms late inside it does, and so does a skip inside it.
    rec = deadlines.LoopRecord(5 * MS, steal=lambda: 0)  # a VM never stopped
    rec.tick(-850 * MS, -850 * MS + 66 * MS)
    for k in range(100):
        rec.tick(k * 5 * MS, k * 5 * MS + (60 * MS if k == 40 else 1 * MS))
    rec.skip(-900 * MS, 200 * MS)
    rec.skip(300 * MS, 120 * MS)
    rec.write(tmp_path / 'c.json', 'controller')
    doc = deadlines.read_loop_report(tmp_path / 'c.json')
    assert doc['late'] == [[-850 * MS, 66 * MS, 0, 0, 0, 0, 0], [200 * MS, 60 * MS, 0, 0, 0, 0, 0]]
    win = deadlines.in_window(doc, 0, 500 * MS)
    assert win == {'largest_late_ns': 60 * MS, 'largest_late_at_ns': 200 * MS,
                   'largest_late_cpu_wait_ns': 0, 'largest_late_steal_ns': 0,
                   'largest_blocked_ns': 60 * MS, 'largest_blocked_at_ns': 200 * MS,
                   'largest_steal_ns': 0,
                   'late_ticks': 1, 'skips': [[300 * MS, 120 * MS]]}
    assert deadlines.verdict({}, {'controller': win}, 0) == [
        'controller loop 0.060 s late at t = 0.20 s', 'controller skipped 0.120 s at t = 0.30 s']
    quiet = deadlines.in_window(doc, 210 * MS, 300 * MS)
    assert quiet['largest_late_ns'] == 0 and deadlines.verdict({}, {'c': quiet}, 0) == []


def test_loop_record_keeps_the_largest_late_ticks_when_full():
    rec = deadlines.LoopRecord(2 * MS)
    rec.MAX_LATE = 3
    for k, late in enumerate([3, 9, 4, 8, 5]):
        rec.tick(k * 10 * MS, k * 10 * MS + late * MS)
    assert sorted(e[0] for e in rec.late) == [5 * MS, 8 * MS, 9 * MS]
    assert rec.late_ticks == 5 and rec.largest_late_ns == 9 * MS


def test_a_late_tick_is_split_into_waiting_for_a_cpu_and_blocked():
    # Lateness = own work + run-queue wait + blocked; the window's record keeps the
    # largest lateness, its CPU wait, and (separately) the largest blocked part.
    rec = deadlines.LoopRecord(2 * MS, steal=lambda: 0)  # a VM never stopped
    rec.tick(0, 108 * MS, cpu_wait_ns=106 * MS, on_cpu_ns=1 * MS)   # starved
    rec.tick(200 * MS, 230 * MS, cpu_wait_ns=1 * MS, on_cpu_ns=1 * MS)  # blocked 28 ms
    # its input came 80 ms late: waiting for the publisher, not blocked itself
    rec.tick(400 * MS, 490 * MS, cpu_wait_ns=1 * MS, on_cpu_ns=1 * MS, input_late_ns=80 * MS)
    win = deadlines.in_window(json.loads(json.dumps(
        {'late': sorted((t, n, *r) for n, t, *r in rec.late)})), 0, 1000 * MS)
    assert (win['largest_late_ns'], win['largest_late_cpu_wait_ns']) == (108 * MS, 106 * MS)
    assert (win['largest_blocked_ns'], win['largest_blocked_at_ns']) == (28 * MS, 200 * MS)
    assert deadlines.verdict({}, {'plant': win}, 0, budget_s=0.05) == [
        'plant loop 0.108 s late at t = 0.00 s (0.106 s of it waiting for a CPU)']
    assert '(106.00 ms of it waiting for a CPU, ' in rec.summary()


def test_a_tick_due_while_the_one_before_was_late_is_judged_after_it():
    # A stall of 230 ms spent waiting for a CPU: the tick due in it runs late by
    # 230 ms, the next, due 5 ms later, runs right after it, 226 ms late. Its thread
    # times (since the tick before) cover only its own 1 ms: the 225 ms before were
    # the first tick's, explained there, not time blocked.
    rec = deadlines.LoopRecord(5 * MS, steal=lambda: 0)  # a VM never stopped
    rec.tick(0, 1 * MS)
    rec.tick(5 * MS, 235 * MS, cpu_wait_ns=229 * MS, on_cpu_ns=1 * MS)
    rec.tick(10 * MS, 236 * MS, cpu_wait_ns=0, on_cpu_ns=1 * MS, input_late_ns=200 * MS)
    # A stall of its own after the catch-up still counts: 40 ms blocked.
    rec.tick(15 * MS, 277 * MS, cpu_wait_ns=0, on_cpu_ns=1 * MS)
    win = deadlines.in_window(json.loads(json.dumps(
        {'late': sorted((t, n, *r) for n, t, *r in rec.late)})), 0, 1000 * MS)
    assert [e[-1] for e in sorted(rec.late, key=lambda e: e[1])] == [0, 225 * MS, 221 * MS]
    assert (win['largest_late_ns'], win['largest_late_at_ns']) == (262 * MS, 15 * MS)
    assert (win['largest_blocked_ns'], win['largest_blocked_at_ns']) == (40 * MS, 15 * MS)


def test_thread_times_tell_running_from_sleeping():
    # The counters are the kernel's: a busy 50 ms adds at least most of it to the CPU
    # time (the rest may be run-queue wait, on a loaded machine); a 50 ms sleep adds
    # neither (a wake-up's wait for a CPU aside: far below the sleep).
    times = deadlines.ThreadTimes()
    if times.read() == (0, 0):
        pytest.skip(f'{deadlines.ThreadTimes.OWN} is not available here')
    cpu0, wait0 = times.read()
    end = time.perf_counter() + 0.05
    while time.perf_counter() < end:
        pass
    cpu1, wait1 = times.read()
    assert (cpu1 - cpu0) + (wait1 - wait0) >= 45 * MS
    time.sleep(0.05)
    cpu2, wait2 = times.read()
    assert (cpu2 - cpu1) + (wait2 - wait1) < 25 * MS
    times.close()


def test_thread_times_count_the_run_queue_wait_of_the_other_threads():
    # Three threads pinned to one core each compress a large buffer in one call (zlib
    # releases the GIL): two of them wait while one runs, so their run-queue waits add
    # up to at least 0 + W + 2 W = 3 W (W: the CPU time of one). Asserted: W. Read
    # while they still live; once they end, the sum keeps what was last read of them.
    import os
    import threading
    import zlib
    times = deadlines.ThreadTimes()
    if times.read() == (0, 0):
        pytest.skip(f'{deadlines.ThreadTimes.OWN} is not available here')
    core = min(os.sched_getaffinity(0))
    buf = bytes(16 << 20)
    started, done = threading.Barrier(4), threading.Barrier(4)
    cpu = []

    def work():
        os.sched_setaffinity(0, {core})  # this thread only
        started.wait()
        t0 = time.thread_time()
        zlib.compress(buf, 6)
        cpu.append(time.thread_time() - t0)
        done.wait()
    threads = [threading.Thread(target=work) for _ in range(3)]
    for t in threads:
        t.start()
    times.refresh()
    _, wait0 = times.read()
    started.wait()
    while len(cpu) < 3:
        time.sleep(0.01)
    _, wait1 = times.read()
    done.wait()
    for t in threads:
        t.join()
    times.refresh()
    _, wait2 = times.read()
    assert wait1 - wait0 >= min(cpu) * deadlines.NS, (wait1 - wait0, cpu)
    assert wait2 >= wait1
    times.close()
