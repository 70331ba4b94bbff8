"""
Compare's executors on a real Dask cluster: two worker processes on localhost.

The cluster's workers are spawned processes that get this process's sys.path,
so they import this test module to unpickle its task functions by reference,
as a real cluster imports the package's chunk function.
"""

import os
import socket
import time

import distributed
import pytest

from rov_depth_control.compare import executors
from rov_depth_control.compare.executors import describe, run_tasks, SchedulerError


def slow_pid(i):
    """Take long enough that both workers get tasks; return which process ran it."""
    if i < 0:
        raise ValueError(f'task {i} is negative')
    time.sleep(0.2)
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
def test_unreachable_scheduler(monkeypatch):
    with socket.socket() as s:  # a port that was free a moment ago: nobody listens on it
        s.bind(('127.0.0.1', 0))
        address = f'tcp://127.0.0.1:{s.getsockname()[1]}'
    monkeypatch.setattr(executors, 'CONNECT_TIMEOUT_S', 2.0)
    t0 = time.monotonic()
    with pytest.raises(SchedulerError) as err:
        run_tasks(slow_pid, range(3), scheduler=address)
    assert time.monotonic() - t0 < 10
    message = str(err.value)
    assert address in message and '\n' not in message
    with pytest.raises(SchedulerError, match='nonsense'):
        run_tasks(slow_pid, range(3), scheduler='nonsense')
