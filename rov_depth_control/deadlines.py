"""
Deadline accounting of the real-time graph (ROS-free).

Two kinds of evidence say whether a real-time case kept its deadlines:

- each real-time loop's own record (:class:`LoopRecord`): how late its ticks
  ran and what time it skipped; the nodes write it at exit (``loop_report``);
- the bag: the largest gap between consecutive header stamps of each analysed
  stream inside the Table 1 window (:func:`stream_gaps`). Stamps lie on each
  publisher's grid, so a gap is time in which that loop published nothing:
  the plant skipped time, or the controller or trajectory missed ticks.

A case whose loops or streams exceed :data:`BUDGET_S` is *degraded*
(:func:`verdict`), never "ok". The budget is half the controller's 0.1 s
state timeout, so a gap within it never changes the controller's mode; and
holding one command for g seconds instead of updating it moves the depth by
at most |u̇| g³ / (6 m) ≈ 60 N/s · (0.05 s)³ / 300 kg ≈ 2.5e-5 m (|u̇| ≈ 60 N/s:
the fastest change of the default scenario's thrust, noise aside), far below
its RMS tracking error (0.088 m). It is 10 control periods (25 plant
periods); a quiet run's largest gaps are 2-3 control periods.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, InitVar
import heapq
import json
import os
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Tuple

import numpy as np

NS = 1_000_000_000
BUDGET_S = 0.05


class ThreadTimes:
    """
    CPU time of the loop's thread and run-queue wait of its process [ns].

    Read from the Linux schedstat of each thread.

    A tick's lateness is time the loop's thread spent running (its own work),
    waiting for a CPU (the machine is busy), waiting for another thread of its
    process that was itself waiting for a CPU (the middleware's receive and
    event threads: the wake-up of a message-driven loop, a writer's lock held
    by a preempted thread), stolen by the hypervisor (:class:`StealTime`), or
    blocked for any other reason (a lock held across a slow call, a stopped
    process). The run-queue
    wait summed over the process's threads tells the CPU's share from the
    rest; summed over threads that may have waited at the same time, it can
    exceed the lateness, so what is left, *blocked*, is a lower bound. Created
    on the loop's thread. Where /proc/thread-self/schedstat is missing, both
    read 0 and every late tick counts as blocked (the conservative reading).
    """

    OWN = '/proc/thread-self/schedstat'
    TASKS = '/proc/self/task'

    def __init__(self):
        self._fds: Dict[str, int] = {}
        try:
            self._own: Optional[int] = os.open(self.OWN, os.O_RDONLY)
        except OSError:
            self._own = None
        self._gone = 0  # run-queue wait of threads that ended (kept in the sum)
        self._last: Dict[str, int] = {}
        self.refresh()

    def refresh(self) -> None:
        """
        Follow the threads the process started or ended since.

        Takes ~20 us; call it at housekeeping, not every tick.
        """
        if self._own is None:
            return
        try:
            tids = set(os.listdir(self.TASKS))
        except OSError:
            return
        for tid in set(self._fds) - tids:
            os.close(self._fds.pop(tid))
            self._gone += self._last.pop(tid, 0)
        for tid in tids - set(self._fds):
            try:
                self._fds[tid] = os.open(f'{self.TASKS}/{tid}/schedstat', os.O_RDONLY)
            except OSError:
                continue

    def read(self) -> Tuple[int, int]:
        """
        Return (CPU time of this thread, run-queue wait of all the process's threads) [ns].

        Both are cumulative.
        """
        if self._own is None:
            return 0, 0
        cpu = int(os.pread(self._own, 128, 0).split()[0])
        wait = self._gone
        for tid, fd in self._fds.items():
            try:
                w = int(os.pread(fd, 128, 0).split()[1])
            except (OSError, IndexError, ValueError):  # ended since the last refresh
                w = self._last.get(tid, 0)
            self._last[tid] = w
            wait += w
        return cpu, wait

    def close(self) -> None:
        for fd in [self._own, *self._fds.values()]:
            if fd is not None:
                os.close(fd)
        self._own, self._fds = None, {}


class StealTime:
    """
    Time the hypervisor ran something else on this VM's CPUs: /proc/stat's steal [ns].

    The ``cpu`` line's 8th value is the steal of all CPUs in USER_HZ jiffies
    (``os.sysconf('SC_CLK_TCK')``, 10 ms at 100 Hz); divided by the number of
    CPUs (its ``cpuN`` lines) it is the steal of each CPU on average, so a
    freeze of the whole VM reads as its length. A read takes ~10 us; the
    resolution is one jiffy per CPU count.
    """

    PATH = '/proc/stat'

    def __init__(self, path: str = PATH):
        self._fd = os.open(path, os.O_RDONLY)  # OSError: no such counter here
        lines = os.pread(self._fd, 1 << 20, 0).split(b'\n')
        n_cpus = sum(1 for line in lines if line[:3] == b'cpu' and line[3:4].isdigit())
        # The CPUs counted once (the file is read whole at each read: keep the parse short).
        self._ns_per_jiffy = NS / os.sysconf('SC_CLK_TCK') / max(1, n_cpus)

    def __call__(self) -> Optional[int]:
        """Return the cumulative steal per CPU [ns], or None if the file reads no steal."""
        try:
            first = os.pread(self._fd, 256, 0).split(b'\n', 1)[0].split()
            return int(int(first[8]) * self._ns_per_jiffy) if first[0] == b'cpu' else None
        except (OSError, IndexError, ValueError):  # a kernel before 2.6.11 has no steal
            return None


def steal_reader() -> Optional[Callable[[], Optional[int]]]:
    """Return a :class:`StealTime` of this machine, or None where /proc/stat is missing."""
    try:
        return StealTime()
    except OSError:
        return None


@dataclass
class LoopRecord:
    """
    Lateness of one fixed-rate loop: every tick's delay after its scheduled time.

    Times are on the loop's clock (the system clock in real time) in ns.
    ``steal``: a function returning the VM's cumulative steal [ns] or None
    (default None: this machine's :class:`StealTime`); it is read only at a late
    tick and every STEAL_REFRESH_NS of the loop's clock, never every tick.
    """

    period_ns: int
    ticks: int = 0
    late_ticks: int = 0          # ticks that ran more than one period late
    missed_periods: int = 0      # whole periods not run (a tick that late is not repeated)
    largest_late_ns: int = 0
    largest_late_at_ns: int = 0  # scheduled time of that tick
    largest_late_cpu_wait_ns: int = 0  # of which waiting for a CPU
    largest_late_steal_ns: int = 0     # of which the hypervisor's steal
    skipped_ns: int = 0          # time the node gave up on (the plant's lost time)
    skips: List[Tuple[int, int]] = field(default_factory=list)  # (at, length) [ns]
    # (scheduled, lateness, cpu_wait, on_cpu, input_late, steal, covered) [ns] of the
    # ticks later than one period, the largest MAX_LATE of them: an experiment's window
    # judges only its own ticks (a node's start-up, while the other processes start,
    # is not part of it). cpu_wait and on_cpu: the thread's run-queue wait and CPU
    # time since the previous tick (:class:`ThreadTimes`); input_late: how long after
    # the scheduled time the input that completed the step arrived (a message-driven
    # loop waits for its publisher; a periodic one has 0); steal: the VM's steal
    # since the last read (:class:`StealTime`), at most the lateness; covered: the
    # part of the lateness before the previous tick ran (a tick due while the one
    # before it was still late), which that tick's own times account for.
    late: List[Tuple[int, ...]] = field(default_factory=list)
    steal: InitVar[Optional[Callable[[], Optional[int]]]] = None

    MAX_LATE = 2000
    # A late tick is charged the steal since the last read: read this often on time,
    # so that what came before a tick's scheduled time is at most this window's.
    STEAL_REFRESH_NS = 100_000_000

    def __post_init__(self, steal) -> None:
        self._ran_ns: Optional[int] = None  # when the previous tick ran
        self._steal = steal_reader() if steal is None else steal
        self._steal_at: Optional[int] = None  # loop clock [ns] of the last read
        self._steal_last: Optional[int] = self._steal() if self._steal else None

    def _charge_steal(self, now_ns: int, late_ns: int) -> int:
        """Read the steal counter (a late or a due tick); return a late tick's share [ns]."""
        if self._steal is None:
            return 0
        value, last = self._steal(), self._steal_last
        self._steal_at, self._steal_last = now_ns, value
        if late_ns <= self.period_ns or value is None or last is None:
            return 0
        return min(max(0, value - last), late_ns)

    def tick(self, scheduled_ns: int, now_ns: int, cpu_wait_ns: int = 0,
             on_cpu_ns: int = 0, input_late_ns: int = 0) -> None:
        """
        Record a tick scheduled at ``scheduled_ns`` that runs at ``now_ns``.

        Since the previous tick its thread waited ``cpu_wait_ns`` for a CPU and ran
        ``on_cpu_ns``; its input arrived ``input_late_ns`` after ``scheduled_ns``.
        """
        late = now_ns - scheduled_ns
        covered = 0 if self._ran_ns is None else min(late, max(0, self._ran_ns - scheduled_ns))
        self._ran_ns = now_ns
        self.ticks += 1
        steal = 0
        # The counter costs ~15 us a read: a late tick, or the low-rate refresh only.
        if (late > self.period_ns or self._steal_at is None
                or now_ns - self._steal_at >= self.STEAL_REFRESH_NS):
            steal = self._charge_steal(now_ns, late)
        if late > self.period_ns:
            self.late_ticks += 1
            self.missed_periods += late // self.period_ns
            entry = (late, scheduled_ns, int(cpu_wait_ns), int(on_cpu_ns), int(input_late_ns),
                     steal, covered)
            if len(self.late) < self.MAX_LATE:
                heapq.heappush(self.late, entry)
            elif late > self.late[0][0]:
                heapq.heapreplace(self.late, entry)
        if late > self.largest_late_ns:
            self.largest_late_ns, self.largest_late_at_ns = late, scheduled_ns
            self.largest_late_cpu_wait_ns = min(late, int(cpu_wait_ns))
            self.largest_late_steal_ns = steal

    def skip(self, at_ns: int, length_ns: int) -> None:
        """Record that the node skipped ``length_ns`` of its schedule at ``at_ns``."""
        self.skipped_ns += length_ns
        if len(self.skips) < 100:
            self.skips.append((int(at_ns), int(length_ns)))

    def summary(self) -> str:
        return (f'{self.ticks} ticks of {self.period_ns / 1e6:g} ms: {self.late_ticks} later '
                f'than one period, largest lateness {self.largest_late_ns / 1e6:.2f} ms '
                f'({self.largest_late_cpu_wait_ns / 1e6:.2f} ms of it waiting for a CPU, '
                f"{self.largest_late_steal_ns / 1e6:.2f} ms the hypervisor's steal), "
                f'{self.skipped_ns / NS:.3f} s skipped')

    def write(self, path: Path, node: str) -> None:
        """JSON next to the node's log; written whole, then renamed (never half a file)."""
        path = Path(path)
        doc = dict(asdict(self), node=node)
        doc['late'] = sorted((t, n, *rest) for n, t, *rest in self.late)
        tmp = path.with_name(path.name + '.tmp')
        try:
            tmp.write_text(json.dumps(doc) + '\n')
            tmp.replace(path)
        except BaseException:
            tmp.unlink(missing_ok=True)  # a full disk leaves no empty .tmp behind
            raise


def blocked_ns(late_ns: int, cpu_wait_ns: int, on_cpu_ns: int, input_late_ns: int = 0,
               steal_ns: int = 0, covered_ns: int = 0) -> int:
    """
    Return the part of a tick's lateness its thread was blocked.

    That is the part its thread was neither running, nor waiting for a CPU, nor waiting for a late
    input, nor stopped with the VM by the hypervisor (at least: its own work before the tick is
    in ``on_cpu_ns`` too). The times are those since the previous tick ran: the part of the
    lateness before it (``covered_ns``, the previous tick's own lateness) is judged with that
    tick, not counted again here.
    """
    own_late = late_ns - covered_ns
    own_input_late = max(0, input_late_ns - covered_ns)
    return max(0, own_late - cpu_wait_ns - on_cpu_ns - own_input_late - steal_ns)


def in_window(rec: Mapping[str, Any], start_ns: int, end_ns: int) -> Dict[str, Any]:
    """
    Return a written loop record restricted to the ticks scheduled in [start, end).

    Returns ``{'largest_late_ns', 'largest_late_at_ns', 'largest_late_cpu_wait_ns',
    'largest_late_steal_ns', 'largest_blocked_ns', 'largest_blocked_at_ns',
    'largest_steal_ns', 'late_ticks', 'skips'}``; the lateness of a window without a
    tick later than one period is reported as 0 (below one period: on time).
    """
    # (scheduled, lateness[, cpu_wait, on_cpu, input_late[, steal[, covered]]]): a record
    # without the thread's times counts its lateness as blocked.
    late = [tuple((list(e) + [0, 0, 0, 0, 0])[:7]) for e in rec.get('late', [])
            if start_ns <= e[0] < end_ns]
    worst = max(late, key=lambda x: x[1], default=(0, 0, 0, 0, 0, 0, 0))
    blocked = max(((t, blocked_ns(n, *rest)) for t, n, *rest in late), key=lambda x: x[1],
                  default=(0, 0))
    return {'largest_late_ns': worst[1], 'largest_late_at_ns': worst[0],
            'largest_late_cpu_wait_ns': min(worst[2], worst[1]),
            'largest_late_steal_ns': worst[5],
            'largest_blocked_ns': blocked[1], 'largest_blocked_at_ns': blocked[0],
            'largest_steal_ns': max((e[5] for e in late), default=0),
            'late_ticks': len(late),
            'skips': [[t, n] for t, n in rec.get('skips', []) if start_ns <= t < end_ns]}


def read_loop_report(path: Path) -> Optional[Dict[str, Any]]:
    """Return a node's :class:`LoopRecord` as written, or None if it wrote none."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


def largest_gap(stamp_ns: np.ndarray) -> Tuple[int, int]:
    """(length, start) [ns] of the largest gap between consecutive sorted stamps."""
    s = np.sort(np.asarray(stamp_ns, dtype=np.int64))
    if s.size < 2:
        return 0, int(s[0]) if s.size else 0
    d = np.diff(s)
    i = int(np.argmax(d))
    return int(d[i]), int(s[i])


def stream_gaps(series: Mapping[str, Any], periods_ns: Mapping[str, int], start_ns: int,
                end_ns: int) -> Dict[str, Dict[str, float]]:
    """
    Largest stamp gap of each stream inside [start, end), edges included.

    A stream that stops early or starts late has a gap at that edge: the
    window's start and end count as stamps. Returns, per topic,
    ``{'gap_s', 'at_s' (from start), 'periods', 'count'}``.
    """
    out = {}
    for topic, period in periods_ns.items():
        s = series.get(topic)
        st = np.asarray(s.stamp_ns if s is not None else [], dtype=np.int64)
        st = st[(st >= start_ns) & (st < end_ns)]
        # The last sample of a grid is one period before the window's end.
        edges = np.concatenate([[start_ns], st, [end_ns - period]])
        gap, at = largest_gap(edges)
        out[topic] = {'gap_s': gap / NS, 'at_s': (at - start_ns) / NS,
                      'periods': gap / period, 'count': int(st.size)}
    return out


def verdict(gaps: Mapping[str, Mapping[str, float]],
            loops: Mapping[str, Optional[Mapping[str, Any]]], start_ns: int,
            budget_s: float = BUDGET_S) -> List[str]:
    """
    Return what was late beyond the budget, one phrase each; empty: within budget.

    ``loops`` are records of the window (:func:`in_window`).
    e.g. "/rov/depth lost 0.336 s at t = 0.00 s", "plant loop 0.120 s late at t = 3.10 s".
    """
    out = []
    for topic, g in gaps.items():
        if g['gap_s'] > budget_s:
            out.append(f"{topic} lost {g['gap_s']:.3f} s at t = {g['at_s']:.2f} s")
    for node, rec in loops.items():
        if rec is None:
            continue
        late = rec['largest_late_ns'] / NS
        if late > budget_s:
            wait = rec.get('largest_late_cpu_wait_ns', 0) / NS
            steal = rec.get('largest_late_steal_ns', 0) / NS
            parts = [text for value, text in (
                (wait, f'{wait:.3f} s of it waiting for a CPU'),
                (steal, f"{steal:.3f} s the hypervisor's steal")) if value >= 0.001]
            out.append(f'{node} loop {late:.3f} s late at t = '
                       f"{(rec['largest_late_at_ns'] - start_ns) / NS:.2f} s"
                       + (f" ({', '.join(parts)})" if parts else ''))
        for at, length in rec.get('skips', []):
            out.append(f'{node} skipped {length / NS:.3f} s at t = {(at - start_ns) / NS:.2f} s')
    return out
