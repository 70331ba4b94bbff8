"""Late ticks are charged the VM's steal time (/proc/stat), read only when a tick is late."""

import os

import pytest

from rov_depth_control import deadlines, topics

MS = 1_000_000
PERIOD = 2 * MS  # the plant's 500 Hz


class FakeSteal:
    """A steal counter [ns] the test advances; counts how often it is read."""

    def __init__(self):
        self.value, self.reads = 0, 0

    def __call__(self):
        self.reads += 1
        return self.value


def test_on_time_ticks_read_the_counter_only_at_the_low_rate():
    steal = FakeSteal()
    rec = deadlines.LoopRecord(PERIOD, steal=steal)
    n = 500  # one second of on-time ticks
    for k in range(n):
        rec.tick(k * PERIOD, k * PERIOD + PERIOD // 2)
    # One read when the record is made, then one at the first tick and one every
    # STEAL_REFRESH_NS of the loop's clock: 1 s / 0.1 s.
    assert steal.reads == 1 + n * PERIOD // rec.STEAL_REFRESH_NS
    assert rec.late == [] and rec.largest_late_steal_ns == 0


def test_a_late_tick_is_charged_the_steal_fed_and_it_is_not_blocked(tmp_path):
    steal = FakeSteal()
    rec = deadlines.LoopRecord(PERIOD, steal=steal)
    for k in range(10):
        rec.tick(k * PERIOD, k * PERIOD)
    steal.value += 30 * MS  # the hypervisor stops the VM for 30 ms
    rec.tick(10 * PERIOD, 10 * PERIOD + 60 * MS, cpu_wait_ns=10 * MS, on_cpu_ns=1 * MS)
    assert rec.late == [(60 * MS, 10 * PERIOD, 10 * MS, 1 * MS, 0, 30 * MS, 0)]
    assert (rec.largest_late_ns, rec.largest_late_steal_ns) == (60 * MS, 30 * MS)
    assert "30.00 ms the hypervisor's steal" in rec.summary()
    rec.write(tmp_path / 'plant.loop.json', 'plant')
    doc = deadlines.read_loop_report(tmp_path / 'plant.loop.json')
    assert doc['largest_late_steal_ns'] == 30 * MS and 'steal' not in doc
    win = deadlines.in_window(doc, 0, 100 * MS)
    assert win['largest_late_steal_ns'] == win['largest_steal_ns'] == 30 * MS
    assert win['largest_blocked_ns'] == (60 - 10 - 1 - 30) * MS
    assert deadlines.verdict({}, {'plant': win}, 0) == [
        'plant loop 0.060 s late at t = 0.02 s (0.010 s of it waiting for a CPU, '
        "0.030 s the hypervisor's steal)"]


@pytest.mark.parametrize('before, during, late, charged', [
    # Steal read at an on-time tick belongs to no late tick.
    (25 * MS, 0, 60 * MS, 0),
    (25 * MS, 7 * MS, 60 * MS, 7 * MS),
    # More steal than lateness (other CPUs' time, or before the tick was due): at most
    # the lateness.
    (0, 90 * MS, 60 * MS, 60 * MS),
])
def test_only_the_steal_since_the_last_read_is_charged(before, during, late, charged):
    steal = FakeSteal()
    rec = deadlines.LoopRecord(PERIOD, steal=steal)
    rec.tick(0, 0)
    steal.value += before
    t = rec.STEAL_REFRESH_NS  # an on-time tick that refreshes the reading
    rec.tick(t, t)
    steal.value += during
    rec.tick(t + PERIOD, t + PERIOD + late)
    assert [e[5] for e in rec.late] == [charged]
    assert deadlines.blocked_ns(late, 0, 0, 0, charged) == late - charged


def test_no_counter_charges_nothing():
    rec = deadlines.LoopRecord(PERIOD, steal=lambda: None)
    rec.tick(0, 60 * MS)
    assert rec.late == [(60 * MS, 0, 0, 0, 0, 0, 0)] and rec.largest_late_ns == 60 * MS


def test_a_record_without_steal_reads_as_none():
    # A record written before steal was kept: 5 fields per late tick.
    win = deadlines.in_window({'late': [[0, 60 * MS, 0, 0, 0]]}, 0, MS)
    assert win['largest_late_steal_ns'] == 0 and win['largest_blocked_ns'] == 60 * MS


def _stat(tmp_path, cpu_line, n_cpus):
    path = tmp_path / 'stat'
    per_cpu = ''.join(f'cpu{i} 1 0 1 1 0 0 0 0 0 0\n' for i in range(n_cpus))
    path.write_text(f'{cpu_line}\n{per_cpu}intr 12345 0 1 2\nctxt 99\n')
    return deadlines.StealTime(str(path))


@pytest.mark.parametrize('n_cpus', [1, 2, 8])
def test_steal_time_is_the_cpu_lines_8th_value_per_cpu(tmp_path, n_cpus):
    steal_jiffies = 800
    reader = _stat(tmp_path, f'cpu  65043 0 9200 59158 276 0 513 {steal_jiffies} 0 0', n_cpus)
    hz = os.sysconf('SC_CLK_TCK')
    # 800 jiffies of USER_HZ over all CPUs, per CPU, in ns (exact to 1 ns of rounding).
    assert reader() == pytest.approx(steal_jiffies / hz / n_cpus * 1e9, abs=1)


def test_a_cpu_line_without_steal_reads_none(tmp_path):
    assert _stat(tmp_path, 'cpu  1 2 3 4', 2)() is None


@pytest.mark.skipif(not os.path.exists('/proc/stat'), reason='no /proc/stat here')
def test_this_machines_counter_counts_up():
    reader = deadlines.StealTime()
    first, second = reader(), reader()
    assert isinstance(first, int) and 0 <= first <= second
    assert isinstance(deadlines.steal_reader(), deadlines.StealTime)  # a record's default


def test_sil_summary_says_how_much_of_the_latest_tick_was_steal():
    from rov_depth_control.sil.checks import deadline_summary
    loops = {'plant': {'largest_late_ns': 6_900 * MS, 'largest_late_steal_ns': 6_850 * MS}}
    run_doc = {'cases': {'none': {'status': 'ok', 'deadlines': {
        'streams': {topics.DEPTH: {'gap_s': 0.002, 'at_s': 0.0, 'periods': 1.0}},
        'loops': loops}}}}
    assert deadline_summary(run_doc) == [
        f'sil none: largest gap {topics.DEPTH} 2.0 ms (1.0 periods) at t = 0.00 s, latest tick '
        "plant 6900.0 ms late (6850.0 ms of it the hypervisor's steal)"]
