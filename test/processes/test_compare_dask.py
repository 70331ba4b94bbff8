"""
Compare's executors on a real Dask cluster: two worker processes on localhost.

To point ``rov-depth compare --scheduler`` at a real cluster, its workers need
this package installed; the test cluster's workers are this machine's.

The cluster's workers are spawned processes that get this process's sys.path,
so they import this test module to unpickle its task functions by reference,
as a real cluster imports the package's chunk function.
"""

import json
import os
from pathlib import Path
import socket
import subprocess
import sys
import time

import distributed
import numpy as np
import pytest

from rov_depth_control.compare import compiled, executors
from rov_depth_control.compare.executors import describe, run_tasks, SchedulerError
from rov_depth_control.compare.tasks import ChunkTask

ROV_DEPTH = Path(sys.executable).with_name('rov-depth')


def slow_pid(i):
    """Take long enough that both workers get tasks; return which process ran it."""
    if i < 0:
        raise ValueError(f'task {i} is negative')
    time.sleep(0.2)  # a task that lasts, not a wait for a condition
    return i, os.getpid()


@pytest.fixture(scope='module')
def cluster():
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  host='127.0.0.1', dashboard_address=':0') as c:
        yield c


@pytest.mark.timeout(120)
def test_results_as_serial_map_on_both_workers(cluster):
    seen = []
    results = list(run_tasks(slow_pid, range(8), scheduler=cluster.scheduler_address,
                             progress=seen.append))
    assert sorted(i for i, _ in results) == list(range(8))
    assert len(seen) == 8
    pids = {pid for _, pid in results}
    assert len(pids) == 2 and os.getpid() not in pids


@pytest.mark.timeout(120)
def test_task_exception_propagates(cluster):
    with pytest.raises(ValueError, match='task -1 is negative'):
        list(run_tasks(slow_pid, [0, -1, 2, 3], scheduler=cluster.scheduler_address))


@pytest.mark.timeout(120)
def test_describe(cluster):
    assert describe(cluster.scheduler_address) == (
        f'dask: {cluster.scheduler_address}: 2 workers, 2 threads')


@pytest.mark.timeout(120)
def test_unreachable_scheduler():
    with socket.socket() as s:  # a port that was free a moment ago: nobody listens on it
        s.bind(('127.0.0.1', 0))
        address = f'tcp://127.0.0.1:{s.getsockname()[1]}'
    # A refused connection fails at once (loopback answers in microseconds), not after
    # Dask's retries until CONNECT_TIMEOUT_S; an address Dask's Client refuses fails
    # before there is a Client (whose collection would wait twice that timeout).
    for bad, reason in ((address, 'refused'), ('nonsense', 'missing port'),
                        ('inproc://x', 'not supported')):
        t0 = time.monotonic()
        with pytest.raises(SchedulerError) as err:
            run_tasks(slow_pid, range(3), scheduler=bad)
        assert time.monotonic() - t0 < executors.CONNECT_TIMEOUT_S / 2, bad
        message = str(err.value)
        assert bad in message and reason in message and '\n' not in message, message


@pytest.mark.timeout(300)
def test_the_matrix_on_dask_is_the_local_matrix(cluster, tmp_path):
    # Chunks as tasks on the cluster's two workers: the same bytes as in this process.
    tasks = [ChunkTask(s, c, seeds, seeds[0] == 1, (('duration', 3.0),))
             for s in ('paper', 'waves') for c in ('rbf_pinv', 'pid') for seeds in ((1, 2), (3,))]
    remote = {(r.scenario, r.controller, tuple(r.seeds)): r for r in run_tasks(
        compiled.run_chunk, tasks, scheduler=cluster.scheduler_address)}
    assert len(remote) == len(tasks)
    for task in tasks:
        here = compiled.run_chunk(task)
        there = remote[(task.scenario, task.controller, task.seeds)]
        for m in here.metrics:
            assert np.array_equal(here.metrics[m], there.metrics[m], equal_nan=True), (task, m)
        assert (here.trace is None) == (there.trace is None)
    # And the command line, pointed at the cluster, reports what a local run reports.
    args = ['--scenarios', 'paper,waves', '--controllers', 'rbf_pinv,pid', '--seeds', '3',
            '--duration', '3', '--chunk', '2']
    docs = {}
    for name, extra in (('dask', ['--scheduler', cluster.scheduler_address]),
                        ('local', ['--workers', '2'])):
        r = subprocess.run([str(ROV_DEPTH), 'compare', '--out', str(tmp_path / name), *args,
                            *extra], capture_output=True, text=True, timeout=240)
        assert r.returncode == 0, r.stderr
        docs[name] = json.loads((tmp_path / name / 'compare.json').read_text())
    assert docs['dask']['stats'] == docs['local']['stats']
    assert docs['dask']['paired'] == docs['local']['paired']
    assert docs['dask']['meta']['executor'].startswith('dask: ')
