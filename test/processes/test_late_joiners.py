"""
Late joiners do not stall the real-time graph (separate processes, real time).

During a real-time ``rov-depth sil`` case, processes join its domain one after
another and leave again: default-QoS subscribers of the graph's topics, a
second recorder, a parameter client, a subscriber that comes and goes. Each
uses Fast DDS as a user's shell would (shared memory included). A stall (a
publish blocked while a joiner's shared-memory port is opened) holds every
loop for 0.18-0.34 s and makes the plant skip time; so, inside the experiment,
no loop's tick may be late by as much time *blocked* (its thread neither
running nor waiting for a CPU: the nodes' records tell these apart) as the
controller's 0.1 s state timeout (beyond it the controller would change its
mode), and no stream may have a gap that long which its publisher's lateness
does not explain. The deadline budget of ``rov-depth sil`` (50 ms) counts all
lateness, whatever its cause; whether the case met it is printed, not
asserted: on 2 cores with one busy, waiting for a CPU alone can delay a loop
by 0.1 s. And, by construction, the graph's
processes never map a Fast DDS shared-memory segment: the stall's mechanism
cannot occur.
"""

import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest

from rov_depth_control import deadlines, topics
from rov_depth_control.sil.dds import PROFILE_ENV
from rov_depth_control.sil.graph import PUBLISHES
from rov_depth_control.sil.processes import find_run_processes

VENV_BIN = Path(sys.executable).parent
JOINER = Path(__file__).parent / 'late_joiner.py'
STALL_S = 0.1      # the controller's state timeout (see the module's docstring)
EXIT_DEGRADED = 3  # rov-depth sil: a case beyond the 50 ms deadline budget
# Each joiner stays 4 s: longer than Fast DDS's 3 s announcement period, so it has
# been discovered by every participant of the graph, and has received messages,
# whatever its participant id (a joiner's initial announcements reach only the
# first few ids). The case outlasts the five joins: 20 s of stays, and each join's
# start and leave, which grow with the load (measured: 23.5 s in all at load 4, 28.2 s
# with two busy loops beside the case, 33.6 s with three, load 14).
STAY = 4.0
DURATION = 40.0
# The loops whose lateness can leave a node's stream without messages: the
# estimator gives no d_hat for a tick whose plant sample or reference is older
# than the state timeout, so a late plant or trajectory gaps /rov/disturbance_estimate.
DEPENDS_ON = {'plant': ('plant',), 'controller': ('controller',),
              'trajectory': ('trajectory',),
              'estimator': ('estimator', 'plant', 'trajectory', 'controller')}


# Joiners start before the experiment (Joiner) and run at the lowest priority, so that
# their joins take as little CPU from the graph as the scheduler allows. Where Linux
# groups tasks by session (autogroup), nice acts only within the test's session and the
# joiners still compete with each node's own session: a join can delay a loop by tens
# of ms (waiting for a CPU), which is why the 50 ms budget is printed here and the
# blocked time is what is asserted.
NICE = ['nice', '-n', '19']


def _shared_memory_maps(pids):
    """{pid: number of Fast DDS shared-memory segments mapped} of the live ones."""
    out = {}
    for pid in pids:
        try:
            maps = Path(f'/proc/{pid}/maps').read_text()
        except OSError:
            continue
        out[pid] = sum('/dev/shm/fastrtps' in line for line in maps.splitlines())
    return out


def _joiner_env() -> dict:
    """Return the environment of a user's shell: Fast DDS's defaults (shared memory included)."""
    env = {k: v for k, v in os.environ.items() if k not in PROFILE_ENV}
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    return env


