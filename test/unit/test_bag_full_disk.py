"""The bag writer on a nearly full filesystem: it stops in time and the bag stays complete."""

import contextlib
import errno
import os

import pytest

from rov_depth_control import cdr, topics
from rov_depth_control.bag import BagFullError, BagWriter, read_info, read_series
from rov_depth_control.bag.reader import mcap_is_complete
from small_disk import mcap_counts, small_filesystem

KIB = 1024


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
        assert mcap_counts(mcap) == written
        assert read_info(fs / 'bag').counts == written
        series = read_series(fs / 'bag')
        assert {t: len(s.stamp_ns) for t, s in series.items()} == written
        assert sorted(p.name for p in (fs / 'bag').iterdir()) == ['bag_0.mcap', 'metadata.yaml']


def test_refuses_to_start_without_the_room_to_finish(tmp_path):
    with small_filesystem(tmp_path / 'fs', 64 * KIB) as fs:
        with pytest.raises(BagFullError, match=r'^cannot record .*KiB free on its filesystem'):
            BagWriter(fs / 'bag', flush_interval=None, keep_free=64 * KIB)
        assert list((fs / 'bag').iterdir()) == []  # no file left behind


def fill_up(fs):
    """Write a file on ``fs`` until it is full, as another process would; return its size."""
    n = 0
    with open(fs / 'other', 'wb', buffering=0) as f:
        for size in (64 * KIB, 4 * KIB, 512):
            try:
                while True:
                    n += f.write(b'\xa5' * size)
            except OSError as exc:
                assert exc.errno == errno.ENOSPC
    return n


def test_a_disk_filled_up_between_two_checks_still_finalizes_the_bag(tmp_path):
    # Another process takes every free block between two checks of the free space:
    # the summary, the footer and metadata.yaml go into the room the writer holds.
    with small_filesystem(tmp_path / 'fs', 1024 * KIB) as fs:
        bag = BagWriter(fs / 'bag', flush_interval=None, keep_free=64 * KIB)
        for topic, (msgtype, _) in topics.TOPICS.items():
            bag.add_topic(topic, msgtype)
        written = dict.fromkeys(topics.TOPICS, 0)
        k = 0
        while os.path.getsize(fs / 'bag' / 'bag_0.mcap') < 200 * KIB:
            for topic in topics.TOPICS:
                bag.write(topic, cdr.encode(topic, k * 2_000_000, k * 7919 % 100003 / 3.0),
                          k * 2_000_000)
                written[topic] += 1
            k += 1
            if k % 100 == 0:
                bag.flush()
        assert fill_up(fs) > 100 * KIB and os.statvfs(fs).f_bavail == 0
        with pytest.raises(BagFullError) as stop:
            while True:  # on, until the writer's next check of the space stops it
                for topic in topics.TOPICS:
                    bag.write(topic, cdr.encode(topic, k * 2_000_000, k * 0.5), k * 2_000_000)
                    written[topic] += 1
                k += 1
        bag.close()
        assert bag.full is stop.value
        assert str(stop.value).startswith(f'stopped recording {fs / "bag"}: its filesystem '
                                          'filled up between two checks of the free space')
        mcap = fs / 'bag' / 'bag_0.mcap'
        assert mcap_is_complete(mcap)
        assert mcap_counts(mcap) == written
        assert read_info(fs / 'bag').counts == written
        assert {t: len(s.stamp_ns) for t, s in read_series(fs / 'bag').items()} == written
        assert sorted(p.name for p in (fs / 'bag').iterdir()) == ['bag_0.mcap', 'metadata.yaml']
        # What the writer held and did not need is given back.
        st = os.stat(mcap)
        assert st.st_blocks * 512 < st.st_size + 4 * KIB


def test_a_loop_report_on_a_full_disk_leaves_no_half_written_file(tmp_path):
    from rov_depth_control import deadlines
    rec = deadlines.LoopRecord(2_000_000)
    for k in range(2000):
        rec.tick(k * 2_000_000, k * 2_000_000 + (k % 7) * 3_000_000)  # many late ticks
    with small_filesystem(tmp_path / 'fs', 64 * KIB) as fs:
        with open(fs / 'filler', 'wb', buffering=0) as f:  # every free block taken
            with contextlib.suppress(OSError):
                while True:
                    f.write(b'\0' * 4096)
        with pytest.raises(OSError) as err:
            rec.write(fs / 'plant.loop.json', 'plant')
        assert err.value.errno == errno.ENOSPC
        assert sorted(p.name for p in fs.iterdir()) == ['filler']
