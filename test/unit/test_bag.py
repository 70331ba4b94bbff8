"""
The bag layer: rosbag2-compatible MCAP writer, rosbags-based reader, crash repair.

Messages are serialized with rosbags' Jazzy typestore, so no ROS graph is
needed here; test_recorder.py covers the node.
"""

import os
from pathlib import Path
import select
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from rosbags.typesys import get_typestore, Stores
from rov_depth_control import cdr, cli, topics
from rov_depth_control.bag import BagError, BagWriteError, BagWriter, read_info, read_series
from rov_depth_control.bag.reader import mcap_is_complete, read_statuses
from rov_depth_control.bag.repair import repair_bag
from rov_depth_control.bag.writer import header_stamp_ns, message_definition, qos_dict
import yaml

TS = get_typestore(Stores.ROS2_JAZZY)
NS = 1_000_000_000


def make_cdr(topic, stamp_ns, value, little_endian=True, msgtype=None):
    """Return a serialized message of ``topic`` with ``value`` in its value field."""
    msgtype = msgtype or topics.GRAPH_TOPICS[topic][0]
    t = TS.types
    header = t['std_msgs/msg/Header'](
        t['builtin_interfaces/msg/Time'](stamp_ns // NS, stamp_ns % NS), 'world_ned')
    vec = t['geometry_msgs/msg/Vector3']
    zero = vec(0.0, 0.0, 0.0)
    if msgtype == 'geometry_msgs/msg/PointStamped':
        msg = t[msgtype](header, t['geometry_msgs/msg/Point'](0.0, 0.0, value))
    elif msgtype == 'geometry_msgs/msg/TwistStamped':
        msg = t[msgtype](header, t['geometry_msgs/msg/Twist'](vec(0.0, 0.0, value), zero))
    elif msgtype == 'geometry_msgs/msg/AccelStamped':
        msg = t[msgtype](header, t['geometry_msgs/msg/Accel'](vec(0.0, 0.0, value), zero))
    elif msgtype == 'geometry_msgs/msg/WrenchStamped':
        msg = t[msgtype](header, t['geometry_msgs/msg/Wrench'](vec(0.0, 0.0, value), zero))
    elif msgtype == 'std_msgs/msg/String':
        msg = t[msgtype](str(value))
    else:
        raise AssertionError(msgtype)
    return bytes(TS.serialize_cdr(msg, msgtype, little_endian=little_endian))


def write_bag(path, n, topic_names=tuple(topics.TOPICS), t0_ns=5 * NS, **kwargs):
    """Write a closed bag with ``n`` messages per topic; return {topic: (stamps, values, logs)}."""
    rng = np.random.default_rng(1)
    written = {}
    with BagWriter(path, **kwargs) as bag:
        for k, topic in enumerate(topic_names):
            bag.add_topic(topic, topics.GRAPH_TOPICS[topic][0], offered_qos_profiles=[
                qos_dict(reliability='reliable', durability='volatile')])
            stamps = t0_ns + np.arange(n, dtype=np.int64) * 2_000_000 + k
            values = rng.normal(size=n)
            # receive times lag the stamps by a varying latency
            logs = stamps + 10**9 * 1000 + rng.integers(1_000, 50_000, size=n)
            for s, v, log in zip(stamps, values, logs):
                bag.write(topic, make_cdr(topic, int(s), float(v)), int(log))
            written[topic] = (stamps, values, logs)
    return written


def test_round_trip_rosbags_mcap_and_metadata(tmp_path):
    bag_dir = tmp_path / 'bag'
    n = 40
    written = write_bag(bag_dir, n)
    files = sorted(p.name for p in bag_dir.iterdir())
    assert files == ['bag_0.mcap', 'metadata.yaml']

    # rosbags (the reader other code uses)
    series = read_series(bag_dir)
    assert list(series) == list(topics.TOPICS)
    for topic, (stamps, values, logs) in written.items():
        s = series[topic]
        assert s.stamp_ns.dtype == np.int64 and s.value.dtype == np.float64
        np.testing.assert_array_equal(s.stamp_ns, stamps)
        np.testing.assert_array_equal(s.value, values)  # float64 round trip is exact
        np.testing.assert_array_equal(s.recv_ns, logs)

    # metadata.yaml, as rosbag2 jazzy writes it
    info = yaml.safe_load((bag_dir / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy' and info['compression_mode'] == ''
    assert info['relative_file_paths'] == ['bag_0.mcap']
    assert info['message_count'] == n * len(topics.TOPICS)
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    assert counts == {t: n for t in topics.TOPICS}
    first = min(w[2][0] for w in written.values())
    last = max(w[2][-1] for w in written.values())
    assert info['starting_time']['nanoseconds_since_epoch'] == first
    assert info['duration']['nanoseconds'] == last - first
    assert info['files'][0]['message_count'] == n * len(topics.TOPICS)
    meta_topics = {t['topic_metadata']['name']: t['topic_metadata']
                   for t in info['topics_with_message_count']}
    depth_meta = meta_topics[topics.DEPTH]
    assert depth_meta['type'] == 'geometry_msgs/msg/PointStamped'
    assert depth_meta['serialization_format'] == 'cdr'
    assert depth_meta['type_description_hash'].startswith('RIHS01_')
    assert read_info(bag_dir).counts == counts

    # the mcap library with the ROS 2 decoder (Foxglove's tooling)
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(bag_dir / 'bag_0.mcap', 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert summary.statistics.message_count == n * len(topics.TOPICS)
        got = {t: [] for t in topics.TOPICS}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
            assert schema.name == topics.TOPICS[channel.topic][0]
            assert yaml.safe_load(channel.metadata['offered_qos_profiles']) == \
                meta_topics[channel.topic]['offered_qos_profiles']
            assert channel.metadata['topic_type_hash'] == \
                meta_topics[channel.topic]['type_description_hash']
            obj = decoded
            for part in topics.TOPICS[channel.topic][1].split('.'):
                obj = getattr(obj, part)
            stamp = decoded.header.stamp.sec * NS + decoded.header.stamp.nanosec
            assert message.publish_time == stamp  # publish time = header stamp
            got[channel.topic].append((stamp, obj, message.log_time))
    for topic, (stamps, values, logs) in written.items():
        assert sorted(got[topic]) == sorted(zip(stamps.tolist(), values.tolist(), logs.tolist()))


def test_schema_text_is_rosbag2s_concatenated_msg_definition():
    encoding, text = message_definition('geometry_msgs/msg/PointStamped')
    assert encoding == 'ros2msg'
    share = Path(sys.prefix) / 'share'
    own = (share / 'geometry_msgs/msg/PointStamped.msg').read_text()
    assert text.startswith(own)  # the main type's file verbatim, comments included
    sections = text.split('\n' + '=' * 80 + '\n')
    # dependencies sorted by name then depth first, as rosbag2's std::set recursion
    assert [s.splitlines()[0] for s in sections[1:]] == [
        'MSG: geometry_msgs/Point', 'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']
    assert sections[3] == 'MSG: builtin_interfaces/Time\n' + \
        (share / 'builtin_interfaces/msg/Time.msg').read_text()


def test_header_stamp_read_from_both_endiannesses():
    stamp = 1_234 * NS + 567_890_123
    for little in (True, False):
        data = make_cdr(topics.THRUST, stamp, 1.5, little_endian=little)
        assert data[1] == (1 if little else 0)
        assert header_stamp_ns(data) == stamp
    assert header_stamp_ns(b'\x00\x01\x00') is None


def test_refuses_a_non_empty_directory(tmp_path):
    bag_dir = tmp_path / 'bag'
    bag_dir.mkdir()
    (bag_dir / 'keep.txt').write_text('precious')
    with pytest.raises(BagWriteError, match='already exists and is not empty') as err:
        BagWriter(bag_dir)
    assert '\n' not in str(err.value)
    assert sorted(p.name for p in bag_dir.iterdir()) == ['keep.txt']
    BagWriter(tmp_path / 'empty_is_fine', flush_interval=None).close()


@pytest.mark.parametrize('where', ['under_a_file', 'proc'])
def test_refuses_an_unwritable_directory(tmp_path, where):
    if where == 'under_a_file':
        (tmp_path / 'a_file').write_text('x')
        bag_dir = tmp_path / 'a_file' / 'bag'
    else:
        bag_dir = Path('/proc/self/rov_depth_bag')  # not creatable, even as root
    with pytest.raises(BagWriteError, match=f'cannot create bag directory {bag_dir}') as err:
        BagWriter(bag_dir)
    assert '\n' not in str(err.value)


FULL_DISK_CHILD = textwrap.dedent("""
    import resource, signal, sys, time
    sys.path[:0] = [sys.argv[2]]
    from test_bag import make_cdr
    from rov_depth_control import topics
    from rov_depth_control.bag import BagWriteError, BagWriter
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # the write fails with EFBIG instead
    resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, 64 * 1024))
    bag = BagWriter(sys.argv[1], flush_interval=0.05, compression='none')
    bag.add_topic(topics.DEPTH, 'geometry_msgs/msg/PointStamped')
    try:
        for i in range(100000):
            bag.write(topics.DEPTH, make_cdr(topics.DEPTH, i, float(i)), time.time_ns())
            if i % 500 == 0:
                bag.flush()
        bag.close()
    except BagWriteError as exc:
        print(exc, file=sys.stderr)
        sys.exit(3)
""")


def test_full_disk_is_a_one_line_error(tmp_path):
    # RLIMIT_FSIZE makes the disk "full" at 64 KiB for the child only.
    proc = subprocess.run([sys.executable, '-c', FULL_DISK_CHILD, str(tmp_path / 'bag'),
                           str(Path(__file__).parent)], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 3, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f'cannot write bag {tmp_path / "bag"}: ')
    assert 'File too large' in lines[0]


CRASH_CHILD = textwrap.dedent("""
    import os, sys, time
    sys.path[:0] = [sys.argv[4]]
    from test_bag import make_cdr
    from rov_depth_control import topics
    from rov_depth_control.bag import BagWriter
    bag_dir, interval, counter = sys.argv[1], float(sys.argv[2]), sys.argv[3]
    fd = os.open(counter, os.O_WRONLY | os.O_CREAT)
    bag = BagWriter(bag_dir, flush_interval=interval)
    bag.add_topic(topics.DEPTH, 'geometry_msgs/msg/PointStamped')
    i = 0
    while True:
        bag.write(topics.DEPTH, make_cdr(topics.DEPTH, i * 1_000_000, float(i)), time.time_ns())
        i += 1
        os.pwrite(fd, b'%12d' % i, 0)  # messages handed to the writer (survives SIGKILL)
        if i == 400:
            print('ready', flush=True)
        time.sleep(0.001)
""")


def _wait_for_line(proc, expected, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], deadline - time.monotonic())
        if ready:
            line = proc.stdout.readline()
            if not line:
                break
            if line.strip() == expected:
                return
    raise AssertionError(f'child did not print {expected!r} in {timeout} s')


def test_sigkill_loses_at_most_one_flush_interval_and_repair_recovers_the_rest(tmp_path, capsys):
    interval = 0.1
    bag_dir, counter = tmp_path / 'bag', tmp_path / 'written'
    proc = subprocess.Popen([sys.executable, '-c', CRASH_CHILD, str(bag_dir), str(interval),
                             str(counter), str(Path(__file__).parent)],
                            stdout=subprocess.PIPE, text=True)
    try:
        _wait_for_line(proc, 'ready', timeout=30)
    finally:
        t_kill = time.time_ns()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    written = int(counter.read_text())

    assert not (bag_dir / 'metadata.yaml').exists()
    assert not mcap_is_complete(bag_dir / 'bag_0.mcap')
    with pytest.raises(BagError, match=r'is truncated \(recorder crashed\?\): run '
                                       rf'`rov-depth bag-repair {bag_dir}`'):
        read_series(bag_dir)

    report = repair_bag(bag_dir)
    assert report.status == 'repaired'
    assert (bag_dir / 'bag_0.mcap.damaged').is_file()  # the original is kept
    series = read_series(bag_dir)[topics.DEPTH]
    recovered = len(series.value)
    # Everything recovered is the prefix 0..recovered-1 of what was written, in order.
    np.testing.assert_array_equal(series.value, np.arange(recovered, dtype=float))
    np.testing.assert_array_equal(series.stamp_ns, np.arange(recovered) * 1_000_000)
    assert report.counts == {topics.DEPTH: recovered} == read_info(bag_dir).counts
    # Every message written more than one flush interval before the kill is there;
    # 50 ms allow for the flush thread's scheduling and fsync on a loaded machine.
    age_of_newest_s = (t_kill - series.recv_ns[-1]) / 1e9
    assert age_of_newest_s <= interval + 0.05, (recovered, written, age_of_newest_s)
    assert 0 < recovered <= written
    print(f'SIGKILL: recovered {recovered} of {written} messages, newest '
          f'{age_of_newest_s * 1e3:.0f} ms before the kill')

    # A second repair finds nothing to do; the CLI says so and exits 0.
    assert repair_bag(bag_dir).status == 'ok'
    assert cli.main(['bag-repair', str(bag_dir)]) == 0
    assert 'the bag is fine, nothing to repair' in capsys.readouterr().out


def _chunk_ends(bag_dir, batches, per_batch):
    """
    Write a bag whose MCAP holds one chunk per batch.

    Return the file size after each chunk.
    """
    ends = []
    bag = BagWriter(bag_dir, flush_interval=None, fsync=False)
    bag.add_topic(topics.DEPTH, topics.TOPICS[topics.DEPTH][0])
    for b in range(batches):
        for i in range(per_batch):
            k = b * per_batch + i
            bag.write(topics.DEPTH, make_cdr(topics.DEPTH, k * 1_000_000, float(k)), NS + k)
        bag.flush()
        ends.append((bag_dir / f'{bag_dir.name}_0.mcap').stat().st_size)
    return bag, ends


@pytest.mark.parametrize('damage', ['torn_last_chunk', 'zeros_after_power_loss'])
def test_repair_drops_only_a_damaged_last_chunk(tmp_path, damage, capsys):
    bag_dir = tmp_path / 'bag'
    bag, ends = _chunk_ends(bag_dir, batches=3, per_batch=100)
    mcap = bag_dir / 'bag_0.mcap'
    bag.close()  # a complete file, then damaged as a crash would leave it
    (bag_dir / 'metadata.yaml').unlink()
    size = ends[1] + 60  # inside the third chunk (its record header alone is 53 bytes)
    with open(mcap, 'r+b') as f:
        f.truncate(size)
        if damage == 'zeros_after_power_loss':
            f.seek(ends[1])
            f.write(bytes(size - ends[1] + 4096))
    assert cli.main(['bag-repair', str(bag_dir)]) == 0
    out = capsys.readouterr().out
    assert 'recovered 200 messages on 1 topics' in out and 'bag_0.mcap.damaged' in out
    series = read_series(bag_dir)[topics.DEPTH]
    np.testing.assert_array_equal(series.value, np.arange(200, dtype=float))
    assert read_info(bag_dir).counts == {topics.DEPTH: 200}
    assert (bag_dir / 'bag_0.mcap.damaged').stat().st_size >= size


def test_repair_rebuilds_a_missing_metadata_file_of_an_intact_mcap(tmp_path):
    bag_dir = tmp_path / 'bag'
    write_bag(bag_dir, 10, topic_names=(topics.DEPTH, topics.THRUST))
    (bag_dir / 'metadata.yaml').unlink()
    with pytest.raises(BagError, match='no metadata.yaml .*bag-repair'):
        read_series(bag_dir)
    original = (bag_dir / 'bag_0.mcap').read_bytes()
    report = repair_bag(bag_dir)
    assert report.counts == {topics.DEPTH: 10, topics.THRUST: 10}
    assert (bag_dir / 'bag_0.mcap').read_bytes() == original  # an intact file is not rewritten
    assert {t: len(s.value) for t, s in read_series(bag_dir).items()} == report.counts


def test_repair_refuses_what_is_not_a_bag(tmp_path, capsys):
    (tmp_path / 'notes.txt').write_text('hello')
    for path in (tmp_path, tmp_path / 'missing', tmp_path / 'notes.txt'):
        assert cli.main(['bag-repair', str(path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith('rov-depth bag-repair: error: ')


@pytest.mark.parametrize('with_metadata', [False, True], ids=['bare', 'listed'])
def test_random_bytes_are_not_mcap_to_reader_and_repair(tmp_path, capsys, with_metadata):
    bag_dir = tmp_path / 'bag'
    write_bag(bag_dir, 5, topic_names=(topics.DEPTH,))
    mcap = bag_dir / 'bag_0.mcap'
    junk = np.random.default_rng(3).integers(0, 256, 2048, dtype=np.uint8).tobytes()
    mcap.write_bytes(junk)
    if not with_metadata:
        (bag_dir / 'metadata.yaml').unlink()
    want = f'{mcap} is not an MCAP file (bad magic)'
    with pytest.raises(BagError) as err:
        read_series(bag_dir)
    assert str(err.value) == want
    with pytest.raises(BagError) as err:
        repair_bag(bag_dir)
    assert str(err.value) == want
    # The two verbs give the same one line; nothing suggests a repair.
    for verb in (['analyze', str(bag_dir), '--out', str(tmp_path / 'o')],
                 ['bag-repair', str(bag_dir)]):
        assert cli.main(verb) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert lines == [f'rov-depth {verb[0]}: error: {want}']
    assert mcap.read_bytes() == junk


def test_only_a_valid_start_magic_without_end_is_truncated(tmp_path):
    bag_dir = tmp_path / 'bag'
    write_bag(bag_dir, 50, topic_names=(topics.DEPTH,))
    mcap = bag_dir / 'bag_0.mcap'
    data = mcap.read_bytes()
    mcap.write_bytes(data[:len(data) - 40])  # the footer and end magic gone
    with pytest.raises(BagError, match=r'bag_0.mcap is truncated \(recorder crashed\?\): '
                                       r'run `rov-depth bag-repair'):
        read_series(bag_dir)
    mcap.write_bytes(b'\x89MCAX0\r\n' + data[8:])  # intact but for one byte of the magic
    with pytest.raises(BagError, match='not an MCAP file'):
        read_series(bag_dir)


def test_stamped_graph_topics_and_the_status_are_read(tmp_path):
    bag_dir = tmp_path / 'bag'
    status = [(7 * NS, 'safe: no reference'), (8 * NS, 'ok'), (9 * NS, 'fallback: no estimate')]
    with BagWriter(bag_dir) as bag:
        for k, topic in enumerate(topics.GRAPH_TOPICS):
            bag.add_topic(topic, topics.GRAPH_TOPICS[topic][0])
            for i in range(3):
                bag.write(topic, make_cdr(topic, (5 + i) * NS, float(k + i)), (5 + i) * NS)
        bag.add_topic(topics.CONTROLLER_STATUS, topics.CONTROLLER_STATUS_TYPE)
        for t, text in reversed(status):  # in the file out of order: returned by time
            bag.write(topics.CONTROLLER_STATUS,
                      make_cdr(None, 0, text, msgtype='std_msgs/msg/String'), t)
    # The analysed topics by default; every stamped one when asked; the String alone.
    assert list(read_series(bag_dir)) == list(topics.TOPICS)
    every = read_series(bag_dir, topics.GRAPH_TOPICS)
    assert list(every) == list(topics.GRAPH_TOPICS)
    np.testing.assert_array_equal(every[topics.THRUST_APPLIED].value,
                                  [len(topics.TOPICS) + i for i in range(3)])
    assert read_statuses(bag_dir) == status
    assert read_info(bag_dir).counts[topics.CONTROLLER_STATUS] == 3

    without = tmp_path / 'without'
    write_bag(without, 3, topic_names=(topics.DEPTH,))
    assert read_statuses(without) == []
    wrong = tmp_path / 'wrong'
    with BagWriter(wrong) as bag:
        bag.add_topic(topics.CONTROLLER_STATUS, topics.TOPICS[topics.THRUST][0])
        bag.write(topics.CONTROLLER_STATUS, make_cdr(topics.THRUST, NS, 1.0), NS)
    with pytest.raises(BagError, match='has type geometry_msgs/msg/WrenchStamped, expected '
                                       'std_msgs/msg/String'):
        read_statuses(wrong)


def test_reader_errors_name_the_problem(tmp_path):
    cases = []
    cases.append((tmp_path / 'missing', 'does not exist'))
    (tmp_path / 'file.mcap').write_bytes(b'x')
    cases.append((tmp_path / 'file.mcap', 'is not a directory'))
    (tmp_path / 'plain').mkdir()
    cases.append((tmp_path / 'plain', 'is not a rosbag2 bag: no metadata.yaml'))

    empty = tmp_path / 'empty'
    with BagWriter(empty) as bag:
        bag.add_topic(topics.DEPTH, topics.TOPICS[topics.DEPTH][0])
    cases.append((empty, 'holds no messages'))

    foreign = tmp_path / 'foreign'
    with BagWriter(foreign) as bag:
        bag.add_topic('/chatter', 'std_msgs/msg/String')
        bag.write('/chatter', make_cdr('/chatter', 0, 'hi', msgtype='std_msgs/msg/String'), 1)
    cases.append((foreign, "holds none of this project's topics .*it has: /chatter"))

    wrong = tmp_path / 'wrong_type'
    with BagWriter(wrong) as bag:
        bag.add_topic(topics.DEPTH, 'geometry_msgs/msg/TwistStamped')
        bag.write(topics.DEPTH, make_cdr(topics.DEPTH, 0, 1.0,
                                         msgtype='geometry_msgs/msg/TwistStamped'), 1)
    cases.append((wrong, 'topic /rov/depth .* has type geometry_msgs/msg/TwistStamped, '
                         'expected geometry_msgs/msg/PointStamped'))

    missing_file = tmp_path / 'missing_file'
    write_bag(missing_file, 3, topic_names=(topics.DEPTH,))
    (missing_file / 'missing_file_0.mcap').unlink()
    cases.append((missing_file, 'missing_file_0.mcap listed in metadata.yaml is missing'))

    for path, pattern in cases:
        with pytest.raises(BagError, match=pattern) as err:
            read_series(path)
        assert '\n' not in str(err.value), path


def test_reads_a_sqlite3_bag_written_by_another_tool(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    bag_dir = tmp_path / 'db3_bag'
    stamps = np.arange(20, dtype=np.int64) * 10_000_000 + 3 * NS
    with Writer(bag_dir, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        conn = writer.add_connection(topics.THRUST, topics.TOPICS[topics.THRUST][0],
                                     typestore=TS)
        for k, s in enumerate(stamps):
            writer.write(conn, int(s) + 500, make_cdr(topics.THRUST, int(s), k * 0.5))
    assert any(p.suffix == '.db3' for p in bag_dir.iterdir())
    series = read_series(bag_dir)
    assert list(series) == [topics.THRUST]
    np.testing.assert_array_equal(series[topics.THRUST].stamp_ns, stamps)
    np.testing.assert_array_equal(series[topics.THRUST].value, np.arange(20) * 0.5)
    np.testing.assert_array_equal(series[topics.THRUST].recv_ns, stamps + 500)
    assert repair_bag(bag_dir).status == 'ok'


def test_flush_thread_puts_chunks_on_disk_while_recording(tmp_path):
    # Without close, messages reach the file within about one flush interval.
    from rov_depth_control.bag.repair import ScanResult, scan_mcap
    from mcap.records import Message
    bag = BagWriter(tmp_path / 'bag', flush_interval=0.05)
    bag.add_topic(topics.DEPTH, topics.TOPICS[topics.DEPTH][0])
    for k in range(30):
        bag.write(topics.DEPTH, make_cdr(topics.DEPTH, k, float(k)), k + 1)
    deadline = time.monotonic() + 5.0
    on_disk = 0
    while on_disk < 30 and time.monotonic() < deadline:
        on_disk = sum(isinstance(r, Message)
                      for r in scan_mcap(bag.mcap_path, ScanResult()))
        time.sleep(0.01)  # poll period, not a wait for the result
    bag.close()
    assert on_disk == 30


def test_direct_cdr_reading_equals_the_rosbags_deserializer(tmp_path, monkeypatch):
    from rov_depth_control.bag import reader
    bag_dir = tmp_path / 'bag'
    rng = np.random.default_rng(7)
    with BagWriter(bag_dir) as bag:
        for k, topic in enumerate(topics.TOPICS):
            bag.add_topic(topic, topics.TOPICS[topic][0])
            for i in range(30):  # both byte orders, as different rmw/hosts may produce
                stamp = int(rng.integers(0, 2**31)) * NS + int(rng.integers(0, NS))
                bag.write(topic, make_cdr(topic, stamp, float(rng.normal()),
                                          little_endian=bool(i % 2)), 100 * k + i + 1)
    fast = read_series(bag_dir)
    # bytes of another layout are refused (then the deserializer decides)
    wrench = make_cdr(topics.THRUST, 5 * NS, 2.0)
    assert cdr.decode_stamped(wrench, 6, 2) == (5 * NS, 2.0)
    assert cdr.decode_stamped(wrench, 3, 2) is None
    assert cdr.decode_stamped(wrench[:-8], 6, 2) is None
    monkeypatch.setattr(reader, '_FLAT_LAYOUT', {})
    slow = read_series(bag_dir)
    assert list(fast) == list(slow) == list(topics.TOPICS)
    for topic in topics.TOPICS:
        for a, b in zip(fast[topic], slow[topic]):
            np.testing.assert_array_equal(a, b)


def test_flush_record_says_what_is_on_disk_and_goes_on_close(tmp_path):
    from rov_depth_control import cdr
    from rov_depth_control.bag.writer import FLUSH_RECORD, BagWriter, read_flush_record
    bag = tmp_path / 'b'
    w = BagWriter(bag, flush_interval=None, fsync=False)
    w.add_topic(topics.DEPTH, topics.GRAPH_TOPICS[topics.DEPTH][0])
    for k in range(5):
        w.write(topics.DEPTH, cdr.encode(topics.DEPTH, k, 0.1 * k), k)
    assert read_flush_record(bag) is None          # nothing flushed yet
    w.flush()
    assert read_flush_record(bag) == {topics.DEPTH: 5}
    w.write(topics.DEPTH, cdr.encode(topics.DEPTH, 5, 0.5), 5)
    assert read_flush_record(bag) == {topics.DEPTH: 5}  # the sixth is not on disk yet
    w.close()
    assert not (bag / FLUSH_RECORD).exists()


def test_status_times_are_send_times_so_a_replayed_history_keeps_its_episodes(tmp_path):
    # A recorder that joins late is sent the transient-local status history in one burst:
    # the episodes begin at the writer's send times, not all at the receive time.
    from rov_depth_control.commands.analyze_bags import mode_episodes
    sent = [(1 * NS, 'safe: no state'), (2 * NS, 'fallback: no estimate'), (5 * NS, 'ok')]
    bag_dir = tmp_path / 'late'
    with BagWriter(bag_dir) as bag:
        bag.add_topic(topics.CONTROLLER_STATUS, topics.CONTROLLER_STATUS_TYPE)
        for i, (t, text) in enumerate(sent):
            bag.write(topics.CONTROLLER_STATUS, make_cdr(None, 0, text,
                                                         msgtype='std_msgs/msg/String'),
                      9 * NS + i, send_time_ns=t)
    assert read_statuses(bag_dir) == sent
    assert mode_episodes(read_statuses(bag_dir), 0, 10 * NS) == [
        {'status': 'safe: no state', 'start_s': 1.0, 'duration_s': 1.0, 'until_end': False},
        {'status': 'fallback: no estimate', 'start_s': 2.0, 'duration_s': 3.0,
         'until_end': False}]
