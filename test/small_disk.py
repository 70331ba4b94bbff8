"""A small filesystem for the full-disk tests, and a bag's counts read with the mcap library."""

import contextlib
import os
import subprocess

from mcap.reader import make_reader
import pytest


@contextlib.contextmanager
def small_filesystem(path, size):
    """Mount a tmpfs of ``size`` bytes at ``path`` for the block (root only)."""
    if os.geteuid() != 0:
        pytest.skip('mounting a tmpfs needs root')
    path.mkdir()
    proc = subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={size}', 'tmpfs', str(path)],
                          capture_output=True, text=True)
    if proc.returncode:
        pytest.skip(f'cannot mount a tmpfs: {proc.stderr.strip()}')
    try:
        yield path
    finally:
        subprocess.run(['umount', '-l', str(path)], check=True)


def mcap_counts(mcap):
    """Messages per topic, read with the mcap library (not the package's reader)."""
    counts = {}
    with open(mcap, 'rb') as f:
        for _, channel, _ in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts
