"""
The local path of compare's executors: a spawned process pool, or this process.

The task functions are module-level functions of this test module. A spawned
child unpickles them by reference, so it must import this module: pytest
(default 'prepend' import mode) puts test/unit on sys.path, and multiprocessing
hands the parent's sys.path to each spawned child, so the import works there
as it does here, and the test exercises the same pickling path as the engine's
chunk function.
"""

import os
from pathlib import Path
import time

import numpy as np
import pytest

from rov_depth_control.compare.executors import describe, run_tasks
from rov_depth_control.compare.tasks import ChunkResult, ChunkTask


def fake_chunk(task: ChunkTask) -> ChunkResult:
    """Stand in for the engine: numpy metrics per seed, and the pid that ran it."""
    if task.controller == 'broken':
        raise RuntimeError(f'chunk {task.seeds} failed')
    seeds = np.asarray(task.seeds, dtype=np.int64)
    return ChunkResult(task.scenario, task.controller, seeds, {'u_mse': seeds * 0.5}, None,
                       steps=os.getpid(), wall_s=0.0)


def tasks(n, controller='pid'):
    return [ChunkTask('paper', controller, (2 * i, 2 * i + 1)) for i in range(n)]


def key(result):
    return (result.controller, tuple(result.seeds), tuple(result.metrics['u_mse']))


def test_pool_returns_every_result_once():
    todo = tasks(12)
    results = list(run_tasks(fake_chunk, todo, workers=2))
    assert sorted(map(key, results)) == sorted(key(fake_chunk(t)) for t in todo)
    assert 1 <= len({r.steps for r in results}) <= 2  # this process and one worker


def meet_a_peer(task: ChunkTask) -> ChunkResult:
    """Stand in for a chunk that returns once another process runs one too."""
    marks = Path(task.scenario)
    (marks / str(os.getpid())).touch()
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        if any(p.name != str(os.getpid()) for p in marks.iterdir()):
            return fake_chunk(task._replace(scenario='paper'))
        time.sleep(0.01)
    raise TimeoutError('no other process ran a task')


def test_this_process_and_the_pool_run_tasks_at_the_same_time(tmp_path):
    # Each task returns only once a task runs in another process: two tasks on
    # workers=2 finish only if this process and the pool's worker run one each.
    todo = [ChunkTask(str(tmp_path), 'pid', (1,)), ChunkTask(str(tmp_path), 'pid', (2,))]
    results = list(run_tasks(meet_a_peer, todo, workers=2))
    assert {r.steps for r in results} == {os.getpid()} | {int(p.name) for p in tmp_path.iterdir()}
    assert len({r.steps for r in results}) == 2


def test_one_worker_runs_in_this_process():
    results = list(run_tasks(fake_chunk, tasks(3), workers=1))
    assert [r.steps for r in results] == [os.getpid()] * 3


@pytest.mark.parametrize('workers', [1, 2])
def test_task_exception_propagates(workers):
    todo = tasks(4) + [ChunkTask('paper', 'broken', (7, 8))] + tasks(4)
    with pytest.raises(RuntimeError, match=r'chunk \(7, 8\) failed'):
        list(run_tasks(fake_chunk, todo, workers=workers))


def test_progress_called_once_per_result():
    seen = []
    results = list(run_tasks(fake_chunk, tasks(5), workers=2, progress=seen.append))
    assert seen == results and len(seen) == 5


def test_no_tasks():
    assert list(run_tasks(fake_chunk, [], workers=2)) == []


def test_describe_local():
    assert describe(None, 3) == 'local: this process and 2 worker processes'
    assert describe(None, 2) == 'local: this process and 1 worker process'
    assert describe(None, 1) == 'local: in this process'
    assert describe(None, None).startswith('local: ')
