"""
Where the chunks of ``rov-depth compare`` run: a local process pool, or a Dask cluster.

:func:`run_tasks` hides the difference: it yields ``fn(task)`` for every task
in the order they complete, so the caller merges results as they arrive and
shows progress. ``fn`` must be a module-level function (it is pickled by
reference: the workers import it, so on a Dask cluster they need this
package installed). Dask is imported only when a scheduler is given, so the
local path does not need it. The processes of a local run share a scratch
directory on tmpfs (:func:`shared_directory`), removed when the run ends.
"""

from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import multiprocessing
import os
import queue
import shutil
import socket
import tempfile
import threading
from typing import Any, Callable, Iterable, Iterator, Optional

# Seconds to wait for a Dask scheduler before giving up (Dask retries a refused
# connection until then; _check_listening fails a refused tcp one at once).
CONNECT_TIMEOUT_S = 10.0


# Where a local run's processes share files: tmpfs, so shared arrays live in memory.
_SHM = '/dev/shm'
_PREFIX = 'rov-depth-run-'  # then the pid of the run's first process
# This process's run's shared directory (shared_directory), or None.
_shared: Optional[str] = None
# Threads shutting pools down while the caller goes on, joined before Python exits.
_exiting: list = []
_joins_at_exit = False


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
        None: ``workers`` local processes (default ``os.cpu_count()``): this one
        and a pool of ``workers - 1`` (1: this process only). Otherwise a Dask
        scheduler address such as ``tcp://127.0.0.1:8786``.
    workers
        Local processes that run tasks, this one included (ignored with a
        scheduler: the cluster has its own).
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
        if n == 1:
            return 'local: in this process'
        return f"local: this process and {n - 1} worker process{'es' if n > 2 else ''}"
    with _connect(scheduler) as client:
        info = client.scheduler_info()
    return (f"dask: {scheduler}: {info.get('n_workers', len(info['workers']))} workers, "
            f"{info.get('total_threads', '?')} threads")


def shared_directory() -> Optional[str]:
    """
    Return the directory the processes of this local run share, or None.

    It exists while :func:`run_tasks` runs on more than one local process
    (this one and its pool), on tmpfs; a Dask run, one process, or a machine
    without /dev/shm have none. Its files go with it when the run ends.
    """
    return _shared


def _join_run(directory: Optional[str]) -> None:
    """Set this process's shared directory: the pool's initializer."""
    global _shared
    _shared = directory


def _reporting(results: Iterator[Any], progress: Optional[Callable[[Any], None]]):
    for result in results:
        if progress is not None:
            progress(result)
        yield result


def _local(fn, tasks, workers):
    if workers == 1 or len(tasks) <= 1:  # a pool would only add its start-up
        yield from map(fn, tasks)
        return
    # This process is one of the workers: it takes the next task, as a thread
    # feeding the pool's processes does for them, one task per process at a time
    # (none waits queued behind a running one). So it works while they start
    # (spawn and imports, ~0.7 s), and the tasks run in their order (compare's
    # reuse of a scenario's noise within a process depends on it).
    # spawn, not fork: the parent may have threads (rclpy, matplotlib, the feeder),
    # and a forked child inherits their locks held. Children start with
    # sys.executable and the parent's environment (so the venv's LD_LIBRARY_PATH
    # re-exec hook is already done) and the parent's sys.path (so fn's module
    # imports there).
    n_pool = min(workers - 1, len(tasks) - 1)
    if os.path.isdir(_SHM):
        _remove_orphans(_SHM)
        space = tempfile.TemporaryDirectory(prefix=f'{_PREFIX}{os.getpid()}-', dir=_SHM)
    else:
        space = contextlib.nullcontext()
    with space as shared:  # None without tmpfs
        before = _shared
        _join_run(shared)
        try:
            yield from _pooled(fn, tasks, n_pool, shared)
        finally:
            _join_run(before)


def _remove_orphans(parent: str) -> None:
    """Remove the shared directories of runs whose process is gone (killed: no clean-up)."""
    # They are tmpfs, memory until the next boot: a killed compare leaves ~340 MB.
    for entry in os.scandir(parent):
        if not entry.name.startswith(_PREFIX):
            continue
        pid = entry.name[len(_PREFIX):].split('-', 1)[0]
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(entry.path, ignore_errors=True)
        except (ValueError, PermissionError):  # not ours to judge: another user's run
            pass


