"""
Arrays made once for a local run's processes: every part once, the whole the same.

The task function is module-level, so the spawned pool imports it from this
module (see test_compare_executors).
"""

import errno
import hashlib
import os
from pathlib import Path
import subprocess
import sys
import time

import numpy as np
import pytest

from rov_depth_control.compare import executors, shared_draws
from rov_depth_control.compare.executors import run_tasks

SHAPE, PARTS = (300, 40), 8


def part_values(part: int) -> np.ndarray:
    """Part ``part``'s columns: a different value per entry and per part."""
    cols = SHAPE[1] // PARTS
    return np.arange(SHAPE[0] * cols, dtype=float).reshape(SHAPE[0], cols) + 1000.0 * part


def expected() -> np.ndarray:
    return np.concatenate([part_values(p) for p in range(PARTS)], axis=1)


def make_part(part: int, array: np.ndarray, marks: Path = None) -> None:
    cols = SHAPE[1] // PARTS
    array[:, part * cols:(part + 1) * cols] = part_values(part)
    if marks is not None:
        (marks / f'{part}-{os.getpid()}').touch()


def made_in_a_process(marks: str):
    """Make the run's array; return this process's id and the array's digest."""
    def make(part, array):
        make_part(part, array, Path(marks))
    array = shared_draws.made('test-array', SHAPE, PARTS, make)
    assert array is not None, 'a two-process local run shares a directory'
    return os.getpid(), hashlib.sha256(array.tobytes()).hexdigest()


@pytest.mark.skipif(not os.path.isdir('/dev/shm'), reason='no tmpfs to share')
def test_the_processes_of_a_run_make_each_part_once_and_read_the_same_whole(tmp_path):
    results = list(run_tasks(made_in_a_process, [str(tmp_path)] * 2, workers=2))
    assert len({pid for pid, _ in results}) == 2
    whole = hashlib.sha256(expected().tobytes()).hexdigest()
    assert [digest for _, digest in results] == [whole, whole]
    made = sorted(int(p.name.split('-')[0]) for p in tmp_path.iterdir())
    assert made == list(range(PARTS))  # each part once, by one process or the other
    assert executors.shared_directory() is None  # the run's directory is gone with it


def test_without_a_run_nothing_is_shared():
    assert shared_draws.made('test-array', SHAPE, PARTS, make_part) is None


@pytest.fixture
def shared(tmp_path, monkeypatch):
    """Make this process part of a run that shares tmp_path."""
    monkeypatch.setattr(executors, '_shared', str(tmp_path))
    return tmp_path


def test_a_part_whose_process_died_is_made_by_the_one_waiting(shared):
    (shared / 'test-array.3.claim').touch()  # claimed, never done
    array = shared_draws.made('test-array', SHAPE, PARTS, make_part, wait_s=0.2)
    np.testing.assert_array_equal(array, expected())
    assert (shared / 'test-array.3.done').exists()


def test_no_room_for_the_array_means_each_process_makes_its_own(shared, monkeypatch):
    def full(fd, offset, length):
        raise OSError(errno.ENOSPC, 'No space left on device')
    monkeypatch.setattr(os, 'posix_fallocate', full)
    assert shared_draws.made('test-array', SHAPE, PARTS, make_part) is None
    # The next process sees the failed set-up at once instead of waiting for the file.
    assert shared_draws.made('test-array', SHAPE, PARTS, make_part, wait_s=60.0) is None
    assert not list(shared.glob('*.f64')) and not list(shared.glob('*.tmp'))


def test_a_killed_run_s_directory_is_removed_by_the_next_run(tmp_path):
    gone = subprocess.run([sys.executable, '-c', 'import os; print(os.getpid())'],
                          capture_output=True, text=True, check=True)
    orphan = tmp_path / f'rov-depth-run-{gone.stdout.strip()}-x1'
    live = tmp_path / f'rov-depth-run-{os.getpid()}-x2'
    other = tmp_path / 'fastrtps_port7000'
    for d in (orphan, live, other):
        d.mkdir()
        (d / 'noise.f64').touch()
    executors._remove_orphans(str(tmp_path))
    assert not orphan.exists() and live.exists() and other.exists()


def test_a_released_array_leaves_the_directory_and_a_late_process_makes_its_own(shared):
    array = shared_draws.made('test-array', SHAPE, PARTS, make_part)
    assert (shared / 'test-array.f64').exists()
    shared_draws.release('test-array')
    assert not (shared / 'test-array.f64').exists()
    np.testing.assert_array_equal(array, expected())  # the mapping outlives the file
    started = time.monotonic()
    assert shared_draws.made('test-array', SHAPE, PARTS, make_part, wait_s=60.0) is None
    assert time.monotonic() - started < 1.0  # at once, not after waiting for the file