class RealTimeCase:
    """
    Run ``rov-depth sil --estimators none`` in the background.

    Entered once its experiment runs (the progress line of t = 0); ``finish()``
    waits for it and returns (exit code, all its output). Left early, it stops
    the run with SIGINT.
    """

    def __init__(self, out: Path, duration: float):
        self.out, self.duration = out, duration
        self.lines = []
        self.domain = None

    def __enter__(self):
        self.proc = subprocess.Popen(
            [str(VENV_BIN / 'rov-depth'), 'sil', '--estimators', 'none', '--duration',
             f'{self.duration:g}', '--out', str(self.out)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        for line in self.proc.stdout:
            self.lines.append(line)
            if 'starting on ROS_DOMAIN_ID' in line:
                self.domain = int(line.split()[-1])
            if f'/{self.duration:g} s' in line:  # progress at t = 0
                return self
        self.__exit__()
        raise AssertionError('the case never started: ' + ''.join(self.lines))

    def __exit__(self, *exc):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            self.proc.wait(timeout=60)

    def processes(self):
        return find_run_processes(str(self.out.absolute()))

    def finish(self):
        rest, _ = self.proc.communicate(timeout=120)
        self.lines.append(rest)
        return self.proc.returncode, ''.join(self.lines)


class Joiner:
    """
    A late joiner (late_joiner.py) started ahead, at the lowest priority: :meth:`join` joins.

    Its interpreter's start-up and imports happen before the case's experiment:
    at nice 19 on a loaded machine they take seconds of wall time each (two
    busy loops beside the case: the five joins, started inside it, took 49.5 s
    of the 36 s case, their stays 20 s of it, and the recorder had not started
    when its stay ended), so the joins one after another outlasted the case; what
    is under test is the join, not the interpreter's start-up, nor its exit: a
    join is over once the joiner has left the domain and said what it received
    (the recorder: once it has its SIGINT).
    """

    def __init__(self, kind: str, *args: str):
        self.kind = kind
        self.proc = subprocess.Popen(
            [*NICE, sys.executable, str(JOINER), kind, str(STAY), *args],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            env=_joiner_env())
        self.output = []

    def _until(self, starts: str) -> str:
        """Read its output up to the line that begins with ``starts``; return that line."""
        for line in self.proc.stdout:
            self.output.append(line)
            if line.startswith(starts) or (self.kind == 'recorder' and starts in line):
                return line.strip()
        raise AssertionError(f'{self.kind} ended before {starts!r}: ' + ''.join(self.output))

    def ready(self) -> None:
        """Wait until it has started (imported what it needs)."""
        self._until('ready')

    def join(self, domain: int) -> str:
        """Join the domain, stay, leave; return what it received."""
        self.proc.stdin.write(f'{domain}\n')
        self.proc.stdin.flush()
        if self.kind != 'recorder':
            return self._until(f'{self.kind}:')  # printed once it has left
        self._until('recording ')  # its first log line: its stay begins
        time.sleep(STAY)
        # It leaves as it finalizes its bag: seconds of CPU at nice 19 under load, beside
        # the next join; finish() waits for it.
        self.proc.send_signal(signal.SIGINT)
        return 'recorder: stopped'

    def finish(self) -> str:
        """Wait for its exit, a success; return its output."""
        if self.proc.returncode is None:
            self.output.append(self.proc.communicate(timeout=60)[0])
        out = ''.join(self.output)
        assert self.proc.returncode == 0, out[-2000:]
        return out

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()


@pytest.mark.timeout(240)
def test_joiners_do_not_stall_the_real_time_graph(tmp_path):
    out = tmp_path / 'run'
    joiners = [Joiner(kind, *([str(tmp_path / 'second_bag')] if kind == 'recorder' else []))
               for kind in ('subscriber', 'recorder', 'params', 'blink', 'subscriber')]
    try:
        with RealTimeCase(out, DURATION) as case:
            for joiner in joiners:  # started with the case: their start-up is done by now
                joiner.ready()
            started = time.monotonic()
            joined, shm = [], {}
            for joiner in joiners:
                t0 = time.monotonic()
                what = joiner.join(case.domain)
                joined.append((joiner.kind, what, f'{time.monotonic() - t0:.1f} s'))
                shm.update(_shared_memory_maps(case.processes()))
                assert time.monotonic() - t0 < 20, joined
            # Every joiner came and went while the experiment ran (else it proves nothing).
            print(f'the joins took {time.monotonic() - started:.1f} s of the {DURATION:g} s case:',
                  joined)
            assert time.monotonic() - started < DURATION - 1.0, 'the joins outlasted the run'
            code, text = case.finish()
        for joiner in joiners:
            joiner.finish()  # each ended well (the recorder: its bag closed)
    finally:
        for joiner in joiners:
            joiner.stop()
    assert code in (0, EXIT_DEGRADED), text
    # The joiners were there: the subscribers received the graph's messages.
    assert all(int(what.split()[1]) > 0 for kind, what, _ in joined
               if kind in ('subscriber', 'blink', 'params')), joined
    assert shm and not any(shm.values()), shm

    record = json.loads((out / 'sil_run.json').read_text())['cases']['none']
    evidence = record['deadlines']
    loops = evidence['loops_in_window']
    # Reported for the record (pytest -s): the figures of this run.
    print('status:', record['status'])
    print({t: round(g['periods'], 2) for t, g in evidence['streams'].items()})
    print({n: {k: r[k] / 1e6 for k in ('largest_late_ns', 'largest_late_cpu_wait_ns',
                                       'largest_blocked_ns')} for n, r in loops.items()})
    # The stall's signature is a loop held off the CPU while runnable work waits: a
    # tick late by the time its thread was blocked (not running, not waiting for a
    # CPU). None reaches the state timeout. A loop that waited as long for a CPU (one
    # core busy, the other shared by the graph) is the machine's load, not a joiner's
    # stall: that is what the deadline budget, in the status, is for.
    for node, rec in loops.items():
        assert rec is not None, node
        assert rec['largest_blocked_ns'] < STALL_S * deadlines.NS, (node, rec)
    # A stream's largest gap is a loop it depends on being late (so not blocked, as
    # above): a gap longer than the lateness of every tick of those loops, by more
    # than the two periods either side, is time the middleware lost.
    for topic, gap in evidence['streams'].items():
        if gap['gap_s'] >= STALL_S:
            node = next(n for n, ts in PUBLISHES.items() if topic in ts)
            late = max(loops[n]['largest_late_ns'] for n in DEPENDS_ON[node]) / deadlines.NS
            period = gap['gap_s'] / gap['periods']
            assert late >= gap['gap_s'] - 2 * period, (topic, gap, node, loops)


@pytest.mark.timeout(120)
def test_a_stalled_plant_makes_the_case_degraded_exit_3(tmp_path):
    # SIGSTOP the plant for 0.3 s mid-run: it skips the lost time, the case is degraded,
    # named, marked in table1.md, and rov-depth sil exits 3 (not 0, not a failure's 1).
    out = tmp_path / 'run'
    with RealTimeCase(out, 5.0) as case:
        time.sleep(1.0)
        plant = [p for p in case.processes()
                 if b'/plant' in Path(f'/proc/{p}/cmdline').read_bytes()]
        assert len(plant) == 1, plant
        os.kill(plant[0], signal.SIGSTOP)
        time.sleep(0.3)
        os.kill(plant[0], signal.SIGCONT)
        code, text = case.finish()
    assert code == 3, text
    status = json.loads((out / 'sil_run.json').read_text())['cases']['none']['status']
    assert status.startswith('degraded: ') and 'plant skipped 0.' in status, status
    # A stopped thread is neither running nor waiting for a CPU: its lateness reads as
    # blocked, the stall's signature the joiner test looks for (it would catch it).
    # Blocked is a lower bound: what the machine took from that tick (its wait for a
    # CPU after SIGCONT, the VM's steal meanwhile: measured, up to ~40% of the stop on
    # a busy host) is not counted, so the bound is 0.3 s less that, less 50 ms.
    plant_rec = json.loads((out / 'sil_run.json').read_text())['cases']['none'][
        'deadlines']['loops_in_window']['plant']
    machine_ns = plant_rec['largest_late_cpu_wait_ns'] + plant_rec['largest_late_steal_ns']
    assert plant_rec['largest_blocked_ns'] >= 0.25 * deadlines.NS - machine_ns, plant_rec
    assert f'{topics.DEPTH} lost 0.' in status, status
    md = (out / 'table1.md').read_text()
    assert '†' in md and f'† Conventional FL: {status}' in md
    assert 'rov-depth sil: degraded' in text
