"""
A local run's arrays made once for all of its processes, each process making a part.

compare's processes all need the same noise streams (the same seeds, drawn
the same way), and at about the same time. Drawn in each process, a stream
costs each of them its whole draw (1000 seeds x 20000 samples: ~0.4-0.6 s);
shared, each draws the parts no other process has claimed, and all read the
whole from one file in the run's shared directory (tmpfs,
:func:`.executors.shared_directory`). The parts are written in place, so the
array is the one a single process would make, bit for bit.

Claims and completion are files created with O_EXCL: atomic on every POSIX
file system, and each a system call, so a part's data is written before its
``done`` file appears. A part claimed and not done after ``wait_s`` (its
process died) is made by the waiting process instead.

The first process done with an array removes its file (:func:`release`): the
others keep their mappings, a late one makes its own. So the directory holds
no more than the processes have mapped, and memory stays bounded by the chunk
however many chunks a run has.
"""

from __future__ import annotations

import mmap
import os
import time
from typing import Callable, Optional, Tuple

import numpy as np

from . import executors

# Seconds to wait for another process's part before making it here.
WAIT_S = 60.0
_POLL_S = 0.002


def made(name: str, shape: Tuple[int, int], n_parts: int,
         make_part: Callable[[int, np.ndarray], None],
         wait_s: float = WAIT_S) -> Optional[np.ndarray]:
    """
    Return the float64 array ``name`` of ``shape``, its parts made by this run's processes.

    Parameters
    ----------
    name
        The array's file name in the run's shared directory: equal names, equal arrays.
    shape
        Its shape.
    n_parts
        Parts 0 .. n_parts - 1 make the whole array between them.
    make_part
        ``make_part(i, array)`` writes part i into array, and nothing else.
    wait_s
        Seconds after which a part claimed elsewhere and not done is made here.

    Returns
    -------
    The array (read it, do not write it), or None where this run shares no
    directory or the directory has no room for it: then make it in this process.

    """
    directory = executors.shared_directory()
    if directory is None:
        return None
    base = os.path.join(directory, name)
    array = _mapped(base, shape, wait_s)
    if array is None:
        return None
    for part in range(n_parts):
        if _created(f'{base}.{part}.claim'):
            make_part(part, array)
            _created(f'{base}.{part}.done')
    deadline = time.monotonic() + wait_s
    for part in range(n_parts):  # the parts other processes claimed
        done = f'{base}.{part}.done'
        while not os.path.exists(done):
            if time.monotonic() > deadline:  # its process died: make it here
                make_part(part, array)
                _created(done)
                break
            time.sleep(_POLL_S)
    return array


def release(name: str) -> None:
    """Remove the array ``name`` from the run's directory: this process is done with it."""
    directory = executors.shared_directory()
    if directory is None:
        return
    base = os.path.join(directory, name)
    _created(base + '.gone')  # first: a process arriving now makes its own
    try:
        os.unlink(base + '.f64')
    except FileNotFoundError:  # another process was done first, or none made it
        pass


def _mapped(base: str, shape: Tuple[int, int], wait_s: float) -> Optional[np.ndarray]:
    """Map the array's file, which the first process to get here creates; None: no room."""
    path, full, gone = base + '.f64', base + '.full', base + '.gone'
    nbytes = int(np.prod(shape)) * 8
    if os.path.exists(gone):
        return None
    if _created(base + '.setup'):
        temporary = base + '.tmp'
        fd = os.open(temporary, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            # The pages reserved now: a full tmpfs fails here, not later as a SIGBUS.
            os.posix_fallocate(fd, 0, nbytes)
        except OSError:
            os.close(fd)
            os.unlink(temporary)
            _created(full)
            return None
        os.close(fd)
        os.rename(temporary, path)  # whole and sized before anyone maps it
    else:
        deadline = time.monotonic() + wait_s
        while not os.path.exists(path):
            if os.path.exists(full) or os.path.exists(gone) or time.monotonic() > deadline:
                return None
            time.sleep(_POLL_S)
    try:
        with open(path, 'r+b') as f:
            memory = mmap.mmap(f.fileno(), nbytes)
    except FileNotFoundError:  # released between the test and the open
        return None
    return np.frombuffer(memory, dtype=np.float64).reshape(shape)


def _created(path: str) -> bool:
    """Create the empty file ``path``; False if it exists already."""
    try:
        os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
    except FileExistsError:
        return False
    return True