def _pooled(fn, tasks, n_pool, shared):
    """:func:`_local`'s run on this process and a pool of n_pool processes."""
    pool = concurrent.futures.ProcessPoolExecutor(
        max_workers=n_pool, mp_context=multiprocessing.get_context('spawn'),
        initializer=_join_run, initargs=(shared,))
    pending, lock = collections.deque(tasks), threading.Lock()
    # The pool's futures as they complete, then None (or the feeder's own error).
    finished: queue.Queue = queue.Queue()

    def take():
        with lock:
            return pending.popleft() if pending else None

    def feed():
        running = set()
        try:
            while True:
                while len(running) < n_pool:
                    task = take()
                    if task is None:
                        break
                    running.add(pool.submit(fn, task))
                if not running:
                    break
                done, running = concurrent.futures.wait(
                    running, return_when=concurrent.futures.FIRST_COMPLETED)
                for future in done:
                    finished.put(future)
            finished.put(None)
        except BaseException as exc:  # e.g. a broken pool: the caller raises it
            finished.put(exc)

    def results(block: bool):
        """Yield the pool's results so far (all, if block); return True if the feeder is done."""
        while block or not finished.empty():
            item = finished.get()
            if item is None:
                return True
            if isinstance(item, BaseException):
                raise item
            yield item.result()
        return False

    feeder = threading.Thread(target=feed, name='pool feeder', daemon=True)
    feeder.start()
    try:
        fed_all = False
        while True:
            task = take()
            if task is None:
                break
            yield fn(task)
            fed_all = yield from results(block=False)
            if fed_all:
                break
        if not fed_all:  # every task is taken: the pool's last ones
            yield from results(block=True)
    except BaseException:
        # A failure, KeyboardInterrupt or an abandoned iterator: no new tasks; the
        # running ones (at most one per process) finish first.
        with lock:
            pending.clear()
        feeder.join()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    # Every result is in: the workers exit (freeing their memory) while the caller
    # goes on, not before it.
    _exit_later(pool)


def _exit_later(pool) -> None:
    """Let the pool's processes exit while the caller goes on; join them before Python exits."""
    global _joins_at_exit
    closer = threading.Thread(target=pool.shutdown, name='pool shutdown')
    closer.start()
    _exiting.append(closer)
    if not _joins_at_exit and hasattr(threading, '_register_atexit'):
        # Run before concurrent.futures' own exit hook (registered earlier, so called
        # later). That hook wakes each pool's manager thread and can race the thread
        # closing its pipe ("Bad file descriptor" at exit, CPython 3.11); with the
        # pools shut down first, none is left to wake.
        threading._register_atexit(_join_exiting)
        _joins_at_exit = True


def _join_exiting() -> None:
    while _exiting:
        _exiting.pop().join()


def _connect(address: str):
    from distributed import Client
    _check_listening(address)
    try:
        return Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, ValueError) as err:  # refused / timed out; a malformed address
        reason = ' '.join(str(err).split()) or type(err).__name__
        raise SchedulerError(f'cannot reach the Dask scheduler {address}: {reason}') from None


def _check_listening(address: str) -> None:
    """
    Raise SchedulerError now unless a tcp or tls address can be connected to.

    Dask retries a refused connection until its timeout (CONNECT_TIMEOUT_S);
    a mistyped port or a scheduler not started answers at once. An address
    Dask's Client refuses fails here too: the Client would raise, then spend
    twice its timeout closing itself when collected. A cluster on other hosts
    is reached by tcp or tls, so other kinds of address are refused.
    """
    from distributed.comm import parse_address, parse_host_port
    try:
        scheme, location = parse_address(address)
        if scheme not in ('tcp', 'tls'):
            raise ValueError(f'{scheme}:// is not supported (give tcp://HOST:PORT or tls://...)')
        host, port = parse_host_port(location)
        socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S).close()
    except (OSError, ValueError) as err:  # refused, timed out, unresolved; malformed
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
