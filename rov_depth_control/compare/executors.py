"""
Where the chunks of ``rov-depth compare`` run: a local process pool, or a Dask cluster.

:func:`run_tasks` hides the difference: it yields ``fn(task)`` for every task
in the order they complete, so the caller merges results as they arrive and
shows progress. ``fn`` must be a module-level function (it is pickled by
reference: the workers import it, so on a Dask cluster they need this
package installed). Dask is imported only when a scheduler is given, so the
local path does not need it.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
from typing import Any, Callable, Iterable, Iterator, Optional

# Seconds to wait for a Dask scheduler before giving up (a tcp connect to a
# port nobody listens on is retried until then).
CONNECT_TIMEOUT_S = 10.0


class SchedulerError(ValueError):
    """A Dask scheduler that cannot be reached; the message is one line."""


def run_tasks(fn: Callable[[Any], Any], tasks: Iterable[Any], scheduler: Optional[str] = None,
              workers: Optional[int] = None,
              progress: Optional[Callable[[Any], None]] = None) -> Iterator[Any]:
    """
    Return an iterator of ``fn(task)`` over the tasks, in the order they complete.

    Parameters
    ----------
    fn
        Module-level (picklable) function of one task, e.g. the engine's chunk function.
    tasks
        The tasks (plain picklable data, e.g. :class:`~.tasks.ChunkTask`).
    scheduler
        None: a local pool of ``workers`` processes (default ``os.cpu_count()``;
        1: in this process, no pool). Otherwise a Dask scheduler address such as
        ``tcp://127.0.0.1:8786``.
    workers
        Local worker processes (ignored with a scheduler: the cluster has its own).
    progress
        Called with each result as it completes (e.g. ``lambda r: bar.update()``).

    Raises
    ------
    SchedulerError
        The scheduler cannot be reached: raised by this call, before any work.
    Exception
        The first task that fails, after the tasks not yet run are cancelled.

    """
    tasks = list(tasks)
    if scheduler is None:
        results = _local(fn, tasks, workers or os.cpu_count() or 1)
    else:
        # Connect now, not on the first next(): a bad address fails before any work.
        results = _dask(_connect(scheduler), fn, tasks)
    return _reporting(results, progress)


def describe(scheduler: Optional[str] = None, workers: Optional[int] = None) -> str:
    """Return one line saying where the tasks run, for the report."""
    if scheduler is None:
        n = workers or os.cpu_count() or 1
        return 'local: in this process' if n == 1 else f'local: {n} worker processes'
    with _connect(scheduler) as client:
        info = client.scheduler_info()
    return (f"dask: {scheduler}: {info.get('n_workers', len(info['workers']))} workers, "
            f"{info.get('total_threads', '?')} threads")


def _reporting(results: Iterator[Any], progress: Optional[Callable[[Any], None]]):
    for result in results:
        if progress is not None:
            progress(result)
        yield result


def _local(fn, tasks, workers):
    if workers == 1 or len(tasks) <= 1:  # a pool would only add its start-up
        yield from map(fn, tasks)
        return
    # spawn, not fork: the parent may have threads (rclpy, matplotlib), and a
    # forked child inherits their locks held. Children start with sys.executable
    # and the parent's environment (so the venv's LD_LIBRARY_PATH re-exec hook
    # is already done) and the parent's sys.path (so fn's module imports there).
    pool = concurrent.futures.ProcessPoolExecutor(
        max_workers=min(workers, len(tasks)), mp_context=multiprocessing.get_context('spawn'))
    try:
        futures = [pool.submit(fn, task) for task in tasks]
        for future in concurrent.futures.as_completed(futures):
            yield future.result()
    except BaseException:
        # A failure, KeyboardInterrupt or an abandoned iterator: drop the queued
        # tasks; the running ones (at most `workers`) finish first.
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    # Every result is in: the workers exit (freeing their memory) while the caller
    # goes on, not before it.
    pool.shutdown(wait=False)


def _connect(address: str):
    from distributed import Client
    try:
        return Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, ValueError) as err:  # refused / timed out; a malformed address
        reason = ' '.join(str(err).split()) or type(err).__name__
        raise SchedulerError(f'cannot reach the Dask scheduler {address}: {reason}') from None


def _dask(client, fn, tasks):
    from distributed import as_completed
    futures = []
    try:
        # pure=False: every task runs, even two equal ones (no sharing of results by key).
        futures = client.map(fn, tasks, pure=False)
        for future in as_completed(futures, loop=client.loop):
            yield future.result()  # raises the task's own exception
    finally:
        # On a failure, KeyboardInterrupt or an abandoned iterator: stop the rest.
        client.cancel(futures)
        client.close()
