"""The bag writer on a nearly full filesystem: it stops in time and the bag stays complete."""

import contextlib
import os
import subprocess

from mcap.reader import make_reader
import pytest

from rov_depth_control import cdr, topics
from rov_depth_control.bag import BagFullError, BagWriter, read_info, read_series
from rov_depth_control.bag.reader import mcap_is_complete

KIB = 1024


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


def fill(bag, chunk_flush):
    """Write the graph's stamped topics at 2 ms until the writer stops; return what it took."""
    written = dict.fromkeys(topics.TOPICS, 0)
    k = 0
    while True:
        for topic in topics.TOPICS:
            # A distinct value per message: zstd cannot shrink the stream to nothing.
            data = cdr.encode(topic, k * 2_000_000, float(k * 7919 % 100003) / 3.0)
            try:
                bag.write(topic, data, k * 2_000_000)
            except BagFullError as exc:
                return written, exc
            written[topic] += 1
        k += 1
        if chunk_flush and k % chunk_flush == 0:
            bag.flush()  # what the flush thread does every flush_interval


@pytest.mark.parametrize('compression, chunk_flush, chunk_size', [
    ('none', 100, 1024 * 1024),  # stopped at a flush
    ('zstd', None, 16 * KIB),    # stopped before the mcap writer writes a full chunk itself
], ids=['at-flush', 'at-chunk'])
def test_stops_before_the_disk_is_full_and_the_bag_is_complete(tmp_path, compression,
                                                               chunk_flush, chunk_size):
    keep = 64 * KIB
    with small_filesystem(tmp_path / 'fs', 1024 * KIB) as fs:
        bag = BagWriter(fs / 'bag', flush_interval=None, compression=compression,
                        chunk_size=chunk_size, keep_free=keep)
        for topic, (msgtype, _) in topics.TOPICS.items():
            bag.add_topic(topic, msgtype)
        written, exc = fill(bag, chunk_flush)
        assert bag.full is exc and str(exc).startswith(f'stopped recording {fs / "bag"}: ')
        bag.close()
        free = os.statvfs(fs).f_bavail * os.statvfs(fs).f_frsize
        # Stopped in time: the bag is finalized and the room kept is still free.
        assert free >= keep, free
        assert sum(written.values()) > 1000  # and it did fill the disk first
        mcap = fs / 'bag' / 'bag_0.mcap'
        assert mcap_is_complete(mcap)
        with open(mcap, 'rb') as f:
            counts = {}
            for _, channel, _ in make_reader(f).iter_messages():
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
        assert counts == written
        assert read_info(fs / 'bag').counts == written
        series = read_series(fs / 'bag')
        assert {t: len(s.stamp_ns) for t, s in series.items()} == written
        assert sorted(p.name for p in (fs / 'bag').iterdir()) == ['bag_0.mcap', 'metadata.yaml']


def test_refuses_to_start_without_the_room_to_finish(tmp_path):
    with small_filesystem(tmp_path / 'fs', 64 * KIB) as fs:
        with pytest.raises(BagFullError, match=r'^cannot record .*KiB free on its filesystem'):
            BagWriter(fs / 'bag', flush_interval=None, keep_free=64 * KIB)
        assert list((fs / 'bag').iterdir()) == []  # no file left behind
